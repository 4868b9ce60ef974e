"""The joint servos, compiled for the hot path.

Two models (``[servo] model`` in the profile; ``docs/twin.md`` gives every
parameter and its unit). Per joint and physics step, with ``e`` the error
``q_cmd - q`` less the deadband (0 inside ``+-deadband``)::

    model = "motor" (the default): a position servo driving a DC motor
        d   = clip((kp e - kd qd) / tau_ref, -1, +1)                 # the controller's duty
        u   = clip(tau_max (supply d - qd / no_load_speed), -supply tau_max, +supply tau_max)
    model = "pd_clip": an ideal torque source
        u   = clip(kp e - kd qd, -tau_max, +tau_max)
    then, for both, through the gears (``backlash`` > 0: see :func:`gear_step`) to the link,
        tau = x - viscous qd - coulomb qd / max(|qd|, QD_EPS)        # plus joint friction
    with ``x = u`` while the gears are engaged.

In the motor model ``kp / tau_ref`` is the duty per radian of error (a
property of the servo's electronics) and ``tau_max`` the motor's stall torque
at full supply, so the stiffness is ``kp supply tau_max / tau_ref``: a weaker
motor (or a lower supply) is a softer servo, and ``tau_max (1 - |qd| /
no_load_speed)`` is all the motor has at speed (back-EMF). ``u`` is the
motor's (or the torque source's) output, the ``tau<j>`` probe; a joint is
*saturated* on a step when its duty (motor) or its torque (pd_clip) is
clipped.

``model = "ideal"`` is no servo but the arm a plan assumes, for causal
controls ("does this plan work when the arm does exactly what it is told?"):
each physics step PyBullet's own position motor puts every joint on the
command, interpolated linearly from the last tick's to this tick's across
the tick, at the speed that takes it there, with up to ``tau_max`` of torque.
It reads no other servo parameter; ``u`` is the motor's applied torque and
a joint is saturated when it needs all of ``tau_max``.

:func:`servo_reference` is the formula on arrays, for tests and readers.
:func:`compile_servo` returns a function that runs ``n`` physics steps with
the formula unrolled over the six joints and the profile's numbers written
in as constants (no loops, no per-joint tuples), because the loop runs at
the physics rate (1 kHz) in Python. By default the twin runs the same
formula in the engine instead (``twin/servo_plugin.cpp``, :mod:`twin.native`),
to the last bit; this one where the plugin does not run (the ``ideal``
control, backlash, the GUI, no compiler).
"""
from __future__ import annotations

import math

import numpy as np

#: Below this speed (rad/s) Coulomb friction is linear in speed (regularised, no chatter at rest).
QD_EPS = 0.01
#: The servo models a profile can choose.
MODELS = ("motor", "pd_clip", "ideal")


def motor_constants(kp, kd, tau_max, tau_ref=None, supply=None, no_load_speed=None) -> dict:
    """The motor model's per-joint constants, as both implementations use them (lists of six floats):
    ``gp = kp / tau_ref`` (1/rad), ``gd = kd / tau_ref`` (s/rad), ``S = supply tau_max`` (N m, the
    stall torque at this supply and the current limit), ``B = tau_max / no_load_speed`` (N m s/rad,
    the back-EMF's; 0 when ``no_load_speed`` is None). ``tau_ref`` None: ``tau_max``."""
    n = len(kp)
    tau_ref = tau_max if tau_ref is None else tau_ref
    supply = [1.0] * n if supply is None else supply
    out = {"gp": [], "gd": [], "S": [], "B": []}
    for j in range(n):
        out["gp"].append(float(kp[j]) / float(tau_ref[j]))
        out["gd"].append(float(kd[j]) / float(tau_ref[j]))
        out["S"].append(float(supply[j]) * float(tau_max[j]))
        w = None if no_load_speed is None else float(no_load_speed[j])
        out["B"].append(0.0 if w is None or math.isinf(w) else float(tau_max[j]) / w)
    return out


def gear_step(u, g, w, h, dt_over_j, j_over_dt, dt):
    """One physics step of a gear train with backlash: ``(x, g, w)``, the torque on the link and the new gap.

    ``g`` is the motor's angle less the link's (rad, within ``+-h``, ``h`` half the play) and ``w`` its
    rate. While the motor pushes against a flank (``g = +h`` and ``u >= 0``, or ``g = -h`` and
    ``u <= 0``) its torque ``u`` reaches the link. Otherwise the motor crosses the gap on its own
    inertia ``J`` (the profile's ``armature``) and the link gets nothing, until the motor hits the
    other flank: then its momentum ``J w`` reaches the link in that one step (``x = J w / dt``). The
    link keeps the motor's inertia in its own while the gears are apart (PyBullet's armature), an
    approximation that errs towards a heavier, slower shake.
    """
    if (g >= h and u >= 0.0) or (g <= -h and u <= 0.0):
        return u, g, 0.0
    w = w + u * dt_over_j
    g = g + w * dt
    if g >= h:
        return w * j_over_dt, h, 0.0
    if g <= -h:
        return w * j_over_dt, -h, 0.0
    return 0.0, g, w


def _gear_constants(backlash, armature, physics_step) -> list:
    """Per joint ``None`` (no play) or ``(h, dt / J, J / dt, dt)`` for :func:`gear_step`."""
    if backlash is None:
        return [None] * 6
    out = []
    for b, J in zip(backlash, armature if armature is not None else [0.0] * len(backlash)):
        if b > 0:
            if not (J > 0 and physics_step and physics_step > 0):
                raise ValueError("backlash needs the motor's inertia (armature > 0) and the physics step")
            out.append((float(b) / 2.0, float(physics_step) / float(J), float(J) / float(physics_step),
                        float(physics_step)))
        else:
            out.append(None)
    return out


def _deadband(e, db):
    return np.where(e > db, e - db, np.where(e < -db, e + db, 0.0))


def servo_reference(q, qd, q_cmd, kp, kd, tau_max, coulomb, viscous, deadband, *, model="motor",
                    tau_ref=None, supply=None, no_load_speed=None, backlash=None, armature=None,
                    physics_step=None, gear=None, lead=0.0):
    """``(tau, u, saturated, gear)`` for arrays of shape ``(6,)`` (see the module docstring).

    ``backlash`` (rad, total play per joint), ``armature`` (kg m^2) and ``physics_step`` (s) make the
    gears; ``gear`` is their state before the step, six ``(g, w)`` (default all ``(0, 0)``), and the
    returned ``gear`` the state after it. ``lead`` (s): the position error is taken at ``q + qd lead``."""
    q, qd, q_cmd = (np.asarray(x, dtype=float) for x in (q, qd, q_cmd))
    if lead:
        q = q + qd * float(lead)
    e = _deadband(q_cmd - q, np.asarray(deadband, dtype=float))
    if model == "pd_clip":
        raw = np.asarray(kp) * e - np.asarray(kd) * qd
        tm = np.asarray(tau_max)
        u = np.clip(raw, -tm, tm)
        sat = np.abs(raw) > tm
    elif model == "motor":
        c = {k: np.asarray(v) for k, v in motor_constants(kp, kd, tau_max, tau_ref, supply, no_load_speed).items()}
        raw = c["gp"] * e - c["gd"] * qd
        d = np.clip(raw, -1.0, 1.0)
        ur = c["S"] * d - c["B"] * qd
        u = np.clip(ur, -c["S"], c["S"])
        sat = (np.abs(raw) > 1.0) | (np.abs(ur) > c["S"])
    elif model == "ideal":
        raise ValueError("servo_reference(model='ideal'): the ideal model has no torque formula (PyBullet's "
                         "position motors put the joints on the command)")
    else:
        raise ValueError(f"servo_reference(model): expected one of {list(MODELS)}, got {model!r}")
    gc = _gear_constants(backlash, armature, physics_step)
    gear = [(0.0, 0.0)] * 6 if gear is None else list(gear)
    x = u.copy()
    for j, c in enumerate(gc):
        if c is not None:
            x[j], g, w = gear_step(float(u[j]), gear[j][0], gear[j][1], *c)
            gear[j] = (g, w)
    tau = x - np.asarray(viscous) * qd - np.asarray(coulomb) * qd / np.maximum(np.abs(qd), QD_EPS)
    return tau, u, sat, gear


def _clip_lines(j: int, var: str, lo: str, hi: str, also: str | None = None) -> list:
    """Source lines clipping ``var`` to ``[lo, hi]`` and setting joint ``j``'s saturation bit (and running the
    statement ``also`` when it clips)."""
    extra = [f"            {also}"] if also else []
    return [f"        if {var} > {hi}:",
            f"            {var} = {hi}",
            f"            sat |= {1 << j}", *extra,
            f"        elif {var} < {lo}:",
            f"            {var} = {lo}",
            f"            sat |= {1 << j}", *extra]


def _joint_lines(j: int, model: str, kp, kd, tau_max, coulomb, viscous, deadband, mc, gc, slopes=False) -> list:
    """The unrolled source of joint ``j``'s servo for one physics step (``mc``: :func:`motor_constants`,
    ``gc``: :func:`_gear_constants`). ``slopes``: also ``k<j>``, the servo's damping on the link at this
    state, ``-d tau / d qd`` (N m s/rad) less the Coulomb friction's, which the implicit step of
    :func:`compile_servo` takes (the friction's slope near rest, at most ``h coulomb / (QD_EPS m)`` = 0.9 at
    2 ms on the elbow, is stable explicit, and near rest it would flip with the sign of the speed)."""
    f = repr
    lines = []
    clipped = f"k{j} = 0.0" if slopes else None
    e = f"(c{j} - q{j})"
    if deadband[j] > 0:
        d = f(float(deadband[j]))
        lines.append(f"        e{j} = c{j} - q{j}")
        lines.append(f"        e{j} = e{j} - {d} if e{j} > {d} else (e{j} + {d} if e{j} < -{d} else 0.0)")
        e = f"e{j}"
    if model == "pd_clip":
        m = f(float(tau_max[j]))
        if slopes:
            lines.append(f"        k{j} = {f(float(kd[j]))}")
        lines.append(f"        u{j} = {f(float(kp[j]))} * {e} - {f(float(kd[j]))} * v{j}")
        lines += _clip_lines(j, f"u{j}", f"-{m}", m, clipped)
    else:
        if slopes:
            lines.append(f"        k{j} = {f(mc['S'][j] * mc['gd'][j] + mc['B'][j])}")
        lines.append(f"        d{j} = {f(mc['gp'][j])} * {e} - {f(mc['gd'][j])} * v{j}")
        lines += _clip_lines(j, f"d{j}", "-1.0", "1.0", f"k{j} = {f(mc['B'][j])}" if slopes else None)
        S, B = f(mc["S"][j]), f(mc["B"][j])
        lines.append(f"        u{j} = {S} * d{j} - {B} * v{j}")
        lines += _clip_lines(j, f"u{j}", f"-{S}", S, clipped)
    t = f"u{j}"
    if gc[j] is not None:
        h, a, b, dt = (f(x) for x in gc[j])
        lines += [f"        if (g{j} >= {h} and u{j} >= 0.0) or (g{j} <= -{h} and u{j} <= 0.0):",
                  f"            x{j} = u{j}",
                  f"            w{j} = 0.0",
                  "        else:",
                  *([f"            {clipped}"] if slopes else []),  # the gears apart: the link feels no servo
                  f"            w{j} = w{j} + u{j} * {a}",
                  f"            g{j} = g{j} + w{j} * {dt}",
                  f"            if g{j} >= {h}:",
                  f"                x{j} = w{j} * {b}",
                  f"                g{j} = {h}",
                  f"                w{j} = 0.0",
                  f"            elif g{j} <= -{h}:",
                  f"                x{j} = w{j} * {b}",
                  f"                g{j} = -{h}",
                  f"                w{j} = 0.0",
                  "            else:",
                  f"                x{j} = 0.0"]
        t = f"x{j}"
    if viscous[j] > 0:
        t += f" - {f(float(viscous[j]))} * v{j}"
        if slopes:
            lines.append(f"        k{j} += {f(float(viscous[j]))}")
    if coulomb[j] > 0:
        lines.append(f"        a{j} = v{j} if v{j} > {QD_EPS!r} else (-v{j} if v{j} < -{QD_EPS!r} else {QD_EPS!r})")
        t += f" - {f(float(coulomb[j]))} * v{j} / a{j}"
    lines.append(f"        t{j} = {t}")
    return lines


def compile_servo(kp, kd, tau_max, coulomb, viscous, deadband, *, model="motor", tau_ref=None, supply=None,
                  no_load_speed=None, backlash=None, armature=None, physics_step=None, mass=None, lead=0.0):
    """A function ``run(n, st, qc, get, setm, step, arm, idx, mode, cid) -> (st, u, satmask)``.

    ``st``: the last ``getJointStates`` result; ``qc``: six commanded angles.
    Each of the ``n`` steps computes the torques of ``model`` (the module
    docstring), applies them with ``setm`` (``setJointMotorControlArray`` in
    ``mode``), steps and reads the joints again. ``u`` is the servo output of
    the last step, ``satmask`` has bit ``j`` set if joint ``j`` saturated on
    any step. With backlash the gears' state lives in ``run.gear`` (six ``(g, w)``, as
    :func:`servo_reference` takes it), carried from one call to the next.

    ``mass`` (the fast mode's step, see :func:`implicit_torque`): a function of ``st`` giving the
    arm's mass matrix (36 numbers, row-major), called once per ``run``; the torque applied is then
    the formula's taken at the end of each step's speed change, so a step longer than the explicit formula's
    stability limit stays stable. ``u`` and ``satmask`` are the formula's either way.

    ``lead`` (s): the position error is taken ``lead`` ahead along the joint speed, ``q + qd lead``
    (:func:`servo_reference` takes the same; the fast mode's, :func:`twin.accuracy.servo_lead`).
    """
    if model not in MODELS:
        raise ValueError(f"compile_servo(model): expected one of {list(MODELS)}, got {model!r}")
    if model == "ideal":
        return _ideal_run(tau_max, physics_step)
    implicit = mass is not None
    if implicit and not (physics_step and physics_step > 0):
        raise ValueError("compile_servo(mass): the implicit step needs the physics step")
    mc = motor_constants(kp, kd, tau_max, tau_ref, supply, no_load_speed) if model == "motor" else None
    gc = _gear_constants(backlash, armature, physics_step)
    geared = [j for j in range(6) if gc[j] is not None]
    lines = ["def run(n, st, qc, get, setm, step, arm, idx, mode, cid):",
             "    c0, c1, c2, c3, c4, c5 = qc",
             "    sat = 0"]
    lines += [f"    g{j}, w{j} = gear[{j}]" for j in geared]
    if implicit:
        lines += ["    first, p0, p1, p2, p3, p4, p5, r0, r1, r2, r3, r4, r5 = last",
                  "    M = mass(st)",
                  "    if M is not memo[0]:  # a new mass matrix: the gains of the last one no longer hold",
                  "        memo[0] = M",
                  "        cache.clear()",
                  "    " + ", ".join(f"m{i}{k}" for i in range(6) for k in range(6)) + " = M",
                  "    gkey = None"]
    lines += ["    for _ in range(n):",
              "        (q0, v0, _, _), (q1, v1, _, _), (q2, v2, _, _), (q3, v3, _, _), (q4, v4, _, _), (q5, v5, _, _) = st"]
    if lead:
        lines += [f"        q{j} = q{j} + v{j} * {float(lead)!r}" for j in range(6)]
    for j in range(6):
        lines += _joint_lines(j, model, kp, kd, tau_max, coulomb, viscous, deadband, mc, gc, slopes=implicit)
    if implicit:
        lines += _implicit_lines(float(physics_step))
        forces = "r0, r1, r2, r3, r4, r5"
    else:
        forces = "t0, t1, t2, t3, t4, t5"
    lines += [f"        setm(arm, idx, mode, forces=[{forces}], physicsClientId=cid)",
              "        step(physicsClientId=cid)",
              "        st = get(arm, idx, physicsClientId=cid)"]
    lines += [f"    gear[{j}] = (g{j}, w{j})" for j in geared]
    if implicit:
        lines += ["    last[:] = [first, p0, p1, p2, p3, p4, p5, r0, r1, r2, r3, r4, r5]"]
    lines += ["    return st, [u0, u1, u2, u3, u4, u5], sat"]
    src = "\n".join(lines) + "\n"
    ns: dict = {"gear": [(0.0, 0.0)] * 6, "last": [True] + [0.0] * 12, "mass": mass, "memo": [None], "cache": {},
                "wfor": lambda M, k: implicit_gain(M, k, float(physics_step))}
    exec(compile(src, "<twin.servo>", "exec"), ns)  # noqa: S102 - our own generated, numbers-only source
    run = ns["run"]
    run.source = src
    run.gear = ns["gear"]
    run.position_control = False
    return run


def _spd_inverse_source(n: int = 6) -> str:
    """Straight-line source of ``spd_inverse(a)``: the inverse of a symmetric positive definite ``n x n`` matrix
    (``a`` row-major; only its lower triangle is read), row-major, by Cholesky ``a = L L^T`` and ``a^-1 = W^T W``
    with ``W = L^-1``; None when a pivot is not positive. Unrolled for the same reason as :func:`compile_servo`:
    it runs once a tick in the fast mode, where numpy's inverse of a 6x6 took 41 us a call, this 7 us."""
    lines = ["def spd_inverse(a):",
             "    " + ", ".join(f"a{i}{j}" for i in range(n) for j in range(n)) + " = a"]
    for j in range(n):
        lines.append(f"    s = a{j}{j}" + "".join(f" - l{j}{m} * l{j}{m}" for m in range(j)))
        lines += ["    if not s > 0.0:", "        return None", f"    l{j}{j} = sqrt(s)", f"    r{j} = 1.0 / l{j}{j}"]
        for i in range(j + 1, n):
            lines.append(f"    l{i}{j} = (a{i}{j}" + "".join(f" - l{i}{m} * l{j}{m}" for m in range(j)) + f") * r{j}")
    for i in range(n):
        lines.append(f"    w{i}{i} = r{i}")
        for j in range(i):
            lines.append(f"    w{i}{j} = -(" + " + ".join(f"l{i}{m} * w{m}{j}" for m in range(j, i)) + f") * r{i}")
    for i in range(n):
        for j in range(i, n):
            lines.append(f"    g{i}{j} = " + " + ".join(f"w{m}{i} * w{m}{j}" for m in range(j, n)))
    lines.append("    return (" + ", ".join(f"g{min(i, j)}{max(i, j)}" for i in range(n) for j in range(n)) + ")")
    return "\n".join(lines) + "\n"


_ns: dict = {"sqrt": math.sqrt}
exec(compile(_spd_inverse_source(), "<twin.servo.spd_inverse>", "exec"), _ns)  # noqa: S102 - numbers-only source
spd_inverse = _ns["spd_inverse"]


def implicit_gain(M, k, h: float) -> tuple:
    """``(M + h diag(k))^-1`` row-major (36 numbers): see :func:`implicit_torque`. ``M`` is a mass matrix and
    ``k >= 0``, so the matrix is symmetric positive definite (:func:`spd_inverse`); numpy's inverse is the
    fallback should a pivot not be positive."""
    a = [float(x) for x in M]
    for i in range(6):
        a[7 * i] += h * float(k[i])
    g = spd_inverse(a)
    if g is None:
        return tuple(np.linalg.inv(np.array(a).reshape(6, 6)).ravel().tolist())
    return g


def implicit_torque(t, k, v, v_prev, tau_prev, M, h: float):
    """The fast mode's torque, on arrays: the formula's torques ``t`` at the step's start, taken instead at its
    end speed.

    The explicit formula holds its torque over the step; with ``k`` its damping (``-d tau / d qd`` per joint),
    ``M`` the arm's mass matrix and ``h`` the step, that is stable only while ``h k`` is small against the
    joint's inertia as the other joints leave it (at 2 ms the elbow's ratio is 2.4, past the limit of 2).
    Here the torque is the formula at the step's end speed, ``tau = t - k dv``, where the engine will make
    ``M dv = h (tau + g)`` and the load ``g`` (gravity, contacts, the carried block) is read from the last
    step, ``g = M (v - v_prev) / h - tau_prev``; so

        dv  = (M + h diag(k))^-1 (h (t - tau_prev) + M (v - v_prev))
        tau = t - k dv

    At rest and in steady motion ``tau = t`` (no bias); only the damping's response to a speed change is
    taken implicitly.
    """
    t, k, v, v_prev, tau_prev = (np.asarray(x, dtype=float) for x in (t, k, v, v_prev, tau_prev))
    m = np.asarray(M, dtype=float).reshape(6, 6)
    dv = np.linalg.solve(m + h * np.diag(k), h * (t - tau_prev) + m @ (v - v_prev))  # numpy's, not the compiled one's
    return t - k * dv


def _implicit_lines(h: float) -> list:
    """The unrolled :func:`implicit_torque` (``t<j>``, ``k<j>`` of this step; ``p<j>``, ``r<j>``: the last
    step's speeds and torques; ``m<ik>``: the mass matrix; ``(M + h diag(k))^-1`` cached per set of slopes)."""
    lines = ["        if first:",
             "            first = False",
             "            r0, r1, r2, r3, r4, r5 = t0, t1, t2, t3, t4, t5",
             "        else:",
             "            key = (k0, k1, k2, k3, k4, k5)",
             "            if key != gkey:  # the slopes changed (a clip): the gain for them, computed once a tick",
             "                gkey = key",
             "                G = cache.get(key)",
             "                if G is None:",
             "                    G = cache[key] = wfor(M, key)",
             "                " + ", ".join(f"w{i}{k}" for i in range(6) for k in range(6)) + " = G",
             "            " + ", ".join(f"e{i}" for i in range(6)) + " = " + ", ".join(f"v{i} - p{i}" for i in range(6))]
    for i in range(6):
        mv = " + ".join(f"m{i}{k} * e{k}" for k in range(6))
        lines.append(f"            y{i} = {h!r} * (t{i} - r{i}) + {mv}")
    for i in range(6):
        lines.append(f"            r{i} = t{i} - k{i} * (" + " + ".join(f"w{i}{k} * y{k}" for k in range(6)) + ")")
    lines.append("        p0, p1, p2, p3, p4, p5 = v0, v1, v2, v3, v4, v5")
    return lines


def _ideal_run(tau_max, physics_step):
    """The ``ideal`` model's ``run`` (same signature as :func:`compile_servo`'s; ``mode`` must be
    PyBullet's POSITION_CONTROL, which ``run.position_control`` asks for)."""
    force = [float(f) for f in tau_max]
    last = []  # the previous tick's command, from which this tick's is reached

    def run(n, st, qc, get, setm, step, arm, idx, mode, cid):
        q0 = last[0] if last else [s[0] for s in st]
        dq = [c - a for a, c in zip(q0, qc)]
        rate = [d / (n * physics_step) for d in dq]  # rad/s
        sat = 0
        for i in range(1, n + 1):
            setm(arm, idx, mode, targetPositions=[a + d * i / n for a, d in zip(q0, dq)],
                 targetVelocities=rate, forces=force, positionGains=[1.0] * 6, velocityGains=[1.0] * 6,
                 physicsClientId=cid)
            step(physicsClientId=cid)
            st = get(arm, idx, physicsClientId=cid)
            for j in range(6):
                if abs(st[j][3]) >= force[j] * (1.0 - 1e-9):
                    sat |= 1 << j
        last[:] = [list(qc)]
        return st, [s[3] for s in st], sat

    run.reset = last.clear  # the next tick starts from where the joints are (after a stop)
    run.source = "ideal: PyBullet's position motor on the command, interpolated across the tick"
    run.gear = []
    run.position_control = True
    return run
