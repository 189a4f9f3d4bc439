"""Hostile and careless input, one class of defect per section (issue 9), each in several variants.

- the kernel cache never loads a library this user did not build (planted ``.so`` files with a
  valid plain checksum or someone else's signature, shared or foreign cache folders, a hijacked
  temp fallback), and a library without its functions is rebuilt, not an AttributeError;
- every number of an annotation, a design variant or a design space passes a type, finite and
  plausible-range check with its unit in the message (bools, 1e300, 1.5e9 in the wrong field,
  inf, β(p) ≤ 0, negative mass, a massless moving link, a posture outside the URDF limits);
- trajectory files are checked from their headers before anything is decompressed (bombs,
  dtypes, widths, design tables);
- design spaces and sweeps: misspelt tables, untyped plan numbers, grids too large to build;
- pool workers die with their parent (SIGKILL and SIGTERM);
- the CLI prints one line naming the culprit, never a traceback;
- hypothesis fuzzes annotation files (TOML and URDF) and design spaces: a HydropinError or a
  result, never another exception, within 10 s per case.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import pytest

import hydropin as hp
from hydropin import errors
from hydropin.design.space import load_space
from hydropin.design.sweep import MAX_DESIGNS, sample, sweep_from_file

REPO = Path(__file__).resolve().parents[1]
IS_ROOT = hasattr(os, "getuid") and os.getuid() == 0
NOBODY = 65534


# =========================================================================== helpers
def _env(tmp_path: Path, **extra) -> dict:
    env = dict(os.environ, PYTHONWARNINGS="always")
    env.setdefault("HYDROPIN_CACHE_DIR", str(tmp_path / "cli-cache"))
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    env.update({k: str(v) for k, v in extra.items()})
    return env


def cli(tmp_path: Path, *argv, pattern: str, timeout: float = 120, **env) -> subprocess.CompletedProcess:
    """Run the CLI; require a non-zero exit, no traceback, and ``pattern`` in its stderr."""
    proc = subprocess.run([sys.executable, "-m", "hydropin", *map(str, argv)], capture_output=True, text=True,
                          timeout=timeout, cwd=tmp_path, env=_env(tmp_path, **env))
    assert proc.returncode != 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert re.search(pattern, proc.stderr), proc.stderr
    return proc


MINI_URDF = """<?xml version="1.0"?>
<robot name="mini" xmlns:hydro="https://hydropin.org/schema/1">
  <link name="world"/>
  <link name="pedestal"/>
  <joint name="fix" type="fixed"><parent link="world"/><child link="pedestal"/></joint>
  <link name="link1">
    <inertial><origin xyz="0.25 0 0"/><mass value="{mass}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial>
  </link>
  <joint name="joint1" type="revolute"><parent link="pedestal"/><child link="link1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 -1 0"/>\
<limit lower="{lower}" upper="{upper}" effort="1e4" velocity="10"/></joint>
  <link name="tip"/>
  <joint name="tip_joint" type="fixed"><parent link="link1"/><child link="tip"/><origin xyz="0.5 0 0"/></joint>
  {hydraulics}
</robot>
"""
ROBOT_ATTRS = dict(version="1", bulk_modulus="1.5e9", supply_pressure="7.0e6", tank_pressure="0",
                   joint_damping="363", end_effector="tip")
CYL_ATTRS = dict(name="cyl1", cap_area="7.0e-4", head_area="5.4e-4", stroke="0.075", cap_dead_volume="2.0e-6",
                 head_dead_volume="2.0e-6", flow_coefficient="1.63e-7", viscous_friction="0")


def _attrs(d: dict) -> str:
    return " ".join(f"{k}={quoteattr(str(v))}" for k, v in d.items() if v is not None)


def mini_urdf(robot=None, cyl=None, extra="", base="0 0 0.15", rod="0.2 0 0", hydraulics=True, **inertial) -> str:
    r, c = {**ROBOT_ATTRS, **(robot or {})}, {**CYL_ATTRS, **(cyl or {})}
    block = (f'<hydro:hydraulics {_attrs(r)}>{extra}<hydro:cylinder {_attrs(c)}>'
             f'<hydro:base link="pedestal" xyz={quoteattr(base)}/><hydro:rod_end link="link1" xyz={quoteattr(rod)}/>'
             '</hydro:cylinder></hydro:hydraulics>') if hydraulics else ""
    values = dict(mass="4", ixx="0.0008", iyy="0.0837", izz="0.0837", lower="-3", upper="3")
    values.update({k: str(v) for k, v in inertial.items()})
    return MINI_URDF.format(hydraulics=block, **values)


SIDECAR_HEAD = """[hydraulics]
version = 1
urdf = "plain.urdf"
bulk_modulus = {bulk_modulus}
bulk_modulus_slope = {bulk_modulus_slope}
supply_pressure = {supply_pressure}
tank_pressure = {tank_pressure}
joint_damping = {joint_damping}
end_effector = "tip"

[[hydraulics.cylinder]]
name = "cyl1"
cap_area = {cap_area}
head_area = {head_area}
stroke = {stroke}
cap_dead_volume = 2.0e-6
head_dead_volume = 2.0e-6
flow_coefficient = {flow_coefficient}
viscous_friction = {viscous_friction}
base = {{ link = "pedestal", xyz = {base} }}
rod_end = {{ link = "link1", xyz = [0.2, 0.0, 0.0] }}
{more}
"""
SIDECAR_DEFAULTS = dict(bulk_modulus="1.5e9", bulk_modulus_slope="0.0", supply_pressure="7.0e6", tank_pressure="0.0",
                        joint_damping="363.0", cap_area="7.0e-4", head_area="5.4e-4", stroke="0.075",
                        flow_coefficient="1.63e-7", viscous_friction="0.0", base="[0.0, 0.0, 0.15]", more="")


def sidecar(tmp_path: Path, name="mini.hydro.toml", **fields) -> Path:
    (tmp_path / "plain.urdf").write_text(mini_urdf(hydraulics=False), encoding="utf-8")
    path = tmp_path / name
    path.write_text(SIDECAR_HEAD.format(**{**SIDECAR_DEFAULTS, **fields}), encoding="utf-8")
    return path


def urdf_file(tmp_path: Path, text: str, name="mini.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_templates_load(tmp_path):
    assert hp.load_robot(urdf_file(tmp_path, mini_urdf())).m == 1
    assert hp.load_robot(sidecar(tmp_path)).cylinders[0].mid_length == pytest.approx(0.25)


# =========================================================================== 1. the kernel cache
needs_cc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

CHILD = textwrap.dedent("""
    import warnings, numpy as np, hydropin as hp
    warnings.simplefilter("always")
    robot = hp.load_robot("paper_2dof")
    tr = hp.simulate(robot, robot.rest_state(), 0.01, hp.inputs.sine(1e-3, 300.0), engine="compiled",
                     method="RK4", dt=1e-4)
    print("KERNEL", tr.stats.get("kernel"))
    print("SUM %.17g" % float(np.sum(tr.q) + np.sum(tr.p_cap) * 1e-9))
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


# =========================================================================== 2. numbers at the door
# (id, sidecar field overrides, pattern): bools, magnitudes in the wrong field, non-finite values
SIDECAR_CASES = [
    ("bool_cap_area", dict(cap_area="true"), r"cylinder 'cyl1': `cap_area` must be a number, got the boolean true\. "
                                             r"Write it as a plain decimal in m²"),
    ("bool_supply", dict(supply_pressure="false"), r"`supply_pressure` must be a number, got the boolean false"),
    ("bool_in_xyz", dict(base="[0.0, true, 0.15]"), r"`base`: `xyz` must be a number, got the boolean true"),
    ("bool_damping_table", dict(more="[hydraulics.damping]\njoint1 = true"),
     r"\[damping\]: `joint1` must be a number, got the boolean"),
    ("bool_nominal", dict(more="[hydraulics.nominal]\njoint1 = false"),
     r"\[nominal\]: `joint1` must be a number, got the boolean"),
    ("huge_bulk_modulus", dict(bulk_modulus="1e300"), r"`bulk_modulus` = 1e\+300 Pa is outside the plausible range "
                                                      r"\[1e\+06, 1e\+11\] Pa"),
    ("slope_given_a_bulk_modulus", dict(bulk_modulus_slope="1.5e9"),
     r"`bulk_modulus_slope` = 1\.5e\+09 \(dimensionless"),
    ("supply_given_a_bulk_modulus", dict(supply_pressure="1.5e9"),
     r"`supply_pressure` = 1\.5e\+09 Pa is outside the plausible range"),
    ("damping_given_a_bulk_modulus", dict(joint_damping="1.5e9"), r"`joint_damping` = 1\.5e\+09 N·m·s/rad is outside"),
    ("cap_area_in_mm2", dict(cap_area="700.0", head_area="540.0"),
     r"`cap_area` = 700 m² is outside the plausible range"),
    ("flow_coefficient_1e300", dict(flow_coefficient="1e300"), r"`flow_coefficient` = 1e\+300 m²/\(s·√Pa\) is outside"),
    ("friction_given_a_bulk_modulus", dict(viscous_friction="1.5e9"),
     r"`viscous_friction` = 1\.5e\+09 N·s/m is outside"),
    ("point_at_1e300", dict(base="[0.0, 0.0, 1e300]"), r"`base`: `xyz` = 1e\+300 m is outside the plausible range"),
    ("inf_mid_length", dict(more='mid_length = inf'), r"cylinder 'cyl1': `mid_length` must be finite, got inf\. "
                                                      r"Replace it with a real value in m\."),
    ("nan_stroke", dict(stroke="nan"), r"`stroke` must be finite, got nan"),
    ("tank_far_below_vacuum", dict(tank_pressure="-5e8"), r"`tank_pressure` = -5e\+08 Pa is outside the plausible "
                                                          r"range \[-101325, 5e\+08\] Pa \(typical: 0; "
                                                          r"a gauge pressure, vacuum"),
    ("beta_negative_in_range", dict(bulk_modulus="1e6", bulk_modulus_slope="50.0", tank_pressure="-1e5"),
     r"β\(p\) = 1e\+06 \+ 50·p Pa is -4e\+06 Pa \(not > 0\) within \[tank, supply\]"),
    ("huge_integer", dict(stroke="1" + "0" * 400), r"`stroke` must be a number, got 1000"),
]


@pytest.mark.parametrize("fields,pattern", [c[1:] for c in SIDECAR_CASES], ids=[c[0] for c in SIDECAR_CASES])
def test_sidecar_numbers_are_typed_finite_and_plausible(tmp_path, fields, pattern):
    path = sidecar(tmp_path, **fields)
    with pytest.raises(errors.AnnotationError, match=pattern) as info:
        hp.load_robot(path)
    assert str(path) in str(info.value)


URDF_CASES = [
    ("text_true", dict(cyl=dict(cap_area="true")), errors.AnnotationError, r"`cap_area` must be a number, got 'true'"),
    ("inf_mid_length", dict(cyl=dict(mid_length="inf")), errors.AnnotationError,
     r"`mid_length` must be finite, got 'inf'\. Replace it with a real value in m\."),
    ("neg_inf_stroke", dict(cyl=dict(stroke="-inf")), errors.AnnotationError,
     r"`stroke` must be finite, got '-inf'\. Replace it with a real value in m\."),
    ("bulk_1e300", dict(robot=dict(bulk_modulus="1e300")), errors.AnnotationError,
     r"`bulk_modulus` = 1e\+300 Pa is outside"),
    ("supply_1.5e9", dict(robot=dict(supply_pressure="1.5e9")), errors.AnnotationError,
     r"`supply_pressure` = 1\.5e\+09 Pa"),
    ("flow_1.5e9", dict(cyl=dict(flow_coefficient="1.5e9")), errors.AnnotationError, r"`flow_coefficient` = 1\.5e\+09"),
    ("tank_-5e8", dict(robot=dict(tank_pressure="-5e8")), errors.AnnotationError, r"`tank_pressure` = -5e\+08 Pa"),
    ("regularization_above_span", dict(robot=dict(valve_regularization="8e6")), errors.AnnotationError,
     r"`valve_regularization` \(8e\+06 Pa\) must not exceed the supply span"),
    ("negative_mass", dict(mass="-4"), errors.ModelError, r"the links \['link1', 'tip'\] moved by joint 'joint1' have "
                                                          r"a mass of -4 kg; a <mass> must be >= 0"),
    ("indefinite_inertia", dict(ixx="-0.5"), errors.ModelError,
     r"links \['link1', 'tip'\] moved by joint 'joint1' have a rotational inertia that is not positive semi-definite"),
    ("massless_moving_link", dict(mass="0", ixx="0", iyy="0", izz="0"), errors.ModelError,
     r"mass matrix is singular at the nominal posture.*joint 'joint1' moves no mass"),
    ("nominal_far_outside_limits", dict(extra='<hydro:nominal joint="joint1" position="20"/>', lower="-1", upper="1"),
     errors.AnnotationError, r"nominal posture of joint 'joint1' \(20 rad or m\) is outside its URDF limits \[-1, 1\]"),
    ("nominal_just_outside_limits",
     dict(extra='<hydro:nominal joint="joint1" position="1.01"/>', lower="-1", upper="1"),
     errors.AnnotationError, r"joint 'joint1' \(1\.01 rad or m\) is outside its URDF limits"),
]


@pytest.mark.parametrize("kwargs,error,pattern", [c[1:] for c in URDF_CASES], ids=[c[0] for c in URDF_CASES])
def test_urdf_numbers_and_inertias_are_checked(tmp_path, kwargs, error, pattern):
    path = urdf_file(tmp_path, mini_urdf(**kwargs))
    with pytest.raises(error, match=pattern) as info:
        hp.load_robot(path)
    assert isinstance(info.value, hp.HydropinError) and str(path) in str(info.value)


def test_zero_limits_mean_unlimited_and_a_nominal_at_the_limit_is_fine(tmp_path):
    free = hp.load_robot(urdf_file(tmp_path, mini_urdf(extra='<hydro:nominal joint="joint1" position="7"/>',
                                                       lower="0", upper="0")))
    assert free.q_nominal[0] == 7.0
    edge = hp.load_robot(urdf_file(tmp_path, mini_urdf(extra='<hydro:nominal joint="joint1" position="1"/>',
                                                       lower="-1", upper="1"), "edge.urdf"))
    assert edge.q_nominal[0] == 1.0


@pytest.mark.parametrize("change,error,pattern", [
    (dict(cap_area=True), errors.AnnotationError, r"`cap_area` must be a number, got True"),
    (dict(mid_length=math.inf), errors.AnnotationError, r"`mid_length` must be > 0 and finite \(m\), got inf"),
    (dict(flow_coefficient=1e300), errors.AnnotationError, r"`flow_coefficient` = 1e\+300 m²/\(s·√Pa\) is outside"),
    (dict(viscous_friction=1.5e9), errors.AnnotationError, r"`viscous_friction` = 1\.5e\+09 N·s/m is outside"),
    (dict(stroke="0.1"), errors.AnnotationError, r"`stroke` must be a number, got '0\.1'"),
    (dict(rod_point=(0.2, 0.0, 1e300)), errors.AnnotationError, r"`rod_end`: `xyz` = 1e\+300 m is outside"),
])
def test_cylinder_variants_pass_the_same_checks(paper, change, error, pattern):
    with pytest.raises(error, match=pattern):
        paper.replace_cylinder("cyl1", **change)


@pytest.mark.parametrize("change,pattern", [
    (dict(supply_pressure=1.5e9), r"fluid: `supply_pressure` = 1\.5e\+09 Pa is outside"),
    (dict(tank_pressure=-5e8), r"`tank_pressure` = -5e\+08 Pa"),
    (dict(bulk_modulus=1e300), r"`bulk_modulus` = 1e\+300 Pa"),
    (dict(bulk_modulus=True), r"`bulk_modulus` must be a number, got the boolean true"),
    (dict(bulk_modulus=2e6, bulk_modulus_slope=60.0, tank_pressure=-1e5), r"β\(p\) = 2e\+06 \+ 60·p Pa is -4e\+06 Pa"),
])
def test_fluid_variants_pass_the_same_checks(paper, change, pattern):
    with pytest.raises(errors.ModelError, match=pattern):
        paper.with_fluid(**change)


def test_every_robot_construction_is_validated(paper):
    with pytest.raises(errors.ModelError, match=r"`joint_damping` must be 2 real numbers.*shape \(5,\)"):
        dataclasses.replace(paper, joint_damping=np.ones(5))
    with pytest.raises(errors.ModelError, match=r"`joint_damping` must be finite and >= 0"):
        paper.with_joint_damping([363.0, -1.0])
    with pytest.raises(errors.ModelError, match=r"`joint_damping\[1\]` = 1\.5e\+09 N·m·s/rad is outside"):
        paper.with_joint_damping([363.0, 1.5e9])
    with pytest.raises(errors.ModelError, match=r"`joint_damping` must be 2 real numbers"):
        dataclasses.replace(paper, joint_damping=np.array([1 + 1j, 2]))
    bad_fluid = dataclasses.replace(paper.fluid, supply_pressure=1e300)
    with pytest.raises(errors.ModelError, match=r"`supply_pressure` = 1e\+300 Pa"):
        dataclasses.replace(paper, fluid=bad_fluid)
    with pytest.raises(errors.AnnotationError, match=r"nominal posture of joint 'joint1' \(9 rad or m\) is outside"):
        paper.with_nominal([9.0, -1.0471975511965976])


@pytest.mark.parametrize("which,value,pattern", [
    ("p_cap", [7e8, 3.5e6], r"cylinder 'cyl1': `p_cap` = 7e\+08 Pa is far outside \[tank, supply\] = \[0, 7e\+06\] Pa "
                            r"\(allowed: 3 supply spans beyond either end, \[-2\.1e\+07, 2\.8e\+07\] Pa\)"),
    ("p_head", [3.5e6, -5e7], r"cylinder 'cyl2': `p_head` = -5e\+07 Pa is far outside"),
    ("p_cap", [3.5e6, 1.5e9], r"`p_cap` = 1\.5e\+09 Pa is far outside"),
])
def test_state_pressures_far_outside_the_supply_range_are_refused(paper, which, value, pattern):
    with pytest.raises(errors.StateError, match=pattern):
        paper.state(**{which: value})
    ok = paper.state(p_cap=[2.7e7, -2e7])                # within the margin: a load or a valve may do this
    assert ok.p_cap[0] == 2.7e7


def test_cli_tank_pressure_far_below_vacuum_with_the_casimir_form(tmp_path):
    path = urdf_file(tmp_path, mini_urdf(robot=dict(tank_pressure="-5e8")))
    cli(tmp_path, "simulate", path, "--representation", "casimir", "--duration", "1e-3",
        pattern=r"hydropin: error: .*mini\.urdf.*`tank_pressure` = -5e\+08 Pa")
    side = sidecar(tmp_path, tank_pressure="-3e6", supply_pressure="7e6")
    cli(tmp_path, "simulate", side, "--representation", "casimir", "--duration", "1e-3",
        pattern=r"`tank_pressure` = -3e\+06 Pa")


# =========================================================================== 3. trajectory files
@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    robot = hp.load_robot("arm_1dof")
    tr = hp.simulate(robot, robot.rest_state(), 2e-3, hp.inputs.sine(1e-3, 300.0), method="RK4", dt=2e-4)
    path = tr.save(tmp_path_factory.mktemp("traj") / "run.npz")
    with np.load(path) as z:
        return path, {k: z[k] for k in z.files}


def _header_only_npz(path: Path, shapes: dict, meta: dict) -> None:
    """An npz whose members carry headers claiming ``shapes`` but only a few bytes of data: a bomb
    needs no more to make a naive loader allocate."""
    from numpy.lib import format as npy

    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        with zf.open("meta.npy", "w") as fh:
            npy.write_array(fh, np.array(json.dumps(meta)))
        for name, shape in shapes.items():
            with zf.open(name + ".npy", "w") as fh:
                npy.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": shape})
                fh.write(bytes(64))


@pytest.mark.parametrize("n", [50_000_000, 3_000_000_000])
def test_a_decompression_bomb_is_refused_from_its_headers(saved, tmp_path, n):
    from hydropin.results.trajectory import ARRAYS

    _, arrays = saved
    meta = json.loads(str(arrays["meta"]))
    shapes = {k: (n,) + arrays[k].shape[1:] for k in ARRAYS}
    bomb = tmp_path / "bomb.npz"
    _header_only_npz(bomb, shapes, meta)
    assert bomb.stat().st_size < 100_000
    start = time.perf_counter()
    with pytest.raises(errors.TrajectoryFileError, match=r"bomb\.npz: its arrays would take [\d.e+]+ GB in memory "
                                                         rf"\({n} samples\), above the limit"):
        hp.Trajectory.load(bomb)
    assert time.perf_counter() - start < 2.0


def test_the_size_limit_applies_to_real_files_too(saved):
    path, arrays = saved
    with pytest.raises(errors.TrajectoryFileError, match=r"above the limit of 1e-06 GB"):
        hp.Trajectory.load(path, max_bytes=1_000)
    assert len(hp.Trajectory.load(path)) == arrays["t"].size


@pytest.mark.parametrize("name,array", [
    ("q", lambda a: a.astype(str)),
    ("p_cap", lambda a: a.astype(complex)),
    ("v", lambda a: a > 0),
    ("energy", lambda a: a.astype(np.int64)),
    ("states", lambda a: a.astype("datetime64[s]")),
])
def test_arrays_of_other_dtypes_are_refused(saved, tmp_path, name, array):
    _, arrays = saved
    arrays = dict(arrays)
    arrays[name] = array(arrays[name])
    np.savez(tmp_path / "typed.npz", **arrays)
    with pytest.raises(errors.TrajectoryFileError, match=r"typed\.npz is not a readable hydropin \.npz \(array "
                                                         rf"`{name}` has dtype"):
        hp.Trajectory.load(tmp_path / "typed.npz")


@pytest.mark.parametrize("name,width", [("q", 3), ("p_cap", 2), ("states", 5), ("ee_position", 2)])
def test_arrays_whose_widths_disagree_with_the_metadata_are_refused(saved, tmp_path, name, width):
    _, arrays = saved
    arrays = dict(arrays)
    arrays[name] = np.zeros((arrays["t"].size, width))
    np.savez(tmp_path / "wide.npz", **arrays)
    with pytest.raises(errors.TrajectoryFileError, match=r"wide\.npz: array widths "
                                                         rf"\{{.*'{name}'.*do not fit 1 cylinders and 1 joints"):
        hp.Trajectory.load(tmp_path / "wide.npz")


@pytest.mark.parametrize("edit,pattern", [
    (lambda d: d.update(joint_damping=[363.0, 1.0, 2.0]), r"design table `joint_damping` must be a list of 1 numbers "
                                                          r"\(one per joint\), got 3 entries"),
    (lambda d: d.update(joint_damping="363"), r"`joint_damping` must be a list of 1 numbers.*got str"),
    (lambda d: d.update(q_nominal=[True]), r"`q_nominal` must be a list of 1 numbers"),
    (lambda d: d["cylinders"].append({"name": "ghost"}), r"`cylinders` must be rows naming the cylinders \['cyl1'\]"),
    (lambda d: d.update(fluid={"pressure": 1.0}), r"design table `fluid` must map"),
    (lambda d: d.update(pump=1), r"design table: unknown entries \['pump'\]"),
])
def test_a_malformed_design_table_is_refused_at_load(saved, tmp_path, edit, pattern):
    _, arrays = saved
    arrays = dict(arrays)
    meta = json.loads(str(arrays["meta"]))
    edit(meta["design"])
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "design.npz", **arrays)
    with pytest.raises(errors.TrajectoryFileError, match=pattern):
        hp.Trajectory.load(tmp_path / "design.npz")


@pytest.mark.parametrize("name,where", [("p_cap", "all"), ("states", "one"), ("q", "one")])
def test_non_finite_states_in_a_file_are_refused(saved, tmp_path, name, where):
    _, arrays = saved
    arrays = dict(arrays)
    a = arrays[name].copy()
    if where == "all":
        a[:] = np.nan
    else:
        a[-1, 0] = np.inf
    arrays[name] = a
    np.savez(tmp_path / "nan.npz", **arrays)
    with pytest.raises(errors.TrajectoryFileError, match=rf"nan\.npz: `{name}` is not finite at \d+ of \d+ samples"):
        hp.Trajectory.load(tmp_path / "nan.npz")
    if name == "p_cap":  # the replay CLI says so in one line
        cli(tmp_path, "replay", tmp_path / "nan.npz", "--html", tmp_path / "r.html", pattern=r"`p_cap` is not finite")


def test_an_impossible_design_table_is_a_trajectory_error_when_rebuilt(saved):
    from hydropin.results.trajectory import robot_for_trajectory

    path, _ = saved
    tr = hp.Trajectory.load(path)
    robot = hp.load_robot("arm_1dof")
    tr.design = dict(tr.design, fluid=dict(tr.design["fluid"], supply_pressure=1.5e9))
    tr.design_fingerprint = "changed"
    with pytest.raises(errors.TrajectoryFileError, match=r"describes an impossible robot: "
                                                         r".*`supply_pressure` = 1\.5e\+09 Pa"):
        robot_for_trajectory(robot, tr)
    tr.design = dict(tr.design, joint_damping=[1.0, 2.0])
    with pytest.raises(errors.TrajectoryFileError, match=r"`joint_damping` must be a list of 1 numbers"):
        robot_for_trajectory(robot, tr)


# =========================================================================== 4. design spaces and sweeps
SPACE = """name = "hostile"
robot = "paper_2dof"
{top}
[[variables]]
name = "b1"
cylinder = "cyl1"
field = "rod_point"
component = "x"
bounds = {bounds}
{variables}
"""


def space_file(tmp_path: Path, top: str = "", bounds: str = "[0.15, 0.30]", variables: str = "",
               name="space.toml") -> Path:
    path = tmp_path / name
    path.write_text(SPACE.format(top=top, bounds=bounds, variables=variables), encoding="utf-8")
    return path


FOUR_VARIABLES = "\n".join(
    f'[[variables]]\nname = "{n}"\ncylinder = "{c}"\nfield = "{f}"\ncomponent = "{k}"\nbounds = [{lo}, {hi}]'
    for n, c, f, k, lo, hi in [("b2", "cyl2", "rod_point", "x", 0.15, 0.3),
                               ("a1", "cyl1", "base_point", "z", 0.05, 0.2),
                               ("a2", "cyl2", "base_point", "x", 0.2, 0.35)])


@pytest.mark.parametrize("top,pattern", [
    ("[sweeep]\nn = 3", r"unknown top-level table\(s\) or key\(s\) \['sweeep'\]; a design space holds \[.*'sweep'.*\]"),
    ("[objective]\nnames = ['e1']", r"\['objective'\]; a design space holds \[.*'objectives'.*\]"),
    ("robott = 'paper_2dof'", r"\['robott'\]"),
    ("sweep = 5", r"`sweep` must be a table \(\[sweep\]\), got 5"),
])
def test_a_misspelt_table_is_named_with_the_known_ones(tmp_path, top, pattern):
    with pytest.raises(errors.DesignError, match=pattern):
        load_space(space_file(tmp_path, top=top))


@pytest.mark.parametrize("sweep,pattern", [
    ('method = "lhs"\nn = 1000000000000', rf"`n` = 1000000000000 designs is above the limit of {MAX_DESIGNS}"),
    ('method = "random"\nn = 2000001', r"`n` = 2000001 designs is above the limit"),
    ('n = 1e12', r"sweep `n` must be a positive whole number, got 1000000000000\.0"),
    ('seed = "x"', r"\[sweep\]: sweep `seed` must be a whole number in \[0, 2\^63\), got 'x'"),
    ('seed = true', r"sweep `seed` must be a whole number.*got True"),
    ('seed = -4', r"sweep `seed` must be a whole number.*got -4"),
    ('n = 2.5', r"sweep `n` must be a positive whole number, got 2\.5"),
    ('n = true', r"sweep `n` must be a positive whole number, got True"),
    ('method = "grid"\npoints = [100000, 100000]', r"grid `points` \[100000, 100000\] make 1e\+10 designs, "
                                                   r"above the limit"),
    ('method = "grid"\npoints = true', r"grid `points` must be a positive whole number"),
    ('method = 3', r"unknown sampling method 3"),
])
def test_sweep_plans_are_typed_and_bounded(paper, tmp_path, sweep, pattern):
    path = space_file(tmp_path, top=f"[sweep]\n{sweep}")
    with pytest.raises(errors.DesignError, match=pattern) as info:
        sweep_from_file(path, paper)
    assert "Traceback" not in str(info.value)


@pytest.mark.parametrize("points,count", [(100000, "1e+20"), (1000, "1e+12"), (33, "1.186e+06")])
def test_a_grid_too_large_to_build_is_refused_with_its_count(paper, tmp_path, points, count):
    path = space_file(tmp_path, top=f'[sweep]\nmethod = "grid"\npoints = {points}', variables=FOUR_VARIABLES)
    problem, plan = sweep_from_file(path, paper)
    start = time.perf_counter()
    with pytest.raises(errors.DesignError,
                       match=rf"makes {re.escape(count)} designs, above the limit of {MAX_DESIGNS}"):
        plan.samples(problem.space)
    assert time.perf_counter() - start < 1.0
    with pytest.raises(errors.DesignError, match=r"above the limit"):
        sample(problem.space, "grid", points=points)


@pytest.mark.parametrize("variables,pattern", [
    ('[[variables]]\nname = "s"\ncylinder = "cyl1"\nfield = "stroke"\nbounds = [true, 0.2]',
     r"`lower` must be a finite number, got True"),
    ('[[variables]]\nname = "s"\ncylinder = "cyl1"\nfield = "cap_area"\nbounds = [1.0, 100.0]',
     r"at the bound 100 the variable sets `cap_area` = 100 m², outside the plausible range \[1e-09, 10\] m²"),
    ('[[variables]]\nname = "p"\nfield = "supply_pressure"\nbounds = [1e6, 1.5e9]',
     r"`supply_pressure` = 1\.5e\+09 Pa, outside"),
    ('[[variables]]\nname = "s"\ncylinder = "cyl1"\nfield = "stroke"\nscale = 1e300\nbounds = [0.1, 0.2]',
     r"`stroke` = 1e\+299 m, outside"),
    ('[[variables]]\nname = "c"\ncylinder = "cyl2"\nfield = "rod_point"\ncomponent = true\nbounds = [0.1, 0.2]',
     r"`component` must be x, y or z \(0, 1, 2\), got True"),
    ('[[variables]]\nname = "c"\ncylinder = ["cyl2"]\nfield = "stroke"\nbounds = [0.1, 0.2]',
     r"`cylinder` must be a cylinder name"),
])
def test_design_variables_are_typed_and_plausible(tmp_path, variables, pattern):
    with pytest.raises(errors.DesignError, match=pattern):
        load_space(space_file(tmp_path, variables=variables))


@pytest.mark.parametrize("table,pattern", [
    ("[objectives]\nnormalize = \"no\"", r"\[objectives\] `normalize` must be true or false, got 'no'"),
    ("[objectives]\nweights = { e1 = true, e2 = 0.2, e3 = 0.4 }", r"`weights` must be a table name = number"),
    ("[objectives]\nnames = \"e1\"", r"`names` must be a list of objective names"),
    ("[step]\nduration = 1e300", r"\[step\] `duration` must be a number in \(0, 10000\] s, got 1e\+300"),
    ("[step]\nn_samples = 1000000000", r"\[step\] `n_samples` must be a whole number in \[2, 1000000\]"),
    ("[step]\namplitude = true", r"\[step\] `amplitude` must be a spool step"),
    ("[step]\ndt = 1e-12", r"\[step\] `dt` = 1e-12 s needs 2e\+11 steps"),
])
def test_objective_and_step_tables_are_typed(paper, tmp_path, table, pattern):
    with pytest.raises(errors.DesignError, match=pattern):
        sweep_from_file(space_file(tmp_path, top=table), paper)


# --------------------------------------------------------------------------- the sweep CLI
@pytest.mark.parametrize("top,pattern", [
    ('[sweep]\nmethod = "lhs"\nn = 1000000000000', r"space\.toml: \[sweep\]: sweep `n` = 1000000000000 designs is "
                                                   r"above the limit"),
    ('[sweep]\nseed = "x"', r"sweep `seed` must be a whole number in \[0, 2\^63\), got 'x'"),
    ('[sweeep]\nn = 4', r"unknown top-level table\(s\) or key\(s\) \['sweeep'\]"),
    ('[sweep]\nmethod = "grid"\npoints = 100000', r"makes 1e\+20 designs, above the limit"),
])
def test_cli_sweep_with_a_hostile_space_file(tmp_path, top, pattern):
    path = space_file(tmp_path, top=top, variables=FOUR_VARIABLES)
    cli(tmp_path, "sweep", "paper_2dof", "--space", path, "--db", tmp_path / "r.sqlite", "--workers", "0", "--quiet",
        pattern=pattern)
    assert not (tmp_path / "r.sqlite").exists() or (tmp_path / "r.sqlite").stat().st_size == 0


def test_cli_plot_columns_are_checked_before_the_sweep(tmp_path):
    path = space_file(tmp_path, top='[sweep]\nmethod = "lhs"\nn = 400\n[step]\nduration = 0.2')
    start = time.perf_counter()
    for bad, pattern in (("b1,e9", r"--plot 'b1,e9': unknown column\(s\) \['e9'\]; this sweep's columns are "
                                   r"\[.*'b1'.*'score'"),
                         ("x,y,z", r"unknown column\(s\) \['x', 'y', 'z'\]")):
        cli(tmp_path, "sweep", "paper_2dof", "--space", path, "--db", tmp_path / "p.sqlite", "--workers", "0",
            "--plot", bad, "--quiet", pattern=pattern)
    assert time.perf_counter() - start < 60  # 400 designs were not run first
    assert not (tmp_path / "p.sqlite").exists() or (tmp_path / "p.sqlite").stat().st_size == 0


def test_cli_messages_name_the_real_cause(tmp_path):
    path = space_file(tmp_path, top='[sweep]\nmethod = "lhs"\nn = 3\n[step]\nduration = 0.01\nn_samples = 11')
    corrupt = tmp_path / "corrupt.sqlite"
    corrupt.write_bytes(b"SQLite format 3\x00" + os.urandom(5000))
    proc = cli(tmp_path, "sweep", "paper_2dof", "--space", path, "--db", corrupt, "--workers", "0", "--quiet",
               pattern=r"corrupt\.sqlite")
    assert "writable" not in proc.stderr and re.search(r"damaged|not a hydropin sweep", proc.stderr), proc.stderr
    # a sweep holding the database: the second one is told so (here: this process holds the lock)
    import fcntl

    held = tmp_path / "held.sqlite"
    with open(held, "a+b") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        proc = cli(tmp_path, "sweep", "paper_2dof", "--space", path, "--db", held, "--workers", "0", "--resume",
                   "--quiet", pattern=r"held\.sqlite is in use by another running hydropin sweep; wait for it")
    assert "writable" not in proc.stderr
    cli(tmp_path, "simulate", "/etc", pattern=r"/etc is a folder, not a robot file")
    cli(tmp_path, "sweep", "paper_2dof", "--space", "/etc", "--db", tmp_path / "e.sqlite",
        pattern=r"design space file /etc is a folder")
    cli(tmp_path, "replay", "/etc", "--html", tmp_path / "x.html", pattern=r"trajectory '/etc' is a folder")


# --------------------------------------------------------------------------- the simulate CLI
@pytest.mark.parametrize("argv,pattern", [
    (["arm_1dof", "--samples", "1000000000000"], r"--samples 1000000000000 would take [\d.e+]+ GB, "
                                                 r"more than the .* budget"),
    (["paper_2dof", "--samples", "50000000"], r"--samples 50000000 would take .* ask for fewer --samples"),
    (["arm_1dof", "--method", "RK4", "--duration", "1e7"], r"RK4 with dt = 1e-05 s needs 1000000000000 steps"),
    (["paper_2dof", "--method", "ABM4", "--duration", "10", "--dt", "1e-9"],
     r"ABM4 with dt = 1e-09 s needs 10000000000 steps"),
    (["paper_2dof", "--method", "RK4", "--duration", "1e4", "--samples", "0", "--engine", "compiled"],
     r"RK4 with dt = 1e-05 s needs 1000000000 steps"),
])
def test_cli_simulate_checks_the_requested_memory_at_the_door(tmp_path, argv, pattern):
    start = time.perf_counter()
    cli(tmp_path, "simulate", *argv, pattern=pattern)
    assert time.perf_counter() - start < 60


# =========================================================================== 5. pool workers die with their parent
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
                             str(db), "--workers", "2", "--quiet"], cwd=tmp_path, env=_env(tmp_path),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.time() + 120
        workers: list[int] = []
        while time.time() < deadline and proc.poll() is None:
            workers = _children(proc.pid)
            if len(workers) >= 2:
                break
            time.sleep(0.1)
        assert len(workers) >= 2, proc.stderr.read() if proc.poll() is not None else "no workers started"
        time.sleep(1.0)                                   # the workers are busy with their chunks
        os.kill(proc.pid, sig)
        proc.wait(timeout=30)
        gone_by = time.time() + 5.0
        while time.time() < gone_by and any(_alive(w) for w in workers):
            time.sleep(0.05)
        assert not [w for w in workers if _alive(w)], "pool workers outlived the sweep"
        assert proc.returncode != 0
        err = proc.stderr.read()                          # EOF: no worker holds the pipe any more
        if sig == signal.SIGTERM:
            assert "Traceback" not in err, err
            assert proc.returncode == 128 + signal.SIGTERM and "terminated (SIGTERM)" in err, err
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)           # clean up whatever this test started
        except (ProcessLookupError, PermissionError):
            pass
        if proc.poll() is None:
            proc.wait(timeout=10)


# =========================================================================== 6. fuzzing
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

FUZZ = settings(max_examples=50, deadline=10_000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.filter_too_much])

ROBOT_FIELDS = ("version", "bulk_modulus", "bulk_modulus_slope", "supply_pressure", "tank_pressure", "joint_damping",
                "valve_regularization", "end_effector")
CYL_FIELDS = ("name", "cap_area", "head_area", "stroke", "cap_dead_volume", "head_dead_volume", "flow_coefficient",
              "viscous_friction", "mid_length")
VALID = {"version": 1, "bulk_modulus": 1.5e9, "bulk_modulus_slope": 0.0, "supply_pressure": 7e6, "tank_pressure": 0.0,
         "joint_damping": 363.0, "valve_regularization": 0.0, "end_effector": "tip", "name": "cyl1", "cap_area": 7e-4,
         "head_area": 5.4e-4, "stroke": 0.075, "cap_dead_volume": 2e-6, "head_dead_volume": 2e-6,
         "flow_coefficient": 1.63e-7, "viscous_friction": 0.0, "mid_length": 0.25}

#: hostile scalars: magnitudes, signs, non-finite values, bools, text, huge integers, empty things
hostile = st.one_of(
    st.sampled_from([0, -1, 1, 1e300, -1e300, 1.5e9, 1e-300, 5e-324, math.inf, -math.inf, math.nan, True, False,
                     "", "1e3", "abc", "0x10", 10 ** 30, -(10 ** 30), 2 ** 63, 10 ** 400]),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(min_value=-(10 ** 20), max_value=10 ** 20),
    st.text(max_size=8),
    st.lists(st.floats(-10, 10), max_size=4),
    st.dictionaries(st.sampled_from(["link", "xyz", "a"]), st.integers(-3, 3), max_size=2),
)
field_name = st.one_of(st.sampled_from(ROBOT_FIELDS + CYL_FIELDS), st.from_regex(r"[a-z_]{1,10}", fullmatch=True))


def _value(field: str, draw_hostile, use_valid: bool):
    return VALID[field] if use_valid and field in VALID else draw_hostile


GOOD_VALUES = {"bulk_modulus": [1.5e9, 1e9], "bulk_modulus_slope": [0.0, 8.0], "supply_pressure": [7e6, 2e7],
               "tank_pressure": [0.0, 1e5], "joint_damping": [0.0, 363.0], "valve_regularization": [0.0, 1e4],
               "cap_area": [7e-4, 1e-3], "head_area": [5.4e-4, 3e-4], "stroke": [0.075, 0.2],
               "mid_length": [0.25, 0.26],
               "flow_coefficient": [1.63e-7, 0.0], "viscous_friction": [0.0, 100.0]}


@st.composite
def annotation(draw):
    """(robot-level fields, cylinder fields, base xyz, nominal table): the valid template with one to
    three fields replaced (a plausible value, a hostile one) or deleted, or unknown fields added."""
    robot = {f: VALID[f] for f in ROBOT_FIELDS if f in VALID}
    cyl = {f: VALID[f] for f in CYL_FIELDS if f != "mid_length"}
    for _ in range(draw(st.integers(1, 3))):
        target = draw(st.sampled_from([robot, cyl]))
        key = draw(field_name)
        action = draw(st.sampled_from(["hostile", "hostile", "good", "delete"]))
        if action == "delete":
            target.pop(key, None)
        elif action == "good" and key in GOOD_VALUES:
            target[key] = draw(st.sampled_from(GOOD_VALUES[key]))
        else:
            target[key] = draw(hostile)
    xyz = draw(st.one_of(st.just([0.0, 0.0, 0.15]), st.just([0.0, 0.0, 0.15]),
                         st.lists(hostile, min_size=0, max_size=4)))
    nominal = draw(st.one_of(st.just({}), st.dictionaries(st.sampled_from(["joint1", "elbow"]),
                                                          st.one_of(hostile, st.floats(-0.2, 0.2)), max_size=2)))
    return robot, cyl, xyz, nominal


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    raise TypeError(value)


def _outcome(load):
    """A result or a HydropinError: anything else (or more than 10 s) fails the test."""
    start = time.perf_counter()
    try:
        load()
    except hp.HydropinError:
        pass
    assert time.perf_counter() - start < 10.0


def _load_and_step(path):
    """Load, build the rest state, and take a few fixed steps: deeper code sees the numbers too."""
    robot = hp.load_robot(path)
    x0 = robot.rest_state(strict=False)
    hp.simulate(robot, x0, 5e-4, hp.inputs.step(1e-3), method="RK4", dt=1e-4, progress=False)


@FUZZ
@given(annotation())
def test_fuzz_sidecar_annotations(tmp_path, case):
    robot, cyl, xyz, nominal = case
    (tmp_path / "plain.urdf").write_text(mini_urdf(hydraulics=False), encoding="utf-8")
    lines = ["[hydraulics]", 'urdf = "plain.urdf"'] + [f"{k} = {_toml(v)}" for k, v in robot.items()]
    if nominal:
        lines += ["[hydraulics.nominal]"] + [f"{k} = {_toml(v)}" for k, v in nominal.items()]
    lines += ["[[hydraulics.cylinder]]"] + [f"{k} = {_toml(v)}" for k, v in cyl.items()]
    lines += [f'base = {{ link = "pedestal", xyz = {_toml(xyz)} }}',
              'rod_end = { link = "link1", xyz = [0.2, 0.0, 0.0] }']
    path = tmp_path / "fuzz.hydro.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    _outcome(lambda: _load_and_step(path))


@FUZZ
@given(annotation(), st.sampled_from(["4", "-4", "0", "1e300", "nan"]), st.sampled_from(["-3", "0", "1e300"]))
def test_fuzz_urdf_annotations(tmp_path, case, mass, lower):
    robot, cyl, xyz, nominal = case

    def text(v):
        return " ".join(map(str, v)) if isinstance(v, list) else str(v)

    extra = "".join(f'<hydro:nominal joint={quoteattr(k)} position={quoteattr(text(v))}/>' for k, v in nominal.items())
    urdf = mini_urdf(robot={k: None for k in ROBOT_ATTRS}, cyl={k: None for k in CYL_ATTRS}, extra=extra,
                     base=text(xyz), mass=mass, lower=lower, upper="3")
    # the attribute sets drawn above replace the template's
    urdf = urdf.replace("<hydro:hydraulics >", f"<hydro:hydraulics {_attrs({k: text(v) for k, v in robot.items()})}>")
    urdf = urdf.replace("<hydro:cylinder >", f"<hydro:cylinder {_attrs({k: text(v) for k, v in cyl.items()})}>")
    path = tmp_path / "fuzz.urdf"
    path.write_text(urdf, encoding="utf-8")
    _outcome(lambda: _load_and_step(path))


VARIABLE_KEYS = ("name", "cylinder", "field", "component", "bounds", "lower", "upper", "offset", "scale", "description")
FIELDS = ("base_point", "rod_point", "cap_area", "stroke", "mid_length", "supply_pressure", "bulk_modulus", "pump")
GOOD_VARIABLES = [
    {"name": "b1", "cylinder": "cyl1", "field": "rod_point", "component": "x", "bounds": [0.15, 0.3]},
    {"name": "a2", "cylinder": "cyl2", "field": "base_point", "component": "x", "bounds": [0.2, 0.35]},
    {"name": "ps", "field": "supply_pressure", "bounds": [5e6, 9e6]},
]
GOOD_TABLE_VALUES = {
    "method": st.sampled_from(["grid", "lhs", "random"]), "n": st.integers(1, 5), "seed": st.integers(0, 99),
    "points": st.one_of(st.integers(1, 3), st.lists(st.integers(1, 3), min_size=1, max_size=3)),
    "names": st.just(["e1", "e2"]), "weights": st.just({"e1": 0.5, "e2": 0.5}), "case": st.sampled_from(["I", "II"]),
    "normalize": st.booleans(), "engine": st.sampled_from(["reference", "auto"]),
    "representation": st.sampled_from(["pressure", "casimir", "reduced"]), "amplitude": st.sampled_from([1e-3, 0.0]),
    "duration": st.sampled_from([0.01, 0.02]), "n_samples": st.integers(2, 21), "rtol": st.sampled_from([1e-6, 1e-7]),
    "dt": st.sampled_from([1e-4, 1e-3]),
}


@st.composite
def design_space(draw):
    """A valid space and plan with a few fields replaced by hostile values, unknown keys or tables."""
    variables = [dict(v) for v in draw(st.lists(st.sampled_from(GOOD_VARIABLES), min_size=1, max_size=3,
                                                unique_by=lambda v: v["name"]))]
    tables = {"sweep": {"method": "lhs", "n": 3, "seed": 0},
              "objectives": {"names": ["e1", "e2"], "engine": "reference"},
              "step": {"duration": 0.01, "n_samples": 11}}
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(["variable", "sweep", "objectives", "step", "top"]))
        if where == "variable":
            var = draw(st.sampled_from(variables))
            key = draw(st.one_of(st.sampled_from(VARIABLE_KEYS), st.from_regex(r"[a-z]{1,6}", fullmatch=True)))
            if draw(st.booleans()) and key in var:
                del var[key]
            else:
                var[key] = draw(st.one_of(hostile, st.sampled_from(FIELDS), st.lists(hostile, min_size=2, max_size=2)))
        elif where == "top":
            tables[draw(st.sampled_from(["sweeep", "objective", "variables_", "steps"]))] = {"n": 3}
        else:
            key = draw(st.sampled_from(sorted({"sweep": ("method", "n", "seed", "points"),
                                               "objectives": ("names", "weights", "case", "normalize", "engine",
                                                              "representation"),
                                               "step": ("amplitude", "duration", "n_samples", "rtol", "dt",
                                                        "method")}[where])))
            good = GOOD_TABLE_VALUES.get(key, st.just("RK45"))
            tables[where][key] = draw(st.one_of(hostile, good, st.sampled_from([10 ** 7, 10 ** 12, -1, "x", True])))
    return variables, tables


@FUZZ
@given(design_space())
def test_fuzz_design_spaces(paper, tmp_path, case):
    variables, tables = case
    lines = ['name = "fuzz"']
    for name, table in tables.items():
        lines += [f"[{name}]"] + [f"{k} = {_toml(v)}" for k, v in table.items()]
    for var in variables:
        lines += ["[[variables]]"] + [f"{k} = {_toml(v)}" for k, v in var.items()]
    path = tmp_path / "fuzz-space.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")

    def run():
        problem, plan = sweep_from_file(path, paper)
        X = plan.samples(problem.space)
        assert X.ndim == 2 and X.shape[1] == problem.space.dim
        if len(X):
            try:
                problem.space.robot_at(paper, X[0])
            except errors.DesignError:
                pass

    _outcome(run)
