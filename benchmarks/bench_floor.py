"""Floor: the generic compiled engine against a hand-derived closed-form 2-link RHS, same path.

Both RHS go through the same casadi builder (hydraulics identical), code generator, gcc flags and
C time loop; only the rigid-body part differs (symbolic Featherstone ABA from the Pinocchio
model vs M, c, g written out). First the closed form is checked against the generic RHS at random
states, then 1 s of paper_2dof (u = 0.001 sin(2π·300 t)) is timed with fixed-step RK4
(dt = 1e-5) and RK45 (rtol 1e-8), median of the trials.

Usage::

    python benchmarks/bench_floor.py [--trials 11]
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import machine, median_time, sine_input
from floor_2link import ClosedForm2Link

import hydropin as hp
from hydropin.engines.compiled.codegen import build_kernel, kernel_key
from hydropin.engines.compiled.engine import encode_input, get_kernel
from hydropin.engines.compiled.rhs import ParamLayout, build_rhs_function, pack_params, topology_key
from hydropin.simulation.simulate import default_atol, initial_vector


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=11)
    args = ap.parse_args()
    robot = hp.load_robot("paper_2dof")
    print(f"Machine: {machine()}\n")
    print("| form | RHS instructions generic / floor | RK4 dt=1e-5 generic [ms] | floor [ms] | ratio | "
          "per RK4 step generic / floor [ns] | RK45 rtol=1e-8 generic [ms] | floor [ms] | ratio |")
    print("|---|---|---:|---:|---:|---|---:|---:|---:|")
    lay = ParamLayout(robot.m, robot.nv)
    inputs = sine_input(300.0)
    code = encode_input(inputs, robot.m)
    rng = np.random.default_rng(7)
    for rep in ("pressure", "casimir", "reduced"):
        mech = ClosedForm2Link(robot)
        f_floor = build_rhs_function(robot, rep, mechanics=mech)
        f_gen = build_rhs_function(robot, rep)
        floor = build_kernel(kernel_key("floor-2link", topology_key(robot, rep, with_external_force=False)),
                             lambda f_floor=f_floor: f_floor, nx=robot.nx, nu=robot.m, np_=lay.size, nq=robot.nq)
        gen = get_kernel(robot, rep).impl
        P = pack_params(robot)
        worst = 0.0
        for _ in range(20):  # the floor computes the same RHS
            q = robot.q_nominal + 0.1 * rng.standard_normal(2)
            st = robot.state(q, rng.standard_normal(2))
            x = st.vector(robot, rep)
            u = 1e-3 * rng.uniform(-1, 1, 2)
            a, b = floor.eval_rhs(x, u, P), gen.eval_rhs(x, u, P)
            worst = max(worst, np.max(np.abs(a - b) / (np.abs(b) + 1e-9)))
        assert worst < 1e-9, f"closed-form floor disagrees with the generic RHS ({worst:.2e})"
        y0 = initial_vector(robot, robot.rest_state(), rep)
        atol = default_atol(robot, rep, 1e-8)
        te = np.array([0.0, 1.0])
        res = {}
        for name, k in (("gen", gen), ("floor", floor)):
            def rk4(k=k, y0=y0, P=P, atol=atol, te=te):
                return k.simulate("RK4", y0, P, t0=0.0, t1=1.0, dt=1e-5, rtol=0.0, atol=atol, first_step=0.0,
                                  max_step=np.inf, max_steps=10**9, input_kind=code[0], input_n=code[1],
                                  input_data=code[2], t_eval=te)

            def rk45(k=k, y0=y0, P=P, atol=atol, te=te):
                return k.simulate("RK45", y0, P, t0=0.0, t1=1.0, dt=0.0, rtol=1e-8, atol=atol, first_step=0.0,
                                  max_step=np.inf, max_steps=10**9, input_kind=code[0], input_n=code[1],
                                  input_data=code[2], t_eval=te)

            res[name] = (median_time(rk4, args.trials)[0], median_time(rk45, args.trials)[0])
        g4, f4 = res["gen"][0], res["floor"][0]
        g45, f45 = res["gen"][1], res["floor"][1]
        print(f"| {rep} | {f_gen.n_instructions()} / {f_floor.n_instructions()} | {g4 * 1e3:.3g} | {f4 * 1e3:.3g} | "
              f"{g4 / f4:.2f}x | {g4 / 1e5 * 1e9:.0f} / {f4 / 1e5 * 1e9:.0f} | {g45 * 1e3:.3g} | {f45 * 1e3:.3g} | "
              f"{g45 / f45:.2f}x |",
              flush=True)
    print(f"\n(closed form checked against the generic RHS at 20 random states per form; trials {args.trials})")


if __name__ == "__main__":
    main()
