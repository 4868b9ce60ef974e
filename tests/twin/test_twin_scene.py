"""The built scene, block overrides, metadata and the PNG snapshot."""
import struct
import zlib

import numpy as np
import pybullet as p
import pytest

from twin import SceneDescription, TwinRobot


def test_scene_bodies_rest_where_the_description_puts_them():
    scene = SceneDescription(blocks=((0.41, 0.12), (0.40, -0.13)), block_mass=0.1, block_friction=0.8)
    with TwinRobot("nominal", scene=scene) as tw:
        for _ in range(50):
            tw.send_setpoint(np.zeros(6), False)
            tw.wait_tick()
        fb = tw.read_feedback()
        assert (fb.extra["block1_x"], fb.extra["block1_y"]) == pytest.approx((0.41, 0.12), abs=1e-4)
        assert fb.extra["block2_y"] == pytest.approx(-0.13, abs=1e-4)
        assert fb.extra["block1_z"] == pytest.approx(0.125, abs=5e-4)
        info = p.getDynamicsInfo(tw.bodies.blocks[0], -1, physicsClientId=tw.cid)
        assert info[0] == pytest.approx(0.1) and info[1] == pytest.approx(0.8)
        top = p.getAABB(tw.bodies.pad, physicsClientId=tw.cid)[1][2]
        assert top == pytest.approx(0.15, abs=1e-3)
        m = tw.metadata()
        assert m["backend"] == "twin" and m["profile"] == "nominal" and m["physics_step"] == 0.001
        assert m["scene"]["blocks"] == ((0.41, 0.12), (0.40, -0.13))
        assert tw.metrics()["knocked_mm_block1"] < 0.5


def _png_pixels(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", data[16:24])
    idat, pos = b"", 8
    while pos < len(data):
        n, tag = struct.unpack(">I4s", data[pos:pos + 8])
        if tag == b"IDAT":
            idat += data[pos + 8:pos + 8 + n]
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(h, 1 + 3 * w)
    return raw[:, 1:].reshape(h, w, 3)


def test_snapshot_writes_a_png_of_the_scene(tmp_path):
    with TwinRobot("nominal") as tw:
        path = tw.snapshot(tmp_path / "scene.png", width=160, height=120)
    img = _png_pixels(tmp_path / "scene.png")
    assert str(path).endswith("scene.png") and img.shape == (120, 160, 3)
    assert img.std() > 10  # a scene, not a blank frame
    red = (img[..., 0] > 150) & (img[..., 1] < 90) & (img[..., 2] < 90)
    assert red.sum() > 5, "block 1 (red) should be in view"


def test_metric_names_are_what_metrics_returns():
    with TwinRobot("nominal") as tw:
        for _ in range(3):
            tw.send_setpoint(tw.q0, False)
            tw.wait_tick()
        assert set(tw.metrics()) == TwinRobot.metric_names(len(tw.scene.blocks))


def test_arm_contact_counts_links_knocking_a_block_not_the_cup_seated_on_it():
    from planner import build_plan, default_task, fk_frames, run_plan

    with TwinRobot("nominal") as tw:
        run_plan(build_plan(default_task()), tw)
        m = tw.metrics()
        # the cup sits on each block for about 0.8 s around its grip and release: not a knock
        assert m["arm_contact_ticks_block1"] == 0 and m["arm_contact_ticks_block2"] == 0
        # now put block 1 where the forearm is, and hold the arm still
        q = tw.read_feedback().q
        elbow_to_wrist = fk_frames(q)[3:5, :3, 3]
        p.resetBasePositionAndOrientation(tw.bodies.blocks[0], elbow_to_wrist.mean(axis=0).tolist(), [0, 0, 0, 1],
                                          physicsClientId=tw.cid)
        for _ in range(5):
            tw.send_setpoint(q, False)
            tw.wait_tick()
        assert tw.metrics()["arm_contact_ticks_block1"] >= 1
