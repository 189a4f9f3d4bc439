"""Layer 6, simulation: checks options once, picks the engine and the integrator, runs one design or a
batch on an engine and returns results. Imports results, engines, model, io, physics, base.

- ``options``: :class:`SimOptions`, every run option with its one default;
- ``preparation``: what every run is set up from (the engine ``"auto"`` stands for, the representation,
  the initial vector, tolerances, budgets, the engine's ``RunOptions``);
- ``simulator``: :class:`Simulator` (a robot, its options and its kept set-ups), ``PreparedRun``;
- ``simulate``: ``hp.simulate`` and ``hp.prepare``, thin wrappers over the Simulator;
- ``batch``, ``batch_result``: ``hp.simulate_batch`` and its :class:`BatchResult`;
- ``auto``, ``auto_model``: ``method="auto"``, the integrator chosen from the linearised stiffness.
"""
