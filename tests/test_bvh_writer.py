import os

import numpy as np
import pytest
from posegen.exporters.bvh import reader as bvh
from posegen.exporters.bvh.writer import motion_to_bvh_text, write_bvh

from posegen_core import Motion
from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS, JOINT_NAMES
from posegen_core.motion import retarget


def some_motion(sample_dir=None):
    if sample_dir:
        return retarget.to_smpl24(bvh.read(os.path.join(sample_dir, "dataset-2_wave-both-hands_normal_001.bvh")))
    rng = np.random.default_rng(0)
    lie = np.cumsum(rng.normal(scale=0.05, size=(30, 24, 3)), axis=0)
    lie[:, 0] = 0
    root = np.cumsum(rng.normal(scale=0.02, size=(30, 3)), axis=0) + [0, 0.9, 0]
    return Motion.from_lie(root, lie, DEFAULT_REST_OFFSETS, fps=20)


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "YZX"])
@pytest.mark.parametrize("units", ["m", "cm"])
def test_written_bvh_reads_back_to_the_same_joints(tmp_path, sample_dir, order, units):
    motion = some_motion(sample_dir)
    path = write_bvh(motion, str(tmp_path / "m.bvh"), order=order, units=units)
    clip = bvh.read(path)
    assert sorted(clip.names) == sorted(JOINT_NAMES) and abs(clip.fps - motion.fps) < 1e-3
    scale = 0.01 if units == "cm" else 1.0
    in_smpl_order = clip.world_positions[:, [clip.index(n) for n in JOINT_NAMES]]
    assert np.abs(in_smpl_order * scale - motion.joints).max() < 1e-4
    assert clip.channels[0][:3] == ("Xposition", "Yposition", "Zposition") and np.all(clip.offsets[0] == 0)
    assert all(len(c) == 3 for c in clip.channels[1:])


def test_mixamo_names_retarget_back(tmp_path):
    motion = some_motion()
    path = write_bvh(motion, str(tmp_path / "mixamo.bvh"), naming="mixamo")
    clip = bvh.read(path)
    assert clip.names[0] == "mixamorig:Hips" and retarget.detect_joint_map(clip.names, clip.path) is retarget.MIXAMO_MAP
    joints = retarget.to_smpl24_joints(clip, scale=1.0)
    # to_smpl24 turns the body to face +Z at frame 0; compare shapes, not placement.
    bones = lambda j: np.linalg.norm(j[:, 1:] - j[:, :1], axis=-1)
    assert np.abs(bones(joints) - bones(motion.joints)).max() < 1e-4


def test_bad_arguments_write_nothing(tmp_path):
    motion = some_motion()
    with pytest.raises(ValueError, match="valid orders"):
        write_bvh(motion, str(tmp_path / "a.bvh"), order="ABC")
    with pytest.raises(ValueError, match="valid: m, cm"):
        write_bvh(motion, str(tmp_path / "a.bvh"), units="inch")
    with pytest.raises(ValueError, match="valid: smpl, mixamo"):
        motion_to_bvh_text(motion, naming="cmu")
    with pytest.raises(FileNotFoundError, match="output folder does not exist"):
        write_bvh(motion, str(tmp_path / "missing" / "a.bvh"))
    assert os.listdir(tmp_path) == []
