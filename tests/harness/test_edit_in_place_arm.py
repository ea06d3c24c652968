"""An edit in place of a readable formula changes what the default path stores (arm plant,
its three rewards, MLAC, SAC), and both paths run the edited code: the compiled trial loop is
composed from the plugins' own kernels, so there is no second copy to forget.

Each case: a scratch copy of the project with one constant or operator changed, a one-cell
grid run by the CLI on the default path, compared with the same grid on the unedited code
(which both paths run alike); then, for a plant or a reward, the edited copy with
``REWARDLAB_FUSED=0`` (the Python loop) gives the same arrays (``edit_in_place.check``).
"""

from __future__ import annotations

import pytest
from edit_in_place import ARM_REWARD, check, grid, originals

EDITS = {
    # plugin: (file, formula, edited formula, learner, reward)
    "arm": ("plants/arm.py", "return a_grav * np.sin(phi) - a_damp * omega + a_in * u",
            "return a_grav * np.sin(phi) - 2.0 * a_damp * omega + a_in * u", "sac", "quadratic"),
    "quadratic": ("rewards/arm.py", "return e * e\n", "return e * e * e * e\n", "sac",
                  "quadratic"),
    "absolute": ("rewards/arm.py", "return abs(e)\n", "return 1.5 * abs(e)\n", "sac",
                 "absolute"),
    "sqrt": ("rewards/arm.py", "return np.sqrt(abs(e))\n", "return np.sqrt(abs(e)) + 1.0\n",
             "sac", "sqrt"),
    "mlac": ("learners/mlac.py", "g[j] = s.gamma * dv + ag[j]",
             "g[j] = 2.0 * s.gamma * dv + ag[j]", "mlac", "quadratic"),
    "sac": ("learners/sac.py", "s.aerr[b, j] = delta * s.du[b, j]",
            "s.aerr[b, j] = 2.0 * delta * s.du[b, j]", "sac", "quadratic"),
}


def _grid(learner: str, reward: str) -> str:
    return grid("arm", learner, reward, experiments=2, trials=3, steps=100,
                reward_params=ARM_REWARD)


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    return originals(tmp_path_factory, _grid)


# The three set-point rewards share their row kernel and differ by the shape it calls: CI
# checks the quadratic edit, the nightly the other two. Of the learners CI checks MLAC's (the
# paper's learner, whose step runs SAC's critic kernels too), the nightly SAC's own update.
NIGHTLY = {"absolute", "sqrt", "sac"}


@pytest.mark.parametrize("plugin", [pytest.param(p, marks=pytest.mark.nightly) if p in NIGHTLY
                                    else p for p in sorted(EDITS)])
def test_an_edited_formula_changes_the_stored_results(plugin, original, tmp_path):
    check(EDITS[plugin], original, _grid, tmp_path)
