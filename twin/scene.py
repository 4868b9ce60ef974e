"""The scene: table, pick platform, blocks, slot channel and target pad, as numbers.

:class:`SceneDescription` holds every number of the lab's layout
(``docs/arm.md``) with those as defaults; :func:`scene_from_dict` /
:func:`load_scene` read the same fields from a mapping or a TOML file and
name the file and key of anything wrong. This module is pure (no PyBullet):
a scenario is loaded and checked without the simulator.
:func:`twin.bodies.build_scene` creates the bodies in a PyBullet client.

World frame = arm base frame (z up, the arm's foot at the origin, table top
at z = 0). The slot is a channel of two walls parallel to the line A-B, far
enough apart that the carried block (centred under the cup point, its top at
the cup) passes between them with ``slot_clearance`` on each side; the walls
cover the middle ``slot_wall_length`` of the line so the block can enter at A
and leave at B from the side.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .configfile import read_toml
from .errors import ConfigError


@dataclass(frozen=True)
class SceneDescription:
    """Every number of the scene, in metres, kilograms and seconds.

    ``blocks``: ``(x, y)`` centre of each block at the start, resting on the
    pick platform (override it for the loose-pick-spot scenario).
    ``goals``: ``(x, y, z)`` centre where each block should end; ``None``
    stacks them on the target pad in order.
    """

    table_size: tuple = (1.2, 1.2)
    table_thickness: float = 0.04
    platform_center: tuple = (0.40, 0.0)
    platform_size: tuple = (0.14, 0.40)
    platform_top: float = 0.10
    block_size: float = 0.05
    block_mass: float = 0.06
    block_friction: float = 0.6
    block_restitution: float = 0.0
    blocks: tuple = ((0.40, 0.12), (0.40, -0.12))
    slot_a: tuple = (0.15, 0.35, 0.20)
    slot_b: tuple = (-0.15, 0.35, 0.20)
    slot_clearance: float = 0.012
    slot_wall_thickness: float = 0.01
    slot_wall_top: float = 0.18
    slot_wall_length: float = 0.20
    pad_center: tuple = (-0.35, 0.0)
    pad_size: tuple = (0.08, 0.08)
    pad_top: float = 0.15
    surface_friction: float = 0.6
    goals: tuple | None = None
    gravity: float = 9.81

    def __post_init__(self):
        if len(self.blocks) == 0:
            raise ConfigError("SceneDescription.blocks: need at least one block", key="blocks")
        if self.goals is not None and len(self.goals) != len(self.blocks):
            raise ConfigError(f"SceneDescription.goals: {len(self.goals)} goals for {len(self.blocks)} blocks",
                              key="goals")

    def replace(self, **changes) -> "SceneDescription":
        return dataclasses.replace(self, **changes)

    def block_start(self, k: int) -> np.ndarray:
        """Centre of block ``k`` (0-based) at the start: on the pick platform."""
        x, y = self.blocks[k]
        return np.array([x, y, self.platform_top + self.block_size / 2])

    def goal(self, k: int) -> np.ndarray:
        """Where block ``k`` (0-based) should end: stacked on the pad unless ``goals`` says otherwise."""
        if self.goals is not None:
            return np.array(self.goals[k], dtype=float)
        return np.array([self.pad_center[0], self.pad_center[1], self.pad_top + (k + 0.5) * self.block_size])

    def slot_walls(self) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """The two walls as ``(centre, half_extents, yaw)``."""
        a, b = np.array(self.slot_a, float), np.array(self.slot_b, float)
        d = b[:2] - a[:2]
        length = float(np.linalg.norm(d))
        u = d / length
        n = np.array([-u[1], u[0]])
        yaw = float(math.atan2(u[1], u[0]))
        mid = (a[:2] + b[:2]) / 2
        half_gap = self.block_size / 2 + self.slot_clearance + self.slot_wall_thickness / 2
        h = self.slot_wall_top
        half = np.array([self.slot_wall_length / 2, self.slot_wall_thickness / 2, h / 2])
        return [(np.array([*(mid + s * half_gap * n), h / 2]), half, yaw) for s in (1.0, -1.0)]


_TUPLE_N = {"table_size": 2, "platform_center": 2, "platform_size": 2, "slot_a": 3, "slot_b": 3,
            "pad_center": 2, "pad_size": 2}
_NONNEG = {"block_restitution", "platform_top", "pad_top", "block_friction", "surface_friction"}


def scene_from_dict(data: dict, source: str = "<dict>") -> SceneDescription:
    """Validate a mapping of :class:`SceneDescription` fields (unknown key = error naming it)."""
    names = [f.name for f in dataclasses.fields(SceneDescription)]
    if not isinstance(data, dict):
        raise ConfigError(f"a scene must be a table, got {type(data).__name__}", source=source)
    vals = {}
    for k, v in data.items():
        if k not in names:
            raise ConfigError(f"unknown key {k!r}; expected one of {names}", source=source, key=k)
        where = f"key {k!r}"

        def bad(detail, k=k):
            return ConfigError(detail, source=source, key=k)

        def num(x, what=where):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise bad(f"{what}: expected a finite number, got {x!r}")
            return float(x)

        if k in _TUPLE_N:
            if not isinstance(v, (list, tuple)) or len(v) != _TUPLE_N[k]:
                raise bad(f"{where}: expected a list of {_TUPLE_N[k]} numbers, got {v!r}")
            vals[k] = tuple(num(x) for x in v)
        elif k in ("blocks", "goals"):
            n = 2 if k == "blocks" else 3
            if not isinstance(v, (list, tuple)) or not all(isinstance(r, (list, tuple)) and len(r) == n for r in v):
                raise bad(f"{where}: expected a list of [{'x, y' if n == 2 else 'x, y, z'}] rows, got {v!r}")
            vals[k] = tuple(tuple(num(x, f"{where}[{i}]") for x in r) for i, r in enumerate(v))
        else:
            x = num(v)
            if x < 0 or (x == 0 and k not in _NONNEG):
                raise bad(f"{where}: expected a {'non-negative' if k in _NONNEG else 'positive'} number, got {x}")
            vals[k] = x
    try:
        return SceneDescription(**vals)
    except ConfigError as e:
        raise ConfigError(e.detail, source=source, key=e.key) from e


def load_scene(path) -> SceneDescription:
    """Read a scene TOML file (top-level keys = :class:`SceneDescription` fields)."""
    path = Path(path)
    try:
        data = read_toml(path, str(path))
    except FileNotFoundError as e:
        raise ConfigError(f"scene file {path}: no such file") from e
    except IsADirectoryError as e:
        raise ConfigError(f"scene file {path}: is a folder, not a scene file (TOML)") from e
    return scene_from_dict(data, source=str(path))
