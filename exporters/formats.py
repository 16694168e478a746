"""The output formats by name, and motion files by extension: what `posegen generate --format`
and `posegen convert` use."""
from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence

from posegen_core.errors import PoseGenError
from posegen_core.motion import Motion

# npz and bvh: one file per motion; glb: one file holding every motion; openpose: one folder
# of keypoint JSON and guide images per motion.
FORMATS = ("npz", "bvh", "glb", "openpose")
FILE_EXTENSIONS = (".npz", ".bvh", ".glb")


class FormatError(PoseGenError):
    """An unknown format or file extension."""


@dataclasses.dataclass(frozen=True)
class BvhOptions:
    order: str = "ZXY"
    units: str = "m"
    naming: str = "smpl"


@dataclasses.dataclass(frozen=True)
class GuideOptions:
    """Pose guides: image size and the field of view of the camera fitted to each motion."""
    width: int = 512
    height: int = 512
    fov_deg: float = 40.0


def parse_formats(spec: str) -> list[str]:
    """'bvh,glb' -> ['bvh', 'glb']; unknown names raise FormatError listing the valid ones."""
    formats = [f.strip().lower() for f in spec.split(",") if f.strip()]
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise FormatError(f"unknown format(s) {', '.join(unknown) or '(none given)'}; valid: {', '.join(FORMATS)}")
    return list(dict.fromkeys(formats))


def write_motions(motions: Sequence[Motion], out_dir: str, stem: str, formats: Sequence[str],
                  bvh: BvhOptions = BvhOptions(), body: bool = True, guides: GuideOptions = GuideOptions()) -> list[str]:
    """Write motions in each format into out_dir (which must exist); returns the paths."""
    from .bvh import write_bvh
    from .gltf import write_glb
    from .openpose import fit_camera, write_pose_guides

    written = []
    for fmt in formats:
        if fmt == "glb":
            written.append(write_glb(motions, os.path.join(out_dir, f"{stem}.glb"), body=body, naming=bvh.naming))
            continue
        for i, m in enumerate(motions):
            path = os.path.join(out_dir, f"{stem}_{i:03d}")
            if fmt == "npz":
                m.save_npz(path + ".npz")
                written.append(path + ".npz")
            elif fmt == "bvh":
                written.append(write_bvh(m, path + ".bvh", order=bvh.order, units=bvh.units, naming=bvh.naming))
            elif fmt == "openpose":
                camera = fit_camera(m, guides.width, guides.height, guides.fov_deg)
                written.append(write_pose_guides(m, path + "_openpose", camera=camera))
    return written


def _extension(path: str) -> str:
    ext = os.path.splitext(path)[1].lower()
    if ext not in FILE_EXTENSIONS:
        raise FormatError(f"{path}: unknown file type {ext or '(no extension)'!r}; valid: {', '.join(FILE_EXTENSIONS)}")
    return ext


def read_motions(path: str) -> list[Motion]:
    """The motions in a .npz, .bvh (any skeleton the retargeting knows) or .glb file."""
    ext = _extension(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no such file: {path}")
    if ext == ".npz":
        return [Motion.load_npz(path)]
    if ext == ".bvh":
        from posegen_core import bvh, retarget

        return [retarget.to_smpl24(bvh.read(path))]
    from .gltf import read_glb

    return read_glb(path)


def convert(src: str, dst: str, bvh: BvhOptions = BvhOptions(), body: bool = True) -> list[str]:
    """Convert between .npz, .bvh and .glb. A .glb holds every motion of `src`; into .npz or
    .bvh several motions go to DST_000.ext, DST_001.ext, ..."""
    ext = _extension(dst)
    motions = read_motions(src)
    folder = os.path.dirname(os.path.abspath(dst))
    stem = os.path.splitext(os.path.basename(dst))[0]
    if ext == ".glb" or len(motions) > 1:
        return write_motions(motions, folder, stem, [ext[1:]], bvh=bvh, body=body)
    from .bvh import write_bvh

    if ext == ".npz":
        motions[0].save_npz(dst)
        return [dst]
    return [write_bvh(motions[0], dst, order=bvh.order, units=bvh.units, naming=bvh.naming)]
