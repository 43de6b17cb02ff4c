"""Benchmark: the compiled interval rules and support bounds against their numpy forms.

For the Jacobian blocks that the proofs evaluate most (the flagship's navigation-line angle
and the six-joint arm's tool point, each in its Taylor form, as
`tolalloc.certification.block_enclosure` builds them), the enclosures over ``--boxes`` random
boxes of the workspace are computed by the compiled kernel (`tolalloc.proof.native`) and by
the numpy one-by-one evaluation (`IntervalFunction._evaluate_each`), which is the reference:
the ratio of their times, and whether the enclosures are equal bit for bit. Then the centred
support bounds of a vector error (`tolalloc.proof.bounds._CentredSupport`) at the finest
sphere grid, compiled against numpy, with their largest relative difference.

    python tests/benchmarks/bench_intervals.py [--boxes 1024] [--repeat 5]

Target (issue): the flagship's whole proof <= 0.5 s (`bench_certification.py`); this benchmark
shows where the time went. Without a C compiler (or with ``TOLALLOC_JIT=0``) it says so.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
from clock import Clock, problem_path

from tolalloc.certification import block_enclosure
from tolalloc.errormodel import WorkspaceBox, error_model
from tolalloc.problem import load_problem
from tolalloc.proof import native
from tolalloc.proof.bounds import _CentredSupport
from tolalloc.proof.directions import direction_grid

BLOCKS = (("femoral_neck", "axis.angle"), ("six_joint_arm", "tool_point.norm"))


def taylor_function(problem: str, label: str):
    """The Taylor-form interval function of a component's block, and its motion box."""
    loaded = load_problem(problem_path(problem))
    model = error_model(loaded)
    box = WorkspaceBox.of(loaded)
    component = next(c for c in model.components if c.label == label)
    dependencies, enclosure = block_enclosure(
        model, box, list(component.rows), [int(c) for c in model.component_columns(component)])
    assert enclosure is not None
    function = enclosure.enclosure.box_function
    return function, box.lower[dependencies], box.upper[dependencies]


def median_seconds(call, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        with Clock() as clock:
            call()
        times.append(clock.wall)
    return statistics.median(times)


def intervals(boxes: int, repeat: int) -> None:
    for problem, label in BLOCKS:
        function, lower, upper = taylor_function(problem, label)
        rng = np.random.default_rng(0)
        lo = lower + (upper - lower) * rng.random((boxes, lower.size))
        hi = np.minimum(lo + (upper - lower) * 0.1 * rng.random(lo.shape), upper)
        compiled = function.with_smoothness(lo, hi)  # compiles the kernel once
        reference = function._evaluate_each(lo, hi, track_jumps=True)
        same = all(np.array_equal(a, b) for a, b in zip(compiled, reference, strict=True))
        fast = median_seconds(lambda f=function, a=lo, b=hi: f.with_smoothness(a, b), repeat)
        slow = median_seconds(
            lambda f=function, a=lo, b=hi: f._evaluate_each(a, b, track_jumps=True), repeat)
        print(f"  {problem:14s} {label:16s} {function.n_instructions:5d} instructions x "
              f"{boxes} boxes: compiled {fast * 1e3:7.2f} ms, numpy {slow * 1e3:7.2f} ms, "
              f"ratio {slow / fast:5.2f}x, bit for bit {'yes' if same else 'NO'}")


def support(boxes: int, repeat: int) -> None:
    rng = np.random.default_rng(1)
    n, d = 9, 4  # the flagship's line: 9 toleranced parameters, 4 motion variables
    bound = _CentredSupport(rng.normal(size=(boxes, 3, n)),
                            np.abs(rng.normal(size=(boxes, 3, n))) * 0.3,
                            rng.normal(size=(boxes, 3, n, d)),
                            np.abs(rng.normal(size=(boxes, d))) * 0.1,
                            np.abs(rng.normal(size=n)))
    grid = direction_grid(24)[0][None, :, :]
    chosen = np.arange(boxes)
    compiled = bound(grid, chosen)
    reference = np.concatenate([bound._chunk(grid, chosen[i:i + 8], grid.shape[1])
                                for i in range(0, boxes, 8)])
    fast = median_seconds(lambda: bound(grid, chosen), repeat)
    slow = median_seconds(lambda: [bound._chunk(grid, chosen[i:i + 8], grid.shape[1])
                                   for i in range(0, boxes, 8)], repeat)
    difference = float(np.max(np.abs(compiled - reference) / np.abs(reference)))
    print(f"  support bounds {boxes} boxes x {grid.shape[1]} directions: compiled "
          f"{fast * 1e3:7.2f} ms, numpy {slow * 1e3:7.2f} ms, ratio {slow / fast:5.2f}x, "
          f"largest relative difference {difference:.1e}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--boxes", type=int, default=1024)
    parser.add_argument("--repeat", type=int, default=5)
    arguments = parser.parse_args()
    if native._library() is None:
        print("no compiled kernel (no C compiler, or TOLALLOC_JIT=0): nothing to compare")
        return
    print("interval enclosures (Taylor form of the block, random boxes of 10 % of the ranges)")
    intervals(arguments.boxes, arguments.repeat)
    support(min(arguments.boxes, 256), arguments.repeat)


if __name__ == "__main__":
    main()
