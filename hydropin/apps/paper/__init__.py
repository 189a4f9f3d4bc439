"""`hydropin paper`: the paper's experiments on paper_2dof, written to a folder with plots and a report.

The whole application lives in this package: the simulation cases here (Fig. 3, the gravity
response from zero net cylinder force, u = 0; the Table II / III inputs u = 0.001 sin(2π·300 t)
and u = 0.001 sin(2π t), each in the three representations, with their agreement and integrator
statistics), the design optimisation of §V in :mod:`hydropin.apps.paper.design`, the paper's own
numbers and the load-robust timing in :mod:`hydropin.apps.paper.compare`, the figures in
:mod:`hydropin.apps.paper.figures` and the replays in :mod:`hydropin.apps.paper.replays`;
:data:`SECTIONS` lists the report's extra sections in order.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

import hydropin as hp
from hydropin.apps.paper.compare import comparison_section, short_verdict, time_cases, timing_section
from hydropin.apps.paper.design import paper_section as design_paper_section
from hydropin.apps.paper.figures import plot_case
from hydropin.apps.paper.replays import paper_section as replay_paper_section
from hydropin.engines import resolve_engine
from hydropin.results.plotting import pyplot

REPRESENTATION_ORDER = ("pressure", "casimir", "reduced")


@dataclass
class PaperRun:
    """One simulated case: its label, the trajectories by representation, and the input."""

    key: str
    title: str
    trajectories: dict
    inputs: object


def _say(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def paper_cases(robot) -> list[tuple]:
    """The paper's three cases: (key, title, input, initial state)."""
    return [
        ("fig3", "Fig. 3: gravity response, u = 0, start with zero net cylinder force", None,
         robot.rest_state(balance=False)),
        ("table2", "Table II: u = 0.001 sin(2π·300 t)", hp.inputs.sine(1e-3, 300.0), robot.rest_state()),
        ("table3", "Table III: u = 0.001 sin(2π t)", hp.inputs.sine(1e-3, 1.0), robot.rest_state()),
    ]


def run_cases(robot, *, duration: float, method: str, rtol: float, engine: str, quiet: bool,
              out: Path) -> list[PaperRun]:
    """Simulate the paper's three cases in every representation and save each trajectory."""
    cases = paper_cases(robot)
    t_eval = np.linspace(0.0, duration, int(round(duration * 2000)) + 1)
    runs = []
    for key, title, inp, x0 in cases:
        trajs = {}
        for rep in REPRESENTATION_ORDER:
            _say(f"[paper] {key}: {rep} ({engine}, {method}, rtol={rtol:g}, {duration:g} s)", quiet)
            traj = hp.simulate(robot, x0, duration, inp, representation=rep, method=method, rtol=rtol,
                               t_eval=t_eval, engine=engine, progress=None if not quiet else False)
            traj.save(out / f"{key}_{rep}.npz")
            trajs[rep] = traj
        runs.append(PaperRun(key, title, trajs, inp))
    return runs


def _report_case(run: PaperRun, out: Path, plots: bool) -> list[str]:
    ref = run.trajectories["pressure"]
    lines = [f"### {run.title}", "",
             "| representation | steps | RHS evaluations | max abs dq vs pressure [rad] "
             "| max abs dp vs pressure [Pa] |",
             "|---|---:|---:|---:|---:|"]
    for rep, tr in run.trajectories.items():
        dq = float(np.max(np.abs(tr.q - ref.q)))
        dp = float(max(np.max(np.abs(tr.p_cap - ref.p_cap)), np.max(np.abs(tr.p_head - ref.p_head))))
        s = tr.stats
        lines.append(f"| {rep} | {s.get('steps', '')} | {s.get('rhs_count', '')} | {dq:.2e} | {dp:.2e} |")
    lines += ["", "Times: see *Cost of the three representations* (medians after a warm-up, both engines).", ""]
    if plots:
        fig = out / f"{run.key}.png"
        pyplot().close(plot_case(run, fig))
        lines += [f"![{run.key}]({fig.name})", ""]
    return lines


# Extra report sections: callables (robot, runs, out_dir, options) -> list of markdown lines.
SECTIONS: list[Callable] = []


def _replay_section(robot, runs, out, options):
    return replay_paper_section(robot, runs, out, options)


def _design_section(robot, runs, out, options):
    return design_paper_section(robot, runs, out, options)   # leaves its result in options["design_result"]


SECTIONS.extend([_design_section, _replay_section])


def run_paper(out_dir: str | Path = "hydropin-paper", *, quick: bool = False, engine: str = "auto",
              method: str = "RK45", rtol: float = 1e-7, plots: bool = True, quiet: bool = False,
              sections: bool = True, timing: bool = True, timing_repeats: dict | None = None) -> Path:
    """Run the paper's experiments and write ``report.md``, plots and trajectories to ``out_dir``.

    Parameters
    ----------
    quick : bool
        0.05 s runs instead of 1 s (a smoke test of the whole pipeline).
    engine : {"auto", "compiled", "reference"}
        Engine of the runs (auto: compiled when casadi imports); the report names the one it resolved to.
    method, rtol :
        Passed to :func:`hydropin.simulation.simulate`.
    timing : bool
        Time every case and representation on both engines (:func:`hydropin.apps.paper.compare.time_cases`:
        a warm-up run, then the median of repeats) and compare with the paper's Tables II–III.
    timing_repeats : dict engine -> int, optional
        Timed repeats per engine (default 7 compiled, 3 reference; 1 each in quick mode).

    Returns
    -------
    Path of the report.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    engine = resolve_engine(engine)
    robot = hp.load_robot("paper_2dof")
    duration = 0.05 if quick else 1.0
    start = time.perf_counter()
    runs = run_cases(robot, duration=duration, method=method, rtol=rtol, engine=engine, quiet=quiet, out=out)
    lines = ["# hydropin: the paper's experiments on paper_2dof", "",
             f"Robot: paper_2dof (physics.md §8, Table I). Engine `{engine}`, method `{method}`, rtol {rtol:g} "
             "with per-component absolute tolerances (rtol × 1 rad, 1 rad/s, p_s), "
             f"{duration:g} s per run{' (quick mode)' if quick else ''}. Trajectories are saved as `*.npz`.", "",
             "The three representations are exact changes of coordinates: their trajectories agree to the "
             "integration tolerance, and at matched tolerances they take about the same number of steps "
             "(physics.md §7) — compare the columns below rather than the paper's ~2x claim.", ""]
    head = len(lines)   # the summary goes here, once every number is known
    for run in runs:
        lines += _report_case(run, out, plots)
    timings = []
    if timing:
        reps = {"compiled": 1, "reference": 1} if quick else {}
        reps.update(timing_repeats or {})
        windows = {"reference": 0.01} if quick else None
        timings = time_cases(robot, [(k, inp, x0) for k, _, inp, x0 in paper_cases(robot)], REPRESENTATION_ORDER,
                             duration=duration, method=method, rtol=rtol, repeats=reps, windows=windows,
                             say=lambda msg: _say(msg, quiet))
        lines += timing_section(timings, {r.key: r.title for r in runs}, REPRESENTATION_ORDER)
    options = {"quick": quick, "engine": engine, "quiet": quiet}
    if sections:
        for section in SECTIONS:
            lines += section(robot, runs, out, options)
    summary, comp = [], []
    if timings:
        comp, summary = comparison_section(timings, options.get("design_result"), REPRESENTATION_ORDER,
                                           runs)
        summary.append(cost_summary(runs, timings))
    summary += design_summary(options.get("design_result"))
    if summary:
        lines[head:head] = ["## Summary", ""] + [f"- {s}" for s in summary] + [""] + comp
    lines += [f"Total wall time: {time.perf_counter() - start:.1f} s.", ""]
    report = out / "report.md"
    tmp = report.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines), encoding="utf-8")
    tmp.replace(report)
    return report


def cost_summary(runs, timings) -> str:
    """One line on cost: step counts first, then what the timed medians say (never "faster" inside the noise)."""
    parts = []
    for run, ct in zip(runs, timings):
        steps = "/".join(str(int(tr.stats.get("steps", 0))) for tr in run.trajectories.values())
        times = ", ".join(f"{e} {short_verdict(ct, e, 'casimir')}" for e in ct.duration)
        parts.append(f"{run.key}: steps {steps}, Casimir time / pressure time {times}")
    return ("Cost of the forms (steps pressure/casimir/reduced on the report's runs; median CPU times after a "
            "warm-up, \"alike\" within the repeats' noise): " + "; ".join(parts) + ".")


def design_summary(design) -> list[str]:
    """Where the design demo ends and why, and the case whose optimum is inside the box."""
    if not design:
        return []
    out = []
    bounds, names = design.get("at_bounds", {}), design.get("variables", [])
    corner = [label for label, hit in bounds.items() if names and len(hit) == len(names)]
    if corner:
        out.append("Design demo: " + ", ".join(corner) + " end at a corner of the box (every variable at a bound). "
                   "Reason: e1 and e2 grow as the moment arms shrink, and e3 is either nearly independent of them "
                   "(free arm: mostly gravity) or grows as they lengthen (against the wall); a weighted sum of "
                   "such monotone objectives is maximised at a corner (physics.md §10).")
    inside = [label for label, hit in bounds.items() if not hit]
    res = design.get("constrained")
    if res is not None:
        where = "inside the box" if "Case I against the wall, e3 ≥ nominal" in inside else \
            "at a bound of " + ", ".join(bounds.get("Case I against the wall, e3 ≥ nominal", []))
        out.append("Design with a requirement: Case I against the wall with e3 at least the nominal design's wall "
                   f"force ends {where}, at (a1, a2, b1, b2) = ({', '.join(f'{v:.3f}' for v in res.x)}) m.")
    return out
