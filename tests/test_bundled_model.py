"""The bundled default model: loads with no torch, and its motions look like the data."""
import os
import subprocess
import sys

import numpy as np
import pytest

from posegen_core.geometry.skeleton import PARENTS
from posegen_core.sampler.generator import DEFAULT_MODEL_DIR, Generator


@pytest.fixture(scope="module")
def gen():
    return Generator.load()


def test_bundled_model_is_small_and_documented(gen):
    size = sum(os.path.getsize(os.path.join(DEFAULT_MODEL_DIR, f)) for f in os.listdir(DEFAULT_MODEL_DIR))
    assert size < 10 * 2**20
    card = gen.card
    # Both Bandai-Namco datasets: every action with takes in several styles, every style name.
    assert card["name"] == f"posegen-{gen.variant}-bandai" and len(gen.actions) == 18 and len(gen.styles) == 19
    clips = card["training"]["clips_per_action"]
    assert set(clips) == set(gen.actions) and min(clips.values()) >= 5
    assert "CC BY-NC 4.0" in card["training"]["data"]["licence"]
    assert card["training"]["command"].startswith("posegen train")
    assert card["metrics"]["root_speed"]


def test_generator_runs_without_torch():
    code = ("import sys; sys.modules['torch'] = None\n"
            "from posegen_core.sampler.generator import Generator\n"
            "m = Generator.load().generate('walk', frames=30)[0]\nprint(m.num_frames)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "30"


def test_generated_motions_are_sane(gen):
    for action in gen.actions:
        for m in gen.generate(action, n=2, frames=120, seed=1):
            assert np.isfinite(m.joints).all()
            lengths = np.linalg.norm(m.joints - m.joints[:, PARENTS.clip(min=0)], axis=-1)
            assert np.abs(lengths - m.bone_lengths).max() < 1e-5
            assert 0.6 < m.joints[:, 0, 1].mean() < 1.2  # the pelvis stays at standing height


def test_root_speed_per_action_matches_the_data(gen):
    """Generated pelvis speed per action against the training data's mean, which the export
    measured on the dataset-2 windows and wrote into the card (m/s)."""
    real = {a: v["data_m_per_s"] for a, v in gen.card["metrics"]["root_speed"].items()}
    assert set(real) == set(gen.actions)
    for action, speed in real.items():
        motions = gen.generate(action, n=32, frames=60, seed=0)
        root = np.stack([m.root_translation for m in motions])
        fake = np.linalg.norm(np.diff(root[..., [0, 2]], axis=1), axis=-1).mean() * gen.fps
        if speed > 0.3:  # walking and running travel
            assert abs(fake - speed) <= 0.5 * speed, (action, fake, speed)
        else:  # waving and raising hands stay roughly in place
            assert fake < 0.3, (action, fake, speed)


def test_the_bundled_model_moves_like_the_data(gen):
    """The motion goals, on the rig joints users receive, against the held-out data's figures
    that `posegen eval --update-cards` recorded in the card: legs step and arms wave at >= 0.7x
    the data's rate and size, turns turn the right way by >= 60%, 200-frame walks still step,
    and samples of one action differ."""
    from posegen.train import metrics

    data = gen.card["metrics"]["table1"]["data_per_action"]

    def measures(action, frames=60):
        motions = gen.generate(action, n=32, frames=frames, seed=11)
        return metrics.action_measures(np.stack([m.joints for m in motions]), gen.fps)

    for action in ("walk", "run", "walk-turn-left", "walk-turn-right"):
        got, want = measures(action), data[action]
        for name in ("leg_swing", "steps", "ankle_speed"):
            assert got[name] >= 0.7 * want[name], (action, name, got[name], want[name])
        if "turn" in action:
            assert got["turn_deg"] / want["turn_deg"] >= 0.6, (action, got["turn_deg"], want["turn_deg"])
    for action in ("wave-right-hand", "wave-both-hands"):
        got, want = measures(action), data[action]
        assert got["right_wrist_waves"] >= 0.7 * want["right_wrist_waves"], action
        assert got["right_wrist_speed"] >= 0.6 * want["right_wrist_speed"], action
    long = gen.generate("walk", n=16, frames=200, seed=11)
    assert metrics.leg_swing(np.stack([m.joints[-60:] for m in long])) >= 0.6 * data["walk"]["leg_swing"]
    assert measures("walk")["pose_diversity"] >= 0.5 * data["walk"]["pose_diversity"]


def test_the_new_actions_go_where_and_how_they_should(gen):
    """Dataset-1's actions, against the held-out data's measures in the card: walk-back travels
    backwards, the diagonal walks to their own side, dash faster than run, bow bends the trunk
    and bye/byebye raise a hand and wave."""
    from posegen.train import metrics

    data = gen.card["metrics"]["table1"]["data_per_action"]

    def measures(action):
        motions = gen.generate(action, n=32, frames=60, seed=11)
        return metrics.action_measures(np.stack([m.joints for m in motions]), gen.fps)

    back, left, right = measures("walk-back"), measures("walk-left"), measures("walk-right")
    assert abs(back["travel_deg"]) > 150 and 0.5 * data["walk-back"]["speed"] < back["speed"]
    assert left["travel_deg"] > 10 and right["travel_deg"] < -10
    assert measures("dash")["speed"] > measures("run")["speed"] > 1.5
    walk_lean = measures("walk")["lean_deg"]
    assert measures("bow")["lean_deg"] > walk_lean + 5
    for action in ("bye", "byebye"):
        got = measures(action)
        assert got["hand_height"] > 0.0 and got["right_wrist_waves"] >= 0.7 * data[action]["right_wrist_waves"], action
