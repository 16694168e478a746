"""Export a training run to a numpy model folder (weights.npz + card.json) for posegen_core."""
from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import shlex

import numpy as np
import torch

from posegen_core._io import atomic_write
from posegen_core.sampler.generator import CARD_NAME, FORMAT_VERSION, WEIGHTS_NAME
from posegen_core.sampler.nn import flush_tiny

from . import data as data_mod
from .model import ModelConfig, MotionVAE
from .trainer import BEST_NAME, TrainConfig, TrainingError, fit_take_prior_to_windows, load_checkpoint

# Sampling needs the prior, the decoder and the initial pose generator, not the posterior.
_SAMPLING_PREFIXES = ("prior_", "dec_", "pose_head.", "init_decoder.", "feature_", "take_mean", "take_std", "style_share", "pose_skip")

DATA_CARDS = {
    "bandai": {
        "name": "Bandai-Namco-Research-Motiondataset-1 and -2",
        "licence": "CC BY-NC 4.0 (attribution required, no commercial use); weights trained on it inherit this",
        "attribution": "Bandai Namco Research Inc., Bandai-Namco-Research-Motiondataset",
    },
    "bandai2": {
        "name": "Bandai-Namco-Research-Motiondataset-2",
        "licence": "CC BY-NC 4.0 (attribution required, no commercial use); weights trained on it inherit this",
        "attribution": "Bandai Namco Research Inc., Bandai-Namco-Research-Motiondataset",
    },
}


# How the datasets' style names became one vocabulary, for the card.
STYLE_NOTES = {
    "bandai": "one vocabulary of both datasets' style names: a name in both (active, feminine, normal) is one style, "
              "its takes from both datasets together (the same direction to the actors by the same company); names "
              "that differ stay apart even where they sound alike (dataset-2's elderly, exhausted, masculine, youthful "
              "beside dataset-1's old, tired, masculinity, childish), since each was one dataset's direction to its "
              "own actors: a user picks the one whose look they want",
}


def clips_per_action(windows: data_mod.WindowSet) -> dict[str, int]:
    """{action: training clips}: how many takes each action learned from."""
    train = ~windows.is_test
    return {a: int(len(np.unique(windows.clip[train & (windows.action == i)]))) for i, a in enumerate(windows.actions)}


def model_state_to_arrays(model: MotionVAE, rest_offsets: np.ndarray) -> dict[str, np.ndarray]:
    """The float32 arrays the numpy sampler reads."""
    arrays = {
        k: flush_tiny(v.detach().cpu().numpy().astype(np.float32))
        for k, v in model.state_dict().items()
        if k.startswith(_SAMPLING_PREFIXES)
    }
    arrays["rest_offsets"] = np.asarray(rest_offsets, np.float32)
    return arrays


def write_model(folder: str, arrays: dict[str, np.ndarray], card: dict) -> str:
    """Write weights.npz and card.json (card gets format_version and weights_sha256)."""
    os.makedirs(folder, exist_ok=True)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    blob = buf.getvalue()
    card = {"format_version": FORMAT_VERSION, **card, "weights_sha256": hashlib.sha256(blob).hexdigest()}
    with atomic_write(os.path.join(folder, WEIGHTS_NAME)) as f:
        f.write(blob)
    with atomic_write(os.path.join(folder, CARD_NAME)) as f:
        f.write((json.dumps(card, indent=2) + "\n").encode())
    return folder


def load_run(run_dir: str, last: bool = False) -> tuple[MotionVAE, dict, dict | None]:
    """The trained model of a run folder, the run's checkpoint state, and the monitor row of
    the weights chosen: those of the best free-running monitor score (best.pt) unless `last`
    or the run has no monitor, else the last checkpoint's (its weight average where the run kept
    one; row None)."""
    path = os.path.join(run_dir, "checkpoint.pt")
    if not os.path.exists(path):
        raise TrainingError(f"{path}: no checkpoint (is {run_dir} a training run?)")
    state = load_checkpoint(path)
    weights, row = (state["average"]["model"] if "average" in state else state["model"]), None
    best_path = os.path.join(run_dir, BEST_NAME)
    if not last and os.path.exists(best_path):
        best = load_checkpoint(best_path, "best-weights file")
        weights, row = best["model"], best["monitor"]
    mcfg = ModelConfig(**state["model_config"])
    stats = {k: torch.zeros_like(weights[k]).numpy() for k in ("feature_mean", "feature_std")}
    model = MotionVAE(mcfg, stats["feature_mean"], stats["feature_std"])
    model.load_state_dict(weights)
    model.eval()
    return model, state, row


# TrainConfig fields that `posegen train` has no flag for (they stay at their defaults there).
NO_FLAG_SETTINGS = ("grad_clip", "weight_decay", "style_dropout")


def train_command(tcfg: dict, run_dir: str) -> str:
    """The `posegen train` command of a run's settings (those not at their defaults, as flags),
    for a card exported without the command that ran it (`posegen export`)."""
    words = ["posegen", "train"]
    defaults = dataclasses.asdict(TrainConfig())
    for name, value in tcfg.items():
        if name not in defaults or value == defaults[name] or name in NO_FLAG_SETTINGS:
            continue
        if name == "use_styles":
            words.append("--no-styles")
        elif isinstance(value, bool):
            words.append("--" + name.replace("_", "-"))
        else:
            words += ["--" + name.replace("_", "-"), repr(value) if isinstance(value, float) else shlex.quote(str(value))]
    return " ".join(words + ["--out", shlex.quote(run_dir)])


def export_run(run_dir: str, out_dir: str | None = None, command: str | None = None, metrics: dict | None = None,
               last: bool = False) -> str:
    """Export run_dir's chosen weights (see load_run) to out_dir (default run_dir/model);
    returns the folder."""
    model, state, row = load_run(run_dir, last)
    tcfg, mcfg = state["train_config"], state["model_config"]
    windows = data_mod.load_or_build(tcfg["data"], log=None, min_clips=tcfg.get("min_clips", 1))
    fit_take_prior_to_windows(model, windows, windows.subset("train"))  # the same fit as the monitor's
    history = np.asarray([r[:5] for r in state["history"]])  # rows grew a column per loss term added
    tail = history[-100:] if len(history) else np.zeros((1, 5))
    card = {
        "name": f"posegen-{mcfg['variant']}-{tcfg['data']}",
        "model": {k: mcfg[k] for k in ("variant", "dim_z", "hidden", "decoder_layers", "gcn_channels", "gcn_scales", "gcn_layers")}
                 | ({"gcn_global": True} if mcfg.get("gcn_global") else {})
                 | ({"dim_take": mcfg["dim_take"]} if mcfg.get("dim_take") else {})
                 | ({"pose_skip": True} if mcfg.get("pose_skip") else {}),
        "actions": windows.actions,
        "styles": windows.styles if tcfg["use_styles"] else [],
        "fps": windows.fps,
        "frames": int(windows.features.shape[1]),
        "training": {
            "data": DATA_CARDS.get(tcfg["data"], {"name": tcfg["data"], "licence": "see the data's own licence"}),
            "train_windows": int(len(windows.subset("train"))),
            "clips_per_action": clips_per_action(windows),
            "styles_per_dataset": STYLE_NOTES.get(tcfg["data"]),
            "settings": tcfg,
            "iterations_done": int(state["iteration"]),
            "exported_iteration": int(row["iteration"]) if row else int(state["iteration"]),
            "exported_because": ("best free-running monitor score" if row else "last checkpoint")
                                + (f" of the weight average (decay {tcfg['ema_decay']:g})" if tcfg.get("ema_decay") else ""),
            "monitor": row,
            "fixed_features": [int(i) for i in np.flatnonzero(~model.get_buffer("feature_active").numpy())],
            "started_from": state.get("lineage", []),
            "command": command or train_command(tcfg, run_dir),
            "final_loss_mean_last_100": {"total": float(tail[:, 1].mean()), "mse": float(tail[:, 2].mean()),
                                         "kl": float(tail[:, 3].mean()),
                                         "kl_f": float(tail[:, 4].mean()) if tail.shape[1] > 4 else None},
        },
        "metrics": {},
    }
    folder = out_dir or os.path.join(run_dir, "model")
    arrays = model_state_to_arrays(model, windows.rest_offsets)
    write_model(folder, arrays, card)
    # Figures measured on the exported numpy model itself, then recorded in its card.
    from posegen_core.sampler.generator import Generator

    card["metrics"] = {"root_speed": root_speed_table(Generator.load(folder), windows), **(metrics or {})}
    write_model(folder, arrays, card)
    with open(os.path.join(folder, CARD_NAME), encoding="utf-8") as f:
        written = json.load(f)
    with atomic_write(os.path.join(folder, "MODEL_CARD.md")) as f:
        f.write(model_card_markdown(written).encode())
    return folder


def record_metrics(folder: str, key: str, value) -> None:
    """Add a measured figure to a model folder's card (card.json and MODEL_CARD.md); the
    weights and their sha256 stay as they are."""
    path = os.path.join(folder, CARD_NAME)
    with open(path, encoding="utf-8") as f:
        card = json.load(f)
    card.setdefault("metrics", {})[key] = value
    with atomic_write(path) as f:
        f.write((json.dumps(card, indent=2) + "\n").encode())
    with atomic_write(os.path.join(folder, "MODEL_CARD.md")) as f:
        f.write(model_card_markdown(card).encode())


def model_card_markdown(card: dict) -> str:
    """The card as a page for people: data and licence, command, settings, figures."""
    t = card["training"]
    rows = "\n".join(
        f"| {a} | {v['data_m_per_s']:.3f} | {v['generated_m_per_s']:.3f} |" for a, v in card["metrics"]["root_speed"].items()
    )
    loss = t["final_loss_mean_last_100"]
    variant = card["model"]["variant"]
    parts = ("Action2Motion-style temporal VAE" + (" + initial pose generator" if variant in ("ipg", "full") else "")
             + (" + multi-scale GCN decoder" if variant in ("gcn", "full") else "")
             + (" with a global path to the root and heading" if card["model"].get("gcn_global") else "")
             + (f", a take latent of {card['model']['dim_take']} (one draw per sequence, from the action's and style's "
                "takes; any style draws one of the action's styles in its training windows' shares)"
                if card["model"].get("dim_take") else "")
             + (", a decoder output that moves a learnt share of the way to the previous frame" if card["model"].get("pose_skip") else ""))
    final = f"total {loss['total']:.4f}, MSE {loss['mse']:.4f}, KL {loss['kl']:.3f}"
    lineage = _lineage_markdown(t.get("started_from", []), t["settings"].get("init_from"))
    return f"""# Model card: {card['name']}

- Model: PoseGen `{variant}` ({parts}), dim_z {card['model']['dim_z']}, hidden {card['model']['hidden']}.
- Actions{' (training clips)' if t.get('clips_per_action') else ''}: {_actions_markdown(card)}.
- Styles (optional condition): {', '.join(card['styles']) or 'none'}{_styles_note(t)}.
- Output: {card['frames']} frames at {card['fps']:g} fps per trained sequence (longer ones are generated autoregressively).
- Training data: {t['data']['name']} ({t['train_windows']} training windows of 60 frames; a fixed 10% of clips held out).
- Licence of the data, and so of these weights: {t['data']['licence']}. {t['data'].get('attribution', '')}
- Command: `{t['command']}` ({t['iterations_done']} iterations, batch {t['settings']['batch_size']}, {_lr_text(t['settings'])}).
{lineage}{_chosen_markdown(t)}- Final training loss (mean of the last 100 iterations): {final}.
- Weights sha256: `{card['weights_sha256']}`.

Mean horizontal pelvis speed per action (m/s), training data beside 64 generated 60-frame samples:

| action | data | generated |
|---|---|---|
{rows}
{_table1_markdown(card["metrics"].get("table1"))}{_table1_markdown(card["metrics"].get("table1_data_labels"))}"""


def _actions_markdown(card: dict) -> str:
    clips = card["training"].get("clips_per_action") or {}
    return ", ".join(f"{a} ({clips[a]})" if a in clips else a for a in card["actions"])


def _styles_note(training: dict) -> str:
    note = training.get("styles_per_dataset")
    return f" ({note})" if note else ""


def _chosen_markdown(training: dict) -> str:
    """Which weights were exported and why, and the features held fixed (cards before 2026-12-15 lack both)."""
    text = ""
    if "exported_iteration" in training:
        text += f"- Exported weights: iteration {training['exported_iteration']} ({training['exported_because']}"
        row = training.get("monitor")
        text += f", score {row['score']:.3f}).\n" if row else ").\n"
    if training.get("fixed_features"):
        text += (f"- Features held at their data mean (constant in the data, not predicted): "
                 f"{', '.join(map(str, training['fixed_features']))}.\n")
    return text


def _lr_text(settings: dict) -> str:
    if settings.get("lr_final", 0) > 0:
        return f"Adam lr {settings['lr']:g} cosine-decayed to {settings['lr_final']:g}"
    return f"Adam lr {settings['lr']:g}"


def _lineage_markdown(lineage: list, init_from: str | None) -> str:
    """One line per earlier run the weights started from (posegen train --init-from), oldest
    first, each with its command: its folder is the one the next run's --init-from names
    (init_from: this run's)."""
    def which(run: dict) -> str:  # a run's last weights, or those its monitor chose earlier (best.pt)
        planned = run["train_config"]["iterations"]
        done = run["iterations"]
        return f"a run of {done} iterations" if done == planned else f"iteration {done} of a run of {planned} iterations"

    folders = [os.path.dirname(run["train_config"].get("init_from") or "") for run in lineage[1:]]
    folders.append(os.path.dirname(init_from or ""))
    return "".join(
        f"- Started from the weights of {which(run)} ({run['train_config']['variant']}, "
        f"batch {run['train_config']['batch_size']}, {_lr_text(run['train_config'])}, "
        f"lambda_f {run['train_config'].get('lambda_f', 1e-3):g}): `{train_command(run['train_config'], folder or 'RUN')}`.\n"
        for run, folder in zip(lineage, folders))


def _table1_markdown(table1: dict | None) -> str:
    if not table1:
        return ""
    from .evaluate import HEADERS, MEASURES, action_table_markdown, summary_cells

    labels = {"uniform": "", "data": ", labels in the training data's proportions"}[table1.get("labels", "uniform")]
    text = (f"\nEvaluation ({table1['protocol']} protocol{labels}, {table1['samples']} samples x {table1['repetitions']} "
            f"repetitions, mean ± 95% interval; `{table1['command']}`):\n\n| " + " | ".join(HEADERS[m] for m in MEASURES)
            + " |\n|" + "---|" * len(MEASURES) + f"\n| {' | '.join(summary_cells(table1['summary']))} |\n")
    if table1.get("per_action") and table1.get("data_per_action"):
        text += ("\nPer action, on the Motion.joints of 64 generated 60-frame motions (cells: held-out data / "
                 "generated):\n\n" + "\n".join(action_table_markdown(table1["per_action"], table1["data_per_action"])) + "\n")
    return text


def root_speed_table(gen, windows: data_mod.WindowSet, samples: int = 64, frames: int = 60, seed: int = 0) -> dict:
    """Mean horizontal pelvis speed (m/s) per action: training data beside generated samples."""
    step = np.linalg.norm(windows.features[..., [0, 2]], axis=-1)[:, 1:]  # (N, T-1) metres per frame
    table = {}
    for a, action in enumerate(windows.actions):
        real = float(step[windows.action == a].mean() * windows.fps)
        motions = gen.generate(action, n=samples, frames=frames, seed=seed)
        root = np.stack([m.root_translation for m in motions])
        fake = float(np.linalg.norm(np.diff(root[..., [0, 2]], axis=1), axis=-1).mean() * gen.fps)
        table[action] = {"data_m_per_s": round(real, 3), "generated_m_per_s": round(fake, 3)}
    return table
