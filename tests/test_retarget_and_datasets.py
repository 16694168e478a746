import os
import pickle
import tarfile

import numpy as np
import pytest
from posegen.exporters.bvh import reader as bvh
from posegen.train import datasets

from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS, JOINT_NAMES, PARENTS
from posegen_core.motion import retarget


def walk_file(sample_dir):
    return os.path.join(sample_dir, "dataset-2_walk_normal_001.bvh")


def test_bandai_namco_clip_is_canonical(sample_dir):
    motion = retarget.to_smpl24(bvh.read(walk_file(sample_dir)))
    j = motion.joints
    assert j.shape[1:] == (24, 3)
    np.testing.assert_allclose(j[0, 0, [0, 2]], 0, atol=1e-9)
    assert 0.8 < j[0, 0, 1] < 1.1  # pelvis height in metres
    assert j[0, JOINT_NAMES.index("left_hip"), 0] > j[0, JOINT_NAMES.index("right_hip"), 0]  # left is +X
    assert j[0, JOINT_NAMES.index("head"), 1] > j[0, 0, 1] + 0.4  # Y is up
    travel = j[-1, 0] - j[0, 0]
    assert travel[2] > 5.0 and abs(travel[0]) < 0.2 * travel[2]  # walks forward, along +Z
    # Made-up joints keep constant bone lengths.
    for child, parent in ((9, 6), (22, 20), (23, 21)):
        lengths = np.linalg.norm(j[:, child] - j[:, parent], axis=-1)
        assert lengths.std() < 1e-9 and lengths.mean() > 0.02


def renamed(text: str, mapping: dict[str, str]) -> str:
    import re

    return re.sub(r"\b(ROOT|JOINT) (\S+)", lambda m: f"{m[1]} {mapping.get(m[2], m[2])}", text)


@pytest.mark.parametrize("style", ["mixamo", "cmu"])
def test_common_skeleton_names_through_the_declared_maps(sample_dir, style):
    text = open(walk_file(sample_dir)).read()
    target = retarget.KNOWN_MAPS[style]
    to_new = {src: target[smpl] for smpl, src in retarget.BANDAI_NAMCO_MAP.items()}
    if style == "mixamo":
        to_new = {k: "mixamorig:" + v for k, v in to_new.items()}
    clip = bvh.parse(renamed(text, to_new), "renamed.bvh")
    assert retarget.detect_joint_map(clip.names, clip.path) is target
    np.testing.assert_allclose(retarget.to_smpl24_joints(clip), retarget.to_smpl24_joints(bvh.parse(text)), atol=1e-9)


def test_unknown_skeleton_lists_known_ones_and_explicit_map_works(sample_dir):
    text = open(walk_file(sample_dir)).read()
    clip = bvh.parse(renamed(text, {"Hips": "Pelvis_X"}), "odd.bvh")
    # One joint short of a known skeleton: by names alone the message names it and what in the
    # file looks like it; the file's tree finds the pelvis where the legs meet.
    with pytest.raises(retarget.RetargetError, match="looks like the bandai-namco skeleton but lacks Hips"):
        retarget.detect_joint_map(clip.names, clip.path)
    assert retarget.to_smpl24(clip).metadata["retarget"]["joint_map"]["pelvis"] == "Pelvis_X"
    stranger = bvh.parse(renamed(text, {n: f"bone{i}" for i, n in enumerate(("Hips", "Spine", "Chest", "Neck", "Head",
                                                                                 "Hand_L", "Hand_R"))}), "odd.bvh")
    with pytest.raises(retarget.RetargetError, match="not recognised .*known skeletons: bandai-namco, cmu, cmu-asf, mixamo"):
        retarget.to_smpl24(stranger)
    explicit = dict(retarget.BANDAI_NAMCO_MAP, pelvis="Pelvis_X")
    assert retarget.to_smpl24(clip, joint_map=explicit).num_frames == clip.num_frames
    with pytest.raises(retarget.RetargetError, match="unknown SMPL joints"):
        retarget.to_smpl24(clip, joint_map={"tail": "Hips"})


def test_bandai_namco_archive_and_folder_readers(tmp_path, sample_dir):
    names = sorted(f for f in os.listdir(sample_dir) if f.startswith("dataset-2") and f.endswith(".bvh"))[:3]
    archive = tmp_path / "mini.tar.xz"
    with tarfile.open(archive, "w:xz") as tar:
        for n in names:
            tar.add(os.path.join(sample_dir, n), arcname=f"Bandai-Namco-Research-Motiondataset-2/data/{n}")
    from_tar = list(datasets.iter_bandai_namco(archive))
    from_dir = [c for c in datasets.iter_bandai_namco(sample_dir) if c.name in names]
    assert [c.name for c in from_tar] == names == [c.name for c in from_dir]
    for a, b in zip(from_tar, from_dir):
        np.testing.assert_allclose(a.joints, b.joints)
    assert from_tar[0].action == "raise-up-both-hands" and from_tar[0].style == "elderly"


def test_humanact12_npy_folder(tmp_path):
    rng = np.random.default_rng(0)
    for name in ("P01G01R01F0069T0143A0102.npy", "P02G01R02F0001T0050A1201.npy"):
        np.save(tmp_path / name, rng.normal(size=(30, 24, 3)).astype(np.float32))
    np.save(tmp_path / "README.npy", np.zeros(3))  # not a clip: ignored
    clips = list(datasets.iter_humanact12_npy(tmp_path))
    assert [c.action for c in clips] == ["warm_up", "throw"]
    assert clips[0].joints.shape == (30, 24, 3) and clips[0].fps == 20.0
    np.save(tmp_path / "P03G01R01F0001T0002A1301.npy", np.zeros((5, 24, 3)))
    with pytest.raises(datasets.DatasetError, match="outside 01..12"):
        list(datasets.iter_humanact12_npy(tmp_path))


def test_humanact12_pkl(tmp_path):
    rng = np.random.default_rng(1)
    data = {"poses": [rng.normal(size=(20, 72))] * 2, "joints3D": [rng.normal(size=(20, 24, 3)), rng.normal(size=(9, 24, 3))], "y": [3, 10]}
    path = tmp_path / "humanact12poses.pkl"
    path.write_bytes(pickle.dumps(data))
    clips = list(datasets.iter_humanact12_pkl(path))
    assert [c.action for c in clips] == ["jump", "boxing"] and clips[1].num_frames == 9
    path.write_bytes(pickle.dumps({"poses": []}))
    with pytest.raises(datasets.DatasetError, match="'joints3D' and 'y'"):
        list(datasets.iter_humanact12_pkl(path))


def test_bvh_folder_with_label_pattern(tmp_path, sample_dir):
    for n in ("dataset-2_run_normal_001.bvh", "dataset-2_walk_elderly_001.bvh"):
        (tmp_path / n.replace("dataset-2_", "take_")).write_bytes(open(os.path.join(sample_dir, n), "rb").read())
    clips = list(datasets.iter_bvh_folder(tmp_path, r"take_(?P<action>[a-z-]+)_(?P<style>[a-z]+)_\d+"))
    assert [(c.action, c.style) for c in clips] == [("run", "normal"), ("walk", "elderly")]
    with pytest.raises(datasets.DatasetError, match="does not match"):
        list(datasets.iter_bvh_folder(tmp_path, r"^zzz(?P<action>x)"))
    with pytest.raises(datasets.DatasetError, match="no .bvh files"):
        (tmp_path / "empty").mkdir()
        list(datasets.iter_bvh_folder(tmp_path / "empty"))


def test_resample_crop_and_pad():
    joints = np.arange(31, dtype=float)[:, None, None] * np.ones((1, 24, 3))
    out = datasets.resample(joints, 30.0, 20.0)
    assert out.shape[0] == 21
    np.testing.assert_allclose(out[:, 0, 0], np.arange(21) * 1.5)
    short = datasets.crop_or_pad(out[:10], 60, 0)
    assert short.shape[0] == 60 and np.all(short[10:] == out[9])
    np.testing.assert_array_equal(datasets.crop_or_pad(out, 5, 3), out[3:8])


def test_split_is_fixed_per_clip():
    names = [f"dataset-2_walk_normal_{i:03d}.bvh" for i in range(500)]
    splits = [datasets.split_of(n) for n in names]
    assert splits == [datasets.split_of(n) for n in names]
    assert 0.04 < splits.count("test") / len(names) < 0.2


def test_unknown_dataset_lists_choices():
    with pytest.raises(datasets.DatasetError, match="bandai, bandai2, bandai1"):
        datasets.open_dataset("no-such-thing")


def test_humanact12_clips_come_out_upright_and_the_classifier_input_stays_in_camera_frame(tmp_path):
    """HumanAct12's joints are in a y-down camera frame: the readers turn them upright (head
    above the feet, left still at +x), and the evaluation hands the classifier the file's own
    numbers back."""
    from posegen.train.evaluate import humanact12_windows

    rest = np.zeros((24, 3))
    for j in range(1, 24):
        rest[j] = rest[PARENTS[j]] + DEFAULT_REST_OFFSETS[j]
    camera = np.repeat((rest * [1.0, -1.0, -1.0])[None], 70, axis=0) + [0.0, -0.9, 3.0]  # y down, 3 m away
    np.save(tmp_path / "P01G01R01F0069T0143A0102.npy", camera.astype(np.float32))
    (clip,) = datasets.iter_humanact12_npy(tmp_path)
    head, ankle = clip.joints[0, JOINT_NAMES.index("head")], clip.joints[0, JOINT_NAMES.index("left_ankle")]
    assert head[1] > ankle[1] + 1.0
    assert clip.joints[0, JOINT_NAMES.index("left_hip"), 0] > clip.joints[0, JOINT_NAMES.index("right_hip"), 0]
    upright, _ = humanact12_windows(str(tmp_path))
    np.testing.assert_allclose(datasets.humanact12_camera_to_y_up(upright[0]), camera[:60], atol=1e-6)


@pytest.mark.slow
@pytest.mark.shared
def test_every_clip_of_both_bandai_namco_datasets_is_read():
    """174 clips in dataset-1 (the 11 of the style not-confident, whose hyphen the reader once
    skipped, among them) and 2902 in dataset-2, each with its content and style."""
    from collections import Counter

    from posegen.train import paths

    from tests.conftest import require_shared

    require_shared("data", "bandai-namco", "bandai-namco-motiondataset-1.tar.xz")
    counts = {}
    for which in (1, 2):
        clips = [(c.action, c.style) for c in datasets.iter_bandai_namco(paths.unpack_bandai_namco(which))]
        counts[which] = Counter(style for _, style in clips), Counter(action for action, _ in clips), len(clips)
    assert counts[1][2] == 174 and counts[2][2] == 2902
    assert counts[1][0]["not-confident"] == 11 and len(counts[1][0]) == 15 and len(counts[1][1]) == 16
    assert len(counts[2][0]) == 7 and len(counts[2][1]) == 10
    merged = datasets.open_dataset("bandai")
    assert sum(1 for _ in merged) == 174 + 2902


def test_a_misnamed_clip_in_a_bandai_namco_folder_is_refused_by_name(tmp_path, sample_dir):
    name = "dataset-2_walk_normal_001.bvh"
    os.symlink(os.path.join(sample_dir, name), tmp_path / name)
    os.symlink(os.path.join(sample_dir, name), tmp_path / "walk take 2.bvh")
    with pytest.raises(datasets.DatasetError, match="walk take 2.bvh is not named as a Bandai-Namco clip"):
        list(datasets.iter_bandai_namco(tmp_path))


def _unpack_dataset_1(cache: str) -> str:
    os.environ["POSEGEN_CACHE"] = cache
    from posegen.train import paths

    return paths.unpack_bandai_namco(1)


@pytest.mark.slow
@pytest.mark.shared
def test_parallel_workers_unpacking_a_dataset_at_once_share_one_copy(tmp_path):
    """Test workers (or runs) that unpack the same archive at once: each gets the folder, one copy
    stays, no temporary is left (the second one's rename failed: 'Directory not empty')."""
    import multiprocessing

    from tests.conftest import require_shared

    require_shared("data", "bandai-namco", "bandai-namco-motiondataset-1.tar.xz")
    with multiprocessing.get_context("spawn").Pool(3) as pool:
        folders = pool.map(_unpack_dataset_1, [str(tmp_path)] * 3)
    assert len(set(folders)) == 1 and len(os.listdir(folders[0])) > 174
    assert os.listdir(tmp_path) == ["data"]
