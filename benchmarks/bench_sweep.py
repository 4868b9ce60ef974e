"""Benchmark: sweep throughput with 1 and 2 local workers, and the Dask path's overhead per run.

Runs the same small sweep (the lift-sag scenario over joint 2 torque limits,
``--runs`` runs, on the twin by default) four ways, each into a fresh folder
so nothing is skipped:

- 1 local worker process and 2 (alternating, ``--repeat`` passes each):
  runs per minute and the scaling efficiency ``(rate_2 / rate_1) / 2``
  (target: >= 90 %);
- a Dask ``LocalCluster`` of 2 worker processes x 1 thread (started before
  the clock), against 2 local workers: the overhead per run of the Dask
  path, with the cluster as ``dask scheduler`` and ``dask worker`` start it
  and with the quieter settings docs/sweeps.md recommends for twin sweeps
  (:data:`scenarios.sweep.cluster.QUIET_WORKERS`: the profiler off, the
  other periodic work less often, and no ``MALLOC_TRIM_THRESHOLD_`` from
  the nanny; the scheduler, which shares the machine's cores here, with
  :data:`~scenarios.sweep.cluster.QUIET_SCHEDULER`; what that variable alone costs a twin run is measured too, in
  plain processes, runs alternating). Each cluster's workers import what a
  local worker's forkserver preloads (:data:`scenarios.sweep.pool.PRELOAD`)
  before the clock, and nothing else: the first run on a worker pays the
  rest (the plugin, the log writer's imports) in either lane. The machine's
  speed drifts by more than the 5 % measured here over a minute, so this is
  ``--dask-rounds`` rounds of the 2 local workers and each cluster back to
  back (the order rotating), and the figure the median of the rounds'
  ratios. What a run itself costs inside a warm Dask worker is measured
  apart, with that drift taken out: warm local and Dask workers, two runs at
  a time, the lanes interleaved pair by pair;
- on the twin, the same sweep in the twin's fast mode (``rig sweep
  --accuracy fast``) on 2 local workers, against the full accuracy's 2
  workers: what the fast mode is worth to a sweep (the whole run, its log
  and metrics included, not only the twin's stepping);
- the same with the kinematic backend (runs ~0.3 s), where fixed per-run
  costs show most.

Every other figure is the best of ``--repeat`` wall times of
:func:`scenarios.sweep.run_sweep` (plots off), so the pool's start-up is
included. The mean time of one run inside its worker is printed too: when it
grows with two workers busy, the machine (other load, shared caches) is what
limits the scaling, not the pool. Prints ratios measured in this run; no
asserts.

    python benchmarks/bench_sweep.py [--runs 8] [--backend twin|kinematic|both] [--repeat 2] [--dask-rounds 6]
                                     [--no-dask]
"""
from __future__ import annotations

import argparse
import contextlib
import importlib.util
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from scenarios.sweep import load_sweep, run_sweep  # noqa: E402
from scenarios.sweep.cluster import QUIET_WORKERS  # noqa: E402

from figures import Figure, add_json_flag, finish  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
BASE = ROOT / "tests" / "data" / "sweep_sag_base.toml"


def base_scenario() -> str:
    """The library's lift-sag scenario when it loads, else the test fixture that stands in for it."""
    from scenarios.errors import ScenarioError
    from scenarios.schema import load_scenario

    try:
        load_scenario("lift_sag_no_lay")
        return "lift_sag_no_lay"
    except ScenarioError:
        return str(BASE)


def make_sweep(tmp: Path, runs: int, backend: str) -> Path:
    """``runs`` distinct runs: joint 2 torque limits from 3.0 N m upwards (every one a full 37 s task)."""
    vals = ", ".join(f"{3.0 + 0.25 * i:.2f}" for i in range(runs))
    base = base_scenario()
    p = tmp / f"bench_{backend}.toml"
    p.write_text(f'name = "bench_{backend}"\nbase = "{base}"\nbackend = "{backend}"\n'
                 f'[grid]\n"profile.joint2.tau_max" = [{vals}]\n'
                 f'[expect]\nsmooth = true\n')  # a metric every backend has
    return p


REPEAT = [2]
#: Rounds of the Dask comparison (set by --dask-rounds).
DASK_ROUNDS = [6]


def timed(sweep_path: Path, out: Path, accuracy: str | None = None, repeat: int | None = None,
          **kw) -> tuple[float, float, float]:
    """Best of ``repeat`` (default REPEAT): (wall time of the whole sweep, mean wall time of one run inside its
    worker, the runs' CPU time over their wall time: their own threads'); ``accuracy`` as ``rig sweep --accuracy``."""

    best = None
    for _ in range(REPEAT[0] if repeat is None else repeat):
        shutil.rmtree(out, ignore_errors=True)
        sweep = load_sweep(sweep_path, accuracy=accuracy)
        t0 = time.perf_counter()
        res = run_sweep(sweep, out=out, progress=False, plots=False, **kw)
        wall = time.perf_counter() - t0
        bad = res.counts["error"] + res.counts["lost"]
        if bad:
            print(f"  warning: {bad} runs errored or were lost: {res.table['error'].unique()[:3]}")
        got = (wall, float(res.table["wall_time_s"].mean()),
               float(res.table["cpu_time_s"].sum() / res.table["wall_time_s"].sum()))
        best = got if best is None or got[0] < best[0] else best
    return best


def bench(backend: str, runs: int, tmp: Path, dask: bool) -> list[Figure]:
    """Time the sweep on 1 and 2 local workers and on Dask; print the report, return the figures."""
    p = make_sweep(tmp, runs, backend)
    passes = {1: [], 2: []}
    for _ in range(REPEAT[0]):  # 1 and 2 workers alternating, so the machine's drift falls on both
        for n in passes:
            passes[n].append(timed(p, tmp / f"{backend}_w{n}", workers=n, repeat=1))
    (t1, in1, _), (t2, in2, _) = min(passes[1]), min(passes[2])
    r1, r2 = runs / t1 * 60, runs / t2 * 60
    print(f"\n{backend} backend, {runs} runs of the two-block task:")
    print(f"  1 local worker : {t1:7.2f} s  {r1:7.1f} runs/min  ({t1 / runs:.2f} s/run; one run inside its "
          f"worker {in1:.2f} s)")
    print(f"  2 local workers: {t2:7.2f} s  {r2:7.1f} runs/min  ({t2 / runs:.2f} s/run; one run inside its "
          f"worker {in2:.2f} s)")
    print(f"  speed-up 2 vs 1: {r2 / r1:.2f}x   scaling efficiency {(r2 / r1) / 2 * 100:.0f} % of linear "
          f"(target >= 90 %)")
    print(f"  where it goes: a run itself is {in2 / in1:.2f}x slower with 2 workers busy (CPU/memory contention "
          f"on this machine); the pool's own cost is {(t2 - runs * in2 / 2) / runs * 1000:+.0f} ms per run")
    figures = [Figure(f"sweep scaling, 2 local workers against 1 ({backend} runs)", (r2 / r1) / 2 * 100, "%",
                      ">= 90", note=f"{runs} runs of the two-block task, best of {REPEAT[0]} each, alternating")]
    if backend == "twin":
        tf, inf, _ = timed(p, tmp / f"{backend}_fast", accuracy="fast", workers=2)
        print(f"  fast mode, 2 local workers: {tf:7.2f} s  {runs / tf * 60:7.1f} runs/min  (one run inside its "
              f"worker {inf:.2f} s): {tf / t2:.2f}x the wall time at full accuracy")
        figures.append(Figure(f"sweep in the fast mode (--accuracy fast) against full accuracy, 2 local workers "
                              f"({backend} runs)", tf / t2, "x", note=f"the same {runs} runs, best of {REPEAT[0]}; "
                              "each run whole: its log, metrics and verdicts"))
    if not dask:
        return figures
    if importlib.util.find_spec("distributed") is None:
        print("  (Dask: the 'distributed' package is not installed; skipped)")
        return figures

    def on_dask(config: dict) -> tuple[float, float, float, set, float]:
        """One pass of the sweep on a fresh cluster (:func:`_cluster`): its times (as :func:`timed`), whether the
        workers say their profiler is on, and the CPU time this process (the scheduler, the nannies, the client)
        took."""
        with _cluster(config) as (c, client):
            profiling = set(client.run(lambda dask_worker: "profile" in dask_worker.periodic_callbacks).values())
            cpu0 = _process_cpu()
            got = timed(p, tmp / f"{backend}_dask", dask=c.scheduler_address, repeat=1)
            return (*got, profiling, _process_cpu() - cpu0)

    def on_local() -> tuple[float, float, float, None, float]:
        """One pass of the sweep on 2 local workers, as :func:`on_dask` gives it."""
        cpu0 = _process_cpu()
        got = timed(p, tmp / f"{backend}_w2", workers=2, repeat=1)
        return (*got, None, _process_cpu() - cpu0)

    if backend == "twin":
        figures += malloc_trim(DASK_ROUNDS[0] * 2)
        figures += warm_runs(DASK_ROUNDS[0])
    lanes = ["local", *(label for label, _ in DASK_WORKERS)]
    config = dict(DASK_WORKERS)
    rounds = []
    for r in range(DASK_ROUNDS[0]):
        got = {}
        for lane in lanes[r % len(lanes):] + lanes[:r % len(lanes)]:  # the order rotates round by round
            got[lane] = on_local() if lane == "local" else on_dask(config[lane])
        rounds.append(got)
        print(f"  Dask round {r + 1}: 2 local workers {got['local'][0]:.2f} s; "
              + "; ".join(f"{label} {got[label][0]:.2f} s ({got[label][0] / got['local'][0]:.2f}x)"
                          for label, _ in DASK_WORKERS))
    for label, _ in DASK_WORKERS:
        ratios = sorted(g[label][0] / g["local"][0] for g in rounds)
        ratio = float(np.median(ratios))
        profiling = set().union(*(g[label][3] for g in rounds))
        inside = float(np.median([g[label][1] for g in rounds]))
        local_inside = float(np.median([g["local"][1] for g in rounds]))
        cpu, local_cpu = (float(np.median([g[lane][2] for g in rounds])) for lane in (label, "local"))
        here, local_here = (float(np.median([g[lane][4] for g in rounds])) for lane in (label, "local"))
        print(f"  Dask LocalCluster 2 x 1 thread, {label} (as the workers report it: the profiler "
              f"{'on' if profiling == {True} else 'off' if profiling == {False} else profiling}): {ratio:.2f}x the "
              f"wall time of 2 local workers, median of {len(rounds)} rounds ({ratios[0]:.2f}-{ratios[-1]:.2f}); "
              f"one run inside its worker {inside:.2f} s, against {local_inside:.2f} s in a local one; its thread "
              f"ran {cpu * 100:.1f} % of that time, in a local worker {local_cpu * 100:.1f} %; this process (the "
              f"scheduler, the nannies and the client) took {here:.2f} s of CPU a sweep, against {local_here:.2f} s "
              "with local workers")
        figures.append(Figure(f"sweep on a Dask LocalCluster (2 x 1 thread), {label}, against 2 local workers "
                              f"({backend} runs)", ratio, "x", TARGET if config[label] else "",
                              note=f"wall time of the same runs, median of {len(rounds)} rounds of the local "
                                   f"workers and the clusters back to back ({ratios[0]:.2f}-{ratios[-1]:.2f})"))
    return figures


def _process_cpu() -> float:
    """The CPU time this process's threads have taken so far (s)."""
    import resource

    use = resource.getrusage(resource.RUSAGE_SELF)
    return use.ru_utime + use.ru_stime


@contextlib.contextmanager
def _cluster(config: dict):
    """A fresh LocalCluster of 2 worker processes x 1 thread whose scheduler (in this process), nannies and workers
    have ``config`` (as ``dask scheduler`` and ``dask worker`` have it from the environment docs/sweeps.md gives),
    checked, with the imports a local worker starts with: yields (cluster, client)."""
    import dask
    from distributed import LocalCluster

    with dask.config.set(config):
        spawn_env = {k: None if v is None else str(v)
                     for k, v in dask.config.get("distributed.nanny.pre-spawn-environ").items()}
        tick = dask.utils.parse_timedelta(dask.config.get("distributed.admin.tick.interval"))
        monitor = dask.utils.parse_timedelta(dask.config.get("distributed.admin.system-monitor.interval"))
    saved = dict(os.environ)  # each nanny (in this process) sets its worker's pre-spawn variables here too
    with dask.config.set(config):
        c = LocalCluster(processes=True, n_workers=0, threads_per_worker=1, dashboard_address=None)
    with c:
        client = c.get_client()
        try:
            with dask.config.set(config):  # read by each nanny as it starts, and handed to its worker
                c.scale(2)
                client.wait_for_workers(2, timeout=120)
        finally:
            os.environ.clear()
            os.environ.update(saved)
        got = client.run(lambda: ({k: dask.config.get(k) for k in config},
                                  {k: os.environ.get(k) for k in spawn_env}))
        ticks = {"the scheduler": c.scheduler._tick_interval,
                 **client.run(lambda dask_worker: dask_worker._tick_interval, nanny=True)}
        monitors = {"the scheduler": c.scheduler.periodic_callbacks["monitor"].callback_time / 1000}
        if any(v != (config, spawn_env) for v in got.values()) or set(ticks.values()) != {tick} \
                or set(monitors.values()) != {monitor}:
            raise SystemExit(f"the Dask scheduler, nannies and workers did not take the settings {config} and the "
                             f"environment {spawn_env}: workers {got}, the ticks {ticks}, monitors {monitors}")
        client.run(_preload)  # what a local worker has imported before its first run, no more: both lanes pay
        yield c, client


def warm_runs(rounds: int) -> list[Figure]:
    """One twin run inside a warm Dask worker against one inside a warm local worker, two at a time (one on each
    worker), the two lanes interleaved pair by pair (the order alternating) for ``rounds`` rounds after one pair each
    outside the figure: what a run itself costs in each, with the machine's drift over a sweep's length taken out.
    One cluster at a time (each of :data:`DASK_WORKERS`), so no idle cluster runs beside the lanes."""
    from scenarios.sweep.pool import worker_context

    scenario = base_scenario()
    figures = []
    with worker_context().Pool(2) as pool:
        for label, config in DASK_WORKERS:
            with _cluster(config) as (_, client):
                def pair(lane: str) -> list:
                    if lane == "local":
                        got = pool.map(_run_here, [scenario] * 2, chunksize=1)
                    else:
                        got = client.gather([client.submit(_run_here, scenario, workers=[w], pure=False)
                                             for w in client.scheduler_info()["workers"]])
                    if len({pid for *_, pid in got}) != 2:
                        raise SystemExit(f"warm_runs: the {lane} pair ran in one process: {got}")
                    return [g[:-1] for g in got]

                lanes = ("local", label)
                for lane in lanes:
                    pair(lane)
                got = {lane: [] for lane in lanes}
                for r in range(rounds):
                    for lane in lanes if r % 2 == 0 else lanes[::-1]:
                        got[lane] += pair(lane)
            med = {lane: np.median(np.array(v), axis=0) for lane, v in got.items()}
            ratio = med[label][0] / med["local"][0]
            print(f"  one run inside a warm Dask worker, {label}: {med[label][0]:.3f} s (thread CPU "
                  f"{med[label][1]:.3f} s) against {med['local'][0]:.3f} s ({med['local'][1]:.3f} s) in a warm local "
                  f"worker: {ratio:.3f}x (medians of {2 * rounds} runs each, two at a time, interleaved)")
            figures.append(Figure(f"one twin run inside a warm Dask worker, {label}, against one inside a warm local "
                                  "worker", ratio, "x", TARGET if config else "",
                                  note=f"wall time, medians of {2 * rounds} runs each, two at a time (one on each "
                                       "worker), the two lanes interleaved pair by pair"))
    return figures


def _run_here(scenario: str) -> tuple[float, float, int, int]:
    """:func:`_one_run` and the process it ran in."""
    return (*_one_run(scenario), os.getpid())


#: The Dask workers measured: as ``dask worker`` starts them, and as docs/sweeps.md recommends for twin
#: runs (each periodic task of a worker takes the GIL from the run while it works). The target (Dask within 5 %
#: of local workers) is held by the workers docs/sweeps.md starts; Dask's defaults are measured beside them, to
#: show what those settings are worth.
DASK_WORKERS = [("default workers", {}),
                ("quiet workers and scheduler, as docs/sweeps.md starts them", QUIET_WORKERS)]
TARGET = "<= 1.05"


def _one_run(scenario: str) -> tuple[float, float, int]:
    """In a worker process: one twin run of ``scenario`` (no plots): its wall time, its thread's CPU time and the
    minor page faults it took."""
    import resource

    from scenarios.runner import run_scenario
    from scenarios.schema import load_scenario

    scn = load_scenario(scenario)
    with tempfile.TemporaryDirectory(prefix="bench_sweep_run_") as d:
        faults = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
        t0, c0 = time.perf_counter(), time.thread_time()
        run_scenario(scn, backend="twin", out=Path(d) / "run", progress=False, plots=False)
        wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
        return wall, cpu, resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - faults


def _alternate(plain, trimmed, rounds: int) -> dict:
    """``rounds`` runs of the base scenario in each pool, alternating which goes first, after one each outside the
    figure (imports, the plugin and the caches): {"plain": [...], "trimmed": [...]} of :func:`_one_run`'s."""
    scenario = base_scenario()
    plain.apply(_one_run, (scenario,))
    trimmed.apply(_one_run, (scenario,))
    got = {"plain": [], "trimmed": []}
    for r in range(rounds):
        for lane in (("plain", "trimmed") if r % 2 == 0 else ("trimmed", "plain")):
            got[lane].append((plain if lane == "plain" else trimmed).apply(_one_run, (scenario,)))
    return got


def malloc_trim(rounds: int) -> list[Figure]:
    """A twin run in a process started with Dask's ``MALLOC_TRIM_THRESHOLD_`` (what its nanny gives a worker unless
    told otherwise) against one started without it (as the quiet workers are), ``rounds`` runs each, alternating:
    the ratio of the medians of their threads' CPU time."""
    import multiprocessing as mp

    import dask
    import distributed  # noqa: F401 - its defaults into dask.config

    name = "MALLOC_TRIM_THRESHOLD_"
    value = str(dask.config.get(f"distributed.nanny.pre-spawn-environ.{name}"))
    saved = os.environ.pop(name, None)
    ctx = mp.get_context("spawn")  # glibc reads the variable as the process starts
    with contextlib.ExitStack() as pools:
        try:
            plain = pools.enter_context(ctx.Pool(1))
            os.environ[name] = value
            trimmed = pools.enter_context(ctx.Pool(1))
        finally:
            os.environ.pop(name, None)
            if saved is not None:
                os.environ[name] = saved
        got = _alternate(plain, trimmed, rounds)
    med = {lane: np.median(np.array(v), axis=0) for lane, v in got.items()}
    ratio = med["trimmed"][1] / med["plain"][1]
    print(f"  a twin run with Dask's {name}={value} (its nanny's default): thread CPU {med['trimmed'][1]:.2f} s "
          f"against {med['plain'][1]:.2f} s without ({ratio:.3f}x), wall {med['trimmed'][0]:.2f} against "
          f"{med['plain'][0]:.2f} s; {med['trimmed'][2]:.0f} minor page faults against {med['plain'][2]:.0f} "
          f"(medians of {rounds} runs each, alternating)")
    return [Figure(f"a twin run with Dask's {name}={value} against without it (the quiet workers), thread CPU time",
                   ratio, "x", note=f"medians of {rounds} runs each, alternating; {med['trimmed'][2]:.0f} minor page "
                                    f"faults a run against {med['plain'][2]:.0f}")]


def _preload() -> None:
    """On a Dask worker: import what a local worker has imported before its first run."""
    import importlib

    from scenarios.sweep.pool import PRELOAD

    for name in PRELOAD:
        importlib.import_module(name)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8, help="runs per measurement (default 8)")
    ap.add_argument("--backend", choices=["twin", "kinematic", "both"], default="both")
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask measurement")
    ap.add_argument("--repeat", type=int, default=2, help="take the best of this many (default 2)")
    ap.add_argument("--dask-rounds", type=int, default=6,
                    help="rounds of 2 local workers and each Dask cluster back to back; the Dask figures are the "
                         "medians of their ratios (default 6)")
    add_json_flag(ap)
    args = ap.parse_args(argv)
    REPEAT[0] = max(1, args.repeat)
    DASK_ROUNDS[0] = max(1, args.dask_rounds)
    print(f"sweep benchmark on {os.cpu_count()} cores (python {sys.version.split()[0]}), base scenario "
          f"{base_scenario()}; load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as d:
        tmp = Path(d)
        figures = []
        for backend in (["twin", "kinematic"] if args.backend == "both" else [args.backend]):
            figures += bench(backend, args.runs, tmp, dask=not args.no_dask)
    return finish(args, figures)


if __name__ == "__main__":
    main()
