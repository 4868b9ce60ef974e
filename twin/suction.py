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


def _seg_dist(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    n2 = float(d @ d)
    t = 0.0 if n2 == 0 else min(1.0, max(0.0, float((x - a) @ d) / n2))
    return float(np.linalg.norm(x - (a + t * d)))


class SuctionCup:
    """Grip state machine of one cup on one arm; ``update`` runs once per control tick."""

    def __init__(self, cid: int, arm_id: int, cup_link: int, blocks: list, params: SuctionParams,
                 block_half: float, no_collide_links=(), log=None):
        self.cid, self.arm, self.link = cid, arm_id, cup_link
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
        self._seat = self._target = None
        self._period_gripped = False
        self._empty_logged = False
        self._torn = set()
        self.grips = self.lost = self.misses = 0
        self.grip_offset_mm = {}     # block index -> in-face offset of the cup point at grip
        self.grip_time = {}

    # -- per tick --------------------------------------------------------------------------
    def update(self, t: float, cmd: bool, cup_pos, cup_R) -> None:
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
            self._try_grip(t, cup_pos, cup_R)
        else:
            self._check_tear(t, cup_pos, cup_R)

    def vacuum_on_over_nothing(self, t, cup_pos) -> None:
        """Log (once per suction-on period) that the cup has nothing under it."""
        self.log(t, "suction_on_empty", None,
                 f"suction on at cup point {np.round(np.asarray(cup_pos) * 1000, 1).tolist()} mm: no block face "
                 f"within {self.p.capture_distance_mm} mm and {self.p.capture_angle_deg} deg")

    def _try_grip(self, t, cup_pos, cup_R):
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
        self._grip(t, best[0], cup_pos, cup_R, max(best[1], 0.0))
        return best[0]

    def _grip(self, t, k, cup_pos, cup_R, gap=0.0):
        b = self.blocks[k]
        pos, orn = p.getBasePositionAndOrientation(b, physicsClientId=self.cid)
        T_cup = np.eye(4)
        T_cup[:3, :3], T_cup[:3, 3] = cup_R, cup_pos
        T_blk = np.eye(4)
        T_blk[:3, :3], T_blk[:3, 3] = _mat(orn), pos
        T_rel = np.linalg.inv(T_cup) @ T_blk
        T_rel[2, 3] -= gap  # the vacuum pulls a block captured from a distance flush to the cup
        T_att = self.T_off @ T_rel
        self._seat, self._target = T_rel[:3, 3].copy(), T_att[:3, 3].copy()
        # the block's own point that was at the cup point when it was gripped (its seal point):
        # where the carried block is held, to measure how low it hangs (carried sag)
        self.grip_point = -T_rel[:3, :3].T @ T_rel[:3, 3]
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

    def _check_tear(self, t, cup_pos, cup_R):
        b = self.blocks[self.gripped]
        pos, _ = p.getBasePositionAndOrientation(b, physicsClientId=self.cid)
        x = cup_R.T @ (np.asarray(pos) - cup_pos)
        d = _seg_dist(x, self._seat, self._target)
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
        self.constraint = None
        self.gripped = None
        self.log(t, kind, k, message)
