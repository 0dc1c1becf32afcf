"""URDF limits (SPEC §8): effort limits saturate the plant's drives, position and velocity limits are reported,
a start outside the position limits is refused, and without ``q_home`` the start is chosen by inverse kinematics.

Oracles: the delivered torque is the command clipped to ±effort (the drive's physics), and the plant integrates
exactly the recorded ``tau_applied`` (a replay of it through a plant without limits gives the same trajectory);
the summary's fractions, first times and excursions are recomputed from the recorded arrays.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import BUG, cli, robots_dir
from coopmanip.experiments import build as build_module
from coopmanip.experiments.build import build_design, build_experiment, build_task, nominal_system, plant_system
from coopmanip.experiments.run import limit_summary, run_experiment
from coopmanip.experiments.scenario import ScenarioError, load_scenario
from coopmanip.model.system import joint_state
from coopmanip.plant import actuator_torque, effort_limits, saturated_torque
from coopmanip.robots import bundled_urdf

pytestmark = pytest.mark.usefixtures("module_synthesis_cache")

SCENARIO = Path(__file__).parents[1] / "src/coopmanip/scenarios/ur5e-full-game.toml"
UR5E_FILE = Path(__file__).parents[1] / "src/coopmanip/robots/ur5e.urdf"
WRISTS = ("wrist_1_joint", "wrist_2_joint", "wrist_3_joint")


def _scenario_file(tmp_path: Path, urdf: str | None = None, extra: str = "", name: str = "case.toml") -> Path:
    """ur5e-full-game with both arms from the URDF file ``urdf`` (no q_home unless ``extra`` gives one)."""
    text = SCENARIO.read_text(encoding="utf-8")
    if urdf is not None:
        text = re.sub(r'^urdf = "ur5e".*$', f'urdf = "{urdf}"\n{extra}', text, flags=re.M)
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _urdf_with_limit(tmp_path: Path, joint: str, **attrs) -> Path:
    """The bundled UR5e with ``joint``'s ``<limit>`` attributes replaced (radians, N m, rad/s)."""
    text = bundled_urdf("ur5e")
    start = text.index(f'<joint name="{joint}"')
    end = text.index("</joint>", start)
    block = text[start:end]
    for key, value in attrs.items():
        block = re.sub(rf'{key}="[^"]*"', f'{key}="{float(value)!r}"', block)
    path = tmp_path / "limited.urdf"
    path.write_text(text[:start] + block + text[end:], encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def heavy():
    """The UR5e pair carrying a 40 kg box for 0.3 s: both wrist-1 drives beyond their 28 N m."""
    scenario = load_scenario(SCENARIO, ["system.object.mass=40", "simulation.duration=0.3"])
    experiment = build_experiment(scenario)
    return experiment, run_experiment(experiment)


# ---------------------------------------------------------------- effort limits


def test_the_delivered_torque_is_the_command_clipped_at_the_effort_limits(heavy):
    experiment, result = heavy
    a = result.arrays
    limit = effort_limits(experiment.truth)
    np.testing.assert_array_equal(limit, [150, 150, 150, 28, 28, 28] * 2)
    assert np.all(np.abs(a["tau_applied"]) <= limit)
    beyond = np.abs(a["tau"]) > limit
    assert beyond.any(), "the heavy box must drive some joint past its effort limit"
    assert beyond[:, [3, 9]].all(), "the wrist-1 drives hold 40 kg beyond their 28 N m"
    np.testing.assert_array_equal(a["tau_applied"], np.clip(a["tau"], -limit, limit))
    assert np.abs(a["tau"]).max() > 28 + 1.0


def test_the_summary_fractions_match_the_recorded_arrays(heavy):
    experiment, result = heavy
    a = result.arrays
    limit = effort_limits(experiment.truth)
    by_joint = {(e["arm"], e["joint"]): e for e in result.limits["effort"]}
    assert len(by_joint) == 12
    for k in range(12):
        arm, joint = k // 6 + 1, experiment.truth.arms[k // 6].joints[k % 6]
        expected = np.mean(np.abs(a["tau"][:, k]) > limit[k])
        assert by_joint[arm, joint]["saturated_fraction"] == pytest.approx(expected, abs=0)
        assert by_joint[arm, joint]["limit_Nm"] == limit[k]
    assert by_joint[1, "wrist_1_joint"]["saturated_fraction"] > 0.5


def test_the_plant_integrates_exactly_the_recorded_tau_applied(heavy):
    """Replay ``tau_applied`` through the same plant with its limits off: the same trajectory. Replaying the
    commanded ``tau`` the same way does not give it (so the run's plant did clip)."""
    experiment, result = heavy
    a = result.arrays
    dt = experiment.controller.dt
    free = dataclasses.replace(experiment.plant, saturate=False)

    def replay(torques):
        state = free.initial_state(experiment.task.reference(0.0)[0])
        x = [state.x_o]
        for k in range(len(a["t"]) - 1):
            state = free.step(state, torques[k], dt)
            x.append(state.x_o)
        return np.array(x)

    np.testing.assert_allclose(replay(a["tau_applied"]), a["x_o"], rtol=0, atol=1e-12)
    assert np.abs(replay(a["tau"]) - a["x_o"]).max() > 1e-6


@given(st.lists(st.floats(-1e3, 1e3), min_size=12, max_size=12))
@settings(max_examples=200, deadline=None)
def test_saturation_clips_to_the_limits_and_keeps_torques_within_them(values):
    system = _ur5e_system()
    tau = np.array(values)
    limit = effort_limits(system)
    out = saturated_torque(system, tau)
    assert np.all(np.abs(out) <= limit)
    inside = np.abs(tau) <= limit
    np.testing.assert_array_equal(out[inside], tau[inside])
    np.testing.assert_array_equal(np.abs(out[~inside]), limit[~inside])
    assert np.all(np.sign(out) == np.sign(tau))
    np.testing.assert_array_equal(saturated_torque(system, out), out)


_SYSTEM = {}


def _ur5e_system():
    if "s" not in _SYSTEM:
        _SYSTEM["s"] = nominal_system(load_scenario(SCENARIO))
    return _SYSTEM["s"]


def test_the_deadzone_acts_on_the_saturated_torque():
    """The drive saturates first, then the deadzone (2 N m) takes its share: ``sign(τ) max(|clip(τ)| − d, 0)``."""
    truth = plant_system(load_scenario(SCENARIO, ["plant.deadzone=2.0"]))
    limit = effort_limits(truth)
    tau = np.array([200.0, -200.0, 10.0, 30.0, -1.0, -29.0] * 2)
    dead = lambda x: np.copysign(np.maximum(np.abs(x) - 2.0, 0.0), x)  # noqa: E731
    np.testing.assert_array_equal(actuator_torque(truth, tau), dead(np.clip(tau, -limit, limit)))
    np.testing.assert_array_equal(actuator_torque(truth, tau)[:6], [148.0, -148.0, 8.0, 26.0, 0.0, -26.0])
    np.testing.assert_array_equal(actuator_torque(truth, tau, saturate=False), dead(tau))


def test_planar_analytic_arms_have_no_limits(uarm_full):
    assert np.all(np.isinf(effort_limits(uarm_full)))
    tau = np.array([1e6, -1e6, 3.0, 0.0, 2.0, -5.0])
    np.testing.assert_array_equal(saturated_torque(uarm_full, tau), tau)
    assert limit_summary(uarm_full, {}) is None


def test_a_joint_without_an_effort_limit_is_unlimited(tmp_path):
    path = _urdf_with_limit(tmp_path, "wrist_1_joint", effort=0.0)
    scenario = load_scenario(_scenario_file(tmp_path, str(path), 'tip_frame = "tool0"'))
    limit = effort_limits(nominal_system(scenario))
    assert np.isinf(limit[3]) and np.isinf(limit[9]) and limit[4] == 28


def test_the_cli_warns_of_saturation(tmp_path):
    code, out, err = cli(["run", "ur5e-full-game", "--set", "system.object.mass=40", "--set",
                          "simulation.duration=0.05", "--out", tmp_path / "run", "--no-figures", "--quiet"])
    assert code == 0, err
    lines = [ln for ln in err.splitlines() if "effort limits" in ln]
    assert len(lines) == 1 and "arm 1 wrist_1_joint (±28 N m)" in lines[0], err
    summary = json.loads((tmp_path / "run/summary.json").read_text())
    assert {(e["arm"], e["joint"]) for e in summary["limits"]["effort"] if e["saturated_fraction"] > 0} >= {
        (1, "wrist_1_joint"), (2, "wrist_1_joint")}


# ---------------------------------------------------------------- position and velocity limits


def test_a_q_home_outside_the_position_limits_is_refused_on_one_line(tmp_path):
    path = _scenario_file(tmp_path)
    out = tmp_path / "run"
    code, stdout, err = cli(["run", path, "--set", "system.arms[1].q_home=[22, -104, -131, 400, 67, 90]",
                             "--out", out, "--no-figures", "--quiet"])
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "system.arms[1].q_home" in lines[0] and "'wrist_1_joint'" in lines[0] and "400.00°" in lines[0]
    assert BUG not in err and "Traceback" not in err
    assert not out.exists()


def test_a_start_solution_outside_the_limits_is_refused(tmp_path):
    """q_home within the limits, but Newton's method from it lands beyond wrist 2's narrowed upper limit."""
    path = _urdf_with_limit(tmp_path, "wrist_2_joint", lower=-1.0, upper=1.0)
    home = "q_home = [22.345, -104.106, -131.666, 55.806, 50.0, 90.012]"  # wrist 2 at 50° (limit 57.3°)
    scenario = load_scenario(_scenario_file(tmp_path, str(path), f'tip_frame = "tool0"\n{home}'))
    with pytest.raises(ScenarioError) as err:
        build_design(scenario)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("system.arms[0].q_home: the start configuration") and "'wrist_2_joint'" in message
    assert "at 67.64°" in message  # where the IK put it


def test_leaving_the_position_and_velocity_limits_is_reported(tmp_path):
    """Wrist 1's upper limit just above its start angle and its velocity limit tiny: the run is not stopped, and
    the summary's first time and worst excursion are the recorded arrays'."""
    q0 = np.radians(55.80608924574218)
    path = _urdf_with_limit(tmp_path, "wrist_1_joint", upper=q0 + 1e-6, velocity=1e-4)
    home = "q_home = [22.345354010102106, -104.10643137527057, -131.66570132106318, 55.80608924574218, " \
           "67.66631560495023, 90.01166961505233]"
    scenario = load_scenario(_scenario_file(tmp_path, str(path), f'tip_frame = "tool0"\n{home}'),
                             ["simulation.duration=0.2"])
    experiment = build_experiment(scenario)
    result = run_experiment(experiment)
    a = result.arrays
    pos = {(e["arm"], e["joint"]): e for e in result.limits["position"]}
    vel = {(e["arm"], e["joint"]): e for e in result.limits["velocity"]}
    assert set(vel) == {(1, "wrist_1_joint"), (2, "wrist_1_joint")}
    for arm, k in ((1, 3), (2, 9)):
        beyond = np.abs(a["dq"][:, k]) - 1e-4
        e = vel[arm, "wrist_1_joint"]
        assert e["first_time_s"] == a["t"][np.flatnonzero(beyond > 0)[0]]
        assert e["worst_excursion_rad_s"] == pytest.approx(beyond.max(), rel=1e-12)
        if (arm, "wrist_1_joint") in pos:
            e = pos[arm, "wrist_1_joint"]
            over = a["q"][:, k] - (q0 + 1e-6)
            assert e["first_time_s"] == a["t"][np.flatnonzero(over > 0)[0]]
            assert e["worst_excursion_deg"] == pytest.approx(np.degrees(over.max()), rel=1e-9)
        else:
            assert np.all(a["q"][:, k] <= q0 + 1e-6)
    assert pos, "the run moves some wrist 1 past the limit 1 µrad above its start"
    assert all(j == "wrist_1_joint" for _, j in pos)


# ---------------------------------------------------------------- the start chosen without q_home


def test_without_q_home_the_start_is_chosen_within_the_limits_and_tracks(tmp_path):
    path = _scenario_file(tmp_path, str(UR5E_FILE), 'tip_frame = "tool0"')
    scenario = load_scenario(path, ["simulation.duration=0.5"])
    assert all(a.q_home is None for a in scenario.system.arms)
    experiment = build_experiment(scenario)
    q_home = [np.asarray(a.q_home) for a in experiment.nominal.arms]
    for arm, q in zip(experiment.nominal.arms, q_home):
        lower, upper = arm.position_limits
        assert np.all((lower <= q) & (q <= upper))
    # the path check passed, and the chosen branch is no nearer singular than the bundled home's
    bundled = build_design(load_scenario(SCENARIO, ["simulation.duration=0.5"]))
    assert min(experiment.path_check.min_sigma) >= min(bundled.path_check.min_sigma) - 1e-12
    assert min(experiment.path_check.min_sigma) > experiment.path_check.threshold
    # recorded in the resolved scenario, in degrees
    for a, q in zip(experiment.scenario.system.arms, q_home):
        np.testing.assert_allclose(a.q_home, np.degrees(q), rtol=0, atol=1e-12)
    result = run_experiment(experiment)
    a = result.arrays
    assert np.abs(a["x_o"][:, :3] - a["x_o_des"][:, :3]).max() < 5e-3  # tracks: within 5 mm
    assert not result.limits["position"]


def test_the_chosen_start_is_deterministic(tmp_path, monkeypatch):
    scenario = load_scenario(_scenario_file(tmp_path, str(UR5E_FILE), 'tip_frame = "tool0"'))
    first = [a.q_home for a in nominal_system(scenario).arms]
    monkeypatch.setattr(build_module, "_start_memo", {})
    second = [a.q_home for a in nominal_system(scenario).arms]
    assert first == second


def test_the_chosen_start_is_printed_and_recorded(tmp_path):
    path = _scenario_file(tmp_path, str(UR5E_FILE), 'tip_frame = "tool0"')
    out = tmp_path / "run"
    code, _, err = cli(["run", path, "--set", "simulation.duration=0.05", "--out", out, "--no-figures", "--quiet"])
    assert code == 0, err
    lines = [ln for ln in err.splitlines() if "start chosen" in ln]
    assert len(lines) == 2, err
    model = json.loads((out / "model.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    for i, line in enumerate(lines):
        pasted = re.search(rf"--set (system\.arms\[{i}\]\.q_home)='(\[[^\]]*\])'", line)
        assert pasted, line
        printed = json.loads(pasted.group(2))
        recorded = model["nominal"]["arms"][i]["q_home"]
        np.testing.assert_allclose(printed, recorded, atol=1e-4)
        np.testing.assert_allclose(summary["resolved_scenario"]["system"]["arms"][i]["q_home"], recorded, atol=1e-9)
        np.testing.assert_allclose(summary["chosen_start"][pasted.group(1)], printed, atol=1e-12)
    # pasting the printed lines back (4 decimals: the inverse kinematics' seed) gives the same start
    sets = [re.search(r"--set (\S+)='([^']*)'", ln).expand(r"\1=\2") for ln in lines]
    scenario = load_scenario(path, sets)
    start = joint_state(nominal_system(scenario), build_task(scenario).reference(0.0)[0])
    np.testing.assert_allclose(np.degrees(start), np.concatenate([model["nominal"]["arms"][i]["q_home"]
                                                                  for i in range(2)]), atol=1e-9)


def test_no_start_within_the_limits_is_refused_on_one_line(tmp_path):
    path = _urdf_with_limit(tmp_path, "shoulder_lift_joint", lower=-0.05, upper=0.05)
    scenario = _scenario_file(tmp_path, str(path), 'tip_frame = "tool0"')
    out = tmp_path / "run"
    code, _, err = cli(["run", scenario, "--out", out, "--no-figures", "--quiet"])
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].count("system.arms[0].q_home: not given") == 1, err
    assert BUG not in err and not out.exists()



@pytest.mark.parametrize("robot, tip", [("ur5", "tool0"), ("ur10", "ee_link")])
def test_a_stock_ur_arm_without_q_home_runs(tmp_path, robot, tip):
    urdf = robots_dir() / f"ur_description/urdf/{robot}_robot.urdf"
    path = _scenario_file(tmp_path, str(urdf), f'tip_frame = "{tip}"')
    out = tmp_path / "run"
    code, _, err = cli(["run", path, "--set", "simulation.duration=0.1", "--out", out, "--no-figures", "--quiet"])
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["chosen_start"]) == {"system.arms[0].q_home", "system.arms[1].q_home"}
    assert summary["task_path"]["min_sigma"][0] > summary["task_path"]["threshold"]
