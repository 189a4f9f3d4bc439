"""Layer 1, the physics: every equation written once against an array namespace (``xp``).

numpy numbers for the reference engine, casadi symbols for the generated C: cylinder geometry and
moment arms (:mod:`.kinematics`, :mod:`.cylinders`), chambers, valves and the real circuit
(:mod:`.hydraulics`), the assembled right-hand side (:mod:`.system`), the state representations
(:mod:`.representations`), the plant around the cylinders (:mod:`.plant`), inputs u(t)
(:mod:`.inputs`), the runtime parameter layout (:mod:`.schema`) and energy / endpoint-force terms.
Imports only :mod:`hydropin.errors` below it. Every file here is hashed into the kernel cache key.
"""
