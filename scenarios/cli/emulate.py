"""``rig emulate``: a shim until its parser moves here from :mod:`hardware.emulator`."""
from hardware.emulator import add_parser


def register(sub) -> None:
    add_parser(sub)
