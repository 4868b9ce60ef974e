"""Hardware in the loop: the PyBullet twin behind the emulated firmware, against the twin run directly."""
import pytest

pytest.importorskip("pybullet")

from hardware.emulator import Emulator  # noqa: E402
from hardware.serial_robot import SerialRobot  # noqa: E402
from planner import build_plan, check_robots_match  # noqa: E402
from scenarios.cli.emulate import make_backend  # noqa: E402
from twin import TwinRobot  # noqa: E402

#: Joint agreement between the twin run directly and the twin behind the link.
#: The link quantizes every setpoint to 1 micro-radian (<= 0.5 urad error); the
#: twin's PD servos and contacts carry such differences on, and we saw at most
#: ~7e-5 rad over the whole default plan. 1e-3 rad (0.057 deg, < 0.7 mm at the
#: cup at full reach) stays 15x above that and 15x below the 1-2 cm defects the
#: rig exists to find. Latency aside: the link is lockstep, tick k's feedback
#: is the same physics step on both paths.
JOINT_TOL = 1e-3


@pytest.mark.slow
def test_twin_behind_the_emulator_matches_the_twin_direct():
    samples = build_plan().sample(0.01)
    with Emulator(make_backend("twin", "nominal")) as emu:
        # the firmware's 200 ms watchdog is a real-time check this test does not make (the watchdog tests do):
        # on a loaded CI machine the GIL holder of this one process was once preempted long enough to trip it
        # (no SETPOINT for 200 ms at tick 123), so the link asks for 2 s and the test stays about the numbers
        linked = SerialRobot(emu.port, pace=False, feedback_timeout=0.08, watchdog_ms=2000)
        # a FEEDBACK that misses its budget on a loaded machine is read again a tick late (its firmware time
        # repeats): the bound is for the ticks with fresh feedback, and those must be nearly all of them;
        # commands, labels, suction and gripping must agree too
        report = check_robots_match(TwinRobot("nominal"), linked, samples, joint_tol=JOINT_TOL, min_fresh=0.99)
        meta = linked.metadata()
    assert report.ticks == len(samples)
    # no timing assertion: on a shared machine a FEEDBACK may still miss the 80 ms budget now and then
    assert meta["crc_errors"] == 0 and meta["frames_received"] >= len(samples)
