"""When a limit is met: the one rule that every result, proof and check applies.

A value meets its limit when it is at most the limit plus a relative slack of
:data:`RELATIVE_SLACK` (1e-9): the round-off of the sums that compute a worst case is far
below it, and a requirement that the allocation makes binding is met to that slack.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["RELATIVE_SLACK", "meets", "violation_level", "within_limit"]

RELATIVE_SLACK = 1e-9
"""Relative slack within which a value counts as meeting its limit. [-]"""


def meets(value: float, limit: float) -> bool:
    """Whether ``value`` meets ``limit``: ``value <= limit * (1 + RELATIVE_SLACK)``.

    Parameters
    ----------
    value
        An error: a worst case, a proven bound or a sampled error. [mm or rad]
    limit
        The requirement's limit, in the same unit. [mm or rad]
    """
    return bool(within_limit(value, limit))


def within_limit(values: ArrayLike, limit: float) -> NDArray[np.bool_]:
    """:func:`meets` of every value of an array (sampled errors, say). [mm or rad]"""
    return np.asarray(values) <= violation_level(limit)


def violation_level(limit: float) -> float:
    """The value above which an error no longer :func:`meets` ``limit``. [mm or rad]"""
    return limit * (1.0 + RELATIVE_SLACK)
