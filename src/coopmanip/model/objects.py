"""The held object: its coordinates, grasps and rigid-body dynamics (paper eq. 2, SPEC §2, §5).

Two object models share one interface, used by :mod:`coopmanip.model.system`:

* :class:`RigidObject`, planar (n = 3): ``x_o = (x, y, φ)``, ``M_o = diag(m, m, I)``.
* :class:`SpatialObject` (n = 6): ``x_o = [p; φ]`` with ``φ = (roll, pitch, yaw)`` and
  ``R = Rz(yaw)·Ry(pitch)·Rx(roll)``; ``ẋ_o = [ṗ; φ̇]`` (Euler-angle rates), angular
  velocity ``ω = E(φ) φ̇`` (world axes), SPEC §5.

Both express the velocity constraint of grasp i through two maps:

* ``W(x_o)``: object rates ``ẋ_o`` → object twist ``[ṗ; ω]`` at the COM, world axes
  (identity in the plane, ``blockdiag(I, E)`` in space);
* ``G_i(x_o)``: object twist → twist of grasp frame i (``[I, −[r_i]×; 0, I]`` with the
  lever ``r_i`` from the COM to the grasp point, world axes).

So ``J_oi = G_i W`` (eq. 1), the wrench of end-effector i moved to the COM is
``h_o,i = G_iᵀ h_i = [f_i; m_i + r_i × f_i]``, and the generalised force conjugate to
``ẋ_o`` is ``Wᵀ Σ_i h_o,i`` (SPEC §5), which is ``J_oᵀ h`` of eq. (2) and (4).

**Spatial object dynamics in Euler-rate coordinates.** With the body angular velocity
``ω_b = Rᵀω = E_b(φ) φ̇`` and the inertia ``I`` about the COM in object axes,
``T = ½ m ṗᵀṗ + ½ φ̇ᵀ E_bᵀ I E_b φ̇``, so

    M_o = blockdiag(m I₃, E_bᵀ I E_b),
    C_o = blockdiag(0, E_bᵀ I Ė_b − E_bᵀ [I ω_b]× E_b),
    g_o = [−m g; 0].

``C_o φ̇`` is Euler's ``E_bᵀ(I ω̇_b + ω_b × I ω_b) − M_φ φ̈`` and ``Ṁ_o − 2C_o`` is
skew-symmetric (``Ė_bᵀ I E_b − E_bᵀ I Ė_b`` plus a congruence of the skew
``[I ω_b]×``), so the whole chain keeps the property the H∞ proofs need (tested).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coopmanip.model.interface import KinematicsError, SystemError_

__all__ = [
    "RigidObject",
    "SpatialObject",
    "skew",
    "rotation_rpy",
    "rpy_from_rotation",
    "euler_rate_matrix",
    "euler_rate_matrix_dot",
    "body_rate_matrix",
    "body_rate_matrix_dot",
    "transform",
    "GraspJacobians",
    "PITCH_MARGIN",
    "pitch_limit",
    "check_pitch_margin",
    "box_inertia",
    "MIN_GRASP_SEPARATION",
    "check_grasp_points",
    "check_inertia_tensor",
    "check_rigid_body_inertia",
]


#: Two grasp points closer than this (m) are one point: two arms cannot hold the object there (their tips
#: would coincide), and the grasp matrix loses the squeeze directions between them.
MIN_GRASP_SEPARATION = 1e-3


def check_grasp_points(points) -> None:
    """Refuse grasp points (m, object frame, one row per arm) of which two lie within
    :data:`MIN_GRASP_SEPARATION`: :class:`SystemError_` ``grasps[j]: ...`` naming both grasps."""
    r = np.asarray(points, dtype=float)
    for j in range(1, len(r)):
        for i in range(j):
            d = float(np.linalg.norm(r[j] - r[i]))
            if not d >= MIN_GRASP_SEPARATION:
                raise SystemError_(
                    f"grasps[{j}]: its point {r[j].tolist()} m is {d:.3g} m from grasps[{i}]'s, under "
                    f"{MIN_GRASP_SEPARATION * 1e3:g} mm: two arms cannot hold the object at one point; move one grasp")


def check_inertia_tensor(I) -> None:
    """Refuse a 3 × 3 inertia about the COM that is not finite, not symmetric or not positive definite
    (:class:`SystemError_` ``inertia: ...``): what every model of the object needs."""
    I = np.asarray(I, dtype=float)
    if I.shape != (3, 3) or not np.all(np.isfinite(I)):
        raise SystemError_(f"inertia: expected a finite 3 × 3 tensor about the COM, got {np.asarray(I).tolist()}")
    if not np.allclose(I, I.T, rtol=0, atol=1e-12 * max(np.abs(I).max(), 1e-300)):
        raise SystemError_(f"inertia: must be symmetric, got {I.tolist()}")
    moments = np.linalg.eigvalsh(0.5 * (I + I.T))
    if not moments.min() > 0:
        raise SystemError_(f"inertia: must be positive definite, principal moments {moments.tolist()} kg m²")


def check_rigid_body_inertia(I) -> None:
    """:func:`check_inertia_tensor`, and principal moments that obey the triangle inequality I_a ≤ I_b + I_c,
    as every rigid body's do (equality only for a flat one): a tensor a user gives for a real object. (The
    model itself needs only the former; a test may give it any positive definite tensor.)"""
    check_inertia_tensor(I)
    I = np.asarray(I, dtype=float)
    moments = np.linalg.eigvalsh(0.5 * (I + I.T))
    if moments[2] > (moments[0] + moments[1]) * (1 + 1e-9):
        raise SystemError_(f"inertia: principal moments {[float(f'{v:.6g}') for v in moments]} kg m² break the "
                           f"triangle inequality ({moments[2]:.6g} > {moments[0]:.6g} + {moments[1]:.6g}), which "
                           "every rigid body obeys; check the tensor (kg m², about the COM)")


@dataclass(frozen=True)
class GraspJacobians:
    """The object's velocity maps of all grasps at one state (named result)."""

    W: np.ndarray  # (n, n) ẋ_o → object twist [ṗ; ω]
    G: list  # G_i (n, n): object twist → grasp-frame twist
    J_o: list  # J_oi = G_i W
    J_o_dot: list  # J̇_oi


# -- planar -----------------------------------------------------------------------------------


def _rot(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class RigidObject:
    """The planar held object: mass (kg), inertia about its COM (kg m²), and grasp frames.

    Grasp i is ``(r_x, r_y, β)``: the grasp point in the object frame (m) and the
    end-effector angle relative to the object (rad), SPEC §4.
    """

    mass: float
    inertia: float
    grasps: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        grasps = tuple(tuple(float(v) for v in g) for g in self.grasps)
        if any(len(g) != 3 for g in grasps):
            raise SystemError_(f"object.grasps: each grasp is (r_x, r_y, beta), got {self.grasps}")
        object.__setattr__(self, "grasps", grasps)
        try:
            check_grasp_points([g[:2] for g in grasps])
        except SystemError_ as err:
            raise SystemError_(f"object.{err}") from None
        if not (self.mass > 0 and self.inertia > 0):
            raise SystemError_(
                f"object: mass and inertia must be > 0, got mass={self.mass}, inertia={self.inertia}"
            )

    #: Object degrees of freedom ``(x, y, φ)``.
    n = 3
    #: Gravity components ``(g_x, g_y)``.
    gravity_dim = 2
    #: Index of the moment within one wrench ``(f_x, f_y, m_z)``.
    moment_components = (2,)

    def lever(self, x_o, i: int) -> np.ndarray:
        """``R(φ_o) r_i``: grasp point i relative to the object's COM, world axes."""
        return _rot(float(x_o[2])) @ self.grasps[i][:2]

    def grasp_targets(self, x_o) -> np.ndarray:
        """Tip poses that hold the object at ``x_o``, shape (m, 3): ``[p_o + R(φ_o) r_i; φ_o + β_i]``."""
        x_o = np.asarray(x_o, dtype=float)
        R = _rot(x_o[2])
        out = np.empty((len(self.grasps), 3))
        for i, (rx, ry, beta) in enumerate(self.grasps):
            out[i, :2] = x_o[:2] + R @ (rx, ry)
            out[i, 2] = x_o[2] + beta
        return out

    def pose_from_tip(self, tip, i: int) -> np.ndarray:
        """``x_o`` such that grasp i is at the tip pose ``tip = (x, y, φ)`` (φ_o wrapped)."""
        rx, ry, beta = self.grasps[i]
        phi_o = float(_wrap(tip[2] - beta))
        return np.array([*(tip[:2] - _rot(phi_o) @ (rx, ry)), phi_o])

    def rate_matrix(self, x_o) -> np.ndarray:
        """``W = I₃``: in the plane the object rates are its twist."""
        return np.eye(3)

    def grasp_map(self, x_o, i: int) -> np.ndarray:
        """``G_i``: COM twist → grasp-point twist, ``[[1, 0, −r_y], [0, 1, r_x], [0, 0, 1]]``."""
        Rr = self.lever(x_o, i)
        return np.array([[1.0, 0.0, -Rr[1]], [0.0, 1.0, Rr[0]], [0.0, 0.0, 1.0]])

    def jacobian(self, x_o, i: int) -> np.ndarray:
        """``J_oi = ∂ grasp_i / ∂x_o = G_i`` (W = I), eq. (1)."""
        return self.grasp_map(x_o, i)

    def jacobian_dot(self, x_o, dx_o, i: int) -> np.ndarray:
        """``J̇_oi``: only its rotation column moves, ``[−R r_i φ̇; 0]``."""
        Rr = self.lever(x_o, i)
        dJ = np.zeros((3, 3))
        dJ[:2, 2] = -Rr * float(dx_o[2])
        return dJ

    def grasp_jacobians(self, x_o, dx_o) -> GraspJacobians:
        """``W``, ``G_i``, ``J_oi``, ``J̇_oi`` of every grasp at once (what :func:`chain_terms` needs)."""
        J = [self.jacobian(x_o, i) for i in range(len(self.grasps))]
        return GraspJacobians(self.rate_matrix(x_o), J, J, [self.jacobian_dot(x_o, dx_o, i) for i in range(len(J))])

    def mass_matrix(self, x_o) -> np.ndarray:
        """``M_o = diag(m, m, I)`` (eq. 2)."""
        return np.diag([self.mass, self.mass, self.inertia])

    def coriolis_matrix(self, x_o, dx_o) -> np.ndarray:
        """``C_o = 0`` in the plane."""
        return np.zeros((3, 3))

    def gravity_vector(self, gravity) -> np.ndarray:
        """``g_o = [−m g_x, −m g_y, 0]``."""
        return np.array([-self.mass * gravity[0], -self.mass * gravity[1], 0.0])

    def potential_energy(self, x_o, gravity) -> float:
        """``−m g·p``."""
        return -self.mass * float(np.dot(gravity[:2], np.asarray(x_o, float)[:2]))


# -- spatial: rotations ------------------------------------------------------------------------


def skew(v) -> np.ndarray:
    """``[v]×`` with ``[v]× w = v × w``."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=float)


def _cross(a, b) -> np.ndarray:
    """``a × b`` for 3-vectors (numpy's general ``cross`` costs ~10× more per call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def rotation_rpy(rpy) -> np.ndarray:
    """``R = Rz(yaw)·Ry(pitch)·Rx(roll)`` (the URDF convention, SPEC §5)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rpy_from_rotation(R) -> np.ndarray:
    """``(roll, pitch, yaw)`` of ``R = Rz·Ry·Rx``, pitch in [−π/2, π/2], roll and yaw in (−π, π]."""
    R = np.asarray(R, dtype=float)
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def _grasp_map(lever) -> np.ndarray:
    """``[[I, −[r]×], [0, I]]``: twist at a point → twist at the point ``r`` from it (world axes)."""
    G = np.eye(6)
    G[:3, 3:] = -skew(lever)
    return G


def transform(R, p) -> np.ndarray:
    """The 4 × 4 homogeneous transform ``[[R, p], [0, 1]]``."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def euler_rate_matrix(rpy) -> np.ndarray:
    """``E(φ)`` with ``ω = E φ̇`` (world axes), SPEC §5.

    ``E = [[cψcθ, −sψ, 0], [sψcθ, cψ, 0], [−sθ, 0, 1]]`` (θ pitch, ψ yaw).
    """
    _, p, y = (float(a) for a in rpy)
    cp, sp, cy, sy = np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


def euler_rate_matrix_dot(rpy, drpy) -> np.ndarray:
    """``Ė = ∂E/∂θ θ̇ + ∂E/∂ψ ψ̇``."""
    _, p, y = (float(a) for a in rpy)
    _, dp, dy = (float(a) for a in drpy)
    cp, sp, cy, sy = np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [-sy * cp * dy - cy * sp * dp, -cy * dy, 0.0],
        [cy * cp * dy - sy * sp * dp, -sy * dy, 0.0],
        [-cp * dp, 0.0, 0.0],
    ])


def body_rate_matrix(rpy) -> np.ndarray:
    """``E_b(φ) = Rᵀ E`` with ``ω_b = E_b φ̇`` (body axes): ``[[1, 0, −sθ], [0, cr, sr cθ], [0, −sr, cr cθ]]``."""
    r, p, _ = (float(a) for a in rpy)
    cr, sr, cp, sp = np.cos(r), np.sin(r), np.cos(p), np.sin(p)
    return np.array([[1.0, 0.0, -sp], [0.0, cr, sr * cp], [0.0, -sr, cr * cp]])


def body_rate_matrix_dot(rpy, drpy) -> np.ndarray:
    """``Ė_b = ∂E_b/∂r ṙ + ∂E_b/∂θ θ̇``."""
    r, p, _ = (float(a) for a in rpy)
    dr, dp, _ = (float(a) for a in drpy)
    cr, sr, cp, sp = np.cos(r), np.sin(r), np.cos(p), np.sin(p)
    return np.array([
        [0.0, 0.0, -cp * dp],
        [0.0, -sr * dr, cr * cp * dr - sr * sp * dp],
        [0.0, -cr * dr, -sr * cp * dr - cr * sp * dp],
    ])


#: How close to pitch = ±90° (where E(φ) is singular) an object pose may come: at 10°
#: from it, ‖E⁻¹‖ ≈ 1/cos(80°) ≈ 5.8, so Euler rates stay within a few times ω.
PITCH_MARGIN = np.radians(10.0)


def pitch_limit(margin: float = PITCH_MARGIN) -> float:
    """The largest ``|pitch|`` (rad) of an object pose: ``π/2 − margin`` (SPEC §5).

    >>> round(float(np.degrees(pitch_limit())), 6)
    80.0
    """
    return np.pi / 2 - margin


def check_pitch_margin(x_o, *, margin: float = PITCH_MARGIN) -> None:
    """Refuse an object pose within ``margin`` of pitch = ±90° (SPEC §5): ``|pitch| > pitch_limit(margin)``."""
    pitch = float(np.asarray(x_o, dtype=float)[4])
    if abs(pitch) > pitch_limit(margin):
        raise KinematicsError(
            f"object pitch {np.degrees(pitch):.2f}° is within {np.degrees(margin):.0f}° of ±90°, where the "
            f"Euler-rate map E(φ) is singular (SPEC §5); keep |pitch| ≤ {90 - np.degrees(margin):.0f}°"
        )


def box_inertia(mass: float, size) -> np.ndarray:
    """The 3×3 inertia (kg m²) of a uniform box of ``mass`` (kg) and ``size = (a, b, c)`` (m) about its
    COM, box axes: ``m/12 · diag(b² + c², a² + c², a² + b²)``.

    >>> box_inertia(12.0, (1.0, 2.0, 3.0)).diagonal().tolist()
    [13.0, 10.0, 5.0]
    """
    a, b, c = (float(s) for s in size)
    return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


# -- spatial: the object -----------------------------------------------------------------------


@dataclass(frozen=True)
class SpatialObject:
    """A rigid object in space: mass (kg), inertia about its COM in object axes (3 × 3, kg m²), grasps.

    Grasp i is ``(x, y, z, roll, pitch, yaw)``: the pose of arm i's tip frame in the
    object frame (m, rad), SPEC §5; the object frame's origin is the COM.
    """

    mass: float
    inertia: tuple[tuple[float, float, float], ...]
    grasps: tuple[tuple[float, ...], ...]
    _r: np.ndarray = field(init=False, repr=False, compare=False)
    _Rg: np.ndarray = field(init=False, repr=False, compare=False)
    _I: np.ndarray = field(init=False, repr=False, compare=False)

    n = 6
    gravity_dim = 3
    #: Indices of the moment within one wrench ``(f; m)``.
    moment_components = (3, 4, 5)

    def __post_init__(self) -> None:
        I = np.asarray(self.inertia, dtype=float)
        try:
            check_inertia_tensor(I)
        except SystemError_ as err:
            raise SystemError_(f"object.{err}") from None
        if not self.mass > 0:
            raise SystemError_(f"object.mass: must be > 0, got {self.mass}")
        grasps = tuple(tuple(float(v) for v in g) for g in self.grasps)
        if any(len(g) != 6 for g in grasps) or not all(np.all(np.isfinite(g)) for g in grasps):
            raise SystemError_(f"object.grasps: each grasp is (x, y, z, roll, pitch, yaw), finite, got {self.grasps}")
        try:
            check_grasp_points([g[:3] for g in grasps])
        except SystemError_ as err:
            raise SystemError_(f"object.{err}") from None
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        set_("mass", float(self.mass))
        set_("inertia", tuple(tuple(float(v) for v in row) for row in I))
        set_("grasps", grasps)
        r = np.array([g[:3] for g in grasps], dtype=float).reshape(-1, 3)
        Rg = np.array([rotation_rpy(g[3:]) for g in grasps]).reshape(-1, 3, 3)
        for a in (r, Rg, I):
            a.setflags(write=False)
        set_("_r", r)
        set_("_Rg", Rg)
        set_("_I", I)

    @property
    def grasp_positions(self) -> np.ndarray:
        """``r_i`` (m × 3, read-only): the grasp points in the object frame."""
        return self._r

    @property
    def grasp_rotations(self) -> np.ndarray:
        """``R_gi`` (m × 3 × 3, read-only): the tip frames' orientations in the object frame."""
        return self._Rg

    @property
    def inertia_tensor(self) -> np.ndarray:
        """``I`` (3 × 3, read-only): the inertia about the COM, object axes."""
        return self._I

    def lever(self, x_o, i: int) -> np.ndarray:
        """``R(φ) r_i``: grasp point i relative to the COM, world axes."""
        return rotation_rpy(x_o[3:6]) @ self._r[i]

    def grasp_targets(self, x_o) -> np.ndarray:
        """Tip transforms that hold the object at ``x_o``, shape (m, 4, 4): ``T_o · T_gi``."""
        x_o = np.asarray(x_o, dtype=float)
        R = rotation_rpy(x_o[3:6])
        out = np.empty((len(self.grasps), 4, 4))
        for i in range(len(self.grasps)):
            out[i] = transform(R @ self._Rg[i], x_o[:3] + R @ self._r[i])
        return out

    def pose_from_tip(self, tip, i: int) -> np.ndarray:
        """``x_o`` such that grasp i is at the tip transform ``tip``: ``T_o = T_tip · T_gi⁻¹``."""
        tip = np.asarray(tip, dtype=float)
        R = tip[:3, :3] @ self._Rg[i].T
        return np.concatenate([tip[:3, 3] - R @ self._r[i], rpy_from_rotation(R)])

    def rate_matrix(self, x_o) -> np.ndarray:
        """``W = blockdiag(I₃, E(φ))``: ``[ṗ; ω] = W ẋ_o``. Refuses poses near pitch = ±90°."""
        check_pitch_margin(x_o)
        W = np.eye(6)
        W[3:, 3:] = euler_rate_matrix(x_o[3:6])
        return W

    def grasp_map(self, x_o, i: int) -> np.ndarray:
        """``G_i = [[I, −[r_i]×], [0, I]]``: COM twist → twist of grasp frame i (world axes)."""
        return _grasp_map(self.lever(x_o, i))

    def jacobian(self, x_o, i: int) -> np.ndarray:
        """``J_oi = G_i W = [[I, −[r_i]× E], [0, E]]`` (eq. 1)."""
        return self.grasp_map(x_o, i) @ self.rate_matrix(x_o)

    def jacobian_dot(self, x_o, dx_o, i: int) -> np.ndarray:
        """``J̇_oi`` (:meth:`grasp_jacobians`)."""
        return self.grasp_jacobians(x_o, dx_o).J_o_dot[i]

    def grasp_jacobians(self, x_o, dx_o) -> GraspJacobians:
        """``W``, ``G_i``, ``J_oi = G_i W`` and ``J̇_oi = Ġ_i W + G_i Ẇ`` of every grasp, R and E once.

        ``Ġ_i = [[0, −[ω × r_i]×], [0, 0]]`` (the lever turns with the object), ``Ẇ = blockdiag(0, Ė)``.
        """
        x_o, dx_o = np.asarray(x_o, float), np.asarray(dx_o, float)
        W = self.rate_matrix(x_o)
        E = W[3:, 3:]
        Ed = euler_rate_matrix_dot(x_o[3:6], dx_o[3:6])
        R = rotation_rpy(x_o[3:6])
        w = E @ dx_o[3:6]
        G, J, dJ = [], [], []
        for r_i in self._r:
            r = R @ r_i
            Gi = _grasp_map(r)
            dJi = np.zeros((6, 6))
            dJi[:3, 3:] = -skew(_cross(w, r)) @ E + Gi[:3, 3:] @ Ed
            dJi[3:, 3:] = Ed
            G.append(Gi)
            J.append(Gi @ W)
            dJ.append(dJi)
        return GraspJacobians(W, G, J, dJ)

    def mass_matrix(self, x_o) -> np.ndarray:
        """``M_o = blockdiag(m I₃, E_bᵀ I E_b)`` (module docstring)."""
        Eb = body_rate_matrix(np.asarray(x_o, float)[3:6])
        M = np.zeros((6, 6))
        M[:3, :3] = self.mass * np.eye(3)
        M[3:, 3:] = Eb.T @ self._I @ Eb
        return M

    def coriolis_matrix(self, x_o, dx_o) -> np.ndarray:
        """``C_o = blockdiag(0, E_bᵀ I Ė_b − E_bᵀ [I ω_b]× E_b)``, ``ω_b = E_b φ̇`` (Ṁ_o − 2C_o skew)."""
        x_o, dx_o = np.asarray(x_o, float), np.asarray(dx_o, float)
        Eb = body_rate_matrix(x_o[3:6])
        Ebd = body_rate_matrix_dot(x_o[3:6], dx_o[3:6])
        Iw = self._I @ (Eb @ dx_o[3:6])
        C = np.zeros((6, 6))
        C[3:, 3:] = Eb.T @ self._I @ Ebd - Eb.T @ skew(Iw) @ Eb
        return C

    def gravity_vector(self, gravity) -> np.ndarray:
        """``g_o = [−m g; 0]`` (the COM is the frame origin, so gravity exerts no moment)."""
        return np.concatenate([-self.mass * np.asarray(gravity, float), np.zeros(3)])

    def potential_energy(self, x_o, gravity) -> float:
        """``−m g·p``."""
        return -self.mass * float(np.dot(gravity, np.asarray(x_o, float)[:3]))

    def kinetic_energy(self, x_o, dx_o) -> float:
        """``½ m ṗᵀṗ + ½ ω_bᵀ I ω_b`` (independent of M_o, for tests)."""
        x_o, dx_o = np.asarray(x_o, float), np.asarray(dx_o, float)
        wb = body_rate_matrix(x_o[3:6]) @ dx_o[3:6]
        return 0.5 * self.mass * float(dx_o[:3] @ dx_o[:3]) + 0.5 * float(wb @ self._I @ wb)
