"""``rewardlab view RESULTS_DIR_OR_CELL [--experiment N]``: open recordings in the Rerun viewer.

The path is a results folder (``--out`` of ``run``), a grid folder (``OUT/<grid>``) or a cell
folder (``OUT/<grid>/<key>``). Without ``--experiment`` every ``.rrd`` below it is opened, each
with its default blueprint (its first experiment). With ``--experiment N`` only the recordings
that hold experiment N are opened, each with a blueprint file (``.rbl``, written to the
temporary folder) that selects N. With a display the viewer is started (``rerun FILE ...``);
without one (no ``DISPLAY`` / ``WAYLAND_DISPLAY`` on Linux) the exact command is printed.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from bench.errors import ResultsError
from bench.logs import rerun_log, scenes
from bench.logs.files import NAME_RE, log_dir
from bench.logs.scenes import ArenaView, LinkView
from bench.store.results import read_cell


def cell_folders(path: Path) -> list[Path]:
    """The cell folders at or below ``path`` (a cell, a grid folder or a results folder)."""
    path = Path(path)
    if (path / "cell.json").is_file():
        return [path]
    if (path / "index.json").is_file():
        return sorted(p.parent for p in path.glob("*/cell.json"))
    if path.is_dir():
        return sorted(p.parent for p in path.glob("*/*/cell.json")
                      if (p.parent.parent / "index.json").is_file())
    raise ResultsError(f"no results at {path}", "give a results folder (run --out), a grid "
                                                "folder OUT/<grid> or a cell folder "
                                                "OUT/<grid>/<key>")


def recordings(path: Path) -> list[Path]:
    files = []
    for cell in cell_folders(path):
        d = log_dir(cell)
        if d.is_dir():
            files += sorted(p for p in d.glob("seeds-*.rrd") if NAME_RE.match(p.name))
    return files


def blueprint_file(rrd: Path, experiment: int) -> Path:
    """A ``.rbl`` that selects ``experiment`` in the recording ``rrd`` (same application id)."""
    m = NAME_RE.match(rrd.name)
    assert m is not None
    first, last = int(m.group(1)), int(m.group(2))
    record = read_cell(rrd.parent.parent)
    app = rerun_log.application_id(record["grid"], record["key"], first, last)
    folder = Path(tempfile.gettempdir()) / "rewardlab-view"
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"{app}-exp-{experiment:06d}.rbl"
    info_file = rrd.parent.parent / "trajectory_info.json"
    info: dict = {}
    if info_file.is_file():
        try:
            info = json.loads(info_file.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as err:
            raise ResultsError(f"results file {info_file} is corrupt ({type(err).__name__})",
                               "rerun `rewardlab run` on its grid (with the same --out): it "
                               "rewrites it from the stored data") from None
        if not isinstance(info, dict):
            raise ResultsError(f"results file {info_file} is corrupt (not a JSON object)",
                               "rerun `rewardlab run` on its grid (with the same --out): it "
                               "rewrites it from the stored data")
    view = scenes.view(info, json.dumps(record))
    scene = view if isinstance(view, ArenaView) else None
    arm = view if isinstance(view, LinkView) else None
    rerun_log.blueprint(app, list(range(first, last + 1)), experiment, scene,
                        arm).save(app, out)
    return out


def files_to_open(path: Path, experiment: int | None) -> list[Path]:
    found = recordings(path)
    if not found:
        raise ResultsError(f"no Rerun recordings (logs/seeds-*.rrd) under {path}",
                           "run the grid with logs (rewardlab run GRID, without --log none "
                           "or --no-rerun)")
    if experiment is None:
        return found
    if experiment < 0:
        raise ResultsError(f"--experiment must be 0 or more, got {experiment}",
                           "give a seed number, e.g. --experiment 7")
    chosen: list[Path] = []
    for rrd in found:
        m = NAME_RE.match(rrd.name)
        if m and int(m.group(1)) <= experiment <= int(m.group(2)):
            chosen += [rrd, blueprint_file(rrd, experiment)]
    if not chosen:
        raise ResultsError(f"no recording under {path} holds experiment {experiment}",
                           "pick an experiment that was run (see the seeds-A-B.rrd names)")
    return chosen


def rerun_executable() -> str:
    beside = Path(sys.executable).parent / "rerun"
    return shutil.which("rerun") or (str(beside) if beside.exists() else "rerun")


def has_display() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def view(path: Path, experiment: int | None = None) -> int:
    command = [rerun_executable(), *(str(p) for p in files_to_open(path, experiment))]
    if not has_display():
        print("no display (DISPLAY and WAYLAND_DISPLAY are unset); open the recordings on a "
              "machine with a screen:")
        print(shlex.join(command))
        return 0
    subprocess.Popen(command, start_new_session=True, stdin=subprocess.DEVNULL)
    print(f"started the Rerun viewer on {len(command) - 1} file(s): {shlex.join(command)}")
    return 0
