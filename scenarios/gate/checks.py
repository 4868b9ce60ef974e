"""The CI smoothness gate: limits, jerk, velocity continuity, stalls, SPARC.

``rig check`` calls :func:`check_plan` (a plan or its samples, no
simulation) or :func:`check_log` (a run log: the commanded ``q_cmd`` and the
measured ``q``). Each returns a :class:`GateReport` holding one
:class:`Finding` per check and segment (or join, or movement), a readable
:meth:`GateReport.text`, and :meth:`GateReport.to_junit` for CI systems.

Checks (bounds in :class:`GateBounds`; details and references in
``docs/smoothness.md``):

``position_limit``, ``velocity_limit``, ``acceleration_limit``
    The lab's differenced limit check, :func:`planner.limits.check_limits`
    (not re-implemented here), reported per segment.
``jerk_peak``, ``jerk_rms``
    Jerk by one more difference of the lab's differenced acceleration,
    ``j_k = (a_k - a_{k-1}) / dt`` (the third difference of positions; none
    for the first three samples), peak and RMS per segment (worst joint).
``velocity_continuity``
    At every segment join: the joint velocity extrapolated to the join
    time from the two differenced velocities on each side; the jump between
    the two sides (worst joint, deg/s). Ordinary acceleration does not count
    as a jump, a step in the velocity does.
``stall``
    Suction-point speed (FK of the checked joints) must stay above a bound
    within a window around every join that must not stop: the seed's A
    (whatever segment leads into ``A=>B``) and B (whatever leaves it), and
    inside ``A=>B``. Joins into and out of the dwells ``grip``/``release``,
    the lift and lay points and the ends of the plan may stop.
``sparc`` (gating) and ``ldlj`` (reported)
    Smoothness of each movement (a run of non-dwell segments between stops):
    SPARC, the spectral arc length of the speed profile (Balasubramanian,
    Melendez-Calderon, Roby-Brami, Burdet, 2015, "On the analysis of movement
    smoothness", J NeuroEng Rehabil 12:112), and the log dimensionless jerk
    (Hogan and Sternad, 2009, "Sensitivity of smoothness measures to movement
    duration, amplitude, and arrests", J Motor Behavior 41(6):529-534).

Measured data: positions are smoothed with a Gaussian kernel of
``GateBounds.measured_smoothing_s`` (50 ms by default) before differencing,
because three differences of a noisy encoder reading are noise. The
commanded data gate; the measured findings are in the report and the JUnit
file, and gate too only with ``check_log(..., measured="gate")``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from planner import DEFAULT_ARM, N_JOINTS, ArmModel, fk
from planner.limits import check_limits, differenced

from ..errors import ScenarioError

#: Segments where the arm stands still on purpose (a join into or out of them may stop).
DWELL_SEGMENTS = ("grip", "release")
#: ``(from, to, point)``: further joins that must not stop. The joins into and out of every
#: segment of ``NO_STOP_SEGMENTS`` are checked whatever their neighbours are called.
NO_STOP_JOINS = ()
#: Segments that must not stop inside nor at either end: the line, whose ends are the seed's
#: A and B (failure 3.1), whichever path leads into it and out of it.
NO_STOP_SEGMENTS = ("A=>B",)
_LINE_ENDS = {"A=>B": ("A", "B")}

CHECKS = ("position_limit", "velocity_limit", "acceleration_limit", "jerk_peak", "jerk_rms",
          "velocity_continuity", "stall", "sparc", "ldlj")
MEASURED_MODES = ("report", "gate", "skip")


class GateError(ScenarioError):
    """Bad input to the smoothness gate (shapes, labels, bounds, a log without the columns)."""


@dataclass(frozen=True)
class GateBounds:
    """Bounds of the smoothness gate. ``None`` fields take their default from ``arm``.

    - ``arm``: position, velocity (100 deg/s) and acceleration (500 deg/s^2)
      limits, used by :func:`planner.limits.check_limits`;
    - ``jerk_peak_deg_s3``: peak jerk per segment, default ``a_max / 0.1 s``
      (5000 deg/s^3: the full acceleration built up in 0.1 s);
    - ``jerk_rms_deg_s3``: RMS jerk per segment, default ``a_max / 0.5 s``
      (1000 deg/s^3);
    - ``join_velocity_jump_deg_s``: velocity jump across a join (2 deg/s,
      a fiftieth of the velocity limit);
    - ``stall_cup_speed_mm_s``: slowest suction-point speed allowed at a join
      that must not stop (10 mm/s, a tenth of the slot line's 100 mm/s);
      ``stall_window_s``: half-width of the window around the join (0.1 s);
    - ``sparc_min``: lowest SPARC of a movement (-3.0; smooth point-to-point
      moves score about -1.4, the default plan's via-point moves -2.7);
      ``sparc_fc_hz`` (10 Hz) and ``sparc_amp_th`` (0.05): the SPARC
      parameters of Balasubramanian et al. 2015;
    - ``ldlj_min``: lowest LDLJ of a movement, ``None`` = report only;
    - ``measured_smoothing_s``: Gaussian sigma for measured positions (0.05 s);
    - ``dwell_segments``, ``no_stop_joins``, ``no_stop_segments``: which
      segment labels may or may not stop (the joins into and out of a
      no-stop segment are no-stop joins too).
    """

    arm: ArmModel = DEFAULT_ARM
    jerk_peak_deg_s3: float | None = None
    jerk_rms_deg_s3: float | None = None
    join_velocity_jump_deg_s: float = 2.0
    stall_cup_speed_mm_s: float = 10.0
    stall_window_s: float = 0.1
    sparc_min: float = -3.0
    sparc_fc_hz: float = 10.0
    sparc_amp_th: float = 0.05
    ldlj_min: float | None = None
    measured_smoothing_s: float = 0.05
    dwell_segments: tuple = DWELL_SEGMENTS
    no_stop_joins: tuple = NO_STOP_JOINS
    no_stop_segments: tuple = NO_STOP_SEGMENTS

    def __post_init__(self):
        a_max = float(np.degrees(np.min(self.arm.a_max)))
        if self.jerk_peak_deg_s3 is None:
            object.__setattr__(self, "jerk_peak_deg_s3", a_max / 0.1)
        if self.jerk_rms_deg_s3 is None:
            object.__setattr__(self, "jerk_rms_deg_s3", a_max / 0.5)
        for name in ("jerk_peak_deg_s3", "jerk_rms_deg_s3", "join_velocity_jump_deg_s", "stall_cup_speed_mm_s",
                     "stall_window_s", "sparc_fc_hz", "sparc_amp_th", "measured_smoothing_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise GateError(f"GateBounds.{name}: expected a number >= 0, got {v!r}")
        for name in ("sparc_min", "ldlj_min"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                raise GateError(f"GateBounds.{name}: expected a finite number or None, got {v!r}")

    @classmethod
    def from_arm(cls, arm: ArmModel, **overrides) -> "GateBounds":
        """Defaults derived from ``arm``, with some bounds overridden."""
        return cls(arm=arm, **overrides)

    def replace(self, **changes) -> "GateBounds":
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """The numeric bounds (for reports); the arm by name."""
        return {"arm": self.arm.name,
                "velocity_limit_deg_s": np.degrees(self.arm.v_max).tolist(),
                "acceleration_limit_deg_s2": np.degrees(self.arm.a_max).tolist(),
                **{k: getattr(self, k) for k in (
                    "jerk_peak_deg_s3", "jerk_rms_deg_s3", "join_velocity_jump_deg_s", "stall_cup_speed_mm_s",
                    "stall_window_s", "sparc_min", "sparc_fc_hz", "sparc_amp_th", "ldlj_min",
                    "measured_smoothing_s")},
                "dwell_segments": list(self.dwell_segments),
                "no_stop_joins": [list(x) for x in self.no_stop_joins],
                "no_stop_segments": list(self.no_stop_segments)}


_UNITS = {"position_limit": "deg", "velocity_limit": "deg/s", "acceleration_limit": "deg/s^2",
          "jerk_peak": "deg/s^3", "jerk_rms": "deg/s^3", "velocity_continuity": "deg/s", "stall": "mm/s",
          "sparc": "", "ldlj": ""}
#: checks whose value must stay at or above the bound (the others at or below)
_LOWER_BOUND = {"stall", "sparc", "ldlj"}


@dataclass(frozen=True)
class Finding:
    """One check on one segment (or join, or movement) of one data source.

    ``check``: one of :data:`CHECKS`; ``segment``: the segment label, a join
    ``"left | right"`` or a movement ``"a + b + c"``; ``block``: 1-based
    block (0 when unknown); ``joint``: 1-based joint or None (cup-based
    checks); ``time``: where the value occurs (s); ``value`` and ``bound`` in
    ``unit``; ``source``: ``"plan"``, ``"commanded"`` or ``"measured"``;
    ``gating``: whether a failure fails the gate; ``detail``: extra words.
    """

    check: str
    segment: str
    block: int
    joint: int | None
    time: float | None
    value: float
    bound: float | None
    passed: bool
    source: str = "plan"
    gating: bool = True
    detail: str = ""

    @property
    def unit(self) -> str:
        return _UNITS.get(self.check, "")

    @property
    def margin(self) -> float | None:
        """How far inside (+) or outside (-) the bound the value is, in ``unit``."""
        if self.bound is None:
            return None
        return (self.value - self.bound) if self.check in _LOWER_BOUND else (self.bound - self.value)

    def message(self) -> str:
        where = f"block {self.block} {self.segment}" if self.block else self.segment
        joint = f" joint{self.joint}" if self.joint else ""
        at = f" at t={self.time:.3f} s" if self.time is not None else ""
        u = f" {self.unit}" if self.unit else ""
        if self.bound is None:
            verdict = f"{self.value:.4g}{u} (reported, no bound)"
        else:
            rel = ">=" if self.check in _LOWER_BOUND else "<="
            if self.passed:
                verdict = f"{self.value:.4g}{u} {rel} {self.bound:.4g}{u}"
            else:
                verdict = (f"{self.value:.4g}{u} breaks {rel} {self.bound:.4g}{u} "
                           f"by {abs(self.margin):.4g}{u}")
        extra = f"; {self.detail}" if self.detail else ""
        return f"{self.check} [{self.source}] {where}{joint}{at}: {verdict}{extra}"

    def to_dict(self) -> dict:
        return {"check": self.check, "segment": self.segment, "block": self.block, "joint": self.joint,
                "time": self.time, "value": self.value, "bound": self.bound, "unit": self.unit,
                "passed": self.passed, "source": self.source, "gating": self.gating, "detail": self.detail}


@dataclass
class GateReport:
    """Every finding of one gate run; ``passed`` when no gating finding failed."""

    findings: list
    bounds: GateBounds
    name: str = "smoothness"
    notes: list = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(f.passed for f in self.findings if f.gating)

    @property
    def failures(self) -> list:
        """The failed gating findings."""
        return [f for f in self.findings if f.gating and not f.passed]

    @property
    def warnings(self) -> list:
        """The failed findings that do not gate (measured data by default)."""
        return [f for f in self.findings if not f.gating and not f.passed]

    def select(self, check: str | None = None, source: str | None = None, passed: bool | None = None) -> list:
        return [f for f in self.findings if (check is None or f.check == check)
                and (source is None or f.source == source) and (passed is None or f.passed == passed)]

    def to_dict(self) -> dict:
        return {"name": self.name, "passed": self.passed, "bounds": self.bounds.to_dict(),
                "notes": list(self.notes), "findings": [f.to_dict() for f in self.findings]}

    def text(self, verbose: bool = False) -> str:
        """Readable report: verdict, one line per failure, a per-check summary (all findings if ``verbose``)."""
        fails, warns = self.failures, self.warnings
        head = (f"{self.name}: PASSED ({len(self.findings)} checks)" if self.passed else
                f"{self.name}: FAILED ({len(fails)} of {len(self.findings)} checks failed)")
        lines = [head]
        lines += [f"note: {n}" for n in self.notes]
        if fails:
            lines.append("")
            lines.append("failures:")
            lines += [f"  FAIL {f.message()}" for f in fails]
        if warns:
            lines.append("")
            lines.append("measured data (reported, not gating):")
            lines += [f"  WARN {f.message()}" for f in warns]
        lines.append("")
        lines.append(f"{'check':<22}{'source':<11}{'n':>4}{'failed':>8}  worst")
        groups: dict = {}
        for f in self.findings:
            groups.setdefault((f.check, f.source), []).append(f)
        for (check, source), fs in groups.items():
            nf = sum(not f.passed for f in fs)
            bounded = [f for f in fs if f.margin is not None]
            if bounded:
                w = min(bounded, key=lambda f: f.margin)
            else:
                w = min(fs, key=lambda f: f.value)
            where = f"block {w.block} {w.segment}" if w.block else w.segment
            bound = f" (bound {w.bound:.4g})" if w.bound is not None else ""
            lines.append(f"{check:<22}{source:<11}{len(fs):>4}{nf:>8}  {w.value:.4g} {w.unit}{bound} "
                         f"at {where}")
        if verbose:
            lines.append("")
            lines += [("  ok   " if f.passed else "  FAIL ") + f.message() for f in self.findings]
        return "\n".join(lines)

    def to_junit(self, path) -> Path:
        """Write JUnit XML: one testsuite per source, one testcase per check x segment.

        A failed gating finding is a ``<failure>``; a failed non-gating one
        (measured data by default) a ``<skipped>`` with the message, so CI
        shows it without failing the build.
        """
        import xml.etree.ElementTree as ET

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        cases: dict = {}
        for f in self.findings:
            key = (f.source, f.check, f.block, f.segment)
            cases.setdefault(key, []).append(f)
        root = ET.Element("testsuites", name=self.name)
        suites: dict = {}
        totals = {"tests": 0, "failures": 0, "skipped": 0}
        for (source, check, block, segment), fs in cases.items():
            suite = suites.get(source)
            if suite is None:
                suite = suites[source] = ET.SubElement(root, "testsuite", name=f"{self.name}.{source}")
                suite.attrib.update(tests="0", failures="0", errors="0", skipped="0")
            name = f"block {block}: {segment}" if block else segment
            case = ET.SubElement(suite, "testcase", classname=f"{self.name}.{source}.{check}", name=name,
                                 time="0")
            bad = [f for f in fs if not f.passed]
            suite.set("tests", str(int(suite.get("tests")) + 1))
            totals["tests"] += 1
            if bad and any(f.gating for f in bad):
                el = ET.SubElement(case, "failure", type=check, message=bad[0].message())
                el.text = "\n".join(f.message() for f in bad)
                suite.set("failures", str(int(suite.get("failures")) + 1))
                totals["failures"] += 1
            elif bad:
                ET.SubElement(case, "skipped", message="not gating: " + "; ".join(f.message() for f in bad))
                suite.set("skipped", str(int(suite.get("skipped")) + 1))
                totals["skipped"] += 1
            else:
                out = ET.SubElement(case, "system-out")
                out.text = "\n".join(f.message() for f in fs)
        root.attrib.update({k: str(v) for k, v in totals.items()}, errors="0")
        ET.indent(root)
        ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
        return path


# ---------------------------------------------------------------------------
# measures


def sparc(speed, fs: float, *, padlevel: int = 4, fc: float = 10.0, amp_th: float = 0.05) -> float:
    """Spectral arc length of a speed profile ``(K,)`` sampled at ``fs`` Hz.

    Balasubramanian, Melendez-Calderon, Roby-Brami and Burdet (2015), "On the
    analysis of movement smoothness", J NeuroEng Rehabil 12:112: the arc
    length of the normalised Fourier magnitude spectrum up to the adaptive
    cut-off (the last frequency below ``fc`` where the magnitude is above
    ``amp_th``). Dimensionless and negative; closer to 0 is smoother (about
    -1.4 for a minimum-jerk point-to-point move).
    """
    v = np.asarray(speed, dtype=float)
    if v.ndim != 1 or v.size < 4:
        raise GateError(f"sparc(speed): expected a 1-D profile of at least 4 samples, got shape {v.shape}")
    nfft = int(2 ** (math.ceil(math.log2(v.size)) + padlevel))
    f = np.arange(nfft) / nfft * fs
    mag = np.abs(np.fft.fft(v, nfft))
    if mag.max() <= 0:
        return 0.0
    mag = mag / mag.max()
    sel = f <= fc
    f, mag = f[sel], mag[sel]
    above = np.flatnonzero(mag >= amp_th)
    f, mag = f[above[0]:above[-1] + 1], mag[above[0]:above[-1] + 1]
    if f.size < 2:
        return 0.0
    return float(-np.sum(np.sqrt((np.diff(f) / (f[-1] - f[0])) ** 2 + np.diff(mag) ** 2)))


def ldlj(pos, dt: float) -> float:
    """Log dimensionless jerk of a path ``(K, 3)`` (or ``(K,)``) sampled every ``dt`` seconds.

    Hogan and Sternad (2009), "Sensitivity of smoothness measures to
    movement duration, amplitude, and arrests", J Motor Behavior 41(6), in the
    velocity-normalised form of Balasubramanian et al. (2015):
    ``-ln(T^3 / v_peak^2 * integral |jerk|^2 dt)``. Closer to 0 is smoother.
    """
    x = np.asarray(pos, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    v = np.gradient(x, dt, axis=0)
    j = np.gradient(np.gradient(v, dt, axis=0), dt, axis=0)
    vpeak = float(np.linalg.norm(v, axis=1).max())
    T = (x.shape[0] - 1) * dt
    integral = float(np.sum(np.sum(j ** 2, axis=1)) * dt)
    if vpeak <= 0 or T <= 0 or integral <= 0:
        return 0.0
    return float(-math.log(T ** 3 / vpeak ** 2 * integral))


def smooth(q, dt: float, sigma_s: float) -> np.ndarray:
    """Gaussian smoothing of the columns of ``q`` ``(K, n)``, sigma ``sigma_s`` seconds.

    Each end is padded by odd reflection about its end sample
    (``2 q[0] - q[r..1]``), which continues both the value and the slope: a
    log that starts at rest or is cut mid-motion gets no kink at its ends, and
    so no spurious acceleration there.
    """
    q = np.asarray(q, dtype=float)
    s = sigma_s / dt
    if s < 0.5:
        return q.copy()
    r = int(math.ceil(3 * s))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / s) ** 2)
    k /= k.sum()
    if q.shape[0] <= r:
        r = q.shape[0] - 1
        k = k[k.size // 2 - r:k.size // 2 + r + 1]
        k /= k.sum()
    before = 2 * q[0] - q[r:0:-1]
    after = 2 * q[-1] - q[-2:-r - 2:-1]
    padded = np.vstack([before, q, after])
    return np.column_stack([np.convolve(padded[:, i], k, mode="valid") for i in range(q.shape[1])])


# ---------------------------------------------------------------------------
# the gate


def _runs(labels, block):
    """Contiguous runs of (block, label): list of ``(label, block, i0, i1)`` (inclusive)."""
    k = len(labels)
    change = np.ones(k, bool)
    change[1:] = (labels[1:] != labels[:-1]) | (block[1:] != block[:-1])
    starts = np.flatnonzero(change)
    ends = np.append(starts[1:] - 1, k - 1)
    return [(str(labels[i]), int(block[i]), int(i), int(e)) for i, e in zip(starts, ends)]


def check_samples(t, q, segment_labels, dt: float | None = None, arm: ArmModel = DEFAULT_ARM, *,
                  bounds: GateBounds | None = None, block=None, source: str = "plan",
                  gating: bool = True, cup=None) -> GateReport:
    """Run every check on joint positions ``q`` ``(K, 6)`` (rad) at times ``t`` ``(K,)`` (s).

    ``segment_labels``: ``(K,)`` segment name per sample; ``block``: ``(K,)``
    block numbers (1-based; default all 1); ``dt``: the control period (s;
    default the median step of ``t``); ``arm``: used when ``bounds`` is not
    given; ``cup``: ``(K, 3)`` suction-point positions (m; default FK of
    ``q``); ``source`` and ``gating`` label the findings.
    """
    bounds = bounds if bounds is not None else GateBounds(arm=arm)
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if t.ndim != 1 or t.size < 4:
        raise GateError(f"check_samples(t): expected (K,) times with K >= 4, got shape {t.shape}")
    if q.shape != (t.size, N_JOINTS):
        raise GateError(f"check_samples(q): expected shape ({t.size}, {N_JOINTS}), got {q.shape}")
    if not np.all(np.isfinite(q)) or not np.all(np.isfinite(t)):
        i = int(np.argmax(~np.isfinite(q).all(1) | ~np.isfinite(t)))
        raise GateError(f"check_samples: non-finite value at sample {i} (t={t[i]})")
    labels = np.asarray(segment_labels, dtype=object)
    if labels.shape != t.shape:
        raise GateError(f"check_samples(segment_labels): expected {t.size} labels, got shape {labels.shape}")
    labels = np.array(["" if x is None or (isinstance(x, float) and math.isnan(x)) else str(x)
                       for x in labels], dtype=object)
    blk = np.ones(t.size, int) if block is None else np.asarray(block).astype(int)
    if blk.shape != t.shape:
        raise GateError(f"check_samples(block): expected {t.size} values, got shape {blk.shape}")
    dt = float(np.median(np.diff(t))) if dt is None else float(dt)
    if not dt > 0:
        raise GateError(f"check_samples(dt): control period must be > 0 s, got {dt}")
    cup = fk(q, bounds.arm)[:, :3, 3] if cup is None else np.asarray(cup, dtype=float)
    runs = _runs(labels, blk)
    F = []

    def add(**kw):
        F.append(Finding(source=source, gating=gating, **kw))

    # limits, by the lab's checker
    names = sorted(set(labels.tolist()))
    index = np.array([names.index(x) for x in labels])
    viol = check_limits(t, q, dt, bounds.arm, names, index, blk)
    v, a = differenced(q, dt)
    kind_of = {"position": "position_limit", "velocity": "velocity_limit", "acceleration": "acceleration_limit"}
    by_run: dict = {}
    for vi in viol:
        k = int(np.argmin(np.abs(t - vi.time)))
        r = next(i for i, (_, _, i0, i1) in enumerate(runs) if i0 <= k <= i1)
        by_run.setdefault((r, kind_of[vi.kind]), []).append(vi)
    qmin, qmax = np.degrees(bounds.arm.q_min), np.degrees(bounds.arm.q_max)
    vmax, amax = np.degrees(bounds.arm.v_max), np.degrees(bounds.arm.a_max)
    # jerk from the samples alone (no "at rest before sample 0": a log may start in motion, and a plan
    # that starts moving is caught by the acceleration check); the first three samples have none
    jerk = np.zeros_like(q)
    jerk[3:] = (q[3:] - 3 * q[2:-1] + 3 * q[1:-2] - q[:-3]) / dt ** 3
    qd_deg, vd, ad, jd = np.degrees(q), np.degrees(np.abs(v)), np.degrees(np.abs(a)), np.degrees(np.abs(jerk))
    for r, (lab, b, i0, i1) in enumerate(runs):
        sl = slice(i0, i1 + 1)
        for check in ("position_limit", "velocity_limit", "acceleration_limit"):
            found = by_run.get((r, check))
            if found:
                for vi in found:
                    add(check=check, segment=lab, block=b, joint=vi.joint + 1, time=vi.time,
                        value=float(np.degrees(abs(vi.value))), bound=float(np.degrees(abs(vi.limit))),
                        passed=False, detail=f"{vi.samples} samples over limit, {vi.start:.3f}-{vi.end:.3f} s")
                continue
            if check == "position_limit":
                margin = np.minimum(qmax - qd_deg[sl], qd_deg[sl] - qmin)
                k, j = np.unravel_index(np.argmin(margin), margin.shape)
                val = qd_deg[i0 + k, j]
                add(check=check, segment=lab, block=b, joint=int(j) + 1, time=float(t[i0 + k]),
                    value=float(abs(val)), bound=float(abs(qmax[j] if val > 0 else qmin[j])), passed=True)
            else:
                arr, lim = (vd, vmax) if check == "velocity_limit" else (ad, amax)
                ratio = arr[sl] / lim
                k, j = np.unravel_index(np.argmax(ratio), ratio.shape)
                add(check=check, segment=lab, block=b, joint=int(j) + 1, time=float(t[i0 + k]),
                    value=float(arr[i0 + k, j]), bound=float(lim[j]), passed=True)
        # jerk
        js = jd[sl]
        k, j = np.unravel_index(np.argmax(js), js.shape)
        peak = float(js[k, j])
        add(check="jerk_peak", segment=lab, block=b, joint=int(j) + 1, time=float(t[i0 + k]), value=peak,
            bound=bounds.jerk_peak_deg_s3, passed=peak <= bounds.jerk_peak_deg_s3)
        rms = np.sqrt(np.mean(js ** 2, axis=0))
        j = int(np.argmax(rms))
        add(check="jerk_rms", segment=lab, block=b, joint=j + 1, time=None, value=float(rms[j]),
            bound=bounds.jerk_rms_deg_s3, passed=float(rms[j]) <= bounds.jerk_rms_deg_s3)

    # velocity continuity at the joins: extrapolate each side's differenced velocity to the join
    u = np.degrees(np.diff(q, axis=0) / dt)  # u[m-1] is the velocity over samples (m-1, m)
    K = t.size
    for (la, ba, _, _), (lb, bb, k, _) in zip(runs[:-1], runs[1:]):
        if k < 2 or k + 2 > K - 1:
            continue
        left = 1.5 * u[k - 1] - 0.5 * u[k - 2]
        right = 1.5 * u[k] - 0.5 * u[k + 1]
        jump = np.abs(right - left)
        j = int(np.argmax(jump))
        add(check="velocity_continuity", segment=f"{la} | {lb}", block=bb, joint=j + 1, time=float(t[k]),
            value=float(jump[j]), bound=bounds.join_velocity_jump_deg_s,
            passed=float(jump[j]) <= bounds.join_velocity_jump_deg_s,
            detail=f"joint{j + 1} velocity {left[j]:+.2f} deg/s before, {right[j]:+.2f} deg/s after")

    # stalls: suction-point speed near the joins that must not stop
    cup_speed = np.linalg.norm(np.gradient(cup, dt, axis=0), axis=1) * 1000.0
    joint_speed = np.degrees(np.abs(np.gradient(q, dt, axis=0))).max(axis=1)
    w = bounds.stall_window_s
    no_stop = {(x[0], x[1]): x[2] for x in bounds.no_stop_joins}

    def stall(name, block_no, m, point):
        idx = np.flatnonzero(m)
        if idx.size == 0:
            return
        i = idx[np.argmin(cup_speed[idx])]
        val = float(cup_speed[i])
        add(check="stall", segment=name, block=block_no, joint=None, time=float(t[i]), value=val,
            bound=bounds.stall_cup_speed_mm_s, passed=val >= bounds.stall_cup_speed_mm_s,
            detail=f"{point}; fastest joint {joint_speed[i]:.2f} deg/s there")

    def join_point(la, lb):
        if (la, lb) in no_stop:
            return no_stop[(la, lb)]
        if lb in bounds.no_stop_segments:
            return _LINE_ENDS.get(lb, (f"the start of {lb}",))[0]
        if la in bounds.no_stop_segments:
            return _LINE_ENDS.get(la, (None, f"the end of {la}"))[-1]
        return None

    for (la, ba, _, _), (lb, bb, k, _) in zip(runs[:-1], runs[1:]):
        point = join_point(la, lb)
        if point is None or ba != bb:
            continue
        stall(f"{la} | {lb}", bb, np.abs(t - t[k]) <= w + 1e-9, f"the arm must not stop at {point}")
    for lab, b, i0, i1 in runs:
        if lab in bounds.no_stop_segments and t[i1] - t[i0] > 2 * w:
            m = np.zeros(K, bool)
            m[i0:i1 + 1] = (t[i0:i1 + 1] > t[i0] + w) & (t[i0:i1 + 1] < t[i1] - w)
            stall(lab, b, m, f"the arm must not stop inside {lab}")

    # smoothness of each movement: non-dwell runs chained until a dwell or a stop
    movements, cur = [], []
    for r, (lab, b, i0, i1) in enumerate(runs):
        if lab in bounds.dwell_segments:
            if cur:
                movements.append(cur)
            cur = []
            continue
        if cur:
            k = i0
            near = np.abs(t - t[k]) <= w + 1e-9
            if cup_speed[near].min() < bounds.stall_cup_speed_mm_s:
                movements.append(cur)
                cur = []
        cur.append(r)
    if cur:
        movements.append(cur)
    fs = 1.0 / dt
    for mv in movements:
        i0, i1 = runs[mv[0]][2], runs[mv[-1]][3]
        sp = cup_speed[i0:i1 + 1]
        if i1 - i0 < 10 or sp.max() < 2 * bounds.stall_cup_speed_mm_s:
            continue
        name = " + ".join(runs[r][0] for r in mv)
        b = runs[mv[0]][1]
        s_val = sparc(sp, fs, fc=bounds.sparc_fc_hz, amp_th=bounds.sparc_amp_th)
        add(check="sparc", segment=name, block=b, joint=None, time=float(t[i0]), value=s_val,
            bound=bounds.sparc_min, passed=s_val >= bounds.sparc_min,
            detail=f"cup speed over {t[i1] - t[i0]:.2f} s, peak {sp.max():.0f} mm/s")
        l_val = ldlj(cup[i0:i1 + 1], dt)
        add(check="ldlj", segment=name, block=b, joint=None, time=float(t[i0]), value=l_val,
            bound=bounds.ldlj_min, passed=bounds.ldlj_min is None or l_val >= bounds.ldlj_min)
    return GateReport(findings=F, bounds=bounds)


def check_plan(plan, bounds: GateBounds | None = None, control_period: float = 0.01) -> GateReport:
    """Check a :class:`planner.Plan` (sampled at ``control_period``) or :class:`planner.Samples`."""
    from planner import Plan, Samples

    if isinstance(plan, Plan):
        s = plan.sample(control_period)
        arm = plan.arm
    elif isinstance(plan, Samples):
        s, arm = plan, DEFAULT_ARM
    else:
        raise GateError(f"check_plan(plan): expected a Plan or Samples, got {type(plan).__name__}")
    bounds = bounds if bounds is not None else GateBounds(arm=arm)
    rep = check_samples(s.t, s.q, s.labels, s.control_period, bounds=bounds, block=s.block, source="plan")
    rep.name = "smoothness"
    return rep


def check_log(log, bounds: GateBounds | None = None, *, measured: str = "report") -> GateReport:
    """Check a run log: commanded ``q_cmd`` (gating) and measured ``q`` (smoothed first).

    ``measured``: ``"report"`` (default: measured findings are in the
    report and the JUnit file but do not fail the gate), ``"gate"`` (they
    do), ``"skip"`` (not checked). A log without ``q_cmd`` columns is
    checked on ``q`` alone, and then ``q`` gates.
    """
    if measured not in MEASURED_MODES:
        raise GateError(f"check_log(measured): expected one of {list(MEASURED_MODES)}, got {measured!r}")
    bounds = bounds if bounds is not None else GateBounds()
    df = log.df
    name = str(getattr(log, "path", "log"))
    t = log.t
    if t.size < 4:
        raise GateError(f"{name}: a log needs at least 4 rows to be checked, got {t.size}")
    if "segment" in df.columns:
        labels = df["segment"].astype(object).where(df["segment"].notna(), "").to_numpy(object)
    else:
        labels = np.full(t.size, "", dtype=object)
    if "block" in df.columns:
        b = df["block"].to_numpy(float)
        block = np.where(np.isfinite(b), b, 0).astype(int)
    else:
        block = np.zeros(t.size, int)
    dt = float(np.median(np.diff(t)))
    jitter = float(np.max(np.abs(np.diff(t) - dt)))
    notes = []
    if jitter > 0.1 * dt:
        notes.append(f"time steps vary by up to {jitter * 1000:.1f} ms around {dt * 1000:.1f} ms; "
                     "the differenced checks assume a fixed period")
    findings = []
    has_cmd = log.has(*[f"q_cmd_{j}" for j in range(1, N_JOINTS + 1)])
    if has_cmd:
        q_cmd = log.joints("q_cmd")
        bad = ~np.isfinite(q_cmd).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise GateError(f"{name}: row {i} (line {i + 2}): q_cmd holds an empty or non-finite value")
        findings += check_samples(t, q_cmd, labels, dt, bounds=bounds, block=block, source="commanded").findings
    else:
        notes.append("no q_cmd columns: the measured q gates")
    if measured != "skip" or not has_cmd:
        qs = smooth(log.joints("q"), dt, bounds.measured_smoothing_s)
        gating = measured == "gate" or not has_cmd
        findings += check_samples(t, qs, labels, dt, bounds=bounds, block=block, source="measured",
                                  gating=gating).findings
        notes.append(f"measured q smoothed with a {bounds.measured_smoothing_s * 1000:.0f} ms Gaussian before "
                     f"differencing; measured findings {'gate' if gating else 'are reported only'}")
    return GateReport(findings=findings, bounds=bounds, name="smoothness", notes=notes)
