"""The twin's accuracy settings, which load without PyBullet (the scenario reader checks them).

``full`` (the default) holds the servo formula's torque over each 1 ms
physics step. ``fast`` steps the physics at :data:`FAST_PHYSICS_STEP` and
takes the servo's damping implicitly (:func:`twin.servo.implicit_torque`):
the explicit formula is unstable at that step (the elbow's ``h k / m`` is
2.4 at 2 ms, past the limit of 2). It also lets a block at rest sleep (the
gripped one is kept awake). ``docs/twin.md`` ("Fast mode") says what it
changes and how far from ``full`` it was measured.
"""

#: The accuracy settings, the default first.
ACCURACY = ("full", "fast")
#: The fast mode's physics step (s). The ``ideal`` control keeps the step it is given (1 ms): its error is
#: the interpolation's across the tick, which a longer step doubles.
FAST_PHYSICS_STEP = 0.002
#: The physics steps (s) a caller may state beside accuracy "fast": the default's, as the library's base states
#: it, and the fast step itself.
STATED_WITH_FAST = (0.001, FAST_PHYSICS_STEP)


def fast_physics_step(model: str) -> float:
    """The fast mode's physics step for a servo ``model``: FAST_PHYSICS_STEP, and 1 ms for the ``ideal`` control."""
    return 0.001 if model == "ideal" else FAST_PHYSICS_STEP
