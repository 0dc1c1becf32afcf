"""Digital cooperative controller: position law + squeeze-force integral law (paper §2.3).

The controller reads only sensors (joint encoders, end-effector wrench sensors)
and uses only the nominal model. ``τ = τ_P + τ_S`` (§2.2): ``τ_P`` from the
position law through the full inverse dynamics (eq. 6 / 11), ``τ_S`` from the
squeeze integral law (eq. 13 / 15–16). The integral of the squeeze error is state
that the simulator carries (``ControllerState``), not a hidden attribute.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from coopmanip.controllers.compensation import FrictionCompensation, compensation_torque
from coopmanip.forces import (
    MAX_PARTITION_CONDITION,
    SqueezePartition,
    check_redundant_passive,
    object_wrenches,
    object_wrenches_at,
    position_torques,
    split_wrench,
    squeeze_coordinates,
    squeeze_partition,
    squeeze_pseudo_inverse,
    squeeze_torques,
)
from coopmanip.kernels.layout import ControllerArrays
from coopmanip.model.redundancy import PostureLaw, posture_acceleration
from coopmanip.model.system import (
    CooperativeSystem,
    SystemError_,
    chain_terms,
    object_state,
    reduced_dynamics,
    spatial_chain,
)
from coopmanip.task import QuinticTask

if TYPE_CHECKING:
    from coopmanip.model.spatial_chain import SpatialChain

__all__ = ["Measurement", "SqueezeLaw", "CooperativeController", "ControlOutput", "PositionLaw"]


@dataclass(frozen=True)
class Measurement:
    """What the sensors give at a control instant: encoders and wrench sensors."""

    t: float
    q: np.ndarray
    dq: np.ndarray
    h: np.ndarray  # (m, n) measured end-effector wrenches


class PositionLaw(Protocol):
    def acceleration(self, e, de, ddx_d, dyn, dx_o) -> np.ndarray: ...

    def pack(self): ...


@dataclass(frozen=True)
class SqueezeLaw:
    """Integral squeeze-force law, eq. (13) / (15): ``λ_c = λ^d + K_i ∫ (λ^d − λ) dt``.

    ``desired`` has n(m−1) values (fully actuated, ``λ_S``) or n_e values
    (underactuated, ``λ_Sc``); ``gain`` is the diagonal of ``K_i`` (paper: 0.9).
    """

    gain: np.ndarray
    desired: np.ndarray
    partition: SqueezePartition | None = None  # set for underactuated systems


@dataclass(frozen=True)
class ControlOutput:
    tau: np.ndarray  # commanded joint torques (zero at passive joints)
    integral: np.ndarray  # next squeeze-integral state
    x_o: np.ndarray  # object state estimated from the encoders
    dx_o: np.ndarray
    lam: np.ndarray  # measured controlled squeeze components


@dataclass(frozen=True)
class CooperativeController:
    """Position law + optional squeeze law, sampled every ``dt`` with zero-order hold."""

    system: CooperativeSystem  # nominal model
    task: QuinticTask
    law: PositionLaw
    squeeze: SqueezeLaw | None
    dt: float
    name: str = "controller"
    compensation: FrictionCompensation | None = None  # friction feedforward (SPEC §6); None: none
    posture: PostureLaw | None = None  # redundant arms' null-space posture law; None: the self-motion is free
    _controlled: tuple[int, ...] = field(init=False, repr=False, compare=False)
    _chain: SpatialChain | None = field(init=False, repr=False, compare=False)
    _arrays: tuple = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self) -> None:
        sys_ = self.system
        # spatial systems of URDF arms: the chain terms through Pinocchio and compiled algebra (same results)
        object.__setattr__(self, "_chain", spatial_chain(sys_))
        if self.squeeze is None:
            controlled = ()
        elif sys_.n_passive == 0:
            controlled = tuple(range(sys_.n_squeeze))
        else:
            if sys_.n_e == 0:
                raise SystemError_(
                    f"controller.squeeze: no controllable squeeze component (n_e = 0: n_a = {sys_.n_active} "
                    f"is not > n = {sys_.n}); set squeeze control off"
                )
            x0 = self.task.reference(0.0)[0]
            part = squeeze_partition(
                sys_, None if self.squeeze.partition is None else self.squeeze.partition.uncontrolled,
                terms=chain_terms(sys_, x0, np.zeros(sys_.n)),
            )
            object.__setattr__(self, "squeeze", SqueezeLaw(self.squeeze.gain, self.squeeze.desired, part))
            controlled = part.controlled
        if self.squeeze is not None:
            k = len(controlled)
            for name in ("gain", "desired"):
                v = np.broadcast_to(np.asarray(getattr(self.squeeze, name), float), (k,)).copy()
                object.__setattr__(self.squeeze, name, v)
        object.__setattr__(self, "_controlled", controlled)
        if sys_.redundant and sys_.n_passive:  # generalised eq. (11): its rank condition at the task's start
            check_redundant_passive(sys_, chain_terms(sys_, self.task.reference(0.0)[0], np.zeros(sys_.n)))
        comp = self.compensation
        if comp is not None:
            if comp.viscous.size != sys_.n_q:
                raise SystemError_(f"controller.compensation: {comp.viscous.size} joints, the system has "
                                   f"n_q = {sys_.n_q}")
            passive = np.asarray(sys_.passive, bool)  # no actuator, no compensation
            object.__setattr__(self, "compensation", FrictionCompensation(
                np.where(passive, 0.0, comp.viscous), np.where(passive, 0.0, comp.coulomb), comp.coulomb_velocity,
                comp.velocity))
        if self._chain is not None:
            self._set_arrays()

    def _set_arrays(self) -> None:
        """The constants of the compiled step: passive mask, ``(Â Âᵀ)⁻¹ Â``, controlled and uncontrolled indices."""
        sq = self.squeeze
        unc = () if sq is None or sq.partition is None else sq.partition.uncontrolled
        object.__setattr__(self, "_arrays", (
            np.array(self.system.passive, dtype=np.bool_), squeeze_pseudo_inverse(self.system),
            np.array(self._controlled, dtype=np.int64), np.array(unc, dtype=np.int64)))

    def __getstate__(self) -> dict:
        """Pickled without the chain's workspace (rebuilt on unpickling)."""
        return {k: v for k, v in self.__dict__.items() if k not in ("_chain", "_arrays")}

    def __setstate__(self, state: dict) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)
        chain = spatial_chain(self.system)
        object.__setattr__(self, "_chain", chain)
        if chain is not None:
            self._set_arrays()

    def object_wrenches(self, x_o, q, h) -> np.ndarray:
        """``h_o = J_oqᵀ h`` on the controller's model: measured wrenches ``h`` (m × n) moved to the
        object's COM at the estimated pose ``x_o`` (the grasp maps alone; ``q``, the encoders, is not needed)."""
        if self._chain is not None:
            return self._chain.object_wrenches(x_o, h)
        return object_wrenches_at(self.system, x_o, h)

    def initial_integral(self) -> np.ndarray:
        return np.zeros(len(self._controlled))

    @property
    def controlled(self) -> tuple[int, ...]:
        """Indices of the squeeze components under the integral law (λ_S, or λ_Sc when underactuated)."""
        return self._controlled

    def pack(self) -> ControllerArrays:
        """The compiled closed loop's form of this controller (:class:`~coopmanip.kernels.layout.ControllerArrays`)."""
        ints = lambda v: np.array(v, dtype=np.int64).reshape(-1)  # noqa: E731
        sq = self.squeeze
        unc = () if sq is None or sq.partition is None else sq.partition.uncontrolled
        task = self.task
        fc = self.compensation
        n_q = self.system.n_q
        return ControllerArrays(
            law=self.law.pack(), x_start=np.array(task.x_start, float), x_end=np.array(task.x_end, float),
            duration=float(task.duration), dt=float(self.dt), squeeze_on=sq is not None,
            controlled=ints(self._controlled), uncontrolled=ints(unc),
            passive=ints(np.flatnonzero(self.system.passive)),
            squeeze_gain=np.array(() if sq is None else sq.gain, float).reshape(-1),
            squeeze_desired=np.array(() if sq is None else sq.desired, float).reshape(-1),
            fc_viscous=np.zeros(n_q) if fc is None else fc.viscous.copy(),
            fc_coulomb=np.zeros(n_q) if fc is None else fc.coulomb.copy(),
            fc_velocity=0.01 if fc is None else float(fc.coulomb_velocity),
            fc_measured=fc is not None and fc.velocity == "measured",
        )

    def step(self, meas: Measurement, integral: np.ndarray, *, reference=None) -> ControlOutput:
        """One control instant: sensors in, torques out.

        ``reference``: the task's ``(x_o^d, ẋ_o^d, ẍ_o^d)`` at ``meas.t`` when the caller has it
        (the simulator evaluates the task at every control instant at once); else evaluated here.
        """
        if self._chain is not None:
            return self._step_spatial(meas, integral, self.task.reference(meas.t) if reference is None else reference)
        sys_ = self.system
        x_o, dx_o = object_state(sys_, meas.q, meas.dq)
        # joints by IK, on the branch nearest the encoders (a redundant arm's self-motion: the encoders')
        terms = chain_terms(sys_, x_o, dx_o, q=meas.q, dq_near=meas.dq)
        x_d, dx_d, ddx_d = self.task.reference(meas.t) if reference is None else reference
        e, de = x_o - x_d, dx_o - dx_d
        dyn = reduced_dynamics(terms)
        ddx_c = self.law.acceleration(e, de, ddx_d, dyn, dx_o)
        tau = position_torques(sys_, terms, ddx_c, posture_acceleration(self.posture, terms.q, terms.dq))
        lam = np.zeros(0)
        if self.squeeze is not None:
            h_oS, _ = split_wrench(sys_, object_wrenches(terms, meas.h))
            lam = squeeze_coordinates(sys_, h_oS)[list(self._controlled)]
            lam_c = self.squeeze.desired + self.squeeze.gain * integral
            tau_S, _ = squeeze_torques(sys_, terms, lam_c, self.squeeze.partition)
            tau = tau + tau_S
            integral = integral + self.dt * (self.squeeze.desired - lam)
        if self.compensation is not None:
            comp = self.compensation
            w = meas.dq if comp.velocity == "measured" else terms.B[sys_.n:] @ dx_d
            tau = tau + compensation_torque(comp, w, sys_.passive)
        return ControlOutput(tau, integral, x_o, dx_o, lam)

    def _step_spatial(self, meas: Measurement, integral: np.ndarray, reference) -> ControlOutput:
        """:meth:`step` for a spatial system of URDF arms: the same equations on the chain's per-arm blocks
        (:meth:`~coopmanip.model.spatial_chain.SpatialChain.reduced`, the compiled torques of
        :mod:`coopmanip.controllers.spatial_kernels`); the law as in :meth:`step`."""
        from coopmanip.controllers.spatial_kernels import position_torques as compiled_position_torques
        from coopmanip.controllers.spatial_kernels import squeeze as compiled_squeeze

        chain = self._chain
        passive, P, controlled, uncontrolled = self._arrays
        x_o, dx_o = chain.object_state(meas.q, meas.dq)
        rc = chain.reduced(x_o, dx_o, meas.q)  # joints by IK, on the branch nearest the encoders
        x_d, dx_d, ddx_d = reference
        ddx_c = np.asarray(self.law.acceleration(x_o - x_d, dx_o - dx_d, ddx_d, rc.dyn, dx_o), dtype=float)
        tau = np.empty(len(passive))
        if not compiled_position_torques(ddx_c, dx_o, rc.dq, rc.arms, rc.blocks, passive, tau):
            raise np.linalg.LinAlgError("Singular matrix")
        lam = np.zeros(0)
        sq = self.squeeze
        if sq is not None:
            lam_c = sq.desired + sq.gain * integral
            tau_S, lam_S, lam = np.empty(len(passive)), np.empty(P.shape[0]), np.empty(len(controlled))
            cond = compiled_squeeze(x_o, chain.grasp_points, np.ascontiguousarray(meas.h, dtype=float), rc.D, P,
                                    controlled, uncontrolled, passive, lam_c, tau_S, lam_S, lam)
            if not cond < MAX_PARTITION_CONDITION:
                raise SystemError_(
                    f"squeeze.uncontrolled = {list(uncontrolled)}: these components cannot follow the passive joints "
                    f"at this pose (eq. 14 has condition number {cond:.2g}); choose another set"
                )
            tau = tau + tau_S
            integral = integral + self.dt * (sq.desired - lam)
        if self.compensation is not None:
            comp = self.compensation
            w = meas.dq if comp.velocity == "measured" else np.einsum("ijk,k->ij", rc.B, dx_d).reshape(-1)
            tau = tau + compensation_torque(comp, w, self.system.passive)
        return ControlOutput(tau, integral, x_o, dx_o, lam)
