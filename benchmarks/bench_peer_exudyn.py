"""Peer benchmark: the paper arm in Exudyn (HydraulicActuatorSimple) against hydropin, same run.

paper_2dof, 1 s, from ``robot.rest_state()``, outputs every 1 ms. The Exudyn model is the same arm:
an ``ObjectKinematicTree`` (minimal coordinates q, like hydropin) with the masses, inertias,
joint offsets and gravity read from the robot's Pinocchio model, joint damping D = 363 N·m·s/rad
as the tree's D-control term, and one ``HydraulicActuatorSimple`` per cylinder between the same
pin points (``MarkerBodyPosition`` on the ground, ``MarkerKinematicTreeRigid`` on the links).

Same chamber physics (docs/physics.md §2), checked against Exudyn's source
(CObjectConnectorHydraulicsActuatorSimple.cpp): with ``useChamberVolumeChange=True`` and zero
cylinder / hose compliance, Exudyn's chamber volumes are ``hoseVolume + A·stroke``, its pressure
rates ``K/V·(±A·ṡ + Qn·a·ssqrt(Δp))`` with the supply edge for an opening a ≥ 0 and the tank edge
for a < 0. Mapping (exact, no approximation):

* stroke s = l − offsetLength with offsetLength = l_mid − L/2, so s = L/2 + x;
* hoseVolume0/1 = V0+ / V0− (the dead volumes), chamber 0 = cap (A+), chamber 1 = head (A−);
* nominalFlow = k·u_ref, valveOpening0 = u/u_ref, valveOpening1 = −u/u_ref (u_ref = 1 mm), which
  gives hydropin's critical-centre valve Q± = k·u·ssqrt(...) on both edges and both signs of u.

What differs: Exudyn holds the valve opening constant over a step; it is set from Python in a
``preStepUserFunction`` (the only way to drive it in Exudyn 1.13), which Exudyn calls with the
*end* time of the coming step. The input is sampled at the step's midpoint (from the previous call's
time), which makes the held input second-order accurate; hydropin evaluates u(t) at every stage.
With a constant input the two models agree to round-off; the script asserts that before timing.

Equal accuracy: for each input and code, the cheapest setting of a sweep with
err_q = max_t |q − q_tight| ≤ 1e-6 rad is timed, q_tight being the code's own tight run (hydropin:
compiled RK45 rtol 1e-12; Exudyn: RK44 at h = 1e-5 s); the error against the other code's tight
run is printed as a cross-check. Wall times are whole calls: ``hp.simulate(...)`` returning a
Trajectory, and Exudyn's ``SolveDynamic`` + reading the sensors (per-step Python input included).
Building the Exudyn model (Python, once per design) is reported separately, and so is the same
solve with the valve fixed (no Python per step). Exudyn runs its build without range checks
(``sys.exudynFast = True``), the faster of its two builds.

Usage::

    python benchmarks/bench_peer_exudyn.py [--trials 5] [--hydropin-trials 21]

Needs ``pip install "hydropin[peer]"`` (exudyn >= 1.13).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from _common import fmt, machine

import hydropin as hp

# Exudyn's build without range checks, its fastest (2.4x faster than the default build here)
sys.exudynFast = True
try:
    import exudyn as exu
    from exudyn.itemInterface import (
        HydraulicActuatorSimple,
        MarkerBodyPosition,
        MarkerKinematicTreeRigid,
        NodeGenericODE1,
        NodeGenericODE2,
        ObjectGround,
        ObjectKinematicTree,
        SensorNode,
    )
except ImportError:
    raise SystemExit('bench_peer_exudyn.py needs exudyn >= 1.13: pip install "hydropin[peer]" '
                     '(or pip install exudyn)') from None

T = 1.0
PERIOD = 1e-3  # output period [s]; errors are taken at the times each run stored (Exudyn: its step ends)
TE = np.linspace(0.0, T, 1001)
TARGET = 1e-6  # err_q [rad], the accuracy target
U_REF = 1e-3  # spool displacement [m] that maps to Exudyn's valveOpening 1
U_CONST = 5e-4  # validation input [m]
AGREE = 1e-8  # asserted max |q_exudyn − q_hydropin| [rad] at constant input, tight settings
EXU_TIGHT_DT = 1e-5  # Exudyn's own tight run: RK44 at this step [s]


def build_exudyn(robot, u=None, *, solver="RK44", dt=1e-4, tol=1e-8, period=None):
    """The arm in Exudyn, ready to solve.

    Parameters
    ----------
    robot : Robot
        paper_2dof (revolute joints about −y, cylinders between world/link points).
    u : float or callable u(t) [m] or None
        Valve spool input of both cylinders; a callable is applied per step.
    solver : str
        An ``exu.DynamicSolverType`` name: ``"RK44"`` (fixed step ``dt``) or ``"DOPRI5"``
        (adaptive, tolerance ``tol``, steps at most ``PERIOD``).
    period : float [s] or None
        Sensor period (default ``PERIOD``). Exudyn stores at the first step ending at or after each
        multiple, so the stored times are read back with the states.

    Returns
    -------
    (container, mbs, settings, solver_type, sensors)
        ``sensors`` = (q sensor, [pressure sensor per cylinder]).
    """
    model, par, fluid = robot.model, robot.params, robot.fluid
    x0 = robot.rest_state()
    for j in (1, 2):  # the mapping below assumes the paper arm's joints
        axis = np.asarray(model.joints[j].extract().axis)
        assert np.allclose(axis, [0.0, -1.0, 0.0]), axis
        assert np.allclose(model.jointPlacements[j].rotation, np.eye(3))
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    ground = mbs.AddObject(ObjectGround())
    node_q = mbs.AddNode(NodeGenericODE2(referenceCoordinates=[0.0, 0.0], initialCoordinates=list(x0.q),
                                         initialCoordinates_t=[0.0, 0.0], numberOfODE2Coordinates=2))
    # RevoluteY turns about +y; a half turn about x in front of joint 1 makes its (and, inherited,
    # joint 2's) axis the world's −y, so Exudyn's q is hydropin's q. Link data lie on the x axis
    # and the inertias are symmetric in y, z, so the half turn changes nothing else.
    flip = np.diag([1.0, -1.0, -1.0])
    tree = mbs.AddObject(ObjectKinematicTree(
        nodeNumber=node_q, gravity=list(model.gravity.linear), jointTypes=[exu.JointType.RevoluteY] * 2,
        linkParents=[-1, 0], jointTransformations=exu.Matrix3DList([flip, np.eye(3)]),
        jointOffsets=exu.Vector3DList([list(model.jointPlacements[j].translation) for j in (1, 2)]),
        linkInertiasCOM=exu.Matrix3DList([np.array(model.inertias[j].inertia) for j in (1, 2)]),
        linkCOMs=exu.Vector3DList([list(model.inertias[j].lever) for j in (1, 2)]),
        linkMasses=[model.inertias[j].mass for j in (1, 2)],
        # joint damping as the tree's D control: τ = D·(0 − v)
        jointPositionOffsetVector=[0.0, 0.0], jointVelocityOffsetVector=[0.0, 0.0],
        jointPControlVector=[0.0, 0.0], jointDControlVector=list(robot.joint_damping)))

    def marker(joint, point):
        if joint == 0:  # the pedestal frame is the world frame (physics.md §10)
            return mbs.AddMarker(MarkerBodyPosition(bodyNumber=ground, localPosition=list(point)))
        return mbs.AddMarker(MarkerKinematicTreeRigid(objectNumber=tree, linkNumber=joint - 1,
                                                      localPosition=list(point)))

    a0 = 0.0 if (u is None or callable(u)) else float(u) / U_REF
    actuators, p_sensors = [], []
    for i in range(robot.m):
        node_p = mbs.AddNode(NodeGenericODE1(referenceCoordinates=[0.0, 0.0], numberOfODE1Coordinates=2,
                                             initialCoordinates=[x0.p_cap[i], x0.p_head[i]]))
        stroke = float(par.stroke[i])
        actuators.append(mbs.AddObject(HydraulicActuatorSimple(
            markerNumbers=[marker(int(par.base_joint[i]), par.base_point[i]),
                           marker(int(par.rod_joint[i]), par.rod_point[i])],
            nodeNumbers=[node_p], offsetLength=float(par.mid_length[i]) - stroke / 2, strokeLength=stroke,
            chamberCrossSection0=float(par.cap_area[i]), chamberCrossSection1=float(par.head_area[i]),
            hoseVolume0=float(par.cap_dead_volume[i]), hoseVolume1=float(par.head_dead_volume[i]),
            valveOpening0=a0, valveOpening1=-a0, actuatorDamping=float(par.viscous_friction[i]),
            oilBulkModulus=fluid.bulk_modulus, cylinderBulkModulus=0.0, hoseBulkModulus=0.0,
            nominalFlow=float(par.flow_coefficient[i]) * U_REF, systemPressure=fluid.supply_pressure,
            tankPressure=fluid.tank_pressure, useChamberVolumeChange=True)))
        p_sensors.append(mbs.AddSensor(SensorNode(nodeNumber=node_p, storeInternal=True,
                                                  outputVariableType=exu.OutputVariableType.Coordinates)))
    q_sensor = mbs.AddSensor(SensorNode(nodeNumber=node_q, storeInternal=True,
                                        outputVariableType=exu.OutputVariableType.Coordinates))
    if callable(u):
        times = [0.0, 0.0]  # [start of the coming step, end time of the previous call]

        def pre_step(mbs, t):
            # Exudyn passes the end time t of the coming step; the midpoint of the step makes the
            # held opening a second-order approximation of u over the step. An adaptive solver
            # that rejects a step calls again with a smaller t from the same start.
            if t > times[1]:  # the previous attempt was accepted: this step starts where it ended
                times[0] = times[1]
            times[1] = t
            a = u(0.5 * (times[0] + t)) / U_REF
            for obj in actuators:
                mbs.SetObjectParameter(obj, "valveOpening0", a)
                mbs.SetObjectParameter(obj, "valveOpening1", -a)
            return True

        mbs.SetPreStepUserFunction(pre_step)
    mbs.Assemble()

    settings = exu.SimulationSettings()
    ti = settings.timeIntegration
    ti.endTime = T
    ti.verboseMode = 0
    if solver == "DOPRI5":
        ti.numberOfSteps = int(round(T / PERIOD))  # Exudyn's maximum step is endTime/numberOfSteps
        ti.automaticStepSize = True
        ti.relativeTolerance = tol
        ti.absoluteTolerance = tol
    else:
        ti.numberOfSteps = int(round(T / dt))
        ti.automaticStepSize = False
    ti.explicit.computeEndOfStepAccelerations = False  # not needed for q, p
    settings.solution.file.write = False
    settings.solution.sensors.writePeriod = PERIOD if period is None else period
    settings.show.computationTime = False
    settings.show.statistics = False
    # the container is returned too: it owns the system
    return SC, mbs, settings, getattr(exu.DynamicSolverType, solver), (q_sensor, p_sensors)


def solve_exudyn(model):
    """Solve a built model: (t, q (N, 2), p_cap (N, 2), p_head (N, 2))."""
    _, mbs, settings, solver_type, (q_sensor, p_sensors) = model
    mbs.SolveDynamic(settings, solverType=solver_type)
    data = mbs.GetSensorStoredData(q_sensor)
    p = [mbs.GetSensorStoredData(s) for s in p_sensors]
    return data[:, 0], data[:, 1:3], np.column_stack([d[:, 1] for d in p]), np.column_stack([d[:, 2] for d in p])


def run_exudyn(robot, u, **kw):
    """(t, q, p_cap, p_head, build seconds, solve seconds) of one Exudyn run."""
    start = time.perf_counter()
    model = build_exudyn(robot, u, **kw)
    built = time.perf_counter()
    out = solve_exudyn(model)
    return (*out, built - start, time.perf_counter() - built)


def run_hydropin(robot, inputs, method, **kw):
    """(Trajectory, whole-call seconds) of one hydropin run at the output times TE."""
    start = time.perf_counter()
    tr = hp.simulate(robot, robot.rest_state(), T, inputs, engine="compiled", method=method, t_eval=TE, **kw)
    return tr, time.perf_counter() - start


def err_q(q, ref) -> float:
    return float(np.max(np.abs(q - ref)))


def validate(robot) -> None:
    """Constant input on both cylinders: both models must agree before anything is timed."""
    t, q, pc, ph, _, _ = run_exudyn(robot, U_CONST, solver="RK44", dt=EXU_TIGHT_DT)
    tr = hp.simulate(robot, robot.rest_state(), T, U_CONST, engine="compiled", method="RK45", rtol=1e-12, t_eval=t)
    ps = robot.fluid.supply_pressure
    dq = err_q(q, tr.q)
    dp = max(float(np.max(np.abs(pc - tr.p_cap))), float(np.max(np.abs(ph - tr.p_head)))) / ps
    motion = float(np.max(np.abs(tr.q - tr.q[0])))
    print(f"validation, u = {U_CONST:g} m constant on both cylinders, 1 s (arm moves {fmt(motion)} rad): "
          f"hydropin RK45 rtol 1e-12 vs Exudyn RK44 h {EXU_TIGHT_DT:g} s: "
          f"max|dq| {fmt(dq)} rad, max|dp|/ps {fmt(dp)}")
    if not dq <= AGREE:
        print(f"FAILED: the models disagree (max|dq| {fmt(dq)} > {AGREE:g} rad)", file=sys.stderr)
        raise SystemExit(1)


def sweep(label, values, run, refs):
    """First (cheapest-first) setting with err_q <= TARGET against the own tight run.

    ``run(value)`` returns (t, q); ``refs`` = (own tight, other code's tight), splines q(t).
    Returns (value, err_own, err_other) or None.
    """
    for val in values:
        try:
            t, q = run(val)
        except Exception as exc:  # an unstable step size ends a run with an error in either code
            print(f"  sweep {label} {val:g}: failed ({type(exc).__name__}: {str(exc)[:80]})", flush=True)
            continue
        e_own, e_other = err_q(q, refs[0](t)), err_q(q, refs[1](t))
        print(f"  sweep {label} {val:g}: err_q {fmt(e_own)} rad (vs other tight {fmt(e_other)})", flush=True)
        if e_own <= TARGET:
            return val, e_own, e_other
    return None


def tight_splines(robot, inputs, u):
    """Cubic splines q(t) of the two tight runs, hydropin's and Exudyn's, stored every 10 µs.

    Exudyn's adaptive runs store at their own step ends, not on the 1 ms grid; a spline through
    10 µs samples evaluates the references there (interpolation error ~1e-13 rad, far below the
    1e-6 target; on the 1 ms grid it returns the samples themselves).
    """
    from scipy.interpolate import CubicSpline

    tf = np.linspace(0.0, T, int(round(T / EXU_TIGHT_DT)) + 1)
    tr = hp.simulate(robot, robot.rest_state(), T, inputs, engine="compiled", method="RK45", rtol=1e-12, t_eval=tf)
    t, q, *_ = run_exudyn(robot, u, solver="RK44", dt=EXU_TIGHT_DT, period=EXU_TIGHT_DT)
    keep = np.concatenate([[True], np.diff(t) > 0])  # Exudyn may store the last step twice
    return CubicSpline(tf, tr.q), CubicSpline(t[keep], q[keep])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5, help="timed Exudyn runs per setting")
    ap.add_argument("--hydropin-trials", type=int, default=21)
    args = ap.parse_args()
    robot = hp.load_robot("paper_2dof")
    print(f"Machine: {machine()}, exudyn {exu.__version__}")
    validate(robot)

    rows = []
    for freq in (300.0, 1.0):
        inputs = hp.inputs.sine(1e-3, freq)

        def u(t, freq=freq):
            return 1e-3 * np.sin(2.0 * np.pi * freq * t)

        hp_ref, exu_ref = tight_splines(robot, inputs, u)
        tf = np.linspace(0.0, T, int(round(T / EXU_TIGHT_DT)) + 1)
        print(f"\n{freq:g} Hz: tight runs, Exudyn RK44 h {EXU_TIGHT_DT:g} s vs hydropin RK45 rtol 1e-12: "
              f"max|dq| {fmt(err_q(exu_ref(tf), hp_ref(tf)))} rad (every 10 µs)")
        hp_refs, exu_refs = (hp_ref, exu_ref), (exu_ref, hp_ref)

        def hp_run(method, key, inputs=inputs):
            return lambda v: run_hydropin(robot, inputs, method, **{key: v})

        def exu_run(solver, key, u=u):
            return lambda v: run_exudyn(robot, u, solver=solver, **{key: v})

        contenders = [
            ("hydropin", "compiled RK45", "rtol", [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8], hp_refs,
             hp_run("RK45", "rtol")),
            ("hydropin", "compiled ROS23", "rtol", [1e-3, 1e-4, 1e-5, 1e-6, 1e-7], hp_refs, hp_run("ROS23", "rtol")),
            ("hydropin", "compiled RK4", "dt", [1e-3, 5e-4, 2.5e-4, 2e-4, 1e-4, 5e-5], hp_refs, hp_run("RK4", "dt")),
            ("hydropin", "compiled auto", "accuracy", [1e-5, 3e-6, 1e-6], hp_refs, hp_run("auto", "accuracy")),
            ("Exudyn", "RK44", "dt", [1e-3, 5e-4, 2.5e-4, 2e-4, 1e-4, 5e-5, 2.5e-5], exu_refs, exu_run("RK44", "dt")),
            ("Exudyn", "DOPRI5", "tol", [1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10], exu_refs,
             exu_run("DOPRI5", "tol")),
        ]
        for code, method, key, values, refs, run in contenders:
            def t_q(v, run=run, code=code):
                out = run(v)
                return (TE, out[0].q) if code == "hydropin" else (out[0], out[1])

            found = sweep(f"{freq:g} Hz {code} {method} {key}", values, t_q, refs)
            if found is None:
                rows.append((freq, code, method, "none reached", np.nan, np.nan, np.nan, np.nan, np.nan))
                continue
            val, e_own, e_other = found
            walls, builds, fixed = [], [], []
            for _ in range(args.trials if code == "Exudyn" else args.hydropin_trials):
                out = run(val)
                walls.append(out[-1])
                if code == "Exudyn":
                    builds.append(out[-2])
                if method == "RK44":  # fixed steps: the same solve with the valve fixed, no Python per step
                    fixed.append(run_exudyn(robot, 1e-3, solver=method, **{key: val})[-1])
            med = [float(np.median(x)) if x else np.nan for x in (walls, builds, fixed)]
            rows.append((freq, code, method, f"{key} {val:g}", e_own, e_other, *med))
    print(f"\n### Equal accuracy (err_q <= {TARGET:g} rad), paper_2dof, 1 s, u = 0.001 sin(2π f t) m on both "
          "cylinders\n")
    print("| input | code | method | setting | err_q own tight [rad] | err_q other tight [rad] | wall [ms] | "
          "ratio | Exudyn build [ms] | Exudyn solve, valve fixed [ms] |")
    print("|---|---|---|---|---:|---:|---:|---:|---:|---:|")
    for freq in (300.0, 1.0):
        best = min(r[6] for r in rows if r[0] == freq and r[1] == "hydropin" and np.isfinite(r[6]))
        for f, code, method, setting, e_own, e_other, wall, build, fixed in rows:
            if f != freq:
                continue
            ratio = f"{wall / best:.3g}x" if np.isfinite(wall) else "-"
            wall_s = f"{wall * 1e3:.3g}" if np.isfinite(wall) else "-"
            build_s = f"{build * 1e3:.3g}" if np.isfinite(build) else ""
            fixed_s = f"{fixed * 1e3:.3g}" if np.isfinite(fixed) else ""
            print(f"| {freq:g} Hz | {code} | {method} | {setting} | {fmt(e_own)} | {fmt(e_other)} | {wall_s} | "
                  f"{ratio} | {build_s} | {fixed_s} |")
    print(f"\nwall = median whole call (hydropin: hp.simulate returning a Trajectory whose derived arrays are "
          f"computed on first access, not read here; q is, {args.hydropin_trials} "
          f"trials; Exudyn: SolveDynamic with the per-step Python valve input + reading the sensors, "
          f"{args.trials} trials); ratio = wall / fastest hydropin row of the same input; Exudyn build "
          "(model assembly in Python) is not in wall; 'valve fixed' = the same fixed-step Exudyn solve with a "
          "constant opening and no preStepUserFunction (the solver alone; not given for DOPRI5, whose steps "
          "would differ).")


if __name__ == "__main__":
    main()
