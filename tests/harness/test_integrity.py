"""Results you can trust: checksummed files, a code-aware cache."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from bench.cli import main
from bench.plan import fingerprint
from bench.store import results as store

ROOT = Path(__file__).parents[2]


def rewardlab(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "bench", *args], capture_output=True,
                          text=True, timeout=600, env=env, cwd=cwd)


def flip_data_page_byte(path: Path) -> None:
    """Flip one bit inside the data of the first column's last data page (not a header)."""
    col = pq.read_metadata(path).row_group(0).column(0)
    offset = col.data_page_offset + col.total_compressed_size - 2
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x01
    path.write_bytes(bytes(data))


def test_a_flipped_byte_is_reported_by_verify_claims_and_run(tmp_path):
    out = tmp_path / "out"
    for seed in ("2014", "77"):
        assert main(["run", "engel2014", "--out", str(out), "--experiments", "3", "--trials",
                     "4", "--steps", "10", "--seed", seed, "--log", "none", "--workers", "1",
                     "--progress", "none"]) == 0
    key = store.read_index(out, "engel2014", 2014)[0]["key"]
    victim = store.seed_paths(out / "engel2014" / key, 1)[1]  # a trials file
    good = victim.read_bytes()
    flip_data_page_byte(victim)

    res = rewardlab("verify", str(out))
    assert res.returncode == 1 and victim.name in res.stdout and "sha256" in res.stdout
    res = rewardlab("claims", "engel2014", "--results", str(out))
    assert res.returncode == 2 and victim.name in res.stderr and "damaged" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    res = rewardlab("run", "engel2014", "--out", str(out), "--experiments", "3", "--trials", "4",
                    "--steps", "10", "--log", "none", "--workers", "1")
    assert res.returncode == 0 and victim.name in res.stderr
    assert "computed 1 experiments" in res.stdout
    assert victim.read_bytes() == good
    assert rewardlab("verify", str(out)).returncode == 0


def test_parquet_page_checksums_catch_a_flip_without_the_manifest(tmp_path):
    out = tmp_path / "out"
    assert main(["run", "smoke", "--out", str(out), "--experiments", "1", "--log", "none",
                 "--workers", "1", "--progress", "none"]) == 0
    key = store.read_index(out, "smoke")[0]["key"]
    victim = store.seed_paths(out / "smoke" / key, 0)[0]
    pq.read_table(victim, page_checksum_verification=True)
    flip_data_page_byte(victim)
    with pytest.raises(OSError, match="(?i)crc|checksum"):
        pq.read_table(victim, page_checksum_verification=True)


def copy_project(dest: Path) -> dict[str, str]:
    for pkg in ("bench", "plants", "learners", "rewards"):
        shutil.copytree(ROOT / pkg, dest / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return {**os.environ, "PYTHONPATH": str(dest), "NUMBA_CACHE_DIR": str(dest / ".numba")}


def test_editing_a_formula_recomputes_only_the_cells_it_uses(tmp_path):
    env = copy_project(tmp_path / "src")
    out = str(tmp_path / "out")
    args = ("run", "smoke", "--out", out, "--experiments", "2", "--log", "none",
            "--workers", "1", "--progress", "none")
    first = rewardlab(*args, env=env, cwd=tmp_path)
    assert first.returncode == 0 and "computed 12 experiments" in first.stdout, first.stderr
    arm = tmp_path / "src" / "rewards" / "arm.py"
    original = arm.read_text()
    assert "        return e * e\n" in original
    # A comment or docstring edit keeps the cache.
    arm.write_text(original.replace('"""ρ = −(x^d − x)^T Q (x^d − x) − u^T P u, Eq. (3)."""',
                                    '"""Eq. (3), reworded."""  # and a comment'))
    assert "nothing to compute" in rewardlab(*args, env=env, cwd=tmp_path).stdout
    # The quadratic formula times 100 without a VERSION bump: its 2 cells are recomputed.
    arm.write_text(original.replace("        return e * e\n", "        return 100.0 * e * e\n"))
    edited = rewardlab(*args, env=env, cwd=tmp_path)
    assert edited.returncode == 0 and "computed 4 experiments, reused 8" in edited.stdout
    # Restored: the original results are found again.
    arm.write_text(original)
    assert "nothing to compute" in rewardlab(*args, env=env, cwd=tmp_path).stdout


def test_fingerprints_follow_local_imports_and_ignore_docstrings(tmp_path, monkeypatch):
    pkg = tmp_path / "fakeplug"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "helper.py").write_text('"""Doc."""\nSCALE = 2.0\n')
    (pkg / "plugin.py").write_text("from fakeplug.helper import SCALE\n\n\nclass P:\n"
                                   '    """A plugin."""\n    def f(self, x):\n'
                                   "        return SCALE * x\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    mods = fingerprint.modules(["fakeplug.plugin"])
    assert {"fakeplug.plugin", "fakeplug.helper"} <= set(mods)
    before = fingerprint.combine(mods)
    (pkg / "helper.py").write_text('"""Another doc."""\n# a comment\nSCALE = 2.0\n')
    assert fingerprint.combine(fingerprint.modules(["fakeplug.plugin"])) == before
    (pkg / "helper.py").write_text('"""Doc."""\nSCALE = 3.0\n')
    assert fingerprint.combine(fingerprint.modules(["fakeplug.plugin"])) != before
