"""Tests for the game-theory H∞ synthesis (paper §5, eqs. 23–28)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from coopmanip.synthesis.errors import SynthesisError
from coopmanip.synthesis.game import (
    GameTheorySolution,
    chen_weight,
    riccati_residual,
    solve_game_theory,
)

I3 = np.eye(3)
Z3 = np.zeros((3, 3))
PAPER = dict(gamma=4.0, Q1=I3, Q2=10 * I3, Q12=Z3, R=I3)  # paper §6.1


# Independent H∞ norm: Hamiltonian bisection (Boyd, Balakrishnan & Kabamba 1989),
# shared with the other design checks and independent of the synthesis code.
from coopmanip.synthesis.checks import hinf_norm, sigma_max  # noqa: E402


def _sqrt_psd(Q):
    lam, V = np.linalg.eigh(Q)
    return (V * np.sqrt(np.clip(lam, 0, None))) @ V.T


def _test_plant():
    """Constant SPD inertia M and a gyroscopic (skew) C, as in a linearised arm."""
    M = np.array([[2.0, 0.3, 0.05], [0.3, 1.5, 0.02], [0.05, 0.02, 0.04]])
    C_skew = np.array([[0.0, 0.4, -0.1], [-0.4, 0.0, 0.2], [0.1, -0.2, 0.0]])
    return M, C_skew


def _chen_closed_loop(sol: GameTheorySolution, M, C):
    """Closed loop of M ë + C ė = τ + d under the torque law (25) and u of (28).

    Built from the plant and the control law, not from eq. (24): with zero
    reference, ẍ_c = −T11⁻¹T12 ė − T11⁻¹M⁻¹(C z1 − u), z1 = T11 ė + T12 e, so
    ë = ẍ_c + M⁻¹ d. The disturbance of eq. (24) is w = M T11 M⁻¹ d, i.e.
    d = M T11⁻¹ M⁻¹ w enters ë as T11⁻¹M⁻¹ w. Returns (A_open, B_w, A_cl).
    """
    n = M.shape[0]
    T11, T12 = sol.T11, sol.T12
    T1 = np.hstack([T11, T12])
    sel_v = np.hstack([np.eye(n), np.zeros((n, n))])
    top_open = -np.linalg.solve(T11, T12) @ sel_v - np.linalg.solve(T11, np.linalg.solve(M, C @ T1))
    b_u = np.linalg.solve(T11, np.linalg.solve(M, np.eye(n)))  # ∂ë/∂u = T11⁻¹M⁻¹
    A_open = np.vstack([top_open, sel_v])
    B_w = np.vstack([b_u, np.zeros((n, n))])
    A_cl = A_open - B_w @ sol.gain
    return A_open, B_w, A_cl


# ---------------------------------------------------------------------------
# Reference values
# ---------------------------------------------------------------------------
def test_paper_weights_reference_values():
    # Source: SPEC §2 / paper §6.1 (γ = 4, R = Q1 = I3, Q2 = 10 I3, Q12 = 0):
    # T11 = 1.0328 I, T12 = 10.328 I, K = 10 I, printed to 4 decimals / 5
    # significant figures, hence the 1e-4 (absolute) and 1e-3 (on 10.328) checks.
    sol = solve_game_theory(**PAPER)
    np.testing.assert_allclose(sol.T11, 1.0328 * I3, atol=1e-4)
    np.testing.assert_allclose(sol.T12, 10.328 * I3, atol=1e-3)
    np.testing.assert_allclose(sol.K, 10.0 * I3, atol=1e-12)
    # Exact value: R1ᵀR1 = (1 − 1/16)⁻¹ = 16/15.
    np.testing.assert_allclose(sol.T11, np.sqrt(16 / 15) * I3, rtol=1e-14)
    np.testing.assert_array_equal(sol.T0[3:, :3], Z3)
    np.testing.assert_array_equal(sol.T0[3:, 3:], I3)
    assert sol.riccati_residual <= 1e-12
    # u = −R⁻¹BᵀT0 x̃ (eq. 28): with R = I the gain row is [T11, T12].
    np.testing.assert_allclose(sol.gain, np.hstack([sol.T11, sol.T12]))
    x = np.arange(1.0, 7.0)
    np.testing.assert_allclose(sol.control(x), -(sol.T11 @ x[:3] + sol.T12 @ x[3:]))


def test_residual_function_detects_a_wrong_solution():
    sol = solve_game_theory(**PAPER)
    Q = chen_weight(sol.Q1, sol.Q2, sol.Q12)
    assert riccati_residual(sol.T0, sol.K, Q, sol.R, sol.gamma) <= 1e-12
    # Same T0 with K off by 1 % leaves a residual of 0.1 in the off-diagonal blocks.
    assert riccati_residual(sol.T0, 1.01 * sol.K, Q, sol.R, sol.gamma) == pytest.approx(0.1)
    # The T0 of γ = ∞ (R1 = R^{1/2}) does not solve eq. (27) at γ = 4.
    T0_inf = np.block([[I3, 10 * I3], [Z3, I3]])
    assert riccati_residual(T0_inf, sol.K, Q, sol.R, sol.gamma) > 1.0


def test_solution_is_read_only_and_json_serialisable():
    sol = solve_game_theory(**PAPER)
    with pytest.raises(ValueError):
        sol.T0[0, 0] = 0.0
    d = json.loads(json.dumps(sol.to_dict()))
    assert d["gamma"] == 4.0
    np.testing.assert_allclose(np.array(d["T0"]), sol.T0)


# ---------------------------------------------------------------------------
# Existence conditions and input validation
# ---------------------------------------------------------------------------
def test_R_not_below_gamma_squared_is_refused_with_numbers():
    with pytest.raises(SynthesisError, match=r"R < γ²I fails.*20 ≥ γ² = 16.*4\.47"):
        solve_game_theory(**{**PAPER, "R": 20 * I3})
    with pytest.raises(SynthesisError, match="R < γ²I fails"):
        solve_game_theory(**{**PAPER, "R": 16 * I3})  # boundary: R = γ²I


def test_K_not_positive_is_refused():
    # K = ½(Q1ᵀQ2 + Q2ᵀQ1) − ½(Q12 + Q12ᵀ) = (10 − 12) I.
    with pytest.raises(SynthesisError, match=r"K > 0 fails.*-2"):
        solve_game_theory(**{**PAPER, "Q12": 12 * I3})


def test_indefinite_Q_is_refused():
    # K = 20 I > 0 but Q = [[I, −10I], [−10I, 100I]] − … is indefinite.
    with pytest.raises(SynthesisError, match="must be positive definite"):
        solve_game_theory(**{**PAPER, "Q12": -10.5 * I3})


def test_weights_without_a_chen_solution_are_refused():
    # Q1ᵀQ2 − Q12 not symmetric: the closed form would leave a residual.
    Q2 = 10 * I3 + np.triu(np.ones((3, 3)), 1)
    with pytest.raises(SynthesisError, match="must be symmetric"):
        solve_game_theory(**{**PAPER, "Q2": Q2})


@pytest.mark.parametrize(
    "override, message",
    [
        ({"gamma": 0.0}, "gamma must be a finite positive"),
        ({"gamma": -4.0}, "gamma must be a finite positive"),
        ({"gamma": np.inf}, "gamma must be a finite positive"),
        ({"gamma": np.nan}, "gamma must be a finite positive"),
        ({"gamma": True}, "gamma must be a finite positive"),
        ({"R": np.eye(2)}, "R must be 3×3"),
        ({"Q2": np.ones((3, 2))}, "square"),
        ({"Q12": np.full((3, 3), np.nan)}, "non-finite"),
        ({"R": np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]])}, "R must be symmetric"),
        ({"R": np.diag([1.0, 0.0, 1.0])}, "R must be positive definite"),
    ],
)
def test_malformed_inputs_are_refused(override, message):
    with pytest.raises(SynthesisError, match=message):
        solve_game_theory(**{**PAPER, **override})


def test_synthesis_error_is_a_value_error():
    assert issubclass(SynthesisError, ValueError)


# ---------------------------------------------------------------------------
# Independent closed-loop oracles
# ---------------------------------------------------------------------------
def test_value_function_matches_scipy_game_riccati_solution():
    """P = T0ᵀ diag(M, K) T0 is the stabilising solution of the game ARE.

    With V = ½ x̃ᵀPx̃ (Chen et al.; here M constant, C skew so Ṁ − 2C is skew),
    the HJI equation of problem (26) for x̃̇ = A x̃ + B(u + w) is the Riccati
    equation AᵀP + PA − P B (R⁻¹ − γ⁻²I) Bᵀ P + Q = 0. scipy solves it from
    scratch (Schur method) with weight (R⁻¹ − γ⁻²I)⁻¹ > 0; any error in T11,
    T12 or K shows up as a mismatch.
    """
    M, C = _test_plant()
    for kw in (PAPER, dict(gamma=2.0, Q1=np.diag([1.0, 2.0, 0.5]), Q2=np.diag([8.0, 5.0, 3.0]),
                           Q12=np.diag([1.0, -2.0, 0.5]), R=np.diag([1.0, 0.5, 2.0]))):
        sol = solve_game_theory(**kw)
        A_open, B, _ = _chen_closed_loop(sol, M, C)
        R_eff = np.linalg.inv(np.linalg.inv(sol.R) - np.eye(3) / sol.gamma**2)
        P_scipy = sla.solve_continuous_are(A_open, B, sol.Q, R_eff)
        P_chen = sol.T0.T @ sla.block_diag(M, sol.K) @ sol.T0
        np.testing.assert_allclose(P_scipy, P_chen, rtol=1e-8, atol=1e-8 * np.abs(P_chen).max())
        # and the optimal control of that ARE is eq. (28)
        gain_scipy = np.linalg.solve(sol.R, B.T @ P_scipy)
        np.testing.assert_allclose(gain_scipy, sol.gain, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("damping", [0.0, 0.3])
def test_closed_loop_hinf_norm_is_at_most_gamma(damping):
    """‖w → [Q^{1/2} x̃; R^{1/2} u]‖∞ ≤ γ for the closed loop (25)+(28).

    The bound of eq. (26) holds for any C whose symmetric part is ≥ 0 (here a
    gyroscopic C plus viscous damping); it is computed by Hamiltonian bisection,
    independent of eq. (27).
    """
    M, C_skew = _test_plant()
    C = C_skew + damping * np.eye(3)
    sol = solve_game_theory(**PAPER)
    _, B_w, A_cl = _chen_closed_loop(sol, M, C)
    C_z = np.vstack([_sqrt_psd(sol.Q), -_sqrt_psd(sol.R) @ sol.gain])
    norm = hinf_norm(A_cl, B_w, C_z)
    assert norm <= sol.gamma * (1 + 1e-6)
    # the frequency sweep (a lower bound) agrees with the bisection
    sweep = max(sigma_max(A_cl, B_w, C_z, w) for w in np.logspace(-3, 2, 400))
    assert sweep <= norm * (1 + 1e-6)


def test_closed_loop_dc_gain_matches_hand_calculation():
    """Checks the closed-loop construction on a number derived by hand.

    With C = 0 and R = I, a constant w gives ė = 0, ż1 = 0, so u = −w,
    z1 = R w = w and e = T12⁻¹ w; then |Q^{1/2}x̃|² = |Q2 T12⁻¹ w|² =
    wᵀ(R1ᵀR1)⁻¹w = (1 − γ⁻²)|w|² and |z|² = (2 − γ⁻²)|w|².
    """
    M, _ = _test_plant()
    sol = solve_game_theory(**PAPER)
    _, B_w, A_cl = _chen_closed_loop(sol, M, np.zeros((3, 3)))
    C_z = np.vstack([_sqrt_psd(sol.Q), -_sqrt_psd(sol.R) @ sol.gain])
    expected = np.sqrt(2 - 1 / sol.gamma**2)
    assert sigma_max(A_cl, B_w, C_z, 0.0) == pytest.approx(expected, rel=1e-9)
    assert expected <= hinf_norm(A_cl, B_w, C_z) <= sol.gamma


def test_closed_loop_oracle_can_fail():
    """The same oracle reports ‖·‖∞ > γ when the proof's hypothesis is broken.

    With an anti-damping C = −0.9 I (symmetric part negative, so Ṁ − 2C is no
    longer skew and the plant injects energy) the u-channel alone has DC gain
    1/(1 − 0.9) = 10 > γ = 4.
    """
    M, _ = _test_plant()
    sol = solve_game_theory(**PAPER)
    _, B_w, A_cl = _chen_closed_loop(sol, M, -0.9 * np.eye(3))
    C_z = np.vstack([_sqrt_psd(sol.Q), -_sqrt_psd(sol.R) @ sol.gain])
    assert hinf_norm(A_cl, B_w, C_z) > sol.gamma


# ---------------------------------------------------------------------------
# Property test: random valid weights solve eq. (27)
# ---------------------------------------------------------------------------
_entries = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 4),
    a1=arrays(float, (4, 4), elements=_entries),
    a2=arrays(float, (4, 4), elements=_entries),
    s12=arrays(float, (4, 4), elements=_entries),
    r=arrays(float, (4, 4), elements=_entries),
    q2_scale=st.floats(0.5, 20.0),
    gamma=st.floats(1.1, 50.0),
)
def test_random_valid_weights_solve_eq_27(n, a1, a2, s12, r, q2_scale, gamma):
    Q1 = np.eye(n) + 0.3 * a1[:n, :n]
    Q2 = q2_scale * (np.eye(n) + 0.3 * a2[:n, :n])
    # Q12 = skew part of Q1ᵀQ2 + a small symmetric part, so a Chen solution exists.
    P = Q1.T @ Q2
    Q12 = 0.5 * (P - P.T) + 0.1 * (s12[:n, :n] + s12[:n, :n].T)
    Rm = 0.5 * np.eye(n) + 0.2 * r[:n, :n] @ r[:n, :n].T
    assume(np.linalg.eigvalsh(Rm)[-1] < 0.99 * gamma**2)
    assume(np.linalg.eigvalsh(0.5 * (P + P.T) - 0.5 * (Q12 + Q12.T))[0] > 1e-3)
    assume(np.linalg.eigvalsh(chen_weight(Q1, Q2, Q12))[0] > 1e-6)
    sol = solve_game_theory(gamma=gamma, Q1=Q1, Q2=Q2, Q12=Q12, R=Rm)
    scale = max(1.0, np.abs(sol.Q).max())
    assert sol.riccati_residual <= 1e-10 * scale
    assert np.linalg.eigvalsh(sol.K)[0] > 0
    # the error dynamics ė = −T11⁻¹T12 e on the sliding surface are stable
    assert np.max(np.linalg.eigvals(-np.linalg.solve(sol.T11, sol.T12)).real) < 0


@settings(max_examples=60, deadline=None)
@given(
    q=arrays(float, (3, 3, 3), elements=st.floats(-5.0, 5.0)),
    gamma=st.floats(0.1, 10.0),
)
def test_any_weights_either_refused_or_solved(q, gamma):
    Q1, Q2, Q12 = q[0], q[1], q[2]
    try:
        sol = solve_game_theory(gamma=gamma, Q1=Q1, Q2=Q2, Q12=Q12, R=np.eye(3))
    except SynthesisError:
        return
    assert sol.riccati_residual <= 1e-8 * max(1.0, np.abs(sol.Q).max())
