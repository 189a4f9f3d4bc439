"""Scene-tree names: where everything drawn lives under ``/meshcat``, and user names as path segments.

Used by every drawing step (:mod:`.links`, :mod:`.cylinders`, :mod:`.compose`) and by the callers
that clear the scene before drawing (:func:`hydropin.viz.draw`, :mod:`.server`).
"""
from __future__ import annotations

ROOT = "hydropin"  # scene-tree node under /meshcat that holds everything we draw


def path_segment(name: str, taken=None) -> str:
    """A user name (link, cylinder) as one meshcat scene-path segment.

    ``/`` would split it into several nodes and ``<object>`` is meshcat's own node name; both are
    replaced. With ``taken`` (a set), a name already used gets a ``~2``, ``~3``... suffix (then
    added to ``taken``). The viewer shows segments as text (dat.GUI text nodes), so no HTML
    escaping is done here: that happens where text enters the page (:mod:`.recorder`).
    """
    seg = str(name).replace("/", "_") or "_"
    if seg == "<object>":
        seg = "_object_"
    if taken is not None:
        base, k = seg, 2
        while seg in taken:
            seg, k = f"{base}~{k}", k + 1
        taken.add(seg)
    return seg


def node_path(node) -> str:
    """Scene path (``/meshcat/...``) of a visualizer node."""
    return node.path.lower()
