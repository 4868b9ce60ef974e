"""The calibration's error bars and confounding test, on Jacobians made up to know the answer (no physics)."""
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
