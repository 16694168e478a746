"""PoseGen's namespace and application layer.

    posegen.cli        the `posegen` command line (this folder)
    posegen.train      training, export and evaluation, in torch (the repository's train/)
    posegen.exporters  file formats: BVH, glTF, pose guides, previews (the repository's exporters/)
    posegen_core       the numpy core they all build on (and the only part Blender needs)

An install maps train/ and exporters/ into this package (pyproject.toml); in a checkout run
without installing, the folders beside this one serve as its subpackages.
"""
import os as _os

_CHECKOUT = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if _os.path.isdir(_os.path.join(_CHECKOUT, "train")) and _os.path.isdir(_os.path.join(_CHECKOUT, "exporters")):
    __path__.append(_CHECKOUT)  # noqa: F821  (__path__ is set for packages)
