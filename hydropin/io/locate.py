"""Step 1 of the data flow: where robot files are (bundled robots, example-robot-data, paths).

Finds a robot's URDF or sidecar from what a user types (``paper_2dof``, ``panda``,
``example-robot-data:panda_description/urdf/panda.urdf``, a path) before anything is parsed;
:func:`hydropin.model.robot.load_robot` reads what this module finds.
"""

from __future__ import annotations

import os
from pathlib import Path

from hydropin.errors import RobotNotFoundError

__all__ = ["ERD_PREFIX", "ERD_ENV", "robots_dir", "bundled_robots", "example_robot_data_share",
           "example_robot_data_urdf"]

ERD_PREFIX = "example-robot-data:"
ERD_ENV = "HYDROPIN_EXAMPLE_ROBOT_DATA"


def robots_dir() -> Path:
    """Folder of the bundled robots (package data ``hydropin.robots``)."""
    return Path(__file__).resolve().parent.parent / "robots"


def bundled_robots() -> dict[str, Path]:
    """Bundled robot names mapped to their URDF or sidecar file."""
    out: dict[str, Path] = {}
    folder = robots_dir()
    for path in sorted(folder.glob("*.urdf")) + sorted(folder.glob("*.hydro.toml")):
        name = path.name[: -len(".hydro.toml")] if path.name.endswith(".hydro.toml") else path.stem
        out.setdefault(name, path)
    return out


def example_robot_data_share() -> Path:
    """``.../share`` folder of the installed example-robot-data wheel (ecosystem.md)."""
    env = os.environ.get(ERD_ENV)
    if env:
        path = Path(env)
        if not (path / "example-robot-data").is_dir():
            raise RobotNotFoundError(f"${ERD_ENV}={env} does not contain example-robot-data/; "
                                     "point it at the share folder.")
        return path
    import importlib.metadata as md  # here: reading the installed packages' metadata is slow to import

    try:
        dist = md.distribution("example-robot-data")
    except md.PackageNotFoundError:
        raise RobotNotFoundError(
            "this robot uses example-robot-data, which is not installed; "
            "run `pip install 'hydropin[robots]'` (or set $" + ERD_ENV + " to its share folder)."
        ) from None
    marker = "share/example-robot-data/package.xml"
    hit = next((f for f in (dist.files or []) if f.as_posix().endswith(marker)), None)
    if hit is None:
        raise RobotNotFoundError(
            "example-robot-data is installed but its share/example-robot-data/package.xml was not found; "
            "reinstall it or set $" + ERD_ENV + "."
        )
    return Path(dist.locate_file(hit)).resolve().parent.parent


#: example-robot-data robot names (as its loaders spell them) -> URDF under ``<share>/example-robot-data/robots``.
#: Other names ``X`` are tried as ``X_description/{urdf,robots}/X.urdf``.
ERD_NAMES = {
    "panda": "panda_description/urdf/panda.urdf",
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "ur3_limited": "ur_description/urdf/ur3_joint_limited_robot.urdf",
    "ur5_limited": "ur_description/urdf/ur5_joint_limited_robot.urdf",
    "ur10_limited": "ur_description/urdf/ur10_joint_limited_robot.urdf",
    "hyq": "hyq_description/robots/hyq_no_sensors.urdf",
    "double_pendulum": "double_pendulum_description/urdf/double_pendulum.urdf",
    "double_pendulum_simple": "double_pendulum_description/urdf/double_pendulum_simple.urdf",
    "solo12": "solo_description/robots/solo12.urdf",
    "anymal": "anymal_b_simple_description/robots/anymal.urdf",
    "anymal_c": "anymal_c_simple_description/urdf/anymal.urdf",
    "xarm7": "xarm_description/urdf/xarm7.urdf",
    "so100": "so_arm_description/urdf/so100.urdf",
    "so101": "so_arm_description/urdf/so101.urdf",
    "talos": "talos_data/robots/talos_reduced.urdf",
    "tiago": "tiago_description/robots/tiago.urdf",
    "romeo": "romeo_description/urdf/romeo.urdf",
    "icub": "icub_description/robots/icub_reduced.urdf",
}


def erd_relative(ref: str) -> str | None:
    """``<path>`` under example-robot-data's ``robots/`` for a robot name or a path, or None if unknown.

    ``ref`` is a name (``"panda"``, ``"ur5"``), a path (``"panda_description/urdf/panda.urdf"``),
    either with or without the ``example-robot-data:`` prefix. Needs example-robot-data installed.
    """
    key = ref[len(ERD_PREFIX):] if ref.startswith(ERD_PREFIX) else ref
    robots = example_robot_data_share() / "example-robot-data" / "robots"
    candidates = [key] if key.endswith(".urdf") else [
        *([ERD_NAMES[key]] if key in ERD_NAMES else []),
        f"{key}_description/urdf/{key}.urdf", f"{key}_description/robots/{key}.urdf"]
    return next((c for c in candidates if "/" in c and (robots / c).is_file()), None)


def example_robot_data_urdf(ref: str) -> Path:
    """The URDF file of an example-robot-data robot name or path (see :data:`ERD_NAMES`).

    Raises
    ------
    RobotNotFoundError
        example-robot-data is not installed, or has no such robot.
    """
    rel = erd_relative(ref)
    if rel is None:
        robots = example_robot_data_share() / "example-robot-data" / "robots"
        raise RobotNotFoundError(
            f"{ref}: no such robot or file in example-robot-data ({robots}); names: {sorted(ERD_NAMES)}, "
            f"or a path such as {ERD_PREFIX}panda_description/urdf/panda.urdf."
        )
    return example_robot_data_share() / "example-robot-data" / "robots" / rel


def resolve_urdf_reference(ref: str, relative_to: Path) -> tuple[Path, list[str]]:
    if ref.startswith(ERD_PREFIX):
        return example_robot_data_urdf(ref), [str(example_robot_data_share())]
    path = (relative_to / ref).resolve()
    return path, [str(path.parent)]


def erd_name_available(key: str) -> bool:
    """True if ``key`` names an example-robot-data robot (False when it is not installed)."""
    try:
        return erd_relative(key) is not None
    except RobotNotFoundError:
        return False
