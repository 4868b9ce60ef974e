"""Parameter sweeps: many runs of one scenario over a grid and/or random draws of its keys.

A sweep file (TOML) names a base scenario and the axes to vary::

    name = "joint_torque_sag"
    base = "lift_sag_no_lay"          # a library scenario, or a path (relative to this file)
    seed = 7                          # random draws and per-run seeds derive from it
    backend = "twin"                  # twin (default) | kinematic
    accuracy = "fast"                 # the twin's accuracy for every run (default: each scenario's own)

    [grid]                            # every combination of these values
    "profile.joint2.tau_max" = {start = 2.0, stop = 6.0, step = 0.5}
    "profile.servo.tau_max[3]" = [1.5, 2.5, 4.0]      # 1-based joint index into a per-joint list
    scene.block_mass = [0.05, 0.08]                     # a dotted TOML key works too

    [random]                          # n draws, crossed with the grid
    n = 20
    "profile.suction.offset_mm[3]" = {dist = "uniform", low = 0.0, high = 12.0}
    "task.lift_height" = {dist = "normal", mean = 0.05, std = 0.01, low = 0.02}
    "scene.block_friction" = {dist = "loguniform", low = 0.2, high = 1.0}
    "profile" = {dist = "choice", values = ["nominal", "weak"]}

    [expect]                          # replaces the base scenario's [expect] for every run
    block_strike_ticks_block2 = "== 0"

    [report]                          # optional: what the summary and the plots look at
    metric = "sag_carried_mm_max"     # colour of the heatmap, y of the line plot
    monotonic = ["profile.joint2.tau_max", "profile.servo.tau_max[3]"]   # "-key": passing gets rarer as it grows
    heatmap = ["profile.joint2.tau_max", "profile.servo.tau_max[3]"]     # x, y
    line = "profile.joint2.tau_max"

Axis keys are scenario key paths: ``scene.<field>``, ``task.<field>`` (and
``task.durations.<arrow>``), ``timing.<field>``, ``profile`` (a whole profile:
a name, a path or a table) and ``profile.<section>.<key>``; ``[k]`` indexes a
list (1-based: joints 1-6 of a per-joint value, x/y/z of ``offset_mm``) and
``profile.jointN.<key>`` is short for ``profile.servo.<key>[N]`` (or
``profile.links.<key>[N]`` for ``mass`` and ``radius``). Every run's
scenario is built and validated before anything runs, so a typo fails at once
with the sweep file, the line and the key. ``sweep.fault`` (values ``none``,
``raise``, ``exit``, ``kill``) is a fault-injection axis for testing the sweep
machinery itself: the run raises, or its worker process exits or is killed.

:func:`run_sweep` runs the sweep in a small pool of long-lived local worker
processes (one run at a time each; a worker that dies loses only its own run,
which is recorded as ``lost``, and is replaced) or on a Dask distributed
cluster (``dask="tcp://host:port"``). Each finished run is stored at once as
``results/<run_id>.json`` in the output folder, so re-running the same sweep
into the same folder skips the runs already done. At the end the folder holds
``results.parquet`` (``results.csv`` without pyarrow), ``summary.json``
(counts, the pass/fail boundary, the monotonic check) and the PNG plots.
:func:`plan_sweep` checks the same options and finds the runs still to do,
writing nothing and contacting no cluster (``rig sweep --dry-run``).

The modules, by concern: :mod:`.spec` (constants, errors, the sweep and its
runs), :mod:`.parse` (reading the sweep file), :mod:`.expand` (its runs),
:mod:`.execute` (one run, on a worker), :mod:`.pool` (local workers),
:mod:`.cluster` (Dask), :mod:`.run` (:func:`run_sweep`, :func:`plan_sweep`), :mod:`.results`
(the table and the folder), :mod:`.analysis` (boundary, summary) and
:mod:`.plots`.
"""
from .analysis import boundary, monotonic_violations, summarise, summary_text
from .cluster import dask_client, run_dask
from .execute import execute_run
from .parse import load_sweep
from .plots import make_plots, plot_heatmap, plot_metric_vs_axis
from .pool import LocalPool
from .results import SweepResult, comparable, default_out, load_done, read_results, results_table, write_table
from .run import SweepPlan, plan_sweep, run_sweep
from .spec import (FAULTS, RUN_COLUMNS, Axis, InjectedFault, Sweep, SweepError, SweepFileError, SweepRun, run_seed,
                   sweep_library, sweep_library_dir)

__all__ = ["Axis", "Sweep", "SweepRun", "SweepResult", "SweepPlan", "SweepError", "SweepFileError", "InjectedFault",
           "LocalPool", "load_sweep", "plan_sweep", "run_sweep", "execute_run", "run_dask", "dask_client",
           "results_table", "read_results", "write_table", "comparable", "boundary", "monotonic_violations",
           "summarise", "summary_text", "make_plots", "plot_heatmap", "plot_metric_vs_axis", "load_done", "run_seed",
           "sweep_library", "sweep_library_dir", "FAULTS", "RUN_COLUMNS", "default_out"]
