"""Retargeting a long clip a chunk of frames at a time (bounded memory): what `posegen convert`
of a big BVH uses (posegen.streaming). Numpy only, like posegen_core, whose retargeting it
follows; it lives beside the command line, out of the Blender add-on's zip, which converts no
big files.

retarget.to_smpl24 takes whole-clip arrays; most of its work is per frame, but some decisions
look at every frame. Here those are made in passes over the clip's frames, each pass holding
one chunk, with the same arithmetic as the in-memory path (equal to float rounding, tested in
tests/test_streaming.py):

1. the joint map (detected from the names and, as in memory, the whole clip's joint positions:
   only the (T, J, 3) positions are held for it, then dropped), which mapped joints sit on their
   parent or mirror (the largest distance over all frames), the lowest point of every axis;
2. the up axis (the mean head-over-feet vector), each ankle's lowest frame, frame 0's legs;
3. the joints the clip lacks (placed from frame 0 or the foot's lowest frame, carried by their
   holder joint in every frame), whether frame 0 is a reference pose (the median frame step);
4. the scale (mean chain lengths), the canonical facing (from the first kept frame), the lift of
   a clip without root positions (the lowest point over all frames);
5. the rig's rest (mean bone lengths and branch shapes over all frames);
6. the rig rotations and joints, chunk by chunk, to the writer.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from typing import Any, Protocol

import numpy as np

from posegen_core.geometry import lie as lie_mod
from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS, JOINT_NAMES, NUM_JOINTS, PARENTS
from posegen_core.motion import retarget as rt

J = {n: k for k, n in enumerate(JOINT_NAMES)}


class FrameSource(Protocol):
    """A clip whose frames come in ranges (exporters.bvh.reader.BvhFrames)."""

    path: str
    names: tuple[str, ...]
    num_frames: int

    @property
    def fps(self) -> float: ...

    def posed(self, start: int, stop: int) -> rt.PosedClip: ...

    def posed_frames(self, frames: Sequence[int]) -> rt.PosedClip: ...


@dataclasses.dataclass
class _Attach:
    """SMPL joint j carried by clip joint `holder` at `local` from SMPL joint `base` (retarget._attach)."""
    j: int
    holder: int
    base: int
    local: np.ndarray


@dataclasses.dataclass
class _Hand:
    j: int
    wrist_clip: int
    wrist: int
    length: float
    forearm_rest: np.ndarray


class ChunkedRetarget:
    """The decisions of retarget.to_smpl24 for a FrameSource, and its joints chunk by chunk."""

    def __init__(self, source: FrameSource, options: rt.RetargetOptions | None = None, chunk: int = 4096):
        self.source, self.chunk = source, max(1, int(chunk))
        opts = options or rt.RetargetOptions()
        self._decide(opts)

    # -- the per-frame steps, given the decisions -------------------------------------------
    def _ranges(self) -> Iterator[tuple[int, int]]:
        for s in range(0, self.source.num_frames, self.chunk):
            yield s, min(s + self.chunk, self.source.num_frames)

    def _mapped(self, clip: rt.PosedClip) -> np.ndarray:
        out = np.zeros((clip.num_frames, NUM_JOINTS, 3))
        for smpl, i in self.index.items():
            out[:, J[smpl]] = clip.world_positions[:, i]
        return out

    def _filled(self, clip: rt.PosedClip) -> np.ndarray:
        out = self._mapped(clip)
        for j, child in self.fill:
            parent = PARENTS[j]
            own, nxt = np.linalg.norm(DEFAULT_REST_OFFSETS[j]), np.linalg.norm(DEFAULT_REST_OFFSETS[child])
            out[:, j] = out[:, parent] + own / (own + nxt) * (out[:, child] - out[:, parent])
        return out

    def _inferred(self, clip: rt.PosedClip) -> np.ndarray:
        out = self._filled(clip)
        self._apply_infer(out, clip)
        return out

    def _apply_infer(self, out: np.ndarray, clip: rt.PosedClip) -> None:
        for step in self.infer_steps:
            if isinstance(step, _Attach):
                rot = clip.world_rotations[:, step.holder]
                out[:, step.j] = out[:, step.base] + np.einsum("tij,j->ti", rot, step.local)
            else:
                direction = np.einsum("tij,j->ti", clip.world_rotations[:, step.wrist_clip], step.forearm_rest)
                out[:, step.j] = out[:, step.wrist] + step.length * direction

    def _placed(self, out: np.ndarray, start: int) -> np.ndarray:
        """Frames [start, start + len(out)) of the inferred joints to the final (Y-up metres) joints."""
        if self.dropped:
            out = out[1:] if start == 0 else out
        out = out @ rt._TO_Y_UP[self.up].T
        return out

    def _final(self, out: np.ndarray, start: int) -> np.ndarray:
        out = self._placed(out, start) * self.scale @ self.facing.T
        out[..., [0, 2]] -= self.shift
        if self.lifted:
            out[..., 1] += self.lifted
        return out

    def joints(self) -> Iterator[np.ndarray]:
        """The final SMPL joints (T', 24, 3), a chunk at a time."""
        for s, e in self._ranges():
            out = self._final(self._inferred(self.source.posed(s, e)), s)
            if len(out):
                yield out

    # -- the decisions --------------------------------------------------------------------
    def _decide(self, opts: rt.RetargetOptions) -> None:
        src = self.source
        first = src.posed(0, 1)
        names = list(first.names)
        joint_map = opts.joint_map
        if joint_map is None:
            # The whole clip's positions, as the in-memory detection sees them (filled in place: no
            # list of chunks beside the array).
            positions = np.empty((src.num_frames,) + first.world_positions.shape[1:])
            for s, e in self._ranges():
                positions[s:e] = src.posed(s, e).world_positions
            whole = dataclasses.replace(first, world_positions=positions, world_rotations=np.zeros((0,)))
            joint_map = rt._most_rigid_map(whole, rt.detect_joint_map(names, src.path, first.parents, positions))
            del positions, whole
        joint_map = dict(joint_map)
        unknown = sorted(set(joint_map) - set(JOINT_NAMES))
        if unknown:
            raise rt.RetargetError(f"joint_map names unknown SMPL joints {unknown}; valid: {', '.join(JOINT_NAMES)}")
        up = str(opts.up).lower()
        if up not in rt.UP_AXES:
            raise rt.RetargetError(f"unknown up axis {up!r}; valid: {', '.join(rt.UP_AXES)}")
        scale = opts.scale
        if scale is not None and not (np.isfinite(scale) and scale > 0):
            raise rt.RetargetError(f"scale must be a positive number of metres per file unit, got {scale!r}")
        by_plain = {rt._plain(n): i for i, n in enumerate(names)}
        index: dict[str, int] = {}
        for smpl in JOINT_NAMES:
            name = joint_map.get(smpl)
            if name is not None and rt._plain(name) in by_plain:
                index[smpl] = by_plain[rt._plain(name)]
            elif smpl in rt.REQUIRED_CLIP_JOINTS:
                raise rt.RetargetError(f"{src.path}: joint {name or '(unmapped)'!r} for SMPL {smpl} not in the file")
        if "neck" not in index and "head" not in index:
            raise rt.RetargetError(f"{src.path}: the joint map names neither a neck nor a head joint")
        self.index = index
        self.fill: list[tuple[int, int]] = []
        self.infer_steps: list[_Attach | _Hand] = []
        self.dropped, self.lifted = False, 0.0

        # Pass 1: coincident joints (retarget._fill_coincident), each axis's lowest point.
        out0 = self._mapped(first)
        size = float(np.ptp(out0[0], axis=0).max()) or 1.0

        def mirror_of(name: str) -> str:
            return name.replace("left_", "right_") if name.startswith("left_") else name.replace("right_", "left_")

        pairs = sorted({(j, PARENTS[j]) for j, n in enumerate(JOINT_NAMES) if j and n in index}
                       | {(j, J[mirror_of(n)]) for j, n in enumerate(JOINT_NAMES)
                          if j and n in index and mirror_of(n) != n and mirror_of(n) in index})
        far = dict.fromkeys(pairs, -np.inf)
        low, high = np.full(3, np.inf), np.full(3, -np.inf)
        for s, e in self._ranges():
            clip = src.posed(s, e)
            out = self._mapped(clip)
            for a, b in pairs:
                far[a, b] = max(far[a, b], float(np.linalg.norm(out[:, a] - out[:, b], axis=-1).max()))
            flat = clip.world_positions.reshape(-1, 3)
            low, high = np.minimum(low, flat.min(axis=0)), np.maximum(high, flat.max(axis=0))

        def apart(a: int, b: int) -> bool:
            return bool(far[a, b] > 1e-6 * size)

        def on_mirror(name: str) -> bool:
            m = mirror_of(name)
            return m != name and m in index and not apart(J[name], J[m])

        fill = [j for j, name in enumerate(JOINT_NAMES) if j and name in index and (not apart(j, PARENTS[j]) or on_mirror(name))]
        for j in fill:
            children = [c for c in range(NUM_JOINTS) if PARENTS[c] == j]
            if not children:
                del index[JOINT_NAMES[j]]
                continue
            self.fill.append((j, children[0]))
        mapped = set(index)  # after the leaves on their parent are dropped, as in memory

        # Pass 2: the up axis, the ankles' lowest frames.
        heads = np.zeros(3)
        ankle_min: dict[tuple[int, int], tuple[float, int]] = {}
        for s, e in self._ranges():
            out = self._filled(src.posed(s, e))
            v = out[:, J["head"]] - out[:, [J["left_ankle"], J["right_ankle"]]].mean(axis=1)
            heads += v.sum(axis=0)
            for side in rt._SIDES:
                ankle_at = out[:, J[f"{side}_ankle"]]
                for axis in range(3):
                    for sign in (1, -1):
                        h = sign * ankle_at[:, axis]
                        t = int(np.argmin(h))
                        key = (J[f"{side}_ankle"], axis * 2 + (sign < 0))
                        if key not in ankle_min or h[t] < ankle_min[key][0]:
                            ankle_min[key] = (float(h[t]), s + t)

        def up_of(v: np.ndarray) -> str:
            axis = int(np.argmax(np.abs(v)))
            return ("-" if v[axis] < 0 else "") + "xyz"[axis]

        file_up = up_of(heads / src.num_frames) if up == "auto" else up
        up_vec = rt._TO_Y_UP[file_up][1]
        axis, sign = int(np.argmax(np.abs(up_vec))), int(np.sign(up_vec[int(np.argmax(np.abs(up_vec)))]))

        # Pass 3 decisions: the inferred joints (retarget._infer_missing), from frame 0 and the
        # feet's lowest frames.
        self._plan_infer(index, up_vec, axis, sign, low, high, ankle_min)
        inferred = [n for n in JOINT_NAMES if n not in mapped]
        steps: list[np.ndarray] = []
        prev: np.ndarray | None = None
        later_heads = np.zeros(3)
        firsts: list[np.ndarray] = []
        for s, e in self._ranges():
            out = self._inferred(src.posed(s, e))
            if len(firsts) < 2:
                firsts += [f for f in out[:2 - len(firsts)]]
            both = out if prev is None else np.concatenate([prev[None], out])
            steps.append(np.linalg.norm(np.diff(both, axis=0), axis=-1).max(axis=-1))
            prev = out[-1].copy()
            v = out[:, J["head"]] - out[:, [J["left_ankle"], J["right_ankle"]]].mean(axis=1)
            later_heads += v[1:].sum(axis=0) if s == 0 else v.sum(axis=0)
        step = np.concatenate(steps) if steps else np.zeros(0)
        if not opts.keep_first_frame and src.num_frames >= 4:
            size1 = float(np.ptp(firsts[1], axis=0).max()) or 1.0
            later = float(np.median(step[1:]))
            self.dropped = bool(step[0] > 0.1 * size1 and step[0] > 8 * max(later, 1e-9))
        if self.dropped and up == "auto":
            file_up = up_of(later_heads / (src.num_frames - 1))
        self.up = file_up

        # Pass 4: the scale, the facing, the lift.
        kept0 = firsts[1] if self.dropped else firsts[0]
        count = src.num_frames - int(self.dropped)
        chain_sums: dict[tuple[int, int], float] = {}
        bones = [(J[a], J[b]) for c in rt._BODY_CHAINS for a, b in zip(c, c[1:])]
        lowest = np.inf
        for s, e in self._ranges():
            out = self._placed(self._inferred(src.posed(s, e)), s)
            for a, b in bones:
                chain_sums[a, b] = chain_sums.get((a, b), 0.0) + float(np.linalg.norm(out[:, b] - out[:, a], axis=-1).sum())
            if len(out):
                lowest = min(lowest, float(out[..., 1].min()))
        if scale is None:
            rest = rt.rest_joint_positions(DEFAULT_REST_OFFSETS)[None]
            ours = sum(chain_sums[a, b] / count for a, b in bones)
            if not ours > 0:
                raise rt.RetargetError("the skeleton's legs and spine have no length; cannot tell its units (pass scale=)")
            ratio = sum(rt.chain_length(rest, c) for c in rt._BODY_CHAINS) / ours
            unit = min(rt.KNOWN_UNITS.values(), key=lambda u: abs(np.log(u / ratio)))
            scale = unit if abs(np.log(unit / ratio)) < np.log(1.25) else ratio
        self.scale = float(scale)
        j0 = (kept0[None] @ rt._TO_Y_UP[file_up].T) * self.scale
        across = j0[0, 1] - j0[0, 2] + j0[0, 16] - j0[0, 17]
        forward = np.cross(across, [0.0, 1.0, 0.0])
        angle = np.arctan2(forward[0], forward[2])
        c, s_ = np.cos(-angle), np.sin(-angle)
        self.facing = np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]])
        self.shift = (j0 @ self.facing.T)[0, 0, [0, 2]].copy()
        if not first.root_placed:
            self.lifted = -float(lowest * self.scale)
        self.count = count
        named = {smpl: names[index[smpl]] for smpl in JOINT_NAMES if smpl in mapped and smpl in index}
        self.decided: dict[str, Any] = {
            "joint_map": named, "inferred": inferred, "scale": self.scale, "up": file_up,
            "dropped_first_frame": self.dropped, "lifted_to_floor_m": self.lifted}

    def _plan_infer(self, index: dict[str, int], up: np.ndarray, axis: int, sign: int, low: np.ndarray,
                    high: np.ndarray, ankle_min: dict[tuple[int, int], tuple[float, int]]) -> None:
        """retarget._infer_missing as steps: each made-up joint's holder and offset."""
        src = self.source
        first = src.posed(0, 1)
        out0 = self._filled(first)
        steps = self.infer_steps

        def attach(j: int, holder: int, at: np.ndarray, base: int, frame: np.ndarray, clip: rt.PosedClip) -> None:
            local = clip.world_rotations[0, holder].T @ (at - frame[0, base])
            steps.append(_Attach(j, holder, base, local))

        found = [n for n in rt._TRUNK if n in index]
        for a, b in zip(found, found[1:]):
            ia, ib = rt._TRUNK.index(a), rt._TRUNK.index(b)
            for k in range(ia + 1, ib):
                f = (k - ia) / (ib - ia)
                at = out0[0, J[a]] + f * (out0[0, J[b]] - out0[0, J[a]])
                attach(J[rt._TRUNK[k]], index[a], at, J[a], out0, first)
                out0 = self._filled(first)
                self._apply_infer(out0, first)
        top = found[-1]
        for k in range(rt._TRUNK.index(top) + 1, len(rt._TRUNK)):
            below = found[-2] if len(found) > 1 else "pelvis"
            at = out0[0, J[top]] + 0.5 * (out0[0, J[top]] - out0[0, J[below]])
            attach(J[rt._TRUNK[k]], index[top], at, J[top], out0, first)
            out0 = self._filled(first)
            self._apply_infer(out0, first)
        for side in rt._SIDES:
            collar, shoulder = J[f"{side}_collar"], J[f"{side}_shoulder"]
            if f"{side}_collar" not in index:
                at = 0.5 * (out0[0, J["spine3"]] + out0[0, shoulder])
                holder = "spine3" if "spine3" in index else found[0]
                attach(collar, index[holder], at, J["spine3"], out0, first)
                out0 = self._filled(first)
                self._apply_infer(out0, first)
            if f"{side}_hand" not in index:
                wrist_i = index[f"{side}_wrist"]
                wrist, elbow = out0[0, J[f"{side}_wrist"]], out0[0, J[f"{side}_elbow"]]
                forearm_rest = rt._unit(first.rest_bones[wrist_i])
                length = rt.HAND_LENGTH_RATIO * np.linalg.norm(wrist - elbow)
                steps.append(_Hand(J[f"{side}_hand"], wrist_i, J[f"{side}_wrist"], float(length), forearm_rest))
                out0 = self._filled(first)
                self._apply_infer(out0, first)
        if "left_foot" in index and "right_foot" in index:
            return
        floor = float(sign * (low[axis] if sign > 0 else high[axis]))
        leg = float(np.mean([rt.chain_length(out0[:1], c) for c in rt.LEG_CHAINS]))
        key = axis * 2 + (sign < 0)
        lowest_ankle = float(min(ankle_min[J[f"{s}_ankle"], key][0] for s in rt._SIDES))
        if lowest_ankle - floor < 0.02 * leg:
            floor = lowest_ankle - rt.ANKLE_HEIGHT_RATIO * leg
        foot_length = rt.FOOT_LENGTH_RATIO * leg
        children = rt._children(first)
        for side in rt._SIDES:
            if f"{side}_foot" in index:
                continue
            ankle, ankle_i = J[f"{side}_ankle"], index[f"{side}_ankle"]
            t = ankle_min[ankle, key][1]
            clip = src.posed_frames([t])
            frame = self._filled(clip)
            self._apply_infer(frame, clip)
            a = frame[0, ankle]
            direction = None
            for c in children.get(ankle_i, []):
                d = clip.world_positions[0, c] - a
                flat = d - (d @ up) * up
                if np.linalg.norm(flat) > 0.5 * np.linalg.norm(d) > 0:
                    direction = rt._unit(flat)
                    break
            if direction is None:
                across = frame[0, J["left_hip"]] - frame[0, J["right_hip"]]
                direction = rt._unit(np.cross(across, up))
            drop = float(np.clip(a @ up - floor, 0.0, 0.9 * foot_length))
            at = a + np.sqrt(foot_length**2 - drop**2) * direction - drop * up
            local = clip.world_rotations[0, ankle_i].T @ (at - frame[0, ankle])
            steps.append(_Attach(J[f"{side}_foot"], ankle_i, ankle, local))


@dataclasses.dataclass
class RigChunk:
    root_translation: np.ndarray  # (n, 3)
    local_quat_wxyz: np.ndarray  # (n, 24, 4)
    joints: np.ndarray  # (n, 24, 3)


class ChunkedMotion:
    """retarget.to_smpl24 of a FrameSource as Motion.from_joints would build it, a chunk at a
    time: rest_offsets and fps at once, the rig's chunks from chunks(), and metadata (with
    fit_error_m) complete once chunks() has run to the end."""

    def __init__(self, source: FrameSource, options: rt.RetargetOptions | None = None, chunk: int = 4096):
        self.retarget = ChunkedRetarget(source, options, chunk)
        self.fps = float(source.fps)
        self.num_frames = self.retarget.count
        self.action: str | None = None
        self.style: str | None = None
        # Pass 5: the rig's rest (lie.rest_offsets_from_joints: means over every frame).
        lengths = np.zeros(NUM_JOINTS)
        branch = {k: np.zeros((3, 3)) for k in lie_mod.BRANCH_FRAMES}
        for joints in self.retarget.joints():
            offsets = joints - joints[:, PARENTS.clip(min=0), :]
            lengths += np.linalg.norm(offsets, axis=-1).sum(axis=0)
            for k, (left, right, up) in lie_mod.BRANCH_FRAMES.items():
                rel = offsets[:, (left, right, up), :]
                frame = lie_mod._branch_frame(rel[:, 0], rel[:, 1], rel[:, 2])
                branch[k] += np.einsum("tji,tkj->tki", frame, rel).sum(axis=0)
        n = self.num_frames
        template = DEFAULT_REST_OFFSETS
        rest = template / np.maximum(np.linalg.norm(template, axis=-1, keepdims=True), 1e-12) * (lengths / n)[:, None]
        rest[0] = 0.0
        for k, (left, right, up) in lie_mod.BRANCH_FRAMES.items():
            rest[[left, right, up]] = branch[k] / n
        self.rest_offsets = rest
        self.fit_error = 0.0
        self.metadata: dict[str, Any] = {"source": source.path, "retarget": self.retarget.decided}

    def chunks(self) -> Iterator[RigChunk]:
        """Pass 6: the rig, as Motion.from_joints fits it, chunk by chunk."""
        self.fit_error = 0.0
        for joints in self.retarget.joints():
            quats, fitted = lie_mod.fit_rig(joints, self.rest_offsets)
            self.fit_error = max(self.fit_error, float(np.linalg.norm(fitted - joints, axis=-1).max()))
            yield RigChunk(fitted[:, 0].copy(), quats, fitted)
        self.metadata["fit_error_m"] = self.fit_error
