"""Error maps (tolalloc.maps), their figures and the report (tolalloc.report), and the CLI.

Independent references:

- the paper's closed form of chain F's differential transform, eq. 14 of Huang, Hu, Liu, Xu
  (docs/reference.md, "The paper"), times the baseline tolerances read from the problem file
  (IT6 at the parameters' sizes: 29, 29, 22, 19, 19 um; 0.005 deg for every joint), for the
  signed map of Fig. 4;
- analyze's workspace worst case of a problem variant whose only motion variables are the two
  mapped ones (position errors are convex in (la, lb), so the grid's corners attain it);
- the JSON documents written beside the report, for the numbers in its tables.
"""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tolalloc.analysis import analyze, baseline_tolerances
from tolalloc.cli import app
from tolalloc.errormodel import ErrorModel
from tolalloc.errors import ProblemError
from tolalloc.figures import DPI, PANEL_HEIGHT, PANEL_WIDTH, TITLE_HEIGHT, map_plot
from tolalloc.maps import error_map, resolve_tolerances
from tolalloc.problem import builtin_problem_path, load_problem, parse_problem, read_toml

DEG = math.pi / 180.0
runner = CliRunner()


@pytest.fixture(scope="module")
def femoral():
    return load_problem()


# ---------------------------------------------------------------------------- eq. 14


def eq14_twist_F(la: float, lb: float, q: dict[str, float], d: dict[str, float]) -> np.ndarray:
    """Paper eq. 14: (dx, dy, dz, rx, ry, rz) of chain F; angles in rad, lengths in mm."""
    g2 = q["g2"]
    lc, lz2, ly2 = q["lc"], q["lz2"], q["ly2"]
    dx = d["lc"] + (lb + ly2) * d["g2"] - (la - lz2) * math.cos(g2) * d["b2"]
    dy = d["lb"] + d["ly2"] - lc * d["g2"] - (la - lz2) * math.sin(g2) * d["b2"]
    dz = d["la"] - d["lz2"] + (lc * math.cos(g2) + (lb + ly2) * math.sin(g2)) * d["b2"]
    rx = -math.sin(g2) * d["b2"]
    ry = math.cos(g2) * d["b2"]
    rz = d["g2"]
    return np.array([dx, dy, dz, rx, ry, rz])


def test_signed_map_of_twist_F_equals_eq14_at_the_corners(femoral):
    # The baseline of the file, in mm and rad: ISO 286 IT6 (band) at the sizes, 0.005 deg.
    deviation = {"la": 0.029, "lb": 0.029, "lc": 0.022, "lz2": 0.019, "ly2": 0.019,
                 "g1": 0.005 * DEG, "b1": 0.005 * DEG, "g2": 0.005 * DEG, "b2": 0.005 * DEG}
    names = [p.name for p in femoral.toleranced_parameters]
    np.testing.assert_allclose(baseline_tolerances(femoral), [deviation[n] for n in names],
                               rtol=1e-12)
    pose = {"g2": 10 * DEG, "b2": 35 * DEG, "lc": 100.0, "lz2": 60.0, "ly2": 60.0}
    result = error_map(femoral, "la", "lb", output="twist_F", signed=True, resolution=11)
    assert [c.component for c in result.components] == ["dx", "dy", "dz", "rx", "ry", "rz"]
    assert result.fixed == {"g1": 5.0, "b1": 33.0, "g2": 10.0, "b2": 35.0}
    to_file = np.array([1, 1, 1, 1 / DEG, 1 / DEG, 1 / DEG])  # mm stays mm; rad -> deg
    for i, k in [(0, 0), (0, -1), (-1, 0), (-1, -1)]:
        la, lb = float(result.x_values[k]), float(result.y_values[i])
        assert la in (50.0, 150.0) and lb in (50.0, 150.0)
        expected = eq14_twist_F(la, lb, pose, deviation) * to_file
        got = np.array([c.values[i, k] for c in result.components])
        np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-15)
    # Position errors are planes over (la, lb): the centre is the mean of the corners.
    for c in result.components:
        corners = c.values[[0, 0, -1, -1], [0, -1, 0, -1]]
        assert c.values[5, 5] == pytest.approx(corners.mean(), rel=1e-10, abs=1e-15)
    # Orientation errors do not depend on la, lb.
    for c in result.components[3:]:
        assert np.ptp(c.values) <= 1e-12 * abs(c.values).max()
    document = result.to_dict()
    assert set(document) >= {"x", "y", "signed", "png", "components"}
    dx = document["components"]["twist_F.dx"]
    assert dx["at_max"] == {"la": 50.0, "lb": 150.0} and dx["at_min"] == {"la": 150.0, "lb": 50.0}
    assert dx["max"] == pytest.approx(float(eq14_twist_F(50, 150, pose, deviation)[0]), rel=1e-10)


# ---------------------------------------------------------------------------- worst case


def test_worst_case_map_maximum_equals_analyze_over_the_two_variable_box(femoral):
    data = copy.deepcopy(read_toml(builtin_problem_path()))
    for name in ("g1", "b1", "g2", "b2"):
        del data["parameters"][name]["range"]
    variant = parse_problem(data, source="variant")
    assert [p.name for p in variant.motion_parameters] == ["la", "lb"]
    outputs = [o.name for o in variant.outputs]
    result = error_map(variant, "la", "lb", output=outputs, resolution=21)
    # A model of its own: the shared model cache is keyed without the motion variables.
    analysis = analyze(variant, model=ErrorModel(variant), certify=False)
    worst = {r.component.label: variant.units.from_internal(r.worst_case, r.component.quantity)
             for r in analysis.results if r.method == "worst-case"}
    assert {c.label for c in result.components} == set(worst)
    for c in result.components:
        assert c.max == pytest.approx(worst[c.label], rel=1e-6), c.label
    # The same map on the full problem (the other motion variables at their values).
    full = error_map(femoral, "la", "lb", output=outputs, resolution=21)
    for a, b in zip(full.components, result.components, strict=True):
        np.testing.assert_allclose(a.values, b.values, rtol=1e-12)


def test_worst_case_map_of_vectors_is_the_exact_length_and_bounds_the_signed_one(femoral):
    worst = error_map(femoral, "g2", "b2", output="exit", resolution=9)
    signed = error_map(femoral, "g2", "b2", output="exit", signed=True, resolution=9)
    for w, s in zip(worst.components, signed.components, strict=True):
        assert np.all(np.abs(s.values) <= w.values * (1 + 1e-12))
    norm = worst.component("exit.norm")
    assert norm.vector and norm.limit == pytest.approx(0.06)
    # The exact length is below the column-length sum and above each axis' worst case.
    for axis in ("x", "y", "z"):
        assert np.all(norm.values >= worst.component(f"exit.{axis}").values * (1 - 1e-12))


def test_map_validates_names(femoral):
    with pytest.raises(ProblemError, match=r"unknown variable 'laa'.*did you mean 'la'"):
        error_map(femoral, "laa", "lb")
    with pytest.raises(ProblemError, match="'lc' is not a motion variable"):
        error_map(femoral, "la", "lc")
    with pytest.raises(ProblemError, match=r"same variable.*did you mean 'lb'"):
        error_map(femoral, "la", "la")
    with pytest.raises(ProblemError, match=r"unknown output 'twistF'.*did you mean 'twist_F'"):
        error_map(femoral, "la", "lb", output="twistF")
    with pytest.raises(ProblemError, match="from 2 to 1001 grid points"):
        error_map(femoral, "la", "lb", resolution=1)
    with pytest.raises(ProblemError, match="tolerance vector"):
        resolve_tolerances(femoral, [1.0, 2.0])


def test_map_tolerances_from_documents(femoral, tmp_path):
    baseline = baseline_tolerances(femoral)
    halved = baseline / 2
    document = {"status": "optimal", "parameters": {
        p.name: {"choice": None, "cost": 0.0,
                 "tolerance": femoral.units.from_internal(t, p.quantity)}
        for p, t in zip(femoral.toleranced_parameters, halved, strict=True)}}
    path = tmp_path / "allocation.json"
    path.write_text(json.dumps(document))
    full = error_map(femoral, "g1", "b1", resolution=5)
    half = error_map(femoral, "g1", "b1", resolution=5, tolerances=str(path))
    assert half.tolerance_source == "allocation.json"
    for a, b in zip(full.components, half.components, strict=True):
        np.testing.assert_allclose(b.values, a.values / 2, rtol=1e-9)
    np.testing.assert_allclose(resolve_tolerances(femoral, document)[0], halved, rtol=1e-12)
    with pytest.raises(ProblemError, match="no such file"):
        error_map(femoral, "g1", "b1", tolerances=str(tmp_path / "missing.json"))


# ---------------------------------------------------------------------------- figures


def assert_png(path: Path, rows: int, columns: int, width: float, height: float,
               top: float = 0.0, panels: int | None = None) -> None:
    """A valid PNG of the expected size whose every panel region is not uniform."""
    from matplotlib.image import imread

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = imread(str(path))
    assert image.shape[0] == pytest.approx(height * DPI, abs=1)
    assert image.shape[1] == pytest.approx(width * DPI, abs=1)
    gray = image[..., :3].mean(axis=2)
    assert gray.std() > 0.05
    body = gray[int(top * DPI):]
    cell_h, cell_w = body.shape[0] // rows, body.shape[1] // columns
    for r in range(rows):
        for c in range(columns):
            if panels is not None and r * columns + c >= panels:
                continue
            cell = body[r * cell_h:(r + 1) * cell_h, c * cell_w:(c + 1) * cell_w]
            assert cell.std() > 0.05, (path.name, r, c)


def test_map_figures_are_valid_pngs(femoral, tmp_path):
    fig4 = error_map(femoral, "la", "lb", output="twist_F", signed=True, resolution=41)
    path = map_plot(fig4, tmp_path / "fig4.png")
    assert fig4.png == str(path) and fig4.to_dict()["png"] == str(path)
    assert_png(path, 2, 3, 3 * PANEL_WIDTH, 2 * PANEL_HEIGHT + TITLE_HEIGHT, TITLE_HEIGHT)
    worst = error_map(femoral, "g2", "b2", output=["exit", "axis"], resolution=21)
    path = map_plot(worst, tmp_path / "surface.png", surface=True)
    assert_png(path, 2, 3, 3 * PANEL_WIDTH, 2 * PANEL_HEIGHT + TITLE_HEIGHT, TITLE_HEIGHT,
               panels=5)


# ---------------------------------------------------------------------------- report


@pytest.fixture(scope="module")
def report_run(tmp_path_factory):
    """``tolalloc report --json`` from scratch in a temporary directory (few samples).

    The ReportResult is kept (by wrapping write_report) for the HTML test to reuse its
    analysis, allocation and verification.
    """
    import tolalloc.report

    out = tmp_path_factory.mktemp("report") / "femoral_neck"
    kept = []
    real = tolalloc.report.write_report

    def keep(*args, **kwargs):
        kept.append(real(*args, **kwargs))
        return kept[-1]

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(tolalloc.report, "write_report", keep)
        result = runner.invoke(app, ["report", "--out", str(out), "--samples", "2000",
                                     "--resolution", "31", "--json"])
    assert result.exit_code == 0, result.output
    return out, json.loads(result.stdout), builtin_problem_path(), kept[0]


def table_rows(markdown: str, *headers: str) -> list[dict[str, str]]:
    """The rows of the first Markdown table whose header starts with ``headers``."""
    lines = markdown.splitlines()
    for index, line in enumerate(lines):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and tuple(cells[:len(headers)]) == headers:
            header = cells
            rows = []
            for row in lines[index + 2:]:
                if not row.startswith("|"):
                    break
                rows.append(dict(zip(header, [c.strip() for c in row.strip().strip("|")
                                              .split("|")], strict=True)))
            return rows
    raise AssertionError(f"no table starting with {headers!r}")


def test_report_files_and_figures(report_run):
    out, document, problem_file, _ = report_run
    assert set(document) == {"out", "report", "files"}
    report = Path(document["report"])
    assert report == out / "report.md" and report.is_file()
    files = {Path(f).name for f in document["files"]}
    assert {"report.md", "analyze.json", "allocate.json", "verify.json", "maps.json",
            "contributions.png"} <= files
    for f in document["files"]:
        assert Path(f).is_file()
    text = report.read_text()
    linked = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert "contributions.png" in linked and "map_signed_twist_F_la_lb.png" in linked
    assert len(linked) >= 4
    for name in linked:
        assert_png(out / name, 1, 1, *_png_inches(out / name))
    assert not list(out.glob(".*.tmp"))  # atomic writes leave no temporaries
    for section in ("The problem", "Baseline analysis", "Allocation", "Error maps",
                    "Verification", "Reproducibility"):
        assert section in text
    for library in ("tolalloc", "CasADi", "cvxpy", "Clarabel", "HiGHS", "SHA-256", "seed"):
        assert library in text
    import hashlib

    assert hashlib.sha256(problem_file.read_bytes()).hexdigest() in text


def _png_inches(path: Path) -> tuple[float, float]:
    from matplotlib.image import imread

    shape = imread(str(path)).shape
    return shape[1] / DPI, shape[0] / DPI


def test_report_numbers_equal_the_json_it_used(report_run):
    out, _, problem_file, _ = report_run
    problem = load_problem(problem_file)
    text = (out / "report.md").read_text()
    analysis = json.loads((out / "analyze.json").read_text())
    allocation = json.loads((out / "allocate.json").read_text())
    verification = json.loads((out / "verify.json").read_text())
    rows = table_rows(text, "output.component")
    assert len(rows) == len(analysis["results"])
    for row, line in zip(rows, analysis["results"], strict=True):
        assert row["output.component"] == f"{line['output']}.{line['component']}"
        assert float(row["worst case"]) == pytest.approx(line["worst_case"], rel=1e-5)
    # analyze.json is what analyze computes (the command's JSON).
    fresh = analyze(problem, certify=False).to_dict()
    for a, b in zip(analysis["results"], fresh["results"], strict=True):
        assert a["worst_case"] == pytest.approx(b["worst_case"], rel=1e-9)
    rows = table_rows(text, "parameter", "baseline choice")
    allocated = {r["parameter"]: r for r in rows if "choice" in r}
    assert set(allocated) == set(allocation["parameters"])
    for name, entry in allocation["parameters"].items():
        assert float(allocated[name]["tolerance"]) == pytest.approx(entry["tolerance"], rel=1e-5)
        assert float(allocated[name]["cost"]) == pytest.approx(entry["cost"], rel=1e-5)
        assert allocated[name]["choice"] == (entry["choice"] or "-")
    assert f"**{allocation['total_cost']:.6g}**" in text
    rows = table_rows(text, "requirement", "method", "limit", "worst case")
    assert len(rows) == len(allocation["requirements"])
    for row, line in zip(rows, allocation["requirements"], strict=True):
        assert row["requirement"] == f"{line['output']}.{line['component']}"
        assert float(row["worst case"]) == pytest.approx(line["worst_case"], rel=1e-5)
        assert float(row["limit"]) == pytest.approx(line["limit"], rel=1e-5)
    verify_rows = table_rows(text, "requirement", "limit", "max nonlinear")
    for row, line in zip(verify_rows, verification["requirements"], strict=True):
        assert float(row["max nonlinear"]) == pytest.approx(line["max_nonlinear"], rel=1e-5)
    assert verification["samples"] == 2000


def test_report_html_is_self_contained(report_run, tmp_path):
    from tolalloc.report import write_report

    _, _, problem_file, kept = report_run
    result = write_report(load_problem(problem_file), tmp_path / "html", format="html",
                          resolution=11, analysis=kept.analysis, allocation=kept.allocation,
                          verification=kept.verification)
    html = result.report.read_text()
    assert result.report.name == "report.html" and html.startswith("<!DOCTYPE html>")
    assert html.count('src="data:image/png;base64,') == len(kept.maps) + 1
    assert "<table>" in html and "Reproducibility" in html
    assert not list((tmp_path / "html").glob("*.png"))
    assert {p.name for p in result.files} == {"report.html", "analyze.json", "allocate.json",
                                              "verify.json", "maps.json", "report.xlsx"}
    assert json.loads((tmp_path / "html" / "allocate.json").read_text()) == \
        kept.documents["allocate"]


# ---------------------------------------------------------------------------- CLI


def test_cli_map(tmp_path):
    png = tmp_path / "fig4_twist_F.png"
    result = runner.invoke(app, ["map", "--x", "la", "--y", "lb", "--output", "twist_F",
                                 "--signed", "--png", str(png), "--resolution", "21",
                                 "--json"])
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    assert set(document) >= {"x", "y", "signed", "png", "components"}
    assert document["x"] == "la" and document["y"] == "lb" and document["signed"] is True
    assert document["png"] == str(png) and png.is_file()
    assert list(document["components"]) == [f"twist_F.{c}" for c in
                                            ("dx", "dy", "dz", "rx", "ry", "rz")]
    for entry in document["components"].values():
        assert set(entry) >= {"min", "max", "at_min", "at_max"}
        assert set(entry["at_max"]) == {"la", "lb"}
    result = runner.invoke(app, ["map", "--x", "g1", "--y", "b1", "--resolution", "5"])
    assert result.exit_code == 0, result.output
    assert "entry.norm" in result.output and "axis.angle" in result.output


def test_cli_map_errors():
    result = runner.invoke(app, ["map", "--x", "laa", "--y", "lb"])
    assert result.exit_code == 2
    assert "unknown variable 'laa'" in result.output and "did you mean 'la'" in result.output
    assert "Traceback" not in result.output
    result = runner.invoke(app, ["map", "--x", "la", "--y", "lb", "--output", "exitt"])
    assert result.exit_code == 2 and "did you mean 'exit'" in result.output
    result = runner.invoke(app, ["map", "--y", "lb"])
    assert result.exit_code == 2
    result = runner.invoke(app, ["map", "--x", "la", "--y", "lb", "--surface"])
    assert result.exit_code == 2 and "--png" in result.output
    result = runner.invoke(app, ["report", "--format", "pdf", "--out", "/nonexistent/x"])
    assert result.exit_code == 2 and "md" in result.output


def test_report_names_the_built_in_problem_outside_the_code_span(tmp_path):
    """The report's "Problem file" line: the file name in a code span, the note that it is
    built into tolalloc outside it (a reader copies the span); a file given by path is
    shown as given, relative to the working directory."""
    from tolalloc.report import _source_span

    assert _source_span(load_problem()) == "`femoral_neck.toml` (built into tolalloc)"
    path = tmp_path / "arm.toml"
    path.write_text(builtin_problem_path().read_text(encoding="utf-8"), encoding="utf-8")
    assert _source_span(load_problem(path)) == f"`{path}`"
