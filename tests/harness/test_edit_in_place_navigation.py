"""An edit in place of a readable formula changes what the default path stores (unicycle
plant, the three navigation rewards, the differential and the discounted actor-critic), and
both paths run the edited code (see ``test_edit_in_place_arm``)."""

from __future__ import annotations

import pytest
from edit_in_place import check, grid, originals

EDITS = {
    # plugin: (file, formula, edited formula, learner, reward)
    "unicycle": ("plants/unicycle.py", "nth = wrap_angle_kernel(th + w * dt)",
                 "nth = wrap_angle_kernel(th + 1.1 * w * dt)", "differential_ac", "shaped"),
    "sparse": ("rewards/navigation.py", "parts[0] = p[0] * events[0]",
               "parts[0] = p[0] + events[0]", "differential_ac", "sparse"),
    "shaped": ("rewards/navigation.py", "-p[2] * d - p[3] * np.abs(bearing) / np.pi",
               "-p[2] * d - p[3] * np.abs(bearing) / (2.0 * np.pi)", "differential_ac",
               "shaped"),
    "robotis": ("rewards/navigation.py", "yaw = yaw_gain * (1.0 - 4.0 * np.abs(0.5 - frac))",
                "yaw = yaw_gain * (1.0 - 3.0 * np.abs(0.5 - frac))", "differential_ac",
                "robotis"),
    "differential_ac": ("learners/differential_ac.py", "rbar[0] += alpha_r * delta",
                        "rbar[0] += 2.0 * alpha_r * delta", "differential_ac", "shaped"),
    "discounted_ac": ("learners/differential_ac.py", "delta = reward + gamma * v1 - v",
                      "delta = reward + 0.5 * gamma * v1 - v", "discounted_ac", "shaped"),
}


def _grid(learner: str, reward: str) -> str:
    return grid("unicycle", learner, reward, experiments=2, trials=2, steps=300,
                extra="continuing = true\ngreedy_final = false\n")


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    return originals(tmp_path_factory, _grid)


# The three navigation rewards are row kernels of one module, and so are the two learners:
# CI checks the shaped reward's and the average-reward learner's edits, the nightly the others.
NIGHTLY = {"sparse", "robotis", "discounted_ac"}


@pytest.mark.parametrize("plugin", [pytest.param(p, marks=pytest.mark.nightly) if p in NIGHTLY
                                    else p for p in sorted(EDITS)])
def test_an_edited_formula_changes_the_stored_results(plugin, original, tmp_path):
    check(EDITS[plugin], original, _grid, tmp_path)
