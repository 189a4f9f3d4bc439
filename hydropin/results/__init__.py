"""Layer 5, results: the :class:`~hydropin.results.trajectory.Trajectory`, its derived arrays, summaries,
validity warnings and plots. Imports engines, model, io, physics, base.
"""
