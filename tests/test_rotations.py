import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from posegen_core.geometry import rotations as rot

finite = st.floats(-1.0, 1.0, allow_nan=False)
vec3 = arrays(np.float64, 3, elements=finite).filter(lambda v: np.linalg.norm(v) > 1e-3)


def is_rotation(m):
    return np.allclose(m @ np.swapaxes(m, -1, -2), np.eye(3), atol=1e-9) and np.allclose(np.linalg.det(m), 1.0)


@given(vec3, st.floats(0.0, np.pi))
def test_exp_log_round_trip_including_near_pi(axis, angle):
    aa = axis / np.linalg.norm(axis) * angle
    m = rot.so3_exp(aa)
    assert is_rotation(m)
    back = rot.so3_exp(rot.so3_log(m))
    np.testing.assert_allclose(back, m, atol=1e-9)
    if angle < np.pi - 1e-6:  # at exactly pi the axis sign is ambiguous
        np.testing.assert_allclose(rot.so3_log(m), aa, atol=1e-7)


@pytest.mark.parametrize("eps", [0.0, 1e-12, 1e-9, 1e-6, 1e-4])
def test_log_near_pi_and_zero(eps):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    for angle in (eps, np.pi - eps):
        m = rot.so3_exp(axis * angle)
        log = rot.so3_log(m)
        assert np.isfinite(log).all()
        assert abs(np.linalg.norm(log) - angle) < 1e-7
        np.testing.assert_allclose(rot.so3_exp(log), m, atol=1e-9)


@given(arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-2))
def test_quaternion_orders_round_trip(q):
    q_wxyz = q / np.linalg.norm(q)
    m = rot.quat_wxyz_to_matrix(q_wxyz)
    assert is_rotation(m)
    q_xyzw = rot.quat_wxyz_to_xyzw(q_wxyz)
    np.testing.assert_allclose(rot.quat_xyzw_to_matrix(q_xyzw), m, atol=1e-12)
    np.testing.assert_allclose(rot.quat_xyzw_to_wxyz(q_xyzw), q_wxyz)
    back = rot.matrix_to_quat_wxyz(m)
    assert back[0] >= 0
    # q and -q are one rotation: compare up to sign
    assert min(np.abs(back - q_wxyz).max(), np.abs(back + q_wxyz).max()) < 1e-9
    np.testing.assert_allclose(rot.matrix_to_quat_xyzw(m), rot.quat_wxyz_to_xyzw(back), atol=1e-12)


def test_quaternion_order_is_not_interchangeable():
    q_wxyz = rot.axis_angle_to_quat_wxyz(np.array([0.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(q_wxyz, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)
    # Reading a wxyz quaternion as xyzw gives another rotation.
    assert not np.allclose(rot.quat_xyzw_to_matrix(q_wxyz), rot.quat_wxyz_to_matrix(q_wxyz))


@given(vec3, st.floats(0.0, np.pi), vec3, st.floats(0.0, np.pi))
def test_quaternion_product_matches_matrices(a1, t1, a2, t2):
    qa = rot.axis_angle_to_quat_wxyz(a1 / np.linalg.norm(a1) * t1)
    qb = rot.axis_angle_to_quat_wxyz(a2 / np.linalg.norm(a2) * t2)
    m = rot.quat_wxyz_to_matrix(rot.quat_wxyz_multiply(qa, qb))
    np.testing.assert_allclose(m, rot.quat_wxyz_to_matrix(qa) @ rot.quat_wxyz_to_matrix(qb), atol=1e-12)
    ident = rot.quat_wxyz_multiply(qa, rot.quat_wxyz_conjugate(qa))
    np.testing.assert_allclose(ident, [1, 0, 0, 0], atol=1e-12)


@given(vec3, st.floats(0.0, np.pi))
def test_axis_angle_quaternion_round_trip(axis, angle):
    aa = axis / np.linalg.norm(axis) * angle
    q = rot.axis_angle_to_quat_wxyz(aa)
    np.testing.assert_allclose(rot.quat_wxyz_to_matrix(q), rot.so3_exp(aa), atol=1e-12)
    np.testing.assert_allclose(rot.so3_exp(rot.quat_wxyz_to_axis_angle(q)), rot.so3_exp(aa), atol=1e-9)


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
@settings(max_examples=60)
@given(angles=arrays(np.float64, 3, elements=st.floats(-3.1, 3.1)))
def test_euler_round_trip_every_order(order, angles):
    m = rot.euler_to_matrix(angles, order)
    assert is_rotation(m)
    np.testing.assert_allclose(rot.euler_to_matrix(rot.matrix_to_euler(m, order), order), m, atol=1e-9)


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
def test_euler_gimbal_lock_and_product_order(order):
    m = rot.euler_to_matrix([0.4, np.pi / 2, -0.7], order)
    np.testing.assert_allclose(rot.euler_to_matrix(rot.matrix_to_euler(m, order), order), m, atol=1e-9)
    axes = {"X": np.array([1.0, 0, 0]), "Y": np.array([0, 1.0, 0]), "Z": np.array([0, 0, 1.0])}
    a = [0.3, -0.2, 0.9]
    expected = np.eye(3)
    for axis, angle in zip(order, a):
        expected = expected @ rot.so3_exp(axes[axis] * angle)
    np.testing.assert_allclose(rot.euler_to_matrix(a, order), expected, atol=1e-12)


def test_bad_euler_order_lists_valid_ones():
    with pytest.raises(ValueError, match="XYZ, XZY"):
        rot.euler_to_matrix([0, 0, 0], "XXY")


@given(vec3, vec3)
def test_rotation_between_maps_direction(u, v):
    m = rot.rotation_between(u, v)
    assert is_rotation(m)
    np.testing.assert_allclose(m @ (u / np.linalg.norm(u)), v / np.linalg.norm(v), atol=1e-9)


def test_rotation_between_opposite_directions():
    u = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.2, 0.3, -0.9]])
    m = rot.rotation_between(u, -u)
    assert is_rotation(m)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", m, u), -u, atol=1e-9)


def test_batched_leading_dimensions():
    aa = np.random.default_rng(0).normal(size=(4, 5, 3))
    m = rot.so3_exp(aa)
    assert m.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(m[2, 3], rot.so3_exp(aa[2, 3]))
    assert rot.matrix_to_quat_wxyz(m).shape == (4, 5, 4)
    assert rot.matrix_to_euler(m, "ZXY").shape == (4, 5, 3)


def test_rotation_between_nearly_opposite_directions_is_exact():
    # Opposite but for 2e-8: the half-way quaternion (1 + u.v, u x v) is all rounding there.
    u, v = np.array([2.10299948e-08, 1.0, 0.0]), np.array([0.0, -1.0, 0.0])
    q = rot.rotation_between_quat_wxyz(u, v)
    assert q[0] >= 0
    np.testing.assert_allclose(rot.quat_wxyz_to_matrix(q) @ (u / np.linalg.norm(u)), v, atol=1e-14)


def test_row_products_of_single_quaternions_and_of_rows_against_one_quaternion():
    from posegen_core.geometry import _rows as rows

    rng = np.random.default_rng(5)
    a, b = rng.normal(size=4), rng.normal(size=(4, 3, 7))
    single = rows.quat_multiply(a, b[:, 0, 0])
    assert single.shape == (4,)
    np.testing.assert_allclose(single, rows.quat_multiply(a[:, None, None], b)[:, 0, 0])
    assert rows.quat_multiply(a[:, None, None], b).shape == (4, 3, 7)
    # a constant (3,) vector against rows (3, N)
    np.testing.assert_allclose(rows.cross(a[1:], b[1:, 0]), np.cross(a[1:], b[1:, 0].T).T)
