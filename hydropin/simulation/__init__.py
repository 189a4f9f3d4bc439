"""Layer 6, simulation: checks options once, picks the integrator (``method="auto"``), runs one design or a
batch on an engine and returns results. Imports results, engines, model, io, physics, base.
"""
