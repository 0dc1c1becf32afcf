"""Cost of the spatial path: two (and three) UR5e arms holding a 1.5 kg box, plant and controller.

Prints, beside the planar UArm II baseline measured in the same run: one arm evaluation
(Pinocchio, ``UrdfArm.terms``), one Newton inverse kinematics from a nearby seed, the numpy
oracle's chain evaluation (``chain_terms``) and constrained-dynamics solve
(``constrained_dynamics``), one RK4 step of the plant and one controller step (for URDF arms
both through ``coopmanip.model.spatial_chain``: Pinocchio per arm, the cooperative algebra
compiled; the numpy oracle for the planar arms), and a closed-loop run at 1 ms (squeeze law,
friction and parameter error in the plant; reference engine): game theory with the paper's
weights for the UArm II, computed torque (K_p = 100 s⁻², K_d = 20 s⁻¹, the hybrid baseline's
gains) for the UR5e pair, whose links are ~20× heavier than the UArm II's, so the paper's SI
weights leave them far too soft under gravity with a mass error (the box drifts by ≈ 7 cm/s).
The cost of a step does not depend on the law. Best of several repeats (the machines are
shared: compare ratios). The MuJoCo comparison is ``bench_spatial_mujoco.py``.

    python benchmarks/bench_spatial.py [--duration 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from common import machine

from coopmanip.controllers.cooperative import CooperativeController, Measurement, SqueezeLaw
from coopmanip.controllers.laws import ComputedTorqueLaw, GameTheoryLaw
from coopmanip.model.system import chain_terms, joint_state
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.model.ur5e import ur5e_box_system
from coopmanip.plant import Plant, constrained_dynamics
from coopmanip.presets import box_task, paper_task
from coopmanip.simulation import simulate
from coopmanip.synthesis.game import solve_game_theory

DT = 1e-3


def best_us(f, n=200, repeat=5) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def game(n):
    return GameTheoryLaw(solve_game_theory(gamma=4, Q1=np.eye(n), Q2=10 * np.eye(n), Q12=np.zeros((n, n)),
                                           R=np.eye(n)))


def costs(label, system, task):
    n, m = system.n, system.m
    x, v, _ = task.reference(task.duration / 2)
    q, dq = joint_state(system, x, v)
    arm, sl = system.arms[0], system.slices[0]
    target = system.obj.grasp_targets(x)[0]
    plant = Plant(system)
    state = plant.initial_state(x, v)
    ctl = CooperativeController(system, task, game(n), SqueezeLaw(0.9, 0.0), DT)
    meas = Measurement(task.duration / 2, q, dq, np.zeros((m, n)))
    integral = ctl.initial_integral()
    tau = np.zeros(system.n_q)
    rows = [
        ("arm terms (J, J̇, J̇q̇, M, C, g)", best_us(lambda: arm.terms(q[sl], dq[sl], system.gravity), 2000)),
        ("inverse kinematics, one arm", best_us(lambda: arm.inverse_kinematics(target, q_near=q[sl] + 1e-4), 500)),
        ("chain_terms (numpy oracle)", best_us(lambda: chain_terms(system, x, v, q, dq))),
        ("constrained_dynamics (numpy oracle)", best_us(lambda: constrained_dynamics(system, x, v, q, dq, tau))),
        ("plant RK4 step", best_us(lambda: plant.step(state, tau, DT), 50)),
        ("controller step", best_us(lambda: ctl.step(meas, integral), 50)),
    ]
    print(f"\n{label} (n = {n}, m = {m})")
    for name, us in rows:
        print(f"  {name:38s} {us:9.1f} µs")


def closed_loop(label, nominal, truth, task, duration, law):
    ctl = CooperativeController(nominal, task, law, SqueezeLaw(0.9, 0.0), DT)
    t0 = time.perf_counter()
    traj = simulate(Plant(truth), ctl, duration, engine="reference")
    wall = time.perf_counter() - t0
    steps = int(round(duration / DT))
    print(f"  {label}: {duration:g} s at 1 ms ({steps} steps): {wall:.2f} s wall, {wall / steps * 1e3:.2f} ms per "
          f"control step; max |x_o − x_o^d| = {np.abs(traj.x_o - traj.x_o_des).max():.3g}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="closed-loop run length, s (default 5)")
    args = parser.parse_args()
    print(machine())
    costs("planar baseline: two UArm II (analytic arms)", uarm2_system(underactuated=True), paper_task())
    costs("two UR5e arms and a 1.5 kg box (URDF arms, Pinocchio)", ur5e_box_system(2), box_task())
    costs("three UR5e arms and a 1.5 kg box", ur5e_box_system(3), box_task())
    print("\nclosed loop, reference engine, squeeze law on, plant with friction and parameter error")
    closed_loop("two UArm II, game theory", uarm2_system(), uarm2_system(viscous=(0.01,) * 3, coulomb=(0.01,) * 3),
                paper_task(), min(args.duration, 1.0), game(3))
    truth = ur5e_box_system(2, viscous=0.5, coulomb=0.3, mass_scale=1.1, inertia_scale=1.1, object_mass_scale=1.2)
    closed_loop("two UR5e + 1.5 kg box, computed torque", ur5e_box_system(2), truth, box_task(), args.duration,
                ComputedTorqueLaw(np.full(6, 100.0), np.full(6, 20.0)))


if __name__ == "__main__":
    main()
