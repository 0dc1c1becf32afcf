"""Experiments: scenarios as data, building and running them, indexes, calibration, reproduction.

Ten lines from a notebook::

    from coopmanip.experiments import load_scenario, run_scenario
    from coopmanip.io.results import write_run, load_run

    sc = load_scenario("uarm2-under-game", ["controller.gamma=3"])
    result = run_scenario(sc)
    print(result.indexes)                     # L2[x̃], E[τ], E[h_oS] of paper §6
    write_run(result, "runs/under-game")      # SPEC §4 run directory
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from coopmanip.experiments.build import TaskPathError, build_design, build_experiment
    from coopmanip.experiments.calibration import CalibrationError, calibrate_friction
    from coopmanip.experiments.indexes import Indexes, performance_indexes
    from coopmanip.experiments.registry import list_scenarios
    from coopmanip.experiments.run import RunResult, run_scenario
    from coopmanip.experiments.scenario import Scenario, ScenarioError, load_scenario

#: Where each public name lives: imported on first use, so that importing one module of the package (the
#: scenario schema, say) does not load the others (the calibration's scipy.optimize, the kernels).
_HOME = {
    "Scenario": "scenario",
    "ScenarioError": "scenario",
    "load_scenario": "scenario",
    "list_scenarios": "registry",
    "TaskPathError": "build",
    "build_design": "build",
    "build_experiment": "build",
    "RunResult": "run",
    "run_scenario": "run",
    "Indexes": "indexes",
    "performance_indexes": "indexes",
    "CalibrationError": "calibration",
    "calibrate_friction": "calibration",
}

__all__ = [
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "list_scenarios",
    "TaskPathError",
    "build_design",
    "build_experiment",
    "RunResult",
    "run_scenario",
    "Indexes",
    "performance_indexes",
    "CalibrationError",
    "calibrate_friction",
]


def __getattr__(name: str):
    if name in _HOME:  # the same names as __all__
        import importlib

        return getattr(importlib.import_module(f"coopmanip.experiments.{_HOME[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
