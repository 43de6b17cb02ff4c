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
    # The bounds from the kept parts are those of the fresh enclosure's parts, bit for bit,
    # and the scalar ones those of the raw enclosure (the planar frames of the parts come from
    # unit columns rather than the weighted ones: another valid frame).
    weights = np.linspace(1e-3, 2e-3, len(columns))
    rows3 = [0, 1, 2]
    assert cached.vector_rows == [(0, 1, 2)]
    np.testing.assert_array_equal(
        certify.vector_worst_case_bounds_centred(both, weights, rows3),
        certify.vector_worst_case_bounds_centred(certify.with_parts(fresh, [(0, 1, 2)]),
                                                 weights, rows3))
    for a, b in zip(certify.scalar_worst_case_bounds_centred(both, weights, rows3, slopes=True),
                    certify.scalar_worst_case_bounds_centred(fresh, weights, rows3, slopes=True),
                    strict=True):
        np.testing.assert_array_equal(a, b)


def dense_maxima(problem, model, tolerances, lines, per_variable=8, poses_too=False):
    """Exact worst case of every line on a grid of the motion box (a lower bound)."""
    lower, upper = motion_box(problem)
    poses = grid_points(lower, upper, per_variable)
    jacobian = model.jacobian(poses_to_points(problem, poses))
    values = np.stack([component_values(model, jacobian, tolerances, [line.component],
                                        line.method)[:, 0] for line in lines])
    best = np.argmax(values, axis=1)
    maxima = values[np.arange(len(lines)), best]
    return (maxima, poses[best]) if poses_too else maxima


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


def test_carried_cover_bounds_hold_for_other_tolerances(flagship):
    """The cover a proof leaves behind bounds every target on every box under other
    tolerances (homogeneity and subadditivity): checked against the exact worst case at
    random poses inside sampled boxes, for tolerances scaled and changed column by column."""
    problem, model, tolerances, template = flagship
    lines = copy.deepcopy(template)
    certification.certify_results(problem, model, tolerances, lines)
    covers = {k: v for k, v in model.derived.items() if k[0] == "cover"}
    assert covers
    rng = np.random.default_rng(11)
    motion = list(model.motion)
    checked = 0
    for key, cover in covers.items():
        rows, columns = list(key[1]), list(key[2])
        targets = [next(c for c in model.components if (c.output, c.name) == (o, n))
                   for o, n, _ in key[-1]]
        methods = [m for _, _, m in key[-1]]
        dependencies, _ = certification._block(problem, model, rows, columns)
        for factor in (rng.uniform(0.3, 3.0, len(columns)), np.full(len(columns), 0.5)):
            weights = cover.weights * factor
            carried = cover.carried(weights)
            full = np.zeros_like(tolerances)
            full[columns] = weights
            pick = rng.choice(cover.lower.shape[0], min(60, cover.lower.shape[0]), replace=False)
            for box in pick:
                inside = cover.lower[box] + rng.uniform(size=(20, len(dependencies))) * (
                    cover.upper[box] - cover.lower[box])
                poses = np.repeat(np.array([p.value for p in problem.motion_parameters])[None],
                                  20, axis=0)
                poses[:, dependencies] = inside
                jacobian = model.jacobian(poses_to_points(problem, poses))
                for k, (component, method) in enumerate(zip(targets, methods, strict=True)):
                    exact = component_values(model, jacobian, full, [component], method)[:, 0]
                    assert np.all(exact <= carried[box, k]), (key, box, k)
                    checked += 1
        assert rows and motion
    assert checked > 100


def test_warm_started_proof_covers_dense_samples_for_new_tolerances(flagship):
    """A proof that starts from an earlier cover (other tolerances) still bounds the exact
    worst case at every pose of a grid, and is the same proof a cold start makes (converged,
    within the tolerance of the same best value)."""
    problem, model, tolerances, template = flagship
    certification.certify_results(problem, model, tolerances, copy.deepcopy(template))
    changed = tolerances.copy()
    changed[[2, 7]] *= 1.5  # two joints one class coarser
    changed[[0, 4]] *= 0.7
    warm = copy.deepcopy(template)
    reference, poses = dense_maxima(problem, model, changed, warm, poses_too=True)
    for line, value, pose in zip(warm, reference, poses, strict=True):
        line.limit = None  # only the 1 % rule decides
        line.worst_case, line.at = float(value), pose  # attained incumbents
    certification.certify_results(problem, model, changed, warm)
    for line, value in zip(warm, reference, strict=True):
        assert line.worst_case >= value
        assert line.worst_case <= line.bound <= line.worst_case * 1.0101 + 1e-15
