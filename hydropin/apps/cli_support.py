"""What every hydropin command line shares: the error-to-exit-code handler, -q/-v, help defaults.

Used by ``hydropin`` (:mod:`hydropin.apps.cli`) and by the commands that also run on their own
(``python -m hydropin.apps.replay_cli``, ``python -m hydropin.apps.design_cli``), so none of them imports another.
"""

from __future__ import annotations

import argparse
import logging
import math
import re
import sys
import warnings
from typing import Sequence

from hydropin.errors import HydropinError
from hydropin.progress import set_announce

__all__ = ["UsageError", "HelpFormatter", "verbosity", "add_verbosity_to", "run_main", "WarningReport",
           "positive_float", "finite_float"]


class UsageError(HydropinError, ValueError):
    """A command line that cannot be run as given (exit code 2)."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Shows ``(default: X)`` after every option that has a default and does not already say it."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text.lower() or action.default is None or action.default is False \
                or isinstance(action, argparse._CountAction) \
                or action.default is argparse.SUPPRESS \
                or not (action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE)):
            return text
        if isinstance(action.default, list) and not action.default:
            return text
        return f"{text} (default: %(default)s)" if text else "default: %(default)s"


def verbosity(common: bool) -> argparse.ArgumentParser:
    """``-q`` / ``-v``, accepted before and after the command (``hydropin -q simulate`` = ``hydropin simulate -q``)."""
    p = argparse.ArgumentParser(add_help=False)
    kw = {"default": argparse.SUPPRESS} if not common else {}
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true",
                   help="only errors and the requested output (no progress, notes or summaries)", **kw)
    g.add_argument("-v", "--verbose", action="count", help="more detail (statistics, log lines, tracebacks of errors)",
                   **(kw or {"default": 0}))
    return p


def add_verbosity_to(p: argparse.ArgumentParser) -> None:
    """``-q`` onto a command's own ``--quiet`` (the design commands define one), and ``-v``."""
    quiet = next((a for a in p._actions if a.dest == "quiet"), None)
    if quiet is None:
        p.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                       help="only errors and the requested output")
    elif "-q" not in quiet.option_strings:
        quiet.option_strings.insert(0, "-q")
        p._option_string_actions["-q"] = quiet
        quiet.default = argparse.SUPPRESS      # so that `hydropin -q sweep` counts too
        quiet.help = (quiet.help + "; " if quiet.help else "") + "only errors and the requested output"
    p.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                   help="more detail (log lines, tracebacks of errors)")


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0 (a bad value is a usage error, exit 2)."""
    try:
        val = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(val) and val > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return val


def finite_float(text: str) -> float:
    """An argparse type: a finite number (a bad value is a usage error, exit 2)."""
    try:
        val = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(val):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return val


# Numbers (with units' exponents and signs) in a warning's text: what differs between designs or samples of
# one cause.
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


class WarningReport:
    """The warnings of one command, one line each in hydropin's format and grouped per cause.

    The first warning of a cause (its category and its text with the numbers left out: the same check on
    another design, sample or joint value) is printed at once as ``hydropin: warning: TEXT`` (no source
    line, no location: ``-v`` adds the category and where it was issued); the others of that cause are
    counted and reported at the end as ``hydropin: warning: N more like "…"``. ``quiet`` hides them all.
    """

    def __init__(self, *, quiet: bool = False, verbose: int = 0, stream=None) -> None:
        self.quiet, self.verbose = bool(quiet), int(verbose)
        self.stream = stream
        self.counts: dict = {}    # cause -> [first text, count]
        self._saved = None

    def cause(self, message: str, category: type) -> tuple:
        return category.__name__, _NUMBER.sub("#", message)

    def show(self, message, category, filename, lineno, file=None, line=None) -> None:
        """A :func:`warnings.showwarning` replacement."""
        text = " ".join(str(message).split())
        key = self.cause(text, category)
        seen = self.counts.get(key)
        if seen is not None:
            seen[1] += 1
            return
        self.counts[key] = [text, 1]
        if self.quiet:
            return
        from hydropin.errors import HydropinWarning

        head = "" if issubclass(category, HydropinWarning) else f"{category.__name__}: "
        where = f" [{category.__name__} at {filename}:{lineno}]" if self.verbose else ""
        self._write(f"hydropin: warning: {head}{text}{where}")

    def summary(self) -> None:
        """One line per cause that came more than once."""
        if self.quiet:
            return
        for text, n in self.counts.values():
            if n > 1:
                short = text if len(text) <= 90 else text[:87] + "..."
                self._write(f"hydropin: warning: {n - 1} more like \"{short}\" ({n} in all)")

    def _write(self, line: str) -> None:
        stream = self.stream or sys.stderr
        stream.write(line + "\n")
        stream.flush()

    def __enter__(self) -> "WarningReport":
        self._saved = warnings.catch_warnings()
        self._saved.__enter__()
        from hydropin.errors import HydropinWarning

        # every hydropin warning reaches the report, which groups them; others keep Python's filters
        warnings.filterwarnings("always", category=HydropinWarning)
        warnings.showwarning = self.show
        return self

    def __exit__(self, *exc) -> None:
        self._saved.__exit__(*exc)
        self.summary()


def run_main(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run ``args.func(args)``: one line per error, exit 0 / 1 / 2 / 130.

    Exit codes: 0 success, 1 the command ran and failed, 2 a usage error, 130 interrupted; ``-v``
    adds the traceback of an error.
    """
    args = parser.parse_args(argv)
    args.quiet = bool(getattr(args, "quiet", False))
    args.verbose = int(getattr(args, "verbose", 0) or 0)
    logging.basicConfig(format="hydropin: %(message)s",
                        level=logging.INFO if args.verbose else logging.WARNING, force=False)
    # Notes about slow work (compiling a kernel): printed unless -q; with -v the INFO log shows them.
    set_announce(not args.quiet and not args.verbose)
    with WarningReport(quiet=args.quiet, verbose=args.verbose):
        return _run(args)


def _run(args) -> int:
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"hydropin: error: {exc}", file=sys.stderr)
        return 2
    except HydropinError as exc:
        if args.verbose:
            import traceback

            traceback.print_exc()
        print(f"hydropin: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("hydropin: interrupted", file=sys.stderr)
        return 130


