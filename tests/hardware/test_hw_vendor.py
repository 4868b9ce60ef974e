"""The vendor SDK adapter against a stand-in SDK object."""
import numpy as np
import pytest

from hardware.errors import ConfigError, HardwareFault
from helpers import StandInSDK
from hardware.vendor import VendorRobot
from planner import RobotFault, build_plan, run_plan


@pytest.fixture(scope="module")
def samples():
    return build_plan().sample(0.01)


def test_default_plan_runs_through_the_adapter(samples):
    sdk = StandInSDK()
    ticks = []
    with VendorRobot(sdk, units="deg", pace=False) as robot:
        res = run_plan(samples, robot, ticks.append)
        meta = robot.metadata()
    assert res.ticks == len(samples) == len(sdk.calls) == meta["moves"]
    # segment style: each move goes from the previous setpoint to the new one, in degrees
    np.testing.assert_allclose(sdk.calls[5][0], np.degrees(samples.q[4]))
    np.testing.assert_allclose(sdk.calls[5][1], np.degrees(samples.q[5]))
    np.testing.assert_allclose(ticks[6].feedback.q, samples.q[5], atol=1e-12)
    assert not sdk.pump and any(t.feedback.suction for t in ticks)


def test_sdk_failure_is_a_robot_fault_and_keeps_suction(samples):
    k = int(np.flatnonzero(samples.labels == "A=>B")[5])
    sdk = StandInSDK(fail_at=k)
    with VendorRobot(sdk, units="deg", pace=False) as robot:
        with pytest.raises(RobotFault, match=r"StandInSDK.move\(q_from, q_to\) failed: OSError: servo bus") as e:
            run_plan(samples, robot)
    assert e.value.kind == "vendor_error" and isinstance(e.value.__cause__, OSError)
    assert sdk.stopped and sdk.pump  # stop() called, the block still held


def test_other_styles_and_mapping_feedback():
    class Target:
        def __init__(self):
            self.q, self.got = np.zeros(6), []

        def syncFeedback(self):
            return {"position": self.q.tolist(), "velocity": [0.5] * 6, "suction": True}

        def move(self, q):
            self.got.append(q)
            self.q = np.asarray(q)

    sdk = Target()
    with VendorRobot(sdk, move_style="target", suction=lambda on: None, pace=False) as robot:
        robot.send_setpoint(np.full(6, 0.1), True)
        robot.wait_tick()
        fb = robot.read_feedback()
        robot.stop()  # no sdk.stop(): holds by moving to the measured joints
    np.testing.assert_allclose(fb.q, 0.1)
    assert fb.qd.tolist() == [0.5] * 6 and fb.suction
    np.testing.assert_allclose(sdk.got[-1], 0.1)


def test_clear_errors():
    with pytest.raises(ConfigError, match="has no syncFeedback\\(\\) method"):
        VendorRobot(object())
    with pytest.raises(ConfigError, match="move_style"):
        VendorRobot(StandInSDK(), move_style="teleport")

    class NoPump(StandInSDK):
        setSuction = None

    with VendorRobot(NoPump(), pace=False) as robot:
        with pytest.raises(HardwareFault, match="no suction method") as e:
            robot.send_setpoint(np.zeros(6), True)
    assert e.value.kind == "vendor_unsupported"

    class Bad(StandInSDK):
        def syncFeedback(self):
            return [1, 2, 3]

    with pytest.raises(HardwareFault, match="expected 6 finite joint angles"):
        VendorRobot(Bad()).connect()
