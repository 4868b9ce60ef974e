"""The PyBullet twin as a :class:`planner.robot.Robot`.

One control tick (``wait_tick``) runs ``control_period / physics_step``
physics steps; in each, every joint's servo computes its torque by the
profile's servo model (:mod:`twin.servo`, which compiles this loop per
profile: a duty-driven DC motor by default, or PD with a torque clip) and
applies it in TORQUE_CONTROL, PyBullet's own velocity motors being switched off (the
``ideal`` model, for causal controls, drives PyBullet's position motors instead). After the
steps the suction cup and the probes update once and the feedback for the
next :meth:`read_feedback` is built (with the profile's noise and latency).
"""
from __future__ import annotations

import math
import os
import tempfile
from collections import deque

import numpy as np

from planner.arm import DEFAULT_ARM, N_JOINTS, ArmModel
from planner.errors import InputError
from planner.robot import Feedback, Robot, check_setpoint

from . import native
from .engine import ServoEngine
from .accuracy import (ACCURACY, FAST_MASS_REUSE_RAD, FAST_PHYSICS_STEP, FAST_SOLVER_RESIDUAL, FULL_PHYSICS_STEP,
                       STATED_WITH_FAST, fast_physics_step, servo_lead)
from .bodies import build_scene
from .bullet import p
from .errors import ConfigError, TwinFault
from .fastfk import FastFK
from .gui import connect_gui, display_problem
from .metric_names import BLOCK_METRICS, RUN_METRICS, SUMMED_BLOCK_METRICS, metric_names  # noqa: F401
from .profile import ArmProfile, load_profile
from .scene import SceneDescription
from .suction import SuctionCup
from .urdf import CUP_LINK, arm_urdf

#: Contacts closer than this (m, negative = penetration) count as touching.
CONTACT_DISTANCE = 1e-4
#: A block-block contact whose normal is within this of horizontal (|n_z| below) is a side strike.
SIDE_NORMAL_Z = 0.5
#: Seconds after a release before a block's knock reference is taken (it settles first).
SETTLE_TIME = 0.3
#: A block that moved less than this (m, summed over x, y, z) since its last contact query is at rest.
MOVE_EPS = 2e-6
#: The command is at rest (rad/s): no joint commanded faster than this (1 deg/s, 1 % of the lab's
#: velocity limit). A definition, not a noise floor: at a stop of the plan (the lift point, the lay
#: point, a dwell) the commanded speed falls to ~0.01 deg/s, while moving it is tens of deg/s.
REST_SPEED = math.radians(1.0)

#: The names of :meth:`TwinRobot.metrics` (RUN_METRICS, SUMMED_BLOCK_METRICS, BLOCK_METRICS) live in
#: :mod:`twin.metric_names`, which loads without PyBullet.

#: Joint speed (rad/s) above which the physics is considered to have blown up.
QD_BLOWUP = 200.0


class TwinRobot(Robot):
    """The arm, scene and suction cup in PyBullet, driven like the real arm.

    ``profile``: an :class:`~twin.profile.ArmProfile`, a shipped profile name
    (``"nominal"``, ``"weak"``) or a TOML path. ``scene``: a
    :class:`~twin.scene.SceneDescription` (the lab layout by default).
    ``physics_step`` and ``control_period`` in seconds (the tick must be a
    whole number of steps; the physics step is 1 ms by default, and
    FAST_PHYSICS_STEP with ``accuracy="fast"``, which sets it: give one or the
    other). ``q0``: start joints (rest pose by default).
    ``gui``: open PyBullet's GUI instead of DIRECT. ``check_rates``: refuse
    (``TwinFault(kind="limit")``, a RobotFault that stops the run) a setpoint
    that moves a joint faster than its velocity limit, as the lab's checker
    did. A setpoint of the wrong shape, not finite or outside the position
    limits is an :class:`~planner.errors.InputError`, as on every backend.
    """

    name = "twin"

    def __init__(self, profile="nominal", scene: SceneDescription | None = None, arm: ArmModel = DEFAULT_ARM,
                 *, physics_step: float | None = None, control_period: float = 0.01, q0=None, gui: bool = False,
                 check_rates: bool = True, rate_tolerance: float = 0.02, accuracy: str = "full",
                 servo_engine: str | None = None):
        self.profile: ArmProfile = load_profile(profile)
        self.servo_engine, self._engine_asked = native.engine_for(servo_engine)
        self._engine = None  # connect() builds it
        if accuracy not in ACCURACY:
            raise ConfigError(f"TwinRobot(accuracy): expected one of {list(ACCURACY)}, got {accuracy!r}",
                              key="accuracy")
        self.accuracy = accuracy
        fast = accuracy == "fast"
        self._implicit = fast and self.profile.servo.model != "ideal"
        if fast and physics_step is not None and physics_step not in STATED_WITH_FAST:
            raise ConfigError(f"TwinRobot: accuracy 'fast' sets the physics step ({FAST_PHYSICS_STEP * 1000:g} ms); "
                              f"give accuracy or physics_step ({physics_step}), not both", key="physics_step")
        if physics_step is None or fast:
            physics_step = fast_physics_step(self.profile.servo.model) if fast else FULL_PHYSICS_STEP
        self.scene = scene if scene is not None else SceneDescription()
        if not isinstance(self.scene, SceneDescription):
            raise ConfigError(f"TwinRobot(scene): expected a SceneDescription, got {type(self.scene).__name__}")
        self.arm = arm
        if not (physics_step > 0 and control_period > 0):
            raise ConfigError(f"TwinRobot: physics_step ({physics_step}) and control_period ({control_period}) "
                              "must be > 0 s")
        n = control_period / physics_step
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ConfigError(f"TwinRobot: control_period {control_period} s must be a whole number of "
                              f"physics steps of {physics_step} s (got {n:.4f})")
        self.physics_step = float(physics_step)
        self.control_period = float(control_period)
        self.substeps = int(round(n))
        try:
            self.q0 = np.zeros(N_JOINTS) if q0 is None else check_setpoint(arm, q0).copy()
        except InputError as e:
            raise ConfigError(f"TwinRobot(q0): {e}") from e
        self.gui = bool(gui)
        if self.gui:
            problem = display_problem()
            if problem:  # refused here, before any work, as well as in connect_gui
                raise ConfigError(f"TwinRobot(gui=True): PyBullet's GUI needs a display: {problem}; run headless "
                                  "(without --gui), under a virtual display (xvfb-run), or look at the run "
                                  "afterwards with `rig view LOG`", key="gui")
        self.check_rates = bool(check_rates)
        self.rate_tolerance = float(rate_tolerance)
        self.cid = None

    # ------------------------------------------------------------------ lifecycle
    @property
    def connected(self) -> bool:
        return self.cid is not None

    def connect(self) -> None:
        """Start PyBullet and load the scene; does nothing when connected (``close()`` first to start afresh)."""
        if self.cid is not None:
            return
        cid = connect_gui(p, self.scene) if self.gui else p.connect(p.DIRECT)
        if cid < 0:
            raise TwinFault("twin: could not start PyBullet" + (" GUI (is there a display?)" if self.gui else ""),
                            kind="connect")
        self.cid = cid
        try:
            self._load(cid)
        except BaseException:
            self.close()
            raise

    def _load(self, cid: int) -> None:
        p.setGravity(0, 0, -self.scene.gravity, physicsClientId=cid)
        p.setTimeStep(self.physics_step, physicsClientId=cid)
        fd, path = tempfile.mkstemp(suffix=".urdf", prefix="twin_arm_")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(arm_urdf(self.arm, self.profile))
            self.arm_id = p.loadURDF(path, [0, 0, 0], useFixedBase=True,
                                     flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER,
                                     physicsClientId=cid)
        finally:
            os.unlink(path)
        self.bodies = build_scene(cid, self.scene)
        if self._implicit:  # the fast mode: a block at rest sleeps until it is touched or gripped; a looser solver
            for b in self.bodies.blocks:
                p.changeDynamics(b, -1, activationState=p.ACTIVATION_STATE_ENABLE_SLEEPING, physicsClientId=cid)
            p.setPhysicsEngineParameter(solverResidualThreshold=FAST_SOLVER_RESIDUAL, physicsClientId=cid)
        self._jidx = list(range(N_JOINTS))
        p.setJointMotorControlArray(self.arm_id, self._jidx, p.VELOCITY_CONTROL, forces=[0.0] * N_JOINTS,
                                    physicsClientId=cid)
        for link in range(-1, CUP_LINK + 1):
            p.changeDynamics(self.arm_id, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                             physicsClientId=cid)
        for link in (-1, 0):  # the fixed base and the column stand on the table
            p.setCollisionFilterPair(self.arm_id, self.bodies.table, link, -1, 0, physicsClientId=cid)
        for j in range(N_JOINTS):
            p.resetJointState(self.arm_id, j, float(self.q0[j]), 0.0, physicsClientId=cid)
        self._setup_state()

    def close(self) -> None:
        if self.cid is not None:
            try:
                p.disconnect(physicsClientId=self.cid)
            finally:
                self.cid = None

    def _fault(self, kind: str, text: str) -> TwinFault:
        return TwinFault(f"twin: {text}", kind=kind)

    def _setup_state(self) -> None:
        prof = self.profile
        sm = prof.servo_model()
        self._tm = sm["tau_max"]
        self._engine = ServoEngine(self.cid, self.arm_id, sm, cup_link=CUP_LINK, blocks=self.bodies.blocks,
                                   engine=self.servo_engine, asked=self._engine_asked,
                                   gui=self.gui, physics_step=self.physics_step, control_period=self.control_period,
                                   substeps=self.substeps, implicit=self._implicit,
                                   lead=servo_lead(self.physics_step) if self._implicit else 0.0,
                                   mass_reuse=FAST_MASS_REUSE_RAD)
        self._nosat = [0] * N_JOINTS
        self.t = 0.0
        self.ticks = 0
        self.steps = 0
        self._cmd = self.q0.tolist()
        self._cmd_suction = False
        self._cmd_changed = True
        self._fk = FastFK(self.arm)
        self._dq_max = (self.arm.v_max * (1 + self.rate_tolerance) * self.control_period).tolist()
        self._dq_least = min(self._dq_max)  # a tick that moves no joint further is within every joint's rate
        self._tau = [0.0] * N_JOINTS
        self._sat = [0] * N_JOINTS
        self._state = self._engine.state()  # (q, qd, cup frame, block poses): what the probes read
        self.events: list[dict] = []
        nb = len(self.bodies.blocks)
        self.cup = SuctionCup(self.cid, self.arm_id, CUP_LINK, self.bodies.blocks, prof.suction,
                              self.scene.block_size / 2, no_collide_links=(CUP_LINK - 1,), log=self._log,
                              sleeping=self._implicit)
        # probes
        self._block_ids = {b: k for k, b in enumerate(self.bodies.blocks)}
        self._supports = set(self.bodies.supports)
        self._walls = set(self.bodies.walls)
        self._knock_ref = [p.getBasePositionAndOrientation(b, physicsClientId=self.cid)[0]
                           for b in self.bodies.blocks]
        self._knock_ref_time = [0.0] * nb
        self._last_pos = [(math.inf,) * 3] * nb
        self._flags = [(0, 0, 0, 0, 0)] * nb
        self._still = [None] * nb  # a block at rest: (its pose's position, its probes) while neither changes
        self._knocked = [0.0] * nb
        self._drag_done = [0.0] * nb
        self._drag_open = [None] * nb     # [start_x, start_y, max_so_far] of an open episode on a support
        self._sag_carried = [math.nan] * nb   # max sag at a rest point of the command, block in free air
        self._speed_prev = self._speed = math.inf  # commanded joint speed (rad/s) of the last two ticks
        self._rest_cand = None            # (block, sag) of the last tick when the block hung in free air
        self._support_ticks = [0] * nb
        self._wall_ticks = [0] * nb
        self._bb_ticks = [0] * nb
        self._bb_side_ticks = [0] * nb
        self._arm_knock_ticks = [0] * nb
        self._sag_max = 0.0
        self._sag_steady_max = 0.0
        self._err_max = 0.0
        self._err_sq = 0.0
        self._sat_ticks = [0] * N_JOINTS
        self._stall_ticks = [0] * N_JOINTS
        self._stalled = [False] * N_JOINTS
        fbp = prof.feedback
        self._rng = np.random.default_rng(fbp.seed)
        self._noise_q = math.radians(fbp.noise_q_deg)
        self._noise_qd = math.radians(fbp.noise_qd_deg_s)
        self._noisy = bool(self._noise_q or self._noise_qd)
        self._latency = deque(maxlen=fbp.latency_ticks + 1)
        self._bkeys = [tuple(f"block{k + 1}_{n}" for n in ("x", "y", "z", "carried", "support_contact",
                                                           "wall_contact", "block_contact", "drag_mm",
                                                           "knocked_mm")) for k in range(nb)]
        self._cmd_pose = None
        self._prev_gripped = None
        self._release_sag = {}
        self._probe()

    def _log(self, t, kind, block, message):
        self.events.append({"time": round(t, 6), "kind": kind,
                            "block": None if block is None else block + 1, "message": message})

    # ------------------------------------------------------------------ Robot API
    def read_feedback(self) -> Feedback:
        self.require_connected()
        return self._latency[0]  # latency_ticks old once the buffer is full

    def send_setpoint(self, q, suction: bool) -> None:
        self.require_connected()
        q = check_setpoint(self.arm, q)  # InputError naming the joint and the limit (six float64 inside: as is)
        ql = q.tolist()  # per tick, six Python floats are cheaper than numpy calls on six numbers
        adq = [abs(a - b) for a, b in zip(ql, self._cmd)]
        top = max(adq)  # once per tick: the rest-point probe and the rate check share it
        self._rest_point(top / self.control_period)
        if self.check_rates and top > self._dq_least:
            for j, (d, most) in enumerate(zip(adq, self._dq_max)):
                if d > most:
                    raise TwinFault(f"twin: setpoint moves joint{j + 1} at {math.degrees(d / self.control_period):.1f} "
                                    f"deg/s, over its limit {math.degrees(self.arm.v_max[j]):.0f} deg/s (from "
                                    f"{math.degrees(self._cmd[j]):.2f} to {math.degrees(ql[j]):.2f} deg in one "
                                    f"{self.control_period * 1000:.0f} ms tick)", kind="limit")
        self._cmd_changed = top > 0.0
        if self._cmd_changed:
            self._cmd = ql
        self._cmd_suction = bool(suction)

    def _hang(self, pose) -> float:
        """How far (m) the seal point of the carried block, at ``pose`` (position, quaternion), is below the
        commanded suction point."""
        pos, orn = pose
        R = p.getMatrixFromQuaternion(orn)
        g = self.cup.grip_point
        z = pos[2] + R[6] * g[0] + R[7] * g[1] + R[8] * g[2]
        return self._cmd_pose[2] - z

    def _rest_point(self, speed_next: float) -> None:
        """Was the last tick a rest point of the command (a local minimum of the commanded joint speed,
        at most REST_SPEED) with a block hanging in free air? Then its sag counts as carried sag."""
        s = self._speed
        cand = self._rest_cand
        if cand is not None and s <= REST_SPEED and s <= self._speed_prev and s < speed_next:
            k, sag = cand
            if not sag <= self._sag_carried[k]:  # NaN (none yet) or larger
                self._sag_carried[k] = sag
        self._speed_prev, self._speed = s, speed_next

    def wait_tick(self) -> None:
        self.require_connected()
        *self._state, self._tau, sat = self._engine.tick(self._cmd)
        self._sat = [(sat >> j) & 1 for j in range(N_JOINTS)] if sat else self._nosat
        self.steps += self.substeps
        self.ticks += 1
        self.t = self.ticks * self.control_period
        self._probe()

    def stop(self) -> None:
        """Hold where the arm is now (the measured joints); the suction is left as it is. No-op when closed."""
        if self.cid is None:
            return
        q = np.array(self._state[0])
        self._cmd = np.clip(q, self.arm.q_min, self.arm.q_max).tolist()
        self._cmd_changed = True
        self._engine.hold()
        self._log(self.t, "stop", None, "stop: holding the measured position, suction unchanged")

    def metadata(self) -> dict:
        pr = self.profile
        return {"backend": self.name, "control_period": self.control_period, "physics_step": self.physics_step,
                "accuracy": self.accuracy,
                **(self._engine.metadata() if self._engine is not None else
                   {"servo_engine": "python", "servo_engine_why_python": "the twin is not connected"}),
                "profile": pr.name, "profile_source": pr.source, "profile_values": pr.to_dict(),
                "scene": {k: v for k, v in vars(self.scene).items()}, "arm": self.arm.name,
                "pybullet_api_version": p.getAPIVersion(), "numpy": np.__version__}

    # ------------------------------------------------------------------ probes
    def _probe(self) -> None:
        """After a tick: update the cup and every probe, and queue the feedback the tick produced.

        In order: the blow-up check, the cup (suction, tracking error, sag,
        saturation), each block (contacts, drag, knocks), then the feedback
        (noise, latency). Called once per control tick, so it is kept lean.
        """
        q, qd, frame, poses = self._state
        for v in qd:
            if not (abs(v) < QD_BLOWUP):
                raise TwinFault(f"twin: physics blew up at t={self.t:.3f} s (joint speeds {qd}); lower "
                                "physics_step or the servo gains", kind="physics")
        # every block's pose, read once (by the engine): nothing moves until the next step (the grip and the bellows
        # move constraints, not bodies)
        extra = self._probe_cup(q, frame, poses)
        carried = self.cup.gripped
        for k, b in enumerate(self.bodies.blocks):
            self._probe_block(k, b, poses[k][0], carried == k, extra)
        if carried is not None:  # the bellows follow a block that friction holds (see SuctionCup.follow)
            sup, _, bb, _, _ = self._flags[carried]
            self.cup.follow(bool(sup or bb), self._cup_pos, self._cup_R, self.control_period, poses[carried])
        # a block that touches nothing but the cup hangs in free air: how low it hangs is carried sag
        self._rest_cand = (carried, self._hang(poses[carried])) \
            if carried is not None and not any(self._flags[carried]) else None
        self._push_feedback(q, qd, carried, extra)

    def _probe_cup(self, q, frame, poses) -> dict:
        """Update the suction cup (its link's frame ``(position, quaternion)``, the blocks at ``poses``) and the
        cup-error statistics; the tick's extra probes of the cup and servos."""
        cx, cy, cz = frame[0]
        Rm = p.getMatrixFromQuaternion(frame[1])  # row-major 3x3
        if self._cmd_changed:
            self._cmd_pose = self._fk(self._cmd)
        t = self.t
        cup = self.cup
        if self._cmd_suction or cup.vacuum or cup.commanded:
            self._cup_pos, self._cup_R = np.array((cx, cy, cz)), np.array(Rm).reshape(3, 3)
            cup.update(t, self._cmd_suction, self._cup_pos, self._cup_R, poses)
        err, sag, tilt = self._cup_error(cx, cy, cz, Rm)
        if self._prev_gripped is not None and cup.gripped is None and self.events[-1]["kind"] == "release":
            self._release_sag[self._prev_gripped] = sag  # where the cup was when it let go
        self._prev_gripped = cup.gripped
        sat = self._sat
        if any(sat) or any(self._stall_ticks):
            self._track_saturation(t, q, sat)
        tau = self._tau
        carried = cup.gripped
        # the suction point itself is not repeated here: the log has it from FK of q and q_cmd
        return {"cup_err_mm": err * 1000, "sag_mm": sag * 1000, "cup_tilt_err_deg": tilt,
                "suction_vacuum": 1.0 if cup.vacuum else 0.0,
                "gripped_block": 0.0 if carried is None else float(carried + 1), "grip_lost": float(cup.lost),
                "tau1": tau[0], "tau2": tau[1], "tau3": tau[2], "tau4": tau[3], "tau5": tau[4], "tau6": tau[5],
                "sat1": float(sat[0]), "sat2": float(sat[1]), "sat3": float(sat[2]), "sat4": float(sat[3]),
                "sat5": float(sat[4]), "sat6": float(sat[5])}

    def _cup_error(self, cx, cy, cz, Rm):
        """The cup point's distance from the commanded one, its sag (m) and its axis tilt (deg); keeps the maxima."""
        kx, ky, kz, zx, zy, zz = self._cmd_pose
        dx, dy, sag = kx - cx, ky - cy, kz - cz
        err = math.sqrt(dx * dx + dy * dy + sag * sag)
        cosz = zx * Rm[2] + zy * Rm[5] + zz * Rm[8]
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, cosz))))
        if self.ticks > 0:
            if err > self._err_max:
                self._err_max = err
            self._err_sq += err * err
            if sag > self._sag_max:
                self._sag_max = sag
            if not self._cmd_changed and sag > self._sag_steady_max:
                self._sag_steady_max = sag
        return err, sag, tilt

    def _probe_block(self, k: int, b: int, pos, is_carried: bool, extra: dict) -> None:
        """Block ``k`` (body ``b``, its centre at ``pos``): its contacts, drag and knock tracking, and its extra
        probes."""
        still = self._still[k]
        if still is not None and not is_carried and pos == still[0]:
            # where it was last tick, not carried, its knock reference settled: the same contacts, knock and probes
            # as then (PyBullet has it asleep: the fast mode); only the contact tick counts go on
            _, wall, bb, side, armc = self._flags[k]
            self._count_contacts(k, wall, bb, side)
            self._arm_knock_ticks[k] += armc  # what _track_resting counts
            extra.update(still[1])
            return
        t = self.t
        px, py, pz = pos
        last = self._last_pos[k]
        before = self._flags[k]
        if is_carried or abs(px - last[0]) + abs(py - last[1]) + abs(pz - last[2]) > MOVE_EPS \
                or t <= self._knock_ref_time[k]:
            self._flags[k] = self._block_contacts(b)
            self._last_pos[k] = pos
        # else: a block at rest keeps its contacts (the query is skipped)
        sup, wall, bb, side, armc = self._flags[k]
        if side and not before[3]:
            if is_carried:
                self._log(t, "strike", k, f"block{k + 1}, carried, strikes a block from the side")
            else:
                self._log(t, "knock", k, f"block{k + 1}, at rest, is hit from the side by a block")
        if armc and not before[4] and not is_carried:
            self._log(t, "knock", k, f"block{k + 1}, at rest, is hit by the arm")
        if is_carried:
            self._track_carried(k, px, py, sup)
        else:
            self._track_resting(k, pos, armc)
        self._count_contacts(k, wall, bb, side)
        kx_, ky_, kz_, kc, ks, kw, kb, kd_, kk = self._bkeys[k]
        mine = {kx_: px, ky_: py, kz_: pz, kc: 1.0 if is_carried else 0.0, ks: 1.0 if (sup and is_carried) else 0.0,
                kw: float(wall), kb: float(bb), kd_: self._drag_mm(k) * 1000, kk: self._knocked[k] * 1000}
        extra.update(mine)
        # the next tick takes the short way above if the block is still here: nothing below would change then
        self._still[k] = None if is_carried or t <= self._knock_ref_time[k] else (pos, mine)

    def _count_contacts(self, k: int, wall: int, bb: int, side: int) -> None:
        """One tick of block ``k``'s contact counts (flags 0 or 1): a wall, a block, a block from the side."""
        self._wall_ticks[k] += wall
        self._bb_ticks[k] += bb
        self._bb_side_ticks[k] += bb & side

    def _block_contacts(self, b: int) -> tuple:
        """Contact flags of body ``b``: (support, wall, block, block side strike, arm other than the cup)."""
        supports, walls, blocks_ids, arm_id = self._supports, self._walls, self._block_ids, self.arm_id
        sup = wall = bb = side = armc = 0
        for c in p.getContactPoints(bodyA=b, physicsClientId=self.cid):
            if c[8] > CONTACT_DISTANCE:
                continue
            other = c[2]
            if other in supports:
                sup = 1
            elif other in walls:
                wall = 1
            elif other in blocks_ids:
                bb = 1
                if abs(c[7][2]) < SIDE_NORMAL_Z:
                    side = 1
            elif other == arm_id and c[4] != CUP_LINK:  # the cup seated on a block is no knock
                armc = 1
        return sup, wall, bb, side, armc

    def _track_carried(self, k: int, px: float, py: float, sup: int) -> None:
        """A carried block: open, extend or close its episode on a support (how far it slid there: drag)."""
        self._knock_ref_time[k] = self.t + SETTLE_TIME
        ep = self._drag_open[k]
        if sup:
            self._support_ticks[k] += 1
            if ep is None:
                self._drag_open[k] = [px, py, 0.0]
            else:
                d = math.hypot(px - ep[0], py - ep[1])
                if d > ep[2]:
                    ep[2] = d
        elif ep is not None:
            self._close_drag(k, ep)

    def _track_resting(self, k: int, pos, armc: int) -> None:
        """A block not carried: close a drag episode, settle its reference, then measure how far it was knocked."""
        ep = self._drag_open[k]
        if ep is not None:
            self._close_drag(k, ep)
        if self.t < self._knock_ref_time[k]:
            self._knock_ref[k] = pos
        else:
            r = self._knock_ref[k]
            d = math.sqrt((pos[0] - r[0]) ** 2 + (pos[1] - r[1]) ** 2 + (pos[2] - r[2]) ** 2)
            if d > self._knocked[k]:
                self._knocked[k] = d
        if armc:
            self._arm_knock_ticks[k] += 1

    def _push_feedback(self, q, qd, carried, extra: dict) -> None:
        """Queue this tick's feedback (with the profile's noise) behind the profile's latency."""
        if self._noisy:
            qm = np.array(q) + self._rng.normal(0.0, self._noise_q, N_JOINTS)
            qdm = np.array(qd) + self._rng.normal(0.0, self._noise_qd, N_JOINTS)
        else:
            qm, qdm = np.array(q), np.array(qd)
        faults = tuple(f"stall_joint{j + 1}" for j in range(N_JOINTS) if self._stalled[j]) \
            if True in self._stalled else ()
        self._latency.append(Feedback(time=self.t, q=qm, qd=qdm, suction=self.cup.vacuum,
                                      gripping=carried is not None, faults=faults, extra=extra))

    def _track_saturation(self, t, q, sat) -> None:
        for j in range(N_JOINTS):
            if sat[j]:
                self._sat_ticks[j] += 1
                self._stall_ticks[j] += 1
                if self._stall_ticks[j] * self.control_period >= 0.5 and not self._stalled[j]:
                    self._stalled[j] = True
                    self._log(t, "stall", None, f"joint{j + 1} saturated at tau_max = {self._tm[j]} N m for 0.5 s "
                                                f"(error {math.degrees(self._cmd[j] - q[j]):.2f} deg): stalled")
            else:
                self._stall_ticks[j] = 0
                self._stalled[j] = False

    def _close_drag(self, k, ep) -> None:
        """End a carried-block-on-a-support episode: the farthest it slid from where it was is drag."""
        self._drag_done[k] += ep[2]
        self._drag_open[k] = None

    def _drag_mm(self, k) -> float:
        """Drag of block ``k`` so far (m, despite the name): every closed episode and the open one."""
        ep = self._drag_open[k]
        return self._drag_done[k] + (ep[2] if ep is not None else 0.0)

    # ------------------------------------------------------------------ results
    def block_poses(self) -> np.ndarray:
        """Current block poses ``(n_blocks, 7)``: x, y, z, qx, qy, qz, qw."""
        self.require_connected()
        out = []
        for b in self.bodies.blocks:
            pos, quat = p.getBasePositionAndOrientation(b, physicsClientId=self.cid)
            out.append([*pos, *quat])
        return np.array(out)

    #: Every name :meth:`metrics` returns for a scene of ``n_blocks`` blocks (see :mod:`twin.metric_names`).
    metric_names = staticmethod(metric_names)

    def metrics(self) -> dict:
        """Summary of the run so far (flat ``name -> float``, lengths in mm); see ``docs/twin.md``."""
        self.require_connected()
        m = {"sim_time_s": self.t, "ticks": float(self.ticks), "physics_steps": float(self.steps),
             "sag_mm_max": self._sag_max * 1000, "sag_mm_steady_max": self._sag_steady_max * 1000,
             "cup_err_mm_max": self._err_max * 1000,
             "cup_err_mm_rms": math.sqrt(self._err_sq / max(self.ticks, 1)) * 1000,
             "grips": float(self.cup.grips), "grip_lost": float(self.cup.lost),
             "suction_misses": float(self.cup.misses),
             "stall_events": float(sum(e["kind"] == "stall" for e in self.events))}
        for j in range(N_JOINTS):
            m[f"saturated_s_joint{j + 1}"] = self._sat_ticks[j] * self.control_period
        poses = self.block_poses()
        tot = dict.fromkeys(SUMMED_BLOCK_METRICS, 0.0)
        for k in range(len(self.bodies.blocks)):
            n = f"_block{k + 1}"
            goal = self.scene.goal(k)
            pos = poses[k, :3]
            R = np.array(p.getMatrixFromQuaternion(poses[k, 3:].tolist())).reshape(3, 3)
            up = float(np.max(np.abs(R[2, :])))
            vals = {"drag_mm": self._drag_mm(k) * 1000,
                    "support_contact_carried_ticks": float(self._support_ticks[k]),
                    "wall_contact_ticks": float(self._wall_ticks[k]),
                    "block_contact_ticks": float(self._bb_ticks[k]),
                    "block_strike_ticks": float(self._bb_side_ticks[k])}
            for key, v in vals.items():
                m[key + n] = v
                tot[key] += v
            m["place_err_mm" + n] = float(np.hypot(*(pos[:2] - goal[:2]))) * 1000
            m["place_dz_mm" + n] = float(pos[2] - goal[2]) * 1000
            m["place_err3d_mm" + n] = float(np.linalg.norm(pos - goal)) * 1000
            m["tilt_deg" + n] = math.degrees(math.acos(min(1.0, up)))
            m["knocked_mm" + n] = self._knocked[k] * 1000
            m["arm_contact_ticks" + n] = float(self._arm_knock_ticks[k])
            m["grip_offset_mm" + n] = self.cup.grip_offset_mm.get(k, float("nan"))
            m["sag_mm_at_release" + n] = self._release_sag.get(k, float("nan")) * 1000
            m["sag_carried_mm" + n] = self._sag_carried[k] * 1000
        m.update(tot)
        carried = [v for v in self._sag_carried if not math.isnan(v)]
        m["sag_carried_mm_max"] = max(carried) * 1000 if carried else math.nan
        m["block_contact_ticks"] /= 2.0  # each block-block contact is seen from both blocks
        return m

    def snapshot(self, path, width: int = 640, height: int = 480, *, target=(-0.05, 0.05, 0.25),
                 distance: float = 1.3, yaw: float = 140.0, pitch: float = -30.0) -> str:
        """Write a PNG of the scene with the tiny (software) renderer; no display needed. Returns the path."""
        self.require_connected()
        from .snapshot import render_png

        return render_png(self.cid, path, width, height, target, distance, yaw, pitch)
