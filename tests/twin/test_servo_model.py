"""The servo models: the compiled loop is the reference formula, the motor's stiffness follows its torque
and supply, back-EMF, the old PD-with-clip still selectable, and the carried sag the torque knob makes."""
import dataclasses

import numpy as np
import pybullet as p
import pytest

from planner import solve_near
from planner.statemachine import run_plan
from planner.task import build_plan, default_task
from twin import ConfigError, TwinRobot, load_profile
from twin.record import Recorder
from twin.servo import compile_servo, servo_reference

from helpers import recorded_states

#: The cup over the stack, stretched out: block 2's place pose (arm.md).
Q_TOP = solve_near([-0.35, 0.0, 0.25, np.pi, 0.0, -np.pi / 2], np.zeros(6))


def hold(tw, q, seconds=1.5):
    for _ in range(int(round(seconds / tw.control_period))):
        tw.send_setpoint(q, False)
        tw.wait_tick()
    return tw.read_feedback()


def with_joint(profile, key, j, value):
    vals = list(getattr(profile.servo, key))
    vals[j - 1] = value
    return profile.with_overrides({"servo": {key: vals}})


@pytest.mark.parametrize("model", ["motor", "pd_clip"])
def test_compiled_servo_is_the_reference_formula_on_recorded_states(model):
    states, cmds = recorded_states()
    params = load_profile("nominal").with_overrides({"servo": {
        "model": model, "deadband_deg": [0, 0.3, 0, 0.5, 0, 0], "supply": [1, 0.8, 0.6, 1, 1, 0.9],
        "tau_max": [25, 3.0, 1.0, 3, 3, 1.5], "tau_ref": [25, 40, 20, 3, 3, 1.5],
        "backlash_deg": [0.5, 0, 0.3, 0, 0.2, 0]}}).servo_model()
    params["physics_step"] = 1e-3
    run = compile_servo(**params)
    gear, seen_sat, gaps = [(0.0, 0.0)] * 6, 0, set()
    offset = np.radians([4.0, -4.0, 4.0, -4.0, 4.0, -4.0])  # errors beyond the proportional band
    for st, qc in [(st, qc + d) for st, qc in zip(states, cmds) for d in (0.0, offset)]:
        applied = []
        _, u, sat = run(1, st, list(qc), lambda *a, **k: st, lambda *a, forces, **k: applied.append(forces),
                        lambda **k: None, 0, list(range(6)), 1, 0)
        q, qd = np.array([s[0] for s in st]), np.array([s[1] for s in st])
        tau_ref, u_ref, sat_ref, gear = servo_reference(q, qd, qc, **params, gear=gear)
        assert applied[0] == tau_ref.tolist()  # the same arithmetic, bit for bit
        assert u == u_ref.tolist()
        assert [(sat >> j) & 1 for j in range(6)] == sat_ref.astype(int).tolist()
        assert run.gear == gear  # the gears' state carried alike
        seen_sat |= sat
        gaps |= {j for j in (0, 2, 4) if abs(gear[j][0]) < params["backlash"][j] / 2}
    assert seen_sat, "the recorded states should drive some joint into saturation"
    assert gaps == {0, 2, 4}, "every geared joint should cross its gap"


def test_motor_torque_speed_curve_and_current_limit():
    kw = dict(kp=[100.0] * 6, kd=[0.0] * 6, tau_max=[2.0] * 6, coulomb=[0.0] * 6, viscous=[0.0] * 6,
              deadband=[0.0] * 6, tau_ref=[2.0] * 6, supply=[1.0] * 6, no_load_speed=[5.0] * 6)
    big = np.full(6, 1.0)  # an error that saturates the duty
    for qd, expect in ((0.0, 2.0), (2.5, 1.0), (5.0, 0.0), (6.0, -0.4)):
        _, u, sat, _ = servo_reference(np.zeros(6), np.full(6, qd), big, **kw)
        assert u == pytest.approx([expect] * 6) and sat.all()
    _, u, _, _ = servo_reference(np.zeros(6), np.full(6, -3.0), big, **kw)  # braking against the motion
    assert u == pytest.approx([2.0] * 6)  # the current limit: the stall torque
    _, u, _, _ = servo_reference(np.zeros(6), np.zeros(6), big, **{**kw, "supply": [0.5] * 6})
    assert u == pytest.approx([1.0] * 6)  # half the supply, half the stall torque


def own_servo(profile="nominal"):
    """``profile`` with its servos' electronics pinned (``tau_ref`` = its stall torques): the motor is the knob."""
    prof = load_profile(profile)
    return prof.with_overrides({"servo": {"tau_ref": list(prof.servo.tau_ref or prof.servo.tau_max)}})


def steady_error(profile, j):
    with TwinRobot(profile, q0=Q_TOP) as tw:
        fb = hold(tw, Q_TOP)
        tau_g = np.array(p.calculateInverseDynamics(tw.arm_id, list(map(float, fb.q)), [0.0] * 6, [0.0] * 6,
                                                    physicsClientId=tw.cid))
    return (Q_TOP - fb.q)[j - 1], tau_g[j - 1]


@pytest.mark.parametrize("key", ["tau_max", "supply"])
def test_motor_stiffness_follows_its_torque_and_supply(key):
    nom = own_servo()
    s = nom.servo
    stiff = []
    for scale in (1.0, 0.5, 0.25):
        value = s.tau_max[1] * scale if key == "tau_max" else scale
        e, tau_g = steady_error(with_joint(nom, key, 2, value), 2)
        stiff.append(tau_g / e)
    expect = [s.kp[1] * scale for scale in (1.0, 0.5, 0.25)]  # kp supply tau_max / tau_ref
    assert stiff == pytest.approx(expect, rel=0.15)


def test_pd_clip_stiffness_ignores_the_torque_limit():
    nom = load_profile("nominal").with_overrides({"servo": {"model": "pd_clip"}})
    errs = [steady_error(with_joint(nom, "tau_max", 2, v), 2)[0] for v in (40.0, 10.0)]
    assert errs[0] == pytest.approx(errs[1], rel=1e-6)
    motor = own_servo()
    errs = [steady_error(with_joint(motor, "tau_max", 2, v), 2)[0] for v in (40.0, 10.0)]
    assert errs[1] == pytest.approx(4 * errs[0], rel=0.15)
    unpinned = load_profile("nominal")  # tau_ref unset: kp is the stiffness whatever the motor
    assert unpinned.servo.tau_ref is None
    errs = [steady_error(with_joint(unpinned, "tau_max", 2, v), 2)[0] for v in (40.0, 10.0)]
    assert errs[0] == pytest.approx(errs[1], rel=1e-3)


def test_servo_model_and_motor_keys_are_validated():
    from twin import profile_from_dict

    with pytest.raises(ConfigError, match="servo.model.*expected one of") as e:
        profile_from_dict({"extends": "nominal", "servo": {"model": "pid"}}, source="x.toml")
    assert e.value.key == "servo.model"
    for key in ("tau_ref", "supply", "no_load_speed"):
        with pytest.raises(ConfigError, match=f"servo.{key}.*joint2 value 0.0 must be > 0"):
            profile_from_dict({"extends": "nominal", "servo": {key: [1, 0, 1, 1, 1, 1]}}, source="x.toml")


# ---------------------------------------------------------------------------------------- carried sag
def _to_lift_a(block=1):
    """The seed's fixed plan, sampled at 10 ms, cut at the end of ``block``'s ``lift->A``."""
    s = build_plan(default_task()).sample(0.01)
    k = int(np.flatnonzero((s.labels == "lift->A") & (s.block == block))[-1]) + 1
    return dataclasses.replace(s, **{f: getattr(s, f)[:k] for f in ("t", "q", "qd", "qdd", "suction", "segment",
                                                                     "block")})


CUT = None


def carried_sag(profile, physics_step=1e-3):
    """The suction point's distance below its command with block 1 hanging in free air at A (mm)."""
    global CUT
    CUT = CUT if CUT is not None else _to_lift_a()
    rec = Recorder()
    with TwinRobot(profile, physics_step=physics_step) as tw:
        run_plan(CUT, tw, rec)
    assert rec.extra("gripped_block")[-1] == 1 and rec.extra("block1_support_contact")[-1] == 0
    return float(rec.extra("sag_mm")[-1]), rec


@pytest.mark.slow
def test_nominal_carries_1_to_2mm_low_and_weak_10_to_20mm():
    assert 1.0 <= carried_sag("nominal")[0] <= 2.0
    assert 10.0 <= carried_sag("weak")[0] <= 20.0


@pytest.mark.slow
def test_the_torque_knob_alone_sweeps_the_sag_from_nominal_to_the_collapse():
    nom = own_servo()
    values = [40.0, 16.0, 8.0, 5.0, 4.0, 3.5, 3.2, 3.0]  # joint 2 stall torque, N m: nominal down to the collapse
    sags = [carried_sag(with_joint(nom, "tau_max", 2, v))[0] for v in values]
    steps = np.diff(sags)
    assert (steps > 0).all(), dict(zip(values, sags))      # monotonic: a weaker motor never sags less
    span = sags[-1] - sags[0]
    assert span >= 10.0, dict(zip(values, sags))
    # continuous, no flat stretch: every step adds sag, none takes more than half the span
    assert (steps > 0.02 * span).all() and (steps < 0.5 * span).all(), dict(zip(values, sags))
    collapsed = carried_sag(with_joint(nom, "tau_max", 2, 2.8))[0]  # under the gravity torque: it cannot hold
    assert collapsed > 3 * sags[-1]


@pytest.mark.slow
def test_joint3_torque_never_sags_less_when_weaker():
    nom = own_servo()
    sags = [carried_sag(with_joint(nom, "tau_max", 3, v))[0] for v in (20.0, 8.0, 4.0, 2.0, 1.5)]
    assert (np.diff(sags) > 0).all(), sags


@pytest.mark.slow
def test_repeatable_and_physics_step_independent_sag():
    a, ra = carried_sag("weak")
    b, rb = carried_sag("weak")
    assert ra.q.tobytes() == rb.q.tobytes() and ra.extra("sag_mm").tobytes() == rb.extra("sag_mm").tobytes()
    half, _ = carried_sag("weak", physics_step=5e-4)
    assert abs(half - a) < 0.5
