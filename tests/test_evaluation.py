"""Evaluation: the measures, the classifiers (ours and the released HumanAct12 one, torch and
numpy), `posegen eval` and `posegen interpolate`."""
import json
import os
import shutil

import numpy as np
import pytest
import torch
from posegen.train import metrics
from posegen.train.numpy_classifier import ActionClassifier

from posegen.cli import main
from tests.conftest import require_shared

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLASSIFIER = os.path.join(ROOT, "models", "classifier-bandai2")


def test_frechet_distance_against_closed_forms():
    # Diagonal covariances: |mu1 - mu2|^2 + sum (sqrt a - sqrt b)^2.
    a, b = np.array([1.0, 4.0, 9.0]), np.array([4.0, 1.0, 1.0])
    mu1, mu2 = np.array([0.0, 1.0, 2.0]), np.array([1.0, 1.0, 0.0])
    want = 1 + 4 + ((np.sqrt(a) - np.sqrt(b)) ** 2).sum()
    assert metrics.frechet_distance(mu1, np.diag(a), mu2, np.diag(b)) == pytest.approx(want)
    # Full covariances: tr sqrt(C1 C2) from the eigenvalues of the (non-symmetric) product.
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(5, 5)), rng.normal(size=(5, 5))
    c1, c2 = x @ x.T + np.eye(5), y @ y.T + np.eye(5)
    tr_root = np.sqrt(np.linalg.eigvals(c1 @ c2).real).sum()
    assert metrics.frechet_distance(np.zeros(5), c1, np.zeros(5), c2) == pytest.approx(np.trace(c1 + c2) - 2 * tr_root)
    f = rng.normal(size=(500, 4))
    assert abs(metrics.fid(f, f)) < 1e-9 and metrics.fid(f, f + 1.0) == pytest.approx(4.0, rel=1e-6)


def test_diversity_multimodality_skating_jitter():
    rng = np.random.default_rng(0)
    feats = np.concatenate([np.zeros((50, 3)), np.full((50, 3), 2.0)])
    labels = np.repeat([0, 1], 50)
    assert metrics.multimodality(feats, labels, rng) == 0.0  # same-label samples coincide
    div = metrics.diversity(feats, rng, pairs=2000)
    assert div == pytest.approx(np.sqrt(12) * 0.5, rel=0.1)  # half the pairs are 2 * sqrt(3) apart
    # A foot sliding on the floor at 0.5 m/s skates at 0.5 m/s; lifted, it does not count.
    fps, t = 20.0, np.arange(40)
    joints = np.zeros((1, 40, 24, 3))
    joints[0, :, :, 0] = (0.5 / fps * t)[:, None]
    assert metrics.foot_skating(joints, fps) == pytest.approx(0.5)
    lifted = joints.copy()
    lifted[0, :, [7, 10], 1] = 0.3  # the left foot is in the air while it moves
    lifted[0, :, [8, 11], 0] = 0.0  # the right foot stands still on the floor
    assert metrics.foot_skating(lifted, fps) == pytest.approx(0.0)
    assert metrics.jitter(joints, fps) == pytest.approx(0.0, abs=1e-9)  # constant velocity
    fall = np.zeros((1, 40, 24, 3))
    fall[0, :, :, 1] = (-0.5 * 9.81 * (t / fps) ** 2)[:, None]
    assert metrics.jitter(fall, fps) == pytest.approx(9.81)
    # Ankles 0.2 m apart that open to 0.6 m and close again swing by the std of that distance.
    apart = 0.4 + 0.2 * np.sin(2 * np.pi * t / 20)
    steps = np.zeros((2, 40, 24, 3))
    steps[0, :, 7, 0], steps[0, :, 8, 0] = apart / 2, -apart / 2
    steps[1, :, 7, 2], steps[1, :, 8, 2] = 0.1, -0.1  # the second sequence stands still
    assert metrics.leg_swing(steps) == pytest.approx((0.2 / np.sqrt(2)) / 2)
    assert metrics.leg_swing(joints) == 0.0  # both feet slide together: no swing
    mean, half = metrics.mean_interval([1.0, 2.0, 3.0])
    assert mean == 2.0 and half == pytest.approx(1.96 / np.sqrt(3))


def test_released_humanact12_classifier_loads_and_numpy_matches_torch():
    from posegen.train.classifier import load_a2m_checkpoint, predict

    path = require_shared("models", "a2m-humanact12-classifier", "action_recognition_model_humanact12.tar")
    model = load_a2m_checkpoint(path)  # strict load: the architecture matches the saved weights
    assert model.recurrent.num_layers == 2 and model.recurrent.hidden_size == 128 and model.linear2.out_features == 12
    from posegen.train import datasets

    arrays = {k: v.detach().numpy() for k, v in model.state_dict().items()}
    numpy_clf = ActionClassifier({"labels": list(datasets.HUMANACT12_ACTIONS)}, arrays)
    joints = np.random.default_rng(0).normal(scale=0.3, size=(16, 60, 24, 3)).astype(np.float32)
    feats_t, logits_t = predict(model, joints)
    feats_n = numpy_clf.features(joints)
    assert feats_n.shape == (16, 30) and np.abs(feats_n - feats_t).max() < 1e-5
    assert np.abs(numpy_clf.logits(feats_n) - logits_t).max() < 1e-4


def test_our_classifier_is_committed_and_works(sample_dir):
    from posegen.train.classifier import MotionClassifier, predict

    clf = ActionClassifier.load(CLASSIFIER)
    assert clf.card["test_accuracy_clips"] > 0.8 and clf.card["test_clips"] > 100
    model = MotionClassifier(len(clf.labels))
    model.load_state_dict({k: torch.from_numpy(v) for k, v in clf.w.arrays.items()})
    from posegen.exporters.bvh import reader as bvh

    from posegen_core.motion import retarget

    motion = retarget.to_smpl24(bvh.read(os.path.join(sample_dir, "dataset-2_run_normal_001.bvh")))
    from posegen.train.datasets import resample

    joints = resample(motion.joints, motion.fps, 20.0)[None, :60].astype(np.float32)
    assert np.abs(clf.features(joints) - predict(model.eval(), joints)[0]).max() < 1e-5
    assert clf.labels[int(clf.predict(joints)[0])] == "run"


@pytest.mark.slow
def test_eval_writes_a_table_for_every_model(dataset2_sample_dir, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("POSEGEN_CACHE", str(tmp_path / "cache"))
    models = tmp_path / "models"
    models.mkdir()
    # A dataset-2 model (the bundled one learned both datasets' actions and has its own report).
    shutil.copytree(os.path.join(ROOT, "models", "bandai2-ipg-long"), models / "bundled")
    data = dataset2_sample_dir
    code = main(["eval", "--models", str(models), "--data", data, "--classifier", CLASSIFIER, "--samples", "100",
                 "--repetitions", "3", "--report", str(tmp_path / "reports"), "--update-cards"])
    assert code == 0, capsys.readouterr().err
    report = json.load(open(tmp_path / "reports" / "table1-bandai.json"))
    assert set(report["rows"]) == {"ground truth (test clips)", "bundled"} and report["repetitions"] == 3
    for row in report["rows"].values():
        s = row["summary"]
        assert 0 <= s["accuracy"]["mean"] <= 1 and s["fid"]["mean"] >= 0 and s["diversity"]["mean"] > 0
        assert s["foot_skating"]["mean"] >= 0 and s["jitter"]["mean"] > 0
    table = open(tmp_path / "reports" / "table1-bandai.md").read()
    assert table.splitlines()[0].startswith("| method | Accuracy") and "| bundled (" in table
    # The training clips' multimodality beside the test clips' (a reference with more takes per action).
    mm = report["training_clips_multimodality"]
    assert mm["mean"] > 0 and mm["clips"] > mm["test_clips"] >= mm["fewest_test_clips"] >= 1
    assert f"Multimodality of the training clips, same protocol: {mm['mean']:.3f}" in table
    few = mm["as_few_takes_as_test"]
    assert few["mean"] > 0 and f"as the test clips have: {few['mean']:.3f} ± {few['interval']:.3f}" in table
    # Realism in both label mixes: every action with held-out windows has both distances, and the table says them.
    truth = report["rows"]["ground truth (test clips)"]["per_action"]["actions"]
    generated = report["rows"]["bundled"]["per_action"]["actions"]
    measured = [a for a in truth if "nearest_real_m" in truth[a]]
    assert measured and all(generated[a]["nearest_real_matched_m"] > 0 for a in measured)
    assert "Nearest training window, generated over held-out (per action): any style: median" in table
    # The per-action goal, against the training windows: every action checked, the line in the table.
    checks = report["rows"]["bundled"]["per_action"]["goal_checks"]
    assert set(checks) == set(generated) == set(report["training_windows_per_action"])
    assert all("diversity" in mine for mine in checks.values())
    assert "Per-action goal against the training windows" in table and f"of {len(checks)} actions meet every check" in table
    # --update-cards: the row is in the model's card, which still loads (weights untouched).
    from posegen_core import Generator

    card = Generator.load(str(models / "bundled")).card
    assert card["metrics"]["table1"]["summary"] == report["rows"]["bundled"]["summary"]
    assert "Evaluation (bandai protocol, 100 samples x 3 repetitions" in open(models / "bundled" / "MODEL_CARD.md").read()
    # --labels data: the models sample the actions in the training windows' proportions, in a report of its own.
    code = main(["eval", "--models", str(models), "--data", data, "--classifier", CLASSIFIER, "--samples", "100",
                 "--repetitions", "2", "--report", str(tmp_path / "reports"), "--update-cards", "--labels", "data"])
    assert code == 0, capsys.readouterr().err
    mixed = json.load(open(tmp_path / "reports" / "table1-bandai-data-labels.json"))
    assert mixed["labels"] == "data" and sum(mixed["label_counts"]) == 100 and mixed["repetitions"] == 2
    assert mixed["label_counts"] != report.get("label_counts")
    card = Generator.load(str(models / "bundled")).card
    assert card["metrics"]["table1_data_labels"]["summary"] == mixed["rows"]["bundled"]["summary"]
    assert card["metrics"]["table1"]["summary"] == report["rows"]["bundled"]["summary"]  # the uniform row stays
    assert "labels in the training data's proportions, 100 samples x 2" in open(models / "bundled" / "MODEL_CARD.md").read()


def test_goal_checks_pick_the_measures_that_apply_and_say_what_is_missed():
    from posegen.train.evaluate import goal_checks, goal_summary

    base = dict(pose_diversity=0.1, steps=0.0, leg_swing=0.001, speed=0.01, travel_deg=0.0, foot_skating=0.002,
                turn_deg=0.0, lean_deg=5.0, hand_height=-0.2, right_wrist_speed=0.1, right_wrist_waves=0.5,
                left_wrist_speed=0.1, left_wrist_waves=0.5)
    walk = base | dict(steps=5.0, leg_swing=0.15, speed=1.0, travel_deg=-177.0)
    # Locomotion: legs, steps, speed and travel (which wraps round: 178 against -177 is 5 degrees off).
    checks = goal_checks(walk | dict(speed=0.6, travel_deg=178.0), walk)
    assert set(checks) == {"diversity", "leg swing", "steps", "speed", "travel"}
    assert checks["travel"]["value"] == pytest.approx(-5.0) and checks["travel"]["ok"]
    assert checks["speed"]["value"] == pytest.approx(0.6) and not checks["speed"]["ok"] and checks["steps"]["ok"]
    # An arm action: still legs (at most 2x), planted feet, the wrist that moves in the data; a turn, a
    # lean and a raised hand where the data has them.
    wave = base | dict(left_wrist_speed=0.8, left_wrist_waves=3.0, lean_deg=25.0, hand_height=0.3, turn_deg=-40.0)
    checks = goal_checks(wave | dict(leg_swing=0.0025, foot_skating=0.04, left_wrist_speed=0.9), wave)
    assert set(checks) == {"diversity", "still legs", "planted feet", "left wrist speed", "left wrist waves", "turn", "lean",
                           "hand height"}
    assert not checks["still legs"]["ok"] and not checks["planted feet"]["ok"] and checks["left wrist speed"]["ok"]
    line = goal_summary({"walk": goal_checks(walk, walk), "wave": checks})
    assert "1 of 2 actions meet every check" in line and "wave still legs 2.5x" in line and "wave planted feet 0.04 m/s" in line


def test_realism_in_the_held_out_takes_styles():
    from posegen.train import evaluate

    from posegen_core import Generator

    gen = Generator.load()
    # The motions are drawn in the styles given, each in its share: all "sad" is generate()'s sad bow.
    sad = evaluate._in_styles(gen, "bow", ["sad"], 4, 20, seed=0)
    assert sad.shape == (4, 20, 24, 3)
    np.testing.assert_array_equal(sad, np.stack([m.joints for m in gen.generate("bow", n=4, frames=20, style="sad")]))
    mixed = evaluate._in_styles(gen, "bow", ["sad", "old", None], 12, 20, seed=0)
    assert mixed.shape == (12, 20, 24, 3) and not np.allclose(mixed, evaluate._in_styles(gen, "bow", ["sad"], 12, 20, seed=0))
    with pytest.raises(metrics.EvaluationError, match="styles the model does not know \\(sulky; it knows active"):
        evaluate._in_styles(gen, "bow", ["sad", "sulky"], 8, 20, seed=0)
    # The summary line reads each action's ratio to its held-out takes', the median and the extremes.
    data = {"a": {"nearest_real_m": 1.0, "nearest_real_matched_m": 1.0}, "b": {"nearest_real_m": 2.0}}
    generated = {"a": {"nearest_real_m": 2.0, "nearest_real_matched_m": 1.5}, "b": {"nearest_real_m": 1.0}}
    line = evaluate.realism_summary(generated, data)
    assert "any style: median 1.25x, 0.50x (b) to 2.00x (a)" in line
    assert "the held-out takes' styles: median 1.50x, 1.50x (a) to 1.50x (a)" in line
    assert evaluate.realism_summary({"a": {}}, data) == ""


def test_training_data_cut_to_another_sets_takes_per_action():
    from types import SimpleNamespace

    from posegen.train import evaluate

    # Action 0: clips 0-3, three windows each; action 1: clips 4-5, two windows each (clip 6: a test clip).
    clip = np.array([0] * 3 + [1] * 3 + [2] * 3 + [3] * 3 + [4] * 2 + [5] * 2 + [6] * 2)
    action = np.array([0] * 12 + [1] * 6)
    windows = SimpleNamespace(clip=clip, action=action)
    train_idx = np.random.default_rng(0).permutation(16)  # positions in it are not window indices
    for seed in range(5):
        picked = train_idx[evaluate.takes_like(windows, train_idx, {0: 1, 1: 5}, np.random.default_rng(seed))]
        clips = np.unique(clip[picked])
        # one whole clip of action 0 (every window of it), every clip of action 1 (it has fewer than 5)
        assert len(set(clips) & {0, 1, 2, 3}) == 1 and {4, 5} <= set(clips) and 6 not in clips
        assert all((clip[picked] == c).sum() == (clip[train_idx] == c).sum() for c in clips)
        assert len(picked) == len(set(picked.tolist())) < len(train_idx)
    drawn = {int(np.unique(clip[evaluate.takes_like(windows, train_idx, {0: 1}, np.random.default_rng(s))])[0])
             for s in range(20)}
    assert len(drawn) > 1  # drawn at random, not always the first clip
    assert evaluate.takes_like(windows, train_idx, {2: 3}, np.random.default_rng(0)).size == 0  # no such action's clips


def test_replay_check_catches_a_model_that_replays_its_one_take():
    from types import SimpleNamespace

    from posegen.train import evaluate

    rng = np.random.default_rng(0)
    # Action "bow": three styles with one take each (clips 0-2) and one style with two (clips 3-4).
    clip = np.repeat(np.arange(5), 4)
    style = np.array([0] * 4 + [1] * 4 + [2] * 4 + [3] * 8)
    joints = rng.normal(size=(len(clip), 6, 24, 3)).astype(np.float32) * 0.05
    windows = SimpleNamespace(actions=["bow"], styles=["sad", "old", "happy", "angry"], clip=clip,
                              action=np.zeros(len(clip), int), style=style, joints=joints)
    takes = evaluate.one_take_styles(windows, np.random.default_rng(1).permutation(len(clip)))["bow"]
    assert sorted(takes) == ["happy", "old", "sad"]  # angry has two takes
    take, distance = takes["sad"]
    np.testing.assert_array_equal(np.sort(take, axis=0), np.sort(joints[:4], axis=0))
    # the yardstick: the other takes' windows against this take's, as the generated motions are measured
    assert distance == pytest.approx(metrics.nearest_distance(joints[4:], joints[:4]).mean())

    class Replayer:
        """Generates the windows of its style's take, moved by `noise` (m): 0 is a model that replays it."""
        styles = windows.styles

        def __init__(self, noise):
            self.noise = noise

        def generate(self, action, n, frames, seed, style):
            take = joints[clip == windows.styles.index(style)]
            moved = take + np.random.default_rng(seed).normal(size=take.shape) * self.noise
            return [SimpleNamespace(joints=moved[i % len(take)]) for i in range(n)]

    assert evaluate.replay_ratios(Replayer(0.0), "bow", takes, frames=6, samples=4) == {"sad": 0.0, "old": 0.0, "happy": 0.0}
    near, farther = (evaluate.replay_ratios(Replayer(noise), "bow", takes, frames=6, samples=4)["sad"] for noise in (0.01, 0.05))
    assert 0 < near < farther
    # Wired into the per-action measures and the report's markdown; a style the model lacks is named.
    from posegen_core import Generator

    gen = Generator.load()
    real_takes = {"bow": {"sad": (joints[:4].repeat(4, axis=1)[:, :20], 0.1)}}
    measured = evaluate.generated_action_measures(gen, 20, samples=2, long_frames=40, one_takes=real_takes)["actions"]
    assert measured["bow"]["replay_ratio"] > 0 and measured["bow"]["replay_ratio_lowest_style"] == "sad"
    assert "replay_ratio" not in measured["walk"]
    lines = evaluate.action_table_markdown({"actions": measured}, {a: {} for a in measured})
    assert any(line.startswith("\nReplay check, styles with one training take (1 action)") for line in lines)
    with pytest.raises(metrics.EvaluationError, match="styles the model does not know \\(sulky; it knows"):
        evaluate.replay_ratios(gen, "bow", {"sulky": real_takes["bow"]["sad"]}, frames=20)
    line = evaluate.replay_summary({"bow": {"replay_ratio": 0.9, "replay_ratio_lowest": 0.5, "replay_ratio_lowest_style": "sad"},
                                    "walk": {"leg_swing": 0.1}, "dash": {"replay_ratio": 1.1, "replay_ratio_lowest": 0.7,
                                                                         "replay_ratio_lowest_style": "old"}})
    assert "(2 actions)" in line and "0.90x (bow) to 1.10x (dash)" in line and "lowest single style 0.50x (bow, sad)" in line
    assert evaluate.replay_summary({"walk": {}}) == ""


def test_label_mixes():
    from posegen.train.metrics import EvaluationError, sample_labels

    np.testing.assert_array_equal(sample_labels(np.array([0, 1]), 3, 7, "uniform"), [0, 0, 1, 1, 2, 2])
    windows = np.array([0] * 6 + [1] * 3 + [2] * 1)  # shares 0.6, 0.3, 0.1
    assert np.bincount(sample_labels(windows, 3, 3000, "data")).tolist() == [1800, 900, 300]
    counts = np.bincount(sample_labels(windows, 4, 7, "data"), minlength=4)  # 4.2, 2.1, 0.7, 0: rounded to sum 7
    assert counts.tolist() == [4, 2, 1, 0]
    with pytest.raises(EvaluationError, match="valid: uniform, data"):
        sample_labels(windows, 3, 10, "balanced")


def test_eval_bad_input(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "half").mkdir()
    (empty / "half" / "card.json").write_text("{}")  # no weights.npz
    assert main(["eval", "--models", str(empty), "--report", str(tmp_path / "r")]) == 2
    assert "no model folders" in capsys.readouterr().err
    assert main(["eval", "--protocol", "kinetics", "--models", str(empty)]) == 2
    assert "valid: bandai, humanact12" in capsys.readouterr().err
    assert main(["eval", "--protocol", "humanact12", "--data", str(empty)]) == 2
    assert "no HumanAct12 files" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_humanact12_protocol_runs_on_humanact12_shaped_data(tmp_path, capsys):
    """Ground truth through the released classifier, on files in HumanAct12's naming and shape."""
    require_shared("models", "a2m-humanact12-classifier")
    folder = tmp_path / "humanact12"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(24):
        walk = np.cumsum(rng.normal(scale=0.01, size=(70, 24, 3)), axis=0)
        np.save(folder / f"P01G01R01F{i:04d}T0070A{1 + i % 12:02d}01.npy", walk)
    assert main(["eval", "--protocol", "humanact12", "--data", str(folder), "--samples", "24", "--repetitions", "2",
                 "--report", str(tmp_path / "r")]) == 0
    report = json.load(open(tmp_path / "r" / "table1-humanact12.json"))
    assert report["clips"] == 24 and list(report["rows"]) == ["ground truth"]
    assert main(["eval", "--protocol", "humanact12", "--data", str(folder), "--models", os.path.join(ROOT, "models"),
                 "--report", str(tmp_path / "r2")]) == 2
    assert "are not HumanAct12's" in capsys.readouterr().err


def test_interpolate_command_draws_strips_and_writes_motions(tmp_path):
    from PIL import Image

    out = tmp_path / "fig.png"
    assert main(["interpolate", "--from", "walk", "--to", "run", "--steps", "3", "--frames", "32",
                 "--out", str(out), "--motions", str(tmp_path / "m")]) == 0
    img = Image.open(out)
    assert img.height >= 3 * 120 and img.width >= 4 * 120  # 3 rows, 32 / 8 = 4 figures each
    assert sorted(os.listdir(tmp_path / "m")) == sorted([f"walk-to-run_{i:03d}.{e}" for i in range(3) for e in ("bvh", "npz")] + [
        "walk-to-run.manifest.json"])
    assert main(["interpolate", "--from", "walk", "--to", "walk", "--steps", "4", "--out", str(tmp_path / "w.png")]) == 0


def test_eval_rows_include_the_bundled_model_once(tmp_path):
    from posegen.train.evaluate import BUNDLED_ROW, with_bundled

    from posegen_core.sampler.generator import DEFAULT_MODEL_DIR

    assert with_bundled({}) == {BUNDLED_ROW: DEFAULT_MODEL_DIR}
    shutil.copytree(DEFAULT_MODEL_DIR, tmp_path / "copy")
    assert with_bundled({"copy": str(tmp_path / "copy")}) == {"copy": str(tmp_path / "copy")}
