"""Former home of the whole replay pipeline, now a thin facade over its step modules.

New code imports from the step modules; this module re-exports the names that tests,
``viz/README.md`` and earlier callers use as ``hydropin.viz.scene.<name>``. The data flow:

* :mod:`.replay_robot` -- robot loaded by name + trajectory -> the design it was simulated with;
* :mod:`.adapter` -- hydropin.Robot -> :class:`RobotView` (visual geometry from :mod:`.meshes`);
* :mod:`.checks` -- does the trajectory belong to the robot, can it be replayed;
* :mod:`.sampling` -- trajectory -> :class:`Frames` at the playback frame rate;
* :mod:`.poses` -- frames -> world placements of links, pins and joints;
* :mod:`.links`, :mod:`.cylinders` -- poses -> meshcat objects and tracks (:mod:`.animation`);
* :mod:`.camera` -- bounding spheres -> :class:`Framing` -> camera commands;
* :mod:`.compose` -- all of the above for one or several robots -> :class:`SceneInfo`;
* then :mod:`.recorder` (one HTML file) or :mod:`.server` (live).

Importing this module imports meshcat (through :mod:`.compose`).
"""
from __future__ import annotations

from .adapter import CylinderView, RobotView, robot_view
from .camera import Framing, frame_camera
from .checks import check_trajectory
from .compose import SceneInfo, build_scene, build_scenes
from .meshes import check_mesh_files, load_visual_model, share_dirs
from .poses import Poses, compute_poses, quat_xyzw
from .replay_robot import check_design_table, robot_for_replay
from .sampling import MAX_FRAMES, Frames, sample_frames, still_frames
from .scene_paths import ROOT, node_path, path_segment

__all__ = [
    "CylinderView", "Frames", "Framing", "MAX_FRAMES", "Poses", "ROOT", "RobotView", "SceneInfo", "build_scene",
    "build_scenes", "check_design_table", "check_mesh_files", "check_trajectory", "compute_poses", "frame_camera",
    "load_visual_model", "node_path", "path_segment", "robot_for_replay", "robot_view", "sample_frames",
    "share_dirs", "still_frames",
]

_quat_xyzw = quat_xyzw  # its name before the split (tests/test_viz.py)
