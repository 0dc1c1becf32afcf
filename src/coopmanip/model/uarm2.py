"""The embedded default: two UArm II arms holding a bar (SPEC §1).

Link parameters: the UArm II table of Siqueira, Terra et al., J. Braz. Soc. Mech.
Sci. & Eng. 31 (2009). Object: paper Table I. Geometry (not published) chosen so
the whole task path stays well inside the workspace: arm 1's base at the origin,
arm 2's at (0.45 m, 0), grasps at the bar's ends (±0.046 m) with both end-effectors
perpendicular to the bar (β = 90°), elbows outward (arm 1: sin q2 < 0, arm 2:
sin q2 > 0). Along the paper's path the smallest |sin q2| is ≈ 0.89.

Only the arms, the object and the geometry: the paper's task, disturbance and design
constants are :mod:`coopmanip.presets`.
"""

from __future__ import annotations

import numpy as np

from coopmanip.model.arm import Arm
from coopmanip.model.interface import DEFAULT_COULOMB_VELOCITY
from coopmanip.model.system import CooperativeSystem, RigidObject

__all__ = ["UARM2_LINKS", "UARM2_JOINTS_PER_ARM", "UNDERACTUATED_JOINT", "uarm2_arm", "uarm2_system", "uarm2_urdf",
           "BASE_DISTANCE"]

#: (mass kg, inertia about COM kg m², length m, joint → COM m) per link, SPEC §1.
UARM2_LINKS = (
    (0.850, 0.0075, 0.203, 0.096),
    (0.850, 0.0075, 0.203, 0.096),
    (0.625, 0.0060, 0.203, 0.077),
)
#: The joints of each arm of the two-arm system.
UARM2_JOINTS_PER_ARM = (len(UARM2_LINKS), len(UARM2_LINKS))
#: The passive joint of the underactuated system, ``(arm, joint)`` 0-based: joint 1 of arm 1 (paper §6.2).
UNDERACTUATED_JOINT = (0, 0)
BASE_DISTANCE = 0.45
OBJECT_MASS, OBJECT_LENGTH, OBJECT_INERTIA = 0.025, 0.092, 2.3e-5


def uarm2_arm(base=(0.0, 0.0, 0.0), *, passive=(False, False, False), viscous=(), coulomb=(),
              coulomb_velocity=DEFAULT_COULOMB_VELOCITY):
    """One UArm II arm at ``base``."""
    masses, inertias, lengths, com = zip(*UARM2_LINKS)
    return Arm(
        lengths=lengths, masses=masses, com=com, inertias=inertias, base=tuple(base), passive=tuple(passive),
        viscous=tuple(viscous), coulomb=tuple(coulomb), coulomb_velocity=coulomb_velocity,
    )


def uarm2_system(*, underactuated: bool = False, viscous=(), coulomb=(),
                 coulomb_velocity=DEFAULT_COULOMB_VELOCITY) -> CooperativeSystem:
    """The two-arm system; ``underactuated`` makes joint 1 of arm 1 passive (paper §6.2)."""
    half = OBJECT_LENGTH / 2
    obj = RigidObject(OBJECT_MASS, OBJECT_INERTIA, grasps=((-half, 0.0, np.pi / 2), (half, 0.0, np.pi / 2)))
    bases = ((0.0, 0.0, 0.0), (BASE_DISTANCE, 0.0, 0.0))
    arms = tuple(
        uarm2_arm(base, passive=tuple(underactuated and (i, j) == UNDERACTUATED_JOINT for j in range(n)),
                  viscous=viscous, coulomb=coulomb, coulomb_velocity=coulomb_velocity)
        for i, (base, n) in enumerate(zip(bases, UARM2_JOINTS_PER_ARM))
    )
    return CooperativeSystem(arms=arms, obj=obj, elbows=(-1, 1))


def uarm2_urdf() -> str:
    """One UArm II arm as a planar URDF: three revolute joints about z, links along x (SPEC §1 table).

    Link k's COM lies on its axis at the table's joint → COM distance; its inertia about z
    is the table's. The in-plane motion never rotates a link about x or y, so ``ixx`` and
    ``iyy`` do not enter the planar dynamics; they are set to half of ``izz`` (any
    positive value, for a physically valid tensor). The tip frame ``tip`` is at the end of
    link 3 with the link's axes. The analytic :class:`coopmanip.model.arm.Arm` and this
    URDF through Pinocchio describe the same arm (tested to round-off).
    """
    links, joints = [], []
    parent = "base"
    for k, (mass, inertia, length, com) in enumerate(UARM2_LINKS, start=1):
        links.append(
            f'  <link name="link{k}">\n    <inertial>\n      <origin xyz="{com!r} 0 0" rpy="0 0 0"/>\n'
            f'      <mass value="{mass!r}"/>\n      <inertia ixx="{inertia / 2!r}" ixy="0" ixz="0" '
            f'iyy="{inertia / 2!r}" iyz="0" izz="{inertia!r}"/>\n    </inertial>\n  </link>'
        )
        offset = 0.0 if k == 1 else UARM2_LINKS[k - 2][2]
        joints.append(
            f'  <joint name="joint{k}" type="revolute">\n    <parent link="{parent}"/>\n    <child link="link{k}"/>\n'
            f'    <origin xyz="{offset!r} 0 0" rpy="0 0 0"/>\n    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="-6.2832" upper="6.2832" effort="10" velocity="10"/>\n  </joint>'
        )
        parent = f"link{k}"
    tip = (f'  <joint name="tip_joint" type="fixed">\n    <parent link="link3"/>\n    <child link="tip"/>\n'
           f'    <origin xyz="{UARM2_LINKS[2][2]!r} 0 0" rpy="0 0 0"/>\n  </joint>')
    body = "\n".join(["  <link name=\"base\"/>", *links, "  <link name=\"tip\"/>", *joints, tip])
    return (f'<?xml version="1.0"?>\n<!-- UArm II (planar 3R), link table of SPEC §1: Siqueira, Terra et al., '
            f'J. Braz. Soc. Mech. Sci. & Eng. 31 (2009) -->\n<robot name="uarm2">\n{body}\n</robot>\n')
