"""A small progress bar on stderr, in robot time.

On a terminal it redraws one line at most ten times a second; elsewhere (CI
logs) it prints a line every 10 % so logs stay short. Not a dependency for
thirty lines of code.
"""
from __future__ import annotations

import sys
import time


class Progress:
    """``Progress(total, label, unit_scale)``; call ``update(done)``; ``close()`` at the end."""

    def __init__(self, total: int, label: str = "", *, scale: float = 1.0, unit: str = "s",
                 stream=None, enabled: bool = True):
        self.total = max(int(total), 1)
        self.label = label
        self.scale = scale
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.monotonic()
        self._last_draw = 0.0
        self._last_decile = -1

    def __call__(self, done: int, total: int | None = None) -> None:
        self.update(done)

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        frac = min(done / self.total, 1.0)
        if self.tty:
            now = time.monotonic()
            if now - self._last_draw < 0.1 and done < self.total:
                return
            self._last_draw = now
            bar = "#" * int(frac * 30)
            self.stream.write(f"\r{self.label} [{bar:<30}] {self._text(done)}")
            self.stream.flush()
        else:
            decile = int(frac * 10)
            if decile > self._last_decile:
                self._last_decile = decile
                self.stream.write(f"{self.label} {frac * 100:3.0f}% {self._text(done)}\n")
                self.stream.flush()

    def _text(self, done: int) -> str:
        wall = time.monotonic() - self.t0
        robot = done * self.scale
        rate = f", {robot / wall:.1f}x real time" if wall > 0 and self.unit == "s" else ""
        fmt = ".1f" if self.unit == "s" else ".0f"  # robot seconds, or a count
        return f"{robot:{fmt}}/{self.total * self.scale:{fmt}} {self.unit} (wall {wall:.1f} s{rate})"

    def finish(self, done: int) -> None:
        """The work ended at ``done``, short of the total (a budget not spent): show it complete there."""
        self.total = max(int(done), 1)
        self._last_draw = 0.0
        self.update(self.total)

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
