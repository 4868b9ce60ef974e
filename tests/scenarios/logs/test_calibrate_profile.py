"""The fitted profile as written by rig calibrate: TOML (tomli-w) that the twin reads back value for value."""
import math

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
