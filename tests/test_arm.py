"""Single planar arm: kinematics and rigid-body dynamics against theory and finite differences.

Finite-difference (FD) tolerances. A central difference with step ε has truncation error
≈ ε²/6·|f'''| and round-off ≈ u·|f|/ε (u = 2.2e-16). The functions here are sums of
sines and cosines of link angles times link lengths, masses and inertias, so every
derivative is bounded by the same scale as the function itself (times powers of
‖q̇‖ for derivatives along q̇). With ε = 1e-6 both errors are ≲ 1e-10 of the scale;
the tolerances below are 1e-7 of the scale, a thousand times above that and many
orders below any real modelling error (which would be of the order of the scale).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmanip.model.arm import (
    Arm,
    KinematicsError,
    com_jacobians,
    coriolis_matrix,
    friction_torque,
    gravity_vector,
    inverse_kinematics_3r,
    kinetic_energy,
    link_angles,
    mass_matrix,
    potential_energy,
    tip_jacobian,
    tip_jacobian_dot,
    tip_jdot_qdot,
    tip_pose,
)
from coopmanip.model.uarm2 import uarm2_arm

EPS = 1e-6  # FD step, see module docstring
FD_RTOL = 1e-7  # FD tolerance relative to the function's scale, see module docstring
HYPO = settings(max_examples=40, deadline=None)


# ---------------------------------------------------------------- independent helpers


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def com_positions(arm: Arm, q) -> np.ndarray:
    """COM of every link from the link geometry, written independently of the library."""
    x, y, phi = arm.base
    out = []
    for k in range(arm.n):
        phi += q[k]
        out.append((x + arm.com[k] * math.cos(phi), y + arm.com[k] * math.sin(phi)))
        x += arm.lengths[k] * math.cos(phi)
        y += arm.lengths[k] * math.sin(phi)
    return np.array(out)


def fd_jacobian(f, q, eps=EPS):
    q = np.asarray(q, dtype=float)
    cols = []
    for i in range(q.size):
        e = np.zeros_like(q)
        e[i] = eps
        cols.append((np.asarray(f(q + e)) - np.asarray(f(q - e))) / (2 * eps))
    return np.stack(cols, axis=-1)


def fd_along(f, q, dq, eps=EPS):
    """d/dt f(q + t q̇) at t = 0 (central difference)."""
    q, dq = np.asarray(q, float), np.asarray(dq, float)
    return (np.asarray(f(q + eps * dq)) - np.asarray(f(q - eps * dq))) / (2 * eps)


def mass_matrix_from_geometry(arm: Arm, q) -> np.ndarray:
    """M = Σ_k m_k J_ckᵀ J_ck + I_k J_ωkᵀ J_ωk, with J_ck from FD of independent COM positions."""
    Jc = fd_jacobian(lambda qq: com_positions(arm, qq), q)  # (n_links, 2, n)
    M = np.zeros((arm.n, arm.n))
    for k in range(arm.n):
        Jw = np.zeros(arm.n)
        Jw[: k + 1] = 1.0  # ω_k = q̇_1 + … + q̇_k
        M += arm.masses[k] * Jc[k].T @ Jc[k] + arm.inertias[k] * np.outer(Jw, Jw)
    return M


# ---------------------------------------------------------------- strategies


@st.composite
def arms(draw, n_links=st.integers(1, 5)):
    n = draw(n_links)
    f = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)  # noqa: E731
    lengths = [draw(f(0.05, 1.0)) for _ in range(n)]
    com = [draw(f(0.0, 1.0)) * l for l in lengths]
    masses = [draw(f(0.05, 5.0)) for _ in range(n)]
    inertias = [draw(f(1e-3, 0.5)) for _ in range(n)]
    base = (draw(f(-1, 1)), draw(f(-1, 1)), draw(f(-math.pi, math.pi)))
    return Arm(lengths=lengths, masses=masses, com=com, inertias=inertias, base=base)


@st.composite
def arm_states(draw, n_links=st.integers(1, 5)):
    arm = draw(arms(n_links))
    q = np.array([draw(st.floats(-2 * math.pi, 2 * math.pi)) for _ in range(arm.n)])
    dq = np.array([draw(st.floats(-3.0, 3.0)) for _ in range(arm.n)])
    return arm, q, dq


def scale_M(arm: Arm) -> float:
    """Upper bound of ‖M‖ for any q: the inertia of the stretched arm about joint 1, times n²."""
    return arm.n**2 * (sum(arm.masses) * sum(arm.lengths) ** 2 + sum(arm.inertias))


# ---------------------------------------------------------------- construction


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(lengths=(0.2, 0.0)), "lengths"),
        (dict(masses=(1.0,)), "masses"),
        (dict(masses=(1.0, -1.0)), "masses"),
        (dict(viscous=(0.1, -0.1)), "friction"),
        (dict(coulomb=(0.1,)), "coulomb"),
        (dict(passive=(True,)), "passive"),
        (dict(coulomb_velocity=0.0), "coulomb_velocity"),
        (dict(com=(0.1, float("nan"))), "finite"),
    ],
)
def test_arm_rejects_invalid_parameters_with_the_field_named(kwargs, match):
    params = dict(lengths=(0.2, 0.2), masses=(1.0, 1.0), com=(0.1, 0.1), inertias=(0.01, 0.01))
    params.update(kwargs)
    with pytest.raises(ValueError, match=match):
        Arm(**params)


def test_arm_accepts_numpy_arrays_for_geometry():
    arm = Arm(lengths=np.array([0.2, 0.3]), masses=np.array([1.0, 2.0]), com=np.array([0.1, 0.1]),
              inertias=np.array([0.01, 0.02]))
    assert arm.lengths == (0.2, 0.3) and arm.n == 2


@pytest.mark.parametrize("field, value", [("viscous", [0.1, 0.2]), ("coulomb", [0.05, 0.0]), ("passive", [True, False])])
def test_arm_accepts_numpy_arrays_for_friction_and_passive_flags(field, value):
    arm = Arm(lengths=(0.2, 0.2), masses=(1.0, 1.0), com=(0.1, 0.1), inertias=(0.01, 0.01),
              **{field: np.array(value)})
    assert getattr(arm, field) == tuple(value)


# ---------------------------------------------------------------- kinematics


@HYPO
@given(arm_states())
def test_tip_pose_matches_independent_forward_kinematics(state):
    arm, q, _ = state
    # tip = the COM formula with r_k = l_k on the last link: rebuild it from com_positions' walk
    x, y, phi = arm.base
    for k in range(arm.n):
        phi += q[k]
        x += arm.lengths[k] * math.cos(phi)
        y += arm.lengths[k] * math.sin(phi)
    tip = tip_pose(arm, q)
    # round-off only: sums of n ≤ 5 products of magnitude ≤ 1 m
    np.testing.assert_allclose(tip[:2], [x, y], atol=1e-12)
    np.testing.assert_allclose(wrap(tip[2] - phi), 0.0, atol=1e-12)
    np.testing.assert_allclose(link_angles(arm, q)[-1], tip[2], atol=1e-12)


@HYPO
@given(arm_states())
def test_tip_jacobian_matches_finite_differences(state):
    arm, q, _ = state
    scale = sum(arm.lengths) + 1.0  # position rows ~ Σl, angle row ~ 1
    np.testing.assert_allclose(tip_jacobian(arm, q), fd_jacobian(lambda qq: tip_pose(arm, qq), q),
                               atol=FD_RTOL * scale)


@HYPO
@given(arm_states())
def test_tip_jacobian_dot_matches_finite_difference_along_dq(state):
    arm, q, dq = state
    scale = (sum(arm.lengths) + 1.0) * (1.0 + np.abs(dq).sum())
    np.testing.assert_allclose(tip_jacobian_dot(arm, q, dq), fd_along(lambda qq: tip_jacobian(arm, qq), q, dq),
                               atol=FD_RTOL * scale)


@HYPO
@given(arm_states())
def test_tip_jdot_qdot_is_tip_acceleration_at_zero_joint_acceleration(state):
    arm, q, dq = state
    # consistency with J̇ (same arithmetic up to ordering: round-off)
    np.testing.assert_allclose(tip_jdot_qdot(arm, q, dq), tip_jacobian_dot(arm, q, dq) @ dq,
                               atol=1e-12 * (sum(arm.lengths) + 1) * (1 + np.abs(dq).sum()) ** 2)
    # independent oracle: second central difference of the tip pose along q(t) = q + t q̇.
    # Step 1e-3: truncation ε²/12·|d⁴x/dt⁴| ≤ 1e-7·Σl‖q̇‖⁴, round-off 4u|x|/ε² ≈ 1e-9 m;
    # tolerance 1e-6 of Σl(1 + ‖q̇‖₁)⁴ covers both.
    h = 1e-3
    second = (tip_pose(arm, q + h * dq) - 2 * tip_pose(arm, q) + tip_pose(arm, q - h * dq)) / h**2
    scale = (sum(arm.lengths) + 1.0) * (1.0 + np.abs(dq).sum()) ** 4
    np.testing.assert_allclose(tip_jdot_qdot(arm, q, dq), second, atol=1e-6 * scale)


@HYPO
@given(arm_states())
def test_com_jacobians_match_finite_differences_of_independent_com_positions(state):
    arm, q, _ = state
    Jc = com_jacobians(arm, q)
    assert Jc.shape == (arm.n, 2, arm.n)
    np.testing.assert_allclose(Jc, fd_jacobian(lambda qq: com_positions(arm, qq), q),
                               atol=FD_RTOL * sum(arm.lengths))
    # link k's COM does not move with the joints beyond k (exactly zero, structural)
    for k in range(arm.n):
        assert not Jc[k, :, k + 1 :].any()


# ---------------------------------------------------------------- dynamics


@HYPO
@given(arm_states())
def test_mass_matrix_symmetric_positive_definite(state):
    arm, q, _ = state
    M = mass_matrix(arm, q)
    scale = scale_M(arm)
    np.testing.assert_allclose(M, M.T, atol=1e-14 * scale)  # round-off of a symmetric product
    # Theory: M = Tᵀ N T with N ⪰ diag(I_k) (the H∘cos part is a sum of Gram matrices) and
    # ‖T⁻¹‖₂ ≤ 2 (T⁻¹ is the bidiagonal difference matrix), so λ_min(M) ≥ min(I_k)/4.
    lam_min = np.linalg.eigvalsh(0.5 * (M + M.T))[0]
    assert lam_min >= min(arm.inertias) / 4 * (1 - 1e-9)
    np.linalg.cholesky(M)  # raises if not positive definite


@HYPO
@given(arm_states())
def test_mass_matrix_equals_sum_of_link_inertias_from_geometry(state):
    """Independent M: Σ m_k J_ckᵀ J_ck + I_k J_ωkᵀ J_ωk with COM Jacobians by finite differences."""
    arm, q, dq = state
    M = mass_matrix(arm, q)
    # error of the FD COM Jacobians (≤ 1e-10·Σl) enters M times m·Σl: 1e-7·scale covers it
    np.testing.assert_allclose(M, mass_matrix_from_geometry(arm, q), atol=FD_RTOL * scale_M(arm))
    assert kinetic_energy(arm, q, dq) == pytest.approx(0.5 * dq @ M @ dq, rel=1e-12)


@HYPO
@given(arm_states())
def test_mdot_minus_2c_is_skew_symmetric(state):
    arm, q, dq = state
    Mdot = fd_along(lambda qq: mass_matrix(arm, qq), q, dq)
    S = Mdot - 2 * coriolis_matrix(arm, q, dq)
    # FD error of Ṁ ≤ 1e-10·‖M‖(1+‖q̇‖)³ (module docstring); C itself is exact.
    tol = FD_RTOL * scale_M(arm) * (1 + np.abs(dq).sum()) ** 3
    np.testing.assert_allclose(S + S.T, 0.0, atol=tol)
    if arm.n == 1:  # one link: M is constant, so C must vanish exactly
        assert not coriolis_matrix(arm, q, dq).any()


@HYPO
@given(arm_states())
def test_coriolis_term_equals_euler_lagrange(state):
    """C(q, q̇) q̇ = Ṁ q̇ − ½ ∂(q̇ᵀ M(q) q̇)/∂q: the Euler–Lagrange equations of T = ½ q̇ᵀ M q̇."""
    arm, q, dq = state
    Mdot = fd_along(lambda qq: mass_matrix(arm, qq), q, dq)
    grad_T2 = fd_jacobian(lambda qq: dq @ mass_matrix(arm, qq) @ dq, q)
    expected = Mdot @ dq - 0.5 * grad_T2
    tol = FD_RTOL * scale_M(arm) * (1 + np.abs(dq).sum()) ** 3
    np.testing.assert_allclose(coriolis_matrix(arm, q, dq) @ dq, expected, atol=tol)


@HYPO
@given(arm_states(), st.floats(-12, 12), st.floats(-12, 12))
def test_gravity_vector_is_gradient_of_potential_energy(state, gx, gy):
    arm, q, _ = state
    g = (gx, gy)
    # potential against the independent COM positions (round-off)
    V = -sum(m * (gx * c[0] + gy * c[1]) for m, c in zip(arm.masses, com_positions(arm, q)))
    scale = sum(arm.masses) * (abs(gx) + abs(gy) + 1) * (sum(arm.lengths) + 2)
    assert potential_energy(arm, q, g) == pytest.approx(V, abs=1e-12 * scale)
    np.testing.assert_allclose(gravity_vector(arm, q, g), fd_jacobian(lambda qq: potential_energy(arm, qq, g), q),
                               atol=FD_RTOL * scale)


def test_zero_gravity_gives_zero_gravity_vector():
    arm = uarm2_arm()
    assert not gravity_vector(arm, [0.3, -1.0, 2.0], (0.0, 0.0)).any()


# ---------------------------------------------------------------- textbook two-link arm


def test_two_link_arm_matches_spong_hutchinson_vidyasagar():
    """Planar elbow manipulator, Spong, Hutchinson & Vidyasagar, *Robot Modeling and Control*
    (Wiley 2006), ch. 7 (dynamics; the two-link planar elbow example):
    d11 = m1 lc1² + m2 (l1² + lc2² + 2 l1 lc2 cos q2) + I1 + I2,
    d12 = m2 (lc2² + l1 lc2 cos q2) + I2,  d22 = m2 lc2² + I2,
    h = −m2 l1 lc2 sin q2,  C = [[h q̇2, h (q̇1 + q̇2)], [−h q̇1, 0]],
    φ1 = (m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1 + q2),  φ2 = m2 lc2 g cos(q1 + q2)
    (gravity along −y). The Christoffel-form C is unique, so C is compared entry by entry.
    Parameters: the UArm II links 1–2 of SPEC §1, g = 9.81 m/s².
    """
    m1, m2, I1, I2, l1, l2, lc1, lc2 = 0.850, 0.850, 0.0075, 0.0075, 0.203, 0.203, 0.096, 0.096
    arm = Arm(lengths=(l1, l2), masses=(m1, m2), com=(lc1, lc2), inertias=(I1, I2))
    g = 9.81
    rng = np.random.default_rng(7)
    for _ in range(10):
        q1, q2 = rng.uniform(-np.pi, np.pi, 2)
        dq = rng.uniform(-2, 2, 2)
        D = np.array([
            [m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * np.cos(q2)) + I1 + I2,
             m2 * (lc2**2 + l1 * lc2 * np.cos(q2)) + I2],
            [m2 * (lc2**2 + l1 * lc2 * np.cos(q2)) + I2, m2 * lc2**2 + I2],
        ])
        h = -m2 * l1 * lc2 * np.sin(q2)
        C = np.array([[h * dq[1], h * (dq[0] + dq[1])], [-h * dq[0], 0.0]])
        phi = np.array([(m1 * lc1 + m2 * l1) * g * np.cos(q1) + m2 * lc2 * g * np.cos(q1 + q2),
                        m2 * lc2 * g * np.cos(q1 + q2)])
        q = np.array([q1, q2])
        # closed forms vs the library: same quantities, different arithmetic → round-off only
        np.testing.assert_allclose(mass_matrix(arm, q), D, rtol=1e-12, atol=1e-15)
        assert kinetic_energy(arm, q, dq) == pytest.approx(0.5 * dq @ D @ dq, rel=1e-12)
        np.testing.assert_allclose(coriolis_matrix(arm, q, dq), C, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(gravity_vector(arm, q, (0.0, -g)), phi, rtol=1e-12, atol=1e-14)


# ---------------------------------------------------------------- friction


def test_friction_torque_formula():
    """−(viscous·q̇ + coulomb·tanh(q̇/v_s)), SPEC §4; expected values by hand with math.tanh."""
    arm = Arm(lengths=(0.2, 0.2, 0.2), masses=(1, 1, 1), com=(0.1, 0.1, 0.1), inertias=(0.01, 0.01, 0.01),
              viscous=(0.1, 0.2, 0.0), coulomb=(0.05, 0.0, 0.3), coulomb_velocity=0.02)
    dq = np.array([0.01, -1.5, -0.004])
    expected = [-(0.1 * 0.01 + 0.05 * math.tanh(0.5)), -(0.2 * -1.5), -(0.3 * math.tanh(-0.2))]
    np.testing.assert_allclose(friction_torque(arm, dq), expected, rtol=1e-14)
    # dissipative: τ_fᵀ q̇ ≤ 0, and zero at rest
    assert friction_torque(arm, dq) @ dq < 0
    assert not friction_torque(arm, np.zeros(3)).any()
    # frictionless default
    assert not friction_torque(uarm2_arm(), [1.0, -2.0, 3.0]).any()


# ---------------------------------------------------------------- inverse kinematics


@st.composite
def arm3_configurations(draw):
    f = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)  # noqa: E731
    lengths = (draw(f(0.1, 0.5)), draw(f(0.1, 0.5)), draw(f(0.05, 0.3)))
    base = (draw(f(-1, 1)), draw(f(-1, 1)), draw(f(-math.pi, math.pi)))
    arm = Arm(lengths=lengths, masses=(1, 1, 1), com=(0.1, 0.1, 0.1), inertias=(0.01,) * 3, base=base)
    q2 = draw(f(0.1, math.pi - 0.1)) * draw(st.sampled_from([-1, 1]))  # |sin q2| ≥ sin 0.1: away from singular
    q = np.array([draw(f(-math.pi, math.pi)), q2, draw(f(-math.pi, math.pi))])
    return arm, q


def assert_pose_equal(a, b, atol):
    np.testing.assert_allclose(a[:2], b[:2], atol=atol)
    np.testing.assert_allclose(wrap(a[2] - b[2]), 0.0, atol=atol)


@HYPO
@given(arm3_configurations())
def test_inverse_kinematics_round_trip_both_elbows(config):
    arm, q = config
    pose = tip_pose(arm, q)
    for elbow in (1, -1):
        q_ik = inverse_kinematics_3r(arm, pose, elbow=elbow)
        # FK(IK(pose)) = pose; round-off amplified by 1/|sin q2| ≤ 10 (acos near ±1)
        assert_pose_equal(tip_pose(arm, q_ik), pose, atol=1e-9)
        assert np.sign(np.sin(q_ik[1])) == elbow  # elbow convention: +1 ⇔ sin q2 > 0
    # the branch of q itself gives back q (angles modulo 2π)
    q_same = inverse_kinematics_3r(arm, pose, elbow=int(np.sign(np.sin(q[1]))))
    np.testing.assert_allclose(wrap(q_same - q), 0.0, atol=1e-8)


def test_inverse_kinematics_default_branch_is_elbow_up():
    arm = uarm2_arm()
    pose = tip_pose(arm, [0.4, 1.0, -0.5])
    np.testing.assert_array_equal(inverse_kinematics_3r(arm, pose), inverse_kinematics_3r(arm, pose, elbow=1))


def test_inverse_kinematics_keeps_branch_and_revolution_by_continuity():
    """A joint path that crosses ±π on q1 and q3 and stays on sin q2 < 0: IK with q_near follows it."""
    arm = uarm2_arm(base=(0.1, -0.2, 0.4))
    t = np.linspace(0.0, 1.0, 201)
    q_path = np.array([3.0, -1.2, -2.9]) + np.outer(t, [0.6, 0.5, -0.7])  # q1 → 3.6, q3 → −3.6: beyond ±π
    q = q_path[0]
    for q_true in q_path[1:]:
        q = inverse_kinematics_3r(arm, tip_pose(arm, q_true), q_near=q)
        # same values, not just modulo 2π: round-off of acos/atan2 at |sin q2| ≥ 0.4
        np.testing.assert_allclose(q, q_true, atol=1e-9)
    # q_near wins over elbow: asking for the other branch is ignored when q_near is given
    q_near = inverse_kinematics_3r(arm, tip_pose(arm, q_path[-1]), elbow=1, q_near=q_path[-1])
    np.testing.assert_allclose(q_near, q_path[-1], atol=1e-9)


@pytest.mark.parametrize(
    "pose",
    [
        (1.0, 0.0, 0.0),  # wrist 0.797 m from the base: beyond l1 + l2 = 0.406 m
        (0.203, 0.0, 0.0),  # wrist at the base: reachable since l1 = l2 ...
    ],
)
def test_inverse_kinematics_reach_limits_uarm(pose):
    arm = uarm2_arm()
    if pose[0] == 1.0:
        with pytest.raises(KinematicsError, match=r"out of reach.*0\.7970 m.*\[0\.0000, 0\.4060\] m"):
            inverse_kinematics_3r(arm, pose)
    else:
        q = inverse_kinematics_3r(arm, pose)  # ... folded: q2 = ±π
        assert_pose_equal(tip_pose(arm, q), np.asarray(pose), atol=1e-12)


def test_inverse_kinematics_inner_reach_limit():
    """With l1 ≠ l2 a wrist closer than |l1 − l2| to the base is unreachable too."""
    arm = Arm(lengths=(0.3, 0.1, 0.1), masses=(1, 1, 1), com=(0.1, 0.05, 0.05), inertias=(0.01,) * 3)
    with pytest.raises(KinematicsError, match=r"out of reach.*\[0\.2000, 0\.4000\] m"):
        inverse_kinematics_3r(arm, (0.15, 0.0, 0.0))  # wrist at 0.05 m


def test_inverse_kinematics_refuses_non_3r_and_bad_elbow():
    arm2 = Arm(lengths=(0.2, 0.2), masses=(1, 1), com=(0.1, 0.1), inertias=(0.01, 0.01))
    with pytest.raises(KinematicsError, match="3-link arm, got 2"):
        inverse_kinematics_3r(arm2, (0.2, 0.1, 0.0))
    with pytest.raises(ValueError, match="elbow must be"):
        inverse_kinematics_3r(uarm2_arm(), (0.3, 0.2, 0.0), elbow=0)
