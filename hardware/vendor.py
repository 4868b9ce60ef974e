"""Adapter: a vendor SDK robot object with ``syncFeedback()`` and ``move(...)`` as a planner ``Robot``.

The seed lab drove its arm through a vendor ``Robot`` object: it read joint
angles with ``syncFeedback()`` and commanded motion with ``move()``, passing
the start and end joint angles of each small segment. Teams whose arm speaks
its own SDK can wrap that object here and use the rig without writing
firmware.

Assumed SDK signatures (anything else: wrap your SDK in a tiny class first):

``sdk.syncFeedback()``
    The measured joint angles now. Either a sequence of 6 numbers, or a
    mapping / object with ``q`` (also accepted: ``position``, ``angles``,
    ``joints``), optionally ``qd`` (``velocity``) and ``suction``. Angles in
    ``units`` ("rad" or "deg"); velocities in the same unit per second. When
    no velocity is given, it is differenced from consecutive readings.
``sdk.move(...)``, by ``move_style``:
    ``"segment"`` (default, as in the seed): ``move(q_from, q_to)`` with the
    previous and the new setpoint; ``"segment_timed"``: ``move(q_from, q_to,
    duration_s)``; ``"target"``: ``move(q_to)``. Angles are lists of 6 floats
    in ``units``. ``move`` may block (up to one control period) or return at
    once; the adapter paces to the control period either way.
suction (optional)
    ``suction=`` a callable ``f(on: bool)``, else the first of the SDK's
    ``suction``, ``setSuction``, ``set_suction``, ``suck`` methods. Called only
    when the commanded suction changes. No method and a plan that turns the
    suction on: a ``vendor_unsupported`` fault.
``sdk.stop()`` (optional)
    Called by :meth:`VendorRobot.stop`; without it the adapter holds by
    moving from the measured joints to themselves. The suction is never touched.
``sdk.connect()`` / ``sdk.close()`` or ``sdk.disconnect()`` (optional).

Any exception from the SDK becomes a :class:`hardware.errors.HardwareFault`
of kind ``vendor_error`` (``raise ... from e``), so the state machine stops
the run as on any backend.
"""
from __future__ import annotations

import time

import numpy as np

from planner.arm import DEFAULT_ARM, N_JOINTS, ArmModel
from planner.robot import Feedback, Pacer, Robot, check_setpoint

from .errors import ConfigError, HardwareFault

MOVE_STYLES = ("segment", "segment_timed", "target")
_Q_KEYS = ("q", "position", "angles", "joints")
_QD_KEYS = ("qd", "velocity")
_SUCTION_METHODS = ("suction", "setSuction", "set_suction", "suck")


def _field(obj, keys):
    for k in keys:
        if isinstance(obj, dict):
            if k in obj:
                return obj[k]
        elif hasattr(obj, k):
            return getattr(obj, k)
    return None


class VendorRobot(Robot):
    """A vendor SDK object as a :class:`planner.robot.Robot` (see the module docstring)."""

    name = "vendor"

    def __init__(self, sdk, arm: ArmModel = DEFAULT_ARM, control_period: float = 0.01, *, units: str = "rad",
                 move_style: str = "segment", suction=None, pace: bool = True):
        for method in ("syncFeedback", "move"):
            if not callable(getattr(sdk, method, None)):
                raise ConfigError(f"VendorRobot(sdk): {type(sdk).__name__} has no {method}() method; "
                                  "expected an object with syncFeedback() and move(...)")
        if units not in ("rad", "deg"):
            raise ConfigError(f"VendorRobot(units): expected 'rad' or 'deg', got {units!r}")
        if move_style not in MOVE_STYLES:
            raise ConfigError(f"VendorRobot(move_style): expected one of {', '.join(MOVE_STYLES)}, got {move_style!r}")
        if not (isinstance(control_period, (int, float)) and control_period > 0):
            raise ConfigError(f"VendorRobot(control_period): expected seconds > 0, got {control_period!r}")
        if suction is not None and not callable(suction):
            raise ConfigError(f"VendorRobot(suction): expected a callable f(on), got {type(suction).__name__}")
        if suction is None:
            suction = next((getattr(sdk, m) for m in _SUCTION_METHODS if callable(getattr(sdk, m, None))), None)
        self.sdk = sdk
        self.arm = arm
        self.control_period = float(control_period)
        self.units = units
        self.move_style = move_style
        self._suction_fn = suction
        self.pace = pace
        self._scale = 1.0 if units == "rad" else np.degrees(1.0)
        self._connected = False
        self._pacer = Pacer(self.control_period)
        self.moves = 0

    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except Exception as e:  # any SDK failure stops the run like a link fault
            raise HardwareFault(f"vendor {type(self.sdk).__name__}.{what} failed: {type(e).__name__}: {e}",
                                kind="vendor_error") from e

    @property
    def connected(self) -> bool:
        return self._connected

    def _fault(self, kind: str, text: str) -> HardwareFault:
        return HardwareFault(f"vendor: {text}", kind=kind)

    def _to_sdk(self, q) -> list:
        return [float(v) * self._scale for v in q]

    def _measure(self) -> Feedback:
        raw = self._call("syncFeedback()", self.sdk.syncFeedback)
        q = _field(raw, _Q_KEYS)
        if q is None and not isinstance(raw, dict):
            q = raw
        try:
            q = np.asarray(q, dtype=float).reshape(-1) / self._scale
        except (TypeError, ValueError) as e:
            raise HardwareFault(f"vendor syncFeedback(): expected {N_JOINTS} joint angles, got {raw!r}",
                                kind="vendor_error") from e
        if q.shape != (N_JOINTS,) or not np.all(np.isfinite(q)):
            raise HardwareFault(f"vendor syncFeedback(): expected {N_JOINTS} finite joint angles in {self.units}, "
                                f"got {raw!r}", kind="vendor_error")
        now = time.monotonic() - self._t0
        qd = _field(raw, _QD_KEYS)
        if qd is not None:
            qd = np.asarray(qd, dtype=float).reshape(-1) / self._scale
        elif self._last is not None and now > self._last.time:
            qd = (q - self._last.q) / (now - self._last.time)
        else:
            qd = np.zeros(N_JOINTS)
        s = _field(raw, ("suction",)) if not isinstance(raw, (list, tuple, np.ndarray)) else None
        suction = self._suction if s is None else bool(s)
        fb = Feedback(time=now, q=q, qd=qd, suction=suction, gripping=None)
        self._last = fb
        return fb

    def connect(self) -> None:
        """``sdk.connect()`` if it exists, then read where the arm is; does nothing when connected."""
        if self._connected:
            return
        if callable(getattr(self.sdk, "connect", None)):
            self._call("connect()", self.sdk.connect)
        self._t0 = time.monotonic()
        self._last = None
        self._suction = False
        self._connected = True
        try:
            self._cmd = self._measure().q.copy()
        except BaseException as e:  # a failed connect leaves the adapter (and the SDK) closed
            try:
                self.close()
            except HardwareFault as again:
                e.add_note(f"closing the SDK after the failed connect failed too: {again}")
            raise
        self._pacer.reset()

    def close(self) -> None:
        if not self._connected:
            return
        self._connected = False
        for m in ("close", "disconnect"):
            if callable(getattr(self.sdk, m, None)):
                self._call(f"{m}()", getattr(self.sdk, m))
                break

    def read_feedback(self) -> Feedback:
        self.require_connected()
        return self._measure()

    def send_setpoint(self, q, suction: bool) -> None:
        self.require_connected()
        q = check_setpoint(self.arm, q)
        if self.move_style == "segment":
            self._call("move(q_from, q_to)", self.sdk.move, self._to_sdk(self._cmd), self._to_sdk(q))
        elif self.move_style == "segment_timed":
            self._call("move(q_from, q_to, duration)", self.sdk.move, self._to_sdk(self._cmd), self._to_sdk(q),
                       self.control_period)
        else:
            self._call("move(q_to)", self.sdk.move, self._to_sdk(q))
        self.moves += 1
        self._cmd = q.copy()
        if bool(suction) != self._suction:
            if self._suction_fn is None:
                raise HardwareFault(f"vendor {type(self.sdk).__name__}: the plan turns the suction "
                                    f"{'on' if suction else 'off'} but the SDK has no suction method "
                                    f"({', '.join(_SUCTION_METHODS)}); pass VendorRobot(..., suction=f)",
                                    kind="vendor_unsupported")
            self._call(f"suction({bool(suction)})", self._suction_fn, bool(suction))
            self._suction = bool(suction)

    def wait_tick(self) -> None:
        self.require_connected()
        if self.pace:
            self._pacer.wait()

    def stop(self) -> None:
        """Hold position: ``sdk.stop()`` if it exists, else move from the measured joints to themselves.

        The suction is never touched; does nothing when not connected.
        """
        if not self._connected:
            return
        if callable(getattr(self.sdk, "stop", None)):
            self._call("stop()", self.sdk.stop)
        else:
            q = self._measure().q
            q = np.clip(q, self.arm.q_min, self.arm.q_max)
            args = {"segment": (q, q), "segment_timed": (q, q, self.control_period), "target": (q,)}[self.move_style]
            self._call("move() to hold", self.sdk.move, *[self._to_sdk(a) if isinstance(a, np.ndarray) else a
                                                         for a in args])
            self._cmd = q.copy()

    def metadata(self) -> dict:
        return {"backend": self.name, "control_period": self.control_period, "sdk": type(self.sdk).__name__,
                "units": self.units, "move_style": self.move_style, "moves": self.moves}
