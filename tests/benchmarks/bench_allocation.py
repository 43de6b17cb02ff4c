"""Benchmark: allocation by exchange against one mixed-integer programme over the dense workspace,
and whole `tolalloc allocate` processes (time, peak memory, certified).

(a) Flagship (problems/femoral_neck.toml): `allocate(problem, certify=False)` with the model
    built: the cold first call (JIT compilation, the mapped functions, the grid Jacobians), then
    the median of ``--repeat`` warm calls, each after `forget_searches(model)` and
    `forget_proofs(model)` (compiled functions kept, no search result reused), and once more
    with what the first calls kept (a study's next case). Its parts: the pure `exchange()` with
    a fresh `RequirementOracle` (oracle time = workspace search; the rest = programme solves),
    one full `workspace_maxima` from scratch, one `solve_programme` on the exchange's active
    cuts; then `allocate(...)` with certification (proofs forgotten first).
(b) The single-programme baseline: cuts at EVERY pose of the dense workspace grid
    (``--grid`` points per motion variable; default 5 and the problem's ``[workspace] grid``)
    for every requirement, then one `solve_programme(specs, cuts, mode="exact")`, in a child
    process with a time limit. The grid of a requirement runs over the motion variables its
    sensitivities depend on (`tolalloc.workspace.search_dependencies`), the others at their
    nominal value: the full grid gives the same cuts, each repeated once per value of the
    variables left out. Cuts: scalar worst-case rows ``|J_r(q)|`` (one per pose); rss rows
    ``sum_r J_r(q)^2`` (one per pose); vector components (norm / angle), whose worst case is a
    maximum over directions: one cut ``|w . J_j(q)|`` per direction w of a fixed set per pose,
    the zonotope's maximising direction under the tightest and under the loosest tolerances and
    the 13 distinct directions (up to sign) of the 3x3x3 cube. That is what a programme solved
    once must do; the exchange instead takes the maximising direction under the current
    tolerances. A finite direction set only under-estimates the norm, so the single programme
    is a relaxation; its answer is checked with the workspace search.
(c) Whole processes: ``python -m tolalloc.cli allocate PROBLEM --json`` (certification on, the
    default) for the flagship, problems/six_joint_arm.toml, problems/panda_arm.toml and
    problems/panda_arm_full.toml (skipped with a printed line while the file does not exist):
    wall time, cpu time and peak resident memory of the process (GNU ``/usr/bin/time -v``;
    not ``os.wait4``/``RUSAGE_CHILDREN``, whose ``ru_maxrss`` keeps the size of the forking
    process across the exec), ``certified`` from its JSON; the flagship's process is run
    ``--repeat`` times (median), the others once. The in-run baseline is the import time of
    ``python -c "import casadi, cvxpy, numpy"`` (median of 5), and the ratio flagship
    allocate / import time. The children import this worktree's package (``PYTHONPATH``).

    python tests/benchmarks/bench_allocation.py [--repeat 3] [--skip-exchange] [--skip-single]
        [--skip-processes] [--grid N ...] [--single-timeout 60] [--problems NAME ...]
        [--allocate-timeout 900]

Targets: (a) flagship allocate after the model build < 0.5 s (warm, no certification);
(b) exchange >= 20x faster than the single programme, with the same answer; (c) flagship
allocate <= 3x the import time, certified; six-joint arm certified in <= 20 s; seven-axis arm
(panda_arm) certified in <= 120 s; an arm with >= 100 toleranced parameters certified in
<= 120 s and <= 4 GB. A target is "met" only when every one of its conditions holds (for (c):
certified AND within the limits).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from clock import Clock, problem_path

from tolalloc.allocation import RequirementOracle, allocate
from tolalloc.certification import forget_proofs
from tolalloc.errormodel import ErrorModel, WorkspaceBox, error_model
from tolalloc.measures import Target
from tolalloc.optimise import Cut, exchange, solve_programme
from tolalloc.problem import Problem, load_problem
from tolalloc.workspace import (
    WorkspaceSearch,
    forget_searches,
    grid_points,
    search_dependencies,
    workspace_maxima,
)
from tolalloc.zonotope import zonotope_max_norm

ROOT = Path(__file__).resolve().parents[2]
FLAGSHIP = ROOT / "problems" / "femoral_neck.toml"
PROBLEMS = ("femoral_neck", "six_joint_arm", "panda_arm", "panda_arm_full")
RATIO_TARGET = 20.0
FLAGSHIP_TARGET = 0.5  # [s]
IMPORT_RATIO_TARGET = 3.0
ARM_TARGET = 20.0  # [s]
SEVEN_AXIS_TARGET = 120.0  # [s]
LARGE_TARGET = 120.0  # [s]
LARGE_MEMORY = 4 * 2**30  # [bytes]
LARGE_PARAMETERS = 100
IMPORTS = "import casadi, cvxpy, numpy"


def repeated(function, repeat: int, before=None):
    """Median wall and cpu of ``repeat`` calls (``before()`` untimed before each); (wall, cpu,
    walls, the last result)."""
    walls, cpus, result = [], [], None
    for _ in range(repeat):
        if before is not None:
            before()
        with Clock() as clock:
            result = function()
        walls.append(clock.wall)
        cpus.append(clock.cpu)
    return statistics.median(walls), statistics.median(cpus), walls, result


def runs(values) -> str:
    return ", ".join(f"{v:.3f}" for v in values)


def choices_text(problem: Problem, choices) -> str:
    return " ".join(f"{p.name}={c}" for p, c in zip(problem.toleranced_parameters, choices,
                                                    strict=True))


def targets_of(problem: Problem, model: ErrorModel) -> list[Target]:
    """The target of every requirement, in the problem's order."""
    return [Target(model.component(r.output, r.component), r.method)
            for r in problem.requirements]


# ----------------------------------------------------------------------------- (a) exchange


@dataclass
class Exchanged:
    """What (b) compares against: the warm allocate, the pure exchange and its answer."""

    wall: float
    cpu: float
    pure_wall: float
    total_cost: float
    choices: list


def forget(model: ErrorModel) -> None:
    """Nothing a search or proof kept (the compiled functions stay with the model)."""
    forget_searches(model)
    forget_proofs(model)


def flagship_exchange(problem: Problem, model: ErrorModel, build_wall: float,
                      repeat: int) -> Exchanged:
    box = WorkspaceBox.of(problem)
    targets = targets_of(problem, model)
    with Clock() as cold:
        first = allocate(problem, model=model, certify=False)
    wall, cpu, walls, result = repeated(lambda: allocate(problem, model=model, certify=False),
                                        repeat, before=lambda: forget(model))
    with Clock() as kept:  # with what the call before kept (grid Jacobians, maxima)
        allocate(problem, model=model, certify=False)
    specs = problem.tolerance_specs
    forget(model)
    with Clock() as pure:
        search = WorkspaceSearch(model, box, targets, grid=problem.workspace.grid,
                                 starts=problem.workspace.starts)
        oracle = RequirementOracle(model, box, problem.requirements, search)
        exchanged = exchange(specs, oracle, mode="exact")
    maxima_wall, maxima_cpu, _, _ = repeated(
        lambda: workspace_maxima(model, box, result.tolerances, targets,
                                 grid=problem.workspace.grid, starts=problem.workspace.starts),
        repeat, before=lambda: forget_searches(model))
    solve_wall, solve_cpu, _, _ = repeated(
        lambda: solve_programme(specs, exchanged.cuts, mode="exact"), repeat)
    forget(model)
    with Clock() as certified_clock:
        certified = allocate(problem, model=model, certify=True)

    print(f"(a) flagship       {problem.name}: {model.n_toleranced} toleranced parameters, "
          f"{box.lower.size} motion variables, {len(problem.requirements)} requirements")
    print(f"model build        {build_wall:.3f} s wall (untimed below)")
    print(f"first allocate     {cold.wall:.3f} s wall, {cold.cpu:.3f} s cpu (cold: JIT "
          "compilation, the mapped functions, the grid Jacobians)")
    print(f"allocate, no cert  {wall:.3f} s wall, {cpu:.3f} s cpu (median of {len(walls)}: "
          f"{runs(walls)}; searches and proofs forgotten before each); {kept.wall:.3f} s with "
          "what the call before kept")
    print(f"  of which         exchange {result.seconds.get('exchange', float('nan')):.3f} s "
          f"({result.rounds} programme(s), {result.cuts} active cuts); the rest is the final "
          "search at the answer and the baseline's feasibility search")
    print(f"  pure exchange    {pure.wall:.3f} s wall, {pure.cpu:.3f} s cpu (exchange() with a "
          f"fresh oracle: {oracle.calls} oracle calls, {oracle.seconds:.3f} s in the oracle, "
          f"{exchanged.rounds} programme(s) in the rest)")
    print(f"  one full search  {maxima_wall:.3f} s wall, {maxima_cpu:.3f} s cpu "
          "(workspace_maxima of every requirement, from scratch)")
    print(f"  one programme    {solve_wall:.3f} s wall, {solve_cpu:.3f} s cpu "
          f"(solve_programme on the {len(exchanged.cuts)} active cuts)")
    print(f"  answer           cost {result.total_cost:.4g}: "
          f"{choices_text(problem, result.choices)}")
    same_first = first.total_cost == result.total_cost and first.choices == result.choices
    print(f"  cold = warm      {'yes' if same_first else 'NO'}")
    print(f"allocate, certify  {certified_clock.wall:.3f} s wall, {certified_clock.cpu:.3f} s "
          f"cpu; certification {certified.seconds.get('certification', float('nan')):.3f} s; "
          f"certified={certified.certified}; cost {certified.total_cost:.4g}")
    for note in certified.notes:
        print(f"  note             {note}")
    verdict = "met" if wall < FLAGSHIP_TARGET else "not met"
    print(f"target             flagship allocate after the model build < {FLAGSHIP_TARGET} s: "
          f"{verdict} ({wall:.3f} s warm, no certification; on cpu time "
          f"{'met' if cpu < FLAGSHIP_TARGET else 'not met'}, {cpu:.3f} s)")
    return Exchanged(wall, cpu, pure.wall, result.total_cost, list(result.choices))


# ----------------------------------------------------------------------------- (b) baseline


def cube_directions() -> np.ndarray:
    """The 13 distinct directions (up to sign) of the 26 of the 3x3x3 cube, unit length."""
    out = []
    for w in itertools.product((-1, 0, 1), repeat=3):
        w = np.array(w, dtype=float)
        if not w.any():
            continue
        first = w[np.flatnonzero(w)[0]]
        if first > 0:  # keep one of each antipodal pair
            out.append(w / np.linalg.norm(w))
    return np.array(out)


def dense_cuts(problem: Problem, model: ErrorModel, box: WorkspaceBox, grid: int
               ) -> tuple[list[Cut], list[tuple[str, list[str], int, int]]]:
    """Cuts of every requirement at every pose of the dense grid; (cuts, per requirement:
    label, grid variables, poses, cuts per pose)."""
    specs = problem.tolerance_specs
    tight = np.array([s.tightest for s in specs])
    loose = np.array([s.loosest for s in specs])
    components = [model.component(r.output, r.component) for r in problem.requirements]
    dependencies = search_dependencies(model, box, components)
    cube = cube_directions()
    cuts: list[Cut] = []
    counts = []
    for index, (requirement, component, columns) in enumerate(
            zip(problem.requirements, components, dependencies, strict=True)):
        columns = list(columns)
        poses = box.nominal_pose[None, :].copy()
        if columns:
            sub = grid_points(box.lower[columns], box.upper[columns], grid)
            poses = np.repeat(poses, sub.shape[0], axis=0)
            poses[:, columns] = sub
        jacobian = model.jacobian(box.points(poses))
        rows = jacobian[:, list(component.rows), :]  # (N, r, n)
        if requirement.method == "rss":
            coefficients = np.sum(rows**2, axis=1)[:, None, :]
            kind = "rss"
        elif not component.is_vector:
            coefficients = np.abs(rows[:, 0, :])[:, None, :]
            kind = "worst-case"
        else:
            w_tight = zonotope_max_norm(rows * tight).direction  # (N, 3)
            w_loose = zonotope_max_norm(rows * loose).direction
            directions = np.concatenate(
                [w_tight[:, None, :], w_loose[:, None, :],
                 np.broadcast_to(cube, (rows.shape[0], *cube.shape))], axis=1)  # (N, D, 3)
            coefficients = np.abs(np.einsum("ndr,nrj->ndj", directions, rows))
            kind = "worst-case"
        for k in range(coefficients.shape[0]):
            for c in coefficients[k]:
                cuts.append(Cut(index, kind, c, requirement.limit, pose=poses[k]))
        counts.append((component.label, [model.motion_names[c] for c in columns],
                       poses.shape[0], coefficients.shape[1]))
    return cuts, counts


def single_programme_child(grid: int) -> None:
    """Build the dense cuts and solve the single programme; one JSON line per phase."""
    problem = load_problem(FLAGSHIP)
    model = error_model(problem)
    box = WorkspaceBox.of(problem)
    rng = np.random.default_rng(0)
    for size in (1, 64, 128, 256, 512, 1024, 4096):  # warm-up: JIT and the mapped functions
        model.jacobian(box.points(box.lower + rng.random((size, box.lower.size))
                                  * (box.upper - box.lower)))
    solve_programme(problem.tolerance_specs, [], mode="exact")  # warm-up: solver imports
    with Clock() as build:
        cuts, counts = dense_cuts(problem, model, box, grid)
    print(json.dumps({"phase": "built", "build_wall": build.wall, "build_cpu": build.cpu,
                      "cuts": len(cuts), "counts": counts, "solve_from": time.time()}),
          flush=True)
    with Clock() as solve:
        single = solve_programme(problem.tolerance_specs, cuts, mode="exact")
    print(json.dumps({"phase": "solved", "solve_wall": solve.wall, "solve_cpu": solve.cpu,
                      "status": single.status, "total_cost": float(single.total_cost),
                      "choices": list(single.choices),
                      "tolerances": [float(t) for t in single.tolerances]}), flush=True)


def run_single_programme(grid: int, timeout: float) -> tuple[dict, dict | None, float, float]:
    """The single programme in a child process with a time limit; (built, solved, seconds,
    the time.time() the child ended)."""
    command = [sys.executable, str(Path(__file__).resolve()), "--single-child", str(grid)]
    clock = time.perf_counter()
    child = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=child_env())
    try:
        out, _ = child.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        child.kill()  # our own child, by its handle
        out, _ = child.communicate()
    seconds = time.perf_counter() - clock
    ended = time.time()
    phases = {}
    for line in out.splitlines():
        if line.startswith("{"):
            record = json.loads(line)
            phases[record["phase"]] = record
    return phases.get("built", {}), phases.get("solved"), seconds, ended


def report_single(problem: Problem, model: ErrorModel, reference: Exchanged | None, grid: int,
                  timeout: float) -> None:
    built, solved, seconds, ended = run_single_programme(grid, timeout)
    heading, claim = f"target (grid {grid})", f"exchange >= {RATIO_TARGET:.0f}x faster, same answer"
    print(f"(b) single programme over the dense grid ({grid} per motion variable; "
          f"child process, time limit {timeout:.0f} s)")
    if not built:
        print(f"  did not finish building its cuts in {seconds:.0f} s")
        print(f"{heading:<19}{claim}: "
              "not met (no answer in time)")
        return
    for label, variables, poses, per_pose in built["counts"]:
        print(f"  {label:<12} grid over {', '.join(variables) or '(none)'}: {poses} poses "
              f"x {per_pose} cut(s) = {poses * per_pose}")
    full = grid ** len(problem.motion_parameters)
    print(f"  total            {built['cuts']} cuts (the full {len(problem.motion_parameters)}-D "
          f"grid has {full} poses; it only repeats these cuts)")
    print(f"  build cuts       {built['build_wall']:.3f} s wall, {built['build_cpu']:.3f} s cpu")
    if solved is None:
        elapsed = ended - built["solve_from"]
        least = built["build_wall"] + elapsed
        print(f"  solve            not finished: stopped after {elapsed:.1f} s (time limit)")
        if reference is not None:
            print(f"  ratio            > {least / reference.wall:.0f}x wall against allocate "
                  f"({reference.wall:.3f} s), > {least / reference.pure_wall:.0f}x against "
                  f"the pure exchange (lower bounds: build + {elapsed:.1f} s of solve)")
        print(f"{heading:<19}{claim}: "
              "not met (no answer in time: the answer is not known to be the same)")
        return
    print(f"  solve            {solved['solve_wall']:.3f} s wall, {solved['solve_cpu']:.3f} s "
          f"cpu (status {solved['status']})")
    same = False
    if solved["status"] == "optimal":
        print(f"  answer           cost {solved['total_cost']:.4g}: "
              f"{choices_text(problem, solved['choices'])}")
        box = WorkspaceBox.of(problem)
        found = workspace_maxima(model, box, np.array(solved["tolerances"]),
                                 targets_of(problem, model), grid=problem.workspace.grid,
                                 starts=problem.workspace.starts)
        limits = np.array([r.limit for r in problem.requirements])
        ok = bool(np.all(found.values <= limits * (1 + 1e-9)))
        print(f"  its tolerances   meet every requirement over the continuous workspace "
              f"(search): {'yes' if ok else 'NO'} (largest error / limit "
              f"{float(np.max(found.values / limits)):.4f})")
        if reference is not None:
            same_cost = (abs(solved["total_cost"] - reference.total_cost)
                         <= 1e-9 * reference.total_cost)
            same_choices = list(solved["choices"]) == reference.choices
            same = same_cost and ok
            choices = ("identical" if same_choices
                       else "differ (an equal-cost tie)" if same_cost else "differ")
            print(f"  same answer      {'yes' if same else 'NO'}: cost "
                  f"{'equal' if same_cost else 'DIFFERENT'} (exchange "
                  f"{reference.total_cost:.4g}), choices {choices}")
    total = built["build_wall"] + solved["solve_wall"]
    if reference is None:
        print(f"  ratio            not measured (--skip-exchange); build + solve {total:.3f} s")
        return
    ratio = total / reference.wall
    cpu_ratio = (built["build_cpu"] + solved["solve_cpu"]) / reference.cpu
    print(f"  ratio            {ratio:.1f}x wall (build + solve {total:.3f} s / allocate "
          f"{reference.wall:.3f} s), {cpu_ratio:.1f}x cpu; solve alone "
          f"{solved['solve_wall'] / reference.wall:.1f}x; against the pure exchange "
          f"{total / reference.pure_wall:.1f}x")
    verdict = "met" if ratio >= RATIO_TARGET and same else "not met"
    print(f"{heading:<19}{claim}: "
          f"{verdict} ({ratio:.1f}x; same answer {'yes' if same else 'no'})")


# ----------------------------------------------------------------------------- (c) processes


def child_env() -> dict[str, str]:
    """The environment of the child processes: this worktree's package first."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


#: GNU time: the peak memory of the command alone. A child's own rusage (``os.wait4``) is no
#: good for that: ``ru_maxrss`` keeps the resident size of the process it was forked from (this
#: one, with its model) across the exec.
GNU_TIME = Path("/usr/bin/time")


@dataclass
class Run:
    """One child process: exit code, wall and cpu seconds, peak memory, its output."""

    code: int | None  #: None: killed at the time limit.
    wall: float
    cpu: float
    peak: int  #: Peak resident memory. [bytes]
    stdout: str
    stderr: str
    exact_peak: bool = True  #: False: ``os.wait4``'s, at least this process's size at the fork.


def _time_report(text: str) -> dict[str, str]:
    """``NAME: VALUE`` lines of ``time -v``."""
    out = {}
    for line in text.splitlines():
        name, _, value = line.strip().rpartition(": ")
        if name:
            out[name] = value
    return out


def run_measured(command: list[str], timeout: float | None = None) -> Run:
    """Run ``command`` (in its own process group, killed whole at ``timeout``); wall time, and
    the cpu time and peak resident memory of the command alone, by GNU time where there is one
    (else by ``os.wait4``, whose peak is only an upper bound, see :data:`GNU_TIME`)."""
    with tempfile.TemporaryDirectory(prefix="bench-allocation-") as directory:
        report = Path(directory) / "time.txt"
        timed = GNU_TIME.exists()
        wrapped = [str(GNU_TIME), "-v", "-o", str(report), *command] if timed else command
        with open(Path(directory) / "out", "w+b") as out, \
                open(Path(directory) / "err", "w+b") as err:
            start = time.perf_counter()
            child = subprocess.Popen(wrapped, stdout=out, stderr=err, env=child_env(), cwd=ROOT,
                                     start_new_session=True)
            killed = threading.Event()

            def kill() -> None:
                killed.set()
                os.killpg(child.pid, signal.SIGKILL)  # the group our own child leads

            timer = threading.Timer(timeout, kill) if timeout else None
            if timer is not None:
                timer.start()
            try:
                _, status, usage = os.wait4(child.pid, 0)
            finally:
                if timer is not None:
                    timer.cancel()
            wall = time.perf_counter() - start
            child.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
            out.seek(0)
            err.seek(0)
            stdout = out.read().decode(errors="replace")
            stderr = err.read().decode(errors="replace")
        code = None if killed.is_set() else child.returncode
        cpu, peak = usage.ru_utime + usage.ru_stime, usage.ru_maxrss * 1024
        fields = _time_report(report.read_text()) if timed and report.exists() else {}
        if "Maximum resident set size (kbytes)" in fields:
            peak = int(fields["Maximum resident set size (kbytes)"]) * 1024
            cpu = float(fields["User time (seconds)"]) + float(fields["System time (seconds)"])
            if code is not None and "Exit status" in fields:
                code = int(fields["Exit status"])
        else:
            timed = False
        return Run(code, wall, cpu, peak, stdout, stderr, exact_peak=timed)


def import_seconds(repeat: int = 5) -> tuple[float, float, list[float]]:
    """Median wall and cpu time of a process that only imports casadi, cvxpy and numpy, and
    the walls. [s]"""
    done = [run_measured([sys.executable, "-c", IMPORTS]) for _ in range(repeat)]
    walls = [r.wall for r in done]
    return statistics.median(walls), statistics.median(r.cpu for r in done), walls


@dataclass
class Allocated:
    """One ``tolalloc allocate --json`` process."""

    name: str
    parameters: int
    run: Run
    certified: bool
    document: dict | None
    repeat: int = 1  #: Processes run: wall and cpu are their medians, peak the largest.


def allocate_process(path: Path, timeout: float, repeat: int = 1) -> Allocated:
    """``repeat`` processes: the median wall time (the largest peak memory), the last one's
    output."""
    problem = load_problem(path)
    command = [sys.executable, "-m", "tolalloc.cli", "allocate", str(path), "--json"]
    done = [run_measured(command, timeout) for _ in range(repeat)]
    run = done[-1]
    if len(done) > 1:
        code = next((r.code for r in done if r.code != 0), run.code)
        run = Run(code, statistics.median(r.wall for r in done),
                  statistics.median(r.cpu for r in done), max(r.peak for r in done),
                  run.stdout, run.stderr, all(r.exact_peak for r in done))
    document = None
    if run.code == 0:
        try:
            document = json.loads(run.stdout)
        except json.JSONDecodeError:
            document = None
    certified = bool(document is not None and document.get("certified") is True)
    return Allocated(path.stem, len(problem.toleranced_parameters), run, certified, document,
                     repeat)


def print_process(found: Allocated) -> None:
    run = found.run
    state = ("killed at the time limit" if run.code is None
             else f"exit {run.code}" + ("" if run.code == 0 else ": " + " | ".join(
                 run.stderr.strip().splitlines()[-3:])))
    print(f"  {found.name:<16} {found.parameters:>4} parameters: {run.wall:7.2f} s wall, "
          f"{run.cpu:7.2f} s cpu, peak {'' if run.exact_peak else '<= '}"
          f"{run.peak / 2**20:.0f} MiB, certified="
          f"{found.certified} ({state}"
          + (f"; median of {found.repeat} processes)" if found.repeat > 1 else ")"))
    if found.document is not None:
        document = found.document
        print(f"  {'':<16} cost {document['total_cost']:.4g}, {document['rounds']} "
              f"programme(s), {document['cuts']} cuts; bound / limit: " + ", ".join(
                  f"{r['output']}.{r['component']} "
                  + ("-" if r["bound"] is None else f"{r['bound'] / r['limit']:.4g}")
                  + f" ({(r['proof'] or {}).get('method', 'no proof')})"
                  for r in document["requirements"]))
        for note in document.get("notes", []):
            print(f"  {'':<16} note: {note}")


def processes(names: list[str], timeout: float, flagship_repeat: int) -> None:
    """(c); the flagship's process is run ``flagship_repeat`` times (its ratio to the import
    time is a median against a median), every other once."""
    print("(c) tolalloc allocate PROBLEM --json, one fresh process each (certification on)")
    imports, imports_cpu, walls = import_seconds()
    print(f"  import baseline  {imports:.3f} s wall, {imports_cpu:.3f} s cpu (median of "
          f"{len(walls)}: {runs(walls)}) for python -c \"{IMPORTS}\"")
    done: dict[str, Allocated] = {}
    for name in names:
        path = problem_path(name)
        if not path.exists():
            print(f"  {name:<16} {path} does not exist (yet): skipped")
            continue
        found = allocate_process(path, timeout,
                                 flagship_repeat if path.stem == "femoral_neck" else 1)
        done[found.name] = found
        print_process(found)

    def verdict(found: Allocated | None, seconds: float, memory: float | None = None) -> str:
        if found is None:
            return "not measured"
        run = found.run
        ok = found.certified and run.wall <= seconds and (memory is None or run.peak <= memory)
        on_cpu = found.certified and run.cpu <= seconds and (memory is None
                                                              or run.peak <= memory)
        detail = (f"certified={found.certified}, {run.wall:.2f} s wall; on cpu time "
                  f"{'met' if on_cpu else 'not met'}, {run.cpu:.2f} s"
                  + ("" if memory is None else f", peak {run.peak / 2**30:.2f} GiB"))
        return f"{'met' if ok else 'not met'} ({found.name}: {detail})"

    flagship = done.get("femoral_neck")
    if flagship is None:
        print(f"target             flagship allocate <= {IMPORT_RATIO_TARGET:.0f}x the import "
              "time: not measured")
    else:
        ratio = flagship.run.wall / imports
        cpu_ratio = flagship.run.cpu / imports_cpu
        ok = flagship.certified and ratio <= IMPORT_RATIO_TARGET
        print(f"ratio              flagship allocate / import time = {ratio:.2f}x wall "
              f"({flagship.run.wall:.2f} s / {imports:.2f} s), {cpu_ratio:.2f}x cpu "
              f"({flagship.run.cpu:.2f} s / {imports_cpu:.2f} s)")
        print(f"target             flagship allocate <= {IMPORT_RATIO_TARGET:.0f}x the import "
              f"time, certified: {'met' if ok else 'not met'} ({ratio:.2f}x wall, certified="
              f"{flagship.certified}; on cpu time "
              f"{'met' if flagship.certified and cpu_ratio <= IMPORT_RATIO_TARGET else 'not met'}"
              f", {cpu_ratio:.2f}x)")
    print(f"target             six-joint arm certified <= {ARM_TARGET:.0f} s: "
          f"{verdict(done.get('six_joint_arm'), ARM_TARGET)}")
    print(f"target             seven-axis arm certified <= {SEVEN_AXIS_TARGET:.0f} s: "
          f"{verdict(done.get('panda_arm'), SEVEN_AXIS_TARGET)}")
    large = [found for found in done.values() if found.parameters >= LARGE_PARAMETERS]
    if not large:
        print(f"target             >= {LARGE_PARAMETERS}-parameter arm certified <= "
              f"{LARGE_TARGET:.0f} s and <= {LARGE_MEMORY / 2**30:.0f} GB: not measured (no "
              f"problem run has >= {LARGE_PARAMETERS} toleranced parameters)")
    for found in large:
        print(f"target             >= {LARGE_PARAMETERS}-parameter arm certified <= "
              f"{LARGE_TARGET:.0f} s and <= {LARGE_MEMORY / 2**30:.0f} GB: "
              f"{verdict(found, LARGE_TARGET, LARGE_MEMORY)}")


# ----------------------------------------------------------------------------- main


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="timed runs (median reported)")
    parser.add_argument("--grid", type=int, nargs="+", default=None,
                        help="grid points per motion variable of the single programme, one run "
                             "each (default: 5 and the problem's [workspace] grid)")
    parser.add_argument("--single-timeout", type=float, default=60.0,
                        help="time limit of each single programme (build + solve) [s]")
    parser.add_argument("--problems", nargs="+", default=list(PROBLEMS),
                        help="problems of (c), names under problems/ or paths "
                             "(default: %(default)s)")
    parser.add_argument("--allocate-timeout", type=float, default=900.0,
                        help="time limit of each allocate process of (c) [s]")
    parser.add_argument("--skip-exchange", action="store_true", help="skip (a)")
    parser.add_argument("--skip-single", action="store_true", help="skip (b)")
    parser.add_argument("--skip-processes", action="store_true", help="skip (c)")
    parser.add_argument("--single-child", type=int, default=None, help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.single_child is not None:
        single_programme_child(arguments.single_child)
        return
    load = os.getloadavg()
    print(f"load average       {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} "
          "cores (wall >> cpu below means the machine is shared)")

    reference = None
    if not (arguments.skip_exchange and arguments.skip_single):
        problem = load_problem(FLAGSHIP)
        with Clock() as build:
            model = error_model(problem)
        if not arguments.skip_exchange:
            reference = flagship_exchange(problem, model, build.wall, arguments.repeat)
        if not arguments.skip_single:
            grids = arguments.grid or sorted({min(5, problem.workspace.grid),
                                              problem.workspace.grid})
            for grid in grids:
                report_single(problem, model, reference, grid, arguments.single_timeout)
    if not arguments.skip_processes:
        processes(arguments.problems, arguments.allocate_timeout, arguments.repeat)
    load = os.getloadavg()
    print(f"load average       {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end")


if __name__ == "__main__":
    main()
