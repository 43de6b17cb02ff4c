"""The key tables of docs/reference.md, generated from tolalloc.fileformat.

:mod:`tolalloc.fileformat` declares every table and key of problem and study files (the parser
and ``tolalloc schema`` use the same declarations). This script renders each table as a
Markdown table (key, what it holds, required, description) and writes it into
docs/reference.md between the markers

    <!-- keys: ID -->

    | key | holds | required | description |
    ...

    <!-- /keys -->

where ID is the table's heading as a file writes it (``[parameters.NAME]``,
``[tolerances.CLASS] kind = "iso286"``, ``study: [[sweep]]``...). Run it after changing the
declarations; ``--check`` only says whether the reference is up to date (tests/
test_reference_docs.py runs the same check)::

    python docs/keytables.py           # rewrite docs/reference.md
    python docs/keytables.py --check   # exit 1 when docs/reference.md is out of date
"""

from __future__ import annotations

import re
import sys
from collections.abc import Iterator
from pathlib import Path

from tolalloc import fileformat as ff

REFERENCE = Path(__file__).resolve().parent / "reference.md"
BLOCK = re.compile(r"(<!-- keys: (?P<id>.+?) -->\n)(?P<body>.*?)(<!-- /keys -->)", re.S)


def _number(value: float) -> str:
    return f"{value:g}"


def holds(node: ff.Node) -> str:
    """What a key holds, in a few words: its type, allowed values and range."""
    if isinstance(node, ff.Scalar):
        text = {"string": "string", "number": "number", "integer": "integer",
                "boolean": "boolean"}[node.type]
        if node.non_empty:
            text = "non-empty " + text
        if node.minimum is not None and node.maximum is not None:
            return f"{text}, {_number(node.minimum)} to {_number(node.maximum)}"
        if node.minimum is not None:
            return f"{text} ≥ {_number(node.minimum)}"
        if node.exclusive_minimum is not None:
            return f"{text} > {_number(node.exclusive_minimum)}"
        return text
    if isinstance(node, ff.Quantity):
        return "value > 0" if node.positive else "value"
    if isinstance(node, ff.Choice):
        if node.catalogue == "iso286":
            return "ISO 286 grade"
        if node.catalogue == "iso492":
            return "ISO 492 class"
        return "one of " + ", ".join(f'`"{v}"`' for v in node.values)
    if isinstance(node, ff.Array) and isinstance(node.items, ff.Choice) and node.items.values:
        names = ", ".join(f'`"{v}"`' for v in node.items.values)
        return f"array of {_count(node)}names from {names}"
    if isinstance(node, ff.AnyOf):
        return " or ".join(dict.fromkeys(holds(option) for option in node.options))
    if isinstance(node, ff.Array):
        return f"array of {_count(node)}{_plural(holds(node.items))}"
    if isinstance(node, ff.Map):
        return f"table NAME = {holds(node.value)}"
    if isinstance(node, ff.Tagged):
        return f"table (its `{node.tag}` picks its keys)"
    if isinstance(node, ff.Cost):
        return "table OPTION = cost, or a cost model"
    if isinstance(node, ff.Table):
        return "table"
    return "TOML value"


def _count(node: ff.Array) -> str:
    """How many items an array holds: ``2 ``, ``≥ 1 `` or nothing."""
    if node.max_items is not None and node.max_items == node.min_items:
        return f"{node.min_items} "
    return f"≥ {node.min_items} " if node.min_items else ""


def _plural(text: str) -> str:
    first, _, rest = text.partition(" ")
    plural = {"value": "values", "string": "strings", "number": "numbers", "table": "tables",
              "TOML": "TOML", "ISO": "ISO"}.get(first, first)
    if plural == "TOML":
        return "TOML values"
    return f"{plural} {rest}".strip() if plural != "ISO" else text.replace("class", "classes") \
        .replace("grade", "grades")


def table_markdown(table: ff.Table) -> str:
    """A Markdown table of a declared table's keys."""
    lines = ["| key | holds | required | description |", "|---|---|---|---|"]
    for key in table.keys:
        description = key.node.description or "-"
        required = "yes" if key.required else (
            "exactly one" if table.exactly_one or key.name in table.one_of else "no")
        lines.append(f"| `{key.name}` | {holds(key.node)} | {required} | "
                     f"{description.replace('|', chr(92) + '|')} |")
    return "\n".join(lines) + "\n"


def _tables(node: ff.Node, heading: str) -> Iterator[tuple[str, ff.Table]]:
    """Every table declared under ``node``, with the heading a file writes it under."""
    if isinstance(node, ff.Table):
        yield heading, node
        for key in node.keys:
            yield from _tables(key.node, _join(heading, key.name))
    elif isinstance(node, ff.Map):
        yield from _tables(node.value, _join(heading, "NAME"))
    elif isinstance(node, ff.Array):
        yield from _tables(node.items, f"[{heading}]" if heading.startswith("[") else heading)
    elif isinstance(node, ff.AnyOf):
        for option in node.options:
            yield from _tables(option, heading)
    elif isinstance(node, ff.Tagged):
        for variant, table in node.variants.items():
            # A cost model is the same table wherever a cost is given: one block for all.
            yield (f'cost model "{variant}"' if node.tag == "model" else
                   f'{heading} {node.tag} = "{variant}"'), table
            for key in table.keys:
                yield from _tables(key.node, _join(heading, key.name))
    elif isinstance(node, ff.Cost):
        yield from _tables(node.model, heading)


def _join(heading: str, name: str) -> str:
    """``[a.b]`` and ``c`` -> ``[a.b.c]``; the top level -> ``[c]``."""
    if not heading:
        return f"[{name}]"
    inner = heading.strip("[]").split(" ")[0]
    if inner == "parameters.NAME" or inner.startswith("tolerances.NAME"):
        inner = inner.replace("tolerances.NAME", "tolerances.CLASS")
    return f"[{inner}.{name}]"


def sections() -> dict[str, str]:
    """Every generated block: its id -> the Markdown table of its keys."""
    out: dict[str, str] = {}
    for prefix, root in (("problem", ff.PROBLEM_FILE), ("study", ff.STUDY_FILE)):
        for heading, table in _tables(root, ""):
            name = heading.replace("tolerances.NAME", "tolerances.CLASS")
            out[f"{prefix}: {name or 'top level'}"] = table_markdown(table)
    return out


def render(text: str) -> str:
    """``text`` (docs/reference.md) with every block regenerated.

    Raises
    ------
    KeyError
        For a block whose id is not a declared table, or a declared table without a block.
    """
    wanted = sections()
    seen: list[str] = []

    def replace(match: re.Match[str]) -> str:
        ident = match["id"]
        if ident not in wanted:
            raise KeyError(f"docs/reference.md: no declared table {ident!r}")
        seen.append(ident)
        return match.group(1) + "\n" + wanted[ident] + "\n" + match.group(4)

    result = BLOCK.sub(replace, text)
    missing = [ident for ident in wanted if ident not in seen]
    if missing:
        raise KeyError(f"docs/reference.md: no block for {', '.join(missing)}")
    return result


def main(argv: list[str]) -> int:
    text = REFERENCE.read_text(encoding="utf-8")
    updated = render(text)
    if "--check" in argv:
        if updated != text:
            print("docs/reference.md is out of date: run python docs/keytables.py",
                  file=sys.stderr)
            return 1
        return 0
    if updated != text:
        REFERENCE.write_text(updated, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
