"""One physics, two engines: a representation defined here only runs everywhere; no import cycles.

The ``asinh`` form below exists in this file alone. It is registered, then simulated on the
reference engine, on the compiled engine (which generates C from the very methods written here)
and in ``simulate_batch``; every run must reproduce the pressure form of the same physics.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import hydropin as hp
from hydropin.errors import OptionError
from hydropin.physics import hydraulics
from hydropin.physics.representations import REPRESENTATIONS, Representation, register

casadi = pytest.importorskip("casadi")
ROOT = Path(__file__).resolve().parents[2]


class AsinhRepresentation(Representation):
    """(h1, h2) = P0 asinh(p±/P0), P0 = p_s / 10: a smooth, bounded-slope map of the pressures.

    ḣ = ṗ / √(1 + (p/P0)²) with ṗ± the pressure form's rates, written out here (not borrowed).
    """

    name = "asinh_test"

    def _p0(self):
        return 0.1 * self.fluid.supply_pressure

    def from_pressures(self, xp, vol_cap, vol_head, p_cap, p_head):
        p0 = self._p0()
        return p0 * xp.arcsinh(p_cap / p0), p0 * xp.arcsinh(p_head / p0)

    def pressures(self, xp, vol_cap, vol_head, h1, h2):
        p0 = self._p0()
        return p0 * xp.sinh(h1 / p0), p0 * xp.sinh(h2 / p0)

    def rates(self, xp, xdot, vol_cap, vol_head, p_cap, p_head, flow_cap, flow_head, h1, h2):
        p, fl, p0 = self.params, self.fluid, self._p0()
        beta_c = hydraulics.bulk_modulus(xp, p_cap, fl.bulk_modulus, fl.bulk_modulus_slope)
        beta_h = hydraulics.bulk_modulus(xp, p_head, fl.bulk_modulus, fl.bulk_modulus_slope)
        dp_c = beta_c / vol_cap * (flow_cap - p.cap_area * xdot)
        dp_h = beta_h / vol_head * (-flow_head + p.head_area * xdot)
        return dp_c / xp.sqrt(1.0 + (p_cap / p0) ** 2), dp_h / xp.sqrt(1.0 + (p_head / p0) ** 2)


@pytest.fixture(scope="module")
def asinh():
    register(AsinhRepresentation)
    yield AsinhRepresentation
    REPRESENTATIONS.pop(AsinhRepresentation.name, None)


T = 0.05
INPUT = hp.inputs.sine([8e-4, -6e-4], 40.0)
T_EVAL = np.linspace(0.0, T, 51)


def _pressures(robot, X, rep):
    n = robot.nq + robot.nv
    r = hp.representations.get_representation(rep, robot)
    out = [r.pressures_from_state(robot, x[:robot.nq], x[n:n + robot.m], x[n + robot.m:]) for x in X]
    return np.array([o[0] for o in out]), np.array([o[1] for o in out])


@pytest.fixture(scope="module")
def pressure_run(paper):
    return hp.simulate(paper, paper.rest_state(), T, INPUT, representation="pressure", rtol=1e-11,
                       t_eval=T_EVAL)


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_user_representation_runs_on_both_engines(paper, asinh, pressure_run, engine):
    tr = hp.simulate(paper, paper.rest_state(), T, INPUT, representation="asinh_test", rtol=1e-11, t_eval=T_EVAL,
                     engine=engine)
    assert tr.representation == "asinh_test"
    assert np.max(np.abs(tr.q - pressure_run.q)) <= 1e-9
    assert np.max(np.abs(tr.p_cap - pressure_run.p_cap)) <= 1.0
    assert np.max(np.abs(tr.p_head - pressure_run.p_head)) <= 1.0
    # The states really are the asinh map (not pressures passed through).
    p0 = 0.1 * paper.fluid.supply_pressure
    n = paper.nq + paper.nv
    np.testing.assert_allclose(tr.states[:, n:n + paper.m], p0 * np.arcsinh(tr.p_cap / p0), rtol=1e-12)


def test_user_representation_in_simulate_batch(paper, asinh, pressure_run):
    designs = [{}, {"cyl1": {"cap_area": 7.4e-4}}]
    res = hp.simulate_batch(paper, designs, duration=T, inputs=INPUT, representation="asinh_test", rtol=1e-11,
                            t_eval=T_EVAL)
    ref = hp.simulate_batch(paper, designs, duration=T, inputs=INPUT, representation="pressure", rtol=1e-11,
                            t_eval=T_EVAL)
    assert res.ok.all() and ref.ok.all()
    for b in range(len(designs)):
        assert np.max(np.abs(res.q[b] - ref.q[b])) <= 1e-9
        pc, _ = res.pressures(b)
        pc_ref, _ = ref.pressures(b)
        assert np.max(np.abs(pc - pc_ref)) <= 1.0
    assert np.max(np.abs(res.q[0] - pressure_run.q)) <= 1e-9
    # The variant is a different design: its motion differs from the nominal one.
    assert np.max(np.abs(res.q[1] - res.q[0])) > 1e-6


def test_register_refuses_what_is_not_a_representation():
    with pytest.raises(OptionError, match="subclass of hydropin.representations.Representation"):
        register(dict)

    class Nameless(Representation):
        pass

    with pytest.raises(OptionError, match="needs a `name`"):
        register(Nameless)

    class Impostor(Representation):
        name = "casimir"

    with pytest.raises(OptionError, match="built in"):
        register(Impostor)


def test_editing_a_user_representation_changes_the_kernel_key(paper, asinh):
    from hydropin.engines.compiled.rhs import topology_key

    class Other(AsinhRepresentation):
        name = "asinh_other"

        def _p0(self):
            return 0.2 * self.fluid.supply_pressure

    k1 = topology_key(paper, AsinhRepresentation(paper), with_external_force=False)
    k2 = topology_key(paper, Other(paper), with_external_force=False)
    assert k1 != k2


def test_engines_never_test_a_representation_name():
    """The engines see representation objects only: no built-in name appears in engines/."""
    for path in (ROOT / "hydropin" / "engines").glob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Compare):
                consts = [c.value for c in ast.walk(node) if isinstance(c, ast.Constant)]
                assert not {"pressure", "casimir", "reduced"} & set(consts), f"{path.name}:{node.lineno}"


def _own_imports(path: Path, package_roots: dict[str, Path]) -> set[str]:
    """Modules of hydropin (and hydropin.viz) that a file imports anywhere (also inside functions)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    here = _module_name(path, package_roots)
    # `if TYPE_CHECKING:` imports never run (annotations only): not edges of the import graph.
    typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If)
                   and isinstance(block.test, ast.Name) and block.test.id == "TYPE_CHECKING"
                   for n in ast.walk(block)}
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:   # relative: resolved against the importing module's package
                pkg = here if path.name == "__init__.py" else here.rpartition(".")[0]
                for _ in range(node.level - 1):
                    pkg = pkg.rpartition(".")[0]
                mod = f"{pkg}.{mod}" if mod else pkg
            names = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        out |= {n for n in names if n == "hydropin" or n.startswith("hydropin.")}
    return out


def _module_name(path: Path, roots: dict[str, Path]) -> str:
    for pkg, root in roots.items():
        try:
            rel = path.relative_to(root)
        except ValueError:
            continue
        parts = list(rel.with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        return ".".join([pkg, *parts])
    raise AssertionError(path)


def test_no_import_cycles_in_hydropin_and_viz():
    roots = {"hydropin": ROOT / "hydropin"}   # viz/ and robots/ are inside the package
    files = [p for root in roots.values() for p in root.rglob("*.py")]
    modules = {_module_name(p, roots): p for p in files}
    graph = {}
    for mod, path in modules.items():
        deps = set()
        for name in _own_imports(path, roots):
            # `from hydropin.x import y`: y may be a module or a name in x; keep what is a module.
            while name and name not in modules:
                name = name.rpartition(".")[0]
            if name and name != mod and not mod.startswith(name + "."):   # a package's own parents
                deps.add(name)
        graph[mod] = deps
    # Tarjan's strongly connected components.
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert len(graph) > 40, "the import graph was not read"
    assert cycles == [], f"import cycles: {cycles}"


def test_c_sources_compile_clean_with_all_warnings(paper, tmp_path):
    """The driver and the evaluator (package data) compile with -Wall -Wextra -Werror."""
    import shutil
    import subprocess

    from hydropin.engines.abi import HEADER_NAME, header
    from hydropin.engines.compiled.codegen import find_compiler, generate_c
    from hydropin.engines.compiled.driver import C_DIR, C_SOURCES, render_driver, render_eval
    from hydropin.engines.compiled.rhs import build_rhs_function

    cc = find_compiler()
    assert cc is not None and shutil.which(cc), "the test machines have gcc (CI installs it with the image)"
    f = build_rhs_function(paper, "casimir")
    stroke = build_rhs_function(paper, "casimir", name="hp_stroke", outputs="stroke")
    X, U, P = (casadi.SX.sym(n, f.size1_in(i)) for i, n in enumerate("xup"))
    y = f(X, U, P)
    jac = casadi.Function("hp_jac", [X, U, P], [casadi.jacobian(y, X), casadi.jacobian(y, U)])
    fns = (f, stroke, jac)
    sizes = {k: max(getattr(fn, f"sz_{k}")() for fn in fns) for k in ("arg", "res", "iw", "w")}
    builds = {
        "driver": (fns, render_driver(nx=paper.nx, nu=paper.m, np_=f.size1_in(2), nq=paper.nq, with_jacobian=True,
                                      m_stroke=paper.m, **{f"sz_{k}": v for k, v in sizes.items()})),
        "eval": ((f,), render_eval(nx=paper.nx, nu=paper.m, np_=f.size1_in(2), nout=paper.nx, fname=f.name(),
                                   **{f"sz_{k}": getattr(f, f"sz_{k}")() for k in ("arg", "res", "iw", "w")})),
    }
    assert {files["hp_driver.c"] for _, files in builds.values()} == {(C_DIR / name).read_text() for name in C_SOURCES}
    assert all(files[HEADER_NAME] == header() for _, files in builds.values())   # the generated interface
    for label, (functions, files) in builds.items():
        d = tmp_path / label
        d.mkdir()
        generate_c(d, "hp_rhs_gen.c", functions)   # as the engine writes it (hp_math.h first)
        for name, text in files.items():
            (d / name).write_text(text)
        res = subprocess.run([cc, "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "hp_driver.c", "-o",
                              "lib.so", "-lm"], cwd=d, capture_output=True, text=True)
        assert res.returncode == 0, f"{label}:\n{res.stderr[-3000:]}"


def test_the_representation_guide_example_runs(capsys):
    """docs/representations.md's worked example runs as printed (and registers its own form)."""
    import re

    text = (ROOT / "docs" / "representations.md").read_text(encoding="utf-8")
    block = re.findall(r"```python\n(.*?)```", text, re.S)[0]
    try:
        exec(compile(block, "docs/representations.md", "exec"), {})
    finally:
        REPRESENTATIONS.pop("asinh", None)
    assert capsys.readouterr().out.split() == ["True", "True"]


def test_the_plausible_ranges_are_documented():
    """docs/annotations.md lists every range the door checks, with the numbers the code uses."""
    from hydropin.io.annotations import LIMITS

    doc = (ROOT / "docs" / "annotations.md").read_text(encoding="utf-8")
    for key, (lo, hi, unit, _) in LIMITS.items():
        assert f"| `{key}` | {lo:g} … {hi:g} | {unit} |" in doc, key
