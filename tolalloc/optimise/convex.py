"""The convex programme: continuous tolerances, the relaxation, and outer approximation's
sub-problems (Clarabel, KKT polish, Lagrangian bound); see :mod:`tolalloc.optimise`."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..costs import CostModel, ExponentialCost
from ..errors import SolverError
from ..tolerances import Process
from .cost_functions import _power_k, _value_slope, _variable_part
from .presolve import _Prepared
from .solvers import _solve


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
    return _ActiveSet(models, s, lo, hi, As, Qs, rw, rr, c0, x0, mu_w, mu_r).polish()


#: A correction of the active set: what changes ("lo", "hi", "free", "row_w", "row_r",
#: "drop_w", "drop_r") and the index of the variable or row.
_Fix = tuple[str, int]


class _ActiveSet:
    """The state of :func:`_kkt_polish`: the guessed active set (cuts and bounds) and the
    multipliers, in the solver's scaled space."""

    def __init__(self, models: Sequence[CostModel], s: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray, As: np.ndarray, Qs: np.ndarray, rw: np.ndarray,
                 rr: np.ndarray, c0: float, x0: np.ndarray, mu_w: np.ndarray,
                 mu_r: np.ndarray) -> None:
        self.models, self.s, self.c0 = models, s, c0
        self.As, self.Qs, self.rw, self.rr = As, Qs, rw, rr
        self.xl, self.xu = lo / s, hi / s
        self.n = x0.size
        mu_all = np.concatenate([mu_w, mu_r])
        # multipliers of a normalised programme are of order one; below 1e-6 all are noise
        self.top = max(float(np.max(mu_all)) if mu_all.size else 0.0, 1e-6)
        # interior-point indicator: a row is active when its multiplier exceeds its slack
        self.act_w = set(np.flatnonzero(mu_w / self.top > np.maximum(rw - As @ x0, 0.0)).tolist())
        self.act_r = set(np.flatnonzero(mu_r / self.top
                                        > np.maximum(rr - Qs @ (x0 * x0), 0.0)).tolist())
        self.at_lo = x0 <= self.xl * (1 + 1e-7)
        self.at_hi = (x0 >= self.xu * (1 - 1e-7)) & ~self.at_lo
        self.start = np.clip(x0, self.xl, self.xu)
        self.lam_w, self.lam_r = mu_w.copy(), mu_r.copy()

    def derivs(self, xv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First and second derivatives of the scaled objective at ``xv``."""
        _, d1, d2 = _model_derivatives(self.models, xv * self.s)
        return d1 * self.s / self.c0, d2 * self.s * self.s / self.c0

    def polish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Newton on the current active set, corrected one violation at a time."""
        g1_0, g2_0 = self.derivs(self.start)
        # a tolerance whose cost is flat (an exponential cost far in its tail) has no unique
        # optimum unless a cut holds it; it is parked at the interior-point value
        flat_scale = max(float(np.max(np.abs(g1_0))), 1e-300)
        parked = (np.abs(g1_0) <= 1e-12 * flat_scale) & (g2_0 <= 1e-12 * flat_scale)
        for _ in range(min(40, 2 * (self.n + len(self.rw) + len(self.rr)) + 2)):
            free = np.flatnonzero(~self.at_lo & ~self.at_hi & ~parked)
            aw = np.array(sorted(self.act_w), dtype=int)
            ar = np.array(sorted(self.act_r), dtype=int)
            out = self.newton(self.start, free, aw, ar)
            if out is None or out[0] is None:
                return None
            x, lw, lr = out
            self.lam_w[:] = 0.0
            self.lam_r[:] = 0.0
            self.lam_w[aw] = lw
            self.lam_r[ar] = lr
            fix = self.worst_violation(x, free, aw, ar, lw, lr)
            if fix is None:
                return (np.clip(x, self.xl, self.xu), np.maximum(self.lam_w, 0.0),
                        np.maximum(self.lam_r, 0.0))
            self.correct(fix)
        return None

    def newton(self, x: np.ndarray, free: np.ndarray, aw: np.ndarray, ar: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Newton's method on the KKT equations with the rows ``aw``, ``ar`` active and the
        variables not in ``free`` at their bounds; ``(x, lw, lr)``, ``x`` None when it did not
        converge, or None when it failed."""
        As, Qs, rw, rr = self.As, self.Qs, self.rw, self.rr
        x = np.where(self.at_lo, self.xl, np.where(self.at_hi, self.xu, x))
        lw, lr = self.lam_w[aw].copy(), self.lam_r[ar].copy()
        nf, na = free.size, aw.size + ar.size
        if na > nf:
            return None
        for _ in range(40):
            g1, g2 = self.derivs(x)
            G = np.vstack([As[aw], 2.0 * Qs[ar] * x]) if na else np.zeros((0, self.n))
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

    def worst_violation(self, x: np.ndarray, free: np.ndarray, aw: np.ndarray, ar: np.ndarray,
                        lw: np.ndarray, lr: np.ndarray) -> _Fix | None:
        """The worst violation of the KKT conditions at ``x``, or None at a KKT point."""
        xl, xu, at_lo, at_hi, top = self.xl, self.xu, self.at_lo, self.at_hi, self.top
        g1, _ = self.derivs(x)
        # = bound multiplier at a lower bound
        grad = g1 + self.lam_w @ self.As + self.lam_r @ (2.0 * self.Qs * x)
        tol = 1e-9 * max(1.0, top)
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
        viol_w = self.As @ x - self.rw
        viol_r = self.Qs @ (x * x) - self.rr
        for q in np.flatnonzero(viol_w > 1e-12):
            if q not in self.act_w and viol_w[q] > worst:
                worst, fix = viol_w[q], ("row_w", q)
        for q in np.flatnonzero(viol_r > 1e-12):
            if q not in self.act_r and viol_r[q] > worst:
                worst, fix = viol_r[q], ("row_r", q)
        for q, v in zip(aw, lw, strict=True):
            if v < -tol and -v / max(top, 1.0) > worst:
                worst, fix = -v / max(top, 1.0), ("drop_w", q)
        for q, v in zip(ar, lr, strict=True):
            if v < -tol and -v / max(top, 1.0) > worst:
                worst, fix = -v / max(top, 1.0), ("drop_r", q)
        return fix

    def correct(self, fix: _Fix) -> None:
        """Apply one correction of the active set."""
        what, k = fix
        if what == "lo":
            self.at_lo[k] = True
        elif what == "hi":
            self.at_hi[k] = True
        elif what == "free":
            self.at_lo[k] = self.at_hi[k] = False
        elif what == "row_w":
            self.act_w.add(int(k))
        elif what == "row_r":
            self.act_r.add(int(k))
        elif what == "drop_w":
            self.act_w.discard(int(k))
        else:
            self.act_r.discard(int(k))


def _solve_convex(blocks: Sequence[_Block], A: np.ndarray, Q: np.ndarray,
                  rhs_wc: np.ndarray, rhs_rss: np.ndarray) -> _ConvexResult:
    """Minimise the blocks' costs s.t. ``A t <= rhs_wc``, ``Q t^2 <= rhs_rss`` (Clarabel).

    ``A`` and ``Q`` are normalised by the limits (rows of order one); their columns are the
    blocks. Rows without a free coefficient must have been removed by the caller.
    """
    prog = _ConvexProgramme(blocks)
    # the objective's terms and the constraints in this order (it steers the solver's path)
    prog.add_continuous_costs()
    prog.add_envelopes()
    prog.add_hulls()
    xv, mu_w, mu_r = prog.solve(A, Q, rhs_wc, rhs_rss)
    s, lo, hi, c0 = prog.s, prog.lo, prog.hi, prog.c0
    if all(b.kind == "cont" and b.model is not None for b in blocks):
        polished = _kkt_polish([b.model for b in blocks], s, lo, hi,  # type: ignore[misc]
                               A * s, Q * s**2, rhs_wc, rhs_rss, c0, xv, mu_w, mu_r)
        if polished is not None:
            xv, mu_w, mu_r = polished
    t = np.clip(xv * s, lo, hi)
    t_raw = t.copy()
    t = _shrink_to_cuts(t, lo, A, Q, rhs_wc, rhs_rss)
    theta = np.divide(t, t_raw, out=np.ones_like(t), where=t_raw > 0)
    costs, weights = prog.block_costs(t, theta)
    return _ConvexResult(t, costs, mu_w * c0, mu_r * c0, weights)


class _ConvexProgramme:
    """The cvxpy programme of :func:`_solve_convex`, in the scaled variables ``x = t / s`` and
    with costs divided by ``c0`` (both of order one)."""

    def __init__(self, blocks: Sequence[_Block]) -> None:
        import cvxpy as cp

        self.blocks = blocks
        self.s = np.array([b.scale for b in blocks])
        self.lo = np.array([b.lower for b in blocks])
        self.hi = np.array([b.upper for b in blocks])
        self.c0 = _cost_scale(blocks)
        self.x = cp.Variable(len(blocks))
        self.constraints: list[Any] = [self.x >= self.lo / self.s, self.x <= self.hi / self.s]
        self.objective: list[Any] = []
        self.hull_vars: dict[int, tuple[Any, Any, Any]] = {}

    def add_continuous_costs(self) -> None:
        """Power-family continuous costs, grouped by exponent; exponential costs."""
        import cvxpy as cp

        blocks, s, c0, x = self.blocks, self.s, self.c0, self.x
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
            self.objective.append(w_k @ term)
        if expo:
            w_e = np.array([blocks[i].model.b for i in expo]) / c0  # type: ignore[union-attr]
            r = np.array([s[i] / blocks[i].model.tau for i in expo])  # type: ignore[union-attr]
            self.objective.append(w_e @ cp.exp(cp.multiply(-r, x[np.array(expo)])))

    def add_envelopes(self) -> None:
        """Envelopes of discrete options: the epigraph of their affine pieces."""
        import cvxpy as cp

        blocks, s, c0 = self.blocks, self.s, self.c0
        env = [i for i, b in enumerate(blocks) if b.kind == "env"]
        if not env:
            return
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
        P = np.zeros((len(rows), len(blocks)))
        P[np.arange(len(rows)), cols] = sl
        S = np.zeros((len(rows), len(env)))
        S[np.arange(len(rows)), rows] = 1.0
        self.constraints.append(P @ self.x + np.array(ic) <= S @ e)
        self.objective.append(cp.sum(e))

    def add_hulls(self) -> None:
        """Convex hulls of processes: the perspective formulation."""
        for i, b in enumerate(self.blocks):
            if b.kind == "hull":
                self._add_hull(i, b)

    def _add_hull(self, i: int, b: _Block) -> None:
        import cvxpy as cp

        s, c0 = self.s, self.c0
        npr = len(b.processes)
        lam = cp.Variable(npr)
        xp = cp.Variable(npr)
        w = cp.Variable(npr)
        plo = np.array([p.lower for p in b.processes]) / s[i]
        phi = np.array([p.upper for p in b.processes]) / s[i]
        self.constraints += [lam >= 0, cp.sum(lam) == 1, cp.sum(xp) == self.x[i],
                             xp >= cp.multiply(plo, lam), xp <= cp.multiply(phi, lam)]
        a_part = np.array([p.cost.a for p in b.processes]) / c0
        self.objective.append(a_part @ lam)
        for q, p in enumerate(b.processes):
            k = _power_k(p.cost)
            if p.cost.b == 0:
                self.constraints.append(w[q] == 0)
            elif k is not None:
                self.constraints.append(cp.constraints.PowCone3D(xp[q], w[q], lam[q],
                                                                 k / (1 + k)))
                self.objective.append(p.cost.b * s[i] ** (-k) / c0 * w[q])
            else:
                assert isinstance(p.cost, ExponentialCost)
                self.constraints.append(cp.constraints.ExpCone(-s[i] / p.cost.tau * xp[q],
                                                               lam[q], w[q]))
                self.objective.append(p.cost.b / c0 * w[q])
        self.hull_vars[i] = (lam, xp, w)

    def solve(self, A: np.ndarray, Q: np.ndarray, rhs_wc: np.ndarray, rhs_rss: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Add the cuts and solve: the scaled solution and the multipliers (per unit of the
        scaled objective) of the worst-case and of the squared rss rows."""
        import cvxpy as cp

        x, s = self.x, self.s
        con_wc = con_rss = None
        if A.shape[0]:
            con_wc = (A * s) @ x <= rhs_wc
            self.constraints.append(con_wc)
        if Q.shape[0]:
            # one second-order cone per row, ||sqrt(Q) s x|| <= sqrt(rhs): better conditioned
            # than a sum of squares (its multiplier eta gives mu = eta / (2 sqrt(rhs)) of the
            # squared row)
            root_rhs = np.sqrt(np.maximum(rhs_rss, 0.0))
            con_rss = cp.norm(np.sqrt(Q) * s @ cp.diag(x), 2, axis=1) <= root_rhs
            self.constraints.append(con_rss)
        objective = self.objective
        problem = cp.Problem(cp.Minimize(cp.sum(cp.hstack(objective)) if objective else 0),
                             self.constraints)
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
        return xv, mu_w, mu_r

    def block_costs(self, t: np.ndarray, theta: np.ndarray
                    ) -> tuple[np.ndarray, list[np.ndarray | None]]:
        """The cost of each block at ``t``, and the hull weights; ``theta`` is the factor by
        which :func:`_shrink_to_cuts` scaled the solver's tolerances."""
        m = len(self.blocks)
        costs = np.zeros(m)
        weights: list[np.ndarray | None] = [None] * m
        for i, b in enumerate(self.blocks):
            if b.kind == "cont":
                assert b.model is not None
                costs[i] = float(b.model.cost(t[i]))
            elif b.kind == "env":
                assert b.slopes is not None and b.intercepts is not None
                costs[i] = float(np.max(b.slopes * t[i] + b.intercepts))
            else:
                costs[i], weights[i] = self._hull_cost(i, b, theta[i])
        return costs, weights

    def _hull_cost(self, i: int, b: _Block, theta: float) -> tuple[float, np.ndarray]:
        """A hull block's cost: its processes' costs at their tolerances, by their weights."""
        lam_v, xp_v, _ = (np.asarray(v.value, dtype=float) for v in self.hull_vars[i])
        lam_v = np.clip(lam_v, 0.0, 1.0)
        tp = np.maximum(xp_v * self.s[i] * theta, 0.0)
        total = 0.0
        for q, p in enumerate(b.processes):
            if lam_v[q] > 1e-12:
                tq = min(max(tp[q] / lam_v[q], p.lower), p.upper)
                total += lam_v[q] * float(p.cost.cost(tq))
        return total, lam_v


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


