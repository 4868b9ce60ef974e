"""From a log to the twin's trajectory: jitter removed, gaps kept, suction on the right tick (no physics)."""
import numpy as np
import pandas as pd

from scenarios.logs.format import write_log_frame
from scenarios.logs.replay import log_to_samples, regular_times, smooth_measured, tick_period

DT = 0.01


def jittered_log(tmp_path, rows=200, jitter=0.0012, seed=5, switch_at=(60, 140), commands=True):
    """A log on a 10 ms tick, stamped with uniform jitter; suction on for rows ``switch_at[0]:switch_at[1]``."""
    rng = np.random.default_rng(seed)
    k = np.arange(rows)
    df = pd.DataFrame({"t": 3.0 + k * DT + rng.uniform(-jitter, jitter, rows)})
    for j in range(1, 7):
        df[f"q_{j}"] = 0.1 * j * np.sin(k * DT)
        if commands:
            df[f"q_cmd_{j}"] = 0.1 * j * np.sin(k * DT + 0.02)
    df["suction_cmd"] = ((k >= switch_at[0]) & (k < switch_at[1])).astype(int)
    df["segment"] = np.where(k < switch_at[0], "approach", "carry")
    return write_log_frame(df, tmp_path / "log.csv", parquet=False)


def test_regular_times_remove_jitter_and_keep_gaps():
    rng = np.random.default_rng(1)
    t = np.r_[np.arange(100) * DT, 2.0 + np.arange(50) * DT]  # a 1 s gap
    reg, fix = regular_times(t + rng.uniform(-0.002, 0.002, t.size))
    assert 0.0015 < fix < 0.0021
    assert np.max(np.abs(reg - t)) < 5e-4  # back on the tick, within the fit of a line
    assert reg[100] - reg[99] > 0.9  # the gap is still there


def test_suction_and_labels_switch_on_the_logged_tick(tmp_path):
    for seed in range(5):  # several jitter draws: a row a few us after its tick must not make it late
        log = jittered_log(tmp_path, seed=seed)
        src = log_to_samples(log, tick_period(log))
        s = src.samples
        assert s.t.size == 200 and np.allclose(np.diff(s.t), DT)
        on = np.flatnonzero(s.suction)
        assert (on[0], on[-1]) == (60, 139), seed
        assert s.segment_names == ["approach", "carry"] and np.flatnonzero(s.segment)[0] == 60
        assert any("jittered by up to" in n for n in src.notes)
        # the log put back on the replay's clock (which starts at its first row): its rows on the ticks
        ref = src.reference(log)
        assert ref.t[0] == log.t[0] == src.t0
        assert np.max(np.abs(ref.t - src.t0 - s.t)) < 2e-4 < np.max(np.abs(log.t - src.t0 - s.t))
        assert ref.df["q_3"].equals(log.df["q_3"])


def test_without_commands_the_measured_joints_drive_the_twin(tmp_path):
    log = jittered_log(tmp_path, commands=False)
    src = log_to_samples(log, tick_period(log))
    assert src.source == "q"
    assert np.allclose(src.samples.q[:, 2], log.df["q_3"].to_numpy(), atol=2e-4)  # sampled on its own rows


def test_measured_joints_are_smoothed_without_lag_and_commands_are_not(tmp_path):
    rng = np.random.default_rng(2)
    k = np.arange(400)
    clean = 0.5 * np.sin(2 * np.pi * 0.5 * k * DT)  # a 2 s swing, 0.5 rad
    noise = np.radians(0.05) * rng.standard_normal(k.size)
    df = pd.DataFrame({"t": k * DT})
    for j in range(1, 7):
        df[f"q_{j}"] = clean + noise
    log = write_log_frame(df, tmp_path / "log.csv", parquet=False)
    s = log_to_samples(log, DT).samples
    err = s.q[:, 0] - clean
    assert np.degrees(np.std(err[20:-20])) < 0.5 * np.degrees(0.05)  # the noise is cut
    # no lag: the smoothed swing lines up with the clean one, not a tick later or earlier
    lags = [np.sum((s.q[20:-20, 0] - np.roll(clean, d)[20:-20]) ** 2) for d in (-2, -1, 0, 1, 2)]
    assert int(np.argmin(lags)) == 2
    # the twice-differenced noise is over a thousand deg/s^2 (the lab's limit: 500); smoothed, a tenth of it
    acc_noise = lambda e: np.degrees(np.std(np.diff(e[20:-20], 2)) / DT ** 2)  # noqa: E731
    assert acc_noise(noise) > 1000 and acc_noise(err) < 0.1 * acc_noise(noise)
    # the same log with commands: the commands drive the twin as they are
    df = df.assign(**{f"q_cmd_{j}": clean + noise for j in range(1, 7)})
    log = write_log_frame(df, tmp_path / "cmd" / "log.csv", parquet=False)
    assert np.allclose(log_to_samples(log, DT).samples.q[:, 0], clean + noise)


def test_the_smoothing_follows_a_rest_to_rest_move():
    t = np.arange(300) * DT
    x = np.where(t < 0.6, 0.5 * (1 - np.cos(np.pi * t / 0.6)), 1.0)  # 1 rad in 0.6 s
    assert np.degrees(np.abs(smooth_measured(np.tile(x[:, None], (1, 6)), DT)[:, 0] - x).max()) < 0.05


def test_a_longer_smoothing_window_cuts_more_noise():
    rng = np.random.default_rng(4)
    q = np.radians(0.05) * rng.standard_normal((500, 6))
    left = [np.std(smooth_measured(q, DT, w)[20:-20]) for w in (0.05, 0.1, 0.15, 0.3)]
    assert all(a > b for a, b in zip(left, left[1:])) and left[0] < np.std(q)
