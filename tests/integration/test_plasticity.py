"""The elastoplastic particle: consistent tangent, isochoric flow, the reported forces.

Isochoric flow is det G = 1 here; the return map itself is checked against an independent
numpy integration on non-proportional paths with J != 1 (test_material.py). In the
decoupled law the pressure depends on J alone, so a check of the volume change against the
pressure field would hold for any displacement and any plastic metric: there is none."""

from __future__ import annotations

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI

from sphere_triax.mesh import FACET_TAGS, build_octant
from sphere_triax.scene import scene_from_dict
from sphere_triax.solver import ParticleProblem
from sphere_triax.stepping import run_loading


def _problem(**loading):
    scene = scene_from_dict(
        {
            "material": {"yield_stress": 100.0, "poisson": 0.3},
            "loading": loading,
            "mesh": {"size": 0.15, "pole_size": 0.15},
            # the consistent tangent to tight tolerances, no load-relative stop: the
            # quadratic tail must show over several iterations
            "newton": {"rtol": 1e-10, "atol": 1e-9, "force_rtol": 0.0, "tangent": "exact"},
            "stepping": {"max_strain_increment": 0.01},
        }
    )
    return ParticleProblem(scene, build_octant(scene))


def test_newton_converges_quadratically_in_a_plastic_step():
    """With the return map inside the UFL residual, ufl.derivative is the consistent
    tangent: once the contact set has settled, r_{k+1} <= C r_k^2. A tangent that misses
    the plastic correction converges linearly, r_{k+1} / r_k^2 then grows like 1 / r_k
    (> 1e4 here). Seen: C = 0.5 ... 2.3 N^-1 over the plastic steps of this mesh."""
    p = _problem(rates=[0.0, 0.0, 1.0], walls=["z"])
    for strain in (0.01, 0.02, 0.03):
        p.set_time(strain * 0.5)
        assert p.solve().converged
        p.commit()
    # the next step starts plastic (somewhere: reduced over the ranks)
    yielding = float(p.history["yielding"].x.array.max(initial=0.0))
    assert p.comm.allreduce(yielding, op=MPI.MAX) == 1.0
    p.set_time(0.04 * 0.5)
    result = p.solve()
    assert result.converged
    r = np.array(result.residual_norms)
    # Below ~1e3 eps r_0 the residual is round-off (assembly of O(r_0) terms), where no
    # quadratic rate can show: judge the rate on the iterates above that floor.
    above = r[r > 1e3 * np.finfo(float).eps * r[0]]
    tail = above[-3:]
    assert np.all(tail[1:] / tail[:-1] ** 2 < 10.0), r
    assert tail[-1] / tail[-2] < 1e-3, r


@pytest.fixture(scope="module")
def triaxial_plastic():
    p = _problem(rates=[1.0, 1.0, 1.0], output_strains=[0.02, 0.04, 0.06, 0.08])
    outcome = run_loading(p)
    assert outcome.completed, outcome.message
    return p, outcome


def test_plastic_flow_keeps_det_be_one(triaxial_plastic):
    """b_e_bar = J^(-2/3) F G F^T, so det b_e_bar = det G: must stay 1 at every point."""
    p, _ = triaxial_plastic
    G = p.history["plastic_metric"].x.array.reshape(-1, 3, 3)
    assert p.comm.allreduce(float(p.history["equivalent_plastic_strain"].x.array.max()),
                            op=MPI.MAX) > 0.01  # fmt: skip
    error = float(np.abs(np.linalg.det(G) - 1.0).max(initial=0.0))
    assert p.comm.allreduce(error, op=MPI.MAX) < 1e-12


def test_mean_stress_equals_wall_virial(triaxial_plastic):
    """The reported wall forces against the stress inside the particle (paper Eq. 4). Its
    first half, int tr(tau) dV = -sum_i int k g_i x_i dA (equilibrium tested with v = x,
    which satisfies the symmetry conditions and lies in the P2 space), holds for any
    converged solution of any law: it checks Newton's convergence, not the material. The
    second half is what can fail: the virial of the *reported* forces (octant x 4, two
    contacts per axis, at the wall positions w_i), sum F_i w_i, must equal the octant's
    8 int tr(tau) dV, short only by int k g^2 dA ~ (g / w) F w: 1e-3 covers g / w = 1e-4.
    A wrong octant factor, a force on the wrong wall or a sign error turns it red."""
    p, outcome = triaxial_plastic
    comm = p.comm
    x = ufl.SpatialCoordinate(p.octant.mesh) + p.u
    ds = p.ds(FACET_TAGS["curved_surface"])

    def total(form):
        return comm.allreduce(fem.assemble_scalar(fem.form(form)), op=MPI.SUM)

    trace = total(ufl.tr(p.kirchhoff) * p.dx)
    contact_virial = sum(
        total(p.walls.penalty * p.walls.penetration(p.u, i) * x[i] * ds) for i in p.walls.axes
    )
    assert trace < 0
    assert abs(trace + contact_virial) <= 1e-9 * abs(trace)
    rec = outcome.records[-1]
    walls = p.scene.particle.radius - rec.displacement
    force_virial = 2.0 * np.sum(rec.force * walls)  # full particle: two contacts per axis
    assert abs(8.0 * trace + force_virial) <= 1e-3 * force_virial
