"""Locked joints of URDF arms (``locked = { joint = value }``, SPEC §9): the arm is the chain that remains.

* Oracle: an arm with a joint locked at a value equals the same URDF text with that joint declared
  ``fixed`` and its origin rotated by the value about the joint's axis (a prismatic joint: moved by it
  along the axis), the edit made here with scipy's rotations, not Pinocchio's: tip pose, M, C q̇ + g, J,
  J̇ and J̇ q̇ at random states to 1e-12, through Pinocchio (``UrdfArm.terms``) and through the compiled
  rigid-body kernels (``pack_arm``), for every joint of a Franka Panda (hypothesis: joint, angle within
  its limits, base pose), and for a prismatic and a continuous joint on an unaligned axis.
* A Panda with one joint locked is a six-joint arm the spatial path runs: a short ``coopmanip run``
  whose ``model.json`` records the lock (rad) and whose arms ``coopmanip view`` draws at it.
* Bad locks through the command line: one line naming ``system.arms[1].locked.NAME``, exit 2, nothing
  written; ``coopmanip init --lock JOINT=DEG`` writes the lock into every arm (its scenario for a joint
  locked at 0 is the one for the URDF with that joint fixed), and refuses a bad lock naming ``--lock``.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from helpers import cli, one_error_line, robots_dir
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

pytest.importorskip("pinocchio")

from coopmanip.experiments.scenario import load_scenario  # noqa: E402
from coopmanip.model.chain_pack import pack_arm  # noqa: E402
from coopmanip.model.rigid_body import arm_terms, chain_work, forward_kinematics  # noqa: E402
from coopmanip.model.urdf import UrdfArm, UrdfError, arm_record  # noqa: E402

GRAVITY = (0.0, 0.0, -9.81)
PANDA = "panda_description/urdf/panda.urdf"
PANDA_JOINTS = tuple(f"panda_joint{k}" for k in range(1, 8))
#: Panda's position limits (rad), panda.urdf of example-robot-data.
PANDA_LIMITS = {"panda_joint1": (-2.8973, 2.8973), "panda_joint2": (-1.7628, 1.7628),
                "panda_joint3": (-2.8973, 2.8973), "panda_joint4": (-3.0718, -0.0698),
                "panda_joint5": (-2.8973, 2.8973), "panda_joint6": (-0.0175, 3.7525),
                "panda_joint7": (-2.8973, 2.8973)}


def _numbers(text: str | None, default: str) -> np.ndarray:
    return np.array([float(v) for v in (text or default).split()])


def fixed_at(text: str, name: str, value: float) -> str:
    """The URDF ``text`` with joint ``name`` declared fixed where the lock holds it: its origin rotated by
    ``value`` (deg) about its axis (revolute, continuous) or moved by ``value`` (m) along it (prismatic)."""
    root = ET.fromstring(text)
    element = next(j for j in root.findall("joint") if j.get("name") == name)
    origin = element.find("origin")
    if origin is None:
        origin = ET.SubElement(element, "origin")
    xyz, rpy = _numbers(origin.get("xyz"), "0 0 0"), _numbers(origin.get("rpy"), "0 0 0")
    axis_element = element.find("axis")
    axis = _numbers(axis_element.get("xyz") if axis_element is not None else None, "1 0 0")
    axis = axis / np.linalg.norm(axis)
    R = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll), fixed axes
    if element.get("type") in ("revolute", "continuous"):
        R = R @ Rotation.from_rotvec(math.radians(value) * axis).as_matrix()
    else:
        xyz = xyz + R @ axis * value
    origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
    origin.set("rpy", " ".join(repr(float(v)) for v in Rotation.from_matrix(R).as_euler("xyz")))
    for tag in ("axis", "limit", "dynamics", "safety_controller", "calibration"):
        for child in element.findall(tag):
            element.remove(child)
    element.set("type", "fixed")
    return ET.tostring(root, encoding="unicode")


def assert_same_arm(a: UrdfArm, b: UrdfArm, seed: int = 0) -> None:
    """The same joints and limits; tip pose and eq. (3) terms equal at random states (1e-12: round-off of
    chains of a few products of O(1) numbers), through Pinocchio and through the compiled kernels."""
    assert a.joints == b.joints and a.n == b.n
    for ours, theirs in ((a.effort_limit, b.effort_limit), (a.velocity_limit, b.velocity_limit),
                         *zip(a.position_limits, b.position_limits)):
        np.testing.assert_array_equal(ours, theirs)
    n, rng = a.n, np.random.default_rng(seed)
    chains, work = (pack_arm(a), pack_arm(b)), chain_work(n)
    close = lambda x, y, what: np.testing.assert_allclose(x, y, rtol=0, atol=1e-12, err_msg=what)  # noqa: E731
    for _ in range(3):
        q, dq = rng.uniform(-2.5, 2.5, n), rng.uniform(-1.5, 1.5, n)
        close(a.tip_pose(q), b.tip_pose(q), "tip pose")
        ta, tb = a.terms(q, dq, GRAVITY), b.terms(q, dq, GRAVITY)
        for name in ("J", "Jdot", "Jdot_qdot", "M", "C", "g"):
            close(getattr(ta, name), getattr(tb, name), name)
        compiled = []
        for chain in chains:
            out = (np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros((6, n)), np.zeros(6))
            arm_terms(chain, q, dq, np.array(GRAVITY), work, *out)
            forward_kinematics(chain, q, work)
            compiled.append(out + (work.tip_R.copy(), work.tip_p.copy()))
        names = ("M", "C q̇ + g", "g", "J", "J̇ q̇", "tip R", "tip p")
        for name, x, y in zip(names, *compiled):
            close(x, y, f"compiled {name}")
        close(compiled[0][0], ta.M, "compiled M against Pinocchio's")
        close(compiled[0][1], ta.C @ dq + ta.g, "compiled C q̇ + g against Pinocchio's")


@pytest.fixture(scope="module")
def panda() -> str:
    return (robots_dir() / PANDA).read_text(encoding="utf-8")


# ---------------------------------------------------------------- the oracle


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(k=st.integers(0, 6), fraction=st.floats(0, 1), base=st.lists(st.floats(-1, 1), min_size=6, max_size=6))
def test_a_locked_panda_joint_is_that_joint_made_fixed(panda, k, fraction, base):
    """Any of the seven joints, any angle within its limits, any base pose (the base folds into the first
    joint that still moves, also when the root joint is locked)."""
    name = PANDA_JOINTS[k]
    lower, upper = PANDA_LIMITS[name]
    degrees = math.degrees(lower + fraction * (upper - lower))
    locked = UrdfArm(panda, "panda_link8", base=tuple(base), locked={name: degrees})
    oracle = UrdfArm(fixed_at(panda, name, degrees), "panda_link8", base=tuple(base))
    assert locked.n == 6 and name not in locked.joints
    assert locked.locked == ((name, degrees),) and locked.locked_coordinates == {name: pytest.approx(
        math.radians(degrees), abs=1e-15)}
    assert_same_arm(locked, oracle)


def test_two_locks_and_the_tip_on_a_locked_joint(panda):
    """Joints 3 and 7 locked (two locks, kept root first whatever their order): the five that remain; the
    tip frame a link carried by the last joint, itself locked."""
    locks = {"panda_joint7": -30.0, "panda_joint3": 20.0}
    locked = UrdfArm(panda, "panda_link7", locked=locks)
    oracle = UrdfArm(fixed_at(fixed_at(panda, "panda_joint3", 20.0), "panda_joint7", -30.0), "panda_link7")
    assert locked.joints == ("panda_joint1", "panda_joint2", "panda_joint4", "panda_joint5", "panda_joint6")
    assert locked.locked == (("panda_joint3", 20.0), ("panda_joint7", -30.0))
    assert_same_arm(locked, oracle)


def test_a_tip_frame_on_the_locked_joint_itself_and_a_pickled_arm(panda):
    """``tip_frame`` naming the locked joint (its frame becomes a fixed joint's, as in the oracle); a locked arm
    pickled (campaign workers) and unpickled is the same arm."""
    import pickle

    locked = UrdfArm(panda, "panda_joint7", locked={"panda_joint7": 40.0})
    assert_same_arm(locked, UrdfArm(fixed_at(panda, "panda_joint7", 40.0), "panda_joint7"))
    copy = pickle.loads(pickle.dumps(locked))
    assert copy == locked and copy.locked_coordinates == locked.locked_coordinates
    assert_same_arm(copy, locked)


#: base → j1 (z) → l1 → slide (prismatic, unaligned) → l2 → spin (continuous, unaligned) → l3 → j2 (y) → l4
#: → j3 (x) → tool.
_LINK = ('<link name="{}"><inertial><origin xyz="0.05 0.01 0.1" rpy="0.1 0 0"/><mass value="{}"/><inertia ixx="0.02" '
         'ixy="0.001" ixz="0" iyy="0.03" iyz="0" izz="0.04"/></inertial></link>')
_JOINT = ('<joint name="{}" type="{}"><parent link="{}"/><child link="{}"/><origin xyz="{}" rpy="{}"/>'
          '<axis xyz="{}"/>{}</joint>')
SYNTHETIC = ('<?xml version="1.0"?>\n<robot name="slider">' + '<link name="base"/>'
             + "".join(_LINK.format(f"l{k}", 1.0 + 0.3 * k) for k in range(1, 6)) + '<link name="tool"/>'
             + _JOINT.format("j1", "revolute", "base", "l1", "0 0 0.1", "0 0 0", "0 0 1",
                             '<limit lower="-3" upper="3" effort="20" velocity="2"/>')
             + _JOINT.format("slide", "prismatic", "l1", "l2", "0 0.1 0.3", "0.2 0 0", "0.6 0 0.8",
                             '<limit lower="-0.1" upper="0.25" effort="50" velocity="1"/>')
             + _JOINT.format("spin", "continuous", "l2", "l3", "0.3 0 0", "0 0.3 0", "0 0.6 0.8",
                             '<limit effort="20" velocity="2"/>')
             + _JOINT.format("j2", "revolute", "l3", "l4", "0 0 0.3", "0 0 0.4", "0 1 0",
                             '<limit lower="-3" upper="3" effort="20" velocity="2"/>')
             + _JOINT.format("j3", "revolute", "l4", "l5", "0.2 0 0", "0 0 0", "1 0 0",
                             '<limit lower="-3" upper="3" effort="20" velocity="2"/>')
             + '<joint name="tool_joint" type="fixed"><parent link="l5"/><child link="tool"/>'
               '<origin xyz="0.1 0 0.05"/></joint></robot>\n')


@pytest.mark.parametrize("locks", [{"slide": 0.17}, {"slide": -0.08, "spin": 250.0}, {"slide": 0.0, "spin": -75.0}],
                         ids=["prismatic (m)", "and continuous (deg, beyond 180)", "and continuous, negative"])
def test_prismatic_and_continuous_joints_lock_on_unaligned_axes(locks):
    """A prismatic joint locks at a position in metres (within its limits; locked, it leaves a revolute
    chain, which the cooperative model needs), a continuous one at any angle in degrees; unaligned axes."""
    locked = UrdfArm(SYNTHETIC, "tool", locked=locks)
    text = SYNTHETIC
    for name, value in locks.items():
        text = fixed_at(text, name, value)
    oracle = UrdfArm(text, "tool")
    assert set(locked.joints).isdisjoint(locks) and locked.n == 5 - len(locks)
    assert_same_arm(locked, oracle)
    expected = {k: v if k == "slide" else math.remainder(math.radians(v), 2 * math.pi) for k, v in locks.items()}
    assert arm_record(locked)["locked"] == pytest.approx(expected, abs=1e-14)


def test_the_per_joint_values_are_those_of_the_joints_that_move(panda):
    """Friction, passive flags and q_home: one per joint that still moves; a full-chain q_home is refused."""
    arm = UrdfArm(panda, "panda_link8", locked={"panda_joint3": 0.0}, viscous=(1, 2, 3, 4, 5, 6),
                  passive=(True, False, False, False, False, False), q_home=(0, 0, -1, 0, 1, 0))
    assert arm.viscous == (1, 2, 3, 4, 5, 6) and arm.passive[0] and arm.q_home[2] == -1
    with pytest.raises(UrdfError, match=r"^q_home: expected 6 values, got 7"):
        UrdfArm(panda, "panda_link8", locked={"panda_joint3": 0.0}, q_home=(0,) * 7)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(k=st.integers(0, 6), value=st.floats(-400, 400))
def test_a_lock_within_the_limits_is_taken_and_outside_refused_naming_them(panda, k, value):
    name = PANDA_JOINTS[k]
    lower, upper = np.degrees(PANDA_LIMITS[name])
    if lower - 1e-6 <= value <= upper + 1e-6:  # (the limits' rounding margin)
        return
    with pytest.raises(UrdfError) as err:
        UrdfArm(panda, "panda_link8", locked={name: value})
    assert str(err.value).startswith(f"locked.{name}: {value:g}° is outside the joint's limits "
                                     f"[{lower:.6g}°, {upper:.6g}°]"), err.value


# ---------------------------------------------------------------- scenarios and the command line

SCENARIO = """\
name = "panda-locked"
description = "Two Franka Panda arms, joint 3 locked, carry a box"
seed = 0

[system]
underactuated = false

[[system.arms]]
urdf = "{urdf}"
tip_frame = "panda_link8"
locked = {{ panda_joint3 = 10.0 }}
base = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

[[system.arms]]
urdf = "{urdf}"
tip_frame = "{tip}"
{arm2}
base = [1.1, 0.0, 0.0, 0.0, 0.0, 180.0]

[system.object]
mass = 1.0
size = [0.2, 0.2, 0.15]
grasps = [                   # panda_link8 pointing down (yaw -45 deg at the flange, the Panda's ready pose)
    [-0.1, 0.0, 0.0, 180.0, 0.0, -45.0],
    [0.1, 0.0, 0.0, 180.0, 0.0, 135.0],
]

[task]
waypoints = [
    [0.55, 0.00, 0.40, 0.0, 0.0, 0.0],
    [0.57, 0.03, 0.43, 2.0, -2.0, 4.0],
    [0.58, 0.04, 0.41, 3.0, -3.0, 6.0],
]
times = [0.0, 2.5, 5.0]
timing = "through"
duration = 5.0

[controller]
kind = "game"
gamma = 4.0
error_poles = [10.0, 50.0]
"""


def _scenario(tmp_path: Path, arm2: str = "locked = { panda_joint3 = 10.0 }", tip: str = "panda_link8") -> Path:
    path = tmp_path / "panda.toml"
    urdf = str(robots_dir() / PANDA).replace("\\", "\\\\")
    path.write_text(SCENARIO.format(urdf=urdf, tip=tip, arm2=arm2), encoding="utf-8")
    return path


@pytest.mark.slow
def test_a_panda_pair_with_a_locked_joint_runs_and_model_json_records_the_lock(tmp_path):
    """Two seven-joint Pandas, joint 3 locked at 10°, on the spatial path (start chosen, synthesis, plant on the
    compiled kernels): ``model.json`` records the lock in radians for the plant and the nominal model, and the
    view's forward kinematics of those records (Pinocchio, the URDF text, the lock) puts each tip where the arm
    has it."""
    from test_spatial_scenarios import check_spatial_run_directory

    from coopmanip.io.animation import ArmChain

    out = tmp_path / "run"
    code, _, err = cli(["run", _scenario(tmp_path), "--out", out, "--no-figures", "-q",
                        "--set", "simulation.duration=0.02"])
    assert code == 0, err
    model = json.loads((out / "model.json").read_text())
    q = np.load(out / "trajectory.npz")["q"]
    assert q.shape[1] == 12 and np.all(np.isfinite(q))
    for part in ("plant", "nominal"):
        for record in model[part]["arms"]:
            assert record["locked"] == {"panda_joint3": pytest.approx(math.radians(10.0), abs=1e-15)}
            assert record["joints"] == ["panda_joint1", "panda_joint2", "panda_joint4", "panda_joint5",
                                        "panda_joint6", "panda_joint7"]
    for i, record in enumerate(model["plant"]["arms"]):
        arm = UrdfArm(record["urdf"], record["tip_frame"], base=tuple(record["base"]),
                      locked={"panda_joint3": 10.0})
        q_i = q[-1, 6 * i: 6 * i + 6]
        np.testing.assert_allclose(ArmChain(record).points(q_i)[-1], arm.tip_pose(q_i)[:3, 3], rtol=0, atol=1e-12)
    # the directory checked with numpy, json and Pinocchio alone, the lock read from model.json: the tips are
    # at the grasps (the tolerance of that check's own test; a lock ignored would put them centimetres off)
    assert check_spatial_run_directory(out)["closure"] < 1e-10


def test_the_chosen_start_follows_the_lock(tmp_path):
    """The build's automatic start (no q_home) is remembered per arm; the lock's value is part of what it is
    remembered by: the same scenario with joint 3 locked at 10° and then at 25° starts each arm with its tip on
    its grasp at the task's start pose."""
    from coopmanip.experiments.build import nominal_system
    from coopmanip.model.objects import rotation_rpy

    path = _scenario(tmp_path)
    for degrees in (10.0, 25.0):
        lock = f"{{panda_joint3 = {degrees}}}"
        scenario = load_scenario(path, [f"system.arms[0].locked={lock}", f"system.arms[1].locked={lock}"])
        system = nominal_system(scenario)
        for arm, grasp in zip(system.arms, scenario.system.object.grasps):
            assert arm.locked == (("panda_joint3", degrees),)
            tip = arm.tip_pose(arm.q_home)  # the box at (0.55, 0, 0.40) unrotated: the grasp in the world
            np.testing.assert_allclose(tip[:3, 3], np.add((0.55, 0.0, 0.40), grasp[:3]), atol=1e-9)
            np.testing.assert_allclose(tip[:3, :3], rotation_rpy(np.radians(grasp[3:])), atol=1e-9)


#: (the second arm's lines, its tip frame, what the one line says after ``system.arms[1].``)
BAD = [
    ("locked = { panda_joint9 = 0.0 }", "panda_link8",
     "locked.panda_joint9: not a joint of the URDF (did you mean 'panda_joint7' or 'panda_joint6' or "
     "'panda_joint5'?); its movable joints are ['panda_joint1'"),
    ("locked = { panda_joint8 = 0.0 }", "panda_link8", "locked.panda_joint8: a fixed joint already"),
    ("locked = { panda_finger_joint1 = 0.01 }", "panda_link8",
     "locked.panda_finger_joint1: not on the chain from the URDF root to tip_frame 'panda_link8'"),
    ("locked = { panda_joint4 = 0.0 }", "panda_link8",
     "locked.panda_joint4: 0° is outside the joint's limits [-176.001°, -3.99925°]"),
    ("locked = { panda_joint1 = 170.0 }", "panda_link8",
     "locked.panda_joint1: 170° is outside the joint's limits [-166.003°, 166.003°]"),
    ("locked = { panda_joint3 = nan }", "panda_link8", "locked.panda_joint3"),
    ("locked = { panda_joint3 = inf }", "panda_link8", "locked.panda_joint3"),
    ('locked = { panda_joint3 = "ten" }', "panda_link8", "locked.panda_joint3"),
    ("locked = 10.0", "panda_link8", "locked"),
    ("locked = { panda_finger_joint2 = 0.01 }", "panda_rightfinger",
     "locked.panda_finger_joint2: a mimic joint (it follows 'panda_finger_joint1') cannot be locked"),
    ("locked = { " + ", ".join(f"panda_joint{k} = {v}" for k, v in zip(range(1, 8), (0, 0, 0, -90, 0, 90, 0)))
     + " }", "panda_link8", "locked: every moving joint of the chain to 'panda_link8' is locked"),
    ("locked = { panda_joint3 = 0.0 }\njoints = [" + ", ".join(f'"{j}"' for j in PANDA_JOINTS) + "]", "panda_link8",
     "locked.panda_joint3: the joint is also named in joints"),
    ("locked = { panda_joint3 = 0.0 }\npassive = [true, false, false, false, false, false, false]", "panda_link8",
     "passive: 7 values for 6 joints (panda_joint1, panda_joint2, panda_joint4"),
    ("locked = { panda_joint3 = 0.0 }\nq_home = [0, 0, 0, -90, 0, 90, 0]", "panda_link8",
     "q_home: 7 values for 6 joints"),
]


@pytest.mark.parametrize("arm2, tip, expected", BAD, ids=[b[2].split(":")[0] + f" [{k}]" for k, b in enumerate(BAD)])
def test_a_bad_lock_is_one_line_naming_the_field_exit_2_nothing_written(tmp_path, arm2, tip, expected):
    path = _scenario(tmp_path, arm2, tip)
    before = sorted(p.name for p in tmp_path.iterdir())
    code, out, err = cli(["run", path, "--out", tmp_path / "out", "--no-figures", "-q"])
    line = one_error_line(err)
    assert code == 2 and out == ""
    assert line.startswith(f"coopmanip: error: {path}: system.arms[1]." + expected), line
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_planar_arm_takes_no_lock(tmp_path):
    arm = ("lengths = [0.203, 0.203, 0.203]\nmasses = [0.85, 0.85, 0.625]\ncom = [0.096, 0.096, 0.077]\n"
           "inertias = [0.0075, 0.0075, 0.006]\n")
    path = tmp_path / "planar.toml"
    path.write_text(f'[controller]\nkind = "game"\n[system]\n[[system.arms]]\nbase = [0, 0, 0]\n{arm}locked = {{ j1 = 0.0 }}\n'
                    f'[[system.arms]]\nbase = [0.45, 0, 0]\n{arm}'
                    '[system.object]\nmass = 0.025\ninertia = 2.3e-5\ngrasps = [[-0.046, 0, 90], [0.046, 0, 90]]\n',
                    encoding="utf-8")
    code, _, err = cli(["run", path, "--out", tmp_path / "out", "-q"])
    assert code == 2 and f"{path}: system.arms[0].locked: only for an arm from URDF" in one_error_line(err)
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- coopmanip init --lock


def _ur5e_with_a_turning_flange(tmp_path: Path) -> Path:
    """The bundled UR5e with its fixed ``flange`` joint (wrist 3 → tool0) made revolute: seven joints to tool0."""
    from coopmanip.robots import bundled_urdf

    fixed = '<joint name="flange" type="fixed">'
    text = bundled_urdf("ur5e")
    assert text.count(fixed) == 1
    text = text.replace(fixed, '<joint name="flange" type="revolute"><axis xyz="0 0 1"/>'
                               '<limit lower="-3.14" upper="3.14" effort="10" velocity="3"/>')
    path = tmp_path / "ur7.urdf"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.slow
def test_init_with_a_lock_writes_it_and_equals_init_of_the_arm_with_that_joint_fixed(tmp_path):
    """``coopmanip init --lock flange=0`` on the seven-joint UR5e: every arm's table records the lock, and the
    scenario is the one init writes for the bundled UR5e (the same joint fixed at 0): geometry and q_home."""
    from coopmanip.experiments.init import init_scenario
    from coopmanip.robots import bundled_urdf

    urdf, out = _ur5e_with_a_turning_flange(tmp_path), tmp_path / "mine.toml"
    code, stdout, err = cli(["init", "--urdf", urdf, "--tip", "tool0", "--lock", "flange=0", "--out", out])
    assert code == 0 and f"wrote {out}" in stdout, err
    scenario = load_scenario(out)
    for arm in scenario.system.arms:
        assert arm.locked == {"flange": 0.0} and len(arm.joints) == 6 and "flange" not in arm.joints
    reference = tmp_path / "ur5e.urdf"
    reference.write_text(bundled_urdf("ur5e"), encoding="utf-8")
    expected, _ = init_scenario(reference, "tool0", written_as="ur5e.urdf")
    ours = out.read_text(encoding="utf-8").replace("ur7", "ur5e")  # the file's name, in name, description, urdf
    assert [ln for ln in ours.splitlines() if not ln.startswith("locked = ")] == expected.splitlines()


@pytest.mark.parametrize("lock, expected", [
    ("nope=0", "--lock nope: not a joint of the URDF"),
    ("flange=200", "--lock flange: 200° is outside the joint's limits [-179.909°, 179.909°]"),
    ("flange", "init: argument --lock: expected JOINT=VALUE"),
    ("flange=nan", "init: argument --lock: expected JOINT=VALUE"),
])
def test_init_refuses_a_bad_lock_in_one_line_writing_nothing(tmp_path, lock, expected):
    urdf = _ur5e_with_a_turning_flange(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    code, stdout, err = cli(["init", "--urdf", urdf, "--tip", "tool0", "--lock", lock, "--out", tmp_path / "s.toml"])
    assert code == 2 and not stdout
    assert one_error_line(err).startswith(f"coopmanip: error: {expected}"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
