"""The contract checker over every registered plugin (entry points), and against broken ones."""

import numpy as np
import pytest

import plants
import reports
import rewards
from bench import checks
from bench.errors import ContractError
from bench.plan import registry

PLUGINS = [(kind, name) for kind in registry.KINDS for name in registry.available(kind)]


@pytest.mark.parametrize(("kind", "name"), PLUGINS, ids=[f"{k}:{n}" for k, n in PLUGINS])
def test_registered_plugin_passes_the_contract(kind, name):
    checks.check_registered(kind, name)


def test_the_project_registers_its_own_plugins():
    assert {"arm"} <= set(registry.available("plant"))
    assert {"quadratic", "absolute", "sqrt"} <= set(registry.available("reward"))
    assert {"fixed", "random"} <= set(registry.available("learner"))


def test_generic_package_names_are_this_projects():
    for module in (plants, rewards, reports):
        assert getattr(module, "__rewardlab__", False), module.__file__


def test_checker_catches_a_step_that_writes_into_its_input():
    from plants.arm import Arm

    class InPlaceArm(Arm):
        def step(self, x, u):
            x[...] = super().step(x, u)
            return x

    with pytest.raises(ContractError, match="pure|shared memory"):
        checks.check_plant(InPlaceArm)


def test_checker_catches_a_view_of_the_input():
    from plants.arm import Arm

    class ViewArm(Arm):
        def step(self, x, u):
            out = super().step(x, u)
            x_view = x.view()
            return out if np.abs(u).max() > 1e9 else x_view

    with pytest.raises(ContractError, match="shared memory"):
        checks.check_plant(ViewArm)


def test_checker_catches_batch_dependence():
    from rewards.arm import Absolute

    class BatchMean(Absolute):
        def __call__(self, x, u, x1):
            return super().__call__(x, u, x1) - x1[:, 0].mean()  # reduces over the batch

    with pytest.raises(ContractError, match="batch invariance"):
        checks.check_reward(BatchMean)
