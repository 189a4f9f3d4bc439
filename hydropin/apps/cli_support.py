"""What every hydropin command line shares: the error-to-exit-code handler, -q/-v, help defaults.

Used by ``hydropin`` (:mod:`hydropin.apps.cli`) and by the commands that also run on their own
(``python -m hydropin.apps.replay_cli``, ``python -m hydropin.apps.design_cli``), so none of them imports another.
"""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Sequence

from hydropin.errors import HydropinError
from hydropin.progress import set_announce

__all__ = ["UsageError", "HelpFormatter", "verbosity", "add_verbosity_to", "run_main"]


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


