"""``rewardlab verify RESULTS``: check every stored file of a results folder.

For each cell folder (one holding ``cell.json``) under RESULTS, a grid folder or a cell folder:

- ``cell.json`` has its schema (:mod:`bench.store.schema`), its key names the folder and its
  digest is the sha256 of its document;
- every file recorded in ``manifest.json`` exists with its recorded size and sha256; Parquet files
  are also decoded with page-checksum verification, MCAP files must have a readable summary;
- every results or log file under its final name (``seeds/seed-*.parquet``, ``logs/seeds-*``)
  is recorded in the manifest (an unrecorded one is an interrupted write: ``rewardlab run``
  recomputes or rewrites it); temporary ``.*.tmp`` files are not results;
- ``meta.json``, ``trajectory_info.json``, ``errors.json``, ``manifest.json`` and the grid's
  ``index.json`` parse and have their schemas: the checks of every reader, so that what
  ``verify`` calls damaged is what ``rewardlab run`` repairs.

Readers only: no file is changed and no lock is taken.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow.parquet as pq
from mcap.reader import make_reader

from bench.errors import ResultsError
from bench.store import results as store
from bench.store import schema


@dataclass
class Report:
    cells: int = 0
    files: int = 0
    problems: list[tuple[Path, str]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def cell_folders(root: Path) -> list[Path]:
    root = Path(root)
    if not root.exists():
        raise ResultsError(f"no results folder {root}", "give the folder passed to run --out")
    if (root / "cell.json").is_file():
        return [root]
    found = sorted(p.parent for p in root.glob("*/cell.json"))
    found += sorted(p.parent for p in root.glob("*/*/cell.json"))
    if not found:
        raise ResultsError(f"no cell folders (with cell.json) under {root}",
                           "give a results folder, a grid folder or a cell folder")
    return sorted(set(found))


def _check_structure(path: Path) -> str | None:
    """A decoder's verdict on a file whose bytes match the manifest (a file written damaged)."""
    if path.suffix == ".parquet":
        try:
            pq.read_table(path, page_checksum_verification=True, use_threads=False,
                          pre_buffer=False)  # no Arrow threads: see bench/store.read_table
        except Exception as err:  # noqa: BLE001 - any decoder failure is damage
            return f"not readable Parquet ({type(err).__name__})"
    elif path.suffix == ".mcap":
        try:
            with open(path, "rb") as fh:
                if make_reader(fh).get_summary() is None:
                    return "MCAP without a summary (truncated)"
        except Exception as err:  # noqa: BLE001
            return f"not readable MCAP ({type(err).__name__})"
    return None


def verify_cell(folder: Path, report: Report) -> None:
    report.cells += 1
    why = store.cell_problem(folder)
    if why is not None:
        report.problems.append((folder / "cell.json", why))
    for name in ("meta.json", "trajectory_info.json", "errors.json"):
        path = folder / name
        if path.exists():
            try:
                store.read_json(path)
            except ResultsError as err:
                report.problems.append((path, err.problem.removeprefix(
                    f"results file {path} is ")))
    try:
        manifest = store.read_manifest(folder)
    except ResultsError as err:
        report.problems.append((folder / store.MANIFEST,
                                err.problem.removeprefix(f"results file {folder / store.MANIFEST} ")))
        manifest = {}
    for rel in manifest:
        path = folder / rel
        report.files += 1
        why = store.check_file(folder, path, manifest) or _check_structure(path)
        if why:
            report.problems.append((path, why))
    on_disk = sorted(folder.glob("seeds/seed-*.parquet")) + sorted(folder.glob("logs/seeds-*"))
    for path in on_disk:
        if path.relative_to(folder).as_posix() not in manifest:
            report.problems.append((path, "not recorded in the manifest (an interrupted "
                                          "write; rewardlab run rewrites it)"))


def verify_index(grid_folder: Path, report: Report) -> None:
    """``index.json`` has its schema and lists cell keys whose folders are there (a listed key
    that is no cell key, or whose folder is missing, is damage that ``rewardlab run``
    rewrites)."""
    path = grid_folder / "index.json"
    try:
        store.read_json(path)
    except ResultsError as err:
        report.problems.append((path, "not a valid index (" + err.problem.removeprefix(
            f"results file {path} is ") + "; rewardlab run rewrites it)"))
    try:  # the cell list alone: a damaged entry elsewhere must not hide a missing cell
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return
    cells = doc.get("cells") if isinstance(doc, dict) else None
    if schema.problem(cells, [schema.INDEX_CELL]) is not None:
        return
    for entry in cells:
        if not (grid_folder / entry["key"] / "cell.json").is_file():
            report.problems.append((path, f"lists cell {entry['key']}, which is not in "
                                          f"{grid_folder} (rewardlab run rewrites it)"))


def verify(root: Path) -> Report:
    report = Report()
    folders = cell_folders(root)
    for folder in folders:
        verify_cell(folder, report)
    for grid_folder in sorted({f.parent for f in folders}):
        if (grid_folder / "index.json").is_file():
            verify_index(grid_folder, report)
    return report
