"""CI runs the whole scenario library on the twin: every failure reproduced, every fix holds."""
import pytest

from scenarios.runner import run_scenario
from scenarios.schema import library, load_scenario

pytestmark = pytest.mark.slow

NAMES = [n for n, _ in library()]


def test_every_seed_failure_has_its_fixed_counterpart():
    failures = {"lift_sag_no_lay": "lift_sag_fixed", "drag_no_lift": "drag_fixed",
                "rest_to_rest_line": "rest_to_rest_line_fixed", "loose_pick": "loose_pick_fixed"}
    for bad, good in failures.items():
        assert bad in NAMES and good in NAMES
        assert load_scenario(good).chain[-2].stem == bad, f"{good} should be a small diff of {bad}"
    assert "seed_fixed" in NAMES


@pytest.mark.parametrize("name", NAMES)
def test_library_scenario_meets_its_expectations_on_the_twin(name, tmp_path):
    scn = load_scenario(name)
    assert scn.expect, f"{name} has no [expect]: it could not fail"
    out = run_scenario(scn, out=tmp_path, progress=False, plots=False)
    failed = [f"{e.expectation} (actual {e.actual})" for e in out.expectations if e.passed is False]
    assert out.fault is None, out.fault
    assert not [e for e in out.expectations if e.skipped], "the twin measures every library metric"
    assert out.passed, f"{name}: {failed}"
