"""Robustness campaigns: many perturbed plants, one controller, results streamed to disk.

``parse_uncertainty`` reads an ``[uncertainty]`` table, ``campaign_inputs`` builds the
nominal controller and base truth of a scenario, ``run_campaign`` runs (or resumes) a
campaign locally or on a Dask cluster, ``run_comparison`` runs several controllers on
identical draws, and :mod:`coopmanip.campaign.report` summarises the results.
"""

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
