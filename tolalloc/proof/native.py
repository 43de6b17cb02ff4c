"""The interval evaluation of :mod:`tolalloc.proof.intervals` in compiled C, for many boxes, and
the centred support bounds of :mod:`tolalloc.proof.bounds`.

The rules of the arithmetic that Jacobians of kinematic chains are made of (``+ - * /``,
``neg``, ``sq``, ``twice``, ``sqrt``, ``inv``, ``fabs``, ``sin``, ``cos``) are written here
once more in C, operation for operation as the numpy rules compute them (the same outward
rounding, the same order of floating-point operations, compiled without contraction or
reassociation), and a program's instructions are replayed over blocks of boxes in one call
instead of a dozen numpy calls per instruction.  Only ``sin`` and ``cos`` call a library
(C's instead of numpy's: both within a few ulps, which their 8-ulp widening covers), so
every other enclosure is bit for bit the numpy one.

A program with any other operation, and a call whose boxes share a fixed input (which the numpy
evaluation takes as a scalar), keep the numpy evaluation.  The library is compiled once per
process (:func:`tolalloc.compiled.start_library`; :func:`start_compiling` starts it early, in
the background, so that it overlaps the work before the first proof); without a C compiler, or
with ``TOLALLOC_JIT=0``, the numpy evaluation is used: the same enclosures, slower.
"""

from __future__ import annotations

import ctypes
import os
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..compiled import PendingLibrary, start_library

__all__ = ["NativeProgram", "centred_support", "native_program", "point_parts",
           "point_support", "start_compiling"]

# Step codes, as in the C source.
_IN, _OUT, _ASSIGN, _NEG, _SQ, _TWICE, _SQRT, _INV, _FABS, _SIN, _COS = range(11)
_ADD, _SUB, _MUL, _DIV, _SCALE, _DIVC = range(11, 17)

#: Boxes per block: the registers of one block stay in the caches.
BLOCK = 64

_SOURCE = r"""
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

static const double MAXF = 1.7976931348623157e308;
static const double EPS = 2.220446049250313e-16;
static const double TINY = 1e-300;
static const double PEAK_MARGIN = 1e-9;
static const double TWO_PI = 6.283185307179586;
static const double TWO_PI_DOWN = 6.2831853071795853;  /* nextafter(2 pi, -inf) */

/* numpy's minimum / maximum propagate NaN: so do these. */
static inline double np_min(double x, double y) {
    if (x != x || y != y) return x + y;
    return y < x ? y : x;
}
static inline double np_max(double x, double y) {
    if (x != x || y != y) return x + y;
    return y > x ? y : x;
}

/* fmin / fmax (a NaN argument gives the other), inline: the libm calls are slow. The sign
   of a zero result may differ from the library's; every caller rounds or widens the result,
   which gives the same number for either zero. */
static inline double f_min(double x, double y) { return (y < x || x != x) ? y : x; }
static inline double f_max(double x, double y) { return (y > x || x != x) ? y : x; }

/* _widen_dn / _widen_up */
static inline double dn(double x, double rel) {
    double m = x > MAXF ? MAXF : x;
    return m - (fabs(m) * rel + TINY);
}
static inline double up(double x, double rel) {
    double m = x < -MAXF ? -MAXF : x;
    return m + (fabs(m) * rel + TINY);
}
/* _round_rows on one (lower, upper) pair */
static inline void round_rows(double *lo, double *hi) {
    double l = *lo > MAXF ? MAXF : *lo;
    double h = *hi < -MAXF ? -MAXF : *hi;
    l = l - fabs(l) * EPS;
    h = h + fabs(h) * EPS;
    *lo = l - TINY;
    *hi = h + TINY;
}
static inline int contains_peak(double al, double ah, double offset) {
    double tl = (al - offset) / TWO_PI;
    double th = (ah - offset) / TWO_PI;
    tl = tl - PEAK_MARGIN * (1.0 + fabs(tl));
    th = th + PEAK_MARGIN * (1.0 + fabs(th));
    return floor(th) >= ceil(tl);
}
static inline void periodic(int is_sin, double al, double ah, double *lo, double *hi) {
    double max_at = is_sin ? 0.5 * 3.141592653589793 : 0.0;
    double min_at = is_sin ? -0.5 * 3.141592653589793 : 3.141592653589793;
    int wide = !(ah - al < TWO_PI_DOWN);
    int has_max = wide || contains_peak(al, ah, max_at);
    int has_min = wide || contains_peak(al, ah, min_at);
    double fl = is_sin ? sin(al) : cos(al);
    double fh = is_sin ? sin(ah) : cos(ah);
    *lo = has_min ? -1.0 : np_max(dn(f_min(fl, fh), 8.0 * EPS), -1.0);
    *hi = has_max ? 1.0 : np_min(up(f_max(fl, fh), 8.0 * EPS), 1.0);
}

#define LOOP for (int64_t i = 0; i < nb; ++i)

/* steps: (code, a, b, o) each; an operand < 0 is the immediate -1 - operand. */
int tolalloc_run(int64_t n_box, int64_t n_in, int64_t n_out, int64_t n_reg, int64_t block,
                 int64_t n_steps, const int32_t *steps, const double *imm_lo,
                 const double *imm_hi, const double *in_lo, const double *in_hi,
                 double *out_lo, double *out_hi) {
    double *rl = malloc(sizeof(double) * (size_t)(n_reg + 2) * (size_t)block);
    double *rh = malloc(sizeof(double) * (size_t)(n_reg + 2) * (size_t)block);
    if (!rl || !rh) { free(rl); free(rh); return 1; }
    /* two scratch registers for immediates broadcast to the block */
    double *xl = rl + n_reg * block, *xh = rh + n_reg * block;
    double *yl = xl + block, *yh = xh + block;
    for (int64_t b0 = 0; b0 < n_box; b0 += block) {
        int64_t nb = n_box - b0 < block ? n_box - b0 : block;
        for (int64_t s = 0; s < n_steps; ++s) {
            int32_t code = steps[4 * s], a = steps[4 * s + 1], b = steps[4 * s + 2];
            int32_t o = steps[4 * s + 3];
            /* no restrict: a result often overwrites its own argument's register */
            double *ol = rl, *oh = rh;
            if (code != 1) { ol = rl + (int64_t)o * block; oh = rh + (int64_t)o * block; }
            if (code == 0) {  /* input column a into register o */
                LOOP { ol[i] = in_lo[(b0 + i) * n_in + a]; oh[i] = in_hi[(b0 + i) * n_in + a]; }
                continue;
            }
            const double *al, *ah, *bl = xl, *bh = xh;
            if (a >= 0) { al = rl + (int64_t)a * block; ah = rh + (int64_t)a * block; }
            else {
                double l = imm_lo[-1 - a], h = imm_hi[-1 - a];
                LOOP { xl[i] = l; xh[i] = h; }
                al = xl; ah = xh;
            }
            if (code == 1) {  /* output: operand a into column o */
                LOOP { out_lo[(b0 + i) * n_out + o] = al[i]; out_hi[(b0 + i) * n_out + o] = ah[i]; }
                continue;
            }
            double c = 0.0;
            if (code >= 11) {
                if (b >= 0) { bl = rl + (int64_t)b * block; bh = rh + (int64_t)b * block; }
                else {
                    double l = imm_lo[-1 - b], h = imm_hi[-1 - b];
                    c = l;
                    LOOP { yl[i] = l; yh[i] = h; }
                    bl = yl; bh = yh;
                }
            }
            switch (code) {
            case 2: LOOP { double l = al[i], h = ah[i]; ol[i] = l; oh[i] = h; } break;
            case 3: LOOP { double l = al[i], h = ah[i]; ol[i] = -h; oh[i] = -l; } break;
            case 4: LOOP {                                                  /* sq */
                double l = al[i], h = ah[i], aal = fabs(l), aah = fabs(h);
                double ml = (l <= 0 && h >= 0) ? 0.0 : np_min(aal, aah), mh = np_max(aal, aah);
                ol[i] = np_max(dn(ml * ml, EPS), 0.0); oh[i] = up(mh * mh, EPS);
            } break;
            case 5: LOOP { double l = al[i], h = ah[i];                     /* twice */
                ol[i] = dn(2.0 * l, EPS); oh[i] = up(2.0 * h, EPS); } break;
            case 6: LOOP {                                                  /* sqrt */
                double l = al[i], h = ah[i];
                double L = np_max(dn(sqrt(np_max(l, 0.0)), EPS), 0.0);
                double H = up(sqrt(np_max(h, 0.0)), EPS);
                ol[i] = h < 0 ? -INFINITY : L; oh[i] = h < 0 ? INFINITY : H;
            } break;
            case 7: LOOP {                                                  /* inv */
                double l = al[i], h = ah[i];
                int zero = l <= 0 && h >= 0;
                ol[i] = zero ? -INFINITY : dn(1.0 / h, EPS);
                oh[i] = zero ? INFINITY : up(1.0 / l, EPS);
            } break;
            case 8: LOOP {                                                  /* fabs */
                double l = al[i], h = ah[i], aal = fabs(l), aah = fabs(h);
                ol[i] = (l <= 0 && h >= 0) ? 0.0 : np_min(aal, aah); oh[i] = np_max(aal, aah);
            } break;
            case 9: LOOP { double L, H; periodic(1, al[i], ah[i], &L, &H); ol[i] = L; oh[i] = H; }
                break;
            case 10: LOOP { double L, H; periodic(0, al[i], ah[i], &L, &H); ol[i] = L; oh[i] = H; }
                break;
            case 11: LOOP {                                                 /* add */
                double L = al[i] + bl[i], H = ah[i] + bh[i];
                round_rows(&L, &H); ol[i] = L; oh[i] = H;
            } break;
            case 12: LOOP {                                                 /* sub */
                double L = al[i] - bh[i], H = ah[i] - bl[i];
                round_rows(&L, &H); ol[i] = L; oh[i] = H;
            } break;
            case 13: LOOP {                                                 /* mul */
                double l = al[i], h = ah[i], pl = bl[i], ph = bh[i];
                double p1 = l * pl, p2 = l * ph, p3 = h * pl, p4 = h * ph;
                double L = f_min(f_min(p1, p2), f_min(p3, p4));
                double H = f_max(f_max(p1, p2), f_max(p3, p4));
                round_rows(&L, &H);
                ol[i] = L != L ? -INFINITY : L; oh[i] = H != H ? INFINITY : H;
            } break;
            case 14: LOOP {                                                 /* div */
                double l = al[i], h = ah[i], pl = bl[i], ph = bh[i];
                double q1 = l / pl, q2 = l / ph, q3 = h / pl, q4 = h / ph;
                double lo = f_min(f_min(q1, q2), f_min(q3, q4));
                double hi = f_max(f_max(q1, q2), f_max(q3, q4));
                int zero = pl <= 0 && ph >= 0;
                double L = zero ? -INFINITY : dn(lo, EPS), H = zero ? INFINITY : up(hi, EPS);
                ol[i] = L != L ? -INFINITY : L; oh[i] = H != H ? INFINITY : H;
            } break;
            case 15:                                                        /* scale */
                if (c == 0.0) { LOOP { ol[i] = 0.0; oh[i] = 0.0; } }
                else if (c < 0) LOOP {
                    double L = ah[i] * c, H = al[i] * c;
                    round_rows(&L, &H); ol[i] = L; oh[i] = H;
                } else LOOP {
                    double L = al[i] * c, H = ah[i] * c;
                    round_rows(&L, &H); ol[i] = L; oh[i] = H;
                }
                break;
            default:                                                        /* divc */
                if (c < 0) LOOP {
                    double l = al[i], h = ah[i];
                    ol[i] = dn(h / c, EPS); oh[i] = up(l / c, EPS);
                } else LOOP {
                    double l = al[i], h = ah[i];
                    ol[i] = dn(l / c, EPS); oh[i] = up(h / c, EPS);
                }
                break;
            }
        }
    }
    free(rl); free(rh);
    return 0;
}

/* The centred-form bound of the support value H(w) of each box's vector error set at each
   direction (tolalloc.proof.bounds._CentredSupport, whose numpy form is the reference): the
   same terms, summed in another order, which the same rounding allowances cover. */
int tolalloc_support(int64_t n_box, int64_t k, int64_t n, int64_t d, int64_t shared,
                     const double *w, const int64_t *boxes, const double *a, const double *e,
                     const double *thr_base, const double *e_t, const double *cnst,
                     const double *reach_t, const double *gm, const double *r,
                     const double *v_err, const double *tu, double *out) {
    double moved[3 * 16];
    if (d > 16) return 1;
    double inflate = 1.0 + (double)(2 * n + d + 8 + 4) * EPS;
    for (int64_t bi = 0; bi < n_box; ++bi) {
        int64_t box = boxes[bi];
        const double *ab = a + box * 3 * n, *eb = e + box * 3 * n;
        const double *tb = thr_base + box * n, *rt = reach_t + box * n;
        const double *gb = gm + box * n * 3 * d, *rb = r + box * d, *et = e_t + box * 3;
        for (int64_t kk = 0; kk < k; ++kk) {
            const double *wk = w + ((shared ? 0 : bi * k) + kk) * 3;
            double wx = wk[0], wy = wk[1], wz = wk[2];
            double ax = fabs(wx), ay = fabs(wy), az = fabs(wz);
            double base = 0.0, ambiguous = 0.0;
            for (int64_t m = 0; m < 3 * d; ++m) moved[m] = 0.0;
            for (int64_t j = 0; j < n; ++j) {
                double alpha = wx * ab[j] + wy * ab[n + j] + wz * ab[2 * n + j];
                double threshold = (ax * eb[j] + ay * eb[n + j] + az * eb[2 * n + j])
                                   * (1.0 + 8 * EPS) + tb[j];
                double magnitude = fabs(alpha);
                base += magnitude * tu[j];
                if (magnitude > threshold) {
                    double weight = alpha > 0 ? tu[j] : -tu[j];
                    const double *g = gb + j * 3 * d;
                    for (int64_t m = 0; m < 3 * d; ++m) moved[m] += weight * g[m];
                } else {
                    ambiguous += rt[j];
                }
            }
            double corner = 0.0;
            for (int64_t i = 0; i < d; ++i) {
                double along = wx * moved[i] + wy * moved[d + i] + wz * moved[2 * d + i];
                corner += fabs(along) * rb[i];
            }
            double rest = ax * et[0] + ay * et[1] + az * et[2] + cnst[box];
            out[bi * k + kk] = (base + rest + ambiguous + corner) * inflate + v_err[box];
        }
    }
    return 0;
}

/* Support values of point zonotopes (tolalloc.proof.bounds._supports, whose numpy form is the
   reference): out[b, kk] = (sum_j |w . g_bj|) (1 + 4 eps) + err[b] with w the direction
   table's row index[b, kk] (or kk when index is NULL), g (N, 3, n) the weighted generators;
   the same terms in another order, which the same rounding allowance covers. */
int tolalloc_point_support(int64_t n_box, int64_t k, int64_t n, const double *g,
                           const double *table, const int64_t *index, const double *err,
                           double *out) {
    double inflate = 1.0 + 4 * EPS;
    for (int64_t b = 0; b < n_box; ++b) {
        const double *gx = g + b * 3 * n, *gy = gx + n, *gz = gy + n;
        for (int64_t kk = 0; kk < k; ++kk) {
            const double *w = table + 3 * (index ? index[b * k + kk] : kk);
            double wx = w[0], wy = w[1], wz = w[2], total = 0.0;
            for (int64_t j = 0; j < n; ++j) total += fabs(wx * gx[j] + wy * gy[j] + wz * gz[j]);
            out[b * k + kk] = total * inflate + err[b];
        }
    }
    return 0;
}

/* The midpoint zonotopes of small Jacobian enclosures (tolalloc.proof.bounds._point_parts,
   whose numpy form is the reference): from midpoints and radii (N, m) in casadi vec order
   (entry j * n_rows + r), rows rows3 and columns cols with tolerances t (n), the weighted
   midpoints g (N, 3, n), the radius term sum_j t_j |rad_j| and the rounding allowance
   4 (n + 4) eps sum_j t_j |mid_j|_1, each rounded as there; flags: bit 0 an entry is not
   finite (the outputs are then zero), bit 1 an entry is not zero. */
int tolalloc_point_prepare(int64_t n_box, int64_t m, int64_t n_rows, int64_t n,
                           const int64_t *rows3, const int64_t *cols, const double *t,
                           const double *mid, const double *rad, double *g, double *rad_term,
                           double *err, int8_t *flags) {
    double grow = 1.0 + (double)(n + 8) * EPS, rounding = 4.0 * (double)(n + 4) * EPS;
    for (int64_t b = 0; b < n_box; ++b) {
        const double *mb = mid + b * m, *rb = rad + b * m;
        double *gb = g + b * 3 * n;
        int8_t flag = 0;
        for (int64_t j = 0; j < n && !(flag & 1); ++j)
            for (int64_t c = 0; c < 3; ++c) {
                double x = mb[cols[j] * n_rows + rows3[c]], r = rb[cols[j] * n_rows + rows3[c]];
                if (!isfinite(x) || !isfinite(r)) flag |= 1;
                if (x != 0 || r != 0) flag |= 2;
            }
        double radius = 0.0, size = 0.0;
        for (int64_t j = 0; j < n; ++j) {
            double squares = 0.0, l1 = 0.0;
            for (int64_t c = 0; c < 3; ++c) {
                double x = mb[cols[j] * n_rows + rows3[c]], r = rb[cols[j] * n_rows + rows3[c]];
                if (flag & 1) { x = 0.0; r = 0.0; }
                squares += r * r;
                l1 += fabs(x);
                gb[c * n + j] = x * t[j];
            }
            radius += sqrt(squares) * t[j];
            size += l1 * t[j];
        }
        rad_term[b] = radius * grow;
        err[b] = rounding * size;
        flags[b] = flag;
    }
    return 0;
}

/* tolalloc.proof.rounding._mid_rad in one pass (its numpy form is the reference): the
   midpoint 0.5 lo + 0.5 hi and the radius max(hi - mid, mid - lo) (1 + 2 eps), NaN where
   either difference is NaN as numpy's maximum gives. */
int tolalloc_mid_rad(int64_t count, const double *lo, const double *hi, double *mid,
                     double *rad) {
    const double grow = 1.0 + 2.0 * EPS;
    for (int64_t i = 0; i < count; ++i) {
        double m = 0.5 * lo[i] + 0.5 * hi[i];
        double a = hi[i] - m, b = m - lo[i];
        mid[i] = m;
        rad[i] = (isnan(a) || a > b ? a : b) * grow;
    }
    return 0;
}
"""

#: The kernels of the C source: leading int64 sizes, then pointers.
_KERNELS = {"tolalloc_run": (6, 7), "tolalloc_support": (5, 13),
            "tolalloc_point_support": (3, 5), "tolalloc_point_prepare": (4, 9),
            "tolalloc_mid_rad": (1, 4)}
_LIBRARY: list[Any] = []  # [the loaded library, or None when it cannot be compiled]
_PENDING: dict[int, PendingLibrary | None] = {}  # process id -> its compilation, once started
_LOADING = threading.Lock()  # the proofs' worker threads may ask for it at once


def start_compiling(background: bool = True) -> None:
    """Start compiling the kernel in the background, so that it is ready when the first proof
    needs it (nothing when it is compiled, being compiled, or compiling is off).

    Only the main process compiles ahead: a worker process may be stopped without running its
    exit handlers (its directory is then left to the next compilation to remove), so a worker
    compiles when its first proof needs the kernel, which keeps that window short
    (``background=False``: now, in any process)."""
    import multiprocessing

    if _LIBRARY or os.getpid() in _PENDING:
        return
    if background and multiprocessing.parent_process() is not None:
        return
    _PENDING[os.getpid()] = start_library(_SOURCE, "tolalloc_intervals")


def _library() -> Any:
    """The compiled kernel (once per process), or None."""
    if not _LIBRARY:  # a loaded library stays valid in forked children too
        with _LOADING:
            if not _LIBRARY:
                _LIBRARY.append(_load())
    return _LIBRARY[0]


def _load() -> Any:
    start_compiling(background=False)
    pending = _PENDING[os.getpid()]
    library = None if pending is None else pending.result()
    if library is not None:
        for name, (sizes, pointers) in _KERNELS.items():
            kernel = getattr(library, name)
            kernel.restype = ctypes.c_int
            kernel.argtypes = [ctypes.c_int64] * sizes + [ctypes.c_void_p] * pointers
    return library


class NativeProgram:
    """A program of :class:`~tolalloc.proof.intervals.IntervalFunction` as compiled steps.

    Built by :func:`native_program`; call it with boxes ``(N, n)`` whose input columns all
    vary (none fixed across the boxes).
    """

    def __init__(self, steps: NDArray[np.int32], immediates: Sequence[tuple[float, float]],
                 n_in: int, n_out: int, n_registers: int) -> None:
        self.steps = np.ascontiguousarray(steps, dtype=np.int32)
        self.imm_lo = np.array([p[0] for p in immediates] or [0.0], dtype=np.float64)
        self.imm_hi = np.array([p[1] for p in immediates] or [0.0], dtype=np.float64)
        self.n_in, self.n_out, self.n_registers = n_in, n_out, n_registers

    def __call__(self, lo_in: NDArray, hi_in: NDArray, out_lo: NDArray,
                 out_hi: NDArray) -> None:
        """Evaluate the boxes ``(N, n)`` into ``out_lo``, ``out_hi`` ``(N, m)`` (C order)."""
        lo_in = np.ascontiguousarray(lo_in, dtype=np.float64)
        hi_in = np.ascontiguousarray(hi_in, dtype=np.float64)
        assert out_lo.flags.c_contiguous and out_hi.flags.c_contiguous
        status = _library().tolalloc_run(
            lo_in.shape[0], self.n_in, self.n_out, self.n_registers, BLOCK,
            self.steps.shape[0], self.steps.ctypes.data, self.imm_lo.ctypes.data,
            self.imm_hi.ctypes.data, lo_in.ctypes.data, hi_in.ctypes.data,
            out_lo.ctypes.data, out_hi.ctypes.data)
        if status:
            raise MemoryError("no memory for the interval registers")


def native_program(program: Sequence[tuple[int, Any, int, int, int, Any]],
                   rules: dict[Any, int], kinds: tuple[int, int, int, int, int],
                   n_in: int, n_out: int, n_registers: int) -> NativeProgram | None:
    """The compiled form of an interval program, or None (an operation without a C rule, or
    no compiler).

    Parameters
    ----------
    program
        ``(kind, rule, a, b, o, jump)`` steps of an ``IntervalFunction``.
    rules
        The numpy rule of each C step code (``{_add: ..., ...}`` from the caller's table).
    kinds
        The caller's step kinds ``(input, const, output, unary, binary)``.
    n_in, n_out, n_registers
        Input and output entries, work registers.
    """
    if any(jump is not None for *_, jump in program):
        return None
    if not all(rule in rules for kind, rule, *_ in program if kind in kinds[3:]):
        return None
    if _library() is None:
        return None
    steps, immediates = _steps(program, rules, kinds)
    return NativeProgram(steps, immediates, n_in, n_out, n_registers)


def _steps(program: Sequence[tuple[int, Any, int, int, int, Any]], rules: dict[Any, int],
           kinds: tuple[int, int, int, int, int]
           ) -> tuple[NDArray[np.int32], list[tuple[float, float]]]:
    """The C steps, with the instructions on scalars alone evaluated here by the numpy rules
    (as the one-by-one evaluation does) and their results passed as immediates."""
    k_input, k_const, k_output, k_unary, _ = kinds
    scalar: dict[int, tuple[Any, Any]] = {}  # register -> its scalar pair, while it holds one
    immediates: list[tuple[float, float]] = []
    steps: list[tuple[int, int, int, int]] = []

    def operand(register: int) -> int:
        if register in scalar:
            immediates.append((float(scalar[register][0]), float(scalar[register][1])))
            return -len(immediates)
        return register

    def is_point(register: int) -> bool:
        return register in scalar and bool(scalar[register][0] == scalar[register][1])

    with np.errstate(all="ignore"):
        for kind, rule, a, b, o, _ in program:
            if kind == k_output:
                steps.append((_OUT, operand(a), 0, b))
                continue
            if kind == k_input:
                scalar.pop(o, None)
                steps.append((_IN, a, 0, o))
                continue
            if kind == k_const:
                scalar[o] = rule
                continue
            args = (a,) if kind == k_unary else (a, b)
            if all(x in scalar for x in args):
                pair = rule(*[e for x in args for e in scalar[x]])
                scalar[o] = (np.float64(pair[0]), np.float64(pair[1]))
                continue
            code = rules[rule]
            if code == _MUL and is_point(b):
                step = (_SCALE, operand(a), operand(b), o)
            elif code == _MUL and is_point(a):
                step = (_SCALE, operand(b), operand(a), o)
            elif code == _DIV and is_point(b) and float(scalar[b][0]) != 0.0:
                step = (_DIVC, operand(a), operand(b), o)
            elif kind == k_unary:
                step = (code, operand(a), 0, o)
            else:
                step = (code, operand(a), operand(b), o)
            steps.append(step)
            scalar.pop(o, None)
    return np.array(steps, dtype=np.int32).reshape(-1, 4), immediates


def centred_support(directions: NDArray, boxes: NDArray, parts: Sequence[NDArray],
                    tu: NDArray) -> NDArray | None:
    """The centred-form support bounds ``(B, K)`` of :class:`tolalloc.proof.bounds.
    _CentredSupport` by the compiled kernel, or None without it (or beyond 16 motion
    variables).

    Parameters
    ----------
    directions
        ``(1 | B, K, 3)`` unit directions, shared or per box.
    boxes
        ``(B,)`` indices of the boxes in ``parts``.
    parts
        The direction-independent parts, per box: ``a`` and ``e`` ``(N, 3, n)``,
        ``threshold_base`` ``(N, n)``, ``e_t`` ``(N, 3)``, ``const`` ``(N,)``, ``reach_t``
        ``(N, n)``, ``gm_flat`` ``(N, n, 3 d)``, ``r`` ``(N, d)``, ``v_err`` ``(N,)``, all C
        contiguous.
    tu
        ``(n,)`` tolerances. [parameter units]
    """
    library = _library()
    a, e, threshold_base, e_t, const, reach_t, gm_flat, r, v_err = parts
    n, d = a.shape[2], r.shape[1]
    if library is None or d > 16:
        return None
    w = np.ascontiguousarray(directions, dtype=np.float64)
    index = np.ascontiguousarray(boxes, dtype=np.int64)
    k = w.shape[1]
    out = np.empty((index.size, k))
    arrays = (w, index, a, e, threshold_base, e_t, const, reach_t, gm_flat, r, v_err,
              np.ascontiguousarray(tu, dtype=np.float64), out)
    status = library.tolalloc_support(index.size, k, n, d, int(w.shape[0] == 1),
                                      *(x.ctypes.data for x in arrays))
    return None if status else out


def point_support(weighted: NDArray, table: NDArray, index: NDArray | None,
                  err: NDArray) -> NDArray | None:
    """Support values ``(N, K)`` of point zonotopes by the compiled kernel (see
    :func:`tolalloc.proof.bounds._supports`), or None without it.

    Parameters
    ----------
    weighted
        ``(N, 3, n)`` generators (columns times tolerances), C contiguous.
    table
        ``(T, 3)`` unit directions.
    index
        ``(N, K)`` rows of ``table`` per zonotope, or None for all ``T`` rows for each.
    err
        ``(N,)`` rounding allowance added to each value.
    """
    library = _library()
    if library is None:
        return None
    g = np.ascontiguousarray(weighted, dtype=np.float64)
    w = np.ascontiguousarray(table, dtype=np.float64)
    e = np.ascontiguousarray(err, dtype=np.float64)
    k = w.shape[0] if index is None else index.shape[1]
    rows = None if index is None else np.ascontiguousarray(index, dtype=np.int64)
    out = np.empty((g.shape[0], k))
    library.tolalloc_point_support(g.shape[0], k, g.shape[2], g.ctypes.data, w.ctypes.data,
                                   None if rows is None else rows.ctypes.data, e.ctypes.data,
                                   out.ctypes.data)
    return out


def point_parts(midpoint: NDArray, radius: NDArray, n_rows: int, rows3: NDArray,
                columns: NDArray, t: NDArray) -> tuple[NDArray, ...] | None:
    """The midpoint zonotopes of :func:`tolalloc.proof.bounds._point_parts` by the compiled
    kernel, or None without it: ``weighted (N, 3, n)``, ``rad_term (N,)``, ``err (N,)``,
    ``finite (N,)`` and ``nonzero (N,)``.

    Parameters
    ----------
    midpoint, radius
        ``(N, m)`` midpoint-radius enclosures of ``vec(J)`` (``m = n_cols * n_rows``).
    rows3, columns
        The vector's three rows and the columns with a positive tolerance.
    t
        ``(n,)`` those columns' tolerances.
    """
    library = _library()
    if library is None:
        return None
    mid = np.ascontiguousarray(midpoint, dtype=np.float64)
    rad = np.ascontiguousarray(radius, dtype=np.float64)
    rows = np.ascontiguousarray(rows3, dtype=np.int64)
    cols = np.ascontiguousarray(columns, dtype=np.int64)
    tt = np.ascontiguousarray(t, dtype=np.float64)
    n_box, n = mid.shape[0], cols.size
    g = np.empty((n_box, 3, n))
    rad_term, err = np.empty(n_box), np.empty(n_box)
    flags = np.empty(n_box, dtype=np.int8)
    library.tolalloc_point_prepare(n_box, mid.shape[1], n_rows, n, rows.ctypes.data,
                                   cols.ctypes.data, tt.ctypes.data, mid.ctypes.data,
                                   rad.ctypes.data, g.ctypes.data, rad_term.ctypes.data,
                                   err.ctypes.data, flags.ctypes.data)
    return g, rad_term, err, (flags & 1) == 0, (flags & 2) != 0


def mid_rad(lo: NDArray, hi: NDArray) -> tuple[NDArray, NDArray] | None:
    """:func:`tolalloc.proof.rounding._mid_rad` of ``lo``, ``hi`` (same shape) by the compiled
    kernel, bit for bit, or None without it."""
    library = _library()
    if library is None:
        return None
    lower = np.ascontiguousarray(lo, dtype=np.float64)
    upper = np.ascontiguousarray(hi, dtype=np.float64)
    mid, rad = np.empty_like(lower), np.empty_like(lower)
    library.tolalloc_mid_rad(lower.size, lower.ctypes.data, upper.ctypes.data, mid.ctypes.data,
                             rad.ctypes.data)
    return mid, rad
