"""Users' URDF files (SPEC §5, §8): read by Pinocchio as they come, bad files refused by name.

* Accepted as they come: transmissions, gazebo and unknown tags, package:// meshes that do not
  exist, continuous joints (one angle), fixed joints inside the chain, a link and a joint of one
  name; the oracle is the same robot written without them, or Pinocchio's own model of the file.
* Refused, one line naming the field and the element (``system.arms[0].urdf: link 'l2': …``),
  through the scenario loader and the command line (exit 2, nothing written, no C++ noise).
* Mangled URDF texts and bytes (hypothesis): a valid arm, or :class:`UrdfError` naming the field.
* Stock third-party files (example-robot-data): they load unchanged, and forward kinematics and
  the mass matrix equal those of Pinocchio's ``buildModelFromUrdf`` of the same file.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest
from helpers import robots_dir
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pin = pytest.importorskip("pinocchio")

from coopmanip.cli import main  # noqa: E402
from coopmanip.experiments.build import nominal_system  # noqa: E402
from coopmanip.experiments.scenario import ScenarioError, load_scenario  # noqa: E402
from coopmanip.model import urdf as urdf_module  # noqa: E402
from coopmanip.model.urdf import (  # noqa: E402
    MAX_URDF_BYTES,
    MAX_URDF_LINKS,
    UrdfArm,
    UrdfError,
    arm_record,
    read_urdf,
)

GRAVITY = (0.0, 0.0, -9.81)
INERTIA = 'ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.04"'
LIMIT = '<limit lower="-3" upper="3" effort="20" velocity="2"/>'


def link(name: str, mass: str = "1.5", inertia: str = INERTIA, extra: str = "") -> str:
    return (f'<link name="{name}"><inertial><origin xyz="0.05 0.01 0.1" rpy="0 0 0"/><mass value="{mass}"/>'
            f'<inertia {inertia}/></inertial>{extra}</link>')


def joint(name: str, parent: str, child: str, kind: str = "revolute", xyz: str = "0 0 0.2", rpy: str = "0 0 0",
          axis: str = "0 1 0", extra: str = "") -> str:
    limit = LIMIT if kind in ("revolute", "prismatic") else ""
    body = f'<axis xyz="{axis}"/>{limit}' if kind != "fixed" else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/>{body}{extra}</joint>')


def robot(*parts: str) -> str:
    return '<?xml version="1.0"?>\n<robot name="test">' + "".join(parts) + "</robot>\n"


def three_joint_arm(j2: str = "revolute", extras: str = "", mesh: str = "") -> str:
    """base → j1 (z) → l1 → j2 (y) → l2 → j3 (y) → l3 → tool_joint (fixed) → tool."""
    return robot('<link name="base"/>', link("l1", extra=mesh), link("l2", mass="2.0"), link("l3", mass="0.7"),
                 '<link name="tool"/>',
                 joint("j1", "base", "l1", axis="0 0 1", xyz="0 0 0.1"),
                 joint("j2", "l1", "l2", kind=j2, xyz="0 0.1 0.3", rpy="0.2 0 0"),
                 joint("j3", "l2", "l3", xyz="0.4 0 0"),
                 joint("tool_joint", "l3", "tool", kind="fixed", xyz="0.1 0 0.05"),
                 extras)


TRANSMISSIONS = "".join(
    f'<transmission name="t{k}"><type>transmission_interface/SimpleTransmission</type>'
    f'<joint name="j{k}"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>'
    f'<actuator name="m{k}"><mechanicalReduction>1</mechanicalReduction></actuator></transmission>'
    for k in (1, 2, 3)
) + '<gazebo reference="l1"><material>Gazebo/Orange</material></gazebo><gazebo><plugin name="x" filename="y.so"/>' \
    '</gazebo><ros2_control name="r" type="system"><hardware><plugin>mock</plugin></hardware></ros2_control>' \
    '<sensor name="cam" update_rate="10"/>'
MESH = ('<visual><geometry><mesh filename="package://no_such_package/meshes/l1.dae" scale="1 1 1"/></geometry></visual>'
        '<collision><geometry><mesh filename="package://no_such_package/meshes/l1.stl"/></geometry></collision>')


def states(n: int, seed: int = 0, count: int = 3):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-2.5, 2.5, n), rng.uniform(-1, 1, n)


def assert_same_arm(a: UrdfArm, b: UrdfArm) -> None:
    """Same tip pose and the same eq. (3) terms at a few states (round-off)."""
    assert a.n == b.n
    for q, dq in states(a.n):
        np.testing.assert_allclose(a.tip_pose(q), b.tip_pose(q), atol=1e-13)
        ta, tb = a.terms(q, dq, GRAVITY), b.terms(q, dq, GRAVITY)
        for name in ("J", "Jdot", "Jdot_qdot", "M", "C", "g"):
            np.testing.assert_allclose(getattr(ta, name), getattr(tb, name), atol=1e-12, err_msg=name)


# ---------------------------------------------------------------- accepted as they come


def test_transmissions_gazebo_unknown_tags_and_missing_meshes_change_nothing():
    """The tags the dynamics do not read (and meshes that are nowhere) leave the arm as written without them."""
    plain = UrdfArm(three_joint_arm(), "tool")
    dressed = UrdfArm(three_joint_arm(extras=TRANSMISSIONS, mesh=MESH), "tool")
    assert dressed.joints == ("j1", "j2", "j3")  # the transmissions' <joint> references are not joints
    assert_same_arm(dressed, plain)


def test_joints_default_to_every_moving_joint_from_the_root_to_the_tip():
    arm = UrdfArm(three_joint_arm(), "tool")
    assert arm.joints == ("j1", "j2", "j3") and arm_record(arm)["joints"] == ["j1", "j2", "j3"]
    assert UrdfArm(three_joint_arm(), "l2").joints == ("j1", "j2")
    assert_same_arm(arm, UrdfArm(three_joint_arm(), "tool", ("j1", "j2", "j3")))


def test_a_continuous_joint_is_one_angle_equal_to_pinocchios_cos_sin_model():
    """A continuous j2: one coordinate; at angle θ the arm is Pinocchio's own model at (cos θ, sin θ), and the
    revolute arm of the same axis (limits do not enter the dynamics)."""
    text = three_joint_arm(j2="continuous")
    arm = UrdfArm(text, "tool")
    assert arm.n == 3 and arm.joints == ("j1", "j2", "j3")
    assert_same_arm(arm, UrdfArm(three_joint_arm(), "tool"))
    model = pin.buildModelFromXML(text)
    assert (model.nq, model.nv) == (4, 3)  # Pinocchio's: (cos, sin) for j2
    data = model.createData()
    tool = model.getFrameId("tool", pin.FrameType.BODY)
    for q, _ in states(3, seed=4):
        q_pin = np.array([q[0], np.cos(q[1]), np.sin(q[1]), q[2]])
        pin.framesForwardKinematics(model, data, q_pin)
        np.testing.assert_allclose(arm.tip_pose(q), data.oMf[tool].homogeneous, atol=1e-13)
        np.testing.assert_allclose(arm.terms(q, np.zeros(3), GRAVITY).M, pin.crba(model, data, q_pin), atol=1e-13)


def test_a_fixed_joint_inside_the_chain_is_its_offset():
    """base → j1 → l1 → fixed (offset a) → l1b → j2 (origin b): the arm where j2's origin is a + b."""
    a, b = np.array([0.05, -0.02, 0.15]), np.array([0.0, 0.1, 0.3])
    with_fixed = robot('<link name="base"/>', link("l1"), '<link name="l1b"/>', link("l2"),
                       joint("j1", "base", "l1", axis="0 0 1"),
                       joint("mount", "l1", "l1b", kind="fixed", xyz=" ".join(map(str, a))),
                       joint("j2", "l1b", "l2", xyz=" ".join(map(str, b))))
    folded = robot('<link name="base"/>', link("l1"), link("l2"), joint("j1", "base", "l1", axis="0 0 1"),
                   joint("j2", "l1", "l2", xyz=" ".join(map(str, a + b))))
    arm = UrdfArm(with_fixed, "l2")
    assert arm.joints == ("j1", "j2")
    assert_same_arm(arm, UrdfArm(folded, "l2"))


def test_a_tip_frame_named_like_a_joint_is_the_link():
    """Link 'tool' (fixed below l3) and the revolute joint 'tool' (into l3): tip_frame = 'tool' is the link."""
    text = three_joint_arm().replace('name="j3"', 'name="tool"')
    arm = UrdfArm(text, "tool")
    assert arm.joints == ("j1", "j2", "tool")
    q = np.array([0.3, -0.4, 0.5])
    tip_by_link = UrdfArm(three_joint_arm(), "tool")  # the same link when the names differ
    np.testing.assert_allclose(arm.tip_pose(q), tip_by_link.tip_pose(q), atol=1e-15)


def test_an_unknown_tip_frame_is_refused_with_the_candidates():
    with pytest.raises(UrdfError, match=r"tip_frame: 'tol' is not a link or joint of the URDF; did you mean 'tool'\? "
                                        r"its links are \['base', 'l1', 'l2', 'l3', 'tool'\]"):
        UrdfArm(three_joint_arm(), "tol")


def test_a_mimic_joint_on_the_chain_is_refused_by_name_and_off_the_chain_is_locked():
    mimic = '<mimic joint="j2" multiplier="1" offset="0"/>'
    text = three_joint_arm().replace(joint("j3", "l2", "l3", xyz="0.4 0 0"),
                                     joint("j3", "l2", "l3", xyz="0.4 0 0", extra=mimic))
    with pytest.raises(UrdfError, match=r"urdf: joint 'j3' on the chain to 'tool' is a mimic joint \(it follows 'j2'\)"):
        UrdfArm(text, "tool")
    assert UrdfArm(text, "l2").joints == ("j1", "j2")


def test_a_prismatic_joint_on_the_chain_is_refused_by_name():
    with pytest.raises(UrdfError, match=r"joints: 'j2' on the chain to 'tool' is prismatic"):
        UrdfArm(three_joint_arm(j2="prismatic"), "tool")


# ---------------------------------------------------------------- refused, one line naming the field

ARM = three_joint_arm()
L2 = link("l2", mass="2.0")


def _mangled(old: str, new: str, text: str = ARM) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


#: (case, the URDF text or bytes, what the one line must say after ``system.arms[0].urdf: ``)
BAD_FILES = [
    ("malformed XML", ARM[:200], "not valid XML"),
    ("an undeclared prefix", _mangled("<link ", "<a:link ", ARM), "not valid XML (unbound prefix"),
    ("not a robot", "<html><body/></html>", "Could not find the 'robot' element"),
    ("binary", b"\x7fELF\x02\x01\x01\x00" + bytes(range(256)) * 4, "is a binary file"),
    ("latin-1", ARM.replace("test", "t\u00e9st").encode("latin-1"), "is not UTF-8 text"),
    ("DTD entity", ARM.replace('<?xml version="1.0"?>', '<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY m "2.0">]>')
     .replace('<mass value="2.0"/>', '<mass value="&m;"/>'), "document type declaration (<!DOCTYPE"),
    ("billion laughs", '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa">' + "".join(
        f'<!ENTITY {chr(98 + k)} "{("&" + chr(97 + k) + ";") * 10}">' for k in range(8)) + ']><robot name="r">'
     '<link name="&i;"/></robot>', "document type declaration"),
    ("mass with a trailing space", _mangled(L2, link("l2", mass="2.0 ")), "link 'l2': the URDF parser"),
    ("mass not a number", _mangled(L2, link("l2", mass="two")), "link 'l2'"),
    ("inertia NaN", _mangled(L2, link("l2", inertia=INERTIA.replace('"0.03"', '"nan"'))), "link 'l2'"),
    ("no link name", _mangled('<link name="tool"/>', "<link/>"), "No name given for the link"),
    ("duplicated link", _mangled('<link name="tool"/>', '<link name="l2"/>'), "link 'l2'"),
    ("duplicated joint", _mangled('name="tool_joint"', 'name="j2"'), "joint 'j2'"),
    ("zero mass", _mangled(L2, link("l2", mass="0")), "link 'l2': <mass value> is 0"),
    ("negative mass", _mangled(L2, link("l2", mass="-2")), "link 'l2': <mass value> is -2"),
    ("inertia not positive definite", _mangled(L2, link("l2", inertia=INERTIA.replace('ixy="0"', 'ixy="0.05"'))),
     "link 'l2': <inertia> is not positive definite"),
    ("triangle inequality", _mangled(L2, link("l2", inertia=INERTIA.replace('izz="0.04"', 'izz="0.06"'))),
     "link 'l2': <inertia> breaks the triangle inequality"),
    ("a cycle of links", _mangled("</robot>", joint("jc", "tool", "base", kind="fixed") + "</robot>"),
     "No root link found. The robot xml is not a valid tree"),
    ("a cycle cut off the root", ARM.replace('<parent link="base"/>', '<parent link="tool"/>'),
     "links ['l1', 'l2', 'l3', 'tool'] are not connected to the root link 'base'"),
    ("a closed loop", _mangled("</robot>", joint("j4", "l1", "l3") + "</robot>"),
     "link 'l3' is the child of joints ['j3', 'j4']: a closed kinematic loop"),
    ("a cycle off the root", _mangled("</robot>", link("a") + link("b") + joint("ja", "a", "b") + joint("jb", "b", "a")
                                      + "</robot>"), "links ['a', 'b'] are not connected to the root link 'base'"),
    ("joint into its own parent", _mangled("</robot>", joint("j4", "l3", "l3") + "</robot>"),
     "joint 'j4' has link 'l3' as both parent and child"),
    ("zero axis", _mangled('axis xyz="0 1 0"', 'axis xyz="0 0 0"'), "joint 'j2': its <axis xyz> is not a direction"),
    ("limits swapped", _mangled(LIMIT, LIMIT.replace('lower="-3" upper="3"', 'lower="3" upper="-3"')),
     "joint 'j1': <limit lower> 3 is above upper -3"),
    ("negative effort", _mangled(LIMIT, LIMIT.replace('effort="20"', 'effort="-20"')),
     "joint 'j1': <limit effort> is -20"),
]


def _scenario(tmp_path: Path, urdf: str, extra: str = 'tip_frame = "tool"') -> Path:
    """A two-arm scenario (the bundled ur5e-full-game) whose first arm is the URDF file ``urdf``."""
    text = (Path(__file__).parents[1] / "src/coopmanip/scenarios/ur5e-full-game.toml").read_text(encoding="utf-8")
    line = next(ln for ln in text.splitlines() if ln.startswith('urdf = "ur5e"'))
    path = tmp_path / "case.toml"
    path.write_text(text.replace(line, f'urdf = "{urdf}"\n{extra}', 1), encoding="utf-8")
    return path


def _write(tmp_path: Path, content) -> Path:
    path = tmp_path / "arm.urdf"
    (path.write_bytes if isinstance(content, bytes) else lambda c: path.write_text(c, encoding="utf-8"))(content)
    return path


def _one_line(err: ScenarioError) -> str:
    lines = str(err).splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize("case, content, expected", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_urdf_files_are_one_line_naming_the_field(tmp_path, capfd, case, content, expected):
    """Through the scenario loader: one line ``system.arms[0].urdf: …`` naming the element; the C++ parser's
    own error lines never reach stderr."""
    _write(tmp_path, content)
    with pytest.raises(ScenarioError) as err:
        load_scenario(_scenario(tmp_path, "arm.urdf"))
    line = _one_line(err.value)
    assert "system.arms[0].urdf: " in line and expected in line, line
    assert "Traceback" not in line and "coopmanip bug" not in line
    assert capfd.readouterr().err == ""


def test_the_good_file_of_those_cases_loads(tmp_path):
    """The oracle of the table: unmangled, the same scenario loads, joints from the chain."""
    _write(tmp_path, ARM)
    scenario = load_scenario(_scenario(tmp_path, "arm.urdf"))
    assert scenario.system.arms[0].joints == ["j1", "j2", "j3"]


def test_a_huge_file_is_refused_before_it_is_read(tmp_path, monkeypatch):
    """A 1 GiB (sparse) file: refused from its size, with nothing read (``open`` is never called)."""
    path = tmp_path / "arm.urdf"
    with open(path, "wb") as f:
        f.truncate(2**30)

    def no_open(*args, **kwargs):
        raise AssertionError("the file was opened")

    monkeypatch.setattr(urdf_module, "open", no_open, raising=False)
    with pytest.raises(UrdfError, match=r"urdf: '.*arm.urdf' is 1024.0 MiB, over the 2 MiB limit for a URDF"):
        read_urdf(path)
    with pytest.raises(ScenarioError, match=r"system.arms\[0\].urdf: .* over the 2 MiB limit"):
        load_scenario(_scenario(tmp_path, "arm.urdf"))


def test_a_10_mb_urdf_and_too_many_links_are_refused(tmp_path):
    """A valid URDF padded to 10 MB (the size limit), and one of MAX_URDF_LINKS + 1 links in 0.2 MB (the link
    limit: Pinocchio's parser is quadratic in the links)."""
    padded = ARM.replace("</robot>", "<!--" + "x" * (10 * 2**20) + "--></robot>")
    with pytest.raises(UrdfError, match=r"over the 2 MiB limit"):
        read_urdf(_write(tmp_path, padded))
    with pytest.raises(UrdfError, match=r"over the 2 MiB limit"):
        UrdfArm(padded, "tool")
    many = ARM.replace("</robot>", "".join(f'<link name="x{k}"/>' for k in range(MAX_URDF_LINKS)) + "</robot>")
    assert len(many) < MAX_URDF_BYTES
    with pytest.raises(UrdfError, match=rf"urdf: more than {MAX_URDF_LINKS} links"):
        UrdfArm(many, "tool")


def test_missing_files_links_and_loops(tmp_path):
    with pytest.raises(ScenarioError, match=r"system.arms\[0\].urdf: no such file .*relative to the scenario file"):
        load_scenario(_scenario(tmp_path, "nope.urdf"))
    loop = tmp_path / "loop.urdf"
    os.symlink(tmp_path / "loop2.urdf", loop)
    os.symlink(loop, tmp_path / "loop2.urdf")
    with pytest.raises(ScenarioError, match=r"system.arms\[0\].urdf: '.*loop.urdf' is a loop of symbolic links"):
        load_scenario(_scenario(tmp_path, "loop.urdf"))
    os.mkdir(tmp_path / "folder.urdf")
    with pytest.raises(ScenarioError, match=r"system.arms\[0\].urdf: '.*folder.urdf' is not a regular file"):
        load_scenario(_scenario(tmp_path, "folder.urdf"))
    os.mkfifo(tmp_path / "pipe.urdf")  # opening it would wait for a writer: refused from stat, never opened
    with pytest.raises(ScenarioError, match=r"system.arms\[0\].urdf: '.*pipe.urdf' is not a regular file"):
        load_scenario(_scenario(tmp_path, "pipe.urdf"))
    with pytest.raises(UrdfError, match=r"urdf: '/dev/zero' is not a regular file"):
        read_urdf("/dev/zero")
    os.symlink(tmp_path / "gone.urdf", tmp_path / "dangling.urdf")
    with pytest.raises(ScenarioError, match=r"system.arms\[0\].urdf: no such file '.*dangling.urdf'"):
        load_scenario(_scenario(tmp_path, "dangling.urdf"))


def test_an_unknown_tip_frame_in_a_scenario_names_the_field(tmp_path):
    _write(tmp_path, ARM)
    with pytest.raises(ScenarioError, match=r"system.arms\[0\].tip_frame: 'tol' is not a link or joint"):
        load_scenario(_scenario(tmp_path, "arm.urdf", 'tip_frame = "tol"'))


@pytest.mark.parametrize("case", ["malformed XML", "binary", "mass with a trailing space", "a cycle of links",
                                  "DTD entity"])
def test_bad_urdf_files_through_the_command_line(tmp_path, capfd, case):
    """``coopmanip run``: exit 2, one line on stderr, nothing written, the parser's noise captured."""
    content = next(c for name, c, _ in BAD_FILES if name == case)
    _write(tmp_path, content)
    path = _scenario(tmp_path, "arm.urdf")
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "-q"]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("coopmanip: error: ") and "system.arms[0].urdf: " in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("case", ["a cycle cut off the root", "a closed loop", "a cycle off the root"])
def test_a_campaign_on_links_that_are_not_a_tree_is_refused_at_once(tmp_path, capfd, case):
    """``coopmanip campaign`` (a cycle of links once made one hang): exit 2, one line, nothing written."""
    _write(tmp_path, next(c for name, c, _ in BAD_FILES if name == case))
    path = _scenario(tmp_path, "arm.urdf")
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["campaign", str(path), "--samples", "2", "--scheduler", "inline", "--out", str(tmp_path / "out"),
                 "-q"]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "system.arms[0].urdf: " in err[0] and "tree" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_bundled_robot_with_another_tip_takes_that_chain(tmp_path):
    """``urdf = "ur5e"``, ``tip_frame = "forearm_link"``, no joints: the three joints up to it (then refused by the
    at-least-six-joint rule of spatial systems, one line naming the field)."""
    path = _scenario(tmp_path, "ur5e", 'tip_frame = "forearm_link"')
    scenario = load_scenario(path)
    assert scenario.system.arms[0].joints == ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"]
    with pytest.raises(ScenarioError, match=r"system.arms\[0\].joints: 3 joints .*at least six"):
        nominal_system(scenario)


def test_a_seven_joint_arm_is_taken_as_redundant_and_a_five_joint_one_refused(tmp_path):
    """Seven joints to the tip: a redundant arm (its self-motion in the plant's state), built; five joints:
    one line naming the field and the rule (at least six joints: J_i of full row rank)."""
    parts = ['<link name="base"/>'] + [link(f"l{k}") for k in range(1, 8)]
    parts += [joint(f"j{k}", "base" if k == 1 else f"l{k - 1}", f"l{k}", axis="0 0 1" if k % 2 else "0 1 0")
              for k in range(1, 8)]
    _write(tmp_path, robot(*parts))
    scenario = load_scenario(_scenario(tmp_path, "arm.urdf", 'tip_frame = "l7"'))
    assert scenario.system.arms[0].joints == [f"j{k}" for k in range(1, 8)]
    scenario = load_scenario(_scenario(tmp_path, "arm.urdf", 'tip_frame = "l5"'))
    with pytest.raises(ScenarioError, match=r"system.arms\[0\].joints: 5 joints .*at least six"):
        nominal_system(scenario)


# ---------------------------------------------------------------- mangled URDFs (property tests)

_NUMBER = re.compile(r'(?P<key>\b(?:value|ixx|ixy|ixz|iyy|iyz|izz|xyz|rpy|lower|upper|effort|velocity))="(?P<v>[^"]*)"')
_SITES = list(_NUMBER.finditer(ARM))
BAD_NUMBERS = ["nan", "NaN", "inf", "-inf", "1e400", "-1", "-0.5", "0", "", "x", "1 2", " 1", "1 ", "0x10", "1e-320",
               "1,5", "--1", "1 2 3 4", "nan nan nan", "0 0 0", "1e308 1e308 1e308", "-1 -1 -1", "0 0 1e-300"]


def _accepted_or_refused(text: str) -> None:
    """A valid arm (finite terms, M symmetric positive definite), or :class:`UrdfError` of one line naming a field."""
    try:
        arm = UrdfArm(text, "tool")
    except UrdfError as err:
        message = str(err)
        assert "\n" not in message and re.match(r"(urdf|tip_frame|joints): ", message), message
        return
    q = np.full(arm.n, 0.3)
    terms = arm.terms(q, np.full(arm.n, 0.2), GRAVITY)
    for name in ("J", "Jdot", "Jdot_qdot", "M", "C", "g"):
        assert np.all(np.isfinite(getattr(terms, name))), name
    np.testing.assert_allclose(terms.M, terms.M.T, atol=1e-12)
    assert np.linalg.eigvalsh(terms.M)[0] > 0


@settings(max_examples=150, deadline=None)
@given(site=st.sampled_from(_SITES), value=st.sampled_from(BAD_NUMBERS) | st.text(max_size=8))
def test_bad_numbers_in_any_attribute_are_refused_or_harmless(site, value):
    if "<" in value or "&" in value or '"' in value:
        value = value.replace("<", "").replace("&", "").replace('"', "")
    text = ARM[: site.start("v")] + value + ARM[site.end("v"):]
    _accepted_or_refused(text)


@settings(max_examples=100, deadline=None)
@given(site=st.sampled_from(_SITES))
def test_a_removed_attribute_is_refused_or_harmless(site):
    _accepted_or_refused(ARM[: site.start()] + ARM[site.end():])


@settings(max_examples=100, deadline=None)
@given(cut=st.integers(0, len(ARM)))
def test_a_truncated_urdf_is_refused_or_harmless(cut):
    _accepted_or_refused(ARM[:cut] if cut else " ")


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(at=st.integers(0, len(ARM)), garbage=st.binary(min_size=1, max_size=40), replace=st.booleans())
def test_byte_garbage_in_a_file_is_refused_or_harmless(tmp_path, at, garbage, replace):
    data = ARM.encode()
    data = data[:at] + garbage + data[at + (len(garbage) if replace else 0):]
    path = tmp_path / "arm.urdf"
    path.write_bytes(data)
    try:
        text = read_urdf(path)
    except UrdfError as err:
        assert str(err).startswith("urdf: ") and "\n" not in str(err)
        return
    _accepted_or_refused(text)


@settings(max_examples=60, deadline=None)
@given(element=st.sampled_from(["mass", "inertia", "origin", "axis", "limit", "parent", "child", "inertial"]),
       k=st.integers(0, 5))
def test_a_removed_element_is_refused_or_harmless(element, k):
    found = list(re.finditer(rf"<{element}\b[^>]*/>|<{element}\b[^>]*>.*?</{element}>", ARM))
    if not found:
        return
    m = found[k % len(found)]
    _accepted_or_refused(ARM[: m.start()] + ARM[m.end():])


# ---------------------------------------------------------------- stock third-party URDFs



#: (file, tip frame, number of joints of the chain, what the file has that the tests claim)
STOCK = [
    ("ur_description/urdf/ur5_robot.urdf", "tool0", 6, ("<transmission", "<gazebo", "package://")),
    ("ur_description/urdf/ur10_robot.urdf", "ee_link", 6, ("<transmission", "<gazebo", "package://")),
    ("ur_description/urdf/ur3_robot.urdf", "tool0", 6, ("<transmission", "package://")),
    ("panda_description/urdf/panda.urdf", "panda_link8", 7, ("package://",)),
    ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", 6, ('type="continuous"', "<transmission")),
    ("z1_description/urdf/z1.urdf", "link06", 6, ("package://",)),
]


@pytest.mark.parametrize("name, tip, n, has", STOCK, ids=[s[0].split("/")[-1] for s in STOCK])
def test_stock_urdfs_load_as_they_come_and_agree_with_pinocchio(name, tip, n, has):
    """The arm from the file unchanged equals Pinocchio's ``buildModelFromUrdf`` of it (every joint off the chain
    at its neutral value, continuous joints at (cos θ, sin θ)): tip pose and mass matrix, at random angles."""
    path = robots_dir() / name
    text = path.read_text(encoding="utf-8")
    for feature in has:
        assert feature in text, feature
    arm = UrdfArm.from_file(path, tip)
    assert arm.n == n and arm.urdf == text
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    frame = model.getFrameId(tip, pin.FrameType.BODY)
    chain = [model.getJointId(j) for j in arm.joints]
    rng = np.random.default_rng(7)
    for _ in range(3):
        theta = rng.uniform(-1.5, 1.5, n)
        q = pin.neutral(model)
        for j, a in zip(chain, theta):
            jm = model.joints[j]
            q[jm.idx_q: jm.idx_q + jm.nq] = (np.cos(a), np.sin(a)) if jm.nq == 2 else a
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(arm.tip_pose(theta), data.oMf[frame].homogeneous, atol=1e-12)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        v = [model.joints[j].idx_v for j in chain]
        np.testing.assert_allclose(arm.terms(theta, np.zeros(n), GRAVITY).M, M[np.ix_(v, v)], atol=1e-12)


def test_a_stock_urdf_in_a_scenario_needs_no_joints(tmp_path):
    """UR5 of example-robot-data with its transmissions, gazebo tags and package:// meshes, joints left out."""
    path = robots_dir() / "ur_description/urdf/ur5_robot.urdf"
    scenario = load_scenario(_scenario(tmp_path, str(path), 'tip_frame = "tool0"'))
    arm = scenario.system.arms[0]
    assert arm.joints == ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                          "wrist_2_joint", "wrist_3_joint"]
    system = nominal_system(scenario)
    assert system.arms[0].joints == tuple(arm.joints) and system.n_q == 12


# ---------------------------------------------------------------- a run with continuous joints


def _ur5e_as_shipped_elsewhere() -> str:
    """The bundled UR5e with wrist 1 and wrist 3 continuous, transmissions, a gazebo tag and missing meshes."""
    from coopmanip.robots import bundled_urdf

    text = bundled_urdf("ur5e")
    for name in ("wrist_1_joint", "wrist_3_joint"):
        start = text.index(f'<joint name="{name}" type="revolute">')
        limit = text.index("<limit ", start)
        end = text.index("/>", limit) + 2
        text = (text[:start] + text[start:limit].replace('type="revolute"', 'type="continuous"')
                + '<limit effort="28" velocity="3.141592653589793"/>' + text[end:])
    extras = "".join(f'<transmission name="t_{j}"><type>transmission_interface/SimpleTransmission</type><joint '
                     f'name="{j}"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>'
                     f'</joint><actuator name="m_{j}"/></transmission>'
                     for j in ("shoulder_pan_joint", "wrist_1_joint", "wrist_3_joint"))
    extras += '<gazebo reference="tool0"><material>Gazebo/Grey</material></gazebo>'
    text = text.replace('<link name="wrist_3_link">', '<link name="wrist_3_link"><visual><geometry><mesh '
                        'filename="package://ur_description/meshes/ur5e/visual/wrist3.dae"/></geometry></visual>', 1)
    return text.replace("</robot>", extras + "</robot>")


def test_a_run_with_continuous_joints_is_the_run_with_revolute_ones(tmp_path):
    """Two UR5e from a file whose wrists 1 and 3 are continuous (with transmissions, a gazebo tag and a missing
    mesh), joints left out: one angle per joint in the scenario, model.json and the trajectory, and the same
    run as the bundled (revolute) UR5e to round-off (position limits do not enter the dynamics)."""
    import json

    from coopmanip.experiments import run_scenario
    from coopmanip.io.results import write_run
    from coopmanip.model.ur5e import UR5E_HOME, UR5E_JOINTS

    text = _ur5e_as_shipped_elsewhere()
    assert text.count('type="continuous"') == 2
    (tmp_path / "ur5e-c.urdf").write_text(text, encoding="utf-8")
    case = (Path(__file__).parents[1] / "src/coopmanip/scenarios/ur5e-full-game.toml").read_text(encoding="utf-8")
    home = f"q_home = {[float(np.degrees(a)) for a in UR5E_HOME]}"
    arm = f'urdf = "ur5e-c.urdf"\ntip_frame = "tool0"\n{home}'
    case = re.sub(r'^urdf = "ur5e".*$', arm, case, flags=re.M)
    path = tmp_path / "case.toml"
    path.write_text(case, encoding="utf-8")
    short = ["simulation.duration=0.01"]
    scenario = load_scenario(path, short)
    assert [a.joints for a in scenario.system.arms] == [list(UR5E_JOINTS)] * 2
    result = run_scenario(scenario)
    bundled = run_scenario(load_scenario("ur5e-full-game", short))
    assert result.arrays["q"].shape == bundled.arrays["q"].shape == (11, 12)
    for key in ("q", "dq", "tau", "x_o", "h"):
        np.testing.assert_allclose(result.arrays[key], bundled.arrays[key], rtol=1e-9, atol=1e-9, err_msg=key)
    write_run(result, tmp_path / "run", figures=False)
    model = json.loads((tmp_path / "run" / "model.json").read_text())
    assert [arm["joints"] for arm in model["plant"]["arms"]] == [list(UR5E_JOINTS)] * 2
