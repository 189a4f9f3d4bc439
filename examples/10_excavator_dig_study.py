"""10. A design study on a real machine: where should excavator_3dof's boom, stick and bucket cylinders
attach so that the bucket digs hard into a wall, without slowing the approach or wasting pump energy?

The excavator moves its teeth to a wall under a joint-space position loop and pushes; NSGA-II searches six
attachment coordinates; a design is picked from the Pareto front by weights, written back (sidecar and
URDF) and replayed next to the nominal one. The same as ``hydropin design-study excavator_dig``.

Usage: python 10_excavator_dig_study.py            (HYDROPIN_QUICK=1: the CI budget, 12 designs)
"""

import os

from hydropin.apps.studies import run_study

budget = "ci" if os.environ.get("HYDROPIN_QUICK") == "1" else "full"
report = run_study("excavator_dig", "example-output/10_excavator_dig", budget=budget)
print(report.summary())
