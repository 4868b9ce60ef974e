"""Joint-space polynomials and the straight Cartesian line.

Every trajectory has a ``duration`` and ``evaluate(t)``, which takes times of
shape ``(K,)`` (seconds from the trajectory's start, clipped to
``[0, duration]``) and returns ``(q, qd, qdd)``, each ``(K, 6)``.

- :class:`Quintic`: one quintic per joint between two states with given
  boundary velocities and accelerations (seed section 1.2.1).
- :class:`SeedThreePoint`: the seed's single quintic through start, a middle
  point at ``t1`` with a chosen middle velocity, and an end point (seed
  section 1.2.2). Its six coefficients are spent on positions and
  velocities, so the accelerations at both ends are whatever falls out: not
  zero, a jump from rest.
- :class:`ViaQuintic`: two quintics joined at the via point with continuous
  position, velocity and acceleration (and jerk), starting and ending with
  the given velocities and zero acceleration. The via point is reached
  exactly, like the seed's form, but without the acceleration jumps.
- :class:`CartesianLine`: the straight slot A => B sampled densely through
  IK with branch continuity, timed by a time law along the line.
"""
from __future__ import annotations

import numpy as np

from .arm import DEFAULT_ARM, N_JOINTS, ArmModel
from .errors import InputError, PlanError
from .ik import solve_path
from .kinematics import as_transforms, jacobian

# _FACT[order, k] = k! / (k - order)!: the factor of d^order/dt^order t^k
_FACT = np.array([[np.prod(np.arange(k - order + 1, k + 1)) if k >= order else 0.0
                   for k in range(6)] for order in range(6)], dtype=float)


_FACT_ROWS = _FACT.tolist()


def _row(t: float, order: int) -> np.ndarray:
    """Row of the monomial basis ``[1, t, ..., t^5]`` differentiated ``order`` times at ``t``."""
    t, fact = float(t), _FACT_ROWS[order]
    return np.array([fact[k] * t ** (k - order) if k >= order else 0.0 for k in range(6)])


def _poly_eval(coeffs: np.ndarray, t: np.ndarray):
    """Evaluate ``coeffs`` ``(6, J)`` (ascending powers) at ``t`` ``(K,)`` -> three ``(K, J)``."""
    V = np.vander(t, 6, increasing=True)  # [1, t, ..., t^5]: three small matrix products, not 15 passes
    return V @ coeffs, V[:, :5] @ (_FACT[1, 1:, None] * coeffs[1:]), V[:, :4] @ (_FACT[2, 2:, None] * coeffs[2:])


def _joint_vec(name: str, v, default=0.0) -> np.ndarray:
    if v is None:
        v = default
    arr = np.broadcast_to(np.asarray(v, dtype=float), (N_JOINTS,)).copy()
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected 6 finite values, got {arr.tolist()}")
    return arr


def _duration(name: str, T) -> float:
    T = float(T)
    if not (np.isfinite(T) and T > 0):
        raise InputError(f"{name}: duration must be a positive number of seconds, got {T}")
    return T


def _times(t, T: float) -> np.ndarray:
    return np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, T)


class Quintic:
    """Per-joint quintic from ``q0`` to ``q1`` over ``duration`` seconds.

    ``v0, v1`` (rad/s) and ``a0, a1`` (rad/s^2) are the boundary velocities and
    accelerations, scalars or ``(6,)``; rest-to-rest by default.
    """

    kind = "quintic"

    def __init__(self, q0, q1, duration, v0=0.0, v1=0.0, a0=0.0, a1=0.0):
        self.duration = T = _duration("Quintic", duration)
        self.q0, self.q1 = _joint_vec("Quintic(q0)", q0), _joint_vec("Quintic(q1)", q1)
        A = np.array([_row(0, 0), _row(T, 0), _row(0, 1), _row(T, 1), _row(0, 2), _row(T, 2)])
        b = np.stack([self.q0, self.q1, _joint_vec("v0", v0), _joint_vec("v1", v1),
                      _joint_vec("a0", a0), _joint_vec("a1", a1)])
        self.coeffs = np.linalg.solve(A, b)  # (6 coefficients, 6 joints)

    def evaluate(self, t):
        return _poly_eval(self.coeffs, _times(t, self.duration))


class SeedThreePoint:
    """The seed's three-point quintic: one polynomial per joint with

    ``q(0) = q0, q(t1) = qm, q(T) = q1, qd(0) = v0, qd(t1) = vm, qd(T) = v1``.

    Kept for fidelity with the seed; its end accelerations are not zero.
    """

    kind = "seed3"

    def __init__(self, q0, qm, q1, t1, duration, vm=0.0, v0=0.0, v1=0.0):
        self.duration = T = _duration("SeedThreePoint", duration)
        if not 0 < t1 < T:
            raise InputError(f"SeedThreePoint(t1): via time must lie inside (0, {T}) s, got {t1}")
        self.t1 = float(t1)
        self.q0, self.qm, self.q1 = (_joint_vec("q0", q0), _joint_vec("qm", qm), _joint_vec("q1", q1))
        A = np.array([_row(0, 0), _row(t1, 0), _row(T, 0), _row(0, 1), _row(t1, 1), _row(T, 1)])
        b = np.stack([self.q0, self.qm, self.q1, _joint_vec("v0", v0), _joint_vec("vm", vm),
                      _joint_vec("v1", v1)])
        self.coeffs = np.linalg.solve(A, b)

    def evaluate(self, t):
        return _poly_eval(self.coeffs, _times(t, self.duration))


class ViaQuintic:
    """Two quintics joined at a via point ``qm`` at time ``t1``.

    Boundary velocities ``v0``/``v1`` at the ends, zero boundary acceleration.
    At the via point position is matched by both pieces; velocity and
    acceleration are continuous. With ``vm=None`` jerk and snap are continuous
    too and the via velocity falls out of the fit; with a given ``vm`` the
    via velocity is imposed and jerk is continuous.
    """

    kind = "via"

    def __init__(self, q0, qm, q1, t1, duration, v0=0.0, v1=0.0, vm=None):
        self.duration = T = _duration("ViaQuintic", duration)
        if not 0 < t1 < T:
            raise InputError(f"ViaQuintic(t1): via time must lie inside (0, {T}) s, got {t1}")
        self.t1 = t1 = float(t1)
        t2 = T - t1
        self.q0, self.qm, self.q1 = (_joint_vec("q0", q0), _joint_vec("qm", qm), _joint_vec("q1", q1))
        z = np.zeros(6)
        rows, rhs = [], []

        def add(r1, r2, value):
            rows.append(np.concatenate([r1, r2]))
            rhs.append(value)

        zero = np.zeros(N_JOINTS)
        add(_row(0, 0), z, self.q0)
        add(_row(0, 1), z, _joint_vec("v0", v0))
        add(_row(0, 2), z, zero)
        add(z, _row(t2, 0), self.q1)
        add(z, _row(t2, 1), _joint_vec("v1", v1))
        add(z, _row(t2, 2), zero)
        add(_row(t1, 0), z, self.qm)
        add(z, _row(0, 0), self.qm)
        if vm is None:
            for order in (1, 2, 3, 4):
                add(_row(t1, order), -_row(0, order), zero)
        else:
            vmv = _joint_vec("vm", vm)
            add(_row(t1, 1), z, vmv)
            add(z, _row(0, 1), vmv)
            for order in (2, 3):
                add(_row(t1, order), -_row(0, order), zero)
        sol = np.linalg.solve(np.array(rows), np.stack(rhs))
        self.coeffs1, self.coeffs2 = sol[:6], sol[6:]

    def evaluate(self, t):
        t = _times(t, self.duration)
        first = t < self.t1
        out = [np.empty((t.size, N_JOINTS)) for _ in range(3)]
        for mask, coeffs, t0 in ((first, self.coeffs1, 0.0), (~first, self.coeffs2, self.t1)):
            if mask.any():
                for o, v in zip(out, _poly_eval(coeffs, t[mask] - t0)):
                    o[mask] = v
        return tuple(out)


class Dwell:
    """Hold ``q`` for ``duration`` seconds (grip and release waits)."""

    kind = "dwell"

    def __init__(self, q, duration):
        self.duration = _duration("Dwell", duration)
        self.q = _joint_vec("Dwell(q)", q)

    def evaluate(self, t):
        n = _times(t, self.duration).size
        return np.tile(self.q, (n, 1)), np.zeros((n, N_JOINTS)), np.zeros((n, N_JOINTS))


TIME_LAWS = ("constant", "rest")


class CartesianLine:
    """Straight line of the suction point, orientation held, through IK.

    ``start``/``end``: poses ``[x, y, z, rx, ry, rz]`` or ``(4, 4)``; the
    orientation of ``start`` is held along the whole line (``end`` must have
    the same one). ``q_prev`` picks the IK branch at the start; the branch is
    then followed by continuity (:func:`planner.ik.solve_path`).

    ``n_samples`` poses (the seed used 1000) are solved; times come from the
    time law ``s(t)`` in ``[0, 1]``:

    - ``"constant"``: ``s = t / T``, constant Cartesian speed, so the line is
      entered and left at speed (the seed's fix 3.1);
    - ``"rest"``: quintic ``s(t)``, the line starts and ends at rest (the
      seed's original rest-to-rest behaviour).

    Joint values between samples are interpolated linearly in ``s``.
    ``max_step`` reports the largest joint change between samples (rad).
    """

    kind = "line"

    def __init__(self, start, end, duration, q_prev, arm: ArmModel = DEFAULT_ARM, *,
                 n_samples: int = 1000, time_law: str = "constant",
                 max_joint_step: float = np.radians(5.0), on_unreachable: str = "raise"):
        self.duration = _duration("CartesianLine", duration)
        if time_law not in TIME_LAWS:
            raise InputError(f"CartesianLine(time_law): expected one of {TIME_LAWS}, got {time_law!r}")
        if int(n_samples) < 2:
            raise InputError(f"CartesianLine(n_samples): need at least 2 samples, got {n_samples}")
        self.time_law = time_law
        self.arm = arm
        self.n_samples = n = int(n_samples)
        T0, _ = as_transforms(start, "CartesianLine(start)")
        T1, _ = as_transforms(end, "CartesianLine(end)")
        T0, T1 = T0[0], T1[0]
        if not np.all(np.abs(T0[:3, :3] - T1[:3, :3]) <= 1e-9 + 1e-5 * np.abs(T1[:3, :3])):  # np.allclose's test
            raise InputError("CartesianLine: start and end orientations differ; a line holds the orientation")
        self.p0, self.p1 = T0[:3, 3].copy(), T1[:3, 3].copy()
        self.length = float(np.linalg.norm(self.p1 - self.p0))
        self.s = np.linspace(0.0, 1.0, n)
        poses = np.repeat(T0[None], n, axis=0)
        poses[:, :3, 3] = self.p0 + np.outer(self.s, self.p1 - self.p0)
        self.path = solve_path(poses, q_prev, arm, max_step=max_joint_step, on_unreachable=on_unreachable)
        self.q_samples = self.path.q
        self.max_step = self.path.max_step
        h = 1.0 / (n - 1)  # the s grid is uniform: np.gradient's uniform formula is 4x cheaper than its general one
        self._dq_ds = np.gradient(self.q_samples, h, axis=0, edge_order=2)
        self._d2q_ds2 = np.gradient(self._dq_ds, h, axis=0, edge_order=2)

    def time_law_eval(self, t):
        """``s, sdot, sddot`` at times ``t`` ``(K,)``."""
        T = self.duration
        tau = _times(t, T) / T
        if self.time_law == "constant":
            return tau, np.full_like(tau, 1.0 / T), np.zeros_like(tau)
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        sd = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
        sdd = (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2
        return s, sd, sdd

    def sample_times(self) -> np.ndarray:
        """Times at which each IK sample is passed, ``(n_samples,)``."""
        if self.time_law == "constant":
            return self.s * self.duration
        # invert the monotonic quintic time law on a fine grid
        grid = np.linspace(0.0, self.duration, 20 * self.n_samples)
        return np.interp(self.s, self.time_law_eval(grid)[0], grid)

    def evaluate(self, t):
        s, sd, sdd = self.time_law_eval(t)
        idx = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, self.n_samples - 2)
        w = ((s - self.s[idx]) / (self.s[idx + 1] - self.s[idx]))[:, None]
        q = self.q_samples[idx] * (1 - w) + self.q_samples[idx + 1] * w
        dq = self._dq_ds[idx] * (1 - w) + self._dq_ds[idx + 1] * w
        d2q = self._d2q_ds2[idx] * (1 - w) + self._d2q_ds2[idx + 1] * w
        return q, dq * sd[:, None], d2q * (sd**2)[:, None] + dq * sdd[:, None]

    def boundary_velocity(self, end: str = "start", method: str = "jacobian") -> np.ndarray:
        """Joint velocity ``(6,)`` at the line's ``"start"`` (A) or ``"end"`` (B).

        ``"difference"``: the seed's estimate, the first (last) two samples
        differenced over the time between them. ``"jacobian"``: exact, the
        line's Cartesian velocity mapped through the inverse Jacobian (the
        angular velocity is zero since the orientation is held).
        """
        if end not in ("start", "end"):
            raise InputError(f"boundary_velocity(end): expected 'start' or 'end', got {end!r}")
        if method == "difference":
            ts = self.sample_times()
            if end == "start":
                return (self.q_samples[1] - self.q_samples[0]) / (ts[1] - ts[0])
            return (self.q_samples[-1] - self.q_samples[-2]) / (ts[-1] - ts[-2])
        if method != "jacobian":
            raise InputError(f"boundary_velocity(method): expected 'difference' or 'jacobian', got {method!r}")
        t = 0.0 if end == "start" else self.duration
        sd = self.time_law_eval(np.array([t]))[1][0]
        q = self.q_samples[0] if end == "start" else self.q_samples[-1]
        twist = np.concatenate([(self.p1 - self.p0) * sd, np.zeros(3)])
        J = jacobian(q, self.arm)
        if abs(np.linalg.det(J)) < 1e-12:
            raise PlanError(f"boundary_velocity: the Jacobian at the line's {end} is singular")
        return np.linalg.solve(J, twist)
