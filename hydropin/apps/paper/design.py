"""The paper's Section V on paper_2dof: Case I and II, pressure vs Casimir form, figures, a report section.

:func:`run_paper_design` runs the PSO of physics.md §9 (10 particles, inertia 1, c1 = c2 = 0.4,
seeded) for both cases in both representations, and writes the convergence plots (each design
variable per particle, the paper's Figs. 7–10), a drawing of the nominal and optimised arms
(Figs. 5–6), the histories (``.npz``) and a markdown section. ``hydropin paper`` includes it
through :func:`paper_section`.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

import hydropin as hp
from hydropin.design import optimize
from hydropin.design.constraints import Constraint
from hydropin.design.objectives.response import endpoint_force
from hydropin.design.plots import draw_arm, plot_convergence
from hydropin.design.problem import DesignProblem
from hydropin.design.space import planar_arm_space
from hydropin.design.step import StepResponse
from hydropin.engines import resolve_engine
from hydropin.errors import HydropinError
from hydropin.results.plotting import pyplot

CASE_TEXT = {"I": "w = (0.4, 0.2, 0.4)", "II": "w = (0.2, 0.6, 0.2)"}


#: The engine resolver (:func:`hydropin.engines.resolve_engine`) under this module's name for it.
pick_engine = resolve_engine


def run_paper_design(out_dir, *, iterations: int = 50, engine: str = "auto", progress: Callable | bool | None = None,
                     particles: int = 10, seed: int = 0, executor=None, representations=("pressure", "casimir"),
                     cases=("I", "II"), link_prefix: str = "", wall: bool = True, constrained: bool = True) -> dict:
    """Run Case I and II of paper §V with PSO in each representation; write figures and a report section.

    Parameters
    ----------
    out_dir : path
        Folder for figures and histories (created).
    iterations : int
        PSO iterations per run (the swarm has ``particles`` particles).
    engine : {"auto", "compiled", "reference"}
    progress : callable(msg) or bool, optional
        Progress messages (True prints to stderr).
    executor : Executor-like, optional
        Evaluates each PSO batch in parallel.
    link_prefix : str
        Prefix of figure links in the markdown (their folder relative to the report).
    wall : bool
        Also run each case with e3 measured with the tip against a wall (``StepResponse(wall=True)``,
        :func:`hydropin.design.step.tip_wall`), in the first representation.
    constrained : bool
        Also run Case I against the wall with the constraint that the tip pushes on the wall at least as
        hard as the nominal design (:class:`WallForceFloor`): its optimum lies inside the box, on the
        constraint, where the unconstrained cases end at a corner.

    Returns
    -------
    dict
        ``markdown`` (str), ``figures`` (list of Path), ``results`` {(case, representation):
        OptimizationResult}, ``engine``, ``wall_times`` {(case, representation): s}, ``wall_results``
        {case: OptimizationResult}, their ``wall_nominal`` values and ``wall_variant_times`` {case: s},
        ``constrained`` (OptimizationResult or None), ``at_bounds`` {label: list of variable names at a bound}.
    """
    say = _sayer(progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    engine = pick_engine(engine)
    robot = hp.load_robot("paper_2dof")
    space = planar_arm_space(robot)
    results, walls, figures = {}, {}, []
    nominal = None
    for case in cases:
        for rep in representations:
            problem = DesignProblem(robot, space, ("e1", "e2", "e3"), case, representation=rep, engine=engine)
            start = time.perf_counter()
            nominal_values = problem.nominal_values
            nominal = nominal or nominal_values
            say(f"design: Case {case}, {rep} form, {particles} particles x {iterations} iterations ({engine} engine)")
            res = optimize(problem, "pso", population=particles, iterations=iterations, seed=seed,
                           executor=executor)
            walls[(case, rep)] = time.perf_counter() - start
            results[(case, rep)] = res
            res.save(out / f"design_case_{case}_{rep}.npz")
            fig = plot_convergence(res, out / f"design_convergence_case_{case}_{rep}.png",
                                   title=f"Case {case} ({CASE_TEXT[case]}), {rep} form: design variables per particle")
            figures.append(out / f"design_convergence_case_{case}_{rep}.png")
            _close(fig)
    arms = [robot] + [space.robot_at(robot, results[(c, representations[0])].x) for c in cases]
    labels = ["nominal a=(0.15, 0.15), b=(0.20, 0.20)"] + [
        f"Case {c}: a=({results[(c, representations[0])].x[0]:.3f}, {results[(c, representations[0])].x[1]:.3f}), "
        f"b=({results[(c, representations[0])].x[2]:.3f}, {results[(c, representations[0])].x[3]:.3f})" for c in cases]
    fig = draw_arm(arms, out / "design_arms.png", labels=labels,
                   title="paper_2dof at q_nominal: nominal and optimised attachments")
    figures.append(out / "design_arms.png")
    _close(fig)
    md = _markdown(results, walls, nominal, engine, particles, iterations, seed, representations, cases, figures,
                   link_prefix, space)
    wall_results, wall_nominal, wall_walls = {}, None, {}
    if wall:
        rep = representations[0]
        for case in cases:
            problem = DesignProblem(robot, space, ("e1", "e2", "e3"), case, representation=rep, engine=engine,
                                    step=StepResponse(wall=True))
            wall_nominal = problem.nominal_values
            say(f"design: Case {case}, e3 against a wall, {rep} form, {particles} particles x {iterations} iterations")
            start = time.perf_counter()
            res = optimize(problem, "pso", population=particles, iterations=iterations, seed=seed,
                           executor=executor)
            wall_walls[case] = time.perf_counter() - start
            wall_results[case] = res
            res.save(out / f"design_case_{case}_wall.npz")
        md += _wall_markdown(wall_results, wall_nominal, wall_walls, rep, cases)
    constrained_res = None
    if constrained:
        rep = representations[0]
        probe = DesignProblem(robot, space, ("e1", "e2", "e3"), "I", representation=rep, engine=engine,
                              step=StepResponse(wall=True))
        floor = WallForceFloor(probe.nominal_values["e3"])
        problem = DesignProblem(robot, space, ("e1", "e2", "e3"), "I", representation=rep, engine=engine,
                                step=StepResponse(wall=True), constraints=(floor.constraint(),))
        say(f"design: Case I against a wall with e3 >= {floor.minimum:.4g} N, {rep} form, {particles} particles x "
            f"{iterations} iterations")
        start = time.perf_counter()
        constrained_res = optimize(problem, "pso", population=particles, iterations=iterations, seed=seed,
                                   executor=executor)
        elapsed = time.perf_counter() - start
        constrained_res.save(out / "design_case_I_wall_constrained.npz")
        fig = plot_convergence(constrained_res, out / "design_convergence_case_I_wall_constrained.png",
                               title="Case I against the wall, e3 ≥ nominal: design variables per particle")
        figures.append(out / "design_convergence_case_I_wall_constrained.png")
        _close(fig)
        md += _constrained_markdown(constrained_res, floor, space, rep, elapsed,
                                    out / "design_convergence_case_I_wall_constrained.png", link_prefix)
    at_bounds = {f"Case {c} ({representations[0]})": at_bound(space, results[(c, representations[0])].x)
                 for c in cases}
    at_bounds.update({f"Case {c} against the wall": at_bound(space, r.x) for c, r in wall_results.items()})
    if constrained_res is not None:
        at_bounds["Case I against the wall, e3 ≥ nominal"] = at_bound(space, constrained_res.x)
    md += _still_drawing(dict(zip(["nominal"] + [f"Case {c}" for c in cases], arms)), out / "design_arms.html",
                         link_prefix)
    return {"markdown": md, "figures": figures, "results": results, "engine": engine, "wall_times": walls,
            "wall_results": wall_results, "wall_nominal": wall_nominal, "wall_variant_times": wall_walls,
            "constrained": constrained_res, "at_bounds": at_bounds, "variables": list(space.names)}


class WallForceFloor:
    """A floor on the force the tip builds up against the wall: g = 1 − e3 / minimum ≤ 0.

    A picklable callable (a module-level class), so the constraint runs in worker processes too. It reads
    e3 from the step response of the problem it belongs to, which must run against the wall
    (``StepResponse(wall=True)``).

    Parameters
    ----------
    minimum : float [N]
        The least acceptable peak endpoint force at the wall (the report uses the nominal design's).
    """

    def __init__(self, minimum: float):
        if not np.isfinite(minimum) or minimum <= 0:
            raise HydropinError(f"WallForceFloor: minimum must be a positive force in N, got {minimum!r}.")
        self.minimum = float(minimum)

    def __call__(self, robot, trajectory) -> float:
        return 1.0 - endpoint_force(robot, trajectory) / self.minimum

    def constraint(self) -> Constraint:
        return Constraint("wall_force_floor", self, uses_summary=True, unit="1",
                          description=f"peak endpoint force at the wall >= {self.minimum:.4g} N")


def at_bound(space, x, *, rtol: float = 1e-3) -> list[str]:
    """Names of the design variables of ``x`` within ``rtol`` × their range of a bound of ``space``."""
    lo, hi = np.asarray(space.lower, float), np.asarray(space.upper, float)
    tol = rtol * (hi - lo)
    x = np.asarray(x, float)
    hit = (np.abs(x - lo) <= tol) | (np.abs(hi - x) <= tol)
    return [n for n, h in zip(space.names, hit) if h]


def _constrained_markdown(res, floor, space, rep, wall, fig, prefix) -> str:
    """The case whose optimum lies inside the box: Case I against the wall with a floor on the wall force."""
    v, g = res.result.values, res.result.constraints.get("wall_force_floor", float("nan"))
    bound = at_bound(space, res.x)
    where = ("strictly inside the box (no variable at a bound)" if not bound else
             f"on the bounds of {', '.join(bound)} only; the other variables are inside the box")
    lines = ["", "### An optimum inside the box: Case I against the wall, e3 at least the nominal design's", "",
             "The unconstrained cases above end at the lower corner: a weighted sum of objectives that are each "
             "monotone in the moment arms (e1, e2 growing as they shrink, e3 at the wall growing as they lengthen) "
             "has its maximum at a corner. A requirement turns it into a trade-off: Case I's weights, the step "
             f"against the wall, and the constraint e3 ≥ {floor.minimum:.4g} N (the nominal design's wall force; "
             "g = 1 − e3 / e3_nominal ≤ 0, PSO subtracts a penalty of 1e3 × violation).", "",
             "| case | form | a1 | a2 | b1 | b2 | F | e1 | e2 [m²] | e3 at the wall [N] | evaluations | simulated | "
             "wall [s] |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
             _row("I + e3 floor", rep, res, wall), "",
             f"The optimum lies {where}; the constraint is {'active' if abs(g) < 1e-2 else 'inactive'} there "
             f"(g = {g:.2e}): e1 = {v['e1']:.4g}, e2 = {v['e2']:.4g} m², e3 = {v['e3']:.4g} N. Final swarm spread "
             f"(max over variables) {float(np.max(np.ptp(res.positions[-1], axis=0))):.2e} m.", "",
             f"![{fig.stem}]({prefix}{fig.name})", ""]
    return "\n".join(lines)


def _row(case: str, rep: str, res, wall: float) -> str:
    """One table row of a run: case, form, the design, F, e1–e3, evaluations (and how many of them were
    simulated: the problem's cache answers a design the swarm asks for again), wall time."""
    v = res.result.values
    return (f"| {case} | {rep} | " + " | ".join(f"{x:.4f}" for x in res.x) +
            f" | {res.score:.5f} | {v['e1']:.4g} | {v['e2']:.4g} | {v['e3']:.4g} | {res.n_evaluations} | "
            f"{res.n_evaluations - res.n_cached} | {wall:.2f} |")


def _wall_markdown(results, nominal, walls, rep, cases) -> str:
    """The second e3 variant: the same cases with the valve step pushing the tip against a wall."""
    lines = ["", "### e3 with the tip against a wall", "",
             "The same PSO and weights, with the step response run against a wall that touches the tip at rest "
             "and faces the way the step starts to move it (`[step] wall = true`, "
             "`hydropin.design.step.tip_wall`: penalty contact 1e7 N/m, friction 0.8). e3 is then the force "
             "the cylinders build up at the blocked tip, which grows with the moment arms, so it trades against "
             f"e1 and e2. Nominal: e3 = {nominal['e3']:.4g} N against the wall.", "",
             "| case | form | a1 | a2 | b1 | b2 | F | e1 | e2 [m²] | e3 at the wall [N] | evaluations | simulated | "
             "wall [s] |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in cases:
        lines.append(_row(c, rep, results[c], walls[c]))
    if len(cases) > 1:
        same = np.allclose(results[cases[0]].x, results[cases[1]].x, atol=1e-6)
        r = {n: results[cases[0]].result.values[n] / nominal[n] for n in ("e1", "e2", "e3")}
        lines += ["", f"Case I and Case II end at the same design here too. There e3 against the wall falls to "
                      f"{r['e3']:.2f} of its nominal value, so it does trade against the others now. But e1 grows to "
                      f"{r['e1']:.2f}× and e2 to {r['e2']:.2f}×, and with both cases' weights that gain wins."
                  if same else
                  "Case I and Case II now end at different designs: the force at the wall pulls towards long "
                  "moment arms, manipulability and workspace towards short ones, and the weights decide."]
    return "\n".join(lines + [""])


def _wall_ratio_text(walls, reps, cases) -> str:
    """The forms' total design wall times in words: no "faster" where one run each cannot tell."""
    tot = {r: sum(walls[(c, r)] for c in cases) for r in reps}
    base = tot[reps[0]]
    if base <= 0 or len(reps) < 2:
        return "not comparable"
    return ", ".join(f"{r}/{reps[0]} = {tot[r] / base:.2f}" for r in reps[1:]) + " from one run each: not a speed " \
        "measurement"


def _still_drawing(arms: dict, path: Path, prefix: str) -> str:
    """The arms side by side in the meshcat viewer (the paper's Figs. 5-6), if meshcat is installed."""
    try:
        import hydropin.viz as viz  # lazy: the viewer is optional, and viz imports hydropin, never the reverse

        viz.draw(arms, path=path)
    except (HydropinError, ImportError) as exc:
        return f"\n3-D drawing skipped: {exc}\n"
    return (f"\n3-D drawing of the nominal and optimised arms with their cylinders (self-contained meshcat HTML, "
            f"chambers coloured by the rest pressures): [{path.name}]({prefix}{path.name})\n")


def _markdown(results, walls, nominal, engine, particles, iterations, seed, reps, cases, figures, prefix,
              space) -> str:
    lines = ["## Design optimisation (paper §V, physics.md §9)", "",
             "Design vector (a1, a2, b1, b2) [m] with 0.10 ≤ a ≤ 0.25, 0.15 ≤ b ≤ 0.30; maximise "
             "F = w1 ê1 + w2 ê2 + w3 ê3, each ê normalised by the nominal design (a = 0.15, b = 0.20). "
             "e1 = √det(J_cᵀJ_c), J_c = J_e G⁻¹ at q_nom; e2 = tip area reachable within the strokes "
             "(and without driving a joint through a cylinder dead point); e3 = peak ‖J_e^{−T}Gᵀf‖ over a "
             "0.2 s step u = +1 mm on both valves from the rest state.", "",
             f"Nominal values: e1 = {nominal['e1']:.4g}, e2 = {nominal['e2']:.4g} m², e3 = {nominal['e3']:.4g} N.", "",
             f"PSO: {particles} particles, inertia 1, c1 = c2 = 0.4, seed {seed}, {iterations} iterations; "
             "velocity clamped to 0.2 × range, shrinking linearly to 0 (with inertia 1 an unclamped swarm never "
             f"settles); positions clipped to the bounds. Engine `{engine}`, RK45 rtol 1e-7, 401 output samples.", "",
             "| case | form | a1 | a2 | b1 | b2 | F | e1 | e2 [m²] | e3 [N] | evaluations | simulated | wall [s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in cases:
        for r in reps:
            lines.append(_row(c, r, results[(c, r)], walls[(c, r)]))
    lines.append("")
    for c in cases:
        xs = [results[(c, r)].x for r in reps]
        dx = max(float(np.max(np.abs(x - xs[0]))) for x in xs)
        df = max(abs(results[(c, r)].score - results[(c, reps[0])].score) for r in reps)
        spread = float(np.max(np.ptp(results[(c, reps[0])].positions[-1], axis=0)))
        lines.append(f"- Case {c}: the {' and '.join(reps)} runs reach the same optimum to max |Δx| = {dx:.2e} m "
                     f"(|ΔF| = {df:.1e}); wall times " + ", ".join(f"{r} {walls[(c, r)]:.2f} s" for r in reps) +
                     f". Final swarm spread (max over variables) {spread:.2e} m.")
    same = len(cases) > 1 and np.allclose(results[(cases[0], reps[0])].x, results[(cases[1], reps[0])].x, atol=1e-6)
    lines += ["",
              "Both forms give the same optimum, as the paper says: they are exact changes of coordinates, so "
              "the objective values agree to the integration tolerance and the seeded swarm takes the same path. "
              "They simulate the same designs (the *simulated* column) with the same step counts at matched "
              "tolerances (physics.md §7). The wall column is one run of each, under whatever load the "
              f"machine had ({_wall_ratio_text(walls, reps, cases)}); the section *Cost of the three "
              "representations* times the forms with warm-up and medians."]
    corner = same and len(at_bound(space, results[(cases[0], reps[0])].x)) == len(space.names)
    if same and not corner:
        lines += ["", f"Case I and Case II end at the same design after {iterations} iterations, not yet at a bound "
                      "of every variable (the swarm has not converged)."]
    if corner:
        lines += ["",
                  "Unlike the paper, Case I and Case II end at the same design here: the lower corner of the box "
                  "(short moment arms). With the objectives defined exactly as above, "
                  "e1 = ℓ1ℓ2 l1 l2 / (a1 b1 a2 b2 cos q1) grows and e2 "
                  "grows (a given stroke sweeps a larger angle) as a and b shrink, while e3 barely changes "
                  "(the endpoint force is mostly gravity, J_e^{−T} g, independent of the attachments; its dynamic "
                  "peak varies by a few %). So any weights with w1, w2 > 0 push to that corner; the paper's "
                  "different optima depend on details it does not state."]
    lines.append("")
    for f in figures:
        lines.append(f"![{f.stem}]({prefix}{f.name})")
    lines.append("")
    return "\n".join(lines)


def paper_section(robot, runs, out_dir, options) -> list[str]:
    """Hook for ``hydropin.apps.paper.SECTIONS``: runs :func:`run_paper_design` into ``out_dir/design``.

    ``options["quick"]`` uses 3 iterations; ``HYDROPIN_DESIGN_ITERATIONS`` overrides the count. The
    full result of :func:`run_paper_design` is left in ``options["design_result"]``.
    """
    quick = bool(options.get("quick"))
    iterations = int(os.environ.get("HYDROPIN_DESIGN_ITERATIONS", 3 if quick else 50))
    engine = options.get("engine", "auto")
    if engine == "reference":
        engine = "auto"  # the design study needs ~2000 step responses: prefer the fast engine when present
    res = run_paper_design(Path(out_dir) / "design", iterations=iterations, engine=engine,
                           progress=not options.get("quiet", False), link_prefix="design/")
    if isinstance(options, dict):
        options["design_result"] = res   # the report's summary and paper comparison read it
    return res["markdown"].splitlines() + [""]


def _sayer(progress):
    if callable(progress):
        return progress
    if progress:
        return lambda msg: print(msg, file=sys.stderr, flush=True)
    return lambda msg: None


def _close(fig) -> None:
    pyplot().close(fig)
