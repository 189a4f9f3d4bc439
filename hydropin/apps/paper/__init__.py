"""`hydropin paper`: the paper's experiments on paper_2dof, written to a folder with plots and a report.

The whole application lives in this package: the simulation cases here (Fig. 3, the gravity
response from zero net cylinder force, u = 0; the Table II / III inputs u = 0.001 sin(2π·300 t)
and u = 0.001 sin(2π t), each in the three representations, with their agreement and integrator
statistics), the design optimisation of §V in :mod:`hydropin.apps.paper.design`, and the replays in
:mod:`hydropin.apps.paper.replays`; :data:`SECTIONS` lists the report's extra sections in order.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

import hydropin as hp
from hydropin.apps.paper.design import paper_section as design_paper_section
from hydropin.apps.paper.replays import paper_section as replay_paper_section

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


def run_cases(robot, *, duration: float, method: str, rtol: float, engine: str, quiet: bool,
              out: Path) -> list[PaperRun]:
    """Simulate the paper's three cases in every representation and save each trajectory."""
    cases = [
        ("fig3", "Fig. 3: gravity response, u = 0, start with zero net cylinder force", None,
         robot.rest_state(balance=False)),
        ("table2", "Table II: u = 0.001 sin(2π·300 t)", hp.inputs.sine(1e-3, 300.0), robot.rest_state()),
        ("table3", "Table III: u = 0.001 sin(2π t)", hp.inputs.sine(1e-3, 1.0), robot.rest_state()),
    ]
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
             "| representation | wall time [s] | RHS evaluations | steps | max abs dq vs pressure [rad] "
             "| max abs dp vs pressure [Pa] |",
             "|---|---:|---:|---:|---:|---:|"]
    for rep, tr in run.trajectories.items():
        dq = float(np.max(np.abs(tr.q - ref.q)))
        dp = float(max(np.max(np.abs(tr.p_cap - ref.p_cap)), np.max(np.abs(tr.p_head - ref.p_head))))
        s = tr.stats
        lines.append(f"| {rep} | {s.get('wall_time', float('nan')):.3f} | {s.get('rhs_count', '')} | "
                     f"{s.get('steps', '')} | {dq:.2e} | {dp:.2e} |")
    lines.append("")
    if plots:
        fig = out / f"{run.key}.png"
        ref.plot(fig, title=run.title)
        lines += [f"![{run.key}]({fig.name})", ""]
    return lines


# Extra report sections: callables (robot, runs, out_dir, options) -> list of markdown lines.
SECTIONS: list[Callable] = []


def _replay_section(robot, runs, out, options):
    return replay_paper_section(robot, runs, out, options)


def _design_section(robot, runs, out, options):
    return design_paper_section(robot, runs, out, options)


SECTIONS.extend([_design_section, _replay_section])


def run_paper(out_dir: str | Path = "hydropin-paper", *, quick: bool = False, engine: str = "auto",
              method: str = "RK45", rtol: float = 1e-7, plots: bool = True, quiet: bool = False,
              sections: bool = True) -> Path:
    """Run the paper's experiments and write ``report.md``, plots and trajectories to ``out_dir``.

    Parameters
    ----------
    quick : bool
        0.05 s runs instead of 1 s (a smoke test of the whole pipeline).
    engine, method, rtol :
        Passed to :func:`hydropin.simulation.simulate`.

    Returns
    -------
    Path of the report.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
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
    for run in runs:
        lines += _report_case(run, out, plots)
    if sections:
        for section in SECTIONS:
            lines += section(robot, runs, out, {"quick": quick, "engine": engine, "quiet": quiet})
    lines += [f"Total wall time: {time.perf_counter() - start:.1f} s.", ""]
    report = out / "report.md"
    tmp = report.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines), encoding="utf-8")
    tmp.replace(report)
    return report
