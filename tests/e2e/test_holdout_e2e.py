"""rig calibrate --holdout: the fitted twin predicts the part of the log it was not fitted on, or is called
over-fitted with the parameter the held-out part asks for named."""
import json

import numpy as np
import pytest

from helpers import imported, rig
from scenarios.logs.calibrate import calibrate
from twin import load_profile
from twin.scene import SceneDescription

pytestmark = pytest.mark.slow

NOISE = {"feedback": {"noise_q_deg": 0.02, "seed": 7}}


def test_a_payload_the_fitted_part_never_carries_is_caught_on_the_held_out_part(tmp_path):
    """The first 1.85 s of the one-block log (the move out of q0, before the cup comes near the block) carry
    no block: a fit there cannot see the 0.20 kg block the weak arm really lifts (nothing it replays changes
    with the block's mass, so the payload stays where it started), and the twin predicts the carry mm off."""
    heavy = SceneDescription().replace(block_mass=0.20)  # the start's scene has 0.06 kg
    log = imported(tmp_path, load_profile("weak").with_overrides(NOISE), scene=heavy)
    out = tmp_path / "fitted.toml"
    r = rig("calibrate", log.path, "--profile", "weak", "--params", "kp3,payload", "--holdout", "last:0.9",
            "--max-replays", "24", "--out", out, "--quiet")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "OVER-FITTED" in r.stdout and "does not predict the held-out part" in r.stdout, r.stdout
    h = json.loads(out.with_suffix(".json").read_text())["holdout"]
    assert h["overfit"] and h["held_rms_mm"] > 4 * h["fitted_rms_mm"], h
    name, asked, fitted = h["responsible"][0]
    assert name == "payload" and fitted == pytest.approx(0.06, abs=0.005) and asked > 0.12, h["responsible"]
    assert out.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"


def test_a_well_posed_fit_predicts_its_held_out_part_and_is_not_called_over_fitted(tmp_path):
    weak = load_profile("weak")
    kp = list(weak.servo.kp)
    kp[2] *= 0.7
    log = imported(tmp_path, weak.with_overrides({"servo": {"kp": kp}, **NOISE}), seconds=12.0)
    res = calibrate(log, "kp3", profile="weak", progress=False, max_replays=30, holdout="last:0.3")
    h = res.holdout
    assert not h["overfit"] and h["responsible"] == [], res.table()
    assert h["held_rms_mm"] < 3 * max(h["noise_floor_mm"], 0.02), res.table()
    assert h["held_rms_mm"] < 0.5 * h["held_rms_before_mm"], res.table()  # the fit helped where it did not look
    assert res.fitted[0] == pytest.approx(kp[2], rel=0.05) and "no sign of over-fitting" in res.table()
    assert res.traces["held"].sum() == pytest.approx(0.3 * len(res.traces["t"]), rel=0.05)
    assert np.isfinite(res.cup_rms_after_mm)


def test_a_budget_too_small_for_the_cross_validation_says_so_without_a_traceback(tmp_path, monkeypatch, capsys):
    """A budget that pays for the fit's first replay and no more: the fit stops there. The cross-validation
    replays the fitted twin over the whole log; with the replay of that very point at hand (the fit never
    moved) it costs nothing and the verdict comes; where it would need a replay of its own (the last replays
    not kept), the report says there is no cross-validation, and the command fails without a traceback.

    The budget is 0.6x what a one-replay calibration takes on this machine, measured first, all in one process
    (workers=1: no pool to start inside it): the first replay starts at once (a fit needs its start), and
    nothing after it fits, even on a machine twice as fast as during the measurement (a fixed second on a
    machine three times faster than the one it was chosen on paid for two)."""
    import time

    import scenarios.logs.calibrate_fit as cf

    log = imported(tmp_path, load_profile("weak"), seconds=4.0)
    took = []
    for _ in range(2):  # the first in a process pays for imports and caches as well: the second is the budget's
        t0 = time.monotonic()
        one = calibrate(log, "kp3", profile="weak", progress=False, max_replays=1, workers=1)
        took.append(time.monotonic() - t0)
        assert one.replays == 1, one.table()
    limit = 0.6 * min(took)
    res = calibrate(log, "kp3", profile="weak", progress=False, time_limit=limit, holdout="last:0.3", workers=1)
    assert res.holdout is not None and res.replays == 1, res.table()  # the verdict from the replay already made
    with monkeypatch.context() as m:
        m.setattr(cf, "RECENT", 0)  # nothing kept: the cross-validation needs a replay the budget cannot pay for
        res = calibrate(log, "kp3", profile="weak", progress=False, time_limit=limit, holdout="last:0.3", workers=1)
    assert res.holdout is None and any("no cross-validation" in n for n in res.notes), res.table()
    assert np.isfinite(res.cup_rms_after_mm) and res.traces["fitted"].shape == res.traces["log"].shape
    out = tmp_path / "fitted.toml"
    r = rig("calibrate", log.path, "--profile", "weak", "--params", "kp3", "--holdout", "last:0.3",
            "--time-limit", f"{limit:.3f}", "--workers", "1", "--out", out, "--quiet")
    assert r.returncode == 0 and "no cross-validation verdict" not in r.stdout and "Traceback" not in r.stderr, \
        r.stdout + r.stderr
    assert out.with_suffix(".png").exists()
    from scenarios.cli.main import main

    with monkeypatch.context() as m:  # the command itself, in this process, with nothing kept
        m.setattr(cf, "RECENT", 0)
        code = main(["calibrate", str(log.path), "--profile", "weak", "--params", "kp3", "--holdout", "last:0.3",
                     "--time-limit", f"{limit:.3f}", "--workers", "1", "--out", str(tmp_path / "again.toml"),
                     "--quiet"])
    printed = capsys.readouterr().out
    assert code == 1 and "no cross-validation verdict" in printed, printed
