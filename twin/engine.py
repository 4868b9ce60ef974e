"""One twin's servo as it steps a control tick: in the engine (:mod:`twin.native`) or in Python (:mod:`twin.servo`).

:class:`ServoEngine` compiles the Python servo and runs the plugin where it
can (``docs/twin.md``, "The servo in the engine"); either way
``tick(cmd)`` steps one control tick and gives the state after it (the
joints, the cup link's frame, the blocks' poses), the servo output of its
last physics step and its saturation bits. The run is the same, to the last
bit.
"""
from __future__ import annotations

from itertools import chain

from planner.arm import N_JOINTS

from . import native
from .bullet import p
from .native import CUP_QUAT, CUP_XYZ, POSES, QD, SAT, Q
from .servo import compile_servo


class ServoEngine:
    """The servo of the arm ``arm_id`` in client ``cid`` (``servo``: the profile's ``servo_model()``), and the state
    the probes read after a tick: the arm's link ``cup_link`` and the bodies ``blocks``.

    ``engine`` and ``asked`` are :func:`twin.native.engine_for`'s; ``implicit``: the fast mode's step, the position
    error ``lead`` ahead and the arm's mass matrix read again once a joint has moved ``mass_reuse`` (rad).
    ``native`` is the plugin (None where the Python servo runs, ``why_python`` then says why); ``python`` the compiled
    Python servo, built either way (its ``source`` is the formula as it runs)."""

    def __init__(self, cid: int, arm_id: int, servo: dict, *, cup_link: int, blocks, engine: str, asked: str,
                 gui: bool, physics_step: float, control_period: float, substeps: int, implicit: bool, lead: float,
                 mass_reuse: float):
        self.cid, self.arm_id, self.substeps, self.mass_reuse = cid, arm_id, substeps, mass_reuse
        self.cup_link, self.blocks = cup_link, list(blocks)
        self._joints = list(range(N_JOINTS))
        self._st = None  # the Python servo's input: the joint states (state() reads them)
        self._mass_q = self._mass_M = None
        self.python = compile_servo(**servo, physics_step=physics_step, mass=self.mass if implicit else None,
                                    lead=lead)
        self._mode = p.POSITION_CONTROL if self.python.position_control else p.TORQUE_CONTROL
        self.native, self.why_python = None, asked
        if engine == "python":
            return
        self.why_python = native.unavailable(servo, gui=gui, control_period=control_period, substeps=substeps,
                                             physics_step=physics_step, n_blocks=len(self.blocks))
        if self.why_python is None:
            try:
                self.native = native.NativeServo(cid, arm_id, servo, control_period=control_period, substeps=substeps,
                                                 physics_step=physics_step, cup_link=cup_link, blocks=self.blocks,
                                                 implicit=implicit, lead=lead, mass_reuse=mass_reuse)
                self._at = [(a, a + 3, a + 7) for a in range(POSES, POSES + 7 * len(self.blocks), 7)]
            except native.NativeUnavailable as e:
                self.why_python = e.detail
        if self.native is None and engine == "native":
            raise native.NativeUnavailable(f"{asked}: {self.why_python}", key="servo_engine")

    def mass(self, st) -> tuple:
        """The arm's mass matrix at the joint states ``st``, row-major (the Python servo's fast step): the one
        computed last (the same object) while no joint has moved ``mass_reuse`` from where it was computed."""
        q = [s[0] for s in st]
        mq = self._mass_q
        if mq is not None and max(abs(a - b) for a, b in zip(q, mq)) < self.mass_reuse:
            return self._mass_M
        self._mass_q = q
        self._mass_M = tuple(chain.from_iterable(p.calculateMassMatrix(self.arm_id, q, physicsClientId=self.cid)))
        return self._mass_M

    def tick(self, cmd) -> tuple:
        """One control tick on the command ``cmd``: ``(q, qd, cup, poses, u, sat)`` after it (see :meth:`state`)."""
        if self.native is not None:  # the servo in the engine: one call steps the tick and reads the state after it
            v = self.native.tick(cmd)  # u, sat, the tick, q, qd, the cup's frame, the poses (native.NOUT)
            return v[Q], v[QD], (v[CUP_XYZ], v[CUP_QUAT]), [(v[a:b], v[b:c]) for a, b, c in self._at], v[:SAT], \
                int(v[SAT])
        self._st, u, sat = self.python(self.substeps, self._st, cmd, p.getJointStates, p.setJointMotorControlArray,
                                       p.stepSimulation, self.arm_id, self._joints, self._mode, self.cid)
        return (*self._read(self._st), u, sat)

    def state(self) -> tuple:
        """``(q, qd, cup, poses)`` now: the joint angles and speeds, the cup link's frame ``(position, quaternion)``
        and each block's ``(position, quaternion)``."""
        self._st = p.getJointStates(self.arm_id, self._joints, physicsClientId=self.cid)
        return self._read(self._st)

    def _read(self, st) -> tuple:
        """:meth:`state` with the joint states ``st`` (``getJointStates``'), through PyBullet's calls."""
        cid = self.cid
        ls = p.getLinkState(self.arm_id, self.cup_link, computeForwardKinematics=1, physicsClientId=cid)
        return ([s[0] for s in st], [s[1] for s in st], (ls[4], ls[5]),
                [p.getBasePositionAndOrientation(b, physicsClientId=cid) for b in self.blocks])

    def hold(self) -> None:
        """The arm is to hold where it is (a stop): the ideal control's ramp starts from there, not its last command."""
        reset = getattr(self.python, "reset", None)
        if reset is not None:
            reset()

    def metadata(self) -> dict:
        """Which servo ran (``servo_engine``), and why not the plugin, or how many of its torques were an ulp off."""
        if self.native is None:
            return {"servo_engine": "python", "servo_engine_why_python": self.why_python}
        return {"servo_engine": "native",
                **({"servo_engine_inexact_torques": self.native.inexact} if self.native.inexact else {})}
