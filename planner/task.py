"""The pick-slot-place task and the plan built from it.

Per block, the seed's seven states ``q0 -> start -> lift -> A => B -> lay ->
end`` become labelled segments (durations in seconds, by key):

=======================  ===========  =========================================
segments (default)        duration key what they are
=======================  ===========  =========================================
``q0->lift``,             to_start     quintic to above the block, then a
``lift->start``                        vertical line down onto it (``approach``)
``grip``                  grip         dwell on the block, suction on
``start->lift``,          to_a         vertical line up, then a quintic that
``lift->A``                            ends with the line's velocity at A
``A=>B``                  line         straight line through IK, cup held down
``B->lay``, ``lay->end``  to_end       quintic from B's velocity to above the
                                       place, then a vertical line down
``release``               release      dwell, suction off
``end->lay``, ``lay->q0`` to_q0        vertical line up, quintic home
=======================  ===========  =========================================

Each vertical leg takes ``leg_time`` of its arrow's duration. Without a lift
point the pick side is ``q0->start`` and ``start->A`` (quintics), without a
lay point the place side ``B->end`` and ``end->q0``. ``via_path = "via"``
(two quintics joined C2 at the point) or ``"seed3"`` (the seed's one
three-point quintic) make each arrow through a point one segment instead:
``q0->lift->start``, ``start->lift->A``, ``B->lay->end``, ``end->lay->q0``.

The defaults are the seed's fixed plan on the default scene of ``arm.md``;
every waypoint and path option can be switched off to reproduce a failure.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .arm import DEFAULT_ARM, N_JOINTS, ArmModel
from .errors import IKError, InputError, PlanError
from .ik import solve_chain
from .limits import check_limits, raise_if_violated
from .trajectory import CartesianLine, Dwell, Quintic, SeedThreePoint, ViaQuintic

DURATION_KEYS = ("to_start", "grip", "to_a", "line", "to_end", "release", "to_q0")
VIA_PATHS = ("vertical", "via", "seed3")
LINE_ENDS = ("velocity", "rest")
BOUNDARY_METHODS = ("jacobian", "difference")

DEFAULT_DURATIONS = {"to_start": 3.0, "grip": 0.5, "to_a": 3.0, "line": 3.0, "to_end": 3.5,
                     "release": 0.5, "to_q0": 5.0}
#: Bounds on the sizes a task may ask for, checked before anything is allocated: seconds of one
#: arrow (or vertical leg), IK samples of the line, blocks. A plan of the largest task is a few
#: million samples, not a few terabytes.
MIN_DURATION_S, MAX_DURATION_S = 0.02, 600.0
MAX_LINE_SAMPLES = 100_000
MAX_BLOCKS = 20


@dataclass(frozen=True)
class Task:
    """What the arm must do, in metres, radians and seconds.

    ``picks``: ``(x, y)`` of each block's centre where the cup picks it, in
    the order they are moved; ``pick_z``: height of the cup point on a block
    top. ``place_xy``/``place_z``: where the first block's top ends; each next
    block stacks ``block_size`` higher. ``slot_a``/``slot_b``: the line's ends
    (cup point). ``cup_rpy``: cup orientation (X-Y'-Z' Euler) everywhere.
    ``lift``/``lay``: use the waypoints ``lift_height`` above the pick and
    ``lay_height`` above the place; ``True``/``False`` for every block, or one
    flag per block (``lay = (True, False)``: only block 2 without it).
    ``approach``: come down onto the pick through the lift point (where there
    is one), so the cup meets the block straight from above.
    ``retreat``: go home through the lay point (where there is one).
    ``via_path``: ``"via"`` (two quintics, C2) or ``"seed3"`` (the seed's single
    three-point quintic) for the arrows through lift and lay; ``via_fraction``
    is the via time over the arrow's duration. ``line_ends``: ``"velocity"``
    (fix 3.1: enter and leave the line at its speed) or ``"rest"``;
    ``place_yaw``: the cup's ``rz`` at the lay and end points (a cube looks
    the same turned by 90 deg; the default keeps joint 6 well inside its
    range at the pad, where ``rz = -pi/2`` would put it at 176 deg);
    ``via_fraction``: None (default) times the via point by the share of
    joint travel before it, clipped to [0.25, 0.75]; ``leg_time``: seconds of
    each vertical leg (``via_path = "vertical"``), taken from its arrow's
    duration;
    ``boundary_velocity``: ``"jacobian"`` or the seed's ``"difference"``.
    """

    q0: tuple = (0.0,) * N_JOINTS
    picks: tuple = ((0.40, 0.12), (0.40, -0.12))
    pick_z: float = 0.15
    place_xy: tuple = (-0.35, 0.0)
    place_z: float = 0.20
    block_size: float = 0.05
    slot_a: tuple = (0.15, 0.35, 0.20)
    slot_b: tuple = (-0.15, 0.35, 0.20)
    cup_rpy: tuple = (np.pi, 0.0, -np.pi / 2)
    place_yaw: float = -np.pi
    lift: bool | tuple = True
    lift_height: float = 0.05
    lay: bool | tuple = True
    lay_height: float = 0.04
    retreat: bool = True
    approach: bool = True
    via_path: str = "vertical"
    via_fraction: float | None = None
    leg_time: float = 1.0
    line_ends: str = "velocity"
    boundary_velocity: str = "jacobian"
    line_samples: int = 1000
    durations: dict = field(default_factory=lambda: dict(DEFAULT_DURATIONS))

    def __post_init__(self):
        bad = set(self.durations) - set(DURATION_KEYS)
        if bad:
            raise InputError.of_field("Task", "durations",
                                      f"unknown key(s) {sorted(bad)}; expected {list(DURATION_KEYS)}")
        merged = dict(DEFAULT_DURATIONS)
        merged.update(self.durations)
        for k, v in merged.items():
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError.of_field("Task", f"durations.{k}", f"expected a positive number of seconds, got {v!r}")
            if not MIN_DURATION_S <= v <= MAX_DURATION_S:
                raise InputError.of_field("Task", f"durations.{k}", f"expected between {MIN_DURATION_S:g} and "
                                                                    f"{MAX_DURATION_S:g} s, got {float(v):g} s")
        object.__setattr__(self, "durations", merged)
        for name, allowed in (("via_path", VIA_PATHS), ("line_ends", LINE_ENDS),
                              ("boundary_velocity", BOUNDARY_METHODS)):
            if getattr(self, name) not in allowed:
                raise InputError.of_field("Task", name, f"expected one of {list(allowed)}, got {getattr(self, name)!r}")
        if self.via_fraction is not None and not 0 < self.via_fraction < 1:
            raise InputError.of_field("Task", "via_fraction", f"expected a number in (0, 1), got {self.via_fraction}")
        if len(self.picks) == 0:
            raise InputError.of_field("Task", "picks", "need at least one block to move")
        if len(self.picks) > MAX_BLOCKS:
            raise InputError.of_field("Task", "picks", f"at most {MAX_BLOCKS} blocks, got {len(self.picks)}")
        for i, p in enumerate(self.picks):
            if len(p) != 2:
                raise InputError.of_field("Task", f"picks[{i}]", f"expected (x, y), got {p!r}")
        for name in ("lift_height", "lay_height", "block_size"):
            if not getattr(self, name) > 0:
                raise InputError.of_field("Task", name,
                                          f"expected a positive length in metres, got {getattr(self, name)}")
        if not MIN_DURATION_S <= self.leg_time <= MAX_DURATION_S:
            raise InputError.of_field("Task", "leg_time", f"expected between {MIN_DURATION_S:g} and "
                                                          f"{MAX_DURATION_S:g} s, got {self.leg_time:g} s")
        for name in ("lift", "lay"):
            v = getattr(self, name)
            if isinstance(v, (list, tuple)):
                if len(v) != len(self.picks) or not all(isinstance(x, bool) for x in v):
                    raise InputError.of_field("Task", name, f"expected true/false or one flag per block "
                                                            f"({len(self.picks)} blocks), got {v!r}")
                object.__setattr__(self, name, tuple(v))
            elif not isinstance(v, bool):
                raise InputError.of_field("Task", name, f"expected true/false or one flag per block, got {v!r}")
        if not 2 <= int(self.line_samples) <= MAX_LINE_SAMPLES:
            raise InputError.of_field("Task", "line_samples",
                                      f"expected between 2 and {MAX_LINE_SAMPLES}, got {self.line_samples}")

    def uses(self, waypoint: str, block: int) -> bool:
        """Whether ``waypoint`` (``"lift"`` or ``"lay"``) is used for ``block`` (1-based)."""
        v = getattr(self, waypoint)
        return v[block - 1] if isinstance(v, tuple) else v

    def replace(self, **changes) -> "Task":
        """A copy with some fields changed (``durations`` merges with the current ones)."""
        if "durations" in changes:
            changes["durations"] = {**self.durations, **changes["durations"]}
        return dataclasses.replace(self, **changes)

    def pose(self, xyz, yaw: float | None = None) -> np.ndarray:
        """Cup pose ``[x, y, z, rx, ry, rz]`` at ``xyz`` with the task's cup orientation.

        ``yaw`` replaces ``rz`` (used at the place).
        """
        rpy = np.asarray(self.cup_rpy, dtype=float).copy()
        if yaw is not None:
            rpy[2] = yaw
        return np.concatenate([np.asarray(xyz, dtype=float), rpy])


def default_task() -> Task:
    """The seed's fixed plan on the lab's default scene."""
    return Task()


@dataclass
class Segment:
    """One labelled piece of the plan: ``traj`` runs from ``t0`` for ``traj.duration``."""

    name: str
    block: int
    traj: object
    suction: bool
    t0: float = 0.0

    @property
    def duration(self) -> float:
        return self.traj.duration

    @property
    def t1(self) -> float:
        return self.t0 + self.traj.duration

    @property
    def kind(self) -> str:
        return self.traj.kind


@dataclass
class Samples:
    """The plan sampled at a fixed control period.

    ``t`` ``(K,)``; ``q``, ``qd``, ``qdd`` ``(K, 6)`` (rad, rad/s, rad/s^2,
    analytic); ``suction`` ``(K,)`` bool; ``segment`` ``(K,)`` index into
    ``segment_names``; ``block`` ``(K,)`` 1-based block number.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    suction: np.ndarray
    segment: np.ndarray
    block: np.ndarray
    segment_names: list
    control_period: float

    ARRAYS = ("t", "q", "qd", "qdd", "suction", "segment", "block")

    def __len__(self) -> int:
        return self.t.size

    @property
    def labels(self) -> np.ndarray:
        """Segment name per sample, ``(K,)`` of str."""
        return np.asarray(self.segment_names, dtype=object)[self.segment]


@dataclass
class Plan:
    """The labelled segments for every block, back to back, and the waypoints they join."""

    segments: list
    waypoints: list  # per block: {"q0": q, "start": q, "lift": q, "A": q, "B": q, "lay": q, "end": q}
    task: Task
    arm: ArmModel
    lines: list  # the CartesianLine of each block
    #: the last sampling and what it was of (the period and the segments), so the sampling the limit
    #: check of build_plan did is not done again by the caller that runs the plan at the same period
    _sampled: tuple = field(default=(None, None, None), repr=False, compare=False)

    @property
    def duration(self) -> float:
        return self.segments[-1].t1

    def sample(self, control_period: float = 0.01) -> Samples:
        """Sample every segment at ``control_period`` seconds (last sample at the very end).

        Each call returns arrays of its own (a caller may change them); sampling the same plan at the
        same period again copies the last sampling rather than evaluating every segment again (a
        segment changed, added or replaced since is sampled anew; a trajectory object is taken as
        it was built).
        """
        dt = float(control_period)
        if not (np.isfinite(dt) and dt > 0):
            raise InputError(f"Plan.sample(control_period): must be > 0 s, got {control_period}")
        # what each segment is (its trajectory by identity: held, so its id is not reused)
        key = [(s.name, s.block, s.traj, s.suction, s.t0) for s in self.segments]
        last_dt, last_key, last = self._sampled
        if last_dt == dt and last_key == key:
            return dataclasses.replace(last, **{k: getattr(last, k).copy() for k in Samples.ARRAYS},
                                       segment_names=list(last.segment_names))
        samples = self._evaluate(dt)
        self._sampled = (dt, key, dataclasses.replace(
            samples, **{k: getattr(samples, k).copy() for k in Samples.ARRAYS}))
        return samples

    def _evaluate(self, dt: float) -> Samples:
        n = int(np.floor(self.duration / dt + 1e-9))
        t = np.arange(n + 1) * dt
        starts = np.array([s.t0 for s in self.segments])
        idx = np.clip(np.searchsorted(starts, t + 1e-12, side="right") - 1, 0, len(self.segments) - 1)
        q, qd, qdd = (np.empty((t.size, N_JOINTS)) for _ in range(3))
        bounds = np.searchsorted(idx, np.arange(len(self.segments) + 1))  # idx is sorted: a slice each
        for i, seg in enumerate(self.segments):
            m = slice(bounds[i], bounds[i + 1])
            if m.start < m.stop:
                q[m], qd[m], qdd[m] = seg.traj.evaluate(t[m] - seg.t0)
        suction = np.array([s.suction for s in self.segments])[idx]
        block = np.array([s.block for s in self.segments])[idx]
        return Samples(t=t, q=q, qd=qd, qdd=qdd, suction=suction, segment=idx, block=block,
                       segment_names=[s.name for s in self.segments], control_period=dt)

    def check(self, control_period: float = 0.01, samples: Samples | None = None):
        """Every limit violation of the sampled plan (see :mod:`planner.limits`)."""
        s = samples if samples is not None else self.sample(control_period)
        return check_limits(s.t, s.q, s.control_period, self.arm, s.segment_names, s.segment, s.block)

    def summary(self, control_period: float = 0.01) -> list[dict]:
        """One row per segment: name, block, kind, start, duration, peak speed and acceleration.

        Peaks are of the sampled commands by differences (as the limit check
        sees them), in deg/s and deg/s^2, with the joint (1-based) where they occur.
        """
        from .limits import differenced

        s = self.sample(control_period)
        v, a = differenced(s.q, s.control_period)
        rows = []
        for i, seg in enumerate(self.segments):
            m = s.segment == i
            av, aa = np.abs(v[m]), np.abs(a[m])
            jv, ja = np.unravel_index(np.argmax(av), av.shape)[1], np.unravel_index(np.argmax(aa), aa.shape)[1]
            rows.append({"segment": seg.name, "block": seg.block, "kind": seg.kind, "t0": seg.t0,
                         "duration": seg.duration, "suction": seg.suction,
                         "peak_speed_deg_s": float(np.degrees(av.max())), "peak_speed_joint": int(jv) + 1,
                         "peak_acc_deg_s2": float(np.degrees(aa.max())), "peak_acc_joint": int(ja) + 1})
        return rows


def via_velocity(q0, qm, q1, t1: float, T: float) -> np.ndarray:
    """Velocity at a via point by the usual heuristic (Craig, *Introduction to Robotics*, 7.3).

    Per joint: the mean of the slopes before and after the via point where
    both have the same sign, zero where the joint turns back or stands still.
    """
    d1 = (np.asarray(qm) - q0) / t1
    d2 = (np.asarray(q1) - qm) / (T - t1)
    same = (np.sign(d1) == np.sign(d2)) & (np.abs(d1) > 1e-9) & (np.abs(d2) > 1e-9)
    return np.where(same, 0.5 * (d1 + d2), 0.0)


def via_time_fraction(q0, qm, q1, fraction: float | None) -> float:
    """Via time over the arrow's duration: given, or by the share of joint travel before the via."""
    if fraction is not None:
        return float(fraction)
    a = np.max(np.abs(np.asarray(qm) - q0))
    b = np.max(np.abs(np.asarray(q1) - qm))
    return float(np.clip(a / (a + b), 0.25, 0.75)) if a + b > 0 else 0.5


def _ik_chain(task: Task, block: int, waypoints: list, q_prev, arm: ArmModel) -> list:
    """Joint angles of ``waypoints`` (``(name, xyz, yaw)`` each), each solved near the one before it.

    One IK call for them all (:func:`planner.ik.solve_chain`); a waypoint with no solution is
    named in the :class:`PlanError`, with its block.
    """
    poses = np.array([task.pose(xyz, yaw) for _, xyz, yaw in waypoints])
    try:
        return list(solve_chain(poses, q_prev, arm))
    except IKError as e:
        name, xyz, _ = waypoints[e.index]
        err = PlanError(f"block {block}: waypoint {name!r} at ({', '.join(f'{float(x):.4f}' for x in xyz)}) m: {e}")
        err.block, err.waypoint = block, name  # the facts, for a caller that points at its own copy of the task
        raise err from e


def build_plan(task: Task | None = None, arm: ArmModel = DEFAULT_ARM, *, check: bool = True,
               control_period: float = 0.01) -> Plan:
    """Turn a task into labelled segments for every block.

    With ``check`` (default) the sampled plan is run through the lab's limit
    check at ``control_period`` and a :class:`planner.errors.LimitError`
    listing every violation is raised: a plan that breaks a limit is refused
    before anything moves.
    """
    task = task if task is not None else default_task()
    q0 = np.asarray(task.q0, dtype=float)
    if q0.shape != (N_JOINTS,) or not arm.within_limits(q0):
        raise PlanError(f"Task.q0: expected 6 joint angles inside the limits, got {task.q0!r}")
    timeline, waypoints, lines = _Timeline(), [], []
    for b, (px, py) in enumerate(task.picks, start=1):
        wp, line = _block_waypoints(task, arm, b, px, py, q0)
        _add_block_segments(timeline, task, arm, b, wp, _block_poses(task, b, px, py), line)
        waypoints.append(wp)
        lines.append(line)
    plan = Plan(segments=timeline.segments, waypoints=waypoints, task=task, arm=arm, lines=lines)
    if check:
        raise_if_violated(plan.check(control_period), "plan")
    return plan


class _Timeline:
    """The plan's segments so far, each starting where the previous one ends."""

    def __init__(self):
        self.segments: list = []
        self.t = 0.0

    def add(self, name: str, block: int, traj, suction: bool) -> None:
        self.segments.append(Segment(name, block, traj, suction, t0=self.t))
        self.t += traj.duration


def _end_xyz(task: Task, b: int) -> tuple:
    """Where block ``b`` (1-based) ends: on the place, stacked on the blocks before it."""
    return (task.place_xy[0], task.place_xy[1], task.place_z + (b - 1) * task.block_size)


def _block_poses(task: Task, b: int, px: float, py: float) -> dict:
    """Cup poses of block ``b``'s vertical-leg ends: start, end, and lift and lay where used."""
    end_xyz = _end_xyz(task, b)
    poses = {"start": task.pose((px, py, task.pick_z)), "end": task.pose(end_xyz, task.place_yaw)}
    if task.uses("lift", b):
        poses["lift"] = task.pose((px, py, task.pick_z + task.lift_height))
    if task.uses("lay", b):
        poses["lay"] = task.pose((end_xyz[0], end_xyz[1], end_xyz[2] + task.lay_height), task.place_yaw)
    return poses


def _line(task: Task, arm: ArmModel, b: int, q_a) -> CartesianLine:
    """Block ``b``'s line A=>B through IK, starting from the joint angles ``q_a`` near A."""
    try:
        return CartesianLine(task.pose(task.slot_a), task.pose(task.slot_b), task.durations["line"], q_a, arm,
                             n_samples=task.line_samples,
                             time_law="constant" if task.line_ends == "velocity" else "rest")
    except IKError as e:
        raise PlanError(f"block {b}: line A=>B: {e}") from e


def _block_waypoints(task: Task, arm: ArmModel, b: int, px: float, py: float, q0) -> tuple:
    """Block ``b``'s joint-space waypoints, each solved near the one before it, and its line.

    Returns ``(wp, line)``: ``wp`` maps q0, start, lift, A, B, lay, end (lift
    and lay where used) to joint angles; A and B are the line's own ends.
    """
    to_a = [("start", (px, py, task.pick_z), None)]
    if task.uses("lift", b):
        to_a.append(("lift", (px, py, task.pick_z + task.lift_height), None))
    to_a.append(("A", task.slot_a, None))
    wp = {"q0": q0, **dict(zip((name for name, _, _ in to_a), _ik_chain(task, b, to_a, q0, arm)))}
    line = _line(task, arm, b, wp["A"])
    wp["A"], wp["B"] = line.q_samples[0], line.q_samples[-1]
    end_xyz = _end_xyz(task, b)
    to_end = [("end", end_xyz, task.place_yaw)]
    if task.uses("lay", b):
        to_end.insert(0, ("lay", (end_xyz[0], end_xyz[1], end_xyz[2] + task.lay_height), task.place_yaw))
    wp.update(zip((name for name, _, _ in to_end), _ik_chain(task, b, to_end, wp["B"], arm)))
    return wp, line


def _line_end_velocities(task: Task, line: CartesianLine) -> tuple:
    """Joint velocities at A and B: the line's own (``line_ends = "velocity"``) or rest."""
    if task.line_ends == "velocity":
        return (line.boundary_velocity("start", task.boundary_velocity),
                line.boundary_velocity("end", task.boundary_velocity))
    v = np.zeros(N_JOINTS)
    return v, v


def _add_block_segments(timeline: _Timeline, task: Task, arm: ArmModel, b: int, wp: dict, poses: dict,
                        line: CartesianLine) -> None:
    """Block ``b``'s segments, pick to home, in order (see the table of this module)."""
    dur, q0 = task.durations, wp["q0"]
    lift, lay = task.uses("lift", b), task.uses("lay", b)
    vA, vB = _line_end_velocities(task, line)
    arrow = dict(timeline=timeline, task=task, arm=arm, b=b, wp=wp, poses=poses)
    if task.approach and lift:
        _add_arrow(**arrow, a="q0", via="lift", c="start", T=dur["to_start"], v0=0.0, v1=0.0, suction=False)
    else:
        timeline.add("q0->start", b, Quintic(q0, wp["start"], dur["to_start"]), False)
    timeline.add("grip", b, Dwell(wp["start"], dur["grip"]), True)
    if lift:
        _add_arrow(**arrow, a="start", via="lift", c="A", T=dur["to_a"], v0=0.0, v1=vA, suction=True)
    else:
        timeline.add("start->A", b, Quintic(wp["start"], wp["A"], dur["to_a"], v1=vA), True)
    timeline.add("A=>B", b, line, True)
    if lay:
        _add_arrow(**arrow, a="B", via="lay", c="end", T=dur["to_end"], v0=vB, v1=0.0, suction=True)
    else:
        timeline.add("B->end", b, Quintic(wp["B"], wp["end"], dur["to_end"], v0=vB), True)
    timeline.add("release", b, Dwell(wp["end"], dur["release"]), False)
    if task.retreat and lay:
        _add_arrow(**arrow, a="end", via="lay", c="q0", T=dur["to_q0"], v0=0.0, v1=0.0, suction=False)
    else:
        timeline.add("end->q0", b, Quintic(wp["end"], q0, dur["to_q0"]), False)


def _add_arrow(timeline: _Timeline, task: Task, arm: ArmModel, b: int, wp: dict, poses: dict, *, a: str,
               via: str, c: str, T: float, v0, v1, suction: bool) -> None:
    """The arrow a -> via -> c, by the task's via path: one segment, or two with a vertical leg."""
    if task.via_path == "vertical":
        _add_vertical_arrow(timeline, task, arm, b, wp, poses, a, via, c, T, v0, v1, suction)
        return
    q_from, q_via, q_to = wp[a], wp[via], wp[c]
    t1 = via_time_fraction(q_from, q_via, q_to, task.via_fraction) * T
    if task.via_path == "via":
        traj = ViaQuintic(q_from, q_via, q_to, t1, T, v0=v0, v1=v1, vm=via_velocity(q_from, q_via, q_to, t1, T))
    else:
        traj = SeedThreePoint(q_from, q_via, q_to, t1, T, vm=(q_to - q_from) / T, v0=v0, v1=v1)
    timeline.add(f"{a}->{via}->{c}", b, traj, suction)


def _add_vertical_arrow(timeline: _Timeline, task: Task, arm: ArmModel, b: int, wp: dict, poses: dict,
                        a: str, via: str, c: str, T: float, v0, v1, suction: bool) -> None:
    """The arrow a -> via -> c as a quintic and a vertical leg.

    The vertical leg is the short one next to the pick or the place: a
    straight line at rest on both ends, so the block leaves and meets the
    surface straight down.
    """
    q_from, q_via, q_to = wp[a], wp[via], wp[c]
    leg_first = a in ("start", "end")  # the leg is the end of the arrow at the pick or the place
    t_leg = task.leg_time
    if t_leg >= T:
        raise PlanError(f"block {b}: arrow {a}->{via}->{c} lasts {T} s, not more than its vertical "
                        f"leg (leg_time {t_leg} s); lengthen the arrow or shorten leg_time")
    pa, pb = (poses[a], poses[via]) if leg_first else (poses[via], poses[c])
    qa = q_from if leg_first else q_via
    try:
        leg = CartesianLine(pa, pb, t_leg, qa, arm, n_samples=100, time_law="rest")
    except IKError as e:
        raise PlanError(f"block {b}: vertical leg {a if leg_first else via}->"
                        f"{via if leg_first else c}: {e}") from e
    if leg_first:
        timeline.add(f"{a}->{via}", b, leg, suction)
        timeline.add(f"{via}->{c}", b, Quintic(q_via, q_to, T - t_leg, v1=v1), suction)
    else:
        timeline.add(f"{a}->{via}", b, Quintic(q_from, q_via, T - t_leg, v0=v0), suction)
        timeline.add(f"{via}->{c}", b, leg, suction)
