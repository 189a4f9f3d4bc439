"""Design spaces and sweeps: misspelt tables, untyped plan numbers, grids too large to build; the sweep and
simulate CLIs print one line naming the culprit, never a traceback."""


from __future__ import annotations

import os
import re
import time

import pytest
from _hostile import cli, space_file

from hydropin import errors
from hydropin.design.space import load_space
from hydropin.design.sweep import MAX_DESIGNS, sample, sweep_from_file

FOUR_VARIABLES = "\n".join(
    f'[[variables]]\nname = "{n}"\ncylinder = "{c}"\nfield = "{f}"\ncomponent = "{k}"\nbounds = [{lo}, {hi}]'
    for n, c, f, k, lo, hi in [("b2", "cyl2", "rod_point", "x", 0.15, 0.3),
                               ("a1", "cyl1", "base_point", "z", 0.05, 0.2),
                               ("a2", "cyl2", "base_point", "x", 0.2, 0.35)])


@pytest.mark.parametrize("top,pattern", [
    ("[sweeep]\nn = 3", r"unknown top-level table\(s\) or key\(s\) \['sweeep'\]; a design space holds \[.*'sweep'.*\]"),
    ("[objective]\nnames = ['e1']", r"\['objective'\]; a design space holds \[.*'objectives'.*\]"),
    ("robott = 'paper_2dof'", r"\['robott'\]"),
    ("sweep = 5", r"`sweep` must be a table \(\[sweep\]\), got 5"),
])
def test_a_misspelt_table_is_named_with_the_known_ones(tmp_path, top, pattern):
    with pytest.raises(errors.DesignError, match=pattern):
        load_space(space_file(tmp_path, top=top))


@pytest.mark.parametrize("sweep,pattern", [
    ('method = "lhs"\nn = 1000000000000', rf"`n` = 1000000000000 designs is above the limit of {MAX_DESIGNS}"),
    ('method = "random"\nn = 2000001', r"`n` = 2000001 designs is above the limit"),
    ('n = 1e12', r"sweep `n` must be a positive whole number, got 1000000000000\.0"),
    ('seed = "x"', r"\[sweep\]: sweep `seed` must be a whole number in \[0, 2\^63\), got 'x'"),
    ('seed = true', r"sweep `seed` must be a whole number.*got True"),
    ('seed = -4', r"sweep `seed` must be a whole number.*got -4"),
    ('n = 2.5', r"sweep `n` must be a positive whole number, got 2\.5"),
    ('n = true', r"sweep `n` must be a positive whole number, got True"),
    ('method = "grid"\npoints = [100000, 100000]', r"grid `points` \[100000, 100000\] make 1e\+10 designs, "
                                                   r"above the limit"),
    ('method = "grid"\npoints = true', r"grid `points` must be a positive whole number"),
    ('method = 3', r"unknown sampling method 3"),
])
def test_sweep_plans_are_typed_and_bounded(paper, tmp_path, sweep, pattern):
    path = space_file(tmp_path, top=f"[sweep]\n{sweep}")
    with pytest.raises(errors.DesignError, match=pattern) as info:
        sweep_from_file(path, paper)
    assert "Traceback" not in str(info.value)


@pytest.mark.parametrize("points,count", [(100000, "1e+20"), (1000, "1e+12"), (33, "1.186e+06")])
def test_a_grid_too_large_to_build_is_refused_with_its_count(paper, tmp_path, points, count):
    path = space_file(tmp_path, top=f'[sweep]\nmethod = "grid"\npoints = {points}', variables=FOUR_VARIABLES)
    problem, plan = sweep_from_file(path, paper)
    start = time.perf_counter()
    with pytest.raises(errors.DesignError,
                       match=rf"makes {re.escape(count)} designs, above the limit of {MAX_DESIGNS}"):
        plan.samples(problem.space)
    assert time.perf_counter() - start < 1.0
    with pytest.raises(errors.DesignError, match=r"above the limit"):
        sample(problem.space, "grid", points=points)


@pytest.mark.parametrize("variables,pattern", [
    ('[[variables]]\nname = "s"\ncylinder = "cyl1"\nfield = "stroke"\nbounds = [true, 0.2]',
     r"`lower` must be a finite number, got True"),
    ('[[variables]]\nname = "s"\ncylinder = "cyl1"\nfield = "cap_area"\nbounds = [1.0, 100.0]',
     r"at the bound 100 the variable sets `cap_area` = 100 m², outside the plausible range \[1e-09, 10\] m²"),
    ('[[variables]]\nname = "p"\nfield = "supply_pressure"\nbounds = [1e6, 1.5e9]',
     r"`supply_pressure` = 1\.5e\+09 Pa, outside"),
    ('[[variables]]\nname = "s"\ncylinder = "cyl1"\nfield = "stroke"\nscale = 1e300\nbounds = [0.1, 0.2]',
     r"`stroke` = 1e\+299 m, outside"),
    ('[[variables]]\nname = "c"\ncylinder = "cyl2"\nfield = "rod_point"\ncomponent = true\nbounds = [0.1, 0.2]',
     r"`component` must be x, y or z \(0, 1, 2\), got True"),
    ('[[variables]]\nname = "c"\ncylinder = ["cyl2"]\nfield = "stroke"\nbounds = [0.1, 0.2]',
     r"`cylinder` must be a cylinder name"),
])
def test_design_variables_are_typed_and_plausible(tmp_path, variables, pattern):
    with pytest.raises(errors.DesignError, match=pattern):
        load_space(space_file(tmp_path, variables=variables))


@pytest.mark.parametrize("table,pattern", [
    ("[objectives]\nnormalize = \"no\"", r"\[objectives\] `normalize` must be true or false, got 'no'"),
    ("[objectives]\nweights = { e1 = true, e2 = 0.2, e3 = 0.4 }", r"`weights` must be a table name = number"),
    ("[objectives]\nnames = \"e1\"", r"`names` must be a list of objective names"),
    ("[step]\nduration = 1e300", r"\[step\] `duration` must be a number in \(0, 10000\] s, got 1e\+300"),
    ("[step]\nn_samples = 1000000000", r"\[step\] `n_samples` must be a whole number in \[2, 1000000\]"),
    ("[step]\namplitude = true", r"\[step\] `amplitude` must be a spool step"),
    ("[step]\ndt = 1e-12", r"\[step\] `dt` = 1e-12 s needs 2e\+11 steps"),
])
def test_objective_and_step_tables_are_typed(paper, tmp_path, table, pattern):
    with pytest.raises(errors.DesignError, match=pattern):
        sweep_from_file(space_file(tmp_path, top=table), paper)


# --------------------------------------------------------------------------- the sweep CLI
@pytest.mark.parametrize("top,pattern", [
    ('[sweep]\nmethod = "lhs"\nn = 1000000000000', r"space\.toml: \[sweep\]: sweep `n` = 1000000000000 designs is "
                                                   r"above the limit"),
    ('[sweep]\nseed = "x"', r"sweep `seed` must be a whole number in \[0, 2\^63\), got 'x'"),
    ('[sweeep]\nn = 4', r"unknown top-level table\(s\) or key\(s\) \['sweeep'\]"),
    ('[sweep]\nmethod = "grid"\npoints = 100000', r"makes 1e\+20 designs, above the limit"),
])
def test_cli_sweep_with_a_hostile_space_file(tmp_path, top, pattern):
    path = space_file(tmp_path, top=top, variables=FOUR_VARIABLES)
    cli(tmp_path, "sweep", "paper_2dof", "--space", path, "--db", tmp_path / "r.sqlite", "--workers", "0", "--quiet",
        pattern=pattern)
    assert not (tmp_path / "r.sqlite").exists() or (tmp_path / "r.sqlite").stat().st_size == 0


def test_cli_plot_columns_are_checked_before_the_sweep(tmp_path):
    path = space_file(tmp_path, top='[sweep]\nmethod = "lhs"\nn = 400\n[step]\nduration = 0.2')
    start = time.perf_counter()
    for bad, pattern in (("b1,e9", r"--plot 'b1,e9': unknown column\(s\) \['e9'\]; this sweep's columns are "
                                   r"\[.*'b1'.*'score'"),
                         ("x,y,z", r"unknown column\(s\) \['x', 'y', 'z'\]")):
        cli(tmp_path, "sweep", "paper_2dof", "--space", path, "--db", tmp_path / "p.sqlite", "--workers", "0",
            "--plot", bad, "--quiet", pattern=pattern)
    assert time.perf_counter() - start < 60  # 400 designs were not run first
    assert not (tmp_path / "p.sqlite").exists() or (tmp_path / "p.sqlite").stat().st_size == 0


def test_cli_messages_name_the_real_cause(tmp_path):
    path = space_file(tmp_path, top='[sweep]\nmethod = "lhs"\nn = 3\n[step]\nduration = 0.01\nn_samples = 11')
    corrupt = tmp_path / "corrupt.sqlite"
    corrupt.write_bytes(b"SQLite format 3\x00" + os.urandom(5000))
    proc = cli(tmp_path, "sweep", "paper_2dof", "--space", path, "--db", corrupt, "--workers", "0", "--quiet",
               pattern=r"corrupt\.sqlite")
    assert "writable" not in proc.stderr and re.search(r"damaged|not a hydropin sweep", proc.stderr), proc.stderr
    # a sweep holding the database: the second one is told so (here: this process holds the lock)
    import fcntl

    held = tmp_path / "held.sqlite"
    with open(held, "a+b") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        proc = cli(tmp_path, "sweep", "paper_2dof", "--space", path, "--db", held, "--workers", "0", "--resume",
                   "--quiet", pattern=r"held\.sqlite is in use by another running hydropin sweep; wait for it")
    assert "writable" not in proc.stderr
    cli(tmp_path, "simulate", "/etc", pattern=r"/etc is a folder, not a robot file")
    cli(tmp_path, "sweep", "paper_2dof", "--space", "/etc", "--db", tmp_path / "e.sqlite",
        pattern=r"design space file /etc is a folder")
    cli(tmp_path, "replay", "/etc", "--html", tmp_path / "x.html", pattern=r"trajectory '/etc' is a folder")


# --------------------------------------------------------------------------- the simulate CLI
@pytest.mark.parametrize("argv,pattern", [
    (["arm_1dof", "--samples", "1000000000000"], r"--samples 1000000000000 would take [\d.e+]+ GB, "
                                                 r"more than the .* budget"),
    (["paper_2dof", "--samples", "50000000"], r"--samples 50000000 would take .* ask for fewer --samples"),
    (["arm_1dof", "--method", "RK4", "--duration", "1e7"], r"RK4 with dt = 1e-05 s needs 1000000000000 steps"),
    (["paper_2dof", "--method", "ABM4", "--duration", "10", "--dt", "1e-9"],
     r"ABM4 with dt = 1e-09 s needs 10000000000 steps"),
    (["paper_2dof", "--method", "RK4", "--duration", "1e4", "--samples", "0", "--engine", "compiled"],
     r"RK4 with dt = 1e-05 s needs 1000000000 steps"),
])
def test_cli_simulate_checks_the_requested_memory_at_the_door(tmp_path, argv, pattern):
    start = time.perf_counter()
    cli(tmp_path, "simulate", *argv, pattern=pattern)
    assert time.perf_counter() - start < 60
