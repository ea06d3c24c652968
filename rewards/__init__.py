"""rewardlab's rewards (one module per reward family), registered under ``rewardlab.rewards``."""

__rewardlab__ = True
