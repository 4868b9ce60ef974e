"""Benchmark: the seed's two-block task on the twin, headless, against raw PyBullet stepping.

Prints (does not assert) the twin's wall time and real-time factor at the
default 1 ms physics step and 10 ms control tick, and the wall time of the
same scene stepped raw in PyBullet for the same number of physics steps (no
Python servo, no probes, no logging; PyBullet's own motors hold the arm).
Target: twin / raw <= 1.2 (the real-time factor is the machine's). The fast mode
(``accuracy="fast"``) runs the same task in the same rounds: target fast / default <= 0.5.

    python benchmarks/bench_twin.py [--profile nominal] [--repeat 5]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402
import pybullet as p  # noqa: E402

from planner.statemachine import run_plan  # noqa: E402
from planner.task import build_plan, default_task  # noqa: E402
from twin import TwinRobot  # noqa: E402

from figures import Figure, add_json_flag, finish  # noqa: E402


def run_twin(profile: str, samples, accuracy: str = "full") -> tuple[float, float, int]:
    with TwinRobot(profile, accuracy=accuracy) as tw:
        t0 = time.perf_counter()
        run_plan(samples, tw)
        wall = time.perf_counter() - t0
        return wall, tw.t, tw.steps


def run_twin_accounted(profile: str, samples) -> tuple[float, float]:
    """The twin run again with the time inside ``stepSimulation`` summed: (wall, stepping)."""
    import twin.robot as tr

    real = p.stepSimulation
    spent = [0.0]
    clock = time.perf_counter

    class _P:  # the twin's view of pybullet, with a timed stepSimulation
        def __getattr__(self, name):
            return getattr(p, name)

        @staticmethod
        def stepSimulation(**kw):
            t0 = clock()
            real(**kw)
            spent[0] += clock() - t0

    tr.p = _P()
    try:
        with TwinRobot(profile) as tw:
            t0 = clock()
            run_plan(samples, tw)
            return clock() - t0, spent[0]
    finally:
        tr.p = p


def run_raw(profile: str, steps: int) -> float:
    tw = TwinRobot(profile)
    tw.connect()
    try:
        cid, arm = tw.cid, tw.arm_id
        p.setJointMotorControlArray(arm, list(range(6)), p.POSITION_CONTROL, targetPositions=[0.0] * 6,
                                    forces=list(tw.profile.servo.tau_max), physicsClientId=cid)
        step = p.stepSimulation
        t0 = time.perf_counter()
        for _ in range(steps):
            step(physicsClientId=cid)
        return time.perf_counter() - t0
    finally:
        tw.close()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="nominal")
    ap.add_argument("--repeat", type=int, default=5)
    add_json_flag(ap)
    args = ap.parse_args(argv)
    plan = build_plan(default_task())
    samples = plan.sample(0.01)
    best_twin = best_raw = float("inf")
    fast_ratios = []  # per round: the fast mode's wall time over the default's, run one after the other
    for r in range(args.repeat):
        wall, sim, steps = run_twin(args.profile, samples)
        raw = run_raw(args.profile, steps)
        fast = run_twin(args.profile, samples, accuracy="fast")[0]
        best_twin, best_raw = min(best_twin, wall), min(best_raw, raw)
        fast_ratios.append(fast / wall)
        print(f"run {r + 1}: twin {wall:.3f} s for {sim:.2f} s simulated ({steps} steps of 1 ms) = "
              f"{sim / wall:.1f}x real time; raw stepping {raw:.3f} s ({steps / raw:,.0f} steps/s); "
              f"twin/raw {wall / raw:.2f}; fast mode {fast:.3f} s, fast/default {fast / wall:.2f}")
    wall, stepping = run_twin_accounted(args.profile, samples)
    print(f"breakdown (separate run, timing wrapper adds a little): PyBullet stepping {stepping:.3f} s of the "
          f"twin's {wall:.3f} s; the twin's own Python per tick (servo, suction, probes, feedback) = "
          f"{(wall - stepping) / (sim / 0.01) * 1e6:.0f} us; its stepping vs raw stepping = "
          f"{stepping / best_raw:.2f} (contacts and the grip constraint cost PyBullet time too)")
    print(f"best: twin {best_twin:.3f} s = {sim / best_twin:.1f}x real time (target >= 20x); "
          f"raw {best_raw:.3f} s = {sim / best_raw:.1f}x; overhead twin/raw = {best_twin / best_raw:.2f} "
          f"(target <= 1.2)")
    own_us = (wall - stepping) / (sim / 0.01) * 1e6
    return finish(args, [
        Figure("twin against raw PyBullet stepping of the same scene, the two-block task", best_twin / best_raw,
               "x", "<= 1.2", note="best of the runs; raw: the same bodies stepped with PyBullet's own motors"),
        Figure("the twin's PyBullet stepping against raw stepping (contacts, grip constraint)", stepping / best_raw,
               "x"),
        Figure("the fast mode (accuracy = \"fast\") against the default, the two-block task",
               float(np.median(fast_ratios)), "x", "<= 0.5",
               note=f"median of {len(fast_ratios)} rounds, each the default then the fast mode "
                    f"({min(fast_ratios):.2f}-{max(fast_ratios):.2f}): a 2 ms step, the servo's damping implicit, "
                    "resting blocks asleep"),
        Figure("the twin, headless, real-time factor", sim / best_twin, "x real time", ratio=False),
        Figure("raw PyBullet stepping of the scene", steps / best_raw, "steps/s", ratio=False),
        Figure("the twin's own Python per 10 ms tick (servo, suction, probes, feedback)", own_us, "us",
               ratio=False)])


if __name__ == "__main__":
    main()
