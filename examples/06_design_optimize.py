"""6. Optimise the cylinder attachments of paper_2dof (paper §V, Case I) with the paper's PSO,
then with scipy's differential evolution on the same problem, and draw the optimised arm.

Usage: python 06_design_optimize.py [ITERATIONS] [ENGINE]     (ENGINE: auto, compiled, reference)
HYDROPIN_QUICK=1 runs 3 iterations.
"""

import os
import sys
from pathlib import Path

import hydropin as hp
from hydropin.design import DesignProblem, planar_arm_space, pso, run_differential_evolution
from hydropin.design.plots import draw_arm, plot_convergence
from hydropin.engines import resolve_engine as pick_engine

quick = os.environ.get("HYDROPIN_QUICK") == "1"
iterations = int(sys.argv[1]) if len(sys.argv) > 1 else (3 if quick else 50)
engine = pick_engine(sys.argv[2] if len(sys.argv) > 2 else "auto")

robot = hp.load_robot("paper_2dof")
space = planar_arm_space(robot)                       # a1, a2, b1, b2 with the paper's bounds
problem = DesignProblem(robot, space, ("e1", "e2", "e3"), "I", representation="casimir", engine=engine)
print("nominal objectives:", problem.nominal_values)

res = pso(problem, n_particles=10, iterations=iterations, seed=0)   # inertia 1, c1 = c2 = 0.4
print(f"PSO ({engine}): {res.n_evaluations} designs in {res.wall_time:.2f} s ->",
      {n: round(float(x), 4) for n, x in zip(space.names, res.x)}, f"F = {res.score:.4f}")

de = run_differential_evolution(problem, maxiter=2 if quick else 10, popsize=3, seed=0)
print(f"scipy DE: {de.n_evaluations} designs -> F = {de.score:.4f}")

out = Path("example-output")
plot_convergence(res, out / "06_convergence.png")
draw_arm([robot, space.robot_at(robot, res.x)], out / "06_arms.png", labels=["nominal", "Case I optimum"])
res.save(out / "06_history.npz")
print("wrote", out / "06_convergence.png", out / "06_arms.png")
