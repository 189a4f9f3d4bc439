"""Engines evaluate the state derivative and own the time loop: ``reference`` (numpy + pin.aba) and ``compiled``."""

ENGINES = ("reference", "compiled")
