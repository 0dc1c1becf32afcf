"""Scenarios as data: a validated description of one closed-loop experiment.

A scenario is a TOML file (bundled ones live in ``coopmanip/scenarios``) read into
the pydantic models below. Every table forbids unknown keys; every error names the
field by its dotted path, the value found and what is allowed, one line per error
(:class:`ScenarioError`). Units are SI, except that **angles are degrees in TOML**
(object orientation, base angles, grasp angles, the LPV orientation bounds); the
build step converts them to radians.

Sections (defaults in brackets):

* ``name``, ``description``, ``seed`` [0] (sensor noise).
* ``[system]``: ``preset = "uarm2"`` (two UArm II arms holding a bar, SPEC §1) with
  ``underactuated`` [false] (joint 1 of arm 1 passive, paper §6.2) and/or
  ``passive = [[arm, joint], …]`` (1-based); or explicit ``[[system.arms]]`` tables with
  ``[system.object]`` (:class:`ArmSpec`, :class:`ObjectSpec`):

  - planar arms: base [x, y, θ°], lengths, masses, com, inertias, passive; the object's
    mass, inertia, grasps ``[[r_x, r_y, β°], …]``; ``elbows`` (±1 per arm); ``gravity`` [[0, 0]];
  - arms from URDF (a spatial system, n = 6, SPEC §5): ``urdf`` (a path relative to the
    scenario file, or a bundled robot: "ur5e"), ``tip_frame``, ``joints`` (root first; by
    default every moving joint from the root to tip_frame),
    ``base`` [x, y, z, roll°, pitch°, yaw°], ``q_home`` (deg, the IK seed; left out: chosen by
    the build within the joint limits, SPEC §8), passive; the
    object's mass, ``inertia`` (3×3) or ``size`` (a uniform box), grasps
    ``[[x, y, z, roll°, pitch°, yaw°], …]`` (tip frame in the object frame); ``gravity``
    [[0, 0, −9.81]].
* ``[plant]``: what the simulated robot has and the controllers do not model:
  joint friction ``viscous`` (N m s/rad) and ``coulomb`` (N m), each one value for
  every joint or one per joint, ``passive_viscous`` and ``passive_coulomb`` [unset: the
  joint's value above] for the passive joints alone, ``coulomb_velocity`` [0.01 rad/s],
  an actuator ``deadzone`` (N m, one value or one per joint) [0]: the actuator delivers
  ``sign(τ) max(|τ| − deadzone, 0)`` of the commanded ``τ``, and parameter error
  ``mass_scale`` [1.1], ``inertia_scale`` [1.1] (arm links; in the URDF text for arms
  from URDF) and ``object_mass_scale`` [1.2] (the object's mass and inertia). Planar
  friction defaults are a calibration (:data:`FRICTION_CALIBRATION`, the bundled
  ``calibration.toml``): the compensated level plus the residual on every joint; with
  arms from URDF an assumption, :data:`SPATIAL_COULOMB`, :data:`SPATIAL_VISCOUS`.
* ``[compensation]``: the controller's friction feedforward
  (:mod:`coopmanip.controllers.compensation`): ``enabled`` [true planar; false with arms
  from URDF, whose friction is not calibrated], the estimate ``coulomb`` (N m) and
  ``viscous`` (N m s/rad), one value or one per joint [the calibrated level],
  ``coulomb_velocity`` [0.01 rad/s], ``velocity`` = "desired" (``B_q ẋ_o^d``) |
  "measured" ["desired"]. Passive joints get none.
* ``[task]``: a straight line ``x_start`` → ``x_end`` (planar default [0.20, 0.35, 0°] →
  [0.25, 0.40, 0°], paper §6; 6 numbers in space) or ``waypoints`` with ``times`` and
  ``timing`` ["through"], quintic timing, ``duration`` [5 s; 1 µs to 600 s,
  :data:`MAX_TASK_DURATION`], ``min_sigma`` [0.03]: the smallest arm-Jacobian singular value accepted along the
  path (the default path keeps ≈ 0.12), ``pitch_margin`` [10°] (:class:`TaskSpec`).
* ``[disturbance]``: ``kind`` ["paper" planar, "effort" with arms from URDF] or "none",
  ``scale`` [1] (:class:`DisturbanceSpec`).
* ``[sensors]``: Gaussian noise standard deviations ``q`` (rad), ``dq`` (rad/s),
  ``h`` (N, N m) [all 0]; ``encoder_counts`` (counts per revolution, 16 to 2³⁰) [unset:
  exact angles]; ``velocity_filter`` (Hz): joint velocities by finite differences of the
  encoder angles through a first-order low-pass of this cutoff [unset: a velocity
  sensor]; ``wrench_filter`` (Hz): first-order low-pass on the wrench sensors [unset:
  none] (cutoffs up to the Nyquist frequency 1/(2 dt)); ``indexes_from`` = "plant" |
  "measured" ["plant"]: the indexes from the plant's signals or, as a laboratory must,
  from the measured ones (:mod:`coopmanip.simulation`).
* ``[controller]``: ``kind`` = "game" | "lpv" | "computed-torque" | "hybrid" and that
  kind's keys (:class:`GameSpec`, :class:`LpvSpec`, :class:`ComputedTorqueSpec`,
  :class:`HybridSpec`).
* ``[squeeze]``: integral squeeze law (eqs. 13–16): ``enabled`` [true], ``gain``
  [0.9] and ``desired`` [0], one value or one per controlled component.
* ``[simulation]``: ``dt`` [0.001 s], ``duration`` [task duration], ``t_r`` [task
  duration, clipped to the simulated duration]: the horizon of the indexes;
  ``plant_substeps`` ["auto"]: the plant's RK4 substeps per control period, "auto" by the
  friction-stiffness rule of :func:`coopmanip.plant.choose_plant_step`, or 1 … 256.
* ``[[faults]]`` (SPEC §7, :class:`FaultSpec`): an actuator failure during the run:
  ``time`` (s), ``arm``, ``joint`` (1-based), ``detection_delay`` [0.02 s], ``switch``
  [true]: the controller switches to the underactuated law when it detects the fault.
* ``[uncertainty]``: the distributions of a robustness campaign. This module only
  checks that it is a table; ``coopmanip campaign`` validates its content
  (:mod:`coopmanip.campaign.uncertainty`), and ``coopmanip run``, a single run of the
  scenario's own plant, ignores it.

Overrides (:func:`apply_overrides`) are dotted ``key=value`` strings whose value is a
TOML literal (``controller.gamma=3``, ``task.x_end=[0.3, 0.4, 0]``); a bare word is
taken as a string (``controller.kind=lpv``). Setting ``controller.kind`` to another
kind starts the ``[controller]`` table afresh from that kind's defaults. A list field takes
0-based indexes into the scenario's list (``system.arms[1].base=[...]``, ``faults[0].time=1``,
``system.object.grasps[0][2]=0.01``).

This module is the public entry: loading (:func:`load_scenario`, :func:`parse_scenario`,
:func:`read_scenario_data`, :func:`bundled_names`) and every name of the schema. The schema
lives in modules by concern: the value rules every table shares
(:mod:`~coopmanip.experiments.scenario_values`), the tables (``scenario_system``: ``[system]``;
``scenario_plant``: ``[plant]``, ``[disturbance]``, ``[sensors]``, ``[compensation]``;
``scenario_task``: ``[task]``, ``[simulation]``, ``[[faults]]``; ``scenario_controller``:
``[controller]``, ``[squeeze]``; ``scenario_schema``: :class:`Scenario` and the checks across
tables), the friction defaults (``scenario_friction``), the one-line error messages
(``scenario_errors``) and ``--set`` (``scenario_overrides``).
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Sequence

from pydantic import ValidationError

from coopmanip.experiments.scenario_controller import (
    CONTROLLER_KINDS,
    POLE_SIZED_WEIGHTS,
    ComputedTorqueSpec,
    ControllerSpec,
    GameSpec,
    HybridSpec,
    LpvSpec,
    PostureSpec,
    SqueezeSpec,
)
from coopmanip.experiments.scenario_errors import ScenarioError, format_validation_error
from coopmanip.experiments.scenario_friction import (
    CALIBRATION_FILE,
    DEFAULT_COMPENSATION_COULOMB,
    DEFAULT_COMPENSATION_VISCOUS,
    DEFAULT_COULOMB,
    DEFAULT_VISCOUS,
    FRICTION_CALIBRATION,
    SPATIAL_COULOMB,
    SPATIAL_VISCOUS,
    VISCOUS_PER_COULOMB,
    read_calibration,
)
from coopmanip.experiments.scenario_overrides import apply_overrides
from coopmanip.experiments.scenario_plant import CompensationSpec, DisturbanceSpec, PlantSpec, SensorSpec
from coopmanip.experiments.scenario_schema import Scenario
from coopmanip.experiments.scenario_system import BUNDLED_ARMS, ArmSpec, ObjectSpec, SystemSpec
from coopmanip.experiments.scenario_task import (
    MAX_TASK_DURATION,
    MIN_TASK_DURATION,
    FaultSpec,
    SimulationSpec,
    TaskSpec,
)
from coopmanip.experiments.scenario_values import MAX_MAGNITUDE

__all__ = [
    "ScenarioError",
    "Scenario",
    "SystemSpec",
    "ArmSpec",
    "ObjectSpec",
    "PlantSpec",
    "TaskSpec",
    "DisturbanceSpec",
    "SensorSpec",
    "CompensationSpec",
    "GameSpec",
    "LpvSpec",
    "ComputedTorqueSpec",
    "HybridSpec",
    "SqueezeSpec",
    "PostureSpec",
    "SimulationSpec",
    "FaultSpec",
    "DEFAULT_COULOMB",
    "DEFAULT_VISCOUS",
    "SPATIAL_COULOMB",
    "SPATIAL_VISCOUS",
    "BUNDLED_ARMS",
    "VISCOUS_PER_COULOMB",
    "FRICTION_CALIBRATION",
    "DEFAULT_COMPENSATION_COULOMB",
    "DEFAULT_COMPENSATION_VISCOUS",
    "CALIBRATION_FILE",
    "read_calibration",
    "bundled_dir",
    "bundled_names",
    "parse_scenario",
    "load_scenario",
    "read_scenario_data",
    "apply_overrides",
    "format_validation_error",
    "MAX_MAGNITUDE",
    "MAX_TASK_DURATION",
    "MIN_TASK_DURATION",
    "CONTROLLER_KINDS",
    "POLE_SIZED_WEIGHTS",
    "ControllerSpec",
]


# --- loading ----------------------------------------------------------------------------------


def bundled_dir() -> Path:
    """The folder of the bundled scenario files."""
    return Path(str(resources.files("coopmanip") / "scenarios"))


def bundled_names() -> list[str]:
    """Names of the bundled scenarios, sorted."""
    return sorted(p.stem for p in bundled_dir().glob("*.toml"))


def parse_scenario(data: dict, *, source: str = "scenario") -> Scenario:
    """Validate raw scenario data; :class:`ScenarioError` (one line per problem) if invalid."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError([f"{source}: {line}" for line in format_validation_error(err, Scenario)]) from None


def _resolve_source(name_or_path: str | Path) -> Path:
    text = str(name_or_path)
    path = Path(text).expanduser()
    if text.endswith(".toml") or path.parent != Path(".") or path.is_file():
        if path.is_dir():
            raise ScenarioError(f"scenario file {text!r}: is a folder; give a .toml file or a bundled scenario's name "
                                "(coopmanip list)")
        if not path.is_file():
            raise ScenarioError(f"scenario file {text!r}: no such file")
        return path
    names = bundled_names()
    if text not in names:
        if path.is_dir():
            raise ScenarioError(f"scenario {text!r}: is a folder, not a scenario; give a .toml file or a bundled "
                                f"scenario's name: {', '.join(names)}")
        raise ScenarioError(f"unknown scenario {text!r}; bundled scenarios: {', '.join(names)} (or give a .toml path)")
    return bundled_dir() / f"{text}.toml"


def read_scenario_data(name_or_path: str | Path) -> tuple[dict[str, Any], str]:
    """The raw TOML table of a bundled scenario (by name) or a file (by path), and how to name it
    in messages. ``name`` defaults to the file's stem. Raises :class:`ScenarioError`."""
    path = _resolve_source(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{path}: invalid TOML: {err}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(f"{path}: cannot read: {err}") from None
    except ValueError:  # an integer literal beyond Python's conversion limit (4300 digits)
        raise ScenarioError(f"{path}: an integer of more than 4300 digits; no scenario number is that large (finite "
                            f"and within ±{MAX_MAGNITUDE:g} unless its field says otherwise)") from None
    data.setdefault("name", path.stem)
    _resolve_urdf_paths(data, path.parent)
    return data, (path.name if path.parent == bundled_dir() else str(path))


def _resolve_urdf_paths(data: dict[str, Any], folder: Path) -> None:
    """Make every arm's relative ``urdf`` path relative to the scenario file's folder (bundled names stay)."""
    system = data.get("system")
    arms = system.get("arms") if isinstance(system, dict) else None
    for arm in arms if isinstance(arms, list) else ():
        urdf = arm.get("urdf") if isinstance(arm, dict) else None
        if isinstance(urdf, str) and urdf and urdf not in BUNDLED_ARMS:
            path = Path(urdf).expanduser()
            arm["urdf"] = str(path if path.is_absolute() else folder.absolute() / path)


def load_scenario(name_or_path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Load a bundled scenario by name, or a TOML file by path, then apply overrides.

    ``name`` defaults to the file's stem. Raises :class:`ScenarioError`.
    """
    data, source = read_scenario_data(name_or_path)
    data = apply_overrides(data, overrides)
    return parse_scenario(data, source=source + (" (with --set)" if overrides else ""))
