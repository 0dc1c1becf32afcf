"""Calibration of the plant's joint friction against one reference case (SPEC §1).

The real robot had friction that the controllers do not model; its values are not
published. One scalar is fitted: the Coulomb level ``c`` (N m, the same on every
joint), with viscous friction tied to it, ``b = VISCOUS_PER_COULOMB · c``
(N m s/rad). The reference is the fully actuated game-theory case (γ = 4,
``uarm2-full-game``); ``c`` solves ``index(c) = target`` over full-length runs by
Brent's method, where ``index`` is one of that case's Table II numbers:

* ``"E_tau"`` (SPEC §1's choice), target E[τ] = 1.1200 N m s;
* ``"L2_x"``, target L2[x̃] = 0.01158.

A fit is refused (:class:`CalibrationError`) if, at the fitted friction, the
reference case no longer carries the object along its path (it covers less than
``min_path_fraction`` of it by the end of the run): friction that stalls the robot
is not a calibration of the real robot, which did follow the path. Every other
number a reproduction reports is then a prediction, not a fit.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from typing import Callable, Literal, Sequence

import numpy as np
from scipy.optimize import brentq

from coopmanip.experiments.run import RunResult, run_scenario
from coopmanip.experiments.scenario import VISCOUS_PER_COULOMB, Scenario, load_scenario

__all__ = ["CalibrationError", "CalibrationResult", "calibrate_friction", "with_friction", "run_with_friction",
           "torque_index_at", "path_fraction", "REFERENCE_SCENARIO", "REFERENCE_TARGETS"]

#: The reference case (paper Table II: fully actuated, game theory, γ = 4) and its indexes.
REFERENCE_SCENARIO = "uarm2-full-game"
REFERENCE_TARGETS = {"E_tau": 1.1200, "L2_x": 0.01158}
_UNITS = {"E_tau": "N m s", "L2_x": ""}
_LABELS = {"E_tau": "E[τ]", "L2_x": "L2[x̃]"}


class CalibrationError(RuntimeError):
    """The root find could not bracket the target, or its root stalls the reference case."""


@dataclass(frozen=True)
class CalibrationResult:
    """The fitted friction, the reference case's indexes there and every evaluation made."""

    scenario: str
    index: str  # "E_tau" or "L2_x": the index fitted
    target: float
    coulomb: float  # N m, every joint
    viscous: float  # N m s/rad, every joint
    E_tau: float  # at the fitted friction
    L2_x: float
    E_h_oS: float
    path_fraction: float  # how far along the task path the object got (1: all the way)
    duration: float  # s, of each run
    evaluations: tuple[tuple[float, float], ...]  # (coulomb, fitted index)
    date: str

    def comment(self) -> str:
        """The line to record beside the defaults in the scenario model."""
        return (f"calibrated by coopmanip.experiments.calibration on {self.date}: {_LABELS[self.index]} = "
                f"{getattr(self, self.index):.5g} {_UNITS[self.index]} for {self.scenario} over {self.duration:g} s "
                f"(target {self.target:.5g}); there E[τ] = {self.E_tau:.4f} N m s, L2[x̃] = {self.L2_x:.4g}").replace(
                    "  ", " ")

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "index": self.index, "target": self.target, "coulomb": self.coulomb,
                "viscous": self.viscous, "viscous_per_coulomb": VISCOUS_PER_COULOMB, "E_tau": self.E_tau,
                "L2_x": self.L2_x, "E_h_oS": self.E_h_oS, "path_fraction": self.path_fraction,
                "duration": self.duration, "evaluations": [list(e) for e in self.evaluations], "date": self.date}


def with_friction(scenario: Scenario, coulomb: float) -> Scenario:
    """``scenario`` with every joint's Coulomb friction ``coulomb`` and viscous tied to it."""
    plant = scenario.plant.model_copy(update={"coulomb": float(coulomb), "viscous": VISCOUS_PER_COULOMB * coulomb})
    return scenario.model_copy(update={"plant": plant})


def run_with_friction(scenario: Scenario, coulomb: float) -> RunResult:
    return run_scenario(with_friction(scenario, coulomb))


def torque_index_at(scenario: Scenario, coulomb: float) -> float:
    """E[τ] of ``scenario`` run with friction level ``coulomb``."""
    return run_with_friction(scenario, coulomb).indexes.E_tau


def path_fraction(arrays) -> float:
    """How far the object got along the task line by the end of the run (0: not moved, 1: arrived).

    Measured against the desired pose at the end of the run, so a run shorter than
    the task is judged on the part it covers.
    """
    start, end = np.asarray(arrays["x_o_des"][0][:2]), np.asarray(arrays["x_o_des"][-1][:2])
    d = end - start
    if not np.any(d):
        return 1.0
    return float((np.asarray(arrays["x_o"][-1][:2]) - start) @ d / (d @ d))


def calibrate_friction(
    *,
    scenario: str | Scenario = REFERENCE_SCENARIO,
    index: Literal["E_tau", "L2_x"] = "E_tau",
    target: float | None = None,
    overrides: Sequence[str] = (),
    upper: float = 0.05,
    max_upper: float = 2.0,
    xtol: float = 1e-6,
    min_path_fraction: float = 0.5,
    on_evaluation: Callable[[float, float], None] | None = None,
) -> CalibrationResult:
    """Fit the Coulomb level so that the reference case's ``index`` equals ``target``.

    ``target`` defaults to the paper's value (:data:`REFERENCE_TARGETS`). ``upper`` is
    the first upper end of the bracket, doubled until the index exceeds the target (up
    to ``max_upper``). ``overrides`` apply to the reference scenario (e.g. a shorter
    ``simulation.duration`` to test the procedure, with a matching target).
    ``on_evaluation(coulomb, value)`` is called after every run. Raises
    :class:`CalibrationError` if no bracket is found or the root stalls the robot
    (module docstring).
    """
    if index not in REFERENCE_TARGETS:
        raise CalibrationError(f"index: {index!r} is not one of {', '.join(REFERENCE_TARGETS)}")
    target = REFERENCE_TARGETS[index] if target is None else float(target)
    sc = load_scenario(scenario, overrides) if isinstance(scenario, str) else scenario
    label = _LABELS[index]
    evaluations: list[tuple[float, float]] = []

    def residual(c: float) -> float:
        value = getattr(run_with_friction(sc, c).indexes, index)
        evaluations.append((float(c), float(value)))
        if on_evaluation is not None:
            on_evaluation(float(c), float(value))
        return value - target

    lo, f_lo = 0.0, residual(0.0)
    if f_lo > 0:
        raise CalibrationError(
            f"{label} = {f_lo + target:.5g} without friction already exceeds the target {target:.5g}: "
            "friction cannot bring it down"
        )
    hi = upper
    f_hi = residual(hi)
    while f_hi < 0:
        if hi >= max_upper:
            raise CalibrationError(f"{label} stays below {target:.5g} up to Coulomb friction {hi:g} N m")
        lo, hi = hi, min(2 * hi, max_upper)
        f_hi = residual(hi)
    c = float(brentq(residual, lo, hi, xtol=xtol, rtol=1e-12, maxiter=60))
    fit = run_with_friction(sc, c)
    reached = path_fraction(fit.arrays)
    if reached < min_path_fraction:
        raise CalibrationError(
            f"{label} = {target:.5g} is reached only at Coulomb friction {c:.4g} N m, where {sc.name} stalls: "
            f"the object covers {100 * reached:.0f} % of its path (L2[x̃] = {fit.indexes.L2_x:.4g}); this friction "
            f"does not describe a robot that follows the path. Fit another index (e.g. L2_x) or revisit the model"
        )
    return CalibrationResult(
        scenario=sc.name or "scenario", index=index, target=target, coulomb=c, viscous=VISCOUS_PER_COULOMB * c,
        E_tau=fit.indexes.E_tau, L2_x=fit.indexes.L2_x, E_h_oS=fit.indexes.E_h_oS, path_fraction=reached,
        duration=sc.duration, evaluations=tuple(evaluations), date=_dt.date.today().isoformat(),
    )
