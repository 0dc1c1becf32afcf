"""Quasi-LPV H∞ state feedback by parametric LMIs (paper §3, §4, §6.1; Wu, Yang, Packard & Becker 1996).

The synthesis is three concerns, one module each:

:mod:`.formulation`
    what the problem is: the basis of X(ρ), :class:`LpvOptions`, the grids of P,
    the LMI matrix of eq. (19) and :class:`LpvProblem` (A(ρ) and the basis
    evaluated on the certificate grid, built by :func:`lpv_problem`);
:mod:`.solve`
    the SDP assembled from the Schur complement of (19), the solver calls
    (Clarabel directly, or any cvxpy solver), the back-off and the refinement
    loop: :func:`solve_lpv`, and :func:`synthesize_lpv` = both steps;
:mod:`.certificate`
    eq. (19) re-evaluated with numpy at the solution on the synthesis grid and a
    denser one (:func:`certify`), and the result record :class:`LpvSynthesis`.

No file is read or written here; the disk cache is :mod:`coopmanip.synthesis.cache`.
"""

from typing import TYPE_CHECKING

from coopmanip.synthesis.lpv.certificate import LpvCertificate, LpvSynthesis, certify, restore
from coopmanip.synthesis.lpv.formulation import (
    MAX_SYNTHESIS_BYTES,
    PAPER_BASIS,
    Basis,
    LpvOptions,
    LpvProblem,
    ProblemSize,
    affine_basis,
    check_problem_size,
    constant_basis,
    grid_axes,
    grid_points,
    lmi_blocks,
    lmi_max_eigenvalue,
    lpv_problem,
    paper_basis,
    problem_size,
    sign_combinations,
)

if TYPE_CHECKING:
    from coopmanip.synthesis.lpv.solve import solve_lpv, synthesize_lpv


def __getattr__(name: str):
    """The solver functions, imported on first use (the SDP stack, scipy.sparse and cvxpy, is only
    loaded by a command that solves)."""
    if name in ("solve_lpv", "synthesize_lpv"):
        from coopmanip.synthesis.lpv.solve import solve_lpv, synthesize_lpv

        return {"solve_lpv": solve_lpv, "synthesize_lpv": synthesize_lpv}[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "Basis",
    "LpvCertificate",
    "LpvOptions",
    "LpvProblem",
    "LpvSynthesis",
    "MAX_SYNTHESIS_BYTES",
    "PAPER_BASIS",
    "ProblemSize",
    "affine_basis",
    "certify",
    "check_problem_size",
    "constant_basis",
    "grid_axes",
    "grid_points",
    "lmi_blocks",
    "lmi_max_eigenvalue",
    "lpv_problem",
    "paper_basis",
    "problem_size",
    "restore",
    "sign_combinations",
    "solve_lpv",
    "synthesize_lpv",
]
