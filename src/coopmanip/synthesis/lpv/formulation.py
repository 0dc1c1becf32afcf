"""Quasi-LPV H∞ synthesis, formulation: the LMI (19) on a grid of P (paper §3, §4, §6.1).

The LPV system of eq. (17),

    ẋ = A(ρ) x + B1 w + B2 u,   z1 = C1 x,   z2 = C2 x + u,

with ρ in a box P and rates |ρ̇_i| ≤ ν_i, has L2 gain ≤ γ under the state
feedback u = −(B2ᵀ X⁻¹(ρ) + C2) x if a continuously differentiable X(ρ) > 0
satisfies the LMI (19) (Wu, Yang, Packard & Becker 1996)

    [[E(ρ),   X C1ᵀ,  B1    ],
     [C1 X,   −I,     0     ],   < 0,
     [B1ᵀ,    0,      −γ² I ]]

    E(ρ) = −Σ_i ±(ν_i ∂X/∂ρ_i) − B2 B2ᵀ + Â X + X Âᵀ,   Â = A − B2 C2,

for every ρ in P and every sign combination of the rate term. (The paper
writes the gain without the transpose, B2 X⁻¹; the transpose is required for
the dimensions to agree.) X(ρ) = Σ_j f_j(ρ) X_j is expanded on basis
functions f_j (paper §6.1: 1, ρ_x, ρ_y, cos ρ_φ) and the LMIs are imposed on
a grid of P, which turns (19) into one finite semidefinite programme.

This module holds what the problem *is*: the basis functions, the options,
the grids, the LMI matrix of eq. (19) and :class:`LpvProblem`, A(ρ) and the
basis evaluated once on the certificate grid. :mod:`.solve` assembles and
solves the SDP, :mod:`.certificate` re-checks its solution.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coopmanip.presets import PAPER_RATE_BOUND, PAPER_RHO_BOUND
from coopmanip.synthesis.errors import SynthesisError

__all__ = [
    "Basis",
    "LpvOptions",
    "LpvProblem",
    "PAPER_BASIS",
    "MAX_SYNTHESIS_BYTES",
    "ProblemSize",
    "affine_basis",
    "check_problem_size",
    "problem_size",
    "constant_basis",
    "grid_axes",
    "grid_points",
    "lmi_blocks",
    "lmi_max_eigenvalue",
    "lpv_problem",
    "paper_basis",
    "sign_combinations",
]


# ---------------------------------------------------------------------------
# Basis functions of X(ρ)
# ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Basis:
    """Scalar basis functions of X(ρ) = Σ_j f_j(ρ) X_j and their gradients.

    ``f(rho)`` maps ρ (k,) to the values (nb,); ``df(rho)`` maps ρ to the
    Jacobian (k, nb), ``df[i, j] = ∂f_j/∂ρ_i``. ``n_params`` is the k the
    basis is written for (None: any k). ``name`` identifies the basis in
    results and cache keys (the cache key also hashes f and df evaluated on
    the grids, so two bases that share a name cannot be confused).
    """

    name: str
    names: tuple[str, ...]
    f: Callable[[NDArray[np.float64]], ArrayLike]
    df: Callable[[NDArray[np.float64]], ArrayLike]
    n_params: int | None = None

    @property
    def size(self) -> int:
        """Number of basis functions nb."""
        return len(self.names)

    def evaluate(self, rho: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(f(ρ) (nb,), ∂f/∂ρ (k, nb)) with shapes and finiteness checked."""
        r = np.asarray(rho, dtype=float)
        fv = np.asarray(self.f(r), dtype=float)
        dv = np.asarray(self.df(r), dtype=float)
        if fv.shape != (self.size,) or dv.shape != (r.shape[0], self.size):
            raise SynthesisError(
                f"basis {self.name!r} returned f with shape {fv.shape} and df with shape "
                f"{dv.shape} at ρ = {r.tolist()}; expected ({self.size},) and "
                f"({r.shape[0]}, {self.size})"
            )
        if not (np.all(np.isfinite(fv)) and np.all(np.isfinite(dv))):
            raise SynthesisError(f"basis {self.name!r} is not finite at ρ = {r.tolist()}")
        return fv, dv


def paper_basis(names: Sequence[str] = ("x", "y", "phi"), *, angular: Sequence[bool] | None = None) -> Basis:
    """The paper's basis (§6.1), for any set of scheduling parameters: f = [1, …] with one
    function per parameter, ρ_i itself for a translation and cos ρ_i for an angle.

    ``names`` label the parameters (``rho_<name>``); ``angular[i]`` says whether
    parameter i is an angle (default: the planar set, x and y translations and φ an
    angle). For ρ = (ρ_x, ρ_y, ρ_φ) this is exactly the paper's f = [1, ρ_x, ρ_y, cos ρ_φ]
    with ∂X/∂ρ = (X2, X3, −sin(ρ_φ) X4); for the spatial translations (x, y, z) it is
    affine, [1, ρ_x, ρ_y, ρ_z]. Translations enter affinely as in the paper; an angle
    enters by its cosine, as the paper's φ does (X(ρ) then even in that angle, and
    its rate term vanishes at ρ_i = 0).

    >>> b = paper_basis()
    >>> b.evaluate([0.1, -0.1, 0.0])[0].tolist()
    [1.0, 0.1, -0.1, 1.0]
    >>> paper_basis(("x", "pitch"), angular=(False, True)).names
    ('1', 'rho_x', 'cos(rho_pitch)')
    """
    labels = tuple(str(v) for v in names)
    if not labels:
        raise SynthesisError("paper_basis needs at least one parameter name")
    if angular is None:
        if labels != ("x", "y", "phi"):
            raise SynthesisError(
                f"paper_basis{labels}: say which parameters are angles (angular=…); only the planar "
                f"('x', 'y', 'phi') is implied"
            )
        angular = (False, False, True)
    ang = np.array([bool(a) for a in angular])
    if ang.size != len(labels):
        raise SynthesisError(f"paper_basis: {len(labels)} names but {ang.size} angular flags")
    k = len(labels)
    func_names = ("1",) + tuple(f"cos(rho_{v})" if a else f"rho_{v}" for v, a in zip(labels, ang))

    # math.cos / math.sin per entry: the values of the planar basis stay bit for bit those of
    # the paper's [1, ρ_x, ρ_y, cos ρ_φ] (numpy's vectorised cos may differ in the last bit).
    def f(r: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.array([1.0] + [math.cos(v) if a else float(v) for v, a in zip(r, ang)])

    def df(r: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.zeros((k, k + 1))
        for i, (v, a) in enumerate(zip(r, ang)):
            out[i, i + 1] = -math.sin(v) if a else 1.0
        return out

    return Basis("paper", func_names, f, df, n_params=k)


def constant_basis() -> Basis:
    """A parameter-independent X (f = [1]): the rate bounds then play no role."""
    return Basis(
        "constant",
        ("1",),
        lambda r: np.ones(1),
        lambda r: np.zeros((np.asarray(r).shape[0], 1)),
        n_params=None,
    )


def affine_basis(k: int, names: Sequence[str] | None = None) -> Basis:
    """f = [1, ρ_1, …, ρ_k]: X(ρ) affine in the parameters (``names`` label them, ``rho_<name>``)."""
    if k < 1:
        raise SynthesisError(f"affine_basis needs k ≥ 1, got {k}")
    labels = tuple(str(i + 1) for i in range(k)) if names is None else tuple(str(v) for v in names)
    if len(labels) != k:
        raise SynthesisError(f"affine_basis: {len(labels)} names for k = {k} parameters")
    return Basis(
        "affine",
        ("1",) + tuple(f"rho_{v}" for v in labels),
        lambda r: np.concatenate([[1.0], np.asarray(r, dtype=float)]),
        lambda r: np.hstack([np.zeros((k, 1)), np.eye(k)]),
        n_params=k,
    )


PAPER_BASIS = paper_basis()


# ---------------------------------------------------------------------------
# Options
# ---------------------------------------------------------------------------
def _float_tuple(name: str, value: ArrayLike) -> tuple[float, ...]:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SynthesisError(f"{name} must be a sequence of numbers: {exc}") from exc
    if a.ndim != 1 or a.size == 0:
        raise SynthesisError(f"{name} must be a non-empty 1-D sequence, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise SynthesisError(f"{name} must be finite, got {a.tolist()}")
    return tuple(float(v) for v in a)


def _positive(name: str, value: Any) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise SynthesisError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise SynthesisError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v) or v <= 0.0:
        raise SynthesisError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _int_at_least(name: str, value: Any, low: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise SynthesisError(f"{name} must be an integer ≥ {low}, got {value!r}")
    if int(value) < low:
        raise SynthesisError(f"{name} must be an integer ≥ {low}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class LpvOptions:
    """Settings of `synthesize_lpv` (defaults: the paper's set-up, §6.1).

    rho_lower, rho_upper: the box P (k,), SI units and radians.
    rate_bounds: ν (k,), |ρ̇_i| ≤ ν_i, ν_i ≥ 0.
    grid_points: synthesis grid points per axis (an int, or one per axis), ≥ 2.
    basis: the basis functions of X(ρ).
    solver: SDP solver; "CLARABEL" (default) or any cvxpy solver name.
    interface: "auto" solves CLARABEL through its own API (fast) and other
        solvers through cvxpy; "cvxpy" forces cvxpy for every solver.
    time_limit_s: wall-clock budget of all solver calls together.
    backoff: the re-solve fixes γ ≤ backoff·γ_min and maximises the lower
        bound ε on X at the grid (1 skips the re-solve).
    x_min: floor on ε, i.e. X(ρ_grid) ≥ x_min I; bounds the gain by about
        1/x_min and sets γ_min (γ_min → 1 as x_min → 0 for B1 = B2).
    x_max: X(ρ_grid) ≤ x_max I.
    lmi_margin: the strict LMIs are imposed as ≤ −lmi_margin·I at the grid
        points (the LMI blocks are O(1): the −I block of eq. (19)). The slack
        also absorbs the variation of the LMIs between grid points, so the
        dense-grid check seldom needs a refinement round; it raises γ_min
        by about the same relative amount.
    check_factor: the certificate grid has (grid_points − 1)·check_factor + 1
        points per axis (≥ 2: at least twice as dense).
    max_refinements: how many times failing certificate points may be added
        to the synthesis grid before giving up.
    schedule: names of the k scheduling parameters, in order (e.g. the pose-error
        coordinates ("x", "z") a manipulator design schedules on); None: unnamed.
        Recorded in the results and the cache key; the numbers do not depend on it.
    state_scale: d (N,), positive: the coordinates the SDP is solved in, x = D x_s with
        D = diag(d). Eq. (19) for (A, B1, B2, C1, C2, X) is the congruence D·(19)·D of
        eq. (19) for (D⁻¹AD, D⁻¹B1, D⁻¹B2, C1D, C2D, X_s = D⁻¹XD⁻¹), so both have the same
        solutions; what the scaling changes is what the bounds measure: x_min I ≤ X_s ≤
        x_max I and the back-off's ε bound X_s, not X, and the certificate's eigenvalues
        are those of the scaled LMIs. A weighted design whose X spans several orders of
        magnitude (a stiff loop: X ∝ ω⁻¹ on velocities, ω⁻³ on positions) is thereby
        solved as well conditioned as the unit one. None: d = 1 (X_s = X, no scaling).
    """

    rho_lower: tuple[float, ...] = tuple(-b for b in PAPER_RHO_BOUND)
    rho_upper: tuple[float, ...] = PAPER_RHO_BOUND
    rate_bounds: tuple[float, ...] = PAPER_RATE_BOUND
    grid_points: int | tuple[int, ...] = 3
    basis: Basis = field(default=PAPER_BASIS)
    solver: str = "CLARABEL"
    interface: str = "auto"
    time_limit_s: float = 60.0
    backoff: float = 1.2
    x_min: float = 1e-3
    x_max: float = 1e3
    lmi_margin: float = 1e-3
    check_factor: int = 2
    max_refinements: int = 3
    schedule: tuple[str, ...] | None = None
    state_scale: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        lo = _float_tuple("rho_lower", self.rho_lower)
        hi = _float_tuple("rho_upper", self.rho_upper)
        nu = _float_tuple("rate_bounds", self.rate_bounds)
        k = len(lo)
        if len(hi) != k or len(nu) != k:
            raise SynthesisError(
                f"rho_lower, rho_upper and rate_bounds must have the same length, got "
                f"{len(lo)}, {len(hi)} and {len(nu)}"
            )
        bad = [i for i in range(k) if not lo[i] < hi[i]]
        if bad:
            i = bad[0]
            raise SynthesisError(
                f"parameter box P is empty: rho_lower[{i}] = {lo[i]} is not below "
                f"rho_upper[{i}] = {hi[i]}; give lower < upper on every axis"
            )
        if any(v < 0 for v in nu):
            raise SynthesisError(f"rate_bounds must be ≥ 0, got {list(nu)}")
        gp_in = self.grid_points
        if isinstance(gp_in, (int, np.integer)) and not isinstance(gp_in, bool):
            gp: int | tuple[int, ...] = _int_at_least("grid_points", gp_in, 2)
        else:
            try:
                seq = tuple(gp_in)  # type: ignore[arg-type]
            except TypeError as exc:
                raise SynthesisError(
                    f"grid_points must be an int or one int per axis, got {gp_in!r}"
                ) from exc
            if len(seq) != k:
                raise SynthesisError(f"grid_points must have {k} entries, got {len(seq)}")
            gp = tuple(_int_at_least("grid_points", v, 2) for v in seq)
        if not isinstance(self.basis, Basis):
            raise SynthesisError(f"basis must be a Basis, got {type(self.basis).__name__}")
        if self.basis.n_params is not None and self.basis.n_params != k:
            raise SynthesisError(
                f"basis {self.basis.name!r} is written for {self.basis.n_params} parameters "
                f"but P has {k}; choose another basis (e.g. affine_basis({k}))"
            )
        if not isinstance(self.solver, str) or not self.solver:
            raise SynthesisError(f"solver must be a solver name, got {self.solver!r}")
        if self.interface not in ("auto", "cvxpy"):
            raise SynthesisError(f"interface must be 'auto' or 'cvxpy', got {self.interface!r}")
        backoff = _positive("backoff", self.backoff)
        if backoff < 1.0:
            raise SynthesisError(f"backoff must be ≥ 1 (γ ≤ backoff·γ_min), got {backoff}")
        x_min = _positive("x_min", self.x_min)
        x_max = _positive("x_max", self.x_max)
        if not x_min < x_max:
            raise SynthesisError(f"x_min = {x_min} must be below x_max = {x_max}")
        object.__setattr__(self, "rho_lower", lo)
        object.__setattr__(self, "rho_upper", hi)
        object.__setattr__(self, "rate_bounds", nu)
        object.__setattr__(self, "grid_points", gp)
        object.__setattr__(self, "solver", self.solver.upper())
        object.__setattr__(self, "time_limit_s", _positive("time_limit_s", self.time_limit_s))
        object.__setattr__(self, "backoff", backoff)
        object.__setattr__(self, "x_min", x_min)
        object.__setattr__(self, "x_max", x_max)
        object.__setattr__(self, "lmi_margin", _positive("lmi_margin", self.lmi_margin))
        check_factor = _int_at_least("check_factor", self.check_factor, 2)
        object.__setattr__(self, "check_factor", check_factor)
        object.__setattr__(
            self, "max_refinements", _int_at_least("max_refinements", self.max_refinements, 0)
        )
        if self.schedule is not None:
            names = (self.schedule,) if isinstance(self.schedule, str) else tuple(self.schedule)
            if len(names) != k or not all(isinstance(v, str) and v for v in names):
                raise SynthesisError(
                    f"schedule must name the {k} parameters of P, got {self.schedule!r}"
                )
            if len(set(names)) != k:
                raise SynthesisError(f"schedule names a parameter twice: {list(names)}")
            object.__setattr__(self, "schedule", names)
        if self.state_scale is not None:
            d = _float_tuple("state_scale", self.state_scale)
            if min(d) <= 0.0:
                raise SynthesisError(f"state_scale must be > 0 on every state, got {list(d)}")
            object.__setattr__(self, "state_scale", d)

    @property
    def n_params(self) -> int:
        """Number of scheduling parameters k."""
        return len(self.rho_lower)

    @property
    def points_per_axis(self) -> tuple[int, ...]:
        """Synthesis grid points on each axis."""
        gp = self.grid_points
        return (gp,) * self.n_params if isinstance(gp, int) else tuple(gp)

    @property
    def dense_points_per_axis(self) -> tuple[int, ...]:
        """Certificate grid points on each axis, (g − 1)·check_factor + 1."""
        return tuple((g - 1) * self.check_factor + 1 for g in self.points_per_axis)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly record (the basis by name and function names)."""
        return {
            "rho_lower": list(self.rho_lower),
            "rho_upper": list(self.rho_upper),
            "rate_bounds": list(self.rate_bounds),
            "grid_points": list(self.points_per_axis),
            "basis": self.basis.name,
            "basis_functions": list(self.basis.names),
            "solver": self.solver,
            "interface": self.interface,
            "time_limit_s": self.time_limit_s,
            "backoff": self.backoff,
            "x_min": self.x_min,
            "x_max": self.x_max,
            "lmi_margin": self.lmi_margin,
            "check_factor": self.check_factor,
            "max_refinements": self.max_refinements,
            "schedule": None if self.schedule is None else list(self.schedule),
            "state_scale": None if self.state_scale is None else list(self.state_scale),
        }



# ---------------------------------------------------------------------------
# Grids and the LMI of eq. (19)
# ---------------------------------------------------------------------------
def grid_axes(
    lower: ArrayLike, upper: ArrayLike, points: int | Sequence[int]
) -> list[NDArray[np.float64]]:
    """Equally spaced points on each axis of the box [lower, upper].

    Point i of n is lower·(1 − i/(n−1)) + upper·i/(n−1), so both ends are
    exact and the axis of n points is an exact subset of the axis of
    (n − 1)·m + 1 points.
    """
    lo = np.asarray(lower, dtype=float).ravel()
    hi = np.asarray(upper, dtype=float).ravel()
    if np.isscalar(points):
        pts = [int(points)] * lo.size  # type: ignore[call-overload]
    else:
        pts = [int(p) for p in points]  # type: ignore[union-attr]
    if hi.size != lo.size or len(pts) != lo.size:
        raise SynthesisError("lower, upper and points must have one entry per axis")
    axes = []
    for a, b, n in zip(lo, hi, pts):
        if n < 1:
            raise SynthesisError(f"each axis needs at least one point, got {n}")
        q = np.arange(n, dtype=float) / (n - 1) if n > 1 else np.zeros(1)
        axes.append(a * (1.0 - q) + b * q)
    return axes


def grid_points(
    lower: ArrayLike, upper: ArrayLike, points: int | Sequence[int]
) -> NDArray[np.float64]:
    """All points of the Cartesian grid of the box P, shape (Π points, k).

    The last parameter varies fastest. The LMIs (19) are imposed at these
    points (paper §3: "gridding the parameter set P").

    >>> grid_points([-1, 0], [1, 2], 3).shape
    (9, 2)
    >>> grid_points([-1, 0], [1, 2], 2).tolist()
    [[-1.0, 0.0], [-1.0, 2.0], [1.0, 0.0], [1.0, 2.0]]
    """
    axes = grid_axes(lower, upper, points)
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def sign_combinations(k: int) -> NDArray[np.float64]:
    """The 2^k sign vectors s ∈ {−1, +1}^k of the rate term of eq. (19)."""
    return np.array(list(itertools.product((-1.0, 1.0), repeat=k))).reshape(2**k, k)


def lmi_blocks(
    A: ArrayLike,
    X: ArrayLike,
    dX: ArrayLike,
    *,
    B1: ArrayLike,
    B2: ArrayLike,
    C1: ArrayLike,
    C2: ArrayLike,
    gamma: float,
    rate_bounds: ArrayLike,
    signs: ArrayLike,
) -> NDArray[np.float64]:
    """The matrix of eq. (19), which must be negative definite.

        [[E, X C1ᵀ, B1], [C1 X, −I, 0], [B1ᵀ, 0, −γ² I]],
        E = −Σ_i s_i ν_i ∂X/∂ρ_i − B2 B2ᵀ + Â X + X Âᵀ,  Â = A − B2 C2.

    A and X have shape (..., N, N), dX = ∂X/∂ρ has shape (..., k, N, N) and
    signs (..., k); leading dimensions broadcast, so one call evaluates many
    grid points and sign combinations. Returns (..., S, S), S = N + n_z1 + n_w.

    >>> N = 2; A = np.array([[-1.0, 0.0], [1.0, 0.0]]); B = np.array([[1.0], [0.0]])
    >>> L = lmi_blocks(A, np.eye(N), np.zeros((1, N, N)), B1=B, B2=B, C1=np.eye(N),
    ...                C2=np.zeros((1, N)), gamma=2.0, rate_bounds=[0.0], signs=[1.0])
    >>> L.shape
    (5, 5)
    """
    A = np.asarray(A, dtype=float)
    X = np.asarray(X, dtype=float)
    dX = np.asarray(dX, dtype=float)
    B1 = np.asarray(B1, dtype=float)
    B2 = np.asarray(B2, dtype=float)
    C1 = np.asarray(C1, dtype=float)
    C2 = np.asarray(C2, dtype=float)
    nu = np.asarray(rate_bounds, dtype=float)
    s = np.asarray(signs, dtype=float)
    a_hat = A - B2 @ C2
    rate = np.einsum("...i,i,...iab->...ab", s, nu, dX)
    ax = a_hat @ X
    E = ax + np.swapaxes(ax, -1, -2) - B2 @ B2.T - rate
    lead = np.broadcast_shapes(E.shape[:-2], X.shape[:-2])
    N, nz, nw = X.shape[-1], C1.shape[0], B1.shape[1]
    S = N + nz + nw
    out = np.zeros(lead + (S, S))
    xc = np.broadcast_to(X @ C1.T, lead + (N, nz))
    out[..., :N, :N] = E
    out[..., :N, N : N + nz] = xc
    out[..., N : N + nz, :N] = np.swapaxes(xc, -1, -2)
    out[..., :N, N + nz :] = B1
    out[..., N + nz :, :N] = B1.T
    out[..., N : N + nz, N : N + nz] = -np.eye(nz)
    out[..., N + nz :, N + nz :] = -(gamma**2) * np.eye(nw)
    return out


def lmi_max_eigenvalue(
    A: ArrayLike,
    X: ArrayLike,
    dX: ArrayLike,
    *,
    B1: ArrayLike,
    B2: ArrayLike,
    C1: ArrayLike,
    C2: ArrayLike,
    gamma: float,
    rate_bounds: ArrayLike,
    signs: ArrayLike,
) -> float:
    """Largest eigenvalue over all the LMIs (19) given (negative: satisfied).

    Same arguments as `lmi_blocks`; the matrices are symmetrised before the
    eigenvalue computation.
    """
    L = lmi_blocks(
        A, X, dX, B1=B1, B2=B2, C1=C1, C2=C2, gamma=gamma, rate_bounds=rate_bounds, signs=signs
    )
    L = 0.5 * (L + np.swapaxes(L, -1, -2))
    return float(np.max(np.linalg.eigvalsh(L)[..., -1]))



# ---------------------------------------------------------------------------
# The problem: inputs checked, A(ρ) and the basis on the certificate grid
# ---------------------------------------------------------------------------
# ---------------------------------------------------------------------------
# The size of the problem, before it is built
# ---------------------------------------------------------------------------
#: The largest quasi-LPV synthesis (its estimated peak memory, :func:`problem_size`) that is attempted: 4 GiB.
#: The SDP grows as (grid points × 2^k rate vertices) LMIs × S(S+1)/2 rows × the unknowns, so scheduling all
#: six spatial coordinates on 3 points (3⁶ × 2⁶ = 46,656 LMIs of size 24, 548 unknowns) would need ≈ 0.8 TB;
#: the bundled designs are estimated at 0.09–0.21 GB, (x, z) in space on 3² points 0.42 GB, (x, y, z) on 3³
#: points 2.65 GB (the largest the README's timings cover: 140–245 s) and four coordinates on 3⁴ points 17.5 GB.
MAX_SYNTHESIS_BYTES = 4 * 2**30

#: Bytes per entry of the SDP's constraint data, counted as n_lmis × rows × (unknowns + rows) (rows =
#: S(S+1)/2): the LMI coefficients and the assembled dense block (:class:`.solve._LmiData`), the solver's
#: compressed copy, and its KKT matrix, whose cone blocks are rows × rows each and whose factor fills the
#: unknowns' dense columns. Chosen above the measured peaks, as an upper estimate: the increase of the
#: process's peak resident memory over the solve and certificate was 84 MB for the paper's grid (estimate
#: 212 MB), 466 MB for the planar problem on 5³ points (1000 LMIs; estimate 874 MB), 286 MB for the spatial
#: (x, z) design on 3² points (36 LMIs of size 24; estimate 420 MB), 476 MB for (x, y, z) on 2³ points
#: (64 LMIs, 72 after a refinement round; estimate 808 MB) and 59 MB for the bundled spatial design
#: (6 LMIs; estimate 87 MB), on this project's 2-core machines (/proc/self/status VmHWM, reset before the
#: solve).
_BYTES_PER_CONSTRAINT_ENTRY = 64
#: Bytes per entry of the certificate's eq. (19) matrices (dense points × 2^k × S_full²): the matrices, their
#: symmetric part and the eigenvalue solver's copy, float64.
_BYTES_PER_CERTIFICATE_ENTRY = 32
#: What any synthesis costs beside (the solver's set-up, its work space): 30 MB.
_FIXED_BYTES = 30 * 10**6


@dataclass(frozen=True)
class ProblemSize:
    """What the gridded LMIs (19) of a set of options will take, estimated before anything is built.

    ``n_lmis``: synthesis grid points × rate sign vertices; ``lmi_size``: rows of one LMI after the
    Schur complement (N + n_z); ``n_variables``: the entries of the X_j, μ and ε; ``dense_points``:
    the certificate grid; ``bytes``: the estimated peak memory of building, solving and certifying.
    """

    n_params: int
    points_per_axis: tuple[int, ...]
    n_lmis: int
    lmi_size: int
    n_variables: int
    dense_points: int
    bytes: int

    def text(self) -> str:
        grid = "×".join(map(str, self.points_per_axis))
        return (f"{self.n_lmis} LMIs of size {self.lmi_size} ({grid} points × {2 ** self.n_params} rate vertices), "
                f"{self.n_variables} unknowns, ≈ {self.bytes / 1e9:.3g} GB")


def problem_size(options: LpvOptions, *, n_states: int, n_z: int, n_w: int) -> ProblemSize:
    """The size of the synthesis of ``options`` for N = ``n_states`` states, ``n_z`` rows of C1 and
    ``n_w`` disturbances (eq. 17), from the counts alone: nothing is built or evaluated.

    >>> s = problem_size(LpvOptions(), n_states=6, n_z=6, n_w=3)   # the paper's grid, UArm II
    >>> s.n_lmis, s.lmi_size, s.n_variables
    (216, 12, 86)
    """
    k, pts = options.n_params, options.points_per_axis
    grid = math.prod(pts)
    dense = math.prod(options.dense_points_per_axis)
    n_lmis = grid * 2**k
    S = n_states + n_z
    rows = S * (S + 1) // 2
    nv = options.basis.size * n_states * (n_states + 1) // 2 + 2
    S_full = S + n_w
    solve = _BYTES_PER_CONSTRAINT_ENTRY * n_lmis * rows * (nv + rows)
    certificate = _BYTES_PER_CERTIFICATE_ENTRY * dense * 2**k * S_full**2
    problem = 8 * dense * (n_states**2 + options.basis.size * (k + 1)) + 16 * grid * nv * S**2
    return ProblemSize(k, pts, n_lmis, S, nv, dense, _FIXED_BYTES + problem + max(solve, certificate))


def _fewer(options: LpvOptions, k: int) -> LpvOptions:
    """``options`` on its first ``k`` parameters (the basis kept in kind), for a smaller schedule."""
    keep = slice(0, k)
    names = None if options.schedule is None else options.schedule[:k]
    basis = options.basis
    if basis.n_params is not None:
        angular = ["cos(" in f for f in basis.names[1 : k + 1]]
        labels = names or tuple(str(i + 1) for i in range(k))
        basis = paper_basis(labels, angular=angular) if basis.name == "paper" else affine_basis(k, labels)
    return dataclasses.replace(
        options, rho_lower=options.rho_lower[keep], rho_upper=options.rho_upper[keep],
        rate_bounds=options.rate_bounds[keep], grid_points=options.points_per_axis[keep], basis=basis,
        schedule=names)


def check_problem_size(options: LpvOptions, *, n_states: int, n_z: int, n_w: int,
                       limit: int = MAX_SYNTHESIS_BYTES) -> ProblemSize:
    """:func:`problem_size`, refused with :class:`SynthesisError` above ``limit`` bytes
    (:data:`MAX_SYNTHESIS_BYTES`): the message gives the estimate and the largest smaller
    problem that fits (the first parameters of the schedule, or 2 points per axis)."""
    size = problem_size(options, n_states=n_states, n_z=n_z, n_w=n_w)
    if size.bytes <= limit:
        return size
    named = options.schedule is not None
    what = f"schedule {list(options.schedule)}" if named else f"{options.n_params} parameters"
    offers = []
    for key, changed in (("grid_points", dataclasses.replace(options, grid_points=2)),
                         ("check_factor", dataclasses.replace(options, check_factor=2))):
        fits = problem_size(changed, n_states=n_states, n_z=n_z, n_w=n_w)
        if getattr(changed, key) != getattr(options, key) and fits.bytes <= limit:
            offers.append(f"the same with {key} = 2 ({fits.text()})")
    for k in range(options.n_params - 1, 0, -1):
        smaller = _fewer(options, k)
        fits = problem_size(smaller, n_states=n_states, n_z=n_z, n_w=n_w)
        if fits.bytes <= limit:
            lead = f"schedule {list(smaller.schedule)}" if named else f"the first {k} parameters"
            offers.append(f"{lead} ({fits.text()})")
            break
    offer = "; one that fits: " + ", or ".join(offers) if offers else "; no smaller schedule fits"
    raise SynthesisError(
        f"the quasi-LPV synthesis of {what} is too large: {size.text()} estimated, above the "
        f"{limit / 2**30:g} GiB limit (MAX_SYNTHESIS_BYTES){offer}"
    )


def _matrix(name: str, value: ArrayLike) -> NDArray[np.float64]:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SynthesisError(f"{name} must be a real matrix: {exc}") from exc
    if a.ndim != 2 or 0 in a.shape:
        raise SynthesisError(f"{name} must be a non-empty 2-D matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise SynthesisError(f"{name} has non-finite entries")
    a.setflags(write=False)
    return a



@dataclass(frozen=True, eq=False)
class LpvProblem:
    """The gridded LMIs (19) to solve, evaluated once (a value; :func:`lpv_problem` builds it).

    options: the settings (grid, bounds on X, solver, …).
    B1, B2, C1, C2: the constant matrices of eq. (17) (read-only).
    dense: (P, k) certificate grid, (grid_points − 1)·check_factor + 1 points per axis.
    A: (P, N, N) A(ρ) at those points; f: (P, nb) and df: (P, k, nb) the basis
        functions and their gradients there.
    regular: indices of the regular synthesis grid in ``dense`` (an exact subset).
    evaluation_time_s: wall time spent evaluating A(ρ) and the basis.
    state_scale: d (N,), ``options.state_scale`` or ones; :meth:`scaled` gives the
        matrices in the coordinates x_s = D⁻¹x the SDP and the certificate work in.
    """

    options: LpvOptions
    B1: NDArray[np.float64]
    B2: NDArray[np.float64]
    C1: NDArray[np.float64]
    C2: NDArray[np.float64]
    dense: NDArray[np.float64]
    A: NDArray[np.float64]
    f: NDArray[np.float64]
    df: NDArray[np.float64]
    regular: NDArray[np.intp]
    evaluation_time_s: float = 0.0
    state_scale: NDArray[np.float64] | None = None

    @property
    def matrices(self) -> dict[str, NDArray[np.float64]]:
        """``{"B1": B1, "B2": B2, "C1": C1, "C2": C2}``."""
        return {"B1": self.B1, "B2": self.B2, "C1": self.C1, "C2": self.C2}

    @property
    def scale(self) -> NDArray[np.float64]:
        """d (N,): x = diag(d) x_s (ones without ``options.state_scale``)."""
        return np.ones(self.B1.shape[0]) if self.state_scale is None else self.state_scale

    def scaled(self) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
        """``(A_s, {"B1": …, "B2": …, "C1": …, "C2": …})`` in the coordinates x_s = D⁻¹x:
        D⁻¹A(ρ)D on the certificate grid, D⁻¹B1, D⁻¹B2, C1D, C2D (D = diag(d)). With d = 1
        every entry is multiplied and divided by 1.0, which is exact: the unscaled problem.
        """
        d = self.scale
        A = self.A / d[None, :, None] * d[None, None, :]
        return A, {"B1": self.B1 / d[:, None], "B2": self.B2 / d[:, None], "C1": self.C1 * d[None, :],
                   "C2": self.C2 * d[None, :]}

    def to_scaled(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """X_s = D⁻¹XD⁻¹ for X of shape (..., N, N)."""
        d = self.scale
        return X / d[:, None] / d[None, :]

    def from_scaled(self, X_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """X = D X_s D for X_s of shape (..., N, N)."""
        d = self.scale
        return X_s * d[:, None] * d[None, :]

    @property
    def rate_bounds(self) -> NDArray[np.float64]:
        """ν as an array."""
        return np.array(self.options.rate_bounds)


def lpv_problem(
    a_of_rho: Callable[[NDArray[np.float64]], ArrayLike],
    *,
    B1: ArrayLike,
    B2: ArrayLike,
    C1: ArrayLike,
    C2: ArrayLike,
    options: LpvOptions | None = None,
) -> LpvProblem:
    """Check the inputs of eq. (17) and evaluate A(ρ) and the basis on the certificate grid.

    ``a_of_rho(rho)`` returns A(ρ) (N×N) for ρ of shape (k,); it is called once per
    point of the dense certificate grid (the synthesis grid is a subset of it).
    B1 (N×n_w), B2 (N×n_u), C1 (n_z×N), C2 (n_u×N) are constant, as in the paper.
    Raises `SynthesisError` for malformed inputs.
    """
    options = LpvOptions() if options is None else options
    if not isinstance(options, LpvOptions):
        raise SynthesisError(f"options must be LpvOptions, got {type(options).__name__}")
    b1, b2, c1, c2 = (_matrix(n, v) for n, v in (("B1", B1), ("B2", B2), ("C1", C1), ("C2", C2)))
    N = b1.shape[0]
    if b2.shape[0] != N or c1.shape[1] != N or c2.shape[1] != N:
        raise SynthesisError(
            f"inconsistent shapes: B1 {b1.shape}, B2 {b2.shape}, C1 {c1.shape}, C2 {c2.shape}; "
            f"need B1 (N×n_w), B2 (N×n_u), C1 (n_z×N), C2 (n_u×N)"
        )
    if c2.shape[0] != b2.shape[1]:
        raise SynthesisError(
            f"C2 must have n_u = {b2.shape[1]} rows (the columns of B2), got shape {c2.shape}"
        )
    if not np.any(b1):
        raise SynthesisError("B1 is zero: there is no disturbance to attenuate (γ would be 0)")
    check_problem_size(options, n_states=N, n_z=c1.shape[0], n_w=b1.shape[1])  # before A is evaluated anywhere
    scale = None
    if options.state_scale is not None:
        if len(options.state_scale) != N:
            raise SynthesisError(f"state_scale has {len(options.state_scale)} entries for N = {N} states")
        scale = np.array(options.state_scale)
        scale.setflags(write=False)
    start = time.perf_counter()
    lo, hi = options.rho_lower, options.rho_upper
    dense = grid_points(lo, hi, options.dense_points_per_axis)
    fac = options.check_factor
    shape = options.dense_points_per_axis
    sub = np.meshgrid(*[np.arange(0, n, fac) for n in shape], indexing="ij")
    regular = np.ravel_multi_index(tuple(s.ravel() for s in sub), shape).astype(np.intp)
    A = np.empty((dense.shape[0], N, N))
    f = np.empty((dense.shape[0], options.basis.size))
    df = np.empty((dense.shape[0], options.n_params, options.basis.size))
    for p, rho in enumerate(dense):
        a = np.asarray(a_of_rho(rho.copy()), dtype=float)
        if a.shape != (N, N):
            raise SynthesisError(
                f"a_of_rho returned shape {a.shape} at ρ = {rho.tolist()}; expected ({N}, {N}) "
                f"to match B1"
            )
        if not np.all(np.isfinite(a)):
            raise SynthesisError(f"a_of_rho returned non-finite entries at ρ = {rho.tolist()}")
        A[p] = a
        f[p], df[p] = options.basis.evaluate(rho)
    return LpvProblem(options, b1, b2, c1, c2, dense, A, f, df, regular, time.perf_counter() - start, scale)

