"""Suction-point position and approach axis of one joint vector, lean enough for every control tick.

``planner.kinematics.fk`` is batched and validates its input (tens of
microseconds for one vector); per tick the twin needs only the cup point
and its z axis for one commanded joint vector. :class:`FastFK` chains the
six standard-DH transforms ``Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``
in plain floats, written out as straight-line source with the arm's numbers
in it (as :func:`twin.servo.compile_servo` does for the servo): no loop, and
no term whose factor is an exact 0 (``a_i`` or ``d_i``) or whose matrix is the
identity (the base). Those terms add or multiply exact zeros and ones, so
the result is the loop's bit for bit (:func:`chained`, which tests compare it
with, and with the planner's FK).
"""
from __future__ import annotations

import math
import re

from planner.arm import ArmModel


def _dh(arm: ArmModel) -> list:
    """Per joint ``(a, d, cos alpha, sin alpha, offset)`` as floats."""
    return [(float(a), float(d), math.cos(al), math.sin(al), float(o))
            for a, d, al, o in zip(arm.a, arm.d, arm.alpha, arm.offset)]


def chained(arm: ArmModel, q) -> tuple:
    """The reference: the six transforms multiplied in a loop, ``(x, y, z, zx, zy, zz)``."""
    r00 = r11 = r22 = 1.0
    r01 = r02 = r10 = r12 = r20 = r21 = 0.0
    px = py = pz = 0.0
    for (a, d, ca, sa, o), qi in zip(_dh(arm), q):
        t = qi + o
        c, s = math.cos(t), math.sin(t)
        # local transform rows: [c, -s ca, s sa, a c], [s, c ca, -c sa, a s], [0, sa, ca, d]
        l01, l02, l03 = -s * ca, s * sa, a * c
        l11, l12, l13 = c * ca, -c * sa, a * s
        px, py, pz = (r00 * l03 + r01 * l13 + r02 * d + px, r10 * l03 + r11 * l13 + r12 * d + py,
                      r20 * l03 + r21 * l13 + r22 * d + pz)
        r00, r01, r02 = r00 * c + r01 * s, r00 * l01 + r01 * l11 + r02 * sa, r00 * l02 + r01 * l12 + r02 * ca
        r10, r11, r12 = r10 * c + r11 * s, r10 * l01 + r11 * l11 + r12 * sa, r10 * l02 + r11 * l12 + r12 * ca
        r20, r21, r22 = r20 * c + r21 * s, r20 * l01 + r21 * l11 + r22 * sa, r20 * l02 + r21 * l12 + r22 * ca
    return px, py, pz, r02, r12, r22


def _scaled(x: str, k: float) -> str | None:
    """Source of ``x * k``: None for an exact 0 (the term drops out of its sum), ``x`` or ``-x`` for 1 and -1."""
    if k == 0.0:
        return None
    if k in (1.0, -1.0):
        return x if k == 1.0 else (x[1:] if x.startswith("-") else f"-{x}")
    return f"{x} * {k!r}"


def _sum(terms) -> str:
    """The terms that are there, added left to right as the loop adds them ("0.0" for none)."""
    terms = [t for t in terms if t is not None]
    return " + ".join(terms) if terms else "0.0"


def _with_angle(i: int, o: float, body: list) -> list:
    """Joint ``i``'s lines ``body``, after the cosine and sine of its angle where they use them."""
    words = set(re.findall(r"\w+", " ".join(body)))
    t = f"q{i} + {o!r}" if o else f"q{i}"
    return [f"    {x} = {fn}({t})" for x, fn in (("c", "cos"), ("s", "sin")) if x in words] + body


def _source(dh: list) -> str:
    """Straight-line source of ``fk(q)`` for the DH rows ``dh``: :func:`chained`'s arithmetic, less the terms
    that are exact zeros (an ``a``, ``d``, ``cos alpha`` or ``sin alpha`` of 0, the base's rotation and position)
    and the products with an exact 1, and only the z axis of the last joint's rotation (all it returns)."""
    n = len(dh)
    lines = ["def fk(q):", "    " + "".join(f"q{i}, " for i in range(n)) + "= q"]
    for i, (a, d, ca, sa, o) in enumerate(dh):
        body = []
        # the local rotation's columns 1 and 2 (column 0 is c, s, 0) and its translation, each None where 0
        l01, l02, l11, l12 = _scaled("-s", ca), _scaled("s", sa), _scaled("c", ca), _scaled("-c", sa)
        l03, l13 = _scaled("c", a), _scaled("s", a)
        if i == 0:  # the base frame is the identity at the origin: the arm starts from joint 1's own transform
            body += [f"    px, py, pz = {l03 or '0.0'}, {l13 or '0.0'}, {d!r}",
                     f"    r00, r01, r02 = c, {l01 or '0.0'}, {l02 or '0.0'}",
                     f"    r10, r11, r12 = s, {l11 or '0.0'}, {l12 or '0.0'}",
                     f"    r20, r21, r22 = 0.0, {sa!r}, {ca!r}"]
            lines += _with_angle(i, o, body)
            continue
        named = []
        for name, x in (("l01", l01), ("l02", l02), ("l11", l11), ("l12", l12), ("l03", l03), ("l13", l13)):
            if x is not None and x not in ("c", "s", "-c", "-s"):
                named.append((name, x))
        body += [f"    {name} = {x}" for name, x in named]
        names = {name for name, _ in named}

        def v(name, x):
            return None if x is None else (name if name in names else x)

        l01, l02, l11, l12, l03, l13 = (v("l01", l01), v("l02", l02), v("l11", l11), v("l12", l12), v("l03", l03),
                                        v("l13", l13))
        pos = [_sum([l03 and f"r{r}0 * {l03}", l13 and f"r{r}1 * {l13}", _scaled(f"r{r}2", d), f"p{'xyz'[r]}"])
               for r in range(3)]
        body.append(f"    px, py, pz = {pos[0]}, {pos[1]}, {pos[2]}")
        for r in range(3):
            col2 = _sum([l02 and f"r{r}0 * {l02}", l12 and f"r{r}1 * {l12}", _scaled(f"r{r}2", ca)])
            if i == n - 1:  # the last joint: only the cup's z axis is returned (unchanged by a turn about it)
                if col2 != f"r{r}2":
                    body.append(f"    r{r}2 = {col2}")
                continue
            col1 = _sum([l01 and f"r{r}0 * {l01}", l11 and f"r{r}1 * {l11}", _scaled(f"r{r}2", sa)])
            body.append(f"    r{r}0, r{r}1, r{r}2 = r{r}0 * c + r{r}1 * s, {col1}, {col2}")
        lines += _with_angle(i, o, body)
    lines.append("    return px, py, pz, r02, r12, r22")
    return "\n".join(lines) + "\n"


class FastFK:
    """``FastFK(arm)(q)`` -> ``(x, y, z, zx, zy, zz)``: cup point (m) and cup z axis, for six floats ``q``."""

    def __init__(self, arm: ArmModel):
        self.source = _source(_dh(arm))
        ns: dict = {"cos": math.cos, "sin": math.sin}
        exec(compile(self.source, "<twin.fastfk>", "exec"), ns)  # noqa: S102 - our own generated, numbers-only source
        self._fk = ns["fk"]

    def __call__(self, q) -> tuple:
        return self._fk(q)
