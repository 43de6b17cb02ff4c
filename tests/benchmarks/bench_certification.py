"""Benchmark: proven worst cases of every requirement at the baseline tolerances, against a
sampled search.

For each problem of ``--problems`` (default: the flagship problems/femoral_neck.toml,
problems/six_joint_arm.toml, problems/panda_arm.toml and problems/panda_arm_full.toml, which is
skipped with a printed line while the file does not exist), at the baseline tolerances
(`tolalloc.analysis.baseline_tolerances`, what `analyze` takes by default):

* the proof, as `analyze` makes it: the workspace search of `analyze(certify=False)` gives each
  requirement line its incumbent (searched once, untimed; its time is printed), then
  `tolalloc.analysis.prove` (`tolalloc.certification.certify`) proves a bound of every
  requirement line over the continuous workspace. The cold first proof is printed, then the
  median of ``--repeat`` runs, each after `forget_proofs(model)` so that nothing an earlier proof
  kept (block enclosures, covers, proofs) is reused. Each requirement is also proven alone
  (median of ``--repeat``, forgotten before each): its proof time in the table. Boxes, method,
  best value and bound are those of the joint proof (the lines of one output share one
  tree, so a requirement alone is its output's share).
* the baseline, which proves nothing: the sampled search. Uniform random poses over the whole
  workspace box in vectorised batches (256 poses, doubling up to ``--batch``), the requirement's
  components evaluated by `component_values` on `model.jacobian(box.points(poses))` (vertex
  ascent for vector components: a genuine value, at most the exact norm), timed until the best
  value of every line of the requirement is within 1 % of the proof's best value (the largest
  value known), at most ``--sample-budget`` seconds per requirement ("> budget" when not
  reached). Each requirement is sampled on its own, as it is proven on its own.

Printed per line (file units): proof time of its requirement, boxes, proof method, best value,
bound, bound / best - 1, limit, converged (the certification's stopping rule,
`certification.RELATIVE_TOLERANCE`: bound - best <= 1 % of the larger of limit and best),
certified (bound <= limit); the sampled time, its best value / the proof's, and the ratio proof
time / sampled time.

    python tests/benchmarks/bench_certification.py [--problems femoral_neck six_joint_arm ...]
        [--repeat 3] [--sample-budget 60] [--batch 16384] [--seed 0]

Targets (issue): flagship: proof of every requirement <= 0.5 s (warm median) with every line
converged within 1 %; six-joint arm: every requirement line converged within 1 %; seven-axis arm
(panda_arm): every line converged within 1 % and the proof <= 60 s (warm median). A target is
"met" only when both its conditions hold.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from clock import Clock, problem_path
from numpy.typing import NDArray

from tolalloc.analysis import ComponentResult, analyze, baseline_tolerances, prove
from tolalloc.certification import RELATIVE_TOLERANCE, forget_proofs
from tolalloc.errormodel import ErrorModel, WorkspaceBox, error_model
from tolalloc.measures import Target, component_values
from tolalloc.problem import load_problem

ROOT = Path(__file__).resolve().parents[2]
PROBLEMS = ("femoral_neck", "six_joint_arm", "panda_arm", "panda_arm_full")
FLAGSHIP_TARGET = 0.5  # [s]
SEVEN_AXIS_TARGET = 60.0  # [s]
WITHIN = 0.01  # the sampled search stops within 1 % of the proof's best value


# ----------------------------------------------------------------------------- sampled search


@dataclass
class Sampled:
    """What the sampled search found.

    Attributes
    ----------
    values
        Largest value sampled of every target, shape ``(K,)`` (genuine values). [mm or rad]
    poses
        A pose attaining each, shape ``(K, d)``. [mm, rad]
    reached
        Seconds after which each target's best value came within ``within`` of its goal (None:
        not within the budget).
    samples
        Poses evaluated.
    seconds
        Time spent in all. [s]
    """

    values: NDArray
    poses: NDArray
    reached: list[float | None]
    samples: int
    seconds: float


def sampled_search(model: ErrorModel, box: WorkspaceBox, tolerances: NDArray,
                   targets: Sequence[Target], goals: Sequence[float], *, budget: float,
                   within: float = WITHIN, seed: int = 0, first: int = 256,
                   batch: int = 16_384) -> Sampled:
    """Uniform random poses over the workspace box until every target's best value is within
    ``within`` (relative) of its goal, or ``budget`` seconds have passed.

    Batches start at ``first`` poses and double up to ``batch``; the clock is read after each
    batch (a batch is never cut short, so the search may overrun the budget by one batch).
    Vector components use the vertex ascent (``exact=False``), a genuine value.
    """
    rng = np.random.default_rng(seed)
    tolerances = np.asarray(tolerances, dtype=float)
    goals = np.asarray(goals, dtype=float)
    lower, upper = box.lower, box.upper
    values = np.full(len(targets), -np.inf)
    poses = np.repeat(box.nominal_pose[None, :], len(targets), axis=0)
    reached: list[float | None] = [None] * len(targets)
    methods: dict[str, list[int]] = {}
    for k, target in enumerate(targets):
        methods.setdefault(target.method, []).append(k)
    samples, size = 0, first
    start = time.perf_counter()
    while True:
        sample = lower + rng.random((size, lower.size)) * (upper - lower)
        jacobian = model.jacobian(box.points(sample))
        for method, members in methods.items():
            found = component_values(model, jacobian, tolerances,
                                     [targets[k].component for k in members],
                                     method, exact=False)  # type: ignore[arg-type]
            best = np.argmax(found, axis=0)
            for m, k in enumerate(members):
                if found[best[m], m] > values[k]:
                    values[k], poses[k] = found[best[m], m], sample[best[m]]
        samples += size
        elapsed = time.perf_counter() - start
        for k in range(len(targets)):
            if reached[k] is None and values[k] >= (1 - within) * goals[k]:
                reached[k] = elapsed
        if all(r is not None for r in reached) or elapsed >= budget:
            return Sampled(values, poses, reached, samples, elapsed)
        size = min(2 * size, batch)


def converged(line: ComponentResult) -> bool:
    """Whether the proven bound meets the certification's stopping rule: within
    ``RELATIVE_TOLERANCE`` of the larger of the limit and the best value, above the best."""
    assert line.bound is not None
    reference = max(line.limit if line.limit is not None else 0.0, line.worst_case, 1e-300)
    return line.bound - line.worst_case <= RELATIVE_TOLERANCE * reference * (1 + 1e-12)


def warm_proofs(model: ErrorModel, box: WorkspaceBox, tolerances: NDArray,
                lines: Sequence[ComponentResult], repeat: int):
    """Median wall and cpu of ``repeat`` proofs, nothing kept before each; (wall, cpu, walls,
    the last proof's lines)."""
    walls, cpus, proven = [], [], None
    for _ in range(repeat):
        forget_proofs(model)
        with Clock() as clock:
            proven = prove(model, box, tolerances, lines).lines
        walls.append(clock.wall)
        cpus.append(clock.cpu)
    assert proven is not None
    return statistics.median(walls), statistics.median(cpus), walls, proven


# ----------------------------------------------------------------------------- one problem


@dataclass
class Measured:
    """What a target line needs of one problem."""

    name: str
    proof_wall: float
    proof_cpu: float
    lines: list[ComponentResult]

    @property
    def all_converged(self) -> bool:
        return all(converged(line) for line in self.lines)

    def loosest(self) -> str:
        worst = max(self.lines, key=lambda r: (r.bound - r.worst_case)
                    / max(r.limit or 0.0, r.worst_case, 1e-300))
        share = (worst.bound - worst.worst_case) / max(worst.limit or 0.0, worst.worst_case,
                                                       1e-300)
        return f"{worst.component.label} (bound - best = {share:.2%} of max(limit, best))"


def measure(path: Path, arguments: argparse.Namespace) -> Measured | None:
    load = os.getloadavg()
    print(f"\n== {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}  (load "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f})")
    problem = load_problem(path)
    with Clock() as build:
        model = error_model(problem)
    if model.closure is not None:
        print("  closed loops are not proven (tolalloc.closure.NOT_PROVEN): skipped")
        return None
    box = WorkspaceBox.of(problem)
    tolerances = baseline_tolerances(problem)
    with Clock() as search:
        analysis = analyze(problem, tolerances, model=model, certify=False)
    lines = [r for r in analysis.results if r.requirement is not None]
    print(f"  problem          {problem.name}: {model.n_toleranced} toleranced parameters, "
          f"{box.lower.size} motion variables, {len(problem.requirements)} requirements "
          f"({len(lines)} lines)")
    print(f"  untimed          model build {build.wall:.2f} s; analyze's workspace search "
          f"(the incumbents) {search.wall:.2f} s wall, {search.cpu:.2f} s cpu")

    forget_proofs(model)
    with Clock() as cold:
        prove(model, box, tolerances, lines)
    wall, cpu, walls, proven = warm_proofs(model, box, tolerances, lines, arguments.repeat)
    print(f"  proof, all       {wall:.3f} s wall, {cpu:.3f} s cpu (median of {len(walls)}: "
          + ", ".join(f"{w:.3f}" for w in walls) + f"); cold first proof {cold.wall:.3f} s")

    # Each requirement alone: its proof, then the sampled search to the proof's best value.
    indices = list(dict.fromkeys(line.requirement for line in proven))
    alone: dict[int, float] = {}
    sampled: dict[int, Sampled] = {}
    warmup = box.lower + np.zeros((1024, box.lower.size))
    for size in (256, 512, 1024):  # the mapped functions of the sampler's batch sizes
        model.jacobian(box.points(warmup[:size]))
    for index in indices:
        members = [k for k, line in enumerate(lines) if line.requirement == index]
        alone[index] = warm_proofs(model, box, tolerances, [lines[k] for k in members],
                                   arguments.repeat)[0]
        sampled[index] = sampled_search(
            model, box, tolerances, [proven[k].target for k in members],
            [proven[k].worst_case for k in members], budget=arguments.sample_budget,
            seed=arguments.seed, batch=arguments.batch)

    print(f"  {'line':<22} {'proof s':>8} {'boxes':>6} {'method':<16} {'best':>11} "
          f"{'bound':>11} {'bound/best-1':>12} {'limit':>9} {'conv.':>5} {'cert.':>5} | "
          f"{'sampled s':>10} {'samples':>9} {'smp/best':>8} {'proof/smp':>9}")
    for index in indices:
        members = [k for k, line in enumerate(proven) if line.requirement == index]
        found = sampled[index]
        reached = [r for r in found.reached if r is not None]
        whole = max(reached) if len(reached) == len(members) else None
        for m, k in enumerate(members):
            line = proven[k]
            quantity = line.component.quantity
            unit = problem.units.unit(quantity)
            convert = problem.to_file_units
            assert line.bound is not None and line.proof is not None
            first = m == 0
            proof_text = f"{alone[index]:.3f}" if first else '"'
            time_text = ("" if not first else f"{whole:.3f}" if whole is not None
                         else f"> {arguments.sample_budget:g}")
            ratio_text = ("" if not first else f"{alone[index] / whole:.3g}x"
                          if whole is not None and whole > 0 else
                          f"< {alone[index] / max(found.seconds, 1e-12):.3g}x")
            tightness = (line.bound / line.worst_case - 1) if line.worst_case > 0 else 0.0
            limit = "-" if line.limit is None else f"{convert(line.limit, quantity):.4g}"
            share = found.values[m] / line.worst_case if line.worst_case > 0 else 1.0
            print(f"  {line.target.label + ' [' + unit + ']':<22} {proof_text:>8} "
                  f"{line.proof.boxes:>6} {line.proof.method:<16} "
                  f"{convert(line.worst_case, quantity):>11.5g} "
                  f"{convert(line.bound, quantity):>11.5g} {tightness:>12.2e} {limit:>9} "
                  f"{'yes' if converged(line) else 'NO':>5} "
                  f"{'yes' if line.certified else 'no':>5} | {time_text:>10} "
                  f"{found.samples if first else '':>9} {share:>8.4f} {ratio_text:>9}")
    total_alone = sum(alone.values())
    reach = [max(r for r in sampled[i].reached) if all(r is not None
                                                      for r in sampled[i].reached) else None
             for i in indices]
    if all(r is not None for r in reach):
        total_sampled = sum(r for r in reach if r is not None)
        print(f"  ratio            proof / sampled = {total_alone / total_sampled:.3g}x "
              f"(sums over the requirements alone: {total_alone:.3f} s / "
              f"{total_sampled:.3f} s); the sampled search proves nothing")
    else:
        spent = sum(sampled[i].seconds for i in indices)
        print(f"  ratio            sampled search not within {WITHIN:.0%} of every proof's best "
              f"value in {arguments.sample_budget:g} s per requirement (spent {spent:.1f} s; "
              f"proofs alone {total_alone:.3f} s)")
    violated = [line.component.label for line in proven
                if line.limit is not None and line.worst_case > line.limit]
    if violated:
        print(f"  note             baseline violates {', '.join(violated)} (best value above "
              "the limit: cannot be certified at these tolerances)")
    return Measured(path.stem, wall, cpu, proven)


# ----------------------------------------------------------------------------- main


def target_lines(measured: dict[str, Measured]) -> None:
    flagship = measured.get("femoral_neck")
    if flagship is None:
        print(f"target             flagship proof <= {FLAGSHIP_TARGET} s: not measured")
    else:
        ok = flagship.proof_wall <= FLAGSHIP_TARGET and flagship.all_converged
        print(f"target             flagship proof <= {FLAGSHIP_TARGET} s, every line within "
              f"1 %: {'met' if ok else 'not met'} ({flagship.proof_wall:.3f} s wall, "
              f"{flagship.proof_cpu:.3f} s cpu; "
              f"{'all converged' if flagship.all_converged else 'NOT all converged'}; "
              f"loosest {flagship.loosest()})")
    arm = measured.get("six_joint_arm")
    if arm is None:
        print("target             six-joint arm every requirement within 1 %: not measured")
    else:
        print(f"target             six-joint arm every requirement proven within 1 %: "
              f"{'met' if arm.all_converged else 'not met'} (loosest {arm.loosest()}; proof "
              f"{arm.proof_wall:.2f} s)")
    panda = measured.get("panda_arm")
    if panda is None:
        print(f"target             seven-axis arm within 1 % in <= {SEVEN_AXIS_TARGET:.0f} s: "
              "not measured")
    else:
        ok = panda.all_converged and panda.proof_wall <= SEVEN_AXIS_TARGET
        print(f"target             seven-axis arm proven within 1 % in <= "
              f"{SEVEN_AXIS_TARGET:.0f} s: {'met' if ok else 'not met'} ({panda.proof_wall:.2f}"
              f" s wall, {panda.proof_cpu:.2f} s cpu; "
              f"{'all converged' if panda.all_converged else 'NOT all converged'}; "
              f"loosest {panda.loosest()})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=list(PROBLEMS),
                        help="problem names under problems/ or paths (default: %(default)s)")
    parser.add_argument("--repeat", type=int, default=3, help="timed proofs (median reported)")
    parser.add_argument("--sample-budget", type=float, default=60.0,
                        help="largest time of the sampled search per requirement [s]")
    parser.add_argument("--batch", type=int, default=16_384,
                        help="largest batch of the sampled search [poses]")
    parser.add_argument("--seed", type=int, default=0)
    arguments = parser.parse_args()
    load = os.getloadavg()
    print(f"load average       {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} "
          "cores (wall >> cpu below means the machine is shared)")
    print(f"baseline tolerances; converged = bound - best <= {RELATIVE_TOLERANCE:.0%} of "
          f"max(limit, best); sampled search to {WITHIN:.0%} below the proof's best value")
    measured: dict[str, Measured] = {}
    for name in arguments.problems:
        path = problem_path(name)
        if not path.exists():
            print(f"\n== {name}: {path} does not exist (yet): skipped")
            continue
        found = measure(path, arguments)
        if found is not None:
            measured[found.name] = found
    print()
    target_lines(measured)


if __name__ == "__main__":
    main()
