"""Malformed problem files: every mistake is a ProblemError naming its key path.

Independent reference: docs/reference.md. Its "Problem file" section defines what a valid file
is (values, parameters, tolerance classes, chains, outputs, requirements) and "Exit codes" says
that invalid input exits with code 2 and the message names the file, the key path, what was
found and what is expected, without a traceback. Each case below starts from a
valid base problem (checked valid by ``test_base_problem_is_valid``) and makes exactly one
mistake; the expected key path is read off the documented key structure (``parameters.NAME.KEY``,
``tolerances.CLASS.KEY``, ``chains.NAME``, ``outputs.NAME.KIND``, ``requirements[INDEX].KEY``,
``units.KEY``, ``workspace.KEY``), and the suggestion is the valid name the misspelling is
closest to.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tolalloc.cli import app
from tolalloc.errors import ProblemError
from tolalloc.problem import loads_problem

# A valid problem that uses every kind of tolerance class, so that each mistake below can be
# made in exactly one place.
BASE = '''\
[problem]
name = "mistakes base"

[units]
length = "mm"
angle = "deg"

[parameters]
la     = { value = 100, range = [50, 150], size = 200, tolerance = "length" }
lb     = { value = 100, tolerance = "fine" }
g1     = { value = 5, range = [-90, 90], tolerance = "joint" }
b1     = { value = 33, tolerance = "machined" }
lc     = { value = 40, tolerance = "choice" }
ld     = { value = 10, tolerance = "0.01 mm" }
sleeve = { value = 20 }

[tolerances.length]
kind = "iso286"
grades = ["IT5", "IT6", "IT7"]
deviation = "band"
baseline = "IT6"
cost = { IT5 = 6.5, IT6 = 4.1, IT7 = 2.6 }

[tolerances.joint]
kind = "iso492"
classes = ["normal", "6", "5", "4"]
size = 15
span = 30
baseline = "4"
cost = { normal = 1.0, "6" = 1.5, "5" = 2.5, "4" = 4.0 }

[tolerances.fine]
kind = "continuous"
min = 0.005
max = 0.1
baseline = 0.02
cost = { model = "reciprocal", a = 0.5, b = 0.1 }

[tolerances.choice]
kind = "options"
options = { rough = 0.05, medium = 0.02, precise = 0.005 }
baseline = "medium"
cost = { rough = 1.0, medium = 2.0, precise = 5.0 }

[tolerances.machined]
kind = "processes"
baseline = 0.004
# processes start
[[tolerances.machined.process]]
name = "milling"
min = 0.005
max = 0.05
cost = { model = "reciprocal", a = 1.0, b = 0.05 }
[[tolerances.machined.process]]
name = "grinding"
min = 0.001
max = 0.005
cost = { model = "reciprocal-squared", a = 3.0, b = 0.0001 }
# processes end

[chains]
E = "tz(la) ty(lb) rz(g1) ry(b1)"
E_tip = "E tx(sleeve) tz(ld) ty(lc)"

[outputs]
twist_E = { twist = "E" }
entry   = { point = "E_tip" }
axis    = { line = ["E", "E_tip"] }
gap     = { distance = ["E", "E_tip"] }

[[requirements]]
output = "entry"
limit = 0.05

[[requirements]]
output = "axis"
limit = 0.025
method = "worst-case"

[workspace]
grid = 5
'''

PROCESSES_BLOCK = BASE[BASE.index("# processes start") : BASE.index("# processes end")]
CHAINS_BLOCK = BASE[BASE.index("[chains]") : BASE.index("[outputs]")]


def with_mistake(*edits: tuple[str, str]) -> str:
    """The base text with each ``(old, new)`` applied; ``old`` must occur exactly once."""
    text = BASE
    for old, new in edits:
        assert text.count(old) == 1, f"edit target {old!r} occurs {text.count(old)} times"
        text = text.replace(old, new)
    assert text != BASE
    return text


@dataclass(frozen=True)
class Mistake:
    id: str
    text: str
    key: str  #: Expected in the message: the key path (or, for TOML syntax, the position).
    suggestion: str | None = None  #: The valid name the message should suggest.


LA = 'la     = { value = 100, range = [50, 150], size = 200, tolerance = "length" }'
REQ0 = '[[requirements]]\noutput = "entry"\nlimit = 0.05'
REQ1 = 'output = "axis"\nlimit = 0.025\nmethod = "worst-case"'

MISTAKES = [
    # --- TOML itself
    Mistake("toml-syntax", with_mistake(('name = "mistakes base"', 'name = "mistakes base')),
            "line 2"),
    # --- unknown keys, with suggestions
    Mistake("unknown-top-level-key",
            with_mistake(('[[requirements]]\noutput = "entry"',
                          '[[requirments]]\noutput = "entry"')),
            "requirments", "requirements"),
    Mistake("unknown-parameter-key", with_mistake(("range = [50, 150]", "rnage = [50, 150]")),
            "parameters.la.rnage", "range"),
    Mistake("unknown-class-key", with_mistake(('grades = ["IT5"', 'grade = ["IT5"')),
            "tolerances.length.grade", "grades"),
    Mistake("unknown-units-key", with_mistake(('length = "mm"', 'lenght = "mm"')),
            "units.lenght", "length"),
    # --- wrong types
    Mistake("value-string", with_mistake(("la     = { value = 100,", 'la     = { value = "abc",')),
            "parameters.la.value"),
    Mistake("range-number", with_mistake(("range = [50, 150]", "range = 5")),
            "parameters.la.range"),
    Mistake("grid-float", with_mistake(("grid = 5", "grid = 2.5")), "workspace.grid"),
    Mistake("limit-bool", with_mistake(("limit = 0.05", "limit = true")),
            "requirements[0].limit"),
    Mistake("value-missing", with_mistake(("sleeve = { value = 20 }", "sleeve = { size = 20 }")),
            "parameters.sleeve.value"),
    # --- chains
    Mistake("chain-unknown-parameter", with_mistake(("tz(la) ty(lb)", "tz(la) ty(lbb)")),
            "chains.E", "lb"),
    Mistake("chain-unknown-insertion", with_mistake(('"E tx(sleeve)', '"EE tx(sleeve)')),
            "chains.E_tip", "E"),
    Mistake("chain-unknown-transform", with_mistake(("tz(la) ty(lb)", "tzz(la) ty(lb)")),
            "chains.E", "tz"),
    Mistake("chain-dh-argument-count", with_mistake(("ty(lb) rz(g1)", "dh(g1, lb)")),
            "chains.E"),
    Mistake("expression-product-of-parameters", with_mistake(("tz(la)", "tz(la*lb)")),
            "chains.E"),
    Mistake("expression-dangling-operator", with_mistake(("tz(la)", "tz(la +)")), "chains.E"),
    Mistake("expression-unbalanced", with_mistake(("tz(la)", "tz((la)")), "chains.E"),
    Mistake("expression-unit-times-parameter", with_mistake(("tz(la)", "tz(2 mm * la)")),
            "chains.E"),
    Mistake("expression-division-by-zero", with_mistake(("tz(la)", "tz(la / 0)")), "chains.E"),
    Mistake("expression-angle-constant-in-translation",
            with_mistake(("tx(sleeve)", "tx(sleeve + 90 deg)")), "chains.E_tip"),
    Mistake("parameter-length-and-angle", with_mistake(("ry(b1)", "ry(b1) tx(b1)")),
            "parameters.b1"),
    Mistake("parameter-unused",
            with_mistake(("sleeve = { value = 20 }", "sleeve = { value = 20 }\nspare = 3")),
            "parameters.spare"),
    Mistake("chain-cycle", with_mistake(('ry(b1)"', 'ry(b1) E_tip"')), "chains.E"),
    Mistake("chains-empty", with_mistake((CHAINS_BLOCK, "[chains]\n\n")), "chains"),
    # --- parameters
    Mistake("range-reversed", with_mistake(("range = [50, 150]", "range = [150, 50]")),
            "parameters.la.range"),
    Mistake("range-empty", with_mistake(("range = [50, 150]", "range = [50, 50]")),
            "parameters.la.range"),
    Mistake("fixed-tolerance-negative",
            with_mistake(('tolerance = "0.01 mm"', "tolerance = -0.01")),
            "parameters.ld.tolerance"),
    Mistake("unknown-tolerance-class", with_mistake(('tolerance = "fine"', 'tolerance = "fien"')),
            "parameters.lb.tolerance", "fine"),
    Mistake("iso286-for-an-angle",
            with_mistake(('range = [-90, 90], tolerance = "joint"',
                          'range = [-90, 90], tolerance = "length"')),
            "parameters.g1.tolerance"),
    Mistake("weight-negative", with_mistake(("sleeve = { value = 20 }",
                                             "sleeve = { value = 20, weight = -1 }")),
            "parameters.sleeve.weight"),
    # --- units
    Mistake("unit-unknown", with_mistake(('length = "mm"', 'length = "furlong"')), "units.length"),
    Mistake("unit-wrong-kind-in-units", with_mistake(('angle = "deg"', 'angle = "mm"')),
            "units.angle"),
    Mistake("unit-wrong-kind-in-value",
            with_mistake(('lb     = { value = 100,', 'lb     = { value = "30 deg",')),
            "parameters.lb.value"),
    Mistake("value-string-without-unit",
            with_mistake(('lb     = { value = 100,', 'lb     = { value = "100",')),
            "parameters.lb.value"),
    Mistake("unit-wrong-kind-in-range",
            with_mistake(("range = [50, 150]", 'range = ["50 deg", 150]')),
            "parameters.la.range[0]"),
    Mistake("unit-wrong-kind-in-fixed-tolerance",
            with_mistake(('tolerance = "0.01 mm"', 'tolerance = "0.01 deg"')),
            "parameters.ld.tolerance"),
    Mistake("unit-wrong-kind-in-baseline",
            with_mistake(("baseline = 0.02", 'baseline = "0.02 deg"')),
            "tolerances.fine.baseline"),
    Mistake("unit-wrong-kind-in-limit", with_mistake(("limit = 0.05", 'limit = "0.05 deg"')),
            "requirements[0].limit"),
    # --- catalogues
    Mistake("iso286-unknown-grade", with_mistake(('grades = ["IT5", "IT6", "IT7"]',
                                                  'grades = ["IT5", "IT6", "IT19"]')),
            "tolerances.length.grades[2]"),
    Mistake("iso286-size-outside-table", with_mistake(("size = 200", "size = 4000")),
            "parameters.la.size"),
    Mistake("iso286-IT01-above-500mm",
            with_mistake(("size = 200", "size = 600"),
                         ('grades = ["IT5", "IT6", "IT7"]', 'grades = ["IT01", "IT6", "IT7"]'),
                         ("cost = { IT5 = 6.5,", "cost = { IT01 = 6.5,")),
            "parameters.la.size"),
    Mistake("iso492-unknown-class",
            with_mistake(('classes = ["normal", "6", "5", "4"]',
                          'classes = ["normal", "6", "5", "P7"]')),
            "tolerances.joint.classes[3]"),
    Mistake("iso286-unknown-deviation", with_mistake(('deviation = "band"', 'deviation = "bnad"')),
            "tolerances.length.deviation", "band"),
    # --- tolerance classes
    Mistake("tolerance-kind-unknown", with_mistake(('kind = "iso286"', 'kind = "iso268"')),
            "tolerances.length.kind", "iso286"),
    Mistake("cost-missing-option",
            with_mistake(("cost = { IT5 = 6.5, IT6 = 4.1, IT7 = 2.6 }",
                          "cost = { IT5 = 6.5, IT6 = 4.1 }")),
            "tolerances.length.cost"),
    Mistake("cost-unknown-option",
            with_mistake(("IT7 = 2.6 }", "IT7 = 2.6, IT8 = 1.6 }")),
            "tolerances.length.cost.IT8"),
    Mistake("cost-model-unknown",
            with_mistake(('model = "reciprocal", a = 0.5', 'model = "reciprocal-square", a = 0.5')),
            "tolerances.fine.cost.model", "reciprocal-squared"),
    Mistake("continuous-min-above-max", with_mistake(("min = 0.005\nmax = 0.1",
                                                      "min = 0.2\nmax = 0.1")),
            "tolerances.fine"),
    Mistake("continuous-baseline-outside", with_mistake(("baseline = 0.02", "baseline = 0.5")),
            "tolerances.fine.baseline"),
    Mistake("processes-without-processes", with_mistake((PROCESSES_BLOCK, "")),
            "tolerances.machined.process"),
    Mistake("baseline-unknown-grade", with_mistake(('baseline = "IT6"', 'baseline = "IT66"')),
            "tolerances.length.baseline", "IT6"),
    Mistake("baseline-unknown-option", with_mistake(('baseline = "medium"', 'baseline = "meduim"')),
            "tolerances.choice.baseline", "medium"),
    # --- outputs
    Mistake("output-two-kinds", with_mistake(('entry   = { point = "E_tip" }',
                                              'entry   = { point = "E_tip", frame = "E_tip" }')),
            "outputs.entry"),
    Mistake("output-unknown-kind", with_mistake(('entry   = { point = "E_tip" }',
                                                 'entry   = { pointt = "E_tip" }')),
            "outputs.entry.pointt", "point"),
    Mistake("line-one-chain", with_mistake(('axis    = { line = ["E", "E_tip"] }',
                                            'axis    = { line = "E_tip" }')),
            "outputs.axis.line"),
    Mistake("output-unknown-chain", with_mistake(('entry   = { point = "E_tip" }',
                                                  'entry   = { point = "E_tp" }')),
            "outputs.entry.point", "E_tip"),
    # --- requirements
    Mistake("requirement-missing-output", with_mistake(('output = "entry"', 'output = "entri"')),
            "requirements[0].output", "entry"),
    Mistake("requirement-missing-component",
            with_mistake((REQ0, REQ0 + '\ncomponent = "angle"')),
            "requirements[0].component"),
    Mistake("requirement-unknown-method", with_mistake(('method = "worst-case"', 'method = "rms"')),
            "requirements[1].method", "rss"),
    Mistake("limit-negative", with_mistake(("limit = 0.05", "limit = -0.05")),
            "requirements[0].limit"),
    Mistake("limit-zero", with_mistake(("limit = 0.025", "limit = 0")), "requirements[1].limit"),
    Mistake("requirement-twice", with_mistake((REQ1, REQ1.replace("axis", "entry"))),
            "requirements[1]"),
    # --- workspace
    Mistake("grid-too-small", with_mistake(("grid = 5", "grid = 1")), "workspace.grid"),
]

assert len(MISTAKES) >= 35
assert len({m.id for m in MISTAKES}) == len(MISTAKES)


def test_base_problem_is_valid() -> None:
    """The base text is valid, so each case's error comes from its one mistake."""
    problem = loads_problem(BASE)
    assert [p.name for p in problem.parameters] == ["la", "lb", "g1", "b1", "lc", "ld", "sleeve"]
    assert {p.tolerance.kind for p in problem.toleranced_parameters} == {
        "iso286", "iso492", "continuous", "processes", "options", "fixed"}
    assert [o.name for o in problem.outputs] == ["twist_E", "entry", "axis", "gap"]


def test_base_problem_checks_through_the_cli(tmp_path: Path) -> None:
    """`tolalloc check` accepts the base text with exit code 0."""
    path = tmp_path / "base.toml"
    path.write_text(BASE, encoding="utf-8")
    result = CliRunner().invoke(app, ["check", str(path)])
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize("mistake", MISTAKES, ids=lambda m: m.id)
def test_mistake_raises_problem_error(mistake: Mistake) -> None:
    """The message names the key path and, for a misspelling, the nearest name."""
    with pytest.raises(ProblemError) as caught:
        loads_problem(mistake.text)
    message = str(caught.value)
    assert mistake.key in message
    if mistake.suggestion is not None:
        assert caught.value.suggestion == mistake.suggestion
        assert repr(mistake.suggestion) in message


@pytest.mark.parametrize("mistake", MISTAKES, ids=lambda m: m.id)
def test_mistake_through_cli_check(mistake: Mistake, tmp_path: Path) -> None:
    """`tolalloc check FILE` exits 2, names the file and key path, no traceback."""
    path = tmp_path / "problem.toml"
    path.write_text(mistake.text, encoding="utf-8")
    result = CliRunner().invoke(app, ["check", str(path)])
    output = result.output
    assert result.exit_code == 2, output
    assert "Traceback" not in output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    joined = output.replace("\n", "")  # the console may wrap long messages
    assert mistake.key in joined, output
    assert "problem.toml" in joined, output
    if mistake.suggestion is not None:
        assert mistake.suggestion in joined, output
