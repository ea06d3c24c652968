"""Helpers of the edit-in-place tests: a scratch copy of the project with one formula changed,
run through the CLI (the default path: the compiled trial loop where there is one), and the
stored results read back.

The copy gets the original's numba cache: numba keys a cached kernel by its source file's path
(the folder's name in ``NUMBA_CACHE_DIR``, or the ``__pycache__`` beside it) and checks the
file's modification time and size, so the unedited files' kernels load from the cache and only
what the edit touches (its module, and every composed loop that binds one of its kernels, whose
name carries the digest of the sources it binds) is compiled again.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

import bench

ROOT = Path(bench.__file__).resolve().parent.parent
PACKAGES = ("bench", "plants", "learners", "rewards", "reports")
ARM_REWARD = 'target = [1.5707963267948966, 0.0]\nq = [5.0, 0.1]\np = [0.0]\n'


def grid(plant: str, learner: str, reward: str, *, experiments: int, trials: int,
         steps: int, reward_params: str = "", extra: str = "") -> str:
    """A one-cell grid file's text."""
    return (f'name = "edit"\nseed = 11\nexperiments = {experiments}\ntrials = {trials}\n'
            f'steps = {steps}\ndiscount = 0.97\n{extra}\n[plant]\nname = "{plant}"\n\n'
            f'[learner]\nname = "{learner}"\n\n[reward]\nname = "{reward}"\n{reward_params}')


def _cache_folder(folder: Path) -> str:
    """The name numba gives the cache of a source folder under ``NUMBA_CACHE_DIR``
    (``numba.core.caching._UserProvidedCacheLocator.get_suitable_cache_subpath``)."""
    path = str(folder.resolve())
    return f"{os.path.basename(path)}_{hashlib.sha1(path.encode()).hexdigest()}"


def _link_or_copy(src: str, dst: str) -> None:
    """A hard link where the file system allows it, else a copy. A cache file is never
    written in place (numba writes a temporary file and renames it over the old one), so the
    original's entries cannot change through the copy's links."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def copy_project(dest: Path) -> Path:
    """The project's packages copied to ``dest`` (modification times kept), with the numba
    cache of every folder (linked: it is most of what is copied)."""
    for name in PACKAGES:
        shutil.copytree(ROOT / name, dest / name, copy_function=shutil.copy2,
                        ignore=shutil.ignore_patterns("*.pyc"))
    cache = os.environ.get("NUMBA_CACHE_DIR")
    for name in PACKAGES:
        for folder in [ROOT / name, *(p for p in (ROOT / name).rglob("*") if p.is_dir())]:
            if folder.name == "__pycache__":
                continue
            copy = dest / folder.relative_to(ROOT)
            if cache:
                src = Path(cache) / _cache_folder(folder)
                if src.is_dir():
                    shutil.copytree(src, Path(cache) / _cache_folder(copy),
                                    copy_function=_link_or_copy, dirs_exist_ok=True)
            else:
                src = folder / "__pycache__"
                if src.is_dir():
                    shutil.copytree(src, copy / "__pycache__", copy_function=_link_or_copy,
                                    ignore=shutil.ignore_patterns("*.pyc"),
                                    dirs_exist_ok=True)
    return dest


def edit(project: Path, relpath: str, old: str, new: str) -> None:
    """Replace the one occurrence of ``old`` in a copied file (the test fails if the formula
    is not found exactly once: the edit must hit the readable formula it names)."""
    path = project / relpath
    text = path.read_text()
    assert text.count(old) == 1, f"{relpath}: {old!r} occurs {text.count(old)} times"
    path.write_text(text.replace(old, new))


def run(project: Path, grid_text: str, out: Path, *, fused: bool = True) -> dict:
    """``python -m bench run`` of a one-cell grid with the project at ``project`` first on the
    path; returns the cell's key and its stored Parquet columns."""
    out.mkdir(parents=True)
    grid_file = out / "grid.toml"
    grid_file.write_text(grid_text)
    env = dict(os.environ, PYTHONPATH=str(project))
    env.pop("REWARDLAB_FUSED", None)
    if not fused:
        env["REWARDLAB_FUSED"] = "0"
    done = subprocess.run(
        [sys.executable, "-m", "bench", "run", str(grid_file), "--out", str(out / "results"),
         "--workers", "1", "--log", "none", "--progress", "none"],
        cwd=project, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    index = json.loads(next((out / "results").rglob("index.json")).read_text())
    (cell,) = index["cells"]
    folder = next((out / "results").rglob(cell["key"]))
    columns = {}
    for path in sorted(folder.rglob("*.parquet")):
        table = pq.read_table(path)
        for name in table.column_names:
            columns[f"{path.name}:{name}"] = table.column(name).to_numpy(zero_copy_only=False)
    return {"key": cell["key"], "columns": columns}


def same(a: dict, b: dict) -> bool:
    """Every stored column equal bit for bit (NaN where NaN)."""
    if a["columns"].keys() != b["columns"].keys():
        return False
    for name, x in a["columns"].items():
        y = b["columns"][name]
        if x.dtype.kind == "f":
            if x.shape != y.shape or not np.array_equal(x.view(np.uint64), y.view(np.uint64)):
                return False
        elif not np.array_equal(x, y):
            return False
    return True


class Originals(dict):
    """The unedited code's results of a (learner, reward) cell, run from the project itself on
    both paths (they agree) when a test first asks for them: the kernels of both are then
    compiled into the project's own cache (the rest of the suite uses them too), from which
    every edited copy takes what its edit leaves alone."""

    def __init__(self, out: Path, grid_of) -> None:
        super().__init__()
        self.out, self.grid_of = out, grid_of

    def __missing__(self, cell: tuple[str, str]) -> dict:
        name = "-".join(cell)
        default = run(ROOT, self.grid_of(*cell), self.out / name)
        python = run(ROOT, self.grid_of(*cell), self.out / f"python-{name}", fused=False)
        assert python["key"] == default["key"] and same(python, default), cell
        self[cell] = default
        return default


def originals(tmp_path_factory, grid_of) -> Originals:
    """The unedited results of the cells the edits use (:class:`Originals`)."""
    return Originals(tmp_path_factory.mktemp("original-results"), grid_of)


def check(case: tuple, original: dict, grid_of, tmp_path: Path) -> None:
    """One edit: the default path stores other results under another key than the unedited
    code, and for an edited plant or reward the Python loop (``REWARDLAB_FUSED=0``) stores the
    default path's. For an edited learner the two paths are compared on the unedited code
    (:func:`originals`, ``test_fused``) only: the Python loop's batch calls of an edited learner
    would be compiled for this one comparison, the costliest compile of the suite, and they
    call the same row kernels as the compiled loop."""
    relpath, old, new, learner, reward = case
    project = copy_project(tmp_path / "project")
    edit(project, relpath, old, new)
    edited = run(project, grid_of(learner, reward), tmp_path / "default")
    before = original[(learner, reward)]
    assert edited["key"] != before["key"]           # the fingerprint saw the edit
    assert not same(edited, before)                 # and so did the default path
    if relpath.startswith("learners/"):
        return
    python = run(project, grid_of(learner, reward), tmp_path / "python", fused=False)
    assert python["key"] == edited["key"]
    assert same(python, edited)                     # both paths ran the edited formula
