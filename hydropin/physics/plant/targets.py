"""Targets of a controller: what each controlled channel should follow, with its rate for feed-forward.

Step of the data flow: *inputs*. A target becomes an :class:`hydropin.inputs.Input` of ``2n``
columns (the n channel targets, then their rates), so both engines evaluate it exactly as they
evaluate valve inputs (the compiled C loop in ``hp_input``). Channels are joints [rad or m],
cylinder piston positions from mid-stroke [m], cylinder forces [N] or joint torques [N·m],
depending on the controller (:mod:`hydropin.control`).

``start=None`` (step, minimum jerk, sine offset) means "where the channel is at the initial state",
resolved by :func:`hydropin.simulation.simulate` from ``x0``.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np

from hydropin.errors import SimulationError
from hydropin.physics.inputs import Input, MinimumJerk, Sampled, Sine

__all__ = ["Target", "step", "minimum_jerk", "sine", "sampled", "constant", "from_trajectory", "stack_inputs"]


def _not_text(value, name: str, what: str) -> None:
    """Refuse text and booleans given as numbers (``float("0.3")`` and ``float(True)`` would pass)."""
    kind = np.asarray(value, dtype=object if isinstance(value, (list, tuple)) else None).dtype.kind
    items = np.asarray(value, dtype=object).ravel().tolist() if kind == "O" else []
    if kind in "bUS" or any(isinstance(v, (str, bytes, bool, np.bool_)) for v in items):
        raise SimulationError(f"target {what}: `{name}` must be numbers (not text or booleans), got {value!r:.80}.")


def _numbers(value, name: str, what: str) -> np.ndarray:
    _not_text(value, name, what)
    try:
        a = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError):
        a = np.full(1, np.nan)
    if a.ndim != 1 or not np.all(np.isfinite(a)):
        raise SimulationError(f"target {what}: `{name}` must be a finite number or one per channel, got {value!r}.")
    return a


class Target:
    """A target law for n channels; :meth:`as_input` gives the engines' ``2n``-column input.

    Attributes
    ----------
    kind : str
    """

    def __init__(self, kind: str, build, n: int | None = None) -> None:
        self.kind, self._build, self._n = kind, build, n

    def as_input(self, n: int, start: np.ndarray | None = None, *, space: str = "joint",
                 channels: list | None = None) -> Input:
        """The ``2n``-column input (targets, then rates) for ``n`` channels starting at ``start`` (n,)."""
        if self._n is not None and self._n not in (1, n):
            raise SimulationError(f"target {self.kind}: it has {self._n} channels, the controller {n}; give one value "
                                  "per controlled channel (or one shared value).")
        inp = self._build(n, None if start is None else np.broadcast_to(np.asarray(start, float), (n,)), space,
                          channels)
        return inp.check(2 * n)

    def _renamed(self, kind: str) -> "Target":
        self.kind = kind
        return self

    def __repr__(self) -> str:
        return f"Target({self.kind})"


def _width(*arrays) -> int | None:
    sizes = {a.size for a in arrays if a.size != 1}
    if len(sizes) > 1:
        raise SimulationError(f"target: per-channel values of different lengths {sorted(sizes)}.")
    return sizes.pop() if sizes else None


def minimum_jerk(final, duration: float, t0: float = 0.0, start=None) -> Target:
    """Point-to-point minimum-jerk move from ``start`` (default: the initial state) to ``final``,
    beginning at ``t0`` [s] and lasting ``duration`` [s] (0: a step)."""
    fin = _numbers(final, "final", "minimum_jerk")
    T = _numbers(duration, "duration", "minimum_jerk")
    t0a = _numbers(t0, "t0", "minimum_jerk")
    if np.any(T < 0):
        raise SimulationError(f"target minimum_jerk: `duration` must be >= 0 s, got {duration!r}.")
    st = None if start is None else _numbers(start, "start", "minimum_jerk")
    return Target("minimum_jerk", partial(_minimum_jerk_input, fin, T, t0a, st),
                  _width(fin, T, t0a, *(() if st is None else (st,))))


# The builders are module-level functions bound with functools.partial: a Target (and the robot whose
# controller holds it) pickles, so batches run on process pools and dask workers.
def _minimum_jerk_input(fin, T, t0a, st, n, start_state, space, channels) -> Input:
    s0 = st if st is not None else start_state
    if s0 is None:
        raise SimulationError("target: `start` is needed (no initial state to start from).")
    return MinimumJerk(np.broadcast_to(s0, (n,)).copy(), np.broadcast_to(fin, (n,)).copy(),
                       np.broadcast_to(t0a, (n,)).copy(), np.broadcast_to(T, (n,)).copy())


def step(final, t0: float = 0.0, start=None) -> Target:
    """A step from ``start`` (default: the initial state) to ``final`` at ``t0`` [s]; its rate is 0."""
    return minimum_jerk(final, 0.0, t0, start)._renamed("step")


def constant(value) -> Target:
    """A constant target (a set point held from t = 0)."""
    return minimum_jerk(value, 0.0, 0.0, value)._renamed("constant")


def sine(amplitude, frequency, *, phase=0.0, offset=None) -> Target:
    """``r = offset + A sin(2π f t + φ)`` with its exact rate; ``offset=None``: the initial state."""
    A = _numbers(amplitude, "amplitude", "sine")
    f = _numbers(frequency, "frequency", "sine")
    ph = _numbers(phase, "phase", "sine")
    off = None if offset is None else _numbers(offset, "offset", "sine")
    return Target("sine", partial(_sine_input, A, f, ph, off), _width(A, f, ph, *(() if off is None else (off,))))


def _sine_input(A, f, ph, off, n, start_state, space, channels) -> Input:
    o = off if off is not None else start_state
    if o is None:
        raise SimulationError("target sine: `offset` is needed (no initial state to start from).")
    a, fr, p, o = (np.broadcast_to(x, (n,)) for x in (A, f, ph, o))
    w = 2.0 * np.pi * fr
    return Sine(np.concatenate([a, a * w]), np.concatenate([fr, fr]), np.concatenate([p, p + 0.5 * np.pi]),
                np.concatenate([o, np.zeros(n)]))


def sampled(t, values, rates=None) -> Target:
    """Samples ``values`` (K,) or (K, n) at times ``t`` (K,) [s], interpolated linearly; the
    feed-forward rate is ``rates`` if given, else the samples' central differences (np.gradient),
    also interpolated linearly. The samples must begin at or before t = 0 (the run's start); the last
    value is held after them."""
    for name, value in (("t", t), ("values", values), ("rates", rates)):
        if value is not None:
            _not_text(value, name, "sampled")
    t = np.asarray(t, dtype=float)
    y = np.asarray(values, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if t.ndim != 1 or t.size < 2 or y.shape[0] != t.size or not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise SimulationError(f"target sampled: `t` (K >= 2 finite times) and `values` (K,) or (K, n) finite, got "
                              f"shapes {t.shape} and {np.shape(values)}.")
    if np.any(np.diff(t) <= 0):
        raise SimulationError("target sampled: `t` must be strictly increasing.")
    if t[0] > 0:
        # a run starts at t = 0: before the first sample the target would be the first value held, a jump
        # from wherever the channel starts that the samples never asked for
        raise SimulationError(f"target sampled: the first sample is at t = {t[0]:.6g} s, after the run's start; "
                              "give a sample at t = 0 (e.g. the start posture), or shift the times.")
    if rates is None:
        d = np.gradient(y, t, axis=0)
    else:
        d = np.asarray(rates, dtype=float).reshape(y.shape)
        if not np.all(np.isfinite(d)):
            raise SimulationError("target sampled: `rates` must be finite.")

    return Target("sampled", partial(_sampled_input, t, y, d), y.shape[1])


def _sampled_input(t, y, d, n, start_state, space, channels) -> Input:
    if y.shape[1] not in (1, n):
        raise SimulationError(f"target sampled: {y.shape[1]} columns for {n} channels.")
    yy, dd = np.broadcast_to(y, (t.size, n)), np.broadcast_to(d, (t.size, n))
    return Sampled(t, np.hstack([yy, dd]))


def from_trajectory(traj: Any, quantity: str | None = None) -> Target:
    """Follow a recorded :class:`~hydropin.results.trajectory.Trajectory`: its joint positions and velocities
    (joint-space controllers), piston positions and velocities (cylinder space) or forces, chosen by the
    controller's space unless ``quantity`` ("q", "x", "force") is given."""
    t = np.asarray(traj.t, dtype=float)
    data = {k: np.asarray(getattr(traj, k)) for k in ("q", "v", "x", "xdot", "force", "tau")}   # not the trajectory
    return Target("trajectory", partial(_trajectory_input, t, data, quantity))


def _trajectory_input(t, data, quantity, n, start_state, space, channels) -> Input:
    what = quantity or {"joint": "q", "cylinder": "x", "force": "force", "torque": "tau"}[space]
    # channels: the controller's indices into q ("q") and into v or the cylinders ("v")
    sel_q = slice(None) if channels is None else channels["q"]
    sel = slice(None) if channels is None else channels["v"]
    if what == "q":
        y, d = data["q"][:, sel_q], data["v"][:, sel]
    elif what == "x":
        y, d = data["x"][:, sel], data["xdot"][:, sel]
    elif what in ("force", "tau"):
        y = data[what][:, sel]
        d = np.gradient(y, t, axis=0)
    else:
        raise SimulationError(f"target from_trajectory: unknown quantity {what!r}; use 'q', 'x' or 'force'.")
    if y.shape[1] != n:
        raise SimulationError(f"target from_trajectory: the trajectory has {y.shape[1]} '{what}' channels, "
                              f"the controller {n}.")
    return Sampled(t, np.hstack([y, d]))





def stack_inputs(a: Input, b: Input, na: int, nb: int) -> Input:
    """One input of ``[targets a (na), targets b (nb), rates a, rates b]`` from two target inputs
    ``[targets, rates]`` (a force loop with an outer position loop reads both). Both must be of the
    same law, or both sampled (resampled exactly on the union of their sample times)."""
    def order(cols_a, cols_b):
        return np.concatenate([cols_a[..., :na], cols_b[..., :nb], cols_a[..., na:], cols_b[..., nb:]], axis=-1)

    if isinstance(a, MinimumJerk) and isinstance(b, MinimumJerk):
        keys = ("start", "final", "t0", "duration")
        return MinimumJerk(*(np.concatenate([a._channel(k), b._channel(k)]) for k in keys)).check(2 * (na + nb))
    if isinstance(a, Sine) and isinstance(b, Sine):
        cols = [order(a._per_cylinder(a.params[k]), b._per_cylinder(b.params[k]))
                for k in ("amplitude", "frequency", "phase", "offset")]
        return Sine(*cols).check(2 * (na + nb))
    if isinstance(a, Sampled) and isinstance(b, Sampled) and not (a.hold or b.hold):
        t = np.union1d(a.t, b.t)     # linear interpolation on the union of breakpoints is exact
        return Sampled(t, order(a.values(t), b.values(t))).check(2 * (na + nb))
    raise SimulationError(f"a force loop's target ({a.kind}) and its outer position loop's target ({b.kind}) must be "
                          "of the same kind (both steps/minimum-jerk moves, both sines, or both sampled).")
