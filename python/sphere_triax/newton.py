"""PETSc SNES Newton on the compiled residual and Jacobian of a problem: its options, its
callbacks, its cost ledger. No physics here (solver.py composes the forms).

The linear solver is an option set: MUMPS LU (LDL^T for the symmetric tangent), or GMRES with
GAMG and the rigid-body near-nullspace, named by the scene or chosen by size from the
measured crossover (:data:`GAMG_ABOVE_DOFS`). Every solver gets its own options prefix, so
options never leak between two problems in one process.

Units: mm, N, MPa, s.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from sphere_triax import compat, interrupt
from sphere_triax.scene import Scene

_PREFIX_COUNTER = itertools.count()

LINEAR_SOLVERS = {
    "mumps": {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"},
    "gamg": {
        "ksp_type": "gmres",
        "ksp_rtol": "1e-10",
        "ksp_max_it": "2000",
        "ksp_gmres_restart": "200",
        "pc_type": "gamg",
        "pc_gamg_type": "agg",
        "mg_levels_ksp_type": "chebyshev",
        "mg_levels_pc_type": "jacobi",
    },
}


#: Global dof counts above which GMRES + GAMG costs less per Newton iteration than MUMPS, by
#: law and process count: the measured crossovers (benchmarks/solver_crossover.py, 1:1:1 P2,
#: benchmarks/results/solver_crossover.md), interpolated between the sizes that bracket
#: them, except serial plastic: MUMPS was still 10 % cheaper at the largest plastic size
#: measured (96k dofs), and 120k is where the ratio's measured trend (1.62 at 42k, 1.10 at
#: 96k) crosses 1. Beyond two processes the two-process values hold (not measured: MUMPS
#: scales worse than GAMG with more processes, so they lean towards MUMPS).
GAMG_ABOVE_DOFS = {
    ("elastic", 1): 46_000,
    ("elastic", 2): 21_000,
    ("plastic", 1): 120_000,
    ("plastic", 2): 64_000,
}


def choose_linear_solver(requested: str, num_dofs: int, plastic: bool, ranks: int) -> str:
    """``requested`` unless it is "auto"; then the cheaper one per Newton iteration at this
    size (GAMG_ABOVE_DOFS). Both solve to the same forces (GAMG to ksp_rtol 1e-10)."""
    if requested != "auto":
        return requested
    above = GAMG_ABOVE_DOFS[("plastic" if plastic else "elastic", min(ranks, 2))]
    return "gamg" if num_dofs > above else "mumps"


def petsc_options(
    scene: Scene, extra: dict[str, str] | None = None, linear_solver: str | None = None
) -> dict[str, str]:
    """The resolved SNES/KSP options: presets, then the scene's (newton.petsc_options), then
    the command line's (``extra``). ``linear_solver`` is the resolved choice (required when
    the scene says "auto")."""
    s = scene.newton
    linear_solver = linear_solver or s.linear_solver
    if linear_solver not in LINEAR_SOLVERS:
        raise ValueError(f"linear solver {linear_solver!r} is not resolved (choose_linear_solver)")
    opts = {
        "snes_type": "newtonls",
        "snes_linesearch_type": s.line_search,
        "snes_rtol": repr(s.rtol),
        "snes_atol": repr(s.atol),
        "snes_stol": "0",  # no 'converged' on a tiny line-search step
        # At an elastic/plastic kink the l2 secant drives lambda towards 0 for a dozen
        # iterations (uniaxial first yield: 22 its); below 1e-3 PETSc falls back to a fixed
        # step, which escapes the kink (same sub-step: 9 its; benchmarks/results/newton.md).
        "snes_linesearch_minlambda": "1e-3",
        "snes_max_it": str(s.max_iterations),
        "snes_divergence_tolerance": "-1",
    }
    opts.update(LINEAR_SOLVERS[linear_solver])
    if s.tangent == "symmetric" and linear_solver == "mumps":
        opts["pc_type"] = "cholesky"  # MUMPS LDL^T (SYM = 2: the matrix is indefinite)
    opts.update(s.petsc_options)
    opts.update(extra or {})
    return opts


@dataclass
class StepResult:
    converged: bool
    iterations: int
    reason: int
    residual_norms: list[float]
    interrupted: int = 0  # the signal that stopped this solve (interrupt.py), 0 = none


def rigid_body_modes(V: fem.FunctionSpace) -> tuple[PETSc.NullSpace, list[fem.Function]]:
    """Translations and rotations of ``V`` (vector P_k): the near-nullspace GAMG needs for
    elasticity, orthonormalized. The functions hold the arrays the PETSc vectors wrap:
    keep them alive as long as the nullspace."""
    from dolfinx.la import orthonormalize  # noqa: PLC0415 (only GAMG needs it)

    x = V.tabulate_dof_coordinates()[: V.dofmap.index_map.size_local]
    n = x.shape[0]
    arrays = [np.zeros((n, 3)) for _ in range(6)]
    for i in range(3):
        arrays[i][:, i] = 1.0
    arrays[3][:, 0], arrays[3][:, 1] = -x[:, 1], x[:, 0]
    arrays[4][:, 0], arrays[4][:, 2] = x[:, 2], -x[:, 0]
    arrays[5][:, 1], arrays[5][:, 2] = -x[:, 2], x[:, 1]
    basis = [fem.Function(V) for _ in range(6)]
    for f, arr in zip(basis, arrays, strict=True):
        f.x.array[: 3 * n] = arr.ravel()
        f.x.scatter_forward()
    orthonormalize([f.x for f in basis])
    space = PETSc.NullSpace().create(vectors=[f.x.petsc_vec for f in basis], comm=V.mesh.comm)
    return space, basis


class NewtonSolver:
    """SNES Newton for ``residual(u) = 0`` with the homogeneous Dirichlet conditions ``bcs``.

    ``options`` are the resolved PETSc options (:func:`petsc_options`); ``symmetric`` solves
    with (J + J^T) / 2 in place of J. :attr:`timings` and :attr:`evaluations` count the
    assemblies and solves (the caller may add its own entries to :attr:`timings`)."""

    def __init__(
        self,
        u: fem.Function,
        residual: fem.Form,
        jacobian: fem.Form,
        bcs: list,
        options: dict[str, str],
        linear_solver: str,
        symmetric: bool = False,
    ):
        self.u, self.residual, self.jacobian, self.bcs = u, residual, jacobian, bcs
        self.comm = u.function_space.mesh.comm
        self.options, self.linear_solver, self.symmetric = options, linear_solver, symmetric
        #: seconds spent in: residual and Jacobian assembly, SNES solves (assembly + linear
        #: solves + line search); the linear solve is snes - the assemblies
        self.timings = dict.fromkeys(("residual", "jacobian", "snes"), 0.0)
        #: how often each was assembled (the line search adds residual evaluations)
        self.evaluations = dict.fromkeys(("residual", "jacobian"), 0)

        self.prefix = f"sphere_triax_{next(_PREFIX_COUNTER)}_"
        opts = PETSc.Options()
        for k, v in options.items():
            opts[self.prefix + k] = v
        self.b = compat.create_vector(u.function_space, residual)
        self.A = compat.create_matrix(jacobian)
        self._transpose = None  # A^T's storage for the symmetric tangent
        self.x = u.x.petsc_vec.copy()
        snes = PETSc.SNES().create(self.comm)
        snes.setOptionsPrefix(self.prefix)
        snes.setFunction(self._assemble_residual, self.b)
        snes.setJacobian(self._assemble_jacobian, self.A, self.A)
        snes.setFromOptions()
        if linear_solver == "gamg":
            self.attach_rigid_body_modes()
        self._residual_norms: list[float] = []
        self._interrupted = 0
        snes.setMonitor(self._monitor)
        self.snes = snes

    def solve(self, atol: float | None = None) -> StepResult:
        """Newton from the current ``u`` (to the absolute tolerance ``atol`` when given); on
        failure ``u`` holds the failed iterate (the caller restores a checkpoint)."""
        self._residual_norms.clear()
        self._interrupted = 0
        if atol is not None:
            self.snes.setTolerances(atol=atol)
        self.u.x.petsc_vec.copy(self.x)
        t0 = time.perf_counter()
        self.snes.solve(None, self.x)
        self.timings["snes"] += time.perf_counter() - t0
        self._set_u(self.x)
        reason = self.snes.getConvergedReason()
        finite = bool(np.all(np.isfinite(self.u.x.array)))
        finite = self.comm.allreduce(finite, op=MPI.LAND)
        its = self.snes.getIterationNumber()
        norms = list(self._residual_norms)
        return StepResult(reason > 0 and finite, its, reason, norms, self._interrupted)

    def attach_rigid_body_modes(self) -> None:
        """Give ``A`` the rigid-body near-nullspace (what GAMG needs), kept alive here."""
        nullspace, self._near_nullspace_basis = rigid_body_modes(self.u.function_space)
        self.A.setNearNullSpace(nullspace)

    def assemble_system(self) -> None:
        """The Jacobian into ``A`` and the residual into ``b`` at the current ``u``, with the
        solver's own callbacks (for measurements: benchmarks/); counted in ``timings`` and
        ``evaluations`` like the solver's own assemblies."""
        x = self.u.x.petsc_vec.copy()
        try:
            self._assemble_jacobian(None, x, self.A, None)
            self._assemble_residual(None, x, self.b)
        finally:
            x.destroy()

    # -- SNES callbacks -----------------------------------------------------------------
    def _monitor(self, snes, _it, norm) -> None:
        """Record the residual norm; stop Newton on every rank at once when any rank got
        SIGINT/SIGTERM (the allreduce makes it collective), so a run ends within one Newton
        iteration of the signal. The reason is only the way out: the stepping reads
        :attr:`StepResult.interrupted` and does not count the step as failed."""
        self._residual_norms.append(float(norm))
        signum = interrupt.collective(self.comm)
        if signum:
            self._interrupted = signum
            snes.setConvergedReason(PETSc.SNES.ConvergedReason.DIVERGED_FUNCTION_DOMAIN)

    def _set_u(self, x) -> None:
        x.copy(self.u.x.petsc_vec)
        self.u.x.scatter_forward()

    def _assemble_residual(self, _snes, x, b) -> None:
        t0 = time.perf_counter()
        self._set_u(x)
        with b.localForm() as b_local:
            b_local.set(0.0)
        fem.petsc.assemble_vector(b, self.residual)
        # No lifting: the only Dirichlet conditions are homogeneous, and every iterate
        # satisfies them (u starts at 0, Newton corrections vanish on those rows), so
        # A (g - x) = 0 there; lifting would assemble the Jacobian of every cell on the
        # constrained facets at every residual evaluation for nothing.
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fem.petsc.set_bc(b, self.bcs, x, -1.0)
        self.timings["residual"] += time.perf_counter() - t0
        self.evaluations["residual"] += 1

    def _assemble_jacobian(self, _snes, x, A, _P) -> None:
        t0 = time.perf_counter()
        self._set_u(x)
        A.zeroEntries()
        fem.petsc.assemble_matrix(A, self.jacobian, self.bcs)
        A.assemble()
        if self.symmetric:
            self._symmetrize(A)
        self.timings["jacobian"] += time.perf_counter() - t0
        self.evaluations["jacobian"] += 1

    def _symmetrize(self, A) -> None:
        """A <- (A + A^T) / 2: exactly symmetric in floating point and independent of the
        dof numbering, so serial and parallel runs take the same Newton path. The
        transpose's storage is kept from the first call."""
        if self._transpose is None:
            self._transpose = A.transpose(PETSc.Mat())
        else:
            A.transpose(self._transpose)
        A.axpy(1.0, self._transpose, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        A.scale(0.5)
        A.setOption(PETSc.Mat.Option.SYMMETRIC, True)


__all__ = [
    "GAMG_ABOVE_DOFS",
    "LINEAR_SOLVERS",
    "NewtonSolver",
    "StepResult",
    "choose_linear_solver",
    "petsc_options",
    "rigid_body_modes",
]
