"""Content checks for files the tests make (figures, replays): what is in them, not their byte size."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def assert_figure(path, *, min_width: int = 300, min_height: int = 200, min_colours: int = 8) -> np.ndarray:
    """A PNG that shows a figure: readable, at least ``min_width`` x ``min_height`` pixels, with ink
    (some pixels far from the background) and several colours (curves, text). Returns the pixels."""
    from matplotlib import image  # the plot extra; tests that make figures have it

    img = image.imread(str(path))
    assert img.ndim == 3 and img.shape[0] >= min_height and img.shape[1] >= min_width, img.shape
    rgb = img[..., :3]
    background = np.median(rgb.reshape(-1, 3), axis=0)
    ink = np.abs(rgb - background).sum(axis=2) > 0.3
    assert 0.002 < ink.mean() < 0.995, f"{path}: {ink.mean():.4f} of the pixels differ from the background"
    colours = np.unique((rgb.reshape(-1, 3) * 15).round().astype(int), axis=0)
    assert len(colours) >= min_colours, f"{path}: only {len(colours)} colours"
    return img


def assert_replay(path, *names: str) -> str:
    """A self-contained meshcat replay: the viewer script, the scene commands and an animation are
    embedded, no external script is loaded, and every name given appears in the page. Returns its text."""
    text = Path(path).read_text(encoding="utf-8")
    assert text.lstrip().startswith("<!DOCTYPE html>"), text[:80]
    assert "MeshCat" in text and "handle_command" in text and "set_animation" in text
    assert "<script src=" not in text.replace(" ", ""), "the page loads an external script"
    for name in names:
        assert name in text, f"{path}: {name!r} not in the page"
    return text
