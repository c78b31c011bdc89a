"""The scene's sections as frozen dataclasses: every key with its type, default, one-line
``doc`` and ``unit`` (docs/gen_keys.py writes the key reference from them). Units: mm, N,
MPa, s."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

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


def toml_value(v: Any) -> str:
    """A value as a TOML literal (a tuple as a list)."""
    if isinstance(v, tuple):
        v = list(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")
