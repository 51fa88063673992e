"""Value types for command-line options: the one place where option values are checked.

Every numeric option of every command uses one of these as its argparse ``type``, so
``nan``, ``inf``, ``1e999``, a negative noise or a zero count is refused while the
command line is parsed, with the usual usage line and
``posemeter COMMAND: error: argument --sigma: must be a positive number, got 'nan'``
(exit 2), before any file is read or written.

``float(text)`` accepts ``nan``, ``inf`` and ``1e999`` (→ inf); the float types here
accept only finite values.  Bounds are inclusive unless the name says otherwise
(``positive`` is > 0).
"""

from __future__ import annotations

import argparse
import math
from typing import Callable


def _number(text: str, kind: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {kind}, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be {kind}, got {text!r}")
    return v


def _integer(text: str, kind: str) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {kind}, got {text!r}") from None


def _named(fn: Callable, name: str) -> Callable:
    fn.__name__ = name      # argparse names the type in some messages
    return fn


def finite_float(text: str) -> float:
    """Any finite number."""
    return _number(text, "a finite number")


def positive_float(text: str) -> float:
    """A finite number > 0 (a noise σ, a length, a duration)."""
    v = _number(text, "a positive number")
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return v


def nonnegative_float(text: str) -> float:
    """A finite number ≥ 0."""
    v = _number(text, "a number ≥ 0")
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"must be a number ≥ 0, got {text!r}")
    return v


def float_range(lo: float, hi: float, hi_open: bool = False) -> Callable[[str], float]:
    """A finite number in ``[lo, hi]`` (``[lo, hi)`` with ``hi_open``)."""
    kind = f"a number in [{lo:g}, {hi:g}{')' if hi_open else ']'}"

    def check(text: str) -> float:
        v = _number(text, kind)
        if not (lo <= v and (v < hi if hi_open else v <= hi)):
            raise argparse.ArgumentTypeError(f"must be {kind}, got {text!r}")
        return v
    return _named(check, f"float_range({lo:g}, {hi:g})")


def int_at_least(lo: int) -> Callable[[str], int]:
    """A whole number ≥ ``lo``."""
    kind = f"a whole number ≥ {lo}"

    def check(text: str) -> int:
        v = _integer(text, kind)
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be {kind}, got {text!r}")
        return v
    return _named(check, f"int_at_least({lo})")


positive_int = _named(int_at_least(1), "positive_int")
nonnegative_int = _named(int_at_least(0), "nonnegative_int")
#: a random seed (numpy's generators take 0 … 2**128 − 1)
seed = _named(int_at_least(0), "seed")


class NotAllZero(argparse.Action):
    """For ``nargs=N`` options whose values may not all be zero together
    (``--survey-sigma 0 0``: a survey with no error at all cannot weight anything)."""

    def __call__(self, parser, namespace, values, option_string=None):
        if all(v == 0 for v in values):
            parser.error(f"argument {option_string}: the values may not all be 0")
        setattr(namespace, self.dest, values)
