"""PyBullet, imported once and without its banner: the twin's PyBullet modules do ``from .bullet import p``.

The rest of :mod:`twin` (profiles, the scene description, errors, the URDF
text) does not import PyBullet, so a scenario can be loaded and planned
without the simulator; this module is the one place PyBullet is imported.
"""
from __future__ import annotations


def _import_pybullet_quietly():
    """Import pybullet without its build-time banner (it would corrupt ``rig plan --json``).

    The banner is printed by C code at import, so redirecting Python's
    streams is not enough: file descriptors 1 and 2 point at /dev/null while
    pybullet loads, and C's stdio buffers are flushed there before they are
    restored. Where there are no real descriptors (an embedding host, a
    captured stream) pybullet is simply imported.
    """
    import ctypes
    import os
    import sys

    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    try:
        fds = [sys.stdout.fileno(), sys.stderr.fileno()]
    except (AttributeError, OSError, ValueError):
        import pybullet
        return pybullet
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "w") as null:
            for fd in fds:
                os.dup2(null.fileno(), fd)
            import pybullet
            ctypes.CDLL(None).fflush(None)
    finally:
        for fd, keep in zip(fds, saved):
            os.dup2(keep, fd)
            os.close(keep)
    return pybullet


p = _import_pybullet_quietly()

__all__ = ["p"]
