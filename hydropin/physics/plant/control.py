"""Servo controllers that run inside both engines: position and force loops around the valves.

Step of the data flow: *robot -> engines* (the controller element of :mod:`hydropin.physics.plant.base`).
The control law is written once against ``xp``; the compiled engine generates it into the same C
as the hydraulics, so ``simulate_batch`` and sweeps run controlled robots at compiled speed. Gains
and limits are runtime parameters (one binary per controller structure); targets are inputs
(:mod:`hydropin.targets`); integrator states (and a sampled controller's held command) are part of
the state vector and of ``traj.states``.

Per channel j (a joint, a cylinder's piston position, a cylinder force or a joint torque), with
target ``r``, its rate ``ṙ``, the measured ``y`` and ``ẏ`` (docs/control.md):

- position: ``w = kp e + I + kd (ṙ − ẏ) + kff ṙ`` with ``e = r − y``;
- force: ``w = kp e + I`` (+ an optional outer position loop that adds ``kp_o e_q + I_o + kd_o ė_q``
  to the force target);
- the command: ``u_raw = w`` (cylinder space) or ``u_raw = Σ_j G[:, j] w_j`` (joint space: a joint
  error maps to cylinder-length errors through ∂l/∂q), plus ``k_v ẋ`` (force loops' velocity
  compensation); ``u = clip(u_raw, ±u_max)``, ``u_max`` the smaller of the spool limit and ``limit``;
- anti-windup by back-calculation: ``İ = ki e + (u − u_raw)ᵦ / T_t``, ``(·)ᵦ`` the command difference
  mapped back to the channel (joint space: ``Gᵀ Δu / |G_j|²``), ``T_t`` the tracking time
  (default ``kp/ki``, the integral time).

Units: position gains are spool travel per metre of cylinder-length error [m/m] (joint space: the
joint error in rad times ∂l/∂q [m/rad] is that length); ``kd`` [m/(m/s)] = [s], ``ki`` [1/s],
``kff`` [s]; force gains [m/N] (cylinder) or [m/(N·m)·(rad/m)] (joint torque, mapped through G).

A controller with ``rate`` runs sampled: at ``t_k = k/rate`` it reads the state, computes ``u_k`` by
the same law, holds it until ``t_{k+1}`` (zero-order hold) and advances its integrators by forward
Euler, ``I_{k+1} = I_k + T_s İ_k``.
"""

from __future__ import annotations

import copy
from typing import Sequence

import numpy as np

from hydropin.errors import HydropinError, ModelError
from hydropin.physics.frames import resolve_joint
from hydropin.physics.hydraulics import clip_spool
from hydropin.physics.plant.base import Controller, PlantContext
from hydropin.physics.plant.targets import Target, constant

__all__ = ["PositionController", "ForceController", "position", "force", "SPACES", "RATE_RANGE", "GAIN_LIMITS",
           "valve_gain", "force_gain", "position_gains", "valve_gains", "force_gains", "DIRECTIONS"]

SPACES = ("joint", "cylinder")
#: Sample rates a sampled controller may have [Hz]: beyond them the period is below the time resolution
#: of a run (a held first command) or longer than any run (a NaN grid).
RATE_RANGE = (1e-3, 1e7)
_BIG = 1e300     # "no limit" in the parameter vector (as schema packs inf)


#: Largest gain of each loop [SI, per channel] (docs/control.md): far above any tuned loop (position_gains
#: gives kp = 1/(τ K_v), about 2e3 m/m at τ = 1 ms on paper_2dof; a force loop's kp = 1/(τ K_f) about 5e-5 m/N),
#: below the gains whose loop is stiffer than any integrator can follow (kp 1e12 or kd 1e300 "hang" a run).
GAIN_LIMITS = {
    "position": {"kp": 1e6, "ki": 1e9, "kd": 1e3, "feedforward": 1e3},
    "force": {"kp": 1.0, "ki": 1e3, "velocity_gain": 1e3},
    # the outer position loop of a force loop outputs a force target: an impedance
    "outer": {"kp": 1e10, "ki": 1e13, "kd": 1e8, "feedforward": 1e8},
}
_GAIN_UNITS = {"position": {"kp": "m/m", "ki": "1/s·m/m", "kd": "s·m/m", "feedforward": "s·m/m"},
               "force": {"kp": "m/N", "ki": "m/(N·s)", "velocity_gain": "m/(m/s)"},
               "outer": {"kp": "N/m", "ki": "N/(m·s)", "kd": "N·s/m", "feedforward": "N·s/m"}}


def _gains(value, n: int, name: str, what: str, kind: str | None = None) -> np.ndarray:
    flat = np.asarray(value, dtype=object).ravel().tolist() if isinstance(value, (list, tuple)) else [value]
    if any(isinstance(v, (str, bytes, bool, np.bool_)) for v in flat) or np.asarray(value).dtype.kind in "bUS":
        a = np.full(1, np.nan)    # text or booleans are not gains (float("5") and float(True) would pass)
    else:
        try:
            a = np.atleast_1d(np.asarray(value, dtype=float))
        except (TypeError, ValueError):
            a = np.full(1, np.nan)
    if a.ndim != 1 or a.size not in (1, n) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ModelError(f"{what}: `{name}` must be a number >= 0 or {n} of them (one per channel), got {value!r}.")
    top = GAIN_LIMITS.get(kind, {}).get(name)
    if top is not None and np.any(a > top):
        unit = _GAIN_UNITS[kind][name]
        raise ModelError(f"{what}: `{name}` = {float(a.max()):.4g} {unit} is beyond any plausible gain (at most "
                         f"{top:g} {unit}); a loop that stiff cannot be integrated. Tune it with "
                         "hp.control.position_gains (position loops) or from hp.control.force_gain (force loops).")
    return np.broadcast_to(a, (n,)).astype(float)


def _as_target(targets, what: str) -> Target:
    if isinstance(targets, Target):
        return targets
    try:
        return constant(targets)
    except (HydropinError, TypeError, ValueError):   # not set-point numbers: named with the controller
        raise ModelError(f"{what}: `targets` must be an hp.targets object (step, sine, minimum_jerk, sampled, "
                         f"from_trajectory) or set-point numbers, got {targets!r}.") from None


class _Loop(Controller):
    """Shared channel selection, gains, saturation, anti-windup and sampling of the PID loops."""

    gain_names: tuple[str, ...] = ()

    def __init__(self, targets, *, space: str, joints, cylinders, limit, tracking_time, rate, gains: dict) -> None:
        what = f"{self.kind} controller"
        if space not in SPACES:
            raise ModelError(f"{what}: unknown space {space!r}; choose one of {list(SPACES)}.")
        self.space = space
        self.targets = _as_target(targets, what)
        # a bare name is one channel, never its characters; a channel named twice would double its gain
        self.joints = None if joints is None else [joints] if isinstance(joints, str) else list(joints)
        self.cylinders = None if cylinders is None else [cylinders] if isinstance(cylinders, str) else list(cylinders)
        for key, names in (("joints", self.joints), ("cylinders", self.cylinders)):
            if names is not None and len(set(map(repr, names))) != len(names):
                raise ModelError(f"{what}: `{key}` {names} names a channel twice (its gain would count twice); "
                                 "name each once.")
        self.raw_gains = gains
        if limit is not None and not (isinstance(limit, (int, float)) and not isinstance(limit, bool) and limit > 0):
            raise ModelError(f"{what}: `limit` must be a positive spool travel [m] or None, got {limit!r}.")
        self.limit = None if limit is None else float(limit)
        if tracking_time is not None and not (isinstance(tracking_time, (int, float))
                                              and not isinstance(tracking_time, bool) and tracking_time > 0):
            raise ModelError(f"{what}: `tracking_time` must be a positive time [s] or None, got {tracking_time!r}.")
        self.tracking_time = tracking_time
        lo, hi = RATE_RANGE
        if rate is not None and not (isinstance(rate, (int, float, np.integer, np.floating))
                                     and not isinstance(rate, (bool, np.bool_)) and lo <= rate <= hi):
            raise ModelError(f"{what}: `rate` must be a positive sample rate in the plausible range {lo:g} to "
                             f"{hi:g} Hz (digital servo loops run at 100 Hz to 10 kHz) or None (continuous time), "
                             f"got {rate!r}.")
        self.rate = None if rate is None else float(rate)

    # ------------------------------------------------------------------ channels
    def check(self, robot) -> None:
        what = f"{self.kind} controller"
        model = robot.model
        if self.space == "joint":
            if self.joints is None:
                names = spanned_joints(robot)
            else:
                names = self.joints
            sel = []
            for name in names:
                j = model.joints[resolve_joint(model, name, what=f"{what}: robot '{robot.name}'")]
                if j.nq != 1 or j.nv != 1:
                    raise ModelError(f"{what}: joint '{name}' has nq = {j.nq}, nv = {j.nv}; joint-space control "
                                     "takes 1-DOF joints (control a continuous joint in cylinder space).")
                sel.append((name, int(j.idx_q), int(j.idx_v)))
            if not sel:
                raise ModelError(f"{what}: no joint to control on robot '{robot.name}' (no cylinder spans a joint); "
                                 "name the joints with `joints=`.")
            self._channels = [s[0] for s in sel]
            self._iq, self._iv = [s[1] for s in sel], [s[2] for s in sel]
        else:
            if robot.m == 0:
                raise ModelError(f"{what}: robot '{robot.name}' has no cylinders.")
            names = robot.cylinder_names if self.cylinders is None else self.cylinders
            self._iv = [robot.cylinder_index(c) for c in names]
            self._iq = list(self._iv)
            self._channels = [robot.cylinder_names[i] for i in self._iv]
        self._n, self._m = len(self._channels), robot.m
        for k, v in self.raw_gains.items():
            _gains(v, self._n, k, what, getattr(self, "_gain_kind", self.kind))

    @property
    def channels(self) -> list[str]:
        """Names of the controlled joints or cylinders (after binding to a robot)."""
        return list(self._channels)

    def key(self, robot) -> str:
        return (f"{self.space}:{','.join(map(str, self._iv))}:rate={self.rate is not None}:"
                f"{self.structure_key()}")

    def structure_key(self) -> str:
        return ""

    def _n_loop_states(self) -> int:
        return self._n

    def n_state(self, robot) -> int:
        return self._n_loop_states() + (robot.m if self.rate is not None else 0)

    def state_names(self, robot) -> list[str]:
        names = [f"integrator[{c}]" for c in self._channels] + self._extra_state_names()
        if self.rate is not None:
            names = [f"held_command[{c}]" for c in robot.cylinder_names] + names
        return names

    def _extra_state_names(self) -> list[str]:
        return []

    def state_scale(self, robot) -> np.ndarray:
        lim = np.where(np.isfinite(robot.params.spool_limit), robot.params.spool_limit, 1e-3)
        s = np.full(self._n_loop_states(), float(np.min(lim)))
        return np.concatenate([lim, s]) if self.rate is not None else s

    def numbers(self, robot) -> np.ndarray:
        n = self._n
        g = [_gains(self.raw_gains[k], n, k, f"{self.kind} controller") for k in self.gain_names]
        kp, ki = g[0], g[1]
        tt = (np.where(ki > 0, kp / np.where(ki > 0, ki, 1.0), 0.0) if self.tracking_time is None
              else np.full(n, float(self.tracking_time)))
        kaw = np.where(tt > 0, 1.0 / np.where(tt > 0, tt, 1.0), 0.0)
        lim = np.full(robot.m, _BIG if self.limit is None else self.limit)
        period = [1.0 / self.rate] if self.rate is not None else []
        return np.concatenate([*g, kaw, lim, period])

    # ------------------------------------------------------------------ the law
    def _measure(self, xp, ctx: PlantContext, quantity: str):
        # fancy indexing: the same for numpy arrays and casadi SX
        if quantity == "joint":
            return ctx.q[self._iq], ctx.v[self._iv]
        if quantity == "cylinder":
            return ctx.x[self._iv], ctx.xdot[self._iv]
        if quantity == "force":
            return ctx.force[self._iv], None
        # "torque": (Gᵀ f)_j
        return xp.matvec(xp.transpose(ctx.G), ctx.force)[self._iv], None

    def _to_command(self, xp, ctx, w):
        """u_raw (m,) from the channel command w (n,)."""
        if self.space == "cylinder":
            return xp.scatter(w, self._iv, self._m)
        u = None
        for k, j in enumerate(self._iv):
            col = ctx.G[:, j] * w[k]
            u = col if u is None else u + col
        return u

    def _to_channel(self, xp, ctx, du):
        """The command difference du (m,) back on the channels (n,) (anti-windup)."""
        if self.space == "cylinder":
            return xp.stack([du[i] for i in self._iv])
        out = []
        for j in self._iv:
            col = ctx.G[:, j]
            out.append(xp.dot(col, du) / (xp.dot(col, col) + 1e-30))
        return xp.stack(out)

    def _law(self, xp, ctx, p, integ, r):
        """``(u (m,), rates of the loop states (list))`` from the loop states ``integ``."""
        raise NotImplementedError

    def _saturate(self, xp, ctx, p, u_raw):
        n, m = self._n, self._m
        k = len(self.gain_names) * n + n
        lim = xp.minimum(p[k:k + m], ctx.spool_limit)
        return clip_spool(xp, u_raw, lim)

    def command(self, xp, ctx, p, z, r):
        if self.rate is not None:    # zero-order hold: the command computed at the last sample instant
            return xp.stack([z[i] for i in range(self._m)]), []
        return self._law(xp, ctx, p, z, r)

    def update(self, xp, ctx, p, z, r):
        m = self._m
        u, rates = self._law(xp, ctx, p, z[m:], r)
        Ts = p[p.shape[0] - 1]
        return [u[i] for i in range(m)] + [z[m + k] + Ts * rates[k] for k in range(len(rates))]

    def n_input(self, robot) -> int:
        return 2 * self._n

    def target_input(self, robot, measured: dict):
        """The controller's target input: its targets (n), then their rates (n), starting where the
        channels are at the initial state (``measured``: "joint" q (nq,), "cylinder" x (m,), "force"
        f (m,), "torque" Gᵀf (nv,) at x0)."""
        space = self._target_space()
        index = self._iq if space == "joint" else self._iv
        return self.targets.as_input(self._n, np.asarray(measured[space], dtype=float)[index], space=space,
                                     channels={"q": self._iq, "v": self._iv})

    def _target_space(self) -> str:
        return self.space


class PositionController(_Loop):
    """Joint- or cylinder-space position PID with velocity feed-forward (see :func:`position`)."""

    kind = "position"
    gain_names = ("kp", "ki", "kd", "feedforward")

    def _law(self, xp, ctx, p, integ, r):
        n = self._n
        kp, ki, kd, kff, kaw = (p[i * n:(i + 1) * n] for i in range(5))
        ref, dref = r[0:n], r[n:2 * n]
        y, yd = self._measure(xp, ctx, self.space)
        e = ref - y
        I = xp.stack([integ[i] for i in range(n)])
        w = kp * e + I + kd * (dref - yd) + kff * dref
        u_raw = self._to_command(xp, ctx, w)
        u = self._saturate(xp, ctx, p, u_raw)
        dI = ki * e + kaw * self._to_channel(xp, ctx, u - u_raw)
        return u, [dI[i] for i in range(n)]


class ForceController(_Loop):
    """Cylinder-force or joint-torque PI loop with velocity compensation and an optional outer
    position loop (see :func:`force`)."""

    kind = "force"
    gain_names = ("kp", "ki", "velocity_gain")

    def __init__(self, targets, *, outer=None, **kw) -> None:
        super().__init__(targets, **kw)
        if outer is not None and not isinstance(outer, PositionController):
            raise ModelError("force controller: `outer` must be an hp.control.position(...) loop or None.")
        if outer is not None and outer.rate != self.rate:
            raise ModelError("force controller: the outer position loop must run at the controller's `rate`.")
        self.outer = outer

    def check(self, robot) -> None:
        super().check(robot)
        if self.outer is not None:
            outer = copy.copy(self.outer)
            outer._gain_kind = "outer"     # its gains make a force target: the impedance limits
            outer = outer.bound(robot)
            if outer.space != self.space or outer._iv != self._iv:
                raise ModelError("force controller: the outer position loop must control the same channels in the "
                                 f"same space (force: {self.space} {self._channels}; outer: {outer.space} "
                                 f"{outer._channels}).")
            self.outer = outer

    def structure_key(self) -> str:
        return "outer" if self.outer is not None else ""

    def _n_loop_states(self) -> int:
        return self._n * (2 if self.outer is not None else 1)

    def _extra_state_names(self) -> list[str]:
        return [f"outer_integrator[{c}]" for c in self._channels] if self.outer is not None else []

    def state_scale(self, robot) -> np.ndarray:
        base = super().state_scale(robot)
        if self.outer is None:
            return base
        # the outer integrator is a force [N] (cylinder) or torque [N·m] (joint): the stall force's scale
        stall = float(np.max(robot.params.cap_area) * robot.fluid.supply_pressure)
        base[-self._n:] = stall
        return base

    def numbers(self, robot) -> np.ndarray:
        own = super().numbers(robot)
        if self.outer is None:
            return own
        n = self._n
        outer = [_gains(self.outer.raw_gains[k], n, k, "outer position loop") for k in ("kp", "ki", "kd")]
        if self.rate is None:
            return np.concatenate([own, *outer])
        return np.concatenate([own[:-1], *outer, own[-1:]])   # the sample period stays last

    def n_input(self, robot) -> int:
        return 2 * self._n * (2 if self.outer is not None else 1)

    def _target_space(self) -> str:
        return "force" if self.space == "cylinder" else "torque"

    def target_input(self, robot, measured: dict):
        own = super().target_input(robot, measured)
        if self.outer is None:
            return own
        from hydropin.physics.plant.targets import stack_inputs

        return stack_inputs(own, self.outer.target_input(robot, measured), self._n, self._n)

    def _law(self, xp, ctx, p, integ, r):
        n, m = self._n, self._m
        kp, ki, kv, kaw = (p[i * n:(i + 1) * n] for i in range(4))
        ref = r[0:n]
        quantity = "force" if self.space == "cylinder" else "torque"
        y, _ = self._measure(xp, ctx, quantity)
        I = xp.stack([integ[i] for i in range(n)])
        rates_outer = []
        if self.outer is not None:
            o = 4 * n + m
            kpo, kio, kdo = p[o:o + n], p[o + n:o + 2 * n], p[o + 2 * n:o + 3 * n]
            rq, drq = r[n:2 * n], r[3 * n:4 * n]   # targets [force, position], then their rates
            yq, yqd = self._measure(xp, ctx, self.space)
            eq = rq - yq
            Io = xp.stack([integ[n + i] for i in range(n)])
            ref = ref + kpo * eq + Io + kdo * (drq - yqd)
            rates_outer = [(kio * eq)[i] for i in range(n)]
        e = ref - y
        w = kp * e + I
        xdot = xp.stack([ctx.xdot[i] for i in self._iv]) if self.space == "cylinder" else None
        u_raw = self._to_command(xp, ctx, w)
        if self.space == "cylinder":
            u_raw = u_raw + xp.scatter(kv * xdot, self._iv, m)
        else:
            u_raw = u_raw + self._to_command(xp, ctx, kv * self._measure(xp, ctx, "joint")[1])
        u = self._saturate(xp, ctx, p, u_raw)
        dI = ki * e + kaw * self._to_channel(xp, ctx, u - u_raw)
        return u, [dI[i] for i in range(n)] + rates_outer


def spanned_joints(robot) -> list[str]:
    """1-DOF joints some cylinder moves (a non-zero column of G at the nominal posture)."""
    from hydropin.physics.kinematics import cylinder_kinematics

    G = cylinder_kinematics(robot).G
    model = robot.model
    out = []
    for jid in range(1, model.njoints):
        j = model.joints[jid]
        if j.nv == 1 and j.nq == 1 and np.any(np.abs(G[:, j.idx_v]) > 1e-12):
            out.append(model.names[jid])
    return out


def position(targets, kp, ki=0.0, kd=0.0, *, space: str = "joint", joints: Sequence[str] | None = None,
             cylinders: Sequence[str] | None = None, feedforward=0.0, limit: float | None = None,
             tracking_time: float | None = None, rate: float | None = None) -> PositionController:
    """A position PID loop (joint or cylinder space) with anti-windup, velocity feed-forward and saturation.

    Parameters
    ----------
    targets : Target or numbers
        :mod:`hydropin.targets` (step, sine, minimum_jerk, sampled, from_trajectory) or set points.
    kp [m/m], ki [1/s · m/m], kd [s · m/m], feedforward [s · m/m] : float or (n,)
        Gains per channel (module docstring).
    space : {"joint", "cylinder"}
    joints : names, optional
        Joint space: the controlled joints (default: every 1-DOF joint a cylinder spans).
    cylinders : names, optional
        Cylinder space: the controlled cylinders (default: all).
    limit : float [m], optional
        Command limit (the spool limit applies anyway).
    tracking_time : float [s], optional
        Anti-windup tracking time T_t (default: kp/ki).
    rate : float [Hz], optional
        Sample rate of a sampled controller with zero-order hold (default: continuous time).
    """
    return PositionController(targets, space=space, joints=joints, cylinders=cylinders, limit=limit,
                              tracking_time=tracking_time, rate=rate,
                              gains={"kp": kp, "ki": ki, "kd": kd, "feedforward": feedforward})


def force(targets, kp, ki=0.0, *, space: str = "cylinder", joints: Sequence[str] | None = None,
          cylinders: Sequence[str] | None = None, velocity_gain=0.0, outer: PositionController | None = None,
          limit: float | None = None, tracking_time: float | None = None,
          rate: float | None = None) -> ForceController:
    """A force loop: cylinder forces A+p+ − A−p− [N] (``space="cylinder"``) or joint torques Gᵀf
    [N·m] (``space="joint"``) tracking ``targets``, PI with velocity compensation ``velocity_gain``
    [m/(m/s)] (``u += k_v ẋ``), anti-windup and saturation; ``outer`` an optional position loop
    (:func:`position` on the same channels) whose output [N or N·m] adds to the force target.
    """
    return ForceController(targets, outer=outer, space=space, joints=joints, cylinders=cylinders, limit=limit,
                           tracking_time=tracking_time, rate=rate,
                           gains={"kp": kp, "ki": ki, "velocity_gain": velocity_gain})


# ----------------------------------------------------------------------------- gains from the hydraulics
#: Directions of the valve-gain rules: the piston extending (u > 0), retracting (u < 0), their mean
#: (``valve_gain``/``force_gain``) or, for ``position_gains``, the faster of the two ("both").
DIRECTIONS = ("extend", "retract", "mean")


def _cylinder_load(robot, force) -> np.ndarray:
    """The cylinder forces f = A+p+ − A−p− [N] of the operating point, (m,): zeros (an unloaded piston) or
    ``force`` checked."""
    m = robot.m
    if force is None:
        return np.zeros(m)
    if isinstance(force, bool) or isinstance(force, str):
        raise ModelError(f"valve gains: `force` must be cylinder forces [N] (a number or {m} numbers), "
                         f"got {force!r}.")
    try:
        f = np.broadcast_to(np.asarray(force, dtype=float), (m,)).copy()
    except (TypeError, ValueError):
        raise ModelError(f"valve gains: `force` must be cylinder forces [N] (a number or {m} numbers), "
                         f"got {force!r}.") from None
    if not np.all(np.isfinite(f)):
        raise ModelError(f"valve gains: `force` must be finite cylinder forces [N], got {f.tolist()}.")
    return f


def valve_gains(robot, *, force=None) -> tuple[np.ndarray, np.ndarray]:
    """Exact steady piston speed per spool travel, extending and retracting, from flow continuity (docs/control.md §6).

    A critical-centre valve ``Q = k u √Δp`` on a piston moving steadily at ẋ against a cylinder force
    ``f = A+p+ − A−p−``: both edges pass the flow the moving piston displaces, ``Q+ = A+ ẋ`` and ``Q− = A− ẋ``.
    Extending (u > 0, cap from supply, head to tank) this gives ``p+ = p_s − A+² w²``, ``p− = p_t + A−² w²``
    with ``w = ẋ/(k u)``, and the force balance ``(A+³ + A−³) w² = A+ p_s − A− p_t − f``; retracting (u < 0,
    cap to tank, head from supply) ``(A+³ + A−³) w² = A− p_s − A+ p_t + f``. So

        K_v+ = k √((A+ p_s − A− p_t − f)/(A+³ + A−³)),   K_v− = k √((A− p_s − A+ p_t + f)/(A+³ + A−³)).

    For equal areas (a double-rod cylinder) unloaded both are ``k √((p_s − p_t)/2)/A``; on a single-rod
    cylinder the extending gain is the larger. A direction the load stalls (negative radicand) has gain 0.

    Parameters
    ----------
    robot : Robot
    force : float or (m,), optional
        Cylinder force of the operating point [N] (default 0: unloaded).

    Returns
    -------
    extend, retract : (m,) [(m/s)/m]
    """
    p, fl = robot.params, robot.fluid
    f = _cylinder_load(robot, force)
    a, c = np.asarray(p.cap_area, float), np.asarray(p.head_area, float)
    ps, pt = fl.supply_pressure, fl.tank_pressure
    cube = a ** 3 + c ** 3
    k = np.asarray(p.flow_coefficient, float)
    return (k * np.sqrt(np.maximum(a * ps - c * pt - f, 0.0) / cube),
            k * np.sqrt(np.maximum(c * ps - a * pt + f, 0.0) / cube))


def force_gains(robot, *, force=None) -> tuple[np.ndarray, np.ndarray]:
    """Exact force rate per spool travel of a blocked piston at mid-stroke, valve opening (u > 0) and closing
    (u < 0), from flow continuity into the two trapped volumes (docs/control.md §6), (m,) each [N/(s·m)].

    With ẋ = 0, ``ḟ = β(p+) A+ Q+/V+ + β(p−) A− Q−/V−``. The chamber pressures are those of the operating
    force ``f`` split as :func:`hydropin.model.statics.rest_state` does, ``p+ + p− = p_s + p_t``:
    ``p+ = (f + A−(p_s + p_t))/(A+ + A−)``. Then

        K_f+ = k [β+ A+/V+ ssqrt(p_s − p+) + β− A−/V− ssqrt(p− − p_t)],
        K_f− = k [β+ A+/V+ ssqrt(p+ − p_t) + β− A−/V− ssqrt(p_s − p−)],

    ``ssqrt`` the valve's signed root. Unloaded on a double-rod cylinder both equal ``k √((p_s − p_t)/2) β
    (A+/V+ + A−/V−)``. The rule assumes the piston does not move: against a wall or load softer than the
    oil column (stiffness ``β (A+²/V+ + A−²/V−)``, :meth:`ReducedRepresentation.oil_stiffness`) part of the
    flow moves the piston instead, and the force builds slower (about 2x for a wall as stiff as the oil).

    Parameters
    ----------
    robot : Robot
    force : float or (m,), optional
        Cylinder force of the operating point [N] (default 0).
    """
    from hydropin.physics import hydraulics
    from hydropin.physics.xp import NUMPY

    p, fl = robot.params, robot.fluid
    f = _cylinder_load(robot, force)
    a, c = np.asarray(p.cap_area, float), np.asarray(p.head_area, float)
    ps, pt = fl.supply_pressure, fl.tank_pressure
    p_cap = (f + c * (ps + pt)) / (a + c)
    p_head = ps + pt - p_cap
    vc = p.cap_dead_volume + a * p.stroke / 2
    vh = p.head_dead_volume + c * p.stroke / 2
    bc = hydraulics.fluid_bulk_modulus(NUMPY, p_cap, fl) * a / vc
    bh = hydraulics.fluid_bulk_modulus(NUMPY, p_head, fl) * c / vh
    root = hydraulics.signed_sqrt
    k = np.asarray(p.flow_coefficient, float)
    return (k * (bc * root(NUMPY, ps - p_cap) + bh * root(NUMPY, p_head - pt)),
            k * (bc * root(NUMPY, p_cap - pt) + bh * root(NUMPY, ps - p_head)))


def _direction(gains: tuple[np.ndarray, np.ndarray], direction: str, who: str) -> np.ndarray:
    if direction == "extend":
        return gains[0]
    if direction == "retract":
        return gains[1]
    if direction == "mean":
        return 0.5 * (gains[0] + gains[1])
    raise ModelError(f"{who}: `direction` must be one of {list(DIRECTIONS)}, got {direction!r}.")


def valve_gain(robot, direction: str = "mean", *, force=None) -> np.ndarray:
    """Piston speed per spool travel ``K_v`` (m,) [(m/s)/m], the position loop's plant ``ẋ ≈ K_v u``
    (docs/control.md §6): the exact gain extending or retracting (:func:`valve_gains`), or their mean.

    ``1/K_v`` of a direction is the exact velocity feed-forward in that direction; one gain for both,
    ``1/mean``, is off by ``±(K_v+ − K_v−)/(K_v+ + K_v−)`` of the speed asked for, opposite ways in the
    two directions (the feedback removes the rest).
    """
    return _direction(valve_gains(robot, force=force), direction, "valve_gain")


def force_gain(robot, direction: str = "mean", *, force=None) -> np.ndarray:
    """Force rate per spool travel of a blocked piston at mid-stroke ``K_f`` (m,) [N/(s·m)], the force loop's
    plant ``ḟ ≈ K_f u`` (docs/control.md §6): the exact gain of a direction (:func:`force_gains`) or their mean."""
    return _direction(force_gains(robot, force=force), direction, "force_gain")


def position_gains(robot, time_constant: float, *, space: str = "joint", joints: Sequence[str] | None = None,
                   cylinders: Sequence[str] | None = None, direction: str = "both", force=None) -> np.ndarray:
    """Proportional gains giving each channel a first-order closed loop of ``time_constant`` [s] near the
    nominal posture: ``kp = 1/(τ K_v)`` [m/m] in both spaces. In joint space the law maps the joint error
    through G (``u = G kp e``) and the joint moves at ``ẋ/G``, so G cancels: ``q̇ = K_v kp e``; ``K_v`` is
    that of the cylinder with the largest moment arm on the joint.

    The valve gain depends on the direction on a single-rod cylinder (:func:`valve_gains`): ``direction``
    ``"extend"``/``"retract"`` gives exactly ``time_constant`` that way; ``"mean"`` the mean gain's;
    ``"both"`` (default) the larger gain's, so that neither direction is faster than ``time_constant``
    (the other is slower by ``K_v,max/K_v,min``): the stability limit of docs/control.md §7 bounds the
    faster direction. ``force`` [N] is the cylinder force of the operating point (default: unloaded).
    Returns (n,) in the order of the channels.
    """
    if not (isinstance(time_constant, (int, float)) and not isinstance(time_constant, bool)
            and np.isfinite(time_constant) and time_constant > 0):
        raise ModelError(f"position_gains: `time_constant` must be a positive time [s], got {time_constant!r}.")
    loop = position(constant(0.0), kp=1.0, space=space, joints=joints, cylinders=cylinders).bound(robot)
    if direction == "both":
        kv = np.maximum(*valve_gains(robot, force=force))
    else:
        kv = _direction(valve_gains(robot, force=force), direction, "position_gains")
    if space == "cylinder":
        rows = list(loop._iv)
    else:
        from hydropin.physics.kinematics import cylinder_kinematics

        G = cylinder_kinematics(robot).G
        rows = [int(np.argmax(np.abs(G[:, j]))) for j in loop._iv]
    stalled = [robot.cylinders[i].name for i in rows if not kv[i] > 0]
    if stalled:
        raise ModelError(f"position_gains: cylinder(s) {stalled} have no valve gain {direction!r} (no flow "
                         "coefficient, or the load stalls the piston that way: a plunger cannot retract unloaded); "
                         "give them a flow_coefficient, another `direction` or the operating `force`.")
    return np.array([1.0 / (time_constant * kv[i]) for i in rows])
