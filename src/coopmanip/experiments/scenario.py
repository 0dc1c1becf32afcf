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
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Sequence, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainSerializer,
    PlainValidator,
    ValidationError,
    field_validator,
    model_validator,
)

from coopmanip.files import plain_name
from coopmanip.model.interface import SystemError_
from coopmanip.model.objects import PITCH_MARGIN, check_grasp_points, check_rigid_body_inertia
from coopmanip.model.system import DEFAULT_GRAVITY
from coopmanip.model.ur5e import UR5E_HOME, UR5E_JOINTS, UR5E_TIP
from coopmanip.presets import (
    PAPER_GAME_WEIGHTS,
    PAPER_RATE_BOUND_DEG,
    PAPER_RHO_BOUND_DEG,
    PAPER_SQUEEZE_GAIN,
    PAPER_TASK_DURATION,
    PAPER_TASK_END,
    PAPER_TASK_START,
)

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
]

# --- friction defaults ------------------------------------------------------------------------
#: The calibration of the bundled rig (SPEC §6), plain data written by ``coopmanip calibrate --write``.
CALIBRATION_FILE = Path(str(resources.files("coopmanip") / "calibration.toml"))


def read_calibration(path: Path = CALIBRATION_FILE) -> dict[str, Any]:
    """The friction calibration (:mod:`coopmanip.experiments.calibration`) as plain data."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ScenarioError(f"{path}: cannot read the friction calibration: {err}") from None
    for key in ("compensated_coulomb", "residual_coulomb", "viscous_per_coulomb"):
        if not (_is_number(data.get(key)) and data[key] >= 0):
            raise ScenarioError(f"{path}: {key}: expected a number ≥ 0, got {data.get(key)!r}")
    return data


#: Joint friction of arms from URDF (every joint) when ``[plant]`` gives none: viscous
#: 0.5 N m s/rad and Coulomb 0.3 N m. An assumption of the order of a UR5-class joint's (strain-wave
#: gears; no identified UR5e set is bundled), a few per cent of the gravity torques it acts against
#: (≈ 10–20 N m at the shoulders); the controllers do not model it.
SPATIAL_VISCOUS = 0.5
SPATIAL_COULOMB = 0.3


class ScenarioError(ValueError):
    """A scenario that cannot be read or is invalid; one line per problem in ``lines``."""

    def __init__(self, lines: str | Sequence[str]):
        self.lines = [lines] if isinstance(lines, str) else list(lines)
        super().__init__("\n".join(self.lines))


# --- value types with one clear error each ----------------------------------------------------

#: The default range of every number in a scenario: finite and ``|v| ≤ MAX_MAGNITUDE`` (in the field's unit;
#: many fields narrow it, e.g. a mass > 0). Beyond it the numerics overflow long before the physics means
#: anything (a 10⁷ m arm, a 10⁷ s⁻² gain).
MAX_MAGNITUDE = 1e6


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _fmt(v) -> str:
    return repr(v)


def _number_or_list(*, length_hint: str, nonneg: bool):
    def check(v):
        if _is_number(v):
            if nonneg and v < 0:
                raise ValueError(f"must be ≥ 0, got {_fmt(v)}")
            return float(v)
        if isinstance(v, (list, tuple)) and v and all(_is_number(x) for x in v):
            if nonneg and min(v) < 0:
                raise ValueError(f"every value must be ≥ 0, got {list(v)}")
            return tuple(float(x) for x in v)
        raise ValueError(f"expected a number or a list of numbers ({length_hint}), got {v!r}")

    return check


def _numbers(v) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(_is_number(x) for x in v)


def _weight(v):
    """A design weight: a number (× I_n), n numbers (the diagonal) or an n × n list."""
    if _is_number(v):
        return float(v)
    if _numbers(v):
        return tuple(float(x) for x in v)
    if isinstance(v, (list, tuple)) and v and all(_numbers(r) and len(r) == len(v) for r in v):
        return tuple(tuple(float(x) for x in r) for r in v)
    raise ValueError(f"expected a number (that number × I), a list of numbers (the diagonal) or a square list of "
                     f"lists, got {v!r}")


def _vec3(v):
    if isinstance(v, (list, tuple)) and len(v) == 3 and all(_is_number(x) for x in v):
        return tuple(float(x) for x in v)
    raise ValueError(f"expected a list of 3 numbers, got {v!r}")


def _pose(v):
    if _numbers(v) and len(v) in (3, 6):
        return tuple(float(x) for x in v)
    raise ValueError(f"expected 3 numbers (plane: x m, y m, φ deg) or 6 (space: x, y, z m, roll, pitch, yaw deg), "
                     f"got {v!r}")


def _inertia(v):
    if _is_number(v):
        return float(v)
    if isinstance(v, (list, tuple)) and len(v) == 3 and all(_numbers(r) and len(r) == 3 for r in v):
        return tuple(tuple(float(x) for x in r) for r in v)
    raise ValueError(f"expected a number (kg m²; in space that number × I₃) or a 3×3 list (kg m², about the COM, "
                     f"object axes), got {v!r}")


def _number_or_numbers(v):
    if _is_number(v):
        return float(v)
    if _numbers(v):
        return tuple(float(x) for x in v)
    raise ValueError(f"expected a number (every axis) or a list of numbers (one per axis), got {v!r}")


def _plain(v):
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    return v


def _typed(fn, doc: str):
    return Annotated[Any, PlainValidator(fn), PlainSerializer(_plain), Field(description=doc)]


PerJoint = _typed(_number_or_list(length_hint="one for all joints, or one per joint", nonneg=True), "per joint")
PerComponent = _typed(_number_or_list(length_hint="one for all, or one per component", nonneg=False), "per comp.")
NonNegPerComponent = _typed(_number_or_list(length_hint="one for all, or one per component", nonneg=True), "gain")
Weight = _typed(_weight, "scalar × I, diagonal, or n×n")
Vec3 = _typed(_vec3, "3 numbers")
Pose = _typed(_pose, "3 or 6 numbers")
Inertia = _typed(_inertia, "number or 3×3")
Gains = _typed(_number_or_numbers, "number or one per axis")


def _signed(check, *, strict: bool):
    """``check``, then every number > 0 (``strict``) or ≥ 0."""
    def signed(v):
        out = check(v)
        values = out if isinstance(out, tuple) else (out,)
        if any(x <= 0 if strict else x < 0 for x in values):
            raise ValueError(f"{'every value ' if isinstance(out, tuple) else ''}must be {'>' if strict else '≥'} 0, "
                             f"got {_plain(out)!r}")
        return out

    return signed


PositiveGains = _typed(_signed(_number_or_numbers, strict=True), "number > 0 or one per axis")
NonNegGains = _typed(_signed(_number_or_numbers, strict=False), "number ≥ 0 or one per axis")


def _too_big_for_a_float(value) -> int | None:
    """The number of digits (about) of an integer in ``value`` that no float can hold, else ``None``."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**1023:
        return int(value.bit_length() * math.log10(2)) + 1
    if isinstance(value, (list, tuple)):
        return next((d for d in map(_too_big_for_a_float, value) if d is not None), None)
    return None


def _out_of_range(value) -> bool:
    """Whether a validated field value holds a number that is not finite or beyond :data:`MAX_MAGNITUDE`."""
    if isinstance(value, float):
        return not (math.isfinite(value) and abs(value) <= MAX_MAGNITUDE)
    if isinstance(value, (list, tuple)):
        return any(_out_of_range(v) for v in value)
    return False


#: The calibration behind the friction defaults (the fitted numbers, where and when; its file
#: header names the fit). Every other number a reproduction reports is a prediction.
FRICTION_CALIBRATION: dict[str, Any] = read_calibration()
#: Fixed ratio of viscous (N m s/rad) to Coulomb (N m) friction, an assumption of the fit, for the
#: plant and the estimate alike.
VISCOUS_PER_COULOMB = float(FRICTION_CALIBRATION["viscous_per_coulomb"])
#: The controller's friction estimate on every active joint (N m; N m s/rad): the compensated level.
DEFAULT_COMPENSATION_COULOMB = float(FRICTION_CALIBRATION["compensated_coulomb"])
DEFAULT_COMPENSATION_VISCOUS = VISCOUS_PER_COULOMB * DEFAULT_COMPENSATION_COULOMB
#: The plant's friction on every joint: the compensated level plus the residual (true − estimate).
DEFAULT_COULOMB = DEFAULT_COMPENSATION_COULOMB + float(FRICTION_CALIBRATION["residual_coulomb"])
DEFAULT_VISCOUS = VISCOUS_PER_COULOMB * DEFAULT_COULOMB


class _Spec(BaseModel):
    """A scenario table: unknown keys refused, no coercion, and every number finite and within
    ±:data:`MAX_MAGNITUDE` (a field may narrow that range; every field, also one added later, inherits it)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _fits_a_float(cls, data):
        for key, value in data.items() if isinstance(data, dict) else ():
            digits = _too_big_for_a_float(value)
            if digits is not None:  # refused before the field's own check, which would overflow converting it
                raise ValueError(f"{key}: an integer of {digits} digits is beyond the range of every scenario number "
                                 f"(finite and within ±{MAX_MAGNITUDE:g} unless the field says otherwise)")
        return data

    @field_validator("*", mode="after")
    @classmethod
    def _finite(cls, value):
        if _out_of_range(value):
            what = "must be a finite number" if isinstance(value, float) else "every number must be finite"
            raise ValueError(f"{what} within ±{MAX_MAGNITUDE:g} (the range of every scenario number unless its "
                             f"field says otherwise), got {_plain(value)!r}")
        return value


def _set(model: BaseModel, **values) -> None:
    """Fill defaults that depend on other fields into a (frozen) spec, in its validator."""
    for k, v in values.items():
        object.__setattr__(model, k, v)


# --- system -----------------------------------------------------------------------------------

#: Bundled robots: what an arm table with ``urdf = NAME`` takes by default (tip frame, joint names
#: root first, IK seed in degrees: the branch of :data:`coopmanip.model.ur5e.UR5E_HOME`).
BUNDLED_ARMS: dict[str, tuple[str, tuple[str, ...], tuple[float, ...]]] = {
    "ur5e": (UR5E_TIP, UR5E_JOINTS, tuple(math.degrees(a) for a in UR5E_HOME)),
}
_PLANAR_ARM_KEYS = ("lengths", "masses", "com", "inertias")
_URDF_ARM_KEYS = ("tip_frame", "joints", "q_home", "locked")


def _urdf_chain(urdf: str, tip_frame: str, joints=(), locked=None) -> tuple[str, ...]:
    """The moving joints from the root of a bundled robot's or a file's URDF to ``tip_frame``, root first
    (:func:`coopmanip.model.urdf.chain_joints`, ``joints`` checked against them when given); the file's
    refusals as a ``ValueError`` naming the field."""
    from coopmanip.model.urdf import UrdfError, chain_joints, parse_urdf, read_urdf
    from coopmanip.robots import bundled_urdf

    try:
        text = bundled_urdf(urdf) if urdf in BUNDLED_ARMS else read_urdf(urdf)
        return chain_joints(parse_urdf(text), tip_frame, joints or (), locked)
    except UrdfError as err:
        raise ValueError(str(err).splitlines()[0]) from None


class ArmSpec(_Spec):
    """One arm: planar, or a serial chain from URDF (SPEC §5).

    Planar: ``lengths`` (m), ``masses`` (kg), ``com`` (m), ``inertias`` (kg m²) per link,
    ``base = [x m, y m, θ deg]``. From URDF: ``urdf`` (a path, relative to the scenario
    file, or a bundled robot: ``"ur5e"``), ``tip_frame`` (the frame whose origin is the
    grasp point), ``joints`` (the revolute or continuous joints from the URDF root to the tip,
    root first; by default every moving joint of that chain), ``base = [x, y, z m, roll, pitch, yaw deg]`` (the URDF root in the world),
    ``q_home`` (deg; the inverse kinematics' seed, which picks the branch; within the URDF's
    position limits; left out, the build chooses it: :func:`coopmanip.experiments.build.choose_q_home`).
    ``locked = { name = value }``: joints of that chain held fixed (deg; m for a prismatic joint), the arm the
    chain that remains (:class:`coopmanip.model.urdf.UrdfArm`); ``joints``, ``q_home`` and ``passive`` then
    name the joints that move. A bundled robot supplies ``tip_frame``, ``joints`` and ``q_home``. Both:
    ``passive`` flags, one per joint.
    """

    urdf: str | None = Field(None, min_length=1)
    tip_frame: str | None = Field(None, min_length=1)
    joints: list[str] | None = None
    base: list[float] | None = None
    q_home: list[float] | None = None
    locked: dict[str, float] | None = None
    lengths: list[Annotated[float, Field(gt=0)]] | None = None
    masses: list[Annotated[float, Field(ge=0)]] | None = None
    com: list[float] | None = None
    inertias: list[Annotated[float, Field(ge=0)]] | None = None
    passive: list[bool] | None = None

    @model_validator(mode="after")
    def _kind(self):
        return self._urdf_arm() if self.urdf is not None else self._planar_arm()

    def _planar_arm(self):
        for key in _URDF_ARM_KEYS:
            if getattr(self, key) is not None:
                raise ValueError(f"{key}: only for an arm from URDF (give urdf); a planar arm has lengths, masses, "
                                 "com, inertias")
        for key in _PLANAR_ARM_KEYS:
            if getattr(self, key) is None:
                raise ValueError(f"{key}: required for a planar arm (or give urdf = a URDF file or 'ur5e')")
        n = len(self.lengths)
        if n == 0:
            raise ValueError("lengths: empty; give one length (m) per link")
        for name in ("masses", "com", "inertias") + (("passive",) if self.passive is not None else ()):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name}: {len(getattr(self, name))} values for the {n} links of lengths; give one "
                                 "per link")
        base = (0.0, 0.0, 0.0) if self.base is None else tuple(self.base)
        if len(base) != 3:
            raise ValueError(f"base: a planar arm's base is [x m, y m, θ deg], got {len(base)} numbers")
        _set(self, base=list(base))
        return self

    def _urdf_arm(self):
        for key in _PLANAR_ARM_KEYS:
            if getattr(self, key) is not None:
                raise ValueError(f"{key}: an arm from URDF (urdf = {self.urdf!r}) takes its links from the URDF; "
                                 f"remove {', '.join(_PLANAR_ARM_KEYS)}, or urdf for a planar arm")
        if self.joints is not None and not self.joints:
            raise ValueError("joints: empty; name the revolute joints from the URDF root to tip_frame, root first, or "
                             "leave joints out for every moving joint of that chain")
        bundled = BUNDLED_ARMS.get(self.urdf)
        if bundled is None:
            if not Path(self.urdf).expanduser().is_symlink() and not Path(self.urdf).expanduser().exists():
                raise ValueError(f"urdf: no such file {self.urdf!r}; give a path relative to the scenario file, or a "
                                 f"bundled robot: {', '.join(BUNDLED_ARMS)}")
            if self.tip_frame is None:
                raise ValueError("tip_frame: required for an arm from a URDF file (the frame whose origin is the "
                                 "grasp point)")
            _set(self, joints=list(_urdf_chain(self.urdf, self.tip_frame, self.joints, self.locked)))  # read, checked
        else:
            tip, joints, home = bundled
            same_chain = self.tip_frame in (None, tip) and self.joints in (None, list(joints)) and not self.locked
            if not same_chain:  # another tip, other joints or locks: the bundled URDF's chain, checked
                joints = _urdf_chain(self.urdf, self.tip_frame or tip, self.joints, self.locked)
            _set(self, tip_frame=self.tip_frame or tip, joints=list(joints),
                 q_home=self.q_home if self.q_home is not None or not same_chain else list(home))
        n = len(self.joints)
        for name in ("q_home", "passive"):
            v = getattr(self, name)
            if v is not None and len(v) != n:
                raise ValueError(f"{name}: {len(v)} values for {n} joints ({', '.join(self.joints)}); "
                                 "give one per joint")
        base = (0.0,) * 6 if self.base is None else tuple(self.base)
        if len(base) != 6:
            raise ValueError(f"base: an arm from URDF has its base at [x, y, z m, roll, pitch, yaw deg], got "
                             f"{len(base)} numbers")
        _set(self, base=list(base))
        return self

    @property
    def n_joints(self) -> int:
        return len(self.joints) if self.urdf is not None else len(self.lengths)


class ObjectSpec(_Spec):
    """The held object: mass (kg), inertia about its COM, and one grasp per arm.

    Planar: ``inertia`` a number (kg m²), grasps ``[r_x m, r_y m, β deg]``. Spatial (arms from
    URDF): ``inertia`` a 3×3 list (kg m², about the COM, object axes; a number means that
    number × I₃) or ``size = [a, b, c]`` (m) of a uniform box, inertia ``m/12 · diag(b² + c²,
    a² + c², a² + b²)``; grasps ``[x, y, z m, roll, pitch, yaw deg]``, the pose of the arm's
    tip frame in the object frame (SPEC §5).
    """

    mass: float = Field(gt=0)
    inertia: Inertia = None
    size: Annotated[list[Annotated[float, Field(gt=0)]], Field(min_length=3, max_length=3)] | None = None
    grasps: list[Pose]

    @model_validator(mode="after")
    def _inertia_or_size(self):
        if self.inertia is not None and self.size is not None:
            raise ValueError("inertia: give the inertia or a box size, not both")
        if self.inertia is None and self.size is None:
            raise ValueError("inertia: required (kg m² about the COM), or size = [a, b, c] (m) for a uniform box")
        if isinstance(self.inertia, float) and not self.inertia > 0:
            raise ValueError(f"inertia: must be > 0, got {self.inertia!r}")
        if self.size is not None and not min(self.inertia_tensor()[i][i] for i in range(3)) > 0:
            raise ValueError(f"size: a uniform box of {self.size} m and {self.mass:g} kg has a zero moment of inertia "
                             "(m/12 (b² + c²) underflows); give a larger box or mass")
        try:
            if isinstance(self.inertia, tuple):
                check_rigid_body_inertia(self.inertia)
            if len({len(g) for g in self.grasps}) == 1:  # (grasps of mixed sizes: refused by the system's check)
                check_grasp_points([g[:3] if len(g) == 6 else g[:2] for g in self.grasps])
        except SystemError_ as err:
            raise ValueError(str(err)) from None
        if self.size is not None and all(len(g) == 6 for g in self.grasps):
            self._grasps_on_the_box()
        return self

    def _grasps_on_the_box(self) -> None:
        """Every grasp point of a box (``size``) lies on or inside it: ``|r_k| ≤ size_k / 2`` on each axis
        (a relative 1e-9 for the round-off of a point written on a face)."""
        half = [0.5 * v for v in self.size]
        for i, g in enumerate(self.grasps):
            for k, axis in enumerate("xyz"):
                if abs(g[k]) > half[k] * (1 + 1e-9):
                    raise ValueError(
                        f"grasps[{i}]: its point {axis} = {g[k]:g} m is outside the {self.size[0]:g} × "
                        f"{self.size[1]:g} × {self.size[2]:g} m box (|{axis}| ≤ {half[k]:g} m, the COM at the "
                        f"centre); put the grasp on the box, or give its size")

    def inertia_tensor(self) -> tuple[tuple[float, ...], ...]:
        """The 3×3 inertia about the COM (kg m², object axes) of a spatial object."""
        if self.size is not None:
            a, b, c = self.size
            d = (b * b + c * c, a * a + c * c, a * a + b * b)
            return tuple(tuple(self.mass / 12.0 * d[i] if i == j else 0.0 for j in range(3)) for i in range(3))
        if isinstance(self.inertia, float):
            return tuple(tuple(self.inertia if i == j else 0.0 for j in range(3)) for i in range(3))
        return self.inertia


class SystemSpec(_Spec):
    """The cooperative system: a preset or explicit arms, and which joints are passive.

    ``gravity`` (m/s², world axes): 2 components in the plane (default [0, 0], SPEC §1),
    3 with arms from URDF (default [0, 0, −9.81], SPEC §5).
    """

    preset: Literal["uarm2"] | None = None
    underactuated: bool = False
    passive: list[Annotated[list[int], Field(min_length=2, max_length=2)]] = []
    arms: list[ArmSpec] | None = None
    object: ObjectSpec | None = None
    elbows: list[Literal[1, -1]] | None = None
    gravity: list[float] | None = None

    @model_validator(mode="after")
    def _preset_or_arms(self):
        if self.arms is not None and self.preset is not None:
            raise ValueError("preset: give either preset or explicit arms, not both")
        if self.arms is None:
            if self.object is not None or self.elbows is not None:
                raise ValueError("object: object and elbows go with explicit arms; the preset defines its own")
            _set(self, preset=self.preset or "uarm2")
        else:
            if not self.arms:
                raise ValueError("arms: give at least one [[system.arms]] table")
            kinds = [a.urdf is not None for a in self.arms]
            if any(k != kinds[0] for k in kinds):
                i = kinds.index(not kinds[0])
                raise ValueError(f"arms[{i}].urdf: every arm is planar or every arm is from URDF; arms[0] is "
                                 f"{'from URDF' if kinds[0] else 'planar'}, arms[{i}] is not")
            if self.object is None:
                raise ValueError("object: explicit arms need a [system.object] table")
            if len(self.object.grasps) != len(self.arms):
                raise ValueError(f"object: {len(self.object.grasps)} grasps for {len(self.arms)} arms; one per arm")
            if self.elbows is not None and self.spatial:
                raise ValueError("elbows: only for planar arms; the branch of an arm from URDF is set by its q_home")
            if self.elbows is not None and len(self.elbows) != len(self.arms):
                raise ValueError(f"elbows: {len(self.elbows)} values for {len(self.arms)} arms; one per arm")
            self._object_matches()
        gravity = tuple(DEFAULT_GRAVITY[self.n]) if self.gravity is None else tuple(self.gravity)
        if len(gravity) != self.n // 3 + 1:
            what = "[g_x, g_y] in the plane" if self.n == 3 else "[g_x, g_y, g_z] for arms from URDF"
            raise ValueError(f"gravity: expected {what} (m/s²), got {len(gravity)} numbers")
        _set(self, gravity=list(gravity))
        joints = self.joints_per_arm
        for arm, joint in self.passive:
            if not 1 <= arm <= len(joints) or not 1 <= joint <= joints[arm - 1]:
                raise ValueError(
                    f"passive: [{arm}, {joint}] is not a joint; arms are 1..{len(joints)}, "
                    f"joints 1..{max(joints)} (1-based [arm, joint] pairs)"
                )
        return self

    def _object_matches(self) -> None:
        o, size = self.object, self.n
        for i, g in enumerate(o.grasps):
            if len(g) != size:
                what = ("[x, y, z m, roll, pitch, yaw deg] (arms from URDF)" if self.spatial
                        else "[r_x m, r_y m, β deg] (planar arms)")
                raise ValueError(f"object.grasps[{i}]: expected {size} numbers {what}, got {len(g)}")
        if not self.spatial:
            if o.size is not None:
                raise ValueError("object.size: only for a spatial object (arms from URDF); give inertia (kg m²)")
            if not isinstance(o.inertia, float):
                raise ValueError("object.inertia: a planar object's inertia is one number (kg m² about the COM)")

    @property
    def spatial(self) -> bool:
        """Arms from URDF: a spatial system (n = 6)."""
        return self.arms is not None and self.arms[0].urdf is not None

    @property
    def n(self) -> int:
        """The object's degrees of freedom: 3 in the plane, 6 in space."""
        return 6 if self.spatial else 3

    @property
    def joints_per_arm(self) -> list[int]:
        return [3, 3] if self.arms is None else [a.n_joints for a in self.arms]

    @property
    def n_q(self) -> int:
        return sum(self.joints_per_arm)

    @property
    def passive_mask(self) -> list[bool]:
        """Passive flags over the stacked joints, arm 1's first."""
        mask: list[bool] = []
        for i, n in enumerate(self.joints_per_arm):
            own = self.arms[i].passive if self.arms is not None and self.arms[i].passive else [False] * n
            mask += [bool(own[j]) or [i + 1, j + 1] in self.passive or (self.underactuated and i == j == 0)
                     for j in range(n)]
        return mask


# --- plant truth ------------------------------------------------------------------------------


class PlantSpec(_Spec):
    """The simulated robot ("the truth"): friction, actuator deadzone and parameter error (SPEC §1, §6).

    ``passive_viscous`` / ``passive_coulomb`` replace the friction of the passive joints
    (unset: the joint's value of ``viscous`` / ``coulomb``). Friction defaults: the planar
    calibration (:data:`DEFAULT_COULOMB`), or for arms from URDF :data:`SPATIAL_VISCOUS` and
    :data:`SPATIAL_COULOMB`. With arms from URDF the scale factors multiply every link's mass
    and inertia tensor in the URDF text.
    """

    viscous: PerJoint = DEFAULT_VISCOUS
    coulomb: PerJoint = DEFAULT_COULOMB
    passive_viscous: float | None = Field(None, ge=0)
    passive_coulomb: float | None = Field(None, ge=0)
    coulomb_velocity: float = Field(0.01, gt=0)
    deadzone: PerJoint = 0.0
    mass_scale: float = Field(1.1, gt=0, le=10)
    inertia_scale: float = Field(1.1, gt=0, le=10)
    object_mass_scale: float = Field(1.2, gt=0, le=10)


#: The longest task (s). The build checks the whole path, one pose every 5 ms, however short the run
#: (:func:`coopmanip.experiments.build.check_task_path`): 120 001 poses at 600 s, under a minute of inverse
#: kinematics for the planar arms; at 10⁶ s (the range of other numbers) it would run for a day.
MAX_TASK_DURATION = 600.0
#: The shortest task (s): far shorter, the quintic's derivatives (∝ 1/T²) overflow.
MIN_TASK_DURATION = 1e-6


class TaskSpec(_Spec):
    """The desired object path; poses in m and degrees.

    A straight line ``x_start`` → ``x_end`` with quintic timing over ``duration`` (paper §6;
    planar default the paper's), or ``waypoints`` (the first is the start) reached at
    ``times`` (default evenly spaced over ``duration``; the last is ``duration``), one quintic
    segment each, passing the interior waypoints (``timing = "through"``) or stopping at
    them (``"stop"``): :class:`coopmanip.task.WaypointTask`. ``min_sigma``: the smallest
    arm-Jacobian singular value accepted along the path; ``pitch_margin`` (deg): how close
    the object's pitch may come to ±90°, where the Euler-rate map is singular (SPEC §5).
    """

    x_start: Pose | None = None
    x_end: Pose | None = None
    waypoints: list[Pose] | None = None
    times: list[float] | None = None
    timing: Literal["through", "stop"] = "through"
    duration: float = Field(PAPER_TASK_DURATION, ge=MIN_TASK_DURATION, le=MAX_TASK_DURATION)
    min_sigma: float = Field(0.03, ge=0)
    pitch_margin: float = Field(math.degrees(PITCH_MARGIN), gt=0, lt=90)

    @model_validator(mode="after")
    def _line_or_waypoints(self):
        if self.waypoints is None:
            if self.times is not None:
                raise ValueError("times: only with waypoints (a straight line takes duration)")
            return self
        if self.x_start is not None or self.x_end is not None:
            raise ValueError("waypoints: give either x_start and x_end (a straight line) or waypoints, not both")
        k = len(self.waypoints)
        if k < 2:
            raise ValueError(f"waypoints: need at least 2 poses (the first is the start), got {k}")
        if any(len(p) != len(self.waypoints[0]) for p in self.waypoints):
            raise ValueError(f"waypoints: every pose needs the same size, got {[len(p) for p in self.waypoints]}")
        if self.times is None:
            _set(self, times=[self.duration * i / (k - 1) for i in range(k)])
            return self
        t = self.times
        if len(t) != k:
            raise ValueError(f"times: {len(t)} times for {k} waypoints; give one per waypoint")
        if t[0] != 0 or any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError(f"times: must start at 0 and increase strictly, got {t}")
        if not math.isclose(t[-1], self.duration, rel_tol=1e-12):
            raise ValueError(f"times: the last waypoint's time {t[-1]:g} s must be the task's duration "
                             f"{self.duration:g} s; set duration = {t[-1]:g}")
        return self

    def poses(self) -> list[tuple[float, ...]]:
        """The path's given poses: the line's two ends or the waypoints."""
        return list(self.waypoints) if self.waypoints is not None else [p for p in (self.x_start, self.x_end) if p]


class DisturbanceSpec(_Spec):
    """Joint torque disturbance, windowed sines on every joint (passive ones too).

    ``"paper"``: τ_d1, τ_d2 of paper §6 (two 3-joint arms); ``"effort"``: the same windowed
    sines scaled to the robot, amplitudes 1 % of each joint's URDF effort limit
    (:func:`coopmanip.experiments.build.effort_disturbance`; the default with arms from URDF);
    ``"none"``. ``scale`` multiplies the amplitudes.
    """

    kind: Literal["paper", "effort", "none"] = "paper"
    scale: float = Field(1.0, ge=0)


class SensorSpec(_Spec):
    """Sensor noise (standard deviations, 0: none), encoder resolution, sensor filters and
    where the indexes come from (:class:`coopmanip.simulation.SensorModel`; unset: ideal)."""

    q: float = Field(0.0, ge=0)
    dq: float = Field(0.0, ge=0)
    h: float = Field(0.0, ge=0)
    encoder_counts: int | None = Field(None, ge=16, le=2**30)
    velocity_filter: float | None = Field(None, gt=0)
    wrench_filter: float | None = Field(None, gt=0)
    indexes_from: Literal["plant", "measured"] = "plant"


class CompensationSpec(_Spec):
    """The controller's friction feedforward (:mod:`coopmanip.controllers.compensation`): the estimate
    of each joint's Coulomb (N m) and viscous (N m s/rad) friction, on the desired or the measured joint
    velocity; zero at passive joints. Defaults: the calibrated compensated level (SPEC §6)."""

    enabled: bool = True
    coulomb: PerJoint = DEFAULT_COMPENSATION_COULOMB
    viscous: PerJoint = DEFAULT_COMPENSATION_VISCOUS
    coulomb_velocity: float = Field(0.01, gt=0)
    velocity: Literal["desired", "measured"] = "desired"


# --- controllers ------------------------------------------------------------------------------


def _error_poles(v):
    """``[a, b]``: two real numbers > 0 (s⁻¹), the error dynamics (s + a)(s + b) of every coordinate."""
    if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(_is_number(x) for x in v)):
        raise ValueError(f"expected two numbers [a, b] (s⁻¹), the closed-loop error dynamics (s + a)(s + b) of "
                         f"every object coordinate, got {v!r}")
    a, b = (float(x) for x in v)
    if not (math.isfinite(a) and math.isfinite(b) and a > 0 and b > 0):
        raise ValueError(f"both poles must be finite and > 0 s⁻¹ (the error decays as e^(-a t), e^(-b t)), "
                         f"got {_plain(list(v))!r}")
    return (a, b)


ErrorPoles = _typed(_error_poles, "two poles > 0 (s⁻¹)")

#: The weights that ``error_poles`` sizes, by controller kind: giving both is refused (one decides).
POLE_SIZED_WEIGHTS: dict[str, tuple[str, ...]] = {
    "game": ("Q1", "Q2", "R"),
    "lpv": ("velocity_weight", "position_weight"),
    "computed-torque": ("kp", "kd"),
    "hybrid": ("kp", "kd"),
}


class _PoleSized(_Spec):
    """A controller whose weights ``error_poles = [a, b]`` may size instead (SPEC §8)."""

    #: (s⁻¹) the nominal closed loop's error dynamics (s + a)(s + b) on every object coordinate; the
    #: weights are then sized from the nominal model (:mod:`coopmanip.experiments.synthesis`).
    error_poles: ErrorPoles | None = None

    @model_validator(mode="after")
    def _poles_or_weights(self):
        if self.error_poles is not None:
            given = ", ".join("controller." + k for k in POLE_SIZED_WEIGHTS[self.kind] if k in self.model_fields_set)
            if given:
                raise ValueError(f"error_poles and {given}: both size the {self.kind} controller's weights; give "
                                 f"error_poles or the weights, not both")
        return self



class GameSpec(_PoleSized):
    """Nonlinear H∞ via game theory (paper §5): each weight a number (× I), n numbers (the
    diagonal) or an n×n list, n the object's DOF (3 planar, 6 spatial).

    Chen's convention (SPEC §2): Q1, Q2 are square-root factors. Paper §6.1 values.
    """

    kind: Literal["game"]
    gamma: float = Field(PAPER_GAME_WEIGHTS.gamma, gt=0)
    Q1: Weight = PAPER_GAME_WEIGHTS.Q1
    Q2: Weight = PAPER_GAME_WEIGHTS.Q2
    Q12: Weight = PAPER_GAME_WEIGHTS.Q12
    R: Weight = PAPER_GAME_WEIGHTS.R


def _number_list(v):
    if isinstance(v, (list, tuple)) and v and all(_is_number(x) for x in v):
        return tuple(float(x) for x in v)
    raise ValueError(f"expected a list of numbers, one per scheduled coordinate, got {v!r}")


VecN = _typed(_number_list, "one number per scheduled coordinate")


class LpvSpec(_PoleSized):
    """Quasi-LPV H∞ state feedback (paper §3–4, §6.1).

    ``schedule``: the pose-error coordinates ρ is made of, by name: any subset of
    ["x", "y", "phi"] (planar) or ["x", "y", "z", "roll", "pitch", "yaw"] (spatial);
    default the paper's full set in the plane and ["x", "z"] in space
    (:data:`coopmanip.controllers.design.DEFAULT_SCHEDULE`, where the choice is
    justified); A(ρ) holds the others at zero error. ``rho_bound`` is the half-width of
    P and ``rate_bound`` is ν, one value per scheduled coordinate in schedule order (m
    and m/s for a translation, deg and deg/s for an angle); default the paper's values
    for each coordinate, 0.1 m (0.05 m in space) and 0.06 m/s, 9° and 6°/s
    (:meth:`bounds`). ``grid_points`` per parameter;
    ``basis`` of X(ρ): "paper" (translations affine, angles by their cosine: [1, ρ_x,
    ρ_y, cos ρ_φ] in the plane), "affine" ([1, ρ]) or "constant"; γ is minimised
    under ``x_min I ≤ X ≤ x_max I``, then re-solved at ``backoff · γ_min``;
    the certificate is re-checked on a grid ``check_factor`` times as dense
    (SPEC §2). ``solver``: "CLARABEL" or any cvxpy solver name;
    ``time_limit_s`` bounds all solver calls together. ``evaluation_time``: the
    reference instant at which A(ρ) of eq. (22) is evaluated (default mid-path).

    ``velocity_weight`` (w_v, ≥ 0) and ``position_weight`` (w_p, > 0): the performance
    output z1 = C1 x̃, C1 = diag(w_v, w_p), each a number (every coordinate) or n numbers
    (one per pose coordinate, s⁻¹ and s⁻² in SI units); default 1, C1 = I (the paper's,
    §6.1). With B1 = B2 and z2 = u the design at level γ has, for the double integrator,
    the error poles a, b with a·b = w_p / √(1 − γ⁻²) and (a + b)² = (w_v² + 2ab)/(1 − γ⁻²)
    (:func:`coopmanip.controllers.design.error_weights`, which inverts this); the LMIs
    are then solved in coordinates scaled by Ω = diag(√w_p) (:func:`~coopmanip.controllers.
    design.weight_scaling`), where x_min and x_max bound the scaled D⁻¹XD⁻¹.
    """

    kind: Literal["lpv"]
    schedule: list[str] | None = None
    grid_points: int = Field(3, ge=2, le=9)
    rho_bound: VecN | None = None
    rate_bound: VecN | None = None
    basis: Literal["paper", "affine", "constant"] = "paper"
    solver: str = Field("CLARABEL", min_length=1)
    time_limit_s: float = Field(60.0, gt=0)
    backoff: float = Field(1.2, ge=1.0)
    x_min: float = Field(1e-3, gt=0)
    x_max: float = Field(1e3, gt=0)
    check_factor: int = Field(2, ge=2, le=8)
    #: time along the task (s) whose reference (x̄_o, ẋ̄_o) A(ρ) is evaluated at: x_o = x̄_o + ρ, ẋ_o = ẋ̄_o
    #: (SPEC §2); default: mid-path, where the reference speed peaks.
    evaluation_time: float | None = Field(None, ge=0)
    #: C1 = diag(velocity_weight, position_weight): the weights of the velocity and position
    #: error in the performance output (a number or one per pose coordinate); default C1 = I.
    velocity_weight: NonNegPerComponent = 1.0
    position_weight: NonNegPerComponent = 1.0

    @model_validator(mode="after")
    def _bounds(self):
        from coopmanip.controllers.design import POSE_COORDINATES

        wp = self.position_weight
        if min(wp if isinstance(wp, tuple) else (wp,)) <= 0:
            raise ValueError(f"position_weight: every weight must be > 0 (it sets the stiffness), got {wp!r}")

        if self.schedule is not None:
            known = list(dict.fromkeys(POSE_COORDINATES[3] + POSE_COORDINATES[6]))
            bad = [v for v in self.schedule if v not in known]
            if bad or not self.schedule or len(set(self.schedule)) != len(self.schedule):
                why = f"unknown coordinate {bad[0]!r}" if bad else "empty or with a repeated name"
                raise ValueError(f"schedule: {why}, got {self.schedule!r}; choose from x, y, phi (planar) or "
                                 f"x, y, z, roll, pitch, yaw (spatial)")
            for name in ("rho_bound", "rate_bound"):
                value = getattr(self, name)
                if value is not None and len(value) != len(self.schedule):
                    raise ValueError(f"{name}: {len(value)} values for the {len(self.schedule)} scheduled "
                                     f"coordinates {self.schedule}; give one per coordinate")
        if self.rho_bound is not None and min(self.rho_bound) <= 0:
            raise ValueError(f"rho_bound: every half-width must be > 0, got {list(self.rho_bound)}")
        if self.rate_bound is not None and min(self.rate_bound) < 0:
            raise ValueError(f"rate_bound: every bound must be ≥ 0, got {list(self.rate_bound)}")
        if not self.x_min < self.x_max:
            raise ValueError(f"x_min: {self.x_min!r} must be below x_max = {self.x_max!r}")
        return self

    def bounds(self, schedule: Sequence[str], n: int = 3) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """``(rho_bound, rate_bound)`` for the coordinates ``schedule`` of an n-dimensional
        object, in file units (m, deg): the given values, else the default of each coordinate.

        Defaults: a translation ±0.1 m and 0.06 m/s in the plane (the paper's x, y, §6.1),
        ±0.05 m in space (:data:`coopmanip.controllers.design.DEFAULT_TRANSLATION_BOUND`);
        an angle ±9° and 6°/s (the paper's φ).
        """
        from coopmanip.controllers.design import ANGULAR_COORDINATES, DEFAULT_TRANSLATION_BOUND

        translation = DEFAULT_TRANSLATION_BOUND.get(n, PAPER_RHO_BOUND_DEG[0])
        rho = self.rho_bound or tuple(PAPER_RHO_BOUND_DEG[2] if v in ANGULAR_COORDINATES else translation
                                      for v in schedule)
        rate = self.rate_bound or tuple(PAPER_RATE_BOUND_DEG[2] if v in ANGULAR_COORDINATES else
                                        PAPER_RATE_BOUND_DEG[0] for v in schedule)
        return tuple(rho), tuple(rate)


class ComputedTorqueSpec(_PoleSized):
    """Computed torque in object space, ``ẍ_c = ẍ^d − K_d ė − K_p e``; gains one number or one per axis.

    Default gains: K_p = 100 s⁻², K_d = 20 s⁻¹ on every axis, a critically damped
    error with poles at −10 rad/s, the position-error pole ``T11⁻¹ T12`` of the game-
    theory design with the paper's weights, so the comparison is about the
    structure of the laws and not their bandwidth.
    """

    kind: Literal["computed-torque"]
    kp: PositiveGains = 100.0
    kd: NonNegGains = 20.0


class HybridSpec(_PoleSized):
    """Hybrid position/force control (refs 7–8, Tinós, Terra & Ishihara): computed torque
    in object space through eq. (6)/(11) plus the squeeze integral law (needs
    ``squeeze.enabled``). Gains as :class:`ComputedTorqueSpec`."""

    kind: Literal["hybrid"]
    kp: PositiveGains = 100.0
    kd: NonNegGains = 20.0


ControllerSpec = Annotated[Union[GameSpec, LpvSpec, ComputedTorqueSpec, HybridSpec], Field(discriminator="kind")]
CONTROLLER_KINDS = {"game": GameSpec, "lpv": LpvSpec, "computed-torque": ComputedTorqueSpec, "hybrid": HybridSpec}


class SqueezeSpec(_Spec):
    """Integral squeeze-force law, eqs. (13)–(16): ``λ_c = λ^d + K_i ∫(λ^d − λ) dt``.

    ``gain`` (K_i diagonal, paper 0.9) and ``desired`` (N, N m): one value, or one per
    controlled component (n(m−1) fully actuated, n_e underactuated).
    """

    enabled: bool = True
    gain: NonNegPerComponent = PAPER_SQUEEZE_GAIN
    desired: PerComponent = 0.0


class SimulationSpec(_Spec):
    """Sampling period, simulated duration, index horizon (defaults: the task's) and the plant's RK4
    substeps per period (``"auto"``: :func:`coopmanip.plant.choose_plant_step`'s rule)."""

    dt: float = Field(0.001, gt=0, le=0.1)
    duration: float | None = Field(None, gt=0)
    t_r: float | None = Field(None, gt=0)
    plant_substeps: Any = "auto"

    @field_validator("plant_substeps", mode="before")
    @classmethod
    def _substeps(cls, value):
        from coopmanip.plant import check_substeps

        return check_substeps(value, field=None)


def _spatial(data: Any) -> bool:
    """Whether raw scenario data describes arms from URDF (before validation)."""
    system = data.get("system") if isinstance(data, dict) else None
    arms = system.get("arms") if isinstance(system, dict) else None
    return isinstance(arms, list) and any(isinstance(a, dict) and "urdf" in a for a in arms)


def _weight_size(value) -> int | None:
    """The n of a design weight (``None``: a number, any n)."""
    if isinstance(value, tuple):
        return len(value)
    return None


class FaultSpec(_Spec):
    """An actuator failure while the arms hold the object (SPEC §7), one ``[[faults]]`` table.

    From ``time`` the actuator of ``joint`` of ``arm`` (both 1-based) delivers no torque (the
    joint is free, its encoder still reads; torques are held between control instants, so
    the fault acts from the first instant at or after ``time``). The controller detects it
    ``detection_delay`` later and switches to the underactuated law for the new passive set
    (eq. 11, the squeeze law on λ_Sc); ``switch = false``: it never does.
    """

    time: float = Field(ge=0.0)
    arm: int = Field(ge=1)
    joint: int = Field(ge=1)
    detection_delay: float = Field(0.02, ge=0.0)
    switch: bool = True


class Scenario(_Spec):
    """One experiment: system, plant truth, task, disturbance, sensors, controller, run."""

    name: str | None = None
    description: str = ""
    seed: int = Field(0, ge=0, lt=2**63)
    system: SystemSpec = SystemSpec()
    plant: PlantSpec = PlantSpec()
    task: TaskSpec = TaskSpec()
    disturbance: DisturbanceSpec = DisturbanceSpec()
    sensors: SensorSpec = SensorSpec()
    compensation: CompensationSpec = CompensationSpec()
    controller: ControllerSpec
    squeeze: SqueezeSpec = SqueezeSpec()
    simulation: SimulationSpec = SimulationSpec()
    #: ``[[faults]]``: actuator failures during the run (:class:`FaultSpec`; one per run).
    faults: list[FaultSpec] = Field(default_factory=list)
    #: ``[uncertainty]`` of robustness campaigns, carried as the raw table: a single run ignores it, and
    #: ``coopmanip campaign`` validates it (:func:`coopmanip.campaign.uncertainty.parse_uncertainty`,
    #: errors naming the field, e.g. ``uncertainty.link_mass.low``).
    uncertainty: dict[str, Any] | None = None

    @field_validator("name", mode="after")
    @classmethod
    def _plain_name(cls, name):
        if name is not None and not plain_name(name):
            raise ValueError(f"must be a plain name (letters, digits, '_', '.', '+', '-' and inner spaces, at most 100 "
                             f"characters, not starting with '.'): it names output files and folders; got {name!r}")
        return name

    @model_validator(mode="before")
    @classmethod
    def _spatial_defaults(cls, data):
        """Arms from URDF change four defaults: friction (:data:`SPATIAL_VISCOUS`, :data:`SPATIAL_COULOMB`),
        the disturbance kind ("effort") and friction compensation (off: that friction is an assumption,
        not a calibration); gravity is :class:`SystemSpec`'s."""
        if not _spatial(data):
            return data
        data = copy.deepcopy(data)
        for table, defaults in (("plant", {"viscous": SPATIAL_VISCOUS, "coulomb": SPATIAL_COULOMB}),
                                ("disturbance", {"kind": "effort"}), ("compensation", {"enabled": False})):
            part = data.setdefault(table, {})
            if isinstance(part, dict):
                for key, value in defaults.items():
                    part.setdefault(key, value)
        return data

    @model_validator(mode="after")
    def _consistent(self):
        n_q, n = self.system.n_q, self.system.n
        self._task_matches(n)
        for table, key in (("plant", "viscous"), ("plant", "coulomb"), ("plant", "deadzone"),
                           ("compensation", "viscous"), ("compensation", "coulomb")):
            v = getattr(getattr(self, table), key)
            if isinstance(v, tuple) and len(v) != n_q:
                raise ValueError(f"{table}.{key}: {len(v)} values for {n_q} joints; give one, or one per joint")
        nyquist = 0.5 / self.simulation.dt
        for key in ("velocity_filter", "wrench_filter"):
            f = getattr(self.sensors, key)
            if f is not None and f > nyquist:
                raise ValueError(f"sensors.{key}: {f:g} Hz is above the Nyquist frequency {nyquist:g} Hz of "
                                 f"simulation.dt = {self.simulation.dt:g} s; give a cutoff in (0, {nyquist:g}]")
        if self.simulation.t_r is not None and self.simulation.t_r > self.duration * (1 + 1e-12):
            raise ValueError(
                f"simulation.t_r: {self.simulation.t_r:g} s is beyond the simulated duration {self.duration:g} s"
            )
        at = getattr(self.controller, "evaluation_time", None)
        if at is not None and at > self.task.duration:
            raise ValueError(
                f"controller.evaluation_time: {at:g} s is beyond the task ({self.task.duration:g} s); "
                f"give a time in [0, {self.task.duration:g}]"
            )
        if self.simulation.dt > self.duration:
            key = "simulation.duration" if self.simulation.duration is not None else "task.duration"
            raise ValueError(f"simulation.dt: {self.simulation.dt:g} s is longer than the run ({key} = "
                             f"{self.duration:g} s)")
        self._fits_in_memory()
        if self.controller.kind == "hybrid" and not self.squeeze.enabled:
            raise ValueError(
                "controller.kind: 'hybrid' is computed torque plus squeeze control and needs squeeze.enabled = true; "
                "use kind = 'computed-torque' for position control alone"
            )
        self._controller_matches(n)
        self._faults_allowed(n)
        if self.disturbance.kind == "paper" and self.system.spatial:
            raise ValueError("disturbance.kind: 'paper' is τ_d1, τ_d2 of paper §6 for two 3-joint arms; with arms "
                             "from URDF use 'effort' (scaled to each joint's effort limit) or 'none'")
        if self.disturbance.kind == "effort" and not self.system.spatial:
            raise ValueError("disturbance.kind: 'effort' scales by the URDF effort limits of arms from URDF; planar "
                             "arms have none, use 'paper' or 'none'")
        n_p = sum(self.system.passive_mask)
        m = len(self.system.joints_per_arm)
        if n_q - n_p < n:
            raise ValueError(
                f"system.passive: {n_p} passive joints leave {n_q - n_p} active for an object with {n} DOF; position "
                f"control needs at least {n} active joints (paper §2.3): make fewer joints passive"
            )
        if self.squeeze.enabled:
            n_squeeze = n * (m - 1)
            n_e = n_squeeze if n_p == 0 else (max(n_squeeze - n_p, 0) if n_q - n_p > n else 0)
            if n_e == 0:
                raise ValueError(
                    f"squeeze.enabled: no squeeze component can be controlled (n_e = 0 with {n_q - n_p} active "
                    f"joints, {n_p} passive, {m} arms); set squeeze.enabled = false"
                )
            for key in ("gain", "desired"):
                v = getattr(self.squeeze, key)
                if isinstance(v, tuple) and len(v) != n_e:
                    raise ValueError(
                        f"squeeze.{key}: {len(v)} values, but {n_e} squeeze components are controlled; "
                        f"give one, or {n_e}"
                    )
        return self

    def fault_joint(self) -> int | None:
        """The stacked index (arm 1's joints first) of the failing joint, or ``None``."""
        if not self.faults:
            return None
        f = self.faults[0]
        return sum(self.system.joints_per_arm[: f.arm - 1]) + f.joint - 1

    def _faults_allowed(self, n: int) -> None:
        """One fault, on an existing actuated joint, leaving a passive set the theory allows (n_a ≥ n;
        with squeeze control and a switch, n_e > 0: paper §2.3), within the scenario: at or before its end
        (the longer of the task and ``simulation.duration``), and detected by then where the controller
        switches. A fault after the end of a shortened run has no effect (a shortened run of a fault
        scenario runs without it)."""
        if not self.faults:
            return
        if len(self.faults) > 1:
            raise ValueError(f"faults: {len(self.faults)} tables; one actuator fault per run is supported")
        f, per_arm = self.faults[0], self.system.joints_per_arm
        end = max(self.task.duration, self.duration)
        if f.time > end:
            raise ValueError(f"faults[0].time: {f.time:g} s is after the end of the scenario ({end:g} s, the longer of "
                             f"task.duration and simulation.duration); give a time in [0, {end:g}]")
        if f.switch and f.time + f.detection_delay > end:
            raise ValueError(f"faults[0].detection_delay: {f.detection_delay:g} s puts the switch at "
                             f"{f.time + f.detection_delay:g} s, after the end of the scenario ({end:g} s); give a "
                             f"delay ≤ {end - f.time:g} s, or switch = false for a fault the controller never detects")
        if f.arm > len(per_arm):
            raise ValueError(f"faults[0].arm: {f.arm}, but the system has {len(per_arm)} arms (1-based)")
        if f.joint > per_arm[f.arm - 1]:
            raise ValueError(f"faults[0].joint: {f.joint}, but arm {f.arm} has {per_arm[f.arm - 1]} joints (1-based)")
        mask = list(self.system.passive_mask)
        j = self.fault_joint()
        if mask[j]:
            raise ValueError(f"faults[0]: joint {f.joint} of arm {f.arm} is already passive; a fault needs an "
                             f"actuated joint")
        mask[j] = True
        n_q, n_p, m = len(mask), sum(mask), len(per_arm)
        if n_q - n_p < n:
            raise ValueError(f"faults[0]: after it only {n_q - n_p} joints are active for an object with {n} DOF; "
                             f"position control needs at least {n} (paper §2.3)")
        if self.squeeze.enabled and f.switch and not (n_q - n_p > n and n * (m - 1) - n_p > 0):
            raise ValueError(f"faults[0]: after it no squeeze component can be controlled (n_e = 0 with {n_q - n_p} "
                             f"active joints); set squeeze.enabled = false or faults[0].switch = false")

    def _fits_in_memory(self) -> None:
        """The run's recorded arrays fit :data:`coopmanip.simulation.MAX_RECORDING_BYTES` (refused before any
        work, naming the fields that set the run's length)."""
        from coopmanip.simulation import SimulationError, control_steps

        key = "simulation.duration" if self.simulation.duration is not None else "task.duration"
        try:
            control_steps(self.duration, self.simulation.dt, n=self.system.n, n_q=self.system.n_q,
                          m=len(self.system.joints_per_arm))
        except SimulationError as err:
            raise ValueError(f"{key}, simulation.dt: {str(err).removeprefix('duration: ')}") from None

    def _task_matches(self, n: int) -> None:
        """The task's poses have the system's size and keep clear of the Euler singularity; planar
        defaults filled in."""
        t = self.task
        if t.waypoints is None and not self.system.spatial:
            _set(self, task=t.model_copy(update={"x_start": t.x_start or PAPER_TASK_START,
                                                 "x_end": t.x_end or PAPER_TASK_END}))
            t = self.task
        what = "x, y m, φ deg (planar arms)" if n == 3 else "x, y, z m, roll, pitch, yaw deg (arms from URDF)"
        if t.waypoints is None:
            for key in ("x_start", "x_end"):
                pose = getattr(t, key)
                if pose is None:
                    raise ValueError(f"task.{key}: required with arms from URDF ({what}), or give task.waypoints")
                if len(pose) != n:
                    raise ValueError(f"task.{key}: expected {n} numbers ({what}), got {len(pose)}")
        elif len(t.waypoints[0]) != n:
            raise ValueError(f"task.waypoints: expected poses of {n} numbers ({what}), got {len(t.waypoints[0])}")
        if n == 6:
            limit = 90.0 - t.pitch_margin
            names = ["x_start", "x_end"] if t.waypoints is None else [f"waypoints[{i}]" for i in range(len(t.poses()))]
            for name, pose in zip(names, t.poses()):
                if abs(pose[4]) > limit:
                    raise ValueError(
                        f"task.{name}: pitch {pose[4]:g}° is within {t.pitch_margin:g}° of ±90°, where the "
                        f"Euler-rate map E(φ) is singular (SPEC §5); keep |pitch| ≤ {limit:g}° (or turn the object "
                        "frame)"
                    )

    def _controller_matches(self, n: int) -> None:
        c = self.controller
        keys = ("Q1", "Q2", "Q12", "R") if c.kind == "game" else ("kp", "kd") if c.kind in ("computed-torque",
                                                                                              "hybrid") else ()
        for key in keys:
            size = _weight_size(getattr(c, key))
            if size is not None and size != n:
                form = "a number, n numbers (the diagonal) or an n×n list" if c.kind == "game" else \
                    "a number or one per axis"
                raise ValueError(f"controller.{key}: {size} entries for an object with n = {n} DOF; give "
                                 f"{form.replace('n numbers', f'{n} numbers').replace('n×n', f'{n}×{n}')}")

    @property
    def duration(self) -> float:
        """Simulated duration (s): ``simulation.duration``, else the task's."""
        return self.simulation.duration if self.simulation.duration is not None else self.task.duration

    @property
    def t_r(self) -> float:
        """Index horizon (s): ``simulation.t_r``, else the task duration clipped to the run."""
        return self.simulation.t_r if self.simulation.t_r is not None else min(self.task.duration, self.duration)

    @property
    def underactuated(self) -> bool:
        return any(self.system.passive_mask)

    def resolved(self) -> dict:
        """The scenario as plain data with the defaulted duration and t_r filled in."""
        data = self.model_dump(mode="json")
        data["simulation"]["duration"] = self.duration
        data["simulation"]["t_r"] = self.t_r
        return data


# --- error formatting -------------------------------------------------------------------------


def _unwrap(tp):
    while typing.get_origin(tp) is Annotated:
        tp = typing.get_args(tp)[0]
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return _unwrap(args[0])
    return tp


def _is_model(tp) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _union_models(tp) -> dict[str, type[BaseModel]] | None:
    """For a tagged union of specs, ``{kind: model}``."""
    if typing.get_origin(tp) not in (Union, types.UnionType):
        return None
    out = {}
    for a in typing.get_args(tp):
        a = _unwrap(a)
        if not (_is_model(a) and "kind" in a.model_fields):
            return None
        out[typing.get_args(a.model_fields["kind"].annotation)[0]] = a
    return out


def _walk(loc) -> tuple[str, Any]:
    """Dotted display path of a pydantic ``loc`` and the type found there (tags dropped)."""
    tp: Any = Scenario
    path = ""
    for el in loc:
        tp = _unwrap(tp)
        tags = _union_models(tp)
        if tags is not None and el in tags:
            tp = tags[el]
            continue
        if isinstance(el, int):
            path += f"[{el}]"
            args = typing.get_args(tp)
            tp = args[0] if args else None
            continue
        path += ("." if path else "") + str(el)
        tp = tp.model_fields[el].annotation if _is_model(tp) and el in tp.model_fields else None
    return path, _unwrap(tp) if tp is not None else None


def _allowed_keys(model: type[BaseModel]) -> str:
    return ", ".join(model.model_fields)


def _table_name(path: str, model) -> str:
    if model is Scenario:
        return "the top level"
    kind = ""
    if _is_model(model) and "kind" in model.model_fields:
        kind = f" (kind = {typing.get_args(model.model_fields['kind'].annotation)[0]!r})"
    return f"[{path}]{kind}"


def _one_line_per_field(errors: list[tuple[str, str]]) -> list[str]:
    """Errors of several entries of one list (``arms[0].x``, ``arms[1].x`` …) as one line: the first, and how
    many more (one bad value is one line)."""
    first: dict[str, int] = {}
    more: dict[str, int] = {}
    out: list[str] = []
    for path, line in errors:
        base = re.sub(r"\[\d+\]", "[]", path)
        if base in first and base != path:
            more[base] = more.get(base, 0) + 1
            continue
        first.setdefault(base, len(out))
        out.append(line)
    for base, k in more.items():
        out[first[base]] += f" (and {k} more {'entry' if k == 1 else 'entries'} of {base.split('[]')[0]})"
    return out


def format_validation_error(err: ValidationError) -> list[str]:
    """One line per error: ``dotted.path: what is wrong, got VALUE; what is allowed``; errors of several
    entries of one list are one line (:func:`_one_line_per_field`)."""
    return _one_line_per_field(_validation_lines(err))


def _validation_lines(err: ValidationError) -> list[tuple[str, str]]:
    lines: list[tuple[str, str]] = []
    missing: dict[str, tuple[int, list[str]]] = {}
    for e in err.errors(include_url=False):
        loc, kind, value = e["loc"], e["type"], e.get("input")
        msg = e["msg"]
        if kind == "extra_forbidden":
            parent_path, parent = _walk(loc[:-1])
            path, _ = _walk(loc)
            allowed = _allowed_keys(parent) if _is_model(parent) else "?"
            table = _table_name(parent_path, parent)
            lines.append((path, f"{path}: unknown key in {table}; allowed keys: {allowed}"))
            continue
        path, tp = _walk(loc)
        if kind == "missing":  # the required keys a table lacks: one line for the table
            parent, _, key = path.rpartition(".")
            at = missing.setdefault(parent, (len(lines), []))
            if not at[1]:
                lines.append((path, ""))
            at[1].append(key)
        elif kind in ("union_tag_invalid", "union_tag_not_found"):
            ctx = e.get("ctx", {})
            expected = ctx.get("expected_tags", ", ".join(repr(k) for k in CONTROLLER_KINDS))
            got = f"got {ctx['tag']!r}" if "tag" in ctx else "missing"
            tag = ctx.get("discriminator", "kind").strip(chr(39))
            lines.append((path, f"{path}.{tag}: {got}; allowed: {expected}"))
        elif kind == "value_error" and (tp is None or _is_model(tp)):
            text = msg.removeprefix("Value error, ")
            lines.append((path, f"{path}.{text}" if path and not text.startswith(path) else text))
        else:
            text = msg.removeprefix("Value error, ").replace("Input should be", "must be")
            if kind in ("model_type", "model_attributes_type", "dict_type"):
                text = "must be a table"
            shown = _fmt(value) if not isinstance(value, dict) else "a table"
            if "got" not in text:
                text = f"{text}, got {shown}"
            lines.append((path, f"{path}: {text}"))
    for parent, (at, keys) in missing.items():
        path = f"{parent}.{keys[0]}" if parent else keys[0]
        more = f" (and {', '.join(keys[1:])}" + (f" of [{parent}])" if parent else ")") if keys[1:] else ""
        lines[at] = (path, f"{path}: required, missing{more}")
    return lines


# --- loading ----------------------------------------------------------------------------------


def bundled_dir() -> Path:
    """The folder of the bundled scenario files."""
    return Path(str(resources.files("coopmanip") / "scenarios"))


def bundled_names() -> list[str]:
    """Names of the bundled scenarios, sorted."""
    return sorted(p.stem for p in bundled_dir().glob("*.toml"))


def _field_type(model: type[BaseModel], key: str):
    return _unwrap(model.model_fields[key].annotation)


def _parse_value(key: str, text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()
    except ValueError:  # an integer literal beyond Python's conversion limit (4300 digits)
        raise ScenarioError(f"--set {key}: {text.strip()[:12]}… has more digits than any scenario number (finite "
                            f"and within ±{MAX_MAGNITUDE:g} unless the field says otherwise)") from None


#: One part of an override key: a field name and any 0-based list indexes, ``arms``, ``arms[1]``,
#: ``waypoints[2][0]``.
_KEY_PART = re.compile(r"(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?P<indexes>(?:\[[0-9]+\])*)")


def _split_key(item: str, key: str) -> list[tuple[str, list[int]]]:
    """``system.arms[1].base`` as ``[("system", []), ("arms", [1]), ("base", [])]``; a malformed key refused."""
    parts = []
    for text in key.split("."):
        match = _KEY_PART.fullmatch(text.strip())
        if match is None:
            raise ScenarioError(f"--set {item!r}: expected dotted.key=value with 0-based list indexes where a field "
                                f"is a list, e.g. controller.gamma=3 or system.arms[1].base=[1.1, 0, 0, 0, 0, 180]")
        parts.append((match["name"], [int(i) for i in re.findall(r"[0-9]+", match["indexes"])]))
    return parts


def _list_element_type(tp):
    """The entry type of a list field's type (``None``: not a list)."""
    tp = _unwrap(tp)
    if typing.get_origin(tp) is list:
        args = typing.get_args(tp)
        return _unwrap(args[0]) if args else Any
    return None


def _index_into(key: str, shown: str, node: Any, tp, index: int) -> tuple[Any, Any]:
    """Entry ``index`` of the list ``node`` (a field of type ``tp``, named ``shown``): the entry and its type.
    An index on a field that is not a list, or past the list's end, is refused naming the key."""
    entry_type = _list_element_type(tp)
    if entry_type is None and not (tp is Any and isinstance(node, list)):
        raise ScenarioError(f"--set {key}: {shown} is not a list, so [{index}] indexes nothing; drop the index")
    if not isinstance(node, list) or index >= len(node):
        size = len(node) if isinstance(node, list) else 0
        allowed = f"indexes are 0-based, 0..{size - 1}" if size else "there is no entry to index"
        raise ScenarioError(f"--set {key}: index {index} is out of range: {shown} has {size} "
                            f"{'entry' if size == 1 else 'entries'} in this scenario ({allowed}); give an index "
                            f"in range, or set the whole list")
    return node[index], (Any if entry_type is None else entry_type)


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    """Apply dotted ``key=value`` overrides to raw scenario data (a copy is returned).

    Keys are checked against the schema as they are applied; an unknown key raises
    :class:`ScenarioError` listing the keys allowed at that level. A list field takes 0-based
    indexes into the scenario's list: ``system.arms[1].base=[1.2, 0, 0, 0, 0, 180]``,
    ``faults[0].time=1.0``, ``system.object.grasps[0]=[...]``; an index past the list's end, or on
    a field that is not a list, is refused naming the key.
    """
    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(f"--set {item!r}: expected dotted.key=value, e.g. controller.gamma=3")
        parts = _split_key(item, key)
        value = _parse_value(key, text)
        model: Any = Scenario
        node: Any = data
        shown = ""
        for depth, (part, indexes) in enumerate(parts):
            here = shown
            tags = _union_models(model)
            if tags is not None:  # the controller table: its keys depend on its kind
                kind = node.get("kind")
                if kind not in tags:
                    raise ScenarioError(
                        f"--set {key}: set {here}.kind first (one of {', '.join(map(repr, tags))}), "
                        f"got {kind!r}"
                    )
                model = tags[kind]
            if not _is_model(model):
                raise ScenarioError(f"--set {key}: {here} is a value, not a table")
            if part not in model.model_fields:
                raise ScenarioError(
                    f"--set {key}: unknown key {part!r} in {_table_name(here, model)}; "
                    f"allowed keys: {_allowed_keys(model)}"
                )
            shown = f"{here}.{part}" if here else part
            last = depth == len(parts) - 1
            if not indexes:
                if last:
                    if tags is not None and part == "kind" and node.get("kind") != value:
                        node.clear()  # another controller kind: start from its defaults
                    node[part] = value
                    break
                child = node.get(part)
                if not isinstance(child, dict):
                    child = {}
                    node[part] = child
                node, model = child, _field_type(model, part)
                continue
            container, tp = node.get(part), _field_type(model, part)
            holder, slot = node, part
            for index in indexes:
                entry, tp = _index_into(key, shown, container, tp, index)
                shown += f"[{index}]"
                holder, slot, container = container, index, entry
            if last:
                holder[slot] = value
                break
            if not _is_model(tp):
                raise ScenarioError(f"--set {key}: {shown} is a value, not a table")
            if not isinstance(container, dict):
                container = {}
                holder[slot] = container
            node, model = container, tp
    return data


def parse_scenario(data: dict, *, source: str = "scenario") -> Scenario:
    """Validate raw scenario data; :class:`ScenarioError` (one line per problem) if invalid."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError([f"{source}: {line}" for line in format_validation_error(err)]) from None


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
