"""Proofs of a problem's requirements (`tolalloc.certification`) and what they share.

Independent references: the interval enclosures evaluated afresh (bit for bit), dense sampling
of the exact worst case (`zonotope_max_norm` on a grid) as a lower bound that every proven
bound must reach, and the proof made afresh for a stricter limit.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from tolalloc import certification, certify
from tolalloc.allocation import allocate
from tolalloc.analysis import WorkspaceSearch, component_values
from tolalloc.errormodel import error_model, motion_box, poses_to_points
from tolalloc.problem import load_problem
from tolalloc.workspace import grid_points

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def flagship():
    problem = load_problem(ROOT / "problems" / "femoral_neck.toml")
    model = error_model(problem)
    allocation = allocate(problem, model=model, certify=False)
    lines = [outcome.result for outcome in allocation.requirements]
    for line in lines:
        line.bound = None
    return problem, model, np.asarray(allocation.tolerances, dtype=float), lines


def test_cached_enclosures_equal_fresh_evaluation(flagship):
    problem, model, _, _ = flagship
    axis = next(c for c in model.components if c.output == "axis")
    rows = list(axis.rows)
    columns = [int(c) for c in model.component_columns(axis)]
    dependencies, cached = certification._block(problem, model, rows, columns)
    assert cached is not None and len(dependencies) == 4
    lower, upper = motion_box(problem)
    rng = np.random.default_rng(5)
    a = rng.uniform(lower[dependencies], upper[dependencies], (40, len(dependencies)))
    b = rng.uniform(lower[dependencies], upper[dependencies], (40, len(dependencies)))
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    first = cached.centred(lo[:25], hi[:25])
    both = cached.centred(lo, hi)  # 25 cached, 15 new
    fresh = cached.enclosure.centred(lo, hi)
    for name in ("box_lower", "box_upper", "radius", "smooth"):
        np.testing.assert_array_equal(getattr(both, name), getattr(fresh, name))
        np.testing.assert_array_equal(getattr(first, name), getattr(fresh, name)[:25])
    assert cached.hits >= 25
    # The bounds from the kept parts are those of the raw enclosure, bit for bit.
    weights = np.linspace(1e-3, 2e-3, len(columns))
    rows3 = [0, 1, 2]
    np.testing.assert_array_equal(
        certify.vector_worst_case_bounds_centred(both, weights, rows3),
        certify.vector_worst_case_bounds_centred(fresh, weights, rows3))
    np.testing.assert_array_equal(
        certify.scalar_worst_case_bounds_centred(both, weights, rows3, slopes=True)[1],
        certify.scalar_worst_case_bounds_centred(fresh, weights, rows3, slopes=True)[1])


def dense_maxima(problem, model, tolerances, lines, points_per_variable=25):
    """Exact worst case of every line on a grid of the motion box (a lower bound)."""
    lower, upper = motion_box(problem)
    poses = grid_points(lower, upper, points_per_variable // 4 + 2)
    jacobian = model.jacobian(poses_to_points(problem, poses))
    return np.array([component_values(model, jacobian, tolerances, [line.component],
                                      line.method)[:, 0].max() for line in lines])


def test_reused_proof_is_the_same_and_a_stricter_limit_is_proven_again(flagship, monkeypatch):
    problem, model, tolerances, template = flagship
    model.derived.pop(("certification", "proofs"), None)
    calls = []
    original = certification._certify_output
    monkeypatch.setattr(certification, "_certify_output",
                        lambda *a, **k: calls.append(1) or original(*a, **k))
    first = copy.deepcopy(template)
    certification.certify_results(problem, model, tolerances, first)
    made = len(calls)
    again = copy.deepcopy(template)
    certification.certify_results(problem, model, tolerances, again)
    assert len(calls) == made  # every proof reused
    assert [line.bound for line in again] == [line.bound for line in first]
    reference = dense_maxima(problem, model, tolerances, first)
    assert all(line.bound >= value for line, value in zip(first, reference, strict=True))
    # A limit below the reused bound (but above the worst case) needs a tighter proof.
    axis = next(k for k, line in enumerate(first) if line.component.output == "axis")
    stricter = copy.deepcopy(template)
    stricter[axis].limit = 0.5 * (first[axis].worst_case + first[axis].bound)
    certification.certify_results(problem, model, tolerances, stricter)
    assert len(calls) == made + 1
    assert stricter[axis].worst_case <= stricter[axis].bound <= stricter[axis].limit


def test_shared_search_results_equal_a_fresh_search(flagship):
    problem, model, tolerances, lines = flagship
    targets = [(line.component, line.method) for line in lines]
    search = WorkspaceSearch(problem, model, targets)
    shared = search.maxima(tolerances * 1.1)
    model.derived.pop(("analysis", "maxima"), None)
    model.derived.pop(("analysis", "grids"), None)
    fresh = WorkspaceSearch(problem, model, targets).maxima(tolerances * 1.1)
    np.testing.assert_array_equal(shared.values, fresh.values)
    np.testing.assert_array_equal(shared.poses, fresh.poses)
    again = search.maxima(tolerances * 1.1)
    again.values[:] = -1.0  # callers get copies: the kept result cannot be changed
    np.testing.assert_array_equal(search.maxima(tolerances * 1.1).values, fresh.values)
