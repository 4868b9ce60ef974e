import numpy as np
import pytest

from helpers import random_q
from planner import DEFAULT_ARM, InputError, fk, fk_frames, jacobian, matrix_to_pose, pose_to_matrix
from planner.kinematics import euler_xyz_to_matrix

# The check values of docs/arm.md, q in degrees.
CHECKS = [
    ([0, 0, 0, 0, 0, 0], [[0, 0, 1, 0.0855], [1, 0, 0, 0.023], [0, 1, 0, 0.662], [0, 0, 0, 1]]),
    ([30, 20, 40, -30, -90, 10], [[0.8138, 0.2962, 0.5, 0.24689], [0.46985, 0.17101, -0.86603, 0.07037],
                                  [-0.34202, 0.93969, 0.0, 0.55553], [0, 0, 0, 1]]),
    ([-60, 45, 60, -15, -90, 0], [[0.0, 0.5, -0.86603, 0.13188], [0.0, -0.86603, -0.5, -0.35343],
                                  [-1.0, 0.0, 0.0, 0.31682], [0, 0, 0, 1]]),
]


@pytest.mark.parametrize("q_deg,expected", CHECKS)
def test_fk_matches_arm_md_check_values(q_deg, expected):
    T = fk(np.radians(q_deg))
    np.testing.assert_allclose(T, expected, atol=6e-6)


def test_fk_batch_equals_single_and_frames(rng):
    q = random_q(rng, 50)
    T = fk(q)
    assert T.shape == (50, 4, 4)
    for i in (0, 17, 49):
        np.testing.assert_allclose(fk(q[i]), T[i], atol=1e-15)
    np.testing.assert_allclose(fk_frames(q)[:, -1], T, atol=1e-14)


def test_fk_rejects_wrong_shape():
    with pytest.raises(InputError, match=r"expected shape \(N, 6\)"):
        fk(np.zeros((3, 5)))


def test_euler_xyz_is_intrinsic_x_then_y_then_z(rng):
    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    for a, b, c in rng.uniform(-3, 3, size=(20, 3)):
        np.testing.assert_allclose(euler_xyz_to_matrix([a, b, c]), rx(a) @ ry(b) @ rz(c), atol=1e-14)


def test_pose_round_trip(rng):
    T = fk(random_q(rng, 200))
    np.testing.assert_allclose(pose_to_matrix(matrix_to_pose(T)), T, atol=1e-12)


def test_seed_cup_down_orientation_points_z_down():
    T = pose_to_matrix([0.15, 0.35, 0.20, np.pi, 0.0, -np.pi / 2])
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-15)


def test_jacobian_matches_finite_differences(rng):
    q = random_q(rng, 20)
    J = jacobian(q)
    h = 1e-6
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        Tp, Tm = fk(q + dq), fk(q - dq)
        v = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        np.testing.assert_allclose(J[:, :3, j], v, atol=1e-8)
        # angular part: skew part of dR R^T
        dR = (Tp[:, :3, :3] - Tm[:, :3, :3]) / (2 * h)
        W = dR @ np.transpose(fk(q)[:, :3, :3], (0, 2, 1))
        w = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
        np.testing.assert_allclose(J[:, 3:, j], w, atol=1e-8)


def test_arm_model_limits_from_arm_md(arm):
    np.testing.assert_allclose(np.degrees(arm.q_max), [200, 90, 120, 150, 150, 180])
    np.testing.assert_allclose(np.degrees(arm.q_min), [-200, -90, -120, -150, -150, -180])
    np.testing.assert_allclose(np.degrees(arm.v_max), 100)
    np.testing.assert_allclose(np.degrees(arm.a_max), 500)
    assert DEFAULT_ARM.within_limits(np.zeros(6))
