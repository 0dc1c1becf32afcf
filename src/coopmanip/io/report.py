"""The reproduction report: ``DIR/report.md``, ``DIR/reproduce.json``, one run directory per case.

Layout of ``DIR`` (written atomically, like a run directory):

* ``report.md``: our indexes beside the paper's (SPEC §3) with the ratios
  ours/paper, each finding evaluated on our numbers and on the paper's, the
  friction calibration (the one fitted number) and any failed case;
* ``reproduce.json``: the same, as plain data;
* ``<case>/``: each case's run directory (SPEC §4);
* ``figures/``: comparisons across cases, when the figures module is available.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

from coopmanip.experiments.reference import FINDINGS, PAPER_CASES
from coopmanip.experiments.reproduce import Reproduction
from coopmanip.experiments.scenario import FRICTION_CALIBRATION, DEFAULT_COULOMB, DEFAULT_VISCOUS
from coopmanip.experiments.synthesis import GameTheoryRecord, LpvRecord
from coopmanip.files import check_terminated
from coopmanip.io.results import atomic_directory, to_jsonable, write_json, write_run_files

__all__ = ["REPORT_FILE", "REPRODUCE_FILE", "table_rows", "render_report", "write_reproduction"]

REPORT_FILE, REPRODUCE_FILE = "report.md", "reproduce.json"
REPRODUCE_FORMAT = "coopmanip-reproduction/1"
_INDEXES = (("L2_x", "L2[x̃]", "{:.4g}"), ("E_tau", "E[τ] (N m s)", "{:.4g}"), ("E_h_oS", "E[h_oS] (N s)", "{:.4g}"))


def _verdict(holds: bool | None) -> str:
    return {True: "holds", False: "does not hold", None: "not evaluated"}[holds]


def table_rows(rep: Reproduction) -> list[dict[str, Any]]:
    """One row per case: ours, paper, ratio for each index, the ρ/ν check, the error."""
    rows = []
    for case in rep.cases:
        paper = PAPER_CASES[case.name]
        row: dict[str, Any] = {"case": case.name, "configuration": paper.configuration,
                               "controller": paper.controller, "source": paper.source, "error": case.error}
        ours, ratios = case.values, case.ratios
        for key, _, _ in _INDEXES:
            row[key] = {"ours": getattr(ours, key) if ours else None, "paper": getattr(paper.values, key),
                        "ratio": getattr(ratios, key) if ratios else None,
                        "paper_approximate": key in paper.approximate}
        validity = case.result.validity if case.result is not None else None
        row["lpv_validity"] = None if validity is None else validity["ok"]
        if case.result is not None and case.result.synthesis.gamma is not None:
            row["gamma"] = case.result.synthesis.gamma
        rows.append(row)
    return rows


def _friction_text(rep: Reproduction) -> list[str]:
    plants = {(str(c.result.scenario.plant.coulomb), str(c.result.scenario.plant.viscous))
              for c in rep.cases if c.result is not None}
    default = (str(DEFAULT_COULOMB), str(DEFAULT_VISCOUS))
    lines = [
        "## What is fitted and what is predicted",
        "",
        f"One number is fitted: the joint friction of the simulated plant, Coulomb {DEFAULT_COULOMB:.4g} N m and "
        f"viscous {DEFAULT_VISCOUS:.4g} N m s/rad on every joint (viscous tied to Coulomb in a fixed ratio), "
        f"{FRICTION_CALIBRATION['text']}. Every other number below is a prediction of the model, not a fit.",
        "",
    ]
    note = FRICTION_CALIBRATION.get("note")
    if note:
        lines += [f"Note on the fit: {note}", ""]
    if plants and plants != {default}:
        lines += ["**These runs did not use the calibrated friction** (overridden with `--set`): "
                  + "; ".join(f"coulomb = {c}, viscous = {v}" for c, v in sorted(plants)), ""]
    return lines


def _why_text(rep: Reproduction) -> list[str]:
    """Why a finding that does not hold in our runs differs, from measured numbers."""
    d = rep.diagnostics
    if d is None:
        return []
    lines = ["## Why some results differ from the paper's", "",
             "The simulation is not the real robot: its friction is an assumption fitted to one number, its sensors "
             "are ideal, and its only unmodelled dynamics are the parameter error of the scenario. The measurements "
             "below, taken from extra runs and from the designs, show where that matters.", ""]
    sq = rep.ours.get("squeeze_cuts_3x")
    if d.squeeze_cut_without_disturbance:
        ratios = ", ".join(f"{law} {r:.2f}×" for law, r in d.squeeze_cut_without_disturbance.items())
        lines.append(f"- Squeeze control: with the paper's 2–3 Hz joint disturbances switched off, E[h_oS] without / "
                     f"with squeeze control is {ratios}. With them on, most of the squeeze in the simulation is the "
                     "direct response to those disturbances, far above the bandwidth of the integral law "
                     "(K_i = 0.9 s⁻¹, about 0.14 Hz), which removes only the slow part"
                     + (" (compare the squeeze figures)." if sq is None or not sq.holds else "."))
    if d.game_position_gain is not None:
        eig = ", ".join(f"{g:.3g}" for g in d.game_position_gain)
        text = ("- Position gains: eq. (25) with the paper's weights in SI units commands an acceleration per unit of "
                f"position error whose eigenvalues at mid-path are {eig} s⁻² (M̄⁻¹T11⁻¹R⁻¹T12; the largest is mostly "
                "the light object's rotation)")
        if d.hybrid_kp is not None:
            text += (f", the hybrid baseline's PD law {d.hybrid_kp:g} s⁻². The hybrid's gains of refs 7–8 are not "
                     "published; ours are stiffer in translation, so our hybrid tracks better than game theory and spends less "
                     "extra torque than the paper's")
        lines.append(text + ".")
    lines += ["- Torque level: E[τ] is 3–5× below the measurements in every case. The friction was fitted to the "
              "reference case's tracking index (the fit note above); the real robot spent torque that this plant "
              "does not model.", ""]
    return lines


def _fmt(value, spec="{:.4g}") -> str:
    return "–" if value is None else spec.format(value)


def render_report(rep: Reproduction, *, command: str | None = None) -> str:
    """report.md's text."""
    out = ["# Reproduction of Siqueira & Terra, nonlinear H∞ control of underactuated cooperative manipulators", ""]
    out.append(f"Generated {_dt.datetime.now().isoformat(timespec='seconds')}"
               + (f" by `{command}`" if command else "") + ".")
    ok = [c for c in rep.cases if c.result is not None]
    if ok:
        v = ok[0].result.versions
        out.append("Software: " + ", ".join(f"{k} {val}" for k, val in v.items() if val) + ".")
    out.append("")
    if rep.quick:
        out += ["**Quick mode**: the quasi-LPV laws were designed on a 2-point grid per parameter instead of the "
                "paper's 3; runs keep their full length.", ""]
    if rep.overrides:
        out += ["Overrides applied to every case: " + ", ".join(f"`{o}`" for o in rep.overrides) + ".", ""]
    out += _friction_text(rep)

    out += ["## Indexes: ours beside the paper's", "",
            "Paper: measured on the real robot, averages of 5 runs (SPEC §3). Ours: one simulated run. "
            "Ratio = ours / paper. ≈: the paper gives this value only as \"close to Table III\".", ""]
    head = "| case | configuration | controller |"
    rule = "|---|---|---|"
    for _, label, _ in _INDEXES:
        head += f" {label} ours | paper | ratio |"
        rule += "---:|---:|---:|"
    out += [head + " ρ ∈ P, \\|ρ̇\\| ≤ ν |", rule + "---|"]
    for row in table_rows(rep):
        line = f"| {row['case']} | {row['configuration']} | {row['controller']} |"
        for key, _, spec in _INDEXES:
            cell = row[key]
            approx = "≈ " if cell["paper_approximate"] else ""
            line += f" {_fmt(cell['ours'], spec)} | {approx}{_fmt(cell['paper'], '{:g}')} | {_fmt(cell['ratio'], '{:.2f}')} |"
        validity = row["lpv_validity"]
        line += f" {'–' if validity is None else ('yes' if validity else '**no**')} |"
        out.append(line)
    out.append("")

    out += ["## Findings (SPEC §3)", "",
            "Each finding is decided from the numbers by the stated criterion, on our runs and, as a check of the "
            "criterion, on the paper's own numbers.", "",
            "| finding | criterion | ours | our numbers | paper's numbers |", "|---|---|---|---|---|"]
    for f in FINDINGS:
        mine, theirs = rep.ours[f.key], rep.paper[f.key]
        out.append(f"| {f.statement} | {f.criterion} | **{_verdict(mine.holds)}** | {mine.detail} | "
                   f"{_verdict(theirs.holds)}: {theirs.detail} |")
    out.append("")

    out += _why_text(rep)

    if rep.failed:
        out += ["## Failed cases", ""]
        out += [f"- `{c.name}`: {c.error}" for c in rep.failed]
        out.append("")

    out += ["## Runs", ""]
    for c in rep.cases:
        if c.result is None:
            out.append(f"- `{c.name}`: failed")
            continue
        syn = c.result.synthesis
        extra = ""
        if isinstance(syn, LpvRecord):
            extra = (f"; γ_min = {syn.synthesis.gamma_min:.4g}, γ = {syn.gamma:.4g}, "
                     f"certificate {'passed' if syn.synthesis.certificate.passed else 'FAILED'}; "
                     f"ρ/ν check {'passed' if c.result.validity['ok'] else 'FAILED'}")
        elif isinstance(syn, GameTheoryRecord):
            extra = f"; γ = {syn.gamma:g}, eq. (27) residual {syn.solution.riccati_residual:.1e}"
        out.append(f"- [`{c.name}`]({c.name}/summary.json): {c.wall_s:.1f} s{extra}; figures in `{c.name}/figures/`")
    out.append("")
    return "\n".join(out)


def _comparison_figures(rep: Reproduction, figures_dir: Path) -> tuple[list[Path], list[str]]:
    try:
        from coopmanip.io.figures import comparison_figure, squeeze_comparison_figure
    except ImportError as err:
        return [], [f"comparison figures skipped: the figures module is not available ({err})"]
    runs = {c.name: c.result.arrays for c in rep.cases if c.result is not None}
    paths, warnings = [], []
    figures_dir.mkdir(exist_ok=True)
    jobs = []
    for config in ("full", "under"):
        group = {n: a for n, a in runs.items() if n.startswith(f"uarm2-{config}-") and "nosqueeze" not in n}
        if group:
            jobs.append(lambda g=group, c=config: comparison_figure(
                g, figures_dir / f"tracking_error_{c}.png", quantity="tracking_error",
                title=f"{'fully actuated' if c == 'full' else 'underactuated'}"))
    for law in ("lpv", "game"):
        on, off = runs.get(f"uarm2-under-{law}"), runs.get(f"uarm2-under-{law}-nosqueeze")
        if on is not None and off is not None:
            jobs.append(lambda a=on, b=off, l=law: squeeze_comparison_figure(
                a, b, figures_dir / f"squeeze_on_off_{l}.png", title=f"underactuated, {l}"))
    for job in jobs:
        try:
            paths.append(Path(job()))
        except Exception as err:  # a figure is not worth losing the runs
            check_terminated()
            warnings.append(f"comparison figure skipped: {type(err).__name__}: {err}")
    return paths, warnings


def write_reproduction(rep: Reproduction, out_dir: Path, *, overwrite: bool = False, figures: bool = True,
                       command: str | None = None) -> tuple[Path, list[str]]:
    """Write the reproduction directory atomically; returns ``(DIR, warnings)``."""
    out_dir = Path(out_dir).expanduser().absolute()
    warnings: list[str] = []
    with atomic_directory(out_dir, overwrite=overwrite) as tmp:
        for case in rep.cases:
            if case.result is None:
                continue
            case_dir = tmp / case.name
            case_dir.mkdir()
            written = write_run_files(case.result, case_dir, figures=figures)
            warnings += [f"{case.name}: {w}" for w in written.warnings]
        if figures:
            _, w = _comparison_figures(rep, tmp / "figures")
            warnings += w
        (tmp / REPORT_FILE).write_text(render_report(rep, command=command), encoding="utf-8")
        write_json(tmp / REPRODUCE_FILE, {
            "format": REPRODUCE_FORMAT,
            "quick": rep.quick,
            "overrides": list(rep.overrides),
            "friction_calibration": FRICTION_CALIBRATION,
            "cases": table_rows(rep),
            "findings": {f.key: {"statement": f.statement, "criterion": f.criterion,
                                 "ours": to_jsonable(vars(rep.ours[f.key])),
                                 "paper": to_jsonable(vars(rep.paper[f.key]))} for f in FINDINGS},
            "diagnostics": None if rep.diagnostics is None else to_jsonable(vars(rep.diagnostics)),
        })
    return out_dir, warnings
