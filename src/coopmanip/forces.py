"""Orthogonal split of end-effector wrenches into motion and squeeze parts (paper §2).

``h_o = J_oqᵀ h`` is the stack of end-effector wrenches moved to the object's COM
(world axes; ``h_o,i = [f_i; m_i + r_i × f_i]`` in space, SPEC §5);
``Aᵀ = [I_n … I_n]`` sums them into the resultant ``Aᵀ h_o``. The squeeze subspace
``X_S = null(Aᵀ)`` has dimension n(m − 1) and ``h_o = h_oS + h_oM`` with
``h_oS ∈ X_S`` and ``h_oM ⊥ X_S``. The resultant enters the object's equation as the
generalised force ``Wᵀ Aᵀ h_o`` conjugate to ``ẋ_o`` (:func:`generalized_object_force`;
``Wᵀ = I`` in the plane, ``blockdiag(I, Eᵀ)`` in space), so the object part
``τ_v1`` of eqs. (6)/(11) is a generalised force and ``W⁻ᵀ τ_v1`` the resultant wrench.

Sign convention (SPEC §2). With ``J_i = −J_tip,i``, eqs. (6) and (11) hold as
printed. Eq. (13) as printed, ``τ_S = Dᵀ h_oS`` with ``D = J_oq⁻¹ J``, would
produce the opposite squeeze in a plant that obeys eq. (3); we therefore use
``D = J_oq⁻¹ J_tip = −J_oq⁻¹ J``, with which a commanded squeeze ``Âᵀ λ_S``
is exactly the squeeze the plant shows, sign included (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coopmanip.model.system import ChainTerms, CooperativeSystem, SystemError_, system_constant

__all__ = [
    "resultant_matrix",
    "squeeze_basis",
    "object_wrenches",
    "object_wrenches_at",
    "generalized_object_force",
    "resultant_wrench",
    "split_wrench",
    "squeeze_coordinates",
    "squeeze_pseudo_inverse",
    "squeeze_matrix",
    "SqueezePartition",
    "squeeze_partition",
    "position_torques",
    "squeeze_torques",
    "redundant_passive_matrix",
    "check_redundant_passive",
]


def resultant_matrix(system: CooperativeSystem) -> np.ndarray:
    """``A`` of §2.1, with ``Aᵀ = [I_n I_n … I_n]`` (n × nm)."""
    return np.tile(np.eye(system.n), (system.m, 1))


def squeeze_basis(system: CooperativeSystem) -> np.ndarray:
    """``Âᵀ`` (nm × n(m−1)): a basis of the squeeze subspace ``null(Aᵀ)`` (§2.3).

    Column block j is ``e_j − e_{j+1}`` (arm j against arm j + 1); for m = 2 this is
    ``[I; −I]`` and ``λ_S = ½ (h_o1 − h_o2)``.
    """
    n, m = system.n, system.m
    At = np.zeros((n * m, n * (m - 1)))
    for j in range(m - 1):
        At[j * n : (j + 1) * n, j * n : (j + 1) * n] = np.eye(n)
        At[(j + 1) * n : (j + 2) * n, j * n : (j + 1) * n] = -np.eye(n)
    return At


def _tile(v, m: int) -> np.ndarray:
    """``[v; v; …]`` (m copies), i.e. ``A v``."""
    out = np.empty((m, v.shape[0]))
    out[:] = v
    return out.reshape(-1)


def _passive(system: CooperativeSystem) -> np.ndarray:
    return system_constant(system, "passive", lambda s: s.passive)


def _squeeze_basis(system: CooperativeSystem) -> np.ndarray:
    return system_constant(system, "squeeze_basis", squeeze_basis)


def object_wrenches(terms: ChainTerms, h) -> np.ndarray:
    """``h_o = J_oqᵀ h``: each end-effector wrench moved to the object's COM."""
    return terms.J_oq.T @ np.ravel(h)


def object_wrenches_at(system: CooperativeSystem, x_o, h) -> np.ndarray:
    """``h_o = J_oqᵀ h`` at the object pose ``x_o``: :func:`object_wrenches` from the grasp maps ``G_i(x_o)`` alone
    (the transport needs no joints)."""
    h = np.asarray(h, dtype=float).reshape(system.m, system.n)
    return np.concatenate([system.obj.grasp_map(x_o, i).T @ h[i] for i in range(system.m)])


def generalized_object_force(terms: ChainTerms, h_o) -> np.ndarray:
    """``Wᵀ Aᵀ h_o``: the generalised force on ``ẋ_o`` of COM wrenches ``h_o`` (SPEC §5).

    Equal to ``J_oᵀ h`` of eq. (4) for ``h_o = J_oqᵀ h`` (``J_o = J_oq (1 ⊗ W)``).
    """
    n = terms.W.shape[0]
    return terms.W.T @ np.asarray(h_o, dtype=float).reshape(-1, n).sum(axis=0)


def resultant_wrench(terms: ChainTerms, tau_v1) -> np.ndarray:
    """``W⁻ᵀ τ_v1``: the resultant wrench at the COM whose generalised force is ``τ_v1`` (SPEC §5)."""
    return np.linalg.solve(terms.W.T, tau_v1)


def split_wrench(system: CooperativeSystem, h_o) -> tuple[np.ndarray, np.ndarray]:
    """Orthogonal decomposition ``h_o = h_oS + h_oM`` (§2.1); returns ``(h_oS, h_oM)``.

    ``h_oM = A (AᵀA)⁻¹ Aᵀ h_o``: with ``Aᵀ = [I … I]``, ``AᵀA = m I``, so every block of
    ``h_oM`` is the mean of the m wrenches.
    """
    h_o = np.asarray(h_o, dtype=float)
    h_oM = _tile(h_o.reshape(system.m, system.n).sum(axis=0) / system.m, system.m)
    return h_o - h_oM, h_oM


def squeeze_pseudo_inverse(system: CooperativeSystem) -> np.ndarray:
    """``(Â Âᵀ)⁻¹ Â`` (n(m−1) × nm, read-only): ``λ_S`` from ``h_oS``, formed once per system."""
    def pseudo_inverse(s):
        At = squeeze_basis(s)
        return np.linalg.solve(At.T @ At, At.T)

    return system_constant(system, "squeeze_pseudo_inverse", pseudo_inverse)


def squeeze_coordinates(system: CooperativeSystem, h_oS) -> np.ndarray:
    """``λ_S`` with ``h_oS = Âᵀ λ_S`` (least squares, exact for ``h_oS ∈ X_S``): ``(Â Âᵀ)⁻¹ Â h_oS``."""
    return squeeze_pseudo_inverse(system) @ h_oS


def squeeze_matrix(terms: ChainTerms) -> np.ndarray:
    """``D(x_o) = J_oq⁻¹ J_tip`` (eq. 13, with the sign fixed as in the module docstring).

    Kept with ``terms`` once formed (derived data: eqs. (6), (11) and (13)–(16) at one state share it).
    """
    D = terms.__dict__.get("_squeeze_matrix")
    if D is None:
        # J_oq and J are block diagonal (one n × n block per arm): one batched solve of the blocks
        # (partial pivoting never leaves a block, so this is the LU of the whole matrix)
        J_oq, J = terms.J_oq, terms.J
        n = np.shape(terms.x_o)[0]
        m = J_oq.shape[0] // n
        arms = np.arange(m)
        D = np.zeros(J.shape)
        if J.shape[1] == n * m:
            D.reshape(m, n, m, n)[arms, :, arms, :] = np.linalg.solve(J_oq.reshape(m, n, m, n)[arms, :, arms, :],
                                                                     -J.reshape(m, n, m, n)[arms, :, arms, :])
        else:  # redundant arms: J's blocks are n × n_i; each arm's rows are nonzero in its own columns only
            for i in arms:
                rows = slice(n * i, n * (i + 1))
                D[rows] = np.linalg.solve(J_oq[rows, rows], -J[rows])
        D.setflags(write=False)
        object.__setattr__(terms, "_squeeze_matrix", D)
    return D


@dataclass(frozen=True)
class SqueezePartition:
    """Which components of ``λ_S`` are controlled (``λ_Sc``, n_e of them) and which follow (``λ_Sn``)."""

    controlled: tuple[int, ...]
    uncontrolled: tuple[int, ...]


#: Largest condition number of ``D_pᵀ Âᵀ`` restricted to the uncontrolled components for
#: which ``λ_Sn`` is still computed (eq. 14); beyond it the split is numerically meaningless.
MAX_PARTITION_CONDITION = 1e8


def _passive_squeeze_block(system: CooperativeSystem, terms: ChainTerms) -> np.ndarray:
    """``D_pᵀ Âᵀ``: how each squeeze component loads the passive joints (eq. 14)."""
    return (squeeze_matrix(terms).T @ _squeeze_basis(system))[_passive(system)]


def squeeze_partition(system: CooperativeSystem, uncontrolled=None, terms: ChainTerms | None = None) -> SqueezePartition:
    """Which components of ``λ_S`` follow from the passive joints (``λ_Sn``, one per passive joint).

    Default preference: moments first (§6.2: "the component ... referring to the
    momentum applied to the object will not be controlled"), then forces. With
    ``terms`` (a pose of the chain), the first preferred set whose block of
    ``D_pᵀ Âᵀ`` is well conditioned is taken, and an explicit set is checked;
    a set for which eq. (14) cannot be solved is refused with the reason.
    """
    from itertools import combinations

    n_s, n_p = system.n_squeeze, system.n_passive
    Dp = None if terms is None or n_p == 0 else _passive_squeeze_block(system, terms)
    if uncontrolled is None:
        moment = system.obj.moment_components
        moments = [j for j in range(n_s) if j % system.n in moment]
        forces = [j for j in range(n_s) if j % system.n not in moment]
        order = moments + forces
        if Dp is None:
            uncontrolled = order[:n_p]
        else:
            rank = {j: r for r, j in enumerate(order)}
            candidates = sorted(combinations(range(n_s), n_p), key=lambda c: sorted(rank[j] for j in c))
            uncontrolled = next((c for c in candidates if np.linalg.cond(Dp[:, list(c)]) < MAX_PARTITION_CONDITION), None)
            if uncontrolled is None:
                raise SystemError_(
                    "squeeze.uncontrolled: no set of squeeze components can follow the passive joints at this pose "
                    "(eq. 14 is singular for every choice); switch squeeze control off"
                )
    uncontrolled = tuple(sorted(int(j) for j in uncontrolled))
    if len(uncontrolled) != n_p or len(set(uncontrolled)) != n_p or any(not 0 <= j < n_s for j in uncontrolled):
        raise SystemError_(
            f"squeeze.uncontrolled: need {n_p} distinct indices in [0, {n_s}) (one per passive joint), got {uncontrolled}"
        )
    if Dp is not None:
        cond = np.linalg.cond(Dp[:, list(uncontrolled)])
        if not cond < MAX_PARTITION_CONDITION:
            raise SystemError_(
                f"squeeze.uncontrolled = {list(uncontrolled)}: these components cannot follow the passive joints "
                f"(eq. 14 has condition number {cond:.2g}); choose another set"
            )
    controlled = tuple(j for j in range(n_s) if j not in uncontrolled)
    return SqueezePartition(controlled, uncontrolled)


def position_torques(system: CooperativeSystem, terms: ChainTerms, ddx_c, posture=None) -> np.ndarray:
    """Joint torques that give the object acceleration ``ẍ_c`` with zero passive torque.

    ``τ_v = M θ̈_c + C θ̇ + g`` with ``θ̈_c = B ẍ_c + Ḃ ẋ_o`` (full inverse dynamics,
    SPEC §2); with redundant arms ``θ̈_c = B ẍ_c + θ̈_bias + [0; N ζ]``, ``ζ`` the ``posture`` law's
    self-motion acceleration (:mod:`coopmanip.model.redundancy`: ``M N ζ`` moves no tip, so it changes
    neither ``ẍ_o`` nor the wrenches). Fully actuated, eq. (6): ``h_oM = (Aᵀ)⁺ W⁻ᵀ τ_v1`` and
    ``τ = τ_v2 − Jᵀ J_oq⁻ᵀ h_oM``. Underactuated, eq. (11):
    ``h_oM = [Aᵀ; J_pᵀ J_oq⁻ᵀ]⁺ [W⁻ᵀ τ_v1; τ_v3]`` and ``τ_P = P_APᵀ [τ_a; 0]``.
    ``W⁻ᵀ τ_v1`` (:func:`resultant_wrench`) is the resultant wrench at the COM: the
    paper's ``τ_v1 = Aᵀ h_oM`` read in Euler-rate coordinates is ``Wᵀ Aᵀ h_oM``
    (SPEC §5; ``W = I`` in the plane); scaling those rows leaves the solution set, and
    so the minimum-norm solution, unchanged. Returns the stacked joint torques (zero at
    passive joints, exactly).
    """
    n = system.n
    theta_dot = np.concatenate([terms.dx_o, terms.dq])
    bias = terms.Bdot @ terms.dx_o if terms.theta_ddot_bias is None else terms.theta_ddot_bias
    theta_ddot = terms.B @ ddx_c + bias
    if posture is not None and terms.N is not None:
        theta_ddot[n:] += terms.N @ posture
    tau_v = terms.M @ theta_ddot + terms.C @ theta_dot + terms.g
    tau_v1, tau_q = tau_v[:n], tau_v[n:]
    resultant = resultant_wrench(terms, tau_v1)
    JT_Joq_invT = -squeeze_matrix(terms).T  # Jᵀ J_oq⁻ᵀ = −Dᵀ  (n_q × nm)
    passive = _passive(system)
    if not passive.any():
        h_oM = _tile(resultant / system.m, system.m)  # A (AᵀA)⁻¹ W⁻ᵀτ_v1, AᵀA = m I
    elif terms.N is not None:  # redundant arms: eq. (11) with the self-motion acceleration as unknowns too
        lhs = redundant_passive_matrix(system, terms)
        rhs = np.concatenate([resultant, tau_q[passive]])
        sol = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        h_oM, delta = sol[: lhs.shape[1] - system.n_q], sol[lhs.shape[1] - system.n_q:]
        tau_q = tau_q + _null_inertia(terms) @ delta
    else:
        A = system_constant(system, "resultant_matrix", resultant_matrix)
        lhs = np.vstack([A.T, JT_Joq_invT[passive]])
        rhs = np.concatenate([resultant, tau_q[passive]])
        h_oM = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    tau = tau_q - JT_Joq_invT @ h_oM
    tau[passive] = 0.0
    return tau


def redundant_passive_matrix(system: CooperativeSystem, terms: ChainTerms) -> np.ndarray:
    """Eq. (11) generalised to redundant arms: ``[Aᵀ 0; Jᵀ_P J_oq⁻ᵀ  −(M N)_P]`` ((n + n_p) × (nm + n_q)), whose
    unknowns are the motion wrenches ``h_oM`` and a self-motion acceleration ``δ`` (applied as ``N δ``, so it moves
    no tip): the resultant gives the object's acceleration, and the passive joints' torque
    ``[τ_v2 + M N δ − Jᵀ J_oq⁻ᵀ h_oM]_P`` is zero. A passive set is admissible where this matrix has full row rank
    n + n_p (:func:`check_redundant_passive`)."""
    passive = _passive(system)
    n = system.n
    A = system_constant(system, "resultant_matrix", resultant_matrix)
    JT_Joq_invT = -squeeze_matrix(terms).T
    top = np.hstack([A.T, np.zeros((n, system.n_q))])
    return np.vstack([top, np.hstack([JT_Joq_invT[passive], -_null_inertia(terms)[passive]])])


def _null_inertia(terms: ChainTerms) -> np.ndarray:
    """``M N`` (n_q × n_q, the arms' block of M times the null-space projectors): the torque of a self-motion
    acceleration. Kept with ``terms`` once formed, as :func:`squeeze_matrix` is."""
    M_N = terms.__dict__.get("_null_inertia")
    if M_N is None:
        n = np.shape(terms.x_o)[0]
        M_N = terms.M[n:, n:] @ terms.N
        M_N.setflags(write=False)
        object.__setattr__(terms, "_null_inertia", M_N)
    return M_N


#: The smallest singular value of :func:`redundant_passive_matrix` (relative to its largest) below which a
#: passive set of redundant arms is refused: the passive torques could not be held at zero.
MIN_PASSIVE_RANK_RATIO = 1e-8


def check_redundant_passive(system: CooperativeSystem, terms: ChainTerms) -> None:
    """:class:`SystemError_` naming the rank condition where the passive joints of redundant arms leave the object
    uncontrollable at ``terms``' pose (:func:`redundant_passive_matrix` of rank below n + n_p)."""
    if not _passive(system).any() or terms.N is None:
        return
    sv = np.linalg.svd(redundant_passive_matrix(system, terms), compute_uv=False)
    if not sv[-1] > MIN_PASSIVE_RANK_RATIO * sv[0]:
        joints = np.flatnonzero(_passive(system)).tolist()
        raise SystemError_(
            f"system.passive: the passive joints {joints} leave the object uncontrollable at the task's start: "
            f"rank [Aᵀ 0; Jᵀ_P J_oq⁻ᵀ −(M N)_P] < n + n_p = {system.n + len(joints)} (generalised eq. 11: neither the "
            "other arms' wrenches nor their self-motion can hold those joints at zero torque); make other joints "
            "passive")


def squeeze_torques(system: CooperativeSystem, terms: ChainTerms, lam_c, partition: SqueezePartition | None = None):
    """Joint torques that add the squeeze ``h_oS = Âᵀ λ_S`` and no motion (eqs. 13–16).

    Fully actuated: ``λ_S = lam_c`` (n(m−1) values), ``τ_S = Dᵀ Âᵀ λ_S``. Underactuated:
    ``lam_c`` is ``λ_Sc`` (n_e values); ``λ_Sn`` follows from ``D_pᵀ Âᵀ λ_S = 0`` (eq. 14)
    and ``τ_Sa = D_aᵀ Âᵀ λ_S`` (eq. 16). Returns ``(τ_S, λ_S)``.
    """
    DT_At = squeeze_matrix(terms).T @ _squeeze_basis(system)  # (n_q × n(m−1))
    passive = _passive(system)
    lam_c = np.atleast_1d(np.asarray(lam_c, dtype=float))
    if not passive.any():
        if lam_c.shape != (system.n_squeeze,):
            raise SystemError_(f"lam_c: expected n(m−1) = {system.n_squeeze} values (λ_S), got {lam_c.size}")
        lam_S = lam_c
    else:
        if system.n_e == 0:
            raise SystemError_(
                f"squeeze control: no controllable squeeze component (n_e = 0 with n_a = {system.n_active}, "
                f"n = {system.n}); switch squeeze control off"
            )
        if lam_c.shape != (system.n_e,):
            raise SystemError_(f"lam_c: expected n_e = {system.n_e} values (λ_Sc), got {lam_c.size}")
        part = partition or squeeze_partition(system, terms=terms)
        c, u = list(part.controlled), list(part.uncontrolled)
        Dp = DT_At[passive]
        cond = np.linalg.cond(Dp[:, u])
        if not cond < MAX_PARTITION_CONDITION:
            raise SystemError_(
                f"squeeze.uncontrolled = {u}: these components cannot follow the passive joints at this pose "
                f"(eq. 14 has condition number {cond:.2g}); choose another set"
            )
        lam_S = np.zeros(system.n_squeeze)
        lam_S[c] = lam_c
        lam_S[u] = np.linalg.solve(Dp[:, u], -Dp[:, c] @ lam_c)
    tau = DT_At @ lam_S
    tau[passive] = 0.0
    return tau, lam_S
