"""From a scenario to the objects of one experiment: the one build sequence.

:func:`build_design` makes the nominal system and the task, checks the task path and
designs the position law (what ``coopmanip synthesize`` prints);
:func:`build_experiment` adds the true system, the plant and the controller (what
``coopmanip run`` simulates and ``coopmanip campaign`` perturbs). Every command builds
through these two, so they check the same things over the same horizon.

The controllers see the **nominal** system (no friction, nominal masses); the plant
integrates the **true** system (joint friction and parameter error of
``[plant]``, SPEC §1; for arms from URDF the error is written into each arm's URDF
text, :meth:`coopmanip.model.urdf.UrdfArm.with_parameter_error`). Before anything is
synthesised the task path is checked over the task and the run, whichever is longer:
every pose along it must be reachable by every arm with the arm Jacobian's smallest
singular value above ``task.min_sigma``, and in space keep its pitch ``task.pitch_margin``
away from ±90° (:func:`check_task_path`); the start configuration must lie within the URDF's
position limits (:func:`check_start_limits`), and an arm from URDF without ``q_home`` gets the
start :func:`choose_q_home` finds (SPEC §8).

Planar analytic arms on a straight-line task run on the compiled kernels; everything
else (arms from URDF, spatial systems, waypoint paths) on the numpy reference engine
(:attr:`Experiment.engine`). A bad arm description (a missing or malformed URDF, an
unknown frame or joint, a non-revolute joint, an arm that is not six joints) is a
:class:`ScenarioError` naming the arm's field, e.g. ``system.arms[1].tip_frame``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coopmanip.controllers.compensation import FrictionCompensation
from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw
from coopmanip.controllers.faults import ControllerSwitch, recovery_controller
from coopmanip.experiments.scenario import BUNDLED_ARMS, Scenario, ScenarioError
from coopmanip.experiments.synthesis import SynthesisRecord, synthesize
from coopmanip.model.arm import Arm, KinematicsError
from coopmanip.model.objects import PITCH_MARGIN, SpatialObject, pitch_limit
from coopmanip.model.redundancy import PostureLaw
from coopmanip.model.system import CooperativeSystem, RigidObject, SystemError_, joint_state
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.plant import ActuatorFault, Plant, PlantStep, WindowedSineDisturbance, task_poses
from coopmanip.presets import paper_disturbance
from coopmanip.simulation import SensorModel, choose_engine
from coopmanip.task import QuinticTask, Task, WaypointTask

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
    "urdf_text",
    "effort_disturbance",
    "EFFORT_FRACTION",
    "build_controller",
    "build_compensation",
    "build_sensor_model",
    "build_design",
    "build_experiment",
    "design_inputs",
    "choose_q_home",
    "check_start_limits",
    "with_start",
    "chosen_starts",
    "within_limits",
    "START_SEEDS",
]

#: Path sampling for :func:`check_task_path`: one pose every 5 ms of the run.
PATH_CHECK_STEP = 0.005


class TaskPathError(ValueError):
    """The task path leaves an arm's workspace or comes near a singularity (names time and arm)."""


# --- systems ----------------------------------------------------------------------------------


def nominal_system(scenario: Scenario) -> CooperativeSystem:
    """The model the controllers use: geometry and nominal inertia, no friction."""
    spec = scenario.system
    if spec.spatial:
        return _spatial_system(scenario)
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


def _pose_si(values) -> tuple[float, ...]:
    """``[x, y, z m, roll, pitch, yaw deg]`` → m and rad."""
    return (*map(float, values[:3]), *np.radians(values[3:6]))


def urdf_text(scenario: Scenario, i: int) -> str:
    """The URDF text of arm ``i`` (0-based): a bundled robot's, or the file's
    (:func:`coopmanip.model.urdf.read_urdf`: size, binary data and links refused naming the field)."""
    from coopmanip.model.urdf import UrdfError, read_urdf
    from coopmanip.robots import bundled_urdf

    a = scenario.system.arms[i]
    if a.urdf in BUNDLED_ARMS:
        return bundled_urdf(a.urdf)
    try:
        return read_urdf(a.urdf)
    except UrdfError as err:
        raise ScenarioError(f"system.arms[{i}].{err}") from None


# --- the start configuration (SPEC §8) --------------------------------------------------------

#: The automatic start (:func:`choose_q_home`) seeds Newton's inverse kinematics at the URDF's zero and at
#: the first ``START_SEEDS`` points of the Halton sequence (bases 2, 3, 5, 7, 11, 13) scaled into each joint's
#: position limits clipped to [−180°, 180°]: a deterministic set covering the branches of a six-joint arm.
START_SEEDS = 48
#: The automatic start scores each branch along the task path sampled every ``START_PATH_STEP`` s (IK by
#: continuity, as :func:`check_task_path` does at its 5 ms).
START_PATH_STEP = 0.02
_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37)
_start_memo: dict[str, tuple[float, ...]] = {}


def _halton(count: int, dims: int) -> np.ndarray:
    """The first ``count`` points (from index 1) of the Halton sequence in ``[0, 1)^dims``."""
    out = np.zeros((count, dims))
    for d in range(dims):
        base = _PRIMES[d % len(_PRIMES)]
        for k in range(count):
            f, i, x = 1.0, k + 1, 0.0
            while i:
                f /= base
                x += f * (i % base)
                i //= base
            out[k, d] = x
    return out


def _into_limits(q, lower, upper) -> np.ndarray | None:
    """``q`` with each angle moved by whole turns to its value nearest 0 within ``[lower, upper]``, or ``None``
    if some angle has no such value."""
    q = np.asarray(q, dtype=float)
    wrapped = (q + np.pi) % (2 * np.pi) - np.pi
    out = wrapped.copy()
    for j in range(q.size):
        if not lower[j] <= out[j] <= upper[j]:
            turns = np.ceil((lower[j] - out[j]) / (2 * np.pi)) if out[j] < lower[j] else -np.ceil(
                (out[j] - upper[j]) / (2 * np.pi))
            out[j] += 2 * np.pi * turns
        if not lower[j] - 1e-12 <= out[j] <= upper[j] + 1e-12:
            return None
    return out


def within_limits(arm, q) -> int | None:
    """The first joint (0-based) of ``arm`` whose angle in ``q`` is outside its position limits, or ``None``
    (always ``None`` for an arm without limits)."""
    if not hasattr(arm, "position_limits"):
        return None
    lower, upper = arm.position_limits
    q = np.asarray(q, dtype=float)
    bad = np.flatnonzero((q < lower - 1e-9) | (q > upper + 1e-9))
    return int(bad[0]) if bad.size else None


def _branch_score(arm, targets: np.ndarray, q0: np.ndarray) -> tuple[bool, float]:
    """``(within the limits all along, smallest tip-Jacobian singular value)`` of the branch through ``q0``:
    inverse kinematics continued along ``targets``; ``(False, -inf)`` if it loses the path."""
    q, inside, smallest = q0, True, np.inf
    for k, T in enumerate(targets):
        if k:
            try:
                q = arm.inverse_kinematics(T, q_near=q)
            except (KinematicsError, np.linalg.LinAlgError):
                return False, -np.inf
        inside = inside and within_limits(arm, q) is None
        smallest = min(smallest, float(np.linalg.svd(arm.tip_jacobian(q), compute_uv=False)[-1]))
    return inside, smallest


def choose_q_home(arm, targets: np.ndarray, *, field: str = "system.arms[i]") -> np.ndarray:
    """The start configuration of ``arm`` (rad) when its ``q_home`` is not given (SPEC §8).

    Newton's inverse kinematics of the start tip pose ``targets[0]`` from the URDF's zero and the
    :data:`START_SEEDS` Halton seeds in the joint limits; the solutions within the position limits
    (each angle by whole turns nearest 0), distinct; among them the branch that stays within the limits
    along ``targets`` (the tip transforms along the task path) and whose smallest arm-Jacobian singular value
    along it is largest (the first found on a tie: deterministic). :class:`ScenarioError` naming
    ``field``'s ``q_home`` when no seed reaches the start within the limits.
    """
    lower, upper = arm.position_limits
    lo, hi = np.maximum(lower, -np.pi), np.minimum(upper, np.pi)
    seeds = np.vstack([np.zeros(arm.n), lo + (hi - lo) * _halton(START_SEEDS, arm.n)])
    solutions: list[np.ndarray] = []
    for seed in seeds:
        try:
            q = arm.inverse_kinematics(targets[0], q_near=seed)
        except (KinematicsError, np.linalg.LinAlgError):
            continue
        q = _into_limits(q, lower, upper)
        if q is not None and not any(np.allclose(q, other, atol=1e-6) for other in solutions):
            solutions.append(q)
    if not solutions:
        raise ScenarioError(f"{field}.q_home: not given, and the inverse kinematics of the task's start pose found "
                            f"no configuration within the URDF's joint limits from {len(seeds)} seeds; move the "
                            "task's start pose (task.x_start, task.waypoints) or the arm's base, or give q_home (deg)")
    scores = [_branch_score(arm, targets, q) for q in solutions]
    best = max(range(len(solutions)), key=lambda k: (scores[k][0], scores[k][1], -k))
    return solutions[best]


def _start_targets(scenario: Scenario, obj: SpatialObject, i: int) -> np.ndarray:
    """Arm ``i``'s tip transforms along the task path, one every :data:`START_PATH_STEP` s over the horizon the
    build checks (the task and the run, whichever is longer)."""
    task = build_task(scenario)
    duration = max(task.duration, scenario.duration)
    times = np.linspace(0.0, duration, max(2, int(np.ceil(duration / START_PATH_STEP)) + 1))
    return np.array([obj.grasp_targets(x)[i] for x in task.reference(times)[0]])


def _start_key(scenario: Scenario, i: int, text: str) -> str:
    import hashlib

    parts = scenario.model_dump_json(include={"task", "simulation"}) + repr(scenario.duration)
    a = scenario.system.arms[i]
    body = "\0".join([parts, text, str(a.tip_frame), repr(a.joints), repr(a.locked), repr(a.base), repr(i),
                       scenario.system.object.model_dump_json()])
    return hashlib.sha256(body.encode()).hexdigest()


def with_start(scenario: Scenario, nominal: CooperativeSystem) -> Scenario:
    """``scenario`` with every URDF arm's ``q_home`` (deg) that it leaves out filled with the start
    configuration the build chose (:func:`choose_q_home`): what the run's resolved scenario records."""
    arms = scenario.system.arms
    if arms is None or all(a.urdf is None or a.q_home is not None for a in arms):
        return scenario
    filled = [a if a.urdf is None or a.q_home is not None else
              a.model_copy(update={"q_home": [float(v) for v in np.degrees(arm.q_home)]})
              for a, arm in zip(arms, nominal.arms)]
    return scenario.model_copy(update={"system": scenario.system.model_copy(update={"arms": filled})})


def chosen_starts(scenario: Scenario, nominal: CooperativeSystem) -> dict[str, list[float]]:
    """``{"system.arms[i].q_home": [deg …]}`` for each URDF arm whose start the build chose (no q_home given)."""
    arms = scenario.system.arms or ()
    return {f"system.arms[{i}].q_home": [round(float(v), 4) for v in np.degrees(arm.q_home)]
            for i, (a, arm) in enumerate(zip(arms, nominal.arms)) if a.urdf is not None and a.q_home is None}


def check_start_limits(scenario: Scenario, system: CooperativeSystem, x0) -> None:
    """Refuse a start configuration outside the URDF's position limits (SPEC §8): each arm's ``q_home`` and the
    inverse kinematics' solution at the task's start pose ``x0``, naming ``system.arms[i].q_home`` and the
    joint."""
    if not any(hasattr(arm, "position_limits") for arm in system.arms):
        return
    q = joint_state(system, x0)
    for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
        if not hasattr(arm, "position_limits"):
            continue
        for what, values in (("q_home", np.asarray(arm.q_home)), ("the start configuration", q[sl])):
            j = within_limits(arm, values)
            if j is None:
                continue
            lower, upper = np.degrees(arm.position_limits[0][j]), np.degrees(arm.position_limits[1][j])
            how = "" if what == "q_home" else (" (the inverse kinematics of the task's start pose from q_home, "
                                               f"q = {np.round(np.degrees(q[sl]), 2).tolist()}°)")
            raise ScenarioError(
                f"system.arms[{i}].q_home: {what}{how} puts joint {arm.joints[j]!r} at "
                f"{np.degrees(values[j]):.2f}°, outside its URDF position limits [{lower:g}, {upper:g}]°; give a "
                "q_home within the limits (on a branch that holds the task's start pose), or leave q_home out to "
                "have it chosen")


def _spatial_system(scenario: Scenario) -> CooperativeSystem:
    """Arms from URDF (SPEC §5) holding a spatial object; each arm error names its table. An arm without
    ``q_home`` gets the start :func:`choose_q_home` chooses along the task path."""
    from coopmanip.model.urdf import UrdfArm, UrdfError

    spec = scenario.system
    mask = spec.passive_mask
    o = spec.object
    obj = SpatialObject(o.mass, o.inertia_tensor(), tuple(_pose_si(g) for g in o.grasps))
    arms, start = [], 0
    for i, a in enumerate(spec.arms):
        field = f"system.arms[{i}]"
        n = a.n_joints
        text = urdf_text(scenario, i)
        try:
            arm = UrdfArm(text, a.tip_frame, tuple(a.joints), base=_pose_si(a.base),
                          passive=tuple(mask[start: start + n]),
                          q_home=tuple(np.radians(a.q_home)) if a.q_home is not None else (), locked=a.locked)
        except UrdfError as err:
            raise ScenarioError(f"{field}.{str(err).splitlines()[0]}") from None
        if a.q_home is None and arm.n >= 6 and len(o.grasps) == len(spec.arms):
            key = _start_key(scenario, i, text)
            if key not in _start_memo:
                _start_memo[key] = tuple(choose_q_home(arm, _start_targets(scenario, obj, i), field=field))
            arm = dataclasses.replace(arm, q_home=_start_memo[key])
        if not np.linalg.eigvalsh(arm.terms(arm.q_home, np.zeros(arm.n), spec.gravity).M)[0] > 0:
            raise ScenarioError(f"{field}.urdf: the joint-space inertia M(q) is singular at q_home: a joint moves "
                                "no mass (give the links moved by each joint an <inertial>)")
        if arm.n < 6:
            raise ScenarioError(
                f"{field}.joints: {arm.n} joints ({', '.join(arm.joints)}); a spatial cooperative system needs arms "
                "of at least six joints (paper eq. 1: each arm Jacobian of full rank 6, the object's DOF); name six "
                "or more joints from the URDF root to tip_frame"
            )
        arms.append(arm)
        start += n
    return CooperativeSystem(arms=tuple(arms), obj=obj, gravity=tuple(spec.gravity))


def _per_joint(value, n_q: int) -> np.ndarray:
    return np.full(n_q, float(value)) if np.isscalar(value) else np.asarray(value, dtype=float)


def plant_system(scenario: Scenario, nominal: CooperativeSystem | None = None) -> CooperativeSystem:
    """The truth the plant integrates: nominal geometry, scaled inertia, joint friction (the passive
    joints' own where ``[plant]`` sets it), actuator deadzones.

    Arms from URDF: every link's mass and inertia tensor scaled in the URDF text
    (``UrdfArm.with_parameter_error``), so ``model.json`` can record the text the plant used.
    """
    nominal = nominal or nominal_system(scenario)
    p = scenario.plant
    viscous, coulomb = _per_joint(p.viscous, nominal.n_q), _per_joint(p.coulomb, nominal.n_q)
    deadzone = _per_joint(p.deadzone, nominal.n_q)
    passive = np.asarray(nominal.passive, bool)
    if p.passive_viscous is not None:
        viscous[passive] = p.passive_viscous
    if p.passive_coulomb is not None:
        coulomb[passive] = p.passive_coulomb
    friction = lambda sl: dict(viscous=tuple(viscous[sl]), coulomb=tuple(coulomb[sl]),  # noqa: E731
                               coulomb_velocity=p.coulomb_velocity, deadzone=tuple(deadzone[sl]))
    o = nominal.obj
    if isinstance(o, SpatialObject):
        arms = tuple(
            dataclasses.replace(a.with_parameter_error(mass_scale=p.mass_scale, inertia_scale=p.inertia_scale),
                                **friction(sl))
            for a, sl in zip(nominal.arms, nominal.slices)
        )
        obj = SpatialObject(o.mass * p.object_mass_scale, np.asarray(o.inertia) * p.object_mass_scale, o.grasps)
        return CooperativeSystem(arms=arms, obj=obj, gravity=nominal.gravity)
    arms = tuple(
        dataclasses.replace(
            a,
            masses=tuple(np.asarray(a.masses) * p.mass_scale),
            inertias=tuple(np.asarray(a.inertias) * p.inertia_scale),
            **friction(sl),
        )
        for a, sl in zip(nominal.arms, nominal.slices)
    )
    obj = RigidObject(o.mass * p.object_mass_scale, o.inertia * p.object_mass_scale, o.grasps)
    return CooperativeSystem(arms=arms, obj=obj, gravity=nominal.gravity, elbows=nominal.elbows)


def build_task(scenario: Scenario) -> Task:
    """The quintic straight line or the waypoint path (:mod:`coopmanip.task`), angles in radians."""
    t = scenario.task

    def to_si(x):
        return (x[0], x[1], np.radians(x[2])) if len(x) == 3 else _pose_si(x)

    if t.waypoints is not None:
        return WaypointTask(tuple(to_si(p) for p in t.waypoints), tuple(t.times), timing=t.timing)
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


def _pose_text(x) -> str:
    x = np.asarray(x, dtype=float)
    if x.size == 3:
        return f"({x[0]:.4f} m, {x[1]:.4f} m, {np.degrees(x[2]):.2f}°)"
    return (f"position ({x[0]:.4f}, {x[1]:.4f}, {x[2]:.4f}) m, roll-pitch-yaw "
            f"({', '.join(f'{a:.2f}' for a in np.degrees(x[3:6]))})°")


def check_task_path(system: CooperativeSystem, task: Task, *, duration: float, min_sigma: float,
                    pitch_margin: float = PITCH_MARGIN, cache_dir: Path | None = None) -> PathCheck:
    """Check every pose of the desired path over ``[0, duration]`` (one every 5 ms; the build
    checks the whole task, however short the run).

    Raises :class:`TaskPathError` naming the time, the arm and the pose when a grasp
    is out of reach or an arm's smallest Jacobian singular value drops below
    ``min_sigma``, and, in space, the time when the object's pitch comes within
    ``pitch_margin`` (rad) of ±90°, where the Euler-rate map E(φ) is singular (SPEC §5).
    With ``cache_dir`` the answer (a check or a refusal) is looked up in and stored to the
    disk cache of :mod:`coopmanip.experiments.path_cache`, keyed on the system, the sampled
    poses and the thresholds.
    """
    from coopmanip.experiments.path_cache import load_path_check, path_key, store_path_check

    times = np.linspace(0.0, duration, max(2, int(np.ceil(duration / PATH_CHECK_STEP)) + 1))
    poses = task.reference(times)[0]
    key = None if cache_dir is None else path_key(system, task, times, poses, min_sigma=min_sigma,
                                                  pitch_margin=pitch_margin)
    stored = None if key is None else load_path_check(cache_dir, key)
    if stored is not None:
        if stored.get("error") is not None:
            raise TaskPathError(stored["error"])
        c = stored["check"]
        return PathCheck(tuple(map(float, c["min_sigma"])), tuple(map(float, c["at_time"])), float(c["threshold"]),
                         int(c["samples"]))
    try:
        check = _check_poses(system, task, times, poses, min_sigma=min_sigma, pitch_margin=pitch_margin)
    except TaskPathError as err:
        if key is not None:
            store_path_check(cache_dir, key, {"error": str(err)})
        raise
    if key is not None:
        store_path_check(cache_dir, key, {"check": {k: list(v) if isinstance(v, tuple) else v
                                                    for k, v in check.to_dict().items()}})
    return check


def _check_poses(system: CooperativeSystem, task: Task, times: np.ndarray, poses: np.ndarray, *, min_sigma: float,
                 pitch_margin: float) -> PathCheck:
    """:func:`check_task_path` on the sampled ``poses`` at ``times``, without the cache."""
    best = np.full(system.m, np.inf)
    where = np.zeros(system.m)
    q = None
    for t, x in zip(times, poses):
        if system.n == 6 and abs(x[4]) > pitch_limit(pitch_margin):
            raise TaskPathError(
                f"task path at t = {t:.3f} s, object pose {_pose_text(x)}: pitch within "
                f"{np.degrees(pitch_margin):.0f}° of ±90°, where the Euler-rate map E(φ) is singular (SPEC §5); "
                f"keep |pitch| ≤ {90 - np.degrees(pitch_margin):.0f}° along the path (task.waypoints, task.x_end)"
            )
        try:
            q = joint_state(system, x, q_near=q, min_sigma=min_sigma)
        except KinematicsError as err:
            where = "task.waypoints" if isinstance(task, WaypointTask) else "task.x_start, task.x_end"
            raise TaskPathError(f"task path at t = {t:.3f} s, object pose {_pose_text(x)}: {err}; move the path "
                                f"({where}) or the arms' bases, or lower task.min_sigma") from None
        except np.linalg.LinAlgError:  # Newton's step from a singular seed (e.g. q_home = 0: a stretched UR5e)
            seed = "each arm's q_home (system.arms[i].q_home)" if q is None else "the path's previous pose"
            raise TaskPathError(f"task path at t = {t:.3f} s, object pose {_pose_text(x)}: the inverse kinematics met "
                                f"a singular arm Jacobian on its way from {seed}; give every arm a q_home on the "
                                "branch that holds this pose, away from singular configurations") from None
        for i, (arm, sl) in enumerate(zip(system.arms, system.slices)):
            s = float(np.linalg.svd(arm.tip_jacobian(q[sl]), compute_uv=False)[-1])
            if s < best[i]:
                best[i], where[i] = s, t
    return PathCheck(tuple(map(float, best)), tuple(map(float, where)), float(min_sigma), len(times))


#: Amplitude of the "effort" disturbance: 1 % of each joint's URDF effort limit (times the paper's
#: relative pattern, so 1–2 %): UR5e 1.5–3 N m at the 150 N m joints, 0.28–0.56 N m at the 28 N m
#: wrists, about 10 % of the gravity torques at the shoulders and elbows (our choice).
EFFORT_FRACTION = 0.01
#: The paper's τ_d (§6) in units of 0.01 N m, per arm: (1, −1, −1) and (2, 2, 1); arm k uses
#: pattern k mod 2, joints 4–6 repeat joints 1–3. Frequencies 4π, 5π, 6π rad/s likewise.
_EFFORT_PATTERN = ((1.0, -1.0, -1.0), (2.0, 2.0, 1.0))
_EFFORT_FREQUENCY = (4 * math.pi, 5 * math.pi, 6 * math.pi)
#: Window width (s²) of the paper's τ_d, exp(−(t − t_c)²/8); the centre is the task's mid-time.
_EFFORT_WIDTH = 8.0


def effort_disturbance(efforts, *, joints, center: float, scale: float = 1.0) -> WindowedSineDisturbance:
    """Windowed sines scaled to the robot (the form of paper §6's τ_d, module constants), ``joints`` the joint count
    of each arm (the arms may differ):

    ``τ_d,j = scale · EFFORT_FRACTION · effort_j · p_j · exp(−(t − center)²/8) sin(ω_j t)``.
    """
    efforts = np.asarray(efforts, dtype=float)
    p = np.concatenate([np.resize(_EFFORT_PATTERN[k % 2], n) for k, n in enumerate(joints)])
    w = np.concatenate([np.resize(_EFFORT_FREQUENCY, n) for n in joints])
    return WindowedSineDisturbance(tuple(scale * EFFORT_FRACTION * efforts * p), tuple(w), center=center,
                                   width=_EFFORT_WIDTH)


def build_disturbance(scenario: Scenario, system: CooperativeSystem):
    """``t ↦ τ_d`` (n_q), or ``None`` for no disturbance (:class:`DisturbanceSpec`)."""
    d = scenario.disturbance
    if d.kind == "none" or d.scale == 0:
        return None
    if d.kind == "effort":
        efforts = []
        for i, arm in enumerate(system.arms):
            e = np.asarray(arm.effort_limit, dtype=float)  # the drives' limits, as the plant saturates them
            if not np.all(np.isfinite(e)):
                j = int(np.flatnonzero(~np.isfinite(e))[0])
                raise ScenarioError(
                    f"disturbance.kind: 'effort' scales by each joint's URDF <limit effort>, and joint "
                    f"{arm.joints[j]!r} of system.arms[{i}] has none; add it to the URDF or use kind = 'none'"
                )
            efforts.append(e)
        return effort_disturbance(np.concatenate(efforts), joints=[a.n for a in system.arms],
                                  center=scenario.task.duration / 2,
                                  scale=d.scale)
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


def build_posture(scenario: Scenario, nominal: CooperativeSystem) -> PostureLaw | None:
    """The redundant arms' null-space posture law of ``[posture]`` (``None`` when disabled or no arm is
    redundant); ``reference`` in degrees, default every arm's ``q_home``."""
    p = scenario.posture
    if not (p.enabled and nominal.redundant):
        return None
    n_q = nominal.n_q
    values = {}
    for name in ("stiffness", "damping", "reference"):
        v = getattr(p, name)
        if name == "reference":
            v = np.concatenate([np.asarray(a.q_home, float) for a in nominal.arms]) if v is None else np.radians(v)
        v = np.broadcast_to(np.asarray(v, float), (n_q,)) if np.size(v) == 1 else np.asarray(v, float)
        if v.shape != (n_q,):
            raise ScenarioError(f"posture.{name}: {v.size} values for {n_q} joints; give one, or one per joint "
                                "(stacked, arm 1's first)")
        values[name] = v
    return PostureLaw(**values)


def build_controller(
    scenario: Scenario, nominal: CooperativeSystem, task: Task, synthesis: SynthesisRecord
) -> CooperativeController:
    """The sampled cooperative controller: the designed position law + optional squeeze law + the
    friction compensation."""
    law = synthesis.law()
    sq = scenario.squeeze
    squeeze = SqueezeLaw(np.asarray(sq.gain, float), np.asarray(sq.desired, float)) if sq.enabled else None
    return CooperativeController(
        system=nominal, task=task, law=law, squeeze=squeeze, dt=scenario.simulation.dt, name=scenario.name or "run",
        compensation=build_compensation(scenario, nominal), posture=build_posture(scenario, nominal),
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
    task: Task
    path_check: PathCheck
    synthesis: SynthesisRecord


def build_design(scenario: Scenario, *, cache_dir: Path | None = None) -> Design:
    """Nominal system and task of ``scenario``, the task path checked over ``[0, max(T, run)]``, and the design.

    Raises :class:`TaskPathError`, :class:`ScenarioError` or ``SynthesisError`` with a
    message naming what to change. The path check and the quasi-LPV synthesis are cached in
    ``cache_dir`` (default :func:`coopmanip.files.default_cache_dir`).
    """
    from coopmanip.files import default_cache_dir

    nominal = nominal_system(scenario)
    task = build_task(scenario)
    path = check_task_path(nominal, task, duration=max(task.duration, scenario.duration),
                           min_sigma=scenario.task.min_sigma, pitch_margin=math.radians(scenario.task.pitch_margin),
                           cache_dir=default_cache_dir() if cache_dir is None else cache_dir)
    check_start_limits(scenario, nominal, task.reference(0.0)[0])
    return Design(scenario, nominal, task, path, synthesize(scenario, nominal, task, cache_dir=cache_dir))


@dataclass(frozen=True)
class Experiment:
    """Everything one run needs, built from a scenario."""

    scenario: Scenario
    nominal: CooperativeSystem
    truth: CooperativeSystem
    plant: Plant
    task: Task
    path_check: PathCheck
    synthesis: SynthesisRecord
    controller: CooperativeController
    switch: ControllerSwitch | None = None  # the controller's response to an actuator fault (SPEC §7)
    plant_step: PlantStep | None = None  # how the plant integrates a control period (coopmanip.plant.choose_plant_step)
    chosen_start: dict | None = None  # the q_home (deg) chosen for arms that give none (chosen_starts)

    @property
    def engine(self) -> str:
        """The engine that runs this experiment: :func:`coopmanip.simulation.choose_engine`."""
        return choose_engine(self.truth, self.controller, disturbance=self.plant.disturbance, switch=self.switch)


def design_inputs(scenario: Scenario) -> str:
    """The parts of ``scenario`` that decide :func:`build_design` (the system, the task, the controller and the
    simulation's horizon and period), as canonical JSON: scenarios with equal inputs have equal designs, so one
    design serves every variant of a case that changes only its plant, sensors, disturbance or compensation."""
    return scenario.model_dump_json(include={"system", "task", "controller", "simulation"})


def build_experiment(scenario: Scenario, *, cache_dir: Path | None = None, design: Design | None = None) -> Experiment:
    """:func:`build_design` (or ``design``, made for a scenario of the same :func:`design_inputs`), then the true
    system, the plant and the controller of ``scenario``.

    Raises :class:`TaskPathError`, :class:`ScenarioError`, ``SynthesisError`` or
    ``SystemError_`` with a message naming what to change.
    """
    if design is not None and design_inputs(design.scenario) != design_inputs(scenario):
        raise ValueError("build_experiment: the design was made for a scenario with another system, task, "
                         "controller or simulation")
    d = design if design is not None else build_design(scenario, cache_dir=cache_dir)
    truth = plant_system(scenario, d.nominal)
    controller = build_controller(scenario, d.nominal, d.task, d.synthesis)
    fault, switch = build_fault(scenario, controller)
    plant = Plant(truth, disturbance=build_disturbance(scenario, truth), fault=fault,
                  substeps=scenario.simulation.plant_substeps)
    plant, plant_step = plant.resolved(controller.dt, task_poses(d.task, scenario.duration))  # once, along the task
    return Experiment(with_start(scenario, d.nominal), d.nominal, truth, plant, d.task, d.path_check, d.synthesis,
                      controller, switch, plant_step, chosen_starts(scenario, d.nominal) or None)


def build_fault(scenario: Scenario, controller: CooperativeController) -> tuple[ActuatorFault | None,
                                                                                  ControllerSwitch | None]:
    """The plant's actuator fault of ``[[faults]]`` and the controller's switch to the recovery law
    (never, with ``switch = false``), or ``(None, None)``."""
    if not scenario.faults:
        return None, None
    f, joint = scenario.faults[0], scenario.fault_joint()
    try:
        after = recovery_controller(controller, joint)
    except SystemError_ as err:
        raise ScenarioError(f"faults[0]: {err}") from None
    return ActuatorFault(joint, f.time), ControllerSwitch(after, f.time + f.detection_delay if f.switch else np.inf)
