"""rewardlab's plants (one module per plant), registered under ``rewardlab.plants``."""

__rewardlab__ = True
