"""Newton on the symmetric part of the tangent (newton.tangent = "symmetric").

The finite-strain return map's consistent tangent is not symmetric where the material
flows; its symmetric part (J + J^T) / 2 is, and MUMPS factorises it as LDL^T. The residual
is unchanged, so Newton must reach the same converged state: the reference is the run with
the exact tangent, converged to the same absolute tolerance (1e-6 N moves the forces by
~1e-9 relative)."""

from __future__ import annotations

import numpy as np
import pytest
from dolfinx import fem

from conftest import coarse_1_1_1
from sphere_triax.simulation import simulate


@pytest.fixture(scope="module")
def runs():
    out = {}
    for tangent in ("exact", "symmetric"):
        outcome, problem = simulate(coarse_1_1_1(tangent=tangent))
        assert outcome.completed, outcome.message
        out[tangent] = (outcome, problem)
    return out


def _frobenius(mat) -> float:
    return mat.norm(norm_type=3)  # PETSc NORM_FROBENIUS, collective


def test_the_exact_tangent_is_not_symmetric_where_the_material_flows(runs):
    """What the option is for: at the plastic end state the consistent tangent's
    antisymmetric part is well above round-off (else LDL^T would be exact Newton)."""
    _, problem = runs["exact"]
    problem.newton.assemble_system()
    J = problem.newton.A.copy()
    asym = J.copy()
    asym.axpy(-1.0, J.transpose(), structure=J.Structure.DIFFERENT_NONZERO_PATTERN)
    assert _frobenius(asym) > 1e-8 * _frobenius(J)


def test_symmetric_tangent_is_the_symmetric_part_and_factorised_as_ldlt(runs):
    _, problem = runs["symmetric"]
    assert problem.newton.options["pc_type"] == "cholesky"
    assert problem.newton.snes.getKSP().getPC().getType() == "cholesky"
    problem.newton.assemble_system()
    A = problem.newton.A
    # the exact consistent tangent at the same state, assembled apart from the solver
    J = A.duplicate()
    J.zeroEntries()
    fem.petsc.assemble_matrix(J, problem.jacobian, problem.bcs)
    J.assemble()
    # y.A x = (y.J x + x.J y) / 2 for random x, y: matrix-vector products only, apart
    # from the transpose-and-add the solver uses to form A
    rng = np.random.default_rng(7 + A.getComm().getRank())
    x, y = A.createVecRight(), A.createVecRight()
    Ax, Jx, Jy = A.createVecLeft(), A.createVecLeft(), A.createVecLeft()
    for _ in range(3):
        for v in (x, y):
            v.setArray(rng.standard_normal(v.getLocalSize()))
        A.mult(x, Ax)
        J.mult(x, Jx)
        J.mult(y, Jy)
        expected = 0.5 * (y.dot(Jx) + x.dot(Jy))
        scale = _frobenius(A) * x.norm() * y.norm()
        assert abs(y.dot(Ax) - expected) <= 1e-13 * scale
        assert abs(y.dot(Jx) - x.dot(Jy)) > 1e-10 * scale  # J itself is not symmetric
    skew = A.copy()
    skew.axpy(-1.0, A.transpose(), structure=A.Structure.DIFFERENT_NONZERO_PATTERN)
    assert _frobenius(skew) == 0.0  # exactly symmetric: (a + b) / 2 = (b + a) / 2


def test_symmetric_tangent_reaches_the_exact_tangents_forces(runs):
    exact, symmetric = (np.array([r.force for r in runs[t][0].records]) for t in runs)
    assert np.abs(symmetric - exact).max() <= 1e-7 * np.abs(exact).max()


def test_symmetric_tangent_costs_few_extra_iterations(runs):
    """Newton on (J + J^T) / 2 converges linearly near the solution, at the rate of the
    asymmetry: it may need an iteration more per sub-step at atol, not many."""
    its = {t: sum(r.newton_iterations for r in runs[t][0].records) for t in runs}
    substeps = sum(r.substeps for r in runs["exact"][0].records)
    assert its["symmetric"] <= its["exact"] + substeps
