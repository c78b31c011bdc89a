"""A FEM-like curve past impingement, made without the package: the independent ball-in-box
reference (independent_model) before impingement, and after it the extended law's Eqs.
(a)-(c) (sphere_triax.analysis.past_impingement docstring) written out here for one state with
scipy's brentq.  Units: mm, N, MPa."""

import math

import independent_model as ref
import numpy as np
from scipy.optimize import brentq

from sphere_triax.analysis.hardness_fit import Run

R0 = 0.5
KAPPA = 10000.0 / (3 * (1 - 2 * 0.3))  # 8333.33 MPa
V0 = 4 * math.pi * R0**3 / 3  # 0.5235988 mm^3
H_TRUE, BETA_TRUE = 182.2, 0.45
#: past impingement (0.19-0.28) to J_box ~ 0.5 (1:1:1 at 0.36)
STRAINS = np.concatenate([np.linspace(0.02, 0.16, 8), np.linspace(0.2, 0.36, 9)])


def reference_extended(r, r_imp, H, beta):
    """Eqs. (a)-(c) of the module docstring, written out here for one state (scalar)."""
    st = ref.solve_state(R0 - r_imp, (1, 1, 1), R0, H, KAPPA)
    V_imp = ref.body_volume(st.R, r_imp)
    J_imp = V_imp / V0
    Fr = st.F * r_imp
    P_imp = 2 * Fr.sum() / (3 * V_imp)  # virial of the six walls
    w_imp = Fr / Fr.sum()
    v_imp = 8 * np.prod(r_imp) / V0 - J_imp
    J_box = 8 * np.prod(r) / V0

    def p(J):
        return KAPPA / 2 * (1 / J - J)

    J = brentq(
        lambda J: J + v_imp * math.exp(-(p(J) - p(J_imp)) / (beta * H)) - J_box,
        1e-6,
        J_box,
        xtol=1e-15,
    )
    phi = 1 - (J_box - J) / v_imp
    P = p(J) + (1 - phi) * (P_imp - p(J_imp))
    w = (1 - phi) * w_imp + phi / 3
    return w * 3 * P * J * V0 / (2 * r)


def synthetic_run(rates, H, beta, strains):
    """FEM-like curve: the independent reference before impingement, Eqs. (a)-(c) after."""
    c = np.asarray(rates, float) / max(rates)
    s_imp = ref.impingement_strain(c, (1, 1, 1), R0, H, KAPPA, strains[-1])
    d = strains[:, None] * R0 * c
    F = np.array(
        [
            ref.solve_state(di, (1, 1, 1), R0, H, KAPPA).F
            if s < s_imp
            else reference_extended(R0 - di, R0 * (1 - s_imp * c), H, beta)
            for s, di in zip(strains, d, strict=True)
        ]
    )
    return Run(d, F, np.ones(3, bool), ":".join(f"{v:g}" for v in rates))
