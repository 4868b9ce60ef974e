"""Plots of runs and comparisons, written as PNG files (matplotlib, Agg backend).

- :func:`plot_run`: joint angles and velocities over time (measured solid,
  commanded dashed), the ``A=>B`` line segments shaded as in the seed
  report's figure, expectation failures marked.
- :func:`plot_compare`: log ``a`` against log ``b`` per joint on the aligned
  time base, with their difference, and the suction-point error.
- :func:`plot_cup_path`: the suction-point path from above (x-y), from the
  side (x-z) and along the slot (y-z), with the slot walls, the blocks, the
  pick platform, the target pad and the planned path.

The scene numbers come from :class:`twin.scene.SceneDescription`, the one
place the lab layout of ``docs/arm.md`` lives.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from planner import N_JOINTS, fk

from ..errors import ScenarioError
from .figures import pyplot as _plt, save_figure as _save

LINE_SEGMENT = "A=>B"
#: Okabe-Ito colours (told apart with colour-blindness too), without red or vermillion: red is _FAIL's alone
_JOINT_COLORS = ["#0072B2", "#E69F00", "#009E73", "#56B4E9", "#CC79A7", "#8C564B"]
_SHADE = "#f2c14e"
_FAIL = "#d1001f"


class PlotError(ScenarioError):
    """A plot cannot be drawn from what it was given."""


def resolve_scene(scene=None):
    """The :class:`twin.scene.SceneDescription` to draw: the lab layout, a dict of its fields, or a scene.

    The layout's numbers live in one place, the twin's scene description
    (``docs/arm.md`` defaults), so a plot always shows what the twin built.
    """
    from twin.errors import ConfigError
    from twin.scene import SceneDescription, scene_from_dict

    if scene is None:
        return SceneDescription()
    if isinstance(scene, SceneDescription):
        return scene
    if isinstance(scene, dict):
        try:
            return scene_from_dict(scene, source="plot scene")
        except ConfigError as e:
            raise PlotError(str(e)) from e
    raise PlotError(f"plot scene: expected a SceneDescription or a dict of its fields, got {type(scene).__name__}")


def _spans(t, labels, name=LINE_SEGMENT):
    """``(t_start, t_end)`` of each contiguous run of ``labels == name``."""
    if labels is None:
        return []
    m = np.asarray([x == name for x in labels])
    if not m.any():
        return []
    d = np.diff(np.concatenate([[0], m.astype(int), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return [(float(t[i]), float(t[j]) + dt) for i, j in zip(starts, ends)]


def _shade(ax, spans, label=True):
    for k, (a, b) in enumerate(spans):
        ax.axvspan(a, b, color=_SHADE, alpha=0.3, lw=0, label="A=>B line" if (label and k == 0) else None)


def _log_labels(log):
    if log is None or "segment" not in log.df.columns:
        return None
    return log.df["segment"].astype(object).where(log.df["segment"].notna(), "").to_numpy(object)


def _exp_fields(e):
    get = (lambda k, d=None: e.get(k, d)) if isinstance(e, dict) else (lambda k, d=None: getattr(e, k, d))
    msg = get("message", get("detail"))
    if msg is None and get("actual") is not None:
        actual = get("actual")
        msg = f"got {actual:.4g}" if isinstance(actual, float) else f"got {actual}"
    return str(get("name", "?")), bool(get("passed", True)), get("time"), msg


#: Colours of the event kinds on the joint plot's time axis (others grey).
_EVENT_COLORS = {"grip": "#2ca02c", "release": "#1f77b4", "grip_lost": _FAIL, "stall": "#9467bd",
                 "strike": "#ff7f0e", "knock": "#8c564b"}


def _events(ax_q, ax_v, events):
    """Each event as a thin vertical line over both axes, its kind (and block) written at the top."""
    for e in events:
        when = float(e["time"])
        c = _EVENT_COLORS.get(e["kind"], "#7f7f7f")
        for ax in (ax_q, ax_v):
            ax.axvline(when, color=c, lw=0.9, ls="-.", alpha=0.8)
        label = e["kind"] + (f" {e['block']}" if e.get("block") else "")
        ax_v.annotate(label, xy=(when, 0.0), xycoords=("data", "axes fraction"), xytext=(2, 3),
                      textcoords="offset points", color=c, fontsize=7, rotation=90)


def plot_run(log, path, expectations=None, samples=None, *, title: str | None = None, events=None) -> Path:
    """Joint angles (deg) and velocities (deg/s) over time, written to ``path`` (PNG).

    ``log``: a :class:`scenarios.logs.format.Log` (measured solid, commanded dashed;
    may be None when ``samples`` is given); ``samples``: a
    :class:`planner.Samples` of the plan, drawn dotted (or alone); the
    ``A=>B`` segments are shaded. ``expectations``: objects or dicts with
    ``name``, ``passed`` and optionally ``time`` (s), ``message`` or ``actual``; failed
    ones with a time get a red vertical line and label, failed ones
    without a time are listed in red under the title. ``events``: the
    run's events (dicts with ``time``, ``kind``, ``block``, as in
    ``events.csv``), drawn as dash-dotted lines labelled on the time axis.
    """
    if log is None and samples is None:
        raise PlotError("plot_run: give a log, samples, or both")
    plt = _plt()
    fig, (ax_q, ax_v) = plt.subplots(2, 1, figsize=(13, 8.5), sharex=True)
    if log is not None:
        t, labels, has_cmd = _draw_log_joints(ax_q, ax_v, log)
    else:
        t, labels, has_cmd = samples.t, samples.labels, False
    if samples is not None:
        for j in range(N_JOINTS):
            c = _JOINT_COLORS[j]
            ax_q.plot(samples.t, np.degrees(samples.q[:, j]), color=c, lw=1.0, ls=":")
            ax_v.plot(samples.t, np.degrees(samples.qd[:, j]), color=c, lw=1.0, ls=":")
    spans = _spans(t, labels)
    _shade(ax_q, spans)
    _shade(ax_v, spans, label=False)
    _events(ax_q, ax_v, events or [])
    notes = _mark_failures(ax_q, ax_v, expectations or [])
    ax_q.set_ylabel("joint angle (deg)")
    ax_v.set_ylabel("joint velocity (deg/s)")
    ax_v.set_xlabel("time (s)")
    for ax in (ax_q, ax_v):
        ax.grid(True, alpha=0.3)
        ax.set_xlim(float(t[0]), float(t[-1]))
    nfail = sum(1 for e in expectations or [] if not _exp_fields(e)[1])
    handles = _run_legend(log is not None, has_cmd, samples is not None, bool(spans), events or [],
                          nfail if expectations else None)
    ax_q.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=9, frameon=False)
    name = title or (f"run {Path(str(log.path)).parent.name}/{Path(str(log.path)).name}" if log is not None
                     else "planned motion")
    head = f"{name}: joint angles and velocities"
    if expectations:
        head += f"  ({len(expectations) - nfail} of {len(expectations)} expectations hold)"
    fig.suptitle(head, fontsize=13)
    if notes:
        fig.text(0.5, 0.935, "FAILED: " + "; ".join(notes)[:200], color=_FAIL, fontsize=10, ha="center")
    fig.tight_layout(rect=(0, 0, 1, 0.93 if notes else 0.96))
    return _save(fig, path)


def _draw_log_joints(ax_q, ax_v, log):
    """A log's measured (solid) and commanded (dashed) joints on the angle and velocity axes;
    ``(t, labels, has_commands)``."""
    t = log.t
    q = np.degrees(log.joints("q"))
    qd = np.degrees(log.joints("qd")) if log.has(*[f"qd_{j}" for j in range(1, 7)]) else \
        np.degrees(np.gradient(log.joints("q"), t, axis=0))
    for j in range(N_JOINTS):
        ax_q.plot(t, q[:, j], color=_JOINT_COLORS[j], lw=1.4)
        ax_v.plot(t, qd[:, j], color=_JOINT_COLORS[j], lw=1.2)
    has_cmd = log.has(*[f"q_cmd_{j}" for j in range(1, 7)])
    if has_cmd:
        qc = np.degrees(log.joints("q_cmd"))
        qdc = np.degrees(log.joints("qd_cmd")) if log.has(*[f"qd_cmd_{j}" for j in range(1, 7)]) else \
            np.degrees(np.gradient(log.joints("q_cmd"), t, axis=0))
        for j in range(N_JOINTS):
            ax_q.plot(t, qc[:, j], color=_JOINT_COLORS[j], lw=1.1, ls="--", alpha=0.9)
            ax_v.plot(t, qdc[:, j], color=_JOINT_COLORS[j], lw=1.0, ls="--", alpha=0.9)
    return t, _log_labels(log), has_cmd


def _mark_failures(ax_q, ax_v, expectations) -> list:
    """A red line and label at the time of each failed expectation that has one; the others' texts."""
    notes = []
    for e in expectations:
        name, passed, when, msg = _exp_fields(e)
        if passed:
            continue
        if when is not None and np.isfinite(float(when)):
            for ax in (ax_q, ax_v):
                ax.axvline(float(when), color=_FAIL, lw=1.8, ls="-")
            ax_q.annotate(f"FAIL {name}", xy=(float(when), 1.0), xycoords=("data", "axes fraction"),
                          xytext=(3, -12), textcoords="offset points", color=_FAIL, fontsize=9,
                          fontweight="bold", rotation=0)
            ax_v.plot([float(when)], [0.0], marker="v", color=_FAIL, ms=10, zorder=5)
        else:
            notes.append(name + (f": {msg}" if msg else ""))
    return notes


def _run_legend(measured: bool, commanded: bool, planned: bool, line: bool, events, nfail) -> list:
    """The joint plot's legend: joints, line styles, the A=>B shading, event kinds and failures
    (``nfail`` None: no expectations)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [Line2D([], [], color=_JOINT_COLORS[j], lw=2, label=f"joint {j + 1}") for j in range(N_JOINTS)]
    if measured:
        handles.append(Line2D([], [], color="k", lw=1.4, label="measured"))
    if commanded:
        handles.append(Line2D([], [], color="k", lw=1.1, ls="--", label="commanded"))
    if planned:
        handles.append(Line2D([], [], color="k", lw=1.0, ls=":", label="planned"))
    if line:
        handles.append(Patch(color=_SHADE, alpha=0.3, label="A=>B line"))
    for kind in dict.fromkeys(e["kind"] for e in events):
        handles.append(Line2D([], [], color=_EVENT_COLORS.get(kind, "#7f7f7f"), lw=0.9, ls="-.",
                              label=f"event: {kind}"))
    if nfail is not None:
        handles.append(Line2D([], [], color=_FAIL, lw=1.8, label=f"expectation failed ({nfail})"))
    return handles


def plot_compare(a, b, result, path, *, title: str | None = None) -> Path:
    """Log ``a`` against ``b`` per joint (deg) on the aligned time base, their difference, and the cup error.

    ``result``: the :class:`scenarios.logs.compare.CompareResult` of
    ``compare_logs(a, b)`` (recomputed when it carries no aligned series).
    """
    from .compare import compare_logs, fmt_number

    if result is None or getattr(result, "t", None) is None:
        result = compare_logs(a, b)
    plt = _plt()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    t, qa, qb = result.t, np.degrees(result.qa), np.degrees(result.qb)
    joints = list(result.joints)
    n = len(joints)
    fig, axes = plt.subplots(n + 1, 2, figsize=(14, 2.0 * (n + 1) + 1.2), sharex=True, squeeze=False)
    spans = _spans(t, result.labels)
    la, lb = Path(str(result.a)).name, Path(str(result.b)).name
    if la == lb:
        la, lb = str(result.a), str(result.b)
    for r, j in enumerate(joints):
        ax, axd = axes[r]
        ax.plot(t, qa[:, r], color="#1f77b4", lw=1.3)
        ax.plot(t, qb[:, r], color="#ff7f0e", lw=1.1, ls="--")
        d = np.degrees(np.angle(np.exp(1j * np.radians(qb[:, r] - qa[:, r]))))
        axd.plot(t, d, color="#444444", lw=1.0)
        axd.axhline(0, color="k", lw=0.6)
        ax.set_ylabel(f"joint {j}\n(deg)")
        axd.set_ylabel(f"b - a, joint {j}\n(deg)")
        axd.set_title(f"rms {result.joint_rms_deg[r]:.3f} deg, max {result.joint_max_deg[r]:.3f} deg",
                      fontsize=9, loc="right", pad=2)
        for x in (ax, axd):
            _shade(x, spans, label=False)
            x.grid(True, alpha=0.3)
    ax, axd = axes[n]
    ax.plot(t, result.cup_a[:, 2] * 1000, color="#1f77b4", lw=1.3)
    ax.plot(t, result.cup_b[:, 2] * 1000, color="#ff7f0e", lw=1.1, ls="--")
    ax.set_ylabel("cup z\n(mm)")
    cerr = np.linalg.norm(result.cup_b - result.cup_a, axis=1) * 1000
    axd.plot(t, cerr, color=_FAIL, lw=1.0)
    axd.set_ylabel("cup error\n|b - a| (mm)")
    axd.set_title(f"rms {result.cup_rms_mm:.2f} mm, max {result.cup_max_mm:.2f} mm", fontsize=9, loc="right", pad=2)
    for x in (ax, axd):
        _shade(x, spans, label=False)
        x.grid(True, alpha=0.3)
        x.set_xlabel("time (s, clock of a)")
    handles = [Line2D([], [], color="#1f77b4", lw=1.5, label=f"a: {la}"),
               Line2D([], [], color="#ff7f0e", lw=1.3, ls="--", label=f"b: {lb} (shifted by latency)"),
               Line2D([], [], color="#444444", lw=1.0, label="difference b - a")]
    if spans:
        handles.append(Patch(color=_SHADE, alpha=0.3, label="A=>B line"))
    fig.legend(handles=handles, loc="upper center", ncol=4, fontsize=9, frameon=False, bbox_to_anchor=(0.5, 0.965))
    verdict = "" if not result.tolerances else ("  PASSED" if result.passed else "  FAILED")
    fig.suptitle((title or "compare a vs b") + f": latency {fmt_number(result.latency_s * 1000, '+.1f')} ms"
                 f", cup rms {result.cup_rms_mm:.2f} mm{verdict}", fontsize=13,
                 color=_FAIL if verdict == "  FAILED" else "k")
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return _save(fig, path)


def _rect(ax, x0, x1, y0, y1, **kw):
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, **kw))


def _walls(sc):
    """The two slot walls as ``(4, 2)`` x-y corner polygons (from the scene's own wall geometry)."""
    out = []
    for centre, half, yaw in sc.slot_walls():
        u = np.array([np.cos(yaw), np.sin(yaw)])
        nrm = np.array([-u[1], u[0]])
        c, h, w = centre[:2], half[0], half[1]
        out.append(np.array([c - h * u - w * nrm, c + h * u - w * nrm, c + h * u + w * nrm, c - h * u + w * nrm]))
    return out


def _path_of(planned):
    """``(K, 3)`` cup positions from an array, a :class:`planner.Samples` or a :class:`planner.Plan`."""
    if planned is None:
        return None
    from planner import Plan, Samples

    if isinstance(planned, Plan):
        planned = planned.sample(0.01)
    if isinstance(planned, Samples):
        return fk(planned.q)[:, :3, 3]
    arr = np.asarray(planned, dtype=float)
    if arr.ndim != 2 or arr.shape[1] not in (3, N_JOINTS):
        raise PlotError(f"plot_cup_path(planned): expected (K, 3) positions, (K, 6) joints, Samples or Plan; "
                        f"got shape {arr.shape}")
    return fk(arr)[:, :3, 3] if arr.shape[1] == N_JOINTS else arr


def plot_cup_path(log, path, scene=None, planned=None, *, title: str | None = None) -> Path:
    """Suction-point path from above (x-y), the side (x-z) and along the slot (y-z), to ``path`` (PNG).

    ``log``: measured cup path from ``cup_x/y/z`` (FK of ``q`` without them),
    commanded from ``cup_cmd_x/y/z`` (or FK of ``q_cmd``); may be None when
    ``planned`` is given. ``scene``: a :class:`twin.scene.SceneDescription`, a dict of its
    fields, or an object having some of them (a twin scene); ``planned``:
    ``(K, 3)`` positions, ``(K, 6)`` joints, Samples or a Plan.
    """
    sc = resolve_scene(scene)
    if log is None and planned is None:
        raise PlotError("plot_cup_path: give a log, a planned path, or both")
    plt = _plt()
    meas = cmd = labels = None
    if log is not None:
        meas = log.df[["cup_x", "cup_y", "cup_z"]].to_numpy(float) if log.has("cup_x", "cup_y", "cup_z") \
            else fk(log.joints("q"))[:, :3, 3]
        if log.has("cup_cmd_x", "cup_cmd_y", "cup_cmd_z"):
            cmd = log.df[["cup_cmd_x", "cup_cmd_y", "cup_cmd_z"]].to_numpy(float)
        elif log.has(*[f"q_cmd_{j}" for j in range(1, 7)]):
            cmd = fk(log.joints("q_cmd"))[:, :3, 3]
        labels = _log_labels(log)
    plan = _path_of(planned)

    fig, axes = plt.subplots(1, 3, figsize=(17, 6.2), gridspec_kw={"width_ratios": [1.15, 1.15, 0.8]})
    views = [(axes[0], 0, 1, "from above (x-y)", "x (m)", "y (m)"),
             (axes[1], 0, 2, "from the side (x-z)", "x (m)", "z (m)"),
             (axes[2], 1, 2, "along the slot (y-z)", "y (m)", "z (m)")]
    for ax, i, k, name, xl, yl in views:
        _draw_scene(ax, sc, i, k)
        _draw_paths(ax, i, k, plan, cmd, meas, labels)
        _mark_slot_ends(ax, sc, i, k)
        ax.set_title(name)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    handles = _cup_legend(sc, meas is not None, cmd is not None, plan is not None)
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 8), fontsize=9, frameon=False)
    name = title or (f"{Path(str(log.path)).name}" if log is not None else "planned path")
    fig.suptitle(f"{name}: suction-point path", fontsize=13)
    fig.tight_layout(rect=(0, 0.07, 1, 0.95))
    return _save(fig, path)


_WALL_STYLE = dict(facecolor="#7f7f7f", edgecolor="#404040", alpha=0.55, hatch="//")


def _draw_scene(ax, sc, i: int, k: int) -> None:
    """The platform, blocks, pad and slot walls in the view of axes ``i`` (horizontal) and ``k``."""
    from matplotlib.patches import Polygon

    bs = sc.block_size / 2
    px, py = sc.platform_center
    pw, ph = sc.platform_size
    qx, qy = sc.pad_center
    qw, qh = sc.pad_size
    if (i, k) == (0, 1):
        _rect(ax, px - pw / 2, px + pw / 2, py - ph / 2, py + ph / 2, facecolor="#d9d9d9", edgecolor="#999999")
        _rect(ax, qx - qw / 2, qx + qw / 2, qy - qh / 2, qy + qh / 2, facecolor="#b7e4c7", edgecolor="#40916c")
        for bx, by in sc.blocks:
            _rect(ax, bx - bs, bx + bs, by - bs, by + bs, facecolor="#e9c46a", edgecolor="#8a6d1d")
        for poly in _walls(sc):
            ax.add_patch(Polygon(poly, closed=True, **_WALL_STYLE))
        return
    lo = {0: (px - pw / 2, px + pw / 2), 1: (py - ph / 2, py + ph / 2)}[i]
    _rect(ax, lo[0], lo[1], 0.0, sc.platform_top, facecolor="#d9d9d9", edgecolor="#999999")
    lo = {0: (qx - qw / 2, qx + qw / 2), 1: (qy - qh / 2, qy + qh / 2)}[i]
    _rect(ax, lo[0], lo[1], 0.0, sc.pad_top, facecolor="#b7e4c7", edgecolor="#40916c")
    for blk in sc.blocks:
        c = blk[i]
        _rect(ax, c - bs, c + bs, sc.platform_top, sc.platform_top + sc.block_size,
              facecolor="#e9c46a", edgecolor="#8a6d1d")
    for poly in _walls(sc):
        h = poly[:, i]
        _rect(ax, h.min(), h.max(), 0.0, sc.slot_wall_top, **_WALL_STYLE)
    ax.axhline(0.0, color="#555555", lw=1.0)


def _draw_paths(ax, i: int, k: int, plan, cmd, meas, labels) -> None:
    """Planned (dotted), commanded (dashed) and measured cup paths, the measured A=>B line in orange."""
    if plan is not None:
        ax.plot(plan[:, i], plan[:, k], color="#2a9d8f", lw=1.4, ls=":", zorder=3)
    if cmd is not None:
        ax.plot(cmd[:, i], cmd[:, k], color="#555555", lw=1.0, ls="--", zorder=3)
    if meas is not None:
        ax.plot(meas[:, i], meas[:, k], color="#1d4e89", lw=1.4, zorder=4)
        if labels is not None:
            seg = np.where(np.array([x == LINE_SEGMENT for x in labels]), 1.0, np.nan)
            ax.plot(meas[:, i] * seg, meas[:, k] * seg, color="#e76f51", lw=2.6, zorder=5)


def _mark_slot_ends(ax, sc, i: int, k: int) -> None:
    """The slot's ends A (circle) and B (square), named."""
    A, B = np.asarray(sc.slot_a, float), np.asarray(sc.slot_b, float)
    ax.plot([A[i]], [A[k]], "o", color="k", ms=6, zorder=6)
    ax.plot([B[i]], [B[k]], "s", color="k", ms=6, zorder=6)
    if abs(A[i] - B[i]) + abs(A[k] - B[k]) < 1e-3:
        ax.annotate("A, B", (A[i], A[k]), xytext=(-8, 8), textcoords="offset points", fontsize=11,
                    fontweight="bold", ha="right")
        return
    for p_, name_ in ((A, "A"), (B, "B")):
        ax.annotate(name_, (p_[i], p_[k]), xytext=(5, 6), textcoords="offset points", fontsize=11,
                    fontweight="bold")


def _cup_legend(sc, measured: bool, commanded: bool, planned: bool) -> list:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = []
    if measured:
        handles += [Line2D([], [], color="#1d4e89", lw=1.4, label="measured cup path"),
                    Line2D([], [], color="#e76f51", lw=2.6, label="measured, A=>B line")]
    if commanded:
        handles.append(Line2D([], [], color="#555555", lw=1.0, ls="--", label="commanded"))
    if planned:
        handles.append(Line2D([], [], color="#2a9d8f", lw=1.4, ls=":", label="planned"))
    handles += [Patch(**_WALL_STYLE, label="slot walls"),
                Patch(facecolor="#e9c46a", edgecolor="#8a6d1d",
                      label=f"blocks at the start ({sc.block_size * 100:.0f} cm)"),
                Patch(facecolor="#d9d9d9", edgecolor="#999999", label="pick platform"),
                Patch(facecolor="#b7e4c7", edgecolor="#40916c", label="target pad")]
    return handles
