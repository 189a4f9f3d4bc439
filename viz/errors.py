"""Errors of the visualisation step; all derive from :class:`hydropin.errors.HydropinError`."""
from __future__ import annotations

from hydropin.errors import HydropinError


class VizError(HydropinError, ValueError):
    """A robot, trajectory or option cannot be drawn or recorded (mismatch, empty, missing mesh)."""


class ViewerServerError(HydropinError, RuntimeError):
    """The live meshcat server could not be started or reached."""
