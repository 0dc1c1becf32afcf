"""Redundant arms (seven-joint Pandas holding a bar): theory oracles of :mod:`coopmanip.model.redundancy`,
the plant with self-motion and the null-space posture law.

* the dynamically consistent inverse: ``J J̄ = I``, ``N² = N``, ``J N = 0``, ``M N = Nᵀ M`` (``N`` is
  ``M``-symmetric), ``J̄ᵀ M N = 0``; ``J̄ = J⁻¹`` and ``N = 0`` for a square arm; ``J̄̇`` and ``Ḃ`` against
  finite differences along the motion;
* the plant's constrained dynamics against Pinocchio's ``constraintDynamics`` (the object a free flyer, each
  grasp a 6-D contact) at states with self-motion, friction and a random torque;
* energy conservation with self-motion, the loop closed along the run;
* the posture law's torque changes neither ``ẍ_o`` nor the wrenches (1e-9), only the self-motion;
* the reduced model (posture off) predicts the plant's ``ẍ_o``; ``Ṁ̄ − 2C̄`` is skew;
* the bundled pair's closed loop tracks the bar and keeps the joint speeds within the URDF's limits.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import cli, one_error_line
from test_spatial import _pinocchio_closed_chain, assert_pinocchio_constraint_dynamics

from coopmanip.controllers.cooperative import Measurement
from coopmanip.experiments.build import build_experiment, nominal_system
from coopmanip.experiments.scenario import ScenarioError, load_scenario
from coopmanip.forces import position_torques, split_wrench
from coopmanip.model.redundancy import PostureLaw, weighted_inverse, weighted_inverse_dot
from coopmanip.model.system import (
    CooperativeSystem,
    chain_terms,
    grasp_poses,
    joint_state,
    kinetic_energy,
    potential_energy,
    reduced_dynamics,
)
from coopmanip.model.urdf import UrdfArm
from coopmanip.plant import Plant, constrained_dynamics

SCENARIO = "panda-full-game"


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SCENARIO)


@pytest.fixture(scope="module")
def pair(scenario) -> CooperativeSystem:
    """The bundled Panda pair's nominal system, no friction (the build's start as each arm's q_home)."""
    return nominal_system(scenario)


@pytest.fixture(scope="module")
def pair_with_friction(pair) -> CooperativeSystem:
    arms = tuple(UrdfArm(a.urdf, a.tip_frame, a.joints, base=a.base, q_home=a.q_home, viscous=(0.5,) * 7,
                         coulomb=(0.3,) * 7, coulomb_velocity=0.2) for a in pair.arms)
    return CooperativeSystem(arms=arms, obj=pair.obj, gravity=pair.gravity)


def start_pose(scenario) -> np.ndarray:
    from coopmanip.experiments.build import build_task

    return np.asarray(build_task(scenario).reference(0.0)[0], float)


def random_state(system, x0, seed):
    """A state of the closed chain near ``x0``, with object motion and self-motion (random ``q̇_near``)."""
    rng = np.random.default_rng(seed)
    x = x0 + rng.uniform(-1, 1, 6) * [0.02, 0.02, 0.02, 0.05, 0.05, 0.05]
    dx = rng.uniform(-1, 1, 6) * [0.1, 0.1, 0.1, 0.3, 0.3, 0.3]
    q = joint_state(system, x)
    _, dq = joint_state(system, x, dx, q_near=q, dq_near=rng.normal(size=system.n_q) * 0.5)
    return x, dx, q, dq


def self_motion(system, q, dq) -> float:
    """The size of the self-motion in ``q̇``: ``max |N_i q̇_i|``."""
    out = 0.0
    for arm, sl in zip(system.arms, system.slices):
        t = arm.terms(q[sl], dq[sl], system.gravity)
        out = max(out, np.abs(weighted_inverse(t.J, t.M).N @ dq[sl]).max())
    return out


# ---------------------------------------------------------------- the inverse and its projector


def test_the_dynamically_consistent_inverse_and_its_projector(pair, scenario):
    x0 = start_pose(scenario)
    for seed in range(3):
        x, dx, q, dq = random_state(pair, x0, seed)
        for arm, sl in zip(pair.arms, pair.slices):
            t = arm.terms(q[sl], dq[sl], pair.gravity)
            w = weighted_inverse(t.J, t.M)
            np.testing.assert_allclose(t.J @ w.Jbar, np.eye(6), atol=1e-10)
            np.testing.assert_allclose(w.N @ w.N, w.N, atol=1e-10)
            np.testing.assert_allclose(t.J @ w.N, 0.0, atol=1e-10)
            np.testing.assert_allclose(t.M @ w.N, (t.M @ w.N).T, atol=1e-10)  # M N = Nᵀ M: M-symmetric
            np.testing.assert_allclose(w.Jbar.T @ t.M @ w.N, 0.0, atol=1e-10)
            assert np.linalg.matrix_rank(w.N, tol=1e-8) == 1  # one joint more than the object's six DOF


def test_the_inverse_of_a_square_arm_is_its_inverse():
    from coopmanip.model.ur5e import ur5e_box_system

    arm = ur5e_box_system(2).arms[0]
    q = np.asarray(arm.q_home) + 0.1
    t = arm.terms(q, np.zeros(6), (0.0, 0.0, -9.81))
    w = weighted_inverse(t.J, t.M)
    np.testing.assert_allclose(w.Jbar, np.linalg.inv(t.J), atol=1e-10 * np.abs(w.Jbar).max())
    np.testing.assert_allclose(w.N, 0.0, atol=1e-10)


def test_the_inverse_and_B_follow_the_motion(pair, scenario):
    """``J̄̇`` (Ṁ = C + Cᵀ) and ``Ḃ`` against central differences along ``(ẋ_o, q̇)``, self-motion included;
    ``B``'s joint rows satisfy the velocity constraint ``J_tip B_q = J_o``."""
    x, dx, q, dq = random_state(pair, start_pose(scenario), 4)
    eps = 1e-6
    for arm, sl in zip(pair.arms, pair.slices):
        t = arm.terms(q[sl], dq[sl], pair.gravity)
        w = weighted_inverse(t.J, t.M)
        plus, minus = (arm.terms(q[sl] + s * eps * dq[sl], dq[sl], pair.gravity) for s in (1, -1))
        fd = (weighted_inverse(plus.J, plus.M).Jbar - weighted_inverse(minus.J, minus.M).Jbar) / (2 * eps)
        np.testing.assert_allclose(weighted_inverse_dot(w, t.J, t.Jdot, t.M, t.C + t.C.T), fd,
                                   atol=1e-6 * np.abs(fd).max())
    terms = chain_terms(pair, x, dx, q, dq)
    n = pair.n
    for i, sl in enumerate(pair.slices):
        np.testing.assert_allclose(-terms.J[6 * i: 6 * i + 6, sl] @ terms.B[n + sl.start: n + sl.stop],
                                   terms.J_o[6 * i: 6 * i + 6], atol=1e-10)
    plus, minus = (chain_terms(pair, x + s * eps * dx, dx, q + s * eps * dq, dq) for s in (1, -1))
    fd = (plus.B - minus.B) / (2 * eps)
    np.testing.assert_allclose(terms.Bdot, fd, atol=1e-6 * np.abs(fd).max())


# ---------------------------------------------------------------- the plant


def test_constrained_dynamics_against_pinocchios_constraint_dynamics(pair_with_friction, scenario):
    """Pinocchio's own closed-chain dynamics (as ``tests/test_spatial.py`` for six joints) gives our plant's
    ``ẍ_o`` and ``q̈`` of two seven-joint arms, at states with self-motion, with friction and a torque."""
    system = pair_with_friction
    model, body, tips = _pinocchio_closed_chain(system)
    data = model.createData()
    rng = np.random.default_rng(5)
    for seed in range(3):
        x, dx, q, dq = random_state(system, start_pose(scenario), seed)
        assert self_motion(system, q, dq) > 1e-2
        tau = rng.normal(size=system.n_q) * 5.0
        assert_pinocchio_constraint_dynamics(system, model, body, tips, data, x, dx, q, dq, tau)


def test_energy_is_conserved_with_self_motion_and_the_loop_stays_closed(pair, scenario):
    """Zero torque, no friction, gravity: the bar and the arms fall with the arms' self-motion started; KE + V
    is constant (1e-7 of |ΔKE|: RK4 at 1 ms plus the projection's O(h⁵) corrections) and every tip stays on
    its grasp (1e-11) along the run."""
    plant = Plant(pair, substeps=1)
    x, dx, q, dq = random_state(pair, start_pose(scenario), 7)
    from coopmanip.plant import PlantState

    state = PlantState(0.0, x, dx, q, dq)
    assert self_motion(pair, q, dq) > 1e-2

    def energy(s):
        return kinetic_energy(chain_terms(pair, s.x_o, s.dx_o, s.q, s.dq)) + potential_energy(pair, s.x_o, s.q)

    E0, K0 = energy(state), kinetic_energy(chain_terms(pair, x, dx, q, dq))
    for _ in range(100):
        state = plant.step(state, np.zeros(pair.n_q), 1e-3)
        for i, (arm, sl) in enumerate(zip(pair.arms, pair.slices)):
            np.testing.assert_allclose(arm.tip_pose(state.q[sl]), grasp_poses(pair, state.x_o)[i], atol=1e-11)
    K = kinetic_energy(chain_terms(pair, state.x_o, state.dx_o, state.q, state.dq))
    assert abs(K - K0) > 0.1  # gravity did real work (J)
    assert abs(energy(state) - E0) <= 1e-7 * abs(K - K0)


# ---------------------------------------------------------------- the posture law and the reduced model


def test_the_posture_torque_moves_neither_the_object_nor_the_squeeze(pair, scenario):
    """At states with self-motion: the torques with the posture law and without it give the same ẍ_o and the
    same end-effector wrenches (1e-9 of their scale) in the plant; their q̈ differ by exactly ``N ζ``, and the
    torque difference is large (so the check could fail)."""
    plant = Plant(pair)
    x0 = start_pose(scenario)
    law = PostureLaw(np.full(14, 25.0), np.full(14, 10.0), np.concatenate([a.q_home for a in pair.arms]) + 0.3)
    for seed in range(3):
        x, dx, q, dq = random_state(pair, x0, seed)
        terms = chain_terms(pair, x, dx, q, dq)
        ddx_c = np.random.default_rng(seed).normal(size=6)
        zeta = law.stiffness * (law.reference - q) - law.damping * dq
        tau_off = position_torques(pair, terms, ddx_c)
        tau_on = position_torques(pair, terms, ddx_c, zeta)
        assert np.abs(tau_on - tau_off).max() > 1e-2  # N m: seven orders above the tolerance below
        from coopmanip.plant import PlantState

        state = PlantState(0.0, x, dx, q, dq)
        off, on = plant.outputs(state, tau_off), plant.outputs(state, tau_on)
        np.testing.assert_allclose(on.ddx_o, off.ddx_o, atol=1e-9 * (1 + np.abs(off.ddx_o).max()))
        np.testing.assert_allclose(off.ddx_o, ddx_c, atol=1e-9 * (1 + np.abs(ddx_c).max()))
        np.testing.assert_allclose(on.h, off.h, atol=1e-9 * (1 + np.abs(off.h).max()))
        h_oS = [split_wrench(pair, plant.object_wrenches(state, a.h))[0] for a in (on, off)]
        np.testing.assert_allclose(h_oS[0], h_oS[1], atol=1e-9 * (1 + np.abs(off.h).max()))
        np.testing.assert_allclose(on.ddq - off.ddq, terms.N @ zeta, atol=1e-9 * (1 + np.abs(zeta).max()))


def test_the_reduced_model_predicts_the_object_acceleration(pair, scenario):
    """Posture law off, any torque: ``M̄ ẍ_o = Bᵀ[0; τ] − Bᵀ(M θ̈_bias + C θ̇ + g)`` is the plant's ẍ_o; with no
    self-motion velocity the bias is ``C̄ ẋ_o + ḡ`` (eq. 7); ``Ṁ̄ − 2C̄`` is skew (Ṁ̄ by central differences along
    the motion)."""
    x0 = start_pose(scenario)
    rng = np.random.default_rng(2)
    n = pair.n
    for seed in range(3):
        x, dx, q, dq = random_state(pair, x0, seed)
        tau = rng.normal(size=pair.n_q) * 5.0
        terms = chain_terms(pair, x, dx, q, dq)
        dyn = reduced_dynamics(terms)
        theta_dot = np.concatenate([dx, dq])
        bias = terms.B.T @ (terms.M @ terms.theta_ddot_bias + terms.C @ theta_dot + terms.g)
        predicted = np.linalg.solve(dyn.M, terms.B[n:].T @ tau - bias)
        acc = constrained_dynamics(pair, x, dx, q, dq, tau)
        np.testing.assert_allclose(predicted, acc.ddx_o, atol=1e-9 * (1 + np.abs(acc.ddx_o).max()))
        q0, dq0 = joint_state(pair, x, dx, q_near=q)  # no self-motion
        t0 = chain_terms(pair, x, dx, q0, dq0)
        d0 = reduced_dynamics(t0)
        bias0 = t0.B.T @ (t0.M @ t0.theta_ddot_bias + t0.C @ np.concatenate([dx, dq0]) + t0.g)
        np.testing.assert_allclose(d0.C @ dx + d0.g, bias0, atol=1e-9 * (1 + np.abs(bias0).max()))
        eps = 1e-6
        plus, minus = (reduced_dynamics(chain_terms(pair, x + s * eps * dx, dx, q + s * eps * dq, dq)).M
                       for s in (1, -1))
        S = (plus - minus) / (2 * eps) - 2 * dyn.C
        np.testing.assert_allclose(S, -S.T, atol=1e-6 * (1 + np.abs(dyn.C).max()))


def test_the_controller_reads_the_self_motion_from_the_encoders(pair, scenario):
    """The controller's model holds the encoders' self-motion (``dq_near``): with the posture law its torque
    depends on the self-motion velocity, without it the object command does not change the null space."""
    ex = build_experiment(scenario)
    ctl = ex.controller
    assert ctl.posture is not None and ctl.system.redundant
    x, dx, q, dq = random_state(ctl.system, start_pose(scenario), 3)
    _, dq_plain = joint_state(ctl.system, x, dx, q_near=q)
    meas = [Measurement(0.0, q, v, np.zeros((2, 6))) for v in (dq, dq_plain)]
    taus = [ctl.step(m, ctl.initial_integral()).tau for m in meas]
    assert np.abs(taus[0] - taus[1]).max() > 0.1


# ---------------------------------------------------------------- the bundled pair and bad input


def _null_space_posture_error(system, traj, q_ref) -> float:
    """The largest self-motion part of the posture error, ``max |N_i (q_i − q_ref,i)|`` (deg), every 0.1 s."""
    worst = 0.0
    for k in range(0, len(traj.t), 100):
        for arm, sl in zip(system.arms, system.slices):
            t = arm.terms(traj.q[k, sl], traj.dq[k, sl], system.gravity)
            worst = max(worst, np.abs(weighted_inverse(t.J, t.M).N @ (traj.q[k, sl] - q_ref[sl])).max())
    return float(np.degrees(worst))


@pytest.mark.slow
def test_the_panda_pair_tracks_the_bar_and_bounds_the_self_motion():
    """The first 1.5 s of ``panda-full-game`` (disturbance, +10 % links, +20 % bar, friction): the bar within
    5 mm of the task and every joint speed within its URDF velocity limit; the posture error's self-motion part
    ``N_i (q_i − q_ref,i)`` (the rest of it is the motion the task asks for) under a third of what it is with
    the posture law off (measured: 4.2° against 22.3°; with the law off the bar also leaves 5 mm: 5.8 mm)."""
    from coopmanip.simulation import simulate

    runs = {}
    for on in ("true", "false"):
        ex = build_experiment(load_scenario(SCENARIO, ["simulation.duration=1.5", f"posture.enabled={on}"]))
        runs[on] = ex, simulate(ex.plant, ex.controller, 1.5)
    ex, traj = runs["true"]
    system = ex.plant.system
    assert np.abs(traj.x_o - traj.x_o_des)[:, :3].max() < 5e-3
    limits = np.concatenate([a.velocity_limit for a in system.arms])
    assert np.all(np.abs(traj.dq).max(axis=0) < limits)
    q_ref = ex.controller.posture.reference
    assert runs["false"][0].controller.posture is None
    on, off = (_null_space_posture_error(system, runs[k][1], q_ref) for k in ("true", "false"))
    assert on < off / 3, (on, off)


@pytest.mark.parametrize("setting, field", [
    ("posture.stiffness=nan", "posture.stiffness"),
    ("posture.damping=-1.0", "posture.damping"),
    ("posture.stiffness=[1.0, 2.0]", "posture.stiffness"),
    ("posture.reference=[0.0, 1.0]", "posture.reference"),
])
def test_a_bad_posture_law_is_one_line_naming_the_field(tmp_path, setting, field):
    out = tmp_path / "run"
    code, _, err = cli(["run", SCENARIO, "--out", out, "--no-figures", "-q", "--set", setting])
    assert code == 2
    assert field in one_error_line(err)
    assert not out.exists()


def test_a_locked_joint_that_does_not_exist_is_one_line():
    with pytest.raises(ScenarioError, match=r"system.arms\[0\].locked.panda_joint9: not a joint of the URDF"):
        load_scenario(SCENARIO, ["system.arms[0].locked={panda_joint9 = 0.0}"])


def test_a_passive_joint_of_a_redundant_arm_gets_zero_torque_and_the_object_its_command():
    """``panda-under-game`` (arm 1 joint 1 passive): eq. (11) generalised gives zero torque at the passive joint
    and, in the plant, exactly the commanded ẍ_o, at states with self-motion and with the posture law; the rank
    condition holds at the task's start (``check_redundant_passive``, which the controller's build calls)."""
    from coopmanip.forces import check_redundant_passive, redundant_passive_matrix

    sc = load_scenario("panda-under-game")
    system = nominal_system(sc)
    assert system.passive[0] and system.n_passive == 1
    plant = Plant(system)
    law = PostureLaw(np.full(14, 25.0), np.full(14, 10.0), np.concatenate([a.q_home for a in system.arms]))
    from coopmanip.plant import PlantState

    for seed in range(3):
        x, dx, q, dq = random_state(system, start_pose(sc), seed)
        terms = chain_terms(system, x, dx, q, dq)
        check_redundant_passive(system, terms)
        assert np.linalg.matrix_rank(redundant_passive_matrix(system, terms)) == system.n + 1
        ddx_c = np.random.default_rng(seed).normal(size=6)
        tau = position_torques(system, terms, ddx_c, law.stiffness * (law.reference - q) - law.damping * dq)
        assert tau[0] == 0.0
        acc = plant.outputs(PlantState(0.0, x, dx, q, dq), tau)
        np.testing.assert_allclose(acc.ddx_o, ddx_c, atol=1e-9 * (1 + np.abs(ddx_c).max()))


def test_a_run_records_and_draws_the_self_motion(tmp_path):
    """``coopmanip run panda-full-game``: trajectory.npz has ``posture_error`` (q − the posture reference) and
    ``dq_null`` (in each arm's null space: ``J_i dq_null,i = 0``, and ``dq − dq_null`` in the row space), and the
    figures include ``self_motion.png``; ``coopmanip report`` reads the folder back."""
    from coopmanip.io.results import load_run

    out = tmp_path / "run"
    code, _, err = cli(["run", SCENARIO, "--out", out, "-q", "--set", "simulation.duration=0.05"])
    assert code == 0, err
    saved = load_run(out)
    a = saved.arrays
    assert "figures/self_motion.png" in saved.summary["figures"] and (out / "figures" / "self_motion.png").is_file()
    system = nominal_system(load_scenario(SCENARIO))
    q_ref = np.concatenate([arm.q_home for arm in system.arms])
    np.testing.assert_allclose(a["posture_error"], a["q"] - q_ref, atol=1e-12)
    assert np.abs(a["dq_null"]).max() > 1e-4
    for k in (10, 50):
        for arm, sl in zip(system.arms, system.slices):
            J = arm.tip_jacobian(a["q"][k, sl])
            np.testing.assert_allclose(J @ a["dq_null"][k, sl], 0.0, atol=1e-12)
            row = a["dq"][k, sl] - a["dq_null"][k, sl]
            np.testing.assert_allclose(row, np.linalg.pinv(J) @ (J @ row), atol=1e-12)
    assert cli(["report", out])[0] == 0


@pytest.mark.slow
def test_init_writes_a_scenario_for_a_seven_joint_arm_that_runs(tmp_path):
    """``coopmanip init`` on the bundled Panda URDF (seven joints, no lock): the scenario it writes runs, the bar
    held within 5 mm over a short run."""
    from importlib.resources import files

    from coopmanip.io.results import load_run

    urdf = files("coopmanip.robots").joinpath("panda.urdf")
    path, out = tmp_path / "mine.toml", tmp_path / "run"
    code, _, err = cli(["init", "--urdf", str(urdf), "--tip", "panda_link8", "--out", path])
    assert code == 0, err
    code, _, err = cli(["run", path, "--out", out, "--no-figures", "-q", "--set", "simulation.duration=0.1"])
    assert code == 0, err
    a = load_run(out).arrays
    assert a["q"].shape[1] == 14 and np.abs(a["x_o"] - a["x_o_des"])[:, :3].max() < 5e-3


def test_the_compiled_plant_is_the_numpy_plant(pair_with_friction, scenario):
    """The compiled redundant plant (``model.redundant_step``, the arms on the compiled rigid-body kernels) takes
    the numpy oracle's period: states with self-motion, friction, a torque and a disturbance, two substeps;
    agreement to 1e-11 of each quantity's scale. A pose out of reach is refused by both with the same words."""
    from coopmanip.plant import PlantState, SimulationError

    system = pair_with_friction
    plant = Plant(system, disturbance=lambda t: np.sin(np.arange(14) + 30 * t), substeps=2)
    assert plant._redundant is not None
    rng = np.random.default_rng(8)
    for seed in range(3):
        x, dx, q, dq = random_state(system, start_pose(scenario), seed)
        state = PlantState(0.1, x, dx, q, dq)
        tau = rng.normal(size=14) * 3.0
        got, want = plant._step_redundant(state, tau, 1e-3), plant._step_redundant_reference(state, tau, 1e-3)
        assert got.t == want.t
        for name in ("x_o", "dx_o", "q", "dq"):
            a, b = getattr(got, name), getattr(want, name)
            np.testing.assert_allclose(a, b, atol=1e-11 * (1 + np.abs(b).max()), err_msg=name)
    far = PlantState(0.0, x + np.array([2.0, 0, 0, 0, 0, 0]), dx, q, dq)
    messages = []
    for step in (plant._step_redundant, plant._step_redundant_reference):
        with pytest.raises(SimulationError) as err:
            step(far, tau, 1e-3)
        messages.append(str(err.value))
    assert messages[0] == messages[1] and "not reached" in messages[0]


def test_the_compiled_outputs_are_the_constrained_dynamics(pair_with_friction, scenario):
    """``Plant.outputs`` of a redundant system (the compiled rate) equals :func:`constrained_dynamics`: ẍ_o, q̈,
    the wrenches and the friction, at states with self-motion (1e-11 of the scale)."""
    from coopmanip.plant import PlantState

    system = pair_with_friction
    plant = Plant(system)
    rng = np.random.default_rng(9)
    for seed in range(3):
        x, dx, q, dq = random_state(system, start_pose(scenario), seed)
        tau = rng.normal(size=14) * 4.0
        got = plant.outputs(PlantState(0.0, x, dx, q, dq), tau)
        want = constrained_dynamics(system, x, dx, q, dq, tau)
        for name in ("ddx_o", "ddq", "h", "tau_friction"):
            a, b = getattr(got, name), getattr(want, name)
            np.testing.assert_allclose(a, b, atol=1e-11 * (1 + np.abs(b).max()), err_msg=name)


def test_a_passive_set_that_leaves_the_object_uncontrollable_is_one_line(tmp_path):
    """Nine of the pair's fourteen joints passive: five active joints cannot control the bar's six coordinates
    (n_a ≥ n, paper §2.3): one line naming ``system.passive``, exit 2, nothing written."""
    out = tmp_path / "run"
    passive = "[[1,1],[1,2],[1,3],[1,4],[1,5],[2,1],[2,2],[2,3],[2,4]]"
    code, _, err = cli(["run", "panda-under-game", "--out", out, "-q", "--set", f"system.passive={passive}"])
    assert code == 2
    line = one_error_line(err)
    assert "system.passive" in line and "leave 5 active" in line
    assert not out.exists()


def test_the_friction_stiffness_includes_the_self_motion(pair_with_friction, scenario):
    """The plant's step rule (``friction_stiffness``) for redundant arms: the fastest rate of the plant's
    velocity dynamics at rest over every admissible velocity, the object's and the self-motion's
    (coordinates ``T = [B, [0; null(J_i)]]``): the eigenvalues of the plant's ``∂θ̈/∂θ̇`` in those coordinates
    by central differences (ε = 1e-7 rad/s ≪ v_s = 0.2) against the rule's generalised eigenproblem (1e-6)."""
    from coopmanip.plant import _self_motion_basis, friction_stiffness

    system = pair_with_friction
    x = start_pose(scenario)
    q = joint_state(system, x)
    terms = chain_terms(system, x, np.zeros(6), q, np.zeros(14))
    Z = _self_motion_basis(system, terms)
    T = np.zeros((20, 6 + Z.shape[1]))
    T[:, :6], T[6:, 6:] = terms.B, Z
    eps, cols = 1e-7, []
    for k in range(T.shape[1]):
        c = []
        for s in (1, -1):
            v = s * eps * T[:, k]
            acc = constrained_dynamics(system, x, v[:6], q, v[6:], np.zeros(14))
            c.append(np.linalg.lstsq(T, np.concatenate([acc.ddx_o, acc.ddq]), rcond=None)[0])
        cols.append((c[0] - c[1]) / (2 * eps))
    rates = -np.linalg.eigvals(np.array(cols).T)
    lam, _ = friction_stiffness(system, x, q)
    assert np.max(np.abs(rates.imag)) <= 1e-6 * lam
    assert lam == pytest.approx(rates.real.max(), rel=1e-6)
    assert Z.shape[1] == 2  # one self-motion per arm


MIXED = """\
name = "mixed"
description = "A six-joint UR5e and a seven-joint Panda carry a box"

[system]
underactuated = false

[[system.arms]]
urdf = "ur5e"
base = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

[[system.arms]]
urdf = "panda"
base = [1.1, 0.0, 0.0, 0.0, 0.0, 180.0]

[system.object]
mass = 1.0
size = [0.2, 0.2, 0.15]
grasps = [[-0.1, 0.0, 0.0, 0.0, 90.0, 0.0], [0.05, 0.0, 0.075, 180.0, 0.0, 135.0]]

[task]
waypoints = [[0.55, 0.00, 0.35, 0.0, 0.0, 0.0], [0.57, 0.03, 0.38, 2.0, -2.0, 4.0]]
times = [0.0, 2.0]
timing = "through"
duration = 2.0

[controller]
kind = "game"
gamma = 4.0
error_poles = [10.0, 50.0]
"""


def test_arms_of_different_joint_counts(tmp_path):
    """A UR5e (six joints, from the side) and a Panda (seven, from above) hold one box: the effort disturbance and
    the compiled plant take arms of different joint counts (13 joints); the compiled period equals the numpy one
    (1e-11) at a state with self-motion, and a short run holds the box within 5 mm."""
    from coopmanip.plant import PlantState
    from coopmanip.simulation import simulate

    path = tmp_path / "mixed.toml"
    path.write_text(MIXED, encoding="utf-8")
    ex = build_experiment(load_scenario(path, ["simulation.duration=0.3"]))
    plant, system = ex.plant, ex.plant.system
    assert [a.n for a in system.arms] == [6, 7] and system.redundant and plant._redundant is not None
    x0 = np.asarray(ex.controller.task.reference(0.0)[0], float)
    x, dx, q, dq = random_state(system, x0, 2)
    state, tau = PlantState(0.0, x, dx, q, dq), np.random.default_rng(3).normal(size=13)
    got, want = plant._step_redundant(state, tau, 1e-3), plant._step_redundant_reference(state, tau, 1e-3)
    for name in ("x_o", "dx_o", "q", "dq"):
        a, b = getattr(got, name), getattr(want, name)
        np.testing.assert_allclose(a, b, atol=1e-11 * (1 + np.abs(b).max()), err_msg=name)
    traj = simulate(plant, ex.controller, 0.3)
    assert np.abs(traj.x_o - traj.x_o_des)[:, :3].max() < 5e-3


def test_an_actuator_fault_on_a_redundant_arm_switches_to_the_passive_law(tmp_path):
    """``panda-full-game`` with arm 1's joint 1 failing at 0.05 s (detected 20 ms later): the delivered torque there
    is exactly zero from the fault, the recovery law (that joint passive, eq. 11 generalised) commands zero there
    from the switch, the run finishes and ``summary.json`` records both instants."""
    from coopmanip.io.results import load_run

    out = tmp_path / "run"
    code, _, err = cli(["run", SCENARIO, "--out", out, "--no-figures", "-q", "--set", "simulation.duration=0.15",
                        "--set", "faults=[{time=0.05, arm=1, joint=1}]"])
    assert code == 0, err
    saved = load_run(out)
    fault, a = saved.summary["fault"], saved.arrays
    assert fault["fault_instant"] == pytest.approx(0.05) and fault["switch_instant"] == pytest.approx(0.07)
    k_f, k_s = round(0.05 / 1e-3), round(0.07 / 1e-3)
    assert np.all(a["tau_applied"][k_f:, 0] == 0.0) and np.any(a["tau_applied"][:k_f, 0] != 0.0)
    assert np.all(a["tau"][k_s:, 0] == 0.0)
    assert np.abs(a["x_o"] - a["x_o_des"])[:, :3].max() < 5e-3
