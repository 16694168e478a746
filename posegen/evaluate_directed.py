"""Directed motion measured against the goals of docs/directed.md: paths, long motions,
loops and given poses, through the pipeline every front end calls, with the bundled model (or
any model folder) against its own training windows' measures (../shared, cached by
train.data). `posegen eval --protocol directed` writes them as a report;
benchmarks/bench_directed.py adds what the options cost in time. Each row: {benchmark, value,
unit, baseline, baseline_value, ratio, goal}.
"""
from __future__ import annotations

import os

import numpy as np

from posegen import pipeline
from posegen.formats import read_motions
from posegen.train import data as data_mod
from posegen.train import metrics, monitor
from posegen_core.motion import directing

SEEDS = 8
PATHS = {
    "straight 8 m": [[0.0, 0.0], [0.0, 8.0]],
    "S-curve": [[0.0, 0.0], [1.0, 2.0], [-1.0, 4.0], [1.0, 6.0], [0.0, 8.0]],
    "90-degree corner": [[0.0, 0.0], [0.0, 4.0], [4.0, 4.0]],
    "circle r 1.5 m": [[1.5 * np.sin(a), 1.5 - 1.5 * np.cos(a)] for a in np.linspace(0.0, 2 * np.pi, 65)],
}


def row(name: str, value: float, unit: str, baseline: str = "-", baseline_value: float | None = None,
         goal: str = "-") -> dict:
    ratio = value / baseline_value if baseline_value else None
    return {"benchmark": name, "value": value, "unit": unit, "baseline": baseline, "baseline_value": baseline_value,
            "ratio": ratio, "goal": goal}


def data_measures(gen, data: str | None = None):
    """{action: measures of its training windows}, and each action's 99th percentile of joint
    speed; data: a dataset name or folder to measure instead of the model's own (a test's sample)."""
    settings = gen.card["training"]["settings"]
    windows = data_mod.load_or_build(data or settings["data"], log=None,
                                     min_clips=1 if data else settings.get("min_clips", 1))
    train = windows.subset("train")
    measures = monitor.window_measures(windows, train, [a for a in gen.actions if a in windows.actions])
    speed_p99, pelvis = {}, {}
    for a, action in enumerate(windows.actions):
        j = windows.joints[train[windows.action[train] == a]][:300]
        speed_p99[action] = float(np.percentile(np.linalg.norm(np.diff(j, axis=1), axis=-1) * windows.fps, 99))
        pelvis[action] = float(j[:, :, 0, 1].mean())
    return measures, speed_p99, pelvis


def _path_rows(gen, model, data, seeds) -> list[dict]:
    rows = []
    for action in [a for a in ("walk", "run") if a in gen.actions]:
        for name, waypoints in PATHS.items():
            path = directing.make_path(waypoints)
            mean_d, max_d, end_d, face, swing, steps, slide = [], [], [], [], [], [], []
            for seed in range(seeds):
                (m,) = pipeline.generate(pipeline.Request.make(model=model, action=action, path=np.array(waypoints), seed=seed))
                d = path.distance_to(m.root_translation[:, [0, 2]])
                mean_d.append(d.mean())
                max_d.append(d.max())
                end_d.append(np.linalg.norm(m.root_translation[-1, [0, 2]] - path.points[-1]))
                _, tangent = path.at(directing.travel(m)[1] * path.length / directing.travel(m)[1][-1])
                face.append(np.degrees(np.abs(np.angle(np.exp(1j * (directing.facing(m) - tangent))))).mean())
                windows = _windows(m.joints)
                swing.append(metrics.leg_swing(windows))
                steps.append(metrics.steps_per_window(windows))
                slide.append(metrics.foot_skating(m.joints[None], m.fps))
            ref = data[action]
            rows += [
                row(f"path {action}, {name}: pelvis to path, mean / max over {seeds} seeds", float(np.mean(mean_d) * 100),
                     "cm", "the worst seed's max (cm)", float(np.max(max_d) * 100), "mean <= 5, max <= 15"),
                row(f"path {action}, {name}: end reached", float(np.max(end_d) * 100), "cm", goal="<= 10"),
                row(f"path {action}, {name}: facing off the tangent, mean", float(np.mean(face)), "deg", goal="<= 15"),
                row(f"path {action}, {name}: leg swing", float(np.mean(swing)), "m", "data", ref["leg_swing"], "0.7-1.3x"),
                row(f"path {action}, {name}: steps / 3 s", float(np.mean(steps)), "", "data", ref["steps"], "0.7-1.3x"),
                row(f"path {action}, {name}: foot skating (foot lock on)", float(np.mean(slide)), "m/s", "data",
                     ref["foot_skating"], "<= 1x"),
            ]
    return rows


def _duration_rows(gen, model, data, pelvis, seeds) -> list[dict]:
    rows = []
    for action in [a for a in ("walk", "run") if a in gen.actions]:
        motions = pipeline.generate(pipeline.Request.make(model=model, action=action, seconds=60.0, count=seeds, foot_lock=False))
        last = np.stack([m.joints[-60:] for m in motions])
        ref = data[action]
        turn = [abs(np.degrees(directing.facing(m)[-1] - directing.facing(m)[0])) for m in motions]
        rows += [
            row(f"60 s {action}: leg swing, last 3 s", metrics.leg_swing(last), "m", "data", ref["leg_swing"], "0.7-1.3x"),
            row(f"60 s {action}: steps, last 3 s", metrics.steps_per_window(last), "", "data", ref["steps"], "0.7-1.3x"),
            row(f"60 s {action}: pelvis height, last 3 s", float(last[:, :, 0, 1].mean()), "m", "data", pelvis[action],
                 "0.7-1.3x"),
            row(f"60 s {action}: turn over 60 s, worst of {seeds}", float(np.max(turn)), "deg",
                 goal="< 45 (walk)" if action == "walk" else "-"),
        ]
    return rows


def _loop_rows(gen, model, data, seeds) -> list[dict]:
    rows = []
    for action, in_place in [(a, p) for a in ("walk", "run", "wave-right-hand") if a in gen.actions for p in (False, True)]:
        motions = pipeline.generate(pipeline.Request.make(model=model, action=action, loop=True, in_place=in_place, count=seeds,
                                                          foot_lock=False))
        seams = [directing.seam_jumps(m) for m in motions]
        label = f"loop {action}{' in place' if in_place else ''}"
        rows += [row(f"{label}: seam jump in position, worst of {seeds}", max(s["position"] for s in seams),
                      "x median step", goal="<= 1.5"),
                 row(f"{label}: seam jump in velocity, worst of {seeds}", max(s["velocity"] for s in seams),
                      "x median change", goal="<= 1.5")]
        if not in_place:
            windows = np.concatenate([_windows(_played(m, 5)) for m in motions])
            rows.append(row(f"{label}: played 5 times, leg swing", metrics.leg_swing(windows), "m", "data",
                             data[action]["leg_swing"], "0.7-1.3x"))
    return rows


def _windows(joints: np.ndarray, frames: int = 60) -> np.ndarray:
    """(T, 24, 3) -> (T // frames, frames, 24, 3): the measures' 3-second windows; a motion
    shorter than one (a fast run along an 8 m path: 58 frames) is one window of its own length,
    not none (its measures would be the mean of nothing)."""
    if len(joints) < frames:
        return joints[None]
    return joints[: (len(joints) // frames) * frames].reshape(-1, frames, 24, 3)


def _played(motion, times: int) -> np.ndarray:
    """(T * times, 24, 3) the loop played `times` times, each cycle moved on by its travel."""
    shift = np.zeros(3)
    shift[[0, 2]] = motion.metadata["loop_travel_m"]
    return np.concatenate([motion.joints + k * shift for k in range(times)])


def _pose_rows(gen, model, speed_p99, seeds) -> list[dict]:
    wild = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "data", "wild")
    source = os.path.join(wild, "cmu_07_01_walk_excerpt.bvh")
    clip = read_motions(source)[0]
    rows = []
    for action in [a for a in ("walk", "wave-right-hand") if a in gen.actions]:
        first_err, last_err, pop_start, pop_end = [], [], [], []
        for seed in range(seeds):
            (m,) = pipeline.generate(pipeline.Request.make(model=model, action=action, seed=seed, from_pose=f"{source}:-1",
                                                           to_pose=f"{source}:0", foot_lock=False))
            rel = lambda j: j - j[0]
            first_err.append(np.linalg.norm(rel(m.joints[0]) - rel(clip.joints[-1]), axis=-1).max())
            last_err.append(np.linalg.norm(rel(m.joints[-1]) - rel(clip.joints[0]), axis=-1).max())
            speed = np.linalg.norm(np.diff(m.joints, axis=0), axis=-1).max(axis=1) * m.fps
            pop_start.append(speed[:10].max())
            pop_end.append(speed[-10:].max())
        rows += [
            row(f"{action} from and to CMU walk poses: first frame, worst joint of {seeds}", float(np.max(first_err) * 100),
                 "cm", goal="<= 1"),
            row(f"{action} from and to CMU walk poses: last frame, worst joint", float(np.max(last_err) * 100), "cm",
                 goal="<= 2"),
            row(f"{action}: fastest joint in the 10 frames after the given pose", float(np.max(pop_start)), "m/s",
                 "data's 99th percentile", speed_p99[action], "<= 1x"),
            row(f"{action}: fastest joint in the 10 frames before the given pose", float(np.max(pop_end)), "m/s",
                 "data's 99th percentile", speed_p99[action], "<= 1x"),
        ]
    return rows


def measure(model: str | None = None, data: str | None = None, seeds: int = SEEDS) -> list[dict]:
    """Every directed-motion row for a model folder (None: the bundled model), `seeds` motions
    per row; data: see data_measures. About half a minute at 8 seeds."""
    gen = pipeline.generator(model)
    reference, speed_p99, pelvis = data_measures(gen, data)
    return (_path_rows(gen, model, reference, seeds) + _duration_rows(gen, model, reference, pelvis, seeds)
            + _loop_rows(gen, model, reference, seeds) + _pose_rows(gen, model, speed_p99, seeds))


def markdown_table(rows: list[dict]) -> str:
    """The rows as a Markdown table (the benchmarks' layout)."""
    fmt = lambda v: "-" if v is None else f"{v:.3g}" if isinstance(v, float) else str(v)
    lines = ["| measure | value | unit | baseline | baseline value | ratio | goal |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['benchmark']} | {fmt(r['value'])} | {r['unit']} | {r['baseline']} | {fmt(r['baseline_value'])} | "
              f"{fmt(r['ratio']) + 'x' if r['ratio'] is not None else '-'} | {r['goal']} |" for r in rows]
    return "\n".join(lines) + "\n"


def write_report(rows: list[dict], folder: str, model: str | None, command: str, seeds: int = SEEDS) -> list[str]:
    """reports FOLDER/directed.json and .md (atomically); the paths written."""
    import json

    from posegen_core._io import atomic_write

    os.makedirs(folder, exist_ok=True)
    name = pipeline.generator(model).card.get("name", "posegen")
    paths = [os.path.join(folder, "directed.json"), os.path.join(folder, "directed.md")]
    with atomic_write(paths[0]) as f:
        f.write((json.dumps({"model": name, "command": command, "seeds": seeds, "rows": rows}, indent=2) + "\n").encode())
    with atomic_write(paths[1]) as f:
        f.write((f"# Directed motion: {name}\n\n`{command}`, {seeds} seeds per row\n\n" + markdown_table(rows)).encode())
    return paths
