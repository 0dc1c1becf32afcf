"""The paper's reference numbers (SPEC §3) and its findings, as tests on any set of numbers.

Every number is the paper's, measured on the real robot (averages of 5 runs):
Table II (fully actuated), Table III (underactuated) and the text of §6.2 (squeeze
control off; hybrid position/force control). For the runs without squeeze control
the paper gives only E[h_oS] and says L2[x̃] and E[τ] are "close to the values of
Table III"; those two are therefore the Table III values, marked approximate.

Each finding is a set of numerical relations on a ``{case: IndexValues}`` mapping,
so the same test is applied to our runs and to the paper's own numbers, and nothing
is hard-coded as holding. The criteria (what "about three-fold" or "~70 % more" is
taken to mean) are stated in each finding's ``criterion``. On our runs a relation that
uses a fitted number (:data:`FITTED_NUMBERS`) does not count: no finding is decided
by a number that was fitted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

from coopmanip.experiments.scenario import FRICTION_CALIBRATION

__all__ = [
    "IndexValues",
    "PaperCase",
    "PAPER_CASES",
    "PAPER_CASE_NAMES",
    "Finding",
    "FindingResult",
    "FINDINGS",
    "evaluate_findings",
]


@dataclass(frozen=True)
class IndexValues:
    """L2[x̃], E[τ] (N m s), E[h_oS] (N s)."""

    L2_x: float
    E_tau: float
    E_h_oS: float


@dataclass(frozen=True)
class PaperCase:
    """One configuration of the paper with its measured indexes and where they come from."""

    name: str  # the bundled scenario that reproduces it
    configuration: str
    controller: str
    values: IndexValues
    source: str
    approximate: tuple[str, ...] = ()  # indexes the paper gives only as "≈ Table III"


PAPER_CASES: dict[str, PaperCase] = {
    c.name: c
    for c in (
        PaperCase("uarm2-full-lpv", "fully actuated", "quasi-LPV (γ = 1.25)",
                  IndexValues(0.01815, 0.8318, 0.2193), "Table II"),
        PaperCase("uarm2-full-game", "fully actuated", "game theory (γ = 4)",
                  IndexValues(0.01158, 1.1200, 0.3875), "Table II"),
        PaperCase("uarm2-under-lpv", "underactuated", "quasi-LPV",
                  IndexValues(0.0154, 0.9976, 0.4477), "Table III"),
        PaperCase("uarm2-under-game", "underactuated", "game theory",
                  IndexValues(0.0103, 1.0609, 0.3973), "Table III"),
        PaperCase("uarm2-under-lpv-nosqueeze", "underactuated, squeeze control off", "quasi-LPV",
                  IndexValues(0.0154, 0.9976, 1.6319), "§6.2 text (L2, E[τ] ≈ Table III)", ("L2_x", "E_tau")),
        PaperCase("uarm2-under-game-nosqueeze", "underactuated, squeeze control off", "game theory",
                  IndexValues(0.0103, 1.0609, 0.9250), "§6.2 text (L2, E[τ] ≈ Table III)", ("L2_x", "E_tau")),
        PaperCase("uarm2-under-hybrid", "underactuated", "hybrid position/force (refs 7–8)",
                  IndexValues(0.0128, 1.7781, 0.5741), "§6.2 text"),
    )
}
PAPER_CASE_NAMES = tuple(PAPER_CASES)


#: The numbers the calibration fitted (SPEC §1, §6; the bundled calibration.toml): the reference
#: case's L2[x̃] and E[τ] (Table II).
FITTED_NUMBERS = frozenset((FRICTION_CALIBRATION["scenario"], k) for k in FRICTION_CALIBRATION["fitted"])
#: The reported numbers a reproduction predicts (the target of SPEC §6): every case's three indexes
#: except the reference case's, the four "≈ Table III" ones included (18 numbers).
PREDICTED_NUMBERS = tuple((name, index) for name in PAPER_CASE_NAMES if name != "uarm2-full-game"
                          for index in ("L2_x", "E_tau", "E_h_oS"))


@dataclass(frozen=True)
class Comparison:
    """One numerical relation a finding rests on, and the numbers it uses."""

    text: str  # the relation with its numbers
    holds: bool
    uses: frozenset[tuple[str, str]]  # (case, index)


@dataclass(frozen=True)
class FindingResult:
    """The outcome of one finding on one set of numbers."""

    holds: bool | None  # None: not evaluated (a case is missing, or every relation uses a fitted number)
    detail: str  # the numbers behind it
    excluded: tuple[str, ...] = ()  # relations left out of the verdict: they use a fitted number


@dataclass(frozen=True)
class Finding:
    key: str
    statement: str  # as the paper (SPEC §3) puts it
    criterion: str  # how we decide it from the numbers
    needs: tuple[str, ...]
    test: Callable[[Mapping[str, IndexValues]], list[Comparison]] = field(repr=False)

    def evaluate(self, values: Mapping[str, IndexValues], fitted: frozenset = frozenset()) -> FindingResult:
        """The verdict from the relations that use no ``fitted`` number (``(case, index)`` pairs):
        a finding is never decided by a number that was fitted."""
        missing = [n for n in self.needs if n not in values]
        if missing:
            return FindingResult(None, f"not evaluated: no result for {', '.join(missing)}")
        comparisons = self.test(values)
        kept = [c for c in comparisons if not (c.uses & fitted)]
        excluded = tuple(c.text for c in comparisons if c.uses & fitted)
        detail = "; ".join(c.text + ("" if c in kept else " [uses a fitted number: not counted]")
                           for c in comparisons)
        holds = all(c.holds for c in kept) if kept else None
        return FindingResult(holds, detail, excluded)


def _pct(x: float) -> str:
    return f"{100 * x:+.0f} %"


def _less(v, idx: str, a: str, b: str, label: str) -> Comparison:
    x, y = getattr(v[a], idx), getattr(v[b], idx)
    return Comparison(f"{label} {x:.4g} {'<' if x < y else '≥'} {y:.4g}", x < y, frozenset({(a, idx), (b, idx)}))


def _game_tracks_best(v):
    return [_less(v, "L2_x", "uarm2-full-game", "uarm2-full-lpv", "fully actuated: game vs LPV"),
            _less(v, "L2_x", "uarm2-under-game", "uarm2-under-lpv", "underactuated: game vs LPV"),
            _less(v, "L2_x", "uarm2-under-game", "uarm2-under-hybrid", "underactuated: game vs hybrid")]


def _lpv_least_torque(v):
    return [_less(v, "E_tau", "uarm2-full-lpv", "uarm2-full-game", "fully actuated: LPV vs game"),
            _less(v, "E_tau", "uarm2-under-lpv", "uarm2-under-game", "underactuated: LPV vs game"),
            _less(v, "E_tau", "uarm2-under-lpv", "uarm2-under-hybrid", "underactuated: LPV vs hybrid")]


def _squeeze_cuts(v):
    names = ("uarm2-under-lpv", "uarm2-under-lpv-nosqueeze", "uarm2-under-game", "uarm2-under-game-nosqueeze")
    r_lpv = v["uarm2-under-lpv-nosqueeze"].E_h_oS / v["uarm2-under-lpv"].E_h_oS
    r_game = v["uarm2-under-game-nosqueeze"].E_h_oS / v["uarm2-under-game"].E_h_oS
    mean = 0.5 * (r_lpv + r_game)
    holds = r_lpv > 1 and r_game > 1 and 2.0 <= mean <= 4.5
    return [Comparison(f"E[h_oS] off/on: LPV {r_lpv:.2f}×, game {r_game:.2f}×, mean {mean:.2f}×", holds,
                       frozenset((n, "E_h_oS") for n in names))]


def _hybrid_costs_more(v):
    hinf = ("uarm2-under-lpv", "uarm2-under-game")
    out = []
    for idx, label, lo, hi in (("E_tau", "E[τ]", 0.35, 1.40), ("E_h_oS", "E[h_oS]", 0.20, 0.80)):
        ref = sum(getattr(v[n], idx) for n in hinf) / 2
        d = getattr(v["uarm2-under-hybrid"], idx) / ref - 1
        out.append(Comparison(f"hybrid vs mean of the underactuated H∞ runs: {label} {_pct(d)}", lo <= d <= hi,
                              frozenset({("uarm2-under-hybrid", idx), *((n, idx) for n in hinf)})))
    return out


def _under_like_full(v):
    names = {"L2_x": "L2", "E_tau": "E[τ]"}
    out = []
    for ctrl in ("lpv", "game"):
        for idx in ("L2_x", "E_tau"):
            under, full = f"uarm2-under-{ctrl}", f"uarm2-full-{ctrl}"
            r = getattr(v[under], idx) / getattr(v[full], idx)
            out.append(Comparison(f"underactuated/fully actuated {ctrl} {names[idx]} {r:.2f}", 2 / 3 <= r <= 1.5,
                                  frozenset({(under, idx), (full, idx)})))
    return out


FINDINGS: tuple[Finding, ...] = (
    Finding("game_tracks_best", "game theory tracks best",
            "game theory's L2[x̃] is the smallest in each configuration (vs quasi-LPV; underactuated also vs hybrid)",
            ("uarm2-full-game", "uarm2-full-lpv", "uarm2-under-game", "uarm2-under-lpv", "uarm2-under-hybrid"),
            _game_tracks_best),
    Finding("lpv_least_torque", "quasi-LPV spends the least torque",
            "quasi-LPV's E[τ] is the smallest in each configuration (vs game theory; underactuated also vs hybrid)",
            ("uarm2-full-game", "uarm2-full-lpv", "uarm2-under-game", "uarm2-under-lpv", "uarm2-under-hybrid"),
            _lpv_least_torque),
    Finding("squeeze_cuts_3x", "squeeze control cuts E[h_oS] about three-fold",
            "E[h_oS] without / with squeeze control exceeds 1 for both H∞ laws and averages 2×–4.5×",
            ("uarm2-under-lpv", "uarm2-under-game", "uarm2-under-lpv-nosqueeze", "uarm2-under-game-nosqueeze"),
            _squeeze_cuts),
    Finding("hybrid_costs_more", "the hybrid controller spends ~70 % more torque and ~40 % more squeeze",
            "hybrid vs the mean of the two underactuated H∞ runs: E[τ] +35 % to +140 % and E[h_oS] +20 % to +80 % "
            "(half to twice the paper's excess)",
            ("uarm2-under-hybrid", "uarm2-under-lpv", "uarm2-under-game"), _hybrid_costs_more),
    Finding("under_like_full", "the underactuated system performs almost like the fully actuated one",
            "for both H∞ laws, underactuated / fully actuated L2[x̃] and E[τ] each within [2/3, 3/2]",
            ("uarm2-full-lpv", "uarm2-full-game", "uarm2-under-lpv", "uarm2-under-game"), _under_like_full),
)


def evaluate_findings(values: Mapping[str, IndexValues], fitted: frozenset = frozenset()) -> dict[str, FindingResult]:
    """Every finding on one set of numbers (``{case name: IndexValues}``); relations that use a
    ``fitted`` number do not count (:meth:`Finding.evaluate`)."""
    return {f.key: f.evaluate(values, fitted) for f in FINDINGS}


def within_factor(values: Mapping[str, IndexValues], numbers=PREDICTED_NUMBERS, factor: float = 2.0):
    """``(count, total, misses)``: how many of ``numbers`` (``(case, index)``) are within ``factor`` of the
    paper's, and the ``(case, index, ratio)`` of those that are not (a missing case counts as a miss)."""
    misses = []
    for name, idx in numbers:
        if name not in values:
            misses.append((name, idx, None))
            continue
        r = getattr(values[name], idx) / getattr(PAPER_CASES[name].values, idx)
        if not 1 / factor <= r <= factor:
            misses.append((name, idx, r))
    return len(numbers) - len(misses), len(numbers), misses


def paper_values() -> dict[str, IndexValues]:
    """The paper's numbers keyed by case name."""
    return {name: case.values for name, case in PAPER_CASES.items()}


__all__ += ["paper_values", "Comparison", "FITTED_NUMBERS", "PREDICTED_NUMBERS", "within_factor"]
