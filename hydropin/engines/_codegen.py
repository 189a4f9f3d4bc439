"""Generate C for a casadi RHS + the time-loop driver, compile with gcc, cache, load via ctypes.

Step of the data flow: *engines / compiled*. One shared library per robot topology and options
(the cache key is chosen by the caller: a hash of the Pinocchio model, the cylinder topology, the
representation and the options). Design parameters are runtime inputs of the library, so one
binary serves a whole sweep. Cache folder: ``$HYDROPIN_CACHE_DIR``, else
``platformdirs.user_cache_dir("hydropin")``, else ``~/.cache/hydropin``.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import hmac
import os
import platform
import shutil
import stat
import struct
import subprocess
import sys
import tempfile
import threading
import warnings
from pathlib import Path

import numpy as np

from hydropin.engines._codegen_driver import DRIVER_VERSION, render_driver, render_eval
from hydropin.errors import OutputError, SimulationError
from hydropin.progress import announce

__all__ = ["CompiledKernel", "KernelLoadError", "cache_dir", "signing_key", "find_compiler", "build_kernel",
           "METHOD_CODES"]

METHOD_CODES = {"RK4": 0, "ABM4": 1, "RK45": 2, "RK23": 3, "ROS23": 4}
STATUS_TEXT = {
    0: "ok",
    -1: "the maximum number of steps was reached",
    -2: "the step size fell below the minimum (10 ulp of t)",
    -3: "the state became non-finite",
    -4: "the output buffer was too small",
    -5: "this kernel was built without the Jacobian (ROS23)",
    -6: "a piston left its stroke",
    -9: "out of memory",
}
COMPILE_FLAGS = ("-O2", "-fPIC", "-shared", "-fno-math-errno")

_lock = threading.Lock()
_loaded: dict[str, "CompiledKernel"] = {}


def _configured_cache_base() -> tuple[Path, str]:
    env = os.environ.get("HYDROPIN_CACHE_DIR")
    if env:
        return Path(env), "$HYDROPIN_CACHE_DIR"
    try:
        import platformdirs

        return Path(platformdirs.user_cache_dir("hydropin")), "the user cache folder"
    except ImportError:  # platformdirs is optional
        return Path.home() / ".cache" / "hydropin", "the user cache folder"


def _uid() -> int | None:
    """The user id whose folders and files are trusted (None where the OS has no uids)."""
    return os.getuid() if hasattr(os, "getuid") else None


class _Untrusted(Exception):
    """A cache folder or key that must not be used (the message says why)."""


def _check_trusted(path: Path, *, own: bool, strict: bool = False) -> None:
    """Raise :class:`_Untrusted` unless ``path`` is a folder others cannot plant files in.

    ``own=True`` (a folder hydropin names itself: ``compiled``, the default cache and config
    folders): it must belong to this user; if others may write to it, their write permission is
    removed (``chmod go-w``) with a warning -- whatever was planted meanwhile is caught by the
    signature check of every library. ``own=False`` (a folder the user configured, e.g.
    ``$HYDROPIN_CACHE_DIR``): never changed; it must belong to this user or to root, and not be
    writable by others unless it has the sticky bit (like /tmp: others cannot rename what we put in it).
    ``strict=True`` (the shared temp folder's ``hydropin-cache-<uid>``): this user's, not writable by
    others, no exceptions -- the caller replaces it otherwise.
    """
    uid = _uid()
    if uid is None:
        return
    st = os.stat(path)
    mode = stat.S_IMODE(st.st_mode)
    if not stat.S_ISDIR(st.st_mode):
        raise _Untrusted(f"{path} is not a folder")
    if st.st_uid != uid and (own or strict or st.st_uid != 0):
        raise _Untrusted(f"{path} is owned by uid {st.st_uid}, not by this user (uid {uid})")
    if not mode & 0o022:
        return
    if strict:
        raise _Untrusted(f"{path} is writable by other users (mode {mode:04o})")
    if not own:
        if mode & stat.S_ISVTX:
            return
        raise _Untrusted(f"{path} is writable by other users (mode {mode:04o}); `chmod go-w` it to use it")
    try:
        os.chmod(path, mode & ~0o022)
    except OSError as exc:
        raise _Untrusted(f"{path} is writable by other users (mode {mode:04o}) and cannot be tightened "
                         f"({exc.strerror or exc})") from None
    warnings.warn(f"hydropin: kernel cache folder {path} was writable by other users (mode {mode:04o}); "
                  "removed their write permission.", RuntimeWarning, stacklevel=4)


def _make_private_dirs(path: Path) -> None:
    """Create ``path`` and its missing parents with mode 0700 (every component created here)."""
    missing = []
    p = path
    while not p.exists():
        missing.append(p)
        if p.parent == p:
            break
        p = p.parent
    for p in reversed(missing):
        try:
            os.mkdir(p, 0o700)
        except FileExistsError:  # a concurrent process created it: checked below like any folder
            pass


def _usable_dir(path: Path, base: Path | None = None, *, own_base: bool = False, strict_base: bool = False) -> None:
    """Create ``path`` (0700 components), check it (hydropin's own) and ``base`` are trusted and writable.

    Raises
    ------
    OSError
        The folder cannot be created or written.
    _Untrusted
        It belongs to another user, or others may write to it.
    """
    _make_private_dirs(path)
    if base is not None:
        _check_trusted(Path(os.path.realpath(base)), own=own_base, strict=strict_base)
    _check_trusted(Path(os.path.realpath(path)), own=True)
    fd, probe = tempfile.mkstemp(prefix=".probe-", dir=path)
    os.close(fd)
    os.unlink(probe)


_checked_dirs: dict[Path, Path] = {}
_warned_dirs: set[Path] = set()


def _temp_cache_dir() -> Path:
    """``$TMPDIR/hydropin-cache-<uid>/compiled``; when that name is taken by another user (or cannot
    be made private), a fresh private ``mkdtemp`` folder instead, with a warning."""
    uid = _uid() if _uid() is not None else os.environ.get("USERNAME", "user")
    root = Path(tempfile.gettempdir()) / f"hydropin-cache-{uid}"
    try:
        _usable_dir(root / "compiled", root, strict_base=True)
        return root / "compiled"
    except _Untrusted as exc:
        why = str(exc)
    except OSError as exc:
        why = f"{root}: {exc.strerror or exc}"
    try:
        fresh = Path(tempfile.mkdtemp(prefix=f"hydropin-cache-{uid}-"))  # 0700, unpredictable name
        _usable_dir(fresh / "compiled", fresh, strict_base=True)
    except (OSError, _Untrusted) as exc:
        raise OutputError(f"no private folder for compiled kernels: {why}; and {exc}. "
                          "Set $HYDROPIN_CACHE_DIR to a folder of yours.") from None
    warnings.warn(f"hydropin: refusing the temp kernel cache ({why}); using {fresh} for this process.",
                  RuntimeWarning, stacklevel=3)
    return fresh / "compiled"


def cache_dir() -> Path:
    """Folder of cached compiled kernels (created on demand, mode 0700).

    ``$HYDROPIN_CACHE_DIR/compiled``, else the user cache folder. It is used only when it belongs
    to this user and others cannot write to it. When it cannot be written (read-only home, a file
    in the way, no permission) or belongs to another user, the kernels go to a private per-user
    folder under the system temp directory instead, with a one-time warning naming both.
    """
    base, what = _configured_cache_base()
    path = base / "compiled"
    hit = _checked_dirs.get(path)
    if hit is not None:
        return hit
    try:
        _usable_dir(path, base, own_base=what != "$HYDROPIN_CACHE_DIR")
        _checked_dirs[path] = path
        return path
    except _Untrusted as exc:
        reason, detail = "is not private", str(exc)
    except OSError as exc:
        reason, detail = "is not writable", str(exc.strerror or exc)
    fallback = _temp_cache_dir()
    if path not in _warned_dirs:
        warnings.warn(f"hydropin: kernel cache {path} ({what}) {reason}; using {fallback} instead ({detail}; "
                      "set $HYDROPIN_CACHE_DIR to a writable folder of yours to keep kernels across reboots).",
                      RuntimeWarning, stacklevel=2)
        _warned_dirs.add(path)
    _checked_dirs[path] = fallback
    return fallback


# --------------------------------------------------------------------------- the user's signing key
#: Every library this user builds is signed with an HMAC under a per-user secret key (32 random
#: bytes, a 0600 file in the user's config folder, else in the cache folder in use). A library
#: is dlopen-ed only when its signature verifies: the cache folder may be shared or tampered with,
#: a file this user did not build is never loaded (it is rebuilt instead).
KEY_FILE = "kernel-signing.key"
_key_cache: dict[str, bytes] = {}


def _config_dir() -> Path:
    env = os.environ.get("HYDROPIN_CONFIG_DIR")
    if env:
        return Path(env)
    try:
        import platformdirs

        return Path(platformdirs.user_config_dir("hydropin"))
    except ImportError:
        return Path.home() / ".config" / "hydropin"


def _read_key(path: Path) -> bytes | None:
    """The key in ``path`` if it is a private regular file of this user, else None (absent) or raise."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        return None
    try:
        st = os.fstat(fd)
        uid = _uid()
        if not stat.S_ISREG(st.st_mode) or (uid is not None and (st.st_uid != uid or st.st_mode & 0o077)):
            raise _Untrusted(f"signing key {path} is not a private file of this user "
                             f"(owner uid {st.st_uid}, mode {stat.S_IMODE(st.st_mode):04o})")
        data = os.read(fd, 4096)
    finally:
        os.close(fd)
    if len(data) != 32:
        raise _Untrusted(f"signing key {path} is damaged ({len(data)} bytes, expected 32)")
    return data


def _key_in(folder: Path, own: bool) -> bytes:
    """Read or create (atomically, 0600) the signing key in ``folder``."""
    _make_private_dirs(folder)
    _check_trusted(Path(os.path.realpath(folder)), own=own)
    path = folder / KEY_FILE
    key = _read_key(path)
    if key is not None:
        return key
    fd, tmp = tempfile.mkstemp(prefix=".key-", dir=folder)  # mode 0600
    try:
        os.write(fd, os.urandom(32))
        os.close(fd)
        try:
            os.link(tmp, path)  # never replaces a key another process created meanwhile
        except FileExistsError:
            pass
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    key = _read_key(path)
    if key is None:
        raise _Untrusted(f"signing key {path} vanished while it was created")
    return key


def signing_key() -> bytes:
    """This user's kernel-signing key (see :data:`KEY_FILE`), created on first use: in the user's
    config folder (``$HYDROPIN_CONFIG_DIR``, else the platform's), else in the kernel cache folder."""
    tried = []
    for folder, own in ((_config_dir(), "HYDROPIN_CONFIG_DIR" not in os.environ), (None, True)):
        folder = cache_dir() if folder is None else folder
        hit = _key_cache.get(str(folder))
        if hit is not None:
            return hit
        try:
            key = _key_in(folder, own)
        except (OSError, _Untrusted) as exc:
            tried.append(f"{folder}: {exc}")
            continue
        _key_cache[str(folder)] = key
        return key
    raise OutputError("cannot keep a private key to sign compiled kernels (" + "; ".join(tried) + "); "
                      "set $HYDROPIN_CONFIG_DIR (or $HYDROPIN_CACHE_DIR) to a private folder of yours.")


def find_compiler() -> str | None:
    """Path of a C compiler (``$CC``, gcc, cc, clang) or None (memoised per ``$CC`` and ``$PATH``)."""
    return _find_compiler(os.environ.get("CC"), os.environ.get("PATH"))


@functools.lru_cache(maxsize=8)
def _find_compiler(cc_env: str | None, path_env: str | None) -> str | None:
    for name in (cc_env, "gcc", "cc", "clang"):
        if name:
            path = shutil.which(name, path=path_env)
            if path:
                return path
    return None


#: Trailer appended to every cached library: magic + HMAC-SHA256 of the bytes before it under
#: this user's :func:`signing_key`. dlopen ignores trailing bytes; the loader checks the MAC, so a
#: truncated or overwritten file is rebuilt instead of crashing the process, and a file someone
#: else put in the cache (even with a correct plain checksum) is never loaded.
_TRAILER_MAGIC = b"HYDROPIN-HMAC-SHA256:"
_TRAILER_SIZE = len(_TRAILER_MAGIC) + 32
_OLD_TRAILER_MAGIC = b"HYDROPIN-SHA256:"  # unkeyed: proves nothing about who built the file


def _mac(body: bytes) -> bytes:
    return hmac.new(signing_key(), body, hashlib.sha256).digest()


def _seal(path: Path) -> None:
    """Append the signed trailer to a freshly linked library (before it is renamed into place)."""
    data = path.read_bytes()
    with open(path, "ab") as fh:
        fh.write(_TRAILER_MAGIC + _mac(data))
    os.chmod(path, 0o700)  # whatever the umask: never writable by others


def _verdict(data: bytes) -> str | None:
    """None if ``data`` carries this user's valid signature, else why not."""
    if len(data) > _TRAILER_SIZE and data[-_TRAILER_SIZE:].startswith(_TRAILER_MAGIC):
        if hmac.compare_digest(_mac(data[:-_TRAILER_SIZE]), data[-_TRAILER_SIZE + len(_TRAILER_MAGIC):]):
            return None
        return "not signed by this user (signature mismatch: damaged, or built by someone else)"
    if _OLD_TRAILER_MAGIC in data[-64:]:
        return "not signed by this user (an unkeyed checksum only: an older hydropin or someone else built it)"
    return "truncated or corrupt (no signature)"


def _open_private(path: Path) -> tuple[int, os.stat_result]:
    """An fd on ``path`` (no symlink followed) and its stat; raise _Untrusted for a file that is not a
    regular file of this user or that others may write to."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
    st = os.fstat(fd)
    uid = _uid()
    why = None
    if not stat.S_ISREG(st.st_mode):
        why = "not a regular file"
    elif uid is not None and st.st_uid != uid:
        why = f"owned by uid {st.st_uid}, not by this user (uid {uid})"
    elif st.st_mode & 0o022:
        why = f"writable by other users (mode {stat.S_IMODE(st.st_mode):04o})"
    if why:
        os.close(fd)
        raise _Untrusted(why)
    return fd, st


def _problem(path: Path) -> str | None:
    """None if ``path`` is a library this user built and signed, else why it must not be loaded."""
    try:
        fd, _ = _open_private(path)
    except FileNotFoundError:
        return "missing"
    except _Untrusted as exc:
        return str(exc)
    except OSError as exc:
        return f"unreadable ({exc.strerror or exc})"
    try:
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read()
    finally:
        os.close(fd)
    return _verdict(data)


def _intact(path: Path) -> bool:
    """True if ``path`` is a regular file of this user carrying this user's valid signature."""
    return _problem(path) is None


def _discard(path: Path, why: str) -> None:
    warnings.warn(f"hydropin: cached kernel {path} is {why}; rebuilding it.", RuntimeWarning, stacklevel=3)
    try:
        path.unlink()
    except FileNotFoundError:  # another process removed or replaced it first
        pass
    except OSError as exc:
        raise OutputError(f"cannot remove the damaged cached kernel {path} ({exc}); delete it by hand "
                          "or set $HYDROPIN_CACHE_DIR to another folder.") from exc


_n_loads = 0


class KernelLoadError(SimulationError):
    """A cached library that cannot be used (unsigned, unloadable, missing symbols, other sizes)."""


def _load_library(path: Path):
    """dlopen ``path`` only after verifying, on the very bytes that get mapped, that this user built
    it: the file is opened once, its signature checked through that descriptor, and the descriptor
    (``/proc/self/fd/N`` on Linux) is what dlopen maps, so the file cannot be swapped in between."""
    fix = "delete the file (or the whole cache folder, see $HYDROPIN_CACHE_DIR) to rebuild it."
    try:
        fd, _ = _open_private(path)
    except _Untrusted as exc:
        raise KernelLoadError(f"refusing to load the compiled kernel {path}: {exc}; {fix}") from None
    except OSError as exc:
        raise KernelLoadError(f"cannot load the compiled kernel {path}: {exc.strerror or exc}; {fix}") from None
    try:
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read()
        why = _verdict(data)
        if why is not None:
            raise KernelLoadError(f"refusing to load the compiled kernel {path}: it is {why}; {fix}")
        target = str(path)
        if sys.platform.startswith("linux") and os.path.exists(f"/proc/self/fd/{fd}"):
            # glibc reuses an already loaded library whose *name* matches, and fd numbers are
            # reused: a "./" per load makes every name unique (same file, another string).
            global _n_loads
            _n_loads += 1
            target = "/proc/self/" + "./" * _n_loads + f"fd/{fd}"
        try:
            return ctypes.CDLL(target)
        except OSError as exc:
            raise KernelLoadError(f"cannot load the compiled kernel {path}: {exc}; {fix}") from None
    finally:
        os.close(fd)


def _symbols(lib, path: Path, names: tuple[str, ...]):
    """The functions ``names`` of ``lib``; a missing one is a KernelLoadError, never an AttributeError."""
    try:
        return [getattr(lib, n) for n in names]
    except AttributeError as exc:
        raise KernelLoadError(f"cached kernel {path} lacks the function {str(exc).split(':')[-1].strip()} "
                              f"(expected {', '.join(names)}); delete the file to rebuild it.") from None


@contextlib.contextmanager
def _build_lock(so: Path):
    """Inter-process lock per kernel: concurrent first uses compile once, the others wait and load."""
    try:
        import fcntl
    except ImportError:  # Windows: builds still end in an atomic rename, only the work is duplicated
        yield
        return
    lock = so.with_name(so.name + ".lock")
    try:
        fh = open(lock, "a+b")
    except OSError:
        yield
        return
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        yield
    finally:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
        finally:
            fh.close()


def _ensure_library(so: Path, build) -> bool:
    """Make sure ``so`` is a complete library signed by this user, calling ``build()`` (which writes
    it atomically) when it is missing, damaged or foreign. Returns True if this call built it."""
    if so.exists() or so.is_symlink():
        if _intact(so):
            return False
        with _build_lock(so):
            if so.exists() or so.is_symlink():
                why = _problem(so)
                if why is not None:
                    _discard(so, why)
            if not so.exists():
                build()
                return True
        return False
    with _build_lock(so):
        if not _intact(so):  # another process may have built it meanwhile
            if so.is_symlink() or so.exists():
                _discard(so, _problem(so) or "damaged")
            build()
            return True
    return False


def _load_kernel(so: Path, build, load):
    """``load()`` the library at ``so`` (built on demand); one rebuild when a cached file turns out to
    be unusable (unsigned, other sizes, missing functions). Returns (kernel, built)."""
    built = _ensure_library(so, build)
    try:
        return load(), built
    except KernelLoadError as exc:
        if built:
            raise
        with _build_lock(so):
            _discard(so, f"unusable ({' '.join(str(exc).split())[:200]})")
            build()
        return load(), True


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
        lib = _load_library(self.path)
        f_nx, f_nu, f_np, _, _ = _symbols(lib, self.path, ("hp_nx", "hp_nu", "hp_np", "hp_simulate", "hp_eval_rhs"))
        sizes = (f_nx(), f_nu(), f_np())
        if sizes != (nx, nu, np_):
            raise KernelLoadError(
                f"cached kernel {self.path} has sizes (nx, nu, np) = {sizes}, "
                f"expected {(nx, nu, np_)}; delete the file (or the cache folder) to rebuild it."
            )
        # Raw addresses (c_void_p) rather than POINTER(c_double): ~10x cheaper per argument.
        dp = ctypes.c_void_p
        lp = ctypes.c_void_p
        lib.hp_simulate.restype = ctypes.c_int
        lib.hp_simulate.argtypes = [
            ctypes.c_int, ctypes.c_long, dp, dp,
            ctypes.c_double, ctypes.c_double, ctypes.c_double, ctypes.c_double, dp, ctypes.c_long,
            ctypes.c_double, ctypes.c_double, ctypes.c_long,
            ctypes.c_int, ctypes.c_long, dp,
            ctypes.c_long, dp, dp, dp, lp, dp, ctypes.c_int, ctypes.c_double,
        ]
        lib.hp_eval_rhs.restype = ctypes.c_int
        lib.hp_eval_rhs.argtypes = [dp, dp, dp, dp]
        self._lib = lib
        self.nx, self.nu, self.np = nx, nu, np_
        self.built = False  # set by build_kernel: compiled by this process (else loaded from disk)

    @staticmethod
    def _ptr(a: np.ndarray) -> int:
        # The caller keeps `a` alive (a local) for the duration of the C call.
        return a.__array_interface__["data"][0]

    def eval_rhs(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """One RHS evaluation ``xdot = f(x, u, p)`` (for tests), shape ``(nx,)``."""
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(u if self.nu else np.zeros(1), dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        if x.shape != (self.nx,) or u.shape != (max(self.nu, 1),) or p.shape != (self.np,):
            raise SimulationError(f"eval_rhs expects x ({self.nx},), u ({self.nu},), p ({self.np},); "
                                  f"got {x.shape}, {u.shape}, {p.shape}.")
        out = np.empty(self.nx)
        self._lib.hp_eval_rhs(self._ptr(x), self._ptr(u), self._ptr(p), self._ptr(out))
        return out

    def simulate(self, method: str, x0: np.ndarray, p: np.ndarray, *, t0: float, t1: float,
                 dt: float, rtol: float, atol: np.ndarray, first_step: float, max_step: float,
                 max_steps: int, input_kind: int, input_n: int, input_data: np.ndarray,
                 t_eval: np.ndarray | None, capacity: int = 0, t_stop: np.ndarray | None = None,
                 irq_fd: int = -1, wall_budget: float = float("inf")):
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
            ``capacity`` points per design (status -4 beyond, with the count needed in stats).
        t_stop : (B,) float array, optional
            Filled with the time each design reached (``t1`` unless it failed).
        irq_fd : int
            Read end of a non-blocking pipe that Python's signal handler writes to
            (``signal.set_wakeup_fd``), or -1; the loop stops (status -7) when it becomes readable.
        wall_budget : float [s]
            Wall-clock budget of the call (status -7 beyond it).

        Returns
        -------
        t : (B, N) array or None
            Recorded step times (only when ``t_eval`` is None).
        X : (B, N, nx) array
            States (NaN where not reached after a failure).
        stats : (B, 7) int array
            RHS evaluations, accepted steps, rejected steps, status code, number of outputs,
            Jacobian evaluations, cylinder that left its stroke (status -6; else -1).
        """
        x0 = np.ascontiguousarray(np.atleast_2d(x0), dtype=float)
        p = np.ascontiguousarray(np.atleast_2d(p), dtype=float)
        B = x0.shape[0]
        if p.shape != (B, self.np) or x0.shape != (B, self.nx):
            raise SimulationError(f"kernel expects x0 ({B}, {self.nx}) and p ({B}, {self.np}); "
                                  f"got {x0.shape} and {p.shape}.")
        record = t_eval is None
        if record:
            n = int(capacity)
            t_eval = np.zeros(1)
            t_rec = np.empty((B, n))
            n_eval = -n
        else:
            t_eval = np.ascontiguousarray(t_eval, dtype=float)
            n = t_eval.size
            t_rec = np.zeros(1)
            n_eval = n
        atol = np.asarray(atol, dtype=float)
        per_design = atol.ndim == 2
        atol = np.ascontiguousarray(atol if per_design else np.broadcast_to(atol, (self.nx,)), dtype=float)
        if per_design and atol.shape != (B, self.nx):
            raise SimulationError(f"per-design `atol` must have shape ({B}, {self.nx}), got {atol.shape}.")
        data = np.ascontiguousarray(input_data if np.size(input_data) else np.zeros(1), dtype=float)
        out = np.empty((B, n, self.nx))
        cl = np.int64 if ctypes.sizeof(ctypes.c_long) == 8 else np.int32
        stats = np.zeros((B, 7), dtype=cl)
        if t_stop is None or t_stop.shape != (B,) or t_stop.dtype != np.float64 or not t_stop.flags.c_contiguous:
            t_stop = np.empty(B)
        self._lib.hp_simulate(
            METHOD_CODES[method], B, self._ptr(x0), self._ptr(p),
            float(t0), float(t1), float(dt), float(rtol), self._ptr(atol), self.nx if per_design else 0,
            float(first_step), float(max_step), int(max_steps),
            int(input_kind), int(input_n), self._ptr(data),
            n_eval, self._ptr(t_eval), self._ptr(out), self._ptr(t_rec),
            self._ptr(stats), self._ptr(t_stop), int(irq_fd), float(wall_budget),
        )
        return (t_rec if record else None), out, stats


#: Modules whose code ends up in (or decides) a generated binary: any edit gives new cache keys.
#: Paths relative to the hydropin package: the generator and the single-source physics it calls.
GENERATOR_FILES = ("engines/_casadi_model.py", "engines/_casadi_rhs.py", "engines/_casadi_derived.py",
                   "engines/_codegen_driver.py", "engines/_codegen.py", "engines/c/hp_driver.c",
                   "engines/c/hp_eval.c", "physics.py", "hydraulics.py",
                   "schema.py", "xp.py", "inputs.py", "representations/base.py", "representations/pressure.py",
                   "representations/casimir.py", "representations/reduced.py")


def _generator_digest() -> str:
    """Hash of the code that writes the kernels, so an edited generator never reuses stale binaries."""
    here = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for name in GENERATOR_FILES:
        try:
            h.update((here / name).read_bytes())
        except OSError:  # e.g. a zipped install: fall back to the version strings
            h.update(name.encode())
    return h.hexdigest()


_GENERATOR_DIGEST = _generator_digest()
_PLATFORM = f"{sys.platform}-{platform.machine()}-{struct.calcsize('P') * 8}bit"


@functools.lru_cache(maxsize=None)
def _casadi_version() -> str:
    import importlib.metadata as md

    try:
        return md.version("casadi")
    except md.PackageNotFoundError:
        return "none"


def kernel_key(*parts: str) -> str:
    """Cache key: SHA-256 over the caller's parts, the generator code, casadi's version, the flags and
    the platform (a cache folder shared between machines never hands out a foreign binary)."""
    h = hashlib.sha256()
    for part in (*parts, DRIVER_VERSION, _GENERATOR_DIGEST, _casadi_version(), " ".join(COMPILE_FLAGS),
                 _PLATFORM):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:24]


def _compile(so: Path, f, driver_files: dict[str, str], compiler: str | None) -> None:
    """Generate ``f`` (a casadi Function or a list of them) as C next to the driver files
    (name -> text, the main one ``hp_driver.c``), compile to a shared library and move it to ``so``."""
    cc = compiler or find_compiler()
    if cc is None:
        raise SimulationError("no C compiler found (tried $CC, gcc, cc, clang); install gcc or set $CC.")
    import casadi as ca

    with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
        tmp = Path(tmp)
        cg = ca.CodeGenerator("hp_rhs_gen.c", {"with_header": False})
        for fn in (f if isinstance(f, (list, tuple)) else [f]):
            cg.add(fn)
        cg.generate(str(tmp) + os.sep)
        for name, text in driver_files.items():
            (tmp / name).write_text(text)
        out = tmp / "lib.so"
        cmd = [cc, *COMPILE_FLAGS, "hp_driver.c", "-o", str(out), "-lm"]
        res = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        if res.returncode != 0:
            raise SimulationError(f"compiling the kernel failed ({' '.join(cmd)}):\n{res.stderr[-4000:]}")
        _seal(out)
        os.replace(out, so)  # atomic: concurrent builders never see a half-written file


def build_kernel(key: str, make_function, *, nx: int, nu: int, np_: int, nq: int,
                 compiler: str | None = None, with_jacobian: bool = False,
                 make_stroke=None, label: str = "") -> CompiledKernel:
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
        every accepted step and stops with status -6 (time and cylinder reported).
    label : str
        What the kernel is for (robot, representation), named in the note printed before compiling.

    Raises
    ------
    SimulationError
        If no compiler is found or compilation fails (message contains the compiler output).
    """
    with _lock:
        if key in _loaded:
            return _loaded[key]
    so = cache_dir() / f"hp_{key}.so"

    def build():
        import casadi as ca

        announce(f"compiling the C kernel{' for ' + label if label else ''} (once per robot topology, then "
                 f"cached in {so.parent}) ...")
        f = make_function()
        fns = [f]
        if with_jacobian:
            xs, us, ps = f.sx_in()
            dx = f(xs, us, ps)
            fns.append(ca.Function("hp_jac", [xs, us, ps],
                                   [ca.densify(ca.jacobian(dx, xs)), ca.densify(ca.jacobian(dx, us))]))
        with_stroke = make_stroke is not None
        if with_stroke:
            g = make_stroke()
            if g.name() != "hp_stroke":
                g = ca.Function("hp_stroke", g.sx_in(), g.call(g.sx_in()))
            fns.append(g)
        size = {k: max(getattr(fn, k)() for fn in fns) for k in ("sz_arg", "sz_res", "sz_iw", "sz_w")}
        _compile(so, fns, render_driver(nx=nx, nu=nu, np_=np_, nq=nq, with_jacobian=with_jacobian,
                                        m_stroke=fns[-1].size1_out(0) if with_stroke else 0, **size), compiler)

    kernel, built = _load_kernel(so, build, lambda: CompiledKernel(so, nx, nu, np_))
    kernel.built = built
    with _lock:
        _loaded[key] = kernel
    return kernel


class EvalKernel:
    """A loaded many-sample evaluator ``out[k] = f(X[k], U[k], P[k])`` (derived quantities)."""

    def __init__(self, path: Path, nx: int, nu: int, np_: int, nout: int):
        self.path = Path(path)
        lib = _load_library(self.path)
        fns = _symbols(lib, self.path, ("hp_nx", "hp_nu", "hp_np", "hp_nout", "hp_eval_many"))
        sizes = tuple(f() for f in fns[:4])
        if sizes != (nx, nu, np_, nout):
            raise KernelLoadError(f"cached evaluator {self.path} has sizes (nx, nu, np, nout) = {sizes}, expected "
                                  f"{(nx, nu, np_, nout)}; delete it to rebuild.")
        dp = ctypes.c_void_p
        lib.hp_eval_many.restype = ctypes.c_int
        lib.hp_eval_many.argtypes = [ctypes.c_long, dp, dp, dp, ctypes.c_long, dp]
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
        ptr = CompiledKernel._ptr
        self._lib.hp_eval_many(n, ptr(X), ptr(U), ptr(P), self.np if P.ndim == 2 else 0, ptr(out))
        return out


def build_eval_kernel(key: str, make_function, *, nx: int, nu: int, np_: int, nout: int,
                      compiler: str | None = None, label: str = "") -> EvalKernel:
    """Like :func:`build_kernel` for a many-sample evaluator of ``make_function()`` (one dense output)."""
    with _lock:
        if key in _loaded:
            return _loaded[key]
    so = cache_dir() / f"hp_eval_{key}.so"

    def build():
        announce(f"compiling the derived-quantity evaluator{' for ' + label if label else ''} (once per robot "
                 "topology) ...")
        f = make_function()
        _compile(so, f, render_eval(nx=nx, nu=nu, np_=np_, nout=nout, fname=f.name(), sz_arg=f.sz_arg(),
                                    sz_res=f.sz_res(), sz_iw=f.sz_iw(), sz_w=f.sz_w()), compiler)

    kernel, _ = _load_kernel(so, build, lambda: EvalKernel(so, nx, nu, np_, nout))
    with _lock:
        _loaded[key] = kernel
    return kernel
