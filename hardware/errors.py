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
    """

    def __init__(self, message: str, *, kind: str):
        RobotFault.__init__(self, message, kind=kind)
