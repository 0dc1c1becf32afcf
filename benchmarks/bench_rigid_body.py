"""Cost of one arm's terms, the plant's and the controller's: compiled kernels against Pinocchio from Python.

For the bundled UR5e (6 joints) and the Franka Panda of ``example-robot-data`` (7 joints), at
seeded random states, µs per evaluation of two sets of terms:

* the plant's, ``M, C q̇ + g, g, J, J̇ q̇``: :func:`coopmanip.model.rigid_body.arm_terms` against
  ``computeAllTerms`` + ``getFrameJacobian`` + ``getFrameClassicalAcceleration``
  (LOCAL_WORLD_ALIGNED), the calls ``UrdfArm.dynamics_function`` / ``terms`` make;
* the controller's, ``M, C, g, J, J̇, J̇ q̇`` (C the Christoffel matrix, J̇ the tip Jacobian's time
  derivative): :func:`~coopmanip.model.rigid_body.controller_terms` against ``computeAllTerms`` +
  ``computeCoriolisMatrix`` + ``computeJointJacobiansTimeVariation``, with the frame getters for the
  same outputs (``getFrameJacobian``, ``getFrameJacobianTimeVariation``,
  ``getFrameClassicalAcceleration``), the calls ``UrdfArm.terms`` makes.

Each as ``pinocchio`` (Pinocchio's arguments bound, from Python), ``compiled, from Python`` (one
call per state, numba's dispatch and the unboxing of the arrays included) and ``compiled, in a
loop`` (the ``*_lanes`` form over a batch of states, per state: what a compiled closed loop pays).

Best of several repeats (the machines are shared: compare ratios within one run).

    python benchmarks/bench_rigid_body.py [--states 64]
"""

from __future__ import annotations

import argparse
import importlib.metadata
import time

import numpy as np
from common import machine

from coopmanip.model.chain_pack import pack_arm
from coopmanip.model.rigid_body import arm_terms, arm_terms_lanes, chain_work, controller_terms, \
    controller_terms_lanes
from coopmanip.model.ur5e import ur5e_arm
from coopmanip.model.urdf import UrdfArm

GRAVITY = np.array([0.0, 0.0, -9.81])


def best_us(f, count: int, repeat: int = 100) -> float:
    """Best mean time of ``count`` calls of ``f(k)`` (k = 0 … count−1), µs per call: many short repeats, so
    that one of them falls in a quiet moment of a shared machine."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for k in range(count):
            f(k)
        best = min(best, (time.perf_counter() - t0) / count)
    return best * 1e6


def panda_arm() -> UrdfArm:
    dist = importlib.metadata.distribution("example-robot-data")
    path = next(f for f in dist.files if str(f).endswith("panda_description/urdf/panda.urdf"))
    return UrdfArm.from_file(dist.locate_file(path), "panda_hand_tcp", tuple(f"panda_joint{k}" for k in range(1, 8)))


def pinocchio_functions(arm: UrdfArm):
    """``(plant, controller)``: Pinocchio's calls for each set of terms (module docstring), arguments bound."""
    import pinocchio as pin

    ws = arm._ws  # the arm's own Pinocchio model and data, as UrdfArm.terms evaluates them
    model, data, frame, world = ws.model, ws.data, ws.frame, pin.LOCAL_WORLD_ALIGNED
    model.gravity = pin.Motion(np.concatenate([GRAVITY, np.zeros(3)]))
    all_terms, jacobian, acceleration = pin.computeAllTerms, pin.getFrameJacobian, pin.getFrameClassicalAcceleration
    coriolis, variation = pin.computeCoriolisMatrix, pin.computeJointJacobiansTimeVariation
    jacobian_variation = pin.getFrameJacobianTimeVariation

    def plant(q, dq):
        all_terms(model, data, q, dq)
        return jacobian(model, data, frame, world), acceleration(model, data, frame, world).vector

    def controller(q, dq):
        all_terms(model, data, q, dq)
        J, tip_acc = jacobian(model, data, frame, world), acceleration(model, data, frame, world).vector
        C = coriolis(model, data, q, dq)
        variation(model, data, q, dq)
        return J, tip_acc, C, jacobian_variation(model, data, frame, world)

    return plant, controller


def row(label: str, pinocchio, single, lanes, outputs, Q, DQ) -> None:
    """Time the three forms of one set of terms and print one line (``outputs``: the batch's arrays)."""
    states = Q.shape[0]
    lanes(Q[:1], DQ[:1], *(o[:1] for o in outputs))  # compile or load from the cache
    q_rows, dq_rows = [Q[k] for k in range(states)], [DQ[k] for k in range(states)]
    outs = [tuple(o[k] for o in outputs) for k in range(states)]
    t_pin = best_us(lambda k: pinocchio(q_rows[k], dq_rows[k]), states)
    t_call = best_us(lambda k: single(q_rows[k], dq_rows[k], *outs[k]), states)
    t_loop = best_us(lambda k: lanes(Q, DQ, *outputs), 1) / states
    print(f"  {label}: pinocchio {t_pin:6.2f} µs · compiled, from Python {t_call:6.2f} µs "
          f"({t_pin / t_call:4.1f}×) · compiled, in a loop {t_loop:6.3f} µs ({t_pin / t_loop:5.1f}×)")


def costs(name: str, arm: UrdfArm, states: int) -> None:
    n = arm.n
    rng = np.random.default_rng(0)
    Q, DQ = rng.uniform(-np.pi, np.pi, (states, n)), rng.uniform(-2, 2, (states, n))
    chain, work = pack_arm(arm), chain_work(n)
    plant, controller = pinocchio_functions(arm)
    print(f"{name} (n = {n})")
    row("plant: M, C q̇ + g, g, J, J̇ q̇  ", plant,
        lambda q, dq, *o: arm_terms(chain, q, dq, GRAVITY, work, *o),
        lambda q, dq, *o: arm_terms_lanes(chain, q, dq, GRAVITY, work, *o),
        (np.zeros((states, n, n)), np.zeros((states, n)), np.zeros((states, n)), np.zeros((states, 6, n)),
         np.zeros((states, 6))), Q, DQ)
    row("controller: M, C, g, J, J̇, J̇ q̇", controller,
        lambda q, dq, *o: controller_terms(chain, q, dq, GRAVITY, work, *o),
        lambda q, dq, *o: controller_terms_lanes(chain, q, dq, GRAVITY, work, *o),
        (np.zeros((states, n, n)), np.zeros((states, n, n)), np.zeros((states, n)), np.zeros((states, 6, n)),
         np.zeros((states, 6, n)), np.zeros((states, 6))), Q, DQ)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=64, help="random states per arm (default 64)")
    args = parser.parse_args()
    print(machine())
    print("µs per evaluation of one arm's terms (module docstring: which Pinocchio calls each line times)")
    costs("UR5e", ur5e_arm(), args.states)
    costs("Panda", panda_arm(), args.states)


if __name__ == "__main__":
    main()
