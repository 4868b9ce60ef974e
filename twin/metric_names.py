"""The names :meth:`twin.robot.TwinRobot.metrics` returns: the twin's metric vocabulary, as data.

Pure (standard library and the planner's joint count only): it imports
neither PyBullet nor :mod:`twin.robot`, so a scenario's ``[expect]`` names
can be checked before any backend is built. ``TwinRobot.metric_names`` is
:func:`metric_names`.
"""
from __future__ import annotations

from planner.arm import N_JOINTS

#: Names of :meth:`TwinRobot.metrics`: whole-run ones, per-block ones (``<name>_block<k>``), and the
#: per-block ones that are also summed over the blocks (no suffix).
RUN_METRICS = ("sim_time_s", "ticks", "physics_steps", "sag_mm_max", "sag_mm_steady_max", "sag_carried_mm_max",
               "cup_err_mm_max", "cup_err_mm_rms", "grips", "grip_lost", "suction_misses", "stall_events")
SUMMED_BLOCK_METRICS = ("drag_mm", "support_contact_carried_ticks", "wall_contact_ticks",
                        "block_contact_ticks", "block_strike_ticks")
BLOCK_METRICS = SUMMED_BLOCK_METRICS + ("place_err_mm", "place_dz_mm", "place_err3d_mm", "tilt_deg", "knocked_mm",
                                        "arm_contact_ticks", "grip_offset_mm", "sag_mm_at_release",
                                        "sag_carried_mm")
#: Per-joint metrics (``<name><j>``, j = 1..6).
JOINT_METRICS = ("saturated_s_joint",)


def metric_names(n_blocks: int) -> frozenset:
    """Every name :meth:`TwinRobot.metrics` returns for a scene of ``n_blocks`` blocks (no robot needed)."""
    names = set(RUN_METRICS) | set(SUMMED_BLOCK_METRICS)
    names |= {f"{m}{j + 1}" for m in JOINT_METRICS for j in range(N_JOINTS)}
    names |= {f"{m}_block{k + 1}" for m in BLOCK_METRICS for k in range(n_blocks)}
    return frozenset(names)
