"""Vectorised interval evaluation of a CasADi SX function over many boxes at once.

:class:`IntervalFunction` reads the instruction list of a CasADi ``SXFunction`` (an
``MXFunction`` is expanded first) and replays it with interval arithmetic: every work
register holds a pair of arrays ``(lower, upper)`` of length ``N``, one entry per box, and
every instruction is a handful of numpy operations on those arrays.  The instruction list is
walked once per call, whatever ``N`` is.

What is proven
--------------
Let ``f`` be the function, ``[lo, up]`` one row of the input box and ``[L, U]`` the matching
row of the result.  For every point ``x`` with ``lo <= x <= up`` at which ``f`` is defined
(no intermediate is NaN: no ``sqrt``/``log``/``asin``/``pow`` outside its real domain, no
``0/0``), both

* the exact real value of the expression graph (every operation performed exactly in real
  arithmetic on the double constants of the graph), and
* the value casadi computes in double precision,

lie in ``[L, U]`` (as extended reals: ``L`` may be ``-inf`` and ``U`` ``+inf``).  The argument
is the usual inductive one: each instruction maps enclosures of its arguments to an enclosure of
its exact result over those arguments, then widens it outward

* by ``eps |v| + 1e-300`` (at least one ulp; cheaper than ``numpy.nextafter``) after the
  correctly rounded IEEE operations ``+ - * /`` and ``sqrt``, whose computed end point is
  within half an ulp of the exact one;
* by ``8 eps |v| + 1e-300`` after library functions (``sin cos tan exp log pow atan2 ...``),
  whose results (numpy's and casadi's libm alike) are within a few ulps of the exact value
  (measured here within 2 ulps of glibc, itself within 1 ulp); 8 eps |v| is at least 8 ulps;
* not at all after exact operations (``neg fabs fmin fmax sign floor ceil`` and comparisons).

Because the exact result over the argument enclosures is widened by more than the rounding
error of any single floating-point evaluation, the floating-point value of each instruction
stays inside the enclosure as well.  The ranges of the periodic and piecewise-monotone
functions are exact before widening: ``sin``/``cos`` check (with a generous margin against
the rounding of ``x / (2 pi)``) whether a peak ``k pi / 2`` may lie in the interval, ``tan``
whether a pole may, ``atan2`` uses its corner values only where it is continuous and
monotone in each argument (``x > 0``, ``y > 0`` or ``y < 0`` on the whole box), else
``[-pi, pi]``.

Register invariant: every register holds ``lower <= upper``, no NaN, ``lower < +inf`` and
``upper > -inf``.  An argument interval entirely outside a function's domain gives
``[-inf, inf]`` (no information) rather than NaN.  Loosening from the dependency problem
(the same variable reached along two paths) is sound, merely pessimistic (casadi already
rewrites ``x * x`` as ``sq(x)``, ``x + x`` as ``twice(x)`` and ``x - x`` as ``0``).

Input columns whose lower and upper bounds are equal across all boxes (fixed parameters) are
propagated as scalars when many boxes are evaluated one instruction at a time, so the
instructions that only depend on them cost a fraction of the others.  For a function of many
fixed parameters, :func:`restrict_inputs` substitutes them symbolically beforehand, which lets
casadi fold them away entirely.

Few boxes (at most ``_GROUP_BOXES``) are evaluated level by level instead: the instructions of
one level and one rule (thousands in a Jacobian's Hessian, tens of levels) in one call on
stacked arrays, which removes most of numpy's fixed cost per call (see ``_Schedule``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["SUPPORTED_OPERATIONS", "IntervalFunction", "restrict_inputs"]

# --- constants ---------------------------------------------------------------------------------

_INF = np.inf
_MAXF = float(np.finfo(np.float64).max)
_EPS = float(np.finfo(np.float64).eps)
#: Relative outward widening after a library function [-] (at least 8 ulps).
_REL = 8.0 * _EPS
#: Absolute outward widening after a library function, covers subnormal results.
_ABS = 1e-300
_PI_UP = float(np.nextafter(np.pi, _INF))  # > true pi (np.pi < pi)
_HALF_PI_UP = float(np.nextafter(np.pi / 2, _INF))
_TWO_PI_DOWN = float(np.nextafter(2 * np.pi, -_INF))
# Row-wise clamps and signs of a stacked (2, N) result: row 0 lower ends, row 1 upper ends.
_CLAMP_LO = np.array([[-_INF], [-_MAXF]])
_CLAMP_HI = np.array([[_MAXF], [_INF]])
_SIGN_EPS = np.array([[-_EPS], [_EPS]])
_SIGN_ABS = np.array([[-_ABS], [_ABS]])
#: Margin [periods] of the peak / pole tests of sin, cos and tan: far above the rounding error
#: of ``(x - c) / period`` (a few 1e-16 relative), far below anything that changes a bound:
#: a peak at distance delta of an end point changes the value there by delta^2 / 2.
_PEAK_MARGIN = 1e-9

Pair = tuple[Any, Any]


# --- outward rounding ----------------------------------------------------------------------------


def _widen_dn(x: Any, rel: float) -> Any:
    """``x - (|x| rel + 1e-300)``, with an overflowed ``+inf`` first lowered to the largest float.

    The result is never ``+inf``; a NaN stays NaN (the callers that may meet one guard it).
    """
    m = np.minimum(x, _MAXF)
    t = np.abs(m)
    t *= rel
    t += _ABS
    m -= t
    return m


def _widen_up(x: Any, rel: float) -> Any:
    """``x + (|x| rel + 1e-300)``, with an overflowed ``-inf`` first raised to ``-max float``."""
    m = np.maximum(x, -_MAXF)
    t = np.abs(m)
    t *= rel
    t += _ABS
    m += t
    return m


def _dn(x: Any) -> Any:
    """Round the result of a correctly rounded operation (+ - * / sqrt) down.

    With ``x = fl(v)`` rounded to nearest, ``|x| eps >= ulp(x)`` (``eps = 2^-52``; the
    product is exact or rounds to at least ``ulp(x)``, which is representable), so
    ``x - |x| eps`` is at least one ulp below ``x``; rounding that difference moves it up by at
    most half an ulp, which leaves it below ``x - ulp(x) / 2 <= v``.  The ``1e-300`` covers
    subnormal and zero results (their error is at most half of ``2^-1074``).
    """
    return _widen_dn(x, _EPS)


def _up(x: Any) -> Any:
    """Round the result of a correctly rounded operation up (see :func:`_dn`)."""
    return _widen_up(x, _EPS)


def _dn_lib(x: Any) -> Any:
    """Widen a library-function lower end point by ``8 eps |x| + 1e-300`` toward -inf."""
    return _widen_dn(x, _REL)


def _up_lib(x: Any) -> Any:
    """Widen a library-function upper end point by ``8 eps |x| + 1e-300`` toward +inf."""
    return _widen_up(x, _REL)


def _full() -> Pair:
    return np.float64(-_INF), np.float64(_INF)


def _guard(lo: Any, hi: Any) -> Pair:
    """Replace NaN end points by -inf / +inf (no information)."""
    return np.fmax(lo, -_INF), np.fmin(hi, _INF)


def _is_point(lo: Any, hi: Any) -> bool:
    """Whether an interval is one scalar value (a constant or a fixed parameter)."""
    return np.ndim(lo) == 0 and np.ndim(hi) == 0 and bool(lo == hi)


# --- arithmetic --------------------------------------------------------------------------------


def _assign(al: Any, ah: Any) -> Pair:
    return al, ah


def _neg(al: Any, ah: Any) -> Pair:
    return -ah, -al


def _buffer(a: Any, b: Any) -> Any:
    """A fresh ``(2, *shape)`` array for a result over boxes ``(N,)`` (or ``(k, N)``: k
    instructions of the grouped evaluation), or None if both are scalars."""
    if a.ndim:
        return np.empty((2, *a.shape))
    if b.ndim:
        return np.empty((2, *b.shape))
    return None


def _round_rows(r: Any) -> Pair:
    """Round a fresh ``(2, ...)`` result (``r[0]`` lower, ``r[1]`` upper) outward like _dn / _up.

    ``r -+ |r| eps`` moves each end point at least half an ulp outward (see :func:`_dn`); the
    ``-+ 1e-300`` then covers subnormal and zero results.  Overflowed end points are first
    clamped (``+inf`` lower to the largest float, ``-inf`` upper to minus it).
    """
    flat = r.reshape(2, -1)  # a view (the buffer is contiguous): the rows' constants broadcast
    np.minimum(flat, _CLAMP_HI, out=flat)
    np.maximum(flat, _CLAMP_LO, out=flat)
    t = np.abs(flat)
    t *= _SIGN_EPS
    flat += t
    flat += _SIGN_ABS
    return r[0], r[1]


def _add(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    r = _buffer(al, bl)
    if r is None:
        return _dn(al + bl), _up(ah + bh)
    np.add(al, bl, out=r[0])
    np.add(ah, bh, out=r[1])
    return _round_rows(r)


def _sub(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    r = _buffer(al, bl)
    if r is None:
        return _dn(al - bh), _up(ah - bl)
    np.subtract(al, bh, out=r[0])
    np.subtract(ah, bl, out=r[1])
    return _round_rows(r)


def _scale(al: Any, ah: Any, c: float) -> Pair:
    """``c * [al, ah]`` for a scalar constant ``c``."""
    if c == 0:
        z = np.zeros_like(al) if al.ndim else np.float64(0.0)
        return z, z
    if c < 0:
        al, ah = ah, al
    if not al.ndim:
        return _dn(al * c), _up(ah * c)
    r = np.empty((2, al.shape[0]))
    np.multiply(al, c, out=r[0])
    np.multiply(ah, c, out=r[1])
    return _round_rows(r)


def _mul(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    if _is_point(bl, bh):
        return _scale(al, ah, float(bl))
    if _is_point(al, ah):
        return _scale(bl, bh, float(al))
    r = _buffer(al, bl)
    p1 = al * bl
    p2 = al * bh
    p3 = ah * bl
    p4 = ah * bh
    # fmin / fmax skip the NaN of 0 * inf (whose value is 0, covered by the other products
    # unless all four are NaN, which the guard turns into [-inf, inf]).
    if r is None:
        lo = np.fmin(np.fmin(p1, p2), np.fmin(p3, p4))
        hi = np.fmax(np.fmax(p1, p2), np.fmax(p3, p4))
        return _guard(_dn(lo), _up(hi))
    np.fmin(np.fmin(p1, p2), np.fmin(p3, p4), out=r[0])
    np.fmax(np.fmax(p1, p2, out=p1), np.fmax(p3, p4, out=p3), out=r[1])
    return _guard(*_round_rows(r))


def _div(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    if _is_point(bl, bh) and float(bl) != 0.0:
        c = float(bl)
        if c < 0:
            al, ah = ah, al
        return _dn(al / c), _up(ah / c)
    q1 = al / bl
    q2 = al / bh
    q3 = ah / bl
    q4 = ah / bh
    lo = np.fmin(np.fmin(q1, q2), np.fmin(q3, q4))
    hi = np.fmax(np.fmax(q1, q2), np.fmax(q3, q4))
    zero = (bl <= 0) & (bh >= 0)
    lo = np.where(zero, -_INF, _dn(lo))
    hi = np.where(zero, _INF, _up(hi))
    return _guard(lo, hi)


def _inv(al: Any, ah: Any) -> Pair:
    zero = (al <= 0) & (ah >= 0)
    return np.where(zero, -_INF, _dn(1.0 / ah)), np.where(zero, _INF, _up(1.0 / al))


def _magnitude(al: Any, ah: Any) -> Pair:
    """Exact range of ``|x|``."""
    aal = np.abs(al)
    aah = np.abs(ah)
    lo = np.where((al <= 0) & (ah >= 0), 0.0, np.minimum(aal, aah))
    return lo, np.maximum(aal, aah)


def _fabs(al: Any, ah: Any) -> Pair:
    return _magnitude(al, ah)


def _sq(al: Any, ah: Any) -> Pair:
    ml, mh = _magnitude(al, ah)
    return np.maximum(_dn(ml * ml), 0.0), _up(mh * mh)


def _twice(al: Any, ah: Any) -> Pair:
    return _dn(2.0 * al), _up(2.0 * ah)


def _sqrt(al: Any, ah: Any) -> Pair:
    bad = ah < 0
    lo = np.maximum(_dn(np.sqrt(np.maximum(al, 0.0))), 0.0)
    hi = _up(np.sqrt(np.maximum(ah, 0.0)))
    return np.where(bad, -_INF, lo), np.where(bad, _INF, hi)


def _fmin(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    return np.minimum(al, bl), np.minimum(ah, bh)


def _fmax(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    return np.maximum(al, bl), np.maximum(ah, bh)


def _sign(al: Any, ah: Any) -> Pair:
    return np.sign(al), np.sign(ah)


def _floor(al: Any, ah: Any) -> Pair:
    return np.floor(al), np.floor(ah)


def _ceil(al: Any, ah: Any) -> Pair:
    return np.ceil(al), np.ceil(ah)


# --- monotone library functions ----------------------------------------------------------------


def _increasing(
    fun: Callable[[Any], Any],
    al: Any,
    ah: Any,
    domain: tuple[float, float] = (-_INF, _INF),
    image: tuple[float, float] = (-_INF, _INF),
) -> Pair:
    """Range of a non-decreasing library function on its closed ``domain`` (clipped)."""
    d0, d1 = domain
    bad = (ah < d0) | (al > d1)
    lo = np.clip(_dn_lib(fun(np.clip(al, d0, d1))), image[0], image[1])
    hi = np.clip(_up_lib(fun(np.clip(ah, d0, d1))), image[0], image[1])
    if d0 == -_INF and d1 == _INF:
        return lo, hi
    return np.where(bad, -_INF, lo), np.where(bad, _INF, hi)


def _exp(al: Any, ah: Any) -> Pair:
    return _increasing(np.exp, al, ah, image=(0.0, _INF))


def _expm1(al: Any, ah: Any) -> Pair:
    return _increasing(np.expm1, al, ah, image=(-1.0, _INF))


def _log(al: Any, ah: Any) -> Pair:
    return _increasing(np.log, al, ah, domain=(0.0, _INF))


def _log1p(al: Any, ah: Any) -> Pair:
    return _increasing(np.log1p, al, ah, domain=(-1.0, _INF))


def _atan(al: Any, ah: Any) -> Pair:
    return _increasing(np.arctan, al, ah, image=(-_HALF_PI_UP, _HALF_PI_UP))


def _asin(al: Any, ah: Any) -> Pair:
    return _increasing(np.arcsin, al, ah, domain=(-1.0, 1.0), image=(-_HALF_PI_UP, _HALF_PI_UP))


def _acos(al: Any, ah: Any) -> Pair:
    # acos(x) = pi/2 - asin(x) is decreasing: reverse the end points.
    bad = (ah < -1.0) | (al > 1.0)
    lo = np.clip(_dn_lib(np.arccos(np.clip(ah, -1.0, 1.0))), 0.0, _PI_UP)
    hi = np.clip(_up_lib(np.arccos(np.clip(al, -1.0, 1.0))), 0.0, _PI_UP)
    return np.where(bad, -_INF, lo), np.where(bad, _INF, hi)


def _tanh(al: Any, ah: Any) -> Pair:
    return _increasing(np.tanh, al, ah, image=(-1.0, 1.0))


def _sinh(al: Any, ah: Any) -> Pair:
    return _increasing(np.sinh, al, ah)


def _asinh(al: Any, ah: Any) -> Pair:
    return _increasing(np.arcsinh, al, ah)


def _acosh(al: Any, ah: Any) -> Pair:
    return _increasing(np.arccosh, al, ah, domain=(1.0, _INF), image=(0.0, _INF))


def _atanh(al: Any, ah: Any) -> Pair:
    return _increasing(np.arctanh, al, ah, domain=(-1.0, 1.0))


def _cosh(al: Any, ah: Any) -> Pair:
    # Even and increasing in |x|.
    ml, mh = _magnitude(al, ah)
    return np.maximum(_dn_lib(np.cosh(ml)), 1.0), _up_lib(np.cosh(mh))


def _hypot(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    # Increasing in |x| and in |y|.
    xl, xh = _magnitude(al, ah)
    yl, yh = _magnitude(bl, bh)
    return np.maximum(_dn_lib(np.hypot(xl, yl)), 0.0), _up_lib(np.hypot(xh, yh))


# --- periodic functions --------------------------------------------------------------------------


def _contains_peak(al: Any, ah: Any, offset: float, period: float) -> Any:
    """Whether ``[al, ah]`` may contain a point ``offset + k period`` (k integer).

    Conservative: a peak within ``_PEAK_MARGIN`` periods (relative to the magnitude) of an end
    point counts as contained, which covers the rounding of ``(x - offset) / period``.
    """
    tl = (al - offset) / period
    th = (ah - offset) / period
    tl = tl - _PEAK_MARGIN * (1.0 + np.abs(tl))
    th = th + _PEAK_MARGIN * (1.0 + np.abs(th))
    return np.floor(th) >= np.ceil(tl)


def _periodic(fun: Callable[[Any], Any], al: Any, ah: Any, max_at: float, min_at: float) -> Pair:
    """Range of ``sin`` or ``cos`` (maxima at ``max_at + 2 k pi``, minima at ``min_at + ...``)."""
    wide = ~(ah - al < _TWO_PI_DOWN)  # also catches infinite end points
    has_max = wide | _contains_peak(al, ah, max_at, 2.0 * np.pi)
    has_min = wide | _contains_peak(al, ah, min_at, 2.0 * np.pi)
    fl = fun(al)
    fh = fun(ah)
    lo = np.where(has_min, -1.0, np.maximum(_dn_lib(np.fmin(fl, fh)), -1.0))
    hi = np.where(has_max, 1.0, np.minimum(_up_lib(np.fmax(fl, fh)), 1.0))
    # NaN (sin of an infinite end point) only occurs where ``wide`` already chose +-1.
    return lo, hi


def _sin(al: Any, ah: Any) -> Pair:
    return _periodic(np.sin, al, ah, 0.5 * np.pi, -0.5 * np.pi)


def _cos(al: Any, ah: Any) -> Pair:
    return _periodic(np.cos, al, ah, 0.0, np.pi)


def _tan(al: Any, ah: Any) -> Pair:
    pole = ~(ah - al < np.pi) | _contains_peak(al, ah, 0.5 * np.pi, np.pi)
    lo = np.where(pole, -_INF, _dn_lib(np.tan(al)))
    hi = np.where(pole, _INF, _up_lib(np.tan(ah)))
    return _guard(lo, hi)


def _corners(fun: Callable[[Any, Any], Any], al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    """Hull of ``fun`` at the four corners (for functions monotone in each argument)."""
    c1 = fun(al, bl)
    c2 = fun(al, bh)
    c3 = fun(ah, bl)
    c4 = fun(ah, bh)
    lo = np.fmin(np.fmin(c1, c2), np.fmin(c3, c4))
    hi = np.fmax(np.fmax(c1, c2), np.fmax(c3, c4))
    return _dn_lib(lo), _up_lib(hi)


def _atan2(yl: Any, yh: Any, xl: Any, xh: Any) -> Pair:
    # atan2(y, x) is continuous and monotone in each argument on each of the half planes
    # x > 0, y > 0 and y < 0, so its range over a box inside one of them is the hull of the
    # corner values; any other box may touch the origin or the branch cut (x <= 0, y = 0).
    lo, hi = _corners(np.arctan2, yl, yh, xl, xh)
    good = (xl > 0) | (yl > 0) | (yh < 0)
    lo = np.where(good, np.maximum(lo, -_PI_UP), -_PI_UP)
    hi = np.where(good, np.minimum(hi, _PI_UP), _PI_UP)
    return _guard(lo, hi)


# --- powers ------------------------------------------------------------------------------------


def _pow(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    """``x ** y`` (casadi's ``pow`` and ``constpow``; both are ``std::pow``)."""
    if _is_point(bl, bh) and float(bl) == round(float(bl)):
        return _integer_pow(al, ah, float(bl))
    ints = (bl == bh) & (bl == np.round(bl))
    lo, hi = _general_pow(al, ah, bl, bh)
    if not np.any(ints):
        return lo, hi
    n = np.where(ints, bl, 0.0)
    il, ih = _integer_pow(al, ah, n)
    return np.where(ints, il, lo), np.where(ints, ih, hi)


def _integer_pow(al: Any, ah: Any, n: Any) -> Pair:
    """``x ** n`` for an integer-valued exponent ``n`` (scalar or per box)."""
    pl = np.power(al, n)
    ph = np.power(ah, n)
    lo = _dn_lib(np.fmin(pl, ph))
    hi = _up_lib(np.fmax(pl, ph))
    zero = (al <= 0) & (ah >= 0)
    even = np.remainder(n, 2.0) == 0
    # Zero inside: positive even powers reach 0, negative powers are unbounded (a pole);
    # otherwise x ** n is monotone on the interval and the end points give the range.
    lo = np.where(zero & even & (n > 0), 0.0, lo)
    lo = np.where(zero & (n < 0), -_INF, lo)
    hi = np.where(zero & (n < 0), _INF, hi)
    lo = np.where(n == 0, 1.0, lo)
    hi = np.where(n == 0, 1.0, hi)
    lo = np.where(even & (n > 0), np.maximum(lo, 0.0), lo)
    return _guard(lo, hi)


def _general_pow(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    """``x ** y`` where the exponent interval is not one integer.

    On ``x >= 0`` the function is monotone in each argument (in ``x`` with the sign of ``y``,
    in ``y`` with the sign of ``log x``), so the corner values give its range (``0 ** y`` for
    negative ``y`` is ``+inf``, which keeps the hull valid near ``(0, 0)``).  Negative ``x`` is
    only in the domain for integer ``y``: when the exponent interval holds an integer, the
    result is unbounded; otherwise the negative part of ``x`` is outside the domain and dropped.
    """
    base_lo = np.maximum(al, 0.0)
    lo, hi = _corners(np.power, base_lo, ah, bl, bh)
    lo = np.maximum(lo, 0.0)
    has_int = np.ceil(bl) <= bh
    unbounded = (al < 0) & has_int
    bad = ah < 0
    lo = np.where(unbounded | bad, -_INF, lo)
    hi = np.where(unbounded | bad, _INF, hi)
    return _guard(lo, hi)


# --- logic -------------------------------------------------------------------------------------


def _truth(surely_true: Any, surely_false: Any) -> Pair:
    """Interval of a 0/1 truth value from what is certain."""
    return np.where(surely_true, 1.0, 0.0), np.where(surely_false, 0.0, 1.0)


def _nonzero(al: Any, ah: Any) -> Pair:
    """(surely nonzero, surely zero) of an interval."""
    return (al > 0) | (ah < 0), (al == 0) & (ah == 0)


def _lt(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    return _truth(ah < bl, al >= bh)


def _le(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    return _truth(ah <= bl, al > bh)


def _eq(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    return _truth((al == ah) & (bl == bh) & (al == bl), (ah < bl) | (bh < al))


def _ne(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    return _truth((ah < bl) | (bh < al), (al == ah) & (bl == bh) & (al == bl))


def _not(al: Any, ah: Any) -> Pair:
    nz, z = _nonzero(al, ah)
    return _truth(z, nz)


def _and(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    anz, az = _nonzero(al, ah)
    bnz, bz = _nonzero(bl, bh)
    return _truth(anz & bnz, az | bz)


def _or(al: Any, ah: Any, bl: Any, bh: Any) -> Pair:
    anz, az = _nonzero(al, ah)
    bnz, bz = _nonzero(bl, bh)
    return _truth(anz | bnz, az & bz)


def _if_else_zero(cl: Any, ch: Any, yl: Any, yh: Any) -> Pair:
    # casadi: if_else_zero(c, y) = (c == 0) ? 0 : y
    nz, z = _nonzero(cl, ch)
    lo = np.where(nz, yl, np.where(z, 0.0, np.minimum(yl, 0.0)))
    hi = np.where(nz, yh, np.where(z, 0.0, np.maximum(yh, 0.0)))
    return lo, hi


# --- operation table ----------------------------------------------------------------------------

_UNARY_NAMES: dict[str, Callable[[Any, Any], Pair]] = {
    "OP_ASSIGN": _assign,
    "OP_NEG": _neg,
    "OP_SQ": _sq,
    "OP_TWICE": _twice,
    "OP_SQRT": _sqrt,
    "OP_INV": _inv,
    "OP_FABS": _fabs,
    "OP_SIGN": _sign,
    "OP_FLOOR": _floor,
    "OP_CEIL": _ceil,
    "OP_SIN": _sin,
    "OP_COS": _cos,
    "OP_TAN": _tan,
    "OP_EXP": _exp,
    "OP_EXPM1": _expm1,
    "OP_LOG": _log,
    "OP_LOG1P": _log1p,
    "OP_ASIN": _asin,
    "OP_ACOS": _acos,
    "OP_ATAN": _atan,
    "OP_SINH": _sinh,
    "OP_COSH": _cosh,
    "OP_TANH": _tanh,
    "OP_ASINH": _asinh,
    "OP_ACOSH": _acosh,
    "OP_ATANH": _atanh,
    "OP_NOT": _not,
}
_BINARY_NAMES: dict[str, Callable[[Any, Any, Any, Any], Pair]] = {
    "OP_ADD": _add,
    "OP_SUB": _sub,
    "OP_MUL": _mul,
    "OP_DIV": _div,
    "OP_POW": _pow,
    "OP_CONSTPOW": _pow,
    "OP_ATAN2": _atan2,
    "OP_FMIN": _fmin,
    "OP_FMAX": _fmax,
    "OP_HYPOT": _hypot,
    "OP_LT": _lt,
    "OP_LE": _le,
    "OP_EQ": _eq,
    "OP_NE": _ne,
    "OP_AND": _and,
    "OP_OR": _or,
    "OP_IF_ELSE_ZERO": _if_else_zero,
}
#: Names of the casadi operations :class:`IntervalFunction` evaluates (besides input, output
#: and constants).
SUPPORTED_OPERATIONS: tuple[str, ...] = tuple(sorted({*_UNARY_NAMES, *_BINARY_NAMES}))

#: Rules evaluated for many instructions at once (arguments of shape ``(k, N)``): element-wise
#: for any shape (their scalar shortcuts only apply to scalars), and without jumps.
_GROUPED = frozenset((
    _add, _sub, _mul, _assign, _neg, _sq, _twice, _sqrt, _inv, _fabs, _sin, _cos, _tan, _exp,
    _expm1, _log, _log1p, _asin, _acos, _atan, _sinh, _cosh, _tanh, _asinh, _acosh, _atanh,
    _div, _fmin, _fmax, _hypot))
#: Largest number of boxes evaluated grouped: beyond it the one-by-one evaluation's fixed cost
#: per instruction is spread thin enough, and its short-lived arrays stay in the caches where
#: the grouped ones (instructions x boxes) do not (the 4-variable Taylor function of the
#: flagship's axis: 20 against 75 ms for 128 boxes, 60 against 92 ms for 512, even at 1024).
_GROUP_BOXES = 768

# --- jumps ---------------------------------------------------------------------------------------
# Where an operation with a jump may switch inside a box, a function built from it need not obey
# the mean value theorem there; these tests say where that may happen (from the argument
# enclosures).  fabs, fmin and fmax are continuous; poles (1/x, tan, log at 0, ...) give
# unbounded enclosures instead.


def _undecided(al: Any, ah: Any) -> Any:
    """Whether ``x != 0`` is undecided on ``[al, ah]``."""
    nz, z = _nonzero(al, ah)
    return ~(nz | z)


def _jump_floor(al: Any, ah: Any) -> Any:
    return np.floor(al) != np.floor(ah)


def _jump_ceil(al: Any, ah: Any) -> Any:
    return np.ceil(al) != np.ceil(ah)


def _jump_lt(al: Any, ah: Any, bl: Any, bh: Any) -> Any:
    return ~((ah < bl) | (al >= bh))


def _jump_le(al: Any, ah: Any, bl: Any, bh: Any) -> Any:
    return ~((ah <= bl) | (al > bh))


def _jump_eq(al: Any, ah: Any, bl: Any, bh: Any) -> Any:
    return ~(((al == ah) & (bl == bh) & (al == bl)) | (ah < bl) | (bh < al))


def _jump_logic(al: Any, ah: Any, bl: Any, bh: Any) -> Any:
    return _undecided(al, ah) | _undecided(bl, bh)


def _jump_if_else_zero(cl: Any, ch: Any, yl: Any, yh: Any) -> Any:
    return _undecided(cl, ch)


def _jump_atan2(yl: Any, yh: Any, xl: Any, xh: Any) -> Any:
    # the branch cut x <= 0, y = 0 (and the origin) may meet the box
    return ~((xl > 0) | (yl > 0) | (yh < 0))


_JUMPS: dict[str, Callable[..., Any]] = {
    "OP_FLOOR": _jump_floor,
    "OP_CEIL": _jump_ceil,
    "OP_SIGN": _undecided,
    "OP_NOT": _undecided,
    "OP_LT": _jump_lt,
    "OP_LE": _jump_le,
    "OP_EQ": _jump_eq,
    "OP_NE": _jump_eq,
    "OP_AND": _jump_logic,
    "OP_OR": _jump_logic,
    "OP_IF_ELSE_ZERO": _jump_if_else_zero,
    "OP_ATAN2": _jump_atan2,
}

# Program step kinds.
_INPUT, _CONST, _OUTPUT, _UNARY, _BINARY = range(5)
_KINDS = (_INPUT, _CONST, _OUTPUT, _UNARY, _BINARY)
_UNSET = object()
#: The rules :mod:`tolalloc.proof.native` computes in C, with its step codes.
_NATIVE_RULES: dict[Any, int] = {
    _assign: 2, _neg: 3, _sq: 4, _twice: 5, _sqrt: 6, _inv: 7, _fabs: 8, _sin: 9, _cos: 10,
    _add: 11, _sub: 12, _mul: 13, _div: 14}


def _op_names() -> dict[int, str]:
    import casadi as ca

    return {getattr(ca, name): name for name in dir(ca) if name.startswith("OP_")}


def _const_pair(value: float) -> Pair:
    """Enclosure of a constant of the graph (infinite or NaN constants made safe)."""
    if np.isnan(value):
        return _full()
    if value == _INF:
        return np.float64(_MAXF), np.float64(_INF)
    if value == -_INF:
        return np.float64(-_INF), np.float64(-_MAXF)
    return np.float64(value), np.float64(value)


class IntervalFunction:
    """Interval extension of a CasADi function with one vector input and one output.

    Parameters
    ----------
    function
        A ``casadi.Function`` with one input and one output.  An ``SXFunction`` is used as is;
        any other function (an ``MXFunction``) is ``expand()``-ed first.  A matrix or sparse
        input is addressed by its dense column-major (casadi ``vec``) index ``0 .. n - 1``; a
        matrix output is flattened column-major like ``casadi.vec`` into ``m`` entries, and
        its structural zeros are exactly ``[0, 0]``.

    Raises
    ------
    TypeError
        If ``function`` is not a ``casadi.Function``.
    ValueError
        If it does not have exactly one input and one output.
    NotImplementedError
        If its instruction list holds an operation without an interval rule (the message
        names it); see :data:`SUPPORTED_OPERATIONS`.

    Notes
    -----
    See the module docstring for what the result proves.
    """

    def __init__(self, function: Any) -> None:
        import casadi as ca

        if not isinstance(function, ca.Function):
            raise TypeError(f"expected a casadi.Function, got {type(function).__name__}")
        if function.n_in() != 1 or function.n_out() != 1:
            raise ValueError(
                f"function {function.name()!r} must have one input and one output, "
                f"has {function.n_in()} and {function.n_out()}"
            )
        if not function.is_a("SXFunction"):
            function = function.expand()
        self.function = function
        #: Number of input entries ``n`` (dense, column-major).
        self.n_in: int = int(function.numel_in(0))
        #: Number of output entries ``m`` (dense, column-major).
        self.n_out: int = int(function.numel_out(0))
        self.n_instructions: int = int(function.n_instructions())
        self._work_size = int(function.sz_w())
        self._program = self._compile(function)
        self._schedule: _Schedule | None = None
        self._native: Any = _UNSET  # the compiled program (None: not available), made once

    @staticmethod
    def _compile(function: Any) -> list[tuple[int, Any, int, int, int, Any]]:
        import casadi as ca

        names = _op_names()
        in_index = [int(k) for k in function.sparsity_in(0).find()]
        out_index = [int(k) for k in function.sparsity_out(0).find()]
        program: list[tuple[int, Any, int, int, int, Any]] = []
        for k in range(function.n_instructions()):
            op = function.instruction_id(k)
            args = [int(a) for a in function.instruction_input(k)]
            outs = [int(o) for o in function.instruction_output(k)]
            if op == ca.OP_INPUT:
                program.append((_INPUT, None, in_index[args[1]], 0, outs[0], None))
            elif op == ca.OP_CONST:
                program.append(
                    (_CONST, _const_pair(function.instruction_constant(k)), 0, 0, outs[0], None)
                )
            elif op == ca.OP_OUTPUT:
                program.append((_OUTPUT, None, args[0], out_index[outs[1]], 0, None))
            else:
                name = names.get(op, f"opcode {op}")
                jump = _JUMPS.get(name)
                if name in _UNARY_NAMES:
                    program.append((_UNARY, _UNARY_NAMES[name], args[0], 0, outs[0], jump))
                elif name in _BINARY_NAMES:
                    program.append((_BINARY, _BINARY_NAMES[name], args[0], args[1], outs[0], jump))
                else:
                    raise NotImplementedError(
                        f"IntervalFunction: casadi operation {name} (instruction {k} of "
                        f"{function.name()!r}) has no interval rule; supported: "
                        + ", ".join(SUPPORTED_OPERATIONS)
                    )
        return program

    def __call__(
        self, lower: ArrayLike, upper: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Enclose the function over each of ``N`` boxes.

        Parameters
        ----------
        lower, upper
            Box corners [input units], shape ``(N, n)`` (or ``(n,)`` for one box); finite,
            ``lower <= upper``.

        Returns
        -------
        tuple of NDArray[np.float64]
            ``(out_lower, out_upper)`` [output units], shape ``(N, m)`` (``(m,)`` for a
            1-D input), ``out_lower <= f(x) <= out_upper`` for every ``x`` in the box at
            which ``f`` is defined.

        Raises
        ------
        ValueError
            On a shape mismatch, a non-finite end point or ``lower > upper``.
        """
        out_lo, out_hi, _ = self._evaluate(lower, upper, track_jumps=False)
        return out_lo, out_hi

    def with_smoothness(
        self, lower: ArrayLike, upper: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Like calling the object, plus where no operation with a jump may switch.

        Returns
        -------
        tuple
            ``(out_lower, out_upper, smooth)``; ``smooth`` (shape ``(N,)``, or a scalar bool
            for a 1-D input) is True for the boxes on which no ``floor``, ``ceil``,
            ``sign``, comparison, logical operation, ``if_else`` switch or ``atan2`` branch cut
            can change branch: there every operation is continuous, and smooth wherever its
            derivative enclosure is bounded.
        """
        return self._evaluate(lower, upper, track_jumps=True)

    def _evaluate(
        self, lower: ArrayLike, upper: ArrayLike, *, track_jumps: bool,
        grouped: bool | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], Any]:
        """By the compiled rules where they serve (``grouped`` None; see
        :meth:`_run_native`), else: few boxes, the instructions level by level, those of one
        rule and level at once (see :class:`_Schedule`); many: one by one.  All give the same
        numbers, except where the one-by-one evaluation takes a scalar shortcut for a fixed
        input (a product with an exact zero, a sum of two fixed values): there the grouped
        rules, which see arrays, may round one ulp or 1e-300 further out; and the compiled
        ``sin`` and ``cos`` are C's, which may differ from numpy's by an ulp (within the
        widening of both)."""
        lo_in, hi_in, single = self._check_input(lower, upper)
        n_box = lo_in.shape[0]
        out_lo = np.zeros((n_box, self.n_out))
        out_hi = np.zeros((n_box, self.n_out))
        jumps = np.zeros(n_box, dtype=bool)
        automatic = grouped is None
        if grouped is None:
            grouped = 0 < n_box <= _GROUP_BOXES
        with np.errstate(all="ignore"):
            if automatic and self._run_native(lo_in, hi_in, out_lo, out_hi):
                pass  # the compiled rules: the one-by-one evaluation's numbers
            elif grouped:
                if self._schedule is None:
                    self._schedule = _Schedule(self._program)
                self._schedule.run(lo_in, hi_in, out_lo, out_hi, jumps if track_jumps else None)
            else:
                self._run_each(lo_in, hi_in, out_lo, out_hi, jumps if track_jumps else None)
        if single:
            return out_lo[0], out_hi[0], bool(~jumps[0])
        return out_lo, out_hi, ~jumps

    def _check_input(self, lower: ArrayLike, upper: ArrayLike
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
        lo_in = np.asarray(lower, dtype=np.float64)
        hi_in = np.asarray(upper, dtype=np.float64)
        single = lo_in.ndim == 1
        if single:
            lo_in = lo_in[None, :]
            hi_in = hi_in[None, :]
        if lo_in.shape != hi_in.shape or lo_in.ndim != 2 or lo_in.shape[1] != self.n_in:
            raise ValueError(
                f"lower and upper must both have shape (N, {self.n_in}), "
                f"got {np.shape(lower)} and {np.shape(upper)}"
            )
        if not (np.all(np.isfinite(lo_in)) and np.all(np.isfinite(hi_in))):
            raise ValueError("box end points must be finite")
        if np.any(lo_in > hi_in):
            raise ValueError("lower must not exceed upper")
        return lo_in, hi_in, single

    def _evaluate_each(
        self, lower: ArrayLike, upper: ArrayLike, *, track_jumps: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], Any]:
        """The instructions one by one, whatever the number of boxes (the reference for the
        grouped evaluation)."""
        return self._evaluate(lower, upper, track_jumps=track_jumps, grouped=False)

    def _run_native(self, lo_in: NDArray, hi_in: NDArray, out_lo: NDArray,
                    out_hi: NDArray) -> bool:
        """Evaluate by the compiled rules (:mod:`tolalloc.proof.native`) where they give the
        one-by-one evaluation's numbers with every input an array (a program without jumps
        or other rules; not for the many boxes with a fixed input column that the one-by-one
        evaluation takes as a scalar). For few boxes these replace the grouped evaluation's,
        which differ only for a product with an exact zero constant: ``[0, 0]`` here, the
        rounded ``[-1e-300, 1e-300]`` there (both sound). Whether it did."""
        if self._native is _UNSET:
            from .native import native_program

            self._native = native_program(self._program, _NATIVE_RULES, _KINDS, self.n_in,
                                          self.n_out, self._work_size)
        if self._native is None or lo_in.shape[0] == 0:
            return False
        if lo_in.shape[0] > _GROUP_BOXES and np.any(
                np.all((lo_in == lo_in[0]) & (hi_in == lo_in[0]), axis=0)):
            return False  # a fixed column: the one-by-one evaluation takes it as a scalar
        self._native(lo_in, hi_in, out_lo, out_hi)
        return True

    def _run_each(self, lo_in: NDArray, hi_in: NDArray, out_lo: NDArray, out_hi: NDArray,
                  jumps: NDArray | None) -> None:
        """Evaluate the boxes ``(N, n)`` instruction by instruction into ``out_lo``,
        ``out_hi`` ``(N, m)``, and OR the possible jumps into ``jumps`` ``(N,)`` if given."""
        n_box = lo_in.shape[0]
        columns_lo: list[Any] = []
        columns_hi: list[Any] = []
        if n_box:
            fixed = np.all((lo_in == lo_in[0]) & (hi_in == lo_in[0]), axis=0)
        else:
            fixed = np.zeros(self.n_in, dtype=bool)
        for j in range(self.n_in):
            if fixed[j]:
                columns_lo.append(np.float64(lo_in[0, j]))
                columns_hi.append(columns_lo[-1])
            else:
                columns_lo.append(np.ascontiguousarray(lo_in[:, j]))
                columns_hi.append(np.ascontiguousarray(hi_in[:, j]))
        wl: list[Any] = [None] * self._work_size
        wh: list[Any] = [None] * self._work_size
        for kind, fun, a, b, o, jump in self._program:
            if kind == _BINARY:
                if jumps is not None and jump is not None:
                    jumps |= jump(wl[a], wh[a], wl[b], wh[b])
                wl[o], wh[o] = fun(wl[a], wh[a], wl[b], wh[b])
            elif kind == _UNARY:
                if jumps is not None and jump is not None:
                    jumps |= jump(wl[a], wh[a])
                wl[o], wh[o] = fun(wl[a], wh[a])
            elif kind == _INPUT:
                wl[o] = columns_lo[a]
                wh[o] = columns_hi[a]
            elif kind == _CONST:
                wl[o], wh[o] = fun
            else:  # _OUTPUT
                out_lo[:, b] = wl[a]
                out_hi[:, b] = wh[a]


class _Schedule:
    """The program of an :class:`IntervalFunction` rearranged for grouped evaluation.

    Every instruction gets a level (one more than its arguments'; inputs and constants 0);
    instructions of one level do not depend on each other, so those of one rule in
    :data:`_GROUPED` run as one call on ``(k, N)`` arrays gathered from a register file, which
    replaces thousands of numpy calls on short arrays by a few hundred on long ones (the
    interval rules are element-wise, so every entry is computed as before).  Instructions
    whose arguments are all constants are folded once here; the others (rules with jumps or
    scalar special cases) run one by one, with constants passed as scalars as in
    :meth:`IntervalFunction._evaluate_each`.  Registers are reused once a value is dead.
    """

    def __init__(self, program: Sequence[tuple[int, Any, int, int, int, Any]]) -> None:
        values = _Values.of(program)
        constants = values.constants
        order = _step_order(values)
        # Registers: inputs first, then the constants that grouped steps read, then results
        # (a register is reused after the last step that reads its value).
        grouped_constants = sorted({x for _, kind, _, members, _ in order if kind == 0
                                    for _, args in members for x in args if x in constants})
        slot: dict[int, int] = {}
        for value in values.inputs:
            slot[value] = len(slot)
        for value in grouped_constants:
            slot[value] = len(slot)
        self.steps, self.size = _register_steps(order, constants, slot,
                                                _dying_after(values, order))
        self.inputs = [(slot[value], j) for value, j in values.inputs.items()]
        self.constant_rows = [(slot[value], constants[value]) for value in grouped_constants]
        self.outputs: list[tuple[tuple[str, Any], int]] = [
            (("c", constants[value]) if value in constants else ("r", slot[value]), b)
            for value, b in values.outputs]

    def run(self, lo_in: NDArray, hi_in: NDArray, out_lo: NDArray, out_hi: NDArray,
            jumps: NDArray | None) -> None:
        """Evaluate the boxes ``(N, n)`` into ``out_lo``, ``out_hi`` ``(N, m)`` (views), and
        OR the possible jumps into ``jumps`` ``(N,)`` if given."""
        n_box = lo_in.shape[0]
        lo = np.empty((self.size, n_box))
        hi = np.empty((self.size, n_box))
        for row, j in self.inputs:
            lo[row] = lo_in[:, j]
            hi[row] = hi_in[:, j]
        for row, (cl, ch) in self.constant_rows:
            lo[row] = cl
            hi[row] = ch
        for fun, args, outs, jump, grouped in self.steps:
            if grouped:
                if len(args) == 1:
                    rl, rh = fun(lo[args[0]], hi[args[0]])
                else:
                    rl, rh = fun(lo[args[0]], hi[args[0]], lo[args[1]], hi[args[1]])
                lo[outs] = rl
                hi[outs] = rh
            else:
                values = [e for kind, ref in args
                          for e in (ref if kind == "c" else (lo[ref], hi[ref]))]
                if jumps is not None and jump is not None:
                    jumps |= jump(*values)
                rl, rh = fun(*values)
                lo[outs] = rl
                hi[outs] = rh
        for (kind, ref), b in self.outputs:
            if kind == "c":
                out_lo[:, b], out_hi[:, b] = ref
            else:
                out_lo[:, b] = lo[ref]
                out_hi[:, b] = hi[ref]


@dataclass(frozen=True)
class _Values:
    """A program's values (ids 0, 1, ...): inputs, constants (folded ones too) and operation
    results, each operation with its level (one more than its arguments'; others 0)."""

    inputs: dict[int, int]  # value id -> input entry
    constants: dict[int, Pair]
    level: list[int]
    operations: list[tuple[int, Any, tuple[int, ...], Any]]  # (value, rule, args, jump)
    outputs: list[tuple[int, int]]  # (value, output entry)

    @classmethod
    def of(cls, program: Sequence[tuple[int, Any, int, int, int, Any]]) -> _Values:
        """Number the values of ``program``, folding the operations on constants only."""
        register: dict[int, int] = {}  # work register -> value id
        count = 0
        constants: dict[int, Pair] = {}
        inputs: dict[int, int] = {}
        level: list[int] = []
        operations: list[tuple[int, Any, tuple[int, ...], Any]] = []
        outputs: list[tuple[int, int]] = []
        with np.errstate(all="ignore"):
            for kind, fun, a, b, o, jump in program:
                if kind == _OUTPUT:
                    outputs.append((register[a], b))
                    continue
                value = count
                count += 1
                if kind == _INPUT:
                    inputs[value] = a
                    level.append(0)
                elif kind == _CONST:
                    constants[value] = fun
                    level.append(0)
                else:
                    args: tuple[int, ...] = ((register[a],) if kind == _UNARY
                                             else (register[a], register[b]))
                    if all(x in constants for x in args) and jump is None:
                        # Folded: the rule on the scalar enclosures, as the one-by-one
                        # evaluation would compute it every time.
                        pair = fun(*[e for x in args for e in constants[x]])
                        constants[value] = (np.float64(pair[0]), np.float64(pair[1]))
                        level.append(0)
                    else:
                        level.append(1 + max(level[x] for x in args))
                        operations.append((value, fun, args, jump))
                register[o] = value
        return cls(inputs, constants, level, operations, outputs)


def _step_order(values: _Values) -> list[tuple[int, int, Any, Any, Any]]:
    """Steps ``(level, 0 grouped / 1 alone, rule, [(value, args)], jump)`` in level order:
    grouped rules one step per (level, rule), the others alone."""
    steps: dict[tuple[int, Any], list[tuple[int, tuple[int, ...]]]] = {}
    singles: list[tuple[int, int, Any, tuple[int, ...], Any]] = []
    for value, fun, args, jump in values.operations:
        if jump is None and fun in _GROUPED:
            steps.setdefault((values.level[value], fun), []).append((value, args))
        else:
            singles.append((values.level[value], value, fun, args, jump))
    order: list[tuple[int, int, Any, Any, Any]] = (
        [(lv, 0, fun, members, None) for (lv, fun), members in steps.items()]
        + [(lv, 1, fun, [(value, args)], jump) for lv, value, fun, args, jump in singles])
    order.sort(key=lambda step: (step[0], step[1]))
    return order


def _dying_after(values: _Values,
                 order: list[tuple[int, int, Any, Any, Any]]) -> dict[int, list[int]]:
    """Step index -> the results last read by that step (outputs are read after the last)."""
    last_use: dict[int, int] = {}
    for index, (_, _, _, members, _) in enumerate(order):
        for _, args in members:
            for x in args:
                last_use[x] = index
    for value, _ in values.outputs:
        last_use[value] = len(order)
    dying: dict[int, list[int]] = {}
    for value, index in last_use.items():
        if value not in values.inputs and value not in values.constants:
            dying.setdefault(index, []).append(value)
    return dying


def _register_steps(order: list[tuple[int, int, Any, Any, Any]], constants: dict[int, Pair],
                    slot: dict[int, int], dying: dict[int, list[int]],
                    ) -> tuple[list[tuple[Any, Any, Any, Any, bool]], int]:
    """The steps of :attr:`_Schedule.steps` and the number of registers; gives every result a
    register in ``slot`` (which holds the inputs' and grouped constants' already)."""
    free: list[int] = []
    size = len(slot)  # inputs and grouped constants keep their registers
    steps: list[tuple[Any, Any, Any, Any, bool]] = []
    for index, (_, kind, fun, members, jump) in enumerate(order):
        outs = []
        for value, _ in members:
            if free:
                slot[value] = free.pop()
            else:
                slot[value] = size
                size += 1
            outs.append(slot[value])
        if kind == 0:
            arity = len(members[0][1])
            arg_slots = tuple(np.array([slot[args[i]] for _, args in members], dtype=np.intp)
                              for i in range(arity))
            steps.append((fun, arg_slots, np.array(outs, dtype=np.intp), None, True))
        else:
            (_, args), = members
            # Scalar constants stay scalars for the rules that treat them specially.
            refs = tuple(("c", constants[x]) if x in constants else ("r", slot[x])
                         for x in args)
            steps.append((fun, refs, outs[0], jump, False))
        for value in dying.get(index, ()):
            free.append(slot[value])
    return steps, size


def restrict_inputs(
    function: Any, free: Sequence[int], values: ArrayLike, *, name: str | None = None
) -> Any:
    """The function of its ``free`` input entries, the others fixed at ``values``.

    Casadi folds the operations on the fixed numbers into constants while building the new
    graph, so the result has fewer instructions and its interval evaluation is faster.  The
    folded constants are rounded (and products of them may be reassociated), so the new
    function agrees with the original to rounding (a relative ~1e-16 per folded constant),
    not bit for bit; interval results enclose the new function.

    Parameters
    ----------
    function
        ``casadi.Function`` with one input of ``n`` entries and one output.
    free
        Indices ``0 .. n - 1`` of the entries that stay variable, length ``d``, in the order of
        the new input.
    values
        Full input vector [input units], shape ``(n,)``; the entries at ``free`` are ignored.
    name
        Name of the new function; default ``<name>_restricted``.

    Returns
    -------
    casadi.Function
        ``SXFunction`` ``q (d,) -> f(x)`` with ``x[free] = q`` and ``x[other] = values[other]``;
        the output keeps its shape and sparsity.

    Raises
    ------
    ValueError
        If ``values`` has the wrong length or ``free`` holds an invalid or repeated index.
    """
    import casadi as ca

    if not function.is_a("SXFunction"):
        function = function.expand()
    n = int(function.numel_in(0))
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    if x.shape != (n,):
        raise ValueError(f"values must have {n} entries, got {x.shape}")
    free_list = [int(i) for i in free]
    if len(set(free_list)) != len(free_list) or any(not 0 <= i < n for i in free_list):
        raise ValueError(f"free must hold distinct indices in 0..{n - 1}, got {free_list}")
    q = ca.SX.sym("q", len(free_list))
    entries = [ca.SX(float(v)) for v in x]
    for k, i in enumerate(free_list):
        entries[i] = q[k]
    full = ca.reshape(ca.vertcat(*entries), function.size1_in(0), function.size2_in(0))
    out = function(full)
    return ca.Function(name or f"{function.name()}_restricted", [q], [out])
