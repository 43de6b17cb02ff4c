"""Studies (`tolalloc study`): expansion, stable ids, validation, resume, backends.

Independent references: docs/reference.md, "Study files" (the journal's one JSON object a line
per finished case) and "Exit codes"; the answer of every
case is compared with `allocate` run directly on a problem file written with the case's values
substituted textually (not through `set_dotted`).

The cases are a small planar arm (two links, two joints, scalar requirements on the tip's x and
y: cheap to allocate), swept over the y limit and the joints' bearing span; one limit cannot be
reached (infeasible) and one span is invalid (negative), so that failures are exercised in the
same runs.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tolalloc.cli import EXIT_STUDY_FAILURES, app
from tolalloc.errors import ProblemError
from tolalloc.problem import loads_problem
from tolalloc.studies import (
    case_id,
    expand,
    load_study,
    parse_study,
    read_journal,
    run_study,
)

ARM = """\
[problem]
name = "planar arm (study tests)"

[parameters]
l1 = { value = 100, tolerance = "length" }
l2 = { value = 80, tolerance = "length" }
q1 = { value = 10, range = [-30, 30], tolerance = "joint" }
q2 = { value = 20, range = [0, 60], tolerance = "joint" }

[tolerances.length]
kind = "iso286"
grades = ["IT5", "IT6", "IT7", "IT8", "IT9"]
baseline = "IT7"
cost = { IT5 = 6.5, IT6 = 4.1, IT7 = 2.6, IT8 = 1.6, IT9 = 1.0 }

[tolerances.joint]
kind = "iso492"
classes = ["normal", "6", "5", "4", "2"]
size = 15
span = @SPAN@
baseline = "5"
cost = { normal = 1.0, "6" = 1.5, "5" = 2.5, "4" = 4.0, "2" = 10.0 }

[chains]
T = "rz(q1) tx(l1) rz(q2) tx(l2)"

[outputs]
tip = { point = "T" }

[[requirements]]
output = "tip"
component = "x"
limit = 0.1

[[requirements]]
output = "tip"
component = "y"
limit = @LIMIT@

[workspace]
grid = 4
"""
LIMIT_KEY, SPAN_KEY = "requirements.tip.y.limit", "tolerances.joint.span"
LIMITS = [0.001, 0.05, 0.1, 0.2]  # mm; 0.001 mm cannot be reached: infeasible
SPANS = [20, 40, -5]  # mm; -5 mm is not a valid span: error
TOTAL = len(LIMITS) * len(SPANS)


def base_text() -> str:
    return case_problem_text(0.1, 30)


def case_problem_text(limit: float, span: float) -> str:
    """The problem file of one case, written by hand (textual substitution)."""
    return ARM.replace("@LIMIT@", repr(limit)).replace("@SPAN@", repr(span))


def write_study(directory: Path, *, limits=LIMITS, spans=SPANS, name: str = "small",
                combine: str = "product", extra: str = "") -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "arm.toml").write_text(base_text(), encoding="utf-8")
    path = directory / f"{name}.toml"
    path.write_text(
        f'problem = "arm.toml"\nmode = "exact"\ncombine = "{combine}"\n{extra}\n'
        f'[[sweep]]\nkey = "{LIMIT_KEY}"\nvalues = {json.dumps(limits)}\n\n'
        f'[[sweep]]\nkey = "{SPAN_KEY}"\nvalues = {json.dumps(spans)}\n',
        encoding="utf-8")
    return path


def digest(records) -> dict[str, tuple]:
    """What must agree between runs: status, cost and every parameter's choice."""
    out = {}
    for record in records:
        cost = record["total_cost"]
        choices = tuple(sorted((name, p["choice"]) for name, p in record["parameters"].items()))
        out[record["case"]] = (record["status"], None if cost is None else round(cost, 9),
                               choices)
    return out


def journal_lines(path: Path) -> list[str]:
    data = path.read_bytes()
    assert data == b"" or data.endswith(b"\n"), "torn last line"
    return data.decode().splitlines()


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("study")


@pytest.fixture(scope="module")
def reference(study_dir):
    """One uninterrupted run on two local worker processes."""
    path = write_study(study_dir)
    result = run_study(load_study(path), jobs=2, out=study_dir / "reference")
    return result


# --------------------------------------------------------------------------- expansion and ids


def test_product_expansion_order_and_count(tmp_path):
    study = load_study(write_study(tmp_path))
    cases = study.cases()
    assert len(cases) == TOTAL
    # The last sweep varies fastest.
    assert [tuple(c.values.values()) for c in cases[:4]] == [
        (0.001, 20), (0.001, 40), (0.001, -5), (0.05, 20)]
    assert [c.index for c in cases] == list(range(TOTAL))
    assert len({c.id for c in cases}) == TOTAL


def test_zip_expansion(tmp_path):
    study = load_study(write_study(tmp_path, limits=[0.05, 0.1], spans=[20, 40],
                                   combine="zip"))
    assert [tuple(c.values.values()) for c in study.cases()] == [(0.05, 20), (0.1, 40)]


def test_case_ids_are_stable_and_independent_of_sweep_order(tmp_path):
    values = {"requirements.axis.limit": 0.02, "tolerances.joint.span": 20}
    # Pinned: a re-run (any process, any later version) must recognise this case.
    assert case_id(values) == "f8a0e2ee86ce"
    assert case_id(dict(reversed(list(values.items())))) == case_id(values)
    assert case_id({"requirements.axis.limit": 0.02, "tolerances.joint.span": 20.0}) == \
        case_id(values)
    assert case_id({"requirements.axis.limit": 0.02, "tolerances.joint.span": 30}) != \
        case_id(values)
    study = load_study(write_study(tmp_path))
    swapped = expand(tuple(reversed(study.sweeps)))
    assert {c.id for c in swapped} == {c.id for c in study.cases()}
    # Same ids in a fresh interpreter.
    code = ("from tolalloc.studies import case_id; print(case_id({'tolerances.joint.span': 20, "
            "'requirements.axis.limit': 0.02}))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert run.stdout.strip() == "f8a0e2ee86ce"


# --------------------------------------------------------------------------- invalid studies


BAD_STUDIES = [
    # (body after `problem = ...`, text the message must contain)
    ('[[sweep]]\nkey = "tolerances.joint.spam"\nvalues = [20]\n',
     ["sweep[0].key", "tolerances.joint.spam", "tolerances.joint.span"]),
    ('[[sweep]]\nkey = "workspace.grid"\nvalues = [3]\n[[sweep]]\n'
     'key = "requirements.tpi.y.limit"\nvalues = [0.02]\n',
     ["sweep[1].key", "requirements.tpi.y.limit", "requirements.tip.y.limit"]),
    ('[[sweep]]\nkey = "parametres.la.value"\nvalues = [90]\n',
     ["sweep[0].key", "parametres.la.value", "parameters"]),
    ('[[sweep]]\nkey = "tolerances.joint.span.x"\nvalues = [1]\n', ["sweep[0].key"]),
    ('[[sweeps]]\nkey = "workspace.grid"\nvalues = [3]\n', ["sweeps", "did you mean 'sweep'"]),
    ('[[sweep]]\nkey = "workspace.grid"\nvalus = [3]\n', ["sweep[0].valus", "values"]),
    ('[[sweep]]\nkey = "workspace.grid"\nvalues = []\n', ["sweep[0].values", "non-empty"]),
    ('[[sweep]]\nkey = "workspace.grid"\nvalues = [3, 3]\n', ["sweep[0].values", "repeats"]),
    ('[[sweep]]\nkey = "workspace.grid"\nvalues = [3]\n[[sweep]]\nkey = "workspace.grid"\n'
     'values = [4]\n', ["sweep[1].key", "twice"]),
    ('combine = "zip"\n[[sweep]]\nkey = "workspace.grid"\nvalues = [3, 4]\n[[sweep]]\n'
     'key = "tolerances.joint.span"\nvalues = [20]\n', ["sweep[1].values", "equal length"]),
    ('combine = "cartesian"\n[[sweep]]\nkey = "workspace.grid"\nvalues = [3]\n', ["combine"]),
    ('mode = "fast"\n[[sweep]]\nkey = "workspace.grid"\nvalues = [3]\n', ["mode", "exact"]),
    ('', ["sweep", "at least one"]),
]


@pytest.mark.parametrize(("body", "expected"), BAD_STUDIES)
def test_invalid_study_exits_2_naming_the_key(tmp_path, body, expected):
    (tmp_path / "arm.toml").write_text(base_text(), encoding="utf-8")
    path = tmp_path / "bad.toml"
    path.write_text('problem = "arm.toml"\n' + body, encoding="utf-8")
    with pytest.raises(ProblemError) as caught:
        load_study(path)
    for text in expected:
        assert text in str(caught.value)
    result = CliRunner().invoke(app, ["study", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    flat = " ".join(result.output.split())
    for text in expected:
        assert text in flat
    assert not (tmp_path / "out" / "results.jsonl").exists()  # nothing ran


def test_missing_problem_file_is_invalid(tmp_path):
    with pytest.raises(ProblemError, match="problem"):
        parse_study({"problem": "nope.toml", "sweep": [{"key": "workspace.grid",
                                                        "values": [3]}]},
                    source=str(tmp_path / "s.toml"))


# --------------------------------------------------------------------------- the journal


def test_torn_last_line_is_dropped_and_truncated(tmp_path):
    path = tmp_path / "results.jsonl"
    good = [json.dumps({"case": f"c{i}", "status": "optimal"}) + "\n" for i in range(2)]
    path.write_bytes("".join(good).encode() + b'{"case": "c2", "stat')
    records = read_journal(path)
    assert list(records) == ["c0", "c1"]
    assert path.read_bytes() == "".join(good).encode()


def test_duplicate_and_unreadable_lines_are_compacted(tmp_path):
    path = tmp_path / "results.jsonl"
    lines = [json.dumps({"case": "a", "n": 1}), "not json", json.dumps({"case": "b"}),
             json.dumps({"case": "a", "n": 2})]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    records = read_journal(path)
    assert list(records) == ["a", "b"] and records["a"]["n"] == 1
    assert [json.loads(line)["case"] for line in journal_lines(path)] == ["a", "b"]


# --------------------------------------------------------------------------- running


def test_reference_run_records_every_case_once(reference):
    document = reference.to_dict()
    assert document["cases"] == document["done"] == TOTAL
    lines = journal_lines(reference.out / "results.jsonl")
    assert len(lines) == TOTAL
    records = [json.loads(line) for line in lines]
    assert sorted(r["case"] for r in records) == sorted(c.id for c in reference.cases)
    by_values = {(r["values"][LIMIT_KEY], r["values"][SPAN_KEY]): r for r in records}
    for key in ("case", "values", "status", "total_cost", "parameters", "requirements",
                "error", "seconds"):
        assert all(key in r for r in records)
    # The invalid span is that case's error, the unreachable limit its infeasibility.
    for limit in LIMITS:
        bad = by_values[limit, -5]
        assert bad["status"] == "error" and "span" in bad["error"]
    for span in (20, 40):
        assert by_values[0.001, span]["status"] == "infeasible"
        for limit in LIMITS[1:]:
            assert by_values[limit, span]["status"] == "optimal"
    assert document["failed"] == len(LIMITS) + 2
    for name in ("results.csv", "summary.md", "pareto.png", "heatmap.png"):
        assert (reference.out / name).stat().st_size > 0
    header = (reference.out / "results.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["case", LIMIT_KEY, SPAN_KEY, "status", "total_cost"]
    assert "l1.choice" in header and "q2.tolerance" in header and "tip.y.worst_case" in header
    assert "pareto.png" in (reference.out / "summary.md").read_text()


def test_rerun_skips_finished_cases(reference):
    again = run_study(reference.study, jobs=1, out=reference.out)
    assert again.skipped == TOTAL and again.ran == 0
    assert len(journal_lines(reference.out / "results.jsonl")) == TOTAL


def test_every_case_equals_allocate_on_its_problem_file(reference, tmp_path):
    from tolalloc.allocation import allocate
    from tolalloc.errors import InfeasibleError

    records = {(r["values"][LIMIT_KEY], r["values"][SPAN_KEY]): r for r in reference.ordered()}
    for (limit, span), record in records.items():
        path = tmp_path / f"case_{record['case']}.toml"
        path.write_text(case_problem_text(limit, span), encoding="utf-8")
        try:
            problem = loads_problem(path.read_text(), source=str(path))
        except ProblemError:
            assert record["status"] == "error"
            continue
        try:
            direct = allocate(problem, mode="exact").to_dict()
        except InfeasibleError:
            assert record["status"] == "infeasible"
            continue
        assert record["status"] == "optimal"
        assert record["total_cost"] == pytest.approx(direct["total_cost"], rel=1e-9)
        assert {n: p["choice"] for n, p in record["parameters"].items()} == \
            {n: p["choice"] for n, p in direct["parameters"].items()}
        for ours, theirs in zip(record["requirements"], direct["requirements"], strict=True):
            assert ours["worst_case"] == pytest.approx(theirs["worst_case"], rel=1e-6)


def test_dask_cluster_gives_the_same_results(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    # The workers' scratch space in the test's directory, not dask-scratch-space in /tmp.
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None,
                                  local_directory=str(tmp_path / "scratch")) as cluster:
        result = run_study(reference.study, scheduler=cluster.scheduler_address,
                           out=tmp_path / "dask")
    assert result.to_dict()["backend"] == "dask"
    assert len(journal_lines(tmp_path / "dask" / "results.jsonl")) == TOTAL
    assert digest(result.ordered()) == digest(reference.ordered())


def test_killed_run_resumes_to_the_same_results(reference, study_dir):
    out = study_dir / "killed"
    command = [sys.executable, "-m", "tolalloc.cli", "study", str(reference.study.source),
               "--jobs", "1", "--out", str(out), "--json"]
    journal = out / "results.jsonl"
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    lines = 0
    try:
        while time.monotonic() < deadline and process.poll() is None:
            if journal.exists():
                lines = journal.read_bytes().count(b"\n")
                if lines >= 3:
                    break
            time.sleep(0.01)
        assert process.poll() is None, "the study finished before it could be killed"
        os.kill(process.pid, signal.SIGKILL)
    finally:
        process.wait(30)
    done = journal.read_bytes().count(b"\n")
    assert 1 <= done < TOTAL, done
    resumed = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert resumed.returncode == EXIT_STUDY_FAILURES, resumed.stderr  # some cases fail
    document = json.loads(resumed.stdout)
    assert document["cases"] == document["done"] == TOTAL
    assert document["skipped"] >= done and document["ran"] == TOTAL - document["skipped"]
    lines_after = journal_lines(journal)
    ids = [json.loads(line)["case"] for line in lines_after]
    assert len(ids) == len(set(ids)) == TOTAL
    assert digest(json.loads(line) for line in lines_after) == digest(reference.ordered())


def test_study_json_output_and_cli_exit_code_with_failures(reference):
    """A study that finishes with failed or infeasible cases exits with code 5
    (scripts can tell), and prints one summary line counting them."""
    result = CliRunner().invoke(app, ["study", reference.study.source, "--out",
                                      str(reference.out), "--json"])
    assert result.exit_code == EXIT_STUDY_FAILURES, result.output
    document = json.loads(result.stdout)
    assert {k: document[k] for k in ("cases", "done", "failed", "out")} == {
        "cases": TOTAL, "done": TOTAL, "failed": len(LIMITS) + 2, "out": str(reference.out)}
    table = CliRunner().invoke(app, ["study", reference.study.source, "--out",
                                     str(reference.out)])
    assert table.exit_code == EXIT_STUDY_FAILURES and "infeasible" in table.stdout
    summary = [line for line in table.stdout.splitlines() if line.startswith(f"{TOTAL} cases:")]
    assert len(summary) == 1, table.stdout
    assert re.fullmatch(
        rf"{TOTAL} cases: {TOTAL - len(LIMITS) - 2} optimal, 2 infeasible, {len(LIMITS)} "
        rf"error; 0 run now, {TOTAL} kept from earlier runs, [0-9.]+ s; exit code 5: "
        rf"{len(LIMITS) + 2} failed or infeasible \(see .*summary.md\)\.", summary[0])


def test_resuming_with_another_problem_or_mode_is_refused(tmp_path):
    out = tmp_path / "out"
    path = write_study(tmp_path / "s1", limits=[0.02], spans=[-5], name="one")
    run_study(load_study(path), jobs=1, out=out)
    run_study(load_study(path), jobs=1, out=out)  # the same study resumes
    relaxed = tmp_path / "s1" / "relaxed.toml"
    relaxed.write_text(path.read_text().replace('mode = "exact"', 'mode = "relaxed"'),
                       encoding="utf-8")
    with pytest.raises(ProblemError, match="another study: mode was 'exact', now 'relaxed'"):
        run_study(load_study(relaxed), jobs=1, out=out)


def test_uncertified_study_gives_the_same_answers_faster(reference, tmp_path):
    """`[study] certify = false` skips the proofs only: every case's status, cost and choices
    equal the certified reference run, and no case claims a proof."""
    path = write_study(tmp_path, extra="[study]\ncertify = false\n")
    study = load_study(path)
    assert study.certify is False
    result = run_study(study, jobs=1, out=tmp_path / "out")
    assert digest(result.ordered()) == digest(reference.ordered())
    assert all(not r.get("certified") for r in result.ordered() if r["status"] == "optimal")
    certified = [r for r in reference.ordered() if r["status"] == "optimal"]
    assert certified and all(r.get("certified") for r in certified)


def test_certify_setting_must_be_a_boolean(tmp_path):
    """A non-boolean `[study] certify` is invalid input (exit 2, naming the key)."""
    path = write_study(tmp_path, extra='[study]\ncertify = "no"\n')
    result = CliRunner().invoke(app, ["study", str(path)])
    assert result.exit_code == 2, result.output
    assert "study.certify" in result.output


@pytest.mark.parametrize("jobs", [1, 2, 3, 8])
def test_chunks_hold_every_case_once_with_neighbours_together(tmp_path, jobs):
    """Cases that differ only in a limit run next to each other (one worker then reuses its
    searches and proofs), every case exactly once, whatever the number of workers."""
    from tolalloc.studies import _chunks

    spans = [20, 24, 28, 32, 36, 40]
    limits = [0.05 + 0.01 * i for i in range(10)]
    study = load_study(write_study(tmp_path, limits=limits, spans=spans))
    chunks = _chunks(study, study.cases(), jobs)
    ids = [case.id for chunk in chunks for case in chunk]
    assert sorted(ids) == sorted(case.id for case in study.cases()) and len(set(ids)) == len(ids)
    order = [case.values[SPAN_KEY] for chunk in chunks for case in chunk]
    runs = [span for k, span in enumerate(order) if k == 0 or order[k - 1] != span]
    assert len(runs) == len(spans)  # each span's cases are contiguous


# --------------------------------------------------------------------------- exit codes, signals


@pytest.fixture
def private_tmp() -> Iterator[Path]:
    """An empty directory for a child's TMPDIR, with a short path: multiprocessing puts its
    sockets there, and a socket's path may not exceed 107 bytes (pytest's own directories,
    numbered per run, come close)."""
    directory = Path(tempfile.mkdtemp(prefix="tt-"))
    yield directory
    shutil.rmtree(directory, ignore_errors=True)


def run_cli(arguments: list[str], tmp: Path, **options) -> subprocess.CompletedProcess:
    """`tolalloc` as a process with a private, initially empty TMPDIR."""
    env = {**os.environ, "TMPDIR": str(tmp), "COLUMNS": "80"}
    return subprocess.run([sys.executable, "-m", "tolalloc.cli", *arguments], env=env,
                          capture_output=True, text=True, timeout=180, **options)


def test_every_case_infeasible_exits_5_with_the_journal_intact(tmp_path, private_tmp):
    """docs/reference.md, "Exit codes": a study that finishes with failed or infeasible cases
    exits with code 5 and a summary line counting them; the journal holds every case, once,
    as a whole line. Run in a private TMPDIR, which is empty afterwards (no tolalloc-jit-*, no
    pymp-*, nothing)."""
    path = write_study(tmp_path / "s", limits=[0.0001, 0.0002], spans=[20, 40], name="hopeless")
    tmp = private_tmp
    done = run_cli(["study", str(path), "--jobs", "2", "--out", str(tmp_path / "out")], tmp)
    assert done.returncode == EXIT_STUDY_FAILURES, done.stderr
    assert "Traceback" not in done.stderr + done.stdout
    summary = [line for line in done.stdout.splitlines() if line.startswith("4 cases:")]
    assert len(summary) == 1 and summary[0].startswith("4 cases: 4 infeasible; 4 run now, 0 kept")
    assert "exit code 5: 4 failed or infeasible" in summary[0]
    records = [json.loads(line) for line in journal_lines(tmp_path / "out" / "results.jsonl")]
    assert sorted(r["case"] for r in records) == sorted(c.id for c in load_study(path).cases())
    assert {r["status"] for r in records} == {"infeasible"}
    assert all(r["diagnosis"] for r in records)  # each says what cannot be reached
    assert os.listdir(tmp) == []


def test_sigterm_keeps_the_journal_and_says_how_to_resume(tmp_path, private_tmp):
    """SIGTERM stops a run as Ctrl-C does: exit 143, one line saying that the finished cases
    are kept and how to resume, workers stopped, the journal whole, nothing left in TMPDIR
    (no "leaked semaphore" warnings); running again finishes the study."""
    path = write_study(tmp_path / "s", limits=[0.05, 0.1, 0.15, 0.2, 0.25, 0.3], spans=[20, 40])
    tmp, out = private_tmp, tmp_path / "out"
    command = [sys.executable, "-m", "tolalloc.cli", "study", str(path), "--jobs", "1",
               "--out", str(out)]
    env = {**os.environ, "TMPDIR": str(tmp)}
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    journal = out / "results.jsonl"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and process.poll() is None:
        if journal.exists() and journal.read_bytes().count(b"\n") >= 1:
            break
        time.sleep(0.01)
    assert process.poll() is None, "the study finished before it could be stopped"
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 143, stderr
    assert "Traceback" not in stderr and "leaked" not in stderr
    assert (f"interrupted: SIGTERM: every finished case is kept in {journal}; run the same "
            "command to resume") in stderr.splitlines()
    kept = journal_lines(journal)  # whole lines only
    assert 1 <= len(kept) < 12
    assert os.listdir(tmp) == []
    resumed = run_cli(command[3:], tmp)
    assert resumed.returncode == 0, resumed.stderr
    assert len(journal_lines(journal)) == 12
    assert os.listdir(tmp) == []


def test_resuming_an_edited_problem_names_what_differs_and_fresh_starts_again(tmp_path):
    """Resuming compares the problem's content and the mode and says what differs; --fresh
    discards the old results instead of asking the user to delete files."""
    path = write_study(tmp_path / "s", limits=[0.1], spans=[20, 40])
    out = tmp_path / "out"
    run_study(load_study(path), jobs=1, out=out)
    problem = tmp_path / "s" / "arm.toml"
    problem.write_text(problem.read_text().replace("l1 = { value = 100,", "l1 = { value = 120,"),
                       encoding="utf-8")
    refused = CliRunner().invoke(app, ["study", str(path), "--out", str(out)])
    assert refused.exit_code == 2, refused.output
    message = refused.stderr.strip()
    assert "\n" not in message
    assert "holds results of another study: the problem's parameters.l1.value was 100.0, now " \
           "120.0; resuming would mix them" in message
    assert "expected --fresh to discard them and run every case again, or another --out" in \
        message
    fresh = CliRunner().invoke(app, ["study", str(path), "--out", str(out), "--fresh", "--json"])
    assert fresh.exit_code == 0, fresh.output
    document = json.loads(fresh.stdout)
    assert (document["ran"], document["skipped"], document["done"]) == (2, 0, 2)
    assert len(journal_lines(out / "results.jsonl")) == 2
    again = CliRunner().invoke(app, ["study", str(path), "--out", str(out), "--json"])
    assert again.exit_code == 0 and json.loads(again.stdout)["skipped"] == 2
