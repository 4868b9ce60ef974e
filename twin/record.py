"""Recording a run for analysis: per-tick feedback and probes as arrays.

:class:`Recorder` is a ``recorder`` for :func:`planner.statemachine.run_plan`;
it keeps the segment label, the commanded and measured joints and every
``Feedback.extra`` probe of every tick, and answers questions by segment.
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
