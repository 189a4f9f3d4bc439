"""Layer 3, the model: the immutable :class:`~hydropin.model.robot.Robot` and how it is built and checked.

Parts (cylinders, fluid), the circuit a robot has, validation, states and rest states, and
:func:`~hydropin.model.loader.load_robot` (URDF + annotations -> Robot). Imports io, physics, base.
"""
