"""Headless batch generation and export.

    blender -b -P blender_addon/batch.py -- --action walk --count 10 --format glb,bvh,blend --out DIR
    python blender_addon/batch.py --action walk --count 10 --format glb,bvh,blend --out DIR   (bpy module)

The generation flags are posegen generate's (posegen.options: --seconds, --path, --loop,
--in-place, --from-pose, --to-pose, --foot-lock/--no-foot-lock, ...), with the same defaults.

Builds one keyed PoseGen rig per sample (as the panel's Generate does), then writes each
rig's motion as BVH (PoseGen's writer), all of them as one GLB and as one FBX (Blender's own
exporter, as game engines take it: baked on every frame, deform bones only, no leaf bones, a
root bone with --root-motion, bones named by --naming), pose guides (openpose, with the
command line's --guide-* flags) and the scene as a .blend.
Prints one progress line per step; bad flags print one error line and exit with status 2.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

FORMATS = ("glb", "bvh", "fbx", "openpose", "blend")
BLENDER_FORMATS = ("fbx", "blend")  # written from the scene by Blender itself


def _import_addon():
    """The add-on's modules, from a checkout (this file's folder) or the installed package."""
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(here)
    if root not in sys.path:
        sys.path.insert(0, root)
    package = os.path.basename(here)
    import importlib

    return (importlib.import_module(package + ".operations"), importlib.import_module(package + ".rig"),
            importlib.import_module(package + ".fbx_io"))


def parse_args(argv: list[str]) -> argparse.Namespace:
    _import_addon()  # puts the packages the add-on carries on sys.path
    from posegen.exporters.guides.guide_args import add_guide_arguments

    import posegen.options as options

    p = argparse.ArgumentParser(prog="blender -b -P blender_addon/batch.py --", description=__doc__.split("\n\n")[0])
    options.add_arguments(p, options.GENERATE + options.EXPORT)  # as posegen generate declares them
    p.add_argument("--fps", type=float, default=0, help="scene frame rate (0: the model's)")
    p.add_argument("--model", default=None, help="model folder (default: the bundled model)")
    p.add_argument("--body", action="store_true", help="add the skinned body mesh to each rig and to the GLB")
    p.add_argument("--format", default="glb,bvh,blend", help=f"comma-separated: {', '.join(FORMATS)}")
    p.add_argument("--out", required=True)
    add_guide_arguments(p)
    return p.parse_args(argv)


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    formats = [f.strip().lower() for f in args.format.split(",") if f.strip()]
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        print(f"posegen batch: error: unknown format(s) {', '.join(unknown) or '(none)'}; valid: {', '.join(FORMATS)}",
              file=sys.stderr)
        return 2
    import bpy

    operations, rig, fbx_io = _import_addon()
    from posegen.exporters.guides.guide_args import guide_options

    import posegen.options as options
    import posegen.pipeline as pipeline
    from posegen.formats import BvhOptions, write_manifest, write_motions

    started = time.perf_counter()
    try:
        os.makedirs(args.out, exist_ok=True)
        if not os.access(args.out, os.W_OK):
            raise PermissionError(f"output folder is not writable: {args.out}")
        guides = guide_options(args)
        bpy.ops.wm.read_factory_settings(use_empty=True)
        context = bpy.context
        request = pipeline.Request.make(model=args.model, **options.values_of(args, options.GENERATE))
        length = f"{args.seconds} s" if args.seconds else f"{args.frames} frames"
        print(f"[posegen] Blender {bpy.app.version_string}: generating {args.count} x {args.action} ({length})", flush=True)
        operations.generate(context, request, args.fps or operations.generator(args.model).fps, body=args.body)
        rigs = [o for o in context.scene.objects if rig.is_posegen_rig(o)]
        motions = [rig.motion_from_rig(o) for o in rigs]
        stem = args.action + (f"_{args.style}" if args.style else "")
        *written, manifest = write_motions(motions, args.out, stem, [f for f in formats if f not in BLENDER_FORMATS],
                                           bvh=BvhOptions(naming=args.naming), body=args.body, guides=guides)
        if any(f in BLENDER_FORMATS for f in formats):
            os.unlink(manifest)  # the set is not complete until Blender has written its files
        if "fbx" in formats:  # every rig (and its body) in one file, through Blender's exporter
            written.append(fbx_io.export_fbx(context, rigs, os.path.join(args.out, f"{stem}.fbx"), naming=args.naming))
        if "blend" in formats:
            written.append(os.path.abspath(os.path.join(args.out, f"{stem}.blend")))
            bpy.ops.wm.save_as_mainfile(filepath=written[-1], check_existing=False)
        # The manifest again, last, so that it lists the files Blender wrote too.
        for path in [*written, write_manifest(args.out, stem, written)]:
            print(f"[posegen] {path}", flush=True)
    except operations.USER_ERRORS as e:
        print(f"posegen batch: error: {e}", file=sys.stderr)
        return 2
    print(f"[posegen] done in {time.perf_counter() - started:.2f} s", flush=True)
    return 0


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    code = main(argv)
    if code:
        sys.exit(code)
