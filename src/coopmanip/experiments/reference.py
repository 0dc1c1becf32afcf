"""The paper's reference numbers (SPEC §3) and its findings, as tests on any set of numbers.

Every number is the paper's, measured on the real robot (averages of 5 runs):
Table II (fully actuated), Table III (underactuated) and the text of §6.2 (squeeze
control off; hybrid position/force control). For the runs without squeeze control
the paper gives only E[h_oS] and says L2[x̃] and E[τ] are "close to the values of
Table III"; those two are therefore the Table III values, marked approximate.

Each finding is a function of a ``{case: IndexValues}`` mapping, so the same test
is applied to our runs and to the paper's own numbers, and nothing is hard-coded
as holding. The criteria (what "about three-fold" or "~70 % more" is taken to
mean) are stated in each finding's ``criterion``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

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


@dataclass(frozen=True)
class FindingResult:
    """The outcome of one finding on one set of numbers."""

    holds: bool | None  # None: not evaluated (a case is missing)
    detail: str  # the numbers behind it


@dataclass(frozen=True)
class Finding:
    key: str
    statement: str  # as the paper (SPEC §3) puts it
    criterion: str  # how we decide it from the numbers
    needs: tuple[str, ...]
    test: Callable[[Mapping[str, IndexValues]], FindingResult] = field(repr=False)

    def evaluate(self, values: Mapping[str, IndexValues]) -> FindingResult:
        missing = [n for n in self.needs if n not in values]
        if missing:
            return FindingResult(None, f"not evaluated: no result for {', '.join(missing)}")
        return self.test(values)


def _pct(x: float) -> str:
    return f"{100 * x:+.0f} %"


def _game_tracks_best(v):
    full = v["uarm2-full-game"].L2_x < v["uarm2-full-lpv"].L2_x
    under_rivals = ("uarm2-under-lpv", "uarm2-under-hybrid")
    under = all(v["uarm2-under-game"].L2_x < v[r].L2_x for r in under_rivals)
    detail = (f"fully actuated: game {v['uarm2-full-game'].L2_x:.4g} vs LPV {v['uarm2-full-lpv'].L2_x:.4g}; "
              f"underactuated: game {v['uarm2-under-game'].L2_x:.4g} vs LPV {v['uarm2-under-lpv'].L2_x:.4g}, "
              f"hybrid {v['uarm2-under-hybrid'].L2_x:.4g}")
    return FindingResult(full and under, detail)


def _lpv_least_torque(v):
    full = v["uarm2-full-lpv"].E_tau < v["uarm2-full-game"].E_tau
    under = all(v["uarm2-under-lpv"].E_tau < v[r].E_tau for r in ("uarm2-under-game", "uarm2-under-hybrid"))
    detail = (f"fully actuated: LPV {v['uarm2-full-lpv'].E_tau:.4g} vs game {v['uarm2-full-game'].E_tau:.4g}; "
              f"underactuated: LPV {v['uarm2-under-lpv'].E_tau:.4g} vs game {v['uarm2-under-game'].E_tau:.4g}, "
              f"hybrid {v['uarm2-under-hybrid'].E_tau:.4g} (N m s)")
    return FindingResult(full and under, detail)


def _squeeze_cuts(v):
    r_lpv = v["uarm2-under-lpv-nosqueeze"].E_h_oS / v["uarm2-under-lpv"].E_h_oS
    r_game = v["uarm2-under-game-nosqueeze"].E_h_oS / v["uarm2-under-game"].E_h_oS
    mean = 0.5 * (r_lpv + r_game)
    holds = r_lpv > 1 and r_game > 1 and 2.0 <= mean <= 4.5
    return FindingResult(holds, f"E[h_oS] off/on: LPV {r_lpv:.2f}×, game {r_game:.2f}×, mean {mean:.2f}×")


def _hybrid_costs_more(v):
    hinf = ("uarm2-under-lpv", "uarm2-under-game")
    tau_ref = sum(v[n].E_tau for n in hinf) / 2
    sq_ref = sum(v[n].E_h_oS for n in hinf) / 2
    d_tau = v["uarm2-under-hybrid"].E_tau / tau_ref - 1
    d_sq = v["uarm2-under-hybrid"].E_h_oS / sq_ref - 1
    holds = 0.35 <= d_tau <= 1.40 and 0.20 <= d_sq <= 0.80
    return FindingResult(holds, f"hybrid vs mean of the underactuated H∞ runs: E[τ] {_pct(d_tau)}, "
                                f"E[h_oS] {_pct(d_sq)}")


def _under_like_full(v):
    ratios = {
        f"{ctrl} {idx}": getattr(v[f"uarm2-under-{ctrl}"], idx) / getattr(v[f"uarm2-full-{ctrl}"], idx)
        for ctrl in ("lpv", "game")
        for idx in ("L2_x", "E_tau")
    }
    holds = all(2 / 3 <= r <= 1.5 for r in ratios.values())
    names = {"L2_x": "L2", "E_tau": "E[τ]"}
    detail = "underactuated/fully actuated: " + ", ".join(
        f"{k.split()[0]} {names[k.split()[1]]} {r:.2f}" for k, r in ratios.items()
    )
    return FindingResult(holds, detail)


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


def evaluate_findings(values: Mapping[str, IndexValues]) -> dict[str, FindingResult]:
    """Every finding on one set of numbers (``{case name: IndexValues}``)."""
    return {f.key: f.evaluate(values) for f in FINDINGS}


def paper_values() -> dict[str, IndexValues]:
    """The paper's numbers keyed by case name."""
    return {name: case.values for name, case in PAPER_CASES.items()}


__all__ += ["paper_values"]
