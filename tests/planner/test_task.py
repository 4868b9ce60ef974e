import numpy as np
import pytest

from planner import DEFAULT_ARM, InputError, LimitError, PlanError, build_plan, default_task, fk
from planner.limits import check_limits, differenced

DT = 0.01


@pytest.fixture(scope="module")
def plan():
    return build_plan()


@pytest.fixture(scope="module")
def samples(plan):
    return plan.sample(DT)


def test_default_plan_has_the_seed_states_for_each_block(plan):
    names = [(s.block, s.name) for s in plan.segments]
    per_block = ["q0->lift", "lift->start", "grip", "start->lift", "lift->A", "A=>B", "B->lay", "lay->end",
                 "release", "end->lay", "lay->q0"]
    assert names == [(b, n) for b in (1, 2) for n in per_block]
    assert plan.duration == pytest.approx(2 * sum(default_task().durations.values()))


def test_waypoints_put_the_cup_where_the_task_says(plan):
    task = plan.task
    for b, wp in enumerate(plan.waypoints):
        px, py = task.picks[b]
        place_z = task.place_z + b * task.block_size
        want = {"start": (px, py, task.pick_z), "lift": (px, py, task.pick_z + task.lift_height),
                "A": task.slot_a, "B": task.slot_b,
                "lay": (*task.place_xy, place_z + task.lay_height), "end": (*task.place_xy, place_z)}
        for name, xyz in want.items():
            T = fk(wp[name])
            np.testing.assert_allclose(T[:3, 3], xyz, atol=1e-9, err_msg=f"block {b + 1} {name}")
            np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-9)  # cup down


def test_default_plan_passes_the_lab_limit_check(plan, samples):
    assert plan.check(DT) == []
    v, a = differenced(samples.q, DT)
    assert np.degrees(np.abs(v)).max() < 100 and np.degrees(np.abs(a)).max() < 500


def test_samples_are_uniform_and_labelled(samples, plan):
    assert np.allclose(np.diff(samples.t), DT)
    assert samples.t[-1] == pytest.approx(plan.duration)
    labels = samples.labels
    # suction is on exactly from the grip to the release of each block
    on = samples.suction
    carry = np.isin(labels, ["grip", "start->lift", "lift->A", "A=>B", "B->lay", "lay->end"])
    np.testing.assert_array_equal(on, carry)
    assert set(np.unique(samples.block)) == {1, 2}


def test_velocity_is_continuous_through_A_and_B(plan, samples):
    v, _ = differenced(samples.q, DT)
    for b in (1, 2):
        line = next(s for s in plan.segments if s.name == "A=>B" and s.block == b)
        for t_join in (line.t0, line.t1):
            k = int(round(t_join / DT))
            jump = np.abs(v[k + 1] - v[k - 1]).max()
            assert jump < np.radians(2.0)
            assert np.abs(v[k]).max() > np.radians(10)  # moving, not stopped, at A and B


def test_rest_to_rest_line_stops_at_A_and_B():
    p = build_plan(default_task().replace(line_ends="rest"))
    s = p.sample(DT)
    line = next(seg for seg in p.segments if seg.name == "A=>B")
    for t_join in (line.t0, line.t1):
        k = int(round(t_join / DT))
        assert np.abs(s.qd[k]).max() < 1e-9


def test_waypoints_can_be_switched_off():
    p = build_plan(default_task().replace(lift=False, lay=False))
    names = [s.name for s in p.segments[:7]]
    assert names == ["q0->start", "grip", "start->A", "A=>B", "B->end", "release", "end->q0"]
    assert "lift" not in p.waypoints[0] and "lay" not in p.waypoints[0]


def test_waypoints_per_block():
    p = build_plan(default_task().replace(lay=(True, False)))
    assert "lay" in p.waypoints[0] and "lay" not in p.waypoints[1]
    assert [s.name for s in p.segments if s.block == 2][-3:] == ["B->end", "release", "end->q0"]
    with pytest.raises(InputError, match="one flag per block"):
        default_task().replace(lay=(True,))


def test_vertical_legs_are_straight_up_and_down(plan, samples):
    for name in ("lift->start", "start->lift", "lay->end", "end->lay"):
        for b in (1, 2):
            m = (samples.labels == name) & (samples.block == b)
            T = fk(samples.q[m])
            xy = T[:, :2, 3]
            assert np.abs(xy - xy[0]).max() < 1e-6, (name, b)
            assert np.ptp(T[:, 2, 3]) > 0.03  # it really moves vertically
            np.testing.assert_allclose(T[:, :3, 2], np.broadcast_to([0, 0, -1], (m.sum(), 3)), atol=1e-6)


@pytest.mark.parametrize("path,kind", [("via", "via"), ("seed3", "seed3")])
def test_through_the_waypoint_options(path, kind):
    p = build_plan(default_task().replace(via_path=path, durations={"to_q0": 6.0}))
    names = [s.name for s in p.segments[:7]]
    assert names == ["q0->lift->start", "grip", "start->lift->A", "A=>B", "B->lay->end", "release", "end->lay->q0"]
    assert {s.kind for s in p.segments if "lift" in s.name or "lay" in s.name} == {kind}


def test_too_fast_plan_is_refused_with_every_violation():
    with pytest.raises(LimitError) as e:
        build_plan(default_task().replace(durations={"to_q0": 2.0}))
    v = e.value.violations
    assert v and all(x.segment == "lay->q0" for x in v)
    assert {x.block for x in v} == {1, 2}
    assert {x.kind for x in v} >= {"velocity"}
    first = v[0]
    assert first.joint == 0 and abs(first.value) > np.radians(100)
    assert "joint1" in str(e.value) and "deg/s" in str(e.value) and "lay->q0" in str(e.value)


def test_limit_check_differences_like_the_lab():
    t = np.arange(5) * DT
    q = np.zeros((5, 6))
    q[2:, 1] = np.radians(1.5)  # a 1.5 deg step in one tick: 150 deg/s, 15000 deg/s^2
    viol = check_limits(t, q, DT)
    kinds = {(x.kind, x.joint) for x in viol}
    assert kinds == {("velocity", 1), ("acceleration", 1)}
    vel = next(x for x in viol if x.kind == "velocity")
    assert vel.time == pytest.approx(0.02) and np.degrees(vel.value) == pytest.approx(150)


def test_position_limit_violation():
    t = np.arange(3) * DT
    q = np.zeros((3, 6))
    q[:, 1] = np.radians(95)
    viol = check_limits(t, q, 1.0)
    assert [(x.kind, x.joint) for x in viol if x.kind == "position"] == [("position", 1)]
    assert np.degrees(viol[0].limit) == pytest.approx(90)


def test_unreachable_waypoint_names_block_and_waypoint():
    with pytest.raises(PlanError, match=r"block 2: waypoint 'start' .*out of reach"):
        build_plan(default_task().replace(picks=((0.40, 0.12), (0.90, 0.0))))


@pytest.mark.parametrize("change,match", [
    (dict(durations={"warp": 1.0}), "unknown key"),
    (dict(durations={"line": -1.0}), "durations.line"),
    (dict(line_ends="stop"), "line_ends"),
    (dict(via_fraction=1.5), "via_fraction"),
    (dict(picks=()), "picks"),
])
def test_bad_task_values_are_named(change, match):
    with pytest.raises(InputError, match=match):
        default_task().replace(**change)


def test_summary_rows(plan):
    rows = plan.summary(DT)
    assert len(rows) == len(plan.segments)
    line = next(r for r in rows if r["segment"] == "A=>B")
    assert 0 < line["peak_speed_deg_s"] < 100 and line["kind"] == "line"


def test_arm_limits_come_from_the_model():
    assert DEFAULT_ARM.v_max[0] == pytest.approx(np.radians(100))


#: sha256 of ``Plan.sample(0.01).q`` rounded to 1e-9 rad (float64 bytes), recorded from build_plan before
#: it was split into functions (the unrounded bits were checked equal then): a change of the planner
#: that moves any sample of these six plans by a nanoradian fails here, a libm's last-ulp difference
#: does not (nor the sign of a zero: ``+ 0.0`` makes -0.0 0.0, and a last-ulp change of a joint at 0
#: flips it). A deliberate change of the plans updates these digests in the same commit.
PLAN_DIGESTS = {
    "default": ({}, "f5bb977b60b339d11e058bc368ad832b916911f85ce793f72097d1ac5ca8631c"),
    "via": (dict(via_path="via", durations={"to_q0": 6.0}),
            "a17dcef480672b630b0872eb3c4e39caf4d4278b3c272f12c648cd2f7f752b98"),
    "seed3": (dict(via_path="seed3", durations={"to_q0": 6.0}),
              "705907bcab83db108d6f07566c6a9548ac53cc42d6cefed37826fcd9ce5d9c4f"),
    "rest": (dict(line_ends="rest"), "a1f0ba0ffc6febbaa05c84fa679d484106742655b82ad474bb7b4beeb6e92b22"),
    "no_lift_lay": (dict(lift=False, lay=False),
                    "dc171e4c39ad61d843965fb64de987a4a3b6e97374c37a707617351fa1bc8b34"),
    "per_block": (dict(lay=(True, False), approach=False, retreat=False, boundary_velocity="difference"),
                  "a410c4e801cb048486fbecb4d791aa32ba1df744c8b7f67ca6ca69026398350c"),
}


@pytest.mark.parametrize("variant", sorted(PLAN_DIGESTS))
def test_plan_samples_are_unchanged(variant):
    import hashlib

    change, digest = PLAN_DIGESTS[variant]
    q = build_plan(default_task().replace(**change), check=False).sample(DT).q
    assert hashlib.sha256(np.ascontiguousarray(np.round(q, 9) + 0.0).tobytes()).hexdigest() == digest


# ----------------------------------------------------------------------------- size bounds (issue 14)
@pytest.mark.parametrize("change, key", [
    ({"durations": {"line": 1e-9}}, "durations.line"),
    ({"durations": {"to_q0": 1e9}}, "durations.to_q0"),
    ({"leg_time": 1e-9}, "leg_time"),
    ({"leg_time": 601.0}, "leg_time"),
    ({"line_samples": 100_000_000_000}, "line_samples"),
    ({"line_samples": 1}, "line_samples"),
    ({"picks": ((0.4, 0.12),) * 21}, "picks"),
])
def test_task_sizes_are_bounded_before_anything_is_allocated(change, key):
    from planner import InputError, default_task

    with pytest.raises(InputError) as e:
        default_task().replace(**change)
    assert e.value.key == key


def test_the_bounds_themselves_are_allowed():
    from planner import default_task
    from planner.task import MAX_BLOCKS, MAX_DURATION_S, MAX_LINE_SAMPLES, MIN_DURATION_S

    t = default_task().replace(durations={"grip": MIN_DURATION_S, "to_q0": MAX_DURATION_S},
                               line_samples=MAX_LINE_SAMPLES, picks=((0.4, 0.12),) * MAX_BLOCKS)
    assert t.durations["grip"] == MIN_DURATION_S and t.line_samples == MAX_LINE_SAMPLES


def test_a_waypoint_out_of_reach_carries_its_name_and_block_as_fields():
    from planner import PlanError, build_plan, default_task

    with pytest.raises(PlanError) as e:
        build_plan(default_task().replace(lift_height=10.0))
    assert (e.value.waypoint, e.value.block) == ("lift", 1)
    assert "np.float64" not in str(e.value) and "10.1500" in str(e.value)


def test_sampling_again_gives_the_same_samples_in_arrays_of_their_own():
    # build_plan's check sampled the plan; the caller's sampling at that period reuses it
    plan = build_plan()
    a = plan.sample(DT)
    a.q[:] = 0.0
    a.suction[:] = False
    b = plan.sample(DT)
    fresh = build_plan(check=False).sample(DT)
    assert np.array_equal(b.q, fresh.q) and np.array_equal(b.suction, fresh.suction)
    assert b.segment_names == fresh.segment_names
    # a new period, or other segments, is sampled anew
    assert len(plan.sample(DT / 2)) == 2 * len(b) - 1
    plan.segments = plan.segments[:-1]
    assert plan.sample(DT).t[-1] < b.t[-1]
    # a segment changed in place is sampled anew too
    grip = next(i for i, seg in enumerate(plan.segments) if seg.name == "grip")
    before = plan.sample(DT).suction.sum()
    plan.segments[grip].suction = False
    assert plan.sample(DT).suction.sum() < before
    stale = plan.sample(DT).q
    plan.segments[0].t0 = 0.5
    assert np.array_equal(plan.sample(DT).q, plan._evaluate(DT).q)
    assert not np.array_equal(plan.sample(DT).q, stale)
