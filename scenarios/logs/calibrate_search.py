"""The calibration's global stage: find the basin before the local fit.

A least-squares fit follows the gradient from where it starts; started at
the nominal profile on an arm whose shoulder is ten times softer, it settles
in the nearest valley (the issue's kp2 296.8 "identifiable", truth 115). So
before it, every positive smooth parameter (stiffness, damping, link mass,
payload: not the torque limits, which get their own grid from what the log
asks of the joint, nor offsets and friction that start at zero) is scanned on
a log-spaced grid, one parameter at a time from the best point so far
(coordinate descent), each scan one parallel batch of replays:

1. ``COARSE`` multiples of its value (a tenth to ten times);
2. ``FINE`` multiples around the best of the first pass, once every
   parameter has moved (the others may have moved under it).

Before them, where the fit includes two or more of one joint's ``kp``, ``kd``
and ``tau_max``, the joint's *motor strength* is scanned: all of them scaled
together by the ``COARSE`` factors, one batch per joint. In the motor servo
model that is what a weaker (or stronger) motor in the same servo is: its
stiffness and damping follow its torque (``docs/twin.md``). One parameter at
a time cannot find it: a tenth of the stiffness alone, with ten times the
damping the arm has and a limit it never reaches, fits worse than nominal.

The scans use only replays of the twin with a profile, so they hold for
whatever servo model the profile describes. A scan the budget cannot pay for
is skipped (:class:`.calibrate_fit.BudgetSpent`) and the local fit starts
from the best point found. Once the best point fits the log down to its
noise (``settled``: the suction-point RMS within :data:`SETTLED_WITHIN` of
the log's noise floor) the scans stop: what is left of the residual is the
log's noise, which no other point can fit better, and every scan after it
is a batch of replays spent for nothing (24 of the 32 on the benchmark's
60 s log, whose first motor-strength scan lands on the truth).
"""
from __future__ import annotations

import numpy as np

from .calibrate_fit import BudgetSpent, _Fit

#: The first pass: each parameter at these multiples of its value (log-spaced, a tenth to ten times).
COARSE = (0.1, 0.3, 3.0, 10.0)
#: The second pass, around the first's best.
FINE = (0.55, 1.8)


def scanned(fit) -> np.ndarray:
    """Which parameters the grid scans: the positive smooth ones (not torque limits)."""
    return np.array([p.log_scale and p.key != "tau_max" for p in fit], dtype=bool)


#: The grid stage stops once its best point's suction-point RMS is within this multiple of the log's noise floor.
SETTLED_WITHIN = 1.1

#: The servo fields a joint's motor strength scales together.
MOTOR = ("kp", "kd", "tau_max")


def motor_groups(fit) -> list:
    """``[(joint index, [parameter positions]), ...]``: joints with two or more of :data:`MOTOR` in the fit."""
    groups: dict = {}
    for i, p in enumerate(fit):
        if p.section == "servo" and p.key in MOTOR:
            groups.setdefault(p.index, []).append(i)
    return [(j, idx) for j, idx in sorted(groups.items()) if len(idx) >= 2]


def basin_search(F: _Fit, values: np.ndarray, resid: np.ndarray, settled=None
                 ) -> tuple[np.ndarray, np.ndarray, list]:
    """``(values, resid, notes)``: the best point of the scans (module docstring) from ``values`` and its
    residual there (``resid``, from a replay already made). ``settled(resid)``: what the residual fits (str,
    for the note) when it is down to the log's noise, and the scans stop there; None when it is not."""
    fit = F.fit
    notes = []
    cost = float(resid @ resid)
    values = values.copy()
    start = values.copy()
    scans = [(f"joint {j + 1}'s motor strength", idx, COARSE) for j, idx in motor_groups(fit)]
    scans += [(fit[i].name, [i], factors) for factors in (COARSE, FINE) for i in np.flatnonzero(scanned(fit))]
    for what, idx, factors in scans:
        why = settled(resid) if settled is not None else None
        if why:
            notes.append(f"the grid stage stopped before {what}: its best point {why}")
            break
        trials = []
        for f in factors:
            v = values.copy()
            for i in idx:
                v[i] = float(np.clip(values[i] * f, fit[i].lower, fit[i].upper))
            if np.any(v[idx] != values[idx]):
                trials.append(v)
        if not trials:
            continue
        try:
            rs = [F.resid(q) for q, _ in F.run(trials)]
        except BudgetSpent as spent:
            notes.append(f"the grid stage stopped at {what}: the {spent.reason} budget was spent")
            return values, resid, notes
        costs = [float(r @ r) for r in rs]
        k = int(np.argmin(costs))
        if costs[k] < cost:
            values, resid, cost = trials[k], rs[k], costs[k]
    moved = [f"{p.name} {a:.4g} -> {b:.4g}" for p, a, b in zip(fit, start, values) if a != b]
    if moved:
        notes.append("the grid stage moved the start: " + ", ".join(moved))
    return values, resid, notes
