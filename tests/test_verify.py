"""Nonlinear Monte Carlo verification (tolalloc.verify) and the `verify` command.

Independent references, one per test group:

- a mechanism of pure translations, whose errors are exactly linear in the deviations
  (nonlinear == first order to round-off);
- Taylor's theorem: for smooth kinematics the gap between the actual error and the first-order
  prediction is O(t^2), so halving the tolerances quarters it (log-log slope 2);
- closed-form planar kinematics written here (x = (l + dl) cos(q + dq), ...) for the actual error
  at the linear worst-case vertex;
- scipy.spatial.transform.Rotation (rotation vectors) and scipy.linalg.expm / logm (matrix
  exponential and logarithm of twists) for the SO(3) and SE(3) logarithms;
- the Wilson score interval's textbook value for 8 successes in 10 trials (0.4902, 0.9433);
- the documented exit codes (docs/reference.md, "Exit codes": 0 success, 2 invalid input, 4 a check
  failed).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from tolalloc.cli import app
from tolalloc.documents import (
    poses_from_allocation,
    tolerances_from_allocation,
    worst_poses_from_allocation,
)
from tolalloc.errormodel import WorkspaceBox, error_model
from tolalloc.errors import ProblemError
from tolalloc.problem import load_problem, loads_problem
from tolalloc.verify import se3_exp, se3_log, so3_exp, so3_log, verify, wilson_interval

DEG = math.pi / 180.0

LINEAR = """
[units]
length = "mm"
angle = "deg"
[parameters]
a = { value = 10, range = [0, 50], tolerance = 0.02 }
b = { value = 20, tolerance = 0.05 }
c = { value = -5, range = [-10, 10], tolerance = 0.01 }
[chains]
P = "tx(a) ty(b) tz(c) tx(2*b - a)"
Q = "ty(3*c) tz(a)"
[outputs]
tip = { point = "P" }
gap = { distance = ["P", "Q"] }
[[requirements]]
output = "tip"
limit = 0.2
"""

ROTATIONAL = """
[units]
length = "mm"
angle = "deg"
[parameters]
q = { value = 30, range = [0, 90], tolerance = 0.2 }
l = { value = 100, tolerance = 0.05 }
p = { value = 10, range = [-30, 30], tolerance = 0.3 }
m = { value = 40, tolerance = 0.04 }
[chains]
A = "rz(q) tx(l)"
B = "A ry(p) tx(m)"
C = "ty(m)"
[outputs]
tip = { point = "A" }
end = { point = "B" }
fr = { frame = "B" }
tw = { twist = "B" }
ln = { line = ["A", "B"] }
ds = { distance = ["A", "C"] }
[[requirements]]
output = "tip"
limit = 1.0
[[requirements]]
output = "end"
component = "norm"
limit = 1.0
[[requirements]]
output = "fr"
limit = 1.0
[[requirements]]
output = "tw"
limit = 1.0
[[requirements]]
output = "ln"
limit = 1.0
[[requirements]]
output = "ds"
limit = 1.0
[[requirements]]
output = "end"
component = "norm"
method = "rss"
limit = 0.2
"""

UNDER_TOLERANCED = """
[units]
length = "mm"
angle = "deg"
[parameters]
q = { value = 30, range = [0, 90], tolerance = 0.5 }
l = { value = 100, tolerance = 0.2 }
[chains]
A = "rz(q) tx(l)"
[outputs]
tip = { point = "A" }
[[requirements]]
output = "tip"
component = "norm"
limit = 0.05
"""


def invoke(*arguments: str):
    return CliRunner().invoke(app, [str(a) for a in arguments])


def json_of(result) -> dict:
    return json.loads(result.stdout)


def by_label(document: dict) -> dict[tuple[str, str, str], dict]:
    return {(r["output"], r["component"], r["method"]): r for r in document["requirements"]}


@pytest.fixture(scope="module")
def rotational():
    return loads_problem(ROTATIONAL)


@pytest.fixture(scope="module")
def rotational_analysis(rotational):
    from tolalloc.analysis import analyze

    return analyze(rotational, certify=False)


# ----------------------------------------------------------------------------- linear problem


def test_pure_translations_are_exactly_linear():
    """Translations only: the actual error IS the first-order error (to round-off)."""
    problem = loads_problem(LINEAR)
    result = verify(problem, samples=20_000, seed=3, distribution="uniform")
    for check in result.requirements:
        assert check.max_difference <= 1e-12, check.component.label
        assert abs(check.max_nonlinear - check.max_linear) <= 1e-12
        assert check.vertex is not None
        assert abs(check.vertex.nonlinear - check.vertex.linear) <= 1e-12
    # The tip moves by (da + 2 db - da, db, dc) = (2 db, db, dc): its norm is at most
    # sqrt(5 * 0.05^2 + 0.01^2), reached at a vertex.
    norm = next(c for c in result.requirements if c.component.name == "norm")
    assert norm.vertex.nonlinear == pytest.approx(math.sqrt(5 * 0.05**2 + 0.01**2), rel=1e-12)
    assert norm.max_nonlinear <= norm.vertex.nonlinear * (1 + 1e-12)
    vertices = verify(problem, samples=2_000, seed=3, distribution="vertices")
    norm = next(c for c in vertices.requirements if c.component.name == "norm")
    assert norm.max_nonlinear == pytest.approx(math.sqrt(5 * 0.05**2 + 0.01**2), rel=1e-12)


# ----------------------------------------------------------------------------- rotational


def test_difference_shrinks_quadratically(rotational, rotational_analysis):
    """max |actual - linear| = O(t^2): ratio ~4 per halving, log-log slope ~2, every kind."""
    base = np.array([p.tolerance.baseline for p in rotational.toleranced_parameters])
    scales = np.array([1.0, 0.5, 0.25, 0.125])
    differences = []
    for scale in scales:
        result = verify(rotational, base * scale, samples=20_000, seed=11,
                        worst_poses=[r.at for r in rotational_analysis.results
                                     if r.requirement is not None])
        differences.append([c.max_difference for c in result.requirements])
    differences = np.array(differences)  # (scales, requirements)
    labels = [c.component.label for c in result.requirements]
    slopes = {}
    for k, label in enumerate(labels):
        column = differences[:, k]
        if label == "tip.z":  # planar: exactly zero
            assert np.all(column <= 1e-15)
            continue
        assert np.all(column > 0), label
        slopes[label] = np.polyfit(np.log(scales), np.log(column), 1)[0]
        # At least second order everywhere. Here the second-order rotation term (1/2) dq dp
        # (z x y) lies along x: the frame's rz and, being perpendicular to the first-order
        # rotation about z and y, its angle converge at third order.
        assert slopes[label] > 1.92, (label, slopes[label])
        if abs(slopes[label] - 2) < 0.5:
            ratios = column[:-1] / column[1:]
            assert np.all((ratios > 3.6) & (ratios < 4.4)), (label, ratios)
            assert slopes[label] == pytest.approx(2.0, abs=0.08), label
    quadratic = {label for label, slope in slopes.items() if abs(slope - 2) < 0.08}
    for label in ("tip.x", "tip.y", "tip.norm", "end.norm", "fr.rx", "tw.dx", "tw.rx",
                  "ln.angle", "ds.d"):
        assert label in quadratic, (label, {k: round(float(v), 3) for k, v in slopes.items()})


def test_vertex_check_against_closed_form(rotational, rotational_analysis):
    """The actual tip error at the linear worst-case vertex, from the planar closed form."""
    tolerances = np.array([p.tolerance.baseline for p in rotational.toleranced_parameters])
    result = verify(rotational, tolerances, samples=2_000, seed=0,
                    analysis=rotational_analysis)
    names = [p.name for p in rotational.toleranced_parameters]
    t = dict(zip(names, tolerances, strict=True))
    motion = [p.name for p in rotational.motion_parameters]
    for check in result.requirements:
        if check.requirement.output != "tip":
            continue
        assert check.vertex.source == "analyze"
        pose = dict(zip(motion, check.vertex.at, strict=True))
        s = dict(zip(names, check.vertex.signs, strict=True))
        q, length = pose["q"], 100.0
        dq, dl = s["q"] * t["q"], s["l"] * t["l"]
        error = np.array([(length + dl) * math.cos(q + dq) - length * math.cos(q),
                          (length + dl) * math.sin(q + dq) - length * math.sin(q), 0.0])
        value = {"x": abs(error[0]), "y": abs(error[1]), "z": 0.0,
                 "norm": float(np.linalg.norm(error))}[check.component.name]
        assert check.vertex.nonlinear == pytest.approx(value, rel=1e-10, abs=1e-15)
        # The linear value there is analyze's worst case.
        line = next(r for r in rotational_analysis.results if r.requirement == check.index)
        assert check.vertex.linear == pytest.approx(line.worst_case, rel=1e-9, abs=1e-15)


def test_fraction_interval(rotational, rotational_analysis):
    """The 95 % interval contains the fraction and lies in [0, 1]; rss requirements get one."""
    tolerances = np.array([p.tolerance.baseline for p in rotational.toleranced_parameters])
    poses = [r.at for r in rotational_analysis.results if r.requirement is not None]
    for distribution in ("uniform", "normal"):
        document = verify(rotational, tolerances * 3, samples=5_000, seed=2,
                          distribution=distribution, worst_poses=poses).to_dict()
        for line in document["requirements"]:
            low, high = line["fraction_ci95"]
            assert 0.0 <= low <= line["fraction_within"] <= high <= 1.0
        rss = by_label(document)[("end", "norm", "rss")]
        assert 0.0 < rss["fraction_within"] < 1.0  # rss limits are exceeded by some samples
        assert rss["ok"] is False and document["ok"] is False
    vertices = verify(rotational, tolerances, samples=500, seed=2, distribution="vertices",
                      worst_poses=poses)
    assert all(line["fraction_ci95"] is None for line in vertices.to_dict()["requirements"])


def test_wilson_interval():
    low, high = wilson_interval(8, 10)
    assert low == pytest.approx(0.4902, abs=1e-4)
    assert high == pytest.approx(0.9433, abs=1e-4)
    assert wilson_interval(0, 50)[0] == 0.0 and wilson_interval(50, 50)[1] == 1.0
    for k, n in ((0, 1), (1, 1), (3, 7), (999_999, 1_000_000)):
        low, high = wilson_interval(k, n)
        assert 0.0 <= low <= k / n <= high <= 1.0


# ----------------------------------------------------------------------------- Lie groups


def _random_rotvecs(rng: np.random.Generator, count: int) -> np.ndarray:
    axes = rng.normal(size=(count, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([
        rng.uniform(0, math.pi, count - 8),
        [0.0, 1e-12, 1e-7, 1e-3, math.pi - 1e-3, math.pi - 1e-7, math.pi - 1e-10, 2.5],
    ])
    return axes * angles[:, None]


def test_so3_log_against_scipy():
    rng = np.random.default_rng(5)
    w = _random_rotvecs(rng, 400)
    matrices = Rotation.from_rotvec(w).as_matrix()
    assert np.allclose(so3_exp(w), matrices, atol=1e-14)
    log = so3_log(matrices)
    reference = Rotation.from_matrix(matrices).as_rotvec()
    # Near pi the two logarithms (w and w - 2 pi w/|w|) are both valid; compare rotations then.
    far = np.linalg.norm(w, axis=1) < math.pi - 1e-6
    assert np.allclose(log[far], reference[far], atol=1e-12, rtol=1e-12)
    assert np.allclose(log[far], w[far], atol=1e-12, rtol=1e-12)
    assert np.allclose(so3_exp(log), matrices, atol=1e-12)
    assert np.all(np.linalg.norm(log, axis=1) <= math.pi + 1e-12)
    # Tiny rotations keep full relative accuracy.
    small = np.array([[1e-9, -2e-9, 3e-9]])
    assert np.allclose(so3_log(so3_exp(small)), small, rtol=1e-12, atol=0)


def test_se3_log_exp_round_trip_and_matrix_functions():
    rng = np.random.default_rng(6)
    w = _random_rotvecs(rng, 200)
    rho = rng.normal(scale=50.0, size=(200, 3))
    xi = np.concatenate([rho, w], axis=1)
    transforms = se3_exp(xi)
    far = np.linalg.norm(w, axis=1) < math.pi - 1e-6
    assert np.allclose(se3_log(transforms)[far], xi[far], atol=1e-9, rtol=1e-10)
    assert np.allclose(se3_exp(se3_log(transforms)), transforms, atol=1e-10)
    for k in [*range(0, 200, 25), 193, 195]:  # incl. 1e-7 and 1e-3 rad
        twist = np.zeros((4, 4))
        twist[:3, :3] = np.array([[0, -w[k, 2], w[k, 1]], [w[k, 2], 0, -w[k, 0]],
                                  [-w[k, 1], w[k, 0], 0]])
        twist[:3, 3] = rho[k]
        assert np.allclose(transforms[k], scipy.linalg.expm(twist), atol=1e-10)
        if far[k] and np.linalg.norm(w[k]) < 3.0:
            logm = np.real(scipy.linalg.logm(transforms[k]))
            assert np.allclose(se3_log(transforms[k])[:3], logm[:3, 3], atol=1e-8)
            assert np.allclose(se3_log(transforms[k])[3:], [logm[2, 1], logm[0, 2], logm[1, 0]],
                               atol=1e-10)


# ----------------------------------------------------------------------------- reproducibility


def test_same_seed_same_json_and_chunking(rotational):
    tolerances = np.array([p.tolerance.baseline for p in rotational.toleranced_parameters])
    lower = WorkspaceBox.of(rotational).lower
    poses = [lower] * len(rotational.requirements)
    runs = [json.dumps(verify(rotational, tolerances, samples=70_000, seed=7,
                              worst_poses=poses, chunk=chunk).to_dict())
            for chunk in (65_536, 65_536, 10_000)]
    assert runs[0] == runs[1] == runs[2]
    other = json.dumps(verify(rotational, tolerances, samples=70_000, seed=8,
                              worst_poses=poses).to_dict())
    assert other != runs[0]
    normal = json.dumps(verify(rotational, tolerances, samples=70_000, seed=7,
                               distribution="normal", worst_poses=poses).to_dict())
    assert normal != runs[0]


def test_flagship_reproducible_and_close_to_linear():
    """Built-in problem, baseline, given worst-case poses: near-linear, reproducible."""
    problem = load_problem()
    box = WorkspaceBox.of(problem)
    lower, upper = box.lower, box.upper
    poses = [(lower + upper) / 2] * len(problem.requirements)
    first = verify(problem, samples=50_000, seed=1, worst_poses=poses)
    second = verify(problem, samples=50_000, seed=1, worst_poses=poses)
    assert json.dumps(first.to_dict()) == json.dumps(second.to_dict())
    document = first.to_dict()
    assert document["samples"] == 50_000 and document["seed"] == 1
    for line in document["requirements"]:
        assert line["max_difference"] <= 1e-3 * line["max_linear"]
        assert line["max_nonlinear"] <= line["limit"] or not line["ok"]


# ----------------------------------------------------------------------------- allocation files


def test_tolerances_from_allocation_errors():
    problem = load_problem()
    names = [p.name for p in problem.toleranced_parameters]
    good = {"status": "optimal",
            "parameters": {n: {"choice": None, "tolerance": 0.01, "cost": 1.0} for n in names},
            "requirements": [{"output": "entry", "component": "x", "method": "worst-case",
                              "at": {p.name: 0.0 for p in problem.motion_parameters}}]}
    tolerances = tolerances_from_allocation(problem, good)
    assert tolerances[names.index("g1")] == pytest.approx(0.01 * DEG)
    assert tolerances[names.index("la")] == pytest.approx(0.01)
    assert poses_from_allocation(problem, good).shape == (1, len(problem.motion_parameters))
    assert worst_poses_from_allocation(problem, good)[0] is not None
    missing = json.loads(json.dumps(good))
    del missing["parameters"]["lc"]
    with pytest.raises(ProblemError, match="no tolerance for 'lc'"):
        tolerances_from_allocation(problem, missing)
    unknown = json.loads(json.dumps(good))
    unknown["parameters"]["sleve"] = {"tolerance": 0.1}
    with pytest.raises(ProblemError, match="sleve"):
        tolerances_from_allocation(problem, unknown)
    with pytest.raises(ProblemError, match="parameters"):
        tolerances_from_allocation(problem, {"tolerances": {}, "results": []})  # analyze JSON
    bad_pose = json.loads(json.dumps(good))
    bad_pose["requirements"][0]["at"] = {"x1": 3.0}
    with pytest.raises(ProblemError, match="motion variable"):
        poses_from_allocation(problem, bad_pose)


# ----------------------------------------------------------------------------- CLI


def test_cli_baseline_of_builtin_problem():
    """The built-in baseline violates exit.norm (its linear worst case is above 0.06 mm)."""
    result = invoke("verify", "--samples", "20000", "--json")
    assert result.exit_code == 4, result.output
    document = json_of(result)
    assert document["samples"] == 20_000 and document["distribution"] == "uniform"
    lines = by_label(document)
    assert set(lines) == {("entry", c, "worst-case") for c in ("x", "y", "z", "norm")} | {
        ("exit", "norm", "worst-case"), ("axis", "angle", "worst-case")}
    assert lines[("exit", "norm", "worst-case")]["ok"] is False
    assert lines[("entry", "norm", "worst-case")]["ok"] is True
    for line in document["requirements"]:
        for key in ("limit", "max_nonlinear", "max_linear", "max_difference",
                    "fraction_within", "fraction_ci95", "vertex_check", "ok"):
            assert key in line
        assert line["vertex_check"]["source"] == "analyze"


def test_cli_under_toleranced_file_exits_4(tmp_path: Path):
    path = tmp_path / "loose.toml"
    path.write_text(UNDER_TOLERANCED, encoding="utf-8")
    result = invoke("verify", path, "--samples", "3000")
    assert result.exit_code == 4, result.output
    assert "Traceback" not in result.output
    assert "NO" in result.stdout
    result = invoke("verify", path, "--samples", "3000", "--json")
    assert result.exit_code == 4
    assert json_of(result)["ok"] is False


def test_cli_bad_input_exits_2(tmp_path: Path):
    result = invoke("verify", "--allocation", tmp_path / "missing.json")
    assert result.exit_code == 2, result.output
    assert "missing.json" in result.output and "Traceback" not in result.output
    bad = tmp_path / "bad.json"
    bad.write_text("{not json", encoding="utf-8")
    assert invoke("verify", "--allocation", bad).exit_code == 2
    path = tmp_path / "loose.toml"
    path.write_text(UNDER_TOLERANCED, encoding="utf-8")
    result = invoke("verify", path, "--distribution", "gauss")
    assert result.exit_code == 2 and "distribution" in result.output
    assert invoke("verify", path, "--samples", "0").exit_code == 2


def test_cli_verify_allocation_document(tmp_path: Path):
    """An allocation document (tightest tolerances, their analyze worst cases) passes, exit 0.

    Its tolerances and worst-case poses are used as given: no workspace search.
    """
    from tolalloc.analysis import analyze, pose_dict

    problem = load_problem()
    units = problem.units
    tolerances = np.array([spec.tightest for spec in problem.tolerance_specs])
    analysis = analyze(problem, tolerances, certify=False)
    document = {
        "problem": problem.name, "status": "optimal",
        "parameters": {p.name: {"choice": None, "tolerance": units.from_internal(float(t),
                                                                                 p.quantity),
                                "cost": 1.0}
                       for p, t in zip(problem.toleranced_parameters, tolerances, strict=True)},
        "requirements": [{"output": r.component.output, "component": r.component.name,
                          "method": r.method, "at": pose_dict(problem, r.at),
                          "worst_case": units.from_internal(r.worst_case, r.component.quantity)}
                         for r in analysis.results if r.requirement is not None],
    }
    path = tmp_path / "allocation.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    result = invoke("verify", "--allocation", path, "--samples", "20000", "--json")
    assert result.exit_code == 0, result.output
    verified = json_of(result)
    assert verified["ok"] is True
    for line, given in zip(verified["requirements"], document["requirements"], strict=True):
        assert line["vertex_check"]["source"] == "allocation"
        assert line["vertex_check"]["at"] == pytest.approx(given["at"])
        assert line["vertex_check"]["linear"] == pytest.approx(given["worst_case"], rel=1e-9)
        assert line["max_linear"] <= given["worst_case"] * (1 + 1e-9)
    broken = json.loads(json.dumps(document))
    del broken["parameters"]["lb"]
    path.write_text(json.dumps(broken), encoding="utf-8")
    result = invoke("verify", "--allocation", path)
    assert result.exit_code == 2 and "'lb'" in result.output


def test_cli_verify_allocation_of_flagship(tmp_path: Path, flagship, flagship_allocation):
    """`verify --allocation` of the flagship's least-cost allocation: every sample holds."""
    problem, allocation = flagship, flagship_allocation
    document = allocation.to_dict()
    path = tmp_path / "allocation.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    result = invoke("verify", "--allocation", path, "--samples", "30000", "--json")
    assert result.exit_code == 0, result.output
    verified = json_of(result)
    assert verified["ok"] is True
    for name, value in verified["tolerances"].items():
        assert value == pytest.approx(document["parameters"][name]["tolerance"], rel=1e-12)
    allocated = {(r["output"], r["component"], r["method"]): r
                 for r in document["requirements"]}
    for key, line in by_label(verified).items():
        vertex = line["vertex_check"]
        assert vertex["source"] == "allocation"
        assert vertex["linear"] == pytest.approx(allocated[key]["worst_case"], rel=1e-6)
        assert vertex["linear"] <= line["limit"] * (1 + 1e-6)
        assert vertex["nonlinear"] == pytest.approx(vertex["linear"], rel=1e-3)
        assert line["max_nonlinear"] <= line["limit"]
        assert line["fraction_within"] == 1.0
    model = error_model(problem)
    assert model.n_toleranced == len(verified["tolerances"])
