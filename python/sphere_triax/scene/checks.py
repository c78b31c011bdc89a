"""The checks of a scene: each value coerced to its key's type, then the scene as a whole
(ranges, and what the keys together must satisfy), each failure one line naming the key."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from .sections import AXES, Loading, Scene, SceneError

#: Largest integer literal accepted (a 400-digit integer would overflow float()).
MAX_INTEGER = 10**15
#: Largest number of reported steps (every reported step rewrites the curve files).
MAX_REPORTED_STEPS = 100_000
#: First word of every PETSc option the solver's prefix can take (SNES, its line search
#: and KSP, the preconditioner and its sub-solvers, matrix/factorisation packages).
PETSC_OPTION_ROOTS = ("snes", "ksp", "pc", "mat", "mg", "sub", "fieldsplit", "npc")


def _fail(key: str, problem: str) -> None:
    raise SceneError(f"{key}: {problem}")


def _too_large(key: str, value: int) -> None:
    if abs(value) > MAX_INTEGER:
        digits = int(value.bit_length() * math.log10(2)) + 1
        _fail(key, f"is too large: an integer of about {digits} digits (at most {MAX_INTEGER:.0e})")


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        _fail(key, f"must be a number, got {type(value).__name__} {_short(value)}")
    if isinstance(value, int):
        _too_large(key, value)
    if not math.isfinite(value):
        _fail(key, f"must be finite, got {value!r}")
    return float(value)


def _integer(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        _fail(key, f"must be an integer, got {type(value).__name__} {_short(value)}")
    _too_large(key, value)
    return int(value)


def _string(key: str, value: Any) -> str:
    if not isinstance(value, str):
        _fail(key, f"must be a string, got {type(value).__name__} {_short(value)}")
    return value


def _short(value: Any, limit: int = 60) -> str:
    """repr of a value for a one-line message, cut to ``limit`` characters."""
    text = repr(value) if not isinstance(value, int) or abs(value) <= MAX_INTEGER else "(huge)"
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_petsc_option_name(key: str, where: str) -> None:
    """An option name as the solver applies it (under its prefix): no leading '-', one
    word, and a known family, so that a typo fails here instead of being ignored."""
    if key.startswith("-"):
        _fail(where, f"write the option without the leading '-' (e.g. {key.lstrip('-')!r})")
    # letters, digits and '_' only: the resolved scene.toml writes the name as a bare key
    if not key or not all(c.isascii() and (c.isalnum() or c == "_") for c in key):
        _fail(where, f"not a PETSc option name (letters, digits and '_'): {key!r}")
    root = key.split("_", 1)[0]
    if root not in PETSC_OPTION_ROOTS:
        _fail(
            where,
            f"unknown PETSc option family {root!r} (known: "
            f"{', '.join(r + '_' for r in PETSC_OPTION_ROOTS)})",
        )


def _coerce(key: str, annotation: str, value: Any) -> Any:
    """Convert a TOML value to the field's declared type, or fail naming the key."""
    if annotation in ("float", "float | None"):
        return _number(key, value)
    if annotation in ("int", "int | None"):
        return _integer(key, value)
    if annotation == "str":
        return _string(key, value)
    if annotation == "bool":
        if not isinstance(value, bool):
            _fail(key, f"must be true or false, got {type(value).__name__} {value!r}")
        return value
    if annotation.startswith("tuple[float"):
        if not isinstance(value, list):
            _fail(key, f"must be a list of numbers, got {type(value).__name__}")
        return tuple(_number(f"{key}[{i}]", v) for i, v in enumerate(value))
    if annotation.startswith("tuple[str"):
        if not isinstance(value, list):
            _fail(key, f"must be a list of strings, got {type(value).__name__}")
        return tuple(_string(f"{key}[{i}]", v) for i, v in enumerate(value))
    if annotation.startswith("dict[str, str]"):
        if not isinstance(value, dict):
            _fail(key, "must be a table of PETSc options")
        out = {}
        for k, v in value.items():
            check_petsc_option_name(str(k), f"{key}.{k}")
            if isinstance(v, dict | list) or not isinstance(v, str | int | float | bool):
                _fail(f"{key}.{k}", "must be a scalar PETSc option value")
            if isinstance(v, int) and not isinstance(v, bool):
                _too_large(f"{key}.{k}", v)
            out[str(k)] = str(v).lower() if isinstance(v, bool) else str(v)
        return out
    raise AssertionError(f"unhandled annotation {annotation} for {key}")  # programming error


def _section(name: str, cls: type, table: Any) -> Any:
    if not isinstance(table, dict):
        _fail(name, "must be a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in table.items():
        if key not in fields:
            _fail(f"{name}.{key}", f"unknown key (known: {', '.join(fields)})")
        kwargs[key] = _coerce(f"{name}.{key}", str(fields[key].type), value)
    return cls(**kwargs)


def _validate(scene: Scene) -> None:
    p, m, ld, me, c, o = (
        scene.particle,
        scene.material,
        scene.loading,
        scene.mesh,
        scene.contact,
        scene.output,
    )
    if p.radius <= 0:
        _fail("particle.radius", f"must be > 0, got {p.radius}")
    if m.young <= 0:
        _fail("material.young", f"must be > 0, got {m.young}")
    if not -1.0 < m.poisson < 0.5:
        _fail("material.poisson", f"must be in (-1, 0.5), got {m.poisson}")
    if m.yield_measure not in ("kirchhoff", "cauchy"):
        _fail("material.yield_measure", f"must be 'kirchhoff' or 'cauchy', got {m.yield_measure!r}")
    if m.yield_stress is not None and m.yield_stress <= 0:
        _fail("material.yield_stress", f"must be > 0, got {m.yield_stress}")
    if len(ld.rates) != 3:
        _fail("loading.rates", f"must have 3 entries (x, y, z), got {len(ld.rates)}")
    if any(r < 0 for r in ld.rates):
        _fail("loading.rates", f"must be >= 0 (inward speeds), got {list(ld.rates)}")
    if not ld.walls:
        _fail("loading.walls", "must declare at least one wall")
    for w in ld.walls:
        if w not in AXES:
            _fail("loading.walls", f"unknown wall {w!r} (known: x, y, z)")
    if len(set(ld.walls)) != len(ld.walls):
        _fail("loading.walls", f"lists a wall twice: {list(ld.walls)}")
    for i, a in enumerate(AXES):
        if ld.rates[i] > 0 and a not in ld.walls:
            _fail(
                "loading.rates", f"wall {a} moves at {ld.rates[i]} mm/s but is not in loading.walls"
            )
    if max(ld.rates[i] for i in scene.wall_axes()) <= 0:
        _fail("loading.rates", "no declared wall moves: nothing loads the particle")
    if not 0 < ld.final_strain < 1:
        _fail("loading.final_strain", f"must be in (0, 1), got {ld.final_strain}")
    if not 1 <= ld.steps <= MAX_REPORTED_STEPS:
        _fail("loading.steps", f"must be in [1, {MAX_REPORTED_STEPS}], got {ld.steps}")
    if ld.path:
        if ld.output_strains:
            _fail("loading.path", "cannot be combined with loading.output_strains")
        if any(not 0 <= e < 1 for e in ld.path) or ld.path[-1] <= 0:
            _fail("loading.path", f"strains must be in [0, 1) and end > 0, got {list(ld.path)}")
        if any(a == b for a, b in zip((0.0, *ld.path), ld.path, strict=False)):
            _fail("loading.path", f"consecutive waypoints must differ, got {list(ld.path)}")
    if ld.output_strains:
        st = ld.output_strains
        if any(b <= a for a, b in zip(st, st[1:], strict=False)) or st[0] <= 0:
            _fail("loading.output_strains", "must be positive and strictly increasing")
        if st[-1] >= 1:
            _fail("loading.output_strains", f"must stay below 1, got {st[-1]}")
        if len(st) > MAX_REPORTED_STEPS:
            _fail(
                "loading.output_strains", f"lists {len(st)} strains, at most {MAX_REPORTED_STEPS}"
            )
    elif ld.path:
        h = max(ld.path) / ld.steps
        count = sum(
            max(1, round(abs(b - a) / h)) for a, b in zip((0.0, *ld.path), ld.path, strict=False)
        )
        if count > MAX_REPORTED_STEPS:
            _fail("loading.path", f"gives {count} reported steps, at most {MAX_REPORTED_STEPS}")
    if me.size <= 0 or me.size >= p.radius:
        _fail("mesh.size", f"must be in (0, particle.radius), got {me.size}")
    if me.degree not in (1, 2, 3):
        _fail("mesh.degree", f"must be 1, 2 or 3, got {me.degree}")
    if me.pole_size is not None and not 0 < me.pole_size <= me.size:
        _fail("mesh.pole_size", f"must be in (0, mesh.size], got {me.pole_size}")
    if me.pole_radius is not None and me.pole_radius <= 0:
        _fail("mesh.pole_radius", f"must be > 0, got {me.pole_radius}")
    if me.patch_size is not None and not 0 < me.patch_size <= me.size:
        _fail("mesh.patch_size", f"must be in (0, mesh.size], got {me.patch_size}")
    if me.quadrature_degree is not None and not 1 <= me.quadrature_degree <= 12:
        _fail("mesh.quadrature_degree", f"must be in [1, 12], got {me.quadrature_degree}")
    if c.penalty_factor <= 0:
        _fail("contact.penalty_factor", f"must be > 0, got {c.penalty_factor}")
    n, st = scene.newton, scene.stepping
    if n.linear_solver not in ("auto", "mumps", "gamg"):
        _fail("newton.linear_solver", f"must be 'auto', 'mumps' or 'gamg', got {n.linear_solver!r}")
    if n.max_iterations < 1:
        _fail("newton.max_iterations", f"must be >= 1, got {n.max_iterations}")
    if n.rtol <= 0 or n.atol <= 0:
        _fail("newton.rtol" if n.rtol <= 0 else "newton.atol", "must be > 0")
    if not 0 <= n.force_rtol < 0.01:
        _fail("newton.force_rtol", f"must be in [0, 0.01), got {n.force_rtol}")
    if n.tangent not in ("exact", "symmetric"):
        _fail("newton.tangent", f"must be 'exact' or 'symmetric', got {n.tangent!r}")
    if n.line_search not in ("bt", "basic", "l2", "cp"):
        _fail("newton.line_search", f"must be bt, basic, l2 or cp, got {n.line_search!r}")
    if not 0 < st.max_strain_increment <= 1:
        _fail("stepping.max_strain_increment", f"must be in (0, 1], got {st.max_strain_increment}")
    if st.max_cutbacks < 0:
        _fail("stepping.max_cutbacks", f"must be >= 0, got {st.max_cutbacks}")
    if not 0.05 <= st.cutback_factor <= 0.9:
        _fail("stepping.cutback_factor", f"must be in [0.05, 0.9], got {st.cutback_factor}")
    if st.stiffening_limit != 0 and not st.stiffening_limit > 1:
        _fail("stepping.stiffening_limit", f"must be 0 (off) or > 1, got {st.stiffening_limit}")
    if st.stiffening_limit and st.richardson:
        _fail(
            "stepping.stiffening_limit",
            "must be 0 with richardson = true (the pair's sub-steps must nest exactly)",
        )
    if scene.constitutive.return_map not in ("radial", "midpoint"):
        _fail(
            "constitutive.return_map",
            f"must be 'radial' or 'midpoint', got {scene.constitutive.return_map!r}",
        )
    if o.field_interval < 0:
        _fail("output.field_interval", f"must be >= 0, got {o.field_interval}")
    if o.checkpoint_interval < 0:
        _fail("output.checkpoint_interval", f"must be >= 0, got {o.checkpoint_interval}")


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0)


def _resolve_loading(loading: Loading, given: set[str]) -> Loading:
    """Reject keys that contradict each other; resolve the ones that follow from others.

    With ``output_strains`` the run ends at the last one and reports len(output_strains)
    steps; with ``path`` it ends at the path's last waypoint. A key the user gave that
    says otherwise is an error (it would be ignored); a default is replaced by the value in
    force, so the resolved scene.toml (which writes every key) loads again unchanged."""
    ld = loading
    if ld.output_strains:
        end, n = ld.output_strains[-1], len(ld.output_strains)
        if "final_strain" in given and not _same(ld.final_strain, end):
            word = "beyond" if end > ld.final_strain else "short of"
            _fail(
                "loading.output_strains",
                f"ends at {end:g}, {word} loading.final_strain = {ld.final_strain:g}: give one "
                "of them (the run ends at the last output strain)",
            )
        if "steps" in given and ld.steps != n:
            _fail(
                "loading.steps",
                f"is {ld.steps} but loading.output_strains lists {n} strains: give one of them",
            )
        return dataclasses.replace(ld, final_strain=end, steps=n)
    if ld.path:
        end = ld.path[-1]
        if "final_strain" in given and not _same(ld.final_strain, end):
            _fail(
                "loading.final_strain",
                f"is {ld.final_strain:g} but loading.path ends at {end:g}: give one of them "
                "(a path replaces final_strain)",
            )
        return dataclasses.replace(ld, final_strain=end)
    return ld
