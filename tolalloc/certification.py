"""Proven worst cases over the continuous workspace, for a problem's components.

:mod:`tolalloc.certify` gives the branch and bound and the interval bounds; this module applies
them to a problem: for each result line of ``analyze`` or ``allocate`` it proves an upper bound
(``bound``) of the component's worst case over the whole workspace box, not just the samples.

What is proven
--------------
For every pose in the box of motion ranges, the exact first-order worst case (``sum_j |J_ij|
t_j``; for a vector component the largest length over the deviation box; for rss the root sum
square) is at most ``bound``. The bound comes from interval evaluation of the CasADi expression
graph of the Jacobian (rounded outward) on the leaves of a branch-and-bound partition of the
box, with the mean-value (centred) form where the functions are smooth. A motion variable is
left out of a component's partition only when the interval enclosure of the derivative of the
component's rows with respect to it is exactly zero over the whole box (a proof that the
component does not depend on it). The search stops when the bound is within 1 % of the limit
(of the value, without a limit) above the best value found; a bound then above the limit while
the best value is below it is searched further, until it is below the limit. A box budget keeps
it finite, and the bound is proven whatever the budget.

What is shared
--------------
Work that does not depend on the tolerances is kept on the error model for later proofs (the
exchange's next rounds, a study's next cases): the interval enclosures box by box
(:class:`CachedEnclosure`), the cover of boxes the last proof of a block left behind with bounds
that carry over to other tolerances (:class:`_Cover`), and the proofs themselves
(:func:`_reusable`). None of it changes what is proven.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errormodel import (
    Component,
    ErrorModel,
    motion_box,
    nominal_vector,
    poses_to_points,
    remember,
)
from .problem import Problem

RELATIVE_TOLERANCE = 0.01  #: Bound within 1 % (of the limit, else of the value) of the best.
MAX_BOXES = 60_000  #: Box budget per group of components.
#: No time budget: the results must not depend on the load of the machine.
MAX_SECONDS: float | None = None
#: Memory for the interval enclosures kept per model for later proofs (all box trees). [bytes]
ENCLOSURE_CACHE_BYTES = 256e6
MAX_PROOFS = 4096  #: Proofs remembered per model (see ``_reusable``).
#: A worst case closer than this (relative) to its limit is not searched further for a bound
#: below the limit: the finest direction grid leaves 3e-5 above the maximum of a flat set (a
#: line's angle), so such a search would only spend the box budget.
MIN_MARGIN = 4e-5
#: Blocks of at most this many motion variables get the second-order (Taylor) remainder: its
#: Hessian has ``d (d + 1) / 2`` blocks, which beyond 4 variables cost more per box than the
#: tighter bounds save (the flagship's 4-variable axis proof: 9.4k boxes instead of 29.5k; the
#: six-joint arm's 6-variable proofs, limited by the box budget, only got slower).
SECOND_ORDER_MAX_VARIABLES = 4
MAX_COVER_BYTES = 64e6  #: Largest cover kept per group of components (see ``_Cover``). [bytes]


@dataclass
class Violation:
    """A pose found by the proof where a requirement's worst case exceeds its limit."""

    requirement: int
    pose: NDArray  #: Motion-variable pose. [mm, rad]
    value: float  #: Worst case there. [mm or rad]


class CachedEnclosure:
    """Centred enclosures of one Jacobian block over boxes, remembered box by box.

    An enclosure depends on the box and the block's function only, not on the tolerances, and
    the branch and bound always cuts a box the same way (at the middle of its widest side), so
    the proofs of later tolerance vectors (the exchange's next rounds, a study's next cases)
    meet the same boxes again: they are evaluated once, and kept with their
    :class:`~tolalloc.certify.CentredParts` (midpoints and radii, also independent of the
    tolerances). The values returned are the very arrays an evaluation gives, so the proofs do
    not depend on what is cached. Boxes stop being added when the shared ``budget`` (a
    one-element list of free bytes) is used up.
    """

    _FIELDS = ("box_lower", "box_upper", "radius", "smooth")
    _PARTS = ("a", "remainder", "gm", "g_rad", "ok")

    def __init__(self, enclosure: Any, budget: list[float],
                 vector_rows: Sequence[tuple[int, ...]] = ()) -> None:
        self.enclosure = enclosure
        self.budget = budget
        self.vector_rows = [tuple(rows) for rows in vector_rows]
        self.index: dict[bytes, int] = {}
        self.store: dict[str, NDArray] = {}
        self.size = 0
        self.hits = 0
        self.misses = 0

    def _lookup(self, lower: NDArray, upper: NDArray) -> tuple[list[bytes], NDArray]:
        """The boxes' keys (one bytes object each) and their rows in the store (-1: not kept)."""
        both = np.ascontiguousarray(np.concatenate([lower, upper], axis=1), dtype=np.float64)
        keys: list[bytes] = both.view(
            np.dtype((np.void, both.shape[1] * 8))).ravel().tolist()  # type: ignore[assignment]
        return keys, np.array([self.index.get(k, -1) for k in keys], dtype=np.intp)

    def _columns(self, enclosure: Any) -> dict[str, NDArray]:
        out = {name: getattr(enclosure, name) for name in self._FIELDS}
        out.update({name: getattr(enclosure.parts, name) for name in self._PARTS})
        for k, rows in enumerate(self.vector_rows):
            for part, values in zip(("frame", "defect", "circle"), enclosure.parts.frames[rows],
                                    strict=True):
                out[f"{part}{k}"] = values
        return out

    def centred(self, lower: NDArray, upper: NDArray) -> Any:
        from .certify import CentredEnclosure, CentredParts, with_parts

        lower = np.ascontiguousarray(lower, dtype=np.float64)
        upper = np.ascontiguousarray(upper, dtype=np.float64)
        keys, where = self._lookup(lower, upper)
        missing = np.flatnonzero(where < 0)
        self.hits += len(keys) - missing.size
        self.misses += missing.size
        fresh = None
        if missing.size:
            evaluated = self.enclosure.centred(lower[missing], upper[missing])
            if evaluated.smooth is None:
                evaluated = CentredEnclosure(**{**evaluated.__dict__,
                                                "smooth": np.ones(missing.size, dtype=bool)})
            fresh = with_parts(evaluated, self.vector_rows)
            columns = self._columns(fresh)
            per_box = sum(values[:1].nbytes for values in columns.values())
            room = int(min(missing.size, self.budget[0] // per_box))
            if room > 0:
                self._append(columns, missing[:room], keys, where, room)
                self.budget[0] -= room * per_box
            if missing.size == len(keys):
                return fresh
        out = {}
        for name in self.store:
            values = self.store[name][np.maximum(where, 0)]
            if fresh is not None:
                values[missing] = columns[name]
            out[name] = values
        frames = {rows: (out[f"frame{k}"], out[f"defect{k}"], out[f"circle{k}"])
                  for k, rows in enumerate(self.vector_rows)}
        parts = CentredParts(**{name: out.pop(name) for name in self._PARTS}, frames=frames)
        return CentredEnclosure(out["box_lower"], out["box_upper"], None, None, None, None,
                                out["radius"], out["smooth"], parts)

    def natural(self, lower: NDArray, upper: NDArray, chunk: int = 4096) -> tuple[NDArray, NDArray]:
        """Natural enclosures ``(N, R, n)`` of the boxes: kept ones from the store, the
        others evaluated (without the gradient), ``chunk`` boxes at a time."""
        _, where = self._lookup(lower, upper)
        shape = (lower.shape[0], self.enclosure.n_rows, self.enclosure.n_tol)
        box_lower, box_upper = np.empty(shape), np.empty(shape)
        kept = where >= 0
        if np.any(kept):
            box_lower[kept] = self.store["box_lower"][where[kept]]
            box_upper[kept] = self.store["box_upper"][where[kept]]
        missing = np.flatnonzero(~kept)
        for start in range(0, missing.size, chunk):
            rows = missing[start:start + chunk]
            box_lower[rows], box_upper[rows] = self.enclosure.natural(lower[rows], upper[rows])
        return box_lower, box_upper

    def _append(self, columns: dict[str, NDArray], rows: NDArray, keys: list[bytes],
                where: NDArray, room: int) -> None:
        first = self.size
        for name, values in columns.items():
            values = values[:room]
            stored = self.store.get(name)
            if stored is None or stored.shape[0] < first + room:
                capacity = max(2 * (first + room), 1024)
                grown = np.empty((capacity, *values.shape[1:]), dtype=values.dtype)
                if stored is not None:
                    grown[:first] = stored[:first]
                self.store[name] = stored = grown
            stored[first:first + room] = values
        for offset, row in enumerate(rows):
            self.index[keys[row]] = first + offset
            where[row] = first + offset
        self.size = first + room


@dataclass
class _Cover:
    """The boxes a proof left behind, to start the next proof of the same block from.

    The boxes cover the workspace box; ``bounds`` ``(L, K)`` are proven bounds of each target
    on each box under the tolerances ``weights`` ``(n,)``, and ``terms`` ``(L, K, n)`` give for
    each box, target and column a bound ``h_j`` with ``M(dt) <= sum_j dt_j h_j`` for every
    ``dt >= 0``, ``M`` the target's worst case over the box.

    Carried over to other tolerances ``t'``: ``M`` is non-decreasing, positively homogeneous
    and subadditive in the tolerances (a maximum over the box of a norm of ``J diag(t)``), so
    for every ``lambda >= 0``, since ``t' <= lambda t + max(t' - lambda t, 0)``,
    ``M(t') <= lambda M(t) + M(max(t' - lambda t, 0)) <= lambda bound + sum_j max(t'_j -
    lambda t_j, 0) h_j``; the smallest over ``lambda`` in ``{0} U {t'_j / t_j}`` (where the
    piecewise linear function of ``lambda`` can have its minimum) is taken.
    """

    lower: NDArray
    upper: NDArray
    bounds: NDArray
    terms: NDArray
    weights: NDArray
    #: Boxes the last proof afresh of the block took: a warm start with more boxes to search
    #: again than this is not worth it.
    fresh_boxes: int = 0

    @property
    def nbytes(self) -> int:
        return int(self.lower.nbytes + self.upper.nbytes + self.bounds.nbytes
                   + self.terms.nbytes)

    @classmethod
    def build(cls, enclosure: CachedEnclosure, local: Sequence[Sequence[int]],
              targets: Sequence[tuple[Component, str]], weights: NDArray, lower: NDArray,
              upper: NDArray, bounds: NDArray, *, fresh_boxes: int) -> _Cover:
        box_lower, box_upper = enclosure.natural(lower, upper)
        magnitude = np.maximum(np.abs(box_lower), np.abs(box_upper))
        terms = np.empty((lower.shape[0], len(targets), weights.size))
        for k, ((component, method), rows) in enumerate(zip(targets, local, strict=True)):
            if method != "rss" and not component.is_vector:
                terms[:, k] = magnitude[:, rows[0]]
            else:  # a column's length bounds its share of a vector or of a root sum square
                terms[:, k] = np.sqrt(np.sum(magnitude[:, rows] ** 2, axis=1)) * (1 + 1e-12)
        terms = np.where(np.isnan(terms), np.inf, terms)
        return cls(lower, upper, bounds, terms, weights.copy(), fresh_boxes)

    def carried(self, weights: NDArray) -> NDArray:
        """Proven bounds ``(L, K)`` under other tolerances ``weights``."""
        eps = float(np.finfo(np.float64).eps)
        n = weights.size
        ratios = np.divide(weights, self.weights, out=np.zeros(n), where=self.weights > 0)
        lambdas = np.unique(np.concatenate([[0.0], ratios[self.weights > 0]]))
        excess = np.maximum(weights[None, :] - lambdas[:, None] * self.weights[None, :], 0.0)
        with np.errstate(invalid="ignore"):  # inf terms times a zero excess
            increments = np.einsum("lkj,mj->lkm", self.terms, excess)
        increments = np.where(np.isnan(increments), np.inf, increments)
        total = self.bounds[:, :, None] * lambdas[None, None, :] + increments
        return np.min(total, axis=2) * (1 + (n + 6) * eps) + 1e-300

    def subset(self, keep: NDArray, bounds: NDArray, weights: NDArray) -> _Cover:
        """The boxes ``keep`` with their bounds under ``weights``."""
        return _Cover(self.lower[keep], self.upper[keep], bounds, self.terms[keep],
                      weights.copy(), self.fresh_boxes)

    def join(self, other: _Cover) -> _Cover:
        """Both covers' boxes (bounds under the same tolerances)."""
        return _Cover(np.concatenate([self.lower, other.lower]),
                      np.concatenate([self.upper, other.upper]),
                      np.concatenate([self.bounds, other.bounds]),
                      np.concatenate([self.terms, other.terms]), other.weights,
                      other.fresh_boxes)


def _rows_function(model: ErrorModel, rows: Sequence[int], columns: Sequence[int]) -> Any:
    """CasADi function x -> vec(J[rows, columns]) (column-major), dense."""
    import casadi as ca

    block = model._jacobian_sx[list(rows), list(columns)]
    return ca.Function("rows", [model._x], [ca.densify(ca.vec(block))])


def proven_dependencies(
    problem: Problem, model: ErrorModel, function: Any
) -> tuple[int, ...]:
    """Motion variables (positions in the motion list) a Jacobian block may depend on.

    A variable is dropped only if the interval enclosure of the block's derivative with
    respect to it is exactly zero over the whole workspace box.
    """
    import casadi as ca

    from .intervals import IntervalFunction

    lower, upper = motion_box(problem)
    motion = list(model.motion)
    x = model._x
    entries = function(x)
    candidates = [k for k, i in enumerate(motion) if ca.depends_on(entries, x[i])]
    if not candidates:
        return ()
    gradient = ca.jacobian(entries, ca.vertcat(*[x[motion[k]] for k in candidates]))
    enclosure = IntervalFunction(ca.Function("gradient", [x], [ca.densify(ca.vec(gradient))]))
    low = nominal_vector(problem)
    high = low.copy()
    low[motion] = lower
    high[motion] = upper
    g_lo, g_hi = enclosure(low[None, :], high[None, :])
    per_variable = (np.abs(g_lo) + np.abs(g_hi)).reshape(len(candidates), -1)
    return tuple(k for k, row in zip(candidates, per_variable, strict=True) if np.any(row != 0))


def _block_key(problem: Problem, rows: Sequence[int], columns: Sequence[int]) -> tuple[Any, ...]:
    """What a block's enclosures depend on besides the model: rows, columns, the nominal
    values of the fixed parameters and the workspace box."""
    lower, upper = motion_box(problem)
    return (tuple(rows), tuple(columns), nominal_vector(problem).tobytes(), lower.tobytes(),
            upper.tobytes())


def _block(
    problem: Problem, model: ErrorModel, rows: Sequence[int], columns: Sequence[int]
) -> tuple[list[int], CachedEnclosure | None]:
    """The motion variables a Jacobian block depends on and its (cached) enclosure.

    Kept on the model for every later proof of the same block, nominal values and workspace
    box (the enclosures do not depend on the tolerances).
    """
    from . import certify
    from .intervals import restrict_inputs

    nominal = nominal_vector(problem)
    key = ("certification", *_block_key(problem, rows, columns))
    cached = model.derived.get(key)
    if cached is None:
        function = _rows_function(model, rows, columns)
        dependencies = list(proven_dependencies(problem, model, function))
        enclosure = None
        if dependencies:
            motion = list(model.motion)
            restricted = restrict_inputs(function, [motion[k] for k in dependencies], nominal)
            # One memory budget for all the blocks of the model.
            budget = model.derived.setdefault(("certification", "budget"),
                                              [ENCLOSURE_CACHE_BYTES])
            # The vector components inside the block (their planar frames are kept too).
            vector_rows = [tuple(rows.index(r) for r in c.rows) for c in model.components
                           if c.is_vector and set(c.rows) <= set(rows)]
            enclosure = CachedEnclosure(
                certify.JacobianEnclosure(
                    restricted, len(columns),
                    second_order=len(dependencies) <= SECOND_ORDER_MAX_VARIABLES),
                budget, vector_rows)
        cached = model.derived[key] = (dependencies, enclosure)
    return cached


def certify_results(
    problem: Problem,
    model: ErrorModel,
    tolerances: NDArray,
    results: Sequence[Any],
    *,
    relative_tolerance: float = RELATIVE_TOLERANCE,
    max_boxes: int = MAX_BOXES,
) -> list[Violation]:
    """Set ``bound`` on every result line; return the requirement violations the proof found.

    The lines of one output share one branch-and-bound tree (one interval evaluation of the
    output's Jacobian rows per box serves all its components).

    Parameters
    ----------
    results
        :class:`~tolalloc.analysis.ComponentResult` lines (their ``worst_case`` and ``at`` are
        the sampled maximum, used as the incumbent).
    tolerances
        Tolerance of each toleranced parameter. [mm, rad]
    """
    tolerances = np.asarray(tolerances, dtype=float)
    by_output: dict[str, list[Any]] = {}
    for result in results:
        by_output.setdefault(result.component.output, []).append(result)
    violations: list[Violation] = []
    for lines in by_output.values():
        targets = list(dict.fromkeys((r.component, r.method) for r in lines))
        incumbent: dict[tuple[Component, str], tuple[float, NDArray]] = {}
        for r in lines:
            key = (r.component, r.method)
            if key not in incumbent or r.worst_case > incumbent[key][0]:
                incumbent[key] = (r.worst_case, np.asarray(r.at, dtype=float))
        limits: dict[tuple[Component, str], float] = {}
        for r in lines:
            if r.limit is not None:
                key = (r.component, r.method)
                limits[key] = min(limits.get(key, np.inf), r.limit)
        proofs: dict[Any, Any] = model.derived.setdefault(("certification", "proofs"), {})
        key = _proof_key(problem, tolerances, targets, incumbent, relative_tolerance, max_boxes)
        if _reusable(proofs.get(key), limits, relative_tolerance):
            found = {t: (b, pose.copy(), v) for t, (b, pose, v) in proofs[key].items()}
        else:
            found = _certify_output(problem, model, tolerances, targets, incumbent, limits,
                                    relative_tolerance, max_boxes)
            remember(proofs, key, {t: (b, pose.copy(), v) for t, (b, pose, v) in found.items()},
                     MAX_PROOFS)
        for r in lines:
            bound, best_pose, best_value = found[(r.component, r.method)]
            r.bound = bound
            if best_value > r.worst_case:
                # The proof found a larger value than the search: that is the worst case.
                r.worst_case = best_value
                r.at = best_pose
            if r.requirement is not None and r.limit is not None and best_value > r.limit * (
                1 + 1e-9
            ):
                violations.append(Violation(r.requirement, best_pose, best_value))
    return violations


def _proof_key(
    problem: Problem,
    tolerances: NDArray,
    targets: Sequence[tuple[Component, str]],
    incumbent: dict[tuple[Component, str], tuple[float, NDArray]],
    relative_tolerance: float,
    max_boxes: int,
) -> tuple[Any, ...]:
    """What a proof depends on besides the model and the limits: the tolerances, the block
    (nominal values, workspace box), the incumbents from the search and the stopping rule."""
    lower, upper = motion_box(problem)
    return ("proof", tuple((c.output, c.name, m) for c, m in targets), tolerances.tobytes(),
            nominal_vector(problem).tobytes(), lower.tobytes(), upper.tobytes(),
            tuple((incumbent[t][0], incumbent[t][1].tobytes()) for t in targets),
            relative_tolerance, max_boxes)


def _reusable(
    found: dict[tuple[Component, str], tuple[float, NDArray, float]] | None,
    limits: dict[tuple[Component, str], float],
    relative_tolerance: float,
) -> bool:
    """Whether an earlier proof of the same inputs (the exchange's next round, another case of
    a study with the same tolerances and another limit) serves under the present limits: it
    meets the stopping rule (its bound within ``relative_tolerance`` of the limit above the
    best value) and proves every limit."""
    return found is not None and all(
        bound - value <= relative_tolerance * limits.get(t, max(value, 1e-300))
        and (t not in limits or bound <= limits[t])
        for t, (bound, _, value) in found.items()
    )


def _certify_output(
    problem: Problem,
    model: ErrorModel,
    tolerances: NDArray,
    targets: Sequence[tuple[Component, str]],
    incumbent: dict[tuple[Component, str], tuple[float, NDArray]],
    limits: dict[tuple[Component, str], float],
    relative_tolerance: float,
    max_boxes: int,
) -> dict[tuple[Component, str], tuple[float, NDArray, float]]:
    """Proven bounds of several components of one output, sharing one box tree."""
    from . import certify
    from .analysis import component_values

    rows = sorted({r for component, _ in targets for r in component.rows})
    columns = sorted({int(c) for component, _ in targets
                      for c in model.component_columns(component)})
    out: dict[tuple[Component, str], tuple[float, NDArray, float]] = {}
    if not columns:
        for target in targets:
            out[target] = (0.0, incumbent[target][1], 0.0)
        return out
    lower, upper = motion_box(problem)
    nominal_pose = np.array([p.value for p in problem.motion_parameters])
    weights = tolerances[columns]
    dependencies, enclosure = _block(problem, model, rows, columns)
    if not dependencies:
        # The rows are proven constant over the workspace: the value anywhere is the maximum
        # (inflated by a few ulps for the round-off of its evaluation).
        jacobian = model.jacobian(poses_to_points(problem, nominal_pose[None, :]))
        for component, method in targets:
            value = float(component_values(model, jacobian, tolerances, [component], method,
                                           exact=True)[0, 0])
            out[(component, method)] = (value * (1 + 1e-12), nominal_pose.copy(), value)
        return out
    assert enclosure is not None
    local = [[rows.index(r) for r in component.rows] for component, _ in targets]

    def interval_bounds(box_lower: NDArray, box_upper: NDArray, levels: NDArray) -> NDArray:
        bounds = np.empty((box_lower.shape[0], len(targets)))
        centred = enclosure.centred(box_lower, box_upper)
        for k, ((component, method), local_rows) in enumerate(zip(targets, local, strict=True)):
            if method == "rss":
                j_lo, j_hi = centred.box_lower, centred.box_upper
                magnitude = np.maximum(np.abs(j_lo[:, local_rows]),
                                       np.abs(j_hi[:, local_rows])) * weights
                squares = np.sum(magnitude * magnitude, axis=(1, 2)) * (1 + 1e-12)
                bounds[:, k] = np.sqrt(squares) * (1 + 1e-12)
            elif component.is_vector:
                bounds[:, k] = certify.vector_worst_case_bounds_centred(
                    centred, weights, local_rows, enough=levels[k])
            else:
                bounds[:, k] = certify.scalar_worst_case_bounds_centred(centred, weights,
                                                                        local_rows)[:, 0]
        return bounds

    def point_values(points: NDArray) -> NDArray:
        # Lower bounds attained at the points are enough to raise the incumbents (a vertex of
        # the deviation box found by ascent is a genuine value).
        poses = np.repeat(nominal_pose[None, :], points.shape[0], axis=0)
        poses[:, dependencies] = points
        jacobian = model.jacobian(poses_to_points(problem, poses))
        values = np.empty((points.shape[0], len(targets)))
        for k, (component, method) in enumerate(targets):
            values[:, k] = component_values(model, jacobian, tolerances, [component], method,
                                            exact=False)[:, 0]
        return values

    best_values = np.array([incumbent[t][0] for t in targets])
    best_points = np.array([incumbent[t][1][dependencies] for t in targets]).reshape(
        len(targets), len(dependencies))
    references = np.array([limits.get(t, max(incumbent[t][0], 1e-300)) for t in targets])
    cover_key = ("cover", *_block_key(problem, rows, columns),
                 tuple((c.output, c.name, m) for c, m in targets))

    def search(tolerances: NDArray, values: NDArray, points: NDArray, *,
               keep: bool = True) -> list[Any]:
        """Branch and bound to ``tolerances`` (per target, absolute) above ``values``.

        Warm-started from the cover left by the last proof of this block (see :class:`_Cover`)
        when that looks cheaper than starting afresh: its boxes whose bounds, carried over to
        these weights, are below their level need no new interval evaluation; only the others
        are searched again. ``keep``: leave this search's cover for the next proof (not for
        the tighter searches towards a limit, whose fine boxes would only slow the next one).
        """
        stored: _Cover | None = model.derived.get(cover_key)
        levels = values + tolerances
        start = pruned = kept = None
        if stored is not None:
            carried = stored.carried(weights)
            done = np.all(carried <= levels[None, :], axis=1)
            if np.all(done):
                if keep:
                    model.derived[cover_key] = stored.subset(done, carried, weights)
                bound = np.maximum(carried.max(axis=0), values)
                return [certify.CertifiedMaximum(
                    bound=float(bound[k]), best_value=float(values[k]),
                    best_point=points[k].copy(), boxes=0,
                    converged=bool(bound[k] - values[k] <= tolerances[k]),
                    tolerance=float(tolerances[k])) for k in range(len(targets))]
            if np.count_nonzero(~done) < stored.fresh_boxes:
                kept = stored.subset(done, carried[done], weights)
                start = (stored.lower[~done], stored.upper[~done])
                pruned = np.max(carried[done], axis=0, initial=-np.inf)

        def run(start: Any, pruned: Any) -> tuple[list[Any], list[Any]]:
            record: list[tuple[NDArray, NDArray, NDArray]] = []
            result = certify.certified_maxima(
                interval_bounds, point_values, lower[dependencies], upper[dependencies],
                n_objectives=len(targets), best_values=values, best_points=points,
                relative_tolerance=1.0, reference=tolerances, max_boxes=max_boxes,
                max_seconds=MAX_SECONDS, levels=True, start=start, pruned=pruned,
                record=record)
            return result, record

        result, record = run(start, pruned)
        fresh = start is None
        if not fresh and not all(r.converged for r in result):
            # The warm start spent the budget: the proof afresh is what the user is owed.
            result, record = run(None, None)
            fresh, kept = True, None
        if keep and record:
            new = _Cover.build(enclosure, local, targets, weights,
                               *(np.concatenate([r[i] for r in record]) for i in range(3)),
                               fresh_boxes=result[0].boxes if fresh else
                               stored.fresh_boxes if stored is not None else 0)
            cover = new if kept is None else kept.join(new)
            if cover.nbytes <= MAX_COVER_BYTES:
                model.derived[cover_key] = cover
            else:
                model.derived.pop(cover_key, None)
        return result

    found = search(relative_tolerance * references, best_values, best_points)
    # A bound above its limit while the best value is below it: search again until the bound
    # is below the limit (every box whose bound is below the limit is retired).
    retry = [k for k, t in enumerate(targets) if t in limits and found[k].converged
             and found[k].best_value <= limits[t] < found[k].bound
             and (limits[t] - found[k].best_value) / limits[t] > MIN_MARGIN]
    bounds = [float(f.bound) for f in found]
    if retry:
        tolerance = relative_tolerance * references
        for k in retry:
            tolerance[k] = (limits[targets[k]] - found[k].best_value) * (1 - 1e-6)
        again = search(tolerance, np.array([f.best_value for f in found]),
                       np.array([f.best_point for f in found]).reshape(
                           len(targets), len(dependencies)), keep=False)
        for k in retry:
            bounds[k] = min(bounds[k], float(again[k].bound))
            if again[k].best_value > found[k].best_value:
                found[k] = again[k]
    for k, target in enumerate(targets):
        pose = np.array(incumbent[target][1], dtype=float, copy=True)
        pose[dependencies] = found[k].best_point
        out[target] = (bounds[k], pose, float(found[k].best_value))
    return out
