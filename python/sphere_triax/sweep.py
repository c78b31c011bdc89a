"""A sweep: points (scene overrides) x loadings, one standard run folder each, resumable.

    sphere-triax study SWEEP.toml --out DIR [--only NAME...] [--part K/N] [--np N]

The sweep file (benchmarks/front.toml is the real one)::

    base = "scene.toml"            # a scene relative to this file, or a [base] table;
                                   # no [loading]: the loadings and strains below set it
    [sweep]                        # optional
    strains = [0.05, 0.1, 0.15]    # the checked strains: every run reports exactly these
    model_hardness = 182.2         # MPa, H of the analytic point (default: the paper's
                                   # Table 1 H of the material, else 1.8 sy)
    reference = "NAME"             # the point the reference is built on (default: finest)
    [loadings]                     # rates and walls
    uniaxial = {rates = [0.0, 0.0, 1.0], walls = ["z"]}
    "1:1:1" = {rates = [1.0, 1.0, 1.0]}
    [[point]]                      # scene overrides "section.key"; name optional
    name = "fine"
    "mesh.size" = 0.05
    [[grid]]                       # every combination of its axes; "a,b" zips two keys
    "mesh.size,mesh.pole_size" = [[0.1, 0.025], [0.08, 0.02]]
    "stepping.max_strain_increment" = [0.01, 0.005]
    [fit]                          # optional: H over the four Table 1 loadings (study.py)
    point = "NAME"                 # at this point's settings, into DIR/fit/ (--only fit)
    strain_step = 0.01             # reported strain increment of those runs

Each (point, loading) runs in a process of its own (``python -m sphere_triax.sweep
FOLDER``, under ``mpirun -n N`` with ``--np N``) into DIR/runs/POINT/LOADING/, a standard
result folder, plus ``sweep.json`` (what the run cost: wall time, Newton iterations of every
run it made, the time split, peak memory) and ``sweep.log``. One process per run gives each
run its own peak memory and keeps a crash from ending the sweep. A run whose folder holds a
completed run.json of the same resolved scene and its sweep.json is skipped, so a sweep is
resumed by running the same command, and can be run in parts (``--part k/n``, ``--only``).

With ``--results RESULTS`` each finished run's small files (:data:`KEPT`: the scene, the
status, the cost and the curves, a few kB) are also kept in RESULTS/runs/POINT/LOADING/,
the folder that is committed, and a run kept there counts as done: the sweep goes on from
its committed results on another machine, or after DIR is lost.

A scene key under its old name (scene.MOVED_KEYS) names the same point as its new name (its
derived name too) and gets a note; so does a removed key given with the behaviour that
remains (scene.REMOVED_KEYS), which is left out.
This module never imports DOLFINx outside the worker.
"""

from __future__ import annotations

import copy
import dataclasses
import datetime
import itertools
import json
import logging
import math
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sphere_triax import interrupt
from sphere_triax.files import atomic_write_text, read_toml, umask_mode
from sphere_triax.run_folder import recorded_scene, run_format
from sphere_triax.scene import (
    MOVED_KEYS,
    OLD_SECTIONS,
    SECTIONS,
    Scene,
    SceneError,
    load_scene,
    migrate,
    recorded_scene_from_text,
    renamed_key,
    scene_from_dict,
    scene_to_toml,
)

CHECKED_STRAINS = (0.05, 0.10, 0.15)
INPUT, COST, LOG = "sweep_input.toml", "sweep.json", "sweep.log"
#: What RESULTS/runs keeps of a finished run: all that the front and the fit read.
KEPT = ("scene.toml", "run.json", COST, "curves.csv", "stages.json")
TOP_KEYS = ("sweep", "base", "loadings", "point", "grid", "fit")
FIT_KEYS = ("point", "strain_step")
FIT_POINT = "fit"  # the point name of the Table 1 runs (reserved)
SWEEP_KEYS = ("strains", "model_hardness", "reference")
LOADING_KEYS = ("rates", "walls")
MAX_RUNS = 10_000
#: short names of the usual axes in derived point names (h0.08_de0.005); a key under its
#: old name (scene.MOVED_KEYS) has its new name's
SHORT = {
    "mesh.size": "h",
    "mesh.pole_size": "pole",
    "mesh.pole_radius": "polerad",
    "mesh.degree": "P",
    "mesh.quadrature_degree": "q",
    "mesh.symmetric": "sym",
    "stepping.max_strain_increment": "de",
    "stepping.richardson": "rich",
    "constitutive.return_map": "",
    "newton.linear_solver": "",
    "contact.penalty_factor": "pen",
    # removed keys (scene.REMOVED_KEYS), so that a file giving one with the behaviour that
    # remains names its points as the runs kept under those names
    "solver.constitutive_substeps": "sub",
    "contact.augmented_lagrangian": "al",
}
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,99}\Z")
_LOADING_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9:._+-]{0,99}\Z")


class SweepError(ValueError):
    """A user error in a sweep file or a selection: one line naming the file and key."""


@dataclass(frozen=True)
class SweepRun:
    """One (point, loading): its resolved scene and its folder (relative to --out)."""

    point: str
    loading: str
    scene: Scene
    folder: Path

    @property
    def name(self) -> str:
        return f"{self.point}/{self.loading}"


@dataclass(frozen=True)
class Sweep:
    path: Path
    strains: tuple[float, ...]
    loadings: dict[str, dict[str, Any]]
    points: dict[str, dict[str, Any]]  # name -> overrides {"section.key": value}
    runs: tuple[SweepRun, ...]  # point-major, in the file's order
    model_hardness: float | None
    reference: str | None
    fit_point: str | None = None  # [fit] point: the Table 1 loadings at its settings
    fit_runs: tuple[SweepRun, ...] = ()
    base: dict[str, Any] = dataclasses.field(default_factory=dict)  # scene keys of every point
    #: one line per scene key given under an old name or removed (scene.migrate), once each
    notes: tuple[str, ...] = ()

    def runs_of(self, loading: str) -> list[SweepRun]:
        return [r for r in self.runs if r.loading == loading]


# ------------------------------------------------------------------------------ reading
def _read_toml(path: Path, what: str) -> dict[str, Any]:
    return read_toml(path, what, SweepError)


def _fail(path: Path, key: str, problem: str):
    raise SweepError(f"{path}: {key}: {problem}")


def _number(path, key, v, positive=True) -> float:
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 10**15:
        _fail(path, key, "is too large")
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        _fail(path, key, f"must be a number, got {v!r}")
    if positive and v <= 0:
        _fail(path, key, f"must be > 0, got {v!r}")
    return float(v)


def _strains(path: Path, value: Any) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        _fail(path, "sweep.strains", "must be a non-empty list of strains")
    st = tuple(_number(path, f"sweep.strains[{i}]", v) for i, v in enumerate(value))
    if any(b <= a for a, b in itertools.pairwise(st)) or st[-1] >= 1:
        _fail(path, "sweep.strains", f"must increase strictly and stay below 1, got {list(st)}")
    return st


def _flatten(path: Path, where: str, table: dict[str, Any]) -> dict[str, Any]:
    """Overrides as {"section.key": value}, keys as given; a nested [section] table is
    accepted too."""
    out: dict[str, Any] = {}
    known = (*SECTIONS, *OLD_SECTIONS)
    for key, value in table.items():
        if "." not in key and key in known and isinstance(value, dict):
            items = {f"{key}.{k}": v for k, v in value.items()}
        else:
            items = {key: value}
        for k, v in items.items():
            section, dot, name = k.partition(".")
            if not dot or not name or section not in known:
                _fail(
                    path,
                    f"{where}: {k}",
                    f"write a scene key as section.key ({', '.join(SECTIONS)})",
                )
            if section == "loading":
                _fail(path, f"{where}: {k}", "loadings are declared in [loadings]")
            out[k] = v
    return out


def _value_text(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list):
        return "-".join(_value_text(x) for x in v)
    return str(v)


def point_name(overrides: dict[str, Any]) -> str:
    """A folder name from the overrides, e.g. ``h0.08_de0.005``; ``base`` for none."""
    parts = []
    for key, value in overrides.items():
        short = SHORT.get(MOVED_KEYS.get(key, key), key.split(".")[-1])
        if isinstance(value, bool):
            parts.append(short if value else f"no{short}")
        else:
            parts.append(f"{short}{_value_text(value)}")
    return "_".join(parts) or "base"


def _grid_points(path: Path, index: int, grid: Any) -> list[dict[str, Any]]:
    where = f"grid[{index}]"
    if not isinstance(grid, dict) or not grid:
        _fail(path, where, 'must be a table of axes: "section.key" = [values]')
    axes = []
    for key, values in grid.items():
        keys = [k.strip() for k in key.split(",")]
        if not isinstance(values, list) or not values:
            _fail(path, f"{where}: {key}", "must be a non-empty list of values")
        if len(keys) > 1:
            for v in values:
                if not isinstance(v, list) or len(v) != len(keys):
                    _fail(path, f"{where}: {key}", f"each value must list {len(keys)} values")
            axes.append([dict(zip(keys, v, strict=True)) for v in values])
        else:
            axes.append([{keys[0]: v} for v in values])
    return [
        _flatten(path, where, {k: v for part in combo for k, v in part.items()})
        for combo in itertools.product(*axes)
    ]


def _declared_points(path: Path, points: Any) -> list[tuple[str | None, dict[str, Any]]]:
    points = [points] if isinstance(points, dict) else points
    if not isinstance(points, list):
        _fail(path, "point", "must be [[point]] tables")
    out = []
    for i, p in enumerate(points):
        if not isinstance(p, dict):
            _fail(path, f"point[{i}]", "must be a table of scene overrides")
        name = p.get("name")
        if name is not None and not isinstance(name, str):
            _fail(path, f"point[{i}].name", f"must be a string, got {name!r}")
        rest = {k: v for k, v in p.items() if k != "name"}
        out.append((name, _flatten(path, f"point[{i}]", rest)))
    return out


def _declared_grids(path: Path, grids: Any) -> list[tuple[str | None, dict[str, Any]]]:
    grids = [grids] if isinstance(grids, dict) else grids
    if not isinstance(grids, list):
        _fail(path, "grid", "must be [grid] or [[grid]] tables")
    return [(None, o) for i, g in enumerate(grids) for o in _grid_points(path, i, g)]


def _renamed(path: Path, where: str, overrides: dict[str, Any], notes: list[str]):
    """The overrides under today's key names (scene.renamed_key; a removed key given with
    the behaviour that remains is left out); ``notes`` gets a line for each such key."""
    out: dict[str, Any] = {}
    given: dict[str, str] = {}
    for key, value in overrides.items():
        try:
            new, note = renamed_key(key, value)
        except SceneError as e:
            raise SweepError(f"{path}: {where}: {e}") from None
        if note:
            notes.append(note)
        if new is None:
            continue
        if new in out:
            _fail(path, f"{where}: {key}", f"the same scene key as {given[new]}: give it once")
        out[new], given[new] = value, key
    return out


def _points(path: Path, data: dict[str, Any], notes: list[str]) -> dict[str, dict[str, Any]]:
    """Named points: the [[point]] tables and the [[grid]] products, whichever the file
    names first coming first; a derived name is made of the keys as given, the overrides
    are under today's names (``notes``: see :func:`_renamed`)."""
    declared: list[tuple[str | None, dict[str, Any]]] = []
    for key in data:
        if key == "point":
            declared += _declared_points(path, data[key])
        elif key == "grid":
            declared += _declared_grids(path, data[key])
    if not declared:
        raise SweepError(f"{path}: declares no point ([[point]] or [grid])")
    out: dict[str, dict[str, Any]] = {}
    for name, overrides in declared:
        name = name if name is not None else point_name(overrides)
        if not _NAME.match(name):
            raise SweepError(
                f"{path}: point name {name!r}: use letters, digits and ._+- (at most 100); "
                "give the point a name"
            )
        if name in out:
            raise SweepError(f"{path}: two points named {name!r}: give one of them a name")
        if name == FIT_POINT:
            raise SweepError(f"{path}: point name {name!r} is reserved for the [fit] runs")
        out[name] = _renamed(path, f"point {name!r}", overrides, notes)
    return out


def _loadings(path: Path, table: Any) -> dict[str, dict[str, Any]]:
    if not isinstance(table, dict) or not table:
        _fail(
            path,
            "loadings",
            'must be a table of named loadings, e.g. "1:1:1" = {rates = [1, 1, 1]}',
        )
    folders: dict[str, str] = {}
    for name, loading in table.items():
        if not _LOADING_NAME.match(name):
            _fail(path, f"loadings.{name}", "a name of letters, digits and :._+- (at most 100)")
        if not isinstance(loading, dict):
            _fail(path, f"loadings.{name}", "must be a table {rates = [...], walls = [...]}")
        for key in loading:
            if key not in LOADING_KEYS:
                _fail(
                    path,
                    f"loadings.{name}.{key}",
                    f"unknown key (known: {', '.join(LOADING_KEYS)}; the strains end every run)",
                )
        folder = loading_folder(name)
        if folder in folders:
            _fail(path, f"loadings.{name}", f"same folder name as {folders[folder]!r}")
        folders[folder] = name
    return table


def loading_folder(name: str) -> str:
    return name.replace(":", "-")


def _base(path: Path, data: dict[str, Any], notes: list[str]) -> dict[str, Any]:
    """The base scene's keys, in today's sections (scene.migrate: ``notes``)."""
    base = data.get("base", {})
    if isinstance(base, str):
        base_path = (path.parent / base) if not Path(base).is_absolute() else Path(base)
        base = _read_toml(base_path, "base scene")
    elif not isinstance(base, dict):
        _fail(path, "base", "must be a [base] table of scene keys or the path of a scene")
    if "loading" in base:
        _fail(path, "base", "has a [loading]: the sweep's [loadings] and strains set it; remove it")
    try:
        base, found = migrate(base)
        scene_from_dict(base)
    except SceneError as e:
        raise SweepError(f"{path}: base: {e}") from None
    notes.extend(found)
    return base


def resolve(base, loading, overrides) -> Scene:
    """The scene of one (point, loading): base, the loading (fields off unless the base or
    the point asks), then the point's overrides."""
    data = copy.deepcopy(base)
    data.setdefault("output", {}).setdefault("field_interval", 0)
    data["loading"] = dict(loading)
    for key, value in overrides.items():
        section, _, name = key.partition(".")
        data.setdefault(section, {})[name] = value
    return scene_from_dict(data)


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file: every scene of it is resolved (so a bad key fails here,
    naming the point) before anything runs."""
    path = Path(path)
    data = _read_toml(path, "sweep file")
    for key in data:
        if key not in TOP_KEYS:
            _fail(path, key, f"unknown key (known: {', '.join(TOP_KEYS)})")
    settings = data.get("sweep", {})
    if not isinstance(settings, dict):
        _fail(path, "sweep", "must be a table")
    for key in settings:
        if key not in SWEEP_KEYS:
            _fail(path, f"sweep.{key}", f"unknown key (known: {', '.join(SWEEP_KEYS)})")
    strains = _strains(path, settings["strains"]) if "strains" in settings else CHECKED_STRAINS
    hardness = settings.get("model_hardness")
    if hardness is not None:
        hardness = _number(path, "sweep.model_hardness", hardness)
    reference = settings.get("reference")
    if reference is not None and not isinstance(reference, str):
        _fail(path, "sweep.reference", f"must be a point name, got {reference!r}")
    notes: list[str] = []
    base = _base(path, data, notes)
    loadings = _loadings(path, data.get("loadings"))
    points = _points(path, data, notes)
    if reference is not None and reference not in points:
        _fail(path, "sweep.reference", f"no point named {reference!r}")
    if len(points) * len(loadings) > MAX_RUNS:
        raise SweepError(f"{path}: {len(points) * len(loadings)} runs, at most {MAX_RUNS}")
    runs = []
    for pname, overrides in points.items():
        for lname, loading in loadings.items():
            try:
                scene = resolve(base, {**loading, "output_strains": list(strains)}, overrides)
            except SceneError as e:
                raise SweepError(f"{path}: point {pname!r}, loading {lname!r}: {e}") from None
            folder = Path("runs") / pname / loading_folder(lname)
            runs.append(SweepRun(pname, lname, scene, folder))
    seen: dict[str, str] = {}  # resolved scene text -> point (Scene holds a dict: no hash)
    for r in runs:
        text = scene_to_toml(r.scene)
        if text in seen:
            raise SweepError(f"{path}: points {seen[text]!r} and {r.point!r} give the same scene")
        seen[text] = r.point
    fit = _fit_runs(path, data.get("fit"), base, points)
    fit_point = data["fit"]["point"] if fit else None
    return Sweep(
        path,
        strains,
        loadings,
        points,
        tuple(runs),
        hardness,
        reference,
        fit_point,
        fit,
        base,
        tuple(dict.fromkeys(notes)),
    )


def _fit_runs(path: Path, table: Any, base, points) -> tuple[SweepRun, ...]:
    """[fit] point = NAME: the Table 1 loadings (study.py) at that point's settings, each
    to one reported step (strain_step, default 0.01) past the model's impingement."""
    from sphere_triax.study import LOADINGS, final_strain, loading_name, run_name

    if table is None:
        return ()
    if not isinstance(table, dict):
        _fail(path, "fit", "must be a table: point = NAME")
    for key in table:
        if key not in FIT_KEYS:
            _fail(path, f"fit.{key}", f"unknown key (known: {', '.join(FIT_KEYS)})")
    name = table.get("point")
    if not isinstance(name, str) or name not in points:
        _fail(path, "fit.point", f"must name a point of the sweep, got {name!r}")
    step = _number(path, "fit.strain_step", table.get("strain_step", 0.01))
    if step >= 0.5:
        _fail(path, "fit.strain_step", f"must be < 0.5, got {step!r}")
    material = resolve(base, {}, points[name]).material  # the point may override it
    if material.yield_stress is None:
        _fail(path, "fit", "the base material has no yield_stress: there is no hardness to fit")
    runs = []
    for rates in LOADINGS:
        end = final_strain(rates, material.yield_stress, material.poisson, step)
        loading = {"rates": list(rates), "final_strain": end, "steps": round(end / step)}
        try:
            scene = resolve(base, loading, points[name])
        except SceneError as e:
            raise SweepError(f"{path}: fit ({name}, {loading_name(rates)}): {e}") from None
        folder = Path(FIT_POINT) / run_name(material.yield_stress, material.poisson, rates)
        runs.append(SweepRun(FIT_POINT, loading_name(rates), scene, folder))
    return tuple(runs)


# ---------------------------------------------------------------------------- selecting
def select(sweep: Sweep, only=(), part: str | None = None) -> list[SweepRun]:
    """The runs of ``--part k/n`` (every n-th run of the file's order, from the k-th) that
    ``--only`` names (point, loading or point/loading names)."""
    runs = [*sweep.runs, *sweep.fit_runs]
    if part is not None:
        m = re.fullmatch(r"(\d+)/(\d+)", part.strip())
        if not m or not 1 <= int(m[1]) <= int(m[2]):
            raise SweepError(f"--part {part}: expected K/N with 1 <= K <= N, e.g. 1/3")
        k, n = int(m[1]), int(m[2])
        runs = runs[k - 1 :: n]
    if only:
        names = set()
        for name in only:
            every = (*sweep.runs, *sweep.fit_runs)
            known = (
                name in sweep.points
                or name in sweep.loadings
                or any(name in (r.name, r.point) for r in every)
            )
            if not known:
                some = ", ".join(list(sweep.points)[:6]) + (
                    ", ..." if len(sweep.points) > 6 else ""
                )
                raise SweepError(f"--only {name}: no such point, loading or point/loading ({some})")
            names.add(name)
        runs = [r for r in runs if {r.point, r.loading, r.name} & names]
    return runs


# ------------------------------------------------------------------------------ running
def run_state(out: Path, run: SweepRun) -> dict[str, Any] | None:
    """The run's sweep.json if its folder holds a finished run (run.json) of the same
    resolved scene and that sweep.json; None if it has to be run."""
    folder = Path(out) / run.folder
    try:
        status = json.loads((folder / "run.json").read_text())["status"]
        cost = json.loads((folder / COST).read_text())
        # Compared as parsed scenes, not as text: a key added later with a default that
        # keeps the old behaviour must not invalidate the finished runs, nor old names (a
        # key whose default changed is read as the run made it: scene.FORMAT_1_VALUES).
        if recorded_scene(folder) != run.scene:
            return None
        if recorded_scene_from_text(cost["scene"], run_format(folder)) != run.scene:
            return None
        if cost.get("status") != status:
            return None
    except (OSError, ValueError, KeyError, TypeError, SceneError):  # TOMLDecodeError: a ValueError
        return None
    return cost


def finished_run(roots, run: SweepRun) -> tuple[Path, dict[str, Any]] | None:
    """(root, sweep.json) of the first of ``roots`` (DIR, then RESULTS) whose folder of
    ``run`` holds it finished, completed ones first (a run that stopped in DIR but completed
    in RESULTS is the latter); None if none does."""
    found = [(Path(r), run_state(r, run)) for r in roots if r is not None]
    found = [(r, c) for r, c in found if c is not None]
    done = [(r, c) for r, c in found if c["status"] == "completed"]
    return (done or found or [None])[0]


def is_done(out: Path, run: SweepRun, kept: Path | None = None) -> bool:
    """Completed in DIR, or kept completed in RESULTS (``kept``)."""
    found = finished_run((out, kept), run)
    return found is not None and found[1]["status"] == "completed"


def keep_run(out: Path, kept: Path, run: SweepRun) -> bool:
    """Copy the :data:`KEPT` files of a finished run from DIR to RESULTS, as a whole: into a
    temporary folder beside the target (``.NAME.*.keep``, ignored by git), then renamed into
    place, so a half-copied folder never looks like a kept run. A completed kept run is
    replaced only by a completed one (a run that stopped in DIR must not overwrite it).
    False if nothing was kept."""
    cost = run_state(out, run)
    if cost is None:
        return False
    mine = run_state(kept, run)
    if mine is not None and mine["status"] == "completed" and cost["status"] != "completed":
        return False
    source, target = Path(out) / run.folder, Path(kept) / run.folder
    names = [n for n in KEPT if (source / n).exists()]
    if mine is not None and sorted(p.name for p in target.iterdir()) == sorted(names):
        if all((source / n).read_bytes() == (target / n).read_bytes() for n in names):
            return True  # kept as it is: leave the committed files untouched
    target.parent.mkdir(parents=True, exist_ok=True)

    def scratch() -> Path:
        return Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".keep"))

    tmp, aside = scratch(), None
    try:
        for name in names:
            shutil.copyfile(source / name, tmp / name)
        os.chmod(tmp, umask_mode(0o777))
        if target.exists():
            aside = scratch()
            os.replace(target, aside / target.name)
        try:
            os.replace(tmp, target)
        except BaseException:
            if aside is not None:  # put the kept run back before anything is deleted
                os.replace(aside / target.name, target)
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if aside is not None:
            shutil.rmtree(aside, ignore_errors=True)
    return True


def mpirun_command() -> str | None:
    here = Path(sys.executable).parent
    for name in ("mpirun", "mpiexec"):
        if (here / name).exists():
            return str(here / name)
    return shutil.which("mpirun")


def worker_command(folder: Path, np: int = 1) -> list[str]:
    cmd = [sys.executable, "-m", "sphere_triax.after_run", str(folder)]
    if np > 1:
        cmd = [mpirun_command() or "mpirun", "-n", str(np), *cmd]
    return cmd


@dataclass
class SweepProgress:
    ran: list[str] = dataclasses.field(default_factory=list)
    skipped: list[str] = dataclasses.field(default_factory=list)
    failed: list[str] = dataclasses.field(default_factory=list)
    #: the SIGINT/SIGTERM/SIGUSR1 that stopped the sweep (0 = none); its run was stopped too
    interrupted: int = 0


def run_child(cmd: list[str], log) -> int:
    """Run one worker (or its mpirun) and return its exit status. Under
    interrupt.handling(), a signal to the sweep is passed on to it as SIGTERM, and the
    sweep waits for it: a run never outlives the sweep that started it. The child runs
    detached from the terminal (setsid), so a terminal's Ctrl-C reaches it only through
    here, once."""
    proc = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True
    )
    try:
        while True:
            try:
                return proc.wait(timeout=0.2)
            except subprocess.TimeoutExpired:
                if interrupt.requested():
                    proc.send_signal(signal.SIGTERM)
                    return proc.wait()
    finally:
        if proc.poll() is None:  # an exception here (a second signal ends us at once)
            proc.kill()
            proc.wait()


def warm_up_scene(scene: Scene) -> Scene:
    """A tiny scene with the forms of ``scene`` (degree, quadrature degree, walls, material
    law, return map; the numbers are Constants and do not change the code).
    Run before the first run of its kind, it fills the form cache, so that no timed run
    pays the JIT compilation (a minute or more the first time)."""
    m, radius = scene.material, scene.particle.radius
    material = {"young": m.young, "poisson": m.poisson}
    if m.yield_stress is not None:
        material["yield_stress"] = m.yield_stress
    return scene_from_dict(
        {
            "particle": {"radius": radius},
            "material": material,
            "loading": {
                "rates": list(scene.loading.rates),
                "walls": list(scene.loading.walls),
                "output_strains": [0.002],
            },
            "mesh": {
                "size": 0.6 * radius,
                "degree": scene.mesh.degree,
                "quadrature_degree": scene.mesh.resolved_quadrature_degree(),
            },
            "stepping": {"max_strain_increment": 0.002},
            "constitutive": {"return_map": scene.constitutive.return_map},
            "output": {"field_interval": 0},
        }
    )


def _warm_up(out: Path, scene: Scene, np: int) -> bool:
    folder = Path(tempfile.mkdtemp(dir=out, prefix=".warm-up."))
    try:
        atomic_write_text(folder / INPUT, scene_to_toml(scene))
        with open(folder / LOG, "w") as log:
            return run_child(worker_command(folder, np), log) == 0
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def run_sweep(
    out: Path,
    runs: list[SweepRun],
    np: int = 1,
    echo=print,
    warm_up: bool = True,
    kept: Path | None = None,
) -> SweepProgress:
    """Run every run not done yet, one process each, one after the other (timings are
    only comparable when nothing else runs); with ``warm_up``, a tiny run of the same
    forms first for each kind of run (see :func:`warm_up_scene`), untimed. With ``kept``
    (RESULTS), a run kept completed there is done, and each finished run is kept there.
    A signal (caught by the caller's interrupt.handling()) stops the run in progress and
    the sweep; the same call runs that run again."""
    progress = SweepProgress()
    warmed: set[str] = set()
    for run in runs:
        if interrupt.requested():
            break
        folder = Path(out) / run.folder
        if is_done(out, run, kept):
            progress.skipped.append(run.name)
            where = "" if is_done(out, run) else f" (kept in {kept})"
            echo(f"{run.name}: completed earlier{where}, skipped")
            continue
        kind = scene_to_toml(warm_up_scene(run.scene))
        if warm_up and kind not in warmed:
            warmed.add(kind)
            t0 = time.perf_counter()
            ok = _warm_up(Path(out), warm_up_scene(run.scene), np)
            state = "forms compiled or cached" if ok else "FAILED (the run will compile)"
            echo(f"warm-up for {run.name}: {state}, {time.perf_counter() - t0:.1f} s")
        folder.mkdir(parents=True, exist_ok=True)
        (folder / COST).unlink(missing_ok=True)  # never pair an old cost with a new run
        atomic_write_text(folder / INPUT, scene_to_toml(run.scene))
        echo(f"{run.name}: running ...")
        with open(folder / LOG, "w") as log:
            code = run_child(worker_command(folder, np), log)
        cost = run_state(out, run)
        signum = interrupt.requested()
        if signum and (cost is None or cost["status"] != "completed"):
            echo(f"{run.name}: stopped by {interrupt.name(signum)}")
            break  # a run that completed as the signal came is kept below, as any other
        progress.ran.append(run.name)
        if kept is not None and cost is not None:
            keep_run(out, kept, run)
        if cost is not None and cost["status"] == "completed":
            echo(
                f"{run.name}: completed in {cost['wall_s']:.1f} s, "
                f"{cost['newton_iterations']} Newton iterations"
            )
        else:
            progress.failed.append(run.name)
            why = cost["message"] if cost else f"exit status {code}"
            echo(f"{run.name}: did not complete ({why}); see {folder / LOG}")
    progress.interrupted = interrupt.requested()
    return progress


# ------------------------------------------------------------------------------- worker
def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def run_cost(scene: Scene, outcome, problem, wall: float, comm) -> dict[str, Any]:
    """What one sweep run cost, over every run it made (a Richardson run: both), reduced
    over ranks: the slowest rank's times, the largest process's peak memory."""
    import resource

    from mpi4py import MPI

    from sphere_triax import compat

    runs = [outcome] + ([outcome.companion] if outcome.companion is not None else [])

    def counted(o, key):
        """Summed over the records, and the work after the last one (a stopped or
        interrupted run's last interval, in its final state)."""
        after = getattr(o.state, key) if o.state is not None else 0
        return sum(getattr(r, key) for r in o.records) + after

    its = [counted(o, "newton_iterations") for o in runs]
    timings = {
        k: comm.allreduce(sum(o.timings.get(k, 0.0) for o in runs), op=MPI.MAX)
        for k in ("residual", "jacobian", "snes", "history")
    }
    # the final state's elapsed time: a run that stopped also spent its failed attempts
    stepping = sum(o.state.wall_time if o.state else o.records[-1].wall_time for o in runs)
    stepping = comm.allreduce(stepping, op=MPI.MAX)
    wall = comm.allreduce(wall, op=MPI.MAX)
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB
    assembly = timings["jacobian"] + timings["residual"]
    return {
        "scene": scene_to_toml(scene),
        "status": "completed" if outcome.completed else "stopped",
        "message": outcome.message,
        "wall_s": wall,
        "stepping_s": stepping,
        "setup_s": wall - stepping,
        "newton_iterations": sum(its),
        "newton_iterations_per_run": its,
        "substeps": sum(counted(o, "substeps") for o in runs),
        "cutbacks": sum(counted(o, "cutbacks") for o in runs),
        # Newton iterations not kept: failed attempts, sub-steps a retry redid (stepping.py)
        "failed_newton_iterations": sum(counted(o, "failed_iterations") for o in runs),
        "timings_s": timings,
        "assembly_s": assembly,
        "linear_solve_s": timings["snes"] - assembly,
        "history_s": timings["history"],
        "peak_rss_mb": comm.allreduce(rss_mb, op=MPI.MAX),
        "peak_rss_mb_all_ranks": comm.allreduce(rss_mb, op=MPI.SUM),
        "mpi_size": comm.size,
        "num_dofs": problem.num_dofs(),
        "machine": f"{platform.node()} ({cpu_model()}, {os.cpu_count()} cores)",
        # 1-minute load average at the end of the run: a run timed while other jobs shared
        # the cores shows it here (one process alone on an idle machine: about 1)
        "load_average_1min": os.getloadavg()[0],
        "dolfinx_version": compat.DOLFINX_VERSION,
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


def run_worker(folder: Path) -> int:
    """Run FOLDER/sweep_input.toml into FOLDER, then write FOLDER/sweep.json (rank 0)."""
    from mpi4py import MPI

    from sphere_triax import compat  # noqa: F401  (dolfinx_solver before petsc4py)
    from sphere_triax.simulation import simulate

    comm = MPI.COMM_WORLD
    logging.basicConfig(
        level=logging.INFO if comm.rank == 0 else logging.WARNING, format="%(message)s"
    )
    try:
        scene = load_scene(folder / INPUT)
        t0 = time.perf_counter()
        outcome, problem = simulate(scene, folder, comm)
        cost = run_cost(scene, outcome, problem, time.perf_counter() - t0, comm)
        if comm.rank == 0:
            atomic_write_text(folder / COST, json.dumps(cost, indent=2) + "\n")
        comm.barrier()
        return 0 if outcome.completed else 1
    except Exception:
        import traceback

        traceback.print_exc()
        sys.stderr.flush()
        if comm.size > 1:
            comm.Abort(1)
        return 1


if __name__ == "__main__":
    sys.exit(run_worker(Path(sys.argv[1])))
