"""A scene: the one way a user declares a simulation.

A TOML file is parsed into frozen, validated dataclasses. Every key has a type, a default
and a check; an unknown key, a wrong type or an impossible value raises :class:`SceneError`
with one line that names the key (``material.poisson: must be < 0.5, got 0.5``). The CLI
turns that into exit status 2 without a traceback.

The sections (:data:`SECTIONS`): particle, material, loading, mesh, contact, newton (Newton
and its linear solver), stepping (the sub-steps of the load and what a failed one does),
constitutive (the integration of the plastic flow), output. Each field carries a one-line
``doc`` (and a ``unit``) in its metadata, from which docs/gen_keys.py writes the key
reference, docs/keys.md. A key under its old name (:data:`MOVED_KEYS`: the old ``[solver]`` section)
loads in its new place, and a removed key (:data:`REMOVED_KEYS`) with the behaviour that
remains is left out, each with a note; a removed key with any other value is refused.

Units: mm, N, MPa, s (so stresses and moduli in MPa = N/mm^2, rates in mm/s).
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from pathlib import Path
from typing import Any

from sphere_triax.files import read_toml

from .checks import (
    MAX_INTEGER,
    MAX_REPORTED_STEPS,
    PETSC_OPTION_ROOTS,
    _fail,
    _resolve_loading,
    _section,
    _validate,
    check_petsc_option_name,
)
from .old_keys import MOVED_KEYS, OLD_SECTIONS, REMOVED_KEYS, RemovedKey, migrate, renamed_key
from .sections import (
    AXES,
    SECTION_TYPES,
    SECTIONS,
    Constitutive,
    Contact,
    Loading,
    Material,
    Mesh,
    Newton,
    Output,
    Particle,
    Scene,
    SceneError,
    Stepping,
    toml_value,
)

__all__ = [
    "AXES",
    "FORMAT_1_VALUES",
    "MAX_INTEGER",
    "MAX_REPORTED_STEPS",
    "MOVED_KEYS",
    "OLD_SECTIONS",
    "PETSC_OPTION_ROOTS",
    "REMOVED_KEYS",
    "RUN_FORMAT",
    "SECTIONS",
    "SECTION_TYPES",
    "Constitutive",
    "Contact",
    "Loading",
    "Material",
    "Mesh",
    "Newton",
    "Output",
    "Particle",
    "RemovedKey",
    "Scene",
    "SceneError",
    "Stepping",
    "check_petsc_option_name",
    "load_recorded_scene",
    "load_scene",
    "migrate",
    "recorded_scene_from_dict",
    "recorded_scene_from_text",
    "renamed_key",
    "scene_from_dict",
    "scene_to_dict",
    "scene_to_toml",
    "toml_value",
]


def _build(data: dict[str, Any]) -> Scene:
    """Build and validate a scene from a document in today's sections."""
    sections = {}
    for name, table in data.items():
        if name not in SECTIONS:
            _fail(name, f"unknown section (known: {', '.join(SECTIONS)})")
        sections[name] = _section(name, SECTION_TYPES[name], table)
    scene = Scene(**sections)
    _validate(scene)
    if "loading" in sections:
        given = set(data["loading"])
        scene = dataclasses.replace(scene, loading=_resolve_loading(scene.loading, given))
    return scene


def scene_from_dict(data: dict[str, Any], notes: list[str] | None = None) -> Scene:
    """Build and validate a scene from a parsed TOML document. Keys under an old name load
    in their new place and removed keys with the behaviour that remains are left out
    (:func:`migrate`); ``notes``, when given, gets one line for each."""
    data, found = migrate(data)
    if notes is not None:
        notes.extend(found)
    return _build(data)


def load_scene(path: str | Path, notes: list[str] | None = None) -> Scene:
    """Read a scene file; every failure is a one-line SceneError (``notes``: as
    :func:`scene_from_dict`)."""
    return scene_from_dict(read_toml(path, "scene file", SceneError), notes)


#: The format of the run folders this tool writes (run.json "format"; a run.json without
#: one is format 1). Format 1 recorded the scene with the keys of Newton, the stepping and
#: the return map in one [solver] section, some of them under other names (MOVED_KEYS).
RUN_FORMAT = 2

#: Keys that a format-1 recorded scene may lack, each with the value its run used where
#: it differs from today's default. The tool writes a run's resolved scene with every key,
#: so a recorded scene without one of these was run with the value here.
FORMAT_1_VALUES = {
    "mesh.patch_refinement": False,  # no refinement of the contact patch
    "stepping.cutback_factor": 0.5,  # halving
    "stepping.stiffening_limit": 0.0,  # no step control by stiffening
    "newton.force_rtol": 0.0,  # convergence to atol alone
    "newton.tangent": "exact",  # the consistent tangent
}


def _as_recorded(data: dict[str, Any], run_format: int) -> Scene:
    if type(run_format) is not int or not 1 <= run_format <= RUN_FORMAT:
        raise SceneError(
            f"recorded scene: run-folder format {run_format!r} is not one this tool reads "
            f"(1 to {RUN_FORMAT})"
        )
    data, _ = migrate(data)  # the tool's own record: no notes
    if run_format == 1:
        for key, value in FORMAT_1_VALUES.items():
            section, _, name = key.partition(".")
            table = data.setdefault(section, {})
            if isinstance(table, dict):
                table.setdefault(name, value)
    return _build(data)


def load_recorded_scene(path: str | Path, run_format: int) -> Scene:
    """A run folder's resolved scene.toml as the run made it, given the folder's format
    (run_folder.run_format; :data:`FORMAT_1_VALUES`): what a skip or resume compares
    against the scene asked for."""
    return _as_recorded(read_toml(path, "scene file", SceneError), run_format)


def recorded_scene_from_dict(data: dict[str, Any], run_format: int) -> Scene:
    """:func:`load_recorded_scene` of parsed TOML data (a ledger row's scene keys)."""
    return _as_recorded(copy.deepcopy(data), run_format)


def recorded_scene_from_text(text: str, run_format: int) -> Scene:
    """:func:`load_recorded_scene` of TOML text (a sweep.json's or a checkpoint's scene)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"recorded scene: not valid TOML ({e})") from None
    return _as_recorded(data, run_format)


def scene_to_dict(scene: Scene) -> dict[str, dict[str, Any]]:
    """The resolved scene as plain TOML-able data (None values are left out)."""
    out: dict[str, dict[str, Any]] = {}
    for name in SECTIONS:
        section = getattr(scene, name)
        table = {}
        for f in dataclasses.fields(section):
            v = getattr(section, f.name)
            if v is None:
                continue
            table[f.name] = list(v) if isinstance(v, tuple) else v
        out[name] = table
    return out


def scene_to_toml(scene: Scene) -> str:
    """TOML text of the resolved scene; ``load_scene`` reads it back to an equal scene."""
    lines = ["# resolved sphere-triax scene (units: mm, N, MPa, s)"]
    for name, table in scene_to_dict(scene).items():
        lines.append(f"\n[{name}]")
        nested = {k: v for k, v in table.items() if isinstance(v, dict)}
        for k, v in table.items():
            if k not in nested:
                lines.append(f"{k} = {toml_value(v)}")
        for k, v in nested.items():
            lines.append(f"\n[{name}.{k}]")
            lines.extend(f'"{kk}" = {toml_value(vv)}' for kk, vv in v.items())
    return "\n".join(lines) + "\n"
