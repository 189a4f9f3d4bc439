"""Bundled robot descriptions of hydropin (package data).

The files in this package are data, not code: ``*.urdf`` robots with inline ``hydro``
annotations and ``*.hydro.toml`` sidecars for third-party URDFs (example-robot-data).
See ``README.md`` in this folder for the list and the sources of the numbers, and
``docs/annotations.md`` for the annotation format.
"""

#: The foot frames of the bundled HyQ robots (``hyq``, ``hyq_floating``), where their ground contacts go.
HYQ_FEET = ("lf_foot", "lh_foot", "rf_foot", "rh_foot")
