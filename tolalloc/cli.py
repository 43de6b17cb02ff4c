"""The ``tolalloc`` command line: parses arguments, calls the library, renders results.

This is the only module that imports typer and rich. Numerical libraries are imported inside
the commands, so ``tolalloc --help`` starts instantly. Exit codes (spec §4): 0 success, 1
internal error, 2 invalid input or usage, 3 requirements cannot be met, 4 a check failed.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Optional

import typer

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from .analysis import AnalysisResult, SensitivityResult
    from .problem import Problem

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_INFEASIBLE, EXIT_CHECK = 0, 1, 2, 3, 4

app = typer.Typer(
    name="tolalloc",
    help="Least-cost manufacturing tolerances for kinematic chains, proven over the workspace.\n\n"
    "FILE may be left out: the femoral-neck robot built into the package is then used.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
catalogue_app = typer.Typer(help="Print catalogue values (ISO 286 IT grades, ISO 492 bearings).",
                            no_args_is_help=True)
app.add_typer(catalogue_app, name="catalogue")

FileArgument = Annotated[
    Optional[Path],  # noqa: UP045 (typer needs the Optional spelling on some versions)
    typer.Argument(help="Problem file (TOML); default: the built-in femoral-neck problem.",
                   show_default=False),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print one JSON document instead of "
                                          "tables.")]


def _console(stderr: bool = False) -> Console:
    from rich.console import Console

    return Console(stderr=stderr, highlight=False, soft_wrap=False)


def _run(action: Callable[[], int | None]) -> None:
    """Run a command body, turning tolalloc's errors into messages and exit codes."""
    from .errors import InfeasibleError, ProblemError, TolallocError

    try:
        code = action() or EXIT_OK
    except ProblemError as error:
        _console(stderr=True).print(f"[bold red]error:[/] {error}", markup=True,
                                    highlight=False)
        raise typer.Exit(EXIT_INPUT) from None
    except InfeasibleError as error:
        _render_infeasible(error)
        raise typer.Exit(EXIT_INFEASIBLE) from None
    except TolallocError as error:
        _console(stderr=True).print(f"error: {error}", markup=False)
        raise typer.Exit(EXIT_INTERNAL) from None
    raise typer.Exit(code)


def _print_json(document: Any) -> None:
    sys.stdout.write(json.dumps(document, indent=2, allow_nan=False) + "\n")


def _load(path: Path | None) -> Problem:
    from .problem import load_problem

    return load_problem(path)


def fmt(value: float | None, digits: int = 4) -> str:
    """A number for a table: 4 significant digits, '-' for None."""
    if value is None:
        return "-"
    if value == 0 or abs(value) < 1e-13:  # round-off of exact zeros
        return "0"
    return f"{value:.{digits}g}"


def _table(title: str, columns: Sequence[str], right: Sequence[str] = ()) -> Table:
    from rich.table import Table

    table = Table(title=title, title_justify="left", title_style="bold")
    for column in columns:
        table.add_column(column, justify="right" if column in right else "left")
    return table


def _unit(problem: Problem, quantity: str) -> str:
    return problem.units.length if quantity == "length" else problem.units.angle


def _pose_text(problem: Problem, pose: dict[str, float]) -> str:
    return ", ".join(
        f"{name}={fmt(value, 4)}" for name, value in pose.items()
    ) or "(no motion variables)"


# ---------------------------------------------------------------------------- check


def _check_document(problem: Problem) -> dict[str, Any]:
    units = problem.units
    parameters = []
    for p in problem.parameters:
        spec = p.tolerance
        entry: dict[str, Any] = {
            "name": p.name,
            "quantity": p.quantity,
            "value": units.from_internal(p.value, p.quantity),
            "range": None if p.range is None else [units.from_internal(v, p.quantity)
                                                   for v in p.range],
            "tolerance": None,
        }
        if spec is not None:
            entry["tolerance"] = {
                "class": spec.class_name,
                "kind": spec.kind,
                "baseline": None if spec.baseline is None else units.from_internal(
                    spec.baseline, p.quantity),
                "baseline_choice": spec.baseline_choice,
                "tightest": units.from_internal(spec.tightest, p.quantity),
                "loosest": units.from_internal(spec.loosest, p.quantity),
                "options": {o.name: units.from_internal(o.tolerance, p.quantity)
                            for o in spec.options} or None,
            }
        parameters.append(entry)
    return {
        "problem": problem.name,
        "file": problem.source,
        "units": {"length": units.length, "angle": units.angle},
        "parameters": parameters,
        "motion_variables": [p.name for p in problem.motion_parameters],
        "chains": {name: " ".join(f"{t.kind}(...)" for t in ts)
                   for name, ts in problem.chains.items()},
        "outputs": {o.name: {"kind": o.kind, "chains": list(o.chains),
                             "components": list(o.components)} for o in problem.outputs},
        "requirements": [
            {"output": r.output, "component": r.component, "method": r.method,
             "limit": units.from_internal(r.limit, r.quantity)}
            for r in problem.requirements
        ],
        "workspace": {"grid": problem.workspace.grid, "starts": problem.workspace.starts},
        "valid": True,
    }


@app.command()
def check(file: FileArgument = None, json_output: JsonOption = False) -> None:
    """Validate a problem file and summarise it."""

    def body() -> None:
        problem = _load(file)
        document = _check_document(problem)
        if json_output:
            _print_json(document)
            return
        console = _console()
        console.print(f"[bold]{problem.name}[/]  ({problem.source}): valid")
        table = _table("Parameters", ["name", "kind", "value", "range", "tolerance", "baseline",
                                      "options"], right=["value"])
        for p in document["parameters"]:
            unit = problem.units.length if p["quantity"] == "length" else problem.units.angle
            tol = p["tolerance"]
            table.add_row(
                p["name"], p["quantity"], f"{fmt(p['value'])} {unit}",
                "-" if p["range"] is None else f"[{fmt(p['range'][0])}, {fmt(p['range'][1])}]",
                "exact" if tol is None else f"{tol['class'] or 'fixed'} ({tol['kind']})",
                "-" if tol is None or tol["baseline"] is None else
                f"{tol['baseline_choice'] or ''} {fmt(tol['baseline'])} {unit}".strip(),
                "-" if tol is None else _options_text(tol, unit),
            )
        console.print(table)
        chains = _table("Chains", ["name", "transforms"])
        for name, transforms in problem.chains.items():
            chains.add_row(name, " ".join(f"{t.kind}" for t in transforms))
        console.print(chains)
        outputs = _table("Outputs", ["name", "kind", "chains", "components"])
        for o in problem.outputs:
            outputs.add_row(o.name, o.kind, ", ".join(o.chains), " ".join(o.components))
        console.print(outputs)
        requirements = _table("Requirements", ["output", "component", "method", "limit"],
                              right=["limit"])
        for r in problem.requirements:
            requirements.add_row(r.output, r.component, r.method,
                                 f"{fmt(problem.to_file_units(r.limit, r.quantity))} "
                                 f"{_unit(problem, r.quantity)}")
        console.print(requirements)
        motion = ", ".join(p.name for p in problem.motion_parameters) or "none"
        console.print(f"Workspace: motion variables {motion}; grid {problem.workspace.grid} "
                      f"per variable, {problem.workspace.starts} refined starts per component.")

    _run(body)


def _options_text(tolerance: dict[str, Any], unit: str) -> str:
    options = tolerance["options"]
    span = f"{fmt(tolerance['tightest'], 3)}-{fmt(tolerance['loosest'], 3)} {unit}"
    if not options:
        return span
    names = list(options)
    return f"{len(names)}: {names[0]}..{names[-1]}, {span}"


# ---------------------------------------------------------------------------- catalogue


@catalogue_app.command("iso286")
def catalogue_iso286(
    size: Annotated[float, typer.Option("--size", help="Nominal size. [mm]")],
    json_output: JsonOption = False,
) -> None:
    """ISO 286-1 standard tolerance grades IT01...IT18 at a nominal size."""

    def body() -> None:
        from .catalogues import iso286_table

        document = iso286_table(size)
        if json_output:
            _print_json(document)
            return
        low, high = document["range"]
        table = _table(f"ISO 286-1 standard tolerances, nominal size {fmt(size)} mm "
                       f"(over {fmt(low)} up to and including {fmt(high)} mm), µm",
                       ["grade", "tolerance (µm)"], right=["tolerance (µm)"])
        for grade, value in document["grades"].items():
            table.add_row(grade, "not defined" if value is None else fmt(value, 6))
        _console().print(table)

    _run(body)


@catalogue_app.command("iso492")
def catalogue_iso492(
    bore: Annotated[float, typer.Option("--bore", help="Bearing bore diameter d. [mm]")],
    json_output: JsonOption = False,
) -> None:
    """ISO 492 radial-bearing inner-ring tolerances (Kia, bore deviation) at a bore."""

    def body() -> None:
        from .catalogues import iso492_table

        document = iso492_table(bore)
        if json_output:
            _print_json(document)
            return
        low, high = document["range"]
        columns = ["class", "aliases", "Kia (µm)", "bore deviation (µm)"]
        table = _table(f"ISO 492 radial bearings, bore {fmt(bore)} mm (over {fmt(low)} up to "
                       f"and including {fmt(high)} mm)", columns,
                       right=["Kia (µm)", "bore deviation (µm)"])
        for name, values in document["classes"].items():
            if values is None or values.get("kia") is None:
                table.add_row(name, "", "not tabulated", "")
                continue
            aliases = values.get("aliases") or []
            table.add_row(name, " ".join(str(a) for a in aliases), fmt(values["kia"], 6),
                          f"{fmt(values.get('bore_deviation_upper'), 6)} / "
                          f"{fmt(values.get('bore_deviation_lower'), 6)}")
        _console().print(table)

    _run(body)


# ---------------------------------------------------------------------------- sensitivity


def _parse_assignments(values: Sequence[str]) -> dict[str, str]:
    from .errors import ProblemError

    out: dict[str, str] = {}
    for item in values:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise ProblemError("an --at value is NAME=VALUE", key="--at", found=item,
                               expected='e.g. --at g1=30 or --at "b1=0.5 rad"')
        out[name.strip()] = value.strip()
    return out


def _number_or_text(value: str) -> Any:
    try:
        return float(value)
    except ValueError:
        return value


@app.command()
def sensitivity(
    file: FileArgument = None,
    at: Annotated[Optional[list[str]], typer.Option(  # noqa: UP045
        "--at", help="NAME=VALUE for the pose (file units, or a unit string); repeatable. "
        "Default: every parameter at its value.")] = None,
    json_output: JsonOption = False,
) -> None:
    """Exact first-order sensitivities at a pose, in output units per parameter unit."""

    def body() -> None:
        from .analysis import sensitivity as compute

        problem = _load(file)
        assignments = {k: _number_or_text(v) for k, v in _parse_assignments(at or []).items()}
        result = compute(problem, assignments)
        if json_output:
            _print_json(result.to_dict())
            return
        _render_sensitivity(problem, result)

    _run(body)


def _render_sensitivity(problem: Problem, result: SensitivityResult) -> None:
    from .errormodel import error_model

    console = _console()
    pose = {p.name: result.at[p.name] for p in problem.motion_parameters}
    console.print(f"Exact sensitivities at {_pose_text(problem, pose)} "
                  "(output unit per parameter unit)")
    model = error_model(problem)
    units = {p.name: _unit(problem, p.quantity) for p in problem.parameters}
    for output in problem.outputs:
        indices = [i for i, row in enumerate(model.rows) if row.output == output.name]
        headers = [f"{model.rows[i].name} ({_unit(problem, model.rows[i].quantity)})"
                   for i in indices]
        table = _table(f"{output.name} ({output.kind} of {', '.join(output.chains)})",
                       ["parameter", *headers], right=headers)
        for j, name in enumerate(result.parameters):
            table.add_row(f"{name} /{units[name]}",
                          *[fmt(result.matrix[i, j]) for i in indices])
        console.print(table)


# ---------------------------------------------------------------------------- analyze


@app.command()
def analyze(file: FileArgument = None, json_output: JsonOption = False) -> None:
    """Errors of the baseline tolerances over the whole workspace."""

    def body() -> int:
        from .analysis import analyze as compute

        problem = _load(file)
        result = compute(problem)
        if json_output:
            _print_json(result.to_dict())
        else:
            _render_analysis(problem, result)
        return EXIT_OK

    _run(body)


def _render_analysis(problem: Problem, result: AnalysisResult, title: str = "") -> None:
    console = _console()
    document = result.to_dict()
    tolerances = ", ".join(
        f"{name}={fmt(value)}" for name, value in document["tolerances"].items()
    )
    console.print(title or f"[bold]{problem.name}[/]: baseline tolerances ({problem.units.length}"
                  f", {problem.units.angle}): {tolerances}")
    table = _table("Errors over the workspace", ["output.component", "method", "worst case",
                                                 "bound", "rss", "limit", "ok", "at",
                                                 "largest shares"],
                   right=["worst case", "bound", "rss", "limit"])
    for line in document["results"]:
        quantity = "length" if line["component"] in ("x", "y", "z", "norm", "d", "dx", "dy",
                                                      "dz") else "angle"
        unit = _unit(problem, quantity)
        shares = sorted(line["contributions"].items(), key=lambda kv: -kv[1])[:3]
        ok = line["ok"]
        table.add_row(
            f"{line['output']}.{line['component']}",
            line["method"],
            f"{fmt(line['worst_case'])} {unit}",
            fmt(line["bound"]),
            fmt(line["rss"]),
            fmt(line["limit"]),
            "-" if ok is None else ("[green]yes[/]" if ok else "[red]NO[/]"),
            _pose_text(problem, line["at"]),
            ", ".join(f"{n} {100 * s:.0f}%" for n, s in shares if s > 0),
        )
    console.print(table)
    verdict = "every requirement is met" if result.ok else "some requirements are NOT met"
    proof = (" (proven over the whole workspace)" if result.certified else "")
    if any(r.requirement is not None for r in result.results):
        console.print(f"Baseline: {verdict}{proof}.")


# ---------------------------------------------------------------------------- errors


def _render_infeasible(error: Any) -> None:
    console = _console(stderr=True)
    console.print(f"[bold red]infeasible:[/] {error}")
    for item in getattr(error, "diagnosis", []):
        dominant = ", ".join(f"{n} {100 * s:.0f}%" for n, s in item.get("dominant", []))
        console.print(
            f"  {item['output']}.{item['component']} ({item['method']}): least reachable "
            f"error {fmt(item['least_error'])} > limit {fmt(item['limit'])} "
            f"{item.get('unit', '')}; dominated by {dominant}"
        )


def main() -> None:
    """Entry point of the console script."""
    try:
        app()
    except SystemExit:
        raise
    except Exception as error:  # an internal error: say so plainly, exit 1
        print(f"tolalloc: internal error: {type(error).__name__}: {error}", file=sys.stderr)
        sys.exit(EXIT_INTERNAL)


if __name__ == "__main__":
    main()
