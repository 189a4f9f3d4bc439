"""Double-rod (A− = A+) and plunger (A− = 0) cylinders (issue 24, C.15), in every representation and both engines.

The RHS of both engines against the independent RHS of ``test_rhs_independent`` (own kinematics, dynamics
and valve law, typed in from physics.md) with the areas changed. A plunger has no head chamber: its head
port carries no flow, so the independent RHS sets its head state's rate to zero (docs/circuits.md §1).
What cannot stay exact is refused by name: the Casimir ``reference="area"`` (ln(V−/A−) with A− = 0).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_rhs_independent import AM, AP, D, assert_rhs_close, own_rhs, planar_setup, random_states, to_rep

import hydropin as hp
from hydropin.engines.compiled.engine import get_kernel
from hydropin.engines.reference import ReferenceRHS
from hydropin.physics.schema import pack_params

#: (name, head areas of cyl1 and cyl2) [m²]
VARIANTS = [("double-rod both", (AP, AP)), ("double-rod and single-rod", (AP, AM)),
            ("plunger and single-rod", (0.0, AM)), ("plunger and double-rod", (0.0, AP))]


def _robot(heads):
    robot = hp.load_robot("paper_2dof")
    for i, a in enumerate(heads):
        robot = robot.replace_cylinder(i, head_area=a)
    return robot


@pytest.mark.parametrize("representation", ["pressure", "casimir", "reduced"])
@pytest.mark.parametrize("name,heads", VARIANTS, ids=[v[0] for v in VARIANTS])
def test_area_ratio_rhs_equals_independent_rhs(name, heads, representation, rng):
    robot = _robot(heads)
    kin, dyn, hyd, qnom, m = planar_setup("paper_2dof")
    hyd.Am = np.array(heads, dtype=float)
    n = len(qnom)
    ref_kernel = get_kernel(robot, representation).impl
    P = pack_params(robot)
    for k, x in enumerate(random_states(rng, qnom, m, n, kin, hyd, 6)):
        u = rng.uniform(-1e-3, 1e-3, m)
        xr = to_rep(x, hyd, kin, n, m, representation)
        want = own_rhs(hyd, kin, dyn, xr, u, np.zeros(3), n, m, representation, damping=D * np.ones(n))
        for i, a in enumerate(heads):
            if a == 0.0:
                want[2 * n + m + i] = 0.0    # no head chamber: the head state does not move
        what = f"{name} {representation} state {k}"
        assert_rhs_close(ReferenceRHS(robot, representation, hp.inputs.step(u))(0.0, xr), want, n, "reference " + what)
        assert_rhs_close(np.asarray(ref_kernel.eval_rhs(xr, u, P)).ravel(), want, n, "compiled " + what)


@pytest.mark.parametrize("name,heads", VARIANTS, ids=[v[0] for v in VARIANTS])
def test_area_ratio_runs_agree_across_forms_and_engines(name, heads):
    """A valve step from rest: the three forms and two engines give the same motion (1e-9 m of piston,
    1e-6 relative in pressure); a plunger's head pressure stays where it started."""
    robot = _robot(heads)
    x0 = robot.rest_state(strict=False)
    te = np.linspace(0, 0.05, 11)
    runs = {(rep, eng): hp.simulate(robot, x0, 0.05, hp.inputs.step([1e-3, -5e-4]), engine=eng, representation=rep,
                                    method="RK45", rtol=1e-10, t_eval=te)
            for rep in ("pressure", "casimir", "reduced") for eng in ("reference", "compiled")}
    base = runs["pressure", "reference"]
    assert np.ptp(base.x[:, 0]) > 1e-5                          # it moved
    for key, tr in runs.items():
        np.testing.assert_allclose(tr.x, base.x, atol=1e-9, err_msg=str(key))
        np.testing.assert_allclose(tr.p_cap, base.p_cap, rtol=1e-6, atol=1.0, err_msg=str(key))
        for i, a in enumerate(heads):
            if a == 0.0:
                np.testing.assert_allclose(tr.p_head[:, i], x0.p_head[i], rtol=1e-9, err_msg=str(key))


def test_equal_areas_and_plungers_are_accepted_and_beyond_refused():
    """A− = A+ and A− = 0 load; A− > A+ and A− < 0 are refused naming the field and the rule; the Casimir
    area reference is refused for a plunger by its name, and accepted for a double-rod cylinder."""
    paper = hp.load_robot("paper_2dof")
    assert _robot((AP, AP)).params.head_area[0] == AP
    assert _robot((0.0, AM)).params.head_area[0] == 0.0
    with pytest.raises(hp.HydropinError, match="head_area.*at most"):
        paper.replace_cylinder("cyl1", head_area=1.1 * AP)
    with pytest.raises(hp.HydropinError, match="head_area.*>= 0"):
        paper.replace_cylinder("cyl1", head_area=-1e-4)
    with pytest.raises(hp.HydropinError, match="cyl1.*mid"):
        hp.representations.get_representation("casimir", _robot((0.0, AM)), reference="area")
    hp.representations.get_representation("casimir", _robot((AP, AP)), reference="area")


def test_sidecar_with_double_rod_and_plunger(tmp_path):
    """The annotation file takes head_area = cap_area and head_area = 0 (the robot loads and rests)."""
    paper = hp.load_robot("paper_2dof")
    double = paper.replace_cylinder("cyl1", head_area=AP).replace_cylinder("cyl2", head_area=0.0)
    path = tmp_path / "two.hydro.toml"
    double.save_sidecar(path)
    back = hp.load_robot(path)
    np.testing.assert_array_equal(back.params.head_area, [AP, 0.0])
    back.rest_state(strict=False)
