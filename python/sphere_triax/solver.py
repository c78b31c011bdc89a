"""The discrete problem of one scene: its forms, its evolving state, and the step API the
load stepping drives (set_time, predict, solve, commit, checkpoint, restore).

The residual is composed from what the scene declares: the bulk term of its material, one
penalty term per declared wall, symmetry conditions on the three planes. An elastic scene
allocates no plastic history. The pieces that can be read on their own live apart: the
PETSc SNES plumbing in newton.py, the plastic history in history.py, the recorded
functionals in measurements.py. The whole evolving state (displacement, history fields,
time) is copied by :meth:`ParticleProblem.checkpoint` and put back by
:meth:`ParticleProblem.restore`, which is what load-step cutbacks and restarts build on.

Units: mm, N, MPa, s.
"""

from __future__ import annotations

import time

import numpy as np
import ufl
from dolfinx import fem
from petsc4py import PETSc

from sphere_triax.contact import RigidWalls
from sphere_triax.history import PlasticHistory
from sphere_triax.material import (
    J2Plasticity,
    NeoHookean,
    first_piola,
    material_from_scene,
    von_mises,
)
from sphere_triax.measurements import ParticleMeasurements
from sphere_triax.mesh import FACET_TAGS, OctantMesh
from sphere_triax.newton import NewtonSolver, StepResult, choose_linear_solver, petsc_options
from sphere_triax.records import ProblemState
from sphere_triax.scene import Scene


class ParticleProblem:
    """Octant of one particle between rigid walls: its forms, its state, its Newton solver
    (:attr:`newton`) and its measurements (:attr:`measurements`)."""

    def __init__(self, scene: Scene, octant: OctantMesh, extra_options=None):
        self.scene = scene
        self.octant = octant
        mesh = octant.mesh
        self.comm = mesh.comm
        degree = scene.mesh.degree
        self.quadrature_degree = scene.mesh.resolved_quadrature_degree()

        self.V = fem.functionspace(mesh, ("Lagrange", degree, (3,)))
        self.u = fem.Function(self.V, name="displacement")
        v = ufl.TestFunction(self.V)
        du = ufl.TrialFunction(self.V)

        dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": self.quadrature_degree})
        ds = ufl.Measure(
            "ds",
            domain=mesh,
            subdomain_data=octant.facet_tags,
            metadata={"quadrature_degree": 2 * degree},
        )
        ds_curved = ds(FACET_TAGS["curved_surface"])
        self.dx, self.ds = dx, ds

        F = ufl.Identity(3) + ufl.grad(self.u)
        self.F = F
        # moduli as Constants: the compiled forms do not depend on the material's numbers
        law = material_from_scene(scene)
        elastic = law if isinstance(law, NeoHookean) else law.elastic
        symbols = {
            "mu": fem.Constant(mesh, elastic.shear_modulus),
            "kappa": fem.Constant(mesh, elastic.bulk_modulus),
        }
        if scene.plastic:
            symbols["sy"] = fem.Constant(mesh, float(scene.material.yield_stress))
        self.material: NeoHookean | J2Plasticity = material_from_scene(scene, symbols)
        self.plastic_history: PlasticHistory | None = None
        if isinstance(self.material, J2Plasticity):
            self.plastic_history = PlasticHistory(
                self.material, self.u, self.quadrature_degree, scene.constitutive.return_map
            )
            tau = self.plastic_history.kirchhoff
        else:
            tau = self.material.kirchhoff(F)
        self.kirchhoff = tau
        #: the history fields by name ({} for an elastic scene)
        self.history: dict[str, fem.Function] = (
            self.plastic_history.fields if self.plastic_history else {}
        )
        #: the last converged displacement, where the return map needs the sub-step's start
        self.u_start = self.plastic_history.u_start if self.plastic_history else None

        penalty = scene.contact.penalty_factor * scene.material.young / octant.pole_size
        self.walls = RigidWalls(mesh, scene.wall_axes(), octant.radius, penalty, ds_curved)

        self.residual_ufl = ufl.inner(first_piola(tau, F), ufl.grad(v)) * dx + self.walls.residual(
            self.u, v
        )
        self.jacobian_ufl = ufl.derivative(self.residual_ufl, self.u, du)
        self.residual = fem.form(self.residual_ufl)
        self.jacobian = fem.form(self.jacobian_ufl)
        self.walls.compile_forces(self.u)
        self.measurements = ParticleMeasurements(
            self.u, self.walls, dx, ds_curved, octant.facet_tags
        )

        self.bcs = self._symmetry_conditions()
        self.time = 0.0
        self._force_scale = 0.0  # N, largest wall force at the last commit (force_rtol)
        linear_solver = choose_linear_solver(
            scene.newton.linear_solver, self.num_dofs(), scene.plastic, self.comm.size
        )
        self.newton = NewtonSolver(
            self.u,
            self.residual,
            self.jacobian,
            self.bcs,
            petsc_options(scene, extra_options, linear_solver),
            linear_solver,
            symmetric=scene.newton.tangent == "symmetric",
        )
        #: seconds spent in: residual and Jacobian assembly, SNES solves (assembly + linear
        #: solves + line search), history updates; the linear solve is snes - the assemblies
        self.timings = self.newton.timings
        self.timings["history"] = 0.0
        #: how often each was assembled (the line search adds residual evaluations)
        self.evaluations = self.newton.evaluations

    def _symmetry_conditions(self):
        """u_i = 0 on the plane x_i = 0, for i = x, y, z (always: they remove rigid modes)."""
        bcs = []
        for i in range(3):
            facets = self.octant.facet_tags.find(self.octant.symmetry_tag(i))
            Vi = self.V.sub(i)
            dofs = fem.locate_dofs_topological(Vi, 2, facets)
            bcs.append(fem.dirichletbc(PETSc.ScalarType(0.0), dofs, Vi))
        return bcs

    # -- stepping -----------------------------------------------------------------------
    def set_time(self, t: float) -> None:
        """Place the walls where the scene's load path has them at time t."""
        self.time = t
        self.walls.set_displacements(self.wall_displacements(t))

    def wall_displacements(self, t: float) -> np.ndarray:
        return np.array(self.scene.wall_displacements(t))

    def solve(self) -> StepResult:
        """Newton from the current displacement; on failure ``u`` holds the failed iterate
        (the caller restores a checkpoint). With ``newton.force_rtol`` the absolute
        tolerance is that fraction of the largest wall force at the last commit."""
        force_rtol = self.scene.newton.force_rtol
        atol = None
        if force_rtol > 0:
            atol = max(self.scene.newton.atol, force_rtol * self._force_scale)
        return self.newton.solve(atol)

    def commit(self) -> None:
        """Advance the history to the converged state (no-op for elastic scenes)."""
        t0 = time.perf_counter()
        if self.plastic_history is not None:
            self.plastic_history.commit()
        self.timings["history"] += time.perf_counter() - t0
        self.update_force_scale()

    def update_force_scale(self) -> None:
        """The load that force_rtol is relative to: the largest wall force now (N). Called
        after every commit and restore, so that a resumed run converges to the same
        tolerance as the uninterrupted one."""
        if self.scene.newton.force_rtol > 0:
            self._force_scale = float(np.max(np.abs(self.wall_forces())))

    def checkpoint(self) -> ProblemState:
        arrays = {"displacement": self.u.x.array.copy()}
        arrays.update({k: f.x.array.copy() for k, f in self.history.items()})
        return ProblemState(self.time, arrays)

    def predict(self, current: ProblemState, previous: ProblemState | None, t: float) -> None:
        """Initial guess for time t: linear extrapolation of the last two converged states
        (it shortens the contact active-set search). Without a previous state, keep u."""
        if previous is None or current.time <= previous.time:
            return
        u_now, u_before = current.arrays["displacement"], previous.arrays["displacement"]
        factor = (t - current.time) / (current.time - previous.time)
        self.u.x.array[:] = u_now + factor * (u_now - u_before)

    def restore(self, state: ProblemState) -> None:
        self.u.x.array[:] = state.arrays["displacement"]
        if self.plastic_history is not None:
            self.plastic_history.restore(state.arrays)
        self.set_time(state.time)
        self.update_force_scale()

    # -- read-outs ----------------------------------------------------------------------
    def wall_forces(self) -> np.ndarray:
        return self.measurements.wall_forces()

    def field_expressions(self) -> dict[str, ufl.core.expr.Expr]:
        """Scalar fields worth looking at (MPa, -): the writer projects them to DG0."""
        tau, F = self.kirchhoff, self.F
        J = ufl.det(F)
        out = {
            "pressure": -ufl.tr(tau) / (3.0 * J),
            "von_mises": von_mises(tau, F),
        }
        if self.history:
            out["equivalent_plastic_strain"] = self.history["equivalent_plastic_strain"]
            out["yielding"] = self.history["yielding"]
        return out

    def num_dofs(self) -> int:
        im = self.V.dofmap.index_map
        return im.size_global * self.V.dofmap.index_map_bs

    def assembled_integrals(self) -> dict[str, list]:
        """Integral types and subdomain ids of the compiled residual (what it assembles)."""
        out = {}
        for itg in self.residual_ufl.integrals():
            out.setdefault(itg.integral_type(), []).append(itg.subdomain_id())
        return out


__all__ = ["ParticleProblem", "StepResult"]
