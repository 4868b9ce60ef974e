"""A device served on a pseudo-terminal from a background thread: what both emulators share.

:class:`PtyServer` opens the pty (raw, the master side non-blocking), runs
the subclass's ``_loop()`` in a daemon thread until :meth:`close` (or an
injected disconnect, :meth:`disconnect`), and keeps the slave side open so
that the master never reads EIO while no client has the port open. A
subclass sets up its state in ``_started(now)`` and closes what stands
behind the device in ``_closed()``. Used by :class:`hardware.emulator.Emulator`
(the rig's protocol) and :class:`hardware.bus.emulator.BusEmulator` (servo buses).
"""
from __future__ import annotations

import os
import sys
import threading
import time

_PR_SET_TIMERSLACK = 29
_sched_yield = getattr(os, "sched_yield", lambda: None)  # not on Windows


def fine_timer_slack() -> None:
    """Ask Linux for 1 us of timer slack on the calling thread (the default is 50 us).

    An emulated wire sleeps in ``select`` until a frame's last byte is due; with
    the default slack every such wake-up comes up to 50 us late, 5 % of a 1 Mbaud
    round trip. Elsewhere (or without ``prctl``) a no-op.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes
        ctypes.CDLL(None).prctl(_PR_SET_TIMERSLACK, 1000, 0, 0, 0)
    except (OSError, AttributeError):
        pass


class PtyServer:
    """The pty and thread lifecycle (see the module docstring); ``label`` names the thread and the events."""

    label = "emulator"
    #: With a wire modelled (``baud``): wake this long (s) before a frame is due and wait out the rest awake
    #: (:meth:`_awake_until`), then listen without sleeping for ``listen_s`` after one is sent, for the host's
    #: answer. A device sees each byte as it comes and answers on time; an emulator asleep in select wakes
    #: tens of microseconds late on a shared machine, each time, 5 % of a 1 Mbaud round trip (0: sleep
    #: throughout).
    spin_s = 2e-4
    listen_s = 1e-3

    def _listen_after_reply(self) -> float:
        """Until when (time.monotonic) to listen awake after a reply went out: ``listen_s`` from now, once
        this thread has given up its core for a moment (``os.sched_yield``). The pty hands the reply to the
        reader from a kernel worker on the writer's core; while this thread spun straight on, the worker
        waited up to a scheduler tick (1 ms) for 2 % of the replies at 1 Mbaud, 19 us a round trip on
        average (``benchmarks/bench_serial.py``)."""
        _sched_yield()
        return time.monotonic() + self.listen_s

    def _awake_until(self, due) -> None:
        """Wait, awake, until ``due`` (time.monotonic) if it is within ``spin_s`` (the lock free meanwhile)."""
        if due is not None and due - time.monotonic() <= self.spin_s:
            while time.monotonic() < due:
                pass

    def _init_pty(self) -> None:
        self.port: str | None = None
        self.error: BaseException | None = None
        self._lock = threading.RLock()
        self._thread = None
        self._stop = threading.Event()
        self._closed_by_fault = threading.Event()
        self._master = self._slave = None
        self._wake_r = self._wake_w = None

    def _init_backend(self, backend, arm, baud, who: str) -> None:
        """What stands behind the device (``backend``: a ServoBackend, a planner Robot wrapped in a
        RobotBackend, or None for an IdealServo of ``arm``), its arm, and the emulated ``baud`` (None:
        unlimited); ``who`` names the constructor in errors."""
        from planner.arm import DEFAULT_ARM

        from .backends import IdealServo, RobotBackend, ServoBackend
        from .errors import ConfigError

        if backend is None:
            backend = IdealServo(arm or DEFAULT_ARM)
        elif not isinstance(backend, ServoBackend):
            backend = RobotBackend(backend)
        self.backend = backend
        self.arm = arm or backend.arm
        if baud is not None and (not isinstance(baud, int) or baud <= 0):
            raise ConfigError(f"{who}(baud): expected a positive integer, got {baud!r}")
        self.baud = baud

    def _started(self, now: float) -> None:
        """Set up the device's state before the thread starts."""

    def _closed(self) -> None:
        """Release what stands behind the device (after the thread and the pty are closed)."""

    def _loop(self) -> None:
        raise NotImplementedError

    def start(self) -> str:
        """Open the pty and start serving; the slave's device path (also ``.port``)."""
        if self._thread is not None:
            return self.port
        import tty  # POSIX only: imported here, so that the bus drivers (which share modules with the
        # emulators' codecs) import on any system

        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._started(time.monotonic())
        self._thread = threading.Thread(target=self._run, name=f"{self.label} {self.port}", daemon=True)
        self._thread.start()
        return self.port

    def close(self) -> None:
        """Stop the thread, close the pty, release the backend; safe twice."""
        self._stop.set()
        if self._wake_w is not None:
            try:
                os.write(self._wake_w, b"x")
            except OSError:
                pass
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        self._close_fds()
        for fd in (self._wake_r, self._wake_w):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._wake_r = self._wake_w = None
        self._closed()

    def _close_fds(self) -> None:
        with self._lock:
            for name in ("_master", "_slave"):
                fd = getattr(self, name)
                if fd is not None:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
                    setattr(self, name, None)

    def disconnect(self) -> None:
        """Close the port from inside the loop (an injected disconnect): the thread ends."""
        self._close_fds()
        self._closed_by_fault.set()
        self._stop.set()

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    @property
    def closed_by_fault(self) -> bool:
        """Whether the port was closed by an injected disconnect."""
        return self._closed_by_fault.is_set()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait_closed(self, timeout=None) -> bool:
        """Block until the thread ends (stopped, or an injected disconnect)."""
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as e:  # noqa: BLE001 - reported through .error and the event list
            self.error = e
            self.events.append((time.monotonic(), f"{self.label} crashed: {type(e).__name__}: {e}"))
