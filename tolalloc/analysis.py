"""Errors of a set of tolerances over the workspace: sensitivities, worst cases, rss.

The problem-level step of ``sensitivity`` and ``analyze``: it builds what the layers below need
once (the error model, the workspace box, the targets), runs the workspace search
(:mod:`tolalloc.workspace`) and the proof (:mod:`tolalloc.certification`), and returns a result
object whose ``to_dict`` gives the JSON documents in the file's units. Rendering is the CLI's
business.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .certification import ProofLine, ProvenLine, certify, prepare_proofs
from .closure import (
    ANGLE_TOLERANCE,
    LENGTH_TOLERANCE,
    NEAR_SINGULAR_CONDITION,
    NOT_PROVEN,
    SINGULAR_CONDITION,
)
from .errormodel import Component, ErrorModel, WorkspaceBox, error_model
from .errors import ProblemError
from .formatting import number, pose_text
from .limits import meets
from .measures import Target, contributions
from .names import suggest
from .problem import Method, Problem
from .units import parse_quantity
from .workspace import grid_points, workspace_maxima

# ----------------------------------------------------------------------------- sensitivity


@dataclass
class SensitivityResult:
    """Exact first-order sensitivities at one pose, in the file's units."""

    problem: Problem
    at: dict[str, float]  #: Every parameter's value. [file units]
    rows: list[str]  #: ``OUTPUT.ROW`` labels.
    parameters: list[str]  #: Toleranced parameter names.
    matrix: NDArray  #: d(row)/d(parameter), shape (rows, parameters). [file units]
    #: A line for each motion variable set outside its range (valid, but outside the workspace).
    warnings: list[str] = field(default_factory=list)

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
            raise ProblemError(f"unknown parameter {name!r}", key=f"--at {name}", found=name,
                               expected="a parameter of the problem",
                               suggestion=suggest(name, names))
        parameter = problem.parameter(name)
        if parameter.joint is not None and not parameter.is_motion:
            workspace = [p.name for p in problem.motion_parameters]
            raise ProblemError(
                f"{parameter.joint} variable {name!r} is solved by the loops, not set",
                key=f"--at {name}", found=name,
                expected="a workspace variable (" + ", ".join(workspace) + ") or a fixed "
                "parameter")
        value = parse_quantity(raw, key=f"--at {name}").to_internal(
            parameter.quantity, problem.units, key=f"--at {name}")
        point[names.index(name)] = value
    return point


def given_pose(problem: Problem, assignments: Mapping[str, Any]) -> dict[str, float]:
    """Every parameter's value in the file's units as the user wrote it: a bare number as
    given (``--at`` or the file's ``value``), a value with a unit converted once (no round
    trip through internal units, so ``30`` stays ``30``, not ``29.999999999999996``)."""
    raw_parameters = problem.data.get("parameters", {})
    out = {}
    for p in problem.parameters:
        raw = assignments.get(p.name)
        if raw is None:
            entry = raw_parameters.get(p.name)
            raw = entry.get("value") if isinstance(entry, Mapping) else entry
        if isinstance(raw, int | float) and not isinstance(raw, bool):
            out[p.name] = float(raw)
        else:
            internal = parse_quantity(raw).to_internal(p.quantity, problem.units)
            out[p.name] = problem.to_file_units(internal, p.quantity)
    return out


def outside_ranges(problem: Problem, assignments: Mapping[str, Any],
                   pose: Mapping[str, float]) -> list[str]:
    """A warning for each ``--at`` value outside its variable's range.

    Parameters
    ----------
    problem
        The problem.
    assignments
        The values given (``--at NAME=VALUE``).
    pose
        Every parameter's value, as :func:`given_pose` gives it. [file units]
    """
    warnings = []
    for name in assignments:
        parameter = problem.parameter(name)
        if parameter.range is None:
            continue
        low, high = (problem.to_file_units(v, parameter.quantity) for v in parameter.range)
        if not low <= pose[name] <= high:
            warnings.append(f"[--at {name}] {pose[name]:.6g} lies outside the range "
                            f"[{low:.6g}, {high:.6g}]: the pose is outside the workspace")
    return warnings


def sensitivity(
    problem: Problem, at: Mapping[str, Any] | None = None, model: ErrorModel | None = None
) -> SensitivityResult:
    """Exact sensitivities of every output row at a pose (default: every nominal value).

    ``at`` maps parameter names to values in the file's units (numbers, or strings with a
    unit); the result's ``at`` echoes every value as given (see :func:`given_pose`), and a
    value outside its variable's range is computed but warned about (``warnings``). For a
    closed-loop mechanism ``at`` reports the loops' unknowns as solved at the pose (a
    hexapod's leg lengths, say), and the sensitivities are those of the implicit model
    (:mod:`tolalloc.closure`).
    """
    model = model or error_model(problem)
    point = model.solve(parse_pose(problem, at or {})[None, :])[0]  # loops closed
    matrix = model.jacobian(point[None, :])[0] * model.unit_scale
    pose = given_pose(problem, at or {})
    for p, value in zip(problem.parameters, point, strict=True):
        if p.joint is not None and not p.is_motion:  # solved by the loops, not given
            pose[p.name] = problem.to_file_units(float(value), p.quantity)
    return SensitivityResult(
        problem=problem,
        at=pose,
        rows=[f"{r.output}.{r.name}" for r in model.rows],
        parameters=list(model.toleranced_names),
        matrix=matrix,
        warnings=outside_ranges(problem, at or {}, pose),
    )


# ----------------------------------------------------------------------------- closed loops


@dataclass(frozen=True)
class Conditioning:
    """How far the workspace of a closed-loop mechanism stays from its singular poses.

    Attributes
    ----------
    largest
        Largest condition number of the loops' passive Jacobian at the poses examined. [-]
    at
        The workspace pose where it occurs (motion variables). [mm, rad]
    poses
        Number of poses examined: the grid of the workspace and the result poses.
    """

    largest: float
    at: NDArray
    poses: int

    @property
    def near_singular(self) -> bool:
        """Whether a pose examined is near-singular (:data:`NEAR_SINGULAR_CONDITION`)."""
        return self.largest >= NEAR_SINGULAR_CONDITION

    def note(self, problem: Problem) -> str:
        """One sentence for a reader: the largest condition number and where."""
        where = pose_text(pose_dict(problem, self.at), 4)
        text = (f"largest condition number of the loops {number(self.largest, 3)} at {where} "
                f"({self.poses} poses examined)")
        return ("near-singular pose: " + text) if self.near_singular else text

    def to_dict(self, problem: Problem) -> dict[str, Any]:
        """The ``closure`` object of the JSON documents, in the file's units."""
        units = problem.units
        return {
            "loops": [loop.name for loop in problem.loops],
            "proof": NOT_PROVEN,
            "newton_tolerance": {
                "length": units.from_internal(LENGTH_TOLERANCE, "length"),
                "angle": units.from_internal(ANGLE_TOLERANCE, "angle"),
                "unit": {"length": units.length, "angle": units.angle},
            },
            "condition": {
                "largest": self.largest,
                "at": pose_dict(problem, self.at),
                "poses": self.poses,
                "near_singular_from": NEAR_SINGULAR_CONDITION,
                "singular_from": SINGULAR_CONDITION,
            },
            "near_singular": self.near_singular,
        }


def conditioning(problem: Problem, model: ErrorModel, box: WorkspaceBox,
                 poses: NDArray | None = None) -> Conditioning:
    """Condition numbers of the loops over the workspace grid and at given poses.

    Parameters
    ----------
    problem
        The problem; its ``[workspace] grid`` is the grid examined (corners included).
    model, box
        A closed-loop error model and its workspace.
    poses
        Further workspace poses ``(K, d)`` to examine (a result's worst-case poses). [mm, rad]

    Raises
    ------
    ProblemError
        When a pose examined is singular (see :meth:`Closure.check_conditions`).
    """
    grid = problem.workspace.grid
    d = len(box.lower)
    examined = grid_points(box.lower, box.upper, grid) if d else np.zeros((1, 0))
    if poses is not None and d and len(poses):  # without workspace variables: one pose
        examined = np.concatenate([examined, np.asarray(poses, dtype=float).reshape(-1, d)])
    points = box.points(examined)
    values = model.conditions(points)
    assert model.closure is not None
    model.closure.check_conditions(points, values)
    worst = int(np.argmax(values))
    return Conditioning(float(values[worst]), examined[worst], examined.shape[0])


def nominal_solution(problem: Problem, model: ErrorModel | None = None) -> dict[str, float]:
    """Closed loops: every actuated and passive variable solved at the nominal pose.

    The nominal pose is every parameter at its value; the values are in the file's units (a
    hexapod's leg lengths at its home pose, say). Building the model checks the loops'
    structure and solves their lattice (:meth:`tolalloc.closure.Closure.register`), so an
    error in either is raised here, located.
    """
    model = model or error_model(problem)
    solved = model.solve(WorkspaceBox.of(problem).nominal[None, :])[0]
    return {p.name: problem.to_file_units(float(v), p.quantity)
            for p, v in zip(problem.parameters, solved, strict=True) if p.joint is not None}


# ----------------------------------------------------------------------------- analyze


@dataclass
class ComponentResult:
    """Errors of one output component over the workspace (internal units)."""

    component: Component
    method: Method
    worst_case: float  #: Largest error over the workspace by ``method``. [mm or rad]
    rss: float  #: Largest root-sum-square error over the workspace. [mm or rad]
    at: NDArray  #: Pose (motion variables) attaining ``worst_case``. [mm, rad]
    contributions: NDArray  #: Share of each toleranced parameter at ``at``.
    limit: float | None = None  #: Requirement's limit. [mm or rad]
    bound: float | None = None  #: Proven upper bound of ``worst_case``. [mm or rad]
    requirement: int | None = None  #: Index in ``problem.requirements``.
    proof: ProvenLine | None = None  #: How ``bound`` was proven (method, boxes).

    @property
    def target(self) -> Target:
        return Target(self.component, self.method)

    @property
    def ok(self) -> bool | None:
        """Whether the limit is met, by the proven bound when there is one (None: no limit)."""
        if self.limit is None:
            return None
        return meets(self.bound if self.bound is not None else self.worst_case, self.limit)

    @property
    def certified(self) -> bool:
        """Whether the proven bound meets the limit (False without a bound or a limit)."""
        return self.bound is not None and self.limit is not None and meets(self.bound,
                                                                           self.limit)

    def proof_line(self) -> ProofLine:
        """This line as the proof takes it (the search's value as incumbent)."""
        return ProofLine(self.target, self.worst_case, np.asarray(self.at, dtype=float),
                         self.limit, self.requirement)

    def with_proof(self, proven: ProvenLine) -> ComponentResult:
        """This line with its proven bound (and the larger value the proof found, if any)."""
        return replace(self, bound=proven.bound, worst_case=proven.worst_case, at=proven.at,
                       proof=proven)


@dataclass
class AnalysisResult:
    """Result of :func:`analyze`."""

    problem: Problem
    tolerances: NDArray  #: Tolerance of each toleranced parameter. [mm, rad]
    results: list[ComponentResult] = field(default_factory=list)
    certified: bool = False  #: Every requirement's proven bound within its limit.
    conditioning: Conditioning | None = None  #: Closed loops: their condition numbers.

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
        } | ({"closure": self.conditioning.to_dict(problem)} if self.conditioning else {})


def pose_dict(problem: Problem, pose: NDArray) -> dict[str, float]:
    """Motion-variable pose in the file's units."""
    return {
        p.name: problem.to_file_units(float(v), p.quantity)
        for p, v in zip(problem.motion_parameters, pose, strict=True)
    }


def proof_dict(r: ComponentResult) -> dict[str, Any] | None:
    """How a line's bound was proven (``method``, ``boxes``), None without a proof."""
    return None if r.proof is None else {"method": r.proof.method, "boxes": r.proof.boxes}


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
        "proof": proof_dict(r),
        "limit": None if r.limit is None else convert(r.limit, quantity),
        "ok": r.ok,
        "certified": None if r.limit is None else r.certified,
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


def analysis_targets(problem: Problem, model: ErrorModel) -> list[tuple[Target, int | None]]:
    """The target and requirement index of every result line of ``analyze``.

    Every component of every output appears once (worst case, unless its only requirement is
    rss); each further requirement of the same component adds a line.
    """
    lines: list[tuple[Target, int | None]] = []
    for component in model.components:
        indices = [i for i, r in enumerate(problem.requirements)
                   if r.output == component.output and r.component == component.name]
        if not indices:
            lines.append((Target(component, "worst-case"), None))
        for index in indices:
            lines.append((Target(component, problem.requirements[index].method), index))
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
    problem
        The validated problem.
    tolerances
        Tolerance of each toleranced parameter in ``problem.toleranced_parameters`` order.
        [mm, rad]
    model
        Its error model (default: :func:`~tolalloc.errormodel.error_model`).
    certify
        Also prove an upper bound of every line's worst case over the continuous
        workspace (``bound``; see :mod:`tolalloc.certification`).

    Returns
    -------
    AnalysisResult
        One line per component (and per further requirement), internal units.
    """
    model = model or error_model(problem)
    if certify and model.closure is None:
        prepare_proofs()  # compiled while the workspace is searched
    box = WorkspaceBox.of(problem)
    tolerances = baseline_tolerances(problem) if tolerances is None else np.asarray(tolerances)
    lines = analysis_targets(problem, model)
    unique = list(dict.fromkeys(Target(t.component, "worst-case") for t, _ in lines))
    unique += list(dict.fromkeys(Target(t.component, "rss") for t, _ in lines))
    maxima = workspace_maxima(model, box, tolerances, unique, grid=problem.workspace.grid,
                              starts=problem.workspace.starts)
    index = {target: k for k, target in enumerate(unique)}
    jacobians = model.jacobian(box.points(maxima.poses)) if len(unique) else None
    results: list[ComponentResult] = []
    for target, requirement in lines:
        k = index[target]
        assert jacobians is not None
        results.append(ComponentResult(
            component=target.component,
            method=target.method,
            worst_case=float(maxima.values[k]),
            rss=float(maxima.values[index[Target(target.component, "rss")]]),
            at=maxima.poses[k],
            contributions=contributions(jacobians[k], tolerances, target.component,
                                        target.method),
            limit=None if requirement is None else problem.requirements[requirement].limit,
            requirement=requirement,
        ))
    result = AnalysisResult(problem=problem, tolerances=tolerances, results=results)
    if model.closure is not None:
        result.conditioning = conditioning(problem, model, box, maxima.poses)
    if certify:
        result.results = prove(model, box, tolerances, results).lines
        result.certified = all(r.certified for r in result.results if r.requirement is not None)
    return result


@dataclass
class ProvenResults:
    """Result lines with their proven bounds, and the violations the proof found."""

    lines: list[ComponentResult]
    violations: list[Any]  #: :class:`~tolalloc.certification.Violation` of requirements.


def prove(model: ErrorModel, box: WorkspaceBox, tolerances: NDArray,
          lines: Sequence[ComponentResult], *, stop_at_violation: bool = False
          ) -> ProvenResults:
    """The lines with a proven bound each (:func:`tolalloc.certification.certify`; see there
    for ``stop_at_violation``).

    A line whose proof found a larger value than the search gets that value and its pose.
    Closed loops are not proven (:data:`tolalloc.closure.NOT_PROVEN`): their lines are kept
    without a bound.
    """
    if model.closure is not None:
        return ProvenResults(list(lines), [])
    certification = certify(model, box, tolerances, [line.proof_line() for line in lines],
                            stop_at_violation=stop_at_violation)
    proven = [line.with_proof(p)
              for line, p in zip(lines, certification.lines, strict=True)]
    return ProvenResults(proven, list(certification.violations))
