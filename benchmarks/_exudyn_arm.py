"""The paper arm in Exudyn (``HydraulicActuatorSimple``), for ``bench_peer_exudyn.py``.

The model: an ``ObjectKinematicTree`` (minimal coordinates q, like hydropin) with the masses,
inertias, joint offsets and gravity read from the robot's Pinocchio model, joint damping
D = 363 N·m·s/rad as the tree's D-control term, and one ``HydraulicActuatorSimple`` per cylinder
between the same pin points (``MarkerBodyPosition`` on the ground, ``MarkerKinematicTreeRigid`` on
the links).

Same chamber physics (docs/physics.md §2), checked against Exudyn's source
(CObjectConnectorHydraulicsActuatorSimple.cpp): with ``useChamberVolumeChange=True`` and zero
cylinder / hose compliance, Exudyn's chamber volumes are ``hoseVolume0 + A0·s`` and
``hoseVolume1 + A1·(L − s)``, its pressure rates ``K/V·(∓A·ṡ + Qn·a·ssqrt(Δp))`` with the supply edge
for an opening a ≥ 0 and the tank edge for a < 0. Mapping (exact, no approximation):

* stroke s = l − offsetLength with offsetLength = l_mid − L/2, so s = L/2 + x;
* hoseVolume0/1 = V0+ / V0− (the dead volumes), chamber 0 = cap (A+), chamber 1 = head (A−);
* nominalFlow = k·u_ref, valveOpening0 = u/u_ref, valveOpening1 = −u/u_ref (u_ref = 1 mm), which
  gives hydropin's critical-centre valve Q± = k·u·ssqrt(...) on both edges and both signs of u.

What differs: Exudyn holds the valve opening constant over a step. Its users set it from Python in
a ``preStepUserFunction`` (as Exudyn's own hydraulics examples do; ``HydraulicActuatorSimple`` has no
user function for it), which Exudyn calls with the *end* time of the coming step. The input is
sampled here at the step's midpoint (from the previous call's time), which makes the held opening
second-order accurate, Exudyn's best; hydropin evaluates u(t) at every stage.
"""

from __future__ import annotations

import sys

import numpy as np

# Exudyn's build without range checks, the faster of its two builds (set before the import)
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

U_REF = 1e-3  # spool displacement [m] that maps to Exudyn's valveOpening 1

#: Exudyn's solvers with error control: ``tol`` is their relative and absolute tolerance.
ADAPTIVE = ("DOPRI5", "ODE23", "DVERK6")
#: Exudyn's implicit solvers (Newton on each step).
IMPLICIT = ("GeneralizedAlpha", "TrapezoidalIndex2")


def apply_settings(settings, values: dict) -> None:
    """Set ``{"timeIntegration.newton.useModifiedNewton": False, ...}`` on a SimulationSettings."""
    for path, value in values.items():
        *parents, leaf = path.split(".")
        obj = settings
        for name in parents:
            obj = getattr(obj, name)
        if not hasattr(obj, leaf):
            raise AttributeError(f"Exudyn's SimulationSettings has no {path}")
        setattr(obj, leaf, value)


class ExudynArm:
    """The arm in Exudyn, built and ready to solve (``solve()`` may be called again: same result).

    Parameters
    ----------
    robot : Robot
        paper_2dof (revolute joints about −y, cylinders between world/link points).
    u : float or callable u(t) [m]
        Valve spool input of both cylinders; a callable is applied per step (see the module doc).
    duration : float [s]
        End time.
    solver : str
        An ``exu.DynamicSolverType`` name.
    h : float [s]
        The step of the fixed-step solvers; the largest step of the adaptive ones (Exudyn's maximum
        step is endTime/numberOfSteps).
    tol : float or None
        Relative and absolute tolerance of the adaptive solvers.
    options : dict
        Further SimulationSettings, by dotted path below the settings (``apply_settings``).
    period : float [s]
        Sensor period. Exudyn stores at the first step ending at or after each multiple, so the
        stored times are read back with the states.
    """

    def __init__(self, robot, u, duration: float, *, solver: str = "GeneralizedAlpha", h: float = 1e-3,
                 tol: float | None = None, options: dict | None = None, period: float = 1e-3,
                 sample: float = 0.5):
        model, par, fluid = robot.model, robot.params, robot.fluid
        x0 = robot.rest_state()
        for j in (1, 2):  # the mapping below assumes the paper arm's joints
            axis = np.asarray(model.joints[j].extract().axis)
            assert np.allclose(axis, [0.0, -1.0, 0.0]), axis
            assert np.allclose(model.jointPlacements[j].rotation, np.eye(3))
        self.container = exu.SystemContainer()  # owns the system
        mbs = self.mbs = self.container.AddSystem()
        ground = mbs.AddObject(ObjectGround())
        node_q = mbs.AddNode(NodeGenericODE2(referenceCoordinates=[0.0, 0.0], initialCoordinates=list(x0.q),
                                             initialCoordinates_t=list(x0.v), numberOfODE2Coordinates=2))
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

        a0 = 0.0 if callable(u) else float(u) / U_REF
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
            p_sensors.append(mbs.AddSensor(SensorNode(nodeNumber=node_p, storeInternal=True, writeToFile=False,
                                                      outputVariableType=exu.OutputVariableType.Coordinates)))
        q_sensor = mbs.AddSensor(SensorNode(nodeNumber=node_q, storeInternal=True, writeToFile=False,
                                            outputVariableType=exu.OutputVariableType.Coordinates))
        v_sensor = mbs.AddSensor(SensorNode(nodeNumber=node_q, storeInternal=True, writeToFile=False,
                                            outputVariableType=exu.OutputVariableType.Coordinates_t))
        self.sensors = (q_sensor, v_sensor, p_sensors)
        # [start of the coming step, end time of the previous call]; reset by solve()
        self._times = [0.0, 0.0]
        if callable(u):
            times = self._times

            def pre_step(mbs, t):
                # Exudyn passes the end time t of the coming step; the midpoint of the step makes the
                # held opening a second-order approximation of u over the step. A solver that rejects
                # a step (adaptive, or an implicit one whose Newton failed) calls again with a smaller
                # t from the same start.
                if t > times[1]:  # the previous attempt was accepted: this step starts where it ended
                    times[0] = times[1]
                times[1] = t
                a = u(times[0] + sample * (t - times[0])) / U_REF
                for obj in actuators:
                    mbs.SetObjectParameter(obj, "valveOpening0", a)
                    mbs.SetObjectParameter(obj, "valveOpening1", -a)
                return True

            mbs.SetPreStepUserFunction(pre_step)
        mbs.Assemble()

        settings = self.settings = exu.SimulationSettings()
        ti = settings.timeIntegration
        ti.endTime = duration
        ti.verboseMode = 0
        ti.numberOfSteps = max(1, int(round(duration / h)))
        ti.automaticStepSize = solver in ADAPTIVE
        if solver in ADAPTIVE:
            ti.relativeTolerance = tol
            ti.absoluteTolerance = tol
        # the end-of-step accelerations are a second RHS call per step, not needed for q, v, p
        ti.explicit.computeEndOfStepAccelerations = False
        settings.solution.file.write = False
        settings.solution.sensors.writePeriod = period
        settings.show.computationTime = False
        settings.show.statistics = False
        apply_settings(settings, options or {})
        self.solver_type = getattr(exu.DynamicSolverType, solver)

    def solve(self):
        """Solve from the initial state: (t (N,), q (N, 2), v (N, 2), p_cap (N, m), p_head (N, m)) [SI]."""
        self._times[0] = self._times[1] = 0.0
        mbs = self.mbs
        mbs.SolveDynamic(self.settings, solverType=self.solver_type)
        q_sensor, v_sensor, p_sensors = self.sensors
        q = mbs.GetSensorStoredData(q_sensor)
        v = mbs.GetSensorStoredData(v_sensor)
        p = [mbs.GetSensorStoredData(s) for s in p_sensors]
        return (q[:, 0], q[:, 1:3], v[:, 1:3], np.column_stack([d[:, 1] for d in p]),
                np.column_stack([d[:, 2] for d in p]))


def run(robot, u, duration: float, **kw):
    """Build and solve, as a user's script does: (t, q, v, p_cap, p_head)."""
    return ExudynArm(robot, u, duration, **kw).solve()
