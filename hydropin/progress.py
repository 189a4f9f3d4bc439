"""One progress helper for every long job (simulations, optimisations, sweeps).

A tqdm bar on stderr when tqdm is installed, else a one-line report at most twice a second; off
when stderr is not a terminal (unless asked for) or with ``enabled=False``. A bar of simulated seconds
(``unit="s"``) reads ``0.42 / 1 s simulated`` with the elapsed time and the ETA. A bar left to the
terminal (``enabled=None``) appears only once the work has taken :data:`AUTO_DELAY` seconds: short runs
stay quiet, long ones show how far they are.
"""

from __future__ import annotations

import logging
import sys
import time
import weakref

__all__ = ["Progress", "announce", "set_announce", "stderr_is_terminal", "AUTO_DELAY", "SECONDS_FORMAT"]

#: Wall-clock seconds after which a bar with ``enabled=None`` appears.
AUTO_DELAY = 2.0
#: The tqdm bar format of simulated seconds: fraction, simulated / total seconds, elapsed < remaining.
SECONDS_FORMAT = ("{desc}: {percentage:3.0f}%|{bar}| {n:.4g} / {total:.4g} s simulated "
                  "[{elapsed} elapsed, ETA {remaining}]")

_log = logging.getLogger("hydropin")
#: None: announce when stderr is a terminal; True/False: always / never (the CLI sets it from -q).
_announce: bool | None = None


#: The stream last asked (a weak reference) and whether it is a terminal.
_TTY: list = [None, False]


def stderr_is_terminal() -> bool:
    """Whether ``sys.stderr`` is a terminal, asked once per stream object: the question is a system call, and
    every short simulation asks it (a stream replaced, as by pytest's capture, is asked again)."""
    stream = sys.stderr
    ref = _TTY[0]
    if ref is None or ref() is not stream:
        try:
            answer = bool(stream.isatty())
        except (AttributeError, ValueError, OSError):   # None, or a closed stream
            answer = False
        try:
            _TTY[:] = [weakref.ref(stream), answer]
        except TypeError:   # a stream without weak references: asked every time
            return answer
    return _TTY[1]


def set_announce(enabled: bool | None) -> None:
    """Whether :func:`announce` prints (None: when stderr is a terminal)."""
    global _announce
    _announce = enabled


def announce(message: str) -> None:
    """A one-line note on stderr about slow work that is about to start (e.g. compiling a kernel).

    Always logged at INFO on the ``hydropin`` logger; printed as ``hydropin: message`` when enabled.
    """
    _log.info(message)
    enabled = stderr_is_terminal() if _announce is None else _announce
    if enabled:
        sys.stderr.write(f"hydropin: {message}\n")
        sys.stderr.flush()


class Progress:
    """Progress of ``total`` units of work (seconds simulated, designs, iterations).

    Parameters
    ----------
    label : str
    total : float
    enabled : bool or None
        None: on when stderr is a terminal.
    initial : float
        Work already done (a resumed sweep).
    unit : str
        ``"s"``: simulated seconds (the bar says so, with an ETA).
    delay : float or None
        Seconds before the bar appears; None: :data:`AUTO_DELAY` when ``enabled`` is None, else 0.
    """

    def __init__(self, label: str, total: float, enabled: bool | None = None, *, initial: float = 0,
                 unit: str = "", delay: float | None = None):
        self.label, self.total, self.unit = label, total, unit
        self.enabled = stderr_is_terminal() if enabled is None else bool(enabled)
        self.delay = (AUTO_DELAY if enabled is None else 0.0) if delay is None else float(delay)
        self._start = time.perf_counter()
        self._last = 0.0
        self._done = initial
        self._bar = None
        if self.enabled:
            try:
                from tqdm import tqdm  # optional (the design extra); imported only when a bar is shown
            except ImportError:
                tqdm = None
            if tqdm is not None:
                extra = {"bar_format": SECONDS_FORMAT} if unit == "s" else {}
                self._bar = tqdm(total=total, initial=initial, desc=label, unit=unit or "it", file=sys.stderr,
                                 leave=False, delay=self.delay, **extra)

    def __call__(self, done: float, total: float | None = None, *, note: str | None = None) -> None:
        """Report ``done`` units (absolute, not an increment).

        ``note`` is a short text shown after the count (e.g. ``"best=0.9312"``), kept until replaced.
        """
        if not self.enabled:
            return
        if self._bar is not None:
            if note is not None:
                self._bar.set_postfix_str(note, refresh=False)  # drawn by the update below
            self._bar.update(max(done - self._done, 0.0))
            self._done = max(done, self._done)
            return
        now = time.perf_counter()
        if now - self._last < 0.5 or now - self._start < self.delay:
            return
        self._last = now
        total = total or self.total
        sys.stderr.write(f"\r{self.text(done, total, now - self._start)}{f' {note}' if note else ''}")
        sys.stderr.flush()

    def text(self, done: float, total: float | None, elapsed: float) -> str:
        """The one-line report without tqdm: percentage, simulated seconds (``unit="s"``), elapsed and ETA."""
        total = total or self.total
        frac = min(done / total, 1.0) if total else 1.0
        eta = f", ETA {_clock(elapsed * (1 - frac) / frac)}" if 0 < frac < 1 else ""
        amount = f" ({done:.4g} / {total:.4g} s simulated)" if self.unit == "s" else ""
        return f"{self.label}: {100 * frac:5.1f} %{amount} [{_clock(elapsed)} elapsed{eta}]"

    def advance(self, n: float = 1.0, *, note: str | None = None) -> None:
        """Report ``n`` more units."""
        self(self._done + n, note=note)
        if self._bar is None:
            self._done += n

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self.enabled and self._last:
            sys.stderr.write(f"\r{self.label}: done      \n")


def _clock(seconds: float) -> str:
    """``mm:ss`` (``h:mm:ss`` past an hour) of a duration [s]."""
    s = int(round(seconds))
    h, rest = divmod(s, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60:02d}:{rest % 60:02d}"
