"""The compiled spatial closed loop (:mod:`coopmanip.controllers.spatial_loop`) against the reference engine.

The reference engine steps the same equations from Python (the controller through
:meth:`~coopmanip.controllers.cooperative.CooperativeController.step`, Pinocchio for the arms'
C and J̇; the plant through :class:`~coopmanip.plant.Plant`), so every recorded signal of a run
must agree to round-off: the controller's torques come from solves with condition numbers of
10³–10⁴ (M̄, J_tip), so 1e-9 relative to each signal's scale is a thousand times the differences
seen (≈ 1e-12) and far below any modelling error (a wrong sign or a missing term is O(1)).
"""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw
from coopmanip.controllers.faults import ControllerSwitch, recovery_controller
from coopmanip.controllers.laws import ComputedTorqueLaw, GameTheoryLaw
from coopmanip.model.ur5e import ur5e_box_system
from coopmanip.plant import ActuatorFault, Plant, SimulationError, WindowedSineDisturbance
from coopmanip.presets import box_task
from coopmanip.simulation import SensorModel, SensorNoise, choose_engine, compiled_engine_refusal, simulate
from coopmanip.synthesis.game import solve_game_theory

SIGNALS = ("x_o", "dx_o", "q", "dq", "tau", "tau_applied", "tau_d", "h", "h_oS", "lam", "x_o_meas", "dx_o_meas",
           "h_oS_meas")


def assert_same_run(a, b, rtol=1e-9):
    for key in SIGNALS:
        x, y = getattr(a, key), getattr(b, key)
        assert x.shape == y.shape, key
        scale = max(np.abs(y).max(), 1e-300)
        assert np.abs(x - y).max() <= rtol * scale + 1e-15, (key, np.abs(x - y).max(), scale)


def both(plant, controller, duration, **kw):
    return (simulate(plant, controller, duration, engine="compiled", **kw),
            simulate(plant, controller, duration, engine="reference", **kw))


def disturbance(n_q, amplitude=2.0):
    return WindowedSineDisturbance(tuple(np.full(n_q, amplitude)), tuple(np.linspace(3.0, 9.0, n_q)),
                                   tuple(np.linspace(0.0, 1.0, n_q)), center=0.05, width=0.01)


def game_law(n=6):
    return GameTheoryLaw(solve_game_theory(gamma=4, Q1=100 * np.eye(n), Q2=400 * np.eye(n), Q12=np.zeros((n, n)),
                                           R=np.eye(n)))


@pytest.fixture(scope="module")
def two():
    return ur5e_box_system(2)


@pytest.fixture(scope="module")
def truth():
    """The plant's truth differs from the controller's model (heavier links and box, joint friction), so the loop works against an error."""
    return ur5e_box_system(2, viscous=0.5, coulomb=0.3, mass_scale=1.1, object_mass_scale=1.2)


def test_the_engine_rule_picks_the_compiled_loop_for_urdf_arms_and_refuses_a_callable_disturbance(two):
    ctl = CooperativeController(two, box_task(), ComputedTorqueLaw(np.full(6, 100.0), np.full(6, 20.0)), None,
                                dt=1e-3)
    assert compiled_engine_refusal(two, ctl) is None
    assert choose_engine(two, ctl, disturbance=disturbance(two.n_q)) == "compiled"
    refusal = compiled_engine_refusal(two, ctl, disturbance=lambda t: np.zeros(12))
    assert "WindowedSineDisturbance" in refusal
    with pytest.raises(ValueError, match=r"^engine='compiled': .*WindowedSineDisturbance"):
        simulate(Plant(two, disturbance=lambda t: np.zeros(12)), ctl, 0.01, engine="compiled")


@pytest.mark.parametrize("law", ["computed-torque", "game"])
def test_compiled_loop_is_the_reference_engine_with_squeeze_noise_filters_and_disturbance(two, truth, law):
    """Every recorded signal, 80 control steps under a disturbance, sensor noise, an encoder and both filters."""
    pos = ComputedTorqueLaw(np.full(6, 100.0), np.full(6, 20.0)) if law == "computed-torque" else game_law()
    ctl = CooperativeController(two, box_task(), pos, SqueezeLaw(0.9, np.resize([3.0, -2.0, 1.0], 6)), dt=1e-3)
    plant = Plant(truth, disturbance=disturbance(truth.n_q), substeps=2)
    kw = dict(sensors=SensorNoise(q=1e-5, dq=1e-3, h=0.05), seed=7,
              sensor_model=SensorModel(encoder_counts=2**20, velocity_cutoff=80.0, wrench_cutoff=40.0))
    a, b = both(plant, ctl, 0.08, **kw)
    assert_same_run(a, b)
    assert np.abs(a.lam).max() > 0.5  # the squeeze law acts (λ^d up to 3 N)
    assert np.abs(a.tau_d).max() > 0.1


def test_compiled_loop_with_a_passive_joint_and_three_arms():
    under = ur5e_box_system(2, passive=((0, 1),))
    ctl = CooperativeController(under, box_task(), game_law(), SqueezeLaw(0.9, 0.0), dt=1e-3)
    a, b = both(Plant(under), ctl, 0.05)
    assert_same_run(a, b)
    assert np.all(a.tau[:, 1] == 0.0)  # no torque at the passive joint
    three = ur5e_box_system(3)
    ctl3 = CooperativeController(three, box_task(), ComputedTorqueLaw(np.full(6, 100.0), np.full(6, 20.0)),
                                 SqueezeLaw(0.9, 0.0), dt=1e-3)
    assert_same_run(*both(Plant(three), ctl3, 0.03))


def test_compiled_loop_with_a_fault_and_its_switch(two, truth):
    """Arm 1's shoulder-lift actuator fails at 20 ms, the controller switches at 30 ms (the integral carried over).

    (A failed wrist joint makes this recovery law command ≈ 10⁴ N m, clipped at the 28–150 N m limits; there the
    two engines' round-off grows to ≈ 1e-9 of the command through the saturated loop, so that case says nothing
    about the equations.)"""
    ctl = CooperativeController(two, box_task(), game_law(), SqueezeLaw(0.9, 0.0), dt=1e-3)
    switch = ControllerSwitch(recovery_controller(ctl, 1), 0.03)
    plant = Plant(truth, fault=ActuatorFault(1, 0.02))
    a, b = both(plant, ctl, 0.06, switch=switch)
    assert_same_run(a, b)
    assert np.all(a.tau_applied[20:, 1] == 0.0) and np.any(a.tau_applied[:20, 1] != 0.0)
    assert np.all(a.tau[31:, 1] == 0.0)  # the recovery law commands nothing at the failed joint
    assert np.any(a.tau[21:30, 1] != 0.0)  # before the switch the original law still commands it


def test_compiled_loop_quasi_lpv_on_the_bundled_scenario():
    """The bundled quasi-LPV design (scheduled on x) through the experiment's build, both engines."""
    from coopmanip.experiments.build import build_experiment
    from coopmanip.experiments.scenario import load_scenario

    ex = build_experiment(load_scenario("ur5e-full-lpv"))
    assert ex.engine == "compiled"
    assert_same_run(*both(ex.plant, ex.controller, 0.05, switch=ex.switch))


@pytest.mark.parametrize("reach, duration", [(2.0, 0.2), (0.45, 1.0)])
def test_compiled_loop_stops_where_the_reference_engine_stops_with_its_message(two, reach, duration):
    """A task far too fast (the joints pass the divergence speed) or out of reach (an arm's inverse kinematics
    fails): both engines stop with the same error, naming the same time."""
    from coopmanip.task import QuinticTask

    start = box_task().x_start
    far = QuinticTask(start, (start[0] + reach, *start[1:]), duration)
    ctl = CooperativeController(two, far, ComputedTorqueLaw(np.full(6, 400.0), np.full(6, 40.0)), None, dt=1e-3)
    errors = []
    for engine in ("compiled", "reference"):
        with pytest.raises(SimulationError) as info:
            simulate(Plant(two, substeps=1), ctl, duration, engine=engine)
        errors.append(info.value)
    assert type(errors[0]) is type(errors[1])
    assert str(errors[0]) == str(errors[1])
    assert getattr(errors[0], "time", None) == getattr(errors[1], "time", None)
