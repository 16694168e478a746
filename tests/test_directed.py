"""Directed motion (posegen_core.motion.directing through posegen.pipeline and the CLI): paths, long
motions, loops, in place, given poses, and bad input. The goals' full measurement, over more
seeds and the data's own measures, is benchmarks/bench_directed.py."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from posegen.train import metrics

from posegen import pipeline
from posegen_core.motion import directing
from posegen_core.motion.directing import DirectionError

WILD = os.path.join(os.path.dirname(__file__), "data", "wild")
CMU_WALK = os.path.join(WILD, "cmu_07_01_walk_excerpt.bvh")


def generate(**values):
    return pipeline.generate(pipeline.Request.make(**values))


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "posegen.cli", *args], capture_output=True, text=True)


# ---------------------------------------------------------------- paths

def test_a_path_is_smoothed_with_its_ends_held_and_a_closed_path_stays_closed():
    corner = directing.make_path([[0, 0], [0, 4], [4, 4]])
    assert np.allclose(corner.points[0], [0, 0]) and np.allclose(corner.points[-1], [4, 4])
    assert 7.8 < corner.length < 8.0  # the corner rounded: a little under the polyline's 8 m
    apex = np.linalg.norm(corner.points - [0, 4], axis=1).min()
    assert 0.02 < apex < 0.15  # cut, but by centimetres
    circle = directing.make_path([[1.5 * np.sin(a), 1.5 - 1.5 * np.cos(a)] for a in np.linspace(0, 2 * np.pi, 33)])
    radius = np.linalg.norm(circle.points - [0, 1.5], axis=1)
    assert np.abs(radius - 1.5).max() < 0.05 and np.allclose(circle.points[0], circle.points[-1])
    headings = np.degrees(circle.tangent_heading)
    assert abs(headings[-1] - headings[0] + 360) < 5 and (np.diff(headings) <= 1e-6).all()  # once round, always right


@pytest.mark.parametrize("waypoints, message", [
    ([[0, 0]], "at least two waypoints, got 1"),
    ([[0, 0], [np.nan, 1]], "waypoint 1 is not a finite number"),
    ([[0, 0], [20000, 0]], "waypoint 1 lies beyond 10 km"),
    ([[0, 0, 0], [1, 1, 1]], "pairs"),
    ([[1, 1], [1, 1]], "all waypoints are the same point"),
])
def test_bad_waypoints_are_refused_by_name(waypoints, message):
    with pytest.raises(DirectionError, match=message):
        directing.make_path(waypoints)


@pytest.mark.parametrize("waypoints", [[[0, 0], [0, 6]], [[0, 0], [0, 3], [3, 3]], [[0, 0], [1, 2], [-1, 4], [0, 6]]])
def test_a_walk_follows_its_path_facing_along_it_and_keeps_stepping(waypoints):
    path = directing.make_path(waypoints)
    for seed in range(3):
        (m,) = generate(action="walk", path=np.array(waypoints, float), seed=seed)
        distance = path.distance_to(m.root_translation[:, [0, 2]])
        assert distance.mean() < 0.05 and distance.max() < 0.15, (seed, distance.mean(), distance.max())
        assert np.linalg.norm(m.root_translation[-1, [0, 2]] - path.points[-1]) < 0.1
        _, tangent = path.at(directing.travel(m)[1] * path.length / directing.travel(m)[1][-1])
        off = np.degrees(np.abs(np.angle(np.exp(1j * (directing.facing(m) - tangent)))))
        assert off.mean() < 15, off.mean()
        assert metrics.leg_swing(m.joints[None]) > 0.1 and metrics.steps_per_window(m.joints[None, :60]) >= 4
        assert m.metadata["foot_lock"]  # the pipeline's default


def test_the_length_follows_from_the_path_and_the_speed():
    (own,) = generate(action="walk", path=np.array([[0.0, 0.0], [0.0, 6.0]]), foot_lock=False)
    assert 0.9 < 6.0 / own.duration < 1.6  # the walk's own speed, about 1.2 m/s
    (fast,) = generate(action="walk", path=np.array([[0.0, 0.0], [0.0, 6.0]]), speed=2.0, foot_lock=False)
    assert abs(fast.duration - 3.0) < 0.1
    (timed,) = generate(action="walk", path=np.array([[0.0, 0.0], [0.0, 6.0]]), seconds=10.0, foot_lock=False)
    assert timed.num_frames == 200 and np.linalg.norm(timed.root_translation[-1, [0, 2]] - [0, 6]) < 0.1


def test_a_path_needs_an_action_that_travels():
    with pytest.raises(DirectionError, match="wave-right-hand does not travel"):
        generate(action="wave-right-hand", path=np.array([[0.0, 0.0], [0.0, 4.0]]))


# ---------------------------------------------------------------- length, loops, in place

def test_seconds_give_the_length_and_a_minute_of_walking_still_walks():
    (m,) = generate(action="walk", seconds=60.0, foot_lock=False)
    assert m.num_frames == 1200
    last = m.joints[None, -60:]
    assert 0.1 < metrics.leg_swing(last) < 0.25 and metrics.steps_per_window(last) >= 4
    assert 0.8 < last[0, :, 0, 1].mean() < 1.0  # upright, not drifting into a crouch


def test_a_minute_of_running_keeps_its_strides():
    runs = generate(action="run", seconds=60.0, count=4, foot_lock=False)
    joints = np.stack([m.joints for m in runs])
    first, last = metrics.leg_swing(joints[:, 60:180]), metrics.leg_swing(joints[:, -60:])
    # With the time counter stretched over the minute (before the sawtooth) this was 0.5-0.6.
    assert 0.8 < last / first < 1.25, (first, last)


def test_closing_curve_closes_value_and_velocity_and_keeps_the_velocity_part_near_the_seam():
    d, v, length = np.array([0.3, -0.2]), np.array([0.02, 0.05]), 40
    c = directing.closing_curve(d, v, length)
    assert np.allclose(c[0], 0) and np.allclose(c[1] - c[0], 0, atol=1e-3)  # flat from nothing at the first frame
    # At the seam (one frame after the last) the curve is -d, and its last step into it is -v.
    assert np.allclose(-d - c[-1], -v, atol=1e-3)
    only_velocity = directing.closing_curve(np.zeros(2), v, length)
    assert np.allclose(only_velocity[: length // 2], 0)  # the velocity's bump: the cycle's second half only
    short = directing.closing_curve(d, v, length, velocity_frames=8)
    assert np.allclose(-d - short[-1], -v, atol=1e-3)  # the same seam
    bump = directing.closing_curve(np.zeros(2), v, length, velocity_frames=8)
    assert np.allclose(bump[: length - 8], 0) and np.abs(bump).max() < 0.5 * np.abs(only_velocity).max()
    # A span longer than half the cycle is the second half.
    assert np.allclose(directing.closing_curve(np.zeros(2), v, length, velocity_frames=100), only_velocity)


def test_a_loops_legs_swing_as_wide_as_the_stretch_it_was_cut_from():
    # Closed over the cycle's second half, a run loop's velocity bump made its legs swing 1.15x
    # the cut's own on average (1.36x in one of 8 seeds; 1.14x over these 4); over 0.8 s, 1.02x
    # (these 4, with the bundled weights of 2026-12-25: under 1.07x).
    from posegen_core.sampler.generator import Generator

    gen = Generator.load()
    ratios = []
    for seed in range(4):
        (m,) = gen.features_to_motions(*gen.sample("run", n=1, frames=90, seed=seed))
        loop = directing.make_loop(m, 60)
        start, length = loop.metadata["loop_cut"]
        assert directing.seam_jumps(loop)["velocity"] < 1.5
        ratios.append(metrics.leg_swing(loop.joints[None]) / metrics.leg_swing(m.joints[None, start:start + length]))
    assert np.mean(ratios) < 1.07, ratios


@pytest.mark.parametrize("action", ["walk", "run", "wave-right-hand"])
def test_a_loop_flows_from_its_last_frame_into_its_first(action):
    for m in generate(action=action, loop=True, count=4, foot_lock=False):
        assert 45 <= m.num_frames <= 75  # near the 60 asked, at a whole cycle
        seam = directing.seam_jumps(m)
        # The goal: 1.5x the motion's own median change (16 cycles per action in
        # benchmarks/bench_directed.py). A cut that is no loop jumps over 3x (below).
        assert seam["position"] < 1.5 and seam["velocity"] < 1.5, seam
    # Cut anywhere else, the same motion jumps: the measure can fail.
    (raw,) = generate(action="walk", frames=47, foot_lock=False)
    assert directing.seam_jumps(raw)["position"] > 3


def test_in_place_keeps_the_sway_but_goes_nowhere():
    (walk,) = generate(action="walk", frames=120, in_place=True, foot_lock=False)
    assert np.abs(walk.root_translation[:, [0, 2]]).max() < 0.15
    assert metrics.leg_swing(walk.joints[None]) > 0.1  # still stepping
    (loop,) = generate(action="walk", loop=True, in_place=True, foot_lock=False)
    assert loop.metadata["loop_travel_m"] == [0.0, 0.0] and directing.seam_jumps(loop)["position"] < 1.5


def test_options_that_cannot_go_together_are_refused():
    with pytest.raises(DirectionError, match="a path cannot go with loop or in place"):
        generate(action="walk", path=np.array([[0.0, 0.0], [0.0, 4.0]]), loop=True)
    with pytest.raises(DirectionError, match="a loop has no first or last pose"):
        generate(action="walk", loop=True, from_pose=CMU_WALK)
    with pytest.raises(DirectionError, match="speed applies to a path"):
        generate(action="walk", speed=1.0)


# ---------------------------------------------------------------- given poses

def test_from_and_to_given_poses_is_in_betweening_without_a_pop():
    clip = pipeline.read(CMU_WALK)[0]
    for action in ("walk", "wave-right-hand"):
        (m,) = generate(action=action, from_pose=f"{CMU_WALK}:-1", to_pose=f"{CMU_WALK}:0", foot_lock=False)
        assert np.abs(m.joints[0] - clip.joints[-1]).max() < 1e-6  # where it stands, facing where it faces
        assert np.abs(m.joints[-1] - clip.joints[0]).max() < 1e-6
        assert np.allclose(m.rest_offsets, clip.rest_offsets)  # on the pose's own skeleton
        speed = np.linalg.norm(np.diff(m.joints, axis=0), axis=-1).max(axis=1) * m.fps
        assert speed[:10].max() < 5.0 and speed[-10:].max() < 5.0  # the data's 99th percentile is 4.2-4.7 m/s
        # No hop out of the pose: the pelvis stays near its height (it sank 44 cm, then rose 33 cm over it).
        assert np.abs(m.joints[:15, 0, 1] - clip.joints[-1, 0, 1]).max() < 0.05  # a walk's own bob is 2-3 cm


def test_the_sampler_starts_in_the_given_pose_and_does_not_drop_out_of_it():
    """Before any blending: the first frame is the pose's features, and the pelvis stays near
    its height (fed to the decoder's first step, a pose from CMU's walk dropped it 35 cm)."""
    gen = pipeline.generator()
    pose = directing.pose_features(pipeline.read_pose(CMU_WALK, -1))
    held = np.clip(pose, gen.feature_mean - 4 * gen.feature_std, gen.feature_mean + 4 * gen.feature_std)
    held[gen.fixed_features] = gen.feature_mean[gen.fixed_features]  # what the model never moves
    for action in ("walk", "run", "wave-right-hand"):  # in the normal style: the data's active and masculine
        # runs carry the pelvis 1 cm lower than its normal runs, and a style drawn blind moves it as much
        feats, _ = gen.sample(action, n=16, frames=40, seed=0, first_pose=pose, style="normal")
        np.testing.assert_allclose(feats[:, 0], np.broadcast_to(held, feats[:, 0].shape), atol=1e-6)
        assert (pose[1] - feats[:, :15, 1]).max() < 0.12, action


def test_a_pose_alone_places_the_motion():
    clip = pipeline.read(CMU_WALK)[0]
    (start,) = generate(action="walk", from_pose=CMU_WALK, foot_lock=False)  # its last frame by default
    assert np.abs(start.joints[0] - clip.joints[-1]).max() < 1e-6
    (end,) = generate(action="walk", to_pose=CMU_WALK, foot_lock=False)  # its first frame by default
    assert np.abs(end.joints[-1] - clip.joints[0]).max() < 1e-6
    assert np.linalg.norm(end.root_translation[0, [0, 2]] - end.root_translation[-1, [0, 2]]) > 1.0  # it walked there


def test_a_timeline_takes_the_same_direction():
    request = pipeline.Request.make(segments=[("walk", 40), ("run", 40)], path=np.array([[0.0, 0.0], [0.0, 8.0]]),
                                    from_pose=CMU_WALK, foot_lock=False)
    (m,) = pipeline.generate(request)
    assert m.num_frames == 80 and np.linalg.norm(m.root_translation[-1, [0, 2]] - [0, 8]) < 0.1
    clip = pipeline.read(CMU_WALK)[0]
    body = directing.joints_to_body_frame  # facing and place do not count
    # its pose, taken to the path's start and turned along it
    assert np.linalg.norm(body(m.joints[:1]) - body(clip.joints[-1:]), axis=-1).mean() < 1e-6


# ---------------------------------------------------------------- the command line

def test_cli_generate_walks_a_path_file(tmp_path):
    path = tmp_path / "path.json"
    path.write_text(json.dumps({"waypoints": [[0, 0], [0, 3], [3, 3]]}))
    r = run_cli("generate", "--action", "walk", "--path", str(path), "--format", "npz", "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    m = pipeline.read(str(tmp_path / "o" / "walk_000.npz"))[0]
    assert np.linalg.norm(m.root_translation[-1, [0, 2]] - [3, 3]) < 0.1


@pytest.mark.parametrize("flags, message", [
    (["--path", "{path}/one.json"], "at least two waypoints, got 1"),
    (["--path", "{path}/nan.json"], "not readable JSON"),
    (["--path", "{path}/far.json"], "lies beyond 10 km"),
    (["--path", "{path}/missing.json"], "no such file"),
    (["--from-pose", "{path}/missing.bvh"], "no such file"),
    (["--to-pose", CMU_WALK + ":99999"], "no frame 99999; it holds frames 0 to"),
    (["--seconds", "0"], "--seconds must be above 0"),
    (["--path", "{path}/ok.json", "--action", "wave-right-hand"], "wave-right-hand does not travel"),
    (["--frames", "0"], "frames must be a whole number of at least 1"),
    (["--count", "0"], "count must be a whole number of at least 1"),
])
def test_cli_refuses_bad_direction_in_one_line_and_writes_nothing(tmp_path, flags, message):
    (tmp_path / "one.json").write_text("[[0, 0]]")
    (tmp_path / "nan.json").write_text("[[0, 0], [NaN, 1")
    (tmp_path / "far.json").write_text("[[0, 0], [0, 1e5]]")
    (tmp_path / "ok.json").write_text("[[0, 0], [0, 4]]")
    out = tmp_path / "out"
    args = [f.format(path=tmp_path) for f in flags]
    if "--action" not in args:
        args = ["--action", "walk", *args]
    r = run_cli("generate", *args, "--out", str(out))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert not out.exists() or not os.listdir(out)


def test_every_action_of_a_timeline_keeps_its_own_character_after_the_seams():
    """walk 60 -> wave-right-hand 60 -> run 60: each segment moves as the action does alone
    (speed over the ground, steps, waves: 0.7-1.3x over 12 seeds); one recurrent run through
    the three made the run shuffle at 0.66-1.07 m/s against 1.8-2.75 alone."""
    from posegen_core.sampler.generator import Generator

    gen = Generator.load()
    speed = lambda j: float(np.linalg.norm(np.diff(j[:, :, 0, [0, 2]], axis=1), axis=-1).mean() * gen.fps)
    segments, alone = [], {a: [] for a in ("walk", "wave-right-hand", "run")}
    for seed in range(12):
        m = gen.timeline([("walk", 60), ("wave-right-hand", 60), ("run", 60)], seed=seed)
        segments.append(m.joints.reshape(3, 60, 24, 3))
        for action in alone:
            alone[action].append(gen.generate(action, frames=60, seed=seed)[0].joints)
    parts = {a: np.stack([s[i] for s in segments])[:, 10:] for i, a in enumerate(alone)}  # past each seam's blend
    solo = {a: np.stack(alone[a])[:, 10:] for a in alone}
    for action in ("walk", "run"):
        assert 0.7 < speed(parts[action]) / speed(solo[action]) < 1.3, action
        assert 0.7 < metrics.steps_per_window(parts[action]) / metrics.steps_per_window(solo[action]) < 1.3, action
    waves = metrics.waves_per_window(parts["wave-right-hand"]) / metrics.waves_per_window(solo["wave-right-hand"])
    assert 0.7 < waves < 1.3


def test_cli_root_motion_writes_a_root_bone_in_bvh_and_glb(tmp_path):
    r = run_cli("generate", "--action", "walk", "--in-place", "--loop", "--root-motion", "--format", "npz,bvh,glb",
                "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    m = pipeline.read(str(tmp_path / "walk_000.npz"))[0]
    assert m.metadata["root_motion"] and m.metadata["in_place"]
    text = (tmp_path / "walk_000.bvh").read_text()
    assert text.startswith("HIERARCHY\nROOT root\n") and "\tJOINT pelvis\n" in text
    from posegen.exporters.bvh import reader as bvh

    from posegen_core.geometry.skeleton import JOINT_NAMES

    clip = bvh.read(str(tmp_path / "walk_000.bvh"))
    assert np.abs(clip.world_positions[:, [clip.index(n) for n in JOINT_NAMES]] - m.joints).max() < 1e-4
    assert np.abs(clip.world_positions[:, clip.index("root")]).max() < 1e-9  # in place: the root only turns
    assert np.abs(pipeline.read(str(tmp_path / "walk.glb"))[0].joints - m.joints).max() < 1e-4  # root node and all


def test_eval_directed_reports_every_measure_against_its_goal(dataset2_sample_dir, tmp_path):
    """`posegen eval --protocol directed`'s measures (here two seeds per row, the data's measures
    from the sample's dataset-2 clips): every kind of row, the paths and seams within their goals,
    and a report written."""
    from posegen import evaluate_directed

    rows = evaluate_directed.measure(data=dataset2_sample_dir, seeds=2)
    by_name = {r["benchmark"]: r for r in rows}
    for kind in ("path walk, circle r 1.5 m", "path run, 90-degree corner", "60 s run", "loop walk in place",
                 "wave-right-hand from and to CMU walk poses"):
        assert any(name.startswith(kind) for name in by_name), kind
    assert by_name["path walk, 90-degree corner: pelvis to path, mean / max over 2 seeds"]["value"] < 5
    assert all(r["value"] < 1.5 for r in rows if "seam jump" in r["benchmark"])
    assert all(r["ratio"] is None or r["ratio"] > 0 for r in rows)  # every data measure found
    assert all(np.isfinite(r["value"]) for r in rows), [r["benchmark"] for r in rows if not np.isfinite(r["value"])]
    json_path, md_path = evaluate_directed.write_report(rows, str(tmp_path), None, "posegen eval --protocol directed", 2)
    assert json.load(open(json_path))["rows"] == json.loads(json.dumps(rows))
    assert open(md_path).read().count("\n| ") == len(rows) + 1  # a line per row, and the rule


def test_eval_directed_measures_a_motion_shorter_than_its_window():
    """A fast run along the 8 m corner path can end before 3 s (58 frames with the bundled model's
    seed 6): its leg swing and steps are measured over the motion as one window, not the mean of
    no windows (NaN in the report)."""
    from posegen.train import metrics

    from posegen import evaluate_directed

    t = np.arange(58) / 20.0
    joints = np.zeros((58, 24, 3))
    joints[:, metrics.FEET[0], 0] = 0.2 * np.sin(2 * np.pi * 1.3 * t)  # one ankle swings 0.2 m to and fro
    windows = evaluate_directed._windows(joints)
    assert windows.shape == (1, 58, 24, 3)
    assert metrics.leg_swing(windows) > 0.05 and metrics.steps_per_window(windows) >= 2
    assert evaluate_directed._windows(np.zeros((130, 24, 3))).shape == (2, 60, 24, 3)
