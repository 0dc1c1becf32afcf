"""Motion/squeeze split of the end-effector wrenches (paper §2.1, §2.3) and the torque laws' algebra.

The physical effect of the torques (accelerations and squeeze produced in the plant) is
tested in test_plant.py; here: the linear algebra and the reduced-model identities.
All checks are linear algebra on O(1) numbers: tolerances are round-off (≤ 1e-12
relative to the data's scale) unless stated.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from coopmanip.forces import (
    object_wrenches,
    position_torques,
    resultant_matrix,
    split_wrench,
    squeeze_basis,
    squeeze_coordinates,
    squeeze_matrix,
    squeeze_partition,
    squeeze_torques,
)
from coopmanip.model.system import CooperativeSystem, RigidObject, SystemError_, chain_terms, reduced_dynamics
from coopmanip.model.uarm2 import BASE_DISTANCE, uarm2_arm, uarm2_system

HYPO = settings(max_examples=50, deadline=None)


def system_with_m_arms(m: int) -> CooperativeSystem:
    """m UArm II arms; only the counts matter for the squeeze algebra (no pose is evaluated)."""
    arms = tuple(uarm2_arm((0.3 * i, 0.0, 0.0)) for i in range(m))
    obj = RigidObject(0.025, 2.3e-5, grasps=tuple((0.01 * i, 0.0, 0.0) for i in range(m)))
    return CooperativeSystem(arms=arms, obj=obj)


def random_state(case, seed=0):
    rng = np.random.default_rng(seed)
    x = case.x_o + rng.uniform(-1, 1, 3) * [0.01, 0.01, 0.1]
    dx = rng.uniform(-1, 1, 3) * [0.1, 0.1, 0.5]
    return x, dx


finite = st.floats(-100, 100, allow_nan=False, allow_infinity=False)


# ---------------------------------------------------------------- subspaces


@pytest.mark.parametrize("m", [1, 2, 3, 4])
def test_squeeze_basis_spans_null_of_At(m):
    system = system_with_m_arms(m)
    A, At_hat = resultant_matrix(system), squeeze_basis(system)
    n = system.n
    np.testing.assert_array_equal(A.T, np.hstack([np.eye(n)] * m))  # Aᵀ = [I_n … I_n], §2.1
    assert At_hat.shape == (n * m, n * (m - 1))
    np.testing.assert_array_equal(A.T @ At_hat, 0.0)  # integer arithmetic: exact
    # full rank n(m − 1) = dim null(Aᵀ) (Aᵀ has full row rank n), so Im(Âᵀ) = X_S
    assert np.linalg.matrix_rank(At_hat) == n * (m - 1) == n * m - np.linalg.matrix_rank(A.T)


def test_squeeze_basis_for_two_arms_is_I_minus_I():
    """SPEC §2: for m = 2, Âᵀ = [I₃; −I₃]."""
    np.testing.assert_array_equal(squeeze_basis(system_with_m_arms(2)), np.vstack([np.eye(3), -np.eye(3)]))


@HYPO
@given(arrays(float, 6, elements=finite))
def test_two_arm_squeeze_coordinates_are_half_the_difference(h_o):
    """m = 2: λ_S = ½(h_o1 − h_o2) (SPEC §2)."""
    system = system_with_m_arms(2)
    h_oS, _ = split_wrench(system, h_o)
    lam = squeeze_coordinates(system, h_oS)
    np.testing.assert_allclose(lam, 0.5 * (h_o[:3] - h_o[3:]), atol=1e-12 * (1 + np.abs(h_o).max()))


@HYPO
@given(st.integers(2, 4).flatmap(lambda m: st.tuples(st.just(m), arrays(float, 3 * m, elements=finite))))
def test_split_wrench_is_the_orthogonal_decomposition(m_h):
    m, h_o = m_h
    system = system_with_m_arms(m)
    h_oS, h_oM = split_wrench(system, h_o)
    tol = 1e-12 * (1 + np.abs(h_o).max())
    np.testing.assert_allclose(h_oS + h_oM, h_o, atol=tol)
    np.testing.assert_allclose(resultant_matrix(system).T @ h_oS, 0.0, atol=tol)  # h_oS ∈ X_S
    assert abs(h_oS @ h_oM) <= tol * (1 + np.abs(h_o).max()) * 3 * m  # h_oM ⊥ X_S
    # h_oM ∈ Im(A): every arm carries the same share, the mean (A(AᵀA)⁻¹Aᵀ averages the blocks)
    blocks = h_o.reshape(m, 3)
    np.testing.assert_allclose(h_oM.reshape(m, 3), np.tile(blocks.mean(axis=0), (m, 1)), atol=tol)
    # squeeze coordinates reproduce h_oS through the basis
    np.testing.assert_allclose(squeeze_basis(system) @ squeeze_coordinates(system, h_oS), h_oS, atol=tol)


# ---------------------------------------------------------------- wrenches at the COM


def test_object_wrenches_move_each_wrench_to_the_com(case):
    """h_o,i = J_oiᵀ h_i = [f_i; m_i + (R r_i) × f_i]: the same wrench about the COM (statics)."""
    x, dx = random_state(case)
    terms = chain_terms(case.system, x, dx)
    h = np.random.default_rng(3).normal(size=(case.system.m, 3))
    h_o = object_wrenches(terms, h).reshape(-1, 3)
    c, s = np.cos(x[2]), np.sin(x[2])
    for i, (rx, ry, _) in enumerate(case.system.obj.grasps):
        r = np.array([c * rx - s * ry, s * rx + c * ry])
        f, mz = h[i, :2], h[i, 2]
        np.testing.assert_allclose(h_o[i], [f[0], f[1], mz + r[0] * f[1] - r[1] * f[0]], atol=1e-14)


def test_squeeze_matrix_sign_convention(case):
    """D = J_oq⁻¹ J_tip = −J_oq⁻¹ J (forces.py docstring; eq. 13 with the sign fixed)."""
    x, dx = random_state(case)
    t = chain_terms(case.system, x, dx)
    np.testing.assert_allclose(t.J_oq @ squeeze_matrix(t), -t.J, atol=1e-13)


# ---------------------------------------------------------------- partition of λ_S


def test_squeeze_partition_defaults_leave_moments_uncontrolled(uarm_full, uarm_under, three_arm_under):
    """SPEC §2 / paper §6.2: in the underactuated case the uncontrolled component is the moment."""
    assert squeeze_partition(uarm_full) == squeeze_partition(uarm_full, ())
    assert squeeze_partition(uarm_full).controlled == (0, 1, 2)
    p = squeeze_partition(uarm_under)
    assert (p.controlled, p.uncontrolled) == ((0, 1), (2,))
    p = squeeze_partition(three_arm_under)  # two passive joints: both moments (indices 2 and 5)
    assert (p.controlled, p.uncontrolled) == ((0, 1, 3, 4), (2, 5))
    p = squeeze_partition(uarm_under, uncontrolled=[1])
    assert (p.controlled, p.uncontrolled) == ((0, 2), (1,))


@pytest.mark.parametrize("uncontrolled", [(), (0, 1), (3,), (-1,)])
def test_squeeze_partition_refuses_wrong_indices(uarm_under, uncontrolled):
    with pytest.raises(SystemError_, match=r"need 1 distinct indices in \[0, 3\)"):
        squeeze_partition(uarm_under, uncontrolled)


# ---------------------------------------------------------------- torque laws, reduced-model algebra


def test_position_torques_satisfy_the_reduced_equation(case):
    """SPEC §2: Bᵀ[0; τ] = τ̄_v = M̄ ẍ_c + C̄ ẋ_o + ḡ (squeeze terms vanish under Bᵀ); τ = 0 at passive joints."""
    system = CooperativeSystem(arms=case.system.arms, obj=case.system.obj, gravity=(0.4, -1.2),
                               elbows=case.system.elbows)
    for seed in range(3):
        x, dx = random_state(case, seed)
        t = chain_terms(system, x, dx)
        ddx_c = np.random.default_rng(seed).normal(size=3) * [0.2, 0.2, 1.0]
        tau = position_torques(system, t, ddx_c)
        assert not tau[system.passive].any()  # exactly zero
        red = reduced_dynamics(t)
        lhs = t.B.T @ np.concatenate([np.zeros(3), tau])
        rhs = red.M @ ddx_c + red.C @ dx + red.g
        np.testing.assert_allclose(lhs, rhs, atol=1e-12 * (1 + np.abs(rhs).max()) * np.abs(t.B).max())


def test_squeeze_torques_do_no_motion_work(case):
    """Bᵀ[0; τ_S] = 0: a squeeze produces no object motion (τ_S = Dᵀ Âᵀ λ_S with Bᵀ Āᵀ = 0, eq. 7)."""
    system = case.system
    x, dx = random_state(case)
    t = chain_terms(system, x, dx)
    lam_c = np.random.default_rng(5).normal(size=system.n_e)
    tau, lam_S = squeeze_torques(system, t, lam_c)
    assert not tau[system.passive].any()
    np.testing.assert_allclose(t.B.T @ np.concatenate([np.zeros(3), tau]), 0.0,
                               atol=1e-12 * np.abs(t.B).max() * (1 + np.abs(lam_S).max()))
    part = squeeze_partition(system)
    np.testing.assert_array_equal(lam_S[list(part.controlled)], lam_c)
    # λ_Sn from the passive-torque constraint D_pᵀ Âᵀ λ_S = 0 (eq. 14)
    Dp_T = squeeze_matrix(t).T[system.passive]
    np.testing.assert_allclose(Dp_T @ squeeze_basis(system) @ lam_S, 0.0, atol=1e-12 * (1 + np.abs(lam_S).max()))


def test_squeeze_torques_refuse_when_no_component_is_controllable():
    """n_a = n = 3 ⇒ n_e = 0 (paper §2.3): squeeze control must be switched off, with a clear error."""
    base = uarm2_system()
    arms = (uarm2_arm(passive=(True, True, False)), uarm2_arm((BASE_DISTANCE, 0, 0), passive=(False, True, False)))
    system = CooperativeSystem(arms=arms, obj=base.obj, elbows=(-1, 1))
    t = chain_terms(system, [0.2, 0.35, 0.0], np.zeros(3))
    with pytest.raises(SystemError_, match=r"no controllable squeeze component \(n_e = 0"):
        squeeze_torques(system, t, [])
    # position control is still possible there: zero passive torque, reduced equation holds
    tau = position_torques(system, t, [0.1, -0.1, 0.2])
    assert not tau[system.passive].any()
    red = reduced_dynamics(t)
    np.testing.assert_allclose(t.B.T @ np.concatenate([np.zeros(3), tau]), red.M @ [0.1, -0.1, 0.2], atol=1e-12)


@pytest.mark.parametrize("underactuated, lam_c", [(False, [0.5, 0.1]), (True, [0.5])])
def test_squeeze_torques_refuse_wrong_number_of_components(underactuated, lam_c):
    system = uarm2_system(underactuated=underactuated)
    t = chain_terms(system, [0.2, 0.35, 0.0], np.zeros(3))
    with pytest.raises(SystemError_, match="lam"):
        squeeze_torques(system, t, lam_c)  # 3 (fully actuated) or n_e = 2 values expected
