"""The twin's accuracy settings, which load without PyBullet (the scenario reader checks them).

``full`` (the default) holds the servo formula's torque over each 1 ms
physics step. ``fast`` steps the physics at :data:`FAST_PHYSICS_STEP` and
takes the servo's damping implicitly (:func:`twin.servo.implicit_torque`):
the explicit formula is unstable at that step (the elbow's ``h k / m`` is
2.4 at 2 ms, past the limit of 2). It reads the position error
:func:`servo_lead` ahead, so the formula answers as late as over the
default's step, and the arm's mass matrix again only once a joint has moved
:data:`FAST_MASS_REUSE_RAD`. It also lets a block at rest sleep (the gripped
one is kept awake), and stops the contact solver at a residual of
:data:`FAST_SOLVER_RESIDUAL`. ``docs/twin.md`` ("Fast mode") says what it changes and
how far from ``full`` it was measured.
"""

#: The accuracy settings, the default first.
ACCURACY = ("full", "fast")
#: The default's physics step (s).
FULL_PHYSICS_STEP = 0.001
#: The fast mode's physics step (s). The ``ideal`` control keeps the step it is given (1 ms): its error is
#: the interpolation's across the tick, which a longer step doubles.
FAST_PHYSICS_STEP = 0.002
#: The physics steps (s) a caller may state beside accuracy "fast": the default's, as the library's base states
#: it, and the fast step itself.
STATED_WITH_FAST = (FULL_PHYSICS_STEP, FAST_PHYSICS_STEP)
#: The fast mode's servo reads the position this far (rad) from where it read the arm's mass matrix last
#: before it reads the matrix again (``docs/twin.md``, "Fast mode").
FAST_MASS_REUSE_RAD = 0.01
#: The fast mode's contact solver stops iterating once its residual is under this (PyBullet's default, kept by
#: the default mode: 1e-7); ``docs/twin.md`` ("Contacts and the solver") gives what it moved.
FAST_SOLVER_RESIDUAL = 1e-5


def fast_physics_step(model: str) -> float:
    """The fast mode's physics step for a servo ``model``: FAST_PHYSICS_STEP, and 1 ms for the ``ideal`` control."""
    return FULL_PHYSICS_STEP if model == "ideal" else FAST_PHYSICS_STEP


def servo_lead(physics_step: float) -> float:
    """How far ahead (s) the fast step takes the servo's position error: the formula held over a step of
    ``h`` answers, on average, ``h / 2`` late; the default's step ``FULL_PHYSICS_STEP / 2`` late. Taken
    ``(h - FULL_PHYSICS_STEP) / 2`` ahead along the joint speed, the fast step answers as late as the
    default's does."""
    return (physics_step - FULL_PHYSICS_STEP) / 2
