"""Helpers shared by the tests (and the calibration benchmark); no test file imports another.

- :func:`rig` runs the real ``rig`` command in a subprocess; :func:`emulated` serves ``rig emulate ARGS`` in one;
  :func:`rig_main` runs it in this process, and :func:`assert_one_line` checks its one ``rig:`` error line;
  :func:`scenario` writes a scenario file that extends ``seed_fixed`` (:data:`SEED`).
- :func:`log_trace`: a run's log as the commands and feedback ``compare_traces`` checks.
- :func:`recorded_states`: the twin's joint states on a fast move, for the servo formula's tests.
- :func:`random_q` and :func:`wrap`: joint vectors for the kinematics tests.
- Hardware-style logs made on the twin, for the replay and calibration tests:
:func:`foreign_csv` records a task on the twin with a given profile and
writes what a real arm's logger might: degrees, its own column names,
millisecond stamps with jitter, a vacuum flag and a phase label.
:func:`acceptance_truth` is issue 6's "foreign" arm.
"""
from __future__ import annotations

import contextlib
import pathlib
import shutil
import signal
import subprocess
import sys

import numpy as np
import pandas as pd

from planner import DEFAULT_ARM, build_plan, default_task, run_plan
from planner.conformance import Trace
from scenarios.logs.importer import ColumnMap, import_log
from scenarios.logs.format import write_log_frame
from twin import TwinRobot, load_profile
from twin.bullet import p as pybullet

#: The repository's root folder and the tests' data files.
ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = pathlib.Path(__file__).resolve().parent / "data"


def rig(*args, cwd=None, timeout=600):
    """Run ``rig ARGS`` as a user would, in a subprocess; the :class:`subprocess.CompletedProcess`."""
    exe = shutil.which("rig")
    cmd = [exe] if exe else [sys.executable, "-m", "scenarios.cli.main"]
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True, cwd=cwd, timeout=timeout)


#: The first line of a scenario file that changes the seed task.
SEED = 'extends = "seed_fixed"\n'


def scenario(tmp_path, body: str, name="s.toml") -> pathlib.Path:
    """``tmp_path/name``: a scenario file of :data:`SEED` and ``body``."""
    p = tmp_path / name
    p.write_text(SEED + body, encoding="utf-8")
    return p


def rig_main(capsys, *args):
    """``(exit code, stdout, stderr)`` of ``rig ARGS`` run in this process."""
    from scenarios.cli.main import main

    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line(err: str, *words) -> str:
    """The one ``rig:`` line of ``err`` (no traceback), which holds every one of ``words``."""
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("rig:")]
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


@contextlib.contextmanager
def emulated(*args):
    """``rig emulate ARGS`` in a subprocess; yields the pty path it serves, and stops it afterwards."""
    exe = shutil.which("rig")
    cmd = [exe] if exe else [sys.executable, "-m", "scenarios.cli.main"]
    proc = subprocess.Popen([*cmd, "emulate", *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        line = proc.stdout.readline()
        assert " on /dev/" in line, line + proc.stderr.read()
        yield line.split(" on ")[1].split()[0]
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.stdout.close()
            proc.stderr.close()


def log_trace(log) -> Trace:
    """A run's log as the commands and feedback :func:`planner.conformance.compare_traces` checks (with the
    serial link's ``ack_seq`` where the log has it)."""
    df = log.df
    return Trace(q_cmd=log.joints("q_cmd"), segment=df["segment"].to_numpy(), suction_cmd=df["suction_cmd"] == 1,
                 q=log.joints("q"), time=df["fb_time"].to_numpy(float), suction=df["suction"] == 1,
                 ack=df["ack_seq"].to_numpy(float) if "ack_seq" in df else None)


def random_q(rng, n, arm=DEFAULT_ARM):
    """Uniform joint vectors inside the limits, ``(n, 6)``."""
    return rng.uniform(arm.q_min, arm.q_max, size=(n, 6))


def wrap(x):
    """Angles wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - x, 2 * np.pi)


class StandInSDK:
    """What the seed's vendor Robot looked like: ``syncFeedback()``, ``move(start, end)`` and
    ``setSuction(on)``, in degrees. It is ideal: the joints are where the last move sent them.

    ``velocity=True``: ``syncFeedback()`` returns ``{"q", "qd"}`` with the speed of the last move over
    one 10 ms tick, as an SDK whose feedback carries it does (unpaced wall-clock differences mean
    nothing); else the six angles alone. ``move`` raises ``IOError`` once ``fail_at`` moves were made,
    or while ``broken`` is set; ``calls`` holds every move, ``pump_switches`` every ``setSuction``,
    ``stops`` counts ``stop()`` calls.
    """

    TICK = 0.01

    def __init__(self, fail_at=None, velocity=False):
        self.q = [0.0] * 6
        self.qd = [0.0] * 6
        self.calls = []
        self.pump_switches = []
        self.fail_at = fail_at
        self.velocity = velocity
        self.broken = False
        self.stops = 0

    @property
    def stopped(self) -> bool:
        return self.stops > 0

    @property
    def pump(self) -> bool:
        return bool(self.pump_switches and self.pump_switches[-1])

    def syncFeedback(self):
        return {"q": list(self.q), "qd": list(self.qd)} if self.velocity else list(self.q)

    def move(self, q_from, q_to):
        if self.broken or (self.fail_at is not None and len(self.calls) >= self.fail_at):
            raise IOError("servo bus timeout on id 3")
        self.calls.append((list(q_from), list(q_to)))
        self.qd = [(float(b) - float(a)) / self.TICK for a, b in zip(q_from, q_to)]
        self.q = [float(x) for x in q_to]

    def setSuction(self, on):
        self.pump_switches.append(bool(on))

    def stop(self):
        self.stops += 1


#: The SDK objects :func:`make_sdk` built, newest last (``rig run --sdk helpers:make_sdk`` tests read them).
MADE_SDKS = []


def make_sdk():
    """The factory ``rig run --backend vendor --sdk helpers:make_sdk`` calls: a :class:`StandInSDK` with
    velocity feedback."""
    sdk = StandInSDK(velocity=True)
    MADE_SDKS.append(sdk)
    return sdk


def broken_sdk():
    """A factory that fails as one does with no arm plugged in."""
    raise ConnectionError("no arm on /dev/ttyACM0")


def recorded_states(seconds=0.6, accuracy="full"):
    """Joint states of the nominal twin on a fast move (speeds, errors and saturation all occur), as the servo
    reads them, and the commands: the input on which the servo's fast paths are compared with its formula."""
    states, cmds = [], []
    q1 = np.radians([20, 30, 40, -20, 30, 10])
    with TwinRobot("nominal", accuracy=accuracy) as tw:
        q = np.zeros(6)
        for _ in range(int(seconds / tw.control_period)):
            q = q + np.clip(q1 - q, -0.017, 0.017)
            tw.send_setpoint(q, False)
            tw.wait_tick()
            states.append(pybullet.getJointStates(tw.arm_id, range(6), physicsClientId=tw.cid))  # the servo's input
            cmds.append(q.copy())
    return states, cmds


def kinematic_log(path, plan):
    """Run ``plan`` on the ideal kinematic robot, log it to ``path`` (CSV only) and read the log back."""
    from planner import KinematicRobot
    from scenarios.logs.format import LogWriter, read_log

    with KinematicRobot() as robot, LogWriter(path, parquet=False) as w:
        run_plan(plan, robot, w)
    return read_log(path)


ONE_BLOCK = default_task().replace(picks=(default_task().picks[0],))  # 18.5 s: enough to see every phase
MAP = ColumnMap(time="stamp_ms", time_unit="ms", units="deg", joints=[f"enc{j}" for j in range(1, 7)],
                commanded=[f"goal{j}" for j in range(1, 7)], suction="vac", state="phase")


def sixty_second_task():
    """Both blocks, every move 1.75x slower but the fast first move from q0: a 60 s log (60.25 s)."""
    t = default_task()
    return t.replace(durations={k: v if k == "to_start" else 1.75 * v for k, v in t.durations.items()})


def acceptance_truth(noise_q_deg: float = 0.0):
    """Weaker joints 2 and 3, stiffness off by 30 % both ways, a 5 mm cup offset, 20 ms (2 ticks) latency.

    The limits (3.3 and 1.45 N m) are reached (joints 2 and 3 saturate for
    about 5 s of the one-block log) and lie above what holding the arm up
    needs (about 3.1 and 1.3 N m), so the arm saturates without falling. ``noise_q_deg`` adds encoder noise to the
    measured joints. Returns ``(profile, truth)`` with the values a
    calibration should find.
    """
    nom = load_profile("nominal")
    kp, tau = list(nom.servo.kp), list(nom.servo.tau_max)
    kp[1] *= 0.7
    kp[2] *= 1.3
    tau[1], tau[2] = 3.3, 1.45
    profile = nom.with_overrides({"servo": {"kp": kp, "tau_max": tau}, "suction": {"offset_mm": [0.0, 0.0, 5.0]},
                                  "feedback": {"latency_ticks": 2, "noise_q_deg": noise_q_deg, "seed": 7}})
    truth = {"kp2": kp[1], "kp3": kp[2], "tau_max2": tau[1], "tau_max3": tau[2], "offset_z": 5.0, "latency": 0.020}
    return profile, truth


def servo_truth(profile, joints=(2, 3)) -> dict:
    """What a calibration from the nominal start should find for ``profile``'s servos: ``{"kp2": ..., "kd2": ...,
    "tau_max2": ..., ...}`` for ``joints`` (1-based), in the nominal profile's terms.

    Nominal leaves ``tau_ref`` unset (it follows ``tau_max``), so its ``kp`` and ``kd`` are the servo's stiffness
    and damping. A profile with its own ``tau_ref`` (``weak``: the nominal electronics driving weaker motors)
    has the stiffness ``kp supply tau_max / tau_ref``: that is the ``kp`` a fit from nominal finds, and likewise
    for ``kd``; the stall torque is ``supply tau_max``.
    """
    sv = profile.servo
    ref = sv.tau_ref if sv.tau_ref is not None else sv.tau_max
    supply = sv.supply if isinstance(sv.supply, (list, tuple)) else [sv.supply] * len(sv.tau_max)
    out = {}
    for j in joints:
        k = j - 1
        stall = supply[k] * sv.tau_max[k]
        out[f"kp{j}"] = sv.kp[k] * stall / ref[k]
        out[f"kd{j}"] = sv.kd[k] * stall / ref[k]
        out[f"tau_max{j}"] = stall
    return out


def foreign_csv(path, profile, task=ONE_BLOCK, seed=3, commands=True, scene=None):
    """Record ``task`` on the twin with ``profile`` (and ``scene``, the lab layout by default); write it as a
    foreign logger would (see the module)."""
    rows, labels = [], []
    with TwinRobot(profile, scene=scene) as tw:
        run_plan(build_plan(task), tw, lambda tk: (rows.append((tk.t, *tk.q_cmd, *tk.feedback.q, tk.suction_cmd)),
                                                   labels.append(tk.segment)))
    a = np.array(rows)
    rng = np.random.default_rng(seed)
    df = pd.DataFrame({"stamp_ms": (a[:, 0] + rng.uniform(-0.0008, 0.0008, len(a))) * 1000.0})
    for j in range(6):
        df[f"enc{j + 1}"] = np.degrees(a[:, 7 + j])
    if commands:
        for j in range(6):
            df[f"goal{j + 1}"] = np.degrees(a[:, 1 + j])
    df["vac"] = a[:, 13].astype(int)
    df["phase"] = labels
    df.to_csv(path, index=False)
    return path


def transform_matrix(translation, quaternion) -> np.ndarray:
    """The 4x4 transform of a translation and a unit quaternion ``(x, y, z, w)`` (as ROS and Rerun give them)."""
    x, y, z, w = quaternion
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = translation
    return T


def short_kinematic_log(folder, every: int = 10):
    """:data:`ONE_BLOCK` on the kinematic robot, every ``every``-th tick kept (each segment and suction edge
    is still there), with a block moving along a line (``block1_x/y/z``), written as the project's log."""
    from planner import KinematicRobot
    from scenarios.logs.format import LogWriter, read_log

    with LogWriter(folder / "full.csv", {"scenario": {"name": "one block"}}, parquet=False) as w, \
            KinematicRobot() as robot:
        run_plan(build_plan(ONE_BLOCK), robot, w)
    df = read_log(folder / "full.csv").df.iloc[::every].reset_index(drop=True)
    df["block1_x"] = np.linspace(0.2, 0.25, len(df))
    df["block1_y"] = np.linspace(-0.1, 0.1, len(df))
    df["block1_z"] = 0.025
    return write_log_frame(df, folder / "log.csv", {"scenario": {"name": "one block"}}, parquet=False)


def imported(folder, profile, seconds=None, **kw):
    """:func:`foreign_csv` in ``folder``, imported with :data:`MAP` and written as the project's log; only its
    first ``seconds`` when given (a short log keeps a calibration test short)."""
    mapping = MAP if kw.get("commands", True) else ColumnMap(**{**MAP.__dict__, "commanded": None})
    df, _ = import_log(foreign_csv(folder / "arm.csv", profile, **kw), mapping)
    if seconds is not None:
        df = df[df["t"] <= df["t"].iloc[0] + seconds].reset_index(drop=True)
    return write_log_frame(df, folder / "imported" / "log.csv", parquet=False)
