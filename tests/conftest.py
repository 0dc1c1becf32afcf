"""Shared fixtures: the UArm II systems of SPEC §1 and a random-but-reachable 3-arm system.

Fixtures only; each test module keeps its own small numerical helpers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from coopmanip.model.arm import Arm
from coopmanip.model.system import CooperativeSystem, RigidObject, joint_state
from coopmanip.model.uarm2 import uarm2_system

#: Start of the paper's task path (paper §6): [0.20 m, 0.35 m, 0°].
UARM2_START = (0.20, 0.35, 0.0)

#: Object pose around which the random 3-arm system is built (arbitrary, non-zero angle).
THREE_ARM_POSE = (0.10, -0.05, 0.3)

#: Seed of the random 3-arm system (any seed works; fixed so failures reproduce).
THREE_ARM_SEED = 20240611


@dataclass(frozen=True)
class Case:
    """A system and an object pose at which every arm holds the object comfortably."""

    name: str
    system: CooperativeSystem
    x_o: np.ndarray


def _random_three_arm_system(passive: tuple[tuple[bool, bool, bool], ...] | None = None) -> CooperativeSystem:
    """Three random 3R arms gripping a random object near ``THREE_ARM_POSE``.

    Reachable by construction: each grasp points its end-effector at the object's COM,
    and the base is placed so that the wrist lies at 55 % of ``l1 + l2`` from it (mid
    workspace, far from both the stretched and the folded singularity). Base angles
    and elbow branches are random, so a base rotation and both branches are exercised.
    """
    rng = np.random.default_rng(THREE_ARM_SEED)
    x_o = np.asarray(THREE_ARM_POSE)
    passive = passive or ((False,) * 3,) * 3
    arms, grasps = [], []
    for i in range(3):
        lengths = rng.uniform(0.15, 0.30, 3)
        masses = rng.uniform(0.3, 1.2, 3)
        com = rng.uniform(0.3, 0.7, 3) * lengths
        inertias = masses * lengths**2 / 12 * rng.uniform(0.8, 1.2, 3)
        alpha = 2 * np.pi * i / 3 + rng.uniform(-0.3, 0.3)  # direction of the grasp point from the COM
        radius = rng.uniform(0.04, 0.07)
        beta = alpha + np.pi  # end-effector axis points at the COM (the arm comes from outside)
        r = radius * np.array([np.cos(alpha), np.sin(alpha)])
        grasps.append((r[0], r[1], beta))
        # world pose of the grasp and the wrist point
        c, s = np.cos(x_o[2]), np.sin(x_o[2])
        g = x_o[:2] + np.array([[c, -s], [s, c]]) @ r
        phi = x_o[2] + beta
        wrist = g - lengths[2] * np.array([np.cos(phi), np.sin(phi)])
        d = 0.55 * (lengths[0] + lengths[1])
        direction = x_o[2] + alpha + rng.uniform(-0.5, 0.5)
        base_xy = wrist + d * np.array([np.cos(direction), np.sin(direction)])
        base = (base_xy[0], base_xy[1], rng.uniform(-np.pi, np.pi))
        arms.append(
            Arm(lengths=tuple(lengths), masses=tuple(masses), com=tuple(com), inertias=tuple(inertias),
                base=base, passive=passive[i])
        )
    elbows = tuple(int(e) for e in rng.choice([-1, 1], 3))
    obj = RigidObject(mass=0.12, inertia=1.5e-4, grasps=tuple(grasps))
    return CooperativeSystem(arms=tuple(arms), obj=obj, elbows=elbows)


@pytest.fixture(scope="session")
def uarm_full() -> CooperativeSystem:
    """SPEC §1 default, fully actuated (no friction: the nominal model)."""
    return uarm2_system()


@pytest.fixture(scope="session")
def uarm_under() -> CooperativeSystem:
    """SPEC §1 default, joint 1 of arm 1 passive (paper §6.2)."""
    return uarm2_system(underactuated=True)


@pytest.fixture(scope="session")
def three_arm() -> CooperativeSystem:
    """Random-but-reachable 3-arm system, fully actuated."""
    system = _random_three_arm_system()
    # reachability check at build time: well away from singularities at the nominal pose
    joint_state(system, THREE_ARM_POSE, min_sigma=0.02)
    return system


@pytest.fixture(scope="session")
def three_arm_under() -> CooperativeSystem:
    """The same 3-arm system with two passive joints (arm 1 joint 1, arm 3 joint 2).

    n_a = 7 > n = 3, so n_e = n(m − 1) − n_p = 6 − 2 = 4 squeeze components stay controllable.
    """
    system = _random_three_arm_system(((True, False, False), (False, False, False), (False, True, False)))
    joint_state(system, THREE_ARM_POSE, min_sigma=0.02)
    return system


@pytest.fixture(scope="session")
def cases(uarm_full, uarm_under, three_arm, three_arm_under) -> dict[str, Case]:
    return {
        "uarm_full": Case("uarm_full", uarm_full, np.asarray(UARM2_START)),
        "uarm_under": Case("uarm_under", uarm_under, np.asarray(UARM2_START)),
        "three_arm": Case("three_arm", three_arm, np.asarray(THREE_ARM_POSE)),
        "three_arm_under": Case("three_arm_under", three_arm_under, np.asarray(THREE_ARM_POSE)),
    }


@pytest.fixture(params=["uarm_full", "uarm_under", "three_arm", "three_arm_under"])
def case(request, cases) -> Case:
    """Every system above, one at a time."""
    return cases[request.param]


@pytest.fixture(params=["uarm_full", "three_arm"])
def full_case(request, cases) -> Case:
    """The fully actuated systems."""
    return cases[request.param]


@pytest.fixture(params=["uarm_under", "three_arm_under"])
def under_case(request, cases) -> Case:
    """The underactuated systems."""
    return cases[request.param]


@pytest.fixture(scope="module")
def module_synthesis_cache(tmp_path_factory):
    """A synthesis and path-check cache of the test module's own (``COOPMANIP_CACHE``), so that what a module
    tests does not depend on what the user's cache holds."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("COOPMANIP_CACHE", str(tmp_path_factory.mktemp("synthesis-cache")))
        yield
