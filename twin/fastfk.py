"""Suction-point position and approach axis of one joint vector, lean enough for every control tick.

``planner.kinematics.fk`` is batched and validates its input (tens of
microseconds for one vector); per tick the twin needs only the cup point
and its z axis for one commanded joint vector, so :class:`FastFK` chains the
six standard-DH transforms ``Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``
in plain floats (a few microseconds). Tests check it against the planner's FK.
"""
from __future__ import annotations

import math

from planner.arm import ArmModel


class FastFK:
    """``FastFK(arm)(q)`` -> ``(x, y, z, zx, zy, zz)``: cup point (m) and cup z axis, for six floats ``q``."""

    def __init__(self, arm: ArmModel):
        self._dh = [(float(a), float(d), math.cos(al), math.sin(al), float(o))
                    for a, d, al, o in zip(arm.a, arm.d, arm.alpha, arm.offset)]

    def __call__(self, q) -> tuple:
        cos, sin = math.cos, math.sin
        r00 = r11 = r22 = 1.0
        r01 = r02 = r10 = r12 = r20 = r21 = 0.0
        px = py = pz = 0.0
        for (a, d, ca, sa, o), qi in zip(self._dh, q):
            t = qi + o
            c, s = cos(t), sin(t)
            # local transform rows: [c, -s ca, s sa, a c], [s, c ca, -c sa, a s], [0, sa, ca, d]
            l01, l02, l03 = -s * ca, s * sa, a * c
            l11, l12, l13 = c * ca, -c * sa, a * s
            px, py, pz = (r00 * l03 + r01 * l13 + r02 * d + px, r10 * l03 + r11 * l13 + r12 * d + py,
                          r20 * l03 + r21 * l13 + r22 * d + pz)
            r00, r01, r02 = r00 * c + r01 * s, r00 * l01 + r01 * l11 + r02 * sa, r00 * l02 + r01 * l12 + r02 * ca
            r10, r11, r12 = r10 * c + r11 * s, r10 * l01 + r11 * l11 + r12 * sa, r10 * l02 + r11 * l12 + r12 * ca
            r20, r21, r22 = r20 * c + r21 * s, r20 * l01 + r21 * l11 + r22 * sa, r20 * l02 + r21 * l12 + r22 * ca
        return px, py, pz, r02, r12, r22
