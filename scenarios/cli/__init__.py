"""``rig``, the command line: one module per command group, :mod:`.main` ties them together."""
from .main import main

__all__ = ["main"]
