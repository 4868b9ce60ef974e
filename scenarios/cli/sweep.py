"""``rig sweep``: run a parameter sweep on local worker processes or a Dask cluster."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from .common import EXIT_FAIL, EXIT_OK

DESCRIPTION = """\
Run a base scenario many times over a grid and/or random draws of its keys
(a sweep file, TOML; see docs/sweeps.md), one run per worker process at a
time, and write one table with a row per run: the parameters, every metric,
pass/fail, the run's log and any error.

Every run's scenario is built and checked before anything runs. A run that
raises, or whose worker process dies, is recorded (status error / lost) and
the sweep goes on. Re-running the same sweep into the same --out folder skips
the runs already done (--retry-failed runs the errored and lost ones again).

output folder: results.parquet (results.csv without pyarrow), summary.json
(counts, the pass/fail boundary, the monotonic check), heatmap.png and
<metric>_vs_<axis>.png, results/<run_id>.json (one per finished run) and
runs/<run_id>/ (each run's log).

exit codes: 0 every run finished (passing or failing its [expect]) and the
[report] monotonic check holds; 1 a run errored, was lost or timed out, or
the boundary is not monotonic; 2 bad input (the sweep file, an option, the
cluster address).
"""

EPILOG = """\
examples:
  rig sweep joint_torque_sag                       the shipped example, all cores
  rig sweep my_sweep.toml --workers 2 --out sweeps/mine
  rig sweep my_sweep.toml --dask tcp://10.0.0.5:8786
  rig sweep my_sweep.toml --backend kinematic --dry-run
  rig sweep joint_torque_sag --accuracy fast       every run in the twin's fast mode
"""


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return n


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = 0.0
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return v


def cmd_sweep(args) -> int:
    from ..progress import Progress
    from ..sweep import SweepError, load_sweep, plan_sweep, run_sweep, summary_text

    if args.json and not args.dry_run:  # a sweep's results are its --out folder's files, not stdout
        raise SweepError("--json prints what --dry-run checks (the sweep, its axes and every run's parameters) "
                         "as JSON, and runs nothing: add --dry-run, or drop --json (a sweep's results are in its "
                         "--out folder: summary.json, results.parquet)")
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        flags = "--dry-run --out" if args.dry_run else "--out"
        raise SweepError(f"{flags} {args.out}: that is a file, and a sweep writes a folder there (summary.json, "
                         "results/, runs/, the plots): give a folder" + (" (the dry run checks it as the sweep "
                                                                          "would)" if args.dry_run else ""))
    bar = None

    def progress(done, total):  # building every run's scenario takes a while for a big sweep: say so
        nonlocal bar
        if bar is None and total >= 500 and not args.quiet:
            bar = Progress(total, "checking runs", scale=1, unit="runs")
        if bar is not None:
            bar.update(done)

    try:
        sweep = load_sweep(args.sweep, backend=args.backend, accuracy=args.accuracy, confirmed=args.yes or args.dry_run,
                           progress=progress)
    finally:
        if bar is not None:
            bar.close()
    if args.dry_run:  # what the sweep would do with these options, checked as it checks them; nothing written
        plan = plan_sweep(sweep, out=args.out, workers=args.workers, dask=args.dask, retry_failed=args.retry_failed,
                          timeout=args.timeout, logs=args.logs)
    if args.dry_run and args.json:  # JSON only on stdout, so that `| jq` works
        print(json.dumps({"sweep": sweep.name, "base": sweep.base, "base_path": str(sweep.base_path),
                          "backend": sweep.backend, "accuracy": sweep.mode, "out": str(plan.out),
                          "to_run": len(plan.todo), "already_done": plan.skipped,
                          "errored_lost_or_timed_out_done": plan.failed_done, "retry_failed": plan.retry_failed,
                          "workers": plan.n_workers, "dask": plan.dask, "executor": plan.where,
                          "timeout_s": plan.timeout, "logs": plan.logs, "plots": not args.no_plots,
                          "axes": [{"section": a.section, "key": a.key, "target": a.target,
                                    **({"values": list(a.values)} if a.section == "grid" else
                                       {"draws": sweep.n_random, "dist": a.dist})} for a in sweep.axes],
                          "runs": [{"run": r.index, "run_id": r.run_id, "seed": r.seed, "params": r.params}
                                   for r in sweep.runs]}, indent=1, default=str))
        return EXIT_OK
    if args.dry_run:
        print(f"sweep {sweep.name}: {len(sweep.runs)} runs of {sweep.base} ({sweep.base_path}) on {sweep.on}")
        for a in sweep.axes:
            what = (f"{len(a.values)} values {list(a.values)[:8]}{' ...' if len(a.values) > 8 else ''}"
                    if a.section == "grid" else f"{sweep.n_random} draws of {a.dist}")
            print(f"  [{a.section}] {a.key}" + (f" (= {a.target})" if a.target != a.key else "") + f": {what}")
        print(f"every run's scenario is valid; output would go to {plan.out}")
        print(dry_run_plan(plan, len(sweep.runs), workers=args.workers, plots=not args.no_plots))
        return EXIT_OK
    res = run_sweep(sweep, out=args.out, workers=args.workers, dask=args.dask, progress=not args.quiet,
                    plots=not args.no_plots, retry_failed=args.retry_failed, timeout=args.timeout, logs=args.logs)
    print(summary_text(res))
    c = res.counts
    bad = c["error"] + c["lost"] + c["timeout"]
    mono = res.summary.get("boundary", {}).get("monotonic", True)
    return EXIT_FAIL if bad or not mono else EXIT_OK


LOGS_KEPT = {"all": "every run's log kept", "failed": "only failing runs' logs kept (--logs failed)",
             "none": "no run logs kept (--logs none; the metrics are in the table)"}


def dry_run_plan(plan, total: int, *, workers: int | None, plots: bool) -> str:
    """The lines of ``rig sweep --dry-run`` that say what the run options would do: the runs to do of
    ``total`` and those done in the folder (and what --retry-failed does with them), where they would run
    (``workers`` as given), the time limit, the logs kept and the plots."""
    done, k = len(plan.records), plan.failed_done
    was = "was" if k == 1 else "were"
    if plan.dask is not None:
        where = f"the {plan.where} (--dask; not contacted by a dry run)"
    else:
        where = plan.where + (f" (--workers {workers}, at most one per run to do)"
                              if workers is not None and workers > len(plan.todo) else
                              f" (--workers {workers})" if workers is not None else "")
    text = f"would run {len(plan.todo)} of {total} runs on {where}; {done} already done there"
    if plan.retry_failed:
        text += (f", of which {k} that errored, {was} lost or timed out run again (--retry-failed)" if k else
                 ", none of which errored, was lost or timed out (nothing for --retry-failed to run again)")
    elif k:
        them = "it" if k == 1 else "them"
        text += f", of which {k} errored, {was} lost or timed out (--retry-failed would run {them} again)"
    limit = f"stopped after {plan.timeout:g} s (--timeout)" if plan.timeout is not None else "no time limit"
    then = "the results table, summary.json and the plots" if plots else \
        "the results table and summary.json; no plots (--no-plots)"
    return f"{text}\n  each run: {limit}; {LOGS_KEPT[plan.logs]}\n  then: {then}"


def register(sub) -> None:
    """Add sweep to the ``rig`` subparsers."""
    p = sub.add_parser("sweep", help="run a scenario over a grid / random draws of its keys, locally or on Dask",
                       formatter_class=argparse.RawDescriptionHelpFormatter, description=DESCRIPTION,
                       epilog=EPILOG)
    p.add_argument("sweep", metavar="SWEEP", help="sweep file (TOML) or the name of a shipped sweep")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, metavar="N",
                       help="local worker processes (default: the number of cores)")
    where.add_argument("--dask", metavar="ADDRESS",
                       help="a Dask scheduler, e.g. tcp://host:8786 (needs the 'distributed' package)")
    p.add_argument("--out", type=Path, metavar="DIR", help="output folder (default: sweeps/<sweep name>)")
    p.add_argument("--backend", choices=["twin", "kinematic"], help="override the sweep's backend")
    p.add_argument("--accuracy", choices=["full", "fast"],
                   help="the twin's accuracy for every run (default: the sweep's accuracy key, else each run's "
                        "scenario's [timing] accuracy, else full). fast: the twin's fast mode, a 2 ms physics "
                        "step, servo metrics within 0.5 mm of full and every library verdict the same "
                        "(docs/twin.md, Fast mode); the summary says so, and a run's id includes it")
    p.add_argument("--retry-failed", action="store_true",
                   help="run again the runs that errored, were lost or timed out in an earlier attempt")
    p.add_argument("--timeout", type=_positive_float, metavar="S",
                   help="local workers: stop a run after S seconds (recorded as timeout); refused with --dask")
    p.add_argument("--logs", choices=["all", "failed", "none"], default="all",
                   help="which run logs to keep (default all; the metrics are in the table either way)")
    p.add_argument("--no-plots", action="store_true", help="skip the heatmap and the metric plot")
    p.add_argument("--dry-run", action="store_true",
                   help="check the sweep file and the options, list the axes and say what the sweep would do: the "
                        "runs to do and those done in --out, on how many workers or which Dask cluster, --timeout, "
                        "--logs, the plots; run nothing, write nothing, contact no cluster")
    p.add_argument("--json", action="store_true",
                   help="with --dry-run (refused without it): print the sweep, its axes, what it would do and every "
                        "run's parameters as JSON (and nothing else)")
    p.add_argument("--yes", action="store_true",
                   help="go ahead with a sweep of more than 10000 runs (without it such a sweep is refused)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
