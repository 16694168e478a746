"""The numpy generator: the model card and weights, the network layers, the BLAS kernel choice.
Imports nothing here: posegen_core's __init__ picks the BLAS kernel before numpy loads."""
