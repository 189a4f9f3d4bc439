"""Errors of the visualisation step; all derive from :class:`hydropin.errors.HydropinError`."""
from __future__ import annotations

import re

from hydropin.errors import HydropinError


class _OneLine:
    """Keeps the message on one line: the CLI prints it as ``hydropin: error: ...``, and texts
    quoted from Pinocchio/assimp (or a name with a line break) would otherwise spread over many."""

    def __init__(self, message="", *args):
        super().__init__(re.sub(r"\s*[\r\n]+\s*", " ", str(message)).strip(), *args)


class VizError(_OneLine, HydropinError, ValueError):
    """A robot, trajectory or option cannot be drawn or recorded (mismatch, empty, missing mesh)."""


class ViewerServerError(_OneLine, HydropinError, RuntimeError):
    """The live meshcat server could not be started or reached."""
