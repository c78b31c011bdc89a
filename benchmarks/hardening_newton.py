"""Is perfect plasticity's flat yield surface what costs Newton its iterations? (issue 8,
item 2; newton.md)

For the run only, the radial return gets linear isotropic hardening H (MPa): the yield
radius sqrt(2/3) (sy + H ep_n) with ep_n the committed equivalent plastic strain, and the
closed-form return dgamma = <f_tr>_+ / (2 mu_bar + 2 H / 3). H = 0 is the code's own law
(the same iterations and forces). Printed: Newton iterations per reported step and the
forces at the end:

    .venv/bin/python benchmarks/hardening_newton.py SCENE.toml H [H ...]

Not a feature: the paper's law is perfectly plastic. One process.
"""

import sys

import ufl

import sphere_triax.compat  # noqa: F401  (before any DOLFINx/PETSc import)
from sphere_triax import history, material
from sphere_triax.scene import load_scene
from sphere_triax.simulation import simulate

SQRT_2_3 = material._SQRT_2_3
COMMITTED = {}  # "ep": the history's equivalent plastic strain, found as it is made


def use_hardening(H):
    def multiplier(self, F, G):
        be_tr, s_tr, norm, _ = self._trial(F, G)
        mu_bar = self.elastic.mu * ufl.tr(be_tr) / 3.0
        f = norm - SQRT_2_3 * (self.sy + H * COMMITTED["ep"])
        return s_tr, norm, mu_bar, ufl.max_value(f, 0.0) / (2.0 * mu_bar + 2.0 * H / 3.0)

    def deviator(self, F, G, F_start=None):
        assert F_start is None, "radial return only"
        s_tr, norm, mu_bar, dgamma = multiplier(self, F, G)
        return s_tr - 2.0 * mu_bar * dgamma * s_tr / norm

    def increment(self, F, G, F_start=None):
        return SQRT_2_3 * multiplier(self, F, G)[3]

    material.J2Plasticity.deviator = deviator
    material.J2Plasticity.plastic_strain_increment = increment


def find_committed_strain():
    """PlasticHistory makes the equivalent plastic strain and then the stress from it; keep
    a handle on the Function as it is made."""
    own_init, own_function = history.PlasticHistory.__init__, history.fem.Function

    def function(space, name=None, **kwargs):
        f = own_function(space, name=name, **kwargs)
        if name == "equivalent_plastic_strain":
            COMMITTED["ep"] = f
        return f

    def init(self, *args, **kwargs):
        history.fem.Function = function
        try:
            own_init(self, *args, **kwargs)
        finally:
            history.fem.Function = own_function

    history.PlasticHistory.__init__ = init


def main(path, moduli):
    scene = load_scene(path)
    find_committed_strain()
    print(f"{path}: | H MPa | Newton its | per reported step | forces at the end (N) |")
    for H in moduli:
        use_hardening(H)
        outcome, _ = simulate(scene)
        per = [r.newton_iterations for r in outcome.records[1:]]
        forces = " / ".join(f"{f:.4f}" for f in outcome.records[-1].force)
        print(f"| {H:g} | {sum(per)} | {' '.join(map(str, per))} | {forces} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], [float(h) for h in sys.argv[2:]])
