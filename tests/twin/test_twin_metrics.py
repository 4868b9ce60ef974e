"""Carried sag and drag: the twin's headline metrics measure what their names say, and can fail.

Short one-block plans, cut where the metric has been measured: the lift's
end (the first rest point of the command with the block in free air,
t = 4.5 s) for carried sag, the end of ``start->A`` for drag without a lift
point. Each knob is swept over five values; the runs are cached per module.
"""
import dataclasses
import functools
import itertools
import math

import numpy as np
import pytest

from planner.statemachine import run_plan
from planner.task import build_plan, default_task
from scenarios.schema import load_scenario
from twin import SceneDescription, TwinRobot, load_profile

pytestmark = pytest.mark.slow

ONE_BLOCK = default_task().replace(picks=(default_task().picks[0],))
LIFT_END = 4.7     # s: the lift ends at 4.5 s (its rest point), then 0.2 s towards A
START_TO_A = 6.5   # s: without a lift point the block has left the table by A


def cut(samples, until):
    n = int(np.searchsorted(samples.t, until))
    return dataclasses.replace(samples, t=samples.t[:n], q=samples.q[:n], qd=samples.qd[:n],
                               qdd=samples.qdd[:n], suction=samples.suction[:n], segment=samples.segment[:n],
                               block=samples.block[:n])


@functools.cache
def run(kp_scale=1.0, mass=0.06, z_offset=0.0, lift=True, until=LIFT_END, profile="nominal"):
    prof = load_profile(profile)
    kp = list(prof.servo.kp)
    kp[1] *= kp_scale
    kp[2] *= kp_scale
    kd = list(prof.servo.kd)  # the same damping ratio: kd scales with sqrt(kp)
    kd[1] *= math.sqrt(kp_scale)
    kd[2] *= math.sqrt(kp_scale)
    prof = prof.with_overrides({"servo": {"kp": kp, "kd": kd}, "suction": {"offset_mm": [0.0, 0.0, z_offset]}})
    samples = cut(build_plan(ONE_BLOCK.replace(lift=lift)).sample(0.01), until)
    with TwinRobot(prof, scene=SceneDescription(block_mass=mass)) as tw:
        run_plan(samples, tw)
        return tw.metrics()


def nondecreasing(values):
    return all(b >= a for a, b in itertools.pairwise(values))


def test_nominal_arm_reports_its_real_carried_sag_and_passes():
    m = run()
    print(f"\nnominal: carried sag at the lift's end {m['sag_carried_mm_block1']:.3f} mm "
          f"(dwell metric sag_mm_steady_max {m['sag_mm_steady_max']:.3f} mm)")
    assert 1.0 <= m["sag_carried_mm_block1"] <= 2.0
    assert m["sag_carried_mm_max"] == m["sag_carried_mm_block1"]
    assert m["sag_mm_steady_max"] < 0.2 < m["sag_carried_mm_max"], "the dwell metric misses the carried sag"


def test_weak_arm_fails_the_seed_fixed_sag_expectation():
    (expect,) = [e for e in load_scenario("seed_fixed").expect if e.metric == "sag_carried_mm_max"]
    m = run(profile="weak")
    print(f"\nweak: carried sag {m['sag_carried_mm_max']:.2f} mm against '{expect}'")
    assert m["sag_carried_mm_max"] > 2.0 and not expect.holds(m["sag_carried_mm_max"])
    assert expect.holds(run()["sag_carried_mm_max"])


def test_no_carried_sag_without_a_carried_block():
    m = run(until=2.9)  # still on the way down to the block
    assert math.isnan(m["sag_carried_mm_block1"]) and math.isnan(m["sag_carried_mm_max"])


@pytest.mark.parametrize("knob, values", [
    ("kp_scale", [1.0, 0.5, 0.25, 0.15, 0.1]),      # joints 2 and 3 weaker
    ("mass", [0.03, 0.06, 0.09, 0.12, 0.15]),       # kg, a heavier block
    ("z_offset", [0.0, 2.0, 4.0, 6.0, 8.0]),        # mm, the block hangs lower from the cup
])
def test_carried_sag_never_less_for_a_weaker_joint_a_heavier_block_a_lower_grip(knob, values):
    sags = [run(**{knob: v})["sag_carried_mm_max"] for v in values]
    print(f"\ncarried sag over {knob} {values}: {np.round(sags, 3).tolist()} mm")
    assert nondecreasing(sags)
    assert all(b > a for a, b in itertools.pairwise(sags)), f"every step of {knob} must move the carried sag"


def test_carried_sag_follows_the_z_offset_mm_for_mm():
    sags = [run(z_offset=z)["sag_carried_mm_max"] for z in (0.0, 8.0)]
    assert sags[1] - sags[0] == pytest.approx(8.0, abs=0.5)


def test_drag_without_a_lift_point_grows_with_the_cup_offset():
    offsets = [0.0, 2.5, 5.0, 7.5, 10.0]
    drags = [run(z_offset=z, lift=False, until=START_TO_A)["drag_mm"] for z in offsets]
    print(f"\ndrag without lift over z offset {offsets} mm: {np.round(drags, 2).tolist()} mm")
    assert nondecreasing(drags)
    assert drags[2] >= 10.0, "a cup gripping 5 mm low drags the block centimetres (drag_no_lift)"
