"""The calibration's statistics: error bars from the Jacobian, and which parameters the log pins down."""
from __future__ import annotations

import itertools

import numpy as np

from .calibrate_params import Param

#: Identifiability probe: each fitted parameter is moved by this much (x exp(0.2) = 22 % for positive
#: ones, 1 mm for offsets); the cost must rise by PROBE_SIGNIFICANCE times the residual variance
#: (a 10-sigma change if the residuals were independent; they are not, neighbouring ticks share errors).
PROBE_STEP = 0.2
PROBE_SIGNIFICANCE = 100.0
#: Two parameters whose estimates correlate beyond this are flagged: the log pins only their combination.
CONFOUNDED = 0.98


def error_bars(J, cost: float, dof: int):
    """``(std, corr, live)`` of least-squares estimates from the Jacobian ``J`` (residuals x parameters).

    The covariance is ``(J^T J)^-1 * cost / dof``. A column the log never
    moves (``live`` False: under 1e-3 of the largest) has no information at
    all: it is left out instead of making ``J^T J`` singular, and gets an
    infinite error bar and no correlation (0).
    """
    n = J.shape[1]
    col = np.linalg.norm(J, axis=0)
    live = col > 1e-3 * col.max() if n and col.max() > 0 else np.zeros(n, dtype=bool)
    std = np.full(n, np.inf)
    corr = np.zeros((n, n))
    if live.any():
        Jl = J[:, live]
        cov = np.linalg.pinv(Jl.T @ Jl) * (cost / dof)
        d = np.sqrt(np.clip(np.diag(cov), 0, None))
        std[live] = d
        dd = np.maximum(d, 1e-300)
        corr[np.ix_(live, live)] = cov / np.outer(dd, dd)
    return std, corr, live


def _identifiable(p: Param, std: float, value: float) -> bool:
    """Whether ``p``'s standard error is small enough (infinite for a column the log never moves).

    Positive (log-scaled) parameters need a standard error under half their
    value; offsets (mm) under half their value or 0.5 mm, whichever is larger.
    """
    allowed = 0.5 * abs(value) if p.log_scale else max(0.5 * abs(value), 0.5)
    return bool(std < allowed)


def _judge(F, values, J, f0, candidates, is_tau, lo, hi, notes, reasons, *, at_floor: bool = False) -> tuple:
    """``(std_error, identifiable)`` at the fit's result (the tests: :mod:`scenarios.logs.calibrate`'s docstring).

    ``F``: the calibration's replays (a :class:`.calibrate_fit._Fit`);
    ``J`` and ``f0``: the Jacobian and residual there; ``candidates``: the
    parameters that can be identifiable at all (not a limit never reached,
    not stopped by a bound); ``at_floor``: the fit is at the log's noise floor (no point can fit the log
    better than the noise lets it tell, so a probe that fits it a little better is not another minimum);
    notes on confounded pairs go to ``notes``, why
    each parameter is or is not identifiable to ``reasons`` (filled where
    empty). Probes the budget cannot pay for leave their parameters not
    identifiable ("not probed").
    """
    from .calibrate_fit import BudgetSpent

    fit = F.fit
    n = len(fit)
    x = F.pack(values)
    c0 = float(f0 @ f0)
    dof = max(1, f0.size - n)
    std_x, corr, live = error_bars(J, c0, dof)
    confounded = np.zeros(n, dtype=bool)
    # servo damping and viscous friction of one joint enter the twin as one term, -(kd + viscous) qd,
    # except while the servo saturates: a log pins down their sum, never how it splits
    for (i, p), (k, q) in itertools.combinations(enumerate(fit), 2):
        if {p.key, q.key} == {"kd", "viscous"} and p.index == q.index:
            confounded[[i, k]] = True
            notes.append(f"{p.name} and {q.name} act on joint {p.index + 1} as one damping term (their sum, "
                         f"{values[i] + values[k]:.4g} N m s/rad, is what the log shows): fit one of them")
    # any two the log moves the same way are pinned down only as a combination, however small their
    # error bars look
    for i, k in itertools.combinations(range(n), 2):
        if abs(corr[i, k]) > CONFOUNDED and not (confounded[i] and confounded[k]):
            confounded[[i, k]] = True
            notes.append(f"{fit[i].name} and {fit[k].name} are confounded in this log (correlation "
                         f"{corr[i, k]:+.3f}): it pins down a combination of the two; fit one of them")
    std = np.array([abs(v) * sx if p.log_scale else 5.0 * sx for p, v, sx in zip(fit, values, std_x)])
    # a linearised error bar can look small on a response that goes flat past the difference step (a
    # limit barely reached): probe each parameter well away from the fit, on both sides, and call it pinned
    # down only if the cost rises well above the noise. A smooth parameter may show on one side only (an
    # offset the hold force caps); a torque limit must show from above, since below the demand any limit
    # makes things worse and above what the log needed nothing changes. Away from the noise floor, a probe
    # that fits the log better than the fit by as much shows the fit ended in a local minimum (a torque
    # limit's cost is not convex: one joint's limit too high, another's too low, can sag the cup alike):
    # nothing is pinned down there
    probes, owner, side = [], [], []
    for i in np.flatnonzero(candidates & live):
        for sgn in (-1, 1):
            xp = x.copy()
            xp[i] = x[i] + sgn * PROBE_STEP if is_tau[i] else np.clip(x[i] + sgn * PROBE_STEP, lo[i], hi[i])
            if xp[i] != x[i]:
                probes.append(F.unpack(xp))
                owner.append(i)
                side.append(sgn)
    sigma2 = max(c0 / dof, 1e-300)
    shows = np.full(n, -np.inf)  # the probe's rise in units of the residual variance, the better side
    try:
        costs = F.costs(probes) if probes else []
    except BudgetSpent as spent:
        costs, probed = [], False
        notes.append(f"the identifiability probes were not run: the {spent.reason} budget was spent")
    else:
        probed = True
    for i, sgn, c in zip(owner, side, costs):
        if sgn > 0 or not is_tau[i]:
            shows[i] = max(shows[i], (c - c0) / sigma2)
    drop = [((c0 - c) / sigma2, k) for k, c in enumerate(costs)]
    local = max(drop, default=(0.0, None)) if not at_floor else (0.0, None)
    if local[0] > PROBE_SIGNIFICANCE:
        k = local[1]
        i, better = owner[k], probes[k][owner[k]]
        unit = "mm" if fit[i].key == "offset_mm" else ""
        notes.append(f"the fit ended in a local minimum: {fit[i].name} = {better:.4g}{unit and ' ' + unit} (its "
                     f"probe, the others as fitted) fits the log better, the cost {costs[k] / c0:.2g}x the "
                     f"fit's; no parameter is marked identifiable: calibrate again from there (the written "
                     f"profile with {fit[i].name} = {better:.4g})")
    ident = []
    for i, p in enumerate(fit):
        why = ("not moved by the log" if not live[i] else "confounded with another parameter" if confounded[i]
               else "not probed (budget)" if not probed
               else f"the fit ended in a local minimum (a probe of {fit[owner[local[1]]].name} fits better)"
               if local[0] > PROBE_SIGNIFICANCE
               else f"the cost barely changes when it moves ({max(shows[i], 0):.3g} x the residual variance)"
               if shows[i] < PROBE_SIGNIFICANCE
               else "error bar over half its value" if not _identifiable(p, std[i], values[i]) else "")
        ok = bool(candidates[i]) and not why
        ident.append(ok)
        if not reasons[i]:
            reasons[i] = why or f"the cost rises {shows[i]:.3g} x the residual variance when it moves"
    return std, ident
