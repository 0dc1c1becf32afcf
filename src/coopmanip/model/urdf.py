"""Arms loaded from URDF, with kinematics and dynamics from Pinocchio (SPEC §5).

A :class:`UrdfArm` is the serial chain from a URDF's root to a named tip frame, its
joints named in order (matched by name), its root placed at a base pose in the world.
Every term of eq. (3) comes from Pinocchio, none is written here:

* ``computeAllTerms``: M (CRBA), the joint Jacobians, forward kinematics, the bias
  accelerations (RNEA at zero q̈) and g;
* ``getFrameJacobian(…, LOCAL_WORLD_ALIGNED)``: the tip Jacobian, twist ``(v, ω)``
  of the tip frame's origin in world axes (:mod:`coopmanip.model.interface`);
* ``getFrameClassicalAcceleration(…, LOCAL_WORLD_ALIGNED)`` at zero q̈: ``J̇ q̇``;
* ``computeCoriolisMatrix``: the Christoffel-form C (``Ṁ − 2C`` skew);
* ``computeJointJacobiansTimeVariation`` + ``getFrameJacobianTimeVariation``: ``J̇``.

The base pose is folded into the placement of the chain's first joint, so Pinocchio
works in world coordinates directly and gravity is the world's.

The plant's parameter error is applied to the URDF text itself
(:func:`scale_inertials`), so the URDF the plant used can be written out
(``UrdfArm.urdf``, SPEC §5 ``model.json``). Pinocchio is imported only here, and only
when an arm is built: planar work does not need it (``pip install coopmanip[spatial]``).
"""

from __future__ import annotations

import dataclasses
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coopmanip.model.chain_kernels import IK_DONE, IK_FIRST, newton_advance
from coopmanip.model.interface import (
    IK_MAX_ITERATIONS,
    IK_MAX_STEP,
    IK_MIN_SIGMA,
    IK_ROUND_OFF,
    IK_TOLERANCE,
    ArmTerms,
    KinematicsError,
    friction_law,
    singular_pose,
    unreached_pose,
)
from coopmanip.model.objects import rotation_rpy, transform

__all__ = ["UrdfArm", "UrdfError", "ArmKinematicsError", "TipSolver", "scale_inertials", "arm_record", "read_urdf"]


class UrdfError(ValueError):
    """A URDF or an arm description that cannot give the requested arm; the message names the field."""


_PINOCCHIO = []  # the module, once imported


def _pinocchio():
    if _PINOCCHIO:
        return _PINOCCHIO[0]
    try:
        import pinocchio
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise UrdfError(
            "URDF arms need Pinocchio: install it with `pip install pin` (or `pip install coopmanip[spatial]`)"
        ) from err
    _PINOCCHIO.append(pinocchio)
    return pinocchio


def read_urdf(path) -> str:
    """The text of a URDF file (the only file access of this module)."""
    return Path(path).read_text()


#: Pinocchio joint models accepted as revolute joints (nq = nv = 1).
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


@dataclass
class _Workspace:
    """Pinocchio's model and data of one arm, and the gravity last written into the model.

    Like Pinocchio's Data, a scratch area of evaluations, not part of the arm's value.
    """

    model: object
    data: object
    frame: int
    gravity: np.ndarray
    gravity_key: object = None  # the gravity argument last written (identity check before comparing values)
    R: np.ndarray | None = None  # views of data.oMf[frame]: the tip rotation and position after any FK
    p: np.ndarray | None = None
    M: np.ndarray | None = None  # views of data.M and data.nle (written by computeAllTerms)
    nle: np.ndarray | None = None
    g: np.ndarray | None = None
    solver: object = None  # the arm's TipSolver, made on first use


def _as_floats(values, name: str, n: int | None = None, *, default=None) -> tuple[float, ...]:
    if default is not None and np.size(values) == 0:
        return default
    out = tuple(float(v) for v in np.ravel(np.asarray(values, dtype=float)))
    if n is not None and len(out) != n:
        raise UrdfError(f"{name}: expected {n} values, got {len(out)}")
    if not all(np.isfinite(out)):
        raise UrdfError(f"{name}: values must be finite, got {out}")
    return out


@dataclass(frozen=True)
class UrdfArm:
    """A serial arm from URDF text (immutable value; Pinocchio evaluates it).

    ``urdf``: the URDF text (:meth:`from_file` reads a file). ``tip_frame``: the frame
    (link or fixed joint) whose origin is the grasp point and whose pose the grasp
    fixes. ``joints``: the names of the revolute joints on the chain from the URDF root
    to ``tip_frame``, root first; every joint of that chain must be named (joints off
    the chain are locked at zero). ``base``: the pose of the URDF root in the world,
    ``(x, y, z, roll, pitch, yaw)`` (m, rad). Per joint, in the order of ``joints``:
    ``passive`` flags, ``viscous`` (N m s) and ``coulomb`` (N m) friction
    (``−(viscous·q̇ + coulomb·tanh(q̇/coulomb_velocity))``, SPEC §4) and the actuator
    ``deadzone`` (N m; :func:`coopmanip.plant.actuator_torque`). ``q_home`` seeds the
    inverse kinematics when no previous solution is given (default zeros), and so picks
    the branch; ``ik_min_sigma`` is the refusal threshold on the tip Jacobian's smallest
    singular value (:data:`coopmanip.model.interface.IK_MIN_SIGMA`).

    Evaluations run in a Pinocchio model and data held by the value (like Pinocchio's
    Data: a scratch area), so one arm value must not be evaluated from two threads at once.
    """

    urdf: str
    tip_frame: str
    joints: tuple[str, ...]
    base: tuple[float, ...] = (0.0,) * 6
    passive: tuple[bool, ...] = ()
    viscous: tuple[float, ...] = ()
    coulomb: tuple[float, ...] = ()
    coulomb_velocity: float = 0.01
    deadzone: tuple[float, ...] = ()
    q_home: tuple[float, ...] = ()
    ik_min_sigma: float = IK_MIN_SIGMA
    _ws: _Workspace = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        if not isinstance(self.urdf, str) or not self.urdf.lstrip().startswith("<"):
            raise UrdfError("urdf: expected URDF text (XML starting with '<'); "
                            "to load a file use UrdfArm.from_file(path)")
        joints = (self.joints,) if isinstance(self.joints, str) else tuple(self.joints)
        if not all(isinstance(j, str) for j in joints):
            raise UrdfError(f"joints: expected joint names, got {self.joints}")
        set_("joints", joints)
        n = len(joints)
        set_("base", _as_floats(self.base, "base", 6))
        passive = tuple(bool(p) for p in np.ravel(self.passive)) if np.size(self.passive) else (False,) * n
        if len(passive) != n:
            raise UrdfError(f"passive: expected {n} flags (one per joint of {list(joints)}), got {len(passive)}")
        set_("passive", passive)
        set_("viscous", _as_floats(self.viscous, "viscous", n, default=(0.0,) * n))
        set_("coulomb", _as_floats(self.coulomb, "coulomb", n, default=(0.0,) * n))
        set_("deadzone", _as_floats(self.deadzone, "deadzone", n, default=(0.0,) * n))
        set_("q_home", _as_floats(self.q_home, "q_home", n, default=(0.0,) * n))
        if min(self.viscous, default=0.0) < 0 or min(self.coulomb, default=0.0) < 0:
            raise UrdfError("viscous, coulomb: friction coefficients must be ≥ 0")
        if min(self.deadzone, default=0.0) < 0:
            raise UrdfError(f"deadzone: must be ≥ 0, got {self.deadzone}")
        if not self.coulomb_velocity > 0:
            raise UrdfError(f"coulomb_velocity: must be > 0, got {self.coulomb_velocity}")
        if not self.ik_min_sigma >= 0:
            raise UrdfError(f"ik_min_sigma: must be ≥ 0, got {self.ik_min_sigma}")
        set_("_ws", _build_workspace(self))

    def __getstate__(self) -> dict:
        """Pickled without the workspace (its views point into this process's Pinocchio data)."""
        return {k: v for k, v in self.__dict__.items() if k != "_ws"}

    def __setstate__(self, state: dict) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "_ws", _build_workspace(self))

    @classmethod
    def from_file(cls, path, tip_frame: str, joints, **options) -> "UrdfArm":
        """The arm of the URDF file at ``path`` (its text is kept in ``urdf``)."""
        return cls(read_urdf(path), tip_frame, tuple(joints), **options)

    def with_parameter_error(self, *, mass_scale: float = 1.0, inertia_scale: float = 1.0) -> "UrdfArm":
        """The same arm with every link's mass and inertia tensor scaled, in its URDF text."""
        return dataclasses.replace(self, urdf=scale_inertials(self.urdf, mass_scale=mass_scale,
                                                              inertia_scale=inertia_scale))

    # -- the arm interface (coopmanip.model.interface.ArmModel) --

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def n_twist(self) -> int:
        return 6

    def _set_gravity(self, gravity) -> None:
        ws = self._ws
        if gravity is ws.gravity_key:
            return
        g = np.asarray(gravity, dtype=float)
        if not np.array_equal(g, ws.gravity):
            pin = _pinocchio()
            ws.model.gravity = pin.Motion(np.concatenate([g, np.zeros(3)]))
            ws.gravity = g.copy()
        ws.gravity_key = gravity if isinstance(gravity, tuple) else None

    def tip_pose(self, q) -> np.ndarray:
        """4 × 4 transform of the tip frame in the world."""
        pin = _pinocchio()
        ws = self._ws
        pin.forwardKinematics(ws.model, ws.data, np.asarray(q, dtype=float))
        return pin.updateFramePlacement(ws.model, ws.data, ws.frame).homogeneous

    def tip_jacobian(self, q) -> np.ndarray:
        """6 × n Jacobian of the tip twist ``(v, ω)``, world axes (LOCAL_WORLD_ALIGNED)."""
        pin = _pinocchio()
        ws = self._ws
        return pin.computeFrameJacobian(ws.model, ws.data, np.asarray(q, dtype=float), ws.frame,
                                        pin.LOCAL_WORLD_ALIGNED)

    def terms(self, q, dq, gravity) -> ArmTerms:
        """``J, J̇, J̇q̇, M, C, g`` from Pinocchio (module docstring), world gravity ``gravity``."""
        pin = _pinocchio()
        ws = self._ws
        model, data, f = ws.model, ws.data, ws.frame
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        self._set_gravity(gravity)
        pin.computeAllTerms(model, data, q, dq)
        pin.updateFramePlacement(model, data, f)
        J = pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)
        # data.a holds the RNEA accelerations at zero q̈ after computeAllTerms: J̇ q̇
        Jdot_qdot = np.array(pin.getFrameClassicalAcceleration(model, data, f, pin.LOCAL_WORLD_ALIGNED).vector)
        M, g = data.M.copy(), data.g.copy()
        C = pin.computeCoriolisMatrix(model, data, q, dq).copy()
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)
        Jdot = pin.getFrameJacobianTimeVariation(model, data, f, pin.LOCAL_WORLD_ALIGNED)
        return ArmTerms(J, Jdot, Jdot_qdot, M, C, g)

    def inverse_kinematics(self, pose, *, q_near=None, elbow: int | None = None) -> np.ndarray:
        """Newton's method on the tip transform ``pose`` from ``q_near`` (continuity) or ``q_home``.

        The error is ``[p* − p; log(R* Rᵀ)]`` (world axes, the twist's coordinates);
        ``elbow`` is not used (the seed picks the branch). Refuses, naming the pose, a
        pose not reached or one where the Jacobian's smallest singular value is below
        ``ik_min_sigma``. The iteration is :func:`~coopmanip.model.interface.newton_inverse_kinematics`'s
        (same tolerances, step limit and refusals), run by :meth:`solve_tip`.
        """
        target = np.asarray(pose, dtype=float)
        q0 = self.q_home if q_near is None else q_near
        return self.solve_tip(target[:3, :3], target[:3, 3], q0)[0]

    def solve_tip(self, R_target, p_target, q_seed) -> tuple[np.ndarray, np.ndarray]:
        """Inverse kinematics to the tip rotation ``R_target`` and position ``p_target`` from ``q_seed``.

        Returns ``(q, J)``: the joints and the tip Jacobian there. :func:`solve_tips` for one arm.
        """
        ws = self._ws
        if ws.solver is None:
            ws.solver = TipSolver((self,))
        q, J = ws.solver(np.reshape(np.asarray(R_target, float), (1, 3, 3)),
                         np.reshape(np.asarray(p_target, float), (1, 3)), q_seed)
        return q, J[0]

    # -- the fast interface (spatial plant): Pinocchio's results left in the workspace --

    def tip_views(self) -> tuple[np.ndarray, np.ndarray]:
        """``(R, p)``: views of the tip frame's rotation and position in Pinocchio's data, updated by every
        forward kinematics of this arm (:meth:`tip_kinematics`, :meth:`tip_pose`, :meth:`terms`)."""
        return self._ws.R, self._ws.p

    def dynamics_views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(M, C q̇ + g, g)``: views of Pinocchio's data, written by ``computeAllTerms``
        (:meth:`dynamics_function`, :meth:`terms_function`)."""
        return self._ws.M, self._ws.nle, self._ws.g

    def tip_kinematics(self, q) -> np.ndarray:
        """The tip Jacobian at ``q`` (as :meth:`tip_jacobian`), the tip pose left in :meth:`tip_views`."""
        pin = _pinocchio()
        ws = self._ws
        return pin.computeFrameJacobian(ws.model, ws.data, q, ws.frame, pin.LOCAL_WORLD_ALIGNED)

    def kinematics_function(self):
        """:meth:`tip_kinematics` as a function of ``q`` with Pinocchio's arguments bound (for loops)."""
        pin = _pinocchio()
        ws = self._ws
        jacobian, model, data, frame, world = (pin.computeFrameJacobian, ws.model, ws.data, ws.frame,
                                               pin.LOCAL_WORLD_ALIGNED)
        return lambda q: jacobian(model, data, q, frame, world)

    def dynamics_function(self, gravity):
        """The plant's terms at ``gravity`` as a function of ``(q, q̇)`` (Pinocchio's arguments bound): one
        ``computeAllTerms``, returning ``J̇ q̇`` and leaving ``M`` and ``C q̇ + g`` in :meth:`dynamics_views`
        (the values of :meth:`terms`' ``Jdot_qdot``, ``M`` and ``C @ dq + g``)."""
        pin = _pinocchio()
        ws = self._ws
        all_terms, acceleration = pin.computeAllTerms, pin.getFrameClassicalAcceleration
        model, data, frame, world = ws.model, ws.data, ws.frame, pin.LOCAL_WORLD_ALIGNED

        def dynamics(q, dq):
            if ws.gravity_key is not gravity:
                self._set_gravity(gravity)
            all_terms(model, data, q, dq)
            return acceleration(model, data, frame, world).vector

        return dynamics

    def terms_function(self, gravity):
        """:meth:`terms` without the tip Jacobian, at ``gravity``, as a function of ``(q, q̇)`` (Pinocchio's
        arguments bound, the same calls as :meth:`terms`): returns ``(J̇ q̇, C, J̇)`` and leaves ``M`` and
        ``g`` in :meth:`dynamics_views`."""
        pin = _pinocchio()
        ws = self._ws
        all_terms, acceleration = pin.computeAllTerms, pin.getFrameClassicalAcceleration
        coriolis = pin.computeCoriolisMatrix
        variation, jacobian_variation = pin.computeJointJacobiansTimeVariation, pin.getFrameJacobianTimeVariation
        model, data, frame, world = ws.model, ws.data, ws.frame, pin.LOCAL_WORLD_ALIGNED

        def terms(q, dq):
            if ws.gravity_key is not gravity:
                self._set_gravity(gravity)
            all_terms(model, data, q, dq)
            tip_acc = acceleration(model, data, frame, world).vector
            C = coriolis(model, data, q, dq)
            variation(model, data, q, dq)
            return tip_acc, C, jacobian_variation(model, data, frame, world)

        return terms

    def friction(self, dq) -> np.ndarray:
        return friction_law(self.viscous, self.coulomb, self.coulomb_velocity, dq)

    def kinetic_energy(self, q, dq) -> float:
        pin = _pinocchio()
        ws = self._ws
        return float(pin.computeKineticEnergy(ws.model, ws.data, np.asarray(q, float), np.asarray(dq, float)))

    def potential_energy(self, q, gravity) -> float:
        """``−Σ_k m_k gᵀ c_k`` over the links (world COM positions)."""
        pin = _pinocchio()
        ws = self._ws
        self._set_gravity(gravity)
        return float(pin.computePotentialEnergy(ws.model, ws.data, np.asarray(q, float)))


class ArmKinematicsError(KinematicsError):
    """A refusal of :func:`solve_tips`, with the index of the arm it concerns (``arm``)."""

    def __init__(self, message: str, arm: int) -> None:
        super().__init__(message)
        self.arm = arm


class TipSolver:
    """Inverse kinematics of several six-joint arms at once: tip ``i`` to ``(R_t[i], p_t[i])``.

    Each arm follows exactly the iteration of :func:`~coopmanip.model.interface.newton_inverse_kinematics`
    (the same points, tolerances, step limit and refusals), the arms in lockstep: per iterate one
    Pinocchio call per arm (``computeFrameJacobian``: the tip pose and Jacobian together) and one
    compiled call for every arm's error and Newton step
    (:func:`~coopmanip.model.chain_kernels.newton_advance`). A workspace (the arms' tip views,
    buffers), like the arms' own: not to be called from two threads at once.
    """

    def __init__(self, arms) -> None:
        for arm in arms:
            if arm.n != 6:
                raise UrdfError(
                    f"inverse kinematics of a tip pose (6 constraints) needs 6 joints, this arm has {arm.n} "
                    f"({list(arm.joints)}); for an arm that moves in the xy-plane use PlanarProjection(arm)"
                )
        self.arms = tuple(arms)
        m = self.m = len(self.arms)
        views = [arm.tip_views() for arm in self.arms]
        self._R, self._p = tuple(v[0] for v in views), tuple(v[1] for v in views)
        self._kinematics = tuple(arm.kinematics_function() for arm in self.arms)
        self._min_sigma = np.array([arm.ik_min_sigma for arm in self.arms], dtype=float)
        self._J_c = np.empty((m, 6, 6))
        self._cand = np.empty((m, 6))
        self._rows = tuple(self._cand[i] for i in range(m))  # views: each arm's candidate joints
        self._q, self._J = np.empty((m, 6)), np.empty((m, 6, 6))
        self._err, self._phase, self._low = np.empty(m), np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.bool_)
        self._all = tuple(range(m))

    def __call__(self, R_t, p_t, q_seed) -> tuple[np.ndarray, np.ndarray]:
        """``(q, J)``: the stacked joints (6m) and the tip Jacobians there (m × 6 × 6), from ``q_seed``.

        Raises :class:`ArmKinematicsError` (a :class:`KinematicsError`) naming the pose and the arm.
        """
        m, J_c, kinematics, rows = self.m, self._J_c, self._kinematics, self._rows
        cand, q, J, err, phase, low = self._cand, self._q, self._J, self._err, self._phase, self._low
        cand[...] = np.reshape(q_seed, (m, 6))
        phase.fill(IK_FIRST)
        active = self._all
        for k in range(IK_MAX_ITERATIONS + 1):
            for i in active:
                J_c[i] = kinematics[i](rows[i])
            status = newton_advance(R_t, p_t, self._R, self._p, J_c, cand, q, J, err, phase, IK_MAX_STEP,
                                    IK_TOLERANCE, IK_ROUND_OFF, k == IK_MAX_ITERATIONS, self._min_sigma, low)
            if status > 0:
                break
            if status < 0:
                raise np.linalg.LinAlgError("Singular matrix")
            active = [i for i in range(m) if phase[i] != IK_DONE]
        if status == 2:
            self._refuse(R_t, p_t, J, err, low)
        return q.reshape(6 * m).copy(), J.copy()

    def _refuse(self, R_t, p_t, J, err, low) -> None:
        for i in range(self.m):
            if not err[i] <= IK_TOLERANCE:
                raise ArmKinematicsError(str(unreached_pose(transform(R_t[i], p_t[i]), err[i], IK_MAX_ITERATIONS)), i)
            if low[i]:  # the cheap test says maybe: the singular value decides
                sigma = np.linalg.svd(J[i], compute_uv=False)[-1]
                if sigma < self._min_sigma[i]:
                    raise ArmKinematicsError(
                        str(singular_pose(transform(R_t[i], p_t[i]), sigma, self._min_sigma[i])), i)


def _build_workspace(arm: UrdfArm) -> _Workspace:
    """Parse the URDF, check the chain against ``tip_frame`` and ``joints``, lock the rest, place the base."""
    pin = _pinocchio()
    try:
        full = pin.buildModelFromXML(arm.urdf)
    except (RuntimeError, ValueError) as err:
        raise UrdfError(f"urdf: Pinocchio cannot parse it: {err}") from None
    if not full.existFrame(arm.tip_frame):
        frames = [f.name for f in full.frames if f.name != "universe"]
        raise UrdfError(f"tip_frame: {arm.tip_frame!r} is not a link or joint of the URDF; its frames are {frames}")
    parent = full.frames[full.getFrameId(arm.tip_frame)].parentJoint
    chain = [int(j) for j in full.supports[parent]][1:]  # joint ids from the root to the tip, universe dropped
    chain_names = [full.names[j] for j in chain]
    for name in arm.joints:
        if not full.existJointName(name):
            fixed = full.existFrame(name) and full.frames[full.getFrameId(name)].type == pin.FrameType.FIXED_JOINT
            why = "a fixed joint (name only moving joints)" if fixed else "not a joint of the URDF"
            raise UrdfError(f"joints: {name!r} is {why}; the chain from the root to {arm.tip_frame!r} has joints "
                            f"{chain_names}")
        if name not in chain_names:
            raise UrdfError(f"joints: {name!r} is not on the chain from the URDF root to tip_frame {arm.tip_frame!r}; "
                            f"that chain has joints {chain_names}")
    for j, name in zip(chain, chain_names):
        kind = full.joints[j].shortname()
        if kind not in _REVOLUTE:
            what = {"JointModelRUBX": "continuous", "JointModelRUBY": "continuous", "JointModelRUBZ": "continuous",
                    "JointModelRevoluteUnboundedUnaligned": "continuous"}.get(kind, kind)
            raise UrdfError(
                f"joints: {name!r} on the chain to {arm.tip_frame!r} is {what}, not revolute; the cooperative model "
                "needs revolute joints (declare it type=\"revolute\" with limits)"
            )
    if list(arm.joints) != chain_names:
        raise UrdfError(f"joints: {list(arm.joints)} must name every joint of the chain from the URDF root to "
                        f"{arm.tip_frame!r}, root first: {chain_names}")
    lock = [j for j in range(1, full.njoints) if j not in chain]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    base = pin.SE3(rotation_rpy(arm.base[3:]), np.asarray(arm.base[:3]))
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = base * model.jointPlacements[j]
    model.gravity = pin.Motion(np.zeros(6))
    data = model.createData()
    frame = model.getFrameId(arm.tip_frame)
    tip = data.oMf[frame]  # views into Pinocchio's data, valid for its lifetime
    return _Workspace(model, data, frame, np.zeros(3), None, tip.rotation, tip.translation, data.M, data.nle, data.g)


def _scaled(text: str, factor: float) -> str:
    return repr(float(text) * factor)


def scale_inertials(urdf: str, *, mass_scale: float = 1.0, inertia_scale: float = 1.0) -> str:
    """The URDF text with every link's ``<mass>`` × ``mass_scale`` and ``<inertia>`` × ``inertia_scale``.

    COM positions are unchanged (the planar arms' parameter error scales masses and
    inertias the same way). The text before the ``<robot>`` element (declaration, source
    comments) and the comments inside it are kept, a comment recording the factors is
    added, and numbers are written in full precision.
    """
    for name, value in (("mass_scale", mass_scale), ("inertia_scale", inertia_scale)):
        if not (np.isfinite(value) and value > 0):
            raise UrdfError(f"{name}: must be a positive factor, got {value}")
    start = re.search(r"<robot[\s>]", urdf)
    prolog = urdf[: start.start()] if start else ""
    root = ET.fromstring(urdf, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    note = ET.Comment(f" parameter error applied by coopmanip: every link's mass x {mass_scale!r}, "
                      f"inertia tensor x {inertia_scale!r} ")
    note.tail = "\n  "
    root.insert(0, note)
    for inertial in root.iter("inertial"):
        mass = inertial.find("mass")
        if mass is not None:
            mass.set("value", _scaled(mass.get("value"), mass_scale))
        inertia = inertial.find("inertia")
        if inertia is not None:
            for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                if inertia.get(key) is not None:
                    inertia.set(key, _scaled(inertia.get(key), inertia_scale))
    return prolog + ET.tostring(root, encoding="unicode") + "\n"


def arm_record(arm: UrdfArm) -> dict:
    """The arm as plain data, the ``model.json`` arm entry of SPEC §5."""
    return {
        "urdf": arm.urdf,
        "tip_frame": arm.tip_frame,
        "joints": list(arm.joints),
        "base": list(arm.base),
        "passive": list(arm.passive),
        "viscous_friction": list(arm.viscous),
        "coulomb_friction": list(arm.coulomb),
        "coulomb_velocity": arm.coulomb_velocity,
    }
