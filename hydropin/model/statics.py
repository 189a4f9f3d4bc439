"""States and statics of a robot, as free functions: checked states and gravity-balanced rest states.

:func:`state` checks a physical state against a design; :func:`rest_state` balances gravity (and an
end-effector force) at a posture (physics.md §8). :func:`rest_states` is the one implementation of the
balance and its checks, for a population of designs at their nominal postures (``B = 1`` serves
:func:`rest_state`): the least-squares balance per design, the pressures and their checks as arrays.
``Robot.state`` and ``Robot.rest_state`` are these functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import pinocchio as pin

from hydropin.cache import ROBOT_CACHE, memo, model_memo
from hydropin.errors import StateError
from hydropin.errors import warn as _warn
from hydropin.model.validation import check_pressures, pressures_accepted
from hydropin.physics.configuration import check_configuration, held_velocity_rows, is_floating_base
from hydropin.physics.kinematics import (
    checked_vector,
    cylinder_kinematics,
    euclidean_norm,
    nominal_gravity,
    nominal_kinematics,
    point_jacobian_frame,
    scratch_data,
)
from hydropin.physics.plant.elements import n_element_states
from hydropin.physics.representations import get_representation
from hydropin.physics.xp import NUMPY

__all__ = ["State", "state", "rest_state", "rest_states", "rest_pressures", "kept_rest_state",
           "RESIDUAL_TOLERANCE"]

#: Relative size (to max(1, |load|)) of a joint load [N·m or N] below which a rest state counts as balanced.
RESIDUAL_TOLERANCE = 1e-9


@dataclass(frozen=True)
class State:
    """A physical state, independent of representation.

    Attributes
    ----------
    q : (nq,) array [rad or m]
    v : (nv,) array [rad/s or m/s]
    p_cap, p_head : (m,) arrays [Pa]
    """

    q: np.ndarray
    v: np.ndarray
    p_cap: np.ndarray
    p_head: np.ndarray
    spool: np.ndarray | None = None       # (m,) spool positions [m]; None: centred (0)
    spool_rate: np.ndarray | None = None  # (m,) spool velocities [m/s]; None: 0
    p_supply: float | None = None         # supply pressure [Pa] (pump supply); None: the nominal supply_pressure
    #: (nv,) joint load [N·m or N] the cylinders do not carry at rest (:func:`rest_state`): gravity (and the
    #: external force) minus the cylinders' least-squares balance, nonzero on joints the cylinders cannot hold
    #: (a joint servo with this feed-forward holds them); None: not a balanced rest state.
    residual: np.ndarray | None = None

    def vector(self, robot, representation: str = "pressure") -> np.ndarray:
        """State vector ``[q, v, h1, h2, circuit states, element states]`` of the given representation, shape
        ``(robot.nx,)``; the element states (controller integrators, a held command) start at 0."""
        rep = get_representation(representation, robot) if isinstance(representation, str) else representation
        h1, h2 = rep.state_from_pressures(robot, self.q, self.p_cap, self.p_head)
        return np.concatenate([self.q, self.v, h1, h2, self.circuit_vector(robot, rep),
                               np.zeros(n_element_states(robot))])

    def circuit_vector(self, robot, rep) -> np.ndarray:
        """The circuit's extra states (:mod:`hydropin.model.circuit`) of this state in representation ``rep``."""
        c = robot.circuit
        spool = np.zeros(robot.m) if self.spool is None else np.asarray(self.spool, float)
        rate = np.zeros(robot.m) if self.spool_rate is None else np.asarray(self.spool_rate, float)
        parts = [spool[list(c.spool_cylinders)], rate[list(c.second_order_cylinders)]]
        if c.pump:
            ps = robot.fluid.supply_pressure if self.p_supply is None else float(self.p_supply)
            parts.append([float(rep.supply_from_pressure(NUMPY, ps))])
        # Relaxed bristles (LuGre, docs/friction.md): the rest pressures balance the load without friction.
        parts.append(np.zeros(c.n_bristle))
        return np.concatenate(parts) if parts else np.zeros(0)

    def copy(self) -> "State":
        """A State with copies of the arrays (a kept state handed out is changed by nobody else)."""
        return State(self.q.copy(), self.v.copy(), self.p_cap.copy(), self.p_head.copy(),
                     None if self.spool is None else self.spool.copy(),
                     None if self.spool_rate is None else self.spool_rate.copy(), self.p_supply,
                     None if self.residual is None else self.residual.copy())


# ----------------------------------------------------------------------------- checked states
def state(robot, q: Any = None, v: Any = None, p_cap: Any = None, p_head: Any = None, *, spool: Any = None,
          spool_rate: Any = None, p_supply: Any = None) -> State:
    """A checked physical state of ``robot``; defaults: q_nominal, v = 0, rest pressures (least-squares
    balance), centred spools at rest, the nominal supply pressure.

    ``q`` has shape ``(nq,)`` and ``v`` ``(nv,)``: with continuous joints ``(cos θ, sin θ)``, with a
    floating base position + quaternion (x, y, z, w) then the joints, and ``v`` the base's linear
    and angular velocity in its own frame then the joint rates. Unit blocks are checked, not
    normalised silently: a pair or quaternion off norm 1 by more than
    :data:`hydropin.physics.configuration.UNIT_TOLERANCE` is refused (normalise it with
    :func:`hydropin.physics.configuration.normalize_configuration`).

    Raises
    ------
    StateError
        Wrong shapes, non-finite values, a unit block of q not of norm 1 (naming the joint), or a
        piston outside its stroke at q.
    """
    q = robot.q_nominal.copy() if q is None else checked_vector(q, robot.nq, "q", StateError)
    v = np.zeros(robot.nv) if v is None else checked_vector(v, robot.nv, "v", StateError)
    check_configuration(robot.model, q, where=f"robot '{robot.name}'")   # unit (cos, sin) pairs, quaternions
    # at q_nominal the design's kept kinematics (the same numbers)
    kin = nominal_kinematics(robot) if q.tobytes() == robot.q_nominal.tobytes() else \
        cylinder_kinematics(robot, q, check=False)
    error = _stroke_error(robot, q, kin.x)
    if error is not None:
        raise error
    if p_cap is None or p_head is None:
        # Least squares: a robot with joints no cylinder drives still gets a state (as the CLI does).
        rest = rest_state(robot, q, strict=False)
        p_cap = rest.p_cap if p_cap is None else p_cap
        p_head = rest.p_head if p_head is None else p_head
    p_cap = checked_vector(p_cap, robot.m, "p_cap", StateError)
    p_head = checked_vector(p_head, robot.m, "p_head", StateError)
    check_pressures(robot, p_cap, p_head)
    spool = None if spool is None else checked_vector(spool, robot.m, "spool", StateError)
    spool_rate = None if spool_rate is None else checked_vector(spool_rate, robot.m, "spool_rate", StateError)
    if p_supply is not None:
        if not robot.circuit.pump:
            raise StateError(f"robot '{robot.name}': `p_supply` is a state only with a pump supply; this robot has "
                             "the ideal constant-pressure source (`supply_pressure`). Set the fluid's `pump_flow` "
                             "(m³/s), or leave `p_supply` out.")
        p_supply = float(checked_vector([p_supply], 1, "p_supply", StateError)[0])
        fl = robot.fluid
        top = max(fl.relief_pressure or 0.0, fl.supply_pressure) * 1.5   # a relief valve caps it; else the rating
        if not fl.tank_pressure <= p_supply <= top:
            raise StateError(f"robot '{robot.name}': the supply line's pressure `p_supply` = {p_supply:g} Pa lies "
                             "outside [tank, 1.5 x the relief or supply pressure] = "
                             f"[{fl.tank_pressure:g}, {top:g}] Pa; "
                             "give it in Pa gauge (default: the nominal supply_pressure).")
    return State(q, v, p_cap, p_head, spool, spool_rate, p_supply)


def _stroke_error(robot, q: np.ndarray, x: np.ndarray) -> StateError | None:
    """The error of a piston outside its stroke (``|x| >= L/2``) at ``q``, or None."""
    half = 0.5 * robot.params.stroke
    bad = (np.abs(x) >= half).nonzero()[0]   # = np.flatnonzero (1-D), without its dispatch
    if not bad.size:
        return None
    i = int(bad[0])
    return StateError(
        f"cylinder '{robot.cylinders[i].name}' is outside its stroke at q = {np.round(q, 6).tolist()}: "
        f"x = {x[i]:+.4g} m, but |x| must be < L/2 = {half[i]:.4g} m. Choose a posture closer to the "
        "nominal one."
    )


# ----------------------------------------------------------------------------- rest states
def rest_state(robot, q: Any = None, *, balance: bool = True, external_force: Any = None,
               strict: bool | None = None) -> State:
    """Gravity-balanced state of ``robot`` at rest (physics.md §8).

    Cylinder forces solve ``Gᵀ f = g(q) − J_eᵀ d`` in the least-squares sense and each cylinder's
    pressures are split so that ``p+ + p− = ps + pt``. With ``balance=False`` the net cylinder forces
    are zero instead (the start of the paper's Fig. 3).

    The cylinders balance what they can (the least-squares forces); the load they cannot carry — on
    joints no cylinder spans (a wrist, a gripper, electric joints), or on more joints than there are
    cylinders spanning them — is the **residual**, ``State.residual`` (nv,) [N·m or N]: nothing in the
    rest state holds it, so from this state those joints sink
    unless something else holds them (a joint servo, :func:`hydropin.environment.joint_servo`, with
    ``feedforward = residual`` on them holds them exactly). A residual on joints without a servo of
    the robot is reported once per robot model by a :class:`~hydropin.errors.HydropinWarning` naming
    the joints and the torques.

    A floating base (``floating_base = true``) is held: the cylinders act between the robot's
    own bodies and cannot carry its weight, so only the joint rows of ``v`` after the base's six
    (:func:`hydropin.physics.configuration.held_velocity_rows`) are balanced, with the base where ``q``
    puts it — the gravity torques of a fixed-base robot at the same joint angles. The base's
    six rows (weight, wrench about the base) are left to ground contacts or a fixture (their
    residual is 0); ``v`` is zero, the base included. A robot with no contact element
    (``hp.environment.ground``, :func:`hydropin.physics.plant.stance.ground_stance`) is warned about
    once per model: nothing carries its weight, so it falls from rest.

    Parameters
    ----------
    robot : Robot
    q : (nq,) array, optional
        Posture; default ``q_nominal``. Its unit blocks ((cos θ, sin θ) pairs, quaternions) must
        have norm 1 (:func:`hydropin.physics.configuration.check_configuration`).
    balance : bool
        Balance gravity (and ``external_force``) or start with zero cylinder force.
    external_force : (3,) array [N], optional
        World-frame force at the end-effector frame to balance as well.
    strict : bool or None
        None (the default): the residual is accepted and reported; refused are a residual left by
        degenerate cylinders (a zero moment arm, or two cylinders with parallel moment arms: the
        moment-arm matrix of lower rank than ``min(m, joints)``) and a chamber pressure outside
        [tank, supply] (a load the cylinders cannot hold at this supply). ``True``: any residual is
        refused as well (every loaded joint balanced by cylinders). ``False``: nothing of this is
        refused: the
        least-squares forces and such pressures as they are (within
        :func:`~hydropin.model.validation.check_pressures`' wider margin); a simulation from them
        shows the load sinking or the cylinders pushing at the supply's limit.

    Returns
    -------
    State
        Arrays of its own (a kept rest state is copied), ``residual`` set.

    Raises
    ------
    StateError
        A load refused as ``strict`` says, naming the cylinder or joints, the numbers and the fix.
    """
    if q is None and (external_force is None or not balance):
        # at q_nominal without a force (every quick start and benchmark loop): the state rest_states keeps,
        # found before the posture's checks run again (q_nominal was checked at load)
        kept = kept_rest_state(robot, balance=balance, strict=strict)
        if kept is not None:
            return kept.copy()
    q = robot.q_nominal.copy() if q is None else checked_vector(q, robot.nq, "q", StateError)
    check_configuration(robot.model, q, where=f"robot '{robot.name}'")
    d = checked_vector(external_force, 3, "external_force", StateError) if balance and external_force is not None \
        else None
    balance, strict = bool(balance), _strictness(strict, robot)
    if q.tobytes() != robot.q_nominal.tobytes():
        return _raised(_rest_at(robot, q, balance, d, strict))
    if d is None:
        return _raised(rest_states([robot], balance=balance, strict=strict)[0]).copy()
    # At q_nominal, kept per design and arguments (other postures are not kept: a loop over postures
    # would flush the design's entries).
    return memo(robot, _rest_key(balance, d, strict),
                lambda: _read_only(_raised(_rest_at(robot, q, balance, d, strict)))).copy()


def rest_states(robots: Sequence[Any], *, balance: bool = True, strict: bool | None = None) -> list:
    """The rest states of a population of designs at their nominal postures without an external force.

    Parameters
    ----------
    robots : sequence of Robot
        Designs of one topology (the same ``m``; design variants of one robot).
    balance, strict : bool
        As :func:`rest_state`.

    Returns
    -------
    list of State or Exception
        Per design, what ``rest_state(robot, balance=balance, strict=strict)`` returns (kept per design:
        read-only, copy before changing) or the error it raises, with the same numbers and messages.
    """
    strict = _strictness(strict, robots[0]) if len(robots) else None
    kept, p_cap, p_head, errors, resid = _nominal_rest(robots, bool(balance), strict)
    key = _rest_key(bool(balance), None, strict)
    out: list = []
    for r, s, error, pc, ph, res in zip(robots, kept, errors, p_cap, p_head, resid):
        if s is None and error is None:
            s = _read_only(State(r.q_nominal.copy(), np.zeros(r.nv), pc.copy(), ph.copy(),
                                     residual=None if res is None else res.copy()))
            ROBOT_CACHE.put(r, key, s)
        out.append(s if error is None else error)
    return out


def rest_pressures(robots: Sequence[Any], *, balance: bool = True, strict: bool | None = None
                   ) -> tuple[np.ndarray, np.ndarray, list]:
    """The chamber pressures of :func:`rest_states` as arrays: ``(p_cap, p_head, errors)``, (B, m) [Pa] each
    and one error (or None) per design (its row then holds no rest state); the kept rest states' rows are
    theirs, the others are not kept."""
    strict = _strictness(strict, robots[0]) if len(robots) else None
    _, p_cap, p_head, errors, _ = _nominal_rest(robots, bool(balance), strict)
    return p_cap, p_head, errors


def _strictness(strict: bool | None, robot) -> bool | None:
    """``strict`` as a key: None is True on a robot with a cylinder per balanced joint (the same results: a
    residual there is left by degenerate cylinders alone), so that the two share their kept states."""
    if strict is None:   # read before every rest state: kept per robot
        return memo(robot, "rest_strictness",
                    lambda: True if robot.m >= len(range(robot.nv)[held_velocity_rows(robot.model)]) else None)
    return bool(strict)


def _nominal_rest(robots: Sequence[Any], balance: bool, strict: bool | None
                  ) -> tuple[list, np.ndarray, np.ndarray, list, np.ndarray]:
    """(kept states or None, p_cap, p_head, errors, residuals (B, nv)) of the rest states at the designs'
    nominal postures."""
    kept = [kept_rest_state(r, balance=balance, strict=strict) for r in robots]
    todo = [k for k, s in enumerate(kept) if s is None]
    if len(todo) == len(robots):
        p_cap, p_head, errors, resid = _balanced(robots, None, [nominal_kinematics(r) for r in robots],
                                                 _gravity_loads(robots) if balance else [None] * len(robots), strict)
        return kept, p_cap, p_head, errors, resid
    m = robots[0].m
    p_cap, p_head = np.empty((len(robots), m)), np.empty((len(robots), m))
    resid: list = [None] * len(robots)
    errors: list = [None] * len(robots)
    for k, s in enumerate(kept):
        if s is not None:
            p_cap[k], p_head[k] = s.p_cap, s.p_head
            resid[k] = s.residual
    if todo:
        made = [robots[k] for k in todo]
        pc, ph, errs, res = _balanced(made, None, [nominal_kinematics(r) for r in made],
                                      _gravity_loads(made) if balance else [None] * len(made), strict)
        p_cap[todo], p_head[todo] = pc, ph
        for k, error, r_k in zip(todo, errs, res):
            errors[k], resid[k] = error, r_k
    return kept, p_cap, p_head, errors, resid


def kept_rest_state(robot, *, balance: bool = True, strict: bool | None = None) -> State | None:
    """The rest state at ``q_nominal`` without an external force that :func:`rest_state` or :func:`rest_states`
    has made for ``robot`` and keeps (read-only: copy before changing), else None."""
    return ROBOT_CACHE.peek(robot, _rest_key(bool(balance), None, _strictness(strict, robot)))


def _gravity_loads(robots: Sequence[Any]) -> list:
    """g(q_nominal) (nv,) of each design, a copy each (read once for designs on one model and posture)."""
    out, last = [], None
    for r in robots:
        if last is None or r.model is not last.model or r.q_nominal is not last.q_nominal:
            g, last = nominal_gravity(r), r
        out.append(g.copy())
    return out


def _rest_key(balance: bool, d: np.ndarray | None, strict: bool | None) -> tuple:
    return ("rest_state", balance, None if d is None else d.tobytes(), strict)


def _read_only(s: State) -> State:
    """``s`` with read-only arrays (a kept state is shared)."""
    for a in (s.q, s.v, s.p_cap, s.p_head, s.residual):
        if a is not None:
            a.flags.writeable = False
    return s


def _raised(result):
    if isinstance(result, BaseException):
        raise result
    return result


def _rest_at(robot, q: np.ndarray, balance: bool, d: np.ndarray | None, strict: bool | None):
    """The rest state (or its error) at a checked posture ``q`` with the checked force ``d`` [N] or None."""
    nominal = q.tobytes() == robot.q_nominal.tobytes()
    data = None if nominal and d is None else scratch_data(robot)   # read at once below, by this thread alone
    kin = nominal_kinematics(robot) if nominal else cylinder_kinematics(robot, q, data=data, check=False)
    load = None
    if balance:
        if nominal:   # the same for every variant of the model
            load = nominal_gravity(robot).copy()
        else:
            load = pin.computeGeneralizedGravity(robot.model, data, q).copy()
        if d is not None:
            load -= point_jacobian_frame(robot, data, q).T @ d
    p_cap, p_head, (error,), resid = _balanced([robot], q, [kin], [load], strict)
    return error if error is not None else State(q, np.zeros(robot.nv), p_cap[0].copy(), p_head[0].copy(),
                                                 residual=None if resid[0] is None else resid[0].copy())


def _balanced(robots: Sequence[Any], q: np.ndarray | None, kins: Sequence[Any], loads: Sequence[Any],
              strict: bool | None) -> tuple[np.ndarray, np.ndarray, list, list]:
    """Rest pressures ``(p_cap, p_head, errors, residuals)`` ((B, m) [Pa] each, one error or None and one
    residual (nv,) [N·m or N] or None per design) of designs at one posture each: ``q``, or each design's
    q_nominal (None).

    ``kins``: their cylinder kinematics there; ``loads``: the joint loads (nv,) [N·m or N] to balance (None:
    zero cylinder force, no residual). The least-squares balance per design; the pressures and the checks of
    :func:`state` on (B, m) arrays, elementwise the numbers of one design alone; a design a check
    refuses gets the error its own call raises.
    """
    B = len(robots)
    if not B:
        return np.zeros((0, 0)), np.zeros((0, 0)), [], []
    m = robots[0].m
    F = np.zeros((B, m))
    errors: list = [None] * B
    residuals: list = [None] * B
    unheld: dict = {}   # design -> (joint names, |residual| on them): warned below if the design is accepted
    model = rows = None
    for b, (r, kin, load) in enumerate(zip(robots, kins, loads)):
        if load is None:
            continue
        if r.model is not model:
            # A floating base is held (its 6 rows are carried by contacts or a fixture, not by cylinders)
            model, rows = r.model, held_velocity_rows(r.model)
        GT, held = kin.G.T[rows], load[rows]
        try:
            f, _, rank, _ = np.linalg.lstsq(GT, held, rcond=None)
        except np.linalg.LinAlgError as exc:
            errors[b] = exc
            continue
        res = np.zeros(r.nv)
        res[rows] = held - GT @ f
        residuals[b] = res
        tol = RESIDUAL_TOLERANCE * max(1.0, euclidean_norm(held))
        off = np.abs(res) > tol
        # Degenerate: a cylinder whose force reaches no joint (a zero moment arm) or two that push alike; the
        # balance then leaves a load on joints the cylinders were meant to carry.
        degenerate = rank < min(GT.shape)
        if off.any() and (strict or (strict is None and degenerate)):
            why = "a zero moment arm, or cylinders with parallel moment arms" if degenerate else \
                "joints without a cylinder"
            errors[b] = StateError(
                f"robot '{r.name}': the cylinders cannot balance the static load at q = "
                f"{np.round(_posture(r, q), 6).tolist()} (residual torque {euclidean_norm(res):.3g} N·m, "
                f"largest on joint '{_row_joint(r, int(np.argmax(np.abs(res))))}': {why}). "
                "Use rest_state(..., strict=False) for the least-squares balance, or give pressures with state()."
            )
        elif off.any():
            hold = off & ~_servo_rows(r)
            names = tuple(_row_joint(r, int(i)) for i in np.flatnonzero(hold))
            if names:
                unheld[b] = (names, [abs(float(res[i])) for i in np.flatnonzero(hold)])
        F[b] = f
    # The designs' numbers as (B, m) / (B, 1) arrays, or one row / one number they all share (it broadcasts:
    # elementwise the same operations).
    cap, head, stroke = _rows(robots, "cap_area", m), _rows(robots, "head_area", m), _rows(robots, "stroke", m)
    fl = robots[0].fluid
    shared_fluid = all(r.fluid is fl for r in robots)
    if shared_fluid:
        tank, supply = fl.tank_pressure, fl.supply_pressure
    else:
        tank = np.array([r.fluid.tank_pressure for r in robots]).reshape(B, 1)
        supply = np.array([r.fluid.supply_pressure for r in robots]).reshape(B, 1)
    total = supply + tank
    p_cap = (F + head * total) / (cap + head)
    # p_cap + p_head = ps + pt: one chamber leaves [pt, ps] exactly when the other does.
    p_head = total - p_cap
    outside = ((p_cap < tank) | (p_cap > supply)).any(axis=1)
    stroke_out = (np.abs(np.array([k.x for k in kins]).reshape(B, m)) >= 0.5 * stroke).any(axis=1)   # |x| >= L/2
    # check_pressures' band and β(p) > 0 (False for NaN)
    if shared_fluid:
        accepted = (pressures_accepted(fl, p_cap) & pressures_accepted(fl, p_head)).all(axis=1)
    else:
        accepted = np.array([(pressures_accepted(r.fluid, a) & pressures_accepted(r.fluid, b)).all()
                             for r, a, b in zip(robots, p_cap, p_head)])
    for b, (r, kin) in enumerate(zip(robots, kins)):
        if errors[b] is None and strict is not False and loads[b] is not None and outside[b]:
            errors[b] = _hold_error(r, _posture(r, q), F[b], p_cap[b], total if shared_fluid else float(total[b, 0]))
        if errors[b] is None and stroke_out[b]:
            errors[b] = _stroke_error(r, _posture(r, q), kin.x)
        if errors[b] is None and not accepted[b]:
            errors[b] = _pressure_error(r, p_cap[b], p_head[b])
    worst: dict = {}   # joint names -> (a robot, the largest residual per joint): one warning per joint set
    for b, (names, values) in unheld.items():
        if errors[b] is None:
            r, most = worst.get(names, (robots[b], {}))
            for n, v in zip(names, values):
                most[n] = max(most.get(n, 0.0), v)
            worst[names] = (r, most)
    for names, (r, most) in worst.items():
        _warn_residual(r, names, most)
    for b, r in enumerate(robots):
        if errors[b] is None and loads[b] is not None and is_floating_base(r.model) and \
                not any(getattr(e, "kind", None) == "contact" for e in r.elements or ()):
            _warn_unsupported(r, float(np.linalg.norm(loads[b][:3])))
    return p_cap, p_head, errors, residuals


def _warn_unsupported(robot, weight: float) -> None:
    """The one warning (per model) of a floating-base rest state with nothing under the base."""
    def issue():
        _warn(f"robot '{robot.name}' has a floating base and no ground contact: the rest state balances its joints "
              f"with the base where q puts it, but nothing carries its weight ({weight:.4g} N), so it falls from "
              "rest. Stand it on contacts: hp.apps.quadruped.ground_stance(robot, feet) (for HyQ, "
              "hp.apps.quadruped.hyq()), or robot.with_environment(hp.environment.ground([foot frames])).")
        return True

    model_memo(robot, ("rest_unsupported_warned",), issue)


def _servo_rows(robot) -> np.ndarray:
    """(nv,) bool: the velocity entries a joint servo element of ``robot`` holds."""
    out = np.zeros(robot.nv, dtype=bool)
    model = robot.model
    for e in getattr(robot, "elements", ()):
        if getattr(e, "kind", None) == "joint_servo":
            for name in e.joints:
                if isinstance(name, str) and model.existJointName(name):
                    jm = model.joints[model.getJointId(name)]
                    out[jm.idx_v:jm.idx_v + jm.nv] = True
    return out


def _row_joint(robot, i: int) -> str:
    """The name of the joint owning velocity entry ``i``."""
    model = robot.model
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.idx_v <= i < jm.idx_v + jm.nv:
            return str(model.names[j])
    return f"v[{i}]"


def _warn_residual(robot, names: tuple, worst: dict) -> None:
    """The one warning (per model and joint set) of a rest state that leaves a load on joints nothing holds."""
    def issue():
        loads = ", ".join(f"'{n}' {worst[n]:.3g}" for n in names)
        _warn(f"robot '{robot.name}': the cylinders cannot balance the static load on joint"
              f"{'s' if len(names) > 1 else ''} {loads} N·m or N (no cylinder, or fewer cylinders than joints): the "
              "rest state leaves it to them (State.residual), held by nothing, so they sink from rest. Hold them "
              "with a joint servo "
              f"(hp.environment.joint_servo({list(names)}, kp=..., feedforward=state.residual[those joints])), "
              "or refuse such robots with rest_state(..., strict=True).")
        return True

    model_memo(robot, ("rest_residual_warned", names), issue)


def _rows(robots: Sequence[Any], name: str, m: int) -> np.ndarray:
    """The parameter ``name`` (m,) of every design as a (B, m) array, or the one array they all share."""
    first = getattr(robots[0].params, name)
    for r in robots:
        if getattr(r.params, name) is not first:
            return np.array([getattr(r.params, name) for r in robots]).reshape(len(robots), m)
    return first


def _posture(robot, q: np.ndarray | None) -> np.ndarray:
    return robot.q_nominal if q is None else q


def _hold_error(robot, q: np.ndarray, f: np.ndarray, p_cap: np.ndarray, total: float) -> StateError:
    """The error of a cylinder that needs a chamber pressure outside [tank, supply] to hold the load."""
    fl = robot.fluid
    i = int(((p_cap < fl.tank_pressure) | (p_cap > fl.supply_pressure)).nonzero()[0][0])
    side, val = ("p_cap", p_cap[i]) if p_cap[i] < fl.tank_pressure else ("p_head", total - p_cap[i])
    return StateError(
        f"robot '{robot.name}': cylinder '{robot.cylinders[i].name}' cannot hold the static load at q = "
        f"{np.round(q, 6).tolist()}: it needs a force of {f[i]:.4g} N, so `{side}` = {val:.4g} Pa, outside "
        f"[tank, supply] = [{fl.tank_pressure:.4g}, {fl.supply_pressure:.4g}] Pa. Raise the supply pressure "
        "(with_fluid(supply_pressure=...)), use a bigger cylinder (cap_area, head_area) or a longer moment "
        "arm, or lighten the load; rest_state(..., strict=False) returns these pressures anyway."
    )


def _pressure_error(robot, p_cap: np.ndarray, p_head: np.ndarray) -> StateError:
    """The error :func:`state` raises for these chamber pressures (not finite, or refused by check_pressures)."""
    try:
        checked_vector(p_cap, robot.m, "p_cap", StateError)
        checked_vector(p_head, robot.m, "p_head", StateError)
        check_pressures(robot, p_cap, p_head)
    except StateError as exc:
        return exc
    raise AssertionError("pressures refused by pressures_accepted but accepted by check_pressures")
