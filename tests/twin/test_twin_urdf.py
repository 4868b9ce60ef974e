"""The generated URDF against the planner's DH model, and two twins in one process."""
import dataclasses

import numpy as np
import pybullet as p
import pytest

from planner import DEFAULT_ARM, fk
from twin import TwinRobot, load_profile
from twin.fastfk import FastFK, chained
from twin.urdf import CUP_LINK, arm_urdf, joint_origins


def _set_q(tw, q):
    for j in range(6):
        p.resetJointState(tw.arm_id, j, float(q[j]), 0.0, physicsClientId=tw.cid)


def test_suction_point_matches_planner_fk_over_random_joint_vectors():
    rng = np.random.default_rng(7)
    Q = rng.uniform(DEFAULT_ARM.q_min, DEFAULT_ARM.q_max, size=(400, 6))
    T = fk(Q)
    with TwinRobot("nominal") as tw:
        pos_err = rot_err = 0.0
        for q, Tq in zip(Q, T):
            _set_q(tw, q)
            ls = p.getLinkState(tw.arm_id, CUP_LINK, computeForwardKinematics=True, physicsClientId=tw.cid)
            R = np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
            pos_err = max(pos_err, float(np.max(np.abs(np.array(ls[4]) - Tq[:3, 3]))))
            rot_err = max(rot_err, float(np.max(np.abs(R - Tq[:3, :3]))))
    assert pos_err < 1e-6, f"suction point off planner FK by {pos_err * 1e3:.6f} mm"
    assert rot_err < 1e-5


def test_urdf_is_derived_from_the_arm_model_not_copied():
    arm2 = dataclasses.replace(DEFAULT_ARM, a=DEFAULT_ARM.a + np.array([0, 0.02, -0.01, 0, 0, 0]),
                               d=DEFAULT_ARM.d + np.array([0.01, 0, 0, 0, 0, 0.005]))
    prof = load_profile("nominal")
    assert arm_urdf(arm2, prof) != arm_urdf(DEFAULT_ARM, prof)
    q = np.radians([20, 30, -40, 10, 50, -60])
    with TwinRobot(prof, arm=arm2, q0=q) as tw:
        ls = p.getLinkState(tw.arm_id, CUP_LINK, computeForwardKinematics=True, physicsClientId=tw.cid)
        assert np.allclose(ls[4], fk(q, arm2)[:3, 3], atol=1e-6)
    # joint 1's origin carries only its offset; the last origin is the fixed DH part of joint 6
    origins = joint_origins(DEFAULT_ARM)
    assert len(origins) == 7 and np.allclose(origins[0], np.eye(4))
    assert np.isclose(origins[6][2, 3], DEFAULT_ARM.d[5])


def test_profile_masses_go_into_the_urdf():
    prof = load_profile("nominal")
    heavy = prof.with_overrides({"links": {"mass": [0.6, 1.1, 0.35, 0.12, 0.12, 0.08]}})
    with TwinRobot(prof) as a, TwinRobot(heavy) as b:
        ma = p.getDynamicsInfo(a.arm_id, 1, physicsClientId=a.cid)[0]
        mb = p.getDynamicsInfo(b.arm_id, 1, physicsClientId=b.cid)[0]
    assert ma == pytest.approx(0.55) and mb == pytest.approx(1.1)


def test_fast_fk_agrees_with_planner_fk():
    rng = np.random.default_rng(3)
    f = FastFK(DEFAULT_ARM)
    for q in rng.uniform(-np.pi, np.pi, size=(200, 6)):
        T = fk(q)
        assert np.allclose(f(q.tolist()), [*T[:3, 3], *T[:3, 2]], atol=1e-12)


#: DH tables whose exact zeros and ones fall elsewhere than the default arm's: every a, d and offset set, and
#: alphas of 0, pi and a general angle, so the terms the straight-line source leaves out are others.
OTHER_DH = (
    {"a": np.array([0.03, 0.2, 0.15, 0.01, 0.02, 0.005]), "d": np.array([0.2, 0.01, -0.02, 0.1, 0.05, 0.07]),
     "alpha": np.array([0.3, np.pi, 0.0, -np.pi / 2, 1.1, -0.4]), "offset": np.array([0.1, -0.2, 0.3, 0, 0.5, -0.6])},
    {"a": np.zeros(6), "d": np.zeros(6), "alpha": np.zeros(6), "offset": np.zeros(6)},
)


@pytest.mark.parametrize("change", [{}, *OTHER_DH], ids=["default", "general", "all zero"])
def test_fast_fk_is_the_chained_transforms_bit_for_bit(change):
    """The straight-line FK leaves out only exact zeros and ones, so it is the loop's result to the last bit
    (a term dropped that was not an exact zero, or a product taken in another order, shows here)."""
    arm = dataclasses.replace(DEFAULT_ARM, **change)
    f = FastFK(arm)
    for q in np.random.default_rng(4).uniform(-np.pi, np.pi, size=(2000, 6)).tolist():
        assert f(q) == chained(arm, q)
    T = fk(np.array(q), arm)
    assert np.allclose(f(q), [*T[:3, 3], *T[:3, 2]], atol=1e-12)


def test_two_twins_in_one_process_are_independent():
    q_a = np.radians([10, 20, 30, 0, 40, 0])
    with TwinRobot("nominal", q0=q_a) as a, TwinRobot("weak") as b:
        assert a.cid != b.cid
        for _ in range(30):
            a.send_setpoint(q_a, False)
            a.wait_tick()
            b.send_setpoint(np.zeros(6), False)
            b.wait_tick()
        fa, fb = a.read_feedback(), b.read_feedback()
        assert np.allclose(fa.q, q_a, atol=np.radians(1.0))
        assert np.allclose(fb.q, 0.0, atol=np.radians(0.5))
        assert a.ticks == b.ticks == 30


def test_shipped_urdf_is_the_generated_one():
    from twin.urdf import shipped_urdf

    assert shipped_urdf() == arm_urdf(DEFAULT_ARM, load_profile("nominal")), \
        "twin/desk_arm.urdf is stale: regenerate with python -m twin.urdf > twin/desk_arm.urdf"


def test_a_third_party_parser_accepts_the_urdf_and_its_fk_is_the_planners(tmp_path):
    """yourdfpy (strict schema validation) and urdf_parser_py (the ROS one) read the shipped URDF: only URDF 1.0
    primitives, an inertial on every link, the arm model's limits; yourdfpy's FK is the planner's to 1e-6 m."""
    yourdfpy = pytest.importorskip("yourdfpy")
    urdf_parser = pytest.importorskip("urdf_parser_py.urdf")
    from twin.urdf import shipped_urdf

    path = tmp_path / "desk_arm.urdf"
    path.write_text(shipped_urdf())
    robot = yourdfpy.URDF.load(str(path), load_meshes=False)
    assert robot.validate(), "yourdfpy rejects the URDF"
    assert robot.actuated_joint_names == [f"joint{j}" for j in range(1, 7)]
    rng = np.random.default_rng(11)
    worst = 0.0
    for q in rng.uniform(DEFAULT_ARM.q_min, DEFAULT_ARM.q_max, size=(100, 6)):
        robot.update_cfg(q)
        worst = max(worst, float(np.max(np.abs(robot.get_transform("cup", "base") - fk(q)))))
    assert worst < 1e-6, f"yourdfpy's FK of the suction point is off the planner's by {worst:.3g}"

    ros = urdf_parser.URDF.from_xml_string(shipped_urdf())
    prof = load_profile("nominal")
    for link in ros.links:
        assert link.inertial is not None and link.inertial.mass > 0, link.name
        for element in link.visuals + link.collisions:
            assert type(element.geometry).__name__ in ("Cylinder", "Sphere", "Box", "Mesh"), (link.name, element)
    joints = {j.name: j for j in ros.joints}
    for i in range(6):
        lim = joints[f"joint{i + 1}"].limit
        assert (lim.lower, lim.upper) == (DEFAULT_ARM.q_min[i], DEFAULT_ARM.q_max[i])
        assert lim.velocity == DEFAULT_ARM.v_max[i] and lim.effort == prof.servo.tau_max[i]
    assert "capsule" not in shipped_urdf()
