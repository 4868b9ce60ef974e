"""The conventions a Python CLI user expects: --version, python -m, shell completion from the parser."""
import subprocess
import sys

import pytest

from helpers import ROOT, rig
from planner import __version__


def test_version_and_python_m_are_rig():
    r = rig("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"rig {__version__}"
    m = subprocess.run([sys.executable, "-m", "scenarios", "--version"], capture_output=True, text=True, cwd=ROOT)
    assert m.returncode == 0 and m.stdout == r.stdout
    # the same parser: the same help, and the same exit code for bad input
    h1 = subprocess.run([sys.executable, "-m", "scenarios", "plan", "--help"], capture_output=True, text=True,
                        cwd=ROOT)
    assert h1.stdout == rig("plan", "--help").stdout
    bad = subprocess.run([sys.executable, "-m", "scenarios", "run", "no_such_scenario"], capture_output=True,
                         text=True, cwd=ROOT)
    assert bad.returncode == 2 and bad.stderr.startswith("rig: error:") and "Traceback" not in bad.stderr


def test_completion_is_generated_from_the_parser(capsys):
    pytest.importorskip("shtab")
    from scenarios.cli.main import build_parser, main

    commands = build_parser()._subparsers._group_actions[0].choices
    assert main(["completion", "bash"]) == 0
    bash = capsys.readouterr().out
    for name in commands:  # every subcommand of the parser, and their options
        assert name in bash, name
    assert "--mcap" in bash and "--tolerance" in bash
    assert main(["completion", "zsh"]) == 0
    assert "#compdef rig" in capsys.readouterr().out
