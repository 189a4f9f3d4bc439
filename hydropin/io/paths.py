"""Output-path checks, done before any computation starts (CLI, design tools, viewer).

A sweep, an optimisation or a recording can run for long; a typo in ``--out`` / ``--db`` /
``--html`` must fail in the first second with a message naming the path, not at the end.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from hydropin.errors import HydropinError, OutputError


def _probe_dir(folder: Path, what: str, option: str, error: type[HydropinError]) -> None:
    """Create ``folder`` (with parents) and prove a file can be created in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        # os.access lies for root and on special file systems (/proc): create a real file instead
        fd, probe = tempfile.mkstemp(prefix=".hydropin-probe-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise error(
            f"{option} {what}: cannot write into folder '{folder}' ({exc.strerror or exc}); "
            f"fix: pass a writable path to {option}."
        ) from None


def check_output_dir(path: str | os.PathLike, option: str = "--out", *,
                     error: type[HydropinError] = OutputError) -> Path:
    """The output folder ``path``, created and proven writable; raises ``error`` otherwise."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise error(f"{option} '{path}' exists and is not a folder; fix: pass a folder path to {option}.")
    _probe_dir(path, "output folder", option, error)
    return path


def check_output_file(path: str | os.PathLike, option: str, *, suffixes: tuple[str, ...] | None = None,
                      error: type[HydropinError] = OutputError) -> Path:
    """Check that the file ``path`` can be written (its folder is created); returns it as a Path.

    Parameters
    ----------
    path : str or PathLike
    option : str
        The command-line option or argument named in the message (e.g. ``"--db"``).
    suffixes : tuple of str, optional
        Accepted file name endings (e.g. ``(".csv", ".parquet")``).

    error : HydropinError subclass
        Raised on failure (default :class:`OutputError`).

    Raises
    ------
    error
        Wrong suffix, a folder at ``path``, an existing read-only file, or a folder that cannot
        be written.
    """
    path = Path(path)
    if suffixes is not None and path.suffix not in suffixes:
        raise error(
            f"{option} '{path}': unknown format {path.suffix or '(no suffix)'!r}; "
            f"fix: use a file name ending in {' or '.join(suffixes)}."
        )
    if path.is_dir():
        raise error(f"{option} '{path}' is a folder; fix: pass a file path to {option}.")
    _probe_dir(path.parent if str(path.parent) else Path("."), f"file '{path}'", option, error)
    if path.exists():
        try:
            with open(path, "ab"):  # append mode: nothing is truncated or changed
                pass
        except OSError as exc:
            raise error(
                f"{option} '{path}' exists but cannot be written ({exc.strerror or exc}); "
                f"fix: make it writable or choose another {option} path."
            ) from None
    return path


def write_text_atomic(path: str | os.PathLike, text: str, *, what: str = "file",
                      error: type[HydropinError] = OutputError) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename: a crash or
    Ctrl-C leaves the old file or the new one, never half of one. The file gets the user's usual mode
    (``0o666`` less the umask; ``mkstemp`` alone makes it 0600)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise error(f"cannot write the {what} {path}: {exc.strerror or exc}; choose a writable folder.") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise error(f"cannot write the {what} {path}: {exc.strerror or exc}; choose a writable folder.") from None
        raise
    return path
