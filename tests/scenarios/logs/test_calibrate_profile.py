"""The fitted profile as written by rig calibrate: TOML (tomli-w) that the twin reads back value for value."""
import math

from pytest import approx as pytest_approx

from scenarios.logs.calibrate_params import parse_params
from scenarios.logs.calibrate_profile import profile_with, write_profile
from twin import load_profile


def test_a_written_profile_reads_back_value_for_value(tmp_path):
    base = load_profile("weak")
    params = parse_params("kp2,tau_max3,offset_z", base, None)
    d = profile_with(base, params, [123.456, 1.25, 4.5], latency_ticks=3)
    d["description"] = 'fitted to "a log" by rig calibrate'  # quotes survive
    path = write_profile(d, tmp_path / "fitted.toml", header="fitted by rig calibrate\nsecond line")
    text = path.read_text()
    assert text.startswith("# fitted by rig calibrate\n# second line\n")
    back = load_profile(path)
    assert back.to_dict() == d
    assert back.servo.kp[1] == 123.456 and back.servo.tau_max[2] == 1.25
    assert back.suction.offset_mm[2] == 4.5 and back.feedback.latency_ticks == 3


def test_a_field_that_is_not_set_is_left_out_not_written_as_a_string(tmp_path):
    d = load_profile("nominal").to_dict()
    d["servo"]["tau_ref"] = None  # "unset": the profile's default
    path = write_profile(d, tmp_path / "p.toml")
    assert "tau_ref" not in path.read_text() and "None" not in path.read_text()
    back = load_profile(path).to_dict()
    assert back["servo"]["kp"] == d["servo"]["kp"] and not math.isnan(back["servo"]["kp"][0])


def _constants(d):
    from twin.servo import motor_constants

    sv = d["servo"]
    return motor_constants(sv["kp"], sv["kd"], sv["tau_max"], sv.get("tau_ref"), None, sv.get("no_load_speed"))


def test_lifting_the_limits_moves_only_the_clip_of_the_motor_model():
    """The demand replay: tau_max raised tenfold on joints 2 and 3, stiffness, damping and back-EMF kept."""
    from scenarios.logs.calibrate_fit import lift_limits

    for name in ("nominal", "weak"):  # tau_ref unset (it follows tau_max), and set
        base = load_profile(name)
        params = parse_params("tau_max2,tau_max3,kp2", base, None)
        start = profile_with(base, [], [])
        raised = profile_with(base, params, [10 * base.servo.tau_max[1], 10 * base.servo.tau_max[2], base.servo.kp[1]])
        a, b = _constants(start), _constants(lift_limits(start, raised, params))
        for j in range(6):
            # the duty per radian times the torque per duty (the stiffness), the damping and the back-EMF slope
            assert b["gp"][j] * b["S"][j] == pytest_approx(a["gp"][j] * a["S"][j])
            assert b["gd"][j] * b["S"][j] == pytest_approx(a["gd"][j] * a["S"][j])
            assert b["B"][j] == pytest_approx(a["B"][j]), (name, j)
        assert b["S"][1] == pytest_approx(10 * a["S"][1]) and b["S"][0] == a["S"][0]
        # raised alone (without lift_limits) the motor model would brake every move ten times harder
        assert _constants(raised)["B"][1] == pytest_approx(10 * a["B"][1])
