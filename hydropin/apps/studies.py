"""Two worked design studies on real robots (``hydropin design-study NAME``; docs/design.md).

Step of the data flow: *robot + task -> problem -> NSGA-II -> front -> chosen design -> report*.
Each study is a robot with a task under a controller (:mod:`hydropin.control`), a design space over
its cylinder attachments, task objectives and constraints; :func:`run_study` runs NSGA-II on it,
picks a design from the Pareto front by the study's weights, writes it back (sidecar and URDF,
reloaded and re-scored to check the round trip) and reports the front, the chosen design, the
convergence and a replay of the nominal and the chosen design.

- ``excavator_dig``: the bundled ``excavator_3dof`` (boom, stick, bucket; the bucket cylinder spans
  two joints) moves its bucket teeth to a wall and digs into it under a joint-space position loop.
  Objectives: the digging force (e3, the peak endpoint force the cylinders deliver, with the teeth on
  the wall), the approach's tracking error (before the teeth reach the wall) and the hydraulic energy
  drawn from the supply (pump sizing).
- ``panda_pick_place``: example-robot-data's Franka Panda with the bundled 3-cylinder sidecar
  (``robots/panda_3cyl.hydro.toml``: slew, shoulder, elbow cylinders; the other arm joints electric, held by
  a joint servo) carries a 2 kg payload from a pick to a place posture and back along minimum-jerk
  moves. Objectives: tracking error, hydraulic energy and the static force capacity at the pick and
  place postures (the worst of the two).

Budgets: ``full`` (the README command) and ``ci`` (a few generations, what CI runs end to end).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

import hydropin as hp
from hydropin.design.objectives import TRACKING, Objective, over_postures, tracking
from hydropin.design.problem import DesignProblem
from hydropin.design.space import DesignSpace, DesignVariable
from hydropin.design.step import StepResponse
from hydropin.errors import DesignError
from hydropin.io.paths import write_text_atomic

__all__ = ["STUDIES", "Budget", "Study", "StudyReport", "approach_tracking", "excavator_dig_robot",
           "panda_pick_place_robot", "run_study", "study_problem"]


@dataclass(frozen=True)
class Budget:
    """NSGA-II settings of one run: population size and generations (designs = pop_size × n_gen)."""

    pop_size: int
    n_gen: int


# --------------------------------------------------------------------------- shared pieces
def _minimum_jerk_path(waypoints: np.ndarray, times: np.ndarray, dt: float = 1e-3) -> tuple:
    """Rest-to-rest minimum-jerk moves through ``waypoints`` (K, n) reached at ``times`` (K,) [s]:
    samples (t, r, ṙ) every ``dt`` with the exact rates (hp.targets.sampled interpolates them)."""
    t = np.arange(0.0, times[-1] + dt / 2, dt)
    r = np.empty((t.size, waypoints.shape[1]))
    rd = np.zeros_like(r)
    r[:] = waypoints[0]
    for k in range(1, len(times)):
        T = times[k] - times[k - 1]
        on = (t >= times[k - 1]) & (t <= times[k])
        s = (t[on] - times[k - 1]) / T
        d = waypoints[k] - waypoints[k - 1]
        r[on] = waypoints[k - 1] + d * (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None]
        rd[on] = d * ((30 * s**2 - 60 * s**3 + 30 * s**4) / T)[:, None]
        r[t > times[k]] = waypoints[k]
    return t, r, rd


def approach_tracking(t_end: float) -> Objective:
    """Minus the largest tracking error [rad, m or N] of the controller up to ``t_end`` [s]
    (:func:`hydropin.design.objectives.tracking` with ``until``): the free-air part of a task that then
    pushes against an obstacle, where the target is not reached by design."""
    return Objective("approach_tracking", partial(tracking, until=float(t_end)), needs_trajectory=True,
                     unit="rad, m or N", description=f"minus the largest tracking error before t = {t_end:g} s",
                     supports=TRACKING.supports)


def _attachment_space(robot, entries, rel: float, name: str) -> DesignSpace:
    """Variables on attachment coordinates: ``(cylinder, field, component)`` each within ±rel·|value|
    (at least ±2 cm) of the base design."""
    variables = []
    for cyl, fld, comp in entries:
        c = robot.cylinders[robot.cylinder_index(cyl)]
        v = float(getattr(c, fld)["xyz".index(comp)])
        half = max(rel * abs(v), 0.02)
        tag = "base" if fld == "base_point" else "rod"
        variables.append(DesignVariable(f"{cyl}_{tag}_{comp}", v - half, v + half, fld, cyl, comp,
                                        description=f"{cyl} cylinder {tag} pin, {comp} in its link frame [m]"))
    return DesignSpace(tuple(variables), name=name, robot=robot.name)


def _with_task(base, tuned, targets, load, time_constant: float, joints=None):
    """Both studies' loop: joint-space PI (kp from :func:`hydropin.control.position_gains`, T_i = 0.3 s)
    with
    the exact velocity feed-forward 1/K_v, spools limited to 1 mm; the valve's √Δp regularised at 1e4 Pa
    (a stalled or slowly settling valve otherwise makes every integrator crawl, docs/control.md); ``load``
    the task's environment. The gains come from ``tuned``, the bundled nominal design, whatever ``base`` is:
    every design of a study runs the same controller (a reloaded design too), as the optimiser ran them."""
    kp = hp.control.position_gains(tuned, time_constant, joints=joints)
    ctrl = hp.control.position(targets, kp=kp, ki=kp / 0.3, joints=joints,
                               feedforward=1.0 / hp.control.valve_gain(tuned), limit=1e-3)
    return base.with_fluid(valve_regularization=1e4).with_environment([load]).with_controller(ctrl)


# --------------------------------------------------------------------------- excavator: digging
EXCAVATOR_WALL_GAP = 0.05      # m in front of the nominal teeth
EXCAVATOR_REACH = 0.12         # m: the target goes this far forward, so 7 cm into the wall
EXCAVATOR_CONTACT = 0.55       # s: the nominal arm's teeth reach the wall near here


def excavator_dig_robot(base=None, *, time_constant: float = 0.06):
    """``excavator_3dof`` with its digging task: a wall 5 cm in front of the nominal bucket teeth
    (normal −x, 2 MN/m penalty contact, friction 0.5) and a joint-space PI loop with velocity
    feed-forward (kp from :func:`hydropin.control.position_gains` for ``time_constant``) moving the teeth
    12 cm forward at constant height along a 0.8 s minimum-jerk move from t = 0.1 s, then holding: the
    teeth stop at the wall and the cylinders push. Valve spools limited to 1 mm (the valves' rated
    opening); the exact √Δp valve regularised at 1e4 Pa so the stalled push does not crawl. ``base``: another
    design of ``excavator_3dof`` (default: the bundled one) gets the same task."""
    import pinocchio as pin  # Pinocchio is a core dependency; imported here as the study's kinematics

    tuned = hp.load_robot("excavator_3dof")
    base = tuned if base is None else base
    model, data = base.model, base.model.createData()
    fid = base.end_effector_id
    q0 = base.q_nominal.copy()
    pin.framesForwardKinematics(model, data, q0)
    tip = data.oMf[fid].translation.copy()
    J = pin.computeFrameJacobian(model, data, q0, fid, pin.LOCAL_WORLD_ALIGNED)[[0, 2]]
    q1 = q0 + np.linalg.pinv(J) @ np.array([EXCAVATOR_REACH, 0.0])     # forward at constant height
    wall = hp.environment.wall(base.end_effector, normal=(-1.0, 0.0, 0.0),
                               origin=tip + [EXCAVATOR_WALL_GAP, 0.0, 0.0], stiffness=2e6, damping=2e4,
                               friction=0.5)
    return _with_task(base, tuned, hp.targets.minimum_jerk(q1, 0.8, t0=0.1), wall, time_constant)


#: (cylinder, field, component) of the excavator study's variables: each pin's position along its link
EXCAVATOR_VARIABLES = tuple((c, f, "x") for c in ("boom", "stick", "bucket") for f in ("base_point", "rod_point"))


def _excavator_objectives(robot) -> tuple:
    return ("e3", approach_tracking(EXCAVATOR_CONTACT), "hydraulic_energy")


# --------------------------------------------------------------------------- panda: pick and place
PANDA_DRIVEN = ("panda_joint1", "panda_joint2", "panda_joint4")
PANDA_ELECTRIC = ("panda_joint3", "panda_joint5", "panda_joint6", "panda_joint7", "panda_finger_joint1")
PANDA_PAYLOAD = 2.0            # kg at the hand's TCP
PANDA_PICK = (0.35, 0.55, -1.25)      # rad on PANDA_DRIVEN
PANDA_PLACE = (-0.35, 0.45, -1.40)


def panda_pick_place_robot(base=None, *, time_constant: float = 0.06):
    """The bundled 3-cylinder Panda with a 2 kg payload at ``panda_hand_tcp`` and its pick-and-place task:
    minimum-jerk moves nominal → pick (0.1–0.7 s) → place (0.9–1.7 s) → nominal (1.9–2.5 s) on the three
    driven joints under a joint-space PI loop with velocity feed-forward; the electric joints (3, 5, 6, 7
    and the fingers, half open) held by a PD joint servo (kp 2000 N·m/rad, kd 60 N·m·s/rad) with their gravity torque
    at the nominal posture as feed-forward. ``base``: another design of the 3-cylinder Panda (default: the
    bundled ``robots/panda_3cyl.hydro.toml``) gets the same payload and task."""
    import pinocchio as pin

    tuned = hp.load_robot("panda_3cyl")
    base = (tuned if base is None else base).with_payload(PANDA_PAYLOAD, "panda_hand_tcp")
    model = base.model
    g = pin.computeGeneralizedGravity(model, model.createData(), base.q_nominal)
    iv = [int(model.joints[model.getJointId(n)].idx_v) for n in PANDA_ELECTRIC]
    # the fingers sit at their lower limit (0) in the nominal posture: hold them half open instead
    ref = [0.02 if "finger" in n else float(base.q_nominal[model.joints[model.getJointId(n)].idx_q])
           for n in PANDA_ELECTRIC]
    servo = hp.environment.joint_servo(list(PANDA_ELECTRIC), kp=2000.0, kd=60.0, reference=ref, feedforward=g[iv])
    iq = [int(model.joints[model.getJointId(n)].idx_q) for n in PANDA_DRIVEN]
    q0 = base.q_nominal[iq]
    way = np.array([q0, PANDA_PICK, PANDA_PICK, PANDA_PLACE, PANDA_PLACE, q0])
    t, r, rd = _minimum_jerk_path(way, np.array([0.1, 0.7, 0.9, 1.7, 1.9, 2.5]))
    t = np.concatenate([[0.0], t + 0.1])
    r, rd = np.vstack([r[:1], r]), np.vstack([rd[:1], rd])
    return _with_task(base, tuned, hp.targets.sampled(t, r, rd), servo, time_constant, joints=list(PANDA_DRIVEN))


#: the Panda study's variables: for each cylinder, the base and rod pin coordinates that set its moment arm
PANDA_VARIABLES = (("slew", "base_point", "y"), ("slew", "rod_point", "x"), ("shoulder", "base_point", "x"),
                   ("shoulder", "rod_point", "y"), ("elbow", "base_point", "z"), ("elbow", "rod_point", "x"))


def _panda_objectives(robot) -> tuple:
    Q = np.repeat(robot.q_nominal[None, :], 2, axis=0)
    model = robot.model
    for k, name in enumerate(PANDA_DRIVEN):
        i = int(model.joints[model.getJointId(name)].idx_q)
        Q[:, i] = PANDA_PICK[k], PANDA_PLACE[k]
    return ("tracking", "hydraulic_energy", over_postures("force_capacity", Q, name="force_capacity_min"))


# --------------------------------------------------------------------------- the studies
@dataclass(frozen=True)
class Study:
    """A worked design study: the robot with its task, space, objectives, weights, constraints, run.

    ``robot(base=None)`` builds the base design with its task, or puts the same task on another design
    of the same machine (a reloaded sidecar), so a written-back design is scored as the optimiser
    scored it.
    """

    name: str
    title: str
    robot: Callable[[], Any]
    space: Callable[[Any], DesignSpace]
    objectives: Callable[[Any], tuple]
    weights: Mapping[str, float]
    constraints: tuple
    step: StepResponse
    budgets: Mapping[str, Budget]


#: Both studies' budgets: ``full`` 24 × 12 = 288 designs, ``ci`` 6 × 2 (what CI runs).
BUDGETS: Mapping[str, Budget] = {"full": Budget(24, 12), "ci": Budget(6, 2)}

STUDIES: dict[str, Study] = {
    "excavator_dig": Study(
        "excavator_dig", "excavator_3dof digging into a wall under position control",
        excavator_dig_robot, partial(_attachment_space, entries=EXCAVATOR_VARIABLES, rel=0.25, name="excavator_dig"),
        _excavator_objectives,
        {"e3": 0.5, "approach_tracking": 0.25, "hydraulic_energy": 0.25}, ("stroke", "dead_point"),
        StepResponse(duration=1.5, n_samples=301, method="ROS23", rtol=1e-6),
        BUDGETS),
    "panda_pick_place": Study(
        "panda_pick_place", "3-cylinder Panda carrying 2 kg from pick to place",
        panda_pick_place_robot, partial(_attachment_space, entries=PANDA_VARIABLES, rel=0.25, name="panda_pick_place"),
        _panda_objectives,
        {"tracking": 0.4, "hydraulic_energy": 0.3, "force_capacity_min": 0.3}, ("stroke", "dead_point"),
        StepResponse(duration=2.7, n_samples=271, method="ROS23", rtol=1e-6),
        BUDGETS),
}


def get_study(name: str) -> Study:
    if name not in STUDIES:
        raise DesignError(f"unknown design study {name!r}; studies: {sorted(STUDIES)}.")
    return STUDIES[name]


def study_problem(name: str, *, engine: str = "auto", robot=None) -> DesignProblem:
    """The :class:`DesignProblem` of study ``name`` (on ``robot``, default the study's base design)."""
    from hydropin.engines import resolve_engine

    study = get_study(name)
    resolved = resolve_engine(engine)
    if resolved != "compiled":
        raise DesignError(f"design study {name!r} runs its task with ROS23 (stiff contacts and stalled valves), which "
                          "needs the compiled engine: install a C compiler (gcc) and use engine 'auto' or "
                          f"'compiled' (got {engine!r}, which resolves to {resolved!r}).")
    base = study.robot() if robot is None else robot
    return DesignProblem(base, study.space(base), study.objectives(base), dict(study.weights),
                         engine=resolved, step=study.step, constraints=study.constraints)


# --------------------------------------------------------------------------- running one
@dataclass
class StudyReport:
    """What :func:`run_study` wrote and measured (also in ``<out>/report.json``).

    Attributes
    ----------
    name : str
    out : Path                  the report folder
    result : OptimizationResult the NSGA-II run (``front``, ``batches``, ``x`` = the chosen design)
    chosen : dict               the chosen design: ``x`` by variable, raw ``values``, ``constraints``
    nominal : dict              the base design's raw objective values
    reloaded : dict             the chosen design's objective values after a sidecar and a URDF round trip
    wall_time : float [s]       the optimisation (evaluations only, not compile, report or replays)
    evaluations_per_second : float  designs simulated per second (repeats the cache answered not counted)
    hypervolume : (n_gen,) array the normalised front's hypervolume per generation (:func:`hypervolume_history`)
    files : dict name -> Path
    """

    name: str
    out: Path
    result: Any
    chosen: dict
    nominal: dict
    reloaded: dict
    wall_time: float
    evaluations_per_second: float
    hypervolume: np.ndarray
    files: dict

    def summary(self) -> str:
        """Three lines for a terminal: designs and rate, front size, nominal → chosen objective values."""
        lines = [f"{self.name}: {self.result.n_evaluations} designs in {self.wall_time:.2f} s "
                 f"({self.evaluations_per_second:.2f} per second); Pareto front of {len(self.result.front)}"]
        lines += [f"  {n}: nominal {self.nominal[n]:.5g} -> chosen {v:.5g}" for n, v in self.chosen["values"].items()]
        return "\n".join(lines + [f"report: {self.out / 'report.md'}"])


def hypervolume_history(problem, batches) -> np.ndarray:
    """Per batch (generation), the hypervolume of the acceptable designs evaluated so far, in the
    normalised objectives (each maximised), with the first generation's nadir as the reference point
    (the worst value of every objective among its acceptable designs): fixed for the run, so the
    history never decreases, and it grows as the front moves out."""
    from pymoo.indicators.hv import HV  # lazy: the design extra

    names = problem.names

    def F(results):
        return np.array([[-r.normalized[n] for n in names] for r in results if r.acceptable],
                        dtype=float).reshape(-1, len(names))

    first = F(batches[0][2]) if batches else np.empty((0, len(names)))
    if len(first) == 0:
        return np.zeros(len(batches))
    ref = first.max(axis=0)
    indicator = HV(ref_point=ref)
    seen = np.empty((0, len(names)))
    out = []
    for _, _, results in batches:
        seen = np.vstack([seen, F(results)])
        inside = seen[np.all(seen < ref, axis=1)]
        out.append(float(indicator(inside)) if len(inside) else 0.0)
    return np.array(out)


def _say(msg: str, quiet: bool) -> None:
    if not quiet:
        print(f"[design-study] {msg}", file=sys.stderr, flush=True)


def _fmt(v: float) -> str:
    return f"{v:.5g}"


#: The files :func:`run_study` writes into its folder (replaced when they exist).
REPORT_FILES = ("report.md", "report.json", "front.csv", "front.png", "convergence.png", "chosen.hydro.toml",
                "chosen.urdf", "nominal.html", "chosen.html")


def run_study(name: str, out: str | Path, *, budget: str = "full", engine: str = "auto", seed: int = 0,
              executor=None, replay: bool = True, plots: bool = True, quiet: bool = False,
              option: str = "out") -> StudyReport:
    """Run design study ``name`` (:data:`STUDIES`) and write its report to the folder ``out``.

    NSGA-II (pymoo) on the study's problem for the budget's population and generations; the design
    the study's weights pick from the Pareto front is written back (``chosen.hydro.toml``,
    ``chosen.urdf``), both files are reloaded and re-scored, and the folder gets ``report.md``,
    ``report.json``, ``front.csv``, ``front.png``, ``convergence.png`` and the replays
    ``nominal.html`` and ``chosen.html`` (the task of each design; needs meshcat, skipped with a
    note without it).

    Parameters
    ----------
    name : str
    out : str or Path
        Report folder (created; files in it are replaced).
    budget : {"full", "ci"}
        ``ci`` is a few generations: the whole pipeline, end to end, in CI time.
    engine : {"auto", "compiled", "reference"}
    executor : Executor-like, optional
        Evaluates each generation (a process pool: ``hydropin.design.pool.worker_pool``).
    option : str
        How error messages name ``out`` (the CLI passes ``"--out"``).
    """
    from hydropin.design import optimize
    from hydropin.design.plots import plot_convergence
    from hydropin.io import paths

    study = get_study(name)
    if budget not in study.budgets:
        raise DesignError(f"design study {name!r}: unknown budget {budget!r}; budgets: {sorted(study.budgets)}.")
    plan = study.budgets[budget]
    if not str(out).strip():
        raise DesignError(f"{option} is empty; pass a folder for the report (e.g. design-study-{name}).")
    out = paths.check_output_dir(out, option, error=DesignError)
    blocked = [f for f in REPORT_FILES if (out / f).exists() and not (out / f).is_file()]
    if blocked:   # before the optimisation, not after it
        raise DesignError(f"{option} {out}: {blocked} exist there and are not files; the report writes files of "
                          "these names. Fix: remove them or pass another folder.")
    _say(f"{name}: {study.title}; NSGA-II {plan.pop_size} x {plan.n_gen} ({budget} budget)", quiet)
    import warnings

    problem = study_problem(name, engine=engine)
    with warnings.catch_warnings(record=True) as caught:
        # per-design validity warnings (a design cavitating, a joint on its limit) are counted in the report,
        # not printed once per design
        warnings.simplefilter("always", hp.HydropinWarning)
        start = time.perf_counter()
        nominal = problem.nominal_values      # compiles the task's kernel once
        compile_time = time.perf_counter() - start
        _say(f"nominal design scored in {compile_time:.1f} s (includes compiling)", quiet)
        res = optimize(problem, "pymoo:NSGA2", population=plan.pop_size, iterations=plan.n_gen, seed=seed,
                       executor=executor)
    n_warn = sum(issubclass(w.category, hp.HydropinWarning) for w in caught)
    wall = float(res.wall_time)
    # the rate counts designs simulated: a repeat the problem's cache answered took no time
    simulated = res.n_evaluations - res.n_cached
    rate = simulated / wall if wall > 0 else float("nan")
    _say(f"{res.n_evaluations} designs ({res.n_cached} repeats from the cache) in {wall:.1f} s ({rate:.2f} "
         f"simulated per second); front of {len(res.front)}", quiet)
    chosen_robot = res.robot
    files = {"sidecar": chosen_robot.save_sidecar(out / "chosen.hydro.toml"),
             "urdf": chosen_robot.save_urdf(out / "chosen.urdf"),
             "front_csv": res.front.to_csv(out / "front.csv")}
    reloaded = {}
    for key in ("sidecar", "urdf"):
        back = study.robot(hp.load_robot(files[key]))
        again = study_problem(name, engine=problem.engine, robot=back)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", hp.HydropinWarning)
            reloaded[key] = dict(again.with_options(normalize=False).nominal_values)
    hv = hypervolume_history(problem, res.batches)
    if plots:
        files["front_png"] = res.front.plot(out / "front.png", picked=res.front.pick(problem.weights))
        files["convergence_png"] = _plot_convergence(res, hv, out / "convergence.png", plot_convergence)
    replay_note = ""
    if replay:
        replay_note = _replays(study, problem, {"nominal": problem.robot, "chosen": chosen_robot}, out, files, quiet)
    chosen = {"x": dict(zip(problem.space.names, map(float, res.x))), "values": dict(res.result.values),
              "normalized": dict(res.result.normalized), "constraints": dict(res.result.constraints)}
    report = StudyReport(name, out, res, chosen, dict(nominal), reloaded, wall, rate, hv, files)
    _write_report(study, problem, report, plan, budget, seed, compile_time, n_warn, replay_note)
    _say(f"report: {out / 'report.md'}", quiet)
    return report


def _plot_convergence(res, hv: np.ndarray, path: Path, plot_convergence) -> Path:
    import matplotlib

    matplotlib.use("Agg")   # headless: a file, never a window
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(9.0, 3.4))
    gen = np.arange(len(hv))
    a.plot(gen, hv, "o-")
    a.set_xlabel("generation")
    a.set_ylabel("hypervolume from generation 0's nadir")
    a.set_title("front")
    b.plot(np.arange(len(res.best_score)), res.best_score, "o-")
    b.set_xlabel("generation")
    b.set_ylabel("best weighted score")
    b.set_title("weighted pick")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _replays(study: Study, problem, robots: Mapping[str, Any], out: Path, files: dict, quiet: bool) -> str:
    try:
        import hydropin.viz as viz  # optional (meshcat); viz imports hydropin, never the reverse

        viz.require_meshcat()
    except (ImportError, hp.HydropinError) as exc:
        return f"Replays skipped: {exc}."
    import warnings

    from hydropin.design.step import rest_state

    step = study.step
    for key, robot in robots.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", hp.HydropinWarning)
            traj = hp.simulate(robot, rest_state(robot), step.duration, representation=problem.representation,
                               method=step.method, rtol=step.rtol, t_eval=step.t_eval(), engine=problem.engine)
        _say(f"replay {key}", quiet)
        files[f"replay_{key}"] = viz.record(robot, traj, out / f"{key}.html", speed=0.5, forces=True,
                                            title=f"hydropin design study {study.name}: {key} design")
    return ""


def _write_report(study: Study, problem, rep: StudyReport, plan: Budget, budget: str, seed: int,
                  compile_time: float, n_warn: int, replay_note: str) -> None:
    names = problem.names
    space = problem.space
    x_nom = space.nominal(problem.robot)
    drift = {key: max(abs(vals[n] - rep.chosen["values"][n]) / max(abs(rep.chosen["values"][n]), 1e-300)
                      for n in names) for key, vals in rep.reloaded.items()}
    lines = [f"# Design study `{study.name}`", "", study.title, "",
             f"- robot: `{problem.robot.name}`; engine {problem.engine}; task {study.step.duration:g} s "
             f"({study.step.method}, rtol {study.step.rtol:g})",
             f"- NSGA-II, population {plan.pop_size}, {plan.n_gen} generations (`{budget}` budget, seed {seed})",
             f"- {rep.result.n_evaluations} designs ({rep.result.n_cached} repeats answered from the cache) in "
             f"{rep.wall_time:.2f} s: **{rep.evaluations_per_second:.2f} design evaluations per second** "
             f"(nominal design and kernel compile: {compile_time:.1f} s, not counted)",
             f"- Pareto front: {len(rep.result.front)} of {rep.result.front.evaluated} evaluated designs "
             f"(`front.csv`, `front.png`); hypervolume (normalised objectives, from the first generation's nadir): "
             f"{rep.hypervolume[-1]:.4g} (`convergence.png`)",
             f"- validity warnings raised by evaluated designs: {n_warn}", "",
             "## Objectives (maximised; costs enter negated)", "",
             "| objective | weight | nominal | chosen | chosen / abs(nominal) |", "|---|---:|---:|---:|---:|"]
    for n in names:
        lines.append(f"| {n} | {problem.weights[n]:g} | {_fmt(rep.nominal[n])} | {_fmt(rep.chosen['values'][n])} | "
                     f"{_fmt(rep.chosen['normalized'][n])} |")
    lines += ["", "## Chosen design (the front member the weights pick)", "",
              "| variable | bounds | nominal | chosen |", "|---|---|---:|---:|"]
    for v, xn in zip(space.variables, x_nom):
        lines.append(f"| {v.name} | [{v.lower:.4g}, {v.upper:.4g}] | {xn:.4g} | {rep.chosen['x'][v.name]:.4g} |")
    cons = ", ".join(f"{k} = {g:.3g}" for k, g in rep.chosen["constraints"].items())
    lines += ["", f"Constraints (g ≤ 0 holds): {cons}",
              "", "## Written back", "",
              "`chosen.hydro.toml` (sidecar) and `chosen.urdf` (URDF with inline annotations). Each was loaded back, "
              "given the study's task and scored again; largest relative change of an objective: "
              + ", ".join(f"{k} {d:.3g}" for k, d in drift.items()) + ".", "", "## Replays", ""]
    if replay_note:
        lines.append(replay_note)
    else:
        lines += ["- [nominal design](nominal.html)", "- [chosen design](chosen.html)"]
    write_text_atomic(rep.out / "report.md", "\n".join(lines) + "\n", what="study report", error=DesignError)
    data = {"study": study.name, "budget": budget, "seed": seed, "pop_size": plan.pop_size, "n_gen": plan.n_gen,
            "engine": problem.engine, "evaluations": int(rep.result.n_evaluations),
            "cached_evaluations": int(rep.result.n_cached), "wall_time": rep.wall_time,
            "evaluations_per_second": rep.evaluations_per_second, "compile_and_nominal_time": compile_time,
            "front_size": len(rep.result.front), "hypervolume": rep.hypervolume.tolist(), "weights": problem.weights,
            "nominal": rep.nominal, "chosen": rep.chosen, "reloaded": rep.reloaded, "reload_drift": drift,
            "warnings": n_warn, "files": {k: Path(p).name for k, p in rep.files.items()}}
    write_text_atomic(rep.out / "report.json", json.dumps(data, indent=2, default=float), what="study report",
                      error=DesignError)
