"""What a sweep's table says: the pass/fail boundary, the monotonic check, the summary and its text."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .results import SweepResult
from .spec import FAULT_KEY, STATUSES, Sweep, _fmt, _plain, runs_on


def _known(df):
    return df[df["status"].isin(["passed", "failed"])]


def _numeric_axes(sweep: Sweep) -> list[str]:
    return [a.key for a in sweep.axes if a.numeric and a.target != FAULT_KEY]


def boundary(df, axis: str, others: list[str], direction: int = 1) -> list[dict]:
    """For each combination of ``others``, where passing starts along ``axis``.

    ``direction`` +1: larger values should pass (a torque limit); -1: smaller
    values should pass (a block mass). Each group gives ``passes_from`` (the
    weakest value from which every stronger value passes), ``fails_at`` (the
    strongest failing value), ``monotonic`` (every failure is weaker than every
    pass) and the counts. Runs that errored or were lost are left out.
    """
    known = _known(df)
    out = []
    groups = known.groupby(others, sort=True, dropna=False) if others else [((), known)]
    for key, g in groups:
        key = key if isinstance(key, tuple) else (key,)
        s = g[axis].astype(float) * direction
        order = np.argsort(s.to_numpy(), kind="stable")
        vals = s.to_numpy()[order]
        ok = g["passed"].to_numpy(bool)[order]
        passes_from = None
        for i in range(len(vals) - 1, -1, -1):  # walk down from the strongest while everything passes
            if not ok[i]:
                break
            passes_from = vals[i]
        fails = vals[~ok]
        passes = vals[ok]
        mono = not (len(fails) and len(passes)) or fails.max() < passes.min()
        out.append({"where": {k: _plain(v) for k, v in zip(others, key)},
                    "passes_from": None if passes_from is None else float(passes_from * direction),
                    "fails_at": None if not len(fails) else float(fails.max() * direction),
                    "monotonic": bool(mono), "runs": int(len(vals)), "passed": int(ok.sum())})
    return out


def monotonic_violations(df, axes: list[tuple[str, int]], others: list[str] = ()) -> list[dict]:
    """Pairs of runs where the weaker one passes and the stronger one fails.

    ``axes``: ``(column, direction)``; run i is weaker than run j when it is no
    stronger in every one of them (``direction`` -1: a larger value is weaker)
    and equal in every column of ``others``.
    """
    known = _known(df).reset_index(drop=True)
    if not len(known):
        return []
    names = [a for a, _ in axes]
    rest = [c for c in others if c not in names]
    X = np.column_stack([known[a].astype(float).to_numpy() * d for a, d in axes])
    ok = known["passed"].to_numpy(bool)
    same = np.ones((len(known), len(known)), bool)
    for c in rest:
        v = known[c].astype(str).to_numpy()
        same &= v[:, None] == v[None, :]
    weaker = np.all(X[:, None, :] <= X[None, :, :], axis=2) & same  # weaker[i, j]: i no stronger than j
    bad = np.argwhere(weaker & ok[:, None] & ~ok[None, :])
    return [{"weaker_passes": int(known.loc[i, "run"]), "stronger_fails": int(known.loc[j, "run"]),
             "weaker": {a: _plain(known.loc[i, a]) for a in names},
             "stronger": {a: _plain(known.loc[j, a]) for a in names}} for i, j in bad[:50]]


def summarise(sweep: Sweep, df, *, out: Path | None = None, ran: int = 0, skipped: int = 0,
              elapsed: float = 0.0, executor: str = "") -> dict:
    counts = {s: int((df["status"] == s).sum()) for s in STATUSES} if len(df) else {s: 0 for s in STATUSES}
    counts["runs"] = len(sweep.runs)
    counts["done"] = int(len(df))
    exps = [str(e) for e in sweep.expectations()]
    summ = {"sweep": sweep.name, "file": str(sweep.path), "base": sweep.base, "backend": sweep.backend,
            "accuracy": sweep.mode, "seed": sweep.seed,
            "axes": {a.key: {"section": a.section, "target": a.target,
                             **({"values": list(a.values)} if a.section == "grid" else {"dist": a.dist})}
                     for a in sweep.axes},
            "n_random": sweep.n_random, "expect": exps, "counts": counts, "ran_now": ran,
            "skipped_done": skipped, "elapsed_s": elapsed, "executor": executor,
            "not_measured": sorted({x for v in (df["skipped"] if len(df) else []) for x in str(v).split("; ") if x})}
    mono = sweep.report.get("monotonic")
    if mono and len(df):
        rest = [k for k in sweep.param_keys if sweep.axis(k).target != FAULT_KEY]
        along = []
        for axis, direction in mono:
            others = [k for k in rest if k != axis]
            along.append({"axis": axis, "direction": "increasing" if direction > 0 else "decreasing",
                          "groups": boundary(df, axis, others, direction)})
        viol = monotonic_violations(df, mono, [k for k in rest if k not in {a for a, _ in mono}])
        summ["boundary"] = {**along[0], "passes_when": exps, "monotonic_axes": [a for a, _ in mono],
                            "monotonic": not viol and all(g["monotonic"] for b in along for g in b["groups"]),
                            "violations": viol, "along": along}
    return summ


def summary_text(result: SweepResult) -> str:
    s = result.summary
    c = s["counts"]
    on = runs_on(s["backend"], s.get("accuracy"))
    lines = [f"sweep {s['sweep']}: {c['runs']} runs on {on} ({result.ran} run now, {result.skipped} already done): "
             f"{c['passed']} passed, {c['failed']} failed, {c['error']} errors, {c['lost']} lost"
             + (f", {c['timeout']} timed out" if c["timeout"] else "")
             + (f"  [{s['elapsed_s']:.1f} s on {s['executor']}]" if result.ran else "")]
    if s["expect"]:
        lines.append(f"a run passes when: {', '.join(s['expect'])}")
    if s.get("not_measured"):
        lines.append(f"not measured on {s['backend']} (skipped): {', '.join(s['not_measured'])}")
    b = s.get("boundary")
    if b:
        for a in b.get("along", [b]):
            rel = ">=" if a["direction"] == "increasing" else "<="
            lines.append(f"pass/fail boundary along {a['axis']}:")
            for g in a["groups"]:
                where = ", ".join(f"{k} = {_fmt(v)}" for k, v in g["where"].items()) or "all runs"
                if g["passes_from"] is None:
                    what = "fails everywhere in the range"
                elif g["fails_at"] is None:
                    what = "passes everywhere in the range"
                else:
                    what = f"passes at {rel} {_fmt(g['passes_from'])}, fails at {_fmt(g['fails_at'])}"
                    what += "" if g["monotonic"] else "  (NOT monotonic)"
                lines.append(f"  {where}: {what}  ({g['passed']}/{g['runs']} pass)")
        if b["monotonic"]:
            lines.append(f"monotonic: yes, in {', '.join(b['monotonic_axes'])} (a weaker setting never passes "
                         "where a stronger one fails)")
        else:
            v = b["violations"][:3]
            lines.append(f"monotonic: NO ({len(b['violations'])} violation(s)), e.g. " +
                         "; ".join(f"run {x['weaker_passes']} {x['weaker']} passes but run {x['stronger_fails']} "
                                   f"{x['stronger']} fails" for x in v))
    errs = result.table[result.table["status"].isin(["error", "lost", "timeout"])] if len(result.table) else []
    for _, r in list(errs.iterrows())[:5] if len(errs) else []:
        lines.append(f"  run {r['run']} ({r['status']}): {r['error']}")
    lines.append(f"table: {result.table_path}")
    lines.append(f"summary: {result.out / 'summary.json'}")
    if result.plots:
        lines.append("plots: " + ", ".join(str(p) for p in result.plots))
    return "\n".join(lines)
