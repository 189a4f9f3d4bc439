"""Peer benchmark: the paper arm in Exudyn (HydraulicActuatorSimple) against hydropin, each at its best.

paper_2dof, 1 s from ``robot.rest_state()``, u = 0.001 sin(2π f t) m on both valves, f = 1 Hz and
300 Hz. The Exudyn model (``_exudyn_arm.py``) is the same arm with the same chamber and valve
equations; the script checks that before timing (a constant input, then both sine inputs: the two
codes' tight runs must agree in q, v and both chamber pressures) and exits non-zero otherwise.

**Scan.** Accuracy target err_q = max_t |q − q_ref| ≤ 1e-6 rad, q_ref the tight reference (hydropin
compiled RK45 at rtol 1e-12, every 10 µs, a cubic spline evaluated at each run's stored times; Exudyn's
own tight run, RK44 at h = 10 µs, is printed as a cross-check). Each family of settings is scanned
cheapest first and stops one setting after the first that meets the target (or after a run longer
than ``--max-run``, 2 s, which cannot be the fastest):

* Exudyn, implicit, fixed step h from 50 ms down: ``GeneralizedAlpha`` (its default solver) with its
  default settings (spectralRadius 0.9, modified Newton, Newton rtol 1e-8), with the settings of
  Exudyn's own hydraulics examples (spectralRadius 0.5, Newton rtol 1e-6, minimumCoordinateSize 1),
  with looser Newton tolerances (rtol 1e-4 and 1e-2, as a user tuning for speed sets them) and with
  full Newton; ``TrapezoidalIndex2`` with the default settings,
  the examples' and Newton rtol 1e-2;
* Exudyn, explicit, fixed step h from 2.5 ms down: ``ExplicitMidpoint``, ``RK44``, ``RK67``;
* Exudyn, adaptive (tol = rtol = atol from 1e-2 down), largest step 1 ms and 10 ms: ``DOPRI5``, ``ODE23``;
* hydropin: ``RK4`` (dt from 1.6 ms down), ``ROS23``, ``RK45``, ``RK23`` (rtol from 1e-3 down),
  ``method="auto"`` (accuracy from 2e-5 down), and any ``--hp-method NAME`` (rtol scan).

Exudyn's valve opening is held over each step and set from Python in a ``preStepUserFunction``, as
its users do (Exudyn's hydraulics examples; ``HydraulicActuatorSimple`` has no user function for it).
Every Exudyn family is scanned twice: u sampled at the time Exudyn passes (the end of the coming
step: second order for its trapezoidal-type implicit solvers, which take a held load as the step
end's) and at the step's midpoint (second order for the Runge-Kutta solvers); the better is kept.
Exudyn runs its build without range checks (``sys.exudynFast = True``), the faster of its two
builds, without solution or sensor files, and without the end-of-step accelerations (a second RHS
call per explicit step, not needed for q, v, p).

**Timing.** Each family's fastest setting that meets the target (least of three scan runs) is timed
in ``--rounds`` interleaved rounds (every contender once per round, in turn): per round the median of
``--trials`` calls, then the median and the range over the rounds. Ratios are per round (the
fastest Exudyn contender against the fastest hydropin one of the same round), given as median and
range. Whole call against whole call:

* hydropin: ``hp.simulate(robot, robot.rest_state(), 1.0, inputs=hp.inputs.sine(1e-3, f),
  method=..., t_eval=T1MS)`` with the input built inline, 1001 samples (1 ms), then reading
  ``traj.q``, ``traj.v``, ``traj.p_cap`` and ``traj.p_head`` ("pressures read"); the same call reading
  ``traj.q`` only is timed too;
* Exudyn, as its user's script does: building the system (Python, ``mbs.Assemble()``), then
  ``SolveDynamic`` and reading q, v and both chamber pressures from its sensors (stored every 1 ms, or
  at every step when the step is longer) ("build + solve"); and the solve alone on a built system
  reused ("solve only").

Usage::

    python benchmarks/bench_peer_exudyn.py [--rounds 5] [--trials 3] [--hp-trials 21] [--hp-method NAME]

Needs ``pip install "hydropin[peer]"`` (exudyn >= 1.13). Results: ``benchmarks/results/peer_exudyn.md``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from _common import fmt, machine
from _exudyn_arm import ADAPTIVE, IMPLICIT, ExudynArm, exu
from scipy.interpolate import CubicSpline

import hydropin as hp

T = 1.0
T1MS = np.linspace(0.0, T, 1001)  # hydropin's output times [s]; Exudyn's sensor period is the same 1 ms
TARGET = 1e-6  # err_q [rad]
AMPLITUDE = 1e-3  # spool amplitude [m]
U_CONST = 5e-4  # validation input [m]
AGREE_Q = 1e-8  # asserted max |q_exudyn − q_hydropin| [rad] of the tight runs
AGREE_P = 1e-6  # asserted max |p_exudyn − p_hydropin| / p_s of the tight runs
TIGHT_H = 1e-5  # Exudyn's tight run: RK44 at this step [s], stored at every step
FREQS = (1.0, 300.0)

NEWTON = "timeIntegration.newton."
GA = "timeIntegration.generalizedAlpha."
#: the settings of Exudyn's hydraulics examples (HydraulicActuator2Arms.py, HydraulicsUserFunction.py)
EXAMPLES = {GA + "spectralRadius": 0.5, NEWTON + "relativeTolerance": 1e-6, NEWTON + "absoluteTolerance": 1e-10,
            NEWTON + "useModifiedNewton": True, NEWTON + "numericalDifferentiation.minimumCoordinateSize": 1.0}


def ladder(start: float, stop: float, per_octave: int) -> list[float]:
    """Steps T/n [s] from about ``start`` down to ``stop``, ``per_octave`` per halving (a scan, cheapest first)."""
    k_max = int(np.floor(np.log2(start / stop) * per_octave + 1e-9))
    counts = sorted({int(round(T / start * 2.0 ** (k / per_octave))) for k in range(k_max + 1)})
    return [T / n for n in counts]


H_IMPLICIT = ladder(5e-2, 5e-5, 3)
H_EXPLICIT = ladder(2.5e-3, 2.5e-5, 4)
TOLS = [float(f"{10.0 ** (-k / 2):.3g}") for k in range(4, 21)]  # 1e-2 ... 1e-10
RTOLS = [float(f"{10.0 ** (-k / 4):.3g}") for k in range(12, 37)]  # 1e-3 ... 1e-9
MATCH = "call + pressures read, Exudyn's samples"
SAMPLES = {1.0: "u at step end", 0.5: "u at step midpoint"}


@dataclass
class Family:
    """A scanned family of settings of one code (``run_family`` runs one value); ``values`` cheapest first."""

    code: str  # "hydropin" or "Exudyn"
    name: str
    key: str  # the scanned setting: "h", "dt", "rtol", "tol", "accuracy"
    values: list
    kwargs: dict = field(default_factory=dict)  # fixed settings of the family
    best: tuple | None = None  # (value, err_q, err_q vs Exudyn's tight, scan seconds, samples)
    match_err: float = np.nan  # hydropin: err_q on the output grid of Exudyn's fastest


def exudyn_families() -> list[Family]:
    fams = []
    for sample in SAMPLES:
        implicit = [
            ("GeneralizedAlpha, default settings", "GeneralizedAlpha", {}),
            ("GeneralizedAlpha, the examples' settings", "GeneralizedAlpha", EXAMPLES),
            ("GeneralizedAlpha, Newton rtol 1e-4", "GeneralizedAlpha", {NEWTON + "relativeTolerance": 1e-4}),
            ("GeneralizedAlpha, Newton rtol 1e-2", "GeneralizedAlpha", {NEWTON + "relativeTolerance": 1e-2}),
            ("GeneralizedAlpha, full Newton", "GeneralizedAlpha", {NEWTON + "useModifiedNewton": False}),
            ("TrapezoidalIndex2, default settings", "TrapezoidalIndex2", {}),
            ("TrapezoidalIndex2, the examples' settings", "TrapezoidalIndex2", EXAMPLES),
            ("TrapezoidalIndex2, Newton rtol 1e-2", "TrapezoidalIndex2", {NEWTON + "relativeTolerance": 1e-2}),
        ]
        for name, solver, options in implicit:
            fams.append(Family("Exudyn", f"{name}, {SAMPLES[sample]}", "h", H_IMPLICIT,
                               dict(solver=solver, options=options, sample=sample)))
        for solver in ("ExplicitMidpoint", "RK44", "RK67"):
            fams.append(Family("Exudyn", f"{solver}, {SAMPLES[sample]}", "h", H_EXPLICIT,
                               dict(solver=solver, sample=sample)))
        for solver in ("DOPRI5", "ODE23"):
            for h_max in (1e-3, 1e-2):
                fams.append(Family("Exudyn", f"{solver}, max step {h_max * 1e3:g} ms, {SAMPLES[sample]}", "tol",
                                   TOLS, dict(solver=solver, h=h_max, sample=sample)))
    return fams


def hydropin_families(extra_methods) -> list[Family]:
    fams = [Family("hydropin", "RK4", "dt", ladder(1.6e-3, 1e-4, 4), dict(method="RK4")),
            Family("hydropin", "ROS23", "rtol", RTOLS, dict(method="ROS23")),
            Family("hydropin", "RK45", "rtol", RTOLS, dict(method="RK45")),
            Family("hydropin", "RK23", "rtol", RTOLS, dict(method="RK23")),
            Family("hydropin", "auto", "accuracy", [2e-5, 1e-5, 5e-6, 3e-6, 2e-6, 1e-6, 5e-7],
                   dict(method="auto"))]
    fams += [Family("hydropin", m, "rtol", RTOLS, dict(method=m)) for m in extra_methods]
    return fams


def valve(freq: float):
    def u(t, freq=freq):
        return AMPLITUDE * np.sin(2.0 * np.pi * freq * t)
    return u


def hp_call(robot, freq: float, read_pressures: bool, t_eval=T1MS, **kw):
    """One hydropin call as its users write it: (t, q, v, p_cap, p_head) (pressures None when not read)."""
    traj = hp.simulate(robot, robot.rest_state(), T, inputs=hp.inputs.sine(AMPLITUDE, freq), t_eval=t_eval, **kw)
    if read_pressures:
        return traj.t, traj.q, traj.v, traj.p_cap, traj.p_head
    return traj.t, traj.q, None, None, None


def exu_call(robot, freq: float, **kw):
    """One Exudyn run as its user's script does: build the system, solve, read the sensors."""
    return ExudynArm(robot, valve(freq), T, **kw).solve()


def run_family(fam: Family, robot, freq: float, value):
    kw = {**fam.kwargs, fam.key: value}
    if fam.code == "hydropin":
        return hp_call(robot, freq, True, **kw)
    return exu_call(robot, freq, **kw)


def scan(fam: Family, robot, freq: float, ref, exu_ref, max_run: float) -> None:
    """Cheapest first; stops one setting after the first meeting TARGET, or after a run longer than
    ``max_run`` seconds (it cannot be the fastest); keeps the fastest that met it (least of three runs)."""
    met, after = [], 0
    for value in fam.values:
        try:
            start = time.perf_counter()
            out = run_family(fam, robot, freq, value)
            wall = time.perf_counter() - start
        except Exception as exc:  # an unstable step or tolerance ends a run with an error in either code
            print(f"  {freq:g} Hz {fam.code} {fam.name} {fam.key} {value:.3g}: failed ({type(exc).__name__}: "
                  f"{str(exc).splitlines()[0][:80] if str(exc) else ''})", flush=True)
            if met:
                break
            continue
        t, q = out[0], out[1]
        if not np.all(np.isfinite(q)):
            print(f"  {freq:g} Hz {fam.code} {fam.name} {fam.key} {value:.3g}: not finite", flush=True)
            continue
        err, err_exu = float(np.max(np.abs(q - ref(t)))), float(np.max(np.abs(q - exu_ref(t))))
        print(f"  {freq:g} Hz {fam.code} {fam.name} {fam.key} {value:.3g}: err_q {fmt(err)} rad "
              f"(vs Exudyn tight {fmt(err_exu)}), {len(t)} samples, {wall * 1e3:.3g} ms", flush=True)
        if err <= TARGET:
            for _ in range(2):
                start = time.perf_counter()
                run_family(fam, robot, freq, value)
                wall = min(wall, time.perf_counter() - start)
            met.append((value, err, err_exu, wall, len(t)))
        elif wall > max_run:
            print(f"  {freq:g} Hz {fam.code} {fam.name}: scan stopped, a run took more than {max_run:g} s")
            break
        if met:
            after += 1
            if after > 1:
                break
    fam.best = min(met, key=lambda m: m[3]) if met else None


def tight_refs(robot, freq: float):
    """Splines q(t) of hydropin's and Exudyn's tight runs, and their largest differences in q, v, p."""
    tf = np.linspace(0.0, T, int(round(T / TIGHT_H)) + 1)
    tr = hp.simulate(robot, robot.rest_state(), T, inputs=hp.inputs.sine(AMPLITUDE, freq), engine="compiled",
                     method="RK45", rtol=1e-12, t_eval=tf)
    t, q, v, pc, ph = ExudynArm(robot, valve(freq), T, solver="RK44", h=TIGHT_H, period=TIGHT_H).solve()
    keep = np.concatenate([[True], np.diff(t) > 0])  # Exudyn may store the last step twice
    t, q, v, pc, ph = t[keep], q[keep], v[keep], pc[keep], ph[keep]
    ps = robot.fluid.supply_pressure
    ref_q = CubicSpline(tf, tr.q)
    diff = (float(np.max(np.abs(ref_q(t) - q))), float(np.max(np.abs(CubicSpline(tf, tr.v)(t) - v))),
            max(float(np.max(np.abs(CubicSpline(tf, tr.p_cap)(t) - pc))),
                float(np.max(np.abs(CubicSpline(tf, tr.p_head)(t) - ph)))) / ps)
    return ref_q, CubicSpline(t, q), diff


def validate(robot) -> None:
    """Constant input on both valves: both models must agree before anything is timed."""
    t, q, v, pc, ph = ExudynArm(robot, U_CONST, T, solver="RK44", h=TIGHT_H).solve()
    tr = hp.simulate(robot, robot.rest_state(), T, U_CONST, engine="compiled", method="RK45", rtol=1e-12, t_eval=t)
    ps = robot.fluid.supply_pressure
    dq, dv = float(np.max(np.abs(q - tr.q))), float(np.max(np.abs(v - tr.v)))
    dp = max(float(np.max(np.abs(pc - tr.p_cap))), float(np.max(np.abs(ph - tr.p_head)))) / ps
    print(f"validation, u = {U_CONST:g} m constant on both valves, 1 s (arm moves "
          f"{fmt(float(np.max(np.abs(tr.q - tr.q[0]))))} rad): hydropin RK45 rtol 1e-12 vs Exudyn RK44 h "
          f"{TIGHT_H:g} s: max|dq| {fmt(dq)} rad, max|dv| {fmt(dv)} rad/s, max|dp|/ps {fmt(dp)}")
    check(dq, dp, "constant input")


def check(dq: float, dp: float, what: str) -> None:
    if not (dq <= AGREE_Q and dp <= AGREE_P):
        print(f"FAILED: the models disagree ({what}: max|dq| {fmt(dq)} rad, max|dp|/ps {fmt(dp)})", file=sys.stderr)
        raise SystemExit(1)


def setting(fam: Family) -> str:
    value = fam.best[0]
    if fam.key in ("h", "dt"):
        return f"{fam.key} {value * 1e3:.3g} ms" + ("" if fam.kwargs.get("solver") not in ADAPTIVE else " max")
    return f"{fam.key} {value:.3g}"


def time_rounds(robot, freq: float, contenders: list[Family], args, ref) -> dict:
    """Interleaved rounds: {(family name, mode): [median per round]} [s].

    hydropin is timed on its 1 ms grid and on as many samples as Exudyn's fastest contender of the
    scan stores (``MATCH``), evenly spaced.
    """
    out: dict = {}
    ex_best = min((f for f in contenders if f.code == "Exudyn"), key=lambda f: f.best[3])
    t_match = np.linspace(0.0, T, ex_best.best[4])
    for fam in contenders:
        if fam.code == "hydropin":
            t, q, *_ = hp_call(robot, freq, False, t_eval=t_match, **{**fam.kwargs, fam.key: fam.best[0]})
            fam.match_err = float(np.max(np.abs(q - ref(t))))
    out["samples"] = len(t_match)
    for r in range(args.rounds):
        for fam in contenders if r % 2 == 0 else contenders[::-1]:  # alternate the order between rounds
            value = fam.best[0]
            kw = {**fam.kwargs, fam.key: value}
            if fam.code == "hydropin":
                modes = [("call + pressures read", True, T1MS), ("call, q read", False, T1MS)]
                if len(t_match) != len(T1MS):  # else the first mode again
                    modes.append((MATCH, True, t_match))
                for mode, read, t_eval in modes:
                    walls = []
                    for _ in range(args.hp_trials):
                        start = time.perf_counter()
                        hp_call(robot, freq, read, t_eval=t_eval, **kw)
                        walls.append(time.perf_counter() - start)
                    out.setdefault((fam.name, mode), []).append(statistics.median(walls))
            else:
                reused = ExudynArm(robot, valve(freq), T, **kw)
                reused.solve()
                fixed = None
                if fam.kwargs["solver"] not in ADAPTIVE:  # the same steps with a constant opening
                    fixed = ExudynArm(robot, AMPLITUDE / 2, T, **kw)
                    fixed.solve()
                whole, solve, const = [], [], []
                for _ in range(args.trials):
                    start = time.perf_counter()
                    exu_call(robot, freq, **kw)
                    whole.append(time.perf_counter() - start)
                    start = time.perf_counter()
                    reused.solve()
                    solve.append(time.perf_counter() - start)
                    if fixed is not None:
                        start = time.perf_counter()
                        fixed.solve()
                        const.append(time.perf_counter() - start)
                out.setdefault((fam.name, "build + solve"), []).append(statistics.median(whole))
                out.setdefault((fam.name, "solve only"), []).append(statistics.median(solve))
                if const:
                    out.setdefault((fam.name, "solve only, constant opening"), []).append(statistics.median(const))
    return out


def ms_range(xs) -> str:
    xs = [x * 1e3 for x in xs]
    return f"{statistics.median(xs):.3g} ({min(xs):.3g}–{max(xs):.3g})"


def ratio_range(num, den) -> str:
    r = [a / b for a, b in zip(num, den)]
    return f"{statistics.median(r):.3g}x ({min(r):.3g}–{max(r):.3g})"


def report(freq: float, contenders: list[Family], times: dict, rounds: int) -> list[str]:
    lines = [f"\n### {freq:g} Hz: each family at its fastest setting meeting err_q <= {TARGET:g} rad "
             f"(median of {rounds} interleaved rounds, range in brackets)\n",
             "| code | family | setting | err_q [rad] | samples | whole call [ms] | second mode [ms] | "
             f"hydropin on {times['samples']} samples: err_q [rad], call + pressures read [ms]; "
             "Exudyn: solve only, constant opening [ms] |",
             "|---|---|---|---:|---:|---:|---:|---:|"]
    hp_fams = [f for f in contenders if f.code == "hydropin"]
    ex_fams = [f for f in contenders if f.code == "Exudyn"]

    def main_mode(f):
        return "call + pressures read" if f.code == "hydropin" else "build + solve"

    def key(f):
        return statistics.median(times[(f.name, main_mode(f))])

    for fam in sorted(hp_fams, key=key) + sorted(ex_fams, key=key):
        other = "call, q read" if fam.code == "hydropin" else "solve only"
        if fam.code == "hydropin":
            match = times.get((fam.name, MATCH))
            third = f"{fmt(fam.match_err)}, {ms_range(match)}" if match else "the 1 ms grid"
        else:
            const = times.get((fam.name, "solve only, constant opening"))
            third = ms_range(const) if const else ""
        lines.append(f"| {fam.code} | {fam.name} | {setting(fam)} | {fmt(fam.best[1])} | {fam.best[4]} | "
                     f"{ms_range(times[(fam.name, main_mode(fam))])} | {other}: {ms_range(times[(fam.name, other)])} | "
                     f"{third} |")
    # per round: the fastest of each code in that round
    n = rounds

    def fastest(fams, mode):
        return [min(times[(f.name, mode)][r] for f in fams) for r in range(n)]

    hp_p, hp_q = fastest(hp_fams, "call + pressures read"), fastest(hp_fams, "call, q read")
    ex_w, ex_s = fastest(ex_fams, "build + solve"), fastest(ex_fams, "solve only")
    implicit = [f for f in ex_fams if f.kwargs["solver"] in IMPLICIT]
    explicit = [f for f in ex_fams if f.kwargs["solver"] not in IMPLICIT]
    lines.append("")
    lines.append(f"{freq:g} Hz ratios, Exudyn's fastest / hydropin's fastest, per round (median, range):")
    lines.append(f"- whole call, pressures read: Exudyn build + solve / hydropin call + pressures read: "
                 f"**{ratio_range(ex_w, hp_p)}**")
    lines.append(f"- Exudyn solve only (system reused) / hydropin call + pressures read: {ratio_range(ex_s, hp_p)}")
    if (hp_fams[0].name, MATCH) in times:
        lines.append(f"- Exudyn build + solve / hydropin call + pressures read on Exudyn's {times['samples']} samples: "
                     f"{ratio_range(ex_w, fastest(hp_fams, MATCH))}")
    lines.append(f"- Exudyn build + solve / hydropin call, q read: {ratio_range(ex_w, hp_q)}")
    if implicit:
        lines.append(f"- Exudyn's fastest implicit (build + solve) / hydropin call + pressures read: "
                     f"{ratio_range(fastest(implicit, 'build + solve'), hp_p)}")
    if explicit:
        lines.append(f"- Exudyn's fastest explicit (build + solve) / hydropin call + pressures read: "
                     f"{ratio_range(fastest(explicit, 'build + solve'), hp_p)}")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds")
    ap.add_argument("--trials", type=int, default=3, help="Exudyn calls per contender and round")
    ap.add_argument("--hp-trials", type=int, default=21, help="hydropin calls per contender and round")
    ap.add_argument("--hp-method", action="append", default=[], help="a further hydropin method (rtol scan)")
    ap.add_argument("--freq", type=float, action="append", help="input frequencies [Hz] (default 1 and 300)")
    ap.add_argument("--max-run", type=float, default=2.0, help="a scan stops after a run longer than this [s]")
    args = ap.parse_args()
    robot = hp.load_robot("paper_2dof")
    print(f"Machine: {machine()}, exudyn {exu.__version__}")
    probe = hp.simulate(robot, robot.rest_state(), 0.01, 0.0, method="RK4", dt=1e-3)
    print(f"hydropin engine: {probe.stats['engine']}")
    validate(robot)
    tables = []
    for freq in args.freq or FREQS:
        ref, exu_ref, (dq, dv, dp) = tight_refs(robot, freq)
        print(f"\n{freq:g} Hz: tight runs, Exudyn RK44 h {TIGHT_H:g} s vs hydropin RK45 rtol 1e-12 (every 10 µs): "
              f"max|dq| {fmt(dq)} rad, max|dv| {fmt(dv)} rad/s, max|dp|/ps {fmt(dp)}", flush=True)
        check(dq, dp, f"{freq:g} Hz tight runs")
        fams = hydropin_families(args.hp_method) + exudyn_families()
        for fam in fams:
            if fam.code == "hydropin" and fam.kwargs["method"] in args.hp_method:
                try:
                    hp_call(robot, freq, False, **fam.kwargs, rtol=1e-6)
                except Exception as exc:  # a method this checkout does not have
                    print(f"  hydropin {fam.name}: not available ({type(exc).__name__}: {exc})")
                    continue
            scan(fam, robot, freq, ref, exu_ref, args.max_run)
        found = [f for f in fams if f.best is not None]
        for f in fams:
            if f.best is None:
                print(f"  {freq:g} Hz {f.code} {f.name}: no setting of the scan meets err_q <= {TARGET:g}")
        # of the two samplings of an Exudyn family, time the one faster in the scan
        by_base: dict = {}
        for f in found:
            base = f.name.rsplit(", u at", 1)[0] if f.code == "Exudyn" else f.name
            if base not in by_base or f.best[3] < by_base[base].best[3]:
                by_base[base] = f
        contenders = list(by_base.values())
        times = time_rounds(robot, freq, contenders, args, ref)
        tables += report(freq, contenders, times, args.rounds)
    print(f"\n## Equal accuracy, paper_2dof, 1 s, u = {AMPLITUDE:g} sin(2π f t) m on both valves\n")
    print("\n".join(tables))
    print(f"\nwhole call: hydropin `hp.simulate(...)` with the input built inline, 1001 samples, then reading q, v, "
          f"p_cap and p_head ({args.hp_trials} calls per round; second mode: reading q only); Exudyn: building "
          f"the system, SolveDynamic with the per-step Python valve input, reading q, v and both pressures from "
          f"its sensors ({args.trials} calls per round; second mode: the solve and sensors alone, on a system "
          f"built once). samples: stored output times. Each family's fastest setting in the scan; the two "
          f"samplings of the valve input of an Exudyn family were scanned and the faster is timed.")


if __name__ == "__main__":
    main()
