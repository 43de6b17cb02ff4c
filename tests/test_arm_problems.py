"""The seven-axis Panda arms of problems/: panda_arm.toml and its full error model,
panda_arm_full.toml (only the fast parts: reading, check, kinematics and sensitivities).

Independent references, one per test (each docstring names its own):

- the files themselves, read with tomllib (counts of toleranced parameters and motion variables);
- docs/reference.md, "Exit codes" and "tolalloc check" (check exits 0 on a valid file);
- Franka Emika's published modified-DH parameters of the Panda (a, d, alpha in m and rad, the
  flange 0.107 m, the hand's tool centre point 0.1034 m turned by -pi/4), hard-coded below, with
  a forward kinematics written here with numpy 4x4 matrices;
- the chains the files' comments describe, written again here as elementary transforms and
  evaluated with numpy, differentiated by central finite differences;
- Everett, Driels and Mooring's count of the independent error parameters of a serial chain,
  4R + 2P + 6 (complete, minimal calibration models);
- ISO 492 inner-ring radial runout Kia, NSK CAT.No.E1102e Table 8.2.1, and the angular tolerance
  Kia / span of docs/reference.md, "Tolerance classes".
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tolalloc.cli import app
from tolalloc.errormodel import WorkspaceBox, error_model
from tolalloc.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
PANDA = ROOT / "problems" / "panda_arm.toml"
FULL = ROOT / "problems" / "panda_arm_full.toml"
DEG = math.pi / 180.0

# Franka Emika, Panda: modified DH (Craig) a_(i-1), d_i, alpha_(i-1) [m, rad]; flange; hand TCP.
FRANKA_A = (0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088)
FRANKA_D = (0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0)
FRANKA_ALPHA = (0.0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2,
                math.pi / 2)
FRANKA_FLANGE = 0.107
FRANKA_HAND = 0.1034
FRANKA_HAND_TURN = -math.pi / 4
# The manufacturer's joint limits [rad].
FRANKA_LIMITS = ((-2.8973, 2.8973), (-1.7628, 1.7628), (-2.8973, 2.8973), (-3.0718, -0.0698),
                 (-2.8973, 2.8973), (-0.0175, 3.7525), (-2.8973, 2.8973))


# ------------------------------------------------------------------ numpy kinematics (here)


def elementary(kind: str, value: float) -> np.ndarray:
    """The 4x4 matrix of tx ty tz (a length) or rx ry rz (an angle in rad)."""
    m = np.eye(4)
    axis = "xyz".index(kind[1])
    if kind[0] == "t":
        m[axis, 3] = value
        return m
    c, s = math.cos(value), math.sin(value)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[i, i] = m[j, j] = c
    m[i, j], m[j, i] = -s, s
    return m


def franka_fk(q: np.ndarray) -> np.ndarray:
    """The Panda's tool centre point frame from the published constants, in mm."""
    t = np.eye(4)
    for a, d, alpha, theta in zip(FRANKA_A, FRANKA_D, FRANKA_ALPHA, q, strict=True):
        for kind, value in (("rx", alpha), ("tx", a), ("rz", theta), ("tz", d)):
            t = t @ elementary(kind, value)
    for kind, value in (("tz", FRANKA_FLANGE), ("rz", FRANKA_HAND_TURN), ("tz", FRANKA_HAND)):
        t = t @ elementary(kind, value)
    t[:3, 3] *= 1000.0
    return t


# A chain is a list of (transform, [(coefficient, parameter), ...]).
Chain = list[tuple[str, list[tuple[float, str]]]]


def panda_chain() -> Chain:
    """The tcp chain of panda_arm.toml: mdh(al_i, a_i, q_i + o_i, d_i), then the flange and hand."""
    chain: Chain = []
    for i in range(1, 8):
        chain += [("rx", [(1, f"al{i}")]), ("tx", [(1, f"a{i}")]),
                  ("rz", [(1, f"q{i}"), (1, f"o{i}")]), ("tz", [(1, f"d{i}")])]
    return [*chain, ("tz", [(1, "flange")]), ("rz", [(1, "hand_turn")]), ("tz", [(1, "hand")])]


def six(prefix: str) -> Chain:
    """A six-component small-error transform tx ty tz rx ry rz of parameters PREFIX_tx ..."""
    return [(kind, [(1, f"{prefix}_{kind}")]) for kind in ("tx", "ty", "tz", "rx", "ry", "rz")]


def full_chain() -> Chain:
    """The tcp chain of panda_arm_full.toml as its comments describe it: the base frame; each
    joint i as mdh with bearing a's tilt about bearing b and b's about a between rz(q_i + o_i)
    and tz(d_i), the bearings half a span either side of frame i; link i's interface after
    joint i; the flange, the tool frame, the hand."""
    chain = six("base")
    for i in range(1, 8):
        half = "half_large" if i <= 4 else "half_small"
        chain += [("rx", [(1, f"al{i}")]), ("tx", [(1, f"a{i}")]),
                  ("rz", [(1, f"q{i}"), (1, f"o{i}")]),
                  ("tz", [(-1, half)]), ("rx", [(1, f"j{i}a_rx")]), ("ry", [(1, f"j{i}a_ry")]),
                  ("tz", [(2, half)]), ("rx", [(1, f"j{i}b_rx")]), ("ry", [(1, f"j{i}b_ry")]),
                  ("tz", [(-1, half)]), ("tz", [(1, f"d{i}")])]
        chain += six(f"l{i}")
    chain += [("tz", [(1, "flange")]), *six("tool")]
    return [*chain, ("rz", [(1, "hand_turn")]), ("tz", [(1, "hand")])]


def evaluate(chain: Chain, values: dict[str, float]) -> np.ndarray:
    """The chain's end frame at the given values [mm, rad]."""
    t = np.eye(4)
    for kind, terms in chain:
        t = t @ elementary(kind, sum(c * values[name] for c, name in terms))
    return t


def file_values(path: Path, chain: Chain) -> dict[str, float]:
    """Every parameter's nominal value read from the file with tomllib, in mm and rad (the
    file's units are mm and deg; a parameter is an angle when the chain rotates by it)."""
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    assert data["units"] == {"length": "mm", "angle": "deg"}
    angles = {name for kind, terms in chain if kind[0] == "r" for _, name in terms}
    values = {}
    for name, entry in data["parameters"].items():
        value = float(entry["value"] if isinstance(entry, dict) else entry)
        values[name] = value * DEG if name in angles else value
    return values


CHAINS = {"panda_arm.toml": (PANDA, panda_chain), "panda_arm_full.toml": (FULL, full_chain)}


def random_poses(count: int, seed: int) -> np.ndarray:
    """Joint vectors [rad] uniform inside the manufacturer's limits."""
    lower, upper = np.array(FRANKA_LIMITS).T
    return lower + (upper - lower) * np.random.default_rng(seed).random((count, 7))


def toml_of(path: Path) -> dict:
    return tomllib.loads(path.read_text(encoding="utf-8"))


# ------------------------------------------------------------------------------- the tests


@pytest.mark.parametrize(("path", "toleranced"), [(PANDA, 29), (FULL, 111)],
                         ids=["panda_arm", "panda_arm_full"])
def test_parameter_counts(path: Path, toleranced: int) -> None:
    """Reference: the file read with tomllib and its header comment. The full model has at
    least 100 toleranced parameters (111, as its header says), both seven motion variables
    q1-q7; the parser reads the same."""
    data = toml_of(path)
    raw = data["parameters"]
    named = [n for n, v in raw.items() if isinstance(v, dict) and "tolerance" in v]
    motion = [n for n, v in raw.items() if isinstance(v, dict) and "range" in v]
    assert len(named) == toleranced
    assert motion == [f"q{i}" for i in range(1, 8)]
    header = path.read_text(encoding="utf-8").split("\n[problem]")[0]
    assert f"{toleranced} toleranced parameters" in header
    problem = load_problem(path)
    assert [p.name for p in problem.toleranced_parameters] == named
    assert [p.name for p in problem.motion_parameters] == motion
    if path == FULL:
        assert len(named) >= 100


@pytest.mark.parametrize("path", [PANDA, FULL], ids=["panda_arm", "panda_arm_full"])
def test_check_exits_0(path: Path) -> None:
    """Reference: docs/reference.md, "tolalloc check" and "Exit codes": a valid file exits 0;
    the --json document lists the file's toleranced parameters (tomllib) and the two
    requirements, tool point norm and tool axis angle."""
    runner = CliRunner()
    result = runner.invoke(app, ["check", str(path)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["check", str(path), "--json"])
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    assert document["valid"] is True
    toleranced = [p["name"] for p in document["parameters"] if p["tolerance"] is not None]
    raw = toml_of(path)["parameters"]
    assert toleranced == [n for n, v in raw.items() if isinstance(v, dict) and "tolerance" in v]
    assert [(r["output"], r["component"]) for r in toml_of(path)["requirements"]] == [
        ("tool_point", "norm"), ("tool_axis", "angle")]


@pytest.mark.parametrize("name", list(CHAINS))
def test_nominal_tool_frame_is_the_published_panda(name: str) -> None:
    """Reference: Franka Emika's published DH constants, flange and hand (hard-coded here),
    numpy forward kinematics. Both files' nominal tcp frame (tolalloc's chain ends) equals it
    at the home pose and at random poses inside the joint limits; so does the chain written
    here from the file's comments with the file's values (every error at its nominal zero)."""
    path, chain_of = CHAINS[name]
    problem = load_problem(path)
    model, box = error_model(problem), WorkspaceBox.of(problem)
    poses = np.vstack([box.nominal_pose[None], random_poses(5, seed=11)])
    ends = model.chain_ends(box.points(poses))[:, model.chain_names.index("tcp")]
    values = file_values(path, chain_of())
    for pose, end in zip(poses, ends, strict=True):
        expected = franka_fk(pose)
        np.testing.assert_allclose(end[:3, :3], expected[:3, :3], atol=1e-12)
        np.testing.assert_allclose(end[:3, 3], expected[:3, 3], atol=1e-9)
        here = evaluate(chain_of(), values | {f"q{i + 1}": pose[i] for i in range(7)})
        np.testing.assert_allclose(here, expected, atol=1e-9)


def test_full_home_tool_point_equals_panda_arm() -> None:
    """Reference: panda_arm.toml (the same geometry without the extra errors). At the home
    pose of both files (q = 0, 0, 0, -90, 0, 90, 45 deg, read here with tomllib) the full
    model's nominal tool point and axis equal panda_arm.toml's."""
    homes = []
    for path in (PANDA, FULL):
        raw = toml_of(path)["parameters"]
        homes.append([raw[f"q{i}"]["value"] for i in range(1, 8)])
    assert homes[0] == homes[1] == [0, 0, 0, -90, 0, 90, 45]
    frames = []
    for path in (PANDA, FULL):
        problem = load_problem(path)
        model, box = error_model(problem), WorkspaceBox.of(problem)
        frames.append(model.chain_ends(box.points(box.nominal_pose[None]))[
            0, model.chain_names.index("tcp")])
    np.testing.assert_allclose(frames[1], frames[0], atol=1e-9)
    # And both equal the published geometry there.
    np.testing.assert_allclose(frames[0][:3, 3], franka_fk(np.array(homes[0]) * DEG)[:3, 3],
                               atol=1e-9)


def rotation_vector(matrix: np.ndarray) -> np.ndarray:
    """Axial vector of a skew-symmetric matrix."""
    return np.array([matrix[2, 1], matrix[0, 2], matrix[1, 0]])


@pytest.mark.parametrize("name", list(CHAINS))
def test_sensitivities_are_finite_differences_of_the_kinematics(name: str) -> None:
    """Reference: the chain written here from the file's comments, evaluated with numpy at the
    file's values (tomllib) and differentiated by central finite differences, one toleranced
    parameter at a time (h = 1e-6 mm or rad), at three random poses. The tool point rows
    (x y z) are the change of the tcp origin; the tool axis rows (rx ry rz) the axial vector of
    dR R^T."""
    path, chain_of = CHAINS[name]
    problem = load_problem(path)
    model, box = error_model(problem), WorkspaceBox.of(problem)
    poses = random_poses(3, seed=3)
    jacobian = model.jacobian(box.points(poses))
    point = [i for i, r in enumerate(model.rows) if r.output == "tool_point"]
    frame = [i for i, r in enumerate(model.rows) if r.output == "tool_axis"]
    assert [model.rows[i].name for i in point] == ["x", "y", "z"]
    assert [model.rows[i].name for i in frame] == ["rx", "ry", "rz"]
    chain = chain_of()
    nominal = file_values(path, chain)
    names = model.toleranced_names
    h = 1e-6
    for pose, sensitivities in zip(poses, jacobian, strict=True):
        at = nominal | {f"q{i + 1}": pose[i] for i in range(7)}
        rotation = evaluate(chain, at)[:3, :3]
        expected = np.empty((6, len(names)))
        for j, parameter in enumerate(names):
            plus = evaluate(chain, at | {parameter: at[parameter] + h})
            minus = evaluate(chain, at | {parameter: at[parameter] - h})
            derivative = (plus - minus) / (2 * h)
            expected[:3, j] = derivative[:3, 3]
            expected[3:, j] = rotation_vector(derivative[:3, :3] @ rotation.T)
        np.testing.assert_allclose(sensitivities[point], expected[:3], atol=1e-5)
        np.testing.assert_allclose(sensitivities[frame], expected[3:], atol=1e-8)
        # Not trivially zero: every toleranced parameter moves the tool point or its axis.
        assert np.all(np.abs(expected).max(axis=0) > 1e-3)


def test_full_model_has_the_complete_rank_of_a_seven_joint_arm() -> None:
    """Reference: Everett, Driels and Mooring, a serial chain of R revolute and P prismatic
    joints has 4R + 2P + 6 independent error parameters: 34 for seven revolute joints. The full
    model's sensitivities (point and axis rows stacked over 12 random poses) have rank 34, so
    its errors reach every direction a calibration model can; panda_arm.toml's (no base frame,
    the flange moving as d7) have rank 28."""
    ranks = []
    for path in (FULL, PANDA):
        problem = load_problem(path)
        model, box = error_model(problem), WorkspaceBox.of(problem)
        jacobian = model.jacobian(box.points(random_poses(12, seed=5)))
        # Lengths and angles on one scale: rotation rows times the arm's reach (1 m).
        scale = np.where([r.output == "tool_axis" for r in model.rows], 1000.0, 1.0)
        stacked = (jacobian * scale[None, :, None]).reshape(-1, model.n_toleranced)
        singular = np.linalg.svd(stacked, compute_uv=False)
        ranks.append(int(np.sum(singular > 1e-9 * singular[0])))
    assert ranks == [4 * 7 + 6, 28]


def test_bearing_tilts_are_runout_over_span() -> None:
    """Reference: ISO 492 inner-ring radial runout Kia (NSK CAT.No.E1102e Table 8.2.1): bore
    over 50 up to 80 mm Kia = 20, 10, 5, 4, 2.5 um (normal, 6, 5, 4, 2), over 30 up to 50 mm
    15, 10, 5, 4, 2.5 um; the angular tolerance is Kia / span [rad]. Joints 1-4 have the 55 mm
    bore and 70 mm span, joints 5-7 the 35 mm bore and 45 mm span; the chains' half spans are
    half the classes' spans; every joint has two bearings of two tilts each (28)."""
    data = toml_of(FULL)
    kia = {"bearing_large": (20, 10, 5, 4, 2.5), "bearing_small": (15, 10, 5, 4, 2.5)}
    geometry = {"bearing_large": (55, 70, "half_large"), "bearing_small": (35, 45, "half_small")}
    for name, (bore, span, half) in geometry.items():
        given = data["tolerances"][name]
        assert (given["kind"], given["size"], given["span"]) == ("iso492", bore, span)
        assert data["parameters"][half]["value"] * 2 == span
    bearings = {n: v["tolerance"] for n, v in data["parameters"].items()
                if isinstance(v, dict) and v.get("tolerance", "").startswith("bearing")}
    assert sorted(bearings) == sorted(f"j{i}{b}_{axis}" for i in range(1, 8) for b in "ab"
                                      for axis in ("rx", "ry"))
    for parameter in load_problem(FULL).toleranced_parameters:
        if parameter.name not in bearings:
            continue
        joint = int(parameter.name[1])
        kind = "bearing_large" if joint <= 4 else "bearing_small"
        assert bearings[parameter.name] == kind
        span = geometry[kind][1]
        options = {o.name: o.tolerance for o in parameter.tolerance.options}
        assert sorted(options) == sorted(["normal", "6", "5", "4", "2"])
        np.testing.assert_allclose([options[c] for c in ("normal", "6", "5", "4", "2")],
                                   np.array(kia[kind]) * 1e-3 / span, rtol=1e-12)
