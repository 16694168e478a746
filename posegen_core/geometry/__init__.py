"""The SMPL skeleton and the maths on it: rotations, forward kinematics, the Lie pose
representation and the model's features."""
