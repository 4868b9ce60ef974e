"""Fidelity: the seed's failures (and fixes) reproduced by the twin's physics (issue 3, list 1-5).

Each plan runs once per module (fixtures); the tests read its metrics and
per-tick probes. Run with ``-s`` to see the numbers.

The "fixed plan" here is the planner's default task: the seed's fixed plan,
with vertical legs at the lift and lay points.
"""
import numpy as np
import pytest

from planner.statemachine import run_plan
from planner.task import build_plan, default_task
from twin import SceneDescription, TwinRobot, load_profile
from twin.record import Recorder

pytestmark = pytest.mark.slow

FIXED = default_task()
ONE_BLOCK = FIXED.replace(picks=(FIXED.picks[0],))


class Run:
    def __init__(self, profile, samples, scene=None):
        self.rec = Recorder()
        with TwinRobot(profile, scene=scene) as tw:
            run_plan(samples, tw, self.rec)
            self.metrics = tw.metrics()
            self.events = list(tw.events)

    def sag_hold(self, block):
        """Steady vertical error of the cup (mm) while it holds the place pose of ``block`` (release dwell)."""
        return float(np.median(self.rec.extra("sag_mm")[self.rec.mask("release", block)][10:]))


def _samples(task):
    return build_plan(task).sample(0.01)


@pytest.fixture(scope="module")
def no_lay_for_block2():
    """Block 1 placed with the fixed plan, block 2 lifted from B onto it without ``lay``."""
    return _samples(FIXED.replace(lay=(True, False)))


@pytest.fixture(scope="module")
def weak_no_lay(no_lay_for_block2):
    return Run("weak", no_lay_for_block2)


@pytest.fixture(scope="module")
def nominal_no_lay(no_lay_for_block2):
    return Run("nominal", no_lay_for_block2)


@pytest.fixture(scope="module")
def weak_fixed():
    return Run("weak", _samples(FIXED))


@pytest.fixture(scope="module")
def nominal_fixed():
    return Run("nominal", _samples(FIXED))


# 1. lift sag (seed 3.2) -------------------------------------------------------------------------
def test_weak_motors_end_10_to_20mm_low_and_block2_strikes_block1(weak_no_lay):
    r = weak_no_lay
    sag = r.sag_hold(2)
    at_end = float(r.rec.segment_end("sag_mm", "B->end", 2)[-1])
    print(f"\nweak, no lay: steady sag at the top {sag:.1f} mm (end of B->end {at_end:.1f} mm); "
          f"strike ticks {r.metrics['block_strike_ticks_block2']:.0f}, block1 knocked "
          f"{r.metrics['knocked_mm_block1']:.0f} mm")
    assert 10.0 <= sag <= 20.0 and 10.0 <= at_end <= 20.0
    assert 10.0 <= r.metrics["sag_mm_at_release_block2"] <= 20.0
    assert 10.0 <= r.metrics["sag_carried_mm_block2"] <= 20.0
    assert r.metrics["block_strike_ticks_block2"] > 0
    assert r.metrics["knocked_mm_block1"] > 5.0


def test_with_lay_weak_motors_stack_block2_within_5mm(weak_fixed):
    m = weak_fixed.metrics
    print(f"\nweak, fixed plan: block2 on block1 within {m['place_err_mm_block2']:.1f} mm "
          f"(block1 {m['place_err_mm_block1']:.1f} mm), strike ticks {m['block_strike_ticks']:.0f}")
    assert m["place_err_mm_block2"] < 5.0 and m["place_err_mm_block1"] < 5.0
    assert abs(m["place_dz_mm_block2"]) < 2.0, "block 2 must sit on block 1"
    assert m["block_strike_ticks"] == 0 and m["grip_lost"] == 0


def test_nominal_sags_under_2mm_and_weak_never_less(nominal_no_lay, weak_no_lay):
    nom, weak = nominal_no_lay.sag_hold(2), weak_no_lay.sag_hold(2)
    line_nom = float(np.median(nominal_no_lay.rec.extra("sag_mm")[nominal_no_lay.rec.mask("A=>B", 2)]))
    line_weak = float(np.median(weak_no_lay.rec.extra("sag_mm")[weak_no_lay.rec.mask("A=>B", 2)]))
    print(f"\nsag at the top: nominal {nom:.2f} mm, weak {weak:.1f} mm; along A=>B: nominal {line_nom:.2f} mm, "
          f"weak {line_weak:.1f} mm")
    assert 0.0 < nom < 2.0 and 0.0 < line_nom < 2.0
    assert weak >= nom and line_weak >= line_nom
    carried_nom, carried_weak = (r.metrics["sag_carried_mm_max"] for r in (nominal_no_lay, weak_no_lay))
    print(f"carried sag (lift end, lay point): nominal {carried_nom:.2f} mm, weak {carried_weak:.1f} mm")
    assert 1.0 <= carried_nom <= 2.0 and carried_weak > carried_nom + 5.0


# 2. dragging (seed 3.2) -------------------------------------------------------------------------
@pytest.mark.parametrize("lift", [False, True], ids=["no_lift", "lift"])
def test_low_hanging_block_drags_without_lift(lift):
    prof = load_profile("nominal").with_overrides({"suction": {"offset_mm": [0.0, 0.0, 5.0]}})
    r = Run(prof, _samples(ONE_BLOCK.replace(lift=lift)))
    m = r.metrics
    print(f"\ncup offset 5 mm low, lift={lift}: drag {m['drag_mm_block1']:.1f} mm, "
          f"{m['support_contact_carried_ticks_block1']:.0f} ticks of block-table contact while carried")
    if lift:
        assert m["drag_mm_block1"] < 1.0  # the bellows take up the arm's recoil; the block rocks as it leaves and lands
    else:
        assert m["drag_mm_block1"] >= 10.0
        seg = "start->A"
        on = r.rec.extra("block1_support_contact")[r.rec.mask(seg)]
        assert on.sum() > 10, "block-table contact while carried must show in the per-tick log"
    assert m["grip_lost"] == 0


# 3. stop-and-shake at A and B (seed 3.1) ---------------------------------------------------------
@pytest.mark.parametrize("ends", ["rest", "velocity"])
def test_line_ends_rest_stop_at_a_and_b_velocity_ends_do_not(ends):
    r = Run("nominal", _samples(ONE_BLOCK.replace(line_ends=ends)))
    rec = r.rec
    line = np.flatnonzero(rec.mask("A=>B"))
    n = line.size
    line_speed = np.median(np.linalg.norm(rec.qd_cmd[line[n // 3: 2 * n // 3]], axis=1))
    speed = np.linalg.norm(rec.qd, axis=1)
    ratios = []
    for k in (line[0], line[-1]):
        window = slice(k - 20, k + 21)  # +-0.2 s around A (B)
        ratios.append(float(speed[window].min() / line_speed))
    print(f"\nline ends {ends}: min joint speed / line speed = {ratios[0]:.3f} at A, {ratios[1]:.3f} at B")
    if ends == "rest":
        assert max(ratios) < 0.05
    else:
        assert min(ratios) > 0.5


# 4. loose pick spot (seed 3.3) -------------------------------------------------------------------
def test_block_off_its_pick_spot_is_gripped_off_centre_and_placed_off():
    scene = SceneDescription(blocks=((0.41, 0.12), (0.40, -0.12)))
    m = Run("nominal", _samples(FIXED), scene=scene).metrics
    print(f"\nblock1 10 mm off its spot: gripped {m['grip_offset_mm_block1']:.1f} mm off centre, placed "
          f"{m['place_err_mm_block1']:.1f} mm off (block2 {m['place_err_mm_block2']:.1f} mm)")
    assert 8.0 < m["grip_offset_mm_block1"] < 12.0
    assert 7.0 < m["place_err_mm_block1"] < 13.0
    assert m["place_err_mm_block2"] < 5.0


# 5. the fixed plan, nominal arm ------------------------------------------------------------------
def test_fixed_plan_nominal_stacks_both_blocks_cleanly(nominal_fixed):
    m = nominal_fixed.metrics
    print(f"\nfixed plan, nominal: place errors {m['place_err_mm_block1']:.2f} / {m['place_err_mm_block2']:.2f} mm, "
          f"drag {m['drag_mm_block1']:.2f} / {m['drag_mm_block2']:.2f} mm, wall ticks {m['wall_contact_ticks']:.0f}, "
          f"strikes {m['block_strike_ticks']:.0f}, grip lost {m['grip_lost']:.0f}, "
          f"max sag {m['sag_mm_max']:.1f} mm")
    assert m["place_err_mm_block1"] < 5.0 and m["place_err_mm_block2"] < 5.0
    assert abs(m["place_dz_mm_block1"]) < 2.0 and abs(m["place_dz_mm_block2"]) < 2.0
    assert m["drag_mm_block1"] < 0.5 and m["drag_mm_block2"] < 0.5  # the bellows take up the arm's recoil
    assert m["wall_contact_ticks"] == 0 and m["grip_lost"] == 0 and m["block_strike_ticks"] == 0
    assert m["grips"] == 2 and m["suction_misses"] == 0
    assert max(m["knocked_mm_block1"], m["knocked_mm_block2"]) < 2.0


# the slot channel ---------------------------------------------------------------------------------
def test_a_channel_off_the_line_is_hit_by_the_carried_block():
    """Walls 20 mm to the side of the planned line: the carried block hits a wall and is torn off the cup."""
    scene = SceneDescription(slot_a=(0.15, 0.37, 0.20), slot_b=(-0.15, 0.37, 0.20))
    r = Run("nominal", _samples(ONE_BLOCK), scene=scene)
    on_wall = r.rec.extra("block1_wall_contact")[r.rec.mask("A=>B")]
    print(f"\nchannel 20 mm off the line: {r.metrics['wall_contact_ticks_block1']:.0f} ticks of block-wall contact")
    assert on_wall.sum() > 10 and r.metrics["wall_contact_ticks_block1"] > 10
    assert r.metrics["grip_lost"] == 1 and any(e["kind"] == "grip_lost" for e in r.events)
