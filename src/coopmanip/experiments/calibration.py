"""Calibration of the rig's friction against two numbers of one reference case (SPEC §1, §6).

The real robot had friction that the controllers' model does not contain, and its
controller compensated an estimate of it, as real laboratories do. Two scalars are
fitted, the same on every joint, with viscous friction tied to Coulomb friction in the
fixed ratio :data:`~coopmanip.experiments.scenario.VISCOUS_PER_COULOMB` (N m s/rad per N m):

* the **compensated level** ``ĉ`` (N m): the controller's estimate (``[compensation]``),
  fed forward at every active joint;
* the **residual** ``r ≥ 0`` (N m): what the estimate misses; the plant's friction is
  ``ĉ + r`` (``[plant]``).

The reference case is the fully actuated game-theory case (γ = 4, ``uarm2-full-game``)
and the two numbers are its Table II indexes L2[x̃] = 0.01158 and E[τ] = 1.1200 N m s.
They are nearly separable: the residual sets the tracking error (the feedback law sees
only ``r``), the compensated level sets the torque. The fit nests two root finds by
Brent's method over full-length runs: for each ``r`` the compensated level ``ĉ(r)`` that
gives the target E[τ] (E[τ] rises with ``ĉ``, and without compensation it is far below
the target), then the ``r`` at which L2[x̃] reaches its target along that curve.

A fit is refused (:class:`CalibrationError`) if, at the fitted friction, the reference
case no longer carries the object along its path (it covers less than
``min_path_fraction`` of it by the end of the run): friction that stalls the robot is not
a calibration of the real robot, which did follow the path. Every other number a
reproduction reports is then a prediction, not a fit.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from coopmanip.controllers.compensation import FrictionCompensation
from coopmanip.experiments.build import Experiment, build_experiment
from coopmanip.experiments.run import RunResult, run_experiment
from coopmanip.experiments.scenario import VISCOUS_PER_COULOMB, Scenario, load_scenario
from coopmanip.plant import Plant

__all__ = ["CalibrationError", "CalibrationResult", "calibrate_friction", "with_friction", "experiment_with_friction",
           "run_with_friction", "path_fraction", "calibration_toml", "REFERENCE_SCENARIO", "REFERENCE_TARGETS"]

#: The reference case (paper Table II: fully actuated, game theory, γ = 4) and its two fitted indexes.
REFERENCE_SCENARIO = "uarm2-full-game"
REFERENCE_TARGETS = {"L2_x": 0.01158, "E_tau": 1.1200}


class CalibrationError(RuntimeError):
    """The root finds could not bracket a target, or the fit stalls the reference case."""


@dataclass(frozen=True)
class CalibrationResult:
    """The fitted levels, the reference case's indexes there and every evaluation made."""

    scenario: str
    targets: Mapping[str, float]  # {"L2_x": …, "E_tau": …}
    compensated_coulomb: float  # ĉ, N m, every active joint (the controller's estimate)
    residual_coulomb: float  # r, N m: plant − estimate
    viscous_per_coulomb: float
    L2_x: float  # at the fit
    E_tau: float
    E_h_oS: float
    path_fraction: float  # how far along the task path the object got (1: all the way)
    duration: float  # s, of each run
    evaluations: tuple[tuple[float, float, float, float], ...]  # (ĉ, r, L2[x̃], E[τ])
    date: str

    @property
    def plant_coulomb(self) -> float:
        return self.compensated_coulomb + self.residual_coulomb

    def comment(self) -> str:
        """The line that names the fit beside the defaults it sets."""
        return (f"fitted by coopmanip calibrate on {self.date} to {self.scenario} over {self.duration:g} s: "
                f"L2[x~] = {self.L2_x:.5g} (target {self.targets['L2_x']:.5g}), E[tau] = {self.E_tau:.5g} N m s "
                f"(target {self.targets['E_tau']:.5g}); compensated Coulomb {self.compensated_coulomb:.6g} N m, "
                f"residual {self.residual_coulomb:.6g} N m, viscous {self.viscous_per_coulomb:g} N m s/rad per N m")

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "targets": dict(self.targets), "fitted": list(self.targets),
                "compensated_coulomb": self.compensated_coulomb, "residual_coulomb": self.residual_coulomb,
                "viscous_per_coulomb": self.viscous_per_coulomb,
                "reached": {"L2_x": self.L2_x, "E_tau": self.E_tau, "E_h_oS": self.E_h_oS},
                "path_fraction": self.path_fraction, "duration": self.duration, "date": self.date,
                "evaluations": [list(e) for e in self.evaluations]}


def calibration_toml(result: CalibrationResult) -> str:
    """The bundled ``calibration.toml`` for ``result`` (read by the scenario defaults), its header naming the fit."""
    f = lambda v: repr(float(v))  # noqa: E731
    return "\n".join([
        "# Friction of the bundled UArm II rig (SPEC §6): read by coopmanip.experiments.scenario for the",
        "# defaults of [plant] (compensated + residual on every joint) and [compensation] (compensated).",
        "# Written by `coopmanip calibrate --write`: " + result.comment() + ".",
        "# Only the two target numbers were fitted; every other number of a reproduction is a prediction.",
        f'scenario = "{result.scenario}"',
        f'date = "{result.date}"',
        f"viscous_per_coulomb = {f(result.viscous_per_coulomb)}",
        f"compensated_coulomb = {f(result.compensated_coulomb)}",
        f"residual_coulomb = {f(result.residual_coulomb)}",
        f"targets = {{ L2_x = {f(result.targets['L2_x'])}, E_tau = {f(result.targets['E_tau'])} }}",
        f"reached = {{ L2_x = {f(result.L2_x)}, E_tau = {f(result.E_tau)}, E_h_oS = {f(result.E_h_oS)} }}",
        f"path_fraction = {f(result.path_fraction)}",
        f"duration = {f(result.duration)}",
        'fitted = ["L2_x", "E_tau"]',
        "",
    ])


def with_friction(scenario: Scenario, compensated: float, residual: float) -> Scenario:
    """``scenario`` with compensation ``ĉ`` and plant friction ``ĉ + r`` on every joint (viscous tied to each).

    The passive joints' own plant friction (``plant.passive_*``), if the scenario sets it, stays.
    """
    c, total = float(compensated), float(compensated) + float(residual)
    plant = scenario.plant.model_copy(update={"coulomb": total, "viscous": VISCOUS_PER_COULOMB * total})
    comp = scenario.compensation.model_copy(update={"enabled": True, "coulomb": c, "viscous": VISCOUS_PER_COULOMB * c})
    return scenario.model_copy(update={"plant": plant, "compensation": comp})


def experiment_with_friction(experiment: Experiment, compensated: float, residual: float) -> Experiment:
    """A built experiment with the friction levels replaced: the same as building :func:`with_friction`'s
    scenario (same truth, controller and plant), without re-checking the path or re-designing the law."""
    sc = with_friction(experiment.scenario, compensated, residual)
    p = sc.plant
    passive = experiment.nominal.passive
    arms = []
    for a, sl in zip(experiment.truth.arms, experiment.truth.slices):
        pas = passive[sl]
        viscous = np.where(pas, p.viscous if p.passive_viscous is None else p.passive_viscous, p.viscous)
        coulomb = np.where(pas, p.coulomb if p.passive_coulomb is None else p.passive_coulomb, p.coulomb)
        arms.append(dataclasses.replace(a, viscous=tuple(viscous), coulomb=tuple(coulomb)))
    truth = dataclasses.replace(experiment.truth, arms=tuple(arms))
    comp = FrictionCompensation.for_joints(experiment.nominal.n_q, viscous=sc.compensation.viscous,
                                           coulomb=sc.compensation.coulomb,
                                           coulomb_velocity=sc.compensation.coulomb_velocity,
                                           velocity=sc.compensation.velocity)
    controller = dataclasses.replace(experiment.controller, compensation=comp)
    plant = Plant(truth, disturbance=experiment.plant.disturbance, substeps=experiment.plant.substeps,
                  max_speed=experiment.plant.max_speed)
    return dataclasses.replace(experiment, scenario=sc, truth=truth, plant=plant, controller=controller)


def run_with_friction(scenario: Scenario, compensated: float, residual: float) -> RunResult:
    return run_experiment(build_experiment(with_friction(scenario, compensated, residual)))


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


def _bracket(f, lo: float, hi: float, max_hi: float, what: str) -> tuple[float, float]:
    """Grow ``[lo, hi]`` (doubling ``hi``) until ``f`` (increasing, negative at ``lo``) changes sign."""
    while f(hi) < 0:
        if hi >= max_hi:
            raise CalibrationError(f"{what} stays below its target up to {hi:g} N m")
        lo, hi = hi, min(2 * hi, max_hi)
    return lo, hi


def calibrate_friction(
    *,
    scenario: str | Scenario = REFERENCE_SCENARIO,
    targets: Mapping[str, float] | None = None,
    overrides: Sequence[str] = (),
    upper: float = 0.02,
    max_upper: float = 1.0,
    xtol: float = 1e-7,
    min_path_fraction: float = 0.5,
    on_evaluation: Callable[[float, float, float, float], None] | None = None,
) -> CalibrationResult:
    """Fit the compensated level ``ĉ`` and the residual ``r`` so that the reference case gives both targets.

    ``targets`` = ``{"L2_x": …, "E_tau": …}`` defaults to the paper's (:data:`REFERENCE_TARGETS`).
    ``upper`` is the first upper end of each bracket, doubled until the index exceeds its
    target (up to ``max_upper``). ``overrides`` apply to the reference scenario (e.g. a
    shorter ``simulation.duration`` to test the procedure, with matching targets).
    ``on_evaluation(ĉ, r, L2, E)`` is called after every run. Raises
    :class:`CalibrationError` if a target cannot be bracketed or the fit stalls the robot.
    """
    from scipy.optimize import brentq  # only the calibration needs scipy.optimize

    targets = dict(REFERENCE_TARGETS if targets is None else targets)
    if set(targets) != set(REFERENCE_TARGETS):
        raise CalibrationError(f"targets: give both {', '.join(REFERENCE_TARGETS)}, got {', '.join(targets)}")
    sc = load_scenario(scenario, overrides) if isinstance(scenario, str) else scenario
    if sc.system.spatial:
        raise CalibrationError(
            f"scenario: {sc.name or 'this scenario'} has arms from URDF; the friction calibration fits the planar "
            f"rig's compensated level and residual (SPEC §6), and the friction of arms from URDF is an assumption "
            f"([plant] viscous, coulomb), not a calibration: calibrate a planar scenario")
    base = build_experiment(sc)
    evaluations: list[tuple[float, float, float, float]] = []
    cache: dict[tuple[float, float], RunResult] = {}

    def run(c: float, r: float) -> RunResult:
        key = (float(c), float(r))
        if key not in cache:
            result = run_experiment(experiment_with_friction(base, c, r))
            cache[key] = result
            i = result.indexes
            evaluations.append((key[0], key[1], float(i.L2_x), float(i.E_tau)))
            if on_evaluation is not None:
                on_evaluation(key[0], key[1], float(i.L2_x), float(i.E_tau))
        return cache[key]

    def compensation_for(r: float) -> float:
        """The compensated level at which E[τ] meets its target with residual ``r`` (E rises with ĉ)."""
        g = lambda c: run(c, r).indexes.E_tau - targets["E_tau"]  # noqa: E731
        g0 = g(0.0)
        if g0 >= 0:
            raise CalibrationError(
                f"E[tau] = {g0 + targets['E_tau']:.5g} N m s without compensation (residual {r:.4g} N m) already "
                f"reaches the target {targets['E_tau']:.5g}: compensation cannot bring it down")
        lo, hi = _bracket(g, 0.0, upper, max_upper, f"E[tau] (residual {r:.4g} N m)")
        return float(brentq(g, lo, hi, xtol=xtol, rtol=1e-12, maxiter=80))

    def tracking_gap(r: float) -> float:
        return run(compensation_for(r), r).indexes.L2_x - targets["L2_x"]

    f0 = tracking_gap(0.0)
    if f0 >= 0:
        raise CalibrationError(
            f"L2[x~] = {f0 + targets['L2_x']:.5g} with no residual friction already reaches the target "
            f"{targets['L2_x']:.5g}: the residual cannot be fitted")
    lo, hi = _bracket(tracking_gap, 0.0, upper, max_upper, "L2[x~]")
    r = float(brentq(tracking_gap, lo, hi, xtol=xtol, rtol=1e-12, maxiter=80))
    c = compensation_for(r)
    fit = run(c, r)
    reached = path_fraction(fit.arrays)
    if reached < min_path_fraction:
        raise CalibrationError(
            f"the fit (compensated {c:.4g} N m, residual {r:.4g} N m) stalls {sc.name}: the object covers "
            f"{100 * reached:.0f} % of its path; this friction does not describe a robot that follows the path")
    return CalibrationResult(
        scenario=sc.name or "scenario", targets=targets, compensated_coulomb=c, residual_coulomb=r,
        viscous_per_coulomb=VISCOUS_PER_COULOMB, L2_x=fit.indexes.L2_x, E_tau=fit.indexes.E_tau,
        E_h_oS=fit.indexes.E_h_oS, path_fraction=reached, duration=sc.duration, evaluations=tuple(evaluations),
        date=_dt.date.today().isoformat(),
    )
