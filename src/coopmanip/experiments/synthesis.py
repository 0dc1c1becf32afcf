"""From a scenario to the position law's design, as a typed record.

:func:`synthesize` designs the law of ``[controller]`` on the nominal model with the
numerical methods of :mod:`coopmanip.synthesis` and returns one of

* :class:`GameTheoryRecord`: game-theory H∞, eq. (27) in closed form (paper §5);
* :class:`LpvRecord`: quasi-LPV H∞, the gridded LMIs (19) for ``A(ρ)`` of eq. (22)
  (paper §3–4, §6.1), through the disk cache (:mod:`coopmanip.synthesis.cache`);
* :class:`PdRecord`: computed torque or the hybrid baseline, PD gains in object
  space (no synthesis).

Each record gives its attenuation level ``gamma`` (``None`` for PD), the position law
it designs (:meth:`law`) and its plain-data form for ``summary.json`` (:meth:`to_dict`,
a public format). Its text form is :func:`coopmanip.io.text.synthesis_lines`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar, Literal, Union

import numpy as np

from coopmanip.controllers.design import (
    ANGULAR_COORDINATES,
    DEFAULT_SCHEDULE,
    POSE_COORDINATES,
    check_lpv_pitch,
    error_input_matrix,
    error_weights,
    inertia_along_task,
    lpv_pole_floor,
    pole_gains,
    quasi_lpv_a,
    schedule_indices,
    weight_scaling,
)
from coopmanip.controllers.laws import ComputedTorqueLaw, GameTheoryLaw, LpvLaw
from coopmanip.experiments.scenario import LpvSpec, Scenario, ScenarioError
from coopmanip.model.arm import KinematicsError
from coopmanip.model.system import CooperativeSystem
from coopmanip.synthesis.errors import SynthesisError
from coopmanip.synthesis.game import GameTheorySolution
from coopmanip.task import QuinticTask

if TYPE_CHECKING:  # a run of another design does not load the LPV synthesis
    from coopmanip.synthesis.lpv import LpvSynthesis

__all__ = [
    "GameTheoryRecord",
    "LpvRecord",
    "PdRecord",
    "PoleSizing",
    "SynthesisRecord",
    "lpv_bounds",
    "lpv_design",
    "lpv_schedule",
    "lpv_weights",
    "pole_sizing",
    "synthesize",
]


#: Reference instants along the task at which M̄'s range is reported (fractions of the duration).
_RANGE_SAMPLES = 21


@dataclass(frozen=True, eq=False)
class PoleSizing:
    """How ``error_poles = [a, b]`` sized a controller's weights (SPEC §8).

    ``kp = a·b`` (s⁻²) and ``kd = a + b`` (s⁻¹) per coordinate; ``inertia`` is the nominal M̄ at
    ``time`` (s along the task, the sizing point), ``diag_min`` and ``diag_max`` the range of M̄'s
    diagonal over the task, ``eig_min`` and ``eig_max`` that of its eigenvalues; ``weights``: the
    fields the poles set, in scenario units (numbers or nested lists).
    """

    poles: tuple[float, float]
    time: float
    inertia: np.ndarray
    diag_min: np.ndarray
    diag_max: np.ndarray
    eig_min: float
    eig_max: float
    weights: dict = field(default_factory=dict)

    @property
    def kp(self) -> float:
        return pole_gains(*self.poles)[0]

    @property
    def kd(self) -> float:
        return pole_gains(*self.poles)[1]

    def to_dict(self) -> dict:
        return {
            "error_poles": list(self.poles), "kp": self.kp, "kd": self.kd, "sizing_time": self.time,
            "inertia_at_sizing": self.inertia.tolist(), "inertia_diagonal_min": self.diag_min.tolist(),
            "inertia_diagonal_max": self.diag_max.tolist(), "inertia_eigenvalue_min": self.eig_min,
            "inertia_eigenvalue_max": self.eig_max, "weights": self.weights,
        }


def _with_sizing(out: dict, sizing: PoleSizing | None) -> dict:
    if sizing is not None:
        out["pole_sizing"] = sizing.to_dict()
    return out


@dataclass(frozen=True, eq=False)
class GameTheoryRecord:
    """Game-theory H∞ design (eq. 27, Chen, Lee & Feng): the closed-form solution."""

    solution: GameTheorySolution
    sizing: PoleSizing | None = None
    kind: ClassVar[str] = "game"

    @property
    def gamma(self) -> float:
        return self.solution.gamma

    def law(self) -> GameTheoryLaw:
        """The position law of eqs. (25) and (28)."""
        return GameTheoryLaw(self.solution)

    def to_dict(self) -> dict:
        return _with_sizing(self.solution.to_dict(), self.sizing)


@dataclass(frozen=True, eq=False)
class LpvRecord:
    """Quasi-LPV H∞ design (eq. 19): the certified synthesis."""

    synthesis: LpvSynthesis
    sizing: PoleSizing | None = None
    kind: ClassVar[str] = "lpv"

    @property
    def gamma(self) -> float:
        return self.synthesis.gamma

    def law(self) -> LpvLaw:
        """The scheduled state feedback ``u = −(B2ᵀ X⁻¹(ρ) + C2) x̃``."""
        return LpvLaw(self.synthesis)

    @property
    def schedule(self) -> tuple[str, ...] | None:
        """Names of the scheduled pose-error coordinates, the order of ρ."""
        return self.synthesis.schedule

    @property
    def rho_indices(self) -> tuple[int, ...]:
        """Positions in x_o of the entries of ρ."""
        return self.law().rho_indices

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(ρ half-widths, ν)`` in SI units, one entry per scheduled coordinate."""
        o = self.synthesis.options
        return np.array(o.rho_upper), np.array(o.rate_bounds)

    def to_dict(self) -> dict:
        return _with_sizing(self.synthesis.to_dict(), self.sizing)


@dataclass(frozen=True, eq=False)
class PdRecord:
    """Computed torque or hybrid: ``ẍ_c = ẍ^d − K_d ė − K_p e`` with diagonal gains (no synthesis)."""

    kind: Literal["computed-torque", "hybrid"]
    kp: np.ndarray  # (n,) 1/s²
    kd: np.ndarray  # (n,) 1/s
    sizing: PoleSizing | None = None

    @property
    def gamma(self) -> None:
        return None

    @property
    def natural_frequency(self) -> np.ndarray:
        """rad/s, of the error dynamics ``ë + K_d ė + K_p e = 0``."""
        return np.sqrt(self.kp)

    @property
    def damping_ratio(self) -> np.ndarray:
        return self.kd / (2 * np.sqrt(self.kp))

    def law(self) -> ComputedTorqueLaw:
        return ComputedTorqueLaw(self.kp, self.kd)

    def to_dict(self) -> dict:
        return _with_sizing({
            "method": self.kind.replace("-", "_"),
            "kp": self.kp.tolist(),
            "kd": self.kd.tolist(),
            "natural_frequency": self.natural_frequency.tolist(),
            "damping_ratio": self.damping_ratio.tolist(),
        }, self.sizing)


#: The design of a position law: one of the three records.
SynthesisRecord = Union[GameTheoryRecord, LpvRecord, PdRecord]


def _matrix(value, n: int = 3) -> np.ndarray:
    """A design weight: a number × I_n, n numbers on the diagonal, or the n×n matrix."""
    a = np.asarray(value, dtype=float)
    return a * np.eye(n) if a.ndim == 0 else np.diag(a) if a.ndim == 1 else a


def _vector(value, n: int = 3) -> np.ndarray:
    return np.full(n, float(value)) if np.isscalar(value) else np.asarray(value, dtype=float)


def lpv_schedule(spec: LpvSpec, n: int) -> tuple[str, ...]:
    """The scheduled coordinates of ``spec`` for an object of dimension n (its default if it names none).

    Raises :class:`ScenarioError` naming ``controller.schedule`` for a coordinate the
    system does not have.
    """
    names = DEFAULT_SCHEDULE[n] if spec.schedule is None else tuple(spec.schedule)
    try:
        schedule_indices(names, n)
    except ValueError as err:
        raise ScenarioError(f"controller.schedule: {err}") from None
    return names


def _lpv_to_si(spec: LpvSpec, n: int) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """``(schedule, ρ half-widths, ν)``, angles converted from degrees; lengths checked against the schedule."""
    schedule = lpv_schedule(spec, n)
    rho_deg, rate_deg = spec.bounds(schedule, n)
    for name, value in (("rho_bound", rho_deg), ("rate_bound", rate_deg)):
        if len(value) != len(schedule):
            raise ScenarioError(
                f"controller.{name}: {len(value)} values for the {len(schedule)} scheduled coordinates "
                f"{list(schedule)}{' (the default schedule)' if spec.schedule is None else ''}; give one per "
                f"coordinate, or set controller.schedule"
            )
    angle = np.array([v in ANGULAR_COORDINATES for v in schedule])
    rho = np.where(angle, np.radians(rho_deg), rho_deg)
    rate = np.where(angle, np.radians(rate_deg), rate_deg)
    return schedule, rho, rate


def lpv_bounds(scenario: Scenario, *, n: int = 3) -> tuple[np.ndarray, np.ndarray] | None:
    """``(ρ half-widths, ν)`` in SI units for an LPV scenario (one entry per scheduled
    coordinate, in schedule order), else ``None``. ``n``: the object dimension, which
    decides the default schedule (planar: all three coordinates)."""
    return _lpv_to_si(scenario.controller, n)[1:] if scenario.controller.kind == "lpv" else None


def lpv_weights(spec: LpvSpec, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    """``(C1, state_scale or None)`` of ``spec``: C1 = diag(velocity_weight, position_weight)
    (2n × 2n; default I, the paper's) and the coordinates the LMIs are solved in
    (:func:`coopmanip.controllers.design.weight_scaling`; ``None`` where every position weight
    is 1). Raises :class:`ScenarioError` naming the field for a list that is not n long.
    """
    weights = []
    for name in ("velocity_weight", "position_weight"):
        value = getattr(spec, name)
        if not np.isscalar(value) and len(value) != n:
            coords = ", ".join(POSE_COORDINATES[n]) if n in POSE_COORDINATES else f"{n} coordinates"
            raise ScenarioError(f"controller.{name}: {len(value)} values for the {n} pose coordinates ({coords}); "
                                f"give one number or one per coordinate")
        weights.append(_vector(value, n))
    w_v, w_p = weights
    C1 = np.diag(np.concatenate([w_v, w_p]))
    scale = None if np.all(w_p == 1.0) else weight_scaling(w_p)
    return C1, scale


def _units(schedule) -> str:
    return ", ".join(f"{v} (deg)" if v in ANGULAR_COORDINATES else f"{v} (m)" for v in schedule)


def lpv_design(spec: LpvSpec, nominal: CooperativeSystem, task: QuinticTask, *,
               cache_dir: Path | None = None) -> LpvRecord:
    """The quasi-LPV design of ``spec`` for the nominal system (planar or spatial), through the cache.

    The gridded LMIs of eq. (19) for ``A(ρ)`` of eq. (22) (2n × 2n), ρ the scheduled
    pose-error coordinates (``spec.schedule``; the others at zero error), ``B1 = B2 =
    [I_n; 0]``, ``C2 = 0`` and ``C1 = diag(velocity_weight, position_weight)`` (default
    ``I_2n``, paper §6.1; weighted, solved in the coordinates of :func:`lpv_weights`),
    cached in ``cache_dir``
    (default :func:`coopmanip.files.default_cache_dir`). Raises
    :class:`ScenarioError` naming the field for a schedule, bounds or a pitch range the
    system cannot take, and :class:`coopmanip.synthesis.errors.SynthesisError` when no
    design exists.
    """
    from coopmanip.synthesis.cache import default_cache_dir, synthesize_lpv_cached
    from coopmanip.synthesis.lpv import LpvOptions, affine_basis, check_problem_size, constant_basis, paper_basis

    n = nominal.n
    schedule, rho, rate = _lpv_to_si(spec, n)
    idx = schedule_indices(schedule, n)
    if n == 6:
        try:
            check_lpv_pitch(task, idx, -rho, rho, at_time=spec.evaluation_time)
        except KinematicsError as err:
            raise ScenarioError(f"controller.rho_bound: {err}; narrow the pitch entry of rho_bound") from None
    angular = [v in ANGULAR_COORDINATES for v in schedule]
    basis = {
        "paper": lambda: paper_basis(schedule, angular=angular),
        "constant": constant_basis,
        "affine": lambda: affine_basis(len(schedule), schedule),
    }[spec.basis]()
    C1, scale = lpv_weights(spec, n)
    options = LpvOptions(
        rho_lower=tuple(-rho), rho_upper=tuple(rho), rate_bounds=tuple(rate), grid_points=spec.grid_points,
        basis=basis, solver=spec.solver, time_limit_s=spec.time_limit_s, backoff=spec.backoff, x_min=spec.x_min,
        x_max=spec.x_max, check_factor=spec.check_factor, schedule=schedule,
        state_scale=None if scale is None else tuple(scale),
    )
    B = error_input_matrix(n)
    try:
        check_problem_size(options, n_states=2 * n, n_z=C1.shape[0], n_w=n)
    except SynthesisError as err:
        raise ScenarioError(f"controller.schedule, controller.grid_points: {err}") from None
    try:
        syn = synthesize_lpv_cached(
            quasi_lpv_a(nominal, task, at_time=spec.evaluation_time, schedule=idx), B1=B, B2=B, C1=C1,
            C2=np.zeros((n, 2 * n)), options=options,
            cache_dir=default_cache_dir() if cache_dir is None else cache_dir,
        )
    except KinematicsError as err:
        half = ", ".join(f"±{b:g}" for b in spec.bounds(schedule, n)[0])
        raise ScenarioError(
            f"controller.rho_bound: the parameter set P = [{half}] in {_units(schedule)} around mid-path "
            f"reaches object poses the arms cannot hold ({err}); narrow rho_bound"
        ) from None
    return LpvRecord(syn)


def _sizing_time(spec, task: QuinticTask) -> float:
    """Where along the task M̄ sizes the weights: the quasi-LPV design's evaluation time, else mid-path."""
    t = getattr(spec, "evaluation_time", None)
    return task.duration / 2 if t is None else float(t)


def pole_sizing(spec, nominal: CooperativeSystem, task: QuinticTask) -> tuple[PoleSizing, dict]:
    """The weights ``error_poles = [a, b]`` give the controller ``spec`` (SPEC §8), with the sizing record.

    Every law below makes each object coordinate of the nominal loop ë + k_d ė + k_p e = 0 with
    k_p = a·b, k_d = a + b, up to M̄⁻¹C̄ (the velocity term the laws cancel only in part, ≈ 0.06 s⁻¹ on
    the UR5e path) and, for game theory, M̄'s change along the task:

    * computed torque and hybrid: ``kp = a·b``, ``kd = a + b`` directly (the law commands an
      acceleration; M̄ cancels in the inverse dynamics);
    * game theory: ``Q1 = I``, ``Q2 = a I``, ``R = (b M̄)⁻¹`` with M̄ at the sizing point: the closed
      loop of eqs. (25), (28) is M̄ ṡ = −(C̄ + R⁻¹) s with s = T11 (ė + T11⁻¹T12 e), T11⁻¹T12 = Q1⁻¹Q2 =
      a I, so ė + a e decays at M̄(x)⁻¹R⁻¹ = b M̄(x)⁻¹M̄(x*) (= b I at the sizing point x*), at any
      admissible γ (R < γ² I is checked by the synthesis);
    * quasi-LPV: ``(velocity_weight, position_weight)`` of
      :func:`coopmanip.controllers.design.error_weights` at γ = ``backoff`` (the law commands an
      acceleration, so M̄ does not enter); refused where that γ cannot place them
      (:func:`~coopmanip.controllers.design.lpv_pole_floor`).

    Returns ``(sizing, fields)``, ``fields`` the weights as ``spec`` fields (SI, scenario form).
    """
    a, b = spec.error_poles
    t_star = _sizing_time(spec, task)
    times = np.linspace(0.0, task.duration, _RANGE_SAMPLES)
    try:
        M_path = inertia_along_task(nominal, task, times)
        M_star = inertia_along_task(nominal, task, [t_star])[0]
    except KinematicsError as err:
        raise ScenarioError(f"controller.error_poles: the nominal reduced inertia along the task cannot be "
                            f"evaluated ({err})") from None
    diag = np.diagonal(M_path, axis1=1, axis2=2)
    eig = np.array([np.linalg.eigvalsh(0.5 * (M + M.T)) for M in M_path])
    kp, kd = pole_gains(a, b)
    if spec.kind == "game":
        R = np.linalg.inv(b * 0.5 * (M_star + M_star.T))
        fields = {"Q1": 1.0, "Q2": float(a), "Q12": 0.0, "R": 0.5 * (R + R.T)}
    elif spec.kind == "lpv":
        floor = lpv_pole_floor(a, b)
        if spec.backoff < floor:
            raise ScenarioError(
                f"controller.error_poles: quasi-LPV H-infinity with z2 = u cannot place poles {a:g} and {b:g} s^-1 "
                f"at gamma = backoff = {spec.backoff:g} (the damping floor, SPEC §8); set controller.backoff >= "
                f"{math.ceil(floor * 1000) / 1000:g} or move the poles further apart")
        w_v, w_p = error_weights(a, b, gamma=spec.backoff)
        fields = {"velocity_weight": float(w_v), "position_weight": float(w_p)}
    else:
        fields = {"kp": kp, "kd": kd}
    shown = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in fields.items()}
    sizing = PoleSizing((float(a), float(b)), t_star, M_star, diag.min(axis=0), diag.max(axis=0),
                        float(eig.min()), float(eig.max()), shown)
    return sizing, fields


def synthesize(
    scenario: Scenario, nominal: CooperativeSystem, task: QuinticTask, *, cache_dir: Path | None = None
) -> SynthesisRecord:
    """Design the position law of ``scenario.controller`` on the nominal model.

    Game theory: eq. (27) in closed form. Quasi-LPV: :func:`lpv_design`, the gridded
    LMIs of eq. (19) for ``A(ρ)`` of eq. (22), ``B1 = B2 = B``, ``C1 = diag(velocity_weight,
    position_weight)`` (default ``I_2n``), ``C2 = 0`` (paper §6.1), cached in ``cache_dir`` (default
    :func:`coopmanip.files.default_cache_dir`).
    Raises :class:`coopmanip.synthesis.errors.SynthesisError` when no design exists.
    """
    c = scenario.controller
    if c.error_poles is not None:
        sizing, fields = pole_sizing(c, nominal, task)
        c = c.model_construct(**{**{k: getattr(c, k) for k in type(c).model_fields}, **fields})
        try:
            record = _synthesize(c, nominal, task, cache_dir)
        except SynthesisError as err:
            raise SynthesisError(f"controller.error_poles = {list(sizing.poles)}: {err}") from None
        return replace(record, sizing=sizing)
    return _synthesize(c, nominal, task, cache_dir)


def _synthesize(c, nominal: CooperativeSystem, task: QuinticTask, cache_dir: Path | None) -> SynthesisRecord:
    if c.kind == "game":
        from coopmanip.synthesis.game import solve_game_theory

        n = nominal.n
        sol = solve_game_theory(gamma=c.gamma, Q1=_matrix(c.Q1, n), Q2=_matrix(c.Q2, n), Q12=_matrix(c.Q12, n),
                                R=_matrix(c.R, n))
        return GameTheoryRecord(sol)
    if c.kind == "lpv":
        return lpv_design(c, nominal, task, cache_dir=cache_dir)
    return PdRecord(c.kind, _vector(c.kp, nominal.n), _vector(c.kd, nominal.n))
