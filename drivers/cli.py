"""Command-line edge shared by every jetpilot command: one-line errors, exit code 2.

A user's mistake (a bad flag, an unreadable config, a port already in use)
ends the process with one line on stderr naming the problem, never a
traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import NoReturn

EXIT_USAGE = 2


class UsageError(Exception):
    """A mistake of the user's, reported in one line with exit code 2."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but an error is one line (`prog: error: ...`) and exit code 2."""

    def error(self, message: str) -> NoReturn:
        fail(self.prog, message)


def fail(prog: str, message: str) -> NoReturn:
    print(f"{prog}: error: {message}", file=sys.stderr)
    sys.exit(EXIT_USAGE)


def finite_float(text: str) -> float:
    """An argparse type: a finite float (rejects nan and inf with a clear reason)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def positive_float(text: str) -> float:
    value = finite_float(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value
