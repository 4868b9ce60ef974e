"""Suction cup: grips on contact within the capture window, offsets, hold-force limit, delays."""
import numpy as np
import pytest

from planner import fk, solve_near
from twin import TwinRobot, load_profile

DOWN = [np.pi, 0.0, -np.pi / 2]


def q_at(x, y, z, rpy=DOWN):
    return solve_near([x, y, z, *rpy], np.zeros(6))


Q_ABOVE = q_at(0.40, 0.12, 0.17)   # 2 cm above block 1's top
Q_ON = q_at(0.40, 0.12, 0.1505)    # touching it (0.5 mm above the face)
Q_UP = q_at(0.40, 0.12, 0.22)


def move(tw, q_from, q_to, seconds, suction):
    n = max(int(round(seconds / tw.control_period)), 1)
    for k in range(1, n + 1):
        s = 0.5 - 0.5 * np.cos(np.pi * k / n)
        tw.send_setpoint(q_from + s * (q_to - q_from), suction)
        tw.wait_tick()
    return tw.read_feedback()


def pick(tw, suction_while_descending=True):
    move(tw, Q_ABOVE, Q_ON, 1.0, suction_while_descending)
    move(tw, Q_ON, Q_ON, 0.3, True)
    return move(tw, Q_ON, Q_UP, 1.0, True)


def test_suction_on_over_nothing_grips_nothing_and_says_so():
    with TwinRobot("nominal", q0=Q_ABOVE) as tw:
        fb = move(tw, Q_ABOVE, Q_ABOVE, 0.5, True)
        assert fb.suction and not fb.gripping
        fb = move(tw, Q_ABOVE, Q_ABOVE, 0.2, False)
        kinds = [e["kind"] for e in tw.events]
        assert "suction_on_empty" in kinds and "suction_miss" in kinds and "grip" not in kinds
        assert tw.metrics()["suction_misses"] == 1 and tw.metrics()["grips"] == 0


def test_grip_on_contact_carries_the_block_and_suction_off_releases_it():
    with TwinRobot("nominal", q0=Q_ABOVE) as tw:
        fb = pick(tw)
        assert fb.gripping and fb.extra["gripped_block"] == 1.0 and fb.extra["block1_carried"] == 1.0
        # the block hangs from the cup: its centre half a block below the cup point
        assert fb.extra["block1_z"] == pytest.approx(fk(fb.q)[2, 3] - 0.025, abs=0.001)
        assert fb.extra["block1_z"] > 0.125 + 0.06
        fb = move(tw, Q_UP, Q_UP, 0.6, False)
        assert not fb.gripping and fb.extra["block1_z"] == pytest.approx(0.125, abs=0.002)
        m = tw.metrics()
        assert m["grips"] == 1 and m["grip_lost"] == 0 and m["grip_offset_mm_block1"] < 1.5
        assert m["knocked_mm_block2"] < 0.5


def test_offset_lets_the_block_hang_low_and_grips_it_off_centre_where_it_lies():
    prof = load_profile("nominal").with_overrides({"suction": {"offset_mm": [4.0, 0.0, 8.0]}})
    with TwinRobot(prof, q0=Q_ABOVE) as tw:
        x0, y0 = tw.block_poses()[0, :2]
        fb = pick(tw)
        assert fb.gripping
        assert fk(fb.q)[2, 3] - fb.extra["block1_z"] == pytest.approx(0.025 + 0.008, abs=0.0015)
        # a rigidly offset seal grips the block where it lies: not pulled 4 mm sideways at the grip
        cup = fk(fb.q)[:3, 3]
        assert np.hypot(cup[0] - fb.extra["block1_x"], cup[1] - fb.extra["block1_y"]) < 0.0015
        assert np.hypot(fb.extra["block1_x"] - x0, fb.extra["block1_y"] - y0) < 0.0015
        assert tw.metrics()["grip_offset_mm_block1"] == pytest.approx(4.0, abs=0.5)  # measured at the seal


def test_a_grip_in_place_does_not_slide_the_block_on_the_platform():
    """The grip itself (cup at rest on the block, suction on) moves the block by nothing measurable."""
    with TwinRobot("nominal", q0=Q_ABOVE) as tw:
        move(tw, Q_ABOVE, Q_ON, 1.0, False)
        before = tw.block_poses()[0, :3]
        move(tw, Q_ON, Q_ON, 0.5, True)
        assert tw.read_feedback().gripping
        assert np.linalg.norm(tw.block_poses()[0, :3] - before) < 2e-4
        assert tw.metrics()["drag_mm_block1"] < 0.2


def test_tilted_cup_outside_the_capture_angle_does_not_grip():
    tilted = [np.pi + np.radians(25), 0.0, -np.pi / 2]
    q_above, q_on = q_at(0.40, 0.12, 0.18, tilted), q_at(0.40, 0.12, 0.155, tilted)
    with TwinRobot("nominal", q0=q_above) as tw:
        move(tw, q_above, q_on, 1.0, True)
        fb = move(tw, q_on, q_on, 0.3, True)
        assert not fb.gripping and tw.metrics()["grips"] == 0


def test_hold_force_below_the_block_weight_tears_it_off():
    prof = load_profile("nominal").with_overrides({"suction": {"hold_force": 0.3}})
    with TwinRobot(prof, q0=Q_ABOVE) as tw:
        fb = pick(tw)
        assert not fb.gripping
        lost = [e for e in tw.events if e["kind"] == "grip_lost"]
        assert len(lost) == 1 and lost[0]["block"] == 1 and "tear_distance_mm" in lost[0]["message"]
        assert tw.metrics()["grip_lost"] == 1 and fb.extra["grip_lost"] == 1.0


def test_pushing_the_block_into_the_platform_tears_it_off():
    with TwinRobot("nominal", q0=Q_ABOVE) as tw:
        move(tw, Q_ABOVE, Q_ON, 1.0, True)
        assert tw.read_feedback().gripping
        fb = move(tw, Q_ON, q_at(0.40, 0.12, 0.13), 0.6, True)
        assert not fb.gripping and tw.metrics()["grip_lost"] == 1


def test_grip_delay_and_stop_keeps_the_suction():
    prof = load_profile("nominal").with_overrides({"suction": {"grip_delay": 0.3, "release_delay": 0.2}})
    with TwinRobot(prof, q0=Q_ON) as tw:
        t_on = tw.t
        move(tw, Q_ON, Q_ON, 0.25, True)
        assert not tw.read_feedback().gripping
        move(tw, Q_ON, Q_ON, 0.1, True)
        grip = [e for e in tw.events if e["kind"] == "grip"]
        assert len(grip) == 1 and grip[0]["time"] - t_on == pytest.approx(0.3, abs=0.011)
        move(tw, Q_ON, Q_UP, 1.0, True)
        tw.stop()
        for _ in range(20):
            tw.wait_tick()
        fb = tw.read_feedback()
        assert fb.gripping and fb.suction
        held = np.array(tw._cmd)  # what stop() holds
        assert np.allclose(fb.q, held, atol=np.radians(0.3))
        move(tw, held, held, 0.15, False)
        assert tw.read_feedback().gripping  # release_delay: still held
        move(tw, held, held, 0.1, False)
        assert not tw.read_feedback().gripping


def test_a_suction_blip_shorter_than_the_grip_delay_does_nothing():
    prof = load_profile("nominal").with_overrides({"suction": {"grip_delay": 0.3}})
    with TwinRobot(prof, q0=Q_ON) as tw:
        move(tw, Q_ON, Q_ON, 0.1, True)
        move(tw, Q_ON, Q_ON, 0.5, False)
        assert tw.metrics()["grips"] == 0 and not tw.read_feedback().suction
        t_on = tw.t
        move(tw, Q_ON, Q_ON, 0.5, True)
        grip = [e for e in tw.events if e["kind"] == "grip"]
        assert len(grip) == 1 and grip[0]["time"] - t_on == pytest.approx(0.3, abs=0.011)


def _lift_drag(play_mm: float, offset_z_mm: float = 0.0) -> float:
    """Drag (mm) of block 1 picked and lifted straight up with a bellows of ``play_mm`` sideways travel."""
    prof = load_profile("nominal").with_overrides({"suction": {"lateral_play_mm": play_mm,
                                                               "offset_mm": [0.0, 0.0, offset_z_mm]}})
    with TwinRobot(prof, q0=Q_ABOVE) as tw:
        pick(tw)
        return tw.metrics()["drag_mm_block1"]


@pytest.mark.slow
def test_the_bellows_take_up_the_arm_s_recoil_instead_of_dragging_the_block():
    """As the lift unloads the block the arm springs back into its gravity deflection (~0.3-0.9 mm sideways on
    nominal); a rigid seal drags the block that far, a bellows with sideways travel follows it instead.
    Drag never grows with more travel, and a stiffer (rigid) seal drags more than the nominal bellows."""
    drags = [_lift_drag(play) for play in (0.0, 0.1, 0.3, 1.0, 2.0)]
    assert all(a >= b - 1e-3 for a, b in zip(drags, drags[1:])), drags
    assert drags[0] > 0.3 and drags[-1] < 0.5 * drags[0], drags  # the recoil, taken up


@pytest.mark.slow
def test_past_the_bellows_travel_the_block_slides():
    """A sideways move with the block still on the platform: the bellows take up their travel, then it drags."""
    with TwinRobot("nominal", q0=Q_ABOVE) as tw:
        move(tw, Q_ABOVE, Q_ON, 1.0, False)
        move(tw, Q_ON, Q_ON, 0.3, True)
        aside = q_at(0.40, 0.135, 0.1505)  # 15 mm along the platform, not lifted
        move(tw, Q_ON, aside, 1.0, True)
        drag = tw.metrics()["drag_mm_block1"]
    play = load_profile("nominal").suction.lateral_play_mm
    assert 15.0 - play - 1.0 < drag < 15.0 + 1.0, drag


def test_the_tear_checks_distance_from_the_seat_is_the_distance_to_the_segment():
    """_seg_dist (plain floats, once a tick) against the geometry: the nearest point of the segment, its ends
    included, and a segment of no length."""
    from twin.suction import _seg_dist

    rng = np.random.default_rng(3)
    for _ in range(200):
        x, a, b = rng.normal(size=(3, 3))
        ts = np.linspace(0.0, 1.0, 20001)
        nearest = np.min(np.linalg.norm(a + ts[:, None] * (b - a) - x, axis=1))
        assert _seg_dist(x.tolist(), a.tolist(), b.tolist()) == pytest.approx(nearest, abs=1e-3 * np.linalg.norm(b - a))
    assert _seg_dist((1.0, 2.0, 2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) == pytest.approx(3.0)
    assert _seg_dist((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)) == pytest.approx(4.0)  # past the end
    assert _seg_dist((3.0, 0.0, 0.5), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)) == pytest.approx(3.0)  # beside it
