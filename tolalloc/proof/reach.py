"""Proven worst cases of rotation errors over a whole joint box, by reachable-set propagation.

The small rotation error of a serial chain's end frame is a sum of joint-axis directions, each
carried to the base by the rotations before it: with stages ``k = 1 .. m`` (a rotation ``R_k``
about axis ``a_k`` by an angle fixed or ranging over an interval, and a deviation of its angle
of at most ``T_k``), every error the chain can make is a point of

    K_1,  K_k = S_k (+) R_k(theta_k) K_(k+1),  K_(m+1) = {0},

over all angles of the box, ``S_k`` the segment ``[-T_k, T_k] e_(a_k)`` and ``(+)`` the
Minkowski sum: each stage's own deviation is a direction along its axis in the frame before it
(which the rotation about that axis leaves unchanged), and everything after it turns with it.
The sets are built from the tip to the base as finite point sets whose convex hulls contain the
true sets; the largest length of a vector over ``K_1`` (a frame's ``angle``) and its largest
coordinate (``rx``, ``ry``, ``rz``) are those over the hull's vertices. No branch and bound over
the joint box is needed: its cost grows with the number of stages, not exponentially.

What is proven
--------------
The union over an arc of rotated copies of a set is not convex; its convex hull (which has the
same largest length and the same largest coordinates) lies in the hull of the copies rotated by
the vertices of a polygon around the arc in the ``(cos, sin)`` plane, because ``R(u) x`` is
affine in ``u = (cos theta, sin theta)`` for a fixed ``x``: :func:`arc_polygon` gives the
arc's endpoints and the tangent intersections of ``n`` equal sub-arcs. A vertex at radius
``sec(h)`` (``h`` half a sub-arc) moves a point by at most ``(sec h - 1)`` of its distance to the
axis, so the bound exceeds the true maximum by at most ``sum_k (sec h_k - 1) ext_k`` (``ext_k``
the extent of the set the stage turns, times the later stages' factors), which
:func:`rotation_error_bounds` keeps within a given budget by its choice of ``n``. Points inside
the hull of the others are dropped (Qhull, through scipy); rounding is covered by a relative
``1e-9`` of the total deviation, far above the error of the few operations per point.

A motion variable that drives several stages is treated as independent in each (a larger set:
the bound stays proven, only less tight).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .rounding import FloatArray

__all__ = ["ReachBounds", "RotationStage", "arc_polygon", "reversed_stages",
           "rotation_error_bounds"]

#: Relative inflation of the bounds for rounding and the hull's precision [-] (of sum T_k).
ROUNDING = 1e-9
#: Largest number of points a stage may hold before its hull is taken; beyond it the
#: propagation gives up (the caller falls back to the branch and bound).
MAX_POINTS = 12_000_000
#: Sets with fewer points are not pruned (a hull costs more than it saves).
PRUNE_FROM = 64


@dataclass(frozen=True)
class RotationStage:
    """One rotation of a chain and the largest deviation of its angle.

    Attributes
    ----------
    axis
        0, 1 or 2: the rotation is about the local x, y or z axis.
    lower, upper
        The angle's range [rad]; equal for a fixed rotation.
    deviation
        Largest deviation of the angle, ``T`` (the sum of the tolerances of the parameters in
        its argument, times their coefficients' magnitudes). [rad]
    """

    axis: int
    lower: float
    upper: float
    deviation: float = 0.0

    @property
    def moves(self) -> bool:
        return self.upper > self.lower


@dataclass(frozen=True)
class ReachBounds:
    """Proven bounds of the rotation error over the whole box.

    Attributes
    ----------
    norm
        Upper bound of the largest length of the error vector. [rad]
    coordinates
        Upper bounds of the largest magnitude of each coordinate (rx, ry, rz). [rad]
    excess
        A priori bound of how far ``norm`` may exceed the true maximum (polygons only). [rad]
    points
        Largest number of points a stage held.
    """

    norm: float
    coordinates: tuple[float, float, float]
    excess: float
    points: int


def arc_polygon(lower: float, upper: float, pieces: int) -> tuple[FloatArray, FloatArray]:
    """Vertices ``(cos, sin)`` of a polygon around the unit-circle arc ``[lower, upper]``.

    The arc's two endpoints and, for each of ``pieces`` equal sub-arcs, the intersection of the
    tangents at its ends (at radius ``sec(h)``, ``h`` half the sub-arc): the polygon contains
    the arc when each sub-arc is below pi.

    Parameters
    ----------
    lower, upper
        The arc [rad], ``upper - lower < pieces * pi``.
    pieces
        Number of sub-arcs, ``>= 1``.

    Returns
    -------
    tuple of NDArray
        ``c``, ``s`` of the ``pieces + 2`` vertices.
    """
    width = upper - lower
    half = width / (2 * pieces)
    if not 0 < half < math.pi / 2:
        raise ValueError(f"each of {pieces} sub-arcs of [{lower}, {upper}] must be below pi")
    middles = lower + (2 * np.arange(pieces) + 1) * half
    radius = 1.0 / math.cos(half)
    c = np.concatenate([[math.cos(lower), math.cos(upper)], radius * np.cos(middles)])
    s = np.concatenate([[math.sin(lower), math.sin(upper)], radius * np.sin(middles)])
    return c, s


def _rotations(axis: int, c: FloatArray, s: FloatArray) -> FloatArray:
    """``(K, 3, 3)`` matrices of rotations about ``axis`` with entries ``cos = c``, ``sin = s``
    (the polygon's vertices give the affine extension off the circle)."""
    out = np.zeros((c.size, 3, 3))
    j, k = [(1, 2), (2, 0), (0, 1)][axis]
    out[:, axis, axis] = 1.0
    out[:, j, j] = c
    out[:, k, k] = c
    out[:, j, k] = -s
    out[:, k, j] = s
    return out


def _pieces(stage: RotationStage, extent: float, budget: float) -> int:
    """Sub-arcs that keep the stage's excess ``(sec h - 1) extent`` within ``budget``."""
    width = stage.upper - stage.lower
    least = math.ceil(width / (0.5 * math.pi))  # sub-arcs of at most 90 deg
    if extent <= 0 or budget <= 0:
        return max(least, 1)
    ratio = budget / extent
    half = math.acos(1.0 / (1.0 + ratio)) if ratio < 1e6 else 0.5 * math.pi
    return max(least, 1, math.ceil(width / (2.0 * max(half, 1e-6))))


def _prune(points: FloatArray) -> FloatArray:
    """The points that may lie on the hull of ``points`` (all of them when it is flat)."""
    if points.shape[0] < PRUNE_FROM:
        return points
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points, qhull_options="Qt")
    except QhullError:  # a flat or linear set: keep every point
        return points
    return points[np.sort(hull.vertices)]


def rotation_error_bounds(stages: Sequence[RotationStage], budget: float, *,
                          coordinates: bool = False) -> ReachBounds | None:
    """Proven bounds of a chain's rotation error over every angle in the stages' ranges.

    The rotations before the first deviation (from the base), and the union over that stage's
    own angle, turn the whole error without changing its length (its segment lies along its
    axis): the norm's bound leaves them out. The coordinates' bounds need them all. The
    length is also that of the error in the end frame, ``sum_k (R_(k+1) .. R_m)^T e_k T_k``:
    the same stages from the tip to the base with their angles negated
    (:func:`reversed_stages`). Alone, the norm is bounded in the order that leaves fewer
    rotations to cover by polygons.

    Parameters
    ----------
    stages
        The chain's rotations, from the base to the tip.
    budget
        Largest excess of the bounds over the true maxima that the polygons may add (split
        equally between the moving stages). [rad]
    coordinates
        Also bound the largest magnitude of each coordinate (else they are reported as inf).

    Returns
    -------
    ReachBounds or None
        None when a stage would hold more than :data:`MAX_POINTS` points.
    """
    if not coordinates and _polygon_stages(reversed_stages(stages)) < _polygon_stages(stages):
        stages = reversed_stages(stages)
    first = next((k for k, st in enumerate(stages) if st.deviation > 0), len(stages))
    if first == len(stages):  # no deviation at all
        return ReachBounds(0.0, (0.0, 0.0, 0.0), 0.0, 1)
    last = len(stages) if coordinates else first + 1  # stages [0, last) are done apart
    moving = [k for k, st in enumerate(stages) if st.moves and (k > first or coordinates)]
    share = budget / max(len(moving), 1)
    total = sum(st.deviation for st in stages)
    found = _propagate(stages[first + 1:], share, prune_last=True)
    if found is None:
        return None
    points, extent, excess, largest = found
    inflate = ROUNDING * total * (len(stages) + 1)
    segment = stages[first].deviation
    length = np.sqrt(np.einsum("ij,ij->i", points, points) + segment * segment
                     + 2 * segment * np.abs(points[:, stages[first].axis]))
    norm = float(length.max()) + inflate
    bounds = (math.inf, math.inf, math.inf)
    if coordinates and last > 0:
        rest = _propagate(stages[:first + 1], share, start=(points, extent, excess, largest),
                          prune_last=False)
        if rest is None:
            return None
        whole, _, excess, largest = rest
        top = np.abs(whole).max(axis=0) + inflate
        bounds = (float(top[0]), float(top[1]), float(top[2]))
    return ReachBounds(norm, bounds, excess, largest)


def reversed_stages(stages: Sequence[RotationStage]) -> list[RotationStage]:
    """The chain read from the tip: its rotations in reverse order, angles negated (the
    transposes), each with its own deviation."""
    return [RotationStage(st.axis, -st.upper, -st.lower, st.deviation)
            for st in reversed(stages)]


def _polygon_stages(stages: Sequence[RotationStage]) -> int:
    """Moving rotations after the first deviation: those the norm's bound covers by polygons."""
    first = next((k for k, st in enumerate(stages) if st.deviation > 0), len(stages))
    return sum(st.moves for st in stages[first + 1:])


def _propagate(stages: Sequence[RotationStage], share: float, *,
               start: tuple[FloatArray, float, float, int] | None = None,
               prune_last: bool) -> tuple[FloatArray, float, float, int] | None:
    """The point set after ``stages`` (processed from the last to the first), from ``start``
    (the set, its extent, the excess so far and the largest size) or from ``{0}``."""
    points, extent, excess, largest = start or (np.zeros((1, 3)), 0.0, 0.0, 1)
    for k in range(len(stages) - 1, -1, -1):
        turned, stage_excess, radius = _stage(points, stages[k], extent, share)
        if turned is None:
            return None
        points = turned
        excess = stage_excess + excess * radius
        extent += stages[k].deviation
        largest = max(largest, points.shape[0])
        if k > 0 or prune_last:
            points = _prune(points)
    return points, extent, excess, largest


def _stage(points: FloatArray, stage: RotationStage, extent: float,
           share: float) -> tuple[FloatArray | None, float, float]:
    """One stage: rotate the set by the polygon's vertices (or the fixed angle), add the
    segment; the excess this stage's polygon adds [rad] and its vertices' largest radius
    (which scales the excess of the stages before it).

    ``extent`` bounds the distance of the set from the stage's axis: the largest distance of
    its points (the hull's), inflated for rounding, when smaller than the running sum.
    """
    if stage.moves:
        across = [i for i in range(3) if i != stage.axis]
        radius = float(np.sqrt((points[:, across] ** 2).sum(axis=1)).max())
        extent = min(extent, radius * (1 + 1e-12) + ROUNDING * extent)
        pieces = _pieces(stage, extent, share)
        c, s = arc_polygon(stage.lower, stage.upper, pieces)
        radius = 1.0 / math.cos((stage.upper - stage.lower) / (2 * pieces))
        stage_excess = (radius - 1) * extent
    else:
        c, s = np.array([math.cos(stage.lower)]), np.array([math.sin(stage.lower)])
        stage_excess, radius = 0.0, 1.0
    count = points.shape[0] * c.size * (2 if stage.deviation > 0 else 1)
    if count > MAX_POINTS:
        return None, stage_excess, radius
    rotated = np.einsum("vij,nj->vni", _rotations(stage.axis, c, s), points).reshape(-1, 3)
    if stage.deviation > 0:
        segment = np.zeros(3)
        segment[stage.axis] = stage.deviation
        rotated = np.concatenate([rotated + segment, rotated - segment])
    return rotated, stage_excess, radius
