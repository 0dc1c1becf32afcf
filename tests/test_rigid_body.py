"""The compiled rigid-body kernels of one serial arm (:mod:`coopmanip.model.rigid_body`).

Oracles:

* Pinocchio (the project's rigid-body library, SPEC §5): ``forwardKinematics`` /
  ``updateFramePlacements``, ``getFrameJacobian(LOCAL_WORLD_ALIGNED)``, the frame's
  classical acceleration at q̈ = 0 (``getFrameClassicalAcceleration``, the definition of
  ``UrdfArm.terms``' ``J̇ q̇``), ``crba``, ``rnea``, ``computeGeneralizedGravity``, the Christoffel
  ``computeCoriolisMatrix`` and the frame Jacobian's time variation
  (``getFrameJacobianTimeVariation(LOCAL_WORLD_ALIGNED)``), for
  the bundled UR5e, the UR10 and the Franka Panda of ``example-robot-data``, a chain with
  prismatic and oblique joints, a fixed joint inside and rotor inertias (written here), and
  the UArm II as a planar URDF, each at seeded random states in the joint ranges;
* the analytic planar arm's closed forms (:mod:`coopmanip.model.arm`) for the UArm II;
* theory: M symmetric positive definite, Ṁ − 2C skew (with Pinocchio's C and with the compiled
  one), q̇ᵀ(Ṁ − 2C)q̇ = 0 from the compiled terms alone, τ = M q̈ + bias, C q̇ + g = bias,
  C's columns the polarisation ¼ [b(q̇ + e_j) − b(q̇ − e_j)] of the compiled RNEA, J̇ the
  derivative of the compiled J along q̇ (central differences) and J̇ q̇ the tip's classical
  acceleration.

Tolerance against Pinocchio and the closed forms: 1e-12 of the largest magnitude of the
quantity compared. Both sides are double-precision recursions over ≤ 7 bodies, whose
round-off is a few ε (1e-16) times the largest term summed; the kernels sum spatial
quantities about the world origin, which adds cancellation by at most (distance to the
origin / radius of gyration)² ≈ 1e2 for these arms; 1e-12 keeps a margin of ≥ 10 over
that, while any modelling error (a sign, a reference point, a missing term) is ≥ 1e-6.
"""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

pin = pytest.importorskip("pinocchio")

from coopmanip.model.chain_pack import ChainPackError, pack_arm, pack_chain  # noqa: E402
from coopmanip.model.rigid_body import (  # noqa: E402
    arm_terms,
    arm_terms_lanes,
    bias_torque,
    chain_work,
    controller_terms,
    controller_terms_lanes,
    coriolis_matrix,
    forward_kinematics,
    forward_kinematics_lanes,
    gravity_torque,
    inverse_dynamics,
    inverse_dynamics_lanes,
    mass_matrix,
    tip_acceleration_bias,
    tip_jacobian,
    tip_jacobian_derivative,
)
from coopmanip.model import arm as planar  # noqa: E402
from coopmanip.model.uarm2 import uarm2_arm, uarm2_urdf  # noqa: E402
from coopmanip.model.ur5e import ur5e_arm  # noqa: E402
from coopmanip.model.urdf import UrdfArm  # noqa: E402

RTOL = 1e-12  # module docstring
GRAVITY = np.array([0.7, -0.4, -9.81])  # every component non-zero: the planar arm's g(q) is not zero
STATES = 6  # random states per robot


def close(actual, expected, what: str, rtol: float = RTOL) -> None:
    """``|actual − expected| ≤ rtol · max |expected|`` entrywise."""
    expected = np.asarray(expected, dtype=float)
    scale = np.abs(expected).max()
    assert scale > 0, f"{what}: the reference is zero, the comparison would test nothing"
    np.testing.assert_allclose(actual, expected, rtol=0, atol=rtol * scale, err_msg=what)


# ---------------------------------------------------------------- the robots


def robot_data_urdf(suffix: str) -> str:
    """The path of a URDF shipped by the ``example-robot-data`` package (test extra)."""
    dist = importlib.metadata.distribution("example-robot-data")
    found = [f for f in dist.files or () if str(f).endswith(suffix)]
    assert found, f"example-robot-data ships no file ending in {suffix}"
    return str(dist.locate_file(found[0]))


#: A chain with every kind of joint the kernels take: an oblique revolute axis, a fixed joint
#: inside (merged by Pinocchio into the next placement and the body's inertia), an oblique
#: prismatic joint, an aligned revolute, off-diagonal inertia tensors, a tip frame off the axis.
MIXED_URDF = """<?xml version="1.0"?>
<robot name="mixed">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.05 0.02 0.2" rpy="0.1 0.2 0.3"/><mass value="2.5"/>
    <inertia ixx="0.03" ixy="0.002" ixz="-0.001" iyy="0.025" iyz="0.003" izz="0.012"/></inertial></link>
  <link name="l1b"><inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="0.7"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.004"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0 0.03 0.15" rpy="-0.2 0 0.4"/><mass value="1.8"/>
    <inertia ixx="0.02" ixy="-0.001" ixz="0.002" iyy="0.018" iyz="0" izz="0.006"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.12 -0.01 0.0" rpy="0 0.3 0"/><mass value="1.1"/>
    <inertia ixx="0.004" ixy="0.0005" ixz="0" iyy="0.009" iyz="-0.0004" izz="0.008"/></inertial></link>
  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.2 -0.1 0.5"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-2.5" upper="2.5" effort="100" velocity="3"/></joint>
  <joint name="fixed_in" type="fixed"><parent link="l1"/><child link="l1b"/>
    <origin xyz="0 0.1 0.35" rpy="0.3 0.1 -0.2"/></joint>
  <joint name="slide" type="prismatic"><parent link="l1b"/><child link="l2"/>
    <origin xyz="0.2 0 0.05" rpy="0 0.4 0"/><axis xyz="0 0.8 0.6"/>
    <limit lower="-0.3" upper="0.4" effort="100" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="3"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="l3"/><child link="tool"/>
    <origin xyz="0.25 0.05 -0.03" rpy="0.5 -0.3 1.2"/></joint>
</robot>
"""

UARM_JOINTS = ("joint1", "joint2", "joint3")
UARM_BASE = (0.45, 0.1, 0.0, 0.0, 0.0, 0.3)  # a planar base pose (x, y, yaw) off the origin


def _from_arm(arm: UrdfArm):
    """A copy of the arm's Pinocchio model (the oracle's own), its tip frame and the packed chain."""
    return pin.Model(arm._ws.model), arm._ws.frame, pack_arm(arm)


def _robot(name: str):
    if name == "ur5e":
        return _from_arm(ur5e_arm(base=(0.3, -0.2, 0.1, 0.2, -0.1, 1.0)))
    if name == "ur10":
        joints = tuple(f"{j}_joint" for j in ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2",
                                               "wrist_3"))
        return _from_arm(UrdfArm.from_file(robot_data_urdf("ur_description/urdf/ur10_robot.urdf"), "tool0", joints,
                                           base=(1.1, 0.0, 0.0, 0.0, 0.0, np.pi)))
    if name == "panda":  # the fingers are locked by UrdfArm (off the chain to the TCP) and merged into the hand
        joints = tuple(f"panda_joint{k}" for k in range(1, 8))
        return _from_arm(UrdfArm.from_file(robot_data_urdf("panda_description/urdf/panda.urdf"), "panda_hand_tcp",
                                           joints, base=(0.2, 0.5, 0.0, 0.0, 0.0, -0.7)))
    if name == "mixed":  # plain Pinocchio (UrdfArm takes revolute joints only), with rotor inertias
        model = pin.buildModelFromXML(MIXED_URDF)
        model.armature = np.array([0.05, 0.3, 0.02])
        frame = model.getFrameId("tool")
        return model, frame, pack_chain(model, "tool")
    if name == "uarm2":
        return _from_arm(UrdfArm(uarm2_urdf(), "tip", UARM_JOINTS, base=UARM_BASE))
    raise KeyError(name)


ROBOTS = ("ur5e", "ur10", "panda", "mixed", "uarm2")
_CACHE: dict = {}


def cached_robot(name: str):
    """``(model, tip frame id, packed chain)`` of a robot, built once per session."""
    if name not in _CACHE:
        _CACHE[name] = _robot(name)
    return _CACHE[name]


@pytest.fixture(params=ROBOTS)
def robot(request):
    return cached_robot(request.param)


def random_states(model, seed: int = 0, count: int = STATES):
    """``(q, q̇, q̈)`` seeded: q uniform in the joint ranges, q̇ uniform in ±2, q̈ in ±5 (SI)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(model.lowerPositionLimit, -np.pi), np.minimum(model.upperPositionLimit, np.pi)
    for _ in range(count):
        yield rng.uniform(lo, hi), rng.uniform(-2, 2, model.nv), rng.uniform(-5, 5, model.nv)


def pinocchio_data(model):
    model.gravity = pin.Motion(np.concatenate([GRAVITY, np.zeros(3)]))
    return model.createData()


# ---------------------------------------------------------------- against Pinocchio


def test_forward_kinematics_places_every_joint_and_the_tip(robot):
    model, frame, chain = robot
    data, work = pinocchio_data(model), chain_work(model.nv)
    for q, _, _ in random_states(model):
        forward_kinematics(chain, q, work)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        for i in range(model.nv):
            close(work.R[i], data.oMi[i + 1].rotation, f"R of joint {i}")
            close(work.p[i], data.oMi[i + 1].translation, f"p of joint {i}")
        close(work.tip_R, data.oMf[frame].rotation, "tip R")
        close(work.tip_p, data.oMf[frame].translation, "tip p")


def test_tip_jacobian_is_pinocchios_local_world_aligned(robot):
    model, frame, chain = robot
    data, work = pinocchio_data(model), chain_work(model.nv)
    J = np.zeros((6, model.nv))
    for q, _, _ in random_states(model, 1):
        tip_jacobian(chain, q, work, J)
        close(J, pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED), "J")


def test_tip_acceleration_bias_is_the_classical_acceleration(robot):
    """``J̇ q̇`` = the tip origin's classical acceleration at q̈ = 0 (gravity excluded), and = ``J̇ · q̇``
    from Pinocchio's Jacobian time variation."""
    model, frame, chain = robot
    data, work = pinocchio_data(model), chain_work(model.nv)
    out = np.zeros(6)
    for q, dq, _ in random_states(model, 2):
        tip_acceleration_bias(chain, q, dq, work, out)
        pin.forwardKinematics(model, data, q, dq, np.zeros(model.nv))
        expected = pin.getFrameClassicalAcceleration(model, data, frame, pin.LOCAL_WORLD_ALIGNED).vector
        close(out, expected, "J̇q̇")
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)
        Jdot = pin.getFrameJacobianTimeVariation(model, data, frame, pin.LOCAL_WORLD_ALIGNED)
        close(out, Jdot @ dq, "J̇ q̇ from J̇")


def test_tip_acceleration_bias_is_the_projects_definition():
    """The same ``J̇ q̇`` as :meth:`UrdfArm.terms` (computeAllTerms, then the frame's classical acceleration)."""
    arm = ur5e_arm(base=(0.3, -0.2, 0.1, 0.2, -0.1, 1.0))
    chain, work, out = pack_arm(arm), chain_work(6), np.zeros(6)
    for q, dq, _ in random_states(arm._ws.model, 3):
        tip_acceleration_bias(chain, q, dq, work, out)
        close(out, arm.terms(q, dq, tuple(GRAVITY)).Jdot_qdot, "J̇q̇")


def test_mass_matrix_is_crba(robot):
    model, frame, chain = robot
    data, work = pinocchio_data(model), chain_work(model.nv)
    M = np.zeros((model.nv, model.nv))
    for q, _, _ in random_states(model, 4):
        mass_matrix(chain, q, work, M)
        upper = pin.crba(model, data, q)  # the upper triangle is Pinocchio's result
        close(M, np.triu(upper) + np.triu(upper, 1).T, "M")


def test_bias_and_gravity_are_rnea(robot):
    model, frame, chain = robot
    data, work = pinocchio_data(model), chain_work(model.nv)
    bias, g = np.zeros(model.nv), np.zeros(model.nv)
    zero = np.zeros(model.nv)
    for q, dq, _ in random_states(model, 5):
        bias_torque(chain, q, dq, GRAVITY, work, bias)
        gravity_torque(chain, q, GRAVITY, work, g)
        close(bias, pin.rnea(model, data, q, dq, zero), "C q̇ + g")
        close(g, pin.computeGeneralizedGravity(model, data, q), "g")
        close(g, pin.rnea(model, data, q, zero, zero), "g (RNEA at rest)")


def test_inverse_dynamics_is_rnea(robot):
    model, frame, chain = robot
    data, work = pinocchio_data(model), chain_work(model.nv)
    tau = np.zeros(model.nv)
    for q, dq, ddq in random_states(model, 6):
        inverse_dynamics(chain, q, dq, ddq, GRAVITY, work, tau)
        close(tau, pin.rnea(model, data, q, dq, ddq), "τ")


def test_arm_terms_and_lanes_give_the_single_functions_bits(robot):
    """One evaluation (:func:`arm_terms`) and a batch (``*_lanes``) give exactly the single calls' values."""
    model, frame, chain = robot
    n, work = model.nv, chain_work(model.nv)
    states = list(random_states(model, 7, 4))
    Q, DQ, DDQ = (np.array([s[k] for s in states]) for k in range(3))
    B = len(states)
    lanes = dict(M=np.zeros((B, n, n)), bias=np.zeros((B, n)), g=np.zeros((B, n)), J=np.zeros((B, 6, n)),
                 Jdot_qdot=np.zeros((B, 6)))
    arm_terms_lanes(chain, Q, DQ, GRAVITY, work, lanes["M"], lanes["bias"], lanes["g"], lanes["J"],
                    lanes["Jdot_qdot"])
    tau_lanes = np.zeros((B, n))
    inverse_dynamics_lanes(chain, Q, DQ, DDQ, GRAVITY, work, tau_lanes)
    R, p, tip_R, tip_p = np.zeros((B, n, 3, 3)), np.zeros((B, n, 3)), np.zeros((B, 3, 3)), np.zeros((B, 3))
    forward_kinematics_lanes(chain, Q, work, R, p, tip_R, tip_p)
    for b in range(B):
        single = dict(M=np.zeros((n, n)), bias=np.zeros(n), g=np.zeros(n), J=np.zeros((6, n)), Jdot_qdot=np.zeros(6))
        arm_terms(chain, Q[b], DQ[b], GRAVITY, work, single["M"], single["bias"], single["g"], single["J"],
                  single["Jdot_qdot"])
        alone = dict(M=np.zeros((n, n)), bias=np.zeros(n), g=np.zeros(n), J=np.zeros((6, n)), Jdot_qdot=np.zeros(6))
        mass_matrix(chain, Q[b], work, alone["M"])
        bias_torque(chain, Q[b], DQ[b], GRAVITY, work, alone["bias"])
        gravity_torque(chain, Q[b], GRAVITY, work, alone["g"])
        tip_jacobian(chain, Q[b], work, alone["J"])
        tip_acceleration_bias(chain, Q[b], DQ[b], work, alone["Jdot_qdot"])
        for name in single:
            np.testing.assert_array_equal(lanes[name][b], single[name], err_msg=name)
            np.testing.assert_array_equal(single[name], alone[name], err_msg=name)
        tau = np.zeros(n)
        inverse_dynamics(chain, Q[b], DQ[b], DDQ[b], GRAVITY, work, tau)
        np.testing.assert_array_equal(tau_lanes[b], tau)
        forward_kinematics(chain, Q[b], work)
        for got, want in ((R[b], work.R), (p[b], work.p), (tip_R[b], work.tip_R), (tip_p[b], work.tip_p)):
            np.testing.assert_array_equal(got, want)


def test_coriolis_matrix_is_pinocchios_christoffel_c(robot):
    """``C`` against ``computeCoriolisMatrix``; and, from the compiled RNEA alone, ``C q̇ + g = bias`` and each
    column the polarisation ``¼ [b(q̇ + e_j) − b(q̇ − e_j)]`` of ``b(v) = C(q, v) v`` (the RNEA at q̈ = 0 without
    gravity), the identity the kernel's docstring states (its round-off is that of the b(q̇ ± e_j) subtracted)."""
    model, frame, chain = robot
    data, work = pinocchio_data(model), chain_work(model.nv)
    n = model.nv
    C, bias, g, b_plus, b_minus = np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    for q, dq, _ in random_states(model, 10):
        coriolis_matrix(chain, q, dq, work, C)
        close(C, pin.computeCoriolisMatrix(model, data, q, dq), "C")
        bias_torque(chain, q, dq, GRAVITY, work, bias)
        gravity_torque(chain, q, GRAVITY, work, g)
        close(C @ dq + g, bias, "C q̇ + g")
        for j in range(n):
            e = np.eye(n)[j]
            bias_torque(chain, q, dq + e, np.zeros(3), work, b_plus)
            bias_torque(chain, q, dq - e, np.zeros(3), work, b_minus)
            scale = max(np.abs(b_plus).max(), np.abs(b_minus).max())
            np.testing.assert_allclose(C[:, j], (b_plus - b_minus) / 4, rtol=0, atol=RTOL * scale,
                                       err_msg=f"C e_{j}")


def test_tip_jacobian_derivative_is_pinocchios_time_variation(robot):
    """``J̇`` against ``getFrameJacobianTimeVariation(LOCAL_WORLD_ALIGNED)``; ``J̇ q̇`` the classical acceleration
    (:func:`tip_acceleration_bias`); and ``J̇`` the derivative of the compiled ``J`` along q̇ (central differences,
    step 1e-6: truncation ≈ 1e-12 and round-off ≈ 1e-10 of |J|'s scale, tolerance 1e-8 of |J̇|'s)."""
    model, frame, chain = robot
    data, work = pinocchio_data(model), chain_work(model.nv)
    n, eps = model.nv, 1e-6
    Jdot, plus, minus, acc = np.zeros((6, n)), np.zeros((6, n)), np.zeros((6, n)), np.zeros(6)
    for q, dq, _ in random_states(model, 11):
        tip_jacobian_derivative(chain, q, dq, work, Jdot)
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)
        pin.updateFramePlacements(model, data)
        close(Jdot, pin.getFrameJacobianTimeVariation(model, data, frame, pin.LOCAL_WORLD_ALIGNED), "J̇")
        tip_acceleration_bias(chain, q, dq, work, acc)
        close(Jdot @ dq, acc, "J̇ q̇")
        tip_jacobian(chain, q + eps * dq, work, plus)
        tip_jacobian(chain, q - eps * dq, work, minus)
        close(Jdot, (plus - minus) / (2 * eps), "J̇ against d/dt J", rtol=1e-8)


def test_controller_terms_and_lanes_give_the_single_functions_bits(robot):
    """:func:`controller_terms` (one pass) and its batch give exactly the single kernels' values."""
    model, frame, chain = robot
    n, work = model.nv, chain_work(model.nv)
    states = list(random_states(model, 12, 4))
    Q, DQ = np.array([s[0] for s in states]), np.array([s[1] for s in states])
    B = len(states)
    shapes = dict(M=(n, n), C=(n, n), g=(n,), J=(6, n), Jdot=(6, n), tip_acc=(6,))
    lanes = {k: np.zeros((B, *v)) for k, v in shapes.items()}
    controller_terms_lanes(chain, Q, DQ, GRAVITY, work, *lanes.values())
    for b in range(B):
        single = {k: np.zeros(v) for k, v in shapes.items()}
        controller_terms(chain, Q[b], DQ[b], GRAVITY, work, *single.values())
        alone = {k: np.zeros(v) for k, v in shapes.items()}
        mass_matrix(chain, Q[b], work, alone["M"])
        coriolis_matrix(chain, Q[b], DQ[b], work, alone["C"])
        gravity_torque(chain, Q[b], GRAVITY, work, alone["g"])
        tip_jacobian(chain, Q[b], work, alone["J"])
        tip_jacobian_derivative(chain, Q[b], DQ[b], work, alone["Jdot"])
        tip_acceleration_bias(chain, Q[b], DQ[b], work, alone["tip_acc"])
        for name in shapes:
            np.testing.assert_array_equal(lanes[name][b], single[name], err_msg=name)
            np.testing.assert_array_equal(single[name], alone[name], err_msg=name)


# ---------------------------------------------------------------- the planar arm's closed forms


def test_uarm2_urdf_chain_has_the_analytic_arms_closed_forms():
    """The UArm II URDF, packed, against :mod:`coopmanip.model.arm` (an independent formulation): the
    tip pose, the planar rows (x, y, yaw) of J and J̇q̇, M, C q̇ + g and g under in-plane gravity."""
    chain = pack_arm(UrdfArm(uarm2_urdf(), "tip", UARM_JOINTS, base=UARM_BASE))
    analytic = uarm2_arm((UARM_BASE[0], UARM_BASE[1], UARM_BASE[5]))
    work, rows = chain_work(3), [0, 1, 5]
    M, bias, g, J, Jdq = np.zeros((3, 3)), np.zeros(3), np.zeros(3), np.zeros((6, 3)), np.zeros(6)
    rng = np.random.default_rng(8)
    for _ in range(STATES):
        q, dq = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-2, 2, 3)
        arm_terms(chain, q, dq, GRAVITY, work, M, bias, g, J, Jdq)
        pose = planar.tip_pose(analytic, q)
        close(work.tip_p[:2], pose[:2], "tip position")
        close(work.tip_R[:2, :2], [[np.cos(pose[2]), -np.sin(pose[2])], [np.sin(pose[2]), np.cos(pose[2])]],
              "tip rotation")
        close(J[rows], planar.tip_jacobian(analytic, q), "J")
        close(Jdq[rows], planar.tip_jdot_qdot(analytic, q, dq), "J̇q̇")
        close(M, planar.mass_matrix(analytic, q), "M")
        g_plane = planar.gravity_vector(analytic, q, GRAVITY[:2])
        close(g, g_plane, "g")
        close(bias, planar.coriolis_matrix(analytic, q, dq) @ dq + g_plane, "C q̇ + g")
        np.testing.assert_allclose(J[2:5], 0.0, atol=1e-15)  # no motion out of the plane


# ---------------------------------------------------------------- theory


def _fd_mass_matrix_rate(chain, work, q, dq, eps=1e-6):
    """Ṁ = (∂M/∂q) q̇ by central differences of the compiled M along the unit direction of q̇, times ‖q̇‖ (Ṁ is
    linear in q̇; a step of ε along u, not ε q̇, keeps the accuracy at any speed: a step below q's ulp would
    give 0). Truncation ε² ≈ 1e-12, round-off ≈ 1e-10, both of |M| ‖q̇‖."""
    n = q.shape[0]
    speed = np.linalg.norm(dq)
    if speed == 0:
        return np.zeros((n, n))
    u = dq / speed
    plus, minus = np.zeros((n, n)), np.zeros((n, n))
    mass_matrix(chain, q + eps * u, work, plus)
    mass_matrix(chain, q - eps * u, work, minus)
    return (plus - minus) * (speed / (2 * eps))


def test_mass_matrix_is_symmetric_positive_definite_and_mdot_minus_2c_is_skew(robot):
    """With Pinocchio's Christoffel C (computeCoriolisMatrix), and with the compiled one, and Ṁ by central
    differences of the compiled M: ``Ṁ − 2C`` skew to the FD accuracy (1e-7 of |Ṁ|'s scale)."""
    model, frame, chain = robot
    data, work = pinocchio_data(model), chain_work(model.nv)
    M = np.zeros((model.nv, model.nv))
    for q, dq, _ in random_states(model, 9):
        mass_matrix(chain, q, work, M)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0
        C_compiled = np.zeros((model.nv, model.nv))
        coriolis_matrix(chain, q, dq, work, C_compiled)
        for C in (pin.computeCoriolisMatrix(model, data, q, dq), C_compiled):
            N = _fd_mass_matrix_rate(chain, work, q, dq) - 2 * C
            scale = np.abs(2 * C).max()
            np.testing.assert_allclose(N + N.T, 0.0, atol=1e-7 * scale)


def _check_theory(chain, q, dq, ddq, gravity):
    """M SPD, τ = M q̈ + bias, the power identity q̇ᵀ Ṁ q̇ = 2 q̇ᵀ (bias − g) (that is q̇ᵀ(Ṁ − 2C)q̇ = 0), and of
    :func:`controller_terms`: C q̇ + g = bias, Ṁ − 2C skew, J̇ q̇ the classical acceleration (the same M, g, J),
    from the compiled terms alone."""
    n = q.shape[0]
    work = chain_work(n)
    M, bias, g, J, Jdq, tau = np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros((6, n)), np.zeros(6), np.zeros(n)
    arm_terms(chain, q, dq, gravity, work, M, bias, g, J, Jdq)
    inverse_dynamics(chain, q, dq, ddq, gravity, work, tau)
    assert np.linalg.eigvalsh(M).min() > 0
    expected = M @ ddq + bias
    # round-off relative to the largest terms summed: the inertial M q̈ and the velocity products in bias
    scale = np.abs(M).max() * np.abs(ddq).max() + np.abs(bias).max()
    np.testing.assert_allclose(tau, expected, rtol=0, atol=RTOL * scale)
    # both sides scale as |M| ‖q̇‖³; the FD Ṁ is accurate to ≈ 1e-10 of that (_fd_mass_matrix_rate); bias − g
    # carries the round-off of bias and g (RTOL of their scale), which dominates at very low speeds
    speed = np.linalg.norm(dq)
    power = dq @ _fd_mass_matrix_rate(chain, work, q, dq) @ dq
    coriolis = 2 * dq @ (bias - g)
    assert abs(power - coriolis) <= (1e-7 * np.abs(M).max() * speed ** 3
                                     + 2 * RTOL * speed * (np.abs(bias).max() + np.abs(g).max()))
    terms = dict(M=np.zeros((n, n)), C=np.zeros((n, n)), g=np.zeros(n), J=np.zeros((6, n)), Jdot=np.zeros((6, n)),
                 tip_acc=np.zeros(6))
    controller_terms(chain, q, dq, gravity, work, *terms.values())
    for name, want in (("M", M), ("g", g), ("J", J), ("tip_acc", Jdq)):
        np.testing.assert_array_equal(terms[name], want, err_msg=name)
    C = terms["C"]
    # C q̇ is the velocity part of bias: round-off relative to the larger of the two
    np.testing.assert_allclose(C @ dq + g, bias, rtol=0, atol=RTOL * (np.abs(C).max() * speed + np.abs(bias).max()))
    # Ṁ = C + Cᵀ (Ṁ − 2C skew): both sides scale as |M| ‖q̇‖, the FD Ṁ accurate to ≈ 1e-10 of that
    skew = _fd_mass_matrix_rate(chain, work, q, dq) - C - C.T
    assert np.abs(skew).max() <= 1e-7 * np.abs(M).max() * speed
    np.testing.assert_allclose(terms["Jdot"] @ dq, Jdq, rtol=0,
                               atol=RTOL * (np.abs(terms["Jdot"]).max() * speed + np.abs(Jdq).max()))


_angles = st.floats(-10.0, 10.0, allow_nan=False)
_rates = st.floats(-20.0, 20.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(q=st.lists(_angles, min_size=6, max_size=6), dq=st.lists(_rates, min_size=6, max_size=6),
       ddq=st.lists(_rates, min_size=6, max_size=6), g=st.lists(st.floats(-20, 20), min_size=3, max_size=3))
def test_theory_holds_at_any_ur5e_state(q, dq, ddq, g):
    chain = cached_robot("ur5e")[2]
    _check_theory(chain, np.array(q), np.array(dq), np.array(ddq), np.array(g))


@settings(max_examples=40, deadline=None)
@given(q=st.tuples(_angles, st.floats(-0.3, 0.4), _angles), dq=st.lists(_rates, min_size=3, max_size=3),
       ddq=st.lists(_rates, min_size=3, max_size=3), g=st.lists(st.floats(-20, 20), min_size=3, max_size=3))
@example(q=(0.0, 0.0, 0.0), dq=[0.0, 8.826746349809416e-42, 0.0], ddq=[0.0, 0.0, 0.0], g=[0.0, 0.0, 2.0625])
def test_theory_holds_at_any_state_of_the_mixed_chain(q, dq, ddq, g):
    chain = cached_robot("mixed")[2]
    _check_theory(chain, np.array(q), np.array(dq), np.array(ddq), np.array(g))


# ---------------------------------------------------------------- what the packing refuses


def test_pack_refuses_a_branched_model_naming_the_branches():
    model = pin.buildModelFromUrdf(robot_data_urdf("panda_description/urdf/panda.urdf"))  # fingers not locked
    with pytest.raises(ChainPackError, match=r"panda_finger_joint2.*branch off the serial chain"):
        pack_chain(model, "panda_hand_tcp")


def test_pack_refuses_a_continuous_joint_and_a_tip_before_the_last_joint():
    continuous = MIXED_URDF.replace('name="j3" type="revolute"', 'name="j3" type="continuous"')
    with pytest.raises(ChainPackError, match="nq = 4, nv = 3"):
        pack_chain(pin.buildModelFromXML(continuous), "tool")
    with pytest.raises(ChainPackError, match=r"tip_frame: 'l2' is fixed to joint 'slide'.*last joint 'j3'"):
        pack_chain(pin.buildModelFromXML(MIXED_URDF), "l2")
    with pytest.raises(ChainPackError, match="tip_frame: 'nowhere' is not a frame"):
        pack_chain(pin.buildModelFromXML(MIXED_URDF), "nowhere")
