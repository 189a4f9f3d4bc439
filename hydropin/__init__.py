"""hydropin: Pinocchio-backed multibody hydraulics.

Annotated URDF -> :func:`load_robot` -> :class:`Robot` -> :class:`Simulator` (with :class:`SimOptions`) or
:func:`simulate` -> :class:`Trajectory`. Heavy optional parts (viewer, plots, compiled engine, design tools)
are imported on use.
"""

import sys as _sys

from hydropin.cache import clear_caches
from hydropin.errors import HydropinError, HydropinWarning
from hydropin.model.loader import load_robot
from hydropin.model.robot import Cylinder, Fluid, Robot, State, bundled_robots, cylinder_kinematics
from hydropin.physics import inputs, representations
from hydropin.physics.kinematics import CylinderKinematics
from hydropin.physics.plant import control, environment, targets
from hydropin.results.trajectory import Trajectory
from hydropin.simulation.options import SimOptions
from hydropin.simulation.simulate import PreparedRun, prepare, simulate
from hydropin.simulation.simulator import Simulator

# The user-facing modules keep their short import paths (``import hydropin.inputs``,
# ``from hydropin.control import position``) now that they live in their layers.
for _name, _module in {"inputs": inputs, "representations": representations, "control": control,
                       "environment": environment, "targets": targets}.items():
    _sys.modules.setdefault(f"hydropin.{_name}", _module)
del _name, _module

__version__ = "0.1.0"

__all__ = ["HydropinError", "HydropinWarning", "Cylinder", "CylinderKinematics", "Fluid", "Robot", "State",
           "Trajectory", "bundled_robots", "control", "cylinder_kinematics", "environment", "inputs", "load_robot",
           "representations", "simulate", "targets", "viz", "simulate_batch", "prepare", "PreparedRun", "clear_caches",
           "SimOptions", "Simulator"]


def __getattr__(name):
    # Lazy to keep `import hydropin` to the core (no cycle): `hp.viz` adds the viewer package (xml.etree;
    # meshcat itself waits for the first viewer), `simulate_batch` adds hydropin.simulation.batch only (casadi waits
    # for the first compiled kernel).
    if name == "viz":
        import importlib

        return importlib.import_module("hydropin.viz")
    if name == "simulate_batch":
        from hydropin.simulation.batch import simulate_batch

        return simulate_batch
    raise AttributeError(f"module 'hydropin' has no attribute {name!r}")
