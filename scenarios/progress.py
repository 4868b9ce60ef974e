"""A small progress bar on stderr, in robot time.

On a terminal it redraws one line at most ten times a second; elsewhere (CI
logs) it prints a line every 10 % so logs stay short. The count never passes
the total (it is clipped there). Work whose steps are long (a calibration's
replays) runs inside :meth:`Progress.heartbeat`: a background thread then
redraws the line every second on a terminal, and elsewhere prints a line
whenever ``QUIET_S`` seconds passed without one, so the bar is never silent
for longer. Not a dependency for sixty lines of code.
"""
from __future__ import annotations

import contextlib
import sys
import threading
import time

#: Off a terminal, the longest the bar stays silent inside :meth:`Progress.heartbeat` (s).
QUIET_S = 5.0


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
        self._last_line = self.t0
        self.done = 0
        self._lock = threading.Lock()

    def __call__(self, done: int, total: int | None = None) -> None:
        self.update(done)

    def update(self, done: int) -> None:
        with self._lock:
            self._update(min(int(done), self.total))

    def _update(self, done: int) -> None:
        self.done = done
        if not self.enabled:
            return
        frac = done / self.total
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
                self._line(f"{frac * 100:3.0f}% {self._text(done)}")

    def _line(self, text: str) -> None:
        self.stream.write(f"{self.label} {text}\n")
        self.stream.flush()
        self._last_line = time.monotonic()

    def beat(self, now: float | None = None) -> None:
        """Show that the work goes on: redraw on a terminal; elsewhere a line if ``QUIET_S`` passed without one."""
        if not self.enabled:
            return
        now = time.monotonic() if now is None else now
        with self._lock:
            if self.tty:
                self._last_draw = 0.0
                self._update(self.done)
            elif now - self._last_line >= QUIET_S:
                self._line(f"{100 * self.done / self.total:3.0f}% {self._text(self.done)}, working")

    @contextlib.contextmanager
    def heartbeat(self, period: float = 1.0):
        """Inside the block, :meth:`beat` every ``period`` seconds from a background thread."""
        stop = threading.Event()

        def loop():
            while not stop.wait(period):
                self.beat()

        thread = threading.Thread(target=loop, name="progress-heartbeat", daemon=True)
        thread.start()
        try:
            yield self
        finally:
            stop.set()
            thread.join()

    def _text(self, done: int) -> str:
        wall = time.monotonic() - self.t0
        robot = done * self.scale
        rate = f", {robot / wall:.1f}x real time" if wall > 0 and self.unit == "s" else ""
        fmt = ".1f" if self.unit == "s" else ".0f"  # robot seconds, or a count
        return f"{robot:{fmt}}/{self.total * self.scale:{fmt}} {self.unit} (wall {wall:.1f} s{rate})"

    def finish(self, done: int) -> None:
        """The work ended at ``done``, short of the total (a budget not spent): show it complete there."""
        with self._lock:
            self.total = max(int(done), 1)
            self._last_draw = 0.0
            self._update(self.total)

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
