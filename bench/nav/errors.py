"""The navigation core's own errors: failures of the math on the data it was given.

They know nothing of exit codes; the application maps them (``bench.errors``:
a ``NavError`` ends a run as a fault, exit 4).
"""

from __future__ import annotations


class NavError(Exception):
    """Base of the errors ``bench.nav`` raises on data it cannot process."""


class FilterDiverged(NavError):
    """A Kalman filter went non-positive-definite or its innovations exploded."""
