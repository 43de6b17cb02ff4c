"""`allocate` on whole problem files: the exchange over the workspace, certification, exit 3.

The programme itself (closed forms, brute force, processes) is tested in test_optimise.py;
here the references are independent dense evaluations of the workspace and closed forms of
problems built so that the workspace maximum is known.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tolalloc.allocation import allocate
from tolalloc.cli import app
from tolalloc.errormodel import WorkspaceBox, error_model
from tolalloc.errors import InfeasibleError
from tolalloc.measures import component_values
from tolalloc.problem import loads_problem

ROOT = Path(__file__).resolve().parents[1]
FEMORAL = (ROOT / "problems" / "femoral_neck.toml").read_text()


@pytest.fixture(scope="module")
def femoral_allocation(flagship, flagship_allocation):
    return flagship, flagship_allocation


def dense_maxima(problem, tolerances, count=200_000, seed=7):
    """Largest error of each requirement at many random poses (independent of the search)."""
    model = error_model(problem)
    box = WorkspaceBox.of(problem)
    lower, upper = box.lower, box.upper
    rng = np.random.default_rng(seed)
    poses = lower + rng.random((count, len(lower))) * (upper - lower)
    # Add the box corners: extremes of these mechanisms often sit on the boundary.
    corners = np.array(np.meshgrid(*zip(lower, upper, strict=True))).reshape(len(lower), -1).T
    poses = np.vstack([poses, corners])
    jacobian = model.jacobian(box.points(poses))
    out = []
    for requirement in problem.requirements:
        component = model.component(requirement.output, requirement.component)
        values = component_values(model, jacobian, tolerances, [component], requirement.method)
        out.append(float(values.max()))
    return np.array(out)


def test_femoral_allocation_holds_on_dense_independent_sample(femoral_allocation):
    """Reference: 200,000 random poses plus every corner of the workspace box, exact errors."""
    problem, result = femoral_allocation
    limits = np.array([r.limit for r in problem.requirements])
    dense = dense_maxima(problem, result.tolerances)
    assert np.all(dense <= limits * (1 + 1e-9)), (dense, limits)
    # The reported worst cases are at least what dense sampling finds, and the bounds above.
    worst = np.array([o.result.worst_case for o in result.requirements])
    bounds = np.array([o.result.bound for o in result.requirements])
    assert np.all(worst >= dense * (1 - 1e-9))
    assert np.all(bounds >= worst)
    assert result.certified


def test_femoral_allocation_is_cheaper_than_every_feasible_baseline():
    """With a looser exit limit the paper's baseline is feasible; the optimum cannot cost more."""
    text = FEMORAL.replace('component = "norm"\nlimit = 0.06', 'component = "norm"\nlimit = 0.08')
    problem = loads_problem(text)
    result = allocate(problem)
    assert result.baseline_feasible is True
    assert result.baseline_cost is not None
    assert result.total_cost <= result.baseline_cost + 1e-12


def test_femoral_allocation_choices_are_catalogue_options(femoral_allocation):
    """Every chosen tolerance is one of the parameter's options (ISO 286 / ISO 492 values)."""
    problem, result = femoral_allocation
    for parameter, t, choice in zip(problem.toleranced_parameters, result.tolerances,
                                    result.choices, strict=True):
        options = {o.name: o.tolerance for o in parameter.tolerance.options}
        assert choice in options
        assert t == pytest.approx(options[choice], rel=1e-12)
    total = sum(o.cost for p, c in zip(problem.toleranced_parameters, result.choices,
                                       strict=True) for o in p.tolerance.options if o.name == c)
    assert result.total_cost == pytest.approx(total, rel=1e-12)


CONTINUOUS = """
[problem]
name = "two lead screws in series"
[parameters]
a = { value = 100, tolerance = "screw_a" }
b = { value = 50, tolerance = "screw_b" }
q = { value = 0, range = [-60, 60] }
[tolerances.screw_a]
kind = "continuous"
min = 0.001
max = 1
cost = { model = "reciprocal", a = 0, b = 2.0 }
[tolerances.screw_b]
kind = "continuous"
min = 0.001
max = 1
cost = { model = "reciprocal", a = 0, b = 0.5 }
[chains]
tip = "rz(q) tx(a) tx(b)"
[outputs]
tip = { point = "tip" }
[[requirements]]
output = "tip"
component = "x"
limit = 0.03
[workspace]
grid = 4
"""


def test_continuous_reciprocal_allocation_matches_lagrange_over_the_workspace():
    """Closed form: x error = |cos q| (t_a + t_b), worst at q = 0 (between the grid nodes of
    grid = 4 over [-60, 60]); min sum b_i/t_i s.t. t_a + t_b <= L gives
    t_i = L sqrt(b_i) / sum_k sqrt(b_k) (Lagrange)."""
    problem = loads_problem(CONTINUOUS)
    result = allocate(problem)
    limit, b = 0.03, np.array([2.0, 0.5])
    expected = limit * np.sqrt(b) / np.sqrt(b).sum()
    assert result.tolerances == pytest.approx(expected, rel=1e-6)
    assert result.total_cost == pytest.approx(np.sum(b / expected), rel=1e-6)
    # Marginal cost: d(cost*)/dL = (sum sqrt(b))^2 / L^2 (the optimum is (sum sqrt b)^2 / L).
    marginal = result.requirements[0].marginal_cost
    assert marginal == pytest.approx(np.sqrt(b).sum() ** 2 / limit**2, rel=1e-5)
    assert result.requirements[0].result.worst_case == pytest.approx(limit, rel=1e-8)
    assert result.requirements[0].binding
    # No baselines: nothing to compare with, allocated all the same.
    assert result.baseline_cost is None and result.baseline_feasible is None


def test_infeasible_problem_exits_3_with_the_least_reachable_error(tmp_path):
    """entry limited to 1 um: even IT4 lead screws (14 um each) and class-2 bearings miss it.
    Reference for the least error: the tightest options' worst case of entry.z at b1 = 0 is
    t_la = IT4 at 200 mm = 14 um (the only parameter moving z there)."""
    text = FEMORAL.replace('output = "entry"        # every component of entry: x, y, z, norm\n'
                           'limit = 0.05', 'output = "entry"\nlimit = 0.001')
    path = tmp_path / "tight.toml"
    path.write_text(text)
    with pytest.raises(InfeasibleError) as caught:
        allocate(loads_problem(text))
    diagnosis = {f"{d['output']}.{d['component']}": d for d in caught.value.diagnosis}
    assert "entry.z" in diagnosis
    z = diagnosis["entry.z"]
    assert z["least_error"] >= 0.014 - 1e-12
    assert z["limit"] == pytest.approx(0.001)
    assert z["dominant"][0][0] == "la"
    result = CliRunner().invoke(app, ["allocate", str(path)])
    assert result.exit_code == 3, result.output
    assert "least reachable" in result.output
    assert "entry.z" in result.output
    assert "Traceback" not in result.output


def test_allocate_json_has_the_documented_keys():
    """The JSON keys of `allocate --json` (docs/reference.md, "JSON output"); certified true
    only with every bound within its limit."""
    result = CliRunner().invoke(app, ["allocate", "--json"])
    assert result.exit_code == 0, result.output
    document = json.loads(result.output)
    for key in ("status", "mode", "total_cost", "baseline_cost", "baseline_feasible",
                "parameters", "requirements", "certified"):
        assert key in document
    assert document["status"] == "optimal"
    for entry in document["parameters"].values():
        assert set(entry) >= {"choice", "tolerance", "cost"}
    for line in document["requirements"]:
        assert set(line) >= {"output", "component", "method", "limit", "worst_case", "bound",
                             "at", "binding", "marginal_cost"}
        if document["certified"]:
            assert line["bound"] <= line["limit"] * (1 + 1e-9)
    # The file's units: the joint tolerances are degrees (class "normal" at bore 15 mm, span
    # 30 mm: Kia 10 um / 30 mm = 3.33e-4 rad = 0.0191 deg).
    g1 = document["parameters"]["g1"]
    if g1["choice"] == "normal":
        assert g1["tolerance"] == pytest.approx(math.degrees(10e-3 / 30), rel=1e-12)


def test_relaxed_mode_is_a_lower_bound_of_exact(femoral_allocation):
    """The relaxation's optimum is at most the exact optimum, and the bound that exact mode
    reports (the relaxation on its own active cuts) is at most the relaxation's optimum over
    the whole workspace: a relaxation on fewer constraints can only be cheaper."""
    problem, exact = femoral_allocation
    relaxed = allocate(problem, mode="relaxed", certify=False)
    assert relaxed.total_cost <= exact.total_cost * (1 + 1e-9)
    assert exact.relaxed_cost <= relaxed.total_cost * (1 + 1e-9)
    assert exact.gap == pytest.approx(exact.total_cost - exact.relaxed_cost)


def test_rss_requirement_is_allocated_as_a_cone():
    """rss with reciprocal costs: t_i proportional to (b_i / s_i^2)^(1/3), scaled to the limit
    (closed form of min sum b_i/t_i s.t. sum s_i^2 t_i^2 <= L^2); here s = (1, 1) at q = 0."""
    text = CONTINUOUS.replace('limit = 0.03', 'limit = 0.03\nmethod = "rss"')
    result = allocate(loads_problem(text))
    b = np.array([2.0, 0.5])
    shape = b ** (1 / 3)
    expected = 0.03 * shape / np.sqrt(np.sum(shape**2))
    assert result.tolerances == pytest.approx(expected, rel=1e-6)
