"""The return map at homogeneous deformations, against values derived by hand."""

from __future__ import annotations

import numpy as np
import pytest

from material_point import MaterialPoint
from sphere_triax.material import J2Plasticity, NeoHookean

E, NU, SY = 1.0e4, 0.3, 100.0
MU = E / (2 * (1 + NU))  # 3846.15 MPa
KAPPA = E / (3 * (1 - 2 * NU))  # 8333.33 MPa


def von_mises(tau):
    s = tau - np.trace(tau) / 3 * np.eye(3)
    return np.sqrt(1.5 * np.sum(s * s))


def isochoric_stretch(lam):
    return np.diag([lam, lam**-0.5, lam**-0.5])


def test_neo_hookean_homogeneous_values():
    """F = diag(a, 1, 1): J = a, b_bar = a^(-2/3) diag(a^2, 1, 1),
    tau = kappa/2 (a^2 - 1) I + mu a^(-2/3) (diag(a^2, 1, 1) - (a^2 + 2)/3 I)."""
    a = 1.05
    p = MaterialPoint(NeoHookean(E, NU))
    tau = p.stress(np.diag([a, 1.0, 1.0]))
    dev = a ** (-2 / 3) * (np.diag([a**2, 1, 1]) - (a**2 + 2) / 3 * np.eye(3))
    expected = KAPPA / 2 * (a**2 - 1) * np.eye(3) + MU * dev
    assert np.allclose(tau, expected, rtol=1e-12, atol=1e-9)


def test_undeformed_state_is_stress_free_and_finite():
    p = MaterialPoint(J2Plasticity(NeoHookean(E, NU), SY))
    tau = p.stress(np.eye(3))
    assert np.all(np.isfinite(tau)) and np.allclose(tau, 0.0, atol=1e-12)


def test_isochoric_uniaxial_path_plateaus_at_yield():
    """F = diag(l, l^-1/2, l^-1/2) keeps J = 1, so the pressure stays 0 and, while elastic,
    tau_11 - tau_22 = mu (l^2 - 1/l) (b_bar = diag(l^2, 1/l, 1/l)); the von Mises stress of
    this uniaxial deviator is |tau_11 - tau_22|. Yield where mu (l^2 - 1/l) = sy, at
    l_y = 1.00868 (Newton on the cubic below). After yield, perfect plasticity: von Mises
    = sy exactly, and the equivalent plastic strain grows like ln(l / l_y)."""
    law = J2Plasticity(NeoHookean(E, NU), SY)
    p = MaterialPoint(law)
    lam_y = 1.0
    for _ in range(30):
        lam_y -= (MU * (lam_y**2 - 1 / lam_y) - SY) / (MU * (2 * lam_y + lam_y**-2))
    stretches = np.linspace(1.0, 1.10, 101)[1:]
    for lam in stretches:
        tau = p.stress(isochoric_stretch(lam))
        G, ep = p.commit()
        assert abs(np.trace(tau)) < 1e-9 * MU  # J = 1: no pressure
        assert abs(np.linalg.det(G) - 1.0) < 1e-12  # plastic flow is isochoric
        if lam < lam_y - 1e-9:
            assert von_mises(tau) == pytest.approx(MU * (lam**2 - 1 / lam), rel=1e-12)
            assert ep == 0.0
        else:
            assert von_mises(tau) == pytest.approx(SY, rel=1e-12)
    # On this proportional path the plastic log strain is ln(l / l_y) once the elastic
    # stretch sits on the yield surface. Simo's flow rule acts on b_e (Lie derivative, scaled
    # by tr(b_e)/3), not on log strains: the two agree to first order in the elastic strain
    # ln(l_y) = sy / (3 mu) = 0.0087, so the relative difference is O(ln l_y) (0.91 % seen).
    assert ep == pytest.approx(np.log(stretches[-1] / lam_y), rel=1.5 * np.log(lam_y))


def test_elastic_unloading_after_yield_is_linear_in_b():
    """Back from l = 1.05 to l = 1.04 the response is elastic: the deviator changes by the
    neo-Hookean law from the frozen plastic metric, von Mises drops below sy."""
    law = J2Plasticity(NeoHookean(E, NU), SY)
    p = MaterialPoint(law)
    for lam in np.linspace(1.0, 1.05, 51)[1:]:
        p.stress(isochoric_stretch(lam))
        p.commit()
    _, ep_before = p.commit()
    G_frozen = p.G.x.array[:9].reshape(3, 3).copy()
    tau = p.stress(isochoric_stretch(1.04))
    _, ep_after = p.commit()
    assert von_mises(tau) < SY
    assert ep_after == pytest.approx(ep_before, abs=1e-14)
    # b_e = F G F^T with the frozen G: check the deviator against mu dev(b_e)
    F = isochoric_stretch(1.04)
    be = F @ G_frozen @ F.T
    assert np.allclose(tau, MU * (be - np.trace(be) / 3 * np.eye(3)), atol=1e-9)


@pytest.mark.parametrize("measure", ["kirchhoff", "cauchy"])
def test_yield_measure_bounds_the_named_stress(measure):
    """Compression with volume loss, F = diag(0.93, 0.99, 0.99) (J = 0.9115), loaded in 20
    steps (proportional: the return is exact): the von Mises value of the named stress sits
    on sy, i.e. tau's at sy (Kirchhoff) or at J sy (Cauchy, sigma = tau / J)."""
    law = J2Plasticity(NeoHookean(E, NU), SY, yield_measure=measure)
    p = MaterialPoint(law)
    for t in np.linspace(0.0, 1.0, 21)[1:]:
        F = np.diag([1 - 0.07 * t, 1 - 0.01 * t, 1 - 0.01 * t])
        tau = p.stress(F)
        p.commit()
    J = np.linalg.det(F)
    assert J < 0.92
    expected = SY * (J if measure == "cauchy" else 1.0)
    assert von_mises(tau) == pytest.approx(expected, rel=1e-10)
    assert von_mises(tau / J) == pytest.approx(SY / J if measure == "kirchhoff" else SY, rel=1e-10)
