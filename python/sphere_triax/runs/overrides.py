"""Dotted scene overrides (``"mesh.size" = 0.08``, or a nested ``mesh = {size = 0.08}``):
the one parser of a spec file's points, grids and matrix, the names derived from them, and
how they are set into a scene document."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import re
from typing import Any

from sphere_triax.scene import (
    MOVED_KEYS,
    OLD_SECTIONS,
    SECTION_TYPES,
    SECTIONS,
    SceneError,
    check_petsc_option_name,
    renamed_key,
)

MAX_NAME = 150  # characters of a folder name (file systems allow 255 bytes)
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
    # remains names its points as the runs recorded under those names
    "solver.constitutive_substeps": "sub",
    "contact.augmented_lagrangian": "al",
}


class SpecError(ValueError):
    """A user error in a spec file (batch, sweep or preset) or a selection: one line naming
    the file and the key."""


def flatten(table: dict[str, Any], prefix: str = ""):
    """(dotted key, value) of nested tables and quoted dotted keys alike."""
    for key, value in table.items():
        if isinstance(value, dict):
            yield from flatten(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def field_type(where: str, key: str) -> str:
    """The declared type of the scene key ``key`` (``newton.petsc_options.NAME`` too)."""
    parts = key.split(".")
    if parts[0] not in SECTIONS:
        raise SpecError(
            f"{where}: {parts[0]!r} is not a scene section (known: {', '.join(SECTIONS)})"
        )
    if len(parts) < 2:
        raise SpecError(f"{where}: give a dotted scene key such as {parts[0]}.KEY")
    fields = {f.name: f for f in dataclasses.fields(SECTION_TYPES[parts[0]])}
    if parts[1] not in fields:
        raise SpecError(
            f"{where}: {parts[1]!r} is not a key of [{parts[0]}] (known: {', '.join(fields)})"
        )
    if parts[1] == "petsc_options" and len(parts) == 3:
        try:
            check_petsc_option_name(parts[2], where)
        except SceneError as e:
            raise SpecError(str(e)) from None
        return "str"
    if len(parts) != 2:
        raise SpecError(f"{where}: not a scene key ({parts[0]}.{parts[1]} has no sub-keys)")
    return str(fields[parts[1]].type)


def renamed(where: str, key: str, values: list) -> tuple[str | None, str | None]:
    """The key to set for ``key`` given with each of ``values`` (scene.renamed_key; None: a
    removed key given with the behaviour that remains, set nowhere) and its note, if any."""
    section = key.partition(".")[0]
    if section not in (*SECTIONS, *OLD_SECTIONS):
        field_type(where, key)  # names the sections
    try:
        found = [renamed_key(key, v) for v in values]
    except SceneError as e:
        raise SpecError(f"{where}: {e}") from None
    return found[0]


def scene_overrides(
    where: str, table: dict[str, Any], notes: list[str], loading: bool = True
) -> dict[str, Any]:
    """``table`` as {dotted key of today: value}, every key checked against the scene's
    fields (old names set today's key and add a note to ``notes``). ``loading`` False:
    loading keys are refused (the spec's [loadings] set them)."""
    out: dict[str, Any] = {}
    given: dict[str, str] = {}
    for key, value in flatten(table):
        if not loading and key.partition(".")[0] == "loading":
            raise SpecError(f"{where}: {key}: loadings are declared in [loadings]")
        new, note = renamed(f"{where}: {key}", key, [value])
        if note:
            notes.append(note)
        if new is None:
            continue
        annotation = field_type(f"{where}: {key}", new)
        if annotation.startswith("tuple") and not isinstance(value, list):
            raise SpecError(f"{where}: {key}: must be a list, got {value!r}")
        if new in out:
            raise SpecError(f"{where}: {key}: the same scene key as {given[new]}: give it once")
        out[new], given[new] = value, key
    return out


def set_key(data: dict[str, Any], key: str, value: Any) -> None:
    """Set the dotted ``key`` in a scene document."""
    *tables, last = key.split(".")
    node = data
    for t in tables:
        node = node.setdefault(t, {})
    node[last] = copy.deepcopy(value)


def value_text(v: Any) -> str:
    """A value in a folder name: floats as short as they stay exact."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        short = f"{v:g}"
        return short if float(short) == v else repr(v)
    if isinstance(v, list):
        return "-".join(value_text(x) for x in v)
    if isinstance(v, dict):
        return "+".join(f"{k}-{value_text(x)}" for k, x in v.items())
    return str(v)


def point_name(overrides: dict[str, Any]) -> str:
    """A short name from the overrides as given, e.g. ``h0.08_de0.005``; ``base`` for none."""
    parts = []
    for key, value in overrides.items():
        short = SHORT.get(MOVED_KEYS.get(key, key), key.split(".")[-1])
        if isinstance(value, bool):
            parts.append(short if value else f"no{short}")
        else:
            parts.append(f"{short}{value_text(value)}")
    return "_".join(parts) or "base"


def job_name(stem: str | None, overrides: dict[str, Any]) -> str:
    """A folder name that says what a job varies, e.g.
    ``material.yield_stress=200_loading.rates=1-1-0.5``; only ``[A-Za-z0-9._=+-]`` kept, and
    a long one cut and completed with a hash of the whole, so that names stay unique."""
    parts = ([stem] if stem else []) + [f"{k}={value_text(v)}" for k, v in overrides.items()]
    text = "_".join(parts)
    name = re.sub(r"[^A-Za-z0-9._=+-]+", "_", text)
    name = re.sub(r"^[.-]", "_", name)
    if len(name) > MAX_NAME:
        digest = hashlib.sha1(text.encode()).hexdigest()[:10]
        name = f"{name[: MAX_NAME - 11]}_{digest}"
    return name
