"""Proven maxima over a box of motion variables by branch and bound.

:func:`certified_maximum` (one objective) and :func:`certified_maxima` (several objectives
sharing one box tree and one bound evaluation per batch) refine the motion box until the largest
bound is within tolerance of the best value found at box midpoints.

What is proven
--------------
``bound`` is the largest upper bound over the leaves of a partition of the motion box (boxes
discarded early included, boxes dropped by the monotonicity test excepted: they hold no
maximiser), so ``max_x objective(x) <= bound`` whenever ``interval_bound`` is a valid
enclosure, whatever the incumbent, the tolerances or the iteration limit.  The incumbent
``best_value`` is a value ``point_value`` returned (or the caller's), so when ``point_value`` is
exact (or a lower bound attained at the point) ``best_value <= max_x objective(x)``, and
``converged`` means ``bound - best_value <= tol``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..progress import report
from .rounding import FloatArray

__all__ = ["CertifiedMaximum", "certified_maxima", "certified_maximum"]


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
    stop_above: ArrayLike | None = None,
    polish: Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray] | None]
    | None = None,
) -> list[CertifiedMaximum]:
    """Proven maxima of ``K`` objectives over one box, sharing the box tree.

    One tree of boxes serves all objectives: a box stays while some objective still needs it
    (its bound for that objective above that objective's incumbent plus tolerance).  Each
    iteration takes, for every unconverged objective, its boxes of largest bound (``batch``
    in all), splits each at the middle of one side (the one whose variable widens the box's
    bounds most when ``interval_bounds`` says so, else the widest relative to the original
    box), and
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
        strictly increasing (decreasing) in that variable on the whole closed box; or
        ``-> (bounds, slopes or None, spread)`` with ``spread`` ``(M, d)``, how much each
        variable widens the box's bounds (e.g. its half width times the largest slope of the
        enclosed quantities): each box is then split across the variable of largest spread
        (the smear rule), which only steers the search.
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
    stop_above
        ``(K,)``: stop an objective once its incumbent is above this value (e.g. a limit the
        search only needs to show exceeded; ``inf`` never). Its bound is then proven but may
        not be converged.
    polish
        ``(points (M, d), values (M, K)) -> (points (K, d), values (K,))`` or None: called
        with each batch's midpoints and their values, returns better points found from them
        (a local search, say) with their values, which must be attained there; they raise
        the incumbents like the midpoints'.

    Returns
    -------
    list of CertifiedMaximum
        One per objective.
    """
    lo0, hi0 = _check_box(lower, upper)
    if batch < 1 or max_boxes < 1:
        raise ValueError("batch and max_boxes must be positive")
    state = _Search(interval_bounds, point_values, lo0, hi0, n_objectives, levels, start,
                    record, polish)
    if pruned is not None:
        state.pruned = np.maximum(state.pruned, np.asarray(pruned, dtype=np.float64))
    state.seed_incumbents(best_values, best_points)
    tolerance = _tolerance_rule(reference, relative_tolerance, absolute_tolerance, state.k)
    stop = None if stop_above is None else np.asarray(stop_above, dtype=np.float64)

    import time

    deadline = None if max_seconds is None else time.perf_counter() + max_seconds
    while True:
        report("proof", boxes=state.processed)
        tol = tolerance(state.inc)
        state.level = state.inc + tol
        # Discard, per objective, the boxes whose bound is within tolerance of the incumbent.
        done = state.ub <= (state.inc + tol)[None, :]
        if stop is not None:
            done |= (state.inc > stop)[None, :]
        state.retire(state.alive & done)
        active = np.flatnonzero(np.any(state.alive, axis=0))
        if active.size == 0 or state.processed + 2 > max_boxes:
            break
        if deadline is not None and time.perf_counter() > deadline:
            break
        state.split(state.select(active, batch, max_boxes))
    return state.results(tolerance(state.inc))


def _tolerance_rule(reference: float | ArrayLike | None, relative_tolerance: float,
                    absolute_tolerance: float, k: int) -> Callable[[FloatArray], FloatArray]:
    """``incumbents (K,) -> tolerances (K,)`` of :func:`certified_maxima` [objective units]."""
    ref = None if reference is None else np.broadcast_to(np.asarray(reference, float), (k,))
    rel = float(relative_tolerance)
    absolute = float(absolute_tolerance)

    def tolerance(incumbent: FloatArray) -> FloatArray:
        scale = ref if ref is not None else np.maximum(incumbent, 0.0)
        return rel * scale + absolute

    return tolerance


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
        polish: Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray] | None]
        | None = None,
    ) -> None:
        self.interval_bounds = interval_bounds
        self.polish = polish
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
        self.spread = np.empty((0, d))
        self.alive = np.empty((0, k), dtype=bool)
        self.pruned = np.full(k, -np.inf)
        self.inc = np.full(k, -np.inf)
        self.inc_point = np.tile(0.5 * lo0 + 0.5 * hi0, (k, 1))
        m = start_lo.shape[0]
        self.add(start_lo, start_hi, np.full((m, k), np.inf), np.ones((m, k), bool), first)

    def seed_incumbents(self, best_values: ArrayLike | None,
                        best_points: ArrayLike | None) -> None:
        """Raise the incumbents to the caller's values (at its points, else the midpoint)."""
        if best_values is None:
            return
        k, d = self.k, self.lo0.size
        given = np.asarray(best_values, dtype=np.float64).reshape(k)
        points = (
            np.asarray(best_points, dtype=np.float64).reshape(k, d)
            if best_points is not None
            else np.tile(0.5 * self.lo0 + 0.5 * self.hi0, (k, 1))
        )
        better = given > self.inc
        self.inc = np.where(better, given, self.inc)
        self.inc_point[better] = points[better]

    def select(self, active: NDArray[np.intp], batch: int, max_boxes: int) -> NDArray[np.intp]:
        """The boxes to split: per unconverged objective in ``active``, its boxes of largest
        bound, ``batch`` in all and no more than ``max_boxes`` leaves room for."""
        per = max(1, batch // active.size)
        chosen = []
        for obj in active:
            score = np.where(self.alive[:, obj], self.ub[:, obj], -np.inf)
            m = min(per, int(np.count_nonzero(self.alive[:, obj])))
            top = np.argpartition(-score, m - 1)[:m] if m < score.size else np.arange(score.size)
            chosen.append(top[self.alive[top, obj]])
        sel = np.unique(np.concatenate(chosen))
        room = (max_boxes - self.processed) // 2
        if sel.size > room:
            order = np.argsort(-np.max(np.where(self.alive[sel], self.ub[sel], -np.inf), axis=1))
            sel = sel[order[:room]]
        return sel

    def split(self, sel: NDArray[np.intp]) -> None:
        """Split each box of ``sel`` in two across the variable of largest spread (where the
        bounds gave one), else along its widest side relative to the original box, and bound
        the children; a box that cannot be split is retired as a final leaf."""
        width0 = self.hi0 - self.lo0
        splittable = width0 > 0
        d = self.lo0.size
        plo, phi = self.lo[sel], self.hi[sel]
        middle = 0.5 * plo + 0.5 * phi
        # A side can be cut when its middle lies strictly inside (not at the float resolution).
        can_cut = splittable & (middle > plo) & (middle < phi)
        rel_width = np.where(can_cut, (phi - plo) / np.where(splittable, width0, 1.0), 0.0)
        rows = np.arange(sel.size)
        if d:
            axis = np.argmax(rel_width, axis=1)
            spread = np.where(can_cut, self.spread[sel], -1.0)
            steered = np.max(spread, axis=1) > 0  # no spread known (or all nil): the widest
            axis[steered] = np.argmax(spread[steered], axis=1)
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
            leaves = np.zeros(self.lo.shape[0], dtype=bool)
            leaves[sel[final]] = True
            self.retire(self.alive & leaves[:, None], compact=False)
            sel, plo, phi, axis, cut = (
                sel[~final],
                plo[~final],
                phi[~final],
                axis[~final],
                cut[~final],
            )
            rows = np.arange(sel.size)
            if sel.size == 0:
                return
        left_hi = phi.copy()
        left_hi[rows, axis] = cut
        right_lo = plo.copy()
        right_lo[rows, axis] = cut
        alive_sel, ub_sel = self.alive[sel], self.ub[sel]
        self.remove(sel)
        self.add(
            np.concatenate([plo, right_lo]),
            np.concatenate([left_hi, phi]),
            np.concatenate([ub_sel, ub_sel]),
            np.concatenate([alive_sel, alive_sel]),
        )

    def results(self, tol: FloatArray) -> list[CertifiedMaximum]:
        """The proven maxima, ``tol`` the final tolerances; the boxes left go to the record."""
        remaining = np.max(np.where(self.alive, self.ub, -np.inf), axis=0, initial=-np.inf)
        bound = np.maximum(np.maximum(self.pruned, remaining), self.inc)
        self.record_boxes(self.lo, self.hi, self.ub)
        return [
            CertifiedMaximum(
                bound=float(bound[i]),
                best_value=float(self.inc[i]),
                best_point=self.inc_point[i].copy(),
                boxes=self.processed,
                converged=bool(bound[i] - self.inc[i] <= tol[i]),
                tolerance=float(tol[i]),
            )
            for i in range(self.k)
        ]

    def _call_bounds(
        self, lo: FloatArray, hi: FloatArray, k: int | None
    ) -> tuple[FloatArray, NDArray[np.int8] | None, FloatArray]:
        if self.levels:
            level = self.level if self.level is not None else np.full(int(k or 1), -np.inf)
            out = self.interval_bounds(lo, hi, level)
        else:
            out = self.interval_bounds(lo, hi)
        slopes = spread = None
        if isinstance(out, tuple):
            out, slopes, spread = out if len(out) == 3 else (*out, None)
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
        spread = np.zeros(lo.shape) if spread is None else np.nan_to_num(
            np.asarray(spread, dtype=np.float64).reshape(lo.shape), nan=0.0, posinf=_BIG)
        return _clean_bounds(ub), slopes, spread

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
            self.spread = self.spread[keep]

    def remove(self, index: NDArray[np.intp]) -> None:
        """Remove boxes (their children replace them)."""
        rest = np.ones(self.lo.shape[0], dtype=bool)
        rest[index] = False
        self.lo, self.hi = self.lo[rest], self.hi[rest]
        self.ub, self.alive = self.ub[rest], self.alive[rest]
        self.spread = self.spread[rest]

    def add(
        self,
        lo: FloatArray,
        hi: FloatArray,
        parent_ub: FloatArray,
        alive: NDArray[np.bool_],
        bounded: tuple[FloatArray, NDArray[np.int8] | None, FloatArray] | None = None,
    ) -> None:
        """Bound new boxes, raise the incumbents at their midpoints, apply monotonicity
        (dropping boxes or replacing them by faces, which are bounded in turn), store them."""
        # Each round's faces are thin in one more variable, so d + 1 rounds exhaust them.
        for _ in range(lo.shape[1] + 1):
            if lo.shape[0] == 0:
                return
            ub, slopes, spread = (bounded if bounded is not None
                                  else self._call_bounds(lo, hi, self.k))
            bounded = None
            ub = np.minimum(ub, parent_ub)  # a parent's bound also holds on its children
            self._raise_incumbents(lo, hi, ub)
            if slopes is None:
                self._store(lo, hi, ub, alive, spread)
                return
            thick = (hi > lo)[:, None, :]
            up = (slopes > 0) & thick & alive[:, :, None]
            down = (slopes < 0) & thick & alive[:, :, None]
            inside = (up & (hi < self.hi0)[:, None, :]) | (down & (lo > self.lo0)[:, None, :])
            drop = np.any(inside, axis=2)
            face = ~drop & np.any(up | down, axis=2)
            self._store(lo, hi, ub, alive & ~drop & ~face, spread)
            m_idx, k_idx = np.nonzero(face)
            # Faces on the boundary of the motion box, each for its own objective.
            f_up, f_down = up[m_idx, k_idx], down[m_idx, k_idx]
            f_lo = np.where(f_up, hi[m_idx], lo[m_idx])
            f_hi = np.where(f_down, lo[m_idx], hi[m_idx])
            f_alive = np.zeros((m_idx.size, self.k), dtype=bool)
            f_alive[np.arange(m_idx.size), k_idx] = True
            lo, hi, parent_ub, alive = f_lo, f_hi, ub[m_idx], f_alive
        self._store(lo, hi, parent_ub, alive, np.zeros(lo.shape))  # not reached

    def _store(
        self, lo: FloatArray, hi: FloatArray, ub: FloatArray, alive: NDArray[np.bool_],
        spread: FloatArray,
    ) -> None:
        keep = np.any(alive, axis=1)
        if not np.all(keep):
            self.record_boxes(lo[~keep], hi[~keep], ub[~keep])
        if np.any(keep):
            self.lo = np.concatenate([self.lo, lo[keep]])
            self.hi = np.concatenate([self.hi, hi[keep]])
            self.ub = np.concatenate([self.ub, ub[keep]])
            self.spread = np.concatenate([self.spread, spread[keep]])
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
        self._offer(mids[best], values[best, np.arange(self.k)])
        if self.polish is not None and (found := self.polish(mids, values)) is not None:
            self._offer(*found)

    def _offer(self, points: FloatArray, values: FloatArray) -> None:
        """Raise the incumbents to ``values`` ``(K,)`` attained at ``points`` ``(K, d)``."""
        values = np.where(np.isnan(values), -np.inf, values)
        better = values > self.inc
        self.inc = np.where(better, values, self.inc)
        self.inc_point[better] = points[better]


#: Stands for an infinite spread (a variable whose enclosures are unbounded goes first).
_BIG = 1e300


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
