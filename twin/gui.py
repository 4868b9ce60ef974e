"""PyBullet's GUI for the twin: refused with a message where there is no display, and framed on the table.

Without a display PyBullet's GUI ends the whole process from C, with nothing
a caller can catch, so :func:`connect_gui` checks first and raises
:class:`twin.errors.ConfigError` (``key="gui"``). With one, the debug panes are
closed and the camera looks at the middle of the scene from where the whole
table, the slot and the pad are in view (:func:`camera_for`).
"""
from __future__ import annotations

import os
import sys

import numpy as np

from .errors import ConfigError
from .scene import SceneDescription


def display_problem(env=None) -> str | None:
    """Why PyBullet's GUI cannot open a window here (None when it can, and always on macOS and Windows).

    Checked before PyBullet's GUI starts, because PyBullet ends the whole
    process when it cannot connect. A Wayland session is taken as a display; a
    local X display ``:N`` needs its socket ``/tmp/.X11-unix/XN``; a remote
    ``host:N`` is left to PyBullet.
    """
    if not sys.platform.startswith("linux"):
        return None
    env = os.environ if env is None else env
    if env.get("WAYLAND_DISPLAY"):
        return None
    disp = env.get("DISPLAY", "")
    if not disp:
        return "DISPLAY is not set"
    host, _, rest = disp.rpartition(":")
    num = rest.split(".")[0]
    if host in ("", "unix") and num.isdigit() and not os.path.exists(f"/tmp/.X11-unix/X{num}"):
        return f"DISPLAY={disp} but there is no X server socket /tmp/.X11-unix/X{num}"
    return None


def camera_for(scene: SceneDescription) -> dict:
    """``resetDebugVisualizerCamera`` arguments that frame ``scene``: the target at the centre of what is on the
    table (blocks, slot, pad, the arm's base), the distance so the table's half diagonal fills the view."""
    pts = [(0.0, 0.0, 0.0), scene.slot_a, scene.slot_b, (*scene.pad_center, scene.pad_top)]
    pts += [(x, y, scene.platform_top) for x, y in scene.blocks]
    pts = np.array(pts, float)
    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
    half_diag = 0.5 * float(np.hypot(*scene.table_size))
    return {"cameraDistance": 1.1 * half_diag + 0.3, "cameraYaw": 45.0, "cameraPitch": -35.0,
            "cameraTargetPosition": [float(centre[0]), float(centre[1]), float(centre[2]) * 0.5]}


def connect_gui(p, scene: SceneDescription) -> int:
    """Connect PyBullet (the module ``p``) in GUI mode framed on ``scene``; the client id (< 0 on failure)."""
    problem = display_problem()
    if problem:
        raise ConfigError(f"gui: PyBullet's GUI needs a display: {problem}; run headless (without --gui), under "
                          "a virtual display (xvfb-run), or look at the run afterwards with `rig view LOG`", key="gui")
    cid = p.connect(p.GUI)
    if cid >= 0:
        for flag in (p.COV_ENABLE_GUI, p.COV_ENABLE_SEGMENTATION_MARK_PREVIEW, p.COV_ENABLE_DEPTH_BUFFER_PREVIEW,
                     p.COV_ENABLE_RGB_BUFFER_PREVIEW):
            p.configureDebugVisualizer(flag, 0, physicsClientId=cid)
        p.resetDebugVisualizerCamera(**camera_for(scene), physicsClientId=cid)
    return cid
