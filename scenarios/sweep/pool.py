"""The local worker pool: long-lived processes, one run at a time each; a dead worker loses only its run."""
from __future__ import annotations

import signal
import time

from .execute import _lost_record, execute_run


def _worker_main(conn, fn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        conn.send(fn(msg))


#: What every local worker has imported before its first run (forkserver's preload).
PRELOAD = ("scenarios.sweep", "scenarios.runner", "twin")


def worker_context(start_method: str | None = None):
    """The :mod:`multiprocessing` context local workers start from: ``forkserver`` where the platform has it (its
    server imports :data:`PRELOAD` once, and every worker forks from it), else ``spawn``."""
    import multiprocessing as mp

    if start_method is None:
        start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    ctx = mp.get_context(start_method)
    if start_method == "forkserver":
        ctx.set_forkserver_preload(list(PRELOAD))
    return ctx


class LocalPool:
    """``n`` long-lived worker processes, each fed one run at a time over its own pipe.

    A worker that dies (killed, ``os._exit``, a segfault in native code) loses
    only the run it was doing, which is reported as ``lost``; a new worker
    takes its place. ``timeout`` (s) stops a run that takes longer and
    reports it as ``timeout``. Unlike :class:`concurrent.futures.ProcessPoolExecutor`,
    one dead worker never breaks the pool.
    """

    def __init__(self, n: int, fn=None, *, start_method: str | None = None, timeout: float | None = None):
        self.n = max(int(n), 1)
        self.fn = fn or execute_run
        self.ctx = worker_context(start_method)
        self.timeout = timeout
        self.started = 0

    def _start(self):
        parent, child = self.ctx.Pipe(duplex=True)
        proc = self.ctx.Process(target=_worker_main, args=(child, self.fn), daemon=True,
                                name=f"rig-sweep-worker-{self.started}")
        proc.start()
        child.close()
        self.started += 1
        return {"proc": proc, "conn": parent, "job": None, "t0": 0.0}

    def run(self, payloads, on_result) -> None:
        """Run every payload, calling ``on_result(record)`` as each finishes, is lost or times out."""
        from multiprocessing.connection import wait

        todo = list(payloads)[::-1]
        workers = [self._start() for _ in range(min(self.n, len(todo)))]

        def feed(w):
            if todo:
                w["job"] = todo.pop()
                w["t0"] = time.monotonic()
                w["conn"].send(w["job"])
            else:
                w["job"] = None

        def replace(w):
            try:
                w["conn"].close()
            except OSError:
                pass
            if w["proc"].is_alive():
                w["proc"].kill()
            w["proc"].join(5)
            workers.remove(w)
            if todo:
                nw = self._start()
                workers.append(nw)
                feed(nw)

        try:
            for w in workers:
                feed(w)
            while any(w["job"] is not None for w in workers):
                busy = [w for w in workers if w["job"] is not None]
                waits = [w["conn"] for w in busy] + [w["proc"].sentinel for w in busy]
                tmo = None
                if self.timeout:
                    tmo = max(0.05, min(w["t0"] + self.timeout for w in busy) - time.monotonic())
                ready = set(wait(waits, timeout=tmo))
                for w in busy:
                    rec, usable = self._collect(w, ready)
                    if rec is None:
                        continue
                    on_result(rec)
                    if usable:
                        feed(w)
                    else:
                        replace(w)
        finally:
            _stop(workers)

    def _collect(self, w, ready) -> tuple:
        """``(record, worker still usable)`` of a busy worker ``w``, or ``(None, True)`` while its run goes on."""
        job = w["job"]
        if w["conn"] in ready or (w["proc"].sentinel in ready and w["conn"].poll()):
            try:
                return w["conn"].recv(), True
            except (EOFError, OSError):
                w["proc"].join(2)
                code = w["proc"].exitcode
                return _lost_record(job, "lost", f"worker process lost mid-run ({_exit_text(code)})"), False
        if w["proc"].sentinel in ready:
            w["proc"].join(1)
            code = w["proc"].exitcode
            return _lost_record(job, "lost", f"worker process lost mid-run ({_exit_text(code)})"), False
        if self.timeout and time.monotonic() - w["t0"] > self.timeout:
            return _lost_record(job, "timeout", f"run took longer than {self.timeout:g} s; its worker was stopped"), \
                False
        return None, True


def _stop(workers) -> None:
    """Ask every worker to exit, then make sure it has (killed after 2 s)."""
    for w in workers:
        try:
            w["conn"].send(None)
        except (OSError, ValueError):
            pass
    for w in workers:
        w["proc"].join(2)
        if w["proc"].is_alive():
            w["proc"].kill()
            w["proc"].join(2)
        try:
            w["conn"].close()
        except OSError:
            pass


def _exit_text(code) -> str:
    if code is None:
        return "no exit code"
    if code < 0:
        try:
            return f"killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"
