"""planner/ imports numpy and the standard library only; arrows point one way."""
import ast
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]


def imports_of(pkg):
    found = {}
    for path in (ROOT / pkg).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for n in names:
                found.setdefault(n.split(".")[0], []).append(path.name)
    return found


def test_planner_imports_numpy_and_stdlib_only():
    allowed = set(sys.stdlib_module_names) | {"numpy", "planner"}
    bad = {m: f for m, f in imports_of("planner").items() if m not in allowed}
    assert not bad, f"planner/ imports more than numpy and the standard library: {bad}"


def test_importing_planner_loads_no_simulator_or_serial():
    code = ("import sys, planner, planner.statemachine; "
            "print(sorted(m for m in ('pybullet', 'serial', 'pandas', 'matplotlib', 'twin', 'hardware', "
            "'scenarios') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]"
