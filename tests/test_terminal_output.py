"""Output to a pipe at 80 columns (a CI log, `| less`, `| grep`): no identifier is ever cut,
an error is one line, `--json` is one clean document, and an unrelated output does not move
a worst case.

Independent references: docs/reference.md, "Commands" (errors are one line; tables never cut
an identifier; progress goes to stderr, `--json` prints one document on stdout), and the problem
files themselves for the identifiers (every parameter, chain, output and `output.component` name).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tolalloc.analysis import analyze
from tolalloc.problem import load_problem, loads_problem

ROOT = Path(__file__).resolve().parents[1]
FLAGSHIP = ROOT / "problems" / "femoral_neck.toml"
SIX_JOINT = ROOT / "problems" / "six_joint_arm.toml"


def run(*arguments: str) -> subprocess.CompletedProcess:
    """`tolalloc` with stdout and stderr to pipes, as rich sees a log: 80 columns."""
    env = {**os.environ, "COLUMNS": "80", "TERM": "dumb"}
    env.pop("FORCE_COLOR", None)
    return subprocess.run([sys.executable, "-m", "tolalloc.cli", *arguments], env=env,
                          capture_output=True, text=True, timeout=600)


def identifiers(path: Path) -> set[str]:
    """The names `check` shows: parameters, chains and outputs."""
    problem = load_problem(path)
    return ({p.name for p in problem.parameters} | set(problem.chains)
            | {o.name for o in problem.outputs})


def components(path: Path) -> set[str]:
    """The row labels of `analyze`: every ``output.component``."""
    problem = load_problem(path)
    return {f"{o.name}.{c}" for o in problem.outputs for c in o.components}


def whole(name: str, text: str) -> bool:
    """``name`` appears in ``text`` as a whole word (not cut, not glued to a neighbour)."""
    return re.search(rf"(?<![\w.]){re.escape(name)}(?![\w])", text) is not None


def assert_uncut(text: str, names: set[str]) -> None:
    assert "…" not in text, text  # rich's ellipsis: something was cut
    missing = sorted(name for name in names if not whole(name, text))
    assert not missing, (missing, text)


def table_cells(text: str, first: str) -> list[str]:
    """The cells of the table row whose first cell is ``first``."""
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("│ ").split("│")]
        if cells and cells[0] == first:
            return cells
    raise AssertionError(f"no row {first!r} in\n{text}")


@pytest.fixture(scope="module")
def flagship_runs() -> dict[str, subprocess.CompletedProcess]:
    return {
        "check": run("check", str(FLAGSHIP)),
        "sensitivity": run("sensitivity", str(FLAGSHIP), "--at", "g1=30"),
        "analyze": run("analyze", str(FLAGSHIP)),
        "allocate": run("allocate", str(FLAGSHIP)),
        "verify": run("verify", str(FLAGSHIP), "--samples", "2000"),
        "map": run("map", str(FLAGSHIP), "--x", "g2", "--y", "b2", "--resolution", "11"),
    }


def test_flagship_tables_keep_every_identifier_whole(flagship_runs) -> None:
    problem = load_problem(FLAGSHIP)
    for command, done in flagship_runs.items():
        assert done.returncode in (0, 4), (command, done.stderr)  # 4: verify's check failed
        assert "Traceback" not in done.stderr
    assert_uncut(flagship_runs["check"].stdout, identifiers(FLAGSHIP))
    labels = components(FLAGSHIP)
    motion = {p.name for p in problem.motion_parameters}
    assert_uncut(flagship_runs["analyze"].stdout, labels | motion)
    required = {f"{r.output}.{r.component}" for r in problem.requirements}
    assert_uncut(flagship_runs["verify"].stdout, required)
    assert_uncut(flagship_runs["map"].stdout, {n for n in labels
                                               if n.split(".")[0] in ("entry", "exit", "axis")})
    assert_uncut(flagship_runs["sensitivity"].stdout,
                 {p.name for p in problem.toleranced_parameters} | {o.name for o in
                                                                    problem.outputs})
    allocation = flagship_runs["allocate"].stdout
    assert_uncut(allocation, {p.name for p in problem.toleranced_parameters} | required | motion)
    for p in problem.toleranced_parameters:
        assert p.tolerance is not None
        chosen = table_cells(allocation, p.name)[3]
        assert chosen in {o.name for o in p.tolerance.options}, (p.name, chosen)


def test_six_joint_tables_keep_every_identifier_whole() -> None:
    done = run("check", str(SIX_JOINT))
    assert done.returncode == 0, done.stderr
    assert_uncut(done.stdout, identifiers(SIX_JOINT))
    analysis = run("analyze", str(SIX_JOINT), "--quiet")
    assert analysis.returncode == 0, analysis.stderr
    assert analysis.stderr == ""  # --quiet: no progress
    assert_uncut(analysis.stdout, components(SIX_JOINT) | {f"q{i}" for i in range(1, 7)})
    allocation = run("allocate", str(SIX_JOINT), "--no-certify")
    assert allocation.returncode == 0, allocation.stderr
    problem = load_problem(SIX_JOINT)
    assert_uncut(allocation.stdout, {p.name for p in problem.toleranced_parameters}
                 | {"tool_point.norm", "tool_axis.angle"})
    for p in problem.toleranced_parameters:
        assert p.tolerance is not None
        assert table_cells(allocation.stdout, p.name)[3] in {o.name for o in p.tolerance.options}


def test_an_error_is_one_line_however_long(tmp_path: Path) -> None:
    text = FLAGSHIP.read_text(encoding="utf-8").replace("range = [50, 150]",
                                                        "rnage = [50, 150]", 1)
    path = tmp_path / ("a_problem_file_with_a_rather_long_name_" * 3 + ".toml")
    path.write_text(text, encoding="utf-8")
    for arguments in (["check", str(path)], ["analyze", str(path), "--json"],
                      ["map", "--x", "la", "--y", "lb", "--resolution", "many"]):
        done = run(*arguments)
        assert done.returncode == 2, done.stderr
        lines = done.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    assert len(lines[0]) > 80 or "--resolution" in lines[0]
    done = run("check", str(path))
    assert done.stderr.splitlines()[0].endswith("did you mean 'range'?")
    assert len(done.stderr.splitlines()[0]) > 160  # longer than two 80-column lines


def test_json_stays_one_clean_document_with_progress_on_stderr() -> None:
    done = run("analyze", str(FLAGSHIP), "--json")
    assert done.returncode == 0, done.stderr
    document = json.loads(done.stdout)  # the whole of stdout is the document
    assert document["problem"] == "Femoral-neck navigation robot"
    for line in done.stderr.splitlines():  # occasional plain progress lines, if any
        assert line.startswith("analyze: "), line


def test_a_components_search_does_not_depend_on_the_other_outputs() -> None:
    """The six-joint arm with one extra, unrequired output (the tool's twist, which depends on
    the same six joints, so that its components shared one search with the others before):
    every worst case, rss and pose of the original components is the same."""
    text = SIX_JOINT.read_text(encoding="utf-8")
    plain = analyze(loads_problem(text, source="six.toml"), certify=False)
    extra = text.replace('tool_axis  = { frame = "tip" }',
                         'tool_axis  = { frame = "tip" }\ntool_twist = { twist = "tip" }')
    assert extra != text
    more = analyze(loads_problem(extra, source="six.toml"), certify=False)
    found = {(r.component.label, r.method): r for r in more.results}
    assert len(found) == len(plain.results) + 6
    for line in plain.results:
        other = found[line.component.label, line.method]
        assert other.worst_case == pytest.approx(line.worst_case, rel=1e-12), line.component
        np.testing.assert_allclose(other.at, line.at, rtol=0, atol=1e-9)
        assert other.rss == pytest.approx(line.rss, rel=1e-12)
