"""Logs and what is done with them: the format, recording a run, importing a foreign log,
comparing two logs, replaying one against the twin, calibrating the twin from one, and plots."""
