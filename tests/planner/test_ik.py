import numpy as np
import pytest

from helpers import random_q, wrap
from planner import DEFAULT_ARM, IKError, InputError, fk, ik_all, ik_branches, solve, solve_chain, solve_near, solve_path
from planner.ik import JOINT_LIMITS, OK, WRIST_SINGULAR, joint_alternatives

CUP_DOWN = [np.pi, 0.0, -np.pi / 2]


def rot_err(Ra, Rb):
    """Angle (rad) of the rotation between Ra and Rb, batched."""
    c = (np.trace(np.transpose(Ra, (0, 2, 1)) @ Rb, axis1=1, axis2=2) - 1) / 2
    # acos is ill-conditioned near 0; use the norm of the skew part instead
    D = np.transpose(Ra, (0, 2, 1)) @ Rb
    s = np.linalg.norm(np.stack([D[:, 2, 1] - D[:, 1, 2], D[:, 0, 2] - D[:, 2, 0], D[:, 1, 0] - D[:, 0, 1]], 1), axis=1) / 2
    return np.arctan2(s, c)


def assert_branches_satisfy_fk(T, q_all, tol=1e-9):
    n = 0
    for b in range(q_all.shape[1]):
        ok = ~np.isnan(q_all[:, b, 0])
        if not ok.any():
            continue
        Tb = fk(q_all[ok, b])
        assert np.abs(Tb[:, :3, 3] - T[ok, :3, 3]).max() < tol
        assert rot_err(Tb[:, :3, :3], T[ok, :3, :3]).max() < tol
        n += ok.sum()
    return n


def test_every_branch_satisfies_fk_over_random_workspace(rng):
    q = random_q(rng, 5000)
    T = fk(q)
    q_all, status = ik_branches(T)
    assert q_all.shape == (5000, 8, 6) and status.shape == (5000, 8)
    # every branch the solver computed (in limits or not) reproduces the pose
    assert assert_branches_satisfy_fk(T, q_all) > 5000


def test_round_trip_recovers_the_original_joints(rng):
    q = random_q(rng, 3000)
    q_all = ik_all(fk(q))
    d = np.abs(wrap(q_all - q[:, None, :])).max(axis=2)
    assert np.nanmin(d, axis=1).max() < 1e-7


def test_returned_angles_inside_limits_and_nan_marks_unusable(rng):
    q_all = ik_all(fk(random_q(rng, 1000)))
    ok = ~np.isnan(q_all[..., 0])
    assert DEFAULT_ARM.within_limits(q_all[ok]).all()
    # NaN is whole-branch: either every joint or none
    assert (np.isnan(q_all).any(axis=2) == np.isnan(q_all).all(axis=2)).all()


@pytest.mark.parametrize("q_deg", [[0, 0, 0, 0, 0, 0], [30, 20, 40, -30, -90, 10], [-60, 45, 60, -15, -90, 0]])
def test_arm_md_check_poses_solve_back(q_deg):
    # two of them (q5 = -90 deg) sit exactly on the wrist singularity
    q = np.radians(q_deg)
    sols = solve(fk(q), q6_ref=q[5])
    assert sols.shape[0] == 6
    assert np.abs(wrap(sols.T - q)).max(axis=1).min() < 1e-9


def test_batch_equals_pose_by_pose_reference(rng):
    T = fk(random_q(rng, 100))
    batch = ik_all(T)
    loop = np.stack([ik_all(T[i])[0] for i in range(100)])
    np.testing.assert_array_equal(np.isnan(batch), np.isnan(loop))
    np.testing.assert_allclose(batch[~np.isnan(batch)], loop[~np.isnan(loop)], atol=1e-13)


def test_accepts_pose_vectors_like_the_seed():
    qa = ik_all(np.array([[0.15, 0.35, 0.20, *CUP_DOWN], [-0.15, 0.35, 0.20, *CUP_DOWN]]))
    assert qa.shape == (2, 8, 6)
    assert (~np.isnan(qa[:, :, 0])).sum(axis=1).min() >= 1


def test_solve_returns_6_by_k_including_second_joint1_representation():
    q = np.radians([170, 10, 30, 20, 40, 5])
    sols = solve(fk(q))
    assert sols.shape[0] == 6
    # joint 1 spans +-200 deg, so 170 deg is also -190 deg
    j1 = np.degrees(sols[0])
    assert np.any(np.isclose(j1, 170)) and np.any(np.isclose(j1, -190))
    np.testing.assert_allclose(fk(sols.T)[:, :3, 3], np.broadcast_to(fk(q)[:3, 3], (sols.shape[1], 3)), atol=1e-9)


def test_joint_alternatives_only_for_wide_joints():
    alts = joint_alternatives(np.radians([[150, 0, 0, 0, 0, 170]]))
    assert {round(a) for a in np.degrees(alts[:, 0])} == {150}
    alts = joint_alternatives(np.radians([[170, 0, 0, 0, 0, 170]]))
    assert {round(a) for a in np.degrees(alts[:, 0])} == {170, -190}
    assert {round(a) for a in np.degrees(alts[:, 5])} == {170}


def test_solve_near_picks_the_continuous_branch(rng):
    q = random_q(rng, 200)
    for qi in q:
        T = fk(qi)
        near = solve_near(T, qi + 1e-3)
        assert np.abs(near - qi).max() < 1e-6


def test_out_of_reach_names_the_pose_and_reason():
    with pytest.raises(IKError, match="out of reach") as e:
        solve([1.0, 0.0, 0.2, *CUP_DOWN])
    assert e.value.reason == "out_of_reach"
    assert "x=1.0000" in str(e.value)


def test_wrist_singular_pose_is_solved_around_joint6_or_refused_on_request():
    q = np.radians([10, 20, 30, 40, -90, 25])  # theta5 = q5 + 90 deg = 0: joints 4 and 6 align
    T = fk(q)
    q_all, status = ik_branches(T, q6_ref=np.radians(-30))
    sing = status == WRIST_SINGULAR
    assert sing.any()
    np.testing.assert_allclose(q_all[sing][:, 5], np.radians(-30))
    assert_branches_satisfy_fk(T[None], np.where(sing[..., None], q_all, np.nan))
    # solve_near keeps joint 6 where the previous joint vector had it: the original q
    np.testing.assert_allclose(solve_near(T, q), q, atol=1e-9)
    only_singular = np.radians([10, 20, 30, 40, -90, 25])
    q_all, status = ik_branches(fk(only_singular))
    if not np.any(status == OK):
        with pytest.raises(IKError, match="wrist singularity") as e:
            solve(fk(only_singular), allow_singular=False)
        assert e.value.reason == "wrist_singular"
    else:
        assert solve(fk(only_singular), allow_singular=False).shape[1] >= 1


def test_wrist_singular_refusal_names_the_reason():
    # a pose whose only in-limit solutions are singular: cup along the base axis direction
    T = fk(np.radians([0, 0, 0, 0, -90, 0]))
    q_all, status = ik_branches(T)
    assert not np.any(status == OK)
    with pytest.raises(IKError) as e:
        solve(T, allow_singular=False)
    assert e.value.reason in ("wrist_singular", "joint_limits")
    assert "pose [x=" in str(e.value)


@pytest.mark.parametrize("eps", [1e-4, 1e-6, 1e-8])
def test_near_wrist_singular_poses_stay_accurate(eps):
    q = np.radians([10, 20, 30, 40, -90, 25])
    q[4] += eps
    T = fk(q)
    q_all, status = ik_branches(T[None])
    assert (status == OK).any()
    assert_branches_satisfy_fk(T[None], np.where((status == OK)[..., None], q_all, np.nan), tol=1e-9)


@pytest.mark.parametrize("q_deg", [[0, 0, 1e-7, 0, 30, 0], [20, 30, -1e-7, 10, 40, 5]])
def test_near_elbow_singular_poses_stay_accurate(q_deg):
    T = fk(np.radians(q_deg))
    q_all, status = ik_branches(T[None])
    assert (status == OK).any()
    assert_branches_satisfy_fk(T[None], q_all, tol=1e-6)  # acos near 1: sqrt(eps) conditioning


def test_near_shoulder_singular_pose_is_solved():
    # wrist centre right above the base axis, at the d4 offset
    q_all = ik_all([0.023 + 1e-7, 0.0855, 0.5, np.pi / 2, 0, 0])
    T = fk(q_all[0][~np.isnan(q_all[0, :, 0])])
    assert T.shape[0] >= 1


def test_only_outside_limits_says_which_joint(rng):
    # search a pose whose every geometric solution breaks some limit
    for _ in range(50):
        q = rng.uniform(np.radians([-180, -180, -180, -180, -180, -180]), np.radians([180] * 6), size=(2000, 6))
        q_all, status = ik_branches(fk(q))
        only = np.flatnonzero(np.all(status != OK, axis=1) & np.any(status == JOINT_LIMITS, axis=1))
        if only.size:
            break
    with pytest.raises(IKError, match=r"only outside the joint limits: .*joint\d = .* deg, limit") as e:
        solve(fk(q[only[0]]))
    assert e.value.reason == "joint_limits"


def test_solve_path_keeps_branch_and_reports_step():
    line = np.array([[x, 0.35, 0.20, *CUP_DOWN] for x in np.linspace(0.15, -0.15, 1000)])
    q_prev = solve_near(line[0], np.zeros(6))
    sol = solve_path(line, q_prev)
    assert sol.q.shape == (1000, 6)
    np.testing.assert_allclose(fk(sol.q)[:, :3, 3], line[:, :3], atol=1e-9)
    assert 0 < sol.max_step < np.radians(0.1)
    assert np.abs(np.diff(sol.q, axis=0)).max() == pytest.approx(sol.max_step)


def test_solve_path_refuses_an_unreachable_sample_and_hold_is_opt_in():
    line = np.array([[x, 0.35, 0.20, *CUP_DOWN] for x in np.linspace(0.15, 0.60, 200)])
    q_prev = solve_near(line[0], np.zeros(6))
    with pytest.raises(IKError) as e:
        solve_path(line, q_prev)
    assert e.value.index is not None and e.value.index > 0
    held = solve_path(line, q_prev, on_unreachable="hold", max_step=np.pi)
    assert held.held and held.held[0] == e.value.index
    np.testing.assert_array_equal(held.q[held.held[-1]], held.q[held.held[0] - 1])


def test_solve_path_refuses_a_jump():
    line = np.array([[x, 0.35, 0.20, *CUP_DOWN] for x in np.linspace(0.15, -0.15, 20)])
    with pytest.raises(IKError, match="jumps") as e:
        solve_path(line, solve_near(line[0], np.zeros(6)), max_step=np.radians(1.0))
    assert e.value.reason == "branch_flip"


def test_bad_input_shapes_name_the_argument():
    with pytest.raises(InputError, match="solve_near"):
        solve_near([0.15, 0.35, 0.2, *CUP_DOWN], np.zeros(5))
    with pytest.raises(InputError, match=r"\(N, 4, 4\) transforms or \(N, 6\) poses"):
        ik_all(np.zeros((3, 7)))



@pytest.mark.parametrize("n", [11, 401])  # a short path solved all branches at once, a long one on its branch
@pytest.mark.parametrize("off", [0.01, 1.0, 3.0])
def test_path_into_the_wrist_singularity_keeps_joint6_of_its_first_sample(off, n):
    # q5 reaches -90 deg (the singularity) at the last sample with joint 6 still; q_prev's joint 6 is
    # off, so the path's own first value, not q_prev's, is what the singular sample keeps (with
    # q_prev's, 1 rad off or more, that sample is out of reach on every branch)
    from planner.ik import ONE_BRANCH_FROM

    assert (n >= ONE_BRANCH_FROM) == (n == 401)
    q = np.linspace(np.radians([10, 30, 40, -20, -80, 23]), np.radians([12, 31, 41, -21, -90, 23]), n)
    q_prev = q[0] + np.array([0, 0, 0, 0, 0, off])
    _, status = ik_branches(fk(q[-1]))
    assert (status == WRIST_SINGULAR).any()
    path = solve_path(fk(q), q_prev)
    assert np.abs(path.q - q).max() < 1e-9


@pytest.mark.parametrize("n, flips_at", [(21, 11), (401, 201)])
def test_path_through_the_wrist_singularity_is_refused_as_a_branch_flip(n, flips_at):
    # sin(theta5) changes sign there, so no branch covers the whole path: said, with the sample
    q = np.linspace(np.radians([10, 30, 40, -20, -80, 23]), np.radians([12, 31, 41, -21, -100, 23]), n)
    with pytest.raises(IKError, match=f"sample {flips_at} of {n} cannot stay on branch") as e:
        solve_path(fk(q), q[0])
    assert e.value.reason == "branch_flip" and e.value.index == flips_at


def test_solve_chain_is_solve_near_pose_by_pose(rng):
    # random waypoints, three of them on the wrist singularity (q5 = -90 deg), where joint 6 comes
    # from the waypoint before (so it keeps its value there): the chain must give what solve_near
    # called in turn gives
    q = np.radians([10, 30, 40, -20, -60, 23]) + np.cumsum(rng.uniform(-0.05, 0.05, (12, 6)), axis=0)
    for k in (3, 4, 9):
        q[k, 4], q[k, 5] = -np.pi / 2, q[k - 1, 5]
    T = fk(q)
    q_prev = q[0] + 0.05
    expected, prev = [], q_prev
    for Tk in T:
        prev = solve_near(Tk, prev)
        expected.append(prev)
    assert np.array_equal(solve_chain(T, q_prev), np.array(expected))


def test_solve_chain_names_the_waypoint_it_cannot_solve():
    T = fk(np.radians([[10, 20, 30, 40, -60, 25], [0, 0, 0, 0, -60, 0]]))
    T[1, :3, 3] = [2.0, 0.0, 0.1]  # 2 m out: no arm reaches it
    with pytest.raises(IKError, match="out of reach") as e:
        solve_chain(T, np.zeros(6))
    assert e.value.index == 1 and e.value.reason == "out_of_reach"


@pytest.mark.parametrize("change", [dict(alpha=[-np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0]),
                                    dict(a=[0, 0.2, 0.2, 0.01, 0, 0]), dict(d=[0.1, 0.02, 0, 0.1, 0.1, 0.05])])
def test_an_arm_the_closed_form_does_not_solve_is_refused_every_time(change):
    import dataclasses

    bent = dataclasses.replace(DEFAULT_ARM, name="bent", **change)
    T = fk(np.radians([10, 20, 30, 40, -60, 25]))
    assert (ik_branches(T)[1] == OK).any()  # the real arm is solved (and its check kept)
    for _ in range(2):  # refused again: only arms found right are remembered
        with pytest.raises(InputError, match="arm 'bent' does not have the UR-like structure"):
            ik_branches(T, bent)


def test_solve_chain_is_solve_near_pose_by_pose_into_the_singularity(rng):
    # a pose, then one near it on the wrist singularity, from a q_prev whose joint 6 is anywhere: with
    # q_prev's joint 6 the singular pose is often out of reach or on another branch, with the first
    # pose's (what solve_near in turn uses) it is not
    for _ in range(150):
        q0 = random_q(rng, 1)[0]
        q1 = q0 + rng.uniform(-0.3, 0.3, 6)
        q1[4] = -np.pi / 2
        q_prev = q0.copy()
        q_prev[5] = rng.uniform(-np.pi, np.pi)
        T = fk(np.array([q0, q1]))
        try:
            first = solve_near(T[0], q_prev)
            expected = np.array([first, solve_near(T[1], first)])
        except IKError:
            with pytest.raises(IKError):
                solve_chain(T, q_prev)
            continue
        assert np.array_equal(solve_chain(T, q_prev), expected)
