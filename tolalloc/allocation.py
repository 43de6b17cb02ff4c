"""Allocation: the least-cost tolerances that meet every requirement over the whole workspace.

The requirements hold at infinitely many poses, so the programme is solved by exchange: the
solver (:mod:`tolalloc.optimise`) sees a small active set of cuts, the workspace search
(:mod:`tolalloc.workspace`) finds the most violated requirement under the current tolerances,
its cut joins the active set, and so on until nothing is violated; a proven bound
(:mod:`tolalloc.certification`) then checks the answer over the continuous workspace.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .analysis import (
    ComponentResult,
    Conditioning,
    baseline_tolerances,
    conditioning,
    pose_dict,
    proof_dict,
    prove,
)
from .certification import converged, prepare_proofs
from .closure import NOT_PROVEN
from .errormodel import Component, ErrorModel, WorkspaceBox, error_model
from .errors import InfeasibleError, ProblemError
from .limits import meets
from .measures import Target, component_values, contributions
from .optimise import Cut, ExchangeResult, Mode, exchange
from .problem import Problem, Requirement
from .workspace import WorkspaceSearch


def requirement_cut(
    index: int,
    requirement: Requirement,
    component: Component,
    jacobian_at: NDArray,
    tolerances: NDArray,
    pose: NDArray,
    limit: float | None = None,
) -> Cut:
    """The linear (worst case) or quadratic (rss) cut of a requirement at one pose.

    Worst case of a vector component: the direction ``w`` of the largest error under the
    current tolerances gives ``sum_j |w . J_j| t_j <= limit``, valid for every tolerance vector
    because ``|e| >= w . e``.

    Parameters
    ----------
    index
        The requirement's position in the problem.
    requirement, component
        The requirement and its component.
    jacobian_at
        Sensitivities at the pose, ``(n_rows, n_toleranced)``. [internal units]
    tolerances
        The current tolerances (the direction of a vector cut). [mm, rad]
    pose
        The pose, kept with the cut. [mm, rad]
    limit
        The limit the cut holds the requirement to (default: the requirement's; lower where
        the allocation keeps a proof margin). [mm or rad]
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
        limit=requirement.limit if limit is None else limit,
        pose=np.asarray(pose),
        direction=direction,
    )


class RequirementOracle:
    """Most violated cut of every requirement under given tolerances, over the workspace.

    Parameters
    ----------
    model, box
        The error model and the workspace.
    requirements
        The requirements, in the problem's order.
    search
        The workspace search of the requirements' targets.
    """

    def __init__(self, model: ErrorModel, box: WorkspaceBox, requirements: Sequence[Requirement],
                 search: WorkspaceSearch) -> None:
        self.model = model
        self.box = box
        self.requirements = list(requirements)
        self.components = [model.component(r.output, r.component) for r in self.requirements]
        self.limits = np.array([r.limit for r in self.requirements])
        self.calls = 0
        self.seconds = 0.0
        self.search = search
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

    def keep_margin(self, which: Sequence[int], margin: float) -> None:
        """Hold the requirements ``which`` to ``(1 - margin)`` times their limits (the others
        to their limits). [-]"""
        self.limits = np.array([r.limit * (1.0 - margin if i in which else 1.0)
                                for i, r in enumerate(self.requirements)])

    def margined(self, cuts: Sequence[Cut]) -> list[Cut]:
        """``cuts`` with the limits the oracle now holds their requirements to."""
        return [replace(c, limit=float(self.limits[c.requirement])) for c in cuts]

    def violated(self, values: NDArray) -> list[int]:
        """The requirements whose worst cases ``values`` do not meet their limits."""
        return [i for i, (value, limit) in enumerate(zip(values, self.limits, strict=True))
                if not meets(value, limit)]

    def cuts_at(self, tolerances: NDArray, poses: NDArray, which: Sequence[int]) -> list[Cut]:
        """The cuts of the requirements ``which`` at their poses in ``poses``."""
        jacobians = self.model.jacobian(self.box.points(poses[list(which)]))
        return [
            requirement_cut(i, self.requirements[i], self.components[i], jacobians[k],
                            tolerances, poses[i], float(self.limits[i]))
            for k, i in enumerate(which)
        ]

    def __call__(self, tolerances: NDArray) -> list[Cut]:
        """Cuts of the violated requirements: from the grid while it finds violations (cheap,
        cached Jacobians), from the full continuous search once the grid is satisfied."""
        start = time.perf_counter()
        self.calls += 1
        cuts: list[Cut] = []
        for refine in (False, True):
            values, poses = self.maxima(tolerances, refine=refine)
            violated = self.violated(values)
            if violated:
                cuts = self.cuts_at(tolerances, poses, violated)
                break
        self.seconds += time.perf_counter() - start
        return cuts


@dataclass
class RequirementOutcome:
    """One requirement after allocation (internal units)."""

    requirement: Requirement
    result: ComponentResult
    marginal_cost: float | None  #: d(total cost)/d(limit), internal limit units.
    #: The limit the allocation held the requirement to: its own, or ``(1 - proof margin)``
    #: times it where the proof needed room. [mm or rad]
    allocated_limit: float

    @property
    def binding(self) -> bool:
        """Whether the worst case is at the allocated limit (to 1e-6)."""
        return self.result.worst_case >= self.allocated_limit * (1 - 1e-6)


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
    conditioning: Conditioning | None = None  #: Closed loops: their condition numbers.
    proof_margin: float = 0.0  #: The proof margin allowed (:data:`PROOF_MARGIN`). [-]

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
                "allocated_limit": convert(outcome.allocated_limit, r.quantity),
                "worst_case": convert(result.worst_case, r.quantity),
                "bound": None if result.bound is None else convert(result.bound, r.quantity),
                "proof": proof_dict(result),
                "certified": result.certified,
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
            "proof_margin": self.proof_margin,
            "rounds": self.rounds,
            "cuts": self.cuts,
            "notes": self.notes,
        } | ({"closure": self.conditioning.to_dict(problem)} if self.conditioning else {})


def tightest_tolerances(problem: Problem) -> NDArray:
    """The tightest tolerance each parameter can be given. [mm, rad]"""
    return np.array([s.tightest for s in problem.tolerance_specs])


def diagnose_infeasible(problem: Problem, oracle: RequirementOracle) -> list[dict[str, Any]]:
    """Least reachable error of each violated requirement, and what dominates it.

    Returns
    -------
    list of dict
        Per violated requirement: ``output``, ``component``, ``method``, ``limit`` and
        ``least_error`` (file units), ``unit``, ``at`` (the pose) and ``dominant`` (the three
        largest shares).
    """
    tightest = tightest_tolerances(problem)
    values, poses = oracle.maxima(tightest)
    names = [p.name for p in problem.toleranced_parameters]
    violated = oracle.violated(values)
    jacobians = oracle.model.jacobian(oracle.box.points(poses)) if violated else None
    diagnosis = []
    for i in violated:
        requirement = problem.requirements[i]
        assert jacobians is not None
        shares = contributions(jacobians[i], tightest, oracle.components[i], requirement.method)
        order = np.argsort(-shares)
        diagnosis.append({
            "output": requirement.output,
            "component": requirement.component,
            "method": requirement.method,
            "limit": problem.to_file_units(requirement.limit, requirement.quantity),
            "least_error": problem.to_file_units(float(values[i]), requirement.quantity),
            "unit": problem.units.unit(requirement.quantity),
            "at": pose_dict(problem, poses[i]),
            "dominant": [(names[j], float(shares[j])) for j in order[:3] if shares[j] > 0],
        })
    return diagnosis


def _requirement_lines(oracle: RequirementOracle, tolerances: NDArray, values: NDArray,
                       poses: NDArray) -> list[ComponentResult]:
    """One result line per requirement at the search's worst poses."""
    jacobians = oracle.model.jacobian(oracle.box.points(poses))
    results = []
    for i, requirement in enumerate(oracle.requirements):
        component = oracle.components[i]
        results.append(ComponentResult(
            component=component,
            method=requirement.method,
            worst_case=float(values[i]),
            rss=float(component_values(oracle.model, jacobians[i:i + 1], tolerances,
                                       [component], "rss")[0, 0]),
            at=poses[i],
            contributions=contributions(jacobians[i], tolerances, component, requirement.method),
            limit=requirement.limit,
            requirement=i,
        ))
    return results


def _check_allocatable(problem: Problem) -> None:
    if not problem.requirements:
        raise ProblemError("nothing to allocate: the problem has no [[requirements]]",
                           key="requirements", expected="at least one requirement")
    if not any(s.is_optimised for s in problem.tolerance_specs):
        raise ProblemError("nothing to allocate: no parameter has a tolerance class",
                           key="parameters",
                           expected='a parameter with tolerance = "CLASS"')


@dataclass
class _Allocated:
    """The exchange's answer and its result lines (internal to :func:`allocate`)."""

    exchange: ExchangeResult
    lines: list[ComponentResult]
    rounds: int
    cuts: int

    @property
    def tolerances(self) -> NDArray:
        return np.asarray(self.exchange.solution.tolerances, dtype=float)


PROOF_MARGIN = 0.002
"""Default share below a requirement's limit that :func:`allocate` holds it to where the proof
needs room (0.2 %). [-]

A continuous tolerance class makes the binding requirement's worst case equal its limit to
round-off, and no finite proof can show a bound that tight: where a requirement's proof has
converged (its bound within the stopping rule of the worst case) but its bound is above a limit
that the worst case meets within this margin, the allocation is made again with that
requirement held to ``(1 - margin)`` times its limit, so that a certified answer exists at a
cost within about the margin of the optimum. The answer with the margin is kept only when it
certifies more requirements; the result reports each requirement's ``allocated_limit``."""

MAX_PROOF_MARGIN = 0.05
"""Largest proof margin accepted (``--proof-margin``). [-]"""


def check_proof_margin(margin: Any) -> float:
    """A proof margin, checked: a number from 0 to :data:`MAX_PROOF_MARGIN`. [-]

    Raises
    ------
    ProblemError
        Naming ``--proof-margin`` and the bounds.
    """
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not (
            0.0 <= margin <= MAX_PROOF_MARGIN):
        raise ProblemError(f"a proof margin is a share of the limit from 0 to {MAX_PROOF_MARGIN}",
                           key="--proof-margin", found=margin,
                           expected=f"a number from 0 to {MAX_PROOF_MARGIN} (0.002 = 0.2 %)")
    return float(margin)


def needs_room(line: ComponentResult, margin: float) -> bool:
    """Whether a requirement's proof needs room below its limit: not certified although the
    proof converged (:func:`~tolalloc.certification.converged`) and the worst case meets the
    limit within ``margin`` of it. [-]"""
    if margin <= 0 or line.limit is None or line.bound is None or line.certified:
        return False
    return (line.limit * (1.0 - margin) < line.worst_case and meets(line.worst_case, line.limit)
            and converged(line.bound, line.worst_case, line.limit))


def _solve(problem: Problem, oracle: RequirementOracle, mode: Mode,
           initial_cuts: Sequence[Cut] = ()) -> tuple[ExchangeResult, list[ComponentResult]]:
    """The exchange to an optimum, and its requirement lines; InfeasibleError if none."""
    result = exchange(problem.tolerance_specs, oracle, mode=mode, initial_cuts=initial_cuts)
    if result.status == "infeasible":
        raise InfeasibleError(
            "the requirements cannot be met, even with the tightest option of every parameter",
            diagnose_infeasible(problem, oracle))
    tolerances = np.asarray(result.solution.tolerances, dtype=float)
    values, poses = oracle.maxima(tolerances)
    return result, _requirement_lines(oracle, tolerances, values, poses)


def _certify(problem: Problem, oracle: RequirementOracle, mode: Mode, found: _Allocated,
             max_rounds: int) -> _Allocated:
    """Prove the requirements; while a proof finds a violation, add its cut and exchange
    again."""
    active = list(found.exchange.cuts)
    for round_ in range(max_rounds):
        # A violation found ends that search (its pose is what the next round needs), but on
        # the last round, whose bounds are the answer's.
        proven = prove(oracle.model, oracle.box, found.tolerances, found.lines,
                       stop_at_violation=round_ < max_rounds - 1)
        found.lines = proven.lines
        if not proven.violations:
            break
        # A proof found a pose beyond the limit that the search missed: add its cut.
        poses = np.array([v.pose for v in proven.violations])
        jacobians = oracle.model.jacobian(oracle.box.points(poses))
        active += [
            requirement_cut(v.requirement, oracle.requirements[v.requirement],
                            oracle.components[v.requirement], jacobians[k], found.tolerances,
                            v.pose, float(oracle.limits[v.requirement]))
            for k, v in enumerate(proven.violations)
        ]
        result, lines = _solve(problem, oracle, mode, active)
        found = _Allocated(result, lines, found.rounds + result.rounds, len(result.cuts))
    return found


def _proven(problem: Problem, oracle: RequirementOracle, mode: Mode, found: _Allocated,
            certify: bool, max_rounds: int, margin: float, seconds: dict[str, float]
            ) -> tuple[_Allocated, list[str]]:
    """The proof step of :func:`allocate`: the answer with its proven bounds (with a proof
    margin where the proof needs room), and the notes on what is not certified. Closed loops
    are not proven (:data:`tolalloc.closure.NOT_PROVEN`)."""
    if not certify:
        return found, ["proof skipped (--no-certify): no bound was computed"]
    if oracle.model.closure is not None:
        return found, [f"{NOT_PROVEN}: the worst cases are the workspace search's, without a "
                       "bound"]
    start = time.perf_counter()
    found = _certify(problem, oracle, mode, found, max_rounds)
    found, in_vain = _with_margin(problem, oracle, mode, found, margin, max_rounds)
    seconds["certification"] = time.perf_counter() - start
    notes = uncertified_notes(problem, found.lines)
    if in_vain:
        # The margin was tried and gave the proof too little room: say so, and what to try.
        notes.append(f"allocated again {100 * margin:.3g} % below the limits of "
                     + ", ".join(found.lines[i].component.label for i in in_vain)
                     + ", their proofs still lacked room: a larger --proof-margin (at most "
                     f"{MAX_PROOF_MARGIN}) may certify them")
    return found, notes


def _with_margin(problem: Problem, oracle: RequirementOracle, mode: Mode, found: _Allocated,
                 margin: float, max_rounds: int) -> tuple[_Allocated, list[int]]:
    """The answer again with a proof margin below the limits of the requirements whose proof
    needs room (:func:`needs_room`), when that certifies more requirements; else ``found``
    (and the oracle back at the limits). Also: the requirements the margin was tried for in
    vain."""
    which = [i for i, line in enumerate(found.lines) if needs_room(line, margin)]
    if not which:
        return found, []
    oracle.keep_margin(which, margin)
    try:
        result, lines = _solve(problem, oracle, mode, oracle.margined(found.exchange.cuts))
    except InfeasibleError:
        oracle.keep_margin([], 0.0)
        return found, which
    tighter = _certify(problem, oracle, mode, _Allocated(
        result, lines, found.rounds + result.rounds, len(result.cuts)), max_rounds)
    if sum(line.certified for line in tighter.lines) > sum(line.certified for line in
                                                             found.lines):
        return tighter, []
    oracle.keep_margin([], 0.0)
    return found, which


def uncertified_notes(problem: Problem, lines: Sequence[ComponentResult]) -> list[str]:
    """What keeps each requirement from being certified, with the numbers."""
    notes = []
    for line in lines:
        if line.limit is None or line.certified:
            continue
        if line.bound is None:
            notes.append(f"{line.component.label}: not proven")
            continue
        quantity = line.component.quantity
        bound, limit, found = (f"{problem.to_file_units(v, quantity):.6g} "
                               f"{problem.units.unit(quantity)}"
                               for v in (line.bound, line.limit, line.worst_case))
        notes.append(
            f"{line.component.label}: proven bound {bound} is {line.bound / line.limit:.3g} x "
            f"its limit {limit} (worst case found {found}, "
            f"{line.worst_case / line.limit:.3g} x the limit)")
    return notes


def allocate(
    problem: Problem,
    *,
    mode: Mode = "exact",
    model: ErrorModel | None = None,
    certify: bool = True,
    max_certification_rounds: int = 10,
    proof_margin: float = PROOF_MARGIN,
) -> AllocationResult:
    """Least-cost tolerances meeting every requirement at every pose of the workspace.

    Parameters
    ----------
    problem
        The validated problem.
    mode
        ``"exact"``: discrete catalogues by an exact mixed-integer programme (zero gap);
        ``"relaxed"``: every catalogue relaxed to a continuous tolerance with the convex cost
        through its options (a lower bound).
    model
        Its error model (default: :func:`~tolalloc.errormodel.error_model`).
    certify
        Prove every requirement's bound over the continuous workspace and keep exchanging
        while a proof finds a violation.
    max_certification_rounds
        Largest number of proofs (each after an exchange that added the cuts of the
        violations the last one found).
    proof_margin
        Share below a requirement's limit that the allocation holds it to where its proof
        needs room (see :data:`PROOF_MARGIN`); 0 allocates against the limits alone. [-]

    Returns
    -------
    AllocationResult
        Tolerances, choices, costs and the requirements after allocation (internal units).

    Raises
    ------
    InfeasibleError
        When even the tightest option of every parameter violates a requirement; the
        diagnosis gives each violated requirement's least reachable error and its dominant
        parameters.
    ProblemError
        When there is nothing to allocate (no requirement, no tolerance class).
    """
    _check_allocatable(problem)
    proof_margin = check_proof_margin(proof_margin)
    clock = time.perf_counter()
    model = model or error_model(problem)
    if certify and model.closure is None:
        prepare_proofs()  # compiled while the exchange runs
    box = WorkspaceBox.of(problem)
    seconds = {"model": time.perf_counter() - clock}
    targets = [Target(model.component(r.output, r.component), r.method)
               for r in problem.requirements]
    search = WorkspaceSearch(model, box, targets, grid=problem.workspace.grid,
                             starts=problem.workspace.starts)
    oracle = RequirementOracle(model, box, problem.requirements, search)

    start = time.perf_counter()
    result, lines = _solve(problem, oracle, mode)
    found = _Allocated(result, lines, result.rounds, len(result.cuts))
    seconds["exchange"] = time.perf_counter() - start
    found, notes = _proven(problem, oracle, mode, found, certify, max_certification_rounds,
                           proof_margin, seconds)
    found_conditioning = None if model.closure is None else conditioning(
        problem, model, box, np.array([line.at for line in found.lines]))
    solution = found.exchange.solution
    # In exact mode ``relaxed_cost`` is the relaxation on the final active cuts (solved with
    # the exact programme): a valid lower bound of the exact optimum, at most the optimum of
    # ``--mode relaxed`` over the whole workspace (which needs its own, longer exchange).
    baseline_cost, baseline_feasible = _baseline(problem, oracle)
    # Duals below the solver's resolution are zeros (a requirement with slack costs nothing).
    scale = max(abs(float(solution.total_cost)), 1e-300)
    marginal = {i: (0.0 if abs(v) * problem.requirements[i].limit <= 1e-7 * scale else float(v))
                for i, v in solution.marginal_costs.items()}
    outcomes = [RequirementOutcome(requirement, line, marginal.get(i, 0.0),
                                   float(oracle.limits[i]))
                for i, (requirement, line) in enumerate(zip(problem.requirements, found.lines,
                                                            strict=True))]
    return AllocationResult(
        problem=problem,
        mode=mode,
        status="optimal",
        tolerances=found.tolerances,
        choices=list(solution.choices),
        costs=np.asarray(solution.costs, dtype=float),
        total_cost=float(solution.total_cost),
        baseline_cost=baseline_cost,
        baseline_feasible=baseline_feasible,
        relaxed_cost=float(solution.relaxed_cost),
        requirements=outcomes,
        certified=certify and all(line.certified for line in found.lines),
        marginal_cost_source=solution.marginal_cost_source,
        rounds=found.rounds,
        cuts=found.cuts,
        seconds=seconds,
        notes=notes,
        conditioning=found_conditioning,
        proof_margin=proof_margin,
    )


def _baseline(problem: Problem, oracle: RequirementOracle) -> tuple[float | None, bool | None]:
    """The baseline's cost and whether it meets every requirement (None: no baseline)."""
    specs = problem.tolerance_specs
    if any(s.baseline is None for s in specs):
        return None, None
    costs = [s.baseline_cost for s in specs]
    cost = None if any(c is None for c in costs) else float(sum(c for c in costs if c))
    tolerances = baseline_tolerances(problem)
    # Grid values are genuine values: a violation there settles it without the refinement.
    values, _ = oracle.maxima(tolerances, refine=False)
    if not oracle.violated(values):
        values, _ = oracle.maxima(tolerances)
    return cost, not oracle.violated(values)
