"""The spatial closed chain evaluated fast: the arms and the cooperative algebra compiled, Pinocchio the oracle.

:class:`SpatialChain` is a workspace for one spatial system whose arms are all
:class:`~coopmanip.model.urdf.UrdfArm` (six joints) and whose object is a
:class:`~coopmanip.model.objects.SpatialObject`. It gives the plant what
:func:`coopmanip.model.system.joint_state` and :func:`coopmanip.plant.constrained_dynamics`
give, with the same equations and results to round-off (tested against them):

* :meth:`SpatialChain.joints`: ``q`` by each arm's Newton inverse kinematics (in lockstep, the
  tips by the compiled kernels, :func:`~coopmanip.model.chain_step.solve_tips`; a refusal worded by
  the same iteration with Pinocchio, :class:`~coopmanip.model.urdf.TipSolver`) and
  ``q̇ = J_tip⁻¹ J_o ẋ_o`` (eq. 1) from the Jacobians the inverse kinematics ended with;
* :meth:`SpatialChain.evaluate`: the arm terms at ``(q, q̇)`` by the compiled rigid-body kernels
  (:func:`~coopmanip.model.chain_step.arm_evaluation`), kept in a :class:`ChainEvaluation`;
  :meth:`SpatialChain.evaluate_reference` the same by one ``computeAllTerms`` per arm
  (:meth:`~coopmanip.model.urdf.UrdfArm.write_dynamics`);
* :meth:`SpatialChain.reduced`: the chain as the controller uses it, each arm's ``M``, Christoffel ``C``,
  ``g``, ``J̇`` and ``J̇ q̇`` by the compiled rigid-body kernels
  (:func:`~coopmanip.model.chain_step.arm_controller_terms`), the reduced model (eq. 7) compiled
  (:func:`~coopmanip.model.chain_kernels.reduced_chain`);
* :meth:`SpatialChain.period`: every RK4 substep of one control period in one compiled call
  (:func:`~coopmanip.model.chain_step.plant_period`); :meth:`SpatialChain.stage` and
  :meth:`SpatialChain.stage_joints` the same stages one by one with Pinocchio per arm (the oracle);
* :meth:`SpatialChain.accelerations`: the constrained dynamics at an evaluation under a torque
  (:func:`coopmanip.model.chain_kernels.constrained_accelerations`), so that several torques
  at one state (the sensors' wrench under the held torque, then the new torque) share the
  arm terms.

Like Pinocchio's Data (and the arms' own workspaces), it is scratch space: one workspace
must not be used from two threads at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coopmanip.model.chain_kernels import (
    ArmBlocks,
    ArmEvaluation,
    ChainOutputs,
    GraspFrames,
    JointFriction,
    ObjectModel,
    ReducedBlocks,
    StageBase,
    constrained_accelerations,
    gather_dynamics,
    grasp_targets,
    joint_velocities,
    object_from_tip,
    object_wrenches,
    reduced_chain,
    rk4_stage,
)
from coopmanip.model.chain_step import (
    PERIOD_OK,
    arm_controller_terms,
    arm_evaluation,
    plant_model,
    plant_period,
    plant_work,
    solve_tips,
)
from coopmanip.model.interface import KinematicsError
from coopmanip.model.objects import PITCH_MARGIN, SpatialObject, check_pitch_margin, pitch_limit
from coopmanip.model.system import ReducedDynamics
from coopmanip.model.urdf import ArmKinematicsError, TipSolver, UrdfArm

__all__ = ["SpatialChain", "ChainEvaluation", "ChainAccelerations", "ReducedChain", "has_spatial_chain"]


def has_spatial_chain(system) -> bool:
    """Whether :class:`SpatialChain` models ``system``: a spatial object held by six-joint URDF arms."""
    return isinstance(system.obj, SpatialObject) and all(type(a) is UrdfArm and a.n == 6 for a in system.arms)


@dataclass(frozen=True)
class ChainEvaluation:
    """The chain at one state: joints, tip Jacobians and each arm's dynamic terms (stacked, arm 1 first)."""

    x_o: np.ndarray
    dx_o: np.ndarray
    q: np.ndarray  # (6m,)
    dq: np.ndarray
    J_tip: np.ndarray  # (m, 6, 6)
    M: np.ndarray  # (m, 6, 6)
    bias: np.ndarray  # (m, 6)  C_i q̇_i + g_i
    tip_acc: np.ndarray  # (m, 6)  J̇_tip,i q̇_i


@dataclass(frozen=True)
class ReducedChain:
    """The chain at one state as the controller uses it: per arm (stacked) and the reduced model."""

    x_o: np.ndarray
    dx_o: np.ndarray
    q: np.ndarray  # (6m,)
    dq: np.ndarray
    B: np.ndarray  # (m, 6, 6)  q̇_i = B_i ẋ_o
    Bdot_dx: np.ndarray  # (m, 6)  Ḃ_i ẋ_o
    M: np.ndarray  # (m, 6, 6)  each arm's M_i, C_i, g_i
    C: np.ndarray
    g: np.ndarray  # (m, 6)
    M_o: np.ndarray  # (6, 6) the object's
    bias_o: np.ndarray  # (6,) C_o ẋ_o + g_o
    W: np.ndarray  # (6, 6)
    D: np.ndarray  # (m, 6, 6)  G_i⁻¹ J_tip,i: the blocks of D = J_oq⁻¹ J_tip (eq. 13)
    dyn: ReducedDynamics  # M̄, C̄, ḡ (eq. 7)
    arms: ArmBlocks  # the arrays above as the compiled torques read them
    blocks: ReducedBlocks


@dataclass(frozen=True)
class ChainAccelerations:
    """The constrained dynamics at one evaluation under one torque (named result)."""

    ddx_o: np.ndarray
    ddq: np.ndarray
    h: np.ndarray  # (m, 6) wrench of end-effector i on the object at its grasp point, world axes
    tau_friction: np.ndarray
    B: np.ndarray  # (m, 6, 6)  q̇_i = B_i ẋ_o
    c: np.ndarray  # (m, 6)     q̈_i = B_i ẍ_o + c_i


class SpatialChain:
    """Workspace evaluating one spatial system's closed chain (module docstring)."""

    def __init__(self, system) -> None:
        if not has_spatial_chain(system):
            raise ValueError("SpatialChain: needs a SpatialObject held by six-joint UrdfArm arms")
        obj = system.obj
        self.system = system
        self.m = system.m
        self.arms = system.arms
        self.gravity = system.gravity
        self._gravity = np.array(system.gravity, dtype=float)
        self._r = np.ascontiguousarray(obj.grasp_positions)
        self.grasp_points = self._r  # r_i: the grasp points in the object frame (m × 3)
        self._Rg = np.ascontiguousarray(obj.grasp_rotations)
        self._mass = float(obj.mass)
        self._inertia = np.ascontiguousarray(obj.inertia_tensor)
        self._object = ObjectModel(r_body=self._r, mass=self._mass, inertia=self._inertia, gravity=self._gravity)
        self._grasps = GraspFrames(r_body=self._r, R_grasp=self._Rg)
        self._viscous = np.array([v for a in self.arms for v in a.viscous], dtype=float)
        self._coulomb = np.array([c for a in self.arms for c in a.coulomb], dtype=float)
        self._coulomb_velocity = np.array([a.coulomb_velocity for a in self.arms], dtype=float)
        self._friction = JointFriction(viscous=self._viscous, coulomb=self._coulomb,
                                       coulomb_velocity=self._coulomb_velocity)
        self._pitch_limit = pitch_limit(PITCH_MARGIN)
        self._solve = TipSolver(self.arms)
        self._home = np.array([v for a in self.arms for v in a.q_home], dtype=float)
        m = self.m
        self._cand = np.empty((m, 6))
        self._tip_acc = np.empty((m, 6))
        self._scratch = (np.empty(6 * m), np.empty((m, 6)), np.empty(6 * m), np.empty((m, 6, 6)), np.empty((m, 6)))
        self._R_t = np.empty((self.m, 3, 3))
        self._p_t = np.empty((self.m, 3))
        views = [a.dynamics_views() for a in self.arms]
        self._M_views = tuple(v[0] for v in views)
        self._nle_views = tuple(v[1] for v in views)
        self._dynamics = tuple(a.dynamics_function(self.gravity) for a in self.arms)
        self.n_q = system.n_q
        self._model = plant_model(system)  # the arms packed for the compiled rigid-body kernels
        self._work = plant_work(m)

    def joints(self, x_o, dx_o, q_seed):
        """``(q, q̇, J_tip)`` holding the object at ``(x_o, ẋ_o)``: Newton from ``q_seed`` (continuity).

        Raises :class:`KinematicsError` naming the arm (as :func:`~coopmanip.model.system.joint_state`).
        """
        if not abs(x_o[4]) <= self._pitch_limit:
            check_pitch_margin(x_o)
        R_t, p_t = self._R_t, self._p_t
        grasp_targets(x_o, self._r, self._Rg, R_t, p_t)
        w = self._work
        if solve_tips(self._model, w, R_t, p_t, np.ascontiguousarray(q_seed, dtype=float).reshape(6 * self.m)) == \
                PERIOD_OK:
            q, J_tip = w.q_ik.reshape(6 * self.m).copy(), w.J_ik.copy()
        else:  # the same iteration with Pinocchio per arm words the refusal
            try:
                q, J_tip = self._solve(R_t, p_t, q_seed)
            except ArmKinematicsError as err:
                raise KinematicsError(f"arm {err.arm + 1}: {err}") from None
        dq = np.empty(6 * self.m)
        if not joint_velocities(x_o, dx_o, self._r, J_tip, dq):
            raise np.linalg.LinAlgError("Singular matrix")
        return q, dq, J_tip

    def evaluate(self, x_o, dx_o, q, dq, J_tip=None) -> ChainEvaluation:
        """Each arm's ``M``, ``C q̇ + g`` and ``J̇ q̇`` at ``(q, q̇)`` (the compiled rigid-body kernels,
        :func:`~coopmanip.model.chain_step.arm_evaluation`), with the given tip Jacobians (the inverse
        kinematics') or, with ``J_tip=None``, those at ``q``."""
        m = self.m
        q, dq = np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(dq, dtype=float)
        M, bias, g, J, tip_acc = np.empty((m, 6, 6)), np.empty((m, 6)), np.empty((m, 6)), np.empty((m, 6, 6)), \
            np.empty((m, 6))
        arm_evaluation(self._model, self._work.arms, q, dq, M, bias, g, J, tip_acc)
        return ChainEvaluation(x_o, dx_o, q, dq, J if J_tip is None else J_tip, M, bias, tip_acc)

    def evaluate_reference(self, x_o, dx_o, q, dq, J_tip) -> ChainEvaluation:
        """:meth:`evaluate` by Pinocchio (``computeAllTerms`` per arm): the oracle of the compiled terms."""
        m = self.m
        M = np.empty((m, 6, 6))
        bias = np.empty((m, 6))
        tip_acc = np.empty((m, 6))
        for i, dynamics in enumerate(self._dynamics):
            tip_acc[i] = dynamics(q[6 * i: 6 * i + 6], dq[6 * i: 6 * i + 6])
        gather_dynamics(self._M_views, self._nle_views, M, bias)
        return ChainEvaluation(x_o, dx_o, q, dq, J_tip, M, bias, tip_acc)

    def evaluate_state(self, x_o, dx_o, q, dq) -> ChainEvaluation:
        """:meth:`evaluate` at joints already known, the tip Jacobians at ``q``."""
        return self.evaluate(np.asarray(x_o, float), np.asarray(dx_o, float), q, dq)

    def period(self, x_o, dx_o, q, dq, J_tip, tau, h: float):
        """The RK4 substeps of one control period in one compiled call (:func:`~coopmanip.model.chain_step.plant_period`):
        ``tau`` (2N + 1, 6m) the applied torque at the stage times, ``J_tip`` the tip Jacobians at ``q`` or
        ``None``. Returns ``(status, x_o, ẋ_o, q, q̇, J_tip)`` at the period's end (fresh arrays; the state is
        meaningful only where ``status`` is :data:`~coopmanip.model.chain_step.PERIOD_OK`)."""
        w = self._work
        w.q[:], w.dq[:] = q, dq
        if J_tip is not None:
            w.J[...] = J_tip
        status = plant_period(self._model, w, np.ascontiguousarray(x_o, dtype=float),
                              np.ascontiguousarray(dx_o, dtype=float), tau, float(h), J_tip is not None)
        return status, w.rk[0].copy(), w.rk[1].copy(), w.q.copy(), w.dq.copy(), w.J.copy()

    # -- RK4 stages of the plant (coopmanip.plant.Plant.step): x_k, v_k and the a_k in one array --

    def rk4_start(self, x_o, dx_o) -> np.ndarray:
        """The stage array of one RK4 step from ``(x_o, ẋ_o)`` (:func:`~coopmanip.model.chain_kernels.rk4_stage`)."""
        rk = np.empty((11, 6))
        rk[0], rk[1] = x_o, dx_o
        return rk

    def stage_joints(self, k: int, h: float, rk, x_b, q_b, B_b, c_b, s_b: float):
        """Stage ``k``'s object state into ``rk`` and its joints ``(q_k, q̇_k, J_tip)`` by inverse kinematics
        from the prediction ``q_b + B_b (x_k − x_b) + s_b c_b`` (:func:`~coopmanip.model.chain_kernels.rk4_stage`);
        ``None`` if the state is not finite."""
        cand = self._cand
        base = StageBase(x=x_b, q=q_b, B=B_b, c=c_b, s=float(s_b))
        if not rk4_stage(k, h, rk, base, self._grasps, cand, self._R_t, self._p_t):
            return None
        x_k = rk[6]
        if not abs(x_k[4]) <= self._pitch_limit:
            check_pitch_margin(x_k)
        try:
            q_k, J_tip = self._solve(self._R_t, self._p_t, cand)
        except ArmKinematicsError as err:
            raise KinematicsError(f"arm {err.arm + 1}: {err}") from None
        dq_k = np.empty(6 * self.m)
        if not joint_velocities(x_k, rk[7], self._r, J_tip, dq_k):
            raise np.linalg.LinAlgError("Singular matrix")
        return q_k, dq_k, J_tip

    def stage(self, k: int, h: float, rk, x_b, q_b, B_b, c_b, s_b: float, tau):
        """RK4 stage ``k`` (2, 3, 4) whole: its state into ``rk`` and its joints (:meth:`stage_joints`), its
        ``ẍ_o`` under the applied torque ``tau`` into ``rk[k + 1]``. Returns ``(q_k, B, c)``, ``B`` and ``c``
        (``q̇ = B ẋ_o``, ``q̈ = B ẍ_o + c`` at the stage) work arrays valid until the next call; ``None`` if
        the state is not finite."""
        joints = self.stage_joints(k, h, rk, x_b, q_b, B_b, c_b, s_b)
        if joints is None:
            return None
        q_k, dq_k, J_tip = joints
        tip_acc = self._tip_acc
        for i, dynamics in enumerate(self._dynamics):
            tip_acc[i] = dynamics(q_k[6 * i: 6 * i + 6], dq_k[6 * i: 6 * i + 6])
        s = self._scratch
        arms = ArmEvaluation(J_tip=J_tip, M=self._M_views, bias=self._nle_views, tip_acc=tip_acc)
        out = ChainOutputs(ddx_o=rk[k + 1], ddq=s[0], h=s[1], tau_f=s[2], B=s[3], c=s[4])
        if not constrained_accelerations(rk[6], rk[7], dq_k, arms, tau, self._friction, self._object, out):
            raise np.linalg.LinAlgError("Singular matrix")
        return q_k, s[3], s[4]

    def object_state(self, q, dq, *, arm: int = 0):
        """``(x_o, ẋ_o)`` from the joints of one arm (:func:`~coopmanip.model.system.object_state`)."""
        a = self.arms[arm]
        q, dq = np.asarray(q, dtype=float), np.asarray(dq, dtype=float)
        sl = slice(6 * arm, 6 * arm + 6)
        J = a.tip_kinematics(q[sl])
        R, p = a.tip_views()
        x_o, dx_o = np.empty(6), np.empty(6)
        if not object_from_tip(R, p, J, dq[sl], self._r[arm], self._Rg[arm], x_o, dx_o):
            raise np.linalg.LinAlgError("Singular matrix")
        return x_o, dx_o

    def reduced(self, x_o, dx_o, q_near=None) -> ReducedChain:
        """The chain at ``(x_o, ẋ_o)`` as the controller uses it (:class:`ReducedChain`): the joints by inverse
        kinematics from ``q_near`` (each arm's ``q_home`` when ``None``), each arm's ``M``, ``C``, ``g``, ``J̇``
        and ``J̇ q̇`` (the compiled kernels, :func:`~coopmanip.model.chain_step.arm_controller_terms`; the tip
        Jacobians the inverse kinematics ended with), the reduced model (eq. 7)
        (:func:`~coopmanip.model.chain_kernels.reduced_chain`)."""
        x_o, dx_o = np.asarray(x_o, dtype=float), np.asarray(dx_o, dtype=float)
        q, dq, J_tip = self.joints(x_o, dx_o, self._home if q_near is None else q_near)
        m = self.m
        M_arm, C_arm, g_arm, J_q, Jdot, tip_acc = (np.empty((m, 6, 6)), np.empty((m, 6, 6)), np.empty((m, 6)),
                                                  np.empty((m, 6, 6)), np.empty((m, 6, 6)), np.empty((m, 6)))
        arm_controller_terms(self._model, self._work.arms, q, dq, M_arm, C_arm, g_arm, J_q, Jdot, tip_acc)
        red = ReducedBlocks(B=np.empty((m, 6, 6)), Bdot_dx=np.empty((m, 6)), Mbar=np.empty((6, 6)),
                            Cbar=np.empty((6, 6)), gbar=np.empty(6), M_o=np.empty((6, 6)), bias_o=np.empty(6),
                            W=np.zeros((6, 6)), D=np.empty((m, 6, 6)))
        arms = ArmBlocks(J_tip=J_tip, Jdot_tip=Jdot, tip_acc=tip_acc, M=M_arm, C=C_arm, g=g_arm)
        if not reduced_chain(x_o, dx_o, self._object, arms, red):
            raise np.linalg.LinAlgError("Singular matrix")
        return ReducedChain(x_o, dx_o, q, dq, red.B, red.Bdot_dx, M_arm, C_arm, g_arm, red.M_o, red.bias_o, red.W,
                            red.D, ReducedDynamics(red.Mbar, red.Cbar, red.gbar), arms, red)

    def object_wrenches(self, x_o, h) -> np.ndarray:
        """``h_o = J_oqᵀ h`` (:func:`coopmanip.forces.object_wrenches`): the wrenches ``h`` (m × 6) at the COM."""
        h_o = np.empty(6 * self.m)
        object_wrenches(np.asarray(x_o, dtype=float), self._r, np.ascontiguousarray(h, dtype=float), h_o)
        return h_o

    def accelerations(self, ev: ChainEvaluation, tau) -> ChainAccelerations:
        """The constrained dynamics at ``ev`` under the applied joint torque ``tau`` (before friction)."""
        m = self.m
        ddx_o, ddq, h, tau_f = np.empty(6), np.empty(6 * m), np.empty((m, 6)), np.empty(6 * m)
        B, c = np.empty((m, 6, 6)), np.empty((m, 6))
        if not abs(ev.x_o[4]) <= self._pitch_limit:
            check_pitch_margin(ev.x_o)
        arms = ArmEvaluation(J_tip=ev.J_tip, M=ev.M, bias=ev.bias, tip_acc=ev.tip_acc)
        out = ChainOutputs(ddx_o=ddx_o, ddq=ddq, h=h, tau_f=tau_f, B=B, c=c)
        ok = constrained_accelerations(ev.x_o, ev.dx_o, ev.dq, arms, np.asarray(tau, dtype=float), self._friction,
                                       self._object, out)
        if not ok:
            raise np.linalg.LinAlgError("Singular matrix")
        return ChainAccelerations(ddx_o, ddq, h, tau_f, B, c)
