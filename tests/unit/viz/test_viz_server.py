"""Live meshcat server: loopback only, and nothing left running after the CLI exits or is killed."""
from __future__ import annotations

import fcntl
import os
import re
import selectors
import signal
import socket
import struct
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

import hydropin as hp

pytest.importorskip("meshcat")
from hydropin.viz.testing import synthetic_trajectory


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) of sockets listening on ``port``."""
    out = []
    for f in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(f).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            addr, hexport = cols[1].split(":")
            if int(hexport, 16) == port and cols[3] == "0A":  # 0A = LISTEN
                out.append(addr)
    return out


def _ipv4_addresses() -> list[str]:
    """IPv4 addresses of this machine's non-loopback interfaces."""
    addrs = []
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _, name in socket.if_nameindex():
            try:
                req = struct.pack("256s", name.encode()[:15])
                addr = socket.inet_ntoa(fcntl.ioctl(s.fileno(), 0x8915, req)[20:24])  # SIOCGIFADDR
            except OSError:
                continue
            if not addr.startswith("127."):
                addrs.append(addr)
    finally:
        s.close()
    return addrs


def _refused(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=2.0):
            return False
    except (ConnectionRefusedError, socket.timeout, OSError):
        return True


def _children(pid: int) -> list[int]:
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            kids += [int(k) for k in (task / "children").read_text().split()]
        except OSError:
            pass
    return kids


@pytest.fixture(scope="module")
def traj_file(tmp_path_factory):
    robot = hp.load_robot("paper_2dof")
    return synthetic_trajectory(robot).save(tmp_path_factory.mktemp("srv") / "t.npz")


def test_live_server_accepts_loopback_only():
    robot = hp.load_robot("paper_2dof")
    with hp.viz.serve(quiet=True) as live:
        live.replay(robot, synthetic_trajectory(robot))
        port = live.port
        assert live.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(live.url, timeout=5) as r:
            assert r.status == 200
        addrs = _listening(port)
        assert addrs, f"nothing listens on port {port}"
        # 0100007F = 127.0.0.1; 00000000 (0.0.0.0) or :: would accept other machines
        assert set(addrs) == {"0100007F"}, f"port {port} listens on {addrs}"
        for host in _ipv4_addresses():
            assert _refused(host, port), f"the live server accepted a connection on {host}:{port}"
        # the zmq command socket is no TCP port at all (tests/test_hostile_viz.py checks its folder)
        assert live.zmq_url.startswith("ipc://"), live.zmq_url
        ipc = Path(live.zmq_url[len("ipc://"):])
        assert ipc.exists()
    assert _refused("127.0.0.1", port) and not _listening(port)
    assert not ipc.parent.exists(), "the zmq socket folder must be removed on close"


def _start_cli(traj_file, *extra):
    proc = subprocess.Popen(
        [sys.executable, "-m", "hydropin.apps.replay_cli", str(traj_file), "--serve", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if sel.select(timeout=1.0):
            line = proc.stdout.readline()
            m = re.search(r"http://127\.0\.0\.1:(\d+)/static/", line)
            if m:
                return proc, int(m.group(1))
            if not line and proc.poll() is not None:
                break
    proc.kill()
    raise AssertionError(f"the CLI did not print its URL: {proc.stderr.read()}")


@pytest.mark.parametrize("how", ["sigterm", "sigint", "sigkill", "timeout"])
def test_cli_serve_leaves_no_server(traj_file, how):
    extra = ("--serve-seconds", "1.5") if how == "timeout" else ()
    proc, port = _start_cli(traj_file, *extra)
    try:
        assert not _refused("127.0.0.1", port)
        assert _children(proc.pid) == [], "the server must run inside the CLI process, not as a child"
        if how != "timeout":
            proc.send_signal({"sigterm": signal.SIGTERM, "sigint": signal.SIGINT, "sigkill": signal.SIGKILL}[how])
        rc = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert rc == (-signal.SIGKILL if how == "sigkill" else 0), proc.stderr.read()
    if how != "sigkill":
        assert "server stopped" in proc.stdout.read()
    assert _refused("127.0.0.1", port) and not _listening(port), f"port {port} still open after the CLI ended"


def test_busy_port_is_a_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(hp.viz.ViewerServerError, match=f"port {port}"):
            with hp.viz.serve(port=port, quiet=True):
                pass


def test_serve_does_not_spawn_meshcat_subprocess():
    before = set(_children(os.getpid()))
    with hp.viz.serve(quiet=True):
        assert set(_children(os.getpid())) == before
