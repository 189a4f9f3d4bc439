"""Validity warnings: a finished run checked against what the model is good for.

A run can succeed numerically and still leave the range where its physics holds. After every
successful :func:`hydropin.simulation.simulate` and :func:`hydropin.simulate_batch` these checks look at the
output samples and issue one :class:`~hydropin.errors.HydropinWarning` per cause:

``cavitation``
    A chamber pressure below the vapour pressure :data:`VAPOUR_PRESSURE` (physics.md errata 13) when
    the fluid has no cavitation model (the linear oil model lets pressures go negative, real oil
    cavitates); with the model (``fluid.vapour_pressure``), a chamber within three transition
    widths of it (cavitating).
``overpressure``
    A chamber pressure above :data:`OVERPRESSURE_FACTOR` × the relief pressure (if the fluid has
    one) or the supply pressure (the largest ``traj.p_supply`` if the trajectory records it).
``supply_sag``
    With a pump supply, the supply pressure below :data:`SUPPLY_SAG_FACTOR` × its nominal value
    (the valves draw more than the pump delivers).
``end_stop``
    A piston at or past an end of its stroke, ``|x| >= L/2`` (on the end stop).
``dead_point``
    A cylinder's moment arm through zero: its dominant entry of G = ∂l/∂q (the joint with the
    largest ``|G[i, j]|`` at the first sample) changes sign.
``joint_limit``
    A joint outside its URDF position limits (unlimited joints are skipped, as in
    :mod:`hydropin.model.validation`).

Every threshold is a design's :class:`Limits` (:func:`limits`), which the design constraints
(:mod:`hydropin.design.constraints`) read too. Only output samples are checked (a crossing between
two samples is missed). On the compiled engine the time loop reduces the checked quantities over the
samples as it writes them (:mod:`hydropin.results.summary`), and :func:`summary_causes` applies these
tests to the extremes (exactly the result of the sample tests); only a cause that shows sends the
check to the samples, for its message (the moment arms then come with the compiled engine's derived
quantities). The reference engine, and the casadi fallback, check the samples directly with the
vectorised :class:`~hydropin.physics.batch_kinematics.BatchKinematics`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hydropin.cache import model_memo
from hydropin.engines.abi import CHECK_HEAD
from hydropin.errors import warn as _warn
from hydropin.model.validation import LIMIT_TOLERANCE, unlimited_mask
from hydropin.physics import hydraulics
from hydropin.physics.batch_kinematics import batch_kinematics
from hydropin.physics.configuration import joint_kind
from hydropin.physics.xp import NUMPY

__all__ = ["CAUSES", "VAPOUR_PRESSURE", "OVERPRESSURE_FACTOR", "JOINT_LIMIT_SLACK", "Finding", "Limits",
           "check_trajectory", "check_batch", "check_states", "dominant_joints", "find_problems", "limits",
           "states_problems", "summary_causes", "check_plan", "check_vector", "causes_of", "vapour_threshold"]

#: Gauge pressure [Pa] at which oil cavitates when the fluid gives no ``vapour_pressure``
#: (physics.md errata 13: "real systems cavitate near −0.1 MPa gauge").
VAPOUR_PRESSURE = -1.0e5

#: A chamber pressure above this many times the relief (or supply) pressure is reported: a load
#: or a closing valve can push a chamber above supply, but not this far in a real circuit.
OVERPRESSURE_FACTOR = 1.5

#: The causes, in the order their warnings are issued.
CAUSES = ("cavitation", "overpressure", "supply_sag", "end_stop", "dead_point", "joint_limit")

#: A joint is reported past its URDF limit when it is further out than this fraction of its range (at least
#: :data:`~hydropin.model.validation.LIMIT_TOLERANCE`): a joint parked on its stop (a closed gripper) sags a few
#: µrad past it under gravity or the limit's penalty torque, which no real stop notices.
JOINT_LIMIT_SLACK = 1e-4

#: With a pump supply, a supply pressure below this fraction of its nominal value is reported.
SUPPLY_SAG_FACTOR = 0.5


@dataclass(frozen=True)
class Finding:
    """The first violation of one cause in one run.

    Attributes
    ----------
    cause : str
        One of :data:`CAUSES`.
    time : float [s]
        First output time at which it happens.
    where : str
        The cylinder or joint, e.g. ``"cylinder 'cyl1'"``.
    message : str
        The whole warning text: what, when, the value, what it means and what to do.
    """

    cause: str
    time: float
    where: str
    message: str


@dataclass(frozen=True)
class Limits:
    """The thresholds of every check of one design (the warnings here, the design constraints).

    Attributes
    ----------
    vapour : float [Pa]
        :func:`vapour_threshold`: a chamber below it cavitates.
    relief : float or None [Pa]
        :data:`OVERPRESSURE_FACTOR` x the relief pressure; None without a relief valve (then the
        limit follows the supply pressure, :meth:`overpressure`).
    supply_pressure : float [Pa]
        The nominal supply pressure.
    supply_sag : float or None [Pa]
        :data:`SUPPLY_SAG_FACTOR` x the nominal supply pressure with a pump supply, else None.
    half_stroke : (m,) array [m]
        L/2: a piston at ``|x| >= L/2`` is on its end stop.
    q_low, q_high : (nq,) arrays [rad or m]
        The URDF position limits widened by :data:`JOINT_LIMIT_SLACK` of the range (at least
        :data:`~hydropin.model.validation.LIMIT_TOLERANCE`); ±inf for unlimited joints.
    limited : (nq,) bool array
        The entries with limits.
    """

    vapour: float
    relief: float | None
    supply_pressure: float
    supply_sag: float | None
    half_stroke: np.ndarray
    q_low: np.ndarray
    q_high: np.ndarray
    limited: np.ndarray

    def overpressure(self, supply: float | None = None) -> float:
        """The chamber pressure above which a run is reported [Pa]: :data:`OVERPRESSURE_FACTOR` x the relief
        pressure, else x ``supply`` (default the nominal supply pressure)."""
        if self.relief is not None:
            return self.relief
        return OVERPRESSURE_FACTOR * (self.supply_pressure if supply is None else supply)


def limits(robot) -> Limits:
    """The :class:`Limits` of ``robot``: computed once per model, fluid and strokes (what they read), so the
    design variants of a sweep that move pins only share one."""
    return model_memo(robot, ("validity_limits", robot.fluid, robot.params.stroke.tobytes()), lambda: _limits(robot))


def _limits(robot) -> Limits:
    fl, model = robot.fluid, robot.model
    relief = getattr(fl, "relief_pressure", None)
    lower, upper = np.asarray(model.lowerPositionLimit, float), np.asarray(model.upperPositionLimit, float)
    free = unlimited_mask(lower, upper)
    span = np.abs(np.where(free, 0.0, upper) - np.where(free, 0.0, lower))
    tol = np.maximum(LIMIT_TOLERANCE * np.maximum(1.0, span), JOINT_LIMIT_SLACK * span)
    arrays = (0.5 * np.asarray(robot.params.stroke, float), np.where(free, -np.inf, lower - tol),
              np.where(free, np.inf, upper + tol), ~free)
    for a in arrays:
        a.flags.writeable = False
    return Limits(vapour_threshold(fl), None if relief is None else OVERPRESSURE_FACTOR * float(relief),
                  fl.supply_pressure, SUPPLY_SAG_FACTOR * fl.supply_pressure if getattr(fl, "pump", False) else None,
                  *arrays)


def dominant_joints(G0: np.ndarray) -> np.ndarray:
    """Each cylinder's dominant joint (m,): the v entry of the largest ``|G[i, j]|`` in ``G0`` (m, nv), the
    moment arms at the first sample (the first one on ties). A dead point is a sign change of that arm."""
    return np.argmax(np.abs(G0), axis=1)


def _joint_name(model, index: int) -> str:
    """Name of the joint owning q entry ``index`` (``model.idx_qs``; a continuous joint or a floating
    base has more q entries than v entries, see :func:`_velocity_joint`)."""
    return next((model.names[j] for j in range(1, model.njoints)
                 if model.idx_qs[j] <= index < model.idx_qs[j] + model.nqs[j]), str(index))


def _velocity_joint(model, index: int) -> int:
    """Id of the joint owning v entry ``index`` (``model.idx_vs``), 0 if none."""
    return next((j for j in range(1, model.njoints) if model.idx_vs[j] <= index < model.idx_vs[j] + model.nvs[j]), 0)


def _first(mask: np.ndarray) -> tuple[int, int] | None:
    """(sample, column) of the earliest True of an (N, k) mask (lowest column on ties), or None."""
    hit = mask.any(axis=0)
    if not hit.any():
        return None
    rows = np.where(hit, mask.argmax(axis=0), mask.shape[0])
    col = int(np.argmin(rows))
    return int(rows[col]), col


def _others(names: list[str], mask: np.ndarray, col: int) -> str:
    """'' or ' (also [...])': the names of the other columns of an (N, k) mask with a True."""
    more = [names[k] for k in np.flatnonzero(mask.any(axis=0)) if k != col]
    return f" (also {more})" if more else ""


def vapour_threshold(fluid) -> float:
    """The chamber pressure [Pa] below which a chamber counts as cavitating: :data:`VAPOUR_PRESSURE`
    without a cavitation model; with one (``vapour_pressure``), three transition widths above p_v
    (the modelled pressure never passes p_v, and a chamber that close to it is cavitating)."""
    vapour = getattr(fluid, "vapour_pressure", None)
    return VAPOUR_PRESSURE if vapour is None else float(vapour) + 3.0 * float(fluid.cavitation_width)


def _pressure_findings(robot, t, p_cap, p_head, p_supply) -> list[Finding]:
    fl, lim = robot.fluid, limits(robot)
    modelled = getattr(fl, "vapour_pressure", None) is not None
    vapour = lim.vapour
    limit = lim.overpressure(None if p_supply is None else float(np.max(p_supply)))
    of = f"{OVERPRESSURE_FACTOR:g} x the {'relief' if lim.relief is not None else 'supply'} pressure"
    out = []
    if p_cap.size == 0:   # no cylinders (a bare rigid-body model on the reference engine)
        return out
    lo, hi = min(p_cap.min(), p_head.min()), max(p_cap.max(), p_head.max())
    for cause, bad, text in (
        ("cavitation", (lambda p: p < vapour) if lo < vapour else None,
         (f"has reached the vapour pressure: it is below p_v + 3 w = {vapour:.4g} Pa (`vapour_pressure` "
          f"{fl.vapour_pressure:.4g} Pa, `cavitation_width` {fl.cavitation_width:.4g} Pa), where the model "
          "softens the oil: the chamber cavitates. The model "
          "keeps the oil mass exact and holds the pressure there, but a real circuit would see vapour and "
          "air release, noise and wear, and a delayed pressure build-up. Slow the motion (smaller valve input), "
          "raise the tank pressure or make the load lighter.") if modelled else
         (f"is below the vapour pressure {vapour:.4g} Pa: real oil cavitates there, but the model's oil "
          "keeps pulling (negative pressures), so the motion after this time is not physical. Set the "
          "fluid's `vapour_pressure` to model cavitation, or slow the motion (smaller valve input), raise "
          "the tank pressure or make the load lighter.")),
        ("overpressure", (lambda p: p > limit) if hi > limit else None,
         f"is above {of} ({limit:.4g} Pa): a real circuit's relief valve or hoses would not hold it. "
         "Reduce the load or the speed that drives it (an inertial load braked by a closing valve), or "
         "use larger cylinders."),
    ):
        if bad is None:   # the common case: one min and max above decide it
            continue
        cap, head = bad(p_cap), bad(p_head)
        mask = cap | head
        k, i = _first(mask)
        side, val = ("p_cap", p_cap[k, i]) if cap[k, i] else ("p_head", p_head[k, i])
        where = f"cylinder '{robot.cylinder_names[i]}'"
        out.append(Finding(cause, float(t[k]), where,
                           f"{where}: `{side}` = {val:.4g} Pa at t = {t[k]:.6g} s "
                           f"{text}{_others(robot.cylinder_names, mask, i)}"))
    return out


def _supply_finding(robot, t, p_supply) -> Finding | None:
    """A pump supply sagging below :data:`SUPPLY_SAG_FACTOR` of its nominal pressure."""
    fl, low = robot.fluid, limits(robot).supply_sag
    if p_supply is None or low is None:
        return None
    p_supply = np.asarray(p_supply, dtype=float)
    bad = np.flatnonzero(p_supply < low)
    if not bad.size:
        return None
    k = int(bad[0])
    return Finding("supply_sag", float(t[k]), "the supply",
                   f"the supply pressure falls to {p_supply[k]:.4g} Pa at t = {t[k]:.6g} s, below "
                   f"{SUPPLY_SAG_FACTOR:g} x its nominal {fl.supply_pressure:.4g} Pa (lowest {p_supply.min():.4g} Pa): "
                   f"the valves draw more than the pump's {fl.pump_flow:.4g} m³/s. Use a larger pump "
                   "(`pump_flow`), an accumulator (`accumulator_volume`), or slower motions.")


def _end_stop_finding(robot, t, x) -> Finding | None:
    half = limits(robot).half_stroke
    mask = np.abs(x) >= half
    hit = _first(mask)
    if hit is None:
        return None
    k, i = hit
    where = f"cylinder '{robot.cylinder_names[i]}'"
    worst = float(np.max(np.abs(x[:, i])))
    over = np.maximum(np.abs(x[:, i]) - half[i], 0.0)
    peak = float(robot.params.end_stop_stiffness[i] * over.max())   # its spring part
    return Finding("end_stop", float(t[k]), where,
                   f"{where}: the piston reaches its end stop at t = {t[k]:.6g} s: x = {x[k, i]:+.4g} m, "
                   f"|x| >= L/2 = {half[i]:.4g} m (farthest |x| = {worst:.4g} m, peak stop force "
                   f"{peak:.4g} N). From then on the motion is set by the end stop (`end_stop_stiffness`, "
                   "`end_stop_damping`), not the valve; a real cylinder without end cushioning takes the "
                   "impact in its end cap. Reduce the input amplitude or duration, start nearer mid-stroke, "
                   "or give the cylinder a longer stroke."
                   f"{_others(robot.cylinder_names, mask, i)}")


def _dead_point_finding(robot, t, G) -> Finding | None:
    """A sign change of each cylinder's dominant moment arm G[:, i, j_i] (j_i fixed at the first sample)."""
    m = robot.m
    if m == 0 or G.shape[0] < 2 or G.shape[2] == 0:
        return None
    dom = dominant_joints(G[0])                                  # (m,) dominant joint per cylinder
    g = G[:, np.arange(m), dom]                                  # (N, m) dominant moment arms
    s = np.sign(g)
    # Reference sign: the first nonzero sample's (a run starting exactly at a dead point still counts
    # a later change of side).
    ref = s[np.argmax(s != 0, axis=0), np.arange(m)]
    mask = (s * ref < 0) & (ref != 0)
    hit = _first(mask)
    if hit is None:
        return None
    k, i = hit
    j = int(dom[i])
    model = robot.model
    jid = _velocity_joint(model, j)
    joint = model.names[jid] if jid else str(j)
    kind = getattr(joint_kind(model.joints[jid]), "kind", "") if jid else ""
    # prismatic joints and a free-flyer's three linear velocities (the first three of its six) are lengths
    linear = kind == "prismatic" or (kind == "free" and j - model.idx_vs[jid] < 3)
    unit = "m/m" if linear else "m/rad"
    where = f"cylinder '{robot.cylinder_names[i]}'"
    return Finding("dead_point", float(t[k]), where,
                   f"{where}: passes a dead point at t = {t[k]:.6g} s: its moment arm about joint '{joint}' "
                   f"changes sign ({g[k - 1, i]:+.4g} -> {g[k, i]:+.4g} {unit}). At the dead point the cylinder "
                   "cannot move the joint and the pressures needed to hold it grow without bound; past it the "
                   "cylinder pushes the other way. Move the attachment points or keep the motion away from "
                   f"this posture.{_others(robot.cylinder_names, mask, i)}")


def _joint_limit_finding(robot, t, q) -> Finding | None:
    model, lim = robot.model, limits(robot)
    lower, upper = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    mask = (q < lim.q_low) | (q > lim.q_high)
    hit = _first(mask)
    if hit is None:
        return None
    k, i = hit
    names = [_joint_name(model, c) for c in range(model.nq)]
    where = f"joint '{names[i]}'"
    from hydropin.physics.plant.elements import elements_of
    from hydropin.physics.plant.environment import JointLimits

    limited = any(isinstance(e, JointLimits) and e.enabled for e in elements_of(robot))
    held = ("the model's limit torque holds it there (hydropin.environment.JointLimits), the real robot's joint "
            "stop would take that load" if limited else "nothing in the model stops it there (only the cylinders' "
            "strokes do), so the real robot would hit its joint stop")
    return Finding("joint_limit", float(t[k]), where,
                   f"{where}: q = {q[k, i]:.6g} rad or m at t = {t[k]:.6g} s is outside its URDF limits "
                   f"[{lower[i]:.6g}, {upper[i]:.6g}]; {held}. Reduce the motion "
                   f"or fix the limits in the URDF.{_others(names, mask, i)}")


def find_problems(robot, t, q, x, p_cap, p_head, *, G=None, p_supply=None) -> list[Finding]:
    """The first violation of each cause in a run's samples (no warning issued).

    Parameters
    ----------
    robot : Robot
    t : (N,) array [s]
    q : (N, nq) array [rad or m]
    x : (N, m) array [m]
        Piston displacements from mid-stroke.
    p_cap, p_head : (N, m) arrays [Pa]
    G : (N, m, nv) array [m/rad or m/m], optional
        Moment arms ∂l/∂q at the samples; computed from ``q`` when not given.
    p_supply : (N,) array [Pa], optional
        Supply pressure at the samples (the overpressure threshold uses its maximum).

    Returns
    -------
    list of Finding
        At most one per cause, in :data:`CAUSES` order.
    """
    t = np.asarray(t, dtype=float)
    q, x = np.asarray(q, dtype=float), np.asarray(x, dtype=float)
    if t.size == 0:
        return []
    if G is None:
        G = batch_kinematics(robot).cylinders(q, robot.params)[1]
    found = _pressure_findings(robot, t, np.asarray(p_cap, float), np.asarray(p_head, float), p_supply)
    found += [f for f in (_supply_finding(robot, t, p_supply), _end_stop_finding(robot, t, x),
                          _dead_point_finding(robot, t, np.asarray(G, float)), _joint_limit_finding(robot, t, q))
              if f is not None]
    return found


def _check_plan(robot) -> dict:
    """The thresholds of :func:`summary_causes` for one design, row by row of a summary table
    (computed once, kept with the design): a row's minimum below ``lo`` or maximum above ``hi``
    shows the row's cause."""
    m, nq, nv, lim = robot.m, robot.nq, robot.nv, limits(robot)
    half = lim.half_stroke
    x0, p0, s0 = nq, nq + m, nq + 3 * m
    rows = s0 + 1
    lo, hi = np.full(rows, -np.inf), np.full(rows, np.inf)
    cause_lo, cause_hi = np.zeros(rows, dtype=int), np.zeros(rows, dtype=int)
    lo[:x0], hi[:x0] = lim.q_low, lim.q_high
    cause_lo[:x0] = cause_hi[:x0] = CAUSES.index("joint_limit")
    # |x| >= L/2 as strict comparisons: x > the float below L/2, or x < the float above -L/2
    lo[x0:p0], hi[x0:p0] = np.nextafter(-half, np.inf), np.nextafter(half, -np.inf)
    cause_lo[x0:p0] = cause_hi[x0:p0] = CAUSES.index("end_stop")
    lo[p0:s0], cause_lo[p0:s0] = lim.vapour, CAUSES.index("cavitation")
    if lim.relief is not None:   # else 1.5 x the largest supply sample, known after the run
        hi[p0:s0], cause_hi[p0:s0] = lim.relief, CAUSES.index("overpressure")
    if lim.supply_sag is not None:
        lo[s0], cause_lo[s0] = lim.supply_sag, CAUSES.index("supply_sag")
    relief = lim.relief is not None
    head = {"rows": rows, "p0": p0, "s0": s0, "g0": s0 + 1, "m": m, "nv": nv,
            "overpressure_factor": 0.0 if relief else OVERPRESSURE_FACTOR,
            "overpressure_cause": CAUSES.index("overpressure"), "dead_point_cause": CAUSES.index("dead_point")}
    vector = np.concatenate([[float(head[k]) for k in CHECK_HEAD],
                             np.column_stack([lo, hi, cause_lo, cause_hi]).ravel()])
    vector.flags.writeable = False
    return {"lo": lo, "hi": hi, "cause_lo": cause_lo, "cause_hi": cause_hi, "relief": relief,
            "rows": (p0, s0, s0 + 1), "nv": nv, "dom": np.arange(m),
            # the same limits as Python numbers, for summary_causes
            "limits": list(zip(lo.tolist(), hi.tolist(), cause_lo.tolist(), cause_hi.tolist())),
            # and as the compiled loop reads them (hydropin.engines.abi.CHECK_HEAD, then the rows)
            "vector": vector}


def check_vector(robot) -> np.ndarray | None:
    """The thresholds of :func:`summary_causes` as the compiled loop compares a summary with them
    (``hp_causes``; layout :data:`hydropin.engines.abi.CHECK_HEAD`, then one row of (lo, hi, cause_lo, cause_hi)
    per bounded summary row), read-only; None for a robot without cylinders (nothing to check)."""
    return check_plan(robot)["vector"] if robot.m else None


def causes_of(bits: int) -> list[str]:
    """The cause names of a bit set of :attr:`hydropin.engines.base.Stats.causes`, in :data:`CAUSES` order."""
    return [c for k, c in enumerate(CAUSES) if bits >> k & 1]


def check_plan(robot) -> dict:
    """The thresholds :func:`summary_causes` compares a summary with (shared by the designs with the same model,
    fluid and strokes); a caller that checks many runs of one robot may keep it and pass it on."""
    return model_memo(robot, ("check_plan", robot.fluid, robot.params.stroke.tobytes()), lambda: _check_plan(robot))


def summary_causes(robot, summary, plan: dict | None = None) -> list[str]:
    """The causes a run's :class:`~hydropin.results.summary.Summary` (check level or more) may show, in microseconds.

    Exactly the tests of :func:`find_problems` on the extremes of the same samples, so an empty
    list means :func:`find_problems` finds nothing; a cause listed here is then looked up sample by
    sample for its message. (A dead point is listed whenever the first sample's dominant moment arm
    is exactly zero: there the sample test decides.) ``summary`` may also be its (W, K) table; ``plan`` is
    :func:`check_plan` of the robot (looked up when None).
    """
    m = robot.m
    if m == 0:
        return []
    if plan is None:   # it reads the limits and the sizes only: shared like them (:func:`limits`)
        plan = check_plan(robot)
    tab = summary if isinstance(summary, np.ndarray) else summary.table
    p0, s0, g0 = plan["rows"]
    nv = plan["nv"]
    # In Python floats: a few dozen numbers, where each numpy call would cost more than the comparison
    # (this runs after every run). The table comes from a finished run (finite), so max() and the
    # comparisons are numpy's.
    rows = tab[:g0 + m * nv, :4].tolist()     # first, last, min, max of each watched entry
    found = set()
    for (_, _, low, high), (lo, hi, cause_lo, cause_hi) in zip(rows, plan["limits"]):
        if low < lo:
            found.add(cause_lo)
        if high > hi:
            found.add(cause_hi)
    # Without a relief valve: overpressure against 1.5 x the largest supply sample (as find_problems
    # reads traj.p_supply).
    if not plan["relief"] and max(r[3] for r in rows[p0:s0]) > OVERPRESSURE_FACTOR * rows[s0][3]:
        found.add(CAUSES.index("overpressure"))
    if nv and _dead_point_possible(rows[g0:], m, nv):
        found.add(CAUSES.index("dead_point"))
    return [CAUSES[i] for i in sorted(found)]


def _dead_point_possible(rows: list, m: int, nv: int) -> bool:
    """Whether a cylinder's dominant moment arm (the largest |G[i, j]| of the first sample) is zero
    there or changes sign over the run: ``rows`` are the summary rows of G as lists, column-major
    (entry G[i, j] at ``j m + i``), with the first sample, the minimum and the maximum at 0, 2 and 3
    (in Python numbers: this runs after every run); the dominant entry as :func:`dominant_joints` picks it.
    """
    for i in range(m):
        k = max(range(i, m * nv, m), key=lambda r: abs(rows[r][0]))   # the first largest, as argmax picks
        f = rows[k][0]
        if f == 0.0 or (f > 0.0 and rows[k][2] < 0.0) or (f < 0.0 and rows[k][3] > 0.0):
            return True
    return False


def _issue(messages: list[str], warn: bool) -> list[str]:
    if warn:
        for msg in messages:
            _warn(msg)
    return messages


def check_trajectory(robot, traj, *, warn: bool = True, G=None) -> list[str]:
    """Check a finished run and issue one :class:`~hydropin.errors.HydropinWarning` per cause.

    Parameters
    ----------
    robot : Robot
        The robot (design) that produced ``traj``.
    traj : Trajectory
        Uses ``t``, ``q``, ``x``, ``p_cap``, ``p_head`` (and ``p_supply`` if it has one).
    warn : bool
        Issue the warnings (attributed to the first line outside hydropin); with False only
        return their texts.
    G : (N, m, nv) array [m/rad or m/m], optional
        The moment arms at the samples if already known (the compiled engine's derived
        quantities include them); else computed from ``traj.q``.

    Returns
    -------
    list of str
        The warning texts, one per cause found (empty for a run inside the model's range).
    """
    found = find_problems(robot, traj.t, traj.q, traj.x, traj.p_cap, traj.p_head, G=G,
                          p_supply=getattr(traj, "p_supply", None))
    return _issue([f"robot '{robot.name}': {f.message}" for f in found], warn)


def states_problems(robot, rep, t, X, *, kin=None, frames=None, p_supply=None) -> list[Finding]:
    """:func:`find_problems` from raw states of a representation (no Trajectory needed).

    Parameters
    ----------
    robot : Robot
    rep : Representation
        The states' representation, bound to ``robot``.
    t : (N,) array [s]
    X : (N, nx) array
        ``[q, v, h1, h2]`` of ``rep``.
    kin : BatchKinematics, optional
        Reused across the designs of one topology.
    frames : (list, list), optional
        ``kin.placements(X[:, :nq])`` if already computed.
    p_supply : (N,) array [Pa], optional
    """
    kin = batch_kinematics(robot) if kin is None else kin
    nq, nv, m = robot.nq, robot.nv, robot.m
    X = np.asarray(X, dtype=float)
    Q = X[:, :nq]
    params = robot.params
    L, G = kin.cylinders(Q, params, frames=frames)
    x = L - params.mid_length
    # The single-source hydraulics on (N, m) arrays.
    vc, vh = hydraulics.volumes(NUMPY, params, x)
    pc, ph = rep.pressures(NUMPY, vc, vh, X[:, nq + nv:nq + nv + m], X[:, nq + nv + m:nq + nv + 2 * m])
    if p_supply is None and robot.circuit.pump:   # the supply state is the last one
        p_supply = np.asarray(rep.supply_pressure(NUMPY, X[:, -1]), dtype=float)
    return find_problems(robot, t, Q, x, np.asarray(pc, float), np.asarray(ph, float), G=G, p_supply=p_supply)


def check_states(robot, rep, t, X, *, warn: bool = True) -> list[str]:
    """:func:`check_trajectory` for raw states ``X (N, nx)`` of ``rep`` at times ``t (N,)`` [s]."""
    return _issue([f"robot '{robot.name}': {f.message}" for f in states_problems(robot, rep, t, X)], warn)


def check_batch(result, *, warn: bool = True) -> list[str]:
    """Check every finished design of a batch; one :class:`~hydropin.errors.HydropinWarning` per cause.

    Each warning says how many designs show the cause and gives the first such design's index and
    its single-run text. Failed designs (status != 0) are not checked. With the loop's reductions
    (``result.summary_table``) only the designs they flag are looked at sample by sample; a batch
    that kept no states (``keep="summary"``) reruns the first flagged design of each cause for its
    message.

    Parameters
    ----------
    result : BatchResult
    warn : bool
        As :func:`check_trajectory`.

    Returns
    -------
    list of str
        The warning texts, one per cause found.
    """
    if not len(result):
        return []
    good = [int(b) for b in np.flatnonzero(result.ok) if not (result.failures and result.failures[b] is not None)]
    has_states = result.states.shape[1] > 0
    tab = result.summary_table
    if tab is not None:   # the tables themselves: no Summary object per design (what result.summaries makes)
        flagged = {b: summary_causes(result.robots[b], tab[b]) for b in good if np.isfinite(tab[b, 0, 0])}
    else:
        flagged = {b: list(CAUSES) for b in good}
    first: dict[str, tuple[int, Finding]] = {}
    count = dict.fromkeys(CAUSES, 0)
    if has_states:
        looked = [b for b in good if flagged.get(b)]
        for b, found in _states_findings(result, looked):
            for f in found:
                count[f.cause] += 1
                first.setdefault(f.cause, (b, f))
    else:
        for b in good:
            for cause in flagged.get(b, ()):
                count[cause] += 1
        for cause in CAUSES:
            # The first flagged design whose samples confirm the cause gives the message; a design
            # they do not confirm (the conservative dead-point flag of an exactly zero first moment
            # arm) is not counted.
            for b in (b for b in good if cause in flagged.get(b, ())):
                found = [f for f in result.rerun_findings(b) if f.cause == cause]
                if found:
                    first[cause] = (b, found[0])
                    break
                count[cause] -= 1
    messages = [f"batch of {len(result)} designs ({len(good)} finished): {count[c]} of them show '{c}'; first "
                f"design {first[c][0]} ('{result.robots[first[c][0]].name}'): {first[c][1].message}"
                for c in CAUSES if c in first]
    return _issue(messages, warn)


def _states_findings(result, designs: list[int]):
    """(design, findings) for the given designs of a batch with states, sharing the kinematics."""
    if not designs:
        return []
    kin = batch_kinematics(result.robots[0])   # one topology for the batch; params vary per design
    p_supply = getattr(result, "p_supply", None)
    n, nq = result.t.shape[0], result.robots[0].nq
    # The joint frames of all designs in one call (they share the model; only the pin points differ).
    R, org = kin.placements(result.states[designs, :, :nq].reshape(-1, nq))
    out = []
    for k, b in enumerate(designs):
        frames = ([r[k * n:(k + 1) * n] for r in R], [o[k * n:(k + 1) * n] for o in org])
        ps = None if p_supply is None else np.asarray(p_supply)
        ps = ps[b] if ps is not None and ps.ndim == 2 else ps     # (B, N) per design or (N,) shared
        out.append((b, states_problems(result.robots[b], result._rep(b), result.t, result.states[b], kin=kin,
                                       frames=frames, p_supply=ps)))
    return out
