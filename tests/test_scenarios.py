"""Scenarios: bundled files load, run briefly and deterministically; bad ones fail with one clear line."""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.experiments.build import (
    TaskPathError,
    build_experiment,
    check_task_path,
    nominal_system,
    plant_system,
)
from coopmanip.experiments.calibration import (
    CalibrationError,
    calibrate_friction,
    calibration_toml,
    run_with_friction,
    with_friction,
)
from coopmanip.experiments.registry import list_scenarios
from coopmanip.experiments.run import run_scenario
from coopmanip.experiments.scenario import (
    DEFAULT_COULOMB,
    DEFAULT_VISCOUS,
    ScenarioError,
    apply_overrides,
    bundled_names,
    load_scenario,
    parse_scenario,
)
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.synthesis.errors import SynthesisError

BUNDLED = (
    "uarm2-full-computed-torque", "uarm2-full-game", "uarm2-full-lpv", "uarm2-under-game",
    "uarm2-under-game-nosqueeze", "uarm2-under-hybrid", "uarm2-under-lpv", "uarm2-under-lpv-nosqueeze",
)
#: Brief runs: 50 control periods; quasi-LPV designed on a 2-point grid (seconds, not a minute).
SHORT = ["simulation.duration=0.05"]
LPV_FAST = ["controller.grid_points=2"]


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("COOPMANIP_CACHE", str(tmp_path_factory.getbasetemp() / "synthesis-cache"))


def _short(name: str) -> list[str]:
    return SHORT + (LPV_FAST if "lpv" in name else [])


def _write(tmp_path, text: str):
    path = tmp_path / "case.toml"
    path.write_text(text, encoding="utf-8")
    return path


#: The bundled spatial cases (SPEC §5), tested in test_spatial_scenarios.py.
SPATIAL = ("ur5e-full-game", "ur5e-full-hybrid", "ur5e-under-game", "ur5e-under-hybrid")
#: The spatial quasi-LPV cases, loaded, synthesised and run in test_synthesis_lpv_weighted.py.
SPATIAL_LPV = ("ur5e-full-lpv", "ur5e-under-lpv")
#: The actuator-fault cases (SPEC §7): arm 1's joint 1 fails at 2.5 s, detected 20 ms later.
FAULT = ("uarm2-fault-game", "uarm2-fault-game-noswitch", "uarm2-fault-lpv")
#: The redundant cases: two seven-joint Pandas (tests/test_redundant.py).
REDUNDANT = ("panda-full-game", "panda-full-hybrid", "panda-full-lpv", "panda-under-game", "panda-under-hybrid",
             "panda-under-lpv")


def test_every_paper_case_is_bundled_and_listed_with_a_description():
    assert tuple(bundled_names()) == tuple(sorted(BUNDLED + SPATIAL + SPATIAL_LPV + FAULT + REDUNDANT))
    infos = {i.name: i.description for i in list_scenarios()}
    assert set(infos) == set(BUNDLED + SPATIAL + SPATIAL_LPV + FAULT + REDUNDANT) and all(infos.values())
    assert all("fault" in infos[name].lower() for name in FAULT)
    assert all("redundant" in infos[name].lower() for name in REDUNDANT)


@pytest.mark.parametrize("name", FAULT)
def test_fault_scenarios_lose_arm_1_joint_1_at_mid_path_and_run_deterministically(name):
    sc = load_scenario(name)
    f = sc.faults[0]
    assert (f.time, f.arm, f.joint, f.detection_delay, f.switch) == (2.5, 1, 1, 0.02, "noswitch" not in name)
    assert not sc.underactuated
    early = load_scenario(name, _short(name) + [f"faults=[{{time=0.02, arm=1, joint=1, detection_delay=0.01, "
                                                f"switch={'false' if 'noswitch' in name else 'true'}}}]"])
    first, second = run_scenario(early), run_scenario(early)
    for key in first.arrays:
        assert np.array_equal(first.arrays[key], second.arrays[key]), key
    assert np.all(first.arrays["tau_applied"][20:, 0] == 0.0)
    assert first.fault["fault_instant"] == pytest.approx(0.02)
    assert (first.fault["switch_instant"] is None) == ("noswitch" in name)


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenario_loads_with_its_own_name_and_paper_settings(name):
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.underactuated == ("under" in name)
    assert sc.squeeze.enabled == ("nosqueeze" not in name and "computed-torque" not in name)
    assert sc.duration == sc.t_r == 5.0  # paper §6: T = 5 s
    assert sc.simulation.dt == 0.001


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenario_runs_briefly_and_is_bit_for_bit_deterministic(name):
    sc = load_scenario(name, _short(name))
    first, second = run_scenario(sc), run_scenario(sc)
    a, b = first.arrays, second.arrays
    assert a["t"].shape == (51,)
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    assert np.all(np.isfinite(a["x_o"]))
    assert first.indexes == second.indexes


def test_sensor_noise_is_reproducible_from_the_seed():
    base = SHORT + ["sensors.q=1e-5", "sensors.h=1e-3"]
    one = run_scenario(load_scenario("uarm2-under-game", base + ["seed=3"])).arrays
    two = run_scenario(load_scenario("uarm2-under-game", base + ["seed=3"])).arrays
    other = run_scenario(load_scenario("uarm2-under-game", base + ["seed=4"])).arrays
    assert np.array_equal(one["tau"], two["tau"])
    assert not np.array_equal(one["tau"], other["tau"])


# --- overrides --------------------------------------------------------------------------------


def test_overrides_take_toml_literals_and_bare_words():
    sc = load_scenario("uarm2-full-game", ["controller.gamma=3", "simulation.duration=0.1",
                                           "task.x_end=[0.26, 0.4, 2.0]", "controller.R=[[1,0,0],[0,2,0],[0,0,1]]"])
    assert sc.controller.gamma == 3.0 and sc.duration == 0.1 and sc.t_r == 0.1  # t_r clipped to the run
    assert sc.task.x_end == (0.26, 0.4, 2.0)
    sc = load_scenario("uarm2-full-game", ["controller.kind=lpv", "controller.grid_points=2"])
    assert sc.controller.kind == "lpv" and sc.controller.grid_points == 2  # a new kind starts afresh


def test_game_gamma_override_reaches_the_synthesis():
    exp = build_experiment(load_scenario("uarm2-full-game", SHORT + ["controller.gamma=3"]))
    assert exp.synthesis.gamma == 3.0 and exp.synthesis.solution.gamma == 3.0


def test_unknown_override_key_lists_the_allowed_keys():
    with pytest.raises(ScenarioError) as err:
        load_scenario("uarm2-full-game", ["controller.gama=3"])
    assert len(err.value.lines) == 1
    assert "'gama'" in str(err.value) and "gamma, Q1, Q2, Q12, R" in str(err.value)
    with pytest.raises(ScenarioError, match="expected dotted.key=value"):
        apply_overrides({}, ["controller.gamma"])


def test_unknown_bundled_name_lists_the_bundled_names():
    with pytest.raises(ScenarioError) as err:
        load_scenario("uarm2-full-gmae")
    assert all(name in str(err.value) for name in BUNDLED)


# --- validation errors: one line each, naming the dotted path, the value and what is allowed ---


@pytest.mark.parametrize(
    "body, expected",
    [
        ('[controller]\nkind = "game"\ngamm = 3\n', ["controller.gamm", "unknown key", "gamma, Q1"]),
        ('[controller]\nkind = "game"\ngamma = "four"\n', ["controller.gamma", "valid number", "'four'"]),
        ('[controller]\nkind = "game"\ngamma = -1\n', ["controller.gamma", "greater than 0", "-1"]),
        ('[controller]\nkind = "pid"\n', ["controller.kind", "'pid'", "'game'", "'lpv'"]),
        ('[controller]\nkind = "game"\n[simulation]\ndt = 0.5\n', ["simulation.dt", "less than or equal to 0.1"]),
        ('[controller]\nkind = "game"\n[plant]\ncoulomb = [0.1, 0.2]\n', ["plant.coulomb", "2 values for 6 joints"]),
        ('[controller]\nkind = "game"\n[system]\npassive = [[3, 1]]\n', ["system.passive", "[3, 1]", "arms are 1..2"]),
        ('[controller]\nkind = "game"\n[task]\nx_start = [0.2, 0.35]\n', ["task.x_start", "3 numbers"]),
        ('[controller]\nkind = "hybrid"\n[squeeze]\nenabled = false\n', ["controller.kind", "squeeze.enabled"]),
        ('[controller]\nkind = "lpv"\nrho_bound = [0.1, 0.0, 9]\n', ["controller.rho_bound", "> 0"]),
        ('seed = 1.5\n[controller]\nkind = "game"\n', ["seed", "valid integer", "1.5"]),
    ],
)
def test_invalid_scenario_file_gives_one_clear_line(tmp_path, body, expected):
    with pytest.raises(ScenarioError) as err:
        load_scenario(_write(tmp_path, body))
    assert len(err.value.lines) == 1, err.value.lines
    for text in expected:
        assert text in str(err.value)
    assert str(err.value).startswith(str(tmp_path / "case.toml"))


def test_several_problems_give_one_line_each(tmp_path):
    with pytest.raises(ScenarioError) as err:
        load_scenario(_write(tmp_path, '[controller]\nkind = "game"\ngamma = 0\nR = "x"\n[task]\nduration = -1\n'))
    assert len(err.value.lines) == 3


def test_invalid_toml_and_missing_file_are_scenario_errors(tmp_path):
    with pytest.raises(ScenarioError, match="invalid TOML"):
        load_scenario(_write(tmp_path, "[controller\n"))
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "absent.toml")


def test_unreachable_task_names_the_time_and_the_arm():
    sc = load_scenario("uarm2-full-game", SHORT + ["task.x_end=[0.6, 0.4, 0]", "task.duration=0.05"])
    with pytest.raises(TaskPathError, match=r"t = 0\.\d+ s.*arm \d"):
        build_experiment(sc)


def test_near_singular_task_is_refused_with_the_threshold():
    sc = load_scenario("uarm2-full-game", SHORT + ["task.min_sigma=0.2"])  # the path keeps only ≈ 0.12
    with pytest.raises(TaskPathError, match="singular"):
        build_experiment(sc)
    check = check_task_path(nominal_system(sc), build_experiment(load_scenario("uarm2-full-game", SHORT)).task,
                            duration=5.0, min_sigma=0.03)
    assert min(check.min_sigma) == pytest.approx(0.118, abs=0.002)  # SPEC §1 geometry, uarm2.py docstring


def test_infeasible_gamma_is_a_synthesis_error():
    # game theory needs R < γ² I (SPEC §2): with R = I, γ = 0.9 has no solution.
    with pytest.raises(SynthesisError, match="R < γ²I"):
        build_experiment(load_scenario("uarm2-full-game", SHORT + ["controller.gamma=0.9"]))


def test_lpv_parameter_set_outside_the_workspace_is_refused_naming_rho_bound():
    sc = load_scenario("uarm2-full-lpv", SHORT + LPV_FAST + ["controller.rho_bound=[0.1, 0.1, 9]"])
    with pytest.raises(ScenarioError, match="controller.rho_bound"):
        build_experiment(sc)


# --- what the build makes of a scenario -------------------------------------------------------


def test_plant_truth_has_friction_and_parameter_error_and_the_model_does_not():
    sc = load_scenario("uarm2-under-game")
    nominal, truth = nominal_system(sc), plant_system(sc)
    ref = uarm2_system(underactuated=True)
    for a_nom, a_true, a_ref in zip(nominal.arms, truth.arms, ref.arms):
        assert a_nom.masses == a_ref.masses and a_nom.viscous == (0.0,) * 3 and a_nom.coulomb == (0.0,) * 3
        assert np.allclose(a_true.masses, 1.1 * np.asarray(a_ref.masses))
        assert np.allclose(a_true.inertias, 1.1 * np.asarray(a_ref.inertias))
        assert a_true.coulomb == (DEFAULT_COULOMB,) * 3 and a_true.viscous == (DEFAULT_VISCOUS,) * 3
        assert a_true.passive == a_nom.passive == a_ref.passive
    assert truth.obj.mass == pytest.approx(1.2 * ref.obj.mass)
    assert truth.obj.inertia == pytest.approx(1.2 * ref.obj.inertia)


def test_passive_pairs_and_underactuated_flag_combine():
    sc = load_scenario("uarm2-full-game", ["system.passive=[[2, 3]]", "system.underactuated=true",
                                           "squeeze.enabled=false"])
    assert list(nominal_system(sc).passive) == [True, False, False, False, False, True]


def test_explicit_arms_reproduce_the_preset(tmp_path):
    arm = ("lengths = [0.203, 0.203, 0.203]\nmasses = [0.85, 0.85, 0.625]\ncom = [0.096, 0.096, 0.077]\n"
           "inertias = [0.0075, 0.0075, 0.006]\n")
    body = (f'[controller]\nkind = "game"\n[system]\nelbows = [-1, 1]\n[[system.arms]]\nbase = [0, 0, 0]\n{arm}'
            f'[[system.arms]]\nbase = [0.45, 0, 0]\n{arm}'
            '[system.object]\nmass = 0.025\ninertia = 2.3e-5\ngrasps = [[-0.046, 0, 90], [0.046, 0, 90]]\n')
    explicit = nominal_system(load_scenario(_write(tmp_path, body)))
    preset = uarm2_system()
    assert explicit.elbows == preset.elbows
    for a, b in zip(explicit.arms, preset.arms):
        assert np.allclose(a.base, b.base) and a.lengths == b.lengths and a.masses == b.masses
    assert np.allclose(explicit.obj.grasps, preset.obj.grasps)  # degrees in TOML, radians inside


def test_no_disturbance_means_zero_tau_d():
    r = run_scenario(load_scenario("uarm2-full-computed-torque", SHORT + ["disturbance.kind=none"]))
    assert not r.arrays["tau_d"].any()
    r = run_scenario(load_scenario("uarm2-full-computed-torque", SHORT))
    assert r.arrays["tau_d"].any()


def test_lpv_run_reports_the_rho_and_rate_check():
    r = run_scenario(load_scenario("uarm2-under-lpv", _short("uarm2-under-lpv")))
    v = r.validity
    assert v["ok"] is (v["rho_in_P"]["ok"] and v["rate_within_nu"]["ok"])
    assert v["rho_in_P"]["bound"] == pytest.approx([0.08, 0.08, np.radians(9.0)])
    assert r.synthesis.synthesis.certificate.passed and r.synthesis.to_dict()["certificate"]["passed"]
    assert run_scenario(load_scenario("uarm2-under-game", SHORT)).validity is None


def test_parse_scenario_fills_the_name_only_when_loaded_from_a_file():
    sc = parse_scenario({"controller": {"kind": "game"}})
    assert sc.name is None and sc.controller.gamma == 4.0  # paper §6.1 defaults


# --- calibration (short horizon: the procedure, not the fitted value) ------------------------


def _targets(sc, compensated, residual):
    ix = run_with_friction(sc, compensated, residual).indexes
    return {"L2_x": ix.L2_x, "E_tau": ix.E_tau}


def test_calibration_recovers_known_levels_from_a_target_the_model_produced():
    """Fit recovery: targets made by the model itself at known (ĉ, r) give back ĉ and r."""
    sc = load_scenario("uarm2-full-game", ["simulation.duration=1.0"])
    truth = (0.03, 0.008)
    targets = _targets(sc, *truth)
    # 1 s is too short to judge stalling against the whole path, hence min_path_fraction=0.
    fit = calibrate_friction(scenario=sc, targets=targets, upper=0.01, xtol=1e-10, min_path_fraction=0.0)
    assert fit.compensated_coulomb == pytest.approx(truth[0], rel=1e-4)
    assert fit.residual_coulomb == pytest.approx(truth[1], rel=1e-4)
    assert fit.L2_x == pytest.approx(targets["L2_x"], rel=1e-6)
    assert fit.E_tau == pytest.approx(targets["E_tau"], rel=1e-6)
    assert len(fit.evaluations) >= 4 and fit.duration == 1.0
    text = calibration_toml(fit)
    assert "fitted by coopmanip calibrate on" in text and 'fitted = ["L2_x", "E_tau"]' in text


def test_the_two_levels_are_nearly_separable():
    """SPEC §6: the residual sets the tracking error, the compensated level the torque. Elasticities
    (d ln index / d ln level, by a 10 % step) over the full 5 s near the calibrated levels."""
    sc = load_scenario("uarm2-full-game")
    c, r = 0.036, 0.011  # near the bundled fit; the property, not the values, is tested
    base = run_with_friction(sc, c, r).indexes
    more_c, more_r = run_with_friction(sc, 1.1 * c, r).indexes, run_with_friction(sc, c, 1.1 * r).indexes
    el = lambda a, b: np.log(a / b) / np.log(1.1)  # noqa: E731
    assert abs(el(more_c.L2_x, base.L2_x)) < el(more_r.L2_x, base.L2_x) / 5
    assert 0 < el(more_r.E_tau, base.E_tau) < el(more_c.E_tau, base.E_tau) / 3


def test_calibration_refuses_a_fit_that_stalls_the_robot():
    sc = load_scenario("uarm2-full-game", ["simulation.duration=1.0"])
    targets = _targets(sc, 0.03, 0.05)  # a large residual: the object lags far behind after 1 s
    with pytest.raises(CalibrationError, match="stalls"):
        calibrate_friction(scenario=sc, targets=targets, upper=0.01, xtol=1e-6, min_path_fraction=0.9)


def test_calibration_refuses_a_tracking_target_below_the_floor():
    sc = load_scenario("uarm2-full-game", ["simulation.duration=1.0"])
    with pytest.raises(CalibrationError, match="no residual friction already reaches"):
        calibrate_friction(scenario=sc, targets={"L2_x": 1e-9, "E_tau": 0.1}, min_path_fraction=0.0)


def test_with_friction_sets_plant_and_compensation():
    sc = with_friction(load_scenario("uarm2-under-game"), 0.03, 0.01)
    truth = plant_system(sc)
    assert all(a.coulomb == (pytest.approx(0.04),) * 3 for a in truth.arms)
    assert sc.compensation.coulomb == 0.03 and sc.compensation.enabled


def test_default_friction_is_the_recorded_calibration():
    # The defaults must still reproduce the fit they were calibrated to (calibration.toml): one
    # full-length run of the reference case gives both fitted numbers.
    from coopmanip.experiments.scenario import DEFAULT_COMPENSATION_COULOMB, FRICTION_CALIBRATION

    cal = FRICTION_CALIBRATION
    assert DEFAULT_COMPENSATION_COULOMB == cal["compensated_coulomb"]
    assert DEFAULT_COULOMB == cal["compensated_coulomb"] + cal["residual_coulomb"]
    r = run_scenario(load_scenario(cal["scenario"]))
    for index in cal["fitted"]:
        assert getattr(r.indexes, index) == pytest.approx(cal["targets"][index], rel=1e-3)


def test_lpv_evaluation_time_is_configuration():
    """A(ρ)'s reference instant (SPEC §2: mid-path by default) is a scenario key, range-checked."""
    from coopmanip.controllers.design import quasi_lpv_a
    from coopmanip.experiments.build import build_task, nominal_system

    sc = load_scenario("uarm2-full-lpv", ["controller.evaluation_time=1.0"])
    assert sc.controller.evaluation_time == 1.0
    nominal, task = nominal_system(sc), build_task(sc)
    # at t = 1 s the reference speed differs from mid-path, so A(0) differs
    assert not np.allclose(quasi_lpv_a(nominal, task, at_time=1.0)(np.zeros(3)), quasi_lpv_a(nominal, task)(np.zeros(3)))
    with pytest.raises(ScenarioError, match="controller.evaluation_time"):
        load_scenario("uarm2-full-lpv", ["controller.evaluation_time=9"])
