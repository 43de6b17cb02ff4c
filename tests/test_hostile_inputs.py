"""Hostile inputs through the command line: every mistake is the user's clear error.

Each case runs ``tolalloc`` as a real process (so that a hang is caught by a timeout, and the
temporary directory and the output are the process's own), in a private working directory and
a private ``TMPDIR``, with output to a pipe at 80 columns (the cases that only parse run
in-process, in a thread with the same timeout, to keep the suite fast). It must exit with the
documented code (2 for invalid input or usage) and one line on stderr naming the file or option
and what is wrong, with no traceback, nothing written outside the output directory (the working
directory is left as it was) and nothing left in the temporary directory.

Independent references: docs/reference.md, its exit codes and its table of limits (1 MiB input
files, 1000-character arguments, 50 levels of nesting, 1000 transforms per chain, 1e12 as the
largest magnitude, 1e7 search grid points, 1001 map points per variable, 100000 study cases, 4
jobs per CPU), ISO 286-1 (sizes up to 3150 mm) and ISO 492 (bores from 0.6 to 500 mm).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
FLAGSHIP = (ROOT / "problems" / "femoral_neck.toml").read_text(encoding="utf-8")
SIX_JOINT = (ROOT / "problems" / "six_joint_arm.toml").read_text(encoding="utf-8")
#: A hang is a failure: no refusal may take longer than this. [s]
TIMEOUT = 60


@dataclass
class Run:
    returncode: int
    stdout: str
    stderr: str
    seconds: float

    @property
    def lines(self) -> list[str]:
        return self.stderr.splitlines()


class Sandbox:
    """A private working directory and TMPDIR for one case."""

    def __init__(self, root: Path) -> None:
        self.dir = root / "work"
        self.tmp = root / "tmp"
        self.dir.mkdir()
        self.tmp.mkdir()

    def write(self, name: str, content: str | bytes) -> Path:
        path = self.dir / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
        return path

    def files(self) -> set[str]:
        return {str(p.relative_to(self.dir)) for p in self.dir.rglob("*")}

    def run(self, *arguments: str) -> Run:
        """``tolalloc`` as a process of its own (killed after TIMEOUT)."""
        env = {**os.environ, "TMPDIR": str(self.tmp), "COLUMNS": "80", "TERM": "dumb"}
        start = time.monotonic()
        done = subprocess.run([sys.executable, "-m", "tolalloc.cli", *arguments],
                              cwd=self.dir, env=env, capture_output=True, text=True,
                              timeout=TIMEOUT, stdin=subprocess.DEVNULL)
        return Run(done.returncode, done.stdout, done.stderr, time.monotonic() - start)


class InsideSandbox(Sandbox):
    """The same sandbox, with ``tolalloc`` run in this process (for the cases that only
    parse: much faster) in a thread that must end within TIMEOUT."""

    def __init__(self, root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
        super().__init__(root)
        monkeypatch.chdir(self.dir)
        monkeypatch.setenv("TMPDIR", str(self.tmp))
        monkeypatch.setenv("COLUMNS", "80")
        monkeypatch.setattr(tempfile, "tempdir", str(self.tmp))

    def run(self, *arguments: str) -> Run:
        from typer.testing import CliRunner

        from tolalloc.cli import app

        found: list[Any] = []
        start = time.monotonic()
        thread = threading.Thread(target=lambda: found.append(
            CliRunner().invoke(app, list(arguments))), daemon=True)
        thread.start()
        thread.join(TIMEOUT)
        assert not thread.is_alive(), f"tolalloc {arguments} hangs"
        result = found[0]
        return Run(result.exit_code, result.stdout, result.stderr, time.monotonic() - start)


@pytest.fixture
def sandbox(tmp_path: Path) -> Sandbox:
    return Sandbox(tmp_path)


@pytest.fixture
def inside(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Sandbox:
    return InsideSandbox(tmp_path, monkeypatch)


def assert_refused(sandbox: Sandbox, run: Run, *needles: str, before: set[str],
                   code: int = 2) -> str:
    """What a refused input must give (docs/reference.md, "Exit codes"); returns the message."""
    assert run.returncode == code, (run.returncode, run.stderr, run.stdout)
    assert "Traceback" not in run.stderr + run.stdout
    assert len(run.lines) == 1, run.stderr  # one line, whatever the width
    line = run.lines[0]
    assert line.startswith("error: "), line
    for needle in needles:
        assert needle in line, (needle, line)
    assert run.stdout == ""
    assert sandbox.files() == before, "something was written into the working directory"
    assert os.listdir(sandbox.tmp) == [], "something was left in the temporary directory"
    return line


def replaced(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new)


def nested_chains(depth: int) -> str:
    """A problem whose chains insert each other ``depth`` levels deep (defined from the
    deepest down, so that the insertions are followed in one descent)."""
    chains = "\n".join(f'c{i} = "c{i - 1} tx(lc)"' for i in range(depth, 0, -1))
    return replaced(FLAGSHIP, 'E_tip = "E tx(sleeve)"', f'{chains}\nc0 = "tx(lc)"\n'
                    'E_tip = "E tx(sleeve)"')


def doubling_chains(levels: int) -> str:
    """Chains that insert the previous one twice: 2**levels transforms."""
    chains = "\n".join(f'd{i} = "d{i - 1} d{i - 1}"' for i in range(1, levels + 1))
    return replaced(FLAGSHIP, 'E_tip = "E tx(sleeve)"', f'd0 = "tx(lc)"\n{chains}\n'
                    'E_tip = "E tx(sleeve)"')


def mkfifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


# --------------------------------------------------------------------------- input files

FILE_CASES: dict[str, tuple[Callable[[Sandbox], str], tuple[str, ...]]] = {
    # name: (make the file, return the argument; what the message must name)
    "dev_zero": (lambda s: "/dev/zero", ("/dev/zero", "character device",
                                          "not a regular file")),
    "named_pipe": (lambda s: str(mkfifo(s.dir / "pipe.toml").name),
                   ("pipe.toml", "named pipe", "not a regular file")),
    "directory": (lambda s: str((s.dir / "dir.toml").mkdir() or "dir.toml"),
                  ("dir.toml", "a directory")),
    "missing": (lambda s: "missing.toml", ("missing.toml", "no such file")),
    "newline_in_name": (lambda s: "bad\nname.toml", ("bad name.toml", "no such file")),
    "symlink_loop": (lambda s: (os.symlink("loop.toml", s.dir / "loop.toml"), "loop.toml")[1],
                     ("loop.toml", "cannot open the file")),
    "oversized": (lambda s: s.write("big.toml", FLAGSHIP + "#" * (1 << 20)).name,
                  ("big.toml", "larger than the 1 MiB", "at most 1 MiB")),
    "utf16": (lambda s: s.write("utf16.toml", FLAGSHIP.encode("utf-16")).name,
              ("utf16.toml", "UTF-16", "save the file as UTF-8")),
    "latin1": (lambda s: s.write("latin1.toml", "# Größe\n".encode("latin-1")).name,
               ("latin1.toml", "not UTF-8 text", "line 1")),
    "empty": (lambda s: s.write("empty.toml", "").name, ("empty.toml", "no parameters")),
    "binary": (lambda s: s.write("binary.toml", bytes(range(1, 32)) * 10).name,
               ("binary.toml", "TOML syntax error")),
    "toml_nesting": (lambda s: s.write("deep.toml", "x = " + "[" * 100_000 + "]" * 100_000)
                     .name, ("deep.toml", "nested too deeply")),
}


@pytest.mark.parametrize("case", list(FILE_CASES), ids=list(FILE_CASES))
def test_problem_file_that_cannot_be_read(sandbox: Sandbox, case: str) -> None:
    """Only regular UTF-8 files of at most 1 MiB are read; pipes and devices are refused at
    once (opened without blocking), never read until memory runs out or forever."""
    make, needles = FILE_CASES[case]
    argument = make(sandbox)
    before = sandbox.files()
    run = sandbox.run("check", argument)
    assert_refused(sandbox, run, *needles, before=before)
    assert run.seconds < TIMEOUT / 2


@pytest.mark.parametrize("transform", [
    lambda text: "\ufeff" + text,  # a UTF-8 byte-order mark (Windows editors write one)
    lambda text: text.replace("\n", "\r\n"),  # CRLF line ends
], ids=["bom", "crlf"])
def test_bom_and_crlf_are_accepted(sandbox: Sandbox, transform) -> None:
    path = sandbox.write("windows.toml", transform(FLAGSHIP).encode("utf-8"))
    run = sandbox.run("check", path.name, "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["problem"] == "Femoral-neck navigation robot"


# --------------------------------------------------------------------------- bounded parsing

PARSER_CASES: dict[str, tuple[str, tuple[str, ...]]] = {
    "10000_parentheses": (replaced(FLAGSHIP, 'tz(la) ty(lb) rz(g1) ry(b1)"',
                                   "tz(" + "(" * 10_000 + "la" + ")" * 10_000 +
                                   ') ty(lb) rz(g1) ry(b1)"'),
                          ("[chains.E]", "an argument of 20002 characters",
                           "at most 1000 are read", "characters)")),
    "60_parentheses": (replaced(FLAGSHIP, 'tz(la) ty(lb) rz(g1) ry(b1)"',
                                "tz(" + "(" * 60 + "la" + ")" * 60 + ') ty(lb) rz(g1) ry(b1)"'),
                       ("[chains.E]", "nested more than 50 levels deep")),
    "60_signs": (replaced(FLAGSHIP, 'tz(la) ty(lb) rz(g1) ry(b1)"',
                          "tz(" + "- " * 60 + 'la) ty(lb) rz(g1) ry(b1)"'),
                 ("[chains.E]", "nested more than 50 levels deep")),
    "chain_insertions_60_deep": (nested_chains(60), ("more than 50 levels deep",)),
    "chains_doubling": (doubling_chains(12), ("more than 1000 elementary transforms",)),
    "value_1e308": (replaced(FLAGSHIP, "la     = { value = 100,", "la     = { value = 1e308,"),
                    ("[parameters.la.value]", "too large", "1e+12 mm")),
    "value_1e300_m": (replaced(FLAGSHIP, "lc     = { value = 100,",
                               'lc     = { value = "1e300 m",'),
                      ("[parameters.lc.value]", "too large")),
    "range_1e308": (replaced(FLAGSHIP, "range = [50, 150], size = 200, tolerance = \"length\" }\n"
                             "lb", "range = [50, 1e308], size = 200, tolerance = \"length\" }\n"
                             "lb"), ("[parameters.la.range[1]]", "too large")),
    "value_nan": (replaced(FLAGSHIP, "la     = { value = 100,", "la     = { value = nan,"),
                  ("[parameters.la.value]", "finite")),
    "cost_1e300": (replaced(FLAGSHIP, "IT9 = 1.0 }\n\n[tolerances.joint]",
                            "IT9 = 1e300 }\n\n[tolerances.joint]"),
                   ("[tolerances.length.cost.IT9]", "too large")),
    "cost_model_overflow": (replaced(
        FLAGSHIP, "cost = { IT4 = 10.0, IT5 = 6.5, IT6 = 4.1, IT7 = 2.6, IT8 = 1.6, IT9 = 1.0 }",
        'cost = { model = "power", a = 0, b = 1, k = 200 }'),
        ("[tolerances.length.cost]", "the cost model overflows at the tolerance")),
    "cost_model_underflow": (replaced(
        FLAGSHIP, 'cost = { normal = 1.0, "6" = 1.5, "5" = 2.5, "4" = 4.0, "2" = 10.0 }',
        'cost = { model = "power", a = 0, b = 1, k = 300 }'),
        ("[tolerances.joint.cost]", "cannot be converted to radians")),
    "grid_too_fine": (replaced(SIX_JOINT, "grid = 5", "grid = 201"),
                      ("[workspace.grid]", "6 motion variables", "grid <= 14")),
    "iso492_bore_in_class": (replaced(FLAGSHIP, "size = 15 ", "size = 1000 "),
                             ("[tolerances.joint.size]", "bore")),
}


@pytest.mark.parametrize("case", list(PARSER_CASES), ids=list(PARSER_CASES))
def test_unbounded_or_overflowing_problem(inside: Sandbox, case: str) -> None:
    """Sizes and magnitudes have bounds: a located error, never a RecursionError, an
    exhausted memory or an overflow to inf/NaN deep in the model."""
    text, needles = PARSER_CASES[case]
    path = inside.write("hostile.toml", text)
    before = inside.files()
    line = assert_refused(inside, inside.run("check", path.name), "hostile.toml", *needles,
                          before=before)
    assert len(line) < 600  # a long input is cut in the message, not echoed whole


# --------------------------------------------------------------------------- options

OPTION_CASES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "map_resolution_3000": (("map", "--x", "la", "--y", "lb", "--resolution", "3000"),
                            ("[--resolution]", "from 2 to 1001")),
    "map_resolution_100000": (("map", "--x", "la", "--y", "lb", "--resolution", "100000"),
                              ("[--resolution]", "from 2 to 1001")),
    "report_resolution": (("report", "--resolution", "5000", "--out", "r"),
                          ("[--resolution]", "from 2 to 1001")),
    "catalogue_size": (("catalogue", "iso286", "--size", "5000"), ("[--size]", "3150 mm")),
    "catalogue_size_nan": (("catalogue", "iso286", "--size", "nan"), ("[--size]", "finite")),
    "catalogue_bore": (("catalogue", "iso492", "--bore", "0"), ("[--bore]", "500 mm")),
    "seed_negative": (("verify", "--seed", "-1", "--samples", "10"), ("[--seed]",)),
    "samples_zero": (("verify", "--samples", "0"), ("[--samples]",)),
    "at_malformed": (("sensitivity", "--at", "g1"), ("[--at]", "NAME=VALUE")),
    "at_too_large": (("sensitivity", "--at", "la=1e300"), ("[--at la]", "too large")),
    "unknown_command": (("analyse",), ("No such command 'analyse'",)),
    "missing_argument": (("map", "--x"), ("'--x' requires an argument",)),
    "not_an_integer": (("map", "--x", "la", "--y", "lb", "--resolution", "many"),
                       ("'--resolution'",)),
    "allocation_dev_zero": (("verify", "--allocation", "/dev/zero"),
                            ("/dev/zero", "[--allocation]", "character device")),
    "tolerances_dev_zero": (("map", "--x", "la", "--y", "lb", "--tolerances", "/dev/zero"),
                            ("[--tolerances]", "character device")),
}


@pytest.mark.parametrize("case", list(OPTION_CASES), ids=list(OPTION_CASES))
def test_option_out_of_bounds(inside: Sandbox, case: str) -> None:
    """Every option a user can set is checked, with its name in the one-line message."""
    arguments, needles = OPTION_CASES[case]
    before = inside.files()
    assert_refused(inside, inside.run(*arguments), *needles, before=before)


def test_allocation_json_that_is_a_pipe_nested_or_not_json(sandbox: Sandbox) -> None:
    mkfifo(sandbox.dir / "result.json")
    sandbox.write("deep.json", "[" * 100_000 + "]" * 100_000)
    sandbox.write("problem.json", FLAGSHIP)
    before = sandbox.files()
    for name, needles in (("result.json", ("named pipe",)),
                          ("deep.json", ("nested too deeply",)),
                          ("problem.json", ("not valid JSON", "line 1, column 2"))):
        run = sandbox.run("verify", "--allocation", name, "--samples", "10")
        assert_refused(sandbox, run, name, "[--allocation]", *needles, before=before)


# --------------------------------------------------------------------------- outputs

def test_report_output_places_are_checked_before_computing(sandbox: Sandbox) -> None:
    """`report --out` naming a file, a path under a file, an unwritable place or '' is
    refused at once (one line: no progress line, so nothing was computed), exit 2."""
    sandbox.write("taken", "a file")
    before = sandbox.files()
    for out, needles in (("taken", ("taken exists and is a file",)),
                         ("taken/report", ("taken is a file", "cannot be created under it")),
                         ("/proc/report", ("/proc/report cannot be created", "not writable")),
                         ("", ("an empty path",))):
        run = sandbox.run("report", "--out", out)
        assert_refused(sandbox, run, "[--out]", *needles, before=before)


def test_output_directory_whose_files_cannot_be_replaced(sandbox: Sandbox) -> None:
    """A named pipe where the journal or the lock goes would hang the run; a directory where
    report.md goes would fail after all the computing: both refused at once."""
    sandbox.write("arm.toml", FLAGSHIP)
    sandbox.write("study.toml", study_text(("requirements.axis.limit", "[0.02]")))
    for name in ("results.jsonl", ".lock"):
        (sandbox.dir / f"out_{name}").mkdir()
        mkfifo(sandbox.dir / f"out_{name}" / name)
    (sandbox.dir / "report" / "report.md").mkdir(parents=True)
    before = sandbox.files()
    for name in ("results.jsonl", ".lock"):
        run = sandbox.run("study", "study.toml", "--out", f"out_{name}")
        assert_refused(sandbox, run, "[--out]", f"out_{name}/{name} is not a regular file",
                       before=before)
    run = sandbox.run("report", "--out", "report")
    assert_refused(sandbox, run, "[--out]", "report/report.md is a directory", before=before)


def test_map_png_places_are_checked_before_computing(sandbox: Sandbox) -> None:
    (sandbox.dir / "figures").mkdir()
    before = sandbox.files()
    for png, needles in (("figures", ("figures is a directory",)),
                         ("nowhere/fig.png", ("the directory nowhere does not exist",)),
                         ("/proc/fig.png", ("not writable",)),
                         ("", ("an empty path",))):
        run = sandbox.run("map", "--x", "la", "--y", "lb", "--png", png)
        assert_refused(sandbox, run, "[--png]", *needles, before=before)


# --------------------------------------------------------------------------- studies

def study_text(*sweeps: tuple[str, str], extra: str = "") -> str:
    body = "".join(f'\n[[sweep]]\nkey = "{key}"\nvalues = {values}\n' for key, values in sweeps)
    return f'problem = "arm.toml"\n{extra}\n{body}'


STUDY_CASES: dict[str, tuple[str, tuple[str, ...], tuple[str, ...]]] = {
    # name: (study file, extra arguments, what the message must name)
    "nan_value": (study_text(("requirements.axis.limit", "[0.02, nan]")), (),
                  ("[sweep[0].values[1]]", "finite")),
    "inf_value": (study_text(("tolerances.joint.span", "[20, inf]")), (),
                  ("[sweep[0].values[1]]", "finite")),
    "million_cases": (study_text(*[("requirements.axis.limit", str([0.01 * (i + 1) for i in
                                                                    range(10)]))] +
                                 [(f"parameters.{p}.weight", str(list(range(1, 11))))
                                  for p in ("la", "lb", "lc", "lz2", "ly2")]), (),
                      ("[sweep]", "1e+06 cases", "at most 100000")),
    "jobs_in_file": (study_text(("requirements.axis.limit", "[0.02]"),
                                extra="[study]\njobs = 0\n"), (), ("[study.jobs]", "from 1 to")),
    "jobs_option": (study_text(("requirements.axis.limit", "[0.02]")), ("--jobs", "100000"),
                    ("[--jobs]", "from 1 to", "per CPU")),
    "out_is_the_study": (study_text(("requirements.axis.limit", "[0.02]")),
                         ("--out", "study.toml"), ("[--out]", "study.toml exists and is a file")),
    "scheduler_no_port": (study_text(("requirements.axis.limit", "[0.02]")),
                          ("--scheduler", "nonsense", "--out", "out"),
                          ("[--scheduler]", "no port number")),
    "scheduler_port_text": (study_text(("requirements.axis.limit", "[0.02]")),
                            ("--scheduler", "tcp://host:port", "--out", "out"),
                            ("[--scheduler]", "no port number")),
    "scheduler_protocol": (study_text(("requirements.axis.limit", "[0.02]")),
                           ("--scheduler", "http://host:8786", "--out", "out"),
                           ("[--scheduler]", "unknown protocol 'http'")),
    "scheduler_bad_ip": (study_text(("requirements.axis.limit", "[0.02]")),
                         ("--scheduler", "tcp://999.1.1.1:8786", "--out", "out"),
                         ("[--scheduler]", "999.1.1.1 is not an IPv4 address")),
}


@pytest.mark.parametrize("case", list(STUDY_CASES), ids=list(STUDY_CASES))
def test_invalid_study_is_refused_before_anything_runs(sandbox: Sandbox, case: str) -> None:
    """Refused before any case runs and before the output directory is created: a malformed
    scheduler address is one message at once (no Dask traceback, no wait)."""
    text, arguments, needles = STUDY_CASES[case]
    sandbox.write("arm.toml", FLAGSHIP)
    sandbox.write("study.toml", text)
    before = sandbox.files()
    run = sandbox.run("study", "study.toml", *arguments)
    assert_refused(sandbox, run, *needles, before=before)
    assert run.seconds < 15


# --------------------------------------------------------------------------- warnings

def test_nominal_value_and_at_outside_the_range_are_warned(sandbox: Sandbox) -> None:
    """Valid, so not refused (exit 0), but said: one warning line per value, the JSON on
    stdout untouched."""
    path = sandbox.write("outside.toml", replaced(FLAGSHIP, "g1     = { value = 5,",
                                                  "g1     = { value = 95,"))
    run = sandbox.run("check", path.name, "--json")
    assert run.returncode == 0, run.stderr
    assert run.lines == ["warning: outside.toml: [parameters.g1.value] the nominal value 95 "
                         "lies outside the range [-90, 90]; the workspace is the range, the "
                         "value is used only where the variable is held fixed (sensitivity, "
                         "maps)"]
    assert json.loads(run.stdout)["warnings"] == [run.lines[0].split("outside.toml: ")[1]]
    run = sandbox.run("sensitivity", "--at", "la=200", "--json")
    assert run.returncode == 0, run.stderr
    assert run.lines == ["warning: [--at la] 200 lies outside the range [50, 150]: the pose is "
                         "outside the workspace"]
    assert json.loads(run.stdout)["at"]["la"] == 200.0
    assert os.listdir(sandbox.tmp) == []
