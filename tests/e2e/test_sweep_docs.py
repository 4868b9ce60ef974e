"""The shipped joint_torque_sag sweep, run whole on the twin, prints what docs/sweeps.md shows and finds what
the README says it finds: the docs' example is its output, not a copy that can go stale."""
import json
import re

import pytest

from helpers import ROOT
from scenarios.cli.main import main

_BLOCK = re.compile(r"The shipped `joint_torque_sag`.*?```\n(.*?)```", re.S)


@pytest.mark.slow
def test_the_shipped_torque_sweep_prints_the_docs_example_and_finds_the_readmes_boundary(tmp_path, capsys):
    assert main(["sweep", "joint_torque_sag", "--out", str(tmp_path / "out"), "--no-plots", "--workers", "2"]) == 0
    printed = capsys.readouterr().out.splitlines()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())

    docs = (ROOT / "docs" / "sweeps.md").read_text(encoding="utf-8")
    shown = [line for line in _BLOCK.search(docs).group(1).splitlines() if line.strip() != "..."]
    assert len(shown) >= 4
    missing = [line for line in shown if line not in printed]
    assert not missing, f"docs/sweeps.md shows lines the sweep does not print: {missing}"

    n = summary["counts"]["runs"]
    assert summary["counts"]["done"] == n and summary["counts"]["error"] == 0
    readme = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())  # as one line: prose wraps
    assert f"joint 3 torque limits ({n} twin runs)" in readme
    assert f"`lift_sag_fixed`, {n} twin runs)" in " ".join(docs.split())
    # "joint 3 passes at 1.25 N m and above and fails at 1.0 N m and below", for every joint 2 limit
    assert "joint 3 passes at 1.25 N m and above and fails at 1.0 N m and below" in readme
    along3 = next(a for a in summary["boundary"]["along"] if a["axis"] == "profile.joint3.tau_max")
    assert {(g["fails_at"], g["passes_from"]) for g in along3["groups"]} == {(1.0, 1.25)}
    assert summary["boundary"]["monotonic"]
