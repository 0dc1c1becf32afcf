"""The real rig's additions (SPEC §6): friction compensation, actuator deadzone, encoders, sensor filters.

Oracles from theory: an exact friction estimate cancels the plant's friction to the zero-order
hold's first-order accuracy; passive joints get no compensation, exactly; the encoder's error is
at most half a count; each filter's response matches its discrete transfer function. Then the
compiled closed loop against the numpy reference with every option on, and campaign lanes
against single runs bit for bit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmanip.controllers.compensation import FrictionCompensation, compensation_torque
from coopmanip.controllers.compiled import CompiledController
from coopmanip.controllers.cooperative import CooperativeController, Measurement, SqueezeLaw
from coopmanip.controllers.laws import ComputedTorqueLaw, GameTheoryLaw
from coopmanip.experiments.indexes import performance_indexes
from coopmanip.kernels.layout import IndexArrays, Recording
from coopmanip.kernels.loop import run_lanes, shared_disturbance
from coopmanip.kernels.pack import make_horizon, no_faults, no_recovery, pack_disturbances, pack_sensors, pack_systems
from coopmanip.model.system import joint_state
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.plant import Plant, actuator_torque
from coopmanip.presets import paper_disturbance, paper_task
from coopmanip.simulation import (
    SensorModel,
    SensorNoise,
    low_pass_alpha,
    low_pass_response,
    measure,
    measured_arrays,
    quantize,
    simulate,
    velocity_response,
)
from coopmanip.synthesis.game import solve_game_theory

#: Every sensor option on: 4096-line quadrature encoders, 40 Hz velocity filter, 8 Hz wrench filter.
RIG_SENSORS = SensorModel(encoder_counts=16384, velocity_cutoff=40.0, wrench_cutoff=8.0)
NOISE = SensorNoise(q=1e-5, dq=1e-3, h=1e-2)


def _game_law():
    """The paper's game-theory weights (§6.1)."""
    return GameTheoryLaw(solve_game_theory(gamma=4.0, Q1=np.eye(3), Q2=10 * np.eye(3), Q12=np.zeros((3, 3)),
                                           R=np.eye(3)))


def _with_arms(system, **fields):
    return dataclasses.replace(system, arms=tuple(dataclasses.replace(a, **fields) for a in system.arms))


def _frictional_plant(under: bool, b: float, c: float):
    """The nominal model plus joint friction (b, c) at the active joints only: no other error."""
    nominal = uarm2_system(underactuated=under)
    passive = [a.passive for a in nominal.arms]
    arms = tuple(dataclasses.replace(a, viscous=tuple(0.0 if p else b for p in pas),
                                     coulomb=tuple(0.0 if p else c for p in pas))
                 for a, pas in zip(nominal.arms, passive))
    return nominal, dataclasses.replace(nominal, arms=arms)


# --- friction compensation ----------------------------------------------------------------------


@pytest.mark.parametrize("source", ["measured", "desired"])
@pytest.mark.parametrize("under", [False, True], ids=["full", "under"])
def test_exact_compensation_gives_the_frictionless_tracking(under, source):
    """With the plant's exact friction as the estimate and no other model error, the compensated run
    follows the frictionless one up to the zero-order hold: the compensation is computed at t_k and
    held while the friction changes along the period, an error of first order in dt (halving dt halves
    it). The uncompensated run is off by more than two orders of magnitude more."""
    b, c, T = 0.05, 0.04, 2.0
    nominal, truth = _frictional_plant(under, b, c)
    gaps = []
    for dt in (2e-3, 1e-3):
        plain = CooperativeController(nominal, paper_task(), _game_law(), SqueezeLaw(0.9, 0.0), dt)
        comp = dataclasses.replace(plain, compensation=FrictionCompensation.for_joints(
            6, viscous=b, coulomb=c, coulomb_velocity=truth.arms[0].coulomb_velocity, velocity=source))
        free = simulate(Plant(nominal), plain, T)
        gaps.append(np.abs(simulate(Plant(truth), comp, T).x_o - free.x_o).max())
        uncompensated = np.abs(simulate(Plant(truth), plain, T).x_o - free.x_o).max()
        assert gaps[-1] < 1e-2 * uncompensated
    assert gaps[0] / gaps[1] == pytest.approx(2.0, rel=0.1)  # first order in dt


def test_compensation_is_zero_at_passive_joints_exactly_and_the_formula_elsewhere():
    system = uarm2_system(underactuated=True)
    comp = FrictionCompensation.for_joints(6, viscous=0.03, coulomb=0.05, velocity="measured")
    plain = CooperativeController(system, paper_task(), _game_law(), SqueezeLaw(0.9, 0.0), 1e-3)
    ctl = dataclasses.replace(plain, compensation=comp)
    assert ctl.compensation.coulomb[0] == 0.0 and ctl.compensation.viscous[0] == 0.0  # joint 1 of arm 1
    q, dq = joint_state(system, [0.21, 0.36, 0.02], [0.01, 0.01, 0.05])
    meas = Measurement(1.3, q, dq, np.array([[0.1, 0.2, 0.01], [-0.05, 0.1, 0.0]]))
    integral = np.array([0.1, -0.2])
    for step in (ctl.step, CompiledController(ctl).step):
        tau = step(meas, integral).tau
        assert tau[0] == 0.0
        expected = 0.03 * dq + 0.05 * np.tanh(dq / 0.01)
        np.testing.assert_allclose((tau - plain.step(meas, integral).tau)[1:], expected[1:], rtol=1e-12, atol=1e-13)
    assert compensation_torque(comp, dq, system.passive)[0] == 0.0


def test_desired_velocity_compensation_uses_the_joint_rates_of_the_desired_object_velocity():
    """``w = B_q(q_m) ẋ_o^d``: at the desired state it is the desired joint velocity itself."""
    system = uarm2_system()
    task = paper_task()
    t = 2.0
    x_d, dx_d, _ = task.reference(t)
    q, dq_d = joint_state(system, x_d, dx_d)
    comp = FrictionCompensation.for_joints(6, viscous=0.02, coulomb=0.01, velocity="desired")
    plain = CooperativeController(system, task, _game_law(), None, 1e-3)
    ctl = dataclasses.replace(plain, compensation=comp)
    meas = Measurement(t, q, np.zeros(6), np.zeros((2, 3)))  # the measured velocity does not enter
    added = ctl.step(meas, np.zeros(0)).tau - plain.step(meas, np.zeros(0)).tau
    np.testing.assert_allclose(added, 0.02 * dq_d + 0.01 * np.tanh(dq_d / 0.01), rtol=1e-10)


# --- deadzone ----------------------------------------------------------------------------------


def test_actuator_deadzone():
    system = _with_arms(uarm2_system(), deadzone=(0.1, 0.0, 0.2))
    tau = np.array([0.05, -0.3, 0.5, -0.15, 0.0, -0.1])
    np.testing.assert_allclose(actuator_torque(system, tau), [0.0, -0.3, 0.3, -0.05, 0.0, 0.0], rtol=0, atol=1e-16)
    np.testing.assert_array_equal(actuator_torque(uarm2_system(), tau), tau)  # no deadzone: exactly τ
    with pytest.raises(ValueError, match="deadzone"):
        _with_arms(uarm2_system(), deadzone=(-0.1, 0.0, 0.0))


# --- sensors -----------------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(q=st.floats(-20.0, 20.0), counts=st.integers(16, 2**20))
def test_encoder_error_is_at_most_half_a_count(q, counts):
    step = SensorModel(encoder_counts=counts).encoder_step
    reading = float(quantize(q, step))
    assert abs(reading - q) <= 0.5 * step * (1 + 1e-12) + 1e-15
    assert abs(reading / step - round(reading / step)) < 1e-6  # a whole number of counts


def _steady_sine_response(signal, f, dt, n_periods=40):
    """Complex amplitude of the last ``n_periods`` periods of ``signal`` at frequency ``f`` (least squares)."""
    n = int(round(n_periods / (f * dt)))
    t = np.arange(signal.size)[-n:] * dt
    basis = np.stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)], axis=1)
    a, b = np.linalg.lstsq(basis, signal[-n:], rcond=None)[0]
    return a + 1j * b  # response to sin(2π f t): Im part is the in-phase cosine share


def _run_measure(model, dt, q, h):
    coefficients, state = model.coefficients(dt), None
    dq_out, h_out = [], []
    for k in range(q.size):
        _, dq_m, h_m, state = measure(coefficients, state, dt, np.array([q[k]]), np.array([0.0]), np.array([h[k]]))
        dq_out.append(dq_m[0])
        h_out.append(h_m[0])
    return np.array(dq_out), np.array(h_out)


def test_velocity_filter_matches_its_transfer_function():
    """DC gain 1 on the derivative (a ramp's slope is recovered), and the response to a sine equals
    ``(1 − z⁻¹)/dt · α/(1 − (1 − α) z⁻¹)`` at the test frequency."""
    dt, fc = 1e-3, 30.0
    model = SensorModel(velocity_cutoff=fc)
    alpha = low_pass_alpha(fc, dt)
    t = np.arange(4000) * dt
    dq, _ = _run_measure(model, dt, 0.7 * t, np.zeros_like(t))
    assert dq[-1] == pytest.approx(0.7, rel=1e-9)  # DC gain 1
    assert abs(velocity_response(alpha, 1e-4, dt) / (2j * np.pi * 1e-4) - 1) < 1e-5
    for f in (2.0, 30.0, 120.0):
        t = np.arange(int(60 / f / dt) + 2000) * dt
        dq, _ = _run_measure(model, dt, np.sin(2 * np.pi * f * t), np.zeros_like(t))
        c = _steady_sine_response(dq, f, dt)
        H = velocity_response(alpha, f, dt)  # sin → Im(H e^{jωt}) = |H| sin(ωt + ∠H)
        assert c == pytest.approx(H.real + 1j * H.imag, rel=1e-6)
    # at the cutoff the analogue filter's gain is 1/√2; the matched-pole discrete one is close at f ≪ 1/dt
    assert abs(low_pass_response(alpha, fc, dt)) == pytest.approx(1 / np.sqrt(2), rel=0.02)


def test_wrench_filter_matches_its_transfer_function():
    dt, fc = 1e-3, 5.0
    model = SensorModel(wrench_cutoff=fc)
    alpha = low_pass_alpha(fc, dt)
    t = np.arange(3000) * dt
    _, h = _run_measure(model, dt, np.zeros_like(t), np.full_like(t, 2.5))
    np.testing.assert_array_equal(h, 2.5)  # started at the first sample: a constant passes unchanged (DC gain 1)
    for f in (0.5, 5.0, 40.0):
        t = np.arange(int(60 / f / dt) + 3000) * dt
        _, h = _run_measure(model, dt, np.zeros_like(t), np.sin(2 * np.pi * f * t))
        H = low_pass_response(alpha, f, dt)
        assert _steady_sine_response(h, f, dt) == pytest.approx(H.real + 1j * H.imag, rel=1e-6)


def test_sensor_model_refuses_bad_values():
    with pytest.raises(ValueError, match="encoder_counts"):
        SensorModel(encoder_counts=-1)
    with pytest.raises(ValueError, match="wrench_cutoff"):
        SensorModel(wrench_cutoff=0.0)


# --- compiled = reference with every option on ---------------------------------------------------


def _assert_same(a, b, what):
    scale = max(np.abs(b).max(), 1e-12)
    assert np.abs(a - b).max() <= 1e-10 * scale + 1e-15, f"{what}: engines differ by {np.abs(a - b).max():.3g}"


def _rig(under: bool, source: str, law):
    truth = _with_arms(uarm2_system(underactuated=under, viscous=(0.04,) * 3, coulomb=(0.05,) * 3),
                       deadzone=(0.01, 0.02, 0.005))
    comp = FrictionCompensation.for_joints(6, viscous=0.03, coulomb=0.04, velocity=source)
    ctl = CooperativeController(uarm2_system(underactuated=under), paper_task(), law, SqueezeLaw(0.9, 0.0), 1e-3,
                                compensation=comp)
    return Plant(truth, disturbance=paper_disturbance()), ctl


@pytest.mark.parametrize("source", ["desired", "measured"])
@pytest.mark.parametrize("under", [False, True], ids=["full", "under"])
def test_compiled_equals_reference_with_every_option_on(under, source):
    plant, ctl = _rig(under, source, _game_law())
    fast = simulate(plant, ctl, 0.1, sensors=NOISE, sensor_model=RIG_SENSORS, seed=7)
    ref = simulate(plant, ctl, 0.1, sensors=NOISE, sensor_model=RIG_SENSORS, seed=7, engine="reference")
    assert set(ref.arrays()) == set(fast.arrays()) >= {"x_o_meas", "dx_o_meas", "h_oS_meas"}
    for key, value in ref.arrays().items():
        _assert_same(fast.arrays()[key], value, key)
    if under:
        assert np.all(fast.tau[:, 0] == 0.0) and np.all(ref.tau[:, 0] == 0.0)
    # the encoders quantise what the controller sees: its pose estimate is off the plant's by about a count
    assert 0 < np.abs(fast.x_o_meas - fast.x_o).max() < 0.01


def test_blocks_equal_single_runs_bit_for_bit_with_the_rig():
    """Campaign lanes with sensor models, deadzones and compensation: each lane records exactly its
    single run, and the measured indexes of the kernel are those of the recorded measured signals."""
    nominal = uarm2_system(underactuated=True)
    plant0, ctl = _rig(True, "desired", ComputedTorqueLaw(np.full(3, 100.0), np.full(3, 20.0)))
    truths = [plant0.system, _with_arms(plant0.system, deadzone=(0.0, 0.0, 0.0)), nominal]
    dists = [paper_disturbance(s) for s in (1.0, 0.5, 2.0)]
    models = [RIG_SENSORS, SensorModel(), SensorModel(encoder_counts=4096, velocity_cutoff=20.0)]
    seeds, steps, dt = [3, 4, 5], 150, 1e-3
    x0 = np.asarray(paper_task().reference(0.0)[0])
    B, N = len(truths), steps + 1
    D = pack_disturbances(dists, 6)
    sensors = pack_sensors([[NOISE.q, NOISE.dq, NOISE.h]] * B, seeds, [m.coefficients(dt) for m in models])
    for measured in (False, True):
        hz = make_horizon(dt=dt, steps=steps, r_steps=steps, substeps=1, max_speed=50.0, rho_bound=np.ones(3),
                          rate_bound=np.ones(3), x0=x0, q0=joint_state(nominal, x0), measured_indexes=measured)
        rec = Recording(*(np.zeros((N, 3, B)) for _ in range(2)), *(np.zeros((N, 6, B)) for _ in range(7)),
                        np.zeros((N, 2, B)), np.zeros((N, 3, B)), np.zeros((N, 3, B)), np.zeros((N, 6, B)))
        out = IndexArrays(*(np.zeros(B) for _ in range(3)), np.zeros((3, B)), np.zeros((3, B)), np.zeros(B),
                          np.zeros(B, np.int64), np.zeros(B, np.int64))
        run_lanes(pack_systems(truths), pack_systems([nominal] * B), ctl.pack(), D, shared_disturbance(D), sensors, hz,
                  B, out, rec, no_faults(B), no_recovery(ctl.pack()))
        assert np.all(out.status == 0)
        for b in range(B):
            traj = simulate(Plant(truths[b], disturbance=dists[b]), ctl, steps * dt, sensors=NOISE,
                            sensor_model=models[b], seed=seeds[b])
            for name, field in (("x_o", "x_o"), ("tau", "tau"), ("h_oS", "h_oS"), ("x_m", "x_o_meas"),
                                ("dx_m", "dx_o_meas"), ("h_oS_m", "h_oS_meas")):
                np.testing.assert_array_equal(getattr(rec, name)[..., b], getattr(traj, field), err_msg=name)
            arrays = measured_arrays(traj.arrays()) if measured else traj.arrays()
            ix = performance_indexes(arrays, t_r=steps * dt)
            e = np.hstack([arrays["dx_o"] - traj.dx_o_des, arrays["x_o"] - traj.x_o_des])
            l2sq = np.trapezoid(np.sum(e ** 2, axis=1), traj.t)
            # the kernel accumulates step by step, numpy sums pairwise: round-off only
            np.testing.assert_allclose([out.l2_sq[b], out.e_tau[b], out.e_h_oS[b]], [l2sq, ix.E_tau, ix.E_h_oS],
                                       rtol=1e-12)


# --- scenarios ---------------------------------------------------------------------------------


def test_scenario_rig_keys_and_their_errors():
    from coopmanip.experiments.build import build_experiment, plant_system
    from coopmanip.experiments.scenario import ScenarioError, load_scenario

    sc = load_scenario("uarm2-under-game", ["plant.passive_coulomb=0.002", "plant.passive_viscous=0.001",
                                            "plant.deadzone=[0.01, 0.0, 0.0, 0.02, 0.0, 0.0]",
                                            "compensation.velocity=measured", "sensors.encoder_counts=4096",
                                            "sensors.velocity_filter=50", "sensors.wrench_filter=5",
                                            "sensors.indexes_from=measured"])
    truth = plant_system(sc)
    assert truth.arms[0].coulomb[0] == 0.002 and truth.arms[0].viscous[0] == 0.001
    assert truth.arms[0].coulomb[1] == truth.arms[1].coulomb[0] == sc.plant.coulomb
    assert truth.arms[0].deadzone == (0.01, 0.0, 0.0) and truth.arms[1].deadzone == (0.02, 0.0, 0.0)
    ex = build_experiment(sc)
    assert ex.controller.compensation.velocity == "measured" and ex.controller.compensation.coulomb[0] == 0.0
    for bad, field in (("sensors.encoder_counts=8", "sensors.encoder_counts"),
                       ("sensors.wrench_filter=900", "sensors.wrench_filter"),
                       ("sensors.indexes_from=lab", "sensors.indexes_from"),
                       ("compensation.velocity=actual", "compensation.velocity"),
                       ("compensation.coulomb=[0.1, 0.2]", "compensation.coulomb"),
                       ("plant.passive_coulomb=-1", "plant.passive_coulomb"),
                       ("plant.deadzone=-0.1", "plant.deadzone")):
        with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
            load_scenario("uarm2-under-game", [bad])
    with pytest.raises(ScenarioError, match="allowed keys"):
        load_scenario("uarm2-under-game", ["compensation.level=0.1"])


def test_measured_indexes_of_a_run_with_ideal_sensors_are_close_to_the_plants():
    from coopmanip.experiments.run import run_scenario
    from coopmanip.experiments.scenario import load_scenario

    plant = run_scenario(load_scenario("uarm2-full-game", ["simulation.duration=1.0"])).indexes
    lab = run_scenario(load_scenario("uarm2-full-game", ["simulation.duration=1.0",
                                                         "sensors.indexes_from=measured"])).indexes
    assert lab.E_tau == plant.E_tau  # the commanded torque either way
    assert lab.L2_x == pytest.approx(plant.L2_x, rel=1e-6)  # ideal encoders: the same object state
    assert lab.E_h_oS == pytest.approx(plant.E_h_oS, rel=0.02)  # the wrench under the previous torque


def test_campaign_rows_replay_with_the_sensor_model_and_measured_indexes(tmp_path):
    """A campaign of a scenario with encoders, filters and measured indexes: each row is its sample's
    single run (the same sensor model), its indexes computed from the measured signals."""
    import pyarrow.parquet as pq

    from coopmanip.campaign.runner import campaign_inputs, run_campaign, sample_case
    from coopmanip.campaign.uncertainty import DEFAULT_UNCERTAINTY, parse_uncertainty
    from coopmanip.experiments.scenario import load_scenario

    sc = load_scenario("uarm2-under-game", ["simulation.duration=0.2", "sensors.encoder_counts=16384",
                                            "sensors.velocity_filter=40", "sensors.wrench_filter=8",
                                            "sensors.indexes_from=measured"])
    inputs = campaign_inputs(sc)
    assert inputs.measured_indexes and inputs.sensor_model == RIG_SENSORS
    spec = parse_uncertainty(DEFAULT_UNCERTAINTY)
    result = run_campaign(inputs, spec, samples=3, seed=5, out_dir=tmp_path / "c", chunk_size=3, scheduler="inline")
    rows = pq.read_table(result.results).to_pylist()
    for i in (0, 2):
        case = sample_case(inputs, spec, 5, i)
        traj = simulate(case.plant, inputs.controller, inputs.duration, sensors=case.sensors,
                        sensor_model=case.sensor_model, seed=case.noise_seed)
        ix = performance_indexes(measured_arrays(traj.arrays()), t_r=inputs.t_r)
        for name in ("L2_x", "E_tau", "E_h_oS"):
            assert rows[i][name] == pytest.approx(getattr(ix, name), rel=1e-12), name
