"""Plain-text renderings of the library's results, for the command line (and any terminal).

Each function takes a result object and returns lines or a block of text; none prints.
The design records (:mod:`coopmanip.experiments.synthesis`) are rendered here, beside
their plain-data form ``to_dict()`` for ``summary.json``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from coopmanip.experiments.indexes import Indexes, performance_indexes
from coopmanip.experiments.run import RunResult, lpv_validity
from coopmanip.experiments.synthesis import GameTheoryRecord, LpvRecord, SynthesisRecord
from coopmanip.io.results import ResultsError, SavedRun, WrittenRun

if TYPE_CHECKING:  # the other commands' results: their modules are imported by the commands that make them
    from coopmanip.experiments.build import Design
    from coopmanip.experiments.calibration import CalibrationResult
    from coopmanip.experiments.compare import ScenarioOutcome
    from coopmanip.experiments.registry import ScenarioInfo
    from coopmanip.experiments.reproduce import Reproduction

__all__ = [
    "num",
    "matrix_text",
    "table",
    "indexes_line",
    "validity_text",
    "synthesis_lines",
    "lpv_gain_at_zero",
    "scenario_list_text",
    "design_text",
    "run_text",
    "saved_run_text",
    "comparison_text",
    "reproduction_text",
    "calibration_text",
]


# --- pieces -----------------------------------------------------------------------------------


def num(x, spec: str = ".4g") -> str:
    """``x`` formatted, or "–" for ``None``."""
    return "–" if x is None else format(x, spec)


def matrix_text(a) -> str:
    """``c I``, ``diag(…)``, or the rows of a matrix (continuation rows indented)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 2 and a.shape[0] == a.shape[1] and np.allclose(a, np.diag(np.diag(a))):
        d = np.diag(a)
        return f"{d[0]:.5g} I" if np.allclose(d, d[0]) else "diag(" + ", ".join(f"{v:.5g}" for v in d) + ")"
    rows = ["[" + ", ".join(f"{v:9.4g}" for v in r) + "]" for r in np.atleast_2d(a)]
    return "\n      ".join(rows)


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """Columns padded to their widest cell, a dashed rule under the header."""
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows)]
    fmt = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths)).rstrip()  # noqa: E731
    return "\n".join([fmt(header), fmt(["-" * w for w in widths]), *map(fmt, rows)])


def indexes_line(name: str, ix: Indexes) -> str:
    """The three indexes of paper §6 on one line."""
    return (f"{name}: L2[x~] = {ix.L2_x:.5g}   E[tau] = {ix.E_tau:.5g} N m s   "
            f"E[h_oS] = {ix.E_h_oS:.5g} N s   (t_r = {ix.t_r:g} s)")


def validity_text(v: dict | None) -> str:
    """The ρ/ν check of a quasi-LPV run (:func:`coopmanip.experiments.run.lpv_validity`)."""
    if v is None:
        return "–"
    rho, rate = v["rho_in_P"], v["rate_within_nu"]
    return (f"rho in P: {'yes' if rho['ok'] else 'NO'} (max {100 * rho['max_fraction_of_bound']:.0f} % of bound); "
            f"|rho_dot| <= nu: {'yes' if rate['ok'] else 'NO'} (max {100 * rate['max_fraction_of_bound']:.0f} %)")


def _lpv_gain_lines(syn) -> list[str]:
    """The state feedback at the centre of P as per-coordinate stiffness and damping, where
    u = F x̃ acts on [ė; e] of n coordinates (B2 = [I; 0]): k_p = −F_ii(e), k_d = −F_ii(ė)."""
    n2 = syn.B2.shape[0]
    if n2 % 2 or not np.array_equal(syn.B2, np.vstack([np.eye(n2 // 2), np.zeros((n2 // 2, n2 // 2))])):
        return []
    n = n2 // 2
    F = syn.gain(0.5 * (np.array(syn.options.rho_lower) + np.array(syn.options.rho_upper)))
    kd, kp = -np.diag(F[:, :n]), -np.diag(F[:, n:])
    return [f"  at the centre of P: k_p = {[float(f'{v:.4g}') for v in kp]} 1/s^2, "
            f"k_d = {[float(f'{v:.4g}') for v in kd]} 1/s"]


def synthesis_lines(name: str, record: SynthesisRecord) -> list[str]:
    """A design record: the method, γ, the gains or the LMI certificate (eq. 27 or 19), and how
    ``error_poles`` sized the weights where they did (:func:`pole_sizing_lines`)."""
    return _record_lines(name, record) + pole_sizing_lines(record)


def pole_sizing_lines(record: SynthesisRecord) -> list[str]:
    """``error_poles`` designs: M̄'s range along the task, k_p = ab and k_d = a + b, the weights they give."""
    sz = record.sizing
    if sz is None:
        return []
    a, b = sz.poles
    weights = "   ".join(f"{k} = (b M-bar)^-1 at t = {sz.time:g} s (above)" if np.ndim(v) == 2 else f"{k} = {v:.6g}"
                           for k, v in sz.weights.items())
    return [
        f"  error poles (s + {a:g})(s + {b:g}) on every coordinate: kp = ab = {sz.kp:.6g} 1/s^2, "
        f"kd = a + b = {sz.kd:.6g} 1/s",
        f"  nominal reduced inertia M-bar along the task: diagonal min {_numbers(sz.diag_min)}, max "
        f"{_numbers(sz.diag_max)}; eigenvalues in [{sz.eig_min:.4g}, {sz.eig_max:.4g}] (kg, kg m^2); "
        f"sized at t = {sz.time:g} s",
        f"  weights from the poles: {weights}",
    ]


def _numbers(v) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in np.asarray(v, dtype=float)) + "]"


def _record_lines(name: str, record: SynthesisRecord) -> list[str]:
    if isinstance(record, GameTheoryRecord):
        sol = record.solution
        return [
            f"{name}: nonlinear H-infinity via game theory (eq. 27, Chen, Lee & Feng), gamma = {sol.gamma:g}",
            f"  Q1 = {matrix_text(sol.Q1)}   Q2 = {matrix_text(sol.Q2)}   "
            f"Q12 = {matrix_text(sol.Q12)}   R = {matrix_text(sol.R)}",
            f"  T11 = {matrix_text(sol.T11)}",
            f"  T12 = {matrix_text(sol.T12)}",
            f"  K   = {matrix_text(sol.K)}",
            f"  eq. (27) residual: {sol.riccati_residual:.2e}",
            f"  {sol.gamma_note()}",
        ]
    if isinstance(record, LpvRecord):
        syn = record.synthesis
        cert, opts = syn.certificate, syn.options
        grid = "x".join(str(g) for g in opts.points_per_axis)
        status = ", ".join(syn.solver_status) or "loaded from cache"
        return [
            f"{name}: quasi-LPV H-infinity state feedback (eq. 19), gamma_min = {syn.gamma_min:.5g}, "
            f"gamma = {syn.gamma:.5g} (back-off {opts.backoff:g})",
            f"  X(rho) basis: {', '.join(syn.basis.names)}; grid {grid}, {syn.n_lmis} LMIs; "
            + (f"X >= {syn.epsilon:.3g} I at the grid" if opts.state_scale is None else
               f"D^-1 X D^-1 >= {syn.epsilon:.3g} I at the grid (scaled states, D = diag(state_scale))"),
            f"  solver {syn.solver}: {status}; {syn.solve_time_s:.1f} s" + ("  (cache hit)" if syn.cache_hit else ""),
            f"  certificate (eigenvalues re-computed): max LMI eigenvalue {cert.max_lmi_eig_grid:.3g} on the "
            f"grid, {cert.max_lmi_eig_dense:.3g} on the dense grid ({cert.n_lmis_dense} LMIs); "
            f"{'X' if opts.state_scale is None else 'D^-1 X D^-1'}(rho) eigenvalues in "
            f"[{cert.min_x_eig_dense:.3g}, {cert.max_x_eig_dense:.3g}]: {'passed' if cert.passed else 'FAILED'}",
            f"  gain: max ||F(rho)|| over the dense grid = {syn.gain_norm:.4g}",
        ] + _lpv_gain_lines(syn)
    pd = record.to_dict()
    return [
        f"{name}: {str(pd['method']).replace('_', ' ')} in object space, no synthesis",
        f"  kp = {pd['kp']} 1/s^2   kd = {pd['kd']} 1/s   natural frequency "
        f"{[round(v, 3) for v in pd['natural_frequency']]} rad/s, damping {[round(v, 3) for v in pd['damping_ratio']]}",
    ]


def lpv_gain_at_zero(record: SynthesisRecord) -> list[str]:
    """The quasi-LPV gain F(0), ρ = 0 on every scheduled coordinate (nothing for the other designs)."""
    if not isinstance(record, LpvRecord):
        return []
    F = record.synthesis.gain(np.zeros(record.synthesis.options.n_params))
    return ["  F(rho = 0) (u = F x~, x~ = [dx~; x~]):", "      " + matrix_text(F)]


# --- one block per command --------------------------------------------------------------------


def scenario_list_text(infos: Sequence[ScenarioInfo]) -> str:
    """``coopmanip list``: one line per bundled scenario."""
    width = max(len(i.name) for i in infos)
    return "\n".join(f"{info.name.ljust(width)}  {info.description}" for info in infos)


def design_text(design: Design) -> str:
    """``coopmanip synthesize``: the design record, F(0) of a quasi-LPV law and the task-path check."""
    path = design.path_check
    lines = synthesis_lines(design.scenario.name, design.synthesis) + lpv_gain_at_zero(design.synthesis)
    lines.append("  task path: smallest arm-Jacobian singular value "
                 + ", ".join(f"arm {i + 1} {s:.3g} (t = {t:.2f} s)"
                             for i, (s, t) in enumerate(zip(path.min_sigma, path.at_time)))
                 + f"; threshold {path.threshold:g}")
    return "\n".join(lines)


def run_text(result: RunResult, written: WrittenRun) -> str:
    """``coopmanip run``: the indexes, the ρ/ν check, where the run went."""
    lines = [indexes_line(result.scenario.name, result.indexes)]
    if result.validity is not None:
        lines.append("  " + validity_text(result.validity))
    lines.append(f"wrote {written.path} (summary.json, model.json, trajectory.npz, {len(written.figures)} figures)")
    return "\n".join(lines)


def saved_run_text(saved: SavedRun, *, t_r: float | None = None) -> str:
    """``coopmanip report``: the indexes re-computed from trajectory.npz over ``[0, t_r]`` (default the
    run's), beside summary.json's, and the ρ/ν check re-done. Raises ``ResultsError`` without a t_r."""
    summary = saved.summary
    horizon = t_r if t_r is not None else summary.get("t_r")
    if horizon is None:
        raise ResultsError(f"{saved.path}: summary.json has no t_r; give --t-r")
    ix = performance_indexes(saved.arrays, t_r=float(horizon))
    conf = summary.get("configuration", {})
    ctrl = summary.get("controller", {})
    lines = [f"run {summary.get('scenario')}: {conf.get('actuation', '?')}, controller {ctrl.get('kind', '?')}, "
             f"seed {summary.get('seed')}, {saved.arrays['t'].size} samples to t = {saved.arrays['t'][-1]:g} s"]
    stored = summary.get("indexes", {}) if t_r is None else {}
    rows = []
    for key, label, unit in (("L2_x", "L2[x~]", ""), ("E_tau", "E[tau]", "N m s"), ("E_h_oS", "E[h_oS]", "N s")):
        value = getattr(ix, key)
        s = stored.get(key)
        check = "–" if s is None else ("same" if abs(value - s) <= 1e-9 * max(1.0, abs(s)) else f"DIFFERS ({s:.6g})")
        rows.append([label, f"{value:.6g}", unit, check])
    lines.append(f"indexes over [0, {ix.t_r:g}] s, re-computed from trajectory.npz:")
    lines.append(table(["index", "value", "unit", "vs summary.json"], rows))
    validity = summary.get("lpv_validity")
    if validity is not None:
        rho_bound = validity["rho_in_P"]["bound"]
        nu = validity["rate_within_nu"]["bound"]
        lines.append(validity_text(lpv_validity(saved.arrays, rho_bound, nu, columns=validity.get("columns"))))
    return "\n".join(lines)


def comparison_text(outcomes: Sequence[ScenarioOutcome]) -> str:
    """``coopmanip compare``: one row per scenario (a failed one says so)."""
    rows = []
    for o in outcomes:
        sc = o.scenario
        if o.result is None:
            rows.append([sc.name, sc.controller.kind, "failed", "", "", "", ""])
            continue
        ix, validity = o.result.indexes, o.result.validity
        ok = "–" if validity is None else ("yes" if validity["ok"] else "NO")
        rows.append([sc.name, sc.controller.kind, f"{ix.L2_x:.5g}", f"{ix.E_tau:.5g}", f"{ix.E_h_oS:.5g}",
                     num(o.result.synthesis.gamma, ".4g"), ok])
    text = table(["scenario", "controller", "L2[x~]", "E[tau] (N m s)", "E[h_oS] (N s)", "gamma", "rho in P, nu"],
                 rows)
    notes = {o.result.synthesis.solution.gamma_note() for o in outcomes
             if o.result is not None and getattr(o.result.synthesis, "kind", None) == "game"}
    return text + "".join(f"\ngame theory: {n}" for n in sorted(notes))


def reproduction_text(rep: Reproduction) -> str:
    """``coopmanip reproduce``: ours beside the paper's for every case, then each finding."""
    from coopmanip.experiments.reference import FINDINGS
    from coopmanip.io.report import table_rows

    rows = []
    for row in table_rows(rep):
        cells = [row["case"]]
        for key in ("L2_x", "E_tau", "E_h_oS"):
            c = row[key]
            cells += [num(c["ours"]), ("~" if c["paper_approximate"] else "") + num(c["paper"], "g"),
                      num(c["ratio"], ".2f")]
        rows.append(cells)
    lines = [table(["case", "L2 ours", "paper", "ratio", "E[tau] ours", "paper", "ratio", "E[h_oS] ours", "paper",
                    "ratio"], rows), ""]
    verdict = {True: "holds", False: "does NOT hold", None: "not evaluated"}
    for f in FINDINGS:
        lines.append(f"- {f.statement}: {verdict[rep.ours[f.key].holds]}  ({rep.ours[f.key].detail})")
    return "\n".join(lines)


def calibration_text(r: CalibrationResult) -> str:
    """``coopmanip calibrate``: the fitted levels, the reference case there, the line that names the fit."""
    return "\n".join([
        f"compensated friction: coulomb = {r.compensated_coulomb:.6g} N m, viscous = "
        f"{r.viscous_per_coulomb * r.compensated_coulomb:.6g} N m s/rad (every active joint, the controller's "
        "estimate)",
        f"residual friction: coulomb = {r.residual_coulomb:.6g} N m (plant = {r.plant_coulomb:.6g} N m, viscous "
        f"{r.viscous_per_coulomb * r.plant_coulomb:.6g} N m s/rad, every joint)",
        f"reference case there: L2[x~] = {r.L2_x:.5g}, E[tau] = {r.E_tau:.5g} N m s, E[h_oS] = {r.E_h_oS:.5g} N s; "
        f"object reached {100 * r.path_fraction:.0f} % of the path ({len(r.evaluations)} runs of {r.duration:g} s)",
        "fitted: L2[x~] and E[tau] of " + r.scenario + "; every other number is a prediction",
        r.comment(),
    ])
