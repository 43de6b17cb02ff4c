"""The allocation programme on a finite set of cuts: :func:`solve_programme`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..errors import SolverError
from ..tolerances import ToleranceSpec
from .convex import (
    _Block,
    _const_fixing,
    _convex_on,
    _Fixing,
    _lagrangian_bound,
    _marginals,
    _relaxed_blocks,
)
from .cuts import FEASIBILITY_RTOL, Cut, cut_errors
from .master import _OuterApproximation
from .presolve import _prepare, _Prepared, _tighten

__all__ = ["Mode", "ProgrammeSolution", "solve_programme"]

Mode = Literal["exact", "relaxed"]



@dataclass
class ProgrammeSolution:
    """The least-cost tolerances on a finite set of cuts.

    Attributes
    ----------
    status
        ``"optimal"`` or ``"infeasible"`` (even the tightest tolerances violate a cut).
    tolerances
        ``(n,)`` chosen tolerances [mm or rad]; for ``"infeasible"`` the tightest ones.
    choices
        Option or process name per parameter (``None`` for continuous parameters and for
        relaxed tolerances that are no option).
    costs
        ``(n,)`` cost per parameter (fixed: 0). In mode relaxed, the relaxed (envelope) costs at
        the relaxation's primal point.
    total_cost
        Sum of ``costs`` (NaN when infeasible). In mode relaxed, ``relaxed_cost`` (a proven
        lower bound of the exact optimum, at most ``sum(costs)``).
    marginal_costs
        ``{requirement: -d(total cost)/d(limit) >= 0}`` [cost per output unit].
    marginal_cost_source
        ``"exact"`` (duals of the problem itself), ``"relaxation"`` (duals of the relaxation,
        for discrete parameters) or ``"none"`` (infeasible).
    relaxed_cost
        Optimum of the convex relaxation as a proven lower bound of the exact optimum (to
        rounding): the smaller of the relaxation's primal value and the Lagrangian dual bound at
        its multipliers (see the module docstring; NaN if infeasible).
    cut_duals
        Marginal cost of each cut, aligned with the input cuts [cost per output unit], or None.
    lower_bound
        Lower bound of the optimum: the outer-approximation bound (exact choices), else
        ``relaxed_cost``, and never above ``total_cost``.
    cut_values
        The error of every cut at ``tolerances`` (``sum c t``, resp. ``sqrt(sum c t^2)``).
    violated_cuts
        Indices of the cuts violated even at the tightest tolerances (infeasible only).
    """

    status: Literal["optimal", "infeasible"]
    tolerances: np.ndarray
    choices: list[str | None]
    costs: np.ndarray
    total_cost: float
    marginal_costs: dict[int, float]
    marginal_cost_source: Literal["exact", "relaxation", "none"]
    relaxed_cost: float
    cut_duals: list[float] | None
    lower_bound: float = math.nan
    cut_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    violated_cuts: list[int] = field(default_factory=list)



def _tightest_choices(prep: _Prepared) -> list[str | None]:
    out: list[str | None] = []
    for p in prep.params:
        if p.kind == "disc":
            out.append(p.names[0])
        elif p.kind == "proc":
            out.append(min(p.processes, key=lambda q: q.lower).name)
        else:
            out.append(p.choice)
    return out


def _relaxed_choices(prep: _Prepared, t: np.ndarray,
                     weights: dict[int, np.ndarray | None]) -> list[str | None]:
    out: list[str | None] = []
    for p in prep.params:
        name = p.choice
        if p.kind == "disc":
            assert p.taus is not None
            close = np.flatnonzero(np.abs(p.taus - t[p.index]) <= 1e-9 * p.taus)
            name = p.names[int(close[0])] if close.size else None
        elif p.kind == "proc":
            w = weights.get(p.index)
            name = None
            if w is not None and np.max(w) >= 1 - 1e-6:
                name = p.processes[int(np.argmax(w))].name
        out.append(name)
    return out


def solve_programme(
    specs: Sequence[ToleranceSpec],
    cuts: Sequence[Cut],
    *,
    mode: Mode = "exact",
    feasibility_rtol: float = FEASIBILITY_RTOL,
) -> ProgrammeSolution:
    """Least-cost tolerances meeting every cut.

    Parameters
    ----------
    specs
        One specification per parameter (internal units, costs weighted).
    cuts
        The active constraints; every cut has ``len(specs)`` coefficients.
    mode
        ``"exact"``: exact optimum over the options and processes; ``"relaxed"``: the convex
        relaxation (``total_cost`` a proven lower bound of the exact optimum).
    feasibility_rtol
        A cut counts as met when its error is at most ``limit * (1 + feasibility_rtol)``.

    Returns
    -------
    ProgrammeSolution
        ``status == "infeasible"`` when even the tightest tolerances violate a cut.

    Raises
    ------
    SolverError
        A solver failed or returned an inaccurate status.
    ValueError
        Inconsistent input (coefficient count, negative coefficient, bad specification).
    """
    if mode not in ("exact", "relaxed"):
        raise ValueError(f"mode is 'exact' or 'relaxed', not {mode!r}")
    prep = _prepare(specs, cuts, feasibility_rtol)
    infeasible = _infeasible(prep, cuts, feasibility_rtol)
    if infeasible is not None:
        return infeasible
    _tighten(prep)
    has_discrete = any(spec.is_discrete for spec in specs)
    has_processes = any(spec.kind == "processes" for spec in specs)
    relax = _solve_relaxation(prep)
    if mode == "relaxed":
        per_req, per_cut = _marginals(prep, relax.mu_wc, relax.mu_rss)
        source: Literal["exact", "relaxation"] = (
            "relaxation" if has_discrete or has_processes else "exact")
        return ProgrammeSolution(
            status="optimal", tolerances=relax.t,
            choices=_relaxed_choices(prep, relax.t, relax.weights),
            costs=relax.cost, total_cost=relax.bound, marginal_costs=per_req,
            marginal_cost_source=source, relaxed_cost=relax.bound, cut_duals=per_cut,
            lower_bound=relax.bound, cut_values=cut_errors(cuts, relax.t))

    t, cost, choices, sub_wc, sub_rss, lower = _exact_optimum(prep, relax)
    if has_discrete:
        per_req, per_cut = _marginals(prep, relax.mu_wc, relax.mu_rss)
        source = "relaxation"
    else:
        per_req, per_cut = _marginals(prep, sub_wc, sub_rss)
        source = "exact"
    return ProgrammeSolution(
        status="optimal", tolerances=t, choices=choices, costs=cost,
        total_cost=float(cost.sum()), marginal_costs=per_req, marginal_cost_source=source,
        relaxed_cost=relax.bound, cut_duals=per_cut, lower_bound=min(lower, float(cost.sum())),
        cut_values=cut_errors(cuts, t))


def _infeasible(prep: _Prepared, cuts: Sequence[Cut], feasibility_rtol: float
                ) -> ProgrammeSolution | None:
    """The infeasible solution when even the tightest tolerances violate a cut, else None."""
    t_min = prep.tightest()
    if prep.meets(t_min):
        return None
    bound = 1.0 + feasibility_rtol
    r_wc, r_rss = prep.ratios(t_min)
    violated = sorted([int(prep.wc[q]) for q in np.flatnonzero(r_wc > bound)]
                      + [int(prep.rss[q]) for q in np.flatnonzero(r_rss > bound)])
    return ProgrammeSolution(
        status="infeasible", tolerances=t_min, choices=_tightest_choices(prep),
        costs=np.full(prep.n, math.nan), total_cost=math.nan, marginal_costs={},
        marginal_cost_source="none", relaxed_cost=math.nan, cut_duals=None,
        cut_values=cut_errors(cuts, t_min), violated_cuts=violated)


@dataclass
class _Relaxation:
    """The convex relaxation's solution and its proven lower bound of the exact optimum."""

    blocks: list[_Block]  # the relaxation's free tolerances
    fixing: _Fixing  # the parameters it holds constant
    slack: float  # the cuts' slack it was held to
    t: np.ndarray
    cost: np.ndarray
    mu_wc: np.ndarray
    mu_rss: np.ndarray
    weights: dict[int, np.ndarray | None]  # hull weights per parameter
    bound: float  # a proven lower bound of the exact optimum


def _solve_relaxation(prep: _Prepared) -> _Relaxation:
    """Solve the convex relaxation (again with its slivers held, should it fail)."""
    blocks, fixing, slivers = _relaxed_blocks(prep)
    # a relaxation of envelopes or hulls is held to the cuts' slack, like the exact problem it
    # bounds (a cut met with equality at the tightest tolerances then still leaves an interior);
    # a programme of continuous parameters only is the exact programme itself, held to the
    # limits
    relax_slack = prep.rho if any(b.kind != "cont" for b in blocks) else 0.0
    solved = blocks
    try:
        t_r, cost_r, mu_wc, mu_rss, weights = _convex_on(prep, blocks, fixing, relax_slack)
    except SolverError:
        if not slivers:
            raise
        # a cut met with (near) equality at the tightest tolerances left the interior point no
        # room: hold the slivers at their tightest tolerance (the bound still sees them free)
        solved = [b for b in blocks if b.param not in slivers]
        t_r, cost_r, mu_wc, mu_rss, weights = _convex_on(prep, solved, fixing, relax_slack)
    # the relaxation's primal value is only as accurate as the interior-point solution; the
    # Lagrangian dual function at its multipliers is a lower bound of the exact optimum whatever
    # their accuracy (see _lagrangian_bound), and so is the primal value whenever it is smaller
    relaxed_cost = min(float(cost_r.sum()),
                       _lagrangian_bound(prep, blocks, fixing, mu_wc, mu_rss))
    weight_map = {b.param: w for b, w in zip(solved, weights, strict=True)}
    return _Relaxation(blocks, fixing, relax_slack, t_r, cost_r, mu_wc, mu_rss, weight_map,
                       relaxed_cost)


def _exact_optimum(prep: _Prepared, relax: _Relaxation
                   ) -> tuple[np.ndarray, np.ndarray, list[str | None], np.ndarray, np.ndarray,
                              float]:
    """The exact optimum: tolerances, costs, choices, multipliers of the worst-case and rss
    rows, and a lower bound."""
    if any(p.kind in ("disc", "proc") for p in prep.params):
        oa = _OuterApproximation(prep, relax.t, relax.bound)
        point, lower = oa.run()
        return point.t, point.cost, point.choices, point.mu_wc, point.mu_rss, lower
    # every option and process is decided (by presolve): one convex programme
    blocks, fixing = relax.blocks, relax.fixing
    exact_blocks = [_Block(p.index, "cont", p.tightest, p.loosest, p.scale, model=p.model)
                    for p in prep.params if p.kind == "cont"]
    exact_fixing = _const_fixing(prep)
    same = (relax.slack == 0.0 and all(b.kind == "cont" for b in blocks)
            and len(blocks) == len(exact_blocks)
            and np.array_equal(fixing.t, exact_fixing.t)
            and np.array_equal(fixing.cost, exact_fixing.cost))
    if same:
        t, cost, sub_wc, sub_rss = relax.t, relax.cost, relax.mu_wc, relax.mu_rss
    else:
        t, cost, sub_wc, sub_rss, _ = _convex_on(prep, exact_blocks, exact_fixing)
    return t, cost, [p.choice for p in prep.params], sub_wc, sub_rss, relax.bound


