"""``[controller] error_poles = [a, b]`` (SPEC §8): every controller's weights sized from the nominal model
so that the nominal closed loop's error dynamics are (s + a)(s + b) on every object coordinate.

Oracle: the Jacobian of the closed-loop x̃-dynamics (the controller's torques into the nominal plant, no
disturbance, no friction feedforward), computed by central differences at a point on the task; its
eigenvalues are −a and −b, each n times. What limits the match:

* computed torque and hybrid: nothing but the differences (the inverse dynamics cancel the nominal plant);
* game theory: M̄⁻¹C̄ (≈ 0.06 s⁻¹ on the paths here) and, away from the sizing point x*, M̄'s change:
  the velocity poles are b·eig(M̄(x)⁻¹M̄(x*)), bounded below from the inertia along the task;
* quasi-LPV: the synthesis lands on the double-integrator gains of ``error_weights`` within a few
  tenths of a per cent (controllers/design.py), and A(ρ) keeps −M̄⁻¹C̄.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import coopmanip
from helpers import BUG, cli
from coopmanip.controllers.cooperative import Measurement
from coopmanip.controllers.design import inertia_along_task, lpv_pole_floor
from coopmanip.experiments.build import build_controller, build_design
from coopmanip.experiments.scenario import ScenarioError, load_scenario
from coopmanip.experiments.synthesis import pole_sizing
from coopmanip.plant import Plant

SCENARIOS = Path(coopmanip.__file__).parent / "scenarios"
CONTROLLER = re.compile(r"\[controller\][^\n]*\n(?:.*\n)*?(?=\n\[squeeze\])")


def _scenario_file(tmp_path, bundled: str, controller: str, name: str = "poles.toml"):
    """The bundled scenario ``bundled`` with its ``[controller]`` table replaced by ``controller``."""
    text = (SCENARIOS / f"{bundled}.toml").read_text()
    text, count = CONTROLLER.subn("[controller]\n" + controller.strip() + "\n", text)
    assert count == 1
    path = tmp_path / name
    path.write_text(text)
    return path


def _closed_loop(path, overrides=()):
    """(design, controller, nominal plant) of the scenario at ``path``: no disturbance, no friction feedforward."""
    scenario = load_scenario(path, ["compensation.enabled=false", *overrides])
    design = build_design(scenario)
    controller = build_controller(scenario, design.nominal, design.task, design.synthesis)
    return design, controller, Plant(design.nominal)


def _error_rate(design, controller, plant, t: float):
    """x̃ ↦ dx̃/dt at time t, x̃ = [ė; e], the controller's torque applied to the nominal plant."""
    n, m = design.nominal.n, design.nominal.m
    task = design.task
    ref = task.reference(t)
    x_d, dx_d, ddx_d = (np.asarray(r, dtype=float) for r in ref)

    def rate(xt):
        de, e = xt[:n], xt[n:]
        state = plant.initial_state(x_d + e, dx_d + de, t)
        out = controller.step(Measurement(t, state.q, state.dq, np.zeros((m, n))), controller.initial_integral(),
                              reference=(x_d, dx_d, ddx_d))
        acc = plant.outputs(state, out.tau)
        assert not np.any(acc.tau_friction), "the nominal plant has no friction"
        return np.concatenate([acc.ddx_o - ddx_d, de])

    return rate


def _jacobian(rate, n: int, h: float = 1e-6) -> np.ndarray:
    J = np.empty((2 * n, 2 * n))
    for j in range(2 * n):
        d = np.zeros(2 * n)
        d[j] = h
        J[:, j] = (rate(d) - rate(-d)) / (2 * h)
    return J


def _poles(design, controller, plant, t):
    n = design.nominal.n
    return np.sort(-np.linalg.eigvals(_jacobian(_error_rate(design, controller, plant, t), n)).real), n


PLANAR = {
    "game": ("uarm2-under-game", 'kind = "game"\ngamma = 4.0\nerror_poles = [10.0, 40.0]'),
    "hybrid": ("uarm2-under-hybrid", 'kind = "hybrid"\nerror_poles = [10.0, 40.0]'),
    "computed-torque": ("uarm2-full-computed-torque", 'kind = "computed-torque"\nerror_poles = [10.0, 40.0]'),
}


@pytest.mark.parametrize("kind", sorted(PLANAR))
def test_planar_error_poles_place_the_linearised_nominal_loop(tmp_path, kind):
    bundled, table = PLANAR[kind]
    design, controller, plant = _closed_loop(_scenario_file(tmp_path, bundled, table))
    t_star = design.synthesis.sizing.time
    poles, n = _poles(design, controller, plant, t_star)
    # PD: exact up to the differences; game theory: up to M̄⁻¹C̄ at the sizing point (< 0.5 % of b here)
    tol = 1e-4 if kind != "game" else 0.005
    np.testing.assert_allclose(poles, [10.0] * n + [40.0] * n, rtol=tol)


def test_spatial_game_error_poles_at_the_sizing_point_and_within_the_inertia_spread(tmp_path):
    path = _scenario_file(tmp_path, "ur5e-under-game", 'kind = "game"\ngamma = 4.0\nerror_poles = [10.0, 40.0]')
    design, controller, plant = _closed_loop(path)
    sizing = design.synthesis.sizing
    poles, n = _poles(design, controller, plant, sizing.time)
    np.testing.assert_allclose(poles, [10.0] * n + [40.0] * n, rtol=0.005)
    # at the start the velocity poles move with M̄: b·eig(M̄(0)⁻¹M̄(x*)), and M̄⁻¹C̄ = 0 there (at rest)
    M0 = inertia_along_task(design.nominal, design.task, [0.0])[0]
    spread = np.sort(np.linalg.eigvals(np.linalg.solve(M0, sizing.inertia)).real) * 40.0
    poles0, _ = _poles(design, controller, plant, 0.0)
    np.testing.assert_allclose(poles0[:n], 10.0, rtol=1e-4)
    np.testing.assert_allclose(poles0[n:], spread, rtol=1e-3)
    assert not np.allclose(spread, 40.0, rtol=1e-3), "M̄ changes along this task: the test must see it"


@pytest.mark.slow
def test_planar_lpv_error_poles_place_the_linearised_nominal_loop(tmp_path, module_synthesis_cache):
    path = _scenario_file(tmp_path, "uarm2-under-lpv", 'kind = "lpv"\ngrid_points = 2\n'
                          'rho_bound = [0.08, 0.08, 9.0]\nrate_bound = [0.06, 0.06, 6.0]\nerror_poles = [5.0, 40.0]')
    scenario = load_scenario(path, ["compensation.enabled=false"])
    design = build_design(scenario, cache_dir=module_synthesis_cache)
    controller = build_controller(scenario, design.nominal, design.task, design.synthesis)
    poles, n = _poles(design, controller, Plant(design.nominal), design.synthesis.sizing.time)
    # γ = backoff·γ_min ≈ 1.2 as sized, but the LMIs hold over the whole grid P with a floor on X: the
    # gains are not exactly the nominal double integrator's (measured: poles 4.9 and 40.8-41.5 s⁻¹)
    np.testing.assert_allclose(poles, [5.0] * n + [40.0] * n, rtol=0.05)


@pytest.mark.slow
def test_error_decays_at_the_predicted_rate(tmp_path):
    """A short closed loop from a 1 cm error in x: e(t) = e0 (b e^{-at} − a e^{-bt})/(b − a), ė(0) = 0."""
    a, b = 5.0, 20.0
    path = _scenario_file(tmp_path, "uarm2-full-computed-torque", f'kind = "computed-torque"\nerror_poles = [{a}, {b}]')
    design, controller, plant = _closed_loop(path)
    n, m = design.nominal.n, design.nominal.m
    dt, e0 = controller.dt, 0.01
    x_d, dx_d, _ = design.task.reference(0.0)
    state = plant.initial_state(np.asarray(x_d) + np.array([e0, 0.0, 0.0]), dx_d, 0.0)
    integral = controller.initial_integral()
    errors, times = [], []
    for k in range(int(round(0.6 / dt))):
        t = k * dt
        ref = design.task.reference(t)
        out = controller.step(Measurement(t, state.q, state.dq, np.zeros((m, n))), integral, reference=ref)
        errors.append(state.x_o - np.asarray(ref[0]))
        times.append(t)
        state = plant.step(state, out.tau, dt)
    t = np.array(times)
    predicted = e0 * (b * np.exp(-a * t) - a * np.exp(-b * t)) / (b - a)
    errors = np.array(errors)
    # zero-order hold at 1 ms against poles of 5 and 20 s⁻¹: a few per cent of e0 at most
    assert np.max(np.abs(errors[:, 0] - predicted)) < 0.03 * e0
    assert np.max(np.abs(errors[:, 1:])) < 0.03 * e0


# --- the sizing itself -------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(a=st.floats(0.1, 500.0), b=st.floats(0.1, 500.0))
def test_pd_and_game_weights_from_any_poles(uarm_design, a, b):
    spec_pd, spec_game, nominal, task = uarm_design
    _, fields = pole_sizing(spec_pd.model_copy(update={"error_poles": (a, b)}), nominal, task)
    assert fields["kp"] == pytest.approx(a * b) and fields["kd"] == pytest.approx(a + b)
    sizing, fields = pole_sizing(spec_game.model_copy(update={"error_poles": (a, b)}), nominal, task)
    assert fields["Q2"] / fields["Q1"] == pytest.approx(a)
    # M̄(x*)⁻¹R⁻¹ = b I: the velocity loop of eqs. (25), (28) at the sizing point
    np.testing.assert_allclose(np.linalg.solve(sizing.inertia, np.linalg.inv(fields["R"])), b * np.eye(3),
                               atol=1e-9 * b)


@pytest.fixture(scope="module")
def uarm_design():
    from coopmanip.experiments.build import build_task, nominal_system

    pd = load_scenario("uarm2-full-computed-torque")
    game = load_scenario("uarm2-under-game")
    return pd.controller, game.controller, nominal_system(game), build_task(game)


@settings(max_examples=40, deadline=None)
@given(a=st.floats(0.5, 200.0), ratio=st.floats(1.0, 20.0))
def test_lpv_refuses_poles_its_level_cannot_place(tmp_path_factory, a, ratio):
    b = a * ratio
    spec = load_scenario("uarm2-under-lpv").controller.model_copy(update={"error_poles": (a, b)})
    from coopmanip.experiments.build import build_task, nominal_system

    scenario = load_scenario("uarm2-under-lpv")
    nominal, task = nominal_system(scenario), build_task(scenario)
    if spec.backoff >= lpv_pole_floor(a, b):
        _, fields = pole_sizing(spec, nominal, task)
        s = math.sqrt(1 - spec.backoff**-2)
        assert fields["position_weight"] == pytest.approx(a * b * s)
        # the double integrator's k_d² = (w_v² + 2 k_p)/s² gives back a + b
        kp = fields["position_weight"] / s
        assert math.sqrt(fields["velocity_weight"] ** 2 + 2 * kp) / s == pytest.approx(a + b)
    else:
        with pytest.raises(ScenarioError, match=r"controller\.error_poles.*controller\.backoff"):
            pole_sizing(spec, nominal, task)


# --- bad input ---------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["[0, 40]", "[-1, 40]", "[10]", "10", "[10, 20, 30]", "[[10, 1], [40, 0]]",
                                   "[nan, 40]", "[inf, 40]", "['10', 40]", "[true, 40]"])
def test_bad_error_poles_name_the_field(value):
    code, out, err = cli(["synthesize", "uarm2-under-lpv", "--set", f"controller.error_poles={value}"])
    assert code == 2 and not out
    assert len(err.strip().splitlines()) == 1 and "controller.error_poles" in err and BUG not in err


@pytest.mark.parametrize("bundled, field", [("uarm2-under-game", "controller.R"),
                                            ("uarm2-full-computed-torque", "controller.kp")])
def test_error_poles_with_explicit_weights_names_both(bundled, field):
    code, out, err = cli(["synthesize", bundled, "--set", "controller.error_poles=[10, 40]"])
    assert code == 2 and not out
    line = err.strip()
    assert len(line.splitlines()) == 1 and "controller.error_poles" in line and field in line


def test_synthesize_prints_the_sizing(tmp_path):
    path = _scenario_file(tmp_path, "uarm2-under-hybrid", 'kind = "hybrid"\nerror_poles = [10.0, 40.0]')
    code, out, err = cli(["synthesize", path])
    assert code == 0, err
    assert "kp = ab = 400 1/s^2, kd = a + b = 50 1/s" in out
    assert re.search(r"M-bar along the task: diagonal min \[[^\]]+\], max \[[^\]]+\]; eigenvalues in", out)
    assert "kp = [400.0, 400.0, 400.0]" in out


@settings(max_examples=100, deadline=None)
@given(a=st.floats(allow_nan=True, allow_infinity=True), b=st.floats(allow_nan=True, allow_infinity=True))
def test_error_poles_are_two_finite_positive_numbers(a, b):
    from pydantic import ValidationError

    from coopmanip.experiments.scenario import HybridSpec

    ok = all(math.isfinite(v) and 0 < v <= 1e6 for v in (a, b))
    if ok:
        assert HybridSpec.model_validate({"kind": "hybrid", "error_poles": [a, b]}).error_poles == (a, b)
    else:
        with pytest.raises(ValidationError, match="error_poles"):
            HybridSpec.model_validate({"kind": "hybrid", "error_poles": [a, b]})


def test_game_poles_its_gamma_cannot_take_name_error_poles(tmp_path):
    """R = (b M̄)⁻¹ must stay below γ² I: a slow velocity pole on the light roll axis of the UR5e pair
    (M̄ ≈ 0.008 kg m², b = 2 s⁻¹: R ≈ 60 > γ² = 16) is refused naming the field."""
    path = _scenario_file(tmp_path, "ur5e-under-game", 'kind = "game"\ngamma = 4.0\nerror_poles = [1.0, 2.0]')
    code, out, err = cli(["synthesize", path])
    assert code == 2 and not out
    assert len(err.strip().splitlines()) == 1 and "controller.error_poles" in err and "gamma" in err


@pytest.mark.slow
def test_spatial_lpv_error_poles_place_the_linearised_nominal_loop(tmp_path, module_synthesis_cache):
    """The UR5e pair scheduled on x: the gains land within 0.2 % of (k_p, k_d) = (500, 60) (measured), so the
    poles within 1 % of 10 and 50 s⁻¹."""
    table = ('kind = "lpv"\nschedule = ["x"]\nrho_bound = [0.05]\nrate_bound = [0.06]\ngrid_points = 3\n'
             'error_poles = [10.0, 50.0]')
    scenario = load_scenario(_scenario_file(tmp_path, "ur5e-under-lpv", table))
    design = build_design(scenario, cache_dir=module_synthesis_cache)
    controller = build_controller(scenario, design.nominal, design.task, design.synthesis)
    poles, n = _poles(design, controller, Plant(design.nominal), design.synthesis.sizing.time)
    np.testing.assert_allclose(poles, [10.0] * n + [50.0] * n, rtol=0.01)
