"""The calibration's fit: replays of the log on the twin, the residual, least squares and the torque-limit grid."""
from __future__ import annotations

import itertools
import math

import numpy as np

from planner import N_JOINTS, fk, run_plan

from .calibrate_profile import profile_with
from .calibrate_stats import _judge

#: A torque limit's grid, as fractions of the torque its joint needs to follow the log without one
#: (in the default task, holding the arm up takes about 60 % of the peak on joints 2 and 3).
TAU_FRACTIONS = (0.9, 0.8, 0.7, 0.6, 0.5)
#: Once a limit is found reached, the least-squares fit keeps it between these fractions of that torque.
TAU_LOWEST, TAU_HIGHEST = 0.25, 1.05
#: Forward-difference step of the Jacobian, in fit units (3 % for positive parameters, 0.15 mm for offsets).
FD_STEP = 0.03
#: The fit's residual is the suction point's position (m) every tick plus every joint angle times this
#: lever (m/rad): joint 6 turns the cup without moving it, and still needs a say; but contacts jostle the
#: wrist by milliradians, and at full weight that noise would drown the shoulder's signal.
JOINT_LEVER = 0.02


def _replay_q(args):
    """One replay in a worker: the twin's measured joints at every tick, ``(K, 6)``, and the largest servo
    output each joint asked for, ``(6,)`` (N m). Top level so it pickles."""
    profile_dict, scene, samples, physics_step = args
    from twin import TwinRobot
    from twin.profile import profile_from_dict

    robot = TwinRobot(profile=profile_from_dict(profile_dict, source="<calibration>"), scene=scene,
                      physics_step=physics_step, control_period=samples.control_period, q0=samples.q[0],
                      check_rates=False)
    qs, taus = [], []
    keys = [f"tau{j}" for j in range(1, N_JOINTS + 1)]  # the servo outputs, clipped to tau_max

    def on_tick(tick):
        qs.append(tick.feedback.q)
        taus.append([tick.feedback.extra[k] for k in keys])

    with robot:
        run_plan(samples, robot, on_tick, check_limits=False)
    return np.asarray(qs), np.abs(np.asarray(taus)).max(axis=0)


class _Fit:
    """One calibration's replays: the fitted parameters, their scaling and bounds, and the residual to the log.

    Each parameter is fitted as ``x``: ``log(value / start)`` for positive ones
    (stiffness, limits, ...), ``(value - start) / 5 mm`` for offsets, so a unit
    step means about the same to the fit for all of them.
    """

    def __init__(self, fit, base, scene, samples, physics_step, q_target, pool, bar):
        self.fit, self.base, self.scene, self.samples = fit, base, scene, samples
        self.physics_step, self.q_target, self.pool, self.bar = physics_step, q_target, pool, bar
        self.cup_target = fk(q_target)[:, :3, 3]
        self.latency_ticks = 0
        self.replays = 0
        self.lo = self.pack([p.lower for p in fit])
        self.hi = self.pack([p.upper for p in fit])

    def unpack(self, x) -> np.ndarray:
        return np.array([p.start * math.exp(v) if p.log_scale else p.start + v * 5.0 for p, v in zip(self.fit, x)])

    def pack(self, values) -> np.ndarray:
        return np.array([math.log(v / p.start) if p.log_scale else (v - p.start) / 5.0
                         for p, v in zip(self.fit, values)])

    def run(self, value_sets) -> list:
        """Replay the log once per value set (in parallel): ``[(q, servo_max), ...]``."""
        jobs = [(profile_with(self.base, self.fit, v, self.latency_ticks), self.scene, self.samples,
                 self.physics_step) for v in value_sets]
        if self.pool is not None and len(jobs) > 1:
            res = list(self.pool.map(_replay_q, jobs))
        else:
            res = [_replay_q(j) for j in jobs]
        self.replays += len(jobs)
        self.bar.update(self.replays)
        return res

    def resid(self, q) -> np.ndarray:
        """Twin minus log: the suction point (m) at every tick, then the joints times ``JOINT_LEVER``."""
        return np.concatenate([(fk(q)[:, :3, 3] - self.cup_target).ravel(),
                               JOINT_LEVER * (q - self.q_target).ravel()])

    def joints_of(self, r) -> np.ndarray:
        """The twin's joints ``(K, 6)`` back from a residual of :meth:`resid`."""
        return self.q_target + r[self.cup_target.size:].reshape(self.q_target.shape) / JOINT_LEVER

    def costs(self, value_sets) -> list:
        return [float(np.sum(self.resid(q) ** 2)) for q, _ in self.run(value_sets)]

    def lsq(self, values, active, budget, lo=None, hi=None):
        """:func:`scipy.optimize.least_squares` over the ``active`` parameters, the others held at ``values``.

        Every evaluation replays the point and its forward-difference
        neighbours in one parallel batch: the Jacobian is asked for at every
        accepted point, so computing it with the residual saves a round of
        replays per step, at the cost of the neighbours of rejected steps.
        Returns ``(values, sol)``; ``sol.jac`` is the Jacobian at the result.
        """
        from scipy.optimize import least_squares

        lo = self.lo if lo is None else lo
        hi = self.hi if hi is None else hi
        x_all = self.pack(values)
        idx = np.flatnonzero(active)
        memo = {}

        def full(x):
            xa = x_all.copy()
            xa[idx] = x
            return xa

        def evaluate(x):
            key = x.tobytes()
            if key not in memo:
                steps = np.where(x + FD_STEP <= hi[idx], FD_STEP, -FD_STEP)  # stay inside the bounds
                pts = [full(x)]
                for i, h in enumerate(steps):
                    xp = x.copy()
                    xp[i] += h
                    pts.append(full(xp))
                r = [self.resid(q) for q, _ in self.run([self.unpack(pt) for pt in pts])]
                memo.clear()
                memo[key] = (r[0], np.stack([(ri - r[0]) / h for ri, h in zip(r[1:], steps)], axis=1))
            return memo[key]

        x0 = np.clip(x_all[idx], lo[idx] + 1e-9, hi[idx] - 1e-9)
        sol = least_squares(lambda x: evaluate(x)[0], x0, jac=lambda x: evaluate(x)[1],
                            bounds=(lo[idx], hi[idx]), method="trf", x_scale="jac",
                            max_nfev=max(2, budget // (idx.size + 1)), xtol=1e-3, ftol=1e-4)
        return self.unpack(full(sol.x)), sol


def _tau_grid(F: _Fit, values, taus, top) -> list:
    """The best grid level (a fraction of ``top``, the demand) of each torque limit ``taus``, the rest at ``values``.

    Up to two limits: every combination of levels. More: one limit at a time,
    the others at their demand (where a limit is as good as none).
    """
    levels = (1.0, *TAU_FRACTIONS)
    if taus.size <= 2:
        combos = list(itertools.product(range(len(levels)), repeat=taus.size))
    else:
        combos = [(0,) * taus.size] + [tuple(k if a == b else 0 for b in range(taus.size))
                                       for a in range(taus.size) for k in range(1, len(levels))]
    trials = []
    for combo in combos:
        tr = values.copy()
        tr[taus] = [top[i] * levels[k] for i, k in zip(taus, combo)]
        trials.append(tr)
    costs = np.array(F.costs(trials))
    if taus.size <= 2:
        return [levels[k] for k in combos[int(np.argmin(costs))]]
    pick = []
    for a in range(taus.size):
        r = min((r for r, c in enumerate(combos) if c[a]), key=lambda r: costs[r])
        pick.append(levels[combos[r][a]] if costs[r] < costs[0] else 1.0)
    return pick


def _fit_values(F: _Fit, start, demand, is_tau, max_replays):
    """The fit proper: ``(fitted, std_error, identifiable, q_after, notes)`` for ``F.fit``.

    1. the smooth parameters (least squares), torque limits as given;
    2. each torque limit on a grid of fractions of the torque the log's motion
       asks of its joint (``demand``, where a limit is as good as none): a
       joint grid for up to two limits, a scan per limit beyond;
    3. least squares over everything from the best grid point, each limit
       within ``TAU_LOWEST..TAU_HIGHEST`` of its demand; a limit the fitted
       twin never runs into was not reached and is put back as it was;
    4. error bars and the identifiability tests at the result (:func:`_judge`).
    """
    fit = F.fit
    n = len(fit)
    notes = []
    smooth = ~is_tau
    taus = np.flatnonzero(is_tau)
    values = start.copy()
    reserve = 2 * n + 1  # the identifiability probes
    if smooth.any():
        share = 4 if taus.size else 1  # with limits to fit, most of the budget is for the joint fit after the grid
        budget = max(2 * (int(smooth.sum()) + 1), (max_replays - F.replays - reserve) // share)
        values, sol = F.lsq(values, smooth, budget)
    lo, hi = F.lo.copy(), F.hi.copy()
    top = np.zeros(n)
    if taus.size:
        top[taus] = [max(demand[fit[i].index], 1e-3 * fit[i].start) for i in taus]
        pick = _tau_grid(F, values, taus, top)
        # every limit goes into the joint fit from its grid point, even one the grid found at its demand:
        # at the demand the fit's difference is taken from below, where a limit the log does reach shows
        for i, level in zip(taus, pick):
            values[i] = top[i] * level
            lo[i] = math.log(TAU_LOWEST * top[i] / fit[i].start)
            hi[i] = math.log(TAU_HIGHEST * top[i] / fit[i].start)
        values, sol = F.lsq(values, np.ones(n, dtype=bool),
                            max(2 * (n + 1), max_replays - F.replays - reserve), lo, hi)
    # a limit the fitted twin never runs into was not reached: the log says nothing against the profile.
    # (The servo output is clipped to the limit, so a joint that saturated shows exactly its limit.)
    active = np.ones(n, dtype=bool)
    f_end = None
    if taus.size:
        (q_end, servo_max), = F.run([values])
        f_end = F.resid(q_end)
        for i in taus:
            asked = float(servo_max[fit[i].index])
            if asked < values[i] * (1 - 1e-6):
                active[i] = False
                values[i] = max(fit[i].start, top[i], asked)  # still out of reach: the motion is the same
                notes.append(f"{fit[i].name}: never reached in the log (the fitted twin asks its joint for at most "
                             f"{asked:.3g} N m); left at {values[i]:.3g}")
            else:
                notes.append(f"{fit[i].name}: reached (without a limit its joint would ask for up to "
                             f"{top[i]:.3g} N m)")
    x = F.pack(values)
    # a value stopped by a bound is not an estimate: the log wants something outside the range searched
    pinned = np.zeros(n, dtype=bool)
    for i in np.flatnonzero(active):
        side = "lower" if x[i] <= lo[i] + 1e-6 else "upper" if x[i] >= hi[i] - 1e-6 else None
        if side:
            pinned[i] = True
            notes.append(f"{fit[i].name}: stopped at the {side} bound of its search range ({values[i]:.4g}); the "
                         "log asks for a value beyond it, or for something the twin does not model")
    J = sol.jac.copy()  # the last fit covered every parameter
    J[:, ~active] = 0.0  # and a limit never reached carries no information
    f0 = sol.fun if f_end is None else f_end
    std, ident = _judge(F, values, J, f0, active & ~pinned, is_tau, lo, hi, notes)
    return values, std, ident, F.joints_of(f0), notes
