"""The ``tolalloc`` command line: parses arguments, calls the library, renders results.

This is the only module that imports typer and rich. Numerical libraries are imported inside
the commands, so ``tolalloc --help`` starts instantly. Exit codes: 0 success, 1 internal error,
2 invalid input or usage, 3 requirements cannot be met, 4 a check failed, 5 a study finished
with failed or infeasible cases; 130 (Ctrl-C) and 143 (SIGTERM) an interrupted run.

Every error is one line on stderr whatever the terminal's width; tables never cut an
identifier (the other columns wrap, or the table is printed wider than the terminal); long
commands show their progress on stderr (see :mod:`tolalloc.progress`) unless ``--quiet``.
"""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal, Optional

import typer
from typer.core import TyperGroup

from .formatting import margin_text, number, pose_spans, pose_text

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from .analysis import AnalysisResult, SensitivityResult
    from .problem import Problem
    from .progress import Event

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_INFEASIBLE, EXIT_CHECK = 0, 1, 2, 3, 4
#: ``study``: every case finished, but some failed or were infeasible.
EXIT_STUDY_FAILURES = 5
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143


def _error_line(kind: str, text: str) -> None:
    """``kind: text`` as one line on stderr (coloured on a terminal), never wrapped."""
    from rich.console import Console
    from rich.text import Text

    line = " ".join(str(text).split("\n"))
    style = {"warning": "bold yellow", "study": "bold"}.get(kind, "bold red")
    Console(stderr=True, soft_wrap=True, highlight=False).print(
        Text.assemble((f"{kind}:", style), " ", line))


# Click's exception classes as typer uses them (recent typer versions carry their own copy
# of click, so they are taken from a public typer exception rather than imported from click).
_ClickException: type[Exception] = next(
    c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")
_UsageError: type[Exception] = next(
    c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")


class _OneLineErrors(TyperGroup):
    """The command group, with click's usage errors as one line (``error: ...``) too."""

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True,
             windows_expand_args: bool = True, **extra: Any) -> Any:
        try:
            code = super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                                standalone_mode=False,
                                windows_expand_args=windows_expand_args, **extra)
        except _ClickException as error:
            if type(error).__name__ == "NoArgsIsHelpError":  # the help, as click shows it
                error.show()  # type: ignore[attr-defined]
            else:
                context = getattr(error, "ctx", None)
                hint = "" if not isinstance(error, _UsageError) or context is None else (
                    f" (see {context.command_path} --help)")
                _error_line("error", getattr(error, "format_message", error.__str__)() + hint)
            code = getattr(error, "exit_code", EXIT_INPUT)
        except typer.Abort:
            _error_line("error", "aborted")
            code = EXIT_INTERNAL
        if not standalone_mode:
            return code
        sys.exit(code if isinstance(code, int) else EXIT_OK)


app = typer.Typer(
    name="tolalloc",
    help="Least-cost manufacturing tolerances for kinematic chains, proven over the workspace.\n\n"
    "FILE may be left out: the femoral-neck robot built into the package is then used.",
    epilog="Exit codes: 0 success, 1 internal error, 2 invalid input or usage, 3 requirements "
    "that cannot be met, 4 a failed check (verify), 5 a study with failed cases, 130 and 143 "
    "interrupted (Ctrl-C, SIGTERM). Every file key, option, JSON key and exit code is "
    "described in docs/reference.md of the source repository.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    cls=_OneLineErrors,
)
catalogue_app = typer.Typer(help="Print catalogue values (ISO 286 IT grades, ISO 492 bearings).",
                            no_args_is_help=True)
app.add_typer(catalogue_app, name="catalogue")
import_app = typer.Typer(help="Write a problem file from a robot description (URDF).",
                         no_args_is_help=True)
app.add_typer(import_app, name="import")

FileArgument = Annotated[
    Optional[Path],  # noqa: UP045 (typer needs the Optional spelling on some versions)
    typer.Argument(help="Problem file (TOML); default: the built-in femoral-neck problem.",
                   show_default=False, metavar="FILE"),
]
#: The allocation modes (the same values as :data:`tolalloc.optimise.Mode`).
ModeChoice = Literal["exact", "relaxed"]
FormatChoice = Literal["md", "html"]
DistributionChoice = Literal["uniform", "normal", "vertices"]
SchemaChoice = Literal["problem", "study"]
JsonOption = Annotated[bool, typer.Option("--json", help="Print one JSON document instead of "
                                          "tables.")]
XlsxOption = Annotated[Optional[Path], typer.Option(  # noqa: UP045
    "--xlsx", help="Also write the tables to this Excel workbook (pip install "
    '"tolalloc[xlsx]").', show_default=False, metavar="PATH")]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="Show no progress on stderr.")]
PROOF_SKIPPED = ("[yellow]Not certified[/]: the proof was skipped (--no-certify), so no bound "
                 "was computed; the worst cases above are the search's.")
CertifyOption = Annotated[bool, typer.Option(
    "--certify/--no-certify", help="Prove every requirement's bound over the continuous "
    "workspace (default). --no-certify is faster and reports certified: false.")]


def _console(stderr: bool = False) -> Console:
    from rich.console import Console

    return Console(stderr=stderr, highlight=False, soft_wrap=False)


def _run(action: Callable[[], int | None]) -> None:
    """Run a command body, turning tolalloc's errors into messages and exit codes."""
    from .errors import InfeasibleError, ProblemError, TolallocError

    try:
        code = action() or EXIT_OK
    except ProblemError as error:
        _error_line("error", str(error))
        raise typer.Exit(EXIT_INPUT) from None
    except InfeasibleError as error:
        _render_infeasible(error)
        raise typer.Exit(EXIT_INFEASIBLE) from None
    except TolallocError as error:
        _error_line("error", str(error))
        raise typer.Exit(EXIT_INTERNAL) from None
    raise typer.Exit(code)


def _print_json(document: Any) -> None:
    sys.stdout.write(json.dumps(document, indent=2, allow_nan=False) + "\n")


def _emit(json_output: bool, document: Any, render: Callable[[], None]) -> int:
    """Print ``document`` as JSON with ``--json``, else render the tables."""
    if json_output:
        _print_json(document)
    else:
        render()
    return EXIT_OK


def _write_xlsx(path: Path | None, command: str, document: dict[str, Any],
                problem: Problem | None = None, problem_file: str | None = None) -> None:
    """``--xlsx PATH``: the command's tables, from its JSON document, in a workbook."""
    if path is None:
        return
    from . import __version__, spreadsheet
    from .report import problem_sha256

    if problem is not None:
        identity = {"problem": problem.name, "file": problem.source,
                    "sha256": problem_sha256(problem)[0]}
        sheets = spreadsheet.SHEETS[command](problem, document)
    else:
        import hashlib

        assert problem_file is not None
        identity = {"problem": problem_file,
                    "sha256": hashlib.sha256(Path(problem_file).read_bytes()).hexdigest()}
        sheets = spreadsheet.study_sheets(document)
    identity |= {"tolalloc": __version__, "command": command}
    spreadsheet.write_workbook(path, spreadsheet.front_sheet(identity, document), sheets)


def _xlsx_ready(path: Path | None) -> None:
    """Before any work: ``--xlsx`` needs the xlsx extra (exit 2 naming it) and a place where
    the workbook can be written."""
    if path is not None:
        from .files import check_output_file
        from .spreadsheet import require_openpyxl

        require_openpyxl()
        check_output_file(path, option="--xlsx")


def _load(path: Path | None) -> Problem:
    """The problem (built-in when None), its warnings shown on stderr."""
    from .problem import load_problem

    problem = load_problem(path)
    for warning in problem.warnings:
        _error_line("warning", f"{problem.source}: {warning}")
    return problem


def fmt(value: float | None, digits: int = 4) -> str:
    """A number for a table: 4 significant digits, '-' for None."""
    return number(value, digits)


def _table(title: str, columns: Sequence[str], right: Sequence[str] = (),
           keep: Sequence[str] = ()) -> Table:
    """A table whose ``keep`` columns (identifiers) are never wrapped or cut; the others fold
    where they must (see :func:`_print`)."""
    from rich.table import Table

    table = Table(title=title, title_justify="left", title_style="bold")
    for column in columns:
        table.add_column(column, justify="right" if column in right else "left",
                         no_wrap=column in keep, overflow="ellipsis" if column in keep
                         else "fold")
    return table


def _print(console: Console, *tables: Table) -> None:
    """Print tables, each at least as wide as its identifier columns need: wider than the
    console when it must (in a pipe or a log the console is 80 columns), so that no
    identifier is ever cut."""
    from rich.measure import Measurement
    from rich.text import Text

    for table in tables:
        for column in table.columns:
            if column.no_wrap:  # as wide as its widest cell: an identifier is one piece
                cells = [column.header, *column.cells]
                column.min_width = max(Text.from_markup(str(c)).cell_len for c in cells)
        needed = Measurement.get(console, console.options.update_width(10_000), table).minimum
        width = console.width
        if needed > width:
            console.width = needed
        try:
            console.print(table)
        finally:
            console.width = width


def _unit(problem: Problem, quantity: Any) -> str:
    return problem.units.unit(quantity)


def _component_unit(problem: Problem, output: str, component: str) -> str:
    return problem.component_unit(output, component)


def _pose_text(problem: Problem, pose: dict[str, float]) -> str:
    """A pose for a reader, without the search's round-off (see formatting.pose_text)."""
    return pose_text(pose, 4, empty="(no motion variables)",
                     spans=pose_spans(problem.file_ranges()))


# ---------------------------------------------------------------------------- progress

#: A plain progress line is written at most this often (in a pipe or a log). [s]
PLAIN_EVERY = 5.0
#: ... and never in the first seconds, so that a short command stays silent. [s]
PLAIN_AFTER = 2.0


class _Progress:
    """Renders :mod:`tolalloc.progress` events on stderr: a live line on a terminal, a plain
    line at most every :data:`PLAIN_EVERY` s elsewhere (none in the first
    :data:`PLAIN_AFTER` s)."""

    def __init__(self, command: str) -> None:
        from rich.console import Console

        self.command = command
        self.console = Console(stderr=True, highlight=False, soft_wrap=True)
        self.start = time.monotonic()
        self.last_line = -PLAIN_EVERY
        self.live: Any = None
        if self.console.is_terminal:
            from rich.live import Live
            from rich.text import Text

            self.live = Live(Text(f"{command}: starting"), console=self.console,
                             transient=True, refresh_per_second=4)

    def __call__(self, event: Event) -> None:
        elapsed = time.monotonic() - self.start
        text = f"{self.command}: {event.text(event.stage != self.command)} ({elapsed:.0f} s)"
        if self.live is not None:
            from rich.text import Text

            self.live.update(Text(text))
            return
        if elapsed >= PLAIN_AFTER and elapsed - self.last_line >= PLAIN_EVERY:
            self.console.print(text, markup=False)
            self.last_line = elapsed

    @contextlib.contextmanager
    def shown(self) -> Iterator[None]:
        from .progress import rendering

        with rendering(self), (self.live if self.live is not None else
                               contextlib.nullcontext()):
            yield


def _progress(command: str, quiet: bool) -> contextlib.AbstractContextManager[None]:
    """Progress of a long command on stderr (none with ``--quiet``)."""
    return contextlib.nullcontext() if quiet else _Progress(command).shown()


# ---------------------------------------------------------------------------- check


@app.command()
def check(file: FileArgument = None, json_output: JsonOption = False) -> None:
    """Validate a problem file and summarise it."""

    def body() -> int:
        problem = _load(file)
        document = problem.to_dict()
        if problem.loops:
            from .analysis import nominal_solution

            # The loops are solved at the nominal pose: their structure and the first guesses
            # are checked here, and the commanded values shown.
            document["closure"] = {"nominal": nominal_solution(problem)}
        return _emit(json_output, document, lambda: _render_check(problem, document))

    _run(body)


def _render_loops(problem: Problem, document: dict[str, Any]) -> None:
    """The loops of a closed-loop mechanism and its joint variables solved at the nominal pose."""
    console = _console()
    loops = _table("Loops", ["name", "kind", "chains", "rows"], keep=["name"])
    for loop in problem.loops:
        loops.add_row(loop.name, loop.kind, " = ".join(loop.chains), " ".join(loop.components))
    joints = _table("Joint variables at the nominal pose", ["name", "role", "workspace",
                                                             "value"], right=["value"],
                    keep=["name"])
    for name, value in document["closure"]["nominal"].items():
        parameter = problem.parameter(name)
        joints.add_row(name, parameter.joint or "", "yes" if parameter.is_motion else "solved",
                       f"{fmt(value, 6)} {_unit(problem, parameter.quantity)}")
    _print(console, loops, joints)


def _render_check(problem: Problem, document: dict[str, Any]) -> None:
    console = _console()
    console.print(f"[bold]{problem.name}[/]  ({problem.source}): valid")
    table = _table("Parameters", ["name", "kind", "value", "range", "tolerance", "baseline",
                                  "options"], right=["value"], keep=["name"])
    for p in document["parameters"]:
        unit = _unit(problem, p["quantity"])
        tol = p["tolerance"]
        table.add_row(
            p["name"], p["quantity"], f"{fmt(p['value'])} {unit}",
            "-" if p["range"] is None else f"[{fmt(p['range'][0])}, {fmt(p['range'][1])}]",
            "exact" if tol is None else f"{tol['class'] or 'fixed'} ({tol['kind']})",
            "-" if tol is None or tol["baseline"] is None else
            f"{tol['baseline_choice'] or ''} {fmt(tol['baseline'])} {unit}".strip(),
            "-" if tol is None else _options_text(tol, unit),
        )
    chains = _table("Chains", ["name", "transforms"], keep=["name"])
    for name, transforms in problem.chains.items():
        chains.add_row(name, " ".join(f"{t.kind}" for t in transforms))
    outputs = _table("Outputs", ["name", "kind", "chains", "components"], keep=["name"])
    for o in problem.outputs:
        outputs.add_row(o.name, o.kind, ", ".join(o.chains), " ".join(o.components))
    requirements = _table("Requirements", ["output", "component", "method", "limit"],
                          right=["limit"], keep=["output", "component"])
    for r in problem.requirements:
        requirements.add_row(r.output, r.component, r.method,
                             f"{fmt(problem.to_file_units(r.limit, r.quantity))} "
                             f"{_unit(problem, r.quantity)}")
    _print(console, table, chains, outputs, requirements)
    if problem.loops:
        _render_loops(problem, document)
    motion = ", ".join(p.name for p in problem.motion_parameters) or "none"
    console.print(f"Workspace: motion variables {motion}; grid {problem.workspace.grid} "
                  f"per variable, {problem.workspace.starts} refined starts per component.")


def _options_text(tolerance: dict[str, Any], unit: str) -> str:
    options = tolerance["options"]
    span = f"{fmt(tolerance['tightest'], 3)}-{fmt(tolerance['loosest'], 3)} {unit}"
    if not options:
        return span
    names = list(options)
    return f"{len(names)}: {names[0]}..{names[-1]}, {span}"


# ---------------------------------------------------------------------------- catalogue


def _catalogue(option: str, work: Callable[[], Any]) -> Any:
    """A catalogue look-up whose errors name the option that gave the size."""
    from .errors import ProblemError

    try:
        return work()
    except ProblemError as error:
        raise error.located(key_prefix=option) from None


@catalogue_app.command("iso286")
def catalogue_iso286(
    size: Annotated[float, typer.Option("--size", help="Nominal size. [mm]", metavar="MM")],
    json_output: JsonOption = False,
) -> None:
    """ISO 286-1 standard tolerance grades IT01...IT18 at a nominal size."""

    def body() -> int:
        from .catalogues import iso286_table

        document = _catalogue("--size", lambda: iso286_table(size))
        return _emit(json_output, document, lambda: _render_iso286(size, document))

    _run(body)


def _render_iso286(size: float, document: dict[str, Any]) -> None:
    low, high = document["range"]
    table = _table(f"ISO 286-1 standard tolerances, nominal size {fmt(size)} mm "
                   f"(over {fmt(low)} up to and including {fmt(high)} mm), µm",
                   ["grade", "tolerance (µm)"], right=["tolerance (µm)"], keep=["grade"])
    for grade, value in document["grades"].items():
        table.add_row(grade, "not defined" if value is None else fmt(value, 6))
    _print(_console(), table)


@catalogue_app.command("iso492")
def catalogue_iso492(
    bore: Annotated[float, typer.Option("--bore", help="Bearing bore diameter d. [mm]",
                                        metavar="MM")],
    json_output: JsonOption = False,
) -> None:
    """ISO 492 radial-bearing inner-ring tolerances (Kia, bore deviation) at a bore."""

    def body() -> int:
        from .catalogues import iso492_table

        document = _catalogue("--bore", lambda: iso492_table(bore))
        return _emit(json_output, document, lambda: _render_iso492(bore, document))

    _run(body)


def _render_iso492(bore: float, document: dict[str, Any]) -> None:
    low, high = document["range"]
    columns = ["class", "aliases", "Kia (µm)", "bore deviation (µm)"]
    table = _table(f"ISO 492 radial bearings, bore {fmt(bore)} mm (over {fmt(low)} up to "
                   f"and including {fmt(high)} mm)", columns,
                   right=["Kia (µm)", "bore deviation (µm)"], keep=["class"])
    for name, values in document["classes"].items():
        if values is None or values.get("kia") is None:
            table.add_row(name, "", "not tabulated", "")
            continue
        aliases = values.get("aliases") or []
        table.add_row(name, " ".join(str(a) for a in aliases), fmt(values["kia"], 6),
                      f"{fmt(values.get('bore_deviation_upper'), 6)} / "
                      f"{fmt(values.get('bore_deviation_lower'), 6)}")
    _print(_console(), table)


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
        "Default: every parameter at its value. A motion variable outside its range is "
        "warned about.", metavar="NAME=VALUE")] = None,
    json_output: JsonOption = False,
) -> None:
    """Exact first-order sensitivities at a pose, in output units per parameter unit."""

    def body() -> int:
        from .analysis import sensitivity as compute

        problem = _load(file)
        assignments = {k: _number_or_text(v) for k, v in _parse_assignments(at or []).items()}
        result = compute(problem, assignments)
        for warning in result.warnings:
            _error_line("warning", warning)
        return _emit(json_output, result.to_dict(), lambda: _render_sensitivity(problem, result))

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
                       ["parameter", *headers], right=headers, keep=["parameter", *headers])
        for j, name in enumerate(result.parameters):
            table.add_row(f"{name} /{units[name]}",
                          *[fmt(result.matrix[i, j]) for i in indices])
        _print(console, table)


# ---------------------------------------------------------------------------- analyze


@app.command()
def analyze(file: FileArgument = None, certify: CertifyOption = True,
            json_output: JsonOption = False, xlsx: XlsxOption = None,
            quiet: QuietOption = False) -> None:
    """Errors of the baseline tolerances over the whole workspace."""

    def body() -> int:
        from .analysis import analyze as compute

        _xlsx_ready(xlsx)
        problem = _load(file)
        with _progress("analyze", quiet):
            result = compute(problem, certify=certify)
        _write_xlsx(xlsx, "analyze", result.to_dict(), problem)
        return _emit(json_output, result.to_dict(),
                     lambda: _render_analysis(problem, result, certify=certify))

    _run(body)


def _verdict(line: dict[str, Any]) -> str:
    """Whether a line's limit is met: by the proof (yes), broken by a worst case found (NO),
    or met by every worst case found but not proven (unproven)."""
    if line["ok"] is None:
        return "-"
    if line["ok"] and line["bound"] is None:
        return "[yellow]unproven[/]"
    if line["ok"]:
        return "[green]yes[/]"
    if line["bound"] is not None and line["worst_case"] <= line["limit"]:
        return "[yellow]unproven[/]"
    return "[red]NO[/]"


def _render_analysis(problem: Problem, result: AnalysisResult, title: str = "",
                     certify: bool = True) -> None:
    console = _console()
    document = result.to_dict()
    tolerances = ", ".join(
        f"{name}={fmt(value)}" for name, value in document["tolerances"].items()
    )
    console.print(title or f"[bold]{problem.name}[/]: baseline tolerances ({problem.units.length}"
                  f", {problem.units.angle}): {tolerances}")
    table = _table("Errors over the workspace", ["output.component", "worst case", "bound",
                                                 "rss", "limit", "ok", "largest shares"],
                   right=["worst case", "bound", "rss", "limit"], keep=["output.component"])
    poses = _table("Where each worst case occurs", ["output.component", "pose"],
                   keep=["output.component"])
    for line in document["results"]:
        unit = _component_unit(problem, line["output"], line["component"])
        shares = sorted(line["contributions"].items(), key=lambda kv: -kv[1])[:3]
        label = f"{line['output']}.{line['component']}" + (
            " (rss)" if line["method"] == "rss" else "")
        table.add_row(
            label, f"{fmt(line['worst_case'])} {unit}", fmt(line["bound"]), fmt(line["rss"]),
            fmt(line["limit"]), _verdict(line),
            ", ".join(f"{n} {100 * s:.0f}%" for n, s in shares if s > 0),
        )
        poses.add_row(label, _pose_text(problem, line["at"]))
    _print(console, table, poses)
    if any(r.requirement is not None for r in result.results):
        console.print(f"Baseline: {_baseline_verdict(document)}.")
    if not certify:
        console.print(PROOF_SKIPPED)
    if result.conditioning is not None:
        _render_conditioning(problem, result.conditioning)


def _baseline_verdict(document: dict[str, Any]) -> str:
    """What the analysis shows of the requirements, truthfully: met and proven, broken (by a
    worst case found), or met by the worst cases found without a proof."""
    lines = [r for r in document["results"] if r["limit"] is not None]
    broken = [r for r in lines if r["worst_case"] > r["limit"] and not r["ok"]]
    if broken:
        return "some requirements are NOT met (" + ", ".join(
            f"{r['output']}.{r['component']} {fmt(r['worst_case'])} > {fmt(r['limit'])}"
            for r in broken) + ")"
    if document["certified"]:
        return "every requirement is met (proven over the whole workspace)"
    unproven = [f"{r['output']}.{r['component']}" for r in lines if not r["ok"]]
    if not unproven:  # no line has a bound (closed loops; --no-certify)
        return "every worst case found meets its limit (no bound proves it)"
    return ("every worst case found meets its limit, but the proof does not show it for "
            + ", ".join(unproven) + " (its bound exceeds the limit)")


def _render_conditioning(problem: Problem, conditioning: Any) -> None:
    """Closed loops: what is not proven, and how near the workspace comes to a singularity."""
    from .closure import NOT_PROVEN

    console = _console()
    note = conditioning.note(problem)
    console.print(f"{NOT_PROVEN.capitalize()} (no bound); "
                  + (f"[yellow]{note}[/]" if conditioning.near_singular else note) + ".")


# ---------------------------------------------------------------------------- allocate


@app.command()
def allocate(
    file: FileArgument = None,
    mode: Annotated[ModeChoice, typer.Option(
        "--mode", help="exact: discrete catalogues by an exact mixed-integer programme (zero "
        "gap); relaxed: every catalogue relaxed to a continuous tolerance (a lower bound).")
    ] = "exact",
    certify: CertifyOption = True,
    proof_margin: Annotated[float, typer.Option(
        "--proof-margin", help="When a proof cannot certify a limit that the worst case "
        "meets almost exactly (a continuous class), allocate again this share (0 to 0.05) "
        "below that limit; reported as allocated_limit. 0: never. No effect with "
        "--no-certify.", metavar="SHARE")] = 0.002,
    json_output: JsonOption = False,
    xlsx: XlsxOption = None,
    quiet: QuietOption = False,
) -> None:
    """Least-cost tolerances meeting every requirement over the whole workspace."""

    def body() -> int:
        from .allocation import allocate as compute
        from .allocation import check_proof_margin

        margin = check_proof_margin(proof_margin)
        _xlsx_ready(xlsx)
        problem = _load(file)
        with _progress("allocate", quiet):
            result = compute(problem, mode=mode, certify=certify, proof_margin=margin)
        document = result.to_dict()
        _write_xlsx(xlsx, "allocate", document, problem)
        return _emit(json_output, document,
                     lambda: _render_allocation(problem, document, certify))

    _run(body)


def _render_allocation(problem: Problem, document: dict[str, Any], certify: bool = True) -> None:
    console = _console()
    console.print(f"[bold]{problem.name}[/]: least-cost tolerances ({document['mode']} mode)")
    table = _table("Allocation", ["parameter", "size", "baseline", "chosen", "tolerance", "cost"],
                   right=["size", "tolerance", "cost"], keep=["parameter", "chosen"])
    quantities = {p.name: p.quantity for p in problem.parameters}
    for name, entry in document["parameters"].items():
        unit = _unit(problem, quantities[name])
        baseline = "-"
        if entry.get("baseline_tolerance") is not None:
            baseline = f"{entry.get('baseline_choice') or ''} {fmt(entry['baseline_tolerance'])}"
        table.add_row(
            name,
            "-" if entry.get("size") is None else f"{fmt(entry['size'])} mm",
            baseline.strip(),
            entry["choice"] or "-",
            f"{fmt(entry['tolerance'])} {unit}",
            fmt(entry["cost"]),
        )
    _print(console, table)
    console.print(_total_text(document))
    _render_requirements(problem, console, document)
    _render_certification(console, document, certify)
    if "closure" in document:
        condition = document["closure"]["condition"]
        console.print(f"Closed loops: largest condition number {fmt(condition['largest'], 3)} at "
                      f"{_pose_text(problem, condition['at'])} ({condition['poses']} poses "
                      "examined).", markup=False)


def _total_text(document: dict[str, Any]) -> str:
    total = f"Total cost {fmt(document['total_cost'], 6)}"
    if document.get("baseline_cost") is not None:
        total += f" against the baseline's {fmt(document['baseline_cost'], 6)}"
        met = document.get("baseline_feasible")
        total += " (which meets the requirements)" if met else " (which does NOT meet them)"
    if document.get("relaxed_cost") is not None and document["mode"] == "exact":
        total += (f"; relaxation lower bound {fmt(document['relaxed_cost'], 6)}, gap "
                  f"{fmt(document['gap'], 3)}")
    return total + "."


def _render_requirements(problem: Problem, console: Console, document: dict[str, Any]) -> None:
    requirements = _table("Requirements after allocation", ["requirement", "limit",
                                                            "worst case", "bound",
                                                            "marginal cost"],
                          right=["limit", "worst case", "bound", "marginal cost"],
                          keep=["requirement"])
    poses = _table("Where each worst case occurs", ["requirement", "pose"], keep=["requirement"])
    for line in document["requirements"]:
        unit = _component_unit(problem, line["output"], line["component"])
        label = f"{line['output']}.{line['component']}" + (
            " (rss)" if line["method"] == "rss" else "")
        requirements.add_row(
            label + (" *" if line["binding"] else ""),
            f"{fmt(line['limit'])} {unit}",
            fmt(line["worst_case"]),
            fmt(line["bound"]),
            "-" if line["marginal_cost"] is None else f"{fmt(line['marginal_cost'])}/{unit}",
        )
        poses.add_row(label, _pose_text(problem, line["at"]))
    _print(console, requirements, poses)
    if any(line["binding"] for line in document["requirements"]):
        console.print("* binding: the worst case reaches the limit it was allocated against.")
    _render_margins(problem, console, document)
    if document.get("marginal_cost_source") == "relaxation":
        console.print("Marginal costs: cost saved per unit of extra limit, from the duals of the "
                      "continuous relaxation (the exact cost of a discrete choice is a step "
                      "function of the limits).")
    else:
        console.print("Marginal costs: cost saved per unit of extra limit, from the duals of the "
                      "convex programme.")


def _render_margins(problem: Problem, console: Console, document: dict[str, Any]) -> None:
    """The requirements allocated against a limit below their own (the proof margin)."""
    for line in document["requirements"]:
        allocated = line.get("allocated_limit")
        if allocated is None or allocated >= line["limit"]:
            continue
        console.print(margin_text(f"{line['output']}.{line['component']}", allocated,
                                  line["limit"], _component_unit(problem, line["output"],
                                                                 line["component"])),
                      markup=False)


def _render_certification(console: Console, document: dict[str, Any], certify: bool) -> None:
    """What the proof showed: certified; skipped; or per requirement its bound, limit, the
    worst case found and their ratios (the allocation's notes)."""
    from rich.markup import escape

    if document["certified"]:
        console.print("[green]Certified[/]: every requirement's proven bound over the whole "
                      "continuous workspace is within its limit.")
    elif not certify:
        console.print(PROOF_SKIPPED)
    else:
        notes = document.get("notes") or ["no proven bound is within its limit"]
        console.print("[yellow]Not certified[/]: " + escape("; ".join(notes)) + ".")


# ---------------------------------------------------------------------------- map


@app.command("map")
def map_command(
    file: FileArgument = None,
    x: Annotated[str, typer.Option("--x", help="Motion variable of the horizontal axis.",
                                   show_default=False, metavar="NAME")
                 ] = ...,  # type: ignore[assignment]
    y: Annotated[str, typer.Option("--y", help="Motion variable of the vertical axis.",
                                   show_default=False, metavar="NAME")
                 ] = ...,  # type: ignore[assignment]
    output: Annotated[Optional[list[str]], typer.Option(  # noqa: UP045
        "--output", help="Output to map (repeatable). Default: every output that a "
        "requirement limits.", metavar="NAME")] = None,
    signed: Annotated[bool, typer.Option(
        "--signed", help="Map J·t with every deviation at +tolerance (the paper's Fig. 4) "
        "instead of the worst case.")] = False,
    tolerances: Annotated[str, typer.Option(
        "--tolerances", help='"baseline" or a JSON file written by allocate --json.',
        metavar="baseline|RESULT.json")] = "baseline",
    png: Annotated[Optional[str], typer.Option(  # noqa: UP045
        "--png", help="Write the figure to this PNG file (no figure without it).",
        show_default=False, metavar="PATH")] = None,
    surface: Annotated[bool, typer.Option(
        "--surface", help="Draw 3-D surfaces instead of filled contours (with --png).")
    ] = False,
    resolution: Annotated[int, typer.Option(
        "--resolution", help="Grid points per variable, from 2 to 1001.", metavar="N")] = 101,
    json_output: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Error surfaces over two motion variables (the others at their values)."""

    def body() -> int:
        from .errors import ProblemError
        from .files import check_output_file
        from .maps import error_map

        figure = None if png is None else check_output_file(png, option="--png")
        problem = _load(file)
        if surface and figure is None:
            raise ProblemError("--surface draws the figure, which needs a file", key="--surface",
                               expected="--png PATH as well")
        with _progress("map", quiet):
            result = error_map(problem, x, y, output=output or None, signed=signed,
                               tolerances=tolerances, resolution=resolution)
            if figure is not None:
                from .figures import map_plot

                map_plot(result, figure, surface=surface)
        document = result.to_dict()
        return _emit(json_output, document,
                     lambda: _render_map(problem, result, document, figure))

    _run(body)


def _render_map(problem: Problem, result: Any, document: dict[str, Any],
                png: Path | None) -> None:
    x, y = result.x, result.y
    console = _console()
    fixed = ", ".join(f"{name}={fmt(value)}" for name, value in result.fixed.items())
    console.print(
        f"[bold]{problem.name}[/]: {result.kind} over ({x}, {y}) on a "
        f"{len(result.x_values)} x {len(result.y_values)} grid; tolerances "
        f"{result.tolerance_source}" + (f"; fixed {fixed}" if fixed else ""))
    where = f"({x}, {y})"
    table = _table(f"Map over {x} ({result.x_unit}) and {y} ({result.y_unit})",
                   ["output.component", "unit", "min", f"at min {where}", "max",
                    f"at max {where}", "limit"], right=["min", "max", "limit"],
                   keep=["output.component"])

    def at(pose: dict[str, float]) -> str:
        return f"({fmt(pose[x])}, {fmt(pose[y])})"

    for label, entry in document["components"].items():
        flat = entry["max"] - entry["min"] <= 1e-9 * max(abs(entry["max"]),
                                                         abs(entry["min"]), 1e-300)
        table.add_row(label, entry["unit"], fmt(entry["min"]),
                      "constant" if flat else at(entry["at_min"]), fmt(entry["max"]),
                      "constant" if flat else at(entry["at_max"]), fmt(entry["limit"]))
    _print(console, table)
    if png is not None:
        console.print(f"Figure: {png}")


# ---------------------------------------------------------------------------- report


@app.command()
def report(
    file: FileArgument = None,
    out: Annotated[Optional[str], typer.Option(  # noqa: UP045
        "--out", help="Directory of the report (checked before anything is computed). "
        "Default: reports/<problem file stem>/.", show_default=False, metavar="DIR")] = None,
    format: Annotated[FormatChoice, typer.Option(
        "--format", help="md: report.md with PNG figures beside it; html: one "
        "self-contained file.")] = "md",
    samples: Annotated[Optional[int], typer.Option(  # noqa: UP045
        "--samples", help="Monte Carlo samples of the verification (default: verify's).",
        min=1, show_default=False, metavar="N")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the verification.",
                                      metavar="S")] = 0,
    resolution: Annotated[int, typer.Option(
        "--resolution", help="Grid points per variable of the error maps, from 2 to 1001.",
        metavar="N")] = 81,
    json_output: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Analysis, allocation, verification and error maps in one report with figures."""

    def body() -> int:
        from .files import check_output_directory
        from .report import write_report

        if out is not None:  # before the problem is even read
            check_output_directory(out, option="--out")
        problem = _load(file)
        directory = None if out is None else Path(out)
        with _progress("report", quiet):
            result = write_report(problem, directory, format=format, seed=seed,
                                  samples=samples, resolution=resolution)
        return _emit(json_output, result.to_dict(), lambda: _render_report(result))

    _run(body)


def _render_report(result: Any) -> None:
    console = _console()
    console.print(f"Report: {result.report}")
    for path in result.files:
        if path != result.report:
            console.print(f"  {path}")


# ---------------------------------------------------------------------------- study


@contextlib.contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM handled like Ctrl-C inside the block: the run stops cleanly (workers stopped,
    the journal closed, nothing left in the temporary directory)."""

    def stop(signum: int, frame: Any) -> None:
        raise _Terminated

    try:
        previous = signal.signal(signal.SIGTERM, stop)
    except ValueError:  # not the main thread (a test runner's thread): leave SIGTERM alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread (a KeyboardInterrupt: the same clean stop)."""


@app.command()
def study(
    study_file: Annotated[Path, typer.Argument(metavar="STUDY", show_default=False,
                                               help="Study file (TOML).")],
    jobs: Annotated[Optional[int], typer.Option(  # noqa: UP045
        "--jobs", "-j", help="Local worker processes, at most 4 per CPU (default: the "
        "study's [study] jobs, else the number of CPUs).", metavar="N")] = None,
    scheduler: Annotated[Optional[str], typer.Option(  # noqa: UP045
        "--scheduler", help="Run on an existing Dask distributed cluster: the scheduler's "
        "address, e.g. tcp://host:8786.", metavar="ADDRESS")] = None,
    out: Annotated[Optional[str], typer.Option(  # noqa: UP045
        "--out", help="Output directory (default: reports/<study name>/).",
        metavar="DIR")] = None,
    fresh: Annotated[bool, typer.Option(
        "--fresh", "--force", help="Discard the results already in the output directory (of "
        "this study or another) and run every case again.")] = False,
    json_output: JsonOption = False,
    xlsx: XlsxOption = None,
    quiet: QuietOption = False,
) -> None:
    """Run every case of a study, resumably (finished cases are kept and skipped).

    Exit code 0 when every case is optimal, 5 when the study finished but some cases failed
    or were infeasible (see summary.md), 130 or 143 when interrupted (run it again to resume).
    """

    def body() -> int:
        from .files import check_output_directory
        from .studies import default_out, load_study, run_study

        if out is not None:  # before the study is even read
            check_output_directory(out, option="--out")
        _xlsx_ready(xlsx)
        definition = load_study(study_file)
        directory = Path(out) if out is not None else default_out(definition)
        try:
            with _terminate_as_interrupt(), _progress("study", quiet):
                result = run_study(definition, jobs=jobs, scheduler=scheduler, out=directory,
                                   fresh=fresh)
        except KeyboardInterrupt as error:
            signal_name = "SIGTERM" if isinstance(error, _Terminated) else "Ctrl-C"
            _error_line("interrupted", f"{signal_name}: every finished case is kept in "
                        f"{directory / 'results.jsonl'}; run the same command to resume")
            return EXIT_TERMINATED if isinstance(error, _Terminated) else EXIT_INTERRUPTED
        document = result.to_dict()
        _write_xlsx(xlsx, "study", document, problem_file=definition.problem_source)
        _emit(json_output, document, lambda: _render_study(result, document))
        summary = _study_summary(document)
        if json_output and not quiet:
            _error_line("study", summary)
        elif not json_output:
            _console().print(summary, markup=False, soft_wrap=True)  # one line, for grep
        return EXIT_STUDY_FAILURES if document["failed"] else EXIT_OK

    _run(body)


def _study_summary(document: dict[str, Any]) -> str:
    """One line counting the cases: ``18 cases: 15 optimal, 2 infeasible, 1 error ...``."""
    statuses = ", ".join(f"{v} {k}" for k, v in document["statuses"].items() if v)
    line = (f"{document['cases']} cases: {statuses or 'none finished'}; {document['ran']} run "
            f"now, {document['skipped']} kept from earlier runs, {document['seconds']:.1f} s")
    if document["failed"]:
        line += (f"; exit code {EXIT_STUDY_FAILURES}: {document['failed']} failed or "
                 f"infeasible (see {document['out']}/summary.md)")
    return line + "."


def _render_study(result: Any, document: dict[str, Any]) -> None:
    from rich.markup import escape

    console = _console()
    keys = document["keys"]
    records = result.ordered()
    shown = records[:40]
    table = _table(f"Study {document['study']}: {document['cases']} cases, {document['done']} "
                   f"done, {document['failed']} failed", ["case", *keys, "status", "total cost"],
                   right=[*keys, "total cost"], keep=["case", *keys, "status"])
    for record in shown:
        status = record["status"]
        table.add_row(record["case"], *[escape(str(record["values"].get(k))) for k in keys],
                      status if status == "optimal" else f"[red]{status}[/]",
                      fmt(record.get("total_cost")))
    _print(console, table)
    if len(records) > len(shown):
        console.print(f"... {len(records) - len(shown)} more cases in results.csv")
    if document["cheapest"]:
        cheapest = document["cheapest"]
        values = escape(", ".join(f"{k}={v}" for k, v in cheapest["values"].items()))
        console.print(f"Cheapest: {values}: total cost {fmt(cheapest['total_cost'])}.")
    console.print(f"Results in {document['out']}/ (results.csv, summary.md, figures).")


# ---------------------------------------------------------------------------- verify


@app.command()
def verify(
    file: FileArgument = None,
    allocation: Annotated[Optional[Path], typer.Option(  # noqa: UP045
        "--allocation", help="An `allocate --json` result to verify (default: the baseline "
        "tolerances).", show_default=False, metavar="RESULT.json")] = None,
    samples: Annotated[int, typer.Option("--samples", help="Workspace samples (poses uniform "
                                         "over the motion ranges).", metavar="N")] = 100_000,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the random draws.",
                                      metavar="S")] = 0,
    distribution: Annotated[DistributionChoice, typer.Option(
        "--distribution", help="Deviations: uniform in [-t, t], normal with sigma = t/3 (not "
        "truncated), or vertices (each +-t).")] = "uniform",
    json_output: JsonOption = False,
    xlsx: XlsxOption = None,
    quiet: QuietOption = False,
) -> None:
    """Nonlinear Monte Carlo check of tolerances: actual errors against every limit.

    Exit code 0 when every requirement holds on every sample, 4 when one does not.
    """

    def body() -> int:
        from .documents import (
            poses_from_allocation,
            read_allocation,
            tolerances_from_allocation,
            worst_poses_from_allocation,
        )
        from .errors import ProblemError
        from .verify import verify as compute

        _xlsx_ready(xlsx)
        problem = _load(file)
        tolerances = extra = worst = None
        if allocation is not None:
            document = read_allocation(allocation)
            try:
                tolerances = tolerances_from_allocation(problem, document)
                extra = poses_from_allocation(problem, document)
                worst = worst_poses_from_allocation(problem, document)
            except ProblemError as error:
                raise error.located(file=str(allocation)) from None
        with _progress("verify", quiet):
            result = compute(problem, tolerances, samples=samples, seed=seed,
                             distribution=distribution, extra_poses=extra, worst_poses=worst)
        document = result.to_dict()
        _write_xlsx(xlsx, "verify", document, problem)
        what = "allocation " + str(allocation) if allocation else "baseline"
        _emit(json_output, document, lambda: _render_verify(problem, document, what))
        return EXIT_OK if result.ok else EXIT_CHECK

    _run(body)


def _render_verify(problem: Problem, document: dict[str, Any], what: str) -> None:
    console = _console()
    tolerances = ", ".join(f"{n}={fmt(v)}" for n, v in document["tolerances"].items())
    focus = (f" + {document['focus_samples']} at {len(document['focus_poses'])} worst-case "
             "poses" if document["focus_samples"] else "")
    console.print(f"[bold]{problem.name}[/]: nonlinear Monte Carlo of the {what} "
                  f"({problem.units.length}, {problem.units.angle}): {tolerances}")
    console.print(f"{document['samples']} samples{focus}, seed {document['seed']}, "
                  f"{document['distribution']} deviations")
    from rich import box

    columns = ["requirement", "limit", "max actual", "max linear", "max |diff|", "ok"]
    table = _table("Actual (nonlinear) and first-order errors, largest over the samples",
                   columns, right=columns[1:5], keep=["requirement"])
    second = ["requirement", "within", "95% CI", "vertex actual", "vertex linear", "ok"]
    shares = _table("Share of the workspace samples within the limit; actual error at the "
                    "linear worst-case vertex", second, right=second[1:5],
                    keep=["requirement", "95% CI"])
    for t in (table, shares):
        t.box = box.SIMPLE_HEAD
    for line in document["requirements"]:
        unit = _component_unit(problem, line["output"], line["component"])
        label = f"{line['output']}.{line['component']}" + (
            " (rss)" if line["method"] == "rss" else "")
        table.add_row(
            label, f"{fmt(line['limit'])} {unit}", fmt(line["max_nonlinear"]),
            fmt(line["max_linear"]), fmt(line["max_difference"], 2),
            "[green]yes[/]" if line["ok"] else f"[red]NO[/] ({line['violations']})",
        )
        fraction, ci, vertex = (line["fraction_within"], line["fraction_ci95"],
                                line["vertex_check"])
        shares.add_row(
            label, "-" if fraction is None else f"{100 * fraction:.3f}%",
            "-" if ci is None else f"{100 * ci[0]:.2f}-{100 * ci[1]:.2f}%",
            "-" if vertex is None else fmt(vertex["nonlinear"]),
            "-" if vertex is None else fmt(vertex["linear"]),
            "-" if vertex is None else ("[green]yes[/]" if vertex["ok"] else "[red]no[/]"),
        )
    _print(console, table, shares)
    if document["ok"]:
        console.print("Every requirement holds on every sample.")
    else:
        bad = [f"{r['output']}.{r['component']}" for r in document["requirements"]
               if not r["ok"]]
        console.print(f"[red]Some samples exceed their limit:[/] {', '.join(bad)}.")
    over = [f"{r['output']}.{r['component']}" for r in document["requirements"]
            if r["vertex_check"] is not None and not r["vertex_check"]["ok"]]
    if over:
        console.print("Note: the actual error at the linear worst-case vertex exceeds the limit "
                      f"for {', '.join(over)}.")
    if any(r["method"] == "rss" for r in document["requirements"]):
        console.print("rss limits are statistical: read 'within limit' for them.")


# ---------------------------------------------------------------------------- import


@import_app.command("urdf")
def import_urdf(
    urdf: Annotated[Path, typer.Argument(metavar="ROBOT.urdf", show_default=False,
                                         help="The URDF file (plain URDF: run xacro first).")],
    base: Annotated[str, typer.Option("--base", metavar="LINK", show_default=False,
                                      help="Link of the base frame.")],
    tip: Annotated[str, typer.Option("--tip", metavar="LINK", show_default=False,
                                     help="Link of the tool: a point and a frame output there.")],
    out: Annotated[Optional[Path], typer.Option(  # noqa: UP045
        "--out", help="Write the problem file here (default: print it).", show_default=False,
        metavar="FILE")] = None,
    json_output: JsonOption = False,
) -> None:
    """Write a problem file whose chain reproduces a URDF's kinematics from --base to --tip.

    Every moving joint's origin (xyz, rpy) becomes six toleranced parameters with the URDF's
    values, every joint a motion variable over its limits with a toleranced zero offset; mimic
    joints follow their joint, axes off x, y and z are handled exactly. Edit the tolerance
    classes and fill in the commented-out requirements, then check, analyze and allocate.

    \b
    Examples:
      tolalloc import urdf ur5.urdf --base base_link --tip tool0 --out ur5.toml
      tolalloc import urdf panda.urdf --base panda_link0 --tip panda_hand > panda.toml
      tolalloc import urdf ur5.urdf --base base_link --tip tool0 --json

    Exit codes: 0 written; 2 a bad URDF (not XML, unknown link, no path from base to tip, a
    loop, a revolute joint without limits, a non-unit axis: the element is named).
    """

    def body() -> int:
        from .files import atomic_write
        from .importer import import_urdf as compute

        result = compute(urdf, base, tip)
        if out is not None:
            atomic_write(out, result.text)
            result.out = str(out)
        if json_output:
            return _emit(True, result.to_dict(), lambda: None)
        if out is None:
            sys.stdout.write(result.text)
            return EXIT_OK
        _console().print(
            f"Wrote {out}: {len(result.motion_variables)} motion variables, "
            f"{len(result.toleranced)} toleranced parameters. Next: edit its tolerance classes "
            f"and requirements, then tolalloc check {out}", markup=False)
        return EXIT_OK

    _run(body)


# ---------------------------------------------------------------------------- schema


@app.command("schema")
def schema_command(
    kind: Annotated[SchemaChoice, typer.Argument(
        metavar="KIND", help="Which file format: problem (default) or study.")
    ] = "problem",
    json_output: JsonOption = False,
) -> None:
    """Print the JSON Schema (draft 2020-12) of problem or study files.

    It is generated from the declarations the parser uses: tables, keys, types, required keys,
    allowed names (tolerance kinds, grades, bearing classes, methods, units) and descriptions
    with units. Save it and point a TOML editor at it with a first line
    `#:schema ./tolalloc-problem.schema.json` (taplo, Even Better TOML).

    \b
    Examples:
      tolalloc schema > tolalloc-problem.schema.json
      tolalloc schema study > tolalloc-study.schema.json

    Exit codes: 0 printed; 2 an unknown format.
    """

    def body() -> int:
        from .schema import schema

        # The schema is one JSON document either way; --json is accepted like everywhere.
        _print_json(schema(kind))
        return EXIT_OK

    _run(body)


# ---------------------------------------------------------------------------- errors


def _render_infeasible(error: Any) -> None:
    """``infeasible: ...`` and one line per violated requirement, each one line on stderr."""
    _error_line("infeasible", str(error))
    for item in getattr(error, "diagnosis", []):
        dominant = ", ".join(f"{n} {100 * s:.0f}%" for n, s in item.get("dominant", []))
        _error_line(
            f"  {item['output']}.{item['component']} ({item['method']})",
            f"least reachable error {fmt(item['least_error'])} > limit {fmt(item['limit'])} "
            f"{item.get('unit', '')}; dominated by {dominant}")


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
