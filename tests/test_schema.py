"""`tolalloc schema`: the JSON Schema of problem and study files, and its agreement with the parser.

Independent references: the JSON Schema 2020-12 meta-schema (shipped by the ``jsonschema``
library, which also does every validation here: none of its code is tolalloc's), and the parser
itself (``parse_problem``, ``parse_study``), whose checks are hand-written code. Every file of
problems/, the built-in problem, the TOML examples of the README and docs/reference.md, the
error tests' base problem and imported URDFs validate; structural mistakes generated from them
by hypothesis (an unknown key, a value of the wrong type, a required key left out, a name
outside its allowed values) are rejected by both the parser and the schema.
"""

from __future__ import annotations

import copy
import json
import re
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from tolalloc.cli import app
from tolalloc.errors import ProblemError
from tolalloc.fileformat import (
    PROBLEM_FILE,
    STUDY_FILE,
    AnyOf,
    Array,
    Choice,
    Cost,
    Map,
    Node,
    Quantity,
    Scalar,
    Table,
    Tagged,
)
from tolalloc.importer import import_urdf
from tolalloc.problem import parse_problem
from tolalloc.schema import schema
from tolalloc.studies import parse_study

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"


def readme_examples() -> list[dict[str, Any]]:
    """The TOML blocks of the README and of docs/reference.md (whole problem and study files;
    the fragments there are ``text`` blocks)."""
    text = "".join((ROOT / name).read_text(encoding="utf-8")
                   for name in ("README.md", "docs/reference.md"))
    return [tomllib.loads(block) for block in re.findall(r"```toml\n(.*?)```", text, re.S)]


def is_study(data: dict[str, Any]) -> bool:
    return "sweep" in data


def corpus() -> list[tuple[str, dict[str, Any]]]:
    from test_problem_errors import BASE

    files = [(p.name, tomllib.loads(p.read_text(encoding="utf-8")))
             for p in sorted(PROBLEMS.glob("*.toml"))]
    files.append(("builtin", tomllib.loads((ROOT / "tolalloc" / "data" / "femoral_neck.toml")
                                            .read_text(encoding="utf-8"))))
    files += [(f"docs[{i}]", data) for i, data in enumerate(readme_examples())]
    files.append(("test_problem_errors.BASE", tomllib.loads(BASE)))
    urdf = ROOT / "tests" / "data" / "urdf"
    files.append(("panda import", tomllib.loads(import_urdf(urdf / "panda.urdf", "panda_link0",
                                                            "panda_rightfinger").text)))
    return files


CORPUS = corpus()
SCHEMAS = {"problem": schema("problem"), "study": schema("study")}
VALIDATORS = {kind: jsonschema.Draft202012Validator(s) for kind, s in SCHEMAS.items()}


def parser_accepts(data: dict[str, Any]) -> bool:
    """The parser's verdict; anything but a ProblemError would be a crash, and fails here."""
    try:
        if is_study(data):
            parse_study(data, source=str(PROBLEMS / "study.toml"))
        else:
            parse_problem(data)
    except ProblemError:
        return False
    return True


def schema_accepts(data: dict[str, Any]) -> bool:
    return VALIDATORS["study" if is_study(data) else "problem"].is_valid(data)


@pytest.mark.parametrize("kind", ["problem", "study"])
def test_schema_is_valid_against_the_2020_12_meta_schema(kind: str) -> None:
    """The 2020-12 meta-schema (jsonschema's copy) accepts both schemas, and jsonschema picks
    the 2020-12 validator from their $schema."""
    document = SCHEMAS[kind]
    assert document["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(document)
    assert jsonschema.validators.validator_for(document) is jsonschema.Draft202012Validator


@pytest.mark.parametrize(("name", "data"), CORPUS, ids=[name for name, _ in CORPUS])
def test_every_valid_file_validates(name: str, data: dict[str, Any]) -> None:
    """problems/, the built-in problem, the documents' examples, the error tests' base and an
    imported URDF: accepted by the parser and by the schema."""
    assert parser_accepts(data), name
    errors = [f"{list(e.path)}: {e.message}"
              for e in VALIDATORS["study" if is_study(data) else "problem"].iter_errors(data)]
    assert not errors, errors


def test_schema_command_prints_the_schema() -> None:
    """`tolalloc schema` and `tolalloc schema study` print the same documents as the library."""
    for arguments, kind in ((["schema"], "problem"), (["schema", "study", "--json"], "study")):
        result = CliRunner().invoke(app, arguments)
        assert result.exit_code == 0, result.output
        assert json.loads(result.stdout) == SCHEMAS[kind]
    assert CliRunner().invoke(app, ["schema", "studies"]).exit_code == 2


def test_schema_lists_the_names_the_parser_takes() -> None:
    """Enums come from the same tuples the parser checks against: tolerance kinds, methods,
    length and angle units, and the cost models; descriptions carry units."""
    from tolalloc.costs import COST_MODELS
    from tolalloc.fileformat import METHODS, TOLERANCE_KINDS
    from tolalloc.units import ANGLE_UNITS, LENGTH_UNITS

    text = json.dumps(SCHEMAS["problem"])
    classes = SCHEMAS["problem"]["properties"]["tolerances"]["additionalProperties"]
    assert classes["properties"]["kind"]["enum"] == list(TOLERANCE_KINDS)
    requirement = SCHEMAS["problem"]["properties"]["requirements"]["items"]
    assert requirement["properties"]["method"]["enum"] == list(METHODS)
    units = SCHEMAS["problem"]["properties"]["units"]["properties"]
    assert set(LENGTH_UNITS) <= set(units["length"]["enum"])
    assert set(ANGLE_UNITS) <= set(units["angle"]["enum"])
    continuous = next(c["then"] for c in classes["allOf"]
                      if c["if"]["properties"]["kind"]["const"] == "continuous")
    assert continuous["properties"]["cost"]["properties"]["model"]["enum"] == list(COST_MODELS)
    assert "[mm]" in text and "[file unit]" in text


# --------------------------------------------------------------------------- mutations


@dataclass(frozen=True)
class Site:
    """A place in a file's data and the declaration of what it holds."""

    path: tuple[Any, ...]  #: Keys and indices from the root to the value.
    node: Node


def sites(value: Any, node: Node, path: tuple[Any, ...] = ()) -> Iterator[Site]:
    """Every declared place of ``value``, with its declaration (recursively)."""
    yield Site(path, node)
    if isinstance(node, Table) and isinstance(value, dict):
        for key in node.keys:
            if key.name in value:
                yield from sites(value[key.name], key.node, (*path, key.name))
    elif isinstance(node, Map) and isinstance(value, dict):
        for name, item in value.items():
            yield from sites(item, node.value, (*path, name))
    elif isinstance(node, Array) and isinstance(value, list):
        for index, item in enumerate(value):
            yield from sites(item, node.items, (*path, index))
    elif isinstance(node, Tagged) and isinstance(value, dict) and value.get(node.tag) in \
            node.variants:
        yield from sites(value, node.variants[value[node.tag]], path)
    elif isinstance(node, Cost) and isinstance(value, dict):
        yield from sites(value, node.model if node.model.tag in value else node.options, path)
    elif isinstance(node, AnyOf):
        tables = [o for o in node.options if isinstance(o, Table)]
        if isinstance(value, dict) and tables:
            yield from sites(value, tables[0], path)
        for option in node.options:  # an array of strings (a chain split over lines)
            if isinstance(option, Array) and isinstance(value, list):
                yield from sites(value, option, path)


def get(data: Any, path: tuple[Any, ...]) -> Any:
    for part in path:
        data = data[part]
    return data


def wrong_values(node: Node) -> list[Any]:
    """Values of a type that ``node`` does not take."""
    if isinstance(node, Scalar):
        return {"string": [3, True, [], {}], "number": ["3", True, [], {}],
                "integer": ["3", True, 2.5, []], "boolean": [1, "true", []]}[node.type]
    if isinstance(node, Quantity | Choice):
        return [True, [], {}]
    if isinstance(node, AnyOf):
        return [True, {}] if not any(isinstance(o, Table) for o in node.options) else [True]
    if isinstance(node, Array):
        return ["x", 3, {}]
    if isinstance(node, Table | Map | Tagged | Cost):
        return [3, "x", []]
    return []


def unknown_name(node: Choice) -> str:
    if node.catalogue == "iso286":
        return "IT19"
    if node.catalogue == "iso492":
        return "P3"
    return "xx-" + "-".join(node.values)


@dataclass(frozen=True)
class Mutation:
    kind: str
    path: tuple[Any, ...]
    key: str | None = None
    value: Any = None

    def apply(self, data: dict[str, Any]) -> dict[str, Any]:
        edited = copy.deepcopy(data)
        parent = get(edited, self.path)
        if self.kind == "unknown":
            parent[self.key] = 1
        elif self.kind == "missing":
            del parent[self.key]
        else:
            get(edited, self.path[:-1])[self.path[-1]] = self.value
        return edited


def mutations(data: dict[str, Any]) -> list[Mutation]:
    """Every structural mistake one edit makes at a declared place of ``data``."""
    found: list[Mutation] = []
    root = STUDY_FILE if is_study(data) else PROBLEM_FILE
    typed: set[tuple[Any, ...]] = set()
    for site in sites(data, root):
        value = get(data, site.path)
        node = site.node
        if isinstance(node, Table) and isinstance(value, dict):
            found.append(Mutation("unknown", site.path, key="zz_" + "_".join(node.names)[:12]))
            found += [Mutation("missing", site.path, key=k) for k in node.required if k in value]
        if isinstance(node, Choice) and site.path and isinstance(value, str):
            found.append(Mutation("enum", site.path, value=unknown_name(node)))
        if site.path and site.path not in typed:  # the outermost declaration of the place
            typed.add(site.path)
            found += [Mutation("type", site.path, value=v) for v in wrong_values(node)]
    return found


# The imported URDF only repeats the same tables many times: left out of the mutations.
MUTATED = [(name, data) for name, data in CORPUS if name != "panda import"]
MUTATIONS = [(name, m) for name, data in MUTATED for m in mutations(data)]


def test_every_kind_of_mistake_is_generated() -> None:
    """The generator finds all four kinds of mistake in the corpus (it cannot pass vacuously)."""
    kinds = {m.kind for _, m in MUTATIONS}
    assert kinds == {"unknown", "missing", "type", "enum"}
    assert len(MUTATIONS) > 500


def test_parser_and_schema_reject_every_single_edit_mistake() -> None:
    """Each of the deterministic mistakes (every declared place of every corpus file, each
    kind of mistake that place admits): the parser raises ProblemError and the schema
    rejects it."""
    disagreements = []
    for name, mutation in MUTATIONS:
        edited = mutation.apply(dict(MUTATED)[name])
        verdicts = parser_accepts(edited), schema_accepts(edited)
        if any(verdicts):
            disagreements.append((name, mutation, verdicts))
    assert not disagreements, disagreements[:5]


IDENTIFIER = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,12}", fullmatch=True)
WRONG = {
    "string": st.one_of(st.integers(), st.booleans(), st.lists(st.integers(), max_size=2),
                        st.floats(allow_nan=False, allow_infinity=False)),
    "number": st.one_of(st.text(max_size=5), st.booleans(), st.lists(st.integers(), max_size=2)),
    "integer": st.one_of(st.text(max_size=5), st.booleans(),
                         st.floats(allow_nan=False, allow_infinity=False).filter(
                             lambda v: not float(v).is_integer())),
    "boolean": st.one_of(st.integers(), st.text(max_size=5)),
    "value": st.one_of(st.booleans(), st.lists(st.integers(), max_size=2),
                       st.dictionaries(IDENTIFIER, st.integers(), max_size=2)),
    "table": st.one_of(st.integers(), st.text(max_size=5), st.lists(st.integers(), max_size=2)),
    "array": st.one_of(st.integers(), st.text(max_size=5),
                       st.dictionaries(IDENTIFIER, st.integers(), max_size=2)),
}


def invalid_name(node: Choice, name: str) -> bool:
    """Whether the parser's own readers refuse ``name`` where ``node`` is declared."""
    from tolalloc import catalogues
    from tolalloc.units import canonical_unit

    try:
        if node.catalogue == "iso286":
            catalogues.iso286_grade(name)
        elif node.catalogue == "iso492":
            catalogues.bearing_class(name)
        elif "mm" in node.values or "deg" in node.values:
            return canonical_unit(name) not in node.values
        else:
            return name not in node.values
    except ProblemError:
        return True
    return False


def wrong_strategy(node: Node) -> st.SearchStrategy[Any]:
    if isinstance(node, Scalar):
        return WRONG[node.type]
    if isinstance(node, Quantity | Choice | AnyOf):
        return WRONG["value"].filter(lambda v: not isinstance(v, dict)) if isinstance(
            node, AnyOf) and any(isinstance(o, Table) for o in node.options) else WRONG["value"]
    return WRONG["array"] if isinstance(node, Array) else WRONG["table"]


def places(data: dict[str, Any]) -> list[tuple[tuple[Any, ...], list[Node]]]:
    """Each declared place of a file: its path and its declarations, the outermost first."""
    found: dict[tuple[Any, ...], list[Node]] = {}
    for site in sites(data, STUDY_FILE if is_study(data) else PROBLEM_FILE):
        found.setdefault(site.path, []).append(site.node)
    return list(found.items())


PLACES = [(name, path, nodes) for name, data in CORPUS for path, nodes in places(data)]


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_parser_and_schema_reject_generated_mistakes(data: st.DataObject) -> None:
    """Hypothesis picks a file of the corpus, a declared place in it and a mistake there: a
    random unknown key in a table, a random value of a type the place does not take, a required
    key left out, or a random name outside a place's allowed names. The parser raises
    ProblemError and the schema rejects the edited file."""
    name, path, nodes = data.draw(st.sampled_from(PLACES))
    document = copy.deepcopy(dict(CORPUS)[name])
    value = get(document, path)
    table = next((n for n in nodes if isinstance(n, Table)), None)
    choice = next((n for n in nodes if isinstance(n, Choice)), None)
    kinds = ["type"] if path and type(nodes[0]) is not Node else []  # a bare Node: anything
    if table is not None and isinstance(value, dict):
        kinds += ["unknown"] + (["missing"] if any(k in value for k in table.required) else [])
    if choice is not None and isinstance(value, str):
        kinds.append("enum")
    if not kinds:
        return
    kind = data.draw(st.sampled_from(kinds))
    if kind == "unknown":
        assert table is not None
        value[data.draw(IDENTIFIER.filter(lambda k: k not in table.names))] = data.draw(
            st.integers())
    elif kind == "missing":
        assert table is not None
        del value[data.draw(st.sampled_from([k for k in table.required if k in value]))]
    else:
        new = (data.draw(st.text(min_size=1, max_size=8).filter(
            lambda v: invalid_name(choice, v))) if kind == "enum" and choice is not None else
            data.draw(wrong_strategy(nodes[0])))
        get(document, path[:-1])[path[-1]] = new
    assert not parser_accepts(document), (name, path, kind)
    assert not schema_accepts(document), (name, path, kind)
