"""The plant: closed-chain dynamics (eq. 4 + loop closure) and its RK4 integration, against physics.

Oracles: energy conservation and the work–energy balance, the reduced equation (7) and
Newton–Euler for the object as independent formulations of the same dynamics, an
independent high-order integrator (scipy DOP853) on the reduced equation, RK4's
convergence order, and the torque laws' promises (position control gives the commanded
acceleration and no squeeze; squeeze control gives the commanded squeeze, sign included).

Cost: the numpy plant takes ≈ 3 ms per RK4 step for two arms, so runs are short or coarse;
each says why its step is enough.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.integrate import simpson, solve_ivp

from coopmanip.forces import (
    object_wrenches,
    position_torques,
    split_wrench,
    squeeze_basis,
    squeeze_coordinates,
    squeeze_matrix,
    squeeze_partition,
    squeeze_torques,
)
from coopmanip.model.arm import (
    Arm,
    coriolis_matrix,
    friction_torque,
    gravity_vector,
    mass_matrix,
    potential_energy,
    tip_jacobian,
    tip_pose,
)
from coopmanip.model.system import (
    CooperativeSystem,
    SystemError_,
    chain_terms,
    grasp_poses,
    joint_state,
    kinetic_energy,
    reduced_dynamics,
)
from coopmanip.model.uarm2 import BASE_DISTANCE, uarm2_arm, uarm2_system
from coopmanip.plant import Plant, SimulationError, constrained_dynamics
from coopmanip.presets import paper_task

#: Friction used where friction is on (any positive values do; these are of the order of
#: a small DC-motor joint: viscous N m s, Coulomb N m, SPEC §4 formula with v_s = 0.01 rad/s).
VISCOUS, COULOMB = (0.02, 0.015, 0.01), (0.01, 0.008, 0.005)


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def with_gravity(system: CooperativeSystem, gravity) -> CooperativeSystem:
    return CooperativeSystem(arms=system.arms, obj=system.obj, gravity=gravity, elbows=system.elbows)


def joint_friction(system, dq) -> np.ndarray:
    """Friction of all joints from the single-arm formula (tested in test_arm.py), not the plant's helper."""
    return np.concatenate([friction_torque(a, np.asarray(dq)[sl]) for a, sl in zip(system.arms, system.slices)])


def energy(system, state) -> float:
    return kinetic_energy(chain_terms(system, state.x_o, state.dx_o, state.q, state.dq))


def random_state(case, seed):
    rng = np.random.default_rng(seed)
    x = case.x_o + rng.uniform(-1, 1, 3) * [0.01, 0.01, 0.1]
    dx = rng.uniform(-1, 1, 3) * [0.1, 0.1, 0.5]
    q, dq = joint_state(case.system, x, dx)
    return x, dx, q, dq


# ---------------------------------------------------------------- constrained_dynamics vs other formulations


def test_constrained_dynamics_agrees_with_reduced_equation_and_newton_euler(case):
    """Same state, torque, friction and gravity, three formulations:
    (a) reduced eq. (7): M̄ ẍ_o + C̄ ẋ_o + ḡ = Bᵀ [0; τ + τ_f] gives the same ẍ_o;
    (b) arm rows, eq. (3), from the single-arm functions: M_i q̈_i + C_i q̇_i + g_i = τ_i + τ_f,i + J_iᵀ h_i;
    (c) Newton–Euler for the object: m p̈ = Σ f_i + m g, I φ̈ = Σ (m_z,i + (R r_i) × f_i);
    (d) the tips accelerate with the grasps (second derivative of the loop closure, by FD).
    Tolerances: (a)–(c) round-off of 9×9 to 12×12 solves with cond ≲ 1e4 (1e-9 of the scale);
    (d) second central difference with step 1e-4: truncation ≈ 1e-8·|x''''|, round-off ≈ 4u/1e-8
    ≈ 1e-7 of the ≈ 0.5 m coordinates; tolerance 1e-5 m/s².
    """
    arms = tuple(
        Arm(lengths=a.lengths, masses=a.masses, com=a.com, inertias=a.inertias, base=a.base, passive=a.passive,
                viscous=VISCOUS, coulomb=COULOMB)
        for a in case.system.arms
    )
    g = np.array([0.8, -3.0])
    system = CooperativeSystem(arms=arms, obj=case.system.obj, gravity=tuple(g), elbows=case.system.elbows)
    rng = np.random.default_rng(11)
    for seed in range(3):
        x, dx, q, dq = random_state(case, seed)
        tau = rng.normal(size=system.n_q) * 0.3
        acc = constrained_dynamics(system, x, dx, q, dq, tau)
        tau_f = joint_friction(system, dq)
        np.testing.assert_allclose(acc.tau_friction, tau_f, atol=0)
        # (a)
        t = chain_terms(system, x, dx, q, dq)
        red = reduced_dynamics(t)
        rhs = t.B.T @ np.concatenate([np.zeros(3), tau + tau_f]) - red.C @ dx - red.g
        ddx = np.linalg.solve(red.M, rhs)
        np.testing.assert_allclose(acc.ddx_o, ddx, atol=1e-9 * (1 + np.abs(ddx).max()))
        np.testing.assert_allclose(acc.ddq, t.B[3:] @ acc.ddx_o + t.Bdot[3:] @ dx,
                                   atol=1e-9 * (1 + np.abs(acc.ddq).max()))
        # (b)
        for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
            lhs = mass_matrix(arm, q[sl]) @ acc.ddq[sl] + coriolis_matrix(arm, q[sl], dq[sl]) @ dq[sl] \
                + gravity_vector(arm, q[sl], g)
            rhs = tau[sl] + friction_torque(arm, dq[sl]) - tip_jacobian(arm, q[sl]).T @ acc.h[i]
            np.testing.assert_allclose(lhs, rhs, atol=1e-9 * (1 + np.abs(rhs).max()))
        # (c)
        c, s = np.cos(x[2]), np.sin(x[2])
        m_o, I_o = system.obj.mass, system.obj.inertia
        force = acc.h[:, :2].sum(axis=0) + m_o * g
        moment = 0.0
        for i, (rx, ry, _) in enumerate(system.obj.grasps):
            r = np.array([c * rx - s * ry, s * rx + c * ry])
            moment += acc.h[i, 2] + r[0] * acc.h[i, 1] - r[1] * acc.h[i, 0]
        scale = 1e-9 * (1 + np.abs(acc.h).max())
        np.testing.assert_allclose(m_o * acc.ddx_o[:2], force, atol=scale)
        np.testing.assert_allclose(I_o * acc.ddx_o[2], moment, atol=scale)
        # (d)
        e = 1e-4
        xs = [x + k * e * dx + 0.5 * (k * e) ** 2 * acc.ddx_o for k in (-1, 0, 1)]
        qs = [q + k * e * dq + 0.5 * (k * e) ** 2 * acc.ddq for k in (-1, 0, 1)]
        grasp_acc = (grasp_poses(system, xs[2]) - 2 * grasp_poses(system, xs[1]) + grasp_poses(system, xs[0])) / e**2
        for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
            tip_acc = (tip_pose(arm, qs[2][sl]) - 2 * tip_pose(arm, qs[1][sl]) + tip_pose(arm, qs[0][sl])) / e**2
            np.testing.assert_allclose(tip_acc, grasp_acc[i], atol=1e-5)


# ---------------------------------------------------------------- energy


@pytest.mark.slow
def test_energy_is_conserved_without_torque_friction_or_disturbance(uarm_full):
    """5 s (the task's duration, as the issue asks) at dt = 5 ms instead of 1 ms, to fit the test budget
    (1000 RK4 steps ≈ 3 s). Constraint forces do no work (Φ θ̇ = 0), so KE is constant; RK4's energy
    error scales as dt⁴ and is ≈ 1e-14 here (measured), so 1e-8 relative has a wide margin yet
    catches any non-conservative term (measured: dropping J̇_o ẋ_o from Φ̇θ̇ drifts by 2e-3).
    Small initial speeds keep the object reachable for the whole 5 s.
    """
    plant = Plant(uarm_full)
    state = plant.initial_state([0.20, 0.35, 0.0], [0.02, -0.01, 0.05])
    K0 = energy(uarm_full, state)
    drift = 0.0
    for _ in range(1000):
        state = plant.step(state, np.zeros(6), 0.005)
        drift = max(drift, abs(energy(uarm_full, state) - K0) / K0)
    assert state.t == pytest.approx(5.0)
    assert np.abs(state.x_o - [0.20, 0.35, 0.0]).max() > 0.05  # it did move substantially
    assert drift <= 1e-8


def test_energy_is_conserved_three_arms(three_arm):
    """Same oracle on the random 3-arm system (m = 3): 1 s at dt = 5 ms, same tolerance argument."""
    plant = Plant(three_arm)
    state = plant.initial_state(np.array([0.10, -0.05, 0.3]), [0.03, 0.02, -0.2])
    K0 = energy(three_arm, state)
    for _ in range(200):
        state = plant.step(state, np.zeros(9), 0.005)
        assert abs(energy(three_arm, state) - K0) <= 1e-8 * K0


def test_energy_with_gravity_kinetic_plus_potential_is_conserved(uarm_full):
    """Gravity on (an inclined plane, g = (0.5, −1.0) m/s²): KE + V conserved, V from the arms'
    potential_energy and −m_o g·p_o for the object. 0.5 s at dt = 5 ms; tolerance as above,
    relative to the energy exchanged (|ΔKE|), which is what a wrong g would get wrong.
    """
    g = (0.5, -1.0)
    system = with_gravity(uarm_full, g)
    plant = Plant(system)

    def total(st):
        V = -system.obj.mass * (g[0] * st.x_o[0] + g[1] * st.x_o[1])
        V += sum(potential_energy(a, st.q[sl], g) for a, sl in zip(system.arms, system.slices))
        return energy(system, st) + V

    state = plant.initial_state([0.20, 0.35, 0.0], [0.02, 0.0, 0.0])
    E0, K0 = total(state), energy(system, state)
    for _ in range(100):
        state = plant.step(state, np.zeros(6), 0.005)
    dK = abs(energy(system, state) - K0)
    assert dK > 10 * K0  # gravity did real work
    assert abs(total(state) - E0) <= 1e-8 * dK


@pytest.mark.parametrize("underactuated", [False, True])
def test_work_energy_balance_with_torque_disturbance_and_friction(underactuated):
    """ΔKE = ∫ τᵀ q̇ dt + ∫ τ_dᵀ q̇ dt + ∫ τ_fᵀ q̇ dt over 0.4 s at dt = 1 ms.

    The commanded torque is constant (zero at the passive joint), so its work is exactly τᵀ Δq.
    A smooth time-varying torque enters through the disturbance channel (evaluated at every RK4
    stage; the passive joint receives it too), and with friction its power is integrated by
    Simpson's rule on the 1 ms samples. (A time-varying *commanded* torque would be held
    piecewise constant, making the power non-smooth at every sample and Simpson only O(dt²).)
    Measured residual: 5e-7, 6e-8, 2e-10 of Σ|W| at dt = 4, 2, 1 ms (RK4 and Simpson, both
    O(dt⁴), resolving tanh(q̇/0.01)); tolerance 1e-7 of Σ|W| at 1 ms. A missing or mis-signed
    term is of order Σ|W| itself.
    """
    system = uarm2_system(underactuated=underactuated, viscous=VISCOUS, coulomb=COULOMB)
    dist = lambda t: 0.1 * np.array([np.sin(7 * t), -np.cos(5 * t), 0.5 * np.sin(11 * t),  # noqa: E731
                                     0.3, -np.sin(3 * t), 0.2 * np.cos(9 * t)])
    plant = Plant(system, disturbance=dist)
    tau = 5 * np.array([0.05, -0.03, 0.02, -0.04, 0.03, -0.01])
    tau[system.passive] = 0.0
    dt, n = 0.001, 400
    state = plant.initial_state([0.20, 0.35, 0.0], [0.03, -0.02, 0.1])
    q0, K0 = state.q, energy(system, state)
    power = [(joint_friction(system, state.dq) + dist(0.0)) @ state.dq]
    for _ in range(n):
        state = plant.step(state, tau, dt)
        power.append((joint_friction(system, state.dq) + dist(state.t)) @ state.dq)
    W_tau = tau @ (state.q - q0)  # q is kept on one revolution by continuity: Δq is the true rotation
    W_other = simpson(np.array(power), dx=dt)
    dK = energy(system, state) - K0
    assert abs(W_tau) > 1e-2 and abs(W_other) > 1e-2  # both channels do real work
    assert abs(dK - W_tau - W_other) <= 1e-7 * (abs(W_tau) + abs(W_other))


def test_friction_only_dissipates():
    """Zero torque, friction on: KE never increases (τ_fᵀ q̇ ≤ 0), and decreases strictly."""
    system = uarm2_system(viscous=VISCOUS, coulomb=COULOMB)
    plant = Plant(system)
    state = plant.initial_state([0.20, 0.35, 0.0], [0.05, -0.05, 0.3])
    K = [energy(system, state)]
    for _ in range(50):
        state = plant.step(state, np.zeros(6), 0.002)
        K.append(energy(system, state))
    assert np.all(np.diff(K) < 0)


# ---------------------------------------------------------------- integrator


def test_plant_matches_an_independent_integrator_on_the_reduced_equation():
    """scipy DOP853 (rtol 1e-13) on M̄ ẍ_o = Bᵀ[0; τ + τ_f] − C̄ ẋ_o − ḡ vs the RK4 plant at 1 ms, 0.3 s,
    friction and a constant torque on. RK4's global error at 1 ms is ≈ 1e-14 here (order 4, see the
    convergence test); DOP853's ≈ 1e-13 (measured against rtol 1e-12: 1e-10 in ẋ_o, so rtol 1e-13 is
    needed). Tolerance 1e-10 (m, rad, m/s, rad/s).
    """
    system = uarm2_system(viscous=VISCOUS, coulomb=COULOMB)
    tau = np.array([0.1, -0.05, 0.02, -0.08, 0.05, -0.02])
    x0, v0 = np.array([0.20, 0.35, 0.0]), np.array([0.1, -0.1, 1.0])

    def rhs(_t, y):
        t = chain_terms(system, y[:3], y[3:])
        red = reduced_dynamics(t)
        gen = t.B.T @ np.concatenate([np.zeros(3), tau + joint_friction(system, t.dq)])
        return np.concatenate([y[3:], np.linalg.solve(red.M, gen - red.C @ y[3:] - red.g)])

    sol = solve_ivp(rhs, (0.0, 0.3), np.concatenate([x0, v0]), method="DOP853", rtol=1e-13, atol=1e-14)
    assert sol.success
    plant = Plant(system)
    state = plant.initial_state(x0, v0)
    for _ in range(300):
        state = plant.step(state, tau, 0.001)
    np.testing.assert_allclose(state.x_o, sol.y[:3, -1], atol=1e-10)
    np.testing.assert_allclose(state.dx_o, sol.y[3:, -1], atol=1e-10)


def test_rk4_converges_with_order_four(uarm_full):
    """Error at T = 0.2 s vs a dt = 1.25 ms reference, for dt = 20, 10, 5 ms: ratios ≈ 2⁴ (measured 3.99, 4.00).
    Accepted order ∈ [3.6, 4.4]: the reference's own error is 2⁻¹²–2⁻⁴ of the compared errors.
    """
    plant = Plant(uarm_full)

    def run(dt):
        state = plant.initial_state([0.20, 0.35, 0.0], [0.1, -0.1, 1.0])
        for _ in range(int(round(0.2 / dt))):
            state = plant.step(state, np.zeros(6), dt)
        return state.x_o

    ref = run(0.00125)
    err = np.array([np.abs(run(dt) - ref).max() for dt in (0.02, 0.01, 0.005)])
    order = np.log2(err[:-1] / err[1:])
    assert np.all((order > 3.6) & (order < 4.4)), order


def test_substeps_equal_smaller_steps(uarm_full):
    plant1, plant2 = Plant(uarm_full, substeps=1), Plant(uarm_full, substeps=2)
    tau = np.array([0.05, -0.02, 0.01, 0.03, -0.01, 0.02])
    s1 = plant1.initial_state([0.20, 0.35, 0.0], [0.05, 0.0, 0.2])
    s2 = s1
    for _ in range(5):
        s1 = plant1.step(plant1.step(s1, tau, 0.002), tau, 0.002)
        s2 = plant2.step(s2, tau, 0.004)
    # same arithmetic; only the IK's q_near bookkeeping may differ: round-off
    np.testing.assert_allclose(s2.x_o, s1.x_o, atol=1e-15)
    np.testing.assert_allclose(s2.dx_o, s1.dx_o, atol=1e-14)
    assert s2.t == pytest.approx(s1.t, abs=1e-15)


def test_disturbance_adds_to_the_torque_passive_joints_included(uarm_under):
    """τ_d is physical (SPEC §1): it acts on the passive joint as well."""
    d = np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])  # only on the passive joint 1 of arm 1
    plant_d, plant = Plant(uarm_under, disturbance=lambda t: d), Plant(uarm_under)
    state = plant.initial_state([0.20, 0.35, 0.0])
    tau = np.array([0.0, 0.01, -0.02, 0.03, 0.0, 0.01])
    np.testing.assert_array_equal(plant_d.step(state, tau, 0.002).x_o, plant.step(state, tau + d, 0.002).x_o)
    out = plant_d.outputs(state, np.zeros(6))
    assert np.abs(out.ddx_o).max() > 1e-2  # at rest, the disturbance alone accelerates the object
    np.testing.assert_array_equal(out.ddx_o, constrained_dynamics(uarm_under, state.x_o, state.dx_o, state.q,
                                                                  state.dq, d).ddx_o)


# ---------------------------------------------------------------- the torque laws in the nominal plant


def test_position_torques_give_the_commanded_acceleration_and_no_squeeze(full_case):
    """SPEC §2, eq. (6): nominal plant (no friction, no disturbance), τ from the full inverse dynamics
    at ẍ_c: the plant's ẍ_o = ẍ_c and h_oS = 0. Tolerances 1e-9 (relative; N): round-off of the
    plant's 12×12 solves is ≈ 1e-15 (measured), so 1e-9 is the issue's bound with a wide margin.
    """
    system = with_gravity(full_case.system, (0.3, -0.7))  # g_o and g_i must be compensated too
    rng = np.random.default_rng(2)
    for seed in range(3):
        x, dx, q, dq = random_state(full_case, seed)
        ddx_c = rng.normal(size=3) * [0.3, 0.3, 1.5]
        tau = position_torques(system, chain_terms(system, x, dx, q, dq), ddx_c)
        acc = constrained_dynamics(system, x, dx, q, dq, tau)
        np.testing.assert_allclose(acc.ddx_o, ddx_c, rtol=1e-9, atol=1e-9 * np.abs(ddx_c).max())
        h_oS, h_oM = split_wrench(system, object_wrenches(chain_terms(system, x, dx, q, dq), acc.h))
        assert np.abs(h_oS).max() <= 1e-9
        assert np.abs(h_oM).max() > 1e-3  # the motion force is there (the object does accelerate)


def test_position_torques_underactuated_zero_passive_torque_and_acceleration_achieved(under_case):
    """Eq. (11): passive torque exactly 0, and the plant's ẍ_o = ẍ_c (1e-9 relative, as above)."""
    system = with_gravity(under_case.system, (0.3, -0.7))
    rng = np.random.default_rng(4)
    for seed in range(3):
        x, dx, q, dq = random_state(under_case, seed)
        ddx_c = rng.normal(size=3) * [0.3, 0.3, 1.5]
        tau = position_torques(system, chain_terms(system, x, dx, q, dq), ddx_c)
        assert np.all(tau[system.passive] == 0.0)
        acc = constrained_dynamics(system, x, dx, q, dq, tau)
        np.testing.assert_allclose(acc.ddx_o, ddx_c, rtol=1e-9, atol=1e-9 * np.abs(ddx_c).max())


PASSIVE_SETS = {
    "arm1_all": ((True, True, True), (False, False, False)),  # arm 1 entirely passive: n_a = n = 3, n_e = 0
    "n_a_3_spread": ((True, True, False), (False, True, False)),  # n_a = 3 over both arms, n_e = 0
    "wrists": ((False, False, True), (False, False, True)),  # both wrists passive: n_e = 1
    "shoulders": ((True, False, False), (True, False, False)),  # both shoulders passive: n_e = 1
}
STATE = np.array([0.21, 0.36, 0.05]), np.array([0.05, -0.03, 0.2])


def uarm_with_passive(passive) -> CooperativeSystem:
    base = uarm2_system()
    arms = (uarm2_arm(passive=passive[0]), uarm2_arm((BASE_DISTANCE, 0.0, 0.0), passive=passive[1]))
    return CooperativeSystem(arms=arms, obj=base.obj, elbows=base.elbows)


def squeeze_at_rest(system, lam_c, partition=None):
    """(λ_S returned by squeeze_torques, λ_S shown by the plant, plant ẍ_o) at rest at STATE's pose."""
    x = STATE[0]
    q, dq = joint_state(system, x, np.zeros(3))
    t = chain_terms(system, x, np.zeros(3), q, dq)
    tau, lam_S = squeeze_torques(system, t, lam_c, partition)
    assert np.all(tau[system.passive] == 0.0)
    acc = constrained_dynamics(system, x, np.zeros(3), q, dq, tau)
    return lam_S, squeeze_coordinates(system, split_wrench(system, object_wrenches(t, acc.h))[0]), acc.ddx_o


@pytest.mark.parametrize("name", PASSIVE_SETS)
def test_position_control_for_any_passive_set_the_theory_allows(name):
    """SPEC §1: any passive set with n_a ≥ n is accepted; eq. (11) then achieves ẍ_c with zero
    passive torque (1e-9, as above)."""
    system = uarm_with_passive(PASSIVE_SETS[name])
    x, dx = STATE
    q, dq = joint_state(system, x, dx)
    ddx_c = np.array([0.2, -0.3, 1.0])
    tau = position_torques(system, chain_terms(system, x, dx, q, dq), ddx_c)
    assert np.all(tau[system.passive] == 0.0)
    acc = constrained_dynamics(system, x, dx, q, dq, tau)
    np.testing.assert_allclose(acc.ddx_o, ddx_c, rtol=1e-9, atol=1e-9)


def test_squeeze_control_with_both_wrists_passive():
    """n_e = 1 with the default partition (moments uncontrolled first): λ_Sc achieved, no motion."""
    system = uarm_with_passive(PASSIVE_SETS["wrists"])
    lam_S, lam_plant, ddx = squeeze_at_rest(system, [0.7])
    np.testing.assert_allclose(lam_plant, lam_S, atol=1e-9)
    np.testing.assert_allclose(lam_plant[list(squeeze_partition(system).controlled)], [0.7], atol=1e-9)
    np.testing.assert_allclose(ddx, 0.0, atol=1e-9)


def test_squeeze_control_with_both_shoulders_passive_and_a_valid_partition():
    """Both shoulders passive, bases on the x axis: zero shoulder torques force the squeeze force to
    lie along the base line (λ_y = 0) and fix the moment, so λ_x is the one controllable component
    (statics: moments about both bases vanish). With uncontrolled = (f_y, m) it is achieved."""
    system = uarm_with_passive(PASSIVE_SETS["shoulders"])
    lam_S, lam_plant, ddx = squeeze_at_rest(system, [0.7], squeeze_partition(system, (1, 2)))
    np.testing.assert_allclose(lam_plant, lam_S, atol=1e-9)
    assert lam_plant[0] == pytest.approx(0.7, abs=1e-9) and abs(lam_plant[1]) <= 1e-9
    # the moment that the statics fixes: λ_m = (p_o − b_1)_y λ_x (grasp wrench's moment about base 1 is 0)
    assert lam_plant[2] == pytest.approx(STATE[0][1] * 0.7, abs=1e-9)
    np.testing.assert_allclose(ddx, 0.0, atol=1e-9)


def test_squeeze_control_with_both_shoulders_passive_default_partition():
    """Default partition: either the commanded squeeze is achieved or a SystemError_ says why."""
    system = uarm_with_passive(PASSIVE_SETS["shoulders"])
    try:
        lam_S, lam_plant, ddx = squeeze_at_rest(system, [0.7])
    except SystemError_ as err:
        assert "uncontrolled" in str(err)
        return
    np.testing.assert_allclose(lam_plant, lam_S, atol=1e-9)
    np.testing.assert_allclose(ddx, 0.0, atol=1e-9)
    assert np.abs(lam_S).max() < 10.0  # a 0.7 N command needs no more than O(1) N anywhere


@pytest.mark.parametrize("lam", [[1.0, -0.5, 0.02], [-0.3, 0.0, -0.01]])
def test_squeeze_torques_at_rest_give_exactly_the_commanded_squeeze(uarm_full, lam):
    """SPEC §2: a commanded squeeze Âᵀλ_S is the squeeze the plant shows, sign included, with no motion.
    λ_S = ½(h_o1 − h_o2): λ_x = 1 N means end-effector 1 pushes the bar towards +x and 2 towards −x.
    Tolerances 1e-9 (N, m/s²): round-off of O(1) solves (measured ≈ 1e-13).
    """
    x = np.array([0.20, 0.35, 0.0])
    q, dq = joint_state(uarm_full, x, np.zeros(3))
    t = chain_terms(uarm_full, x, np.zeros(3), q, dq)
    tau, lam_S = squeeze_torques(uarm_full, t, lam)
    np.testing.assert_array_equal(lam_S, lam)
    acc = constrained_dynamics(uarm_full, x, np.zeros(3), q, dq, tau)
    h_oS, h_oM = split_wrench(uarm_full, object_wrenches(t, acc.h))
    np.testing.assert_allclose(squeeze_coordinates(uarm_full, h_oS), lam, atol=1e-9)
    np.testing.assert_allclose(h_oS, np.concatenate([lam, -np.asarray(lam)]), atol=1e-9)
    np.testing.assert_allclose(h_oM, 0.0, atol=1e-9)
    np.testing.assert_allclose(acc.ddx_o, 0.0, atol=1e-9)
    np.testing.assert_allclose(acc.ddq, 0.0, atol=1e-9)
    # the sign, spelled out: at φ_o = 0 the bar's grasps are on the x axis, so h_1x = λ_x, h_2x = −λ_x
    assert np.sign(acc.h[0, 0]) == np.sign(lam[0]) and np.sign(acc.h[1, 0]) == -np.sign(lam[0])


def test_squeeze_torques_three_arms(three_arm):
    """m = 3: all n(m − 1) = 6 squeeze coordinates are produced as commanded, with no motion."""
    x = np.array([0.10, -0.05, 0.3])
    q, dq = joint_state(three_arm, x, np.zeros(3))
    t = chain_terms(three_arm, x, np.zeros(3), q, dq)
    lam = np.array([1.0, -0.5, 0.02, 0.3, 0.7, -0.05])
    tau, _ = squeeze_torques(three_arm, t, lam)
    acc = constrained_dynamics(three_arm, x, np.zeros(3), q, dq, tau)
    h_oS, h_oM = split_wrench(three_arm, object_wrenches(t, acc.h))
    np.testing.assert_allclose(squeeze_coordinates(three_arm, h_oS), lam, atol=1e-9)
    np.testing.assert_allclose(h_oM, 0.0, atol=1e-9)
    np.testing.assert_allclose(acc.ddx_o, 0.0, atol=1e-9)


def test_squeeze_torques_underactuated_at_rest(under_case):
    """Eqs. (14)–(16): λ_Sc achieved, passive torque 0, no motion; λ_Sn as computed satisfies
    D_pᵀ Âᵀ λ_S = 0 and is exactly the squeeze the plant shows in the uncontrolled components."""
    system, x = under_case.system, under_case.x_o
    q, dq = joint_state(system, x, np.zeros(3))
    t = chain_terms(system, x, np.zeros(3), q, dq)
    lam_c = np.array([1.0, -0.5, 0.3, 0.7][: system.n_e])
    tau, lam_S = squeeze_torques(system, t, lam_c)
    assert np.all(tau[system.passive] == 0.0)
    part = squeeze_partition(system)
    acc = constrained_dynamics(system, x, np.zeros(3), q, dq, tau)
    h_oS, h_oM = split_wrench(system, object_wrenches(t, acc.h))
    lam_plant = squeeze_coordinates(system, h_oS)
    np.testing.assert_allclose(lam_plant[list(part.controlled)], lam_c, atol=1e-9)
    np.testing.assert_allclose(lam_plant, lam_S, atol=1e-9)
    np.testing.assert_allclose(squeeze_matrix(t).T[system.passive] @ squeeze_basis(system) @ lam_S, 0.0, atol=1e-12)
    np.testing.assert_allclose(h_oM, 0.0, atol=1e-9)
    np.testing.assert_allclose(acc.ddx_o, 0.0, atol=1e-9)


def test_position_plus_squeeze_superpose_while_moving(full_case):
    """τ = τ_P + τ_S at a moving state (fully actuated): ẍ_o = ẍ_c and h_oS = Âᵀλ_S (1e-9, as above)."""
    system = full_case.system
    x, dx, q, dq = random_state(full_case, 7)
    t = chain_terms(system, x, dx, q, dq)
    ddx_c = np.array([0.2, -0.1, 0.8])
    lam = np.linspace(-1, 1, system.n_squeeze)
    tau = position_torques(system, t, ddx_c) + squeeze_torques(system, t, lam)[0]
    acc = constrained_dynamics(system, x, dx, q, dq, tau)
    np.testing.assert_allclose(acc.ddx_o, ddx_c, rtol=1e-9, atol=1e-9)
    h_oS, _ = split_wrench(system, object_wrenches(t, acc.h))
    np.testing.assert_allclose(h_oS, squeeze_basis(system) @ lam, atol=1e-9)


# ---------------------------------------------------------------- whole runs


def test_tracking_run_keeps_loop_closure_and_passive_joint_free(uarm_under):
    """0.5 s of the paper's task (underactuated, nominal plant) with computed torque through eq. (11),
    dt = 2 ms: at every step the tips are on the grasps, the branch is kept, the velocity constraint
    holds and the passive torque is 0. Tracking error bound: the zero-order hold lags the reference
    acceleration by ≈ jerk·dt/2; the PD loop (K_p = 100, K_d = 20) turns that into ≈ jerk·dt/(2K_p)
    = 0.024·0.002/200 ≈ 2.4e-7 m (jerk_max = 60·0.05/5³ m/s³ of the quintic); tolerance 1e-6 m.
    """
    system, task = uarm_under, paper_task()
    plant = Plant(system)
    state = plant.initial_state(task.x_start)
    Kp, Kd, dt = 100.0, 20.0, 0.002
    sign0 = np.sign(np.sin(state.q[[1, 4]]))
    err = 0.0
    for _ in range(250):
        xd, vd, ad = task.reference(state.t)
        terms = chain_terms(system, state.x_o, state.dx_o, state.q, state.dq)
        tau = position_torques(system, terms, ad + Kd * (vd - state.dx_o) + Kp * (xd - state.x_o))
        assert tau[0] == 0.0
        state = plant.step(state, tau, dt)
        G = grasp_poses(system, state.x_o)
        for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
            tip = tip_pose(arm, state.q[sl])
            np.testing.assert_allclose(tip[:2], G[i, :2], atol=1e-12)  # IK round-off
            np.testing.assert_allclose(wrap(tip[2] - G[i, 2]), 0.0, atol=1e-12)
        t = chain_terms(system, state.x_o, state.dx_o, state.q, state.dq)
        np.testing.assert_allclose(t.J_o @ state.dx_o + t.J @ state.dq, 0.0, atol=1e-13)
        np.testing.assert_array_equal(np.sign(np.sin(state.q[[1, 4]])), sign0)
        err = max(err, np.abs(state.x_o - task.reference(state.t)[0]).max())
    assert state.t == pytest.approx(0.5)
    assert np.abs(state.x_o - task.x_start).max() > 1e-4  # the object did move along the path
    assert err <= 1e-6


def test_driving_the_object_out_of_reach_raises_with_the_time(uarm_full):
    """A big constant torque on both shoulders (1 N m, ≈ 100× what the task needs) stretches the arms."""
    plant = Plant(uarm_full)
    state = plant.initial_state([0.20, 0.35, 0.0])
    dt = 0.005
    with pytest.raises(SimulationError) as info:
        for _ in range(400):  # 2 s; it fails at ≈ 0.36 s
            last = state
            state = plant.step(state, np.array([1.0, 0, 0, 1.0, 0, 0]), dt)
    msg = str(info.value)
    assert re.search(r"out of reach|exceeds|near a singularity", msg), msg
    t_err = float(re.match(r"t = ([0-9.]+) s: ", msg).group(1))
    assert last.t < t_err <= last.t + dt + 1e-4  # the time of the failing step (4-decimal print)


def test_non_finite_torque_raises_simulation_error(uarm_full):
    plant = Plant(uarm_full)
    state = plant.initial_state([0.20, 0.35, 0.0])
    with pytest.raises(SimulationError, match=r"t = 0\.0010 s: the state is not finite"):
        plant.step(state, np.array([np.nan, 0, 0, 0, 0, 0]), 0.001)


def test_excessive_speed_raises_simulation_error(uarm_full):
    plant = Plant(uarm_full, max_speed=0.1)
    state = plant.initial_state([0.20, 0.35, 0.0], [0.0, 0.0, 0.5])  # joint speeds ≈ 0.5 rad/s
    with pytest.raises(SimulationError, match=r"t = 0\.0010 s: joint speed .* exceeds 0\.1"):
        plant.step(state, np.zeros(6), 0.001)
