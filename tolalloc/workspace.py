"""Global maximisation of vectorised objectives over a box (the workspace search).

The worst case of every error component must be found over the continuous box of motion
variables.  :func:`maximise_on_box` samples a regular grid (corners included), takes for every
component its best grid points, and refines all of them at once with a derivative-free pattern
search inside the box, so that a maximum lying between grid points is found.  Objectives are
expensive, vectorised over points and return ``K`` values per point (one per component); every
evaluation is batched: the trial points of all components and all starts go into one call.

:class:`WorkspaceSearch` applies it to the error components of a mechanism: each group of
targets is searched over the sub-box of the motion variables it depends on, and what does not
depend on the tolerances (the grid's Jacobians) is kept for later searches.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .caches import BoundedTable, PerModel
from .errormodel import Component, ErrorModel, WorkspaceBox
from .measures import Target, component_values
from .progress import report

__all__ = [
    "BoxMaximum",
    "Objective",
    "WorkspaceMaxima",
    "WorkspaceSearch",
    "forget_searches",
    "grid_points",
    "maximise_on_box",
    "search_dependencies",
    "workspace_maxima",
]

Objective = Callable[[NDArray[np.float64]], ArrayLike]
"""``objective(points (N, d)) -> values (N, K)``."""

# Random poll directions per start and iteration (each is used with both signs): they step
# along kinks and ridges where the coordinate directions alone stall.  The direction of the
# last successful move is polled as well, so a good random direction keeps being used.
_RANDOM_DIRECTIONS = 2
# Largest step [fraction of the box side]; successful steps double up to it.
_MAX_STEP = 1.0


@dataclass(frozen=True)
class BoxMaximum:
    """Maxima of ``K`` objective components over a box.

    Attributes
    ----------
    values
        Largest value found of every component [objective units], shape ``(K,)``.
    points
        A point attaining it [units of the box], shape ``(K, d)``.
    evaluations
        Number of points passed to ``objective`` (not counting ``screen``).
    """

    values: NDArray[np.float64]
    points: NDArray[np.float64]
    evaluations: int


def grid_points(lower: ArrayLike, upper: ArrayLike, grid: int) -> NDArray[np.float64]:
    """Regular grid over the box ``[lower, upper]``, corners included.

    Parameters
    ----------
    lower, upper
        Box bounds [units of each variable], shape ``(d,)``, ``upper > lower``.
    grid
        Points per variable, ``>= 2``.

    Returns
    -------
    NDArray[np.float64]
        Grid points, shape ``(grid**d, d)``, the last variable varying fastest; shape
        ``(1, 0)`` for ``d = 0``.

    Raises
    ------
    ValueError
        On invalid bounds or ``grid < 2``.
    """
    lo, hi = _check_box(lower, upper)
    grid = _check_int("grid", grid, 2)
    return _grid_chunk(np.arange(grid**lo.size), grid, lo, hi)


def maximise_on_box(
    objective: Objective,
    lower: ArrayLike,
    upper: ArrayLike,
    *,
    grid: int = 9,
    starts: int = 6,
    xtol: float = 1e-10,
    max_iterations: int = 200,
    screen: Objective | None = None,
    chunk: int = 50_000,
    seed: int = 0,
    candidates: ArrayLike | None = None,
) -> BoxMaximum:
    """Maximise every component of a vectorised objective over a box.

    1. Evaluate the ``grid**d`` grid points in chunks of ``chunk`` (with ``screen`` if given,
       else with ``objective``) and keep, for every component, its ``starts`` best distinct
       grid points.  With ``screen`` these candidates are then evaluated with ``objective``.
    2. From all ``K * starts`` candidates at once, run a pattern search inside the box: each
       iteration polls ``+-`` every coordinate direction, ``+-`` two random unit directions and
       the direction of the start's last successful move (which follows ridges and kinks) at
       the current step of each start (one batched ``objective`` call), moves to the best
       trial if it improves the value and doubles the step, else halves it.  Steps start at
       the grid spacing and trial points are clipped to the box.  A start stops when its step
       falls below ``xtol`` times the box side; the search ends when all have stopped or after
       ``max_iterations``.
    3. Return, per component, the best point its own starts reached.

    Each component's answer depends on its own values only, never on the other components of
    the call: its starts are its best grid points in a fixed order (value, then grid index), the
    random directions of start ``s`` at iteration ``i`` are the same for every component, and
    trial points polled for other components are not looked at. Adding an output to a problem
    therefore leaves the maxima of the others unchanged.

    Parameters
    ----------
    objective
        ``objective(points (N, d)) -> values (N, K)``, vectorised over points.
    lower, upper
        Box bounds [units of each variable], shape ``(d,)``, ``0 <= d``, ``upper > lower``
        elementwise (fixed variables must be left out by the caller).
    grid
        Grid points per variable, ``>= 2``.
    starts
        Local searches per component, ``>= 1`` (at most ``grid**d``).
    xtol
        Final step, relative to the box side [-].
    max_iterations
        Largest number of pattern-search iterations, ``>= 0``.
    screen
        Optional cheaper estimate ``screen(points (N, d)) -> (N, K)`` used only to rank the grid
        points.
    chunk
        Largest number of points per call of ``objective`` or ``screen``, ``>= 1``.
    seed
        Seed of the random poll directions (the result is deterministic).
    candidates
        Optional points ``(M, d)`` inside the box that replace the grid of step 1 (e.g. the
        best poses of an earlier search); the first step of the local search is still the
        grid spacing ``1 / (grid - 1)`` of the box.

    Returns
    -------
    BoxMaximum
        ``values (K,)``, ``points (K, d)`` and the number of objective evaluations.  A
        component whose values are all NaN gets ``-inf``.

    Raises
    ------
    ValueError
        On invalid bounds or options, or if ``objective`` / ``screen`` returns an array of the
        wrong shape.
    """
    lo, hi = _check_box(lower, upper)
    grid = _check_int("grid", grid, 2)
    starts = _check_int("starts", starts, 1)
    max_iterations = _check_int("max_iterations", max_iterations, 0)
    chunk = _check_int("chunk", chunk, 1)
    if not (np.isfinite(xtol) and xtol > 0.0):
        raise ValueError(f"xtol must be a positive number, got {xtol!r}")
    d = lo.size
    tracker = _Tracker(objective, chunk, d)
    if d == 0:
        values = tracker.evaluate(np.zeros((1, 0)))
        return BoxMaximum(values[0].copy(), np.zeros((values.shape[1], 0)), tracker.evaluations)
    points_of, total = _start_pool(candidates, grid, lo, hi)
    count = min(starts, total)
    best_index, best_value = _grid_pass(tracker, points_of, total, count, chunk, screen)
    search = _PatternSearch(points_of(best_index.ravel()), best_value, count, lo, hi, grid, seed)
    for _ in range(max_iterations):
        if not search.poll(tracker, xtol):
            break
    return search.result(tracker.evaluations)


# --- internals ---------------------------------------------------------------------------------

_PointsOf = Callable[[NDArray[np.intp]], NDArray[np.float64]]
"""``points_of(flat indices (m,)) -> points (m, d)`` of the pool the starts are drawn from."""


def _start_pool(candidates: ArrayLike | None, grid: int, lo: NDArray[np.float64],
                hi: NDArray[np.float64]) -> tuple[_PointsOf, int]:
    """The points of step 1 of :func:`maximise_on_box` (the candidates, else the grid)."""
    d = lo.size
    if candidates is not None:
        pool = np.clip(np.asarray(candidates, dtype=np.float64).reshape(-1, d), lo, hi)
        if pool.shape[0] == 0:
            raise ValueError("candidates must hold at least one point")

        def candidate_points(index: NDArray[np.intp]) -> NDArray[np.float64]:
            return pool[index]

        return candidate_points, pool.shape[0]

    def grid_chunk(index: NDArray[np.intp]) -> NDArray[np.float64]:
        return _grid_chunk(index, grid, lo, hi)

    return grid_chunk, grid**d


def _grid_pass(tracker: _Tracker, points_of: _PointsOf, total: int, count: int, chunk: int,
               screen: Objective | None) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Step 1: the ``count`` best distinct pool points (flat indices) per component."""
    best_index: NDArray[np.intp] | None = None
    best_value: NDArray[np.float64] | None = None
    for first in range(0, total, chunk):
        index = np.arange(first, min(first + chunk, total))
        points = points_of(index)
        if screen is None:
            values = tracker.evaluate(points)
        else:
            values = _call(screen, points, "screen", tracker.components)
            tracker.components = values.shape[1]
        best_index, best_value = _merge_top(best_index, best_value, index, values, count)
    assert best_index is not None and best_value is not None  # total >= 1 grid point
    components = best_value.shape[1]
    if screen is not None and components > 0:
        # The screen only ranks: the starts' values are the objective's own.
        unique, inverse = np.unique(best_index, return_inverse=True)
        true_values = tracker.evaluate(points_of(unique))
        best_value = true_values[inverse.reshape(best_index.shape), np.arange(components)]
    return best_index, best_value


class _PatternSearch:
    """Step 2: the pattern search in unit coordinates ``u in [0, 1]^d``, one row per
    (start, component), all rows polled in one batched call."""

    def __init__(self, points: NDArray[np.float64], best_value: NDArray[np.float64], count: int,
                 lo: NDArray[np.float64], hi: NDArray[np.float64], grid: int, seed: int) -> None:
        d = lo.size
        self.lo, self.hi, self.count = lo, hi, count
        self.components = best_value.shape[1]
        self.unit = (points - lo) / (hi - lo)
        self.value = _nan_to_low(best_value.ravel())
        self.component = np.tile(np.arange(self.components), count)
        self.start_of = np.repeat(np.arange(count), self.components)  # the start of each row
        self.step = np.full(self.unit.shape[0], 1.0 / (grid - 1))
        self.coordinate = np.concatenate([np.eye(d), -np.eye(d)])  # (2d, d)
        self.heading = np.zeros_like(self.unit)  # unit direction of each row's last move
        self.rng = np.random.default_rng(seed)
        self.random_count = _RANDOM_DIRECTIONS if d > 1 else 0

    def directions(self, active: NDArray[np.intp]) -> NDArray[np.float64]:
        """Poll directions ``(A, M, d)`` of the active rows."""
        d = self.lo.size
        # Drawn per start rank, whichever rows are still active: a component's directions
        # do not depend on how many other components share the call.
        drawn = self.rng.standard_normal((self.count, self.random_count + 1, d))
        random = drawn[self.start_of[active]]
        random /= np.linalg.norm(random, axis=-1, keepdims=True)
        last = self.heading[active]
        last = np.where(np.any(last != 0.0, axis=1)[:, None], last, random[:, -1])
        random = random[:, :-1]
        return np.concatenate(
            [np.broadcast_to(self.coordinate, (active.size, 2 * d, d)), random, -random,
             last[:, None]],
            axis=1,
        )

    def poll(self, tracker: _Tracker, xtol: float) -> bool:
        """One iteration over the rows whose step is not below ``xtol``; False if none is."""
        active = np.flatnonzero(self.step >= xtol)
        if active.size == 0:
            return False
        d, unit, step = self.lo.size, self.unit, self.step
        directions = self.directions(active)
        trial = np.clip(
            unit[active, None, :] + step[active, None, None] * directions, 0.0, 1.0
        )  # (A, M, d)
        trial_values = tracker.evaluate(_from_unit(trial.reshape(-1, d), self.lo, self.hi))
        trial_values = trial_values.reshape(active.size, -1, self.components)
        own = _nan_to_low(
            np.take_along_axis(trial_values, self.component[active, None, None], axis=2)[..., 0]
        )  # (A, M): the values of each start's own component
        self.move(active, trial, own)
        return True

    def move(self, active: NDArray[np.intp], trial: NDArray[np.float64],
             own: NDArray[np.float64]) -> None:
        """Move each active row to its best trial if it improves (doubling the step), else
        halve the step."""
        unit, value, step = self.unit, self.value, self.step
        pick = np.argmax(own, axis=1)
        candidate = own[np.arange(active.size), pick]
        improved = candidate > value[active]
        moved = active[improved]
        displacement = trial[improved, pick[improved]] - unit[moved]
        distance = np.linalg.norm(displacement, axis=1, keepdims=True)
        self.heading[moved] = displacement / np.where(distance > 0.0, distance, 1.0)
        unit[moved] = trial[improved, pick[improved]]
        value[moved] = candidate[improved]
        step[active] = np.where(
            improved, np.minimum(2.0 * step[active], _MAX_STEP), 0.5 * step[active]
        )

    def result(self, evaluations: int) -> BoxMaximum:
        """Step 3: per component, the best of its own starts (the first start on a tie)."""
        components = self.components
        own_value = self.value.reshape(self.count, components)
        best_start = np.argmax(own_value, axis=0)
        rows = best_start * components + np.arange(components)
        return BoxMaximum(own_value[best_start, np.arange(components)],
                          _from_unit(self.unit[rows], self.lo, self.hi), evaluations)


class _Tracker:
    """Batched, chunked calls of the objective, counted."""

    def __init__(self, objective: Objective, chunk: int, dimension: int) -> None:
        self.objective = objective
        self.chunk = chunk
        self.evaluations = 0
        self.components: int | None = None

    def evaluate(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Objective values ``(N, K)`` at ``points`` ``(N, d)``, in chunks of ``chunk``."""
        if points.shape[0] == 0:
            return np.zeros((0, self.components or 0))
        parts = []
        for first in range(0, points.shape[0], self.chunk):
            part = points[first : first + self.chunk]
            values = _call(self.objective, part, "objective", self.components)
            self.components = values.shape[1]
            self.evaluations += part.shape[0]
            parts.append(values)
        return np.concatenate(parts, axis=0)


def _call(
    function: Objective, points: NDArray[np.float64], name: str, components: int | None
) -> NDArray[np.float64]:
    """Call ``function`` and check that it returns ``(N, K)`` values (``K`` as before)."""
    values = np.asarray(function(points), dtype=np.float64)
    if values.ndim != 2 or values.shape[0] != points.shape[0]:
        raise ValueError(
            f"{name} must return an array of shape (N, K) for N = {points.shape[0]} points, "
            f"got shape {values.shape}"
        )
    if components is not None and values.shape[1] != components:
        raise ValueError(f"{name} returned {values.shape[1]} components, expected {components}")
    return values


def _merge_top(
    index: NDArray[np.intp] | None,
    value: NDArray[np.float64] | None,
    new_index: NDArray[np.intp],
    new_value: NDArray[np.float64],
    count: int,
) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Keep, per column, the ``count`` largest values of the union (indices are distinct).

    Parameters
    ----------
    index, value
        Current best flat grid indices and values, shape ``(c, K)``; ``None`` at first.
    new_index
        Flat grid indices of a chunk, shape ``(m,)``.
    new_value
        Their values, shape ``(m, K)``.
    count
        Number to keep.

    Returns
    -------
    tuple
        Indices and values, shape ``(min(c + m, count), K)``, each column by decreasing value
        (by increasing index among equal values).
    """
    if index is None or value is None:
        index = np.zeros((0, new_value.shape[1]), dtype=np.intp)
        value = np.zeros((0, new_value.shape[1]))
    all_index = np.concatenate([index, np.broadcast_to(new_index[:, None], new_value.shape)])
    all_value = np.concatenate([value, new_value])
    # Largest value first, the smaller index first among equal values: the starts and their
    # order are a function of the component's own values only.
    order = np.lexsort((all_index, -_nan_to_low(all_value)), axis=0)[:count]
    return np.take_along_axis(all_index, order, 0), np.take_along_axis(all_value, order, 0)


def _nan_to_low(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """NaN -> -inf, so that NaN never wins a comparison."""
    return np.where(np.isnan(values), -np.inf, values)


def _grid_chunk(
    index: NDArray[np.intp], grid: int, lo: NDArray[np.float64], hi: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Grid points ``(m, d)`` of the flat indices ``index`` ``(m,)``."""
    if lo.size == 0:
        return np.zeros((index.size, 0))
    unit = np.stack(np.unravel_index(index, (grid,) * lo.size), axis=-1) / (grid - 1)
    return _from_unit(unit, lo, hi)


def _from_unit(
    unit: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Map unit coordinates ``(m, d)`` in ``[0, 1]`` to the box (exact at 0 and 1)."""
    return lo * (1.0 - unit) + hi * unit


def _check_box(
    lower: ArrayLike, upper: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate the bounds: finite vectors of one length with ``upper > lower``."""
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    if lo.ndim != 1 or lo.shape != hi.shape:
        raise ValueError(
            f"lower and upper must be vectors of one length, got shapes {lo.shape}, {hi.shape}"
        )
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("lower and upper must be finite")
    if np.any(hi <= lo):
        raise ValueError("upper must exceed lower on every variable")
    return lo, hi


def _check_int(name: str, value: int, minimum: int) -> int:
    """Validate an integer option ``>= minimum``."""
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


# --- the search of a mechanism's workspace ------------------------------------------------------

_KEPT_GRIDS = 4  #: Grid passes (Jacobians) kept per model for later searches.
_KEPT_MAXIMA = 4096  #: Search results kept per model.
#: Memory for the grid passes' Jacobians of one search. [bytes]
GRID_CACHE_BYTES = 256e6
#: Memory for the Jacobians of one call of the objective during a search. [bytes]
CHUNK_BYTES = 256e6
_CHUNK_POINTS = 50_000  #: ... and at most this many points per call.


@dataclass
class _SearchCache:
    """What the searches of one error model keep for later searches (bounded tables)."""

    grids: BoundedTable[Any, dict[int, tuple[NDArray, NDArray]]] = field(
        default_factory=lambda: BoundedTable(_KEPT_GRIDS))
    maxima: BoundedTable[Any, WorkspaceMaxima] = field(
        default_factory=lambda: BoundedTable(_KEPT_MAXIMA))


_CACHES: PerModel[_SearchCache] = PerModel(_SearchCache)


def forget_searches(model: ErrorModel) -> None:
    """Drop the grids and maxima kept for ``model`` (the next search starts afresh)."""
    _CACHES.forget(model)


@dataclass
class WorkspaceMaxima:
    """Largest value of each target over the workspace.

    Attributes
    ----------
    values
        Shape ``(K,)``. [mm or rad]
    poses
        A pose attaining each, shape ``(K, d)``. [mm, rad]
    """

    values: NDArray
    poses: NDArray


def search_dependencies(
    model: ErrorModel, box: WorkspaceBox, components: Sequence[Component], *, trials: int = 4
) -> list[tuple[int, ...]]:
    """Motion variables (positions in the motion list) each component's Jacobian varies with.

    Structural dependency (CasADi's expression graph) is refined numerically: a variable whose
    change leaves the component's rows unchanged to round-off at several random poses is left
    out of the search (e.g. the lead screws of a line between two points that they translate
    alike, which the graph cannot cancel). Only the search uses this; the proven bound of
    :mod:`tolalloc.certification` works on the structural dependencies.
    """
    lower, upper = box.lower, box.upper
    d = len(lower)
    if d == 0:
        return [() for _ in components]
    rng = np.random.default_rng(12345)
    base = lower + rng.random((trials, d)) * (upper - lower)
    moved = np.repeat(base[:, None, :], d, axis=1)
    steps = (0.1 + 0.4 * rng.random((trials, d))) * (upper - lower)
    for i in range(d):
        moved[:, i, i] = np.where(base[:, i] + steps[:, i] <= upper[i], base[:, i] + steps[:, i],
                                  base[:, i] - steps[:, i])
    poses = np.concatenate([base, moved.reshape(-1, d)])
    jacobian = model.jacobian(box.points(poses))
    at_base = jacobian[:trials]
    at_moved = jacobian[trials:].reshape(trials, d, *jacobian.shape[1:])
    out = []
    for component in components:
        rows = list(component.rows)
        scale = np.abs(at_base[:, rows]).max(initial=0.0) + np.abs(at_moved[:, :, rows]).max(
            initial=0.0)
        change = np.abs(at_moved[:, :, rows] - at_base[:, None, rows]).max(axis=(0, 2, 3))
        structural = model.component_dependencies(component)
        out.append(tuple(k for k in structural if change[k] > 1e-12 * max(scale, 1e-300)))
    return out


class WorkspaceSearch:
    """Maximum of each target over the continuous workspace box, for any tolerances.

    Each group of targets is searched over the sub-box of the motion variables it depends on
    (:func:`search_dependencies`): a grid pass (``grid`` points per variable) ranks the poses,
    then a batched local search refines the best ``starts`` of them, so that a maximum between
    grid points is found. The grid's Jacobians do not depend on the tolerances, so they are
    computed once and kept (within ``cache_bytes``) for every later call: the exchange of
    ``allocate`` asks for maxima under many tolerance vectors.

    Parameters
    ----------
    model
        The error model.
    box
        The workspace.
    targets
        What to maximise.
    grid, starts
        Grid points per motion variable, ``>= 2``, and local searches per target, ``>= 1``.
    cache_bytes
        Memory for the grid's Jacobians [bytes]; 0 keeps nothing for later calls.
    """

    def __init__(self, model: ErrorModel, box: WorkspaceBox, targets: Sequence[Target], *,
                 grid: int, starts: int, cache_bytes: float = GRID_CACHE_BYTES) -> None:
        self.model = model
        self.box = box
        self.targets = [Target(*t) for t in targets]
        self.grid = grid
        self.starts = starts
        # Points per objective call: the Jacobians of a call stay within CHUNK_BYTES however
        # large the model (the answers do not depend on it).
        per_point = 8 * max(1, model.n_rows * model.n_toleranced)
        self._chunk = int(min(_CHUNK_POINTS, max(64, CHUNK_BYTES // per_point)))
        self._cache = _CACHES.of(model)
        grouped: dict[tuple[int, ...], list[int]] = {}
        dependencies_of = search_dependencies(model, box, [t.component for t in self.targets])
        for k, dependencies in enumerate(dependencies_of):
            grouped.setdefault(dependencies, []).append(k)
        self.groups = list(grouped.items())
        # What the maxima depend on besides the tolerances: problems that share it (the
        # cases of a study that change limits or tolerance classes) share the search's
        # results through the model.
        settings = (*box.key, grid, starts)
        self._memo_key = (settings, tuple((t.component.output, t.component.name, t.method)
                                          for t in self.targets))
        grid_key = (settings, tuple(dependencies for dependencies, _ in self.groups))
        self._grid = self._cache.grids.get(grid_key) or {}
        budget = cache_bytes
        for g, (dependencies, _) in enumerate(self.groups):
            if not dependencies or g in self._grid:
                continue
            size = grid ** len(dependencies) * model.n_rows * model.n_toleranced * 8
            if size <= budget:
                budget -= size
                columns = list(dependencies)
                points = grid_points(box.lower[columns], box.upper[columns], grid)
                self._grid[g] = (points, model.jacobian(self._points(points, columns)))
        if cache_bytes > 0:
            self._cache.grids.put(grid_key, self._grid)

    def _points(self, sub_poses: NDArray, columns: Sequence[int]) -> NDArray:
        full = np.repeat(self.box.nominal_pose[None, :], sub_poses.shape[0], axis=0)
        full[:, list(columns)] = sub_poses
        return self.box.points(full)

    def _values(self, jacobian: NDArray, tolerances: NDArray, members: Sequence[int],
                exact: bool) -> NDArray:
        out = np.empty((jacobian.shape[0], len(members)))
        methods: dict[str, list[int]] = {}
        for m, k in enumerate(members):
            methods.setdefault(self.targets[k].method, []).append(m)
        for method, indices in methods.items():
            out[:, indices] = component_values(
                self.model, jacobian, tolerances,
                [self.targets[members[i]].component for i in indices], method,  # type: ignore[arg-type]
                exact=exact)
        return out

    def maxima(self, tolerances: NDArray, *, refine: bool = True) -> WorkspaceMaxima:
        """Maxima under ``tolerances`` [mm, rad]; ``refine=False`` stops after the grid pass.

        Values are exact at the poses returned (the search itself uses the cheap vertex ascent
        for vector components, a lower bound that is almost always exact). The result is a
        copy: callers may change it.
        """
        tolerances = np.asarray(tolerances, dtype=float)
        key = (self._memo_key, tolerances.tobytes(), refine)
        found = self._cache.maxima.get(key)
        if found is None:
            found = self._maxima(tolerances, refine)
            self._cache.maxima.put(key, found)
        return WorkspaceMaxima(found.values.copy(), found.poses.copy())

    def _maxima(self, tolerances: NDArray, refine: bool) -> WorkspaceMaxima:
        values = np.empty(len(self.targets))
        poses = np.repeat(self.box.nominal_pose[None, :], len(self.targets), axis=0)
        for g, (dependencies, members) in enumerate(self.groups):
            report("search", group=f"{g + 1}/{len(self.groups)}")
            columns = list(dependencies)
            if not columns:
                jacobian = self.model.jacobian(self._points(np.zeros((1, 0)), columns))
                values[members] = self._values(jacobian, tolerances, members, True)[0]
                continue
            cached = self._grid.get(g)
            candidates = None
            if cached is not None:
                points, jacobian = cached
                screened = self._values(jacobian, tolerances, members, False)
                top = min(self.starts, points.shape[0])
                best = np.argsort(-screened, axis=0, kind="stable")[:top]  # (top, K)
                if not refine:
                    found_points = points[best[0]]
                    exact = self._values(jacobian[best[0]], tolerances, members, True)
                    for m, k in enumerate(members):
                        values[k] = exact[m, m]
                        poses[k, columns] = found_points[m]
                    continue
                candidates = points[np.unique(best.ravel())]

            def evaluate(sub_poses: NDArray, exact: bool, members: Sequence[int] = members,
                         columns: Sequence[int] = columns) -> NDArray:
                jacobian = self.model.jacobian(self._points(sub_poses, columns))
                return self._values(jacobian, tolerances, members, exact)

            found = maximise_on_box(
                lambda q, f=evaluate: f(q, False),  # type: ignore[misc]
                self.box.lower[columns],
                self.box.upper[columns],
                grid=self.grid,
                starts=self.starts,
                candidates=candidates,
                chunk=self._chunk,
            )
            exact_values = evaluate(np.asarray(found.points), True)
            for m, k in enumerate(members):
                values[k] = exact_values[m, m]
                poses[k, columns] = found.points[m]
        return WorkspaceMaxima(values, poses)


def workspace_maxima(model: ErrorModel, box: WorkspaceBox, tolerances: NDArray,
                     targets: Sequence[Target], *, grid: int, starts: int) -> WorkspaceMaxima:
    """Maximise each target over the continuous workspace box (one call, nothing kept)."""
    return WorkspaceSearch(model, box, targets, grid=grid, starts=starts,
                           cache_bytes=0).maxima(tolerances)
