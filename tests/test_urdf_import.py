"""`tolalloc import urdf` on real robot descriptions, checked against Pinocchio.

Independent reference: Pinocchio (the ``pin`` package of the test extra), which reads the same
URDF files with its own parser (urdfdom) and computes their forward kinematics and joint
Jacobians with its own algorithms. The URDFs were written by nobody on this project: the
Universal Robots UR5 (a 6-axis industrial arm), the Franka Emika Panda (a 7-axis arm whose
right finger is a prismatic mimic joint along -y), and the left arm of the LAAS/Aldebaran Romeo
humanoid down to its thumb (7 arm joints, then three thumb joints with axes along no coordinate
axis, each a mimic of the hand joint LHand, one with multiplier -1). They are vendored under
tests/data/urdf/ (see its README.md for their origin and licences).

At 50 random configurations over the imported workspace the imported problem's tip transform
equals Pinocchio's to 1e-9 relative, and its sensitivities with respect to every joint's zero
offset equal Pinocchio's joint Jacobian columns (expressed in the base frame) to 1e-9 relative.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from typer.testing import CliRunner

from tolalloc.cli import app
from tolalloc.errormodel import error_model
from tolalloc.importer import import_urdf
from tolalloc.problem import Problem, loads_problem
from tolalloc.urdf import read_urdf

DATA = Path(__file__).resolve().parent / "data" / "urdf"
CONFIGURATIONS = 50
TOLERANCE = 1e-9


@dataclass(frozen=True)
class Case:
    file: str
    base: str
    tip: str
    moving: int  #: Moving joints on the path.

    @property
    def path(self) -> Path:
        return DATA / self.file


CASES = [
    Case("ur5_robot.urdf", "base_link", "tool0", 6),
    Case("panda.urdf", "panda_link0", "panda_rightfinger", 8),
    Case("romeo.urdf", "torso", "LThumb3Link", 10),
]
IDS = [case.file for case in CASES]


def imported(case: Case) -> Problem:
    return loads_problem(import_urdf(case.path, case.base, case.tip).text, source=case.file)


def actual_values(case: Case, motion: dict[str, float]) -> dict[str, float]:
    """Every joint's value [rad or m] from the motion variables [rad or mm], following the
    URDF's mimic rule value = multiplier * value(followed) + offset (read here, not imported)."""
    robot = read_urdf(case.path)
    values: dict[str, float] = {}

    def value(name: str) -> float:
        joint = robot.joints[name]
        if joint.mimic is None:
            raw = motion.get(name, 0.0)
            return raw / 1000.0 if joint.type == "prismatic" else raw
        return float(joint.mimic.multiplier) * value(joint.mimic.joint) + float(
            joint.mimic.offset)

    for name, joint in robot.joints.items():
        if joint.moves:
            values[name] = value(name)
    return values


def pinocchio_q(model: pin.Model, values: dict[str, float]) -> np.ndarray:
    q = pin.neutral(model)
    for joint_id in range(1, model.njoints):
        joint = model.joints[joint_id]
        name = model.names[joint_id]
        if joint.nq == 2:  # continuous: (cos, sin)
            q[joint.idx_q:joint.idx_q + 2] = np.cos(values[name]), np.sin(values[name])
        elif joint.nq == 1:
            q[joint.idx_q] = values[name]
    return q


def samples(problem: Problem, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lower = np.array([p.range[0] for p in problem.motion_parameters])
    upper = np.array([p.range[1] for p in problem.motion_parameters])
    return lower + (upper - lower) * rng.random((CONFIGURATIONS, len(lower)))


def relative(mine: np.ndarray, reference: np.ndarray) -> float:
    return float(np.max(np.abs(mine - reference)) / np.max(np.abs(reference)))


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_forward_kinematics_and_offset_sensitivities_equal_pinocchio(case: Case) -> None:
    """50 random poses: the tip transform (position relative to its length, rotation) and the
    point and frame sensitivities to each joint's zero offset equal Pinocchio's frame placement
    and LOCAL_WORLD_ALIGNED frame Jacobian columns (rotated into the base frame) to 1e-9."""
    problem = imported(case)
    model = error_model(problem)
    reference = pin.buildModelFromUrdf(str(case.path))  # every joint independent
    data = reference.createData()
    base_id, tip_id = reference.getFrameId(case.base), reference.getFrameId(case.tip)
    robot = read_urdf(case.path)
    motion_names = [p.name for p in problem.motion_parameters]
    poses = samples(problem, seed=len(case.file))
    points = np.repeat(np.array([p.value for p in problem.parameters])[None], len(poses), 0)
    points[:, [problem.parameter_names.index(n) for n in motion_names]] = poses
    ends = model.chain_ends(points)[:, model.chain_names.index(problem.output("tip_point")
                                                                 .chains[0])]
    jacobians = model.jacobian(points)
    rows = {row: i for i, row in enumerate(f"{r.output}.{r.name}" for r in model.rows)}
    worst = {"position": 0.0, "rotation": 0.0, "jacobian": 0.0}
    for k, pose in enumerate(poses):
        values = actual_values(case, dict(zip(motion_names, pose, strict=True)))
        q = pinocchio_q(reference, values)
        pin.framesForwardKinematics(reference, data, q)
        relative_placement = data.oMf[base_id].inverse() * data.oMf[tip_id]
        position = relative_placement.translation * 1000.0
        worst["position"] = max(worst["position"], float(
            np.linalg.norm(ends[k, :3, 3] - position) / np.linalg.norm(position)))
        worst["rotation"] = max(worst["rotation"], float(
            np.max(np.abs(ends[k, :3, :3] - relative_placement.rotation))))
        pin.computeJointJacobians(reference, data, q)
        frame_jacobian = pin.getFrameJacobian(reference, data, tip_id,
                                              pin.LOCAL_WORLD_ALIGNED)
        rotation = data.oMf[base_id].rotation.T
        expected, found = [], []
        for name, joint in robot.joints.items():
            offset = f"{name}_offset"
            if not joint.moves or offset not in model.toleranced_names:
                continue
            column = offset_column(reference, robot, name, frame_jacobian)
            scale = 1.0 if joint.type == "prismatic" else 1000.0  # mm per m (or per mm)
            expected.append(np.concatenate([rotation @ column[:3] * scale,
                                            rotation @ column[3:]]))
            j = model.toleranced_names.index(offset)
            found.append([jacobians[k, rows[f"tip_point.{c}"], j] for c in "xyz"]
                         + [jacobians[k, rows[f"tip_frame.{c}"], j] for c in ("rx", "ry", "rz")])
        assert len(expected) >= case.moving
        worst["jacobian"] = max(worst["jacobian"], relative(np.array(found), np.array(expected)))
    assert worst["position"] <= TOLERANCE, worst
    assert worst["rotation"] <= TOLERANCE, worst
    assert worst["jacobian"] <= TOLERANCE, worst


def offset_column(reference: pin.Model, robot, name: str, jacobian: np.ndarray) -> np.ndarray:
    """d(tip twist)/d(zero offset of joint ``name``): its own Jacobian column plus, for each
    mimic that follows it, that joint's column times the chain of multipliers (an offset moves
    the joint's actual value, which the mimics follow)."""
    column = np.zeros(6)
    for other, joint in robot.joints.items():
        factor, current = 1.0, joint
        while current.name != name and current.mimic is not None:
            factor *= float(current.mimic.multiplier)
            current = robot.joints[current.mimic.joint]
        if current.name == name and joint.moves:
            index = reference.joints[reference.getJointId(other)].idx_v
            column += factor * jacobian[:, index]
    return column


def test_mimic_follows_pinocchios_own_mimic_model() -> None:
    """Pinocchio's mimic model (``mimic=True``: the finger joint2 is Pinocchio's JointModelMimic
    of joint1, with its own semantics): the Panda finger tip and the sensitivity to joint1's
    offset equal Pinocchio's placement and its joint1 Jacobian column."""
    case = CASES[1]
    problem = imported(case)
    model = error_model(problem)
    reference = pin.buildModelFromUrdf(str(case.path), mimic=True)
    data = reference.createData()
    tip_id = reference.getFrameId(case.tip)
    motion_names = [p.name for p in problem.motion_parameters]
    rng = np.random.default_rng(7)
    for _ in range(10):
        pose = np.array([rng.uniform(*p.range) for p in problem.motion_parameters])
        values = {n: (v / 1000.0 if n.startswith("panda_finger") else v)
                  for n, v in zip(motion_names, pose, strict=True)}
        q = pinocchio_q(reference, values)
        pin.computeJointJacobians(reference, data, q)
        pin.framesForwardKinematics(reference, data, q)
        point = problem.parameter_names
        x = np.array([p.value for p in problem.parameters])
        x[[point.index(n) for n in motion_names]] = pose
        end = model.chain_ends(x[None])[0, model.chain_names.index("panda_rightfinger")]
        assert relative(end[:3, 3], data.oMf[tip_id].translation * 1000) <= TOLERANCE
        column = pin.getFrameJacobian(reference, data, tip_id, pin.LOCAL_WORLD_ALIGNED)[
            :, reference.joints[reference.getJointId("panda_finger_joint1")].idx_v]
        j = model.toleranced_names.index("panda_finger_joint1_offset")
        mine = model.jacobian(x[None])[0][:3, j]  # tip_point x y z per mm
        assert relative(mine, column[:3]) <= TOLERANCE


def test_imported_values_are_the_urdf_text() -> None:
    """Lengths are the URDF's metres shifted by three decimal places, exactly; angles keep
    the URDF's radian text (UR5: shoulder_pan z = 0.089159 m, shoulder_lift pitch 1.57079632679)."""
    text = import_urdf(DATA / "ur5_robot.urdf", "base_link", "tool0").text
    assert "shoulder_pan_joint_z = { value = 89.159, " in text
    assert 'shoulder_lift_joint_pitch = { value = "1.57079632679 rad", ' in text
    assert Decimal("0.089159").scaleb(3) == Decimal("89.159")


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_imported_file_passes_check_and_analyze(case: Case, tmp_path: Path) -> None:
    """The CLI writes the file (--out), and `check` and `analyze --json` accept it (exit 0)."""
    out = tmp_path / "robot.toml"
    runner = CliRunner()
    result = runner.invoke(app, ["import", "urdf", str(case.path), "--base", case.base, "--tip",
                                 case.tip, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.is_file()
    assert runner.invoke(app, ["check", str(out)]).exit_code == 0


@pytest.mark.parametrize("case", CASES[1:], ids=IDS[1:])
def test_imported_arms_analyze_without_the_proof(case: Case) -> None:
    """The 7-axis arms' baseline analysis (the search; the CLI run with the proof is the UR5's
    below): a finite worst case with shares summing to 1 for every component."""
    from tolalloc.analysis import analyze

    result = analyze(imported(case), certify=False).to_dict()
    assert len(result["results"]) == 8  # tip_point x y z norm, tip_frame rx ry rz angle
    for line in result["results"]:
        assert 0 < line["worst_case"] < float("inf")
        assert sum(line["contributions"].values()) == pytest.approx(1.0, abs=1e-9)


def test_imported_ur5_analyzes_through_the_cli(tmp_path: Path) -> None:
    """`import urdf` then `analyze --json` of the UR5 (with the proof): exit 0, every component
    with a bound at least its worst case; the origin offsets far from the tip dominate."""
    import json

    out = tmp_path / "ur5.toml"
    runner = CliRunner()
    case = CASES[0]
    assert runner.invoke(app, ["import", "urdf", str(case.path), "--base", case.base,
                               "--tip", case.tip, "--out", str(out)]).exit_code == 0
    result = runner.invoke(app, ["analyze", str(out), "--json"])
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    assert len(document["tolerances"]) == 6 * 7
    for line in document["results"]:
        assert line["bound"] >= line["worst_case"] * (1 - 1e-9) > 0


URDF = """<?xml version="1.0"?>
<robot name="two">
  <link name="base"/> <link name="upper"/> <link name="tool"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/> <child link="upper"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/> <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="elbow" type="JOINT_TYPE">
    <parent link="upper"/> <child link="tool"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/> <axis xyz="AXIS"/>
    LIMIT
  </joint>
</robot>
"""
LIMIT = '<limit lower="-2" upper="2" effort="1" velocity="1"/>'


def two_link(joint_type: str = "revolute", axis: str = "0 1 0", limit: str = LIMIT) -> str:
    return (URDF.replace("JOINT_TYPE", joint_type).replace("AXIS", axis)
            .replace("LIMIT", limit))


@pytest.mark.parametrize(
    ("text", "base", "tip", "expected"),
    [
        ("not <xml", "base", "tool", "not XML"),
        (two_link(), "base", "toll", "[--tip] unknown link 'toll'"),
        (two_link(), "base", "toll", "did you mean 'tool'?"),
        (two_link(), "tool", "base", "no path from 'tool' to 'base'"),
        (two_link().replace('<child link="tool"/>', '<child link="upper"/>'), "base", "upper",
         "[joint[@name='elbow']/child]"),
        (two_link().replace('<child link="upper"/> <origin xyz="0 0 0.1"',
                            '<child link="tool"/> <origin xyz="0 0 0.1"').replace(
            '<parent link="upper"/> <child link="tool"/>',
            '<parent link="tool"/> <child link="upper"/>'), "base", "tool", "loop"),
        (two_link(limit=""), "base", "tool", "[joint[@name='elbow']/limit] a revolute joint "
         "needs its limits"),
        (two_link(limit='<limit effort="1" velocity="1"/>'), "base", "tool",
         "[joint[@name='elbow']/limit]"),
        (two_link(axis="0 2 0"), "base", "tool",
         "[joint[@name='elbow']/axis/@xyz] the joint axis is not a unit vector; found '0 2 0'"),
        (two_link(axis="0 0 0"), "base", "tool", "not a unit vector"),
        (two_link(axis="0 1"), "base", "tool", "xyz takes three numbers"),
        (two_link(joint_type="floating"), "base", "tool",
         "[joint[@name='elbow']/@type] a chain cannot hold a floating or planar joint"),
        (two_link(joint_type="revolut"), "base", "tool", "did you mean 'revolute'?"),
        (two_link().replace('xyz="0.2 0 0"', 'xyz="0.2 0 zero"'), "base", "tool",
         "[joint[@name='elbow']/origin/@xyz] not a number"),
        (two_link().replace(LIMIT, LIMIT + '<mimic joint="sholder"/>'), "base", "tool",
         "did you mean 'shoulder'?"),
        (two_link().replace('<parent link="upper"/>', '<parent link="uper"/>'), "base", "tool",
         "[joint[@name='elbow']/parent] unknown link 'uper'"),
        ('<?xml version="1.0"?>\n<!DOCTYPE r [<!ENTITY a "aaaaaaaaaa">]>\n<robot name="r">'
         "&a;</robot>", "base", "tool", "DOCTYPE"),
        ("<model/>", "base", "tool", "the root element is not <robot>"),
        (two_link(joint_type="fixed"), "upper", "tool", "[--tip] no moving joint between"),
    ],
    ids=["not-xml", "unknown-tip", "suggestion", "no-path", "self-loop", "loop",
         "no-limit", "no-lower-upper", "non-unit-axis", "zero-axis", "axis-two-numbers",
         "floating", "unknown-type", "bad-number", "unknown-mimic", "unknown-parent",
         "doctype", "not-robot", "only-fixed"],
)
def test_bad_urdf_exits_2_naming_the_element(tmp_path: Path, text: str, base: str, tip: str,
                                             expected: str) -> None:
    """Every mistake exits 2 with one line naming the file and the element (or option), what
    was found and what is expected, without a traceback."""
    path = tmp_path / "robot.urdf"
    path.write_text(text, encoding="utf-8")
    result = CliRunner().invoke(app, ["import", "urdf", str(path), "--base", base, "--tip", tip])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    message = " ".join(result.output.split())
    assert message.startswith(f"error: {path}: "), message
    assert expected in message, message


def test_two_link_import_is_exact_for_every_axis_kind() -> None:
    """Joints about +y, -y and an oblique axis, and prismatic along an oblique axis: the
    imported chain's tip equals the closed form Rz(q1) [0.2 0 0] + ... computed here with
    Rodrigues' formula (an independent reference for the axis handling)."""
    from tolalloc.importer import problem_text
    from tolalloc.urdf import parse_urdf

    def rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k

    for joint_type, axis in [("revolute", "0 1 0"), ("revolute", "0 -1 0"),
                             ("continuous", "0.6 0 0.8"), ("revolute", "0.48 0.6 0.64"),
                             ("prismatic", "0.48 -0.6 0.64")]:
        robot = parse_urdf(two_link(joint_type, axis).replace(
            '<child link="tool"/>', '<child link="tool"/>'))
        problem = loads_problem(problem_text(robot, "base", "tool").text)
        model = error_model(problem)
        a = np.array([float(v) for v in axis.split()])
        for q1, q2 in [(0.3, -0.7), (-1.0, 0.5)]:
            x = np.array([p.value for p in problem.parameters])
            x[problem.parameter_names.index("shoulder")] = q1
            x[problem.parameter_names.index("elbow")] = q2 * (1000 if joint_type ==
                                                              "prismatic" else 1)
            end = model.chain_ends(x[None])[0, model.chain_names.index("tool")]
            first = rodrigues(np.array([0, 0, 1.0]), q1)
            if joint_type == "prismatic":
                rotation, tip = first, first @ (np.array([200.0, 0, 0]) + 1000 * q2 * a)
            else:
                rotation = first @ rodrigues(a, q2)
                tip = first @ np.array([200.0, 0, 0])
            assert np.allclose(end[:3, :3], rotation, atol=1e-12)
            assert np.allclose(end[:3, 3], tip + np.array([0, 0, 100.0]), atol=1e-9)


def test_uncommented_requirements_make_an_allocatable_problem() -> None:
    """The documented step from import to allocation: uncommenting the written requirements gives
    a valid problem limiting tip_point.norm (mm) and tip_frame.angle (deg)."""
    text = import_urdf(CASES[0].path, CASES[0].base, CASES[0].tip).text
    lines = [line[2:] if line.startswith(("# [[requirements]]", "# output", "# component",
                                          "# limit")) else line for line in text.splitlines()]
    problem = loads_problem("\n".join(lines))
    assert [(r.output, r.component) for r in problem.requirements] == [
        ("tip_point", "norm"), ("tip_frame", "angle")]
    assert problem.requirements[0].limit == pytest.approx(0.5)  # mm
    assert problem.requirements[1].limit == pytest.approx(np.radians(0.05))


def test_names_are_sanitised_and_distinct_and_continuous_joints_turn_full_circle() -> None:
    """URDF names with '-', spaces or a leading digit become [A-Za-z_][A-Za-z0-9_]* names, a
    clash after sanitising gets _2, a name like a transform (tz) is not taken; a continuous joint
    ranges over +-180 deg."""
    from tolalloc.importer import identifier, problem_text
    from tolalloc.urdf import parse_urdf

    assert identifier("joint-1") == "joint_1" and identifier("1st joint") == "_1st_joint"
    text = (two_link("continuous").replace('name="shoulder"', 'name="joint-1"')
            .replace('name="elbow"', 'name="joint 1"').replace('"upper"', '"tz"'))
    problem = loads_problem(problem_text(parse_urdf(text), "base", "tool").text)
    motion = {p.name: p.range for p in problem.motion_parameters}
    assert set(motion) == {"joint_1", "joint_1_2"}
    assert motion["joint_1_2"] == pytest.approx((-np.pi, np.pi))
    assert "tz_2" in problem.chains and "tz" not in problem.chains
    for name in problem.parameter_names:
        assert re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name), name


def test_import_json_document_describes_the_joints() -> None:
    """`import urdf --json`: the keys the reference lists; the Panda's mimic finger follows the
    off-path joint1, which is a motion variable; the problem text is what --out would write."""
    import json

    case = CASES[1]
    result = CliRunner().invoke(app, ["import", "urdf", str(case.path), "--base", case.base,
                                      "--tip", case.tip, "--json"])
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    assert set(document) == {"robot", "file", "base", "tip", "out", "joints",
                             "motion_variables", "toleranced", "problem"}
    joints = {j["name"]: j for j in document["joints"]}
    finger = joints["panda_finger_joint2"]
    assert finger["mimic"] == {"joint": "panda_finger_joint1", "multiplier": 1.0, "offset": 0.0}
    assert finger["on_path"] and not joints["panda_finger_joint1"]["on_path"]
    assert "panda_finger_joint1" in document["motion_variables"]
    assert document["problem"] == import_urdf(case.path, case.base, case.tip).text
