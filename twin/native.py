"""The servo in the engine: ``twin/servo_plugin.cpp``, built on first use and run by PyBullet before every physics step.

The Python servo (:func:`twin.servo.compile_servo`) costs a Python call
into PyBullet to read the joints, one to set the torques and one to step,
on every physics step. The plugin computes the same formula in PyBullet's
pre-tick callback, so one ``stepSimulation`` call runs a whole control tick
(PyBullet's time step is the control period, ``numSubSteps`` the physics
steps in it, each still the twin's physics step), and in its post-tick
callback reads the state the probes need after the tick (the joints, the
cup link's frame, the blocks' poses), which Python then reads as one
list. It gives the Python
servo's torques to the last bit, and so the same run
(``tests/twin/test_native.py``).

It covers the ``motor`` and ``pd_clip`` models with deadband and
friction, at either accuracy (the fast mode's implicit step too), in DIRECT
mode. The twin runs the Python servo where it does not: the ``ideal``
control, backlash, the GUI, a control period that PyBullet cannot split
into exactly its physics steps, a scene of more than :data:`MAX_BLOCKS`
blocks and a machine with no C++ compiler (see :func:`unavailable`). Either way the run is the same; the metadata's
``servo_engine`` says which ran.

The plugin is compiled once per source, PyBullet build and compiler, with
``$CXX`` (default ``c++``), into ``$ARM_TWIN_CACHE`` (default
``~/.cache/arm-twin-rig``), and linked against PyBullet's own module, whose
C API it calls; it needs no Bullet sources. ``ARM_TWIN_SERVO=python`` turns
it off.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np

from .bullet import p
from .errors import ConfigError, TwinFault

#: The plugin's source, shipped with the package.
SOURCE = Path(__file__).with_name("servo_plugin.cpp")
#: PyBullet looks up ``initPlugin`` + this, ``executePluginCommand`` + this, ...
POSTFIX = "_twinServo"
#: The compiler's flags: no contraction into fused multiply-adds and no fast-math, so the arithmetic is Python's.
FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-std=c++11", "-Wall")
#: The servo models the plugin computes (twin/servo.py's, but "ideal").
MODELS = {"motor": 0, "pd_clip": 1}
#: What ``servo_engine`` may be: ``auto`` runs the plugin where it can (the default), ``python`` never, ``native``
#: always (a ConfigError where it cannot).
ENGINES = ("auto", "native", "python")
#: The environment variable that picks the engine for every twin of the process (overridden by an explicit one).
ENGINE_ENV = "ARM_TWIN_SERVO"

N = 6
#: Twins with the plugin a process can hold at once (servo_plugin.cpp's MAX_SLOTS).
MAX_SLOTS = 1024
#: Gains the plugin keeps per mass matrix (servo_plugin.cpp's NCACHE).
NCACHE = 16
#: Blocks whose poses the plugin reads after a tick (servo_plugin.cpp's MAX_BLOCKS: planner.task's MAX_BLOCKS, the most
#: a task picks); a scene with more runs the Python servo.
MAX_BLOCKS = 20
#: What the plugin gives after a tick, as one list: the servo's output ``u`` and saturation bits, the tick's number
#: (only once the tick ran exactly its sub-steps, each with the joints read, and the state after it was read), then
#: the state: q and qdot, the cup link's frame (position, quaternion), each block's pose.
NOUT = N + 2 + 2 * N + 7 + 7 * MAX_BLOCKS
#: Where each part is in it: the saturation bits, the tick's number, the joints, the cup's frame, the first pose.
SAT, TICK = N, N + 1
Q, QD = slice(N + 2, 2 * N + 2), slice(2 * N + 2, 3 * N + 2)
CUP_XYZ, CUP_QUAT = slice(3 * N + 2, 3 * N + 5), slice(3 * N + 5, 3 * N + 9)
POSES = 3 * N + 9
_D6 = ctypes.c_double * N
_I6 = ctypes.c_int * N


class Slot(ctypes.Structure):
    """``Slot`` of servo_plugin.cpp, field for field."""

    _fields_ = [("in_use", ctypes.c_int), ("enabled", ctypes.c_int), ("arm", ctypes.c_int), ("model", ctypes.c_int),
                ("torque_mode", ctypes.c_int), ("qidx", _I6), ("uidx", _I6),
                ("g1", _D6), ("g2", _D6), ("S", _D6), ("B", _D6), ("visc", _D6), ("coul", _D6), ("db", _D6),
                ("cmd", _D6), ("tick", ctypes.c_int), ("last_tick", ctypes.c_int), ("u", _D6), ("sat", ctypes.c_int), ("sub", ctypes.c_int), ("failed", ctypes.c_int),
                ("inexact", ctypes.c_int), ("acc", _D6),
                ("implicit", ctypes.c_int), ("first", ctypes.c_int), ("mass_new", ctypes.c_int),
                ("gain_failed", ctypes.c_int), ("h", ctypes.c_double), ("lead", ctypes.c_double),
                ("reuse", ctypes.c_double), ("have_mq", ctypes.c_int), ("mass_reads", ctypes.c_int), ("mq", _D6),
                ("kband", _D6), ("kclip", _D6), ("M", ctypes.c_double * (N * N)), ("p", _D6), ("r", _D6),
                ("ncache", ctypes.c_int), ("cnext", ctypes.c_int), ("ckey", _D6 * NCACHE),
                ("cG", (ctypes.c_double * (N * N)) * NCACHE),
                ("substeps", ctypes.c_int), ("cup_link", ctypes.c_int), ("nblocks", ctypes.c_int),
                ("blocks", ctypes.c_int * MAX_BLOCKS), ("read", ctypes.c_int), ("out", ctypes.c_double * NOUT)]


class NativeUnavailable(ConfigError):
    """The plugin cannot be built or loaded here; ``detail`` says why (the compiler's own words included)."""


_lock = threading.Lock()
_lib: dict = {}      # path -> ctypes.CDLL
_failed: dict = {}   # the plugin path a build failed to write -> the NativeUnavailable it raised


def cache_dir() -> Path:
    """Where the built plugin is kept: ``$ARM_TWIN_CACHE``, else ``$XDG_CACHE_HOME/arm-twin-rig``, else
    ``~/.cache/arm-twin-rig``."""
    if os.environ.get("ARM_TWIN_CACHE"):
        return Path(os.environ["ARM_TWIN_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "arm-twin-rig"


def _compiler() -> list:
    """The compiler's command: ``$CXX`` split as a shell would (``ccache g++``), default ``c++``."""
    return shlex.split(os.environ.get("CXX") or "c++") or ["c++"]


def _build_key(compiler: list) -> str:
    """The plugin's identity: its source, the PyBullet module it links against (path, size, time) and the compiler."""
    module = Path(p.__file__).resolve()
    st = module.stat()
    h = hashlib.sha256(SOURCE.read_bytes())
    h.update(f"{module}\0{st.st_size}\0{st.st_mtime_ns}\0{p.getAPIVersion()}\0{compiler}\0{FLAGS}".encode())
    return h.hexdigest()[:16]


def build() -> Path:
    """The plugin's path, compiled first if this source, PyBullet and compiler have not been built yet.

    Raises :class:`NativeUnavailable` (naming the compiler, the command and its error output) when it cannot be
    built; the failure is remembered for the process, so a sweep does not retry it on every run. The first whole
    build to arrive is the one kept: a file there is never replaced (a process that has loaded it would load
    another copy, with other slots, from the same path)."""
    compiler = _compiler()
    out = cache_dir() / f"twin_servo_{_build_key(compiler)}.so"
    if out.exists():
        return out
    if out in _failed:
        raise _failed[out]

    def fail(detail, cause=None):
        _failed[out] = NativeUnavailable(detail, key="servo_engine")
        raise _failed[out] from cause

    module = Path(p.__file__).resolve()
    exe = shutil.which(compiler[0])
    if exe is None:
        fail(f"no C++ compiler {compiler[0]!r} on PATH (set CXX to one, or install g++ or clang++)")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(suffix=".so.part", dir=out.parent)
        os.close(fd)
    except OSError as e:
        fail(f"cannot write the built servo plugin into {out.parent}: {e.strerror}; set ARM_TWIN_CACHE to a "
             "writable folder", e)
    cmd = [exe, *compiler[1:], *FLAGS, f"-DTWIN_API_VERSION={p.getAPIVersion()}", str(SOURCE), "-o", tmp,
           f"-L{module.parent}", f"-l:{module.name}", f"-Wl,-rpath,{module.parent}"]
    try:
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.TimeoutExpired) as e:
            fail(f"building the servo plugin failed: {' '.join(cmd)}: {e}", e)
        if r.returncode != 0:
            fail(f"building the servo plugin failed: {' '.join(cmd)}: {r.stderr.strip() or f'exit {r.returncode}'}")
        if os.path.getsize(tmp) == 0:
            fail(f"building the servo plugin failed: {' '.join(cmd)} exited 0 and wrote nothing")
        os.chmod(tmp, 0o755)  # others may load it from a shared cache
        try:
            os.link(tmp, out)  # never over a file someone has built (and maybe loaded) already
        except FileExistsError:
            pass
        except OSError:  # a file system without hard links
            os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def _open(path: Path):
    """The plugin through ctypes: the file PyBullet loads, so the same handle and the same slots.
    NativeUnavailable if it will not load (a damaged file in the cache: it names it)."""
    with _lock:
        lib = _lib.get(path)
        if lib is None:
            try:
                lib = ctypes.CDLL(str(path))
                lib.slot_at.restype = ctypes.POINTER(Slot)
                lib.slot_at.argtypes = [ctypes.c_int]
                lib.servo_torques.restype = ctypes.c_int
                lib.servo_torques.argtypes = [ctypes.POINTER(Slot), _D6, _D6, _D6, _D6, _D6]
                size, free = lib.slot_size(), lib.slots_free
            except (OSError, AttributeError) as e:
                raise NativeUnavailable(f"the built servo plugin {path} will not load ({e}); delete it and the twin "
                                        "builds it again", key="servo_engine") from e
            if size != ctypes.sizeof(Slot):
                raise NativeUnavailable(f"{path}: the plugin's Slot is {size} bytes, twin/native.py's "
                                        f"{ctypes.sizeof(Slot)}: the two are out of step", key="servo_engine")
            free.restype = ctypes.c_int
            _lib[path] = lib
        return lib


def unavailable(servo: dict, *, gui: bool, control_period: float, substeps: int, physics_step: float,
                n_blocks: int = 0) -> str | None:
    """Why the plugin cannot run this twin's servo (``servo``: the profile's ``servo_model()``), or None when it can.

    Not for the ``ideal`` control, backlash or the GUI, and not where PyBullet
    would not split one ``stepSimulation`` of ``control_period`` into exactly ``substeps`` steps of
    ``physics_step``: it steps ``int(t / h)`` sub-steps of ``h = period / numSubSteps`` and keeps the rest of ``t``
    for the next call, so ``h`` must be the physics step and ``period - substeps h`` exactly 0. Nor for a scene of
    more than MAX_BLOCKS blocks (``n_blocks``), whose poses it reads after a tick."""
    if servo["model"] not in MODELS:
        return f"the {servo['model']!r} control is PyBullet's position motor, not a servo formula"
    if any(b > 0 for b in servo["backlash"]):
        return "backlash (the gears' state) is the Python servo's only"
    if gui:
        return "the GUI steps on its own thread"
    if n_blocks > MAX_BLOCKS:
        return f"the plugin reads at most {MAX_BLOCKS} blocks' poses after a tick, and the scene has {n_blocks}"
    h = control_period / substeps
    if h != physics_step or int(control_period / h) != substeps or control_period - substeps * h != 0.0:
        return (f"PyBullet cannot split the {control_period} s control period into exactly {substeps} steps of "
                f"{physics_step} s")
    return None


class NativeServo:
    """The plugin running one twin's servo: ``NativeServo(cid, arm_id, servo)`` loads it into the client and sets
    its constants and PyBullet's time step; ``tick(cmd)`` runs a control tick and returns, as one list of floats in
    :data:`NOUT`'s layout, the servo's output and saturation bits and the state after it: the joints, the frame of
    the arm's link ``cup_link`` and the poses of the bodies ``blocks`` (the numbers PyBullet's own calls give).
    ``implicit``: the fast mode's step (:func:`twin.servo.implicit_torque`) at ``physics_step``, the position error
    ``lead`` seconds ahead; the plugin reads the arm's mass matrix itself, at a tick's start once a joint has moved
    ``mass_reuse`` (rad) from where it read it last, as ``ServoEngine.mass`` does for the Python servo."""

    def __init__(self, cid: int, arm_id: int, servo: dict, *, control_period: float, substeps: int,
                 physics_step: float, cup_link: int, blocks=(), implicit: bool = False, lead: float = 0.0,
                 mass_reuse: float = 0.0):
        from .servo import motor_constants

        path = build()
        lib = _open(path)
        if lib.slots_free() == 0:  # refused here: PyBullet would print its own warning on stdout
            raise NativeUnavailable(f"every one of the servo plugin's {MAX_SLOTS} slots "
                                    "is held by a twin in this process (are twins left unclosed?)", key="servo_engine")
        pid = p.loadPlugin(str(path), POSTFIX, physicsClientId=cid)
        if pid < 0:
            raise NativeUnavailable(f"PyBullet would not load the servo plugin {path} (a PyBullet it was not "
                                    "built for?)", key="servo_engine")
        slot = p.executePluginCommand(pid, "slot", physicsClientId=cid)
        sl = lib.slot_at(slot)
        if not sl:
            p.unloadPlugin(pid, physicsClientId=cid)
            raise NativeUnavailable(f"the servo plugin {path} gave no slot (answered {slot})", key="servo_engine")
        self.slot, self.pid, self.cid, self.substeps = sl.contents, pid, cid, substeps
        self._ptr = sl
        self._lib = lib
        s = self.slot
        info = [p.getJointInfo(arm_id, j, physicsClientId=cid) for j in range(N)]
        s.arm, s.model, s.torque_mode = arm_id, MODELS[servo["model"]], p.TORQUE_CONTROL
        s.qidx[:] = [i[3] for i in info]
        s.uidx[:] = [i[4] for i in info]
        if servo["model"] == "motor":
            mc = motor_constants(servo["kp"], servo["kd"], servo["tau_max"], servo["tau_ref"], servo["supply"],
                                 servo["no_load_speed"])
            s.g1[:], s.g2[:], s.S[:], s.B[:] = mc["gp"], mc["gd"], mc["S"], mc["B"]
            # the slopes compile_servo writes in: S gd + B in the band, B with the duty clipped
            s.kband[:] = [S * gd + B for S, gd, B in zip(mc["S"], mc["gd"], mc["B"])]
            s.kclip[:] = mc["B"]
        else:
            s.g1[:], s.g2[:], s.S[:] = ([float(x) for x in servo[k]] for k in ("kp", "kd", "tau_max"))
            s.kband[:] = s.g2[:]  # pd_clip's slope in the band is kd
        s.visc[:] = [float(x) for x in servo["viscous"]]
        s.coul[:] = [float(x) for x in servo["coulomb"]]
        s.db[:] = [float(x) for x in servo["deadband"]]
        s.implicit, s.first, s.h, s.lead, s.reuse = int(implicit), 1, float(physics_step), float(lead), float(mass_reuse)
        s.substeps, s.cup_link, s.nblocks = substeps, cup_link, len(blocks)
        s.blocks[:len(blocks)] = list(blocks)
        self._out = np.ctypeslib.as_array(s.out)[:POSES + 7 * len(blocks)]  # a view: read as one list
        self._tick = 0
        p.setPhysicsEngineParameter(fixedTimeStep=control_period, numSubSteps=substeps, physicsClientId=cid)
        #: joint torques the engine held an ulp off the formula's after three commands, so far (none expected;
        #: the run is then not the Python servo's to the bit, and the metadata says so)
        self.inexact = 0
        s.enabled = 1

    def tick(self, cmd) -> list:
        """Step one control tick with the servo on ``cmd`` (six angles): the :data:`NOUT` list after it, ``u`` of its
        last step, its saturation bits over the tick and the state."""
        s = self.slot
        s.cmd[:] = cmd
        self._tick = s.tick = (self._tick + 1) & 0x3FFFFFFF
        p.stepSimulation(physicsClientId=self.cid)
        v = self._out.tolist()
        self.inexact = s.inexact  # kept here: the slot is another twin's once this one is closed
        if v[TICK] != self._tick:
            ran = s.sub if s.last_tick == self._tick else 0  # no step at all: the counts are the last tick's
            raise TwinFault(f"twin: the servo plugin ran {ran} of the tick's {self.substeps} physics steps "
                            f"({s.failed} without the joints or the mass matrix, {s.gain_failed} without the implicit "
                            f"step's gain{'' if s.read else '; the state after it not read'}); run with "
                            f"{ENGINE_ENV}=python and report this", kind="physics")
        return v

    def torques(self, cmd, q, v) -> tuple:
        """The plugin's formula on given joint states (for tests): ``(tau, u, sat, k)``, ``k`` its slopes."""
        s = self.slot
        s.cmd[:] = cmd
        tau, u, k = _D6(), _D6(), _D6()
        sat = self._lib.servo_torques(self._ptr, _D6(*q), _D6(*v), tau, u, k)
        return tau[:], u[:], sat, k[:]


def engine_for(requested: str | None) -> tuple[str, str]:
    """The engine asked for, and who asked: ``requested`` (``TwinRobot(servo_engine=...)``), else
    ``$ARM_TWIN_SERVO``, else ``auto``; ConfigError if not one of :data:`ENGINES`."""
    if requested is not None:
        how, where = requested, "TwinRobot(servo_engine)"
    else:
        how, where = os.environ.get(ENGINE_ENV) or "auto", f"${ENGINE_ENV}"
    if how not in ENGINES:
        raise ConfigError(f"{where}: expected one of {list(ENGINES)}, got {how!r}", key="servo_engine")
    return how, f"{where} = {how!r}"
