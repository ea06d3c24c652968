"""The seed tree: ``SeedSequence(base_seed, spawn_key=(seed, role))`` per experiment and role.

No global RNG anywhere. The same seed gives the same streams in every cell (common random
numbers), so reward functions are compared on paired experiments.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum

import numpy as np


class Role(IntEnum):
    PLANT_INIT = 0
    LEARNER_EXPLORE = 1
    LEARNER_INIT = 2
    STATISTICS = 3
    PLANT_EVENTS = 4


def generator(base_seed: int, seed: int, role: Role) -> np.random.Generator:
    """The generator of one experiment (``seed``) and one ``role``."""
    return np.random.Generator(np.random.PCG64(
        np.random.SeedSequence(base_seed, spawn_key=(int(seed), int(role)))))


def generators(base_seed: int, seeds: Sequence[int], role: Role) -> list[np.random.Generator]:
    return [generator(base_seed, s, role) for s in seeds]
