"""The paper's Table 1 with Action2Motion's protocol, on our data and classifier, plus foot
skating and jitter; and the HumanAct12 protocol with the released classifier.

Per repetition each model samples `samples` sequences (an equal number per action, as
Action2Motion's evaluation draws its labels uniformly; or, with labels="data", as many of each
action as the training windows hold, as ACTOR and MDM take their labels from the data; any
style, 60 frames) with fresh noise; the ground-truth row draws as many windows of the held-out
test clips. FID compares the classifier features of each set with those of the training
windows. Sampling and classifier features run in torch here for speed; the numpy
classifier gives the same features (tests).
"""
from __future__ import annotations

import json
import os
import time
from collections import Counter

import numpy as np
import torch

from posegen_core.sampler.generator import Generator
from posegen_core.sampler.nn import ModelFileError

from . import datasets, metrics
from .classifier import MotionClassifier, load_a2m_checkpoint, load_exported, predict, table1_measures
from .metrics import EvaluationError
from .model import ModelConfig, MotionVAE, flushing_denormals, sample_joints
from .monitor import window_measures

MEASURES = ("accuracy", "fid", "diversity", "multimodality", "foot_skating", "jitter", "leg_swing")
HEADERS = {"accuracy": "Accuracy ↑", "fid": "FID ↓", "diversity": "Diversity →", "multimodality": "Multimodality →",
           "foot_skating": "Foot skating (m/s) ↓", "jitter": "Jitter (m/s²) ↓", "leg_swing": "Leg swing (m) →"}
ROW_ORDER = ("a2m", "full", "ipg", "gcn")
def torch_generator(gen: Generator) -> MotionVAE:
    """The numpy Generator's weights in the torch model, for fast batched sampling."""
    cfg = ModelConfig(variant=gen.variant, num_actions=len(gen.actions), num_styles=len(gen.styles), dim_z=gen.dim_z,
                      hidden=gen.hidden, decoder_layers=gen.decoder_layers,
                      **{k: gen.card["model"][k] for k in ("gcn_channels", "gcn_scales", "gcn_layers", "gcn_global", "dim_take",
                                                           "pose_skip") if k in gen.card["model"]})
    active = np.ones(len(gen.feature_mean), bool)
    active[gen.fixed_features] = False
    model = MotionVAE(cfg, gen.feature_mean, gen.feature_std, active)
    state = {k: torch.from_numpy(v) for k, v in gen.w.arrays.items() if k not in ("rest_offsets", "feature_active")}
    missing, unexpected = model.load_state_dict(state, strict=False)
    if unexpected or any(not k.startswith(("post_", "init_encoder", "take_head", "feature_active")) for k in missing):
        raise ModelFileError(f"{gen.path}: weights do not fit the {gen.variant} model (missing {missing[:3]}, extra {unexpected[:3]})")
    return model.eval()


BUNDLED_ROW = "bundled default"


def with_bundled(found: dict[str, str]) -> dict[str, str]:
    """found plus the bundled default model (posegen_core/models/default) as its own row,
    unless one of them holds the same weights."""
    from posegen_core.sampler.generator import CARD_NAME, DEFAULT_MODEL_DIR

    def sha(folder: str) -> str | None:
        try:
            with open(os.path.join(folder, CARD_NAME), encoding="utf-8") as f:
                return json.load(f).get("weights_sha256")
        except (OSError, ValueError):
            return None

    bundled = sha(DEFAULT_MODEL_DIR)
    if bundled is None or any(sha(f) == bundled for f in found.values()):
        return found
    return {BUNDLED_ROW: DEFAULT_MODEL_DIR, **found}


def find_models(folder: str) -> dict[str, str]:
    """{row name: model folder} for every model folder (card.json + weights.npz) in `folder`."""
    if not os.path.isdir(folder):
        raise EvaluationError(f"{folder}: no such models folder")
    found = {}
    for name in sorted(os.listdir(folder)):
        sub = os.path.join(folder, name)
        if os.path.isfile(os.path.join(sub, "card.json")) and os.path.isfile(os.path.join(sub, "weights.npz")):
            found[name] = sub
    if not found:
        raise EvaluationError(f"{folder}: no model folders (each needs card.json and weights.npz)")
    return found


def realism_banks(windows, train_idx: np.ndarray, seed: int = 0) -> dict[str, np.ndarray]:
    """{action: (N, T, 24, 3)} up to REALISM_BANK training windows of each action, the sequences
    metrics.nearest_distance measures generated motions and held-out takes against."""
    rng = np.random.default_rng([seed, 7])
    banks = {}
    for a, action in enumerate(windows.actions):
        mine = train_idx[windows.action[train_idx] == a]
        banks[action] = windows.joints[np.sort(rng.choice(mine, min(REALISM_BANK, len(mine)), replace=False))]
    return banks


# Windows of the action's other takes measured against a take, at most (the replay check's yardstick).
REPLAY_OTHERS = 256


def one_take_styles(windows, train_idx: np.ndarray, seed: int = 0) -> dict[str, dict[str, tuple[np.ndarray, float]]]:
    """{action: {style: (its one take's training windows' joints (n, T, 24, 3), the mean
    distance (m) from the action's other training takes' windows to their nearest window of
    that take)}} for every style of which an action has exactly one training take (dataset-1:
    every style of its eight actions). The yardstick of the replay check, measured as the
    generated motions are (against the take's windows): how far another take lies from it."""
    rng = np.random.default_rng([seed, 10, 7])
    out: dict[str, dict[str, tuple[np.ndarray, float]]] = {}
    for a, action in enumerate(windows.actions):
        mine = train_idx[windows.action[train_idx] == a]
        for s in np.unique(windows.style[mine]):
            take = mine[windows.style[mine] == s]
            if s < 0 or len(np.unique(windows.clip[take])) != 1:
                continue
            others = mine[windows.clip[mine] != windows.clip[take[0]]]
            if not len(others):
                continue
            others = rng.choice(others, min(REPLAY_OTHERS, len(others)), replace=False)
            distance = float(metrics.nearest_distance(windows.joints[others], windows.joints[take]).mean())
            if distance > 0:
                out.setdefault(action, {})[windows.styles[s]] = (windows.joints[take], distance)
    return out


def replay_ratios(gen: Generator, action: str, takes: dict[str, tuple[np.ndarray, float]], frames: int,
                  samples: int = 16, seed: int = 0) -> dict[str, float]:
    """{style: `samples` generated motions' mean distance to their nearest window of the style's
    one take, over the action's other takes' (one_take_styles')}: about 1 where the motions lie
    as far from the take as another take does, near 0 where they replay it."""
    _refuse_unknown_styles(gen, action, takes, "training takes")
    ratios = {}
    for style, (take, others_to_take) in takes.items():
        joints = np.stack([m.joints for m in gen.generate(action, n=samples, frames=frames, seed=seed, style=style)])
        ratios[style] = float(metrics.nearest_distance(joints, take).mean()) / others_to_take
    return ratios


def replay_summary(per_action: dict) -> str:
    """A line: for the actions with one training take per style, the median over those styles of
    replay_ratios per action (range over actions) and the lowest single style."""
    medians = {a: m["replay_ratio"] for a, m in per_action.items() if "replay_ratio" in m}
    if not medians:
        return ""
    low, high = min(medians, key=medians.__getitem__), max(medians, key=medians.__getitem__)
    worst = min(medians, key=lambda a: per_action[a]["replay_ratio_lowest"])
    actions = f"{len(medians)} action" + "s" * (len(medians) != 1)
    return (f"Replay check, styles with one training take ({actions}): generated motions of such a style lie "
            f"{medians[low]:.2f}x ({low}) to {medians[high]:.2f}x ({high}) as far from its take as the take lies from the "
            f"action's other takes (median over its styles; a replay: near 0), lowest single style "
            f"{per_action[worst]['replay_ratio_lowest']:.2f}x ({worst}, {per_action[worst]['replay_ratio_lowest_style']}).")


def held_out_realism(windows, test_idx: np.ndarray, banks: dict[str, np.ndarray], per_action: int = 64,
                     seed: int = 0) -> tuple[dict[str, float], dict[str, list[str | None]]]:
    """{action: mean nearest-training-window distance (m) of up to `per_action` held-out windows}:
    how near a new real take comes to the training data (the yardstick of realism); and
    {action: the style of each of those windows (None: unlabelled)}, for generating the same mix."""
    rng = np.random.default_rng([seed, 8])
    distances, styles = {}, {}
    for a, action in enumerate(windows.actions):
        mine = test_idx[windows.action[test_idx] == a]
        if len(mine):
            pick = rng.choice(mine, min(per_action, len(mine)), replace=False)
            distances[action] = float(metrics.nearest_distance(windows.joints[pick], banks[action]).mean())
            styles[action] = [windows.styles[s] if s >= 0 else None for s in windows.style[pick]]
    return distances, styles


def model_row(folder: str, actions, data_name: str, classifier: MotionClassifier, reference, labels: np.ndarray,
              frames: int, repetitions: int, seed: int, to_classifier=None, banks: dict | None = None,
              held_out_styles: dict | None = None, one_takes: dict | None = None) -> dict:
    """One model's row: `repetitions` times, a sequence per label with fresh noise, measured
    against the reference features."""
    gen = Generator.load(folder)
    if list(gen.actions) != list(actions):
        raise EvaluationError(f"{folder}: its actions ({', '.join(gen.actions[:3])}, ...) are not {data_name}'s "
                              f"({', '.join(actions)})")
    model = torch_generator(gen)
    lengths = np.linalg.norm(gen.rest_offsets, axis=-1)
    runs = []
    for r in range(repetitions):
        rng = np.random.default_rng([seed, r, 1])
        joints = sample_joints(model, labels, frames, lengths, torch.Generator().manual_seed(seed * 1000 + r))
        runs.append(table1_measures(classifier, joints, labels, reference, gen.fps, rng, to_classifier))
    return {"summary": _summarise(runs), "folder": folder, "variant": gen.variant,
            "per_action": generated_action_measures(gen, frames, seed=seed, banks=banks, held_out_styles=held_out_styles,
                                                    one_takes=one_takes)}


ACTION_MEASURES = ("leg_swing", "steps", "speed", "travel_deg", "turn_deg", "lean_deg", "hand_height", "right_wrist_waves",
                   "right_wrist_speed", "pose_diversity", "jitter", "foot_skating", "foot_lift", "nearest_real_m",
                   "nearest_real_matched_m")
ACTION_HEADERS = {"leg_swing": "leg swing (m)", "steps": "steps / 3 s", "ankle_speed": "ankle speed (m/s)",
                  "speed": "speed (m/s)", "travel_deg": "travel dir. (deg)", "lean_deg": "lean (deg)",
                  "hand_height": "hand above shoulder (m)",
                  "turn_deg": "turn (deg)", "right_wrist_waves": "R-wrist waves / 3 s",
                  "right_wrist_speed": "R-wrist speed (m/s)", "pose_diversity": "diversity (m)",
                  "jitter": "jitter (m/s²)", "foot_skating": "foot skating (m/s)", "foot_lift": "lower foot's lift (m)",
                  "nearest_real_m": "nearest training window (m)",
                  "nearest_real_matched_m": "the same, held-out takes' styles (m)"}
REALISM_BANK = 1500  # training windows per action the nearest-window distance searches (the same for data and models)


def generated_action_measures(gen: Generator, frames: int, samples: int = 64, seed: int = 0,
                              long_frames: int = 200, banks: dict | None = None,
                              held_out_styles: dict | None = None, one_takes: dict | None = None) -> dict:
    """The per-action measures of `samples` generated Motions per action, taken on
    Motion.joints (what users receive), with banks (realism_banks) their nearest-training-window
    distance, and with held_out_styles ({action: styles}, held_out_realism's) that distance
    again for `samples` motions in the held-out takes' styles, with one_takes (one_take_styles')
    the replay check (replay_ratios: their median and lowest); plus two checks on walks: the
    leg swing of the last `frames` frames of `long_frames`-frame walks, and how far (m) the
    joints move when the per-frame noise is zeroed (0: the latent is unused)."""
    out: dict = {"actions": {}}
    for action in gen.actions:
        joints = np.stack([m.joints for m in gen.generate(action, n=samples, frames=frames, seed=seed)])
        out["actions"][action] = metrics.action_measures(joints, gen.fps)
        if banks is not None:
            out["actions"][action]["nearest_real_m"] = float(metrics.nearest_distance(joints, banks[action]).mean())
            if held_out_styles and action in held_out_styles and gen.styles:  # a model without styles: any style only
                matched = _in_styles(gen, action, held_out_styles[action], samples, frames, seed)
                out["actions"][action]["nearest_real_matched_m"] = float(metrics.nearest_distance(matched, banks[action]).mean())
        if one_takes and action in one_takes and gen.styles:
            ratios = replay_ratios(gen, action, one_takes[action], frames, seed=seed)
            lowest = min(ratios, key=ratios.__getitem__)
            out["actions"][action].update(replay_ratio=float(np.median(list(ratios.values()))),
                                          replay_ratio_lowest=ratios[lowest], replay_ratio_lowest_style=lowest)
    if "walk" in gen.actions:
        long = gen.generate("walk", n=16, frames=long_frames, seed=seed)
        out["long_walk_leg_swing_last"] = metrics.leg_swing(np.stack([m.joints[-frames:] for m in long]))
        labels = gen.label_vector("walk")[None].repeat(16, 0)
        eps_init, eps = gen.noise(16, frames, seed)
        cond = gen.condition(labels, frames)
        with_noise, without = (gen.features_to_motions(gen.sample_features(cond, e, eps_init), [{}] * 16)
                               for e in (eps, np.zeros_like(eps)))
        out["noise_effect_m"] = float(np.mean([np.linalg.norm(a.joints - b.joints, axis=-1).mean()
                                               for a, b in zip(with_noise, without)]))
    return out


def _refuse_unknown_styles(gen: Generator, action: str, styles, whose: str) -> None:
    """An EvaluationError naming the styles (of `whose` takes) the model does not know."""
    unknown = sorted(set(styles) - set(gen.styles))
    if unknown:
        raise EvaluationError(f"{action}: {whose} in styles the model does not know ({', '.join(unknown)}; "
                              f"it knows {', '.join(gen.styles)})")


def _in_styles(gen: Generator, action: str, styles: list[str | None], samples: int, frames: int,
               seed: int) -> np.ndarray:
    """(samples, frames, 24, 3) joints of motions of `action` whose styles are drawn from
    `styles` (None: no style label). A held-out take of dataset-1 is the only clip of its
    action in its style, so its nearest training windows are of other styles; motions
    generated in those styles meet the same handicap, where any-style motions are measured
    against training takes of their own style."""
    counts = Counter(styles[i] for i in np.random.default_rng([seed, 9]).choice(len(styles), samples))
    _refuse_unknown_styles(gen, action, [s for s in counts if s is not None], "held-out takes")
    joints = [m.joints for k, (style, n) in enumerate(counts.items())
              for m in gen.generate(action, n=n, frames=frames, seed=seed + k, style=style, draw_style=style is not None)]
    return np.stack(joints)


# The per-action goal: every measure that applies within GOAL_RATIO of the training windows' (all
# the action's takes and styles, as "any style" draws them); the direction of travel within
# GOAL_TRAVEL_DEG; an arm action's (fewer than a step per window in the data) legs at most
# GOAL_ARM_LEGS times the data's and its feet sliding under GOAL_ARM_FEET_M_S.
GOAL_RATIO = (0.7, 1.3)
GOAL_TRAVEL_DEG = 30.0
GOAL_ARM_LEGS, GOAL_ARM_FEET_M_S = 2.0, 0.03


def goal_checks(generated: dict, data: dict) -> dict[str, dict]:
    """{check: {"value", "unit", "ok"}} for one action's measures (metrics.action_measures')
    against the data's. What applies: variety always; for locomotion (a step or more per window)
    leg swing, steps, speed and the direction of travel; for an arm action the legs' stillness,
    the feet's sliding and the speed and waves of the wrist that moves more in the data (where it
    moves: 0.2 m/s, 1.5 swings); a turn of 30 degrees or more, a lean of 20 or more, a hand 10 cm
    or more above its shoulder."""
    checks: dict[str, dict] = {}

    def ratio(check: str, measure: str, low: float = GOAL_RATIO[0], high: float = GOAL_RATIO[1]) -> None:
        value = generated[measure] / data[measure] if data[measure] else float("inf")
        checks[check] = {"value": float(value), "unit": "x", "ok": bool(low <= value <= high)}

    ratio("diversity", "pose_diversity")
    if data["steps"] >= 1.0:
        for measure in ("leg_swing", "steps", "speed"):
            ratio(measure.replace("_", " "), measure)
        off = (generated["travel_deg"] - data["travel_deg"] + 180.0) % 360.0 - 180.0
        checks["travel"] = {"value": float(off), "unit": "deg", "ok": bool(abs(off) <= GOAL_TRAVEL_DEG)}
    else:
        ratio("still legs", "leg_swing", 0.0, GOAL_ARM_LEGS)
        checks["planted feet"] = {"value": float(generated["foot_skating"]), "unit": "m/s",
                                  "ok": bool(generated["foot_skating"] < GOAL_ARM_FEET_M_S)}
        side = "left" if data["left_wrist_speed"] > data["right_wrist_speed"] else "right"
        if data[f"{side}_wrist_speed"] >= 0.2:
            ratio(f"{side} wrist speed", f"{side}_wrist_speed")
        if data[f"{side}_wrist_waves"] >= 1.5:
            ratio(f"{side} wrist waves", f"{side}_wrist_waves")
    if abs(data["turn_deg"]) >= 30.0:
        ratio("turn", "turn_deg")
    if data["lean_deg"] >= 20.0:
        ratio("lean", "lean_deg")
    if data["hand_height"] >= 0.1:
        ratio("hand height", "hand_height")
    return checks


def goal_summary(checks: dict[str, dict[str, dict]]) -> str:
    """A line: how many actions meet every check that applies, and the checks missed."""
    missed = [f"{action} {name} {c['value']:.3g}{'x' if c['unit'] == 'x' else ' ' + c['unit']}"
              for action, mine in checks.items() for name, c in mine.items() if not c["ok"]]
    met = sum(all(c["ok"] for c in mine.values()) for mine in checks.values())
    return (f"Per-action goal against the training windows (each measure that applies within {GOAL_RATIO[0]}-{GOAL_RATIO[1]}x, "
            f"travel within {GOAL_TRAVEL_DEG:.0f} degrees, arm actions' legs at most {GOAL_ARM_LEGS:.0f}x and feet under "
            f"{GOAL_ARM_FEET_M_S} m/s; train.evaluate.goal_checks): {met} of {len(checks)} actions meet every check"
            + (f"; missed: {', '.join(missed)}." if missed else "."))


def realism_summary(per_action: dict, data: dict) -> str:
    """A line: each action's nearest-training-window distance over a held-out take's, median and
    range over actions, any-style and (where measured) in the held-out takes' styles."""
    parts = []
    for key, what in (("nearest_real_m", "any style"), ("nearest_real_matched_m", "the held-out takes' styles")):
        ratios = {a: m[key] / data[a][key] for a, m in per_action.items() if key in m and key in data.get(a, {})}
        if ratios:
            low, high = min(ratios, key=ratios.__getitem__), max(ratios, key=ratios.__getitem__)
            parts.append(f"{what}: median {np.median(list(ratios.values())):.2f}x, {ratios[low]:.2f}x ({low}) to "
                         f"{ratios[high]:.2f}x ({high})")
    return ("Nearest training window, generated over held-out (per action): " + "; ".join(parts) + ".") if parts else ""


def _summarise(runs: list[dict]) -> dict:
    return {m: dict(zip(("mean", "interval"), metrics.mean_interval([r[m] for r in runs]))) for m in MEASURES}


def takes_like(windows, train_idx: np.ndarray, takes: dict[int, int], rng: np.random.Generator) -> np.ndarray:
    """Positions in train_idx of the windows of `takes[a]` training clips of each action a,
    drawn at random (all its clips where it has fewer): the training data cut to another set's
    number of takes per action."""
    clips, actions = windows.clip[train_idx], windows.action[train_idx]
    keep = np.zeros(len(train_idx), bool)
    for a, n in takes.items():
        mine = np.unique(clips[actions == a])
        if len(mine):
            keep |= np.isin(clips, rng.choice(mine, min(n, len(mine)), replace=False)) & (actions == a)
    return np.nonzero(keep)[0]


@flushing_denormals
def evaluate_bandai(models_dir: str, classifier_dir: str, data: str = "bandai2", samples: int = 3000,
                    repetitions: int = 20, seed: int = 0, labels: str = "uniform", log=print) -> dict:
    """Table 1 on a Bandai-Namco dataset: ground truth, the bundled default model and every model
    in models_dir (the bundled one once if models_dir holds a copy); the models' labels as
    metrics.sample_labels draws them with the training windows' actions."""
    from . import data as data_mod

    torch.set_num_threads(max(1, os.cpu_count() or 1))
    found = find_models(models_dir)
    folders = with_bundled(found)
    classifier, clf_np = load_exported(classifier_dir)
    windows = data_mod.load_or_build(data, log=log, min_clips=int(clf_np.card.get("min_clips", 1)))
    if list(clf_np.labels) != list(windows.actions):
        raise EvaluationError(f"{classifier_dir}: classifier labels {clf_np.labels} are not {data}'s actions")
    if BUNDLED_ROW in folders and BUNDLED_ROW not in found and list(Generator.load(folders[BUNDLED_ROW]).actions) != list(windows.actions):
        del folders[BUNDLED_ROW]  # the bundled model learned other actions (other data): it has its own report
        if log:
            log(f"the bundled model's actions are not {data}'s: left out of this report")
    train_idx, test_idx = windows.subset("train"), windows.subset("test")
    model_labels = metrics.sample_labels(windows.action[train_idx], len(windows.actions), samples, labels)
    train_features = predict(classifier, windows.joints[train_idx])[0]
    reference = metrics.gaussian(train_features)
    rows: dict[str, dict] = {}
    started = time.time()
    runs, training_mm, matched_mm = [], [], []
    test_takes = {a: len(np.unique(windows.clip[test_idx][windows.action[test_idx] == a]))
                  for a in np.unique(windows.action[test_idx])}
    for r in range(repetitions):
        rng = np.random.default_rng([seed, r, 0])
        idx = rng.choice(test_idx, len(model_labels))
        runs.append(table1_measures(classifier, windows.joints[idx], windows.action[idx], reference, windows.fps, rng))
        # The same protocol on the training clips: where an action has only one to three
        # held-out takes (dataset-1), same-label pairs of test windows come from one take,
        # and the test clips' multimodality reads low (docs/evaluation.md).
        rng = np.random.default_rng([seed, r, 1])
        sel = rng.choice(len(train_idx), len(model_labels))
        training_mm.append(metrics.multimodality(train_features[sel], windows.action[train_idx][sel], rng))
        # ... and on as few training takes per action as the test clips have: if that reads as
        # low as the test clips, their multimodality is their count's, not the data's.
        few = takes_like(windows, train_idx, test_takes, rng)
        sel = rng.choice(len(few), len(model_labels))
        matched_mm.append(metrics.multimodality(train_features[few[sel]], windows.action[train_idx][few[sel]], rng))
    banks = realism_banks(windows, train_idx, seed)
    truth = window_measures(windows, test_idx, windows.actions, seed=seed)
    held_out_distance, held_out_styles = held_out_realism(windows, test_idx, banks, seed=seed)
    for action, distance in held_out_distance.items():
        # the held-out takes are in their own styles: one distance for both realism columns
        truth[action]["nearest_real_m"] = truth[action]["nearest_real_matched_m"] = distance
    one_takes = one_take_styles(windows, train_idx, seed)
    training_windows = window_measures(windows, train_idx, windows.actions, seed=seed)
    rows["ground truth (test clips)"] = {"summary": _summarise(runs), "folder": None, "per_action": {"actions": truth}}
    for name, folder in folders.items():
        rows[name] = model_row(folder, windows.actions, data, classifier, reference, model_labels,
                               windows.joints.shape[1], repetitions, seed, banks=banks, held_out_styles=held_out_styles,
                               one_takes=one_takes)
        generated = rows[name]["per_action"]["actions"]
        rows[name]["per_action"]["goal_checks"] = {a: goal_checks(generated[a], training_windows[a]) for a in generated}
        if log:
            log(f"{name}: FID {rows[name]['summary']['fid']['mean']:.3f}, accuracy {rows[name]['summary']['accuracy']['mean']:.3f} "
                f"({time.time() - started:.0f} s)")
    return {
        "protocol": "bandai", "data": data, "samples": len(model_labels), "labels": labels,
        "label_counts": np.bincount(model_labels, minlength=len(windows.actions)).tolist(),
        "repetitions": repetitions, "seed": seed,
        "classifier": {k: clf_np.card.get(k) for k in ("data", "test_accuracy_windows", "test_accuracy_clips", "test_clips")},
        "reference": f"classifier features of the {len(train_idx)} training windows",
        "training_clips_multimodality": {
            **dict(zip(("mean", "interval"), metrics.mean_interval(training_mm))),
            "clips": int(len(np.unique(windows.clip[train_idx]))), "test_clips": int(len(np.unique(windows.clip[test_idx]))),
            "fewest_test_clips": int(min(test_takes.values())),
            "as_few_takes_as_test": dict(zip(("mean", "interval"), metrics.mean_interval(matched_mm)))},
        "training_windows_per_action": training_windows, "rows": rows, "seconds": time.time() - started,
    }


def humanact12_windows(path: str, frames: int = 60, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """HumanAct12 clips as (N, frames, 24, 3) joints (a random crop per clip, short clips
    padded with their last pose, as Action2Motion) and (N,) coarse labels 0..11."""
    rng = np.random.default_rng(seed)
    joints, labels = [], []
    reader = datasets.iter_humanact12_pkl if str(path).endswith(".pkl") else datasets.iter_humanact12_npy
    for clip in reader(path):
        start = int(rng.integers(0, max(clip.num_frames - frames, 0) + 1))
        joints.append(datasets.crop_or_pad(clip.joints, frames, start))
        labels.append(datasets.HUMANACT12_ACTIONS.index(clip.action))
    if not joints:
        raise EvaluationError(f"{path}: no HumanAct12 clips")
    return np.stack(joints).astype(np.float32), np.array(labels)


@flushing_denormals
def evaluate_humanact12(data_path: str, classifier_path: str, models_dir: str | None = None, samples: int = 3000,
                        repetitions: int = 20, seed: int = 0, labels: str = "uniform", log=print) -> dict:
    """The HumanAct12 protocol: ground truth, and every model in models_dir trained on
    HumanAct12's 12 actions (others are refused: the classifier knows only these); the models'
    labels as metrics.sample_labels draws them with the clips' actions."""
    classifier = load_a2m_checkpoint(classifier_path)
    joints, clip_labels = humanact12_windows(data_path, seed=seed)
    model_labels = metrics.sample_labels(clip_labels, len(datasets.HUMANACT12_ACTIONS), samples, labels)
    camera = datasets.humanact12_camera_to_y_up  # its own inverse: upright -> the classifier's camera frame
    feats, _ = predict(classifier, camera(joints).astype(np.float32))
    reference = metrics.gaussian(feats)
    started = time.time()
    rows = {}
    runs = []
    for r in range(repetitions):
        rng = np.random.default_rng([seed, r, 0])
        idx = rng.choice(len(clip_labels), min(samples, len(clip_labels)), replace=False)
        runs.append(table1_measures(classifier, joints[idx], clip_labels[idx], reference, datasets.HUMANACT12_FPS, rng, camera))
    rows["ground truth"] = {"summary": _summarise(runs), "folder": None}
    for name, folder in (find_models(models_dir).items() if models_dir else []):
        rows[name] = model_row(folder, datasets.HUMANACT12_ACTIONS, "HumanAct12", classifier, reference, model_labels,
                               joints.shape[1], repetitions, seed, camera)
    return {"protocol": "humanact12", "data": data_path, "clips": int(len(clip_labels)), "samples": len(model_labels),
            "labels": labels, "repetitions": repetitions, "seed": seed, "reference": "classifier features of all clips",
            "rows": rows, "seconds": time.time() - started}


def summary_cells(summary: dict) -> list[str]:
    """'mean ± interval' of each measure of a row's summary, in MEASURES order."""
    # "-" for measures added after the summary was made (cards of older evaluations)
    return [f"{summary[m]['mean']:.3f} ± {summary[m]['interval']:.3f}" if m in summary else "-" for m in MEASURES]


def markdown_table(report: dict) -> str:
    """The report as a Markdown table shaped like the paper's Table 1 (mean ± 95% interval)."""
    def order(item):
        name, row = item
        if row["folder"] is None:
            return (0, name)
        variant = row.get("variant", "")
        return (1 + (ROW_ORDER.index(variant) if variant in ROW_ORDER else len(ROW_ORDER)), name)

    lines = ["| method | " + " | ".join(HEADERS[m] for m in MEASURES) + " |", "|---" * (len(MEASURES) + 1) + "|"]
    for name, row in sorted(report["rows"].items(), key=order):
        s = row["summary"]
        label = name if row["folder"] is None else f"{name} ({row['variant']})"
        lines.append(f"| {label} | " + " | ".join(summary_cells(s)) + " |")
    mm = report.get("training_clips_multimodality")
    if mm:
        lines.append(f"\nMultimodality of the training clips, same protocol: {mm['mean']:.3f} ± {mm['interval']:.3f} "
                     f"({mm['clips']} clips; the test clips are {mm['test_clips']}, as few as {mm['fewest_test_clips']} "
                     "for an action, whose same-label pairs then come from one take)"
                     + (f"; on as few training clips per action as the test clips have: {mm['as_few_takes_as_test']['mean']:.3f} "
                        f"± {mm['as_few_takes_as_test']['interval']:.3f}" if "as_few_takes_as_test" in mm else "") + ".")
    return "\n".join(lines) + "\n"


def data_per_action(report: dict) -> dict | None:
    """The ground-truth row's per-action measures of a report, if it has them."""
    truth = next((row for row in report["rows"].values() if row["folder"] is None and "per_action" in row), None)
    return truth["per_action"]["actions"] if truth else None


def action_table_markdown(generated: dict, data: dict) -> list[str]:
    """Markdown lines: one row per action, cells 'data / generated'."""
    lines = ["| action | " + " | ".join(ACTION_HEADERS[m] for m in ACTION_MEASURES) + " |",
             "|---" * (len(ACTION_MEASURES) + 1) + "|"]
    for action, measures in generated["actions"].items():
        nan = float("nan")
        cells = [f"{data[action].get(m, nan):.3g} / {measures.get(m, nan):.3g}" if action in data
                 else f"{measures.get(m, nan):.3g}" for m in ACTION_MEASURES]
        lines.append(f"| {action} | " + " | ".join(cells) + " |")
    goals = goal_summary(generated["goal_checks"]) if "goal_checks" in generated else ""
    for line in (realism_summary(generated["actions"], data), replay_summary(generated["actions"]), goals):
        if line:
            lines.append(f"\n{line}")
    if "noise_effect_m" in generated:
        lines.append(f"\n200-frame walks, leg swing of the last 60 frames: {generated['long_walk_leg_swing_last']:.3f} m "
                     f"(data's 60-frame walks: {data.get('walk', {}).get('leg_swing', float('nan')):.3f}); "
                     f"zeroing the per-frame noise moves a walk's joints by {generated['noise_effect_m']:.4f} m on average.")
    return lines


def per_action_markdown(report: dict) -> str:
    """For every model, a table of the per-action measures: data / generated in each cell."""
    truth = next((row for row in report["rows"].values() if row["folder"] is None and "per_action" in row), None)
    if truth is None:
        return ""
    data = truth["per_action"]["actions"]
    parts = [f"\nPer-action measures on Motion.joints (cells: held-out data / generated; {len(data)} actions):\n"]
    for name, row in report["rows"].items():
        if row["folder"] is None or "per_action" not in row:
            continue
        lines = [f"\n### {name} ({row['variant']})\n", *action_table_markdown(row["per_action"], data)]
        parts.append("\n".join(lines) + "\n")
    return "".join(parts)


def write_report(report: dict, folder: str, name: str) -> list[str]:
    from posegen_core._io import atomic_write

    os.makedirs(folder, exist_ok=True)
    json_path, md_path = os.path.join(folder, f"{name}.json"), os.path.join(folder, f"{name}.md")
    # Model folders inside the repository are written relative to it: no machine's path in a report.
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    portable = {**report, "rows": {
        k: {**row, "folder": os.path.relpath(row["folder"], root)
            if row["folder"] and os.path.abspath(row["folder"]).startswith(root + os.sep) else row["folder"]}
        for k, row in report["rows"].items()}}
    with atomic_write(json_path) as f:
        f.write((json.dumps(portable, indent=2) + "\n").encode())
    with atomic_write(md_path) as f:
        f.write((markdown_table(report) + per_action_markdown(report)).encode())
    return [json_path, md_path]
