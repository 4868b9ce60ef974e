"""Recording a run for analysis: per-tick feedback and probes as arrays.

:class:`Recorder` is a ``recorder`` for :func:`planner.statemachine.run_plan`;
it keeps the segment label, the commanded and measured joints and every
``Feedback.extra`` probe of every tick, and answers questions by segment.
:func:`splice_blocks` builds one sample stream from several plans, block by
block (for instance block 1 from the fixed plan and block 2 from a plan
without ``lay``), to isolate one block's failure.
"""
from __future__ import annotations

import numpy as np


class Recorder:
    """Collects ticks; arrays are built on first use (``rec.extra("sag_mm")``)."""

    def __init__(self):
        self._ticks = []
        self._cache = {}

    def __call__(self, tick) -> None:
        self._ticks.append(tick)
        self._cache.clear()

    def __len__(self) -> int:
        return len(self._ticks)

    def _arr(self, key, fn):
        if key not in self._cache:
            self._cache[key] = np.array([fn(t) for t in self._ticks])
        return self._cache[key]

    @property
    def t(self) -> np.ndarray:
        return self._arr("t", lambda k: k.t)

    @property
    def segment(self) -> np.ndarray:
        return self._arr("segment", lambda k: k.segment)

    @property
    def block(self) -> np.ndarray:
        return self._arr("block", lambda k: k.block)

    @property
    def q_cmd(self) -> np.ndarray:
        return self._arr("q_cmd", lambda k: k.q_cmd)

    @property
    def qd_cmd(self) -> np.ndarray:
        return self._arr("qd_cmd", lambda k: k.qd_cmd)

    @property
    def q(self) -> np.ndarray:
        return self._arr("q", lambda k: k.feedback.q)

    @property
    def qd(self) -> np.ndarray:
        return self._arr("qd", lambda k: k.feedback.qd)

    def extra(self, name: str) -> np.ndarray:
        """One probe over the run, ``(K,)``. (Each tick's feedback is the state before that tick's command.)"""
        return self._arr(("extra", name), lambda k: k.feedback.extra[name])

    def mask(self, segment: str, block: int | None = None) -> np.ndarray:
        """Ticks of one segment (of one block)."""
        m = self.segment == segment
        return m & (self.block == block) if block is not None else m

    def segment_end(self, name: str, segment: str, block: int | None = None, ticks: int = 1) -> np.ndarray:
        """Probe ``name`` over the last ``ticks`` ticks of a segment."""
        idx = np.flatnonzero(self.mask(segment, block))
        if idx.size == 0:
            raise KeyError(f"no ticks in segment {segment!r} (block {block})")
        return self.extra(name)[idx[-ticks:]]


def splice_blocks(parts):
    """One :class:`planner.task.Samples` stream from ``[(samples, block), ...]`` taken in order.

    Every part must start and end at the same rest pose (every plan of
    :func:`planner.task.build_plan` does), so the joins are continuous.
    """
    from planner.task import Samples

    names, chunks = [], []
    for samples, block in parts:
        m = samples.block == block
        if not m.any():
            raise ValueError(f"splice_blocks: no samples of block {block}")
        seg = samples.segment[m]
        local = {}
        for s in np.unique(seg):
            local[int(s)] = len(names)
            names.append(samples.segment_names[int(s)])
        chunks.append((samples, m, np.array([local[int(s)] for s in seg])))
    dt = parts[0][0].control_period
    q = np.concatenate([s.q[m] for s, m, _ in chunks])
    return Samples(t=np.arange(len(q)) * dt, q=q, qd=np.concatenate([s.qd[m] for s, m, _ in chunks]),
                   qdd=np.concatenate([s.qdd[m] for s, m, _ in chunks]),
                   suction=np.concatenate([s.suction[m] for s, m, _ in chunks]),
                   segment=np.concatenate([g for _, _, g in chunks]),
                   block=np.concatenate([s.block[m] for s, m, _ in chunks]),
                   segment_names=names, control_period=dt)
