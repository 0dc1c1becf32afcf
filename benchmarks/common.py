"""Shared set-up for the benchmark scripts: machine description and test systems."""

from __future__ import annotations

import os
import platform

import numpy as np

from coopmanip.model.arm import Arm
from coopmanip.model.system import CooperativeSystem, RigidObject, joint_state
from coopmanip.model.uarm2 import UARM2_LINKS


def machine() -> str:
    """One line naming the machine the numbers come from."""
    import numba

    return (f"{platform.machine()} {platform.processor() or ''} · {os.cpu_count()} logical CPUs · "
            f"Python {platform.python_version()} · numpy {np.__version__} · numba {numba.__version__} "
            f"({numba.get_num_threads()} threads)")


def ring_system(m: int, *, radius: float = 0.05, passive_first: bool = False) -> tuple[CooperativeSystem, np.ndarray]:
    """m UArm II arms evenly around a small disc-like object, each end-effector pointing at its COM.

    Returns the system and a comfortable object pose for it (the origin).
    """
    masses, inertias, lengths, com = zip(*UARM2_LINKS)
    arms, grasps = [], []
    x_o = np.zeros(3)
    for i in range(m):
        alpha = 2 * np.pi * i / m
        r = radius * np.array([np.cos(alpha), np.sin(alpha)])
        beta = alpha + np.pi  # last link along the radius, coming from outside
        wrist = r - lengths[2] * np.array([np.cos(beta), np.sin(beta)])
        base = wrist + 0.6 * (lengths[0] + lengths[1]) * np.array([np.cos(alpha + 0.4), np.sin(alpha + 0.4)])
        passive = (passive_first and i == 0, False, False)
        arms.append(Arm(lengths=lengths, masses=masses, com=com, inertias=inertias, base=(*base, 0.0), passive=passive))
        grasps.append((*r, beta))
    system = CooperativeSystem(arms=tuple(arms), obj=RigidObject(0.1, 1e-4, tuple(grasps)), elbows=(1,) * m)
    joint_state(system, x_o, min_sigma=0.02)
    return system, x_o
