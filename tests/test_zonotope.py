"""Tests of :mod:`tolalloc.zonotope` (exact largest length of an error zonotope)."""

from __future__ import annotations

import itertools
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import tolalloc.zonotope as zonotope_module
from tolalloc.zonotope import (
    ZonotopeMax,
    column_length_bound,
    zonotope_max_norm,
    zonotope_norm_lower,
)

BATCH_SHAPES = [(), (5,), (4, 3)]


# --- independent references ----------------------------------------------------------------------


def length(v: np.ndarray, axis: int = -1) -> np.ndarray:
    """Euclidean length along ``axis``, scaled first so tiny/huge entries do not under/overflow."""
    scale = np.max(np.abs(v), axis=axis, keepdims=True, initial=0.0)
    scale = np.where(scale > 0.0, scale, 1.0)
    return np.squeeze(scale, axis=axis) * np.linalg.norm(v / scale, axis=axis)


def brute_force(generators: np.ndarray) -> np.ndarray:
    """Largest ``|sum_j s_j g_j|`` over all ``2^n`` sign vectors, shape ``(...,)``."""
    g = np.asarray(generators, dtype=float)
    n = g.shape[-1]
    vertices = np.array(list(itertools.product([-1.0, 1.0], repeat=n))).reshape(2**n, n)
    v = np.einsum("...kn,mn->...mk", g, vertices)
    return length(v).max(axis=-1)


def tolerance(generators: np.ndarray) -> np.ndarray:
    """Comparison tolerance: round-off relative to the generator scale ``sum_j |g_j|``."""
    return 1e-10 * length(np.asarray(generators, dtype=float), axis=-2).sum(axis=-1)


def assert_close(actual: np.ndarray, expected: np.ndarray, tol: np.ndarray) -> None:
    """``|actual - expected| <= tol`` elementwise (tol may vary per pose)."""
    error = np.abs(np.asarray(actual) - np.asarray(expected))
    assert np.all(error <= tol), f"largest error {error.max():.3e}, tolerance {np.min(tol):.3e}"


def check_consistent(generators: np.ndarray, result: ZonotopeMax) -> None:
    """The signs are a vertex in {-1, +1}^n whose length and direction are those reported."""
    g = np.asarray(generators, dtype=float)
    batch, n = g.shape[:-2], g.shape[-1]
    assert result.value.shape == batch
    assert result.signs.shape == (*batch, n)
    assert result.direction.shape == (*batch, 3)
    assert np.all(np.abs(result.signs) == 1.0)
    v = np.einsum("...kn,...n->...k", g, result.signs)
    np.testing.assert_allclose(length(v), result.value, rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(np.linalg.norm(result.direction, axis=-1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(
        result.direction * result.value[..., None], v, rtol=1e-12, atol=1e-12 * np.abs(v).max()
    )


def check_exact(generators: np.ndarray) -> ZonotopeMax:
    """zonotope_max_norm equals the brute force over all vertices; bounds bracket it."""
    g = np.asarray(generators, dtype=float)
    result = zonotope_max_norm(g)
    check_consistent(g, result)
    reference = brute_force(g)
    assert_close(result.value, reference, tolerance(g))
    lower = zonotope_norm_lower(g)
    check_consistent(g, lower)
    assert np.all(lower.value <= result.value + tolerance(g))
    assert np.all(result.value <= column_length_bound(g) + tolerance(g))
    return result


# --- strategies ----------------------------------------------------------------------------------

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
small_int = st.integers(-3, 3).map(float)


@st.composite
def random_generators(draw: st.DrawFn) -> np.ndarray:
    """Arbitrary float generators, shape (*batch, 3, n) with n <= 8."""
    batch = draw(st.sampled_from(BATCH_SHAPES))
    n = draw(st.integers(0, 8))
    return draw(hnp.arrays(np.float64, (*batch, 3, n), elements=finite))


@st.composite
def coplanar_integer_generators(draw: st.DrawFn) -> np.ndarray:
    """All g_j = alpha_j u + beta_j v with small integers: exactly coplanar, exact ties."""
    batch = draw(st.sampled_from(BATCH_SHAPES))
    n = draw(st.integers(1, 9))
    u = draw(hnp.arrays(np.float64, (*batch, 3, 1), elements=small_int))
    v = draw(hnp.arrays(np.float64, (*batch, 3, 1), elements=small_int))
    alpha = draw(hnp.arrays(np.float64, (*batch, 1, n), elements=small_int))
    beta = draw(hnp.arrays(np.float64, (*batch, 1, n), elements=small_int))
    return u * alpha + v * beta


@st.composite
def parallel_generators(draw: st.DrawFn) -> np.ndarray:
    """Columns that are multiples (+ and -) of a few base vectors, plus zero columns."""
    batch = draw(st.sampled_from(BATCH_SHAPES))
    bases = draw(st.integers(1, 3))
    n = draw(st.integers(1, 9))
    base = draw(hnp.arrays(np.float64, (*batch, 3, bases), elements=finite))
    which = draw(st.lists(st.integers(0, bases - 1), min_size=n, max_size=n))
    factor = draw(
        st.lists(st.sampled_from([-2.5, -1.0, 0.0, 0.5, 1.0, 3.0]), min_size=n, max_size=n)
    )
    return base[..., which] * np.array(factor)


# --- exactness against brute force ---------------------------------------------------------------


@settings(max_examples=150, deadline=None, database=None)
@given(random_generators())
def test_random_generators_match_brute_force(generators: np.ndarray) -> None:
    """Reference: brute force over all 2^n vertices (hypothesis floats, batch shapes)."""
    check_exact(generators)


@pytest.mark.parametrize("n", [3, 6, 9, 10, 12])
def test_gaussian_generators_match_brute_force(n: int) -> None:
    """Reference: brute force over all 2^n vertices, up to n = 12 (Gaussian generators)."""
    rng = np.random.default_rng(n)
    check_exact(rng.normal(size=(40, 3, n)))


@settings(max_examples=100, deadline=None, database=None)
@given(coplanar_integer_generators())
def test_coplanar_integer_generators_match_brute_force(generators: np.ndarray) -> None:
    """Reference: brute force over all vertices; every circle passes through the plane normal."""
    check_exact(generators)


def test_coplanar_in_tilted_plane_match_brute_force() -> None:
    """Reference: brute force. Coplanar generators in a rotated plane (ties up to round-off)."""
    rng = np.random.default_rng(7)
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    flat = rng.normal(size=(60, 3, 8))
    flat[:, 2] = 0.0
    check_exact(rotation @ flat)


@settings(max_examples=100, deadline=None, database=None)
@given(parallel_generators())
def test_parallel_and_zero_columns_match_brute_force(generators: np.ndarray) -> None:
    """Reference: brute force. Parallel / antiparallel columns, zero columns, rank 1 and 2."""
    check_exact(generators)


def test_three_coplanar_among_others_match_brute_force() -> None:
    """Reference: brute force. g_2 = 0.7 g_0 - 1.3 g_1 (three coplanar) among generic columns."""
    rng = np.random.default_rng(3)
    g = rng.normal(size=(80, 3, 7))
    g[..., 2] = 0.7 * g[..., 0] - 1.3 * g[..., 1]
    g[..., 5] = -2.0 * g[..., 4]
    check_exact(g)


def test_integer_generators_with_many_ties_match_brute_force() -> None:
    """Reference: brute force. Entries in {-1, 0, 1}: many concurrent circles and parallels."""
    rng = np.random.default_rng(11)
    check_exact(rng.integers(-1, 2, size=(300, 3, 8)).astype(float))


def test_two_lead_screws_and_line_error() -> None:
    """Reference: brute force. Two z lead screws, a line-direction error in the xy plane."""
    g = np.array(
        [
            [0.0, 0.0, 0.01, 0.02, 0.0, 0.003],
            [0.0, 0.0, -0.01, 0.0, 0.0, 0.004],
            [0.05, 0.03, 0.0, 0.0, 0.0, 0.0],
        ]
    )
    check_exact(g)


def degenerate_sets(rng: np.random.Generator) -> list[np.ndarray]:
    """Degenerate generator sets (200 poses each, n = 6..8), every pose of rank >= 2."""
    coplanar = rng.integers(-3, 4, size=(200, 3, 8)).astype(float)
    coplanar[:, 2] = 0.0
    coplanar[:, 0, 0] = 5.0  # keeps every pose of rank 2
    coplanar[:, 1, 1] = 5.0
    mixed = rng.normal(size=(200, 3, 8))
    mixed[..., 2] = mixed[..., 0] + mixed[..., 1]
    mixed[..., 3] = -mixed[..., 0]
    mixed[..., 6] = 0.0
    # Three classes of antiparallel pairs in a plane: every corner has a parallel partner of
    # its first circle, so the sign rule for parallel generators is exercised on every pair.
    u, v = rng.normal(size=(2, 200, 3, 1))
    classes = np.concatenate([u, -0.5 * u, v, -2.0 * v, u + v, -(u + v)], axis=-1)
    ties = rng.integers(-1, 2, size=(200, 3, 8)).astype(float)
    ties[:, :, :3] = np.eye(3)
    return [coplanar, mixed, classes, ties, rng.normal(size=(200, 3, 7))]


def test_enumeration_alone_is_exact(monkeypatch: pytest.MonkeyPatch) -> None:
    """Reference: brute force, with the safety ascent switched off on degenerate inputs."""
    monkeypatch.setattr(zonotope_module, "_ASCENT_ITERATIONS", 0)
    for g in degenerate_sets(np.random.default_rng(5)):
        result = zonotope_max_norm(g)
        assert_close(result.value, brute_force(g), tolerance(g))


def test_corner_candidates_alone_reach_the_maximum() -> None:
    """Reference: brute force. The best of the 4 sector vertices at the corners of all pairs,
    without the generator-direction candidates and the ascent, is already the maximum."""
    for g in degenerate_sets(np.random.default_rng(8)):
        flat = np.ascontiguousarray(np.swapaxes(g, -1, -2))
        unit = zonotope_module._normalise_poses(flat)
        ia, ib = np.triu_indices(g.shape[-1], k=1)
        length2 = zonotope_module._pair_candidates(unit, ia, ib)[3]
        best = np.sqrt(length2.reshape(len(g), -1).max(axis=1))
        unit_g = np.swapaxes(unit, -1, -2)
        assert_close(best, brute_force(unit_g), tolerance(unit_g))


def test_mixed_scales_and_scale_invariance() -> None:
    """Reference: brute force; value(c G) = c value(G) for c = 1e-9 and 1e9 (relative tols)."""
    rng = np.random.default_rng(9)
    g = rng.normal(size=(50, 3, 7)) * np.array([1e3, 1.0, 1e-3, 1e-6, 1.0, 1e2, 1e-9])
    result = check_exact(g)
    for c in (1e-9, 1e9):
        np.testing.assert_allclose(zonotope_max_norm(c * g).value, c * result.value, rtol=1e-13)


# --- closed forms and small n --------------------------------------------------------------------


@pytest.mark.parametrize("batch", BATCH_SHAPES)
def test_no_generators(batch: tuple[int, ...]) -> None:
    """Closed form: with n = 0 the only error is 0 (direction: any unit vector)."""
    g = np.zeros((*batch, 3, 0))
    for result in (zonotope_max_norm(g), zonotope_norm_lower(g)):
        check_consistent(g, result)
        assert np.all(result.value == 0.0)
    assert column_length_bound(g).shape == batch


def test_one_and_two_generators_closed_form() -> None:
    """Closed forms: n = 1 gives |g|; n = 2 gives max(|g1 + g2|, |g1 - g2|)."""
    rng = np.random.default_rng(1)
    one = rng.normal(size=(4, 3, 3, 1))
    np.testing.assert_allclose(zonotope_max_norm(one).value, np.linalg.norm(one[..., 0], axis=-1))
    two = rng.normal(size=(4, 3, 3, 2))
    expected = np.maximum(
        np.linalg.norm(two[..., 0] + two[..., 1], axis=-1),
        np.linalg.norm(two[..., 0] - two[..., 1], axis=-1),
    )
    result = zonotope_max_norm(two)
    check_consistent(two, result)
    np.testing.assert_allclose(result.value, expected, rtol=1e-14)


def test_rank_one_closed_form() -> None:
    """Closed form: g_j = lambda_j u gives |u| sum_j |lambda_j|, equal to the column bound."""
    u = np.array([0.3, -1.2, 0.5])
    lam = np.array([1.0, -2.0, 0.0, 0.25, -0.5])
    g = u[:, None] * lam
    result = zonotope_max_norm(g)
    check_consistent(g, result)
    np.testing.assert_allclose(result.value, np.linalg.norm(u) * np.abs(lam).sum(), rtol=1e-14)
    np.testing.assert_allclose(column_length_bound(g), result.value, rtol=1e-14)


def test_orthogonal_generators_closed_form_below_column_bound() -> None:
    """Closed form: generators a e_x, b e_y, c e_z give sqrt(a^2 + b^2 + c^2) < a + b + c."""
    g = np.diag([3.0, 4.0, 12.0])
    result = zonotope_max_norm(g)
    assert result.value == pytest.approx(13.0, rel=1e-15)
    assert column_length_bound(g) == pytest.approx(19.0, rel=1e-15)
    assert zonotope_norm_lower(g).value == pytest.approx(13.0, rel=1e-15)


def test_all_zero_generators() -> None:
    """Closed form: zero generators give 0 with a unit direction."""
    g = np.zeros((2, 3, 4))
    result = zonotope_max_norm(g)
    check_consistent(g, result)
    assert np.all(result.value == 0.0)


# --- lower bound, large batches, memory ----------------------------------------------------------


def test_lower_bound_is_below_exact_and_sometimes_strictly() -> None:
    """Reference: brute force. The screen is a genuine vertex; on some random poses it misses."""
    rng = np.random.default_rng(2)
    g = rng.normal(size=(500, 3, 8))
    exact = brute_force(g)
    lower = zonotope_norm_lower(g, iterations=0)
    check_consistent(g, lower)
    assert np.all(lower.value <= exact + tolerance(g))
    assert np.any(lower.value < exact - 1e-6)
    assert np.all(zonotope_norm_lower(g, iterations=6).value >= lower.value)


def test_ten_thousand_poses_nine_generators() -> None:
    """Reference: brute force on a subset; bracket lower <= exact <= column bound on all."""
    rng = np.random.default_rng(4)
    g = rng.normal(size=(10_000, 3, 9)) * rng.uniform(0.1, 2.0, size=(10_000, 1, 9))
    result = zonotope_max_norm(g)
    check_consistent(g, result)
    tol = tolerance(g)
    assert np.all(zonotope_norm_lower(g).value <= result.value + tol)
    assert np.all(result.value <= column_length_bound(g) + tol)
    subset = rng.choice(10_000, size=200, replace=False)
    assert_close(result.value[subset], brute_force(g[subset]), tol[subset])


def test_thirty_generators_memory_and_sampled_directions() -> None:
    """Reference: max over 4000 sampled directions of sum_j |w . g_j| is a lower bound of the
    truth, and the peak memory (tracemalloc) stays below 200 MB for n = 30."""
    rng = np.random.default_rng(6)
    g = rng.normal(size=(1500, 3, 30))
    tracemalloc.start()
    try:
        result = zonotope_max_norm(g)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 200e6
    check_consistent(g, result)
    w = rng.normal(size=(4000, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    sampled = np.abs(np.einsum("dk,bkn->bdn", w, g[:100])).sum(axis=-1).max(axis=-1)
    assert np.all(result.value[:100] >= sampled - tolerance(g[:100]))
    assert np.all(result.value <= column_length_bound(g))


# --- input validation ----------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(3,), (4, 2), (2, 2, 5)])
def test_rejects_wrong_shapes(shape: tuple[int, ...]) -> None:
    """Shapes other than (..., 3, n) are refused."""
    with pytest.raises(ValueError, match="shape"):
        zonotope_max_norm(np.ones(shape))
    with pytest.raises(ValueError, match="shape"):
        zonotope_norm_lower(np.ones(shape))
    with pytest.raises(ValueError, match="shape"):
        column_length_bound(np.ones(shape))


def test_rejects_non_finite_and_bad_iterations() -> None:
    """NaN/inf entries and negative iteration counts are refused."""
    g = np.ones((3, 2))
    g[1, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        zonotope_max_norm(g)
    with pytest.raises(ValueError, match="iterations"):
        zonotope_norm_lower(np.ones((3, 2)), iterations=-1)
