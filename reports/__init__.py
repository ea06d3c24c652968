"""rewardlab's reports: tables and figures built from stored results only."""

__rewardlab__ = True
