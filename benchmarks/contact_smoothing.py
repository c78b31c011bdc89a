"""Does a smoothed penalty save Newton iterations? (issue 8, item 2; newton.md)

The penalty acts on the penetration <g>_+ (contact.py), whose kink at g = 0 makes the set of
quadrature points in contact change between Newton iterations. Here <g>_+ is replaced, for
the run only, by the C-infinity 0.5 (g + sqrt(g^2 + eps^2)) (eps in mm), and the Newton
iterations and forces are compared with eps = 0, the code's own penetration:

    .venv/bin/python benchmarks/contact_smoothing.py SCENE.toml EPS [EPS ...]

Scenes used in newton.md: benchmarks/scenes/newton_1-1-1_h0.12.toml (sy 100) and
benchmarks/scenes/newton_1-1-1_h0.12_elastic.toml (no yield), one process.
"""

import sys
import time

import ufl
from mpi4py import MPI

import sphere_triax.compat  # noqa: F401  (before any DOLFINx/PETSc import)
from sphere_triax import contact
from sphere_triax.scene import load_scene
from sphere_triax.simulation import simulate

OWN = contact.RigidWalls.penetration


def smoothed(eps):
    def penetration(self, u, axis):
        g = self._x[axis] + u[axis] - self.positions[axis]
        return 0.5 * (g + ufl.sqrt(g * g + eps * eps))

    return penetration


def main(path, widths):
    scene = load_scene(path)
    print(f"{path}: | eps mm | Newton its | wall s | forces at the last step (N) |")
    for eps in widths:
        contact.RigidWalls.penetration = smoothed(eps) if eps > 0 else OWN
        t0 = time.perf_counter()
        outcome, _ = simulate(scene, None, MPI.COMM_WORLD)
        its = sum(r.newton_iterations for r in outcome.records)
        F = " / ".join(f"{f:.4f}" for f in outcome.records[-1].force)
        print(f"| {eps:g} | {its} | {time.perf_counter() - t0:.1f} | {F} |", flush=True)
    contact.RigidWalls.penetration = OWN


if __name__ == "__main__":
    main(sys.argv[1], [float(e) for e in sys.argv[2:]])
