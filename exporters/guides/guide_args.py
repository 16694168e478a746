"""The pose-guide flags shared by `posegen generate` and the Blender batch script, and the
GuideOptions they make (argparse only, so the add-on can carry it)."""
from __future__ import annotations

import argparse

from posegen_core.errors import PoseGenError

from .openpose import BODY_MAPS, CAMERA_MODES, GuideOptions, Reference
from .presets import ALIGN_HELP, ALIGNMENTS, PRESET_HELP, PRESET_NAMES, REFERENCE_IMAGE_HELP


def add_guide_arguments(parser: argparse.ArgumentParser) -> None:
    guide = parser.add_argument_group("pose guides (--format openpose)")
    guide.add_argument("--guide-size", default="512x512",
                       help="image size WxH in pixels (with --guide-box: the reference image's size)")
    guide.add_argument("--guide-fov", type=float, default=40.0, help="camera field of view (degrees)")
    guide.add_argument("--guide-camera", default="fixed", choices=CAMERA_MODES,
                       help="fixed (sees the whole motion), follow (moves with the root) or orbit (circles it)")
    guide.add_argument("--guide-orbit", type=float, default=360.0, help="orbit: degrees turned over the clip")
    guide.add_argument("--guide-fps", type=float, default=None, help="resample the guides to this frame rate")
    guide.add_argument("--guide-video", action="store_true", help="also an H.264 dwpose.mp4 (needs PyAV)")
    guide.add_argument("--guide-maps", default="", metavar="MAPS",
                       help=f"body images beside the skeleton: all, or some of {','.join(BODY_MAPS)}")
    guide.add_argument("--guide-box", default=None, metavar="X0,Y0,X1,Y1",
                       help="align the first frame to the person in this box of the reference image (--guide-size)")
    guide.add_argument("--guide-reference", default=None, metavar="POSE.json",
                       help="align the first frame to the person in this OpenPose/DWPose JSON of the reference image")
    guide.add_argument("--guide-preset", default=None, choices=PRESET_NAMES, help=PRESET_HELP)
    guide.add_argument("--guide-align", default=None, choices=ALIGNMENTS, help=ALIGN_HELP)
    guide.add_argument("--guide-reference-image", default=None, metavar="IMAGE", help=REFERENCE_IMAGE_HELP)


def _numbers(flag: str, text: str, count: int, sep: str) -> list[float]:
    try:
        values = [float(v) for v in text.lower().split(sep)]
    except ValueError:
        values = []
    if len(values) != count:
        example = {"--guide-size": "512x768", "--guide-box": "120,40,400,760"}[flag]
        raise PoseGenError(f"{flag} must look like {example}, got {text!r}")
    return values


def guide_options(args: argparse.Namespace) -> GuideOptions:
    """GuideOptions from the flags of add_guide_arguments; bad values raise PoseGenError."""
    preset = getattr(args, "guide_preset", None)
    if preset is not None:
        if args.guide_box:
            raise PoseGenError("with --guide-preset the reference is its pose: --guide-reference POSE.json "
                               "(--guide-box is for the general layout)")
        if args.guide_reference:  # read now, so a bad file stops before any work
            from .presets import ReferencePose

            ReferencePose.from_json(args.guide_reference)
        from .presets import PresetOptions

        return PresetOptions(fov_deg=args.guide_fov, camera=args.guide_camera, orbit_degrees=args.guide_orbit,
                             fps=args.guide_fps, preset=preset, align=args.guide_align,
                             reference_pose=args.guide_reference, reference_image=args.guide_reference_image)
    if getattr(args, "guide_align", None) or getattr(args, "guide_reference_image", None):
        raise PoseGenError("--guide-align and --guide-reference-image go with --guide-preset; valid presets: "
                           + ", ".join(PRESET_NAMES))
    width, height = (int(v) for v in _numbers("--guide-size", args.guide_size, 2, "x"))
    maps = BODY_MAPS if args.guide_maps == "all" else tuple(m.strip() for m in args.guide_maps.split(",") if m.strip())
    reference = None
    if args.guide_reference:
        reference = Reference.from_openpose_json(args.guide_reference, width, height)
    elif args.guide_box:
        x0, y0, x1, y1 = _numbers("--guide-box", args.guide_box, 4, ",")
        reference = Reference(width, height, (x0, y0, x1, y1))
    return GuideOptions(width, height, args.guide_fov, camera=args.guide_camera, orbit_degrees=args.guide_orbit,
                        fps=args.guide_fps, video=args.guide_video, maps=maps, reference=reference)
