"""The fast mode (``accuracy="fast"``): a 2 ms physics step with the servo's damping taken implicitly.

The compiled step is :func:`twin.servo.implicit_torque` on recorded states, with the position error read
:func:`twin.accuracy.servo_lead` ahead and the mass matrix read again only once the arm has moved; the explicit formula at the
same step shakes the arm apart where the fast mode holds it; bad settings are named. The library's
verdicts in both modes are compared in ``tests/e2e/test_library.py``.
"""
import numpy as np
import pytest

from planner.task import build_plan, default_task
from twin import ConfigError, TwinRobot, load_profile
from twin.accuracy import FAST_MASS_REUSE_RAD, FAST_PHYSICS_STEP, FULL_PHYSICS_STEP, servo_lead
from twin.servo import compile_servo, implicit_torque, servo_reference

from helpers import recorded_states

H = FAST_PHYSICS_STEP


def _slope(params, q, qd, qc, d=1e-7):
    """``-d tau / d qd`` of the formula less its Coulomb friction, by central differences (good to ~1e-7), and whether it is
    the same on both sides (no clip boundary within ``d``)."""
    p0 = {**params, "coulomb": [0.0] * 6}
    lo, mid, hi = (servo_reference(q, qd + s, qc, **p0)[0] for s in (-d, 0.0, d))
    left, right = (mid - lo) / d, (hi - mid) / d
    return -(hi - lo) / (2 * d), np.allclose(left, right, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("model", ["motor", "pd_clip"])
def test_the_fast_step_is_the_implicit_formula_on_recorded_states(model):
    states, cmds = recorded_states(0.8, accuracy="fast")
    with TwinRobot("nominal") as tw:
        M = tw._engine.mass([(q, 0.0) for q in cmds[len(cmds) // 2]])  # the mass matrix midway through the move
    params = load_profile("nominal").with_overrides({"servo": {
        "model": model, "deadband_deg": [0, 0.3, 0, 0.5, 0, 0], "supply": [1, 0.8, 0.6, 1, 1, 0.9],
        "tau_max": [25, 3.0, 1.0, 3, 3, 1.5], "tau_ref": [25, 40, 20, 3, 3, 1.5]}}).servo_model()
    lead = servo_lead(H)
    assert lead == pytest.approx(0.0005)  # the formula held over 2 ms answers 0.5 ms later than over 1 ms
    run = compile_servo(**params, physics_step=H, mass=lambda st: M, lead=lead)
    offset = np.radians([4.0, -4.0, 4.0, -4.0, 4.0, -4.0])  # errors beyond the proportional band
    v_prev = tau_prev = None
    checked, clipped_seen = 0, 0
    for k, (st, qc) in enumerate(zip(states, cmds)):
        qc = qc + (offset if k % 3 == 1 else 0.0)
        applied = []
        _, u, sat = run(1, st, list(qc), lambda *a, **kw: st, lambda *a, forces, **kw: applied.append(forces),
                        lambda **kw: None, 0, list(range(6)), 1, 0)
        q, qd = np.array([s[0] for s in st]), np.array([s[1] for s in st])
        t, u_ref, sat_ref, _ = servo_reference(q, qd, qc, **params, lead=lead)
        assert u == u_ref.tolist() and [(sat >> j) & 1 for j in range(6)] == sat_ref.astype(int).tolist()
        # the damping taken implicitly is the formula's own: the position error read ahead adds its part
        # (kp lead, 2.5 % of kd on the base) explicitly
        slope, clean = _slope(params, q + qd * lead, qd, qc)
        if v_prev is None:
            assert applied[0] == t.tolist()  # the first step has no speed change to take implicitly
        elif clean:
            want = implicit_torque(t, slope, qd, v_prev, tau_prev, M, H)
            assert np.allclose(applied[0], want, rtol=1e-6, atol=1e-7), (k, np.array(applied[0]) - want, slope, sat)
            assert not np.allclose(want, t, rtol=1e-3), "the implicit step should differ from the explicit one"
            checked += 1
            clipped_seen |= sat
        v_prev, tau_prev = qd, np.array(applied[0])
    assert checked > 0.8 * len(states) and clipped_seen, (checked, clipped_seen)


def test_implicit_torque_is_the_formula_in_steady_motion_and_damps_a_speed_change_as_one_joint_would():
    m = np.array([0.06, 0.12, 0.04, 0.01, 0.005, 0.002])
    t = np.array([1.0, -2.0, 0.5, 0.1, 0.0, -0.05])
    v = np.array([0.3, -0.2, 0.1, 0.0, 0.5, 1.0])
    k = np.array([30.0, 29.7, 11.2, 2.2, 1.5, 0.6])
    coupled = np.diag(m) + 0.001
    assert np.allclose(implicit_torque(t, k, v, v, t, coupled, H), t, atol=1e-12)  # no speed change: no bias
    # uncoupled joints, whose speed rose by 0.01 rad/s over the last step under the same torque: each
    # joint's own implicit step, t - k dv with dv = m 0.01 / (m + h k)
    dv = m * 0.01 / (m + H * k)
    assert np.allclose(implicit_torque(t, k, v, v - 0.01, t, np.diag(m), H), t - k * dv, rtol=1e-12)


def _hold_speed(**kw):
    """The largest joint speed (rad/s) over the last 0.2 s of holding the rest pose for 0.6 s, and the pose."""
    with TwinRobot("nominal", **kw) as tw:
        worst = 0.0
        for k in range(60):
            tw.send_setpoint(np.zeros(6), False)
            tw.wait_tick()
            if k >= 40:
                worst = max(worst, max(abs(v) for v in tw._state[1]))
        return worst, np.array(tw._state[0])


def test_the_explicit_servo_shakes_at_the_fast_step_and_the_fast_mode_holds():
    """At 2 ms the elbow's damping over its coupled inertia is past the explicit limit: the arm shakes (or the
    physics blows up); the implicit step holds it as the 1 ms default does."""
    from twin import TwinFault

    try:
        shaking, _ = _hold_speed(physics_step=H)
    except TwinFault as e:
        assert e.kind == "physics"
        shaking = np.inf
    held, q_fast = _hold_speed(accuracy="fast")
    reference, q_full = _hold_speed()
    assert shaking > 1.0 and held < 1e-3, (shaking, held)
    # the default chatters at rest (a few 0.01 rad/s, alternating step to step: its Coulomb friction's slope
    # is explicit), about the same pose: the same sag under gravity
    assert reference < 0.2 and np.abs(q_fast - q_full).max() < 1e-4, (reference, q_fast - q_full)


def test_accuracy_settings_are_named_when_wrong():
    with pytest.raises(ConfigError, match=r"TwinRobot\(accuracy\): expected one of \['full', 'fast'\], got 'quick'") as e:
        TwinRobot("nominal", accuracy="quick")
    assert e.value.key == "accuracy"
    with pytest.raises(ConfigError, match=r"accuracy 'fast' sets the physics step \(2 ms\); give accuracy or "
                                          r"physics_step \(0.0005\), not both") as e:
        TwinRobot("nominal", accuracy="fast", physics_step=0.0005)
    assert e.value.key == "physics_step"
    with pytest.raises(ConfigError, match="control_period 0.005 s must be a whole number of physics steps of 0.002"):
        TwinRobot("nominal", accuracy="fast", control_period=0.005)
    assert TwinRobot("nominal", accuracy="fast").physics_step == H
    assert TwinRobot("nominal", accuracy="fast", physics_step=1e-3).physics_step == H  # the default, stated
    assert TwinRobot("ideal", accuracy="fast").physics_step == 1e-3  # the ideal control keeps its step
    assert TwinRobot("nominal").physics_step == 1e-3


def test_the_fast_steps_inverse_is_numpys_on_mass_matrices_and_falls_back_to_it_off_them():
    """implicit_gain's unrolled Cholesky inverse (once a tick) against numpy's on random SPD matrices of the mass
    matrix's scale and real slopes, and numpy's own inverse for a matrix with a pivot that is not positive."""
    from twin.servo import implicit_gain, spd_inverse

    rng = np.random.default_rng(7)
    for _ in range(300):
        a = rng.normal(size=(6, 6))
        m = a @ a.T * 0.01 + np.eye(6) * 0.002
        k = rng.uniform(0.0, 30.0, 6)
        want = np.linalg.inv(m + H * np.diag(k))
        got = np.array(implicit_gain(tuple(m.ravel()), k, H)).reshape(6, 6)
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    indefinite = np.diag([1.0, -2.0, 3.0, 4.0, 5.0, 6.0])
    assert spd_inverse(indefinite.ravel().tolist()) is None
    assert np.allclose(np.array(implicit_gain(tuple(indefinite.ravel()), [0.0] * 6, H)).reshape(6, 6),
                       np.linalg.inv(indefinite))


def test_the_mass_matrix_is_read_again_once_a_joint_has_moved_and_the_gains_with_it():
    """The fast step keeps the arm's mass matrix (the same object) while no joint is FAST_MASS_REUSE_RAD from
    where it was read, and reads it again past that; the compiled step keeps the gains it derived from a
    matrix until it is given another (a stale gain on a new matrix would be the old arm's)."""
    with TwinRobot("nominal", accuracy="fast") as tw:
        q = [0.1, -0.4, 0.6, 0.0, 0.3, 0.0]
        first = tw._engine.mass([(a, 0.0) for a in q])
        near = [a + 0.9 * FAST_MASS_REUSE_RAD for a in q]
        assert tw._engine.mass([(a, 0.0) for a in near]) is first
        far = list(near)
        far[1] += 0.2 * FAST_MASS_REUSE_RAD  # joint 2 now 1.1 x the distance from where the matrix was read
        moved = tw._engine.mass([(a, 0.0) for a in far])
        assert moved is not first and not np.allclose(moved, first, rtol=1e-6, atol=0)
        assert tw._engine.mass([(a, 0.0) for a in far]) is moved  # and kept from there
    from twin.servo import implicit_gain

    params = load_profile("nominal").servo_model()
    mats = [tuple((np.eye(6) * 0.05 + 0.001).ravel()), tuple((np.eye(6) * 0.02 + 0.001).ravel())]
    given = [mats[0]]
    run = compile_servo(**params, physics_step=H, mass=lambda st: given[0])
    cache = run.__globals__["cache"]  # the gains the compiled step holds, by the slopes they are for
    st = tuple((0.0, 0.1 * j, (0.0,) * 6, 0.0) for j in range(6))
    held = []
    for M in (mats[0], mats[0], mats[1]):
        given[0] = M
        run(2, st, [0.01] * 6, lambda *a, **kw: st, lambda *a, **kw: None, lambda **kw: None, 0, list(range(6)), 1, 0)
        assert cache and all(np.allclose(g, implicit_gain(M, key, H), rtol=1e-12) for key, g in cache.items())
        held.append(dict(cache))
    assert all(held[1][k] is g for k, g in held[0].items())  # the same matrix: the gains kept, not derived again
    assert not any(held[2].get(k) is g for k, g in held[1].items())  # another: derived again for it


def test_only_the_fast_step_reads_the_position_error_ahead():
    """The lead is the fast step's: none at the default's step, none in the default mode even at a 2 ms step
    a caller states, and none for the ideal control (PyBullet's position motors have no formula)."""
    assert servo_lead(FULL_PHYSICS_STEP) == 0.0 and servo_lead(FAST_PHYSICS_STEP) > 0.0
    ahead = f"q0 = q0 + v0 * {servo_lead(FAST_PHYSICS_STEP)!r}"
    with TwinRobot("nominal", accuracy="fast") as tw:
        assert ahead in tw._engine.python.source
    with TwinRobot("nominal", physics_step=FAST_PHYSICS_STEP) as tw:
        assert "q0 = q0 + v0" not in tw._engine.python.source
    with TwinRobot("ideal", accuracy="fast") as tw:
        assert "q0 = q0 + v0" not in tw._engine.python.source


def test_a_block_asleep_where_it_was_takes_the_short_way_and_the_run_is_the_same(monkeypatch):
    """A block at rest that PyBullet has asleep (the fast mode) is where it was last tick: its probes are the last
    tick's and only its contact tick counts go on. Every tick's probes, the metrics and the events are those of the
    same run that works each block out in full every tick."""
    samples = build_plan(default_task()).sample(0.01)

    full_probe, short = TwinRobot._probe_block, [0]

    def run():
        rows = []
        with TwinRobot("nominal", accuracy="fast") as tw:
            for k in range(len(samples)):
                fb = tw.read_feedback()
                rows.append(sorted(fb.extra.items()))
                tw.send_setpoint(samples.q[k], bool(samples.suction[k]))
                tw.wait_tick()
            return rows, repr(sorted(tw.metrics().items())), tw.events

    def counting(self, k, b, pos, is_carried, extra):
        still = self._still[k]
        short[0] += still is not None and not is_carried and pos == still[0]  # the short way's own test
        return full_probe(self, k, b, pos, is_carried, extra)

    def always_in_full(self, k, *a):
        self._still[k] = None
        return full_probe(self, k, *a)

    monkeypatch.setattr(TwinRobot, "_probe_block", counting)
    quick = run()
    monkeypatch.setattr(TwinRobot, "_probe_block", always_in_full)
    slow = run()
    assert short[0] > len(samples) // 2, "the blocks at rest should mostly take the short way"
    first = next((k for k, (a, b) in enumerate(zip(quick[0], slow[0])) if a != b), None)
    assert first is None, f"the probes part at tick {first}"
    assert quick[1:] == slow[1:]


def test_the_short_way_counts_every_contact_a_block_at_rest_has():
    """Wall, block (side strike too) and arm contacts of a block at rest go on counting on the short way, as they do
    in full (the task's blocks at rest touch only each other, so the run above cannot tell)."""
    counts = []
    for short in (True, False):
        with TwinRobot("nominal", accuracy="fast") as tw:
            for _ in range(60):  # the blocks settle and sleep
                tw.send_setpoint(tw.q0, False)
                tw.wait_tick()
            k, b = 0, tw.bodies.blocks[0]
            pos = tw._state[3][k][0]
            assert tw._still[k] is not None and tw._still[k][0] == pos, "block1 should be asleep where it was"
            tw._flags[k] = (0, 1, 1, 1, 1)  # as if it touched a wall, a block from the side and the arm
            extra = {}
            for n in range(3):  # the first in full (the flags are new), then the short way or in full again
                if n == 0 or not short:
                    tw._still[k] = None
                tw._probe_block(k, b, pos, False, extra)
            counts.append((tw._wall_ticks[k], tw._bb_ticks[k], tw._bb_side_ticks[k], tw._arm_knock_ticks[k],
                           sorted(extra.items())))
    assert counts[0][:4] == (3, 3, 3, 3)
    assert counts[0][4] == counts[1][4]
    assert counts[0][:4] == counts[1][:4]
