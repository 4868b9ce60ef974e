"""`rig view --save`: a Rerun recording of a log that reads back with the arm's transforms, the blocks and the
joint plots (headless: written to .rrd, read with Rerun's own reader)."""
import numpy as np
import pytest

pytest.importorskip("rerun")

from rerun.chunk import RrdReader  # noqa: E402

from helpers import rig, short_kinematic_log, transform_matrix  # noqa: E402
from planner import fk  # noqa: E402
from scenarios.logs.rerun_view import link_paths, recording  # noqa: E402


def _columns(path):
    """``{entity: {column: values}}`` of the recording's timeline ``t``, an entity's chunks joined in time order
    (static chunks, the shapes, left out)."""
    out = {}
    for ch in RrdReader(path).stream().to_chunks():
        if "t" not in ch.timeline_names:
            continue
        rb = ch.to_record_batch()
        cols = out.setdefault(ch.entity_path, {})
        for name in rb.schema.names:
            cols.setdefault(name, []).extend(rb.column(name).to_pylist())
    for cols in out.values():
        order = np.argsort([v.total_seconds() for v in cols["t"]], kind="stable")
        for name in cols:
            cols[name] = [cols[name][i] for i in order]
    return out


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return short_kinematic_log(tmp_path_factory.mktemp("run"))


def test_saved_recording_reads_back_with_the_arms_transforms(log, tmp_path):
    recording(log, save=tmp_path / "run.rrd")
    cols = _columns(tmp_path / "run.rrd")
    n = len(log.df)
    chain = [cols["/" + p] for p in link_paths()]
    for c in chain:  # every link: one transform per tick
        assert len(c["Transform3D:translation"]) == n
    cup = fk(log.joints("q"))
    for i in range(0, n, 7):
        T = np.eye(4)
        for c in chain:
            T = T @ transform_matrix(c["Transform3D:translation"][i][0], c["Transform3D:quaternion"][i][0])
        assert np.allclose(T[:3, 3], cup[i][:3, 3], atol=1e-6), f"tick {i}: cup position"
        assert np.allclose(T[:3, :3], cup[i][:3, :3], atol=1e-6), f"tick {i}: cup orientation"
    block = np.array([v[0] for v in cols["/world/block1"]["Transform3D:translation"]])
    assert np.allclose(block, log.df[["block1_x", "block1_y", "block1_z"]].to_numpy(float), atol=1e-6)
    q2 = np.array([v[0] for v in cols["/joints/q/joint2"]["Scalars:scalars"]])
    assert np.allclose(q2, np.degrees(log.df["q_2"].to_numpy(float)), atol=1e-9)
    events = [v[0] for v in cols["/events"]["TextLog:text"]]
    assert any(e.startswith("suction_on") for e in events)


def test_rig_view_save_on_the_command_line_and_no_display_is_a_message(log, tmp_path):
    r = rig("view", log.path, "--save", tmp_path / "v.rrd")
    assert r.returncode == 0 and (tmp_path / "v.rrd").stat().st_size > 0, r.stderr
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, "-m", "scenarios", "view", str(log.path)], capture_output=True, text=True,
                       env=env)
    assert r.returncode == 2 and "no display" in r.stderr and "--save" in r.stderr and "Traceback" not in r.stderr
