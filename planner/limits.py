"""The limit check the original lab ran on every control step.

Velocity and acceleration come from differences of commanded positions, as
the lab's checker computed them: ``v_k = (q_k - q_{k-1}) / dt`` and
``a_k = (v_k - v_{k-1}) / dt``, with the arm at rest before the first sample.
Each violation is reported as one contiguous run per joint and kind, with
where it peaks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arm import DEFAULT_ARM, N_JOINTS, ArmModel
from .errors import InputError, LimitError

KINDS = ("position", "velocity", "acceleration")
_UNITS = {"position": "deg", "velocity": "deg/s", "acceleration": "deg/s^2"}


@dataclass(frozen=True)
class Violation:
    """One run of consecutive samples where ``joint`` (0-based) breaks a ``kind`` limit.

    ``time``: when the run peaks (s); ``start``/``end``: first and last sample
    time of the run; ``value``: the peak value, ``limit``: the bound it broke
    (both in SI units, rad-based); ``segment`` and ``block`` at the peak.
    """

    kind: str
    joint: int
    time: float
    start: float
    end: float
    value: float
    limit: float
    segment: str
    block: int
    samples: int

    def __str__(self) -> str:
        return (f"{self.kind} limit: joint{self.joint + 1} reaches {np.degrees(self.value):.1f} "
                f"{_UNITS[self.kind]} (limit {np.degrees(self.limit):.1f}) at t={self.time:.3f} s "
                f"in segment {self.segment!r} of block {self.block} "
                f"({self.samples} samples, {self.start:.3f}-{self.end:.3f} s)")


def differenced(q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration by differences of positions ``(K, 6)``, at rest before sample 0."""
    qp = np.concatenate([q[:1], q], axis=0)
    v = np.diff(qp, axis=0) / dt
    vp = np.concatenate([np.zeros((1, q.shape[1])), v], axis=0)
    a = np.diff(vp, axis=0) / dt
    return v, a


def _runs(mask: np.ndarray):
    """Start and end (inclusive) indices of the True runs of a 1-D boolean array."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1)


def check_limits(t, q, dt: float, arm: ArmModel = DEFAULT_ARM, segment_names=None,
                 segment_index=None, block=None, tol: float = 1e-9) -> list[Violation]:
    """Every position, velocity and acceleration violation of commanded joints.

    ``t``: ``(K,)`` sample times; ``q``: ``(K, 6)`` commanded positions at a
    fixed period ``dt``; ``segment_names``/``segment_index``/``block`` label
    the samples (optional). Returns the violations sorted by time.
    """
    q = np.asarray(q, dtype=float)
    t = np.asarray(t, dtype=float)
    if q.ndim != 2 or q.shape[1] != N_JOINTS or t.shape != (q.shape[0],):
        raise InputError(f"check_limits: expected t (K,) and q (K, 6), got {t.shape} and {q.shape}")
    if not dt > 0:
        raise InputError(f"check_limits(dt): control period must be > 0 s, got {dt}")
    v, a = differenced(q, dt)
    out = []
    checks = (
        ("position", np.maximum(q - arm.q_max, arm.q_min - q), q,
         lambda val: np.where(val > 0, arm.q_max, arm.q_min)),
        ("velocity", np.abs(v) - arm.v_max, v, lambda val: np.sign(val) * arm.v_max),
        ("acceleration", np.abs(a) - arm.a_max, a, lambda val: np.sign(val) * arm.a_max),
    )
    for kind, excess, values, bound in checks:
        for j in np.flatnonzero(np.any(excess > tol, axis=0)):
            for i0, i1 in _runs(excess[:, j] > tol):
                k = int(i0 + np.argmax(excess[i0:i1 + 1, j]))
                val = float(values[k, j])
                seg = segment_names[segment_index[k]] if segment_names is not None else "?"
                out.append(Violation(kind=kind, joint=int(j), time=float(t[k]), start=float(t[i0]),
                                     end=float(t[i1]), value=val, limit=float(bound(val)[j]),
                                     segment=seg, block=int(block[k]) if block is not None else 0,
                                     samples=int(i1 - i0 + 1)))
    return sorted(out, key=lambda x: x.time)


def raise_if_violated(violations, what: str = "plan") -> None:
    """Raise :class:`LimitError` listing every violation, if there is any."""
    if violations:
        lines = "\n  ".join(str(v) for v in violations[:20])
        more = f"\n  ... and {len(violations) - 20} more" if len(violations) > 20 else ""
        raise LimitError(f"{what} breaks {len(violations)} joint limit(s); refused before anything "
                         f"moves:\n  {lines}{more}", violations)
