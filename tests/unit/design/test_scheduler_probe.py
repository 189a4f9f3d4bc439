"""Issue 24 E.27: ``--scheduler`` / ``$HYDROPIN_SCHEDULER`` against peers that are not dask schedulers.

distributed reads a peer's first 8 bytes as the length of its first message and allocates it (an HTTP server's
"HTTP/1.1" is 3.5e18 bytes), and waits for a silent peer's handshake for minutes. The probe reads the
handshake itself first. Each variant is a local socket server; every refusal must come within the timeout,
as one hydropin error naming the address, with no large allocation.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
import tracemalloc

import pytest

from hydropin.apps import design_cli
from hydropin.design.pool import HANDSHAKE_MAX_BYTES, dask_executor, probe_scheduler
from hydropin.design.space import planar_arm_space, space_to_toml
from hydropin.errors import DesignError

HTTP = b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"


def _behaviour(kind: str):
    def silent(conn):
        time.sleep(30)

    def http_reply(conn):           # a web server: waits for a request, answers it
        conn.settimeout(30)
        try:
            if conn.recv(65536):
                conn.sendall(HTTP)
        except OSError:
            pass
        time.sleep(30)

    def http_greeting(conn):        # answers at once (some servers send a status on connect)
        conn.sendall(HTTP)
        time.sleep(30)

    def huge(conn):                 # a first message of 2^64 - 1 bytes
        conn.sendall(b"\xff" * 8)
        time.sleep(30)

    def oversized(conn):            # plausible-looking but larger than any handshake
        conn.sendall(struct.pack("<Q", HANDSHAKE_MAX_BYTES + 1) + b"\0" * 64)
        time.sleep(30)

    def closes(conn):
        conn.close()

    def garbage(conn):              # a small frame without the handshake's keys
        body = b"\x01" * 40
        conn.sendall(struct.pack("<Q", len(body)) + body)
        time.sleep(30)

    def ssh(conn):
        conn.sendall(b"SSH-2.0-OpenSSH_9.6\r\n")
        time.sleep(30)

    return locals()[kind]


KINDS = ["silent", "http_reply", "http_greeting", "huge", "oversized", "closes", "garbage", "ssh"]


@pytest.fixture
def peer(request):
    """A local server on 127.0.0.1 doing ``request.param`` to every connection; yields its tcp:// address."""
    act = _behaviour(request.param)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    srv.settimeout(0.2)
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except OSError:
                continue
            threading.Thread(target=lambda c=conn: (act(c), c.close()), daemon=True).start()

    threading.Thread(target=serve, daemon=True).start()
    yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    stop.set()
    srv.close()


@pytest.mark.parametrize("peer", KINDS, indirect=True)
def test_probe_refuses_non_dask_peers_quickly_and_small(peer):
    tracemalloc.start()
    start = time.perf_counter()
    with pytest.raises(DesignError) as info:
        probe_scheduler(peer, timeout=1.0)
    elapsed = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    text = str(info.value)
    assert elapsed < 3.0, elapsed                      # the timeout, not distributed's minutes
    assert peak < 8 * 2**20, peak                      # nothing the peer declared was allocated
    assert peer in text and "fix:" in text and "--scheduler local" in text
    assert "not a dask scheduler" in text or "sent nothing" in text or "closed the connection" in text


@pytest.mark.parametrize("peer", ["http_greeting", "http_reply"], indirect=True)
def test_http_peers_are_named(peer):
    with pytest.raises(DesignError) as info:
        probe_scheduler(peer, timeout=1.0)
    text = str(info.value)
    # a server that answers at once is named as HTTP; one that waits for a request is silent to a dask client
    assert "HTTP server" in text or "sent nothing" in text


@pytest.mark.parametrize("peer", ["silent", "huge", "http_greeting"], indirect=True)
def test_dask_executor_refuses_before_distributed_reads(peer):
    import distributed  # noqa: F401 -- in the test extra (dask)
    start = time.perf_counter()
    with pytest.raises(DesignError, match="--scheduler"):
        with dask_executor(peer, connect_timeout=1.0):
            pass
    assert time.perf_counter() - start < 5.0


def test_a_real_scheduler_passes_the_probe():
    import distributed
    with distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp://", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        probe_scheduler(cluster.scheduler_address, timeout=5.0)       # no error
        with dask_executor(cluster.scheduler_address, connect_timeout=5.0) as ex:
            assert ex is not None


@pytest.mark.parametrize("address", ["tls://127.0.0.1:1", "inproc://x", "not an address"])
def test_other_addresses_are_left_to_distributed(address):
    probe_scheduler(address, timeout=0.1)    # nothing to probe over plain tcp: no error here


@pytest.fixture
def space_file(tmp_path):
    import hydropin as hp

    f = tmp_path / "space.toml"
    f.write_text(space_to_toml(planar_arm_space(hp.load_robot("paper_2dof")), sweep={"method": "lhs", "n": 2},
                               objectives={"names": ["e1"], "engine": "reference"}))
    return f


@pytest.mark.parametrize("peer", ["http_greeting", "huge"], indirect=True)
@pytest.mark.parametrize("via_env", [False, True])
def test_cli_sweep_on_a_non_dask_peer(peer, via_env, space_file, tmp_path, capsys, monkeypatch):
    db = tmp_path / "r.sqlite"
    argv = ["sweep", "paper_2dof", "--space", str(space_file), "--db", str(db)]
    if via_env:
        monkeypatch.setenv("HYDROPIN_SCHEDULER", peer)
    else:
        monkeypatch.delenv("HYDROPIN_SCHEDULER", raising=False)
        argv += ["--scheduler", peer]
    assert design_cli.main(argv) == 1
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("hydropin: error: ")]
    assert len(errors) == 1 and "not a dask scheduler" in errors[0] and peer in errors[0], lines
    assert not any("Traceback" in ln for ln in lines)
    name = "$HYDROPIN_SCHEDULER" if via_env else "--scheduler"
    assert name in errors[0]
    notices = [ln for ln in lines if "the sweep runs on the dask scheduler at" in ln]
    assert len(notices) == (1 if via_env else 0)      # the redirect is said, a typed --scheduler is not repeated
    if via_env:
        assert peer in notices[0] and "unset $HYDROPIN_SCHEDULER" in notices[0]
    assert not db.exists()


@pytest.mark.parametrize("peer", ["huge"], indirect=True)
def test_cli_quiet_keeps_the_redirect_notice_out(peer, space_file, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HYDROPIN_SCHEDULER", peer)
    assert design_cli.main(["sweep", "paper_2dof", "--space", str(space_file), "--db", str(tmp_path / "r.sqlite"),
                            "-q"]) == 1
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("hydropin: error: ")


@pytest.mark.parametrize("kw, match", [(dict(scheduler=8786), "string"), (dict(scheduler="tcp://127.0.0.1:1",
                                                                                 connect_timeout=0), "connect_timeout"),
                                       (dict(scheduler="tcp://127.0.0.1:1", connect_timeout=float("inf")),
                                        "connect_timeout"),
                                       (dict(scheduler="tcp://127.0.0.1:1", connect_timeout=True), "connect_timeout")])
def test_dask_executor_arguments_checked(kw, match):
    with pytest.raises(DesignError, match=match):
        with dask_executor(**kw):
            pass
