"""Servo model: sag ~ gravity / stiffness, stall above tau_max, deadband, ticks vs physics steps, faults."""
import numpy as np
import pybullet as p
import pytest

from planner import InputError, RobotFault, solve_near
from twin import ConfigError, TwinFault, TwinRobot, load_profile

#: The cup over the stack, stretched out: block 2's place pose (arm.md).
Q_TOP = solve_near([-0.35, 0.0, 0.25, np.pi, 0.0, -np.pi / 2], np.zeros(6))
#: The slot's B end.
Q_B = solve_near([-0.15, 0.35, 0.20, np.pi, 0.0, -np.pi / 2], np.zeros(6))


def hold(tw, q, seconds=1.5, suction=False):
    for _ in range(int(round(seconds / tw.control_period))):
        tw.send_setpoint(q, suction)
        tw.wait_tick()
    return tw.read_feedback()


def gravity_torque(tw, q):
    return np.array(p.calculateInverseDynamics(tw.arm_id, list(map(float, q)), [0.0] * 6, [0.0] * 6,
                                               physicsClientId=tw.cid))


@pytest.mark.parametrize("profile", ["nominal", "weak"])
def test_steady_error_is_gravity_torque_over_kp(profile):
    with TwinRobot(profile, q0=Q_TOP) as tw:
        fb = hold(tw, Q_TOP)
        err = Q_TOP - fb.q
        tau_g = gravity_torque(tw, fb.q)  # the torque that holds the arm here
        assert tw.profile.servo.model == "motor"
        kp = np.array(tw.profile.servo.stiffness)  # kp supply tau_max / tau_ref
        for j in (1, 2):  # shoulder and elbow carry the load
            assert err[j] == pytest.approx(tau_g[j] / kp[j], rel=0.15, abs=np.radians(0.01)), f"joint{j + 1}"
        assert abs(fb.qd).max() < 1e-3


def test_nominal_sags_under_2mm_and_weak_10_to_20mm_at_the_top():
    sags = {}
    for profile in ("nominal", "weak"):
        with TwinRobot(profile, q0=Q_TOP) as tw:
            sags[profile] = hold(tw, Q_TOP).extra["sag_mm"]
    assert 0 < sags["nominal"] < 2.0
    assert 10.0 <= sags["weak"] <= 20.0


@pytest.mark.parametrize("q", [Q_TOP, Q_B], ids=["top", "B"])
def test_weaker_motors_never_sag_less(q):
    base = load_profile("nominal")
    kp0, kd0 = np.array(base.servo.kp), np.array(base.servo.kd)
    sags = []
    for scale in (1.0, 0.5, 0.25, 0.1, 0.05):
        prof = base.with_overrides({"servo": {"kp": (kp0 * scale).tolist(), "kd": (kd0 * np.sqrt(scale)).tolist()}})
        with TwinRobot(prof, q0=q) as tw:
            sags.append(hold(tw, q, 1.0).extra["sag_mm"])
    assert all(b >= a for a, b in zip(sags, sags[1:])), sags
    assert sags[-1] > 10 * sags[0]


def test_stall_when_gravity_torque_exceeds_tau_max():
    prof = load_profile("weak").with_overrides({"servo": {"tau_max": [25.0, 1.2, 2.5, 3.0, 3.0, 1.5]}})
    with TwinRobot(prof, q0=Q_B) as tw:
        fb = hold(tw, Q_B, 2.0)
        m = tw.metrics()
        assert fb.extra["sat2"] == 1.0 and abs(fb.extra["tau2"]) == pytest.approx(1.2, abs=0.01)  # less its back-EMF
        assert m["saturated_s_joint2"] > 1.0 and m["stall_events"] >= 1
        assert any(e["kind"] == "stall" and "joint2" in e["message"] for e in tw.events)
        assert fb.extra["sag_mm"] > 30.0
        assert fb.faults == ("stall_joint2",)  # reported, the run goes on (as a servo's overload bit)


def test_deadband_adds_to_the_steady_error():
    base = load_profile("nominal")
    errs = []
    for db in (0.0, 1.0):
        prof = base.with_overrides({"servo": {"deadband_deg": [0, db, 0, 0, 0, 0]}})
        with TwinRobot(prof, q0=Q_TOP) as tw:
            errs.append(abs(np.degrees((Q_TOP - hold(tw, Q_TOP).q)[1])))
    assert errs[1] - errs[0] == pytest.approx(1.0, abs=0.1)


@pytest.mark.parametrize("engine", ["python", None])
def test_physics_step_and_control_tick_are_separate(engine):
    """The engine steps the physics step: one stepSimulation a step (the Python servo), or the tick in one call
    split into its physics steps (the servo in the engine, by default)."""
    with TwinRobot("nominal", physics_step=0.002, control_period=0.02, servo_engine=engine) as tw:
        assert tw.substeps == 10
        hold(tw, np.zeros(6), 0.2)
        assert tw.steps == 100 and tw.ticks == 10 and tw.read_feedback().time == pytest.approx(0.2)
        params = p.getPhysicsEngineParameters(physicsClientId=tw.cid)
        assert params["fixedTimeStep"] / max(params["numSubSteps"], 1) == pytest.approx(0.002)
        assert params["numSubSteps"] == (0 if tw.metadata()["servo_engine"] == "python" else 10)
    with pytest.raises(ConfigError, match="whole number of physics steps"):
        TwinRobot("nominal", physics_step=0.003, control_period=0.01)


def test_bad_setpoints_are_input_errors_and_rate_refusals_faults_that_name_the_joint():
    tw = TwinRobot("nominal")
    with pytest.raises(RobotFault, match="not connected") as e:
        tw.read_feedback()
    assert e.value.kind == "not_connected"
    with tw:
        with pytest.raises(InputError, match="joint2 = 95.00 deg is outside") as e:
            tw.send_setpoint(np.radians([0, 95, 0, 0, 0, 0]), False)
        assert not isinstance(e.value, RobotFault)  # the same type as on every other backend
        with pytest.raises(InputError, match="finite"):
            tw.send_setpoint([0, np.nan, 0, 0, 0, 0], False)
        with pytest.raises(TwinFault, match="joint3 at 500.0 deg/s") as e:
            tw.send_setpoint(np.radians([0, 0, 5, 0, 0, 0]), False)
        assert isinstance(e.value, RobotFault) and e.value.kind == "limit"
        tw.send_setpoint(np.radians([0, 0, 0.5, 0, 0, 0]), False)  # 50 deg/s is fine
    tw.close()  # twice is fine


def test_feedback_latency_and_noise():
    q1 = np.radians([0.5, 0.5, 0.5, 0.5, 0.5, 0.5])
    prof = load_profile("nominal").with_overrides({"feedback": {"latency_ticks": 3}})
    noisy = load_profile("nominal").with_overrides({"feedback": {"noise_q_deg": 0.1, "seed": 1}})
    with TwinRobot("nominal") as a, TwinRobot(prof) as b, TwinRobot(noisy) as c:
        qa, qb, qc = [], [], []
        for _ in range(40):
            for tw in (a, b, c):
                tw.send_setpoint(q1, False)
                tw.wait_tick()
            qa.append(a.read_feedback().q)
            qb.append(b.read_feedback().q)
            qc.append(c.read_feedback().q)
        qa, qb, qc = map(np.array, (qa, qb, qc))
    assert np.allclose(qb[3:], qa[:-3], atol=1e-12) and not np.allclose(qb[3:], qa[3:])
    assert np.degrees(np.std(qc - qa)) == pytest.approx(0.1, rel=0.25)


def test_compiled_servo_matches_the_reference_formula():
    from twin.servo import compile_servo, servo_reference

    rng = np.random.default_rng(5)
    params = dict(kp=rng.uniform(10, 1000, 6), kd=rng.uniform(0, 20, 6), tau_max=rng.uniform(0.5, 5, 6),
                  coulomb=[0.0, 0.1, 0.2, 0.0, 0.05, 0.3], viscous=[0.0, 0.02, 0.0, 0.1, 0.0, 0.05],
                  deadband=np.radians([0, 0.5, 0, 1.0, 0, 0]))
    run = compile_servo(**params)
    for _ in range(50):
        q, qd, qc = rng.normal(0, 0.05, 6), rng.normal(0, 0.5, 6), rng.normal(0, 0.05, 6)
        qd[0] = 0.003  # inside the regularised Coulomb band
        applied = []
        st = tuple((q[j], qd[j], (0.0,) * 6, 0.0) for j in range(6))
        _, u, sat = run(1, st, list(qc), lambda *a, **k: st, lambda *a, forces, **k: applied.append(forces),
                        lambda **k: None, 0, list(range(6)), 1, 0)
        tau_ref, u_ref, sat_ref, _ = servo_reference(q, qd, qc, **params)
        assert np.allclose(applied[0], tau_ref, rtol=1e-12, atol=1e-12)
        assert np.allclose(u, u_ref, rtol=1e-12, atol=1e-12)
        assert [(sat >> j) & 1 for j in range(6)] == sat_ref.astype(int).tolist()


def _track(profile, overrides=None):
    """The worst joint error (rad) at the end of each tick, and how many ticks saturated a joint, while
    ``profile`` follows the default plan's first four seconds (q0 out to the first block and down to it)."""
    from planner import build_plan

    s = build_plan().sample(0.01)
    prof = load_profile(profile) if overrides is None else load_profile(profile).with_overrides(overrides)
    worst, saturated = 0.0, 0
    with TwinRobot(prof, q0=s.q[0]) as tw:
        for q in s.q[:400]:
            tw.send_setpoint(q, False)
            tw.wait_tick()
            worst = max(worst, float(np.abs(tw.read_feedback().q - q).max()))
            saturated += any(tw._sat)
    return worst, saturated


def test_the_ideal_model_puts_every_joint_on_the_command_and_a_servo_does_not():
    worst, saturated = _track("ideal")  # PyBullet's motors leave a few hundredths of a degree at speed
    assert worst < np.radians(0.1) and saturated == 0, np.degrees(worst)
    nominal = _track("nominal")[0]
    assert nominal > 10 * worst, (np.degrees(nominal), np.degrees(worst))  # far closer to the plan than a servo


def test_the_ideal_model_lags_and_saturates_when_its_torque_bound_is_below_what_the_move_needs():
    worst, saturated = _track("ideal", {"servo": {"tau_max": [250.0, 2.0, 200.0, 30.0, 30.0, 15.0]}})
    assert worst > np.radians(1.0) and saturated > 0, (np.degrees(worst), saturated)
