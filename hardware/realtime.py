"""Real-time scheduling for a robot's control thread: ``SerialRobot(port, realtime=50)``, ``[backend] realtime = 50``.

A 2 ms control loop on a desktop shares its cores with whatever else the
machine runs (a build, a browser, a simulation). Under Linux's default policy
such work can hold the core the loop needs for longer than a tick, and the
tick overruns. A thread under ``SCHED_FIFO`` runs ahead of every normal
thread; only real-time work of a higher priority, the kernel (and the
hypervisor, on a virtual machine) can hold it up. ros2_control asks the same
for its control loop (priority 50).

- Linux only. It needs ``CAP_SYS_NICE`` or an ``rtprio`` limit at least the
  priority: a line such as ``@robot - rtprio 95`` in
  ``/etc/security/limits.conf`` (then log in again; ``ulimit -r`` shows it).
  In a container, root needs ``--cap-add SYS_NICE`` (or ``--ulimit
  rtprio=95``). Without either, connecting refuses with
  :class:`RealtimeError`.
- The kernel keeps a share of each second for normal threads
  (``/proc/sys/kernel/sched_rt_runtime_us``; by default 5 %), so a
  real-time loop gone wrong cannot lock the machine up.
- Only the thread that connects is raised, and its children start at the
  normal policy (``SCHED_RESET_ON_FORK``). It goes back to its old policy when
  the robot closes: at the end of the run, before its evaluation and plots.
"""
from __future__ import annotations

import contextlib
import os
import sys
import threading

from .errors import ConfigError

#: The SCHED_FIFO priorities Linux gives (``chrt -m``); 0 is off.
PRIORITIES = range(1, 100)


class RealtimeError(ConfigError):
    """The control thread could not have real-time priority ``priority``: ``reason`` says why, ``hint`` what to do."""

    def __init__(self, priority: int, reason: str, hint: str):
        self.priority, self.reason, self.hint = priority, reason, hint
        super().__init__(f"realtime = {priority} (rig run --realtime, the scenario's backend.realtime or the robot's "
                         f"realtime=): {reason}; {hint}")


def priority_problem(priority) -> str | None:
    """What is wrong with ``priority`` as the SCHED_FIFO priority to ask (0, None or False: off); None if nothing."""
    if priority is None or priority is False or (type(priority) is int and (priority == 0 or priority in PRIORITIES)):
        return None
    return (f"expected 0 (off) or a SCHED_FIFO priority {PRIORITIES.start}..{PRIORITIES.stop - 1} for the control "
            f"thread of a serial or bus run (50 is what ros2_control asks), got {priority!r}")


def check_priority(priority, where: str) -> int:
    """``priority`` as the SCHED_FIFO priority to ask (0: off); :class:`ConfigError` naming ``where`` if it is none."""
    problem = priority_problem(priority)
    if problem is not None:
        raise ConfigError(f"{where}: {problem}")
    return priority or 0


class RealtimeThread:
    """Raises the calling thread to ``SCHED_FIFO`` at ``priority`` (:meth:`enter`) and puts it back (:meth:`leave`)."""

    def __init__(self, priority: int):
        self.priority = priority
        self._saved = None  # (thread id, policy, parameters) while raised

    @property
    def active(self) -> bool:
        return self._saved is not None

    def enter(self) -> None:
        """Raise the calling thread; :class:`RealtimeError` when the system or the user may not. A no-op at
        priority 0 or while raised."""
        if not self.priority or self._saved is not None:
            return
        setter = getattr(os, "sched_setscheduler", None)
        if setter is None or not sys.platform.startswith("linux"):
            raise RealtimeError(self.priority, f"real-time scheduling is Linux's; this is {sys.platform}",
                                "leave realtime at 0 here")
        tid = threading.get_native_id()
        saved = (tid, os.sched_getscheduler(tid), os.sched_getparam(tid))
        try:
            setter(tid, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(self.priority))
        except PermissionError:
            raise RealtimeError(self.priority, f"this user may not ({_rtprio_limit()}, and no CAP_SYS_NICE)",
                                "allow it (a line '@GROUP - rtprio 95' in /etc/security/limits.conf, then log in "
                                "again; in a container, --cap-add SYS_NICE) or leave realtime at 0") from None
        except OSError as e:  # EINVAL: a kernel without real-time scheduling, or a priority it does not take
            raise RealtimeError(self.priority, f"the kernel refused SCHED_FIFO ({e.strerror or e})",
                                "leave realtime at 0 on this system") from None
        self._saved = saved

    @contextlib.contextmanager
    def entered(self):
        """:meth:`enter`, and :meth:`leave` again if the block raises: what a robot's ``connect`` puts round
        opening its port (a priority the system refuses then touches no port)."""
        self.enter()
        try:
            yield
        except BaseException:
            self.leave()
            raise

    def leave(self) -> None:
        """Put the thread raised by :meth:`enter` back to its old policy (from any thread); safe twice."""
        saved, self._saved = self._saved, None
        if saved is not None:
            tid, policy, param = saved
            try:
                os.sched_setscheduler(tid, policy, param)
            except OSError:  # the thread has ended: nothing is left to put back
                pass


def _rtprio_limit() -> str:
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    except (ImportError, AttributeError, OSError):
        return "its rtprio limit is unknown"
    return f"its rtprio limit is {'unlimited' if soft == resource.RLIM_INFINITY else soft}"
