"""How numbers and poses are shown to a reader: in tables, reports and figures."""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["POSE_RESOLUTION", "margin_text", "number", "pose_spans", "pose_text"]


def number(value: float | None, digits: int = 6) -> str:
    """A number with ``digits`` significant digits; ``-`` for None, ``0`` for round-off zeros.

    Parameters
    ----------
    value
        The number, in any unit.
    digits
        Significant digits.
    """
    if value is None:
        return "-"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if value == 0 or abs(value) < 1e-13:  # round-off of exact zeros
        return "0"
    return f"{value:.{digits}g}"


#: A pose coordinate below this share of its variable's range is shown as 0: the search's
#: round-off (``b2=1.978e-06`` on a range of 90 deg). [-]
POSE_RESOLUTION = 1e-6


def pose_text(pose: Mapping[str, float], digits: int = 4, empty: str = "-",
              spans: Mapping[str, float] | None = None) -> str:
    """``q1=30, q2=-15``: a pose for a reader (``empty`` when it has no variables).

    Parameters
    ----------
    pose
        Value of each motion variable. [file units]
    digits
        Significant digits.
    empty
        The text of a pose without variables.
    spans
        Width of each variable's range [file units]; a value within
        :data:`POSE_RESOLUTION` of a span from 0 is shown as 0.
    """
    def shown(name: str, value: float) -> str:
        span = (spans or {}).get(name)
        if span is not None and abs(value) <= POSE_RESOLUTION * abs(span):
            value = 0.0
        return number(value, digits)

    return ", ".join(f"{name}={shown(name, value)}" for name, value in pose.items()) or empty


def pose_spans(ranges: Mapping[str, tuple[float, float]]) -> dict[str, float]:
    """The width of each range ``(low, high)``, for :func:`pose_text`."""
    return {name: high - low for name, (low, high) in ranges.items()}


def margin_text(label: str, allocated: float, limit: float, unit: str) -> str:
    """A requirement an allocation held below its limit by the proof margin, for a reader.

    Parameters
    ----------
    label
        ``OUTPUT.COMPONENT``.
    allocated, limit
        The limit it was allocated against, and its own. [file unit]
    unit
        The file's unit of the component.
    """
    share = 100 * (1 - allocated / limit)
    return (f"Proof margin: {label} was allocated against {number(allocated)} {unit}, "
            f"{number(share, 3)} % below its limit, so that its proof has room "
            "(--proof-margin).")
