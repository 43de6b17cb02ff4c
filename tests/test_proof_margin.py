"""The proof margin of ``allocate``: where a continuous class makes a requirement's worst case
equal its limit, the allocation is held a documented share below the limit so that the proof
can certify it, at a cost within that share of the optimum.

Reference for the cost figure: every cost here is ``b / t`` (the reciprocal model without a
constant), so holding every binding limit at ``(1 - m)`` times itself scales the optimal
tolerances by ``(1 - m)`` and the optimal cost by exactly ``1 / (1 - m)`` (homogeneity of the
programme); the margin may cost no more than that.
"""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from tolalloc.allocation import MAX_PROOF_MARGIN, PROOF_MARGIN, allocate
from tolalloc.cli import app
from tolalloc.problem import loads_problem

PLANAR_ARM = """
[problem]
name = "planar 3R, continuous classes"

[units]
length = "mm"
angle = "deg"

[parameters]
q1 = { value = 0, range = [-90, 90] }
q2 = { value = 30, range = [0, 120] }
q3 = { value = 0, range = [-60, 60] }
l1 = { value = 300, tolerance = "length" }
l2 = { value = 250, tolerance = "length" }
l3 = { value = 120, tolerance = "length" }
e1 = { value = 0, tolerance = "zero" }
e2 = { value = 0, tolerance = "zero" }
e3 = { value = 0, tolerance = "zero" }

[tolerances.length]
kind = "continuous"
min = "0.001 mm"
max = "0.2 mm"
baseline = "0.05 mm"
cost = { model = "reciprocal", a = 0, b = 0.1 }

[tolerances.zero]
kind = "continuous"
min = "1 arcsec"
max = "300 arcsec"
baseline = "60 arcsec"
cost = { model = "reciprocal", a = 0, b = 100 }

[chains]
arm = "rz(q1 + e1) tx(l1) rz(q2 + e2) tx(l2) rz(q3 + e3) tx(l3)"

[outputs]
tip = { point = "arm" }
tool = { frame = "arm" }

[[requirements]]
output = "tip"
component = "norm"
limit = 0.2

[[requirements]]
output = "tool"
component = "angle"
limit = 0.01
"""


@pytest.fixture(scope="module")
def planar_arm():
    return loads_problem(PLANAR_ARM)


@pytest.fixture(scope="module")
def without_margin(planar_arm):
    return allocate(planar_arm, proof_margin=0.0)


@pytest.fixture(scope="module")
def with_margin(planar_arm):
    return allocate(planar_arm)


def test_a_continuous_optimum_at_its_limits_cannot_be_certified(without_margin):
    # Both requirements bind to round-off, so no bound can be proven at or below them.
    assert not without_margin.certified
    for outcome in without_margin.requirements:
        assert outcome.binding
        assert outcome.allocated_limit == outcome.requirement.limit
        assert outcome.result.bound > outcome.requirement.limit
    assert len(without_margin.notes) == 2


def test_the_margin_certifies_within_its_share_of_the_optimal_cost(without_margin, with_margin):
    assert with_margin.certified and not with_margin.notes
    for outcome in with_margin.requirements:
        limit = outcome.requirement.limit
        assert outcome.allocated_limit == pytest.approx(limit * (1 - PROOF_MARGIN), rel=1e-12)
        assert outcome.result.worst_case <= outcome.allocated_limit * (1 + 1e-9)
        assert outcome.result.bound <= limit
    ratio = with_margin.total_cost / without_margin.total_cost
    assert 1.0 < ratio <= 1.0 / (1.0 - PROOF_MARGIN) * (1 + 1e-6)


def test_the_result_reports_the_margin_and_each_allocated_limit(with_margin):
    document = with_margin.to_dict()
    assert document["proof_margin"] == PROOF_MARGIN
    limits = [(line["limit"], line["allocated_limit"]) for line in document["requirements"]]
    assert [allocated / limit for limit, allocated in limits] == pytest.approx(
        [1 - PROOF_MARGIN] * 2, rel=1e-12)
    # each requirement says whether its proven bound meets its (the user's) limit
    assert [line["certified"] for line in document["requirements"]] == [
        line["bound"] is not None and line["bound"] <= line["limit"] * (1 + 1e-9)
        for line in document["requirements"]] == [True, True]


def test_a_requirement_without_its_proof_is_not_certified(without_margin):
    """Without the margin the binding requirement's bound lies above its limit: that line says
    certified false although its worst case meets the limit."""
    lines = without_margin.to_dict()["requirements"]
    assert any(line["worst_case"] <= line["limit"] * (1 + 1e-9) and not line["certified"]
               for line in lines)
    assert not without_margin.certified


def test_a_certified_answer_keeps_its_limits():
    # The built-in flagship (discrete catalogues) certifies against its own limits: the
    # margin never moves them, so its answer is the same as without a margin.
    from tolalloc.problem import load_problem

    problem = load_problem()
    result = allocate(problem)
    assert result.certified
    assert all(o.allocated_limit == o.requirement.limit for o in result.requirements)
    assert result.total_cost == allocate(problem, proof_margin=0.0).total_cost


@pytest.mark.parametrize("margin", ["-0.001", "0.5", "nan"])
def test_a_margin_out_of_range_is_a_one_line_input_error(tmp_path, margin):
    path = tmp_path / "arm.toml"
    path.write_text(PLANAR_ARM)
    result = CliRunner().invoke(app, ["allocate", str(path), "--proof-margin", margin])
    assert result.exit_code == 2
    message = result.output.strip()
    assert "\n" not in message and "--proof-margin" in message
    assert str(MAX_PROOF_MARGIN) in message


def test_the_command_line_takes_the_margin(tmp_path):
    path = tmp_path / "arm.toml"
    path.write_text(PLANAR_ARM)
    result = CliRunner().invoke(app, ["allocate", str(path), "--json", "--proof-margin", "0.004"])
    assert result.exit_code == 0, result.output
    document = json.loads(result.output)
    assert document["proof_margin"] == 0.004 and document["certified"]
    assert all(line["allocated_limit"] == pytest.approx(0.996 * line["limit"], rel=1e-12)
               for line in document["requirements"])


TWO_LINK_RSS = """
[problem]
name = "planar 2R, an rss requirement"

[units]
length = "mm"
angle = "deg"

[parameters]
q1 = { value = 0,  range = [-90, 90] }
q2 = { value = 45, range = [0, 120] }
l1 = { value = 300, tolerance = "length" }
l2 = { value = 200, tolerance = "length" }
o1 = { value = 0, tolerance = "zero" }
o2 = { value = 0, tolerance = "zero" }

[tolerances.length]
kind = "continuous"
min = 0.002
max = 0.2
baseline = 0.02
cost = { model = "reciprocal", a = 1, b = 0.05 }

[tolerances.zero]
kind = "continuous"
min = "1 arcsec"
max = "0.1 deg"
baseline = "0.005 deg"
cost = { model = "reciprocal", a = 1, b = 0.01 }

[chains]
tip = "rz(q1 + o1) tx(l1) rz(q2 + o2) tx(l2)"

[outputs]
tip = { point = "tip" }

[[requirements]]
output = "tip"
component = "x"
limit = 0.04
method = "rss"
"""


def test_a_margin_too_small_for_the_proof_says_so_and_a_larger_one_certifies(monkeypatch):
    # Without the polygon-vertex bounds (as for a chain that is not multiaffine in its angles)
    # an rss bound converges more slowly than a worst case's: 0.2 % below the limit leaves its
    # proof too little room within the box budget (found by trying; a review's finding), so the
    # answer says what was tried and what may help, and 1 % certifies it.
    from tolalloc import certification

    monkeypatch.setattr(certification, "POLYGON_MAX_VARIABLES", 0)
    problem = loads_problem(TWO_LINK_RSS)
    small = allocate(problem)
    assert not small.certified
    assert any("a larger --proof-margin" in note for note in small.notes)
    assert all(o.allocated_limit == o.requirement.limit for o in small.requirements)
    large = allocate(problem, proof_margin=0.01)
    assert large.certified
    outcome = large.requirements[0]
    assert outcome.allocated_limit == pytest.approx(0.99 * outcome.requirement.limit, rel=1e-12)


def test_the_report_names_each_requirement_held_below_its_limit(planar_arm, with_margin):
    from tolalloc.report import Paragraph, _allocation_blocks

    texts = [b.text for b in _allocation_blocks(planar_arm, with_margin.to_dict())
             if isinstance(b, Paragraph)]
    margins = [t for t in texts if t.startswith("Proof margin:")]
    assert len(margins) == 2 and all("0.2 % below its limit" in t for t in margins)
