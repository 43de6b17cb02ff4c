"""Errors of a set of tolerances over the workspace: sensitivities, worst cases, rss.

Pure computations on a problem and its :class:`~tolalloc.errormodel.ErrorModel`; each public
function returns a result object with a ``to_dict`` giving the JSON of the contract in the
file's units. Rendering is the CLI's business.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errormodel import (
    Component,
    ErrorModel,
    error_model,
    motion_box,
    nominal_vector,
    poses_to_points,
    remember,
)
from .errors import ProblemError
from .problem import Problem
from .units import parse_quantity

# ----------------------------------------------------------------------------- error measures


def scalar_worst_case(jacobian_rows: NDArray, tolerances: NDArray) -> NDArray:
    """``sum_j |J_rj| t_j`` for rows of shape (..., n). [output unit]"""
    return np.abs(jacobian_rows) @ tolerances


def component_values(
    model: ErrorModel,
    jacobian: NDArray,
    tolerances: NDArray,
    components: Sequence[Component],
    method: str,
    *,
    exact: bool = True,
) -> NDArray:
    """Error of each component at each pose, shape (N, K).

    Parameters
    ----------
    jacobian
        Sensitivities, shape (N, n_rows, n_toleranced). [internal units]
    tolerances
        Tolerance of each toleranced parameter, shape (n_toleranced,). [mm, rad]
    method
        ``"worst-case"`` (largest error over the deviation box; for vectors the exact largest
        length, or a cheap lower bound when ``exact`` is False) or ``"rss"``.
    """
    from .zonotope import zonotope_max_norm, zonotope_norm_lower

    out = np.empty((jacobian.shape[0], len(components)))
    for k, component in enumerate(components):
        # Only the parameters that can move this component enter its sums (fewer generators).
        columns = model.component_columns(component)
        rows = jacobian[:, list(component.rows), :][:, :, columns]
        weights = tolerances[columns]
        if method == "rss":
            out[:, k] = np.sqrt(np.sum((rows * weights) ** 2, axis=(1, 2)))
        elif not component.is_vector:
            out[:, k] = scalar_worst_case(rows[:, 0, :], weights)
        else:
            generators = rows * weights
            result = zonotope_max_norm(generators) if exact else zonotope_norm_lower(generators)
            out[:, k] = result.value
    return out


def contributions(
    jacobian_at: NDArray, tolerances: NDArray, component: Component, method: str
) -> NDArray:
    """Each toleranced parameter's share of a component's error at one pose (sums to 1).

    Worst case: ``|J_rj| t_j`` (for a vector, ``|w . J_j| t_j`` along the direction ``w`` of
    the worst error); rss: the share of the variance ``(J_rj t_j)^2``.
    """
    from .zonotope import zonotope_max_norm

    rows = jacobian_at[list(component.rows), :] * tolerances
    if method == "rss":
        parts = np.sum(rows**2, axis=0)
    elif not component.is_vector:
        parts = np.abs(rows[0])
    else:
        direction = zonotope_max_norm(rows).direction
        parts = np.abs(direction @ rows)
    total = parts.sum()
    return parts / total if total > 0 else np.zeros_like(parts)


# ----------------------------------------------------------------------------- sensitivity


@dataclass
class SensitivityResult:
    """Exact first-order sensitivities at one pose, in the file's units."""

    problem: Problem
    at: dict[str, float]  #: Every parameter's value. [file units]
    rows: list[str]  #: ``OUTPUT.ROW`` labels.
    parameters: list[str]  #: Toleranced parameter names.
    matrix: NDArray  #: d(row)/d(parameter), shape (rows, parameters). [file units]

    def to_dict(self) -> dict[str, Any]:
        return {
            "at": self.at,
            "sensitivities": {
                row: {name: float(v) for name, v in zip(self.parameters, values, strict=True)}
                for row, values in zip(self.rows, self.matrix, strict=True)
            },
        }


def parse_pose(problem: Problem, assignments: Mapping[str, Any]) -> NDArray:
    """Full parameter vector with ``NAME = VALUE`` overrides (values in the file's units)."""
    point = np.array([p.value for p in problem.parameters])
    names = problem.parameter_names
    for name, raw in assignments.items():
        if name not in names:
            import difflib

            close = difflib.get_close_matches(name, list(names), n=1)
            raise ProblemError(f"unknown parameter {name!r}", key=f"--at {name}", found=name,
                               expected="a parameter of the problem",
                               suggestion=close[0] if close else None)
        parameter = problem.parameter(name)
        value = parse_quantity(raw, key=f"--at {name}").to_internal(
            parameter.quantity, problem.units, key=f"--at {name}")
        point[names.index(name)] = value
    return point


def sensitivity(
    problem: Problem, at: Mapping[str, Any] | None = None, model: ErrorModel | None = None
) -> SensitivityResult:
    """Exact sensitivities of every output row at a pose (default: every nominal value)."""
    model = model or error_model(problem)
    point = parse_pose(problem, at or {})
    matrix = model.jacobian(point[None, :])[0] * model.unit_scale
    return SensitivityResult(
        problem=problem,
        at={p.name: problem.to_file_units(float(v), p.quantity)
            for p, v in zip(problem.parameters, point, strict=True)},
        rows=[f"{r.output}.{r.name}" for r in model.rows],
        parameters=list(model.toleranced_names),
        matrix=matrix,
    )


# ----------------------------------------------------------------------------- analyze


@dataclass
class ComponentResult:
    """Errors of one output component over the workspace (internal units)."""

    component: Component
    method: str
    worst_case: float  #: Largest error over the workspace by ``method``. [mm or rad]
    rss: float  #: Largest root-sum-square error over the workspace. [mm or rad]
    at: NDArray  #: Pose (motion variables) attaining ``worst_case``. [mm, rad]
    contributions: NDArray  #: Share of each toleranced parameter at ``at``.
    limit: float | None = None  #: Requirement's limit. [mm or rad]
    bound: float | None = None  #: Proven upper bound of ``worst_case``. [mm or rad]
    requirement: int | None = None  #: Index in ``problem.requirements``.

    @property
    def ok(self) -> bool | None:
        if self.limit is None:
            return None
        value = self.bound if self.bound is not None else self.worst_case
        return bool(value <= self.limit * (1 + 1e-9))


@dataclass
class AnalysisResult:
    """Result of :func:`analyze`."""

    problem: Problem
    tolerances: NDArray  #: Tolerance of each toleranced parameter. [mm, rad]
    results: list[ComponentResult] = field(default_factory=list)
    certified: bool = False  #: Every requirement's proven bound within its limit.

    @property
    def ok(self) -> bool:
        return all(r.ok is not False for r in self.results)

    def to_dict(self) -> dict[str, Any]:
        problem = self.problem
        names = [p.name for p in problem.toleranced_parameters]
        quantities = [p.quantity for p in problem.toleranced_parameters]
        return {
            "problem": problem.name,
            "tolerances": {
                n: problem.to_file_units(float(t), q)
                for n, t, q in zip(names, self.tolerances, quantities, strict=True)
            },
            "results": [result_dict(problem, r, names) for r in self.results],
            "ok": self.ok,
            "certified": self.certified,
        }


def pose_dict(problem: Problem, pose: NDArray) -> dict[str, float]:
    """Motion-variable pose in the file's units."""
    return {
        p.name: problem.to_file_units(float(v), p.quantity)
        for p, v in zip(problem.motion_parameters, pose, strict=True)
    }


def result_dict(problem: Problem, r: ComponentResult, names: Sequence[str]) -> dict[str, Any]:
    quantity = r.component.quantity
    convert = problem.units.from_internal
    return {
        "output": r.component.output,
        "component": r.component.name,
        "method": r.method,
        "worst_case": convert(r.worst_case, quantity),
        "rss": convert(r.rss, quantity),
        "at": pose_dict(problem, r.at),
        "bound": None if r.bound is None else convert(r.bound, quantity),
        "limit": None if r.limit is None else convert(r.limit, quantity),
        "ok": r.ok,
        "contributions": {n: float(c) for n, c in zip(names, r.contributions, strict=True)},
    }


def baseline_tolerances(problem: Problem) -> NDArray:
    """Baseline tolerance of every toleranced parameter. [mm, rad]"""
    values = []
    for spec in problem.tolerance_specs:
        if spec.baseline is None:
            raise ProblemError(
                f"parameter {spec.parameter!r} has no baseline tolerance to analyse",
                key=f"tolerances.{spec.class_name}.baseline" if spec.class_name else
                f"parameters.{spec.parameter}.tolerance",
                expected="a baseline (an option's name or a tolerance value)",
            )
        values.append(spec.baseline)
    return np.array(values, dtype=float)


@dataclass
class WorkspaceMaxima:
    """Largest value of each (component, method) over the workspace."""

    values: NDArray  # (K,)
    poses: NDArray  # (K, n_motion)


def search_dependencies(
    problem: Problem, model: ErrorModel, components: Sequence[Component], *, trials: int = 4
) -> list[tuple[int, ...]]:
    """Motion variables (positions in the motion list) each component's Jacobian varies with.

    Structural dependency (CasADi's expression graph) is refined numerically: a variable whose
    change leaves the component's rows unchanged to round-off at several random poses is left
    out of the search (e.g. the lead screws of a line between two points that they translate
    alike, which the graph cannot cancel). Only the search uses this; the proven bound of
    :mod:`tolalloc.certification` works on the structural dependencies.
    """
    lower, upper = motion_box(problem)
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
    jacobian = model.jacobian(poses_to_points(problem, poses))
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


_KEPT_GRIDS = 4  #: Grid passes (Jacobians) kept per model for later searches.
_KEPT_MAXIMA = 4096  #: Search results kept per model.


class WorkspaceSearch:
    """Maximum of each (component, method) over the continuous workspace box, for any tolerances.

    Each group of targets is searched over the sub-box of the motion variables it depends on
    (:func:`search_dependencies`): a grid pass (``[workspace] grid`` per variable) ranks the
    poses, then a batched local search refines the best ones, so that a maximum between grid
    points is found. The grid's Jacobians do not depend on the tolerances, so they are computed
    once and kept (within a memory budget) for every later call: the exchange of ``allocate``
    asks for maxima under many tolerance vectors.
    """

    def __init__(
        self,
        problem: Problem,
        model: ErrorModel,
        targets: Sequence[tuple[Component, str]],
        *,
        cache_bytes: float = 256e6,
    ) -> None:
        from .workspace import grid_points

        self.problem = problem
        self.model = model
        self.targets = list(targets)
        self.lower, self.upper = motion_box(problem)
        self.nominal_pose = np.array([p.value for p in problem.motion_parameters])
        grouped: dict[tuple[int, ...], list[int]] = {}
        dependencies_of = search_dependencies(problem, model, [c for c, _ in self.targets])
        for k, dependencies in enumerate(dependencies_of):
            grouped.setdefault(dependencies, []).append(k)
        self.groups = list(grouped.items())
        # What the maxima depend on besides the tolerances: problems that share it (the
        # cases of a study that change limits or tolerance classes) share the search's
        # results through the model.
        box = (self.lower.tobytes(), self.upper.tobytes(), nominal_vector(problem).tobytes(),
               problem.workspace.grid, problem.workspace.starts)
        self._memo_key = (box, tuple((c.output, c.name, m) for c, m in self.targets))
        grids: dict[Any, dict[int, tuple[NDArray, NDArray]]] = model.derived.setdefault(
            ("analysis", "grids"), {})
        grid_key = (box, tuple(dependencies for dependencies, _ in self.groups))
        self._grid = grids.get(grid_key, {})
        budget = cache_bytes
        for g, (dependencies, _) in enumerate(self.groups):
            if not dependencies or g in self._grid:
                continue
            count = problem.workspace.grid ** len(dependencies)
            size = count * model.n_rows * model.n_toleranced * 8
            if size <= budget:
                budget -= size
                columns = list(dependencies)
                points = grid_points(self.lower[columns], self.upper[columns],
                                     problem.workspace.grid)
                self._grid[g] = (points, model.jacobian(self._points(points, columns)))
        if cache_bytes > 0:
            remember(grids, grid_key, self._grid, _KEPT_GRIDS)

    def _points(self, sub_poses: NDArray, columns: Sequence[int]) -> NDArray:
        full = np.repeat(self.nominal_pose[None, :], sub_poses.shape[0], axis=0)
        full[:, list(columns)] = sub_poses
        return poses_to_points(self.problem, full)

    def _values(self, jacobian: NDArray, tolerances: NDArray, members: Sequence[int],
                exact: bool) -> NDArray:
        out = np.empty((jacobian.shape[0], len(members)))
        methods: dict[str, list[int]] = {}
        for m, k in enumerate(members):
            methods.setdefault(self.targets[k][1], []).append(m)
        for method, indices in methods.items():
            out[:, indices] = component_values(
                self.model, jacobian, tolerances,
                [self.targets[members[i]][0] for i in indices], method, exact=exact)
        return out

    def maxima(self, tolerances: NDArray, *, refine: bool = True) -> WorkspaceMaxima:
        """Maxima under ``tolerances`` [mm, rad]; ``refine=False`` stops after the grid pass.

        Values are exact at the poses returned (the search itself uses the cheap vertex ascent
        for vector components, a lower bound that is almost always exact).
        """
        tolerances = np.asarray(tolerances, dtype=float)
        memo: dict[Any, WorkspaceMaxima] = self.model.derived.setdefault(
            ("analysis", "maxima"), {})
        key = (self._memo_key, tolerances.tobytes(), refine)
        found = memo.get(key)
        if found is None:
            found = self._maxima(tolerances, refine)
            remember(memo, key, found, _KEPT_MAXIMA)
        return WorkspaceMaxima(found.values.copy(), found.poses.copy())

    def _maxima(self, tolerances: NDArray, refine: bool) -> WorkspaceMaxima:
        from .workspace import maximise_on_box

        problem = self.problem
        values = np.empty(len(self.targets))
        poses = np.repeat(self.nominal_pose[None, :], len(self.targets), axis=0)
        for g, (dependencies, members) in enumerate(self.groups):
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
                top = min(problem.workspace.starts, points.shape[0])
                best = np.argsort(-screened, axis=0)[:top]  # (top, K)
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
                self.lower[columns],
                self.upper[columns],
                grid=problem.workspace.grid,
                starts=problem.workspace.starts,
                candidates=candidates,
            )
            exact_values = evaluate(np.asarray(found.points), True)
            for m, k in enumerate(members):
                values[k] = exact_values[m, m]
                poses[k, columns] = found.points[m]
        return WorkspaceMaxima(values, poses)


def workspace_maxima(
    problem: Problem,
    model: ErrorModel,
    tolerances: NDArray,
    targets: Sequence[tuple[Component, str]],
) -> WorkspaceMaxima:
    """Maximise each (component, method) over the continuous workspace box (one call)."""
    return WorkspaceSearch(problem, model, targets, cache_bytes=0).maxima(tolerances)


def analysis_targets(
    problem: Problem, model: ErrorModel
) -> list[tuple[Component, str, int | None]]:
    """(component, method, requirement index) of every result line of ``analyze``.

    Every component of every output appears once (worst case, unless its only requirement is
    rss); each further requirement of the same component adds a line.
    """
    lines: list[tuple[Component, str, int | None]] = []
    for component in model.components:
        indices = [i for i, r in enumerate(problem.requirements)
                   if r.output == component.output and r.component == component.name]
        if not indices:
            lines.append((component, "worst-case", None))
        for index in indices:
            lines.append((component, problem.requirements[index].method, index))
    return lines


def analyze(
    problem: Problem,
    tolerances: NDArray | None = None,
    *,
    model: ErrorModel | None = None,
    certify: bool = True,
) -> AnalysisResult:
    """Worst-case and rss errors of ``tolerances`` (default: the baseline) over the workspace.

    Parameters
    ----------
    tolerances
        Tolerance of each toleranced parameter in ``problem.toleranced_parameters`` order.
        [mm, rad]
    certify
        Also prove an upper bound of every requirement's worst case over the continuous
        workspace (``bound``; see :mod:`tolalloc.certification`).
    """
    model = model or error_model(problem)
    tolerances = baseline_tolerances(problem) if tolerances is None else np.asarray(tolerances)
    lines = analysis_targets(problem, model)
    unique = list(dict.fromkeys((c, "worst-case") for c, _, _ in lines))
    unique += list(dict.fromkeys((c, "rss") for c, _, _ in lines))
    maxima = workspace_maxima(problem, model, tolerances, unique)
    index = {target: k for k, target in enumerate(unique)}
    jacobians = model.jacobian(poses_to_points(problem, maxima.poses)) if len(unique) else None
    results: list[ComponentResult] = []
    for component, method, requirement in lines:
        k = index[(component, method)]
        assert jacobians is not None
        results.append(
            ComponentResult(
                component=component,
                method=method,
                worst_case=float(maxima.values[k]),
                rss=float(maxima.values[index[(component, "rss")]]),
                at=maxima.poses[k],
                contributions=contributions(jacobians[k], tolerances, component, method),
                limit=None if requirement is None else problem.requirements[requirement].limit,
                requirement=requirement,
            )
        )
    result = AnalysisResult(problem=problem, tolerances=tolerances, results=results)
    if certify:
        from .certification import certify_results

        certify_results(problem, model, tolerances, result.results)
        result.certified = all(
            r.bound is not None and r.limit is not None and r.bound <= r.limit
            for r in result.results if r.requirement is not None
        )
    return result
