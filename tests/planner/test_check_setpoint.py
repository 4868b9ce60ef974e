"""check_setpoint: the fast path (six float64 inside the limits, compared as Python floats) and the full
check agree on every edge: the tolerance, NaN, a wrong shape or type. setpoint_list (what the serial link packs)
is the same check, as a list."""
import numpy as np
import pytest

from planner import DEFAULT_ARM, InputError
from planner.robot import check_setpoint, setpoint_list

ARM = DEFAULT_ARM


def test_a_setpoint_inside_the_limits_is_returned_as_it_is():
    q = (ARM.q_min + ARM.q_max) / 2
    assert check_setpoint(ARM, q) is q
    for edge in (ARM.q_min - 0.9e-9, ARM.q_max + 0.9e-9):  # within the 1e-9 rad tolerance
        assert check_setpoint(ARM, edge) is edge


@pytest.mark.parametrize("j", range(6))
@pytest.mark.parametrize("side", ["low", "high"])
def test_one_joint_past_its_limit_is_refused_naming_it(j, side):
    q = (ARM.q_min + ARM.q_max) / 2
    q[j] = ARM.q_min[j] - 2e-9 if side == "low" else ARM.q_max[j] + 2e-9
    with pytest.raises(InputError, match=f"joint{j + 1} = .* is outside"):
        check_setpoint(ARM, q)


def test_nan_inf_a_wrong_shape_and_a_list_take_the_full_check():
    mid = (ARM.q_min + ARM.q_max) / 2
    for bad in (np.nan, np.inf):
        q = mid.copy()
        q[3] = bad
        with pytest.raises(InputError, match="finite"):
            check_setpoint(ARM, q)
    with pytest.raises(InputError, match="shape"):
        check_setpoint(ARM, mid[:5])
    out = check_setpoint(ARM, mid.tolist())  # a list inside the limits: an array of it
    assert isinstance(out, np.ndarray) and out.tolist() == mid.tolist()
    assert check_setpoint(ARM, mid.astype(np.float32)).dtype == np.float64


def test_setpoint_list_is_the_checked_setpoint_as_python_floats_and_refuses_what_check_setpoint_refuses():
    mid = (ARM.q_min + ARM.q_max) / 2
    for q in (mid, ARM.q_min - 0.9e-9, ARM.q_max + 0.9e-9, mid.tolist(), mid.astype(np.float32)):
        got = setpoint_list(ARM, q)
        assert type(got) is list and all(type(v) is float for v in got)
        assert got == check_setpoint(ARM, q).tolist()
    past = mid.copy()
    past[4] = ARM.q_max[4] + 2e-9
    nan = mid.copy()
    nan[0] = np.nan
    for bad, words in ((past, "joint5 = .* is outside"), (nan, "finite"), (mid[:5], "shape"), ("x" * 6, "numbers")):
        with pytest.raises(InputError, match=words):
            setpoint_list(ARM, bad)
