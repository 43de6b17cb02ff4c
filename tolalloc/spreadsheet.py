"""Excel workbooks of results: ``--xlsx PATH`` on analyze, allocate, verify, study and report.

This is the only module that imports openpyxl (the ``xlsx`` extra). A workbook has a front sheet
(the problem's name and file, the file's SHA-256, the tolalloc version, the command and its
summary values) and one sheet per table that the terminal shows, built from the same JSON
documents that ``--json`` prints: numbers are stored as numbers in the file's units, units are
in the headers (or, where rows differ, in a ``unit`` column), header rows are frozen and columns
sized to their contents.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import ProblemError
from .files import atomic_write
from .problem import Problem

__all__ = [
    "SHEETS",
    "Sheet",
    "allocation_sheets",
    "analysis_sheets",
    "front_sheet",
    "report_sheets",
    "require_openpyxl",
    "study_sheets",
    "verification_sheets",
    "write_workbook",
]

MAX_WIDTH = 60  #: Widest column. [characters]
FRONT = "Summary"


@dataclass
class Sheet:
    """One table: a title (the sheet's name), a header row and rows of plain values."""

    title: str
    header: list[str]
    rows: list[list[Any]] = field(default_factory=list)


def write_workbook(path: str | Path, front: Mapping[str, Any], sheets: Sequence[Sheet]) -> Path:
    """Write an .xlsx workbook: the front sheet (key, value rows), then ``sheets``.

    Parameters
    ----------
    path
        The file to write (atomically).
    front
        Key -> value of the front sheet (scalars; lists are joined with ", ").
    sheets
        The tables.

    Raises
    ------
    ProblemError
        Without openpyxl: how to install the ``xlsx`` extra (key ``--xlsx``).
    """
    require_openpyxl()
    from openpyxl import Workbook
    from openpyxl.styles import Font

    book = Workbook()
    first = book.active
    assert first is not None
    pages = [Sheet(FRONT, ["item", "value"], [[k, _scalar(v)] for k, v in front.items()]),
             *sheets]
    for index, page in enumerate(pages):
        sheet = first if index == 0 else book.create_sheet()
        sheet.title = page.title[:31]
        sheet.append(page.header)
        for row in page.rows:
            sheet.append([_scalar(v) for v in row])
        for cell in sheet[1]:
            cell.font = Font(bold=True)
        sheet.freeze_panes = "A2"
        _widths(sheet, page)
    buffer = io.BytesIO()
    book.save(buffer)
    return atomic_write(path, buffer.getvalue())


def require_openpyxl() -> None:
    """Raise the one-line :class:`ProblemError` naming the xlsx extra when openpyxl is missing."""
    try:
        import openpyxl  # noqa: F401
    except ImportError:
        raise ProblemError("writing .xlsx needs openpyxl, which is not installed", key="--xlsx",
                           expected='pip install "tolalloc[xlsx]"') from None


def _scalar(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return ", ".join(str(v) for v in value)
    if isinstance(value, Mapping):
        return ", ".join(f"{k}={v}" for k, v in value.items())
    return value


def _widths(sheet: Any, page: Sheet) -> None:
    from openpyxl.utils import get_column_letter

    for column, title in enumerate(page.header, start=1):
        cells = [title, *(row[column - 1] for row in page.rows if column - 1 < len(row))]
        width = max(len(f"{c:.6g}" if isinstance(c, float) else str(_scalar(c))) for c in cells)
        sheet.column_dimensions[get_column_letter(column)].width = min(width + 2, MAX_WIDTH)


def _unit(problem: Problem, output: str, component: str) -> str:
    return problem.component_unit(output, component)


def _shared(units: Sequence[str]) -> str:
    """``[mm]`` when every row has that unit, else a pointer to the unit column."""
    distinct = set(units)
    return f"[{distinct.pop()}]" if len(distinct) == 1 else "[unit]"


def _poses(problem: Problem, lines: Sequence[Mapping[str, Any]], key: str = "at") -> Sheet:
    motion = [p for p in problem.motion_parameters]
    sheet = Sheet("Poses", ["output", "component", "method",
                            *(f"{p.name} [{problem.units.unit(p.quantity)}]" for p in motion)])
    for line in lines:
        sheet.rows.append([line["output"], line["component"], line["method"],
                           *(line[key].get(p.name) for p in motion)])
    return sheet


def _tolerances(problem: Problem, tolerances: Mapping[str, float]) -> Sheet:
    sheet = Sheet("Tolerances", ["parameter", "tolerance", "unit"])
    for name, value in tolerances.items():
        sheet.rows.append([name, value, problem.units.unit(problem.parameter(name).quantity)])
    return sheet


def analysis_sheets(problem: Problem, document: Mapping[str, Any]) -> list[Sheet]:
    """Sheets of ``analyze``: errors, poses, shares and the tolerances analysed."""
    lines = document["results"]
    units = [_unit(problem, r["output"], r["component"]) for r in lines]
    u = _shared(units)
    errors = Sheet("Errors", ["output", "component", "method", "unit", f"worst case {u}",
                              f"bound {u}", f"rss {u}", f"limit {u}", "ok", "largest shares"])
    names = list(document["tolerances"])
    shares = Sheet("Shares", ["output", "component", "method", *names])
    for line, unit in zip(lines, units, strict=True):
        top = sorted(line["contributions"].items(), key=lambda kv: -kv[1])[:3]
        errors.rows.append([line["output"], line["component"], line["method"], unit,
                            line["worst_case"], line["bound"], line["rss"], line["limit"],
                            line["ok"], ", ".join(f"{n} {100 * s:.0f}%" for n, s in top if s > 0)])
        shares.rows.append([line["output"], line["component"], line["method"],
                            *(line["contributions"][n] for n in names)])
    return [errors, _poses(problem, lines), shares, _tolerances(problem, document["tolerances"]),
            *_closure(document)]


def _closure(document: Mapping[str, Any]) -> list[Sheet]:
    """Closed loops (the document's ``closure``): what is proven and the condition numbers."""
    closure = document.get("closure")
    if not closure:
        return []
    condition = closure["condition"]
    sheet = Sheet("Loops", ["item", "value"])
    sheet.rows += [["loops", ", ".join(closure["loops"])], ["proof", closure["proof"]],
                   ["largest condition number [-]", condition["largest"]],
                   *([f"at {name}", value] for name, value in condition["at"].items()),
                   ["poses examined", condition["poses"]],
                   ["near-singular from [-]", condition["near_singular_from"]],
                   ["singular from [-]", condition["singular_from"]],
                   ["near-singular", closure["near_singular"]]]
    return [sheet]


def allocation_sheets(problem: Problem, document: Mapping[str, Any]) -> list[Sheet]:
    """Sheets of ``allocate``: the allocation per parameter, the requirements and poses."""
    allocation = Sheet("Allocation", ["parameter", "kind", "size [mm]", "baseline choice",
                                      "baseline tolerance", "chosen", "tolerance", "unit",
                                      "cost", "baseline cost"])
    for name, entry in document["parameters"].items():
        allocation.rows.append([name, entry.get("kind"), entry.get("size"),
                                entry.get("baseline_choice"), entry.get("baseline_tolerance"),
                                entry.get("choice"), entry.get("tolerance"),
                                problem.units.unit(problem.parameter(name).quantity),
                                entry.get("cost"), entry.get("baseline_cost")])
    lines = document["requirements"]
    units = [_unit(problem, r["output"], r["component"]) for r in lines]
    u = _shared(units)
    requirements = Sheet("Requirements", ["output", "component", "method", "unit",
                                          f"limit {u}", f"allocated limit {u}",
                                          f"worst case {u}", f"bound {u}",
                                          "marginal cost [cost per unit]", "binding"])
    for line, unit in zip(lines, units, strict=True):
        requirements.rows.append([line["output"], line["component"], line["method"], unit,
                                  line["limit"], line.get("allocated_limit"), line["worst_case"],
                                  line["bound"], line["marginal_cost"], line["binding"]])
    return [allocation, requirements, _poses(problem, lines), *_closure(document)]


def verification_sheets(problem: Problem, document: Mapping[str, Any]) -> list[Sheet]:
    """Sheets of ``verify``: the nonlinear and linear errors, the shares within the limits."""
    lines = document["requirements"]
    units = [_unit(problem, r["output"], r["component"]) for r in lines]
    u = _shared(units)
    errors = Sheet("Verification", ["output", "component", "method", "unit", f"limit {u}",
                                    f"max actual {u}", f"max linear {u}",
                                    f"max |diff| {u}", "ok", "violations"])
    within = Sheet("Within limit", ["output", "component", "method", "within [fraction]",
                                    "95% CI low [fraction]", "95% CI high [fraction]",
                                    f"vertex actual {u}", f"vertex linear {u}", "vertex ok"])
    for line, unit in zip(lines, units, strict=True):
        errors.rows.append([line["output"], line["component"], line["method"], unit,
                            line["limit"], line["max_nonlinear"], line["max_linear"],
                            line["max_difference"], line["ok"], line["violations"]])
        ci = line["fraction_ci95"] or [None, None]
        vertex = line["vertex_check"] or {}
        within.rows.append([line["output"], line["component"], line["method"],
                            line["fraction_within"], ci[0], ci[1], vertex.get("nonlinear"),
                            vertex.get("linear"), vertex.get("ok")])
    return [errors, within, _tolerances(problem, document["tolerances"])]


def front_sheet(identity: Mapping[str, Any], document: Mapping[str, Any]) -> dict[str, Any]:
    """The front sheet: ``identity`` (problem, file, sha256, version, command), then every
    plain value of the command's JSON document (totals, verdicts, settings)."""
    summary = {k: v for k, v in document.items() if k not in identity and _plain(v)}
    return {**identity, **summary}


def _plain(value: Any) -> bool:
    if isinstance(value, list | tuple):
        return all(not isinstance(v, Mapping | list | tuple) for v in value)
    return not isinstance(value, Mapping)


SHEETS = {"analyze": analysis_sheets, "allocate": allocation_sheets,
          "verify": verification_sheets}


def report_sheets(problem: Problem, documents: Mapping[str, Any]) -> list[Sheet]:
    """The sheets of a report: those of analyze, allocate and verify, titled by command."""
    sheets: list[Sheet] = []
    for command, build in SHEETS.items():
        document = documents.get(command)
        if not document or (command == "allocate" and "parameters" not in document):
            continue
        for sheet in build(problem, document):
            sheet.title = f"{command} {sheet.title}"
            sheets.append(sheet)
    return sheets


def study_sheets(document: Mapping[str, Any]) -> list[Sheet]:
    """The sheet of ``study``: one row per case (swept values, status, cost)."""
    keys = list(document["keys"])
    cases = Sheet("Cases", ["case", *keys, "status", "total cost", "certified", "error"])
    for record in document["results"]:
        cases.rows.append([record["case"], *(record["values"].get(k) for k in keys),
                           record["status"], record["total_cost"], record["certified"],
                           record["error"]])
    return [cases]
