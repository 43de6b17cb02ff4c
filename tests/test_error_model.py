"""The exact first-order error model (tolalloc.errormodel) and the analysis built on it.

Independent references, one per test group (each test's docstring names its own):

- the paper's closed forms, eq. 13-14 of Huang, Hu, Liu, Xu (docs/reference.md, "The paper"):
  the differential transforms of chains E and F of the femoral-neck robot;
- a nonlinear forward kinematics written here with numpy 4x4 matrices, differentiated by central
  finite differences, for every output kind (docs/reference.md, "Outputs");
- the paper's tolerance vector DeltaA (the paper's section 4), read in mm and deg;
- brute force over the 2^n vertices of the deviation box for the exact vector worst case
  (docs/reference.md, "The error model");
- dense sampling and a closed form for the workspace maximum of a planar 2R arm.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from tolalloc.analysis import analyze, baseline_tolerances, sensitivity
from tolalloc.errormodel import ErrorModel, WorkspaceBox, error_model
from tolalloc.measures import component_values
from tolalloc.problem import builtin_problem_path, load_problem, loads_problem

REPO = Path(__file__).resolve().parents[1]
DEG = math.pi / 180.0
TOLERANCED = ("la", "lb", "g1", "b1", "lc", "lz2", "ly2", "g2", "b2")
TWIST_ROWS = ("dx", "dy", "dz", "rx", "ry", "rz")

# Unit factors from their definitions (not from tolalloc.units): internal unit per file unit.
LENGTH_FACTOR = {"mm": 1.0, "um": 1e-3, "m": 1000.0, "in": 25.4}
ANGLE_FACTOR = {"deg": math.pi / 180.0, "rad": 1.0, "mrad": 1e-3, "arcmin": math.pi / 10800.0}


@pytest.fixture(scope="module")
def femoral(flagship, flagship_model):
    return flagship, flagship_model


def rows_of(model: ErrorModel, output: str) -> list[int]:
    return [i for i, row in enumerate(model.rows) if row.output == output]


def component(model: ErrorModel, label: str):
    return next(c for c in model.components if c.label == label)


# ---------------------------------------------------------------------------- closed forms


def closed_form_twists(q: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 13 (chain E) and eq. 14 (chain F) of the paper as 6 x 9 matrices.

    Rows dx dy dz rx ry rz, columns la lb g1 b1 lc lz2 ly2 g2 b2; angles in rad, lengths mm.
    """
    col = {name: j for j, name in enumerate(TOLERANCED)}
    la, lb, lc, lz2, ly2 = q["la"], q["lb"], q["lc"], q["lz2"], q["ly2"]
    c1, s1, c2, s2 = math.cos(q["g1"]), math.sin(q["g1"]), math.cos(q["g2"]), math.sin(q["g2"])
    e = np.zeros((6, 9))
    e[0, col["g1"]], e[0, col["b1"]] = lb, -la * c1
    e[1, col["lb"]], e[1, col["b1"]] = 1.0, -la * s1
    e[2, col["la"]], e[2, col["b1"]] = 1.0, lb * s1
    e[3, col["b1"]], e[4, col["b1"]], e[5, col["g1"]] = -s1, c1, 1.0
    f = np.zeros((6, 9))
    f[0, col["lc"]], f[0, col["g2"]], f[0, col["b2"]] = 1.0, lb + ly2, -(la - lz2) * c2
    f[1, col["lb"]], f[1, col["ly2"]] = 1.0, 1.0
    f[1, col["g2"]], f[1, col["b2"]] = -lc, -(la - lz2) * s2
    f[2, col["la"]], f[2, col["lz2"]] = 1.0, -1.0
    f[2, col["b2"]] = lc * c2 + (lb + ly2) * s2
    f[3, col["b2"]], f[4, col["b2"]], f[5, col["g2"]] = -s2, c2, 1.0
    return e, f


def random_femoral_points(problem, count: int, seed: int) -> np.ndarray:
    """Full parameter vectors: motion variables uniform over their ranges, lc, lz2, ly2 random."""
    rng = np.random.default_rng(seed)
    points = np.repeat(WorkspaceBox.of(problem).nominal[None, :], count, axis=0)
    names = problem.parameter_names
    for i, p in enumerate(problem.parameters):
        if p.range is not None:
            points[:, i] = rng.uniform(p.range[0], p.range[1], count)
    for name in ("lc", "lz2", "ly2"):
        points[:, names.index(name)] = rng.uniform(20.0, 200.0, count)
    return points


def test_builtin_toleranced_parameters_are_the_papers_vector(femoral) -> None:
    """Paper eq. 6: A = [la, lb, g1, b1, lc, lz2, ly2, g2, b2]; the sleeve is exact."""
    problem, model = femoral
    assert problem.parameter("sleeve").tolerance is None
    assert model.toleranced_names == TOLERANCED
    assert [model.rows[i].name for i in rows_of(model, "twist_E")] == list(TWIST_ROWS)
    assert [model.rows[i].name for i in rows_of(model, "twist_F")] == list(TWIST_ROWS)


def test_twist_jacobian_equals_paper_closed_forms(femoral) -> None:
    """Paper eq. 13-14 at 150 random poses (seeded), internal units mm and rad, within 1e-9."""
    problem, model = femoral
    points = random_femoral_points(problem, 150, seed=20081013)
    jacobian = model.jacobian(points)
    assert jacobian.shape == (150, model.n_rows, 9)
    names = problem.parameter_names
    rows_e, rows_f = rows_of(model, "twist_E"), rows_of(model, "twist_F")
    for point, jac in zip(points, jacobian, strict=True):
        q = {name: float(point[names.index(name)]) for name in names}
        expected_e, expected_f = closed_form_twists(q)
        for actual, expected in ((jac[rows_e], expected_e), (jac[rows_f], expected_f)):
            scale = max(1.0, float(np.max(np.abs(expected))))
            np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize(
    "at",
    [
        {},
        {"la": 120, "lb": 70, "g1": 30, "b1": "0.5 rad", "g2": -20, "b2": 10},
        {"la": 50, "lb": 150, "g1": -90, "b1": 45, "g2": 90, "b2": "-0.7 rad", "lc": 80},
        {"g1": "1200 arcmin", "b1": -12.5, "lz2": "0.05 m"},
    ],
    ids=["nominal", "pose-1", "pose-2", "pose-3"],
)
def test_sensitivity_in_file_units_equals_closed_forms(femoral, at) -> None:
    """Paper eq. 13-14 converted to the file's units (output unit per parameter unit).

    Length rows per angle parameter are mm/deg = (mm/rad) * pi/180; angle rows are deg/deg (or
    deg/mm, zero here), so they equal the rad/rad closed form.
    """
    problem, _ = femoral
    result = sensitivity(problem, at)
    document = result.to_dict()
    # The pose, read independently: bare numbers in mm / deg, unit strings by their unit.
    q = {p.name: p.value for p in problem.parameters}
    for name, raw in at.items():
        if isinstance(raw, str):
            number, unit = raw.split()
            q[name] = float(number) * {**LENGTH_FACTOR, **ANGLE_FACTOR}[unit]
        else:
            quantity = problem.parameter(name).quantity
            q[name] = raw * (DEG if quantity == "angle" else 1.0)
    for name, value in q.items():
        quantity = problem.parameter(name).quantity
        expected_at = value / DEG if quantity == "angle" else value
        assert document["at"][name] == pytest.approx(expected_at, rel=1e-12, abs=1e-12)
    expected = dict(zip(("twist_E", "twist_F"), closed_form_twists(q), strict=True))
    column_factor = np.array([DEG if n in ("g1", "b1", "g2", "b2") else 1.0 for n in TOLERANCED])
    for output, matrix in expected.items():
        for r, row in enumerate(TWIST_ROWS):
            values = document["sensitivities"][f"{output}.{row}"]
            assert list(values) == list(TOLERANCED)
            row_factor = 1.0 if row.startswith("d") else DEG
            wanted = matrix[r] * column_factor / row_factor
            scale = max(1.0, float(np.max(np.abs(wanted))))
            np.testing.assert_allclose([values[n] for n in TOLERANCED], wanted, rtol=0,
                                       atol=1e-9 * scale)


# ---------------------------------------------------------------------------- independent FK


def elementary(kind: str, value: float) -> np.ndarray:
    """4x4 homogeneous matrix of tx ty tz (translation) or rx ry rz (rotation about the axis)."""
    m = np.eye(4)
    if kind[0] == "t":
        m["xyz".index(kind[1]), 3] = value
        return m
    c, s = math.cos(value), math.sin(value)
    i, j = {"rx": (1, 2), "ry": (2, 0), "rz": (0, 1)}[kind]
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


EXPANSION = {"dh": ("rz", "tz", "tx", "rx"), "mdh": ("rx", "tx", "rz", "tz")}
ARGUMENT_KINDS = {"dh": ("angle", "length", "length", "angle"),
                  "mdh": ("angle", "length", "angle", "length")}


@dataclass
class Expr:
    text: str
    coefficients: dict[str, float]
    constant: float  #: [mm or rad]

    def value(self, values: dict[str, float]) -> float:
        return self.constant + sum(c * values[n] for n, c in self.coefficients.items())


@dataclass
class RandomProblem:
    text: str
    names: list[str]  #: Every parameter, in file order.
    kinds: dict[str, str]
    values: dict[str, float]  #: Nominal values. [mm, rad]
    toleranced: list[str]
    chains: dict[str, list[tuple[str, list[Expr]] | str]]  #: Terms, or a chain name to insert.
    outputs: dict[str, tuple[str, tuple[str, ...]]]
    units: tuple[str, str]
    factors: dict[str, float] = field(default_factory=dict)

    def transform(self, chain: str, values: dict[str, float]) -> np.ndarray:
        m = np.eye(4)
        for term in self.chains[chain]:
            if isinstance(term, str):
                m = m @ self.transform(term, values)
                continue
            name, arguments = term
            kinds = EXPANSION.get(name, (name,))
            for kind, argument in zip(kinds, arguments, strict=True):
                m = m @ elementary(kind, argument.value(values))
        return m


def fmt(x: float) -> str:
    return repr(float(x))


def random_expression(rng: np.random.Generator, kind: str, names: list[str],
                      factor: float) -> Expr:
    """A random affine argument (a chain argument), with its meaning computed alongside."""
    p, q = (str(n) for n in rng.choice(names, size=2, replace=False))
    unit, amount = ("mm", 30.0) if kind == "length" else ("deg", 90.0)
    unit_value = amount * (1.0 if kind == "length" else DEG)
    c = float(np.round(rng.uniform(-20, 20), 3))
    form = int(rng.integers(0, 11))
    if form == 0:
        return Expr(p, {p: 1.0}, 0.0)
    if form == 1:
        return Expr(f"-{p}", {p: -1.0}, 0.0)
    if form == 2:
        return Expr(f"2*{p} + 3", {p: 2.0}, 3.0 * factor)
    if form == 3:
        return Expr(f"{p} - {q}", {p: 1.0, q: -1.0}, 0.0)
    if form == 4:
        return Expr(f"({p} + {q})/2 - 1.5", {p: 0.5, q: 0.5}, -1.5 * factor)
    if form == 5:
        return Expr(f"{p} + {amount:g} {unit}", {p: 1.0}, unit_value)
    if form == 6:
        return Expr(f"{amount:g} {unit}", {}, unit_value)
    if form == 7:
        return Expr(f"-0.5*{p} + {c!r}", {p: -0.5}, c * factor)
    if form == 8:
        return Expr(f"3*({p} - {amount:g}{unit})", {p: 3.0}, -3.0 * unit_value)
    if form == 9:
        return Expr(f"-({p} - {q})", {p: -1.0, q: 1.0}, 0.0)
    return Expr(f"{c!r}", {}, c * factor)


def random_terms(rng: np.random.Generator, count: int, lengths: list[str], angles: list[str],
                 factors: dict[str, float]) -> list[tuple[str, list[Expr]]]:
    kinds = ["tx", "ty", "tz", "rx", "ry", "rz", "dh", "mdh"]
    terms = []
    for _ in range(count):
        name = str(rng.choice(kinds, p=[0.13, 0.13, 0.13, 0.13, 0.13, 0.13, 0.11, 0.11]))
        argument_kinds = ARGUMENT_KINDS.get(name, ("length" if name[0] == "t" else "angle",))
        arguments = [
            random_expression(rng, k, lengths if k == "length" else angles, factors[k])
            for k in argument_kinds
        ]
        terms.append((name, arguments))
    return terms


def term_text(term: tuple[str, list[Expr]] | str) -> str:
    if isinstance(term, str):
        return term
    name, arguments = term
    return f"{name}({', '.join(a.text for a in arguments)})"


UNIT_CHOICES = [("mm", "deg"), ("m", "rad"), ("in", "arcmin"), ("um", "mrad")]


def random_problem(seed: int) -> RandomProblem:
    """A random valid problem: chains A, B (inserts A), C (inserts B), every output kind."""
    rng = np.random.default_rng(seed)
    length_unit, angle_unit = UNIT_CHOICES[seed % len(UNIT_CHOICES)]
    factors = {"length": LENGTH_FACTOR[length_unit], "angle": ANGLE_FACTOR[angle_unit]}
    lengths = [f"l{i}" for i in range(int(rng.integers(3, 5)))]
    angles = [f"q{i}" for i in range(int(rng.integers(3, 5)))]
    kinds = {**{n: "length" for n in lengths}, **{n: "angle" for n in angles}}
    values = {n: float(rng.uniform(-80, 120)) for n in lengths}
    values.update({n: float(rng.uniform(-math.pi, math.pi)) for n in angles})
    names = lengths + angles
    toleranced = [n for n in names if rng.random() < 0.75] or [names[0]]

    chains: dict[str, list] = {
        "A": random_terms(rng, int(rng.integers(3, 6)), lengths, angles, factors),
    }
    before = random_terms(rng, int(rng.integers(0, 2)), lengths, angles, factors)
    after = random_terms(rng, int(rng.integers(1, 4)), lengths, angles, factors)
    chains["B"] = [*before, "A", *after, ("tx", [Expr("20 mm", {}, 20.0)])]
    chains["C"] = ["B", *random_terms(rng, int(rng.integers(1, 4)), lengths, angles, factors),
                   ("ty", [Expr("-25 mm", {}, -25.0)])]
    used = {n for terms in chains.values() for t in terms if not isinstance(t, str)
            for a in t[1] for n in a.coefficients}
    for n in names:  # every parameter must be used
        if n not in used:
            chains["C"].append((("tz" if kinds[n] == "length" else "rx"),
                                [Expr(n, {n: 1.0}, 0.0)]))
    outputs = {
        "pC": ("point", ("C",)),
        "pA": ("point", ("A",)),
        "fB": ("frame", ("B",)),
        "lAC": ("line", ("A", "C")),
        "tC": ("twist", ("C",)),
        "tA": ("twist", ("A",)),
        "dAB": ("distance", ("A", "B")),
    }
    lines = ["[problem]", f'name = "random {seed}"', "", "[units]",
             f'length = "{length_unit}"', f'angle = "{angle_unit}"', "", "[parameters]"]
    for n in names:
        value = values[n] / factors[kinds[n]]
        tolerance = f", tolerance = {fmt(0.01 / factors[kinds[n]])}" if n in toleranced else ""
        lines.append(f"{n} = {{ value = {fmt(value)}{tolerance} }}")
    # Re-read the nominal values exactly as the file states them.
    values = {n: float(fmt(values[n] / factors[kinds[n]])) * factors[kinds[n]] for n in names}
    lines += ["", "[chains]"]
    for chain, terms in chains.items():
        lines.append(f'{chain} = "{" ".join(term_text(t) for t in terms)}"')
    lines += ["", "[outputs]"]
    for output, (kind, chain_names) in outputs.items():
        target = f'"{chain_names[0]}"' if len(chain_names) == 1 else (
            "[" + ", ".join(f'"{c}"' for c in chain_names) + "]")
        lines.append(f"{output} = {{ {kind} = {target} }}")
    return RandomProblem("\n".join(lines) + "\n", names, kinds, values, toleranced, chains,
                         outputs, (length_unit, angle_unit), factors)


def axial(skew: np.ndarray) -> np.ndarray:
    """Axial vector of the (skew) matrix: 0.5 * (S32 - S23, S13 - S31, S21 - S12)."""
    return 0.5 * np.array([skew[2, 1] - skew[1, 2], skew[0, 2] - skew[2, 0],
                           skew[1, 0] - skew[0, 1]])


def output_value(rp: RandomProblem, output: str, values: dict[str, float]) -> dict[str, object]:
    kind, chains = rp.outputs[output]
    ends = [rp.transform(c, values) for c in chains]
    if kind == "point":
        return {"p": ends[0][:3, 3]}
    if kind in ("frame", "twist"):
        return {"T": ends[0]}
    difference = ends[1][:3, 3] - ends[0][:3, 3]
    if kind == "line":
        return {"u": difference / np.linalg.norm(difference)}
    return {"d": np.array([np.linalg.norm(difference)])}


def finite_difference_rows(rp: RandomProblem, output: str, values: dict[str, float],
                           step: float = 1e-6) -> np.ndarray:
    """Central differences of the nonlinear kinematics: (rows, toleranced) [internal units]."""
    kind, _ = rp.outputs[output]
    nominal = output_value(rp, output, values)
    columns = []
    for name in rp.toleranced:
        plus = output_value(rp, output, {**values, name: values[name] + step})
        minus = output_value(rp, output, {**values, name: values[name] - step})
        if kind in ("frame", "twist"):
            t0 = nominal["T"]
            d_t = (plus["T"] - minus["T"]) / (2 * step)
            skew = d_t[:3, :3] @ t0[:3, :3].T
            rotation = axial(skew)
            if kind == "frame":
                columns.append(rotation)
            else:
                columns.append(np.concatenate([d_t[:3, 3] - skew @ t0[:3, 3], rotation]))
        else:
            (key,) = nominal
            columns.append((plus[key] - minus[key]) / (2 * step))
    return np.array(columns).T


SEEDS = range(20)


@pytest.mark.parametrize("seed", SEEDS)
def test_jacobian_equals_finite_differences_of_independent_kinematics(seed: int) -> None:
    """AD Jacobian (internal mm, rad) vs central differences of a numpy 4x4 FK written here.

    Every output kind: point, frame (axial vector of dR R^T), line (change of the
    unit direction A->B), twist (dp - (dR R^T) p, and the frame part), distance; random chains
    with dh/mdh, insertions, affine arguments and unit strings, in random file units.
    """
    rp = random_problem(seed)
    problem = loads_problem(rp.text)
    assert list(problem.parameter_names) == rp.names
    model = error_model(problem)
    assert list(model.toleranced_names) == rp.toleranced
    rng = np.random.default_rng(1000 + seed)
    poses = [rp.values]
    for _ in range(2):
        poses.append({n: (float(rng.uniform(-80, 120)) if rp.kinds[n] == "length"
                          else float(rng.uniform(-math.pi, math.pi))) for n in rp.names})
    points = np.array([[pose[n] for n in rp.names] for pose in poses])
    jacobian = model.jacobian(points)
    for pose, jac in zip(poses, jacobian, strict=True):
        for output, (kind, chains) in rp.outputs.items():
            if kind in ("line", "distance"):
                ends = [rp.transform(c, pose)[:3, 3] for c in chains]
                assert np.linalg.norm(ends[1] - ends[0]) > 1.0, "degenerate test case"
            expected = finite_difference_rows(rp, output, pose)
            actual = jac[rows_of(model, output)]
            assert actual.shape == expected.shape
            # relative to the block's scale, with a floor for blocks that are (nearly) zero,
            # where only the differences' round-off (~1e-9) remains
            scale = max(float(np.max(np.abs(expected))), 1.0)
            np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-6 * scale,
                                       err_msg=f"{output} ({kind}) of\n{rp.text}")


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 5, 6])
def test_sensitivity_in_file_units_equals_finite_differences(seed: int) -> None:
    """`sensitivity()` = FD of the independent FK, scaled to the file's units.

    d(row)/d(param) in file units = internal derivative * (param factor) / (row factor), with
    the factors from the units' definitions (mm per m = 1000, rad per arcmin = pi/10800, ...).
    """
    rp = random_problem(seed)
    problem = loads_problem(rp.text)
    document = sensitivity(problem).to_dict()
    for name in rp.names:
        assert document["at"][name] == pytest.approx(rp.values[name] / rp.factors[rp.kinds[name]],
                                                     rel=1e-12, abs=1e-12)
    model = error_model(problem)
    for output, (kind, _) in rp.outputs.items():
        expected = finite_difference_rows(rp, output, rp.values)
        row_names = [model.rows[i].name for i in rows_of(model, output)]
        for r, row in enumerate(row_names):
            row_kind = "length" if kind in ("point", "distance") or (
                kind == "twist" and row.startswith("d")) else "angle"
            wanted = np.array([expected[r, j] * rp.factors[rp.kinds[n]] / rp.factors[row_kind]
                               for j, n in enumerate(rp.toleranced)])
            got = document["sensitivities"][f"{output}.{row}"]
            assert list(got) == rp.toleranced
            scale = max(float(np.max(np.abs(expected[r]))), 1.0) * float(
                np.max([rp.factors[rp.kinds[n]] for n in rp.toleranced]) / rp.factors[row_kind])
            np.testing.assert_allclose([got[n] for n in rp.toleranced], wanted, rtol=0,
                                       atol=1e-6 * scale)


def test_random_problems_cover_every_construct() -> None:
    """The generator really produces dh, mdh, insertions and unit strings (not vacuous)."""
    texts = "\n".join(random_problem(seed).text for seed in SEEDS)
    for needle in ("dh(", "mdh(", " mm", " deg", "*", "/2", '"B ', "-("):
        assert needle in texts, needle
    assert {random_problem(s).units for s in SEEDS} == set(UNIT_CHOICES)


# ---------------------------------------------------------------------------- baseline


PAPER_BASELINE = [0.029, 0.029, 0.005, 0.005, 0.022, 0.019, 0.019, 0.005, 0.005]


def test_baseline_tolerances_are_the_papers(femoral) -> None:
    """Paper §4 DeltaA in mm and deg (IT6 at 200/100/60 mm; 0.005 deg for the joints)."""
    problem, _ = femoral
    assert [p.name for p in problem.toleranced_parameters] == list(TOLERANCED)
    internal = baseline_tolerances(problem)
    in_file_units = [problem.to_file_units(float(t), p.quantity)
                     for t, p in zip(internal, problem.toleranced_parameters, strict=True)]
    np.testing.assert_allclose(in_file_units, PAPER_BASELINE, rtol=1e-12)
    # and in internal units, independently of to_file_units: 0.005 deg = 0.005 * pi/180 rad
    expected_internal = [v * (DEG if n in ("g1", "b1", "g2", "b2") else 1.0)
                         for n, v in zip(TOLERANCED, PAPER_BASELINE, strict=True)]
    np.testing.assert_allclose(internal, expected_internal, rtol=1e-12)


def test_analyze_reports_the_papers_baseline(femoral) -> None:
    """Paper §4 DeltaA is what `analyze` reports as "tolerances", in mm and deg."""
    problem, _ = femoral
    document = analyze(problem).to_dict()
    assert list(document["tolerances"]) == list(TOLERANCED)
    np.testing.assert_allclose(list(document["tolerances"].values()), PAPER_BASELINE, rtol=1e-12)


# ---------------------------------------------------------------------------- vector worst case


def brute_force_norm(columns: np.ndarray, tolerances: np.ndarray) -> float:
    """max over the 2^n sign vectors s of |sum_j s_j t_j J_j| (a vertex of the box maximises)."""
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=columns.shape[1])))
    return float(np.max(np.linalg.norm((signs * tolerances) @ columns.T, axis=1)))


@pytest.mark.parametrize("label", ["entry.norm", "exit.norm", "axis.angle"])
def test_vector_worst_case_equals_vertex_brute_force(femoral, label: str) -> None:
    """The vector worst case is the largest length over the deviation box, which a
    vertex attains (convex function); brute force over all 2^9 vertices at 12 seeded poses."""
    problem, model = femoral
    tolerances = baseline_tolerances(problem)
    points = random_femoral_points(problem, 12, seed=7)
    jacobian = model.jacobian(points)
    comp = component(model, label)
    worst = component_values(model, jacobian, tolerances, [comp], "worst-case")[:, 0]
    rss = component_values(model, jacobian, tolerances, [comp], "rss")[:, 0]
    for k in range(len(points)):
        columns = jacobian[k][list(comp.rows)]
        expected = brute_force_norm(columns, tolerances)
        assert worst[k] == pytest.approx(expected, rel=1e-10)
        # the cheap bound sum_j |J_j| t_j is not the answer; it is never below it
        assert np.sum(np.linalg.norm(columns, axis=0) * tolerances) >= expected * (1 - 1e-12)
        assert rss[k] == pytest.approx(
            math.sqrt(float(np.sum(np.linalg.norm(columns, axis=0) ** 2 * tolerances**2))),
            rel=1e-12)


def test_scalar_worst_case_is_the_absolute_sum(femoral) -> None:
    """A scalar component's worst case is sum_j |J_ij| t_j (brute force over vertices)."""
    problem, model = femoral
    tolerances = baseline_tolerances(problem)
    points = random_femoral_points(problem, 5, seed=11)
    jacobian = model.jacobian(points)
    comp = component(model, "twist_F.dz")
    worst = component_values(model, jacobian, tolerances, [comp], "worst-case")[:, 0]
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=9)))
    for k in range(len(points)):
        row = jacobian[k][comp.rows[0]]
        assert worst[k] == pytest.approx(float(np.max(np.abs((signs * tolerances) @ row))),
                                         rel=1e-12)


# ---------------------------------------------------------------------------- workspace maximum

ARM = """\
[problem]
name = "planar 2R arm"

[parameters]
q1 = { value = 60, range = [40, 130] }
q2 = { value = 10, range = [-40, 50] }
l1 = { value = 100, tolerance = 0.05 }
l2 = { value = 60, tolerance = 0.03 }

[chains]
arm = "rz(q1) tx(l1) rz(q2) tx(l2)"

[outputs]
tip = { point = "arm" }

[workspace]
grid = 4
"""
# Tip y = l1 sin q1 + l2 sin(q1 + q2): worst case of y = 0.05 |sin q1| + 0.03 |sin(q1 + q2)|,
# largest (0.08 mm, unique) at q1 = 90 deg, q2 = 0; the grid nodes are q1 in {40, 70, 100, 130},
# q2 in {-40, -10, 20, 50}: the maximum lies between them. Worst case of the norm:
# max_w 0.05 |w.u1| + 0.03 |w.u12| = |0.05 u1 + 0.03 u12| at best = 0.08 at q2 = 0, any q1.


def arm_worst_cases(q1: np.ndarray, q2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form worst cases of tip.y and tip.norm for the arm (mm)."""
    y = 0.05 * np.abs(np.sin(q1)) + 0.03 * np.abs(np.sin(q1 + q2))
    norm = np.sqrt(0.05**2 + 0.03**2 + 2 * 0.05 * 0.03 * np.abs(np.cos(q2)))
    return y, norm


@pytest.fixture(scope="module")
def arm_analysis():
    problem = loads_problem(ARM)
    assert problem.workspace.grid == 4
    result = analyze(problem)
    lines = {f"{r['output']}.{r['component']}": r for r in result.to_dict()["results"]
             if r["method"] == "worst-case"}
    return problem, lines


def dense_maximum(problem, model, label: str, samples: int = 600) -> tuple[float, np.ndarray]:
    """Largest worst case on a samples x samples grid, from the closed-form Jacobian."""
    q1 = np.linspace(40, 130, samples) * DEG
    q2 = np.linspace(-40, 50, samples) * DEG
    grid_1, grid_2 = np.meshgrid(q1, q2, indexing="ij")
    y, norm = arm_worst_cases(grid_1, grid_2)
    values = y if label == "tip.y" else norm
    k = np.unravel_index(int(np.argmax(values)), values.shape)
    return float(values[k]), np.array([grid_1[k], grid_2[k]]) / DEG


def test_arm_closed_form_matches_the_model() -> None:
    """The closed form used as reference agrees with the model's own worst case (sanity)."""
    problem = loads_problem(ARM)
    model = error_model(problem)
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(40, 130, 50), rng.uniform(-40, 50, 50)]) * DEG
    jacobian = model.jacobian(WorkspaceBox.of(problem).points(poses))
    tolerances = baseline_tolerances(problem)
    got = component_values(model, jacobian, tolerances,
                           [component(model, "tip.y"), component(model, "tip.norm")],
                           "worst-case")
    y, norm = arm_worst_cases(poses[:, 0], poses[:, 1])
    np.testing.assert_allclose(got[:, 0], y, rtol=1e-12)
    np.testing.assert_allclose(got[:, 1], norm, rtol=1e-10)


@pytest.mark.parametrize("label", ["tip.y", "tip.norm"])
def test_workspace_worst_case_is_found_between_grid_points(arm_analysis, label: str) -> None:
    """The workspace worst case is the maximum over the whole box, not the grid:
    analyze's value >= the 600 x 600 dense-sample maximum - 1e-12, <= it + 1e-6, and equals
    the closed-form maximum 0.08 mm; the grid alone would give less."""
    problem, lines = arm_analysis
    line = lines[label]
    dense, _ = dense_maximum(problem, error_model(problem), label)
    nodes_1, nodes_2 = np.meshgrid(np.linspace(40, 130, 4) * DEG, np.linspace(-40, 50, 4) * DEG)
    on_grid = arm_worst_cases(nodes_1, nodes_2)[0 if label == "tip.y" else 1].max()
    assert on_grid < 0.08 - 1e-4  # the grid misses the maximum: the test is not vacuous
    assert line["worst_case"] >= dense - 1e-12
    assert line["worst_case"] <= dense + 1e-6
    assert line["worst_case"] == pytest.approx(0.08, rel=1e-9)
    # the reported pose attains the reported value
    at = np.array([line["at"]["q1"], line["at"]["q2"]]) * DEG
    value = arm_worst_cases(at[0], at[1])[0 if label == "tip.y" else 1]
    assert float(value) == pytest.approx(line["worst_case"], rel=1e-9)


def test_workspace_worst_case_pose_is_near_the_dense_argmax(arm_analysis) -> None:
    """The pose of tip.y's worst case is the dense argmax (unique maximum at q1=90, q2=0 deg)
    to within two dense-grid spacings (0.3 deg)."""
    problem, lines = arm_analysis
    _, argmax = dense_maximum(problem, error_model(problem), "tip.y")
    at = np.array([lines["tip.y"]["at"]["q1"], lines["tip.y"]["at"]["q2"]])
    assert np.all(np.abs(at - argmax) <= 2 * 90 / 599)
    assert np.all(np.abs(at - np.array([90.0, 0.0])) <= 0.3)


# ---------------------------------------------------------------------------- packaged copy


def test_builtin_problem_equals_problems_directory_copy() -> None:
    """The package's femoral_neck.toml is byte for byte problems/femoral_neck.toml."""
    packaged = builtin_problem_path().read_bytes()
    assert packaged == (REPO / "problems" / "femoral_neck.toml").read_bytes()
    assert load_problem().source == str(builtin_problem_path())
