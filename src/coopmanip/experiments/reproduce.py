"""Reproduce the paper: run every paper case and set our indexes beside the paper's.

:func:`reproduce` runs the cases of :data:`~coopmanip.experiments.reference.PAPER_CASES`
one after the other; a case that fails (invalid scenario, unreachable task,
synthesis or simulation failure) is recorded with its error and the others still
run. The result holds, per case, our indexes, the paper's, the ratios ours/paper,
and each SPEC §3 finding evaluated on our numbers and on the paper's.
``quick`` designs the quasi-LPV laws on a 2-point grid instead of the paper's 3
(seconds instead of a minute) and runs the diagnostic studies on coarser grids; every
run keeps its full length, so the indexes stay comparable with the paper's.
"""

from __future__ import annotations

import functools
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from coopmanip.experiments.build import Design, TaskPathError, build_design, build_experiment, design_inputs
from coopmanip.experiments.reference import (
    FINDINGS,
    FITTED_NUMBERS,
    PAPER_CASE_NAMES,
    PAPER_CASES,
    PREDICTED_NUMBERS,
    FindingResult,
    IndexValues,
    evaluate_findings,
    paper_values,
    within_factor,
)
from coopmanip.experiments.run import RunResult, run_experiment
from coopmanip.experiments.scenario import (
    FRICTION_CALIBRATION,
    VISCOUS_PER_COULOMB,
    LpvSpec,
    ScenarioError,
    load_scenario,
)
from coopmanip.experiments.synthesis import GameTheoryRecord, PdRecord
from coopmanip.model.arm import KinematicsError
from coopmanip.model.system import SystemError_
from coopmanip.plant import SimulationError
from coopmanip.synthesis.errors import SynthesisError

__all__ = ["CASE_ERRORS", "QUICK_OVERRIDES", "QUICK_GRIDS", "CaseOutcome", "Diagnostics", "HybridGainPoint",
           "SqueezeFilterPoint", "PassiveFrictionVariant", "Reproduction", "reproduce", "case_overrides", "check_cases",
           "diagnose",
           "HYBRID_NATURAL_FREQUENCIES", "WRENCH_CUTOFFS", "DISTURBANCE_SCALES", "SENSOR_SETTINGS", "SensorPoint"]

#: Failures that make one case fail and let the others run.
CASE_ERRORS = (ScenarioError, TaskPathError, SynthesisError, SimulationError, SystemError_, KinematicsError)
#: What ``--quick`` changes, per controller kind.
QUICK_OVERRIDES = {"lpv": ("controller.grid_points=2",)}


@dataclass(frozen=True)
class CaseOutcome:
    """One paper case: our run (or the error that stopped it) and the paper's numbers."""

    name: str
    result: RunResult | None
    error: str | None
    wall_s: float

    @property
    def values(self) -> IndexValues | None:
        if self.result is None:
            return None
        i = self.result.indexes
        return IndexValues(i.L2_x, i.E_tau, i.E_h_oS)

    @property
    def ratios(self) -> IndexValues | None:
        """Ours / paper for each index."""
        ours, paper = self.values, PAPER_CASES[self.name].values if self.name in PAPER_CASES else None
        if ours is None or paper is None:
            return None
        return IndexValues(ours.L2_x / paper.L2_x, ours.E_tau / paper.E_tau, ours.E_h_oS / paper.E_h_oS)


#: The hybrid baseline's unpublished gains, swept as a natural frequency ω_n (rad/s) at ζ = 1:
#: K_p = ω_n², K_d = 2 ω_n (the bundled scenario has ω_n = 10 rad/s).
HYBRID_NATURAL_FREQUENCIES = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 15.0)
#: Wrench-sensor low-pass cutoffs (Hz; None: unfiltered) and disturbance scales of the squeeze study.
WRENCH_CUTOFFS = (None, 10.0, 3.0, 1.0)
DISTURBANCE_SCALES = (1.0, 0.0)
#: Encoder resolutions (counts per revolution; None: exact angles and a velocity sensor) and
#: velocity-filter cutoffs (Hz) of the sensor study: joint velocities by filtered finite differences.
SENSOR_SETTINGS = ((None, None), (65536, 50.0), (16384, 50.0), (16384, 20.0), (4096, 50.0), (4096, 20.0))
#: ``--quick``'s coarser grids of the same studies.
QUICK_GRIDS = {"omega_n": (2.0, 5.0, 10.0), "cutoffs": (None, 1.0), "sensors": ((None, None), (16384, 50.0))}


@dataclass(frozen=True)
class HybridGainPoint:
    """The underactuated hybrid run at one gain, and what two findings say with it."""

    omega_n: float  # rad/s; K_p = ω_n², K_d = 2 ω_n
    values: IndexValues
    tau_excess: float  # E[τ] / mean of the underactuated H∞ runs − 1
    squeeze_excess: float  # E[h_oS] likewise
    game_tracks_best: bool | None  # the finding with this hybrid (fitted numbers not counted)
    hybrid_costs_more: bool | None


@dataclass(frozen=True)
class SqueezeFilterPoint:
    """E[h_oS] with and without squeeze control, for one H∞ law, wrench filter and disturbance scale:
    from the plant's wrenches and from the (filtered) measured ones, as a laboratory computes it."""

    law: str  # "lpv" | "game"
    cutoff: float | None  # Hz, wrench-sensor low-pass (None: unfiltered)
    disturbance: float  # scale of the paper's τ_d
    plant_on: float
    plant_off: float
    measured_on: float
    measured_off: float

    @property
    def plant_cut(self) -> float:
        return self.plant_off / self.plant_on

    @property
    def measured_cut(self) -> float:
        return self.measured_off / self.measured_on


@dataclass(frozen=True)
class SensorPoint:
    """The underactuated H∞ and hybrid runs with encoders of finite resolution and velocity by filtered
    finite differences (the calibration unchanged), and the hybrid finding there."""

    encoder_counts: int | None
    velocity_cutoff: float | None  # Hz
    values: dict[str, IndexValues]  # uarm2-under-lpv, uarm2-under-game, uarm2-under-hybrid
    tau_excess: float
    squeeze_excess: float
    hybrid_costs_more: bool | None
    game_tracks_best: bool | None


@dataclass(frozen=True)
class PassiveFrictionVariant:
    """The underactuated cases with another friction at the passive joint (nothing else changed)."""

    label: str
    coulomb: float | None  # N m at the passive joint (None: the plant's, the default); viscous tied to it
    values: dict[str, IndexValues]  # every case: the underactuated ones re-run, the others as in the main runs
    within: tuple[int, int]  # of the predicted numbers, within a factor of two
    findings: dict[str, bool | None]


@dataclass(frozen=True)
class Diagnostics:
    """Measurements that explain where our numbers and findings differ from the paper's.

    ``separability``: elasticities d ln(index) / d ln(level) of the reference case at the fit
    (10 % steps of the compensated level and of the residual). ``hybrid_sweep``: the
    hybrid's gains. ``squeeze_filter``: E[h_oS] with and without squeeze control against the
    wrench filter and the disturbance. ``sensors``: encoder resolution and velocity filter.
    ``passive_friction``: the underactuated cases with
    other friction at the passive joint. ``game_position_gain``: the range of the eigenvalues
    of ``M̄⁻¹ T11⁻¹ R⁻¹ T12`` (s⁻²) at mid-path, beside the hybrid's ``K_p``.
    """

    separability: dict[str, float]
    hybrid_sweep: tuple[HybridGainPoint, ...]
    squeeze_filter: tuple[SqueezeFilterPoint, ...]
    sensors: tuple[SensorPoint, ...]
    passive_friction: tuple[PassiveFrictionVariant, ...]
    game_position_gain: tuple[float, ...] | None
    hybrid_kp: float | None


@dataclass(frozen=True)
class Reproduction:
    """All cases, the findings on our numbers and on the paper's, and how it was run."""

    cases: tuple[CaseOutcome, ...]
    ours: dict[str, FindingResult]
    paper: dict[str, FindingResult]
    quick: bool
    overrides: tuple[str, ...]
    diagnostics: Diagnostics | None = None

    @property
    def failed(self) -> list[CaseOutcome]:
        return [c for c in self.cases if c.error is not None]


def case_overrides(name: str, *, quick: bool, overrides: Sequence[str]) -> list[str]:
    """The overrides one case runs with: ``--quick``'s for its controller kind, then the user's."""
    kind = _bundled_kind(name) if quick else None
    return [*(QUICK_OVERRIDES.get(kind, ()) if quick else ()), *overrides]


@functools.cache
def _bundled_kind(name: str) -> str:
    """The controller kind of the bundled case ``name`` (read once: a reproduction asks for each case's
    overrides dozens of times)."""
    return load_scenario(name).controller.kind


def check_cases(*, cases: Sequence[str] = PAPER_CASE_NAMES, quick: bool = False, overrides: Sequence[str] = ()) -> None:
    """Load every case with its overrides, so that a bad ``--set`` is refused before anything runs.

    Raises :class:`ScenarioError`.
    """
    for name in cases:
        load_scenario(name, case_overrides(name, quick=quick, overrides=overrides))


def reproduce(
    *,
    cases: Sequence[str] = PAPER_CASE_NAMES,
    quick: bool = False,
    overrides: Sequence[str] = (),
    cache_dir: Path | None = None,
    on_case: Callable[[str, str], None] | None = None,
    on_cases: Callable[[Sequence[CaseOutcome]], None] | None = None,
) -> Reproduction:
    """Run the paper cases (see the module docstring).

    ``overrides`` apply to every case; ``on_case(name, stage)`` is called with the
    stages "build", "simulate" and "done" / "failed: <error>" (for progress display);
    ``on_cases(outcomes)`` once the cases have run, before the diagnostics (the command
    line starts drawing the figures there).
    """
    outcomes: dict[str, CaseOutcome] = {}
    designs = _Designs(cache_dir)
    scenarios = {}
    for name in cases:
        try:
            scenarios[name] = load_scenario(name, case_overrides(name, quick=quick, overrides=overrides))
        except CASE_ERRORS as err:
            outcomes[name] = _failed(name, err, 0.0, on_case)
    # the designs build on a background thread, those that solve no LMIs first; each case runs as soon as its
    # design is ready (in case order among the ready ones), so the first run and the kernels' compile start
    # at once; the outcomes keep the case order
    designs.prepare(sorted(scenarios.values(), key=lambda s: isinstance(s.controller, LpvSpec)))
    remaining = list(scenarios)
    while remaining:
        name = remaining.pop(designs.first_ready([scenarios[n] for n in remaining]))
        start = time.perf_counter()
        try:
            if on_case:
                on_case(name, "build")
            experiment = designs.experiment(scenarios[name])
            if on_case:
                on_case(name, "simulate")
            result = run_experiment(experiment)
            outcomes[name] = CaseOutcome(name, result, None, time.perf_counter() - start)
            if on_case:
                on_case(name, "done")
        except CASE_ERRORS as err:
            outcomes[name] = _failed(name, err, time.perf_counter() - start, on_case)
    outcomes = [outcomes[name] for name in cases]
    if on_cases:
        on_cases(tuple(outcomes))
    ours = {c.name: c.values for c in outcomes if c.values is not None}
    if on_case:
        on_case("diagnostics", "simulate")
    return Reproduction(
        cases=tuple(outcomes),
        ours=evaluate_findings(ours, FITTED_NUMBERS),
        paper=evaluate_findings(paper_values()),
        quick=quick,
        overrides=tuple(overrides),
        diagnostics=diagnose(outcomes, quick=quick, overrides=overrides, cache_dir=cache_dir, designs=designs),
    )


def _failed(name: str, err: Exception, wall_s: float, on_case) -> CaseOutcome:
    message = str(err).replace("\n", "; ")
    if on_case:
        on_case(name, f"failed: {message}")
    return CaseOutcome(name, None, f"{type(err).__name__}: {message}", wall_s)


class _Designs:
    """The designs of one reproduction by :func:`~coopmanip.experiments.build.design_inputs`: the diagnostics'
    variants of a case (another plant, sensors, disturbance) share its design instead of re-checking the path
    and re-certifying the quasi-LPV law dozens of times. A failed design is not kept (it raises again).

    :meth:`prepare` builds the cases' designs on a background thread, so that their path checks and syntheses
    (seconds each on a first run) overlap the first simulation, which waits on the kernels' first compile (the
    compile runs beside it, in a second process, and numba's LLVM work releases the GIL)."""

    def __init__(self, cache_dir: Path | None):
        self.cache_dir = cache_dir
        self._made: dict[str, Future] = {}
        self._lock = threading.Lock()

    def prepare(self, scenarios: Sequence) -> None:
        """Start building the designs of ``scenarios``, in order, on one background thread (a design that
        fails is left to :meth:`design`, which raises its error in its case)."""
        todo = []
        with self._lock:
            for scenario in scenarios:
                key = design_inputs(scenario)
                if key not in self._made:
                    self._made[key] = Future()
                    todo.append((scenario, self._made[key]))

        def build_all() -> None:
            for scenario, future in todo:
                self._build(scenario, future)

        threading.Thread(target=build_all, name="coopmanip-designs", daemon=True).start()

    def first_ready(self, scenarios: Sequence) -> int:
        """The index of the first of ``scenarios`` whose design is built (or failed), after waiting for one if
        none is yet; 0 when none of them is being built (the caller then builds it)."""
        with self._lock:
            futures = [self._made.get(design_inputs(s)) for s in scenarios]
        pending = [f for f in futures if f is not None]
        if pending and not any(f.done() for f in pending):
            wait(pending, return_when=FIRST_COMPLETED)
        return next((i for i, f in enumerate(futures) if f is not None and f.done()), 0)

    def _build(self, scenario, future: Future) -> None:
        try:
            future.set_result(build_design(scenario, cache_dir=self.cache_dir))
        except BaseException as err:  # noqa: BLE001  (raised to the caller of design())
            future.set_exception(err)

    def design(self, scenario) -> Design:
        """The design of ``scenario``: built once, here or on the background thread (then waited for). A failure
        is raised to the first caller that asks for it and forgotten, so that the next call builds, and raises,
        again."""
        key = design_inputs(scenario)
        with self._lock:
            future, owner = self._made.get(key), False
            if future is None:
                future, owner = self._made.setdefault(key, Future()), True
        if owner:
            self._build(scenario, future)
        try:
            return future.result()
        except BaseException:
            with self._lock:
                if self._made.get(key) is future:
                    del self._made[key]
            raise

    def experiment(self, scenario):
        return build_experiment(scenario, design=self.design(scenario))


def _run(name: str, extra: Sequence[str], *, quick: bool, overrides: Sequence[str], cache_dir: Path | None,
         designs: _Designs | None = None):
    """One extra run of case ``name`` with ``extra`` overrides after the case's own (``None`` if it fails)."""
    designs = designs or _Designs(cache_dir)
    try:
        scenario = load_scenario(name, [*case_overrides(name, quick=quick, overrides=overrides), *extra])
        return run_experiment(designs.experiment(scenario))
    except CASE_ERRORS:
        return None


def _values(result) -> IndexValues:
    i = result.indexes
    return IndexValues(i.L2_x, i.E_tau, i.E_h_oS)


def diagnose(outcomes: Sequence[CaseOutcome], *, quick: bool, overrides: Sequence[str],
             cache_dir: Path | None = None, designs: _Designs | None = None) -> Diagnostics:
    """The measurements of :class:`Diagnostics` (extra runs, no files)."""
    import numpy as np

    from coopmanip.experiments.indexes import performance_indexes
    from coopmanip.model.system import chain_terms, reduced_dynamics
    from coopmanip.simulation import measured_arrays

    kw = dict(quick=quick, overrides=overrides, cache_dir=cache_dir, designs=designs or _Designs(cache_dir))
    omegas = QUICK_GRIDS["omega_n"] if quick else HYBRID_NATURAL_FREQUENCIES
    cutoffs = QUICK_GRIDS["cutoffs"] if quick else WRENCH_CUTOFFS
    sensor_settings = QUICK_GRIDS["sensors"] if quick else SENSOR_SETTINGS
    by_name = {c.name: c for c in outcomes if c.result is not None}
    ours = {n: c.values for n, c in by_name.items()}

    # separability of the two fitted levels at the fit
    separability: dict[str, float] = {}
    ref = by_name.get("uarm2-full-game")
    if ref is not None:
        comp = ref.result.scenario.compensation
        plant = ref.result.scenario.plant
        c, total = float(np.max(comp.coulomb)), float(np.max(plant.coulomb))
        r = total - c
        step = 1.1
        more_c = [f"compensation.coulomb={step * c!r}", f"compensation.viscous={VISCOUS_PER_COULOMB * step * c!r}",
                  f"plant.coulomb={step * c + r!r}", f"plant.viscous={VISCOUS_PER_COULOMB * (step * c + r)!r}"]
        runs = {"compensated": _run("uarm2-full-game", more_c, **kw),
                "residual": _run("uarm2-full-game", [f"plant.coulomb={c + step * r!r}",
                                                     f"plant.viscous={VISCOUS_PER_COULOMB * (c + step * r)!r}"], **kw)}
        base = ref.result.indexes
        for level, res in runs.items():
            if res is not None and c > 0 and r > 0:
                for idx in ("L2_x", "E_tau"):
                    separability[f"{idx}/{level}"] = float(np.log(getattr(res.indexes, idx) / getattr(base, idx))
                                                           / np.log(step))

    # the hybrid's unpublished gains
    sweep = []
    if {"uarm2-under-lpv", "uarm2-under-game"} <= set(ours):
        hinf = [ours["uarm2-under-lpv"], ours["uarm2-under-game"]]
        for w in omegas:
            res = _run("uarm2-under-hybrid", [f"controller.kp={w * w!r}", f"controller.kd={2 * w!r}"], **kw)
            if res is None:
                continue
            v = _values(res)
            found = evaluate_findings({**ours, "uarm2-under-hybrid": v}, FITTED_NUMBERS)
            sweep.append(HybridGainPoint(
                w, v, v.E_tau / np.mean([h.E_tau for h in hinf]) - 1, v.E_h_oS / np.mean([h.E_h_oS for h in hinf]) - 1,
                found["game_tracks_best"].holds, found["hybrid_costs_more"].holds))

    # squeeze on/off against the wrench filter and the disturbance
    filt = []
    for law in ("lpv", "game"):
        for scale in DISTURBANCE_SCALES:
            for fc in cutoffs:
                extra = [f"disturbance.scale={scale!r}"] + ([] if fc is None else [f"sensors.wrench_filter={fc!r}"])
                pair = [_run(name, extra, **kw) for name in (f"uarm2-under-{law}", f"uarm2-under-{law}-nosqueeze")]
                if any(p is None for p in pair):
                    continue
                t_r = pair[0].scenario.t_r
                meas = [performance_indexes(measured_arrays(p.arrays), t_r=t_r).E_h_oS for p in pair]
                filt.append(SqueezeFilterPoint(law, fc, scale, pair[0].indexes.E_h_oS, pair[1].indexes.E_h_oS,
                                               meas[0], meas[1]))

    # encoders and filtered finite-difference velocities
    sensor_points = []
    trio = ("uarm2-under-lpv", "uarm2-under-game", "uarm2-under-hybrid")
    for counts, fv in sensor_settings:
        extra = [] if counts is None else [f"sensors.encoder_counts={counts}", f"sensors.velocity_filter={fv!r}"]
        runs = {name: (ours.get(name) if not extra else None) for name in trio}
        for name in trio:
            if runs[name] is None:
                res = _run(name, extra, **kw)
                runs[name] = None if res is None else _values(res)
        if any(v is None for v in runs.values()):
            continue
        hinf = [runs["uarm2-under-lpv"], runs["uarm2-under-game"]]
        found = evaluate_findings({**ours, **runs}, FITTED_NUMBERS)
        sensor_points.append(SensorPoint(
            counts, fv, runs, runs["uarm2-under-hybrid"].E_tau / np.mean([h.E_tau for h in hinf]) - 1,
            runs["uarm2-under-hybrid"].E_h_oS / np.mean([h.E_h_oS for h in hinf]) - 1,
            found["hybrid_costs_more"].holds, found["game_tracks_best"].holds))

    # friction at the passive joint
    variants = []
    residual = float(FRICTION_CALIBRATION["residual_coulomb"])
    under = [n for n in PAPER_CASE_NAMES if n.startswith("uarm2-under-")]
    for label, value in (("the plant's, as every joint (default)", None), ("the residual only", residual),
                         ("none", 0.0)):
        values = dict(ours)
        if value is not None:
            extra = [f"plant.passive_coulomb={value!r}", f"plant.passive_viscous={VISCOUS_PER_COULOMB * value!r}"]
            for name in under:
                res = _run(name, extra, **kw)
                if res is None:
                    values.pop(name, None)
                else:
                    values[name] = _values(res)
        count, total, _ = within_factor(values, PREDICTED_NUMBERS)
        found = evaluate_findings(values, FITTED_NUMBERS)
        variants.append(PassiveFrictionVariant(label, value, values, (count, total),
                                               {k: f.holds for k, f in found.items()}))

    gain = None
    if ref is not None and isinstance(ref.result.synthesis, GameTheoryRecord):
        sol = ref.result.synthesis.solution
        task = ref.result.trajectory
        mid = len(task.t) // 2
        dyn = reduced_dynamics(chain_terms(ref.result.nominal, task.x_o_des[mid], task.dx_o_des[mid]))
        K = np.linalg.solve(dyn.M, np.linalg.solve(sol.T11, np.linalg.solve(sol.R, sol.T12)))
        gain = tuple(float(e) for e in np.sort(np.linalg.eigvals(K).real))
    hybrid = by_name.get("uarm2-under-hybrid")
    kp = None
    if hybrid is not None:
        syn = hybrid.result.synthesis
        kp = float(np.max(syn.kp)) if isinstance(syn, PdRecord) else float("nan")
    return Diagnostics(separability, tuple(sweep), tuple(filt), tuple(sensor_points), tuple(variants), gain, kp)


__all__ += ["FINDINGS"]
