"""The plant around the cylinders, written once for both engines (docs/control.md).

Elements (:mod:`.base`, :mod:`.elements`): controllers (:mod:`.control`) with their targets
(:mod:`.targets`), and environment loads (:mod:`.environment`): springs, contacts, walls, ground,
joint limits and friction, payloads, gravity, mimic couplings.
"""
