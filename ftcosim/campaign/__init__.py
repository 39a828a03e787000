"""Fault-injection campaigns: expansion, execution (local pool or Dask), metrics, report."""
from ftcosim.campaign.campaign import CampaignError, load_campaign, run_campaign

__all__ = ["CampaignError", "load_campaign", "run_campaign"]
