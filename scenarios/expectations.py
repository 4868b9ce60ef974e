"""A scenario's ``[expect]``: ``metric = "<= 2"``, ``"== 0"``, ``">= 10"``, ``"in [10, 20]"``, or true/false,
parsed into :class:`Expectation` lines that say whether a measured value holds."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

OPS = {"<=": lambda a, b: a <= b, "<": lambda a, b: a < b, ">=": lambda a, b: a >= b,
       ">": lambda a, b: a > b, "==": lambda a, b: a == b, "!=": lambda a, b: a != b}
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_EXPR = re.compile(rf"^\s*(<=|>=|==|!=|<|>)\s*({_NUM})\s*$")
_RANGE = re.compile(rf"^\s*in\s*\[\s*({_NUM})\s*,\s*({_NUM})\s*\]\s*$")


@dataclass(frozen=True)
class Expectation:
    """One ``[expect]`` line: ``metric op value`` (or a flag that must be true/false)."""

    metric: str
    op: str  # one of OPS, or "in" with value (low, high), both inclusive
    value: float | bool | tuple
    source: str = ""

    def holds(self, actual) -> bool:
        if isinstance(self.value, bool):
            return bool(actual) == self.value
        if actual is None or (isinstance(actual, float) and math.isnan(actual)):
            return False
        if self.op == "in":
            return self.value[0] <= float(actual) <= self.value[1]
        return OPS[self.op](float(actual), float(self.value))

    def __str__(self) -> str:
        if isinstance(self.value, bool):
            return f"{self.metric} is {str(self.value).lower()}"
        if self.op == "in":
            return f"{self.metric} in [{self.value[0]:g}, {self.value[1]:g}]"
        return f"{self.metric} {self.op} {self.value:g}"


def parse_expectations(e: dict, err) -> list[Expectation]:
    out = []
    for k, v in e.items():
        key = f"expect.{k}"
        if isinstance(v, bool):
            out.append(Expectation(k, "==", v, key))
            continue
        if isinstance(v, (int, float)):
            out.append(Expectation(k, "==", float(v), key))
            continue
        if not isinstance(v, str):
            raise err(key, f"expected a bound like \"<= 2\" or true/false, got {v!r}")
        r = _RANGE.match(v)
        if r:
            lo, hi = float(r.group(1)), float(r.group(2))
            if lo > hi:
                raise err(key, f"range [{lo:g}, {hi:g}] is empty: the low end is above the high end")
            out.append(Expectation(k, "in", (lo, hi), key))
            continue
        m = _EXPR.match(v)
        if not m:
            raise err(key, f"expected a bound like \"<= 2\", \">= 10\", \"== 0\" or \"in [10, 20]\" "
                           f"(operators {', '.join(OPS)}), got {v!r}")
        out.append(Expectation(k, m.group(1), float(m.group(2)), key))
    return out
