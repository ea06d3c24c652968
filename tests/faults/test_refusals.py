"""Cases 4 and 7: refusals before anything is written (exit 2, one line, no results folder):
a Dask address that is not a scheduler, a job too big for the memory, a parameter only the
plugin can judge, a plugin that raises in __init__, two axes that set the same parameter."""

from __future__ import annotations

import http.server
import threading

import pytest
from conftest import grid_text
from faults_helpers import one_line_error

BASE = grid_text(rewards='["quadratic"]', name="refuse")


def _grid(tmp_path, text):
    path = tmp_path / "g.toml"
    path.write_text(text)
    return path


CASES = {
    "steps": (("steps = 30", "steps = 1000000000"),
              ["needs about", "more than the memory limit", "--memory-limit"]),
    "experiments": (("experiments = 3", "experiments = 10000000"),
                    ["needs about", "more than the memory limit", "fewer experiments"]),
    "q": (('name = "quadratic"\n[grid]', 'name = "quadratic"\nq = [5.0]\n[grid]'),
          ["cell reward.name=quadratic", "q has 1 entries, the plant has 2", "give 2 values"]),
    "init": (('name = "random"', 'name = "raise_init_test"'),
             ["learner 'raise_init_test' failed to start: RuntimeError: broken on purpose"]),
    "learner-memory": (('name = "random"', 'name = "hungry_test"'),
                       ["needs about", "931.3 GiB of learner"]),
    "axes": (("[grid]\n", '[grid]\nreward.state = ["next", "current"]\n'
                          'variant = [{}, { "reward.state" = "current" }]\n'),
             ["grid axes 'reward.state' and 'variant' both set reward.state",
              "one axis only"]),
}


@pytest.fixture
def fault_plugins(monkeypatch):
    """The fault plugins known in this process too (the in-process cases)."""
    import faultplugins

    from bench.plan import registry
    for group, eps in faultplugins.ENTRY_POINTS.items():
        kind = {v: k for k, v in registry.KINDS.items()}[group]
        for name, target in eps.items():
            module, _, attr = target.partition(":")
            if module == "faultplugins":
                monkeypatch.setitem(registry._cache, (kind, name), getattr(faultplugins, attr))


@pytest.mark.parametrize("case", sorted(CASES))
def test_refused_at_plan_time(fault_plugins, tmp_path, capsys, case):
    """In this process (the same code path as the CLI, without its start-up): show and run
    refuse with one line, exit 2, and write nothing."""
    from types import SimpleNamespace

    from bench.cli import main
    change, fragments = CASES[case]
    assert change[0] in BASE
    grid = _grid(tmp_path, BASE.replace(*change))
    out = tmp_path / "out"
    for command in (["show", str(grid)], ["run", str(grid), "--out", str(out), "--progress",
                                           "none"]):
        code = main(command)
        captured = capsys.readouterr()
        one_line_error(SimpleNamespace(returncode=code, stderr=captured.err), *fragments)
    assert not out.exists()


@pytest.mark.parametrize("case", ["init"])
def test_refused_at_plan_time_as_a_process(cli, tmp_path, case):
    change, fragments = CASES[case]
    grid = _grid(tmp_path, BASE.replace(*change))
    res = cli("run", grid, "--out", tmp_path / "out", "--progress", "none", timeout=60)
    one_line_error(res, *fragments)
    assert not (tmp_path / "out").exists()


def test_memory_limit_is_configurable(tmp_path, capsys, monkeypatch):
    from types import SimpleNamespace

    from bench.cli import main
    grid = _grid(tmp_path, BASE)
    code = main(["run", str(grid), "--out", str(tmp_path / "out"), "--memory-limit", "1KiB"])
    one_line_error(SimpleNamespace(returncode=code, stderr=capsys.readouterr().err),
                   "more than the memory limit 1.0 KiB (--memory-limit)")
    monkeypatch.setenv("REWARDLAB_MEMORY_LIMIT", "2kb")
    code = main(["run", str(grid), "--out", str(tmp_path / "out")])
    one_line_error(SimpleNamespace(returncode=code, stderr=capsys.readouterr().err),
                   "(REWARDLAB_MEMORY_LIMIT)")
    assert not (tmp_path / "out").exists()


@pytest.fixture
def http_port():
    """A local HTTP server: accepts TCP connections, never speaks Dask."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                             http.server.SimpleHTTPRequestHandler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield server.server_address[1]
    server.shutdown()
    server.server_close()


@pytest.mark.parametrize("address", ["http-server", "tcp://127.0.0.1:99999"])
def test_dask_address_that_is_not_a_scheduler(cli, tmp_path, http_port, address):
    pytest.importorskip("distributed")
    if address == "http-server":
        address = f"tcp://127.0.0.1:{http_port}"
        fragment = "did not answer Dask's handshake within 3 s: it is not a Dask scheduler"
    else:
        fragment = "has an invalid port (1-65535)"
    out = tmp_path / "out"
    res = cli("run", _grid(tmp_path, BASE), "--out", out, "--executor", "dask", "--scheduler",
              address, "--progress", "none", timeout=60, env={"REWARDLAB_DASK_PROBE_S": "3"})
    one_line_error(res, fragment)
    assert not out.exists()
