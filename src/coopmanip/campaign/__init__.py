"""Robustness campaigns: many perturbed plants, one controller, results streamed to disk.

``parse_uncertainty`` reads an ``[uncertainty]`` table, ``campaign_inputs`` builds the
nominal controller and base truth of a scenario, ``run_campaign`` runs (or resumes) a
campaign locally or on a Dask cluster, ``run_comparison`` runs several controllers on
identical draws, and :mod:`coopmanip.campaign.report` summarises the results.
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from coopmanip.campaign.runner import (
        CampaignError,
        CampaignInputs,
        CampaignResult,
        ComparisonResult,
        SampleCase,
        campaign_inputs,
        read_results,
        run_campaign,
        run_comparison,
        sample_case,
    )
    from coopmanip.campaign.uncertainty import (
        DEFAULT_UNCERTAINTY,
        UncertaintyError,
        UncertaintySpec,
        apply,
        draw,
        parse_uncertainty,
    )

#: Where each public name lives: the package imports its modules (Dask, pyarrow, the kernels) on first use,
#: so a command that only builds its parser (every command builds the campaign sub-parser) does not load them.
_HOME = {
    "CampaignError": "runner",
    "CampaignInputs": "runner",
    "CampaignResult": "runner",
    "ComparisonResult": "runner",
    "SampleCase": "runner",
    "campaign_inputs": "runner",
    "read_results": "runner",
    "run_campaign": "runner",
    "run_comparison": "runner",
    "sample_case": "runner",
    "DEFAULT_UNCERTAINTY": "uncertainty",
    "UncertaintyError": "uncertainty",
    "UncertaintySpec": "uncertainty",
    "apply": "uncertainty",
    "draw": "uncertainty",
    "parse_uncertainty": "uncertainty",
}

__all__ = [
    "CampaignError",
    "CampaignInputs",
    "CampaignResult",
    "ComparisonResult",
    "SampleCase",
    "campaign_inputs",
    "read_results",
    "run_campaign",
    "run_comparison",
    "sample_case",
    "DEFAULT_UNCERTAINTY",
    "UncertaintyError",
    "UncertaintySpec",
    "apply",
    "draw",
    "parse_uncertainty",
]


def __getattr__(name: str):
    if name in _HOME:  # the same names as __all__
        import importlib

        return getattr(importlib.import_module(f"coopmanip.campaign.{_HOME[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
