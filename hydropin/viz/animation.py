"""Animation of the replay: per-frame :class:`Track` values of drawn nodes -> one meshcat ``Animation``.

The drawing steps (:mod:`.links`, :mod:`.cylinders`) emit tracks; :mod:`.compose` gathers those of
every robot into one animation that shares the playback clock (meshcat's time slider).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from meshcat.animation import Animation, AnimationClip, AnimationTrack


@dataclass
class Track:
    """Values of one property of one scene node at every frame."""

    path: str  # scene path below /meshcat/<ROOT>
    prop: str
    jstype: str
    values: np.ndarray  # (F, k)


def build_animation(parts, fps: float) -> Animation:
    """One meshcat animation of every robot's tracks.

    Parameters
    ----------
    parts : iterable of (meshcat.Visualizer, (F,) array, list of Track)
        A robot's node, its animation key times [frames] and its tracks (paths relative to the node).
    fps : float
        Frames per second of the playback.
    """
    anim = Animation(default_framerate=fps)
    for root, key, tracks in parts:
        times = [float(v) for v in key]
        n = len(times)
        for tr in tracks:
            p = root[tr.path].path
            clip = anim.clips.get(p)
            if clip is None:
                clip = anim.clips[p] = AnimationClip(fps=fps)
            vals = [[float(v) for v in row] for row in np.asarray(tr.values).reshape(n, -1)]
            clip.tracks[tr.prop] = AnimationTrack(tr.prop, tr.jstype, list(times), vals)
    return anim
