"""A run folder belongs to one run: its name stays under ``runs/``, a lock keeps a second run out,
and the files of an earlier run are removed before the new one writes.

``claim(run_dir)`` is a context manager: it makes the folder, takes the
lock (a second run into the same folder fails at once with
:class:`RunDirError`, naming the process that holds it), and removes what
an earlier run left there (its log, Parquet copy, metadata, summary and
plots), so that no reader ever mixes two runs. The lock is released when
the run ends, however it ends (a killed process releases it too: it is a
``flock``).
"""
from __future__ import annotations

import fnmatch
import os
import re
import socket
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

from .errors import ScenarioError

LOCK_NAME = ".rig-run.lock"
#: what a run writes at the top of its folder: removed before another run writes there
RUN_FILES = ("log.*", "summary.json", "*.png", "events*")
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


class RunDirError(ScenarioError):
    """A run folder cannot be used: ``path`` and why (``holder`` when another run holds it)."""

    def __init__(self, path, reason: str, holder: str | None = None):
        self.path, self.reason, self.holder = Path(path), reason, holder
        super().__init__(f"{path}: {reason}")


def safe_name(name: str) -> str:
    """``name`` as one folder name: no separators, no ``..``, nothing but letters, digits and ``._+-``."""
    out = _UNSAFE.sub("_", name).strip("._") or "run"
    return out[:120]


def default_run_dir(name: str, backend: str, root: Path = Path("runs")) -> Path:
    """``runs/<name>-<backend>-<UTC time>``; the name made safe, so the folder is always under ``root``."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return root / f"{safe_name(name)}-{safe_name(backend)}-{stamp}"


def stale_files(run_dir: Path) -> list[Path]:
    """The files an earlier run left at the top of ``run_dir`` (see :data:`RUN_FILES`)."""
    return sorted(p for p in run_dir.iterdir()
                  if p.is_file() and p.name != LOCK_NAME and any(fnmatch.fnmatch(p.name, pat) for pat in RUN_FILES))


@contextmanager
def claim(run_dir):
    """Make ``run_dir``, hold its lock for the ``with`` block and clear an earlier run's files first."""
    import fcntl

    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirError(run_dir, "exists and is not a folder; --out names the run folder")
    run_dir.mkdir(parents=True, exist_ok=True)
    fd = os.open(run_dir / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 512, 0).decode("utf-8", "replace").strip() or "another process"
            raise RunDirError(run_dir, f"another run is writing here ({holder}); wait for it or choose "
                                       "another --out", holder=holder) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}, since "
                      f"{datetime.now(timezone.utc).isoformat(timespec='seconds')}\n".encode(), 0)
        for p in stale_files(run_dir):
            p.unlink()
        yield run_dir
    finally:
        os.close(fd)  # releases the lock
