"""A FEM-like curve past impingement, made without the package: the independent ball-in-box
reference (independent_model) before impingement, and after it the extended law's Eqs.
(a)-(d) (sphere_triax.analysis.past_impingement docstring) written out here for one state with
scipy's brentq, the deviator (d) step by step in plain Python.  Units: mm, N, MPa."""

import math

import independent_model as ref
import numpy as np
from scipy.optimize import brentq

from sphere_triax.analysis.hardness_fit import Run

R0 = 0.5
KAPPA = 10000.0 / (3 * (1 - 2 * 0.3))  # 8333.33 MPa
V0 = 4 * math.pi * R0**3 / 3  # 0.5235988 mm^3
H_TRUE, BETA_TRUE = 182.2, 0.45
#: the deviator of the flowing box (d): gamma, the material's G and yield stress
GAMMA_TRUE, SHEAR, YIELD = 0.3, 10000.0 / 2.6, 100.0
#: past impingement (0.19-0.28) to J_box ~ 0.5 (1:1:1 at 0.36)
STRAINS = np.concatenate([np.linspace(0.02, 0.16, 8), np.linspace(0.2, 0.36, 9)])


def reference_extended(r, r_imp, H, beta, s=(0.0, 0.0, 0.0), full=False):
    """Eqs. (a)-(d) of the module docstring, written out here for one state (scalar); s the
    deviatoric traction (MPa) of (d). ``full``: also (phi, J)."""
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
    w = (1 - phi) * w_imp + phi * (1 / 3 + np.asarray(s, float) / (3 * P))
    F = w * 3 * P * J * V0 / (2 * r)
    return (F, phi, J) if full else F


def _deviator(e, G, sy, J):
    """Capped elastic deviator of the box strain e (3,): 2 G dev(e), |s| <= sqrt(2/3) sy/J."""
    dev = [x - sum(e) / 3 for x in e]
    trial = [2 * G * x for x in dev]
    norm = math.sqrt(sum(t * t for t in trial))
    cap = math.sqrt(2 / 3) * sy / J
    return [t * min(1.0, cap / norm) if norm > 0 else 0.0 for t in trial]


def synthetic_run(rates, H, beta, strains, gamma=None, G=None, sy=None):
    """FEM-like curve: the independent reference before impingement, Eqs. (a)-(c) after, and
    with ``gamma`` the deviator (d) built up step by step from impingement: the box strain
    e_i grows by ln(r_prev/r) times the mean fill of the step, s = 2 gamma G dev(e) capped
    at sqrt(2/3) sy / J. The state without the deviator gives phi and J (s does not change
    them)."""
    c = np.asarray(rates, float) / max(rates)
    s_imp = ref.impingement_strain(c, (1, 1, 1), R0, H, KAPPA, strains[-1])
    d = strains[:, None] * R0 * c
    r_imp = R0 * (1 - s_imp * c)
    F, e, prev = [], [0.0, 0.0, 0.0], (r_imp, 0.0)
    for s, di in zip(strains, d, strict=True):
        if s < s_imp:
            F.append(ref.solve_state(di, (1, 1, 1), R0, H, KAPPA).F)
            continue
        r = R0 - di
        F0, phi, J = reference_extended(r, r_imp, H, beta, full=True)
        if gamma is None:
            F.append(F0)
            continue
        r_prev, phi_prev = prev
        e = [e[i] + math.log(r_prev[i] / r[i]) * (phi_prev + phi) / 2 for i in range(3)]
        prev = (r, phi)
        F.append(reference_extended(r, r_imp, H, beta, _deviator(e, gamma * G, sy, J)))
    return Run(d, np.array(F), np.ones(3, bool), ":".join(f"{v:g}" for v in rates))
