"""Tests of :mod:`tolalloc.certify` (proven worst cases over a motion box).

Independent references:

* the worst cases themselves by brute force: ``sum_j |J_rj| t_j`` directly, and the largest
  zonotope length by enumerating all ``2^n`` sign vectors (``n <= 8``), with ``J`` from casadi's
  point evaluation;
* the true maximum over a motion box by dense random sampling followed by a derivative-free
  local polish (:func:`scipy.optimize.minimize`, Powell, inside the bounds);
* exact rational sums (:class:`fractions.Fraction`) for the rounding of the scalar bound;
* random unit vectors for the covering angle of the direction grid.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.optimize import minimize

from tolalloc.proof import (
    CentredEnclosure,
    CertifiedMaximum,
    JacobianEnclosure,
    certified_maxima,
    certified_maximum,
    circle_grid,
    direction_grid,
    scalar_worst_case_bounds,
    scalar_worst_case_bounds_centred,
    vector_worst_case_bounds,
    vector_worst_case_bounds_centred,
    with_parts,
)
from tolalloc.proof import bounds as proof_bounds
from tolalloc.proof.intervals import IntervalFunction

# --- mechanisms ----------------------------------------------------------------------------------


def planar_arm() -> tuple[ca.Function, np.ndarray]:
    """Planar 2R arm, tip position sensitivities to (l1, l2, theta1, theta2, base x)."""
    q = ca.SX.sym("q", 2)
    l1, l2 = 0.7, 0.4
    px = l1 * ca.cos(q[0]) + l2 * ca.cos(q[0] + q[1])
    py = l1 * ca.sin(q[0]) + l2 * ca.sin(q[0] + q[1])
    columns: list[ca.SX] = [
        ca.vertcat(ca.cos(q[0]), ca.sin(q[0]), 0),
        ca.vertcat(ca.cos(q[0] + q[1]), ca.sin(q[0] + q[1]), 0),
        ca.vertcat(-py, px, 0),
        ca.vertcat(-l2 * ca.sin(q[0] + q[1]), l2 * ca.cos(q[0] + q[1]), 0),
        ca.SX(ca.vertcat(1, 0, 0)),
    ]
    t = np.array([0.02, 0.01, 0.004, 0.006, 0.003])
    return ca.Function("planar_jacobian", [q], [ca.vec(ca.horzcat(*columns))]), t


def rotation_chain() -> tuple[ca.Function, np.ndarray]:
    """Spatial z-y-x rotation chain; tip sensitivities to 8 parameters, built by casadi AD."""

    def rot(axis: int, a: ca.SX) -> ca.SX:
        c, s = ca.cos(a), ca.sin(a)
        i, j = [k for k in range(3) if k != axis]
        m = ca.SX.eye(3)
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        return m if axis != 1 else m.T

    q = ca.SX.sym("q", 3)
    p = ca.SX.sym("p", 8)  # base x, base y, three angle offsets, three lengths
    tip = ca.vertcat(p[0], p[1], 0) + rot(2, q[0] + p[2]) @ (
        ca.vertcat(0, 0, p[5])
        + rot(1, q[1] + p[3])
        @ (ca.vertcat(p[6], 0, 0) + rot(0, q[2] + p[4]) @ ca.vertcat(0, p[7], 0.1))
    )
    nominal = ca.DM([0, 0, 0, 0, 0, 0.3, 0.5, 0.2])
    jac = ca.substitute(ca.vec(ca.jacobian(tip, p)), p, nominal)
    t = np.array([0.002, 0.003, 1e-3, 2e-3, 1.5e-3, 0.01, 0.02, 0.005])
    return ca.Function("chain_jacobian", [q], [jac]), t


def jacobian_at(fun: ca.Function, n_tol: int, points: np.ndarray) -> np.ndarray:
    """casadi's ``J`` at ``points (P, d)``: shape ``(P, rows, n_tol)``."""
    values = np.array(fun.map(points.shape[0])(points.T)).T
    return values.reshape(points.shape[0], n_tol, -1).transpose(0, 2, 1)


def gradient_at(fun: ca.Function, n_tol: int, points: np.ndarray) -> np.ndarray:
    """casadi's ``dJ/dq`` at ``points (P, d)``: shape ``(P, rows, n_tol, d)``."""
    q = ca.SX.sym("q", fun.numel_in(0))
    derivative = ca.Function("dJ", [q], [ca.densify(ca.jacobian(fun(q), q))])
    d = points.shape[1]
    values = np.array(derivative.map(points.shape[0])(points.T))  # (m, P d)
    values = values.reshape(-1, points.shape[0], d).transpose(1, 0, 2)  # (P, m, d)
    return values.reshape(points.shape[0], n_tol, -1, d).transpose(0, 2, 1, 3)


def signs(n: int) -> np.ndarray:
    return np.array(list(itertools.product([-1.0, 1.0], repeat=n)))


def zonotope_brute_force(generators: np.ndarray) -> np.ndarray:
    """Largest ``|sum_j s_j g_j|`` over all sign vectors, generators ``(P, 3, n)``."""
    out = np.empty(generators.shape[0])
    s = signs(generators.shape[2])
    for start in range(0, generators.shape[0], 2000):
        g = generators[start : start + 2000]
        v = np.einsum("pcj,sj->psc", g, s)
        out[start : start + 2000] = np.sqrt((v**2).sum(-1)).max(axis=1)
    return out


def scalar_objective(fun: ca.Function, t: np.ndarray, row: int) -> Callable:
    return lambda x: np.abs(jacobian_at(fun, t.size, x)[:, row, :]) @ t


def vector_objective(fun: ca.Function, t: np.ndarray) -> Callable:
    return lambda x: zonotope_brute_force(jacobian_at(fun, t.size, x)[:, :3, :] * t)


def reference_maximum(
    objective: Callable, lo: np.ndarray, hi: np.ndarray, samples: int = 20_000
) -> tuple[float, np.ndarray]:
    """Dense sampling, then Powell from the best samples, kept inside the box."""
    rng = np.random.default_rng(7)
    x = rng.uniform(lo, hi, (samples, lo.size))
    values = objective(x)
    best_value, best_point = -np.inf, x[0]
    for start in x[np.argsort(values)[-5:]]:
        res = minimize(
            lambda z: -objective(np.clip(z, lo, hi)[None, :])[0],
            start,
            method="Powell",
            bounds=list(zip(lo, hi, strict=True)),
            options={"xtol": 1e-10, "ftol": 1e-15},
        )
        z = np.clip(res.x, lo, hi)
        value = objective(z[None, :])[0]
        if value > best_value:
            best_value, best_point = value, z
    return float(max(best_value, values.max())), best_point


def assert_interior_between_grid_points(point: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Premise of the B&B tests: the maximiser is inside, away from a 5-point grid."""
    rel = (point - lo) / (hi - lo)
    assert np.all((rel > 0.05) & (rel < 0.95)), rel
    assert np.all(np.abs(rel * 4 - np.round(rel * 4)) > 0.04), rel


def assert_certified(result: CertifiedMaximum, true_max: float) -> None:
    assert result.converged
    assert result.bound >= true_max - 1e-12
    assert result.bound <= true_max * 1.01 + 1e-15
    assert result.best_value <= true_max + 1e-12


# --- direction grid ----------------------------------------------------------------------------


@pytest.mark.parametrize("subdivisions", [2, 8])
def test_direction_grid_covering_angle_holds_for_random_unit_vectors(subdivisions: int) -> None:
    directions, cos_theta = direction_grid(subdivisions)
    assert directions.shape == (5 * subdivisions**2 + 1, 3)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0, rtol=1e-15)
    rng = np.random.default_rng(3)
    u = rng.normal(size=(100_000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    nearest = np.max(np.abs(u @ directions.T), axis=1)  # cos of the angle to the nearest +-w
    assert np.all(nearest >= cos_theta)
    # and the claim is not vacuous: sampling gets close to the proven angle
    sampled = np.degrees(np.arccos(nearest.min()))
    assert sampled >= 0.9 * np.degrees(np.arccos(cos_theta))
    if subdivisions == 8:
        assert 1.0 / cos_theta < 1.005


def test_circle_grid_covering_angle_holds_for_random_planar_unit_vectors() -> None:
    cos_phi, sin_phi, cos_theta = circle_grid()
    psi = np.random.default_rng(4).uniform(0, 2 * np.pi, 200_000)
    nearest = np.max(np.abs(np.cos(psi)[:, None] * cos_phi + np.sin(psi)[:, None] * sin_phi),
                     axis=1)
    assert np.all(nearest >= cos_theta)
    assert np.degrees(np.arccos(nearest.min())) >= 0.99 * np.degrees(np.arccos(cos_theta))


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 9), seed=st.integers(0, 2**32 - 1))
def test_flat_zonotope_bound_uses_its_plane_and_is_tight(n, seed) -> None:
    """Generators in a random plane (a line's direction change lies in the plane normal to
    the line): the bound is at least the brute-force maximum and within the half-circle
    grid's factor of it, and a small tilt out of the plane is still covered."""
    rng = np.random.default_rng(seed)
    frame, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    j = np.einsum("ck,bkj->bcj", frame[:, :2], rng.normal(size=(40, 2, n)))
    t = rng.uniform(0.1, 1.0, n)
    exact = zonotope_brute_force(j * t)
    bound = vector_worst_case_bounds(j, j, t, [0, 1, 2])
    _, _, cos_circle = circle_grid()
    assert np.all(bound >= exact)
    assert np.all(bound <= exact / cos_circle * (1 + 1e-9))
    tilted = j + 1e-3 * rng.normal(size=j.shape)
    assert np.all(vector_worst_case_bounds(tilted, tilted, t, [0, 1, 2])
                  >= zonotope_brute_force(tilted * t))


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 8), seed=st.integers(0, 2**32 - 1), flat=st.booleans())
def test_levels_skip_or_refine_grids_and_the_bound_stays_proven(n, seed, flat) -> None:
    """With a level (the branch and bound's retire level) the bound may skip grids where it
    is already below the level, but must still cover the exact maximum; with a level just
    above the exact maximum the fine grids bring it down to the level (their covering factor
    is 1.0005, the coarse grids' 1.0046)."""
    rng = np.random.default_rng(seed)
    j = rng.normal(size=(30, 3, n))
    if flat:
        j[:, 2, :] = 0.0
    t = rng.uniform(0.1, 1.0, n)
    exact = zonotope_brute_force(j * t)
    for level in (np.zeros(30), exact * rng.uniform(0.5, 1.5, 30), np.full(30, np.inf)):
        bound = vector_worst_case_bounds(j, j, t, [0, 1, 2], enough=level)
        assert np.all(bound >= exact)
    _, cos_fine = direction_grid(proof_bounds.FINE_SUBDIVISIONS)
    level = exact * 1.0006  # above the fine grid's factor 1 / cos_fine = 1.0005
    assert 1 / cos_fine < 1.0006
    close = vector_worst_case_bounds(j, j, t, [0, 1, 2], enough=level)
    assert np.all(close <= level * (1 + 1e-9))
    width = rng.uniform(0.0, 0.2, size=j.shape)
    lo, hi = j - width, j + width
    box_bound = vector_worst_case_bounds(lo, hi, t, [0, 1, 2], enough=exact)
    for _ in range(10):
        inside = lo + rng.uniform(size=j.shape) * (hi - lo)
        assert np.all(box_bound >= zonotope_brute_force(inside * t))


# --- worst-case bounds over boxes ----------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    j=hnp.arrays(np.float64, (3, 3, 5), elements=st.floats(-2, 2)),
    w=hnp.arrays(np.float64, (3, 3, 5), elements=st.floats(0, 0.5)),
    t=hnp.arrays(np.float64, (5,), elements=st.one_of(st.just(0.0), st.floats(1e-4, 1.0))),
    f=hnp.arrays(np.float64, (3, 3, 5), elements=st.floats(0, 1)),
)
def test_scalar_bound_is_the_rounded_up_magnitude_sum(j, w, t, f) -> None:
    lo, hi = j - w, j + w
    bound = scalar_worst_case_bounds(lo, hi, t, [0, 2])
    for b in range(3):
        for k, r in enumerate([0, 2]):
            exact = sum(
                (max(abs(Fraction(lo[b, r, c])), abs(Fraction(hi[b, r, c]))) * Fraction(t[c]))
                for c in range(5)
            )
            assert Fraction(bound[b, k]) >= exact
            assert bound[b, k] <= float(exact) * (1 + 1e-14) + 1e-290
    # any J inside the box is below the bound
    inside = lo + f * (hi - lo)
    assert np.all((np.abs(inside[:, [0, 2], :]) @ t) <= bound)
    # the casadi vec (column-major) layout gives the same bounds
    vec_lo = lo.transpose(0, 2, 1).reshape(3, -1)
    vec_hi = hi.transpose(0, 2, 1).reshape(3, -1)
    np.testing.assert_array_equal(scalar_worst_case_bounds(vec_lo, vec_hi, t, [0, 2]), bound)


def test_exactly_zero_rows_have_exactly_zero_bounds() -> None:
    lo = np.zeros((2, 3, 4))
    assert np.all(scalar_worst_case_bounds(lo, lo, np.ones(4), [0, 1]) == 0.0)
    assert np.all(vector_worst_case_bounds(lo, lo, np.ones(4), [0, 1, 2]) == 0.0)


def point_box_factor() -> float:
    """Largest ratio of the vector bound to the exact maximum on a point box: the sphere
    grid's 1 / cos(theta), or for a flat set the planar bound's sqrt(1 + ratio^2) / cos of
    the half-circle grid (see certify._longest_vector_bounds)."""
    _, cos_sphere = direction_grid()
    _, _, cos_circle = circle_grid()
    return max(1 / cos_sphere, np.sqrt(1 + proof_bounds.PLANAR_RATIO**2) / cos_circle)


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(1, 8),
    planar=st.booleans(),
    repeat=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_vector_bound_is_at_least_the_exact_zonotope_maximum(n, planar, repeat, seed) -> None:
    """Degenerate boxes: between the exact maximum and 1/cos(theta) above it; boxes of random
    width: above the exact maximum at every sampled J inside."""
    rng = np.random.default_rng(seed)
    j = rng.normal(size=(50, 3, n))
    if planar:
        j[:, 2, :] = 0.0  # coplanar generators, as in planar mechanisms
    if repeat and n > 1:
        j[:, :, -1] = 2.0 * j[:, :, 0]  # parallel generators
    t = rng.uniform(0.0, 1.0, n)
    t[rng.uniform(size=n) < 0.2] = 0.0
    exact = zonotope_brute_force(j * t)
    point_bound = vector_worst_case_bounds(j, j, t, [0, 1, 2])
    assert np.all(point_bound >= exact)
    assert np.all(point_bound <= exact * point_box_factor() * (1 + 1e-12) + 1e-290)
    width = rng.uniform(0.0, 0.3, size=j.shape)
    lo, hi = j - width, j + width
    box_bound = vector_worst_case_bounds(lo, hi, t, [0, 1, 2])
    for _ in range(20):
        inside = lo + rng.uniform(size=j.shape) * (hi - lo)
        assert np.all(box_bound >= zonotope_brute_force(inside * t))


@pytest.mark.parametrize("second_order", [False, True])
@pytest.mark.parametrize("mechanism", [planar_arm, rotation_chain])
def test_centred_bounds_are_sound_and_tighter_on_small_boxes(mechanism: Callable,
                                                             second_order: bool) -> None:
    fun, t = mechanism()
    d = fun.numel_in(0)
    enclosure = JacobianEnclosure(fun, t.size, second_order=second_order)
    rng = np.random.default_rng(11)
    centre = rng.uniform(-np.pi, np.pi, (40, d))
    half = rng.uniform(0.0, 0.05, (40, d))
    lo, hi = centre - half, centre + half
    enc = enclosure.centred(lo, hi)
    natural_lo, natural_hi = enclosure.natural(lo, hi)
    np.testing.assert_array_equal(natural_lo, enc.box_lower)
    sc_nat = scalar_worst_case_bounds(natural_lo, natural_hi, t, [0, 1])
    sc_cen = scalar_worst_case_bounds_centred(enc, t, [0, 1])
    vec_nat = vector_worst_case_bounds(natural_lo, natural_hi, t, [0, 1, 2])
    vec_cen = vector_worst_case_bounds_centred(enc, t, [0, 1, 2])
    samples = lo[:, None, :] + rng.uniform(size=(40, 300, d)) * (hi - lo)[:, None, :]
    jac = jacobian_at(fun, t.size, samples.reshape(-1, d)).reshape(40, 300, -1, t.size)
    sc_true = (np.abs(jac[:, :, [0, 1], :]) @ t).max(axis=1)
    vec_true = zonotope_brute_force(jac[:, :, :3, :].reshape(-1, 3, t.size) * t)
    vec_true = vec_true.reshape(40, 300).max(axis=1)
    assert np.all(sc_cen >= sc_true) and np.all(vec_cen >= vec_true)
    assert np.all(sc_cen <= sc_nat) and np.all(vec_cen <= vec_nat)
    # the centred excess over the sampled maximum is well below the natural one
    assert np.median((sc_cen - sc_true) / (sc_nat - sc_true)) < 0.5
    assert np.median((vec_cen - vec_true) / (vec_nat - vec_true)) < 0.7


@pytest.mark.parametrize("mechanism", [planar_arm, rotation_chain])
def test_second_order_remainder_encloses_the_jacobian_and_shrinks_like_r_squared(
    mechanism: Callable,
) -> None:
    """Entry by entry, ``J(x)`` sampled by casadi lies in ``a + gm (x - c) +- E`` of the
    second-order parts (Taylor with the Lagrange remainder), on small and on large boxes; on
    small boxes ``E`` is at most about half the first-order ``E`` (mean value form with the
    natural gradient enclosure), and halving the box divides the Taylor remainder by about 4
    (it is ``1/2 sum |H| r_i r_k``, the Hessian enclosure nearly constant on small boxes)."""
    fun, t = mechanism()
    d = fun.numel_in(0)
    first = JacobianEnclosure(fun, t.size)
    second = JacobianEnclosure(fun, t.size, second_order=True)
    rng = np.random.default_rng(5)
    centre = rng.uniform(-np.pi, np.pi, (30, d))
    for scale in (0.5, 0.02):
        half = rng.uniform(0.2, 1.0, (30, d)) * scale
        lo, hi = centre - half, centre + half
        parts = with_parts(second.centred(lo, hi)).parts
        assert parts is not None
        x = lo[:, None, :] + rng.uniform(size=(30, 200, d)) * (hi - lo)[:, None, :]
        jac = jacobian_at(fun, t.size, x.reshape(-1, d)).reshape(30, 200, -1, t.size)
        linear = parts.a[:, None] + np.einsum("brjd,bsd->bsrj", parts.gm,
                                              x - centre[:, None, :])
        excess = np.abs(jac - linear) - parts.remainder[:, None]
        assert np.all(excess[np.broadcast_to(parts.ok[:, None], excess.shape)] <= 0)
        # the gradient bound |dJ/dq(x) - gm| <= g_rad is the one the slopes rely on
        grad = gradient_at(fun, t.size, x.reshape(-1, d)).reshape(30, 200, -1, t.size, d)
        beyond = np.abs(grad - parts.gm[:, None]) - parts.g_rad[:, None]
        assert np.all(beyond[np.broadcast_to(parts.ok[:, None, ..., None], beyond.shape)] <= 0)
    small = with_parts(second.centred(lo, hi)).parts
    small_first = with_parts(first.centred(lo, hi)).parts
    assert small is not None and small_first is not None
    nonzero = small_first.remainder > 1e-12
    # With an exact gradient enclosure the first-order E is about |H| r^2 and the Taylor one
    # 1/2 |H| r^2: a ratio of 1/2 up to O(r) terms, lower where the natural gradient
    # enclosure overestimates (chains of rotations).
    assert np.median(small.remainder[nonzero] / small_first.remainder[nonzero]) < 0.6
    taylor = second.centred(lo, hi).taylor_remainder
    centre_half = centre - half / 2, centre + half / 2
    taylor_half = second.centred(*centre_half).taylor_remainder
    assert taylor is not None and taylor_half is not None
    big = taylor > 1e-9
    assert 3.0 < np.median(taylor[big] / taylor_half[big]) < 5.0


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 6),
    d=st.integers(1, 3),
    zeros=st.integers(0, 6),
    seed=st.integers(0, 2**32 - 1),
)
def test_centred_bounds_of_an_affine_jacobian_cover_every_corner(n, d, zeros, seed) -> None:
    """``J(x) = a + G (x - c)`` exactly (a point gradient enclosure), some ``a_j`` zero so that
    their terms change sign on the box; the worst cases are convex in ``J``, so the true maxima
    are at the corners of the box, enumerated here.  The natural enclosure is made useless, so
    the centred form alone decides."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(1, 3, n))
    a[:, :, : min(zeros, n)] = 0.0
    g = rng.normal(size=(1, 3, n, d))
    r = rng.uniform(0.0, 0.5, (1, d))
    t = rng.uniform(0.1, 1.0, n)
    enclosure = CentredEnclosure(
        box_lower=np.full((1, 3, n), -1e3),
        box_upper=np.full((1, 3, n), 1e3),
        centre_lower=a,
        centre_upper=a,
        gradient_lower=g,
        gradient_upper=g,
        radius=r,
    )
    corners = signs(d) * r  # (2^d, d)
    jac = a[0][None] + np.einsum("cjd,kd->kcj", g[0], corners)  # (2^d, 3, n)
    scalar_true = (np.abs(jac) @ t).max(axis=0)  # (3,)
    vector_true = zonotope_brute_force(jac * t).max()
    assert np.all(scalar_worst_case_bounds_centred(enclosure, t, [0, 1, 2])[0] >= scalar_true)
    assert vector_worst_case_bounds_centred(enclosure, t, [0, 1, 2])[0] >= vector_true


@pytest.mark.parametrize("second_order", [False, True])
@pytest.mark.parametrize("mechanism", [planar_arm, rotation_chain])
def test_proven_slopes_agree_with_sampled_differences(mechanism: Callable,
                                                      second_order: bool) -> None:
    """Where a slope sign is proven, moving along that variable inside the box changes the
    sampled objective (casadi) in that direction."""
    fun, t = mechanism()
    d = fun.numel_in(0)
    enclosure = JacobianEnclosure(fun, t.size, second_order=second_order)
    rng = np.random.default_rng(2)
    centre = rng.uniform(-np.pi, np.pi, (200, d))
    half = rng.uniform(0.0, 0.1, (200, d))
    lo, hi = centre - half, centre + half
    _, slopes = scalar_worst_case_bounds_centred(enclosure.centred(lo, hi), t, [0, 1], slopes=True)
    assert np.count_nonzero(slopes) > 0.2 * slopes.size  # the test is not vacuous
    for row in (0, 1):
        objective = scalar_objective(fun, t, row)
        for i in range(d):
            x = lo + rng.uniform(size=lo.shape) * (hi - lo)
            y = x.copy()
            y[:, i] = hi[:, i]
            x[:, i] = lo[:, i]
            change = objective(y) - objective(x)
            sign = slopes[:, row, i]
            assert np.all(change[sign > 0] > 0) and np.all(change[sign < 0] < 0)


def test_a_maximum_on_the_boundary_is_reached_through_faces() -> None:
    """The planar arm on a box whose maximum lies on its boundary: the monotone boxes along
    the boundary are replaced by faces, and the result is still certified."""
    fun, t = planar_arm()
    enclosure = JacobianEnclosure(fun, t.size)
    lo, hi = np.array([0.35, 0.5]), np.array([1.2, 1.4])
    objective = scalar_objective(fun, t, 0)
    faces = []

    def bound(a: np.ndarray, b: np.ndarray) -> tuple:
        faces.append(np.any(a == b))
        ub, slopes = scalar_worst_case_bounds_centred(enclosure.centred(a, b), t, [0], slopes=True)
        return ub[:, 0], slopes[:, 0, :]

    true_max, argmax = reference_maximum(objective, lo, hi)
    on_boundary = np.isclose(argmax, lo) | np.isclose(argmax, hi)
    assert np.any(on_boundary)  # premise
    result = certified_maximum(bound, objective, lo, hi)
    assert any(faces)
    assert_certified(result, true_max)


# --- branch and bound ----------------------------------------------------------------------------

PLANAR_BOX = (np.array([-0.45, -0.13]), np.array([0.62, 0.91]))


@pytest.mark.parametrize("kind", ["scalar", "vector"])
def test_planar_arm_maximum_is_certified_with_natural_bounds(kind: str) -> None:
    fun, t = planar_arm()
    f_int = IntervalFunction(fun)
    lo, hi = PLANAR_BOX
    if kind == "scalar":
        objective = scalar_objective(fun, t, 0)

        def bound(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return scalar_worst_case_bounds(*f_int(a, b), t, [0])[:, 0]
    else:
        objective = vector_objective(fun, t)

        def bound(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return vector_worst_case_bounds(*f_int(a, b), t, [0, 1, 2])

    true_max, argmax = reference_maximum(objective, lo, hi)
    assert_interior_between_grid_points(argmax, lo, hi)
    result = certified_maximum(bound, objective, lo, hi)
    assert_certified(result, true_max)
    assert lo[0] <= result.best_point[0] <= hi[0]
    np.testing.assert_allclose(objective(result.best_point[None, :])[0], result.best_value)


CHAIN_SCALAR_BOX = (np.array([-0.5, -0.1, -2.0]), np.array([0.45, 0.75, -1.1]))
CHAIN_VECTOR_BOX = (np.array([0.2, -1.4, -2.5]), np.array([1.1, -0.5, -1.6]))


@pytest.mark.parametrize("kind", ["scalar", "scalar with slopes", "vector"])
def test_rotation_chain_maximum_is_certified_with_centred_bounds(kind: str) -> None:
    fun, t = rotation_chain()
    enclosure = JacobianEnclosure(fun, t.size)
    if kind == "scalar":
        lo, hi = CHAIN_SCALAR_BOX
        objective = scalar_objective(fun, t, 0)

        def bound(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return scalar_worst_case_bounds_centred(enclosure.centred(a, b), t, [0])[:, 0]
    elif kind == "scalar with slopes":
        lo, hi = CHAIN_SCALAR_BOX
        objective = scalar_objective(fun, t, 0)

        def bound(a: np.ndarray, b: np.ndarray) -> tuple:  # type: ignore[misc]  # redefinition
            ub, slopes = scalar_worst_case_bounds_centred(
                enclosure.centred(a, b), t, [0], slopes=True
            )
            return ub[:, 0], slopes[:, 0, :]
    else:
        lo, hi = CHAIN_VECTOR_BOX
        objective = vector_objective(fun, t)

        def bound(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return vector_worst_case_bounds_centred(enclosure.centred(a, b), t, [0, 1, 2])

    true_max, argmax = reference_maximum(objective, lo, hi)
    assert_interior_between_grid_points(argmax, lo, hi)
    result = certified_maximum(bound, objective, lo, hi)
    assert_certified(result, true_max)


def test_batched_maxima_share_the_tree_and_each_is_certified() -> None:
    fun, t = rotation_chain()
    enclosure = JacobianEnclosure(fun, t.size)
    lo, hi = CHAIN_VECTOR_BOX
    objectives = [
        scalar_objective(fun, t, 0),
        scalar_objective(fun, t, 2),
        vector_objective(fun, t),
    ]
    calls = []

    def bounds(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        calls.append(a.shape[0])
        enc = enclosure.centred(a, b)
        return np.column_stack(
            [
                scalar_worst_case_bounds_centred(enc, t, [0, 2]),
                vector_worst_case_bounds_centred(enc, t, [0, 1, 2]),
            ]
        )

    def values(x: np.ndarray) -> np.ndarray:
        return np.column_stack([objective(x) for objective in objectives])

    results = certified_maxima(bounds, values, lo, hi, batch=256)
    assert len(results) == 3
    for result, objective in zip(results, objectives, strict=True):
        assert_certified(result, reference_maximum(objective, lo, hi, samples=10_000)[0])
    # one interval evaluation per iteration for all three objectives
    assert sum(calls) == results[0].boxes and all(r.boxes == results[0].boxes for r in results)
    assert max(calls) <= 2 * 256


def test_reference_sets_the_tolerance_and_a_fixed_variable_is_never_split() -> None:
    fun, t = planar_arm()
    f_int = IntervalFunction(fun)
    lo, hi = PLANAR_BOX[0].copy(), PLANAR_BOX[1].copy()
    lo[1] = hi[1] = 0.3
    seen = []

    def bound(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        seen.append(np.all(a[:, 1] == 0.3) and np.all(b[:, 1] == 0.3))
        return scalar_worst_case_bounds(*f_int(a, b), t, [0])[:, 0]

    objective = scalar_objective(fun, t, 0)
    result = certified_maximum(bound, objective, lo, hi, reference=1.0, relative_tolerance=1e-4)
    assert all(seen)
    assert result.tolerance == pytest.approx(1e-4)
    true_max = reference_maximum(objective, lo, hi)[0]
    assert result.converged and true_max - 1e-12 <= result.bound <= true_max + 1e-4


def test_single_pose_without_motion_variables() -> None:
    fun, t = planar_arm()
    point = np.array([0.2, 0.3])
    jac = jacobian_at(fun, t.size, point[None, :])
    exact = float(np.abs(jac[0, 0]) @ t)

    def bound(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        assert a.shape == (1, 0)
        j_lo, j_hi = IntervalFunction(fun)(point[None, :], point[None, :])
        return scalar_worst_case_bounds(j_lo, j_hi, t, [0])[:, 0]

    result = certified_maximum(bound, lambda x: np.full(x.shape[0], exact), [], [])
    assert result.converged and result.boxes == 1
    assert exact <= result.bound <= exact * (1 + 1e-12)
    assert result.best_value == exact and result.best_point.shape == (0,)


def test_box_limit_gives_a_valid_but_unconverged_bound() -> None:
    fun, t = rotation_chain()
    f_int = IntervalFunction(fun)
    lo, hi = CHAIN_VECTOR_BOX
    objective = vector_objective(fun, t)

    def bound(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return vector_worst_case_bounds(*f_int(a, b), t, [0, 1, 2])

    result = certified_maximum(bound, objective, lo, hi, max_boxes=40, batch=8)
    assert not result.converged and result.boxes <= 40
    assert result.bound >= reference_maximum(objective, lo, hi, samples=5_000)[0]
    assert result.gap > result.tolerance


def _planar_search_parts() -> tuple[Callable, Callable, Callable, np.ndarray, np.ndarray,
                                      float]:
    """The planar arm's first error row for :func:`certified_maxima`: its interval bounds,
    its values as one column, the objective, the box and the sampled maximum."""
    fun, t = planar_arm()
    f_int = IntervalFunction(fun)
    lo, hi = PLANAR_BOX
    objective = scalar_objective(fun, t, 0)
    true_max, _ = reference_maximum(objective, lo, hi)

    def bound(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return scalar_worst_case_bounds(*f_int(a, b), t, [0])

    def values(x: np.ndarray) -> np.ndarray:
        return objective(x)[:, None]

    return bound, values, objective, lo, hi, true_max


def test_a_search_told_where_to_stop_stops_there_with_a_proven_bound() -> None:
    """``stop_above``: once a value above it is found the objective's search ends (what an
    allocation needs from a proof that finds a violation); the bound still covers the
    maximum (dense sampling), the search takes fewer boxes than the search to convergence."""
    bound, values, _, lo, hi, true_max = _planar_search_parts()

    full = certified_maxima(bound, values, lo, hi, relative_tolerance=1e-4, batch=8)[0]
    stopped = certified_maxima(bound, values, lo, hi, relative_tolerance=1e-4, batch=8,
                               stop_above=[0.5 * true_max])[0]
    assert full.converged and stopped.best_value > 0.5 * true_max
    assert stopped.boxes < full.boxes
    assert stopped.bound >= true_max * (1 - 1e-9)
    never = certified_maxima(bound, values, lo, hi, relative_tolerance=1e-4, batch=8,
                             stop_above=[np.inf])[0]
    assert never.boxes == full.boxes and never.bound == full.bound


def test_a_polished_point_raises_the_incumbent_and_retires_boxes_sooner() -> None:
    """``polish``: a better point found from a batch's midpoints (here a local search by
    scipy's Powell from the best midpoint) raises the incumbent with its own point, and a
    higher incumbent retires boxes sooner; the bound still covers the sampled maximum."""
    bound, values, objective, lo, hi, true_max = _planar_search_parts()

    def polish(points: np.ndarray, found: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        start = points[int(np.argmax(found[:, 0]))]
        best = minimize(lambda x: -objective(np.clip(x, lo, hi)[None, :])[0], start,
                        method="Powell", bounds=list(zip(lo, hi, strict=True)))
        point = np.clip(best.x, lo, hi)
        return point[None, :], objective(point[None, :])

    plain = certified_maxima(bound, values, lo, hi, relative_tolerance=1e-3, batch=8)[0]
    polished = certified_maxima(bound, values, lo, hi, relative_tolerance=1e-3, batch=8,
                                polish=polish)[0]
    assert polished.converged and polished.boxes <= plain.boxes
    assert polished.best_value >= true_max * (1 - 1e-9)
    assert objective(polished.best_point[None, :])[0] == polished.best_value
    assert polished.bound >= true_max * (1 - 1e-9)


def test_a_given_incumbent_is_kept_when_nothing_better_is_found() -> None:
    fun, t = planar_arm()
    f_int = IntervalFunction(fun)
    lo, hi = PLANAR_BOX
    objective = scalar_objective(fun, t, 0)
    true_max, argmax = reference_maximum(objective, lo, hi)

    def bound(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return scalar_worst_case_bounds(*f_int(a, b), t, [0])[:, 0]

    result = certified_maximum(bound, objective, lo, hi, best_value=true_max, best_point=argmax)
    assert result.best_value == true_max
    np.testing.assert_array_equal(result.best_point, argmax)
    assert_certified(result, true_max)


def test_centred_bounds_fall_back_where_the_jacobian_may_jump() -> None:
    """Entries with an atan2 branch cut, a floor step and a sign switch inside the boxes: the
    mean value theorem fails there, and the bounds must still cover sampled values."""
    q = ca.SX.sym("q", 2)
    entries = ca.vertcat(ca.atan2(q[1], q[0]), ca.floor(4 * q[0]) * q[1], ca.sign(q[1]) + q[0])
    fun = ca.Function("jumpy", [q], [entries])  # J is 3 x 1
    t = np.array([1.0])
    enclosure = JacobianEnclosure(fun, 1)
    # boxes 0-2 cross the atan2 cut, a floor step, a sign switch; boxes 3-4 cross none
    lo = np.array([[-1.0, -0.01], [0.2, 0.3], [0.3, -0.05], [0.3, 0.3], [-0.7, 0.4]])
    hi = np.array([[-0.9, 0.01], [0.3, 0.4], [0.45, 0.05], [0.45, 0.4], [-0.55, 0.5]])
    enc = enclosure.centred(lo, hi)
    np.testing.assert_array_equal(enc.smooth, [False, False, False, True, True])
    bound = scalar_worst_case_bounds_centred(enc, t, [0, 1, 2])
    rng = np.random.default_rng(5)
    for b in range(5):
        x = rng.uniform(lo[b], hi[b], (4000, 2))
        jac = jacobian_at(fun, 1, x)[:, :, 0]
        assert np.all(np.abs(jac).max(axis=0) <= bound[b])


def test_boxes_at_the_float_resolution_end_the_search() -> None:
    """A bound that never meets the incumbent, on a box one ulp wide in its first variable:
    the first side cannot be cut, the second is cut down to the float resolution, then the
    search ends (not converged) with the proven bound."""
    lo = np.array([1.0, 2.0])
    hi = np.array([np.nextafter(1.0, 2.0), 2.0 + 13 * np.spacing(2.0)])  # 13 ulps: uneven cuts
    seen = []

    def bound(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        seen.append(b - a)
        return np.full(a.shape[0], 2.0)

    result = certified_maximum(bound, lambda x: np.ones(x.shape[0]), lo, hi, batch=4)
    widths = np.concatenate(seen)
    assert np.all(widths[:, 0] == widths[0, 0])  # the one-ulp side is never cut
    assert widths[:, 1].min() == np.spacing(2.0)  # the other side down to one ulp
    assert not result.converged and result.bound == 2.0 and result.best_value == 1.0
    assert result.boxes == 25  # the 13 one-ulp leaves and their 12 ancestors
    # the leaves tile the second side exactly once
    leaves = np.concatenate(seen)[np.concatenate(seen)[:, 1] == np.spacing(2.0)]
    assert leaves.shape[0] == 13


def test_splitting_by_spread_spends_boxes_on_the_variable_that_matters() -> None:
    """f(x) = 1 - (x0 - 0.3)^2 + 0.001 x1 over [-1, 1]^2, bounded by a Lipschitz form
    ``f(c) + L0 r0 + L1 r1`` (L0 = 2.6 >= |df/dx0|, L1 = 0.001): its maximum 1.001 (at
    x0 = 0.3, x1 = 1, the closed form) is proven either way, and the spreads ``(L0 r0,
    L1 r1)`` (the smear rule) split across x0 alone, with fewer boxes than halving the widest
    side."""

    def value(x: np.ndarray) -> np.ndarray:
        return 1.0 - (x[:, 0] - 0.3) ** 2 + 0.001 * x[:, 1]

    def bounds(lo: np.ndarray, hi: np.ndarray, steer: bool) -> object:
        centre, radius = 0.5 * (lo + hi), 0.5 * (hi - lo)
        spread = radius * np.array([2.6, 0.001])
        ub = (value(centre) + spread.sum(axis=1)) * (1 + 1e-12)
        return (ub[:, None], None, spread) if steer else ub[:, None]

    boxes = {}
    for steer in (True, False):
        result = certified_maxima(lambda lo, hi, s=steer: bounds(lo, hi, s),
                                  lambda x: value(x)[:, None], [-1.0, -1.0], [1.0, 1.0],
                                  relative_tolerance=1e-3, batch=256)[0]
        assert result.converged
        assert 1.001 - 1e-12 <= result.bound <= 1.001 * (1 + 1e-3) + 1e-12
        boxes[steer] = result.boxes
    assert boxes[True] < boxes[False] / 10  # measured: 787 against 153 679
