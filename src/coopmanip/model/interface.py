"""The arm interface: what the cooperative layer needs from one serial arm (paper eq. 3).

Everything above ``model/`` (the closed chain of :mod:`coopmanip.model.system`, the
force split, the plant and the controllers) sees an arm only through
:class:`ArmModel`, so one set of cooperative equations serves every arm:

* the analytic planar arm (:class:`coopmanip.model.arm.Arm`, object dimension n = 3),
* an arm loaded from URDF through Pinocchio (:class:`coopmanip.model.urdf.UrdfArm`,
  n = 6), and
* a spatial arm that moves in the world's xy-plane seen through the planar
  projection of its tip twist (:class:`PlanarProjection`, n = 3).

**Tip twist.** ``n_twist`` is the dimension of the tip velocity the Jacobian maps
``q̇`` to: ``(ẋ, ẏ, φ̇)`` for a planar arm (n = 3) and ``(v, ω)`` for a spatial arm
(n = 6): the linear velocity of the tip frame's origin and the angular velocity,
both in world axes (Pinocchio's ``LOCAL_WORLD_ALIGNED``). The planar twist is
the rows ``(v_x, v_y, ω_z)`` of the spatial one.

**Tip pose.** ``tip_pose(q)`` is ``(x, y, φ)`` for n = 3 and the 4 × 4 homogeneous
transform of the tip frame in the world for n = 6; the object model
(:mod:`coopmanip.model.objects`) produces grasp targets in the same form.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "ArmModel",
    "ArmTerms",
    "KinematicsError",
    "DEFAULT_COULOMB_VELOCITY",
    "SystemError_",
    "PlanarProjection",
    "newton_inverse_kinematics",
    "describe_pose",
    "unreached_pose",
    "singular_pose",
    "friction_law",
    "IK_TOLERANCE",
    "IK_ROUND_OFF",
    "IK_MAX_ITERATIONS",
    "IK_MAX_STEP",
    "IK_MIN_SIGMA",
]


class KinematicsError(ValueError):
    """A pose that an arm cannot reach, or reaches only at a singularity."""


class SystemError_(ValueError):
    """A cooperative system the theory does not cover, or an invalid configuration."""


@dataclass(frozen=True)
class ArmTerms:
    """One arm's kinematic and dynamic terms at one state ``(q, q̇)`` (named result).

    Eq. (3) is ``M q̈ + C q̇ + g = τ + J_iᵀ h_i`` with ``J_i = −J`` (SPEC §2).
    """

    J: np.ndarray  # (n_twist, n) tip Jacobian
    Jdot: np.ndarray  # (n_twist, n) its time derivative J̇(q, q̇)
    Jdot_qdot: np.ndarray  # (n_twist,) J̇ q̇: the tip acceleration at zero q̈
    M: np.ndarray  # (n, n) joint-space inertia
    C: np.ndarray  # (n, n) Coriolis/centripetal matrix, Christoffel form (Ṁ − 2C skew)
    g: np.ndarray  # (n,) generalised gravity torque


@runtime_checkable
class ArmModel(Protocol):
    """What the cooperative layer uses of an arm; implemented by every arm type.

    Attributes (per joint, arm's own order): ``passive`` flags, ``viscous`` and
    ``coulomb`` friction coefficients and the Coulomb smoothing velocity
    ``coulomb_velocity`` (SPEC §4 friction law, :func:`friction_law`).
    """

    passive: tuple[bool, ...]
    viscous: tuple[float, ...]
    coulomb: tuple[float, ...]
    coulomb_velocity: float

    @property
    def n(self) -> int:
        """Number of joints."""

    @property
    def n_twist(self) -> int:
        """Dimension of the tip twist: 3 (planar) or 6 (spatial)."""

    def tip_pose(self, q) -> np.ndarray:
        """Forward kinematics: ``(x, y, φ)`` (n_twist = 3) or the 4 × 4 tip transform (n_twist = 6)."""

    def tip_jacobian(self, q) -> np.ndarray:
        """Tip Jacobian (n_twist × n), twist as in the module docstring."""

    def terms(self, q, dq, gravity) -> ArmTerms:
        """Every term of eq. (3) and the tip kinematics at ``(q, q̇)``, in one evaluation.

        ``gravity`` is the world's (``(g_x, g_y)`` for n_twist = 3, ``(g_x, g_y, g_z)`` for 6).
        """

    def inverse_kinematics(self, pose, *, q_near=None, elbow: int | None = None) -> np.ndarray:
        """Joints that put the tip at ``pose``; ``q_near`` keeps continuity along a path."""

    def friction(self, dq) -> np.ndarray:
        """Joint friction torque (SPEC §4)."""

    def kinetic_energy(self, q, dq) -> float:
        """``½ q̇ᵀ M(q) q̇``."""

    def potential_energy(self, q, gravity) -> float:
        """Gravitational potential of the links."""


#: The default velocity scale ``v_s`` (rad/s) of the Coulomb term's ``tanh(q̇/v_s)`` (SPEC §4): the band in
#: which Coulomb friction builds up, for every arm, the scenario's plant and its friction compensation.
DEFAULT_COULOMB_VELOCITY = 0.01


def friction_law(viscous, coulomb, coulomb_velocity: float, dq) -> np.ndarray:
    """Joint friction torque ``−(viscous·q̇ + coulomb·tanh(q̇/v_s))`` (SPEC §4)."""
    dq = np.asarray(dq, dtype=float)
    return -(np.asarray(viscous) * dq + np.asarray(coulomb) * np.tanh(dq / coulomb_velocity))


#: Newton inverse kinematics accepts a solution whose pose error is below this in every
#: component (m and rad): about 10⁴ times double-precision round-off on a metre-sized arm.
IK_TOLERANCE = 1e-12
#: ... and iterates on until the error is below this (round-off level), or stops
#: improving, so the loop closure holds to round-off (one Newton step squares the error).
IK_ROUND_OFF = 1e-14
#: Newton iterations before the inverse kinematics gives up. From the previous solution
#: (continuity along a path) it needs 2–3; from a distant seed it needs more.
IK_MAX_ITERATIONS = 50
#: Largest joint step of one Newton iteration (rad): keeps a distant seed from jumping
#: to another branch or past a singularity.
IK_MAX_STEP = 0.5
#: Smallest singular value of the tip Jacobian accepted at an inverse-kinematics solution
#: (m/rad for translation columns, 1 for rotation): at 1e-3 a 1 mm tip correction would
#: need a joint motion of the order of 1 rad, i.e. the arm is at a singularity.
IK_MIN_SIGMA = 1e-3


def describe_pose(pose) -> str:
    """A tip pose for a message: ``(x, y, φ°)``, or a transform's position and roll-pitch-yaw in degrees."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape == (4, 4):
        from coopmanip.model.objects import rpy_from_rotation

        rpy = np.degrees(rpy_from_rotation(pose[:3, :3]))
        return (f"position {np.round(pose[:3, 3], 4).tolist()} m, roll-pitch-yaw "
                f"{np.round(rpy, 2).tolist()}°")
    return f"({pose[0]:.4f}, {pose[1]:.4f}, {np.degrees(pose[2]):.2f}°)"


def newton_inverse_kinematics(error, jacobian, q0, pose, *, min_sigma: float = IK_MIN_SIGMA,
                              tolerance: float = IK_TOLERANCE, max_iterations: int = IK_MAX_ITERATIONS,
                              max_step: float = IK_MAX_STEP) -> np.ndarray:
    """Newton's method on the pose error: ``q ← q + J(q)⁻¹ e(q)`` from the seed ``q0`` (``J⁺ e``, the
    least-norm step, for a redundant arm's wide ``J``: the self-motion of the seed is kept to first order).

    ``error(q)`` is the tip pose error (target minus actual, in the twist's
    coordinates, so ``J q̇`` is its rate), ``jacobian(q)`` the tip Jacobian. Steps are
    limited to ``max_step`` rad. Raises :class:`KinematicsError` naming ``pose`` when
    the iteration does not converge, meets a singular Jacobian, or when the Jacobian's smallest
    singular value at the solution is below ``min_sigma`` (a singular or near-singular pose).
    """
    q = np.array(q0, dtype=float)
    e = error(q)
    err = np.abs(e).max()
    for _ in range(max_iterations):
        if err <= IK_ROUND_OFF:
            break
        try:
            Jq = jacobian(q)
            step = np.linalg.solve(Jq, e) if Jq.shape[0] == Jq.shape[1] else _least_norm_step(Jq, e)
        except np.linalg.LinAlgError:
            raise KinematicsError(
                f"tip pose {describe_pose(pose)} not reached: the tip Jacobian is singular at a Newton iterate "
                f"(the seed, or a step from it, is at a singularity); seed it elsewhere (an arm from URDF: its q_home)"
            ) from None
        size = np.abs(step).max()
        if size > max_step:
            step *= max_step / size
        q_new = q + step
        e_new = error(q_new)
        err_new = np.abs(e_new).max()
        if err <= tolerance and not err_new < err:
            break  # at the round-off floor: keep q
        q, e, err = q_new, e_new, err_new
    if not err <= tolerance:
        raise unreached_pose(pose, err, max_iterations)
    if min_sigma > 0:
        sigma = np.linalg.svd(jacobian(q), compute_uv=False)[-1]
        if sigma < min_sigma:
            raise singular_pose(pose, sigma, min_sigma)
    return q


def _least_norm_step(J, e) -> np.ndarray:
    """``J⁺ e`` for a wide ``J`` of full row rank, ``LinAlgError`` where ``J Jᵀ`` is singular."""
    return J.T @ np.linalg.solve(J @ J.T, e)


def unreached_pose(pose, err: float, iterations: int) -> KinematicsError:
    """The refusal of a tip pose that Newton's method did not reach (its message names the pose)."""
    return KinematicsError(
        f"tip pose {describe_pose(pose)} not reached: Newton inverse kinematics left a pose error of "
        f"{err:.3g} after {iterations} iterations (out of reach, or a seed on another branch)"
    )


def singular_pose(pose, sigma: float, min_sigma: float) -> KinematicsError:
    """The refusal of a tip pose at or near a singularity."""
    return KinematicsError(
        f"tip pose {describe_pose(pose)} is at or near a singularity: the tip Jacobian's smallest "
        f"singular value is {sigma:.3g} < {min_sigma:.3g}"
    )


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


#: Rows ``(v_x, v_y, ω_z)`` of the spatial twist ``(v, ω)``: the planar tip twist.
PLANAR_ROWS = (0, 1, 5)
#: How far from the world's z direction a joint axis or the tip frame's z-axis may lie
#: (sine of the angle) for an arm to count as planar: round-off of a URDF written with
#: exact axes, far below any real tilt.
PLANAR_AXIS_TOLERANCE = 1e-9


@dataclass(frozen=True)
class PlanarProjection:
    """A spatial arm that moves in the world's xy-plane, seen through its planar tip twist.

    Every joint axis and the tip frame's z-axis must be parallel to the world's z
    (checked at ``q_home``; rotations about z keep it so everywhere), so the motion
    stays in the plane and the planar model is exact: the tip twist is the rows
    ``(v_x, v_y, ω_z)`` of ``(v, ω)``, the tip pose ``(x, y, φ)`` with φ the angle of
    the tip frame's x-axis, and M, C, g are the arm's own. Gravity is in-plane
    ``(g_x, g_y)``, as for the analytic planar arm.
    """

    arm: ArmModel

    def __post_init__(self) -> None:
        if self.arm.n_twist != 6:
            raise ValueError(f"PlanarProjection: needs a spatial arm (n_twist = 6), got n_twist = {self.arm.n_twist}")
        q = np.asarray(getattr(self.arm, "q_home", np.zeros(self.arm.n)), dtype=float)
        J = self.arm.tip_jacobian(q)
        T = self.arm.tip_pose(q)
        off_axis = max(np.abs(J[3:5]).max(), np.abs(T[:2, 2]).max())
        if off_axis > PLANAR_AXIS_TOLERANCE:
            raise ValueError(
                "PlanarProjection: the arm is not planar: every joint axis and the tip frame's z-axis must be "
                f"parallel to the world z-axis (largest off-axis component {off_axis:.3g}); use the arm as a "
                "spatial arm (n = 6) or fix its URDF axes"
            )

    @property
    def n(self) -> int:
        return self.arm.n

    @property
    def n_twist(self) -> int:
        return 3

    @property
    def passive(self) -> tuple[bool, ...]:
        return self.arm.passive

    @property
    def viscous(self) -> tuple[float, ...]:
        return self.arm.viscous

    @property
    def coulomb(self) -> tuple[float, ...]:
        return self.arm.coulomb

    @property
    def coulomb_velocity(self) -> float:
        return self.arm.coulomb_velocity

    @property
    def q_home(self) -> tuple[float, ...]:
        return tuple(getattr(self.arm, "q_home", (0.0,) * self.arm.n))

    @staticmethod
    def _gravity3(gravity) -> np.ndarray:
        g = np.zeros(3)
        g[:2] = np.asarray(gravity, dtype=float)[:2]
        return g

    def tip_pose(self, q) -> np.ndarray:
        T = self.arm.tip_pose(q)
        return np.array([T[0, 3], T[1, 3], np.arctan2(T[1, 0], T[0, 0])])

    def tip_jacobian(self, q) -> np.ndarray:
        return self.arm.tip_jacobian(q)[PLANAR_ROWS, :]

    def terms(self, q, dq, gravity) -> ArmTerms:
        t = self.arm.terms(q, dq, self._gravity3(gravity))
        rows = list(PLANAR_ROWS)
        return ArmTerms(t.J[rows], t.Jdot[rows], t.Jdot_qdot[rows], t.M, t.C, t.g)

    def inverse_kinematics(self, pose, *, q_near=None, elbow: int | None = None) -> np.ndarray:
        """Newton on ``(x, y, φ)`` from ``q_near`` (continuity) or ``q_home`` (``elbow`` unused)."""
        target = np.asarray(pose, dtype=float)

        def error(q):
            e = target - self.tip_pose(q)
            e[2] = _wrap(e[2])
            return e

        q0 = self.q_home if q_near is None else q_near
        min_sigma = getattr(self.arm, "ik_min_sigma", IK_MIN_SIGMA)
        return newton_inverse_kinematics(error, self.tip_jacobian, q0, target, min_sigma=min_sigma)

    def friction(self, dq) -> np.ndarray:
        return self.arm.friction(dq)

    def kinetic_energy(self, q, dq) -> float:
        return self.arm.kinetic_energy(q, dq)

    def potential_energy(self, q, gravity) -> float:
        return self.arm.potential_energy(q, self._gravity3(gravity))
