"""The servo in the engine (twin/servo_plugin.cpp): the reference formula bit for bit, the Python servo's run bit for
bit, and the Python servo wherever the plugin cannot run, saying why."""
import os
import shutil
import stat

import numpy as np
import pybullet as p
import pytest

from planner.task import build_plan, default_task
from twin import ConfigError, TwinFault, TwinRobot, load_profile
from twin import native
from twin.servo import servo_reference

from helpers import recorded_states

#: A profile with every term of the formula the plugin computes: the pd_clip model, deadbands, and torques
#: that clip.
PD_CLIP = {"servo": {"model": "pd_clip", "deadband_deg": [0, 0.3, 0, 0.5, 0, 0], "tau_max": [25, 3.0, 1.0, 3, 3, 1.5]}}
#: The motor model with deadbands, a lower supply on some joints and its own electronics.
MOTOR = {"servo": {"deadband_deg": [0, 0.3, 0, 0.5, 0, 0], "supply": [1, 0.8, 0.6, 1, 1, 0.9],
                   "tau_max": [25, 3.0, 1.0, 3, 3, 1.5], "tau_ref": [25, 40, 20, 3, 3, 1.5]}}


#: The plugin is built with the machine's C++ compiler; without one the twin runs the Python servo (tested below)
#: and the tests that need the plugin itself do not apply.
needs_compiler = pytest.mark.skipif(shutil.which(os.environ.get("CXX") or "c++") is None,
                                    reason="no C++ compiler to build the servo plugin with")


@pytest.fixture(scope="module")
def samples():
    return build_plan(default_task()).sample(0.01)


def trace(profile, samples, ticks, **kw):
    """Every tick's feedback (q, qd, the probes), the metrics, the events and the engine of a run of the task."""
    rows = []
    with TwinRobot(profile, **kw) as tw:
        for k in range(ticks):
            fb = tw.read_feedback()
            rows.append((fb.q.tolist(), fb.qd.tolist(), sorted(fb.extra.items())))
            tw.send_setpoint(samples.q[k], bool(samples.suction[k]))
            tw.wait_tick()
        return rows, tw.metrics(), tw.events, tw.metadata()["servo_engine"]


@needs_compiler
@pytest.mark.parametrize("name, overrides, ticks, accuracy", [
    ("nominal", None, None, "full"), ("weak", None, 1500, "full"), ("nominal", PD_CLIP, 1500, "full"),
    ("nominal", MOTOR, 1500, "full"), ("nominal", None, None, "fast"), ("weak", PD_CLIP, 1500, "fast")],
    ids=["nominal, whole task", "weak", "pd_clip", "motor, deadband and supply", "fast mode, whole task",
         "fast mode, pd_clip"])
def test_the_plugin_runs_the_python_servos_run_bit_for_bit(samples, name, overrides, ticks, accuracy):
    """Every tick's joints, speeds and probes, the metrics and the events: the same numbers, not close ones. The
    whole task grips, drags, lifts and lays both blocks; the others run its first 15 s. The fast mode's runs take
    the implicit step, its gains and the mass matrix it reuses across ticks."""
    prof = load_profile(name) if overrides is None else load_profile(name).with_overrides(overrides)
    ticks = ticks or len(samples)
    py = trace(prof, samples, ticks, servo_engine="python", accuracy=accuracy)
    nat = trace(prof, samples, ticks, servo_engine="native", accuracy=accuracy)
    assert (py[3], nat[3]) == ("python", "native")
    first = next((k for k, (a, b) in enumerate(zip(py[0], nat[0])) if a != b), None)
    assert first is None, f"the runs part at tick {first}"
    assert repr(sorted(py[1].items())) == repr(sorted(nat[1].items()))  # repr: NaN (no such event) is NaN's
    assert py[2] == nat[2]


@needs_compiler
@pytest.mark.parametrize("overrides", [PD_CLIP, MOTOR], ids=["pd_clip", "motor"])
def test_the_plugins_formula_is_the_reference_formula_on_recorded_states(overrides):
    """The plugin's own formula (servo_torques, what its pre-tick callback computes) against servo_reference, bit
    for bit, on the states of a fast move and on the same states with errors beyond the proportional band."""
    states, cmds = recorded_states()
    prof = load_profile("nominal").with_overrides(overrides)
    params = prof.servo_model()
    offset = np.radians([4.0, -4.0, 4.0, -4.0, 4.0, -4.0])
    seen_sat = 0
    with TwinRobot(prof, servo_engine="native") as tw:
        for st, qc in [(st, qc + d) for st, qc in zip(states, cmds) for d in (0.0, offset)]:
            q, qd = [s[0] for s in st], [s[1] for s in st]
            tau, u, sat, _ = tw._engine.native.torques(qc.tolist(), q, qd)
            tau_ref, u_ref, sat_ref, _ = servo_reference(np.array(q), np.array(qd), qc, **params)
            assert tau == tau_ref.tolist() and u == u_ref.tolist()
            assert [(sat >> j) & 1 for j in range(6)] == sat_ref.astype(int).tolist()
            seen_sat |= sat
    assert seen_sat, "the recorded states should drive some joint into saturation"


@pytest.mark.parametrize("kw, why", [
    ({"profile": "ideal"}, "'ideal' control"),
    ({"profile": "base_backlash"}, "backlash"),
])
def test_where_the_plugin_cannot_run_the_python_servo_does_and_says_why(kw, why):
    with TwinRobot(**kw) as tw:
        meta = tw.metadata()
    assert meta["servo_engine"] == "python" and why in meta["servo_engine_why_python"]
    with pytest.raises(native.NativeUnavailable, match=why) as e:
        with TwinRobot(**kw, servo_engine="native"):
            pass
    assert e.value.key == "servo_engine" and isinstance(e.value, ConfigError)


@needs_compiler
def test_the_plugins_implicit_gain_is_the_python_servos_bit_for_bit():
    """(M + h diag(k))^-1 by the plugin's Cholesky against twin.servo.implicit_gain's, on the arm's mass matrices
    along a move and on random positive definite ones, with slopes of 0 and not; and no factor where a pivot is not
    positive (the Python servo's numpy fallback, which the plugin does not have: the twin faults instead)."""
    import ctypes

    from twin.servo import implicit_gain, spd_inverse

    lib = native._open(native.build())
    lib.implicit_gain.argtypes = [ctypes.c_double * 36, ctypes.c_double * 6, ctypes.c_double, ctypes.c_double * 36]
    rng = np.random.default_rng(5)
    states, _ = recorded_states()
    mats = []
    with TwinRobot("nominal", servo_engine="python") as tw:
        for st in states[::5]:
            mats.append(np.array(p.calculateMassMatrix(tw.arm_id, [s[0] for s in st], physicsClientId=tw.cid)))
    for _ in range(50):
        a = rng.normal(size=(6, 6))
        mats.append(a @ a.T + 0.01 * np.eye(6))
    for M in mats:
        k = rng.uniform(0, 30, 6) * rng.integers(0, 2, 6)
        out = (ctypes.c_double * 36)()
        assert lib.implicit_gain((ctypes.c_double * 36)(*M.ravel()), (ctypes.c_double * 6)(*k), 0.002, out) == 1
        assert out[:] == list(implicit_gain(M.ravel().tolist(), k.tolist(), 0.002))
    bad = -np.eye(6)
    assert spd_inverse(bad.ravel().tolist()) is None
    assert lib.implicit_gain((ctypes.c_double * 36)(*bad.ravel()), (ctypes.c_double * 6)(), 0.002,
                             (ctypes.c_double * 36)()) == 0


@needs_compiler
def test_a_mass_matrix_the_plugin_cannot_factor_is_a_fault_not_another_torque():
    with TwinRobot("nominal", accuracy="fast", servo_engine="native") as tw:
        tw.send_setpoint(np.zeros(6), False)
        tw.wait_tick()
        sl = tw._engine.native.slot  # a mass matrix with no Cholesky factor, read where the arm is: reused next tick
        sl.M[:] = (-np.eye(6)).ravel().tolist()
        sl.mq[:] = tw._state[0]
        sl.mass_new = 1
        with pytest.raises(TwinFault, match="without the implicit step's gain") as e:
            tw.wait_tick()
    assert e.value.kind == "physics"


@needs_compiler
def test_a_control_period_pybullet_cannot_split_exactly_runs_the_python_servo():
    """PyBullet steps int(period / h) sub-steps of h = period / n and carries what is left: where that is not
    exactly n steps of the physics step every tick, the twin keeps the Python servo."""
    period = {k: float(f"{k / 1000}") for k in range(1, 60)}  # k ms, as a scenario file gives it
    splits = {k: native.unavailable(load_profile("nominal").servo_model(), gui=False, control_period=period[k],
                                    substeps=k, physics_step=0.001) for k in period}
    bad = [k for k, why in splits.items() if why is not None]
    assert 9 in bad and 10 not in bad  # 0.009 / 9 is not 0.001 in binary floating point
    assert all("cannot split the" in splits[k] for k in bad)
    with TwinRobot("nominal", control_period=0.009) as tw:
        assert tw.metadata()["servo_engine"] == "python"
        assert "cannot split the 0.009 s control period" in tw.metadata()["servo_engine_why_python"]
    with TwinRobot("nominal") as tw:
        assert tw.metadata()["servo_engine"] == "native"


@needs_compiler
def test_a_tick_the_engine_did_not_step_in_full_is_a_fault():
    """The twin checks that the plugin ran every physics step of the tick: PyBullet set to split the tick into five
    steps behind the twin's back is a physics fault naming the count, not a run at another step."""
    with TwinRobot("nominal", servo_engine="native") as tw:
        tw.send_setpoint(np.zeros(6), False)
        tw.wait_tick()
        p.setPhysicsEngineParameter(numSubSteps=5, physicsClientId=tw.cid)
        with pytest.raises(TwinFault, match="ran 5 of the tick's 10 physics steps") as e:
            tw.wait_tick()
    assert e.value.kind == "physics"


@needs_compiler
@pytest.mark.parametrize("steps, ran", [(20, 20), (11, 11)])
def test_a_tick_the_engine_stepped_past_its_last_step_is_a_fault(steps, ran):
    """More physics steps than the tick's (each shorter than the twin's) are no success either: the state after
    the tenth would be read in the middle of PyBullet's call."""
    with TwinRobot("nominal", servo_engine="native") as tw:
        tw.send_setpoint(np.zeros(6), False)
        tw.wait_tick()
        p.setPhysicsEngineParameter(numSubSteps=steps, physicsClientId=tw.cid)
        with pytest.raises(TwinFault, match=f"ran {ran} of the tick's 10 physics steps"):
            tw.wait_tick()


@needs_compiler
def test_a_tick_in_which_pybullet_ran_no_step_is_a_fault_naming_none():
    with TwinRobot("nominal", servo_engine="native") as tw:
        tw.send_setpoint(np.zeros(6), False)
        tw.wait_tick()
        p.setPhysicsEngineParameter(fixedTimeStep=0.0, physicsClientId=tw.cid)  # a call that steps nothing
        with pytest.raises(TwinFault, match="ran 0 of the tick's 10 physics steps"):
            tw.wait_tick()


@needs_compiler
@pytest.mark.parametrize("accuracy", ["full", "fast"])
def test_the_state_the_plugin_reads_after_a_tick_is_what_pybullets_own_calls_give(samples, accuracy):
    """The joints, the cup link's frame and the blocks' poses the plugin reads after a tick's last step are the
    numbers getJointStates, getLinkState and getBasePositionAndOrientation give after stepSimulation returns: over
    the task's first grip, lift and drag (both blocks, one carried), every tick, exactly."""
    with TwinRobot("nominal", accuracy=accuracy, servo_engine="native") as tw:
        for k in range(0, 1200):
            tw.send_setpoint(samples.q[k], bool(samples.suction[k]))
            tw.wait_tick()
            q, qd, frame, poses = tw._state
            pq, pqd, pframe, pposes = tw._engine.state()  # PyBullet's calls, after the tick
            assert (q, qd) == (pq, pqd), f"tick {k}: the joints"
            assert (list(frame[0]), list(frame[1])) == (list(pframe[0]), list(pframe[1])), f"tick {k}: the cup frame"
            assert [(list(a), list(b)) for a, b in poses] == [(list(a), list(b)) for a, b in pposes], f"tick {k}"
        assert tw.cup.grips >= 1, "the run should have gripped a block"


@needs_compiler
def test_a_state_the_plugin_could_not_read_after_a_tick_is_a_fault():
    with TwinRobot("nominal", servo_engine="native") as tw:
        tw.send_setpoint(np.zeros(6), False)
        tw.wait_tick()
        tw._engine.native.slot.blocks[1] = 999  # no such body
        with pytest.raises(TwinFault, match="the state after it not read") as e:
            tw.wait_tick()
    assert e.value.kind == "physics"


def test_a_scene_with_more_blocks_than_the_plugin_reads_runs_the_python_servo():
    servo = load_profile("nominal").servo_model()
    kw = {"gui": False, "control_period": 0.01, "substeps": 10, "physics_step": 0.001}
    assert native.unavailable(servo, n_blocks=native.MAX_BLOCKS, **kw) is None
    assert "at most 20 blocks" in native.unavailable(servo, n_blocks=native.MAX_BLOCKS + 1, **kw)


def test_the_plugin_reads_as_many_blocks_as_a_task_may_pick():
    from planner.task import MAX_BLOCKS

    assert native.MAX_BLOCKS == MAX_BLOCKS
    src = native.SOURCE.read_text()
    assert f"#define MAX_BLOCKS {MAX_BLOCKS} " in src


def test_engine_choice_is_checked():
    with pytest.raises(ConfigError, match=r"TwinRobot\(servo_engine\): expected one of") as e:
        TwinRobot("nominal", servo_engine="c")
    assert e.value.key == "servo_engine"


@needs_compiler
def test_the_engine_from_the_environment(monkeypatch):
    monkeypatch.setenv(native.ENGINE_ENV, "python")
    with TwinRobot("nominal") as tw:
        assert tw.metadata()["servo_engine"] == "python"
        assert tw.metadata()["servo_engine_why_python"] == "$ARM_TWIN_SERVO = 'python'"
    with TwinRobot("nominal", servo_engine="native") as tw:  # the argument wins
        assert tw.metadata()["servo_engine"] == "native"
    monkeypatch.setenv(native.ENGINE_ENV, "fast")
    with pytest.raises(ConfigError, match=r"\$ARM_TWIN_SERVO: expected one of"):
        TwinRobot("nominal")


def test_no_compiler_runs_the_python_servo_and_native_names_the_compiler(monkeypatch, tmp_path):
    monkeypatch.setenv("ARM_TWIN_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CXX", "no-such-compiler++")
    with TwinRobot("nominal") as tw:
        meta = tw.metadata()
    assert meta["servo_engine"] == "python"
    assert "no C++ compiler 'no-such-compiler++' on PATH" in meta["servo_engine_why_python"]
    with pytest.raises(native.NativeUnavailable, match=r"TwinRobot\(servo_engine\) = 'native': no C\+\+ compiler"):
        TwinRobot("nominal", servo_engine="native").connect()
    monkeypatch.setenv(native.ENGINE_ENV, "native")
    with pytest.raises(native.NativeUnavailable, match=r"\$ARM_TWIN_SERVO = 'native': no C\+\+ compiler"):
        TwinRobot("nominal").connect()


def test_a_failed_build_gives_the_compilers_own_words(monkeypatch, tmp_path):
    cxx = tmp_path / "bad-c++"
    cxx.write_text("#!/bin/sh\necho 'bad-c++: error: out of luck' >&2\nexit 1\n")
    cxx.chmod(cxx.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("ARM_TWIN_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CXX", str(cxx))
    with pytest.raises(native.NativeUnavailable, match="building the servo plugin failed: .*out of luck"):
        native.build()
    assert not list((tmp_path / "cache").glob("*.so"))  # nothing half-built is left to load


@needs_compiler
def test_the_plugin_is_built_once_and_again_when_its_source_changes(monkeypatch, tmp_path):
    monkeypatch.setenv("ARM_TWIN_CACHE", str(tmp_path))
    first = native.build()
    assert first.parent == tmp_path and first.exists()
    mtime = first.stat().st_mtime_ns
    assert native.build() == first and first.stat().st_mtime_ns == mtime  # kept, not rebuilt
    changed = tmp_path / "servo_plugin.cpp"
    changed.write_text(native.SOURCE.read_text() + "\n// changed\n")
    monkeypatch.setattr(native, "SOURCE", changed)
    second = native.build()
    assert second != first and second.exists()


@needs_compiler
def test_a_stale_cache_folder_that_cannot_be_written_is_named(monkeypatch, tmp_path):
    if os.geteuid() == 0:
        blocked = tmp_path / "file"
        blocked.write_text("")  # root writes anywhere: a file where the folder should be stops it
        where = blocked / "cache"
    else:
        where = tmp_path / "ro"
        where.mkdir()
        where.chmod(0o500)
    monkeypatch.setenv("ARM_TWIN_CACHE", str(where))
    with pytest.raises(native.NativeUnavailable, match=f"cannot write the built servo plugin into {where}"):
        native.build()


def _cached_path():
    return native.cache_dir() / f"twin_servo_{native._build_key(native._compiler())}.so"


@needs_compiler
@pytest.mark.parametrize("content", [b"", b"\x7fELF\x01\x01\x01" + b"\0" * 57], ids=["empty", "not a library"])
def test_a_damaged_plugin_in_the_cache_is_named_and_the_python_servo_runs(monkeypatch, tmp_path, content):
    monkeypatch.setenv("ARM_TWIN_CACHE", str(tmp_path))
    _cached_path().write_bytes(content)
    with TwinRobot("nominal") as tw:
        meta = tw.metadata()
    assert meta["servo_engine"] == "python"
    assert f"the built servo plugin {_cached_path()} will not load" in meta["servo_engine_why_python"]
    assert "delete it and the twin builds it again" in meta["servo_engine_why_python"]
    _cached_path().unlink()
    with TwinRobot("nominal", servo_engine="native") as tw:  # built afresh
        assert tw.metadata()["servo_engine"] == "native"


def test_a_compiler_that_writes_nothing_leaves_nothing(monkeypatch, tmp_path):
    monkeypatch.setenv("ARM_TWIN_CACHE", str(tmp_path))
    monkeypatch.setenv("CXX", "true")  # exits 0 and writes no file
    with pytest.raises(native.NativeUnavailable, match="exited 0 and wrote nothing"):
        native.build()
    assert list(tmp_path.iterdir()) == []


@needs_compiler
def test_cxx_may_be_a_command_with_arguments_and_the_build_is_readable_by_all(monkeypatch, tmp_path):
    monkeypatch.setenv("ARM_TWIN_CACHE", str(tmp_path))
    monkeypatch.setenv("CXX", "env " + (os.environ.get("CXX") or "c++"))  # a wrapper, as ccache g++ is
    path = native.build()
    assert path.exists() and stat.S_IMODE(path.stat().st_mode) == 0o755
    assert [f.name for f in tmp_path.iterdir()] == [path.name]  # no part-built file left beside it


@needs_compiler
def test_a_plugin_another_process_built_first_is_kept_not_replaced(monkeypatch, tmp_path):
    """Two processes building at once: the first whole file stays, so a process that has loaded it keeps loading
    the same one (another file at that path would be another copy of the library, with other slots)."""
    monkeypatch.setenv("ARM_TWIN_CACHE", str(tmp_path))
    real_link = os.link

    def other_process_first(src, dst):
        with open(dst, "wb") as f:
            f.write(b"the other process's build")
        real_link(src, dst)

    monkeypatch.setattr(native.os, "link", other_process_first)
    path = native.build()
    assert path.read_bytes() == b"the other process's build"
    assert [f.name for f in tmp_path.iterdir()] == [path.name]


@needs_compiler
def test_when_every_slot_is_taken_the_python_servo_runs_and_says_why():
    lib = native._open(native.build())
    taken = [i for i in range(native.MAX_SLOTS) if not lib.slot_at(i).contents.in_use]
    for i in taken:
        lib.slot_at(i).contents.in_use = 1
    try:
        with TwinRobot("nominal") as tw:
            meta = tw.metadata()
    finally:
        for i in taken:
            lib.slot_at(i).contents.in_use = 0
    assert meta["servo_engine"] == "python"
    assert f"every one of the servo plugin's {native.MAX_SLOTS} slots" in meta["servo_engine_why_python"]


@needs_compiler
def test_a_torque_left_an_ulp_off_is_in_the_metadata():
    with TwinRobot("nominal", servo_engine="native") as tw:
        tw.send_setpoint(np.zeros(6), False)
        tw.wait_tick()
        assert "servo_engine_inexact_torques" not in tw.metadata()
        tw._engine.native.slot.inexact = 3  # as if three joint torques had stayed an ulp off
        tw.wait_tick()
        assert tw.metadata()["servo_engine_inexact_torques"] == 3
    with TwinRobot("nominal", servo_engine="native") as other:  # the slot the first one held, likely
        other.send_setpoint(np.zeros(6), False)
        other.wait_tick()
        assert tw.metadata()["servo_engine_inexact_torques"] == 3  # the log's metadata is written after close
