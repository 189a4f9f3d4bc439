"""hypothesis fuzzes annotation files (TOML and URDF) and design spaces: a HydropinError or a result, never
another exception, within 10 s per case."""


from __future__ import annotations

import json
import math
import time
from xml.sax.saxutils import quoteattr

import pytest
from _hostile import CYL_ATTRS, ROBOT_ATTRS, _attrs, mini_urdf

import hydropin as hp
from hydropin import errors
from hydropin.design.sweep import sweep_from_file

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

FUZZ = settings(max_examples=50, deadline=10_000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.filter_too_much])

ROBOT_FIELDS = ("version", "bulk_modulus", "bulk_modulus_slope", "supply_pressure", "tank_pressure", "joint_damping",
                "valve_regularization", "end_effector")
CYL_FIELDS = ("name", "cap_area", "head_area", "stroke", "cap_dead_volume", "head_dead_volume", "flow_coefficient",
              "viscous_friction", "mid_length")
VALID = {"version": 1, "bulk_modulus": 1.5e9, "bulk_modulus_slope": 0.0, "supply_pressure": 7e6, "tank_pressure": 0.0,
         "joint_damping": 363.0, "valve_regularization": 0.0, "end_effector": "tip", "name": "cyl1", "cap_area": 7e-4,
         "head_area": 5.4e-4, "stroke": 0.075, "cap_dead_volume": 2e-6, "head_dead_volume": 2e-6,
         "flow_coefficient": 1.63e-7, "viscous_friction": 0.0, "mid_length": 0.25}

#: hostile scalars: magnitudes, signs, non-finite values, bools, text, huge integers, empty things
hostile = st.one_of(
    st.sampled_from([0, -1, 1, 1e300, -1e300, 1.5e9, 1e-300, 5e-324, math.inf, -math.inf, math.nan, True, False,
                     "", "1e3", "abc", "0x10", 10 ** 30, -(10 ** 30), 2 ** 63, 10 ** 400]),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(min_value=-(10 ** 20), max_value=10 ** 20),
    st.text(max_size=8),
    st.lists(st.floats(-10, 10), max_size=4),
    st.dictionaries(st.sampled_from(["link", "xyz", "a"]), st.integers(-3, 3), max_size=2),
)
field_name = st.one_of(st.sampled_from(ROBOT_FIELDS + CYL_FIELDS), st.from_regex(r"[a-z_]{1,10}", fullmatch=True))


def _value(field: str, draw_hostile, use_valid: bool):
    return VALID[field] if use_valid and field in VALID else draw_hostile


GOOD_VALUES = {"bulk_modulus": [1.5e9, 1e9], "bulk_modulus_slope": [0.0, 8.0], "supply_pressure": [7e6, 2e7],
               "tank_pressure": [0.0, 1e5], "joint_damping": [0.0, 363.0], "valve_regularization": [0.0, 1e4],
               "cap_area": [7e-4, 1e-3], "head_area": [5.4e-4, 3e-4], "stroke": [0.075, 0.2],
               "mid_length": [0.25, 0.26],
               "flow_coefficient": [1.63e-7, 0.0], "viscous_friction": [0.0, 100.0]}


@st.composite
def annotation(draw):
    """(robot-level fields, cylinder fields, base xyz, nominal table): the valid template with one to
    three fields replaced (a plausible value, a hostile one) or deleted, or unknown fields added."""
    robot = {f: VALID[f] for f in ROBOT_FIELDS if f in VALID}
    cyl = {f: VALID[f] for f in CYL_FIELDS if f != "mid_length"}
    for _ in range(draw(st.integers(1, 3))):
        target = draw(st.sampled_from([robot, cyl]))
        key = draw(field_name)
        action = draw(st.sampled_from(["hostile", "hostile", "good", "delete"]))
        if action == "delete":
            target.pop(key, None)
        elif action == "good" and key in GOOD_VALUES:
            target[key] = draw(st.sampled_from(GOOD_VALUES[key]))
        else:
            target[key] = draw(hostile)
    xyz = draw(st.one_of(st.just([0.0, 0.0, 0.15]), st.just([0.0, 0.0, 0.15]),
                         st.lists(hostile, min_size=0, max_size=4)))
    nominal = draw(st.one_of(st.just({}), st.dictionaries(st.sampled_from(["joint1", "elbow"]),
                                                          st.one_of(hostile, st.floats(-0.2, 0.2)), max_size=2)))
    return robot, cyl, xyz, nominal


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    raise TypeError(value)


def _outcome(load):
    """A result or a HydropinError: anything else (or more than 10 s) fails the test."""
    start = time.perf_counter()
    try:
        load()
    except hp.HydropinError:
        pass
    assert time.perf_counter() - start < 10.0


def _load_and_step(path):
    """Load, build the rest state, and take a few fixed steps: deeper code sees the numbers too."""
    robot = hp.load_robot(path)
    x0 = robot.rest_state(strict=False)
    hp.simulate(robot, x0, 5e-4, hp.inputs.step(1e-3), method="RK4", dt=1e-4, progress=False)


@FUZZ
@given(annotation())
def test_fuzz_sidecar_annotations(tmp_path, case):
    robot, cyl, xyz, nominal = case
    (tmp_path / "plain.urdf").write_text(mini_urdf(hydraulics=False), encoding="utf-8")
    lines = ["[hydraulics]", 'urdf = "plain.urdf"'] + [f"{k} = {_toml(v)}" for k, v in robot.items()]
    if nominal:
        lines += ["[hydraulics.nominal]"] + [f"{k} = {_toml(v)}" for k, v in nominal.items()]
    lines += ["[[hydraulics.cylinder]]"] + [f"{k} = {_toml(v)}" for k, v in cyl.items()]
    lines += [f'base = {{ link = "pedestal", xyz = {_toml(xyz)} }}',
              'rod_end = { link = "link1", xyz = [0.2, 0.0, 0.0] }']
    path = tmp_path / "fuzz.hydro.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    _outcome(lambda: _load_and_step(path))


@FUZZ
@given(annotation(), st.sampled_from(["4", "-4", "0", "1e300", "nan"]), st.sampled_from(["-3", "0", "1e300"]))
def test_fuzz_urdf_annotations(tmp_path, case, mass, lower):
    robot, cyl, xyz, nominal = case

    def text(v):
        return " ".join(map(str, v)) if isinstance(v, list) else str(v)

    extra = "".join(f'<hydro:nominal joint={quoteattr(k)} position={quoteattr(text(v))}/>' for k, v in nominal.items())
    urdf = mini_urdf(robot={k: None for k in ROBOT_ATTRS}, cyl={k: None for k in CYL_ATTRS}, extra=extra,
                     base=text(xyz), mass=mass, lower=lower, upper="3")
    # the attribute sets drawn above replace the template's
    urdf = urdf.replace("<hydro:hydraulics >", f"<hydro:hydraulics {_attrs({k: text(v) for k, v in robot.items()})}>")
    urdf = urdf.replace("<hydro:cylinder >", f"<hydro:cylinder {_attrs({k: text(v) for k, v in cyl.items()})}>")
    path = tmp_path / "fuzz.urdf"
    path.write_text(urdf, encoding="utf-8")
    _outcome(lambda: _load_and_step(path))


VARIABLE_KEYS = ("name", "cylinder", "field", "component", "bounds", "lower", "upper", "offset", "scale", "description")
FIELDS = ("base_point", "rod_point", "cap_area", "stroke", "mid_length", "supply_pressure", "bulk_modulus", "pump")
GOOD_VARIABLES = [
    {"name": "b1", "cylinder": "cyl1", "field": "rod_point", "component": "x", "bounds": [0.15, 0.3]},
    {"name": "a2", "cylinder": "cyl2", "field": "base_point", "component": "x", "bounds": [0.2, 0.35]},
    {"name": "ps", "field": "supply_pressure", "bounds": [5e6, 9e6]},
]
GOOD_TABLE_VALUES = {
    "method": st.sampled_from(["grid", "lhs", "random"]), "n": st.integers(1, 5), "seed": st.integers(0, 99),
    "points": st.one_of(st.integers(1, 3), st.lists(st.integers(1, 3), min_size=1, max_size=3)),
    "names": st.just(["e1", "e2"]), "weights": st.just({"e1": 0.5, "e2": 0.5}), "case": st.sampled_from(["I", "II"]),
    "normalize": st.booleans(), "engine": st.sampled_from(["reference", "auto"]),
    "representation": st.sampled_from(["pressure", "casimir", "reduced"]), "amplitude": st.sampled_from([1e-3, 0.0]),
    "duration": st.sampled_from([0.01, 0.02]), "n_samples": st.integers(2, 21), "rtol": st.sampled_from([1e-6, 1e-7]),
    "dt": st.sampled_from([1e-4, 1e-3]),
}


@st.composite
def design_space(draw):
    """A valid space and plan with a few fields replaced by hostile values, unknown keys or tables."""
    variables = [dict(v) for v in draw(st.lists(st.sampled_from(GOOD_VARIABLES), min_size=1, max_size=3,
                                                unique_by=lambda v: v["name"]))]
    tables = {"sweep": {"method": "lhs", "n": 3, "seed": 0},
              "objectives": {"names": ["e1", "e2"], "engine": "reference"},
              "step": {"duration": 0.01, "n_samples": 11}}
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(["variable", "sweep", "objectives", "step", "top"]))
        if where == "variable":
            var = draw(st.sampled_from(variables))
            key = draw(st.one_of(st.sampled_from(VARIABLE_KEYS), st.from_regex(r"[a-z]{1,6}", fullmatch=True)))
            if draw(st.booleans()) and key in var:
                del var[key]
            else:
                var[key] = draw(st.one_of(hostile, st.sampled_from(FIELDS), st.lists(hostile, min_size=2, max_size=2)))
        elif where == "top":
            tables[draw(st.sampled_from(["sweeep", "objective", "variables_", "steps"]))] = {"n": 3}
        else:
            key = draw(st.sampled_from(sorted({"sweep": ("method", "n", "seed", "points"),
                                               "objectives": ("names", "weights", "case", "normalize", "engine",
                                                              "representation"),
                                               "step": ("amplitude", "duration", "n_samples", "rtol", "dt",
                                                        "method")}[where])))
            good = GOOD_TABLE_VALUES.get(key, st.just("RK45"))
            tables[where][key] = draw(st.one_of(hostile, good, st.sampled_from([10 ** 7, 10 ** 12, -1, "x", True])))
    return variables, tables


@FUZZ
@given(design_space())
def test_fuzz_design_spaces(paper, tmp_path, case):
    variables, tables = case
    lines = ['name = "fuzz"']
    for name, table in tables.items():
        lines += [f"[{name}]"] + [f"{k} = {_toml(v)}" for k, v in table.items()]
    for var in variables:
        lines += ["[[variables]]"] + [f"{k} = {_toml(v)}" for k, v in var.items()]
    path = tmp_path / "fuzz-space.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")

    def run():
        problem, plan = sweep_from_file(path, paper)
        X = plan.samples(problem.space)
        assert X.ndim == 2 and X.shape[1] == problem.space.dim
        if len(X):
            try:
                problem.space.robot_at(paper, X[0])
            except errors.DesignError:
                pass

    _outcome(run)
