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
  ``passive = [[arm, joint], …]`` (1-based); or explicit ``[[system.arms]]`` tables
  (base [x, y, θ°], lengths, masses, com, inertias, passive) with ``[system.object]``
  (mass, inertia, grasps ``[[r_x, r_y, β°], …]``), ``elbows`` (±1 per arm) and
  ``gravity`` [[0, 0]].
* ``[plant]``: what the simulated robot has and the controllers do not model:
  joint friction ``viscous`` (N m s/rad) and ``coulomb`` (N m), each one value for
  every joint or one per joint, ``passive_viscous`` and ``passive_coulomb`` [unset: the
  joint's value above] for the passive joints alone, ``coulomb_velocity`` [0.01 rad/s],
  an actuator ``deadzone`` (N m, one value or one per joint) [0]: the actuator delivers
  ``sign(τ) max(|τ| − deadzone, 0)`` of the commanded ``τ``, and parameter error
  ``mass_scale`` [1.1], ``inertia_scale`` [1.1] (arm links) and ``object_mass_scale``
  [1.2] (the object's mass and inertia). Friction defaults are a calibration
  (:data:`FRICTION_CALIBRATION`, the bundled ``calibration.toml``): the compensated level
  plus the residual on every joint.
* ``[compensation]``: the controller's friction feedforward
  (:mod:`coopmanip.controllers.compensation`): ``enabled`` [true], the estimate
  ``coulomb`` (N m) and ``viscous`` (N m s/rad), one value or one per joint [the
  calibrated level], ``coulomb_velocity`` [0.01 rad/s], ``velocity`` = "desired"
  (``B_q ẋ_o^d``) | "measured" ["desired"]. Passive joints get none.
* ``[task]``: ``x_start`` [[0.20, 0.35, 0°]], ``x_end`` [[0.25, 0.40, 0°]], ``duration``
  [5 s] (paper §6, :mod:`coopmanip.presets`), ``min_sigma`` [0.03]: the smallest arm-Jacobian singular value
  accepted along the path (the default path keeps ≈ 0.12).
* ``[disturbance]``: ``kind`` ["paper"] or "none", ``scale`` [1].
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
  duration, clipped to the simulated duration]: the horizon of the indexes.
* ``[uncertainty]``: the distributions of a robustness campaign. This module only
  checks that it is a table; ``coopmanip campaign`` validates its content
  (:mod:`coopmanip.campaign.uncertainty`), and ``coopmanip run``, a single run of the
  scenario's own plant, ignores it.

Overrides (:func:`apply_overrides`) are dotted ``key=value`` strings whose value is a
TOML literal (``controller.gamma=3``, ``task.x_end=[0.3, 0.4, 0]``); a bare word is
taken as a string (``controller.kind=lpv``). Setting ``controller.kind`` to another
kind starts the ``[controller]`` table afresh from that kind's defaults.
"""

from __future__ import annotations

import copy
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
    model_validator,
)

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
    "DEFAULT_COULOMB",
    "DEFAULT_VISCOUS",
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


class ScenarioError(ValueError):
    """A scenario that cannot be read or is invalid; one line per problem in ``lines``."""

    def __init__(self, lines: str | Sequence[str]):
        self.lines = [lines] if isinstance(lines, str) else list(lines)
        super().__init__("\n".join(self.lines))


# --- value types with one clear error each ----------------------------------------------------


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


def _matrix3(v):
    if _is_number(v):
        return float(v)
    if (
        isinstance(v, (list, tuple))
        and len(v) == 3
        and all(isinstance(r, (list, tuple)) and len(r) == 3 and all(_is_number(x) for x in r) for r in v)
    ):
        return tuple(tuple(float(x) for x in r) for r in v)
    raise ValueError(f"expected a number (that number × I₃) or a 3×3 list of numbers, got {v!r}")


def _vec3(v):
    if isinstance(v, (list, tuple)) and len(v) == 3 and all(_is_number(x) for x in v):
        return tuple(float(x) for x in v)
    raise ValueError(f"expected a list of 3 numbers, got {v!r}")


def _number_or_vec3(v):
    if _is_number(v):
        return float(v)
    return _vec3(v)


def _plain(v):
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _typed(fn, doc: str):
    return Annotated[Any, PlainValidator(fn), PlainSerializer(_plain), Field(description=doc)]


PerJoint = _typed(_number_or_list(length_hint="one for all joints, or one per joint", nonneg=True), "per joint")
PerComponent = _typed(_number_or_list(length_hint="one for all, or one per component", nonneg=False), "per comp.")
NonNegPerComponent = _typed(_number_or_list(length_hint="one for all, or one per component", nonneg=True), "gain")
Matrix3 = _typed(_matrix3, "scalar × I₃ or 3×3")
Vec3 = _typed(_vec3, "3 numbers")
NumberOrVec3 = _typed(_number_or_vec3, "number or 3 numbers")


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
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


# --- system -----------------------------------------------------------------------------------


class ArmSpec(_Spec):
    """One planar serial arm; per link lengths (m), masses (kg), com (m), inertias (kg m²)."""

    base: Vec3 = (0.0, 0.0, 0.0)  # x (m), y (m), θ (deg)
    lengths: list[Annotated[float, Field(gt=0)]]
    masses: list[Annotated[float, Field(ge=0)]]
    com: list[float]
    inertias: list[Annotated[float, Field(ge=0)]]
    passive: list[bool] | None = None

    @model_validator(mode="after")
    def _same_lengths(self):
        n = len(self.lengths)
        for name in ("masses", "com", "inertias") + (("passive",) if self.passive is not None else ()):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name}: {len(getattr(self, name))} values for {n} links; give one per link")
        return self


class ObjectSpec(_Spec):
    """The held object: mass (kg), inertia about its COM (kg m²), grasps ``[r_x m, r_y m, β°]``."""

    mass: float = Field(gt=0)
    inertia: float = Field(gt=0)
    grasps: list[Vec3]


class SystemSpec(_Spec):
    """The cooperative system: a preset or explicit arms, and which joints are passive."""

    preset: Literal["uarm2"] | None = None
    underactuated: bool = False
    passive: list[Annotated[list[int], Field(min_length=2, max_length=2)]] = []
    arms: list[ArmSpec] | None = None
    object: ObjectSpec | None = None
    elbows: list[Literal[1, -1]] | None = None
    gravity: Annotated[list[float], Field(min_length=2, max_length=2)] = [0.0, 0.0]

    @model_validator(mode="after")
    def _preset_or_arms(self):
        if self.arms is not None and self.preset is not None:
            raise ValueError("preset: give either preset or explicit arms, not both")
        if self.arms is None:
            if self.object is not None or self.elbows is not None:
                raise ValueError("object: object and elbows go with explicit arms; the preset defines its own")
            object.__setattr__(self, "preset", self.preset or "uarm2")
        else:
            if self.object is None:
                raise ValueError("object: explicit arms need a [system.object] table")
            if len(self.object.grasps) != len(self.arms):
                raise ValueError(f"object: {len(self.object.grasps)} grasps for {len(self.arms)} arms; one per arm")
            if self.elbows is not None and len(self.elbows) != len(self.arms):
                raise ValueError(f"elbows: {len(self.elbows)} values for {len(self.arms)} arms; one per arm")
        joints = self.joints_per_arm
        for arm, joint in self.passive:
            if not 1 <= arm <= len(joints) or not 1 <= joint <= joints[arm - 1]:
                raise ValueError(
                    f"passive: [{arm}, {joint}] is not a joint; arms are 1..{len(joints)}, "
                    f"joints 1..{max(joints)} (1-based [arm, joint] pairs)"
                )
        return self

    @property
    def joints_per_arm(self) -> list[int]:
        return [3, 3] if self.arms is None else [len(a.lengths) for a in self.arms]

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
    (unset: the joint's value of ``viscous`` / ``coulomb``).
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


class TaskSpec(_Spec):
    """Straight line with a quintic time law (paper §6); orientations in degrees."""

    x_start: Vec3 = PAPER_TASK_START
    x_end: Vec3 = PAPER_TASK_END
    duration: float = Field(PAPER_TASK_DURATION, gt=0)
    min_sigma: float = Field(0.03, ge=0)


class DisturbanceSpec(_Spec):
    """Joint torque disturbance: the paper's τ_d1, τ_d2 (§6), scaled, or none."""

    kind: Literal["paper", "none"] = "paper"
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


class GameSpec(_Spec):
    """Nonlinear H∞ via game theory (paper §5): weights are scalars (× I₃) or 3×3 lists.

    Chen's convention (SPEC §2): Q1, Q2 are square-root factors. Paper §6.1 values.
    """

    kind: Literal["game"]
    gamma: float = Field(PAPER_GAME_WEIGHTS.gamma, gt=0)
    Q1: Matrix3 = PAPER_GAME_WEIGHTS.Q1
    Q2: Matrix3 = PAPER_GAME_WEIGHTS.Q2
    Q12: Matrix3 = PAPER_GAME_WEIGHTS.Q12
    R: Matrix3 = PAPER_GAME_WEIGHTS.R


class LpvSpec(_Spec):
    """Quasi-LPV H∞ state feedback (paper §3–4, §6.1).

    ``rho_bound`` is the half-width of P (m, m, deg), ``rate_bound`` is ν
    (m/s, m/s, deg/s); ``grid_points`` per parameter; ``basis`` of X(ρ): "paper"
    ([1, ρ_x, ρ_y, cos ρ_φ]), "affine" ([1, ρ]) or "constant"; γ is minimised
    under ``x_min I ≤ X ≤ x_max I``, then re-solved at ``backoff · γ_min``;
    the certificate is re-checked on a grid ``check_factor`` times as dense
    (SPEC §2). ``solver``: "CLARABEL" or any cvxpy solver name;
    ``time_limit_s`` bounds all solver calls together. ``evaluation_time``: the
    reference instant at which A(ρ) of eq. (22) is evaluated (default mid-path).
    """

    kind: Literal["lpv"]
    grid_points: int = Field(3, ge=2, le=9)
    rho_bound: Vec3 = PAPER_RHO_BOUND_DEG
    rate_bound: Vec3 = PAPER_RATE_BOUND_DEG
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

    @model_validator(mode="after")
    def _bounds(self):
        if min(self.rho_bound) <= 0:
            raise ValueError(f"rho_bound: every half-width must be > 0, got {list(self.rho_bound)}")
        if min(self.rate_bound) < 0:
            raise ValueError(f"rate_bound: every bound must be ≥ 0, got {list(self.rate_bound)}")
        if not self.x_min < self.x_max:
            raise ValueError(f"x_min: {self.x_min!r} must be below x_max = {self.x_max!r}")
        return self


class ComputedTorqueSpec(_Spec):
    """Computed torque in object space, ``ẍ_c = ẍ^d − K_d ė − K_p e``.

    Default gains: K_p = 100 s⁻², K_d = 20 s⁻¹ on every axis, a critically damped
    error with poles at −10 rad/s, the position-error pole ``T11⁻¹ T12`` of the game-
    theory design with the paper's weights, so the comparison is about the
    structure of the laws and not their bandwidth.
    """

    kind: Literal["computed-torque"]
    kp: NumberOrVec3 = 100.0
    kd: NumberOrVec3 = 20.0


class HybridSpec(_Spec):
    """Hybrid position/force control (refs 7–8, Tinós, Terra & Ishihara): computed torque
    in object space through eq. (6)/(11) plus the squeeze integral law (needs
    ``squeeze.enabled``). Gains as :class:`ComputedTorqueSpec`."""

    kind: Literal["hybrid"]
    kp: NumberOrVec3 = 100.0
    kd: NumberOrVec3 = 20.0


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
    """Sampling period, simulated duration and index horizon (defaults: the task's)."""

    dt: float = Field(0.001, gt=0, le=0.1)
    duration: float | None = Field(None, gt=0)
    t_r: float | None = Field(None, gt=0)


class Scenario(_Spec):
    """One experiment: system, plant truth, task, disturbance, sensors, controller, run."""

    name: str | None = None
    description: str = ""
    seed: int = Field(0, ge=0)
    system: SystemSpec = SystemSpec()
    plant: PlantSpec = PlantSpec()
    task: TaskSpec = TaskSpec()
    disturbance: DisturbanceSpec = DisturbanceSpec()
    sensors: SensorSpec = SensorSpec()
    compensation: CompensationSpec = CompensationSpec()
    controller: ControllerSpec
    squeeze: SqueezeSpec = SqueezeSpec()
    simulation: SimulationSpec = SimulationSpec()
    #: ``[uncertainty]`` of robustness campaigns, carried as the raw table: a single run ignores it, and
    #: ``coopmanip campaign`` validates it (:func:`coopmanip.campaign.uncertainty.parse_uncertainty`,
    #: errors naming the field, e.g. ``uncertainty.link_mass.low``).
    uncertainty: dict[str, Any] | None = None

    @model_validator(mode="after")
    def _consistent(self):
        n_q = self.system.n_q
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
            raise ValueError(f"simulation.dt: {self.simulation.dt:g} s is longer than the run ({self.duration:g} s)")
        if self.controller.kind == "hybrid" and not self.squeeze.enabled:
            raise ValueError(
                "controller.kind: 'hybrid' is computed torque plus squeeze control and needs squeeze.enabled = true; "
                "use kind = 'computed-torque' for position control alone"
            )
        if self.squeeze.enabled:
            n_p = sum(self.system.passive_mask)
            m = len(self.system.joints_per_arm)
            n_squeeze = 3 * (m - 1)
            n_e = n_squeeze if n_p == 0 else (max(n_squeeze - n_p, 0) if n_q - n_p > 3 else 0)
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


def format_validation_error(err: ValidationError) -> list[str]:
    """One line per error: ``dotted.path: what is wrong, got VALUE; what is allowed``."""
    lines = []
    for e in err.errors(include_url=False):
        loc, kind, value = e["loc"], e["type"], e.get("input")
        msg = e["msg"]
        if kind == "extra_forbidden":
            parent_path, parent = _walk(loc[:-1])
            path, _ = _walk(loc)
            allowed = _allowed_keys(parent) if _is_model(parent) else "?"
            lines.append(f"{path}: unknown key in {_table_name(parent_path, parent)}; allowed keys: {allowed}")
            continue
        path, tp = _walk(loc)
        if kind == "missing":
            lines.append(f"{path}: required, missing")
        elif kind in ("union_tag_invalid", "union_tag_not_found"):
            ctx = e.get("ctx", {})
            expected = ctx.get("expected_tags", ", ".join(repr(k) for k in CONTROLLER_KINDS))
            got = f"got {ctx['tag']!r}" if "tag" in ctx else "missing"
            lines.append(f"{path}.{ctx.get('discriminator', 'kind').strip(chr(39))}: {got}; allowed: {expected}")
        elif kind == "value_error" and (tp is None or _is_model(tp)):
            text = msg.removeprefix("Value error, ")
            lines.append(f"{path}.{text}" if path and not text.startswith(path) else text)
        else:
            text = msg.removeprefix("Value error, ").replace("Input should be", "must be")
            if kind in ("model_type", "model_attributes_type", "dict_type"):
                text = "must be a table"
            shown = _fmt(value) if not isinstance(value, dict) else "a table"
            if "got" not in text:
                text = f"{text}, got {shown}"
            lines.append(f"{path}: {text}")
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


def _parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    """Apply dotted ``key=value`` overrides to raw scenario data (a copy is returned).

    Keys are checked against the schema as they are applied; an unknown key raises
    :class:`ScenarioError` listing the keys allowed at that level.
    """
    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        parts = key.split(".")
        if not sep or not key or any(not p for p in parts):
            raise ScenarioError(f"--set {item!r}: expected dotted.key=value, e.g. controller.gamma=3")
        value = _parse_value(text)
        model: Any = Scenario
        node = data
        for depth, part in enumerate(parts):
            here = ".".join(parts[:depth]) or ""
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
            last = depth == len(parts) - 1
            if last:
                if tags is not None and part == "kind" and node.get("kind") != value:
                    node.clear()  # another controller kind: start from its defaults
                node[part] = value
            else:
                child = node.get(part)
                if not isinstance(child, dict):
                    child = {}
                    node[part] = child
                node = child
                model = _field_type(model, part)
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
        if not path.is_file():
            raise ScenarioError(f"scenario file {text!r}: no such file")
        return path
    names = bundled_names()
    if text not in names:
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
    data.setdefault("name", path.stem)
    return data, (path.name if path.parent == bundled_dir() else str(path))


def load_scenario(name_or_path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Load a bundled scenario by name, or a TOML file by path, then apply overrides.

    ``name`` defaults to the file's stem. Raises :class:`ScenarioError`.
    """
    data, source = read_scenario_data(name_or_path)
    data = apply_overrides(data, overrides)
    return parse_scenario(data, source=source + (" (with --set)" if overrides else ""))
