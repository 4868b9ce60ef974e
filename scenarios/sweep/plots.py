"""The sweep's plots: the heatmap over two axes and a metric against one axis (PNG)."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..logs.figures import pyplot, save_figure
from .analysis import _numeric_axes
from .spec import FAULT_KEY, Sweep, _fmt


def _threshold(sweep: Sweep, metric: str):
    for e in sweep.expectations():
        if e.metric == metric and not isinstance(e.value, bool):
            return e
    return None


def _plot_metrics(sweep: Sweep, df) -> list[str]:
    """The metrics to draw: the [report] ones this table has, else the first numeric [expect] metric."""
    ms = [m for m in sweep.report.get("metric", []) if m in df.columns]
    if ms:
        return ms
    for e in sweep.expectations():
        if e.metric in df.columns and not isinstance(e.value, bool):
            return [e.metric]
    return []


def _label(key: str) -> str:
    m = re.match(r"profile\.joint(\d)\.tau_max$|profile\.servo\.tau_max\[(\d)\]$", key)
    if m:
        return f"joint {m.group(1) or m.group(2)} torque limit tau_max (N m)  [{key}]"
    return key


def make_plots(sweep: Sweep, df, out: Path) -> list[Path]:
    """The heatmap over two axes and the metric-vs-axis plot the sweep's [report] asks for (or defaults)."""
    made = []
    metrics = _plot_metrics(sweep, df)
    numeric = _numeric_axes(sweep)
    multi = [a for a in numeric if sweep.axis(a).section == "random" or len(sweep.axis(a).values) > 1]
    hm = sweep.report.get("heatmap") or (multi[:2] if len(multi) >= 2 else None)
    line = sweep.report.get("line") or (multi[0] if multi else None)
    if hm and metrics:
        made.append(plot_heatmap(sweep, df, hm[0], hm[1], metrics[0], out / "heatmap.png"))
    if line:
        for m in metrics:
            made.append(plot_metric_vs_axis(sweep, df, line, m, out / f"{m}_vs_{_slug(line)}.png"))
    return made


def _slug(key: str) -> str:
    return re.sub(r"[^\w.-]+", "_", key).strip("_")


def plot_heatmap(sweep: Sweep, df, x: str, y: str, metric: str, path: Path) -> Path:
    """``metric`` over axes ``x`` and ``y``, each cell marked PASS/FAIL, the pass/fail boundary drawn.

    Grid axes give a cell per combination (the mean metric and the share of
    passing runs over any other axes); random axes give a scatter plot.
    """
    plt = pyplot()
    ax_x, ax_y = sweep.axis(x), sweep.axis(y)
    fig, ax = plt.subplots(figsize=(8.6, 6.2))
    exp = _threshold(sweep, metric)
    cond = ", ".join(str(e) for e in sweep.expectations()) or "no [expect]"
    if ax_x.section == "grid" and ax_y.section == "grid":
        _heatmap_cells(fig, ax, df, x, y, metric, sorted(set(ax_x.values)), sorted(set(ax_y.values)))
    else:
        _heatmap_scatter(fig, ax, df, x, y, metric)
    ax.set_xlabel(_label(x))
    ax.set_ylabel(_label(y))
    title = f"{sweep.name}: {metric} over {len(df)} runs on {sweep.on}"
    ax.set_title(f"{title}\npass = {cond}" + (f"; threshold {exp}" if exp and exp.metric != metric else ""),
                 fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def _heatmap_cells(fig, ax, df, x: str, y: str, metric: str, xs: list, ys: list) -> None:
    """A cell per grid point ``(xs[j], ys[i])``: the mean metric, PASS/FAIL (or the share passing), the boundary."""
    from matplotlib.patches import Patch, Rectangle

    M = np.full((len(ys), len(xs)), np.nan)
    P = np.full((len(ys), len(xs)), np.nan)
    N = np.zeros((len(ys), len(xs)), int)
    E = np.zeros((len(ys), len(xs)), int)
    for (vx, vy), g in df.groupby([x, y]):
        i, j = ys.index(vy), xs.index(vx)
        k = g[g["status"].isin(["passed", "failed"])]
        N[i, j] = len(k)
        E[i, j] = len(g) - len(k)
        if len(k):
            vals = pd_numeric(k[metric])
            M[i, j] = np.nanmean(vals) if np.isfinite(vals).any() else np.nan
            P[i, j] = k["passed"].astype(bool).mean()
    im = ax.imshow(M, origin="lower", cmap="viridis", aspect="auto")
    cb = fig.colorbar(im, ax=ax)
    cb.set_label(metric + (" (mean)" if N.max() > 1 else ""))
    finite = M[np.isfinite(M)]
    mid = (finite.min() + finite.max()) / 2 if finite.size else 0
    for i in range(len(ys)):
        for j in range(len(xs)):
            if N[i, j] == 0:
                txt, col = ("ERR" if E[i, j] else "—"), "#888888"
                ax.add_patch(Rectangle((j - .5, i - .5), 1, 1, color="#dddddd", zorder=1))
            else:
                ok = P[i, j]
                mark = "PASS" if ok == 1 else "FAIL" if ok == 0 else f"{ok * 100:.0f}% pass"
                txt = f"{mark}\n{_fmt(M[i, j]) if np.isfinite(M[i, j]) else ''}"
                col = "black" if np.isfinite(M[i, j]) and M[i, j] > mid else "white"
            ax.text(j, i, txt, ha="center", va="center", fontsize=8, color=col, zorder=3,
                    fontweight="bold" if txt.startswith("FAIL") else "normal")
    # the boundary: a thick line between a passing cell and a failing neighbour
    passed = P >= 0.5
    has = N > 0
    for i in range(len(ys)):
        for j in range(len(xs)):
            if j + 1 < len(xs) and has[i, j] and has[i, j + 1] and passed[i, j] != passed[i, j + 1]:
                ax.plot([j + .5, j + .5], [i - .5, i + .5], color="#ff3030", lw=3, zorder=4)
            if i + 1 < len(ys) and has[i, j] and has[i + 1, j] and passed[i, j] != passed[i + 1, j]:
                ax.plot([j - .5, j + .5], [i + .5, i + .5], color="#ff3030", lw=3, zorder=4)
    ax.set_xticks(range(len(xs)), [_fmt(v) for v in xs])
    ax.set_yticks(range(len(ys)), [_fmt(v) for v in ys])
    ax.legend(handles=[Patch(color="#ff3030", label="pass/fail boundary")], loc="upper left",
              bbox_to_anchor=(0, -0.13), fontsize=8, frameon=False)


def _heatmap_scatter(fig, ax, df, x: str, y: str, metric: str) -> None:
    """Random axes: a point per run, coloured by ``metric``, failures as red-edged crosses."""
    k = df[df["status"].isin(["passed", "failed"])]
    ok = k["passed"].astype(bool).to_numpy()
    vals = pd_numeric(k[metric])
    sc = ax.scatter(k[x][ok], k[y][ok], c=vals[ok], cmap="viridis", marker="o", s=45, label="pass",
                    vmin=np.nanmin(vals) if len(vals) else None, vmax=np.nanmax(vals) if len(vals) else None)
    ax.scatter(k[x][~ok], k[y][~ok], c=vals[~ok], cmap="viridis", marker="X", s=70, edgecolors="#ff3030",
               linewidths=1.2, label="fail", vmin=sc.get_clim()[0], vmax=sc.get_clim()[1])
    fig.colorbar(sc, ax=ax).set_label(metric)
    ax.legend(loc="best", fontsize=8)


def pd_numeric(s) -> np.ndarray:
    import pandas as pd

    return pd.to_numeric(s.astype(object).where(s.notna(), np.nan), errors="coerce").to_numpy(float)


def plot_metric_vs_axis(sweep: Sweep, df, x: str, metric: str, path: Path) -> Path:
    """``metric`` against one axis, one line per combination of the other axes, the threshold drawn."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8.6, 5.4))
    k = df[df["status"].isin(["passed", "failed"])].copy()
    others = [a for a in sweep.param_keys if a != x and sweep.axis(a).target != FAULT_KEY]
    grid_others = [a for a in others if sweep.axis(a).section == "grid"]
    random_present = any(sweep.axis(a).section == "random" for a in others)
    groups = list(k.groupby(grid_others, sort=True)) if grid_others else [((), k)]
    cmap = plt.get_cmap("viridis" if len(groups) > 10 else "tab10")
    for gi, (key, g) in enumerate(groups):
        key = key if isinstance(key, tuple) else (key,)
        color = cmap(gi / max(len(groups) - 1, 1)) if len(groups) > 10 else cmap(gi % 10)
        g = g.sort_values(x)
        xs = g[x].astype(float).to_numpy()
        ys = pd_numeric(g[metric])
        ok = g["passed"].astype(bool).to_numpy()
        label = ", ".join(f"{_short(a)} = {_fmt(v)}" for a, v in zip(grid_others, key)) or metric
        if random_present:
            ax.scatter(xs, ys, color=color, s=14, alpha=0.6, label=label if len(groups) <= 10 else None)
        else:
            ax.plot(xs, ys, "-", color=color, lw=1.4, label=label if len(groups) <= 10 else None)
        ax.scatter(xs[ok], ys[ok], color=color, marker="o", s=36, zorder=3)
        ax.scatter(xs[~ok], ys[~ok], color="#d1001f", marker="x", s=46, zorder=4)
    exp = _threshold(sweep, metric)
    if exp is not None:
        for i, v in enumerate(exp.value if isinstance(exp.value, tuple) else (exp.value,)):
            ax.axhline(float(v), color="#d1001f", ls="--", lw=1.5, label=None if i else f"threshold: pass if {exp}")
    ally = pd_numeric(k[metric]) if len(k) else np.array([])
    ally = ally[np.isfinite(ally)]
    if ally.size and ally.min() >= 0:
        ref = max([abs(float(v)) for v in (exp.value if exp is not None and isinstance(exp.value, tuple)
                                            else (exp.value,) if exp is not None else ())] + [1.0])
        if ally.max() > 30 * ref:  # a few huge values would flatten the threshold region
            ax.set_yscale("symlog", linthresh=ref)
    ax.scatter([], [], color="gray", marker="o", label="run passed")
    ax.scatter([], [], color="#d1001f", marker="x", label="run failed")
    ax.set_xlabel(_label(x))
    ax.set_ylabel(metric)
    cond = ", ".join(str(e) for e in sweep.expectations()) or "no [expect]"
    ax.set_title(f"{sweep.name}: {metric} against {_short(x)} on {sweep.on}\npass = {cond}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return save_figure(fig, path)


def _short(key: str) -> str:
    m = re.match(r"profile\.joint(\d)\.(\w+)$|profile\.servo\.(\w+)\[(\d)\]$", key)
    if m:
        return f"joint{m.group(1)} {m.group(2)}" if m.group(1) else f"joint{m.group(4)} {m.group(3)}"
    return key
