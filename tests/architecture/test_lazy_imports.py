"""Start-up stays cheap: what ``import hydropin``, the core API and ``hydropin --version`` import.

Each check runs a fresh interpreter, so that an eager import added anywhere on the path (a module-level
``import casadi`` in a layer the facade reaches) fails here rather than slowing every process that imports
hydropin (benchmarks/bench_startup.py measures the times).
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

import hydropin as hp

ROOT = Path(__file__).resolve().parents[2]

#: Needed by no robot load and no run from cached kernels: imported by the functions that use them.
HEAVY = ("casadi", "matplotlib", "pandas", "pymoo", "dask", "meshcat", "lxml", "scipy.integrate", "yourdfpy",
         "trimesh")


def loaded(code: str, names=HEAVY) -> list[str]:
    """Which of ``names`` are in ``sys.modules`` after ``code`` ran in a fresh interpreter of this checkout."""
    probe = f"{code}\nimport sys\nprint(sorted(m for m in {tuple(names)!r} if m in sys.modules))"
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    res = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    return ast.literal_eval(res.stdout.strip().splitlines()[-1])


def test_import_hydropin_imports_no_heavy_package():
    assert loaded("import hydropin", HEAVY + ("pinocchio", "numpy")) == []


def test_the_core_api_imports_no_heavy_package():
    # Everything loading a robot and running it imports (names resolved, nothing run yet).
    assert loaded("import hydropin as hp\nhp.load_robot, hp.simulate, hp.Simulator, hp.Trajectory") == []


def test_version_imports_neither_pinocchio_nor_numpy():
    code = ("import contextlib, io\nfrom hydropin.apps.cli import main\nout = io.StringIO()\n"
            "with contextlib.redirect_stdout(out):\n    assert main(['--version']) == 0\n"
            f"assert out.getvalue() == 'hydropin {hp.__version__}\\n', out.getvalue()")
    assert loaded(code, ("pinocchio", "numpy")) == []


def test_a_command_imports_only_its_own_modules():
    # `hydropin simulate` builds the options of simulate alone: not the design tools, the viewer, the inspector.
    code = "from hydropin.apps.cli import build_parser\nbuild_parser('simulate').parse_args(['simulate', 'x'])"
    assert loaded(code, ("hydropin.design", "hydropin.viz", "hydropin.apps.info_cli", "hydropin.apps.design_cli",
                         "hydropin.apps.studies")) == []


@pytest.mark.parametrize("name", hp.__all__)
def test_every_public_name_is_listed_and_resolves(name):
    assert name in dir(hp)
    assert getattr(hp, name) is not None


def test_the_short_module_paths_are_the_layer_modules():
    import hydropin.control
    import hydropin.inputs
    import hydropin.representations.base

    import hydropin.physics.inputs
    import hydropin.physics.plant.control
    from hydropin.physics.representations import base

    assert hydropin.inputs is hydropin.physics.inputs is hp.inputs
    assert hydropin.control is hydropin.physics.plant.control
    assert hydropin.representations.base is base
    assert hydropin.inputs.__spec__.name == "hydropin.physics.inputs"   # its own spec, not the alias's


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        hp.no_such_name  # noqa: B018
    assert not hasattr(hp, "__wrapped__")   # what inspect and doctest probe: no import attempted
