"""Cost of a control step with redundant arms (two seven-joint Pandas) beside the six-joint loop (two UR5e).

In one process, one after the other, over ``--duration`` simulated seconds of each bundled scenario
(its plant, controller, disturbance and noise as given; figures and files not written):

* ``ur5e-full-game`` on the compiled spatial loop (the six-joint baseline, ``engine="compiled"``);
* ``panda-full-game`` on the reference engine (the engine ``choose_engine`` picks for redundant arms), its plant
  period compiled (:mod:`coopmanip.model.redundant_step`);
* the Panda pair's plant period alone: compiled against the numpy oracle (``Plant._step_redundant_reference``),
  at the task's start with the holding torque's neighbourhood (median of ``--repeat`` calls).

Each run is timed after a warm-up run (compiles excluded). Prints ms per control step and the ratio to the
six-joint loop (issue target: at most 1.5×). With ``--track``: every bundled Panda-pair case over its whole
task, the largest position and orientation error and joint speed (target: within 5 mm, the speeds within the
URDF's velocity limits) and the wall time.

    python benchmarks/bench_redundant.py [--duration 1.0] [--repeat 200] [--track]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from common import machine

from coopmanip.experiments.build import build_experiment
from coopmanip.experiments.scenario import load_scenario
from coopmanip.simulation import simulate


def per_step(name: str, duration: float, engine: str | None) -> float:
    """ms per control step of ``name`` over ``duration`` s (a short warm-up run first)."""
    ex = build_experiment(load_scenario(name, [f"simulation.duration={duration}"]))
    simulate(ex.plant, ex.controller, 0.01, engine=engine)
    t0 = time.process_time()
    traj = simulate(ex.plant, ex.controller, duration, engine=engine)
    return 1e3 * (time.process_time() - t0) / (len(traj.t) - 1)


def plant_period(repeat: int) -> tuple[float, float]:
    """Median ms of one control period of the Panda pair's plant, compiled and numpy."""
    ex = build_experiment(load_scenario("panda-full-game"))
    plant, x0 = ex.plant, ex.controller.task.reference(0.0)[0]
    state = plant.initial_state(x0)
    tau = np.zeros(plant.system.n_q)
    out = []
    for step in (plant._step_redundant, plant._step_redundant_reference):
        step(state, tau, 1e-3)
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            step(state, tau, 1e-3)
            times.append(time.perf_counter() - t0)
        out.append(1e3 * float(np.median(times)))
    return out[0], out[1]


def track() -> None:
    """The six bundled Panda-pair cases over their whole task (module docstring)."""
    for name in [f"panda-{a}-{k}" for a in ("full", "under") for k in ("game", "lpv", "hybrid")]:
        ex = build_experiment(load_scenario(name))
        t0 = time.perf_counter()
        traj = simulate(ex.plant, ex.controller, ex.scenario.duration)
        wall = time.perf_counter() - t0
        err = np.abs(traj.x_o - traj.x_o_des)
        limits = np.concatenate([a.velocity_limit for a in ex.plant.system.arms])
        speed = np.abs(traj.dq).max(axis=0)
        print(f"{name}: max position error {1e3 * err[:, :3].max():.2f} mm, orientation "
              f"{np.degrees(err[:, 3:].max()):.2f}°, joint speed {speed.max():.3f} rad/s (largest fraction of its limit {np.max(speed / limits):.3f}), "
              f"{wall:.1f} s wall for {ex.scenario.duration:g} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--repeat", type=int, default=200)
    parser.add_argument("--track", action="store_true", help="also run every Panda-pair case over its task")
    args = parser.parse_args()
    print(machine())
    if args.track:
        track()
    six = per_step("ur5e-full-game", args.duration, "compiled")
    seven = per_step("panda-full-game", args.duration, None)
    print(f"ur5e-full-game, compiled spatial loop: {six:.3f} ms CPU per control step")
    print(f"panda-full-game, reference engine with the compiled plant: {seven:.3f} ms CPU per control step "
          f"= {seven / six:.1f}× the six-joint loop (target ≤ 1.5×)")
    compiled, numpy_ = plant_period(args.repeat)
    print(f"Panda pair plant period (median of {args.repeat}): compiled {compiled:.3f} ms, numpy {numpy_:.3f} ms "
          f"({numpy_ / compiled:.1f}×)")


if __name__ == "__main__":
    main()
