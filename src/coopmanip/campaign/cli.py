"""``coopmanip campaign``: parse, load the scenario(s), run one library call, say where the results are.

    coopmanip campaign SCENARIO --samples N [--set k=v ...] [--out DIR] [--workers N]
                       [--scheduler ADDR] [--chunk-size K] [--compare SCENARIO2 ...] [--seed S]

The uncertainty model is the scenario file's ``[uncertainty]`` table
(:mod:`coopmanip.campaign.uncertainty`), or :data:`DEFAULT_UNCERTAINTY` when it has
none; ``--set uncertainty.KEY=VALUE`` changes it like any other scenario key. Other
``--set`` keys apply to every scenario. Re-running the same command resumes an
interrupted campaign. Bad input prints one line per problem on stderr (no traceback)
and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from coopmanip.files import Terminated, sigterm_unwinds, terminated

__all__ = ["add_campaign_parser", "run", "load_campaign_scenario", "EXIT_USAGE", "RESUME_HINT"]

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
_PREFIX = "uncertainty."


def add_campaign_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``campaign`` sub-command to an ``argparse`` sub-parsers object."""
    p = subparsers.add_parser(
        "campaign",
        help="robustness campaign: many perturbed plants under one controller",
        description="Run (or resume) a robustness campaign: draw perturbed true plants from the scenario's "
                    "[uncertainty] table, simulate each under the scenario's controller, and write "
                    "results.parquet, summary.json, summary.md and figures into --out.",
    )
    p.add_argument("scenario", help="bundled scenario name or path to a .toml file")
    p.add_argument("--samples", type=int, required=True, metavar="N", help="number of samples (≥ 1)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key (dotted, TOML value); uncertainty.* keys change the uncertainty")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default: campaign-NAME); an unfinished campaign there is resumed")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="N workers (default one per core): threads of this process for planar scenarios (the "
                        "compiled loop releases the GIL), a local Dask cluster of N processes for spatial ones")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="address of a running Dask scheduler, e.g. tcp://host:8786; 'inline' runs in this process")
    p.add_argument("--chunk-size", type=int, default=None, metavar="K",
                   help="samples per task (default: a resumed campaign's own, else a share for every worker, at "
                        "most 64; one sample per task for spatial scenarios)")
    p.add_argument("--compare", nargs="+", default=[], metavar="SCENARIO",
                   help="more scenarios to run on the same draws, compared sample by sample with the first")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="campaign seed (default: the scenario's)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)
    return p


def load_campaign_scenario(name_or_path: str, overrides: list[str] = ()) -> tuple[Any, dict | None]:
    """The scenario and its raw ``[uncertainty]`` table (``None`` if it has none), overrides applied.

    ``uncertainty.*`` overrides change the table; the others go to the scenario loader.
    """
    from coopmanip.campaign.uncertainty import apply_uncertainty_overrides, default_uncertainty
    from coopmanip.experiments.scenario import apply_overrides, parse_scenario, read_scenario_data

    data, source = read_scenario_data(name_or_path)
    table = data.pop("uncertainty", None)
    mine = [o for o in overrides if o.strip().startswith(_PREFIX)]
    rest = [o for o in overrides if not o.strip().startswith(_PREFIX)]
    data = apply_overrides(data, rest)
    scenario = parse_scenario(data, source=source + (" (with --set)" if rest else ""))
    if mine:
        table = apply_uncertainty_overrides(default_uncertainty(scenario.system.spatial) if table is None else table,
                                            mine)
    return scenario, table


def _check_args(args) -> None:
    """The options in the runner's ranges (:func:`coopmanip.campaign.runner.check_options`), named as flags."""
    from coopmanip.campaign.runner import CampaignError, check_options

    flags = {"samples": "--samples", "chunk_size": "--chunk-size", "seed": "--seed", "workers": "--workers"}
    try:
        check_options(args.samples, args.chunk_size, 0 if args.seed is None else args.seed, args.workers,
                      args.scheduler)
    except CampaignError as err:
        key, sep, rest = str(err).partition(":")
        raise CampaignError(f"{flags.get(key, key)}{sep}{rest}".replace("a scheduler", "--scheduler")) from None


class _Bar:
    """A tqdm bar on stderr when it is a terminal (the CLI's only progress output)."""

    def __init__(self, *, enabled: bool = True):
        self.enabled = enabled and sys.stderr is not None and sys.stderr.isatty()
        self.bar = None
        self.label = None

    def __call__(self, *args) -> None:
        label, done, total = args if len(args) == 3 else (None, *args)
        if not self.enabled:
            return
        from tqdm import tqdm

        if self.bar is None or label != self.label:
            self.close()
            self.bar = tqdm(total=total, unit="sample", desc=label or "campaign", file=sys.stderr, leave=False)
            self.label = label
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def run(args: argparse.Namespace) -> int:
    """Run the ``campaign`` command; returns the exit status."""
    bar = _Bar(enabled=not getattr(args, "quiet", False))
    _silence_dask()  # a local cluster sets its own level while it runs, and puts this one back when it closes
    try:
        return _run(args, bar)
    finally:
        _silence_dask()


def _silence_dask() -> None:
    """Dask's loggers silenced for the command: the last words of a closing cluster's event loop (a worker it
    stopped, a connection it dropped) would follow the command's own line; what went wrong is that line."""
    import logging

    for name in ["distributed", *(n for n in list(logging.root.manager.loggerDict) if n.startswith("distributed."))]:
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def _run(args: argparse.Namespace, bar: _Bar) -> int:
    from coopmanip.campaign.runner import CampaignError, campaign_inputs, run_campaign, run_comparison
    from coopmanip.campaign.uncertainty import UncertaintyError, default_uncertainty, parse_uncertainty

    try:
        _check_args(args)
        scenario, table = load_campaign_scenario(args.scenario, args.overrides)
        uncertainty = parse_uncertainty(table, default=default_uncertainty(scenario.system.spatial))
        others = [load_campaign_scenario(s, args.overrides)[0] for s in args.compare]
        seed = scenario.seed if args.seed is None else args.seed
        name = scenario.name or "campaign"
        out = args.out if args.out is not None else Path(f"campaign-{name}" + ("-comparison" if others else ""))
        scheduler = args.scheduler
        inputs = [campaign_inputs(s) for s in [scenario, *others]]
        if others:
            result = run_comparison(inputs, uncertainty, samples=args.samples, seed=seed, out_dir=out,
                                    chunk_size=args.chunk_size, workers=args.workers, scheduler=scheduler,
                                    progress=bar)
            written = out / "comparison.md"
        else:
            result = run_campaign(inputs[0], uncertainty, samples=args.samples, seed=seed, out_dir=out,
                                  chunk_size=args.chunk_size, workers=args.workers, scheduler=scheduler,
                                  progress=bar)
            written = out / "summary.md"
    except KeyboardInterrupt as err:
        bar.close()
        if isinstance(err, Terminated):
            raise  # the command line's one line (its SIGTERM block would raise it again on the way out)
        return _interrupted(terminated=False)
    except (CampaignError, UncertaintyError, ValueError, OSError) as err:
        bar.close()
        if terminated():  # what SIGTERM interrupted failed on the way (an import, say): the cause is SIGTERM
            raise Terminated() from None
        for line in [ln for ln in str(err).splitlines() if ln.strip()] or [type(err).__name__]:
            print(f"coopmanip: error: {line}", file=sys.stderr)  # one line per problem, no traceback
        return EXIT_USAGE
    bar.close()
    print(written if result is not None else out)
    return 0


#: What an interrupted campaign says after "interrupted" or "terminated (SIGTERM)".
RESUME_HINT = "the finished chunks are kept: run the same command again to resume"


def _interrupted(*, terminated: bool) -> int:
    what, status = ("terminated (SIGTERM)", 143) if terminated else ("interrupted", EXIT_INTERRUPTED)
    print(f"coopmanip: error: {what}; {RESUME_HINT}", file=sys.stderr)
    return status


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry: ``python -m coopmanip.campaign.cli campaign ...``."""
    parser = argparse.ArgumentParser(prog="coopmanip")
    sub = parser.add_subparsers(dest="command", required=True)
    add_campaign_parser(sub)
    args = parser.parse_args(argv)
    try:
        with sigterm_unwinds():
            return args.func(args)
    except Terminated:
        return _interrupted(terminated=True)


if __name__ == "__main__":
    sys.exit(main())
