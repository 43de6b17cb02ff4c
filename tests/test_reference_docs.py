"""docs/reference.md stays true to the code: keys, commands, options, JSON keys, exit codes.

Independent references: the declarations of the file formats (tolalloc.fileformat, which the
parser and the schema use), the command line as typer builds it (typer.main.get_command), the
JSON documents the commands print on problems/femoral_neck.toml, and the exit-code constants of
tolalloc.cli. The reference is read as text; a name counts as documented when it appears in
backticks in the reference's section about it.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from tolalloc import cli, fileformat
from tolalloc.certification import PROOF_METHODS
from tolalloc.fileformat import AnyOf, Array, Cost, Map, Node, Table, Tagged

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "docs" / "reference.md"
TEXT = REFERENCE.read_text(encoding="utf-8")
FLAGSHIP = ROOT / "problems" / "femoral_neck.toml"


def keytables() -> Any:
    """docs/keytables.py, the generator of the reference's key tables."""
    spec = importlib.util.spec_from_file_location("keytables", ROOT / "docs" / "keytables.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def headings(text: str = TEXT) -> list[tuple[int, str]]:
    """(level, title) of every Markdown heading outside code blocks."""
    found, fenced = [], False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and (match := re.match(r"(#+) (.+)", line)):
            found.append((len(match[1]), match[2].strip()))
    return found


def section(title: str, within: str | None = None) -> str:
    """The text under a heading, up to the next heading of the same or a higher level (the
    first such heading after the heading ``within``, when given)."""
    lines = TEXT.splitlines()
    start = 0
    if within is not None:
        start = next(i for i, line in enumerate(lines) if re.fullmatch(rf"#+ {re.escape(within)}",
                                                                        line))
    for index in range(start, len(lines)):
        match = re.fullmatch(rf"(#+) {re.escape(title)}", lines[index])
        if match:
            level = len(match[1])
            end = next((k for k in range(index + 1, len(lines))
                        if re.match(rf"#{{1,{level}}} ", lines[k])), len(lines))
            return "\n".join(lines[index:end])
    raise AssertionError(f"docs/reference.md has no heading {title!r}")


def slug(title: str) -> str:
    """The anchor GitHub gives a heading."""
    return re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")


# ----------------------------------------------------------------------------- file formats


def test_key_tables_are_generated_from_the_declarations() -> None:
    """Every block between <!-- keys: ID --> markers is what docs/keytables.py renders from
    tolalloc.fileformat today, and every declared table has its block."""
    assert keytables().render(TEXT) == TEXT, "run python docs/keytables.py"


def declared_keys(node: Node) -> Iterator[str]:
    """Every key name declared under ``node`` (tables, variants, arrays and maps of tables)."""
    if isinstance(node, Table):
        for key in node.keys:
            yield key.name
            yield from declared_keys(key.node)
    elif isinstance(node, Map):
        yield from declared_keys(node.value)
    elif isinstance(node, Array):
        yield from declared_keys(node.items)
    elif isinstance(node, AnyOf):
        for option in node.options:
            yield from declared_keys(option)
    elif isinstance(node, Tagged):
        for table in node.variants.values():
            yield from declared_keys(table)
    elif isinstance(node, Cost):
        yield from declared_keys(node.model)


@pytest.mark.parametrize(("title", "root"), [("Problem file", fileformat.PROBLEM_FILE),
                                             ("Study files", fileformat.STUDY_FILE)])
def test_every_declared_key_is_documented(title: str, root: Table) -> None:
    """Every key of fileformat.PROBLEM_FILE / STUDY_FILE appears in backticks in its part."""
    text = section(title)
    missing = sorted({k for k in declared_keys(root) if f"`{k}`" not in text})
    assert not missing, missing


def test_every_choice_is_documented() -> None:
    """Tolerance kinds, output kinds and their components, methods, joint roles, loop rows,
    deviations, modes and combines: each value appears in backticks."""
    values = [*fileformat.TOLERANCE_KINDS, *fileformat.OUTPUT_KINDS, *fileformat.METHODS,
              *fileformat.JOINT_ROLES, *fileformat.DEVIATIONS, *fileformat.MODES,
              *fileformat.COMBINES, *(c for _, cs in fileformat.OUTPUT_KINDS.values() for c in cs),
              *(r for rows in fileformat.LOOP_ROWS.values() for r in rows)]
    missing = [v for v in values if f"`{v}`" not in TEXT and f'"{v}"' not in TEXT]
    assert not missing, missing


# ----------------------------------------------------------------------------- commands


def commands(group: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[str, Any]]:
    """``("tolalloc catalogue iso286", command)`` for every command of the app (typer's click
    objects, duck-typed: typer may carry its own copy of click)."""
    context = type(group).context_class(group)
    for name in group.list_commands(context):
        command = group.get_command(context, name)
        assert command is not None
        if hasattr(command, "list_commands"):
            yield from commands(command, (*path, name))
        else:
            yield " ".join(("tolalloc", *path, name)), command


def mentions(text: str, word: str) -> bool:
    """Whether ``word`` (an option or a metavar) appears in ``text`` as a whole word."""
    return re.search(rf"(?<![\w-]){re.escape(word)}(?![\w-])", text) is not None


COMMANDS = list(commands(typer.main.get_command(cli.app)))
SHARED = {"--json", "--quiet", "-q", "--xlsx"}  #: Options described once for every command.


def test_the_command_table_lists_every_command() -> None:
    table = section("Commands").split("Common to the commands")[0]
    for name, _ in COMMANDS:
        assert f"`{name.removeprefix('tolalloc ')}" in table, name


@pytest.mark.parametrize(("name", "command"), COMMANDS, ids=[name for name, _ in COMMANDS])
def test_every_command_and_option_is_documented(name: str, command: Any) -> None:
    """Each command has its section; each of its arguments and options (every spelling:
    --fresh and --force, -j and --jobs, --certify and --no-certify) appears there; --json,
    --quiet and --xlsx, which the commands share, in their list (and in the synopsis)."""
    text = section(name)
    common = section("Commands").split("### ")[0]
    assert "`--help`" in common
    for parameter in command.params:
        if parameter.param_type_name == "argument":
            assert mentions(text, parameter.metavar or parameter.name.upper()), parameter.name
            continue
        spellings = [*parameter.opts, *parameter.secondary_opts]
        if set(spellings) & SHARED:  # in the synopsis; every spelling in the shared list
            assert any(mentions(text, s) for s in spellings), (name, spellings)
            assert all(f"`{s}" in common for s in spellings), spellings
        else:
            assert all(mentions(text, s) for s in spellings), (name, spellings)


# ----------------------------------------------------------------------------- JSON


def run_json(*arguments: str) -> Any:
    result = CliRunner().invoke(cli.app, [*arguments, "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def documented(keys: Any, title: str) -> list[str]:
    """The keys not in backticks in the JSON output section ``title``."""
    text = section(title, within="JSON output")
    return [k for k in keys if f"`{k}`" not in text]


@pytest.fixture(scope="module")
def allocation_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    document = run_json("allocate", str(FLAGSHIP), "--quiet")
    path = tmp_path_factory.mktemp("reference") / "allocation.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    return path, document


def test_analyze_json_keys_are_documented() -> None:
    """analyze --json: every key of the document, of a result line and of its proof."""
    document = run_json("analyze", str(FLAGSHIP), "--quiet")
    line = document["results"][0]
    proofs = [r["proof"] for r in document["results"] if r["proof"] is not None]
    assert proofs, "the flagship's lines are proven"
    assert not documented([*document, *line, *proofs[0]], "analyze")


def test_allocate_json_keys_are_documented(allocation_file: tuple[Path, dict]) -> None:
    """allocate --json: the document, a parameter entry, a requirement entry and its proof."""
    document = allocation_file[1]
    parameter = next(iter(document["parameters"].values()))
    requirement = document["requirements"][0]
    assert requirement["proof"] is not None
    keys = [*document, *parameter, *requirement, *requirement["proof"]]
    assert not documented(keys, "allocate")


def test_proof_methods_are_documented() -> None:
    """Every method a proof can report (certification.PROOF_METHODS), quoted as JSON."""
    text = section("analyze", within="JSON output")
    assert not [m for m in PROOF_METHODS if f'`"{m}"`' not in text]


def test_verify_json_keys_are_documented(allocation_file: tuple[Path, dict]) -> None:
    document = run_json("verify", str(FLAGSHIP), "--allocation", str(allocation_file[0]),
                        "--samples", "200", "--quiet")
    requirement = document["requirements"][0]
    assert requirement["vertex_check"] is not None
    keys = [*document, *requirement, *requirement["vertex_check"]]
    assert not documented(keys, "verify")


def test_other_json_keys_are_documented() -> None:
    """check, the catalogues, sensitivity and map on the flagship (the cheap commands)."""
    check = run_json("check", str(FLAGSHIP))
    parameter = next(p for p in check["parameters"] if p["tolerance"] is not None)
    output = next(iter(check["outputs"].values()))
    assert not documented([*check, *parameter, *parameter["tolerance"], *output,
                           *check["requirements"][0], *check["workspace"]], "check")
    iso286 = run_json("catalogue", "iso286", "--size", "200")
    assert not documented(iso286, "catalogue iso286")
    iso492 = run_json("catalogue", "iso492", "--bore", "15")
    assert not documented([*iso492, *iso492["classes"]["normal"]], "catalogue iso492")
    sensitivity = run_json("sensitivity", str(FLAGSHIP))
    assert not documented(sensitivity, "sensitivity")
    error_map = run_json("map", str(FLAGSHIP), "--x", "la", "--y", "lb", "--resolution", "5",
                         "--quiet")
    component = next(iter(error_map["components"].values()))
    assert not documented([*error_map, *component], "map")


# ----------------------------------------------------------------------------- exit codes


def test_every_exit_code_is_documented() -> None:
    """Each EXIT_* constant of the command line is a row of the exit-code table."""
    codes = {name: value for name, value in vars(cli).items() if name.startswith("EXIT_")}
    assert len(codes) >= 8
    table = section("Exit codes")
    missing = [name for name, value in codes.items() if f"\n| {value} |" not in table]
    assert not missing, missing


# ----------------------------------------------------------------------------- links, API


def test_sections_cited_by_the_code_exist() -> None:
    """Every section of docs/reference.md that tolalloc/ or tests/ cite (the file's name, a
    comma and the section's title in double quotes) is a heading of the reference."""
    titles = {title for _, title in headings()}
    cited = set()
    for path in [*ROOT.glob("tolalloc/**/*.py"), *ROOT.glob("tests/**/*.py")]:
        text = " ".join(path.read_text(encoding="utf-8").split())
        cited |= {(path.name, m) for m in re.findall(r'docs/reference\.md, "([^"]+)"', text)}
    assert cited
    missing = sorted((name, title) for name, title in cited if title not in titles)
    assert not missing, missing


def test_internal_links_resolve() -> None:
    anchors = {slug(title) for _, title in headings()}
    links = set(re.findall(r"\]\(#([^)]+)\)", TEXT))
    assert links
    assert not sorted(links - anchors)


def test_the_python_api_exists() -> None:
    """Every tolalloc.MODULE.NAME the reference names can be imported."""
    names = set(re.findall(r"`(tolalloc(?:\.\w+)+)", TEXT))
    assert len(names) > 15
    missing = []
    for dotted in sorted(names):
        module_name, _, attribute = dotted.rpartition(".")
        try:
            module = importlib.import_module(module_name)
        except ImportError:
            module, attribute = importlib.import_module(dotted), ""
        if attribute and not hasattr(module, attribute):
            missing.append(dotted)
    assert not missing, missing


#: An absolute path of a development machine.
MACHINE_PATH = re.compile(r"(?<![\w.])/(?:work|home|Users|root)/")
#: A relative path that may climb out of the directory it is written in.
CLIMBING_PATH = re.compile(r"(?:\.\./)+[\w.-]+")
#: A Markdown file named anywhere (it must be one of the repository's).
MARKDOWN_NAME = re.compile(r"\b[\w-]+\.md\b")
#: A numbered section cited by the word before it (only the paper's are allowed).
SECTION_CITATION = re.compile(r"(\S+)\s*\N{SECTION SIGN}")


def test_nothing_points_outside_the_repository() -> None:
    """The repository stands alone: no path of a development machine or above the repository,
    no Markdown file it does not hold, and no numbered section of a document other than the
    paper (the development notes users do not have). This file is checked too."""
    markdown = {p.name for p in ROOT.rglob("*.md") if ".venv" not in p.parts}
    for path in [REFERENCE, ROOT / "README.md", *ROOT.glob("tolalloc/**/*.py"),
                 *ROOT.glob("tests/*.py"), *ROOT.glob("problems/*.toml")]:
        text = path.read_text(encoding="utf-8")
        assert not MACHINE_PATH.search(text), path.name
        climbing = [m.group(0) for m in CLIMBING_PATH.finditer(text)
                    if not (path.parent / m.group(0)).resolve().is_relative_to(ROOT)]
        assert not climbing, (path.name, climbing)
        assert not [n for n in MARKDOWN_NAME.findall(text) if n not in markdown], path.name
        cited = [m.group(1) for m in SECTION_CITATION.finditer(text)]
        assert not [c for c in cited if c.strip("\"'").lower() != "paper"], (path.name, cited)


def test_the_readme_names_every_module() -> None:
    """The README's layout has a line for every module of the package and its subpackages,
    and its first lines are the two commands that CI runs (.ci/run)."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    layout = readme.split("## Layout")[1].split("\n## ")[0]
    modules = [p.stem for p in (ROOT / "tolalloc").glob("*.py") if p.stem != "__init__"]
    for package in ("proof", "optimise"):
        assert f"`{package}/`" in layout
        part = layout.split(f"`{package}/`")[1].split("\n- ")[0]
        modules_of = [p.stem for p in (ROOT / "tolalloc" / package).glob("*.py")
                      if p.stem != "__init__"]
        assert not [m for m in modules_of if f"`{m}`" not in part], package
    assert not [m for m in modules if f"- `{m}`" not in layout]
    first = readme.split("```bash\n")[1].split("```")[0].splitlines()
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").replace(" --quiet", "")
    assert len(first) == 2
    assert first[0] == "python -m pip install . && tolalloc allocate"
    assert first[0] in ci
    assert first[1].startswith('python -m pip install ".[test]" && python -m pytest')
    assert first[1] in ci


def test_the_readme_lists_every_example_and_benchmark() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    examples = [p.name for p in (ROOT / "problems").glob("*.toml")]
    assert not [name for name in examples if f"`problems/{name}`" not in readme]
    benchmarks = [p.name for p in (ROOT / "tests" / "benchmarks").glob("bench_*.py")]
    assert not [name for name in benchmarks if f"tests/benchmarks/{name}" not in readme]


def test_the_help_points_to_the_reference() -> None:
    """`tolalloc --help` ends with the exit codes and where the reference is."""
    result = CliRunner().invoke(cli.app, ["--help"], terminal_width=100)
    assert result.exit_code == 0
    text = " ".join(result.stdout.split())
    assert "docs/reference.md" in text
    codes = {value for name, value in vars(cli).items() if name.startswith("EXIT_")}
    assert not [code for code in codes if not re.search(rf"\b{code}\b", text)]
