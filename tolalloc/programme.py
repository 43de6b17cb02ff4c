"""The optimisation programme: least-cost tolerances on a finite set of cuts, and the exchange loop.

The accuracy requirements hold at every pose of a continuous workspace, so the real constraint
set is infinite. :func:`solve_programme` solves the allocation on a *finite* set of
:class:`Cut` (one linear or quadratic constraint each); :func:`exchange` is the outer
cutting-plane loop that asks an oracle for the most violated pose and adds its cut until
nothing is violated.

Cuts (tolerances ``t_j >= 0``, coefficients ``c_j >= 0``, every quantity in internal units)::

    worst-case:  sum_j c_j t_j   <= limit
    rss:         sum_j c_j t_j^2 <= limit^2

A specification of kind ``"fixed"`` contributes its baseline tolerance to every left side and
costs nothing. A cut counts as met when its error (``sum c t``, resp. ``sqrt(sum c t^2)``) is at
most ``limit * (1 + feasibility_rtol)``, :data:`FEASIBILITY_RTOL` by default.

Methods (and what each guarantees)
----------------------------------
*Feasibility* is decided in closed form, never by a solver: every ``c_j >= 0``, so the tightest
tolerance of every parameter minimises every cut at once; the programme is feasible iff every
cut is met there.

*Presolve* (exact). An option is dropped when another one is at least as tight and at most as
expensive (a tighter tolerance never violates a cut). Bound tightening: with every other
parameter at its tightest, each cut bounds ``t_j`` from above; options and processes beyond that
bound are dropped and continuous ranges clipped. A range that collapses to its tightest value
(to 1e-9) becomes a constant -- the cut is then tight at the tightest point and leaves the
programme no interior, which interior-point solvers cannot handle.

*Continuous* parameters only (``kind == "continuous"``, or a processes class reduced to one
process): one convex programme, solved by Clarabel through cvxpy. Tolerances are scaled
(``t_j = s_j x_j``, ``s_j`` the geometric mean of the bounds), worst-case cuts are divided by
their limit, rss cuts are written as one second-order cone each, ``||sqrt(c) t|| <= limit``, and
the objective is divided by a typical cost, so that the solver works on numbers of order one.
The power model uses cvxpy's exact power cone (``approx=False``), the exponential model the
exponential cone. Clarabel is asked for 1e-10 and, should it only reach its reduced tolerances
("AlmostSolved"), re-run at 1e-9 and at its defaults; an inaccurate result is never accepted.
The interior-point solution then identifies the active cuts and bounds, and Newton's method on
the KKT equations of that active set polishes tolerances and multipliers to machine precision;
the polished point is kept only if it is a verified KKT point (multipliers >= 0, every other
cut met, bounds respected). A final uniform shrink of the free tolerances (by ~1e-10 at most)
makes the point meet every cut exactly.

*Discrete* parameters (iso286, iso492, options), *processes*, and any mix with continuous
parameters, mode ``"exact"``: outer approximation (Duran & Grossmann) with a mixed-integer
linear master solved by HiGHS at zero optimality gap (``mip_rel_gap = mip_abs_gap = 0``,
feasibility tolerances 1e-10). Each discrete parameter is one-hot binaries ``z_jk`` with
``t_j = sum_k z_jk tau_jk`` and ``t_j^2 = sum_k z_jk tau_jk^2`` (exact, so rss cuts stay
linear). A processes parameter is the disjunctive (perspective) formulation: binaries ``y_jp``,
``t_j = sum_p t_jp``, ``y_jp lower_p <= t_jp <= y_jp upper_p`` and an epigraph of the
perspective ``y f_p(t/y)`` per process. Costs of continuous tolerances and the squares
``t_j^2`` in rss cuts enter the master through tangent planes, valid under-estimators of these
convex functions, so the master optimum is a lower bound of the exact optimum. Each iteration
solves the master; if the master's own point meets every cut (to ``feasibility_rtol``) and its
true cost equals the bound (to :data:`OA_RTOL`, 1e-9 relative) it is optimal. Otherwise the
convex sub-problem with the master's choices fixed is solved as above (an assignment whose
tightest point already breaks a cut gets a "no-good" cut), and tangent planes are added at the
sub-problem's and the master's points. An assignment proposed a second time is excluded by a
no-good cut: its exact value is known, so the loop is finite whatever the precision of the
tangents. It stops when the best value found and the master bound agree to 1e-9 relative. For
discrete-only problems the master *is* the exact MILP and its choice is verified against every
cut in floating point. The result equals the enumeration of every option and process
combination with every convex sub-problem solved exactly, to 1e-9 relative; ``lower_bound``
reports the proven bound.

Mode ``"relaxed"``: every discrete catalogue becomes a continuous tolerance in
``[tightest, loosest]`` whose cost is the lower convex envelope of its (non-dominated) options
``(tau_k, cost_k)`` -- an epigraph of affine pieces; every processes class becomes the convex
hull of the union of its processes' epigraphs (the perspective formulation with ``y_jp`` in
``[0, 1]``), i.e. the greatest convex function below the cheapest process able to hold ``t``,
over the union of the ranges. Both lie below the true cost at every tolerance the exact problem
can choose, and the feasible tolerances are the same, so the relaxed optimum is a lower bound of
the exact optimum. Bound tightening only narrows the relaxed ranges, which changes nothing of
the relaxed optimum. In mode exact the relaxation is solved too (``relaxed_cost``).

The relaxation is solved by Clarabel (no Newton polish unless every block is continuous), so its
primal value is only accurate to the interior-point tolerance and may exceed the relaxed optimum
-- and with it the exact optimum -- by ~1e-8 relative (a cut met with equality at the tightest
tolerances, which leaves the relaxation no interior, made it fail or err most). Two measures:

* A relaxation with envelopes or hulls is held to the cuts' slack, ``error <= limit * (1 +
  feasibility_rtol)``, like the exact problem it bounds: it is then a relaxation of that problem
  (which may use the slack), and a cut tight at the tightest tolerances still leaves an
  interior. Its tolerances meet every cut to ``feasibility_rtol``, not exactly. A programme of
  continuous parameters only is the exact programme itself and is held to the limits. Should
  Clarabel still fail, the envelope and hull ranges narrower than 1e-6 (relative; such a cut
  squeezes them into slivers) are held at their tightest tolerance and cost, a point of the
  relaxation, and the programme is solved again.
* The *reported* relaxed cost is ``min(primal value, Lagrangian bound)``. The Lagrangian bound is
  the dual function at the relaxation's multipliers ``mu >= 0`` (whatever their accuracy),
  evaluated exactly: by weak duality, for every tolerance vector the exact problem may choose::

      cost(t) >= sum_j min_{t_j} [cost_j(t_j) + a_j t_j + q_j t_j^2] - mu . (1 + rho)

  (``a = mu_wc A``, ``q = mu_rss Q``, ``rho = feasibility_rtol``, squared for rss rows; ``A``
  and ``Q`` are normalised by the limits). The minimum is separable and taken over what the
  exact problem can choose per parameter: the options up to the tightened bound (a finite
  minimum), each process on its clipped range and every continuous range (the minimiser of
  ``f + a t + q t^2`` is bracketed by bisection, then ``q t^2`` is replaced by its tangent there,
  a valid under-estimator, and the minimum is taken in closed form); the parameters held
  constant contribute their tightest tolerance and their least cost.

Less a margin of 64 ulps of the summed magnitudes for rounding, ``relaxed_cost`` is thus a lower
bound of the exact optimum -- the optimum of the enumeration of every option and process with
the cuts met to ``feasibility_rtol`` -- to rounding (~1e-15 relative), whatever the solver's
accuracy; the primal value is taken only when it is the smaller (it then lies below the bound,
so below the exact optimum too). It is the relaxed optimum to the solver's accuracy: the bound
lies below it by the effect of the multipliers' inaccuracy (typically 1e-14 relative, ~2e-9 in
the worst random cases seen; more, up to ~1e-6, when a cut is nearly but not quite active on a
steep catalogue, whose multiplier an interior point leaves nonzero) and, for continuous-only
programmes, by ``mu . rho`` (the price of the slack, ~1e-9 relative); the primal value lies
above it by at most the solver's error. In mode relaxed ``total_cost`` is this bound, while
``tolerances`` and ``costs`` are the relaxation's primal point and its envelope costs
(``sum(costs) >= total_cost``, by the solver's accuracy).

Marginal costs
--------------
From the duals of the convex programme: the programme itself when every parameter is
continuous; the relaxation (held to the cuts' slack) when the problem has discrete parameters
(``marginal_cost_source = "relaxation"``: the exact optimum of a discrete problem is a step
function of the limits); the convex sub-problem at the optimal process choice for continuous and
processes parameters (``"exact"``). For a worst-case cut with multiplier ``lambda`` (cost per
limit unit) the marginal cost is ``lambda``; for an rss cut ``sum c t^2 <= L^2`` with multiplier
``lambda`` it is ``2 L lambda``; the solver's scaling is undone. ``cut_duals`` holds these per
cut, ``marginal_costs`` their sum per requirement: ``-d(total cost)/d(limit) >= 0``, the cost
saved per unit the limit is relaxed.
"""

from __future__ import annotations

import math
import os
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from .costs import CostModel, ExponentialCost, PowerCost, ReciprocalCost, ReciprocalSquaredCost
from .errors import SolverError
from .tolerances import Process, ToleranceSpec

__all__ = [
    "FEASIBILITY_RTOL",
    "OA_RTOL",
    "Cut",
    "ExchangeResult",
    "ProgrammeSolution",
    "cut_errors",
    "exchange",
    "solve_programme",
]

#: Relative slack within which a cut counts as met: ``error <= limit * (1 + FEASIBILITY_RTOL)``.
FEASIBILITY_RTOL = 1e-9
#: Relative agreement of bound and cost at which outer approximation stops.
OA_RTOL = 1e-9

_OA_MAX_ITERATIONS = 400
_CLARABEL_ATTEMPTS: tuple[dict[str, float], ...] = (
    {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "max_iter": 400},
    {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9, "max_iter": 400},
    {},
)
_HIGHS_OPTIONS = {"mip_rel_gap": 0.0, "mip_abs_gap": 0.0, "mip_feasibility_tolerance": 1e-10,
                  "primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10,
                  "output_flag": False}

CutKind = Literal["worst-case", "rss"]
Mode = Literal["exact", "relaxed"]


# --------------------------------------------------------------------------------------------
# Public types
# --------------------------------------------------------------------------------------------


@dataclass
class Cut:
    """One constraint of the programme: a requirement at one pose (and direction).

    Parameters
    ----------
    requirement
        Index of the requirement this cut belongs to (marginal costs are summed per index).
    kind
        ``"worst-case"``: ``sum_j c_j t_j <= limit``; ``"rss"``: ``sum_j c_j t_j^2 <= limit^2``.
    coefficients
        ``c_j >= 0`` for every parameter, ``(n,)``: ``|J_rj(q)|`` or ``|w . J_j(q)|``
        [output unit per tolerance unit] for worst case, their squares for rss.
    limit
        The requirement's limit (> 0). [output unit]
    pose
        The pose ``q`` the cut was taken at, if any (informative only).
    direction
        The unit direction ``w`` of a vector component, if any (informative only).
    """

    requirement: int
    kind: CutKind
    coefficients: np.ndarray
    limit: float
    pose: np.ndarray | None = None
    direction: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.coefficients = np.asarray(self.coefficients, dtype=float).reshape(-1)
        self.limit = float(self.limit)
        if self.kind not in ("worst-case", "rss"):
            raise ValueError(f"a cut's kind is 'worst-case' or 'rss', not {self.kind!r}")
        if not np.all(np.isfinite(self.coefficients)) or np.any(self.coefficients < 0):
            raise ValueError("cut coefficients must be finite and >= 0")
        if not (math.isfinite(self.limit) and self.limit > 0):
            raise ValueError(f"a cut's limit must be finite and > 0, not {self.limit!r}")

    def error(self, tolerances: np.ndarray) -> float:
        """The error this cut bounds under ``tolerances``: ``sum c t`` or ``sqrt(sum c t^2)``."""
        t = np.asarray(tolerances, dtype=float)
        if self.kind == "worst-case":
            return float(self.coefficients @ t)
        return math.sqrt(max(float(self.coefficients @ (t * t)), 0.0))

    def same_as(self, other: Cut) -> bool:
        """Whether ``other`` is the same constraint (kind, requirement, limit, coefficients)."""
        return (
            self.kind == other.kind
            and self.requirement == other.requirement
            and self.limit == other.limit
            and self.coefficients.shape == other.coefficients.shape
            and bool(np.allclose(self.coefficients, other.coefficients, rtol=1e-12, atol=0.0))
        )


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


@dataclass
class ExchangeResult:
    """Result of :func:`exchange`.

    Attributes
    ----------
    solution
        The programme solution of the last round.
    rounds
        Number of programmes solved.
    cuts
        The final active set of cuts.
    oracle_calls
        Number of oracle calls.
    status
        ``"optimal"`` (the oracle reports nothing violated) or ``"infeasible"``.
    """

    solution: ProgrammeSolution
    rounds: int
    cuts: list[Cut]
    oracle_calls: int
    status: Literal["optimal", "infeasible"]


def cut_errors(cuts: Sequence[Cut], tolerances: np.ndarray) -> np.ndarray:
    """The error every cut bounds under ``tolerances`` (same unit as the cut's limit)."""
    return np.array([c.error(tolerances) for c in cuts], dtype=float)


# --------------------------------------------------------------------------------------------
# Cost models: values, slopes, cvxpy expressions
# --------------------------------------------------------------------------------------------


def _power_k(model: CostModel) -> float | None:
    """Exponent ``k`` of ``a + b t^-k`` for the power-family models, None otherwise."""
    if isinstance(model, ReciprocalCost):
        return 1.0
    if isinstance(model, ReciprocalSquaredCost):
        return 2.0
    if isinstance(model, PowerCost):
        return float(model.k)
    return None


def _check_model(model: CostModel | None, parameter: str) -> CostModel:
    if model is None:
        raise ValueError(f"parameter {parameter!r} has no cost model")
    if _power_k(model) is None and not isinstance(model, ExponentialCost):
        raise ValueError(f"unsupported cost model {type(model).__name__} for {parameter!r}")
    k = _power_k(model)
    if model.b < 0 or (k is not None and k <= 0):
        raise ValueError(f"the cost model of {parameter!r} is not convex and decreasing")
    return model


def _value_slope(model: CostModel, t: float) -> tuple[float, float]:
    """Cost ``f(t)`` and slope ``f'(t)`` of a model. [cost, cost per tolerance unit]"""
    k = _power_k(model)
    if k is not None:
        v = model.b * t ** (-k)
        return model.a + v, -k * v / t
    assert isinstance(model, ExponentialCost)
    v = model.b * math.exp(-t / model.tau)
    return model.a + v, -v / model.tau


def _variable_part(model: CostModel, t: float) -> float:
    return _value_slope(model, t)[0] - model.a


# --------------------------------------------------------------------------------------------
# Problem preparation
# --------------------------------------------------------------------------------------------


@dataclass
class _Param:
    """One parameter after presolve."""

    index: int
    kind: Literal["fixed", "const", "disc", "cont", "proc"]
    tightest: float
    loosest: float
    choice: str | None = None  # const (option name / fixed baseline choice), cont (process)
    cost: float = 0.0  # const
    names: tuple[str, ...] = ()  # disc: non-dominated options, tightest first
    taus: np.ndarray | None = None
    option_costs: np.ndarray | None = None
    model: CostModel | None = None  # cont
    processes: tuple[Process, ...] = ()  # proc
    # what the relaxation is built from: every non-dominated option / every process, kept as
    # they are when bound tightening removes options or processes (the range is tightened)
    env_taus: np.ndarray | None = None
    env_costs: np.ndarray | None = None
    env_processes: tuple[Process, ...] = ()
    relax_upper: float | None = None  # loosest tolerance of the relaxation (tightened)

    @property
    def scale(self) -> float:
        if self.tightest > 0:
            return math.sqrt(self.tightest * self.loosest)
        return self.loosest if self.loosest > 0 else 1.0


def _presolve_spec(j: int, spec: ToleranceSpec) -> _Param:
    if spec.kind == "fixed":
        if spec.baseline is None:
            raise ValueError(f"fixed parameter {spec.parameter!r} has no baseline tolerance")
        b = float(spec.baseline)
        return _Param(j, "fixed", b, b, choice=spec.baseline_choice)
    if spec.is_discrete:
        if not spec.options:
            raise ValueError(f"parameter {spec.parameter!r} has no options")
        order = sorted(range(len(spec.options)),
                       key=lambda k: (spec.options[k].tolerance, spec.options[k].cost, k))
        kept = []
        cheapest = math.inf
        for k in order:  # keep an option only if it is cheaper than every tighter one
            if spec.options[k].cost < cheapest:
                kept.append(spec.options[k])
                cheapest = spec.options[k].cost
        taus = np.array([o.tolerance for o in kept])
        if len(kept) == 1:
            return _Param(j, "const", taus[0], taus[0], choice=kept[0].name, cost=kept[0].cost)
        costs = np.array([o.cost for o in kept])
        return _Param(j, "disc", float(taus[0]), float(taus[-1]),
                      names=tuple(o.name for o in kept), taus=taus, option_costs=costs,
                      env_taus=taus, env_costs=costs)
    if spec.kind == "continuous":
        if spec.lower is None or spec.upper is None or not 0 <= spec.lower <= spec.upper:
            raise ValueError(f"continuous parameter {spec.parameter!r} needs 0 <= lower <= upper")
        model = _check_model(spec.cost_model, spec.parameter)
        lo, hi = float(spec.lower), float(spec.upper)
        if lo == hi:
            return _Param(j, "const", lo, hi, cost=float(model.cost(lo)))
        return _Param(j, "cont", lo, hi, model=model)
    if spec.kind == "processes":
        if not spec.processes:
            raise ValueError(f"parameter {spec.parameter!r} has no processes")
        for p in spec.processes:
            _check_model(p.cost, f"{spec.parameter}.{p.name}")
            if not 0 <= p.lower <= p.upper:
                raise ValueError(f"process {p.name!r} of {spec.parameter!r} needs lower <= upper")
        if len(spec.processes) == 1:
            p = spec.processes[0]
            if p.lower == p.upper:
                return _Param(j, "const", p.lower, p.upper, choice=p.name,
                              cost=float(p.cost.cost(p.lower)))
            return _Param(j, "cont", p.lower, p.upper, choice=p.name, model=p.cost)
        lo = min(p.lower for p in spec.processes)
        hi = max(p.upper for p in spec.processes)
        return _Param(j, "proc", lo, hi, processes=tuple(spec.processes),
                      env_processes=tuple(spec.processes))
    raise ValueError(f"unknown tolerance kind {spec.kind!r} of {spec.parameter!r}")


@dataclass
class _Prepared:
    params: list[_Param]
    cuts: list[Cut]
    wc: np.ndarray  # indices of worst-case cuts
    rss: np.ndarray  # indices of rss cuts
    A: np.ndarray  # (len(wc), n) coefficients / limit
    Q: np.ndarray  # (len(rss), n) coefficients / limit^2
    rho: float

    @property
    def n(self) -> int:
        return len(self.params)

    def tightest(self) -> np.ndarray:
        return np.array([p.tightest for p in self.params], dtype=float)

    def loosest(self) -> np.ndarray:
        return np.array([p.loosest for p in self.params], dtype=float)

    def ratios(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Error / limit of every worst-case and rss cut under ``t``."""
        return self.A @ t, np.sqrt(np.maximum(self.Q @ (t * t), 0.0))

    def meets(self, t: np.ndarray, rho: float | None = None) -> bool:
        r_wc, r_rss = self.ratios(t)
        bound = 1.0 + (self.rho if rho is None else rho)
        return bool(np.all(r_wc <= bound) and np.all(r_rss <= bound))


def _prepare(specs: Sequence[ToleranceSpec], cuts: Sequence[Cut], rho: float) -> _Prepared:
    params = [_presolve_spec(j, s) for j, s in enumerate(specs)]
    n = len(params)
    for i, c in enumerate(cuts):
        if c.coefficients.shape != (n,):
            raise ValueError(f"cut {i} has {c.coefficients.size} coefficients, expected {n}")
    wc = np.array([i for i, c in enumerate(cuts) if c.kind == "worst-case"], dtype=int)
    rss = np.array([i for i, c in enumerate(cuts) if c.kind == "rss"], dtype=int)
    A = np.array([cuts[i].coefficients / cuts[i].limit for i in wc]).reshape(len(wc), n)
    Q = np.array([cuts[i].coefficients / cuts[i].limit ** 2 for i in rss]).reshape(len(rss), n)
    return _Prepared(params, list(cuts), wc, rss, A, Q, rho)


def _tighten(prep: _Prepared) -> None:
    """Exact bound tightening: the loosest tolerance each parameter may take on its own.

    With every other parameter at its tightest (which minimises every cut), a cut bounds
    ``t_j``; options and processes above that bound can never be feasible and are removed, and
    a continuous range is clipped. A range that collapses (to 1e-9 relative) becomes a
    constant: the cut is then tight at the tightest point and leaves no interior, which an
    interior-point solver cannot handle. The relaxation keeps every option and process and only
    gets the tightened range (``relax_upper``), which changes nothing of its optimum. Requires
    ``prep.meets(prep.tightest())``.
    """
    lo = prep.tightest()
    room_wc = (1.0 + prep.rho) - prep.A @ lo
    room_rss = (1.0 + prep.rho) ** 2 - prep.Q @ (lo * lo)
    for j, p in enumerate(prep.params):
        if p.kind in ("fixed", "const"):
            continue
        t_max = math.inf
        for q in np.flatnonzero(prep.A[:, j] > 0):
            t_max = min(t_max, lo[j] + max(room_wc[q], 0.0) / prep.A[q, j])
        for q in np.flatnonzero(prep.Q[:, j] > 0):
            t_max = min(t_max, math.sqrt(lo[j] ** 2 + max(room_rss[q], 0.0) / prep.Q[q, j]))
        if t_max >= p.loosest:
            continue
        p = replace(p, relax_upper=t_max)
        collapsed = t_max <= p.tightest * (1 + 1e-9)
        if p.kind == "disc":
            assert p.taus is not None and p.option_costs is not None
            all_taus, all_costs = p.taus, p.option_costs
            keep = all_taus <= t_max
            keep[0] = True
            if keep.sum() == 1:
                p = replace(p, kind="const", loosest=p.tightest, choice=p.names[0],
                            cost=float(all_costs[0]))
            else:
                p = replace(p, taus=all_taus[keep], option_costs=all_costs[keep],
                            names=tuple(np.array(p.names, dtype=object)[keep]),
                            loosest=float(all_taus[keep][-1]))
        elif p.kind == "cont":
            assert p.model is not None
            if collapsed:
                p = replace(p, kind="const", loosest=p.tightest,
                            cost=float(p.model.cost(p.tightest)))
            else:
                p = replace(p, loosest=t_max)
        else:
            procs = [pr if pr.upper <= t_max else replace(pr, upper=max(t_max, pr.lower))
                     for pr in p.processes if pr.lower <= t_max]
            if len(procs) == 1 and (collapsed or procs[0].upper <= procs[0].lower * (1 + 1e-9)):
                pr = procs[0]
                p = replace(p, kind="const", tightest=pr.lower, loosest=pr.lower,
                            choice=pr.name, cost=float(pr.cost.cost(pr.lower)))
            elif len(procs) == 1:
                pr = procs[0]
                p = replace(p, kind="cont", tightest=pr.lower, loosest=pr.upper,
                            choice=pr.name, model=pr.cost)
            else:
                p = replace(p, processes=tuple(procs), loosest=max(pr.upper for pr in procs))
        prep.params[j] = p


# --------------------------------------------------------------------------------------------
# Solver plumbing
# --------------------------------------------------------------------------------------------

_HIGHS_LOCK = threading.Lock()
_HIGHS_QUIET = False


def _quiet_highs() -> None:
    """Construct HiGHS once with file descriptor 1 closed.

    HiGHS prints a banner on the C-level stdout the first time it is constructed in a process,
    before any option can switch its output off; that would corrupt ``--json`` output.
    """
    global _HIGHS_QUIET
    if _HIGHS_QUIET:
        return
    with _HIGHS_LOCK:
        if _HIGHS_QUIET:
            return
        import highspy

        try:
            sys.stdout.flush()
            saved = os.dup(1)
        except (OSError, ValueError, AttributeError):  # no usable fd 1: nothing to protect
            highspy.Highs()
            _HIGHS_QUIET = True
            return
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 1)
            highspy.Highs()
            try:
                import ctypes

                ctypes.CDLL(None).fflush(None)
            except (OSError, AttributeError):  # pragma: no cover - non-POSIX C library
                pass
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)
        _HIGHS_QUIET = True


def _solve(problem: Any, solver: str) -> None:
    """Solve a cvxpy problem with Clarabel or HiGHS; raise SolverError unless optimal/infeasible.

    Clarabel is first asked for 1e-10 (gap and feasibility); if it only reaches its reduced
    tolerances ("AlmostSolved") the same compiled data is solved again at 1e-9, then at its
    defaults (1e-8), and only a fully solved result is handed back to cvxpy -- an inaccurate
    one is never accepted.
    """
    import cvxpy as cp

    try:
        if solver == "CLARABEL":
            data, chain, inverse = problem.get_problem_data(cp.CLARABEL, solver_opts={})
            raw: Any = None
            for options in _CLARABEL_ATTEMPTS:
                raw = chain.solve_via_data(problem, data, False, False, dict(options))
                if str(raw.status) in ("Solved", "PrimalInfeasible", "DualInfeasible"):
                    break
            else:
                raise SolverError(f"Clarabel returned status {str(raw.status)!r}")
            problem.unpack_results(raw, chain, inverse)
        else:
            _quiet_highs()
            problem.solve(solver=cp.HIGHS, **_HIGHS_OPTIONS)
    except cp.error.SolverError as exc:
        raise SolverError(f"{solver} failed: {exc}") from exc
    if problem.status not in (cp.OPTIMAL, cp.INFEASIBLE):
        raise SolverError(f"{solver} returned status {problem.status!r}")


# --------------------------------------------------------------------------------------------
# Convex programme (continuous, relaxation, sub-problems of outer approximation)
# --------------------------------------------------------------------------------------------


@dataclass
class _Block:
    """A free tolerance of the convex programme."""

    param: int  # index into the parameter list
    kind: Literal["cont", "env", "hull"]
    lower: float
    upper: float
    scale: float
    model: CostModel | None = None
    slopes: np.ndarray | None = None  # env: cost >= slopes * t + intercepts
    intercepts: np.ndarray | None = None
    processes: tuple[Process, ...] = ()


@dataclass
class _ConvexResult:
    t: np.ndarray  # free tolerances, aligned with the blocks
    costs: np.ndarray  # cost of each block at t
    mu_wc: np.ndarray  # multipliers of the (normalised) worst-case rows, cost per unit ratio
    mu_rss: np.ndarray
    hull_weights: list[np.ndarray | None]


def _lower_hull(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Affine pieces (slopes, intercepts) of the lower convex envelope of points, x increasing."""
    hull: list[int] = []
    for i in range(len(x)):
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            cross = (x[b] - x[a]) * (y[i] - y[a]) - (y[b] - y[a]) * (x[i] - x[a])
            if cross <= 0:  # b is on or above the chord a-i
                hull.pop()
            else:
                break
        hull.append(i)
    hx, hy = x[hull], y[hull]
    slopes = np.diff(hy) / np.diff(hx)
    return slopes, hy[:-1] - slopes * hx[:-1]


#: A relaxed range narrower than this (relative) is a sliver: it arises when a cut is met with
#: (near) equality at the tightest tolerances, and may leave the interior-point method no room.
_SLIVER_RTOL = 1e-6


def _relaxed_blocks(prep: _Prepared) -> tuple[list[_Block], _Fixing, set[int]]:
    """The relaxation's free tolerances, the values of the parameters it holds constant, and
    the slivers among the free ones.

    Built from every non-dominated option (envelope) and every process (hull), on the
    tightened range; a range that collapsed (to 1e-9) is the constant at the tightest
    tolerance, with the least cost the exact problem can have in that range (the cheapest option
    or process able to hold a tolerance of the range): a tighter tolerance never violates a cut,
    so the constant stays a relaxation. An envelope or hull range narrower than
    :data:`_SLIVER_RTOL` is a *sliver* (its parameter index is in the returned set, and
    ``fixing`` holds its tightest tolerance and the cost there): should the relaxation fail,
    it is solved again with the slivers held there, a point of the relaxation, while the
    Lagrangian bound, which takes the minimum over the range exactly, still sees them free.
    """
    fixing = _const_fixing(prep)
    blocks = []
    slivers: set[int] = set()
    for p in prep.params:
        upper = p.relax_upper if p.relax_upper is not None else p.loosest
        if p.env_taus is not None:
            assert p.env_costs is not None
            upper = min(upper, float(p.env_taus[-1]))
            if upper <= p.tightest * (1 + 1e-9):
                # the cheapest option the exact problem may still choose (the tightest one,
                # unless options lie within 1e-9 of it)
                reach = upper * (1 + 1e-12)  # rounding in the tightening only weakens
                fixing.t[p.index] = p.tightest
                fixing.cost[p.index] = float(np.min(p.env_costs[p.env_taus <= reach],
                                                    initial=p.env_costs[0]))
                continue
            slopes, intercepts = _lower_hull(p.env_taus, p.env_costs)
            blocks.append(_Block(p.index, "env", p.tightest, upper, p.scale,
                                 slopes=slopes, intercepts=intercepts))
            if upper <= p.tightest * (1 + _SLIVER_RTOL):
                fixing.t[p.index], fixing.cost[p.index] = p.tightest, float(p.env_costs[0])
                slivers.add(p.index)
        elif p.env_processes:
            lowest = min(pr.lower for pr in p.env_processes)
            upper = min(upper, max(pr.upper for pr in p.env_processes))
            if upper <= lowest * (1 + 1e-9):
                # the cheapest any process may cost within the collapsed range (costs decrease)
                reach = upper * (1 + 1e-12)
                fixing.t[p.index] = lowest
                fixing.cost[p.index] = min(float(pr.cost.cost(min(pr.upper, reach)))
                                           for pr in p.env_processes if pr.lower <= reach)
                continue
            scale = math.sqrt(lowest * upper) if lowest > 0 else upper
            blocks.append(_Block(p.index, "hull", lowest, upper, scale,
                                 processes=p.env_processes))
            if upper <= lowest * (1 + _SLIVER_RTOL):
                fixing.t[p.index] = lowest
                fixing.cost[p.index] = min(float(pr.cost.cost(lowest))
                                           for pr in p.env_processes if pr.lower == lowest)
                slivers.add(p.index)
        elif p.kind == "cont":
            blocks.append(_Block(p.index, "cont", p.tightest, p.loosest, p.scale, model=p.model))
        elif p.kind == "const" and p.model is not None and p.relax_upper is not None:
            # a continuous range that collapsed in the tightening: its cost at the bound
            fixing.cost[p.index] = min(fixing.cost[p.index],
                                       float(p.model.cost(p.relax_upper * (1 + 1e-12))))
    return blocks, fixing, slivers


def _block_cost_scale(b: _Block) -> float:
    """A typical magnitude of the variable part of a block's cost."""
    if b.kind == "cont":
        assert b.model is not None
        v = _variable_part(b.model, b.scale)
        if v <= 1e-12 * max(b.model.b, 1e-300):
            v = _variable_part(b.model, b.lower) if b.lower > 0 else b.model.b
        return abs(v)
    if b.kind == "env":
        assert b.slopes is not None and b.intercepts is not None
        vals = b.slopes * np.array([b.lower, b.upper])[:, None] + b.intercepts
        return float(np.max(np.abs(vals)))
    scales = []
    for p in b.processes:
        s = math.sqrt(p.lower * p.upper) if p.lower > 0 else p.upper
        scales.append(abs(float(p.cost.cost(s))))
    return min(scales)


def _cost_scale(blocks: Sequence[_Block]) -> float:
    total = sum(_block_cost_scale(b) for b in blocks)
    return total if total > 0 and math.isfinite(total) else 1.0


def _shrink_to_cuts(t: np.ndarray, lower: np.ndarray, A: np.ndarray, Q: np.ndarray,
                    rhs_wc: np.ndarray, rhs_rss: np.ndarray) -> np.ndarray:
    """Scale the free tolerances down uniformly (never below ``lower``) until every row holds."""
    for _ in range(3):
        theta = 1.0
        lw, lr = A @ t, Q @ (t * t)
        with np.errstate(divide="ignore", invalid="ignore"):
            if lw.size:
                bad = lw > rhs_wc
                if np.any(bad):
                    theta = min(theta, float(np.min(np.maximum(rhs_wc[bad], 0) / lw[bad])))
            if lr.size:
                bad = lr > rhs_rss
                if np.any(bad):
                    theta = min(theta, float(np.min(np.sqrt(np.maximum(rhs_rss[bad], 0)
                                                            / lr[bad]))))
        if theta >= 1.0:
            break
        t = np.maximum(lower, t * theta * (1 - 1e-15))
    return t


def _model_derivatives(models: Sequence[CostModel], t: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Values, first and second derivatives of the models at ``t``."""
    f = np.empty(len(models))
    d1 = np.empty(len(models))
    d2 = np.empty(len(models))
    for j, model in enumerate(models):
        k = _power_k(model)
        if model.b == 0:
            f[j], d1[j], d2[j] = model.a, 0.0, 0.0
        elif k is not None:
            v = model.b * t[j] ** (-k)
            f[j], d1[j], d2[j] = model.a + v, -k * v / t[j], k * (k + 1) * v / t[j] ** 2
        else:
            assert isinstance(model, ExponentialCost)
            v = model.b * math.exp(-t[j] / model.tau)
            f[j], d1[j], d2[j] = model.a + v, -v / model.tau, v / model.tau**2
    return f, d1, d2


def _kkt_polish(models: Sequence[CostModel], s: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                As: np.ndarray, Qs: np.ndarray, rw: np.ndarray, rr: np.ndarray, c0: float,
                x0: np.ndarray, mu_w: np.ndarray, mu_r: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Newton's method on the KKT equations of the active set that the interior point found.

    Works in the solver's scaled space (``x = t / s``, rows ``As x <= rw``, ``Qs x^2 <= rr``,
    objective ``sum f(s x) / c0``). The active set (cuts and bounds) is guessed from the
    interior-point solution and corrected by a few primal-dual active-set passes (a variable
    leaving its box is fixed at the bound, a violated cut joins, a negative multiplier leaves).
    Returns ``(x, mu_w, mu_r)`` to machine precision when the final point is a verified KKT
    point, else None: the caller then keeps the interior-point solution.
    """
    xl, xu = lo / s, hi / s
    n = x0.size
    mu_all = np.concatenate([mu_w, mu_r])
    # multipliers of a normalised programme are of order one; below 1e-6 all are noise
    top = max(float(np.max(mu_all)) if mu_all.size else 0.0, 1e-6)
    # interior-point indicator: a row is active when its multiplier exceeds its slack
    act_w = set(np.flatnonzero(mu_w / top > np.maximum(rw - As @ x0, 0.0)).tolist())
    act_r = set(np.flatnonzero(mu_r / top > np.maximum(rr - Qs @ (x0 * x0), 0.0)).tolist())
    at_lo = x0 <= xl * (1 + 1e-7)
    at_hi = (x0 >= xu * (1 - 1e-7)) & ~at_lo
    x = np.clip(x0, xl, xu)
    lam_w, lam_r = mu_w.copy(), mu_r.copy()

    def derivs(xv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, d1, d2 = _model_derivatives(models, xv * s)
        return d1 * s / c0, d2 * s * s / c0

    def newton(x: np.ndarray, free: np.ndarray, aw: np.ndarray, ar: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        x = np.where(at_lo, xl, np.where(at_hi, xu, x))
        lw, lr = lam_w[aw].copy(), lam_r[ar].copy()
        nf, na = free.size, aw.size + ar.size
        if na > nf:
            return None
        for _ in range(40):
            g1, g2 = derivs(x)
            G = np.vstack([As[aw], 2.0 * Qs[ar] * x]) if na else np.zeros((0, n))
            lam = np.concatenate([lw, lr])
            r1 = (g1 + lam @ G)[free]
            r2 = np.concatenate([As[aw] @ x - rw[aw], Qs[ar] @ (x * x) - rr[ar]])
            size = max(float(np.max(np.abs(g1[free]), initial=0.0)), 1e-300)
            err = max(float(np.max(np.abs(r1), initial=0.0)) / size,
                      float(np.max(np.abs(r2), initial=0.0)))
            if err < 1e-14 or nf == 0:
                return x, lw, lr
            H = np.diag(g2[free] + (2.0 * lr @ Qs[ar][:, free] if ar.size else 0.0))
            GF = G[:, free]
            K = np.block([[H, GF.T], [GF, np.zeros((na, na))]])
            try:
                step = np.linalg.solve(K, -np.concatenate([r1, r2]))
            except np.linalg.LinAlgError:
                return None
            if not np.all(np.isfinite(step)):
                return None
            dx = step[:nf]
            alpha = 1.0
            while np.any(x[free] + alpha * dx <= 0.5 * x[free]) and alpha > 1e-6:
                alpha /= 2  # stay in the domain t > 0 of the cost models
            if np.any(x[free] + alpha * dx <= 0):
                return None
            x = x.copy()
            x[free] += alpha * dx
            lw = lw + alpha * step[nf: nf + aw.size]
            lr = lr + alpha * step[nf + aw.size:]
        return x if err < 1e-11 else None, lw, lr  # type: ignore[return-value]

    g1_0, g2_0 = derivs(x)
    # a tolerance whose cost is flat (an exponential cost far in its tail) has no unique optimum
    # unless a cut holds it; it is parked at the interior-point value
    flat_scale = max(float(np.max(np.abs(g1_0))), 1e-300)
    parked = (np.abs(g1_0) <= 1e-12 * flat_scale) & (g2_0 <= 1e-12 * flat_scale)
    start = x.copy()
    for _ in range(min(40, 2 * (n + len(rw) + len(rr)) + 2)):
        free = np.flatnonzero(~at_lo & ~at_hi & ~parked)
        aw = np.array(sorted(act_w), dtype=int)
        ar = np.array(sorted(act_r), dtype=int)
        out = newton(start, free, aw, ar)
        if out is None or out[0] is None:
            return None
        x, lw, lr = out
        lam_w[:] = 0.0
        lam_r[:] = 0.0
        lam_w[aw] = lw
        lam_r[ar] = lr
        g1, _ = derivs(x)
        grad = g1 + lam_w @ As + lam_r @ (2.0 * Qs * x)  # = bound multiplier at a lower bound
        tol = 1e-9 * max(1.0, top)
        # the worst violation of the KKT conditions, corrected one at a time
        worst, fix = 0.0, None
        for j in free:  # a free variable that left its box is fixed at the bound
            if x[j] < xl[j] * (1 - 1e-12) and (xl[j] - x[j]) / xl[j] > worst:
                worst, fix = (xl[j] - x[j]) / xl[j], ("lo", j)
            elif x[j] > xu[j] * (1 + 1e-12) and (x[j] - xu[j]) / xu[j] > worst:
                worst, fix = (x[j] - xu[j]) / xu[j], ("hi", j)
        for j in np.flatnonzero(at_lo | at_hi):  # a bound pushing the wrong way is released
            v = -grad[j] if at_lo[j] else grad[j]
            if v > tol and v / max(top, 1.0) > worst:
                worst, fix = v / max(top, 1.0), ("free", j)
        viol_w = As @ x - rw
        viol_r = Qs @ (x * x) - rr
        for q in np.flatnonzero(viol_w > 1e-12):
            if q not in act_w and viol_w[q] > worst:
                worst, fix = viol_w[q], ("row_w", q)
        for q in np.flatnonzero(viol_r > 1e-12):
            if q not in act_r and viol_r[q] > worst:
                worst, fix = viol_r[q], ("row_r", q)
        for q, v in zip(aw, lw, strict=True):
            if v < -tol and -v / max(top, 1.0) > worst:
                worst, fix = -v / max(top, 1.0), ("drop_w", q)
        for q, v in zip(ar, lr, strict=True):
            if v < -tol and -v / max(top, 1.0) > worst:
                worst, fix = -v / max(top, 1.0), ("drop_r", q)
        if fix is None:
            return np.clip(x, xl, xu), np.maximum(lam_w, 0.0), np.maximum(lam_r, 0.0)
        what, k = fix
        if what == "lo":
            at_lo[k] = True
        elif what == "hi":
            at_hi[k] = True
        elif what == "free":
            at_lo[k] = at_hi[k] = False
        elif what == "row_w":
            act_w.add(int(k))
        elif what == "row_r":
            act_r.add(int(k))
        elif what == "drop_w":
            act_w.discard(int(k))
        else:
            act_r.discard(int(k))
    return None


def _solve_convex(blocks: Sequence[_Block], A: np.ndarray, Q: np.ndarray,
                  rhs_wc: np.ndarray, rhs_rss: np.ndarray) -> _ConvexResult:
    """Minimise the blocks' costs s.t. ``A t <= rhs_wc``, ``Q t^2 <= rhs_rss`` (Clarabel).

    ``A`` and ``Q`` are normalised by the limits (rows of order one); their columns are the
    blocks. Rows without a free coefficient must have been removed by the caller.
    """
    import cvxpy as cp

    m = len(blocks)
    s = np.array([b.scale for b in blocks])
    lo = np.array([b.lower for b in blocks])
    hi = np.array([b.upper for b in blocks])
    c0 = _cost_scale(blocks)
    x = cp.Variable(m)
    constraints: list[Any] = [x >= lo / s, x <= hi / s]
    objective: list[Any] = []

    # power-family continuous costs, grouped by exponent; exponential costs
    cont = [i for i, b in enumerate(blocks) if b.kind == "cont" and b.model is not None
            and b.model.b > 0]
    by_k: dict[float, list[int]] = {}
    expo: list[int] = []
    for i in cont:
        k = _power_k(blocks[i].model)  # type: ignore[arg-type]
        if k is None:
            expo.append(i)
        else:
            by_k.setdefault(k, []).append(i)
    for k, idx in by_k.items():
        w_k = np.array([blocks[i].model.b * s[i] ** (-k) for i in idx]) / c0  # type: ignore[union-attr]
        xi = x[np.array(idx)]
        term = cp.inv_pos(xi) if k == 1.0 else cp.power(xi, -k, approx=False)
        objective.append(w_k @ term)
    if expo:
        w_e = np.array([blocks[i].model.b for i in expo]) / c0  # type: ignore[union-attr]
        r = np.array([s[i] / blocks[i].model.tau for i in expo])  # type: ignore[union-attr]
        objective.append(w_e @ cp.exp(cp.multiply(-r, x[np.array(expo)])))

    # envelopes of discrete options: epigraph of affine pieces
    env = [i for i, b in enumerate(blocks) if b.kind == "env"]
    if env:
        e = cp.Variable(len(env))
        rows, cols, sl, ic = [], [], [], []
        for q, i in enumerate(env):
            b = blocks[i]
            assert b.slopes is not None and b.intercepts is not None
            for slope, inter in zip(b.slopes, b.intercepts, strict=True):
                rows.append(q)
                cols.append(i)
                sl.append(slope * s[i] / c0)
                ic.append(inter / c0)
        P = np.zeros((len(rows), m))
        P[np.arange(len(rows)), cols] = sl
        S = np.zeros((len(rows), len(env)))
        S[np.arange(len(rows)), rows] = 1.0
        constraints.append(P @ x + np.array(ic) <= S @ e)
        objective.append(cp.sum(e))

    # convex hulls of processes: perspective formulation
    hull = [i for i, b in enumerate(blocks) if b.kind == "hull"]
    hull_vars: dict[int, tuple[Any, Any, Any]] = {}
    for i in hull:
        b = blocks[i]
        npr = len(b.processes)
        lam = cp.Variable(npr)
        xp = cp.Variable(npr)
        w = cp.Variable(npr)
        plo = np.array([p.lower for p in b.processes]) / s[i]
        phi = np.array([p.upper for p in b.processes]) / s[i]
        constraints += [lam >= 0, cp.sum(lam) == 1, cp.sum(xp) == x[i],
                        xp >= cp.multiply(plo, lam), xp <= cp.multiply(phi, lam)]
        a_part = np.array([p.cost.a for p in b.processes]) / c0
        objective.append(a_part @ lam)
        for q, p in enumerate(b.processes):
            k = _power_k(p.cost)
            if p.cost.b == 0:
                constraints.append(w[q] == 0)
            elif k is not None:
                constraints.append(cp.constraints.PowCone3D(xp[q], w[q], lam[q], k / (1 + k)))
                objective.append(p.cost.b * s[i] ** (-k) / c0 * w[q])
            else:
                assert isinstance(p.cost, ExponentialCost)
                constraints.append(cp.constraints.ExpCone(-s[i] / p.cost.tau * xp[q],
                                                          lam[q], w[q]))
                objective.append(p.cost.b / c0 * w[q])
        hull_vars[i] = (lam, xp, w)

    con_wc = con_rss = None
    if A.shape[0]:
        con_wc = (A * s) @ x <= rhs_wc
        constraints.append(con_wc)
    if Q.shape[0]:
        # one second-order cone per row, ||sqrt(Q) s x|| <= sqrt(rhs): better conditioned than
        # a sum of squares (its multiplier eta gives mu = eta / (2 sqrt(rhs)) of the squared row)
        root_rhs = np.sqrt(np.maximum(rhs_rss, 0.0))
        con_rss = cp.norm(np.sqrt(Q) * s @ cp.diag(x), 2, axis=1) <= root_rhs
        constraints.append(con_rss)
    problem = cp.Problem(cp.Minimize(cp.sum(cp.hstack(objective)) if objective else 0),
                         constraints)
    _solve(problem, "CLARABEL")
    if problem.status != cp.OPTIMAL:
        raise SolverError("Clarabel reports a feasible programme infeasible")

    xv = np.asarray(x.value, dtype=float)
    mu_w = (np.maximum(np.asarray(con_wc.dual_value, dtype=float).reshape(-1), 0.0)
            if con_wc is not None else np.zeros(0))
    mu_r = np.zeros(0)
    if con_rss is not None:
        eta = np.maximum(np.asarray(con_rss.dual_value, dtype=float).reshape(-1), 0.0)
        mu_r = np.divide(eta, 2.0 * root_rhs, out=np.zeros_like(eta), where=root_rhs > 0)
    if all(b.kind == "cont" and b.model is not None for b in blocks):
        polished = _kkt_polish([b.model for b in blocks], s, lo, hi,  # type: ignore[misc]
                               A * s, Q * s**2, rhs_wc, rhs_rss, c0, xv, mu_w, mu_r)
        if polished is not None:
            xv, mu_w, mu_r = polished
    t = np.clip(xv * s, lo, hi)
    t_raw = t.copy()
    t = _shrink_to_cuts(t, lo, A, Q, rhs_wc, rhs_rss)
    theta = np.divide(t, t_raw, out=np.ones_like(t), where=t_raw > 0)
    costs = np.zeros(m)
    weights: list[np.ndarray | None] = [None] * m
    for i, b in enumerate(blocks):
        if b.kind == "cont":
            assert b.model is not None
            costs[i] = float(b.model.cost(t[i]))
        elif b.kind == "env":
            assert b.slopes is not None and b.intercepts is not None
            costs[i] = float(np.max(b.slopes * t[i] + b.intercepts))
        else:
            lam_v, xp_v, _ = (np.asarray(v.value, dtype=float) for v in hull_vars[i])
            lam_v = np.clip(lam_v, 0.0, 1.0)
            tp = np.maximum(xp_v * s[i] * theta[i], 0.0)
            total = 0.0
            for q, p in enumerate(b.processes):
                if lam_v[q] > 1e-12:
                    tq = min(max(tp[q] / lam_v[q], p.lower), p.upper)
                    total += lam_v[q] * float(p.cost.cost(tq))
            costs[i] = total
            weights[i] = lam_v
    return _ConvexResult(t, costs, mu_w * c0, mu_r * c0, weights)


def _model_linear_min(model: CostModel, lo: float, hi: float, c: float) -> float:
    """``min f(t) + c t`` over ``[lo, hi]`` in closed form (``f`` convex and decreasing).

    The minimiser is the stationary point ``f'(t) = -c`` clipped to the interval (``hi`` when
    ``c <= 0``); the value is exact to rounding.
    """
    if model.b == 0:
        t = lo if c > 0 else hi
        return model.a + c * t
    k = _power_k(model)
    if c <= 0:
        t = hi
    elif k is not None:
        t = min(max(math.exp((math.log(k * model.b) - math.log(c)) / (k + 1.0)), lo), hi)
    else:
        assert isinstance(model, ExponentialCost)
        t = min(max(model.tau * (math.log(model.b) - math.log(model.tau * c)), lo), hi)
    value = (_value_slope(model, t)[0] if t > 0 or k is None else math.inf) + c * t
    # f >= a on t >= 0: the trivial bound when the stationary point under- or overflows
    return value if math.isfinite(value) else model.a + min(c * lo, c * hi)


def _model_quadratic_min(model: CostModel, lo: float, hi: float, c: float, q: float) -> float:
    """A lower bound of ``min f(t) + c t + q t^2`` over ``[lo, hi]`` (``q >= 0``), exact to
    rounding.

    The minimiser ``t0`` is bracketed by bisection on the increasing derivative; since
    ``q t^2 >= q (2 t0 t - t0^2)`` for every ``t``, the minimum of ``f(t) + (c + 2 q t0) t -
    q t0^2``, in closed form, is a lower bound, equal to the minimum when ``t0`` is the
    minimiser (and to second order in the error of ``t0`` otherwise).
    """
    if q <= 0:
        return _model_linear_min(model, lo, hi, c)

    def slope(t: float) -> float:
        return _value_slope(model, t)[1] + c + 2.0 * q * t

    if slope(hi) <= 0:
        t0 = hi
    elif lo > 0 and slope(lo) >= 0:
        t0 = lo
    else:
        a, b = lo, hi
        for _ in range(200):
            mid = 0.5 * (a + b)
            if mid <= a or mid >= b:
                break
            if slope(mid) > 0:
                b = mid
            else:
                a = mid
        t0 = 0.5 * (a + b) if a > 0 else b
    return _model_linear_min(model, lo, hi, c + 2.0 * q * t0) - q * t0 * t0


def _lagrangian_bound(prep: _Prepared, blocks: Sequence[_Block], fixing: _Fixing,
                      mu_wc: np.ndarray, mu_rss: np.ndarray) -> float:
    """A lower bound of the exact optimum: the Lagrangian dual function at ``mu >= 0``.

    For any multipliers ``mu_wc, mu_rss >= 0`` of the normalised rows (cost per unit ratio),
    weak duality gives, for every tolerance vector the exact problem may choose (cuts met to
    ``feasibility_rtol``, i.e. ``A t <= 1 + rho`` and ``Q t^2 <= (1 + rho)^2``)::

        cost(t) >= cost(t) + mu_wc (A t - (1 + rho)) + mu_rss (Q t^2 - (1 + rho)^2)
                >= sum_j min_{t_j} [cost_j(t_j) + a_j t_j + q_j t_j^2] - mu . (1 + rho)

    with ``a = mu_wc A``, ``q = mu_rss Q`` (both >= 0). The minimum is separable and taken
    exactly over what the exact problem can choose for each parameter: the non-dominated options
    within the (tightened) range, each process on its range clipped to the tightened bound
    (:func:`_model_quadratic_min`), the continuous range; a parameter the relaxation holds
    constant keeps its tightest tolerance (the least it can contribute to any cut, every
    coefficient being >= 0) and its constant cost (the cheapest it can cost). The result is a
    valid bound whatever the accuracy of the multipliers; it is tight when they are the
    relaxation's optimal multipliers. A margin of a few ulps of the summed magnitudes covers
    rounding.
    """
    rho = prep.rho
    free = np.array([b.param for b in blocks], dtype=int)
    const_mask = np.ones(prep.n, dtype=bool)
    const_mask[free] = False
    tc = np.where(const_mask, fixing.t, 0.0)
    a = mu_wc @ prep.A if prep.A.shape[0] else np.zeros(prep.n)
    q = mu_rss @ prep.Q if prep.Q.shape[0] else np.zeros(prep.n)
    terms = [float(np.sum(np.where(const_mask, fixing.cost, 0.0))),
             float(np.sum(np.where(const_mask, a * tc + q * tc * tc, 0.0))),
             -float(mu_wc.sum()) * (1.0 + rho), -float(mu_rss.sum()) * (1.0 + rho) ** 2]
    for b in blocks:
        p = prep.params[b.param]
        aj, qj = float(a[b.param]), float(q[b.param])
        # the options and processes beyond the tightened bound cannot be feasible; the bound
        # is widened by 1e-12 so that rounding in the tightening can only weaken the bound
        upper = b.upper * (1.0 + 1e-12)
        if b.kind == "env":
            assert p.env_taus is not None and p.env_costs is not None
            keep = p.env_taus <= upper
            keep[0] = True
            taus, costs = p.env_taus[keep], p.env_costs[keep]
            terms.append(float(np.min(costs + aj * taus + qj * taus * taus)))
        elif b.kind == "cont":
            assert b.model is not None
            terms.append(_model_quadratic_min(b.model, b.lower, b.upper, aj, qj))
        else:
            terms.append(min(_model_quadratic_min(pr.cost, pr.lower, min(pr.upper, upper),
                                                  aj, qj)
                             for pr in b.processes if pr.lower <= upper))
    value = math.fsum(terms) if all(math.isfinite(v) for v in terms) else math.nan
    if not math.isfinite(value):  # multipliers out of range: the bound at mu = 0 is finite
        if np.any(mu_wc != 0) or np.any(mu_rss != 0):
            return _lagrangian_bound(prep, blocks, fixing, np.zeros_like(mu_wc),
                                     np.zeros_like(mu_rss))
        return -math.inf
    magnitude = math.fsum(abs(v) for v in terms)
    return value - 64.0 * sys.float_info.epsilon * magnitude


@dataclass
class _Fixing:
    """Tolerances and costs of the parameters that are not free in a convex programme."""

    t: np.ndarray  # full (n,) vector, free entries arbitrary
    cost: np.ndarray  # full (n,) vector of constant costs


def _convex_on(prep: _Prepared, blocks: list[_Block], fixing: _Fixing, slack: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[np.ndarray | None]]:
    """Solve the convex programme over ``blocks`` with every other parameter at ``fixing``.

    The cuts are held to ``error <= limit * (1 + slack)``. Returns the full tolerance vector,
    full costs, multipliers of every worst-case and rss row (cost per unit of the row's
    normalised right side) and the hull weights per block.
    """
    free = np.array([b.param for b in blocks], dtype=int)
    const_mask = np.ones(prep.n, dtype=bool)
    const_mask[free] = False
    tc = np.where(const_mask, fixing.t, 0.0)
    off_wc = prep.A @ tc
    off_rss = prep.Q @ (tc * tc)
    t_full = tc.copy()
    cost_full = np.where(const_mask, fixing.cost, 0.0)
    mu_wc = np.zeros(len(prep.wc))
    mu_rss = np.zeros(len(prep.rss))
    weights: list[np.ndarray | None] = [None] * len(blocks)
    if not blocks:
        return t_full, cost_full, mu_wc, mu_rss, weights
    Af = prep.A[:, free]
    Qf = prep.Q[:, free]
    rw = np.flatnonzero(np.any(Af > 0, axis=1))
    rr = np.flatnonzero(np.any(Qf > 0, axis=1))
    res = _solve_convex(blocks, Af[rw], Qf[rr], (1.0 + slack) - off_wc[rw],
                        (1.0 + slack) ** 2 - off_rss[rr])
    t_full[free] = res.t
    cost_full[free] = res.costs
    mu_wc[rw] = res.mu_wc
    mu_rss[rr] = res.mu_rss
    return t_full, cost_full, mu_wc, mu_rss, res.hull_weights


def _marginals(prep: _Prepared, mu_wc: np.ndarray, mu_rss: np.ndarray
               ) -> tuple[dict[int, float], list[float]]:
    """Per-cut and per-requirement marginal costs from normalised-row multipliers."""
    per_cut = [0.0] * len(prep.cuts)
    for q, i in enumerate(prep.wc):
        per_cut[i] = float(mu_wc[q]) / prep.cuts[i].limit
    for q, i in enumerate(prep.rss):
        per_cut[i] = 2.0 * float(mu_rss[q]) / prep.cuts[i].limit
    per_req: dict[int, float] = {}
    for cut, value in zip(prep.cuts, per_cut, strict=True):
        per_req[cut.requirement] = per_req.get(cut.requirement, 0.0) + value
    return per_req, per_cut


def _const_fixing(prep: _Prepared) -> _Fixing:
    t = np.array([p.tightest for p in prep.params], dtype=float)
    cost = np.array([p.cost if p.kind == "const" else 0.0 for p in prep.params], dtype=float)
    return _Fixing(t, cost)


# --------------------------------------------------------------------------------------------
# Outer approximation for discrete / processes / mixed problems (HiGHS master)
# --------------------------------------------------------------------------------------------


class _OuterApproximation:
    """Exact mixed-integer solution by outer approximation (see the module docstring)."""

    def __init__(self, prep: _Prepared, relaxed_t: np.ndarray, relaxed_cost: float) -> None:
        self.prep = prep
        self.choice_params = [p for p in prep.params if p.kind in ("disc", "proc")]
        self.cont_params = [p for p in prep.params if p.kind == "cont"]
        in_rss = np.any(prep.Q > 0, axis=0) if prep.Q.size else np.zeros(prep.n, dtype=bool)
        fixing = _const_fixing(prep)
        self.fixing = fixing
        base = prep.params
        const = np.array([p.kind in ("fixed", "const") for p in base])
        tc = np.where(const, fixing.t, 0.0)
        self.off_wc = prep.A @ tc
        self.off_rss = prep.Q @ (tc * tc)
        self.const_cost = float(fixing.cost.sum())

        # binary columns
        self.nb = 0
        self.bcols: dict[int, np.ndarray] = {}
        for p in self.choice_params:
            count = len(p.names) if p.kind == "disc" else len(p.processes)
            self.bcols[p.index] = np.arange(self.nb, self.nb + count)
            self.nb += count
        # continuous columns: x, e per cont param / per process; u per squared tolerance
        self.nc = 0
        self.xcol: dict[int, np.ndarray] = {}
        self.ecol: dict[int, np.ndarray] = {}
        self.ucol: dict[int, int] = {}
        lb: list[float] = []
        ub: list[float] = []
        for p in prep.params:
            if p.kind == "cont":
                s = p.scale
                self.xcol[p.index] = np.array([self.nc])
                self.ecol[p.index] = np.array([self.nc + 1])
                lb += [p.tightest / s, -np.inf]
                ub += [p.loosest / s, np.inf]
                self.nc += 2
            elif p.kind == "proc":
                s = p.scale
                npr = len(p.processes)
                self.xcol[p.index] = np.arange(self.nc, self.nc + npr)
                self.ecol[p.index] = np.arange(self.nc + npr, self.nc + 2 * npr)
                lb += [0.0] * npr + [-np.inf] * npr
                ub += [q.upper / s for q in p.processes] + [np.inf] * npr
                self.nc += 2 * npr
            else:
                continue
            if in_rss[p.index]:
                self.ucol[p.index] = self.nc
                lb.append(0.0)
                ub.append((p.loosest / p.scale) ** 2)
                self.nc += 1
        self.lb = np.array(lb)
        self.ub = np.array(ub)
        n_all = self.nb + self.nc

        self.c0 = relaxed_cost - self.const_cost
        estimate = _cost_scale(_relaxed_blocks(prep)[0])
        if not (self.c0 > 1e-3 * estimate):
            self.c0 = estimate
        # objective
        self.obj = np.zeros(n_all)
        for p in self.choice_params:
            if p.kind == "disc":
                assert p.option_costs is not None
                self.obj[self.bcols[p.index]] = p.option_costs / self.c0
        for cols in self.ecol.values():
            self.obj[self.nb + cols] = 1.0

        # static rows: cuts, process links; equalities: one-hot
        rows: list[np.ndarray] = []
        rhs: list[float] = []
        for q in range(len(prep.wc)):
            row = np.zeros(n_all)
            for p in self.choice_params:
                c = prep.A[q, p.index]
                if p.kind == "disc":
                    assert p.taus is not None
                    row[self.bcols[p.index]] = c * p.taus
                else:
                    row[self.nb + self.xcol[p.index]] = c * p.scale
            for p in self.cont_params:
                row[self.nb + self.xcol[p.index]] = prep.A[q, p.index] * p.scale
            if np.any(row != 0):
                rows.append(row)
                rhs.append(1.0 - self.off_wc[q])
        for q in range(len(prep.rss)):
            row = np.zeros(n_all)
            for p in self.choice_params:
                c = prep.Q[q, p.index]
                if p.kind == "disc":
                    assert p.taus is not None
                    row[self.bcols[p.index]] = c * p.taus**2
                elif p.index in self.ucol:
                    row[self.nb + self.ucol[p.index]] = c * p.scale**2
            for p in self.cont_params:
                if p.index in self.ucol:
                    row[self.nb + self.ucol[p.index]] = prep.Q[q, p.index] * p.scale**2
            if np.any(row != 0):
                rows.append(row)
                rhs.append(1.0 - self.off_rss[q])
        eq_rows: list[np.ndarray] = []
        for p in self.choice_params:
            row = np.zeros(n_all)
            row[self.bcols[p.index]] = 1.0
            eq_rows.append(row)
            if p.kind == "proc":
                for q, pr in enumerate(p.processes):
                    yc = self.bcols[p.index][q]
                    xc = self.nb + self.xcol[p.index][q]
                    low = np.zeros(n_all)
                    low[yc] = pr.lower / p.scale
                    low[xc] = -1.0
                    high = np.zeros(n_all)
                    high[xc] = 1.0
                    high[yc] = -pr.upper / p.scale
                    rows += [low, high]
                    rhs += [0.0, 0.0]
        self.rows = rows
        self.rhs = rhs
        self.eq_rows = eq_rows
        self._tangent_keys: set[tuple[int, int, float]] = set()

        # initial tangent planes
        for p in self.cont_params:
            pts = [float(v) for v in np.geomspace(max(p.tightest, 1e-300), p.loosest, 5)]
            pts.append(float(np.clip(relaxed_t[p.index], p.tightest, p.loosest)))
            for t0 in pts:
                if t0 > 0:
                    self._cost_tangent(p, -1, t0)
                    self._square_tangent(p, t0)
        for p in self.choice_params:
            if p.kind != "proc":
                continue
            for q, pr in enumerate(p.processes):
                t_low = pr.lower if pr.lower > 0 else pr.upper * 1e-3
                pts = ([float(v) for v in np.geomspace(t_low, pr.upper, 3)] if pr.upper > t_low
                       else [pr.upper])
                rt = relaxed_t[p.index]
                if pr.lower <= rt <= pr.upper:
                    pts.append(float(rt))
                for t0 in pts:
                    if t0 > 0:
                        self._cost_tangent(p, q, t0)
                        self._square_tangent(p, t0)

    # -- tangent planes ---------------------------------------------------------------------

    def _key(self, j: int, q: int, t0: float) -> bool:
        key = (j, q, float(f"{t0:.13e}"))
        if key in self._tangent_keys:
            return False
        self._tangent_keys.add(key)
        return True

    def _cost_tangent(self, p: _Param, q: int, t0: float) -> None:
        """Tangent ``e >= f(t0) + f'(t0)(t - t0)``; q < 0: continuous, else process q."""
        if not self._key(p.index, q, t0):
            return
        row = np.zeros(self.nb + self.nc)
        s = p.scale
        if q < 0:
            assert p.model is not None
            f, g = _value_slope(p.model, t0)
            row[self.nb + self.xcol[p.index][0]] = g * s / self.c0
            row[self.nb + self.ecol[p.index][0]] = -1.0
            self.rows.append(row)
            self.rhs.append((g * t0 - f) / self.c0)
        else:
            f, g = _value_slope(p.processes[q].cost, t0)
            row[self.nb + self.xcol[p.index][q]] = g * s / self.c0
            row[self.bcols[p.index][q]] = (f - t0 * g) / self.c0
            row[self.nb + self.ecol[p.index][q]] = -1.0
            self.rows.append(row)
            self.rhs.append(0.0)

    def _square_tangent(self, p: _Param, t0: float) -> None:
        """``u >= 2 x0 x - x0^2`` in scaled units (``x = t / s``)."""
        if p.index not in self.ucol or not self._key(p.index, -2, t0):
            return
        x0 = t0 / p.scale
        row = np.zeros(self.nb + self.nc)
        row[self.nb + self.xcol[p.index]] = 2.0 * x0
        row[self.nb + self.ucol[p.index]] = -1.0
        self.rows.append(row)
        self.rhs.append(x0 * x0)

    # -- master -----------------------------------------------------------------------------

    def _master(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        import cvxpy as cp

        G = np.array(self.rows).reshape(len(self.rows), self.nb + self.nc)
        h = np.array(self.rhs)
        E = np.array(self.eq_rows).reshape(len(self.eq_rows), self.nb + self.nc)
        zb = cp.Variable(self.nb, boolean=True)
        parts = [G[:, : self.nb] @ zb]
        eq = [E[:, : self.nb] @ zb]
        obj = self.obj[: self.nb] @ zb
        xc = None
        if self.nc:
            xc = cp.Variable(self.nc, bounds=[self.lb, self.ub])
            parts.append(G[:, self.nb:] @ xc)
            eq.append(E[:, self.nb:] @ xc)
            obj = obj + self.obj[self.nb:] @ xc
        constraints = [sum(eq) == 1]
        if G.shape[0]:
            constraints.append(sum(parts) <= h)
        problem = cp.Problem(cp.Minimize(obj), constraints)
        _solve(problem, "HIGHS")
        if problem.status != cp.OPTIMAL:
            return None
        z = np.asarray(zb.value, dtype=float)
        xv = np.asarray(xc.value, dtype=float) if xc is not None else np.zeros(0)
        return float(problem.value) * self.c0 + self.const_cost, z, xv

    # -- evaluation -------------------------------------------------------------------------

    def _assignment(self, z: np.ndarray) -> tuple[int, ...]:
        return tuple(int(np.argmax(z[self.bcols[p.index]])) for p in self.choice_params)

    def _point(self, key: tuple[int, ...], xv: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, list[str | None]]:
        """Tolerances, costs and choices of the master's point."""
        t = self.fixing.t.copy()
        cost = self.fixing.cost.copy()
        choices: list[str | None] = [p.choice for p in self.prep.params]
        for p, k in zip(self.choice_params, key, strict=True):
            if p.kind == "disc":
                assert p.taus is not None and p.option_costs is not None
                t[p.index] = p.taus[k]
                cost[p.index] = p.option_costs[k]
                choices[p.index] = p.names[k]
            else:
                pr = p.processes[k]
                tv = float(np.clip(xv[self.xcol[p.index][k]] * p.scale, pr.lower, pr.upper))
                t[p.index] = tv
                cost[p.index] = float(pr.cost.cost(tv))
                choices[p.index] = pr.name
        for p in self.cont_params:
            assert p.model is not None
            tv = float(np.clip(xv[self.xcol[p.index][0]] * p.scale, p.tightest, p.loosest))
            t[p.index] = tv
            cost[p.index] = float(p.model.cost(tv))
        return t, cost, choices

    def _subproblem(self, key: tuple[int, ...]
                    ) -> tuple[float, np.ndarray, np.ndarray, list[str | None], np.ndarray,
                               np.ndarray] | None:
        """The convex programme with the choices of ``key`` fixed; None if infeasible."""
        prep = self.prep
        t = self.fixing.t.copy()
        cost = self.fixing.cost.copy()
        choices: list[str | None] = [p.choice for p in prep.params]
        blocks: list[_Block] = []
        lower = t.copy()
        for p, k in zip(self.choice_params, key, strict=True):
            if p.kind == "disc":
                assert p.taus is not None and p.option_costs is not None
                t[p.index] = lower[p.index] = p.taus[k]
                cost[p.index] = p.option_costs[k]
                choices[p.index] = p.names[k]
            else:
                pr = p.processes[k]
                choices[p.index] = pr.name
                lower[p.index] = pr.lower
                if pr.lower == pr.upper:
                    t[p.index] = pr.lower
                    cost[p.index] = float(pr.cost.cost(pr.lower))
                else:
                    blocks.append(_Block(p.index, "cont", pr.lower, pr.upper,
                                         math.sqrt(pr.lower * pr.upper) if pr.lower > 0
                                         else pr.upper, model=pr.cost))
        for p in self.cont_params:
            lower[p.index] = p.tightest
            blocks.append(_Block(p.index, "cont", p.tightest, p.loosest, p.scale, model=p.model))
        if not prep.meets(lower):
            return None
        if not blocks:
            return (float(cost.sum()), t, cost, choices, np.zeros(len(prep.wc)),
                    np.zeros(len(prep.rss)))
        t_full, cost_full, mu_wc, mu_rss, _ = _convex_on(prep, blocks, _Fixing(t, cost))
        return float(cost_full.sum()), t_full, cost_full, choices, mu_wc, mu_rss

    def _no_good(self, key: tuple[int, ...]) -> None:
        row = np.zeros(self.nb + self.nc)
        for p, k in zip(self.choice_params, key, strict=True):
            row[self.bcols[p.index][k]] = 1.0
        self.rows.append(row)
        self.rhs.append(len(key) - 1.0)

    def _tangents_at(self, key: tuple[int, ...], t: np.ndarray,
                     xv: np.ndarray | None = None) -> int:
        """Add tangent planes at ``t``; with the master's ``xv``, only where it is cut off."""
        before = len(self.rows)
        for p, k in zip(self.choice_params, key, strict=True):
            if p.kind != "proc":
                continue
            tv = float(t[p.index])
            if xv is not None:
                f = float(p.processes[k].cost.cost(tv))
                e = xv[self.ecol[p.index][k]] * self.c0
                if e >= f - 1e-12 * max(abs(f), self.c0):
                    tv = -1.0
            if tv > 0:
                self._cost_tangent(p, k, tv)
        for p in self.cont_params:
            tv = float(t[p.index])
            if xv is not None:
                assert p.model is not None
                f = float(p.model.cost(tv))
                e = xv[self.ecol[p.index][0]] * self.c0
                if e >= f - 1e-12 * max(abs(f), self.c0):
                    tv = -1.0
            if tv > 0:
                self._cost_tangent(p, -1, tv)
        for j in self.ucol:
            p = self.prep.params[j]
            tv = float(t[j])
            if xv is not None:
                u = xv[self.ucol[j]]
                x2 = (tv / p.scale) ** 2
                if u >= x2 * (1 - 1e-12):
                    tv = -1.0
            if tv > 0:
                self._square_tangent(p, tv)
        return len(self.rows) - before

    # -- main loop --------------------------------------------------------------------------

    def run(self) -> tuple[np.ndarray, np.ndarray, list[str | None], float, np.ndarray,
                           np.ndarray]:
        """Returns tolerances, costs, choices, lower bound and sub-problem multipliers.

        Every assignment's convex sub-problem is solved at most once: when the master proposes
        an assignment again without its own point being optimal, the assignment is excluded by
        a no-good cut (its exact value is already known), so the loop is finite whatever the
        precision of the tangent planes. The lower bound is the smaller of the master bound
        (over the assignments not excluded) and the best value found.
        """
        prep = self.prep
        subs: dict[tuple[int, ...], tuple[float, np.ndarray, np.ndarray, list[str | None],
                                          np.ndarray, np.ndarray] | None] = {}
        best_value = math.inf
        best: tuple[np.ndarray, np.ndarray, list[str | None], tuple[int, ...]] | None = None
        lower_bound = -math.inf
        for _ in range(_OA_MAX_ITERATIONS):
            master = self._master()
            if master is None:  # every assignment excluded or infeasible
                lower_bound = best_value
                break
            bound, z, xv = master
            lower_bound = min(bound, best_value)
            if best is not None and best_value - bound <= self._gap(best_value):
                break
            key = self._assignment(z)
            t_m, cost_m, choices_m = self._point(key, xv)
            value_m = float(cost_m.sum())
            if prep.meets(t_m) and value_m - bound <= self._gap(value_m):
                # the master's own point is feasible and as cheap as the bound: optimal
                if value_m < best_value:
                    best_value, best = value_m, (t_m, cost_m, choices_m, key)
                lower_bound = min(bound, best_value)
                break
            if key in subs:
                self._no_good(key)
                continue
            sub = self._subproblem(key)
            subs[key] = sub
            if sub is None:
                self._no_good(key)
                continue
            value_s, t_s, cost_s, choices_s, _, _ = sub
            if value_s < best_value:
                best_value, best = value_s, (t_s, cost_s, choices_s, key)
            self._tangents_at(key, t_s)
            self._tangents_at(key, t_m, xv)
        else:
            raise SolverError(f"outer approximation did not converge in {_OA_MAX_ITERATIONS} "
                              "iterations")
        if best is None:
            raise SolverError("HiGHS reports a feasible allocation programme infeasible")
        t, cost, choices, key = best
        sub = subs[key] if key in subs else self._subproblem(key)
        if sub is None:  # the master point met the cuts within rho, its tightest point not
            mu_wc, mu_rss = np.zeros(len(prep.wc)), np.zeros(len(prep.rss))
        else:
            # report the sub-problem's point: it meets the cuts without the solver's slack
            if sub[0] <= best_value + self._gap(best_value):
                t, cost, choices = sub[1], sub[2], sub[3]
            mu_wc, mu_rss = sub[4], sub[5]
        return t, cost, choices, min(lower_bound, float(cost.sum())), mu_wc, mu_rss

    def _gap(self, value: float) -> float:
        return OA_RTOL * max(abs(value), 1e-12 * self.c0)


# --------------------------------------------------------------------------------------------
# solve_programme
# --------------------------------------------------------------------------------------------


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
    n = prep.n
    t_min = prep.tightest()
    if not prep.meets(t_min):
        bound = 1.0 + feasibility_rtol
        r_wc, r_rss = prep.ratios(t_min)
        violated = sorted([int(prep.wc[q]) for q in np.flatnonzero(r_wc > bound)]
                          + [int(prep.rss[q]) for q in np.flatnonzero(r_rss > bound)])
        return ProgrammeSolution(
            status="infeasible", tolerances=t_min, choices=_tightest_choices(prep),
            costs=np.full(n, math.nan), total_cost=math.nan, marginal_costs={},
            marginal_cost_source="none", relaxed_cost=math.nan, cut_duals=None,
            cut_values=cut_errors(cuts, t_min), violated_cuts=violated)
    _tighten(prep)

    has_choices = any(p.kind in ("disc", "proc") for p in prep.params)
    has_discrete = any(spec.is_discrete for spec in specs)
    has_processes = any(spec.kind == "processes" for spec in specs)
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

    if mode == "relaxed":
        per_req, per_cut = _marginals(prep, mu_wc, mu_rss)
        source: Literal["exact", "relaxation"] = (
            "relaxation" if has_discrete or has_processes else "exact")
        return ProgrammeSolution(
            status="optimal", tolerances=t_r, choices=_relaxed_choices(prep, t_r, weight_map),
            costs=cost_r, total_cost=relaxed_cost, marginal_costs=per_req,
            marginal_cost_source=source, relaxed_cost=relaxed_cost, cut_duals=per_cut,
            lower_bound=relaxed_cost, cut_values=cut_errors(cuts, t_r))

    if not has_choices:
        # every option and process is decided (by presolve): one convex programme
        exact_blocks = [_Block(p.index, "cont", p.tightest, p.loosest, p.scale, model=p.model)
                        for p in prep.params if p.kind == "cont"]
        exact_fixing = _const_fixing(prep)
        same = (relax_slack == 0.0 and all(b.kind == "cont" for b in blocks)
                and len(blocks) == len(exact_blocks)
                and np.array_equal(fixing.t, exact_fixing.t)
                and np.array_equal(fixing.cost, exact_fixing.cost))
        if same:
            t, cost, sub_wc, sub_rss = t_r, cost_r, mu_wc, mu_rss
        else:
            t, cost, sub_wc, sub_rss, _ = _convex_on(prep, exact_blocks, exact_fixing)
        choices = [p.choice for p in prep.params]
        lower = relaxed_cost
    else:
        oa = _OuterApproximation(prep, t_r, relaxed_cost)
        t, cost, choices, lower, sub_wc, sub_rss = oa.run()
    if has_discrete:
        per_req, per_cut = _marginals(prep, mu_wc, mu_rss)
        source = "relaxation"
    else:
        per_req, per_cut = _marginals(prep, sub_wc, sub_rss)
        source = "exact"
    return ProgrammeSolution(
        status="optimal", tolerances=t, choices=choices, costs=cost,
        total_cost=float(cost.sum()), marginal_costs=per_req, marginal_cost_source=source,
        relaxed_cost=relaxed_cost, cut_duals=per_cut, lower_bound=min(lower, float(cost.sum())),
        cut_values=cut_errors(cuts, t))


# --------------------------------------------------------------------------------------------
# exchange
# --------------------------------------------------------------------------------------------


def exchange(
    specs: Sequence[ToleranceSpec],
    oracle: Callable[[np.ndarray], list[Cut]],
    *,
    mode: Mode = "exact",
    initial_cuts: Sequence[Cut] = (),
    rtol: float = 1e-9,
    max_rounds: int = 200,
) -> ExchangeResult:
    """Cutting-plane (exchange) loop over an infinite family of cuts.

    Parameters
    ----------
    specs
        One specification per parameter.
    oracle
        ``oracle(tolerances) -> list[Cut]``: the most violated cut of every requirement
        component violated by more than ``rtol`` (relative) under ``tolerances`` [mm or rad];
        an empty list when nothing is.
    mode
        Passed to :func:`solve_programme`.
    initial_cuts
        The starting active set; when empty, the oracle is asked at the loosest tolerances.
    rtol
        The oracle's relative violation threshold; the programmes are solved to ``rtol / 2``.
    max_rounds
        Largest number of programmes solved.

    Returns
    -------
    ExchangeResult
        ``status == "infeasible"`` when the programme on the active set is already infeasible
        (the active set is a subset of the full constraint set).

    Raises
    ------
    SolverError
        The loop cycles (a cut already active is reported violated again, even after re-solving
        with a tighter feasibility tolerance), or did not converge in ``max_rounds``.
    """
    params_loosest = np.array([_presolve_spec(j, s).loosest for j, s in enumerate(specs)])
    active: list[Cut] = list(initial_cuts)
    oracle_calls = 0
    if not active:
        active = list(oracle(params_loosest))
        oracle_calls += 1
    feas = min(FEASIBILITY_RTOL, rtol / 2)
    rounds = 0
    retried = False
    while rounds < max_rounds:
        solution = solve_programme(specs, active, mode=mode, feasibility_rtol=feas)
        rounds += 1
        if solution.status == "infeasible":
            return ExchangeResult(solution, rounds, active, oracle_calls, "infeasible")
        reported = list(oracle(solution.tolerances))
        oracle_calls += 1
        if not reported:
            return ExchangeResult(solution, rounds, active, oracle_calls, "optimal")
        new = [c for c in reported if not any(c.same_as(a) for a in active)]
        if not new:
            if retried:
                worst = max(reported, key=lambda c: c.error(solution.tolerances) / c.limit)
                ratio = worst.error(solution.tolerances) / worst.limit - 1.0
                raise SolverError(
                    "exchange is cycling: the oracle reports an active cut (requirement "
                    f"{worst.requirement}) as violated by {ratio:.3g} (relative) although the "
                    f"programme was solved to {feas:.3g}; the solver tolerance exceeds "
                    f"rtol={rtol:.3g}")
            retried = True
            feas = feas / 100.0
            continue
        active.extend(new)
    raise SolverError(f"exchange did not converge in {max_rounds} rounds "
                      f"({len(active)} active cuts)")
