"""Proofs on six- and seven-axis arms: the rotation error of the tool proven within 1 % over
the whole workspace (reachable-set propagation), a violation shown at a genuine pose, and a
limit inside the stopping rule's room proven rather than left open.

Independent references: the error model's own worst case evaluated afresh
(:func:`tolalloc.measures.component_values` on the Jacobian) at the reported pose and at
dense random samples of the workspace — a sampled value is attained, so it can never exceed
a proven bound.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tolalloc.analysis import analyze, baseline_tolerances
from tolalloc.errormodel import WorkspaceBox, error_model
from tolalloc.measures import component_values
from tolalloc.problem import loads_problem

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = 100_000


def _tool_axis_only(name: str, limit: str | None = None) -> str:
    """The problem file without its tool point (output and requirement), its tool-axis limit
    replaced by ``limit`` when given."""
    text = (ROOT / "problems" / name).read_text(encoding="utf-8")
    head, rest = text.split("[outputs]", 1)
    requirements = rest.split("[[requirements]]")
    axis = next(r for r in requirements if '"tool_axis"' in r)
    tail = "[workspace]" + axis.split("[workspace]", 1)[1] if "[workspace]" in axis else ""
    axis = axis.split("[workspace]", 1)[0]
    if limit is not None:
        lines = [f"limit = {limit}" if line.startswith("limit") else line
                 for line in axis.splitlines()]
        axis = "\n".join(lines) + "\n"
    frame = next(line for line in rest.splitlines() if line.startswith("tool_axis"))
    return f"{head}[outputs]\n{frame}\n\n[[requirements]]{axis}\n{tail}"


def _sampled_maximum(problem, tolerances, component: str) -> float:
    """The largest worst case of the tool axis at uniformly random poses."""
    model, box = error_model(problem), WorkspaceBox.of(problem)
    rng = np.random.default_rng(7)
    best = 0.0
    for _ in range(SAMPLES // 20_000):
        poses = box.lower + (box.upper - box.lower) * rng.random((20_000, box.lower.size))
        jacobian = model.jacobian(box.points(poses))
        # The vertex-ascent value: attained by a deviation vertex, so never above the exact
        # worst case (and a hundred times cheaper than the exact zonotope maximum).
        values = component_values(model, jacobian, tolerances,
                                  [model.component("tool_axis", component)], "worst-case",
                                  exact=False)
        best = max(best, float(values.max()))
    return best


def _line(result, component: str):
    return next(r for r in result.results if r.component.output == "tool_axis"
                and r.component.name == component and r.method == "worst-case")


@pytest.mark.parametrize("name", ["six_joint_arm.toml", "panda_arm.toml"])
def test_tool_axis_angle_is_proven_within_one_percent(name):
    problem = loads_problem(_tool_axis_only(name))
    result = analyze(problem)
    line = _line(result, "angle")
    assert line.proof is not None and line.proof.method == "reachable set"
    assert line.bound <= 1.01 * line.worst_case
    sampled = _sampled_maximum(problem, baseline_tolerances(problem), "angle")
    assert sampled <= line.bound
    assert line.worst_case >= 0.99 * sampled  # the search is not worse than dense sampling


def test_an_under_toleranced_arm_is_shown_to_violate_at_a_genuine_pose():
    problem = loads_problem(_tool_axis_only("six_joint_arm.toml", limit="0.012"))
    result = analyze(problem)
    line = _line(result, "angle")
    assert line.ok is False and not result.certified
    model, box = error_model(problem), WorkspaceBox.of(problem)
    jacobian = model.jacobian(box.points(np.asarray(line.at)[None, :]))
    again = component_values(model, jacobian, baseline_tolerances(problem),
                             [line.component], "worst-case")[0, 0]
    assert again == pytest.approx(line.worst_case, rel=1e-9)
    assert again > line.limit


def test_a_limit_inside_the_stopping_rule_is_proven():
    # A limit 0.3 % above the six-joint arm's baseline tool-axis worst case (about 0.039 deg)
    # lies inside the 1 % stopping rule and below the bound that rule gives (about 0.5 % above
    # the worst case), so the proof must go on until its bound is below the limit, as it does
    # for the branch and bound.
    baseline = analyze(loads_problem(_tool_axis_only("six_joint_arm.toml")), certify=False)
    worst = float(np.degrees(_line(baseline, "angle").worst_case))
    problem = loads_problem(_tool_axis_only("six_joint_arm.toml", limit=repr(1.003 * worst)))
    result = analyze(problem)
    line = _line(result, "angle")
    assert line.proof is not None and line.proof.method == "reachable set"
    assert line.bound <= line.limit < line.worst_case * 1.01
    assert result.certified


def test_a_propagation_that_misses_its_room_still_bounds_the_worst_case(monkeypatch):
    # An incumbent far below the true maximum leaves the reachable-set bound outside the
    # stopping rule's room, and a branch and bound of 300 boxes cannot close the gap on six
    # variables: the reported bound is the tighter of the two proofs, never the looser one.
    from tolalloc import certification
    from tolalloc.certification import ProofLine, certify
    from tolalloc.measures import Target

    problem = loads_problem(_tool_axis_only("six_joint_arm.toml"))
    model, box = error_model(problem), WorkspaceBox.of(problem)
    tolerances = baseline_tolerances(problem)
    target = Target(model.component("tool_axis", "angle"), "worst-case")
    sampled = _sampled_maximum(problem, tolerances, "angle")
    line = ProofLine(target, 0.3 * sampled, box.nominal.copy())
    proven = certify(model, box, tolerances, [line], max_boxes=300).lines[0]
    assert proven.method == "reachable set" and proven.boxes == 0
    certification.forget_proofs(model)
    monkeypatch.setattr(certification, "rotation_component", lambda *_: None)
    alone = certify(model, box, tolerances, [line], max_boxes=300).lines[0]
    assert alone.method == "branch and bound"
    assert sampled <= proven.bound < alone.bound
    assert proven.bound <= 1.05 * sampled


def test_the_six_joint_arms_tool_point_is_proven_to_violate_within_one_percent():
    # The polygon-vertex bounds (tolalloc.proof.polygons): the baseline's largest tool-point
    # error is bracketed within 1 %, and it is above the limit at a genuine pose whose exact
    # worst case (the exact zonotope length) the test evaluates again.
    from tolalloc.certification import converged

    problem = loads_problem((ROOT / "problems" / "six_joint_arm.toml").read_text())
    result = analyze(problem)
    line = next(r for r in result.results if r.requirement is not None
                and r.component.output == "tool_point")
    assert line.proof is not None and line.proof.method == "branch and bound"
    assert converged(line.bound, line.worst_case, line.limit)
    assert line.bound <= 1.01 * line.worst_case
    assert not result.certified and not line.certified
    model = error_model(problem)
    box = WorkspaceBox.of(problem)
    pose = np.asarray(line.at, dtype=float)
    exact = component_values(model, model.jacobian(box.points(pose[None, :])),
                             baseline_tolerances(problem), [line.component], "worst-case")
    assert exact[0, 0] > line.limit
    assert exact[0, 0] >= line.worst_case * (1 - 1e-9)


def test_the_six_joint_arms_allocation_is_certified():
    # Every requirement's proven bound within its limit (the tool point's at its limit: the
    # proof found a pose beyond it that the search missed, and the allocation was made again
    # with it); dense random samples of the allocated tolerances stay below every bound.
    from tolalloc.allocation import allocate

    problem = loads_problem((ROOT / "problems" / "six_joint_arm.toml").read_text())
    result = allocate(problem)
    assert result.certified, result.notes
    model, box = error_model(problem), WorkspaceBox.of(problem)
    rng = np.random.default_rng(3)
    poses = box.lower + (box.upper - box.lower) * rng.random((20_000, box.lower.size))
    jacobian = model.jacobian(box.points(poses))
    for outcome in result.requirements:
        line = outcome.result
        assert line.certified and line.bound is not None and line.limit is not None
        assert line.worst_case <= line.bound <= line.limit * (1 + 1e-9)
        sampled = component_values(model, jacobian, result.tolerances, [line.component],
                                   "worst-case", exact=False)
        assert float(sampled.max()) <= line.bound
