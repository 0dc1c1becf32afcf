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

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal, Union

import numpy as np

from coopmanip.controllers.design import (
    ANGULAR_COORDINATES,
    DEFAULT_SCHEDULE,
    POSE_COORDINATES,
    check_lpv_pitch,
    error_input_matrix,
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
from coopmanip.synthesis.lpv import LpvSynthesis
from coopmanip.task import QuinticTask

__all__ = [
    "GameTheoryRecord",
    "LpvRecord",
    "PdRecord",
    "SynthesisRecord",
    "lpv_bounds",
    "lpv_design",
    "lpv_schedule",
    "lpv_weights",
    "synthesize",
]


@dataclass(frozen=True, eq=False)
class GameTheoryRecord:
    """Game-theory H∞ design (eq. 27, Chen, Lee & Feng): the closed-form solution."""

    solution: GameTheorySolution
    kind: ClassVar[str] = "game"

    @property
    def gamma(self) -> float:
        return self.solution.gamma

    def law(self) -> GameTheoryLaw:
        """The position law of eqs. (25) and (28)."""
        return GameTheoryLaw(self.solution)

    def to_dict(self) -> dict:
        return self.solution.to_dict()


@dataclass(frozen=True, eq=False)
class LpvRecord:
    """Quasi-LPV H∞ design (eq. 19): the certified synthesis."""

    synthesis: LpvSynthesis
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
        return self.synthesis.to_dict()


@dataclass(frozen=True, eq=False)
class PdRecord:
    """Computed torque or hybrid: ``ẍ_c = ẍ^d − K_d ė − K_p e`` with diagonal gains (no synthesis)."""

    kind: Literal["computed-torque", "hybrid"]
    kp: np.ndarray  # (n,) 1/s²
    kd: np.ndarray  # (n,) 1/s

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
        return {
            "method": self.kind.replace("-", "_"),
            "kp": self.kp.tolist(),
            "kd": self.kd.tolist(),
            "natural_frequency": self.natural_frequency.tolist(),
            "damping_ratio": self.damping_ratio.tolist(),
        }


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
    (default :func:`coopmanip.synthesis.cache.default_cache_dir`). Raises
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


def synthesize(
    scenario: Scenario, nominal: CooperativeSystem, task: QuinticTask, *, cache_dir: Path | None = None
) -> SynthesisRecord:
    """Design the position law of ``scenario.controller`` on the nominal model.

    Game theory: eq. (27) in closed form. Quasi-LPV: :func:`lpv_design`, the gridded
    LMIs of eq. (19) for ``A(ρ)`` of eq. (22), ``B1 = B2 = B``, ``C1 = diag(velocity_weight,
    position_weight)`` (default ``I_2n``), ``C2 = 0`` (paper §6.1), cached in ``cache_dir`` (default
    :func:`coopmanip.synthesis.cache.default_cache_dir`).
    Raises :class:`coopmanip.synthesis.errors.SynthesisError` when no design exists.
    """
    c = scenario.controller
    if c.kind == "game":
        from coopmanip.synthesis.game import solve_game_theory

        n = nominal.n
        sol = solve_game_theory(gamma=c.gamma, Q1=_matrix(c.Q1, n), Q2=_matrix(c.Q2, n), Q12=_matrix(c.Q12, n),
                                R=_matrix(c.R, n))
        return GameTheoryRecord(sol)
    if c.kind == "lpv":
        return lpv_design(c, nominal, task, cache_dir=cache_dir)
    return PdRecord(c.kind, _vector(c.kp, nominal.n), _vector(c.kd, nominal.n))
