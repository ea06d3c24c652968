"""rewardlab's learners (one module per learner), registered under ``rewardlab.learners``."""

__rewardlab__ = True
