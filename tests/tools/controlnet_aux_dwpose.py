"""controlnet-aux's DWPose drawing (dwpose/util.py: numpy and OpenCV only), loaded alone: the
package's __init__ imports every detector and their model dependencies, which the tests and
benchmarks do not install."""
from __future__ import annotations

import importlib.util
import os


def load():
    spec = importlib.util.find_spec("controlnet_aux")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("controlnet-aux is not installed (make install puts it in with --no-deps)")
    path = os.path.join(list(spec.submodule_search_locations)[0], "dwpose", "util.py")
    util_spec = importlib.util.spec_from_file_location("controlnet_aux_dwpose_util", path)
    module = importlib.util.module_from_spec(util_spec)
    util_spec.loader.exec_module(module)
    return module
