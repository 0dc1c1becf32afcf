"""UR5e arms (Universal Robots, UR5 class) from the bundled URDF, and spatial systems built with them.

The URDF (``coopmanip/robots/ur5e.urdf``) is written from Universal Robots' published DH,
mass and centre-of-mass table; its header names every source. The systems here are
examples of the spatial cooperative model (SPEC §5): two or three UR5e arms rigidly
holding a box.

Geometry (our choice, not a published set-up). Every arm sees the box face it grasps
in the same place: the tool flange's centre 0.45 m in front of its base along the
base's x-axis at the box's height, the tool's z-axis (approach) into the face. Arm 1
stands at the origin, arm 2 at (1.1 m, 0, 0) facing it (yaw 180°), arm 3 (three-arm
system) at (0.55 m, 0.55 m, 0) facing −y. ``UR5E_HOME`` seeds the inverse kinematics
on the branch with the largest smallest Jacobian singular value along the example
task found in a scan of seeds (≈ 0.21; elbow bent, wrist 2 at ≈ 68°).
"""

from __future__ import annotations

import numpy as np

from coopmanip.model.interface import DEFAULT_COULOMB_VELOCITY
from coopmanip.model.objects import SpatialObject, box_inertia, rotation_rpy, rpy_from_rotation
from coopmanip.model.system import DEFAULT_GRAVITY, CooperativeSystem

__all__ = [
    "UR5E_JOINTS",
    "UR5E_TIP",
    "UR5E_HOME",
    "ur5e_arm",
    "box_object",
    "ur5e_box_system",
    "BOX_MASS",
    "BOX_SIZE",
    "BOX_CENTRE",
]

#: Joint names of the bundled URDF, root first.
UR5E_JOINTS = tuple(f"{n}_joint" for n in ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"))
#: The tool flange frame (DH frame 6).
UR5E_TIP = "tool0"
#: IK seed on the chosen branch (module docstring), rad.
UR5E_HOME = (0.39, -1.817, -2.298, 0.974, 1.181, 1.571)

#: The example box: 1.5 kg, 0.2 m × 0.2 m × 0.15 m (x, y, z), uniform (our choice).
BOX_MASS = 1.5
BOX_SIZE = (0.2, 0.2, 0.15)
#: Start pose of the box's COM: between the bases of arms 1 and 2, 0.35 m above them.
BOX_CENTRE = (0.55, 0.0, 0.35)
#: Reach of every arm to the face it grasps: tool flange 0.45 m in front of its base.
_REACH = 0.45


def ur5e_arm(base=(0.0,) * 6, *, passive=(), viscous=(), coulomb=(), coulomb_velocity: float = DEFAULT_COULOMB_VELOCITY,
             q_home=UR5E_HOME, mass_scale: float = 1.0, inertia_scale: float = 1.0):
    """One UR5e arm at ``base = (x, y, z, roll, pitch, yaw)``, tip frame ``tool0``.

    ``mass_scale`` / ``inertia_scale`` scale every link's mass / inertia in the URDF text
    (a plant's parameter error).
    """
    from coopmanip.model.urdf import UrdfArm
    from coopmanip.robots import bundled_urdf

    arm = UrdfArm(bundled_urdf("ur5e"), UR5E_TIP, UR5E_JOINTS, base=tuple(base), passive=tuple(passive),
                  viscous=tuple(viscous), coulomb=tuple(coulomb), coulomb_velocity=coulomb_velocity,
                  q_home=tuple(q_home))
    if mass_scale != 1.0 or inertia_scale != 1.0:
        arm = arm.with_parameter_error(mass_scale=mass_scale, inertia_scale=inertia_scale)
    return arm


def box_object(m: int = 2, *, mass: float = BOX_MASS, size=BOX_SIZE) -> SpatialObject:
    """The uniform box held by ``m`` = 2 or 3 arms: grasps on its −x, +x (and +y) faces.

    Inertia of a uniform box about its COM, ``m/12 · diag(b² + c², a² + c², a² + b²)``.
    Grasp i is tool0's pose in the box frame: on the face's centre, tool z into the box.
    """
    if m not in (2, 3):
        raise ValueError(f"box_object: m = 2 or 3 arms, got {m}")
    a, b = (float(s) for s in size[:2])
    inertia = box_inertia(mass, size)
    approach = rotation_rpy((0.0, np.pi / 2, 0.0))  # tool z along the arm's forward x
    faces = [
        ((-a / 2, 0.0, 0.0), np.eye(3)),  # arm 1: forward = +x of the box
        ((a / 2, 0.0, 0.0), rotation_rpy((0.0, 0.0, np.pi))),  # arm 2: forward = −x
        ((0.0, b / 2, 0.0), rotation_rpy((0.0, 0.0, -np.pi / 2))),  # arm 3: forward = −y
    ][:m]
    grasps = tuple((*p, *rpy_from_rotation(R @ approach)) for p, R in faces)
    return SpatialObject(mass, inertia, grasps)


def _bases(m: int, size) -> list[tuple[float, ...]]:
    a, b = float(size[0]), float(size[1])
    x, y, z = BOX_CENTRE
    return [
        (x - a / 2 - _REACH, y, 0.0, 0.0, 0.0, 0.0),
        (x + a / 2 + _REACH, y, 0.0, 0.0, 0.0, np.pi),
        (x, y + b / 2 + _REACH, 0.0, 0.0, 0.0, -np.pi / 2),
    ][:m]


def ur5e_box_system(m: int = 2, *, passive=(), viscous=(), coulomb=(),
                    coulomb_velocity: float = DEFAULT_COULOMB_VELOCITY, mass_scale: float = 1.0,
                    inertia_scale: float = 1.0, object_mass_scale: float = 1.0,
                    gravity=DEFAULT_GRAVITY[6]) -> CooperativeSystem:
    """``m`` UR5e arms holding the example box (module docstring); gravity on (SPEC §5).

    ``passive``: ``(arm, joint)`` pairs (0-based) of passive joints. Friction values apply
    to every joint. The scale factors are a plant's parameter error (arm links in their
    URDF text; object mass and inertia).
    """
    flags = [[False] * 6 for _ in range(m)]
    for arm, joint in passive:
        flags[arm][joint] = True
    n = 6
    visc = tuple(np.broadcast_to(np.asarray(viscous, float), (n,))) if np.size(viscous) else ()
    coul = tuple(np.broadcast_to(np.asarray(coulomb, float), (n,))) if np.size(coulomb) else ()
    arms = tuple(
        ur5e_arm(base, passive=tuple(flags[i]), viscous=visc, coulomb=coul, coulomb_velocity=coulomb_velocity,
                 mass_scale=mass_scale, inertia_scale=inertia_scale)
        for i, base in enumerate(_bases(m, BOX_SIZE))
    )
    obj = box_object(m)
    if object_mass_scale != 1.0:
        obj = SpatialObject(obj.mass * object_mass_scale, np.asarray(obj.inertia) * object_mass_scale, obj.grasps)
    return CooperativeSystem(arms=arms, obj=obj, gravity=tuple(gravity))

