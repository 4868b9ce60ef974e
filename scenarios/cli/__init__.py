"""``rig``, the command line: one module per command group; :mod:`scenarios.cli.main` builds the parser
from each module's ``register(sub)`` and turns every error into one ``rig:`` line and an exit code."""
