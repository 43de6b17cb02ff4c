"""Interval enclosures of a Jacobian over boxes: natural, centred (mean value) and Taylor forms.

:class:`JacobianEnclosure` evaluates, per box of motion variables, the natural interval
enclosure of ``J``, its value at the box centre and enclosures of ``dJ/dq`` (and, in the
second-order form, of the Hessian); :func:`with_parts` turns them into the midpoints, linear
coefficients and remainders (:class:`CentredParts`) that the centred bounds of
:mod:`tolalloc.proof.bounds` use, with the planar frames of the vector components.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .directions import Frames, planar_frames
from .rounding import _EPS, FloatArray, _mid_rad, _up_sum

if TYPE_CHECKING:
    from .intervals import IntervalFunction

__all__ = ["CentredEnclosure", "CentredParts", "JacobianEnclosure", "with_parts"]


@dataclass(frozen=True)
class CentredEnclosure:
    """Enclosures of ``J`` over ``N`` boxes for the centred (mean-value) form.

    Shapes use ``R`` rows of ``J``, ``n`` toleranced parameters and ``d`` motion variables.

    Attributes
    ----------
    box_lower, box_upper
        Natural enclosure of ``J`` over each box, ``(N, R, n)``.
    centre_lower, centre_upper
        Enclosure of ``J`` at each box centre, ``(N, R, n)``.
    gradient_lower, gradient_upper
        Enclosure of ``dJ/dq`` over each box, ``(N, R, n, d)``.
    radius
        Half widths [motion units], ``(N, d)``: each box lies in ``centre +- radius``.
    smooth
        ``(N,)``: where the mean value theorem may be used (no operation of ``J`` or of its
        derivative can jump inside the box, see
        :meth:`tolalloc.intervals.IntervalFunction.with_smoothness`); None means everywhere.
        Elsewhere the centred bounds are the natural ones.
    parts
        Optional :class:`CentredParts` of every entry, computed once (:func:`with_parts`);
        the centre and gradient enclosures may then be None.
    centre_gradient_lower, centre_gradient_upper
        Optional enclosure of ``dJ/dq`` at each box centre, ``(N, R, n, d)`` (second order).
    taylor_remainder
        Optional ``(N, R, n)``: ``1/2 sum_ik max|d2J/dq_i dq_k| r_i r_k`` over each box, the
        Lagrange remainder of the second-order Taylor form (``inf`` where the Hessian
        enclosure is not finite); given with the centre gradients, on boxes where the
        smoothness check covered the Hessian's operations too.
    """

    box_lower: FloatArray
    box_upper: FloatArray
    centre_lower: FloatArray | None
    centre_upper: FloatArray | None
    gradient_lower: FloatArray | None
    gradient_upper: FloatArray | None
    radius: FloatArray
    smooth: NDArray[np.bool_] | None = None
    parts: CentredParts | None = None
    centre_gradient_lower: FloatArray | None = None
    centre_gradient_upper: FloatArray | None = None
    taylor_remainder: FloatArray | None = None


@dataclass(frozen=True)
class CentredParts:
    """What the centred bounds use of an enclosure, for every entry of ``J``.

    ``J(x) in a + gm (x - c) + [-E, E]`` and ``|dJ/dq(x) - gm| <= g_rad`` entry-wise on each
    box; ``ok`` ``(N, R, n)`` marks the entries whose centre and gradient enclosures are
    finite (the others are set to 0 here and make their boxes fall back to the natural
    bounds).  See :func:`with_parts` for the two forms ``E`` is the smaller of.
    """

    a: FloatArray  #: (N, R, n) centre midpoints.
    remainder: FloatArray  #: (N, R, n) ``E``.
    gm: FloatArray  #: (N, R, n, d) linear coefficients (gradient midpoints, or at the centre).
    g_rad: FloatArray  #: (N, R, n, d) bounds of ``|dJ/dq - gm|`` over the box.
    ok: NDArray[np.bool_]  #: (N, R, n)
    #: Planar :data:`Frames` of the vector components' rows (three row indices each), from the
    #: centre midpoints with unit columns (a flat set's plane does not depend on the weights).
    frames: dict[tuple[int, ...], Frames] = field(default_factory=dict)


def with_parts(
    enc: CentredEnclosure, vector_rows: Sequence[tuple[int, ...]] = ()
) -> CentredEnclosure:
    """The enclosure with its :class:`CentredParts` (and without the raw centre and gradient
    enclosures): for enclosures that serve many bounds, e.g. kept in a cache; with the planar
    frames of the vector components whose rows are ``vector_rows``.

    First order (mean value theorem, ``G`` the gradient enclosure over the box): ``J(x) in
    J(c) + G (x - c)``, so with ``gm`` the midpoint of ``G`` and ``g_rad`` its radius,
    ``E = g_rad r + rad(J(c))``: the remainder shrinks like ``r^2`` only as fast as the
    natural gradient enclosure narrows, which for chains of rotations is slowly.

    Second order (when the enclosure has the centre gradients and the Taylor remainder,
    :class:`JacobianEnclosure` with ``second_order=True``): ``gm`` is the gradient at the
    centre and ``J(x) = J(c) + gm (x - c) + (g(c) - gm)(x - c) + 1/2 dx' H(xi) dx``, so
    ``E2 = rad(J(c)) + rad(g(c)) r + 1/2 sum_ik |H_ik| r_i r_k``; the first-order form with
    the same ``gm`` holds too (``J(x) in J(c) + G (x - c)`` and ``|G - gm| <= g_rad =
    max(G_hi - gm, gm - G_lo)``), and each entry keeps the smaller ``E``.  Where the
    Hessian enclosure is not finite the first-order remainder serves.
    """
    assert enc.centre_lower is not None and enc.centre_upper is not None
    assert enc.gradient_lower is not None and enc.gradient_upper is not None
    ok = (np.isfinite(enc.centre_lower) & np.isfinite(enc.centre_upper)
          & np.all(np.isfinite(enc.gradient_lower) & np.isfinite(enc.gradient_upper), axis=-1))
    second = None  # (centre gradient lower, upper, Taylor remainder) when given
    if (enc.taylor_remainder is not None and enc.centre_gradient_lower is not None
            and enc.centre_gradient_upper is not None):
        second = (enc.centre_gradient_lower, enc.centre_gradient_upper, enc.taylor_remainder)
        ok &= np.all(np.isfinite(second[0]) & np.isfinite(second[1]), axis=-1)
    a, a_rad = _mid_rad(np.where(ok, enc.centre_lower, 0.0), np.where(ok, enc.centre_upper, 0.0))
    r = np.asarray(enc.radius, dtype=np.float64)
    d = r.shape[1]
    g_lo = np.where(ok[..., None], enc.gradient_lower, 0.0)
    g_hi = np.where(ok[..., None], enc.gradient_upper, 0.0)
    if second is not None:
        gm, gc_rad = _mid_rad(np.where(ok[..., None], second[0], 0.0),
                              np.where(ok[..., None], second[1], 0.0))
        # g(x) in [g_lo, g_hi]: |g(x) - gm| <= max(g_hi - gm, gm - g_lo), rounded up (each
        # difference is rounded once, relative to itself)
        g_rad = np.maximum(np.maximum(g_hi - gm, gm - g_lo), 0.0) * (1.0 + 2 * _EPS)
    else:
        gm, g_rad = _mid_rad(g_lo, g_hi)
    remainder = _up_sum(_up_sum(np.einsum("brjd,bd->brj", g_rad, r), d) + a_rad, 1)
    if second is not None:
        # inf where the Hessian enclosure is not finite (or the entry not ok): never chosen
        taylor = np.where(ok, second[2], np.inf) + _up_sum(
            np.einsum("brjd,bd->brj", gc_rad, r), d) + a_rad
        remainder = np.minimum(remainder, _up_sum(taylor, 2))
    frames = {}
    for rows3 in vector_rows:
        columns = a[:, list(rows3)]
        length = np.sqrt(np.einsum("bcj,bcj->bj", columns, columns))
        frames[tuple(rows3)] = planar_frames(
            columns / np.where(length > 0, length, 1.0)[:, None, :])
    return CentredEnclosure(enc.box_lower, enc.box_upper, None, None, None, None, enc.radius,
                            enc.smooth, CentredParts(a, remainder, gm, g_rad, ok, frames))




class JacobianEnclosure:
    """Natural and centred interval enclosures of a Jacobian over boxes of motion variables.

    Parameters
    ----------
    function
        ``casadi.Function`` ``q (d,) -> J`` with ``J`` of shape ``(R, n)`` or its
        ``vec`` (column-major, ``R * n`` entries); use
        :func:`tolalloc.intervals.restrict_inputs` first to fix the non-motion parameters.
    n_tol
        Number ``n`` of toleranced parameters (columns of ``J``).
    second_order
        Also enclose the Hessian of every entry over each box and the gradient at its centre,
        for the second-order Taylor remainder (see :func:`with_parts`): an evaluation costs
        several times more, and the remainder near a maximum is several times smaller, which
        lets the branch and bound retire boxes a level or two earlier (in 4-D, a few times
        fewer boxes).

    Notes
    -----
    The centred form relies on the mean value theorem entry by entry,
    ``J(x) in J(c) + [dJ/dq](box) (x - c)``, and the second-order form on Taylor's theorem
    with the Lagrange remainder; the smoothness check then covers the Hessian's operations
    too (on boxes where none can change branch and the Hessian enclosure is finite, ``J`` is
    twice continuously differentiable).  It is used only on boxes where no operation of
    ``J`` or of its casadi derivative can change branch (``floor``, ``sign``, comparisons,
    ``if_else``, the ``atan2`` branch cut, the ``fabs``/``fmin``/``fmax`` kinks through their
    derivatives) and the derivative enclosure is bounded (no pole or infinite slope): there
    ``J`` is continuously differentiable.  Elsewhere the centred bounds are the natural ones.
    """

    def __init__(self, function: object, n_tol: int, *, second_order: bool = False) -> None:
        import casadi as ca

        from .intervals import IntervalFunction

        if not isinstance(function, ca.Function):
            raise TypeError(f"expected a casadi.Function, got {type(function).__name__}")
        if not function.is_a("SXFunction"):
            function = function.expand()
        self.n_tol = int(n_tol)
        m = int(function.numel_out(0))
        if self.n_tol < 1 or m % self.n_tol:
            raise ValueError(f"{m} Jacobian entries are not a whole number of {n_tol} columns")
        self.n_rows = m // self.n_tol
        self.n_motion = int(function.numel_in(0))
        q = ca.SX.sym("q", self.n_motion)
        entries = ca.vec(ca.densify(function(ca.reshape(q, function.size_in(0)))))
        gradient = ca.jacobian(entries, q)
        # Common subexpressions merged (ca.cse): the same intervals from fewer instructions
        # (an interval is a function of its node's expression, however often it is used).
        self._entries = (q, entries)
        self._natural: IntervalFunction | None = None  # made at its first use
        self._combined = IntervalFunction(ca.Function(
            "jacobian_and_gradient", [q], [ca.cse(ca.vertcat(entries, ca.vec(gradient)))]))
        self.second_order = bool(second_order)
        self._taylor = None
        if self.second_order:
            # The upper triangle of each entry's Hessian, block i holding d2J/dq_i dq_k, k >= i.
            hessian = [ca.vec(ca.jacobian(gradient[:, i], q[i:])) for i in range(self.n_motion)]
            self._taylor = IntervalFunction(ca.Function(
                "jacobian_gradient_hessian", [q],
                [ca.cse(ca.vertcat(entries, ca.vec(gradient), *hessian))]))

    @property
    def box_function(self) -> IntervalFunction:
        """The interval function :meth:`centred` evaluates over the boxes: ``vec(J)`` with its
        gradient, and with the Hessian in the second-order form."""
        return self._taylor if self._taylor is not None else self._combined

    def _jacobian(self, lower: FloatArray, upper: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The natural enclosure of ``vec(J)`` over boxes, ``(N, R n)`` each."""
        if self._natural is None:
            import casadi as ca

            from .intervals import IntervalFunction

            q, entries = self._entries
            self._natural = IntervalFunction(ca.Function("jacobian_entries", [q],
                                                         [ca.cse(entries)]))
        return self._natural(lower, upper)

    def _split(self, flat: FloatArray) -> FloatArray:
        """``vec(J)`` rows ``(N, R n)`` as ``(N, R, n)``."""
        return flat.reshape(flat.shape[0], self.n_tol, self.n_rows).transpose(0, 2, 1)

    def natural(self, lower: ArrayLike, upper: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Natural enclosure of ``J`` over boxes ``(N, d)``: two ``(N, R, n)`` arrays."""
        lo, hi = self._jacobian(np.atleast_2d(lower), np.atleast_2d(upper))
        return self._split(lo), self._split(hi)

    def centred(self, lower: ArrayLike, upper: ArrayLike) -> CentredEnclosure:
        """Everything the centred bounds need, for boxes ``(N, d)``."""
        lo = np.atleast_2d(np.asarray(lower, dtype=np.float64))
        hi = np.atleast_2d(np.asarray(upper, dtype=np.float64))
        centre, radius = _mid_rad(lo, hi)
        m, d, n_box = self.n_rows * self.n_tol, self.n_motion, lo.shape[0]

        def gradient(flat: FloatArray) -> FloatArray:
            g = flat[:, m:m + m * d].reshape(n_box, d, m).transpose(0, 2, 1)  # (N, m, d)
            return g.reshape(n_box, self.n_tol, self.n_rows, d).transpose(0, 2, 1, 3)

        centre_gradient: tuple[FloatArray, FloatArray] | tuple[None, None] = (None, None)
        taylor = None
        b_lo, b_hi, smooth = self.box_function.with_smoothness(lo, hi)
        if self._taylor is None:
            c_lo, c_hi = self._jacobian(centre, centre)
        else:
            c_lo, c_hi = self._combined(centre, centre)
            centre_gradient = (gradient(c_lo), gradient(c_hi))
            taylor = self._split(_taylor_remainder(b_lo[:, m + m * d:], b_hi[:, m + m * d:],
                                                   radius, m))
            c_lo, c_hi = c_lo[:, :m], c_hi[:, :m]
        return CentredEnclosure(
            box_lower=self._split(b_lo[:, :m]),
            box_upper=self._split(b_hi[:, :m]),
            centre_lower=self._split(c_lo),
            centre_upper=self._split(c_hi),
            gradient_lower=gradient(b_lo),
            gradient_upper=gradient(b_hi),
            radius=radius,
            smooth=np.asarray(smooth, dtype=bool),
            centre_gradient_lower=centre_gradient[0],
            centre_gradient_upper=centre_gradient[1],
            taylor_remainder=taylor,
        )


def _taylor_remainder(h_lo: FloatArray, h_hi: FloatArray, radius: FloatArray,
                      m: int) -> FloatArray:
    """``1/2 sum_ik max|H_ik| r_i r_k`` ``(N, m)`` from the Hessian enclosures of ``m``
    entries, blocks ``(i, k >= i)`` of ``m`` columns each (off-diagonal blocks count twice);
    ``inf`` where an enclosure is not finite."""
    d = radius.shape[1]
    first, second = np.triu_indices(d)  # the blocks' (i, k), in their order
    # r_i r_k (x2 exactly off the diagonal): two roundings per term, d(d+1)/2 terms
    weights = radius[:, first] * radius[:, second] * np.where(first == second, 1.0, 2.0)
    magnitude = np.maximum(np.abs(h_lo), np.abs(h_hi)).reshape(h_lo.shape[0], first.size, m)
    total = 0.5 * _up_sum(np.einsum("bkm,bk->bm", magnitude, weights), first.size + 2)
    return np.where(np.isnan(total), np.inf, total)


def _centred_parts(
    enc: CentredEnclosure, idx: NDArray[np.intp], used: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """Midpoints ``a``, remainders ``E`` (entry-wise), linear coefficients and gradient radii
    of rows ``idx`` and columns ``used`` (see :class:`CentredParts`), the radii and where the
    boxes are finite."""
    return _selected_parts(enc if enc.parts is not None else with_parts(enc), idx, used)


def _selected_parts(
    enc: CentredEnclosure, idx: NDArray[np.intp], used: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """:func:`_centred_parts` from the precomputed :class:`CentredParts` (the same numbers:
    every operation is entry-wise)."""
    parts = enc.parts
    assert parts is not None
    every = bool(np.all(used))
    all_rows = idx.size == parts.a.shape[1] and bool(np.all(idx == np.arange(idx.size)))

    def pick(x: NDArray) -> NDArray:
        x = x if all_rows else x[:, idx]  # no copy when every row is taken
        return x if every else x[:, :, used]

    finite = np.all(pick(parts.ok), axis=(1, 2))
    if enc.smooth is not None:
        finite &= np.asarray(enc.smooth, dtype=bool)
    a, e, gm, g_rad = pick(parts.a), pick(parts.remainder), pick(parts.gm), pick(parts.g_rad)
    if not np.all(finite):
        f3 = finite[:, None, None]
        a, e = np.where(f3, a, 0.0), np.where(f3, e, 0.0)
        gm, g_rad = np.where(f3[..., None], gm, 0.0), np.where(f3[..., None], g_rad, 0.0)
    r = np.asarray(enc.radius, dtype=np.float64)
    return a, e, gm, g_rad, r, finite


