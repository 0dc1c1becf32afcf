"""Throughput of a spatial campaign: the per-sample path (coopmanip.campaign.spatial) on the compiled loop.

Runs ``--samples`` draws of a bundled spatial scenario (default ``ur5e-full-game``: two UR5e
arms, the 1.5 kg box, game theory) with the spatial default uncertainty over ``--duration``
seconds of the task (``coopmanip campaign``'s default: in this process, ``--workers`` threads, one
sample per chunk, each on the compiled spatial loop, :mod:`coopmanip.controllers.spatial_loop`), and
prints the wall time end to end (draws, the run, the report's figures), samples per minute, control
steps per second and the projection to the full 5 s task. Beside it, in the same call: one single run
of the same scenario in this process, and the baseline a user would write instead, MuJoCo stepping the
same system (its default Euler step, stiff welds, ``bench_spatial_mujoco.py``'s model) with a Python
controller (this project's controller step, on the reference path), for the same samples × steps:
the median ``mj_step`` plus the median controller step, measured here, times the steps (on one core, and
divided by ``--workers`` for the same parallelism).

    python benchmarks/bench_campaign_spatial.py [--samples 8] [--duration 0.5] [--workers 2] [--no-mujoco]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from common import machine

from coopmanip.campaign.runner import campaign_inputs, run_campaign
from coopmanip.campaign.uncertainty import SPATIAL_DEFAULT_UNCERTAINTY, parse_uncertainty
from coopmanip.experiments.run import run_scenario
from coopmanip.experiments.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="ur5e-full-game")
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--duration", type=float, default=0.5, help="simulated seconds per sample")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo + Python controller baseline")
    args = parser.parse_args()
    print(machine())
    sc = load_scenario(args.scenario, [f"simulation.duration={args.duration}"])
    steps = round(args.duration / sc.simulation.dt)
    t0 = time.perf_counter()
    run_scenario(sc)
    single = time.perf_counter() - t0
    print(f"one run in this process: {single:.2f} s for {steps} steps ({1e3 * single / steps:.2f} ms per step)")
    inputs = campaign_inputs(sc)
    spec = parse_uncertainty(SPATIAL_DEFAULT_UNCERTAINTY)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = run_campaign(inputs, spec, samples=args.samples, seed=0, out_dir=Path(tmp) / "c", chunk_size=1,
                              workers=args.workers)
        wall = time.perf_counter() - t0
    finished = result.summary["finished"]
    per_min = 60 * args.samples / wall
    print(f"campaign: {args.samples} samples ({finished} finished) of {args.duration:g} s on {args.workers} "
          f"threads in {wall:.1f} s (draws, runs and report included): {per_min:.1f} samples/min, "
          f"{args.samples * steps / wall:.0f} control steps/s")
    full = round(5.0 / sc.simulation.dt)
    print(f"projected for the 5 s task ({full} steps per sample): {per_min * steps / full:.2f} samples/min")
    if not args.no_mujoco:
        mj_us, ctl_us = mujoco_with_python_controller(sc)
        base = args.samples * steps * (mj_us + ctl_us) * 1e-6
        print(f"MuJoCo + a Python controller, the same {args.samples} × {steps} steps: mj_step {mj_us:.1f} µs + "
              f"controller step {ctl_us:.1f} µs (medians) = {base:.1f} s on one core, {base / args.workers:.1f} s "
              f"on {args.workers}; the campaign took {wall / (base / args.workers):.2f}× that")


def mujoco_with_python_controller(sc) -> tuple[float, float]:
    """Median µs of one ``mj_step`` (Euler, stiff welds) of the scenario's nominal system holding the box, and
    of one step of its controller in Python (the reference path), at the task's start."""
    import numpy as np
    from bench_spatial_mujoco import holding_torque, mujoco_model, stiffen, time_mujoco

    from coopmanip.controllers.cooperative import Measurement
    from coopmanip.experiments.build import build_experiment

    ex = build_experiment(sc)
    system, ctl = ex.nominal, ex.controller
    x0 = np.asarray(ex.task.reference(0.0)[0], float)
    state = ex.plant.initial_state(x0)
    tau = holding_torque(system, x0, state)
    (mj_us, _), _ = time_mujoco(stiffen(mujoco_model(system)), system, x0, state.q, tau, 2000)
    meas = Measurement(0.0, state.q, state.dq, np.zeros((system.m, 6)))
    integral = ctl.initial_integral()
    ctl.step(meas, integral)
    us = []
    for _ in range(300):
        t0 = time.perf_counter()
        ctl.step(meas, integral)
        us.append(time.perf_counter() - t0)
    return mj_us, float(np.median(us)) * 1e6


if __name__ == "__main__":
    main()
