"""A progress bar on stderr, in robot time.

On a terminal it is a :mod:`tqdm` bar (redrawn at most ten times a second,
robot seconds per wall second as its rate); elsewhere (a pipe, CI logs) it
prints a plain line every 10 % so logs stay short, where tqdm would write
carriage returns. The count never passes
the total (it is clipped there). Work whose steps are long (a calibration's
replays) runs inside :meth:`Progress.heartbeat`: a background thread then
redraws the line every second on a terminal, and elsewhere prints a line
whenever ``QUIET_S`` seconds passed without one, so the bar is never silent
for longer.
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
        self._last_decile = -1
        self._last_line = self.t0
        self.done = 0
        self._lock = threading.Lock()
        self._tqdm = None
        if self.tty:
            import shutil

            from tqdm import tqdm

            size = shutil.get_terminal_size()  # a pty that reports no size (0 x 0) would hide tqdm's bar
            fmt = ".1f" if unit == "s" else ".0f"
            self._tqdm = tqdm(total=self.total, desc=label, unit=unit, file=self.stream, mininterval=0.1,
                              unit_scale=scale if scale != 1.0 else False, ncols=min(size.columns or 80, 120),
                              nrows=size.lines or 24, leave=True,
                              bar_format="{desc} {percentage:3.0f}%|{bar}| {n:" + fmt + "}/{total:" + fmt
                              + "} " + unit + " [wall {elapsed}, {rate_fmt}]")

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
        if self._tqdm is not None:
            self._tqdm.update(done - self._tqdm.n)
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
            if self._tqdm is not None:
                self._tqdm.refresh()  # the wall clock moves on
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
            if self._tqdm is not None:
                self._tqdm.total = self.total
            self._update(self.total)
            if self._tqdm is not None:
                self._tqdm.refresh()

    def close(self) -> None:
        if self._tqdm is not None:
            self._tqdm.close()
