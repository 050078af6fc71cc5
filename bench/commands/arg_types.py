"""argparse types: numeric options take finite numbers only (``nan`` and ``inf`` are
usage errors, exit 2), with a sign where the option needs one; integers with a lower
bound; and path options a non-empty name."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"'{text}': expected a finite number")
    return value


def finite(text: str) -> float:
    """Any finite number."""
    return _number(text)


def _bounded(test: Callable[[float], bool], what: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        value = _number(text)
        if not test(value):
            raise argparse.ArgumentTypeError(f"'{text}': expected {what}")
        return value

    parse.__name__ = what.replace(" ", "_")
    return parse


positive = _bounded(lambda v: v > 0, "a finite number > 0")
non_negative = _bounded(lambda v: v >= 0, "a finite number >= 0")
probability = _bounded(lambda v: 0 <= v <= 1, "a probability in [0, 1]")


def positive_int(text: str) -> int:
    """An integer > 0 (a baud rate, a count)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}': expected an integer > 0") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"'{text}': expected an integer > 0")
    return value


def path_name(text: str) -> str:
    """A file or directory name: not empty (``Path("")`` would be the current directory)."""
    if not text:
        raise argparse.ArgumentTypeError("'': expected a path, not an empty string")
    return text
