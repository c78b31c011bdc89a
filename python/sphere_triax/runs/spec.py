"""The one spec format of many runs: a base scene, overrides as points, grids or a matrix,
and optionally named loadings. ``sphere-triax batch`` and ``sphere-triax study`` read it
(batch files, sweep files and the shipped presets are all specs)::

    base = "scene.toml"          # a scene relative to this file, or a [base] table of keys;
                                 # or scenes = ["a.toml", "b.toml"]: one set of runs each
    ranks_per_job = 1            # MPI processes per run under `batch`
    [[point]]                    # named overrides ("section.key" or nested tables)
    name = "fine"
    "mesh.size" = 0.05
    [[grid]]                     # every combination of its axes; "a,b" zips two keys
    "mesh.size,mesh.pole_size" = [[0.1, 0.025], [0.08, 0.02]]
    [matrix]                     # a grid whose runs are named by their keys and values
    "material.yield_stress" = [100.0, 200.0]
    [loadings]                   # optional: every point at every loading, strains checked
    uniaxial = {rates = [0.0, 0.0, 1.0], walls = ["z"]}
    [sweep]                      # with [loadings]: strains, model_hardness, reference
    [fit]                        # with [loadings]: H over the Table 1 loadings at a point

Without [loadings] each point (or matrix combination) is one run in DIR/NAME, and the
loading is the base's or the point's. With [loadings] each (point, loading) is one run in
DIR/runs/POINT/LOADING, to the sweep's checked strains. A key under its old name
(scene.MOVED_KEYS) sets its new name and gets a note; a removed key given with the
behaviour that remains is left out, with a note. Pure Python: no DOLFINx.
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sphere_triax.files import read_toml
from sphere_triax.scene import (
    Scene,
    SceneError,
    load_scene,
    migrate,
    renamed_key,
    scene_from_dict,
    scene_to_toml,
)

from .overrides import (
    SpecError,
    field_type,
    flatten,
    job_name,
    point_name,
    scene_overrides,
    set_key,
    value_text,
)

TOP_KEYS = (
    "base",
    "scenes",
    "ranks_per_job",
    "point",
    "grid",
    "matrix",
    "loadings",
    "sweep",
    "fit",
)
SWEEP_KEYS = ("strains", "model_hardness", "reference")
FIT_KEYS = ("point", "strain_step", "final_strains")
LOADING_KEYS = ("rates", "walls")
CHECKED_STRAINS = (0.05, 0.10, 0.15)
FIT_POINT = "fit"  # the point name of the [fit] runs (reserved)
MAX_RUNS = 10_000
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,99}\Z")
_LOADING_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9:._+-]{0,99}\Z")


@dataclass(frozen=True)
class Run:
    """One run of a spec: its resolved scene and its folder (relative to DIR)."""

    point: str
    loading: str | None
    scene: Scene
    folder: Path
    index: int = 0
    overrides: dict[str, Any] = field(default_factory=dict)  # as given (old names too)
    scene_file: Path | None = None  # the base scene file, absolute; None for a [base] table

    @property
    def name(self) -> str:
        return self.point if self.loading is None else f"{self.point}/{self.loading}"


@dataclass(frozen=True)
class Spec:
    path: Path | None  # the spec file, absolute; None for runs made in Python
    runs: tuple[Run, ...]  # in the file's order (point-major)
    ranks_per_job: int = 1
    points: dict[str, dict[str, Any]] = field(default_factory=dict)  # name -> overrides
    loadings: dict[str, dict[str, Any]] = field(default_factory=dict)
    strains: tuple[float, ...] = CHECKED_STRAINS
    model_hardness: float | None = None
    reference: str | None = None
    fit_point: str | None = None
    fit_runs: tuple[Run, ...] = ()
    base: dict[str, Any] = field(default_factory=dict)  # scene keys of every point
    #: one line per scene key given under an old name or removed (scene.migrate), once each
    notes: tuple[str, ...] = ()

    @property
    def jobs(self) -> tuple[Run, ...]:
        """Every run, the [fit] runs last (a batch's jobs, by index)."""
        return (*self.runs, *self.fit_runs)

    def runs_of(self, loading: str) -> list[Run]:
        return [r for r in self.runs if r.loading == loading]


def spec_of_scenes(scenes: dict[str, Scene], ranks_per_job: int = 1) -> Spec:
    """Runs of scenes made in Python, keyed by folder name."""
    runs = (Run(n, None, s, Path(n), i) for i, (n, s) in enumerate(scenes.items()))
    return Spec(None, tuple(runs), ranks_per_job)


# ------------------------------------------------------------------------------ reading
def _fail(path: Path, key: str, problem: str):
    raise SpecError(f"{path}: {key}: {problem}")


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


def _is_tuple(key: str) -> bool:
    """Whether the scene key (today's name or an old one) holds a list (loading.rates)."""
    try:
        new, _ = renamed_key(key)
        return new is not None and field_type(key, new).startswith("tuple")
    except (SceneError, SpecError):
        return False  # named by the parse of the overrides that follows


def _grid(path: Path, where: str, grid: Any, notes, loading) -> list[tuple[dict, dict]]:
    """(overrides as given, overrides of today) of every combination of a grid's axes."""
    if not isinstance(grid, dict) or not grid:
        _fail(path, where, 'must be a table of axes: "section.key" = [values]')
    axes = []
    for key, values in grid.items():
        keys = [k.strip() for k in key.split(",")]
        if not isinstance(values, list) or not values:
            _fail(path, f"{where}: {key}", "must be a non-empty list of values (one run each)")
        if len(keys) > 1:
            for v in values:
                if not isinstance(v, list) or len(v) != len(keys):
                    _fail(path, f"{where}: {key}", f"each value must list {len(keys)} values")
            axes.append([dict(zip(keys, v, strict=True)) for v in values])
        else:
            if _is_tuple(keys[0]) and not all(isinstance(v, list) for v in values):
                _fail(
                    path,
                    f"{where}: {key}",
                    f"each value is one run's {key}, a list itself: write a list of lists, "
                    "e.g. [[1.0, 1.0, 1.0], [1.0, 1.0, 0.5]]",
                )
            texts = [value_text(v) for v in values]
            twice = sorted({t for t in texts if texts.count(t) > 1})
            if twice:
                _fail(path, f"{where}: {key}", f"lists the value {twice[0]} twice")
            axes.append([{keys[0]: v} for v in values])
    count = math.prod(len(a) for a in axes)
    if count > MAX_RUNS:
        raise SpecError(f"{path}: {where} makes {count} runs, at most {MAX_RUNS}")
    out = []
    for combo in itertools.product(*axes):
        given = {k: v for part in combo for k, v in part.items()}
        out.append((given, scene_overrides(f"{path}: {where}", given, notes, loading)))
    return out


def _matrix(path: Path, table: Any, notes, loading) -> list[tuple[dict, dict]]:
    if not isinstance(table, dict):
        _fail(path, "matrix", "must be a table of scene keys to lists of values")
    flat = dict(flatten(table))
    if not flat:
        raise SpecError(f"{path}: [matrix] is empty: give scene keys to vary")
    return _grid(path, "matrix", flat, notes, loading)


def _declared(path: Path, data: dict, notes, loading) -> list[tuple[str | None, dict, dict]]:
    """(name or None, overrides as given, overrides of today) of every point: [[point]],
    [[grid]] and [matrix] in the file's order. A [matrix] run is named by its keys."""
    out: list[tuple[str | None, dict, dict]] = []
    for key in data:
        if key == "point":
            points = [data[key]] if isinstance(data[key], dict) else data[key]
            if not isinstance(points, list):
                _fail(path, "point", "must be [[point]] tables")
            for i, p in enumerate(points):
                if not isinstance(p, dict):
                    _fail(path, f"point[{i}]", "must be a table of scene overrides")
                name = p.get("name")
                if name is not None and not isinstance(name, str):
                    _fail(path, f"point[{i}].name", f"must be a string, got {name!r}")
                given = dict(flatten({k: v for k, v in p.items() if k != "name"}))
                where = f"{path}: point[{i}]"
                out.append((name, given, scene_overrides(where, given, notes, loading)))
        elif key == "grid":
            grids = [data[key]] if isinstance(data[key], dict) else data[key]
            if not isinstance(grids, list):
                _fail(path, "grid", "must be [grid] or [[grid]] tables")
            for i, g in enumerate(grids):
                out += [(None, a, b) for a, b in _grid(path, f"grid[{i}]", g, notes, loading)]
        elif key == "matrix":
            if loading is False:
                _fail(path, "matrix", "with [loadings], give the axes as [[grid]]")
            out += [("", a, b) for a, b in _matrix(path, data[key], notes, loading)]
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


def _bases(path: Path, data: dict, notes: list[str], loadings: bool):
    """[(scene keys of today, base scene file or None, name stem or None)]."""
    if "base" in data and "scenes" in data:
        raise SpecError(f"{path}: give base (one scene) or scenes (a list), not both")
    if "scenes" in data:
        if loadings:
            _fail(path, "scenes", "with [loadings], give one base")
        scenes = data["scenes"]
        if not isinstance(scenes, list) or not scenes:
            _fail(path, "scenes", "must be a non-empty list of scene files")
        if not all(isinstance(s, str) and s for s in scenes):
            _fail(path, "scenes", "every entry must be a scene file path (a string)")
        files = [(path.parent / s, Path(s).stem) for s in scenes]
    else:
        if "base" not in data and not loadings:
            raise SpecError(f'{path}: no scenes: give base = "scene.toml" or scenes = [...]')
        base = data.get("base", {})
        if isinstance(base, str) and base:
            files = [(path.parent / base, None)]
        elif isinstance(base, dict):
            return [(_base_table(path, base, notes, loadings), None, None)]
        else:
            _fail(path, "base", "must be a [base] table of scene keys or the path of a scene")
    out = []
    for scene_file, stem in files:
        if loadings:
            raw = read_toml(scene_file, "base scene", SpecError)
            out.append((_base_table(path, raw, notes, loadings), scene_file.resolve(), stem))
            continue
        try:
            load_scene(scene_file, notes)  # its own one-line errors (missing, bad key ...)
        except SceneError as e:
            text = str(e) if str(e).startswith(str(scene_file)) else f"{scene_file}: {e}"
            raise SpecError(f"{path}: {text}") from None
        raw = migrate(read_toml(scene_file, "scene file", SpecError))[0]  # noted above
        out.append((raw, scene_file.resolve(), stem))
    return out


def _base_table(path: Path, base: dict, notes: list[str], loadings: bool) -> dict[str, Any]:
    if loadings and "loading" in base:
        _fail(path, "base", "has a [loading]: the [loadings] and strains set it; remove it")
    try:
        base, found = migrate(copy.deepcopy(base))
        if loadings:
            scene_from_dict(base)
    except SceneError as e:
        raise SpecError(f"{path}: base: {e}") from None
    notes.extend(found)
    return base


def resolve(base: dict, loading: dict | None, overrides: dict, fields_off: bool) -> Scene:
    """The scene of one run: the base, the loading (if given), then the overrides; with
    ``fields_off``, no field output unless the base or the point asks."""
    data = copy.deepcopy(base)
    if fields_off:
        data.setdefault("output", {}).setdefault("field_interval", 0)
    if loading is not None:
        data["loading"] = dict(loading)
    for key, value in overrides.items():
        set_key(data, key, value)
    return scene_from_dict(data)


def load_spec(path: str | Path, need_loadings: bool = False, what: str = "spec file") -> Spec:
    """Read and check a spec file: every run's scene is resolved (so a bad key fails here,
    naming the point) before anything runs. ``need_loadings``: refuse a spec without
    [loadings] (a sweep's front compares runs per loading); ``what`` names the file in
    messages ("batch file", "sweep file")."""
    path = Path(path)
    data = read_toml(path, what, SpecError)
    for key in data:
        if key not in TOP_KEYS:
            _fail(path, key, f"unknown key (known: {', '.join(TOP_KEYS)})")
    ranks = data.get("ranks_per_job", 1)
    if isinstance(ranks, bool) or not isinstance(ranks, int) or not 1 <= ranks <= 100_000:
        _fail(path, "ranks_per_job", f"must be an integer >= 1, got {ranks!r}")
    with_loadings = "loadings" in data or need_loadings
    for key in ("sweep", "fit"):
        if key in data and not with_loadings:
            _fail(path, key, "needs [loadings]: the runs it compares per loading")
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
    bases = _bases(path, data, notes, with_loadings)
    loadings = _loadings(path, data.get("loadings")) if with_loadings else {}
    declared = _declared(path, data, notes, loading=not with_loadings)
    if not declared and (with_loadings or "base" in data):
        raise SpecError(f"{path}: declares no point ([[point]], [[grid]] or [matrix])")
    if not declared:
        declared = [("", {}, {})]  # scenes = [...] alone: one run each
    points: dict[str, dict[str, Any]] = {}
    runs: list[Run] = []
    folders: dict[str, str] = {}
    for base, scene_file, stem in bases:
        named: set[str] = set()
        for name, given, overrides in declared:
            if name == "":  # a [matrix] run or a scene of scenes = [...]: named by its keys
                name = job_name(stem, given)
            else:
                name = point_name(given) if name is None else name
                if stem and len(bases) > 1:
                    name = f"{stem}_{name}"
                if not _NAME.match(name):
                    raise SpecError(
                        f"{path}: point name {name!r}: use letters, digits and ._+- (at most "
                        "100); give the point a name"
                    )
            if name in named:
                raise SpecError(f"{path}: two points named {name!r}: give one of them a name")
            named.add(name)
            if name == FIT_POINT and with_loadings:
                raise SpecError(f"{path}: point name {name!r} is reserved for the [fit] runs")
            points.setdefault(name, overrides)
            for lname, loading in loadings.items() if with_loadings else [(None, None)]:
                if loading is not None:
                    loading = {**loading, "output_strains": list(strains)}
                try:
                    scene = resolve(base, loading, overrides, fields_off=with_loadings)
                except SceneError as e:
                    where = f"point {name!r}, loading {lname!r}" if lname else f"job {name}"
                    raise SpecError(f"{path}: {where}: {e}") from None
                if lname is None:
                    folder = Path(name)
                else:
                    folder = Path("runs") / name / loading_folder(lname)
                where = f"{scene_file} with {given}" if given else str(scene_file or name)
                if str(folder) in folders:
                    raise SpecError(
                        f"{path}: runs {folders[str(folder)]} and {where} would share the "
                        f"folder {folder}: give the scene files different names"
                    )
                folders[str(folder)] = where
                runs.append(Run(name, lname, scene, folder, len(runs), given, scene_file))
    if len(runs) > MAX_RUNS:
        raise SpecError(f"{path}: {len(runs)} runs, at most {MAX_RUNS}")
    if reference is not None and reference not in points:
        _fail(path, "sweep.reference", f"no point named {reference!r}")
    seen: dict[str, str] = {}  # resolved scene text -> point (Scene holds a dict: no hash)
    for r in runs:
        text = scene_to_toml(r.scene)
        if text in seen:
            raise SpecError(f"{path}: points {seen[text]!r} and {r.point!r} give the same scene")
        seen[text] = r.point
    base0 = bases[0][0]
    fit = _fit_runs(path, data.get("fit"), base0, points, len(runs))
    return Spec(
        path.resolve(),
        tuple(runs),
        ranks,
        points,
        loadings,
        strains,
        hardness,
        reference,
        data["fit"]["point"] if fit else None,
        fit,
        base0,
        tuple(dict.fromkeys(notes)),
    )


def _fit_runs(path: Path, table: Any, base, points, first: int) -> tuple[Run, ...]:
    """[fit] point = NAME: the four Table 1 loadings at that point's settings, each to the
    final strain that ``final_strains`` gives it (in reported steps of strain_step)."""
    if table is None:
        return ()
    if not isinstance(table, dict):
        _fail(path, "fit", "must be a table: point = NAME")
    for key in table:
        if key not in FIT_KEYS:
            _fail(path, f"fit.{key}", f"unknown key (known: {', '.join(FIT_KEYS)})")
    name = table.get("point")
    if not isinstance(name, str) or name not in points:
        _fail(path, "fit.point", f"must name a point of the spec, got {name!r}")
    step = _number(path, "fit.strain_step", table.get("strain_step", 0.01))
    if step >= 0.5:
        _fail(path, "fit.strain_step", f"must be < 0.5, got {step!r}")
    ends = table.get("final_strains")
    if not isinstance(ends, dict) or not ends:
        _fail(path, "fit.final_strains", 'must be a table of loadings, e.g. "1:1:1" = 0.2')
    material = resolve(base, None, points[name], fields_off=True).material
    if material.yield_stress is None:
        _fail(path, "fit", "the base material has no yield_stress: there is no hardness to fit")
    runs = []
    for label, end in ends.items():
        try:
            rates = [float(r) for r in label.split(":")]
        except ValueError:
            _fail(path, f"fit.final_strains.{label}", "must be a loading such as 1:1:0.5")
        end = _number(path, f"fit.final_strains.{label}", end)
        loading = {"rates": rates, "final_strain": end, "steps": round(end / step)}
        try:
            scene = resolve(base, loading, points[name], fields_off=True)
        except SceneError as e:
            raise SpecError(f"{path}: fit ({name}, {label}): {e}") from None
        run = f"sy{material.yield_stress:g}_nu{material.poisson:g}_{loading_folder(label)}"
        folder = Path(FIT_POINT) / run
        runs.append(Run(FIT_POINT, label, scene, folder, first + len(runs)))
    return tuple(runs)
