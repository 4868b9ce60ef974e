"""Held-out validation: does a twin profile predict motion it was not fitted on?

``rig validate PROFILE LOG [LOG ...]`` replays each log on the twin with the
profile (:func:`scenarios.logs.replay.replay`: the log's commands, or its
smoothed measured joints) and measures the prediction against the log's
measured motion, without the time alignment ``rig compare`` applies: a
latency the profile gets wrong is a prediction error too. Per log:

- the suction point's RMS error (mm), per joint (deg) and per segment;
- the log's noise floor (:func:`.calibrate_verdict.noise_floor`, the estimate
  calibration uses), at the suction point and per joint, and the error in
  multiples of it: a twin that predicts the arm leaves about 1x;
- the joint predicted worst against its own floor, named.

A log fails on ``tolerances`` (``cup_rms_mm``, ``joint_rms_deg``: absolute)
and on ``within`` (the suction-point error over ``within`` times the floor,
never below ``resolution_mm``, as calibration's verdict).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner import N_JOINTS, fk

from ..errors import ScenarioError
from .calibrate_verdict import RESOLUTION_MM, noise_floor
from .format import Log, read_log

#: The tolerance keys of :func:`validate`.
TOLERANCES = {"cup_rms_mm": "suction-point RMS prediction error (mm)",
              "joint_rms_deg": "largest per-joint RMS prediction error (deg)"}


class ValidationError(ScenarioError):
    """Validation cannot run as asked (an unknown tolerance key, no logs)."""


@dataclass
class Prediction:
    """How well a profile predicts one log (see the module docstring)."""

    log: str
    profile: str
    samples: int
    cup_rms_mm: float
    joint_rms_deg: list
    noise_floor_mm: float
    joint_floor_deg: list
    segments: list
    latency_s: float
    worst_joint: int
    failures: list = field(default_factory=list)
    fault: str | None = None
    #: the twin's error at the suction point over time, (t, mm), and the segment labels: for the plot
    series: tuple = field(default=None, repr=False)

    @property
    def passed(self) -> bool:
        return not self.failures and self.fault is None

    @property
    def floor_ratio(self) -> float:
        """The suction-point error in multiples of the noise floor (never below the resolution)."""
        return self.cup_rms_mm / max(self.noise_floor_mm, RESOLUTION_MM)

    def to_dict(self) -> dict:
        return {"log": self.log, "profile": self.profile, "passed": self.passed, "samples": self.samples,
                "cup_rms_mm": self.cup_rms_mm, "joint_rms_deg": self.joint_rms_deg,
                "noise_floor_mm": self.noise_floor_mm, "joint_floor_deg": self.joint_floor_deg,
                "floor_ratio": self.floor_ratio, "worst_joint": self.worst_joint, "segments": self.segments,
                "latency_s": self.latency_s, "failures": self.failures, "fault": self.fault}

    def table(self) -> str:
        lines = [f"{self.log}: {'PREDICTED' if self.passed else 'NOT PREDICTED'} by {self.profile}",
                 f"  suction point {self.cup_rms_mm:.3g} mm RMS, {self.floor_ratio:.2g}x the log's noise floor "
                 f"({self.noise_floor_mm:.3g} mm); latency seen {self.latency_s * 1000:+.1f} ms",
                 "  joint      RMS deg   floor deg",
                 *(f"  joint{j + 1:<5}{e:>8.3f}{f:>12.4f}" + ("   <- worst against its floor"
                                                             if j + 1 == self.worst_joint else "")
                   for j, (e, f) in enumerate(zip(self.joint_rms_deg, self.joint_floor_deg))),
                 "  segment                     cup RMS mm"]
        lines += [f"  {s['segment']:<28}{s['cup_rms_mm']:>10.3f}" for s in self.segments]
        if self.fault:
            lines.append(f"  the twin stopped on a fault: {self.fault}")
        lines += [f"  FAIL {f}" for f in self.failures]
        return "\n".join(lines)


def _check_tolerances(tolerances: dict) -> dict:
    bad = sorted(set(tolerances) - set(TOLERANCES))
    if bad:
        raise ValidationError(f"--tolerance {bad[0]}: unknown key; the keys are " + ", ".join(
            f"{k} ({v})" for k, v in TOLERANCES.items()))
    return dict(tolerances)


def predict(hw: Log, twin: Log, profile: str, dt: float, latency_s: float = 0.0, t_hw=None) -> Prediction:
    """The prediction metrics of ``twin`` (a replay of ``hw``) against ``hw``'s measured joints, on the twin's
    ticks (no time alignment). ``t_hw``: the times ``hw``'s rows were taken at (a jittered log's stamps put
    back on their ticks, as the replay does; ``hw.t`` by default)."""
    t = twin.t
    t_hw = hw.t if t_hw is None else t_hw
    q_hw = np.stack([np.interp(t, t_hw, hw.joints("q")[:, j]) for j in range(N_JOINTS)], axis=1)
    q_tw = twin.joints("q")
    err_cup = np.linalg.norm(fk(q_tw)[:, :3, 3] - fk(q_hw)[:, :3, 3], axis=1) * 1000
    err_q = np.degrees(np.sqrt(np.mean((q_tw - q_hw) ** 2, axis=0)))
    floor_mm, floor_deg = noise_floor(q_hw, dt)
    # the worst joint against its own floor (a joint that barely moves has a tiny error and a tiny floor)
    worst = int(np.argmax(err_q / np.maximum(floor_deg, 1e-3))) + 1
    labels = twin.df["segment"].astype(str).to_numpy() if "segment" in twin.df.columns else np.full(len(t), "")
    segments = []
    for seg in dict.fromkeys(labels):
        m = labels == seg
        segments.append({"segment": seg, "samples": int(m.sum()),
                         "cup_rms_mm": float(np.sqrt(np.mean(err_cup[m] ** 2)))})
    return Prediction(log=str(hw.path), profile=profile, samples=len(t),
                      cup_rms_mm=float(np.sqrt(np.mean(err_cup ** 2))), joint_rms_deg=[float(e) for e in err_q],
                      noise_floor_mm=float(floor_mm), joint_floor_deg=[float(f) for f in floor_deg],
                      segments=segments, latency_s=float(latency_s), worst_joint=worst,
                      series=(t, err_cup, labels))


def validate(profile, logs, *, scene=None, out, tolerances: dict | None = None, within: float | None = None,
             resolution_mm: float = RESOLUTION_MM, physics_step: float = 0.001, plots: bool = True,
             progress: bool = False) -> list:
    """Replay each of ``logs`` with ``profile`` and judge the prediction (module docstring); a
    :class:`Prediction` per log, and ``validate.json`` (and ``validate.png``) in ``out``."""
    from .replay import replay, tick_period

    tol = _check_tolerances(tolerances or {})
    if within is not None and not within > 0:
        raise ValidationError(f"--within {within}: expected a positive multiple of the noise floor")
    if not logs:
        raise ValidationError("validate: no log given")
    out = Path(out)
    name = profile if isinstance(profile, str) else str(getattr(profile, "name", profile))
    results = []
    for k, item in enumerate(logs, 1):
        hw = item if isinstance(item, Log) else read_log(item)
        res = replay(hw, profile=profile, scene=scene, out=out / f"{k}_{Path(hw.path).parent.name or 'log'}",
                     physics_step=physics_step, progress=progress, plots=False)
        pred = predict(hw, res.twin_log, str(name), tick_period(hw, physics_step), res.compare.latency_s,
                       t_hw=res.source.t_log)
        pred.fault = res.fault
        if "cup_rms_mm" in tol and pred.cup_rms_mm > tol["cup_rms_mm"]:
            pred.failures.append(f"cup_rms_mm {pred.cup_rms_mm:.3g} > {tol['cup_rms_mm']:g}")
        if "joint_rms_deg" in tol and max(pred.joint_rms_deg) > tol["joint_rms_deg"]:
            j = int(np.argmax(pred.joint_rms_deg)) + 1
            pred.failures.append(f"joint_rms_deg {max(pred.joint_rms_deg):.3g} > {tol['joint_rms_deg']:g} "
                                 f"(joint{j})")
        if within is not None:
            bound = within * max(pred.noise_floor_mm, resolution_mm)
            if pred.cup_rms_mm > bound:
                pred.failures.append(
                    f"the suction point is {pred.cup_rms_mm:.3g} mm off, over {within:g}x the log's noise floor "
                    f"({bound:.3g} mm); predicted worst: joint{pred.worst_joint} "
                    f"({pred.joint_rms_deg[pred.worst_joint - 1]:.3g} deg RMS against a floor of "
                    f"{pred.joint_floor_deg[pred.worst_joint - 1]:.2g} deg)")
        results.append(pred)
    out.mkdir(parents=True, exist_ok=True)
    (out / "validate.json").write_text(json.dumps({"profile": str(name), "within": within, "tolerances": tol,
                                                   "logs": [r.to_dict() for r in results]}, indent=2))
    if plots:
        plot_predictions(results, out / "validate.png")
    return results


def plot_predictions(results: list, path) -> Path:
    """The suction point's prediction error over time, one panel per log, segments shaded, the floor drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 1, figsize=(10, 2.6 * len(results)), squeeze=False)
    for ax, r in zip(axes[:, 0], results):
        t, err, labels = r.series
        change = np.flatnonzero(labels[1:] != labels[:-1]) + 1
        edges = np.r_[0, change, len(t) - 1]
        for n, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            if n % 2:
                ax.axvspan(t[a], t[b], color="0.92", lw=0)
        ax.plot(t, err, color="tab:blue", lw=1, label="twin - arm, suction point")
        ax.axhline(max(r.noise_floor_mm, RESOLUTION_MM), color="0.4", ls="--", lw=1, label="noise floor")
        ax.set_ylabel("mm")
        ax.set_title(f"{Path(r.log).name}: {r.cup_rms_mm:.3g} mm RMS, {r.floor_ratio:.2g}x the floor",
                     fontsize=9, loc="left")
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


__all__ = ["validate", "predict", "Prediction", "ValidationError", "TOLERANCES", "plot_predictions"]
