"""Pool workers die with their parent (SIGKILL and SIGTERM)."""


from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _hostile import cli_env, space_file


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(entry.name))
    return out


def _cmdline(pid: int) -> bytes | None:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return None


def _pool_workers(pid: int) -> list[int]:
    """The children of ``pid`` that are its pool workers with their guards installed: forked copies of it
    (the same command line) or spawned ones (multiprocessing's; a compiler or the resource tracker are
    neither), running
    the watchdog thread that the pool's initializer starts after its prctl (two threads or more)."""
    mine = _cmdline(pid)
    out = []
    for child in _children(pid):
        line = _cmdline(child) or b""
        if line != mine and (b"multiprocessing" not in line or b"resource_tracker" in line):
            continue   # neither a forked copy nor a spawned worker
        try:
            threads = len(list(Path(f"/proc/{child}/task").iterdir()))
        except OSError:
            continue
        if threads >= 2:
            out.append(child)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has finished; only its parent's reaping is missing


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_pool_workers_die_with_the_sweep(tmp_path, sig):
    path = space_file(tmp_path, top='[sweep]\nmethod = "lhs"\nn = 2000\n[step]\nduration = 0.2')
    db = tmp_path / "orphans.sqlite"
    proc = subprocess.Popen([sys.executable, "-m", "hydropin", "sweep", "paper_2dof", "--space", str(path), "--db",
                             str(db), "--workers", "2", "--quiet"], cwd=tmp_path, env=cli_env(tmp_path),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        # Generous deadlines: on a loaded machine the start (interpreter, robot, a kernel compiled into a
        # fresh cache) can take minutes; what is tested is the outcome, not the speed.
        deadline = time.time() + 600
        workers: list[int] = []
        while time.time() < deadline and proc.poll() is None:
            workers = _pool_workers(proc.pid)
            if len(workers) >= 2:
                break
            time.sleep(0.2)
        if len(workers) < 2:
            out, err = proc.communicate(timeout=60) if proc.poll() is not None else ("", "no workers started")
            pytest.fail(f"the sweep's two pool workers never started: {err[-2000:]}")
        time.sleep(1.0)                                   # the workers are busy with their chunks
        os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=300)            # EOF too: no worker holds the pipes any more
        gone_by = time.time() + 60.0
        while time.time() < gone_by and any(_alive(w) for w in workers):
            time.sleep(0.1)
        assert not [w for w in workers if _alive(w)], "pool workers outlived the sweep"
        assert proc.returncode != 0
        if sig == signal.SIGTERM:
            assert "Traceback" not in err, err
            assert proc.returncode == 128 + signal.SIGTERM and "terminated (SIGTERM)" in err, err
            # the parent says it once; the workers it ends with SIGTERM exit without a word
            assert err.count("terminated (SIGTERM)") == 1, err
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)           # clean up whatever this test started
        except (ProcessLookupError, PermissionError):
            pass
        if proc.poll() is None:
            proc.wait(timeout=10)
