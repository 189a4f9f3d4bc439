"""hydropin: Pinocchio-backed multibody hydraulics.

Annotated URDF -> :func:`load_robot` -> :class:`Robot` -> :func:`simulate` -> :class:`Trajectory`.
Heavy optional parts (viewer, plots, compiled engine, design tools) are imported on use.
"""

from hydropin import inputs
from hydropin.errors import HydropinError
from hydropin.robot import Cylinder, Fluid, Robot, State, bundled_robots, load_robot
from hydropin.simulate import simulate
from hydropin.trajectory import Trajectory

__version__ = "0.1.0"

__all__ = ["HydropinError", "Cylinder", "Fluid", "Robot", "State", "Trajectory", "bundled_robots",
           "inputs", "load_robot", "simulate", "viz", "simulate_batch"]


def __getattr__(name):
    # Lazy: `hp.viz` imports meshcat only when used; `simulate_batch` pulls in the compiled engine.
    if name == "viz":
        import importlib

        return importlib.import_module("hydropin.viz")
    if name == "simulate_batch":
        from hydropin.batch import simulate_batch

        return simulate_batch
    raise AttributeError(f"module 'hydropin' has no attribute {name!r}")
