"""Error maps: the errors of a set of tolerances over a grid of two motion variables.

:func:`error_map` sweeps two motion variables over their ranges on a fine grid (every other
parameter at its ``value``) and evaluates every component of the chosen outputs at every grid
point, with one vectorised Jacobian call for the whole grid. It returns an :class:`ErrorMap`
(values in the file's units); :func:`tolalloc.report.map_plot` draws it.

Two kinds of value:

* worst case (default): ``sum_j |J_ij(q)| t_j``; for the vector components (a point's
  ``norm``, a frame's or a line's ``angle``) the exact largest length of the error vector over
  the deviation box (:func:`tolalloc.analysis.component_values`);
* signed (``signed=True``): ``J(q) . t`` with every deviation at ``+t_j`` -- what the paper's
  Fig. 4 plots; for a vector component the length of that error vector.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .analysis import baseline_tolerances
from .caps import MAX_MAP_RESOLUTION
from .errormodel import Component, WorkspaceBox, error_model
from .errors import ProblemError
from .files import read_json
from .measures import component_values
from .names import suggest
from .problem import Problem
from .progress import report

__all__ = ["ErrorMap", "MapComponent", "check_resolution", "error_map", "resolve_tolerances"]

DEFAULT_RESOLUTION = 101
#: Memory for the Jacobians of one chunk of grid points. [bytes]
CHUNK_BYTES = 64e6


@dataclass
class MapComponent:
    """One component's values over the grid, in the file's units."""

    output: str
    component: str
    quantity: str  #: ``"length"`` or ``"angle"``.
    unit: str  #: The file's unit of the values.
    values: NDArray[np.float64]  #: Shape (ny, nx): ``values[i, k]`` at ``(x[k], y[i])``.
    limit: float | None  #: Limit of this component's worst-case requirement, if any.
    vector: bool = False  #: A vector component (its value is a length, never negative).

    @property
    def label(self) -> str:
        return f"{self.output}.{self.component}"

    @property
    def min(self) -> float:
        return float(np.min(self.values))

    @property
    def max(self) -> float:
        return float(np.max(self.values))

    @property
    def argmin(self) -> tuple[int, int]:
        """(row i, column k) of the smallest value."""
        i, k = np.unravel_index(int(np.argmin(self.values)), self.values.shape)
        return int(i), int(k)

    @property
    def argmax(self) -> tuple[int, int]:
        i, k = np.unravel_index(int(np.argmax(self.values)), self.values.shape)
        return int(i), int(k)


@dataclass
class ErrorMap:
    """Result of :func:`error_map` (every value in the file's units).

    Attributes
    ----------
    x, y
        Names of the swept motion variables.
    x_values, y_values
        Grid axes, shapes (nx,) and (ny,). [file units]
    components
        One :class:`MapComponent` per component of the chosen outputs.
    fixed
        Every other motion variable's value during the sweep. [file units]
    """

    problem: Problem
    x: str
    y: str
    x_unit: str
    y_unit: str
    x_values: NDArray[np.float64]
    y_values: NDArray[np.float64]
    signed: bool
    tolerances: NDArray[np.float64]  #: Tolerances mapped, toleranced-parameter order. [mm, rad]
    tolerance_source: str  #: ``"baseline"``, a file name, or ``"given"``.
    components: list[MapComponent] = field(default_factory=list)
    fixed: dict[str, float] = field(default_factory=dict)
    png: str | None = None  #: Figure written by the caller, if any.

    @property
    def kind(self) -> str:
        return "signed error (every deviation at +tolerance)" if self.signed else \
            "worst-case error"

    def component(self, label: str) -> MapComponent:
        """The component ``OUTPUT.COMPONENT``."""
        for item in self.components:
            if item.label == label:
                return item
        raise KeyError(label)

    def where(self, index: tuple[int, int]) -> dict[str, float]:
        i, k = index
        return {self.x: float(self.x_values[k]), self.y: float(self.y_values[i])}

    def to_dict(self) -> dict[str, Any]:
        """The ``map --json`` document: extremes of every component, units, limits, fixed pose."""
        problem = self.problem
        return {
            "problem": problem.name,
            "x": self.x,
            "y": self.y,
            "signed": self.signed,
            "png": self.png,
            "tolerances": self.tolerance_source,
            "resolution": [len(self.x_values), len(self.y_values)],
            "range": {self.x: [float(self.x_values[0]), float(self.x_values[-1])],
                      self.y: [float(self.y_values[0]), float(self.y_values[-1])]},
            "units": {self.x: self.x_unit, self.y: self.y_unit},
            "fixed": dict(self.fixed),
            "components": {
                c.label: {
                    "min": c.min,
                    "max": c.max,
                    "at_min": self.where(c.argmin),
                    "at_max": self.where(c.argmax),
                    "unit": c.unit,
                    "limit": c.limit,
                }
                for c in self.components
            },
        }


# ----------------------------------------------------------------------------- tolerances


def _tolerances_from_mapping(problem: Problem, document: Mapping[str, Any],
                             source: str) -> NDArray[np.float64]:
    """Tolerances from an allocate / analyze JSON document or ``{PARAM: t}`` (file units)."""
    if "parameters" in document or "status" in document:  # allocate's JSON
        from .documents import tolerances_from_allocation

        try:
            return tolerances_from_allocation(problem, document)
        except ProblemError as error:
            raise error.located(file=None if source == "given" else source) from None
    prefix = ""
    if isinstance(document.get("tolerances"), Mapping):  # analyze's JSON
        raw = dict(document["tolerances"])
        prefix = "tolerances."
    else:
        raw = dict(document)
    values = []
    names = [p.name for p in problem.toleranced_parameters]
    for parameter in problem.toleranced_parameters:
        value = raw.get(parameter.name)
        if isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
            raise ProblemError(
                f"no usable tolerance for parameter {parameter.name!r}",
                file=source if source not in ("given", "baseline") else None,
                key=f"{prefix}{parameter.name}",
                found=value,
                expected="a tolerance >= 0 (file units) for every toleranced parameter ("
                + ", ".join(names) + ")",
            )
        values.append(problem.units.to_internal(float(value), parameter.quantity))
    return np.array(values, dtype=float)


def resolve_tolerances(problem: Problem, tolerances: Any = None) -> tuple[NDArray, str]:
    """Tolerances to analyse, in internal units, and a short description of their source.

    ``tolerances`` may be None or ``"baseline"`` (the problem's baselines); the path of a JSON
    document written by ``allocate --json`` (or ``analyze --json``); such a document already
    parsed (values in the file's units); a result object with a ``tolerances`` array
    (:class:`~tolalloc.allocation.AllocationResult`, :class:`~tolalloc.analysis.AnalysisResult`);
    or an array in ``problem.toleranced_parameters`` order, in internal units (mm, rad).
    """
    count = len(problem.toleranced_parameters)
    if tolerances is None or (isinstance(tolerances, str) and tolerances == "baseline"):
        return baseline_tolerances(problem), "baseline"
    if isinstance(tolerances, str | Path):
        path = Path(tolerances)
        document = read_json(path, option="--tolerances",
                             expected='"baseline" or a JSON file written by tolalloc allocate '
                             "--json")
        if not isinstance(document, Mapping):
            raise ProblemError("not a tolerance document", file=str(path), key="--tolerances",
                               found=type(document).__name__,
                               expected="a JSON object written by tolalloc allocate --json")
        return _tolerances_from_mapping(problem, document, str(path)), path.name
    if isinstance(tolerances, Mapping):
        return _tolerances_from_mapping(problem, tolerances, "given"), "given"
    if hasattr(tolerances, "tolerances") and not isinstance(tolerances, np.ndarray):
        tolerances = tolerances.tolerances
    array = np.asarray(tolerances, dtype=float).reshape(-1)
    if array.shape != (count,) or not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ProblemError("wrong tolerance vector", key="tolerances", found=array.tolist(),
                           expected=f"{count} finite tolerances >= 0 (mm, rad) in the order "
                           + ", ".join(p.name for p in problem.toleranced_parameters))
    return array, "given"


# ----------------------------------------------------------------------------- the map


def _check_variable(problem: Problem, name: str, option: str) -> None:
    motion = [p.name for p in problem.motion_parameters]
    if name in motion:
        return
    if name in problem.parameter_names:
        raise ProblemError(
            f"parameter {name!r} is not a motion variable (it has no range)",
            key=option, found=name,
            expected="a motion variable: " + (", ".join(motion) or "none in this problem"),
            suggestion=suggest(name, motion),
        )
    raise ProblemError(
        f"unknown variable {name!r}", key=option, found=name,
        expected="a motion variable: " + (", ".join(motion) or "none in this problem"),
        suggestion=suggest(name, motion) or suggest(name, problem.parameter_names),
    )


def default_outputs(problem: Problem) -> list[str]:
    """Every output that a requirement limits (every output when none is limited)."""
    required = {r.output for r in problem.requirements}
    names = [o.name for o in problem.outputs if o.name in required]
    return names or [o.name for o in problem.outputs]


def _select_outputs(problem: Problem, output: str | Sequence[str] | None) -> list[str]:
    if output is None:
        return default_outputs(problem)
    names = [output] if isinstance(output, str) else list(output)
    known = [o.name for o in problem.outputs]
    for name in names:
        if name not in known:
            raise ProblemError(f"unknown output {name!r}", key="--output", found=name,
                               expected="an output of the problem: " + ", ".join(known),
                               suggestion=suggest(name, known))
    return list(dict.fromkeys(names))


def _limit(problem: Problem, component: Component) -> float | None:
    for requirement in problem.requirements:
        if (requirement.output == component.output and requirement.component == component.name
                and requirement.method == "worst-case"):
            return problem.units.from_internal(requirement.limit, requirement.quantity)
    return None


def check_resolution(count: Any) -> int:
    """A map's grid points per variable, checked: a whole number from 2 to
    :data:`~tolalloc.caps.MAX_MAP_RESOLUTION` (``--resolution``).

    Raises
    ------
    ProblemError
        Naming ``--resolution`` and the bounds.
    """
    if isinstance(count, bool) or not isinstance(count, int) or not (
            2 <= count <= MAX_MAP_RESOLUTION):
        raise ProblemError(f"a map has from 2 to {MAX_MAP_RESOLUTION} grid points per variable",
                           key="--resolution", found=count,
                           expected=f"an integer from 2 to {MAX_MAP_RESOLUTION}")
    return count


def error_map(
    problem: Problem,
    x: str,
    y: str,
    *,
    output: str | Sequence[str] | None = None,
    signed: bool = False,
    tolerances: Any = None,
    resolution: int | tuple[int, int] = DEFAULT_RESOLUTION,
) -> ErrorMap:
    """Errors of every component of the chosen outputs over a grid of two motion variables.

    Parameters
    ----------
    x, y
        Two different motion variables; each is swept over its range, every other parameter
        stays at its ``value``.
    output
        An output name (or several); default: every output that a requirement limits.
    signed
        False: the worst case ``sum_j |J_ij| t_j`` (vectors: the exact largest length).
        True: ``J . t`` with every deviation at ``+t_j`` (vectors: the length of that vector).
    tolerances
        See :func:`resolve_tolerances`; default: the baseline.
    resolution
        Grid points per variable (or ``(nx, ny)``), from 2 to
        :data:`~tolalloc.caps.MAX_MAP_RESOLUTION`; the grid is evaluated in chunks, so memory
        stays bounded.

    Raises
    ------
    ProblemError
        For an unknown variable, a parameter that is not a motion variable, ``x == y``, an
        unknown output or a bad resolution (with the nearest valid name).
    """
    _check_variable(problem, x, "--x")
    _check_variable(problem, y, "--y")
    if x == y:
        others = [p.name for p in problem.motion_parameters if p.name != x]
        raise ProblemError("--x and --y are the same variable", key="--y", found=y,
                           expected="a second motion variable: " + (", ".join(others) or
                                                                    "none in this problem"),
                           suggestion=others[0] if others else None)
    nx, ny = (resolution, resolution) if isinstance(resolution, int) else tuple(resolution)
    for count in (nx, ny):
        check_resolution(count)
    outputs = _select_outputs(problem, output)
    t, source = resolve_tolerances(problem, tolerances)

    model = error_model(problem)
    names = problem.parameter_names
    px, py = problem.parameter(x), problem.parameter(y)
    assert px.range is not None and py.range is not None
    gx = np.linspace(px.range[0], px.range[1], nx)  # internal units
    gy = np.linspace(py.range[0], py.range[1], ny)
    mesh_x, mesh_y = np.meshgrid(gx, gy)  # (ny, nx)
    points = np.repeat(WorkspaceBox.of(problem).nominal[None, :], nx * ny, axis=0)
    points[:, names.index(x)] = mesh_x.ravel()
    points[:, names.index(y)] = mesh_y.ravel()
    components = [c for c in model.components if c.output in outputs]
    # The Jacobians in chunks: memory stays within CHUNK_BYTES whatever the resolution.
    size = max(1, int(CHUNK_BYTES // (8 * max(1, model.n_rows * model.n_toleranced))))
    values = np.empty((points.shape[0], len(components)))
    for first in range(0, points.shape[0], size):
        part = slice(first, first + size)
        values[part] = _values(model, model.jacobian(points[part]), t, components, signed)
        report("map", points=f"{min(first + size, len(points))}/{len(points)}")

    units = problem.units
    result = ErrorMap(
        problem=problem,
        x=x,
        y=y,
        x_unit=units.unit(px.quantity),
        y_unit=units.unit(py.quantity),
        x_values=np.array([units.from_internal(v, px.quantity) for v in gx]),
        y_values=np.array([units.from_internal(v, py.quantity) for v in gy]),
        signed=signed,
        tolerances=t,
        tolerance_source=source,
        fixed={p.name: units.from_internal(p.value, p.quantity)
               for p in problem.motion_parameters if p.name not in (x, y)},
    )
    for k, component in enumerate(components):
        scale = units.factor(component.quantity)
        result.components.append(MapComponent(
            output=component.output,
            component=component.name,
            quantity=component.quantity,
            unit=units.unit(component.quantity),
            values=values[:, k].reshape(ny, nx) / scale,
            limit=_limit(problem, component),
            vector=component.is_vector,
        ))
    return result


def _values(model: Any, jacobian: NDArray, t: NDArray, components: Sequence[Component],
            signed: bool) -> NDArray:
    """Each component's value ``(N, K)`` at Jacobians ``(N, rows, n_tol)``. [mm or rad]"""
    if not signed:
        return component_values(model, jacobian, t, components, "worst-case")
    deviation = jacobian @ t  # (N, rows): every deviation at +tolerance
    values = np.empty((jacobian.shape[0], len(components)))
    for k, component in enumerate(components):
        rows = deviation[:, list(component.rows)]
        values[:, k] = np.linalg.norm(rows, axis=1) if component.is_vector else rows[:, 0]
    return values


@dataclass(frozen=True)
class MapPairs:
    """Pairs of motion variables worth mapping (see :func:`map_pairs`)."""

    requirements: list[tuple[tuple[str, str], list[str]]]  #: ((x, y), outputs) pairs.
    twist: tuple[str, str] | None  #: The pair of the signed twist maps.


def map_pairs(problem: Problem) -> MapPairs:
    """The (x, y) pairs worth mapping: those over which the required components vary.

    ``requirements``: a list of ``((x, y), outputs)`` for the worst-case maps of the required
    outputs. The required components' relative variation (range / largest value) is measured
    on a coarse grid of every pair of motion variables; pairs are then chosen greedily, each
    the one over which the components not yet shown vary most, until every component that
    varies over some pair is shown (at most three pairs). Each map holds the outputs with a
    component varying over its pair. ``twist``: the first two motion variables (the paper's
    Fig. 4 sweeps the lead screws, the femoral-neck robot's first two), for the signed maps of
    the twist outputs. Empty / None where the problem has fewer than two motion variables.
    """
    motion = [p.name for p in problem.motion_parameters]
    if len(motion) < 2:
        return MapPairs([], None)
    outputs = default_outputs(problem)
    variation: dict[tuple[str, str], dict[str, float]] = {}
    owner: dict[str, str] = {}
    for a in range(len(motion)):
        for b in range(a + 1, len(motion)):
            coarse = error_map(problem, motion[a], motion[b], output=outputs, resolution=9)
            scores = {}
            for item in coarse.components:
                top = max(abs(item.max), abs(item.min), 1e-300)
                scores[item.label] = (item.max - item.min) / top
                owner[item.label] = item.output
            variation[motion[a], motion[b]] = scores
    varies = 1e-6
    pending = {label for scores in variation.values() for label, v in scores.items()
               if v > varies}
    chosen: list[tuple[tuple[str, str], list[str]]] = []
    while pending and len(chosen) < 3:
        pair = max(variation, key=lambda key: sum(variation[key][c] for c in pending))
        shown = {c for c, v in variation[pair].items() if v > varies}
        if not shown & pending:
            break
        names = [o for o in outputs if any(owner[c] == o for c in shown)]
        chosen.append((pair, names))
        pending -= shown
    if not chosen:
        chosen = [((motion[0], motion[1]), outputs)]
    return MapPairs(chosen, (motion[0], motion[1]))
