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
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sphere_triax.files import read_toml

AXES = ("x", "y", "z")


class SceneError(ValueError):
    """A user error in a scene: the message is one line naming the key and the problem."""


def _key(default: Any = dataclasses.MISSING, *, doc: str, unit: str | None = None, **kwargs):
    """A scene field with its one-line description (and unit) for the key reference."""
    metadata = {"doc": doc} if unit is None else {"doc": doc, "unit": unit}
    return field(default=default, metadata=metadata, **kwargs)


@dataclass(frozen=True)
class Particle:
    """The undeformed sphere."""

    radius: float = _key(0.5, doc="radius of the undeformed sphere", unit="mm")


@dataclass(frozen=True)
class Material:
    """Compressible neo-Hookean elasticity, optionally with von Mises perfect plasticity."""

    young: float = _key(10000.0, doc="Young's modulus of the neo-Hookean solid", unit="MPa")
    poisson: float = _key(0.3, doc="Poisson's ratio, in (-1, 0.5)")
    yield_stress: float | None = _key(
        None, doc="von Mises yield stress of perfect plasticity; absent: elastic", unit="MPa"
    )
    # Which stress the von Mises criterion bounds: Kirchhoff tau (Simo's choice, default)
    # or Cauchy sigma = tau / J (the paper says only "von Mises").
    yield_measure: str = _key(
        "kirchhoff",
        doc='stress the yield criterion bounds: "kirchhoff" (tau) or "cauchy" (tau / J)',
    )


@dataclass(frozen=True)
class Loading:
    """Rigid frictionless walls moving inward at constant rates.

    ``rates[i]`` is the inward speed of the wall normal to axis i; 0 is a fixed wall that
    the particle may still bulge against. ``final_strain`` is d/R0 of the fastest wall.
    The run reports at ``steps`` equal strain increments, or at ``output_strains`` if given.
    A ``path`` of strains (e.g. ``[0.1, 0.05, 0.15]``: load, unload, reload) replaces
    ``final_strain``; the walls then reverse at each waypoint and the reported increment is
    max(path) / steps.
    """

    rates: tuple[float, float, float] = _key(
        (1.0, 1.0, 1.0), doc="inward speed of the walls normal to x, y, z; 0: fixed", unit="mm/s"
    )
    walls: tuple[str, ...] = _key(AXES, doc="axes whose pair of walls is there")
    final_strain: float = _key(0.2, doc="last strain d / R0 of the fastest wall")
    steps: int = _key(20, doc="number of reported states, at equal strain increments")
    output_strains: tuple[float, ...] = _key(
        (), doc="strains to report at instead (strictly increasing); the run ends at the last"
    )
    path: tuple[float, ...] = _key(
        (), doc="strain waypoints of the fastest wall (load, unload, ...); replaces final_strain"
    )

    @property
    def fastest_rate(self) -> float:
        return max(self.rates)

    def waypoints(self) -> tuple[float, ...]:
        return self.path if self.path else (self.final_strain,)

    def report_points(self) -> list[tuple[float, float, int]]:
        """(path length, strain, segment) of every reported state after the start.

        The path length (sum of |strain increments|) is the loading's clock: wall i is at
        d_i = (v_i / v_max) R0 strain, and time = path length R0 / v_max."""
        if self.output_strains:
            return [(e, e, 0) for e in self.output_strains]
        h = max(self.waypoints()) / self.steps
        out, s, e0 = [], 0.0, 0.0
        for seg, e1 in enumerate(self.waypoints()):
            n = max(1, round(abs(e1 - e0) / h))
            out += [
                (s + abs(e1 - e0) * k / n, e0 + (e1 - e0) * k / n, seg) for k in range(1, n + 1)
            ]
            s += abs(e1 - e0)
            e0 = e1
        return out

    def strain_at(self, path_length: float) -> float:
        """Strain of the fastest wall after ``path_length`` of travel (piecewise linear)."""
        e0, s0 = 0.0, 0.0
        for e1 in self.waypoints() if not self.output_strains else (self.output_strains[-1],):
            s1 = s0 + abs(e1 - e0)
            if path_length <= s1 or s1 == s0:
                return e0 + (e1 - e0) * (path_length - s0) / max(s1 - s0, 1e-300)
            e0, s0 = e1, s1
        return e0 + (path_length - s0)  # beyond the last waypoint: keep loading


@dataclass(frozen=True)
class Mesh:
    """gmsh octant of the sphere; optional refinement around the contact poles."""

    size: float = _key(0.08, doc="element size away from the poles", unit="mm")
    degree: int = _key(2, doc="Lagrange degree of the displacement and the geometry: 1, 2 or 3")
    # Refinement at the poles of the declared walls, on by default: the first contact patch
    # (radius ~R0 sqrt(2 strain), 0.07 mm at strain 0.01) must span several elements, or
    # the walls of a 1:1:1 scene differ by 10 % there. Defaults: size / 4 within
    # 0.25 pole_radius of the pole, growing linearly back to size at 3 size.
    pole_size: float | None = _key(
        None, doc="element size at the poles of the walls; absent: size / 4", unit="mm"
    )
    pole_radius: float | None = _key(
        None, doc="distance from a pole where the size is back to size; absent: 3 size", unit="mm"
    )
    # A second zone over the whole contact patch, off by default (the default point of the
    # front has none; docs/decisions/defaults.md): the patch grows to
    # R0 sqrt(1 - (1 - e)^2) (0.22 mm at strain 0.1), far past the pole zone, and where its
    # edge crosses elements of the bulk size the three walls of a 1:1:1 scene differ by up
    # to 1.1 % (0.08 mm) and 1.15 % (0.1 mm) (benchmarks/results/contact_defaults.md).
    # patch_size out to the largest patch radius of each wall over the loading, growing
    # back to size over 1.5 size beyond it (size_field.py). Part of the pole
    # refinement: pole_size = size (a uniform mesh) has neither.
    patch_refinement: bool = _key(
        False, doc="refine each wall's whole contact patch over the loading to patch_size"
    )
    # None = size / 2, but not below R0 / 10 and not above size: meshes of <= 0.06 mm put
    # the walls within 1 % without it, so finer than R0 / 10 buys nothing there.
    patch_size: float | None = _key(
        None,
        doc="element size over the contact patch; absent: size / 2, in [R0 / 10, size]",
        unit="mm",
    )
    quadrature_degree: int | None = _key(
        None, doc="quadrature degree of the volume integrals; absent: 2 degree - 1, at least 2"
    )
    # Mesh one third of the octant and rotate it twice about (1, 1, 1), so the mesh maps
    # onto itself under x -> y -> z (mesh.py); the pole refinement is then on all three
    # poles, whichever walls the scene declares.
    symmetric: bool = _key(
        False, doc="a mesh that maps onto itself under x -> y -> z (refined at all three poles)"
    )

    def resolved_pole_size(self) -> float:
        return self.size / 4 if self.pole_size is None else self.pole_size

    def resolved_pole_radius(self) -> float:
        return 3 * self.size if self.pole_radius is None else self.pole_radius

    def resolved_patch_size(self, radius: float) -> float:
        if self.patch_size is not None:
            return self.patch_size
        return min(self.size, max(self.size / 2, radius / 10))

    def resolved_quadrature_degree(self) -> int:
        if self.quadrature_degree is not None:
            return self.quadrature_degree
        return max(2, 2 * self.degree - 1)


@dataclass(frozen=True)
class Contact:
    """Penalty contact: pressure = penalty_factor * E / h_pole * penetration."""

    penalty_factor: float = _key(
        100.0, doc="penalty stiffness in units of E / h_pole (h_pole: the element size there)"
    )


@dataclass(frozen=True)
class Newton:
    """Newton's method on each sub-step and its linear solver; ``petsc_options`` override
    the presets (newton.py)."""

    # "auto" chooses by size, law and process count (newton.choose_linear_solver)
    linear_solver: str = _key(
        "auto", doc='"mumps" (direct LU), "gamg" (GMRES + algebraic multigrid) or "auto"'
    )
    max_iterations: int = _key(25, doc="Newton iterations before a sub-step counts as failed")
    # Convergence stated as force accuracy: a nodal residual of 1e-6 N moves the wall forces
    # (10-500 N) by ~1e-9 relative; tighter tolerances only add the last Newton iteration.
    rtol: float = _key(1e-8, doc="convergence: residual norm relative to the first one")
    atol: float = _key(
        1e-6, doc="convergence: residual norm of the octant's nodal forces", unit="N"
    )
    # Convergence relative to the load: Newton also stops once the residual norm is below
    # force_rtol x the largest wall force of the last converged step (N); 0 = off (atol
    # alone). The first, unloaded step keeps atol. 1e-4 saves 11-21 % of the iterations and
    # moves the forces by < 3e-4 relative (benchmarks/results/newton_budget.md): right for
    # production runs (the default and the paper preset), wrong for step-convergence
    # studies, whose differences between step sizes are of that size: those name 0.
    force_rtol: float = _key(
        1e-4, doc="convergence also below this fraction of the largest wall force; 0: off"
    )
    # fewer Newton iterations than bt, the same forces (benchmarks/results/newton.md)
    line_search: str = _key("l2", doc="PETSc line search of Newton: l2, bt, basic or cp")
    # "exact" is the consistent tangent (non-symmetric where the material flows: the
    # finite-strain return map); "symmetric" its symmetric part (J + J^T) / 2, which MUMPS
    # factorises as LDL^T (half the work of LU). The residual is the same, so Newton
    # converges to the same state; near the solution the convergence is linear at the
    # (small) rate of the asymmetry instead of quadratic (benchmarks/results/newton_budget.md).
    tangent: str = _key(
        "symmetric", doc='matrix Newton solves with: "exact" or "symmetric", (J + J^T) / 2'
    )
    petsc_options: dict[str, str] = _key(
        doc="PETSc options of the solver, without the leading '-', over the presets",
        default_factory=dict,
    )


@dataclass(frozen=True)
class Stepping:
    """How each reported interval is split into sub-steps and what a failed one does
    (stepping.py)."""

    # The accuracy of the plastic time integration: a single converged step to strain 0.1
    # is 13 % off the incremental answer; 0.01 and 0.005 differ by ~1 %
    # (benchmarks/results/plastic_convergence.md).
    max_strain_increment: float = _key(0.0025, doc="largest strain increment of one sub-step")
    # A sub-step that fails at nominal / 2**max_cutbacks ends the interval's attempts.
    max_cutbacks: int = _key(8, doc="cut-backs below the nominal sub-step, as powers of 2")
    # A quarter, as Abaqus/Standard's default: at the onset of stage 4 a halved step fails
    # again and each failed attempt costs the full newton.max_iterations. 0.5 (halving) is
    # the rule benchmarks/results/hard.md and the front were measured with; it gives their
    # runs, up to one more try at the floor after a sub-step clipped at the interval's end.
    cutback_factor: float = _key(
        0.25, doc="fraction of itself at which a failed sub-step is tried again"
    )
    # Step control by stiffening (after Bergan's current stiffness parameter): when the
    # rate of the wall forces grew faster than that of F ~ strain^2 over each of the last
    # two converged sub-steps, the next one is at most as long as the load over which, at
    # the last growth, the rate grows by this factor (step_policies.stiffening). For the
    # stage-4 onset, where the force triples within 0.01 of strain and a full sub-step
    # fails (benchmarks/results/hard.md). Off by default (the presets and the front's
    # points run without it); a Richardson pair, whose sub-steps must nest, refuses it.
    stiffening_limit: float = _key(
        0.0, doc="growth of the wall-force rate that caps the next sub-step; 0: off"
    )
    # F_x_est, F_x_err columns; the load-step error is first order
    # (benchmarks/results/step_accuracy.md)
    richardson: bool = _key(
        False, doc="run at sub-steps 2h and h and extrapolate the forces to h = 0"
    )


@dataclass(frozen=True)
class Constitutive:
    """How the plastic flow is integrated over a sub-step (material.py)."""

    # "radial": backward Euler, the flow direction at the step's end, first order in the
    # load step; "midpoint": the direction from the mean of the start and end stresses,
    # second order along a smooth path.
    return_map: str = _key("radial", doc='J2 return map: "radial" or "midpoint"')


@dataclass(frozen=True)
class Output:
    """What is written besides the curves."""

    field_interval: int = _key(
        5, doc="write the fields every n reported steps (and the last); 0: never"
    )
    checkpoint_interval: int = _key(
        1, doc="write the restart file every n reported steps (and at a stop); 0: never"
    )


@dataclass(frozen=True)
class Scene:
    particle: Particle = field(default_factory=Particle)
    material: Material = field(default_factory=Material)
    loading: Loading = field(default_factory=Loading)
    mesh: Mesh = field(default_factory=Mesh)
    contact: Contact = field(default_factory=Contact)
    newton: Newton = field(default_factory=Newton)
    stepping: Stepping = field(default_factory=Stepping)
    constitutive: Constitutive = field(default_factory=Constitutive)
    output: Output = field(default_factory=Output)

    @property
    def plastic(self) -> bool:
        return self.material.yield_stress is not None

    def wall_axes(self) -> tuple[int, ...]:
        """Indices (0, 1, 2) of the declared walls, in x, y, z order."""
        return tuple(i for i, a in enumerate(AXES) if a in self.loading.walls)

    def time_scale(self) -> float:
        """Seconds per unit of strain path of the fastest wall: R0 / v_max."""
        return self.particle.radius / self.loading.fastest_rate

    def report_times(self) -> list[tuple[float, float, int]]:
        """(time, strain, segment) of every reported state after the start."""
        return [(s * self.time_scale(), e, seg) for s, e, seg in self.loading.report_points()]

    def wall_displacements(self, time: float) -> tuple[float, float, float]:
        """Inward displacement d_i (mm) of each wall at ``time`` (s); 0 for absent walls."""
        strain = self.loading.strain_at(time / self.time_scale())
        scale = self.particle.radius * strain / self.loading.fastest_rate
        return tuple(
            self.loading.rates[i] * scale if i in self.wall_axes() else 0.0 for i in range(3)
        )

    def largest_wall_strain(self, axis: int) -> float:
        """The largest inward displacement of wall ``axis`` over the loading / R0."""
        moves = [self.wall_displacements(t)[axis] for t, _, _ in self.report_times()]
        return max([0.0, *moves]) / self.particle.radius


#: The sections of a scene file, in the order the resolved scene.toml writes them.
SECTIONS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Scene))
#: The dataclass of each section, by name.
SECTION_TYPES: dict[str, type] = {f.name: f.default_factory for f in dataclasses.fields(Scene)}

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


def _toml_text(value: Any) -> str:
    """A value as a scene file writes it (true, 4, "x"), for a message."""
    try:
        return _toml_value(list(value) if isinstance(value, tuple) else value)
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


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def scene_to_toml(scene: Scene) -> str:
    """TOML text of the resolved scene; ``load_scene`` reads it back to an equal scene."""
    lines = ["# resolved sphere-triax scene (units: mm, N, MPa, s)"]
    for name, table in scene_to_dict(scene).items():
        lines.append(f"\n[{name}]")
        nested = {k: v for k, v in table.items() if isinstance(v, dict)}
        for k, v in table.items():
            if k not in nested:
                lines.append(f"{k} = {_toml_value(v)}")
        for k, v in nested.items():
            lines.append(f"\n[{name}.{k}]")
            lines.extend(f'"{kk}" = {_toml_value(vv)}' for kk, vv in v.items())
    return "\n".join(lines) + "\n"
