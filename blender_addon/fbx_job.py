"""Blender's side of `posegen convert` to and from FBX (exporters/fbx.py runs it):

    blender -b --factory-startup -P blender_addon/fbx_job.py -- write MOTIONS_DIR OUT.fbx NAMING
    blender -b --factory-startup -P blender_addon/fbx_job.py -- read IN.fbx DUMP.npz

write: every .npz Motion in MOTIONS_DIR (in name order) as a PoseGen rig, into one FBX
(blender_addon.fbx_io.write_motions). read: Blender's importer on IN.fbx, every armature's
bones frame by frame into DUMP.npz (exporters.fbx.save_dumps). A failure prints one line
"posegen fbx: error: ..." and exits with status 2.
"""
from __future__ import annotations

import os
import sys


def main(argv: list[str]) -> int:
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(here)
    if root not in sys.path:
        sys.path.insert(0, root)
    import importlib

    import bpy

    fbx_io = importlib.import_module(os.path.basename(here) + ".fbx_io")
    from posegen.exporters import fbx

    from posegen_core.errors import PoseGenError
    from posegen_core.motion.motion import Motion

    try:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        if len(argv) == 4 and argv[0] == "write":
            _, folder, out, naming = argv
            motions = [Motion.load_npz(os.path.join(folder, n)) for n in sorted(os.listdir(folder)) if n.endswith(".npz")]
            fbx_io.write_motions(bpy.context, motions, out, naming)
        elif len(argv) == 3 and argv[0] == "read":
            _, src, out = argv
            fbx.save_dumps(fbx_io.import_dumps(bpy.context, src), out)
        else:
            raise PoseGenError(f"usage: {__doc__.splitlines()[2].strip()} | ... read IN.fbx DUMP.npz (got {argv})")
    except (PoseGenError, OSError) as e:
        print(f"posegen fbx: error: {e}", file=sys.stderr, flush=True)
        return 2
    return 0


if __name__ == "__main__":
    code = main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
    if code:
        sys.exit(code)
