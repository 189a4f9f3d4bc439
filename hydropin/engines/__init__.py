"""Engines evaluate the state derivative and own the time loop (the interface: :mod:`hydropin.engines.base`).

- ``reference``: the single-source physics with numpy + ``pinocchio.aba`` and a Python loop;
- ``compiled``: the same physics generated as C, with the whole time loop in C;
- ``auto``: ``compiled`` when casadi is installed (it runs even without a C compiler, in
  casadi's virtual machine), else ``reference``.
"""

from __future__ import annotations

import importlib.util

from hydropin.engines.base import Engine
from hydropin.engines.compiled.engine import CompiledEngine
from hydropin.engines.compiled.symbolic import model_fingerprint
from hydropin.engines.reference import ReferenceEngine
from hydropin.errors import OptionError

__all__ = ["ENGINES", "Engine", "get_engine", "resolve_engine", "model_fingerprint"]

ENGINES: dict[str, Engine] = {"reference": ReferenceEngine(), "compiled": CompiledEngine()}


def resolve_engine(name: str = "auto") -> str:
    """The engine ``name`` stands for: ``"auto"`` picks ``"compiled"`` when casadi can be imported."""
    if name == "auto":
        return "compiled" if importlib.util.find_spec("casadi") is not None else "reference"
    return name


def get_engine(name: str) -> Engine:
    """The engine called ``name`` (``"reference"``, ``"compiled"`` or ``"auto"``)."""
    if isinstance(name, str):
        name = resolve_engine(name)
    if not isinstance(name, str) or name not in ENGINES:
        raise OptionError(f"unknown engine {name!r}; choose one of {list(ENGINES)} (or 'auto').")
    return ENGINES[name]
