"""Engel et al. (``001_04568ab9104054c1``): the arm paper (grid, claims, paper module, its
studies: ablations, sensitivity and the optimal-control oracle)."""

GYM_ENVS = {
    "Arm-quadratic-v0": ("engel2014", "quadratic"),
    "Arm-absolute-v0": ("engel2014", "absolute"),
    "Arm-sqrt-v0": ("engel2014", "sqrt"),
}
"""Gymnasium ids (``rewardlab/<id>``, :mod:`bench.gymenv`) -> (grid, reward.name): the 1-DOF arm,
x_0 = [π, 0], 100 steps of 0.02 s."""

PROFILE_GRID = "engel2014"
"""The grid whose first cell ``python -m bench.perf --profile`` measures."""
