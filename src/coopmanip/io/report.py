"""The reproduction report: ``DIR/report.md``, ``DIR/reproduce.json``, one run directory per case.

Layout of ``DIR`` (written atomically, like a run directory):

* ``report.md``: our indexes beside the paper's (SPEC §3) with the ratios
  ours/paper, each finding evaluated on our numbers and on the paper's, the
  friction calibration (the two fitted numbers), the count of predictions within a
  factor of two, the measured explanations and any failed case;
* ``reproduce.json``: the same, as plain data;
* ``<case>/``: each case's run directory (SPEC §4);
* ``figures/``: comparisons across cases, when the figures module is available.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
from pathlib import Path
from typing import Any, Sequence

from coopmanip.experiments.reference import FINDINGS, FITTED_NUMBERS, PAPER_CASES, PREDICTED_NUMBERS, within_factor
from coopmanip.experiments.reproduce import CaseOutcome, Reproduction
from coopmanip.experiments.scenario import (
    DEFAULT_COMPENSATION_COULOMB,
    DEFAULT_COMPENSATION_VISCOUS,
    DEFAULT_COULOMB,
    DEFAULT_VISCOUS,
    FRICTION_CALIBRATION,
    VISCOUS_PER_COULOMB,
)
from coopmanip.experiments.synthesis import GameTheoryRecord, LpvRecord
from coopmanip.files import check_terminated, record_output
from coopmanip.io.results import (
    FIGURES_DIR,
    atomic_directory,
    run_figure_inputs,
    to_jsonable,
    write_json,
    write_run_files,
)

__all__ = ["REPORT_FILE", "REPRODUCE_FILE", "table_rows", "render_report", "write_reproduction", "Drawing",
           "start_drawing"]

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
    cal = FRICTION_CALIBRATION
    fitted = ", ".join({"L2_x": "L2[x̃]", "E_tau": "E[τ]"}[k] + f" = {cal['targets'][k]:g}" for k in cal["fitted"])
    plants = {(str(c.result.scenario.plant.coulomb), str(c.result.scenario.compensation.coulomb))
              for c in rep.cases if c.result is not None}
    default = (str(DEFAULT_COULOMB), str(DEFAULT_COMPENSATION_COULOMB))
    lines = [
        "## What is fitted and what is predicted",
        "",
        f"Two parameters are fitted, on the reference case `{cal['scenario']}` (fully actuated, game theory) only, "
        f"to two of its Table II numbers ({fitted}, {cal['date']}, `coopmanip calibrate`): the compensated friction "
        f"level (the controller's feedforward of its friction estimate at every active joint) Coulomb "
        f"{DEFAULT_COMPENSATION_COULOMB:.4g} N m and viscous {DEFAULT_COMPENSATION_VISCOUS:.4g} N m s/rad, and the "
        f"residual {cal['residual_coulomb']:.4g} N m, so that the plant's friction is Coulomb {DEFAULT_COULOMB:.4g} "
        f"N m and viscous {DEFAULT_VISCOUS:.4g} N m s/rad on every joint (viscous tied to Coulomb, "
        f"{VISCOUS_PER_COULOMB:g} N m s/rad per N m; passive joints keep the plant's friction and get no "
        "compensation). Every other number below is a prediction of the model, not a fit, and no finding is "
        "decided by a fitted number.",
        "",
    ]
    if plants and plants != {default}:
        lines += ["**These runs did not use the calibrated friction** (overridden with `--set`): "
                  + "; ".join(f"plant coulomb = {c}, compensation coulomb = {v}" for c, v in sorted(plants)), ""]
    return lines


def _count_text(rep: Reproduction) -> list[str]:
    ours = {c.name: c.values for c in rep.cases if c.values is not None}
    count, total, misses = within_factor(ours, PREDICTED_NUMBERS)
    labels = {"L2_x": "L2[x̃]", "E_tau": "E[τ]", "E_h_oS": "E[h_oS]"}
    lines = ["## The predicted numbers", "",
             f"**{count} of the {total} predicted numbers are within a factor of two of the paper's** (every reported "
             "index except the reference case's, the four \"≈ Table III\" ones included; the reference case's two "
             "fitted numbers are matched by construction and its E[h_oS] is a prediction shown in the table)."]
    if misses:
        lines.append("Outside a factor of two: " + "; ".join(
            f"{name} {labels[idx]} ({'no result' if r is None else f'{r:.2f}×'})" for name, idx, r in misses) + ".")
    return lines + [""]


def _ranges(points: list[tuple[float, bool | None]]) -> str:
    """The ω_n values of a sweep where a relation holds, as ranges of consecutive sweep points."""
    runs, current = [], []
    for w, holds in points:
        if holds:
            current.append(w)
        elif current:
            runs.append(current)
            current = []
    if current:
        runs.append(current)
    if not runs:
        return "at none of the swept gains"
    return "at " + ", ".join(f"ω_n = {r[0]:g} rad/s" if len(r) == 1 else f"ω_n = {r[0]:g}–{r[-1]:g} rad/s"
                             for r in runs)


def _why_text(rep: Reproduction) -> list[str]:
    """Measurements behind the findings that do not hold, from extra runs (no tuning)."""
    d = rep.diagnostics
    if d is None:
        return []
    verdict = {True: "yes", False: "no", None: "–"}
    lines = ["## Why some results differ from the paper's: measurements", "",
             "The simulation is not the real robot: its friction is fitted to two numbers, its sensors are ideal "
             "unless set otherwise, and its only other unmodelled dynamics are the parameter error of the scenario. "
             "The extra runs below change one unpublished quantity at a time; none of them changes the defaults.", ""]
    if d.separability:
        e = d.separability
        lines += ["**The two fitted levels are nearly separable** (elasticities d ln index / d ln level at the fit, "
                  "10 % steps, reference case):", "",
                  "| | compensated level | residual |", "|---|---:|---:|",
                  *(f"| {label} | {e.get(idx + '/compensated', float('nan')):.3f} | "
                    f"{e.get(idx + '/residual', float('nan')):.3f} |" for idx, label in (("L2_x", "L2[x̃]"),
                                                                                        ("E_tau", "E[τ]"))),
                  ""]
    if d.hybrid_sweep:
        lines += ["**The hybrid baseline's gains** (refs 7–8 do not publish them; the bundled case has "
                  "ω_n = 10 rad/s). Computed torque K_p = ω_n², K_d = 2ω_n, everything else unchanged; excess over "
                  "the mean of the two underactuated H∞ runs:", "",
                  "| ω_n (rad/s) | K_p (s⁻²) | L2[x̃] | E[τ] (N m s) | E[h_oS] (N s) | E[τ] excess | E[h_oS] excess | "
                  "game tracks best | hybrid spends ~70 % more |",
                  "|---:|---:|---:|---:|---:|---:|---:|---|---|"]
        for p in d.hybrid_sweep:
            lines.append(f"| {p.omega_n:g} | {p.omega_n ** 2:g} | {p.values.L2_x:.4g} | {p.values.E_tau:.4g} | "
                         f"{p.values.E_h_oS:.4g} | {100 * p.tau_excess:+.0f} % | {100 * p.squeeze_excess:+.0f} % | "
                         f"{verdict[p.game_tracks_best]} | {verdict[p.hybrid_costs_more]} |")
        sweep = d.hybrid_sweep
        lines += ["", f"*Game theory tracks best* holds {_ranges([(p.omega_n, p.game_tracks_best) for p in sweep])}; "
                  "*the hybrid spends ~70 % more torque and ~40 % more squeeze* holds "
                  f"{_ranges([(p.omega_n, p.hybrid_costs_more) for p in sweep])} (its torque part alone, E[τ] +35 % "
                  f"to +140 %, {_ranges([(p.omega_n, 0.35 <= p.tau_excess <= 1.40) for p in sweep])}).", ""]
    if d.squeeze_filter:
        lines += ["**Squeeze control against the wrench-sensor filter and the disturbance.** E[h_oS] with / without "
                  "squeeze control (underactuated), from the plant's wrenches and from the measured (filtered) ones "
                  "as a laboratory computes it; the filter also feeds the squeeze law:", "",
                  "| law | τ_d scale | wrench filter | plant: on | off | cut | measured: on | off | cut |",
                  "|---|---:|---|---:|---:|---:|---:|---:|---:|"]
        for p in d.squeeze_filter:
            fc = "none" if p.cutoff is None else f"{p.cutoff:g} Hz"
            lines.append(f"| {p.law} | {p.disturbance:g} | {fc} | {p.plant_on:.4g} | {p.plant_off:.4g} | "
                         f"{p.plant_cut:.2f}× | {p.measured_on:.4g} | {p.measured_off:.4g} | {p.measured_cut:.2f}× |")
        lines += ["", "The paper's cut is 3.6× (quasi-LPV) and 2.3× (game theory). The integral law (K_i = 0.9 s⁻¹, "
                  "about 0.14 Hz) removes only the slow squeeze; the squeeze the 2–3 Hz joint disturbances excite "
                  "directly is left, so the cut grows when the disturbance is off and, in the measured index, when "
                  "the sensor filter hides it.", ""]
    if d.sensors:
        lines += ["**Encoders and velocity estimation.** The underactuated runs with encoders of finite resolution "
                  "and joint velocities by filtered finite differences (the calibration unchanged; indexes from the "
                  "plant). The stiff hybrid law turns the velocity estimate's quantisation noise into torque far more "
                  "than the soft H∞ laws do:", "",
                  "| encoder (counts/rev) | velocity filter | LPV L2 / E[τ] | game L2 / E[τ] | "
                  "hybrid L2 / E[τ] / E[h_oS] | hybrid E[τ] excess | E[h_oS] excess | hybrid spends ~70 % more | "
                  "game tracks best |",
                  "|---|---|---|---|---|---:|---:|---|---|"]
        for p in d.sensors:
            enc = "exact" if p.encoder_counts is None else f"{p.encoder_counts}"
            vf = "velocity sensor" if p.velocity_cutoff is None else f"{p.velocity_cutoff:g} Hz"
            lp, gm, hy = (p.values[n] for n in ("uarm2-under-lpv", "uarm2-under-game", "uarm2-under-hybrid"))
            lines.append(f"| {enc} | {vf} | {lp.L2_x:.4g} / {lp.E_tau:.4g} | {gm.L2_x:.4g} / {gm.E_tau:.4g} | "
                         f"{hy.L2_x:.4g} / {hy.E_tau:.4g} / {hy.E_h_oS:.4g} | {100 * p.tau_excess:+.0f} % | "
                         f"{100 * p.squeeze_excess:+.0f} % | {verdict[p.hybrid_costs_more]} | "
                         f"{verdict[p.game_tracks_best]} |")
        lines += ["", "The UArm II's encoder resolution is not published; the bundled cases keep ideal sensors. With "
                  "realistic encoders the reference case's E[τ] also moves, so a calibration with those sensors would "
                  "fit other levels: the rows show the mechanism, not a calibrated alternative.", ""]
    if d.passive_friction:
        names = [f.key for f in FINDINGS]
        lines += ["**Friction at the passive joint** (unpublished; the default gives it the plant's friction of every "
                  "joint, the motor being off, and no compensation): the underactuated cases re-run with another "
                  "value, everything else unchanged:", "",
                  "| passive-joint friction | within 2× | " + " | ".join(f.statement for f in FINDINGS) + " |",
                  "|---|---:|" + "---|" * len(FINDINGS)]
        for v in d.passive_friction:
            value = "" if v.coulomb is None else f" ({v.coulomb:.4g} N m)"
            lines.append(f"| {v.label}{value} | {v.within[0]} of {v.within[1]} | "
                         + " | ".join(verdict[v.findings.get(k)] for k in names) + " |")
        lines.append("")
    if d.game_position_gain is not None:
        eig = ", ".join(f"{g:.3g}" for g in d.game_position_gain)
        text = ("- Position gains: eq. (25) with the paper's weights in SI units commands an acceleration per unit of "
                f"position error whose eigenvalues at mid-path are {eig} s⁻² (M̄⁻¹T11⁻¹R⁻¹T12; the largest is mostly "
                "the light object's rotation)")
        if d.hybrid_kp is not None:
            text += f", the bundled hybrid's K_p {d.hybrid_kp:g} s⁻²"
        lines += [text + ".", ""]
    return lines


def _gamma_text(rep: Reproduction) -> list[str]:
    notes = {c.result.synthesis.solution.gamma_note() for c in rep.cases
             if c.result is not None and isinstance(c.result.synthesis, GameTheoryRecord)}
    if not notes:
        return []
    return ["## γ of the game-theory law", "",
            *(f"Game theory: {n}. The γ = 4 of Table II and III is therefore a label of the design, not a "
              "parameter of these runs." for n in sorted(notes)), ""]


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
            "Ratio = ours / paper, in bold outside a factor of two; (fit): a fitted number. ≈: the paper gives "
            "this value only as \"close to Table III\".", ""]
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
            ratio = cell["ratio"]
            shown = _fmt(ratio, "{:.2f}")
            if (row["case"], key) in FITTED_NUMBERS:
                shown += " (fit)"
            elif ratio is not None and not 0.5 <= ratio <= 2.0:
                shown = f"**{shown}**"
            line += f" {_fmt(cell['ours'], spec)} | {approx}{_fmt(cell['paper'], '{:g}')} | {shown} |"
        validity = row["lpv_validity"]
        line += f" {'–' if validity is None else ('yes' if validity else '**no**')} |"
        out.append(line)
    out.append("")

    out += _count_text(rep)
    out += ["## Findings (SPEC §3)", "",
            "Each finding is decided from the numbers by the stated criterion, on our runs and, as a check of the "
            "criterion, on the paper's own numbers. On our runs a relation that uses a fitted number is shown but "
            "not counted: no finding is decided by a fitted number.", "",
            "| finding | criterion | ours | our numbers | paper's numbers |", "|---|---|---|---|---|"]
    for f in FINDINGS:
        mine, theirs = rep.ours[f.key], rep.paper[f.key]
        out.append(f"| {f.statement} | {f.criterion} | **{_verdict(mine.holds)}** | {mine.detail} | "
                   f"{_verdict(theirs.holds)}: {theirs.detail} |")
    out.append("")

    out += _why_text(rep)
    out += _gamma_text(rep)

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
            extra = (f"; γ = {syn.gamma:g} (drops out of the loop)" if syn.solution.gamma_drops_out
                     else f"; γ = {syn.gamma:g}") + f", eq. (27) residual {syn.solution.riccati_residual:.1e}"
        out.append(f"- [`{c.name}`]({c.name}/summary.json): {c.wall_s:.1f} s{extra}; figures in `{c.name}/figures/`")
    out.append("")
    return "\n".join(out)


def _comparison_figures(cases: Sequence[CaseOutcome], figures_dir: Path) -> list[tuple]:
    """The jobs of the comparisons across cases (:func:`coopmanip.io.figures.render_all`'s form)."""
    from coopmanip.io.figures import comparison_figure, squeeze_comparison_figure

    runs = {c.name: c.result.arrays for c in cases if c.result is not None}
    figures_dir.mkdir(exist_ok=True)
    jobs = []
    for config in ("full", "under"):
        group = {n: a for n, a in runs.items() if n.startswith(f"uarm2-{config}-") and "nosqueeze" not in n}
        if group:
            jobs.append((comparison_figure, (group, figures_dir / f"tracking_error_{config}.png"),
                         {"quantity": "tracking_error",
                          "title": f"{'fully actuated' if config == 'full' else 'underactuated'}"}))
    for law in ("lpv", "game"):
        on, off = runs.get(f"uarm2-under-{law}"), runs.get(f"uarm2-under-{law}-nosqueeze")
        if on is not None and off is not None:
            jobs.append((squeeze_comparison_figure, (on, off, figures_dir / f"squeeze_on_off_{law}.png"),
                         {"title": f"underactuated, {law}"}))
    return jobs


class Drawing:
    """The reproduction's figures (each case's four, then the comparisons) being drawn on all cores into
    ``directory`` (:func:`start_drawing`), so that ``coopmanip reproduce`` draws them while its diagnostics run."""

    def __init__(self, cases: Sequence[CaseOutcome], directory: Path):
        self.directory, self.names, self.skipped, self.rendering = directory, [c.name for c in cases], None, None
        try:
            from coopmanip.io.figures import start_render, write_run_figures
        except ImportError as err:
            self.skipped = f"the figures module is not available ({err})"
            return
        jobs = []
        for case in cases:
            arrays, model, keywords = run_figure_inputs(case.result)
            case_dir = directory / case.name / FIGURES_DIR
            case_dir.mkdir(parents=True)
            jobs.append((write_run_figures, (arrays, case_dir), {"model": model, **keywords}))
        self.rendering = start_render(jobs + _comparison_figures(cases, directory / "figures"))

    def finish(self, tmp: Path) -> tuple[dict[str, tuple[list[Path], list[str]]], list[str]]:
        """Wait for the figures and move them into ``tmp`` (the output's temporary folder, on the same file
        system): per case its paths and warnings, and the comparisons' warnings."""
        check_terminated()
        if self.rendering is None:
            return ({name: ([], [f"figures skipped: {self.skipped}"]) for name in self.names},
                    [f"comparison figures skipped: {self.skipped}"])
        results = self.rendering.results()
        check_terminated()
        if tmp != self.directory:
            for name in [*self.names, None]:
                source, target = ((self.directory / name / FIGURES_DIR, tmp / name / FIGURES_DIR) if name
                                  else (self.directory / "figures", tmp / "figures"))
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(source, target)

        def moved(path) -> Path:
            return tmp / Path(path).relative_to(self.directory)

        drawn, warnings = {}, []
        for name, result in zip(self.names, results):  # a figure is not worth losing the runs
            drawn[name] = (([], [f"figures skipped: {type(result).__name__}: {result}"])
                           if isinstance(result, Exception) else ([moved(p) for p in result], []))
        for result in results[len(self.names):]:
            if isinstance(result, Exception):
                warnings.append(f"comparison figure skipped: {type(result).__name__}: {result}")
        return drawn, warnings

    def cancel(self) -> None:
        if self.rendering is not None:
            self.rendering.cancel()


def start_drawing(cases: Sequence[CaseOutcome], directory: Path) -> Drawing:
    """Start drawing the figures of the cases that ran into ``directory`` (an empty folder next to the output
    folder): returns at once; :func:`write_reproduction` (given the drawing) waits for them and moves them in."""
    return Drawing([c for c in cases if c.result is not None], directory)


def write_reproduction(rep: Reproduction, out_dir: Path, *, overwrite: bool = False, figures: bool = True,
                       command: str | None = None, drawing: Drawing | None = None) -> tuple[Path, list[str]]:
    """Write the reproduction directory atomically; returns ``(DIR, warnings)``. ``drawing``: the figures, when
    the caller started them already (:func:`start_drawing`, on the same cases); otherwise they are drawn here."""
    out_dir = Path(out_dir).expanduser().absolute()
    warnings: list[str] = []
    with atomic_directory(out_dir, overwrite=overwrite) as tmp:
        if figures and drawing is None:
            drawing = start_drawing(rep.cases, tmp)
        drawn, comparison_warnings = drawing.finish(tmp) if figures else ({}, [])
        for case in rep.cases:
            if case.result is None:
                continue
            case_dir = tmp / case.name
            case_dir.mkdir(exist_ok=True)
            written = write_run_files(case.result, case_dir, figures=figures, drawn=drawn.get(case.name))
            record_output(case_dir)  # each case a run directory of its own (run --force may replace it)
            warnings += [f"{case.name}: {w}" for w in written.warnings]
        warnings += comparison_warnings
        (tmp / REPORT_FILE).write_text(render_report(rep, command=command), encoding="utf-8")
        write_json(tmp / REPRODUCE_FILE, {
            "format": REPRODUCE_FORMAT,
            "quick": rep.quick,
            "overrides": list(rep.overrides),
            "friction_calibration": FRICTION_CALIBRATION,
            "within_factor_two": dict(zip(("count", "total"), within_factor(
                {c.name: c.values for c in rep.cases if c.values is not None}, PREDICTED_NUMBERS)[:2])),
            "cases": table_rows(rep),
            "findings": {f.key: {"statement": f.statement, "criterion": f.criterion,
                                 "ours": to_jsonable(vars(rep.ours[f.key])),
                                 "paper": to_jsonable(vars(rep.paper[f.key]))} for f in FINDINGS},
            "diagnostics": None if rep.diagnostics is None else to_jsonable(dataclasses.asdict(rep.diagnostics)),
        })
    return out_dir, warnings
