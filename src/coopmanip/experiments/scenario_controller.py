"""The ``[controller]`` table of a scenario, one model per kind, and the ``[squeeze]`` law."""

from __future__ import annotations

from typing import Annotated, Literal, Sequence, Union

from pydantic import Field, model_validator

from coopmanip.experiments.scenario_values import (
    ErrorPoles,
    NonNegGains,
    NonNegPerComponent,
    PerComponent,
    PerJoint,
    PositiveGains,
    VecN,
    Weight,
    _Spec,
)
from coopmanip.presets import PAPER_GAME_WEIGHTS, PAPER_RATE_BOUND_DEG, PAPER_RHO_BOUND_DEG, PAPER_SQUEEZE_GAIN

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


class PostureSpec(_Spec):
    """The null-space posture law of redundant arms (:mod:`coopmanip.model.redundancy`): the self-motion
    acceleration ``ζ = K_p (q_ref − q) − K_d q̇``, applied through each arm's null-space projector so that it
    moves neither the object nor the squeeze. ``stiffness`` (K_p, s⁻²) and ``damping`` (K_d, s⁻¹): one value
    or one per joint (stacked, arm 1's first); ``reference``: the posture q_ref (deg, one per joint;
    default each arm's q_home). No effect on non-redundant arms (their self-motion is empty)."""

    enabled: bool = True
    stiffness: PerJoint = 25.0
    damping: PerJoint = 10.0
    reference: list[float] | None = None


class SqueezeSpec(_Spec):
    """Integral squeeze-force law, eqs. (13)–(16): ``λ_c = λ^d + K_i ∫(λ^d − λ) dt``.

    ``gain`` (K_i diagonal, paper 0.9) and ``desired`` (N, N m): one value, or one per
    controlled component (n(m−1) fully actuated, n_e underactuated).
    """

    enabled: bool = True
    gain: NonNegPerComponent = PAPER_SQUEEZE_GAIN
    desired: PerComponent = 0.0
