"""Closed-form inverse kinematics for the UR-like arm with an offset wrist.

Joints 2, 3 and 4 have parallel axes; the wrist is offset sideways by ``d4``
and along the forearm by ``d5``; the suction point sits ``d6`` out of the
last joint. Such an arm has up to eight solutions per pose, indexed

``branch = 4 * shoulder + 2 * wrist + elbow``  (each of the three is 0 or 1)

where ``shoulder`` picks one of the two base angles that put the wrist plane
through the wrist centre, ``wrist`` the sign of ``sin(theta5)`` and ``elbow``
the sign of ``theta3``.

Derivation, all in the base frame with ``x6, y6, z6, p6`` the columns of the
target transform and ``theta_i = q_i + offset_i``:

1. wrist centre ``p5 = p6 - d6 z6``; the axis of joint 2 is
   ``z1 = (-sin th1, cos th1, 0)`` and ``p5 . z1 = d4`` gives ``th1``;
2. ``z6 . z1 = -cos th5`` and ``|sin th5| = |(x6 . z1, y6 . z1)|`` give ``th5``;
3. ``(x6 . z1, y6 . z1) = sin th5 (cos th6, -sin th6)`` gives ``th6``
   (undefined when ``sin th5 = 0``: the wrist singularity);
4. ``z4 = sin th6 x6 + cos th6 y6``, joint-4 origin ``p4 = p5 - d5 z4``;
   projected on the arm plane this is a planar 2R problem for ``th2, th3``;
5. ``x4 = cos th5 (cos th6 x6 - sin th6 y6) + sin th5 z6`` gives
   ``th2 + th3 + th4``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arm import DEFAULT_ARM, N_JOINTS, ArmModel
from .errors import IKError, InputError
from .kinematics import as_transforms, matrix_to_pose

N_BRANCHES = 8

#: Status codes of :func:`ik_branches`, per pose and branch.
OK, OUT_OF_REACH, WRIST_SINGULAR, JOINT_LIMITS = 0, 1, 2, 3
STATUS_NAMES = {OK: "ok", OUT_OF_REACH: "out_of_reach", WRIST_SINGULAR: "wrist_singular",
                JOINT_LIMITS: "joint_limits"}

#: |sin(theta5)| below this is treated as the wrist singularity.
SINGULAR_EPS = 1e-9

_ALPHA = (-np.pi / 2, 0.0, 0.0, np.pi / 2, np.pi / 2, 0.0)

# Sign of each choice along its axis of the branch arrays below: the first choice is +, the second -.
_FIRST_SECOND = np.array([[1.0], [-1.0]])


#: the arms whose structure was found right, by id (each held, so its id is not reused while in here)
_STRUCTURE_OK: dict = {}


def _check_structure(arm: ArmModel) -> None:
    if _STRUCTURE_OK.get(id(arm)) is arm:  # every IK call, a single pose's too, asks
        return
    # in plain floats, with np.allclose's tolerances
    a, d = arm.a.tolist(), arm.d.tolist()
    ok = (all(abs(x - y) <= 1e-8 + 1e-5 * abs(y) for x, y in zip(arm.alpha.tolist(), _ALPHA))
          and a[0] == 0 and not any(a[3:]) and not any(d[1:3]) and a[1] > 0 and a[2] > 0)
    if not ok:
        raise InputError(
            f"closed-form IK: arm {arm.name!r} does not have the UR-like structure it solves "
            "(alpha = [-pi/2, 0, 0, pi/2, pi/2, 0], a1 = a4 = a5 = a6 = 0, d2 = d3 = 0, a2, a3 > 0)"
        )
    if len(_STRUCTURE_OK) >= 64:  # a sweep over arm models: keep the memory bounded
        _STRUCTURE_OK.clear()
    _STRUCTURE_OK[id(arm)] = arm


def _clip1(x: np.ndarray) -> np.ndarray:
    """``x`` clipped to [-1, 1] (np.clip costs several times as much on small arrays)."""
    return np.minimum(np.maximum(x, -1.0), 1.0)


def _wrap(x: np.ndarray) -> np.ndarray:
    """Wrap angles into (-pi, pi]."""
    return x - 2 * np.pi * np.ceil((x - np.pi) / (2 * np.pi))  # np.mod is 10x slower on floats


def _branches(poses, arm: ArmModel, q6_ref, branch: int | None = None) -> tuple:
    """:func:`ik_branches`, and per pose whether it is at the wrist singularity ``(N,)`` (on either
    shoulder, whether or not the branch is then in reach: joint 6's value there decides that too).

    ``branch`` (0..7): that branch only, ``(N, 1, 6)`` and ``(N, 1)`` (a path that follows one branch
    needs no other: an eighth of the work past the base angle), its singularity its shoulder's.
    """
    _check_structure(arm)
    T, _ = as_transforms(poses, "ik(poses)")
    a2, a3 = arm.a[1], arm.a[2]
    d1, d4, d5, d6 = arm.d[0], arm.d[3], arm.d[4], arm.d[5]
    n = T.shape[0]
    # the target's axes and origin by component, each (N,) and contiguous: the pose index is the last
    # axis of every array below, so each operation runs over N values and the branch choices
    # (shoulder, wrist, elbow: the leading axes, 2 each) only repeat it
    (x6x, y6x, z6x, p6x), (x6y, y6y, z6y, p6y), (x6z, y6z, z6z, p6z) = np.ascontiguousarray(
        T[:, :3, :].transpose(1, 2, 0))
    # per choice (shoulder, wrist, elbow) its signs, (2, 1): + for the first, - for the second; or, for
    # one branch, its own (1, 1)
    pm, shift = _FIRST_SECOND, np.array([[0.0], [np.pi]])
    sh = wr = el = pm
    if branch is not None:
        s, w, e = branch // 4, branch // 2 % 2, branch % 2
        sh, shift, wr, el = pm[s:s + 1], shift[s:s + 1], pm[w:w + 1], pm[e:e + 1]

    # 1. wrist centre and the base angle, two choices (shoulder axis): th1 = phi - alpha or phi - pi + alpha
    p5x, p5y, p5z = p6x - d6 * z6x, p6y - d6 * z6y, p6z - d6 * z6z
    r = np.sqrt(p5x * p5x + p5y * p5y)
    reach1 = r >= abs(d4) - 1e-12
    # NaN where the wrist centre is out of reach: it runs through every joint of those branches
    alpha = np.arcsin(np.where(reach1, _clip1(d4 / np.where(r > 0, r, 1.0)), np.nan))
    th1 = np.arctan2(p5y, p5x) - sh * alpha - shift  # (2, N)
    c1, s1 = np.cos(th1), np.sin(th1)  # x1 = (c1, s1, 0), z1 = (-s1, c1, 0)

    # 2./3. wrist angles, two choices of the sign of sin(th5): (2, 2, N)
    xz = c1 * x6y - s1 * x6x
    yz = c1 * y6y - s1 * y6x
    zz = c1 * z6y - s1 * z6x
    s5_abs = np.sqrt(xz * xz + yz * yz)
    singular = s5_abs < SINGULAR_EPS  # (2, N)
    th5 = np.arctan2(np.where(singular, 0.0, s5_abs)[:, None] * wr, -zz[:, None])
    th6 = np.arctan2(-yz[:, None] * wr, xz[:, None] * wr)
    ref6 = np.asarray(q6_ref, dtype=float)
    if ref6.ndim:
        try:
            ref6 = np.broadcast_to(ref6, (n,))
        except ValueError:
            raise InputError(f"ik(q6_ref): expected a number or {n} of them, got shape {ref6.shape}") from None
    if singular.any():
        th6 = np.where(singular[:, None], ref6 + arm.offset[5], th6)
    c5, s5 = np.cos(th5), np.sin(th5)
    c6, s6 = np.cos(th6), np.sin(th6)
    c1, s1 = c1[:, None], s1[:, None]

    # 4. planar 2R problem in the arm plane: joint-4 origin p4 = p5 - d5 z4, z4 = s6 x6 + c6 y6
    p4x = p5x - d5 * (s6 * x6x + c6 * y6x)
    p4y = p5y - d5 * (s6 * x6y + c6 * y6y)
    p4z = p5z - d5 * (s6 * x6z + c6 * y6z)
    px = p4x * c1 + p4y * s1
    py = d1 - p4z
    D = (px * px + py * py - a2**2 - a3**2) / (2 * a2 * a3)
    reach2 = np.abs(D) <= 1 + 1e-12  # (2, 2, N)
    D = np.where(reach2, _clip1(D), np.nan)  # NaN through th2, th3, th4 where out of reach ...
    hole = 0.0 * D  # ... and th1, th5, th6 as they join the (2, 2, N) arrays (adding +-0 changes no number)
    th1, th5, th6 = th1[:, None] + hole, th5 + hole, th6 + hole
    th3_abs = np.arccos(D)
    gamma = np.arctan2(py, px)
    beta = np.arctan2(a3 * np.sqrt(1.0 - D * D), a2 + a3 * D)  # th2 = gamma - beta, beta's sign th3's

    # 5. th2 + th3 + th4 from x4 = c5 (c6 x6 - s6 y6) + s5 z6, measured in (x1, y1 = -z0)
    x4x = c5 * (c6 * x6x - s6 * y6x) + s5 * z6x
    x4y = c5 * (c6 * x6y - s6 * y6y) + s5 * z6y
    x4z = c5 * (c6 * x6z - s6 * y6z) + s5 * z6z
    th234 = np.arctan2(-x4z, x4x * c1 + x4y * s1)

    # (joint, shoulder, wrist, elbow, pose): each joint where it has its own resolution broadcast into
    # it, the elbow's two signs making th2, th3, th4 (th4 = th234 - th2 - th3); then the offsets off,
    # the wrap and the limits over the whole array at once, read as (N, 8, 6)
    shape = (len(sh), len(wr), len(el), n)
    theta = np.empty((N_JOINTS, *shape))
    theta[0] = th1[:, :, None]
    theta[1] = gamma[:, :, None] - el * beta[:, :, None]
    theta[2] = el * th3_abs[:, :, None]
    theta[3] = (th234 - gamma)[:, :, None] - el * (th3_abs - beta)[:, :, None]
    theta[4] = th5[:, :, None]
    theta[5] = th6[:, :, None]
    theta -= arm.offset.reshape(N_JOINTS, 1, 1, 1, 1)
    theta = _wrap_in_place(theta)
    lo, hi = (b.reshape(N_JOINTS, 1, 1, 1, 1) for b in arm.limits_with_tolerance)
    outside = np.any((theta < lo) | (theta > hi), axis=0)

    # the worst reason wins: out of reach, then joint limits, then the singularity
    reach = reach1 & reach2[:, :, None]
    status = np.where(reach, np.where(outside, JOINT_LIMITS, np.where(singular[:, None, None], WRIST_SINGULAR, OK)),
                      OUT_OF_REACH).astype(np.int8).reshape(-1, n)
    return theta.reshape(N_JOINTS, -1, n).transpose(2, 1, 0), status.T, singular.any(axis=0)


def ik_branches(poses, arm: ArmModel = DEFAULT_ARM, q6_ref=0.0) -> tuple[np.ndarray, np.ndarray]:
    """All eight IK branches with a status per branch.

    ``poses``: ``(N, 4, 4)`` transforms or ``(N, 6)`` ``[x, y, z, rx, ry, rz]``
    (a single pose is accepted too and is returned with ``N = 1``).

    Returns ``q`` of shape ``(N, 8, 6)`` and ``status`` of shape ``(N, 8)``
    (``OK``, ``OUT_OF_REACH``, ``WRIST_SINGULAR``, ``JOINT_LIMITS``). Every
    angle is wrapped into ``(-pi, pi]``; a branch whose wrapped angles break a
    limit is marked ``JOINT_LIMITS`` (its angles are kept so a caller can say
    by how much); unreachable branches are NaN.

    At the wrist singularity (``sin th5 = 0``: the axes of joints 4 and 6
    align) the pose fixes only a combination of joints, so joint 6 is set to
    ``q6_ref`` (scalar or ``(N,)``, rad) and the rest solved around it; such
    branches are exact solutions marked ``WRIST_SINGULAR`` (a limit breach
    there still reads ``JOINT_LIMITS``).

    One algorithm that reads top to bottom (wrist centre, the shoulder, elbow
    and wrist branches in closed form, then the limit check), so it is kept
    in one function (:func:`_branches`). Every quantity past step 1 is an ``(N, 8)`` array, one
    column per branch, and vectors are kept as their x, y, z components: the
    solver is a few dozen whole-array operations whatever ``N`` is, which is
    what makes a single pose cheap and a dense line fast.
    """
    q, status, _ = _branches(poses, arm, q6_ref)
    return q, status


def _wrap_in_place(x: np.ndarray) -> np.ndarray:
    """:func:`_wrap` of an array the caller gives up: one temporary instead of four."""
    k = x - np.pi
    k /= 2 * np.pi
    np.ceil(k, out=k)
    k *= 2 * np.pi
    return np.subtract(x, k, out=x)


def _usable(status: np.ndarray, allow_singular: bool) -> np.ndarray:
    return (status == OK) | ((status == WRIST_SINGULAR) if allow_singular else False)


def ik_all(poses, arm: ArmModel = DEFAULT_ARM, respect_limits: bool = True, *,
           allow_singular: bool = True, q6_ref=0.0) -> np.ndarray:
    """Every IK branch, ``(N, 8, 6)``, NaN where a branch is not usable.

    With ``respect_limits`` (default) a branch outside the joint limits is NaN
    too; with ``allow_singular=False`` so is a wrist-singular one (whose joint
    6 is ``q6_ref``). Joint 1 is reported in ``(-pi, pi]``; see
    :func:`joint_alternatives` for its second representation inside +-200 deg.
    """
    q, status = ik_branches(poses, arm, q6_ref)
    keep = _usable(status, allow_singular)
    if not respect_limits:
        keep |= status == JOINT_LIMITS
    q = q.copy()
    q[~keep] = np.nan
    return q


def joint_alternatives(q, arm: ArmModel = DEFAULT_ARM) -> np.ndarray:
    """All representations of joint vectors ``(K, 6)`` inside the limits, shifting joints by 2 pi.

    Returns ``(M, 6)`` with every combination of ``q_j + 2 pi k`` that stays
    in limits (for this arm only joint 1 can have two).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    out = [q]
    for j in np.flatnonzero(arm.q_max - arm.q_min > 2 * np.pi).tolist():  # the joints with more than a turn
        grown = []
        for cand in out:
            for k in (-1, 1):
                alt = cand.copy()
                alt[:, j] += 2 * np.pi * k
                grown.append(alt)
        out = out + grown
    allq = np.concatenate(out, axis=0)
    return allq[arm.within_limits(allq)]


def _describe(pose_row: np.ndarray) -> str:
    x, y, z, rx, ry, rz = pose_row
    return (f"[x={x:.4f}, y={y:.4f}, z={z:.4f} m, rx={np.degrees(rx):.1f}, "
            f"ry={np.degrees(ry):.1f}, rz={np.degrees(rz):.1f} deg]")


def _limit_detail(q: np.ndarray, arm: ArmModel) -> str:
    """Say which joint of the closest branch is outside its limit, and by how much."""
    over = np.maximum(q - arm.q_max, arm.q_min - q)
    # the branch whose worst excess is smallest, and its worst joint
    worst = np.nanmax(over, axis=1)
    b = int(np.nanargmin(worst))
    j = int(np.nanargmax(over[b]))
    return (f"closest branch {b} needs joint{j + 1} = {np.degrees(q[b, j]):.1f} deg, limit "
            f"[{np.degrees(arm.q_min[j]):.0f}, {np.degrees(arm.q_max[j]):.0f}] deg")


def explain_failure(pose_row: np.ndarray, q: np.ndarray, status: np.ndarray, arm: ArmModel,
                    index=None) -> IKError:
    """Build the IKError for one pose whose branches are all unusable."""
    where = f"pose {index} " if index is not None else "pose "
    desc = where + _describe(pose_row)
    if np.all(status == OUT_OF_REACH):
        return IKError(f"IK: {desc} is out of reach of arm {arm.name!r}", reason="out_of_reach",
                       pose=pose_row, index=index)
    if np.any(status == WRIST_SINGULAR) and not np.any(status == JOINT_LIMITS):
        return IKError(f"IK: {desc} is at the wrist singularity (theta5 = q5 + 90 deg at 0 or 180 deg: "
                       "joints 4 and 6 align and joint 6 is undefined); allow singular solutions "
                       "or tilt the cup slightly",
                       reason="wrist_singular", pose=pose_row, index=index)
    qa = q[status == JOINT_LIMITS]
    return IKError(f"IK: {desc} is reachable only outside the joint limits: "
                   f"{_limit_detail(qa, arm)}", reason="joint_limits", pose=pose_row, index=index)


def solve(pose, arm: ArmModel = DEFAULT_ARM, *, allow_singular: bool = True, q6_ref: float = 0.0) -> np.ndarray:
    """Seed-compatible call: every valid solution of one pose as a ``6 x k`` matrix.

    Columns are solutions inside the joint limits, including the second
    representation of joint 1 where it exists. Unlike the seed, the column
    order carries no meaning; pick by :func:`solve_near`, not by index.
    At the wrist singularity joint 6 is ``q6_ref`` (refused with
    ``allow_singular=False``). Raises :class:`IKError` when there is none.
    """
    T, single = as_transforms(pose, "solve(pose)")
    if not single:
        raise InputError(f"solve(pose): expects one pose, got {T.shape[0]}; use ik_all for batches")
    q, status = ik_branches(T, arm, q6_ref)
    ok = q[0][_usable(status[0], allow_singular)]
    if ok.shape[0] == 0:
        raise explain_failure(matrix_to_pose(T)[0], q[0], status[0], arm)
    return joint_alternatives(ok, arm).T


def solve_near(pose, q_prev, arm: ArmModel = DEFAULT_ARM, *, allow_singular: bool = True) -> np.ndarray:
    """The solution inside the limits closest (max-abs joint distance) to ``q_prev``, shape ``(6,)``.

    At the wrist singularity joint 6 keeps ``q_prev``'s value.
    """
    q_prev = np.asarray(q_prev, dtype=float)
    if q_prev.shape != (N_JOINTS,):
        raise InputError(f"solve_near(q_prev): expected shape (6,), got {q_prev.shape}")
    T, single = as_transforms(pose, "solve_near(pose)")
    if not single:
        raise InputError(f"solve_near(pose): expects one pose, got {T.shape[0]}; use solve_path for a sequence")
    q, status = ik_branches(T, arm, float(q_prev[5]))
    return _nearest(T, q[0], status[0], q_prev, arm, allow_singular)


def solve_chain(poses, q_prev, arm: ArmModel = DEFAULT_ARM, *, allow_singular: bool = True) -> np.ndarray:
    """Each pose's solution closest to the one before it (the first's to ``q_prev``), ``(K, 6)``.

    What :func:`solve_near` called pose by pose gives, in one IK call: waypoints that follow each
    other. Raises :class:`IKError` for the first pose with no solution, its ``index`` set.
    """
    q_prev = np.asarray(q_prev, dtype=float)
    if q_prev.shape != (N_JOINTS,):
        raise InputError(f"solve_chain(q_prev): expected shape (6,), got {q_prev.shape}")
    T, _ = as_transforms(poses, "solve_chain(poses)")
    ref6 = float(q_prev[5])
    q_all, status, singular = _branches(T, arm, ref6)
    out = np.empty((T.shape[0], N_JOINTS))
    prev = q_prev
    for k in range(T.shape[0]):
        q_k, status_k = q_all[k], status[k]
        if prev[5] != ref6 and singular[k]:
            # joint 6 at the singularity keeps the previous waypoint's value: solve this one with it
            q_k, status_k = (a[0] for a in ik_branches(T[k:k + 1], arm, float(prev[5])))
        try:
            out[k] = prev = _nearest(T[k:k + 1], q_k, status_k, prev, arm, allow_singular)
        except IKError as e:
            e.index = k
            raise
    return out


def _nearest(T: np.ndarray, q: np.ndarray, status: np.ndarray, q_prev: np.ndarray, arm: ArmModel,
             allow_singular: bool) -> np.ndarray:
    """Of one pose's branches ``q`` ``(8, 6)`` (``T``: that pose, ``(1, 4, 4)``), the usable one closest to ``q_prev``."""
    ok = q[_usable(status, allow_singular)]
    if ok.shape[0] == 0:
        raise explain_failure(matrix_to_pose(T)[0], q, status, arm)
    cands = joint_alternatives(ok, arm)
    return cands[int(np.argmin(np.max(np.abs(cands - q_prev), axis=1)))]


@dataclass
class PathSolution:
    """Joint path for a sequence of poses, from :func:`solve_path`.

    ``q``: ``(N, 6)``; ``branch``: the IK branch followed; ``max_step``: the
    largest joint change between consecutive samples (rad) and
    ``max_step_index``/``max_step_joint`` where it is; ``held``: indices of
    samples that copied the previous solution (only with ``on_unreachable="hold"``).
    """

    q: np.ndarray
    branch: int
    max_step: float
    max_step_index: int
    max_step_joint: int
    held: list


#: From this many poses a path is solved on its first pose's branch only, after that pose alone (below it,
#: the eight branches of every pose in one call cost less than the second call).
ONE_BRANCH_FROM = 200


def solve_path(poses, q_prev, arm: ArmModel = DEFAULT_ARM, *, max_step: float = np.radians(5.0),
               on_unreachable: str = "raise") -> PathSolution:
    """Solve a dense pose sequence ``(N, 6)`` or ``(N, 4, 4)`` with branch continuity.

    The branch is the one closest to ``q_prev`` at the first pose and is kept
    along the whole path; joints with a range above 360 deg are unwrapped so
    they move continuously. Raises :class:`IKError` when a sample has no
    solution on that branch (``on_unreachable="raise"``, the default) or when a
    step between samples exceeds ``max_step`` (the branch would flip).
    ``on_unreachable="hold"`` is the seed's behaviour, an explicit opt-in: an
    unreachable sample copies the previous solution and is listed in ``held``.
    """
    if on_unreachable not in ("raise", "hold"):
        raise InputError(f"solve_path(on_unreachable): expected 'raise' or 'hold', got {on_unreachable!r}")
    T, _ = as_transforms(poses, "solve_path(poses)")
    q_prev = np.asarray(q_prev, dtype=float)
    if q_prev.shape != (N_JOINTS,):
        raise InputError(f"solve_path(q_prev): expected shape (6,), got {q_prev.shape}")
    # the first pose's solution, and its branch (up to a 2 pi shift of a joint), from all its branches;
    # then the whole path on that branch only. Joint 6 at a singular sample keeps the path's first
    # value, so when that is not q_prev's the path is solved with it
    ref6 = float(q_prev[5])
    one_branch = len(T) >= ONE_BRANCH_FROM
    if one_branch:  # pose 0 alone, then the path on its branch only
        q_all, status, singular = _branches(T[:1], arm, ref6)
    else:  # all branches of the path at once: a short path costs one call whatever it solves
        q_all, status, singular = _branches(T, arm, ref6)
    first = _nearest(T[:1], q_all[0], status[0], q_prev, arm, True)
    diff = np.abs(_wrap(q_all[0] - first)).max(axis=1)
    branch = int(np.argmin(np.where(_usable(status[0], True), diff, np.inf)))  # usable: no NaN
    if one_branch:
        q_all, status, singular = _branches(T, arm, ref6, branch)
        branch_col = 0
    else:
        branch_col = branch
    if abs(_wrap(first[5] - ref6)) > 0 and singular[1:].any():
        ref6 = float(first[5])
        q_all, status, _ = _branches(T, arm, ref6, branch)
        branch_col = 0
    q, status = q_all[:, branch_col, :].copy(), status[:, branch_col]
    held = []
    bad = np.flatnonzero(~_usable(status, True))
    if bad.size:
        if on_unreachable == "raise":
            i = int(bad[0])
            pose = matrix_to_pose(T[i:i + 1])[0]
            q_i, status_i = (a[0] for a in ik_branches(T[i:i + 1], arm, ref6))  # all its branches, to say why
            if np.any(_usable(status_i, True)):  # (explain_failure is for a pose no branch solves)
                raise IKError(f"IK path: sample {i} of {len(T)} cannot stay on branch {branch} "
                              f"({STATUS_NAMES[int(status[i])]}); following the path would "
                              "flip the arm to another branch", reason="branch_flip", pose=pose, index=i)
            raise explain_failure(pose, q_i, status_i, arm, index=i)
        for i in bad:
            if i == 0:
                raise IKError("IK path: the first sample has no solution to hold", reason="out_of_reach",
                              pose=matrix_to_pose(T[:1])[0], index=0)
            q[i] = q[i - 1]
            held.append(int(i))
    # continuous unwrapping, starting from the representation chosen at sample 0
    q[0] = first
    steps = _wrap(np.diff(q, axis=0))
    q[1:] = first + np.cumsum(steps, axis=0)
    if not np.all(arm.within_limits(q)):
        i = int(np.argmin(arm.within_limits(q)))
        j = int(np.argmax((q[i] < arm.q_min) | (q[i] > arm.q_max)))
        raise IKError(f"IK path: sample {i} needs joint{j + 1} = {np.degrees(q[i, j]):.1f} deg, "
                      f"outside [{np.degrees(arm.q_min[j]):.0f}, {np.degrees(arm.q_max[j]):.0f}] deg",
                      reason="joint_limits", pose=matrix_to_pose(T[i:i + 1])[0], index=i)
    absteps = np.abs(steps)
    k = int(np.argmax(absteps.max(axis=1))) if len(steps) else 0
    j = int(np.argmax(absteps[k])) if len(steps) else 0
    biggest = float(absteps[k, j]) if len(steps) else 0.0
    if biggest > max_step:
        raise IKError(f"IK path: joint{j + 1} jumps {np.degrees(biggest):.2f} deg between samples "
                      f"{k} and {k + 1} (allowed {np.degrees(max_step):.2f} deg): the path passes "
                      "near a singularity or the branch flips; sample more densely or move the path",
                      reason="branch_flip", pose=matrix_to_pose(T[k + 1:k + 2])[0], index=k + 1)
    return PathSolution(q=q, branch=branch, max_step=biggest, max_step_index=k,
                        max_step_joint=j, held=held)
