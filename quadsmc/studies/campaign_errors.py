"""The errors of a Monte Carlo campaign: :class:`CampaignError` for a campaign that cannot run
as asked, and :class:`CampaignInterrupted` for one whose cluster was lost mid-way; every
campaign module raises them, and the CLI reports each as one line.
"""

from __future__ import annotations

__all__ = ["CampaignError", "CampaignInterrupted"]


class CampaignError(ValueError):
    """A campaign that cannot run as asked (bad options, a manifest that does not match)."""


class CampaignInterrupted(CampaignError):
    """The cluster was lost mid-campaign; the finished chunks are saved and ``--resume``
    continues (the CLI exits with status 3)."""
