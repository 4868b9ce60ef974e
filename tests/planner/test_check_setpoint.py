"""check_setpoint: the fast path (six float64 inside the limits, compared as Python floats) and the full
check agree on every edge: the tolerance, NaN, a wrong shape or type."""
import numpy as np
import pytest

from planner import DEFAULT_ARM, InputError
from planner.robot import check_setpoint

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
