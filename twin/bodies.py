"""The scene built in PyBullet: :func:`build_scene` creates the bodies of a
:class:`twin.scene.SceneDescription` in one client (every call passes ``physicsClientId``).
"""
from __future__ import annotations

from dataclasses import dataclass

from .bullet import p
from .scene import SceneDescription


@dataclass
class SceneBodies:
    """Body ids of one built scene."""

    table: int
    platform: int
    pad: int
    walls: list
    blocks: list

    @property
    def supports(self) -> tuple:
        """Bodies a block rests on: table, platform, pad."""
        return (self.table, self.platform, self.pad)


def _box(cid, half, pos, yaw=0.0, mass=0.0, rgba=(0.7, 0.7, 0.7, 1)) -> int:
    """A box body; a static one (``mass`` 0) is a rigid body, a moving one a multibody.

    A static box made a fixed-base multibody is still stepped on every physics step (its forward
    dynamics, transforms and bounding box); as a static rigid body Bullet leaves it alone, and every
    library metric of the default mode is the same bit for bit (docs/twin.md, "Contacts and the
    solver"). A moving block stays a multibody: as a rigid body its contacts solve differently.
    """
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(half), physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=list(half), rgbaColor=list(rgba), physicsClientId=cid)
    orn = p.getQuaternionFromEuler([0, 0, yaw], physicsClientId=cid)
    return p.createMultiBody(baseMass=mass, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                             basePosition=list(pos), baseOrientation=orn, useMaximalCoordinates=mass == 0,
                             physicsClientId=cid)


_BLOCK_COLORS = [(0.85, 0.15, 0.15, 1), (0.15, 0.35, 0.85, 1), (0.15, 0.7, 0.25, 1), (0.9, 0.8, 0.1, 1)]


def build_scene(cid: int, scene: SceneDescription) -> SceneBodies:
    """Create the scene's bodies in client ``cid``; blocks rest on the platform."""
    s = scene
    tx, ty = s.table_size
    table = _box(cid, [tx / 2, ty / 2, s.table_thickness / 2], [0, 0, -s.table_thickness / 2],
                 rgba=(0.75, 0.65, 0.5, 1))
    px, py = s.platform_size
    platform = _box(cid, [px / 2, py / 2, s.platform_top / 2], [*s.platform_center, s.platform_top / 2],
                    rgba=(0.55, 0.55, 0.6, 1))
    qx, qy = s.pad_size
    pad = _box(cid, [qx / 2, qy / 2, s.pad_top / 2], [*s.pad_center, s.pad_top / 2], rgba=(0.3, 0.6, 0.3, 1))
    walls = [_box(cid, half, c, yaw, rgba=(0.6, 0.6, 0.65, 0.6)) for c, half, yaw in s.slot_walls()]
    for b in (table, platform, pad, *walls):
        p.changeDynamics(b, -1, lateralFriction=s.surface_friction, restitution=0.0, physicsClientId=cid)
    h = s.block_size / 2
    blocks = []
    for k in range(len(s.blocks)):
        b = _box(cid, [h, h, h], s.block_start(k), mass=s.block_mass, rgba=_BLOCK_COLORS[k % len(_BLOCK_COLORS)])
        p.changeDynamics(b, -1, lateralFriction=s.block_friction, restitution=s.block_restitution,
                         spinningFriction=0.001, rollingFriction=0.0, linearDamping=0.0, angularDamping=0.0,
                         physicsClientId=cid)
        blocks.append(b)
    return SceneBodies(table=table, platform=platform, pad=pad, walls=walls, blocks=blocks)
