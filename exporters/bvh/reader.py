"""BVH reading for files from the wild (numpy only).

Any channel order, 3 or 6 channels per joint (position channels of a non-root joint replace
its OFFSET, as Blender and bvhio do), End Sites, CRLF and tabs, exponent floats. Errors are
`BvhError`s naming the file and line; nothing is returned from a file that does not parse.
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from posegen_core.errors import PoseGenError
from posegen_core.geometry import rotations as rot
from posegen_core.geometry.kinematics import local_to_world
from posegen_core.motion.retarget import END_SITE, PosedClip

_ROTATION_CHANNELS = {"xrotation": "X", "yrotation": "Y", "zrotation": "Z"}
_POSITION_CHANNELS = {"xposition": 0, "yposition": 1, "zposition": 2}
# The largest value a file may hold (file units or degrees): far beyond any real capture, small
# enough that bone lengths, matrices and float32 exports cannot overflow.
MAX_ABS_VALUE = 1e9


class BvhError(PoseGenError):
    """A BVH file that cannot be read; the message names the file and line."""

    def __init__(self, path: str, line: int | None, message: str):
        where = f"{path}:{line}" if line is not None else str(path)
        super().__init__(f"{where}: {message}")
        self.path, self.line = path, line


@dataclasses.dataclass(frozen=True, eq=False)
class BvhClip:
    """A BVH file's own skeleton and animation, in the file's units and axes.

    names: J joint names in file order (End Sites excluded); parents: (J,) indices (-1 root).
    offsets: (J, 3) OFFSETs; end_sites: joint index -> End Site offset (3,).
    channels: per joint, its channel names as written.
    frame_time: seconds per frame; motion: (T, C) raw channel values.
    world_positions: (T, J, 3). Computed when first asked for (they take four times the
    memory of the positions): local_translations (T, J, 3), local_rotations and
    world_rotations (T, J, 3, 3).
    """

    path: str
    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    end_sites: dict[int, np.ndarray]
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    motion: np.ndarray
    world_positions: np.ndarray

    @functools.cached_property
    def _kinematics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return _forward_kinematics(self.parents, self.offsets, self.channels, self.motion)

    @property
    def local_translations(self) -> np.ndarray:
        return self._kinematics[0]

    @property
    def local_rotations(self) -> np.ndarray:
        return self._kinematics[1]

    @property
    def world_rotations(self) -> np.ndarray:
        return self._kinematics[3]

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    def index(self, name: str) -> int:
        return self.names.index(name)

    def to_posed_clip(self) -> PosedClip:
        """The clip's joints followed by "JOINT End Site" for each End Site (an End Site moves
        with its joint), as world transforms."""
        ends = sorted(self.end_sites)
        names = tuple(self.names) + tuple(self.names[j] + END_SITE for j in ends)
        parents = tuple(int(p) for p in self.parents) + tuple(ends)
        positions, rotations, bones = self.world_positions, self.world_rotations, self.offsets
        if ends:
            offsets = np.stack([self.end_sites[j] for j in ends])
            end_pos = self.world_positions[:, ends] + np.einsum("tjab,jb->tja", self.world_rotations[:, ends], offsets)
            positions = np.concatenate([positions, end_pos], axis=1)
            rotations = np.concatenate([rotations, self.world_rotations[:, ends]], axis=1)
            bones = np.concatenate([bones, offsets])
        root_placed = any(c.lower().endswith("position") for c in self.channels[0])
        return PosedClip(self.path, names, positions, rotations, bones, self.fps, root_placed, parents)


class _Tokens:
    """Whitespace tokens of the HIERARCHY section with their line numbers."""

    def __init__(self, path: str, lines: list[str]):
        self.path = path
        self.items: list[tuple[str, int]] = [(tok, n) for n, line in enumerate(lines, 1) for tok in line.split()]
        self.pos = 0

    def peek(self) -> tuple[str, int]:
        if self.pos >= len(self.items):
            last = self.items[-1][1] if self.items else 1
            raise BvhError(self.path, last, "unexpected end of file in HIERARCHY")
        return self.items[self.pos]

    def next(self) -> tuple[str, int]:
        item = self.peek()
        self.pos += 1
        return item

    def expect(self, word: str) -> int:
        tok, line = self.next()
        if tok.upper() != word.upper():
            raise BvhError(self.path, line, f"expected {word!r}, found {tok!r}")
        return line

    def number(self, what: str) -> float:
        tok, line = self.next()
        try:
            value = float(tok)
        except ValueError:
            raise BvhError(self.path, line, f"expected a number for {what}, found {tok!r}") from None
        if not np.isfinite(value):
            raise BvhError(self.path, line, f"{what} is not finite ({tok})")
        if abs(value) > MAX_ABS_VALUE:
            raise BvhError(self.path, line, f"{what} is {tok}, beyond the {MAX_ABS_VALUE:g} a BVH value may hold")
        return value


def _parse_hierarchy(tokens: _Tokens):
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: dict[int, np.ndarray] = {}

    def offset(what: str) -> list[float]:
        tokens.expect("OFFSET")
        return [tokens.number(f"{what} OFFSET") for _ in range(3)]

    def joint(parent: int) -> None:
        name_tok, line = tokens.next()
        if name_tok == "{":
            raise BvhError(tokens.path, line, "joint without a name")
        # Names may hold spaces ("Tip Bone", as some exporters write): the rest of the line.
        while tokens.peek()[1] == line and tokens.peek()[0] != "{":
            name_tok += " " + tokens.next()[0]
        index = len(names)
        names.append(name_tok)
        parents.append(parent)
        tokens.expect("{")
        offsets.append(offset(name_tok))
        tokens.expect("CHANNELS")
        count_tok, count_line = tokens.next()
        if count_tok not in ("3", "6", "1", "2", "4", "5", "7", "8", "9"):
            raise BvhError(tokens.path, count_line, f"joint {name_tok}: bad channel count {count_tok!r}")
        chans = []
        for _ in range(int(count_tok)):
            ch, ch_line = tokens.next()
            if ch.lower() not in _ROTATION_CHANNELS and ch.lower() not in _POSITION_CHANNELS:
                raise BvhError(
                    tokens.path, ch_line,
                    f"joint {name_tok}: {count_tok} channels declared but found {ch!r}, not a channel name "
                    "(valid: Xposition Yposition Zposition Xrotation Yrotation Zrotation)",
                )
            chans.append(ch)
        rot_count = sum(c.lower() in _ROTATION_CHANNELS for c in chans)
        if rot_count not in (0, 3):
            raise BvhError(tokens.path, count_line, f"joint {name_tok}: {rot_count} rotation channels, need 0 or 3")
        channels.append(tuple(chans))
        while True:
            tok, tok_line = tokens.next()
            upper = tok.upper()
            if upper == "JOINT":
                joint(index)
            elif upper == "END":
                tokens.expect("Site")
                tokens.expect("{")
                end_sites[index] = np.array(offset(f"{name_tok} End Site"))
                tokens.expect("}")
            elif tok == "}":
                return
            else:
                raise BvhError(tokens.path, tok_line, f"joint {name_tok}: unexpected {tok!r}")

    tokens.expect("HIERARCHY")
    tok, line = tokens.next()
    if tok.upper() != "ROOT":
        raise BvhError(tokens.path, line, f"expected ROOT, found {tok!r}")
    joint(-1)
    if tokens.pos < len(tokens.items):
        tok, line = tokens.peek()
        raise BvhError(tokens.path, line, f"unexpected {tok!r} after the root joint (a second ROOT is not supported)")
    return names, parents, offsets, channels, end_sites


def _find_bad_line(path: str, lines: list[str], first_line: int, per_frame: int) -> BvhError:
    """Slow path, only on error: the first data line with a wrong count, a non-number or a value
    beyond MAX_ABS_VALUE."""
    for n, line in enumerate(lines, first_line):
        toks = line.split()
        if not toks:
            continue
        if len(toks) != per_frame:
            return BvhError(path, n, f"frame has {len(toks)} values, the HIERARCHY declares {per_frame} channels")
        for tok in toks:
            try:
                value = float(tok)
            except ValueError:
                return BvhError(path, n, f"not a number: {tok!r}")
            if not np.isfinite(value):
                return BvhError(path, n, f"non-finite value: {tok!r}")
            if abs(value) > MAX_ABS_VALUE:
                return BvhError(path, n, f"value {tok} is beyond the {MAX_ABS_VALUE:g} a BVH value may hold")
    return BvhError(path, None, "malformed MOTION data")


def _parse_motion_header(path: str, lines: list[str], start: int) -> tuple[int, float, int]:
    """lines[start] is the MOTION line; returns (frames, frame_time, index of the first data line)."""
    i = start + 1

    def header(label: str) -> str:
        nonlocal i
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise BvhError(path, i, f"missing '{label}' line after MOTION")
        line = lines[i].strip()
        if not line.lower().replace(" ", "").replace("\t", "").startswith(label.lower().replace(" ", "")):
            raise BvhError(path, i + 1, f"expected '{label}', found {line[:40]!r}")
        i += 1
        return line.split(":", 1)[1].strip() if ":" in line else ""

    frames_txt = header("Frames:")
    try:
        frames = int(frames_txt)
    except ValueError:
        raise BvhError(path, i, f"Frames count is not an integer: {frames_txt!r}") from None
    if frames < 1:
        raise BvhError(path, i, f"Frames: {frames}; a motion needs at least one frame")
    time_txt = header("Frame Time:")
    try:
        frame_time = float(time_txt)
    except ValueError:
        raise BvhError(path, i, f"Frame Time is not a number: {time_txt!r}") from None
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BvhError(path, i, f"Frame Time must be positive, got {time_txt!r}")
    return frames, frame_time, i


def _check_motion(path: str, values: np.ndarray, frames: int, per_frame: int, rows: int | None,
                  body: Callable[[], list[str]], first_data_line: int) -> np.ndarray:
    """The (T, C) data from the parsed values; `rows` is the number of data lines when known
    cheaply (None: count them), `body()` gives the data lines for the slow path of an error."""
    want = frames * per_frame
    # min and max, not isfinite and abs: no temporary the size of the data (NaN fails both).
    if values.size == want and (want == 0 or -MAX_ABS_VALUE <= values.min() and values.max() <= MAX_ABS_VALUE):
        # A line that holds two frames' worth while another holds none would pass the total.
        if rows is None or rows != frames:
            rows = sum(1 for ln in body() if ln.strip())
        if rows == frames:
            return values.reshape(frames, per_frame)
    lines = body()
    bad = _find_bad_line(path, lines, first_data_line, per_frame)
    if bad.line is not None:
        raise bad
    held = sum(1 for ln in lines if ln.strip())
    raise BvhError(path, first_data_line + len(lines) - 1,
                   f"Frames: {frames} declared but the file holds {held} frames of {per_frame} values")


def _fromstring(text: str | bytes) -> np.ndarray:
    with warnings.catch_warnings():
        # fromstring parses in C and stops at the first bad token; any shortfall is checked after.
        warnings.simplefilter("ignore", DeprecationWarning)
        return np.fromstring(text, dtype=np.float64, sep=" ")


def _world_positions(parents: np.ndarray, offsets: np.ndarray, channels: Sequence[Sequence[str]], motion: np.ndarray,
                     chunk: int = 1024) -> np.ndarray:
    """(T, J, 3) world joint positions, `chunk` frames at a time (bounded temporary memory)."""
    out = np.empty((motion.shape[0], len(parents), 3))
    for s in range(0, motion.shape[0], chunk):
        out[s:s + chunk] = _forward_kinematics(parents, offsets, channels, motion[s:s + chunk])[2]
    return out


def _forward_kinematics(parents: np.ndarray, offsets: np.ndarray, channels: Sequence[Sequence[str]],
                        motion: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The file's channels applied to its skeleton: local translations (T, J, 3) and rotations
    (T, J, 3, 3), and their world positions and rotations."""
    frames, joints = motion.shape[0], len(parents)
    local_t = np.broadcast_to(offsets, (frames, joints, 3)).copy()
    local_r = np.broadcast_to(np.eye(3), (frames, joints, 3, 3)).copy()
    by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
    col = 0
    for j, chans in enumerate(channels):
        order = ""
        rot_cols = []
        for c in chans:
            low = c.lower()
            if low in _POSITION_CHANNELS:
                local_t[:, j, _POSITION_CHANNELS[low]] = motion[:, col]
            else:
                order += _ROTATION_CHANNELS[low]
                rot_cols.append(col)
            col += 1
        if order:
            group = by_order.setdefault(order, ([], []))
            group[0].append(j)
            group[1].append(rot_cols)
    # One call per Euler order: files from the wild mostly use a single order throughout.
    for order, (js, cols) in by_order.items():
        angles = np.deg2rad(motion[:, np.array(cols)])  # (T, J_order, 3)
        local_r[:, js] = rot.euler_to_matrix(angles, order)
    world_p, world_r = local_to_world(parents, local_t, local_r)
    return local_t, local_r, world_p, world_r


def _hierarchy_and_header(path: str, lines: list[str]):
    """The skeleton and the MOTION header of a file's leading lines."""
    motion_at = next((n for n, ln in enumerate(lines) if ln.strip().upper() == "MOTION"), None)
    if motion_at is None:
        if not any(ln.strip() for ln in lines):
            raise BvhError(path, None, "empty file")
        raise BvhError(path, len(lines), "no MOTION section")
    tokens = _Tokens(path, lines[:motion_at])
    if not tokens.items:
        raise BvhError(path, 1, "no HIERARCHY section before MOTION")
    skeleton = _parse_hierarchy(tokens)
    frames, frame_time, data_at = _parse_motion_header(path, lines, motion_at)
    return skeleton, frames, frame_time, data_at


def _clip(path: str, skeleton, frame_time: float, data: np.ndarray) -> BvhClip:
    names, parents, offsets, channels, end_sites = skeleton
    parents_a = np.array(parents, dtype=np.int64)
    offsets_a = np.array(offsets, dtype=np.float64)
    return BvhClip(path=path, names=tuple(names), parents=parents_a, offsets=offsets_a, end_sites=end_sites,
                   channels=tuple(channels), frame_time=frame_time, motion=data,
                   world_positions=_world_positions(parents_a, offsets_a, channels, data))


def parse(text: str, path: str = "<string>") -> BvhClip:
    """Parse BVH text; `path` is only used in messages."""
    lines = text.removeprefix("\ufeff").splitlines()
    skeleton, frames, frame_time, data_at = _hierarchy_and_header(path, lines)
    per_frame = sum(len(c) for c in skeleton[3])
    body = lines[data_at:]
    data = _check_motion(path, _fromstring("\n".join(body)), frames, per_frame, None, lambda: body, data_at + 1)
    return _clip(path, skeleton, frame_time, data)


def _decode(raw: bytes) -> str:
    try:
        return raw.decode("utf-8-sig")  # a UTF-8 byte order mark, as some Windows tools write, is dropped
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def read(path: str | os.PathLike) -> BvhClip:
    """Read a .bvh file: its own skeleton and animation with world joint positions.

    The MOTION numbers are parsed from the file's bytes into one array (no decoded copy, no
    list of lines), and the bytes are dropped before the kinematics, so reading takes little
    more memory than the clip it returns (see benchmarks/bench_bvh_read.py).
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            start = f.read(1 << 16)
            if b"\r" in start and b"\n" not in start:  # old Mac line endings (CR only): no line to read by
                return parse(_decode(start + f.read()).replace("\r", "\n"), path)
            skeleton, frames, frame_time, data_at = _read_head(path, f)
            per_frame = sum(len(c) for c in skeleton[3])
            # The MOTION data only, as bytes (no decoded copy, no list of lines), parsed and dropped
            # before the kinematics: the peak stays near the text's size plus the clip's arrays.
            data = _motion_from_bytes(path, f.read(), frames, per_frame, data_at + 1)
    except OSError as e:
        raise BvhError(path, None, f"cannot open: {e.strerror or e}") from None
    return _clip(path, skeleton, frame_time, data)


def _read_head(path: str, f) -> tuple[tuple, int, float, int]:
    """The skeleton and MOTION header of an open .bvh, read from its start a line at a time up
    to the header's last line (Frames, Frame Time); f is left at the first data line."""
    f.seek(0)
    head: list[bytes] = []
    after_motion = -1  # non-blank lines seen since MOTION
    while after_motion < 2:
        line = f.readline()
        if not line:
            break
        head.append(line)
        if after_motion >= 0 and line.strip():
            after_motion += 1
        elif after_motion < 0 and line.strip().upper() == b"MOTION":
            after_motion = 0
    return _hierarchy_and_header(path, _decode(b"".join(head)).splitlines())


def _motion_from_bytes(path: str, numbers: bytes, frames: int, per_frame: int, first_line: int) -> np.ndarray:
    rows = numbers.count(b"\n") + (not numbers.endswith(b"\n"))
    return _check_motion(path, _fromstring(numbers), frames, per_frame, rows, lambda: _decode(numbers).splitlines(),
                         first_line)


class BvhFrames:
    """A BVH file read for chunked work (posegen.streaming): the HIERARCHY and MOTION header
    parsed once, the MOTION numbers parsed a block of lines at a time and kept as float64 in
    a temporary file (`spill`, removed by close()), so memory holds one block, not the file.
    Frames come back as PosedClips of any range (`posed`) or list of frames (`posed_frames`),
    the same values BvhClip.to_posed_clip gives for those frames."""

    def __init__(self, path: str, skeleton, frame_time: float, frames: int, spill: str):
        names, parents, offsets, channels, end_sites = skeleton
        self.path, self.frame_time, self.num_frames, self.spill = path, frame_time, frames, spill
        self.names, self.channels, self.end_sites = tuple(names), tuple(channels), end_sites
        self.parents = np.array(parents, dtype=np.int64)
        self.offsets = np.array(offsets, dtype=np.float64)
        self.per_frame = sum(len(c) for c in self.channels)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def motion(self, start: int, stop: int) -> np.ndarray:
        stop = min(stop, self.num_frames)
        with open(self.spill, "rb") as f:
            data = np.fromfile(f, dtype="<f8", count=(stop - start) * self.per_frame, offset=start * self.per_frame * 8)
        return data.reshape(stop - start, self.per_frame)

    def _clip(self, data: np.ndarray) -> BvhClip:
        return BvhClip(path=self.path, names=self.names, parents=self.parents, offsets=self.offsets,
                       end_sites=self.end_sites, channels=self.channels, frame_time=self.frame_time, motion=data,
                       world_positions=_world_positions(self.parents, self.offsets, self.channels, data))

    def posed(self, start: int, stop: int) -> PosedClip:
        return self._clip(self.motion(start, stop)).to_posed_clip()

    def posed_frames(self, frames: Sequence[int]) -> PosedClip:
        return self._clip(np.concatenate([self.motion(t, t + 1) for t in frames])).to_posed_clip()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            os.unlink(self.spill)


def read_frames(path: str | os.PathLike, spill_dir: str, block_bytes: int = 8 << 20) -> BvhFrames:
    """Read a .bvh file for chunked work (BvhFrames): the MOTION section `block_bytes` of lines
    at a time, each block checked as read() checks the whole (errors name the file and line;
    the same messages), its numbers spilled into a temporary file in `spill_dir`."""
    import tempfile

    path = os.fspath(path)
    fd, spill = tempfile.mkstemp(prefix=".posegen-frames.", suffix=".partial", dir=spill_dir)
    try:
        with open(path, "rb") as f, os.fdopen(fd, "wb") as out:
            start = f.read(1 << 16)
            if b"\r" in start and b"\n" not in start:  # old Mac line endings: read whole, as read() does
                clip = parse(_decode(start + f.read()).replace("\r", "\n"), path)
                out.write(np.ascontiguousarray(clip.motion, dtype="<f8").tobytes())
                skeleton = (clip.names, clip.parents.tolist(), clip.offsets.tolist(), clip.channels, clip.end_sites)
                return BvhFrames(path, skeleton, clip.frame_time, clip.num_frames, spill)
            skeleton, frames, frame_time, data_at = _read_head(path, f)
            per_frame = sum(len(c) for c in skeleton[3])
            line_no, held = data_at + 1, 0  # the block's first line, the frames read so far
            while True:
                block = f.readlines(block_bytes)
                if not block:
                    break
                numbers = b"".join(block)
                values = _fromstring(numbers)
                rows = sum(1 for ln in block if ln.strip())
                if not (values.size == rows * per_frame
                        and (values.size == 0 or -MAX_ABS_VALUE <= values.min() and values.max() <= MAX_ABS_VALUE)):
                    text = _decode(numbers).splitlines()
                    bad = _find_bad_line(path, text, line_no, per_frame)
                    if bad.line is not None:
                        raise bad
                    raise BvhError(path, line_no, "malformed MOTION data")
                held += rows
                if held <= frames:
                    out.write(values.astype("<f8", copy=False).tobytes())
                line_no += len(block)
            if held != frames:
                raise BvhError(path, line_no - 1,
                               f"Frames: {frames} declared but the file holds {held} frames of {per_frame} values")
    except OSError as e:
        with contextlib.suppress(OSError):
            os.unlink(spill)
        raise BvhError(path, None, f"cannot open: {e.strerror or e}") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(spill)
        raise
    return BvhFrames(path, skeleton, frame_time, frames, spill)
