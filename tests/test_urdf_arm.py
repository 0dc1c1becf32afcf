"""URDF arms through Pinocchio (SPEC §5): the arm interface against independent oracles.

* The bundled UR5e URDF against Universal Robots' DH table (an independent DH product) and
  its published masses and centres of mass.
* Pinocchio's tip Jacobian, J̇, J̇q̇ against finite differences (FD) of its own forward
  kinematics; M, C, g against Lagrange's equations (FD of the kinetic and potential energy).
* The UArm II written as a planar URDF (SPEC §1 table) against the analytic planar model:
  same M, C, g, J, the same chain terms and the same closed-loop run, to round-off.

FD: central, step 1e-6 (truncation ≈ 1e-12, round-off ≈ 1e-10 of O(1) values): tolerance 1e-8.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw  # noqa: E402
from coopmanip.controllers.laws import GameTheoryLaw  # noqa: E402
from coopmanip.model.interface import KinematicsError, PlanarProjection  # noqa: E402
from coopmanip.model.objects import SpatialObject, rotation_rpy, transform  # noqa: E402
from coopmanip.model.system import CooperativeSystem, SystemError_, chain_terms, joint_state  # noqa: E402
from coopmanip.model.uarm2 import uarm2_system, uarm2_urdf  # noqa: E402
from coopmanip.model.ur5e import UR5E_HOME, UR5E_JOINTS, ur5e_arm  # noqa: E402
from coopmanip.model.urdf import UrdfArm, UrdfError, arm_record, scale_inertials  # noqa: E402
from coopmanip.plant import Plant, constrained_dynamics  # noqa: E402
from coopmanip.presets import paper_disturbance, paper_task  # noqa: E402
from coopmanip.robots import bundled_urdf  # noqa: E402
from coopmanip.simulation import simulate  # noqa: E402
from coopmanip.synthesis.game import solve_game_theory  # noqa: E402

EPS = 1e-6
TOL = 1e-8
UARM_JOINTS = ("joint1", "joint2", "joint3")

#: Universal Robots, "DH Parameters for calculations of kinematics and dynamics", UR5e table.
UR5E_D = (0.1625, 0, 0, 0.1333, 0.0997, 0.0996)
UR5E_A = (0, -0.425, -0.3922, 0, 0, 0)
UR5E_ALPHA = (np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0)
UR5E_MASS = (3.761, 8.058, 2.846, 1.37, 1.3, 0.365)
UR5E_COM = ((0, -0.02561, 0.00193), (0.2125, 0, 0.11336), (0.15, 0.0, 0.0265), (0, -0.0018, 0.01634),
            (0, 0.0018, 0.01634), (0, 0, -0.001159))
BASE = (0.3, -0.2, 0.1, 0.2, -0.1, 0.7)  # an arbitrary base pose, so that world ≠ root axes


def dh_transform(d, a, alpha, theta):
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])


def dh_forward(q):
    T = np.eye(4)
    for i in range(6):
        T = T @ dh_transform(UR5E_D[i], UR5E_A[i], UR5E_ALPHA[i], q[i])
    return T


def unskew(S):
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def fd(f, x, dx, eps=EPS):
    x, dx = np.asarray(x, float), np.asarray(dx, float)
    return (np.asarray(f(x + eps * dx)) - np.asarray(f(x - eps * dx))) / (2 * eps)


def joint_states(n=3, seed=0, spread=1.0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield np.asarray(UR5E_HOME) + spread * rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6)


@pytest.fixture(scope="module")
def ur5e():
    return ur5e_arm(BASE, viscous=(0.1,) * 6, coulomb=(0.2,) * 6)


# ---------------------------------------------------------------- the bundled UR5e


def test_ur5e_urdf_reproduces_the_published_dh_kinematics():
    """tool0 = the DH product of UR's table, at q = 0 and at random q (round-off: 1e-14 m, rad)."""
    arm = ur5e_arm()
    rng = np.random.default_rng(1)
    for q in [np.zeros(6), *rng.uniform(-np.pi, np.pi, (4, 6))]:
        np.testing.assert_allclose(arm.tip_pose(q), dh_forward(q), atol=1e-14)


def test_ur5e_urdf_carries_the_published_masses_and_centres_of_mass():
    """Each link's mass and its COM in DH frame i (UR's table), read back from Pinocchio's model."""
    model = pin.buildModelFromXML(bundled_urdf("ur5e"))
    for i in range(6):
        inertia = model.inertias[i + 1]  # joint i + 1 carries link i + 1
        assert inertia.mass == UR5E_MASS[i]
        # link frame L_i = DH frame i−1 · Rz(q_i); DH frame i = L_i · Tz(d_i) Tx(a_i) Rx(α_i)
        C = dh_transform(UR5E_D[i], UR5E_A[i], UR5E_ALPHA[i], 0.0)
        com_dh = np.linalg.solve(C, np.append(inertia.lever, 1.0))[:3]
        np.testing.assert_allclose(com_dh, UR5E_COM[i], atol=1e-15)
        assert np.linalg.eigvalsh(inertia.inertia).min() > 0


# ---------------------------------------------------------------- kinematics and dynamics vs FD


def test_tip_jacobian_is_the_derivative_of_the_tip_pose(ur5e):
    """J q̇ = (v, ω) of tool0, world axes (LOCAL_WORLD_ALIGNED), by FD of the tip transform."""
    for q, dq in joint_states():
        Tdot = fd(ur5e.tip_pose, q, dq)
        T = ur5e.tip_pose(q)
        twist = np.concatenate([Tdot[:3, 3], unskew(Tdot[:3, :3] @ T[:3, :3].T)])
        np.testing.assert_allclose(ur5e.tip_jacobian(q) @ dq, twist, atol=TOL)
        np.testing.assert_allclose(ur5e.terms(q, dq, (0, 0, -9.81)).J, ur5e.tip_jacobian(q), atol=1e-15)


def test_jacobian_derivative_and_jdot_qdot(ur5e):
    """J̇ = d/dt J(q + t q̇) by FD, and J̇q̇ (classical tip acceleration at q̈ = 0) = J̇ q̇."""
    for q, dq in joint_states():
        t = ur5e.terms(q, dq, (0, 0, -9.81))
        np.testing.assert_allclose(t.Jdot, fd(ur5e.tip_jacobian, q, dq), atol=TOL)
        np.testing.assert_allclose(t.Jdot_qdot, t.Jdot @ dq, atol=1e-13)


def test_mass_matrix_and_christoffel_coriolis(ur5e):
    """M symmetric positive definite; Ṁ − 2C skew (Ṁ by FD); C q̇ = Ṁ q̇ − ∂T/∂q (Lagrange, FD)."""
    g = (0.0, 0.0, -9.81)
    for q, dq in joint_states():
        t = ur5e.terms(q, dq, g)
        np.testing.assert_allclose(t.M, t.M.T, atol=0)
        assert np.linalg.eigvalsh(t.M).min() > 0
        Mdot = fd(lambda y: ur5e.terms(y, dq, g).M, q, dq)
        S = Mdot - 2 * t.C
        np.testing.assert_allclose(S, -S.T, atol=TOL)
        dTdq = np.array([fd(lambda y: ur5e.kinetic_energy(y, dq), q, e) for e in np.eye(6)])
        np.testing.assert_allclose(t.C @ dq, Mdot @ dq - dTdq, atol=TOL)
        assert ur5e.kinetic_energy(q, dq) == pytest.approx(0.5 * dq @ t.M @ dq, rel=1e-14)


def test_gravity_is_the_gradient_of_the_potential(ur5e):
    """g(q) = ∂V/∂q, V = −Σ m_k gᵀ c_k, for a gravity not along z (the base is tilted)."""
    g = np.array([0.5, -0.3, -9.81])
    for q, dq in joint_states():
        grad = np.array([fd(lambda y: ur5e.potential_energy(y, g), q, e) for e in np.eye(6)])
        np.testing.assert_allclose(ur5e.terms(q, dq, g).g, grad, atol=TOL)


def test_base_pose_places_the_arm_in_the_world():
    """Tip transform = T_base · (tip of the arm at the origin); J rotated by R_base; world gravity."""
    placed, origin = ur5e_arm(BASE), ur5e_arm()
    T_b = transform(rotation_rpy(BASE[3:]), BASE[:3])
    R6 = np.kron(np.eye(2), T_b[:3, :3])
    g = np.array([0.0, 0.0, -9.81])
    for q, dq in joint_states():
        np.testing.assert_allclose(placed.tip_pose(q), T_b @ origin.tip_pose(q), atol=1e-14)
        tp, to = placed.terms(q, dq, g), origin.terms(q, dq, T_b[:3, :3].T @ g)
        np.testing.assert_allclose(tp.J, R6 @ to.J, atol=1e-14)
        np.testing.assert_allclose(tp.Jdot_qdot, R6 @ to.Jdot_qdot, atol=1e-13)
        np.testing.assert_allclose(tp.M, to.M, atol=1e-14)
        np.testing.assert_allclose(tp.g, to.g, atol=1e-12)


def test_friction_law(ur5e):
    dq = np.array([0.5, -0.02, 0.0, 1.0, -1.0, 0.003])
    np.testing.assert_allclose(ur5e.friction(dq), -(0.1 * dq + 0.2 * np.tanh(dq / 0.01)), atol=0)


# ---------------------------------------------------------------- inverse kinematics


def test_inverse_kinematics_by_continuity(ur5e):
    """From the previous solution (1 mrad away) Newton returns q to round-off (tip pose error ≤ 1e-14)."""
    for q, _ in joint_states(spread=0.3):
        q_ik = ur5e.inverse_kinematics(ur5e.tip_pose(q), q_near=q + 1e-3)
        np.testing.assert_allclose(q_ik, q, atol=1e-12)


def test_inverse_kinematics_refuses_an_unreachable_pose(ur5e):
    far = transform(np.eye(3), [3.0, 0.0, 0.5])
    with pytest.raises(KinematicsError, match=r"tip pose position \[3\.0, 0\.0, 0\.5\] m.*not reached"):
        ur5e.inverse_kinematics(far)


def test_inverse_kinematics_refuses_a_singular_pose():
    """Elbow straight (q3 = 0): the arm is at its elbow singularity; the solution is refused by the
    singular-value threshold (IK_MIN_SIGMA), the message naming the pose."""
    arm = ur5e_arm()
    q_sing = np.array([0.2, -0.8, 0.0, -1.0, 1.2, 0.3])
    with pytest.raises(KinematicsError, match=r"tip pose position .* is at or near a singularity.*< 0\.001"):
        arm.inverse_kinematics(arm.tip_pose(q_sing), q_near=q_sing + 1e-4)


# ---------------------------------------------------------------- refusals


def chain_urdf(joint2_type="revolute", extra=""):
    """A three-link test chain with a side branch (``side_joint``) off link1."""
    limit = '<limit lower="-3" upper="3" effort="1" velocity="1"/>'
    links = "".join(f'<link name="l{k}"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" '
                    f'iyz="0" izz="0.01"/></inertial></link>' for k in (1, 2, 3))
    return (f'<robot name="t"><link name="root"/>{links}<link name="side"/><link name="tip"/>'
            f'<joint name="j1" type="revolute"><parent link="root"/><child link="l1"/><axis xyz="0 0 1"/>'
            f'{limit}</joint>'
            f'<joint name="j2" type="{joint2_type}"><parent link="l1"/><child link="l2"/><origin xyz="0.3 0 0"/>'
            f'<axis xyz="0 1 0"/>{limit}</joint>'
            f'<joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0.3 0 0"/>'
            f'<axis xyz="0 1 0"/>{limit}</joint>'
            f'<joint name="side_joint" type="revolute"><parent link="l1"/><child link="side"/><axis xyz="1 0 0"/>'
            f'{limit}</joint>'
            f'<joint name="tip_fixed" type="fixed"><parent link="l3"/><child link="tip"/><origin xyz="0.2 0 0"/>'
            f'</joint>'
            f'{extra}</robot>')


CHAIN = ("j1", "j2", "j3")
REFUSALS = [
    ("not xml", "tip", ("j1",), r"urdf: expected URDF text"),
    (chain_urdf(), "nowhere", CHAIN, r"tip_frame: 'nowhere' is not a link or joint of the URDF"),
    (chain_urdf(), "tip", ("j1", "j2", "jx"),
     r"joints: 'jx' is not a joint of the URDF; the chain .* \['j1', 'j2', 'j3'\]"),
    (chain_urdf(), "tip", ("j1", "j2", "tip_fixed"), r"joints: 'tip_fixed' is a fixed joint"),
    (chain_urdf(), "tip", ("j1", "side_joint", "j3"), r"joints: 'side_joint' is not on the chain from the URDF root"),
    (chain_urdf(), "tip", ("j1", "j3", "j2"),
     r"must name every joint of the chain .* root first: \['j1', 'j2', 'j3'\]"),
    (chain_urdf(), "tip", ("j1", "j2"), r"must name every joint of the chain .*; to hold 'j3' fixed, lock it instead: "
                                        r"locked = \{ j3 = ANGLE \} \(deg; m for a prismatic joint\)$"),
    (chain_urdf("prismatic"), "tip", CHAIN, r"joints: 'j2' on the chain to 'tip' is prismatic \(JointModelPY\), not "
                                            r"revolute"),
]


@pytest.mark.parametrize("urdf, tip, joints, match", REFUSALS)
def test_urdf_arm_refusals_name_the_field(urdf, tip, joints, match):
    with pytest.raises(UrdfError, match=match):
        UrdfArm(urdf, tip, joints)


def test_urdf_arm_locks_joints_off_the_chain():
    """The side branch is locked (zero); the arm has the chain's three joints."""
    arm = UrdfArm(chain_urdf(), "tip", ("j1", "j2", "j3"))
    assert arm.n == 3 and arm.terms(np.zeros(3), np.zeros(3), (0, 0, -9.81)).M.shape == (3, 3)


def test_urdf_arm_refuses_per_joint_lists_of_the_wrong_length():
    with pytest.raises(UrdfError, match=r"passive: expected 6 flags"):
        ur5e_arm(passive=(True,))
    with pytest.raises(UrdfError, match=r"viscous: expected 6 values"):
        ur5e_arm(viscous=(0.1, 0.1))


def test_spatial_system_refuses_an_arm_without_six_joints():
    arm = UrdfArm(chain_urdf(), "tip", ("j1", "j2", "j3"))
    obj = SpatialObject(1.0, np.eye(3) * 0.01, ((0, 0, 0, 0, 0, 0),))
    with pytest.raises(SystemError_, match=r"arms\[0\]: has 3 joints \(joints = \['j1', 'j2', 'j3'\]\).*at least 6"):
        CooperativeSystem(arms=(arm,), obj=obj)


def test_planar_system_refuses_a_spatial_arm():
    base = uarm2_system()
    with pytest.raises(SystemError_, match=r"arms\[0\]: its tip twist has 6 components .* PlanarProjection"):
        CooperativeSystem(arms=(ur5e_arm(), base.arms[1]), obj=base.obj)


def test_planar_projection_refuses_a_non_planar_arm():
    with pytest.raises(ValueError, match="PlanarProjection: the arm is not planar"):
        PlanarProjection(ur5e_arm())


# ---------------------------------------------------------------- parameter error in the URDF text


def test_scale_inertials_rewrites_masses_and_inertias():
    """M(q) is linear in the inertial parameters: both scaled by s ⇒ M scaled by s (up to round-off:
    1e-13 relative, 1e-15 of max |M| for entries that vanish). The text keeps its source comments."""
    text = bundled_urdf("ur5e")
    scaled = scale_inertials(text, mass_scale=1.1, inertia_scale=1.1)
    assert "Universal Robots" in scaled and "mass x 1.1, inertia tensor x 1.1" in scaled  # source and factors
    masses = [float(m) for m in re.findall(r'<mass value="([^"]+)"', scaled)]
    np.testing.assert_allclose(masses, np.array(UR5E_MASS) * 1.1, rtol=1e-15)
    nominal, truth = ur5e_arm(), ur5e_arm(mass_scale=1.1, inertia_scale=1.1)
    assert truth.urdf == scaled
    for q, dq in joint_states():
        M = nominal.terms(q, dq, (0, 0, -9.81)).M
        np.testing.assert_allclose(truth.terms(q, dq, (0, 0, -9.81)).M, 1.1 * M, rtol=1e-13,
                                   atol=1e-15 * np.abs(M).max())  # entries that are zero up to round-off


def test_scale_inertials_masses_only_change_gravity_but_not_rotor_inertia():
    text = bundled_urdf("ur5e")
    nominal, heavier = ur5e_arm(), ur5e_arm(mass_scale=2.0)
    assert heavier.urdf == scale_inertials(text, mass_scale=2.0)
    q = np.asarray(UR5E_HOME)
    np.testing.assert_allclose(heavier.terms(q, q * 0, (0, 0, -9.81)).g, 2 * nominal.terms(q, q * 0, (0, 0, -9.81)).g,
                               rtol=1e-13)


def test_arm_record_carries_the_exact_urdf():
    arm = ur5e_arm(BASE, mass_scale=1.2)
    rec = arm_record(arm)
    assert rec["urdf"] == arm.urdf and rec["joints"] == list(UR5E_JOINTS) and rec["base"] == list(BASE)
    rebuilt = UrdfArm(rec["urdf"], rec["tip_frame"], tuple(rec["joints"]), base=tuple(rec["base"]))
    q = np.asarray(UR5E_HOME)
    np.testing.assert_array_equal(rebuilt.terms(q, q, (0, 0, -9.81)).M, arm.terms(q, q, (0, 0, -9.81)).M)


def test_scale_inertials_refuses_a_non_positive_factor():
    with pytest.raises(UrdfError, match="mass_scale: must be a positive factor"):
        scale_inertials(bundled_urdf("ur5e"), mass_scale=0.0)


# ---------------------------------------------------------------- the UArm II as a planar URDF


def urdf_uarm(arm, q_home):
    """The analytic planar arm ``arm`` as the planar URDF through Pinocchio (same base, flags, friction)."""
    bx, by, bt = arm.base
    return PlanarProjection(UrdfArm(uarm2_urdf(), "tip", UARM_JOINTS, base=(bx, by, 0.0, 0.0, 0.0, bt),
                                    passive=arm.passive, viscous=arm.viscous, coulomb=arm.coulomb,
                                    coulomb_velocity=arm.coulomb_velocity, q_home=tuple(q_home)))


def urdf_system(system, x0):
    """``system`` with each analytic arm replaced by its URDF twin, seeded on the same elbow branch."""
    q0 = joint_state(system, x0)
    arms = tuple(urdf_uarm(a, q0[sl]) for a, sl in zip(system.arms, system.slices))
    return CooperativeSystem(arms=arms, obj=system.obj, gravity=system.gravity, elbows=system.elbows)


def test_planar_urdf_arm_equals_the_analytic_arm():
    """Round-off (1e-14 in SI units; the terms are O(1) or smaller)."""
    analytic = uarm2_system().arms[1]  # base (0.45 m, 0)
    twin = urdf_uarm(analytic, (0.0, 0.0, 0.0))
    g = (0.4, -1.3)  # in-plane gravity, so that g(q) is not zero
    rng = np.random.default_rng(2)
    for _ in range(4):
        q, dq = rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 3)
        a, u = analytic.terms(q, dq, g), twin.terms(q, dq, g)
        for name in ("J", "Jdot", "Jdot_qdot", "M", "C", "g"):
            np.testing.assert_allclose(getattr(u, name), getattr(a, name), atol=1e-14, err_msg=name)
        d = twin.tip_pose(q) - analytic.tip_pose(q)
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi  # the projection's angle is wrapped, the analytic one is not
        np.testing.assert_allclose(d, 0.0, atol=1e-14)
        assert twin.kinetic_energy(q, dq) == pytest.approx(analytic.kinetic_energy(q, dq), abs=1e-15)
        assert twin.potential_energy(q, g) == pytest.approx(analytic.potential_energy(q, g), abs=1e-14)


def test_planar_urdf_system_gives_the_same_chain_terms():
    """B, Ḃ, M, C, g of the whole chain and the plant's accelerations and wrenches (round-off)."""
    system = uarm2_system(underactuated=True)
    x, dx = np.array([0.22, 0.37, 0.05]), np.array([0.02, -0.01, 0.1])
    twin = urdf_system(system, x)
    q, dq = joint_state(system, x, dx)
    q_u, dq_u = joint_state(twin, x, dx, q_near=q)
    np.testing.assert_allclose(q_u, q, atol=1e-13)
    np.testing.assert_allclose(dq_u, dq, atol=1e-13)
    a, u = chain_terms(system, x, dx, q, dq), chain_terms(twin, x, dx, q, dq)
    for name in ("J_o", "J_oq", "J", "B", "Bdot", "M", "C", "g", "Phi_dot_theta_dot"):
        np.testing.assert_allclose(getattr(u, name), getattr(a, name), atol=1e-13, err_msg=name)
    tau = np.array([0.0, 0.02, -0.01, 0.03, -0.02, 0.01])
    acc_a, acc_u = constrained_dynamics(system, x, dx, q, dq, tau), constrained_dynamics(twin, x, dx, q, dq, tau)
    np.testing.assert_allclose(acc_u.ddx_o, acc_a.ddx_o, atol=1e-12)
    np.testing.assert_allclose(acc_u.h, acc_a.h, atol=1e-12)


@pytest.mark.slow
def test_planar_urdf_system_gives_the_same_closed_loop_run():
    """The paper's underactuated game-theory case with friction and the paper's disturbances, 0.3 s at
    1 ms, reference engine, analytic arms vs their URDF twins: the same run to 1e-10 (m, rad, N m, N).
    Both integrate the same equations; the twins' Newton IK and Pinocchio's sums differ from the closed
    forms by round-off (≈ 1e-15), which a stable loop does not amplify beyond ≈ 1e-13 (measured)."""
    nominal = uarm2_system(underactuated=True)
    truth = uarm2_system(underactuated=True, viscous=(0.01,) * 3, coulomb=(0.01,) * 3)
    task = paper_task()
    x0 = np.asarray(task.reference(0.0)[0])
    sol = solve_game_theory(gamma=4, Q1=np.eye(3), Q2=10 * np.eye(3), Q12=np.zeros((3, 3)), R=np.eye(3))
    runs = []
    for nom, tru in ((nominal, truth), (urdf_system(nominal, x0), urdf_system(truth, x0))):
        ctl = CooperativeController(nom, task, GameTheoryLaw(sol), SqueezeLaw(0.9, 0.0), dt=1e-3)
        runs.append(simulate(Plant(tru, disturbance=paper_disturbance()), ctl, 0.3, engine="reference"))
    a, u = runs
    for name in ("x_o", "dx_o", "q", "dq", "tau", "h", "h_oS", "lam"):
        np.testing.assert_allclose(getattr(u, name), getattr(a, name), atol=1e-10, err_msg=name)
    assert np.abs(a.tau).max() > 1e-3 and np.abs(a.h_oS).max() > 1e-4  # the run is not trivial
