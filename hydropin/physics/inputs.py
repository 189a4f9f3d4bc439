"""Valve inputs u(t) [m of spool travel], one value per cylinder.

Every input is an :class:`Input` with a ``kind`` and plain-number ``params``. Its law is written
once, in :meth:`Input.evaluate` against an array namespace ``xp``: the reference engine calls it
with a time (``__call__(t, x) -> (m,)``), derived quantities with all output times at once
(:meth:`Input.values`), and the compiled engine's casadi fallback with a symbol
(:meth:`Input.expression`). The compiled C loop evaluates the same laws in ``hp_input`` of
``engines/c/hp_driver.c`` from :meth:`Input.encode`'s numbers (tested against :meth:`values`).
``None`` means valves closed. Any callable ``u(t)`` or ``u(t, x)`` (``x`` the state vector of
the simulation's representation) is accepted by the reference engine.

Inputs are value objects: hydropin never changes one. Binding it to a robot (:meth:`Input.bound`)
returns a checked copy with its own numbers, and :meth:`Input.value_key` compares inputs by kind
and numbers, so a kept set-up serves an equal input built afresh.
"""

from __future__ import annotations

import copy
import inspect
import math
from types import MappingProxyType
from typing import Any, Callable, Mapping

import numpy as np

from hydropin.errors import OptionError, SimulationError
from hydropin.physics.xp import NUMPY, casadi_namespace


def _numbers(value, key: str, kind: str, scalar: bool = False) -> None:
    """Check a finite scalar or 1-D array of floats, else a SimulationError naming the parameter."""
    if type(value) is float and math.isfinite(value):   # the common case, without numpy
        return
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise SimulationError(f"input {kind}: `{key}` must be a number or one number per cylinder, "
                              f"got {value!r}.") from None
    if arr.ndim > (0 if scalar else 1) or not np.all(np.isfinite(arr)):
        raise SimulationError(
            f"input {kind}: `{key}` must be a finite "
            f"{'number' if scalar else 'number or 1-D array (one per cylinder)'}, got {value!r}."
        )


def _number_key(v) -> Any:
    """A hashable, exact image of one input parameter by value: a nonzero float itself, any other number by its
    float bits, an array or a list by its shape and bytes (so an array changed in place gets a new key)."""
    if type(v) is float:
        return v if v else v.hex()    # a zero by its sign too
    if isinstance(v, (np.ndarray, list, tuple)):
        a = np.asarray(v, dtype=float)
        return (a.shape, a.tobytes())
    return float(v).hex()


def _own_copy(v) -> Any:
    """A bound input's own copy of a parameter: an array read-only, a list copied, a number as is."""
    if isinstance(v, np.ndarray):
        a = np.array(v, dtype=float)
        a.flags.writeable = False
        return a
    if isinstance(v, list):
        return list(v)
    return v


class Input:
    """Base class of the valve inputs: a value object of a ``kind`` and plain-number ``params``.

    Subclasses set ``kind``, ``code`` and ``params`` and implement :meth:`evaluate` and :meth:`encode`
    (or, for Python-only inputs, ``__call__``). An input object is never changed by hydropin: binding it
    to a robot's cylinder count (:meth:`bound`, which :meth:`check` and :func:`as_input` call) returns a
    checked copy with its own copy of the numbers, and equal inputs have equal :meth:`value_key`, so a
    set-up kept for one serves an equal input built afresh.
    """

    kind = "custom"
    #: Input kind of the compiled driver's ``hp_input`` (None: the compiled engine cannot run it).
    code: int | None = None
    #: Set by the classes whose numbers are all in ``params`` (their :meth:`value_key` is by value); a
    #: subclass of theirs that does not set it again may keep other state: it has no value key.
    _by_value = False

    def __init__(self) -> None:
        self._params: dict[str, Any] = {}
        self._m = 1
        self._bound = False
        self._memo: dict = {}

    @property
    def params(self) -> Mapping[str, Any]:
        """The law's numbers, read-only (build a new input for other numbers)."""
        return MappingProxyType(self._params)

    @params.setter
    def params(self, value: Mapping[str, Any]) -> None:
        self._params = dict(value)

    @property
    def m(self) -> int:
        """Number of cylinders the input is bound to (1 before :meth:`bound`)."""
        return self._m

    @property
    def is_bound(self) -> bool:
        """True for the checked copies :meth:`bound` returns."""
        return self._bound

    def evaluate(self, xp, t):
        """u at time ``t`` [s]: a number -> (m,), a column (N, 1) -> (N, m), or a casadi symbol -> SX (m, 1)."""
        raise NotImplementedError

    def encode(self, m: int) -> tuple[int, int, np.ndarray]:
        """``(code, n, data)`` for the compiled driver (layout: ``INPUT_KINDS`` of the compiled engine), of an
        input bound to ``m`` cylinders."""
        raise OptionError(
            f"engine='compiled' cannot evaluate a {self.kind!r} input (a Python callable u(t) would run per step); "
            "use hp.inputs.sine/step/sampled/piecewise_constant, or engine='reference' for arbitrary callables."
        )

    def value(self, t: float) -> np.ndarray:
        return np.asarray(self.evaluate(NUMPY, float(t)), dtype=float)

    def values(self, t) -> np.ndarray:
        """u at all times ``t`` (N,) at once, shape (N, m) [m]."""
        t = np.asarray(t, dtype=float).reshape(-1, 1)
        out = np.asarray(self.evaluate(NUMPY, t), dtype=float)
        return np.broadcast_to(out, (t.shape[0], max(self._m, out.shape[-1] if out.ndim else 1))).copy()

    def peak(self, duration: float) -> np.ndarray:
        """The largest |u| of each cylinder over [0, ``duration``] [m] (m,) or (1,): sampled on a 257-point
        grid and at the input's own sample times (a sine gives its exact peak)."""
        t = np.linspace(0.0, float(duration), 257)
        own = getattr(self, "t", None)
        if own is not None:
            t = np.union1d(t, np.clip(np.asarray(own, dtype=float), 0.0, float(duration)))
        return np.max(np.abs(self.values(t).reshape(t.size, -1)), axis=0)

    def expression(self, t):
        """u as a casadi SX (m, 1) expression of the time symbol ``t``."""
        return self.evaluate(casadi_namespace(), t)

    def __call__(self, t: float, x: np.ndarray | None = None) -> np.ndarray:
        return self.value(t)

    def _per_cylinder(self, value, m: int | None = None) -> np.ndarray:
        m = self._m if m is None else m
        arr = np.atleast_1d(np.asarray(value, dtype=float))
        # Before binding the cylinder count is unknown: keep per-cylinder values as given.
        return np.broadcast_to(arr, (m,)).copy() if arr.size in (1, m) else arr.copy()

    def _columns(self, *keys: str) -> tuple[np.ndarray, ...]:
        """``params[k]`` per cylinder, for ``keys``; kept by a bound input (the reference engine asks at every RHS)."""
        if not self._bound:
            return tuple(self._per_cylinder(self._params[k]) for k in keys)
        hit = self._memo.get(keys)
        if hit is None:
            hit = self._memo[keys] = tuple(self._per_cylinder(self._params[k]) for k in keys)
        return hit

    def value_key(self) -> tuple | None:
        """A hashable image of the input: its class, kind and numbers, by value (equal for an equal input
        built afresh, new after an in-place change of one of its arrays). None for a class that may keep
        state outside ``params`` (a user's subclass): such an input cannot be compared by value."""
        if type(self).__dict__.get("_by_value") is not True:
            return None
        params = self._params
        return (type(self), self.kind, *params, *map(_number_key, params.values()))

    def bound(self, m: int) -> "Input":
        """A checked copy for ``m`` cylinders (or channels), with its own read-only copy of the numbers: later
        changes to the caller's arrays do not reach it. Raises SimulationError naming a bad parameter."""
        if self._bound and self._m == m:
            return self
        new = copy.copy(self)
        new._params = {k: _own_copy(v) for k, v in self._params.items()}
        new._m, new._bound, new._memo = m, True, {}
        new._check(m)
        return new

    def check(self, m: int) -> "Input":
        """:meth:`bound`: validate against ``m`` cylinders; returns the bound copy (this input is not changed)."""
        return self.bound(m)

    def encoded(self, m: int) -> tuple[int, int, np.ndarray]:
        """:meth:`encode` of the input bound to ``m`` (read-only data), kept by the bound copy."""
        b = self.bound(m)
        hit = b._memo.get("encoded")
        if hit is None:
            kind, n, data = b.encode(m)
            data = np.ascontiguousarray(data, dtype=float)
            data.flags.writeable = False
            hit = b._memo["encoded"] = (kind, n, data)
        return hit

    def snapshot(self) -> "Input":
        """An input whose numbers later changes to the caller's arrays do not reach: a bound input itself, else a
        copy with its own arrays."""
        if self._bound:
            return self
        new = copy.copy(self)
        new._params = {k: _own_copy(v) for k, v in self._params.items()}
        new._memo = {}
        return new

    def _check(self, m: int) -> None:
        for key, val in self._params.items():
            arr = np.asarray(val, dtype=float)
            if not np.all(np.isfinite(arr)):
                raise SimulationError(f"input {self.kind}: `{key}` must be finite, got {val!r}.")
            if arr.ndim == 1 and key not in ("t",) and arr.shape[0] not in (1, m):
                raise SimulationError(
                    f"input {self.kind}: `{key}` has {arr.shape[0]} entries but the robot has {m} cylinders; "
                    "give one value per cylinder or a single shared value."
                )

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._params})"


class Zero(Input):
    """Valves closed, u = 0."""

    kind = "zero"
    code = 0
    _by_value = True

    def __init__(self, m: int = 1) -> None:
        super().__init__()
        self._m = m

    def evaluate(self, xp, t):
        return 0.0 * t + xp.const(np.zeros(self._m))

    def encode(self, m: int):
        return 0, 0, np.zeros(1)


class Sine(Input):
    """u(t) = offset + amplitude · sin(2π frequency t + phase); each may be per cylinder."""

    kind = "sine"
    code = 1
    _by_value = True

    def __init__(self, amplitude, frequency, phase=0.0, offset=0.0) -> None:
        super().__init__()
        self._params = {"amplitude": amplitude, "frequency": frequency, "phase": phase, "offset": offset}
        for k, v in self._params.items():
            if type(v) is not float or not math.isfinite(v):    # (a finite float is the common case)
                _numbers(v, k, "sine")

    def evaluate(self, xp, t):
        a, f, ph, off = (xp.const(c) for c in self._columns("amplitude", "frequency", "phase", "offset"))
        return off + a * xp.sin(2.0 * xp.pi * f * t + ph)

    def encode(self, m: int):
        return self.code, 0, np.concatenate([self._per_cylinder(self._params[k], m)
                                             for k in ("amplitude", "frequency", "phase", "offset")])

    def peak(self, duration: float) -> np.ndarray:
        """|offset| + |amplitude| per cylinder [m]: the exact peak, which a sampling grid may miss."""
        amp, off = self._columns("amplitude", "offset")
        return np.abs(off) + np.abs(amp)


class Step(Input):
    """u(t) = amplitude for t ≥ t0, else 0."""

    kind = "step"
    code = 2
    _by_value = True

    def __init__(self, amplitude, t0: float = 0.0) -> None:
        super().__init__()
        self._params = {"amplitude": amplitude, "t0": t0}
        _numbers(amplitude, "amplitude", "step")
        _numbers(t0, "t0", "step", scalar=True)

    def evaluate(self, xp, t):
        a, t0 = (xp.const(c) for c in self._columns("amplitude", "t0"))
        return xp.where(t >= t0, a, 0.0 * a)

    def encode(self, m: int):
        return self.code, 0, np.concatenate([self._per_cylinder(self._params["amplitude"], m),
                                             self._per_cylinder(self._params["t0"], m)])


class Sampled(Input):
    """Samples u_k at times t_k, interpolated linearly (``hold=False``) or held (piecewise constant).

    Parameters
    ----------
    t : (K,) array [s], strictly increasing
    u : (K,) or (K, m) array [m]
    hold : bool
        Piecewise-constant (zero-order hold) instead of linear interpolation.
    Outside [t_0, t_K−1] the end values are held.
    """

    _by_value = True

    def __init__(self, t, u, hold: bool = False) -> None:
        super().__init__()
        t = np.asarray(t, dtype=float)
        u = np.asarray(u, dtype=float)
        given = u.shape
        if t.ndim != 1 or t.size < 1:
            raise SimulationError(f"sampled input: `t` must be a 1-D array of times, got shape {t.shape}.")
        if u.ndim == 1:
            u = u[:, None]
        if u.ndim != 2 or u.shape[0] != t.size:
            raise SimulationError(f"sampled input: `u` must have shape ({t.size},) or ({t.size}, m), got {given}.")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(u))):
            raise SimulationError("sampled input: `t` and `u` must be finite (no NaN or inf).")
        if t.size > 1 and np.any(np.diff(t) <= 0):
            raise SimulationError("sampled input: `t` must be strictly increasing.")
        self.kind = "piecewise_constant" if hold else "sampled"
        self.code = 4 if hold else 3
        self.hold = hold
        self._params = {"t": t, "u": u}

    @property
    def t(self) -> np.ndarray:
        """(K,) sample times [s]."""
        return self._params["t"]

    @property
    def u(self) -> np.ndarray:
        """(K, 1) or (K, m) samples [m]."""
        return self._params["u"]

    def _check(self, m: int) -> None:
        super()._check(m)
        if self.u.shape[1] not in (1, m):
            raise SimulationError(f"sampled input: `u` has {self.u.shape[1]} columns, the robot has {m} cylinders.")

    def evaluate(self, xp, t):
        ts = self.t
        us = np.broadcast_to(self.u, (ts.size, self._m)) if self.u.shape[1] == 1 else self.u
        m = us.shape[1]
        if not xp.symbolic:
            t = np.asarray(t, dtype=float)
            if self.hold:
                k = np.clip(np.searchsorted(ts, t[..., 0] if t.ndim else t, side="right") - 1, 0, ts.size - 1)
                return us[k].copy()
            tt = t[..., 0] if t.ndim else t
            return np.stack([np.interp(tt, ts, col) for col in us.T], axis=-1)
        # A symbol: the same law as a chain of selections over the samples (end values held).
        out = []
        for j in range(m):
            expr = 0.0 * t + us[0, j]
            for k in range(1, ts.size):
                if self.hold:
                    expr = xp.where(t >= ts[k], us[k, j], expr)
                else:
                    s = (t - ts[k - 1]) / (ts[k] - ts[k - 1])
                    lin = us[k - 1, j] + s * (us[k, j] - us[k - 1, j])
                    expr = xp.where(t >= ts[k - 1], xp.where(t < ts[k], lin, us[k, j]), expr)
            out.append(expr)
        return xp.stack(out)

    def encode(self, m: int):
        u = np.broadcast_to(self.u, (self.t.size, m))
        return self.code, self.t.size, np.concatenate([self.t, np.ascontiguousarray(u).ravel()])


class MinimumJerk(Input):
    """Point-to-point minimum-jerk moves and their rates, per channel (a steady target with ``duration = 0``
    is a step): ``r = r0 + (r1 − r0) s(τ)``, ``s = 10τ³ − 15τ⁴ + 6τ⁵``, ``τ = clip((t − t0)/T, 0, 1)``.

    The input has ``2n`` columns: the n positions, then their exact rates ``ṙ = (r1 − r0) s'(τ)/T``
    (0 for a step). Used by :mod:`hydropin.targets` (a controller's target and its feed-forward).

    Parameters
    ----------
    start, final : (n,) arrays [rad, m or N]
    t0 : (n,) array [s]
    duration : (n,) array [s], >= 0
    """

    kind = "minimum_jerk"
    code = 5
    _by_value = True

    def __init__(self, start, final, t0, duration) -> None:
        super().__init__()
        self._params = {"start": start, "final": final, "t0": t0, "duration": duration}
        for k, v in self._params.items():
            _numbers(v, k, "minimum_jerk")
        if np.any(np.asarray(duration, dtype=float) < 0):
            raise SimulationError(f"minimum-jerk target: `duration` must be >= 0 s, got {duration!r}.")

    def _check(self, m: int) -> None:
        if m % 2:
            raise SimulationError(f"minimum-jerk target: {m} columns asked for; it gives positions and rates "
                                  "(an even number, 2 per channel).")
        n = m // 2
        for key, val in self._params.items():
            arr = np.asarray(val, dtype=float)
            if arr.ndim == 1 and arr.shape[0] not in (1, n):
                raise SimulationError(f"minimum-jerk target: `{key}` has {arr.shape[0]} entries for {n} channels; "
                                      "give one value per channel or a single shared value.")

    def _channel(self, key: str, m: int | None = None) -> np.ndarray:
        n = (self._m if m is None else m) // 2
        return np.broadcast_to(np.atleast_1d(np.asarray(self._params[key], dtype=float)), (n,)).copy()

    def evaluate(self, xp, t):
        r0, r1, t0, T = (xp.const(self._channel(k)) for k in ("start", "final", "t0", "duration"))
        moving = T > 0
        span = xp.maximum(T, 1e-300)
        tau = xp.where(moving, xp.minimum(xp.maximum((t - t0) / span, 0.0), 1.0), xp.where(t >= t0, 1.0, 0.0))
        s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        ds = xp.where(moving, 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / span, 0.0 * tau)
        d = r1 - r0
        return xp.concat([r0 + d * s, d * ds]) if xp.symbolic else np.concatenate(
            np.broadcast_arrays(r0 + d * s, d * ds), axis=-1)

    def encode(self, m: int):
        return self.code, 0, np.concatenate([self._channel(k, m) for k in ("start", "final", "t0", "duration")])


class Callback(Input):
    """A user function u(t) or u(t, x); reference engine only."""

    kind = "callable"

    def __init__(self, fn: Callable) -> None:
        super().__init__()
        self.fn = fn
        self._m = 1
        self._name = getattr(fn, "__name__", type(fn).__name__)
        try:
            n = len([p for p in inspect.signature(fn).parameters.values()
                     if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)])
        except (TypeError, ValueError):
            n = 2
        self._with_state = n >= 2

    def __call__(self, t: float, x: np.ndarray | None = None) -> np.ndarray:
        try:
            u = np.atleast_1d(np.asarray(self.fn(t, x) if self._with_state else self.fn(t), dtype=float))
        except (TypeError, ValueError) as exc:
            raise SimulationError(f"input function {self._name} at t = {t:.6g} s "
                                  f"did not return numbers: {exc}.") from None
        # A NaN here would stall scipy's step-size control (NaN step), so it is an error at once.
        if u.ndim != 1 or u.shape[0] not in (1, self._m) or not np.all(np.isfinite(u)):
            raise SimulationError(
                f"input function {self._name} returned {u!r} at t = {t:.6g} s; expected {self._m} finite "
                "spool positions [m] (one per cylinder) or one shared value."
            )
        return u

    def value(self, t: float) -> np.ndarray:
        return self(t, None)

    def values(self, t) -> np.ndarray:
        return np.array([np.broadcast_to(self(float(tk), None), (self._m,)) for tk in np.asarray(t, dtype=float)])

    def value_key(self) -> tuple:
        """The function itself (by identity: what it computes cannot be compared)."""
        return (Callback, "callable", self.fn, self._with_state)

    def _check(self, m: int) -> None:
        pass   # the function's values are checked as it runs


def sine(amplitude, frequency, phase=0.0, offset=0.0) -> Sine:
    """Sinusoidal spool input; ``frequency`` in Hz, ``amplitude`` in m (scalar or per cylinder)."""
    return Sine(amplitude, frequency, phase, offset)


def step(amplitude, t0: float = 0.0) -> Step:
    """Step of the spool to ``amplitude`` [m] at ``t0`` [s]."""
    return Step(amplitude, t0)


def sampled(t, u, hold: bool = False) -> Sampled:
    """Sampled input (see :class:`Sampled`)."""
    return Sampled(t, u, hold)


def piecewise_constant(t, u) -> Sampled:
    """Zero-order-hold sequence: u[k] from t[k] until t[k+1].

    Both engines integrate such a run from knot to knot, u[k] held on the whole closed segment
    [t[k], t[k+1]] (no step crosses a jump; an adaptive method carries its step size across a knot), as
    ``hp.Simulator.step`` holds its command over a period: N steps equal the run of their N knots."""
    return Sampled(t, u, hold=True)


def from_csv(path) -> Sampled:
    """Read ``t,u1,...,um`` rows (a header line allowed) into a linearly interpolated input."""
    from pathlib import Path

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SimulationError(f"input file {path}: cannot be read ({exc}).") from None
    rows = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if rows and not (rows[0].replace(",", "").replace(".", "").replace("-", "").replace("e", "").replace("+", "")
                     .replace(" ", "").isdigit()):
        rows = rows[1:]
    try:
        data = np.array([[float(v) for v in ln.split(",")] for ln in rows])
    except ValueError as exc:
        raise SimulationError(f"input file {path}: expected numeric CSV rows t,u1,...,um ({exc}).") from None
    if data.ndim != 2 or data.shape[1] < 2:
        raise SimulationError(f"input file {path}: expected at least two columns t,u1[,u2,...].")
    return Sampled(data[:, 0], data[:, 1:])


def as_input(obj: Any, m: int) -> Input:
    """Normalise ``None`` / Input / callable / constant into an :class:`Input` bound to ``m`` cylinders (a
    checked copy: ``obj`` itself is not changed)."""
    if obj is None:
        return Zero(m).bound(m)
    if isinstance(obj, Input):
        return obj.bound(m)
    if callable(obj):
        return Callback(obj).bound(m)
    arr = np.asarray(obj, dtype=float) if not isinstance(obj, str) else None
    if arr is not None and arr.ndim <= 1:
        return Step(arr, 0.0).bound(m)
    raise SimulationError(
        "`inputs` must be None, a hydropin.inputs object (sine/step/sampled), a constant, or a callable u(t[, x]); "
        f"got {obj!r}."
    )


def parse_spec(spec: str) -> Input:
    """CLI syntax: ``sine:AMP,FREQ``, ``step:AMP``, ``zero`` or a CSV file path."""
    from pathlib import Path

    kind, _, args = spec.partition(":")
    try:
        nums = [float(a) for a in args.split(",")] if args else []
    except ValueError:
        raise SimulationError(f"input {spec!r}: numbers expected after ':', e.g. sine:0.001,300.") from None
    if kind == "sine" and len(nums) in (2, 3):
        return Sine(nums[0], nums[1], nums[2] if len(nums) == 3 else 0.0)
    if kind == "step" and len(nums) in (1, 2):
        return Step(nums[0], nums[1] if len(nums) == 2 else 0.0)
    if kind in ("zero", "none") and not nums:
        return Zero()
    if Path(spec).suffix == ".csv":
        return from_csv(spec)
    raise SimulationError(f"input {spec!r} not understood; use sine:AMP,FREQ[,PHASE], step:AMP[,T0], zero, "
                          "or a .csv file.")
