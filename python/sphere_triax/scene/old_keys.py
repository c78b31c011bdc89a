"""Scene keys under their old names: the old ``[solver]`` section (:data:`MOVED_KEYS`) loads
in its new places, and a removed key (:data:`REMOVED_KEYS`) with the behaviour that remains
is left out, each with a note; a removed key with any other value is refused."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .checks import _fail, _short
from .sections import SceneError, toml_value

#: Where each key of the old ``[solver]`` section is now (a scene giving ``[solver]``
#: loads, with a note per key).
MOVED_KEYS = {
    "solver.linear_solver": "newton.linear_solver",
    "solver.max_newton_iterations": "newton.max_iterations",
    "solver.rtol": "newton.rtol",
    "solver.atol": "newton.atol",
    "solver.force_rtol": "newton.force_rtol",
    "solver.line_search": "newton.line_search",
    "solver.tangent": "newton.tangent",
    "solver.petsc_options": "newton.petsc_options",
    "solver.max_strain_increment": "stepping.max_strain_increment",
    "solver.max_cutbacks": "stepping.max_cutbacks",
    "solver.cutback_factor": "stepping.cutback_factor",
    "solver.stiffening_limit": "stepping.stiffening_limit",
    "solver.richardson": "stepping.richardson",
    "solver.return_map": "constitutive.return_map",
}


@dataclass(frozen=True)
class RemovedKey:
    """A key whose method was measured and not adopted: ``value`` is the behaviour that
    remains, ``decision`` the page with the measurements and how to bring it back,
    ``instead`` what a scene that wanted the method can write."""

    value: Any
    decision: str
    instead: str


REMOVED_KEYS = {
    "contact.augmented_lagrangian": RemovedKey(
        False,
        "docs/decisions/removed-augmented-lagrangian.md",
        "the plain penalty remains; contact.penalty_factor sets its stiffness",
    ),
    "solver.constitutive_substeps": RemovedKey(
        1,
        "docs/decisions/removed-constitutive-substeps.md",
        'for a smaller load-step error: constitutive.return_map = "midpoint", or a smaller '
        "stepping.max_strain_increment",
    ),
}
#: Sections that exist only as old names (their keys are in MOVED_KEYS or REMOVED_KEYS).
OLD_SECTIONS = ("solver",)


def _toml_text(value: Any) -> str:
    """A value as a scene file writes it (true, 4, "x"), for a message."""
    try:
        return toml_value(list(value) if isinstance(value, tuple) else value)
    except TypeError:
        return _short(value)


def _removed(key: str, value: Any) -> str:
    """The note for a removed key given with the behaviour that remains; any other value is
    refused, with what to write instead and where the method went."""
    removed = REMOVED_KEYS[key]
    if type(value) is type(removed.value) and value == removed.value:
        return f"{key} was removed ({_toml_text(removed.value)} is the only behaviour)"
    raise SceneError(
        f"{key} = {_toml_text(value)}: removed (measured, not adopted: {removed.decision}); "
        f"delete the key ({removed.instead})"
    )


def renamed_key(key: str, value: Any = None) -> tuple[str | None, str | None]:
    """Where the dotted scene key ``key`` (``section.name``, or
    ``section.petsc_options.NAME``) is now, and the note that says so (None for a key of
    today's name). A removed key given with the behaviour that remains gives (None, note);
    with any other ``value`` it raises SceneError, as does an unknown key of an old section."""
    if key in REMOVED_KEYS:
        return None, _removed(key, value)
    head = ".".join(key.split(".")[:2])
    if head in MOVED_KEYS:
        return MOVED_KEYS[head] + key[len(head) :], f"{head} is now {MOVED_KEYS[head]}"
    section = key.partition(".")[0]
    if section in OLD_SECTIONS:
        _fail(key, f"unknown key ([{section}] was split into [newton], [stepping], [constitutive])")
    return key, None


def migrate(data: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """A scene document with every key in its section of today (:data:`MOVED_KEYS`) and
    the removed keys (:data:`REMOVED_KEYS`) left out, and one note for each such key. A key
    given under both its old and its new name is refused."""
    out = {
        name: dict(table) if isinstance(table, dict) else table
        for name, table in data.items()
        if name not in OLD_SECTIONS
    }
    notes = []
    for key in REMOVED_KEYS:
        section, _, name = key.partition(".")
        table = out.get(section)
        if isinstance(table, dict) and name in table:
            notes.append(_removed(key, table.pop(name)))
    for old in OLD_SECTIONS:
        if old not in data:
            continue
        if not isinstance(data[old], dict):
            _fail(old, "must be a table")
        for name, value in data[old].items():
            key, note = renamed_key(f"{old}.{name}", value)
            notes.append(note)
            if key is None:
                continue
            section, _, new_name = key.partition(".")
            target = out.setdefault(section, {})
            if not isinstance(target, dict):
                _fail(section, "must be a table")
            if new_name in target:
                _fail(key, f"given twice, also as {old}.{name} (its old name): give it once")
            target[new_name] = value
    return out, notes
