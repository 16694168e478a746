"""The output formats by name, and motion files by extension: what `posegen generate --format`
and `posegen convert` use."""
from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Sequence

from posegen.exporters.guides.openpose import GuideOptions
from posegen_core.errors import PoseGenError
from posegen_core.motion.motion import Motion
from posegen_core.motion.retarget import RetargetOptions

# npz and bvh: one file per motion; glb and fbx: one file holding every motion (fbx through
# Blender: exporters/fbx.py); openpose: one folder of pose guides per motion (keypoint JSON,
# DWPose images, optionally a video and body maps).
FORMATS = ("npz", "bvh", "glb", "fbx", "vrma", "openpose")
ONE_FILE = ("glb", "fbx")  # formats whose one file holds every motion
FILE_EXTENSIONS = (".npz", ".bvh", ".glb", ".fbx", ".vrma")  # what convert writes
READ_EXTENSIONS = FILE_EXTENSIONS + (".vrm",)  # and reads: VRM avatars and animations are glb files


class FormatError(PoseGenError):
    """An unknown format or file extension."""


@dataclasses.dataclass(frozen=True)
class BvhOptions:
    order: str = "ZXY"
    units: str = "m"
    naming: str = "smpl"


def parse_formats(spec: str) -> list[str]:
    """'bvh,glb' -> ['bvh', 'glb']; unknown names raise FormatError listing the valid ones."""
    formats = [f.strip().lower() for f in spec.split(",") if f.strip()]
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise FormatError(f"unknown format(s) {', '.join(unknown) or '(none given)'}; valid: {', '.join(FORMATS)}")
    return list(dict.fromkeys(formats))


def output_paths(out_dir: str, stem: str, formats: Sequence[str], count: int, preview: bool = False) -> list[str]:
    """The paths write_motions writes for `count` motions, in order (folders for openpose)."""
    paths = []
    for fmt in formats:
        if fmt in ONE_FILE:
            paths.append(os.path.join(out_dir, f"{stem}.{fmt}"))
        else:
            suffix = {"npz": ".npz", "bvh": ".bvh", "vrma": ".vrma", "openpose": "_openpose"}[fmt]
            paths += [os.path.join(out_dir, f"{stem}_{i:03d}{suffix}") for i in range(count)]
    if preview:
        paths.append(os.path.join(out_dir, f"{stem}_preview.png"))
    return paths


def check_outputs(paths: Sequence[str]) -> None:
    """Refuse, before anything is written, outputs that cannot be written: a missing or
    unwritable folder, a file where a folder goes (openpose) or a folder where a file goes."""
    for path in paths:
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            raise FileNotFoundError(f"output folder does not exist: {folder}")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise PermissionError(f"output folder is not writable: {folder}")
        is_folder_output = path.endswith("_openpose")
        if is_folder_output and os.path.exists(path) and not os.path.isdir(path):
            raise FormatError(f"{path} is a file; the pose guides need a folder there")
        if not is_folder_output and os.path.isdir(path):
            raise FormatError(f"{path} is a folder; cannot write a file there")


def file_to_sha256(path: str) -> str:
    """The hex sha256 of a file's bytes, read a MiB at a time."""
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def manifest_path(out_dir: str, stem: str) -> str:
    return os.path.join(out_dir, f"{stem}.manifest.json")


def write_manifest(out_dir: str, stem: str, paths: Sequence[str]) -> str:
    """{stem}.manifest.json: every file of the output set with its sha256, written last, so
    a folder without it (or whose files do not match it) holds an incomplete set."""
    import json

    from posegen_core._io import atomic_write

    files = {}
    for path in paths:
        inner = [os.path.join(r, f) for r, _, fs in os.walk(path) for f in fs] if os.path.isdir(path) else [path]
        for f in sorted(inner):
            files[os.path.relpath(f, out_dir)] = file_to_sha256(f)
    target = manifest_path(out_dir, stem)
    with atomic_write(target) as out:
        out.write((json.dumps({"files": files}, indent=1) + "\n").encode())
    return target


class _Claim:
    """An exclusive claim on one output set (a stem in a folder) for the length of a run: a
    second run writing the same set into the same folder is refused, not interleaved. The
    claim file holds the owner's pid; one left by a killed run is taken over."""

    def __init__(self, out_dir: str, stem: str):
        self.out_dir, self.stem = out_dir, stem
        self.path = os.path.join(out_dir, f".{stem}.posegen-lock")

    def __enter__(self) -> _Claim:
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if self._owner_alive():
                    raise FormatError(f"another PoseGen run is writing {self.stem!r} into {self.out_dir}; "
                                      "wait for it or choose another --out") from None
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self.path)  # left by a killed run
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            return self
        raise FormatError(f"cannot claim {self.path}")

    def _owner_alive(self) -> bool:
        try:
            with open(self.path, encoding="ascii") as f:
                pid = int(f.read().strip() or 0)
            os.kill(pid, 0)
        except (OSError, ValueError):
            return False
        return pid != os.getpid()

    def __exit__(self, *exc) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)


def write_motions(motions: Sequence[Motion], out_dir: str, stem: str, formats: Sequence[str],
                  bvh: BvhOptions = BvhOptions(), body: bool = True, guides: GuideOptions | None = None,
                  preview_title: str | None = None) -> list[str]:
    """Write motions in each format into out_dir (which must exist), and with preview_title a
    stick-figure strip {stem}_preview.png; then {stem}.manifest.json. Every path is checked
    before the first is written; returns the paths (manifest last)."""
    from posegen.exporters.bvh.writer import check_bvh_options, write_bvh
    from posegen.exporters.gltf.writer import write_glb, write_vrma
    from posegen.exporters.guides.openpose import write_pose_guides

    paths = output_paths(out_dir, stem, formats, len(motions), preview=preview_title is not None)
    check_outputs(paths)
    check_bvh_options(bvh.order, bvh.units, bvh.naming)
    if "fbx" in formats:
        from posegen.exporters import fbx

        fbx.check_available()  # no Blender: one line, before anything is written
    with _Claim(out_dir, stem):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(manifest_path(out_dir, stem))  # the set is about to change
        targets = iter(paths)
        for fmt in formats:
            if fmt == "glb":
                write_glb(motions, next(targets), body=body, naming=bvh.naming)
                continue
            if fmt == "fbx":
                from posegen.exporters.fbx import write_fbx

                write_fbx(motions, next(targets), naming=bvh.naming)
                continue
            for m in motions:
                path = next(targets)
                if fmt == "npz":
                    m.save_npz(path)
                elif fmt == "bvh":
                    write_bvh(m, path, order=bvh.order, units=bvh.units, naming=bvh.naming)
                elif fmt == "vrma":
                    write_vrma(m, path, naming=bvh.naming)
                elif fmt == "openpose":
                    write_pose_guides(m, path, guides or GuideOptions())
        if preview_title is not None:
            from posegen.exporters.preview import write_strip  # pillow: not in Blender's Python, where no preview is asked for

            write_strip(motions, next(targets), every=max(1, motions[0].num_frames // 8), title=preview_title)
        return [*paths, write_manifest(out_dir, stem, paths)]


def check_extension(path: str, valid: tuple[str, ...] = FILE_EXTENSIONS) -> str:
    """The lower-case extension of path if it is one of `valid`; FormatError naming them otherwise."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in valid:
        raise FormatError(f"{path}: unknown file type {ext or '(no extension)'!r}; valid: {', '.join(valid)}")
    return ext


def read_motions(path: str, options: RetargetOptions | None = None) -> list[Motion]:
    """The motions in a .npz, .bvh, .glb (.vrm, .vrma) or .fbx file (a .bvh, .glb or .fbx of
    any skeleton the retargeting knows; `options` for it; .fbx through Blender)."""
    ext = check_extension(path, READ_EXTENSIONS)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no such file: {path}")
    if ext == ".npz":
        return [Motion.load_npz(path)]
    if ext == ".bvh":
        from posegen.exporters.bvh import reader as bvh

        return [(options or RetargetOptions()).apply(bvh.read(path))]
    if ext == ".fbx":
        from posegen.exporters.fbx import read_fbx

        return read_fbx(path, options)
    from posegen.exporters.gltf.reader import read_glb

    return read_glb(path, options)


def write_file(motions: Sequence[Motion], dst: str, bvh: BvhOptions = BvhOptions(), body: bool = True) -> list[str]:
    """Write motions into one file by its extension (.npz, .bvh, .glb, .fbx, .vrma): a .glb or
    .fbx holds every motion; into .npz, .bvh or .vrma several motions go to DST_000.ext, DST_001.ext, ...
    with DST.manifest.json. Returns the paths written."""
    ext = check_extension(dst)
    folder = os.path.dirname(os.path.abspath(dst))
    stem = os.path.splitext(os.path.basename(dst))[0]
    if ext == ".glb":
        from posegen.exporters.gltf.writer import write_glb

        return [write_glb(motions, dst, body=body, naming=bvh.naming)]
    if ext == ".fbx":
        from posegen.exporters.fbx import write_fbx

        return [write_fbx(motions, dst, naming=bvh.naming)]
    if len(motions) > 1:
        return write_motions(motions, folder, stem, [ext[1:]], bvh=bvh, body=body)
    from posegen.exporters.bvh.writer import write_bvh

    if ext == ".npz":
        motions[0].save_npz(dst)
        return [dst]
    if ext == ".vrma":
        from posegen.exporters.gltf.writer import write_vrma

        return [write_vrma(motions[0], dst, naming=bvh.naming)]
    return [write_bvh(motions[0], dst, order=bvh.order, units=bvh.units, naming=bvh.naming)]
