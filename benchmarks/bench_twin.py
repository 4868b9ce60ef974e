"""Benchmark: the seed's two-block task on the twin, headless, against raw PyBullet stepping of the same scene.

Prints (does not assert) the twin's wall time and real-time factor at the
default 1 ms physics step and 10 ms control tick, as it runs by default
(the servo in the engine where the plugin is built, twin/native.py), and
the time of the raw PyBullet stepping of the same scene doing the same
work: the ``stepSimulation`` calls of a second twin's run, with the Python
servo (one physics step a call), timed one by one. So the bodies, the
contacts and the grip constraint are the same, and twin / raw is the rig's
own cost on top of the physics (the servo, the suction, the probes, the
feedback). Target: twin / raw <= 1.2 (the real-time factor is the
machine's). The default twin is not timed call by call; the Python
servo's twin is, and its timing wrappers' own cost (about half a
microsecond a call, 30 calls a tick) counts against it, and a little of it
(about 1 %) inside the timed calls; the fast mode is timed alike, so the
floors compare like with like.

More figures from the same run: the Python servo's twin against the same
raw stepping; the floor, the stepping plus the two PyBullet calls a torque
servo in Python cannot do without on every physics step (read the joints,
set the motors), against the stepping alone; and the twin against the same
scene stepped with the arm held still by PyBullet's motors (no grip, the
blocks at rest: what the target was first measured against). The fast mode
(``accuracy="fast"``) runs the same task in the same rounds, as it runs by
default and with the Python servo: target fast / default <= 0.5, both as
they run by default. The Python servo's fast mode has its per-step calls
timed like the default's, so the report also gives the fast / default
that each mode's stepping alone would give, and each mode's floor: the
per-tick work (the probes, the suction, the feedback) costs both modes
about the same, and these show how far that alone keeps the ratio from the
physics'. As a user meets it, the fast mode is also
timed on whole runs of the library scenario ``seed_fixed`` (``rig run``
without plots: the plan, the run with its log written, the log read back,
the metrics and the verdicts), in pairs of runs back to back, the order
flipping every pair, the median pair standing: the run's own work beside
the twin's is the same in both modes, so this ratio is the higher one.

The runs are interleaved: every simulation lives in its own PyBullet client
of one process, and the task runs on each of them in turn, half a second of
simulated time at a time (the order rotating), each timed on its own. A
shared, noisy machine then slows them all alike.

    python benchmarks/bench_twin.py [--profile nominal] [--repeat 3]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import types
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402
import pybullet as p  # noqa: E402

import twin.engine as twin_engine  # noqa: E402  (the servo's PyBullet calls are made there)
from planner.task import build_plan, default_task  # noqa: E402
from twin import TwinRobot  # noqa: E402

from figures import Figure, add_json_flag, finish  # noqa: E402

#: The PyBullet calls the twin's servo makes on every physics step, timed in the accounted lane.
PER_STEP = ("stepSimulation", "getJointStates", "setJointMotorControlArray")


def _timed_pybullet(spent: dict):
    """PyBullet as the twin's servo (twin.engine) sees it, with each PER_STEP call adding its seconds and one call to
    ``spent[name]`` (``[seconds, calls]``)."""
    clock = time.perf_counter
    view = types.SimpleNamespace(**{k: getattr(p, k) for k in dir(p) if not k.startswith("__")})

    def timed(name, real):
        def call(*a, **kw):
            t0 = clock()
            out = real(*a, **kw)
            tally = spent[name]
            tally[0] += clock() - t0
            tally[1] += 1
            return out
        return call

    for name in PER_STEP:
        spent[name] = [0.0, 0]
        setattr(view, name, timed(name, getattr(p, name)))
    return view


def twin_lane(profile: str, samples, accuracy: str = "full", spent: dict | None = None,
              servo_engine: str | None = None):
    """The twin on the task, a tick per ``next()`` (after a first, setup one), as the state machine drives it.
    ``spent``: time the servo's per-step PyBullet calls into it (see :func:`_timed_pybullet`; the Python servo's:
    the plugin's run inside ``stepSimulation``)."""
    view = _timed_pybullet(spent) if spent is not None else p
    with TwinRobot(profile, accuracy=accuracy, servo_engine=servo_engine) as tw:
        yield
        for k in range(len(samples)):
            twin_engine.p = view
            try:
                if k:
                    tw.read_feedback()
                tw.send_setpoint(samples.q[k], bool(samples.suction[k]))
                tw.wait_tick()
            finally:
                twin_engine.p = p
            yield


def still_lane(profile: str, ticks: int):
    """Raw stepping with the arm held still by PyBullet's motors (no grip, the blocks at rest): one physics step
    a call, so the twin's servo is not the plugin (which would step the control tick and run the servo too)."""
    with TwinRobot(profile, servo_engine="python") as tw:
        cid, n, step = tw.cid, tw.substeps, p.stepSimulation
        p.setJointMotorControlArray(tw.arm_id, list(range(6)), p.POSITION_CONTROL, targetPositions=[0.0] * 6,
                                    forces=list(tw.profile.servo.tau_max), physicsClientId=cid)
        yield
        for _ in range(ticks):
            for _ in range(n):
                step(physicsClientId=cid)
            yield


#: Ticks a lane runs before the next lane's turn: long enough that a lane finds its own data back in the
#: caches (tick by tick, each lane paid for refilling them after the others: the ratios came out near 1),
#: short enough (about 0.1 s) that the machine's load changes little within one turn of all the lanes.
CHUNK = 50


def interleaved(lanes: dict, ticks: int) -> dict:
    """Run every lane (a generator: setup, then a tick per ``next()``) CHUNK ticks at a time, in turn (the order
    rotating); the seconds each spent."""
    clock = time.perf_counter
    spent = dict.fromkeys(lanes, 0.0)
    order = list(lanes.items())
    try:
        for gen in lanes.values():
            next(gen)  # setup, untimed
        for c, k0 in enumerate(range(0, ticks, CHUNK)):
            n = min(CHUNK, ticks - k0)
            r = c % len(order)
            for name, gen in order[r:] + order[:r]:
                t0 = clock()
                for _ in range(n):
                    next(gen)
                spent[name] += clock() - t0
    finally:
        for gen in lanes.values():
            gen.close()
    return spent


#: The library scenario the whole runs are timed on (the two-block task with the seed's fixes).
SCENARIO = "seed_fixed"
#: Pairs of whole runs per round of ``--repeat``. Whole runs are not interleaved tick by tick (tried, the two runs in
#: threads taking turns: no steadier, 0.58-0.68 over five rounds), so a pair spreads far more than an interleaved
#: round (0.53-0.86 over six pairs here) and there are more of them.
WHOLE_PAIRS_PER_ROUND = 2


def scenario_pairs(pairs: int, name: str = SCENARIO) -> list[dict]:
    """``pairs`` pairs of whole runs of the library scenario ``name`` on the twin, ``full`` and ``fast`` back to
    back (the order flipping every pair), without plots: the wall time of each as ``run_scenario`` measures it."""
    from scenarios.cli.run import with_accuracy
    from scenarios.runner import run_scenario
    from scenarios.schema import load_scenario

    base = load_scenario(name)
    scns = {"full": base, "fast": with_accuracy(base, "fast", "twin", "the twin")}
    out = []
    with tempfile.TemporaryDirectory(prefix="bench_twin_") as tmp:
        for r in range(pairs):
            walls = {}
            for acc in (("full", "fast") if r % 2 == 0 else ("fast", "full")):
                walls[acc] = run_scenario(scns[acc], backend="twin", out=Path(tmp) / f"{acc}{r}", progress=False,
                                          plots=False).wall_time
            out.append(walls)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="nominal")
    ap.add_argument("--repeat", type=int, default=3,
                    help="rounds of the interleaved runs, and twice as many pairs of whole scenario runs (default 3)")
    add_json_flag(ap)
    args = ap.parse_args(argv)
    period = 0.01  # the control tick the plan is sampled at, the twin's default
    samples = build_plan(default_task()).sample(period)
    ticks = len(samples)
    sim = ticks * period
    with TwinRobot(args.profile) as tw:
        engine = tw.metadata()["servo_engine"]
        why = tw.metadata().get("servo_engine_why_python")
    engine_note = "in the engine (twin/servo_plugin.cpp)" if engine == "native" else f"in Python ({why})"
    print(f"the twin's servo engine: {engine}" + (f" ({why})" if why else ""))
    rounds = []
    for r in range(args.repeat):
        calls: dict = {}
        fast_calls: dict = {}
        s = interleaved({"twin": twin_lane(args.profile, samples),
                         "python": twin_lane(args.profile, samples, spent=calls, servo_engine="python"),
                         "still": still_lane(args.profile, ticks),
                         "fast": twin_lane(args.profile, samples, accuracy="fast"),
                         "fast_python": twin_lane(args.profile, samples, accuracy="fast", spent=fast_calls,
                                                  servo_engine="python")}, ticks)
        s["raw"], steps = calls["stepSimulation"]  # every physics step of the twin's run, and how many
        s["floor"] = sum(seconds for seconds, _ in calls.values())
        s["fast_raw"] = fast_calls["stepSimulation"][0]
        s["fast_floor"] = sum(seconds for seconds, _ in fast_calls.values())
        rounds.append(s)
        own = (s["python"] - s["floor"]) / ticks * 1e6
        fast_own = (s["fast_python"] - s["fast_floor"]) / ticks * 1e6
        print(f"run {r + 1}: twin ({engine} servo) {s['twin']:.3f} s for {sim:.2f} s simulated ({steps} physics "
              f"steps) = {sim / s['twin']:.1f}x real time; the Python servo's twin {s['python']:.3f} s, of which "
              f"stepping {s['raw']:.3f} s ({steps / s['raw']:,.0f} steps/s): twin/raw {s['twin'] / s['raw']:.2f}, "
              f"with the Python servo {s['python'] / s['raw']:.2f}; the per-step reads and sets "
              f"{s['floor'] - s['raw']:.3f} s (floor/raw {s['floor'] / s['raw']:.2f}), the rest {own:.0f} us a tick; "
              f"twin/arm held still {s['twin'] / s['still']:.2f}; fast mode {s['fast']:.3f} s, fast/default "
              f"{s['fast'] / s['twin']:.2f}; with the Python servo {s['fast_python']:.3f} s, of which stepping "
              f"{s['fast_raw']:.3f} s (against the default's {s['fast_raw'] / s['raw']:.2f}), the rest {fast_own:.0f} "
              f"us a tick")

    def ratio(a: str, b: str) -> tuple[float, str]:
        """The median over the rounds of ``a / b``, and how it was measured."""
        r = [x[a] / x[b] for x in rounds]
        return float(np.median(r)), f"median of {len(r)} interleaved rounds ({min(r):.2f}-{max(r):.2f})"

    (overhead, how), (floor, floor_how) = ratio("twin", "raw"), ratio("floor", "raw")
    py_overhead, py_how = ratio("python", "raw")
    (still, still_how), (fast, fast_how) = ratio("twin", "still"), ratio("fast", "twin")
    (fast_step, fast_step_how), (fast_floor, fast_floor_how) = ratio("fast_raw", "raw"), ratio("fast_floor", "floor")
    own_us = float(np.median([(x["python"] - x["floor"]) / ticks * 1e6 for x in rounds]))
    twin_us = float(np.median([(x["twin"] - x["raw"]) / ticks * 1e6 for x in rounds]))
    fast_own_us = float(np.median([(x["fast_python"] - x["fast_floor"]) / ticks * 1e6 for x in rounds]))
    fast_py, fast_py_how = ratio("fast_python", "python")
    print(f"twin/raw = {overhead:.2f}, {how} (target <= 1.2), the {engine} servo; with the Python servo "
          f"{py_overhead:.2f}; the floor of a Python servo at the physics rate: "
          f"{floor:.2f}; against the arm held still: {still:.2f}; fast/default = {fast:.2f} (target <= 0.5); "
          f"with the Python servo in both {fast_py:.2f}; the fast mode's stepping against the default's "
          f"{fast_step:.2f}, its floor against the default's {fast_floor:.2f}")
    pairs = scenario_pairs(WHOLE_PAIRS_PER_ROUND * args.repeat)
    for r, w in enumerate(pairs):
        print(f"scenario {SCENARIO}, pair {r + 1}: default {w['full']:.3f} s, fast {w['fast']:.3f} s, "
              f"fast/default {w['fast'] / w['full']:.2f}")
    per_pair = [w["fast"] / w["full"] for w in pairs]
    whole = float(np.median(per_pair))
    whole_how = (f"median of {len(pairs)} pairs of runs back to back ({min(per_pair):.2f}-{max(per_pair):.2f}); "
                 "rig run without plots: the plan, the run writing its log, the log read back, metrics, verdicts")
    print(f"whole {SCENARIO} runs: fast/default = {whole:.2f}")
    best_twin = min(x["twin"] for x in rounds)
    return finish(args, [
        Figure("twin against raw PyBullet stepping of the same scene, the two-block task", overhead, "x", "<= 1.2",
               note=f"{how}; the twin as it runs by default, the servo {engine_note}; raw: the stepSimulation "
                    "calls of the Python servo's twin, one a physics step, timed (same bodies, contacts and grip "
                    "constraint)"),
        Figure("the twin with the Python servo (servo_engine = \"python\") against the same raw stepping",
               py_overhead, "x", note=py_how),
        Figure("the floor: the stepping and the two PyBullet calls a torque servo makes each physics step "
               "(read the joints, set the motors), against the stepping", floor, "x",
               note=f"{floor_how}; what no Python servo at the physics rate can go under"),
        Figure("the twin against the scene stepped with the arm held still, no grip (the first baseline)", still,
               "x", note=still_how),
        Figure("the fast mode (accuracy = \"fast\") against the default, the two-block task", fast, "x", "<= 0.5",
               note=f"{fast_how}: a 2 ms step, the servo's damping implicit, resting blocks asleep, the mass "
                    f"matrix read again once the arm has moved; both as they run by default, the servo {engine_note}"),
        Figure("the fast mode against the default, both with the Python servo", fast_py, "x", note=fast_py_how),
        Figure("the fast mode's stepping against the default's (the fast/default of a twin whose own cost were "
               "nothing)", fast_step, "x", note=f"{fast_step_how}; each mode's own stepSimulation calls, timed"),
        Figure("the fast mode's floor against the default's (the fast/default of a Python servo at the physics rate "
               "with nothing else a tick)", fast_floor, "x",
               note=f"{fast_floor_how}; the stepping and the per-step reads and sets of each mode"),
        Figure(f"the fast mode against the default, whole runs of the scenario {SCENARIO}", whole, "x",
               note=whole_how),
        Figure("the twin, headless, real-time factor", sim / best_twin, "x real time", ratio=False),
        Figure("raw PyBullet stepping of the scene", steps / min(x["raw"] for x in rounds), "steps/s", ratio=False),
        Figure("the twin's own cost per 10 ms tick beyond the raw stepping (the default's servo, suction, probes, "
               "feedback)", twin_us, "us", ratio=False),
        Figure("the Python servo's twin: its own Python per 10 ms tick beyond the floor (servo formula, suction, "
               "probes, feedback)", own_us, "us", ratio=False),
        Figure("the Python servo's fast mode: its own Python per 10 ms tick beyond its floor (the same, the "
               "implicit servo step)",
               fast_own_us, "us", ratio=False)])


if __name__ == "__main__":
    main()
