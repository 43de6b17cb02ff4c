"""Proven worst cases over the continuous workspace, for the targets of an error model.

:mod:`tolalloc.proof` gives the branch and bound and the interval bounds; this module applies
them to a mechanism's error model: for each line of ``analyze`` or ``allocate`` it proves an
upper bound (``bound``) of the target's worst case over the whole workspace box, not just the
samples.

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
Work that does not depend on the tolerances is kept per error model for later proofs (the
exchange's next rounds, a study's next cases; :func:`proof_cache`): the interval enclosures box
by box (:class:`CachedEnclosure`), the cover of boxes the last proof of a block left behind with
bounds that carry over to other tolerances (:class:`Cover`), and the proofs themselves. None of
it changes what is proven.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .caches import BoundedTable, ByteBudget, PerModel
from .errormodel import ErrorModel, WorkspaceBox
from .limits import meets, violation_level
from .measures import Target, component_values
from .progress import report
from .proof import (
    CentredEnclosure,
    CentredParts,
    CertifiedMaximum,
    IntervalFunction,
    JacobianEnclosure,
    certified_maxima,
    restrict_inputs,
    scalar_worst_case_bounds,
    scalar_worst_case_bounds_centred,
    vector_worst_case_bounds_centred,
    vector_worst_case_bounds_refined,
    with_parts,
)
from .proof.lifting import lift_angles
from .proof.native import start_compiling
from .proof.polygons import PolygonEnclosure, choose_pieces, polygon_excess
from .proof.reach import RotationStage, rotation_error_bounds
from .serial import invariant_motion, rotation_component, rotation_stages
from .workspace import maximise_on_box

__all__ = [
    "MAX_BOXES",
    "PROOF_METHODS",
    "RELATIVE_TOLERANCE",
    "CachedEnclosure",
    "Certification",
    "Cover",
    "ProofCache",
    "ProofLine",
    "ProvenLine",
    "Violation",
    "block_enclosure",
    "certify",
    "converged",
    "forget_proofs",
    "prepare_proofs",
    "proof_cache",
]

RELATIVE_TOLERANCE = 0.01  #: Bound within 1 % (of the limit, else of the value) of the best.
MAX_BOXES = 60_000  #: Box budget per group of components.
#: No time budget: the results must not depend on the load of the machine.
MAX_SECONDS: float | None = None
#: Memory for the interval enclosures kept per model for later proofs (all box trees). [bytes]
ENCLOSURE_CACHE_BYTES = 256e6
MAX_PROOFS = 4096  #: Proofs remembered per model.
MAX_BLOCKS = 256  #: Jacobian blocks (with their enclosures) remembered per model.
MAX_COVERS = 256  #: Covers remembered per model.
#: A worst case closer than this (relative) to its limit is not searched further for a bound
#: below the limit: the finest direction grid leaves 3e-5 above the maximum of a flat set (a
#: line's angle), so such a search would only spend the box budget.
MIN_MARGIN = 4e-5
#: Blocks of at most this many motion variables get the second-order (Taylor) remainder: its
#: Hessian has ``d (d + 1) / 2`` blocks, which beyond 4 variables cost more per box than the
#: tighter bounds save (the flagship's 4-variable axis proof: 9.4k boxes instead of 29.5k; the
#: six-joint arm's 6-variable proofs, limited by the box budget, only got slower).
SECOND_ORDER_MAX_VARIABLES = 4
EPS = float(np.finfo(np.float64).eps)
#: Blocks of at most this many motion variables are bounded at polygon vertices when they are
#: multiaffine (``3^d`` vertex combinations per box at least).
POLYGON_MAX_VARIABLES = 7
#: Boxes a search bounds by the centred forms alone before it also takes polygon vertices:
#: the easy proofs (a few hundred boxes) end before, at the cost they had.
POLYGON_AFTER_BOXES = 2048
#: Share of the room a box's polygons may add to its bound as estimated excess: of the
#: search's room between the best value and the level, or, when larger, of the room between
#: the box's centre value and the level. Their sub-arcs are chosen for it
#: (:func:`~tolalloc.proof.polygons.choose_pieces`), since finer polygons cost fewer vertices
#: than splitting the box for the same excess; a search towards a limit with little room gets
#: finer polygons near the top.
POLYGON_SHARE = 0.5
#: Polygon vertex combinations times the block's columns one search may bound (a vertex costs
#: about 0.2 us per column: 2.5 million vertices of the six-joint arm's 24 columns take about
#: 12 s, what its baseline's proof to 1 % needs); beyond, its boxes get the centred interval
#: forms alone, which cost far less per box and converge more slowly on wide boxes, so that
#: the proof's time stays bounded (a seven-axis arm's whole workspace would take hours of
#: vertices).
POLYGON_WORK_BUDGET = 60_000_000
#: A search that bounds polygon vertices polishes its best midpoints of every batch (per
#: target, this many) by a pattern search of this many iterations, first steps a
#: ``1 / (POLISH_GRID - 1)`` of the box: better incumbents retire more boxes, and a violation
#: is found sooner.
POLISH_STARTS = 4
POLISH_ITERATIONS = 25
POLISH_GRID = 9
#: Batches a search polishes at most: the first ones after its vertices start, which find
#: what the workspace search missed (polishing every batch took the 111-parameter arm's
#: allocation from 125 s to 600 s).
POLISH_BATCHES = 4
#: Threads that bound polygon vertices at most (one per CPU up to this; see
#: :func:`proof_threads`).
POLYGON_THREADS = 8
#: Largest number of polygon vertex combinations per box.
POLYGON_MAX_VERTICES = 4096
MAX_COVER_BYTES = 64e6  #: Largest cover kept per group of components (see :class:`Cover`). [bytes]
#: Share of the room between the best value and the stopping level that the reachable-set
#: bound may spend on its polygons (the rest absorbs the gap between the best value found and
#: the true maximum).
REACH_SHARE = 0.8


# --- what the proofs take and give ---------------------------------------------------------------


@dataclass(frozen=True)
class ProofLine:
    """One line to prove: a target, the search's best value and pose, and its limit.

    Attributes
    ----------
    target
        The component and method.
    worst_case
        Largest value the search found (attained at ``at``). [mm or rad]
    at
        Its pose (motion variables). [mm, rad]
    limit
        The requirement's limit, or None for a line without one. [mm or rad]
    requirement
        Index of the requirement, or None.
    """

    target: Target
    worst_case: float
    at: NDArray
    limit: float | None = None
    requirement: int | None = None


@dataclass(frozen=True)
class ProvenLine:
    """What the proof of a line gives.

    Attributes
    ----------
    bound
        Proven upper bound of the worst case over the whole workspace box. [mm or rad]
    worst_case
        The largest value known: the search's, or a larger one the proof found. [mm or rad]
    at
        A pose attaining ``worst_case``. [mm, rad]
    """

    bound: float
    worst_case: float
    at: NDArray
    boxes: int = 0  #: Boxes the branch and bound evaluated (0 for the other methods).
    method: str = ""  #: How it was proven: one of :data:`PROOF_METHODS`.


#: How a bound is proven: reachable-set propagation, branch and bound over the workspace box,
#: rows proven constant, nothing to prove (no toleranced parameter moves the component), or an
#: earlier proof of the same inputs reused.
PROOF_METHODS = ("reachable set", "branch and bound", "constant", "none", "reused")


class _Found(NamedTuple):
    """A target's proof: bound, best pose and best value, boxes, method."""

    bound: float
    pose: NDArray
    value: float
    boxes: int
    method: str

    def copy(self, method: str | None = None) -> _Found:
        return self._replace(pose=self.pose.copy(), method=method or self.method)


@dataclass(frozen=True)
class Violation:
    """A pose found by the proof where a requirement's worst case exceeds its limit."""

    requirement: int
    pose: NDArray  #: Motion-variable pose. [mm, rad]
    value: float  #: Worst case there. [mm or rad]


@dataclass(frozen=True)
class Certification:
    """Result of :func:`certify`: one :class:`ProvenLine` per line, and the violations found."""

    lines: list[ProvenLine]
    violations: list[Violation]


# --- what is kept per model ----------------------------------------------------------------------


@dataclass(frozen=True)
class CoverKey:
    """What a cover belongs to: a Jacobian block over a workspace, and its targets."""

    rows: tuple[int, ...]
    columns: tuple[int, ...]
    box: tuple[bytes, ...]
    targets: tuple[Target, ...]


@dataclass
class ProofCache:
    """What the proofs of one error model keep for later proofs (every table bounded)."""

    #: Per block ``(rows, columns, box)``: the motion variables it depends on and its enclosure.
    blocks: BoundedTable[Any, tuple[list[int], CachedEnclosure | None]] = field(
        default_factory=lambda: BoundedTable(MAX_BLOCKS))
    proofs: BoundedTable[Any, dict[Target, _Found]] = field(
        default_factory=lambda: BoundedTable(MAX_PROOFS))
    covers: BoundedTable[CoverKey, Cover] = field(
        default_factory=lambda: BoundedTable(MAX_COVERS))
    #: Memory left for the enclosures of every block.
    budget: ByteBudget = field(default_factory=lambda: ByteBudget(ENCLOSURE_CACHE_BYTES))
    #: Proofs made (not reused) so far.
    proofs_made: int = 0
    #: The blocks (cover keys) whose proofs needed polygon vertices: hard, so that a proof of
    #: one whose limit lies within the stopping rule's room aims at the limit at once, and
    #: starts afresh rather than from the last proof's boxes (see :meth:`_OutputProof._search`).
    vertex_blocks: BoundedTable[CoverKey, bool] = field(
        default_factory=lambda: BoundedTable(MAX_COVERS))


_CACHES: PerModel[ProofCache] = PerModel(ProofCache)


def proof_cache(model: ErrorModel) -> ProofCache:
    """What the proofs of ``model`` keep for later proofs."""
    return _CACHES.of(model)


def forget_proofs(model: ErrorModel) -> None:
    """Drop everything kept for the proofs of ``model`` (the next proof starts afresh)."""
    _CACHES.forget(model)


# --- the enclosures of a block -------------------------------------------------------------------


class CachedEnclosure:
    """Centred enclosures of one Jacobian block over boxes, remembered box by box.

    An enclosure depends on the box and the block's function only, not on the tolerances, and
    the branch and bound always cuts a box the same way (at the middle of its widest side), so
    the proofs of later tolerance vectors (the exchange's next rounds, a study's next cases)
    meet the same boxes again: they are evaluated once, and kept with their
    :class:`~tolalloc.proof.CentredParts` (midpoints and radii, also independent of the
    tolerances). The values returned are the very arrays an evaluation gives, so the proofs do
    not depend on what is cached. Boxes stop being added when the shared ``budget`` is used
    up.
    """

    _FIELDS = ("box_lower", "box_upper", "radius", "smooth")
    _PARTS = ("a", "remainder", "gm", "g_rad", "ok")

    def __init__(self, enclosure: JacobianEnclosure, budget: ByteBudget,
                 vector_rows: Sequence[tuple[int, ...]] = (), *,
                 restricted: Any = None) -> None:
        self.enclosure = enclosure
        self._restricted = restricted  # the block's function of its motion variables
        self._polygons: PolygonEnclosure | None = None
        self.budget = budget
        self.vector_rows = [tuple(rows) for rows in vector_rows]
        self.index: dict[bytes, int] = {}
        self.store: dict[str, NDArray] = {}
        self.size = 0
        self.hits = 0
        self.misses = 0

    @property
    def polygons(self) -> PolygonEnclosure | None:
        """The block's enclosures at polygon vertices, when it is multiaffine in its lifted
        motion variables (:func:`~tolalloc.proof.lifting.lift_angles`), else None; made when
        first asked for (most proofs never need them)."""
        if self._restricted is not None:
            self._polygons = polygon_enclosure(self._restricted)
            self._restricted = None
        return self._polygons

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

    def centred(self, lower: NDArray, upper: NDArray) -> CentredEnclosure:
        """Centred enclosures of the boxes ``(N, d)`` with their parts: kept ones from the
        store, the others evaluated (and kept while the budget lasts)."""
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
            room = int(min(missing.size, self.budget.free // per_box))
            if room > 0:
                self._append(columns, missing[:room], keys, where, room)
                self.budget.free -= room * per_box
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
class Cover:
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
              targets: Sequence[Target], weights: NDArray, lower: NDArray,
              upper: NDArray, bounds: NDArray, *, fresh_boxes: int) -> Cover:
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

    def subset(self, keep: NDArray, bounds: NDArray, weights: NDArray) -> Cover:
        """The boxes ``keep`` with their bounds under ``weights``."""
        return Cover(self.lower[keep], self.upper[keep], bounds, self.terms[keep],
                      weights.copy(), self.fresh_boxes)

    def join(self, other: Cover) -> Cover:
        """Both covers' boxes (bounds under the same tolerances)."""
        return Cover(np.concatenate([self.lower, other.lower]),
                      np.concatenate([self.upper, other.upper]),
                      np.concatenate([self.bounds, other.bounds]),
                      np.concatenate([self.terms, other.terms]), other.weights,
                      other.fresh_boxes)




def prepare_proofs() -> None:
    """Start, in the background, what this process's first proof needs and can have made
    beforehand: the compiled interval rules (:func:`tolalloc.proof.native.start_compiling`),
    so that compiling them overlaps the search and the allocation."""
    start_compiling()


def proven_dependencies(model: ErrorModel, box: WorkspaceBox, function: Any) -> tuple[int, ...]:
    """Motion variables (positions in the motion list) a Jacobian block may depend on.

    A variable is dropped only if its range is a single value or the interval enclosure of the
    block's derivative with respect to it is exactly zero over the whole workspace box.

    Parameters
    ----------
    function
        CasADi function ``x (n,) -> entries`` of the full parameter vector
        (:meth:`ErrorModel.block_function`).
    """
    import casadi as ca

    motion = list(box.motion)
    x = ca.SX.sym("x", box.nominal.size)
    entries = function(x)
    candidates = [k for k, i in enumerate(motion)
                  if box.upper[k] > box.lower[k] and ca.depends_on(entries, x[i])]
    if not candidates:
        return ()
    gradient = ca.jacobian(entries, ca.vertcat(*[x[motion[k]] for k in candidates]))
    enclosure = IntervalFunction(ca.Function("gradient", [x], [ca.densify(ca.vec(gradient))]))
    low = box.nominal.copy()
    high = low.copy()
    low[motion] = box.lower
    high[motion] = box.upper
    g_lo, g_hi = enclosure(low[None, :], high[None, :])
    per_variable = (np.abs(g_lo) + np.abs(g_hi)).reshape(len(candidates), -1)
    return tuple(k for k, row in zip(candidates, per_variable, strict=True) if np.any(row != 0))


def polygon_enclosure(restricted: Any) -> PolygonEnclosure | None:
    """The polygon-vertex enclosures of a Jacobian block (a function of its motion
    variables), when it is proven multiaffine in their lifted inputs and has few enough
    variables for the vertex combinations (:data:`POLYGON_MAX_VARIABLES`); else None."""
    if int(restricted.numel_in(0)) > POLYGON_MAX_VARIABLES:
        return None
    lifted = lift_angles(restricted)
    return None if lifted is None else PolygonEnclosure(lifted)


def block_enclosure(
    model: ErrorModel, box: WorkspaceBox, rows: Sequence[int], columns: Sequence[int]
) -> tuple[list[int], CachedEnclosure | None]:
    """The motion variables a Jacobian block depends on, and its (cached) enclosure.

    Kept per model for every later proof of the same block and workspace (the enclosures do
    not depend on the tolerances); None when the block depends on no motion variable.

    Parameters
    ----------
    rows, columns
        The block: error rows and toleranced parameters (positions in the model).
    """
    cache = proof_cache(model)
    key = (tuple(rows), tuple(columns), box.key)
    found = cache.blocks.get(key)
    if found is None:
        function = model.block_function(rows, columns)
        dependencies = list(proven_dependencies(model, box, function))
        enclosure = None
        if dependencies:
            motion = list(box.motion)
            restricted = restrict_inputs(function, [motion[k] for k in dependencies], box.nominal)
            # The vector components inside the block (their planar frames are kept too).
            vector_rows = [tuple(rows.index(r) for r in c.rows) for c in model.components
                           if c.is_vector and set(c.rows) <= set(rows)]
            enclosure = CachedEnclosure(
                JacobianEnclosure(restricted, len(columns),
                                  second_order=len(dependencies) <= SECOND_ORDER_MAX_VARIABLES),
                cache.budget, vector_rows, restricted=restricted)
        found = (dependencies, enclosure)
        cache.blocks.put(key, found)
    return found


# --- proving -------------------------------------------------------------------------------------


def certify(
    model: ErrorModel,
    box: WorkspaceBox,
    tolerances: NDArray,
    lines: Sequence[ProofLine],
    *,
    relative_tolerance: float = RELATIVE_TOLERANCE,
    max_boxes: int = MAX_BOXES,
    stop_at_violation: bool = False,
) -> Certification:
    """Prove an upper bound of every line's worst case over the whole workspace box.

    The lines of one output share one branch-and-bound tree (one interval evaluation of the
    output's Jacobian rows per box serves all its components). A proof of the same inputs made
    before (the exchange's earlier round, a study's earlier case) is reused when it meets the
    stopping rule and proves every limit of these lines.

    Parameters
    ----------
    model, box
        The error model and the workspace.
    tolerances
        Tolerance of each toleranced parameter. [mm, rad]
    lines
        What to prove, with the search's best values as incumbents.
    relative_tolerance
        Stop when the bound is within this share of the larger of the limit and the best
        value found (of the value, without a limit) above that value. [-]
    max_boxes
        Box budget per output.
    stop_at_violation
        Stop a line's search once it has found a value beyond the line's limit (what an
        allocation needs to add that pose and allocate again): its bound is still proven,
        but may not be converged (and a proof that is not is never reused).

    Returns
    -------
    Certification
        One proven line per line, in order, and the requirement violations the proof found.
    """
    tolerances = np.asarray(tolerances, dtype=float)
    by_output: dict[str, list[int]] = {}
    for k, line in enumerate(lines):
        by_output.setdefault(line.target.component.output, []).append(k)
    cache = proof_cache(model)
    proven: list[ProvenLine | None] = [None] * len(lines)
    violations: list[Violation] = []
    for members in by_output.values():
        report("proof", output=lines[members[0]].target.component.output)
        group = [lines[k] for k in members]
        targets = list(dict.fromkeys(Target(*line.target) for line in group))
        incumbent: dict[Target, tuple[float, NDArray]] = {}
        limits: dict[Target, float] = {}
        for line in group:
            target = Target(*line.target)
            if target not in incumbent or line.worst_case > incumbent[target][0]:
                incumbent[target] = (line.worst_case, np.asarray(line.at, dtype=float))
            if line.limit is not None:
                limits[target] = min(limits.get(target, np.inf), line.limit)
        key = _proof_key(box, tolerances, targets, incumbent, relative_tolerance, max_boxes)
        kept = cache.proofs.get(key)
        if kept is not None and _reusable(kept, limits, relative_tolerance):
            found = {t: f.copy("reused") for t, f in kept.items()}
        else:
            found = _prove(model, box, tolerances, targets, incumbent, limits,
                           relative_tolerance, max_boxes, stop_at_violation)
            cache.proofs_made += 1
            cache.proofs.put(key, {t: f.copy() for t, f in found.items()})
        for k, line in zip(members, group, strict=True):
            bound, best_pose, best_value, boxes, method = found[Target(*line.target)]
            larger = best_value > line.worst_case  # the proof found a larger value
            proven[k] = ProvenLine(bound, best_value if larger else line.worst_case,
                                   best_pose if larger else np.asarray(line.at, dtype=float),
                                   boxes, method)
            if line.requirement is not None and line.limit is not None and not meets(
                    best_value, line.limit):
                violations.append(Violation(line.requirement, best_pose, best_value))
    return Certification([p for p in proven if p is not None], violations)


def _prove(model: ErrorModel, box: WorkspaceBox, tolerances: NDArray, targets: list[Target],
           incumbent: dict[Target, tuple[float, NDArray]], limits: dict[Target, float],
           relative_tolerance: float, max_boxes: int, stop_at_violation: bool = False
           ) -> dict[Target, _Found]:
    """Proven bound, best pose and best value of every target of one output: by the
    reachable-set propagation where it applies and meets the stopping rule, by the branch and
    bound for the others."""
    found, loose = _reach(model, box, tolerances, targets, incumbent, limits,
                          relative_tolerance)
    groups: dict[tuple[int, ...], list[Target]] = {}
    for target in targets:
        if target not in found:
            groups.setdefault(invariant_motion(model, box, target.component), []).append(target)
    for fixed, group in groups.items():
        # The variables the group's values do not depend on are held at one value.
        found |= _OutputProof(model, box.fixing(fixed), tolerances, group, incumbent, limits,
                              relative_tolerance, max_boxes, stop_at_violation).run()
    # A propagation that missed the stopping rule still proved its bound: the tighter wins.
    for target, candidate in loose.items():
        if candidate.bound < found[target].bound:
            found[target] = found[target]._replace(
                bound=max(candidate.bound, found[target].value), boxes=0, method="reachable set")
    return found


def _reach(model: ErrorModel, box: WorkspaceBox, tolerances: NDArray, targets: list[Target],
           incumbent: dict[Target, tuple[float, NDArray]], limits: dict[Target, float],
           relative_tolerance: float) -> tuple[dict[Target, _Found], dict[Target, _Found]]:
    """The rotation errors of a serial chain (:mod:`tolalloc.proof.reach`), bounded over the
    whole workspace at once: the targets whose bound meets the stopping rule (within the
    tolerance of the best value found, or below the limit), and the tightest bounds of the
    others. The coordinates' propagation bounds the norm too; where it needs more points than
    allowed, the norm is propagated alone (in the order with fewer polygon stages)."""
    reads = {t: how for t in targets if t.method == "worst-case"
             and (how := rotation_component(model, t.component)) is not None}
    if not reads:
        return {}, {}
    stages = rotation_stages(model, box, tolerances, targets[0].component.output)
    rooms = {t: relative_tolerance * _reference(incumbent[t][0], limits.get(t)) for t in reads}
    aimed = {t: _room_below_limit(incumbent[t][0], limits.get(t), rooms[t]) for t in reads}
    loose: dict[Target, _Found] = {}
    coordinates = any(how != "norm" for how in reads.values())
    found = _reach_pass(stages, reads, incumbent, limits, (aimed, rooms), coordinates, loose)
    norms = {t: how for t, how in reads.items()
             if how == "norm" and t not in found and t not in loose}
    if coordinates and norms:
        found |= _reach_pass(stages, norms, incumbent, limits, (aimed, rooms), False, loose)
    return found, {t: candidate for t, candidate in loose.items() if t not in found}


def _reach_pass(stages: list[RotationStage], reads: dict[Target, str],
                incumbent: dict[Target, tuple[float, NDArray]], limits: dict[Target, float],
                rooms: tuple[dict[Target, float], dict[Target, float]], coordinates: bool,
                loose: dict[Target, _Found]) -> dict[Target, _Found]:
    """:func:`_reach_group` with the rooms aimed below the limits, then, for the targets that
    needed more polygon pieces than the points allow, with the stopping rule's rooms."""
    aimed, standard = rooms
    found = _reach_group(stages, reads, incumbent, limits, aimed, coordinates, loose)
    rest = {t: how for t, how in reads.items() if t not in found and aimed[t] < standard[t]}
    if rest:
        found |= _reach_group(stages, rest, incumbent, limits, standard, coordinates, loose)
    return found


def _room_below_limit(best: float, limit: float | None, room: float) -> float:
    """The room a bound may take above the best value: the stopping rule's ``room``, or less
    when the limit lies inside it, so that the bound proves the limit (as the branch and
    bound's second search does, down to :data:`MIN_MARGIN`). [mm or rad]"""
    if limit is None or not best < limit < best + room or (limit - best) / limit <= MIN_MARGIN:
        return room
    return limit - best


def _reach_group(stages: list[RotationStage], reads: dict[Target, str],
                 incumbent: dict[Target, tuple[float, NDArray]], limits: dict[Target, float],
                 rooms: dict[Target, float], coordinates: bool,
                 loose: dict[Target, _Found]) -> dict[Target, _Found]:
    """The targets (the norm alone, or with coordinates) from one propagation with the
    smallest room; a bound that misses its room goes to ``loose`` (the tightest of each).

    When a bound misses its room only because the best value found lies below the true
    maximum (the bound less the polygons' excess, a value the relaxation may reach, is already
    above it), the propagation is made once more with the budget that is left.
    """
    least = min(rooms[t] for t in reads)
    budget = REACH_SHARE * least
    found: dict[Target, _Found] = {}
    for _ in range(2):
        reach = rotation_error_bounds(stages, budget, coordinates=coordinates)
        if reach is None:
            return found
        shortfall = 0.0
        for target, how in reads.items():
            best, pose = incumbent[target]
            value = reach.norm if how == "norm" else reach.coordinates["xyz".index(how)]
            bound = max(value, best)
            proven = _Found(bound, np.asarray(pose, dtype=float).copy(), float(best), 0,
                            "reachable set")
            if bound - best <= rooms[target] or (target in limits and bound <= limits[target]):
                found[target] = proven
            else:
                shortfall = max(shortfall, value - reach.excess - best)
                if target not in loose or bound < loose[target].bound:
                    loose[target] = proven
        missing = [t for t in reads if t not in found]
        budget = REACH_SHARE * (min(rooms[t] for t in missing) - shortfall) if missing else 0.0
        if budget <= 0.1 * REACH_SHARE * least:
            return found  # too little is left: the branch and bound takes the rest
        reads = {t: reads[t] for t in missing}
    return found


def converged(bound: float, best: float, limit: float | None,
              relative_tolerance: float = RELATIVE_TOLERANCE) -> bool:
    """Whether a proof met its stopping rule: ``bound`` within ``relative_tolerance`` of the
    larger of the limit and the best value found above that value.

    Parameters
    ----------
    bound
        The proven upper bound. [mm or rad]
    best
        The largest value found (a genuine value). [mm or rad]
    limit
        The requirement's limit, or None. [mm or rad]
    relative_tolerance
        The stopping rule's share. [-]
    """
    return bound - best <= relative_tolerance * _reference(best, limit)


def _reference(best: float, limit: float | None) -> float:
    """What the stopping rule's relative tolerance is a share of: the larger of the limit and
    the best value found (the value alone without a limit). [mm or rad]"""
    return max(limit if limit is not None else 0.0, best, 1e-300)


def _proof_key(
    box: WorkspaceBox,
    tolerances: NDArray,
    targets: Sequence[Target],
    incumbent: dict[Target, tuple[float, NDArray]],
    relative_tolerance: float,
    max_boxes: int,
) -> tuple[Any, ...]:
    """What a proof depends on besides the model and the limits: the tolerances, the block
    (nominal values, workspace box), the incumbents from the search and the stopping rule."""
    return (tuple(targets), tolerances.tobytes(), box.key,
            tuple((incumbent[t][0], incumbent[t][1].tobytes()) for t in targets),
            relative_tolerance, max_boxes)


def _reusable(
    found: dict[Target, _Found],
    limits: dict[Target, float],
    relative_tolerance: float,
) -> bool:
    """Whether an earlier proof of the same inputs (the exchange's next round, another case of
    a study with the same tolerances and another limit) serves under the present limits: it
    meets the stopping rule (its bound within ``relative_tolerance`` of the reference above
    the best value, see :func:`_reference`) and proves every limit."""
    return all(
        converged(bound, value, limits.get(t), relative_tolerance)
        and (t not in limits or bound <= limits[t])
        for t, (bound, _, value, _, _) in found.items()
    )


_WORKERS: list[ThreadPoolExecutor] = []


def proof_threads() -> int:
    """Threads that bound polygon vertices: ``TOLALLOC_THREADS`` when it is a positive
    integer, else one per CPU this process may run on, at most :data:`POLYGON_THREADS`."""
    given = os.environ.get("TOLALLOC_THREADS", "").strip()
    if given.isdigit() and int(given) >= 1:
        return min(int(given), 64)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(POLYGON_THREADS, cpus or 1))


def _workers() -> ThreadPoolExecutor:
    """The threads that bound polygon vertices (:func:`proof_threads`), made on first use."""
    if not _WORKERS:
        _WORKERS.append(ThreadPoolExecutor(max_workers=proof_threads(),
                                           thread_name_prefix="tolalloc-vertices"))
    return _WORKERS[0]


def _rss_bounds(magnitude: NDArray, weights: NDArray) -> NDArray:
    """Proven bounds ``(N,)`` of a root sum square from bounds ``(N, rows, n)`` of the
    magnitudes of its sensitivities and the tolerances ``weights`` ``(n,)``, rounded up."""
    terms = magnitude * weights
    return np.sqrt(np.sum(terms * terms, axis=(1, 2)) * (1 + 1e-12)) * (1 + 1e-12)


class _OutputProof:
    """The proof of several targets of one output, sharing one box tree.

    Everything the proof needs is set once here: the Jacobian block of the targets' rows and
    columns, the motion variables it depends on, its cached enclosure, the weights (the
    tolerances of the block's columns), the incumbents and the limits.
    """

    def __init__(self, model: ErrorModel, box: WorkspaceBox, tolerances: NDArray,
                 targets: Sequence[Target], incumbent: dict[Target, tuple[float, NDArray]],
                 limits: dict[Target, float], relative_tolerance: float,
                 max_boxes: int, stop_at_violation: bool = False) -> None:
        self.model, self.box, self.tolerances = model, box, tolerances
        self.targets = list(targets)
        self.incumbent, self.limits = incumbent, limits
        self.relative_tolerance, self.max_boxes = relative_tolerance, max_boxes
        self.rows = sorted({r for target in self.targets for r in target.component.rows})
        self.columns = sorted({int(c) for target in self.targets
                               for c in model.component_columns(target.component)})
        self.weights = tolerances[self.columns]
        self.dependencies: list[int] = []
        self.enclosure: CachedEnclosure | None = None
        if self.columns:
            self.dependencies, self.enclosure = block_enclosure(model, box, self.rows,
                                                                self.columns)
        self.local = [[self.rows.index(r) for r in t.component.rows] for t in self.targets]
        self.references = np.array([_reference(incumbent[t][0], limits.get(t))
                                    for t in self.targets])
        self.cover_key = CoverKey(tuple(self.rows), tuple(self.columns), box.key,
                                  tuple(self.targets))
        self.cache = proof_cache(model)
        #: Polygon vertex combinations bounded so far (see :data:`POLYGON_WORK_BUDGET`), and
        #: boxes (see :data:`POLYGON_AFTER_BOXES`).
        #: Per target, the value beyond which its search stops (see :func:`certify`).
        self.stop_above = np.array([violation_level(limits[t])
                                    if stop_at_violation and t in limits else np.inf
                                    for t in self.targets])
        self.vertices = self.boxes = 0
        self.polishes = 0  #: Batches polished so far (see :data:`POLISH_BATCHES`).
        #: The present search's rooms above the best values (per target). [output unit]
        self.rooms = np.zeros(len(self.targets))

    # -- the two callbacks of the branch and bound -------------------------------------------

    def interval_bounds(self, box_lower: NDArray, box_upper: NDArray,
                        levels: NDArray) -> tuple[NDArray, None, NDArray]:
        """Proven bounds ``(N, K)`` of every target over each box, and the spread ``(N, d)``
        of each motion variable: its half width times the weighted slopes of the block's
        entries, ``r_i sum_rj t_j max|dJ_rj/dq_i|``, the first-order share of the bounds'
        excess that splitting across it halves (the smear rule).

        Where the block has polygon-vertex enclosures and the proof's budget for them is not
        spent, the boxes whose centred bounds do not retire them get the polygon bounds too
        (the smaller of the two holds) and their spread is the polygons' estimated excess."""
        bounds, slopes, spread = self._centred_bounds(box_lower, box_upper, levels)
        self.boxes += box_lower.shape[0]
        left = POLYGON_WORK_BUDGET // max(len(self.columns), 1) - self.vertices
        if self.boxes <= POLYGON_AFTER_BOXES or left <= 0:
            return bounds, slopes, spread
        assert self.enclosure is not None
        polygons = self.enclosure.polygons
        if polygons is None:
            return bounds, slopes, spread
        open_boxes = np.flatnonzero(np.any(bounds > levels[None, :], axis=1))
        if open_boxes.size:
            taken, found, excess = self._polygon_bounds(polygons, box_lower[open_boxes],
                                                        box_upper[open_boxes], levels, left)
            chosen = open_boxes[taken]
            bounds[chosen] = np.minimum(bounds[chosen], found)
            spread[chosen] = excess
        return bounds, slopes, spread

    def _centred_bounds(self, box_lower: NDArray, box_upper: NDArray,
                        levels: NDArray) -> tuple[NDArray, None, NDArray]:
        """:meth:`interval_bounds` by the centred (and Taylor) forms alone."""
        assert self.enclosure is not None
        bounds = np.empty((box_lower.shape[0], len(self.targets)))
        centred = self.enclosure.centred(box_lower, box_upper)
        parts = centred.parts
        assert parts is not None
        spread = np.einsum("brjd,j->bd", np.abs(parts.gm) + parts.g_rad,
                           self.weights) * centred.radius
        for k, (target, local_rows) in enumerate(zip(self.targets, self.local, strict=True)):
            if target.method == "rss":
                bounds[:, k] = _rss_bounds(np.maximum(np.abs(centred.box_lower[:, local_rows]),
                                                      np.abs(centred.box_upper[:, local_rows])),
                                           self.weights)
            elif target.component.is_vector:
                bounds[:, k] = vector_worst_case_bounds_centred(
                    centred, self.weights, local_rows, enough=levels[k])
            else:
                bounds[:, k] = scalar_worst_case_bounds_centred(centred, self.weights,
                                                                local_rows)[:, 0]
        return bounds, None, spread

    def _polygon_bounds(self, polygons: PolygonEnclosure, box_lower: NDArray,
                        box_upper: NDArray, levels: NDArray, budget: int
                        ) -> tuple[NDArray, NDArray, NDArray]:
        """The boxes taken ``(N',)`` (the first ones whose vertex combinations fit in
        ``budget``; the rest keep their centred bounds, so that one call of many boxes cannot
        overrun the proof's budget), their proven bounds ``(N', K)``: the largest, over each
        box's polygon vertex combinations (:mod:`tolalloc.proof.polygons`), of the natural
        bounds at the vertex enclosures; and their spread ``(N', d)``, each angle's
        estimated share of the excess."""
        width = box_upper - box_lower
        turning, centre = polygons.turning_sizes(box_lower, box_upper, self.weights,
                                                 list(range(len(self.rows))), len(self.rows))
        finite = np.isfinite(levels)
        level = levels[finite].min() if finite.any() else 0.0
        room = self.rooms[finite].min() if finite.any() else 0.0
        allowed = np.full(box_lower.shape[0], POLYGON_SHARE * room)
        if len(self.targets) == 1 and self.targets[0].component.is_vector:
            # Room below the level: what the box's polygons may add (half of it; the rest
            # for the rise of the value away from the centre).
            allowed = np.maximum(allowed, POLYGON_SHARE * (level - centre))
        pieces = choose_pieces(width, turning, allowed, POLYGON_MAX_VERTICES)
        counts = polygons.vertex_count(box_lower, box_upper, pieces)
        taken = np.flatnonzero(np.cumsum(counts) <= budget)
        if taken.size < counts.size:
            box_lower, box_upper = box_lower[taken], box_upper[taken]
            width, pieces, turning = width[taken], pieces[taken], turning[taken]
        self.vertices += int(counts[taken].sum())
        bounds = np.full((taken.size, len(self.targets)), -np.inf)
        if not taken.size:
            return taken, bounds, width
        def chunk(work: tuple[NDArray, NDArray]) -> tuple[NDArray, list[NDArray]]:
            owner, j_mid, j_rad = polygons.enclose(box_lower, box_upper, *work)
            return owner, self._vertex_bounds(j_mid, j_rad, levels)

        # The chunks are independent and their kernels release the interpreter's lock.
        for owner, values in _workers().map(chunk, polygons.chunks(box_lower, box_upper,
                                                                   pieces)):
            for k, value in enumerate(values):
                np.maximum.at(bounds[:, k], owner, value)
        return taken, bounds, polygon_excess(width, pieces, turning)

    def _vertex_bounds(self, j_mid: NDArray, j_rad: NDArray, levels: NDArray
                       ) -> list[NDArray]:
        """Proven bounds ``(V,)`` of each target at vertex enclosures ``J_mid``, ``J_rad``."""
        magnitude = np.empty(0)
        if any(t.method == "rss" or not t.component.is_vector for t in self.targets):
            # |J| <= |mid| + rad, rounded up: all the scalar and rss bounds need.
            with np.errstate(invalid="ignore"):
                magnitude = (np.abs(j_mid) + j_rad) * (1.0 + 2 * EPS)
            magnitude = np.where(np.isnan(magnitude), np.inf, magnitude)
        out = []
        for k, (target, local_rows) in enumerate(zip(self.targets, self.local, strict=True)):
            if target.method == "rss":  # vec order: (vertices, columns, rows)
                size = magnitude.reshape(magnitude.shape[0], -1, len(self.rows))
                out.append(_rss_bounds(size[:, :, local_rows].transpose(0, 2, 1),
                                       self.weights))
            elif target.component.is_vector:
                out.append(vector_worst_case_bounds_refined(j_mid, j_rad, self.weights,
                                                            local_rows, enough=levels[k]))
            else:
                out.append(scalar_worst_case_bounds(-magnitude, magnitude, self.weights,
                                                    local_rows)[:, 0])
        return out

    def point_values(self, points: NDArray) -> NDArray:
        """Values ``(N, K)`` at points of the dependencies' sub-box: lower bounds attained
        there are enough to raise the incumbents (a vertex found by ascent is a genuine
        value)."""
        poses = np.repeat(self.box.nominal_pose[None, :], points.shape[0], axis=0)
        poses[:, self.dependencies] = points
        jacobian = self.model.jacobian(self.box.points(poses))
        values = np.empty((points.shape[0], len(self.targets)))
        for k, target in enumerate(self.targets):
            values[:, k] = component_values(self.model, jacobian, self.tolerances,
                                            [target.component], target.method,
                                            exact=False)[:, 0]
        return values

    def polish(self, points: NDArray, values: NDArray) -> tuple[NDArray, NDArray] | None:
        """Once the search bounds polygon vertices (a hard proof, whose level rises with its
        incumbents and which may hold a violation the workspace search missed), for its first
        :data:`POLISH_BATCHES` batches: a short pattern search
        (:func:`tolalloc.workspace.maximise_on_box`) from the best :data:`POLISH_STARTS`
        midpoints of each target; else None."""
        if not self.vertices or self.polishes >= POLISH_BATCHES:
            return None
        self.polishes += 1
        count = min(POLISH_STARTS, points.shape[0])
        top = np.argpartition(-values, count - 1, axis=0)[:count] if count < points.shape[0] \
            else np.tile(np.arange(points.shape[0])[:, None], (1, values.shape[1]))
        candidates = points[np.unique(top.ravel())]
        lower, upper = self.box.lower[self.dependencies], self.box.upper[self.dependencies]
        found = maximise_on_box(self.point_values, lower, upper, grid=POLISH_GRID,
                                starts=count, max_iterations=POLISH_ITERATIONS,
                                candidates=candidates)
        return found.points, found.values

    # -- the proof ---------------------------------------------------------------------------

    def run(self) -> dict[Target, _Found]:
        """Proven bound, best pose and best value of every target."""
        if not self.columns:
            return {t: _Found(0.0, self.incumbent[t][1], 0.0, 0, "none") for t in self.targets}
        if not self.dependencies:
            return self._constant()
        best_values = np.array([self.incumbent[t][0] for t in self.targets])
        best_points = np.array([self.incumbent[t][1][self.dependencies]
                                for t in self.targets]).reshape(len(self.targets), -1)
        standard = self.relative_tolerance * self.references
        aimed = self._aimed(standard, best_values)
        found = self._search(aimed, best_values, best_points)
        if np.any(aimed < standard) and not all(f.converged for f in found):
            found = self._search(standard, best_values, best_points)  # the limit was too far
        bounds = [float(f.bound) for f in found]
        boxes = max(f.boxes for f in found)  # one tree for every target
        # A bound above its limit while the best value is below it: search again until the
        # bound is below the limit (every box whose bound is below the limit is retired).
        retry = [k for k, t in enumerate(self.targets) if t in self.limits and found[k].converged
                 and found[k].best_value <= self.limits[t] < found[k].bound
                 and (self.limits[t] - found[k].best_value) / self.limits[t] > MIN_MARGIN]
        if retry:
            tolerance = self.relative_tolerance * self.references
            for k in retry:
                tolerance[k] = (self.limits[self.targets[k]] - found[k].best_value) * (1 - 1e-6)
            again = self._search(tolerance, np.array([f.best_value for f in found]),
                                 np.array([f.best_point for f in found]).reshape(
                                     len(self.targets), -1), keep=False)
            boxes += max(f.boxes for f in again)
            for k in retry:
                bounds[k] = min(bounds[k], float(again[k].bound))
                if again[k].best_value > found[k].best_value:
                    found[k] = again[k]
        out = {}
        for k, target in enumerate(self.targets):
            pose = np.array(self.incumbent[target][1], dtype=float, copy=True)
            pose[self.dependencies] = found[k].best_point
            out[target] = _Found(bounds[k], pose, float(found[k].best_value), boxes,
                                 "branch and bound")
        return out

    def _aimed(self, standard: NDArray, best_values: NDArray) -> NDArray:
        """The rooms of the first search: the stopping rule's ``standard``, or, on a block
        whose proofs needed polygon vertices, the room to the limit where that lies inside
        (what certifying needs: one search instead of one to the rule and one more to the
        limit, see :meth:`run`)."""
        if self.cache.vertex_blocks.get(self.cover_key) is None:
            return standard
        aimed = standard.copy()
        for k, target in enumerate(self.targets):
            limit = self.limits.get(target)
            if (limit is not None and best_values[k] < limit < best_values[k] + standard[k]
                    and (limit - best_values[k]) / limit > MIN_MARGIN):
                aimed[k] = (limit - best_values[k]) * (1 - 1e-6)
        return aimed

    def _constant(self) -> dict[Target, _Found]:
        """The rows are proven constant over the workspace: the value anywhere is the maximum
        (inflated by a few ulps for the round-off of its evaluation)."""
        nominal_pose = self.box.nominal_pose
        jacobian = self.model.jacobian(self.box.points(nominal_pose[None, :]))
        out = {}
        for target in self.targets:
            value = float(component_values(self.model, jacobian, self.tolerances,
                                           [target.component], target.method, exact=True)[0, 0])
            out[target] = _Found(value * (1 + 1e-12), nominal_pose.copy(), value, 0, "constant")
        return out

    def _search(self, tolerances: NDArray, values: NDArray, points: NDArray, *,
                keep: bool = True) -> list[CertifiedMaximum]:
        """Branch and bound to ``tolerances`` (per target, absolute) above ``values``.

        Warm-started from the cover left by the last proof of this block (see :class:`Cover`)
        when that looks cheaper than starting afresh: its boxes whose bounds, carried over to
        these weights, are below their level need no new interval evaluation; only the others
        are searched again. ``keep``: leave this search's cover for the next proof (not for
        the tighter searches towards a limit, whose fine boxes would only slow the next one).
        """
        stored = self.cache.covers.get(self.cover_key)
        levels = values + tolerances
        start = pruned = kept = None
        if stored is not None:
            carried = stored.carried(self.weights)
            done = np.all(carried <= levels[None, :], axis=1)
            if np.all(done):
                if keep:
                    self.cache.covers.put(self.cover_key,
                                          stored.subset(done, carried, self.weights))
                bound = np.maximum(carried.max(axis=0), values)
                return [CertifiedMaximum(
                    bound=float(bound[k]), best_value=float(values[k]),
                    best_point=points[k].copy(), boxes=0,
                    converged=bool(bound[k] - values[k] <= tolerances[k]),
                    tolerance=float(tolerances[k])) for k in range(len(self.targets))]
            # Not after polygon vertices: their boxes, bounded again at lower levels, spend
            # more vertices than a search afresh (measured on the six-joint arm's proofs
            # towards its limit: the warm start ran out of its budget, afresh took 10 s).
            if (np.count_nonzero(~done) < stored.fresh_boxes
                    and self.cache.vertex_blocks.get(self.cover_key) is None):
                kept = stored.subset(done, carried[done], self.weights)
                start = (stored.lower[~done], stored.upper[~done])
                pruned = np.max(carried[done], axis=0, initial=-np.inf)
        result, record = self._branch_and_bound(tolerances, values, points, start, pruned)
        fresh = start is None
        if not fresh and not all(r.converged for r in result):
            # The warm start spent the budget: the proof afresh is what the user is owed.
            result, record = self._branch_and_bound(tolerances, values, points, None, None)
            fresh, kept = True, None
        if keep and record and all(r.converged for r in result):
            # (The boxes of a search that spent its budget are a poor start for the next.)
            self._keep_cover(record, result, fresh, stored, kept)
        return result

    def _branch_and_bound(self, tolerances: NDArray, values: NDArray, points: NDArray,
                          start: Any, pruned: Any
                          ) -> tuple[list[CertifiedMaximum], list[tuple[NDArray, ...]]]:
        record: list[tuple[NDArray, NDArray, NDArray]] = []
        self.vertices = self.boxes = self.polishes = 0  # each search has its own budgets
        self.rooms = np.asarray(tolerances, dtype=float)
        dependencies = self.dependencies
        result = certified_maxima(
            self.interval_bounds, self.point_values, self.box.lower[dependencies],
            self.box.upper[dependencies], n_objectives=len(self.targets), best_values=values,
            best_points=points, relative_tolerance=1.0, reference=tolerances,
            max_boxes=self.max_boxes, max_seconds=MAX_SECONDS, levels=True, start=start,
            pruned=pruned, record=record, stop_above=self.stop_above, polish=self.polish)
        if self.vertices:
            self.cache.vertex_blocks.put(self.cover_key, True)
        return result, record  # type: ignore[return-value]

    def _keep_cover(self, record: list[tuple[NDArray, ...]], result: list[CertifiedMaximum],
                    fresh: bool, stored: Cover | None, kept: Cover | None) -> None:
        assert self.enclosure is not None
        new = Cover.build(self.enclosure, self.local, self.targets, self.weights,
                          *(np.concatenate([r[i] for r in record]) for i in range(3)),
                          fresh_boxes=result[0].boxes if fresh else
                          stored.fresh_boxes if stored is not None else 0)
        cover = new if kept is None else kept.join(new)
        if cover.nbytes <= MAX_COVER_BYTES:
            self.cache.covers.put(self.cover_key, cover)
        else:
            self.cache.covers.pop(self.cover_key)
