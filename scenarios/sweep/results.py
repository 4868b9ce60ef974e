"""The result table and the sweep folder: one JSON record per run done (resume), the table read and written."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from ..files import atomic_write
from .spec import NONDETERMINISTIC_COLUMNS, RUN_COLUMNS, Sweep, SweepError, _canon


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: the table, the summary, the files, and the counts."""

    sweep: Sweep
    out: Path
    table: object  # pandas.DataFrame
    summary: dict
    table_path: Path
    plots: list
    ran: int
    skipped: int

    @property
    def counts(self) -> dict:
        return self.summary["counts"]


def default_out(sweep: Sweep) -> Path:
    return Path("sweeps") / sweep.name


def _write_json(path: Path, obj) -> None:
    atomic_write(path, json.dumps(obj, indent=1, default=str, allow_nan=True))


def load_done(out: Path) -> dict:
    """``run_id -> record`` of the runs already stored in a sweep folder."""
    done = {}
    d = Path(out) / "results"
    if d.is_dir():
        for p in d.glob("*.json"):
            try:
                rec = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue  # a half-written file from a crash: that run is simply done again
            if isinstance(rec, dict) and rec.get("run_id") == p.stem:
                done[p.stem] = rec
    return done


def _cell(v):
    if isinstance(v, (list, dict, tuple)):
        return _canon(v)
    return v


def results_table(sweep: Sweep, records: dict):
    """One row per run done (in the sweep's order): run, parameters, status, every metric."""
    import pandas as pd

    rows = []
    metric_names: list[str] = []
    seen = set()
    reserved = set(RUN_COLUMNS) | set(sweep.param_keys)
    for r in sweep.runs:
        rec = records.get(r.run_id)
        if rec is None:
            continue
        row = {"run": r.index, "run_id": r.run_id}
        for k in sweep.param_keys:
            row[k] = _cell(r.params[k])
        row.update({"seed": r.seed, "status": rec.get("status"), "passed": bool(rec.get("passed")),
                    "failed": rec.get("failed") or "", "skipped": rec.get("skipped") or "",
                    "fault": rec.get("fault") or "",
                    "error": rec.get("error") or "", "log": rec.get("log") or "",
                    "wall_time_s": rec.get("wall_time_s"), "cpu_time_s": rec.get("cpu_time_s")})
        for k, v in (rec.get("metrics") or {}).items():
            col = f"metric.{k}" if k in reserved else k
            row[col] = v
            if col not in seen:
                seen.add(col)
                metric_names.append(col)
        rows.append(row)
    cols = ["run", "run_id", *sweep.param_keys, "seed", "status", "passed", "failed", "skipped", "fault", "error",
            "log", "wall_time_s", "cpu_time_s", *sorted(metric_names)]
    df = pd.DataFrame(rows, columns=cols)
    for c in sorted(metric_names):
        vals = [v for v in df[c] if v is not None and not (isinstance(v, float) and math.isnan(v))]
        if vals and all(isinstance(v, bool) for v in vals):
            df[c] = df[c].astype("boolean")
        elif vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    for c in NONDETERMINISTIC_COLUMNS:
        df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    return df.reset_index(drop=True)


def write_table(df, out: Path) -> Path:
    """``results.parquet`` when pyarrow is installed, else ``results.csv``; returns the path written."""
    out = Path(out)
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        path = out / "results.csv"
        df.to_csv(path, index=False)
        (out / "results.parquet").unlink(missing_ok=True)
        return path
    path = out / "results.parquet"
    atomic_write(path, None, write=lambda tmp: df.to_parquet(tmp, index=False))
    (out / "results.csv").unlink(missing_ok=True)
    return path


def read_results(out) -> "object":
    """The result table of a sweep folder (Parquet or CSV), as a pandas DataFrame."""
    import pandas as pd

    out = Path(out)
    if (out / "results.parquet").exists():
        return pd.read_parquet(out / "results.parquet")
    if (out / "results.csv").exists():
        return pd.read_csv(out / "results.csv", keep_default_na=False, na_values=[""])
    raise SweepError(f"{out}: no results.parquet or results.csv; is this a sweep folder?")


def comparable(df):
    """The table without the columns that depend on timing (for comparing two executions)."""
    return df.drop(columns=[c for c in NONDETERMINISTIC_COLUMNS if c in df.columns]).reset_index(drop=True)
