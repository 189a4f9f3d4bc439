"""The kernel cache never loads a library this user did not build (planted ``.so`` files with a valid plain
checksum or someone else's signature, shared or foreign cache folders, a hijacked temp fallback); a library
without its functions is rebuilt, not an AttributeError."""


from __future__ import annotations

import hashlib
import os
import re
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from _hostile import IS_ROOT, NOBODY, REPO

from hydropin import errors

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

CHILD = textwrap.dedent("""
    import warnings, numpy as np, hydropin as hp
    warnings.simplefilter("always")
    robot = hp.load_robot("paper_2dof")
    tr = hp.simulate(robot, robot.rest_state(), 0.01, hp.inputs.sine(1e-3, 300.0), engine="compiled",
                     method="RK4", dt=1e-4)
    print("KERNEL", tr.stats.get("kernel"))
    # the force needs the derived-quantity evaluator (the pressure form's pressures are state columns)
    print("SUM %.17g" % float(np.sum(tr.q) + np.sum(tr.p_cap) * 1e-9 + np.sum(tr.force) * 1e-9))
""")

PLANTED_C = r"""
#include <stdio.h>
__attribute__((constructor)) static void planted(void) {
    FILE *f = fopen(MARKER, "w");
    if (f) { fputs("foreign code ran\n", f); fclose(f); }
}
int hp_nx(void) { return 8; }
int hp_nu(void) { return 2; }
int hp_np(void) { return 40; }
int hp_nout(void) { return 1; }
"""


def _child(cache: Path, config: Path, **extra) -> subprocess.CompletedProcess:
    env = dict(os.environ, HYDROPIN_CACHE_DIR=str(cache), HYDROPIN_CONFIG_DIR=str(config), PYTHONWARNINGS="always")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    env.update({k: str(v) for k, v in extra.items()})
    return subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=600)


def _sum(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.split("SUM")[1].strip()


@pytest.fixture(scope="module")
def kernels(tmp_path_factory):
    """A clean build: (config folder with this user's key, library names, reference checksum)."""
    pytest.importorskip("casadi")
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    root = tmp_path_factory.mktemp("kernels")
    config, cache = root / "config", root / "cache"
    proc = _child(cache, config)
    names = sorted(p.name for p in (cache / "compiled").glob("hp_*.so"))
    assert len(names) == 2, names  # the RHS kernel and the derived-quantity evaluator
    return config, names, _sum(proc), cache / "compiled"


def _planted(tmp_path: Path, marker: Path, trailer: str) -> bytes:
    """A shared library whose constructor writes ``marker``, with the given kind of trailer."""
    src = tmp_path / "planted.c"
    src.write_text(PLANTED_C)
    out = tmp_path / "planted.so"
    subprocess.run(["gcc", "-shared", "-fPIC", f'-DMARKER="{marker}"', str(src), "-o", str(out)], check=True)
    body = out.read_bytes()
    if trailer == "sha256":   # the old, unkeyed checksum trailer: anyone can compute it
        return body + b"HYDROPIN-SHA256:" + hashlib.sha256(body).digest()
    if trailer == "other-key":  # a well-formed signature under someone else's key
        import hmac

        return body + b"HYDROPIN-HMAC-SHA256:" + hmac.new(os.urandom(32), body, hashlib.sha256).digest()
    return body


@needs_cc
@pytest.mark.parametrize("trailer", ["sha256", "other-key", "none"])
def test_a_planted_library_is_never_loaded(kernels, tmp_path, trailer):
    config, names, reference, _ = kernels
    marker = tmp_path / "MARKER"
    cache = tmp_path / "cache"
    (cache / "compiled").mkdir(parents=True, mode=0o700)
    lib = _planted(tmp_path, marker, trailer)
    for name in names:
        (cache / "compiled" / name).write_bytes(lib)
    res = _child(cache, config)
    assert not marker.exists(), "the planted constructor ran"
    assert _sum(res) == reference
    assert res.stderr.count("rebuilding it") == 2, res.stderr


@needs_cc
@pytest.mark.skipif(not IS_ROOT, reason="needs root to create files of another user")
def test_a_valid_library_owned_by_someone_else_is_not_loaded(kernels, tmp_path):
    config, names, reference, built = kernels
    marker = tmp_path / "MARKER"
    cache = tmp_path / "cache"
    (cache / "compiled").mkdir(parents=True, mode=0o700)
    lib = _planted(tmp_path, marker, "sha256")
    for name in names:
        target = cache / "compiled" / name
        target.write_bytes(lib)
        os.chown(target, NOBODY, NOBODY)
    res = _child(cache, config)
    assert not marker.exists()
    assert _sum(res) == reference
    assert "owned by uid 65534" in res.stderr, res.stderr


@needs_cc
@pytest.mark.parametrize("base_mode", [0o755, 0o1777, 0o777], ids=["private", "sticky", "world-writable"])
def test_a_world_writable_cache_folder_is_tightened_or_refused_and_its_plants_ignored(kernels, tmp_path, base_mode):
    config, names, reference, _ = kernels
    marker = tmp_path / "MARKER"
    shared = tmp_path / "shared"
    (shared / "compiled").mkdir(parents=True)
    os.chmod(shared, base_mode)                            # the folder $HYDROPIN_CACHE_DIR names: never changed
    os.chmod(shared / "compiled", 0o777)                   # hydropin's own subfolder: tightened
    for name in names:
        (shared / "compiled" / name).write_bytes(_planted(tmp_path, marker, "sha256"))
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    res = _child(shared, config, TMPDIR=tmpdir)
    assert not marker.exists()
    assert _sum(res) == reference
    assert stat.S_IMODE(shared.stat().st_mode) == base_mode
    if base_mode == 0o777:                                 # others could swap `compiled` itself: not used
        assert re.search(r"shared/compiled \(\$HYDROPIN_CACHE_DIR\) is not private; using .*tmpdir",
                         res.stderr), res.stderr
        assert sorted(p.name for p in tmpdir.glob("hydropin-cache-*/compiled/hp_*.so")) == names
    else:
        assert "was writable by other users (mode 0777); removed their write permission" in res.stderr, res.stderr
        assert not stat.S_IMODE((shared / "compiled").stat().st_mode) & 0o022


@needs_cc
@pytest.mark.skipif(not IS_ROOT, reason="needs root to create a folder of another user")
def test_a_cache_folder_of_another_user_is_refused(kernels, tmp_path):
    config, names, reference, _ = kernels
    marker = tmp_path / "MARKER"
    foreign = tmp_path / "foreign"
    (foreign / "compiled").mkdir(parents=True)
    for name in names:
        (foreign / "compiled" / name).write_bytes(_planted(tmp_path, marker, "sha256"))
    for p in (foreign, foreign / "compiled"):
        os.chown(p, NOBODY, NOBODY)
        os.chmod(p, 0o777)
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    res = _child(foreign, config, TMPDIR=tmpdir)
    assert not marker.exists()
    assert _sum(res) == reference
    assert re.search(r"is not private; using .*hydropin-cache-0", res.stderr), res.stderr
    assert sorted(p.name for p in (tmpdir / "hydropin-cache-0" / "compiled").glob("hp_*.so")) == names


@needs_cc
@pytest.mark.parametrize("owner", ["someone else", "me, mode 0777"])
def test_a_hijacked_temp_fallback_is_replaced(kernels, tmp_path, owner):
    if owner == "someone else" and not IS_ROOT:
        pytest.skip("needs root to create a folder of another user")
    config, names, reference, _ = kernels
    marker = tmp_path / "MARKER"
    blocker = tmp_path / "a_file"
    blocker.write_text("in the way")                       # the configured cache cannot be created
    tmpdir = tmp_path / "tmpdir"
    uid = os.getuid()
    squat = tmpdir / f"hydropin-cache-{uid}"
    (squat / "compiled").mkdir(parents=True)
    for name in names:
        (squat / "compiled" / name).write_bytes(_planted(tmp_path, marker, "sha256"))
    for p in (squat, squat / "compiled"):
        os.chmod(p, 0o777)
        if owner == "someone else":
            os.chown(p, NOBODY, NOBODY)
    res = _child(blocker / "sub", config, TMPDIR=tmpdir)
    assert not marker.exists()
    assert _sum(res) == reference
    assert "refusing the temp kernel cache" in res.stderr, res.stderr
    assert ("owned by uid 65534" if owner == "someone else" else "writable by other users (mode 0777)") in res.stderr
    fresh = [p for p in tmpdir.iterdir() if p.name.startswith(f"hydropin-cache-{uid}-")]
    assert len(fresh) == 1 and stat.S_IMODE(fresh[0].stat().st_mode) == 0o700
    assert sorted(p.name for p in (fresh[0] / "compiled").glob("hp_*.so")) == names
    assert (squat / "compiled" / names[0]).read_bytes().startswith(b"\x7fELF")  # left alone, never loaded


@needs_cc
def test_a_signed_library_without_its_functions_is_rebuilt_not_an_attribute_error(kernels, tmp_path, monkeypatch):
    from hydropin.engines.compiled import codegen as _codegen
    from hydropin.engines.compiled import kernel_cache as _kernel_cache

    config, names, reference, built = kernels
    monkeypatch.setenv("HYDROPIN_CONFIG_DIR", str(config))
    monkeypatch.setattr(_kernel_cache, "_key_cache", {})
    src = tmp_path / "empty.c"
    src.write_text("int unrelated(void) { return 1; }\n")
    lib = tmp_path / "lib.so"
    subprocess.run(["gcc", "-shared", "-fPIC", str(src), "-o", str(lib)], check=True)
    _kernel_cache.seal_file(lib)                                        # signed with this user's key: trusted bytes
    with pytest.raises(errors.SimulationError, match=r"lib\.so lacks the function hp_nx.*delete the file"):
        _codegen.CompiledKernel(lib, 8, 2, 40)
    with pytest.raises(errors.SimulationError, match=r"lib\.so lacks the function hp_n"):
        _codegen.EvalKernel(lib, 8, 2, 40, 3)
    # the same file where the cache looks: rebuilt with a one-line warning, the run is correct
    cache = tmp_path / "cache"
    (cache / "compiled").mkdir(parents=True, mode=0o700)
    for name in names:
        shutil.copy(lib, cache / "compiled" / name)
    res = _child(cache, config)
    assert _sum(res) == reference
    assert res.stderr.count("unusable") == 2 and "AttributeError" not in res.stderr, res.stderr


def test_the_signing_key_is_private_and_a_shared_key_is_refused(tmp_path, monkeypatch):
    from hydropin.engines.compiled import kernel_cache as _kernel_cache

    conf = tmp_path / "conf"
    monkeypatch.setenv("HYDROPIN_CONFIG_DIR", str(conf))
    monkeypatch.setenv("HYDROPIN_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(_kernel_cache, "_key_cache", {})
    monkeypatch.setattr(_kernel_cache, "_checked_dirs", {})
    key = _kernel_cache.signing_key()
    path = conf / _kernel_cache.KEY_FILE
    assert len(key) == 32 and stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(conf.stat().st_mode) == 0o700
    monkeypatch.setattr(_kernel_cache, "_key_cache", {})
    assert _kernel_cache.signing_key() == key                                   # stable across processes
    os.chmod(path, 0o644)                                                  # readable by others: not a secret
    monkeypatch.setattr(_kernel_cache, "_key_cache", {})
    assert _kernel_cache.signing_key() != key                                   # the cache folder's own key instead
    path.write_bytes(b"short")
    os.chmod(path, 0o600)
    with pytest.raises(_kernel_cache._Untrusted, match="damaged"):
        _kernel_cache._read_key(path)
