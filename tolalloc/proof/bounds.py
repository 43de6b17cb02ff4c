"""Proven upper bounds of worst cases over boxes, from interval enclosures of the Jacobian.

The worst case of an error component at a pose ``x`` is, for tolerances ``t >= 0`` and the
sensitivity matrix ``J(x)`` (rows: error components, columns: toleranced parameters),

* scalar component ``r``:  ``f_r(x) = sum_j |J_rj(x)| t_j``;
* vector component (rows ``r1, r2, r3``, e.g. a point's position error):
  ``g(x) = max_{s in [-1, 1]^n} |sum_j s_j t_j J_j(x)|`` with ``J_j`` the 3-vector of column
  ``j``, the largest length of a zonotope.

:func:`scalar_worst_case_bounds` and :func:`vector_worst_case_bounds` turn natural interval
enclosures of ``J`` over boxes into proven upper bounds of ``f_r`` and ``g`` over each box;
their excess over the true maximum shrinks linearly with the box size.
:func:`scalar_worst_case_bounds_centred` and :func:`vector_worst_case_bounds_centred` use the
centred forms of :mod:`tolalloc.proof.enclosures` (never worse than the former) and have an
excess shrinking quadratically; the scalar one also proves slope signs for a monotonicity test.
Upper bounds are rounded up (:mod:`tolalloc.proof.rounding`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from functools import lru_cache
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .directions import (
    CIRCLE_DIRECTIONS,
    Frames,
    _circle_directions,
    circle_grid,
    direction_grid,
    planar_frames,
)
from .enclosures import CentredEnclosure, _centred_parts
from .native import centred_support, point_parts, point_support
from .rounding import _EPS, _TINY, FloatArray, _mid_rad, _up_sum

__all__ = [
    "scalar_worst_case_bounds",
    "scalar_worst_case_bounds_centred",
    "vector_worst_case_bounds",
    "vector_worst_case_bounds_centred",
    "vector_worst_case_bounds_refined",
]

#: Working memory per chunk of the direction-grid products [float64 elements]; small enough to
#: stay in cache (fresh large arrays are much slower to fill than reused small ones).
_CHUNK_ELEMENTS = 150_000

#: A box's set counts as flat when its extent along the normal is at most this share of the
#: in-plane bound: the planar bound is then at most sqrt(1 + 0.1^2) / cos = 1.0071 times the
#: largest length on a point box (below the 1 % tolerance of the searches); otherwise the sphere
#: grid is used too.
PLANAR_RATIO = 0.1
#: Finer grids for the boxes whose bound must come closer to the maximum (covering angles
#: pi / 384 = 0.47 deg and 1.8 deg: factors 1.00003 and 1.0005).
FINE_CIRCLE_DIRECTIONS = 192
FINE_SUBDIVISIONS = 24


def _jacobian_boxes(
    J_lower: ArrayLike, J_upper: ArrayLike, n_tol: int
) -> tuple[FloatArray, FloatArray]:
    """``J`` enclosures as ``(N, rows, n_tol)`` arrays (2-D inputs are casadi ``vec(J)``)."""
    lo = np.asarray(J_lower, dtype=np.float64)
    hi = np.asarray(J_upper, dtype=np.float64)
    if lo.shape != hi.shape:
        raise ValueError(f"J_lower and J_upper shapes differ: {lo.shape} vs {hi.shape}")
    if lo.ndim == 2:
        if n_tol == 0 or lo.shape[1] % n_tol:
            raise ValueError(
                f"a 2-D J of {lo.shape[1]} entries per box is not vec(J) of {n_tol} columns"
            )
        rows = lo.shape[1] // n_tol
        # casadi vec is column-major: entry j * rows + r is J[r, j].
        lo = lo.reshape(lo.shape[0], n_tol, rows).transpose(0, 2, 1)
        hi = hi.reshape(hi.shape[0], n_tol, rows).transpose(0, 2, 1)
    elif lo.ndim != 3 or lo.shape[2] != n_tol:
        raise ValueError(
            f"J must have shape (N, rows, {n_tol}) or (N, rows * {n_tol}), got {lo.shape}"
        )
    # NaN end points carry no information.
    lo = np.where(np.isnan(lo), -np.inf, lo)
    hi = np.where(np.isnan(hi), np.inf, hi)
    return lo, hi


def _tolerances(t: ArrayLike) -> FloatArray:
    tt = np.asarray(t, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(tt)) or np.any(tt < 0):
        raise ValueError("tolerances t must be finite and >= 0")
    return tt


def _row_indices(rows: Sequence[int] | ArrayLike, n_rows: int) -> NDArray[np.intp]:
    idx = np.asarray(rows, dtype=np.intp).reshape(-1)
    if np.any(idx < 0) or np.any(idx >= n_rows):
        raise ValueError(f"rows must lie in 0..{n_rows - 1}, got {idx.tolist()}")
    return idx


def _any_nonzero(lo: FloatArray, hi: FloatArray, t: FloatArray) -> NDArray[np.bool_]:
    """Per box: whether any entry with a positive tolerance is not exactly zero."""
    nz = ((lo != 0) | (hi != 0)) & (t > 0)
    return np.any(nz.reshape(nz.shape[0], -1), axis=1)


def scalar_worst_case_bounds(
    J_lower: ArrayLike, J_upper: ArrayLike, t: ArrayLike, rows: Sequence[int] | ArrayLike
) -> FloatArray:
    """Upper bounds of ``f_r(x) = sum_j |J_rj(x)| t_j`` over each box.

    Parameters
    ----------
    J_lower, J_upper
        Enclosure of ``J`` over each of ``N`` boxes [error unit / parameter unit], shape
        ``(N, rows, n)``, or ``(N, rows * n)`` in casadi ``vec`` (column-major) order.
    t
        Tolerances [parameter unit], shape ``(n,)``, ``>= 0``.
    rows
        Indices of the scalar components, length ``R``.

    Returns
    -------
    NDArray[np.float64]
        ``sum_j max(|lo_rj|, |hi_rj|) t_j`` rounded up [error unit], shape ``(N, R)``; an
        entry is exactly 0 only when every term is exactly 0, ``inf`` when an enclosure with
        a positive tolerance is unbounded.
    """
    tt = _tolerances(t)
    lo, hi = _jacobian_boxes(J_lower, J_upper, tt.size)
    idx = _row_indices(rows, lo.shape[1])
    lo = lo[:, idx, :]
    hi = hi[:, idx, :]
    mag = np.maximum(np.abs(lo), np.abs(hi))
    with np.errstate(invalid="ignore"):
        terms = np.where(tt > 0, mag * tt, 0.0)  # 0 * inf is 0: a zero tolerance adds nothing
    total = terms.sum(axis=-1)
    # n products and n - 1 additions of non-negative terms: relative error <= gamma_n; the
    # factor (1 + (n + 3) eps) also covers its own rounding.
    inflate = 1.0 + (tt.size + 3) * _EPS
    nonzero = np.any(((lo != 0) | (hi != 0)) & (tt > 0), axis=-1)
    return total * inflate + np.where(nonzero, _TINY, 0.0)



def _longest_vector_bounds(
    support: Callable[[FloatArray, NDArray[np.intp]], FloatArray],
    shape: FloatArray,
    subdivisions: int,
    enough: FloatArray | None = None,
    frames: Frames | None = None,
) -> FloatArray:
    """Upper bounds of ``max |p|`` over symmetric convex sets from bounds of their supports.

    ``support(directions, boxes)`` returns upper bounds ``(len(boxes), K)`` of the support
    function ``H(w) = max_p w . p`` of each box's set (symmetric, so ``H(w) >= |w . p|``) for
    directions of shape ``(1, K, 3)`` (shared) or ``(len(boxes), K, 3)`` (per box), with
    ``|w| <= 1 + 64 eps``.

    Planar first: with the frame of :func:`_planar_frames`, ``|p|^2 = ((e1, e2) . p)^2 +
    (normal . p)^2`` (up to the frame's defect), the in-plane part is at most
    ``max_k H(w_k) / cos(theta)`` by :func:`circle_grid` and the normal part at most
    ``H(normal)``: ``K + 1`` directions instead of the sphere grid's 321, and as tight when the
    set is flat.  Where the normal part exceeds ``PLANAR_RATIO`` of the in-plane part (a fat
    set, e.g. a point's position error), the sphere grid of :func:`direction_grid` is used as
    well and the smaller bound kept.

    A caller that gives a level ``enough`` per box (bounds at or below it all serve alike)
    gets the finer grids only where they can matter: not where the bound is already at most
    the level, nor where the support values found so far put the finer grid's bound above it;
    and, where they can matter, also the fine grids (:data:`FINE_CIRCLE_DIRECTIONS`,
    :data:`FINE_SUBDIVISIONS`), whose smaller covering angles let a bound come within
    0.05 % of the maximum, for requirements met with a small margin.

    The computed directions are not exactly unit vectors nor exactly in the frame: the
    resulting relative errors, a few hundred eps of ``|p|``, are covered by the final factor
    ``1 + 1e-12``.
    """
    n_box = shape.shape[0]
    boxes = np.arange(n_box)
    if n_box == 0:
        return np.zeros(0)
    frame, defect, circle = planar_frames(shape) if frames is None else frames
    values = support(circle, boxes)
    _, _, cos_circle = circle_grid(CIRCLE_DIRECTIONS)
    in_plane = values[:, :-1].max(axis=1)  # a lower estimate of the largest support
    normal = values[:, -1]
    flat = normal <= PLANAR_RATIO * in_plane / cos_circle
    result = np.hypot(in_plane / cos_circle, normal) * defect

    def refine(which: NDArray[np.bool_], cos_next: float) -> NDArray[np.intp]:
        if enough is not None:
            which = which & ~(result * (1.0 + 1e-12) <= enough) & (
                in_plane / cos_next < enough)
        return np.flatnonzero(which)

    if enough is None:
        which = np.flatnonzero(~flat)
    else:
        _, _, cos_fine = circle_grid(FINE_CIRCLE_DIRECTIONS)
        which = refine(flat, cos_fine)
        if which.size:
            fine = support(_circle_directions(frame[which], FINE_CIRCLE_DIRECTIONS), which)
            top = fine[:, :-1].max(axis=1)
            in_plane[which] = np.maximum(in_plane[which], top)
            result[which] = np.minimum(result[which],
                                       np.hypot(top / cos_fine, normal[which]) * defect[which])
    stages = [subdivisions] if enough is None else [subdivisions, FINE_SUBDIVISIONS]
    for stage in stages:
        grid, cos_theta = direction_grid(stage)
        if enough is not None:
            # The sphere grids wherever the bound is still above the level (the planar bound
            # of a nearly flat set keeps up to sqrt(1 + PLANAR_RATIO^2) of its normal part).
            which = refine(np.ones(n_box, dtype=bool), cos_theta)
        if which.size:
            found = support(grid[None, :, :], which).max(axis=1)
            in_plane[which] = np.maximum(in_plane[which], found)
            result[which] = np.minimum(result[which], found / cos_theta)
    return result * (1.0 + 1e-12)


def vector_worst_case_bounds(
    J_lower: ArrayLike,
    J_upper: ArrayLike,
    t: ArrayLike,
    rows3: Sequence[int] | ArrayLike,
    *,
    subdivisions: int = 8,
    enough: ArrayLike | None = None,
    frames: Frames | None = None,
) -> FloatArray:
    """Upper bounds of ``g(x) = max_s |sum_j s_j t_j J_j(x)|`` over each box.

    With the entry-wise midpoint ``Jc`` and radius ``R`` of the enclosure,
    ``|sum_j s_j t_j J_j| <= max_s |sum_j s_j t_j Jc_j| + sum_j t_j |R_j|`` (``|R_j|`` the
    length of column ``j``'s radius vector), and the first term, the largest length of the
    midpoint zonotope, is bounded through its support function ``sum_j t_j |w . Jc_j|`` at a
    few directions by :func:`_longest_vector_bounds` (the plane of the zonotope and its normal;
    where it is not flat, also the sphere grid ``W`` of :func:`direction_grid`: the longest
    vector ``p`` has a grid direction ``w`` within ``theta`` of it or of ``-p``, and the support
    value at ``w`` is at least ``|w . p| >= |p| cos(theta)``).

    Parameters
    ----------
    J_lower, J_upper
        Enclosure of ``J`` over each of ``N`` boxes, shape ``(N, rows, n)`` or
        ``(N, rows * n)`` (casadi ``vec`` order) [error unit / parameter unit].
    t
        Tolerances [parameter unit], shape ``(n,)``, ``>= 0``.
    rows3
        The three row indices of the vector component.
    subdivisions
        Fineness of the sphere grid (see :func:`direction_grid`); 8 gives a factor
        ``1 / cos(theta) = 1.0046`` on the midpoint term.
    enough
        Optional per-box level ``(N,)`` [error unit]: where the cheap planar bound is below it,
        the sphere grid is skipped (the bound stays proven, only perhaps less tight).
    frames
        Optional planar :data:`Frames` of the boxes (default: from the midpoint zonotopes).

    Returns
    -------
    NDArray[np.float64]
        Upper bounds [error unit], shape ``(N,)``; 0 only when every term is exactly 0,
        ``inf`` when an enclosure with a positive tolerance is unbounded.
    """
    tt = _tolerances(t)
    lo, hi = _jacobian_boxes(J_lower, J_upper, tt.size)
    idx = _row_indices(rows3, lo.shape[1])
    if idx.size != 3:
        raise ValueError(f"rows3 must hold three row indices, got {idx.tolist()}")
    lo = lo[:, idx, :]
    hi = hi[:, idx, :]
    used = tt > 0
    lo = lo[:, :, used]
    hi = hi[:, :, used]
    tt = tt[used]
    n_box, n = lo.shape[0], tt.size
    result = np.zeros(n_box)
    if n == 0 or n_box == 0:
        return result
    finite = np.all(np.isfinite(lo) & np.isfinite(hi), axis=(1, 2))
    lo = np.where(finite[:, None, None], lo, 0.0)
    hi = np.where(finite[:, None, None], hi, 0.0)
    mid, rad = _mid_rad(lo, hi)  # rounding of the midpoint is covered by the radius
    # sum_j t_j |R_j|: 3-term norms (relative error < 3 eps) then n products and sums.
    rad_term = (np.sqrt(np.einsum("bcj,bcj->bj", rad, rad)) @ tt) * (1.0 + (n + 8) * _EPS)
    # Rounding of the support values: the 3-term dot products err by at most
    # gamma_3 sum_c |w_c Jc_cj| <= gamma_3 |Jc_j|_1 each, the products and the n-term sum by
    # gamma_(n+1) of the exact terms; a total of (n + 4) eps sum_j t_j |Jc_j|_1 bounds both.
    err = 4.0 * (n + 4) * _EPS * (np.abs(mid).sum(axis=1) @ tt)

    def support(directions: FloatArray, boxes: NDArray[np.intp]) -> FloatArray:
        k = directions.shape[1]
        out = np.empty((boxes.size, k))
        chunk = max(1, _CHUNK_ELEMENTS // (k * n))
        for start in range(0, boxes.size, chunk):
            sl = slice(start, start + chunk)
            block = mid[boxes[sl]]
            w = directions if directions.shape[0] == 1 else directions[sl]
            out[sl] = np.abs(np.matmul(w, block)) @ tt  # (B, K)
        return out + err[boxes][:, None]

    level = None if enough is None else np.broadcast_to(
        np.asarray(enough, dtype=np.float64), (n_box,)) - rad_term
    total = _longest_vector_bounds(support, mid * tt, subdivisions, level, frames) + rad_term
    result = total * (1.0 + 8 * _EPS) + np.where(_any_nonzero(lo, hi, tt), _TINY, 0.0)
    return np.where(finite, result, np.inf)



@overload
def scalar_worst_case_bounds_centred(
    enclosure: CentredEnclosure,
    t: ArrayLike,
    rows: Sequence[int] | ArrayLike,
    *,
    slopes: Literal[False] = False,
) -> FloatArray: ...


@overload
def scalar_worst_case_bounds_centred(
    enclosure: CentredEnclosure,
    t: ArrayLike,
    rows: Sequence[int] | ArrayLike,
    *,
    slopes: Literal[True],
) -> tuple[FloatArray, NDArray[np.int8]]: ...


def scalar_worst_case_bounds_centred(
    enclosure: CentredEnclosure,
    t: ArrayLike,
    rows: Sequence[int] | ArrayLike,
    *,
    slopes: bool = False,
) -> FloatArray | tuple[FloatArray, NDArray[np.int8]]:
    """Upper bounds of ``f_r`` over each box by the centred form, never above the natural ones.

    With ``J_j(x) = a_j + g_j . (x - c) + e_j`` (``a`` the centre value, ``g`` the gradient
    midpoint, ``|e_j| <= E_j`` from the gradient radius), a term whose sign cannot change on
    the box (``|a_j| > sum_i |g_ji| r_i + E_j``) is linear in ``x``, and the sum of those is
    maximised exactly at a corner: the bound is
    ``sum_j t_j (|a_j| + E_j) + sum_(sign may change) t_j sum_i |g_ji| r_i
    + sum_i r_i |sum_(fixed) t_j sign(a_j) g_ji|``.  Its excess over the true maximum shrinks
    quadratically with the box size (the natural bound's linearly).

    Slopes: along ``q_i`` the fixed-sign terms change at a rate in
    ``sum_fixed t_j sign(a_j) [dJ_rj/dq_i](box)`` and every other term ``t_j |J_rj|`` at a rate
    of at most ``t_j max |[dJ_rj/dq_i](box)|`` (``|J|`` is Lipschitz on the box where ``J`` is
    smooth); when the sum of these rates excludes 0, ``f_r`` is proven strictly monotone in
    ``q_i`` (for the monotonicity test of :func:`certified_maxima`).

    Parameters
    ----------
    enclosure
        From :meth:`JacobianEnclosure.centred`.
    t
        Tolerances [parameter unit], ``(n,)``, ``>= 0``.
    rows
        Scalar component rows, length ``R'``.
    slopes
        Also return the proven slope signs.

    Returns
    -------
    NDArray[np.float64] or tuple
        ``min(natural, centred)`` bounds [error unit], shape ``(N, R')``; with ``slopes``,
        also ``(N, R', d)`` int8 in ``{-1, 0, +1}`` (+1: proven strictly increasing).
    """
    tt = _tolerances(t)
    natural = scalar_worst_case_bounds(enclosure.box_lower, enclosure.box_upper, tt, rows)
    idx = _row_indices(rows, enclosure.box_lower.shape[1])
    used = tt > 0
    tu = tt[used]
    n = tu.size
    d = np.shape(enclosure.radius)[1]
    if n == 0:
        return (natural, np.zeros((*natural.shape, d), np.int8)) if slopes else natural
    a, e, gm, g_rad, r, finite = _centred_parts(enclosure, idx, used)
    lin = _up_sum(np.einsum("brjd,bd->brj", np.abs(gm), r), d)
    fixed = np.abs(a) > _up_sum(lin + e, 2)
    signs = np.where(fixed, np.sign(a), 0.0)
    signed = np.einsum("brjd,brj->brd", gm, signs * tu)  # (N, R', d)
    # rounding of the signed sums: at most gamma_(n+1) sum_j t_j |g_ji| each
    signed_err = (n + 3) * _EPS * np.einsum("brjd,j->brd", np.abs(gm), tu)
    corner = _up_sum(np.einsum("brd,bd->br", np.abs(signed) + signed_err, r), d)
    base = _up_sum((np.abs(a) + e) @ tu + np.where(fixed, 0.0, lin) @ tu, 2 * n)
    centred = _up_sum(base + corner, 2) + np.where(
        np.any((a != 0) | (e != 0) | (gm != 0).any(-1), axis=-1), _TINY, 0.0
    )
    centred = np.where(finite[:, None], centred, np.inf)
    bounds = np.minimum(natural, centred)
    if not slopes:
        return bounds
    # Along q_i, the fixed-sign part has derivative signed_i +- sum_fixed t_j g_rad_ji, and each
    # term that may change sign, t_j |J_j|, changes at a rate of at most t_j max|dJ_j/dq_i|.
    fixed_f = fixed.astype(np.float64)
    spread = np.einsum("brjd,brj->brd", g_rad, fixed_f * tu) + np.einsum(
        "brjd,brj->brd", np.abs(gm) + g_rad, (1.0 - fixed_f) * tu
    )
    spread = _up_sum(_up_sum(spread, n) + signed_err, 2)
    ok = finite[:, None, None]
    sign = np.where(ok & (signed > spread), 1, np.where(ok & (-signed > spread), -1, 0))
    return bounds, sign.astype(np.int8)


def vector_worst_case_bounds_centred(
    enclosure: CentredEnclosure,
    t: ArrayLike,
    rows3: Sequence[int] | ArrayLike,
    *,
    subdivisions: int = 8,
    enough: ArrayLike | None = None,
) -> FloatArray:
    """Upper bounds of ``g`` over each box by the centred form, never above the natural ones.

    For a unit direction ``w`` the support value over the box,
    ``H(w) = max_x sum_j t_j |w . J_j(x)|``, is bounded like the scalar centred form:
    ``w . J_j(x) = alpha_j + (w . g_j) (x - c) + w . e_j`` with ``alpha_j = w . a_j`` and
    ``|w . e_j| <= |w| . E_j``; terms whose sign cannot change (``|alpha_j| > L_j + |w| . E_j``,
    ``L_j = sum_i r_i |g_ji|_2``) are summed linearly and maximised at a corner, the others
    bounded by ``|alpha_j| + L_j + |w| . E_j``.  ``H`` is the support function of the convex
    hull of the zonotopes ``Z(x)``, symmetric, and its largest length is bounded from ``H`` at
    the directions of :func:`_longest_vector_bounds` (the plane of the box's centre zonotope,
    its normal, and the sphere grid where the set is not flat), as in
    :func:`vector_worst_case_bounds`.

    Parameters
    ----------
    enclosure
        From :meth:`JacobianEnclosure.centred`.
    t
        Tolerances [parameter unit], ``(n,)``, ``>= 0``.
    rows3
        The three rows of the vector component.
    subdivisions
        Direction grid fineness (see :func:`direction_grid`).
    enough
        Optional per-box level ``(N,)``, as in :func:`vector_worst_case_bounds`.

    Returns
    -------
    NDArray[np.float64]
        ``min(natural, centred)`` bounds [error unit], shape ``(N,)``.
    """
    tt = _tolerances(t)
    idx = _row_indices(rows3, enclosure.box_lower.shape[1])
    if idx.size != 3:
        raise ValueError(f"rows3 must hold three row indices, got {idx.tolist()}")
    used = tt > 0
    tu = tt[used]
    if tu.size == 0:
        return vector_worst_case_bounds(enclosure.box_lower, enclosure.box_upper, tt, rows3)
    a, e, gm, _, r, finite = _centred_parts(enclosure, idx, used)
    frames = None if enclosure.parts is None else enclosure.parts.frames.get(
        tuple(int(i) for i in idx))
    n_box = r.shape[0]
    support = _CentredSupport(a, e, gm, r, tu)
    level = None if enough is None else np.broadcast_to(
        np.asarray(enough, dtype=np.float64), (n_box,)) * (1.0 - 16 * _EPS)
    centred = _up_sum(_longest_vector_bounds(support, a * tu, subdivisions, level, frames),
                      4) + np.where(
        np.any(a != 0, axis=(1, 2)) | np.any(e != 0, axis=(1, 2)) | np.any(gm != 0, axis=(1, 2, 3)),
        _TINY,
        0.0,
    )
    centred = np.where(finite, centred, np.inf)
    # The natural bound is rarely the smaller one (on large boxes): it is computed where it
    # can matter, where the centred bound is above the level (or not finite).
    need = ~(centred <= level) if level is not None else np.ones(n_box, dtype=bool)
    if np.any(need):
        which = np.flatnonzero(need)
        natural = vector_worst_case_bounds(
            enclosure.box_lower[which], enclosure.box_upper[which], tt, rows3,
            subdivisions=subdivisions, enough=None if level is None else level[which],
            frames=None if frames is None else (frames[0][which], frames[1][which],
                                                frames[2][which]))
        centred[which] = np.minimum(centred[which], natural)
    return centred


class _CentredSupport:
    """The centred-form bound of the support value ``H(w)`` over each box (see
    :func:`vector_worst_case_bounds_centred`), with its direction-independent parts computed
    once: ``support(directions, boxes)``, ``directions`` ``(1 | B, K, 3)``, gives ``(B, K)``.
    """

    def __init__(self, a: FloatArray, e: FloatArray, gm: FloatArray, r: FloatArray,
                 tu: FloatArray) -> None:
        n = tu.size
        d = r.shape[1]
        self.a, self.e, self.r, self.tu, self.n, self.d = a, e, r, tu, n, d
        # L_j = sum_i r_i |g_ji|_2 >= |(w . g_j) (x - c)| for unit w (|w| <= 1 + eps).
        reach = np.einsum("bjd,bd->bj", np.sqrt(np.einsum("bcjd,bcjd->bjd", gm, gm)), r)
        reach = _up_sum(reach, d + 4)
        alpha_err = 4.0 * _EPS * np.abs(a).sum(axis=1)  # >= rounding of w . a_j, (N, n)
        self.threshold_base = _up_sum(reach, 4) + alpha_err  # (N, n)
        # sum_j t_j (|w| . E_j) = |w| . (sum_j t_j E_j), and sum_j t_j alpha_err_j
        self.e_t = e @ tu  # (N, 3)
        self.const = alpha_err @ tu  # (N,)
        self.reach_t = reach * tu  # (N, n)
        self.gm_flat = gm.transpose(0, 2, 1, 3).reshape(r.shape[0], n, 3 * d)
        # rounding of w . sum_j t_j s_j g_j: at most gamma_(n+3) sum_j t_j |g_j|_1 per variable
        self.v_err = (n + 6) * _EPS * np.einsum("bcjd,j,bd->b", np.abs(gm), tu, r)
        self._contiguous: tuple[FloatArray, ...] | None = None

    def __call__(self, directions: FloatArray, boxes: NDArray[np.intp]) -> FloatArray:
        compiled = centred_support(directions, boxes, self._parts(), self.tu)
        if compiled is not None:
            return compiled
        k = directions.shape[1]
        out = np.empty((boxes.size, k))
        chunk = max(1, _CHUNK_ELEMENTS // (k * max(self.n, 3 * self.d)))
        for start in range(0, boxes.size, chunk):
            sl = slice(start, start + chunk)
            w = directions if directions.shape[0] == 1 else directions[sl]  # (1|B, K, 3)
            out[sl] = self._chunk(w, boxes[sl], k)
        return out

    def _parts(self) -> tuple[FloatArray, ...]:
        """The direction-independent parts, C contiguous, for the compiled kernel (once)."""
        if self._contiguous is None:
            self._contiguous = tuple(np.ascontiguousarray(x, dtype=np.float64) for x in (
                self.a, self.e, self.threshold_base, self.e_t, self.const, self.reach_t,
                self.gm_flat, self.r, self.v_err))
        return self._contiguous

    def _chunk(self, w: FloatArray, b: NDArray[np.intp], k: int) -> FloatArray:
        tu, n, d, r = self.tu, self.n, self.d, self.r
        abs_w = np.abs(w)
        alpha = np.matmul(w, self.a[b])  # w . a_j, (B, K, n)
        threshold = np.matmul(abs_w, self.e[b])  # |w| . E_j >= |w . e_j| (up to rounding)
        threshold *= 1.0 + 8 * _EPS
        threshold += self.threshold_base[b][:, None, :]
        abs_alpha = np.abs(alpha)
        # 1.0 where the sign of w . J_j cannot change on the box (bool -> float once:
        # mixed bool / float arithmetic is slow)
        fixed = (abs_alpha > threshold).astype(np.float64)
        weights = np.sign(alpha)
        weights *= tu
        weights *= fixed
        moved = np.matmul(weights, self.gm_flat[b]).reshape(-1, k, 3, d)  # sum_fixed t_j s_j g_j
        along = np.matmul(w[:, :, None, :], moved)[:, :, 0, :]  # w . (...), (B, K, d)
        corner = (np.abs(along) @ r[b][:, :, None])[:, :, 0]
        fixed -= 1.0  # -1.0 where ambiguous
        rest = np.matmul(abs_w, self.e_t[b][:, :, None])[:, :, 0]  # sum_j t_j |w| . E_j
        rest += self.const[b][:, None]
        base = abs_alpha @ tu + rest
        base -= np.matmul(fixed, self.reach_t[b][:, :, None])[:, :, 0]
        return _up_sum(base + corner, 2 * n + d + 8) + self.v_err[b][:, None]



#: The direction grids of :func:`vector_worst_case_bounds_refined`, coarse to fine
#: (:func:`direction_grid` subdivisions: 21, 81, 1281 and 11 521 directions, covering angles
#: 20.9, 10.8, 2.7 and 0.91 deg, factors 1.070, 1.018, 1.0011 and 1.00013); the second is
#: taken whole.
REFINED_SUBDIVISIONS = (2, 4, 16, 48)
#: Caps of a grid that are refined per zonotope at most; a zonotope with more candidate caps
#: takes the whole finer grid.
REFINED_CAPS = 8
#: Largest grid taken whole for a zonotope with too many candidate caps.
REFINED_WHOLE_GRID = 1281


@lru_cache(maxsize=4)
def _cap_neighbours(coarse: int, fine: int) -> NDArray[np.intp]:
    """``(K_coarse, B)`` indices of the ``fine`` grid's directions within the sum of both
    covering angles of each ``coarse`` direction, up to sign (padded with repeats): every
    direction of a coarse cap is within the fine covering angle of one of them."""
    w_c, cos_c = direction_grid(coarse)
    w_f, cos_f = direction_grid(fine)
    reach = math.cos(math.acos(min(cos_c, 1.0)) + math.acos(min(cos_f, 1.0))) - 1e-9
    near = np.abs(w_c @ w_f.T) >= reach
    width = int(near.sum(axis=1).max())
    out = np.empty((w_c.shape[0], width), dtype=np.intp)
    for k, row in enumerate(near):
        found = np.flatnonzero(row)
        out[k, :found.size] = found
        out[k, found.size:] = found[0]
    out.setflags(write=False)
    return out


def vector_worst_case_bounds_refined(
    J_mid: ArrayLike,
    J_rad: ArrayLike,
    t: ArrayLike,
    rows3: Sequence[int] | ArrayLike,
    *,
    enough: ArrayLike | None = None,
) -> FloatArray:
    """Upper bounds of ``g = max_s |sum_j s_j t_j J_j|`` over small enclosures of ``J``.

    For many narrow enclosures (e.g. at polygon vertices): as :func:`vector_worst_case_bounds`,
    the midpoint zonotope's largest length plus ``sum_j t_j |R_j|``; the first term is bounded
    by the support values ``H(w) = sum_j t_j |w . Jc_j|`` at grids refined only where the
    longest vector can point. With the covering angle ``theta`` of a grid, the longest vector
    ``p`` (direction ``u``) lies in the cap of radius ``theta`` around some grid direction
    ``w`` (up to sign), and ``H(w) >= |p| cos(theta) >= L cos(theta)`` for any length ``L``
    of the zonotope (here a vertex found by ascent, rounded down): only the caps with
    ``H(w) >= L cos(theta)`` can hold ``u``. The next grid's directions within both covering
    angles of those caps' centres (:func:`_cap_neighbours`) then give
    ``|p| <= max H(w') / cos(theta')`` over them. A zonotope with more than
    :data:`REFINED_CAPS` candidate caps takes the whole next grid (up to
    :data:`REFINED_WHOLE_GRID` directions; beyond, it keeps its bound). The grids of
    :data:`REFINED_SUBDIVISIONS` bring the factor from 1.070 to 1.00013.

    Parameters
    ----------
    J_mid, J_rad
        Midpoints and radii of the enclosures, shape ``(N, rows * n)`` in casadi ``vec``
        (column-major) order [error unit / parameter unit].
    t
        Tolerances [parameter unit], shape ``(n,)``, ``>= 0``.
    rows3
        The three row indices of the vector component.
    enough
        Optional per-enclosure level: where a bound is already at most it, or where the
        zonotope's length found exceeds it, no finer grid is taken.

    Returns
    -------
    NDArray[np.float64]
        Upper bounds [error unit], shape ``(N,)``; ``inf`` where an enclosure with a positive
        tolerance is unbounded.
    """
    tt = _tolerances(t)
    mid = np.asarray(J_mid, dtype=np.float64)
    rad = np.asarray(J_rad, dtype=np.float64)
    if mid.ndim != 2 or mid.shape != rad.shape or tt.size == 0 or mid.shape[1] % tt.size:
        raise ValueError(f"J must be (N, rows * {tt.size}) in casadi vec order, got "
                         f"{mid.shape} and {rad.shape}")
    n_rows = mid.shape[1] // tt.size
    idx = _row_indices(rows3, n_rows)
    if idx.size != 3:
        raise ValueError(f"rows3 must hold three row indices, got {idx.tolist()}")
    columns = np.flatnonzero(tt > 0)
    n_box = mid.shape[0]
    if columns.size == 0 or n_box == 0:
        return np.zeros(n_box)
    weighted, rad_term, err, finite, nonzero = _point_parts(mid, rad, n_rows, idx, columns,
                                                            tt[columns])
    level = None if enough is None else np.broadcast_to(
        np.asarray(enough, dtype=np.float64), (n_box,)) - rad_term
    top = _refined_longest(weighted, err, level)
    result = (top + rad_term) * (1.0 + 8 * _EPS) + np.where(nonzero, _TINY, 0.0)
    return np.where(finite, result, np.inf)


def _point_parts(mid: FloatArray, rad: FloatArray, n_rows: int, rows3: NDArray[np.intp],
                 columns: NDArray[np.intp], t: FloatArray) -> tuple[NDArray, ...]:
    """``(weighted (N, 3, n), rad_term, err, finite, nonzero)`` of the midpoint zonotopes of
    midpoint-radius enclosures ``(N, m)`` in vec order: by the compiled kernel when there is
    one (the same formulas, summed in another order), else by numpy."""
    found = point_parts(mid, rad, n_rows, rows3, columns, t)
    if found is not None:
        return found
    n = columns.size
    pick = (columns[:, None] * n_rows + rows3[None, :]).T.reshape(-1)  # (3 n): [c, j]
    mid = mid[:, pick].reshape(-1, 3, n)
    rad = rad[:, pick].reshape(-1, 3, n)
    finite = np.all(np.isfinite(mid) & np.isfinite(rad), axis=(1, 2))
    nonzero = np.any((mid != 0) | (rad != 0), axis=(1, 2))
    mid = np.where(finite[:, None, None], mid, 0.0)
    rad = np.where(finite[:, None, None], rad, 0.0)
    rad_term = (np.sqrt(np.einsum("bcj,bcj->bj", rad, rad)) @ t) * (1.0 + (n + 8) * _EPS)
    err = 4.0 * (n + 4) * _EPS * (np.abs(mid).sum(axis=1) @ t)
    return np.ascontiguousarray(mid * t), rad_term, err, finite, nonzero


def _supports(weighted: FloatArray, table: FloatArray, index: NDArray[np.intp] | None,
              err: FloatArray) -> FloatArray:
    """``(N, K)`` rounded-up support values ``sum_j |w . weighted_j| (1 + 4 eps) + err`` at the
    directions ``table`` (all of them, or the rows ``index`` ``(N, K)`` per zonotope): by the
    compiled kernel when there is one, else in chunks that stay in cache."""
    found = point_support(weighted, table, index, err)
    if found is not None:
        return found
    n_box, _, n = weighted.shape
    k = table.shape[0] if index is None else index.shape[1]
    out = np.empty((n_box, k))
    chunk = max(1, _CHUNK_ELEMENTS // (k * n))
    for start in range(0, n_box, chunk):
        sl = slice(start, start + chunk)
        w = table if index is None else table[index[sl]]
        out[sl] = np.abs(np.matmul(w, weighted[sl])).sum(axis=2)
    return out * (1.0 + 4 * _EPS) + err[:, None]


def _ascend(generators: FloatArray, direction: FloatArray, steps: int
            ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Monotone ascent towards a longest vector of zonotopes ``sum_j s_j g_j`` (generators
    ``(N, R, n)``) from unit directions ``(N, R)``: ``steps`` times the signs of the generators
    along the direction, then the direction of the vertex found. The last direction and
    signs, and the largest length ``(N,)`` of the vertices found (genuine lengths, as computed:
    not rounded down)."""
    largest = np.zeros(generators.shape[0])
    signs = np.ones((generators.shape[0], generators.shape[2]))
    for _ in range(steps):
        signs = np.where(np.einsum("nc,ncj->nj", direction, generators) >= 0, 1.0, -1.0)
        vertex = np.einsum("ncj,nj->nc", generators, signs)
        size = np.sqrt(np.einsum("nc,nc->n", vertex, vertex))
        largest = np.maximum(largest, size)
        direction = vertex / np.where(size > 0, size, 1.0)[:, None]
    return direction, signs, largest


def _refined_longest(weighted: FloatArray, err: FloatArray,
                     level: FloatArray | None) -> FloatArray:
    """Upper bounds of the zonotopes' largest lengths by the refined grids."""
    grid, cos_theta = direction_grid(REFINED_SUBDIVISIONS[0])
    values = _supports(weighted, grid, None, err)
    index = np.broadcast_to(np.arange(grid.shape[0]), values.shape)
    best = values.argmax(axis=1)
    bound = values[np.arange(values.shape[0]), best] / cos_theta
    length = _ascend(weighted, grid[best], 2)[2] * (1.0 - 1e-12)  # rounded down
    active = np.arange(weighted.shape[0])
    for coarse, fine in itertools.pairwise(REFINED_SUBDIVISIONS):
        if level is not None:
            keep = (bound[active] > level[active]) & (length[active] <= level[active])
            active, values, index = active[keep], values[keep], index[keep]
        if active.size == 0:
            break
        refined, values, index, cos_theta = _refine(weighted[active], err[active], values,
                                                    index, length[active], cos_theta,
                                                    coarse, fine)
        active = active[refined]
        bound[active] = np.minimum(bound[active], values.max(axis=1) / cos_theta)
    return bound


def _refine(weighted: FloatArray, err: FloatArray, values: FloatArray, index: NDArray[np.intp],
            length: FloatArray, cos_coarse: float, coarse: int, fine: int
            ) -> tuple[NDArray[np.intp], FloatArray, NDArray[np.intp], float]:
    """Support values at the ``fine`` grid's directions around each zonotope's candidate
    caps among the ``coarse`` grid's directions ``index`` (their ``values``), or at the whole
    fine grid for a zonotope with more than :data:`REFINED_CAPS` candidates (when that grid
    has at most :data:`REFINED_WHOLE_GRID` directions; else it is not refined): which
    zonotopes were refined, their new values and grid indices (padded with ``-inf`` values),
    and the fine covering angle's cosine."""
    w_fine, cos_fine = direction_grid(fine)
    neighbours = _cap_neighbours(coarse, fine)
    caps = min(REFINED_CAPS, values.shape[1])
    if caps * neighbours.shape[1] >= w_fine.shape[0]:  # the caps would hold the whole grid
        every = np.arange(values.shape[0])
        return (every, _supports(weighted, w_fine, None, err),
                np.broadcast_to(np.arange(w_fine.shape[0]), (every.size, w_fine.shape[0])),
                cos_fine)
    count = (values >= length[:, None] * cos_coarse).sum(axis=1)
    local = np.flatnonzero(count <= REFINED_CAPS)
    whole = np.flatnonzero(count > REFINED_CAPS) if w_fine.shape[0] <= REFINED_WHOLE_GRID \
        else np.zeros(0, dtype=np.intp)
    order = np.argpartition(-values[local], caps - 1, axis=1)[:, :caps]
    centres = np.take_along_axis(index[local], order, axis=1)
    picked = neighbours[centres].reshape(local.size, caps * neighbours.shape[1])
    width = max(picked.shape[1], w_fine.shape[0] if whole.size else 0)
    refined = np.concatenate([local, whole])
    out = np.full((refined.size, width), -np.inf)
    new_index = np.zeros((refined.size, width), dtype=np.intp)
    out[:local.size, :picked.shape[1]] = _supports(weighted[local], w_fine, picked, err[local])
    new_index[:local.size, :picked.shape[1]] = picked
    if whole.size:
        out[local.size:, :w_fine.shape[0]] = _supports(weighted[whole], w_fine, None, err[whole])
        new_index[local.size:, :w_fine.shape[0]] = np.arange(w_fine.shape[0])
    return refined, out, new_index, cos_fine
