"""A Pinocchio model of a serial chain into the plain arrays of :mod:`coopmanip.model.rigid_body`.

The model is read as Pinocchio holds it after parsing a URDF: fixed joints already merged
into the joint placements and the bodies' inertias, and (for a
:class:`~coopmanip.model.urdf.UrdfArm`) the joints off the chain locked and the base pose
folded into the first joint's placement. Nothing is imported from Pinocchio here: the
model's attributes are read as they are.
"""

from __future__ import annotations

import numpy as np

from coopmanip.model.rigid_body import PRISMATIC, REVOLUTE, ChainArrays

__all__ = ["ChainPackError", "pack_chain", "pack_arm"]


class ChainPackError(ValueError):
    """A Pinocchio model that is not a serial chain of revolute and prismatic joints; the message says which part."""


#: Pinocchio joint models with a fixed axis: the kind and the axis in the joint frame.
_ALIGNED = {
    "JointModelRX": (REVOLUTE, (1.0, 0.0, 0.0)),
    "JointModelRY": (REVOLUTE, (0.0, 1.0, 0.0)),
    "JointModelRZ": (REVOLUTE, (0.0, 0.0, 1.0)),
    "JointModelPX": (PRISMATIC, (1.0, 0.0, 0.0)),
    "JointModelPY": (PRISMATIC, (0.0, 1.0, 0.0)),
    "JointModelPZ": (PRISMATIC, (0.0, 0.0, 1.0)),
}
#: Pinocchio joint models whose axis is an attribute of the joint.
_UNALIGNED = {"JointModelRevoluteUnaligned": REVOLUTE, "JointModelPrismaticUnaligned": PRISMATIC}


def _joint_kind(model, j: int) -> tuple[int, np.ndarray]:
    joint, name = model.joints[j], model.names[j]
    short = joint.shortname()
    if short in _ALIGNED:
        kind, axis = _ALIGNED[short]
        return kind, np.array(axis)
    if short in _UNALIGNED:
        axis = np.array(joint.extract().axis, dtype=float)
        if abs(np.linalg.norm(axis) - 1.0) > 1e-12:
            raise ChainPackError(f"joint {name!r}: its axis {axis.tolist()} is not a unit vector")
        return _UNALIGNED[short], axis
    raise ChainPackError(f"joint {name!r} is {short}: the compiled chain takes revolute and prismatic joints "
                         "of one coordinate (declare it revolute with limits, or prismatic)")


def pack_chain(model, tip_frame: int | str) -> ChainArrays:
    """The serial chain of a Pinocchio ``model`` ending at the frame ``tip_frame`` (its id or name).

    Every joint of the model must lie on the chain from the root to the tip frame, root first
    (``parents[j] = j − 1``; lock the others first, as ``pinocchio.buildReducedModel`` does) and
    be revolute or prismatic with one coordinate. Joint 0's placement is the model's, in the
    world (a base pose already folded in stays there). Raises :class:`ChainPackError`.
    """
    n = model.njoints - 1
    if n < 1:
        raise ChainPackError("model: it has no joint")
    if not model.nq == model.nv == n:
        raise ChainPackError(f"model: {n} joints with nq = {model.nq}, nv = {model.nv}; the compiled chain needs one "
                             "coordinate per joint")
    branches = [model.names[j] for j in range(1, n + 1) if model.parents[j] != j - 1]
    if branches:
        raise ChainPackError(f"model: joints {branches} branch off the serial chain; lock them "
                             "(pinocchio.buildReducedModel) before packing")
    if isinstance(tip_frame, str):
        if not model.existFrame(tip_frame):
            raise ChainPackError(f"tip_frame: {tip_frame!r} is not a frame of the model")
        frame = model.getFrameId(tip_frame)
    else:
        frame = int(tip_frame)
    if not 0 <= frame < len(model.frames):
        raise ChainPackError(f"tip_frame: no frame with id {frame}")
    tip = model.frames[frame]
    if tip.parentJoint != n:
        raise ChainPackError(f"tip_frame: {tip.name!r} is fixed to joint {model.names[tip.parentJoint]!r}, not to the "
                             f"chain's last joint {model.names[n]!r}; lock the joints beyond it before packing")
    kinds, axes = zip(*(_joint_kind(model, j) for j in range(1, n + 1)))
    bodies = [model.inertias[j] for j in range(1, n + 1)]
    placements = [model.jointPlacements[j] for j in range(1, n + 1)]
    return ChainArrays(
        kind=np.array(kinds, dtype=np.int64),
        axis=np.array(axes, dtype=float),
        placement_R=np.array([np.asarray(P.rotation) for P in placements], dtype=float),
        placement_p=np.array([np.asarray(P.translation) for P in placements], dtype=float),
        mass=np.array([Y.mass for Y in bodies], dtype=float),
        com=np.array([np.asarray(Y.lever) for Y in bodies], dtype=float),
        inertia=np.array([np.asarray(Y.inertia) for Y in bodies], dtype=float),
        armature=np.array(model.armature, dtype=float).reshape(n),
        tip_R=np.array(tip.placement.rotation, dtype=float),
        tip_p=np.array(tip.placement.translation, dtype=float),
    )


def pack_arm(arm) -> ChainArrays:
    """The chain of a :class:`~coopmanip.model.urdf.UrdfArm`: its Pinocchio model (chain only, base folded
    in) and its tip frame, as the arm evaluates them.

    The compiled terms of one UR5e arm, beside Pinocchio's (:meth:`~coopmanip.model.urdf.UrdfArm.terms`):

    >>> import numpy as np
    >>> from coopmanip.model.rigid_body import arm_terms, chain_work
    >>> from coopmanip.model.ur5e import UR5E_HOME, ur5e_arm
    >>> arm = ur5e_arm(base=(1.1, 0.0, 0.0, 0.0, 0.0, np.pi))
    >>> chain, work = pack_arm(arm), chain_work(arm.n)
    >>> q, dq, gravity = np.array(UR5E_HOME), np.full(6, 0.5), np.array([0.0, 0.0, -9.81])
    >>> M, bias, g, J, Jdot_qdot = np.zeros((6, 6)), np.zeros(6), np.zeros(6), np.zeros((6, 6)), np.zeros(6)
    >>> arm_terms(chain, q, dq, gravity, work, M, bias, g, J, Jdot_qdot)
    >>> ref = arm.terms(q, dq, (0.0, 0.0, -9.81))
    >>> bool(np.allclose(M, ref.M, rtol=0, atol=1e-12) and np.allclose(bias, ref.C @ dq + ref.g, rtol=0, atol=1e-12))
    True
    >>> bool(np.allclose(J, ref.J, rtol=0, atol=1e-12) and np.allclose(Jdot_qdot, ref.Jdot_qdot, rtol=0, atol=1e-12))
    True
    """
    workspace = arm._ws  # the arm's Pinocchio model and tip frame id (coopmanip.model.urdf._Workspace)
    return pack_chain(workspace.model, workspace.frame)
