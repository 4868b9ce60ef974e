"""What CI reads: `rig run --junit` writes the expectations as test cases; `rig check` refuses unknown
[expect] names the way `rig run` does."""
import xml.etree.ElementTree as ET

from helpers import rig


def test_run_junit_has_a_case_per_expectation_failed_skipped_and_passed(tmp_path):
    scn = tmp_path / "s.toml"
    scn.write_text('extends = "rest_to_rest_line_fixed"\nname = "junit_demo"\n[expect]\n'
                   'line_speed_ratio_min = "> 0.5"\nduration_s = "< 1"\nwall_contact_ticks = "== 0"\n')
    r = rig("run", scn, "--backend", "kinematic", "--out", tmp_path / "run", "--no-plots", "--quiet",
            "--junit", tmp_path / "junit.xml")
    assert r.returncode == 1, r.stdout + r.stderr  # duration_s < 1 fails
    root = ET.parse(tmp_path / "junit.xml").getroot()
    cases = {c.get("name"): c for c in root.iter("testcase")}
    assert cases["line_speed_ratio_min > 0.5"].find("failure") is None
    assert cases["line_speed_ratio_min > 0.5"].find("skipped") is None
    assert "actual" in cases["duration_s < 1"].find("failure").get("message")
    assert "not measured by the kinematic backend" in cases["wall_contact_ticks == 0"].find("skipped").get("message")
    assert cases["robot fault"].find("error") is None
    suite = root.find("testsuite")
    assert (suite.get("tests"), suite.get("failures"), suite.get("skipped"), suite.get("errors")) == ("4", "1", "1", "0")


def test_check_refuses_an_expect_name_no_backend_measures(tmp_path):
    scn = tmp_path / "typo.toml"
    scn.write_text('extends = "seed_fixed"\nname = "typo"\n[expect]\nsag_mm_steady_mx = "<= 2"\n')
    r = rig("check", scn)
    assert r.returncode == 2 and "sag_mm_steady_mx" in r.stderr and "sag_mm_steady_max" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert rig("check", "seed_fixed").returncode == 0


def test_run_junit_carries_the_gate_s_findings_where_the_scenario_expects_smooth(tmp_path):
    """The stop at A and B, expected smooth: the gate's failing checks are test cases naming the segment."""
    scn = tmp_path / "s.toml"
    scn.write_text('extends = "rest_to_rest_line"\nname = "expects_smooth"\n'
                   '[expect]\nsmooth = true\n')
    r = rig("run", scn, "--backend", "kinematic", "--out", tmp_path / "run", "--no-plots", "--quiet",
            "--junit", tmp_path / "junit.xml")
    assert r.returncode == 1, r.stdout + r.stderr
    root = ET.parse(tmp_path / "junit.xml").getroot()
    suites = {s.get("name"): s for s in root.iter("testsuite")}
    gate = suites["rig.expects_smooth.kinematic.gate.commanded"]
    failed = [c for c in gate.iter("testcase") if c.find("failure") is not None]
    assert failed and all(c.get("classname").endswith(".stall") for c in failed)
    assert any(c.get("name") == "block 1: A=>B" for c in failed)
    assert int(root.get("failures")) == sum(int(s.get("failures")) for s in suites.values()) > 1
    # the same plan as a failure scenario (smooth = false): its reproduced failure is not a CI failure
    stops = tmp_path / "stops.toml"
    stops.write_text('extends = "rest_to_rest_line"\nname = "stops"\nreproduces = "the stop at A and B"\n'
                     '[expect]\nsmooth = false\n')
    r = rig("run", stops, "--backend", "kinematic", "--out", tmp_path / "rr", "--no-plots",
            "--quiet", "--junit", tmp_path / "rr.xml")
    assert r.returncode == 0 and "REPRODUCED" in r.stdout, r.stdout + r.stderr
    rr = ET.parse(tmp_path / "rr.xml").getroot()
    assert rr.get("failures") == "0" and len(list(rr.iter("testsuite"))) == 1


def test_a_run_whose_port_does_not_open_replaces_the_earlier_run_so_check_fails_with_why(tmp_path):
    """docs/log-format.md: the folder holds the latest attempt; a CI gate must never pass on the run before it."""
    d = tmp_path / "run"
    assert rig("run", "--backend", "kinematic", "--out", d, "--no-plots", "--quiet").returncode == 0
    assert rig("check", d).returncode == 0  # the earlier run passes its gate
    port = tmp_path / "ttyUSB-unplugged"
    r = rig("run", "--backend", "serial", "--port", port, "--out", d, "--quiet")
    assert r.returncode == 2 and "cannot open the port" in r.stderr, r.stderr
    r = rig("check", d)
    assert r.returncode == 1 and "incomplete log with no rows" in r.stdout, r.stdout + r.stderr
    assert f"{port}: cannot open the port" in r.stdout, r.stdout
