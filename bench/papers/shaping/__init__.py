"""The reward-shaping navigation paper (``000_67690eca70a05920``)."""

GYM_ENVS = {
    "Unicycle-sparse-v0": ("shaping", "sparse"),
    "Unicycle-shaped-v0": ("shaping", "shaped"),
    "Unicycle-robotis-v0": ("shaping", "robotis"),
}
"""Gymnasium ids (``rewardlab/<id>``, :mod:`bench.gymenv`) -> (grid, reward.name): the
continuing TurtleBot3-like task, blocks of 1000 steps of 0.1 s."""
