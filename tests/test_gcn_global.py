"""The GCN head's optional global path (ModelConfig.gcn_global, `posegen train --gcn-global`): what it
writes, the numpy sampler's copy of it, and that models and runs from before it load as they did."""
import dataclasses
import os

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from posegen.train.model import ModelConfig, MotionVAE, PoseHead  # noqa: E402

from posegen_core.errors import PoseGenError  # noqa: E402
from posegen_core.geometry.features import FEATURE_DIM  # noqa: E402
from posegen_core.sampler.generator import GCN_GLOBAL_JOINTS, Generator, ModelFileError  # noqa: E402

from .test_generator import ACTIONS, STYLES, export, random_model  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def feature_columns(joints) -> np.ndarray:
    """The feature indices of joints (joint 0: the root's dx, y, dz)."""
    return np.array([c for j in joints for c in (range(3) if j == 0 else range(3 * j, 3 * j + 3))])


def test_the_global_joints_are_the_root_and_the_first_bone_of_each_chain():
    assert GCN_GLOBAL_JOINTS == (0, 1, 2, 3, 13, 14)


def test_the_global_path_starts_at_zero_and_writes_only_the_root_and_the_chains_first_bones():
    torch.manual_seed(0)
    plain = PoseHead(ModelConfig(variant="gcn"))
    head = PoseHead(ModelConfig(variant="gcn", gcn_global=True))
    missing, unexpected = head.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected and sorted(missing) == ["global_out.bias", "global_out.weight"]
    h = torch.randn(5, 128)
    # Fresh, the path adds nothing: the head computes the paper's.
    torch.testing.assert_close(head(h), plain(h), rtol=0, atol=0)
    with torch.no_grad():
        head.global_out.weight.normal_()
        head.global_out.bias.normal_()
    changed = (head(h) - plain(h)).abs().amax(0) > 1e-6
    np.testing.assert_array_equal(np.flatnonzero(changed.numpy()), feature_columns(GCN_GLOBAL_JOINTS))
    # Its gradient reaches it from the loss.
    head.zero_grad()
    head(h).pow(2).sum().backward()
    assert head.global_out.weight.grad.abs().sum() > 0


@pytest.mark.parametrize("variant", ["gcn", "full"])
def test_numpy_sampler_matches_torch_with_the_global_path(variant, tmp_path):
    torch.manual_seed(1)
    rng = np.random.default_rng(1)
    model = MotionVAE(ModelConfig(variant=variant, num_actions=len(ACTIONS), num_styles=len(STYLES), gcn_global=True),
                      rng.normal(scale=0.1, size=FEATURE_DIM), rng.uniform(0.5, 1.5, size=FEATURE_DIM)).eval()
    with torch.no_grad():
        model.pose_head.global_out.weight.normal_(0.0, 0.3)
        model.pose_head.global_out.bias.normal_(0.0, 0.3)
    gen = Generator.load(export(model, tmp_path))
    assert gen.gcn_global and gen.card["model"]["gcn_global"] is True
    labels = np.zeros((3, len(ACTIONS) + len(STYLES)), np.float32)
    labels[np.arange(3), [0, 1, 2]] = 1
    cond = gen.condition(labels, 30)
    eps_init, eps = gen.noise(3, 30, seed=3)
    ours = gen.sample_features(cond, eps, eps_init)
    theirs = model.sample(torch.from_numpy(cond), torch.from_numpy(eps), torch.from_numpy(eps_init)).numpy()
    assert np.abs(ours - theirs).max() < 1e-5
    # Without the path the same weights sample something else: the comparison sees it.
    plain = dataclasses.replace(model.cfg, gcn_global=False)
    other = MotionVAE(plain, model.feature_mean.numpy(), model.feature_std.numpy()).eval()
    other.load_state_dict({k: v for k, v in model.state_dict().items() if "global_out" not in k})
    assert np.abs(other.sample(torch.from_numpy(cond), torch.from_numpy(eps), torch.from_numpy(eps_init)).numpy() - ours).max() > 1e-3
    # The torch copy made from the export (posegen eval's) has the path too.
    from posegen.train.evaluate import torch_generator

    copy = torch_generator(gen)
    assert copy.cfg.gcn_global
    torch.testing.assert_close(copy.sample(torch.from_numpy(cond), torch.from_numpy(eps), torch.from_numpy(eps_init)),
                               torch.from_numpy(theirs), rtol=0, atol=1e-5)


def test_a_card_or_config_with_the_path_on_a_variant_without_a_gcn_is_refused(tmp_path):
    with pytest.raises(PoseGenError, match="gcn_global"):
        ModelConfig(variant="ipg", gcn_global=True)
    folder = export(random_model("ipg"), tmp_path)
    import json

    card_path = os.path.join(folder, "card.json")
    with open(card_path) as f:
        card = json.load(f)
    for bad in (True, "yes"):
        card["model"]["gcn_global"] = bad
        with open(card_path, "w") as f:
            json.dump(card, f)
        with pytest.raises(ModelFileError, match="gcn_global"):
            Generator.load(folder)


@pytest.mark.parametrize("name", ["bandai2-gcn", "bandai2-full"])
def test_the_exported_gcn_models_have_no_global_path_and_sample_as_the_torch_copy(name):
    from posegen.train.evaluate import torch_generator

    gen = Generator.load(os.path.join(ROOT, "models", name))
    assert "gcn_global" not in gen.card["model"] and not gen.gcn_global
    model = torch_generator(gen)
    assert not model.cfg.gcn_global and not hasattr(model.pose_head, "global_out")
    labels = np.zeros((2, len(gen.actions) + len(gen.styles)), np.float32)
    labels[0, gen.actions.index("walk-turn-right")] = labels[1, gen.actions.index("walk")] = 1
    cond = gen.condition(labels, 20)
    eps_init, eps = gen.noise(2, 20, seed=5)
    ours = gen.sample_features(cond, eps, eps_init)
    theirs = model.sample(torch.from_numpy(cond), torch.from_numpy(eps), torch.from_numpy(eps_init)).numpy()
    assert np.abs(ours - theirs).max() < 1e-4


def test_init_from_a_checkpoint_written_before_the_option_needs_no_new_setting(tmp_path):
    from posegen.train.trainer import TrainingError, _load_init

    cfg = ModelConfig(variant="gcn", num_actions=3, num_styles=2)
    model = MotionVAE(cfg, np.zeros(FEATURE_DIM), np.ones(FEATURE_DIM))
    old_config = {k: v for k, v in dataclasses.asdict(cfg).items() if k != "gcn_global"}
    path = str(tmp_path / "checkpoint.pt")
    torch.save({"model": model.state_dict(), "optimizer": {}, "iteration": 4, "history": [], "train_config": {},
                "model_config": old_config, "lineage": [], "monitor": []}, path)
    assert _load_init(path, cfg)["iteration"] == 4
    with pytest.raises(TrainingError, match="another model"):
        _load_init(path, dataclasses.replace(cfg, gcn_global=True))


def test_the_train_command_takes_the_flag():
    from posegen.cli import build_parser

    args = build_parser().parse_args(["train", "--variant", "gcn", "--gcn-global", "--out", "x"])
    assert args.gcn_global
    assert not build_parser().parse_args(["train", "--out", "x"]).gcn_global
