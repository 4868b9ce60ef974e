"""The joint servos, compiled for the hot path.

Per joint and physics step::

    e   = q_cmd - q              (less the deadband: 0 inside +-deadband)
    u   = clip(kp e - kd qd, -tau_max, +tau_max)                 # servo output
    tau = u - viscous qd - coulomb qd / max(|qd|, QD_EPS)        # plus joint friction

:func:`servo_reference` is that formula on arrays, for tests and readers.
:func:`compile_servo` returns a function that runs ``n`` physics steps with
the formula unrolled over the six joints and the profile's numbers written
in as constants (no loops, no per-joint tuples), because the loop runs at
the physics rate (1 kHz) in Python and is most of the twin's own cost.
"""
from __future__ import annotations

import numpy as np

#: Below this speed (rad/s) Coulomb friction is linear in speed (regularised, no chatter at rest).
QD_EPS = 0.01


def servo_reference(q, qd, q_cmd, kp, kd, tau_max, coulomb, viscous, deadband):
    """``(tau, u, saturated)`` for arrays of shape ``(6,)`` (see the module docstring)."""
    q, qd, q_cmd = (np.asarray(x, dtype=float) for x in (q, qd, q_cmd))
    e = q_cmd - q
    db = np.asarray(deadband, dtype=float)
    e = np.where(e > db, e - db, np.where(e < -db, e + db, 0.0))
    raw = np.asarray(kp) * e - np.asarray(kd) * qd
    tm = np.asarray(tau_max)
    u = np.clip(raw, -tm, tm)
    tau = u - np.asarray(viscous) * qd - np.asarray(coulomb) * qd / np.maximum(np.abs(qd), QD_EPS)
    return tau, u, np.abs(raw) > tm


def compile_servo(kp, kd, tau_max, coulomb, viscous, deadband):
    """A function ``run(n, st, qc, get, setm, step, arm, idx, mode, cid) -> (st, u, satmask)``.

    ``st``: the last ``getJointStates`` result; ``qc``: six commanded angles.
    Each of the ``n`` steps computes the torques, applies them with ``setm``
    (``setJointMotorControlArray`` in ``mode``), steps and reads the joints
    again. ``u`` is the servo output of the last step, ``satmask`` has bit
    ``j`` set if joint ``j`` hit its torque limit on any step.
    """
    f = repr
    lines = ["def run(n, st, qc, get, setm, step, arm, idx, mode, cid):",
             "    c0, c1, c2, c3, c4, c5 = qc",
             "    sat = 0",
             "    for _ in range(n):",
             "        (q0, v0, _, _), (q1, v1, _, _), (q2, v2, _, _), (q3, v3, _, _), (q4, v4, _, _), (q5, v5, _, _) = st"]
    for j in range(6):
        e = f"(c{j} - q{j})"
        if deadband[j] > 0:
            d = f(float(deadband[j]))
            lines.append(f"        e{j} = c{j} - q{j}")
            lines.append(f"        e{j} = e{j} - {d} if e{j} > {d} else (e{j} + {d} if e{j} < -{d} else 0.0)")
            e = f"e{j}"
        lines.append(f"        u{j} = {f(float(kp[j]))} * {e} - {f(float(kd[j]))} * v{j}")
        m = f(float(tau_max[j]))
        lines.append(f"        if u{j} > {m}:")
        lines.append(f"            u{j} = {m}")
        lines.append(f"            sat |= {1 << j}")
        lines.append(f"        elif u{j} < -{m}:")
        lines.append(f"            u{j} = -{m}")
        lines.append(f"            sat |= {1 << j}")
        t = f"u{j}"
        if viscous[j] > 0:
            t += f" - {f(float(viscous[j]))} * v{j}"
        if coulomb[j] > 0:
            lines.append(f"        a{j} = v{j} if v{j} > {QD_EPS!r} else (-v{j} if v{j} < -{QD_EPS!r} else {QD_EPS!r})")
            t += f" - {f(float(coulomb[j]))} * v{j} / a{j}"
        lines.append(f"        t{j} = {t}")
    lines += ["        setm(arm, idx, mode, forces=[t0, t1, t2, t3, t4, t5], physicsClientId=cid)",
              "        step(physicsClientId=cid)",
              "        st = get(arm, idx, physicsClientId=cid)",
              "    return st, [u0, u1, u2, u3, u4, u5], sat"]
    src = "\n".join(lines) + "\n"
    ns: dict = {}
    exec(compile(src, "<twin.servo>", "exec"), ns)  # noqa: S102 - our own generated, numbers-only source
    run = ns["run"]
    run.source = src
    return run
