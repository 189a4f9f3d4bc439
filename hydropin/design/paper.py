"""Moved to :mod:`hydropin.paper.design` (the `hydropin paper` application lives in one package).

Kept so that ``from hydropin.design.paper import run_paper_design`` still works.
"""

from hydropin.paper.design import paper_section, pick_engine, run_paper_design  # noqa: F401

__all__ = ["run_paper_design", "paper_section", "pick_engine"]
