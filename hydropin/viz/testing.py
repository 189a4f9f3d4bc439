"""Helpers for testing replays: a synthetic trajectory with large, known motion and pressures, and
a headless Chromium page (Playwright, Debian's ``/usr/bin/chromium``) that seeks recorded HTML.

Not imported by :mod:`hydropin.viz`; used by ``tests/test_viz*.py`` and ``benchmarks/bench_viz.py``.
"""
from __future__ import annotations

import io
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from hydropin.physics.kinematics import cylinder_kinematics
from hydropin.results.trajectory import Trajectory, robot_metadata

#: Chromium flags that give WebGL through SwiftShader in a headless container (ecosystem.md).
#: ``--use-gl=swiftshader`` gives a blank page: do not add it.
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]


def chromium_path() -> str | None:
    """Path of a Chromium binary: ``HYDROPIN_CHROMIUM`` if set (None if that is not a file),
    else ``/usr/bin/chromium``, else ``chromium`` / ``chromium-browser`` on PATH."""
    override = os.environ.get("HYDROPIN_CHROMIUM")
    if override:
        return override if Path(override).is_file() else None
    if Path("/usr/bin/chromium").is_file():
        return "/usr/bin/chromium"
    for name in ("chromium", "chromium-browser"):
        p = shutil.which(name)
        if p:
            return p
    return None


def require_browser() -> None:
    """Skip the calling test when playwright or chromium is missing locally; fail under CI.

    CI (``$CI`` set and not "0"/"false"/"no") installs both, so a missing one there is an error,
    never a silent skip.
    """
    import pytest  # only test code calls this

    try:
        import playwright  # noqa: F401
    except ImportError:
        missing = "the playwright package"
    else:
        missing = None if chromium_path() else "a chromium binary (/usr/bin/chromium)"
    if missing is None:
        return
    if os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no"):
        pytest.fail(f"CI is set but {missing} is missing: install it (apt-get install -y chromium; "
                    "pip install playwright)")
    pytest.skip(f"{missing} not installed locally (apt-get install -y chromium); never skipped under CI")


def synthetic_trajectory(robot, *, duration: float = 2.0, n: int = 401, amplitude: float = 0.25):
    """A :class:`hydropin.Trajectory` with large, smooth, kinematically consistent motion.

    Every joint swings as ``q_nom + amplitude * sin(2 pi t / duration)`` [rad]; ``x`` is the exact
    piston displacement of that motion; cylinder i's cap pressure ramps linearly from tank
    (t = 0) to supply (t = duration) and its head pressure the other way, so colours are known.

    Parameters
    ----------
    robot : hydropin.Robot
    duration : float [s]
    n : int
        Number of samples.
    amplitude : float [rad or m]
    """
    model = robot.model
    t = np.linspace(0.0, duration, n)
    q_nom = np.asarray(robot.q_nominal, dtype=float)
    if model.nq != model.nv:
        raise ValueError("synthetic_trajectory supports nq == nv robots only")
    q = q_nom[None, :] + amplitude * np.sin(2 * np.pi * t / duration)[:, None] * np.ones(model.nq)
    data = model.createData()
    x = np.array([cylinder_kinematics(robot, qk, data=data).x for qk in q])
    m = robot.m
    pt, ps = robot.fluid.tank_pressure, robot.fluid.supply_pressure
    ramp = (t / duration)[:, None] * np.ones(m)
    p_cap = pt + (ps - pt) * ramp
    p_head = ps - (ps - pt) * ramp
    force = p_cap * robot.params.cap_area - p_head * robot.params.head_area
    z = lambda *s: np.zeros((n,) + s)  # noqa: E731
    return Trajectory(
        t=t, q=q, v=np.gradient(q, t, axis=0), p_cap=p_cap, p_head=p_head, casimir_cap=p_cap.copy(),
        casimir_head=p_head.copy(), x=x, xdot=np.gradient(x, t, axis=0), u=z(m), flow_cap=z(m),
        flow_head=z(m), force=force, tau=z(model.nv), ee_position=z(0), ee_force=z(0), external_force=z(3),
        energy=z(), power_damping=z(), power_friction=z(), power_external=z(), power_hydraulic=z(),
        states=np.hstack([q, np.gradient(q, t, axis=0), p_cap, p_head]), representation="pressure",
        stats={"method": "synthetic"}, **robot_metadata(robot),  # name, fingerprints, cylinder table
    )


class ReplayPage:
    """A recorded replay opened in headless Chromium; seek, hide parts, screenshot as arrays.

    Use as a context manager: ``with ReplayPage(path) as page: img = page.frame(0.5)``.
    """

    def __init__(self, html_path, *, width: int = 800, height: int = 600, executable: str | None = None):
        self.path = Path(html_path).resolve()
        self.width, self.height = width, height
        self.executable = executable or chromium_path()
        self._tmp = None

    def __enter__(self):
        from playwright.sync_api import sync_playwright  # optional test dependency: only to open a page

        if self.executable is None:
            raise RuntimeError("no chromium binary found (install Debian's chromium: apt-get install -y chromium)")
        self._tmp = tempfile.TemporaryDirectory(prefix="hydropin-chromium-")
        self._pw = sync_playwright().start()
        try:
            self.browser = self._pw.chromium.launch(
                executable_path=self.executable, headless=True, args=CHROMIUM_FLAGS[1:],
            )
            self.page = self.browser.new_page(viewport={"width": self.width, "height": self.height})
            self.console = []
            self.page.on("console", lambda msg: self.console.append(f"{msg.type}: {msg.text}"))
            self.page.on("pageerror", lambda exc: self.console.append(f"pageerror: {exc}"))
            self.page.goto(self.path.as_uri())
            self.page.wait_for_function("window.hydropin_ready === true", timeout=30000)
            # hide the GUI panel and the legend: screenshots compare only the 3D view
            self.page.evaluate(
                "() => { viewer.gui.domElement.style.display = 'none';"
                " const l = document.getElementById('hydropin-legend'); if (l) l.style.display = 'none'; }"
            )
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc):
        try:
            if getattr(self, "browser", None) is not None:
                self.browser.close()
        finally:
            if getattr(self, "_pw", None) is not None:
                self._pw.stop()
            if self._tmp is not None:
                self._tmp.cleanup()

    @property
    def info(self) -> dict:
        return self.page.evaluate("() => window.hydropin_info")

    def webgl_ok(self) -> bool:
        return bool(self.page.evaluate(
            "() => { const gl = viewer.renderer.getContext(); return !!gl && !gl.isContextLost(); }"
        ))

    def seek(self, t: float) -> None:
        """Pause and show playback time ``t`` [s] (deterministic frame)."""
        self.page.evaluate("(t) => { viewer.animator.pause(); viewer.animator.seek(t); viewer.set_dirty(); }", t)
        self._settle()

    def set_visible(self, path: list[str], visible: bool) -> None:
        self.page.evaluate(
            "([p, v]) => { viewer.scene_tree.find(p).object.visible = v; viewer.set_dirty(); }", [path, visible]
        )
        self._settle()

    def project(self, path: list[str]) -> tuple[float, float]:
        """Pixel (column, row) of the world origin of scene node ``path`` in the current view."""
        return tuple(self.page.evaluate(
            """(p) => { const o = viewer.scene_tree.find(p).object; o.updateWorldMatrix(true, false);
                const v = new MeshCat.THREE.Vector3(); o.getWorldPosition(v); v.project(viewer.camera);
                return [(v.x + 1) / 2 * window.innerWidth, (1 - v.y) / 2 * window.innerHeight]; }""",
            path,
        ))

    def _settle(self) -> None:
        # two animation frames: the render loop draws when dirty
        self.page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")

    def screenshot(self) -> np.ndarray:
        """(height, width, 3) uint8 RGB of the page."""
        from PIL import Image  # optional test dependency (Playwright's screenshots are PNG)

        png = self.page.screenshot()
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def frame(self, t: float) -> np.ndarray:
        self.seek(t)
        return self.screenshot()
