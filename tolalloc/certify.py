"""Proven worst cases over a continuous workspace by branch and bound.

The worst case of an error component at a pose ``x`` is, for tolerances ``t >= 0`` and the
sensitivity matrix ``J(x)`` (rows: error components, columns: toleranced parameters),

* scalar component ``r``:  ``f_r(x) = sum_j |J_rj(x)| t_j``;
* vector component (rows ``r1, r2, r3``, e.g. a point's position error):
  ``g(x) = max_{s in [-1, 1]^n} |sum_j s_j t_j J_j(x)|`` with ``J_j`` the 3-vector of column
  ``j``, the largest length of a zonotope.

:func:`scalar_worst_case_bounds` and :func:`vector_worst_case_bounds` turn interval enclosures
of ``J`` over boxes (:class:`tolalloc.intervals.IntervalFunction`) into proven upper bounds of
``f_r`` and ``g`` over each box; their excess over the true maximum shrinks linearly with the
box size.  :class:`JacobianEnclosure` adds the centre value and an enclosure of ``dJ/dq`` per
box, from which :func:`scalar_worst_case_bounds_centred` and
:func:`vector_worst_case_bounds_centred` (mean-value form, never worse than the former) have an
excess shrinking quadratically, and the scalar one also proves slope signs for a monotonicity
test.  :func:`certified_maximum` (one objective) and :func:`certified_maxima` (several
objectives sharing one box tree and one bound evaluation per batch) refine the motion box
until the largest bound is within tolerance of the best value found at box midpoints.

What is proven
--------------
``bound`` is the largest upper bound over the leaves of a partition of the motion box (boxes
discarded early included, boxes dropped by the monotonicity test excepted: they hold no
maximiser), so ``max_x objective(x) <= bound`` whenever ``interval_bound`` is a valid
enclosure, whatever the incumbent, the tolerances or the iteration limit.  The incumbent
``best_value`` is a value ``point_value`` returned (or the caller's), so when ``point_value`` is
exact (or a lower bound attained at the point) ``best_value <= max_x objective(x)``, and
``converged`` means ``bound - best_value <= tol``.  Upper bounds are rounded up: every floating
point error is covered by an explicit relative inflation that exceeds the standard bound
``gamma_k = k u / (1 - k u)`` of the sums and products involved.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "CentredEnclosure",
    "CentredParts",
    "CertifiedMaximum",
    "JacobianEnclosure",
    "certified_maxima",
    "certified_maximum",
    "circle_grid",
    "direction_grid",
    "scalar_worst_case_bounds",
    "scalar_worst_case_bounds_centred",
    "vector_worst_case_bounds",
    "vector_worst_case_bounds_centred",
    "with_parts",
]

_EPS = float(np.finfo(np.float64).eps)
#: Absolute slack [objective unit] added to non-zero bounds: covers underflow of products.
_TINY = 1e-300
#: Safety margin on the cosine of the covering angle of the direction grid: far above the
#: rounding of the computed facet distances (~1e-16) and of the grid vectors' lengths.
_COS_MARGIN = 1e-12
#: Working memory per chunk of the direction-grid products [float64 elements]; small enough to
#: stay in cache (fresh large arrays are much slower to fill than reused small ones).
_CHUNK_ELEMENTS = 150_000
#: Directions of the half circle for flat zonotopes: covering angle pi / 48 (3.75 deg), a factor
#: 1 / cos = 1.0021 on the in-plane part (the sphere grid's 321 directions give 1.0046).
_CIRCLE_DIRECTIONS = 24
#: A box's set counts as flat when its extent along the normal is at most this share of the
#: in-plane bound: the planar bound is then at most sqrt(1 + 0.1^2) / cos = 1.0071 times the
#: largest length on a point box (below the 1 % tolerance of the searches); otherwise the sphere
#: grid is used too.
_PLANAR_RATIO = 0.1
#: Finer grids for the boxes whose bound must come closer to the maximum (covering angles
#: pi / 384 = 0.47 deg and 1.8 deg: factors 1.00003 and 1.0005).
_FINE_CIRCLE_DIRECTIONS = 192
_FINE_SUBDIVISIONS = 24

FloatArray = NDArray[np.float64]


# --- worst-case bounds over boxes -----------------------------------------------------------------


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


@lru_cache(maxsize=8)
def direction_grid(subdivisions: int = 8) -> tuple[FloatArray, float]:
    """Unit directions covering the sphere up to sign, with a proven covering angle.

    The vertices of an icosahedron whose faces are each cut into ``subdivisions^2`` triangles,
    projected onto the unit sphere (``10 s^2 + 2`` vertices), one of each antipodal pair kept.

    Covering angle: the projected mesh triangles (flat triangles through three unit vertices)
    form a closed surface around the origin, so the ray of every unit vector ``u`` meets one of
    them at a point ``p``.  If the triangle's plane is at distance ``h`` from the origin, its
    circumcentre is the foot ``h m`` of the perpendicular and its circumradius is
    ``rho = sqrt(1 - h^2)``; every point of a triangle lies within the circumradius of one of
    its vertices ``v`` (all three vertices on the circumcircle, on the arc away from ``p``,
    would leave ``p`` outside their hull).  Writing ``p = h m + s`` and ``v = h m + rho e``,
    ``|p - v| <= rho`` gives ``rho s.e >= |s|^2 / 2``, hence
    ``cos angle(u, v) = (h^2 + rho s.e) / sqrt(h^2 + |s|^2) >= h``.  So every unit vector is
    within ``arccos(min h)`` of a vertex, and within that angle of ``w`` or ``-w`` for a kept
    ``w``.

    Parameters
    ----------
    subdivisions
        Edge subdivisions of each icosahedron face, ``>= 1`` (8: 321 directions, covering
        angle 5.45 deg; 10: 501, 4.37 deg).

    Returns
    -------
    tuple
        ``(W, cos_theta)``: directions [-], shape ``(K, 3)``, read-only; and a lower bound of
        the cosine of the covering angle (``min h`` less a ``1e-12`` rounding margin).
    """
    nu = int(subdivisions)
    if nu != subdivisions or nu < 1:
        raise ValueError(f"subdivisions must be a positive integer, got {subdivisions!r}")
    g = (1.0 + 5.0**0.5) / 2.0
    corners = np.array(
        [
            [-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0],
            [0, -1, g], [0, 1, g], [0, -1, -g], [0, 1, -g],
            [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1],
        ],
        dtype=np.float64,
    )  # fmt: skip
    faces = np.array(
        [
            [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
            [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
            [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
            [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
        ]
    )  # fmt: skip
    # Barycentric lattice (i, j, k = nu - i - j) of one face, and its small triangles.
    i, j = np.meshgrid(np.arange(nu + 1), np.arange(nu + 1), indexing="ij")
    keep = i + j <= nu
    i, j = i[keep], j[keep]
    local = -np.ones((nu + 1, nu + 1), dtype=np.intp)
    local[i, j] = np.arange(i.size)
    ti, tj = np.meshgrid(np.arange(nu), np.arange(nu), indexing="ij")
    up = ti + tj <= nu - 1
    down = ti + tj <= nu - 2
    tri_up = np.stack(
        [local[ti[up], tj[up]], local[ti[up] + 1, tj[up]], local[ti[up], tj[up] + 1]], axis=1
    )
    tri_down = np.stack(
        [
            local[ti[down] + 1, tj[down]],
            local[ti[down] + 1, tj[down] + 1],
            local[ti[down], tj[down] + 1],
        ],
        axis=1,
    )
    local_tris = np.concatenate([tri_up, tri_down])
    a, b, c = corners[faces[:, 0]], corners[faces[:, 1]], corners[faces[:, 2]]
    w = np.stack([i, j, nu - i - j], axis=1) / nu  # (P, 3) barycentric weights
    points = np.einsum("pk,fkc->fpc", w, np.stack([a, b, c], axis=1)).reshape(-1, 3)
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    tris = (local_tris[None, :, :] + (np.arange(len(faces)) * i.size)[:, None, None]).reshape(-1, 3)
    # Merge the copies of vertices shared by neighbouring faces (distinct vertices are at
    # least ~0.5 / nu apart, copies agree to ~1e-16).
    key = np.round(points * 1e9).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    vertices = points[first]
    tris = inverse.reshape(-1)[tris]
    if len(vertices) != 10 * nu * nu + 2 or len(tris) != 20 * nu * nu:
        raise AssertionError("direction grid construction failed")  # pragma: no cover
    va, vb, vc = vertices[tris[:, 0]], vertices[tris[:, 1]], vertices[tris[:, 2]]
    normal = np.cross(vb - va, vc - va)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    h = np.abs(np.einsum("ij,ij->i", normal, va))
    cos_theta = float(h.min()) - _COS_MARGIN
    # One of each antipodal pair (the vertex set is centrally symmetric).
    tol = 1e-9
    x, y, z = vertices.T
    half = (z > tol) | ((np.abs(z) <= tol) & ((y > tol) | ((np.abs(y) <= tol) & (x > 0))))
    directions = np.ascontiguousarray(vertices[half])
    directions.setflags(write=False)
    return directions, cos_theta


@lru_cache(maxsize=8)
def circle_grid(count: int = _CIRCLE_DIRECTIONS) -> tuple[FloatArray, FloatArray, float]:
    """Directions of a half circle with a proven covering angle, for planar zonotopes.

    The angles ``phi_k = k pi / count``, ``k = 0 .. count - 1``: every 2-D unit vector is within
    ``pi / (2 count)`` of one of ``(cos phi_k, sin phi_k)`` or of its negative.

    Returns
    -------
    tuple
        ``(cos phi, sin phi, cos_theta)``: two ``(count,)`` arrays and a lower bound of the
        cosine of the covering angle (less a ``1e-12`` margin for the rounding of the sines
        and cosines).
    """
    if int(count) != count or count < 2:
        raise ValueError(f"count must be an integer >= 2, got {count!r}")
    phi = np.arange(int(count)) * (np.pi / int(count))
    cos_phi, sin_phi = np.cos(phi), np.sin(phi)
    cos_phi.setflags(write=False)
    sin_phi.setflags(write=False)
    return cos_phi, sin_phi, float(np.cos(np.pi / (2 * int(count)))) - _COS_MARGIN


def _planar_frames(shape: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per box, an orthonormal frame ``(e1, e2, normal)`` of the plane of ``shape``.

    ``shape`` ``(B, 3, n)`` (finite) are the weighted generators of a box's midpoint zonotope;
    the frame is the eigenbasis of ``shape shape^T``, the normal its direction of least extent
    (exactly the plane's normal for a planar zonotope, such as the direction change of a line,
    which is perpendicular to the line).

    Returns
    -------
    tuple
        Frames ``(B, 3, 3)`` (columns ``normal, e1, e2``) and per box ``1 / sqrt(1 - delta)``
        ``(B,)``, with ``delta`` an upper bound of ``|F^T F - I|_2`` for the computed frame
        ``F``, so that ``|p| <= |F^T p| / sqrt(1 - delta)`` for every vector ``p``.
    """
    gram = np.einsum("bcj,bdj->bcd", shape, shape)
    _, frame = np.linalg.eigh(gram)  # columns: ascending eigenvalues
    # |F^T F - I|_2 <= its Frobenius norm; the entries are rounded by a few eps each.
    defect = np.einsum("bci,bcj->bij", frame, frame) - np.eye(3)
    delta = np.sqrt(np.einsum("bij,bij->b", defect, defect)) + 64 * _EPS
    return frame, 1.0 / np.sqrt(np.maximum(1.0 - delta, 0.5))


def _circle_directions(frame: FloatArray, count: int) -> FloatArray:
    """The :func:`circle_grid` directions ``cos phi e1 + sin phi e2`` of each frame, then the
    normal: shape ``(B, count + 1, 3)``."""
    cos_phi, sin_phi, _ = circle_grid(count)
    weights = np.stack([cos_phi, sin_phi], axis=1)  # (K, 2)
    circle = np.matmul(weights, np.swapaxes(frame[:, :, 1:3], 1, 2))  # (B, K, 3)
    return np.concatenate([circle, frame[:, None, :, 0]], axis=1)


#: Planar frames of boxes: the frames ``(N, 3, 3)``, their defect factors ``(N,)`` and the
#: half-circle directions with the normal ``(N, K + 1, 3)`` (see :func:`planar_frames`).
Frames = tuple[FloatArray, FloatArray, FloatArray]


def planar_frames(shape: FloatArray) -> Frames:
    """:data:`Frames` of the sets with generators ``shape`` ``(N, 3, n)``: any frame gives a
    valid bound, the plane of a flat set a tight one."""
    frame, defect = _planar_frames(shape)
    return frame, defect, _circle_directions(frame, _CIRCLE_DIRECTIONS)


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
    set is flat.  Where the normal part exceeds ``_PLANAR_RATIO`` of the in-plane part (a fat
    set, e.g. a point's position error), the sphere grid of :func:`direction_grid` is used as
    well and the smaller bound kept.

    A caller that gives a level ``enough`` per box (bounds at or below it all serve alike)
    gets the finer grids only where they can matter: not where the bound is already at most
    the level, nor where the support values found so far put the finer grid's bound above it;
    and, where they can matter, also the fine grids (:data:`_FINE_CIRCLE_DIRECTIONS`,
    :data:`_FINE_SUBDIVISIONS`), whose smaller covering angles let a bound come within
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
    _, _, cos_circle = circle_grid(_CIRCLE_DIRECTIONS)
    in_plane = values[:, :-1].max(axis=1)  # a lower estimate of the largest support
    normal = values[:, -1]
    flat = normal <= _PLANAR_RATIO * in_plane / cos_circle
    result = np.hypot(in_plane / cos_circle, normal) * defect

    def refine(which: NDArray[np.bool_], cos_next: float) -> NDArray[np.intp]:
        if enough is not None:
            which = which & ~(result * (1.0 + 1e-12) <= enough) & (
                in_plane / cos_next < enough)
        return np.flatnonzero(which)

    if enough is None:
        which = np.flatnonzero(~flat)
    else:
        _, _, cos_fine = circle_grid(_FINE_CIRCLE_DIRECTIONS)
        which = refine(flat, cos_fine)
        if which.size:
            fine = support(_circle_directions(frame[which], _FINE_CIRCLE_DIRECTIONS), which)
            top = fine[:, :-1].max(axis=1)
            in_plane[which] = np.maximum(in_plane[which], top)
            result[which] = np.minimum(result[which],
                                       np.hypot(top / cos_fine, normal[which]) * defect[which])
    stages = [subdivisions] if enough is None else [subdivisions, _FINE_SUBDIVISIONS]
    for stage in stages:
        grid, cos_theta = direction_grid(stage)
        if enough is not None:
            # The sphere grids wherever the bound is still above the level (the planar bound
            # of a nearly flat set keeps up to sqrt(1 + _PLANAR_RATIO^2) of its normal part).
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


# --- centred (mean-value) bounds ------------------------------------------------------------------


@dataclass(frozen=True)
class CentredEnclosure:
    """Enclosures of ``J`` over ``N`` boxes for the centred (mean-value) form.

    Shapes use ``R`` rows of ``J``, ``n`` toleranced parameters and ``d`` motion variables.

    Attributes
    ----------
    box_lower, box_upper
        Natural enclosure of ``J`` over each box, ``(N, R, n)``.
    centre_lower, centre_upper
        Enclosure of ``J`` at each box centre, ``(N, R, n)``.
    gradient_lower, gradient_upper
        Enclosure of ``dJ/dq`` over each box, ``(N, R, n, d)``.
    radius
        Half widths [motion units], ``(N, d)``: each box lies in ``centre +- radius``.
    smooth
        ``(N,)``: where the mean value theorem may be used (no operation of ``J`` or of its
        derivative can jump inside the box, see
        :meth:`tolalloc.intervals.IntervalFunction.with_smoothness`); None means everywhere.
        Elsewhere the centred bounds are the natural ones.
    parts
        Optional :class:`CentredParts` of every entry, computed once (:func:`with_parts`);
        the centre and gradient enclosures may then be None.
    centre_gradient_lower, centre_gradient_upper
        Optional enclosure of ``dJ/dq`` at each box centre, ``(N, R, n, d)`` (second order).
    taylor_remainder
        Optional ``(N, R, n)``: ``1/2 sum_ik max|d2J/dq_i dq_k| r_i r_k`` over each box, the
        Lagrange remainder of the second-order Taylor form (``inf`` where the Hessian
        enclosure is not finite); given with the centre gradients, on boxes where the
        smoothness check covered the Hessian's operations too.
    """

    box_lower: FloatArray
    box_upper: FloatArray
    centre_lower: FloatArray | None
    centre_upper: FloatArray | None
    gradient_lower: FloatArray | None
    gradient_upper: FloatArray | None
    radius: FloatArray
    smooth: NDArray[np.bool_] | None = None
    parts: CentredParts | None = None
    centre_gradient_lower: FloatArray | None = None
    centre_gradient_upper: FloatArray | None = None
    taylor_remainder: FloatArray | None = None


@dataclass(frozen=True)
class CentredParts:
    """What the centred bounds use of an enclosure, for every entry of ``J``.

    ``J(x) in a + gm (x - c) + [-E, E]`` and ``|dJ/dq(x) - gm| <= g_rad`` entry-wise on each
    box; ``ok`` ``(N, R, n)`` marks the entries whose centre and gradient enclosures are
    finite (the others are set to 0 here and make their boxes fall back to the natural
    bounds).  See :func:`with_parts` for the two forms ``E`` is the smaller of.
    """

    a: FloatArray  #: (N, R, n) centre midpoints.
    remainder: FloatArray  #: (N, R, n) ``E``.
    gm: FloatArray  #: (N, R, n, d) linear coefficients (gradient midpoints, or at the centre).
    g_rad: FloatArray  #: (N, R, n, d) bounds of ``|dJ/dq - gm|`` over the box.
    ok: NDArray[np.bool_]  #: (N, R, n)
    #: Planar :data:`Frames` of the vector components' rows (three row indices each), from the
    #: centre midpoints with unit columns (a flat set's plane does not depend on the weights).
    frames: dict[tuple[int, ...], Frames] = field(default_factory=dict)


def with_parts(
    enc: CentredEnclosure, vector_rows: Sequence[tuple[int, ...]] = ()
) -> CentredEnclosure:
    """The enclosure with its :class:`CentredParts` (and without the raw centre and gradient
    enclosures): for enclosures that serve many bounds, e.g. kept in a cache; with the planar
    frames of the vector components whose rows are ``vector_rows``.

    First order (mean value theorem, ``G`` the gradient enclosure over the box): ``J(x) in
    J(c) + G (x - c)``, so with ``gm`` the midpoint of ``G`` and ``g_rad`` its radius,
    ``E = g_rad r + rad(J(c))``: the remainder shrinks like ``r^2`` only as fast as the
    natural gradient enclosure narrows, which for chains of rotations is slowly.

    Second order (when the enclosure has the centre gradients and the Taylor remainder,
    :class:`JacobianEnclosure` with ``second_order=True``): ``gm`` is the gradient at the
    centre and ``J(x) = J(c) + gm (x - c) + (g(c) - gm)(x - c) + 1/2 dx' H(xi) dx``, so
    ``E2 = rad(J(c)) + rad(g(c)) r + 1/2 sum_ik |H_ik| r_i r_k``; the first-order form with
    the same ``gm`` holds too (``J(x) in J(c) + G (x - c)`` and ``|G - gm| <= g_rad =
    max(G_hi - gm, gm - G_lo)``), and each entry keeps the smaller ``E``.  Where the
    Hessian enclosure is not finite the first-order remainder serves.
    """
    assert enc.centre_lower is not None and enc.centre_upper is not None
    assert enc.gradient_lower is not None and enc.gradient_upper is not None
    ok = (np.isfinite(enc.centre_lower) & np.isfinite(enc.centre_upper)
          & np.all(np.isfinite(enc.gradient_lower) & np.isfinite(enc.gradient_upper), axis=-1))
    second = None  # (centre gradient lower, upper, Taylor remainder) when given
    if (enc.taylor_remainder is not None and enc.centre_gradient_lower is not None
            and enc.centre_gradient_upper is not None):
        second = (enc.centre_gradient_lower, enc.centre_gradient_upper, enc.taylor_remainder)
        ok &= np.all(np.isfinite(second[0]) & np.isfinite(second[1]), axis=-1)
    a, a_rad = _mid_rad(np.where(ok, enc.centre_lower, 0.0), np.where(ok, enc.centre_upper, 0.0))
    r = np.asarray(enc.radius, dtype=np.float64)
    d = r.shape[1]
    g_lo = np.where(ok[..., None], enc.gradient_lower, 0.0)
    g_hi = np.where(ok[..., None], enc.gradient_upper, 0.0)
    if second is not None:
        gm, gc_rad = _mid_rad(np.where(ok[..., None], second[0], 0.0),
                              np.where(ok[..., None], second[1], 0.0))
        # g(x) in [g_lo, g_hi]: |g(x) - gm| <= max(g_hi - gm, gm - g_lo), rounded up (each
        # difference is rounded once, relative to itself)
        g_rad = np.maximum(np.maximum(g_hi - gm, gm - g_lo), 0.0) * (1.0 + 2 * _EPS)
    else:
        gm, g_rad = _mid_rad(g_lo, g_hi)
    remainder = _up_sum(_up_sum(np.einsum("brjd,bd->brj", g_rad, r), d) + a_rad, 1)
    if second is not None:
        # inf where the Hessian enclosure is not finite (or the entry not ok): never chosen
        taylor = np.where(ok, second[2], np.inf) + _up_sum(
            np.einsum("brjd,bd->brj", gc_rad, r), d) + a_rad
        remainder = np.minimum(remainder, _up_sum(taylor, 2))
    frames = {}
    for rows3 in vector_rows:
        columns = a[:, list(rows3)]
        length = np.sqrt(np.einsum("bcj,bcj->bj", columns, columns))
        frames[tuple(rows3)] = planar_frames(
            columns / np.where(length > 0, length, 1.0)[:, None, :])
    return CentredEnclosure(enc.box_lower, enc.box_upper, None, None, None, None, enc.radius,
                            enc.smooth, CentredParts(a, remainder, gm, g_rad, ok, frames))


def _mid_rad(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Midpoint and a rounded-up radius with ``[lo, hi]`` inside ``mid +- rad`` (finite input)."""
    mid = 0.5 * lo + 0.5 * hi
    # Rounding up by a relative 2 eps (not nextafter) keeps exact zeros at zero: subnormal
    # radii would slow every later product down badly.  A subnormal difference is exact.
    rad = np.maximum(hi - mid, mid - lo) * (1.0 + 2 * _EPS)
    return np.ascontiguousarray(mid), np.ascontiguousarray(rad)


def _up_sum(x: FloatArray, k: int) -> FloatArray:
    """Inflate a computed sum of ``k`` non-negative rounded products to an upper bound."""
    return x * (1.0 + (k + 4) * _EPS)


class JacobianEnclosure:
    """Natural and centred interval enclosures of a Jacobian over boxes of motion variables.

    Parameters
    ----------
    function
        ``casadi.Function`` ``q (d,) -> J`` with ``J`` of shape ``(R, n)`` or its
        ``vec`` (column-major, ``R * n`` entries); use
        :func:`tolalloc.intervals.restrict_inputs` first to fix the non-motion parameters.
    n_tol
        Number ``n`` of toleranced parameters (columns of ``J``).
    second_order
        Also enclose the Hessian of every entry over each box and the gradient at its centre,
        for the second-order Taylor remainder (see :func:`with_parts`): an evaluation costs
        several times more, and the remainder near a maximum is several times smaller, which
        lets the branch and bound retire boxes a level or two earlier (in 4-D, a few times
        fewer boxes).

    Notes
    -----
    The centred form relies on the mean value theorem entry by entry,
    ``J(x) in J(c) + [dJ/dq](box) (x - c)``, and the second-order form on Taylor's theorem
    with the Lagrange remainder; the smoothness check then covers the Hessian's operations
    too (on boxes where none can change branch and the Hessian enclosure is finite, ``J`` is
    twice continuously differentiable).  It is used only on boxes where no operation of
    ``J`` or of its casadi derivative can change branch (``floor``, ``sign``, comparisons,
    ``if_else``, the ``atan2`` branch cut, the ``fabs``/``fmin``/``fmax`` kinks through their
    derivatives) and the derivative enclosure is bounded (no pole or infinite slope): there
    ``J`` is continuously differentiable.  Elsewhere the centred bounds are the natural ones.
    """

    def __init__(self, function: object, n_tol: int, *, second_order: bool = False) -> None:
        import casadi as ca

        from .intervals import IntervalFunction

        if not isinstance(function, ca.Function):
            raise TypeError(f"expected a casadi.Function, got {type(function).__name__}")
        if not function.is_a("SXFunction"):
            function = function.expand()
        self.n_tol = int(n_tol)
        m = int(function.numel_out(0))
        if self.n_tol < 1 or m % self.n_tol:
            raise ValueError(f"{m} Jacobian entries are not a whole number of {n_tol} columns")
        self.n_rows = m // self.n_tol
        self.n_motion = int(function.numel_in(0))
        q = ca.SX.sym("q", self.n_motion)
        entries = ca.vec(ca.densify(function(ca.reshape(q, function.size_in(0)))))
        gradient = ca.jacobian(entries, q)
        # Common subexpressions merged (ca.cse): the same intervals from fewer instructions
        # (an interval is a function of its node's expression, however often it is used).
        self._jacobian = IntervalFunction(ca.Function("jacobian_entries", [q], [ca.cse(entries)]))
        self._combined = IntervalFunction(ca.Function(
            "jacobian_and_gradient", [q], [ca.cse(ca.vertcat(entries, ca.vec(gradient)))]))
        self.second_order = bool(second_order)
        self._taylor = None
        if self.second_order:
            # The upper triangle of each entry's Hessian, block i holding d2J/dq_i dq_k, k >= i.
            hessian = [ca.vec(ca.jacobian(gradient[:, i], q[i:])) for i in range(self.n_motion)]
            self._taylor = IntervalFunction(ca.Function(
                "jacobian_gradient_hessian", [q],
                [ca.cse(ca.vertcat(entries, ca.vec(gradient), *hessian))]))

    def _split(self, flat: FloatArray) -> FloatArray:
        """``vec(J)`` rows ``(N, R n)`` as ``(N, R, n)``."""
        return flat.reshape(flat.shape[0], self.n_tol, self.n_rows).transpose(0, 2, 1)

    def natural(self, lower: ArrayLike, upper: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Natural enclosure of ``J`` over boxes ``(N, d)``: two ``(N, R, n)`` arrays."""
        lo, hi = self._jacobian(np.atleast_2d(lower), np.atleast_2d(upper))
        return self._split(lo), self._split(hi)

    def centred(self, lower: ArrayLike, upper: ArrayLike) -> CentredEnclosure:
        """Everything the centred bounds need, for boxes ``(N, d)``."""
        lo = np.atleast_2d(np.asarray(lower, dtype=np.float64))
        hi = np.atleast_2d(np.asarray(upper, dtype=np.float64))
        centre, radius = _mid_rad(lo, hi)
        m, d, n_box = self.n_rows * self.n_tol, self.n_motion, lo.shape[0]

        def gradient(flat: FloatArray) -> FloatArray:
            g = flat[:, m:m + m * d].reshape(n_box, d, m).transpose(0, 2, 1)  # (N, m, d)
            return g.reshape(n_box, self.n_tol, self.n_rows, d).transpose(0, 2, 1, 3)

        centre_gradient: tuple[FloatArray, FloatArray] | tuple[None, None] = (None, None)
        taylor = None
        if self._taylor is None:
            c_lo, c_hi = self._jacobian(centre, centre)
            b_lo, b_hi, smooth = self._combined.with_smoothness(lo, hi)
        else:
            c_lo, c_hi = self._combined(centre, centre)
            b_lo, b_hi, smooth = self._taylor.with_smoothness(lo, hi)
            centre_gradient = (gradient(c_lo), gradient(c_hi))
            taylor = self._split(_taylor_remainder(b_lo[:, m + m * d:], b_hi[:, m + m * d:],
                                                   radius, m))
            c_lo, c_hi = c_lo[:, :m], c_hi[:, :m]
        return CentredEnclosure(
            box_lower=self._split(b_lo[:, :m]),
            box_upper=self._split(b_hi[:, :m]),
            centre_lower=self._split(c_lo),
            centre_upper=self._split(c_hi),
            gradient_lower=gradient(b_lo),
            gradient_upper=gradient(b_hi),
            radius=radius,
            smooth=np.asarray(smooth, dtype=bool),
            centre_gradient_lower=centre_gradient[0],
            centre_gradient_upper=centre_gradient[1],
            taylor_remainder=taylor,
        )


def _taylor_remainder(h_lo: FloatArray, h_hi: FloatArray, radius: FloatArray,
                      m: int) -> FloatArray:
    """``1/2 sum_ik max|H_ik| r_i r_k`` ``(N, m)`` from the Hessian enclosures of ``m``
    entries, blocks ``(i, k >= i)`` of ``m`` columns each (off-diagonal blocks count twice);
    ``inf`` where an enclosure is not finite."""
    d = radius.shape[1]
    first, second = np.triu_indices(d)  # the blocks' (i, k), in their order
    # r_i r_k (x2 exactly off the diagonal): two roundings per term, d(d+1)/2 terms
    weights = radius[:, first] * radius[:, second] * np.where(first == second, 1.0, 2.0)
    magnitude = np.maximum(np.abs(h_lo), np.abs(h_hi)).reshape(h_lo.shape[0], first.size, m)
    total = 0.5 * _up_sum(np.einsum("bkm,bk->bm", magnitude, weights), first.size + 2)
    return np.where(np.isnan(total), np.inf, total)


def _centred_parts(
    enc: CentredEnclosure, idx: NDArray[np.intp], used: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """Midpoints ``a``, remainders ``E`` (entry-wise), linear coefficients and gradient radii
    of rows ``idx`` and columns ``used`` (see :class:`CentredParts`), the radii and where the
    boxes are finite."""
    return _selected_parts(enc if enc.parts is not None else with_parts(enc), idx, used)


def _selected_parts(
    enc: CentredEnclosure, idx: NDArray[np.intp], used: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """:func:`_centred_parts` from the precomputed :class:`CentredParts` (the same numbers:
    every operation is entry-wise)."""
    parts = enc.parts
    assert parts is not None
    every = bool(np.all(used))
    all_rows = idx.size == parts.a.shape[1] and bool(np.all(idx == np.arange(idx.size)))

    def pick(x: NDArray) -> NDArray:
        x = x if all_rows else x[:, idx]  # no copy when every row is taken
        return x if every else x[:, :, used]

    finite = np.all(pick(parts.ok), axis=(1, 2))
    if enc.smooth is not None:
        finite &= np.asarray(enc.smooth, dtype=bool)
    a, e, gm, g_rad = pick(parts.a), pick(parts.remainder), pick(parts.gm), pick(parts.g_rad)
    if not np.all(finite):
        f3 = finite[:, None, None]
        a, e = np.where(f3, a, 0.0), np.where(f3, e, 0.0)
        gm, g_rad = np.where(f3[..., None], gm, 0.0), np.where(f3[..., None], g_rad, 0.0)
    r = np.asarray(enc.radius, dtype=np.float64)
    return a, e, gm, g_rad, r, finite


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
    n = tu.size
    if n == 0:
        return vector_worst_case_bounds(enclosure.box_lower, enclosure.box_upper, tt, rows3)
    a, e, gm, _, r, finite = _centred_parts(enclosure, idx, used)
    frames = None if enclosure.parts is None else enclosure.parts.frames.get(
        tuple(int(i) for i in idx))
    d = r.shape[1]
    # Direction-independent parts.
    # L_j = sum_i r_i |g_ji|_2 >= |(w . g_j) (x - c)| for unit w (|w| <= 1 + eps).
    reach = np.einsum("bjd,bd->bj", np.sqrt(np.einsum("bcjd,bcjd->bjd", gm, gm)), r)
    reach = _up_sum(reach, d + 4)
    alpha_err = 4.0 * _EPS * np.abs(a).sum(axis=1)  # >= rounding of w . a_j, (N, n)
    threshold_base = _up_sum(reach, 4) + alpha_err  # (N, n)
    # sum_j t_j (|w| . E_j) = |w| . (sum_j t_j E_j), and sum_j t_j alpha_err_j
    e_t = e @ tu  # (N, 3)
    const = alpha_err @ tu  # (N,)
    reach_t = reach * tu  # (N, n)
    n_box = r.shape[0]
    gm_flat = gm.transpose(0, 2, 1, 3).reshape(n_box, n, 3 * d)
    # rounding of w . sum_j t_j s_j g_j: at most gamma_(n+3) sum_j t_j |g_j|_1 per variable
    v_err = (n + 6) * _EPS * np.einsum("bcjd,j,bd->b", np.abs(gm), tu, r)

    def support(directions: FloatArray, boxes: NDArray[np.intp]) -> FloatArray:
        k = directions.shape[1]
        out = np.empty((boxes.size, k))
        chunk = max(1, _CHUNK_ELEMENTS // (k * max(n, 3 * d)))
        for start in range(0, boxes.size, chunk):
            sl = slice(start, start + chunk)
            b = boxes[sl]
            w = directions if directions.shape[0] == 1 else directions[sl]  # (1|B, K, 3)
            abs_w = np.abs(w)
            alpha = np.matmul(w, a[b])  # w . a_j, (B, K, n)
            threshold = np.matmul(abs_w, e[b])  # |w| . E_j >= |w . e_j| (up to rounding)
            threshold *= 1.0 + 8 * _EPS
            threshold += threshold_base[b][:, None, :]
            abs_alpha = np.abs(alpha)
            # 1.0 where the sign of w . J_j cannot change on the box (bool -> float once:
            # mixed bool / float arithmetic is slow)
            fixed = (abs_alpha > threshold).astype(np.float64)
            weights = np.sign(alpha)
            weights *= tu
            weights *= fixed
            moved = np.matmul(weights, gm_flat[b]).reshape(-1, k, 3, d)  # sum_fixed t_j s_j g_j
            along = np.matmul(w[:, :, None, :], moved)[:, :, 0, :]  # w . (...), (B, K, d)
            corner = (np.abs(along) @ r[b][:, :, None])[:, :, 0]
            fixed -= 1.0  # -1.0 where ambiguous
            rest = np.matmul(abs_w, e_t[b][:, :, None])[:, :, 0]  # sum_j t_j |w| . E_j
            rest += const[b][:, None]
            base = abs_alpha @ tu + rest
            base -= np.matmul(fixed, reach_t[b][:, :, None])[:, :, 0]
            out[sl] = _up_sum(base + corner, 2 * n + d + 8) + v_err[b][:, None]
        return out

    shape = a * tu
    level = None if enough is None else np.broadcast_to(
        np.asarray(enough, dtype=np.float64), (n_box,)) * (1.0 - 16 * _EPS)
    centred = _up_sum(_longest_vector_bounds(support, shape, subdivisions, level, frames),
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


# --- branch and bound ----------------------------------------------------------------------------


@dataclass(frozen=True)
class CertifiedMaximum:
    """Result of a branch and bound over a motion box.

    Attributes
    ----------
    bound
        Proven upper bound of the objective over the box [objective unit]: the largest bound
        of the leaves of the final partition (discarded ones included), and at least
        ``best_value``.
    best_value
        Largest value found [objective unit] (the caller's ``best_value`` or a midpoint value).
    best_point
        A point attaining ``best_value`` [motion units], shape ``(d,)``; the box midpoint when
        nothing was found.
    boxes
        Number of boxes bounded (the root included).
    converged
        Whether ``bound - best_value <= tolerance``; False when ``max_boxes`` stopped the
        search, ``bound`` is then still proven, just not within tolerance.
    tolerance
        The tolerance used at the end: ``relative_tolerance * (reference or best_value) +
        absolute_tolerance`` [objective unit].
    """

    bound: float
    best_value: float
    best_point: FloatArray
    boxes: int
    converged: bool
    tolerance: float

    @property
    def gap(self) -> float:
        """``bound - best_value`` [objective unit]."""
        return self.bound - self.best_value


def _check_box(lower: ArrayLike, upper: ArrayLike) -> tuple[FloatArray, FloatArray]:
    lo = np.asarray(lower, dtype=np.float64).reshape(-1)
    hi = np.asarray(upper, dtype=np.float64).reshape(-1)
    if lo.shape != hi.shape:
        raise ValueError(f"lower and upper differ in length: {lo.size} vs {hi.size}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("the motion box must be finite")
    if np.any(lo > hi):
        raise ValueError("lower must not exceed upper")
    return lo, hi


def _as_columns(values: ArrayLike, n_rows: int, k: int, what: str) -> FloatArray:
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 1 and k == 1:
        v = v[:, None]
    if v.shape != (n_rows, k):
        raise ValueError(f"{what} must return shape ({n_rows}, {k}), got {v.shape}")
    return v


def certified_maxima(
    interval_bounds: Callable[..., object],
    point_values: Callable[[FloatArray], ArrayLike],
    lower: ArrayLike,
    upper: ArrayLike,
    *,
    n_objectives: int | None = None,
    best_values: ArrayLike | None = None,
    best_points: ArrayLike | None = None,
    relative_tolerance: float = 0.01,
    absolute_tolerance: float = 0.0,
    reference: float | ArrayLike | None = None,
    max_boxes: int = 200_000,
    batch: int = 512,
    max_seconds: float | None = None,
    levels: bool = False,
    start: tuple[ArrayLike, ArrayLike] | None = None,
    pruned: ArrayLike | None = None,
    record: list[tuple[FloatArray, FloatArray, FloatArray]] | None = None,
) -> list[CertifiedMaximum]:
    """Proven maxima of ``K`` objectives over one box, sharing the box tree.

    One tree of boxes serves all objectives: a box stays while some objective still needs it
    (its bound for that objective above that objective's incumbent plus tolerance).  Each
    iteration takes, for every unconverged objective, its boxes of largest bound (``batch``
    in all), splits each at the middle of its widest side (relative to the original box), and
    bounds the ``2 * batch`` children with ONE call of ``interval_bounds`` and evaluates their
    midpoints with one call of ``point_values``.

    Monotonicity (optional): ``interval_bounds`` may also return proven slope signs.  A box on
    which objective ``k`` is strictly increasing in ``q_i`` holds no maximiser of it unless its
    upper face ``q_i = hi_i`` lies on the boundary of the motion box (a maximiser ``x`` inside
    would be beaten by ``x + e e_i``): it is dropped for ``k``, or, on the boundary, replaced by
    that face (one dimension less).  Likewise for decreasing.  Every maximiser therefore stays
    in a kept box, and ``bound`` stays proven.

    Parameters
    ----------
    interval_bounds
        ``(box_lower (M, d), box_upper (M, d)) -> bounds (M, K)`` upper bounds of each
        objective over each box [objective units], or ``-> (bounds, slopes)`` with ``slopes``
        ``(M, K, d)`` in ``{-1, 0, +1}``: ``+1`` (``-1``) only where the objective is proven
        strictly increasing (decreasing) in that variable on the whole closed box.
    point_values
        ``points (M, d) -> (M, K)`` values at the points (exact, or lower bounds attained there).
    lower, upper
        The motion box [motion units], shape ``(d,)``; ``d = 0`` is a single pose.
    n_objectives
        ``K``; default: taken from the first call of ``interval_bounds``.
    best_values, best_points
        Incumbents known beforehand (e.g. from sampling), shapes ``(K,)`` and ``(K, d)``;
        ``best_values`` must be attained (they only steer the search and raise
        ``best_value``; a value that is not attained can only make ``converged`` optimistic).
    relative_tolerance, absolute_tolerance
        Stop an objective when its largest remaining bound is within
        ``relative_tolerance * (reference or incumbent) + absolute_tolerance`` of its incumbent.
    reference
        Scale of the relative tolerance per objective (e.g. the requirement limit), scalar or
        ``(K,)``; default the incumbent.
    max_boxes
        Largest number of boxes to bound; when reached the results are proven but may not be
        converged.
    max_seconds
        Time budget; when it runs out the results are likewise proven but may not be
        converged.
    batch
        Boxes split per iteration.
    levels
        Call ``interval_bounds(box_lower, box_upper, levels)`` with ``levels`` ``(K,)``, the
        bound at or below which a box is retired for each objective (incumbent plus
        tolerance; ``-inf`` before any incumbent): a bound that is cheaper but looser where it
        is below its level serves as well (e.g. skipping a refinement).
    start, pruned
        Warm start: boxes ``(lower (M, d), upper (M, d))`` to search instead of the whole
        box, and ``(K,)`` a proven bound of each objective over the rest of the box (e.g. the
        caller's bounds of the leaves of an earlier partition); the results then hold for the
        whole box.
    record
        If a list is given, ``(lower, upper, bounds (M, K))`` of the boxes the search leaves
        behind (retired, dropped or still open) are appended to it: with the rest of the box
        they cover the box, and each bound holds on its box.

    Returns
    -------
    list of CertifiedMaximum
        One per objective.
    """
    lo0, hi0 = _check_box(lower, upper)
    d = lo0.size
    if batch < 1 or max_boxes < 1:
        raise ValueError("batch and max_boxes must be positive")
    width0 = hi0 - lo0
    splittable = width0 > 0
    state = _Search(interval_bounds, point_values, lo0, hi0, n_objectives, levels, start,
                    record)
    if pruned is not None:
        state.pruned = np.maximum(state.pruned, np.asarray(pruned, dtype=np.float64))
    k = state.k
    if best_values is not None:
        given = np.asarray(best_values, dtype=np.float64).reshape(k)
        points = (
            np.asarray(best_points, dtype=np.float64).reshape(k, d)
            if best_points is not None
            else np.tile(0.5 * lo0 + 0.5 * hi0, (k, 1))
        )
        better = given > state.inc
        state.inc = np.where(better, given, state.inc)
        state.inc_point[better] = points[better]
    ref = None if reference is None else np.broadcast_to(np.asarray(reference, float), (k,))
    rel = float(relative_tolerance)
    absolute = float(absolute_tolerance)

    def tolerance(incumbent: FloatArray) -> FloatArray:
        scale = ref if ref is not None else np.maximum(incumbent, 0.0)
        return rel * scale + absolute

    import time

    deadline = None if max_seconds is None else time.perf_counter() + max_seconds
    while True:
        tol = tolerance(state.inc)
        state.level = state.inc + tol
        # Discard, per objective, the boxes whose bound is within tolerance of the incumbent.
        state.retire(state.alive & (state.ub <= (state.inc + tol)[None, :]))
        active = np.flatnonzero(np.any(state.alive, axis=0))
        if active.size == 0 or state.processed + 2 > max_boxes:
            break
        if deadline is not None and time.perf_counter() > deadline:
            break
        # Select, per unconverged objective, its boxes of largest bound.
        per = max(1, batch // active.size)
        chosen = []
        for obj in active:
            score = np.where(state.alive[:, obj], state.ub[:, obj], -np.inf)
            m = min(per, int(np.count_nonzero(state.alive[:, obj])))
            top = np.argpartition(-score, m - 1)[:m] if m < score.size else np.arange(score.size)
            chosen.append(top[state.alive[top, obj]])
        sel = np.unique(np.concatenate(chosen))
        room = (max_boxes - state.processed) // 2
        if sel.size > room:
            order = np.argsort(-np.max(np.where(state.alive[sel], state.ub[sel], -np.inf), axis=1))
            sel = sel[order[:room]]
        # Split each selected box in two along its widest side relative to the original box.
        plo, phi = state.lo[sel], state.hi[sel]
        middle = 0.5 * plo + 0.5 * phi
        # A side can be cut when its middle lies strictly inside (not at the float resolution).
        can_cut = splittable & (middle > plo) & (middle < phi)
        rel_width = np.where(can_cut, (phi - plo) / np.where(splittable, width0, 1.0), 0.0)
        rows = np.arange(sel.size)
        if d:
            axis = np.argmax(rel_width, axis=1)
            cut = middle[rows, axis]
            final = ~can_cut[rows, axis]
        else:
            axis = np.zeros(sel.size, dtype=np.intp)
            cut = np.zeros(sel.size)
            final = np.ones(sel.size, dtype=bool)
        if np.any(final):
            # Boxes that cannot be split (points, or at the floating-point resolution) are
            # final leaves: retired with their bounds (the store is compacted later, so the
            # indices in ``sel`` stay valid).
            leaves = np.zeros(state.lo.shape[0], dtype=bool)
            leaves[sel[final]] = True
            state.retire(state.alive & leaves[:, None], compact=False)
            sel, plo, phi, axis, cut = (
                sel[~final],
                plo[~final],
                phi[~final],
                axis[~final],
                cut[~final],
            )
            rows = np.arange(sel.size)
            if sel.size == 0:
                continue
        left_hi = phi.copy()
        left_hi[rows, axis] = cut
        right_lo = plo.copy()
        right_lo[rows, axis] = cut
        alive_sel, ub_sel = state.alive[sel], state.ub[sel]
        state.remove(sel)
        state.add(
            np.concatenate([plo, right_lo]),
            np.concatenate([left_hi, phi]),
            np.concatenate([ub_sel, ub_sel]),
            np.concatenate([alive_sel, alive_sel]),
        )
    tol = tolerance(state.inc)
    remaining = np.max(np.where(state.alive, state.ub, -np.inf), axis=0, initial=-np.inf)
    bound = np.maximum(np.maximum(state.pruned, remaining), state.inc)
    state.record_boxes(state.lo, state.hi, state.ub)
    return [
        CertifiedMaximum(
            bound=float(bound[i]),
            best_value=float(state.inc[i]),
            best_point=state.inc_point[i].copy(),
            boxes=state.processed,
            converged=bool(bound[i] - state.inc[i] <= tol[i]),
            tolerance=float(tol[i]),
        )
        for i in range(k)
    ]


class _Search:
    """The box store of :func:`certified_maxima`: boxes, bounds, incumbents.

    ``lo``, ``hi`` ``(M, d)``; ``ub`` ``(M, K)`` bounds; ``alive`` ``(M, K)`` which objectives
    still need each box; ``pruned`` ``(K,)`` the largest bound of the boxes retired so far;
    ``inc``, ``inc_point`` the incumbents; ``processed`` the number of boxes bounded.
    """

    def __init__(
        self,
        interval_bounds: Callable[..., object],
        point_values: Callable[[FloatArray], ArrayLike],
        lo0: FloatArray,
        hi0: FloatArray,
        n_objectives: int | None,
        levels: bool = False,
        start: tuple[ArrayLike, ArrayLike] | None = None,
        record: list[tuple[FloatArray, FloatArray, FloatArray]] | None = None,
    ) -> None:
        self.interval_bounds = interval_bounds
        self.record = record
        self.levels = levels
        self.level: FloatArray | None = None  # (K,) retire levels, once known
        self.point_values = point_values
        self.lo0, self.hi0 = lo0, hi0
        d = lo0.size
        self.processed = 0
        if start is None:
            start_lo, start_hi = lo0[None, :], hi0[None, :]
        else:
            start_lo = np.asarray(start[0], dtype=np.float64).reshape(-1, d)
            start_hi = np.asarray(start[1], dtype=np.float64).reshape(-1, d)
        first = self._call_bounds(start_lo, start_hi, n_objectives)
        self.k = first[0].shape[1]
        k = self.k
        self.lo = np.empty((0, d))
        self.hi = np.empty((0, d))
        self.ub = np.empty((0, k))
        self.alive = np.empty((0, k), dtype=bool)
        self.pruned = np.full(k, -np.inf)
        self.inc = np.full(k, -np.inf)
        self.inc_point = np.tile(0.5 * lo0 + 0.5 * hi0, (k, 1))
        m = start_lo.shape[0]
        self.add(start_lo, start_hi, np.full((m, k), np.inf), np.ones((m, k), bool), first)

    def _call_bounds(
        self, lo: FloatArray, hi: FloatArray, k: int | None
    ) -> tuple[FloatArray, NDArray[np.int8] | None]:
        if self.levels:
            level = self.level if self.level is not None else np.full(int(k or 1), -np.inf)
            out = self.interval_bounds(lo, hi, level)
        else:
            out = self.interval_bounds(lo, hi)
        slopes = None
        if isinstance(out, tuple):
            out, slopes = out
        ub = np.asarray(out, dtype=np.float64)
        n = lo.shape[0]
        kk = int(k) if k is not None else (int(ub.size // n) if n else 1)
        if ub.ndim == 1 and kk == 1:
            ub = ub[:, None]
        if ub.shape != (n, kk):
            raise ValueError(f"interval_bounds must return shape ({n}, {kk}), got {ub.shape}")
        self.processed += n
        if slopes is not None:
            slopes = np.asarray(slopes).reshape(n, kk, lo.shape[1]).astype(np.int8)
        return _clean_bounds(ub), slopes

    def retire(self, mask: NDArray[np.bool_], *, compact: bool = True) -> None:
        """Stop the (box, objective) pairs in ``mask``, keeping their bounds in ``pruned``;
        then (``compact``) drop the boxes no objective needs."""
        if np.any(mask):
            self.pruned = np.maximum(self.pruned, np.max(np.where(mask, self.ub, -np.inf), axis=0))
            self.alive &= ~mask
        if not compact:
            return
        keep = np.any(self.alive, axis=1)
        if not np.all(keep):
            self.record_boxes(self.lo[~keep], self.hi[~keep], self.ub[~keep])
            self.lo, self.hi = self.lo[keep], self.hi[keep]
            self.ub, self.alive = self.ub[keep], self.alive[keep]

    def remove(self, index: NDArray[np.intp]) -> None:
        """Remove boxes (their children replace them)."""
        rest = np.ones(self.lo.shape[0], dtype=bool)
        rest[index] = False
        self.lo, self.hi = self.lo[rest], self.hi[rest]
        self.ub, self.alive = self.ub[rest], self.alive[rest]

    def add(
        self,
        lo: FloatArray,
        hi: FloatArray,
        parent_ub: FloatArray,
        alive: NDArray[np.bool_],
        bounded: tuple[FloatArray, NDArray[np.int8] | None] | None = None,
    ) -> None:
        """Bound new boxes, raise the incumbents at their midpoints, apply monotonicity
        (dropping boxes or replacing them by faces, which are bounded in turn), store them."""
        # Each round's faces are thin in one more variable, so d + 1 rounds exhaust them.
        for _ in range(lo.shape[1] + 1):
            if lo.shape[0] == 0:
                return
            ub, slopes = bounded if bounded is not None else self._call_bounds(lo, hi, self.k)
            bounded = None
            ub = np.minimum(ub, parent_ub)  # a parent's bound also holds on its children
            self._raise_incumbents(lo, hi, ub)
            if slopes is None:
                self._store(lo, hi, ub, alive)
                return
            thick = (hi > lo)[:, None, :]
            up = (slopes > 0) & thick & alive[:, :, None]
            down = (slopes < 0) & thick & alive[:, :, None]
            inside = (up & (hi < self.hi0)[:, None, :]) | (down & (lo > self.lo0)[:, None, :])
            drop = np.any(inside, axis=2)
            face = ~drop & np.any(up | down, axis=2)
            self._store(lo, hi, ub, alive & ~drop & ~face)
            m_idx, k_idx = np.nonzero(face)
            # Faces on the boundary of the motion box, each for its own objective.
            f_up, f_down = up[m_idx, k_idx], down[m_idx, k_idx]
            f_lo = np.where(f_up, hi[m_idx], lo[m_idx])
            f_hi = np.where(f_down, lo[m_idx], hi[m_idx])
            f_alive = np.zeros((m_idx.size, self.k), dtype=bool)
            f_alive[np.arange(m_idx.size), k_idx] = True
            lo, hi, parent_ub, alive = f_lo, f_hi, ub[m_idx], f_alive
        self._store(lo, hi, parent_ub, alive)  # not reached; parents' bounds would hold

    def _store(
        self, lo: FloatArray, hi: FloatArray, ub: FloatArray, alive: NDArray[np.bool_]
    ) -> None:
        keep = np.any(alive, axis=1)
        if not np.all(keep):
            self.record_boxes(lo[~keep], hi[~keep], ub[~keep])
        if np.any(keep):
            self.lo = np.concatenate([self.lo, lo[keep]])
            self.hi = np.concatenate([self.hi, hi[keep]])
            self.ub = np.concatenate([self.ub, ub[keep]])
            self.alive = np.concatenate([self.alive, alive[keep]])

    def record_boxes(self, lo: FloatArray, hi: FloatArray, ub: FloatArray) -> None:
        """Keep boxes that leave the search with their bounds, for the caller's record."""
        if self.record is not None and lo.shape[0]:
            self.record.append((lo.copy(), hi.copy(), ub.copy()))

    def _raise_incumbents(self, lo: FloatArray, hi: FloatArray, ub: FloatArray) -> None:
        # A box whose bounds are all within tolerance of the incumbents is retired at once:
        # its midpoint could not raise an incumbent by more than the tolerance.
        if self.level is not None:
            worth = np.any(ub > self.level[None, :], axis=1)
            lo, hi = lo[worth], hi[worth]
            if lo.shape[0] == 0:
                return
        mids = np.clip(0.5 * lo + 0.5 * hi, lo, hi)
        values = _as_columns(self.point_values(mids), mids.shape[0], self.k, "point_values")
        values = np.where(np.isnan(values), -np.inf, values)
        best = np.argmax(values, axis=0)
        top = values[best, np.arange(self.k)]
        better = top > self.inc
        self.inc = np.where(better, top, self.inc)
        self.inc_point[better] = mids[best[better]]


def _clean_bounds(ub: FloatArray) -> FloatArray:
    """NaN upper bounds carry no information: make them +inf."""
    return np.where(np.isnan(ub), np.inf, ub)


def certified_maximum(
    interval_bound: Callable[[FloatArray, FloatArray], object],
    point_value: Callable[[FloatArray], ArrayLike],
    lower: ArrayLike,
    upper: ArrayLike,
    *,
    best_value: float | None = None,
    best_point: ArrayLike | None = None,
    relative_tolerance: float = 0.01,
    absolute_tolerance: float = 0.0,
    reference: float | None = None,
    max_boxes: int = 200_000,
    batch: int = 512,
) -> CertifiedMaximum:
    """Proven maximum of one objective over a box, by branch and bound.

    Keeps the boxes with their bounds; repeatedly splits the ``batch`` boxes of largest bound
    at the middle of their widest side (relative to the original box widths), bounds the
    children, evaluates their midpoints to raise the incumbent and discards the boxes whose
    bound is within ``tol = relative_tolerance * (reference or incumbent) + absolute_tolerance``
    of the incumbent; stops when none is left (``converged``) or after ``max_boxes`` bounds.

    Parameters
    ----------
    interval_bound
        ``(box_lower (N, d), box_upper (N, d)) -> (N,)`` upper bounds over each box
        [objective unit], or ``-> (bounds (N,), slopes (N, d))`` with proven slope signs
        (see :func:`certified_maxima`).
    point_value
        ``points (N, d) -> (N,)`` objective values (exact, or lower bounds attained there).
    lower, upper
        Motion box [motion units], shape ``(d,)``; ``d = 0`` evaluates the single pose.
    best_value, best_point
        Incumbent known beforehand (must be attained at ``best_point``, shape ``(d,)``).
    relative_tolerance, absolute_tolerance, reference
        See above; ``reference`` is e.g. the requirement limit [objective unit].
    max_boxes
        Largest number of boxes to bound.
    batch
        Boxes split per iteration.

    Returns
    -------
    CertifiedMaximum
        ``bound`` (proven), ``best_value``, ``best_point``, ``boxes``, ``converged``.
    """
    d = np.asarray(lower).size

    def bounds(lo: FloatArray, hi: FloatArray) -> object:
        out = interval_bound(lo, hi)
        if isinstance(out, tuple):  # (bounds (N,), slopes (N, d))
            ub, slopes = out
            return (
                np.asarray(ub, dtype=np.float64).reshape(-1, 1),
                np.asarray(slopes).reshape(lo.shape[0], 1, d),
            )
        return np.asarray(out, dtype=np.float64).reshape(-1, 1)

    def values(x: FloatArray) -> FloatArray:
        return np.asarray(point_value(x), dtype=np.float64).reshape(-1, 1)

    return certified_maxima(
        bounds,
        values,
        lower,
        upper,
        n_objectives=1,
        best_values=None if best_value is None else [best_value],
        best_points=None if best_point is None else np.reshape(best_point, (1, d)),
        relative_tolerance=relative_tolerance,
        absolute_tolerance=absolute_tolerance,
        reference=reference,
        max_boxes=max_boxes,
        batch=batch,
    )[0]
