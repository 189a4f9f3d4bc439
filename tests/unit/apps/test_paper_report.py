"""`hydropin paper`: the paper's numbers beside hydropin's, load-robust timing, readable figures, and a design
case whose optimum lies inside the box (issue 24, F.32–F.35).

The checks are computed, never pinned: the paper's numbers are read back from the paper's own text, the
report's hydropin columns are recomputed from the trajectories it saved, and the verdicts are checked on
timings built to sit on either side of the noise.
"""

from __future__ import annotations

import re
import statistics
from pathlib import Path

import numpy as np
import pytest

import hydropin as hp
from hydropin.apps import paper as paper_app
from hydropin.apps.paper import compare, figures
from hydropin.apps.paper.design import WallForceFloor, at_bound, run_paper_design
from hydropin.design.space import planar_arm_space
from hydropin.errors import HydropinError
from hydropin.results.plotting import pyplot

REPO = Path(__file__).resolve().parents[3]


def _seed_paper() -> str:
    """The paper's text as the project keeps it (``shared/seed`` beside the repository or under /work)."""
    for root in (REPO.parent / "shared" / "seed", REPO.parent.parent / "shared" / "seed", Path("/work/shared/seed")):
        files = sorted(root.glob("*.txt")) if root.is_dir() else []
        for f in files:
            text = f.read_text(encoding="utf-8", errors="replace")
            if "TABLE II" in text and "TABLE III" in text:
                return text
    raise AssertionError("the seed paper (shared/seed/*.txt with Tables II and III) was not found")


def _table_rows(text: str, heading: str, stop: str) -> tuple[list[float], list[float]]:
    block = text[text.index(heading):text.index(stop, text.index(heading) + len(heading))]
    rows = re.findall(r"^\s*([1-5])\s+([\d.]+)\s+([\d.]+)\s*$", block, flags=re.M)
    return [float(r[1]) for r in rows], [float(r[2]) for r in rows]


# --------------------------------------------------------------------------- F.32: the paper's own numbers
@pytest.mark.parametrize("key,heading,stop", [("table2", "TABLE II\n", "TABLE III"),
                                              ("table3", "TABLE III\n", "Table II shows")])
def test_the_paper_constant_matches_the_paper_text(key, heading, stop):
    conv, prop = _table_rows(_seed_paper(), heading, stop)
    assert len(conv) == 5
    assert list(compare.PAPER[key]["conventional"]) == conv
    assert list(compare.PAPER[key]["proposed"]) == prop
    assert compare.PAPER[key]["cite"].startswith({"table2": "Table II,", "table3": "Table III,"}[key])


def test_the_paper_design_times_match_the_paper_text():
    text = _seed_paper()
    m = re.search(r"proposed forward calculation is (\d+) sec and that by the conventional forward calculation "
                  r"is (\d+) sec", text)
    assert m, "the design-time sentence of §V.D"
    assert compare.PAPER["design"]["proposed"] == float(m.group(1))
    assert compare.PAPER["design"]["conventional"] == float(m.group(2))


def _timing(steps_p, steps_c, t_p, t_c, key="table2"):
    ct = compare.CaseTiming(key)
    ct.duration["compiled"] = 1.0
    for rep, steps, t in (("pressure", steps_p, t_p), ("casimir", steps_c, t_c), ("reduced", steps_p, t_p)):
        ct.times[("compiled", rep)] = list(t)
        ct.steps[("compiled", rep)] = steps
        ct.rhs[("compiled", rep)] = 7 * steps
    return ct


@pytest.mark.parametrize("scale", [1.0, 2.0, 0.5])
def test_the_comparison_reads_the_paper_constant_and_the_runs(monkeypatch, scale):
    patched = {k: dict(v) for k, v in compare.PAPER.items()}
    for key in ("table2", "table3"):
        patched[key]["conventional"] = tuple(scale * x for x in compare.PAPER[key]["conventional"])
    monkeypatch.setattr(compare, "PAPER", patched)
    timings = [_timing(3061, 3051, [0.026] * 5, [0.027] * 5), _timing(505, 505, [3e-3] * 5, [3e-3] * 5, "table3")]
    lines, summary = compare.comparison_section(timings, None, ("pressure", "casimir", "reduced"))
    text = "\n".join(lines)
    for key, ct in (("table2", timings[0]), ("table3", timings[1])):
        conv, prop = patched[key]["conventional"], patched[key]["proposed"]
        ratio = statistics.median(conv) / statistics.median(prop)
        row = next(ln for ln in lines if ln.startswith(f"| {patched[key]['cite']}"))
        assert f"| {statistics.median(conv):.2f} |" in row and f"{ratio:.2f}×" in row
        assert f"| {ct.steps[('compiled', 'pressure')]} / {ct.steps[('compiled', 'casimir')]} |" in row
    assert "does not reproduce" in " ".join(summary) and "Source:" in text


def test_a_speed_up_from_steps_would_be_reported_as_reproduced():
    ratio = statistics.median(compare.PAPER["table2"]["conventional"]) / statistics.median(
        compare.PAPER["table2"]["proposed"])
    ct = _timing(int(round(1000 * ratio)), 1000, [2e-3] * 5, [1e-3] * 5)
    lines, summary = compare.comparison_section([ct], None, ("pressure", "casimir"))
    row = next(ln for ln in lines if ln.startswith("| Table II"))
    assert row.rstrip().endswith("| yes |") and "(reproduces)" in summary[0]


# --------------------------------------------------------------------------- F.33: timing with its noise
@pytest.mark.parametrize("t_p,t_c,alike", [
    ([1.0, 1.02, 0.99, 1.01, 1.0], [1.05, 1.04, 1.06, 1.05, 1.07], True),     # 5 % apart, little noise
    ([1.0, 1.0, 1.0], [1.3, 1.3, 1.3], False),                               # a real 30 % difference
    ([1.0, 1.6, 0.8], [1.3, 1.35, 1.32], True),                              # 30 % apart inside a 80 % spread
    ([1.0, 1.0, 1.0], [0.6, 0.61, 0.6], False),                              # less time, outside the noise
])
def test_verdicts_say_alike_inside_the_noise_and_never_faster(t_p, t_c, alike):
    ct = _timing(500, 500, t_p, t_c)
    words = compare.verdict_speed(ct, "compiled", "casimir")
    assert words.startswith("alike") == alike
    assert "faster" not in words and "slower" not in words
    ratio = statistics.median(t_c) / statistics.median(t_p)
    assert f"{ratio:.2f}×" in words and f"{ratio:.2f}×" in compare.short_verdict(ct, "compiled", "casimir")


def test_time_cases_warms_up_and_takes_the_median_on_both_engines():
    robot = hp.load_robot("paper_2dof")
    cases = [("table2", hp.inputs.sine(1e-3, 300.0), robot.rest_state())]
    engines = compare.timing_engines()
    reps = {"compiled": 3, "reference": 2}
    timings = compare.time_cases(robot, cases, ("pressure", "casimir"), duration=0.004, method="RK45", rtol=1e-7,
                                 repeats=reps, windows={"reference": 0.002})
    ct = timings[0]
    assert list(ct.duration) == engines
    for engine in engines:
        for rep in ("pressure", "casimir"):
            assert len(ct.times[(engine, rep)]) == reps[engine]          # the warm-up run is not counted
            assert len(ct.cpu[(engine, rep)]) == reps[engine] and min(ct.cpu[(engine, rep)]) >= 0
            assert ct.median(engine, rep) == statistics.median(ct.times[(engine, rep)])
            span = ct.duration[engine]
            t_eval = np.linspace(0.0, span, int(round(span * 2000)) + 1)
            direct = hp.simulate(robot, cases[0][2], span, cases[0][1], representation=rep, method="RK45",
                                 rtol=1e-7, t_eval=t_eval, engine=engine, progress=False)
            assert ct.steps[(engine, rep)] == direct.stats["steps"]      # counts, independent of the load
            assert ct.rhs[(engine, rep)] == direct.stats["rhs_count"]


@pytest.mark.parametrize("cpu_c,alike", [([1.02, 1.0, 1.01], True), ([1.5, 1.52, 1.49], False)])
def test_verdicts_compare_cpu_times_when_they_were_recorded(cpu_c, alike):
    # a loaded machine: the loop's wall times are 3x apart and noisy, the CPU times tell the forms apart
    ct = _timing(500, 500, [1.0, 2.5, 1.1], [3.0, 3.3, 2.9])
    ct.cpu = {k: [1.0, 1.01, 0.99] for k in ct.times}
    ct.cpu[("compiled", "casimir")] = cpu_c
    words = compare.verdict_speed(ct, "compiled", "casimir")
    assert ct.measure("compiled") == "cpu" and "CPU time" in words
    assert words.startswith("alike") == alike
    assert f"{statistics.median(cpu_c) / 1.0:.2f}×" in words


# --------------------------------------------------------------------------- F.34: readable figures
@pytest.mark.parametrize("peak,units,expect", [
    (3e-6, figures.LENGTH_UNITS, "µm"), (0.02, figures.LENGTH_UNITS, "mm"), (0.0, figures.LENGTH_UNITS, "nm"),
    (2.2e-4, figures.ANGLE_UNITS, "µrad"), (0.5, figures.ANGLE_UNITS, "mrad"), (1.5, figures.ANGLE_UNITS, "rad"),
])
def test_units_are_scaled_to_the_data(peak, units, expect):
    factor, unit = figures.scale_for(np.array([0.0, -peak, peak / 2]), units)
    assert unit == expect
    assert peak == 0.0 or 1.0 <= peak * factor < 1000.0


def test_the_zoom_window_follows_the_data():
    t = np.linspace(0.0, 1.0, 2001)
    fast = 1e-3 * np.sin(2 * np.pi * 300 * t)[:, None]
    lo, hi = figures.zoom_window(t, fast, [fast])
    assert 0.4 < lo < 0.6 and (hi - lo) == pytest.approx(3 / 300, rel=0.1)     # three input periods
    decay = (np.exp(-t / 0.01) * np.cos(2 * np.pi * 80 * t))[:, None]
    lo, hi = figures.zoom_window(t, np.zeros_like(decay), [decay])
    settle = t[np.nonzero(np.abs(decay[:, 0] - decay[-1, 0]) > 0.05 * np.ptp(decay))[0][-1]]
    assert lo == 0.0 and hi == pytest.approx(1.5 * settle, abs=1e-3)            # the transient
    slow = 1e-3 * np.sin(2 * np.pi * t)[:, None]
    assert figures.zoom_window(t, slow, [np.cumsum(slow, axis=0)]) is None        # nothing worth a zoom


@pytest.mark.parametrize("key", ["fig3", "table2"])
def test_case_figures_are_scaled_to_the_data(tmp_path, key):
    robot = hp.load_robot("paper_2dof")
    case = next(c for c in paper_app.paper_cases(robot) if c[0] == key)
    t_eval = np.linspace(0.0, 0.2, 401)
    trajs = {rep: hp.simulate(robot, case[3], 0.2, case[2], representation=rep, rtol=1e-7, t_eval=t_eval,
                              progress=False) for rep in ("pressure", "casimir")}
    fig = figures.plot_case(paper_app.PaperRun(key, case[1], trajs, case[2]), tmp_path / f"{key}.png")
    assert (tmp_path / f"{key}.png").stat().st_size > 10_000
    main = [ax for ax in fig.axes if ax.get_label() != "inset_axes" and ax.get_ylabel()]
    piston = next(ax for ax in main if ax.get_ylabel().startswith("piston"))
    factor, unit = figures.scale_for(trajs["pressure"].x - trajs["pressure"].x[0])
    data = factor * np.ptp(trajs["pressure"].x, axis=0).max()
    lo, hi = piston.get_ylim()
    assert unit in piston.get_ylabel() and data <= hi - lo < 3 * data               # not ±40 mm for a few µm
    if key == "table2":   # 60 input periods: the main panels get a zoom on a few of them
        assert any(len(ax.child_axes) for ax in main)
    pyplot().close(fig)


# --------------------------------------------------------------------------- F.35: an optimum inside the box
@pytest.mark.parametrize("x,expect", [
    ([0.10, 0.10, 0.15, 0.15], ["a1", "a2", "b1", "b2"]), ([0.2, 0.25, 0.2, 0.2], ["a2"]), ([0.2, 0.2, 0.2, 0.2], []),
])
def test_at_bound_names_the_variables_on_the_box(x, expect):
    space = planar_arm_space(hp.load_robot("paper_2dof"))
    names = list(space.names)
    assert at_bound(space, x) == [names[i] for i in range(4) if names[i] in expect]


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_the_wall_force_floor_refuses_a_meaningless_minimum(bad):
    with pytest.raises(HydropinError, match="minimum"):
        WallForceFloor(bad)


def test_the_constrained_case_is_an_optimisation_inside_the_box(tmp_path):
    out = run_paper_design(tmp_path / "design", iterations=4, particles=4, cases=("I",),
                           representations=("pressure",), wall=False)
    res = out["constrained"]
    floor = res.result.constraints["wall_force_floor"]
    # the constraint is evaluated from the wall step's e3: g = 1 − e3 / e3_nominal(at the wall)
    wall_nominal = res.result.values["e3"] / res.result.normalized["e3"]
    assert floor == pytest.approx(1.0 - res.result.values["e3"] / wall_nominal, rel=1e-9, abs=1e-12)
    assert out["at_bounds"]["Case I against the wall, e3 ≥ nominal"] == at_bound(planar_arm_space(
        hp.load_robot("paper_2dof")), res.x)
    assert "### An optimum inside the box" in out["markdown"]
    summary = paper_app.design_summary(out)
    assert any(s.startswith("Design with a requirement") for s in summary)


def test_the_summary_says_when_the_demo_ends_at_a_corner():
    names = ["a1", "a2", "b1", "b2"]
    design = {"variables": names, "at_bounds": {"Case I (pressure)": names, "Case II (pressure)": names,
                                                "Case I against the wall, e3 ≥ nominal": []}, "constrained": None}
    text = " ".join(paper_app.design_summary(design))
    assert "Case I (pressure), Case II (pressure) end at a corner" in text and "monotone" in text
    design["at_bounds"]["Case II (pressure)"] = ["a1"]
    text = " ".join(paper_app.design_summary(design))
    assert "Case II (pressure)" not in text


# --------------------------------------------------------------------------- the whole report, quick
def test_the_quick_report_computes_its_columns_from_its_runs(tmp_path):
    report = paper_app.run_paper(tmp_path / "out", quick=True, quiet=True, sections=False,
                                 timing_repeats={"compiled": 2, "reference": 1})
    text = report.read_text(encoding="utf-8")
    assert text.index("## Summary") < text.index("## The paper's numbers beside hydropin's") < text.index("### Fig. 3")
    for key in ("fig3", "table2", "table3"):
        trajs = {rep: hp.Trajectory.load(tmp_path / "out" / f"{key}_{rep}.npz")
                 for rep in paper_app.REPRESENTATION_ORDER}
        for rep, tr in trajs.items():   # the error columns: max |Δq|, max |Δp| against the pressure form
            dq = float(np.max(np.abs(tr.q - trajs["pressure"].q)))
            dp = float(max(np.max(np.abs(tr.p_cap - trajs["pressure"].p_cap)),
                           np.max(np.abs(tr.p_head - trajs["pressure"].p_head))))
            assert f"| {rep} | {tr.stats['steps']} | {tr.stats['rhs_count']} | {dq:.2e} | {dp:.2e} |" in text
    for key in ("table2", "table3"):
        conv = statistics.median(compare.PAPER[key]["conventional"])
        assert f"| {conv:.2f} |" in text
    f3 = {rep: hp.Trajectory.load(tmp_path / "out" / f"fig3_{rep}.npz") for rep in ("pressure", "casimir")}
    dq = float(np.max(np.abs(f3["casimir"].q - f3["pressure"].q)))
    assert f"{compare.PAPER['fig3']['cite']}: the paper says" in text and f"at most {dq:.1e} rad" in text
    assert "faster" not in text
