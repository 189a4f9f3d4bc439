"""hydropin: Pinocchio-backed multibody hydraulics.

Annotated URDF -> :func:`load_robot` -> :class:`Robot` -> :func:`simulate` -> :class:`Trajectory`.
Heavy optional parts (viewer, plots, compiled engine, design tools) are imported on use.
"""

import os as _os

# In a source checkout (not installed), viz/ and robots/ sit beside this folder; setuptools maps
# them to hydropin.viz and hydropin.robots on install. Let `python -m hydropin` from the checkout
# find them the same way.
_here = _os.path.dirname(_os.path.abspath(__file__))
_root = _os.path.dirname(_here)
if not _os.path.isdir(_os.path.join(_here, "viz")) and _os.path.isfile(_os.path.join(_root, "viz", "__init__.py")) \
        and _os.path.isfile(_os.path.join(_root, "pyproject.toml")):
    __path__.append(_root)  # noqa: F821 (package __path__)

# E402: the package's own imports follow the __path__ set-up above on purpose.
from hydropin import control, environment, inputs, targets  # noqa: E402
from hydropin.errors import HydropinError, HydropinWarning  # noqa: E402
from hydropin.kinematics import CylinderKinematics  # noqa: E402
from hydropin.robot import Cylinder, Fluid, Robot, State, bundled_robots, cylinder_kinematics, load_robot  # noqa: E402
from hydropin.simulate import PreparedRun, prepare, simulate  # noqa: E402
from hydropin.trajectory import Trajectory  # noqa: E402

__version__ = "0.1.0"

__all__ = ["HydropinError", "HydropinWarning", "Cylinder", "CylinderKinematics", "Fluid", "Robot", "State",
           "Trajectory", "bundled_robots", "control", "cylinder_kinematics", "environment", "inputs", "load_robot",
           "simulate", "targets", "viz", "simulate_batch", "prepare", "PreparedRun"]


def __getattr__(name):
    # Lazy to keep `import hydropin` to the core (no cycle): `hp.viz` adds the viewer package (xml.etree;
    # meshcat itself waits for the first viewer), `simulate_batch` adds hydropin.batch only (casadi waits
    # for the first compiled kernel).
    if name == "viz":
        import importlib

        return importlib.import_module("hydropin.viz")
    if name == "simulate_batch":
        from hydropin.batch import simulate_batch

        return simulate_batch
    raise AttributeError(f"module 'hydropin' has no attribute {name!r}")
