"""The compiled spatial path against the numpy oracle (the numpy modules stay the readable reference).

The plant of a spatial system of URDF arms runs through :mod:`coopmanip.model.spatial_chain`
(the cooperative algebra compiled in :mod:`coopmanip.model.chain_kernels`; a control period in one
compiled call, :mod:`coopmanip.model.chain_step`, the arms on the compiled rigid-body kernels, tied
to the same stages with Pinocchio per arm at the end of this module).
Here every piece is checked against the numpy functions it replaces, which the rest of the
spatial tests check against theory: the inverse kinematics against the generic
``newton_inverse_kinematics`` with Pinocchio's ``log3``, the constrained dynamics against
``constrained_dynamics`` (one KKT solve), the joints against ``joint_state``, a run of RK4 steps
against RK4 written from those numpy functions.

Tolerances. The two sides solve the same equations with different eliminations (block
elimination in the constraint's null space against a Schur complement of the KKT system), so
they agree to round-off: relative differences measured ≲ 3e-14 for the accelerations and the
wrenches, ≲ 1e-15 rad for the joints; 1e-11 of the scale leaves a margin of 300 and still
catches any missing term (of the order of the terms themselves). Along 100 RK4 steps round-off
accumulates to ≲ 1e-14 (measured); tolerance 1e-10.
"""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from coopmanip.model.chain_kernels import _log3, pose_error  # noqa: E402
from coopmanip.model.interface import KinematicsError, newton_inverse_kinematics  # noqa: E402
from coopmanip.model.objects import rotation_rpy  # noqa: E402
from coopmanip.model.spatial_chain import SpatialChain, has_spatial_chain  # noqa: E402
from coopmanip.model.system import joint_state  # noqa: E402
from coopmanip.model.ur5e import ur5e_box_system  # noqa: E402
from coopmanip.model.urdf import TipSolver  # noqa: E402
from coopmanip.plant import Plant, PlantState, WindowedSineDisturbance, constrained_dynamics  # noqa: E402
from coopmanip.presets import box_task  # noqa: E402

X0 = np.asarray(box_task().reference(0.0)[0])


@pytest.fixture(scope="module")
def two():
    return ur5e_box_system(2, viscous=0.5, coulomb=0.3)


@pytest.fixture(scope="module")
def three():
    return ur5e_box_system(3, viscous=0.5, coulomb=0.3)


@pytest.fixture(params=["two", "three"])
def system(request):
    return request.getfixturevalue(request.param)


def random_state(system, seed):
    rng = np.random.default_rng(seed)
    x = X0 + rng.uniform(-1, 1, 6) * [0.02, 0.02, 0.02, 0.1, 0.1, 0.1]
    dx = rng.uniform(-1, 1, 6) * [0.1, 0.1, 0.1, 0.5, 0.5, 0.5]
    q, dq = joint_state(system, x, dx)
    return x, dx, q, dq


def test_rotation_log_against_pinocchio():
    """The compiled pose error's rotation part is Pinocchio's log3, at every angle up to π (1e-12 rad:
    round-off of the arctan, the square root near π amplifies it to ≈ 1e-13)."""
    rng = np.random.default_rng(0)
    out = np.empty(3)
    for k in range(400):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = [1e-9, 1e-5, 0.3, 2.0, 3.0, np.pi - 1e-6, np.pi][k % 7] if k < 350 else rng.uniform(0, np.pi)
        R = pin.exp3(angle * axis)
        _log3(R, out)
        ref = pin.log3(R)
        if angle > np.pi - 1e-5:  # near π, ±axis both represent R: compare the rotations
            np.testing.assert_allclose(pin.exp3(out), R, atol=1e-12)
        else:
            np.testing.assert_allclose(out, ref, atol=1e-12)


def test_pose_error_is_the_arm_interface_error():
    R_t, R = rotation_rpy([0.3, -0.2, 0.5]), rotation_rpy([0.31, -0.19, 0.52])
    p_t, p = np.array([0.1, 0.2, 0.3]), np.array([0.11, 0.18, 0.3])
    e = np.empty(6)
    err = pose_error(R_t, p_t, np.asfortranarray(R), p, e)
    ref = np.concatenate([p_t - p, pin.log3(R_t @ R.T)])
    np.testing.assert_allclose(e, ref, atol=1e-15)
    assert err == np.abs(e).max()


@pytest.mark.slow
def test_tip_solver_is_newton_inverse_kinematics(two):
    """The lockstep solver reaches the generic iteration's solution (round-off) from near and far seeds."""
    arm = two.arms[0]
    ws = arm._ws
    x, dx, q, dq = random_state(two, 1)
    target = two.obj.grasp_targets(x)[0]

    def error(qq):
        pin.forwardKinematics(ws.model, ws.data, qq)
        T = pin.updateFramePlacement(ws.model, ws.data, ws.frame)
        return np.concatenate([target[:3, 3] - T.translation, pin.log3(target[:3, :3] @ T.rotation.T)])

    for offset in (1e-6, 1e-2, 0.3):
        ref = newton_inverse_kinematics(error, arm.tip_jacobian, q[:6] + offset, target)
        got = arm.inverse_kinematics(target, q_near=q[:6] + offset)
        np.testing.assert_allclose(got, ref, atol=1e-13)
    solver = TipSolver(two.arms)
    targets = two.obj.grasp_targets(x)
    got, J = solver(targets[:, :3, :3], targets[:, :3, 3], q + 1e-3)
    np.testing.assert_allclose(got, q, atol=1e-13)
    for i, (a, sl) in enumerate(zip(two.arms, two.slices)):
        np.testing.assert_allclose(J[i], a.tip_jacobian(got[sl]), atol=1e-15)


def test_tip_solver_refusals_name_the_arm_and_the_pose(two):
    solver = TipSolver(two.arms)
    targets = two.obj.grasp_targets(X0)
    far = targets.copy()
    far[1, :3, 3] += [3.0, 0.0, 0.0]  # out of reach for arm 2
    q = joint_state(two, X0)
    with pytest.raises(KinematicsError, match="not reached") as info:
        solver(far[:, :3, :3], far[:, :3, 3], q)
    assert info.value.arm == 1
    chain = SpatialChain(two)
    with pytest.raises(KinematicsError, match=r"^arm 1: tip pose .* not reached"):  # the first arm, as joint_state
        chain.joints(X0 + [2.0, 0, 0, 0, 0, 0], np.zeros(6), q)


def test_joints_are_joint_state(system):
    chain = SpatialChain(system)
    for seed in range(3):
        x, dx, q, dq = random_state(system, seed)
        q2, dq2, J = chain.joints(x, dx, q + 1e-4)
        np.testing.assert_allclose(q2, q, atol=1e-13)
        np.testing.assert_allclose(dq2, dq, atol=1e-13)


def test_constrained_accelerations_are_constrained_dynamics(system):
    """Block elimination (compiled) against the KKT solve (numpy): ẍ_o, q̈, h, τ_f (1e-11 of the scale)."""
    chain = SpatialChain(system)
    rng = np.random.default_rng(7)
    for seed in range(3):
        x, dx, q, dq = random_state(system, seed)
        tau = rng.normal(size=system.n_q) * 5.0
        ref = constrained_dynamics(system, x, dx, q, dq, tau)
        acc = chain.accelerations(chain.evaluate_state(x, dx, q, dq), tau)
        for got, want in ((acc.ddx_o, ref.ddx_o), (acc.ddq, ref.ddq), (acc.h, ref.h),
                          (acc.tau_friction, ref.tau_friction)):
            np.testing.assert_allclose(got, want, atol=1e-11 * (1 + np.abs(want).max()))
        # q̈ = B ẍ_o + c, the eq. (1) map the plant's stage predictor uses
        np.testing.assert_allclose(np.einsum("iab,b->ia", acc.B, acc.ddx_o) + acc.c, acc.ddq.reshape(-1, 6),
                                   atol=1e-12 * (1 + np.abs(acc.ddq).max()))


def numpy_rk4(system, disturbance, x, v, q, tau, t, h):
    """RK4 of the plant written from the numpy functions (the oracle)."""
    def rate(tt, xx, vv):
        qq, dqq = joint_state(system, xx, vv, q_near=q)
        return constrained_dynamics(system, xx, vv, qq, dqq, tau + disturbance(tt)).ddx_o

    a1 = rate(t, x, v)
    v2 = v + h / 2 * a1
    a2 = rate(t + h / 2, x + h / 2 * v, v2)
    v3 = v + h / 2 * a2
    a3 = rate(t + h / 2, x + h / 2 * v2, v3)
    v4 = v + h * a3
    a4 = rate(t + h, x + h * v3, v4)
    x = x + h / 6 * (v + 2 * v2 + 2 * v3 + v4)
    v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    q, dq = joint_state(system, x, v, q_near=q)
    return x, v, q, dq


@pytest.mark.parametrize("substeps", [1, 3])
def test_plant_steps_are_numpy_rk4(two, substeps):
    """100 steps at 1 ms, each in ``substeps`` RK4 substeps, under a constant torque and a disturbance (the
    box travels ≈ 10 cm): state and joints equal to the numpy RK4's to round-off; the outputs equal
    constrained_dynamics'."""
    dist = WindowedSineDisturbance(amplitude=tuple(np.linspace(1, 3, 12)), frequency=tuple(np.arange(12) + 5.0),
                                   center=0.05, width=0.01)
    plant = Plant(two, disturbance=dist, substeps=substeps)
    assert plant._chain is not None and has_spatial_chain(two)
    state = plant.initial_state(X0, [0.02, -0.01, 0.01, 0.1, 0.0, -0.1])
    tau = np.linspace(-3, 3, 12) + 20.0 * np.sin(np.arange(12))
    x, v, q = state.x_o, state.dx_o, state.q
    for k in range(100):
        out = plant.outputs(state, tau)
        ref = constrained_dynamics(two, state.x_o, state.dx_o, state.q, state.dq, tau + dist(state.t))
        np.testing.assert_allclose(out.h, ref.h, atol=1e-11 * (1 + np.abs(ref.h).max()))
        for sub in range(substeps):
            x, v, q, dq = numpy_rk4(two, dist, x, v, q, tau, state.t + sub * 1e-3 / substeps, 1e-3 / substeps)
        state = plant.step(state, tau, 1e-3)
    assert np.abs(state.x_o - X0).max() > 0.05
    for got, want in ((state.x_o, x), (state.dx_o, v), (state.q, q), (state.dq, dq)):
        np.testing.assert_allclose(got, want, atol=1e-10)


def test_substeps_and_an_evaluation_kept_by_another_plant(two):
    """Two substeps equal two steps of half the period; a state made by one plant (the nominal model) and
    stepped by another (the true one) uses the second plant's own terms."""
    plant = Plant(two, substeps=1)
    state = plant.initial_state(X0, [0.02, -0.01, 0.01, 0.1, 0.0, -0.1])
    tau = np.linspace(-3, 3, 12)
    two_sub = Plant(two, substeps=2).step(state, tau, 2e-3)
    halves = plant.step(plant.step(state, tau, 1e-3), tau, 1e-3)
    np.testing.assert_allclose(two_sub.x_o, halves.x_o, atol=1e-15)
    np.testing.assert_allclose(two_sub.q, halves.q, atol=1e-14)
    heavy = Plant(ur5e_box_system(2, viscous=0.5, coulomb=0.3, mass_scale=1.3))
    plant.outputs(state, tau)  # the state now keeps this plant's evaluation
    fresh = PlantState(state.t, state.x_o, state.dx_o, state.q, state.dq)
    np.testing.assert_array_equal(heavy.outputs(state, tau).h, heavy.outputs(fresh, tau).h)
    np.testing.assert_array_equal(heavy.step(state, tau, 1e-3).x_o, heavy.step(fresh, tau, 1e-3).x_o)


def test_reduced_chain_object_state_and_wrenches_are_the_numpy_ones(system):
    """The controller's chain (from a nearby seed and from q_home): the joints, the reduced model M̄, C̄, ḡ
    (eq. 7), B and Ḃẋ, the object's M_o and C_o ẋ + g_o, W and the blocks of D = J_oq⁻¹ J_tip (eq. 13,
    formed with the closed-form G_i⁻¹); the object state from each arm's encoders; the wrenches moved to
    the COM."""
    from coopmanip.forces import object_wrenches, squeeze_matrix
    from coopmanip.model.system import chain_terms, object_state, reduced_dynamics

    chain = SpatialChain(system)
    rng = np.random.default_rng(4)
    m = system.m
    blocks = lambda A: np.array([A[6 * i: 6 * i + 6, 6 * i: 6 * i + 6] for i in range(m)])  # noqa: E731
    for seed in range(2):
        x, dx, q, dq = random_state(system, seed)
        for near in (q + 1e-5, None):
            ref = chain_terms(system, x, dx, q=near)
            dyn = reduced_dynamics(ref)
            got = chain.reduced(x, dx, near)
            pairs = {"q": (got.q, ref.q), "dq": (got.dq, ref.dq), "M̄": (got.dyn.M, dyn.M), "C̄": (got.dyn.C, dyn.C),
                     "ḡ": (got.dyn.g, dyn.g), "B": (got.B.reshape(-1, 6), ref.B[6:]),
                     "Ḃẋ": (got.Bdot_dx.ravel(), (ref.Bdot @ dx)[6:]), "M_o": (got.M_o, ref.M[:6, :6]),
                     "C_o ẋ + g_o": (got.bias_o, ref.C[:6, :6] @ dx + ref.g[:6]), "W": (got.W, ref.W),
                     "M_i": (got.M, blocks(ref.M[6:, 6:])), "C_i": (got.C, blocks(ref.C[6:, 6:])),
                     "g_i": (got.g.ravel(), ref.g[6:]), "D": (got.D, blocks(squeeze_matrix(ref)))}
            for name, (a, b) in pairs.items():
                np.testing.assert_allclose(a, b, atol=1e-12 * (1 + np.abs(b).max()), err_msg=name)
        for arm in range(m):
            for got_s, want in zip(chain.object_state(q, dq, arm=arm), object_state(system, q, dq, arm=arm)):
                np.testing.assert_allclose(got_s, want, atol=1e-13)
        h = rng.normal(size=(m, 6))
        np.testing.assert_allclose(chain.object_wrenches(x, h), object_wrenches(ref, h), atol=1e-14)


@pytest.mark.parametrize("underactuated", [False, True])
def test_controller_step_is_the_numpy_controller(underactuated):
    """The controller's step through the compiled chain terms equals the numpy path's (the same forces
    functions after it): torques, integral, estimated state, λ (1e-11 of the scale)."""
    from coopmanip.controllers.cooperative import CooperativeController, Measurement, SqueezeLaw
    from coopmanip.controllers.laws import GameTheoryLaw
    from coopmanip.synthesis.game import solve_game_theory

    system = ur5e_box_system(2, passive=((0, 1),) if underactuated else ())
    sol = solve_game_theory(gamma=4, Q1=np.eye(6), Q2=10 * np.eye(6), Q12=np.zeros((6, 6)), R=np.eye(6))
    desired = np.full(system.n_e if underactuated else system.n_squeeze, 0.5)
    ctl = CooperativeController(system, box_task(), GameTheoryLaw(sol), SqueezeLaw(0.9, desired), dt=1e-3)
    numpy_ctl = CooperativeController(system, box_task(), GameTheoryLaw(sol), SqueezeLaw(0.9, desired), dt=1e-3)
    object.__setattr__(numpy_ctl, "_chain", None)  # the numpy path (object_state, chain_terms)
    assert ctl._chain is not None
    rng = np.random.default_rng(9)
    for seed in range(2):
        x, dx, q, dq = random_state(system, seed)
        meas = Measurement(0.7, q, dq, rng.normal(size=(2, 6)))
        integral = rng.normal(size=len(ctl.controlled)) * 0.1
        got, want = ctl.step(meas, integral), numpy_ctl.step(meas, integral)
        for a, b in ((got.tau, want.tau), (got.integral, want.integral), (got.x_o, want.x_o),
                     (got.dx_o, want.dx_o), (got.lam, want.lam)):
            np.testing.assert_allclose(a, b, atol=1e-11 * (1 + np.abs(b).max()))
        if underactuated:
            assert np.all(got.tau[system.passive] == 0.0)


def test_a_stage_out_of_reach_stops_the_run_naming_the_time_and_the_arm(two):
    """A constant torque that throws the box away: the plant refuses at the first RK4 stage whose pose an
    arm cannot reach, as the generic path does (SimulationError naming the time and the arm)."""
    from coopmanip.plant import SimulationError

    plant = Plant(two)
    state = plant.initial_state(X0)
    tau = np.linspace(-3, 3, 12) + 60.0 * np.sin(np.arange(12))
    with pytest.raises(SimulationError, match=r"^t = \d+\.\d{4} s: (arm \d: tip pose|object pitch|joint speed)"):
        for _ in range(3000):
            state = plant.step(state, tau, 1e-3)


def test_closed_loop_is_the_numpy_closed_loop():
    """simulate(engine="reference") of the spatial example (computed torque, squeeze law, friction and a
    parameter error in the plant), 0.2 s, against the same run with the plant and the controller on the
    numpy path (their compiled chain switched off): the same trajectory to round-off (measured ≲ 1e-16 m
    and ≲ 1e-13 N m over 2.5 s). The Coulomb band is v_s = 0.2 rad/s here (the plant's step rule takes
    one RK4 step per 1 ms period for it): with the URDF default 0.01, single 1 ms steps do not resolve
    it (the rule takes 5 substeps there), and the loop then amplifies round-off itself (a 1e-15 relative change
    of the Coulomb coefficient moves the box by ≈ 3 mm over 2.5 s, in either path), so no two
    implementations agree beyond the first tens of milliseconds there."""
    from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw
    from coopmanip.controllers.laws import ComputedTorqueLaw
    from coopmanip.simulation import simulate

    nominal = ur5e_box_system(2)
    truth = ur5e_box_system(2, viscous=0.5, coulomb=0.3, coulomb_velocity=0.2, mass_scale=1.1, inertia_scale=1.1,
                            object_mass_scale=1.2)

    def run(compiled: bool):
        ctl = CooperativeController(nominal, box_task(), ComputedTorqueLaw(np.full(6, 100.0), np.full(6, 20.0)),
                                    SqueezeLaw(0.9, 0.5), dt=1e-3)
        plant = Plant(truth)
        if not compiled:
            object.__setattr__(ctl, "_chain", None)
            object.__setattr__(plant, "_chain", None)
        return simulate(plant, ctl, 0.2, engine="reference")

    fast, slow = run(True), run(False)
    for name in ("x_o", "dx_o", "q", "dq", "tau", "h", "h_oS", "lam"):
        want = getattr(slow, name)
        np.testing.assert_allclose(getattr(fast, name), want, atol=1e-11 * (1 + np.abs(want).max()), err_msg=name)


@pytest.mark.slow
def test_plant_controller_and_state_pickle_and_rebuild_their_workspaces(two):
    """A campaign sends plants and controllers to other processes: pickled without their workspaces (whose
    views point into this process's Pinocchio data), rebuilt on unpickling, they step identically."""
    import pickle

    from coopmanip.controllers.cooperative import CooperativeController, Measurement, SqueezeLaw
    from coopmanip.controllers.laws import ComputedTorqueLaw

    plant = Plant(two)
    state = plant.step(plant.initial_state(X0), np.ones(12), 1e-3)
    plant2, state2 = pickle.loads(pickle.dumps(plant)), pickle.loads(pickle.dumps(state))
    assert state2.evaluation is None
    np.testing.assert_array_equal(plant2.step(state2, np.ones(12), 1e-3).q, plant.step(state, np.ones(12), 1e-3).q)
    ctl = CooperativeController(two, box_task(), ComputedTorqueLaw(np.full(6, 100.0), np.full(6, 20.0)),
                                SqueezeLaw(0.9, 0.5), dt=1e-3)
    ctl2 = pickle.loads(pickle.dumps(ctl))
    meas = Measurement(0.1, state.q, state.dq, np.ones((2, 6)))
    np.testing.assert_array_equal(ctl2.step(meas, ctl2.initial_integral()).tau,
                                  ctl.step(meas, ctl.initial_integral()).tau)


# -- the control period in one compiled call (coopmanip.model.chain_step), the arms on the rigid-body kernels --


def test_compiled_arm_evaluation_is_pinocchio(system):
    """SpatialChain.evaluate (the compiled rigid-body kernels, one call for every arm) against Pinocchio's
    computeAllTerms per arm (evaluate_reference) and its tip Jacobians: M, C q̇ + g, J̇ q̇ and J_tip to 1e-12
    of the scale (rigid_body's own tests: 1e-12 against Pinocchio)."""
    chain = SpatialChain(system)
    for seed in range(3):
        x, dx, q, dq = random_state(system, seed)
        J_ref = np.array([arm.tip_jacobian(q[6 * i: 6 * i + 6]) for i, arm in enumerate(system.arms)])
        got, want = chain.evaluate(x, dx, q, dq), chain.evaluate_reference(x, dx, q, dq, J_ref)
        for name in ("J_tip", "M", "bias", "tip_acc"):
            a, b = getattr(got, name), getattr(want, name)
            np.testing.assert_allclose(a, b, atol=1e-12 * (1 + np.abs(b).max()), err_msg=name)


@pytest.mark.parametrize("substeps", [1, 5])
def test_compiled_period_is_the_pinocchio_stage_path(two, substeps):
    """Plant.step (every substep of the period in one compiled call) against the stage-by-stage path with
    Pinocchio per arm that it replaces (Plant._step_spatial_reference: the same stages, seeds and equations),
    under a torque and a disturbance: each period from the same state to 1e-12 (one period's round-off,
    measured ≲ 7e-15), and the two trajectories over 100 periods (the box travels ≈ 0.33 m) to 1e-11
    (measured ≲ 6e-15)."""
    dist = WindowedSineDisturbance(amplitude=tuple(np.linspace(1, 3, 12)), frequency=tuple(np.arange(12) + 5.0),
                                   center=0.05, width=0.01)
    plant = Plant(two, disturbance=dist, substeps=substeps)
    tau = np.linspace(-3, 3, 12) + 20.0 * np.sin(np.arange(12))
    fast = slow = plant.initial_state(X0, [0.02, -0.01, 0.01, 0.1, 0.0, -0.1])
    for k in range(100):
        got, want = plant.step(fast, tau, 1e-3), plant._step_spatial_reference(fast, tau, 1e-3)
        assert got.t == want.t
        for name in ("x_o", "dx_o", "q", "dq"):
            np.testing.assert_allclose(getattr(got, name), getattr(want, name), atol=1e-12, err_msg=name)
        np.testing.assert_allclose(got.evaluation.J_tip, want.evaluation.J_tip, atol=1e-12)
        fast, slow = got, plant._step_spatial_reference(slow, tau, 1e-3)
    assert np.abs(fast.x_o - X0).max() > 0.05
    for name in ("x_o", "dx_o", "q", "dq"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), atol=1e-11, err_msg=name)


def test_compiled_period_reports_what_stops_it(two):
    """plant_period's status where a period cannot be taken (the plant then words it through the reference
    path, test_a_stage_out_of_reach_stops_the_run_naming_the_time_and_the_arm): the pitch past its margin, a
    state that is not finite, a pose out of every arm's reach; the period at rest is PERIOD_OK."""
    from coopmanip.model.chain_step import PERIOD_NOT_FINITE, PERIOD_OK, PERIOD_PITCH, PERIOD_UNREACHED

    chain = SpatialChain(two)
    state = Plant(two).initial_state(X0)
    rows = np.zeros((3, 12))
    v0 = np.zeros(6)

    def period(x, tau):
        return chain.period(x, v0, state.q, state.dq, None, tau, 1e-3)[0]

    assert period(X0, rows) == PERIOD_OK
    assert period(X0 + [0, 0, 0, 0, 1.5, 0], rows) == PERIOD_PITCH
    assert period(X0, np.full((3, 12), np.nan)) == PERIOD_NOT_FINITE
    far = np.array(X0, dtype=float)
    far[2] += 3.0  # 3 m above the grasps: beyond a UR5e's reach (≈ 0.85 m)
    # the state's joints are far from the pose, so the first stage's accelerations are finite; stage 2's IK fails
    assert period(far, rows) == PERIOD_UNREACHED


def test_spatial_scenario_closed_loop_is_the_pinocchio_stage_path():
    """ur5e-full-game (the UR5e pair, 5 substeps per 1 ms period), 0.3 s, with the plant's compiled period
    against the same run with its stage-by-stage Pinocchio path: the indexes to 1e-10 relative (measured
    ≲ 9e-14) and the trajectory to 1e-9 of its scale (measured ≲ 5e-13: round-off, which the loop's narrow
    Coulomb band amplifies, test_closed_loop_is_the_numpy_closed_loop)."""
    import dataclasses

    from coopmanip.experiments.build import build_experiment
    from coopmanip.experiments.run import run_experiment
    from coopmanip.experiments.scenario import load_scenario

    experiment = build_experiment(load_scenario("ur5e-full-game", ["simulation.duration=0.3"]))
    assert experiment.plant_step.substeps == 5
    reference = dataclasses.replace(experiment.plant)
    object.__setattr__(reference, "_step_spatial", reference._step_spatial_reference)
    fast = run_experiment(experiment)
    slow = run_experiment(dataclasses.replace(experiment, plant=reference))
    for name in ("L2_x", "E_tau", "E_h_oS"):
        a, b = getattr(fast.indexes, name), getattr(slow.indexes, name)
        assert abs(a - b) <= 1e-10 * abs(b), name
    for name in ("x_o", "dx_o", "q", "dq", "tau", "h"):
        want = slow.arrays[name]
        np.testing.assert_allclose(fast.arrays[name], want, atol=1e-9 * (1 + np.abs(want).max()), err_msg=name)


def test_compiled_tip_solver_is_the_pinocchio_tip_solver(system):
    """solve_tips (the tips by the compiled kernels; SpatialChain.joints, the controller's inverse kinematics)
    against TipSolver (Pinocchio per iterate), from near and far seeds: the same joints and tip Jacobians
    to round-off (the same iteration; measured ≲ 5e-16), and the far pose refused by its status."""
    from coopmanip.model.chain_step import PERIOD_OK, PERIOD_UNREACHED, solve_tips

    chain, solver = SpatialChain(system), TipSolver(system.arms)
    w = chain._work
    for seed in range(2):
        x, dx, q, dq = random_state(system, seed)
        targets = system.obj.grasp_targets(x)
        R_t, p_t = np.ascontiguousarray(targets[:, :3, :3]), np.ascontiguousarray(targets[:, :3, 3])
        for offset in (1e-6, 1e-2, 0.3):
            want, J_want = solver(R_t, p_t, q + offset)
            assert solve_tips(chain._model, w, R_t, p_t, q + offset) == PERIOD_OK
            np.testing.assert_allclose(w.q_ik.ravel(), want, atol=1e-13)
            np.testing.assert_allclose(w.J_ik, J_want, atol=1e-13)
    p_t = p_t.copy()
    p_t[-1] += [3.0, 0.0, 0.0]  # out of the last arm's reach
    assert solve_tips(chain._model, w, R_t, p_t, q) == PERIOD_UNREACHED
