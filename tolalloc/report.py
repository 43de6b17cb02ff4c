"""Reports: analysis, allocation, verification and maps of a problem in one document.

:func:`write_report` gathers the results (computing those it is not given), draws the figures
(:mod:`tolalloc.figures`), builds the document section by section as a list of blocks (small
frozen dataclasses: headings, paragraphs, tables, code, figures) and writes it as Markdown with
PNG figures beside it, or as one self-contained HTML file, with the JSON documents it used.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .files import atomic_write, check_output_directory, check_replaceable
from .formatting import margin_text, pose_spans, pose_text
from .formatting import number as num
from .progress import report

if TYPE_CHECKING:
    from .analysis import AnalysisResult
    from .maps import ErrorMap, MapPairs
    from .problem import Problem

__all__ = ["FORMATS", "ReportResult", "default_report_dir", "write_report"]

FORMATS = ("md", "html")  #: Report formats: Markdown with PNG figures, or one HTML file.
DEFAULT_RESOLUTION = 81  #: Grid points per variable of the report's maps.


# --- blocks --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Heading:
    level: int
    text: str


@dataclass(frozen=True)
class Paragraph:
    text: str


@dataclass(frozen=True)
class Code:
    text: str


@dataclass(frozen=True)
class Table:
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    right: frozenset[str] = frozenset()  #: Columns aligned right (numbers).


@dataclass(frozen=True)
class Figure:
    name: str  #: File name of the PNG beside a Markdown report.
    caption: str
    data: bytes = field(repr=False)  #: The PNG.


Block = Heading | Paragraph | Code | Table | Figure


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]],
           right: Sequence[str] = ()) -> Table:
    return Table(tuple(header), tuple(tuple(str(c) for c in row) for row in rows),
                 frozenset(right))


def render_markdown(blocks: Sequence[Block]) -> str:
    """The blocks as Markdown (figures as links to their PNG files)."""
    lines: list[str] = []
    for block in blocks:
        match block:
            case Heading(level, text):
                lines += ["#" * level + " " + text, ""]
            case Paragraph(text):
                lines += [text, ""]
            case Code(text):
                lines += ["```text", text.rstrip("\n"), "```", ""]
            case Table(header, rows, right):
                lines.append("| " + " | ".join(header) + " |")
                lines.append("|" + "|".join("---:" if c in right else "---" for c in header)
                             + "|")
                lines += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |"
                          for row in rows]
                lines.append("")
            case Figure(name, caption, _):
                lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    return "\n".join(lines).rstrip() + "\n"


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 72rem;
       margin: 2rem auto; padding: 0 1rem; color: #1b1f24; line-height: 1.45; }
table { border-collapse: collapse; margin: 0.5rem 0 1.2rem; font-size: 0.9rem; }
th, td { border: 1px solid #c9d1d9; padding: 0.25rem 0.55rem; }
th { background: #f0f3f6; }
td.r, th.r { text-align: right; font-variant-numeric: tabular-nums; }
code, pre { background: #f6f8fa; font-size: 0.88rem; }
pre { padding: 0.6rem; overflow-x: auto; }
figure { margin: 1rem 0; } figure img { max-width: 100%; }
figcaption { font-style: italic; font-size: 0.9rem; }
"""


def _inline_html(text: str) -> str:
    escaped = html.escape(text, quote=False)
    escaped = re.sub(r"`([^`]+)`", r"<code>\1</code>", escaped)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", escaped)


def render_html(title: str, blocks: Sequence[Block]) -> str:
    """The blocks as one self-contained HTML page (figures embedded as base64 PNG)."""
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style></head><body>"]
    for block in blocks:
        match block:
            case Heading(level, text):
                parts.append(f"<h{level}>{_inline_html(text)}</h{level}>")
            case Paragraph(text):
                parts.append(f"<p>{_inline_html(text)}</p>")
            case Code(text):
                parts.append(f"<pre>{html.escape(text)}</pre>")
            case Table(header, rows, right):
                cls = [' class="r"' if c in right else "" for c in header]
                parts.append("<table><thead><tr>" + "".join(
                    f"<th{k}>{_inline_html(c)}</th>" for c, k in zip(header, cls, strict=True))
                    + "</tr></thead><tbody>")
                parts += ["<tr>" + "".join(f"<td{k}>{_inline_html(c)}</td>"
                                           for c, k in zip(row, cls, strict=True)) + "</tr>"
                          for row in rows]
                parts.append("</tbody></table>")
            case Figure(_, caption, data):
                encoded = base64.b64encode(data).decode("ascii")
                parts.append(f'<figure><img alt="{html.escape(caption)}" '
                             f'src="data:image/png;base64,{encoded}">'
                             f"<figcaption>{_inline_html(caption)}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


# --- the result and the problem's identity -------------------------------------------------------


@dataclass
class ReportResult:
    """Result of :func:`write_report`."""

    out: Path  #: The report's directory.
    report: Path  #: The report file (report.md or report.html).
    files: list[Path] = field(default_factory=list)  #: Every file written, report included.
    documents: dict[str, Any] = field(default_factory=dict, repr=False)  #: The JSON written.
    analysis: Any = field(default=None, repr=False)  #: The baseline AnalysisResult.
    allocation: Any = field(default=None, repr=False)  #: The AllocationResult (None: none).
    verification: Any = field(default=None, repr=False)  #: The VerifyResult (None: none).
    maps: list[Any] = field(default_factory=list, repr=False)  #: The ErrorMaps drawn.

    def to_dict(self) -> dict[str, Any]:
        return {"out": str(self.out), "report": str(self.report),
                "files": [str(f) for f in self.files]}


def slug(text: str) -> str:
    """A file-name slug: lower case letters, digits and underscores."""
    value = re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")
    return value or "problem"


def default_report_dir(problem: Problem) -> Path:
    """``reports/<slug>``: the problem file's stem, or the problem's name for a string."""
    source = problem.source
    if source and not source.startswith("<"):
        return Path("reports") / slug(Path(source).stem)
    return Path("reports") / slug(problem.name)


def source_text(problem: Problem) -> str:
    """The problem's file for a reader: the built-in one by name, others relative to the cwd."""
    from .problem import builtin_problem_path

    source = problem.source
    if not source or source.startswith("<"):
        return source or "<string>"
    path = Path(source)
    try:
        if path.resolve() == builtin_problem_path().resolve():
            return f"{path.name} (built into tolalloc)"
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except (OSError, ValueError):
        return str(path)


def problem_sha256(problem: Problem) -> tuple[str, str]:
    """SHA-256 of the problem file (or of its parsed data when it came from a string)."""
    source = problem.source
    if source and not source.startswith("<") and Path(source).is_file():
        return hashlib.sha256(Path(source).read_bytes()).hexdigest(), "file"
    text = json.dumps(problem.data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest(), "parsed data"


def versions() -> dict[str, str]:
    """Versions of tolalloc and of the numerical libraries that produced the numbers."""
    import platform
    from importlib import metadata

    from . import __version__

    out = {"tolalloc": __version__}
    for name, package in (("CasADi", "casadi"), ("cvxpy", "cvxpy"), ("Clarabel", "clarabel"),
                          ("HiGHS (highspy)", "highspy"), ("NumPy", "numpy"),
                          ("SciPy", "scipy"), ("matplotlib", "matplotlib")):
        try:
            out[name] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    out["Python"] = platform.python_version()
    return out


# --- gathering the results -----------------------------------------------------------------------


@dataclass
class _Settings:
    format: str
    seed: int
    samples: int | None
    mode: str
    resolution: int
    out: Path


@dataclass
class _Results:
    """Everything the document shows (computed or given), and the JSON documents of it."""

    problem: Problem
    baseline: AnalysisResult
    allocation: Any
    infeasible: Any
    verification: Any
    pairs: MapPairs
    maps: list[tuple[str, str, ErrorMap]]  #: (file name, caption, map)
    documents: dict[str, Any] = field(default_factory=dict)


def _gather(problem: Problem, settings: _Settings, say: Callable[[str], None],
            analysis: Any, allocation: Any, verification: Any) -> _Results:
    from .analysis import analyze
    from .errors import InfeasibleError
    from .maps import map_pairs

    baseline = analysis
    if baseline is None:
        say("analysing the baseline")
        baseline = analyze(problem)
    infeasible: Any = None
    if allocation is None and problem.requirements and any(
            s.is_optimised for s in problem.tolerance_specs):
        from .allocation import allocate

        say("allocating")
        try:
            allocation = allocate(problem, mode=settings.mode)  # type: ignore[arg-type]
        except InfeasibleError as error:
            infeasible = error
    if verification is None and allocation is not None:
        from .verify import verify

        say("verifying")
        options: dict[str, Any] = {"seed": settings.seed}
        if settings.samples is not None:
            options["samples"] = settings.samples
        binding = np.array([o.result.at for o in allocation.requirements], dtype=float)
        verification = verify(problem, allocation.tolerances,
                              extra_poses=binding.reshape(len(binding), -1), **options)
    say("mapping")
    pairs = map_pairs(problem)
    results = _Results(problem, baseline, allocation, infeasible, verification, pairs,
                       _maps(problem, pairs, allocation, settings))
    results.documents = _documents(results)
    return results


def _maps(problem: Problem, pairs: MapPairs, allocation: Any,
          settings: _Settings) -> list[tuple[str, str, ErrorMap]]:
    from .maps import error_map

    maps: list[tuple[str, str, ErrorMap]] = []
    for (x, y), outputs in pairs.requirements:
        sets = [("baseline", None)]
        if allocation is not None:
            sets.append(("allocated", allocation.tolerances))
        for label, tolerances in sets:
            item = error_map(problem, x, y, output=outputs, tolerances=tolerances,
                             resolution=settings.resolution)
            item.tolerance_source = label
            maps.append((f"map_worst_{label}_{x}_{y}.png",
                         f"Worst-case error of {', '.join(outputs)} over ({x}, {y}), "
                         f"{label} tolerances", item))
    if pairs.twist is not None:
        x, y = pairs.twist
        for name in (o.name for o in problem.outputs if o.kind == "twist"):
            item = error_map(problem, x, y, output=name, signed=True,
                             resolution=settings.resolution)
            maps.append((f"map_signed_{name}_{x}_{y}.png",
                         f"Signed error of {name} (every deviation at +tolerance, baseline) "
                         f"over ({x}, {y}): the form of the paper's Fig. 4", item))
    for file_name, _, item in maps:
        item.png = str(settings.out / file_name) if settings.format == "md" else None
    return maps


def _documents(results: _Results) -> dict[str, Any]:
    documents: dict[str, Any] = {"analyze": results.baseline.to_dict()}
    if results.allocation is not None:
        documents["allocate"] = results.allocation.to_dict()
    elif results.infeasible is not None:
        documents["allocate"] = {"status": "infeasible", "message": str(results.infeasible),
                                 "diagnosis": list(getattr(results.infeasible, "diagnosis",
                                                           []))}
    if results.verification is not None:
        documents["verify"] = results.verification.to_dict()
    documents["maps"] = [item.to_dict() for _, _, item in results.maps]
    return documents


# --- drawing -------------------------------------------------------------------------------------

CONTRIBUTIONS = "contributions.png"  #: File name of the contribution chart.


def _draw(results: _Results) -> dict[str, bytes]:
    """Every figure of the report, as PNG data by file name."""
    from .figures import contribution_figure, map_figure, png_bytes

    figures = {name: png_bytes(map_figure(item)) for name, _, item in results.maps}
    if results.problem.requirements:
        figures[CONTRIBUTIONS] = png_bytes(contribution_figure(
            results.problem, results.baseline, results.allocation))
    return figures


# --- the sections --------------------------------------------------------------------------------


def _header(results: _Results, stamp: str) -> list[Block]:
    problem, units = results.problem, results.problem.units
    blocks: list[Block] = [Heading(1, f"Tolerance report: {problem.name}")]
    if problem.reference:
        blocks.append(Paragraph(f"Reference: {problem.reference}."))
    blocks.append(Paragraph(
        f"Problem file {_source_span(problem)}; generated by tolalloc on {stamp}. Every value "
        f"is in the file's units: lengths in {units.length}, angles in {units.angle}."))
    summary = []
    if problem.requirements:
        violated = ", ".join(
            f"{r.component.label} {num(units.from_internal(r.worst_case, q), 4)} > "
            f"{num(units.from_internal(r.limit, q), 4)} {units.unit(q)}"
            for r in results.baseline.results if r.ok is False and r.limit is not None
            for q in [r.component.quantity])
        summary.append("The baseline tolerances " + (
            "meet every requirement" if results.baseline.ok
            else f"do **not** meet every requirement ({violated})") + ".")
    if results.allocation is not None:
        doc = results.documents["allocate"]
        line = f"The least-cost allocation costs {num(doc['total_cost'])}"
        if doc["baseline_cost"] is not None:
            line += f" (baseline {num(doc['baseline_cost'])})"
        line += (", proven over the whole workspace." if doc["certified"] else ".")
        summary.append(line)
    elif results.infeasible is not None:
        summary.append("The requirements **cannot be met**, even with the tightest options.")
    if results.verification is not None:
        summary.append("The nonlinear Monte Carlo check " + (
            "passes." if results.documents["verify"]["ok"] else "**fails**."))
    if summary:
        blocks.append(Paragraph("**Summary.** " + " ".join(summary)))
    return blocks


def _source_span(problem: Problem) -> str:
    """The problem file as a code span, with the note on the built-in problem outside it."""
    text = source_text(problem)
    note = " (built into tolalloc)"
    if text.endswith(note):
        return f"`{text.removesuffix(note)}`{note}"
    return f"`{text}`"


def _range_text(problem: Problem, value_range: tuple[float, float] | None,
                quantity: str) -> str:
    if value_range is None:
        return "-"
    low, high = (num(problem.units.from_internal(v, quantity)) for v in value_range)  # type: ignore[arg-type]
    return f"[{low}, {high}]"


def _problem_section(results: _Results) -> list[Block]:
    problem, units = results.problem, results.problem.units
    rows = []
    for p in problem.parameters:
        spec, unit = p.tolerance, units.unit(p.quantity)
        if spec is None:
            tol, base = "exact", "-"
            if p.joint is not None:  # a loop variable: held (actuated) or solved (passive)
                tol = f"{p.joint} joint" + ("" if p.is_motion else ", solved by the loops")
        else:
            tol = f"{spec.class_name or 'fixed'} ({spec.kind})"
            base = "-" if spec.baseline is None else (
                f"{spec.baseline_choice + ' = ' if spec.baseline_choice else ''}"
                f"{num(units.from_internal(spec.baseline, p.quantity))} {unit}")
        rows.append([p.name, p.quantity, f"{num(units.from_internal(p.value, p.quantity))} {unit}",
                     _range_text(problem, p.range, p.quantity), tol, base])
    chain_text = problem.data.get("chains", {}) if isinstance(problem.data, dict) else {}

    def chain(name: str, transforms: Sequence[Any]) -> str:
        written = chain_text.get(name)
        return written if isinstance(written, str) else " ".join(t.kind for t in transforms)

    blocks: list[Block] = [
        Heading(2, "1. The problem"),
        Paragraph("**Parameters.** A parameter with a range is a motion variable; the others "
                  "stay at their value."),
        _table(["parameter", "kind", "value", "range", "tolerance", "baseline"], rows,
               ["value", "baseline"]),
        Paragraph("**Chains** (elementary transforms, left to right from the base):"),
        Code("\n".join(f"{name} = {chain(name, ts)}" for name, ts in problem.chains.items())),
        Paragraph("**Outputs.**"),
        _table(["output", "kind", "chains", "components"],
               [[o.name, o.kind, ", ".join(o.chains), " ".join(o.components)]
                for o in problem.outputs]),
    ]
    if problem.requirements:
        blocks += [Paragraph("**Requirements.**"), _table(["requirement", "method", "limit"], [
            [f"{r.output}.{r.component}", r.method,
             f"{num(units.from_internal(r.limit, r.quantity))} {units.unit(r.quantity)}"]
            for r in problem.requirements], ["limit"])]
    if problem.loops:
        blocks += _loops_blocks(problem)
    blocks.append(Paragraph("**Workspace.** " + _workspace_text(problem)))
    return blocks


def _loops_blocks(problem: Problem) -> list[Block]:
    """The loop closures of a closed-loop mechanism (:mod:`tolalloc.loops`)."""
    return [
        Paragraph("**Loops.** The ends of each pair of chains coincide. The actuated variables "
                  "hold what the nominal mechanism commands at each workspace pose; the "
                  "passive ones are solved from the loops (the perturbed mechanism's pose "
                  "among them), and the first-order error follows from the implicit function "
                  "theorem."),
        _table(["loop", "kind", "chains", "rows"],
               [[loop.name, loop.kind, " = ".join(loop.chains), " ".join(loop.components)]
                for loop in problem.loops]),
    ]


def _workspace_text(problem: Problem) -> str:
    motion = problem.motion_parameters
    if not motion:
        return "No motion variables: one pose."
    from .closure import NOT_PROVEN

    proof = (f"; {NOT_PROVEN} (no bound)" if problem.loops
             else ", and a proven bound over the continuous box")
    return ("The box of " + ", ".join(
        f"{p.name} in {_range_text(problem, p.range, p.quantity)} "
        f"{problem.units.unit(p.quantity)}" for p in motion)
        + f"; first pass on a grid of {problem.workspace.grid} per variable, then local "
        f"refinement of the {problem.workspace.starts} best poses per component{proof}.")


def _component_unit(problem: Problem, output: str, component: str) -> str:
    return problem.component_unit(output, component)


def _pose(problem: Problem, pose: dict[str, float]) -> str:
    """A pose for a reader, without the search's round-off (see formatting.pose_text)."""
    return pose_text(pose, spans=pose_spans(problem.file_ranges()))


def _shares_text(contributions: dict[str, float]) -> str:
    shares = sorted(contributions.items(), key=lambda kv: -kv[1])[:3]
    return ", ".join(f"{n} {100 * s:.0f}%" for n, s in shares if s > 0)


def _baseline_section(results: _Results) -> list[Block]:
    problem, document = results.problem, results.documents["analyze"]
    tolerances = ", ".join(f"{n} = {num(v)}" for n, v in document["tolerances"].items())
    rows = []
    for line in document["results"]:
        ok = line["ok"]
        rows.append([f"{line['output']}.{line['component']}", line["method"],
                     num(line["worst_case"]), num(line["bound"]), num(line["limit"]),
                     _component_unit(problem, line["output"], line["component"]),
                     "-" if ok is None else ("yes" if ok else "**NO**"),
                     _pose(problem, line["at"]), _shares_text(line["contributions"])])
    blocks: list[Block] = [
        Heading(2, "2. Baseline analysis"),
        Paragraph(f"Baseline tolerances: {tolerances}. Worst case over the workspace "
                  "(`bound`: proven upper bound over the whole box)."),
        _table(["output.component", "method", "worst case", "bound", "limit", "unit", "ok",
                "at", "largest shares"], rows, ["worst case", "bound", "limit"]),
    ]
    if problem.requirements:
        verdict = ("meets every requirement" if results.baseline.ok
                   else "does **not** meet every requirement")
        blocks.append(Paragraph(f"The baseline {verdict}" + (
            " (proven over the whole workspace)." if results.baseline.certified else ".")))
    if results.baseline.conditioning is not None:
        from .closure import NOT_PROVEN

        blocks.append(Paragraph(f"{NOT_PROVEN.capitalize()}, so no bound is given; the "
                                f"{results.baseline.conditioning.note(problem)}."))
    return blocks


def _allocation_section(results: _Results, figures: dict[str, bytes]) -> list[Block]:
    problem = results.problem
    blocks: list[Block] = [Heading(2, "3. Allocation")]
    if results.allocation is not None:
        blocks += _allocation_blocks(problem, results.documents["allocate"])
    elif results.infeasible is not None:
        rows = [[f"{d['output']}.{d['component']}", d["method"], num(d["limit"]),
                 num(d["least_error"]), d.get("unit", ""),
                 ", ".join(f"{n} {100 * s:.0f}%" for n, s in d.get("dominant", []))]
                for d in results.documents["allocate"]["diagnosis"]]
        blocks += [Paragraph(f"**Infeasible:** {results.infeasible}."),
                   _table(["requirement", "method", "limit", "least error", "unit",
                           "dominated by"], rows, ["limit", "least error"])]
    else:
        blocks.append(Paragraph("Nothing to allocate (no requirement, or no tolerance class)."))
    if problem.requirements:
        blocks.append(Figure(CONTRIBUTIONS, "Share of each tolerance in each requirement's "
                             "worst case, at the pose attaining it: baseline and allocated",
                             figures[CONTRIBUTIONS]))
    return blocks


def _allocation_blocks(problem: Problem, doc: dict[str, Any]) -> list[Block]:
    text = (f"Least-cost tolerances (mode {doc['mode']}, status {doc['status']}): total cost "
            f"**{num(doc['total_cost'])}**")
    if doc["baseline_cost"] is not None:
        saving = doc["baseline_cost"] - doc["total_cost"]
        percent = 100 * saving / doc["baseline_cost"] if doc["baseline_cost"] else 0.0
        text += (f" against the baseline's {num(doc['baseline_cost'])} (baseline "
                 f"{'feasible' if doc['baseline_feasible'] else 'infeasible'}): a saving of "
                 f"{num(saving)} ({percent:.1f} %)")
    text += ". " + ("Every requirement is proven over the whole workspace (certified)."
                    if doc["certified"] else "Not certified over the whole workspace.")
    parameters = []
    for p in problem.toleranced_parameters:
        entry = doc["parameters"][p.name]
        parameters.append([p.name, entry.get("baseline_choice") or "-",
                           num(entry.get("baseline_tolerance")), num(entry.get("baseline_cost")),
                           entry["choice"] or "-", num(entry["tolerance"]),
                           problem.units.unit(p.quantity), num(entry["cost"])])
    largest = max([abs(r["marginal_cost"]) for r in doc["requirements"]
                   if r["marginal_cost"] is not None] or [0.0])

    def marginal(value: float | None) -> str:
        # Solver noise (below 1e-6 of the largest marginal cost) reads as zero.
        if value is not None and largest > 0 and abs(value) < 1e-6 * largest:
            return "≈0"
        return num(value)

    requirements = [[f"{r['output']}.{r['component']}", r["method"], num(r["limit"]),
                     num(r["worst_case"]), num(r["bound"]),
                     _component_unit(problem, r["output"], r["component"]),
                     "yes" if r["binding"] else "no", marginal(r["marginal_cost"]),
                     _pose(problem, r["at"])] for r in doc["requirements"]]
    blocks: list[Block] = [
        Paragraph(text),
        _table(["parameter", "baseline choice", "baseline tolerance", "baseline cost", "choice",
                "tolerance", "unit", "cost"], parameters,
               ["baseline tolerance", "baseline cost", "tolerance", "cost"]),
        Paragraph("Each requirement at the allocation: its worst case, the pose that attains it "
                  "(the binding pose when the requirement is active) and its marginal cost, the "
                  "cost saved per unit the limit is relaxed "
                  f"({doc.get('marginal_cost_source', 'exact')})."),
        _table(["requirement", "method", "limit", "worst case", "bound", "unit", "binding",
                "marginal cost", "at"], requirements,
               ["limit", "worst case", "bound", "marginal cost"]),
    ]
    blocks += [Paragraph(margin_text(f"{r['output']}.{r['component']}", r["allocated_limit"],
                                     r["limit"], _component_unit(problem, r["output"],
                                                                 r["component"])))
               for r in doc["requirements"]
               if r.get("allocated_limit") is not None and r["allocated_limit"] < r["limit"]]
    blocks += [Paragraph(f"Note: {note}.") for note in doc.get("notes", [])]
    return blocks



def _maps_section(results: _Results, figures: dict[str, bytes],
                  settings: _Settings) -> list[Block]:
    from .figures import is_constant

    blocks: list[Block] = [Heading(2, "4. Error maps")]
    if not results.maps:
        return [*blocks, Paragraph("No map: the problem has fewer than two motion variables.")]
    note = ("Each map sweeps two motion variables over their ranges on a "
            f"{settings.resolution} x {settings.resolution} grid, the other motion variables at "
            "their values. ▲ marks the largest value, ▼ the smallest; a dashed line is a "
            "requirement's limit.")
    if results.pairs.requirements:
        used = " and ".join(f"({x}, {y})" for (x, y), _ in results.pairs.requirements)
        note += (f" The worst-case maps of the required outputs use {used}: the pairs of "
                 "motion variables over which they vary most (over the other pairs they are "
                 "constant or nearly so).")
    blocks.append(Paragraph(note))
    for file_name, caption, item in results.maps:
        rows = []
        for c in item.components:
            flat = is_constant(c.values)
            rows.append([c.label, num(c.min),
                         "(constant)" if flat else _pose(item.problem, item.where(c.argmin)),
                         num(c.max),
                         "(constant)" if flat else _pose(item.problem, item.where(c.argmax)),
                         c.unit, num(c.limit)])
        blocks += [Figure(file_name, caption, figures[file_name]),
                   _table(["component", "min", "at min", "max", "at max", "unit", "limit"],
                          rows, ["min", "max", "limit"])]
    return blocks


def _verification_section(results: _Results) -> list[Block]:
    blocks: list[Block] = [Heading(2, "5. Verification")]
    if results.verification is None:
        return [*blocks, Paragraph("No verification (no allocation).")]
    doc = results.documents["verify"]
    focus = doc.get("focus_samples")
    text = (f"Nonlinear Monte Carlo check of the allocation: {doc['samples']} poses uniform "
            "over the workspace"
            + (f" and {focus} more at the binding and worst-case poses" if focus else "")
            + f", seed {doc['seed']}, deviations {doc.get('distribution', 'uniform')} inside "
            "the tolerances; the exact (nonlinear) error is compared with the first-order one. "
            "`vertex` is the exact error at the pose and deviation vertex of the linear worst "
            f"case. Result: **{'pass' if doc['ok'] else 'FAIL'}**.")
    rows = []
    for r in doc["requirements"]:
        vertex = r.get("vertex_check") or {}
        rows.append([f"{r['output']}.{r['component']}", num(r["limit"]), num(r["max_nonlinear"]),
                     num(r["max_linear"]), num(vertex.get("nonlinear")),
                     num(vertex.get("linear")), str(r.get("violations", "-")),
                     "yes" if r["ok"] else "**NO**"])
    table = _table(["requirement", "limit", "max nonlinear", "max linear", "vertex nonlinear",
                    "vertex linear", "violations", "ok"], rows,
                   ["limit", "max nonlinear", "max linear", "vertex nonlinear", "vertex linear",
                    "violations"])
    return [*blocks, Paragraph(text), table]


def _reproducibility_section(results: _Results, settings: _Settings,
                             stamp: str) -> list[Block]:
    problem = results.problem
    info = versions()
    sha, sha_of = problem_sha256(problem)
    width = max(len(k) for k in info) + 2
    lines = [f"{k + ':':<{width}}{v}" for k, v in info.items()]
    lines += [f"{'problem:':<{width}}{source_text(problem)}",
              f"{'SHA-256:':<{width}}{sha} (of the {sha_of})",
              f"{'seed:':<{width}}{settings.seed}",
              f"{'samples:':<{width}}{results.documents.get('verify', {}).get('samples', '-')}",
              f"{'mode:':<{width}}{settings.mode}",
              f"{'date:':<{width}}{stamp}",
              f"{'command:':<{width}}{_command(problem, settings)}"]
    names = ", ".join(f"`{n}`" for n in _json_names(results))
    return [Heading(2, "6. Reproducibility"), Code("\n".join(lines)),
            Paragraph("The numbers above come from the JSON documents beside this report: "
                      + names + ".")]


def _command(problem: Problem, settings: _Settings) -> str:
    command = "tolalloc report"
    if problem.source and not problem.source.startswith("<") and \
            not source_text(problem).endswith("(built into tolalloc)"):
        command += f" {source_text(problem)}"
    command += f" --out {settings.out} --format {settings.format} --seed {settings.seed}"
    if settings.samples is not None:
        command += f" --samples {settings.samples}"
    if settings.resolution != DEFAULT_RESOLUTION:
        command += f" --resolution {settings.resolution}"
    return command


_JSON_FILES = ("analyze.json", "allocate.json", "verify.json", "maps.json")


def _json_names(results: _Results) -> list[str]:
    return [name for name in _JSON_FILES if name.removesuffix(".json") in results.documents]


# --- writing -------------------------------------------------------------------------------------


def _write(results: _Results, blocks: Sequence[Block], figures: dict[str, bytes],
           settings: _Settings) -> list[Path]:
    """Every file of the report, each atomically: JSON, figures (Markdown), the report last."""
    out = settings.out
    files = [atomic_write(out / name, json.dumps(results.documents[name.removesuffix(".json")],
                                                 indent=2, allow_nan=False) + "\n")
             for name in _json_names(results)]
    workbook = _workbook(results, out)
    files += [workbook] if workbook is not None else []
    if settings.format == "md":
        files += [atomic_write(out / name, data) for name, data in figures.items()]
        files.append(atomic_write(out / "report.md", render_markdown(blocks)))
    else:
        files.append(atomic_write(out / "report.html", render_html(
            f"Tolerance report: {results.problem.name}", blocks)))
    return files


def _workbook(results: _Results, out: Path) -> Path | None:
    """``report.xlsx`` beside the report (the analyze, allocate and verify tables), when the
    xlsx extra (openpyxl) is installed; the report itself does not need it."""
    import importlib.util

    from . import __version__
    from .spreadsheet import front_sheet, report_sheets, write_workbook

    if importlib.util.find_spec("openpyxl") is None:
        return None
    problem = results.problem
    identity = {"problem": problem.name, "file": problem.source,
                "sha256": problem_sha256(problem)[0], "tolalloc": __version__,
                "command": "report"}
    return write_workbook(out / "report.xlsx", front_sheet(identity, {}),
                          report_sheets(problem, results.documents))


def _teller(progress: Callable[[str], None] | None) -> Callable[[str], None]:
    """Tell each stage to :mod:`tolalloc.progress` and to ``progress``, if given."""
    def say(message: str) -> None:
        report("report", step=message)
        if progress is not None:
            progress(message)

    return say


def write_report(
    problem: Problem,
    out_dir: str | Path | None = None,
    *,
    format: str = "md",
    seed: int = 0,
    samples: int | None = None,
    mode: str = "exact",
    resolution: int = DEFAULT_RESOLUTION,
    progress: Callable[[str], None] | None = None,
    analysis: AnalysisResult | None = None,
    allocation: Any = None,
    verification: Any = None,
) -> ReportResult:
    """Analyse, allocate, verify and map a problem; write the report with its figures.

    Parameters
    ----------
    problem
        The validated problem.
    out_dir
        Directory of the report (created; checked before anything is computed, see
        :func:`tolalloc.files.check_output_directory`); default :func:`default_report_dir`,
        ``reports/<problem file stem>/``.
    format
        ``"md"``: ``report.md`` with the PNG figures beside it; ``"html"``: one self-contained
        ``report.html`` (figures embedded as base64 PNG).
    seed, samples
        Of the Monte Carlo verification (``samples`` None: :func:`tolalloc.verify.verify`'s
        default).
    mode
        Allocation mode, ``"exact"`` or ``"relaxed"``.
    resolution
        Grid points per variable of the maps.
    progress
        Called with a short message before each stage.
    analysis, allocation, verification
        Results already computed for this problem (:func:`~tolalloc.analysis.analyze` of the
        baseline, :func:`~tolalloc.allocation.allocate`, :func:`~tolalloc.verify.verify` of
        the allocation); each one left out is computed here.

    Returns
    -------
    ReportResult
        The report's path, every file written and the results shown.

    Every file is written atomically; the JSON documents used (``analyze.json``,
    ``allocate.json``, ``verify.json``, ``maps.json``) are written beside the report.
    """
    from .errors import ProblemError

    if format not in FORMATS:
        raise ProblemError("unknown report format", key="--format", found=format,
                           expected='"md" or "html"')
    # The directory and the maps' resolution are checked before the work, so that a wrong
    # --out or --resolution fails at once.
    from .maps import check_resolution

    check_resolution(resolution)
    out = check_output_directory(out_dir if out_dir is not None else
                                 default_report_dir(problem), option="--out")
    check_replaceable(out, ("report.md", "report.html", *_JSON_FILES), option="--out")
    settings = _Settings(format, seed, samples, mode, resolution, out)
    results = _gather(problem, settings, _teller(progress), analysis, allocation, verification)
    out.mkdir(parents=True, exist_ok=True)
    figures = _draw(results)
    stamp = datetime.now(UTC).isoformat(timespec="seconds")
    blocks = [*_header(results, stamp), *_problem_section(results),
              *_baseline_section(results), *_allocation_section(results, figures),
              *_maps_section(results, figures, settings), *_verification_section(results),
              *_reproducibility_section(results, settings, stamp)]
    files = _write(results, blocks, figures, settings)
    return ReportResult(out=out, report=files[-1], files=files, documents=results.documents,
                        analysis=results.baseline, allocation=results.allocation,
                        verification=results.verification,
                        maps=[item for _, _, item in results.maps])
