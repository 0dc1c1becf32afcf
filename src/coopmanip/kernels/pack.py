"""Model values into the named array layouts of :mod:`coopmanip.kernels.layout`, and lanes into blocks.

Systems and disturbances are packed here (one lane per value); each position law and
the cooperative controller pack themselves (``law.pack()``, ``controller.pack()``).
"""

from __future__ import annotations

from typing import NamedTuple, Sequence, TypeVar

import numpy as np

from coopmanip.kernels.layout import (
    ControllerArrays,
    DisturbanceArrays,
    FaultArrays,
    FaultRecovery,
    Horizon,
    SensorArrays,
    SystemArrays,
)
from coopmanip.model.system import CooperativeSystem
from coopmanip.plant import NEVER, ActuatorFault, WindowedSineDisturbance, first_control_step

__all__ = ["pack_systems", "pack_disturbances", "pack_sensors", "pack_fault_lanes", "no_faults", "no_recovery",
           "make_horizon", "to_blocks", "from_blocks"]

T = TypeVar("T", bound=NamedTuple)


def _check_planar_3r(system: CooperativeSystem) -> None:
    if any(a.n != 3 for a in system.arms) or system.n != 3:
        raise ValueError("the compiled closed loop needs planar 3-joint arms (n = 3); use engine='reference'")


def pack_systems(systems: Sequence[CooperativeSystem]) -> SystemArrays:
    """One lane per system; all must have the same number of arms."""
    first = systems[0]
    m, L = first.m, len(systems)
    _check_planar_3r(first)
    f = {name: np.zeros((m, 3, L)) for name in ("base", "lengths", "com", "masses", "inertias", "viscous",
                                                "coulomb", "grasp", "deadzone")}
    H = np.zeros((m, 3, 3, L))
    vs = np.zeros((m, L))
    cs = np.zeros((m, 2, L))
    mass, inertia, gravity = np.zeros(L), np.zeros(L), np.zeros((2, L))
    for l, system in enumerate(systems):
        if system.m != m:
            raise ValueError(f"systems: lane {l} has {system.m} arms, lane 0 has {m}")
        _check_planar_3r(system)
        for i, (arm, grasp) in enumerate(zip(system.arms, system.obj.grasps)):
            for name, values in (("base", arm.base), ("lengths", arm.lengths), ("com", arm.com),
                                 ("masses", arm.masses), ("inertias", arm.inertias), ("viscous", arm.viscous),
                                 ("coulomb", arm.coulomb), ("grasp", grasp), ("deadzone", arm.deadzone)):
                f[name][i, :, l] = values
            H[i, :, :, l] = arm.H
            vs[i, l] = arm.coulomb_velocity
            cs[i, :, l] = np.cos(grasp[2]), np.sin(grasp[2])
        mass[l], inertia[l] = system.obj.mass, system.obj.inertia
        gravity[:, l] = system.gravity
    return SystemArrays(f["base"], f["lengths"], f["com"], f["masses"], f["inertias"], H, f["viscous"], f["coulomb"],
                        vs, f["grasp"], cs, mass, inertia, gravity, f["deadzone"])


def pack_disturbances(disturbances: Sequence[WindowedSineDisturbance | None], n_q: int) -> DisturbanceArrays:
    """One lane per disturbance (``None``: no disturbance)."""
    L = len(disturbances)
    a, w, c, s = (np.zeros((n_q, L)) for _ in range(4))
    center, width = np.zeros(L), np.ones(L)
    for l, d in enumerate(disturbances):
        if d is None:
            continue
        if not isinstance(d, WindowedSineDisturbance):
            raise ValueError("plant.disturbance: the compiled closed loop needs a WindowedSineDisturbance; "
                             "use engine='reference' for an arbitrary callable")
        if len(d.amplitude) != n_q:
            raise ValueError(f"disturbance: {len(d.amplitude)} joints, the system has n_q = {n_q}")
        a[:, l], w[:, l] = d.amplitude, d.frequency
        c[:, l], s[:, l] = np.cos(d.phase), np.sin(d.phase)
        center[l], width[l] = d.center, d.width
    return DisturbanceArrays(a, w, c, s, center, width)


def pack_sensors(sigmas, seeds, model=(0.0, 0.0, 0.0)) -> SensorArrays:
    """``sigmas`` (L, 3): σ_q, σ_dq, σ_h per lane; ``seeds`` (L,) non-negative integers; ``model``
    (3,) or (L, 3): encoder step (rad per count, 0: continuous), the velocity filter's and the
    wrench filter's low-pass coefficients (0: off), as :meth:`coopmanip.simulation.SensorModel.coefficients`."""
    sigmas = np.asarray(sigmas, dtype=float).reshape(-1, 3)
    seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
    if np.any(seeds < 0):
        raise ValueError(f"seed: sensor-noise seeds must be ≥ 0, got {int(seeds.min())}")
    model = np.broadcast_to(np.asarray(model, dtype=float).reshape(-1, 3), (sigmas.shape[0], 3))
    if np.any(model < 0) or np.any(model[:, 1:] > 1):
        raise ValueError("sensors: encoder step must be ≥ 0 and filter coefficients in [0, 1]")
    # copies, never views of the read-only broadcast: one lane and a block of lanes then have the same array
    # types, so the closed loop is compiled once for single runs and campaigns (not once per writeability)
    return SensorArrays(*(np.array(sigmas[:, k]) for k in range(3)), np.array(seeds),
                        *(np.array(model[:, k]) for k in range(3)))


def pack_fault_lanes(faults: Sequence[ActuatorFault | None], switch_times: Sequence[float], dt: float) -> FaultArrays:
    """One lane per fault (``None``: none) and the time its controller switches (``inf``: never)."""
    joint = np.array([-1 if f is None else int(f.joint) for f in faults], dtype=np.int64)
    fault_step = np.array([NEVER if f is None else first_control_step(f.time, dt) for f in faults], dtype=np.int64)
    switch_step = np.array([first_control_step(t, dt) for t in switch_times], dtype=np.int64)
    return FaultArrays(joint, fault_step, switch_step)


def no_faults(lanes: int) -> FaultArrays:
    """No actuator fault in any of ``lanes`` lanes."""
    never = np.full(lanes, NEVER, dtype=np.int64)
    return FaultArrays(np.full(lanes, -1, dtype=np.int64), never, never.copy())


def no_recovery(ctrl: ControllerArrays) -> FaultRecovery:
    """The recovery of a controller that never switches: itself (evaluated by no lane)."""
    return FaultRecovery(ctrl, np.arange(ctrl.controlled.shape[0], dtype=np.int64))


def make_horizon(*, dt: float, steps: int, r_steps: int, substeps: int, max_speed: float, rho_bound, rate_bound,
                 x0, q0, measured_indexes: bool = False) -> Horizon:
    return Horizon(float(dt), int(steps), int(r_steps), int(substeps), float(max_speed),
                   np.asarray(rho_bound, float).copy(), np.asarray(rate_bound, float).copy(),
                   np.asarray(x0, float).copy(), np.asarray(q0, float).copy(), bool(measured_indexes))


def to_blocks(arrays: T, block: int) -> tuple[T, np.ndarray]:
    """Cut the lane axis (last) of every field into blocks: ``(..., L)`` → ``(n_blocks, ..., block)``.

    The last block is padded by repeating the last lane. Returns the blocked tuple and the
    number of real lanes per block.
    """
    L = arrays[0].shape[-1]
    nblk = -(-L // block)
    take = np.minimum(np.arange(nblk * block), L - 1)
    fields = []
    for a in arrays:
        b = np.asarray(a)[..., take].reshape(*a.shape[:-1], nblk, block)
        fields.append(np.ascontiguousarray(np.moveaxis(b, -2, 0)))
    counts = np.minimum(block, L - block * np.arange(nblk)).astype(np.int64)
    return type(arrays)(*fields), counts


def from_blocks(arrays: T, lanes: int) -> T:
    """Inverse of :func:`to_blocks` for results: ``(n_blocks, ..., block)`` → ``(..., lanes)``."""
    fields = []
    for a in arrays:
        b = np.moveaxis(a, 0, -2)
        fields.append(np.ascontiguousarray(b.reshape(*b.shape[:-2], -1)[..., :lanes]))
    return type(arrays)(*fields)
