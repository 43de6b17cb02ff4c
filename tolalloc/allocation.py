"""Allocation: the least-cost tolerances that meet every requirement over the whole workspace.

The requirements hold at infinitely many poses, so the programme is solved by exchange: the
solver (:mod:`tolalloc.programme`) sees a small active set of cuts, the workspace search
(:mod:`tolalloc.workspace`) finds the most violated requirement under the current tolerances,
its cut joins the active set, and so on until nothing is violated; a proven bound
(:mod:`tolalloc.certification`) then checks the answer over the continuous workspace.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .analysis import (
    ComponentResult,
    WorkspaceSearch,
    baseline_tolerances,
    component_values,
    contributions,
    pose_dict,
)
from .errormodel import Component, ErrorModel, error_model, poses_to_points
from .errors import InfeasibleError, ProblemError
from .problem import Problem, Requirement
from .programme import Cut, ExchangeResult, exchange

Mode = Literal["exact", "relaxed"]
RTOL = 1e-9  #: Relative violation below which a requirement counts as met.


def requirement_component(model: ErrorModel, requirement: Requirement) -> Component:
    for component in model.components:
        if component.output == requirement.output and component.name == requirement.component:
            return component
    raise KeyError((requirement.output, requirement.component))


def requirement_cut(
    index: int,
    requirement: Requirement,
    component: Component,
    jacobian_at: NDArray,
    tolerances: NDArray,
    pose: NDArray,
) -> Cut:
    """The linear (worst case) or quadratic (rss) cut of a requirement at one pose.

    Worst case of a vector component: the direction ``w`` of the largest error under the
    current tolerances gives ``sum_j |w . J_j| t_j <= limit``, valid for every tolerance vector
    because ``|e| >= w . e``.
    """
    from .zonotope import zonotope_max_norm

    rows = jacobian_at[list(component.rows), :]
    direction = None
    if requirement.method == "rss":
        coefficients = np.sum(rows**2, axis=0)
    elif not component.is_vector:
        coefficients = np.abs(rows[0])
    else:
        direction = zonotope_max_norm(rows * tolerances).direction
        coefficients = np.abs(direction @ rows)
    return Cut(
        requirement=index,
        kind="rss" if requirement.method == "rss" else "worst-case",
        coefficients=coefficients,
        limit=requirement.limit,
        pose=np.asarray(pose),
        direction=direction,
    )


class RequirementOracle:
    """Most violated cut of every requirement under given tolerances, over the workspace."""

    def __init__(self, problem: Problem, model: ErrorModel, *, rtol: float = RTOL,
                 search: WorkspaceSearch | None = None) -> None:
        self.problem = problem
        self.model = model
        self.rtol = rtol
        self.components = [requirement_component(model, r) for r in problem.requirements]
        self.targets = [(c, r.method) for c, r in zip(self.components, problem.requirements,
                                                      strict=True)]
        self.calls = 0
        self.seconds = 0.0
        self.search = search or WorkspaceSearch(problem, model, self.targets)
        self._last: tuple[bytes, tuple[NDArray, NDArray]] | None = None

    def maxima(self, tolerances: NDArray, *, refine: bool = True) -> tuple[NDArray, NDArray]:
        """Worst case and pose of every requirement under ``tolerances`` (full search)."""
        key = np.asarray(tolerances, dtype=float).tobytes()
        if refine and self._last is not None and self._last[0] == key:
            return self._last[1]
        found = self.search.maxima(tolerances, refine=refine)
        if refine:
            self._last = (key, (found.values, found.poses))
        return found.values, found.poses

    def cuts_at(self, tolerances: NDArray, poses: NDArray, which: Sequence[int]) -> list[Cut]:
        jacobians = self.model.jacobian(poses_to_points(self.problem, poses[list(which)]))
        return [
            requirement_cut(i, self.problem.requirements[i], self.components[i], jacobians[k],
                            tolerances, poses[i])
            for k, i in enumerate(which)
        ]

    def __call__(self, tolerances: NDArray) -> list[Cut]:
        """Cuts of the violated requirements: from the grid while it finds violations (cheap,
        cached Jacobians), from the full continuous search once the grid is satisfied."""
        start = time.perf_counter()
        self.calls += 1
        limits = np.array([r.limit for r in self.problem.requirements])
        cuts: list[Cut] = []
        for refine in (False, True):
            values, poses = self.maxima(tolerances, refine=refine)
            violated = [i for i in range(len(limits)) if values[i] > limits[i] * (1 + self.rtol)]
            if violated:
                cuts = self.cuts_at(tolerances, poses, violated)
                break
        self.seconds += time.perf_counter() - start
        return cuts


@dataclass
class RequirementOutcome:
    requirement: Requirement
    result: ComponentResult
    marginal_cost: float | None  #: d(total cost)/d(limit), internal limit units.

    @property
    def binding(self) -> bool:
        return self.result.worst_case >= self.requirement.limit * (1 - 1e-6)


@dataclass
class AllocationResult:
    """Result of :func:`allocate` (internal units; ``to_dict`` gives the file's units)."""

    problem: Problem
    mode: Mode
    status: str
    tolerances: NDArray
    choices: list[str | None]
    costs: NDArray
    total_cost: float
    baseline_cost: float | None
    baseline_feasible: bool | None
    relaxed_cost: float | None
    requirements: list[RequirementOutcome] = field(default_factory=list)
    certified: bool = False
    marginal_cost_source: str = "exact"
    rounds: int = 0
    cuts: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def gap(self) -> float | None:
        if self.relaxed_cost is None or self.mode == "relaxed":
            return None
        return self.total_cost - self.relaxed_cost

    def to_dict(self) -> dict[str, Any]:
        problem = self.problem
        units = problem.units
        parameters = {}
        for p, t, choice, cost in zip(problem.toleranced_parameters, self.tolerances,
                                      self.choices, self.costs, strict=True):
            spec = p.tolerance
            assert spec is not None
            parameters[p.name] = {
                "choice": choice,
                "tolerance": units.from_internal(float(t), p.quantity),
                "cost": float(cost),
                "kind": spec.kind,
                "size": spec.size,
                "baseline_choice": spec.baseline_choice,
                "baseline_tolerance": None if spec.baseline is None else units.from_internal(
                    spec.baseline, p.quantity),
                "baseline_cost": spec.baseline_cost,
            }
        requirements = []
        for outcome in self.requirements:
            r, result = outcome.requirement, outcome.result
            convert = units.from_internal
            requirements.append({
                "output": r.output,
                "component": r.component,
                "method": r.method,
                "limit": convert(r.limit, r.quantity),
                "worst_case": convert(result.worst_case, r.quantity),
                "bound": None if result.bound is None else convert(result.bound, r.quantity),
                "at": pose_dict(problem, result.at),
                "binding": outcome.binding,
                # Cost per unit of limit: the internal derivative times internal-per-file units.
                "marginal_cost": None if outcome.marginal_cost is None
                else outcome.marginal_cost * units.factor(r.quantity),
                "contributions": {p.name: float(c) for p, c in zip(
                    problem.toleranced_parameters, result.contributions, strict=True)},
            })
        return {
            "problem": problem.name,
            "status": self.status,
            "mode": self.mode,
            "total_cost": self.total_cost,
            "baseline_cost": self.baseline_cost,
            "baseline_feasible": self.baseline_feasible,
            "relaxed_cost": self.relaxed_cost,
            "gap": self.gap,
            "marginal_cost_source": self.marginal_cost_source,
            "parameters": parameters,
            "requirements": requirements,
            "certified": self.certified,
            "rounds": self.rounds,
            "cuts": self.cuts,
            "notes": self.notes,
        }


def tightest_tolerances(problem: Problem) -> NDArray:
    return np.array([s.tightest for s in problem.tolerance_specs])


def diagnose_infeasible(
    problem: Problem, model: ErrorModel, oracle: RequirementOracle
) -> list[dict[str, Any]]:
    """Least reachable error of each violated requirement, and what dominates it."""
    tightest = tightest_tolerances(problem)
    values, poses = oracle.maxima(tightest)
    names = [p.name for p in problem.toleranced_parameters]
    jacobians = model.jacobian(poses_to_points(problem, poses)) if len(poses) else None
    diagnosis = []
    for i, requirement in enumerate(problem.requirements):
        if values[i] <= requirement.limit * (1 + RTOL):
            continue
        assert jacobians is not None
        shares = contributions(jacobians[i], tightest, oracle.components[i], requirement.method)
        order = np.argsort(-shares)
        unit = problem.units.length if requirement.quantity == "length" else problem.units.angle
        diagnosis.append({
            "output": requirement.output,
            "component": requirement.component,
            "method": requirement.method,
            "limit": problem.to_file_units(requirement.limit, requirement.quantity),
            "least_error": problem.to_file_units(float(values[i]), requirement.quantity),
            "unit": unit,
            "at": pose_dict(problem, poses[i]),
            "dominant": [(names[j], float(shares[j])) for j in order[:3] if shares[j] > 0],
        })
    return diagnosis


def _component_result(problem: Problem, model: ErrorModel, oracle: RequirementOracle,
                      tolerances: NDArray, values: NDArray,
                      poses: NDArray) -> list[ComponentResult]:
    jacobians = model.jacobian(poses_to_points(problem, poses))
    results = []
    for i, requirement in enumerate(problem.requirements):
        component = oracle.components[i]
        results.append(ComponentResult(
            component=component,
            method=requirement.method,
            worst_case=float(values[i]),
            rss=float(component_values(model, jacobians[i:i + 1], tolerances, [component],
                                       "rss")[0, 0]),
            at=poses[i],
            contributions=contributions(jacobians[i], tolerances, component, requirement.method),
            limit=requirement.limit,
            requirement=i,
        ))
    return results


def allocate(
    problem: Problem,
    *,
    mode: Mode = "exact",
    model: ErrorModel | None = None,
    certify: bool = True,
    max_certification_rounds: int = 10,
) -> AllocationResult:
    """Least-cost tolerances meeting every requirement at every pose of the workspace.

    Parameters
    ----------
    mode
        ``"exact"``: discrete catalogues by an exact mixed-integer programme (zero gap);
        ``"relaxed"``: every catalogue relaxed to a continuous tolerance with the convex cost
        through its options (a lower bound).
    certify
        Prove every requirement's bound over the continuous workspace and keep exchanging
        while a proof finds a violation.

    Raises
    ------
    InfeasibleError
        When even the tightest option of every parameter violates a requirement; the
        diagnosis gives each violated requirement's least reachable error and its dominant
        parameters.
    """
    if not problem.requirements:
        raise ProblemError("nothing to allocate: the problem has no [[requirements]]",
                           key="requirements", expected="at least one requirement")
    if not any(s.is_optimised for s in problem.tolerance_specs):
        raise ProblemError("nothing to allocate: no parameter has a tolerance class",
                           key="parameters",
                           expected='a parameter with tolerance = "CLASS"')
    clock = time.perf_counter()
    model = model or error_model(problem)
    seconds = {"model": time.perf_counter() - clock}
    specs = problem.tolerance_specs
    oracle = RequirementOracle(problem, model)

    start = time.perf_counter()
    result: ExchangeResult = exchange(specs, oracle, mode=mode)
    if result.status == "infeasible":
        raise InfeasibleError(
            "the requirements cannot be met, even with the tightest option of every parameter",
            diagnose_infeasible(problem, model, oracle),
        )
    solution = result.solution
    tolerances = np.asarray(solution.tolerances, dtype=float)
    seconds["exchange"] = time.perf_counter() - start

    values, poses = oracle.maxima(tolerances)
    outcomes_results = _component_result(problem, model, oracle, tolerances, values, poses)
    certified = False
    rounds, cuts = result.rounds, len(result.cuts)
    notes: list[str] = []
    if certify:
        from .certification import certify_results

        start = time.perf_counter()
        active = list(result.cuts)
        for _ in range(max_certification_rounds):
            violations = certify_results(problem, model, tolerances, outcomes_results)
            if not violations:
                break
            # A proof found a pose beyond the limit that the search missed: add its cut.
            poses_found = np.array([v.pose for v in violations])
            jacobians = model.jacobian(poses_to_points(problem, poses_found))
            active += [
                requirement_cut(v.requirement, problem.requirements[v.requirement],
                                oracle.components[v.requirement], jacobians[k], tolerances,
                                v.pose)
                for k, v in enumerate(violations)
            ]
            result = exchange(specs, oracle, mode=mode, initial_cuts=active)
            if result.status == "infeasible":
                raise InfeasibleError(
                    "the requirements cannot be met, even with the tightest option of every "
                    "parameter", diagnose_infeasible(problem, model, oracle))
            solution = result.solution
            tolerances = np.asarray(solution.tolerances, dtype=float)
            values, poses = oracle.maxima(tolerances)
            outcomes_results = _component_result(problem, model, oracle, tolerances, values,
                                                 poses)
            rounds += result.rounds
            cuts = len(result.cuts)
        certified = all(r.bound is not None and r.bound <= r.limit * (1 + RTOL)
                        for r in outcomes_results if r.limit is not None)
        if not certified:
            units = problem.units
            for r in outcomes_results:
                if r.bound is None or r.limit is None or r.bound <= r.limit * (1 + RTOL):
                    continue
                unit = units.length if r.component.quantity == "length" else units.angle
                convert = units.from_internal
                notes.append(
                    f"not certified: {r.component.label}'s proven bound "
                    f"{convert(r.bound, r.component.quantity):.6g} {unit} exceeds its limit "
                    f"{convert(r.limit, r.component.quantity):.6g} {unit} (its worst case found "
                    f"is {convert(r.worst_case, r.component.quantity):.6g} {unit}); either the "
                    "requirement is met with almost no margin, or the interval bound is too "
                    "loose over this workspace within the proof's budget"
                )
        seconds["certification"] = time.perf_counter() - start

    relaxed_cost = None if solution.relaxed_cost is None else float(solution.relaxed_cost)
    marginal_source = solution.marginal_cost_source
    marginal_costs = dict(solution.marginal_costs)
    # In exact mode ``relaxed_cost`` is the relaxation on the final active cuts (solved with
    # the exact programme): a valid lower bound of the exact optimum, at most the optimum of
    # ``--mode relaxed`` over the whole workspace (which needs its own, longer exchange).

    baseline_cost, baseline_feasible = _baseline(problem, model, oracle)
    # Duals below the solver's resolution are zeros (a requirement with slack costs nothing).
    scale = max(abs(float(solution.total_cost)), 1e-300)
    marginal = {i: (0.0 if abs(v) * r.limit <= 1e-7 * scale else float(v))
                for i, v in marginal_costs.items()
                for r in [problem.requirements[i]]}
    outcomes = [
        RequirementOutcome(requirement, r, marginal.get(i, 0.0))
        for i, (requirement, r) in enumerate(zip(problem.requirements, outcomes_results,
                                                 strict=True))
    ]
    return AllocationResult(
        problem=problem,
        mode=mode,
        status="optimal",
        tolerances=tolerances,
        choices=list(solution.choices),
        costs=np.asarray(solution.costs, dtype=float),
        total_cost=float(solution.total_cost),
        baseline_cost=baseline_cost,
        baseline_feasible=baseline_feasible,
        relaxed_cost=relaxed_cost,
        requirements=outcomes,
        certified=certified,
        marginal_cost_source=marginal_source,
        rounds=rounds,
        cuts=cuts,
        seconds=seconds,
        notes=notes,
    )


def _baseline(problem: Problem, model: ErrorModel,
              oracle: RequirementOracle) -> tuple[float | None, bool | None]:
    specs = problem.tolerance_specs
    if any(s.baseline is None for s in specs):
        return None, None
    costs = [s.baseline_cost for s in specs]
    cost = None if any(c is None for c in costs) else float(sum(c for c in costs if c))
    tolerances = baseline_tolerances(problem)
    limits = np.array([r.limit for r in problem.requirements])
    # Grid values are genuine values: a violation there settles it without the refinement.
    values, _ = oracle.maxima(tolerances, refine=False)
    if np.all(values <= limits * (1 + RTOL)):
        values, _ = oracle.maxima(tolerances)
    feasible = bool(np.all(values <= limits * (1 + RTOL)))
    return cost, bool(feasible)
