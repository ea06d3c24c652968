"""The plugin point for Gymnasium 1.x (_rewardlab_gymnasium.py and rewardlab-gymnasium.pth):
``gymnasium.make("rewardlab/Arm-quadratic-v0")`` in a fresh interpreter, with nothing imported
first, finds the id; an interpreter that never imports gymnasium imports nothing heavy; a
broken registration is a warning and not a failed ``import gymnasium``."""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import os
import shutil
import site
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import _rewardlab_gymnasium as hook

ROOT = Path(__file__).resolve().parents[2]
PTH = "rewardlab-gymnasium.pth"
MAKE = textwrap.dedent("""
    import sys
    print("before:", sorted(m for m in ("gymnasium", "numpy", "bench") if m in sys.modules))
    import gymnasium
    from gymnasium.utils.env_checker import check_env
    env = gymnasium.make("rewardlab/Arm-quadratic-v0")
    check_env(env.unwrapped, skip_render_check=True)
    print("made:", env.spec.id, env.spec.max_episode_steps, type(gymnasium.__loader__).__name__)
""")


def _python(code: str, *, env: dict[str, str] | None = None, cwd: Path = ROOT,
            flags: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    full = {**os.environ, **(env or {})}
    return subprocess.run([sys.executable, *flags, "-c", code], capture_output=True, text=True, check=False,
                          env=full, cwd=cwd, timeout=120)


def _without_site(tmp_path: Path, hook_on: bool) -> subprocess.CompletedProcess:
    """A fresh interpreter without site-packages' .pth files (-S), which then processes a
    directory holding only the project's .pth file, as site does at start-up."""
    pth_dir = tmp_path / "site"
    pth_dir.mkdir()
    shutil.copy(ROOT / PTH, pth_dir / PTH)
    paths = [p for p in sys.path if p and Path(p).is_dir()]
    code = f"import site; site.addsitedir({str(pth_dir)!r})\n" + MAKE
    return _python(code, flags=("-S",),
                   env={"PYTHONPATH": os.pathsep.join(paths),
                        hook.OFF_VARIABLE: "1" if hook_on else "0"})


def test_the_pth_file_makes_the_plain_id_work_in_a_fresh_interpreter(tmp_path):
    done = _without_site(tmp_path, hook_on=True)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "before: []"          # the hook imported neither gymnasium, numpy nor bench
    assert lines[-1] == "made: rewardlab/Arm-quadratic-v0 100 SourceFileLoader"


def test_the_hook_switched_off_leaves_gymnasium_without_the_ids(tmp_path):
    done = _without_site(tmp_path, hook_on=False)
    assert done.returncode != 0
    assert "NamespaceNotFound: Namespace rewardlab not found" in done.stderr


def _installed() -> importlib.metadata.Distribution:
    """rewardlab's distribution in site-packages (not the checkout's rewardlab.egg-info, which
    the build leaves beside the sources and which comes first on sys.path from the checkout)."""
    found = list(importlib.metadata.distributions(name="rewardlab", path=site.getsitepackages()))
    assert len(found) == 1, f"rewardlab is installed {len(found)} times in {site.getsitepackages()}"
    return found[0]


def _editable() -> bool:
    text = _installed().read_text("direct_url.json")
    return bool(text) and json.loads(text).get("dir_info", {}).get("editable", False)


@pytest.mark.skipif(_editable(), reason="an editable install (pip install -e) does not install "
                    "rewardlab-gymnasium.pth; the README's `pip install .` (and CI) does")
def test_the_installed_distribution_has_the_pth_file_and_the_plain_id_works(tmp_path):
    files = _installed().files or []
    pth = [f for f in files if f.name == PTH and len(f.parts) == 1]
    assert pth, f"{PTH} is not at the top of the installed distribution's files"
    assert pth[0].locate().read_text().strip() == (ROOT / PTH).read_text().strip()
    done = _python(MAKE, cwd=tmp_path)       # not the checkout: the installed package
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1].startswith("made: rewardlab/Arm-quadratic-v0 100")


@pytest.fixture
def fake_packages(tmp_path, monkeypatch):
    """Two throw-away modules: ``fake_target`` (stands for gymnasium) and ``fake_then``."""
    (tmp_path / "fake_target.py").write_text("import sys\nORDER = sys.modules.setdefault("
                                             "'fake_order', type(sys)('fake_order'))\n"
                                             "ORDER.__dict__.setdefault('seen', []).append('target')\n")
    (tmp_path / "fake_then.py").write_text("import fake_target\nfake_target.ORDER.seen.append('then')\n")
    (tmp_path / "fake_broken.py").write_text("raise ImportError('deliberately broken')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    names = ("fake_target", "fake_then", "fake_broken", "fake_order")
    yield
    for name in names:
        sys.modules.pop(name, None)
    sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, hook.AfterImport)]


def test_the_second_module_is_imported_after_the_first_has_finished(fake_packages, monkeypatch):
    monkeypatch.delenv(hook.OFF_VARIABLE, raising=False)
    finder = hook.install("fake_target", "fake_then")
    assert finder is not None and sys.meta_path[0] is finder
    target = importlib.import_module("fake_target")
    assert target.ORDER.seen == ["target", "then"]
    assert finder not in sys.meta_path                 # one shot
    assert type(target.__loader__).__name__ == "SourceFileLoader"
    assert target.__spec__.loader is target.__loader__


def test_a_broken_second_module_warns_and_the_first_still_imports(fake_packages, monkeypatch):
    monkeypatch.delenv(hook.OFF_VARIABLE, raising=False)
    hook.install("fake_target", "fake_broken")
    with pytest.warns(RuntimeWarning, match="fake_broken could not be imported.*deliberately broken"):
        target = importlib.import_module("fake_target")
    assert target.ORDER.seen == ["target"]


def test_no_finder_when_switched_off_or_already_imported(fake_packages, monkeypatch):
    monkeypatch.setenv(hook.OFF_VARIABLE, "0")
    assert hook.install("fake_target", "fake_then") is None
    monkeypatch.setenv(hook.OFF_VARIABLE, "1")
    importlib.import_module("fake_target")
    assert hook.install("fake_target", "fake_then") is None
