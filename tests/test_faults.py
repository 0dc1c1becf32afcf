"""Actuator failure during a run (SPEC §7): oracles from theory on the UArm II pair.

* From t_f the failed joint delivers exactly zero torque; from the switch the recovery law
  commands exactly zero there (eq. 11 with the new passive set).
* In the nominal plant without disturbance and with zero detection delay, the object moves
  as without the fault: position control gives ẍ_c exactly for any passive set the theory
  allows (eq. 11 yields the same motion force), and the squeeze torques move nothing.
* With a detection delay the transient grows with the delay.
* Replaying the delivered torques ``tau_applied`` through the plant alone gives the run back.
* The compiled engine equals the numpy reference with a fault and a switch.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw
from coopmanip.controllers.faults import ControllerSwitch, carry_map, recovery_controller, with_passive_joint
from coopmanip.controllers.laws import GameTheoryLaw
from coopmanip.model.system import SystemError_
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.plant import ActuatorFault, Plant
from coopmanip.presets import paper_disturbance, paper_task
from coopmanip.simulation import SensorNoise, simulate
from coopmanip.synthesis.game import solve_game_theory

DT = 1e-3
T_F = 0.1  # s: fault time of the short runs below (a control instant)


def _controller(system=None):
    """The paper's game-theory law (§6.1) with squeeze control, fully actuated UArm II."""
    sol = solve_game_theory(gamma=4.0, Q1=np.eye(3), Q2=10 * np.eye(3), Q12=np.zeros((3, 3)), R=np.eye(3))
    return CooperativeController(system or uarm2_system(), paper_task(), GameTheoryLaw(sol), SqueezeLaw(0.9, 0.0), DT)


def _fault_run(delay, *, truth=None, disturbance=None, duration=0.3, engine="compiled", switch=True,
               sensors=SensorNoise(), joint=0):
    ctl = _controller()
    plant = Plant(truth or uarm2_system(), disturbance=disturbance, fault=ActuatorFault(joint, T_F))
    sw = ControllerSwitch(recovery_controller(ctl, joint), T_F + delay if switch else np.inf)
    return simulate(plant, ctl, duration, switch=sw, engine=engine, sensors=sensors, seed=5)


def test_the_failed_joint_delivers_nothing_and_the_recovery_law_commands_nothing():
    traj = _fault_run(0.02, truth=uarm2_system(viscous=(0.02,) * 3, coulomb=(0.03,) * 3),
                      disturbance=paper_disturbance())
    k_f, k_s = round(T_F / DT), round((T_F + 0.02) / DT)
    assert np.all(traj.tau_applied[k_f:, 0] == 0.0)  # exactly: the actuator is gone
    assert np.all(traj.tau[k_s:, 0] == 0.0)  # exactly: eq. (11) with joint 0 passive
    assert np.any(traj.tau[k_f:k_s, 0] != 0.0)  # before detection the old law still commands it
    assert np.array_equal(traj.tau_applied[:k_f], traj.tau[:k_f])  # no fault yet: delivered = commanded
    assert np.array_equal(traj.tau_applied[:, 1:], traj.tau[:, 1:])  # the other joints are untouched


def test_zero_delay_in_the_nominal_plant_leaves_the_object_motion_unchanged():
    """Nominal plant (no friction, no parameter error), no disturbance, detection at t_f: the motion
    force of eq. (11) moves the object exactly as eq. (6) did. Tolerance: the integration of the
    same accelerations with different squeeze torques differs by round-off of the constrained
    solve (≈ 1e-13 m per step; 1e-10 m over 300 steps leaves a wide margin while any modelling
    error in the switch shows at 1e-6 m or more)."""
    faulty = _fault_run(0.0)
    ctl = _controller()
    clean = simulate(Plant(uarm2_system()), ctl, 0.3)
    assert np.abs(faulty.x_o - clean.x_o).max() < 1e-10
    assert np.abs(faulty.dx_o - clean.dx_o).max() < 1e-9
    assert not np.allclose(faulty.tau, clean.tau)  # the torques did change: joint 0 is passive


def test_the_transient_grows_with_the_detection_delay():
    """Peak pose error after t_f with the paper's disturbance and friction: longer blind intervals,
    larger peaks (the old law's torque at the dead joint is lost meanwhile)."""
    truth = uarm2_system(viscous=(0.02,) * 3, coulomb=(0.03,) * 3)
    k_f = round(T_F / DT)
    peaks = []
    for delay in (0.0, 0.02, 0.05, 0.1):
        traj = _fault_run(delay, truth=truth, disturbance=paper_disturbance(), duration=0.4)
        peaks.append(np.abs(traj.x_o[k_f:] - traj.x_o_des[k_f:]).max())
    assert all(a < b for a, b in zip(peaks, peaks[1:])), peaks


@pytest.mark.slow
def test_replaying_the_delivered_torques_through_the_plant_gives_the_run_back():
    """The plant alone, driven by the recorded ``tau_applied`` (held per period), retraces the
    object's path: the record is what the actuators did. Both integrate the same RK4 steps
    of the same equations (1e-12 m: round-off of the two engines' operation order)."""
    truth = uarm2_system(viscous=(0.02,) * 3, coulomb=(0.03,) * 3)
    traj = _fault_run(0.02, truth=truth, disturbance=paper_disturbance(), duration=0.2, engine="reference")
    plant = Plant(truth, disturbance=paper_disturbance())
    state = plant.initial_state(traj.x_o[0])
    for k in range(traj.t.size - 1):
        state = plant.step(state, traj.tau_applied[k], DT)
        assert np.abs(state.x_o - traj.x_o[k + 1]).max() < 1e-12
    assert np.all(traj.tau_applied[round(T_F / DT):, 0] == 0.0)


@pytest.mark.slow
def test_compiled_equals_reference_with_a_fault_and_a_switch():
    kw = dict(truth=uarm2_system(viscous=(0.02,) * 3, coulomb=(0.03,) * 3), disturbance=paper_disturbance(),
              duration=0.2, sensors=SensorNoise(q=1e-4, dq=1e-3, h=1e-2))
    fast, ref = _fault_run(0.03, **kw), _fault_run(0.03, engine="reference", **kw)
    for key, value in ref.arrays().items():
        scale = max(np.abs(value).max(), 1e-12)
        # 1e-10 of the scale: operation order only (tests/test_kernels.py)
        assert np.abs(fast.arrays()[key] - value).max() <= 1e-10 * scale + 1e-15, key


def test_compiled_equals_reference_with_a_fault_and_the_rig():
    """A switch with friction compensation, a deadzone, encoders, filtered velocity and a wrench filter: the
    compiled loop (whose measured object state comes from the recovery law's work once every lane has
    switched) records the reference engine's signals, the measured ones included, and the failed joint's
    compensation stops at the switch."""
    import dataclasses

    from coopmanip.controllers.compensation import FrictionCompensation
    from coopmanip.simulation import SensorModel

    truth = uarm2_system(viscous=(0.05,) * 3, coulomb=(0.05,) * 3)
    truth = dataclasses.replace(truth, arms=tuple(dataclasses.replace(a, deadzone=(0.01, 0.0, 0.005))
                                                  for a in truth.arms))
    comp = FrictionCompensation.for_joints(6, viscous=0.03, coulomb=0.03, coulomb_velocity=0.01, velocity="measured")
    ctl = dataclasses.replace(_controller(), compensation=comp)
    after = recovery_controller(ctl, 0)
    assert after.compensation.coulomb[0] == 0.0 and after.compensation.coulomb[1] == 0.03
    plant = Plant(truth, disturbance=paper_disturbance(), fault=ActuatorFault(0, T_F))
    sw = ControllerSwitch(after, T_F + 0.02)
    model = SensorModel(encoder_counts=16384, velocity_cutoff=50.0, wrench_cutoff=20.0)
    runs = [simulate(plant, ctl, 0.2, switch=sw, engine=e, sensors=SensorNoise(h=1e-2), sensor_model=model, seed=5)
            for e in ("compiled", "reference")]
    fast, ref = (r.arrays() for r in runs)
    assert {"x_o_meas", "dx_o_meas", "h_oS_meas"} <= set(fast)
    for key, value in ref.items():
        scale = max(np.abs(value).max(), 1e-12)
        assert np.abs(fast[key] - value).max() <= 1e-10 * scale + 1e-15, key
    k_s = round((T_F + 0.02) / DT)
    assert np.all(ref["tau"][k_s:, 0] == 0.0) and np.all(ref["tau_applied"][round(T_F / DT):, 0] == 0.0)


def test_a_controller_that_never_switches_keeps_commanding_the_dead_joint():
    traj = _fault_run(0.0, switch=False, truth=uarm2_system(viscous=(0.02,) * 3, coulomb=(0.03,) * 3),
                      disturbance=paper_disturbance())
    k_f = round(T_F / DT)
    assert np.any(traj.tau[k_f:, 0] != 0.0) and np.all(traj.tau_applied[k_f:, 0] == 0.0)


def test_the_recovery_law_and_the_carried_integral():
    ctl = _controller()
    after = recovery_controller(ctl, 0)
    assert after.system.passive[0] and not ctl.system.passive[0]
    assert set(after.controlled) < set(ctl.controlled)  # n_e = 3 − 1 components stay controlled
    carry = carry_map(ctl, after)
    integral = np.array([0.1, -0.2, 0.3])
    np.testing.assert_array_equal(ControllerSwitch(after, 0.0).carry(ctl, integral), integral[carry])


@pytest.mark.parametrize("joints, words", [
    ((0,), "already passive"),
    ((7,), "joints 0 … 5"),
])
def test_impossible_fault_sets_are_refused(joints, words):
    system = uarm2_system(underactuated=True)
    with pytest.raises(SystemError_, match=words):
        for j in joints:
            system = with_passive_joint(system, j)


def test_too_few_active_joints_are_refused():
    """Three passive joints leave n_a = 3 = n: position control still works but no squeeze component
    can be controlled; four would leave n_a < n (paper §2.3)."""
    ctl = _controller(uarm2_system(underactuated=True))
    with pytest.raises(SystemError_, match="n_e = 0"):
        recovery_controller(recovery_controller(ctl, 3), 1)
    system = with_passive_joint(with_passive_joint(uarm2_system(underactuated=True), 3), 1)
    with pytest.raises(SystemError_, match="n_a"):
        with_passive_joint(system, 4)


# --- campaigns over faults ---------------------------------------------------------------------


def test_campaign_lanes_over_faults_equal_their_single_runs(tmp_path):
    """A campaign drawing the failing joint and the detection delay: lanes of one block switch at
    different steps (the old and the new law both run meanwhile), yet each row equals the single
    run of its sample (indexes recomputed from the trajectory: summation order only, 1e-12)."""
    import pyarrow.parquet as pq

    from coopmanip.campaign import campaign_inputs, parse_uncertainty, run_campaign, sample_case
    from coopmanip.experiments.indexes import performance_indexes
    from coopmanip.experiments.scenario import load_scenario

    sc = load_scenario("uarm2-fault-game", ["simulation.duration=0.3",
                                             "faults=[{time=0.1, arm=1, joint=1, detection_delay=0.02}]"])
    inputs = campaign_inputs(sc)
    spec = parse_uncertainty({"fault_delay": {"dist": "uniform", "low": 0.0, "high": 0.1},
                              "fault_joint": {"dist": "uniform", "low": 1, "high": 7},
                              "link_mass": {"dist": "uniform", "low": 0.9, "high": 1.1}})
    result = run_campaign(inputs, spec, samples=40, seed=3, out_dir=tmp_path / "c", chunk_size=40, report=False)
    rows = pq.read_table(result.results).to_pylist()
    joints = {int(r["fault_joint"]) for r in rows}
    assert len(joints) > 3 and all(r["status"] == 0 for r in rows)
    for i in (0, 5, 17, 33):
        case = sample_case(inputs, spec, 3, i)
        assert case.plant.fault.joint == int(rows[i]["fault_joint"]) - 1
        traj = simulate(case.plant, inputs.controller, inputs.duration, sensors=case.sensors, seed=case.noise_seed,
                        switch=case.switch)
        ix = performance_indexes(traj.arrays(), t_r=inputs.t_r)
        for name in ("L2_x", "E_tau", "E_h_oS"):
            assert rows[i][name] == pytest.approx(getattr(ix, name), rel=1e-12), (i, name)


def test_fault_draws_need_a_fault_and_an_admissible_joint():
    from coopmanip.campaign import CampaignError, campaign_inputs, parse_uncertainty
    from coopmanip.campaign.runner import chunk_job
    from coopmanip.experiments.scenario import load_scenario

    spec = parse_uncertainty({"fault_delay": {"dist": "uniform", "low": 0.0, "high": 0.1}})
    with pytest.raises(CampaignError, match=r"uncertainty.fault_delay: the scenario has no \[\[faults\]\] table"):
        chunk_job(campaign_inputs(load_scenario("uarm2-full-game", ["simulation.duration=0.1"])), spec, 0)
    under = load_scenario("uarm2-fault-game", ["simulation.duration=0.1", "system.underactuated=true",
                                               "faults=[{time=0.05, arm=2, joint=1}]"])
    spec = parse_uncertainty({"fault_joint": {"dist": "uniform", "low": 1, "high": 7}})
    with pytest.raises(CampaignError, match="uncertainty.fault_joint: joint 1 may be drawn, but .*already passive"):
        chunk_job(campaign_inputs(under), spec, 0)


def test_bundled_fault_scenarios_refuse_an_impossible_fault():
    from coopmanip.experiments.scenario import ScenarioError, load_scenario

    with pytest.raises(ScenarioError, match=r"faults\[0\]: joint 1 of arm 1 is already passive"):
        load_scenario("uarm2-fault-game", ["system.underactuated=true"])
    with pytest.raises(ScenarioError, match=r"faults\[0\].joint: 4, but arm 1 has 3 joints"):
        load_scenario("uarm2-fault-game", ["faults=[{time=1.0, arm=1, joint=4}]"])
