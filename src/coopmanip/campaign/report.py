"""Reports of a campaign: distributions of the indexes, figures, and paired comparisons.

For each index the summary gives, over the samples that finished, the mean, standard
deviation, 5th/50th/95th percentiles and the worst case (the largest value, and the
sample that reached it, so it can be replayed with
:func:`coopmanip.campaign.runner.sample_case`); over all samples, the share that
diverged; for a quasi-LPV controller alone, over the finished ones, the share that left its validity set
(``max |ρ_i|/P_i > 1`` or ``max |ρ̇_i|/ν_i > 1``, paper §4: "P and ν must be checked"): the design's LMIs
certify its H∞ level only there. Another law (game theory, computed torque, hybrid) has no such set, and its
summary reports no ρ/ν validity (:func:`reports_validity`; the ratio columns stay in ``results.parquet``).

Files (all written atomically, figures on their own Agg canvas):

* ``summary.json`` (by the runner), ``summary.md``: the table above;
* ``figures/index_histograms.png``, ``figures/index_boxplots.png``;
* comparison mode, in the parent folder: ``comparison.json``, ``comparison.md``,
  ``figures/comparison_boxplots.png``: one row per controller, and the paired
  differences ``other − baseline`` per sample (identical draws), with their mean, a
  95 % confidence interval of the mean (normal approximation) and the share of samples
  where the other controller did better (smaller).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from coopmanip.files import atomic_file

__all__ = [
    "REPORT_INDEXES",
    "SUMMARY_COLUMNS",
    "STATUS_NAMES",
    "QUASI_LPV_LAW",
    "VALIDITY_INDEXES",
    "reports_validity",
    "summarize",
    "write_report",
    "compare",
    "write_comparison",
]

#: Indexes reported, with their units (smaller is better for all).
REPORT_INDEXES: dict[str, str] = {
    "L2_x": "m, m/s, rad, rad/s",
    "E_tau": "N m s",
    "E_h_oS": "N s",
    "final_error": "m, rad",
    "rho_ratio_max": "fraction of P",
    "rate_ratio_max": "fraction of ν",
}
_LABELS = {"L2_x": "L2[x̃]", "E_tau": "E[τ]", "E_h_oS": "E[h_oS]", "final_error": "final error",
           "rho_ratio_max": "max |ρ|/P", "rate_ratio_max": "max |ρ̇|/ν"}
SUMMARY_COLUMNS = ("sample", "status", *REPORT_INDEXES, "lpv_valid")
STATUS_NAMES = {0: "finished", 1: "unreachable", 2: "non_finite", 3: "speed"}
MARKDOWN_FILE, COMPARISON_JSON, COMPARISON_MD = "summary.md", "comparison.json", "comparison.md"
FIGURES_DIR = "figures"
_DPI = 110


# --- numbers ----------------------------------------------------------------------------------


def _stats(values: np.ndarray, samples: np.ndarray) -> dict[str, Any]:
    ok = np.isfinite(values)
    v, s = values[ok], samples[ok]
    if v.size == 0:
        return {"n": 0, "mean": None, "std": None, "p5": None, "p50": None, "p95": None, "worst": None,
                "worst_sample": None}
    k = int(np.argmax(v))
    p5, p50, p95 = np.percentile(v, [5, 50, 95])
    return {"n": int(v.size), "mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
            "p5": float(p5), "p50": float(p50), "p95": float(p95), "worst": float(v[k]), "worst_sample": int(s[k])}


def _columns(table: pa.Table) -> dict[str, np.ndarray]:
    out = {}
    for name in ("sample", "status", *REPORT_INDEXES):
        out[name] = table.column(name).to_numpy(zero_copy_only=False)
    out["lpv_valid"] = np.asarray(table.column("lpv_valid").fill_null(False).to_numpy(zero_copy_only=False), bool)
    for name in ("fault_time", "fault_delay", "fault_joint"):
        if name in table.column_names:
            out[name] = table.column(name).to_numpy(zero_copy_only=False)
    return out


#: The position law whose design holds on a validity set (the quasi-LPV law: its LMIs, eqs. (17)–(19), are
#: solved for ρ ∈ P and |ρ̇| ≤ ν, paper §4): the ρ/ν validity of a campaign is reported for it alone.
QUASI_LPV_LAW = "LpvLaw"
#: Index columns that measure the ρ/ν validity (fractions of P and ν), reported for a quasi-LPV law only.
VALIDITY_INDEXES = ("rho_ratio_max", "rate_ratio_max")


def reports_validity(law: str | None) -> bool:
    """Whether a campaign of the position law named ``law`` (its class name) reports ρ/ν validity: only a
    quasi-LPV design has a validity set; for any other law the ratios measure nothing it relies on."""
    return law == QUASI_LPV_LAW


def summarize(table: pa.Table, *, law: str | None = None) -> dict[str, Any]:
    """Distribution of every index of a campaign's results (module docstring); ``law``: the position law's class
    name, ρ/ν validity (``lpv_violation_share``, the ratio indexes) given only for a quasi-LPV law
    (:func:`reports_validity`), ``None`` otherwise."""
    c = _columns(table)
    n = int(c["sample"].size)
    finished = c["status"] == 0
    k = int(finished.sum())
    counts = {name: int((c["status"] == code).sum()) for code, name in STATUS_NAMES.items()}
    validity = reports_validity(law)
    names = [name for name in REPORT_INDEXES if validity or name not in VALIDITY_INDEXES]
    return {
        "samples_run": n,
        "finished": k,
        "diverged_share": (n - k) / n if n else None,
        "status_counts": counts,
        "lpv_violation_share": float((~c["lpv_valid"][finished]).mean()) if k and validity else None,
        "indexes": {name: {**_stats(c[name], c["sample"]), "unit": REPORT_INDEXES[name]} for name in names},
    }


def _validity_line(summary: Mapping[str, Any]) -> str:
    """What the summary says of the ρ/ν validity set (module docstring)."""
    if not reports_validity(summary.get("controller")):
        return (f"- ρ/ν validity: not applicable; the {summary.get('controller')} position law has no validity "
                "set (only the quasi-LPV design's LMIs are solved on a set ρ ∈ P, |ρ̇| ≤ ν)")
    return (f"- left the quasi-LPV validity set (max |ρ|/P > 1 or max |ρ̇|/ν > 1): "
            f"{_pct(summary['lpv_violation_share'])} of the finished samples: the design's LMIs (eqs. 17–19) "
            "certify its H∞ level only while ρ stays in P and |ρ̇| within ν, so these samples ran outside that "
            "guarantee")


# --- files ------------------------------------------------------------------------------------


def _write_text(path: Path, text: str) -> None:
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _figure(ncols: int, nrows: int, size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=False).ravel()


def _save(fig, path: Path) -> Path:
    with atomic_file(path) as tmp:
        fig.savefig(tmp, format="png", dpi=_DPI)
    return path


def _fmt(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, int):
        return str(v)
    return f"{v:.4g}"


def _index_figures(data: Mapping[str, np.ndarray], out: Path, title: str, names: list[str]) -> list[Path]:
    fig, axes = _figure(3, 2, (11, 6))
    for ax, name in zip(axes, names):
        v = data[name][np.isfinite(data[name])]
        if v.size:
            ax.hist(v, bins=min(50, max(5, int(np.sqrt(v.size)))), color="C0", alpha=0.8)
            if name.endswith("ratio_max"):
                ax.axvline(1.0, color="C3", lw=1, ls="--", label="bound")
                ax.legend()
        ax.set_xlabel(f"{_LABELS[name]} ({REPORT_INDEXES[name]})")
        ax.set_ylabel("samples")
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title}: distribution of the indexes over the finished samples")
    paths = [_save(fig, out / "index_histograms.png")]
    fig, axes = _figure(3, 2, (11, 6))
    for ax, name in zip(axes, names):
        v = data[name][np.isfinite(data[name])]
        if v.size:
            ax.boxplot([v], whis=(5, 95), showmeans=True)
        ax.set_xticks([1], [_LABELS[name]])
        ax.set_ylabel(REPORT_INDEXES[name])
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title}: box = quartiles, whiskers = 5–95 %, triangle = mean")
    paths.append(_save(fig, out / "index_boxplots.png"))
    return paths


def _md(label: str) -> str:
    """A label inside a Markdown table cell (``|`` escaped)."""
    return label.replace("|", "\\|")


def _stats_table(rows: list[tuple[str, dict]]) -> list[str]:
    lines = ["| index | unit | mean | std | p5 | p50 | p95 | worst | worst sample |",
             "|---|---|---|---|---|---|---|---|---|"]
    for label, s in rows:
        lines.append(f"| {_md(label)} | {s['unit']} | {_fmt(s['mean'])} | {_fmt(s['std'])} | {_fmt(s['p5'])} | "
                     f"{_fmt(s['p50'])} | {_fmt(s['p95'])} | {_fmt(s['worst'])} | {_fmt(s['worst_sample'])} |")
    return lines


def _pct(v) -> str:
    return "—" if v is None else f"{100 * v:.2f} %"


def _fault_delay_figure(table, out: Path, title: str) -> Path | None:
    """Tracking and squeeze indexes against the fault's detection delay (campaigns over faults,
    SPEC §7); colours mark the failing joint when it is drawn too."""
    if "fault_delay" not in table.column_names:
        return None
    data = _columns(table)
    ok = data["status"] == 0
    delay = 1e3 * data["fault_delay"][ok]
    joint = np.floor(data["fault_joint"][ok]).astype(int) if "fault_joint" in data else None
    fig, axes = _figure(2, 1, (10, 4))
    for ax, name in zip(axes, ("L2_x", "E_h_oS")):
        if joint is None:
            ax.plot(delay, data[name][ok], ".", color="C0", ms=4)
        else:
            for j in np.unique(joint):
                sel = joint == j
                ax.plot(delay[sel], data[name][ok][sel], ".", ms=4, color=f"C{(j - 1) % 10}", label=f"joint {j}")
            ax.legend(fontsize="small", ncol=2)
        ax.set_xlabel("detection delay (ms)")
        ax.set_ylabel(f"{_LABELS[name]} ({REPORT_INDEXES[name]})")
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title}: indexes against the fault's detection delay (finished samples)")
    return _save(fig, out / "fault_delay.png")


def write_report(out_dir: Path | str, summary: Mapping[str, Any], *, title: str = "campaign") -> list[Path]:
    """``summary.md`` and the figures of a finished campaign folder; returns the paths."""
    out_dir = Path(out_dir)
    table = pq.read_table(out_dir / "results.parquet")
    data = _columns(table.select(list(SUMMARY_COLUMNS)))
    paths = _index_figures(data, out_dir / FIGURES_DIR, title, list(summary["indexes"]))
    fault_figure = _fault_delay_figure(table, out_dir / FIGURES_DIR, title)
    if fault_figure is not None:
        paths.append(fault_figure)
    s = summary
    lines = [f"# Robustness campaign: {title}", "",
             f"{s.get('samples_run')} samples, seed {s.get('seed')}, controller {s.get('controller')}, "
             f"indexes over t_r = {_fmt(s.get('t_r'))} s.", "",
             f"- finished: {s['finished']}; diverged: {_pct(s['diverged_share'])} "
             f"({', '.join(f'{k} {v}' for k, v in s['status_counts'].items() if k != 'finished')})",
             _validity_line(s), "",
             *_stats_table([(_LABELS[k], v) for k, v in s["indexes"].items()]), "",
             "Worst cases can be replayed one by one: `coopmanip.campaign.sample_case(inputs, uncertainty, seed, "
             "sample)`.", "",
             "![histograms](figures/index_histograms.png)", "", "![box plots](figures/index_boxplots.png)", "",
             *(["![indexes against the detection delay](figures/fault_delay.png)", ""] if fault_figure else [])]
    md = out_dir / MARKDOWN_FILE
    _write_text(md, "\n".join(lines))
    return [md, *paths]


# --- comparison -------------------------------------------------------------------------------


def _paired(base: dict[str, np.ndarray], other: dict[str, np.ndarray]) -> dict[str, Any]:
    if not np.array_equal(base["sample"], other["sample"]):
        raise ValueError("compare: the campaigns do not hold the same samples; run them with the same "
                         "samples and seed")
    both = (base["status"] == 0) & (other["status"] == 0)
    out = {"both_finished": int(both.sum())}
    for name in REPORT_INDEXES:
        d = other[name][both] - base[name][both]
        d = d[np.isfinite(d)]
        if d.size == 0:
            out[name] = {"n": 0, "mean_diff": None, "std_diff": None, "ci95": None, "share_better": None}
            continue
        sd = float(d.std(ddof=1)) if d.size > 1 else 0.0
        half = 1.96 * sd / math.sqrt(d.size)
        mean = float(d.mean())
        out[name] = {"n": int(d.size), "mean_diff": mean, "std_diff": sd, "ci95": [mean - half, mean + half],
                     "share_better": float((d < 0).mean())}
    return out


def compare(tables: Mapping[str, pa.Table], laws: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Per-controller summaries and paired differences against the first (the baseline); ``laws``: each
    campaign's position law (class name), for the ρ/ν validity of :func:`summarize`."""
    laws = laws or {}
    names = list(tables)
    if len(names) < 2:
        raise ValueError("compare: needs at least two campaigns")
    data = {n: _columns(t.sort_by("sample")) for n, t in tables.items()}
    base = names[0]
    return {
        "baseline": base,
        "controllers": {n: summarize(t, law=laws.get(n)) for n, t in tables.items()},
        "paired": {n: _paired(data[base], data[n]) for n in names[1:]},
    }


def write_comparison(out_dir: Path | str, results: Mapping[str, Path | str],
                     laws: Mapping[str, str] | None = None) -> dict[str, Any]:
    """``comparison.json``, ``comparison.md`` and a box-plot figure for campaigns run on the same draws."""
    out_dir = Path(out_dir)
    tables = {n: pq.read_table(p, columns=list(SUMMARY_COLUMNS)) for n, p in results.items()}
    comp = compare(tables, laws)
    with atomic_file(out_dir / COMPARISON_JSON) as tmp:
        tmp.write_text(json.dumps(_finite(comp), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    base = comp["baseline"]
    lines = ["# Paired comparison on identical draws", "",
             f"Baseline: {base}. Every controller saw the same perturbed plants (same seed, sample by sample).", "",
             "| controller | diverged | LPV set left | " + " | ".join(
                 f"{_LABELS[k]} mean | {_LABELS[k]} p95 | {_LABELS[k]} worst" for k in ("L2_x", "E_tau", "E_h_oS"))
             + " |", "|---|---|---|" + "---|" * 9]
    for n, s in comp["controllers"].items():
        cells = [f"{_fmt(s['indexes'][k]['mean'])} | {_fmt(s['indexes'][k]['p95'])} | "
                 f"{_fmt(s['indexes'][k]['worst'])}" for k in ("L2_x", "E_tau", "E_h_oS")]
        lines.append(f"| {n} | {_pct(s['diverged_share'])} | {_pct(s['lpv_violation_share'])} | "
                     + " | ".join(cells) + " |")
    lines += ["", f"Paired differences (other − {base}; negative: the other is smaller), over the samples "
              "that finished under both:", "",
              "| controller | index | n | mean diff | 95 % CI of the mean | std | share better |",
              "|---|---|---|---|---|---|---|"]
    for n, p in comp["paired"].items():
        for k in REPORT_INDEXES:
            if k in VALIDITY_INDEXES and not reports_validity((laws or {}).get(n)):
                continue
            d = p[k]
            ci = "—" if d["ci95"] is None else f"[{_fmt(d['ci95'][0])}, {_fmt(d['ci95'][1])}]"
            lines.append(f"| {n} | {_md(_LABELS[k])} | {d['n']} | {_fmt(d['mean_diff'])} | {ci} | "
                         f"{_fmt(d['std_diff'])} | {_pct(d['share_better'])} |")
    lines += ["", "![comparison](figures/comparison_boxplots.png)", ""]
    _write_text(out_dir / COMPARISON_MD, "\n".join(lines))
    fig, axes = _figure(3, 1, (11, 3.8))
    for ax, k in zip(axes, ("L2_x", "E_tau", "E_h_oS")):
        vals = []
        for t in tables.values():
            v = t.column(k).to_numpy(zero_copy_only=False)
            vals.append(v[np.isfinite(v)])
        ax.boxplot(vals, whis=(5, 95), showmeans=True)
        ax.set_xticks(range(1, len(vals) + 1), list(tables), rotation=20, ha="right")
        ax.set_title(f"{_LABELS[k]} ({REPORT_INDEXES[k]})")
        ax.grid(alpha=0.3)
    _save(fig, out_dir / FIGURES_DIR / "comparison_boxplots.png")
    return comp


def _finite(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
