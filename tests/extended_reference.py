"""A FEM-like curve past impingement, made without the package: the independent ball-in-box
reference (independent_model) before the onset, and after it the extended law's Eqs. (a)-(c)
and the onset rule (4) (sphere_triax.analysis.past_impingement docstring) written out here
for one state with scipy's brentq, the deviator (6) step by step in plain Python.
Units: mm, N, MPa."""

import math

import numpy as np
from scipy.optimize import brentq

import independent_model as ref
from sphere_triax.analysis.hardness_fit import Run

R0 = 0.5
KAPPA = 10000.0 / (3 * (1 - 2 * 0.3))  # 8333.33 MPa
V0 = 4 * math.pi * R0**3 / 3  # 0.5235988 mm^3
#: H and the box-confinement curve (a): void amplitude A, void pressure scale b
H_TRUE, A_TRUE, B_TRUE = 182.2, 0.65, 0.33
#: the deviator of the flowing box (6): gamma, the material's G and yield stress
GAMMA_TRUE, SHEAR, YIELD = 0.25, 10000.0 / 2.6, 100.0
#: past impingement (0.19-0.28) to J_box ~ 0.5 (1:1:1 at 0.36)
STRAINS = np.concatenate([np.linspace(0.02, 0.16, 8), np.linspace(0.2, 0.36, 9)])


def p(J):
    """Neo-Hookean mean pressure kappa/2 (1/J - J)."""
    return KAPPA / 2 * (1 / J - J)


def box_J(r):
    return 8 * float(np.prod(r)) / V0


def paper_state(r, H):
    """The reference's truncated sphere at half-widths r: J = V/V0, virial P, split w."""
    st = ref.solve_state(R0 - np.asarray(r, float), (1, 1, 1), R0, H, KAPPA)
    V = ref.body_volume(st.R, r)
    Fr = st.F * np.asarray(r, float)
    return V / V0, 2 * Fr.sum() / (3 * V), Fr / Fr.sum()


def confined_J(J_box, A, b, H):
    """(a): the root J of J + A exp(-p(J) / (b H)) = J_box."""
    return brentq(lambda J: J + A * math.exp(-p(J) / (b * H)) - J_box, 1e-6, J_box, xtol=1e-15)


def reference_onset(rates, H, A, b, strains):
    """(4) on the proportional path d = s R0 rates / max(rates) sampled at ``strains``:
    the search points are s_imp / 2, the samples between, s_imp; the first where p(J_c)
    exceeds the paper's P, the difference linear (in s) from the point before.
    Returns (s_on, rule, s_imp)."""
    c = np.asarray(rates, float) / max(rates)
    s_imp = ref.impingement_strain(c, (1, 1, 1), R0, H, KAPPA, strains[-1])
    pts = [s_imp / 2] + [s for s in strains if s_imp / 2 < s < s_imp] + [s_imp]

    def diff(s):
        r = R0 * (1 - s * c)
        return p(confined_J(box_J(r), A, b, H)) - paper_state(r, H)[1]

    prev = None
    for i, s in enumerate(pts):
        g = diff(s)
        if g > 0:
            if i == 0:
                return s, "window_start", s_imp
            s_prev, g_prev = prev
            return s_prev + g_prev / (g_prev - g) * (s - s_prev), "crossing", s_imp
        prev = (s, g)
    return s_imp, "impingement", s_imp


def reference_extended(r, r_on, H, A, b, s=(0.0, 0.0, 0.0), full=False):
    """Eqs. (a)-(c) of the module docstring, written out here for one state (scalar), from
    the onset half-widths r_on; s the deviatoric traction (MPa) of (6). ``full``: also
    (phi, J_c)."""
    _, P_on, w_on = paper_state(r_on, H)
    Jb_on = box_J(r_on)
    Jc_on = confined_J(Jb_on, A, b, H)
    v_on = Jb_on - Jc_on
    Jb = box_J(r)
    J = confined_J(Jb, A, b, H)
    phi = 1 - (Jb - J) / v_on
    P = p(J) + (1 - phi) * (P_on - p(Jc_on))
    w = (1 - phi) * w_on + phi * (1 / 3 + np.asarray(s, float) / (3 * P))
    F = w * 3 * P * J * V0 / (2 * np.asarray(r, float))
    return (F, phi, J) if full else F


def _deviator(e, G, sy, J):
    """Capped elastic deviator of the box strain e (3,): 2 G dev(e), |s| <= sqrt(2/3) sy/J."""
    dev = [x - sum(e) / 3 for x in e]
    trial = [2 * G * x for x in dev]
    norm = math.sqrt(sum(t * t for t in trial))
    cap = math.sqrt(2 / 3) * sy / J
    return [t * min(1.0, cap / norm) if norm > 0 else 0.0 for t in trial]


def synthetic_run(rates, H, A, b, strains, gamma=None, G=None, sy=None):
    """FEM-like curve: the independent reference up to the onset (4), Eqs. (a)-(c) after,
    and with ``gamma`` the deviator (6) built up step by step from the onset: the box strain
    e_i grows by ln(r_prev/r) times the mean fill of the step, s = 2 gamma G dev(e) capped
    at sqrt(2/3) sy / J. The state without the deviator gives phi and J (s does not change
    them)."""
    c = np.asarray(rates, float) / max(rates)
    s_on, _, _ = reference_onset(rates, H, A, b, strains)
    d = strains[:, None] * R0 * c
    r_on = R0 * (1 - s_on * c)
    F, e, prev = [], [0.0, 0.0, 0.0], (r_on, 0.0)
    for s, di in zip(strains, d, strict=True):
        if s <= s_on:
            F.append(ref.solve_state(di, (1, 1, 1), R0, H, KAPPA).F)
            continue
        r = R0 - di
        F0, phi, J = reference_extended(r, r_on, H, A, b, full=True)
        if gamma is None:
            F.append(F0)
            continue
        r_prev, phi_prev = prev
        e = [e[i] + math.log(r_prev[i] / r[i]) * (phi_prev + phi) / 2 for i in range(3)]
        prev = (r, phi)
        F.append(reference_extended(r, r_on, H, A, b, _deviator(e, gamma * G, sy, J)))
    return Run(d, np.array(F), np.ones(3, bool), ":".join(f"{v:g}" for v in rates))
