"""Batches of designs: N parameter sets of one robot topology in one compiled call.

The optimisation workload. All designs share the Pinocchio
model and the compiled kernel; each design contributes one row of runtime parameters and one
initial state. Without an executor the whole batch runs in one call into the compiled loop;
with a ``concurrent.futures``-compatible executor (``ThreadPoolExecutor`` works in parallel
because the compiled call releases the GIL; ``ProcessPoolExecutor`` and dask's
``client.get_executor()`` also work) the batch is split into chunks, one call per chunk.

Results are stacked time-major per design: ``states`` is ``(B, N, nx)``.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from hydropin.engines import get_engine, model_fingerprint
from hydropin.engines.base import Stats, failure_message, fixed_grid
from hydropin.engines.integrators import FIXED_STEP_METHODS
from hydropin.engines.watch import WATCH_STATS, watch_size
from hydropin.errors import DesignError, HydropinError, ModelError, OptionError, SimulationError
from hydropin.io.annotations import END_ALIASES
from hydropin.model.circuit import Circuit
from hydropin.model.ownership import check_model
from hydropin.model.robot import Robot, State
from hydropin.model.statics import rest_pressures
from hydropin.model.variants import POINT_FIELDS, POINT_KEYS, cylinder_variants, points_variant_of, rebuilt
from hydropin.physics.plant.elements import element_numbers, elements_of, n_element_states, plant_key
from hydropin.physics.representations import PressureRepresentation, Representation
from hydropin.physics.schema import (
    CYL_WIDTH,
    CYLINDER_FIELDS,
    ParamLayout,
    check_params,
    pack_params,
    with_placeholders,
)
from hydropin.physics.xp import NUMPY
from hydropin.results.derived import trajectory_from_states
from hydropin.results.summary import summarize
from hydropin.results.validity import check_batch
from hydropin.simulation.batch_result import BatchResult
from hydropin.simulation.options import SimOptions
from hydropin.simulation.preparation import (
    choose_engine,
    default_atol,
    initial_vector,
    make_representation,
    measured_channels,
    prepare_run,
)

__all__ = ["BatchResult", "apply_design", "simulate_batch", "run_batch"]

DEFAULT_SAMPLES = 101


def apply_design(robot, design) -> Any:
    """A design variant of ``robot``.

    Parameters
    ----------
    robot : Robot
    design : Robot or mapping
        A Robot (used as is; it must share ``robot``'s topology), or a mapping whose keys are
        cylinder names or indices (values: keyword arguments of :meth:`Robot.replace_cylinder`,
        e.g. ``{"cyl1": {"base_point": (0, 0, 0.12)}}``), ``"all"`` (fields applied to every
        cylinder) and ``"fluid"`` (keyword arguments of :meth:`Robot.with_fluid`).

    Returns
    -------
    Robot
    """
    if isinstance(design, Robot):
        return design
    if not isinstance(design, Mapping):
        raise DesignError(
            "a design must be a Robot or a mapping {cylinder: {field: value}, 'fluid': {...}}; "
            f"got {type(design).__name__}."
        )
    # The batch mapping is a shorthand for a design table (Robot.with_design builds every variant).
    table: dict[str, Any] = {"cylinders": []}
    for key, changes in design.items():
        if not isinstance(changes, Mapping):
            raise DesignError(f"design entry {key!r} must map field names to values, got {changes!r}.")
        if key == "fluid":
            table["fluid"] = dict(changes)
        elif key == "all":
            table["cylinders"] += [{"name": name, **changes} for name in robot.cylinder_names]
        else:
            table["cylinders"].append({"name": robot.cylinders[robot.cylinder_index(key)].name, **changes})
    return robot.with_design(table)


def _x0_items(x0, B: int, nx: int, initial_representation: str) -> list:
    """``x0`` of :func:`simulate_batch` as one entry per design: None, a State, a callable or an (nx,) array."""
    if x0 is None or callable(x0) or isinstance(x0, State):
        return [x0] * B
    if isinstance(x0, Sequence) and len(x0) == B and all(isinstance(s, State) for s in x0):
        return list(x0)
    expected = (f"`x0` must be None (rest states), a State, a callable robot -> State, a list of {B} States, "
                f"or an array ({nx},) / ({B}, {nx}) of {initial_representation!r} vectors")
    try:
        arr = np.asarray(x0, dtype=float)
    except (TypeError, ValueError):
        raise OptionError(f"{expected}; got {type(x0).__name__} {x0!r:.80}.") from None
    if arr.shape == (nx,):
        return [arr] * B
    if arr.shape != (B, nx):
        raise OptionError(f"{expected}; got shape {arr.shape}.")
    return list(arr)


def _initial_state(r, x0, rep, initial_representation: str, casimir_reference: str):
    """Initial state vector of design ``r`` in ``rep`` from its entry of :func:`_x0_items`."""
    if x0 is None:   # rest_state builds its State through Robot.state, which checks it: no second check
        return r.rest_state().vector(r, rep)
    if callable(x0):
        return initial_vector(r, x0(r), rep, initial_representation, casimir_reference)
    return initial_vector(r, x0, rep, initial_representation, casimir_reference)


@dataclass(frozen=True)
class _SetupJob:
    """What the set-up of every chunk of designs reads (pickled once per chunk for a worker process)."""

    robot: Any                    # the base design, as given
    representation: Any           # the run's representation: a name or an instance
    initial_representation: str
    casimir_reference: str
    external_force: Any           # the constant end-effector force packed into every design's parameters
    forced: Circuit | None = None  # the batch's union of optional circuit terms, when it differs from the base's
    choose: tuple | None = None   # method="auto": (inputs, duration, accuracy, engine) of the choice


@dataclass
class _SetupPart:
    """One chunk's designs, set up: every design's robot (the base for an invalid design) and failure
    message (None if valid); initial vectors, packed parameters, tolerance scales and (auto) choices
    of the valid ones; the union of their optional circuit terms."""

    robots: list
    failures: list
    X0: np.ndarray                # (valid designs, nx)
    P: np.ndarray                 # (valid designs, np)
    scales: np.ndarray            # (valid designs, nx): atol = rtol × scale
    circuit: Circuit
    choices: list = field(default_factory=list)
    shipped: bool = False         # robots as deltas (_robot_delta) from a worker process


def _setup_chunk(args) -> _SetupPart:
    """Worker: set up designs ``lo, lo + 1, ...`` (module level, so processes can import it). With a
    ``prior`` part only the auto choices are added to it; with ``ship`` its robots go back as deltas."""
    job, lo, designs, x0_items, prior, ship = args
    base = job.robot if job.forced is None else dataclasses.replace(job.robot, effects=job.forced)
    rep = make_representation(base, job.representation, job.casimir_reference)
    part = prior if prior is not None else _setup_designs(job, base, rep, lo, designs, x0_items)
    robots = part.robots if not part.shipped else [_from_delta(base, d) for d in part.robots]
    if job.choose is not None and len(part.X0):
        from hydropin.simulation.auto import choose_methods  # only method="auto" loads the chooser

        inputs, duration, accuracy, engine = job.choose
        ok = [r for r, f in zip(robots, part.failures) if f is None]
        part.choices = choose_methods(ok, [make_representation(r, rep) for r in ok], part.X0, part.P, inputs,
                                      duration, accuracy, engine=engine, scales=part.scales)
    if ship and not part.shipped:
        part.robots, part.shipped = [_robot_delta(base, r) for r in robots], True
    return part


def _robot_delta(base, r) -> dict | None:
    """The fields of design ``r`` that are not ``base``'s own objects: what a worker sends back (a variant
    shares the model, the URDF text and most numbers with the base, so the deltas pickle much smaller than
    whole robots)."""
    if r is base:
        return None
    return {f.name: getattr(r, f.name) for f in dataclasses.fields(r)
            if getattr(r, f.name) is not getattr(base, f.name)}


def _from_delta(base, delta: dict | None):
    """The design a worker set up, rebuilt on ``base`` from :func:`_robot_delta` (checked there)."""
    return base if delta is None else rebuilt(base, delta)


def _setup_designs(job: _SetupJob, base, rep, lo: int, designs, x0_items) -> _SetupPart:
    robots, failures, X0, P, scales = [], [], [], [], []
    union = job.robot.circuit
    # The common case of a design sweep, attachment points only from rest: set up together (_points_setup);
    # every other design, and a fast one that any check refuses, one by one below.
    fast = _points_setup(job, base, rep, designs, x0_items)
    variants: list = []
    for k, design in enumerate(designs):
        if k in fast:
            variants.append(fast[k][0])
            continue
        try:
            r = _variant(job.robot, design, lo + k)
            union = union.union(r.circuit)
            variants.append(r if job.forced is None else dataclasses.replace(r, effects=job.forced))
        except OptionError:
            raise
        except (HydropinError, ValueError, TypeError) as exc:
            variants.append(exc)
    for k, design in enumerate(designs):
        b = lo + k
        if k in fast:
            r, x0_b, Pb, scale = fast[k]
            X0.append(x0_b)
            P.append(Pb)
            scales.append(scale)
            failures.append(None)
            robots.append(r)
            continue
        try:
            r = variants[k]
            if not isinstance(r, Robot):
                raise r
            rb = make_representation(r, rep)
            x0_b = _initial_state(r, x0_items[k], rb, job.initial_representation, job.casimir_reference)
            Pb = pack_params(r, external_force=job.external_force)
            check_params(r, Pb, f" (design {b})")
            X0.append(x0_b)
            P.append(Pb)
            scales.append(default_atol(r, rb, 1.0))
            failures.append(None)
        except OptionError:
            raise
        except (HydropinError, ValueError, TypeError) as exc:  # unknown cylinder/field, NaN, impossible value
            failures.append(str(exc) if str(exc).startswith("design ")
                            else f"design {b} ({design!r}) is invalid: {exc}")
            r = base
        robots.append(r)
    # one array per quantity (a worker pickles 3 arrays, not 3 x 500 small ones)
    return _SetupPart(robots, failures, *(np.stack(a) if a else np.zeros((0, 0)) for a in (X0, P, scales)), union)


def _points_setup(job: _SetupJob, base, rep, designs, x0_items) -> dict:
    """``k -> (robot, x0, P, scale)`` of the designs ``k`` that move attachment points only and start at
    rest, set up together: their variants (:func:`hydropin.model.variants.cylinder_variants`) and rest
    pressures (:func:`hydropin.model.statics.rest_pressures`) as one population, what they share (the base's
    parameter row, fluid, tolerance scales) once, and the initial vectors and packed rows as arrays. A
    design any check refuses is left out (the one-by-one set-up reports it by name)."""
    if job.forced is not None or base.elements or base is not job.robot:
        return {}
    rep_b = make_representation(base, rep)
    cls = type(rep_b)
    if cls.scale is not Representation.scale:   # a user's scale may read the design's numbers
        return {}
    pressure_form = (cls.state_from_pressures is Representation.state_from_pressures
                     and cls.from_pressures is PressureRepresentation.from_pressures)
    given, asked = [], []   # (k, robot) handed in; (k, changes) to build
    for k, design in enumerate(designs):
        if x0_items[k] is not None:
            continue
        if isinstance(design, Robot):
            if points_variant_of(base, design):
                given.append((k, design))
        else:
            changes = _points_changes(base, design)
            if changes is not None:
                asked.append((k, changes))
    built = cylinder_variants(base, [ch for _, ch in asked]) if asked else []
    found = sorted(given + [(k, r) for (k, _), r in zip(asked, built) if isinstance(r, Robot)], key=lambda kr: kr[0])
    if not found:
        return {}
    p_cap, p_head, errors = rest_pressures([r for _, r in found])
    rows = [j for j, error in enumerate(errors) if error is None]
    if not rows:
        return {}
    ok = [found[j] for j in rows]
    q, m, D = base.q_nominal, base.m, len(ok)
    p_cap, p_head = p_cap[rows], p_head[rows]
    if pressure_form:
        h1, h2 = rep_b.from_pressures(NUMPY, None, None, p_cap, p_head)
    else:
        hh = [make_representation(r, rep).state_from_pressures(r, q, pc, ph)
              for (_, r), pc, ph in zip(ok, p_cap, p_head)]
        h1, h2 = np.array([h[0] for h in hh]).reshape(-1, m), np.array([h[1] for h in hh]).reshape(-1, m)
    if base.circuit.pump:
        v = np.zeros(base.nv)
        extra = np.array([State(q, v, pc, ph).circuit_vector(r, make_representation(r, rep))
                          for (_, r), pc, ph in zip(ok, p_cap, p_head)]).reshape(D, -1)
    else:
        extra = np.zeros((D, base.circuit.n_extra))
    X0 = np.concatenate([np.broadcast_to(q, (D, base.nq)), np.zeros((D, base.nv)), h1, h2, extra,
                         np.zeros((D, n_element_states(base)))], axis=1)
    P = _points_params(pack_params(base, external_force=job.external_force), [r for _, r in ok])
    keep = np.all(np.isfinite(P), axis=1)   # check_params
    scale = default_atol(base, rep_b, 1.0)
    return {k: (r, X0[j], P[j], scale) for j, (k, r) in enumerate(ok) if keep[j]}


def _points_changes(robot, design) -> dict | None:
    """``{cylinder index: changes}`` of a design mapping ``{cylinder: {point: xyz}}`` (:func:`apply_design`'s
    merge of the entries naming one cylinder), or None for any other design."""
    if not isinstance(design, Mapping):
        return None
    merged: dict = {}
    for key, changes in design.items():
        if key in ("fluid", "all") or not isinstance(changes, Mapping) \
                or not POINT_KEYS.issuperset(END_ALIASES.get(k, k) for k in changes):
            return None
        try:
            i = robot.cylinder_index(key)
        except ModelError:
            return None
        merged.setdefault(i, {}).update(changes)   # with_design's merge of rows naming one cylinder
    return merged


def _points_params(P_base: np.ndarray, robots: list) -> np.ndarray:
    """(D, np) :func:`pack_params` rows of points-only variants from the base's row: their pin points,
    mid-stroke lengths and element numbers (the stall torque follows the moment arms) differ."""
    r0 = robots[0]
    m, D = r0.m, len(robots)
    lay = ParamLayout(m, r0.nv)
    P = np.repeat(P_base[None], D, axis=0)
    block = P[:, : m * CYL_WIDTH].reshape(D, m, CYL_WIDTH)
    for f in CYLINDER_FIELDS:
        if f.name in POINT_FIELDS:
            k = lay.cylinder_offset(0, f.name)
            block[:, :, k:k + f.width] = np.array([getattr(r.params, f.name) for r in robots]).reshape(D, m, f.width)
    P[:, lay.element_offset:] = np.array([element_numbers(r) for r in robots]).reshape(D, -1)
    return with_placeholders(P)


def _stacked(arrays: list) -> np.ndarray:
    """The parts' rows in order (parts without valid designs hold (0, 0))."""
    full = [a for a in arrays if len(a)]
    return np.concatenate(full) if full else np.zeros((0, 0))


def _spreads_setup(executor) -> bool:
    """Designs are set up in the executor's workers unless it runs threads (the set-up is Python: it
    holds the GIL, so threads would take turns)."""
    return executor is not None and not isinstance(executor, ThreadPoolExecutor)


def _n_chunks(executor, chunks: int | None, n: int) -> int:
    k = chunks or getattr(executor, "_max_workers", None) or os.cpu_count() or 1
    return max(1, min(int(k), n))


def _chunk_bounds(n: int, k: int) -> list[tuple[int, int]]:
    edges = np.linspace(0, n, k + 1).astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _setup_parts(job: _SetupJob, bounds, designs, x0_items, executor, prior=None) -> tuple[list, str]:
    """Every chunk's :class:`_SetupPart` (``prior``: the parts to add the auto choices to), in the
    executor's workers when ``bounds`` has several chunks, and where that happened."""
    def payloads(ship: bool) -> list:
        return [(job, a, designs[a:b], x0_items[a:b], None if prior is None else prior[i], ship)
                for i, (a, b) in enumerate(bounds)]

    if len(bounds) > 1:
        try:
            return list(executor.map(_setup_chunk, payloads(True))), "workers"
        except OptionError:
            raise
        except Exception:   # noqa: BLE001 -- e.g. an x0 callable or a design that does not pickle:
            pass            # set up here instead; a real error of a design is raised there, by name
    return [_setup_chunk(p) for p in payloads(False)], "here"


def _run_chunk(payload: dict):
    """Worker: one engine call for a chunk of designs (module level, so processes can import it)."""
    run = get_engine(payload["engine"]).run(payload["robot"], payload["rep"], payload["X0"], payload["P"],
                                            payload["options"])
    return run


def _robots_of(parts: list, base) -> list:
    """Every design's robot, in order (rebuilt on ``base`` where a worker sent deltas)."""
    return [r if not p.shipped else _from_delta(base, r) for p in parts for r in p.robots]


def simulate_batch(robot, designs: Sequence, x0=None, *, duration: float = 1.0, inputs=None, executor=None,
                   chunks: int | None = None, on_failure: str = "raise", keep: str = "states", controller=None,
                   environment=None, external_force=None, options: SimOptions | None = None,
                   **option_values) -> BatchResult:
    """Simulate many designs of one robot topology: ``hp.Simulator(robot, options).run_batch(designs, ...)``.

    Parameters
    ----------
    robot : Robot
        The base design (its Pinocchio model and cylinder topology are shared by all designs).
    designs : sequence of Robot or mappings
        See :func:`apply_design`. Designs may change attachment points, areas, stroke, dead
        volumes, valve coefficient, friction, mid-stroke length and the fluid (supply/tank
        pressure, bulk modulus), but not which links the cylinders join.
    x0 : None, State, callable robot -> State, list of States, or (nx,) / (B, nx) array
        Initial states; default: each design's gravity-balanced rest state at ``q_nominal``.
    duration : float [s]
    inputs : hydropin.inputs.Input or None
        One input shared by all designs (sine, step, sampled, piecewise_constant).
    executor : concurrent.futures.Executor-like, optional
        Anything with ``map(fn, iterable)``; the batch is split into ``chunks`` parts
        (default: the executor's worker count, else ``os.cpu_count()``).
    on_failure : {"raise", "nan"}
        Raise on the first failed design, or keep NaN states, its status code and the message
        in ``failures`` (an invalid design gets status -8 and does not stop the others).
    keep : {"states", "summary"}
        ``"states"``: every design's samples (``states``, (B, N, nx)). ``"summary"``: only the
        reductions of :mod:`hydropin.results.summary` over the samples (``summaries``: peak pressures,
        stroke margins, forces, flows, supply energy, endpoint force), computed in the C loop as
        it goes; memory does not grow with N, and no trajectory is made.
    controller, environment : optional
        As in :func:`hydropin.simulation.simulate`: every design runs under the controller (its gains are runtime
        parameters, so ``designs`` may vary them through the robot's elements) and with the loads. The
        designs share one target input; a target without an explicit ``start`` begins where the first
        design's channels are at its initial state.
    external_force : None or (3,) array [N]
        A constant end-effector force, the same for every design.
    options, **option_values :
        The run options (:class:`~hydropin.simulation.options.SimOptions`, as in
        :func:`hydropin.simulation.simulate`). In a batch:

        - ``engine``: ``"auto"`` (default) runs the whole batch in one compiled call per chunk when it
          can; the reference engine loops over the designs in Python (slow; the ground truth).
        - ``t_eval``: output times shared by all designs; default 101 evenly spaced samples of
          [0, duration].
        - ``method="auto"`` chooses per design, and every design runs at its own choice: its row is its
          single ``hp.simulate(method="auto")`` run, bit for bit, whatever the other designs are (one
          engine call per distinct choice; steps and tolerances come from short ladders).
          ``stats["auto_groups"]`` lists the runs and their designs; ``stats["dt"]`` is the smallest RK4
          step and ``stats["rtol"]`` the smallest ROS23 tolerance.
        - ``warn``: check every finished design's output samples and issue one
          :class:`~hydropin.errors.HydropinWarning` per cause for the whole batch, naming how many designs
          show it and the first one (:func:`hydropin.results.validity.check_batch`); failed designs are not
          checked.
        - ``progress`` and ``derived`` do not apply to a batch.

    Returns
    -------
    BatchResult
        ``states`` of shape ``(B, N, nx)``.
    """
    if options is None:
        options = SimOptions.from_keywords(option_values, what="hp.simulate_batch")
    elif not isinstance(options, SimOptions):
        raise OptionError(f"`options` must be an hp.SimOptions, got {type(options).__name__}.")
    elif option_values:
        options = options.replace(**option_values)
    return run_batch(robot, options, designs, x0, duration=duration, inputs=inputs, executor=executor, chunks=chunks,
                     on_failure=on_failure, keep=keep, controller=controller, environment=environment,
                     external_force=external_force)


def run_batch(robot, options: SimOptions, designs: Sequence, x0=None, *, duration: float = 1.0, inputs=None,
              executor=None, chunks: int | None = None, on_failure: str = "raise", keep: str = "states",
              controller=None, environment=None, external_force=None) -> BatchResult:
    """:func:`simulate_batch` with checked options (what :meth:`hydropin.Simulator.run_batch` calls)."""
    setup = time.perf_counter()
    if keep not in ("states", "summary"):
        raise OptionError(f"`keep` must be 'states' or 'summary', got {keep!r}.")
    if on_failure not in ("raise", "nan"):
        raise OptionError(f"`on_failure` must be 'raise' or 'nan', got {on_failure!r}.")
    if executor is not None and not callable(getattr(executor, "map", None)):
        raise OptionError(f"`executor` must be a concurrent.futures-like executor with a map(fn, iterable) method "
                          f"(ThreadPoolExecutor, ProcessPoolExecutor, dask's client.get_executor()) or None, got "
                          f"{type(executor).__name__}.")
    if chunks is not None and not (isinstance(chunks, (int, np.integer)) and not isinstance(chunks, bool)
                                   and chunks >= 1):
        raise OptionError(f"`chunks` must be a whole number >= 1 or None, got {chunks!r}.")
    if isinstance(designs, (str, bytes, Mapping)):
        raise DesignError(f"`designs` must be a sequence of designs (Robots or mappings), got a "
                          f"{type(designs).__name__}; wrap one design in a list: [design].")
    designs = list(designs)
    if not designs:
        raise DesignError("`designs` is empty; give at least one design.")
    so = options
    representation, casimir_reference, initial_representation = (so.representation, so.casimir_reference,
                                                                  so.initial_representation)
    method, atol = so.method, so.atol
    rep = make_representation(robot, representation, casimir_reference)
    if environment is not None:
        robot = robot.with_environment(environment)
    if controller is not None:
        robot = robot.with_controller(controller)
    if robot.controller is not None and inputs is not None:
        raise OptionError(f"robot '{robot.name}' runs under a {robot.controller.kind} controller: its targets are "
                          "the input; pass `inputs=None`.")
    eng = choose_engine(so.engine, robot, method=method, inputs=inputs, external_force=external_force,
                        external_force_frame=None, compiler=so.compiler)
    te = np.linspace(0.0, duration, DEFAULT_SAMPLES) if so.t_eval is None and isinstance(duration, (int, float)) \
        and not isinstance(duration, bool) and np.isfinite(duration) and duration > 0 else so.t_eval
    B = len(designs)
    auto = method == "auto"
    # compiler (and derived) are the compiled engine's; "auto" drops them where it chose the reference engine
    opts, d_const = prepare_run(
        robot, eng, rep, duration=duration, method="RK45" if auto else method, rtol=so.rtol, atol=atol, t_eval=te,
        dt=so.dt, max_step=so.max_step, first_step=so.first_step, max_steps=so.max_steps, inputs=inputs,
        external_force=external_force, external_force_frame=None, max_wall_time=so.max_wall_time, designs=B,
        engine_options=so.engine_options() if so.engine != "auto" or eng.name == "compiled" else {},
        max_output_bytes=so.max_output_bytes)
    te = opts.t_eval
    x0_items = _x0_items(x0, B, robot.nx, initial_representation)
    target_accuracy = so.target_accuracy
    # A controller's target input starts from the first design's state: its choice waits for the set-up.
    choose = (opts.inputs, opts.duration, target_accuracy, eng.name) if auto and robot.controller is None else None
    # Each design is set up on its own (a bad design is reported with on_failure="nan" and the rest still
    # run), in the executor's worker processes when there is one: the set-up is Python per design, on
    # paper_2dof as long as the integration itself, and splits over the workers like it.
    bounds = _chunk_bounds(B, _n_chunks(executor, chunks, B)) if _spreads_setup(executor) else [(0, B)]
    job = _SetupJob(robot, representation, initial_representation, casimir_reference, d_const, choose=choose)
    parts, where = _setup_parts(job, bounds, designs, x0_items, executor)
    # One kernel for the batch: the optional circuit terms of every design are compiled in (a term with
    # zero coefficients is exact), so no design's friction or leakage is silently left out.
    union = robot.circuit
    for part in parts:
        union = union.union(part.circuit)
    if union != robot.circuit:
        forced = Circuit(**{f: getattr(union, f) for f in Circuit.OPTIONAL})
        job = dataclasses.replace(job, forced=forced)
        parts, where = _setup_parts(job, bounds, designs, x0_items, executor)
        robot = dataclasses.replace(robot, effects=forced)
        rep = make_representation(robot, representation, casimir_reference)
    robots = _robots_of(parts, robot)
    failures = [f for p in parts for f in p.failures]
    if on_failure == "raise":
        first = next((f for f in failures if f is not None), None)
        if first is not None:
            raise DesignError(first)
    good = [b for b in range(B) if failures[b] is None]
    X0, P, scales = (_stacked([getattr(p, name) for p in parts]) for name in ("X0", "P", "scales"))
    if robot.controller is not None and good:
        # One target input for the batch; a target without an explicit start begins where the first
        # design's channels are at its initial state (give `start=` when the designs start elsewhere).
        r0 = robots[good[0]]
        target = r0.controller.target_input(r0, measured_channels(r0, make_representation(r0, rep), X0[0]))
        opts = dataclasses.replace(opts, inputs=target)
    choice_stats: dict = {}
    # The runs of the batch: (method, rtol, dt, positions in `good`); one unless method="auto" chose several.
    groups = [(opts.method, opts.rtol, opts.dt, list(range(len(good))))]
    if auto and good:
        if choose is None:
            job = dataclasses.replace(job, choose=(opts.inputs, opts.duration, target_accuracy, eng.name))
            parts, _ = _setup_parts(job, bounds, designs, x0_items, executor, parts)
        from hydropin.simulation.auto import auto_groups  # only method="auto" loads the chooser

        groups, choice_stats = auto_groups([c for p in parts for c in p.choices], opts, target_accuracy, eng)
    method = "+".join(dict.fromkeys(g[0] for g in groups))
    rtol = min((g[1] for g in groups if g[0] not in FIXED_STEP_METHODS), default=groups[0][1])
    nx, N = robot.nx, te.size
    keep_states = keep == "states"
    X = np.full((B, N if keep_states else 0, nx), np.nan)
    W = watch_size(robot, "full" if not keep_states else "check") if robot.m else 0
    table = np.full((B, W, len(WATCH_STATS)), np.nan) if W and (so.warn or not keep_states) else None
    opts = dataclasses.replace(opts, watch=None if table is None else "full" if not keep_states else "check",
                               keep_states=keep_states)
    # each group's options, with every design's atol (default: its scales × the group's rtol)
    runs = [(dataclasses.replace(opts, method=m, rtol=r, dt=d,
                                 atol=np.stack([scales[k] * r for k in ks]) if atol is None
                                 else np.stack([opts.atol] * len(ks))), ks) for m, r, d, ks in groups if ks]
    stats_rows = [Stats(status=-8, t_stop=0.0) for _ in range(B)]
    setup = time.perf_counter() - setup
    start = time.perf_counter()
    n_chunks, info = 0, {}
    if good:
        X0g, Pg = np.stack(X0), np.stack(P)
        n_chunks = 1 if executor is None else _n_chunks(executor, chunks, len(good))
        payloads, where_to = [], []
        for g, (opts_g, ks) in enumerate(runs):
            for a, b in _chunk_bounds(len(ks), min(n_chunks, len(ks))):
                sel = ks[a:b]
                payloads.append({"engine": eng.name, "robot": robot, "rep": rep, "X0": X0g[sel], "P": Pg[sel],
                                 "options": dataclasses.replace(opts_g, atol=opts_g.atol[a:b])})
                where_to.append((g, sel))
        parts = [_run_chunk(pl) for pl in payloads] if executor is None else list(executor.map(_run_chunk, payloads))
        info = parts[0].info
        for (g, sel), part in zip(where_to, parts):
            rows = [good[k] for k in sel]
            if keep_states:
                X[rows] = np.asarray(part.X)
            if table is not None:
                table[rows] = _chunk_summaries([part], rep, robots, rows, te, runs[g][0], keep_states)
            for b, st in zip(rows, part.stats):
                stats_rows[b] = st
    wall = time.perf_counter() - start
    method_of = {good[k]: runs[g][0].method for g, (_, ks) in enumerate(runs) for k in ks}
    for b in good:
        st = stats_rows[b]
        if not st.ok:
            failures[b] = failure_message(robots[b], method_of[b], eng.name, st, f" (design {b})")
            if on_failure == "raise":
                raise SimulationError(failures[b])
    stats = {"engine": eng.name, "method": method, "representation": rep.name, "wall_time": wall,
             "setup_time": setup, "setup_in": where, "chunks": n_chunks, "designs": B, "rtol": rtol,
             "duration": opts.duration, **info,
             **choice_stats}
    steps = [fixed_grid(o.duration, o.dt)[1] for o, _ in runs if o.method in FIXED_STEP_METHODS]
    if steps:     # the fixed step (the smallest, when method="auto" chose several: see auto_groups)
        stats["dt"] = min(steps)
    col = lambda name: np.array([getattr(s, name) for s in stats_rows])  # noqa: E731
    index = {good[k]: (g, j, k) for g, (_, ks) in enumerate(runs) for j, k in enumerate(ks)}
    result = BatchResult(t=te, states=X, representation=rep.name, robots=robots, rhs_count=col("rhs_count"),
                         steps=col("steps"), rejected_steps=col("rejected_steps"), status=col("status"),
                         t_stop=col("t_stop").astype(float), failures=failures, stats=stats, summary_table=table,
                         _options={"inputs": opts.inputs, "external_force": external_force, "rep": rep,
                                   "rerun": {"engine": eng.name, "runs": [o for o, _ in runs], "index": index,
                                             "X0": X0, "P": P},
                                   "casimir_reference": casimir_reference})
    if so.warn:
        check_batch(result)
    return result


def _chunk_summaries(parts, rep, robots, good, te, opts, keep_states: bool) -> np.ndarray:
    """(len(good), W, K) reductions of the good designs: the engine's own, else from their samples."""
    if all(p.summary is not None for p in parts):
        return np.concatenate([p.summary for p in parts], axis=0)
    # An engine without the loop's reductions (the reference engine, casadi's VM): the definition,
    # from the derived arrays of each design's samples.
    level = "check" if keep_states else "full"
    Xg = np.concatenate([np.asarray(p.X) for p in parts], axis=0)
    out = []
    for k, b in enumerate(good):
        r = robots[b]
        tr = trajectory_from_states(r, te, Xg[k], representation=make_representation(r, rep), inputs=opts.inputs)
        out.append(summarize(r, tr, level).table)
    return np.stack(out)


def _same_target(a, b) -> bool:
    """True if two controller targets are the same input (the same object, or equal when pickled)."""
    if a is b:
        return True
    try:
        return pickle.dumps(a) == pickle.dumps(b)
    except Exception:  # noqa: BLE001 -- a target that does not pickle is compared by identity only
        return False


def _plant_summary(robot) -> str:
    """The elements of ``robot`` in a few words (kind, frame or channels, space), for a message."""
    out = []
    for e in elements_of(robot):
        where = getattr(e, "frame", None)
        if where is None and hasattr(e, "channels"):
            where = f"{e.space} {e.channels}"
        elif where is None and hasattr(e, "joints"):
            where = e.joints
        out.append(f"{e.kind}" + ("" if where is None else f" at {where}"))
    return "[" + ", ".join(out) + "]" if out else "no elements"


def _variant(robot, design, b: int):
    """Design ``b`` as a robot variant of ``robot``'s topology (DesignError naming the design)."""
    try:
        r = apply_design(robot, design)
    except DesignError as exc:
        raise DesignError(f"design {b}: {exc}") from None
    except (HydropinError, ValueError, TypeError) as exc:
        raise DesignError(f"design {b} ({design!r}) is invalid: {exc}") from None
    if r.model is not robot.model:
        check_model(r, f"design {b}")
    if r.model is not robot.model and model_fingerprint(r.model) != model_fingerprint(robot.model):
        raise DesignError(
            f"design {b} ('{r.name}') has another topology than '{robot.name}' (the model differs); "
            "a batch shares one compiled kernel: split it by topology."
        )
    if (r.params.base_joint != robot.params.base_joint).any() or (r.params.rod_joint != robot.params.rod_joint).any():
        raise DesignError(f"design {b}: cylinders attach to other joints than in '{robot.name}'; split the batch.")
    mine_plant, base_plant = plant_key(r), plant_key(robot)
    if mine_plant != base_plant:
        # The kernel is generated from the base's elements (which frames touch which planes, which joints a
        # controller or servo reads, its space): a design with the same parameter count but other elements
        # would run the base's structure with its own numbers.
        raise DesignError(f"design {b}: its elements (environment loads, controller, joint servos) differ in "
                          f"structure from those of '{robot.name}' ({_plant_summary(r)} vs {_plant_summary(robot)});"
                          " a batch shares one compiled kernel: give every design the base's elements (only their "
                          "numbers may vary), or split the batch by structure.")
    if r.controller is not None and not _same_target(r.controller.targets, robot.controller.targets):
        raise DesignError(f"design {b}: its controller follows other targets than '{robot.name}''s; a batch runs "
                          "one target input for every design (only gains and limits may vary): give the designs the "
                          "base's target, or split the batch by target.")
    mine, base = r.circuit, robot.circuit
    if not mine.same_layout(base):
        raise DesignError(f"design {b}: its circuit has other states or another fluid model than '{robot.name}' "
                          f"({mine.key()} vs {base.key()}: spool orders, pump supply, relief, accumulator, air, "
                          "cavitation, β(p) and LuGre friction change the state vector or the equations); a batch "
                          "shares one "
                          "kernel: give the base robot the same spool dynamics and supply, or split the batch.")
    return r
