"""Benchmark: the rotation errors of serial arms proven by reachable-set propagation against
the branch and bound alone (the interval method that proved them before).

For each arm, its tool-axis frame output alone (the tool point and its requirement left out) is
analysed at the baseline tolerances, once as tolalloc proves it (the reachable set where the
chain's structure allows it) and once with the propagation switched off, so that the branch and
bound over the workspace box (60 000 boxes at most) proves every component. Each run is a fresh
process. Printed per arm and method: the best value found, the proven bound, bound / best, the
boxes and the time of the whole analysis (search and proof of rx, ry, rz and angle).

    python tests/benchmarks/bench_rotation_proofs.py [--problems six_joint_arm panda_arm ...]

Target (issue: rotation errors within 1 %): bound / best - 1 <= 1 % for the angle by the
reachable set, on every arm.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

from clock import ROOT, problem_path

WITHIN = 0.01
CHILD = r"""
import json, sys, time
sys.path.insert(0, {tests!r})
from test_arm_proofs import _tool_axis_only
from tolalloc import certification
from tolalloc.analysis import analyze
from tolalloc.problem import loads_problem
if {interval_only!r}:
    certification.rotation_component = lambda *_: None  # every component to the boxes
problem = loads_problem(_tool_axis_only({name!r}))
start = time.perf_counter()
result = analyze(problem)
seconds = time.perf_counter() - start
line = next(r for r in result.results if r.component.name == "angle" and r.method == "worst-case")
print(json.dumps({{"best": line.worst_case, "bound": line.bound, "method": line.proof.method,
                  "boxes": line.proof.boxes, "seconds": seconds}}))
"""


def measure(name: str, interval_only: bool) -> dict[str, float | str]:
    """One fresh process: the tool-axis angle's proof of ``name``, as tolalloc makes it or by
    the branch and bound alone."""
    code = CHILD.format(tests=str(ROOT / "tests"), interval_only=interval_only, name=name)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, cwd=ROOT)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+",
                        default=["six_joint_arm", "panda_arm", "panda_arm_full"])
    arguments = parser.parse_args()
    met = True
    for problem in arguments.problems:
        name = problem_path(problem).name
        rows = {}
        for label, interval_only in (("reachable set", False), ("branch and bound", True)):
            start = time.perf_counter()
            rows[label] = found = measure(name, interval_only)
            ratio = float(found["bound"]) / float(found["best"])
            print(f"{name:22} {label:17} best {float(found['best']):.6g} rad, bound "
                  f"{float(found['bound']):.6g} rad, bound / best {ratio:.4f} "
                  f"({found['method']}, {found['boxes']} boxes; analysis {found['seconds']:.1f} s,"
                  f" process {time.perf_counter() - start:.1f} s)")
        tight = rows["reachable set"]
        tight_ratio = float(tight["bound"]) / float(tight["best"])
        loose_ratio = float(rows["branch and bound"]["bound"]) / float(
            rows["branch and bound"]["best"])
        print(f"{'':22} ratio of the excesses over the best value: "
              f"{(loose_ratio - 1) / max(tight_ratio - 1, 1e-300):.3g}x")
        met &= tight["method"] == "reachable set" and tight_ratio - 1 <= WITHIN
    print(f"target             tool-axis angle within 1 % by the reachable set on every arm: "
          f"{'met' if met else 'not met'}")


if __name__ == "__main__":
    main()
