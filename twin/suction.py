"""The suction cup: a constraint made on contact, with an offset, a hold-force limit and delays.

Like ``pybullet_industrial``'s ``SuctionGripper`` the grip is a fixed
constraint between the cup link and the block, created at the moment the cup
touches a block face, but here:

* it grips only when the cup is within ``capture_distance_mm`` of a block
  face and its axis is within ``capture_angle_deg`` of the face normal;
* the attachment frame is the block's pose relative to the cup *at contact*
  (so a block off its nominal spot stays off-centre; one captured from a
  small gap is pulled flush to the cup), then shifted by ``offset_mm[2]``
  along the cup axis (+z = out of the cup: the block hangs low) and turned
  by ``tilt_deg`` about the cup's x axis, pivoting at the cup point;
* ``offset_mm[0:2]`` is a cup mounted off the tool point, rigidly: its seal
  is that far from the cup point in the cup's x/y, so it grips the block
  where the block lies (no sideways pull) but off the face centre
  (``grip_offset_mm`` is measured at the seal);
* the constraint's force is limited to ``hold_force``; a block pulled more
  than ``tear_distance_mm`` from where the seal allows (between its seat at
  contact and the offset frame) is torn off;
* the vacuum follows the command after ``grip_delay``/``release_delay``.

Every PyBullet call passes the client id.
"""
from __future__ import annotations

import math

import numpy as np

from .bullet import p
from .profile import SuctionParams


def _mat(quat) -> np.ndarray:
    return np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)


def _quat_of(R: np.ndarray):
    """Rotation matrix -> (x, y, z, w) quaternion (Shepperd's method)."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        return ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s)
    i = int(np.argmax([R[0, 0], R[1, 1], R[2, 2]]))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k]) * 2
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (R[j, i] + R[i, j]) / s
    q[k] = (R[k, i] + R[i, k]) / s
    q[3] = (R[k, j] - R[j, k]) / s
    return tuple(q)


def _nlerp(R: np.ndarray, a: float) -> np.ndarray:
    """The rotation ``a`` of the way from the identity to ``R`` (0 <= a <= 1; normalised quaternion blend)."""
    x, y, z, w = _quat_of(R)
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    q = np.array([a * x, a * y, a * z, a * w + (1.0 - a)])
    return _mat(q / np.linalg.norm(q))


def _seg_dist(x, a, b) -> float:
    """Distance (m) of the point ``x`` from the segment ``a``-``b`` (three floats each; once a tick, so no numpy)."""
    d0, d1, d2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    n2 = d0 * d0 + d1 * d1 + d2 * d2
    t = 0.0 if n2 == 0 else min(1.0, max(0.0, ((x[0] - a[0]) * d0 + (x[1] - a[1]) * d1 + (x[2] - a[2]) * d2) / n2))
    w0, w1, w2 = x[0] - (a[0] + t * d0), x[1] - (a[1] + t * d1), x[2] - (a[2] + t * d2)  # as numpy's order had it
    return math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)


class SuctionCup:
    """Grip state machine of one cup on one arm; ``update`` runs once per control tick."""

    def __init__(self, cid: int, arm_id: int, cup_link: int, blocks: list, params: SuctionParams,
                 block_half: float, no_collide_links=(), log=None, sleeping: bool = False):
        self.cid, self.arm, self.link = cid, arm_id, cup_link
        #: the blocks may sleep at rest (the twin's fast mode): the gripped one is kept awake while gripped
        self.sleeping = sleeping
        self.blocks = list(blocks)
        self.p = params
        self.half = block_half
        self.no_collide = tuple(no_collide_links) + (cup_link,)
        self.log = log if log is not None else (lambda *a, **k: None)
        s = params
        self.capture = s.capture_distance_mm / 1000.0
        self.cos_angle = math.cos(math.radians(s.capture_angle_deg))
        self.tear = s.tear_distance_mm / 1000.0
        c, sn = math.cos(math.radians(s.tilt_deg)), math.sin(math.radians(s.tilt_deg))
        # the seal hangs low along the cup axis and tilts; the x/y offset moves the seal, not the block
        self.T_off = np.array([[1, 0, 0, 0.0], [0, c, -sn, 0.0], [0, sn, c, s.offset_mm[2] / 1000],
                               [0, 0, 0, 1.0]])
        self.seal = np.array([s.offset_mm[0] / 1000, s.offset_mm[1] / 1000, 0.0])  # in the cup frame
        self.vacuum = False          # the pump/valve state after the delays
        self.commanded = False
        self._cmd_since = 0.0
        self.gripped = None          # index into blocks, or None
        self.grip_point = None       # the gripped block's seal point, in the block frame (m)
        self.constraint = None
        self._seat = self._target = self._target_f = None
        self.play = s.lateral_play_mm / 1000.0
        self._pivot, self._R_child = np.zeros(3), np.eye(3)  # the constraint's frame on the block (the bellows)
        self._held_at = self._held_R = None  # where and how friction holds the gripped block on a surface (world)
        self._recentred = False  # the bellows have centred in free air: follow() has nothing to move
        self._R_att = np.eye(3)
        self._period_gripped = False
        self._empty_logged = False
        self._torn = set()
        self.grips = self.lost = self.misses = 0
        self.grip_offset_mm = {}     # block index -> in-face offset of the cup point at grip
        self.grip_time = {}

    # -- per tick --------------------------------------------------------------------------
    def update(self, t: float, cmd: bool, cup_pos, cup_R, poses) -> None:
        """The vacuum after its delays, then a grip or the tear check; ``poses``: every block's (position,
        quaternion) this tick."""
        if cmd != self.commanded:
            self.commanded, self._cmd_since = cmd, t
        if cmd != self.vacuum:
            delay = self.p.grip_delay if cmd else self.p.release_delay
            if t - self._cmd_since + 1e-9 >= delay:
                self.vacuum = cmd
                if cmd:
                    self._period_gripped = False
                    self._empty_logged = False
                    self._torn.clear()
                else:
                    if self.gripped is not None:
                        self._release(t, "suction off: released")
                    if not self._period_gripped:
                        self.misses += 1
                        self.log(t, "suction_miss", None, "suction was on and gripped nothing")
        if not self.vacuum:
            return
        if self.gripped is None:
            self._try_grip(t, cup_pos, cup_R, poses)
        else:
            self._check_tear(t, cup_pos, cup_R, poses[self.gripped][0])

    def vacuum_on_over_nothing(self, t, cup_pos) -> None:
        """Log (once per suction-on period) that the cup has nothing under it."""
        self.log(t, "suction_on_empty", None,
                 f"suction on at cup point {np.round(np.asarray(cup_pos) * 1000, 1).tolist()} mm: no block face "
                 f"within {self.p.capture_distance_mm} mm and {self.p.capture_angle_deg} deg")

    def _try_grip(self, t, cup_pos, cup_R, poses):
        zc = cup_R[:, 2]
        best = None
        for k, b in enumerate(self.blocks):
            if k in self._torn:
                continue
            pts = p.getClosestPoints(self.arm, b, self.capture, linkIndexA=self.link, physicsClientId=self.cid)
            for c in pts:
                n = c[7]  # normal on the block, pointing to the cup: the face normal
                if -(zc[0] * n[0] + zc[1] * n[1] + zc[2] * n[2]) >= self.cos_angle:
                    if best is None or c[8] < best[1]:
                        best = (k, c[8])
        if best is None:
            if not self._period_gripped and not self._empty_logged:
                self._empty_logged = True
                self.vacuum_on_over_nothing(t, cup_pos)
            return None
        self._grip(t, best[0], cup_pos, cup_R, poses[best[0]], max(best[1], 0.0))
        return best[0]

    def _grip(self, t, k, cup_pos, cup_R, pose, gap=0.0):
        b = self.blocks[k]
        pos, orn = pose
        T_cup = np.eye(4)
        T_cup[:3, :3], T_cup[:3, 3] = cup_R, cup_pos
        T_blk = np.eye(4)
        T_blk[:3, :3], T_blk[:3, 3] = _mat(orn), pos
        T_rel = np.linalg.inv(T_cup) @ T_blk
        T_rel[2, 3] -= gap  # the vacuum pulls a block captured from a distance flush to the cup
        T_att = self.T_off @ T_rel
        self._seat, self._target = T_rel[:3, 3].tolist(), T_att[:3, 3].copy()  # the seat: the tear check's floats
        self._target_f = self._target.tolist()  # the same point: follow() takes the array, the tear check floats
        self._R_att = T_att[:3, :3].copy()
        # the block's own point that was at the cup point when it was gripped (its seal point):
        # where the carried block is held, to measure how low it hangs (carried sag)
        self.grip_point = -T_rel[:3, :3].T @ T_rel[:3, 3]
        if self.sleeping:
            p.changeDynamics(b, -1, activationState=p.ACTIVATION_STATE_WAKE_UP | p.ACTIVATION_STATE_DISABLE_SLEEPING,
                             physicsClientId=self.cid)
        self.constraint = p.createConstraint(self.arm, self.link, b, -1, p.JOINT_FIXED, [0, 0, 0],
                                             parentFramePosition=T_att[:3, 3].tolist(),
                                             childFramePosition=[0, 0, 0],
                                             parentFrameOrientation=_quat_of(T_att[:3, :3]),
                                             childFrameOrientation=[0, 0, 0, 1], physicsClientId=self.cid)
        p.changeConstraint(self.constraint, maxForce=self.p.hold_force, physicsClientId=self.cid)
        for link in self.no_collide:
            p.setCollisionFilterPair(self.arm, b, link, -1, 0, physicsClientId=self.cid)
        # where on the face the seal sits: the seal in the block frame, minus the normal part
        seal = np.asarray(cup_pos) + np.asarray(cup_R) @ self.seal
        pc = T_blk[:3, :3].T @ (seal - T_blk[:3, 3])
        axis = int(np.argmax(np.abs(pc)))
        inface = np.delete(pc, axis)
        off = float(np.linalg.norm(inface)) * 1000
        self.gripped = k
        self._period_gripped = True
        self._empty_logged = False
        self.grips += 1
        self.grip_offset_mm[k] = off
        self.grip_time[k] = t
        self.log(t, "grip", k, f"gripped block{k + 1}, cup {off:.1f} mm off the face centre")

    def follow(self, touching: bool, cup_pos, cup_R, dt: float, pose) -> None:
        """The bellows, once a tick while a block is gripped.

        A real cup's bellows give: while the gripped block touches a surface
        (the platform, the table, the pad, another block) friction holds it,
        and the seal follows it, sideways up to ``lateral_play_mm`` from its
        seat and in tilt, instead of dragging it along (the arm's elastic
        recoil as a lift unloads the block is under a millimetre and a few
        tenths of a degree on ``nominal``). The seal still lifts and presses
        the block along the cup's height. Past the play the seal pulls and the
        block slides: drag. Once the block hangs in free air the bellows centre
        again (time constant ``recentre_s``).

        The fixed constraint is moved, not loosened: its frame on the block is
        put where the held block is, so it pulls the block to where friction
        holds it (and not to the rigid seat). ``pose``: the gripped block's (position, quaternion).
        """
        if self.gripped is None or self.play <= 0.0:
            return
        if touching:
            self._recentred = False
            pos, orn = pose
            seat = cup_pos + cup_R @ self._target  # where the rigid seal would put the block's centre
            if self._held_at is None:  # friction holds the block where, and as, this contact began
                self._held_at, self._held_R = np.asarray(pos, float), _mat(orn)
            d = self._held_at[:2] - seat[:2]
            norm = float(np.hypot(*d))
            if norm > self.play:  # past the play the seal pulls: the block slides, and is held where it got to
                d = d * (self.play / norm)
                self._held_at = np.asarray(pos, float)
            want = np.array([seat[0] + d[0], seat[1] + d[1], seat[2]])
            R = self._held_R
            pivot = R.T @ (seat - want)
            R_child = R.T @ cup_R @ self._R_att
        elif self._recentred:  # the same state as the last tick's, which moved nothing: nor would this one
            return
        else:
            self._held_at = None
            a = math.exp(-dt / self.p.recentre_s)
            pivot = self._pivot * a
            R_child = _nlerp(self._R_child, a)
        if float(np.abs(pivot - self._pivot).max()) < 1e-8 and float(np.abs(R_child - self._R_child).max()) < 1e-8:
            self._recentred = not touching
            return
        self._pivot, self._R_child = pivot, R_child
        p.changeConstraint(self.constraint, jointChildPivot=pivot.tolist(),
                           jointChildFrameOrientation=_quat_of(R_child), maxForce=self.p.hold_force,
                           physicsClientId=self.cid)

    def _check_tear(self, t, cup_pos, cup_R, pos):
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = cup_R.tolist()
        v0, v1, v2 = pos[0] - float(cup_pos[0]), pos[1] - float(cup_pos[1]), pos[2] - float(cup_pos[2])
        x = (r00 * v0 + r10 * v1 + r20 * v2, r01 * v0 + r11 * v1 + r21 * v2, r02 * v0 + r12 * v1 + r22 * v2)
        d = _seg_dist(x, self._seat, self._target_f)  # the block in the cup frame, from its seat
        if d > self.tear:
            k = self.gripped
            self.lost += 1
            self._torn.add(k)
            self._release(t, f"grip lost: block{k + 1} pulled {d * 1000:.1f} mm from its seat "
                             f"(tear_distance_mm = {self.p.tear_distance_mm}, hold_force = {self.p.hold_force} N)",
                          kind="grip_lost")

    def _release(self, t, message, kind="release"):
        k = self.gripped
        if self.constraint is not None:
            p.removeConstraint(self.constraint, physicsClientId=self.cid)
        for link in self.no_collide:
            p.setCollisionFilterPair(self.arm, self.blocks[k], link, -1, 1, physicsClientId=self.cid)
        if self.sleeping:
            p.changeDynamics(self.blocks[k], -1, activationState=p.ACTIVATION_STATE_ENABLE_SLEEPING,
                             physicsClientId=self.cid)
        self.constraint = None
        self.gripped = None
        self._pivot, self._R_child = np.zeros(3), np.eye(3)
        self._held_at = self._held_R = None
        self._recentred = False
        self.log(t, kind, k, message)
