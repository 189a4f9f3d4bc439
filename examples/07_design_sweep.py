"""7. A resumable Latin-hypercube sweep over paper_2dof's attachments, stored in SQLite, run on
a process pool, loaded with pandas and drawn as an objective map.

Usage: python 07_design_sweep.py [N] [WORKERS]
Run it twice: the second run finds the database and (with resume=True) computes nothing new.
HYDROPIN_QUICK=1 sweeps 12 designs.
"""

import os
import sys
from pathlib import Path

import hydropin as hp
from hydropin.design import DesignProblem, SweepPlan, export, load_dataframe, planar_arm_space, run_sweep, space_to_toml
from hydropin.design.plots import plot_objective_map
from hydropin.engines import resolve_engine

if __name__ == "__main__":      # process pools re-import the main module on some platforms
    quick = os.environ.get("HYDROPIN_QUICK") == "1"
    n = int(sys.argv[1]) if len(sys.argv) > 1 else (12 if quick else 200)
    workers = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    out = Path("example-output")
    out.mkdir(exist_ok=True)

    robot = hp.load_robot("paper_2dof")
    space = planar_arm_space(robot)
    # the same space as a TOML file, for `hydropin sweep paper_2dof --space ... --db ...`
    (out / "07_space.toml").write_text(space_to_toml(space, sweep={"method": "lhs", "n": n, "seed": 0},
                                                     objectives={"case": "I"}))
    problem = DesignProblem(robot, space, weights="I", engine=resolve_engine("auto"))
    summary = run_sweep(problem, SweepPlan("lhs", n=n, seed=0), out / "07_sweep.sqlite", workers=workers, resume=True)
    print(summary)

    df = load_dataframe(out / "07_sweep.sqlite")
    print(df[["a1", "a2", "b1", "b2", "status", "score", "e1", "e2", "e3"]].sort_values("score").tail(3))
    export(out / "07_sweep.sqlite", out / "07_sweep.csv")
    plot_objective_map(df, "a1", "b1", out / "07_map.png")
    print("wrote", out / "07_sweep.csv", out / "07_map.png")
