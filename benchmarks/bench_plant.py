"""Cost of one closed-loop run: exact plant + a model-based controller, 5 s at 1 ms.

Prints µs per control step for the compiled engine (the default) beside the numpy
reference engine (the baseline, timed on a shorter horizon), the share of a step
spent in the plant, the scaling with the number of arms, and the cost of the plant's
step rule: bundled scenarios at one RK4 substep per control period (the plant before
the rule) against the substeps the rule chooses ("auto"), interleaved in the same run.

    python benchmarks/bench_plant.py                # everything
    python benchmarks/bench_plant.py plant-step     # the plant-step table only
"""

from __future__ import annotations

import time

import numpy as np
from common import machine, ring_system
from numba import njit

from coopmanip.controllers.compiled import CompiledController
from coopmanip.controllers.cooperative import CooperativeController, Measurement, SqueezeLaw
from coopmanip.controllers.laws import ComputedTorqueLaw
from coopmanip.kernels.control import control, control_work
from coopmanip.kernels.pack import pack_systems
from coopmanip.model.system import joint_state
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.plant import Plant, WindowedSineDisturbance
from coopmanip.presets import paper_disturbance, paper_task
from coopmanip.simulation import simulate
from coopmanip.task import QuinticTask

DT = 1e-3


def controller_for(system, task):
    return CooperativeController(system, task, ComputedTorqueLaw(np.full(3, 100.0), np.full(3, 20.0)),
                                 SqueezeLaw(0.9, 0.0), DT)


def time_run(plant, ctl, duration, engine, repeat=3):
    simulate(plant, ctl, min(duration, 0.01), engine=engine)  # compile / warm up
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate(plant, ctl, duration, engine=engine)
        best = min(best, time.perf_counter() - t0)
    return best


@njit(cache=True, error_model="numpy")
def _repeat_control(S, ctrl, q, dq, h, n):
    m = S.base.shape[0]
    K = control_work(m, 1, ctrl)
    nc = max(ctrl.controlled.shape[0], 1)
    tau, lam, integral, bad = np.zeros((3 * m, 1)), np.zeros((nc, 1)), np.zeros((nc, 1)), np.zeros(1)
    for _ in range(n):
        control(S, ctrl, K, 1.0, q, dq, h, integral, tau, lam, bad)
    return tau


def controller_cost(ctl, x_o, n=20000):
    """µs per controller step inside compiled code (the controller's share of a closed-loop step)."""
    q, dq = joint_state(ctl.system, x_o, np.array([0.01, 0.01, 0.02]))
    args = (pack_systems([ctl.system]), ctl.pack(), q.reshape(-1, 1).copy(), dq.reshape(-1, 1).copy(),
            np.zeros((ctl.system.n_q, 1)))
    _repeat_control(*args, 10)
    t0 = time.perf_counter()
    _repeat_control(*args, n)
    return (time.perf_counter() - t0) / n * 1e6


def python_call_cost(ctl, x_o, n=20000):
    """µs per step of :class:`CompiledController` called from Python (a 1 kHz loop's budget is 1000 µs)."""
    q, dq = joint_state(ctl.system, x_o, np.array([0.01, 0.01, 0.02]))
    meas = Measurement(1.0, q, dq, np.zeros((ctl.system.m, 3)))
    cc = CompiledController(ctl)
    integral = cc.initial_integral()
    cc.step(meas, integral)
    t0 = time.perf_counter()
    for _ in range(n):
        cc.step(meas, integral)
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    print(machine())
    print("\nUArm II, paper task, 5 s at 1 ms (5000 control steps), computed torque + squeeze control")
    print(f"{'configuration':<16}{'engine':<11}{'run (s)':>9}{'µs/step':>10}")
    for under in (False, True):
        nominal = uarm2_system(underactuated=under)
        truth = uarm2_system(underactuated=under, viscous=(0.02,) * 3, coulomb=(0.03,) * 3)
        plant, ctl = Plant(truth, disturbance=paper_disturbance()), controller_for(nominal, paper_task())
        name = "underactuated" if under else "fully actuated"
        fast = time_run(plant, ctl, 5.0, "compiled")
        ref = time_run(plant, ctl, 0.2, "reference", repeat=1)
        print(f"{name:<16}{'compiled':<11}{fast:>9.3f}{fast / 5000 * 1e6:>10.1f}")
        print(f"{'':<16}{'reference':<11}{ref * 25:>9.1f}{ref / 200 * 1e6:>10.1f}   (timed over 0.2 s, ×25)")
    print("\nScaling with the number of arms (compiled, 1 s at 1 ms; plant share = 1 − controller/step)")
    print(f"{'arms':>5}{'µs/step':>10}{'controller µs':>15}{'plant share':>13}{'from Python µs':>16}")
    for m in (2, 3, 4, 6):
        system, x0 = ring_system(m)
        task = QuinticTask(tuple(x0), tuple(x0 + [0.01, 0.01, 0.02]), 1.0)
        nq = system.n_q
        dist = WindowedSineDisturbance((0.01,) * nq, tuple(np.linspace(4, 6, nq) * np.pi), center=0.5, width=0.2)
        plant, ctl = Plant(system, disturbance=dist), controller_for(system, task)
        per_step = time_run(plant, ctl, 1.0, "compiled") / 1000 * 1e6
        c_us = controller_cost(ctl, x0)
        py_us = python_call_cost(ctl, x0)
        print(f"{m:>5}{per_step:>10.1f}{c_us:>15.1f}{max(0.0, 1 - c_us / per_step):>13.0%}{py_us:>16.1f}")
    fault_table()
    controller_table()


def fault_table() -> None:
    """Cost of an actuator fault per control step (SPEC §7): the same 5 s run without a fault, with one
    at 2.5 s and a switch 20 ms later, and with one the controller never detects, interleaved."""
    from coopmanip.controllers.faults import ControllerSwitch, recovery_controller
    from coopmanip.plant import ActuatorFault

    nominal = uarm2_system()
    truth = uarm2_system(viscous=(0.02,) * 3, coulomb=(0.03,) * 3)
    ctl = controller_for(nominal, paper_task())
    after = recovery_controller(ctl, 0)
    cases = {
        "no fault": (Plant(truth, disturbance=paper_disturbance()), None),
        "fault, switch": (Plant(truth, disturbance=paper_disturbance(), fault=ActuatorFault(0, 2.5)),
                          ControllerSwitch(after, 2.52)),
        "fault, no switch": (Plant(truth, disturbance=paper_disturbance(), fault=ActuatorFault(0, 2.5)),
                             ControllerSwitch(after, np.inf)),
    }
    for plant, switch in cases.values():
        simulate(plant, ctl, 0.01, switch=switch)
    best = {name: np.inf for name in cases}
    for _ in range(5):  # interleaved: the machine's load affects every case alike
        for name, (plant, switch) in cases.items():
            t0 = time.perf_counter()
            simulate(plant, ctl, 5.0, switch=switch)
            best[name] = min(best[name], time.perf_counter() - t0)
    print("\nActuator fault (arm 1 joint 1 at 2.5 s), UArm II, 5 s at 1 ms, computed torque + squeeze (best of 5)")
    for name, t in best.items():
        print(f"{name:<18}{t / 5000 * 1e6:>8.2f} µs/step   ×{t / best['no fault']:.3f}")


def controller_table() -> None:
    """Controller step (sensors in, torques out) for each law of the paper, both configurations."""
    from coopmanip.controllers.design import error_input_matrix, quasi_lpv_a
    from coopmanip.controllers.laws import GameTheoryLaw, LpvLaw
    from coopmanip.synthesis.game import solve_game_theory
    from coopmanip.synthesis.lpv import LpvOptions, synthesize_lpv

    B = error_input_matrix()
    rho = (0.08, 0.08, np.radians(9.0))
    laws = {
        "computed torque": ComputedTorqueLaw(np.full(3, 100.0), np.full(3, 20.0)),
        "game theory": GameTheoryLaw(solve_game_theory(gamma=4.0, Q1=np.eye(3), Q2=10 * np.eye(3),
                                                       Q12=np.zeros((3, 3)), R=np.eye(3))),
        "quasi-LPV": LpvLaw(synthesize_lpv(quasi_lpv_a(uarm2_system(), paper_task()), B1=B, B2=B, C1=np.eye(6),
                                           C2=np.zeros((3, 6)), options=LpvOptions(rho_lower=tuple(-np.array(rho)),
                                                                                   rho_upper=rho))),
    }
    print("\nController step, UArm II, squeeze control on (target: < 50 µs from Python)")
    print(f"{'law':<17}{'configuration':<16}{'compiled µs':>12}{'from Python µs':>16}{'numpy µs':>10}")
    x0 = np.array([0.21, 0.36, 0.01])
    for name, law in laws.items():
        for under in (False, True):
            ctl = CooperativeController(uarm2_system(underactuated=under), paper_task(), law, SqueezeLaw(0.9, 0.0), DT)
            q, dq = joint_state(ctl.system, x0, np.array([0.01, 0.01, 0.02]))
            meas = Measurement(1.0, q, dq, np.zeros((2, 3)))
            integral = ctl.initial_integral()
            t0 = time.perf_counter()
            for _ in range(100):
                ctl.step(meas, integral)
            numpy_us = (time.perf_counter() - t0) / 100 * 1e6
            print(f"{name:<17}{'underactuated' if under else 'fully actuated':<16}{controller_cost(ctl, x0):>12.1f}"
                  f"{python_call_cost(ctl, x0):>16.1f}{numpy_us:>10.0f}")


def plant_step_table(repeat: int = 3) -> None:
    """µs per control step of bundled scenarios at 1 substep and at the rule's ("auto"), best of ``repeat``
    interleaved runs (the machine's load affects both alike); the spatial case over 1 s of its task."""
    import dataclasses

    from coopmanip.experiments.build import build_experiment
    from coopmanip.experiments.scenario import load_scenario

    print("\nPlant step rule: µs per control step at 1 RK4 substep (before) and at the rule's (auto), best of "
          f"{repeat} interleaved")
    print(f"{'scenario':<18}{'engine':<11}{'run (s)':>8}{'λ_max (1/s)':>13}{'substeps':>9}{'before µs':>11}"
          f"{'auto µs':>10}{'ratio':>7}")
    for name, duration in (("uarm2-full-game", 5.0), ("uarm2-under-game", 5.0), ("ur5e-full-game", 1.0)):
        experiment = build_experiment(load_scenario(name, [f"simulation.duration={duration}"]))
        step, steps = experiment.plant_step, round(duration / experiment.controller.dt)
        plants = {"before": dataclasses.replace(experiment.plant, substeps=1), "auto": experiment.plant}
        for plant in plants.values():  # compile / warm up
            simulate(plant, experiment.controller, 0.01, engine=experiment.engine)
        best = {k: np.inf for k in plants}
        for _ in range(repeat):
            for k, plant in plants.items():
                t0 = time.perf_counter()
                simulate(plant, experiment.controller, duration, engine=experiment.engine)
                best[k] = min(best[k], time.perf_counter() - t0)
        us = {k: v / steps * 1e6 for k, v in best.items()}
        print(f"{name:<18}{experiment.engine:<11}{duration:>8.1f}{step.stiffness:>13.0f}{step.substeps:>9}"
              f"{us['before']:>11.1f}{us['auto']:>10.1f}{us['auto'] / us['before']:>7.2f}")


if __name__ == "__main__":
    import sys

    if sys.argv[1:] == ["plant-step"]:
        print(machine())
        plant_step_table()
    else:
        main()
        plant_step_table()
