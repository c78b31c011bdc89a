"""The compact ledger of a sweep's finished runs: one JSON line per run, small enough to
commit, so that a front measured over days survives a fresh clone without its run folders.

A row holds what the front reads of a run (sphere_triax.analysis.front): the resolved
scene as its keys that differ from today's defaults (with the run-folder format it was
recorded at, so a later change of a default reads it as the run made it), the status and
message, the forces at the sweep's checked strains (and the Richardson estimates), the
cost (a subset of sweep.json) and the git commit of the code. A run whose curves the front
fits (the [fit] runs) also keeps its small files, so the fit can be made again from the
ledger alone (:func:`restore`). Units: mm, N, MPa, s.

A row counts as a finished run of a scene when its recorded scene equals that scene, as
a run folder does (:func:`run_state`). Rows are written sorted by run name, one per line,
and the file is replaced atomically.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sphere_triax.files import atomic_write_text
from sphere_triax.run_folder import existing_results, recorded_scene, run_format
from sphere_triax.runs.overrides import SpecError
from sphere_triax.runs.spec import FIT_POINT
from sphere_triax.scene import (
    RUN_FORMAT,
    SECTIONS,
    Scene,
    SceneError,
    recorded_scene_from_dict,
    recorded_scene_from_text,
    scene_from_dict,
    scene_to_dict,
    scene_to_toml,
)

LEDGER = "ledger.jsonl"
COST = "sweep.json"  # what a sweep's run cost, beside its run folder's files
#: What a row keeps of sweep.json: everything the front shows or sums.
COST_KEYS = (
    "status",
    "message",
    "wall_s",
    "stepping_s",
    "setup_s",
    "newton_iterations",
    "substeps",
    "cutbacks",
    "failed_newton_iterations",
    "assembly_s",
    "linear_solve_s",
    "history_s",
    "peak_rss_mb",
    "mpi_size",
    "num_dofs",
    "machine",
    "load_average_1min",
    "dolfinx_version",
    "date",
)
#: The files a row with files keeps (what analysis.runs reads, and the run's record).
FILES = ("scene.toml", "run.json", "curves.csv", "stages.json")
FORCES = ("F_x", "F_y", "F_z")
ESTIMATES = ("F_x_est", "F_y_est", "F_z_est")


class LedgerError(ValueError):
    """A ledger file that cannot be read: one line naming the file and the row."""


@dataclass
class RunRecord:
    """A finished run as the front reads it, from its folder or from a ledger row."""

    run: Any  # the sweep's run (point, loading, scene, folder, name)
    cost: dict[str, Any] | None  # sweep.json (or a row's subset of it); None: not finished
    forces: np.ndarray | None = None  # (strains, 3) F at the checked strains (nan: missing)
    estimates: np.ndarray | None = None  # (strains, 3) F_est of a Richardson run
    folder: Path | None = None  # the run folder read, None for a ledger row
    git_sha: str = "unknown"

    @property
    def status(self) -> str:
        return self.cost["status"] if self.cost else "not run"

    @property
    def completed(self) -> bool:
        return self.status == "completed"

    def value(self) -> np.ndarray | None:
        """The run's best force: the extrapolated one of a Richardson run."""
        return self.estimates if self.estimates is not None else self.forces


# ------------------------------------------------------------------------ the scene
_DEFAULTS = scene_to_dict(scene_from_dict({}))
_MISSING = object()


def scene_keys(scene: Scene) -> dict[str, Any]:
    """The keys of ``scene`` that differ from today's defaults, by section; the full scene
    as TOML text (``{"toml": ...}``) if the difference does not give the scene back."""
    data = scene_to_dict(scene)
    diff: dict[str, dict[str, Any]] = {}
    for name in SECTIONS:
        table, default = data.get(name, {}), _DEFAULTS.get(name, {})
        changed = {k: v for k, v in table.items() if default.get(k, _MISSING) != v}
        if changed:
            diff[name] = changed
    try:
        if recorded_scene_from_dict(diff, RUN_FORMAT) == scene:
            return diff
    except SceneError:
        pass
    return {"toml": scene_to_toml(scene)}


def row_scene(row: dict[str, Any]) -> Scene:
    """The scene a row was recorded for, as its run made it. Raises SceneError."""
    keys, fmt = row["scene"], row["format"]
    if "toml" in keys:
        return recorded_scene_from_text(keys["toml"], fmt)
    return recorded_scene_from_dict(keys, fmt)


# ------------------------------------------------------------------------ the rows
def read_csv_columns(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = [row for row in csv.reader(fh) if row]
    header = rows[0]
    data = np.array([[float(c) for c in row] for row in rows[1:]], float).reshape(-1, len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


def at_strains(columns: dict[str, np.ndarray], strains, names) -> np.ndarray:
    """(strains, len(names)) values at the rows whose strain is a checked strain (nan where
    the run has no such row, e.g. it stopped before)."""
    out = np.full((len(strains), len(names)), np.nan)
    for i, s in enumerate(strains):
        rows = np.flatnonzero(np.isclose(columns["strain"], s, rtol=0.0, atol=1e-9))
        if rows.size == 1:
            out[i] = [columns[n][rows[0]] for n in names]
    return out


def _git_sha(folder: Path) -> str:
    try:
        return str(json.loads((folder / "run.json").read_text()).get("git_sha", "unknown"))
    except (OSError, ValueError, AttributeError):
        return "unknown"


def record_from_folder(run, folder: Path, cost: dict[str, Any], strains) -> RunRecord:
    """The record of a finished run in ``folder`` (its sweep.json: ``cost``)."""
    cols = read_csv_columns(folder / "curves.csv")
    forces = at_strains(cols, strains, FORCES)
    est = at_strains(cols, strains, ESTIMATES) if run.scene.stepping.richardson else None
    return RunRecord(run, cost, forces, est, folder, _git_sha(folder))


def _floats(a: np.ndarray | None):
    if a is None:
        return None
    return [[None if not math.isfinite(x) else float(x) for x in row] for row in a.tolist()]


def _array(v) -> np.ndarray | None:
    if v is None:
        return None
    return np.array([[np.nan if x is None else x for x in row] for row in v], float)


def make_row(record: RunRecord, keep_files: bool = False) -> dict[str, Any]:
    """The ledger row of a finished run read from its folder. The forces are those at the
    checked strains the record was read at, which are the scene's output strains (a
    sweep's runs report exactly those): the scene compared on reading ties them."""
    run, cost = record.run, record.cost
    row: dict[str, Any] = {
        "run": run.name,
        "format": RUN_FORMAT,
        "scene": scene_keys(run.scene),
        "git_sha": record.git_sha[:12],
        "cost": {k: cost[k] for k in COST_KEYS if k in cost},
        "forces": _floats(record.forces),
    }
    if record.estimates is not None:
        row["estimates"] = _floats(record.estimates)
    if keep_files:
        folder = record.folder
        row["files"] = {n: (folder / n).read_text() for n in FILES if (folder / n).is_file()}
    return row


def record_from_row(run, row: dict[str, Any]) -> RunRecord | None:
    """The record of ``run`` in a ledger row, or None if the row is of another scene."""
    try:
        if row_scene(row) != run.scene:
            return None
        return RunRecord(
            run,
            dict(row["cost"]),
            _array(row["forces"]),
            _array(row.get("estimates")),
            None,
            str(row.get("git_sha", "unknown")),
        )
    except (KeyError, TypeError, ValueError, SceneError):
        return None


def restore(row: dict[str, Any], folder: Path) -> bool:
    """Write the files a row keeps into ``folder`` (for a fit that reads run folders);
    False if the row keeps none."""
    files = row.get("files")
    if not files:
        return False
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        if name in FILES:
            atomic_write_text(folder / name, text)
    return True


# ------------------------------------------------------------------------ the file
def read_ledger(path: str | Path) -> dict[str, dict[str, Any]]:
    """Rows by run name; an absent file is an empty ledger."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        return {}
    except OSError as e:
        raise LedgerError(f"{path}: cannot be read ({e.strerror or e})") from None
    rows: dict[str, dict[str, Any]] = {}
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            rows[str(row["run"])] = row
        except (ValueError, KeyError, TypeError):
            raise LedgerError(f"{path}: line {n} is not a ledger row") from None
    return rows


def write_ledger(path: str | Path, rows: dict[str, dict[str, Any]]) -> Path:
    """One compact JSON line per row, sorted by run name, replaced atomically."""
    text = "".join(
        json.dumps(rows[name], separators=(",", ":"), allow_nan=False) + "\n"
        for name in sorted(rows)
    )
    return atomic_write_text(path, text)


# ------------------------------------------------------------------ finished runs
def folder_state(folder: Path, scene: Scene) -> str:
    """What ``folder`` holds for ``scene``, the one check of a finished run: the run.json
    status of a run of ``scene`` (``completed``, ``stopped``, ``interrupted``), ``other`` (a
    completed run of another scene), ``unfinished`` (the tool's files of a run without a
    readable run.json, or of an unfinished run of another scene) or ``empty``. The scenes
    are compared parsed, not as text: a key added later with a default that keeps the old
    behaviour must not invalidate the finished runs, nor old names (a key whose default
    changed is read as the run made it: scene.FORMAT_1_VALUES)."""
    if not existing_results(folder):
        return "empty"
    try:
        status = json.loads((folder / "run.json").read_text(encoding="utf-8"))["status"]
        same = recorded_scene(folder) == scene
    except (OSError, ValueError, KeyError, TypeError, SceneError):
        return "unfinished"
    if not same:
        return "other" if status == "completed" else "unfinished"
    return str(status)


def run_state(out: Path, run: Any) -> dict[str, Any] | None:
    """The run's sweep.json if its folder holds a finished run (completed or stopped:
    :func:`folder_state`) of the same resolved scene and that sweep.json, of the same scene
    and status; None if it has to be run."""
    folder = Path(out) / run.folder
    status = folder_state(folder, run.scene)
    if status not in ("completed", "stopped"):
        return None
    try:
        cost = json.loads((folder / COST).read_text())
        if recorded_scene_from_text(cost["scene"], run_format(folder)) != run.scene:
            return None
        if cost.get("status") != status:
            return None
    except (OSError, ValueError, KeyError, TypeError, SceneError):  # TOMLDecodeError: a ValueError
        return None
    return cost


def finished(out: Path, run: Any, strains, rows=None) -> RunRecord | None:
    """The record of ``run`` finished in DIR (``out``) or in the ledger's ``rows``,
    completed ones first (a run that stopped in DIR but completed in the ledger is the
    latter); None if neither has it."""
    found = []
    cost = run_state(out, run)
    if cost is not None:
        found.append(record_from_folder(run, Path(out) / run.folder, cost, strains))
    if rows and run.name in rows:
        record = record_from_row(run, rows[run.name])
        if record is not None:
            found.append(record)
    done = [r for r in found if r.completed]
    return (done or found or [None])[0]


def is_done(out: Path, run: Any, rows=None) -> bool:
    """Completed in DIR, or completed in the ledger's ``rows``."""
    cost = run_state(out, run)
    if cost is not None and cost["status"] == "completed":
        return True
    record = record_from_row(run, rows[run.name]) if rows and run.name in rows else None
    return record is not None and record.completed


def ledger_rows(results: Path | None) -> dict[str, dict[str, Any]]:
    """The rows of RESULTS/ledger.jsonl (none without RESULTS)."""
    if results is None:
        return {}
    try:
        return read_ledger(Path(results) / LEDGER)
    except LedgerError as e:
        raise SpecError(str(e)) from None


def keep_runs(sweep: Any, out: Path, results: Path) -> int:
    """Write a ledger row into RESULTS/ledger.jsonl for every run of ``sweep`` finished in
    DIR (the [fit] runs keep their files too); a completed row is replaced only by a
    completed run (a run that stopped in DIR must not overwrite it). The rows of runs that
    are not in DIR, or not in the sweep, stay. Returns the number of rows written."""
    rows = ledger_rows(results)
    changed = 0
    for run in (*sweep.runs, *sweep.fit_runs):
        cost = run_state(out, run)
        if cost is None:
            continue
        mine = record_from_row(run, rows[run.name]) if run.name in rows else None
        if mine is not None and mine.completed and cost["status"] != "completed":
            continue
        record = record_from_folder(run, Path(out) / run.folder, cost, sweep.strains)
        row = make_row(record, keep_files=run.point == FIT_POINT)
        if rows.get(run.name) != row:
            rows[run.name] = row
            changed += 1
    if changed:
        Path(results).mkdir(parents=True, exist_ok=True)
        write_ledger(Path(results) / LEDGER, rows)
    return changed


__all__ = [
    "COST",
    "LEDGER",
    "finished",
    "folder_state",
    "is_done",
    "keep_runs",
    "ledger_rows",
    "run_state",
    "LedgerError",
    "RunRecord",
    "make_row",
    "read_ledger",
    "record_from_folder",
    "record_from_row",
    "restore",
    "row_scene",
    "scene_keys",
    "write_ledger",
]
