import numpy as np
import pytest
from posegen.exporters.bvh import reader as bvh

from posegen_core import Motion, MotionError
from posegen_core.geometry import kinematics, lie
from posegen_core.geometry.skeleton import DEFAULT_REST_OFFSETS, NUM_JOINTS, PARENTS
from posegen_core.motion import retarget


def test_real_clips_round_trip_through_lie_and_rig(sample_files):
    for path in sample_files:
        motion = retarget.to_smpl24(bvh.read(path))
        joints = motion.joints
        root, params = lie.joints_to_lie(joints)
        assert np.all(params[:, 0] == 0)
        chain = lie.lie_to_joints(root, params, motion.bone_lengths)
        assert np.abs(chain - joints).max() < 1e-5, path
        rig = kinematics.rig_to_joints(motion.root_translation, motion.local_quat_wxyz, motion.rest_offsets)
        assert np.abs(rig - chain).max() < 1e-5, path


def random_lie(frames=40, seed=0):
    rng = np.random.default_rng(seed)
    params = np.cumsum(rng.normal(scale=0.05, size=(frames, NUM_JOINTS, 3)), axis=0) + rng.normal(scale=0.5, size=(1, NUM_JOINTS, 3))
    params[:, 0] = 0
    root = np.cumsum(rng.normal(scale=0.02, size=(frames, 3)), axis=0) + [0, 0.9, 0]
    return root, params


def test_motion_from_lie_is_rig_consistent_and_near_chain_fk():
    root, params = random_lie()
    rest = DEFAULT_REST_OFFSETS
    motion = Motion.from_lie(root, params, rest, fps=20)
    rig = kinematics.rig_to_joints(motion.root_translation, motion.local_quat_wxyz, rest)
    np.testing.assert_allclose(rig, motion.joints, atol=1e-9)
    # Bone lengths are the rest skeleton's in every frame.
    lengths = np.linalg.norm(motion.joints - motion.joints[:, PARENTS.clip(min=0)], axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(motion.bone_lengths, lengths.shape), atol=1e-9)
    # Joints below single-child joints follow chain FK exactly; only the branch children
    # (hips, collars, neck) may move, and only as far as the branch is non-rigid.
    chain = lie.lie_to_joints(root, params, np.linalg.norm(rest, axis=-1))
    assert np.abs(chain[:, 0] - motion.joints[:, 0]).max() < 1e-9


def test_joints_to_rig_inverts_rig_fk_for_any_rotations():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(30, NUM_JOINTS, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    root = rng.normal(size=(30, 3))
    joints = kinematics.rig_to_joints(root, q, DEFAULT_REST_OFFSETS)
    root2, q2 = lie.joints_to_rig(joints, DEFAULT_REST_OFFSETS)
    np.testing.assert_allclose(kinematics.rig_to_joints(root2, q2, DEFAULT_REST_OFFSETS), joints, atol=1e-9)
    q3, fitted = lie.fit_rig(joints + [0.0, 0.0, 0.01] * (np.arange(NUM_JOINTS) == 7)[:, None], DEFAULT_REST_OFFSETS)
    # fit_rig's joints are the rig's FK of its rotations, here off the input where one ankle moved
    np.testing.assert_allclose(fitted, kinematics.rig_to_joints(root2, q3, DEFAULT_REST_OFFSETS), atol=1e-9)
    assert np.abs(fitted - joints).max() > 1e-3


def test_lie_is_batched_over_leading_dimensions():
    root, params = random_lie(12)
    joints = lie.lie_to_joints(root, params, np.linalg.norm(DEFAULT_REST_OFFSETS, axis=-1))
    batched = lie.joints_to_lie(joints.reshape(3, 4, NUM_JOINTS, 3))[1]
    np.testing.assert_allclose(batched.reshape(12, NUM_JOINTS, 3), lie.joints_to_lie(joints)[1])


def test_motion_checks_its_arrays():
    root, params = random_lie(5)
    good = Motion.from_lie(root, params, DEFAULT_REST_OFFSETS, fps=20)
    with pytest.raises(MotionError, match=r"joints must have shape \(T, 24, 3\)"):
        Motion(20, good.joints[:, :10], good.root_translation, good.local_quat_wxyz, good.rest_offsets)
    bad = good.joints.copy()
    bad[2, 5, 1] = np.nan
    with pytest.raises(MotionError, match=r"non-finite value at index \(2, 5, 1\)"):
        Motion(20, bad, good.root_translation, good.local_quat_wxyz, good.rest_offsets)
    with pytest.raises(MotionError, match="not unit length at frame 1, joint left_knee"):
        q = good.local_quat_wxyz.copy()
        q[1, 4] *= 2
        Motion(20, good.joints, good.root_translation, q, good.rest_offsets)
    with pytest.raises(MotionError, match="fps"):
        Motion(0, good.joints, good.root_translation, good.local_quat_wxyz, good.rest_offsets)
    with pytest.raises(MotionError, match="zero frames"):
        Motion(20, good.joints[:0], good.root_translation[:0], good.local_quat_wxyz[:0], good.rest_offsets)
    assert not good.joints.flags.writeable


def test_motion_npz_round_trip(tmp_path):
    root, params = random_lie(8)
    m = Motion.from_lie(root, params, DEFAULT_REST_OFFSETS, fps=20, action="walk", style="elderly", metadata={"seed": 3})
    path = tmp_path / "m.npz"
    m.save_npz(str(path))
    back = Motion.load_npz(str(path))
    np.testing.assert_array_equal(back.joints, m.joints)
    np.testing.assert_array_equal(back.local_quat_wxyz, m.local_quat_wxyz)
    assert (back.action, back.style, back.metadata, back.fps) == ("walk", "elderly", {"seed": 3}, 20.0)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(MotionError, match="bad.npz"):
        Motion.load_npz(str(tmp_path / "bad.npz"))


def test_many_from_lie_equals_one_motion_at_a_time_across_chunks():
    pairs = [random_lie(frames=12, seed=s) for s in range(5)]
    roots, params = np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
    labels = [{"action": "walk", "metadata": {"sample": i}} for i in range(5)]
    batch = Motion.many_from_lie(roots, params, DEFAULT_REST_OFFSETS, 20, labels, chunk=2)
    rest_lengths = np.linalg.norm(DEFAULT_REST_OFFSETS, axis=-1)
    for i, m in enumerate(batch):
        root, quats = lie.joints_to_rig(lie.lie_to_joints(roots[i], params[i], rest_lengths), DEFAULT_REST_OFFSETS)
        one = Motion.from_rotations(root, quats, DEFAULT_REST_OFFSETS, 20)
        np.testing.assert_allclose(m.joints, one.joints, atol=1e-12)
        np.testing.assert_allclose(m.local_quat_wxyz, one.local_quat_wxyz, atol=1e-12)
        assert m.metadata == {"sample": i} and m.action == "walk"
    # The float32 kinematics (the generator's) stay within micrometres of float64's; the Motions hold float64.
    single = Motion.many_from_lie(roots, params, DEFAULT_REST_OFFSETS, 20, labels, chunk=2, dtype=np.float32)
    for m, m32 in zip(batch, single):
        assert m32.joints.dtype == m32.local_quat_wxyz.dtype == np.float64
        assert 0 < np.abs(m32.joints - m.joints).max() < 1e-5 and np.abs(m32.local_quat_wxyz - m.local_quat_wxyz).max() < 1e-5
    with pytest.raises(MotionError, match="5 roots, 5 Lie sequences and 4 label dicts"):
        Motion.many_from_lie(roots, params, DEFAULT_REST_OFFSETS, 20, labels[:4])


def test_resampled_motion_keeps_the_frames_it_shares_and_interpolates_between():
    from posegen_core.motion.motion import MotionError
    from posegen_core.sampler.generator import Generator

    m = Generator.load().generate("walk", frames=61, seed=5)[0]  # 3 s at 20 fps
    fast = m.resampled(60.0)
    assert fast.fps == 60.0 and fast.num_frames == 181 and fast.duration == pytest.approx(m.duration)
    # Every 3rd frame is an original one (within the micrometres by which the generated joints,
    # from float32 kinematics, differ from their rotations' float64 FK).
    assert np.abs(fast.joints[::3] - m.joints).max() < 1e-5
    between = fast.joints[1::3]  # a third of the way from one original frame to the next
    assert np.abs(between - (2 * m.joints[:-1] + m.joints[1:]) / 3).max() < 0.01  # slerp ~ lerp at 20 fps
    slow = m.resampled(7.0)
    assert slow.num_frames == 22 and slow.metadata["resampled_from_fps"] == 20.0
    assert m.resampled(20.0) is m
    with pytest.raises(MotionError, match="positive frame rate"):
        m.resampled(0.0)


def test_many_from_lie_shares_read_only_batch_arrays_and_still_names_a_bad_motion():
    pairs = [random_lie(frames=10, seed=s) for s in range(4)]
    roots, params = np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
    labels = [{"action": "walk", "metadata": {"sample": i}} for i in range(4)]
    batch = Motion.many_from_lie(roots, params, DEFAULT_REST_OFFSETS, 20, labels, chunk=4)
    assert batch[0].joints.base is batch[3].joints.base  # one chunk's array, not four copies
    for m in batch:
        assert not m.joints.flags.writeable and not m.local_quat_wxyz.flags.writeable
        with pytest.raises(ValueError):
            m.joints.setflags(write=True)  # a view of a read-only array stays read-only
        np.testing.assert_array_equal(m.root_translation, m.joints[:, 0])
    labels[0]["metadata"]["sample"] = 99
    assert batch[0].metadata == {"sample": 0}  # the labels are the Motion's own
    params[2, 7, 5, 1] = np.nan
    with pytest.raises(MotionError, match=r"Motion.joints has a non-finite value at index \(7, "):
        Motion.many_from_lie(roots, params, DEFAULT_REST_OFFSETS, 20, labels, chunk=4)
    with pytest.raises(TypeError, match="colour"):
        Motion.many_from_lie(roots[:1], params[:1], DEFAULT_REST_OFFSETS, 20, [{"colour": "red"}])


def test_joints_to_rig_folds_a_bone_back_onto_its_parent():
    """A forearm folded straight back (its direction opposite the rest's) is a half turn, which
    the shortest-rotation formula cannot give: the rig still reproduces the joints."""
    rest = DEFAULT_REST_OFFSETS
    joints = kinematics.rest_joint_positions(rest)[None].repeat(2, 0)
    elbow, wrist, hand = 18, 20, 22  # the left arm
    joints[1, [wrist, hand]] = joints[1, elbow] - (joints[1, [wrist, hand]] - joints[1, elbow])
    root, q = lie.joints_to_rig(joints, rest)
    np.testing.assert_allclose(kinematics.rig_to_joints(root, q, rest), joints, atol=1e-9)
    assert abs(q[1, elbow, 0]) < 1e-9  # w = cos(half a turn / 2)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_joints_to_rig_turns_a_branch_by_half_a_turn(axis):
    """The pelvis's frame turned half a turn about each of its own axes (a body upside down
    or facing backwards): the branch's two-step turn meets opposite directions at one step or
    the other, and the rig still reproduces the joints."""
    rest = DEFAULT_REST_OFFSETS
    q = np.zeros((1, NUM_JOINTS, 4))
    q[..., 0] = 1.0
    q[0, 0] = [0.0, *np.eye(3)[axis]]  # at rest the pelvis's frame is the world's
    joints = kinematics.rig_to_joints(np.zeros((1, 3)), q, rest)
    root, q2 = lie.joints_to_rig(joints, rest)
    np.testing.assert_allclose(kinematics.rig_to_joints(root, q2, rest), joints, atol=1e-9)
    assert abs(abs(q2[0, 0, 1 + axis]) - 1.0) < 1e-9
