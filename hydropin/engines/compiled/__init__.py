"""The compiled engine: the single-source physics generated as C, with the time loop in C.

:mod:`.symbolic` (the robot as casadi expressions), :mod:`.rhs` (the RHS function), :mod:`.codegen`
and :mod:`.driver` (C sources), :mod:`.kernel_cache` (checked, locked, atomically written binaries),
:mod:`.engine` (:class:`CompiledEngine`), :mod:`.derived` (derived arrays in generated code) and
:mod:`.fallback` (casadi's own integrators when no C compiler is found). ``c/`` holds the loop.
"""

from hydropin.engines.compiled.engine import COMPILED_METHODS, CompiledEngine

__all__ = ["COMPILED_METHODS", "CompiledEngine"]
