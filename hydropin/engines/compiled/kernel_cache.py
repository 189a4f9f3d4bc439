"""The kernel cache: trusted folders, this user's signing key, and loading only what this user built.

Step of the data flow: *engines / compiled*. A compiled library is loaded (``dlopen``, which runs
its constructors) only when its folder is owned by this user and not writable by others, and
its HMAC-SHA256 trailer verifies under the user's own secret key (``kernel-signing.key``, 0600,
in the config folder; ``$HYDROPIN_CONFIG_DIR`` overrides it). Anything else is rebuilt, with a
one-line warning. Builds take a file lock and replace atomically, so concurrent processes never
see half a file. :mod:`hydropin.engines.compiled.codegen` generates and compiles; this module decides
what may be loaded.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import hmac
import os
import stat
import sys
import tempfile
import warnings
from pathlib import Path

from hydropin.errors import OutputError, SimulationError

#: Trailer appended to every cached library: magic + HMAC-SHA256 of the bytes before it under
#: this user's :func:`signing_key`. dlopen ignores trailing bytes; the loader checks the MAC, so a
#: truncated or overwritten file is rebuilt instead of crashing the process, and a file someone
#: else put in the cache (even with a correct plain checksum) is never loaded.
_TRAILER_MAGIC = b"HYDROPIN-HMAC-SHA256:"
_TRAILER_SIZE = len(_TRAILER_MAGIC) + 32
_OLD_TRAILER_MAGIC = b"HYDROPIN-SHA256:"  # unkeyed: proves nothing about who built the file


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


def _mac(body: bytes) -> bytes:
    return hmac.new(signing_key(), body, hashlib.sha256).digest()


def seal_file(path: Path) -> None:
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


def load_library(path: Path):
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


def kernel_symbols(lib, path: Path, names: tuple[str, ...]):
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
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        except OSError:
            # a file system without flock (Lustre without -o flock, some NFS set-ups: ENOLCK, ENOSYS):
            # build unlocked -- the atomic rename still hands out whole files, nodes may compile twice
            yield
            return
        try:
            yield
        finally:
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


def load_kernel(so: Path, build, load):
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
