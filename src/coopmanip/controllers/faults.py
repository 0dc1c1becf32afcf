"""Actuator failure while the arms hold the object: the controller's side (SPEC §7, paper §1).

At ``t_f`` an actuator stops delivering torque (the plant's side:
:class:`coopmanip.plant.ActuatorFault`); the joint is free and its encoder still reads.
The controller keeps its law until it detects the fault at ``t_f + t_detect``, then
switches to the underactuated law for the new passive set: the same position law,
eq. (11) with ``P_AP`` for the motion force, the squeeze law on ``λ_Sc`` (eqs. 14–16).
The switch is bumpless: the squeeze integral carries over in the components that stay
controlled (:meth:`ControllerSwitch.carry`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw
from coopmanip.kernels.layout import FaultRecovery
from coopmanip.kernels.pack import no_recovery
from coopmanip.model.system import CooperativeSystem, SystemError_
from coopmanip.plant import first_control_step

__all__ = ["ControllerSwitch", "with_passive_joint", "recovery_controller", "carry_map", "pack_recovery"]


def with_passive_joint(system: CooperativeSystem, joint: int) -> CooperativeSystem:
    """``system`` with one more passive joint (``joint``: stacked index, arm 1's first).

    Raises :class:`SystemError_` if the joint is already passive or out of range, or if the
    new passive set leaves fewer active joints than the object has DOF (paper §2.3).
    """
    if not 0 <= joint < system.n_q:
        raise SystemError_(f"fault joint {joint}: the system has joints 0 … {system.n_q - 1}")
    if system.passive[joint]:
        raise SystemError_(f"fault joint {joint}: it is already passive; a fault needs an actuated joint")
    arms = list(system.arms)
    for i, sl in enumerate(system.slices):
        if sl.start <= joint < sl.stop:
            flags = list(arms[i].passive)
            flags[joint - sl.start] = True
            arms[i] = dataclasses.replace(arms[i], passive=tuple(flags))
    return dataclasses.replace(system, arms=tuple(arms))


def carry_map(before: CooperativeController, after: CooperativeController) -> np.ndarray:
    """For each squeeze component ``after`` controls, its position in ``before``'s integral (−1: none)."""
    index = {c: k for k, c in enumerate(before.controlled)}
    return np.array([index.get(c, -1) for c in after.controlled], dtype=np.int64)


def recovery_controller(controller: CooperativeController, joint: int) -> CooperativeController:
    """The controller for the passive set after ``joint`` fails: the same law, task and sampling on the
    nominal model with that joint passive (its friction compensation off); the squeeze law keeps each
    component's gain and set-point where the component stays controlled (a new one takes the mean
    gain and a zero set-point)."""
    system = with_passive_joint(controller.system, joint)
    squeeze = controller.squeeze
    if squeeze is not None and system.n_e == 0:
        raise SystemError_(
            f"fault joint {joint}: after it fails no squeeze component can be controlled (n_e = 0 with "
            f"n_a = {system.n_active}); switch squeeze control off"
        )
    if squeeze is None:
        return dataclasses.replace(controller, system=system, name=f"{controller.name} (after the fault)")
    after = CooperativeController(system, controller.task, controller.law,
                                  SqueezeLaw(float(np.mean(squeeze.gain)), 0.0), controller.dt,
                                  name=f"{controller.name} (after the fault)", compensation=controller.compensation)
    gains, desired = np.array(after.squeeze.gain), np.array(after.squeeze.desired)
    for k, src in enumerate(carry_map(controller, after)):
        if src >= 0:
            gains[k], desired[k] = squeeze.gain[src], squeeze.desired[src]
    return CooperativeController(system, controller.task, controller.law,
                                 SqueezeLaw(gains, desired, after.squeeze.partition), controller.dt, name=after.name,
                                 compensation=controller.compensation)


@dataclass(frozen=True)
class ControllerSwitch:
    """At the first control instant at or after ``time`` (the fault detected, ``t_f + t_detect``) the
    controller becomes ``after``; ``time = inf`` keeps the original law for ever (no detection)."""

    after: CooperativeController
    time: float

    def step(self, dt: float) -> int:
        """The control step at which ``after`` first acts (a large number if never)."""
        return first_control_step(self.time, dt)

    def carry(self, before: CooperativeController, integral) -> np.ndarray:
        """``after``'s initial squeeze integral: ``before``'s value in each component that stays
        controlled, zero in a newly controlled one."""
        integral = np.asarray(integral, float)
        return np.array([integral[k] if k >= 0 else 0.0 for k in carry_map(before, self.after)])



def pack_recovery(controller: CooperativeController, switch: ControllerSwitch | None) -> FaultRecovery:
    """The compiled closed loop's form of the switch (without one: ``controller`` itself, never used)."""
    if switch is None:
        return no_recovery(controller.pack())
    return FaultRecovery(switch.after.pack(), carry_map(controller, switch.after))
