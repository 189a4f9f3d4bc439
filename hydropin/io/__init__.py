"""Layer 2, files: where robots are, the annotation format, write-back, atomic output paths.

Reads text into plain specifications and writes a described robot back; knows nothing of the
:class:`~hydropin.model.robot.Robot` class itself (it reads its fields). Imports physics and base.
"""
