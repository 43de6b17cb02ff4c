"""Enclosures of a multiaffine Jacobian at the vertices of polygons around the joint arcs.

A Jacobian written multiaffinely in the lifted inputs of the motion variables
(:func:`~tolalloc.proof.lifting.lift_angles`: ``(cos q, sin q)`` of each angle, the variable
itself for each linear one) is affine in each variable's group when the others are held. A
worst case built from it by a function that is convex in the Jacobian (``sum_j t_j |J_rj|``,
the largest length ``max_s |J diag(t) s|``, a root sum square) is then convex in each group
separately, and its largest value over a product of convex sets is taken at a combination of
their vertices. Over a box of the motion variables:

* each angle's arc ``[lower, upper]`` lies in the polygon of
  :func:`~tolalloc.proof.reach.arc_polygon` (its end points and the tangent intersections of
  ``pieces`` equal sub-arcs, at radius ``sec h``, ``h`` half a sub-arc);
* each linear variable's interval is the segment between its end points.

So the worst case's largest value over the box is at most the largest over the
``prod_i (pieces_i + 2) * 2^linear`` vertex combinations, each a single lifted point: no
dependency loss, and an excess over the true maximum of at most ``sum_i (sec h_i - 1) M_i``
(``M_i`` the size of the part of the worst case that turns with variable ``i``): it shrinks with
the square of the arcs. The vertices are computed in floating point; each is enclosed in a
small box (:data:`VERTEX_PAD`) that holds the exact polygon's vertex, and the Jacobian is
evaluated over those boxes by interval arithmetic, so that the bounds stay proven.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

from .bounds import _ascend
from .intervals import IntervalFunction
from .lifting import ANGLE, LINEAR, Lifted
from .native import mid_rad
from .rounding import FloatArray, _mid_rad

__all__ = ["PolygonEnclosure", "arc_pieces", "choose_pieces", "polygon_excess",
           "polygon_vertices"]

#: Half width of the box around each computed angle vertex, per unit of ``1 + |lower| +
#: |upper|`` and of the vertex's size (at least 1) [-]: the computed vertices differ from the
#: exact polygon's by a few rounding errors of the angles (``~4 eps (|lower| + |upper|)``), of
#: ``cos``/``sin`` and of ``sec h``, each times the vertex's radius: far below it.
VERTEX_PAD = 1e-13
#: Largest sub-arc of a polygon [rad]: below pi (the tangents at its ends must meet), with room.
MAX_SUB_ARC = 0.999 * math.pi
#: Working memory per evaluation chunk [float64 elements of the vertex Jacobians].
CHUNK_ELEMENTS = 2_000_000


def arc_pieces(width: NDArray) -> NDArray[np.intp]:
    """The fewest equal sub-arcs of an arc of ``width`` [rad] that are each below pi."""
    return np.maximum(np.floor(np.asarray(width) / MAX_SUB_ARC).astype(np.intp) + 1, 1)


def _arc_vertices(lower: FloatArray, upper: FloatArray, pieces: int) -> FloatArray:
    """``(B, pieces + 2, 2)`` vertices ``(cos, sin)`` of the polygons around ``B`` arcs."""
    half = (upper - lower) / (2 * pieces)
    middles = lower[:, None] + (2 * np.arange(pieces)[None, :] + 1) * half[:, None]
    radius = 1.0 / np.cos(half)
    c = np.concatenate([np.cos(lower)[:, None], np.cos(upper)[:, None],
                        radius[:, None] * np.cos(middles)], axis=1)
    s = np.concatenate([np.sin(lower)[:, None], np.sin(upper)[:, None],
                        radius[:, None] * np.sin(middles)], axis=1)
    return np.stack([c, s], axis=2)


def polygon_vertices(lower: FloatArray, upper: FloatArray, kinds: tuple[str | None, ...],
                     pieces: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
    """Lifted vertex combinations of ``B`` boxes that share the same ``pieces``.

    Parameters
    ----------
    lower, upper
        The boxes, ``(B, d)`` [motion units].
    kinds
        Per variable: ``"angle"``, ``"linear"`` or None (no lifted input).
    pieces
        ``(d,)`` sub-arcs per angle variable (ignored for the others).

    Returns
    -------
    tuple of NDArray
        ``(B, V, n_lifted)`` the vertex combinations and the same shape of their pads (the
        half widths of the boxes that hold the exact vertices).
    """
    n_box = lower.shape[0]
    per_variable: list[tuple[FloatArray, FloatArray]] = []
    for k, kind in enumerate(kinds):
        if kind == ANGLE:
            vertices = _arc_vertices(lower[:, k], upper[:, k], int(pieces[k]))
            scale = 1.0 + np.abs(lower[:, k]) + np.abs(upper[:, k])
            # The errors grow with a vertex's radius (sec h: large for sub-arcs near pi).
            radius = np.maximum(np.abs(vertices).max(axis=2, keepdims=True), 1.0)
            pad = VERTEX_PAD * scale[:, None, None] * radius
            per_variable.append((vertices, np.broadcast_to(pad, vertices.shape)))
        elif kind == LINEAR:
            vertices = np.stack([lower[:, k], upper[:, k]], axis=1)[:, :, None]
            per_variable.append((vertices, np.zeros_like(vertices)))
    if not per_variable:
        return np.zeros((n_box, 1, 0)), np.zeros((n_box, 1, 0))
    counts = [v.shape[1] for v, _ in per_variable]
    grids = np.meshgrid(*[np.arange(c) for c in counts], indexing="ij")
    picks = [g.reshape(-1) for g in grids]
    points = np.concatenate([v[:, p, :] for (v, _), p in zip(per_variable, picks,
                                                            strict=True)], axis=2)
    pads = np.concatenate([q[:, p, :] for (_, q), p in zip(per_variable, picks,
                                                          strict=True)], axis=2)
    return points, pads


class PolygonEnclosure:
    """Interval enclosures of a lifted Jacobian at the polygon vertex combinations of boxes.

    Parameters
    ----------
    lifted
        The multiaffine lifted form of the Jacobian block (:func:`lift_angles`), whose output
        is the block's ``vec(J)`` (``m`` entries).
    """

    def __init__(self, lifted: Lifted) -> None:
        self.lifted = lifted
        self.function = IntervalFunction(lifted.function)
        self.n_out = self.function.n_out

    def vertex_count(self, lower: FloatArray, upper: FloatArray,
                     pieces: NDArray[np.intp] | None = None) -> NDArray[np.intp]:
        """Vertex combinations of each box ``(N,)`` with ``pieces`` ``(N, d)`` sub-arcs per
        angle (default: the fewest, :func:`arc_pieces`)."""
        if pieces is None:
            pieces = self.fewest_pieces(lower, upper)
        count = np.ones(lower.shape[0], dtype=np.intp)
        for k, kind in enumerate(self.lifted.kinds):
            if kind == ANGLE:
                count *= pieces[:, k] + 2
            elif kind == LINEAR:
                count *= 2
        return count

    def fewest_pieces(self, lower: FloatArray, upper: FloatArray) -> NDArray[np.intp]:
        """``(N, d)`` the fewest sub-arcs of each angle (1 for the other variables)."""
        pieces = np.ones(lower.shape, dtype=np.intp)
        angle = [k for k, kind in enumerate(self.lifted.kinds) if kind == ANGLE]
        if angle:
            pieces[:, angle] = arc_pieces(upper[:, angle] - lower[:, angle])
        return pieces

    def enclosures(self, lower: FloatArray, upper: FloatArray,
                   pieces: NDArray[np.intp] | None = None
                   ) -> Iterator[tuple[NDArray[np.intp], FloatArray, FloatArray]]:
        """Chunks ``(owner (V,), J_mid (V, m), J_rad (V, m))`` over all boxes: midpoint-radius
        enclosures of ``vec(J)`` at every vertex combination, ``owner`` its box.

        Parameters
        ----------
        lower, upper
            The boxes ``(N, d)`` [motion units].
        pieces
            ``(N, d)`` sub-arcs of each angle's polygon, at least :meth:`fewest_pieces`
            (default: those).
        """
        if pieces is None:
            pieces = self.fewest_pieces(lower, upper)
        for boxes, signature in self.chunks(lower, upper, pieces):
            yield self.enclose(lower, upper, boxes, signature)

    def chunks(self, lower: FloatArray, upper: FloatArray, pieces: NDArray[np.intp]
               ) -> list[tuple[NDArray[np.intp], NDArray[np.intp]]]:
        """The work of :meth:`enclosures` in independent chunks ``(boxes, signature)``: boxes
        of the same sub-arcs ``signature`` ``(d,)``, about :data:`CHUNK_ELEMENTS` Jacobian
        entries each (see :meth:`enclose`)."""
        signatures, group = np.unique(pieces, axis=0, return_inverse=True)
        group = group.reshape(-1)
        order = np.argsort(group, kind="stable")
        starts = np.searchsorted(group[order], np.arange(signatures.shape[0] + 1))
        out = []
        for g, signature in enumerate(signatures):
            members = order[starts[g]:starts[g + 1]]
            per_box = int(self.vertex_count(lower[members[:1]], upper[members[:1]],
                                            pieces[members[:1]])[0])
            step = max(1, CHUNK_ELEMENTS // max(per_box * self.n_out, 1))
            out += [(members[start:start + step], signature)
                    for start in range(0, members.size, step)]
        return out

    def enclose(self, lower: FloatArray, upper: FloatArray, boxes: NDArray[np.intp],
                signature: NDArray[np.intp]) -> tuple[NDArray[np.intp], FloatArray, FloatArray]:
        """One chunk of :meth:`enclosures`: ``(owner, J_mid, J_rad)`` at the vertex
        combinations of ``boxes`` (rows of ``lower``, ``upper``), each angle's polygon of
        ``signature`` sub-arcs."""
        points, pads = polygon_vertices(lower[boxes], upper[boxes], self.lifted.kinds,
                                        signature)
        flat = points.reshape(-1, points.shape[2])
        pad = pads.reshape(flat.shape)
        j_lo, j_hi = self.function(flat - pad, flat + pad)
        # A non-finite end gives a non-finite midpoint or radius: unbounded there.
        found = mid_rad(j_lo, j_hi)
        if found is None:
            with np.errstate(invalid="ignore", over="ignore"):
                found = _mid_rad(j_lo, j_hi)
        return np.repeat(boxes, points.shape[1]), *found

    def turning_sizes(self, lower: FloatArray, upper: FloatArray, weights: FloatArray,
                      rows: list[int], n_rows: int) -> tuple[FloatArray, FloatArray]:
        """``(N, d)`` estimates of how fast each angle's polygon raises a box's bound: at the
        box's centre, with the deviation signs ``s`` and unit direction ``u`` of a longest
        error vector over ``rows`` (found by ascent), ``M_i = |u . dJ_i diag(t) s|``, ``dJ_i``
        the part of the sensitivities that turns with angle ``i`` (``J`` less ``J`` at
        ``c_i = s_i = 0``). A polygon of half sub-arc ``h`` moves the value by about
        ``(sec h - 1) M_i`` (:func:`polygon_excess`); 0 for linear variables, whose end
        points are exact. Also the length of that vector ``(N,)``. Only steers the polygons
        and the splitting."""
        kinds = self.lifted.kinds
        centre = 0.5 * (lower + upper)
        n_box, d = lower.shape
        base = _lifted_points(centre, kinds)
        points = [base]
        angle = [k for k, kind in enumerate(kinds) if kind == ANGLE]
        for k in angle:
            zeroed = base.copy()
            offset = self.lifted.offsets[k]
            zeroed[:, offset:offset + 2] = 0.0
            points.append(zeroed)
        flat = np.concatenate(points)
        values, _ = self.function(flat, flat)
        n_cols = self.n_out // n_rows
        values = values.reshape(len(points), n_box, n_cols, n_rows)[..., rows] * weights[
            None, None, :, None]
        values = np.nan_to_num(values, nan=0.0, posinf=0.0, neginf=0.0)
        direction, signs = _longest(values[0])
        length = np.einsum("njr,nr,nj->n", values[0], direction, signs)
        turned = values[0][None] - values[1:]  # (angles, N, n, rows)
        along = np.einsum("anjr,nr,nj->an", turned, direction, signs)
        out = np.zeros((n_box, d))
        if angle:
            out[:, angle] = np.abs(along.T)
        return out, length


def _longest(generators: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit direction ``(N, R)`` and signs ``(N, n)`` of a long vector of each zonotope
    ``sum_j s_j g_j`` (generators ``(N, n, R)``): four ascent steps (:func:`_ascend`) from the
    longest generator."""
    size = np.einsum("njr,njr->nj", generators, generators)
    start = generators[np.arange(generators.shape[0]), size.argmax(axis=1)]
    direction, signs, _ = _ascend(generators.transpose(0, 2, 1), start, 4)
    return direction, signs


def polygon_excess(width: FloatArray, pieces: NDArray[np.intp], turning: FloatArray
                   ) -> FloatArray:
    """Estimated excess ``(sec h - 1) M`` of polygons of ``pieces`` sub-arcs over arcs of
    ``width`` [rad] (``h = width / (2 pieces)``), with turning sizes ``M``."""
    half = np.minimum(width / (2 * pieces), MAX_SUB_ARC / 2)
    return (1.0 / np.cos(half) - 1.0) * turning


def choose_pieces(width: FloatArray, turning: FloatArray, allowed: FloatArray,
                  max_vertices: int) -> NDArray[np.intp]:
    """Sub-arcs per angle ``(N, d)`` so that each angle's estimated excess is at most
    ``allowed / d`` [objective unit] ``(N,)``, with at most ``max_vertices`` vertex
    combinations per box (the largest counts are cut until they fit) and at least the
    fewest (:func:`arc_pieces`); variables with no turning size get one.

    Parameters
    ----------
    width
        ``(N, d)`` arc widths [rad] (of the angle variables; others ignored).
    turning
        ``(N, d)`` turning sizes (:meth:`PolygonEnclosure.turning_sizes`); 0 for a linear
        variable, whose segment is exact.
    """
    d = width.shape[1]
    least = arc_pieces(width)
    share = np.maximum(allowed, 0.0)[:, None] / max(d, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        half = np.arccos(np.clip(1.0 / (1.0 + share / turning), 0.0, 1.0))
        wanted = np.ceil(width / (2 * np.maximum(half, 1e-6)))
    wanted = np.where(turning > 0, np.minimum(wanted, 64), 1)
    pieces = np.maximum(least, wanted.astype(np.intp))
    angle = turning > 0
    for _ in range(64):
        count = np.prod(np.where(angle, pieces + 2, 1), axis=1)
        over = count > max_vertices
        if not np.any(over):
            break
        # Halve the largest count of the boxes over the budget (never below the fewest).
        largest = np.argmax(np.where(angle, pieces, 0), axis=1)
        rows = np.flatnonzero(over)
        cut = pieces[rows, largest[rows]]
        pieces[rows, largest[rows]] = np.maximum(least[rows, largest[rows]], cut // 2)
        if np.all(cut // 2 < least[rows, largest[rows]]):
            break
    return pieces


def _lifted_points(q: FloatArray, kinds: tuple[str | None, ...]) -> FloatArray:
    """The lifted inputs ``(N, n_lifted)`` of points ``q`` ``(N, d)`` (on the circles)."""
    columns: list[FloatArray] = []
    for k, kind in enumerate(kinds):
        if kind == ANGLE:
            columns += [np.cos(q[:, k]), np.sin(q[:, k])]
        elif kind == LINEAR:
            columns.append(q[:, k])
    if not columns:
        return np.zeros((q.shape[0], 0))
    return np.stack(columns, axis=1)
