"""``python -m scenarios``: the ``rig`` command line, for environments without the entry point."""
import sys

from .cli.main import main

sys.exit(main())
