"""Controller design from the nominal model: the quasi-LPV plant of eq. (22), for any n.

``A(ρ)`` of eq. (22), ``[[−M̄⁻¹C̄, 0], [I, 0]]`` (2n × 2n), is evaluated at the pose
``x_o = x̄_o + ρ`` and the velocity ``ẋ_o = ẋ̄_o``, where ``(x̄_o, ẋ̄_o)`` is the
reference at mid-path, where the speed peaks (SPEC §2). ρ is any subset of the
pose-error coordinates (:data:`POSE_COORDINATES`: x, y, φ in the plane; x, y, z, roll,
pitch, yaw in space), the **schedule**; the coordinates left out are held at zero error
(SPEC §5). The paper's P and ν are :data:`coopmanip.presets.PAPER_RHO_BOUND` and
:data:`coopmanip.presets.PAPER_RATE_BOUND`.

**Default schedules** (:data:`DEFAULT_SCHEDULE`). Planar: all three coordinates, the
paper's. Spatial: (x, z), with translations bounded by ±0.05 m
(:data:`DEFAULT_TRANSLATION_BOUND`). Two measurements decide it, for the two UR5e arms
holding the 1.5 kg box along :func:`coopmanip.presets.box_task`:

* *Where A(ρ) varies*: ‖A(ρ) − A(0)‖₂ / ‖A(0)‖₂ with one coordinate moved over ±0.05 m or
  ±9°: x 0.58, z 0.45, pitch 0.40, yaw 0.30, y 0.25, roll 0.02. The translations change
  the arms' configuration, x (the direction both arms reach in) most; the orientation
  inside ±9° matters less and roll hardly at all.
* *Synthesis time*: at n = 6 an LMI (19) has 24 rows after the Schur complement, each
  coupled to all ≈ 230–310 entries of the X_j, so every LMI costs Clarabel about fifteen
  times what a planar one does. (x, z) on 3 × 3 points is 9 × 4 rate vertices = 36 LMIs,
  solved and certified in ≈ 15–25 s on two shared cores, ≈ 13 s of CPU
  (benchmarks/bench_lpv_synthesis.py); under the same load (x, y, z) took 34 s on 2³
  points (64 LMIs) and 140 s on 3³ (216 LMIs); the paper's choice, all six, would be
  3⁶ points × 2⁶ rate vertices.

Why ±0.05 m (the box task's excursion on each axis) and not the paper's ±0.1 m: at
+0.1 m along x arm 2's smallest Jacobian singular value falls from 0.19 to 0.12 and A(ρ)
varies 3.5 times more than at +0.05 m (relative change 2.06 against 0.58); the 3 × 3
synthesis grid then fails the dense-grid check between its points and needs a
refinement round, which doubles the time. Any other subset and bounds are scenario keys.

**Performance weights** (:func:`error_weights`, :func:`weight_scaling`). The paper's
C1 = I weighs a metre of error like a metre per second and like the control: at γ = 1.2 the
error poles are ≈ 0.4 and 4–5 s⁻¹ for the UArm II pair (the gravity-free plane has little to
reject) and ≈ 0.5 and 3.4 s⁻¹ for the UR5e pair. For arms under gravity the residual load of a parameter error is an
acceleration disturbance w ≈ M̄⁻¹Δḡ of the order of 1 m/s² in the velocity-error channel,
and the error it leaves is set by the loop's position stiffness. C1 = diag(w_v, w_p)
chooses that stiffness by design: with B1 = B2 = B and z2 = u, the H∞ Riccati equation
of level γ for ẋ = A x + B(u + w) is the LQR equation with R = (1 − γ⁻²)⁻¹ I, and its
state feedback u = −BᵀP x̃ is the LQR gain divided by 1 − γ⁻². For the double integrator
(A(ρ)'s velocity block, −M̄⁻¹C̄, is ≈ 0.06 s⁻¹ on the UR5e path) each coordinate is then
ë + k_d ė + k_p e = w with k_p = w_p / s and k_d² = (w_v² + 2 k_p)/s², s = √(1 − γ⁻²):
error poles a, b with a·b = k_p and a + b = k_d. The synthesis's back-off solution (γ =
1.2 γ_min, X maximally conditioned) lands on these gains within 0.2 % in the scaled
coordinates of :func:`weight_scaling` (measured on the UR5e box pair) as long as every
coordinate's scaled problem is the same (equal w_v/√w_p): the one floor ε on X_s couples
them, and a coordinate whose scaled problem allows a smaller ε stiffens the others (a roll
velocity weight for poles 10 and 500 s⁻¹ took the translations from 400 to 750 s⁻²).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Callable

import numpy as np

from coopmanip.model.interface import KinematicsError
from coopmanip.model.objects import PITCH_MARGIN, check_pitch_margin
from coopmanip.model.system import CooperativeSystem, chain_terms, reduced_dynamics
from coopmanip.task import QuinticTask

__all__ = [
    "ANGULAR_COORDINATES",
    "DEFAULT_SCHEDULE",
    "DEFAULT_TRANSLATION_BOUND",
    "POSE_COORDINATES",
    "check_lpv_pitch",
    "error_input_matrix",
    "error_weights",
    "inertia_along_task",
    "lpv_pole_floor",
    "pole_gains",
    "pose_coordinates",
    "quasi_lpv_a",
    "schedule_indices",
    "weight_scaling",
]

#: Names of the pose(-error) coordinates x_o, in order, by object dimension n (SPEC §2, §5).
POSE_COORDINATES: dict[int, tuple[str, ...]] = {
    3: ("x", "y", "phi"),
    6: ("x", "y", "z", "roll", "pitch", "yaw"),
}
#: The coordinates that are angles (radians internally, degrees in scenario files).
ANGULAR_COORDINATES = frozenset({"phi", "roll", "pitch", "yaw"})
#: The schedule used when a scenario names none (module docstring).
DEFAULT_SCHEDULE: dict[int, tuple[str, ...]] = {3: ("x", "y", "phi"), 6: ("x", "z")}
#: Default half-width of P for a scheduled translation (m), by n: the paper's 0.1 m in the
#: plane (§6.1), 0.05 m in space (module docstring).
DEFAULT_TRANSLATION_BOUND: dict[int, float] = {3: 0.1, 6: 0.05}


def pose_coordinates(n: int) -> tuple[str, ...]:
    """The names of the n pose coordinates; ``ValueError`` for an n that is neither 3 nor 6."""
    try:
        return POSE_COORDINATES[int(n)]
    except KeyError:
        raise ValueError(f"object dimension n = {n}: the pose coordinates are defined for n = 3 and n = 6") from None


def schedule_indices(schedule: Sequence[str] | None, n: int) -> tuple[int, ...]:
    """Positions in x_o (0-based) of the scheduled coordinates, in schedule order.

    ``None``: the default schedule of dimension n. Raises ``ValueError`` naming an
    unknown or repeated coordinate.

    >>> schedule_indices(["x", "z"], 6)
    (0, 2)
    """
    names = pose_coordinates(n)
    chosen = DEFAULT_SCHEDULE[n] if schedule is None else tuple(schedule)
    if not chosen:
        raise ValueError("the schedule is empty; name at least one of " + ", ".join(names))
    unknown = [v for v in chosen if v not in names]
    if unknown:
        kind = "planar" if n == 3 else "spatial"
        raise ValueError(
            f"{unknown[0]!r} is not a pose-error coordinate of this {kind} system; choose from {', '.join(names)}"
        )
    if len(set(chosen)) != len(chosen):
        raise ValueError(f"a coordinate is scheduled twice: {list(chosen)}")
    return tuple(names.index(v) for v in chosen)


def error_input_matrix(n: int = 3) -> np.ndarray:
    """``B = [I_n; 0]`` of eq. (22): input and disturbance enter the velocity error."""
    return np.vstack([np.eye(n), np.zeros((n, n))])


def error_weights(position_pole, velocity_pole, *, gamma: float = 1.2) -> tuple[np.ndarray, np.ndarray]:
    """``(w_v, w_p)`` of C1 = diag(w_v, w_p) that put the error poles of the level-γ design at
    ``position_pole`` a and ``velocity_pole`` b (s⁻¹, a number or one per coordinate).

    The inverse of k_p = w_p/s, k_d² = (w_v² + 2 k_p)/s², s² = 1 − γ⁻² (module docstring)
    for k_p = a·b and k_d = a + b: w_p = a·b·s and w_v² = s²(a + b)² − 2ab. H∞ with
    z2 = u cannot damp less than k_d = √(2 k_p)/s (w_v = 0, ζ = 1/(s√2), 1.28 at γ = 1.2);
    where s²(a + b)² < 2ab the position stiffness a·b is kept and w_v = 0, the poles then
    a little apart from (a, b) (for (10, 40) s⁻¹ at γ = 1.2: 9.6 and 41.6 s⁻¹). ``gamma``:
    the level expected, backoff·γ_min with γ_min ≈ 1 (the SDP's floor on X is far from
    binding in the scaled coordinates).

    >>> w_v, w_p = error_weights([10.0, 10.0], [40.0, 500.0])
    >>> np.round(w_p, 1).tolist(), np.round(w_v, 1).tolist()
    ([221.1, 2763.9], [0.0, 263.6])
    """
    a = np.asarray(position_pole, dtype=float)
    b = np.asarray(velocity_pole, dtype=float)
    if not (np.all(a > 0) and np.all(b > 0)):
        raise ValueError(f"error poles must be > 0 s⁻¹, got {a.tolist()} and {b.tolist()}")
    if not gamma > 1.0:
        raise ValueError(f"gamma must be > 1 (B1 = B2: γ ≥ 1 for any gain), got {gamma}")
    s2 = 1.0 - gamma**-2
    w_p = a * b * math.sqrt(s2)
    w_v = np.sqrt(np.maximum(0.0, s2 * (a + b) ** 2 - 2 * a * b))
    return w_v, w_p


def lpv_pole_floor(a: float, b: float) -> float:
    """The smallest level γ at which the H∞ design with z2 = u can place the error poles a, b
    exactly (:func:`error_weights`): s²(a + b)² ≥ 2ab, s² = 1 − γ⁻², i.e. γ² ≥ (a + b)²/(a² + b²).

    >>> round(lpv_pole_floor(10.0, 40.0), 4), round(lpv_pole_floor(10.0, 50.0), 4)
    (1.2127, 1.1767)
    """
    return math.sqrt((a + b) ** 2 / (a * a + b * b))


def pole_gains(a: float, b: float) -> tuple[float, float]:
    """``(k_p, k_d) = (a·b, a + b)``: the stiffness (s⁻²) and damping (s⁻¹) of ë + k_d ė + k_p e = 0,
    whose poles are −a and −b."""
    return a * b, a + b


def inertia_along_task(system: CooperativeSystem, task: QuinticTask, times) -> np.ndarray:
    """M̄ (k × n × n), the nominal reduced inertia of eq. (7) at the reference poses of ``task`` at ``times``."""
    out = []
    for t in np.atleast_1d(np.asarray(times, dtype=float)):
        x, dx, _ = task.reference(float(t))
        out.append(reduced_dynamics(chain_terms(system, x, dx)).M)
    return np.array(out)


def weight_scaling(position_weight) -> np.ndarray:
    """``d`` (2n,) of the coordinates x = diag(d) x_s the weighted LMIs are solved in:
    [Ω^{-1/2}; Ω^{-3/2}], Ω = diag(√w_p) (``position_weight``, n values).

    Time scaled by ω the problem with C1 = diag(w_v, w_p) is the one with C1 =
    diag(w_v/ω, w_p/ω²) and A/ω, and its X = D X' D with this D (X' the unit-bandwidth
    solution): X ∝ ω⁻¹ on the velocity error and ω⁻³ on the position error, 10⁻⁶ for the
    roll weight of the UR5e pair. In x_s the solver sees the unit problem, the floor
    x_min I on X_s means the same for every weight, and w_p = 1 is no scaling.

    >>> weight_scaling([1.0, 16.0]).tolist()
    [1.0, 0.5, 1.0, 0.125]
    """
    omega = np.sqrt(np.asarray(position_weight, dtype=float))
    return np.concatenate([omega**-0.5, omega**-1.5])


def _reference(task: QuinticTask, at_time: float | None):
    t_bar = task.duration / 2 if at_time is None else at_time
    return task.reference(t_bar)


def quasi_lpv_a(
    system: CooperativeSystem,
    task: QuinticTask,
    *,
    at_time: float | None = None,
    schedule: Sequence[int] | None = None,
) -> Callable:
    """``ρ ↦ A(ρ)`` of eq. (22) (2n × 2n) for the nominal ``system`` along ``task``.

    ``at_time`` picks the reference instant ``(x̄_o, ẋ̄_o)`` (default mid-path).
    ``schedule``: positions in x_o of the k entries of ρ (:func:`schedule_indices`);
    default all n, in order. The pose is ``x̄_o + ρ`` in those coordinates and ``x̄_o``
    in the others; the velocity is ``ẋ̄_o``.
    """
    x_bar, dx_bar, _ = _reference(task, at_time)
    n = system.n
    idx = np.arange(n) if schedule is None else np.asarray(tuple(schedule), dtype=int)

    def a_of_rho(rho) -> np.ndarray:
        x_o = np.array(x_bar, dtype=float)
        x_o[idx] += np.asarray(rho, dtype=float)
        terms = chain_terms(system, x_o, dx_bar)
        dyn = reduced_dynamics(terms)
        A = np.zeros((2 * n, 2 * n))
        A[:n, :n] = -np.linalg.solve(dyn.M, dyn.C)
        A[n:, :n] = np.eye(n)
        return A

    return a_of_rho


def check_lpv_pitch(
    task: QuinticTask,
    schedule: Sequence[int],
    rho_lower: Sequence[float],
    rho_upper: Sequence[float],
    *,
    at_time: float | None = None,
    margin: float = PITCH_MARGIN,
) -> None:
    """Refuse a spatial parameter set whose poses come within ``margin`` of pitch = ±90° (SPEC §5).

    The poses of P are ``x̄_o + ρ``; the pitch is x_o[4]. Raises :class:`KinematicsError`
    (from :func:`coopmanip.model.objects.check_pitch_margin`) for the worst end.
    """
    x_bar, _, _ = _reference(task, at_time)
    if np.size(x_bar) != 6:
        return
    sched = tuple(int(i) for i in schedule)
    lo = hi = float(x_bar[4])
    if 4 in sched:
        j = sched.index(4)
        lo, hi = lo + float(rho_lower[j]), hi + float(rho_upper[j])
    worst = lo if abs(lo) > abs(hi) else hi
    pose = np.array(x_bar, dtype=float)
    pose[4] = worst
    try:
        check_pitch_margin(pose, margin=margin)
    except KinematicsError as err:
        raise KinematicsError(f"the parameter set reaches pitch {np.degrees(worst):.2f}°: {err}") from None
