"""What a scene will cost before it is meshed: cells, dofs, memory, run time (pure Python).

``sphere-triax check`` prints this estimate and ``sphere-triax run`` refuses a scene beyond
:data:`DOF_LIMIT`, :data:`SUBSTEP_LIMIT` or the machine's memory unless given ``--force``,
so that a typo such as ``size = 1e-5`` (about 1e14 cells) fails in a second instead of after
hours of meshing. The constants are fitted to real meshes and runs on the development
machine (2-core x86_64 VM, DOLFINx 0.11, gmsh 4.15.2); the numbers and the command that made
them are in benchmarks/results/estimate.md (``benchmarks/estimate_calibration.py``).

- cells: gmsh puts CELLS_PER_VOLUME cells in h^3 of volume plus CELLS_PER_AREA in h^2 of
  surface; the refinement's size field h(r) around each declared wall's pole (the pole
  and patch zones of size_field.size_zones) is integrated over the part of the octant it
  reaches. Within -36 %/+17 % of 16 real meshes; 0.97-1.07 of the 8 with patch zones.
- dofs: 3 x nodes, nodes = a_k cells + b_k cells^(2/3) for Lagrange degree k (volume and
  surface nodes); from the real cell count, within 2.5 % on uniform meshes, and 14 % (P1),
  8 % (P2), 6 % (P3) low at most on the pole-refined meshes of estimate.md, whose refined
  zones sit at the surface.
- memory (all processes together): a base of the Python, DOLFINx and PETSc libraries plus
  MUMPS's factor, which grows like dofs^(4/3) for 3-D meshes; fitted to 1.3k-10k dofs, so
  far beyond that it is an extrapolation (to a factor of ~2).
- run time (one process): sub-steps x Newton iterations per sub-step x seconds per Newton
  iteration, the last ~ dofs^1.19 (assembly and MUMPS); form compilation (about a minute the
  first time a degree / quadrature combination is used) is not included. A factor of ~2.
"""

from __future__ import annotations

import math
import os
import platform
from dataclasses import dataclass
from pathlib import Path

from sphere_triax.scene import Scene
from sphere_triax.size_field import size_zones

CELLS_PER_VOLUME = 5.3  # cells per h^3 (fine meshes: 5.17 at 0.05 mm, 5.30 at 0.04 mm)
CELLS_PER_AREA = 1.0  # cells per h^2 of the octant's surface (coarse meshes)
#: nodes = a cells + b cells^(2/3), per Lagrange degree (least squares over 8 meshes)
NODES_PER_CELL = {1: (0.161, 1.457), 2: (1.393, 4.627), 3: (4.697, 9.532)}
MEMORY_BASE_MB = 185.0
MEMORY_MB_PER_DOF43 = 7.3e-4  # MB per dofs^(4/3)
SECONDS_PER_ITERATION = (8.3e-6, 1.19)  # s = c dofs^p per Newton iteration, one process
ITERATIONS_PER_SUBSTEP = {"elastic": 4, "plastic": 8}

DOF_LIMIT = 2_000_000
SUBSTEP_LIMIT = 100_000


@dataclass(frozen=True)
class Estimate:
    cells: int
    dofs: int
    memory_mb: float
    substeps: int
    newton_iterations: int
    seconds: float

    def lines(self) -> list[str]:
        return [
            f"estimate: {_count(self.cells)} cells, {_count(self.dofs)} dofs, "
            f"{_megabytes(self.memory_mb)} of memory (all processes)",
            f"estimate: {_count(self.substeps)} load sub-steps, ~{_count(self.newton_iterations)} "
            f"Newton "
            f"iterations, ~{_duration(self.seconds)} on one process (plus form compilation "
            "on first use)",
        ]

    def beyond_limits(self, memory_mb_available: float | None = None) -> list[str]:
        """Why this scene is too big to run without --force (empty: it is not)."""
        out = []
        if self.dofs > DOF_LIMIT:
            out.append(f"~{_count(self.dofs)} dofs (limit {_count(DOF_LIMIT)})")
        if self.substeps > SUBSTEP_LIMIT:
            out.append(f"{_count(self.substeps)} load sub-steps (limit {_count(SUBSTEP_LIMIT)})")
        if memory_mb_available and self.memory_mb > memory_mb_available:
            out.append(
                f"~{_megabytes(self.memory_mb)} of memory "
                f"(this machine has {_megabytes(memory_mb_available)})"
            )
        return out


def _count(n: float) -> str:
    return f"{n:,.0f}" if n < 1e7 else f"{n:.3g}"


def _megabytes(mb: float) -> str:
    return f"{mb:.3g} MB" if mb < 1e4 else f"{mb / 1024:.3g} GB"


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.2g} s"
    if s < 7200:
        return f"{s / 60:.2g} min"
    if s < 3 * 86400:
        return f"{s / 3600:.2g} h"
    return f"{s / 86400:.3g} days"


def _shell_lens(r: float, radius: float) -> float:
    """d/dr of the volume of the sphere within distance r of a point on its surface,
    pi r^3 (8 R - 3 r) / (12 R), quartered: the octant holds a quarter of each pole's lens."""
    return math.pi * (24 * radius * r**2 - 12 * r**3) / (12 * radius) / 4


def _zone_size(r: float, zones: list[tuple[float, float, float]], size: float) -> float:
    """The element size at distance r from a pole: the smallest over size_field.size_zones."""
    out = size
    for h, d0, d1 in zones:
        out = min(out, h if r < d0 else h + (size - h) * (r - d0) / (d1 - d0) if r < d1 else size)
    return out


def estimated_cells(scene: Scene) -> float:
    R = scene.particle.radius
    h = scene.mesh.size
    volume = math.pi / 6 * R**3
    area = math.pi * R**2 / 2 + 3 * math.pi * R**2 / 4
    density = volume / h**3
    for axis in scene.wall_axes():
        zones = size_zones(scene, axis)
        if not zones:
            continue
        reach = min(max(d1 for _, _, d1 in zones), R)
        n = 2000
        for k in range(n):  # midpoint rule over the distance from the pole
            r = (k + 0.5) * reach / n
            density += (_zone_size(r, zones, h) ** -3 - h**-3) * _shell_lens(r, R) * reach / n
    return CELLS_PER_VOLUME * density + CELLS_PER_AREA * area / h**2


def load_substeps(scene: Scene) -> int:
    """Sub-steps of the load stepping without cutbacks: every reported interval is cut into
    pieces no longer than stepping.max_strain_increment."""
    ld = scene.loading
    largest = scene.stepping.max_strain_increment
    if ld.output_strains:
        points = (0.0, *ld.output_strains)
        lengths = [b - a for a, b in zip(points, points[1:], strict=False)]
    else:
        lengths, previous = [], 0.0
        for s, _, _ in ld.report_points():
            lengths.append(s - previous)
            previous = s
    return sum(max(1, math.ceil(length / largest - 1e-9)) for length in lengths)


def estimate(scene: Scene) -> Estimate:
    cells = estimated_cells(scene)
    a, b = NODES_PER_CELL[scene.mesh.degree]
    dofs = 3.0 * (a * cells + b * cells ** (2 / 3))
    memory = MEMORY_BASE_MB + MEMORY_MB_PER_DOF43 * dofs ** (4 / 3)
    substeps = load_substeps(scene)
    its = substeps * ITERATIONS_PER_SUBSTEP["plastic" if scene.plastic else "elastic"]
    c, p = SECONDS_PER_ITERATION
    return Estimate(
        cells=round(cells),
        dofs=round(dofs),
        memory_mb=memory,
        substeps=substeps,
        newton_iterations=its,
        seconds=its * c * dofs**p,
    )


def physical_memory_mb() -> float | None:
    """Total RAM of this machine (None where the OS does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20
    except (ValueError, OSError, AttributeError):
        return None


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()
