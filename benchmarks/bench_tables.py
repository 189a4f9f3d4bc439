"""Tables II and III of the paper, measured honestly, plus a work-precision sweep.

paper_2dof, u = 0.001 sin(2π·300 t) (Table II) and u = 0.001 sin(2π t) (Table III), 1 s, from
the gravity-balanced rest state. For each integrator the three representations (pressure,
casimir, reduced) run with the *same* integrator and matched per-component tolerances
(hydropin's default atol = rtol × (1 rad, 1 rad/s, p_s)); wall time is the median of the trials
(integration loop only: ``stats["wall_time"]``), RHS count and steps come from the integrator,
and the error is measured against a tight reference (compiled RK45, rtol 1e-12, pressure form;
cross-checked against the reference engine's DOP853 at rtol 1e-11 on Table III's input).

The "scalar tolerance" rows reproduce the paper's setting: one scalar tolerance for every state
(scipy's defaults rtol 1e-3, atol 1e-6). "casimir-area" is the Casimir form with the paper's
offset ln(V/A) (errata 10), which makes |C| about 5e9 Pa, so a relative tolerance on C is very
loose: that run takes fewer steps and is correspondingly less accurate.

Usage::

    python benchmarks/bench_tables.py [--trials 5] [--reference-trials 5] [--quick] [--plot out.png]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import errors, fmt, machine, sine_input

import hydropin as hp
from hydropin.simulation.simulate import initial_vector, simulate_compiled

REPS = ("pressure", "casimir", "reduced")
T = 1.0
TE = np.linspace(0.0, T, 1001)


def run(robot, rep, method, inputs, *, engine, trials, rtol=1e-8, atol=None, dt=None):
    """Median wall [s], stats and states of one configuration.

    ``rep = "casimir-area"`` is the Casimir form with the paper's offset ln(V/A) (errata 10).
    """
    walls, states, stats = [], None, None
    cref = "area" if rep == "casimir-area" else "mid"
    form = "casimir" if rep == "casimir-area" else rep
    for _ in range(trials):
        if engine == "compiled":
            y0 = initial_vector(robot, robot.rest_state(), form, casimir_reference=cref)
            res = simulate_compiled(robot, y0, duration=T, inputs=inputs, representation=form, method=method, rtol=rtol,
                                    atol=atol, dt=dt, t_eval=TE, casimir_reference=cref)
            states, stats = res.states, res.stats
        else:
            traj = _reference(robot, rep, method, inputs, rtol=rtol, atol=atol, dt=dt)
            states, stats = traj
        walls.append(stats["wall_time"])
    return float(np.median(walls)), stats, states


def _reference(robot, rep, method, inputs, *, rtol, atol, dt):
    """The reference engine's loop without the (slow, Python) derived quantities of a Trajectory."""
    from scipy.integrate import solve_ivp

    from hydropin.engines.integrators import FIXED_STEP, hermite
    from hydropin.engines.reference import ReferenceRHS
    from hydropin.simulation.simulate import default_atol

    cref = "area" if rep == "casimir-area" else "mid"
    rep = "casimir" if rep == "casimir-area" else rep
    y0 = initial_vector(robot, robot.rest_state(), rep, casimir_reference=cref)
    rhs = ReferenceRHS(robot, rep, hp.inputs.as_input(inputs, robot.m), casimir_reference=cref)
    start = time.perf_counter()
    if method in FIXED_STEP:
        n = max(1, int(np.ceil(T / dt - 1e-9)))
        tg, yg, dyg = FIXED_STEP[method](rhs, 0.0, y0, T / n, n)
        states = hermite(tg, yg, dyg, TE)
        steps = n
    else:
        sol = solve_ivp(rhs, (0.0, T), y0, method=method, rtol=rtol,
                        atol=default_atol(robot, rep, rtol) if atol is None else atol, dense_output=True)
        states = sol.sol(TE).T
        steps = sol.t.size - 1
    wall = time.perf_counter() - start
    return states, {"wall_time": wall, "rhs_count": rhs.count, "steps": steps}


def table(robot, inputs, ref_states, rows, trials, ref_trials, title):
    print(f"\n### {title}\n")
    print("| integrator | engine | form | wall [ms] | RHS | steps | err_q [rad] | err_p / p_s | wall vs pressure |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|")
    out = []
    for label, method, engine, kw in rows:
        kw = dict(kw)
        n = kw.pop("_trials", trials if engine == "compiled" else ref_trials)
        base = None
        for rep in kw.pop("_reps", REPS):
            wall, st, X = run(robot, rep, method, inputs, engine=engine, trials=n, **kw)
            eq, ep = errors(robot, TE, X, rep, ref_states)
            base = wall if rep == "pressure" else base
            print(f"| {label} | {engine} | {rep} | {wall * 1e3:.3g} | {st['rhs_count']} | {st['steps']} | "
                  f"{fmt(eq)} | {fmt(ep)} | {base / wall:.2f}x |", flush=True)
            out.append((label, engine, rep, wall, st["rhs_count"], st["steps"], eq, ep))
    return out


def work_precision(robot, inputs, ref_states, trials, label, plot=None):
    print(f"\n### Work-precision, {label} input (compiled engine; same sweep for every form)\n")
    print("| integrator | setting | form | wall [ms] | RHS | err_q [rad] | err_p / p_s |")
    print("|---|---|---|---:|---:|---:|---:|")
    curves = {}
    for method, settings in (("RK45", [1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11]),
                             ("RK23", [1e-4, 1e-5, 1e-6, 1e-7, 1e-8]),
                             ("ROS23", [1e-3, 1e-4, 1e-5, 1e-6, 1e-7]),
                             ("ABM4", [4e-5, 2e-5, 1e-5, 5e-6, 2.5e-6])):
        for rep in REPS:
            for s in settings:
                kw = {"dt": s} if method == "ABM4" else {"rtol": s}
                if method == "ABM4" and label.startswith("1 "):
                    kw = {"dt": s * 10}  # the slow input tolerates ten times larger steps
                try:
                    wall, st, X = run(robot, rep, method, inputs, engine="compiled", trials=trials, **kw)
                    eq, ep = errors(robot, TE, X, rep, ref_states)
                except hp.HydropinError as exc:  # an unstable fixed step
                    print(f"| {method} | {'dt' if method == 'ABM4' else 'rtol'}={s:g} | {rep} | failed: "
                          f"{str(exc)[:40]} | | | |")
                    continue
                print(f"| {method} | {'dt' if method == 'ABM4' else 'rtol'}={s:g} | {rep} | {wall * 1e3:.3g} | "
                      f"{st['rhs_count']} | {fmt(eq)} | {fmt(ep)} |", flush=True)
                curves.setdefault((method, rep), []).append((st["rhs_count"], wall, eq))
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4.5))
        styles = {"pressure": "o-", "casimir": "s--", "reduced": "^:"}
        for (method, rep), pts in curves.items():
            pts = np.array(pts)
            ax.loglog(pts[:, 2], pts[:, 0], styles[rep], label=f"{method} {rep}", ms=4)
        ax.set_xlabel("err_q [rad] vs tight reference")
        ax.set_ylabel(f"RHS evaluations (1 s, {label} input)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(plot, dpi=130)
        print(f"\n(plot written to {plot})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--reference-trials", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="compiled engine only, 3 trials")
    ap.add_argument("--plot", default=None, help="write the work-precision plot to this PNG")
    args = ap.parse_args()
    if args.quick:
        args.trials = 3
    robot = hp.load_robot("paper_2dof")
    print(f"Machine: {machine()}")
    print(f"Trials: {args.trials} (compiled), {args.reference_trials} (reference); wall = median of the "
          "integration loop; err against compiled RK45 rtol 1e-12 (pressure form).")
    for freq, title in ((300.0, "Table II: u = 0.001 sin(2π·300 t), 1 s"),
                        (1.0, "Table III: u = 0.001 sin(2π t), 1 s")):
        inputs = sine_input(freq)
        y0 = initial_vector(robot, robot.rest_state(), "pressure")
        ref_states = simulate_compiled(robot, y0, duration=T, inputs=inputs, representation="pressure",
                                       method="RK45", rtol=1e-12, t_eval=TE).states
        y0c = initial_vector(robot, robot.rest_state(), "casimir")
        alt = simulate_compiled(robot, y0c, duration=T, inputs=inputs, representation="casimir",
                                method="RK45", rtol=1e-12, t_eval=TE).states
        eq, ep = errors(robot, TE, alt, "casimir", ref_states)
        print(f"\n(tight reference check, {freq:g} Hz: casimir vs pressure at rtol 1e-12: err_q {fmt(eq)} rad, "
              f"err_p {fmt(ep)} p_s)")
        if freq == 1.0 and not args.quick:
            X, _ = _reference(robot, "pressure", "DOP853", inputs, rtol=1e-11, atol=None, dt=None)
            eq, ep = errors(robot, TE, X, "pressure", ref_states)
            print(f"(reference engine DOP853 rtol 1e-11 vs tight reference: err_q {fmt(eq)} rad, err_p {fmt(ep)} p_s)")
        rows = [
            ("ABM4 dt=1e-5", "ABM4", "compiled", {"dt": 1e-5}),
            ("RK45 rtol=1e-8", "RK45", "compiled", {"rtol": 1e-8}),
            ("RK23 rtol=1e-6", "RK23", "compiled", {"rtol": 1e-6}),
            ("ROS23 rtol=1e-6 (Rosenbrock, exact Jacobian)", "ROS23", "compiled", {"rtol": 1e-6}),
            ("RK45, scalar rtol=1e-3 atol=1e-6 (paper-like)", "RK45", "compiled",
             {"rtol": 1e-3, "atol": 1e-6, "_reps": REPS + ("casimir-area",)}),
        ]
        if not args.quick:
            rows += [
                ("RK45 rtol=1e-8 (scipy)", "RK45", "reference", {"rtol": 1e-8}),
                ("LSODA rtol=1e-8 (scipy)", "LSODA", "reference", {"rtol": 1e-8}),
                ("RK45 scalar rtol=1e-3 atol=1e-6 (scipy)", "RK45", "reference",
                 {"rtol": 1e-3, "atol": 1e-6, "_reps": REPS + ("casimir-area",)}),
            ]
            if freq == 1.0:
                # 2e5 Python RHS calls per run (about 25 s): one trial.
                rows.append(("ABM4 dt=1e-5 (Python loop, 1 trial)", "ABM4", "reference", {"dt": 1e-5, "_trials": 1}))
        table(robot, inputs, ref_states, rows, args.trials, args.reference_trials if not args.quick else 1, title)
        work_precision(robot, inputs, ref_states, max(1, args.trials // 2), f"{freq:g} Hz",
                       plot=None if not args.plot else args.plot.replace(".png", f"_{freq:g}Hz.png"))


if __name__ == "__main__":
    main()
