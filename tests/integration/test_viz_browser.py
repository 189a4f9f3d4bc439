"""Recorded replays in a real browser: headless Chromium (WebGL through SwiftShader) via Playwright.

The page is seeked to fixed playback times (``viewer.animator.seek``) and screenshotted. The robot's
pixels are found by rendering the same frame with the robot hidden (exact background); a chamber's
pixels by hiding only that chamber. Skipped only where Chromium is absent *and* ``CI`` is unset: in CI
a missing browser is a failure (``.ci/run`` installs Debian's chromium).
"""
from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp

pytest.importorskip("meshcat")
from hydropin.viz import colormap
from hydropin.viz.testing import ReplayPage, require_browser, synthetic_trajectory

pytestmark = pytest.mark.browser

ROOT = ["meshcat", "hydropin"]
T_LOW, T_HIGH = 0.2, 1.8  # [s] cap pressure at 10 % and 90 % of tank -> supply; joints at +-0.59 amplitude


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    require_browser()
    robot = hp.load_robot("paper_2dof")
    traj = synthetic_trajectory(robot, duration=2.0)
    path = hp.viz.record(robot, traj, tmp_path_factory.mktemp("viz") / "paper.html", fps=30)
    with ReplayPage(path, width=800, height=600) as pg:
        yield pg


def _robot_mask(pg, t):
    img = pg.frame(t)
    pg.set_visible(ROOT, False)
    bg = pg.screenshot()
    pg.set_visible(ROOT, True)
    mask = np.abs(img.astype(int) - bg.astype(int)).sum(axis=2) > 24
    return img, mask


def _part_colour(pg, t, path):
    """Mean RGB (0..1) of the visible pixels of scene node ``path`` at time ``t``, and their count."""
    img = pg.frame(t)
    pg.set_visible(path, False)
    without = pg.screenshot()
    pg.set_visible(path, True)
    mask = np.abs(img.astype(int) - without.astype(int)).sum(axis=2) > 24
    return img[mask].mean(axis=0) / 255.0 if mask.any() else None, int(mask.sum())


def _dilate(mask, r):
    out = mask.copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            out |= np.roll(np.roll(mask, dy, axis=0), dx, axis=1)
    return out


def test_webgl_renders_and_page_is_clean(page):
    assert page.webgl_ok()
    assert page.info["frames"] == 61 and page.info["duration"] == pytest.approx(2.0)
    errors = [c for c in page.console if c.startswith(("error", "pageerror")) and "GL Driver" not in c]
    assert not errors, errors
    img = page.frame(0.0)
    assert img.std() > 5  # not a blank page


def test_robot_occupies_the_framed_region(page):
    img, mask = _robot_mask(page, T_LOW)
    h, w = mask.shape
    frac = mask.mean()
    assert 0.03 < frac < 0.6, f"robot covers {frac:.1%} of the view"
    rows, cols = np.nonzero(mask)
    # automatic framing: the robot spans a good part of the view and is roughly centred
    assert np.ptp(cols) > 0.45 * w or np.ptp(rows) > 0.45 * h
    assert abs(cols.mean() - w / 2) < 0.25 * w and abs(rows.mean() - h / 2) < 0.25 * h
    # drawn where the scene says it is: tip sphere and both cylinders project onto robot pixels
    for node in (["robot", "tip_0"], ["cylinders", "cyl1", "rod_eye"], ["cylinders", "cyl2", "piston"]):
        c, r = page.project(ROOT + node)
        assert 0 <= c < w and 0 <= r < h
        assert _dilate(mask, 3)[int(r), int(c)], f"{node} not drawn at its projected pixel ({c:.0f}, {r:.0f})"


def test_seeked_frames_differ_where_the_arm_moved(page):
    a, mask_a = _robot_mask(page, T_LOW)
    tip_a = np.array(page.project(ROOT + ["robot", "tip_0"]))
    b, mask_b = _robot_mask(page, T_HIGH)
    tip_b = np.array(page.project(ROOT + ["robot", "tip_0"]))
    assert np.linalg.norm(tip_a - tip_b) > 30, "the tip should move across the view between the two frames"
    changed = np.abs(a.astype(int) - b.astype(int)).sum(axis=2) > 24
    assert changed.mean() > 0.005
    robot_area = _dilate(mask_a | mask_b, 2)
    outside = changed & ~robot_area
    assert outside.sum() <= 0.01 * changed.sum(), "pixels away from the robot changed between frames"
    # the same frame twice is identical (seeking is deterministic)
    again = page.frame(T_LOW)
    assert np.abs(again.astype(int) - a.astype(int)).max() <= 2


@pytest.mark.parametrize("cyl", ["cyl1", "cyl2"])
def test_chamber_colours_follow_pressure(page, cyl):
    base = ROOT + ["cylinders", cyl]
    cap_low, n1 = _part_colour(page, T_LOW, base + ["cap"])
    cap_high, n2 = _part_colour(page, T_HIGH, base + ["cap"])
    head_low, n3 = _part_colour(page, T_LOW, base + ["head"])
    head_high, n4 = _part_colour(page, T_HIGH, base + ["head"])
    assert min(n1, n2, n3, n4) >= 10, f"chambers barely visible ({n1}, {n2}, {n3}, {n4} pixels)"
    # cap: tank-ish (dark blue) at T_LOW, supply-ish (yellow) at T_HIGH; head the other way round
    for low, high in ((cap_low, cap_high), (head_high, head_low)):
        assert low[2] > low[1] + 0.15, f"low pressure should look blue, got RGB {low}"
        assert high[1] > high[2] + 0.2 and high[0] > high[2] + 0.2, f"high pressure should look yellow, got {high}"
        assert np.linalg.norm(high - low) > 0.5
    # at each instant the two chambers of one cylinder are told apart
    assert np.linalg.norm(cap_low - head_low) > 0.5


def test_colour_legend_matches_colormap(page):
    css = page.page.evaluate(
        "() => getComputedStyle(document.querySelector('#hydropin-legend .bar')).backgroundImage"
    )
    first = colormap.PLASMA_STOPS[0]
    assert f"rgb({int(round(255 * first[0]))}, {int(round(255 * first[1]))}, {int(round(255 * first[2]))})" in css


def test_live_server_page_shows_the_replay(page):
    """A browser connecting to the live server gets the whole scene, animation included."""
    robot = hp.load_robot("paper_2dof")
    with hp.viz.serve(quiet=True) as live:
        live.replay(robot, synthetic_trajectory(robot))
        pg = page.browser.new_page(viewport={"width": 640, "height": 480})  # same browser, new tab
        try:
            pg.goto(live.url)
            pg.wait_for_function("viewer.animator.actions.length > 0", timeout=30000)
            n_actions = pg.evaluate("viewer.animator.actions.length")
            pg.evaluate("() => { viewer.animator.pause(); viewer.animator.seek(0.5); viewer.set_dirty(); }")
            pg.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
            colour = pg.evaluate(
                "() => viewer.scene_tree.find(['meshcat','hydropin','cylinders','cyl1','cap','<object>'])"
                ".object.material.color.toArray()")
        finally:
            pg.close()
    # links and cylinder parts move, chambers change colour: > 20 animated nodes on paper_2dof
    assert n_actions > 20
    expected = colormap.rgb_from_pressure(0.25 * 7e6, 0.0, 7e6)  # cap at t = 0.5 s of 2 s
    np.testing.assert_allclose(colour, expected, atol=0.02)
