import pytest

import bench
from bench.errors import PluginError
from bench.plan import registry


def test_unknown_plugin_did_you_mean_and_list():
    with pytest.raises(PluginError) as err:
        registry.load("plant", "arn")
    msg = str(err.value)
    assert "no plant named 'arn'" in msg and "Did you mean 'arm'?" in msg
    assert "Available: arm" in msg and "\n" not in msg


def test_unknown_kind():
    with pytest.raises(PluginError, match="Did you mean 'plant'"):
        registry.available("plnt")


def test_load_returns_the_entry_point_target():
    from plants.arm import Arm
    assert registry.load("plant", "arm") is Arm


def test_import_bench_loads_no_plugin():
    import subprocess
    import sys
    code = ("import sys, bench, bench.plan.grid, bench.plan.registry, bench.run.runner; "
            "print(any(m.split('.')[0] in ('plants','rewards','learners') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    assert bench.__version__
