"""`--xlsx PATH` on analyze, allocate, verify and study, and report.xlsx beside the report.

Independent reference: openpyxl's reader (not tolalloc's code) reads every sheet back, and each
cell is compared with the ``--json`` document printed by the same run (the report: with the JSON
documents written beside it by the same run). Numbers must be numeric cells (openpyxl writes
16 significant digits, so they are compared to 1e-15 relative), header rows frozen, the front
sheet must name the problem, the SHA-256 of its file (hashlib here) and the tolalloc version.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import openpyxl
import pytest
from typer.testing import CliRunner

import tolalloc
from tolalloc.cli import app
from tolalloc.problem import builtin_problem_path, component_quantity, load_problem

PROBLEM = load_problem()
UNITS = {"length": "mm", "angle": "deg"}


def run(*arguments: str, code: int = 0) -> dict[str, Any]:
    result = CliRunner().invoke(app, [str(a) for a in arguments])
    assert result.exit_code == code, result.output
    return json.loads(result.stdout)


def sheets(path: Path) -> dict[str, list[dict[str, Any]]]:
    """Every sheet as a list of {header: cell} rows; checks frozen headers and column widths."""
    book = openpyxl.load_workbook(path)
    out: dict[str, list[dict[str, Any]]] = {}
    for sheet in book:
        assert sheet.freeze_panes == "A2", sheet.title
        header = [c.value for c in sheet[1]]
        assert all(isinstance(h, str) and h for h in header), header
        for letter, dimension in sheet.column_dimensions.items():
            assert 4 <= dimension.width <= 62, (sheet.title, letter, dimension.width)
        rows = []
        for cells in sheet.iter_rows(min_row=2):
            rows.append(dict(zip(header, (c.value for c in cells), strict=True)))
        out[sheet.title] = rows
    return out


def same(cell: Any, value: Any) -> bool:
    """A cell equals a JSON value; a number must be a numeric cell, not text."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return cell == value
    assert isinstance(cell, int | float) and not isinstance(cell, bool), cell
    return cell == pytest.approx(value, rel=1e-15, abs=1e-300)


def unit_of(output: str, component: str) -> str:
    return UNITS[component_quantity(PROBLEM.output(output).kind, component)]


def check_front(rows: list[dict[str, Any]], command: str, document: dict[str, Any]) -> None:
    front = {row["item"]: row["value"] for row in rows}
    assert front["problem"] == PROBLEM.name
    assert front["sha256"] == hashlib.sha256(builtin_problem_path().read_bytes()).hexdigest()
    assert front["tolalloc"] == tolalloc.__version__
    assert front["command"] == command
    for key, value in document.items():
        if key in front and not isinstance(value, dict | list):
            assert same(front[key], value), key


def check_lines(rows: list[dict[str, Any]], lines: list[dict[str, Any]],
                columns: dict[str, Callable[[dict[str, Any]], Any]]) -> None:
    """Row i is line i: each column (a header's start) equals what its getter reads off the JSON
    line; the unit column is the component's unit in the file."""
    assert len(rows) == len(lines)
    for row, line in zip(rows, lines, strict=True):
        assert (row["output"], row["component"], row["method"]) == (
            line["output"], line["component"], line["method"])
        if "unit" in row:
            assert row["unit"] == unit_of(line["output"], line["component"])
        for start, getter in columns.items():
            header = next(h for h in row if h.startswith(start))
            assert same(row[header], getter(line)), (start, row[header], getter(line))


def check_poses(rows: list[dict[str, Any]], lines: list[dict[str, Any]]) -> None:
    motion = {p.name: UNITS[p.quantity] for p in PROBLEM.motion_parameters}
    check_lines(rows, lines, {f"{name} [{unit}]": (lambda line, n=name: line["at"][n])
                              for name, unit in motion.items()})


def check_tolerances(rows: list[dict[str, Any]], tolerances: dict[str, float]) -> None:
    assert [r["parameter"] for r in rows] == list(tolerances)
    for row in rows:
        assert same(row["tolerance"], tolerances[row["parameter"]])
        assert row["unit"] == UNITS[PROBLEM.parameter(row["parameter"]).quantity]


def check_analysis(book: dict[str, list[dict[str, Any]]], document: dict[str, Any],
                   prefix: str = "") -> None:
    lines = document["results"]
    check_lines(book[f"{prefix}Errors"], lines, {
        "worst case": lambda r: r["worst_case"], "bound": lambda r: r["bound"],
        "rss": lambda r: r["rss"], "limit": lambda r: r["limit"], "ok": lambda r: r["ok"]})
    check_poses(book[f"{prefix}Poses"], lines)
    names = list(document["tolerances"])
    check_lines(book[f"{prefix}Shares"], lines, {
        n: (lambda r, n=n: r["contributions"][n]) for n in names})
    check_tolerances(book[f"{prefix}Tolerances"], document["tolerances"])


def check_allocation(book: dict[str, list[dict[str, Any]]], document: dict[str, Any],
                     prefix: str = "") -> None:
    rows = book[f"{prefix}Allocation"]
    assert [r["parameter"] for r in rows] == list(document["parameters"])
    for row in rows:
        entry = document["parameters"][row["parameter"]]
        for header, key in (("kind", "kind"), ("size [mm]", "size"),
                            ("baseline choice", "baseline_choice"),
                            ("baseline tolerance", "baseline_tolerance"), ("chosen", "choice"),
                            ("tolerance", "tolerance"), ("cost", "cost"),
                            ("baseline cost", "baseline_cost")):
            assert same(row[header], entry[key]), (row["parameter"], header)
    check_lines(book[f"{prefix}Requirements"], document["requirements"], {
        "limit": lambda r: r["limit"], "allocated limit": lambda r: r["allocated_limit"],
        "worst case": lambda r: r["worst_case"],
        "bound": lambda r: r["bound"], "marginal cost": lambda r: r["marginal_cost"],
        "binding": lambda r: r["binding"]})
    check_poses(book[f"{prefix}Poses"], document["requirements"])


def check_verification(book: dict[str, list[dict[str, Any]]], document: dict[str, Any],
                       prefix: str = "") -> None:
    lines = document["requirements"]
    check_lines(book[f"{prefix}Verification"], lines, {
        "limit": lambda r: r["limit"], "max actual": lambda r: r["max_nonlinear"],
        "max linear": lambda r: r["max_linear"], "max |diff|": lambda r: r["max_difference"],
        "ok": lambda r: r["ok"], "violations": lambda r: r["violations"]})
    check_lines(book[f"{prefix}Within limit"], lines, {
        "within": lambda r: r["fraction_within"],
        "95% CI low": lambda r: r["fraction_ci95"][0],
        "95% CI high": lambda r: r["fraction_ci95"][1],
        "vertex actual": lambda r: r["vertex_check"]["nonlinear"],
        "vertex linear": lambda r: r["vertex_check"]["linear"],
        "vertex ok": lambda r: r["vertex_check"]["ok"]})
    check_tolerances(book[f"{prefix}Tolerances"], document["tolerances"])


def test_analyze_xlsx_equals_its_json(tmp_path: Path) -> None:
    path = tmp_path / "analyze.xlsx"
    document = run("analyze", "--json", "--xlsx", path)
    book = sheets(path)
    assert list(book) == ["Summary", "Errors", "Poses", "Shares", "Tolerances"]
    check_front(book["Summary"], "analyze", document)
    check_analysis(book, document)


def test_allocate_and_verify_xlsx_equal_their_json(tmp_path: Path) -> None:
    allocation = tmp_path / "allocate.json"
    document = run("allocate", "--json", "--no-certify", "--xlsx", tmp_path / "allocate.xlsx")
    allocation.write_text(json.dumps(document), encoding="utf-8")
    book = sheets(tmp_path / "allocate.xlsx")
    assert list(book) == ["Summary", "Allocation", "Requirements", "Poses"]
    check_front(book["Summary"], "allocate", document)
    check_allocation(book, document)
    checked = run("verify", "--allocation", allocation, "--samples", "3000", "--json", "--xlsx",
                  tmp_path / "verify.xlsx")
    book = sheets(tmp_path / "verify.xlsx")
    assert list(book) == ["Summary", "Verification", "Within limit", "Tolerances"]
    check_front(book["Summary"], "verify", checked)
    check_verification(book, checked)


def test_study_xlsx_equals_its_json(tmp_path: Path) -> None:
    study = tmp_path / "study.toml"
    study.write_text(f'problem = "{builtin_problem_path()}"\n[study]\ncertify = false\n'
                     '[[sweep]]\nkey = "requirements.axis.limit"\nvalues = [0.025, 0.03]\n',
                     encoding="utf-8")
    document = run("study", study, "--jobs", "1", "--out", tmp_path / "out", "--json", "--xlsx",
                   tmp_path / "study.xlsx")
    book = sheets(tmp_path / "study.xlsx")
    assert list(book) == ["Summary", "Cases"]
    front = {row["item"]: row["value"] for row in book["Summary"]}
    assert front["command"] == "study" and front["tolalloc"] == tolalloc.__version__
    assert front["sha256"] == hashlib.sha256(builtin_problem_path().read_bytes()).hexdigest()
    assert front["cases"] == document["cases"] == 2
    rows = book["Cases"]
    assert len(rows) == len(document["results"]) == 2
    for row, record in zip(rows, document["results"], strict=True):
        assert row["case"] == record["case"] and row["status"] == record["status"]
        assert same(row["requirements.axis.limit"], record["values"]["requirements.axis.limit"])
        assert same(row["total cost"], record["total_cost"])
        assert row["certified"] == record["certified"] and row["error"] == record["error"]


def test_report_writes_a_workbook_beside_its_markdown(tmp_path: Path) -> None:
    result = run("report", "--out", tmp_path, "--samples", "2000", "--resolution", "5",
                 "--json")
    assert str(tmp_path / "report.xlsx") in result["files"]
    book = sheets(tmp_path / "report.xlsx")
    documents = {name: json.loads((tmp_path / f"{name}.json").read_text(encoding="utf-8"))
                 for name in ("analyze", "allocate", "verify")}
    check_analysis(book, documents["analyze"], "analyze ")
    check_allocation(book, documents["allocate"], "allocate ")
    check_verification(book, documents["verify"], "verify ")


def test_missing_openpyxl_names_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                          ) -> None:
    """Without openpyxl: exit 2 and one line naming the xlsx extra."""
    import builtins

    real_import = builtins.__import__

    def no_openpyxl(name: str, *args: Any, **kwargs: Any) -> Any:
        if name.startswith("openpyxl"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_openpyxl)
    result = CliRunner().invoke(app, ["check"])  # unaffected
    assert result.exit_code == 0
    result = CliRunner().invoke(app, ["verify", "--samples", "100", "--xlsx",
                                      str(tmp_path / "v.xlsx")])
    assert result.exit_code == 2, result.output
    assert 'pip install "tolalloc[xlsx]"' in " ".join(result.output.split())
    assert not (tmp_path / "v.xlsx").exists()
