"""Layer 9, applications: the command line (``hydropin ...``), the paper's experiments, worked design studies,
the HyQ quadruped. The only layer that may import the :mod:`hydropin` facade.
"""
