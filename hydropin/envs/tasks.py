"""The three tasks of :mod:`hydropin.envs` (docs/stepping.md §6 lists their spaces and rewards).

- :class:`ReachTask` (``hydropin/PaperArmReach-v0``): paper_2dof reaches a joint target through its valves.
- :class:`DigTask` (``hydropin/ExcavatorDig-v0``): excavator_3dof pushes its bucket teeth into a wall
  with a target normal force, without exceeding a force limit.
- :class:`StandTask` (``hydropin/HyQStand-v0``): the floating-base HyQ on its four feet holds its posture
  after a push (a horizontal base velocity at the start).

Each task is vectorised over its ``n`` rows (environments); nothing loops over rows in Python.
"""

from __future__ import annotations

import numpy as np

from hydropin.envs.core import Task, rows
from hydropin.errors import OptionError

__all__ = ["ReachTask", "DigTask", "StandTask", "PlanarTip", "tip_contact"]


def _positive(value, name: str, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not np.isfinite(value) or value <= 0:
        raise OptionError(f"{what}: `{name}` must be a positive finite number, got {value!r}.")
    return float(value)


def _limited(robot, spool_limit: float):
    """``robot`` with every valve's spool limited to ``spool_limit`` [m] and the valve's √Δp regularised at
    1e4 Pa (a stalled valve otherwise makes the integrator crawl, docs/control.md)."""
    robot = robot.with_fluid(valve_regularization=1e4)
    for i in range(robot.m):
        robot = robot.replace_cylinder(i, spool_limit=spool_limit)
    return robot


def _pressure_box(robot) -> tuple[np.ndarray, np.ndarray]:
    """Chamber pressures' box [Pa]: 1 MPa below zero gauge up to three times the supply pressure (beyond it a
    real circuit's relief valve would have opened)."""
    ps = float(robot.fluid.supply_pressure)
    return np.full(2 * robot.m, -1e6), np.full(2 * robot.m, 3.0 * ps)


def _hydraulic_obs(sim, n: int) -> np.ndarray:
    """[q, v, p_cap, p_head] (n, nq + nv + 2m): the head of the pressure representation's state vectors."""
    r = sim.robot
    return rows(sim.x, n)[:, :r.nq + r.nv + 2 * r.m].copy()


class ReachTask(Task):
    """paper_2dof reaches a joint target q* through its two valves.

    Observation (10,): q (2) [rad], v (2) [rad/s], p_cap (2) [Pa], p_head (2) [Pa], q* (2) [rad].
    Action (2,): valve commands [m] within ±``spool_limit`` (default 10 mm: paper_2dof's valve coefficient is the
    paper's Table I value, whose pistons move < 1 mm per second at 1 mm).
    Reward per step: −(‖q − q*‖ / 0.05 rad)² − 0.01 ‖u / u_max‖².
    Start: the gravity-balanced rest state at the nominal posture; q* uniform within ±``target_range`` [rad]
    of it per joint.
    """

    dt = 1e-3
    episode_seconds = 3.0
    sim_options = {"method": "RK4", "substeps": 1}

    def __init__(self, n: int, *, spool_limit: float = 0.01, target_range: float = 0.1) -> None:
        from hydropin.model.loader import load_robot

        super().__init__(n)
        what = "hydropin/PaperArmReach-v0"
        self.u_max = _positive(spool_limit, "spool_limit", what)
        self.target_range = _positive(target_range, "target_range", what)
        self.robot = _limited(load_robot("paper_2dof"), self.u_max)
        self.x_rest = self.robot.rest_state().vector(self.robot)
        self.chain = PlanarTip(self.robot)
        self.q_rest = self.robot.q_nominal.copy()
        self.target = np.tile(self.q_rest, (self.n, 1))
        lo_p, hi_p = _pressure_box(self.robot)
        span = self.target_range + 1.0
        self.obs_low = np.concatenate([self.q_rest - span, [-5.0, -5.0], lo_p, self.q_rest - self.target_range])
        self.obs_high = np.concatenate([self.q_rest + span, [5.0, 5.0], hi_p, self.q_rest + self.target_range])
        self.obs_names = ["q1 [rad]", "q2 [rad]", "v1 [rad/s]", "v2 [rad/s]", "p_cap1 [Pa]", "p_cap2 [Pa]",
                          "p_head1 [Pa]", "p_head2 [Pa]", "target1 [rad]", "target2 [rad]"]

    def piston_positions(self, sim, obs):
        return self.chain.positions(obs[:, 0:2], self.robot.params)

    def start_states(self, rng, which):
        self.target[which] = self.q_rest + rng.uniform(-self.target_range, self.target_range, (len(which), 2))
        return np.tile(self.x_rest, (len(which), 1))

    def observe(self, sim):
        return np.hstack([_hydraulic_obs(sim, self.n), self.target])

    def reward(self, sim, u, obs):
        e = obs[:, 0:2] - self.target
        return -np.sum(e * e, axis=1) / 0.05 ** 2 - 0.01 * np.sum((u / self.u_max) ** 2, axis=1)

    def task_info(self, sim, obs):
        return {"error": np.linalg.norm(obs[:, 0:2] - self.target, axis=1)}


class PlanarTip:
    """The end effector's world position and velocity for many configurations of a serial chain of revolute
    joints about ±y with unrotated placements (the planar bundled arms): a few array operations per joint,
    where general batched kinematics costs a millisecond per call."""

    def __init__(self, robot) -> None:
        model = robot.model
        self.offsets, self.signs = [], []
        for j in range(1, model.njoints):
            axis = np.asarray(model.joints[j].extract().axis, dtype=float) if hasattr(model.joints[j].extract(),
                                                                                      "axis") else None
            if (model.parents[j] != j - 1 or axis is None or not np.allclose(np.abs(axis), [0.0, 1.0, 0.0])
                    or not np.allclose(model.jointPlacements[j].rotation, np.eye(3))):
                raise OptionError(f"PlanarTip: robot '{robot.name}' is not a planar chain about y.")
            self.offsets.append(np.asarray(model.jointPlacements[j].translation, dtype=float))
            self.signs.append(float(axis[1]))
        frame = model.frames[robot.end_effector_id]
        if frame.parentJoint != model.njoints - 1 or not np.allclose(frame.placement.rotation, np.eye(3)):
            raise OptionError(f"PlanarTip: robot '{robot.name}''s end effector is not on its last link.")
        self.offsets.append(np.asarray(frame.placement.translation, dtype=float))
        self._pins = None

    def positions(self, q: np.ndarray, params) -> np.ndarray:
        """Piston positions from mid-stroke x = l(q) − l_mid (n, m) [m] of the cylinders ``params``."""
        n, nj = q.shape[0], len(self.signs)
        ox, oy, oz = np.zeros((nj + 1, n)), np.zeros((nj + 1, n)), np.zeros((nj + 1, n))   # joint 0: the world
        phi = np.zeros((nj + 1, n))
        for j in range(nj):
            t = self.offsets[j]
            c, s = np.cos(phi[j]), np.sin(phi[j])
            ox[j + 1] = ox[j] + c * t[0] + s * t[2]
            oy[j + 1] = oy[j] + t[1]
            oz[j + 1] = oz[j] - s * t[0] + c * t[2]
            phi[j + 1] = phi[j] + self.signs[j] * q[:, j]
        if self._pins is None or self._pins[0] is not params:
            self._pins = (params, [(np.asarray(j, dtype=int), np.asarray(p, dtype=float)[:, :, None]) for j, p in
                                   ((params.rod_joint, params.rod_point), (params.base_joint, params.base_point))],
                          np.asarray(params.mid_length, dtype=float)[:, None])
        _, pins, mid = self._pins
        ends = []
        for j, p in pins:
            c, s = np.cos(phi[j]), np.sin(phi[j])                      # (m, n)
            ends.append((ox[j] + c * p[:, 0] + s * p[:, 2], oy[j] + p[:, 1], oz[j] - s * p[:, 0] + c * p[:, 2]))
        (xr, yr, zr), (xb, yb, zb) = ends
        return (np.sqrt((xr - xb) ** 2 + (yr - yb) ** 2 + (zr - zb) ** 2) - mid).T

    def tip(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r (n, 3) [m], ṙ (n, 3) [m/s]) for q, v (n, nq)."""
        n = q.shape[0]
        r, rd = np.zeros((n, 3)), np.zeros((n, 3))
        phi, dphi = np.zeros(n), np.zeros(n)
        for j, t in enumerate(self.offsets):
            c, s = np.cos(phi), np.sin(phi)
            # R_y(φ) t, and its rate φ̇ ∂R_y/∂φ t
            dx, dz = c * t[0] + s * t[2], -s * t[0] + c * t[2]
            r[:, 0] += dx
            r[:, 1] += t[1]
            r[:, 2] += dz
            rd[:, 0] += dphi * dz
            rd[:, 2] -= dphi * dx
            if j < len(self.signs):
                phi = phi + self.signs[j] * q[:, j]
                dphi = dphi + self.signs[j] * v[:, j]
        return r, rd


def tip_contact(kinematics, wall, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Penetration δ (n,) [m] (> 0 inside the wall) and normal force F_n (n,) [N] of the bucket teeth against
    ``wall`` (a :class:`hydropin.environment.Contact`), the same law the simulated contact applies
    (docs/control.md §8); ``kinematics`` a :class:`PlanarTip`."""
    r, rd = kinematics.tip(q, v)
    delta = -(r - wall.origin) @ wall.normal
    ddelta = -rd @ wall.normal
    pen = np.maximum(delta, 0.0)
    fn = np.where(delta > 0, np.maximum(wall.stiffness * pen + wall.damping * ddelta
                                        * np.minimum(pen / wall.transition, 1.0), 0.0), 0.0)
    return delta, fn


class DigTask(Task):
    """excavator_3dof pushes its bucket teeth into a wall with a target normal force, under a force limit.

    The wall is the design study's (``hydropin.apps.studies.excavator_dig_robot``): the plane 5 cm in front of
    the nominal teeth, normal −x, a 2 MN/m penalty contact with 2e4 N·s/m damping and friction 0.5.
    Observation (14,): q (3) [rad], v (3) [rad/s], p_cap (3) [Pa], p_head (3) [Pa], the teeth's distance to
    the wall (1) [m] (negative inside), the wall's normal force F_n (1) [N].
    Action (3,): valve commands [m] within ±``spool_limit`` (default 1 mm, the valves' rated opening).
    Reward per step: −|F_n − F*| / F* − (distance to the wall, when outside) / 0.05 m.
    Terminated: F_n > ``force_limit`` (``info["task_limit"]``), or a piston on an end stop / out of its stroke,
    or a failed step.
    Start: the rest state at the nominal posture (5 cm from the wall).
    """

    dt = 1e-3
    episode_seconds = 3.0
    sim_options = {"method": "RK4", "substeps": 4}
    WALL_GAP = 0.05

    def __init__(self, n: int, *, target_force: float = 4e3, force_limit: float = 1e4,
                 spool_limit: float = 1e-3) -> None:
        import pinocchio as pin  # Pinocchio is a core dependency: the wall is placed by forward kinematics

        from hydropin.model.loader import load_robot
        from hydropin.physics.plant.environment import wall

        super().__init__(n)
        what = "hydropin/ExcavatorDig-v0"
        self.target_force = _positive(target_force, "target_force", what)
        self.force_limit = _positive(force_limit, "force_limit", what)
        if self.force_limit <= self.target_force:
            raise OptionError(f"{what}: `force_limit` {force_limit} N must be above `target_force` {target_force} N.")
        self.u_max = _positive(spool_limit, "spool_limit", what)
        base = load_robot("excavator_3dof")
        data = base.model.createData()
        pin.framesForwardKinematics(base.model, data, base.q_nominal)
        tip = data.oMf[base.end_effector_id].translation.copy()
        self.wall = wall(base.end_effector, normal=(-1.0, 0.0, 0.0), origin=tip + [self.WALL_GAP, 0.0, 0.0],
                         stiffness=2e6, damping=2e4, friction=0.5)
        self.robot = _limited(base, self.u_max).with_environment([self.wall])
        self.kinematics = PlanarTip(self.robot)
        self.x_rest = self.robot.rest_state().vector(self.robot)
        lo_p, hi_p = _pressure_box(self.robot)
        q0 = self.robot.q_nominal
        self.obs_low = np.concatenate([q0 - 1.0, np.full(3, -20.0), lo_p, [-0.2, 0.0]])
        self.obs_high = np.concatenate([q0 + 1.0, np.full(3, 20.0), hi_p, [1.0, 1e6]])
        self.obs_names = ([f"q_{j} [rad]" for j in ("boom", "stick", "bucket")]
                          + [f"v_{j} [rad/s]" for j in ("boom", "stick", "bucket")]
                          + [f"p_cap_{c} [Pa]" for c in ("boom", "stick", "bucket")]
                          + [f"p_head_{c} [Pa]" for c in ("boom", "stick", "bucket")]
                          + ["wall distance [m]", "wall normal force [N]"])

    def start_states(self, rng, which):
        return np.tile(self.x_rest, (len(which), 1))

    def piston_positions(self, sim, obs):
        return self.kinematics.positions(obs[:, 0:3], self.robot.params)

    def wall_contact(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Penetration δ (N,) [m] and wall normal force F_n (N,) [N] at configurations q, v (N, 3)."""
        return tip_contact(self.kinematics, self.wall, np.atleast_2d(q), np.atleast_2d(v))

    def observe(self, sim):
        head = _hydraulic_obs(sim, self.n)
        delta, fn = tip_contact(self.kinematics, self.wall, head[:, 0:3], head[:, 3:6])
        return np.hstack([head, -delta[:, None], fn[:, None]])

    def reward(self, sim, u, obs):
        gap, fn = obs[:, -2], obs[:, -1]
        return -np.abs(fn - self.target_force) / self.target_force - np.maximum(gap, 0.0) / self.WALL_GAP

    def violated(self, sim, obs):
        return obs[:, -1] > self.force_limit

    def task_info(self, sim, obs):
        return {"normal_force": obs[:, -1].copy()}


class StandTask(Task):
    """The floating-base HyQ on its four feet holds its posture after a push.

    The stance is ``hydropin.apps.quadruped.hyq()``'s: ground contacts at the four feet (2e5 N/m), the
    electric hip-abduction joints held by a PD servo, the start in exact static equilibrium
    (``hp.environment.standing_state``). The push: the base starts with a horizontal velocity of
    ``push`` [m/s] (uniform in [0.5, 1] × push, random direction) per episode.
    Observation (53,): q (19: base x, y, z [m], quaternion x, y, z, w, 12 joints [rad]), v (18: base linear
    and angular velocity in the base frame [m/s, rad/s], 12 joints [rad/s]), p_cap (8), p_head (8) [Pa].
    Action (8,): the hip and knee flexion valves [m] within ±``spool_limit`` (default 1 mm).
    Reward per step: −(‖q_j − q_j*‖ / 0.05 rad)² − ((z − z*) / 0.02 m)² − (tilt / 0.05 rad)² − 0.01 ‖u / u_max‖²,
    q_j the 12 joints, tilt = 2 asin(√(qx² + qy²)) the base's roll-pitch angle, * the stance.
    Terminated: the base 0.15 m below the stance or tilted over 0.5 rad (``info["task_limit"]``), or a
    piston on an end stop / out of its stroke, or a failed step.
    """

    dt = 1e-3
    episode_seconds = 2.0
    sim_options = {"method": "ROS23", "rtol": 1e-4}

    def __init__(self, n: int, *, push: float = 0.4, spool_limit: float = 1e-3) -> None:
        from hydropin.model.loader import load_robot
        from hydropin.physics.plant.stance import ground_stance
        from hydropin.robots import HYQ_FEET

        super().__init__(n)
        what = "hydropin/HyQStand-v0"
        self.push = _positive(push, "push", what)
        self.u_max = _positive(spool_limit, "spool_limit", what)
        # hydropin.apps.quadruped.hyq()'s stance: the feet on 2e5 N/m ground contacts, the hip-abduction joints on a
        # PD servo with the standing state's residual as feed-forward
        stance = ground_stance(load_robot("hyq_floating"), HYQ_FEET)
        self.robot, state = stance.robot, stance.state
        self.robot = _limited(self.robot, self.u_max)
        self.x_rest = self.robot.state(state.q, state.v, state.p_cap, state.p_head).vector(self.robot)
        r = self.robot
        self.q_stance = state.q.copy()
        lo_p, hi_p = _pressure_box(r)
        lo_q = np.concatenate([self.q_stance[:3] + [-1.0, -1.0, -0.3], -np.ones(4),
                               np.maximum(r.model.lowerPositionLimit[7:], -np.pi) - 0.2])
        hi_q = np.concatenate([self.q_stance[:3] + [1.0, 1.0, 0.3], np.ones(4),
                               np.minimum(r.model.upperPositionLimit[7:], np.pi) + 0.2])
        self.obs_low = np.concatenate([lo_q, np.full(r.nv, -20.0), lo_p])
        self.obs_high = np.concatenate([hi_q, np.full(r.nv, 20.0), hi_p])
        model = r.model
        joints = [model.names[j] for j in range(2, model.njoints)]
        self.obs_names = (["base x [m]", "base y [m]", "base z [m]", "quat x", "quat y", "quat z", "quat w"]
                          + [f"{j} [rad]" for j in joints]
                          + ["base vx [m/s]", "base vy [m/s]", "base vz [m/s]", "base wx [rad/s]", "base wy [rad/s]",
                             "base wz [rad/s]"] + [f"{j} rate [rad/s]" for j in joints]
                          + [f"p_cap_{c.name} [Pa]" for c in r.cylinders]
                          + [f"p_head_{c.name} [Pa]" for c in r.cylinders])

    def start_states(self, rng, which):
        x = np.tile(self.x_rest, (len(which), 1))
        speed = self.push * rng.uniform(0.5, 1.0, len(which))
        angle = rng.uniform(0.0, 2.0 * np.pi, len(which))
        nq = self.robot.nq
        x[:, nq] = speed * np.cos(angle)         # the base's linear velocity, base frame (level at the start)
        x[:, nq + 1] = speed * np.sin(angle)
        return x

    def observe(self, sim):
        return _hydraulic_obs(sim, self.n)

    def _tilt(self, obs):
        return 2.0 * np.arcsin(np.minimum(np.hypot(obs[:, 3], obs[:, 4]), 1.0))

    def reward(self, sim, u, obs):
        ej = obs[:, 7:19] - self.q_stance[7:19]
        ez = obs[:, 2] - self.q_stance[2]
        return (-np.sum(ej * ej, axis=1) / 0.05 ** 2 - (ez / 0.02) ** 2 - (self._tilt(obs) / 0.05) ** 2
                - 0.01 * np.sum((u / self.u_max) ** 2, axis=1))

    def violated(self, sim, obs):
        return (obs[:, 2] < self.q_stance[2] - 0.15) | (self._tilt(obs) > 0.5)

    def task_info(self, sim, obs):
        return {"base_height": obs[:, 2].copy(), "tilt": self._tilt(obs)}
