"""Translation units of a kernel build, compiled in parallel; the Jacobian as a unit of its own.

Step of the data flow: *engines / compiled*. :func:`hydropin.engines.compiled.codegen.build_kernel`
writes the time loop with its right-hand side as one translation unit (gcc may inline the RHS into the
stepping loops) and the parts called less often -- the watched quantities, a sampled controller's
update, the exact Jacobian -- as translation units of their own. They compile at once, one gcc per
usable core, and are linked into one library. The Jacobian is the largest generated function by far
(several times the RHS, evaluated once per implicit step) and gcc's optimiser spends most of a
build on it, so it is compiled with ``-Og``: straight-line arithmetic keeps nearly the code of
``-O2`` at a fraction of the optimiser's work. No floating-point operation is reordered by either
level (no ``-ffast-math``, no contraction on the baseline x86-64 target), so every number is the
same bit for bit; ``tests/unit/engines/test_kernel_build.py`` checks it.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import platform
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hydropin.cache import Cache
from hydropin.engines.compiled.driver import MATH_HEADER, write_math_header
from hydropin.errors import SimulationError

__all__ = ["Unit", "compile_units", "jacobian_units", "rhs_jacobian", "prototypes", "declarations", "build_slots",
           "usable_flags", "lane_isa", "lane_target", "LANE_ISAS", "HOT_FLAGS", "LANE_FLAGS",
           "COLD_FLAGS", "LARGE_RHS_FLAGS", "LARGE_RHS", "OPTIONAL_FLAGS"]

#: Flags of the loop's translation unit and of the small generated functions. ``-fno-semantic-interposition``
#: lets gcc inline and call directly the functions a unit defines (casadi's helpers such as ``sq``, the RHS
#: into the steps): in a ``-fPIC`` library it otherwise calls each through the PLT.
#: ``-fno-builtin-fmin/-fmax``: gcc treats the builtins as commutative and swaps their operands at will, and libm
#: returns one argument or the other for zeros of both signs, so the sign of such a zero would depend on the call
#: site; as plain calls they take their operands in casadi's order everywhere (the lane code's fallback too).
LIBM_CALLS = ("-fno-builtin-fmin", "-fno-builtin-fmax")
HOT_FLAGS = ("-O2", "-fPIC", "-fno-math-errno", "-fno-semantic-interposition", *LIBM_CALLS)
#: Flags of the loop's unit in a kernel that steps environments in vector lanes (:mod:`.lanes`), beside the
#: instruction set of :func:`lane_target`: no contraction into fused multiply-adds, which AVX2 and AVX-512 could
#: otherwise form (the scalar path has none).
LANE_FLAGS = (*HOT_FLAGS, "-ffp-contract=off")
#: Instruction sets of a lanes kernel's loop unit, best first: (name, gcc flags). A lanes kernel is built for the
#: CPU it runs on (an FMU's sources have no lanes), so for one set, not as clones for several (a clone for the
#: baseline doubled hyq_floating's build); the set is in the kernel's key, so a cache folder shared with another
#: CPU never hands over a binary it cannot run. With x86-64-v4 (AVX-512) the lanes are 512-bit vectors
#: (:func:`hydropin.engines.compiled.lanes.lane_width`).
LANE_ISAS = (("x86-64-v4", ("-march=x86-64-v4", "-mtune=generic")), ("avx2", ("-mavx2",)), ("baseline", ()))
#: Flags of the Jacobian's blocks: large straight-line code evaluated once per implicit step.
COLD_FLAGS = ("-Og", "-fPIC", "-fno-math-errno", "-fno-semantic-interposition", "-DHP_SC_COLD")
#: Flags of a large generated RHS (more than :data:`LARGE_RHS` instructions), compiled as a unit of its own
#: beside the loop's: ``-O2`` without partial-redundancy elimination, the pass that costs most on a function
#: of many thousand statements and finds little in straight-line code whose common subexpressions casadi has
#: already merged (``-O1`` would halve the compile again, but the RHS then runs about a tenth slower). No
#: floating-point operation is reordered: the same bits.
LARGE_RHS_FLAGS = ("-O2", "-fno-tree-pre", "-fPIC", "-fno-math-errno", "-fno-semantic-interposition", *LIBM_CALLS)
#: Generated instructions (casadi's count) above which the RHS is compiled with :data:`LARGE_RHS_FLAGS`.
LARGE_RHS = 4000
#: Flags that only make the code faster (every number is the same without them): left out for a compiler
#: that refuses them (an older clang, say) instead of failing the build.
OPTIONAL_FLAGS = frozenset({"-fno-semantic-interposition", "-fno-tree-pre"})
#: Statements per segment of the Jacobian (one translation unit each); 0: one segment. gcc at ``-Og``
#: compiles the whole function in less CPU time than the sum of its parts (it falls back to cheaper
#: algorithms on very large functions), so segments pay only where many cores compile them at once.
SEGMENT_LINES = 0


@dataclass(frozen=True)
class Unit:
    """One C file of a build: ``name`` (``*.c`` in the build folder) and its compiler flags."""

    name: str
    flags: tuple[str, ...]


_ACCEPTED = Cache("engines.compiled.accepted_flags", maxsize=32)


def _accepts(compiler: str, flag: str) -> bool:
    """Whether ``compiler`` compiles a one-line C file with ``flag`` (warnings as errors: clang only warns about
    some optimisation flags it ignores); asked once per compiler and flag."""
    def probe() -> bool:
        try:
            res = subprocess.run([compiler, flag, "-Werror", "-x", "c", "-c", "-", "-o", os.devnull],
                                 input=b"int hp_probe;\n", capture_output=True, timeout=120)
        except (OSError, subprocess.SubprocessError):
            return False
        return res.returncode == 0

    return _ACCEPTED.get((compiler, flag), probe)


def lane_isa() -> str:
    """The best of :data:`LANE_ISAS` this CPU runs: numpy's detection of its features (the operating system's
    support included), else the flags of ``/proc/cpuinfo``; "baseline" elsewhere (another architecture)."""
    return _LANE_ISA.get("isa", _detect_isa)


def _cpu_has(feature: str) -> bool:
    try:   # numpy 2 (numpy 1: numpy.core)
        from numpy._core._multiarray_umath import __cpu_features__ as found
    except ImportError:
        try:
            from numpy.core._multiarray_umath import __cpu_features__ as found
        except ImportError:
            found = None
    if found is not None and feature in found:
        return bool(found[feature])
    try:
        flags = Path("/proc/cpuinfo").read_text().split("\nflags", 1)[1].split("\n", 1)[0].split()
    except (OSError, IndexError):
        return False
    needs = {"AVX2": ["avx2"], "AVX512_SKX": ["avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"]}
    return all(f in flags for f in needs.get(feature, [feature.lower()]))


def _detect_isa() -> str:
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return "baseline"
    if _cpu_has("AVX512_SKX"):
        return "x86-64-v4"
    return "avx2" if _cpu_has("AVX2") else "baseline"


_LANE_ISA = Cache("engines.compiled.lane_isa", maxsize=1)


def lane_target(compiler: str, isa: str) -> tuple[str, tuple[str, ...]]:
    """``(name, flags)`` of ``isa`` (:func:`lane_isa`), or of the best set below it that ``compiler`` accepts."""
    names = [name for name, _ in LANE_ISAS]
    for name, flags in LANE_ISAS[names.index(isa):]:
        if all(_accepts(compiler, f) for f in flags):
            return name, flags
    return LANE_ISAS[-1]


def usable_flags(compiler: str, flags) -> tuple[str, ...]:
    """``flags`` without the :data:`OPTIONAL_FLAGS` that ``compiler`` refuses."""
    return tuple(f for f in flags if f not in OPTIONAL_FLAGS or _accepts(compiler, f))


def build_slots() -> int:
    """Compilers run at once: the cores this process may use (at least 1)."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    return max(1, n)


def _prototype(name: str) -> str:
    return (f"int {name}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);")


def prototypes(names) -> str:
    """C declarations of casadi-generated functions defined in other translation units."""
    lines = ["/* Defined in other translation units of this build (hydropin.engines.compiled.toolchain). */"]
    return "\n".join(lines + [_prototype(n) for n in names]) + "\n"


def declarations(names) -> str:
    """What the time loop's unit needs of generated functions compiled elsewhere: casadi's scalar types and
    the functions' declarations (the text the loop includes in place of their code)."""
    head = ["#include <math.h>", "#ifndef casadi_real", "#define casadi_real double", "#endif",
            "#ifndef casadi_int", "#define casadi_int long long int", "#endif"]
    return "\n".join(head) + "\n" + prototypes(names)


def _split_body(text: str, fname: str):
    """(prelude, statements) of the generated function ``fname`` in casadi's C ``text`` (``avoid_stack``:
    one statement per line on ``arg``, ``res`` and ``w``), or None if the text is not of that form."""
    lines = text.splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.startswith(f"static int {fname}("))
        stop = next(i for i in range(start + 1, len(lines)) if lines[i] == "  return 0;")
    except StopIteration:
        return None
    body = lines[start + 1:stop]
    if lines[stop + 1] != "}" or not all(line.startswith(("  w[", "  if (res[")) and line.endswith(";")
                                          and "iw" not in line and "mem" not in line for line in body):
        return None
    head = start - 1 if lines[start - 1].startswith("/*") else start
    return "\n".join(lines[:head]) + "\n", body


_W = re.compile(r"w\[(\d+)\]")


def _segments(chunks: list[list[str]]) -> list[list[str]]:
    """Each chunk of work-array statements as a body whose own results are local scalars: an entry it
    reads before writing it is read from ``w``, one a later chunk reads is stored back at its end.

    Locals rather than ``w[i]`` keep gcc's alias analysis (quadratic in the stores through one pointer)
    out of the segment, and reading the inputs where they are used keeps their live ranges short; the
    operations and their order are unchanged."""
    bodies, reads_first, writes = [], [], []
    for chunk in chunks:
        written: set[int] = set()
        first: set[int] = set()

        def local(m, written=written, first=first):
            i = int(m.group(1))
            if i in written:
                return f"v{i}"
            first.add(i)
            return m.group(0)

        body = []
        for line in chunk:
            if line.startswith("  w["):
                target, expr = line.split("=", 1)
                expr = _W.sub(local, expr)
                i = int(_W.findall(target)[0])
                written.add(i)
                body.append(f"  v{i}={expr}")
            else:
                body.append(_W.sub(local, line))
        bodies.append(body)
        reads_first.append(first)
        writes.append(written)
    live_after: list[set[int]] = [set() for _ in chunks]
    for k in range(len(chunks) - 2, -1, -1):
        live_after[k] = reads_first[k + 1] | (live_after[k + 1] - writes[k + 1])
    out = []
    for k, body in enumerate(bodies):
        used = sorted(writes[k])
        seg = [f"  casadi_real {', '.join(f'v{i}' for i in used[j:j + 16])};" for j in range(0, len(used), 16)]
        seg += body
        seg += [f"  w[{i}]=v{i};" for i in sorted(writes[k] & live_after[k])]
        out.append(seg)
    return out


def rhs_jacobian(ca, f):
    """``hp_jac_full(x, u, p) -> (df/dx, df/du)``, casadi's exact derivatives of ``f(x, u, p) -> dx``."""
    xs, us, ps = f.sx_in()
    dx = f(xs, us, ps)
    return ca.Function("hp_jac_full", [xs, us, ps], [ca.densify(ca.jacobian(dx, xs)), ca.densify(ca.jacobian(dx, us))])


def _solve_glue(nx: int, nu: int, row: int, nv: int) -> list[str]:
    """C that turns the acceleration rows ``row .. row + nv`` of J (nx, nx) and Fu (nx, nu), both column-major,
    into ``M⁻¹`` times themselves: M (nv, nv) factored by Cholesky (a mass matrix is symmetric positive
    definite). A factor that fails (a non-finite or singular M) leaves those rows NaN, which the loop's
    Jacobian repair replaces by differences of the RHS."""
    return [
        "static void hp_jac_solve(double* M, double* J, double* Fu) {",
        f"  enum {{ NV = {nv}, ROW = {row}, NXJ = {nx}, NUJ = {nu} }};",
        "  long i, j, k;",
        "  int ok = 1;",
        "  for (j = 0; j < NV && ok; ++j) {   /* M = L L^T, L (lower) over M's lower triangle */",
        "    double d = M[j * NV + j];",
        "    for (k = 0; k < j; ++k) d -= M[k * NV + j] * M[k * NV + j];",
        "    if (!(d > 0.0) || !isfinite(d)) { ok = 0; break; }",
        "    d = sqrt(d);",
        "    M[j * NV + j] = d;",
        "    for (i = j + 1; i < NV; ++i) {",
        "      double s = M[j * NV + i];",
        "      for (k = 0; k < j; ++k) s -= M[k * NV + i] * M[k * NV + j];",
        "      M[j * NV + i] = s / d;",
        "    }",
        "  }",
        "  for (j = 0; j < NXJ + NUJ; ++j) {",
        "    double* y = (j < NXJ ? J + j * NXJ : Fu + (j - NXJ) * NXJ) + ROW;",
        "    if (!ok) { for (i = 0; i < NV; ++i) y[i] = NAN; continue; }",
        "    for (i = 0; i < NV; ++i) {          /* L z = b */",
        "      double s = y[i];",
        "      for (k = 0; k < i; ++k) s -= M[k * NV + i] * y[k];",
        "      y[i] = s / M[i * NV + i];",
        "    }",
        "    for (i = NV - 1; i >= 0; --i) {     /* L^T y = z */",
        "      double s = y[i];",
        "      for (k = i + 1; k < NV; ++k) s -= M[i * NV + k] * y[k];",
        "      y[i] = s / M[i * NV + i];",
        "    }",
        "  }",
        "}",
    ]


def jacobian_units(ca, jac, folder: Path, *, accelerations: int | None = None,
                   lines_per_unit: int | None = None) -> list[Unit]:
    """Write the exact Jacobian ``hp_jac(x, u, p) -> (df/dx, df/du)`` as C files in ``folder``: the
    straight-line code of ``jac`` cut into consecutive segments, one translation unit each, run one after
    the other by ``hp_jac`` (work arrays of its own: the loop's are sized for the RHS).

    The segments run exactly the statements of the single generated function in their order, with the
    intermediate values in the work array between them, so the matrix is the same bit for bit.

    Parameters
    ----------
    jac : casadi.Function
        ``(x, u, p) -> (J (nx, nx), Fu (nx, nu))`` (:func:`rhs_jacobian`), or with ``accelerations``
        ``(J, Fu, M (nv, nv))`` whose rows ``accelerations .. accelerations + nv`` are ``M`` times the
        Jacobian's (``build_rhs_function(..., outputs="jacobian")``): ``hp_jac`` then solves them with M.
    accelerations : int, optional
        The first acceleration row (nq).

    Returns
    -------
    list of Unit
        The files to compile (:data:`COLD_FLAGS` for the segments).
    """
    if jac.name() != "hp_jac_full":
        jac = ca.Function("hp_jac_full", jac.sx_in(), jac.call(jac.sx_in()))
    nx, nu = jac.size1_out(0), jac.size2_out(1)
    solve = accelerations is not None
    nv = jac.size1_out(2) if solve else 0
    write_math_header(folder)
    cg = ca.CodeGenerator("hp_jac_gen.c", {"with_header": False, "avoid_stack": True})
    cg.add(jac)
    text = cg.dump()
    split = _split_body(text, "casadi_f0")
    head = ["/* Generated by hydropin.engines.compiled.toolchain: hp_jac with work arrays of its own. */",
            f'#include "{MATH_HEADER}"', "#include <stdlib.h>", "#ifndef casadi_real", "#define casadi_real double",
            "#endif", "#ifndef casadi_int", "#define casadi_int long long int", "#endif"]
    if solve:
        head += _solve_glue(nx, nu, accelerations, nv)
    entry = ["int hp_jac(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {",
             f"  casadi_int iwork[{jac.sz_iw() + 1}];",
             f"  casadi_real* work = (casadi_real*)malloc(sizeof(casadi_real) * {jac.sz_w() + nv * nv + 1});",
             "  int status = 0;",
             "  (void)iw; (void)w; (void)mem; (void)iwork;",
             "  if (!work) return 1;"]
    if solve:   # M in the work memory after casadi's own; res is the caller's (J, Fu): a copy with M's place
        entry += ["  casadi_real* out[3];", "  out[0] = res[0]; out[1] = res[1];",
                  f"  out[2] = work + {jac.sz_w() + 1};", "  res = out;"]
    tail = (["  if (status == 0) hp_jac_solve(res[2], res[0], res[1]);"] if solve else []) + \
        ["  free(work);", "  return status;", "}"]
    if split is None:   # another casadi layout: the generated function as it is, one unit
        (folder / "hp_jac_gen.c").write_text(f'#include "{MATH_HEADER}"\n' + text)
        glue = head + [_prototype("hp_jac_full")] + entry + ["  status = hp_jac_full(arg, res, iwork, work, 0);"]
        (folder / "hp_jac_glue.c").write_text("\n".join(glue + tail) + "\n")
        return [Unit("hp_jac_gen.c", COLD_FLAGS), Unit("hp_jac_glue.c", HOT_FLAGS)]
    prelude, body = split
    n = lines_per_unit or SEGMENT_LINES or max(len(body), 1)
    segments = _segments([body[i:i + n] for i in range(0, len(body), n)] or [[]])
    units = []
    for k, seg in enumerate(segments):
        name = f"hp_jac_{k}.c"
        start = f"void hp_jac_seg{k}(const casadi_real** arg, casadi_real** res, casadi_real* w) {{\n"
        # casadi's prelude with hp_math.h first (the generated sin and cos, as in every generated unit)
        (folder / name).write_text(f'#include "{MATH_HEADER}"\n' + prelude.replace("hp_jac_gen_", f"hp_jac_{k}_")
                                   + start + "\n".join(seg) + "\n}\n")
        units.append(Unit(name, COLD_FLAGS))
    glue = head + [f"void hp_jac_seg{k}(const casadi_real** arg, casadi_real** res, casadi_real* w);"
                   for k in range(len(segments))] + entry
    glue += [f"  hp_jac_seg{k}(arg, res, work);" for k in range(len(segments))]
    (folder / "hp_jac_glue.c").write_text("\n".join(glue + tail) + "\n")
    return [*units, Unit("hp_jac_glue.c", HOT_FLAGS)]


def _die_with_parent():   # pragma: no cover - runs in the child between fork and exec
    if _PRCTL is not None:
        _PRCTL(1, int(signal.SIGKILL))   # PR_SET_PDEATHSIG: a killed Python takes its compilers along


try:
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None
except (OSError, AttributeError):
    _PRCTL = None


class _Pool:
    """gcc processes of one build, at most :func:`build_slots` at once; every one still running is
    killed (with its own children) when the build ends early."""

    def __init__(self, folder: Path):
        self.folder, self.slots = folder, build_slots()
        self.queue: list[list[str]] = []
        self.running: list[tuple[subprocess.Popen, list[str], Path]] = []
        self.started = 0

    def submit(self, cmd: list[str]) -> None:
        self.queue.append(cmd)
        self._fill()

    def _fill(self) -> None:
        while self.queue and len(self.running) < self.slots:
            cmd = self.queue.pop(0)
            self.started += 1
            log = self.folder / f"cc{self.started}.log"
            with open(log, "wb") as fh:
                proc = subprocess.Popen(cmd, cwd=self.folder, stdout=fh, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, start_new_session=True,
                                        preexec_fn=_die_with_parent if _PRCTL is not None else None)
            self.running.append((proc, cmd, log))

    def wait(self) -> None:
        """Until every submitted command has finished; raise on the first that failed."""
        while self.running or self.queue:
            for item in list(self.running):
                proc, cmd, log = item
                if proc.poll() is None:
                    continue
                self.running.remove(item)
                if proc.returncode != 0:
                    text = log.read_text(errors="replace")
                    raise SimulationError(f"compiling the kernel failed ({' '.join(cmd)}):\n{text[-4000:]}")
            self._fill()
            if self.running:
                time.sleep(0.002)

    def kill(self) -> None:
        for proc, _, _ in self.running:
            with contextlib.suppress(OSError):
                os.killpg(proc.pid, signal.SIGKILL)
            with contextlib.suppress(OSError):
                proc.kill()
            proc.wait()
        self.running, self.queue = [], []


@contextlib.contextmanager
def compile_units(folder: Path, compiler: str, out: Path):
    """A context giving ``submit(unit)``: each unit is compiled to an object file as soon as a slot is
    free; on leaving, the objects are linked into the shared library ``out``. An exception inside (or
    a failed compile) kills the compilers still running."""
    pool = _Pool(folder)
    objects: list[str] = []

    def submit(unit: Unit) -> None:
        obj = unit.name[:-2] + ".o"
        objects.append(obj)
        pool.submit([compiler, *usable_flags(compiler, unit.flags), "-c", unit.name, "-o", obj])

    try:
        yield submit
        pool.wait()
        pool.submit([compiler, "-shared", "-fPIC", "-pthread", *objects, "-o", str(out), "-lm"])
        pool.wait()
    finally:
        pool.kill()
