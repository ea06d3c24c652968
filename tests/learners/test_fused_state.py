"""The compiled trial loop leaves the learner's memories as the Python loop does, so that a
second call (``bench.perf.throughput`` runs one trial per call) continues from them."""

from __future__ import annotations

import numpy as np
import pytest

from bench.perf.throughput import build, compiled, run_compiled, run_trial


@pytest.mark.parametrize("name", ["sac", "mlac"])
def test_memories_after_compiled_calls_equal_the_python_loop(name):
    plant, _, learner, found = compiled(name, 2)
    for _ in range(3):
        run_compiled(plant, found, 2, 1, 100)
    p_plant, p_reward, p_learner = build(name, 2)
    for t in range(3):
        run_trial(p_plant, p_reward, p_learner, t, 100)
    memories = ("actor", "critic") + (("model",) if name == "mlac" else ())
    for mem in memories:
        a, b = getattr(learner, mem), getattr(p_learner, mem)
        assert int(a.fill.min()) > 0, mem
        np.testing.assert_array_equal(a.fill, b.fill, err_msg=mem)
        np.testing.assert_array_equal(a.last, b.last, err_msg=mem)
        for r in range(2):
            n = int(a.fill[r])
            np.testing.assert_array_equal(a.XT[r, :, :n], b.XT[r, :, :n], err_msg=mem)
            np.testing.assert_array_equal(a.Y[r, :n], b.Y[r, :n], err_msg=mem)
