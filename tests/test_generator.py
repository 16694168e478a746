"""The numpy sampler against the torch model, its API, and its errors (no trained model needed)."""
import dataclasses
import json
import os

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from posegen.train.export import model_state_to_arrays, write_model  # noqa: E402
from posegen.train.model import VARIANTS, ModelConfig, MotionVAE  # noqa: E402

from posegen_core.geometry.features import FEATURE_DIM  # noqa: E402
from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS, PARENTS  # noqa: E402
from posegen_core.sampler.generator import GenerationError, Generator, ModelFileError  # noqa: E402

ACTIONS = ["walk", "run", "wave"]
STYLES = ["normal", "elderly"]


def random_model(variant: str, seed: int = 0, dim_take: int = 0, pose_skip: bool = False) -> MotionVAE:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    mean = rng.normal(scale=0.1, size=FEATURE_DIM)
    std = rng.uniform(0.5, 1.5, size=FEATURE_DIM)
    active = np.ones(FEATURE_DIM, bool)
    active[[3, 6, 10, 36, 37, 38, 39, 42]] = False  # the twists dataset-2 never sets
    model = MotionVAE(ModelConfig(variant=variant, num_actions=len(ACTIONS), num_styles=len(STYLES), dim_take=dim_take,
                                  pose_skip=pose_skip), mean, std, active)
    with torch.no_grad():  # LayerNorms start as the identity affine; make theirs count in the parity test
        for norm in (m for m in model.modules() if isinstance(m, torch.nn.LayerNorm)):
            norm.weight.uniform_(0.5, 1.5)
            norm.bias.normal_(0.0, 0.2)
        if dim_take:  # the take latent's decoder weights, larger than a fresh model's, so that they count,
            model.dec_embed.weight[:, -dim_take:].normal_(0.0, 0.3)  # and a fitted take distribution
            model.take_mean.normal_(0.0, 0.5)  # one row per action and style
            model.take_std.uniform_(0.2, 0.8)
        if pose_skip:  # a trained skip is near one
            model.pose_skip.uniform_(0.5, 1.0)
    return model.eval()


def export(model: MotionVAE, folder) -> str:
    card = {
        "name": "test", "model": {k: v for k, v in dataclasses.asdict(model.cfg).items() if k not in ("num_actions", "num_styles")},
        "actions": ACTIONS, "styles": STYLES, "fps": 20.0, "frames": 60,
    }
    return write_model(str(folder), model_state_to_arrays(model, DEFAULT_REST_OFFSETS), card)


@pytest.mark.parametrize("variant, dim_take, pose_skip", [(v, 0, False) for v in VARIANTS]
                         + [("ipg", 4, False), ("a2m", 3, False), ("ipg", 4, True), ("full", 0, True)])
def test_numpy_sampler_matches_torch(variant, dim_take, pose_skip, tmp_path):
    model = random_model(variant, dim_take=dim_take, pose_skip=pose_skip)
    gen = Generator.load(export(model, tmp_path))
    labels = np.zeros((4, len(ACTIONS) + len(STYLES)), np.float32)
    labels[np.arange(4), [0, 1, 2, 0]] = 1
    labels[1, 3] = 1
    cond = gen.condition(labels, 60)
    eps_init, eps = gen.noise(4, 60, seed=7)
    ours = gen.sample_features(cond, eps, eps_init)
    theirs = model.sample(torch.from_numpy(cond), torch.from_numpy(eps), torch.from_numpy(eps_init)).numpy()
    tolerance = 1e-5 * max(1.0, np.abs(theirs).max())  # float32 rounding (with a random skip the features grow)
    assert np.abs(ours - theirs).max() < tolerance
    assert eps_init.shape == (4, model.cfg.dim_z + dim_take)
    # Without per-sequence draws both samplers take their means (zeros).
    at_mean = model.sample(torch.from_numpy(cond), torch.from_numpy(eps)).numpy()
    assert np.abs(gen.sample_features(cond, eps) - at_mean).max() < tolerance
    if pose_skip:  # the skip is read: without it the motion differs
        assert gen.pose_skip and np.abs(ours - Generator(gen.card | {"model": gen.card["model"] | {"pose_skip": False}},
                                                         gen.w.arrays).sample_features(cond, eps, eps_init)).max() > 1e-3
    if dim_take:  # the take latent's draw changes the motion
        other = eps_init.copy()
        other[:, -dim_take:] *= -1
        assert np.abs(gen.sample_features(cond, eps, other) - ours).max() > 1e-3
    # Per-sequence draws of the wrong width (a take model's without its take, or the other way) are refused.
    with pytest.raises(GenerationError, match=rf"eps_init has shape \(4, {model.cfg.dim_z + dim_take + 1}\); this model needs \(4, "):
        gen.sample_features(cond, eps, np.zeros((4, model.cfg.dim_z + dim_take + 1), np.float32))
    # The features the model does not predict stay at the data's mean in every frame.
    fixed = ~model.feature_active.numpy()
    np.testing.assert_array_equal(gen.fixed_features, np.flatnonzero(fixed))
    np.testing.assert_allclose(ours[..., fixed], np.broadcast_to(model.feature_mean.numpy()[fixed], ours[..., fixed].shape), atol=1e-7)


def test_any_style_of_a_take_model_is_drawn_from_the_actions_styles(tmp_path):
    model = random_model("ipg", dim_take=4)
    with torch.no_grad():  # walk: all its windows elderly; run: half and half; wave: no shares fitted
        model.style_share.copy_(torch.tensor([[0.0, 1.0], [0.5, 0.5], [0.0, 0.0]]))
    gen = Generator.load(export(model, tmp_path))
    walks = gen.generate("walk", n=3, frames=20, seed=1)
    assert [m.style for m in walks] == ["elderly"] * 3 and all(m.metadata["style_drawn"] for m in walks)
    elderly = gen.generate("walk", n=3, frames=20, seed=1, style="elderly")
    np.testing.assert_array_equal(np.stack([m.joints for m in walks]), np.stack([m.joints for m in elderly]))
    assert all("style_drawn" not in m.metadata for m in elderly)
    runs = gen.any_styles("run", 400, seed=2)
    assert runs == gen.any_styles("run", 400, seed=2) and 150 < runs.count("normal") < 250 and set(runs) == set(STYLES)
    assert gen.any_styles("wave", 3) == [None] * 3 and gen.generate("wave", frames=20)[0].style is None
    # A timeline keeps one drawn style, one that all its actions have, through its segments; so
    # does an interpolation strip. Where the actions share no style, none is drawn.
    timeline = gen.timeline([("run", 20), ("walk", 20)], seed=5)
    assert timeline.style == "elderly" and timeline.metadata["style_drawn"]
    np.testing.assert_array_equal(timeline.joints, gen.timeline([("run", 20), ("walk", 20)], seed=5, style="elderly").joints)
    strip = gen.interpolate("run", "walk", steps=3, frames=20, seed=5)
    assert {m.style for m in strip} == {"elderly"} and all(m.metadata["style_drawn"] for m in strip)
    np.testing.assert_array_equal(strip[1].joints, gen.interpolate("run", "walk", steps=3, frames=20, seed=5, style="elderly")[1].joints)
    assert gen.timeline([("walk", 20), ("wave", 20)], seed=5).style is None
    with pytest.raises(GenerationError, match="unknown action 'jump'; valid actions: walk, run, wave"):
        gen.any_styles("jump", 1)
    with pytest.raises(GenerationError, match="seed must be an integer >= 0, got -1"):
        gen.generate("walk", seed=-1)
    # Windows without a style label keep their share for the zero style vector.
    arrays = dict(gen.w.arrays)
    arrays["style_share"] = np.array([[0.0, 0.25], [0.5, 0.5], [0.0, 0.0]], np.float32)
    gen.w.arrays = arrays
    walks = gen.any_styles("walk", 400, seed=3)
    assert set(walks) == {"elderly", None} and 60 < walks.count("elderly") < 140


def test_a_style_drawn_from_a_given_pose_suits_the_pose(tmp_path):
    """Of each motion's candidates (each its own drawn style) those whose pelvis leaves the
    pose's height while the pose blends out by more than PELVIS_SLACK_M beyond the steadiest's
    are ruled out; the first of the others is kept (with an end pose too, the one ending nearest
    it); an asked style is not redrawn."""
    from posegen_core.motion import directing

    model = random_model("ipg", dim_take=4)
    with torch.no_grad():
        model.style_share.copy_(torch.tensor([[0.5, 0.5], [0.5, 0.5], [0.0, 0.0]]))
    gen = Generator.load(export(model, tmp_path))
    pose = directing.pose_of(gen.generate("walk", frames=20, seed=9, style="normal")[0], -1)
    n, draws, blend = 5, directing.POSE_CANDIDATES, int(round(directing.BLEND_S * gen.fps))  # 15 frames
    motions = directing.generate_directed(gen, "run", directing.Direction(from_pose=pose), n=n, seed=3)
    feats, labels = gen.sample("run", n=n * draws, frames=60, seed=3, first_pose=directing.pose_features(pose))
    height = feats[:, :blend, 1]
    departure = np.abs(height - height[:, :1]).max(axis=1).reshape(n, draws)
    eligible = departure <= departure.min(axis=1, keepdims=True) + directing.PELVIS_SLACK_M
    assert not eligible.all()  # some candidates are ruled out

    def kept(m, i, own=slice(21, None)):  # after the blend (a third of the frames at most) the pelvis
        # height is the kept candidate's own
        return np.abs(feats[i * draws:(i + 1) * draws, own, 1] - m.root_translation[own, 1]).max(axis=1).argmin()

    for i, m in enumerate(motions):
        k = kept(m, i)
        assert k == eligible[i].argmax() and m.style == labels[i * draws + k]["style"] and m.metadata["style_drawn"]
    assert eligible.argmax(axis=1).any()  # not simply the first candidate
    # With an end pose too: of the eligible, the one ending nearest the end pose (never a ruled-out one).
    end = directing.pose_of(gen.generate("run", frames=20, seed=4, style="normal")[0], -1)
    both = directing.generate_directed(gen, "run", directing.Direction(from_pose=pose, to_pose=end), n=n, seed=3)
    ends = [np.abs(m.joints[-1] - end.joints[0]).max() for m in both]
    assert max(ends) < 1e-6
    assert all(eligible[i, kept(m, i, slice(21, 39))] for i, m in enumerate(both))  # between the two blends

    with pytest.raises(directing.DirectionError, match=r"5000 motions x 60 frames with a given pose: 4 candidates are "
                       r"drawn per motion, 1,200,000 frames, more than 1,000,000 in one call"):
        directing.generate_directed(gen, "run", directing.Direction(from_pose=pose), n=5000, seed=3)
    asked = directing.generate_directed(gen, "run", directing.Direction(from_pose=pose), n=2, seed=3, style="elderly")
    alone, _ = gen.sample("run", n=2, frames=60, seed=3, style="elderly", first_pose=directing.pose_features(pose))
    np.testing.assert_allclose(asked[1].root_translation[21:, 1], alone[1, 21:, 1], atol=1e-5)


def test_a_timeline_from_a_given_pose_draws_its_style_to_suit_the_pose(tmp_path):
    """A timeline's one drawn style, from a given pose, is the first of POSE_CANDIDATES drawn
    styles whose first segment keeps near the pose's pelvis height (as generate_directed's
    rule); without a pose it is the blind draw, the first candidate."""
    from posegen_core.motion import directing

    model = random_model("ipg", dim_take=4)
    with torch.no_grad():
        model.style_share.copy_(torch.tensor([[0.5, 0.5], [0.5, 0.5], [0.0, 0.0]]))
    gen = Generator.load(export(model, tmp_path))
    pose = directing.pose_features(directing.pose_of(gen.generate("walk", frames=20, seed=9, style="normal")[0], -1))
    segments, blend = [("run", 30), ("walk", 30)], int(round(directing.BLEND_S * gen.fps))
    redrawn = 0
    for seed in range(8):
        candidates = gen.any_styles(["run", "walk"], directing.POSE_CANDIDATES, seed)
        assert gen.timeline(segments, seed=seed).style == candidates[0]  # no pose: the blind draw
        height = np.stack([gen.sample("run", 1, 30, seed, s, pose, draw_style=False)[0][0, :blend, 1] for s in candidates])
        departure = np.abs(height - height[:, :1]).max(axis=1)
        suits = candidates[int(np.argmax(departure <= departure.min() + directing.PELVIS_SLACK_M))]
        motion = gen.timeline(segments, seed=seed, first_pose=pose)
        assert motion.style == suits and motion.metadata["style_drawn"]
        redrawn += suits != candidates[0]
    assert redrawn  # the pose changed the draw at least once
    assert gen.timeline(segments, seed=0, style="elderly", first_pose=pose).style == "elderly"


def test_a_take_model_exported_with_one_take_distribution_per_action_loads(tmp_path):
    model = random_model("ipg", dim_take=4)
    folder = export(model, tmp_path)
    card = json.load(open(os.path.join(folder, "card.json")))
    arrays = dict(np.load(os.path.join(folder, "weights.npz")))
    arrays["take_mean"], arrays["take_std"] = arrays["take_mean"][:, -1], arrays["take_std"][:, -1]  # (A, K), as before
    del arrays["style_share"], card["weights_sha256"]
    old = Generator.load(write_model(str(tmp_path / "old"), arrays, card))
    labels = np.zeros((2, len(ACTIONS) + len(STYLES)), np.float32)
    labels[[0, 1], [0, 1]] = 1
    labels[1, len(ACTIONS)] = 1  # a style: the action's one distribution serves it too
    cond = old.condition(labels, 20)
    eps_init, eps = old.noise(2, 20, seed=4)
    takes = np.stack([arrays["take_mean"][a] + arrays["take_std"][a] * eps_init[i, -4:] for i, a in enumerate((0, 1))])
    theirs = model.rollout(torch.from_numpy(cond), torch.from_numpy(eps), torch.from_numpy(eps_init), torch.from_numpy(takes))
    assert np.abs(old.sample_features(cond, eps, eps_init) - theirs.detach().numpy()).max() < 1e-5
    assert old.any_styles("walk", 2) == [None, None]


def test_any_style_of_a_model_without_a_take_is_its_own_condition(gen):
    assert gen.any_styles("walk", 2) == [None, None] and gen.generate("walk", frames=20)[0].style is None


@pytest.fixture
def gen(tmp_path):
    return Generator.load(export(random_model("full"), tmp_path))


def test_generate_gives_checked_motions_and_is_repeatable(gen):
    motions = gen.generate("walk", n=3, frames=90, seed=5, style="elderly")
    assert len(motions) == 3
    for m in motions:
        assert m.num_frames == 90 and m.fps == 20.0 and (m.action, m.style) == ("walk", "elderly")
        assert np.isfinite(m.joints).all()
        lengths = np.linalg.norm(m.joints - m.joints[:, PARENTS.clip(min=0)], axis=-1)
        assert np.abs(lengths - m.bone_lengths).max() < 1e-6  # constant bone lengths
    again = gen.generate("walk", n=3, frames=90, seed=5, style="elderly")
    for a, b in zip(motions, again):
        np.testing.assert_array_equal(a.joints, b.joints)
    other = gen.generate("walk", n=1, frames=90, seed=6, style="elderly")[0]
    assert not np.allclose(other.joints, motions[0].joints)


def test_sample_features_without_initial_noise_starts_from_the_latent_mean(gen):
    cond = gen.condition(gen.label_vector("walk")[None].repeat(2, 0), 20)
    eps_init, eps = gen.noise(2, 20, seed=3)
    zero_start = gen.sample_features(cond, eps)
    assert np.isfinite(zero_start).all()
    np.testing.assert_array_equal(zero_start, gen.sample_features(cond, eps, np.zeros_like(eps_init)))
    assert not np.allclose(zero_start, gen.sample_features(cond, eps, eps_init))


def test_bad_generation_arguments(gen):
    with pytest.raises(GenerationError, match="unknown action 'fly'; valid actions: walk, run, wave"):
        gen.generate("fly")
    with pytest.raises(GenerationError, match="valid styles: normal, elderly"):
        gen.generate("walk", style="sleepy")
    for frames in (0, -3, 10**6, 2.5):
        with pytest.raises(GenerationError, match="frames must be an integer from 1"):
            gen.generate("walk", frames=frames)
    with pytest.raises(GenerationError, match="n must be"):
        gen.generate("walk", n=0)


def test_timeline_has_no_jump_at_the_seams(gen):
    m = gen.timeline([("walk", 40), ("wave", 40), ("run", 30)], seed=1)
    assert m.num_frames == 110 and m.action == "walk+wave+run"
    speed = np.linalg.norm(np.diff(m.joints, axis=0), axis=-1).max(axis=1)  # (T-1,) fastest joint per frame
    typical = np.median(speed)
    for seam in (39, 79):
        assert speed[seam] < 3 * typical + 1e-3, (seam, speed[seam], typical)


def test_interpolate_within_and_between_actions(gen):
    within = gen.interpolate("walk", "walk", steps=4, frames=30, seed=2)
    between = gen.interpolate("walk", "run", steps=5, frames=30, seed=2)
    assert len(within) == 4 and len(between) == 5
    assert [m.metadata["alpha"] for m in between] == pytest.approx([0, 0.25, 0.5, 0.75, 1])
    assert between[0].action == "walk" and between[-1].action == "run"
    # The end points equal plain samples of each action with the same noise.
    ends = gen.sample_features(gen.condition(np.eye(5, dtype=np.float32)[[0, 1]], 30), *gen.noise(2, 30, 2)[::-1])
    np.testing.assert_allclose(between[-1].root_translation[:, 1], ends[1, :, 1], atol=1e-5)
    steps = [np.abs(a.joints - b.joints).mean() for a, b in zip(between[:-1], between[1:])]
    assert max(steps) > 0


def test_missing_corrupt_and_mismatched_model_files(tmp_path):
    folder = export(random_model("a2m"), tmp_path / "m")
    with pytest.raises(ModelFileError, match="card.json: model file missing"):
        Generator.load(tmp_path / "nowhere")
    weights = os.path.join(folder, "weights.npz")
    blob = open(weights, "rb").read()
    open(weights, "wb").write(blob[:100])
    with pytest.raises(ModelFileError, match="weights.npz: sha256 .* does not match"):
        Generator.load(folder)
    open(weights, "wb").write(blob)
    card_path = os.path.join(folder, "card.json")
    card = json.load(open(card_path))
    card["actions"] = ["walk", "run"]  # the card says 2 actions, the weights were trained with 3
    json.dump(card, open(card_path, "w"))
    with pytest.raises(ModelFileError, match="prior_embed.weight has shape"):
        Generator.load(folder)
    open(card_path, "w").write("{not json")
    with pytest.raises(ModelFileError, match="not a readable model card"):
        Generator.load(folder)


def test_a_batch_split_over_threads_samples_what_one_part_does(monkeypatch):
    from posegen_core.sampler import generator

    assert generator.threadpool_limits is not None, "threadpoolctl (a dependency) is missing"
    monkeypatch.setattr(generator.os, "cpu_count", lambda: 2)
    gen = Generator.load()
    parts = []
    one_part = gen._sample_part
    monkeypatch.setattr(gen, "_sample_part", lambda c, e, i, f: parts.append(len(c)) or one_part(c, e, i, f))
    n = 2 * generator.SPLIT_ROWS
    labels = np.zeros((n, len(gen.actions) + len(gen.styles)), np.float32)
    labels[np.arange(n), np.arange(n) % len(gen.actions)] = 1
    cond = gen.condition(labels, 20)
    eps_init, eps = gen.noise(n, 20, seed=1)
    split = gen.sample_features(cond, eps, eps_init)
    assert sorted(parts) == [generator.SPLIT_ROWS, generator.SPLIT_ROWS]
    whole = one_part(cond, eps, eps_init)
    assert np.abs(split - whole).max() < 5e-5  # float32: the BLAS kernels differ with the rows, by ~100 ulps over 20 steps
    assert np.array_equal(split, gen.sample_features(cond, eps, eps_init))  # same output run after run


def test_half_angle_gru_steps_as_torchs_gru_cell():
    from posegen_core.sampler.nn import HalfAngleGRU

    torch.manual_seed(0)
    cell = torch.nn.GRUCell(5, 7)
    with torch.no_grad():
        cell.bias_hh.normal_(0.0, 1.0)  # both biases count: the r and z part moves, the n part stays
        cell.bias_ih.normal_(0.0, 1.0)
    x, h = torch.randn(6, 5), torch.randn(6, 7)
    ours = HalfAngleGRU(*(getattr(cell, n).detach().numpy() for n in ("weight_ih", "bias_ih", "weight_hh", "bias_hh")))
    h_t = np.ascontiguousarray(h.numpy().T)  # feature-major: (H, B)
    stepped = ours.step(ours.input_gates(np.ascontiguousarray(x.numpy().T)), h_t)
    np.testing.assert_allclose(stepped.T, cell(x, h).detach().numpy(), atol=2e-6)
    np.testing.assert_array_equal(h_t, h.numpy().T)  # the state it read is left as it was
