"""Step by step (issue 26): the cost of ``hp.Simulator.step`` against the C loop's own, environments per
second for 1 to 4096 environments on 1 and 2 threads, and the same rollout in Exudyn (its step hook).

paper_2dof, the control period dt = 1 ms, RK4 with one step per period (the same integrator everywhere),
valve commands piecewise constant: a new random command (uniform within ±1 mm) each period, held over it.

1. **Per step.** 1000 ``sim.step(u_k)`` calls, reading ``sim.q`` after each (a control loop's use), against
   one ``hp.simulate`` of the same 1 s piecewise-constant input (``hp.inputs.piecewise_constant``, built
   inline, ``t_eval`` every 1 ms, ``traj.q`` read), and against that run's C loop alone
   (``traj.stats["wall_time"]``). Interleaved trials, medians; the two runs' q are compared (the issue asks
   ≤ 1e-8 rad; the stepping is built to give the same bits).
2. **Many environments.** ``hp.Simulator(n_envs=N, threads=T)``: each period a fresh random command per
   environment (``rng.uniform`` inline), one ``sim.step``, ``sim.q`` read. Environment-steps per second for
   N = 1 … 4096 and T = 1, 2; the ratio of N = 256 to N = 1 (the issue asks ≥ 30x). Also through the
   gymnasium vector environment ``hydropin/PaperArmReach-v0`` (observation, reward, autoreset included).
3. **Exudyn**, the peer (``_exudyn_arm.py``: the same arm and chamber equations, ``HydraulicActuatorSimple``),
   with its step hook: a ``preStepUserFunction`` sets the valve opening of the coming step from the same
   piecewise-constant commands; ``RK44`` at h = 1 ms (the same integrator and step), and
   ``GeneralizedAlpha`` (its default) at h = 1 ms. Exudyn has no batch of systems: N environments are N
   systems solved one after the other, so its environment-steps per second are those of one environment.
   Timed as its user runs it: the system built once, then ``SolveDynamic`` of 1 s with the hook.

Usage::

    python benchmarks/bench_stepping.py [--trials 5] [--envs 1,4,16,64,256,1024,4096] [--no-exudyn]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings

import numpy as np
from _common import machine

import hydropin as hp

DT = 1e-3
STEPS = 1000
U_MAX = 1e-3


def commands(rng, steps: int, m: int, same: bool = False) -> np.ndarray:
    """Random piecewise-constant valve commands (steps, m) [m]; ``same``: one command for every valve."""
    u = rng.uniform(-U_MAX, U_MAX, (steps, 1 if same else m))
    return np.repeat(u, m, axis=1) if same else u


def stepped(robot, x0, us):
    """1000 step() calls as a control loop makes them: (q (K, nq), wall [s])."""
    t0 = time.perf_counter()
    sim = hp.Simulator(robot, dt=DT, method="RK4", substeps=1)
    sim.reset(x0)
    q = np.empty((len(us), robot.nq))
    for k in range(len(us)):
        sim.step(us[k])
        q[k] = sim.q
    return q, time.perf_counter() - t0


def stepped_loop_only(sim, x0, us):
    """The same loop on a Simulator built beforehand (the construction is paid once per program)."""
    t0 = time.perf_counter()
    sim.reset(x0)
    q = np.empty((len(us), sim.robot.nq))
    for k in range(len(us)):
        sim.step(us[k])
        q[k] = sim.q
    return q, time.perf_counter() - t0


def whole_run(robot, x0, us):
    """One hp.simulate of the same input: (q (K, nq) at the period ends, wall [s], C loop [s])."""
    t0 = time.perf_counter()
    ts = DT * np.arange(len(us))
    traj = hp.simulate(robot, x0, DT * len(us), hp.inputs.piecewise_constant(ts, us), method="RK4", dt=DT,
                       engine="compiled", t_eval=DT * np.arange(len(us) + 1))
    q = traj.q[1:]
    return q, time.perf_counter() - t0, float(traj.stats["wall_time"])


def per_step(robot, trials: int) -> dict:
    x0 = robot.rest_state()
    rng = np.random.default_rng(0)
    us = commands(rng, STEPS, robot.m)
    whole_run(robot, x0, us)                    # kernels built and loaded once, outside the timing
    sim = hp.Simulator(robot, dt=DT, method="RK4", substeps=1)
    stepped_loop_only(sim, x0, us)
    rows = {"step": [], "step_built": [], "simulate": [], "c_loop": []}
    dq = 0.0
    for _ in range(trials):                      # interleaved
        qa, w = stepped_loop_only(sim, x0, us)
        rows["step"].append(w)
        _, w = stepped(robot, x0, us)
        rows["step_built"].append(w)
        qb, w, c = whole_run(robot, x0, us)
        rows["simulate"].append(w)
        rows["c_loop"].append(c)
        dq = max(dq, float(np.max(np.abs(qa - qb))))
    med = {k: statistics.median(v) for k, v in rows.items()}
    print(f"\n## 1. Per step: {STEPS} step() calls of {DT * 1e3:g} ms vs one {STEPS * DT:g} s hp.simulate "
          f"(paper_2dof, RK4, one step per period, random piecewise-constant commands; median of {trials})\n")
    print("| run | wall [ms] | per period [µs] | vs hp.simulate | vs its C loop |")
    print("|---|---:|---:|---:|---:|")
    for key, label in (("step", "1000 × sim.step (Simulator built before), q read each step"),
                       ("step_built", "the same, the Simulator built in the timing"),
                       ("simulate", "hp.simulate, piecewise-constant input built inline, q read"),
                       ("c_loop", "the C loop of that run (stats['wall_time'])")):
        w = med[key]
        print(f"| {label} | {w * 1e3:.2f} | {w / STEPS * 1e6:.2f} | {w / med['simulate']:.2f}x | "
              f"{w / med['c_loop']:.2f}x |")
    print(f"\nmax |q_step − q_simulate| over the 1000 periods: {dq:.3g} rad (issue: ≤ 1e-8)")
    print(f"**ratio 1000 step() / one 1 s run: {med['step'] / med['simulate']:.2f}x** (issue: ≤ 3x); "
          f"per-call overhead over the C loop: {(med['step'] - med['c_loop']) / STEPS * 1e6:.2f} µs")
    return med


def rollout(robot, n: int, threads: int, steps: int, seed: int = 0) -> float:
    """Env-steps per second of a random-policy rollout of ``n`` environments (after one warm-up step)."""
    sim = hp.Simulator(robot, dt=DT, n_envs=n, threads=threads, method="RK4", substeps=1)
    sim.reset()
    rng = np.random.default_rng(seed)
    sim.step(rng.uniform(-U_MAX, U_MAX, (n, robot.m)))
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step(rng.uniform(-U_MAX, U_MAX, (n, robot.m)))
        q = sim.q
    wall = time.perf_counter() - t0
    assert np.all(np.isfinite(q))
    return n * steps / wall


def gym_rollout(n: int, steps: int) -> float:
    import gymnasium

    import hydropin.envs  # noqa: F401  (registers the environments)

    venv = gymnasium.make_vec("hydropin/PaperArmReach-v0", num_envs=n, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    venv.action_space.seed(0)
    venv.step(venv.action_space.sample())
    t0 = time.perf_counter()
    for _ in range(steps):
        venv.step(venv.action_space.sample())
    return n * steps / (time.perf_counter() - t0)


def many(robot, env_counts, trials: int, with_gym: bool) -> dict:
    """Env-steps/s of every (N, threads) in ``trials`` interleaved rounds (each round runs every contender
    once, in turn); ratios to one environment are taken per round, then the median."""
    keys = [(n, t) for n in env_counts for t in (1, 2)] + ([(n, "gym") for n in env_counts] if with_gym else [])
    steps = {n: int(max(20, min(1000, 100_000 // n))) for n in env_counts}
    runs = {k: [] for k in keys}
    for _ in range(trials):
        for n, t in keys:
            runs[n, t].append(gym_rollout(n, steps[n]) if t == "gym" else rollout(robot, n, t, steps[n]))
    rates = {k: statistics.median(v) for k, v in runs.items()}
    print("\n## 2. Environments stepped together: env-steps per second (random commands each period; median of "
          f"{trials} interleaved rounds)\n")
    gym_col = " gymnasium vector env, 1 thread |" if with_gym else ""
    print("| environments | steps timed | 1 thread | 2 threads |" + gym_col
          + " N / one (1 thread) | N / one (2 threads) |")
    print("|---:|---:|---:|---:|" + ("---:|" if with_gym else "") + "---:|---:|")
    ratio = {}
    for n in env_counts:
        for t in (1, 2):
            if (1, 1) in runs:
                ratio[n, t] = statistics.median(a / b for a, b in zip(runs[n, t], runs[1, 1]))
        text = f"| {n} | {steps[n]} | {rates[n, 1]:.3g} | {rates[n, 2]:.3g} |"
        if with_gym:
            text += f" {rates[n, 'gym']:.3g} |"
        text += f" {ratio.get((n, 1), float('nan')):.1f}x | {ratio.get((n, 2), float('nan')):.1f}x |"
        print(text, flush=True)
    if (256, 1) in ratio:
        for t in (1, 2):   # the 256 environments "in one call, with a thread pool option": both said
            per_round = [a / b for a, b in zip(runs[256, t], runs[1, 1])]
            print(f"\n**ratio 256 environments together ({t} thread{'s' if t > 1 else ''}) / one alone: "
                  f"{ratio[256, t]:.1f}x** (rounds {min(per_round):.1f}–{max(per_round):.1f}; issue: ≥ 30x)")
    rates["ratio"] = ratio
    return rates


def exudyn(robot, trials: int) -> dict:
    from _exudyn_arm import ExudynArm  # beside this script

    rng = np.random.default_rng(0)
    us = commands(rng, STEPS, robot.m, same=True)
    knots = us[:, 0]

    def policy(t):      # the command of the period the sampled time falls in (Exudyn samples mid-step)
        return knots[min(int(t / DT), STEPS - 1)]

    out = {}
    print("\n## 3. Exudyn, the peer: the same 1 s rollout with its step hook (one environment; Exudyn has no "
          f"batch); median of {trials} rounds, each timing Exudyn and hydropin's rollouts in turn\n")
    print("| Exudyn solver | h [ms] | build [ms] | SolveDynamic [ms] | env-steps/s | max |q − q_hydropin| [rad] | "
          "hydropin 1 env / it | hydropin 256 envs / it |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    x0 = robot.rest_state()
    q_hp, _, _ = whole_run(robot, x0, us)
    for solver in ("RK44", "GeneralizedAlpha"):
        builds, solves, one, batch, dq = [], [], [], [], float("nan")
        for _ in range(trials):
            t0 = time.perf_counter()
            arm = ExudynArm(robot, policy, STEPS * DT, solver=solver, h=DT, period=DT)
            t1 = time.perf_counter()
            t, q, *_ = arm.solve()
            solves.append(time.perf_counter() - t1)
            builds.append(t1 - t0)
            k = np.rint(t / DT).astype(int)
            ok = (k >= 1) & (k <= STEPS)
            dq = float(np.max(np.abs(q[ok] - q_hp[k[ok] - 1])))
            rate = STEPS / solves[-1]
            one.append(rollout(robot, 1, 1, STEPS) / rate)
            batch.append(rollout(robot, 256, 1, 390) / rate)
        solve = statistics.median(solves)
        out[solver] = (STEPS / solve, statistics.median(one), statistics.median(batch))
        print(f"| {solver} | {DT * 1e3:g} | {statistics.median(builds) * 1e3:.1f} | {solve * 1e3:.2f} | "
              f"{STEPS / solve:.3g} | {dq:.2g} | {out[solver][1]:.2f}x | {out[solver][2]:.0f}x |", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--envs", default="1,4,16,64,256,1024,4096")
    ap.add_argument("--no-exudyn", action="store_true")
    ap.add_argument("--no-gym", action="store_true")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", hp.HydropinWarning)
    print(machine())
    robot = hp.load_robot("paper_2dof")
    med = per_step(robot, args.trials)
    rates = many(robot, [int(s) for s in args.envs.split(",")], args.trials, not args.no_gym)
    peer = {} if args.no_exudyn else exudyn(robot, args.trials)
    print("\n## Ratios (this run)\n")
    print(f"- 1000 step() / one 1 s hp.simulate: {med['step'] / med['simulate']:.2f}x (≤ 3x asked)")
    print(f"- 1000 step() / that run's C loop: {med['step'] / med['c_loop']:.2f}x")
    if (256, 1) in rates["ratio"]:
        print(f"- 256 environments / one: {rates['ratio'][256, 1]:.1f}x env-steps/s on 1 thread, "
              f"{rates['ratio'][256, 2]:.1f}x on 2 (≥ 30x asked)")
    for solver, (_, one, batch) in peer.items():
        print(f"- hydropin one environment stepped / Exudyn {solver} with its hook: {one:.2f}x env-steps/s; "
              f"256 environments stepped together / Exudyn {solver}: {batch:.0f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
