"""The frames of a log as a ROS tool sees them: the URDF's links, the blocks, and quaternions.

One source for the MCAP exporter and the 3D viewer: the link transforms are
the URDF's joint origins (:func:`twin.urdf.joint_origins`, themselves derived
from the planner's DH table) times the joint rotations, parent to child, the
way ``robot_state_publisher`` publishes them; composed from ``base`` they give
the planner's :func:`planner.fk_frames` (the ``cup`` link is the suction point).
"""
from __future__ import annotations

import re

import numpy as np

from planner import DEFAULT_ARM, N_JOINTS

#: (parent, child) of every transform :func:`link_transforms` returns, in its order.
LINK_EDGES = (("base", "link1"), ("link1", "link2"), ("link2", "link3"), ("link3", "link4"),
              ("link4", "link5"), ("link5", "link6"), ("link6", "cup"))
#: The frame everything hangs from: the twin's world, which is the arm's base frame.
WORLD = "world"
_BLOCK_COLUMN = re.compile(r"^block(\d+)_x$")


def link_transforms(q, arm=DEFAULT_ARM) -> np.ndarray:
    """Parent-to-child transforms of the URDF's links for joint vectors ``(N, 6)`` -> ``(N, 7, 4, 4)``.

    Entry ``i < 6`` is joint ``i + 1`` (its origin times ``Rz(q_i)``); entry 6 is the fixed
    ``suction_point`` joint (link6 -> cup).
    """
    from twin.urdf import joint_origins

    q = np.asarray(q, float).reshape(-1, N_JOINTS)
    origins = joint_origins(arm)
    out = np.empty((q.shape[0], N_JOINTS + 1, 4, 4))
    c, s = np.cos(q), np.sin(q)
    for i in range(N_JOINTS):
        rz = np.zeros((q.shape[0], 4, 4))
        rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1] = c[:, i], -s[:, i], s[:, i], c[:, i]
        rz[:, 2, 2] = rz[:, 3, 3] = 1.0
        out[:, i] = origins[i] @ rz
    out[:, N_JOINTS] = origins[N_JOINTS]
    return out


def quaternion_xyzw(R) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` (w >= 0) of rotation matrices ``(..., 3, 3)`` -> ``(..., 4)``.

    Shepperd's method: the largest of the four squared components picks the formula, so the
    result is accurate for every rotation.
    """
    R = np.asarray(R, float)
    m = R.reshape(-1, 3, 3)
    r = {(i, j): m[:, i, j] for i in range(3) for j in range(3)}
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    cand = np.stack([1 + tr, 1 + 2 * r[0, 0] - tr, 1 + 2 * r[1, 1] - tr, 1 + 2 * r[2, 2] - tr], axis=1)
    k = np.argmax(cand, axis=1)
    big = np.sqrt(np.maximum(cand[np.arange(len(k)), k], 1e-300)) * 2.0  # 4 * |largest component|
    # rows: (w, x, y, z) * big for the largest component being w, x, y or z
    forms = np.stack([
        np.stack([big * big / 4, r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]], axis=1),
        np.stack([r[2, 1] - r[1, 2], big * big / 4, r[0, 1] + r[1, 0], r[0, 2] + r[2, 0]], axis=1),
        np.stack([r[0, 2] - r[2, 0], r[0, 1] + r[1, 0], big * big / 4, r[1, 2] + r[2, 1]], axis=1),
        np.stack([r[1, 0] - r[0, 1], r[0, 2] + r[2, 0], r[1, 2] + r[2, 1], big * big / 4], axis=1)], axis=1)
    wxyz = forms[np.arange(len(k)), k] / big[:, None]
    wxyz *= np.where(wxyz[:, :1] < 0, -1.0, 1.0)
    return wxyz[:, [1, 2, 3, 0]].reshape(R.shape[:-2] + (4,))


def block_numbers(columns) -> list[int]:
    """The block numbers (1-based) whose ``blockK_x/y/z`` columns a log has (twin runs log them)."""
    cols = set(columns)
    found = sorted(int(m.group(1)) for c in cols if (m := _BLOCK_COLUMN.match(c)))
    return [k for k in found if {f"block{k}_y", f"block{k}_z"} <= cols]


def block_positions(df, k: int) -> np.ndarray:
    """``(N, 3)`` centre of block ``k`` (1-based) in the world frame, m."""
    return df[[f"block{k}_x", f"block{k}_y", f"block{k}_z"]].to_numpy(float)
