"""Run one scenario end to end: build, simulate, measure.

:func:`run_scenario` is what ``coopmanip run`` calls; it returns a
:class:`RunResult` holding the trajectory, the synthesis record, the indexes of
paper §6, the ρ/ν validity check of a quasi-LPV run (paper §4: "the values for P
and ν must be checked") and the software versions that produced it.
"""

from __future__ import annotations

import functools
import math
import platform
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

import coopmanip
from coopmanip.experiments.build import Experiment, PathCheck, build_experiment, build_sensor_model
from coopmanip.experiments.faults import fault_summary
from coopmanip.experiments.indexes import Indexes, performance_indexes
from coopmanip.experiments.scenario import Scenario
from coopmanip.experiments.synthesis import SynthesisRecord
from coopmanip.model.system import CooperativeSystem
from coopmanip.plant import PlantStep
from coopmanip.simulation import SensorNoise, Trajectory, measured_arrays, simulate

__all__ = ["RunResult", "run_scenario", "run_experiment", "lpv_validity", "software_versions", "limit_summary",
           "limit_warnings", "start_notes"]

_PACKAGES = ("numpy", "scipy", "numba", "cvxpy", "clarabel", "pydantic", "matplotlib", "pin")


def software_versions() -> dict[str, str | None]:
    """Versions of Python, coopmanip and the numerical packages (``None``: not installed), read once per
    process (the metadata lookups cost ≈ 0.1 s, and a reproduction records them for every run)."""
    return dict(_installed_versions())


@functools.cache
def _installed_versions() -> tuple[tuple[str, str | None], ...]:
    out: dict[str, str | None] = {"python": platform.python_version(), "coopmanip": coopmanip.__version__}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return tuple(out.items())


def lpv_validity(arrays: Mapping[str, np.ndarray], rho_bound, rate_bound, *, columns=None) -> dict[str, Any]:
    """Did the run stay in the design set: ``ρ ∈ P`` and ``|ρ̇| ≤ ν``?

    ρ is made of the scheduled coordinates of ``x_o − x_o^d``: ``columns`` gives their
    positions in x_o (default: the first ``len(rho_bound)``, all three in the plane);
    angles are wrapped to (−π, π]. ``rho_bound`` is P's half-width, ``rate_bound`` is ν
    (SI units), one entry per scheduled coordinate. Returns plain data: the largest
    ``|ρ_i|`` and ``|ρ̇_i|`` over the run, their fractions of the bounds, the first
    time each bound was exceeded (``None`` if never), and ``columns``.
    """
    t = np.asarray(arrays["t"], float)
    rho = np.asarray(arrays["x_o"], float) - np.asarray(arrays["x_o_des"], float)
    angles = [2] if rho.shape[1] == 3 else [3, 4, 5]  # φ; roll, pitch, yaw (SPEC §2, §5)
    rho[:, angles] = (rho[:, angles] + np.pi) % (2 * np.pi) - np.pi
    rate = np.asarray(arrays["dx_o"], float) - np.asarray(arrays["dx_o_des"], float)
    cols = list(range(len(rho_bound))) if columns is None else list(columns)
    rho, rate = rho[:, cols], rate[:, cols]
    rho_bound, rate_bound = np.asarray(rho_bound, float), np.asarray(rate_bound, float)

    def check(values, bound):
        out_of = np.abs(values) > bound
        bad = np.flatnonzero(out_of.any(axis=1))
        peak = np.abs(values).max(axis=0)
        with np.errstate(all="ignore"):  # ν = 0 is allowed (any rate is an infinite fraction), ν = 1e-300 overflows
            fraction = np.where(bound > 0, peak / bound, np.where(peak > 0, np.inf, 0.0))
        return {
            "max_abs": peak.tolist(),
            "bound": bound.tolist(),
            "max_fraction_of_bound": float(fraction.max()),
            "first_violation_t": float(t[bad[0]]) if bad.size else None,
            "ok": bool(bad.size == 0),
        }

    rho_check, rate_check = check(rho, rho_bound), check(rate, rate_bound)
    return {"rho_in_P": rho_check, "rate_within_nu": rate_check, "columns": cols,
            "ok": rho_check["ok"] and rate_check["ok"]}


@dataclass(frozen=True)
class RunResult:
    """One finished run (see the module docstring)."""

    scenario: Scenario
    nominal: CooperativeSystem
    truth: CooperativeSystem
    trajectory: Trajectory
    synthesis: SynthesisRecord
    path_check: PathCheck
    indexes: Indexes
    validity: dict | None
    versions: dict
    elapsed_s: float
    engine: str = "compiled"  # the simulation engine that ran it (coopmanip.simulation.simulate)
    fault: dict | None = None  # an actuator fault's event and transient (coopmanip.experiments.faults)
    plant_step: PlantStep | None = None  # the plant's RK4 substeps per control period and their rule
    limits: dict | None = None  # how the run met the URDF's limits (limit_summary)
    chosen_start: dict | None = None  # q_home (deg) chosen for arms that give none (build.chosen_starts)
    self_motion: dict | None = None  # redundant arms: posture_error and dq_null (model.redundancy.self_motion_arrays)

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        """The trajectory arrays of SPEC §4 (and a redundant system's self-motion arrays)."""
        return {**self.trajectory.arrays(), **(self.self_motion or {})}


def _limited_joints(system: CooperativeSystem):
    """``(arm, joint name, stacked index, arm)`` of every joint of an arm with URDF limits (arms 1-based)."""
    for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
        if hasattr(arm, "effort_limit"):
            for j, name in enumerate(arm.joints):
                yield i + 1, name, sl.start + j, arm, j


def _excursion(values: np.ndarray, t: np.ndarray, lower: float, upper: float) -> tuple[float, float] | None:
    """``(first time, worst excursion)`` of ``values`` beyond ``[lower, upper]``, or ``None`` if it stays within."""
    beyond = np.maximum(values - upper, lower - values)
    out = np.flatnonzero(beyond > 0)
    if out.size == 0:
        return None
    return float(t[out[0]]), float(beyond.max())


def limit_summary(system: CooperativeSystem, arrays: Mapping[str, np.ndarray]) -> dict[str, Any] | None:
    """summary.json's ``"limits"``: how a run of arms from URDF met their ``<limit>`` values (SPEC §8).

    ``effort``: per joint with an effort limit, the fraction of control samples at which the drive
    saturated (the command beyond the limit, the delivered ``tau_applied`` at it). ``position`` and
    ``velocity``: the joints whose ``q`` left ``[lower, upper]`` or whose ``|q̇|`` exceeded the velocity
    limit, with the first control instant it did and the worst excursion beyond the limit (positions
    in degrees). ``None`` for a system without URDF limits (planar analytic arms).
    """
    joints = list(_limited_joints(system))
    if not joints:
        return None
    t, tau, applied = arrays["t"], arrays["tau"], arrays["tau_applied"]
    q, dq = arrays["q"], arrays["dq"]
    effort, position, velocity = [], [], []
    for arm_no, name, k, arm, j in joints:
        limit = float(arm.effort_limit[j])
        if np.isfinite(limit):
            at = (np.abs(tau[:, k]) > limit) & (np.abs(applied[:, k]) >= limit)
            effort.append({"arm": arm_no, "joint": name, "limit_Nm": limit, "saturated_fraction": float(at.mean())})
        lower, upper = arm.position_limits[0][j], arm.position_limits[1][j]
        ex = _excursion(q[:, k], t, lower, upper)
        if ex is not None:
            position.append({"arm": arm_no, "joint": name, "lower_deg": math.degrees(lower),
                             "upper_deg": math.degrees(upper), "first_time_s": ex[0],
                             "worst_excursion_deg": math.degrees(ex[1])})
        vmax = float(arm.velocity_limit[j])
        ex = _excursion(dq[:, k], t, -vmax, vmax) if np.isfinite(vmax) else None
        if ex is not None:
            velocity.append({"arm": arm_no, "joint": name, "limit_rad_s": vmax, "first_time_s": ex[0],
                             "worst_excursion_rad_s": ex[1]})
    return {"effort": effort, "position": position, "velocity": velocity}


def limit_warnings(limits: Mapping[str, Any] | None) -> list[str]:
    """One warning line per kind of limit a run met (:func:`limit_summary`): saturated drives, joints beyond
    their position or velocity limits; none for a run within them."""
    if not limits:
        return []
    out = []
    sat = [e for e in limits["effort"] if e["saturated_fraction"] > 0]
    if sat:
        out.append("effort limits: the drives saturated (the command clipped to the URDF's <limit effort>) at "
                   + ", ".join(f"arm {e['arm']} {e['joint']} (±{e['limit_Nm']:g} N m) in "
                               f"{100 * e['saturated_fraction']:.3g} % of the control samples" for e in sat)
                   + "; summary.json's limits.effort")
    if limits["position"]:
        out.append("position limits: " + ", ".join(
            f"arm {e['arm']} {e['joint']} left [{e['lower_deg']:g}, {e['upper_deg']:g}]° at t = "
            f"{e['first_time_s']:.3f} s, by up to {e['worst_excursion_deg']:.3g}°" for e in limits["position"])
            + "; summary.json's limits.position")
    if limits["velocity"]:
        out.append("velocity limits (reported, not enforced): " + ", ".join(
            f"arm {e['arm']} {e['joint']} beyond ±{e['limit_rad_s']:g} rad/s at t = {e['first_time_s']:.3f} s, "
            f"by up to {e['worst_excursion_rad_s']:.3g} rad/s" for e in limits["velocity"])
            + "; summary.json's limits.velocity")
    return out


def start_notes(chosen: Mapping[str, Any] | None) -> list[str]:
    """One line per arm whose start the build chose (no ``q_home`` given): the ``q_home`` in degrees, as a
    scenario line to paste."""
    return [f"start chosen: --set {field}='[{', '.join(f'{v:.4f}' for v in q)}]' (q_home not given: inverse "
            "kinematics within the URDF's joint limits, the branch farthest from singular along the task)"
            for field, q in (chosen or {}).items()]


def run_experiment(experiment: Experiment, *, progress: Callable[[float], None] | None = None) -> RunResult:
    """Simulate a built experiment and measure it."""
    sc = experiment.scenario
    start = time.perf_counter()
    sensors = SensorNoise(q=sc.sensors.q, dq=sc.sensors.dq, h=sc.sensors.h)
    traj = simulate(experiment.plant, experiment.controller, sc.duration, sensors=sensors,
                    sensor_model=build_sensor_model(sc), seed=sc.seed, progress=progress, engine=experiment.engine,
                    switch=experiment.switch)
    arrays = traj.arrays()
    measured = sc.sensors.indexes_from == "measured"  # as a laboratory must: from its sensors
    indexes = performance_indexes(measured_arrays(arrays) if measured else arrays, t_r=sc.t_r)
    rec = experiment.synthesis
    validity = lpv_validity(arrays, *rec.bounds, columns=rec.rho_indices) if rec.kind == "lpv" else None
    return RunResult(
        scenario=sc, nominal=experiment.nominal, truth=experiment.truth, trajectory=traj,
        synthesis=experiment.synthesis, path_check=experiment.path_check, indexes=indexes, validity=validity,
        versions=software_versions(), elapsed_s=time.perf_counter() - start, engine=experiment.engine,
        fault=fault_summary(sc, arrays), plant_step=experiment.plant_step,
        limits=limit_summary(experiment.truth, arrays), chosen_start=experiment.chosen_start,
        self_motion=_self_motion(experiment, arrays),
    )


def _self_motion(experiment: Experiment, arrays) -> dict | None:
    """The self-motion arrays of a run of redundant arms (``None`` otherwise); the posture error is taken against
    the posture law's reference, or the start configuration without one."""
    if not experiment.truth.redundant:
        return None
    from coopmanip.model.redundancy import self_motion_arrays

    posture = experiment.controller.posture
    q_ref = posture.reference if posture is not None else arrays["q"][0]
    return self_motion_arrays(experiment.truth, arrays["q"], arrays["dq"], q_ref)


def run_scenario(
    scenario: Scenario, *, progress: Callable[[float], None] | None = None, cache_dir: Path | None = None
) -> RunResult:
    """Build and run ``scenario``; ``progress(t)`` is called after every control instant.

    One run of the scenario's own plant: an ``[uncertainty]`` table is ignored (it is
    a campaign's, :mod:`coopmanip.campaign`).

    Raises ``ScenarioError``, ``TaskPathError``, ``SynthesisError``, ``SystemError_``
    or ``SimulationError`` with a message naming what failed.
    """
    return run_experiment(build_experiment(scenario, cache_dir=cache_dir), progress=progress)
