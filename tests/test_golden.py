"""Golden answers of the flagship, computed fresh: what `tolalloc allocate` and `analyze` say.

Reference values: the allocation and analysis of the femoral-neck robot as published in the
README and docs/reference.md (total cost 34.6 against the baseline's 36.5; the baseline misses
exit.norm with 0.07382 mm against 0.06 mm). The catalogue values behind them are independent
of tolalloc: ISO 286-1 IT5 = 20 um at 180-250 mm, 13 um at 50-80 mm, IT6 = 22 um at 80-120 mm;
ISO 492 Kia = 10 um (normal) and 7 um (class 6) at a 15 mm bore, over the 30 mm span in
degrees.
A feasible but dearer allocation, or another choice, fails here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tolalloc.analysis import analyze

NORMAL = math.degrees(10e-3 / 30)  #: Kia 10 um over 30 mm. [deg]
CLASS_6 = math.degrees(7e-3 / 30)  #: Kia 7 um over 30 mm. [deg]

#: The chosen class of every parameter. g2 and b2 tie: (normal, 6) and (6, normal) cost the
#: same (1 + 1.5) and both meet every limit (exit.norm 0.995 / 0.991 of its limit), so either
#: is a correct answer; every other choice is pinned.
CHOICES = {"la": "IT5", "lb": "IT5", "g1": "normal", "b1": "normal", "lc": "IT6",
           "lz2": "IT5", "ly2": "IT5"}
TIED = [{"g2": "normal", "b2": "6"}, {"g2": "6", "b2": "normal"}]
TOLERANCES = {"la": 0.020, "lb": 0.020, "g1": NORMAL, "b1": NORMAL, "lc": 0.022, "lz2": 0.013,
              "ly2": 0.013}


def test_flagship_allocation_is_the_published_optimum(flagship_allocation):
    document = flagship_allocation.to_dict()
    assert document["status"] == "optimal" and document["mode"] == "exact"
    assert document["total_cost"] == pytest.approx(34.6, abs=1e-9)
    assert document["baseline_cost"] == pytest.approx(36.5, abs=1e-9)
    assert document["baseline_feasible"] is False
    assert document["certified"] is True
    chosen = {name: entry["choice"] for name, entry in document["parameters"].items()}
    assert {k: chosen[k] for k in CHOICES} == CHOICES
    assert {k: chosen[k] for k in ("g2", "b2")} in TIED
    for name, value in TOLERANCES.items():
        assert document["parameters"][name]["tolerance"] == pytest.approx(value, rel=1e-12)
    tied = {k: document["parameters"][k]["tolerance"] for k in ("g2", "b2")}
    assert sorted(tied.values()) == pytest.approx(sorted([NORMAL, CLASS_6]), rel=1e-12)
    # every requirement proven within its limit, exit.norm the one nearly binding
    for line in document["requirements"]:
        assert line["worst_case"] <= line["bound"] <= line["limit"] * (1 + 1e-9)
    exit_norm = next(r for r in document["requirements"] if r["output"] == "exit")
    assert exit_norm["worst_case"] / exit_norm["limit"] > 0.99


def test_the_tied_assignment_is_as_good(flagship, flagship_allocation):
    """The documented tie: swapping the classes of g2 and b2 costs the same and still meets
    every requirement (the exact worst cases over the workspace, searched afresh)."""
    names = [p.name for p in flagship.toleranced_parameters]
    swapped = np.array(flagship_allocation.tolerances, dtype=float)
    i, j = names.index("g2"), names.index("b2")
    swapped[[i, j]] = swapped[[j, i]]
    result = analyze(flagship, swapped, certify=False)
    assert all(line.ok for line in result.results if line.limit is not None)


def test_flagship_baseline_analysis(flagship_analysis):
    """The paper's baseline (IT6 lengths, 0.005 deg joints) misses exit.norm: 0.07382 mm."""
    lines = {(r["output"], r["component"]): r for r in flagship_analysis.to_dict()["results"]}
    exit_norm = lines["exit", "norm"]
    assert exit_norm["worst_case"] == pytest.approx(0.07382, abs=5e-6)
    assert exit_norm["ok"] is False and exit_norm["limit"] == pytest.approx(0.06)
    assert exit_norm["worst_case"] <= exit_norm["bound"] <= exit_norm["worst_case"] * 1.01
    assert lines["entry", "norm"]["ok"] is True
    assert lines["axis", "angle"]["ok"] is True
    assert flagship_analysis.ok is False
