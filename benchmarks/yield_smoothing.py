"""Does a smoothed yield switch save Newton iterations? (issue 8, item 2; newton.md)

Radial return scales the trial deviator by 1 - <f>_+ / |s_tr| (material.py), whose kink at
f = 0 flips quadrature points between the elastic and the plastic tangent from one Newton
iteration to the next (newton.md: up to thousands per iteration). Here, for the run only,
<f>_+ is replaced by the C-infinity softplus eps ln(1 + exp(f / eps)) (eps in MPa, written
overflow-free as max(f, 0) + eps ln(1 + exp(-|f| / eps))), and the Newton iterations and
forces are compared with eps = 0, the code's own return:

    .venv/bin/python benchmarks/yield_smoothing.py SCENE.toml EPS [EPS ...]
"""

import sys
import time

import ufl
from mpi4py import MPI

import sphere_triax.compat  # noqa: F401  (before any DOLFINx/PETSc import)
from sphere_triax import material
from sphere_triax.scene import load_scene
from sphere_triax.simulation import simulate

OWN_DEVIATOR = material.J2Plasticity.deviator
OWN_INCREMENT = material.J2Plasticity.plastic_strain_increment


def softplus(f, eps):
    return ufl.max_value(f, 0.0) + eps * ufl.ln(1.0 + ufl.exp(-abs(f) / eps))


def smoothed(eps):
    def deviator(self, F, G, F_start=None):
        assert F_start is None, "radial return only"
        _, s_tr, norm, f_tr = self._trial(F, G)
        return (1.0 - softplus(f_tr, eps) / norm) * s_tr

    def increment(self, F, G, F_start=None):
        be_tr, _, _, f_tr = self._trial(F, G)
        mu_bar = self.elastic.mu * ufl.tr(be_tr) / 3.0
        return material._SQRT_2_3 * softplus(f_tr, eps) / (2.0 * mu_bar)

    return deviator, increment


def main(path, widths):
    scene = load_scene(path)
    print(f"{path}: | eps MPa | Newton its | cut-backs | wall s | forces at the last step (N) |")
    for eps in widths:
        if eps > 0:
            material.J2Plasticity.deviator, material.J2Plasticity.plastic_strain_increment = (
                smoothed(eps)
            )
        else:
            material.J2Plasticity.deviator = OWN_DEVIATOR
            material.J2Plasticity.plastic_strain_increment = OWN_INCREMENT
        t0 = time.perf_counter()
        outcome, _ = simulate(scene, None, MPI.COMM_WORLD)
        its = sum(r.newton_iterations for r in outcome.records)
        cuts = sum(r.cutbacks for r in outcome.records)
        F = " / ".join(f"{f:.4f}" for f in outcome.records[-1].force)
        print(f"| {eps:g} | {its} | {cuts} | {time.perf_counter() - t0:.1f} | {F} |", flush=True)
    material.J2Plasticity.deviator = OWN_DEVIATOR
    material.J2Plasticity.plastic_strain_increment = OWN_INCREMENT


if __name__ == "__main__":
    main(sys.argv[1], [float(e) for e in sys.argv[2:]])
