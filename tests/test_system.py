"""Closed chain of paper §2: constraints, B, the reduced model (eqs. 1, 4, 7, 8, 12) and refusals.

Runs on the UArm II default (fully actuated and underactuated, SPEC §1) and on a random
3-arm system (tests/conftest.py), at random object states near each system's nominal pose.

Finite-difference (FD) tolerances. Every quantity here is a smooth function of x_o
whose derivatives are bounded by powers of 1/σ_min(J_tip) ≈ 10 (the arms stay ≥ 0.1 in
σ_min near the nominal poses). With the central step ε = 1e-6 the truncation error
(ε²·f''') and round-off (u·|f|/ε) are both ≲ 1e-9 of the quantity's scale; the
tolerances are 1e-6 of the scale: 1000× margin, and far below a modelling error,
which is of the order of the scale itself.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import block_diag

from coopmanip.model.arm import (
    Arm,
    KinematicsError,
    tip_jacobian,
    tip_pose,
)
from coopmanip.model.arm import kinetic_energy as arm_kinetic_energy
from coopmanip.model.system import (
    CooperativeSystem,
    RigidObject,
    SystemError_,
    chain_terms,
    grasp_poses,
    joint_state,
    kinetic_energy,
    object_jacobian,
    object_state,
    permutation_active_passive,
    reduced_dynamics,
)
from coopmanip.model.uarm2 import BASE_DISTANCE, uarm2_arm, uarm2_system
from coopmanip.presets import paper_task

EPS = 1e-6  # FD step, module docstring
FD_RTOL = 1e-6  # FD tolerance relative to the scale, module docstring
N_STATES = 5  # random object states per system


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def random_states(x0, n=N_STATES, seed=0):
    """Object states near x0: ±1 cm, ±0.1 rad, velocities up to 0.1 m/s and 0.5 rad/s."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        x = np.asarray(x0) + rng.uniform(-1, 1, 3) * [0.01, 0.01, 0.1]
        dx = rng.uniform(-1, 1, 3) * [0.1, 0.1, 0.5]
        yield x, dx


def assert_tips_on_grasps(system, x_o, q, atol):
    G = grasp_poses(system, x_o)
    for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
        tip = tip_pose(arm, q[sl])
        np.testing.assert_allclose(tip[:2], G[i, :2], atol=atol, err_msg=f"arm {i + 1} position")
        np.testing.assert_allclose(wrap(tip[2] - G[i, 2]), 0.0, atol=atol, err_msg=f"arm {i + 1} angle")


def theta_of(system, x_o, q_near):
    """θ(x_o) = [x_o; q(x_o)], the joints following by IK on the branch of q_near."""
    return np.concatenate([x_o, joint_state(system, x_o, q_near=q_near)])


# ---------------------------------------------------------------- kinematics of the chain


def test_loop_closure_at_random_poses(case):
    for x, _ in random_states(case.x_o):
        q = joint_state(case.system, x)
        # IK round-off: acos/atan2 amplified by 1/|sin q2| ≤ 2 here
        assert_tips_on_grasps(case.system, x, q, atol=1e-12)


def test_grasp_poses_geometry():
    """Grasp i at p_o + R(φ_o) r_i, angle φ_o + β_i; UArm bar grasps at ±0.046 m, β = 90° (SPEC §1)."""
    system = uarm2_system()
    G = grasp_poses(system, [0.2, 0.35, np.pi / 2])
    # bar rotated by 90°: its ends are at (0.2, 0.35 ∓ 0.046); end-effectors at 180°
    np.testing.assert_allclose(G, [[0.2, 0.35 - 0.046, np.pi], [0.2, 0.35 + 0.046, np.pi]], atol=1e-15)


def test_object_jacobian_matches_finite_differences(case):
    for x, _ in random_states(case.x_o):
        for i in range(case.system.m):
            fd = np.column_stack([
                (grasp_poses(case.system, x + EPS * e)[i] - grasp_poses(case.system, x - EPS * e)[i]) / (2 * EPS)
                for e in np.eye(3)
            ])
            np.testing.assert_allclose(object_jacobian(case.system, x, i), fd, atol=FD_RTOL)


def test_joint_velocities_satisfy_the_velocity_constraint(case):
    """Φ θ̇ = J_o ẋ_o + J q̇ = 0 (eq. 1), and each tip moves with its grasp (independent FD)."""
    for x, dx in random_states(case.x_o):
        q, dq = joint_state(case.system, x, dx)
        terms = chain_terms(case.system, x, dx, q, dq)
        scale = 1 + np.abs(dq).max()
        np.testing.assert_allclose(terms.J_o @ dx + terms.J @ dq, 0.0, atol=1e-12 * scale)  # round-off
        G_dot = (grasp_poses(case.system, x + EPS * dx) - grasp_poses(case.system, x - EPS * dx)) / (2 * EPS)
        for i, (arm, sl) in enumerate(zip(case.system.arms, case.system.slices)):
            np.testing.assert_allclose(tip_jacobian(arm, q[sl]) @ dq[sl], G_dot[i], atol=FD_RTOL * scale)


def test_chain_terms_computes_the_joint_state_when_not_given(case):
    x, dx = next(random_states(case.x_o))
    q, dq = joint_state(case.system, x, dx)
    a, b = chain_terms(case.system, x, dx), chain_terms(case.system, x, dx, q, dq)
    for name in ("q", "dq", "B", "Bdot", "M", "C", "g"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_B_matches_finite_differences_of_theta(case):
    """B = ∂θ/∂x_o with θ(x_o) = [x_o; q(x_o)] and q by IK (eq. 1)."""
    for x, dx in random_states(case.x_o):
        terms = chain_terms(case.system, x, dx)
        fd = np.column_stack([
            (theta_of(case.system, x + EPS * e, terms.q) - theta_of(case.system, x - EPS * e, terms.q)) / (2 * EPS)
            for e in np.eye(3)
        ])
        np.testing.assert_allclose(terms.B, fd, atol=FD_RTOL * (1 + np.abs(terms.B).max()))
        # B spans the constraint's null space: Φ B = J_o + J B_q = 0 (round-off)
        Phi = np.hstack([terms.J_o, terms.J])
        np.testing.assert_allclose(Phi @ terms.B, 0.0, atol=1e-12 * (1 + np.abs(terms.B).max()))
        np.testing.assert_array_equal(terms.B[:3], np.eye(3))


def test_Bdot_matches_finite_difference_along_the_motion(case):
    """Ḃ = d/dt B(x_o + t ẋ_o) at t = 0, the joints following by IK."""
    for x, dx in random_states(case.x_o):
        terms = chain_terms(case.system, x, dx)
        B = lambda xx: chain_terms(case.system, xx, dx).B  # noqa: E731
        fd = (B(x + EPS * dx) - B(x - EPS * dx)) / (2 * EPS)
        np.testing.assert_allclose(terms.Bdot, fd, atol=FD_RTOL * (1 + np.abs(terms.B).max()) ** 2)


def test_object_state_inverts_joint_state(case):
    for x, dx in random_states(case.x_o):
        q, dq = joint_state(case.system, x, dx)
        for i in range(case.system.m):
            x_back, dx_back = object_state(case.system, q, dq, arm=i)
            # round-off through FK and one 3×3 solve
            np.testing.assert_allclose(x_back[:2], x[:2], atol=1e-12)
            np.testing.assert_allclose(wrap(x_back[2] - x[2]), 0.0, atol=1e-12)
            np.testing.assert_allclose(dx_back, dx, atol=1e-11)
            np.testing.assert_allclose(object_state(case.system, q, arm=i), x_back, atol=0)


def test_object_angle_is_returned_modulo_two_pi(uarm_full):
    x = np.array([0.2, 0.35, 2 * np.pi + 0.05])  # same physical pose as φ_o = 0.05
    q = joint_state(uarm_full, x)
    assert_tips_on_grasps(uarm_full, x, q, atol=1e-12)
    np.testing.assert_allclose(object_state(uarm_full, q), [0.2, 0.35, 0.05], atol=1e-12)


# ---------------------------------------------------------------- dynamics of the chain


def test_chain_kinetic_energy_is_sum_of_arms_and_object(case):
    """½ θ̇ᵀ M θ̇ = ½ m_o |v|² + ½ I_o ω² + Σ_i ½ q̇_iᵀ M_i q̇_i (composition written independently)."""
    system = case.system
    for x, dx in random_states(case.x_o):
        terms = chain_terms(system, x, dx)
        expected = 0.5 * system.obj.mass * (dx[0] ** 2 + dx[1] ** 2) + 0.5 * system.obj.inertia * dx[2] ** 2
        expected += sum(arm_kinetic_energy(a, terms.q[sl], terms.dq[sl]) for a, sl in zip(system.arms, system.slices))
        assert kinetic_energy(terms) == pytest.approx(expected, rel=1e-12)


def test_reduced_mass_matrix_symmetric_positive_definite(case):
    for x, dx in random_states(case.x_o):
        red = reduced_dynamics(chain_terms(case.system, x, dx))
        np.testing.assert_allclose(red.M, red.M.T, atol=1e-14 * np.abs(red.M).max())  # round-off
        # M̄ = BᵀMB with M ≻ 0 and B of full column rank (its top block is I): M̄ ⪰ λ_min(M) I
        lam_M = np.linalg.eigvalsh(chain_terms(case.system, x, dx).M)[0]
        assert np.linalg.eigvalsh(red.M)[0] >= lam_M * (1 - 1e-9)


def test_reduced_mdot_minus_2c_is_skew_symmetric(case):
    """Ṁ̄ − 2C̄ skew (SPEC §2: the reduced model keeps the Christoffel property); Ṁ̄ by FD along the motion."""
    for x, dx in random_states(case.x_o):
        red = reduced_dynamics(chain_terms(case.system, x, dx))
        Mbar = lambda xx: reduced_dynamics(chain_terms(case.system, xx, dx)).M  # noqa: E731
        Mbar_dot = (Mbar(x + EPS * dx) - Mbar(x - EPS * dx)) / (2 * EPS)
        S = Mbar_dot - 2 * red.C
        np.testing.assert_allclose(S + S.T, 0.0, atol=FD_RTOL * np.abs(red.M).max())
        # not vacuous: C̄ is far from zero at these speeds
        assert np.abs(red.C).max() > 1e-4 * np.abs(red.M).max()


def test_reduced_dynamics_definitions(case):
    """Eq. (7): M̄ = BᵀMB, C̄ = BᵀMḂ + BᵀCB, ḡ = Bᵀg, here with a non-zero gravity."""
    system = CooperativeSystem(arms=case.system.arms, obj=case.system.obj, gravity=(1.5, -9.81),
                               elbows=case.system.elbows)
    for x, dx in random_states(case.x_o, n=2):
        t = chain_terms(system, x, dx)
        red = reduced_dynamics(t)
        np.testing.assert_allclose(red.M, t.B.T @ t.M @ t.B, rtol=1e-13, atol=0)
        np.testing.assert_allclose(red.C, t.B.T @ t.M @ t.Bdot + t.B.T @ t.C @ t.B, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(red.g, t.B.T @ t.g, rtol=1e-13, atol=1e-15)
        # object gravity g_o = −m_o g (potential m_o g·p)
        np.testing.assert_allclose(t.g[:3], [-system.obj.mass * 1.5, system.obj.mass * 9.81, 0.0], rtol=1e-15)


def test_eq12_equals_eq7(case):
    """The underactuated reduced model (eq. 12, permuted coordinates θ̃ = [x_o; q_a; q_p]) is eq. (7).

    Built explicitly: q̃ = P_AP q, J_AP = J P_APᵀ (the paper prints J P_AP; with q̃ = P_AP q
    the chain rule gives J q̇ = J P_APᵀ q̃̇), B̃ = [I; −J_AP⁻¹ J_o] (eq. 8),
    M̃ = diag(M_o, P M_q Pᵀ), C̃ = diag(0, P C_q Pᵀ), g̃ = [g_o; P g_q] (eq. 9).
    """
    system = CooperativeSystem(arms=case.system.arms, obj=case.system.obj, gravity=(0.7, -2.0),
                               elbows=case.system.elbows)
    P = permutation_active_passive(system)
    np.testing.assert_array_equal(P @ P.T, np.eye(system.n_q))
    n_a = system.n_active
    for x, dx in random_states(case.x_o, n=3):
        t = chain_terms(system, x, dx)
        qt = P @ t.q
        np.testing.assert_array_equal(qt[:n_a], t.q[~system.passive])
        np.testing.assert_array_equal(qt[n_a:], t.q[system.passive])
        J_AP = t.J @ P.T
        Bt = np.vstack([np.eye(3), -np.linalg.solve(J_AP, t.J_o)])
        np.testing.assert_allclose(Bt[3:], P @ t.B[3:], atol=1e-12 * np.abs(t.B).max())
        Bt_dot = np.vstack([np.zeros((3, 3)), P @ t.Bdot[3:]])
        Mq, Cq = t.M[3:, 3:], t.C[3:, 3:]
        Mt = block_diag(t.M[:3, :3], P @ Mq @ P.T)
        Ct = block_diag(t.C[:3, :3], P @ Cq @ P.T)
        gt = np.concatenate([t.g[:3], P @ t.g[3:]])
        red = reduced_dynamics(t)
        atol = 1e-12 * np.abs(red.M).max()  # round-off of reordered sums
        np.testing.assert_allclose(Bt.T @ Mt @ Bt, red.M, atol=atol)
        np.testing.assert_allclose(Bt.T @ (Mt @ Bt_dot + Ct @ Bt), red.C, atol=atol)
        np.testing.assert_allclose(Bt.T @ gt, red.g, atol=1e-12 * (1 + np.abs(red.g).max()))
        # and the inputs: τ̃_v = B̃ᵀ [τ_v1; P τ_vq] equals Bᵀ τ_v for any τ_v
        tau_v = np.random.default_rng(1).normal(size=3 + system.n_q)
        np.testing.assert_allclose(Bt.T @ np.concatenate([tau_v[:3], P @ tau_v[3:]]), t.B.T @ tau_v, atol=1e-12)


# ---------------------------------------------------------------- counts of the theory


def test_actuation_counts():
    """n_e = n(m − 1) − n_p if n_a > n, else 0 (paper §2.3, after eq. 14)."""
    full, under = uarm2_system(), uarm2_system(underactuated=True)
    assert (full.n_q, full.n_active, full.n_passive, full.n_squeeze, full.n_e) == (6, 6, 0, 3, 3)
    assert (under.n_active, under.n_passive, under.n_e) == (5, 1, 2)
    # n_a = n = 3: allowed for position control, but no squeeze component is controllable
    arms = (uarm2_arm(passive=(True, True, False)), uarm2_arm((BASE_DISTANCE, 0, 0), passive=(False, True, False)))
    edge = CooperativeSystem(arms=arms, obj=full.obj, elbows=(-1, 1))
    assert (edge.n_active, edge.n_e) == (3, 0)
    np.testing.assert_array_equal(edge.passive, [True, True, False, False, True, False])


def test_three_arm_counts(three_arm, three_arm_under):
    assert (three_arm.m, three_arm.n_q, three_arm.n_squeeze, three_arm.n_e) == (3, 9, 6, 6)
    assert (three_arm_under.n_passive, three_arm_under.n_e) == (2, 4)


# ---------------------------------------------------------------- refusals


def _obj(m):
    # m grasp points spread over the bar, ±0.046 m at its ends (two grasps at one point are refused)
    return RigidObject(0.025, 2.3e-5, grasps=tuple((0.046 * (2 * i / max(m - 1, 1) - 1), 0.0, np.pi / 2)
                                                   for i in range(m)))


def test_refuses_an_arm_with_two_joints():
    arm2 = Arm(lengths=(0.2, 0.2), masses=(1, 1), com=(0.1, 0.1), inertias=(0.01, 0.01))
    with pytest.raises(SystemError_, match=r"arms\[1\]: has 2 joints.*exactly 3"):
        CooperativeSystem(arms=(uarm2_arm(), arm2), obj=_obj(2))


def test_refuses_fewer_active_joints_than_object_dof():
    arms = (uarm2_arm(passive=(True, True, False)), uarm2_arm((BASE_DISTANCE, 0, 0), passive=(True, False, True)))
    with pytest.raises(SystemError_, match=r"only 2 active joints.*n_a ≥ n = 3"):
        CooperativeSystem(arms=arms, obj=_obj(2))


def test_refuses_mismatched_grasp_count():
    with pytest.raises(SystemError_, match="3 grasps for 2 arms"):
        CooperativeSystem(arms=(uarm2_arm(), uarm2_arm((BASE_DISTANCE, 0, 0))), obj=_obj(3))


@pytest.mark.parametrize("elbows", [(1,), (1, 0), (2, -1)])
def test_refuses_bad_elbows(elbows):
    with pytest.raises(SystemError_, match="elbows"):
        CooperativeSystem(arms=(uarm2_arm(), uarm2_arm((BASE_DISTANCE, 0, 0))), obj=_obj(2), elbows=elbows)


@pytest.mark.parametrize(
    "kwargs, match",
    [(dict(mass=0.0), "mass and inertia must be > 0"), (dict(inertia=-1.0), "mass and inertia must be > 0"),
     (dict(grasps=((0.0, 0.0),)), "each grasp is")],
)
def test_refuses_bad_object(kwargs, match):
    params = dict(mass=0.025, inertia=2.3e-5, grasps=((0.0, 0.0, 0.0),))
    params.update(kwargs)
    with pytest.raises(SystemError_, match=match):
        RigidObject(**params)


def test_refuses_gravity_that_is_not_an_in_plane_2_vector():
    with pytest.raises(SystemError_, match="gravity"):
        CooperativeSystem(arms=(uarm2_arm(), uarm2_arm((BASE_DISTANCE, 0, 0))), obj=_obj(2), gravity=(0.0, -9.81, 0.0))


def test_unreachable_object_pose_names_the_arm(uarm_full):
    # object 1 m above arm 2's base: arm 2 (and arm 1) cannot reach; arm 1 is checked first
    with pytest.raises(KinematicsError, match=r"arm 1: pose .* out of reach"):
        joint_state(uarm_full, [0.45, 1.0, 0.0])
    # a pose only arm 2 cannot reach: bar near arm 1's base
    with pytest.raises(KinematicsError, match=r"arm 2: pose .* out of reach"):
        joint_state(uarm_full, [0.0, 0.15, 0.0])


# ---------------------------------------------------------------- conditioning of the paper's task


@pytest.mark.parametrize("underactuated", [False, True])
def test_paper_task_path_is_well_conditioned(underactuated):
    """SPEC §1: along the paper's path the smallest |sin q2| of both arms is ≈ 0.9; require ≥ 0.85.

    Also the elbow branches of uarm2.py (arm 1: sin q2 < 0, arm 2: sin q2 > 0) are kept, the
    loop closes, and joint_state with min_sigma = 0.05 accepts the whole path.
    """
    system = uarm2_system(underactuated=underactuated)
    q_near, sin_q2 = None, []
    for x in paper_task().sample(5.0, 501):
        q = joint_state(system, x, q_near=q_near, min_sigma=0.05)
        assert_tips_on_grasps(system, x, q, atol=1e-12)
        sin_q2.append(np.sin(q[[1, 4]]))
        q_near = q
    sin_q2 = np.array(sin_q2)
    assert (sin_q2[:, 0] < 0).all() and (sin_q2[:, 1] > 0).all()
    assert np.abs(sin_q2).min() >= 0.85


def test_min_sigma_refuses_a_near_singular_pose(uarm_full):
    """Both wrists at 99 % of l1 + l2 (nearly stretched arms, |sin q2| ≈ 0.28, σ_min ≈ 0.02)."""
    l = 0.203  # SPEC §1 link length
    dx = BASE_DISTANCE / 2 - 0.046  # horizontal wrist offset from each base, bar centred between bases
    x = np.array([BASE_DISTANCE / 2, np.sqrt((0.99 * 2 * l) ** 2 - dx**2) + l, 0.0])
    q = joint_state(uarm_full, x)  # reachable ...
    assert np.abs(np.sin(q[[1, 4]])).max() < 0.3
    with pytest.raises(KinematicsError, match=r"arm 1: near a singularity .* < 0\.05"):
        joint_state(uarm_full, x, min_sigma=0.05)  # ... but refused as near-singular
