"""Pack model values into the flat float vectors the compiled kernels read."""

from __future__ import annotations

import numpy as np

from coopmanip.kernels.chain import (
    ARM_STRIDE, O_BASE, O_COM, O_COUL, O_GRASP, O_GRASP_CS, O_H, O_INERTIA, O_LEN, O_MASS, O_VISC,
)
from coopmanip.model.system import CooperativeSystem

__all__ = ["pack_system", "system_vector_size"]


def system_vector_size(m: int) -> int:
    return ARM_STRIDE * m + 5


def pack_system(system: CooperativeSystem) -> np.ndarray:
    """``P`` of :mod:`coopmanip.kernels.chain` for ``system`` (one Coulomb velocity for all joints)."""
    m = system.m
    vs = {a.coulomb_velocity for a in system.arms}
    if len(vs) != 1:
        raise ValueError(f"coulomb_velocity: the compiled plant needs one value for all arms, got {sorted(vs)}")
    P = np.zeros(system_vector_size(m))
    for i, (arm, grasp) in enumerate(zip(system.arms, system.obj.grasps)):
        a = ARM_STRIDE * i
        for off, values in (
            (O_BASE, arm.base), (O_LEN, arm.lengths), (O_COM, arm.com), (O_MASS, arm.masses),
            (O_INERTIA, arm.inertias), (O_VISC, arm.viscous), (O_COUL, arm.coulomb), (O_GRASP, grasp),
        ):
            P[a + off : a + off + 3] = values
        P[a + O_H : a + O_H + 9] = arm.H.ravel()
        P[a + O_GRASP_CS : a + O_GRASP_CS + 2] = np.cos(grasp[2]), np.sin(grasp[2])
    g = ARM_STRIDE * m
    P[g : g + 5] = (vs.pop(), system.obj.mass, system.obj.inertia, *system.gravity)
    return P


def pack_controller(controller) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ci, cf, Xb)`` of :mod:`coopmanip.kernels.control` for a :class:`CooperativeController`."""
    from coopmanip.controllers.laws import ComputedTorqueLaw, GameTheoryLaw, LpvLaw
    from coopmanip.kernels import control as K

    system = controller.system
    law = controller.law
    cf = np.zeros(K.CF_SQ)
    Xb = np.zeros((1, 6, 6))
    basis = K.BASIS_PAPER
    if isinstance(law, ComputedTorqueLaw):
        kind = K.LAW_COMPUTED_TORQUE
        cf[K.CF_KP : K.CF_KP + 3] = np.broadcast_to(law.kp, (3,))
        cf[K.CF_KD : K.CF_KD + 3] = np.broadcast_to(law.kd, (3,))
    elif isinstance(law, GameTheoryLaw):
        kind = K.LAW_GAME
        sol = law.solution
        cf[K.CF_T11INV : K.CF_T11INV + 9] = np.linalg.inv(sol.T11).ravel()
        cf[K.CF_T12 : K.CF_T12 + 9] = np.asarray(sol.T12).ravel()
        cf[K.CF_RINV : K.CF_RINV + 9] = np.linalg.inv(sol.R).ravel()
    elif isinstance(law, LpvLaw):
        kind = K.LAW_LPV
        syn = law.synthesis
        if not (np.array_equal(syn.B2, np.vstack([np.eye(3), np.zeros((3, 3))])) and not np.any(syn.C2)):
            raise ValueError("the compiled quasi-LPV law needs B2 = [I; 0] and C2 = 0 (paper §6.1)")
        basis = {"paper": K.BASIS_PAPER, "constant": K.BASIS_CONSTANT, "affine": K.BASIS_AFFINE}.get(syn.basis.name)
        if basis is None:
            raise ValueError(f"lpv basis {syn.basis.name!r}: the compiled controller supports paper, constant, affine")
        Xb = np.ascontiguousarray(syn.X_basis, dtype=float)
    else:
        raise TypeError(f"no compiled form for the position law {type(law).__name__}")
    task = controller.task
    cf[K.CF_TASK : K.CF_TASK + 7] = (*task.x_start, *task.x_end, task.duration)
    cf[K.CF_DT] = controller.dt
    passive = np.flatnonzero(system.passive)
    if controller.squeeze is None:
        ctrl, unc, gain, des = [], [], [], []
    else:
        ctrl = list(controller._controlled)
        unc = [] if controller.squeeze.partition is None else list(controller.squeeze.partition.uncontrolled)
        gain, des = list(controller.squeeze.gain), list(controller.squeeze.desired)
    ci = np.array([kind, basis, int(controller.squeeze is not None), len(ctrl), len(unc), len(passive),
                   *ctrl, *unc, *passive], dtype=np.int64)
    cf = np.concatenate([cf, gain, des])
    return ci, cf, Xb
