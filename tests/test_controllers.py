"""Controllers in the closed loop, with oracles from theory (paper §2.3–5).

* Nominal plant (the controller's own model), no disturbance, no friction: every law
  tracks the task to the discretisation error of the 1 ms zero-order hold, the passive
  torque is exactly zero, and the squeeze integral drives λ to its set-point.
* With the paper's disturbances on the nominal plant, the measured ‖z‖₂/‖w‖₂ of each
  H∞ design stays below its γ (eq. 18 for the quasi-LPV law, eq. 26 for game theory).
* The quasi-LPV design for the UArm II model: certified on a denser grid, every frozen-ρ
  closed loop is Hurwitz with H∞ norm ≤ γ.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw
from coopmanip.controllers.design import error_input_matrix, quasi_lpv_a
from coopmanip.controllers.laws import ComputedTorqueLaw, GameTheoryLaw, LpvLaw
from coopmanip.model.system import chain_terms, reduced_dynamics
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.plant import Plant
from coopmanip.presets import paper_disturbance, paper_task
from coopmanip.simulation import simulate
from coopmanip.synthesis.checks import hinf_norm
from coopmanip.synthesis.game import solve_game_theory
from coopmanip.synthesis.lpv import LpvOptions, synthesize_lpv
from coopmanip.task import QuinticTask

DT = 1e-3
#: P narrowed to ±0.08 m (paper: ±0.1 m reaches poses these arms cannot hold), ±9°.
RHO = (0.08, 0.08, np.radians(9.0))


@pytest.fixture(scope="module")
def game():
    """Paper §6.1 weights: γ = 4, Q1 = I, Q2 = 10 I, Q12 = 0, R = I."""
    return solve_game_theory(gamma=4.0, Q1=np.eye(3), Q2=10 * np.eye(3), Q12=np.zeros((3, 3)), R=np.eye(3))


@pytest.fixture(scope="module")
def lpv():
    B = error_input_matrix()
    return synthesize_lpv(quasi_lpv_a(uarm2_system(), paper_task()), B1=B, B2=B, C1=np.eye(6),
                          C2=np.zeros((3, 6)), options=LpvOptions(rho_lower=tuple(-np.array(RHO)), rho_upper=RHO))


def _law(kind, game, lpv):
    return {
        "computed-torque": ComputedTorqueLaw(np.full(3, 100.0), np.full(3, 20.0)),
        "game": GameTheoryLaw(game),
        "lpv": LpvLaw(lpv),
    }[kind]


@pytest.mark.parametrize("under", [False, True], ids=["full", "under"])
@pytest.mark.parametrize("kind", ["computed-torque", "game", "lpv"])
def test_nominal_tracking_error_vanishes(kind, under, game, lpv):
    """Final error ≤ 1e-6 on the paper's task; the tolerance is the issue's (the ZOH error is ~1e-8 m here)."""
    system = uarm2_system(underactuated=under)
    ctl = CooperativeController(system, paper_task(), _law(kind, game, lpv), SqueezeLaw(0.9, 0.0), DT)
    traj = simulate(Plant(system), ctl, 6.0)
    err = np.hstack([traj.x_o - traj.x_o_des, traj.dx_o - traj.dx_o_des])
    assert np.abs(err[-1]).max() <= 1e-6
    assert np.abs(err).max() <= 1e-5, "the whole path is tracked, not only the end"
    if under:
        assert np.all(traj.tau[:, 0] == 0.0), "the passive joint's torque is exactly zero"


@pytest.mark.parametrize("under", [False, True], ids=["full", "under"])
def test_squeeze_integral_reaches_its_set_point(under, game):
    """With model error the position control leaves a squeeze; the integral law removes it (eq. 13/15).

    Plant 30 % heavier than the model and a held end pose: λ (measured by the wrench sensors) must reach λ^d
    with an exponential rate of about K_i = 0.9 /s. After 8 s the error is below 1 % of its peak (e^{-0.9·5} ≈ 1 %).
    """
    nominal = uarm2_system(underactuated=under)
    heavy = uarm2_system(underactuated=under)
    from dataclasses import replace

    heavy = replace(heavy, arms=tuple(replace(a, masses=tuple(1.3 * np.asarray(a.masses))) for a in heavy.arms))
    k = nominal.n_e if under else nominal.n_squeeze
    desired = np.array([0.4, -0.2, 0.01])[:k]
    ctl = CooperativeController(nominal, paper_task(), GameTheoryLaw(game), SqueezeLaw(0.9, desired), DT)
    traj = simulate(Plant(heavy), ctl, 10.0)
    gap = np.abs(traj.lam - desired)
    assert gap[-1].max() <= 0.01 * gap.max() + 1e-9
    uncontrolled = [2] if under else []
    if under:
        assert ctl.squeeze.partition.uncontrolled == tuple(uncontrolled), "the moment is the uncontrolled component"


def _reduced_disturbance(system, traj):
    """τ̂_d = Bᵀ[0; τ_d] and M̂ at each sample (nominal model), for the disturbance signal w."""
    out_tau, out_M = [], []
    for x, v, q, dq, td in zip(traj.x_o, traj.dx_o, traj.q, traj.dq, traj.tau_d):
        terms = chain_terms(system, x, v, q, dq)
        out_tau.append(terms.B[3:].T @ td)
        out_M.append(reduced_dynamics(terms).M)
    return np.array(out_tau), np.array(out_M)


def _disturbed_run(law, under):
    """The paper's task with the paper's disturbances on the nominal plant (x̃(0) = 0).

    Returns ``(t, e, de, x̃, τ̂_d, M̂)`` per sample.
    """
    system = uarm2_system(underactuated=under)
    ctl = CooperativeController(system, paper_task(), law, None, DT)
    traj = simulate(Plant(system, disturbance=paper_disturbance()), ctl, 5.0)
    e, de = traj.x_o - traj.x_o_des, traj.dx_o - traj.dx_o_des
    tau_d, M = _reduced_disturbance(system, traj)
    return traj.t, e, de, np.hstack([de, e]), tau_d, M


def _l2_ratio(t, z2, w):
    """‖z‖₂ / ‖w‖₂ from ‖z(t)‖² samples and w(t) (trapezoid rule)."""
    return np.sqrt(np.trapezoid(z2, t) / np.trapezoid(np.sum(w**2, axis=1), t))


@pytest.mark.parametrize("under", [False, True], ids=["full", "under"])
@pytest.mark.slow
def test_game_theory_attenuation_below_gamma(under, game):
    """Eq. (26): ∫(x̃ᵀQx̃ + uᵀRu) ≤ γ² ∫ wᵀw with w = M̂ T11 M̂⁻¹ τ̂_d and x̃(0) = 0 (paper §5)."""
    t, e, de, xt, tau_d, M = _disturbed_run(GameTheoryLaw(game), under)
    s = de @ game.T11.T + e @ game.T12.T
    u = -np.linalg.solve(game.R, s.T).T
    w = np.einsum("kab,bc,kcd,kd->ka", M, game.T11, np.linalg.inv(M), tau_d)
    z2 = np.einsum("ka,ab,kb->k", xt, game.Q, xt) + np.einsum("ka,ab,kb->k", u, game.R, u)
    assert 0 < _l2_ratio(t, z2, w) <= game.gamma


@pytest.mark.parametrize("under", [False, True], ids=["full", "under"])
@pytest.mark.slow
def test_lpv_attenuation_below_gamma(under, lpv):
    """Eq. (18): ‖z‖₂ ≤ γ ‖w‖₂ with z = [x̃; u], w = M̂⁻¹ τ̂_d (eq. 22), x̃(0) = 0; ρ stays in P."""
    t, e, de, xt, tau_d, M = _disturbed_run(LpvLaw(lpv), under)
    assert np.all(np.abs(e) <= np.array(RHO)), "ρ left P: the certificate would not apply"
    u = np.array([lpv.gain(r) @ x for r, x in zip(e, xt)])
    w = np.linalg.solve(M, tau_d[..., None])[..., 0]
    z2 = np.sum(xt**2, axis=1) + np.sum(u**2, axis=1)
    assert 0 < _l2_ratio(t, z2, w) <= lpv.gamma


def test_lpv_design_for_uarm2_is_certified(lpv):
    """γ_min → 1 (w and u share B, so T_uw(0) = −I bounds the gain below by 1); back-off 1.2 gives γ ≈ 1.2,
    close to the paper's 1.25. The LMIs hold on the dense check grid; frozen-ρ loops meet γ."""
    assert 1.0 <= lpv.gamma_min <= lpv.gamma <= 1.2 * lpv.gamma_min * (1 + 1e-9)
    assert lpv.certificate.passed and lpv.certificate.max_lmi_eig_dense < 0 and lpv.certificate.n_lmis_dense >= 8 * 5**3
    a_of_rho = quasi_lpv_a(uarm2_system(), paper_task())
    B = error_input_matrix()
    for rho in ([0, 0, 0], [0.08, -0.08, 0.15], [-0.05, 0.08, -0.1]):
        F = lpv.gain(np.asarray(rho, float))
        A_cl = a_of_rho(rho) + B @ F
        assert hinf_norm(A_cl, B, np.vstack([np.eye(6), F])) <= lpv.gamma * (1 + 1e-6)


def test_three_arm_tracking_with_passive_joints(three_arm_under):
    """Any m and passive set the theory allows: the same laws track a 3-arm, 2-passive-joint system."""
    from tests.conftest import THREE_ARM_POSE

    x0 = np.asarray(THREE_ARM_POSE)
    task = QuinticTask(tuple(x0), tuple(x0 + [0.02, -0.01, 0.1]), 2.0)
    ctl = CooperativeController(three_arm_under, task, ComputedTorqueLaw(np.full(3, 100.0), np.full(3, 20.0)),
                                SqueezeLaw(0.9, 0.0), DT)
    traj = simulate(Plant(three_arm_under), ctl, 2.5)
    assert np.abs(traj.x_o[-1] - traj.x_o_des[-1]).max() <= 1e-6
    assert np.all(traj.tau[:, three_arm_under.passive] == 0.0)
