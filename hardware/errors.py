"""Exceptions of the hardware package.

One root, :class:`HardwareError`, for everything :mod:`hardware` raises on
purpose (in the spirit of ``gymnasium/error.py``). Configuration and codec
problems are plain ``HardwareError`` subclasses. Anything that stops a run
(feedback timeout, lost device, firmware reset, fault bits, a refused
handshake) is a :class:`HardwareFault`, which is *also* the planner's one
fault type :class:`planner.errors.RobotFault`, so the state machine answers it
like a fault on any other backend. ``kind`` names what happened; the message
names the port URL, the message type or field, and what was expected.
"""
from __future__ import annotations

from planner.errors import RobotFault


class HardwareError(Exception):
    """Root of every error raised on purpose by :mod:`hardware`."""


class ConfigError(HardwareError, ValueError):
    """A constructor argument, CLI flag or scenario key has a wrong value."""


class BusConfigError(ConfigError):
    """A servo-bus description (:mod:`hardware.bus.description`) is wrong.

    ``key``: the key path inside the bus table (``"joint3.ticks_per_rev"``,
    ``"suction.id"``); ``line``: its line in the file when the reader knows it
    (None otherwise); ``detail``: what is wrong and what was expected. The
    scenario reader re-raises it naming the file, ``backend.bus.<key>`` and the line.
    """

    def __init__(self, key: str, detail: str, *, where: str = "bus", line: int | None = None):
        self.key, self.detail, self.where, self.line = key, detail, where, line
        super().__init__(f"{where}" + (f":{line}" if line else "") + f": {key}: {detail}")


class UnknownServoIdError(ConfigError):
    """A fault of the bus emulator names a servo id where it could never reach the host: ``field`` (the
    fault's field, ``alarm_id``), ``servo_id`` (as given), ``ids`` (the joints' ids), ``suction_id`` (the
    suction's servo, or None), ``family`` and ``joints_only`` (the fault shows only on a joint's servo: an
    alarm or a load the host reads in the tick's sync read). ``known`` says which ids may be given, in
    words; ``why`` says what is wrong with this one."""

    def __init__(self, field: str, servo_id: int, ids, family: str, suction_id: int | None = None,
                 joints_only: bool = False):
        self.field, self.servo_id, self.ids, self.family = field, servo_id, list(ids), family
        self.suction_id, self.joints_only = suction_id, bool(joints_only)
        self.known = f"{', '.join(map(str, self.ids))} (the joints)" + (
            f" and {suction_id} (the suction)" if suction_id is not None and suction_id not in self.ids
            and not joints_only else "")
        if joints_only and servo_id == suction_id:
            self.why = (f"id {servo_id} is the suction's servo, whose alarms and load the host never reads (it "
                        f"reads them from the joints' servos, in the tick's sync read); give one of {self.known}")
        elif joints_only:
            self.why = f"the {family} bus has no joint of that id; it takes a joint's id: {self.known}"
        else:
            self.why = f"the {family} bus has no servo of that id; its ids are {self.known}"
        super().__init__(f"bus faults.{field} {servo_id}: {self.why}")


class CodecError(HardwareError, ValueError):
    """Bytes that are not a valid frame or message (bad sync, CRC, length, field)."""


class HardwareFault(HardwareError, RobotFault):
    """A link or firmware fault that stops a run. ``kind`` says which.

    Kinds raised by :class:`hardware.serial_robot.SerialRobot`:

    ``port_unavailable``  the URL cannot be opened (missing device, bad URL)
    ``port_busy``         another process holds the port (exclusive lock)
    ``handshake``         no HELLO_REPLY, or protocol version / joint count / limits mismatch
    ``fault_latched``     the firmware refuses ENABLE until CLEAR_FAULT (e.g. after a watchdog trip)
    ``feedback_timeout``  too many consecutive ticks without the FEEDBACK frame answering them
    ``feedback_late``     FEEDBACK keeps coming but answers older setpoints (link latency)
    ``link_corrupt``      bytes arrive but frames fail their CRC
    ``device_silent``     not a single byte from the device for the miss budget (stalled firmware)
    ``device_gone``       the port reports an I/O error or closes (unplugged, emulator gone)
    ``firmware_reset``    the firmware announced a new boot, or its clock went backwards
    ``sequence_jump``     FEEDBACK acknowledges a setpoint the host never sent
    ``watchdog``          the firmware's watchdog fault bit is set
    ``fault_bits``        any other firmware fault bit is set
    ``refused``           the firmware NAKed a command (status code in the message)
    ``no_reply``          no ACK to STOP or CLEAR_FAULT in time
    ``not_connected``     a method was called before connect() or after close()

    Kinds raised by :class:`hardware.bus.robot.BusRobot` (Dynamixel, Feetech buses); the message names
    the joint, the servo id and the key of the bus description that holds it:

    ``servo_silent``      an id sends no status packet (ping on connect, or the per-tick read for more
                          ticks in a row than the miss budget): wrong id, baud, cable or power
    ``servo_model``       the model number a ping reports is not the one the description expects
    ``servo_limits``      the position limits read from the control table do not cover the arm model's
    ``bus_corrupt``       status packets arrive but fail their checksum / CRC (miss budget as above)
    ``servo_refused``     a status packet's error field refuses an instruction (range, access, ...)
    ``servo_voltage``     the servo's input-voltage alarm (Dynamixel Hardware Error Status bit 0, Feetech Status bit 0)
    ``servo_sensor``      the servo's hall / position-sensor alarm (Dynamixel bit 1; Feetech bit 1, magnetic encoder)
    ``servo_overheat``    the servo's temperature alarm (Dynamixel bit 2, Feetech bit 2)
    ``servo_encoder``     the servo's motor-encoder alarm (Dynamixel bit 3)
    ``servo_electrical``  the servo's electrical-shock / over-current alarm (Dynamixel bit 4, Feetech bit 3)
    ``servo_overload``    the servo's overload (torque) alarm (Dynamixel, Feetech bit 5): load over its maximum
    ``servo_error``       any other alarm bit
    ``sdk_error``         the vendor SDK raised an exception of its own on a port that is still open
                          (:class:`SdkFault`: which call, the exception)
    ``port_unavailable``, ``port_busy``, ``device_gone``, ``not_connected`` as for the serial link
    """

    def __init__(self, message: str, *, kind: str):
        RobotFault.__init__(self, message, kind=kind)


class SdkFault(HardwareFault):
    """A vendor SDK (``dynamixel_sdk``, ``scservo_sdk``) raised an exception of its own in a call of the rig's
    on a port that is still open: not the device going away. ``sdk`` (the module's name), ``call``
    (``GroupSyncWrite.txPacket``), ``error`` (the exception), ``where`` (the bus and port) and
    ``port_open`` (False when the port was not open, which the message then says)."""

    def __init__(self, where: str, sdk: str, call: str, error: BaseException, port_open: bool = True):
        self.where, self.sdk, self.call, self.error, self.port_open = where, sdk, call, error, port_open
        why = (f"the port is still open: not a device that went away; is this {sdk} version one the rig works "
               "with?" if port_open else "the port is not open: was the bus connected?")
        super().__init__(f"{where}: {sdk} raised {type(error).__name__} in {call}(): {error} ({why})",
                         kind="sdk_error")
