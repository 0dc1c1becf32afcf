"""From a scenario to the objects of one experiment: the one build sequence.

:func:`build_design` makes the nominal system and the task, checks the task path and
designs the position law (what ``coopmanip synthesize`` prints);
:func:`build_experiment` adds the true system, the plant and the controller (what
``coopmanip run`` simulates and ``coopmanip campaign`` perturbs). Every command builds
through these two, so they check the same things over the same horizon.

The controllers see the **nominal** system (no friction, nominal masses); the plant
integrates the **true** system (joint friction and parameter error of
``[plant]``, SPEC §1). Before anything is synthesised the task path is checked over
the task and the run, whichever is longer: every pose along it must be reachable by
every arm with the arm Jacobian's smallest singular value above ``task.min_sigma``
(:func:`check_task_path`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.controllers.compensation import FrictionCompensation
from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw
from coopmanip.experiments.scenario import Scenario, ScenarioError
from coopmanip.experiments.synthesis import SynthesisRecord, synthesize
from coopmanip.model.arm import Arm, KinematicsError, tip_jacobian
from coopmanip.model.system import CooperativeSystem, RigidObject, joint_state
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.plant import Plant
from coopmanip.presets import paper_disturbance
from coopmanip.simulation import SensorModel
from coopmanip.task import QuinticTask

__all__ = [
    "TaskPathError",
    "PathCheck",
    "Design",
    "Experiment",
    "nominal_system",
    "plant_system",
    "build_task",
    "check_task_path",
    "build_disturbance",
    "build_controller",
    "build_compensation",
    "build_sensor_model",
    "build_design",
    "build_experiment",
]

#: Path sampling for :func:`check_task_path`: one pose every 5 ms of the run.
PATH_CHECK_STEP = 0.005


class TaskPathError(ValueError):
    """The task path leaves an arm's workspace or comes near a singularity (names time and arm)."""


# --- systems ----------------------------------------------------------------------------------


def nominal_system(scenario: Scenario) -> CooperativeSystem:
    """The model the controllers use: geometry and nominal inertia, no friction."""
    spec = scenario.system
    mask = spec.passive_mask
    if spec.arms is None:  # preset "uarm2"
        base = uarm2_system()
        arms, obj, elbows = base.arms, base.obj, base.elbows
    else:
        arms = tuple(
            Arm(lengths=a.lengths, masses=a.masses, com=a.com, inertias=a.inertias,
                base=(a.base[0], a.base[1], np.radians(a.base[2])))
            for a in spec.arms
        )
        obj = RigidObject(
            spec.object.mass, spec.object.inertia,
            grasps=tuple((g[0], g[1], np.radians(g[2])) for g in spec.object.grasps),
        )
        elbows = tuple(spec.elbows) if spec.elbows is not None else ()
    offsets = np.cumsum([0] + [a.n for a in arms])
    arms = tuple(
        dataclasses.replace(a, passive=tuple(mask[offsets[i]: offsets[i + 1]]), viscous=(), coulomb=())
        for i, a in enumerate(arms)
    )
    return CooperativeSystem(arms=arms, obj=obj, gravity=tuple(spec.gravity), elbows=elbows)


def _per_joint(value, n_q: int) -> np.ndarray:
    return np.full(n_q, float(value)) if np.isscalar(value) else np.asarray(value, dtype=float)


def plant_system(scenario: Scenario, nominal: CooperativeSystem | None = None) -> CooperativeSystem:
    """The truth the plant integrates: nominal geometry, scaled inertia, joint friction (the passive
    joints' own where ``[plant]`` sets it), actuator deadzones."""
    nominal = nominal or nominal_system(scenario)
    p = scenario.plant
    viscous, coulomb = _per_joint(p.viscous, nominal.n_q), _per_joint(p.coulomb, nominal.n_q)
    deadzone = _per_joint(p.deadzone, nominal.n_q)
    passive = nominal.passive
    if p.passive_viscous is not None:
        viscous[passive] = p.passive_viscous
    if p.passive_coulomb is not None:
        coulomb[passive] = p.passive_coulomb
    arms = tuple(
        dataclasses.replace(
            a,
            masses=tuple(np.asarray(a.masses) * p.mass_scale),
            inertias=tuple(np.asarray(a.inertias) * p.inertia_scale),
            viscous=tuple(viscous[sl]),
            coulomb=tuple(coulomb[sl]),
            coulomb_velocity=p.coulomb_velocity,
            deadzone=tuple(deadzone[sl]),
        )
        for a, sl in zip(nominal.arms, nominal.slices)
    )
    o = nominal.obj
    obj = RigidObject(o.mass * p.object_mass_scale, o.inertia * p.object_mass_scale, o.grasps)
    return CooperativeSystem(arms=arms, obj=obj, gravity=nominal.gravity, elbows=nominal.elbows)


def build_task(scenario: Scenario) -> QuinticTask:
    """The quintic straight-line task, orientations converted from degrees."""
    t = scenario.task
    to_si = lambda x: (x[0], x[1], np.radians(x[2]))  # noqa: E731
    return QuinticTask(to_si(t.x_start), to_si(t.x_end), t.duration)


# --- task path --------------------------------------------------------------------------------


@dataclass(frozen=True)
class PathCheck:
    """Smallest arm-Jacobian singular value along the path, per arm, and where it occurs."""

    min_sigma: tuple[float, ...]
    at_time: tuple[float, ...]
    threshold: float
    samples: int

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def check_task_path(system: CooperativeSystem, task: QuinticTask, *, duration: float, min_sigma: float) -> PathCheck:
    """Check every pose of the desired path over ``[0, duration]`` (one every 5 ms; the build
    checks the whole task, however short the run).

    Raises :class:`TaskPathError` naming the time, the arm and the pose when a grasp
    is out of reach or an arm's smallest Jacobian singular value drops below
    ``min_sigma``.
    """
    times = np.linspace(0.0, duration, max(2, int(np.ceil(duration / PATH_CHECK_STEP)) + 1))
    poses = task.reference(times)[0]
    best = np.full(system.m, np.inf)
    where = np.zeros(system.m)
    q = None
    for t, x in zip(times, poses):
        try:
            q = joint_state(system, x, q_near=q, min_sigma=min_sigma)
        except KinematicsError as err:
            raise TaskPathError(
                f"task path at t = {t:.3f} s, object pose ({x[0]:.4f} m, {x[1]:.4f} m, "
                f"{np.degrees(x[2]):.2f}°): {err}"
            ) from None
        for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
            s = float(np.linalg.svd(tip_jacobian(arm, q[sl]), compute_uv=False)[-1])
            if s < best[i]:
                best[i], where[i] = s, t
    return PathCheck(tuple(map(float, best)), tuple(map(float, where)), float(min_sigma), len(times))


def build_disturbance(scenario: Scenario, system: CooperativeSystem):
    """``t ↦ τ_d`` (n_q), or ``None`` for no disturbance."""
    d = scenario.disturbance
    if d.kind == "none" or d.scale == 0:
        return None
    if system.m != 2 or system.n_q != 6:
        raise ScenarioError(
            f"disturbance.kind: 'paper' is defined for two 3-joint arms (n_q = 6), this system has "
            f"n_q = {system.n_q}; use kind = 'none'"
        )
    return paper_disturbance(scale=d.scale)


# --- controller and the build sequence ------------------------------------------------------


def build_compensation(scenario: Scenario, nominal: CooperativeSystem) -> FrictionCompensation | None:
    """The controller's friction feedforward of ``[compensation]`` (``None`` when disabled)."""
    c = scenario.compensation
    if not c.enabled:
        return None
    return FrictionCompensation.for_joints(nominal.n_q, viscous=c.viscous, coulomb=c.coulomb,
                                           coulomb_velocity=c.coulomb_velocity, velocity=c.velocity)


def build_controller(
    scenario: Scenario, nominal: CooperativeSystem, task: QuinticTask, synthesis: SynthesisRecord
) -> CooperativeController:
    """The sampled cooperative controller: the designed position law + optional squeeze law + the
    friction compensation."""
    law = synthesis.law()
    sq = scenario.squeeze
    squeeze = SqueezeLaw(np.asarray(sq.gain, float), np.asarray(sq.desired, float)) if sq.enabled else None
    return CooperativeController(
        system=nominal, task=task, law=law, squeeze=squeeze, dt=scenario.simulation.dt, name=scenario.name or "run",
        compensation=build_compensation(scenario, nominal),
    )


def build_sensor_model(scenario: Scenario) -> SensorModel:
    """Encoder resolution and sensor filters of ``[sensors]``."""
    s = scenario.sensors
    return SensorModel(encoder_counts=s.encoder_counts or 0, velocity_cutoff=s.velocity_filter,
                       wrench_cutoff=s.wrench_filter)


@dataclass(frozen=True)
class Design:
    """The first half of the build: nominal model, task, its path check and the position law's design."""

    scenario: Scenario
    nominal: CooperativeSystem
    task: QuinticTask
    path_check: PathCheck
    synthesis: SynthesisRecord


def build_design(scenario: Scenario, *, cache_dir: Path | None = None) -> Design:
    """Nominal system and task of ``scenario``, the task path checked over ``[0, max(T, run)]``, and the design.

    Raises :class:`TaskPathError`, :class:`ScenarioError` or ``SynthesisError`` with a
    message naming what to change.
    """
    nominal = nominal_system(scenario)
    task = build_task(scenario)
    path = check_task_path(nominal, task, duration=max(task.duration, scenario.duration),
                           min_sigma=scenario.task.min_sigma)
    return Design(scenario, nominal, task, path, synthesize(scenario, nominal, task, cache_dir=cache_dir))


@dataclass(frozen=True)
class Experiment:
    """Everything one run needs, built from a scenario."""

    scenario: Scenario
    nominal: CooperativeSystem
    truth: CooperativeSystem
    plant: Plant
    task: QuinticTask
    path_check: PathCheck
    synthesis: SynthesisRecord
    controller: CooperativeController


def build_experiment(scenario: Scenario, *, cache_dir: Path | None = None) -> Experiment:
    """:func:`build_design`, then the true system, the plant and the controller of ``scenario``.

    Raises :class:`TaskPathError`, :class:`ScenarioError`, ``SynthesisError`` or
    ``SystemError_`` with a message naming what to change.
    """
    d = build_design(scenario, cache_dir=cache_dir)
    truth = plant_system(scenario, d.nominal)
    controller = build_controller(scenario, d.nominal, d.task, d.synthesis)
    plant = Plant(truth, disturbance=build_disturbance(scenario, truth))
    return Experiment(scenario, d.nominal, truth, plant, d.task, d.path_check, d.synthesis, controller)
