"""The benchmarks stay on the package's API.

Every ``tests/benchmarks/bench_*.py`` is imported (by path, with its ``clock`` importable; no
``main`` is run), so a name that moved or vanished fails here rather than when someone next
times something. The cheap pure helpers the benchmarks rely on are run briefly and checked for
what they claim (a sampled value is a genuine value, so never above a proven bound).
"""

from __future__ import annotations

import importlib.util
import sys
from dataclasses import replace
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from tolalloc.errormodel import WorkspaceBox
from tolalloc.measures import component_values

BENCHMARKS = Path(__file__).resolve().parent / "benchmarks"
SCRIPTS = sorted(BENCHMARKS.glob("bench_*.py"))


@pytest.fixture(scope="module")
def benchmarks() -> dict[str, ModuleType]:
    """Every benchmark module, imported from its file (``clock`` found next to it)."""
    loaded: dict[str, ModuleType] = {}
    with pytest.MonkeyPatch.context() as patch:
        patch.syspath_prepend(str(BENCHMARKS))
        for path in SCRIPTS:
            name = f"_benchmark_{path.stem}"
            spec = importlib.util.spec_from_file_location(name, path)
            assert spec is not None and spec.loader is not None
            module = importlib.util.module_from_spec(spec)
            patch.setitem(sys.modules, name, module)  # dataclasses look their module up
            spec.loader.exec_module(module)
            loaded[path.stem] = module
        yield loaded


def test_there_are_benchmarks() -> None:
    assert {"bench_allocation", "bench_certification"} <= {p.stem for p in SCRIPTS}


@pytest.mark.parametrize("stem", [p.stem for p in SCRIPTS])
def test_benchmark_imports(benchmarks: dict[str, ModuleType], stem: str) -> None:
    module = benchmarks[stem]
    assert callable(module.main)
    assert module.__doc__ and module.__doc__.strip()


def test_problem_paths(benchmarks: dict[str, ModuleType]) -> None:
    for stem in ("bench_certification", "bench_allocation"):
        resolve = benchmarks[stem].problem_path
        assert resolve("femoral_neck").is_file()
        assert resolve("femoral_neck.toml") == resolve("femoral_neck")
        assert resolve("problems/six_joint_arm.toml").is_file()


def test_sampled_search_is_never_above_the_proof(benchmarks, flagship, flagship_model,
                                                 flagship_analysis) -> None:
    bench = benchmarks["bench_certification"]
    box = WorkspaceBox.of(flagship)
    tolerances = flagship_analysis.tolerances
    lines = [r for r in flagship_analysis.results if r.requirement is not None]
    assert lines and all(r.bound is not None for r in lines)
    targets = [r.target for r in lines]
    # A budget of 0 s: exactly one batch.
    found = bench.sampled_search(flagship_model, box, tolerances, targets,
                                 [r.worst_case for r in lines], budget=0.0, first=256)
    assert found.samples == 256
    assert np.all(found.values > 0)
    assert np.all(found.values <= np.array([r.bound for r in lines]))
    assert np.all(found.poses >= box.lower) and np.all(found.poses <= box.upper)
    # Genuine values: what the components give at the poses returned.
    jacobian = flagship_model.jacobian(box.points(found.poses))
    for k, target in enumerate(targets):
        again = component_values(flagship_model, jacobian[k:k + 1], tolerances,
                                 [target.component], target.method, exact=False)[0, 0]
        assert again == pytest.approx(found.values[k], rel=1e-12)
    # Goals of zero are reached by the first batch; goals above the bound never are.
    reached = bench.sampled_search(flagship_model, box, tolerances, targets, [0.0] * len(lines),
                                   budget=10.0, first=64)
    assert reached.samples == 64 and all(r is not None for r in reached.reached)
    missed = bench.sampled_search(flagship_model, box, tolerances, targets[:1],
                                  [2 * lines[0].bound], budget=0.0, first=64)
    assert missed.reached == [None]


def test_converged_is_the_stopping_rule(benchmarks, flagship_analysis) -> None:
    converged = benchmarks["bench_certification"].converged
    line = next(r for r in flagship_analysis.results if r.limit is not None)
    assert line.limit is not None
    best = 0.5 * line.limit
    assert converged(replace(line, worst_case=best, bound=best + 0.009 * line.limit))
    assert not converged(replace(line, worst_case=best, bound=best + 0.011 * line.limit))
    above = 2.0 * line.limit  # best above the limit: 1 % of the best
    assert converged(replace(line, worst_case=above, bound=above * 1.009))
    assert not converged(replace(line, worst_case=above, bound=above * 1.011))


def test_cube_directions(benchmarks) -> None:
    directions = benchmarks["bench_allocation"].cube_directions()
    assert directions.shape == (13, 3)
    assert np.allclose(np.linalg.norm(directions, axis=1), 1.0)
    cosines = np.abs(directions @ directions.T) - np.eye(13)
    assert np.all(cosines < 1 - 1e-9)  # no two parallel


def test_dense_cuts_under_estimate(benchmarks, flagship, flagship_model,
                                   flagship_analysis) -> None:
    """Every dense cut is a requirement at one pose and one direction: its error never exceeds
    the proven bound of the requirement."""
    bench = benchmarks["bench_allocation"]
    box = WorkspaceBox.of(flagship)
    cuts, counts = bench.dense_cuts(flagship, flagship_model, box, 2)
    assert len(cuts) == sum(poses * per_pose for _, _, poses, per_pose in counts)
    assert len(counts) == len(flagship.requirements)
    bounds = {r.requirement: r.bound for r in flagship_analysis.results
              if r.requirement is not None}
    tolerances = flagship_analysis.tolerances
    for cut in cuts:
        assert cut.error(tolerances) <= bounds[cut.requirement]


def test_run_measured(benchmarks) -> None:
    bench = benchmarks["bench_allocation"]
    done = bench.run_measured([sys.executable, "-c", "print('measured')"])
    assert done.code == 0 and done.stdout.strip() == "measured"
    assert done.peak > 1_000_000 and done.wall > 0
    if done.exact_peak:  # the child's own peak, not this (larger) process's size at the fork
        assert done.peak < 100 * 2**20
    stopped = bench.run_measured([sys.executable, "-c", "import time; time.sleep(60)"],
                                 timeout=0.5)
    assert stopped.code is None and stopped.wall < 30
