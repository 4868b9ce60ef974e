"""The calibration's fit: replays of the log on the twin, the residual, least squares and the torque-limit grid."""
from __future__ import annotations

import itertools
import math
import time
from types import SimpleNamespace

import numpy as np

from planner import N_JOINTS, fk, run_plan

from .calibrate_profile import profile_with, scene_with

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
    """One replay in a worker: the twin's measured joints at every tick, ``(K, 6)``, and per joint ``(2, 6)``
    the largest servo output (N m) and the share of ticks its servo saturated (its duty, or its torque in
    ``pd_clip``, clipped). Top level so it pickles."""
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

    sats, skeys = [], [f"sat{j}" for j in range(1, N_JOINTS + 1)]

    def on_tick_sat(tick):
        on_tick(tick)
        sats.append([tick.feedback.extra[k] for k in skeys])

    with robot:
        run_plan(samples, robot, on_tick_sat, check_limits=False)
    return np.asarray(qs), np.stack([np.abs(np.asarray(taus)).max(axis=0), np.asarray(sats).mean(axis=0)])


def lift_limits(start: dict, lifted: dict, params) -> dict:
    """``lifted`` (a profile dict whose torque-limit parameters were raised from ``start``'s) with every
    other property of those servos kept as in ``start``: the motion a joint asks for with no limit.

    In the motor model ``tau_max`` is also the motor's torque per unit of duty
    and its back-EMF slope (``tau_max / no_load_speed``): raised alone, it
    would stiffen the servo (where ``tau_ref`` is set) and brake every move.
    ``tau_ref`` and ``no_load_speed`` are scaled with it, so only the clip
    moves (in ``pd_clip`` they do nothing).
    """
    out = {**lifted, "servo": dict(lifted["servo"])}
    sv0, sv = start["servo"], out["servo"]
    ref = list(sv0.get("tau_ref") or sv0["tau_max"])
    nls = sv0.get("no_load_speed")
    nls = None if nls is None else list(nls) if isinstance(nls, (list, tuple)) else [nls] * N_JOINTS
    for p in params:
        if p.key != "tau_max":
            continue
        j = p.index
        factor = sv["tau_max"][j] / sv0["tau_max"][j]
        ref[j] *= factor
        if nls is not None:
            nls[j] *= factor
    sv["tau_ref"] = ref
    if nls is not None:
        sv["no_load_speed"] = nls
    return out


#: How many of the last replays :meth:`_Fit.run` keeps, so that a value set asked for again is not replayed.
RECENT = 16
#: Two value sets equal to this many significant digits are the same replay.
SAME_DIGITS = 12


class BudgetSpent(Exception):
    """The calibration's budget cannot pay for the next batch of replays: ``reason`` is "replays" or "time".
    Raised by :meth:`_Fit.run` before anything runs; every stage catches it and keeps what it has."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class _Fit:
    """One calibration's replays: the fitted parameters, their scaling and bounds, and the residual to the log.

    The budget is the whole job's: ``max_replays`` replays and ``deadline``
    (a :func:`time.monotonic` time, or None). A batch that would go past
    either (its time estimated from the batches so far) is not started:
    :class:`BudgetSpent` is raised instead.

    Each parameter is fitted as ``x``: ``log(value / start)`` for positive ones
    (stiffness, limits, ...), ``(value - start) / 5 mm`` for offsets, so a unit
    step means about the same to the fit for all of them.
    """

    def __init__(self, fit, base, scene, samples, physics_step, q_target, pool, bar, *, max_replays: int,
                 deadline: float | None = None, workers: int = 1):
        self.fit, self.base, self.scene, self.samples = fit, base, scene, samples
        self.physics_step, self.q_target, self.pool, self.bar = physics_step, q_target, pool, bar
        self.max_replays, self.deadline, self.workers = max_replays, deadline, max(1, workers)
        self.cup_target = fk(q_target)[:, :3, 3]
        self.fit_only(None)
        self.latency_ticks = 0
        self.replays = 0
        self.round_times = []  # wall time of one round of parallel replays, per batch so far
        #: replays kept back for a later stage (the verdict, the probes): the stages before it cannot spend them
        self.reserve = 0
        self.lo = self.pack([p.lower for p in fit])
        self.hi = self.pack([p.upper for p in fit])
        self._recent: dict = {}  # the last replays, by what they replayed: a replay is deterministic

    def unpack(self, x) -> np.ndarray:
        return np.array([p.start * math.exp(v) if p.log_scale else p.start + v * 5.0 for p, v in zip(self.fit, x)])

    def pack(self, values) -> np.ndarray:
        return np.array([math.log(v / p.start) if p.log_scale else (v - p.start) / 5.0
                         for p, v in zip(self.fit, values)])

    def affordable(self, n: int) -> bool:
        """Whether the budget can pay for a batch of ``n`` replays now, and still for the ``reserve`` kept
        back for a later stage: in replays, and in time (at the pace of the last batches)."""
        if self.replays + n > self.max_replays - self.reserve:
            return False
        if self.deadline is not None and self.round_times:
            workers = self.workers if self.pool is not None else 1
            rounds = math.ceil(n / workers) + math.ceil(self.reserve / workers)
            return time.monotonic() + rounds * max(self.round_times[-3:]) <= self.deadline
        return self.deadline is None or time.monotonic() < self.deadline

    def run(self, value_sets, params=None, unclipped=()) -> list:
        """Replay the log once per value set (in parallel): ``[(q, peaks), ...]`` (see :func:`_replay_q`);
        :class:`BudgetSpent` if the budget cannot pay for them. ``params``: what the values are of (the fitted
        ones by default). ``unclipped``: the positions of value sets whose torque limits are lifted and
        nothing else changed (:func:`lift_limits`).

        A value set replayed in one of the last :data:`RECENT` replays is not replayed again (a replay is
        deterministic): the stage after a least-squares fit asks again for the point the fit ended on, and the
        fit's first point is the grid stage's best, back from its log scale (equal to :data:`SAME_DIGITS`
        significant digits: a difference in the last bit is no other arm)."""
        params = self.fit if params is None else params
        keys = [(tuple(float(f"{x:.{SAME_DIGITS}g}") for x in v), tuple(p.name for p in params), self.latency_ticks,
                 k in unclipped) for k, v in enumerate(value_sets)]
        got = {key: self._recent[key] for key in keys if key in self._recent}
        todo, seen = [], set(got)
        for k, key in enumerate(keys):  # each value set not replayed lately, once
            if key not in seen:
                seen.add(key)
                todo.append(k)
        if todo and not self.affordable(len(todo)):
            over = self.replays + len(todo) > self.max_replays - self.reserve
            raise BudgetSpent("replays" if over else "time")
        if todo:
            t0 = time.monotonic()
            jobs = [(profile_with(self.base, params, value_sets[k], self.latency_ticks),
                     scene_with(self.scene, params, value_sets[k]), self.samples, self.physics_step) for k in todo]
            start = profile_with(self.base, [], [])
            for n, k in enumerate(todo):
                if k in unclipped:
                    jobs[n] = (lift_limits(start, jobs[n][0], params), *jobs[n][1:])
            if self.pool is not None and len(jobs) > 1:
                res = list(self.pool.map(_replay_q, jobs))
            else:
                res = [_replay_q(j) for j in jobs]
            self.replays += len(jobs)
            self.round_times.append((time.monotonic() - t0) / math.ceil(len(jobs) / (self.workers if self.pool else 1)))
            self.bar.update(self.replays)
            for k, r in zip(todo, res):
                got[keys[k]] = self._recent[keys[k]] = r
            while len(self._recent) > RECENT:
                self._recent.pop(next(iter(self._recent)))
        return [got[key] for key in keys]

    def fit_only(self, mask) -> None:
        """Fit on the ticks where ``mask`` is True (None: every tick); the others are held out of the residual."""
        self.mask = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self.cup_fit, self.q_fit = self.cup_target[self.mask], self.q_target[self.mask]

    def resid(self, q) -> np.ndarray:
        """Twin minus log on the fitted ticks (every tick unless :meth:`fit_only` says otherwise): the suction
        point (m), then the joints times ``JOINT_LEVER``."""
        q = q[self.mask]
        return np.concatenate([(fk(q)[:, :3, 3] - self.cup_fit).ravel(), JOINT_LEVER * (q - self.q_fit).ravel()])

    def joints_of(self, r) -> np.ndarray:
        """The twin's joints on the fitted ticks, ``(K_fit, 6)``, back from a residual of :meth:`resid`."""
        return self.q_fit + r[self.cup_fit.size:].reshape(self.q_fit.shape) / JOINT_LEVER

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
        best = {}  # the best point evaluated so far, kept when the budget runs out in the middle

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
                if not best or r[0] @ r[0] < best["cost"]:
                    best.update(cost=float(r[0] @ r[0]), x=x.copy(), fun=r[0], jac=memo[key][1])
            return memo[key]

        x0 = np.clip(x_all[idx], lo[idx] + 1e-9, hi[idx] - 1e-9)
        try:
            sol = least_squares(lambda x: evaluate(x)[0], x0, jac=lambda x: evaluate(x)[1],
                                bounds=(lo[idx], hi[idx]), method="trf", x_scale="jac",
                                max_nfev=max(2, budget // (idx.size + 1)), xtol=1e-3, ftol=1e-4)
        except BudgetSpent:
            if not best:
                raise
            sol = SimpleNamespace(x=best["x"], fun=best["fun"], jac=best["jac"])
        return self.unpack(full(sol.x)), sol


def _tau_grid(F: _Fit, values, taus, top) -> list:
    """The best grid point of the torque limits ``taus`` (the rest at ``values``): each limit's value.

    The levels are fractions of ``top`` (the demand), and the limits as
    ``values`` has them (the profile's) are a grid point too: in the motor
    model a limit above the demand still sets the motor's back-EMF, so the
    demand is no "as good as none". Up to two limits: every combination of
    levels. More: one limit at a time, the others as ``values`` has them.
    """
    levels = (1.0, *TAU_FRACTIONS)
    here = tuple(float(values[i]) for i in taus)
    if taus.size <= 2:
        grid = [tuple(top[i] * levels[k] for i, k in zip(taus, combo))
                for combo in itertools.product(range(len(levels)), repeat=taus.size)]
    else:
        grid = [tuple(top[i] * lv if a == b else here[b] for b, i in enumerate(taus))
                for a in range(taus.size) for lv in levels]
    points = [here] + grid
    trials = []
    for pt in points:
        tr = values.copy()
        tr[taus] = pt
        trials.append(tr)
    costs = np.array(F.costs(trials))
    if taus.size <= 2:
        return list(points[int(np.argmin(costs))])
    pick = []
    for a in range(taus.size):
        r = min((r for r, pt in enumerate(points) if r and pt[a] != here[a]), key=lambda r: costs[r])
        pick.append(points[r][a] if costs[r] < costs[0] else here[a])
    return pick


def _fit_values(F: _Fit, start, f_start, demand, is_tau, settled=None) -> SimpleNamespace:
    """The local fit from ``start`` (the grid stage's best): what :func:`_judge` needs, as a namespace
    ``values, J, f0, active, pinned, lo, hi, reasons, notes``.

    1. the smooth parameters (least squares), torque limits as given;
    2. each torque limit on a grid of fractions of the torque the log's motion
       asks of its joint (``demand``, where a limit is as good as none): a
       joint grid for up to two limits, a scan per limit beyond;
    3. least squares over everything from the best grid point, each limit
       within ``TAU_LOWEST..TAU_HIGHEST`` of its demand; a limit the fitted
       twin never runs into was not reached and is put back as it was.

    ``f_start``: the residual at ``start``. ``F.reserve`` replays are left
    for what follows (the verdict, the probes). A stage the budget cannot
    pay for keeps the best point so far. ``settled`` (the grid stage's, see
    :func:`.calibrate_search.basin_search`): when step 1 fits the log down to
    its noise and no torque limit binds there (one replay says), steps 2 and 3
    are skipped: the limits are not reached, which is all the log can say of
    them, and the grid of step 2 costs dozens of replays (37 for two limits).
    """
    fit = F.fit
    n = len(fit)
    out = SimpleNamespace(values=start.copy(), J=None, f0=None, active=np.ones(n, dtype=bool),
                          pinned=np.zeros(n, dtype=bool), lo=F.lo.copy(), hi=F.hi.copy(), reasons=[""] * n,
                          notes=[])
    smooth = ~is_tau
    taus = np.flatnonzero(is_tau)
    left = lambda: F.max_replays - F.replays - F.reserve  # noqa: E731
    try:
        if smooth.any():
            share = 4 if taus.size else 1  # with limits to fit, most of the budget is for the joint fit
            out.values, sol = F.lsq(out.values, smooth, max(2 * (int(smooth.sum()) + 1), left() // share))
            out.J, out.f0 = _full_jac(sol.jac, smooth), sol.fun
        if taus.size:
            _fit_limits(F, out, demand, taus, left, settled)
    except BudgetSpent as spent:
        out.notes.append(f"the local fit stopped early: the {spent.reason} budget was spent")
        for i in taus:  # a limit whose stage did not finish was never checked against the log: no value is
            if not out.reasons[i]:  # reported, and it keeps the value the fit's last replay had (the written
                out.active[i] = False  # profile is the one whose errors the report gives)
                out.reasons[i] = "not checked: the budget ran out before the torque-limit stage finished"
                if out.J is not None:
                    out.J[:, i] = 0.0
    if out.f0 is None:  # nothing could be afforded past the start
        out.values, out.f0, out.J = start.copy(), f_start, np.zeros((f_start.size, n))
    elif worse(out.f0, f_start, n):  # a fit is never worse than where it began (by more than the log can tell)
        out.notes.append("the local fit ended worse than where it started (the grid stage's best): that start "
                         "is kept, and nothing is marked identifiable")
        out.values, out.f0, out.J = start.copy(), f_start, np.zeros((f_start.size, n))
        out.active[:] = False
        out.reasons = ["the fit found nothing better than its start"] * n
    x = F.pack(out.values)
    # a value stopped by a bound is not an estimate: the log wants something outside the range searched
    for i in np.flatnonzero(out.active):
        side = "lower" if x[i] <= out.lo[i] + 1e-6 else "upper" if x[i] >= out.hi[i] - 1e-6 else None
        if side:
            out.pinned[i] = True
            out.reasons[i] = f"stopped at the {side} bound of its search range"
            out.notes.append(f"{fit[i].name}: stopped at the {side} bound of its search range "
                             f"({out.values[i]:.4g}); the log asks for a value beyond it, or for something the "
                             "twin does not model")
    return out


def worse(f_new, f_old, n: int) -> bool:
    """Whether the residual ``f_new`` fits the log worse than ``f_old`` by more than the log can tell: its cost
    higher by over :data:`.calibrate_stats.PROBE_SIGNIFICANCE` times the residual variance, the bar the
    identifiability probes hold a change of the cost to (``n``: the fitted parameters)."""
    from .calibrate_stats import PROBE_SIGNIFICANCE

    c_new, c_old = float(f_new @ f_new), float(f_old @ f_old)
    return c_new - c_old > PROBE_SIGNIFICANCE * max(c_old / max(1, f_old.size - n), 1e-300)


def _full_jac(J, active) -> np.ndarray:
    """A Jacobian over the ``active`` parameters widened to all of them (zero columns for the others)."""
    full = np.zeros((J.shape[0], active.size))
    full[:, active] = J
    return full


def _fit_limits(F: _Fit, out: SimpleNamespace, demand, taus, left, settled=None) -> None:
    """Steps 2 and 3 of :func:`_fit_values` (skipped where ``settled`` says step 1 fits the log down to its
    noise and no limit binds), and which limits the fitted twin reaches, into ``out``."""
    fit = F.fit
    n = len(fit)
    top = np.zeros(n)
    top[taus] = [max(demand[fit[i].index], 1e-3 * fit[i].start) for i in taus]
    why = settled(out.f0) if settled is not None and out.f0 is not None else None
    if why:
        (q_end, servo), = F.run([out.values])
        if not any(servo[1][fit[i].index] for i in taus):
            out.notes.append(f"the torque-limit grid and the joint fit were skipped: the fit of the other "
                             f"parameters {why}, and no limit binds there")
            _limits_reached(F, out, taus, top, q_end, servo)
            return
    pick = _tau_grid(F, out.values, taus, top)
    # every limit goes into the joint fit from its grid point, even one the grid found at its demand: at
    # the demand the fit's difference is taken from below, where a limit the log does reach shows. The
    # range reaches from a fraction of the demand to just past it, or up to the grid point where that is the
    # profile's own value (a limit above the demand that still sets the back-EMF, or one the log never nears)
    for i, v in zip(taus, pick):
        out.values[i] = v
        out.lo[i] = math.log(min(TAU_LOWEST * top[i], v) / fit[i].start)
        out.hi[i] = math.log(max(TAU_HIGHEST * top[i], v) / fit[i].start)
    out.values, sol = F.lsq(out.values, np.ones(n, dtype=bool), max(2 * (n + 1), left()), out.lo, out.hi)
    out.J, out.f0 = sol.jac.copy(), sol.fun
    (q_end, servo), = F.run([out.values])
    _limits_reached(F, out, taus, top, q_end, servo)


def _limits_reached(F: _Fit, out: SimpleNamespace, taus, top, q_end, servo) -> None:
    """Which limits the fitted twin (its replay ``q_end``, ``servo``: the most each joint asked for, and
    whether it saturated) reaches; those it never reaches go out of reach where that leaves the motion."""
    fit = F.fit
    n = len(fit)
    servo_max, saturated = servo
    # a limit the fitted twin never runs into was not reached: the log says nothing against the profile.
    # (The servo output is clipped to the limit, so a joint that saturated shows exactly its limit.)
    out.f0 = F.resid(q_end)
    moved = False
    fitted = out.values.copy()
    for i in taus:
        asked = float(servo_max[fit[i].index])
        if saturated[fit[i].index] == 0:
            out.active[i] = False
            back = max(fit[i].start, top[i], asked)  # still out of reach of the clip
            moved |= back != out.values[i]
            out.values[i] = back
            out.reasons[i] = f"not reached: at least {asked:.3g} N m"
            out.notes.append(f"{fit[i].name}: never reached in the log (the fitted twin asks its joint for at "
                             f"most {asked:.3g} N m); the limit is at least that, no value is reported")
        else:
            out.notes.append(f"{fit[i].name}: reached (without a limit its joint would ask for up to "
                             f"{top[i]:.3g} N m)")
    out.J[:, ~out.active] = 0.0  # a limit never reached carries no information
    if moved:  # the motor's back-EMF follows its limit: the motion as the profile will be written
        try:
            (q_end, _), = F.run([out.values])
        except BudgetSpent as spent:  # the fit's own values and residual stand, the limit where it put it
            why = f"the {spent.reason} budget was spent before the raised limit could be replayed"
        else:
            f_back = F.resid(q_end)
            if not worse(f_back, out.f0, n):
                out.f0 = f_back
                return
            # raising the limit out of reach changed the motion the log shows: in the motor model the limit is
            # also the motor's torque per unit of duty and its back-EMF slope, so it stays where the fit put
            # it (its clip still unreached, and still no value reported)
            why = "it changes the motion the log shows (the motor model's back-EMF and torque per duty follow the limit)"
        for i in taus:
            if not out.active[i] and out.values[i] != fitted[i]:
                out.notes.append(f"{fit[i].name}: left at the fitted {fitted[i]:.4g} N m, not raised out of "
                                 f"reach to {out.values[i]:.4g} N m: {why}")
                out.values[i] = fitted[i]
