"""The `posegen` command line. Training commands import torch lazily; the rest is numpy."""
from __future__ import annotations

import argparse
import os
import signal
import sys

from posegen.train.paths import models_dir
from posegen_core.errors import PoseGenError

DEFAULT_CLASSIFIER = os.path.join(models_dir(), "classifier-bandai2")


def _bvh_options(args):
    from posegen.formats import BvhOptions

    return BvhOptions(order=args.euler, units=args.units, naming=args.naming)


def _guide_options(args):
    from posegen.exporters.guides.guide_args import guide_options

    return guide_options(args)


def _cmd_generate(args) -> int:
    from posegen import options, pipeline
    from posegen.formats import parse_formats, write_motions

    formats = parse_formats(args.format)  # before any work, so a typo writes nothing
    bvh_options, guide_options = _bvh_options(args), _guide_options(args)
    segments = _segments(args.segment) if args.subcommand == "timeline" else ()
    declared = options.TIMELINE if segments else options.GENERATE
    request = pipeline.Request.make(model=args.model, segments=segments, **options.values_of(args, declared))
    motions = pipeline.generate(request)
    os.makedirs(args.out, exist_ok=True)
    name = "+".join(a for a, _ in segments) if segments else args.action
    stem = name + (f"_{args.style}" if args.style else "")
    title = None if args.no_preview else f"{name} ({pipeline.generator(args.model).variant}, seed {args.seed})"
    written = write_motions(motions, args.out, stem, formats, bvh=bvh_options, body=not args.no_body,
                            guides=guide_options, preview_title=title)
    for p in written:
        print(p)
    return 0


def _segments(specs: list[str] | None) -> tuple[tuple[str, int], ...]:
    """--segment ACTION:FRAMES (repeated) -> ((action, frames), ...)."""
    out = []
    for spec in specs or []:
        action, _, frames = spec.rpartition(":")
        if not action or not frames.lstrip("-").isdigit():
            raise PoseGenError(f"--segment must look like walk:60 (an action and its frames), got {spec!r}")
        out.append((action, int(frames)))
    if not out:
        raise PoseGenError("a timeline needs at least one --segment ACTION:FRAMES")
    return tuple(out)


def _cmd_batch(args) -> int:
    from posegen import batch

    return batch.main(args, _bvh_options, _guide_options)


def _cmd_guides(args) -> int:
    from posegen import pipeline
    from posegen.formats import write_motions

    guides = _guide_options(args)  # before any work, so a bad flag writes nothing
    motions = pipeline.read(args.input, _retarget_options(args), args.foot_lock)
    os.makedirs(args.out, exist_ok=True)
    stem = os.path.splitext(os.path.basename(args.input))[0]
    for p in write_motions(motions, args.out, stem, ["openpose"], guides=guides):
        print(p)
    return 0


def _retarget_options(args):
    from posegen_core.motion.retarget import RetargetOptions

    return RetargetOptions.from_json_map(args.joint_map, scale=args.scale, up=args.up, keep_first_frame=args.keep_first_frame)


def _cmd_convert(args) -> int:
    from posegen import streaming  # pipeline.convert, a big BVH in chunks

    for p in streaming.convert(args.input, args.output, bvh=_bvh_options(args), body=not args.no_body,
                               retarget=_retarget_options(args), foot_lock=args.foot_lock):
        print(p)
    return 0


def _cmd_preview(args) -> int:
    from posegen.exporters.preview import write_strip
    from posegen.formats import READ_EXTENSIONS, read_motions
    from posegen.train import datasets

    if args.input.lower().endswith(READ_EXTENSIONS):
        motions = read_motions(args.input, _retarget_options(args))
    else:
        clips = datasets.open_dataset(args.input)
        motions = []
        for clip in clips:
            if args.clip is None or args.clip in clip.name:
                from posegen_core.motion.motion import Motion

                motions.append(Motion.from_joints(clip.joints, clip.fps, action=clip.action, style=clip.style))
                break
        if not motions:
            raise PoseGenError(f"no clip matching {args.clip!r} in {args.input}")
    write_strip(motions, args.out, every=args.every, title=os.path.basename(args.input))
    print(args.out)
    return 0


def _cmd_data_stats(args) -> int:
    from collections import Counter

    from posegen.train import datasets

    clips: Counter[tuple[str, str]] = Counter()
    frames: Counter[tuple[str, str]] = Counter()
    for clip in datasets.open_dataset(args.dataset, options=_retarget_options(args)):
        key = (clip.action, clip.style or "-")
        clips[key] += 1
        frames[key] += clip.num_frames
    actions = sorted({a for a, _ in clips})
    styles = sorted({s for _, s in clips})
    print(f"{'action':24s} " + " ".join(f"{s[:10]:>10s}" for s in styles) + f" {'clips':>7s} {'frames':>8s}")
    for a in actions:
        row = [clips[(a, s)] for s in styles]
        print(f"{a:24s} " + " ".join(f"{c:10d}" for c in row) + f" {sum(row):7d} {sum(frames[(a, s)] for s in styles):8d}")
    print(f"{'total':24s} " + " ".join(f"{sum(clips[(a, s)] for a in actions):10d}" for s in styles)
          + f" {sum(clips.values()):7d} {sum(frames.values()):8d}")
    return 0


def train_config(args):
    """The TrainConfig of parsed `posegen train` arguments."""
    from posegen.train.trainer import TrainConfig

    return TrainConfig(data=args.data, variant=args.variant, gcn_global=args.gcn_global, take_latent=args.take_latent, hidden=args.hidden,
                      pose_skip=args.pose_skip, pose_skip_lr_scale=args.pose_skip_lr_scale,
                      lambda_take=args.lambda_take, iterations=args.iterations,
                      batch_size=args.batch_size,
                      lr=args.lr, seed=args.seed, threads=args.threads, use_styles=not args.no_styles,
                      checkpoint_every=args.checkpoint_every, lambda_f=args.lambda_f, lr_final=args.lr_final,
                      init_from=args.init_from, lambda_kld=args.lambda_kld, lambda_vel=args.lambda_vel,
                      lambda_contact=args.lambda_contact, lambda_free=args.lambda_free,
                      lambda_heading=args.lambda_heading, lambda_rollout=args.lambda_rollout, free_split=args.free_split,
                      lambda_ground=args.lambda_ground, lambda_slide=args.lambda_slide,
                      lambda_clearance=args.lambda_clearance, lambda_drag=args.lambda_drag,
                      lambda_lean=args.lambda_lean, lambda_stance=args.lambda_stance,
                      lambda_adv=args.lambda_adv,
                      tf_ratio=args.tf_ratio, tf_mode=args.tf_mode, detach_feedback=args.detach_feedback,
                      monitor_every=args.monitor_every, ema_decay=args.ema_decay,
                      monitor_classifier=args.monitor_classifier, min_clips=args.min_clips, balance=args.balance)


def _cmd_train(args) -> int:
    from posegen.train.trainer import train

    train(train_config(args), args.out)
    if not args.no_export and int(os.environ.get("RANK", "0")) == 0:
        from posegen.train.export import export_run

        print(export_run(args.out, command=args.invocation))
    return 0


def _cmd_train_classifier(args) -> int:
    from posegen.train.classifier import export_classifier, train_classifier

    model, card = train_classifier(args.data, iterations=args.iterations, seed=args.seed, threads=args.threads,
                                   min_clips=args.min_clips)
    card["command"] = args.invocation
    print(export_classifier(model, args.out, card))
    print(f"test accuracy: {card['test_accuracy_windows']:.3f} (windows), {card['test_accuracy_clips']:.3f} (clips)")
    return 0


def _cmd_eval(args) -> int:
    from posegen.train import evaluate

    data_name = args.data or "bandai2"
    if args.protocol == "bandai":
        classifier = args.classifier
        if classifier == DEFAULT_CLASSIFIER and data_name == "bandai":  # both datasets: their own classifier
            classifier = os.path.join(models_dir(), "classifier-bandai")
        report = evaluate.evaluate_bandai(args.models or models_dir(), classifier, data=data_name, samples=args.samples,
                                          repetitions=args.repetitions, seed=args.seed, labels=args.labels)
    elif args.protocol == "directed":
        from posegen import evaluate_directed

        model = args.models  # one model folder; default the bundled model
        rows = evaluate_directed.measure(model)
        for p in evaluate_directed.write_report(rows, args.report, model, args.invocation):
            print(p)
        print(evaluate_directed.markdown_table(rows), end="")
        return 0
    elif args.protocol == "humanact12":
        if not args.data:
            raise evaluate.EvaluationError("--protocol humanact12 needs --data PATH (a HumanAct12 folder or humanact12poses.pkl)")
        from posegen.train.paths import shared_dir

        clf = args.classifier if args.classifier != DEFAULT_CLASSIFIER else os.path.join(
            shared_dir(), "models", "a2m-humanact12-classifier", "action_recognition_model_humanact12.tar")
        report = evaluate.evaluate_humanact12(args.data, clf, args.models, samples=args.samples,
                                              repetitions=args.repetitions, seed=args.seed, labels=args.labels)
    else:
        raise evaluate.EvaluationError(f"unknown protocol {args.protocol!r}; valid: bandai, humanact12, directed")
    report["command"] = args.invocation
    suffix = "" if args.labels == "uniform" else f"-{args.labels}-labels"
    both = "-both-datasets" if args.protocol == "bandai" and data_name == "bandai" else ""
    for p in evaluate.write_report(report, args.report, f"table1-{args.protocol}{both}{suffix}"):
        print(p)
    if args.update_cards:
        from posegen.train.export import record_metrics

        for row in report["rows"].values():
            if row["folder"]:
                record = {"protocol": args.protocol, "labels": args.labels, "samples": report["samples"],
                          "repetitions": report["repetitions"], "command": report["command"], "summary": row["summary"]}
                if args.labels == "uniform":  # the per-action measures do not depend on the label mix: one copy
                    record.update(per_action=row.get("per_action"), data_per_action=evaluate.data_per_action(report))
                record_metrics(row["folder"], "table1" + suffix.replace("-", "_"), record)
    print(evaluate.markdown_table(report), end="")
    return 0


def _cmd_interpolate(args) -> int:
    from posegen.exporters.preview import write_strip
    from posegen_core.sampler.generator import Generator

    formats = None
    if args.motions:  # everything checked before the first file is written
        from posegen.formats import parse_formats

        formats = parse_formats(args.format)
    if args.every < 1:
        raise PoseGenError(f"--every must be at least 1, got {args.every}")
    gen = Generator.load(args.model)
    motions = gen.interpolate(args.from_action, args.to_action, steps=args.steps, frames=args.frames, seed=args.seed,
                              style=args.style)
    kind = "within" if args.from_action == args.to_action else "between"
    titles = [f"alpha {m.metadata['alpha']:.2f} ({m.action})" for m in motions]
    write_strip(motions, args.out, every=args.every, title=f"{args.from_action} -> {args.to_action} ({kind} actions)",
                titles=titles)
    print(args.out)
    if formats:
        from posegen.formats import write_motions

        os.makedirs(args.motions, exist_ok=True)
        stem = f"{args.from_action}-to-{args.to_action}"
        for p in write_motions(motions, args.motions, stem, formats):
            print(p)
    return 0


def _cmd_export(args) -> int:
    from posegen.train.export import export_run

    print(export_run(args.run, out_dir=args.out, command=args.command, last=args.last))
    return 0


def _model_labels() -> str:
    """The bundled model's actions and styles, for --help (read from its card, no weights)."""
    import json

    from posegen_core.sampler.generator import CARD_NAME, DEFAULT_MODEL_DIR

    try:
        with open(os.path.join(DEFAULT_MODEL_DIR, CARD_NAME), encoding="utf-8") as f:
            card = json.load(f)
        return (f"actions of the bundled model: {', '.join(card['actions'])}\n"
                f"styles: {', '.join(card['styles']) or 'none'}")
    except (OSError, ValueError, KeyError, TypeError):
        return ""


def _add_file_options(parser: argparse.ArgumentParser, foot_lock: bool = True) -> None:
    from posegen import options
    from posegen.exporters.bvh.writer import UNITS
    from posegen_core.geometry.rotations import EULER_ORDERS

    parser.add_argument("--units", default="m", choices=tuple(UNITS), help="BVH units")
    parser.add_argument("--euler", default="ZXY", choices=EULER_ORDERS, help="BVH rotation channel order")
    options.add_arguments(parser, options.EXPORT)
    parser.add_argument("--no-body", action="store_true", help="glTF: skeleton only, no skinned body mesh")
    if foot_lock:  # a file from another tool is kept as it is unless asked
        parser.add_argument("--foot-lock", action="store_true",
                            help="pin planted feet (contacts from toe height and speed, two-bone leg IK)")


def _add_retarget_options(parser: argparse.ArgumentParser) -> None:
    from posegen_core.motion.retarget import UP_AXES

    g = parser.add_argument_group("BVH and glTF from other tools (default: decided from the file)")
    g.add_argument("--scale", type=float, default=None, help="metres per file unit (default: from the bone lengths)")
    g.add_argument("--up", default="auto", choices=UP_AXES, help="the file's up axis")
    g.add_argument("--joint-map", default=None, metavar="FILE.json", help="{SMPL joint: file joint} for unknown skeletons")
    g.add_argument("--keep-first-frame", action="store_true", help="keep a reference T-pose first frame")


def build_parser() -> argparse.ArgumentParser:
    from posegen import options
    from posegen.exporters.guides.guide_args import add_guide_arguments
    from posegen.formats import FORMATS
    from posegen.train.metrics import LABEL_MIXES
    from posegen_core.sampler.generator import VARIANTS

    p = argparse.ArgumentParser(prog="posegen", description="Generate human motion from an action label.")
    sub = p.add_subparsers(dest="subcommand", required=True)

    labels = _model_labels()
    for name, declared, help_text in (
            ("generate", options.GENERATE, "sample motions with a trained model (default: the bundled one), directed "
                                           "along a path, for a length, as a loop, from and to given poses"),
            ("timeline", options.TIMELINE, "one motion through several actions in turn (--segment walk:60 --segment "
                                           "run:40 ...), directed as generate's")):
        g = sub.add_parser(name, help=help_text, epilog=labels, formatter_class=argparse.RawDescriptionHelpFormatter)
        if name == "timeline":
            g.add_argument("--segment", action="append", metavar="ACTION:FRAMES",
                           help="an action and its frames, in order (repeat the flag)")
        options.add_arguments(g, declared)
        g.add_argument("--model", default=None, help="model folder (default: bundled model)")
        g.add_argument("--format", default="npz,bvh,glb", help=f"comma-separated output formats ({', '.join(FORMATS)})")
        g.add_argument("--out", default="out")
        g.add_argument("--no-preview", action="store_true")
        _add_file_options(g, foot_lock=False)
        add_guide_arguments(g)
        g.set_defaults(func=_cmd_generate)

    b = sub.add_parser("batch", help="many motions as one job (flags or --job FILE.json) on Ray: deterministic, "
                                     "resumable shards and a manifest of every file (docs/batch.md)",
                       description="--action and --style take comma-separated lists; --count and --seed are per "
                                   "action and style (motion i's seed derives from --seed, the action, style and i).",
                       epilog=labels, formatter_class=argparse.RawDescriptionHelpFormatter)
    b.add_argument("--job", default=None, metavar="JOB.json",
                   help="the job's fields by flag name ({\"action\": [\"walk\", \"run\"], \"count\": 1000, ...}); flags "
                        "given here override it")
    options.add_arguments(b, options.GENERATE)
    b.add_argument("--model", default=None, help="model folder (default: bundled model)")
    b.add_argument("--format", default="npz", help=f"comma-separated output formats ({', '.join(FORMATS)})")
    b.add_argument("--out", default="out/batch", help="the job's folder (run the job again into it to resume)")
    b.add_argument("--shard-size", type=int, default=16, help="motions per task")
    b.add_argument("--workers", type=int, default=2,
                   help="local Ray workers (0: in this process, without Ray); ignored with --address")
    b.add_argument("--address", default=None, help="a running Ray cluster's address (ray start --head prints it)")
    b.add_argument("--quiet", action="store_true", help="no progress lines")
    _add_file_options(b, foot_lock=False)
    add_guide_arguments(b)
    b.set_defaults(func=_cmd_batch, _parser=b)

    c = sub.add_parser("convert", help="convert a motion file: .bvh, .glb (any known skeleton; .vrm, .vrma) or .npz to .bvh, .glb or .npz")
    c.add_argument("input")
    c.add_argument("output")
    _add_file_options(c)
    _add_retarget_options(c)
    c.set_defaults(func=_cmd_convert)

    gd = sub.add_parser("guides", help="pose guides for video models (OpenPose JSON, DWPose images, ...) of a motion file: "
                                       ".bvh, .glb (any known skeleton; .vrm, .vrma) or .npz")
    gd.add_argument("input")
    gd.add_argument("--out", default="out")
    gd.add_argument("--foot-lock", action="store_true", help="pin planted feet first")
    add_guide_arguments(gd)
    _add_retarget_options(gd)
    gd.set_defaults(func=_cmd_guides)

    v = sub.add_parser("preview", help="stick-figure strip of a .bvh, .glb or .npz motion file, or a dataset clip")
    v.add_argument("input")
    v.add_argument("--clip", default=None, help="with a dataset: part of the clip name")
    v.add_argument("--every", type=int, default=8)
    v.add_argument("--out", default="strip.png")
    _add_retarget_options(v)
    v.set_defaults(func=_cmd_preview)

    d = sub.add_parser("data", help="dataset tools")
    dsub = d.add_subparsers(dest="data_command", required=True)
    s = dsub.add_parser("stats", help="clips and frames per action and style")
    s.add_argument("dataset", help="bandai (both), bandai2, bandai1 or a path")
    _add_retarget_options(s)
    s.set_defaults(func=_cmd_data_stats)

    t = sub.add_parser("train", help="train a model (needs the train extra: torch)")
    t.add_argument("--data", default="bandai2", help="bandai (datasets 1 and 2), bandai2, bandai1 or a path")
    t.add_argument("--variant", default="full", choices=VARIANTS)
    t.add_argument("--gcn-global", action="store_true",
                   help="gcn and full: add a linear path from the decoder state to the root step and the first bone of "
                        "each kinematic chain (the body's heading), beside the GCN's per-joint outputs (the paper's head "
                        "has none; docs/EXPERIMENTS.md, \"Why the GCN decoder loses turns\")")
    t.add_argument("--hidden", type=int, default=128, metavar="H",
                   help="units of every GRU (and the layers beside them); more than the --init-from model's widens it: "
                        "it starts making that model's motions, the new units joining as they learn")
    t.add_argument("--take-latent", type=int, default=0, metavar="K",
                   help="add a take latent of K numbers: one draw per sequence that the decoder reads at every "
                        "step (what makes one take differ from another: a bow's depth, a wave's width), encoded "
                        "from the whole window, standard normal prior, KL weighted by --lambda-take. With "
                        "--init-from a model without one, it starts making that model's motions")
    t.add_argument("--lambda-take", type=float, default=1e-3, help="weight of the take latent's KL")
    t.add_argument("--lambda-rollout", type=float, default=0.0,
                   help="weight of the free-running rollouts' joints against their windows' frame by frame (as "
                        "the MSE, summed over frames); the rollouts then start from their window's first frame "
                        "(with --take-latent every rollout reads its window's posterior take, which under this term "
                        "has to carry what the window does next)")
    t.add_argument("--pose-skip", action="store_true",
                   help="the decoder's output moves a learnt share of the way to the previous frame, per feature "
                        "(it starts at zero: with --init-from a model without it, it starts making that model's motions)")
    t.add_argument("--pose-skip-lr-scale", type=float, default=100.0,
                   help="the skip share's learning rate as a multiple of the rest's (100 for fine-tunes at 1e-4; "
                        "make train-bundled's first run, from scratch at 1e-3, takes 10)")
    t.add_argument("--iterations", type=int, default=3000)
    t.add_argument("--batch-size", type=int, default=128)
    t.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (Action2Motion: 2e-4 for 50k iterations)")
    t.add_argument("--lr-final", type=float, default=0.0,
                   help="cosine-decay the learning rate from --lr to this over the run (default: constant)")
    t.add_argument("--init-from", default="", metavar="CHECKPOINT",
                   help="start from an earlier run's checkpoint.pt (weights and Adam state; same model settings), "
                        "or from its best.pt (the weights its monitor chose; fresh Adam state)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--lambda-f", type=float, default=1.0,
                   help="weight of the initial pose generator's KL L_f (the paper gives none; 1e-3 lets the first poses drift)")
    t.add_argument("--lambda-kld", type=float, default=1e-3, help="weight of the prior KL (Action2Motion: 1e-3)")
    t.add_argument("--lambda-vel", type=float, default=1.0, help="weight of the joint-velocity MSE (against jitter)")
    t.add_argument("--lambda-contact", type=float, default=0.0,
                   help="weight of the feet's steps where the data's stand (against sliding and shuffling feet)")
    t.add_argument("--lambda-free", type=float, default=0.0,
                   help="weight of a free-running rollout's speeds and accelerations per joint against its data "
                        "window's (against restless legs and jitter under the prior's noise); a quarter of each "
                        "batch is rolled out")
    t.add_argument("--free-split", action="store_true",
                   help="with --lambda-free: average its gap over the joints the data moves and those it holds still "
                        "apart, then add the two (a waving wrist then weighs as much as the still legs)")
    t.add_argument("--lambda-heading", type=float, default=0.0,
                   help="weight of the body's turn (the hips' and shoulders' line about the vertical) against the "
                        "data's: frame by frame, and over the whole window in free-running rollouts (against "
                        "turning walks that turn too little)")
    t.add_argument("--lambda-ground", type=float, default=0.0,
                   help="weight of a free-running rollout's lower foot's height over its floor against its data "
                        "window's (against walks whose feet both leave the ground at each bob)")
    t.add_argument("--lambda-slide", type=float, default=0.0,
                   help="weight of a free-running rollout's feet's sliding while on the floor against its data "
                        "window's (against feet that slide where the data's stand)")
    t.add_argument("--lambda-clearance", type=float, default=0.0,
                   help="weight of a free-running rollout's moving toes' height over the floor against its data "
                        "window's (against a swinging foot that drags along the floor)")
    t.add_argument("--lambda-drag", type=float, default=0.0,
                   help="weight of a free-running rollout's toes' speed while they touch the floor against its data "
                        "window's (against a toe that skims the floor as it leaves or lands)")
    t.add_argument("--lambda-lean", type=float, default=0.0,
                   help="weight of a free-running rollout's trunk lean (at its deepest and on average) against its "
                        "data window's (against a bow that hardly bends)")
    t.add_argument("--lambda-stance", type=float, default=0.0,
                   help="weight of a free-running rollout's ankles' spread (how much their distance varies) against "
                        "its data window's (against legs that drift where the data's stand still)")
    t.add_argument("--lambda-adv", type=float, default=0.0,
                   help="weight of a critic's verdict on free-running rollouts (a critic trained beside the model "
                        "to tell them from data windows; one process)")
    t.add_argument("--tf-ratio", type=float, default=0.6, help="share of sequences (or frames) fed the model's own outputs")
    t.add_argument("--tf-mode", default="sequence", choices=("sequence", "frame"),
                   help="own outputs for whole sequences (Action2Motion's trainer) or frame by frame")
    t.add_argument("--detach-feedback", action="store_true", help="no gradient through the fed-back outputs")
    t.add_argument("--ema-decay", type=float, default=0.0,
                   help="keep a moving average of the weights with this decay (e.g. 0.995); the monitor and the "
                        "export use it (default 0: off)")
    t.add_argument("--threads", type=int, default=1)
    t.add_argument("--checkpoint-every", type=int, default=250)
    t.add_argument("--monitor-every", type=int, default=250,
                   help="free-running monitor every this many iterations (0: off); it picks the exported weights")
    t.add_argument("--monitor-classifier", default="", metavar="DIR",
                   help="an exported classifier (e.g. models/classifier-bandai2): the monitor also takes Table 1's FID, "
                        "foot skating and jitter on 300 samples per action and counts them as half the score that "
                        "picks the exported weights")
    t.add_argument("--min-clips", type=int, default=1,
                   help="train only the actions with at least this many training clips (the others are named)")
    t.add_argument("--balance", type=float, default=0.0,
                   help="draw windows with probability ~ (windows of their action)^-B: 0 as they come, 1 every action "
                        "equally often")
    t.add_argument("--no-styles", action="store_true")
    t.add_argument("--no-export", action="store_true")
    t.add_argument("--out", required=True)
    t.set_defaults(func=_cmd_train)

    tc = sub.add_parser("train-classifier", help="train the evaluation classifier (Action2Motion's architecture)")
    tc.add_argument("--data", default="bandai2", help="bandai (datasets 1 and 2), bandai2, bandai1 or a path")
    tc.add_argument("--min-clips", type=int, default=1,
                    help="only the actions with at least this many training clips (as the models are trained)")
    tc.add_argument("--iterations", type=int, default=2000)
    tc.add_argument("--seed", type=int, default=0)
    tc.add_argument("--threads", type=int, default=1)
    tc.add_argument("--out", default=DEFAULT_CLASSIFIER)
    tc.set_defaults(func=_cmd_train_classifier)

    ev = sub.add_parser("eval", help="the paper's Table 1 (Action2Motion's protocol) for every model in a folder")
    ev.add_argument("--models", default=None,
                    help="folder of model folders (bandai: default models/; humanact12: default none, ground truth "
                         "only); directed: one model folder (default the bundled model)")
    ev.add_argument("--report", default="reports", help="folder for the JSON and Markdown report")
    ev.add_argument("--protocol", default="bandai",
                    help="bandai (Table 1 on our data and classifier), humanact12, or directed (paths, long motions, "
                         "loops and given poses against their goals)")
    ev.add_argument("--data", default=None, help="bandai: dataset (default bandai2); humanact12: its folder or .pkl")
    ev.add_argument("--classifier", default=DEFAULT_CLASSIFIER,
                    help="classifier folder (humanact12: default the released one in ../shared)")
    ev.add_argument("--samples", type=int, default=3000)
    ev.add_argument("--repetitions", type=int, default=20)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--labels", default="uniform", choices=LABEL_MIXES,
                    help="the models' labels: uniform (an equal number per action, Action2Motion's evaluation) or "
                         "data (the training data's proportions, as ACTOR and MDM, and as the ground-truth row holds)")
    ev.add_argument("--update-cards", action="store_true", help="record each model's row in its model card")
    ev.set_defaults(func=_cmd_eval)

    ip = sub.add_parser("interpolate", help="latent interpolation strips (paper section 4.3, figures 9 and 10)")
    ip.add_argument("--from", dest="from_action", required=True)
    ip.add_argument("--to", dest="to_action", required=True)
    ip.add_argument("--steps", type=int, default=5)
    ip.add_argument("--frames", type=int, default=64)
    ip.add_argument("--every", type=int, default=8)
    ip.add_argument("--seed", type=int, default=0)
    ip.add_argument("--style", default=None)
    ip.add_argument("--model", default=None)
    ip.add_argument("--out", default="interpolation.png")
    ip.add_argument("--motions", default=None, help="also write the motions into this folder")
    ip.add_argument("--format", default="npz,bvh", help="formats of --motions")
    ip.set_defaults(func=_cmd_interpolate)

    e = sub.add_parser("export", help="export a training run to a numpy model folder")
    e.add_argument("run")
    e.add_argument("--out", default=None)
    e.add_argument("--command", default=None, help="the training command to record in the card")
    e.add_argument("--last", action="store_true",
                   help="export the last checkpoint, not the weights of the best free-running monitor score")
    e.set_defaults(func=_cmd_export)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.invocation = " ".join(["posegen", *argv])  # recorded in model cards and reports
    previous = _exit_on_sigterm()
    try:
        return args.func(args)
    except (PoseGenError, OSError) as e:
        print(f"posegen {args.subcommand}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"posegen {args.subcommand}: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _terminated(signum, frame):
    raise SystemExit(128 + signum)


def _exit_on_sigterm():
    """SIGTERM as SystemExit, so that writers remove their temporary files on the way out (as
    they do for Ctrl-C); the previous handler, or None off the main thread."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _terminated)


if __name__ == "__main__":
    sys.exit(main())
