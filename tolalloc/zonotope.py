"""Exact largest length of a 3-D error vector over the deviation box.

An error vector of a mechanism is ``e = sum_j s_j g_j`` where every deviation ``s_j`` lies in
``[-1, 1]`` and ``g_j = J_j t_j`` is a sensitivity column times its tolerance.  The set of all
``e`` is a zonotope; its largest length is attained at a vertex (a sign vector ``s`` in
``{-1, +1}^n``) and equals ``max_{|w| = 1} sum_j |w . g_j|``.  The column-length sum
``sum_j |g_j|`` is only an upper bound of it.

The vertices correspond to the cells of the arrangement of the great circles
``{w : w . g_j = 0}`` on the unit sphere.  Every cell has a corner at an intersection
``p = (g_a x g_b) / |g_a x g_b|`` of two of its bounding circles, and in the tangent plane at
``p`` it is the sector between the lines of ``a`` and ``b`` with no other line inside.
:func:`zonotope_max_norm` enumerates, for every non-parallel pair ``a < b``, the four sectors at
``p`` (the four sectors at ``-p`` are mirror images with the same lengths), which visits every
cell, hence every vertex; circles that also pass through ``p`` (coplanar generators, exact in
real mechanisms) are resolved by the rule documented in :func:`_pair_candidates`.

All functions accept any leading batch shape and are vectorised over it; large batches are
processed in chunks so that the working memory stays near ``_MEMORY_BUDGET``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ZonotopeMax",
    "column_length_bound",
    "zonotope_max_norm",
    "zonotope_norm_lower",
]

# --- tolerances --------------------------------------------------------------------------------
# Every pose is first divided by its largest generator length, so all tolerances below are
# relative to the generator scale (``max_j |g_j| = 1``) and the results are scale invariant.
#
# The cross product c = g_a x g_b of two such generators is computed with an absolute error
# of at most ~1e-15, so its direction p = c / |c| is off by up to ~1e-15 / |c| rad and a dot
# product p . g_j (or u . g_j along circle a) by that much times |g_j| <= 1.
#
# Pairs with |c| <= _PARALLEL are treated as parallel (no corner): above rounding noise for
# generators parallel by construction (|c| ~ 1e-16), while a genuine pair of angle below it
# only bounds sliver cells of that width, worth at most _PARALLEL * sum_j |g_j| in the result.
_PARALLEL = 1e-12
# At the corner of pair (a, b), circle j "passes through" p when
# |p . g_j| <= _TIE + _NOISE / |c|: the second term is ~20x the rounding error just estimated,
# so exact ties (coplanar generators computed in floating point) are always recognised; the
# first covers the rounding of the dot product itself.  A genuine near-tie merged by it only
# hides cells of that angular size around p, whose other corners are normally enumerated
# elsewhere; by the Lipschitz continuity of w -> sum_j |w . g_j| (constant sum_j |g_j|) the
# result can lose at most ~(tie tolerance) * sum_j |g_j|, and the final ascent recovers even
# that in practice.  Every candidate is a genuine vertex whatever the tolerances, so the
# result is never above the truth.
_TIE = 1e-11
_NOISE = 2e-14
# In the ascent w <- v / |v|, s_j <- sign(w . g_j), a product |w . g_j| <= _ASCENT_TIE is a
# tie and keeps the previous sign (w is a unit vector, so the rounding noise is ~1e-16).  The
# ascent never decreases |v| whatever this threshold is: flipping only the signs of strictly
# mis-signed terms raises w . v, hence |v| >= w . v.
_ASCENT_TIE = 1e-12
# Safety ascent iterations after the exact enumeration.
_ASCENT_ITERATIONS = 3
# Working memory per chunk [bytes]; the peak stays below ~2x this value.
_MEMORY_BUDGET = 80_000_000
# Bytes of working memory per (pose, pair, generator) element of the enumeration: about a
# dozen float64 / bool arrays of that shape live at once.
_BYTES_PER_PAIR_ELEMENT = 8 * 12

# Sign choices (s_a, s_b) of the four sectors at a corner.
_SECTOR_SA = np.array([1.0, 1.0, -1.0, -1.0])
_SECTOR_SB = np.array([1.0, -1.0, 1.0, -1.0])


class ZonotopeMax(NamedTuple):
    """Largest length of ``sum_j s_j g_j`` over ``s`` in the box ``[-1, 1]^n``.

    Attributes
    ----------
    value
        The largest length [length unit of the generators], shape ``(...,)``.
    signs
        A vertex ``s`` in ``{-1.0, +1.0}^n`` attaining ``value``, shape ``(..., n)``.
    direction
        Unit vector of that vertex ``sum_j s_j g_j`` [-], shape ``(..., 3)``; ``(1, 0, 0)``
        when ``value`` is 0.
    """

    value: NDArray[np.float64]
    signs: NDArray[np.float64]
    direction: NDArray[np.float64]


def column_length_bound(generators: ArrayLike) -> NDArray[np.float64]:
    """Upper bound ``sum_j |g_j|`` of the largest error length.

    Parameters
    ----------
    generators
        Generator columns ``g_j`` [length], shape ``(..., 3, n)``.

    Returns
    -------
    NDArray[np.float64]
        ``sum_j |g_j|`` [length], shape ``(...,)``.
    """
    g = _check_generators(generators)
    scale = _entry_scale(g)
    return scale * np.linalg.norm(g / scale[..., None, None], axis=-2).sum(axis=-1)


def zonotope_max_norm(generators: ArrayLike) -> ZonotopeMax:
    """Exact largest length of ``sum_j s_j g_j`` over ``s`` in ``[-1, 1]^n``.

    Enumerates the cells of the great-circle arrangement through the corners
    ``p = normalize(g_a x g_b)`` (``4 n (n - 1) / 2`` candidate vertices per pose), adds the
    vertices selected by each generator direction (exact for rank <= 1), and polishes the
    best candidate with a few monotone ascent steps.  Every candidate is a vertex of the
    zonotope, so the result is never above the truth, and the enumeration visits every cell,
    so it is never below it (up to the tie tolerances, relative to the generator scale).

    Parameters
    ----------
    generators
        Generator columns ``g_j = J_j t_j`` [length], shape ``(..., 3, n)``, any leading batch
        shape, ``n >= 0`` (practical up to a few dozen: the cost grows as ``n^3``).

    Returns
    -------
    ZonotopeMax
        ``value`` ``(...,)``, ``signs`` ``(..., n)``, ``direction`` ``(..., 3)``.

    Raises
    ------
    ValueError
        If the shape is not ``(..., 3, n)`` or an entry is not finite.
    """
    flat, batch = _flatten(generators)
    n = flat.shape[1]
    signs = np.ones((flat.shape[0], n))
    pairs = n * (n - 1) // 2
    per_pose = _BYTES_PER_PAIR_ELEMENT * max(pairs, 1) * max(n, 1) + 8 * 8 * n * n + 1
    size = max(1, _MEMORY_BUDGET // per_pose)
    if n > 0:
        ia, ib = np.triu_indices(n, k=1)
        for start in range(0, flat.shape[0], size):
            unit = _normalise_poses(flat[start : start + size])
            signs[start : start + size] = _exact_signs(unit, ia, ib)
    return _result(flat, signs, batch)


def zonotope_norm_lower(generators: ArrayLike, iterations: int = 6) -> ZonotopeMax:
    """Cheap lower bound of the largest error length, for screening many poses.

    Runs the monotone ascent ``w <- v / |v|``, ``s <- sign(w . g)`` from four directions (the
    largest generator and the three axes) and keeps the longest vertex.  The result is a
    genuine vertex, hence ``value <= zonotope_max_norm(generators).value``.

    Parameters
    ----------
    generators
        Generator columns [length], shape ``(..., 3, n)``.
    iterations
        Ascent iterations per start, ``>= 0``.

    Returns
    -------
    ZonotopeMax
        ``value`` ``(...,)`` (a lower bound), the attaining ``signs`` ``(..., n)`` and
        ``direction`` ``(..., 3)``.

    Raises
    ------
    ValueError
        If the shape is not ``(..., 3, n)``, an entry is not finite or ``iterations < 0``.
    """
    if int(iterations) != iterations or iterations < 0:
        raise ValueError(f"iterations must be a non-negative integer, got {iterations!r}")
    flat, batch = _flatten(generators)
    n = flat.shape[1]
    signs = np.ones((flat.shape[0], n))
    size = max(1, _MEMORY_BUDGET // (8 * 4 * 8 * max(n, 1)))
    if n > 0:
        for start in range(0, flat.shape[0], size):
            unit = _normalise_poses(flat[start : start + size])
            signs[start : start + size] = _lower_signs(unit, int(iterations))
    return _result(flat, signs, batch)


# --- internals ---------------------------------------------------------------------------------


def _check_generators(generators: ArrayLike) -> NDArray[np.float64]:
    """Validate ``generators`` and return them as a float64 array of shape ``(..., 3, n)``."""
    g = np.asarray(generators, dtype=np.float64)
    if g.ndim < 2 or g.shape[-2] != 3:
        raise ValueError(f"generators must have shape (..., 3, n), got {g.shape}")
    if not np.all(np.isfinite(g)):
        raise ValueError("generators must be finite")
    return g


def _flatten(generators: ArrayLike) -> tuple[NDArray[np.float64], tuple[int, ...]]:
    """Validated generators as a contiguous ``(B, n, 3)`` array, and the batch shape."""
    g = _check_generators(generators)
    batch, n = g.shape[:-2], g.shape[-1]
    flat = g.reshape((int(np.prod(batch, dtype=np.int64)), 3, n))
    return np.ascontiguousarray(np.swapaxes(flat, -1, -2)), batch


def _entry_scale(g: NDArray[np.float64]) -> NDArray[np.float64]:
    """Largest absolute entry of each pose of ``g`` ``(..., a, b)``, 1 for a zero pose.

    Dividing by it first keeps squared lengths clear of underflow and overflow (entries of
    1e-170 or 1e170 would otherwise square to 0 or inf).
    """
    scale = np.max(np.abs(g), axis=(-2, -1), initial=0.0)
    return np.where(scale > 0.0, scale, 1.0)


def _normalise_poses(g: NDArray[np.float64]) -> NDArray[np.float64]:
    """Divide every pose of ``g`` ``(B, n, 3)`` by its largest generator length (zero: by 1)."""
    g = g / _entry_scale(g)[:, None, None]
    scale = np.max(np.linalg.norm(g, axis=-1), axis=-1, initial=0.0)  # (B,)
    return g / np.where(scale > 0.0, scale, 1.0)[:, None, None]


def _sign_or(
    x: NDArray[np.float64], fallback: NDArray[np.float64] | float, tol: float
) -> NDArray[np.float64]:
    """``sign(x)`` where ``|x| > tol``, else ``fallback`` (broadcast against ``x``)."""
    return np.where(np.abs(x) > tol, np.sign(x), fallback)


def _tied_sign(x: NDArray[np.float64], tol: NDArray[np.float64]) -> NDArray[np.float64]:
    """``sign(x)`` where ``|x| > tol``, else 0 (``tol`` broadcast against ``x``)."""
    return (x > tol).astype(np.float64) - (x < -tol)


def _sq_length(
    signs: NDArray[np.float64], g: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Vertices ``signs @ g`` ``(B, S, 3)`` and their squared lengths ``(B, S)``."""
    v = signs @ g
    return v, np.einsum("...k,...k->...", v, v)


def _pair_candidates(
    g: NDArray[np.float64], ia: NDArray[np.intp], ib: NDArray[np.intp]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Sector vertices at the corners ``p = normalize(g_a x g_b)`` of all pairs ``a < b``.

    The sign of generator ``j`` in the sector ``(s_a, s_b)`` at ``p`` is

    * ``sign(p . g_j)`` if ``|p . g_j|`` exceeds the tie tolerance (circle ``j`` does not pass
      through ``p``; see ``_TIE`` and ``_NOISE``);
    * else ``sign(u0 . g_j)`` with ``u0 = sigma (p x g_a)``, ``sigma = s_b sign((p x g_a) . g_b)``:
      ``u0`` points along circle ``a`` into the side ``s_b`` of circle ``b``, so this picks
      the cell adjacent to circle ``a`` inside the sector.  Since
      ``(p x g_a) . g_b = p . (g_a x g_b) = |g_a x g_b| > 0``, ``sigma = s_b``;
    * else (``g_j`` parallel to ``g_a``) ``s_a sign(g_a . g_j)`` (``+1`` for a zero column).

    The signs are therefore ``T + s_b F + s_a H`` with masked parts ``T, F, H`` independent of
    the sector, and so are the vertices ``V_T + s_b V_F + s_a V_H``: the four sectors cost
    three matrix products, and sign vectors are only formed for the winner.

    Parameters
    ----------
    g
        Generators scaled to ``max_j |g_j| = 1`` [-], shape ``(B, n, 3)``.
    ia, ib
        Pair indices ``a < b``, shape ``(P,)``.

    Returns
    -------
    tuple
        ``T, F, H`` each ``(B, P, n)`` in ``{-1, 0, 1}`` and the squared vertex lengths
        ``(B, P, 4)`` of the sectors ``(s_a, s_b)`` = ``(+,+), (+,-), (-,+), (-,-)``
        (``-inf`` for parallel pairs).
    """
    ga, gb = g[:, ia], g[:, ib]  # (B, P, 3)
    c = np.cross(ga, gb)
    cn = np.linalg.norm(c, axis=-1)  # (B, P)
    valid = cn > _PARALLEL
    p = c / np.where(valid, cn, 1.0)[..., None]
    na = np.linalg.norm(ga, axis=-1)  # >= |c| > 0 on valid pairs
    u = np.cross(p, ga / np.where(valid, na, 1.0)[..., None])  # unit, along circle a
    gt = np.swapaxes(g, -1, -2)  # (B, 3, n)
    dot_p = p @ gt  # (B, P, n)
    dot_u = u @ gt
    tie = (_TIE + _NOISE / np.where(valid, cn, 1.0))[..., None]  # (B, P, 1)
    # Signs with ties -> 0, by arithmetic on the comparisons: np.where on these large arrays
    # with unpredictable masks is several times slower.
    t_part = _tied_sign(dot_p, tie)
    tie1 = t_part == 0.0
    u_sign = _tied_sign(dot_u, tie)
    f_part = u_sign * tie1
    tie2 = tie1 & (u_sign == 0.0)
    along_a = _sign_or(g @ gt, 1.0, 0.0)[:, ia]  # sign(g_a . g_j), (B, P, n)
    h_part = along_a * tie2
    # Generators a and b themselves lie on their circles by construction; do not leave their
    # classification to rounding.
    q = np.arange(ia.size)
    t_part[:, q, ia] = 0.0
    f_part[:, q, ia] = 0.0
    h_part[:, q, ia] = 1.0
    t_part[:, q, ib] = 0.0
    f_part[:, q, ib] = 1.0
    h_part[:, q, ib] = 0.0
    v = (
        (t_part @ g)[:, :, None, :]
        + _SECTOR_SB[:, None] * (f_part @ g)[:, :, None, :]
        + _SECTOR_SA[:, None] * (h_part @ g)[:, :, None, :]
    )  # (B, P, 4, 3)
    length2 = np.einsum("bpck,bpck->bpc", v, v)
    length2 = np.where(valid[..., None], length2, -np.inf)
    return t_part, f_part, h_part, length2


def _exact_signs(
    g: NDArray[np.float64], ia: NDArray[np.intp], ib: NDArray[np.intp]
) -> NDArray[np.float64]:
    """Signs of the longest vertex of each pose of ``g`` ``(B, n, 3)``, shape ``(B, n)``."""
    b_count = g.shape[0]
    rows = np.arange(b_count)
    # Candidates selected by each generator direction (ties -> +1): exact for rank <= 1.
    norms = np.linalg.norm(g, axis=-1)
    unit = g / np.where(norms > 0.0, norms, 1.0)[..., None]
    direction_signs = _sign_or(unit @ np.swapaxes(g, -1, -2), 1.0, _TIE)  # (B, n, n)
    _, direction_len2 = _sq_length(direction_signs, g)
    best = np.argmax(direction_len2, axis=1)
    signs = direction_signs[rows, best]
    best_len2 = direction_len2[rows, best]
    if ia.size:
        t_part, f_part, h_part, length2 = _pair_candidates(g, ia, ib)
        flat_best = np.argmax(length2.reshape(b_count, -1), axis=1)
        pair, sector = np.divmod(flat_best, 4)
        pair_len2 = length2[rows, pair, sector]
        pair_signs = (
            t_part[rows, pair]
            + _SECTOR_SB[sector][:, None] * f_part[rows, pair]
            + _SECTOR_SA[sector][:, None] * h_part[rows, pair]
        )
        take = pair_len2 > best_len2
        signs = np.where(take[:, None], pair_signs, signs)
    return _ascend(g, signs[:, None, :], _ASCENT_ITERATIONS)[0][:, 0]


def _lower_signs(g: NDArray[np.float64], iterations: int) -> NDArray[np.float64]:
    """Ascent from the largest generator and the three axes; signs ``(B, n)``."""
    b_count = g.shape[0]
    rows = np.arange(b_count)
    largest = g[rows, np.argmax(np.linalg.norm(g, axis=-1), axis=1)]  # (B, 3), unit or zero
    starts = np.concatenate(
        [largest[:, None, :], np.broadcast_to(np.eye(3), (b_count, 3, 3))], axis=1
    )  # (B, 4, 3)
    signs = _sign_or(starts @ np.swapaxes(g, -1, -2), 1.0, _ASCENT_TIE)  # (B, 4, n)
    signs, length2 = _ascend(g, signs, iterations)
    return signs[rows, np.argmax(length2, axis=1)]


def _ascend(
    g: NDArray[np.float64], signs: NDArray[np.float64], iterations: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Monotone ascent ``w <- v / |v|``, ``s <- sign(w . g)`` (ties keep the previous sign).

    Parameters
    ----------
    g
        Scaled generators [-], shape ``(B, n, 3)``.
    signs
        Start vertices, shape ``(B, S, n)``.
    iterations
        Number of steps.

    Returns
    -------
    tuple
        Improved signs ``(B, S, n)`` and their squared vertex lengths ``(B, S)``.
    """
    gt = np.swapaxes(g, -1, -2)
    v, length2 = _sq_length(signs, g)
    for _ in range(iterations):
        norm = np.sqrt(length2)
        w = v / np.where(norm > 0.0, norm, 1.0)[..., None]
        new = _sign_or(w @ gt, signs, _ASCENT_TIE)
        new_v, new_len2 = _sq_length(new, g)
        better = new_len2 > length2
        if not np.any(better):
            break
        signs = np.where(better[..., None], new, signs)
        v = np.where(better[..., None], new_v, v)
        length2 = np.where(better, new_len2, length2)
    return signs, length2


def _result(
    g: NDArray[np.float64], signs: NDArray[np.float64], batch: tuple[int, ...]
) -> ZonotopeMax:
    """Assemble the result from the original generators ``(B, n, 3)`` and signs ``(B, n)``."""
    scale = _entry_scale(g)
    v = np.einsum("bn,bnk->bk", signs, g / scale[:, None, None])
    length = np.linalg.norm(v, axis=-1)
    direction = np.where(
        (length > 0.0)[:, None], v / np.where(length > 0.0, length, 1.0)[:, None], [1.0, 0.0, 0.0]
    )
    value = scale * length
    n = g.shape[1]
    return ZonotopeMax(
        value=value.reshape(batch),
        signs=signs.reshape((*batch, n)),
        direction=direction.reshape((*batch, 3)),
    )
