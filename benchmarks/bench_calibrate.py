"""Benchmark: calibrating a 60 s log with six parameters from the nominal start (issue 13: under 3 minutes on
2 cores).

Makes issue 13's truth (a) on the twin: the shipped ``weak`` profile
(joints 2 and 3 ten times softer than nominal, damping a tenth, torque
limits that bind), six parameters (kp, kd, tau_max of joints 2 and 3), with
0.02 deg of encoder noise, through a foreign CSV (``tests/helpers.py``):
both blocks with every move 1.75x slower but the first one out of q0,
60.25 s. ``--truth issue6`` uses issue 6's arm instead (stiffness off by
30 %, a 5 mm cup offset, 20 ms latency). Then, in this run:

- the baseline: one plain replay of the log in this process, best of two
  (the twin's speed on this log);
- ``calibrate`` with the truth's six parameters (issue 6's: kp2, kp3,
  tau_max2, tau_max3, offset_z, latency) on ``--workers`` processes.

Prints the wall time, the number of replays, the time per replay, their
ratios to the baseline replay, and each fitted value against the truth
(with whether it was marked identifiable). No asserts.

    python benchmarks/bench_calibrate.py [--workers 2] [--short] [--truth weak|issue6] [--time-limit S]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

from helpers import ONE_BLOCK, acceptance_truth, imported, servo_truth, sixty_second_task  # noqa: E402
from scenarios.logs.calibrate import calibrate  # noqa: E402
from scenarios.logs.calibrate_fit import _replay_q  # noqa: E402
from scenarios.logs.replay import log_to_samples, tick_period  # noqa: E402

from figures import Figure, add_json_flag, finish  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="parallel replays (default: %(default)s)")
    ap.add_argument("--short", action="store_true", help="the one-block 18.5 s log instead of the 60 s one")
    ap.add_argument("--truth", choices=["weak", "issue6"], default="weak", help="the arm to recover")
    ap.add_argument("--time-limit", type=float, help="calibrate's wall-time budget (s)")
    add_json_flag(ap)
    args = ap.parse_args(argv)
    profile, truth = weak_truth() if args.truth == "weak" else acceptance_truth()
    with tempfile.TemporaryDirectory() as tmp:
        log = imported(Path(tmp), profile, task=ONE_BLOCK if args.short else sixty_second_task())
        length = float(log.t[-1] - log.t[0])
        dt = tick_period(log)
        samples = log_to_samples(log, dt).samples
        from twin import load_profile

        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            _replay_q((load_profile("nominal").to_dict(), None, samples, 0.001))
            times.append(time.perf_counter() - t0)
        base = min(times)
        print(f"log: {length:.2f} s, {len(log.t)} rows; baseline: one replay {base:.2f} s (best of 2) "
              f"({length / base:.1f}x real time)")
        res = calibrate(log, ",".join(truth), workers=args.workers, time_limit=args.time_limit)
    print(res.table())
    print(f"\ncalibration: {res.wall_time:.1f} s wall (target < 180 s for 60 s) = {res.wall_time / base:.1f} "
          f"baseline replays; {res.replays} replays at {res.time_per_replay:.2f} s each = "
          f"{res.time_per_replay / base:.2f}x the baseline replay ({args.workers} workers)")
    what = f"calibrating a {length:.0f} s log, {len(truth)} parameters, {args.workers} workers"
    stopped = any("time budget was spent" in n for n in res.notes)
    figures = [Figure(f"{what}: wall time", res.wall_time, "s", "< 180", ratio=False,
                      note=f"{res.replays} replays; truth {args.truth}"
                           + (f"; stopped by --time-limit {args.time_limit:g} s" if stopped else
                              f"; within --time-limit {args.time_limit:g} s" if args.time_limit else "")),
               Figure(f"{what}: wall time in plain replays of the log", res.wall_time / base, "x",
                      note=f"one plain replay: {base:.1f} s, {length / base:.1f}x real time"),
               Figure(f"{what}: replays", res.replays, "replays"),
               Figure(f"{what}: time per replay against one plain replay", res.time_per_replay / base, "x")]
    fitted = dict(zip([p.name for p in res.params], zip(res.fitted, res.identifiable, res.reported)))
    print("fitted against the truth:")
    for name, want in truth.items():
        got, ok, rep = fitted[name]
        if rep is None:
            print(f"  {name:<9} not reached (truth {want:.4g}); identifiable: {ok}")
            continue
        if name in ("offset_z", "latency"):
            unit, k = ("mm", 1.0) if name == "offset_z" else ("ms", 1000.0)
            print(f"  {name:<9} {got * k:8.3f} {unit} (truth {want * k:.3f}, off by {(got - want) * k:+.3f} {unit}); "
                  f"identifiable: {ok}")
        else:
            print(f"  {name:<9} {got:8.4g}    (truth {want:.4g}, off by {100 * (got / want - 1):+.1f} %); "
                  f"identifiable: {ok}")
    return finish(args, figures)


def weak_truth():
    """Issue 13's truth (a): the shipped weak profile, 0.02 deg of encoder noise; ``(profile, truth)``."""
    from twin import load_profile

    weak = load_profile("weak")
    profile = weak.with_overrides({"feedback": {"noise_q_deg": 0.02, "seed": 7}})
    truth = servo_truth(weak)  # in the nominal start's terms: the stiffness follows weak's motors (kp2 115)
    return profile, truth


if __name__ == "__main__":
    main()
