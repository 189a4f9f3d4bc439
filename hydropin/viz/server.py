"""Live viewing: a meshcat server bound to 127.0.0.1 only, running inside this process.

Part of the visualisation step. meshcat 0.3.2's own ``meshcat.Visualizer()`` starts
``python -m meshcat.servers.zmqserver`` in a new session whose web port listens on all interfaces
(0.0.0.0 and ::) and which is cleaned up only by ``atexit`` (a killed parent leaves an orphan). Here
the same bridge class (tornado web/websocket server + zmq REP socket) runs in a daemon thread of the
calling process instead. It therefore cannot outlive the process, whatever ends it (return, Ctrl-C,
SIGTERM, SIGKILL). What it accepts:

* **web port** (viewer page and websocket): bound to ``127.0.0.1`` only, so never reachable from
  other machines. Every request must name this server in its ``Host`` header
  (``127.0.0.1:<port>`` or ``localhost:<port>``), and an ``Origin`` header, when sent, must be
  ``http://127.0.0.1:<port>`` or ``http://localhost:<port>``: a page from another site that
  re-points its own DNS name at 127.0.0.1 (DNS rebinding) gets 403. The websocket only sends the
  scene; messages from the browser are ignored (hydropin never asks it for images).
* **zmq command socket** (which draws and deletes objects): a Unix socket
  (``ipc://``) in a fresh folder of mode 0700 made by :func:`tempfile.mkdtemp`, so other local
  users cannot connect to it, unlike a TCP port on 127.0.0.1. The folder is removed on close.
"""
from __future__ import annotations

import asyncio
import contextlib
import glob
import io
import logging
import os
import shutil
import socket
import tempfile
import threading
import time

import meshcat
import tornado.web
from meshcat.servers.tree import walk
from meshcat.servers.zmqserver import (
    VIEWER_HTML,
    VIEWER_ROOT,
    StaticFileHandlerNoCache,
    WebSocketHandler,
    ZMQWebSocketBridge,
)

from .adapter import robot_view
from .compose import build_scene
from .errors import ViewerServerError
from .replay_robot import robot_for_replay
from .sampling import sample_frames, still_frames
from .scene_paths import ROOT

LOOPBACK = "127.0.0.1"


#: Host names a browser may use for this server (DNS rebinding sends the attacker's name instead).
LOOPBACK_NAMES = ("127.0.0.1", "localhost")


def allowed_host(host: str | None, port: int) -> bool:
    """``host`` (a ``Host`` header) names this server: ``127.0.0.1:<port>`` or ``localhost:<port>``."""
    if not host:
        return False
    return host.strip().lower() in {f"{name}:{port}" for name in LOOPBACK_NAMES}


def allowed_origin(origin: str | None, port: int) -> bool:
    """``origin`` (an ``Origin`` header) is this server's own page, ``http://127.0.0.1:<port>`` or
    ``http://localhost:<port>`` (``null``, other schemes, names and ports are refused)."""
    if not origin:
        return False
    return origin.strip().lower() in {f"http://{name}:{port}" for name in LOOPBACK_NAMES}


class _LoopbackGuard:
    """Request check shared by the page and the websocket handlers (see the module docstring)."""

    def prepare(self):
        port = self.bridge.fileserver_port
        headers = self.request.headers
        # tornado substitutes "127.0.0.1" for a missing Host: read the raw header instead
        if not allowed_host(headers.get("Host"), port):
            raise tornado.web.HTTPError(403, reason="Host header must be 127.0.0.1 or localhost")
        origin = headers.get("Origin")
        if origin is not None and not allowed_origin(origin, port):
            raise tornado.web.HTTPError(403, reason="Origin must be this server")


class _StaticHandler(_LoopbackGuard, StaticFileHandlerNoCache):
    def initialize(self, bridge=None, **kwargs):
        self.bridge = bridge
        super().initialize(**kwargs)


class _WebSocketHandler(_LoopbackGuard, WebSocketHandler):
    """meshcat's websocket handler behind the Host/Origin check, without its prints, read-only."""

    def check_origin(self, origin):
        return allowed_origin(origin, self.bridge.fileserver_port)

    def open(self):
        self.bridge.websocket_pool.add(self)
        if not self.bridge.quiet:
            print("viewer connected", flush=True)
        self.bridge.send_scene(self)

    def on_message(self, message):
        # meshcat forwards these (captured images) to the zmq socket; nothing here asks for one,
        # and a page must not be able to write into the command channel
        return

    def on_close(self):
        self.bridge.websocket_pool.discard(self)


_IPC_PREFIX = "hydropin-meshcat-"


def _remove_stale_ipc_folders(base: str) -> None:
    """Remove this user's socket folders left by killed servers (SIGKILL skips every cleanup).

    A folder counts as stale when it is ours, older than a minute (a starting server binds within
    milliseconds of creating it) and nothing accepts connections on its socket.
    """
    for d in glob.glob(os.path.join(base, _IPC_PREFIX + "*")):
        try:
            st = os.lstat(d)
            if st.st_uid != os.getuid() or time.time() - st.st_mtime < 60:
                continue
            with socket.socket(socket.AF_UNIX) as s:
                s.connect(os.path.join(d, "zmq"))
        except (ConnectionRefusedError, FileNotFoundError):
            shutil.rmtree(d, ignore_errors=True)
        except OSError:
            continue


def _ipc_folder() -> str:
    """A fresh 0700 folder for the zmq Unix socket (short enough for the 107-byte socket path limit)."""
    base = tempfile.gettempdir()
    if len(base) > 60:
        base = "/tmp"
    _remove_stale_ipc_folders(base)
    return tempfile.mkdtemp(prefix=_IPC_PREFIX, dir=base)


class _LoopbackBridge(ZMQWebSocketBridge):
    """meshcat's bridge: web port on loopback with Host/Origin checks, zmq on a private Unix socket."""

    def __init__(self, *, port=None, quiet=True):
        self._servers = []
        self.quiet = quiet
        self.fileserver_port = None  # set by the base class once listening; requests come later
        self.ipc_dir = _ipc_folder()
        try:
            super().__init__(zmq_url=f"ipc://{os.path.join(self.ipc_dir, 'zmq')}", host=LOOPBACK, port=port)
        except BaseException:
            with contextlib.suppress(Exception):
                self.zmq_socket.close(linger=0)  # bound before the web port failed
            shutil.rmtree(self.ipc_dir, ignore_errors=True)
            raise
        os.chmod(os.path.join(self.ipc_dir, "zmq"), 0o600)

    def make_app(self):
        app = tornado.web.Application([
            (r"/static/(.*)", _StaticHandler, {"bridge": self, "path": VIEWER_ROOT, "default_filename": VIEWER_HTML}),
            (r"/", _WebSocketHandler, {"bridge": self}),
        ])
        listen = app.listen

        def listen_loopback(port, **kwargs):
            # tornado binds every interface unless told an address: this is the fix
            kwargs["address"] = LOOPBACK
            server = listen(port, **kwargs)
            self._servers.append(server)
            return server

        app.listen = listen_loopback
        return app

    def send_scene(self, websocket):
        # meshcat keeps the animation on the root node, so its own walk would send it before the
        # objects whose material tracks it binds to; send animations last instead.
        animations = []
        for node in walk(self.tree):
            if node.object is not None:
                websocket.write_message(node.object, binary=True)
            for p in node.properties:
                websocket.write_message(p, binary=True)
            if node.transform is not None:
                websocket.write_message(node.transform, binary=True)
            if node.animation is not None:
                animations.append(node.animation)
        for a in animations:
            websocket.write_message(a, binary=True)

    def shutdown(self):
        for s in self._servers:
            s.stop()
        with contextlib.suppress(Exception):
            self.zmq_stream.close()
        with contextlib.suppress(Exception):
            self.zmq_socket.close(linger=0)
        shutil.rmtree(self.ipc_dir, ignore_errors=True)


class LiveViewer:
    """A live meshcat viewer served on ``http://127.0.0.1:<port>/static/`` (context manager).

    Parameters
    ----------
    port : int, optional
        Web port in 1..65535; None or 0: the first free one from 7000 (meshcat's rule).
    quiet : bool
        Do not print meshcat's connection messages.

    Attributes
    ----------
    url : str
        The address to open in a browser (loopback only; use an SSH tunnel from elsewhere).
    visualizer : meshcat.Visualizer
        Client connected to the server; :func:`hydropin.viz.draw` accepts this object as ``viewer``.
    """

    def __init__(self, port: int | None = None, quiet: bool = False):
        if port == 0:
            port = None  # 0 = pick a free port (meshcat would otherwise report port 0 in the URL)
        if port is not None and (isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535):
            raise ViewerServerError(
                f"web port must be an integer in 1..65535 (or 0/None for the first free one), got {port!r}"
            )
        self._port_request = port
        self._quiet = quiet
        self._thread = None
        self._bridge = None
        self._error = None
        self._ready = threading.Event()
        self._stopped = threading.Event()
        self.visualizer = None
        self.url = None
        self.port = None
        self.zmq_url = None

    # ---------------------------------------------------------------------------- lifecycle
    def start(self) -> "LiveViewer":
        if self._thread is not None:
            return self
        self._thread = threading.Thread(target=self._run, name="hydropin-meshcat-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout=20.0):
            raise ViewerServerError("the meshcat server thread did not start within 20 s")
        if self._error is not None:
            self._thread.join(timeout=5.0)
            raise ViewerServerError(
                f"cannot start the meshcat server on {LOOPBACK}"
                + (f" port {self._port_request}" if self._port_request else "")
                + f": {self._error}. Fix: choose another `--port` or stop the program that uses it"
            ) from self._error
        self.zmq_url = self._bridge.zmq_url
        self.port = self._bridge.fileserver_port
        self.url = self._bridge.web_url
        sink = io.StringIO()
        with contextlib.redirect_stdout(sink):  # meshcat prints the URL itself
            self.visualizer = meshcat.Visualizer(zmq_url=self.zmq_url)
        return self

    def _run(self):
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            err = io.StringIO()
            if self._quiet:
                logging.getLogger("tornado.access").setLevel(logging.ERROR)
            with contextlib.redirect_stderr(err) if self._quiet else contextlib.nullcontext():
                self._bridge = _LoopbackBridge(port=self._port_request, quiet=self._quiet)
        except BaseException as exc:  # noqa: BLE001 - reported to the starting thread
            self._error = exc
            self._ready.set()
            loop.close()
            return
        self._ready.set()
        try:
            self._bridge.ioloop.start()
        finally:
            self._bridge.shutdown()
            with contextlib.suppress(Exception):
                self._bridge.ioloop.close(all_fds=False)
            loop.close()
            self._stopped.set()

    def close(self) -> None:
        """Stop the server and release its ports (idempotent)."""
        if self.visualizer is not None:
            with contextlib.suppress(Exception):
                self.visualizer.window.zmq_socket.close(linger=0)
            self.visualizer = None
        if self._thread is not None and self._bridge is not None and self._thread.is_alive():
            self._bridge.ioloop.add_callback(self._bridge.ioloop.stop)
            self._thread.join(timeout=10.0)
        self._thread = None

    def __enter__(self) -> "LiveViewer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def wait(self, timeout: float | None = None) -> None:
        """Block until ``timeout`` [s] passes (forever if None) or Ctrl-C / SIGTERM interrupts."""
        ev = threading.Event()
        ev.wait(timeout)

    # ---------------------------------------------------------------------------- drawing
    def replay(self, robot, traj, *, fps: float = 30.0, speed: float = 1.0, forces: bool = False,
               loop: bool = True, visual_model=None, package_dirs=None):
        """Show a trajectory replay (meshcat animation with time slider) in the live viewer."""
        robot = robot_for_replay(robot, traj)  # a design variant's trajectory shows the variant
        view = robot_view(robot, visual_model=visual_model, package_dirs=package_dirs)
        frames = sample_frames(view, traj, fps=fps, speed=speed)
        self.visualizer[ROOT].delete()
        return build_scene(self.visualizer, view, frames, forces=forces, loop=loop)

    def draw(self, robot, q=None, *, visual_model=None, package_dirs=None):
        """Show a still drawing of ``robot`` at ``q`` in the live viewer."""
        view = robot_view(robot, visual_model=visual_model, package_dirs=package_dirs)
        self.visualizer[ROOT].delete()
        return build_scene(self.visualizer, view, still_frames(view, q))
