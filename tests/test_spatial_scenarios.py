"""Spatial scenarios end to end (SPEC §5): schema, build, bundled cases, run directories, the CLI.

The bundled spatial cases load, run briefly and are deterministic; a spatial run directory is
checked with numpy, json and Pinocchio only (loop closure, the squeeze split, Newton's law for
the box, passive torques, the indexes, the plant's URDF text); every bad input of the list
below is one line on stderr naming the field, exit status 2, nothing written.

Runs are 20–30 control periods (the numpy spatial plant costs several ms per period).
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from coopmanip.cli import main  # noqa: E402
from coopmanip.experiments.build import (  # noqa: E402
    EFFORT_FRACTION,
    TaskPathError,
    build_experiment,
    check_task_path,
    nominal_system,
)
from coopmanip.experiments.registry import list_scenarios  # noqa: E402
from coopmanip.experiments.run import run_scenario  # noqa: E402
from coopmanip.experiments.scenario import (  # noqa: E402
    SPATIAL_COULOMB,
    SPATIAL_VISCOUS,
    load_scenario,
    parse_scenario,
    read_scenario_data,
)
from coopmanip.io.results import write_run  # noqa: E402
from coopmanip.model.objects import SpatialObject  # noqa: E402
from coopmanip.model.urdf import UrdfArm  # noqa: E402
from coopmanip.robots import bundled_urdf  # noqa: E402
from coopmanip.task import QuinticTask, WaypointTask  # noqa: E402

#: The bundled spatial cases run here (the quasi-LPV ones in test_synthesis_lpv_weighted.py).
SPATIAL = ("ur5e-full-game", "ur5e-full-hybrid", "ur5e-under-game", "ur5e-under-hybrid")
SHORT = ["simulation.duration=0.02"]


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("COOPMANIP_CACHE", str(tmp_path_factory.getbasetemp() / "synthesis-cache"))


def _case_text(**changes) -> str:
    """The bundled ur5e-full-game file with some lines replaced (``key = value`` → new line)."""
    text = (Path(__file__).parents[1] / "src/coopmanip/scenarios/ur5e-full-game.toml").read_text(encoding="utf-8")
    for old, new in changes.items():
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


def _write(tmp_path, text: str, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# --- bundled cases ------------------------------------------------------------------------------


def test_spatial_cases_are_listed_with_the_word_spatial():
    infos = {i.name: i.description for i in list_scenarios()}
    for name in SPATIAL:
        assert "spatial" in infos[name].lower()
        sc = load_scenario(name)
        assert sc.system.spatial and sc.system.n == 6 and sc.task.duration == 5.0
        assert sc.underactuated == ("under" in name)
        assert sc.system.object.mass == 1.5  # the 1–2 kg box


@pytest.mark.parametrize("name", SPATIAL)
def test_spatial_case_runs_briefly_on_the_compiled_engine_and_is_deterministic(name):
    sc = load_scenario(name, SHORT)
    first, second = run_scenario(sc), run_scenario(sc)
    assert first.engine == "compiled"
    a, b = first.arrays, second.arrays
    assert a["x_o"].shape == (21, 6) and a["h"].shape == (21, 2, 6) and a["h_oS"].shape == (21, 12)
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    assert first.indexes == second.indexes
    passive = np.concatenate([arm.passive for arm in first.nominal.arms])
    assert passive.sum() == ("under" in name)
    assert not a["tau"][:, passive].any()  # zero torque at a passive joint


def test_spatial_defaults_gravity_friction_and_disturbance():
    sc = load_scenario("ur5e-full-game")
    assert sc.system.gravity == [0.0, 0.0, -9.81]  # SPEC §5
    assert sc.plant.viscous == SPATIAL_VISCOUS and sc.plant.coulomb == SPATIAL_COULOMB
    assert sc.disturbance.kind == "effort"
    assert isinstance(sc.system.arms[0].q_home, list) and len(sc.system.arms[0].joints) == 6
    resolved = sc.resolved()
    assert resolved["system"]["gravity"] == [0.0, 0.0, -9.81] and resolved["plant"]["viscous"] == SPATIAL_VISCOUS


def joint_efforts(urdf: str, joints) -> np.ndarray:
    """Each named joint's ``<limit effort>`` (N m) read from the URDF text itself: an oracle independent of the
    limits the arm takes from Pinocchio (the ``<robot>``'s joints, not its ``<transmission>`` references)."""
    limits = {j.get("name"): j.find("limit") for j in ET.fromstring(urdf).findall("joint")}
    return np.array([float(limits[n].get("effort", 0.0)) if limits.get(n) is not None else 0.0 for n in joints])


def test_build_applies_the_parameter_error_to_the_urdf_text_and_scales_the_disturbance():
    exp = build_experiment(load_scenario("ur5e-under-game", SHORT))
    masses = lambda text: [float(m.get("value")) for m in ET.fromstring(text).iter("mass")]  # noqa: E731
    for nominal, truth in zip(exp.nominal.arms, exp.truth.arms):
        np.testing.assert_allclose(masses(truth.urdf), 1.1 * np.array(masses(nominal.urdf)), rtol=1e-15)
        assert truth.viscous == (SPATIAL_VISCOUS,) * 6 and not any(nominal.viscous)
    assert exp.truth.obj.mass == pytest.approx(1.2 * 1.5, rel=1e-15)
    assert isinstance(exp.task, WaypointTask) and exp.engine == "compiled"
    # disturbance: 1 % of the URDF effort limits (UR5e: 150 N m joints 1–3, 28 N m 4–6) × the paper's pattern
    efforts = joint_efforts(bundled_urdf("ur5e"), exp.nominal.arms[0].joints)
    np.testing.assert_array_equal(efforts, [150, 150, 150, 28, 28, 28])
    expected = EFFORT_FRACTION * np.concatenate([efforts * [1, -1, -1, 1, -1, -1], efforts * [2, 2, 1, 2, 2, 1]])
    np.testing.assert_allclose(exp.plant.disturbance.amplitude, expected, rtol=1e-15)
    assert exp.plant.disturbance.center == 2.5  # mid-task, as the paper's τ_d


def test_urdf_path_is_relative_to_the_scenario_file(tmp_path):
    robots = tmp_path / "robots"
    robots.mkdir()
    (robots / "arm.urdf").write_text(bundled_urdf("ur5e"), encoding="utf-8")
    joints = '["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", ' \
             '"wrist_3_joint"]'
    home = "q_home = [22.345, -104.106, -131.666, 55.806, 67.666, 90.012]"
    arm = f'urdf = "robots/arm.urdf"\ntip_frame = "tool0"\njoints = {joints}\n{home}\n'
    text = _case_text(**{'urdf = "ur5e"                # tip_frame': arm + "# tip_frame"}).replace(
        'urdf = "ur5e"\nbase = [1.1', arm + "base = [1.1", 1)
    sub = tmp_path / "cases"
    sub.mkdir()
    path = _write(sub, text.replace("robots/arm.urdf", "../robots/arm.urdf"))
    sc = load_scenario(path)
    assert sc.system.arms[0].urdf == str(sub.absolute() / "../robots/arm.urdf")
    system = nominal_system(sc)
    assert all(isinstance(a, UrdfArm) for a in system.arms) and isinstance(system.obj, SpatialObject)
    assert system.arms[0].urdf == bundled_urdf("ur5e")


def test_waypoint_and_line_tasks_in_space():
    sc = load_scenario("ur5e-full-game", ["task.waypoints=[[0.55, 0, 0.35, 0, 0, 0], [0.6, 0.05, 0.4, 5, -5, 10]]",
                                          "task.times=[0, 5]"])
    exp_task = build_experiment(sc).task
    np.testing.assert_allclose(exp_task.reference(5.0)[0][3:], np.radians([5, -5, 10]), rtol=1e-15)
    data, _ = read_scenario_data("ur5e-full-game")
    del data["task"]["waypoints"], data["task"]["times"], data["task"]["timing"]
    data["task"].update(x_start=[0.55, 0, 0.35, 0, 0, 0], x_end=[0.6, 0.05, 0.4, 5, -5, 10])
    sc = parse_scenario(data)
    assert isinstance(build_experiment(sc).task, QuinticTask)


def test_task_path_check_names_the_time_of_the_euler_singularity():
    """A line from pitch 0 to 85°: E(φ) is singular at 90°, so the path is refused where it passes 80°,
    at s(t/T) = 80/85 of the quintic s(τ) = 10τ³ − 15τ⁴ + 6τ⁵: the first 5 ms sample after that instant."""
    from scipy.optimize import brentq

    system = nominal_system(load_scenario("ur5e-full-game"))
    x0 = (0.55, 0.0, 0.35, 0.0, 0.0, 0.0)
    task = QuinticTask(x0, (*x0[:4], math.radians(85.0), 0.0), 5.0)
    with pytest.raises(TaskPathError, match=r"pitch within 10° of ±90°") as err:
        check_task_path(system, task, duration=5.0, min_sigma=0.0)
    t_star = 5.0 * brentq(lambda u: u**3 * (10 - 15 * u + 6 * u * u) - 80 / 85, 0.0, 1.0)
    reported = float(str(err.value).split("t = ")[1].split(" s")[0])
    assert t_star < reported <= t_star + 0.005 + 1e-3  # the path is sampled every 5 ms; printed to 1 ms


# --- a run directory checked without coopmanip -----------------------------------------------


def _rpy(r, p, y) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), written out (SPEC §5)."""
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def _tip_in_world(pin, arm: dict, q) -> np.ndarray:
    """T_base · FK of the URDF text at the named joints (the locked ones at their values, every other joint at
    zero) → tip frame, 4×4."""
    model = pin.buildModelFromXML(arm["urdf"])
    data = model.createData()
    full = pin.neutral(model)
    for name, value in arm.get("locked", {}).items():  # (rad or m; revolute and prismatic joints here)
        full[model.idx_qs[model.getJointId(name)]] = value
    for name, value in zip(arm["joints"], q):
        full[model.idx_qs[model.getJointId(name)]] = value
    pin.framesForwardKinematics(model, data, full)
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = _rpy(*arm["base"][3:]), arm["base"][:3]
    return base @ data.oMf[model.getFrameId(arm["tip_frame"])].homogeneous


def check_spatial_run_directory(directory: Path) -> dict:
    """What a receiver can verify with numpy, json and Pinocchio alone (SPEC §5); returns measured residuals."""
    import pinocchio as pin

    model = json.loads((directory / "model.json").read_text())
    summary = json.loads((directory / "summary.json").read_text())
    with np.load(directory / "trajectory.npz", allow_pickle=False) as npz:
        a = {k: npz[k] for k in npz.files}
    plant = model["plant"]
    arms, obj = plant["arms"], plant["object"]
    m, N = len(arms), a["t"].size
    n_q = sum(len(arm["joints"]) for arm in arms)
    shapes = {"x_o": (N, 6), "x_o_des": (N, 6), "dx_o": (N, 6), "dx_o_des": (N, 6), "q": (N, n_q), "dq": (N, n_q),
              "tau": (N, n_q), "tau_d": (N, n_q), "h": (N, m, 6), "h_oS": (N, 6 * m)}
    assert {k: a[k].shape for k in shapes} == shapes
    assert len(plant["gravity"]) == 3 and np.asarray(obj["inertia"]).shape == (3, 3)
    assert all(len(g) == 6 for g in obj["grasps"])
    out = {"closure": 0.0, "squeeze": 0.0, "newton": 0.0}
    starts = np.cumsum([0] + [len(arm["joints"]) for arm in arms])
    for k in range(0, N, max(1, N // 5)):
        x = a["x_o"][k]
        T_o = np.eye(4)
        T_o[:3, :3], T_o[:3, 3] = _rpy(*x[3:]), x[:3]
        for i, arm in enumerate(arms):
            g = obj["grasps"][i]
            T_g = np.eye(4)
            T_g[:3, :3], T_g[:3, 3] = _rpy(*g[3:]), g[:3]
            tip = _tip_in_world(pin, arm, a["q"][k, starts[i]: starts[i + 1]])
            out["closure"] = max(out["closure"], np.abs(tip - T_o @ T_g).max())
    # squeeze split at the COM: h_o,i = [f_i; m_i + r_i × f_i], λ_S = ½(h_o1 − h_o2) for two arms (SPEC §2, §5)
    R = np.array([_rpy(*x[3:]) for x in a["x_o"]])
    h_o = []
    for i in range(m):
        r = R @ np.asarray(obj["grasps"][i][:3])
        f, mom = a["h"][:, i, :3], a["h"][:, i, 3:]
        h_o.append(np.concatenate([f, mom + np.cross(r, f)], axis=1))
    lam = 0.5 * (h_o[0] - h_o[1])
    out["squeeze"] = np.abs(np.concatenate([lam, -lam], axis=1) - a["h_oS"]).max() / np.abs(a["h_oS"]).max()
    # Newton for the box: m (p̈ − g) = Σ f_i, p̈ by a forward difference of ṗ over one period
    dt = a["t"][1] - a["t"][0]
    acc = np.diff(a["dx_o"][:, :3], axis=0) / dt
    force = a["h"][:-1, :, :3].sum(axis=1)
    residual = obj["mass"] * (acc - np.asarray(plant["gravity"])) - force
    out["newton"] = np.abs(residual).max() / (obj["mass"] * 9.81)
    # passive joints carry no commanded torque
    passive = np.concatenate([np.asarray(arm["passive"], bool) for arm in arms])
    assert not a["tau"][:, passive].any()
    # the indexes of summary.json from the arrays (paper §6): trapezoid for L2 and E[h_oS], held torque for E[τ]
    t_r = summary["t_r"]
    e = a["x_o"] - a["x_o_des"]
    e[:, 3:] = (e[:, 3:] + np.pi) % (2 * np.pi) - np.pi
    x_err = np.concatenate([a["dx_o"] - a["dx_o_des"], e], axis=1)
    trap = lambda y: float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(a["t"])))  # noqa: E731
    ix = summary["indexes"]
    assert math.isclose(math.sqrt(trap((x_err**2).sum(axis=1)) / t_r), ix["L2_x"], rel_tol=1e-12)
    assert math.isclose(float(np.abs(a["tau"][:-1]).sum(axis=1) @ np.diff(a["t"])), ix["E_tau"], rel_tol=1e-12)
    assert math.isclose(trap(np.abs(a["h_oS"]).sum(axis=1)), ix["E_h_oS"], rel_tol=1e-12)
    # the plant's URDF is the nominal one with the parameter error of summary.json's resolved scenario
    scale = summary["resolved_scenario"]["plant"]["mass_scale"]
    for truth, nominal in zip(arms, model["nominal"]["arms"]):
        mt = [float(x.get("value")) for x in ET.fromstring(truth["urdf"]).iter("mass")]
        mn = [float(x.get("value")) for x in ET.fromstring(nominal["urdf"]).iter("mass")]
        np.testing.assert_allclose(mt, scale * np.asarray(mn), rtol=1e-15)
    return out


def test_spatial_run_directory_is_checkable_without_coopmanip(tmp_path):
    result = run_scenario(load_scenario("ur5e-under-game", ["simulation.duration=0.03"]))
    write_run(result, tmp_path / "run", figures=False)
    residuals = check_spatial_run_directory(tmp_path / "run")
    # loop closure: Newton IK stops at 1e-14 (interface.IK_ROUND_OFF); 1e-10 m leaves room for round-off of the
    # independent forward kinematics, far below any wrong frame or joint (centimetres)
    assert residuals["closure"] < 1e-10
    assert residuals["squeeze"] < 1e-12  # the same sums in another order: round-off
    # Newton: the forward difference over dt = 1 ms errs by ≈ dt/2 · |da/dt|; the disturbances at 2–3 Hz and the
    # 500 s⁻¹ roll loop keep |da/dt| ≲ 5 m/s³, so ≲ 2.5e-3 m/s², ≈ 3e-4 of m·g. 1e-2 still catches a wrong
    # sign or a missing arm (a fraction of one, the box's weight is shared by two arms)
    assert residuals["newton"] < 1e-2


@pytest.mark.slow
def test_spatial_figures_animation_and_report(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "ur5e-full-game", "--set", "simulation.duration=0.02", "--out", str(out), "--animate",
                 "-q"]) == 0
    printed = capsys.readouterr().out
    assert "E[tau]" in printed
    names = sorted(p.name for p in (out / "figures").iterdir())
    assert names == ["joint_torques.png", "object_pose.png", "squeeze_force.png", "tracking_error.png"]
    from PIL import Image

    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames >= 1
    assert main(["report", str(out)]) == 0
    report = capsys.readouterr().out
    assert sum(line.rstrip().endswith("same") for line in report.splitlines()) == 3


def test_compare_and_synthesize_on_spatial_cases(capsys):
    assert main(["synthesize", "ur5e-full-game", "-q"]) == 0
    out = capsys.readouterr().out
    assert "gamma = 4" in out and "arm 1" in out
    assert main(["compare", "ur5e-full-game", "ur5e-full-hybrid", "--set", "simulation.duration=0.02", "-q"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [r.split()[0] for r in lines[2:4]] == ["ur5e-full-game", "ur5e-full-hybrid"]
    assert "gamma enters the loop" in lines[4]  # R is not a multiple of I: the note on γ says so


# --- bad input: one line naming the field, exit status 2, nothing written ---------------------


def _bad_urdf(tmp_path, old: str, new: str) -> str:
    text = bundled_urdf("ur5e")
    assert old in text
    path = tmp_path / f"bad-{len(list(tmp_path.glob('bad-*.urdf')))}.urdf"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return str(path)


_JOINTS = '["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", ' \
          '"wrist_3_joint"]'
_ARM1 = 'urdf = "ur5e"                # tip_frame'
_REVOLUTE_ELBOW = '<joint name="elbow_joint" type="revolute">'
_PRISMATIC_ELBOW = _REVOLUTE_ELBOW.replace("revolute", "prismatic")


@pytest.mark.parametrize(
    "case, expected",
    [
        ("missing_urdf", ["system.arms[0].urdf", "no such file", "relative to the scenario file"]),
        ("not_xml", ["system.arms[0].urdf", "not valid XML"]),
        ("bad_mass", ["system.arms[0].urdf", "upper_arm_link", "mass [eight] is not a float"]),
        ("tip_frame", ["system.arms[0].tip_frame", "'tool9'", "not a link or joint"]),
        ("joint_name", ["system.arms[0].joints", "'elbow_jont'", "not a joint"]),
        ("prismatic", ["system.arms[0].joints", "'elbow_joint'", "not revolute"]),
        ("three_joints", ["system.arms[0].joints", "3 joints", "at least six"]),
        ("unreachable", ["task path at t =", "arm 1"]),
        ("singular", ["task path at t = 0.000 s", "near a singularity"]),
        ("euler", ["task.waypoints[2]", "pitch 85°", "within 10° of ±90°"]),
        ("passive", ["system.passive", "leave 5 active", "at least 6"]),
        ("planar_key", ["system.arms[0].lengths", "takes its links from the URDF"]),
        ("grasp_size", ["system.object.grasps[1]", "expected 6 numbers"]),
        ("paper_disturbance", ["disturbance.kind", "'effort'"]),
    ],
)
def test_bad_spatial_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, case, expected):
    arm1 = {
        "missing_urdf": 'urdf = "robots/nope.urdf"\ntip_frame = "tool0"\njoints = ' + _JOINTS + "\n# tip_frame",
        "not_xml": f'urdf = "{_bad_urdf(tmp_path, "<robot", "<robot <")}"\ntip_frame = "tool0"\njoints = {_JOINTS}'
                   "\n# tip_frame",
        "bad_mass": f'urdf = "{_bad_urdf(tmp_path, "8.058", "eight")}"\ntip_frame = "tool0"\njoints = {_JOINTS}'
                    "\n# tip_frame",
        "tip_frame": 'urdf = "ur5e"\ntip_frame = "tool9"\n# tip_frame',
        "joint_name": 'urdf = "ur5e"\njoints = ' + _JOINTS.replace("elbow_joint", "elbow_jont") + "\n# tip_frame",
        "prismatic": f'urdf = "{_bad_urdf(tmp_path, _REVOLUTE_ELBOW, _PRISMATIC_ELBOW)}"'
                     f'\ntip_frame = "tool0"\njoints = {_JOINTS}\n# tip_frame',
        "three_joints": 'urdf = "ur5e"\ntip_frame = "forearm_link"\njoints = ["shoulder_pan_joint", '
                        '"shoulder_lift_joint", "elbow_joint"]\n# tip_frame',
    }.get(case)
    changes = {_ARM1: arm1} if arm1 else {}
    if case == "unreachable":
        changes["[0.60, 0.06, 0.37, 5.0, -5.0, 10.0]"] = "[0.60, 0.06, 1.50, 5.0, -5.0, 10.0]"
    if case == "singular":
        changes["timing = \"through\""] = "timing = \"through\"\nmin_sigma = 0.5"
    if case == "euler":
        changes["[0.60, 0.06, 0.37, 5.0, -5.0, 10.0]"] = "[0.60, 0.06, 0.37, 5.0, 85.0, 10.0]"
    if case == "passive":
        changes["underactuated = false"] = "underactuated = false\npassive = [[1, 2], [1, 3], [1, 4], [1, 5], " \
                                           "[1, 6], [2, 1], [2, 2]]"
    if case == "planar_key":
        changes[_ARM1] = 'urdf = "ur5e"\nlengths = [0.4, 0.4, 0.1]\n# tip_frame'
    if case == "grasp_size":
        changes["[0.1, 0.0, 0.0, 0.0, 90.0, 180.0]"] = "[0.1, 0.0, 180.0]"
    if case == "paper_disturbance":
        changes['kind = "effort"'] = 'kind = "paper"'
    path = _write(tmp_path, _case_text(**changes))
    out = tmp_path / "out"
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["run", str(path), "--set", "simulation.duration=0.01", "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("coopmanip: error: "), err
    for text in expected:
        assert text in err[0], err[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == before
