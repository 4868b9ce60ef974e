import numpy as np
import pytest

from planner import CartesianLine, InputError, Quintic, SeedThreePoint, ViaQuintic, fk, solve_near
from planner.kinematics import pose_to_matrix

CUP_DOWN = [np.pi, 0.0, -np.pi / 2]
A = [0.15, 0.35, 0.20, *CUP_DOWN]
B = [-0.15, 0.35, 0.20, *CUP_DOWN]


def numeric_derivative(f, t, h=1e-6):
    return (f(t + h) - f(t - h)) / (2 * h)


def test_quintic_meets_boundary_conditions_and_is_consistent(rng):
    q0, q1 = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6)
    v0, v1, a0, a1 = (rng.uniform(-0.5, 0.5, 6) for _ in range(4))
    tr = Quintic(q0, q1, 2.0, v0, v1, a0, a1)
    q, qd, qdd = tr.evaluate(np.array([0.0, 2.0]))
    np.testing.assert_allclose(q, [q0, q1], atol=1e-12)
    np.testing.assert_allclose(qd, [v0, v1], atol=1e-12)
    np.testing.assert_allclose(qdd, [a0, a1], atol=1e-11)
    t = np.linspace(0.1, 1.9, 7)
    np.testing.assert_allclose(tr.evaluate(t)[1], numeric_derivative(lambda x: tr.evaluate(x)[0], t), atol=1e-7)
    np.testing.assert_allclose(tr.evaluate(t)[2], numeric_derivative(lambda x: tr.evaluate(x)[1], t), atol=1e-6)


def test_quintic_clips_time_and_validates():
    tr = Quintic(np.zeros(6), np.ones(6), 1.0)
    np.testing.assert_allclose(tr.evaluate(np.array([-1.0, 5.0]))[0], [np.zeros(6), np.ones(6)])
    with pytest.raises(InputError, match="duration must be a positive"):
        Quintic(np.zeros(6), np.ones(6), 0.0)


def test_seed_three_point_reaches_middle_but_has_nonzero_end_accelerations():
    q0, qm, q1 = np.zeros(6), np.full(6, 0.3), np.full(6, 1.0)
    tr = SeedThreePoint(q0, qm, q1, t1=0.8, duration=2.0, vm=0.5)
    q, qd, qdd = tr.evaluate(np.array([0.0, 0.8, 2.0]))
    np.testing.assert_allclose(q, [q0, qm, q1], atol=1e-12)
    np.testing.assert_allclose(qd, [np.zeros(6), np.full(6, 0.5), np.zeros(6)], atol=1e-12)
    # the weakness the docs name: a jump from rest in acceleration at both ends
    assert np.all(np.abs(qdd[0]) > 0.1) and np.all(np.abs(qdd[2]) > 0.1)


@pytest.mark.parametrize("vm", [None, 0.4])
def test_via_quintic_is_c2_at_the_via_point_and_rests_at_the_ends(vm):
    q0, qm, q1 = np.zeros(6), np.full(6, 0.3), np.full(6, 1.0)
    tr = ViaQuintic(q0, qm, q1, t1=0.8, duration=2.0, vm=vm)
    q, qd, qdd = tr.evaluate(np.array([0.0, 0.8, 2.0]))
    np.testing.assert_allclose(q, [q0, qm, q1], atol=1e-12)
    np.testing.assert_allclose(qd[[0, 2]], 0, atol=1e-12)
    np.testing.assert_allclose(qdd[[0, 2]], 0, atol=1e-10)
    if vm is not None:
        np.testing.assert_allclose(qd[1], vm, atol=1e-12)
    eps = 1e-7
    left, right = tr.evaluate(np.array([0.8 - eps]))[1:], tr.evaluate(np.array([0.8 + eps]))[1:]
    for a, b in zip(left, right):
        np.testing.assert_allclose(a, b, atol=1e-5)
    # both pieces agree on position at the join
    np.testing.assert_allclose(tr.coeffs2[0], qm, atol=1e-12)


def test_via_quintic_boundary_velocities_are_honoured():
    v1 = np.linspace(-0.2, 0.2, 6)
    tr = ViaQuintic(np.zeros(6), np.full(6, 0.3), np.ones(6), 0.8, 2.0, v0=0.0, v1=v1)
    np.testing.assert_allclose(tr.evaluate(np.array([2.0]))[1][0], v1, atol=1e-12)


def line(n=1000, law="constant", T=3.0):
    return CartesianLine(A, B, T, solve_near(A, np.zeros(6)), n_samples=n, time_law=law)


def test_line_samples_lie_on_the_segment_with_the_cup_held():
    L = line()
    t = np.linspace(0, 3.0, 301)
    T = fk(L.evaluate(t)[0])
    # linear interpolation between 1000 IK samples: chord error well under a micron
    assert np.abs(T[:, 1, 3] - 0.35).max() < 1e-6 and np.abs(T[:, 2, 3] - 0.20).max() < 1e-6
    np.testing.assert_allclose(T[:, :3, :3], np.broadcast_to(pose_to_matrix(A)[:3, :3], (301, 3, 3)), atol=1e-6)
    np.testing.assert_allclose(T[:, 0, 3], 0.15 - 0.1 * t, atol=1e-6)  # constant speed 0.1 m/s
    assert L.max_step == pytest.approx(np.abs(np.diff(L.q_samples, axis=0)).max())


def test_line_velocity_matches_cartesian_speed_through_the_jacobian():
    from planner import jacobian

    L = line()
    t = np.array([0.5, 1.5, 2.5])
    q, qd, _ = L.evaluate(t)
    v = np.einsum("nij,nj->ni", jacobian(q), qd)
    np.testing.assert_allclose(v[:, :3], np.broadcast_to([-0.1, 0, 0], (3, 3)), atol=1e-5)
    np.testing.assert_allclose(v[:, 3:], 0, atol=1e-5)


def test_boundary_velocity_difference_converges_to_jacobian():
    errs = []
    for n in (50, 500, 5000):
        L = line(n)
        errs.append(max(np.abs(L.boundary_velocity(e, "difference") - L.boundary_velocity(e, "jacobian")).max()
                        for e in ("start", "end")))
    assert errs[0] > errs[1] > errs[2]
    speed = np.abs(line(5000).boundary_velocity("start", "jacobian")).max()
    assert errs[2] < 1e-3 * speed
    assert errs[0] / errs[2] > 50  # first order in 1/N


def test_rest_time_law_starts_and_ends_at_rest():
    L = line(law="rest")
    qd = L.evaluate(np.array([0.0, 3.0]))[1]
    np.testing.assert_allclose(qd, 0, atol=1e-12)
    np.testing.assert_allclose(L.boundary_velocity("start"), 0, atol=1e-12)
    assert np.abs(L.evaluate(np.array([1.5]))[1]).max() > 0.1


def test_line_refuses_changing_orientation_and_bad_time_law():
    with pytest.raises(InputError, match="orientation"):
        CartesianLine(A, [-0.15, 0.35, 0.2, np.pi, 0, 0], 3.0, np.zeros(6))
    with pytest.raises(InputError, match="time_law"):
        CartesianLine(A, B, 3.0, np.zeros(6), time_law="trapezoid")
