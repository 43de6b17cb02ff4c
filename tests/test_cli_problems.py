"""Every problem file of problems/ through the command line, and the keys of the commands' JSON.

Independent references: docs/reference.md, "Commands" (FILE optional = the built-in
femoral-neck problem; exit codes) and "JSON output" (the keys that scripts rely on); the
paper's closed form eq. 13 (Huang, Hu, Liu, Xu; docs/reference.md, "The paper") for the
sensitivity at a pose given with --at; ISO 286-1 Table 1 and ISO 492 (NSK CAT.No.E1102e
Table 8.2.1) for the catalogue values at 200 mm and a 15 mm bore.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tolalloc.cli import app

REPO = Path(__file__).resolve().parents[1]


def is_study(path: Path) -> bool:
    """A study file names its problem file (`problem = "FILE"`) and has [[sweep]]."""
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    return isinstance(data.get("problem"), str) or "sweep" in data


ALL_FILES = sorted((REPO / "problems").glob("*.toml"))
PROBLEM_FILES = [path for path in ALL_FILES if not is_study(path)]
STUDY_FILES = [path for path in ALL_FILES if is_study(path)]
IDS = [path.name for path in PROBLEM_FILES]
DEG = math.pi / 180.0
#: Whose proof takes a minute (a seven-axis arm's tool point, 60 000 boxes): analysed here
#: without it; their proofs are tested in test_arm_proofs and timed by the benchmarks.
SEARCHED_ONLY = {"panda_arm.toml", "panda_arm_full.toml"}
RESULT_KEYS = {"output", "component", "method", "worst_case", "at", "bound", "limit", "ok",
               "certified", "contributions"}


def invoke(*arguments: str):
    return CliRunner().invoke(app, [str(a) for a in arguments])


def assert_clean(result, code: int = 0) -> None:
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception


def json_of(result) -> dict:
    """The single JSON document on stdout (--json prints one document on stdout)."""
    document = json.loads(result.stdout)
    assert isinstance(document, dict)
    return document


def test_problem_files_exist() -> None:
    """problems/ holds at least the femoral-neck problem (the glob is not empty)."""
    assert "femoral_neck.toml" in IDS


@pytest.mark.parametrize("path", STUDY_FILES, ids=[p.name for p in STUDY_FILES])
def test_study_files_name_a_valid_problem(path: Path) -> None:
    """A study's `problem` is relative to the study file; that problem checks (exit 0)
    and every sweep has a key and values."""
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    problem = path.parent / data["problem"]
    assert problem.is_file()
    assert_clean(invoke("check", problem))
    assert data["sweep"]
    for sweep in data["sweep"]:
        assert isinstance(sweep["key"], str) and sweep["values"]


@pytest.mark.parametrize("path", PROBLEM_FILES, ids=IDS)
def test_check(path: Path) -> None:
    """`check FILE` validates and summarises (exit 0, text and --json); the document says what
    the file says, read here independently with tomllib: the parameters in file order, the
    motion variables (those with a range), the chains, the outputs with their kinds and
    chains, one requirement line per limited component, the units."""
    assert_clean(invoke("check", path))
    document = json_of(invoke("check", path, "--json"))
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    assert document["valid"] is True and document["file"] == str(path)
    assert document["units"] == {"length": data.get("units", {}).get("length", "mm"),
                                 "angle": data.get("units", {}).get("angle", "deg")}
    raw = data["parameters"]
    assert [p["name"] for p in document["parameters"]] == list(raw)
    assert document["motion_variables"] == [n for n, v in raw.items()
                                            if isinstance(v, dict) and "range" in v]
    for entry in document["parameters"]:
        given = raw[entry["name"]]
        toleranced = isinstance(given, dict) and "tolerance" in given
        assert (entry["tolerance"] is not None) == toleranced
        assert (entry["range"] is not None) == (isinstance(given, dict) and "range" in given)
    assert set(document["chains"]) == set(data["chains"])
    assert list(document["outputs"]) == list(data["outputs"])
    for name, output in document["outputs"].items():
        (kind, chains), = data["outputs"][name].items()
        assert output["kind"] == kind
        assert output["chains"] == ([chains] if isinstance(chains, str) else chains)
    for requirement in data.get("requirements", []):
        lines = [r for r in document["requirements"] if r["output"] == requirement["output"]]
        expected = ([requirement["component"]] if "component" in requirement
                    else document["outputs"][requirement["output"]]["components"])
        assert {r["component"] for r in lines} >= set(expected)


@pytest.mark.parametrize("path", PROBLEM_FILES, ids=IDS)
def test_sensitivity(path: Path) -> None:
    """`sensitivity FILE --json` = {"at": {PARAM: value}, "sensitivities":
    {"OUTPUT.COMPONENT": {PARAM: d/dparam}}} with every parameter in "at"."""
    assert_clean(invoke("sensitivity", path))
    result = invoke("sensitivity", path, "--json")
    assert_clean(result)
    document = json_of(result)
    assert {"at", "sensitivities"} <= set(document)
    from tolalloc.problem import load_problem

    problem = load_problem(path)
    assert set(document["at"]) == set(problem.parameter_names)
    outputs = {o.name for o in problem.outputs}
    toleranced = {p.name for p in problem.toleranced_parameters}
    assert document["sensitivities"]
    for label, values in document["sensitivities"].items():
        output, _, component = label.rpartition(".")
        assert output in outputs and component
        assert set(values) == toleranced
        assert all(isinstance(v, float) and math.isfinite(v) for v in values.values())
    for o in problem.outputs:
        assert any(label.startswith(o.name + ".") for label in document["sensitivities"])


@pytest.mark.parametrize("path", PROBLEM_FILES, ids=IDS)
def test_analyze(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`analyze FILE --json` has "tolerances" and "results" with the documented keys,
    contributions summing to 1, the limit of each requirement; `analyze FILE` prints the table
    (exit 0). The table run reuses the JSON run's computation (the analysis is the slow part)."""
    import tolalloc.analysis

    computed = []
    original = tolalloc.analysis.analyze

    def recording(*args, **kwargs):
        computed.append(original(*args, **kwargs))
        return computed[-1]

    monkeypatch.setattr(tolalloc.analysis, "analyze", recording)
    searched_only = path.name in SEARCHED_ONLY
    result = invoke("analyze", path, "--json", *(["--no-certify"] if searched_only else []))
    assert_clean(result)
    assert len(computed) == 1
    document = json_of(result)
    monkeypatch.setattr(tolalloc.analysis, "analyze", lambda *args, **kwargs: computed[0])
    table = invoke("analyze", path)
    assert_clean(table)
    assert "Errors over the workspace" in table.output
    assert {"tolerances", "results"} <= set(document)
    from tolalloc.problem import load_problem

    problem = load_problem(path)
    assert list(document["tolerances"]) == [p.name for p in problem.toleranced_parameters]
    motion = {p.name for p in problem.motion_parameters}
    assert document["results"]
    for line in document["results"]:
        assert RESULT_KEYS <= set(line), set(line)
        assert line["method"] in ("worst-case", "rss")
        assert set(line["at"]) == motion
        assert line["worst_case"] >= 0
        if searched_only:
            assert line["bound"] is None
        elif line["bound"] is not None:
            assert line["bound"] >= line["worst_case"] * (1 - 1e-9)
        assert (line["limit"] is None) == (line["ok"] is None) == (line["certified"] is None)
        if line["limit"] is not None:  # certified: the bound, not the search, meets the limit
            assert line["certified"] == (line["bound"] is not None and line["ok"])
        shares = line["contributions"]
        assert set(shares) == set(document["tolerances"])
        if line["worst_case"] > 0:
            assert sum(shares.values()) == pytest.approx(1.0, abs=1e-9)
    limited = {(r.output, r.component, r.method) for r in problem.requirements}
    reported = {(line["output"], line["component"], line["method"])
                for line in document["results"] if line["limit"] is not None}
    assert reported == limited


def test_check_without_file_uses_the_builtin_problem() -> None:
    """FILE may be left out; the built-in femoral-neck problem is used."""
    result = invoke("check")
    assert_clean(result)
    assert "Femoral-neck navigation robot" in result.output
    builtin = json_of(invoke("check", "--json"))
    copy = json_of(invoke("check", REPO / "problems" / "femoral_neck.toml", "--json"))
    builtin.pop("file", None)
    copy.pop("file", None)
    assert builtin == copy


def test_sensitivity_at_changes_the_pose() -> None:
    """`--at g1=30 --at "b1=0.5 rad"`: "at" reports g1 = 30 deg and b1 = 0.5 rad = 28.6479 deg,
    and the sensitivities are the paper's eq. 13 at that pose (mm per deg)."""
    default = json_of(invoke("sensitivity", "--json"))
    result = invoke("sensitivity", "--at", "g1=30", "--at", "b1=0.5 rad", "--json")
    assert_clean(result)
    document = json_of(result)
    at = document["at"]
    assert at["g1"] == pytest.approx(30.0, abs=1e-12)
    assert at["b1"] == pytest.approx(28.6479, abs=5e-5)
    assert at["b1"] == pytest.approx(0.5 / DEG, rel=1e-12)
    assert default["at"]["g1"] == pytest.approx(5.0) and default["at"]["b1"] == pytest.approx(33)
    for name in ("la", "lb", "lc", "lz2", "ly2", "g2", "b2", "sleeve"):
        assert at[name] == default["at"][name]
    # Paper eq. 13, chain E: dx = lb*Dg1 - la*cos(g1)*Db1, dz = Dla + lb*sin(g1)*Db1.
    la, lb, g1 = at["la"], at["lb"], 30 * DEG
    dx, dz = document["sensitivities"]["twist_E.dx"], document["sensitivities"]["twist_E.dz"]
    assert dx["b1"] == pytest.approx(-la * math.cos(g1) * DEG, rel=1e-9)
    assert dx["g1"] == pytest.approx(lb * DEG, rel=1e-9)
    assert dz["b1"] == pytest.approx(lb * math.sin(g1) * DEG, rel=1e-9)
    assert dz["la"] == pytest.approx(1.0, rel=1e-12)
    assert default["sensitivities"]["twist_E.dx"]["b1"] != pytest.approx(dx["b1"])


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("g11=30", "did you mean 'g1'"),
        ("g1", "--at"),
        ("=30", "--at"),
        ("g1=", "--at"),
        ("g1=thirty", "--at g1"),
        ("la=3 deg", "--at la"),
    ],
    ids=["unknown-parameter", "no-equals", "no-name", "no-value", "not-a-value", "wrong-kind"],
)
def test_sensitivity_bad_at_exits_2(value: str, expected: str) -> None:
    """Invalid usage exits 2 with a message naming what is wrong, no traceback."""
    result = invoke("sensitivity", "--at", value)
    assert_clean(result, 2)
    assert expected in result.output.replace("\n", ""), result.output


def test_catalogue_iso286_json() -> None:
    """The documented keys; ISO 286-1 Table 1 at 200 mm (over 180 up to 250): IT6 = 29, IT01 = 2."""
    result = invoke("catalogue", "iso286", "--size", "200", "--json")
    assert_clean(result)
    document = json_of(result)
    assert document["catalogue"] == "iso286"
    assert document["size"] == 200
    assert document["range"] == [180, 250]
    assert document["unit"] == "um"
    grades = ["IT01", "IT0", *(f"IT{i}" for i in range(1, 19))]
    assert list(document["grades"]) == grades
    assert document["grades"]["IT6"] == 29
    assert document["grades"]["IT01"] == 2
    assert document["grades"]["IT18"] == 7200
    assert_clean(invoke("catalogue", "iso286", "--size", "200"))


def test_catalogue_iso492_json() -> None:
    """The documented keys; ISO 492 inner ring, bore over 10 up to 18 mm: Kia normal 10, class 6 7,
    class 5 4, class 4 2.5, class 2 1.5 um (NSK CAT.No.E1102e Table 8.2.1)."""
    result = invoke("catalogue", "iso492", "--bore", "15", "--json")
    assert_clean(result)
    document = json_of(result)
    assert document["catalogue"] == "iso492"
    assert document["bore"] == 15
    assert document["range"] == [10, 18]
    assert document["unit"] == "um"
    assert list(document["classes"]) == ["normal", "6", "5", "4", "2"]
    kia = {name: values["kia"] for name, values in document["classes"].items()}
    assert kia == {"normal": 10, "6": 7, "5": 4, "4": 2.5, "2": 1.5}
    assert_clean(invoke("catalogue", "iso492", "--bore", "15"))


@pytest.mark.parametrize(
    "arguments",
    [("catalogue", "iso286", "--size", "4000"), ("catalogue", "iso492", "--bore", "0.1"),
     ("check", "no-such-file.toml")],
    ids=["iso286-size-outside", "iso492-bore-outside", "missing-file"],
)
def test_invalid_input_exits_2(arguments: tuple[str, ...]) -> None:
    """Invalid input exits 2 with a message and no traceback."""
    result = invoke(*arguments)
    assert_clean(result, 2)
    assert "error" in result.output


def test_analyze_without_the_proof_reports_no_bound() -> None:
    """`analyze --no-certify`: the same worst cases as with the proof (the search is the same),
    every bound null, not certified, and no limit shown as proven (`unproven` or `NO`)."""
    searched = json_of(invoke("analyze", "--json", "--no-certify"))
    proven = json_of(invoke("analyze", "--json"))
    assert searched["certified"] is False and proven["certified"] is False  # exit.norm fails
    assert all(line["bound"] is None for line in searched["results"])
    assert [line["worst_case"] for line in searched["results"]] == pytest.approx(
        [line["worst_case"] for line in proven["results"]], rel=1e-12)
    table = invoke("analyze", "--no-certify")
    assert_clean(table)
    assert "yes" not in table.output
    assert "unproven" in table.output
