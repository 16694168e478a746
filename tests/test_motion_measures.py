"""The per-action motion measures (posegen.train.metrics) on signals with known answers, on
real dataset-2 windows, and the free-running monitor's probes on a model."""
import os

import numpy as np
import pytest
from posegen.train import metrics

from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS, JOINT_NAMES, PARENTS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

J = {n: i for i, n in enumerate(JOINT_NAMES)}


def rest_joints(frames: int) -> np.ndarray:
    """(T, 24, 3) the default rest skeleton, pelvis 1 m up, facing +Z."""
    world = np.zeros((24, 3))
    for j in range(1, 24):
        world[j] = world[PARENTS[j]] + DEFAULT_REST_OFFSETS[j]
    world[:, 1] += 1.0 - world[0, 1]
    return np.repeat(world[None], frames, axis=0)


def test_count_swings_counts_peaks_above_the_threshold_only():
    t = np.arange(60) / 20.0
    steps = 0.2 + 0.1 * np.sin(2 * np.pi * 1.5 * t)  # 4.5 cycles in 3 s: 4 or 5 full peaks
    wobble = 0.2 + 0.01 * np.sin(2 * np.pi * 3 * t)  # 1 cm wobble: no step
    counts = metrics.count_swings(np.stack([steps, wobble, np.full(60, 0.3)]))
    assert counts.tolist()[1:] == [0, 0]
    assert counts[0] in (4, 5)
    assert metrics.count_swings(np.array([0.0, 0.05, 0.0, 0.05, 0.0])) == 2


def test_heading_turns_left_positive_and_wrist_sway_follows_the_body():
    frames = 40
    joints = rest_joints(frames)
    angles = np.linspace(0.0, np.pi / 2, frames)  # a quarter turn to the left (+Z towards +X)
    c, s = np.cos(angles), np.sin(angles)
    rot = np.zeros((frames, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 2] = c, s, 1, -s, c
    turned = np.einsum("tij,tkj->tki", rot, joints)
    assert metrics.heading_change_deg(turned[None]) == pytest.approx(90.0, abs=1e-6)
    assert metrics.heading_change_deg(turned[None, ::-1]) == pytest.approx(-90.0, abs=1e-6)
    # The right wrist sits on the body's right (negative along its left axis) whatever the heading.
    sway = metrics.wrist_sway(turned)
    assert np.all(sway < -0.3) and np.ptp(sway) < 1e-9


def test_waves_steps_speeds_and_diversity_on_made_up_motion():
    frames, fps = 60, 20.0
    base = rest_joints(frames)
    t = np.arange(frames) / fps
    wave = base.copy()
    wave[:, J["right_wrist"], 0] += 0.15 * np.sin(2 * np.pi * 1.0 * t)  # 3 side-to-side swings in 3 s
    walk = base.copy()
    swing = 0.3 * np.sin(2 * np.pi * 1.0 * t)
    walk[:, J["left_ankle"], 2] += swing
    walk[:, J["right_ankle"], 2] -= swing
    m_wave = metrics.action_measures(np.stack([wave, wave]), fps)
    m_walk = metrics.action_measures(np.stack([walk, base]), fps)
    assert m_wave["right_wrist_waves"] == 3 and m_wave["steps"] == 0 and m_wave["leg_swing"] < 1e-9
    assert m_wave["pose_diversity"] == 0.0
    assert m_wave["right_wrist_speed"] == pytest.approx(np.abs(np.diff(wave[:, J["right_wrist"], 0])).mean() * fps)
    # The ankle distance peaks twice per cycle of the legs: 6 steps in 3 s for the walking one.
    assert m_walk["steps"] == pytest.approx((6 + 0) / 2, abs=0.5)
    assert m_walk["ankle_speed"] > 0.25 and m_walk["leg_swing"] > 0.05  # means over a walking and a still sample
    assert m_walk["pose_diversity"] > 0.01


def test_foot_lift_is_the_lower_toes_height_over_the_floor():
    """One foot on the floor in every frame: no lift, however high the other steps; the whole
    body bobbing 5 cm up in half the frames (both feet off the ground) lifts it 2.5 cm."""
    frames = 40
    walk = rest_joints(frames)
    walk[::2, J["left_foot"], 1] += 0.2  # the left toe swings up in every other frame,
    walk[1::2, J["right_foot"], 1] += 0.2  # the right in the others
    assert metrics.foot_lift(walk[None]) == pytest.approx(0.0, abs=1e-12)
    bobbing = walk.copy()
    bobbing[: frames // 2] += np.array([0.0, 0.05, 0.0])
    assert metrics.foot_lift(bobbing[None]) == pytest.approx(0.025)
    assert metrics.foot_lift(np.stack([walk, bobbing])) == pytest.approx(0.0125)  # the mean over sequences


def test_dataset2_windows_move_as_their_actions_say(dataset2_sample_dir, tmp_path, monkeypatch):
    """On real motion capture (the sample's dataset-2 clips) the measures tell the actions apart."""
    pytest.importorskip("torch")
    from posegen.train import data, monitor

    monkeypatch.setenv("POSEGEN_CACHE", str(tmp_path / "cache"))
    windows = data.load_or_build(dataset2_sample_dir, log=None)
    ref = monitor.data_reference(windows, windows.subset("all"), per_action=100)
    for action in ("walk", "run", "walk-turn-left", "walk-turn-right"):
        assert ref[action]["steps"] >= 4 and ref[action]["leg_swing"] > 0.05, action
    assert ref["run"]["steps"] > ref["walk"]["steps"]
    assert ref["walk-turn-left"]["turn_deg"] > 45 and ref["walk-turn-right"]["turn_deg"] < -45
    assert abs(ref["walk"]["turn_deg"]) < 15
    for action in ("wave-right-hand", "wave-both-hands"):
        assert ref[action]["right_wrist_waves"] >= 2 and ref[action]["leg_swing"] < 0.02, action


def test_monitor_probes_a_model(tmp_path):
    torch = pytest.importorskip("torch")
    from posegen.train import monitor
    from posegen.train.model import ModelConfig, MotionVAE

    torch.manual_seed(0)
    actions = ["walk", "wave-right-hand", "sit"]
    model = MotionVAE(ModelConfig(variant="ipg", num_actions=3, num_styles=0), np.zeros(72), np.full(72, 0.1))
    row = monitor.measure(model, actions, DEFAULT_REST_OFFSETS, 20.0, 30)
    assert set(row["actions"]) == {"walk", "wave-right-hand"}
    assert 0.0 <= row["saturation"] <= 1.0 and row["noise_effect_m"] > 0.0
    assert row == monitor.measure(model, actions, DEFAULT_REST_OFFSETS, 20.0, 30), "the monitor is not repeatable"
    # With the prior's log variance driven to -inf the noise cannot matter.
    with torch.no_grad():
        model.prior_head.logvar.bias.fill_(-60.0)
        model.prior_head.logvar.weight.zero_()
    assert monitor.measure(model, actions, DEFAULT_REST_OFFSETS, 20.0, 30)["noise_effect_m"] < 1e-6
    ref = {a: dict(m) for a, m in row["actions"].items()}
    assert monitor.score(row, ref) == pytest.approx(0.0, abs=1e-12)
    monitor.plot([{**row, "iteration": 1, "score": 0.0}], ref, str(tmp_path / "m.png"))
    assert (tmp_path / "m.png").stat().st_size > 1000


@pytest.mark.slow
def test_the_monitor_takes_table_1(dataset2_sample_dir, tmp_path, monkeypatch):
    """Given the evaluation classifier the monitor measures Table 1's FID, foot skating and
    jitter of free-running samples, beside those of data windows at the same count, repeatably,
    and counts them in the score."""
    torch = pytest.importorskip("torch")
    from posegen.train import data, metrics, monitor
    from posegen.train.classifier import load_exported
    from posegen.train.model import ModelConfig, MotionVAE

    monkeypatch.setenv("POSEGEN_CACHE", str(tmp_path / "cache"))
    windows = data.load_or_build(dataset2_sample_dir, log=None)
    classifier, exported = load_exported(os.path.join(ROOT, "models", "classifier-bandai2"))
    assert list(exported.labels) == list(windows.actions)
    every = windows.subset("all")
    probe = monitor.table1_probe(windows, every, every, classifier, per_action=40)
    held_out = np.random.default_rng(0).choice(every, 40 * len(windows.actions))
    assert probe.data["jitter"] == pytest.approx(metrics.jitter(windows.joints[held_out], windows.fps))
    assert probe.data["foot_skating"] == pytest.approx(metrics.foot_skating(windows.joints[held_out], windows.fps))
    torch.manual_seed(0)
    model = MotionVAE(ModelConfig(variant="ipg", num_actions=len(windows.actions), num_styles=0),
                      windows.feature_mean, windows.feature_std)
    row = monitor.measure(model, windows.actions, windows.rest_offsets, windows.fps, 60, table1=probe)
    assert row["table1"]["fid"] > 3 * probe.data["fid"] > 0  # an untrained model is far from the data
    assert row["table1"]["jitter"] != pytest.approx(probe.data["jitter"], rel=0.05)
    assert row == monitor.measure(model, windows.actions, windows.rest_offsets, windows.fps, 60, table1=probe)
    ref = monitor.data_reference(windows, every, per_action=100)
    without = {k: v for k, v in row.items() if k != "table1"}
    assert monitor.score(row, ref, probe.data) == pytest.approx(
        0.5 * monitor.score(without, ref)
        + 0.5 * sum(abs(np.log(row["table1"][k] / probe.data[k])) for k in ("fid", "foot_skating", "jitter")))
    monitor.plot([{**row, "iteration": 1, "score": 0.5}], ref, str(tmp_path / "m.png"), probe.data)
    assert (tmp_path / "m.png").stat().st_size > 1000


def test_travel_direction_lean_and_hand_height_measure_what_they_say():
    frames = 40
    still = rest_joints(frames)
    back = still.copy()
    back[..., 2] -= np.linspace(0.0, 1.0, frames)[:, None]  # backing away along -Z while facing +Z
    left = still.copy()
    left[..., 0] += np.linspace(0.0, 1.0, frames)[:, None]  # stepping to its left (+X)
    assert abs(abs(metrics.travel_direction_deg(back[None])) - 180) < 1
    assert abs(metrics.travel_direction_deg(left[None]) - 90) < 1
    assert abs(metrics.ground_speed(back[None], 20.0) - 20.0 / (frames - 1)) < 1e-6
    bowed = still.copy()
    upper = [J[n] for n in ("spine1", "spine2", "spine3", "neck", "head", "left_collar", "right_collar", "left_shoulder",
                            "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand")]
    pelvis = bowed[:, :1]
    c, s = np.cos(np.radians(40)), np.sin(np.radians(40))
    rel = bowed[:, upper] - pelvis
    bowed[:, upper] = pelvis + np.stack([rel[..., 0], c * rel[..., 1] - s * rel[..., 2], s * rel[..., 1] + c * rel[..., 2]], -1)
    upright = metrics.torso_lean_deg(still[None])  # the rest trunk leans 4.5 degrees back
    assert upright < 10 and abs(metrics.torso_lean_deg(bowed[None]) - (40 - upright)) < 1  # bent 40 forward from it
    raised = still.copy()
    raised[:, J["right_wrist"], 1] = raised[:, J["right_shoulder"], 1] + 0.3
    assert metrics.hand_height(still[None]) < 0.05 and abs(metrics.hand_height(raised[None]) - 0.3) < 1e-9


def test_the_nearest_window_distance_tells_new_takes_from_replays(dataset2_sample_dir):
    """A window of the bank is at 0 from it (a replay is caught: its ratio to held-out takes
    is far under 0.8); another clip's window is centimetres away; noise moves it further."""
    from posegen.train import data

    windows = data.load_or_build(dataset2_sample_dir, log=None)
    walk = windows.joints[windows.action == windows.actions.index("walk")]
    bank, other = walk[:-4], walk[-4:]
    replay = metrics.nearest_distance(bank[:4], bank)
    new = metrics.nearest_distance(other, bank)
    assert np.allclose(replay, 0.0, atol=1e-6) and (new > 0.005).all()
    noisy = other + np.random.default_rng(0).normal(0, 0.05, other.shape)
    assert (metrics.nearest_distance(noisy, bank) > new).all()
    assert replay.mean() / new.mean() < 0.8  # what the realism check flags as replay
    # nearest_windows names the window: a replayed one is itself (chunks of 3 against a bank of
    # more), another's is the one at that distance.
    distance, which = metrics.nearest_windows(np.concatenate([bank[[5, 1]], other]), bank, chunk=3)
    assert list(which[:2]) == [5, 1]
    rel = lambda x: x - x[:, :1]  # noqa: E731
    for d, k, o in zip(distance[2:], which[2:], other):
        assert d == pytest.approx(np.linalg.norm(rel(o) - rel(bank[k]), axis=-1).mean(), rel=1e-5)
