"""Quasi-LPV H∞ in n dimensions (SPEC §2, §5): a spatial design for two UR5e arms holding the box,
scheduled on a subset of the pose-error coordinates, checked by oracles from theory.

* the certificate: the LMIs (19) re-evaluated with numpy at the solution (every grid point,
  every rate vertex) are negative definite, X(ρ) positive definite; and again on a grid four
  times as dense as the synthesis grid (twice as dense as the solver's own check);
* the bounded real lemma: at frozen ρ the closed loop (A(ρ) + B2 F(ρ), B1, [C1; C2 + F(ρ)])
  has H∞ norm ≤ γ, measured by Hamiltonian bisection (:mod:`coopmanip.synthesis.checks`,
  which shares no code with the synthesis);
* the dissipation inequality in closed loop: the nonlinear spatial plant under the quasi-LPV
  law, from rest on the reference with a joint disturbance, satisfies
  V(T) + ∫‖z‖² ≤ γ² ∫‖w‖² with V = x̃ᵀ X⁻¹(ρ) x̃ (V(0) = 0), and the run reports ρ in P and
  |ρ̇| ≤ ν;
* a subset schedule is the full problem with the unscheduled coordinates held at zero error,
  and packs into the compiled planar basis exactly;
* bad inputs give one line naming the field.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import simpson

pytest.importorskip("pinocchio")

from coopmanip.controllers.cooperative import CooperativeController  # noqa: E402
from coopmanip.controllers.design import error_input_matrix, quasi_lpv_a, schedule_indices  # noqa: E402
from coopmanip.experiments.run import lpv_validity  # noqa: E402
from coopmanip.experiments.scenario import LpvSpec, ScenarioError, load_scenario  # noqa: E402
from coopmanip.experiments.synthesis import lpv_design  # noqa: E402
from coopmanip.model.system import chain_terms, reduced_dynamics  # noqa: E402
from coopmanip.model.uarm2 import uarm2_system  # noqa: E402
from coopmanip.model.ur5e import ur5e_box_system  # noqa: E402
from coopmanip.plant import Plant, WindowedSineDisturbance  # noqa: E402
from coopmanip.presets import box_task, paper_task  # noqa: E402
from coopmanip.simulation import simulate  # noqa: E402
from coopmanip.synthesis.cache import cache_key  # noqa: E402
from coopmanip.synthesis.checks import hinf_norm  # noqa: E402
from coopmanip.synthesis.lpv import (  # noqa: E402
    LpvOptions,
    grid_points,
    lmi_max_eigenvalue,
    lpv_problem,
    paper_basis,
    sign_combinations,
)

B6 = error_input_matrix(6)
MATS6 = dict(B1=B6, B2=B6, C1=np.eye(12), C2=np.zeros((6, 12)))


@pytest.fixture(scope="module")
def two():
    return ur5e_box_system(2)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("lpv-cache")


@pytest.fixture(scope="module")
def design(two, cache_dir):
    """The bundled spatial choice: schedule (x, z), ±0.05 m, 0.06 m/s, 3 × 3 points, paper basis."""
    return lpv_design(LpvSpec(kind="lpv"), two, box_task(), cache_dir=cache_dir)


@pytest.fixture(scope="module")
def a_of_rho(two, design):
    return quasi_lpv_a(two, box_task(), schedule=design.rho_indices)


def _lmi_max(design, a_of_rho, points):
    """Largest eigenvalue of eq. (19) over ``points`` (P, k) and all rate vertices, with numpy."""
    syn = design.synthesis
    A = np.array([a_of_rho(r) for r in points])
    X = np.array([syn.X(r) for r in points])
    dX = np.array([syn.dX(r) for r in points])
    k = points.shape[1]
    return lmi_max_eigenvalue(
        A[:, None], X[:, None], dX[:, None], **MATS6, gamma=syn.gamma,
        rate_bounds=syn.options.rate_bounds, signs=sign_combinations(k)[None],
    )


# ---------------------------------------------------------------- the design and its certificate


def test_default_spatial_design_schedules_x_and_z(design):
    syn = design.synthesis
    assert design.schedule == ("x", "z") and design.rho_indices == (0, 2)
    rho, nu = design.bounds
    np.testing.assert_array_equal(rho, [0.05, 0.05])  # DEFAULT_TRANSLATION_BOUND[6]
    np.testing.assert_array_equal(nu, [0.06, 0.06])  # the paper's translation rate (§6.1)
    assert syn.X_basis.shape == (3, 12, 12)
    assert syn.basis.names == ("1", "rho_x", "rho_z")  # translations enter affinely
    assert syn.n_lmis == 9 * 4
    assert syn.certificate.passed
    assert 1.0 < syn.gamma_min <= syn.gamma <= syn.options.backoff * syn.gamma_min * (1 + 1e-9)
    d = syn.to_dict()
    assert d["options"]["schedule"] == ["x", "z"]


def test_certificate_lmis_are_negative_at_the_solution(design, a_of_rho):
    """Eq. (19) rebuilt here at every synthesis point and rate vertex: negative definite; and
    X(ρ) ≥ ε I there, the back-off's bound (to the solver's feasibility tolerance, 1e-8 of O(1)
    entries: 1e-6 is a wide margin)."""
    syn = design.synthesis
    assert _lmi_max(design, a_of_rho, syn.grid) < 0.0
    assert min(np.linalg.eigvalsh(syn.X(r))[0] for r in syn.grid) >= syn.epsilon - 1e-6
    assert syn.epsilon > syn.options.x_min


def test_lmis_hold_on_a_grid_four_times_as_dense(design, a_of_rho):
    """9 × 9 points (the synthesis grid is 3 × 3, the solver's check 5 × 5), all 4 rate vertices."""
    o = design.synthesis.options
    dense = grid_points(o.rho_lower, o.rho_upper, 9)
    assert _lmi_max(design, a_of_rho, dense) < 0.0
    assert min(np.linalg.eigvalsh(design.synthesis.X(r))[0] for r in dense) > 0.0


def test_frozen_rho_closed_loops_meet_gamma(design, a_of_rho):
    """Bounded real lemma: at ρ frozen (ρ̇ = 0, the mean of the rate vertices) the LMI gives
    ‖T_zw‖∞ < γ for ẋ = (A + B2F)x + B1w, z = [C1; C2 + F] x. Bisection to rtol 1e-7."""
    syn = design.synthesis
    o = syn.options
    rng = np.random.default_rng(3)
    points = np.vstack([grid_points(o.rho_lower, o.rho_upper, 5), rng.uniform(o.rho_lower, o.rho_upper, (5, 2))])
    for rho in points:
        F = syn.gain(rho)
        A_cl = a_of_rho(rho) + B6 @ F
        norm = hinf_norm(A_cl, B6, np.vstack([np.eye(12), F]))
        assert norm <= syn.gamma * (1 + 1e-6), rho


def test_second_call_is_a_cache_hit_and_the_key_names_the_schedule(two, design, cache_dir):
    again = lpv_design(LpvSpec(kind="lpv"), two, box_task(), cache_dir=cache_dir)
    assert again.synthesis.cache_hit and not design.synthesis.cache_hit
    np.testing.assert_array_equal(again.synthesis.X_basis, design.synthesis.X_basis)
    # Same numbers, other names: the key changes (the schedule is part of what a result means).
    a = quasi_lpv_a(two, box_task(), schedule=(0, 2))
    opts = dict(rho_lower=(-0.05, -0.05), rho_upper=(0.05, 0.05), rate_bounds=(0.06, 0.06), grid_points=2,
                basis=paper_basis(("x", "z"), angular=(False, False)))
    keys = {cache_key(lpv_problem(a, **MATS6, options=LpvOptions(**opts, schedule=s)), {"v": "1"})
            for s in (("x", "z"), ("z", "x"), None)}
    assert len(keys) == 3


# ---------------------------------------------------------------- closed loop


def test_closed_loop_spatial_run_dissipates_and_stays_in_P(two, design):
    """Nominal spatial plant (numpy reference engine), 0.4 s at 1 ms, from rest on the reference,
    with a joint disturbance windowed over the run (0.05 N m amplitude, 0.5–5 Hz, our choice: it
    keeps the box within a few mm and degrees). The design's storage function V = x̃ᵀX⁻¹(ρ)x̃
    obeys V(T) + ∫‖z‖² ≤ γ² ∫‖w‖² (V(0) = 0), z = [x̃; u], w = M̄⁻¹ B_qᵀ τ_d the disturbance
    in the velocity-error channel (eq. 22): the closed loop is the LPV model up to the ZOH and
    the difference between A at the actual state and at mid-path (both O(0.1) here against a
    gain of O(5)). Measured ratio ≈ 0.39 against γ ≈ 1.2. The run reports ρ ∈ P and |ρ̇| ≤ ν."""
    syn, law = design.synthesis, design.law()
    task = box_task()
    ctl = CooperativeController(two, task, law, None, dt=1e-3)
    rng = np.random.default_rng(0)
    dist = WindowedSineDisturbance(tuple(0.05 * rng.uniform(-1, 1, 12)), tuple(2 * np.pi * rng.uniform(0.5, 5, 12)),
                                   center=0.2, width=0.01)
    traj = simulate(Plant(two, disturbance=dist), ctl, 0.4, engine="reference")
    z2, w2 = [], []
    for k in range(traj.t.size):
        e, de = traj.x_o[k] - traj.x_o_des[k], traj.dx_o[k] - traj.dx_o_des[k]
        x_t = np.concatenate([de, e])
        u = syn.gain(law.scheduling(e)) @ x_t
        terms = chain_terms(two, traj.x_o[k], traj.dx_o[k], traj.q[k], traj.dq[k])
        w = np.linalg.solve(reduced_dynamics(terms).M, terms.B[6:].T @ traj.tau_d[k])
        z2.append(x_t @ x_t + u @ u)
        w2.append(w @ w)
    rho_T = law.scheduling(e)
    V_T = x_t @ np.linalg.solve(syn.X(rho_T), x_t)
    Z, W = simpson(np.array(z2), x=traj.t), simpson(np.array(w2), x=traj.t)
    assert W > 0 and math.sqrt((V_T + Z) / W) <= syn.gamma
    validity = lpv_validity(traj.arrays(), *design.bounds, columns=design.rho_indices)
    assert validity["ok"], validity
    assert validity["columns"] == [0, 2] and len(validity["rho_in_P"]["max_abs"]) == 2  # ρ = (x̃, z̃) only
    assert np.abs(traj.x_o - traj.x_o_des)[:, :3].max() < 0.005  # tracks to millimetres


def test_the_spatial_law_refuses_the_compiled_kernels(design):
    with pytest.raises(ValueError, match=r"planar \(n = 3\).*n = 6.*engine='reference'"):
        design.law().pack()


# ---------------------------------------------------------------- a subset schedule is the full problem


@pytest.fixture(scope="module")
def planar_subset(tmp_path_factory):
    spec = LpvSpec(kind="lpv", schedule=["phi", "x"], grid_points=2)
    return lpv_design(spec, uarm2_system(), paper_task(), cache_dir=tmp_path_factory.mktemp("planar"))


@pytest.mark.slow
def test_planar_default_schedule_is_the_papers_full_set(tmp_path):
    """No schedule in the plane: ρ = (x̃, ỹ, φ̃) with the paper's basis [1, ρ_x, ρ_y, cos ρ_φ] and
    bounds, the same problem (so the same X_j, bit for bit) as naming the three coordinates."""
    system, task = uarm2_system(), paper_task()
    implied = lpv_design(LpvSpec(kind="lpv", grid_points=2, rho_bound=[0.08, 0.08, 9.0]), system, task,
                         cache_dir=tmp_path / "a")
    named = lpv_design(LpvSpec(kind="lpv", grid_points=2, rho_bound=[0.08, 0.08, 9.0], schedule=["x", "y", "phi"]),
                       system, task, cache_dir=tmp_path / "b")
    assert implied.schedule == ("x", "y", "phi") and implied.rho_indices == (0, 1, 2)
    assert implied.synthesis.basis.names == paper_basis().names == ("1", "rho_x", "rho_y", "cos(rho_phi)")
    np.testing.assert_array_equal(implied.bounds[1], [0.06, 0.06, math.radians(6.0)])  # paper §6.1
    np.testing.assert_array_equal(implied.synthesis.X_basis, named.synthesis.X_basis)
    np.testing.assert_array_equal(implied.law().pack().X_basis, implied.synthesis.X_basis)


def test_unscheduled_coordinates_are_held_at_zero_error():
    system, task = uarm2_system(), paper_task()
    full, sub = quasi_lpv_a(system, task), quasi_lpv_a(system, task, schedule=schedule_indices(["phi", "x"], 3))
    np.testing.assert_array_equal(sub([0.1, 0.05]), full([0.05, 0.0, 0.1]))


def test_planar_subset_design_packs_into_the_full_planar_basis(planar_subset):
    """The compiled controller evaluates [1, ρ_x, ρ_y, cos ρ_φ]; the packed X_j reproduce X(ρ) of the
    (φ, x) design at any pose error (zero matrix for ρ_y), to round-off."""
    syn = planar_subset.synthesis
    assert planar_subset.rho_indices == (2, 0) and syn.basis.names == ("1", "cos(rho_phi)", "rho_x")
    packed = planar_subset.law().pack().X_basis
    rng = np.random.default_rng(1)
    for _ in range(5):
        e = rng.uniform(-0.08, 0.08, 3)
        f_full = np.array([1.0, e[0], e[1], math.cos(e[2])])
        np.testing.assert_allclose(np.einsum("j,jab->ab", f_full, packed), syn.X([e[2], e[0]]), rtol=0, atol=1e-12)


def test_generalised_paper_basis_gradients_match_finite_differences():
    b = paper_basis(("x", "z", "pitch", "yaw"), angular=(False, False, True, True))
    assert b.names == ("1", "rho_x", "rho_z", "cos(rho_pitch)", "cos(rho_yaw)")
    r = np.array([0.03, -0.02, 0.1, -0.15])
    _, d = b.evaluate(r)
    h = 1e-6  # central differences: error ≈ h² ≈ 1e-12
    for i in range(4):
        step = np.zeros(4)
        step[i] = h
        fd = (b.evaluate(r + step)[0] - b.evaluate(r - step)[0]) / (2 * h)
        np.testing.assert_allclose(d[i], fd, atol=1e-9)


# ---------------------------------------------------------------- bad inputs: one line naming the field


def _write(tmp_path, body):
    path = tmp_path / "case.toml"
    path.write_text(body)
    return path


@pytest.mark.parametrize(
    "body, expected",
    [
        ('[controller]\nkind = "lpv"\nschedule = ["x", "w"]\n', ["controller.schedule", "unknown coordinate 'w'"]),
        ('[controller]\nkind = "lpv"\nschedule = ["x", "x"]\n', ["controller.schedule", "repeated"]),
        ('[controller]\nkind = "lpv"\nschedule = ["x", "y"]\nrho_bound = [0.1, 0.1, 9]\n',
         ["controller.rho_bound", "3 values for the 2 scheduled coordinates"]),
        ('[controller]\nkind = "lpv"\nschedule = ["phi"]\nrate_bound = [6, 6]\n',
         ["controller.rate_bound", "2 values for the 1 scheduled"]),
    ],
)
def test_bad_schedule_or_bounds_in_a_file_give_one_line(tmp_path, body, expected):
    with pytest.raises(ScenarioError) as err:
        load_scenario(_write(tmp_path, body))
    assert len(err.value.lines) == 1, err.value.lines
    for text in expected:
        assert text in str(err.value)


def test_a_coordinate_the_system_lacks_names_the_schedule(tmp_path):
    spec = LpvSpec(kind="lpv", schedule=["x", "z"])
    with pytest.raises(ScenarioError, match=r"^controller\.schedule: 'z' is not a pose-error coordinate of this "
                                            r"planar system; choose from x, y, phi$"):
        lpv_design(spec, uarm2_system(), paper_task(), cache_dir=tmp_path)


def test_default_schedule_with_bounds_of_the_wrong_length_names_rho_bound(two, tmp_path):
    spec = LpvSpec(kind="lpv", rho_bound=[0.05, 0.05, 0.05])  # spatial default schedule is (x, z)
    with pytest.raises(ScenarioError, match=r"^controller\.rho_bound: 3 values for the 2 scheduled coordinates "
                                            r"\['x', 'z'\] \(the default schedule\)") as err:
        lpv_design(spec, two, box_task(), cache_dir=tmp_path)
    assert len(err.value.lines) == 1


def test_pitch_range_near_the_euler_singularity_is_refused(two, tmp_path):
    """Mid-path pitch is −2.5°; ±85° reaches −87.5°, inside the 10° margin of E(φ)'s singularity."""
    spec = LpvSpec(kind="lpv", schedule=["pitch"], rho_bound=[85.0], rate_bound=[6.0])
    with pytest.raises(ScenarioError, match=r"^controller\.rho_bound: .*pitch -87\.50°.*within 10° of ±90°") as err:
        lpv_design(spec, two, box_task(), cache_dir=tmp_path)
    assert len(err.value.lines) == 1
    assert list(tmp_path.iterdir()) == []  # refused before any synthesis
