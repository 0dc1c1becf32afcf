"""The automatic start configuration (``build.choose_q_home``): its time per arm (a script; nothing here is
asserted).

    PYTHONPATH=src python benchmarks/bench_start.py --repeat 3

The scenario is the bundled ur5e-full-game with both arms given by the UR5e URDF file and no ``q_home``, so
the build chooses each arm's start: Newton's inverse kinematics from the URDF's zero and the ``START_SEEDS``
Halton seeds, then each distinct solution within the limits continued along the task path
(``START_PATH_STEP``). Reported: the seconds per arm (``choose_q_home`` called directly, no memo), the
chosen start (deg) and the smallest singular value along the path.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from coopmanip.experiments import build
from coopmanip.experiments.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    text = (ROOT / "src/coopmanip/scenarios/ur5e-full-game.toml").read_text(encoding="utf-8")
    urdf = ROOT / "src/coopmanip/robots/ur5e.urdf"
    text = "\n".join(f'urdf = "{urdf}"\ntip_frame = "tool0"' if ln.startswith('urdf = "ur5e"') else ln
                     for ln in text.splitlines())
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "auto.toml"
        path.write_text(text, encoding="utf-8")
        scenario = load_scenario(path)
    print(f"{platform.machine()} · {os.cpu_count()} logical CPUs · Python {platform.python_version()}; "
          f"{build.START_SEEDS + 1} seeds, path every {build.START_PATH_STEP * 1e3:g} ms")
    nominal = build.nominal_system(scenario)
    for i, chosen in enumerate(nominal.arms):
        arm = dataclasses.replace(chosen, q_home=())
        targets = build._start_targets(scenario, nominal.obj, i)
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            q = build.choose_q_home(arm, targets)
            times.append(time.perf_counter() - start)
        inside, sigma = build._branch_score(arm, targets, q)
        print(f"arm {i + 1}: {min(times):.3f} s (best of {args.repeat}; all {', '.join(f'{t:.3f}' for t in times)}) "
              f"over {len(targets)} path poses; q_home = {np.round(np.degrees(q), 4).tolist()} deg, smallest "
              f"singular value along the path {sigma:.4f}, within the limits: {inside}")


if __name__ == "__main__":
    main()
