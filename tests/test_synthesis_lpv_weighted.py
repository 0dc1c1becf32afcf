"""The weighted quasi-LPV design of the bundled spatial cases (ur5e-full-lpv, ur5e-under-lpv),
checked by oracles from theory.

* the weights are the ones the design rule gives for the game-theory design's error poles, and
  the synthesised gain has that stiffness (k_p = a·b) and the damping the rule predicts;
* the certificate: eq. (19) re-evaluated here with numpy at the solution, on the synthesis
  grid and on a grid four times as dense, in the problem's own coordinates and in the scaled
  ones the solver used (a congruence: the same signs);
* the bounded real lemma for the weighted output z = [C1 x̃; u] at frozen ρ, by Hamiltonian
  bisection (:mod:`coopmanip.synthesis.checks`) and by simulating the frozen loop;
* both bundled cases load, synthesise (the second one from the cache: the same problem) and
  run 0.3 s with the box within the peak-error bound of the designed loop (derived in
  :func:`_peak_error_bound`).

The synthesis runs once per session (≈ 5 s, module-scoped cache folder).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

pytest.importorskip("pinocchio")

from coopmanip.controllers.design import error_input_matrix, error_weights, quasi_lpv_a, weight_scaling  # noqa: E402
from coopmanip.experiments.build import build_design, build_experiment  # noqa: E402
from coopmanip.experiments.run import lpv_validity, run_experiment  # noqa: E402
from coopmanip.experiments.scenario import LpvSpec, ScenarioError, load_scenario  # noqa: E402
from coopmanip.experiments.synthesis import lpv_weights  # noqa: E402
from coopmanip.model.system import chain_terms, reduced_dynamics  # noqa: E402
from coopmanip.synthesis.cache import cache_key  # noqa: E402
from coopmanip.synthesis.checks import hinf_norm  # noqa: E402
from coopmanip.synthesis.errors import SynthesisError  # noqa: E402
from coopmanip.synthesis.lpv import (  # noqa: E402
    LpvOptions,
    constant_basis,
    grid_points,
    lmi_max_eigenvalue,
    lpv_problem,
    sign_combinations,
    synthesize_lpv,
)

CASES = ("ur5e-full-lpv", "ur5e-under-lpv")
B6 = error_input_matrix(6)
#: The game-theory design's error poles (ur5e-full-game.toml: Q2/Q1 and R⁻¹/M̄), x, y, z, roll, pitch, yaw.
POSITION_POLE = np.full(6, 10.0)
VELOCITY_POLE = np.array([40.0, 40.0, 40.0, 500.0, 40.0, 40.0])
STIFFNESS = POSITION_POLE * VELOCITY_POLE  # k_p = a·b, s⁻²


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("lpv-weighted")


@pytest.fixture(scope="module")
def designs(cache_dir):
    """Both bundled cases built in order, in one cache folder."""
    return {name: build_design(load_scenario(name), cache_dir=cache_dir) for name in CASES}


@pytest.fixture(scope="module")
def design(designs):
    return designs["ur5e-full-lpv"].synthesis


@pytest.fixture(scope="module")
def a_of_rho(designs, design):
    d = designs["ur5e-full-lpv"]
    return quasi_lpv_a(d.nominal, d.task, schedule=design.rho_indices)


def _gamma_slack(gamma: float) -> float:
    return math.sqrt(1.0 - gamma**-2)


# ---------------------------------------------------------------- the rule and the weights


@pytest.mark.parametrize("gamma", [1.05, 1.2, 2.0, 10.0])
def test_error_weights_invert_the_pole_relations(gamma):
    """k_p = w_p/s, k_d² = (w_v² + 2k_p)/s² (s² = 1 − γ⁻²) give back a·b and a + b where the
    rule can reach them; where it cannot, w_v = 0, the stiffness is kept and k_d is H∞'s least."""
    s = _gamma_slack(gamma)
    a, b = np.meshgrid([1.0, 10.0, 30.0], [2.0, 40.0, 500.0])
    a, b = a.ravel(), b.ravel()
    w_v, w_p = error_weights(a, b, gamma=gamma)
    kp, kd = w_p / s, np.sqrt(w_v**2 + 2 * w_p / s) / s
    np.testing.assert_allclose(kp, a * b, rtol=1e-14)
    reachable = s**2 * (a + b) ** 2 >= 2 * a * b
    np.testing.assert_allclose(kd[reachable], (a + b)[reachable], rtol=1e-12)
    assert np.all(w_v[~reachable] == 0.0)
    np.testing.assert_allclose(kd[~reachable], np.sqrt(2 * a * b)[~reachable] / s, rtol=1e-14)


def test_error_weights_refuse_what_has_no_design():
    with pytest.raises(ValueError, match="gamma must be > 1"):
        error_weights(10.0, 40.0, gamma=1.0)
    with pytest.raises(ValueError, match="error poles must be > 0"):
        error_weights(0.0, 40.0)


def test_bundled_cases_carry_the_weights_of_the_game_designs_stiffness():
    """position_weight = a·b·√(1 − 1.2⁻²) for the game design's poles, to the 0.1 written in the
    file; velocity_weight 0 (the rule's for 10/40 s⁻¹; for roll a choice, see the TOML)."""
    _, w_p = error_weights(POSITION_POLE, VELOCITY_POLE, gamma=1.2)
    for name in CASES:
        c = load_scenario(name).controller
        assert c.kind == "lpv" and c.schedule == ["x"] and c.grid_points == 3
        assert c.velocity_weight == 0.0
        np.testing.assert_allclose(c.position_weight, w_p, atol=0.05)
        C1, scale = lpv_weights(c, 6)
        np.testing.assert_array_equal(C1, np.diag(np.r_[np.zeros(6), c.position_weight]))
        np.testing.assert_array_equal(scale, weight_scaling(c.position_weight))


def test_default_weights_are_the_papers_identity_without_scaling():
    C1, scale = lpv_weights(LpvSpec(kind="lpv"), 3)
    np.testing.assert_array_equal(C1, np.eye(6))
    assert scale is None


# ---------------------------------------------------------------- the design and its certificate


def test_second_case_is_the_same_problem_from_the_cache(designs):
    """The passive joint does not enter A(ρ) of eq. (22): one synthesis serves both cases."""
    full, under = (designs[n].synthesis.synthesis for n in CASES)
    assert not full.cache_hit and under.cache_hit
    np.testing.assert_array_equal(full.X_basis, under.X_basis)


def test_weighted_design_is_certified_and_reports_its_gamma(design):
    syn = design.synthesis
    o = syn.options
    assert design.schedule == ("x",) and syn.n_lmis == 3 * 2
    assert syn.certificate.passed and syn.certificate.n_failed_dense == 0
    assert 1.0 < syn.gamma_min <= syn.gamma <= o.backoff * syn.gamma_min * (1 + 1e-9)
    np.testing.assert_array_equal(o.state_scale, weight_scaling(np.diag(syn.C1)[6:]))
    # scaled coordinates: the floor on X_s is far from binding, so γ_min ≈ 1 (the rule's assumption)
    assert syn.epsilon > 10 * o.x_min and syn.gamma_min < 1.001
    d = syn.to_dict()
    assert d["options"]["state_scale"] == list(o.state_scale) and d["C1"] == syn.C1.tolist()


def test_gain_has_the_game_designs_stiffness_and_the_predicted_damping(design, a_of_rho):
    """At ρ = 0: k_p = a·b (400 s⁻², roll 5000 s⁻²) and k_d = √(2 k_p)/s (w_v = 0), each within
    0.5 % (the back-off lands on the central solution of the double integrator; A(ρ)'s velocity
    block, 0.06 s⁻¹, and the coupling through the one floor on X move it by ≈ 0.2 %); cross gains
    below 0.5 % of the diagonal; every coordinate's loop overdamped (k_d² > 4k_p: the peak-error
    bound of the run below needs it) and the 12 poles those loops' (the five coordinates that
    share a pole pair split into complex pairs by the cross gains, by < 0.1 %)."""
    syn = design.synthesis
    F = syn.gain(np.zeros(1))
    kd, kp = -np.diag(F[:, :6]), -np.diag(F[:, 6:])
    s = _gamma_slack(syn.gamma)
    np.testing.assert_allclose(kp, STIFFNESS, rtol=5e-3)
    np.testing.assert_allclose(kd, np.sqrt(2 * kp) / s, rtol=5e-3)
    off = np.abs(F).copy()
    off[np.arange(6), np.arange(6)] = off[np.arange(6), 6 + np.arange(6)] = 0.0
    assert off[:, 6:].max() < 5e-3 * kp.min() and off[:, :6].max() < 5e-3 * kd.min()
    assert np.all(kd**2 > 4 * kp)
    poles = np.sort_complex(np.linalg.eigvals(a_of_rho(np.zeros(1)) + B6 @ F))
    per_axis = np.sort(np.concatenate([np.roots([1.0, d, p]) for d, p in zip(kd, kp)]).real)
    assert np.all(poles.real < 0) and np.abs(poles.imag).max() < 1e-3 * np.abs(poles).min()
    np.testing.assert_allclose(np.sort(poles.real), per_axis, rtol=2e-3)


def _lmi_max(syn, a_of_rho, points, *, scaled: bool):
    """Largest eigenvalue of eq. (19) over ``points`` and all rate vertices, assembled here."""
    d = np.asarray(syn.options.state_scale) if scaled else np.ones(12)
    A = np.array([a_of_rho(r) for r in points]) / d[:, None] * d[None, :]
    X = np.array([syn.X(r) for r in points]) / d[:, None] / d[None, :]
    dX = np.array([syn.dX(r) for r in points]) / d[:, None] / d[None, :]
    mats = dict(B1=syn.B1 / d[:, None], B2=syn.B2 / d[:, None], C1=syn.C1 * d, C2=syn.C2 * d)
    return lmi_max_eigenvalue(A[:, None], X[:, None], dX[:, None], **mats, gamma=syn.gamma,
                              rate_bounds=syn.options.rate_bounds, signs=sign_combinations(points.shape[1])[None])


def test_lmis_hold_on_a_grid_four_times_as_dense_in_both_coordinates(design, a_of_rho):
    """9 points on P = ±0.05 m (the synthesis grid is 3, the solver's check 5), both rate signs.
    Scaled (the solver's coordinates): below −1e-5, the size of the back-off's slack; unscaled, the
    congruence D·(19)·D: negative too, its eigenvalues shrunk by D² (down to ω⁻³ ≈ 7e-6)."""
    syn = design.synthesis
    o = syn.options
    dense = grid_points(o.rho_lower, o.rho_upper, 9)
    assert _lmi_max(syn, a_of_rho, dense, scaled=True) < -1e-5
    assert _lmi_max(syn, a_of_rho, dense, scaled=False) < 0.0
    assert min(np.linalg.eigvalsh(syn.X(r))[0] for r in dense) > 0.0


def test_frozen_rho_weighted_output_meets_gamma(design, a_of_rho):
    """Bounded real lemma with the weights: ‖T_zw‖∞ ≤ γ for ẋ = (A + B2F)x + B1w, z = [C1 x; F x]
    (Hamiltonian bisection, rtol 1e-7); and the ratio ‖z‖₂/‖w‖₂ measured on the frozen loop's
    response to a 4 s step of w along z (DC is where the gain peaks: u = −w there), ≤ γ."""
    syn = design.synthesis
    o = syn.options
    for rho in np.r_[grid_points(o.rho_lower, o.rho_upper, 5), [[0.0123], [-0.037]]]:
        F = syn.gain(rho)
        A_cl = a_of_rho(rho) + B6 @ F
        C_z = np.vstack([syn.C1, F])
        norm = hinf_norm(A_cl, B6, C_z)
        assert 1.0 < norm <= syn.gamma * (1 + 1e-6), rho
    t = np.linspace(0.0, 4.0, 40001)
    w = np.zeros((t.size, 6))
    w[:, 2] = 1.0  # m/s², the order of the gravity error M̄⁻¹Δḡ
    _, _, x = signal.lsim((A_cl, B6, np.eye(12), np.zeros((12, 6))), w, t)
    z = x @ C_z.T
    ratio = math.sqrt(np.trapezoid(np.sum(z**2, axis=1), t) / np.trapezoid(np.sum(w**2, axis=1), t))
    assert 1.0 < ratio <= norm * (1 + 1e-3)  # trapezoid rule at 0.1 ms against poles ≤ 147 s⁻¹


# ---------------------------------------------------------------- short closed-loop runs


def _peak_error_bound(exp, arrays) -> np.ndarray:
    """Per coordinate, the largest |x_o − x_o^d| the designed loop allows over the run.

    The law makes the error ë = M̄_t⁻¹M̄ u − M̄⁻¹C̄ ė + w with u = F x̃ (M̄ the nominal, M̄_t the
    plant's reduced inertia): per coordinate the loop ë + κk_d ė + κk_p e = w_i, κ = (M̄_t⁻¹M̄)_ii
    (0.84–0.91 for the +10–20 % masses), overdamped (ζ = 1.28 √κ > 1). Its impulse response is
    then nonnegative and integrates to its DC gain 1/(κk_p), so from rest |e_i(t)| ≤
    sup|w_i| / (κ k_p,i) for any disturbance. w is bounded from the models at the start pose (the
    path moves < 1 mm in 0.3 s): the gravity error |M̄_t⁻¹(ḡ − ḡ_t)| plus |M̄_t⁻¹B_qᵀ| times the
    largest joint torques the plant adds, Coulomb + viscous·max|q̇| + max|τ_d| of the run.
    Neglected: the cross gains (< 0.5 %), A at the actual state and the zero-order hold.
    """
    x0, dx0, _ = exp.task.reference(0.0)
    nominal, truth = (reduced_dynamics(chain_terms(s, x0, dx0)) for s in (exp.nominal, exp.truth))
    B_q = chain_terms(exp.truth, x0, dx0).B[6:]
    Mt_inv = np.linalg.inv(truth.M)
    coulomb = np.concatenate([arm.coulomb for arm in exp.truth.arms])
    viscous = np.concatenate([arm.viscous for arm in exp.truth.arms])
    tau = coulomb + viscous * np.abs(arrays["dq"]).max(axis=0) + np.abs(arrays["tau_d"]).max(axis=0)
    w_bound = np.abs(Mt_inv @ (nominal.g - truth.g)) + np.abs(Mt_inv @ B_q.T) @ tau
    kappa = np.diag(Mt_inv @ nominal.M)
    syn = exp.synthesis.synthesis
    kp = -np.diag(syn.gain(np.zeros(syn.options.n_params))[:, 6:])
    return w_bound / (kappa * kp)


@pytest.mark.parametrize("name", CASES)
def test_short_run_tracks_within_the_designs_peak_error_bound(name, cache_dir):
    """0.3 s of the bundled case (plant with its parameter error, friction and joint disturbance):
    the box's error within the design's bound on every coordinate, that bound itself of the
    order the game design reaches (≤ 5 mm, ≤ 1.5°), and ρ in P, |ρ̇| ≤ ν."""
    exp = build_experiment(load_scenario(name, ["simulation.duration=0.3"]), cache_dir=cache_dir)
    result = run_experiment(exp)
    a = result.arrays
    error = np.abs(a["x_o"] - a["x_o_des"]).max(axis=0)
    bound = _peak_error_bound(exp, a)
    assert np.all(error <= bound), (error, bound)
    assert bound[:3].max() < 5e-3 and bound[3:].max() < math.radians(1.5)
    validity = lpv_validity(a, *exp.synthesis.bounds, columns=exp.synthesis.rho_indices)
    assert validity["ok"], validity


# ---------------------------------------------------------------- the scaling and the cache key


def _toy_problem(C1, scale=None):
    """The UR5e error model frozen at its mid-path A (constant basis, 2 points): solved in < 1 s."""
    A = np.zeros((12, 12))
    A[6:, :6] = np.eye(6)
    A[:6, :6] = -0.05 * np.eye(6)
    opts = LpvOptions(rho_lower=(-0.05,), rho_upper=(0.05,), rate_bounds=(0.06,), grid_points=2,
                      basis=constant_basis(), state_scale=scale)
    return lambda r: A, dict(B1=B6, B2=B6, C1=C1, C2=np.zeros((6, 12)), options=opts)


def test_unit_state_scale_is_no_scaling_bit_for_bit():
    a, kw = _toy_problem(np.eye(12))
    plain = synthesize_lpv(a, **kw)
    a, kw = _toy_problem(np.eye(12), scale=(1.0,) * 12)
    ones = synthesize_lpv(a, **kw)
    np.testing.assert_array_equal(plain.X_basis, ones.X_basis)
    assert plain.gamma == ones.gamma and plain.gain_norm == ones.gain_norm


def test_the_weights_and_the_scaling_are_in_the_cache_key():
    keys = set()
    for C1, scale in ((np.eye(12), None), (np.diag(np.r_[np.zeros(6), np.full(6, 4.0)]), None),
                      (np.diag(np.r_[np.zeros(6), np.full(6, 4.0)]), tuple(weight_scaling(np.full(6, 4.0))))):
        a, kw = _toy_problem(C1, scale)
        options = kw.pop("options")
        keys.add(cache_key(lpv_problem(a, **kw, options=options), {"v": "1"}))
    assert len(keys) == 3


def test_bad_state_scale_is_refused():
    with pytest.raises(SynthesisError, match="state_scale must be > 0"):
        LpvOptions(state_scale=(1.0, 0.0))
    a, kw = _toy_problem(np.eye(12), scale=(1.0,) * 6)
    with pytest.raises(SynthesisError, match="state_scale has 6 entries for N = 12 states"):
        synthesize_lpv(a, **kw)


@pytest.mark.parametrize(
    "override, expected",
    [
        ("controller.position_weight=[1, 2, 3]", "controller.position_weight: 3 values for the 6 pose coordinates"),
        ("controller.velocity_weight=[0, 0]", "controller.velocity_weight: 2 values for the 6 pose coordinates"),
        ("controller.position_weight=0", "position_weight: every weight must be > 0"),
        ("controller.velocity_weight=-1", "velocity_weight"),
    ],
)
def test_bad_weights_give_one_line_naming_the_field(override, expected, tmp_path):
    with pytest.raises(ScenarioError) as err:
        build_design(load_scenario("ur5e-full-lpv", [override]), cache_dir=tmp_path)
    assert len(err.value.lines) == 1, err.value.lines
    assert expected in str(err.value)
    assert not any(tmp_path.glob("lpv-*"))  # refused before any synthesis (the path check's entry may be there)
