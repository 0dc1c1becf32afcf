"""The compiled closed loop against the numpy reference (an independent implementation).

Both engines integrate the same equations with the same RK4 steps and the same seeded
sensor noise, so they must agree to round-off: the tolerances (1e-10 relative to each
array's scale) allow for the different order of floating-point operations only.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.controllers.compiled import CompiledController
from coopmanip.controllers.cooperative import CooperativeController, Measurement, SqueezeLaw
from coopmanip.controllers.laws import ComputedTorqueLaw, GameTheoryLaw
from coopmanip.kernels.layout import IndexArrays, Recording
from coopmanip.kernels.loop import run_lanes, shared_disturbance
from coopmanip.kernels.pack import make_horizon, no_faults, no_recovery, pack_disturbances, pack_sensors, pack_systems
from coopmanip.model.system import joint_state
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.plant import Plant, WindowedSineDisturbance
from coopmanip.presets import paper_disturbance, paper_task
from coopmanip.simulation import SensorNoise, simulate
from coopmanip.synthesis.game import solve_game_theory
from coopmanip.task import QuinticTask

NOISE = SensorNoise(q=1e-4, dq=1e-3, h=1e-2)


def _game_law():
    """The paper's game-theory weights (§6.1)."""
    return GameTheoryLaw(solve_game_theory(gamma=4.0, Q1=np.eye(3), Q2=10 * np.eye(3), Q12=np.zeros((3, 3)), R=np.eye(3)))


def _ct_law():
    return ComputedTorqueLaw(np.full(3, 100.0), np.full(3, 20.0))


def _assert_same(a, b, what):
    scale = max(np.abs(b).max(), 1e-12)
    assert np.abs(a - b).max() <= 1e-10 * scale + 1e-15, f"{what}: engines differ by {np.abs(a - b).max():.3g}"


@pytest.mark.parametrize("under", [False, True], ids=["full", "under"])
@pytest.mark.parametrize("law", ["ct", "game"])
def test_compiled_equals_reference_uarm2(under, law):
    truth = uarm2_system(underactuated=under, viscous=(0.02,) * 3, coulomb=(0.03,) * 3)
    nominal = uarm2_system(underactuated=under)
    ctl = CooperativeController(nominal, paper_task(), _game_law() if law == "game" else _ct_law(),
                                SqueezeLaw(0.9, 0.0), 1e-3)
    plant = Plant(truth, disturbance=paper_disturbance())
    fast = simulate(plant, ctl, 0.1, sensors=NOISE, seed=7)
    ref = simulate(plant, ctl, 0.1, sensors=NOISE, seed=7, engine="reference")
    for key, value in ref.arrays().items():
        _assert_same(fast.arrays()[key], value, key)
    if under:
        assert np.all(fast.tau[:, 0] == 0.0), "passive joint must receive exactly zero torque"


@pytest.mark.parametrize("under", [False, True], ids=["full", "under"])
def test_compiled_equals_reference_with_substeps(under):
    """A stiffer Coulomb band (0.3 N m at v_s = 0.01 rad/s: λ_max ≈ 4000 s⁻¹) makes the plant's rule take
    several RK4 substeps per period: both engines take the same count ("auto", decided once by
    simulate) and agree to round-off."""
    from coopmanip.plant import choose_plant_step, task_poses

    truth = uarm2_system(underactuated=under, viscous=(0.05,) * 3, coulomb=(0.3,) * 3)
    ctl = CooperativeController(uarm2_system(underactuated=under), paper_task(), _game_law(), SqueezeLaw(0.9, 0.0),
                                1e-3)
    assert choose_plant_step(truth, 1e-3, task_poses(ctl.task, 0.05)).substeps == 3
    plant = Plant(truth, disturbance=paper_disturbance())
    fast = simulate(plant, ctl, 0.05, sensors=NOISE, seed=3)
    ref = simulate(plant, ctl, 0.05, sensors=NOISE, seed=3, engine="reference")
    for key, value in ref.arrays().items():
        _assert_same(fast.arrays()[key], value, key)
    one = simulate(Plant(truth, disturbance=paper_disturbance(), substeps=1), ctl, 0.05, sensors=NOISE, seed=3)
    assert np.abs(one.dq - fast.dq).max() > 1e-6  # the substeps reached the compiled plant


def test_compiled_equals_reference_three_arms(three_arm_under):
    """m = 3 with two passive joints: the kernels are generic in the number of arms."""
    from tests.conftest import THREE_ARM_POSE

    x0 = np.asarray(THREE_ARM_POSE)
    task = QuinticTask(tuple(x0), tuple(x0 + [0.01, -0.01, 0.05]), 1.0)
    ctl = CooperativeController(three_arm_under, task, _ct_law(), SqueezeLaw(0.9, 0.0), 1e-3)
    n_q = three_arm_under.n_q
    dist = WindowedSineDisturbance((0.01,) * n_q, tuple(np.linspace(5, 15, n_q)), center=0.05, width=0.1)
    plant = Plant(three_arm_under, disturbance=dist)
    fast = simulate(plant, ctl, 0.05, sensors=NOISE, seed=1)
    ref = simulate(plant, ctl, 0.05, sensors=NOISE, seed=1, engine="reference")
    for key, value in ref.arrays().items():
        _assert_same(fast.arrays()[key], value, key)


@pytest.mark.parametrize("under", [False, True], ids=["full", "under"])
@pytest.mark.slow
def test_compiled_controller_step_equals_reference(under):
    system = uarm2_system(underactuated=under)
    ctl = CooperativeController(system, paper_task(), _game_law(), SqueezeLaw(0.9, 0.0), 1e-3)
    q, dq = joint_state(system, [0.21, 0.36, 0.02], [0.01, 0.01, 0.05])
    meas = Measurement(1.3, q, dq, np.array([[0.1, 0.2, 0.01], [-0.05, 0.1, 0.0]]))
    integral = np.array([0.1, -0.2, 0.3])[: len(ctl.initial_integral())]
    a, b = ctl.step(meas, integral), CompiledController(ctl).step(meas, integral)
    for name in ("tau", "integral", "x_o", "dx_o", "lam"):
        _assert_same(getattr(b, name), getattr(a, name), name)


def test_blocks_equal_single_runs_bit_for_bit():
    """A campaign block (several plants, seeds and disturbances as lanes) records exactly the
    trajectories of the single runs of the same samples: lanes never interact and execute the
    same instructions, whatever the block size (here two RK4 substeps per period, in every lane)."""
    nominal = uarm2_system(underactuated=True)
    ctl = CooperativeController(nominal, paper_task(), _game_law(), SqueezeLaw(0.9, 0.0), 1e-3)
    truths = [uarm2_system(underactuated=True, viscous=(v,) * 3, coulomb=(c,) * 3)
              for v, c in [(0.0, 0.0), (0.02, 0.03), (0.05, 0.01)]]
    dists = [paper_disturbance(s) for s in (0.0, 1.0, 2.0)]
    seeds = [3, 4, 5]
    steps, dt = 200, 1e-3
    x0 = np.asarray(paper_task().reference(0.0)[0])
    hz = make_horizon(dt=dt, steps=steps, r_steps=steps, substeps=2, max_speed=50.0, rho_bound=np.ones(3),
                      rate_bound=np.ones(3), x0=x0, q0=joint_state(nominal, x0))
    B, N = len(truths), steps + 1
    rec = Recording(*(np.zeros((N, 3, B)) for _ in range(2)), *(np.zeros((N, 6, B)) for _ in range(7)),
                    np.zeros((N, 2, B)), np.zeros((N, 3, B)), np.zeros((N, 3, B)), np.zeros((N, 6, B)))
    out = IndexArrays(*(np.zeros(B) for _ in range(3)), np.zeros((3, B)), np.zeros((3, B)), np.zeros(B),
                      np.zeros(B, np.int64), np.zeros(B, np.int64))
    D = pack_disturbances(dists, 6)
    run_lanes(pack_systems(truths), pack_systems([nominal] * B), ctl.pack(), D, shared_disturbance(D),
              pack_sensors([[NOISE.q, NOISE.dq, NOISE.h]] * B, seeds), hz, B, out, rec, no_faults(B),
              no_recovery(ctl.pack()))
    assert np.all(out.status == 0)
    for b in range(B):
        traj = simulate(Plant(truths[b], disturbance=dists[b], substeps=2), ctl, steps * dt, sensors=NOISE,
                        seed=seeds[b])
        for name in ("x_o", "dx_o", "q", "dq", "tau", "tau_applied", "tau_d", "h_oS", "lam"):
            np.testing.assert_array_equal(getattr(rec, name)[..., b], getattr(traj, name), err_msg=name)
        np.testing.assert_array_equal(rec.h[..., b].reshape(N, 2, 3), traj.h)
        e = np.hstack([traj.dx_o - traj.dx_o_des, traj.x_o - traj.x_o_des])
        l2sq = np.trapezoid(np.sum(e**2, axis=1), traj.t)
        e_tau = np.abs(traj.tau[:-1]).sum() * dt
        e_hos = np.trapezoid(np.abs(traj.h_oS).sum(axis=1), traj.t)
        # the kernel accumulates the integrals step by step; numpy sums pairwise: round-off only
        np.testing.assert_allclose([out.l2_sq[b], out.e_tau[b], out.e_h_oS[b]], [l2sq, e_tau, e_hos], rtol=1e-12)


@pytest.fixture(scope="module")
def lpv_law():
    """The paper's quasi-LPV design (§6.1) for the nominal UArm II model, with P narrowed to ±0.08 m
    (the bundled scenarios' value: the paper's ±0.1 m reaches poses these arms cannot hold)."""
    from coopmanip.controllers.design import error_input_matrix, quasi_lpv_a
    from coopmanip.controllers.laws import LpvLaw
    from coopmanip.synthesis.lpv import LpvOptions, synthesize_lpv

    B = error_input_matrix()
    syn = synthesize_lpv(quasi_lpv_a(uarm2_system(), paper_task()), B1=B, B2=B, C1=np.eye(6), C2=np.zeros((3, 6)),
                         options=LpvOptions(rho_lower=(-0.08, -0.08, -np.radians(9)), rho_upper=(0.08, 0.08, np.radians(9))))
    return LpvLaw(syn)


@pytest.mark.parametrize("under", [False, True], ids=["full", "under"])
def test_compiled_lpv_equals_reference(under, lpv_law):
    truth = uarm2_system(underactuated=under, viscous=(0.02,) * 3, coulomb=(0.03,) * 3)
    ctl = CooperativeController(uarm2_system(underactuated=under), paper_task(), lpv_law, SqueezeLaw(0.9, 0.0), 1e-3)
    plant = Plant(truth, disturbance=paper_disturbance())
    fast = simulate(plant, ctl, 0.05, sensors=NOISE, seed=2)
    ref = simulate(plant, ctl, 0.05, sensors=NOISE, seed=2, engine="reference")
    for key, value in ref.arrays().items():
        _assert_same(fast.arrays()[key], value, key)
