"""Would exact contact save Newton iterations? (issue 8, item 2; newton_budget.md)

The penalty (contact.py) makes Newton search the set of surface quadrature points in
contact. Here, for the run only, the penalty traction is set to 0 and each wall becomes a
bound on the nodal displacements instead, X_i + u_i <= w_i at every node (the octant is
convex, so only surface nodes reach it), solved by PETSc's variational-inequality Newton
(SNES ``vinewtonrsls``, reduced space, with the scene's line search). Printed: the Newton
iterations per reported step and the wall forces, from the internal-force residual at the
nodes on the bound (the reaction, x 4 for the full particle), against the penalty run:

    .venv/bin/python benchmarks/contact_bounds.py SCENE.toml penalty
    .venv/bin/python benchmarks/contact_bounds.py SCENE.toml vinewtonrsls

Scenes used: benchmarks/scenes/newton_1-1-1_h0.12_elastic.toml and newton_1-1-1_h0.12.toml.
One process (the bounds are set on the owned dofs; not written for parallel runs). Not a
feature: the project's contact is the penalty (the brief), and its forces, penetration and
stiffening read-outs assume it.
"""

import dataclasses
import sys
import time

import numpy as np
from mpi4py import MPI

import sphere_triax.compat  # noqa: F401  (before any DOLFINx/PETSc import)
from sphere_triax import contact, solver
from sphere_triax.scene import load_scene
from sphere_triax.simulation import simulate

UNBOUNDED = 1e20  # PETSc's VI solvers treat |bound| >= 1e20 as none


def use_bounds():
    """Patch the problem class: no penalty traction, walls as upper bounds, reaction forces."""
    contact.RigidWalls.traction = lambda self, u, axis: 0.0 * self.penetration(u, axis)
    penalty_solve = solver.ParticleProblem.solve

    def solve(self):
        newton = self.newton
        if not hasattr(self, "_bounds"):
            n = self.V.dofmap.index_map.size_local
            self._X = self.V.tabulate_dof_coordinates()[:n]
            self._bounds = (newton.x.duplicate(), newton.x.duplicate())
        lower, upper = self._bounds
        hi = np.full((self._X.shape[0], 3), UNBOUNDED)
        for i in self.walls.axes:
            hi[:, i] = self.walls.positions[i].value - self._X[:, i]
        lower.array[:] = -UNBOUNDED
        upper.array[:] = hi.ravel()
        newton.snes.setVariableBounds(lower, upper)
        return penalty_solve(self)

    def reaction_forces(self):
        newton = self.newton
        x = self.u.x.petsc_vec.copy()
        newton._assemble_residual(None, x, newton.b)
        x.destroy()
        n = self._X.shape[0]
        b = newton.b.array.reshape(-1, 3)[:n]
        u = self.u.x.array.reshape(-1, 3)[:n]
        out = np.zeros(3)
        for i in self.walls.axes:
            on_wall = self._X[:, i] + u[:, i] >= self.walls.positions[i].value - 1e-9
            octant = self.comm.allreduce(float(np.sum(b[on_wall, i])), op=MPI.SUM)
            out[i] = -contact.OCTANT_TO_PARTICLE_FORCE * octant
        return out

    solver.ParticleProblem.solve = solve
    solver.ParticleProblem.reaction_forces = reaction_forces


def main(path, mode):
    scene = load_scene(path)
    if mode != "penalty":
        use_bounds()
        options = {"snes_type": mode}
        scene = dataclasses.replace(
            scene, newton=dataclasses.replace(scene.newton, petsc_options=options)
        )
    t0 = time.perf_counter()
    outcome, problem = simulate(scene)
    per = [r.newton_iterations for r in outcome.records[1:]]
    forces = outcome.records[-1].force if mode == "penalty" else problem.reaction_forces()
    print(
        f"| {mode} | {sum(per)} | {' '.join(map(str, per))} | {time.perf_counter() - t0:.1f} | "
        + " / ".join(f"{f:.4f}" for f in forces)
        + f" | {'completed' if outcome.completed else outcome.message} |"
    )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
