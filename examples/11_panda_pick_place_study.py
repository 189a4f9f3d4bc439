"""11. A design study on an example-robot-data arm: the Franka Panda with three hydraulic cylinders
(robots/panda_3cyl.hydro.toml: slew, shoulder, elbow; its other joints electric) carries 2 kg from a pick to a
place posture. Where should the cylinders attach for tight tracking, little pump energy and a large static
force capacity at both postures?

NSGA-II over six attachment coordinates, a pick from the Pareto front, written back and replayed. The same
as ``hydropin design-study panda_pick_place``. Needs example-robot-data.

Usage: python 11_panda_pick_place_study.py         (HYDROPIN_QUICK=1: the CI budget, 12 designs)
"""

import os

from hydropin.apps.studies import run_study

budget = "ci" if os.environ.get("HYDROPIN_QUICK") == "1" else "full"
report = run_study("panda_pick_place", "example-output/11_panda_pick_place", budget=budget)
print(report.summary())
