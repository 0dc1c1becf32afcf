"""Spatial cooperative manipulators (n = 6, SPEC §5): UR5e arms holding a box, oracles from theory.

The same cooperative layer as the planar tests (B, Ḃ, the reduced model, the force split,
eqs. (6), (11), (13)–(16), the plant), evaluated with URDF arms and the spatial object:
loop closure, Ṁ − 2C skew for the whole chain (the object's Euler-rate block included),
Newton–Euler for the object, energy and work balance, zero squeeze under position control,
a commanded squeeze reproduced with its sign, zero torque at a passive joint, and the
game-theory law's Lyapunov function decreasing along a run.

Tolerances. Round-off of the 18×18 to 24×24 solves with cond ≲ 1e5 is ≈ 1e-11 of the
scale (measured ≲ 1e-12), so 1e-9 of the scale is a wide margin that still catches any
wrong sign or missing term (of the order of the terms themselves). Finite differences
(FD): central, step 1e-6, with IK re-solved at each point to 1e-14: error ≈ 1e-8; tolerance 1e-6.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import simpson

pytest.importorskip("pinocchio")

from coopmanip.controllers.cooperative import CooperativeController, Measurement, SqueezeLaw  # noqa: E402
from coopmanip.controllers.laws import ComputedTorqueLaw, GameTheoryLaw  # noqa: E402
from coopmanip.forces import (  # noqa: E402
    generalized_object_force,
    object_wrenches,
    position_torques,
    split_wrench,
    squeeze_coordinates,
    squeeze_partition,
    squeeze_torques,
)
from coopmanip.model.objects import euler_rate_matrix, euler_rate_matrix_dot, rotation_rpy  # noqa: E402
from coopmanip.model.system import (  # noqa: E402
    chain_terms,
    grasp_poses,
    joint_state,
    kinetic_energy,
    object_state,
    potential_energy,
    reduced_dynamics,
)
from coopmanip.model.ur5e import ur5e_box_system  # noqa: E402
from coopmanip.plant import Plant, constrained_dynamics  # noqa: E402
from coopmanip.presets import box_task  # noqa: E402
from coopmanip.simulation import simulate  # noqa: E402
from coopmanip.synthesis.game import solve_game_theory  # noqa: E402

G = np.array([0.0, 0.0, -9.81])
X0 = np.asarray(box_task().reference(0.0)[0])
FRICTION = dict(viscous=(0.5,) * 6, coulomb=(0.3,) * 6)  # N m s/rad, N m: of the order of a UR5e joint's


@pytest.fixture(scope="module")
def two():
    return ur5e_box_system(2)


@pytest.fixture(scope="module")
def three():
    return ur5e_box_system(3)


@pytest.fixture(scope="module")
def under():
    """Arm 1's shoulder-lift joint passive: it carries a gravity load, so zero torque there matters."""
    return ur5e_box_system(2, passive=((0, 1),))


@pytest.fixture(params=["two", "three"])
def system(request):
    return request.getfixturevalue(request.param)


def random_state(system, seed):
    rng = np.random.default_rng(seed)
    x = X0 + rng.uniform(-1, 1, 6) * [0.02, 0.02, 0.02, 0.1, 0.1, 0.1]
    dx = rng.uniform(-1, 1, 6) * [0.1, 0.1, 0.1, 0.5, 0.5, 0.5]
    q, dq = joint_state(system, x, dx)
    return x, dx, q, dq


def tips_on_grasps(system, x, q, atol):
    targets = grasp_poses(system, x)
    for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
        np.testing.assert_allclose(arm.tip_pose(q[sl]), targets[i], atol=atol)


# ---------------------------------------------------------------- kinematics of the closed chain


def test_joint_state_closes_the_loop_and_object_state_inverts_it(system):
    """IK puts every tip on its grasp (1e-13: Newton stops at round-off); q̇ satisfies J_o ẋ + J q̇ = 0;
    forward kinematics of any arm gives back (x_o, ẋ_o)."""
    for seed in range(3):
        x, dx, q, dq = random_state(system, seed)
        tips_on_grasps(system, x, q, 1e-13)
        t = chain_terms(system, x, dx, q, dq)
        np.testing.assert_allclose(t.J_o @ dx + t.J @ dq, 0.0, atol=1e-12)
        np.testing.assert_allclose(t.B @ dx, np.concatenate([dx, dq]), atol=1e-12)
        for arm in range(system.m):
            x_a, dx_a = object_state(system, q, dq, arm=arm)
            np.testing.assert_allclose(x_a, x, atol=1e-12)
            np.testing.assert_allclose(dx_a, dx, atol=1e-11)


def test_bdot_and_whole_chain_skew_symmetry(system):
    """Ḃ = dB/dt and, for the whole chain θ = [x_o; q] (object Euler-rate block included),
    Ṁ − 2C skew, Ṁ by FD of M(θ(t)) along the motion; then the reduced Ṁ̄ − 2C̄ is skew too."""
    eps = 1e-6
    for seed in range(2):
        x, dx, q, dq = random_state(system, seed)
        t = chain_terms(system, x, dx, q, dq)
        plus, minus = (chain_terms(system, x + s * eps * dx, dx, q_near_dq(system, x + s * eps * dx, dx, q)[0],
                                   q_near_dq(system, x + s * eps * dx, dx, q)[1]) for s in (1, -1))
        np.testing.assert_allclose(t.Bdot, (plus.B - minus.B) / (2 * eps), atol=1e-6)
        Mdot = (plus.M - minus.M) / (2 * eps)
        S = Mdot - 2 * t.C
        np.testing.assert_allclose(S, -S.T, atol=1e-6)
        assert np.abs(t.C[:6, :6]).max() > 1e-3  # the object's block is not trivially zero
        red = reduced_dynamics(t)
        Mbar_dot = (reduced_dynamics(plus).M - reduced_dynamics(minus).M) / (2 * eps)
        Sbar = Mbar_dot - 2 * red.C
        np.testing.assert_allclose(Sbar, -Sbar.T, atol=1e-6)


def q_near_dq(system, x, dx, q):
    return joint_state(system, x, dx, q_near=q)


# ---------------------------------------------------------------- the plant's equations


def test_constrained_dynamics_against_newton_euler_and_the_arm_equations(system):
    """Same state and torque, other formulations (1e-9 of the scale, module docstring):
    (a) reduced eq. (7): M̄ ẍ + C̄ ẋ + ḡ = Bᵀ[0; τ + τ_f];
    (b) each arm, eq. (3): M_i q̈_i + C_i q̇_i + g_i = τ_i + τ_f,i − J_tip,iᵀ h_i;
    (c) Newton–Euler for the box, world axes: m p̈ = Σ f_i + m g, and with I_w = R I Rᵀ,
        I_w ω̇ + ω × I_w ω = Σ (m_i + r_i × f_i), ω = E φ̇, ω̇ = E φ̈ + Ė φ̇ (SPEC §5).
    """
    arms = tuple(type(a)(a.urdf, a.tip_frame, a.joints, base=a.base, q_home=a.q_home, **FRICTION)
                 for a in system.arms)
    sys_f = type(system)(arms=arms, obj=system.obj, gravity=system.gravity)
    rng = np.random.default_rng(3)
    obj = system.obj
    for seed in range(2):
        x, dx, q, dq = random_state(sys_f, seed)
        tau = rng.normal(size=sys_f.n_q) * 5.0
        acc = constrained_dynamics(sys_f, x, dx, q, dq, tau)
        t = chain_terms(sys_f, x, dx, q, dq)
        tau_f = np.concatenate([a.friction(dq[sl]) for a, sl in zip(arms, sys_f.slices)])
        red = reduced_dynamics(t)
        ddx = np.linalg.solve(red.M, t.B.T @ np.concatenate([np.zeros(6), tau + tau_f]) - red.C @ dx - red.g)
        scale = 1e-9 * (1 + np.abs(ddx).max())
        np.testing.assert_allclose(acc.ddx_o, ddx, atol=scale)
        for i, (arm, sl) in enumerate(zip(arms, sys_f.slices)):
            at = arm.terms(q[sl], dq[sl], G)
            lhs = at.M @ acc.ddq[sl] + at.C @ dq[sl] + at.g
            rhs = tau[sl] + tau_f[sl] - at.J.T @ acc.h[i]
            np.testing.assert_allclose(lhs, rhs, atol=1e-9 * (1 + np.abs(rhs).max()))
        R = rotation_rpy(x[3:])
        I_w = R @ np.asarray(obj.inertia) @ R.T
        w = euler_rate_matrix(x[3:]) @ dx[3:]
        dw = euler_rate_matrix(x[3:]) @ acc.ddx_o[3:] + euler_rate_matrix_dot(x[3:], dx[3:]) @ dx[3:]
        force = acc.h[:, :3].sum(axis=0) + obj.mass * G
        moment = sum(acc.h[i, 3:] + np.cross(obj.lever(x, i), acc.h[i, :3]) for i in range(sys_f.m))
        hs = 1e-9 * (1 + np.abs(acc.h).max())
        np.testing.assert_allclose(obj.mass * acc.ddx_o[:3], force, atol=hs)
        np.testing.assert_allclose(I_w @ dw + np.cross(w, I_w @ w), moment, atol=hs)
        # the explicit map of SPEC §5: the generalised force on ẋ_o is Wᵀ Σ h_o,i = J_oᵀ h
        np.testing.assert_allclose(generalized_object_force(t, object_wrenches(t, acc.h)), t.J_o.T @ acc.h.ravel(),
                                   atol=hs)


def _pinocchio_closed_chain(system):
    """The whole closed chain as one Pinocchio model: the object a free-flyer body (COM frame, its inertia), each
    arm's model appended at the root (names prefixed per arm), each grasp a 6-D rigid constraint between the arm's
    tip frame and the object's grasp frame (Pinocchio's own constrained dynamics, an independent engine)."""
    import pinocchio as pin

    def prefixed(model, prefix):
        m = pin.Model(model)
        for j in range(1, m.njoints):
            m.names[j] = prefix + m.names[j]
        for k in range(len(m.frames)):
            f = m.frames[k]
            f.name = prefix + f.name
            m.frames[k] = f
        return m

    obj = system.obj
    model = pin.Model()
    body = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "object")
    model.appendBodyToJoint(body, pin.Inertia(obj.mass, np.zeros(3), np.asarray(obj.inertia, float)),
                            pin.SE3.Identity())
    tips = []
    for i, arm in enumerate(system.arms):
        am = prefixed(arm._ws.model, f"arm{i}_")
        tips.append(am.frames[arm._ws.frame].name)
        model = pin.appendModel(model, am, 0, pin.SE3.Identity())
    model.gravity = pin.Motion(np.concatenate([np.asarray(system.gravity, float), np.zeros(3)]))
    return model, body, [model.getFrameId(t) for t in tips]


def assert_pinocchio_constraint_dynamics(system, model, body, tips, data, x, dx, q, dq, tau) -> None:
    """Pinocchio's ``constraintDynamics`` on the chain of :func:`_pinocchio_closed_chain` (each grasp a 6-D
    contact) gives our plant's ẍ_o and q̈ at ``(x, ẋ, q, q̇)`` under ``tau`` plus friction (1e-9 of the scale): the
    object's p̈ = R (a + ω_b × v_b) and ω̇ = R ω̇_b against ours, ω̇ = E φ̈ + Ė φ̇ (SPEC §5)."""
    import pinocchio as pin

    acc = constrained_dynamics(system, x, dx, q, dq, tau)
    tau_f = np.concatenate([a.friction(dq[sl]) for a, sl in zip(system.arms, system.slices)])
    R, E = rotation_rpy(x[3:]), euler_rate_matrix(x[3:])
    w_b, v_b = R.T @ (E @ dx[3:]), R.T @ dx[:3]
    T_o = pin.SE3(R, x[:3])
    contacts, datas = pin.StdVec_RigidConstraintModel(), pin.StdVec_RigidConstraintData()
    for fid, target in zip(tips, system.obj.grasp_targets(x)):
        frame = model.frames[fid]
        grasp = T_o.inverse() * pin.SE3(target[:3, :3], target[:3, 3])
        contacts.append(pin.RigidConstraintModel(pin.ContactType.CONTACT_6D, model, frame.parentJoint,
                                                 frame.placement, body, grasp, pin.ReferenceFrame.LOCAL))
        datas.append(contacts[-1].createData())
    pin.initConstraintDynamics(model, data, contacts, datas)
    q_full = np.concatenate([x[:3], pin.Quaternion(R).coeffs(), q])
    v_full = np.concatenate([v_b, w_b, dq])
    ddq = pin.constraintDynamics(model, data, q_full, v_full, np.concatenate([np.zeros(6), tau + tau_f]),
                                 contacts, datas, pin.ProximalSettings(1e-14, 1e-12, 50))
    scale = 1e-9 * (1 + np.abs(ddq).max())
    np.testing.assert_allclose(R @ (ddq[:3] + np.cross(w_b, v_b)), acc.ddx_o[:3], atol=scale)
    np.testing.assert_allclose(R @ ddq[3:6], E @ acc.ddx_o[3:] + euler_rate_matrix_dot(x[3:], dx[3:]) @ dx[3:],
                               atol=scale)
    np.testing.assert_allclose(ddq[6:], acc.ddq, atol=scale)


@pytest.mark.parametrize("which", ["two", "three"])
def test_constrained_dynamics_against_pinocchios_constraint_dynamics(which, request):
    """Pinocchio's ``constraintDynamics`` on the same closed chain (the object a free flyer, each grasp a 6-D
    contact) gives our plant's ẍ_o and q̈ (1e-9 of the scale), with friction and a random torque: the object's
    p̈ = R (a + ω_b × v_b) and ω̇ = R ω̇_b against ours, ω̇ = E φ̈ + Ė φ̇ (SPEC §5)."""

    system = request.getfixturevalue(which)
    arms = tuple(type(a)(a.urdf, a.tip_frame, a.joints, base=a.base, q_home=a.q_home, **FRICTION)
                 for a in system.arms)
    sys_f = type(system)(arms=arms, obj=system.obj, gravity=system.gravity)
    model, body, tips = _pinocchio_closed_chain(sys_f)
    data = model.createData()
    rng = np.random.default_rng(11)
    for seed in range(3):
        x, dx, q, dq = random_state(sys_f, seed)
        tau = rng.normal(size=sys_f.n_q) * 5.0
        assert_pinocchio_constraint_dynamics(sys_f, model, body, tips, data, x, dx, q, dq, tau)


def energy(system, state):
    return kinetic_energy(chain_terms(system, state.x_o, state.dx_o, state.q, state.dq)), \
        potential_energy(system, state.x_o, state.q)


def test_energy_is_conserved_under_gravity_alone(two):
    """Zero torque, no friction: the arms and the box fall; KE + V constant (constraint forces do no
    work). 0.1 s at 1 ms; RK4's energy error is ≈ 1e-12 of the exchanged energy here (measured), so
    1e-8 of |ΔKE| has a wide margin yet catches a missing term (a wrong g_o or C_o: order |ΔKE|)."""
    plant = Plant(two)
    state = plant.initial_state(X0, [0.02, -0.01, 0.0, 0.1, 0.0, -0.1])
    K0, V0 = energy(two, state)
    for _ in range(100):
        state = plant.step(state, np.zeros(12), 1e-3)
        tips_on_grasps(two, state.x_o, state.q, 1e-12)  # loop closure held along the run
    K, V = energy(two, state)
    assert K - K0 > 1.0  # gravity did real work (J)
    assert abs(K + V - K0 - V0) <= 1e-8 * abs(K - K0)


def test_work_energy_balance_with_torque_disturbance_and_friction(two):
    """Δ(KE + V) = τᵀΔq + ∫ (τ_d + τ_f)ᵀ q̇ dt over 0.2 s at 1 ms: constant τ (gravity holding plus a
    perturbation: its work is exact), a smooth disturbance through the plant's disturbance channel
    and friction (their power by Simpson's rule). The Coulomb term is smoothed over v_s = 0.2 rad/s
    here so that 1 ms resolves it (with v_s = 0.01 the joints cross the tanh band within one step).
    Measured residual, relative to Σ|W|: 5e-6 at 1 ms and 1.5e-7 at 0.5 ms (8e-8 and 5e-9 with
    viscous friction alone: RK4 and Simpson, O(dt⁴)); tolerance 2e-5. A missing or mis-signed term
    is of order Σ|W|."""
    arms = tuple(type(a)(a.urdf, a.tip_frame, a.joints, base=a.base, q_home=a.q_home, coulomb_velocity=0.2,
                         **FRICTION) for a in two.arms)
    system = type(two)(arms=arms, obj=two.obj, gravity=two.gravity)
    dist = lambda t: 2.0 * np.sin(np.arange(12) + 9 * t)  # noqa: E731
    plant = Plant(system, disturbance=dist)
    state = plant.initial_state(X0, [0.02, -0.01, 0.01, 0.1, 0.0, -0.1])
    tau = position_torques(system, chain_terms(system, state.x_o, state.dx_o, state.q, state.dq), np.zeros(6))
    tau = tau + np.linspace(-3, 3, 12)
    friction = lambda dq: np.concatenate([a.friction(dq[sl]) for a, sl in zip(arms, system.slices)])  # noqa: E731
    K0, V0 = energy(system, state)
    q0 = state.q
    power = [(friction(state.dq) + dist(0.0)) @ state.dq]
    for _ in range(200):
        state = plant.step(state, tau, 1e-3)
        power.append((friction(state.dq) + dist(state.t)) @ state.dq)
    K, V = energy(system, state)
    W_tau, W_other = tau @ (state.q - q0), simpson(np.array(power), dx=1e-3)
    assert abs(W_tau) > 1e-2 and abs(W_other) > 1e-2
    assert abs(K + V - K0 - V0 - W_tau - W_other) <= 2e-5 * (abs(W_tau) + abs(W_other))


# ---------------------------------------------------------------- position and squeeze torques


def test_position_torques_give_the_commanded_acceleration_and_no_squeeze(system):
    """Eq. (6) in 6-D with gravity on: the plant's ẍ_o = ẍ_c and h_oS = 0 (1e-9 of the scale), while the
    motion force carries the box's weight and inertia."""
    rng = np.random.default_rng(5)
    for seed in range(2):
        x, dx, q, dq = random_state(system, seed)
        ddx_c = rng.normal(size=6) * [0.3, 0.3, 0.3, 1.0, 1.0, 1.0]
        t = chain_terms(system, x, dx, q, dq)
        acc = constrained_dynamics(system, x, dx, q, dq, position_torques(system, t, ddx_c))
        np.testing.assert_allclose(acc.ddx_o, ddx_c, atol=1e-9 * (1 + np.abs(ddx_c).max()))
        h_oS, h_oM = split_wrench(system, object_wrenches(t, acc.h))
        assert np.abs(h_oS).max() <= 1e-9 * (1 + np.abs(h_oM).max())
        assert np.abs(h_oM).max() > 1.0  # the box's weight (1.5 kg) is carried by the motion force


@pytest.mark.parametrize("m", [2, 3])
def test_commanded_squeeze_is_reproduced_with_its_sign(m, two, three):
    """At rest, holding the box against gravity (ẍ_c = 0) plus τ_S of a commanded λ_S with every one of
    its 6(m − 1) components non-zero: the plant shows exactly that λ_S, sign included, and no motion."""
    system = two if m == 2 else three
    q, dq = joint_state(system, X0, np.zeros(6))
    t = chain_terms(system, X0, np.zeros(6), q, dq)
    lam = np.resize([2.0, -1.5, 1.0, 0.3, -0.2, 0.25], system.n_squeeze) * np.repeat(np.arange(1, m), 6)
    tau_S, lam_S = squeeze_torques(system, t, lam)
    np.testing.assert_array_equal(lam_S, lam)
    acc = constrained_dynamics(system, X0, np.zeros(6), q, dq, position_torques(system, t, np.zeros(6)) + tau_S)
    np.testing.assert_allclose(acc.ddx_o, 0.0, atol=1e-9)
    h_oS, _ = split_wrench(system, object_wrenches(t, acc.h))
    np.testing.assert_allclose(squeeze_coordinates(system, h_oS), lam, atol=1e-9)


def test_underactuated_zero_passive_torque_and_squeeze(under):
    """One passive joint (n_a = 11 > 6, n_e = 5): eq. (11) gives exactly zero torque there and the
    commanded ẍ_c; eqs. (14)–(16) add the 5 controlled squeeze components, a moment left
    uncontrolled (λ_Sn follows from D_pᵀ Âᵀ λ_S = 0), again with zero passive torque and no motion."""
    assert (under.n_passive, under.n_e) == (1, 5)
    x, dx, q, dq = random_state(under, 0)
    t = chain_terms(under, x, dx, q, dq)
    ddx_c = np.array([0.1, -0.2, 0.3, 0.5, -0.4, 0.2])
    tau = position_torques(under, t, ddx_c)
    assert tau[under.passive][0] == 0.0
    acc = constrained_dynamics(under, x, dx, q, dq, tau)
    np.testing.assert_allclose(acc.ddx_o, ddx_c, atol=1e-9)
    # squeeze at rest
    q0, dq0 = joint_state(under, X0, np.zeros(6))
    t0 = chain_terms(under, X0, np.zeros(6), q0, dq0)
    part = squeeze_partition(under, terms=t0)
    assert part.uncontrolled[0] in (3, 4, 5)  # a moment component (paper §6.2, SPEC §2)
    lam_c = np.array([2.0, -1.0, 1.5, 0.2, -0.3])
    tau_S, lam_S = squeeze_torques(under, t0, lam_c, part)
    assert tau_S[under.passive][0] == 0.0
    np.testing.assert_array_equal(lam_S[list(part.controlled)], lam_c)
    # Holding the box with a passive joint takes an internal force of its own (eq. 11's h_oM is not
    # orthogonal to X_S when J_p constrains it); the plant is affine in τ, so τ_S must add exactly λ_S.
    hold = position_torques(under, t0, np.zeros(6))
    lam_plant = []
    for tau in (hold, hold + tau_S):
        acc = constrained_dynamics(under, X0, np.zeros(6), q0, dq0, tau)
        np.testing.assert_allclose(acc.ddx_o, 0.0, atol=1e-9)
        lam_plant.append(squeeze_coordinates(under, split_wrench(under, object_wrenches(t0, acc.h))[0]))
    np.testing.assert_allclose(lam_plant[1] - lam_plant[0], lam_S, atol=1e-9)


# ---------------------------------------------------------------- closed loop


def test_computed_torque_closed_loop_in_the_nominal_plant(two):
    """Computed torque in object space (6-D), nominal plant, 0.3 s at 1 ms: the box follows the task
    to ≤ 1e-5 (the ZOH's one-sample lag at these speeds: ~1e-7 m, measured), the loop stays closed
    at every sample, and without disturbance the squeeze stays at the ZOH level (≤ 1 % of the weight)."""
    ctl = CooperativeController(two, box_task(), ComputedTorqueLaw(np.full(6, 100.0), np.full(6, 20.0)),
                                SqueezeLaw(0.9, 0.0), dt=1e-3)
    traj = simulate(Plant(two), ctl, 0.3, engine="reference")
    assert traj.x_o.shape == (301, 6) and traj.h.shape == (301, 2, 6) and traj.h_oS.shape == (301, 12)
    assert np.abs(traj.x_o - traj.x_o_des).max() <= 1e-5
    for k in range(0, 301, 50):
        tips_on_grasps(two, traj.x_o[k], traj.q[k], 1e-12)
    assert np.abs(traj.h_oS).max() <= 0.01 * two.obj.mass * 9.81
    np.testing.assert_allclose(traj.h[-1, :, 2].sum(), two.obj.mass * 9.81, rtol=1e-2)  # the arms carry the box


def run_from(plant, ctl, x0, steps):
    """The closed loop of ``simulate`` (ideal sensors, ZOH) from the object pose ``x0`` at rest, which
    may differ from the task's start (an initial error). Returns the states and the held torques."""
    state, integral = plant.initial_state(x0), ctl.initial_integral()
    states, taus, tau = [state], [], np.zeros(plant.system.n_q)
    for k in range(steps):
        h = plant.outputs(state, tau).h
        out = ctl.step(Measurement(k * ctl.dt, state.q, state.dq, h), integral)
        tau, integral = out.tau, out.integral
        taus.append(tau)
        state = plant.step(state, tau, ctl.dt)
        states.append(state)
    return states, np.array(taus)


@pytest.mark.parametrize("which", ["two", "under"])
def test_game_theory_lyapunov_function_decreases(which, two, under):
    """Game theory (paper §5, eqs. 25 and 28) in 6-D, nominal plant, no disturbance, from a 1 cm / 2°
    initial error: the closed loop is M̄ ṡ = −C̄ s + u, u = −R⁻¹ s, so V = ½ sᵀ M̄ s has
    V̇ = −sᵀ R⁻¹ s (Ṁ̄ − 2C̄ skew). Checked over 0.2 s: V decreases at every sample, and V(0) − V(T)
    equals ∫ sᵀR⁻¹s dt to 2 % (the 1 ms zero-order hold's error, measured ≈ 0.2 %)."""
    system = two if which == "two" else under
    sol = solve_game_theory(gamma=4, Q1=np.eye(6), Q2=10 * np.eye(6), Q12=np.zeros((6, 6)), R=np.eye(6))
    law = GameTheoryLaw(sol)
    task = box_task()
    ctl = CooperativeController(system, task, law, None, dt=1e-3)
    x0 = X0 + [0.01, -0.01, 0.01, *np.radians([2.0, -2.0, 2.0])]
    states, taus = run_from(Plant(system), ctl, x0, 200)
    if which == "under":
        assert np.all(taus[:, system.passive] == 0.0)
    V, P = [], []
    for k, st in enumerate(states):
        x_d, dx_d, _ = task.reference(k * 1e-3)
        s, u = law.feedback(st.x_o - x_d, st.dx_o - dx_d)
        Mbar = reduced_dynamics(chain_terms(system, st.x_o, st.dx_o, st.q, st.dq)).M
        V.append(0.5 * s @ Mbar @ s)
        P.append(-s @ u)
    V = np.array(V)
    assert np.all(np.diff(V) < 0)
    assert V[0] - V[-1] == pytest.approx(simpson(np.array(P), dx=1e-3), rel=0.02)
    assert V[-1] < 0.95 * V[0]  # a real decrease (measured ≈ 0.9: the loop is soft for ≈ 10 kg of links)


@pytest.mark.parametrize("which", ["two", "three"])
@pytest.mark.slow
def test_commanded_squeeze_in_closed_loop(which, two, three):
    """The squeeze law (eq. 13, λ_c = λ^d + K_i ∫(λ^d − λ) dt) with a non-zero λ^d in every one of the
    6(m − 1) components, computed torque, nominal plant, 0.1 s: the squeeze the plant shows (true h_oS
    and the sensors' λ) is λ^d with its sign, to 0.03 N or N m. What remains is the integral's start:
    the first sample's wrench is measured under zero torque (the arms not yet holding the box), which
    puts dt·(λ^d − λ(0)) into the integral, removed by K_i = 0.9 s⁻¹ only over seconds: ≤ 0.015
    (measured); a wrong sign or a missing component is an error of the order of λ^d (0.1 to 3)."""
    system = two if which == "two" else three
    desired = np.resize([3.0, -2.0, 1.0, 0.2, -0.1, 0.3], system.n_squeeze)
    ctl = CooperativeController(system, box_task(), ComputedTorqueLaw(np.full(6, 100.0), np.full(6, 20.0)),
                                SqueezeLaw(0.9, desired), dt=1e-3)
    traj = simulate(Plant(system), ctl, 0.1, engine="reference")
    lam_true = np.array([squeeze_coordinates(system, h) for h in traj.h_oS])
    np.testing.assert_allclose(lam_true[1:], np.broadcast_to(desired, lam_true[1:].shape), atol=0.03)
    np.testing.assert_allclose(traj.lam[1:], np.broadcast_to(desired, traj.lam[1:].shape), atol=0.03)


def test_the_planar_compiled_controller_refuses_spatial_systems(two):
    """The planar lane kernels model planar analytic arms; a spatial system gets a message, not a crash (its
    compiled engine is :mod:`coopmanip.controllers.spatial_loop`, ``tests/test_spatial_loop.py``)."""
    from coopmanip.controllers.compiled import CompiledController

    ctl = CooperativeController(two, box_task(), ComputedTorqueLaw(np.full(6, 100.0), np.full(6, 20.0)), None,
                                dt=1e-3)
    with pytest.raises(ValueError, match=r"CompiledController: .* planar analytic arms"):
        CompiledController(ctl)


def test_underactuated_squeeze_law_in_closed_loop(under):
    """Underactuated (arm 1's shoulder lift passive), game theory, squeeze law on the n_e = 5 controlled
    components with λ^d ≠ 0. Holding the box with a passive joint adds a squeeze of its own (see
    test_underactuated_zero_passive_torque_and_squeeze), which the integral removes: with λ_c = λ^d +
    K_i ∫(λ^d − λ) dt the error obeys ė ≈ −K_i e, so with K_i = 40 s⁻¹ (raised from the paper's 0.9 to
    see it within a short run) it falls to ≈ e^{−6} ≈ 0.25 % of its start in 0.15 s; tolerance 2 % of the
    largest initial error. The passive joint's commanded torque is zero at every sample. The drives are
    unlimited here (``saturate=False``): R = I commands ≈ 230 N m at the 28 N m wrist-3 joints, and the test
    is of the law, not of the UR5e's drives (their saturation: tests/test_limits.py)."""
    sol = solve_game_theory(gamma=4, Q1=np.eye(6), Q2=10 * np.eye(6), Q12=np.zeros((6, 6)), R=np.eye(6))
    desired = np.array([3.0, -2.0, 1.0, 0.2, -0.1])
    ctl = CooperativeController(under, box_task(), GameTheoryLaw(sol), SqueezeLaw(40.0, desired), dt=1e-3)
    traj = simulate(Plant(under, saturate=False), ctl, 0.15, engine="reference")
    assert np.all(traj.tau[:, under.passive] == 0.0)
    err = traj.lam - desired
    assert np.abs(err[1]).max() > 0.1  # the hold's own squeeze is there to be removed
    assert np.abs(err[-1]).max() <= 0.02 * np.abs(err[1]).max()
