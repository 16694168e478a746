"""Training on the 24 sample clips: exact resume after SIGKILL, export, the numpy runtime."""
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")


def train_cmd(sample_dir, out, iterations=16):
    return [sys.executable, "-m", "posegen.cli", "train", "--data", sample_dir, "--variant", "full",
            "--iterations", str(iterations), "--batch-size", "8", "--checkpoint-every", "2", "--monitor-every", "8",
            "--out", str(out)]



@pytest.fixture
def env(tmp_path):
    e = dict(os.environ, POSEGEN_CACHE=str(tmp_path / "cache"))
    return e


def weights(run):
    from posegen.train.trainer import load_checkpoint

    return load_checkpoint(os.path.join(run, "checkpoint.pt"))


def run_killed_and_resumed(tmp_path, env, cmd, kill_after: int):
    """cmd(out) run through into tmp_path/unbroken, and into tmp_path/broken killed by SIGKILL right
    after the checkpoint of iteration kill_after, then resumed. Returns the unbroken run's folder,
    the broken run's checkpoint at the kill, and both runs' last checkpoints."""
    from posegen.train.trainer import KILL_AFTER_CHECKPOINT

    unbroken, broken = tmp_path / "unbroken", tmp_path / "broken"
    subprocess.run(cmd(unbroken), env=env, check=True, capture_output=True)
    r = subprocess.run(cmd(broken), env={**env, KILL_AFTER_CHECKPOINT: str(kill_after)}, capture_output=True)
    assert r.returncode == -signal.SIGKILL and weights(broken)["iteration"] == kill_after
    killed = weights(broken)
    subprocess.run(cmd(broken), env=env, check=True, capture_output=True)
    return unbroken, killed, weights(unbroken), weights(broken)


@pytest.mark.slow
def test_sigkill_and_resume_reaches_the_same_weights(tmp_path, sample_dir, env):
    unbroken = tmp_path / "unbroken"
    subprocess.run(train_cmd(sample_dir, unbroken), env=env, check=True, capture_output=True)
    assert (unbroken / "loss.png").stat().st_size > 1000
    broken = tmp_path / "broken"
    from posegen.train.trainer import KILL_AFTER_CHECKPOINT

    # Killed right after the checkpoint of iteration 10: past the monitor row of 8, before that of 16.
    r = subprocess.run(train_cmd(sample_dir, broken), env={**env, KILL_AFTER_CHECKPOINT: "10"}, capture_output=True)
    assert r.returncode == -signal.SIGKILL
    killed_at = weights(broken)["iteration"]
    assert killed_at == 10
    out = subprocess.run(train_cmd(sample_dir, broken), env=env, check=True, capture_output=True, text=True)
    assert f"resuming {broken} at iteration {killed_at}" in out.stdout
    a, b = weights(unbroken), weights(broken)
    assert a["iteration"] == b["iteration"] == 16
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    # The free-running monitor ran at 8 and 16 in both, with the same figures.
    assert [r["iteration"] for r in a["monitor"]] == [8, 16] and a["monitor"] == b["monitor"]
    assert (unbroken / "monitor.png").stat().st_size > 1000
    # The export holds the weights of the best monitor score, and its card says which.
    import json

    best = min(a["monitor"], key=lambda r: r["score"])
    card = json.loads((unbroken / "model" / "card.json").read_text())
    assert card["training"]["exported_iteration"] == best["iteration"]
    assert card["training"]["exported_because"] == "best free-running monitor score"
    # The twists the swing-only Lie features never set are held fixed (dataset-2 adds two near-constant ones).
    assert {3, 6, 10, 36, 37, 38, 39, 42} <= set(card["training"]["fixed_features"])
    # The export runs in numpy: a Generator loads it and samples.
    from posegen_core.sampler.generator import Generator

    gen = Generator.load(unbroken / "model")
    assert gen.variant == "full" and "walk" in gen.actions and "elderly" in gen.styles
    m = gen.generate("walk", frames=30, style="elderly")[0]
    assert m.num_frames == 30 and np.isfinite(m.joints).all()


@pytest.mark.slow
def test_weight_average_resumes_exactly_and_is_what_gets_exported(tmp_path, sample_dir, env):
    def cmd(out):
        return train_cmd(sample_dir, out, iterations=6) + ["--ema-decay", "0.5", "--monitor-every", "0"]

    unbroken, killed, a, b = run_killed_and_resumed(tmp_path, env, cmd, kill_after=4)
    assert killed["average"]["steps"] == 4
    assert a["average"]["steps"] == b["average"]["steps"] == 6
    for k in a["average"]["model"]:
        assert torch.equal(a["average"]["model"][k], b["average"]["model"][k]), k
    # The average lags the raw weights, and it is what the export ships.
    assert not torch.equal(a["average"]["model"]["dec_embed.weight"], a["model"]["dec_embed.weight"])
    exported = np.load(unbroken / "model" / "weights.npz")
    np.testing.assert_allclose(exported["dec_embed.weight"], a["average"]["model"]["dec_embed.weight"].numpy(), atol=1e-7)
    import json

    card = json.loads((unbroken / "model" / "card.json").read_text())
    assert card["training"]["exported_because"] == "last checkpoint of the weight average (decay 0.5)"


@pytest.mark.slow
def test_the_critic_of_lambda_adv_learns_beside_the_model_and_resumes_exactly(tmp_path, sample_dir, env):
    def cmd(out):
        return train_cmd(sample_dir, out, iterations=6) + ["--lambda-adv", "0.5", "--monitor-every", "0"]

    _, killed, a, b = run_killed_and_resumed(tmp_path, env, cmd, kill_after=4)
    assert "critic" in killed
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    for k in a["critic"]["critic"]:
        assert torch.equal(a["critic"]["critic"][k], b["critic"]["critic"][k]), k
    # The critic's verdict is a loss term of the model's (logged, and not 0), and the critic moved.
    from posegen.train.trainer import LossTerms, MotionCritic

    adv = [row[1 + LossTerms._fields.index("adv")] for row in a["history"]]
    assert len(adv) == 6 and min(adv) > 0
    fresh = MotionCritic(a["model_config"]["num_actions"] + a["model_config"]["num_styles"] + 1)
    assert set(fresh.state_dict()) == set(a["critic"]["critic"])
    assert a["critic"]["optimizer"]["state"]  # Adam has stepped


def test_weight_average_follows_the_ramped_decay():
    from posegen.train.trainer import WeightAverage

    model = torch.nn.Linear(2, 1, bias=False)
    torch.nn.init.zeros_(model.weight)
    average = WeightAverage(model, decay=0.99)
    with torch.no_grad():
        model.weight.fill_(1.0)
    average.update(model)  # step 1: decay min(0.99, 2/11)
    assert average.model.weight[0, 0].item() == pytest.approx(1 - 2 / 11)
    for _ in range(2000):
        average.update(model)
    assert average.model.weight[0, 0].item() == pytest.approx(1.0, abs=1e-6)
    assert not average.model.weight.requires_grad

def test_training_step_is_fast_path_equivalent_to_reference_loop():
    """The batched training pass and the plain per-frame loop compute the same loss."""
    from posegen.train.model import ModelConfig, MotionVAE
    from posegen.train.trainer import TrainConfig, loss_terms

    from benchmarks.bench_train_step import make_batch, reference_loss

    for variant, detach in (("a2m", False), ("full", False), ("full", True)):
        torch.manual_seed(0)
        cfg = ModelConfig(variant=variant, num_actions=4, num_styles=3)
        active = np.ones(72, bool)
        active[[3, 6, 40]] = False
        model = MotionVAE(cfg, np.zeros(72), np.ones(72), active)
        batch = make_batch(cfg, batch_size=6, frames=12)
        tcfg = TrainConfig(lambda_kld=1e-3, lambda_f=0.5, lambda_vel=2.0, detach_feedback=detach)
        fast = loss_terms(model, batch, tcfg)
        slow = reference_loss(model, batch, tcfg)
        grads = []
        for loss in (fast[0], slow[0]):
            model.zero_grad()
            loss.backward(retain_graph=True)
            grads.append(torch.cat([p.grad.flatten() for p in model.parameters() if p.grad is not None]))
        for x, y in zip(fast, slow):
            x, y = x.item(), y.item()
            assert abs(x - y) < 1e-4 * max(1.0, abs(y)), (variant, x, y)
        assert (grads[0] - grads[1]).abs().max() < 1e-3 * grads[1].abs().max(), variant


def test_torch_forward_kinematics_matches_posegen_core():
    from posegen.train.model import features_to_joints

    from posegen_core.geometry import features, lie

    rng = np.random.default_rng(0)
    feats = rng.normal(scale=0.8, size=(3, 7, 72))
    feats[..., 3:] *= 2.0
    feats[0, 2, 3:6] = 1e-9  # the small-angle branch
    lengths = rng.uniform(0.05, 0.4, size=(3, 24))
    ours = features_to_joints(torch.tensor(feats), torch.tensor(lengths)).numpy()
    root, params = features.features_to_lie(feats)
    ref = lie.lie_to_joints(root, params, lengths[:, None, :])
    np.testing.assert_allclose(ours, ref, atol=1e-9)


def _ddp_gradient(rank, world, port, out_path):
    import torch.distributed as dist
    from posegen.train.model import ModelConfig, MotionVAE
    from posegen.train.trainer import TrainConfig, loss_terms

    from benchmarks.bench_train_step import make_batch

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    torch.manual_seed(0)
    cfg = ModelConfig(variant="full", num_actions=4, num_styles=3)
    net = torch.nn.parallel.DistributedDataParallel(MotionVAE(cfg, np.zeros(72), np.ones(72)).double())
    batch = [x[rank::world] for x in _as_float64(make_batch(cfg, batch_size=8, frames=12))]
    loss_terms(net, batch, TrainConfig())[0].backward()
    if rank == 0:
        torch.save(torch.cat([p.grad.flatten() for p in net.module.parameters()]), out_path)
    dist.destroy_process_group()


def _as_float64(batch):
    # In float64 the sharded and whole-batch gradients agree to rounding; in float32 the
    # batch-size-dependent matmul kernels of the GCN layers alone differ by ~1e-3 relative.
    return [x.double() if x.is_floating_point() else x for x in batch]


@pytest.mark.slow
def test_data_parallel_gradient_equals_the_whole_batch_gradient(tmp_path):
    """What DDP (gloo, 2 processes) steps with is the single-process gradient of the batch."""
    import socket

    import torch.multiprocessing as mp
    from posegen.train.model import ModelConfig, MotionVAE
    from posegen.train.trainer import TrainConfig, loss_terms

    from benchmarks.bench_train_step import make_batch

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_ddp_gradient, args=(2, port, str(tmp_path / "g.pt")), nprocs=2)
    torch.manual_seed(0)
    cfg = ModelConfig(variant="full", num_actions=4, num_styles=3)
    model = MotionVAE(cfg, np.zeros(72), np.ones(72)).double()
    loss_terms(model, _as_float64(make_batch(cfg, batch_size=8, frames=12)), TrainConfig())[0].backward()
    whole = torch.cat([p.grad.flatten() for p in model.parameters()])
    ddp = torch.load(tmp_path / "g.pt")
    assert (ddp - whole).abs().max() < 1e-10 * whole.abs().max()


@pytest.mark.slow
def test_torchrun_training_with_two_processes(tmp_path, sample_dir, env):
    # With the bundled recipe's parts: the take latent, the skip and the rollouts in the training pass.
    args = ["train", "--data", sample_dir, "--variant", "ipg", "--iterations", "4", "--batch-size", "8", "--no-export",
            "--take-latent", "4", "--pose-skip", "--lambda-free", "0.03", "--lambda-heading", "0.1"]
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]
    r = subprocess.run([*torchrun, "-m", "posegen.cli", *args, "--out", str(tmp_path / "two")],
                       env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    state = weights(tmp_path / "two")
    assert state["iteration"] == 4 and len(state["history"]) == 4
    assert all(row[6] > 0 for row in state["history"])  # the rollouts' gap (LossTerms.free) was measured


def test_cosine_learning_rate_runs_from_lr_to_lr_final():
    from posegen.train.trainer import TrainConfig, learning_rate

    cfg = TrainConfig(iterations=101, lr=1e-3, lr_final=1e-5)
    lrs = [learning_rate(cfg, i) for i in range(101)]
    assert lrs[0] == pytest.approx(1e-3) and lrs[-1] == pytest.approx(1e-5)
    assert lrs[50] == pytest.approx((1e-3 + 1e-5) / 2)
    assert all(a >= b for a, b in zip(lrs, lrs[1:]))
    assert {learning_rate(TrainConfig(lr=3e-4), i) for i in (0, 1500, 2999)} == {3e-4}


@pytest.mark.slow
def test_init_from_continues_an_earlier_run_and_the_card_says_so(tmp_path, sample_dir, env):
    first, second = tmp_path / "first", tmp_path / "second"
    subprocess.run(train_cmd(sample_dir, first, iterations=2), env=env, check=True, capture_output=True)
    cmd = train_cmd(sample_dir, second, iterations=2) + ["--init-from", str(first / "checkpoint.pt"), "--lr-final", "1e-5",
                                                          "--monitor-every", "0"]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    assert f"starting from the weights of {first / 'checkpoint.pt'} (iteration 2)" in out.stdout
    import json

    card = json.loads((second / "model" / "card.json").read_text())
    (earlier,) = card["training"]["started_from"]
    assert earlier["iterations"] == 2 and earlier["train_config"]["lr_final"] == 0.0
    text = (second / "model" / "MODEL_CARD.md").read_text()
    assert "cosine-decayed to 1e-05" in text and "Started from the weights of a run of 2 iterations" in text
    started = next(line for line in text.splitlines() if line.startswith("- Started from"))
    assert "`posegen train --data" in started and "--iterations 2 " in started and started.endswith(f"--out {first}`.")
    # Another model's checkpoint is refused by name.
    other = [a if a != "full" else "a2m" for a in train_cmd(sample_dir, tmp_path / "third", iterations=2)]
    r = subprocess.run(other + ["--init-from", str(first / "checkpoint.pt")], env=env, capture_output=True, text=True)
    assert r.returncode != 0 and f"--init-from {first / 'checkpoint.pt'} holds another model" in r.stderr


@pytest.mark.slow
def test_init_from_a_best_pt_takes_the_monitors_weights_with_fresh_adam(tmp_path, sample_dir, env):
    import json
    import shutil

    from posegen.train.trainer import load_checkpoint

    first, second = tmp_path / "first", tmp_path / "second"
    subprocess.run(train_cmd(sample_dir, first, iterations=4) + ["--monitor-every", "2"], env=env, check=True,
                   capture_output=True)
    best = load_checkpoint(str(first / "best.pt"))
    # lr 0: Adam moves nothing, so the second run ends on the weights it started from.
    cmd = train_cmd(sample_dir, second, iterations=2) + ["--init-from", str(first / "best.pt"), "--lr", "0",
                                                          "--monitor-every", "0"]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    assert f"starting from the weights of {first / 'best.pt'} (iteration {best['iteration']})" in out.stdout
    ended = weights(second)["model"]
    assert all(torch.equal(ended[k], v) for k, v in best["model"].items())
    (earlier,) = json.loads((second / "model" / "card.json").read_text())["training"]["started_from"]
    assert earlier["iterations"] == best["iteration"] and earlier["train_config"]["iterations"] == 4
    if best["iteration"] != 4:
        assert f"weights of iteration {best['iteration']} of a run of 4 iterations" in (second / "model" / "MODEL_CARD.md").read_text()
    # Weights alone, away from their run, are refused by name.
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(first / "best.pt", lone / "best.pt")
    r = subprocess.run(train_cmd(sample_dir, tmp_path / "third", iterations=2) + ["--init-from", str(lone / "best.pt")],
                       env=env, capture_output=True, text=True)
    assert r.returncode != 0 and f"no {lone / 'checkpoint.pt'} beside them" in r.stderr


@pytest.mark.slow
def test_training_on_a_folder_of_your_own_bvh_files_monitors_and_exports(tmp_path, sample_dir, env):
    """`posegen train --data FOLDER` on BVH files named <action>_<n>.bvh, from other tools
    (CMU's walk, jumping jacks in CMU's ASF names, FAIR's Z-up jump): actions none of which the
    monitor knows by name; it says what it read, monitors them and exports a model that samples."""
    import shutil

    wild = os.path.join(os.path.dirname(__file__), "data", "wild")
    folder = tmp_path / "mocap"
    folder.mkdir()
    for action, name in (("stroll", "cmu_07_01_walk_excerpt.bvh"), ("jacks", "cmu_asf_jumping_jacks_excerpt.bvh"),
                         ("hop", "fair_jumping_excerpt.bvh")):
        for n in (1, 2):
            shutil.copy(os.path.join(wild, name), folder / f"{action}_{n}.bvh")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "posegen.cli", "train", "--data", str(folder), "--variant", "ipg",
                        "--iterations", "4", "--batch-size", "4", "--monitor-every", "2", "--lambda-free", "0.03",
                        "--out", str(out)], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "read 6 clips from" in r.stdout and "hop 2, jacks 2, stroll 2" in r.stdout
    assert " free " in r.stderr  # the free-running term is trained and shown
    import json

    card = json.loads((out / "model" / "card.json").read_text())
    assert card["actions"] == ["hop", "jacks", "stroll"]
    clips = card["training"]["clips_per_action"]  # what the card and the Blender panel say each action learned from
    assert sorted(clips) == card["actions"] and all(1 <= n <= 2 for n in clips.values())
    assert "hop (" in (out / "model" / "MODEL_CARD.md").read_text()
    monitor = json.loads((out / "monitor.json").read_text())
    assert set(monitor["rows"][-1]["actions"]) == set(monitor["data"]) == {"hop", "jacks", "stroll"}
    from posegen_core.sampler.generator import Generator

    (m,) = Generator.load(str(out / "model")).generate("jacks", frames=20)
    assert m.num_frames == 20 and np.isfinite(m.joints).all()


def test_planted_steps_count_only_feet_that_move_where_the_datas_stand():
    import torch
    from posegen.train.trainer import FOOT_JOINTS, planted_steps

    target = torch.zeros(2, 10, 24, 3)
    target[1, :, :, 0] = torch.arange(10.0)[:, None] * 0.05  # the second sequence walks: nothing planted
    still = torch.zeros_like(target)
    sliding = still.clone()
    sliding[:, :, list(FOOT_JOINTS), 2] = torch.arange(10.0)[None, :, None] * 0.01
    assert planted_steps(still, target).item() == 0.0
    # 4 feet x 9 steps of 1 cm, squared, over the first sequence only: mean over 2 x 4 feet x 9 steps, x 9
    assert planted_steps(sliding, target).item() == pytest.approx(0.01 ** 2 / 2 * 9)
    moving_arms = still.clone()
    moving_arms[:, :, 20, 0] = torch.arange(10.0)[None] * 0.1
    assert planted_steps(moving_arms, target).item() == 0.0


def test_free_running_gap_counts_motion_where_the_data_is_still_not_motion_it_has():
    import torch
    from posegen.train.trainer import free_running_gap

    t = torch.arange(30.0)
    target = torch.zeros(2, 30, 24, 3)
    target[:, :, 20, 1] = 0.1 * torch.sin(t / 3)  # the data waves its left wrist, legs still
    assert free_running_gap(target, target).item() == 0.0
    other_phase = target.clone()
    other_phase[:, :, 20, 1] = 0.1 * torch.sin(t / 3 + 1.0)  # the same wave at another time: levels alike
    restless = target.clone()
    restless[:, :, [7, 8, 10, 11], 0] = 0.01 * torch.sin(t / 2)[None, :, None]  # feet that shuffle by a centimetre
    jittery = target.clone()
    jittery[:, :, [7, 8, 10, 11], 0] = 0.003 * (-1.0) ** t[None, :, None]  # feet that shake by 3 mm
    assert free_running_gap(other_phase, target).item() < 0.02
    assert free_running_gap(restless, target).item() > 10 * free_running_gap(other_phase, target).item()
    assert free_running_gap(jittery, target).item() > free_running_gap(restless, target).item()


def test_split_free_running_gap_weighs_the_few_moving_joints_as_much_as_the_still_ones():
    import torch
    from posegen.train.trainer import free_running_gap

    t = torch.arange(30.0)
    target = torch.zeros(2, 30, 24, 3)
    target[:, :, 20, 1] = 0.1 * torch.sin(t / 3)  # one waving wrist, 23 joints still
    slow = target.clone()
    slow[:, :, 20, 1] *= 0.5  # the wave at half its speed
    restless = target.clone()
    restless[:, :, [7, 8, 10, 11], 0] = 0.01 * torch.sin(t / 2)[None, :, None]
    assert free_running_gap(target, target, split=True).item() == 0.0
    # The slow wrist is 1 of 24 joints in the plain mean, the whole moving group in the split one.
    assert free_running_gap(slow, target, split=True).item() > 20 * free_running_gap(slow, target).item()
    assert free_running_gap(restless, target, split=True).item() > free_running_gap(restless, target).item()


def _rollout_loss_terms(**weights):
    """loss_terms of one small ipg model and batch (the same for every call: seeded), with the
    free-running term on and the given TrainConfig weights."""
    import torch
    from posegen.train.model import ModelConfig, MotionVAE
    from posegen.train.trainer import TrainConfig, loss_terms

    from benchmarks.bench_train_step import make_batch

    torch.manual_seed(0)
    cfg = ModelConfig(variant="ipg", num_actions=3, num_styles=2)
    model = MotionVAE(cfg, np.zeros(72), np.ones(72))
    batch = make_batch(cfg, batch_size=8, frames=10)
    torch.manual_seed(1)
    return loss_terms(model, batch, TrainConfig(lambda_free=0.03, **weights))


def test_foot_gaps_see_feet_that_float_slide_or_drag_but_keep_a_runs_flight():
    import torch
    from posegen.train.trainer import clearance_gap, drag_gap, ground_gap, slide_gap


    t = torch.arange(30.0)
    walk = torch.zeros(2, 30, 24, 3)
    walk[:, :, 10, 1] = 0.1 * torch.sin(t / 3).clamp(min=0)  # the toes step in turn: one always down
    walk[:, :, 11, 1] = 0.1 * (-torch.sin(t / 3)).clamp(min=0)
    floating = walk.clone()
    floating[:, :, :, 1] += 0.04 * torch.sin(t / 1.5).abs()[None, :, None]  # both up at each bob, by up to 4 cm
    assert ground_gap(walk, walk).item() == 0.0
    assert ground_gap(floating, walk).item() > 1.0  # log((2.5 + 0.5) / 0.5)^2: about 3
    run = floating  # a window whose feet both leave the ground as much: the same lift, no gap
    assert ground_gap(floating.flip(1), run).item() < 1e-10
    sliding = walk.clone()
    sliding[:, :, [7, 8, 10, 11], 0] += 0.01 * t[None, :, None]  # on the ground, but sliding 1 cm a frame
    assert ground_gap(sliding, walk).item() == 0.0 and slide_gap(sliding, walk).item() > 1.0
    assert slide_gap(walk, walk).item() == 0.0 and slide_gap(floating, walk).item() == 0.0  # lifted, not sliding
    swinging = walk.clone()  # the toes swing forward only while they are up (over 5 cm): no sliding
    swinging[:, :, [10, 11], 2] += 0.05 * (walk[:, :, [10, 11], 1] > 0.05).float().cumsum(dim=1)
    assert slide_gap(swinging, walk).item() < 1e-10
    low_only = walk.clone()  # the same steps while they are down: sliding
    low_only[:, :, [10, 11], 2] += 0.05 * (walk[:, :, [10, 11], 1] < 0.05).float().cumsum(dim=1)
    assert slide_gap(low_only, walk).item() > 1.0
    # clearance_gap: the swinging toe's height as it travels. Skimming the floor (low_only) is a
    # gap against a swing that travels lifted; standing feet (no step at all) are alike.
    assert clearance_gap(swinging, swinging).item() == 0.0
    assert clearance_gap(low_only, swinging).item() > 1.0
    standing = torch.zeros_like(walk)
    assert clearance_gap(standing + 0.001 * torch.randn_like(walk), standing).item() < 0.05  # jitter
    # The gradient lifts the skimming toes where they travel above the floor (the lowest toe point,
    # which both gaps measure from, left where it is): a lift there lowers both gaps.
    above = ((walk[:, :, [10, 11], 1] > 0) & (walk[:, :, [10, 11], 1] < 0.05)).float()
    skimming = low_only.clone().requires_grad_(True)
    clearance_gap(skimming, swinging).backward()
    assert (skimming.grad[:, :, [10, 11], 1] * above).sum() < 0
    # drag_gap: the toes' speed while they touch the floor (within 2 cm): skimming drags, a lifted swing does not.
    assert drag_gap(swinging, walk).item() < 0.05 and drag_gap(low_only, walk).item() > 1.0
    assert drag_gap(standing + 0.0001 * torch.randn_like(walk), standing).item() < 0.2  # floored at 1 cm/s
    # A toe that stands on the floor and moves only while just above it (skims it): lifting it
    # where it moves lowers the drag, as the gradient says.
    skim = walk.clone()
    skim[:, :, [10, 11], 2] += 0.05 * above.cumsum(dim=1)
    skimming = skim.clone().requires_grad_(True)
    drag_gap(skimming, walk).backward()
    assert (skimming.grad[:, :, [10, 11], 1] * above).sum() < 0
    lifted_toes = skim.clone()
    lifted_toes[:, :, [10, 11], 1] += 0.01 * above
    assert clearance_gap(lifted_toes, swinging) < clearance_gap(skim, swinging)
    assert drag_gap(lifted_toes, walk) < drag_gap(skim, walk)
    lifted = floating.clone().requires_grad_(True)
    ground_gap(lifted, walk).backward()
    assert lifted.grad[:, :, [10, 11], 1].abs().sum() > 0  # it reaches the toes' heights
    # In loss_terms each is weighed in with its lambda, on the free-running rollouts.
    base = _rollout_loss_terms()
    grounded = _rollout_loss_terms(lambda_ground=0.5)
    assert base.ground.item() == 0.0 and grounded.ground.item() > 0
    assert grounded.total.item() == pytest.approx(base.total.item() + 0.5 * grounded.ground.item(), rel=1e-5)
    both = _rollout_loss_terms(lambda_ground=0.5, lambda_slide=0.25)
    assert grounded.slide.item() == 0.0 and both.slide.item() > 0 and both.ground.item() == pytest.approx(grounded.ground.item())
    assert both.total.item() == pytest.approx(grounded.total.item() + 0.25 * both.slide.item(), rel=1e-5)
    all_three = _rollout_loss_terms(lambda_ground=0.5, lambda_slide=0.25, lambda_clearance=2.0)
    assert both.clearance.item() == 0.0 and all_three.clearance.item() > 0
    assert all_three.total.item() == pytest.approx(both.total.item() + 2.0 * all_three.clearance.item(), rel=1e-5)
    with_drag = _rollout_loss_terms(lambda_ground=0.5, lambda_slide=0.25, lambda_clearance=2.0, lambda_drag=3.0)
    assert all_three.drag.item() == 0.0 and with_drag.drag.item() > 0
    assert with_drag.total.item() == pytest.approx(all_three.total.item() + 3.0 * with_drag.drag.item(), rel=1e-5)


def test_lean_gap_sees_a_bow_that_hardly_bends_and_its_gradient_bends_it():
    import torch
    from posegen.train.trainer import TRUNK, lean_gap, trunk_bend

    from posegen_core.geometry.kinematics import rest_joint_positions
    from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS

    rest = torch.from_numpy(rest_joint_positions(DEFAULT_REST_OFFSETS)).float()  # (24, 3), upright

    def bowing(depth_deg: float, hold: float = 1.0) -> torch.Tensor:  # (1, 30, 24, 3): the trunk bends forward
        # to depth and back; hold > 1 reaches the depth sooner and holds it longer
        angle = torch.deg2rad(torch.tensor(depth_deg)) * (hold * torch.sin(torch.linspace(0, torch.pi, 30))).clamp(max=1.0)
        pelvis = rest[TRUNK[0]]
        up = rest[:, 1:2] - pelvis[1]
        bent = rest.repeat(30, 1, 1)
        bent[:, :, 1] = pelvis[1] + up[:, 0] * torch.cos(angle)[:, None]  # every joint turned about the pelvis
        bent[:, :, 2] = rest[:, 2] + up[:, 0] * torch.sin(angle)[:, None]
        return bent[None]

    deep, shallow = bowing(64.0), bowing(18.0)
    # (the rest trunk leans a few degrees back of the vertical already)
    assert trunk_bend(deep)[0].amax().item() == pytest.approx(1 - np.cos(np.radians(64)), abs=0.05)
    assert trunk_bend(shallow)[0].amax().item() < 0.1
    assert lean_gap(deep, deep).item() < 1e-10
    b, b_t = trunk_bend(shallow), trunk_bend(deep)
    expected = (b.amax() - b_t.amax()) ** 2 + (b.mean() - b_t.mean()) ** 2  # the deepest frame's gap and the mean's
    assert lean_gap(shallow, deep).item() == pytest.approx(expected.item(), rel=1e-5) and expected.item() > 0.1
    held = bowing(64.0, hold=3.0)  # as deep, held longer: only the mean differs
    assert trunk_bend(held).amax().item() == pytest.approx(b_t.amax().item(), abs=0.005)
    assert lean_gap(held, deep).item() > 0.01
    shallow.requires_grad_(True)
    lean_gap(shallow, deep).backward()
    neck = shallow.grad[0, :, TRUNK[1]]
    assert neck[b[0].argmax(), 2] < 0  # descending it moves the neck further forward (+z) at the deepest frame
    # In loss_terms it is weighed in with lambda_lean, on the free-running rollouts.
    base, leaning = _rollout_loss_terms(), _rollout_loss_terms(lambda_lean=5.0)
    assert base.lean.item() == 0.0 and leaning.lean.item() > 0
    assert leaning.total.item() == pytest.approx(base.total.item() + 5.0 * leaning.lean.item(), rel=1e-5)


def test_stance_gap_sees_ankles_that_drift_where_the_data_stands_and_leaves_a_walk_alone():
    import dataclasses

    import torch
    from posegen.train import metrics
    from posegen.train.trainer import ankle_spread, loss_terms, stance_gap

    from posegen_core.geometry.kinematics import rest_joint_positions
    from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS

    rest = torch.from_numpy(rest_joint_positions(DEFAULT_REST_OFFSETS)).float()  # (24, 3)
    t = torch.linspace(0, 1, 60)

    def legs(swing_m: float, cycles: float) -> torch.Tensor:  # (1, 60, 24, 3): the left ankle out and in along x
        j = rest.repeat(60, 1, 1)
        j[:, metrics.FEET[0], 0] += swing_m * torch.sin(2 * torch.pi * cycles * t)
        return j[None]

    still, drifting = legs(0.0005, 0.5), legs(0.004, 0.5)
    walk, other_walk = legs(0.3, 2.5), legs(0.27, 2.5)
    # ankle_spread is metrics.leg_swing per window
    assert ankle_spread(drifting).item() == pytest.approx(metrics.leg_swing(drifting.numpy()), rel=1e-4)
    assert stance_gap(still, still).item() < 1e-10 and stance_gap(drifting, still).item() > 0.5
    assert stance_gap(other_walk, walk).item() < 0.02  # a walk's spread against another walk's: next to nothing
    drifting.requires_grad_(True)
    stance_gap(drifting, still).backward()
    out = (drifting[0, :, metrics.FEET[0], 0] - rest[metrics.FEET[0], 0]).detach()
    assert (drifting.grad[0, :, metrics.FEET[0], 0] * out).sum() > 0  # descending it pulls the ankle back in
    # In loss_terms it is weighed in with lambda_stance, on the free-running rollouts.
    from posegen.train.model import ModelConfig, MotionVAE
    from posegen.train.trainer import TrainConfig

    from benchmarks.bench_train_step import make_batch

    torch.manual_seed(0)
    cfg = ModelConfig(variant="ipg", num_actions=3, num_styles=2)
    model = MotionVAE(cfg, np.zeros(72), np.ones(72))
    batch = make_batch(cfg, batch_size=8, frames=10)
    plain = TrainConfig(lambda_free=0.03)
    torch.manual_seed(1)
    base = loss_terms(model, batch, plain)
    torch.manual_seed(1)
    standing = loss_terms(model, batch, dataclasses.replace(plain, lambda_stance=2.0))
    assert base.stance.item() == 0.0 and standing.stance.item() > 0
    assert standing.total.item() == pytest.approx(base.total.item() + 2.0 * standing.stance.item(), rel=1e-5)


def test_heading_turn_follows_a_body_turning_past_half_a_circle_and_its_gap_sees_only_the_turn():
    import torch
    from posegen.train.trainer import heading_gap, heading_turn

    from posegen_core.geometry.kinematics import rest_joint_positions
    from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS

    rest = torch.from_numpy(rest_joint_positions(DEFAULT_REST_OFFSETS)).float()  # (24, 3), facing +Z
    angles = torch.linspace(0.0, 3.5, 40)  # a left turn of 200 degrees, 5 per frame
    c, s = torch.cos(angles), torch.sin(angles)
    about_y = torch.zeros(40, 3, 3)
    about_y[:, 0, 0], about_y[:, 0, 2], about_y[:, 1, 1], about_y[:, 2, 0], about_y[:, 2, 2] = c, s, 1, -s, c
    forward = torch.arange(40.0)[:, None, None] * torch.tensor([0.0, 0.0, 0.02])  # walking on as it turns
    turning = (torch.einsum("tij,kj->tki", about_y, rest) + forward)[None]
    torch.testing.assert_close(heading_turn(turning)[0], angles, atol=1e-5, rtol=0)
    still = rest.expand(1, 40, 24, 3)
    walking = still + torch.linspace(0, 1.5, 40)[None, :, None, None] * torch.tensor([0.0, 0.0, 1.0])
    assert heading_gap(walking, still).item() < 1e-10  # going somewhere without turning costs nothing
    assert abs(heading_gap(turning, still, whole_window=True).item() - 3.5 ** 2) < 1e-4
    assert heading_gap(turning, still).item() > 1.0


def test_rollout_is_the_sampler_with_gradients_into_the_decoder_not_the_prior():
    import torch
    from posegen.train.model import ModelConfig, MotionVAE, make_condition

    torch.manual_seed(0)
    cfg = ModelConfig(variant="ipg", num_actions=3, num_styles=2)
    model = MotionVAE(cfg, np.zeros(72), np.ones(72))
    cond = make_condition(torch.tensor([0, 2]), torch.tensor([-1, 1]), 8, cfg)
    eps = torch.randn(2, 8, cfg.dim_z)
    rolled = model.rollout(cond, eps, eps[:, 0])
    torch.testing.assert_close(rolled.detach(), model.sample(cond, eps, eps[:, 0]))
    rolled.pow(2).sum().backward()
    prior = [p.grad for n, p in model.named_parameters() if n.startswith("prior_")]
    decoder = [p.grad for n, p in model.named_parameters() if n.startswith(("dec_", "pose_head"))]
    assert all(g is None for g in prior) and prior
    assert all(g is not None and g.abs().sum() > 0 for g in decoder)


def test_a_pose_skip_added_to_a_model_keeps_its_motions_and_adds_the_previous_frame():
    import dataclasses

    from posegen.train.model import ModelConfig, MotionVAE, make_condition

    torch.manual_seed(0)
    cfg = ModelConfig(variant="ipg", num_actions=3, num_styles=2, dim_take=4)
    mean, std = torch.randn(72).numpy(), torch.rand(72).add(0.5).numpy()
    plain = MotionVAE(cfg, mean, std).eval()
    skip = MotionVAE(dataclasses.replace(cfg, pose_skip=True), mean, std).eval()
    skip.load_state_dict(plain.state_dict())  # the skip starts at zero: the same motions
    cond = make_condition(torch.tensor([0, 2]), torch.tensor([-1, 1]), 8, cfg)
    eps, eps_init = torch.randn(2, 8, cfg.dim_z), torch.randn(2, cfg.dim_z + 4)
    torch.testing.assert_close(skip.sample(cond, eps, eps_init), plain.sample(cond, eps, eps_init))
    # Teacher-forced, each frame's output moves pose_skip of the way to the previous data frame.
    feats, own = torch.randn(2, 8, 72), torch.zeros(2, 8, dtype=torch.bool)
    with torch.no_grad():
        skip.pose_skip.fill_(0.5)
        with_skip, without = skip(feats, cond, eps, own)[0], plain(feats, cond, eps, own)[0]
    torch.testing.assert_close(with_skip[:, 1:], 0.5 * (without[:, 1:] + feats[:, :-1]), atol=1e-5, rtol=1e-5)
    # and it learns: the loss reaches it
    skip.train()
    skip(feats, cond, eps, own)[0].pow(2).mean().backward()
    assert skip.pose_skip.grad is not None and skip.pose_skip.grad.abs().sum() > 0


@pytest.mark.parametrize("variant", ["ipg", "full"])
def test_a_model_widened_to_more_hidden_units_keeps_its_motions_and_its_new_units_learn(variant):
    import dataclasses

    from posegen.train.model import ModelConfig, MotionVAE, make_condition, widen_hidden, widen_state

    from posegen_core.errors import PoseGenError

    torch.manual_seed(0)
    cfg = ModelConfig(variant=variant, num_actions=3, num_styles=2, hidden=16, dim_take=4, pose_skip=True)
    mean, std = torch.randn(72).numpy(), torch.rand(72).add(0.5).numpy()
    narrow = MotionVAE(cfg, mean, std).eval()
    with torch.no_grad():
        narrow.pose_skip.uniform_(0.3, 0.9)
    wide = MotionVAE(dataclasses.replace(cfg, hidden=20), mean, std).eval()
    wide.load_state_dict(widen_hidden(narrow.state_dict(), wide))
    cond = make_condition(torch.tensor([0, 2]), torch.tensor([-1, 1]), 8, cfg)
    eps, eps_init = torch.randn(2, 8, cfg.dim_z), torch.randn(2, cfg.dim_z + 4)
    torch.testing.assert_close(wide.sample(cond, eps, eps_init), narrow.sample(cond, eps, eps_init))
    feats, own = torch.randn(2, 8, 72), torch.rand(2, 8) < 0.5
    draw = eps_init[:, cfg.dim_z:]
    ours, theirs = wide(feats, cond, eps, own, eps_take=draw), narrow(feats, cond, eps, own, eps_take=draw)
    for a, b in zip(ours[:5], theirs[:5]):  # the posterior, the KLs and the take too
        torch.testing.assert_close(a, b)
    # The old units are where they were, gate by gate, and the new ones are live.
    hh = wide.dec_grus[0].weight_hh
    torch.testing.assert_close(hh[20:36, :16], narrow.dec_grus[0].weight_hh[16:32])
    assert hh[16:20].abs().sum() > 0 and (hh[:, 16:] == 0).all()
    # The weights that read the new units learn from the first step.
    wide.train()
    ours = wide(feats, cond, eps, own)
    ours[0].pow(2).mean().backward()
    assert wide.dec_grus[1].weight_ih.grad[:, 16:].abs().sum() > 0
    # A narrower model is refused by name.
    with pytest.raises(PoseGenError, match="cannot narrow a model of 20 hidden units to 16"):
        widen_hidden(wide.state_dict(), narrow)
    # A take latent and more units added at once (as train() applies them: the take first).
    plain = MotionVAE(dataclasses.replace(cfg, dim_take=0), mean, std).eval()
    both = MotionVAE(dataclasses.replace(cfg, hidden=20), mean, std).eval()
    both.load_state_dict(widen_hidden(widen_state(plain.state_dict(), both), both))
    at_mean = torch.cat([eps_init[:, :cfg.dim_z], torch.zeros(2, 4)], 1)
    torch.testing.assert_close(both.sample(cond, eps, at_mean), plain.sample(cond, eps, eps_init[:, :cfg.dim_z]))


def test_a_take_latent_widened_into_a_model_keeps_its_motions_and_is_read_from_the_whole_window():
    import dataclasses

    from posegen.train.model import ModelConfig, MotionVAE, fit_take_prior, make_condition, widen_state

    torch.manual_seed(0)
    cfg = ModelConfig(variant="ipg", num_actions=3, num_styles=2)
    narrow = MotionVAE(cfg, np.zeros(72), np.ones(72)).eval()
    wide = MotionVAE(dataclasses.replace(cfg, dim_take=4), np.zeros(72), np.ones(72)).eval()
    wide.load_state_dict(widen_state(narrow.state_dict(), wide))
    cond = make_condition(torch.tensor([0, 2]), torch.tensor([-1, 1]), 8, cfg)
    eps, eps_init = torch.randn(2, 8, cfg.dim_z), torch.randn(2, cfg.dim_z + 4)
    at_mean = eps_init.clone()
    at_mean[:, cfg.dim_z:] = 0.0
    torch.testing.assert_close(wide.sample(cond, eps, at_mean), narrow.sample(cond, eps, eps_init[:, :cfg.dim_z]))
    assert not torch.allclose(wide.sample(cond, eps, eps_init), narrow.sample(cond, eps, eps_init[:, :cfg.dim_z]))
    feats, own = torch.randn(2, 8, 72), torch.zeros(2, 8, dtype=torch.bool)
    pred, kl, kl_f, kl_take, take, _ = wide(feats, cond, eps, own, eps_take=torch.randn(2, 4))
    assert take.shape == (2, 4) and kl_take > 0
    # Generation draws a take from the Gaussian of the posterior takes of the windows of its
    # action and style (fit_take_prior): its mean is that of their means, its spread that of
    # their means and their own variances. The last column (any style) pools the action's
    # styles, and so does a style the action has no windows of; an action without windows keeps
    # the KL's prior. style_share holds each action's windows' share of each style.
    windows = torch.randn(40, 8, 72)
    actions = torch.arange(40) % 2
    styles = torch.where(actions == 0, torch.arange(40) % 3 - 1, 1)  # action 0: styles -1, 0, 1; action 1: style 1
    window_cond = make_condition(actions, styles, 8, cfg)
    fit_take_prior(wide, windows, window_cond, batch=16)
    with torch.no_grad():
        mu, logvar = wide.take_head(wide.post_gru(wide.post_embed(torch.cat([wide.normalize(windows), window_cond], 2)))[0][:, -1])

    def gaussian(rows):
        return mu[rows].mean(0), (logvar[rows].exp().mean(0) + mu[rows].var(0, unbiased=False)).sqrt()

    for a, s, rows in ((0, 0, (actions == 0) & (styles == 0)), (0, 1, (actions == 0) & (styles == 1)),
                       (0, 2, actions == 0), (1, 1, actions == 1), (1, 2, actions == 1), (1, 0, actions == 1)):
        mean, std = gaussian(rows)
        torch.testing.assert_close(wide.take_mean[a, s], mean)
        torch.testing.assert_close(wide.take_std[a, s], std)
    torch.testing.assert_close(wide.take_mean[2], torch.zeros(3, 4))
    torch.testing.assert_close(wide.take_std[2], torch.ones(3, 4))
    torch.testing.assert_close(wide.style_share, torch.tensor([[6 / 20, 7 / 20], [0.0, 1.0], [0.0, 0.0]]))
    # "Any style" draws each sample's style in its action's shares, and no style (-1) in the
    # share of its windows without one (all of it where none are fitted).
    drawn = wide.any_styles(torch.tensor([0] * 2000 + [1] * 10 + [2] * 10), torch.Generator().manual_seed(0))
    for style, share in ((0, 6 / 20), (1, 7 / 20), (-1, 7 / 20)):
        assert abs((drawn[:2000] == style).float().mean() - share) < 0.04
    assert (drawn[2000:2010] == 1).all() and (drawn[2010:] == -1).all()
    # Each sequence's take comes from its own action's and style's distribution: (action 0,
    # any style), (action 2, style 1: not fitted) and (action 0, style 0)
    labelled = make_condition(torch.tensor([0, 2, 0]), torch.tensor([-1, 1, 0]), 8, cfg)
    noise, draws = torch.randn(3, 8, cfg.dim_z), torch.randn(3, cfg.dim_z + 4)
    takes = wide.take_mean[[0, 2, 0], [2, 1, 0]] + wide.take_std[[0, 2, 0], [2, 1, 0]] * draws[:, cfg.dim_z:]
    torch.testing.assert_close(wide.sample(labelled, noise, draws), wide.rollout(labelled, noise, draws, take=takes))
    assert not torch.allclose(takes[0], takes[2])
    # The take is encoded from the window's last posterior state, so the last frame changes it;
    # the decoder then reads it at every step (its gradient reaches the take encoder).
    later = feats.clone()
    later[:, -1] += 1.0
    assert not torch.allclose(wide(later, cond, eps, own)[4], wide(feats, cond, eps, own)[4])
    pred, *_ = wide(feats, cond, eps, own, eps_take=torch.randn(2, 4))
    pred.pow(2).sum().backward()
    assert wide.take_head.mu.weight.grad.abs().sum() > 0


@pytest.mark.slow
def test_init_from_a_model_without_a_take_latent_adds_one(tmp_path, sample_dir, env):
    import json

    from posegen_core.sampler.generator import Generator

    first, second = tmp_path / "first", tmp_path / "second"
    subprocess.run(train_cmd(sample_dir, first, iterations=2) + ["--monitor-every", "0"], env=env, check=True,
                   capture_output=True)
    cmd = train_cmd(sample_dir, second, iterations=4) + ["--init-from", str(first / "checkpoint.pt"), "--take-latent", "3"]
    subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    card = json.loads((second / "model" / "card.json").read_text())
    assert card["model"]["dim_take"] == 3 and card["training"]["settings"]["take_latent"] == 3
    assert "a take latent of 3 (one draw per sequence, from the action's" in (second / "model" / "MODEL_CARD.md").read_text()
    gen = Generator.load(second / "model")
    assert gen.dim_take == 3 and gen.noise(2, 10, seed=0)[0].shape == (2, gen.dim_z + 3)
    (motion,) = gen.generate(gen.actions[0], frames=10)
    assert np.isfinite(motion.joints).all()


@pytest.mark.slow
def test_init_from_a_model_without_a_pose_skip_adds_one_that_learns_at_its_own_rate(tmp_path, sample_dir, env):
    import json

    from posegen_core.sampler.generator import Generator

    first, second = tmp_path / "first", tmp_path / "second"
    subprocess.run(train_cmd(sample_dir, first, iterations=2) + ["--monitor-every", "0"], env=env, check=True,
                   capture_output=True)
    cmd = train_cmd(sample_dir, second, iterations=3) + ["--init-from", str(first / "checkpoint.pt"), "--pose-skip",
                                                         "--lr", "1e-4", "--monitor-every", "0"]
    subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    card = json.loads((second / "model" / "card.json").read_text())
    assert card["model"]["pose_skip"] is True
    assert "moves a learnt share of the way to the previous frame" in (second / "model" / "MODEL_CARD.md").read_text()
    gen = Generator.load(second / "model")
    # Three Adam steps at 1e-4 move an ordinary weight by at most 3e-4; the skip's rate is 100 times that.
    skip = gen.w["pose_skip"][np.setdiff1d(np.arange(72), gen.fixed_features)]
    assert gen.pose_skip and 3e-3 < np.abs(skip).max() <= 0.031
    (motion,) = gen.generate(gen.actions[0], frames=10)
    assert np.isfinite(motion.joints).all()
    # Resumed (extended to 5 iterations), it reaches the weights of an unbroken 5-iteration run: the skip's
    # group keeps its rate.
    longer = [a if a != "3" else "5" for a in cmd]
    subprocess.run(longer, env=env, check=True, capture_output=True)
    unbroken = tmp_path / "unbroken"
    subprocess.run([a if a != str(second) else str(unbroken) for a in longer], env=env, check=True, capture_output=True)
    a, b = weights(second), weights(unbroken)
    assert a["iteration"] == b["iteration"] == 5
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert [g["lr_scale"] for g in a["optimizer"]["param_groups"]] == [1.0, 100.0]
    # Started from that run's checkpoint (its Adam state) at another skip rate, a run takes its own.
    slower = [*[w if w != str(second) else str(tmp_path / "slower") for w in longer], "--init-from",
              str(second / "checkpoint.pt"), "--pose-skip-lr-scale", "10"]
    subprocess.run(slower, env=env, check=True, capture_output=True)
    assert [g["lr_scale"] for g in weights(tmp_path / "slower")["optimizer"]["param_groups"]] == [1.0, 10.0]


@pytest.mark.slow
def test_init_from_a_narrower_model_widens_it_and_a_wider_one_is_refused(tmp_path, sample_dir, env):
    import json

    from posegen_core.sampler.generator import Generator

    first, second = tmp_path / "first", tmp_path / "second"
    subprocess.run(train_cmd(sample_dir, first, iterations=2) + ["--hidden", "16", "--monitor-every", "0"], env=env,
                   check=True, capture_output=True)
    subprocess.run(train_cmd(sample_dir, second, iterations=2) + ["--init-from", str(first / "checkpoint.pt"), "--hidden", "24",
                                                                  "--monitor-every", "0"], env=env, check=True, capture_output=True)
    assert json.loads((second / "model" / "card.json").read_text())["model"]["hidden"] == 24
    assert weights(second)["model"]["dec_grus.0.weight_hh"].shape == (72, 24)
    (motion,) = Generator.load(second / "model").generate("walk", frames=10)
    assert np.isfinite(motion.joints).all()
    narrower = subprocess.run(train_cmd(sample_dir, tmp_path / "third", iterations=2)
                              + ["--init-from", str(second / "checkpoint.pt"), "--hidden", "16"], env=env, capture_output=True, text=True)
    assert narrower.returncode != 0 and "holds another model" in narrower.stderr and "Traceback" not in narrower.stderr


def test_lambda_rollout_starts_the_rollouts_at_their_windows_and_teaches_the_take_latent():
    import dataclasses

    from posegen.train.model import ModelConfig, MotionVAE
    from posegen.train.trainer import TrainConfig, loss_terms

    from benchmarks.bench_train_step import make_batch

    torch.manual_seed(0)
    cfg = ModelConfig(variant="ipg", num_actions=3, num_styles=2, dim_take=4)
    model = MotionVAE(cfg, np.zeros(72), np.ones(72))
    feats, cond, target, lengths, eps, own = make_batch(cfg, batch_size=8, frames=10)
    first, take = feats[:2, 0], torch.randn(2, 4)
    rolled = model.rollout(cond[:2], eps[:2], eps[:2, 0], take, first=first)
    torch.testing.assert_close(rolled[:, 0], first)
    assert not torch.allclose(rolled[:, 1], model.rollout(cond[:2], eps[:2], eps[:2, 0], take)[:, 1])
    batch = (feats, cond, target, lengths, eps, own, torch.randn(8, 4))
    plain = TrainConfig(lambda_free=0.03)
    with_rollout = dataclasses.replace(plain, lambda_rollout=0.1)
    assert loss_terms(model, batch, with_rollout)[0] > loss_terms(model, batch, plain)[0]
    # loss_terms rolls out a quarter of the batch, under the last sequences' noise, and starts
    # the rollouts at their windows' first frames only under lambda_rollout.
    seen = []
    forward = model.forward
    model.forward = lambda *args, **kw: seen.append(kw) or forward(*args, **kw)
    loss_terms(model, batch, with_rollout)
    loss_terms(model, batch, plain)
    del model.forward
    torch.testing.assert_close(seen[0]["rollout_first"], feats[:2, 0])
    torch.testing.assert_close(seen[1]["rollout_noise"], eps.flip(0)[:2])
    assert seen[1]["rollout_first"] is None
    # The frame-by-frame rollout loss alone (no reconstruction in it) reaches the take encoder.
    model.zero_grad()
    (loss_terms(model, batch, with_rollout)[0] - loss_terms(model, batch, plain)[0]).backward()
    assert model.take_head.mu.weight.grad.abs().sum() > 0


def test_the_training_pass_rolls_out_as_rollout_does_with_gradients_into_the_decoder_not_the_prior():
    from posegen.train.model import ModelConfig, MotionVAE

    from benchmarks.bench_train_step import make_batch

    torch.manual_seed(0)
    for variant, dim_take in (("ipg", 4), ("a2m", 0), ("gcn", 4)):
        cfg = ModelConfig(variant=variant, num_actions=3, num_styles=2, dim_take=dim_take, pose_skip=True)
        model = MotionVAE(cfg, np.zeros(72), np.ones(72))
        with torch.no_grad():
            model.pose_skip.fill_(0.3)
        feats, cond, target, lengths, eps, own = make_batch(cfg, batch_size=8, frames=10)
        eps_take, noise = torch.randn(8, dim_take), torch.randn(3, 10, cfg.dim_z)
        for first in (None, feats[:3, 0]):
            *own_pass, rolled = model(feats, cond, eps, own, eps_take=eps_take, rollout_noise=noise, rollout_first=first)
            *plain_pass, none = model(feats, cond, eps, own, eps_take=eps_take)
            assert none is None
            for a, b in zip(own_pass, plain_pass):  # the batch's own rows as without the rollouts
                if a is not None:
                    torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-6)
            take = own_pass[4]
            alone = model.rollout(cond[:3], noise, noise[:, 0], None if take is None else take[:3], first)
            torch.testing.assert_close(rolled, alone, atol=1e-5, rtol=1e-4)
            grads = []
            for loss in (rolled.pow(2).sum(), alone.pow(2).sum()):
                model.zero_grad()
                loss.backward(retain_graph=True)
                grads.append({n: p.grad.clone() for n, p in model.named_parameters()
                              if p.grad is not None and p.grad.abs().sum() > 0})
            assert grads[0].keys() == grads[1].keys() and not any(n.startswith("prior_") for n in grads[0])
            for name, g in grads[1].items():
                torch.testing.assert_close(grads[0][name], g, atol=1e-4 * float(g.abs().max()) + 1e-6, rtol=1e-3)


def test_the_training_step_benchmarks_baseline_computes_the_trainers_loss():
    # bench_train_step times loss_terms on the model against loss_terms on SeparateRollouts: the
    # two rows must be the same loss, or the ratio compares different work.
    import dataclasses

    from posegen.train.model import ModelConfig, MotionVAE
    from posegen.train.trainer import loss_terms

    from benchmarks.bench_train_step import SeparateRollouts, make_batch, recipe_config

    torch.manual_seed(0)
    cfg = ModelConfig(variant="ipg", num_actions=3, num_styles=2, dim_take=4, pose_skip=True)
    model = MotionVAE(cfg, np.zeros(72), np.ones(72))
    batch = (*make_batch(cfg, batch_size=8, frames=10), torch.randn(8, 4))
    recipe = recipe_config()
    # and with lambda_rollout, the rollouts started from their windows' first frames
    for cfg in (recipe, dataclasses.replace(recipe, lambda_rollout=0.03)):
        folded, separate = loss_terms(model, batch, cfg), loss_terms(SeparateRollouts(model), batch, cfg)
        for name, a, b in zip(folded._fields, folded, separate):
            torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4, msg=name)
        assert folded.stance.item() > 0 and folded.free.item() > 0  # the rollouts' terms were in it


def test_an_exported_cards_fallback_command_reproduces_the_runs_settings():
    import dataclasses
    import shlex

    from posegen.train.export import train_command
    from posegen.train.trainer import TrainConfig

    from posegen.cli import build_parser, train_config

    for cfg in (TrainConfig(), TrainConfig(data="bandai", variant="ipg", take_latent=8, lambda_rollout=0.03, free_split=True,
                                           use_styles=False, lr_final=1e-5, balance=0.5, init_from="runs/x/best.pt",
                                           lambda_kld=5e-5, gcn_global=False, tf_mode="frame", detach_feedback=True,
                                           pose_skip=True, pose_skip_lr_scale=10.0)):
        command = train_command(dataclasses.asdict(cfg), "runs/my run")
        args = build_parser().parse_args(shlex.split(command)[1:])
        assert train_config(args) == cfg and args.out == "runs/my run", command


def test_every_training_setting_without_a_train_flag_is_named_as_such():
    import argparse
    import dataclasses

    from posegen.train.export import NO_FLAG_SETTINGS
    from posegen.train.trainer import TrainConfig

    from posegen.cli import build_parser

    subparsers = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    flags = set(subparsers.choices["train"]._option_string_actions)
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    no_flag = {name for name in fields if "--" + name.replace("_", "-") not in flags} - {"use_styles"}
    assert "--no-styles" in flags
    assert no_flag == set(NO_FLAG_SETTINGS)


def test_the_critics_verdict_is_a_loss_term_of_the_rollouts_and_its_step_tells_data_from_them():
    import dataclasses

    import torch
    from posegen.train.model import ModelConfig, MotionVAE
    from posegen.train.trainer import CriticTraining, TrainConfig, loss_terms

    from benchmarks.bench_train_step import make_batch

    torch.manual_seed(0)
    cfg = ModelConfig(variant="ipg", num_actions=3, num_styles=2)
    model = MotionVAE(cfg, np.zeros(72), np.ones(72))
    batch = make_batch(cfg, batch_size=8, frames=12)
    plain = TrainConfig(lambda_free=0.03)
    training = CriticTraining(cfg.cond_dim)
    torch.manual_seed(1)
    base = loss_terms(model, batch, plain, training.critic)  # lambda_adv 0: no verdict
    torch.manual_seed(1)
    rolled: list = []
    judged = loss_terms(model, batch, dataclasses.replace(plain, lambda_adv=0.5), training.critic, rolled)
    assert base.adv.item() == 0.0 and judged.adv.item() > 0
    assert judged.total.item() == pytest.approx(base.total.item() + 0.5 * judged.adv.item(), rel=1e-5)
    (fake, fake_cond), = rolled
    assert fake.shape == (2, 12, 24, 3) and not fake.requires_grad  # the batch's rollouts (a quarter), detached
    # The verdict's gradient reaches the decoder, not the critic's own step.
    judged.total.backward()
    assert model.dec_embed.weight.grad.abs().sum() > 0
    # Stepped on data windows against those rollouts, the critic learns to tell them apart.
    real, real_cond = batch[2], batch[1]
    losses = [training.step(real, real_cond, fake, fake_cond) for _ in range(60)]
    assert losses[-1] < 0.5 * losses[0]
    with torch.no_grad():
        assert training.critic(real, real_cond).mean() > training.critic(fake, fake_cond).mean() + 0.5
