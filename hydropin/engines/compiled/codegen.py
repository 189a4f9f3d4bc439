"""Generate C for a casadi RHS + the time-loop driver, compile with gcc, and wrap the library in ctypes.

Step of the data flow: *engines / compiled*. One shared library per robot topology and options
(the cache key is chosen by the caller: a hash of the Pinocchio model, the cylinder topology, the
representation and the options). Design parameters are runtime inputs of the library, so one
binary serves a whole sweep. Where libraries are kept and which may be loaded (trusted folders,
this user's signature): :mod:`hydropin.engines.compiled.kernel_cache`. Cache folder:
``$HYDROPIN_CACHE_DIR``, else ``platformdirs.user_cache_dir("hydropin")``, else ``~/.cache/hydropin``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from hydropin.cache import Cache
from hydropin.engines.abi import (
    ABI_HASH,
    EVAL_ARGS,
    METHOD_CODES,
    OPTION_FIELDS,
    SIMULATE_ARGS,
    STATS_COLUMNS,
    WATCH_CODES,
    Options,
    Status,
    argtypes,
)
from hydropin.engines.compiled.driver import DRIVER_VERSION, MATH_HEADER, render_driver, render_eval, write_math_header
from hydropin.engines.compiled.kernel_cache import (  # noqa: F401 (re-exported)
    KEY_FILE,
    KernelLoadError,
    cache_dir,
    kernel_symbols,
    load_kernel,
    load_library,
    seal_file,
    signing_key,
)
from hydropin.engines.compiled.lanes import lane_groups, lane_helpers, lane_source, lane_width
from hydropin.engines.compiled.toolchain import (
    COLD_FLAGS,
    HOT_FLAGS,
    LANE_FLAGS,
    LARGE_RHS,
    LARGE_RHS_FLAGS,
    Unit,
    compile_units,
    declarations,
    jacobian_units,
    lane_isa,
    lane_target,
    prototypes,
    rhs_jacobian,
    usable_flags,
)
from hydropin.engines.watch import WATCH_STATS
from hydropin.errors import SimulationError
from hydropin.progress import announce

__all__ = ["CompiledKernel", "KernelLoadError", "cache_dir", "signing_key", "find_compiler", "build_kernel",
           "METHOD_CODES"]

COMPILE_FLAGS = ("-O2", "-fPIC", "-shared", "-fno-math-errno", "-fno-semantic-interposition")

#: Libraries loaded by this process, by cache key (a library evicted here is loaded again from disk).
LIBRARIES = Cache("engines.compiled.libraries", maxsize=256)
_COMPILERS = Cache("engines.compiled.compiler", maxsize=8)


def find_compiler() -> str | None:
    """Path of a C compiler (``$CC``, gcc, cc, clang) or None (memoised per ``$CC`` and ``$PATH``)."""
    cc_env, path_env = os.environ.get("CC"), os.environ.get("PATH")
    return _COMPILERS.get((cc_env, path_env), lambda: _find_compiler(cc_env, path_env))


def _find_compiler(cc_env: str | None, path_env: str | None) -> str | None:
    for name in (cc_env, "gcc", "cc", "clang"):
        if name:
            path = shutil.which(name, path=path_env)
            if path:
                return path
    return None


_char_at = ctypes.c_char.from_buffer
_addressof = ctypes.addressof


def address(a: np.ndarray) -> int:
    """Address of the first byte of a C-contiguous array; the caller keeps ``a`` alive during the C call.

    Through ctypes' buffer protocol, which costs a fraction of numpy's ``__array_interface__`` (the per-call
    path takes several); read-only and empty arrays take numpy's.
    """
    try:
        return _addressof(_char_at(a))
    except (TypeError, ValueError, BufferError):
        return a.__array_interface__["data"][0]


def check_abi(lib, path: Path, layout: bool = True) -> None:
    """Raise :class:`KernelLoadError` unless ``lib`` was compiled with this :mod:`hydropin.engines.abi`: the
    header's hash and (``layout``) the offsets and size of ``hp_options_t`` as ctypes lays them out."""
    (f_hash,) = kernel_symbols(lib, path, ("hp_abi_hash",))
    f_hash.restype, f_hash.argtypes = ctypes.c_uint, []
    got = f_hash()
    if got != ABI_HASH:
        raise KernelLoadError(f"cached kernel {path} was compiled against another interface (hp_abi.h hash "
                              f"{got:08x}, expected {ABI_HASH:08x}); delete the file to rebuild it.")
    if not layout:
        return
    (f_layout,) = kernel_symbols(lib, path, ("hp_options_layout",))
    f_layout.restype, f_layout.argtypes = ctypes.c_long, [ctypes.c_void_p]
    offsets = (ctypes.c_long * len(OPTION_FIELDS))()
    size = f_layout(ctypes.addressof(offsets))
    want = [getattr(Options, f.name).offset for f in OPTION_FIELDS]
    if size != ctypes.sizeof(Options) or list(offsets) != want:
        raise KernelLoadError(f"cached kernel {path} lays out hp_options_t as {list(offsets)} ({size} bytes), ctypes "
                              f"as {want} ({ctypes.sizeof(Options)} bytes); delete the file to rebuild it.")


class CompiledKernel:
    """A loaded shared library exposing ``hp_simulate`` and ``hp_eval_rhs``.

    Parameters
    ----------
    path : Path
        The ``.so`` file.
    nx, nu, np_ : int
        State, input and parameter dimensions the library was generated for (checked on load).
    """

    def __init__(self, path: Path, nx: int, nu: int, np_: int):
        self.path = Path(path)
        lib = load_library(self.path)
        f_nx, f_nu, f_np, _, _, f_nw, f_ctx = kernel_symbols(lib, self.path, ("hp_nx", "hp_nu", "hp_np", "hp_simulate",
                                                                         "hp_eval_rhs", "hp_watch_n", "hp_ctx_size"))
        check_abi(lib, self.path)
        sizes = (f_nx(), f_nu(), f_np())
        if sizes != (nx, nu, np_):
            raise KernelLoadError(
                f"cached kernel {self.path} has sizes (nx, nu, np) = {sizes}, "
                f"expected {(nx, nu, np_)}; delete the file (or the cache folder) to rebuild it."
            )
        # Raw addresses (c_void_p) rather than POINTER(c_double): far cheaper per argument.
        dp = ctypes.c_void_p
        lib.hp_simulate.restype = ctypes.c_int
        lib.hp_simulate.argtypes = argtypes(SIMULATE_ARGS)
        f_nw.restype = ctypes.c_int
        f_nw.argtypes = [ctypes.c_int]
        #: Watched entries per watch code (:data:`WATCH_CODES`): rows of the summary tables.
        self.watch_n = tuple(f_nw(code) for code in sorted(WATCH_CODES.values()))
        lib.hp_eval_rhs.restype = ctypes.c_int
        lib.hp_eval_rhs.argtypes = [dp, dp, dp, dp]
        f_ctx.restype, f_ctx.argtypes = ctypes.c_long, []
        (f_step,) = kernel_symbols(lib, self.path, ("hp_step",))
        f_step.restype, f_step.argtypes = ctypes.c_int, [dp]
        #: Bytes of the loop's work memory (``hp_options_t.ctx``: kept by a caller that calls many times).
        self.ctx_size = int(f_ctx())
        self._lib = lib
        self.nx, self.nu, self.np = nx, nu, np_
        self.built = False  # set by build_kernel: compiled by this process (else loaded from disk)

    def eval_rhs(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """One RHS evaluation ``xdot = f(x, u, p)`` (for tests), shape ``(nx,)``."""
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(u if self.nu else np.zeros(1), dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        if x.shape != (self.nx,) or u.shape != (max(self.nu, 1),) or p.shape != (self.np,):
            raise SimulationError(f"eval_rhs expects x ({self.nx},), u ({self.nu},), p ({self.np},); "
                                  f"got {x.shape}, {u.shape}, {p.shape}.")
        out = np.empty(self.nx)
        status = self._lib.hp_eval_rhs(address(x), address(u), address(p), address(out))
        if status != Status.OK:
            raise SimulationError(f"eval_rhs failed: {Status(status).text} (status {status}).")
        return out

    def bind(self, method: str, p: np.ndarray, *, t0: float, t1: float, dt: float, rtol: float,
             atol: np.ndarray, first_step: float, max_step: float, max_steps: int, input_kind: int, input_n: int,
             input_data: np.ndarray, t_eval: np.ndarray | None, watch: int = 0, keep_states: bool = True,
             sample_period: float = 0.0, check: np.ndarray | None = None) -> "KernelCall":
        """The loop's arguments that do not change from one start to the next, checked and converted once.

        ``bind(...)(x0, capacity=...)`` equals :meth:`simulate` with the same arguments; a caller that
        runs one setting from many initial states (``hp.simulate`` with kept set-ups, ``hp.prepare``)
        pays the conversions once. Parameters as in :meth:`simulate`.
        """
        return KernelCall(self, method, p, t0=t0, t1=t1, dt=dt, rtol=rtol, atol=atol, first_step=first_step,
                          max_step=max_step, max_steps=max_steps, input_kind=input_kind, input_n=input_n,
                          input_data=input_data, t_eval=t_eval, watch=watch, keep_states=keep_states,
                          sample_period=sample_period, check=check)

    def simulate(self, method: str, x0: np.ndarray, p: np.ndarray, *, t0: float, t1: float,
                 dt: float, rtol: float, atol: np.ndarray, first_step: float, max_step: float,
                 max_steps: int, input_kind: int, input_n: int, input_data: np.ndarray,
                 t_eval: np.ndarray | None, capacity: int = 0, t_stop: np.ndarray | None = None,
                 irq_fd: int = -1, wall_budget: float = float("inf"), watch: int = 0, keep_states: bool = True,
                 sample_period: float = 0.0):
        """Run the compiled loop for a batch of designs.

        Parameters
        ----------
        method : str
            A key of :data:`METHOD_CODES`.
        x0 : (B, nx) array
        p : (B, np) array
        atol : (nx,) array, or (B, nx) for per-design absolute tolerances
        t_eval : (N,) increasing array [s], or None
            Output times. None (adaptive methods only): every accepted step, at most
            ``capacity`` points per design (``Status.RECORD_FULL`` beyond, with the count needed in stats).
        t_stop : (B,) float array, optional
            Filled with the time each design reached (``t1`` unless it failed).
        irq_fd : int
            Read end of a non-blocking pipe that Python's signal handler writes to
            (``signal.set_wakeup_fd``), or -1; the loop stops (``Status.INTERRUPTED``) when it becomes readable.
        wall_budget : float [s]
            Wall-clock budget of the call (``Status.INTERRUPTED`` beyond it).
        watch : int
            A code of :data:`hydropin.engines.abi.WATCH_CODES`: reduce no / the check-level / all watched
            quantities over the output samples (:mod:`hydropin.results.summary`).
        keep_states : bool
            False (with ``t_eval`` and ``watch``): the samples of all designs go through one buffer and
            ``X`` is that (1, N, nx) buffer (the last design's samples); memory does not grow with B.
        sample_period : float [s]
            > 0: a sampled controller's period (needs ``t_eval`` and a kernel built with its update).

        Returns
        -------
        t : (B, N) array or None
            Recorded step times (only when ``t_eval`` is None).
        X : (B, N, nx) array
            States (NaN where not reached after a failure).
        stats : (B, 7) int array
            Columns :data:`hydropin.engines.abi.STATS_COLUMNS`: RHS evaluations, accepted steps, rejected steps,
            status code, number of outputs, Jacobian evaluations, cylinder that left its stroke (else -1).
        summary : (B, W, len(WATCH_STATS)) array or None
            The reductions (``watch`` > 0 and the kernel has them).
        """
        call = self.bind(method, p, t0=t0, t1=t1, dt=dt, rtol=rtol, atol=atol, first_step=first_step,
                         max_step=max_step, max_steps=max_steps, input_kind=input_kind, input_n=input_n,
                         input_data=input_data, t_eval=t_eval, watch=watch, keep_states=keep_states,
                         sample_period=sample_period)
        return call(x0, capacity=capacity, t_stop=t_stop, irq_fd=irq_fd, wall_budget=wall_budget)


_LONG = np.int64 if ctypes.sizeof(ctypes.c_long) == 8 else np.int32   # the driver's statistics entries


class KernelCall:
    """One setting of a :class:`CompiledKernel`'s loop, bound to its design parameters: called with the
    initial states. Made by :meth:`CompiledKernel.bind`; the setting is one ``hp_options_t``
    (:class:`hydropin.engines.abi.Options`), filled once and never written again (a call may run in
    several threads at once), and it keeps the arrays the struct points to alive."""

    def __init__(self, kernel: CompiledKernel, method: str, p: np.ndarray, *, t0: float, t1: float, dt: float,
                 rtol: float, atol: np.ndarray, first_step: float, max_step: float, max_steps: int,
                 input_kind: int, input_n: int, input_data: np.ndarray, t_eval: np.ndarray | None,
                 watch: int = 0, keep_states: bool = True, sample_period: float = 0.0,
                 check: np.ndarray | None = None):
        self.kernel = kernel
        nx = kernel.nx
        self.p = np.ascontiguousarray(np.atleast_2d(p), dtype=float)
        B = self.B = self.p.shape[0]
        if self.p.shape != (B, kernel.np):
            raise SimulationError(f"kernel expects p ({B}, {kernel.np}); got {self.p.shape}.")
        self.record = t_eval is None
        self.t_eval = np.zeros(1) if self.record else np.ascontiguousarray(t_eval, dtype=float)
        atol = np.asarray(atol, dtype=float)
        self.per_design = atol.ndim == 2
        self.atol = np.ascontiguousarray(atol if self.per_design else np.broadcast_to(atol, (nx,)), dtype=float)
        if self.per_design and atol.shape != (B, nx):
            raise SimulationError(f"per-design `atol` must have shape ({B}, {nx}), got {atol.shape}.")
        self.data = np.ascontiguousarray(input_data if np.size(input_data) else np.zeros(1), dtype=float)
        watching = watch in _WATCHING
        self.share = not keep_states and not self.record and watching
        self.nw = kernel.watch_n[watch] if watching else 0
        self.watch = int(watch if self.nw else WATCH_CODES[None])
        self.options = Options(
            method=METHOD_CODES[method], nbatch=B, p=address(self.p), t0=float(t0), t1=float(t1), dt=float(dt),
            rtol=float(rtol), atol=address(self.atol), atol_stride=nx if self.per_design else 0,
            first_step=float(first_step), max_step=float(max_step), max_steps=int(max_steps),
            in_kind=int(input_kind), in_n=int(input_n), in_data=address(self.data), t_eval=address(self.t_eval),
            watch=self.watch, share_out=int(self.share), sample_period=float(sample_period))
        # the validity thresholds: the loop says which causes each summary shows (stats column "causes")
        self.check = None if check is None or not self.nw else np.ascontiguousarray(check, dtype=float)
        if self.check is not None:
            self.options.check = address(self.check)
        self._options = ctypes.addressof(self.options)
        self._n_eval = None if self.record else self.t_eval.size

    def __call__(self, x0: np.ndarray, *, capacity: int = 0, t_stop: np.ndarray | None = None, irq_fd: int = -1,
                 wall_budget: float = float("inf"), progress: np.ndarray | None = None):
        """Run from ``x0`` (B, nx); returns ``(t, X, stats, summary)`` as :meth:`CompiledKernel.simulate`.

        ``progress``, a (1,) float array, is written by the loop while it runs (the time reached [s]).
        """
        kernel, B, nx = self.kernel, self.B, self.kernel.nx
        if not (type(x0) is np.ndarray and x0.dtype == np.float64 and x0.flags.c_contiguous):
            x0 = np.ascontiguousarray(np.atleast_2d(x0), dtype=float)
        if x0.shape != (B, nx):
            raise SimulationError(f"kernel expects x0 ({B}, {nx}) and p ({B}, {kernel.np}); "
                                  f"got {x0.shape} and {self.p.shape}.")
        if self.record:
            n = int(capacity)
            t_rec = np.empty((B, n))
            n_eval, rec = -n, address(t_rec)
        else:
            n = n_eval = self._n_eval
            t_rec, rec = None, _ONE_ADDRESS
        out = np.empty((1 if self.share else B, n, nx))
        stats = np.zeros((B, _NSTATS), dtype=_LONG)
        if t_stop is None or t_stop.shape != (B,) or t_stop.dtype != np.float64 or not t_stop.flags.c_contiguous:
            t_stop = np.empty(B)
        nw = self.nw
        if nw:
            summary = np.empty((B, nw, len(WATCH_STATS)))
            into = address(summary)
        else:
            summary, into = None, _ONE_ADDRESS
        options = self._options
        if progress is not None:   # this call's own copy of the options (a bound setting may run in many threads)
            mine = Options.from_buffer_copy(self.options)
            mine.progress = address(progress)
            options = ctypes.addressof(mine)
        kernel._lib.hp_simulate(options, address(x0), n_eval, address(out), rec, address(stats),
                                address(t_stop), into, int(irq_fd), float(wall_budget))
        return t_rec, out, stats, summary


#: A one-entry buffer the driver is handed where it writes nothing (the recorded times of a run with
#: output times, the summary of a run without reductions): never written, so one array serves every call.
_ONE = np.zeros(1)
_ONE_ADDRESS = address(_ONE)
_NSTATS = len(STATS_COLUMNS)
_WATCHING = frozenset(code for level, code in WATCH_CODES.items() if level is not None)


#: Packages whose code ends up in (or decides) a generated binary: every file under them is hashed, so any
#: edit gives new cache keys. ``physics`` is the single source of the equations; ``engines`` holds the
#: generator, the watch layout and the C loop.
GENERATOR_PACKAGES = ("physics", "engines")


def generator_files() -> list[Path]:
    """Every source file whose content is hashed into the kernel cache key (sorted, package-relative)."""
    here = Path(__file__).resolve().parents[2]
    found = []
    for pkg in GENERATOR_PACKAGES:
        found += [p for p in (here / pkg).rglob("*") if p.suffix in (".py", ".c", ".h") and p.is_file()]
    return sorted(found, key=lambda p: p.relative_to(here).as_posix())


def _generator_digest() -> str:
    """Hash of the code that writes the kernels, so an edited generator never reuses stale binaries."""
    here = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    files = generator_files()
    if not files:  # e.g. a zipped install: fall back to the package version
        h.update(b"no-sources")
    for path in files:
        h.update(path.relative_to(here).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()


_GENERATOR_DIGEST = _generator_digest()
_PLATFORM = f"{sys.platform}-{platform.machine()}-{struct.calcsize('P') * 8}bit"


_CASADI_VERSION = Cache("engines.compiled.casadi_version", maxsize=1)


def _casadi_version() -> str:
    def read() -> str:
        import importlib.metadata as md

        try:
            return md.version("casadi")
        except md.PackageNotFoundError:
            return "none"

    return _CASADI_VERSION.get("casadi", read)


def kernel_key(*parts: str) -> str:
    """Cache key: SHA-256 over the caller's parts, the generator code, casadi's version, the flags and
    the platform (a cache folder shared between machines never hands out a foreign binary)."""
    h = hashlib.sha256()
    for part in (*parts, DRIVER_VERSION, _GENERATOR_DIGEST, _casadi_version(), " ".join(COMPILE_FLAGS),
                 " ".join(HOT_FLAGS), " ".join(LANE_FLAGS), " ".join(COLD_FLAGS), " ".join(LARGE_RHS_FLAGS),
                 str(LARGE_RHS), _PLATFORM):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:24]


def generate_c(folder: Path, name: str, fns, extra: str = "") -> None:
    """Write casadi Functions ``fns`` as ``folder/name`` (C, no header), then ``extra`` (the kernels' and the
    FMUs' generated sources)."""
    import casadi as ca

    cg = ca.CodeGenerator(name, {"with_header": False})
    for fn in fns:
        cg.add(fn)
    write_math_header(folder)
    # hp_math.h first: the generated sin and cos are its own (the bits the vector lanes give too)
    (folder / name).write_text(f'#include "{MATH_HEADER}"\n' + cg.dump() + extra, encoding="utf-8")


def _compiler(compiler: str | None) -> str:
    cc = compiler or find_compiler()
    if cc is None:
        raise SimulationError("no C compiler found (tried $CC, gcc, cc, clang); install gcc or set $CC.")
    return cc


def _compile(so: Path, f, driver_files: dict[str, str], compiler: str | None) -> None:
    """Generate ``f`` (a casadi Function or a list of them) as C next to the driver files
    (name -> text, the main one ``hp_driver.c``), compile to a shared library and move it to ``so``."""
    cc = _compiler(compiler)
    with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
        tmp = Path(tmp)
        generate_c(tmp, "hp_rhs_gen.c", f if isinstance(f, (list, tuple)) else [f])
        for name, text in driver_files.items():
            (tmp / name).write_text(text)
        out = tmp / "lib.so"
        cmd = [cc, *usable_flags(cc, COMPILE_FLAGS), "hp_driver.c", "-o", str(out), "-lm"]
        res = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        if res.returncode != 0:
            raise SimulationError(f"compiling the kernel failed ({' '.join(cmd)}):\n{res.stderr[-4000:]}")
        seal_file(out)
        os.replace(out, so)  # atomic: concurrent builders never see a half-written file


def build_kernel(key: str, make_function, *, nx: int, nu: int, np_: int, nq: int,
                 compiler: str | None = None, with_jacobian: bool = False,
                 make_stroke=None, make_watch=None, make_update=None, make_jacobian=None,
                 lanes: bool = False, label: str = "") -> CompiledKernel:
    """Return the compiled kernel for ``key``, building it on a cache miss.

    Parameters
    ----------
    key : str
        Cache key (see :func:`kernel_key`).
    make_function : callable
        ``make_function() -> casadi.Function`` named ``hp_rhs`` with inputs ``(x, u, p)`` and one
        dense output ``xdot``; only called on a cache miss.
    nx, nu, np_, nq : int
        Dimensions (checked against the library).
    compiler : str, optional
        C compiler; default :func:`find_compiler`.
    with_jacobian : bool
        Also compile the exact Jacobian and the ROS23 method.
    make_stroke : callable, optional
        ``make_stroke() -> casadi.Function (x, u, p) -> r (m,)``, the piston positions relative to
        half the stroke (``|r_i| > 1``: piston ``i`` is past an end cap). When given, the loop checks
        every accepted step and stops with ``Status.STROKE`` (time and cylinder reported).
    make_watch : callable, optional
        ``make_watch() -> (check, full)``, casadi Functions ``(x, u, p) -> w`` of the watched
        quantities (:mod:`hydropin.results.summary`); compiled in as ``hp_check`` / ``hp_watch``.
    make_update : callable, optional
        ``make_update() -> casadi.Function (x, u, p) -> x_new``: a sampled controller's jump at its sample
        instants, compiled in as ``hp_update``.
    make_jacobian : callable, optional
        ``make_jacobian() -> (casadi.Function, int or None)``: the Jacobian function and its first acceleration
        row (:func:`hydropin.engines.compiled.toolchain.jacobian_units`). Default: casadi's derivatives of
        ``make_function()``.
    lanes : bool
        Also compile the RHS and the stroke check on vector lanes (:mod:`.lanes`): the loop then steps
        :func:`~hydropin.engines.compiled.lanes.lane_width` environments per vector of a held RK4 period at
        once. Left out (a kernel that steps one environment at a time) when an operator has no lane rule.
    label : str
        What the kernel is for (robot, representation), named in the note printed before compiling.

    Raises
    ------
    SimulationError
        If no compiler is found or compilation fails (message contains the compiler output).
    """
    hit = LIBRARIES.peek(key)
    if hit is not None:
        return hit
    so = cache_dir() / f"hp_{key}.so"

    def build():
        import casadi as ca

        announce(f"compiling the C kernel{' for ' + label if label else ''} (once per robot topology, then "
                 f"cached in {so.parent}) ...")
        cc = _compiler(compiler)
        # The names the loop calls in other translation units (known before their expressions are built).
        elsewhere = ((["hp_check", "hp_watch"] if make_watch is not None else [])
                     + (["hp_update"] if make_update is not None else []) + (["hp_jac"] if with_jacobian else []))
        with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
            tmp = Path(tmp)
            out = tmp / "lib.so"
            with compile_units(tmp, cc, out) as submit:
                # Each unit is submitted as soon as its expressions exist, the longest compiles first (a unit queued
                # behind shorter ones would wait for a free core): a large RHS (a unit of its own, LARGE_RHS_FLAGS,
                # whose declarations the loop's unit reads), the Jacobian, the loop, the watch functions. The RHS
                # goes first: its expressions take a fraction of the Jacobian's to build, and the Jacobian's are
                # built while it compiles on one core.
                f = make_function()
                hot = [f]          # in the loop's translation unit (or the large RHS's): gcc may inline them
                if make_stroke is not None:
                    g = make_stroke()
                    if g.name() != "hp_stroke":
                        g = ca.Function("hp_stroke", g.sx_in(), g.call(g.sx_in()))
                    hot.append(g)
                m_stroke = hot[-1].size1_out(0) if make_stroke is not None else 0
                if f.n_instructions() > LARGE_RHS:
                    generate_c(tmp, "hp_rhs_large.c", hot)
                    submit(Unit("hp_rhs_large.c", LARGE_RHS_FLAGS))
                    (tmp / "hp_rhs_gen.c").write_text(declarations([fn.name() for fn in hot] + elsewhere))
                else:
                    generate_c(tmp, "hp_rhs_gen.c", hot, prototypes(elsewhere) if elsewhere else "")
                if with_jacobian:
                    jac, rows = make_jacobian() if make_jacobian is not None else (rhs_jacobian(ca, f), None)
                    for unit in jacobian_units(ca, jac, tmp, accelerations=rows):
                        submit(unit)
                cold = []          # called once per output sample or sample instant: a unit of their own
                n_check = n_watch = 0
                check_uses_u = True
                if make_watch is not None:
                    check, watch = (ca.Function(fname, fn.sx_in(), fn.call(fn.sx_in()))
                                    for fname, fn in zip(("hp_check", "hp_watch"), make_watch()))
                    cold += [check, watch]
                    n_check, n_watch = check.size1_out(0), watch.size1_out(0)
                    check_uses_u = check.sparsity_jac(1, 0).nnz() > 0   # does the check read u (input 1)?
                if make_update is not None:
                    up = make_update()
                    cold.append(ca.Function("hp_update", up.sx_in(), up.call(up.sx_in())))
                # the Jacobian brings work arrays of its own (toolchain.jacobian_units): the loop's fit the others
                size = {k: max(getattr(fn, k)() for fn in hot + cold) for k in ("sz_arg", "sz_res", "sz_iw", "sz_w")}
                lane_text, width, groups, isa_flags = None, 0, 1, ()
                if lanes:   # the instruction set (the compiler asked once whether it takes its flags), width, groups
                    isa, isa_flags = lane_target(cc, lane_isa())
                    width = lane_width(isa)
                    groups = lane_groups(f, width)
                    lane_text = _lane_file(ca, hot, groups)
                if lane_text is None:   # no lanes (none asked, or an operator without a lane rule)
                    width, groups = 0, 1
                files = render_driver(nx=nx, nu=nu, np_=np_, nq=nq, with_jacobian=with_jacobian, m_stroke=m_stroke,
                                      n_check=n_check, n_watch=n_watch, check_uses_u=check_uses_u,
                                      with_update=make_update is not None, lanes=width, lane_groups=groups, pool=True,
                                      **size)
                if lane_text:
                    files["hp_lanes_gen.c"] = lane_text
                for name, text in files.items():
                    (tmp / name).write_text(text)
                submit(Unit("hp_driver.c", (*LANE_FLAGS, *isa_flags) if lane_text else HOT_FLAGS))
                if cold:
                    generate_c(tmp, "hp_aux_gen.c", cold)
                    submit(Unit("hp_aux_gen.c", HOT_FLAGS))
            seal_file(out)
            os.replace(out, so)  # atomic: concurrent builders never see a half-written file

    kernel, built = load_kernel(so, build, lambda: CompiledKernel(so, nx, nu, np_))
    kernel.built = built
    return LIBRARIES.get(key, lambda: kernel)


def _lane_file(ca, hot, groups: int) -> str | None:
    """``hp_lanes_gen.c``: the RHS (and the stroke check) of ``hot`` on vector lanes, ``groups`` vectors at once, or
    None (an operator without a lane rule)."""
    parts = [lane_helpers()]
    for fn in hot:
        text = lane_source(ca, fn, f"{fn.name()}_lanes", groups)
        if text is None:
            return None
        parts.append(text)
    return "\n".join(parts)


class EvalKernel:
    """A loaded many-sample evaluator ``out[k] = f(X[k], U[k], P[k])`` (derived quantities)."""

    def __init__(self, path: Path, nx: int, nu: int, np_: int, nout: int):
        self.path = Path(path)
        lib = load_library(self.path)
        fns = kernel_symbols(lib, self.path, ("hp_nx", "hp_nu", "hp_np", "hp_nout", "hp_eval_many"))
        check_abi(lib, self.path, layout=False)
        sizes = tuple(f() for f in fns[:4])
        if sizes != (nx, nu, np_, nout):
            raise KernelLoadError(f"cached evaluator {self.path} has sizes (nx, nu, np, nout) = {sizes}, expected "
                                  f"{(nx, nu, np_, nout)}; delete it to rebuild.")
        lib.hp_eval_many.restype = ctypes.c_int
        lib.hp_eval_many.argtypes = argtypes(EVAL_ARGS)
        self._lib = lib
        self.nx, self.nu, self.np, self.nout = nx, nu, np_, nout

    def __call__(self, X: np.ndarray, U: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Evaluate at N samples: X (N, nx), U (N, nu), P (np,) shared or (N, np); returns (N, nout)."""
        X = np.ascontiguousarray(X, dtype=float)
        U = np.ascontiguousarray(U, dtype=float)
        P = np.ascontiguousarray(P, dtype=float)
        n = X.shape[0]
        if X.shape != (n, self.nx) or U.shape != (n, self.nu) or P.shape not in ((self.np,), (n, self.np)):
            raise SimulationError(f"evaluator expects X (N, {self.nx}), U (N, {self.nu}), P ({self.np},); "
                                  f"got {X.shape}, {U.shape}, {P.shape}.")
        out = np.empty((n, self.nout))
        status = self._lib.hp_eval_many(n, address(X), address(U), address(P), self.np if P.ndim == 2 else 0,
                                        address(out))
        if status != Status.OK:
            raise SimulationError(f"evaluating the derived quantities of {n} samples failed: {Status(status).text} "
                                  f"(status {status}); evaluate fewer samples at a time.")
        return out


def build_eval_kernel(key: str, make_function, *, nx: int, nu: int, np_: int, nout: int,
                      compiler: str | None = None, label: str = "",
                      what: str = "derived-quantity evaluator") -> EvalKernel:
    """Like :func:`build_kernel` for a many-sample evaluator of ``make_function()`` (one dense output)."""
    hit = LIBRARIES.peek(key)
    if hit is not None:
        return hit
    so = cache_dir() / f"hp_eval_{key}.so"

    def build():
        announce(f"compiling the {what}{' for ' + label if label else ''} (once per robot topology) ...")
        f = make_function()
        _compile(so, f, render_eval(nx=nx, nu=nu, np_=np_, nout=nout, fname=f.name(), sz_arg=f.sz_arg(),
                                    sz_res=f.sz_res(), sz_iw=f.sz_iw(), sz_w=f.sz_w()), compiler)

    kernel, _ = load_kernel(so, build, lambda: EvalKernel(so, nx, nu, np_, nout))
    return LIBRARIES.get(key, lambda: kernel)
