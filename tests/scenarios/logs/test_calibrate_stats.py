"""The calibration's error bars, confounding test, noise floor, verdict, grid stage and budget, on made-up
Jacobians, signals and costs that know the answer (no physics)."""
import time

import numpy as np
import pytest

from scenarios.logs.calibrate_stats import CONFOUNDED, error_bars


def test_error_bars_match_the_scatter_of_repeated_fits():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(400, 3)) * [1.0, 0.2, 5.0]
    x_true = np.array([0.3, -1.0, 0.05])
    noise = 0.01
    # fit y = J x + e for many noise draws: the estimates scatter by what error_bars predicts from one draw
    fits, stds = [], []
    for _ in range(300):
        y = J @ x_true + rng.normal(scale=noise, size=400)
        x, *_ = np.linalg.lstsq(J, y, rcond=None)
        r = J @ x - y
        std, corr, live = error_bars(J, float(r @ r), 400 - 3)
        fits.append(x)
        stds.append(std)
    assert live.all()
    assert np.mean(stds, axis=0) == pytest.approx(np.std(fits, axis=0), rel=0.15)
    assert np.allclose(np.diag(corr), 1.0) and np.all(np.abs(corr[np.triu_indices(3, 1)]) < 0.3)


def test_a_column_the_log_never_moves_gets_no_error_bar_and_no_correlation():
    rng = np.random.default_rng(4)
    J = rng.normal(size=(200, 3))
    J[:, 1] = 0.0  # a torque limit never reached
    std, corr, live = error_bars(J, 1.0, 197)
    assert list(live) == [True, False, True]
    assert np.isinf(std[1]) and np.isfinite(std[[0, 2]]).all()
    assert not corr[1].any() and not corr[:, 1].any()


def test_two_columns_that_move_the_residual_alike_are_confounded():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(2, 300))
    J = np.stack([a, a + 0.05 * b, b], axis=1)  # parameters 0 and 1 do nearly the same thing
    _, corr, _ = error_bars(J, 1.0, 297)
    assert abs(corr[0, 1]) > CONFOUNDED
    assert abs(corr[0, 2]) < CONFOUNDED and abs(corr[1, 2]) < CONFOUNDED


# ----------------------------------------------------------------------------- noise floor and verdict
def test_the_noise_floor_recovers_the_encoder_noise_and_grows_with_it():
    from scenarios.logs.calibrate_verdict import noise_floor

    rng = np.random.default_rng(6)
    t = np.arange(1500) * 0.01
    q = np.stack([0.3 * np.sin(0.7 * t + j) for j in range(6)], axis=1) + 0.2
    floors = []
    for sigma_deg in (0.0, 0.01, 0.02, 0.05):
        noisy = q + np.radians(sigma_deg) * rng.standard_normal(q.shape)
        cup_mm, joint_deg = noise_floor(noisy, 0.01)
        if sigma_deg:
            assert joint_deg == pytest.approx(np.full(6, sigma_deg), rel=0.1)
        floors.append(cup_mm)
    assert floors[0] < 0.01 and all(a < b for a, b in zip(floors, floors[1:]))


def test_the_verdict_holds_a_fit_to_its_log_s_noise_floor():
    from scenarios.logs.calibrate_verdict import explained

    assert explained(0.3, 0.2) and not explained(0.7, 0.2)  # 3x the floor by default
    assert explained(0.3, 0.2, ratio=2.0) and not explained(0.5, 0.2, ratio=2.0)
    assert explained(0.05, 0.0) and not explained(0.08, 0.0)  # a noise-free log is held to the resolution
    assert type(explained(np.float64(0.1), np.float64(0.2))) is bool  # it goes into the JSON report


# ----------------------------------------------------------------------------- the grid stage and the budget
class _FakeFit:
    """The calibration's replays stood in for by a cost with its valley at ``truth`` (log-scale), no physics."""

    def __init__(self, fit, truth, max_replays):
        from scenarios.logs.calibrate_fit import _Fit

        self.fit, self.truth, self.max_replays, self.replays, self.reserve = fit, np.asarray(truth), max_replays, 0, 0
        self.pack = lambda v: _Fit.pack(self, v)

    def run(self, value_sets, params=None):
        from scenarios.logs.calibrate_fit import BudgetSpent

        if self.replays + len(value_sets) > self.max_replays:
            raise BudgetSpent("replays")
        self.replays += len(value_sets)
        return [(np.asarray(v, float), None) for v in value_sets]

    def resid(self, v):
        d = np.log(v / self.truth)
        return np.r_[d, 0.3 * d[0] * d[1]]  # coupled, with one valley


def _params(names):
    from twin import load_profile

    from scenarios.logs.calibrate_params import parse_params

    return parse_params(names, load_profile("nominal"))


def test_the_grid_stage_finds_a_stiffness_ten_times_off_and_a_damping_three_times_off():
    from scenarios.logs.calibrate_search import basin_search

    fit = _params("kp2,kd3,tau_max4")
    start = np.array([p.start for p in fit])
    truth = start * [0.1, 3.0, 1.0]
    F = _FakeFit(fit, truth, max_replays=100)
    values, resid, notes = basin_search(F, start, F.resid(start))
    assert np.all(np.abs(np.log(values / truth)) < np.log(1.8)), values  # in the basin of the truth
    assert values[2] == start[2]  # a torque limit alone is not the grid's (its own grid is the demand's)
    assert any("moved the start" in n for n in notes)


class _WeakMotorFit(_FakeFit):
    """A valley where a joint's kp, kd and tau_max are all a tenth of the start, and moving any one of them
    alone is worse than not moving at all (the weak motor of the motor servo model)."""

    def resid(self, v):
        a, b, c = np.log(v / self.truth)
        return np.array([3.0 * (a - b), 3.0 * (b - c), 0.1 * (a + b + c)])


def test_the_grid_stage_scales_a_joint_s_motor_as_one():
    from scenarios.logs.calibrate_search import basin_search, motor_groups

    fit = _params("kp2,kd2,tau_max2")
    assert motor_groups(fit) == [(1, [0, 1, 2])] and motor_groups(_params("kp2,kd3")) == []
    start = np.array([p.start for p in fit])
    F = _WeakMotorFit(fit, start * 0.1, max_replays=100)
    one = start.copy()
    one[0] *= 0.1
    assert float(F.resid(one) @ F.resid(one)) > float(F.resid(start) @ F.resid(start))  # one at a time: worse
    values, resid, notes = basin_search(F, start, F.resid(start))
    assert np.allclose(values, start * 0.1) and float(resid @ resid) < 1e-20, values
    assert any("kp2 1150 -> 115" in n and "tau_max2 40 -> 4" in n for n in notes), notes


def test_the_grid_stage_stops_inside_its_budget_and_keeps_its_best():
    from scenarios.logs.calibrate_search import basin_search

    fit = _params("kp2,kp3")
    start = np.array([p.start for p in fit])
    F = _FakeFit(fit, start * [0.1, 0.1], max_replays=6)
    values, resid, notes = basin_search(F, start, F.resid(start))
    assert F.replays <= 6 and any("budget was spent" in n for n in notes)
    assert float(resid @ resid) < float(F.resid(start) @ F.resid(start))  # the first scan's best is kept


def test_a_batch_the_budget_cannot_pay_for_is_not_started():
    from scenarios.logs.calibrate_fit import _Fit
    from scenarios.progress import Progress

    F = _Fit([], None, None, None, 0.001, np.zeros((3, 6)), None, Progress(1, enabled=False), max_replays=10)
    assert F.affordable(10) and not F.affordable(11)
    F.reserve = 4
    assert F.affordable(6) and not F.affordable(7)
    F.reserve = 0
    F.deadline, F.round_times = time.monotonic() + 5.0, [3.0]
    assert F.affordable(1) and not F.affordable(2)  # two rounds of 3 s on one worker would pass the deadline
    F.deadline = time.monotonic() + 10.0
    assert F.affordable(3)
    F.reserve = 1  # the replay kept back for a later stage needs its 3 s too
    assert F.affordable(2) and not F.affordable(3)


# ----------------------------------------------------------------------------- the local fit's end
def test_worse_means_worse_than_the_log_can_tell():
    from scenarios.logs.calibrate_fit import worse
    from scenarios.logs.calibrate_stats import PROBE_SIGNIFICANCE

    rng = np.random.default_rng(3)
    f = rng.normal(0.0, 1e-4, 2000)
    sigma2 = float(f @ f) / (f.size - 2)
    bump = np.zeros_like(f)
    for rise, expected in ((0.5, False), (2.0, True)):  # in units of the bar
        bump[0] = np.sqrt(rise * PROBE_SIGNIFICANCE * sigma2 + f[0] ** 2) * np.sign(f[0] or 1.0) - f[0]
        assert worse(f + bump, f, 2) is expected
    assert not worse(f, f + bump, 2)  # better is never worse


class _BackEmfFit:
    """A joint's kp and torque limit, where the limit is never reached (the joint asks for at most 3.11 N m)
    but still shows in the motion (the motor model's back-EMF follows it): the log's truth is kp 115 and a
    limit of 4 N m, over an encoder noise. No physics: :func:`_fit_values` on a stand-in of the replays."""

    ASKED = 3.11

    def __init__(self):
        from scenarios.logs.calibrate_fit import _Fit
        from scenarios.progress import Progress

        fit = _params("kp2,tau_max2")
        self.F = F = _Fit(fit, None, None, None, 0.001, np.zeros((3, 6)), None, Progress(1, enabled=False),
                          max_replays=300)
        t = np.linspace(0.0, 6.0, 3000)
        noise = np.random.default_rng(5).normal(0.0, 1e-4, t.size)

        def run(value_sets, params=None, unclipped=()):
            F.replays += len(value_sets)
            out = []
            for v in value_sets:
                tau = float(v[1])
                peaks = np.zeros((2, 6))
                peaks[0, 1] = min(tau, self.ASKED)
                peaks[1, 1] = 1.0 if tau < self.ASKED else 0.0  # the clip binds only under what is asked
                out.append((np.asarray(v, float), peaks))
            return out

        def resid(v):
            kp, tau = float(v[0]), float(v[1])
            return (noise + 1e-3 * np.log(kp / 115.0) * np.sin(t) + 1e-3 * np.log(tau / 4.0) * np.cos(3 * t)
                    + 5e-3 * max(0.0, np.log(self.ASKED / tau)) * np.ones_like(t))

        F.run, F.resid = run, resid


def test_a_limit_that_shows_through_the_back_emf_is_not_raised_out_of_reach_at_the_fit_s_expense():
    """The 60 s calibration benchmark's case: the grid lands on the truth, the limit is never reached, and
    raising it to the profile's 40 N m (out of reach) would change the motion by far more than the noise.
    The fit keeps the limit where it put it (no value reported) and judges kp2 where it is, instead of
    throwing the whole local fit away as "worse than its start"."""
    from scenarios.logs.calibrate_fit import _fit_values

    fake = _BackEmfFit()
    F = fake.F
    start = np.array([115.0, 4.0])  # the grid stage's best: the truth
    demand = np.zeros(6)
    demand[1] = fake.ASKED
    out = _fit_values(F, start, F.resid(start), demand, np.array([False, True]))
    assert not any("ended worse" in n for n in out.notes), out.notes
    assert out.values[0] == pytest.approx(115.0, rel=0.02) and out.values[1] == pytest.approx(4.0, rel=0.02)
    assert any(n.startswith("tau_max2: left at the fitted") for n in out.notes), out.notes
    assert out.active[0] and not out.active[1] and out.reasons[1].startswith("not reached")
    assert np.linalg.norm(out.J[:, 0]) > 0 and not out.J[:, 1].any()  # kp2 is judged; the limit carries nothing


def test_a_budget_spent_on_the_raised_limit_leaves_the_fit_s_own_values_and_residual():
    """The replay of the limit raised out of reach is the one the budget cannot pay for: the profile keeps
    the limit the fit replayed, so the errors reported are the written profile's."""
    from scenarios.logs.calibrate_fit import BudgetSpent, _fit_values

    fake = _BackEmfFit()
    F = fake.F
    run = F.run

    def run_until_raised(value_sets, params=None, unclipped=()):
        if any(float(v[1]) > 10.0 for v in value_sets):
            raise BudgetSpent("time")
        return run(value_sets, params, unclipped)

    F.run = run_until_raised
    demand = np.zeros(6)
    demand[1] = fake.ASKED
    start = np.array([115.0, 4.0])
    out = _fit_values(F, start, F.resid(start), demand, np.array([False, True]))
    assert out.values[1] == pytest.approx(4.0, rel=0.02), out.values
    assert float(out.f0 @ out.f0) == pytest.approx(float(F.resid(out.values) @ F.resid(out.values)), rel=1e-9)
    assert any("budget was spent before the raised limit" in n for n in out.notes), out.notes


# ----------------------------------------------------------------------------- stopping where the log's noise is
def test_the_grid_stage_stops_once_its_best_point_is_down_to_the_log_s_noise():
    """``settled`` says when a residual is down to the log's noise: the scans after it could fit nothing
    better, so they are not replayed; where it never says so, every scan runs."""
    from scenarios.logs.calibrate_search import basin_search

    fit = _params("kp2,kd2,tau_max2,kp3")
    start = np.array([p.start for p in fit])
    truth = start * [0.1, 0.1, 0.1, 1.0]  # the first scan (joint 2's motor strength) lands on it
    runs = {}
    for name, settled in (("never", lambda r: None), ("at the floor", lambda r: "fits" if r @ r < 1e-12 else None)):
        F = _FakeFit(fit, truth, max_replays=100)
        values, resid, notes = basin_search(F, start, F.resid(start), settled)
        assert np.allclose(values, truth), (name, values)
        runs[name] = (F.replays, notes)
    assert runs["at the floor"][0] == 4 < runs["never"][0], runs  # one scan of four factors, then the stop
    assert "the grid stage stopped before kp2: its best point fits" in runs["at the floor"][1], runs
    assert not any("stopped before" in n for n in runs["never"][1]), runs


def test_the_torque_limit_grid_is_skipped_only_where_the_fit_is_down_to_the_noise_and_no_limit_binds():
    from scenarios.logs.calibrate_fit import _fit_values

    demand = np.zeros(6)
    demand[1] = _BackEmfFit.ASKED
    seen = {}
    for name, start, settled in (("settled", [115.0, 4.0], lambda r: "fits"), ("not settled", [115.0, 4.0], None),
                                 ("a limit binds", [115.0, 3.0], lambda r: "fits")):
        fake = _BackEmfFit()
        start = np.array(start)
        out = _fit_values(fake.F, start, fake.F.resid(start), demand, np.array([False, True]), settled)
        seen[name] = (fake.F.replays, any(n.startswith("the torque-limit grid and the joint fit were skipped")
                                          for n in out.notes))
        if name == "settled":
            assert out.reasons[1].startswith("not reached") and out.values[1] == pytest.approx(4.0), out.notes
    assert seen["settled"][1] and not seen["not settled"][1] and not seen["a limit binds"][1], seen
    assert seen["settled"][0] < seen["not settled"][0] - 5, seen  # the grid's replays are what it saves


def test_a_value_set_replayed_lately_is_not_replayed_again(monkeypatch):
    """A replay is deterministic: the same values (same latency, same clip) come from the last replays, and
    cost no replay; anything else that changes what is replayed is replayed."""
    from twin import load_profile

    import scenarios.logs.calibrate_fit as cf
    from scenarios.progress import Progress

    replayed = []

    def replay(job):
        replayed.append(job)
        return (np.full((3, 6), float(len(replayed))), None)

    monkeypatch.setattr(cf, "_replay_q", replay)
    fit = _params("kp2,tau_max2")
    F = cf._Fit(fit, load_profile("nominal"), None, None, 0.001, np.zeros((3, 6)), None, Progress(1, enabled=False),
                max_replays=40)
    a, b = np.array([115.0, 4.0]), np.array([200.0, 4.0])
    back = F.unpack(F.pack(a))  # the grid stage's best point, back from the fit's log scale
    r = F.run([a, b, back])
    assert F.replays == 2 and r[0][0] is r[2][0] and r[1][0][0, 0] == 2.0
    assert F.run([a * (1 + 1e-9)])[0][0][0, 0] == 3.0 and F.replays == 3  # a billionth off is another arm
    assert F.run([a])[0][0] is r[0][0] and F.replays == 3
    F.run([a], unclipped=[0])  # the limits lifted: another replay
    F.latency_ticks = 2  # another latency: another replay
    F.run([a])
    assert F.replays == 5
    F.max_replays = F.replays  # spent: what is at hand still comes back, anything new is refused
    assert F.run([a])[0][0][0, 0] == 5.0
    with pytest.raises(cf.BudgetSpent):
        F.run([b])
    F.max_replays = 100
    for k in range(cf.RECENT):
        F.run([np.array([300.0 + k, 4.0])])
    n = F.replays
    F.run([a])  # pushed out by RECENT newer ones: replayed again
    assert F.replays == n + 1


# ----------------------------------------------------------------------------- the verdict's probes
def _judged(cost_below_limit: float, at_floor: bool = False):
    """_judge on kp2 and tau_max2 at kp 115, a 4 N m limit, where every probe raises the cost 10x except the
    limit's probe from below (22 % lower), whose cost is ``cost_below_limit`` x the fit's."""
    from scenarios.logs.calibrate_fit import _Fit
    from scenarios.logs.calibrate_stats import _judge
    from scenarios.progress import Progress

    fit = _params("kp2,tau_max2")
    F = _Fit(fit, None, None, None, 0.001, np.zeros((3, 6)), None, Progress(1, enabled=False), max_replays=300)
    values = np.array([115.0, 4.0])
    rng = np.random.default_rng(11)
    f0 = rng.normal(0.0, 1e-4, 400)
    c0 = float(f0 @ f0)
    J = rng.normal(0.0, 1.0, (400, 2))  # well conditioned: small error bars for both
    F.costs = lambda sets: [c0 * (cost_below_limit if v[1] < values[1] else 10.0) for v in sets]
    notes, reasons = [], ["", ""]
    _, ident = _judge(F, values, J, f0, np.array([True, True]), np.array([False, True]), F.lo, F.hi, notes,
                      reasons, at_floor=at_floor)
    return ident, notes, reasons


def test_a_probe_that_fits_better_than_the_fit_marks_nothing_identifiable():
    """A torque limit's cost is not convex (one joint's limit too high and another's too low sag the cup
    alike): the six-parameter acceptance fit ended at tau_max2 4.09 (truth 3.3) with an error bar of 0.018,
    where tau_max2 at 3.35, the others as fitted, fitted the log better (cup RMS 0.047 against 0.071 mm)."""
    ident, notes, _ = _judged(10.0)
    assert ident == [True, True] and not any("local minimum" in n for n in notes)  # a real minimum
    ident, notes, reasons = _judged(0.3)
    assert ident == [False, False]
    assert any(n.startswith("the fit ended in a local minimum: tau_max2 = 3.275") and "0.3x" in n for n in notes), notes
    assert all("local minimum (a probe of tau_max2 fits better)" in r for r in reasons), reasons
    ident, notes, _ = _judged(0.9999)  # better by less than the log can tell: still a minimum
    assert ident == [True, True] and not any("local minimum" in n for n in notes)
    # a fit at the log's noise floor (the encoder-noise case: offset 4.48 mm, truth 5, its probe 4 % better):
    # every point near it explains the log, none is another minimum
    ident, notes, _ = _judged(0.3, at_floor=True)
    assert ident == [True, True] and not any("local minimum" in n for n in notes)
