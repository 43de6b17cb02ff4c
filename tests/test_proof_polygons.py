"""Bounds at polygon vertices around the joint arcs (:mod:`tolalloc.proof.lifting`,
:mod:`tolalloc.proof.polygons`).

References:

* the lifting is checked against the original function at random poses (the identities
  ``cos(q + r) = c cos r - s sin r``, ``sin(q + r) = s cos r + c sin r`` are exact) and must
  refuse every function that is not affine in each variable's ``(cos, sin)``;
* the bounds over boxes are checked by brute force: sampled poses of each box times every
  vertex of the deviation box (``2^n`` sign vectors), the exact worst case there, for every
  output kind the form claims (a point's norm, its coordinates, a root sum square);
* whole proofs on random six- and seven-joint chains (``dh`` and ``mdh``, random geometry,
  ranges and tolerances) against dense sampling (``10^5`` poses and a local refinement of the
  best ones): the bound is never below a genuine value, and within 1 % of the largest one
  known when the proof says it converged.
"""

from __future__ import annotations

import itertools
import os

import casadi as ca
import numpy as np
import pytest
from conftest import PROBLEMS

from tolalloc.analysis import analyze, baseline_tolerances
from tolalloc.certification import RELATIVE_TOLERANCE, block_enclosure, converged
from tolalloc.errormodel import WorkspaceBox, error_model
from tolalloc.measures import component_values
from tolalloc.problem import load_problem, loads_problem
from tolalloc.proof import restrict_inputs
from tolalloc.proof.lifting import lift_angles
from tolalloc.proof.polygons import arc_pieces, polygon_vertices


def _lifted_inputs(q: np.ndarray, kinds) -> list[float]:
    out: list[float] = []
    for value, kind in zip(q, kinds, strict=True):
        if kind == "angle":
            out += [np.cos(value), np.sin(value)]
        elif kind == "linear":
            out.append(value)
    return out


# --- lifting ------------------------------------------------------------------------------------


def test_angle_sums_and_linear_variables_lift_to_the_same_values():
    q = ca.SX.sym("q", 3)
    f = ca.Function("f", [q], [ca.vertcat(
        5 * ca.cos(q[0] + q[1] + 0.3) - q[2] * ca.sin(q[0]),
        ca.sin(-q[1] + 1.0) * ca.cos(q[0]) + 2 * q[2] + 7,
        q[2] * ca.sin(q[0] - q[1]))])
    lifted = lift_angles(f)
    assert lifted is not None and lifted.kinds == ("angle", "angle", "linear")
    rng = np.random.default_rng(3)
    for point in rng.uniform(-4, 4, (20, 3)):
        expected = np.array(f(point)).ravel()
        got = np.array(lifted.function(_lifted_inputs(point, lifted.kinds))).ravel()
        np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("make", [
    lambda q: ca.cos(2 * q[0]),  # a coefficient other than +-1
    lambda q: ca.sin(q[0]) * ca.cos(q[0]),  # a product of two terms turning with q0
    lambda q: q[0] * ca.cos(q[0]),  # q0 both as an angle and linearly
    lambda q: q[1] * q[1],  # quadratic in a linear variable
    lambda q: ca.exp(q[1]),  # a linear variable inside another function
    lambda q: ca.sqrt(ca.cos(q[0]) + 2),  # an angle's cosine inside another function
])
def test_what_is_not_multiaffine_is_refused(make):
    q = ca.SX.sym("q", 2)
    assert lift_angles(ca.Function("f", [q], [make(q) + q[1]])) is None


def test_products_of_different_variables_are_multiaffine():
    q = ca.SX.sym("q", 3)
    f = ca.Function("f", [q], [q[0] * ca.sin(q[1]) * ca.cos(q[2] - 0.5) + q[0] * 3])
    lifted = lift_angles(f)
    assert lifted is not None and lifted.kinds == ("linear", "angle", "angle")
    point = np.array([2.5, 0.7, -1.9])
    np.testing.assert_allclose(np.array(lifted.function(_lifted_inputs(point, lifted.kinds))),
                               np.array(f(point)), rtol=1e-14)
    g = ca.Function("g", [q], [q[0] * q[1] * ca.cos(q[1])])
    assert lift_angles(g) is None  # q1 both linearly and as an angle


def test_a_serial_arm_jacobian_is_lifted():
    problem = load_problem(PROBLEMS / "six_joint_arm.toml")
    model = error_model(problem)
    box = WorkspaceBox.of(problem)
    component = next(c for c in model.components if c.output == "tool_point" and c.is_vector)
    columns = [int(c) for c in model.component_columns(component)]
    dependencies, enclosure = block_enclosure(model, box, list(component.rows), columns)
    assert enclosure is not None and enclosure.polygons is not None
    lifted = enclosure.polygons.lifted
    assert lifted.kinds == ("angle",) * len(dependencies)
    motion = np.array(box.motion)[dependencies]
    restricted = restrict_inputs(model.block_function(list(component.rows), columns),
                                 list(motion), box.nominal)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = box.lower[dependencies] + (box.upper - box.lower)[dependencies] * rng.random(
            len(dependencies))
        expected = np.array(restricted(q)).ravel()
        got = np.array(lifted.function(_lifted_inputs(q, lifted.kinds))).ravel()
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-9 * np.abs(expected).max())
    assert motion.size == len(dependencies)


# --- polygons -----------------------------------------------------------------------------------


@pytest.mark.parametrize("lower, upper, pieces", [(-0.3, 0.4, 1), (1.0, 2.9, 2), (-np.pi, np.pi, 3),
                                                 (2.0, 2.0 + 1e-9, 1)])
def test_the_polygons_hold_their_arcs(lower, upper, pieces):
    # Every point of the arc is a convex combination of the vertices: it lies on the inner
    # side of each edge (a convex polygon around the arc, the tangents' intersections).
    points, _ = polygon_vertices(np.array([[lower]]), np.array([[upper]]), ("angle",),
                                 np.array([pieces]))
    vertices = points[0]
    assert vertices.shape == (pieces + 2, 2)
    angles = np.arctan2(vertices[:, 1], vertices[:, 0]) - lower
    order = np.argsort(np.mod(angles + 1e-9, 2 * np.pi))
    polygon = vertices[order]
    theta = np.linspace(lower, upper, 2001)
    arc = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    closed = np.concatenate([polygon, polygon[:1]])
    centre = polygon.mean(axis=0)
    for a, b in itertools.pairwise(closed):
        normal = np.array([b[1] - a[1], a[0] - b[0]])
        side = np.sign(normal @ (centre - a))
        assert np.all(side * ((arc - a) @ normal) >= -1e-12)
    assert arc_pieces(np.array([upper - lower]))[0] <= pieces


SPATIAL_ARM = """
[problem]
name = "spatial 3R for brute force"

[units]
length = "mm"
angle = "deg"

[parameters]
q1 = { value = 0, range = [-120, 120] }
q2 = { value = 10, range = [-60, 80] }
q3 = { value = 30, range = [-90, 90] }
d1 = { value = 200, tolerance = "link" }
a2 = { value = 300, tolerance = "link" }
a3 = { value = 150, tolerance = "link" }
o1 = { value = 0, tolerance = "zero" }
o2 = { value = 0, tolerance = "zero" }
o3 = { value = 0, tolerance = "zero" }
al1 = { value = 90, tolerance = "twist" }
al2 = { value = 0, tolerance = "twist" }

[tolerances.link]
kind = "continuous"
min = "0.001 mm"
max = "0.5 mm"
baseline = "0.05 mm"
cost = { model = "reciprocal", a = 0, b = 1 }

[tolerances.zero]
kind = "continuous"
min = "1 arcsec"
max = "300 arcsec"
baseline = "30 arcsec"
cost = { model = "reciprocal", a = 0, b = 1 }

[tolerances.twist]
kind = "continuous"
min = "1 arcsec"
max = "300 arcsec"
baseline = "20 arcsec"
cost = { model = "reciprocal", a = 0, b = 1 }

[chains]
arm = "dh(q1 + o1, d1, 0, al1) dh(q2 + o2, 0, a2, al2) dh(q3 + o3, 0, a3, 0) tx(40)"

[outputs]
tip = { point = "arm" }

[[requirements]]
output = "tip"
component = "norm"
limit = 1.0
[[requirements]]
output = "tip"
component = "y"
limit = 1.0
[[requirements]]
output = "tip"
component = "z"
limit = 1.0
method = "rss"
"""


def _brute_force(model, box, tolerances, targets, points) -> np.ndarray:
    """The largest error of each target over the points, over every deviation vertex."""
    jacobian = model.jacobian(box.points(points))  # (N, rows, n)
    n = jacobian.shape[2]
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=n)))  # (2^n, n)
    errors = np.einsum("prj,vj->pvr", jacobian, signs * tolerances)
    out = []
    for target in targets:
        rows = list(target.component.rows)
        if target.method == "rss":
            squares = (jacobian[:, rows, :] * tolerances) ** 2
            out.append(np.sqrt(squares.sum(axis=(1, 2))).max())
        elif target.component.is_vector:
            out.append(np.linalg.norm(errors[:, :, rows], axis=2).max())
        else:
            out.append(np.abs(errors[:, :, rows[0]]).max())
    return np.array(out)


def test_vertex_bounds_hold_against_brute_force_on_small_boxes(monkeypatch):
    from tolalloc import certification
    from tolalloc.certification import _OutputProof
    from tolalloc.measures import Target

    monkeypatch.setattr(certification, "POLYGON_AFTER_BOXES", 0)  # vertices from the start
    monkeypatch.setattr(_OutputProof, "_centred_bounds",
                        _infinite_centred_bounds)  # the vertex bounds alone

    problem = loads_problem(SPATIAL_ARM)
    model = error_model(problem)
    box = WorkspaceBox.of(problem)
    tolerances = baseline_tolerances(problem)
    targets = [Target(c, m) for c, m in ((_component(model, "norm"), "worst-case"),
                                         (_component(model, "y"), "worst-case"),
                                         (_component(model, "z"), "rss"))]
    incumbent = {t: (0.0, box.nominal_pose.copy()) for t in targets}
    proof = _OutputProof(model, box, tolerances, targets, incumbent, {}, 0.01, 1000)
    assert proof.enclosure is not None and proof.enclosure.polygons is not None
    rng = np.random.default_rng(11)
    d = len(proof.dependencies)
    lo0, hi0 = box.lower[proof.dependencies], box.upper[proof.dependencies]
    for size in (0.5, 0.1, 0.01):
        centre = lo0 + (hi0 - lo0) * rng.random((6, d))
        lower = np.maximum(lo0, centre - size * (hi0 - lo0) / 2)
        upper = np.minimum(hi0, centre + size * (hi0 - lo0) / 2)
        bounds, _, spread = proof.interval_bounds(lower, upper,
                                                  np.full(len(targets), -np.inf))
        assert spread.shape == (6, d) and np.all(spread >= 0)
        for b in range(6):
            corners = np.array(list(itertools.product(*zip(lower[b], upper[b], strict=True))))
            inside = lower[b] + (upper[b] - lower[b]) * rng.random((300, d))
            poses = np.repeat(box.nominal_pose[None, :], corners.shape[0] + 300, axis=0)
            poses[:, proof.dependencies] = np.concatenate([corners, inside])
            sampled = _brute_force(model, box, tolerances, targets, poses)
            assert np.all(bounds[b] >= sampled), (size, b, bounds[b], sampled)
            # With a level just above the value (as the branch and bound gives), the refined
            # direction grids serve it; still above the value.
            level = sampled * 1.002 + 1e-12
            refined, _, _ = proof.interval_bounds(lower[b:b + 1], upper[b:b + 1], level)
            assert np.all(refined[0] >= sampled), (size, b, refined[0], sampled)
            if size <= 0.01:  # second order: tight on small boxes
                assert np.all(refined[0] <= level), (refined[0], sampled)


def test_one_call_of_many_boxes_keeps_within_the_vertex_budget(monkeypatch):
    """A warm start bounds thousands of boxes in one call: the polygon vertices stop at the
    budget (the first boxes that fit get them, the others keep the centred bounds, here
    infinite), and a call after the budget is spent takes none."""
    from tolalloc import certification
    from tolalloc.certification import _OutputProof
    from tolalloc.measures import Target

    monkeypatch.setattr(certification, "POLYGON_AFTER_BOXES", 0)
    monkeypatch.setattr(_OutputProof, "_centred_bounds", _infinite_centred_bounds)
    problem = loads_problem(SPATIAL_ARM)
    model = error_model(problem)
    box = WorkspaceBox.of(problem)
    targets = [Target(_component(model, "norm"), "worst-case")]
    incumbent = {t: (0.0, box.nominal_pose.copy()) for t in targets}
    proof = _OutputProof(model, box, baseline_tolerances(problem), targets, incumbent, {},
                         0.01, 1000)
    polygons = proof.enclosure.polygons
    assert polygons is not None
    lo0, hi0 = box.lower[proof.dependencies], box.upper[proof.dependencies]
    lower = np.repeat(lo0[None, :], 10, axis=0)
    upper = lo0 + (hi0 - lo0) * np.linspace(0.05, 0.5, 10)[:, None]
    each = []
    for b in range(10):  # each box's vertices, bounded alone
        proof.vertices = 0
        proof.interval_bounds(lower[b:b + 1], upper[b:b + 1], np.array([-np.inf]))
        each.append(proof.vertices)
    assert all(count > 1 for count in each)
    proof.vertices = 0
    budget = int(sum(each[:3])) * len(proof.columns)
    monkeypatch.setattr(certification, "POLYGON_WORK_BUDGET", budget)
    bounds, _, _ = proof.interval_bounds(lower, upper, np.array([-np.inf]))
    taken = np.isfinite(bounds[:, 0])
    np.testing.assert_array_equal(taken, np.arange(10) < 3)
    assert proof.vertices * len(proof.columns) <= budget
    again, _, _ = proof.interval_bounds(lower, upper, np.array([-np.inf]))
    assert np.all(np.isinf(again))


def _infinite_centred_bounds(self, lower, upper, levels):
    n = lower.shape[0]
    return np.full((n, len(self.targets)), np.inf), None, np.zeros(lower.shape)


def _component(model, name):
    return next(c for c in model.components if c.output == "tip" and c.name == name)


# --- whole proofs on random chains ---------------------------------------------------------------


def _random_chain(rng: np.random.Generator, joints: int, convention: str) -> str:
    lines = ["[problem]", f'name = "random {joints}R {convention}"', "[units]",
             'length = "mm"', 'angle = "deg"', "[parameters]"]
    transforms = []
    for k in range(1, joints + 1):
        # Narrower for seven joints: their whole proofs are timed by the benchmarks.
        half = rng.uniform(8, 20) if joints > 6 else rng.uniform(15, 45)
        centre = rng.uniform(-60, 60)
        lines.append(f"q{k} = {{ value = {centre:.3f}, range = [{centre - half:.3f}, "
                     f"{centre + half:.3f}] }}")
        lines.append(f'o{k} = {{ value = 0, tolerance = "zero" }}')
        length = rng.uniform(30, 300)
        lines.append(f'a{k} = {{ value = {length:.2f}, tolerance = "link" }}')
        offset = rng.uniform(0, 150)
        twist = rng.choice([-90, 0, 90]) + rng.uniform(-5, 5)
        if convention == "dh":
            transforms.append(f"dh(q{k} + o{k}, {offset:.2f}, a{k}, {twist:.2f})")
        else:
            transforms.append(f"mdh({twist:.2f}, a{k}, q{k} + o{k}, {offset:.2f})")
    zero = rng.choice(["10 arcsec", "30 arcsec"])
    link = rng.choice(["0.005 mm", "0.02 mm"])
    lines += ["[tolerances.zero]", 'kind = "options"', f'options = {{ a = "{zero}" }}',
              'baseline = "a"', "cost = { a = 1.0 }",
              "[tolerances.link]", 'kind = "options"', f'options = {{ a = "{link}" }}',
              'baseline = "a"', "cost = { a = 1.0 }",
              "[chains]", f'arm = "{" ".join(transforms)} tx(60)"',
              "[outputs]", 'tip = { point = "arm" }',
              # A limit below every value: the proof must close in on the maximum itself.
              "[[requirements]]", 'output = "tip"', 'component = "norm"', "limit = 1e-4"]
    return "\n".join(lines) + "\n"


def _dense_maximum(model, box, tolerances, component, rng, best_pose) -> float:
    """The largest exact worst case at 10^5 uniform poses and a local refinement (random
    steps shrinking around the best ones, the proof's best pose among the starts)."""
    def values(poses):
        jacobian = model.jacobian(box.points(poses))
        return component_values(model, jacobian, tolerances, [component], "worst-case",
                                exact=True)[:, 0]

    lo, hi = box.lower, box.upper
    poses = lo + (hi - lo) * rng.random((100_000, lo.size))
    found = np.concatenate([values(poses[k:k + 20_000]) for k in range(0, 100_000, 20_000)])
    points = np.concatenate([poses[np.argsort(found)[-63:]], best_pose[None, :]])
    best = np.concatenate([found[np.argsort(found)[-63:]], values(best_pose[None, :])])
    for step in np.geomspace(0.05, 1e-4, 16):  # each start's best of 8 random steps, kept
        for _ in range(8):
            trial = np.clip(points + step * (hi - lo) * rng.normal(size=points.shape), lo, hi)
            got = values(trial)
            better = got > best
            points[better], best[better] = trial[better], got[better]
    return float(max(found.max(), best.max()))


@pytest.mark.parametrize("seed, joints, convention", [(1, 6, "dh"), (2, 6, "mdh"),
                                                      (3, 7, "mdh"), (4, 7, "dh")])
def test_proofs_on_random_chains_hold_against_dense_sampling(seed, joints, convention):
    rng = np.random.default_rng(seed)
    problem = loads_problem(_random_chain(rng, joints, convention))
    model = error_model(problem)
    box = WorkspaceBox.of(problem)
    tolerances = baseline_tolerances(problem)
    result = analyze(problem, tolerances, model=model)
    line = next(r for r in result.results if r.requirement is not None)
    assert line.proof is not None and line.proof.method == "branch and bound"
    dense = _dense_maximum(model, box, tolerances, line.component, rng,
                           np.asarray(line.at, dtype=float))
    assert line.bound >= dense * (1 - 1e-12)
    assert line.bound >= line.worst_case
    largest = max(dense, line.worst_case)
    assert converged(line.bound, line.worst_case, line.limit)  # these ranges are proven
    assert line.bound - largest <= RELATIVE_TOLERANCE * largest * (1 + 1e-9), (
        line.bound, largest)


def test_the_pads_hold_the_exact_vertices_of_wide_sub_arcs():
    # A sub-arc near pi puts its tangent vertex far out (sec h ~ 100): the pad must grow with
    # it. Reference: the vertices in extended precision (numpy longdouble, 64-bit mantissa).
    if np.finfo(np.longdouble).eps > 1e-18:
        pytest.skip("no extended precision on this platform")
    lower, upper = -1.3, -1.3 + 0.99 * np.pi
    points, pads = polygon_vertices(np.array([[lower]]), np.array([[upper]]), ("angle",),
                                    np.array([1]))
    lo, hi = np.longdouble(lower), np.longdouble(upper)
    half = (hi - lo) / 2
    middle = lo + half
    exact = np.array([[np.cos(lo), np.sin(lo)], [np.cos(hi), np.sin(hi)],
                      [np.cos(middle) / np.cos(half), np.sin(middle) / np.cos(half)]])
    assert 1 / np.cos(half) > 60
    assert np.all(np.abs(points[0].astype(np.longdouble) - exact) <= pads[0])
    # The pad of the far vertex is far above its rounding error, and grew with it.
    assert pads[0][2, 0] > 60 * pads[0][0, 0]


# --- threads ---------------------------------------------------------------------------------


@pytest.mark.parametrize(("given", "expected"), [("3", 3), ("1", 1), ("0", None), ("two", None),
                                                 ("", None), ("-2", None)])
def test_the_proof_threads_follow_the_environment(monkeypatch, given, expected):
    from tolalloc import certification

    monkeypatch.setenv("TOLALLOC_THREADS", given)
    default = max(1, min(certification.POLYGON_THREADS, len(os.sched_getaffinity(0))))
    assert certification.proof_threads() == (expected or default)


def test_vertex_bounds_in_threads_equal_those_in_one(monkeypatch):
    """The chunks of vertex combinations are independent: bounded in one thread or four, the
    bounds agree to the last bit."""
    from tolalloc import certification
    from tolalloc.certification import _OutputProof
    from tolalloc.measures import Target

    monkeypatch.setattr(certification, "POLYGON_AFTER_BOXES", 0)
    monkeypatch.setattr("tolalloc.proof.polygons.CHUNK_ELEMENTS", 20_000)  # many chunks
    monkeypatch.setattr(_OutputProof, "_centred_bounds", _infinite_centred_bounds)
    problem = loads_problem(SPATIAL_ARM)
    model = error_model(problem)
    box = WorkspaceBox.of(problem)
    targets = [Target(c, m) for c, m in ((_component(model, "norm"), "worst-case"),
                                         (_component(model, "y"), "worst-case"),
                                         (_component(model, "z"), "rss"))]
    incumbent = {t: (0.0, box.nominal_pose.copy()) for t in targets}
    proof = _OutputProof(model, box, baseline_tolerances(problem), targets, incumbent, {},
                         0.01, 1000)
    rng = np.random.default_rng(5)
    lo0, hi0 = box.lower[proof.dependencies], box.upper[proof.dependencies]
    lower = lo0 + (hi0 - lo0) * 0.5 * rng.random((40, lo0.size))
    upper = lower + (hi0 - lo0) * 0.3
    found = []
    for threads in ("1", "4"):
        monkeypatch.setenv("TOLALLOC_THREADS", threads)
        monkeypatch.setattr(certification, "_WORKERS", [])
        proof.vertices = 0
        found.append(proof.interval_bounds(lower, upper, np.full(3, -np.inf))[0])
        assert certification._workers()._max_workers == int(threads)
    assert np.all(np.isfinite(found[0]))
    np.testing.assert_array_equal(found[0], found[1])


def test_polished_incumbents_are_attained_where_they_are_reported(monkeypatch):
    """The pattern search from a batch's best midpoints (_OutputProof.polish) only runs once
    the search bounds polygon vertices, and every value it reports is the error model's own
    value at its point (so it may raise the incumbent and show a violation)."""
    from tolalloc.certification import _OutputProof
    from tolalloc.measures import Target

    problem = loads_problem(SPATIAL_ARM)
    model = error_model(problem)
    box = WorkspaceBox.of(problem)
    targets = [Target(_component(model, "norm"), "worst-case"),
               Target(_component(model, "y"), "worst-case")]
    incumbent = {t: (0.0, box.nominal_pose.copy()) for t in targets}
    proof = _OutputProof(model, box, baseline_tolerances(problem), targets, incumbent, {},
                         0.01, 1000)
    rng = np.random.default_rng(2)
    lo0, hi0 = box.lower[proof.dependencies], box.upper[proof.dependencies]
    points = lo0 + (hi0 - lo0) * rng.random((50, lo0.size))
    values = proof.point_values(points)
    assert proof.polish(points, values) is None  # no vertices yet: an easy proof
    proof.vertices = 1
    found = proof.polish(points, values)
    assert found is not None
    polished_points, polished_values = found
    assert np.all(polished_values >= values.max(axis=0))
    np.testing.assert_array_equal(polished_values,
                                  np.diag(proof.point_values(polished_points)))
    assert np.all((polished_points >= lo0) & (polished_points <= hi0))
