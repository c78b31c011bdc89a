r"""Constitutive laws as UFL expressions: compressible neo-Hookean elasticity and, on top of
it, von Mises perfect plasticity in the multiplicative finite-strain setting.

Units: MPa for moduli and stresses.

Elasticity (Simo 1992; Simo & Hughes 1998, Sec. 9.2), with :math:`J = \det F_e = \det F`
(plastic flow is isochoric) and the isochoric elastic left Cauchy-Green tensor
:math:`\bar b_e = J^{-2/3} F_e F_e^T`:

.. math::
   \psi = \tfrac{\kappa}{2}\Big[\tfrac12 (J^2 - 1) - \ln J\Big]
        + \tfrac{\mu}{2}\big(\operatorname{tr}\bar b_e - 3\big),
   \qquad
   \tau = \tfrac{\kappa}{2}(J^2 - 1)\,I + \mu\,\operatorname{dev}\bar b_e .

For small strains :math:`\mu` and :math:`\kappa = \lambda + 2\mu/3` are the Lame shear and bulk
moduli from E and nu. Without plasticity :math:`F_e = F` and this is the hyperelastic law.

Plasticity (Simo 1992, Box 9.1): the history is the plastic metric
:math:`G = \bar C_p^{-1} = J^{2/3} F^{-1} \bar b_e F^{-T}` (one symmetric tensor, identity in
the undeformed state), so the elastic trial state of a step is
:math:`\bar b_e^{tr} = J^{-2/3} F G_n F^T`. With :math:`s^{tr} = \mu\operatorname{dev}\bar b_e^{tr}`
and :math:`f^{tr} = \|s^{tr}\| - \sqrt{2/3}\,\sigma_y`, the closed-form radial return is

.. math::
   s = s^{tr}\,\min\Big(1, \frac{\sqrt{2/3}\,\sigma_y}{\|s^{tr}\|}\Big), \qquad
   \Delta\bar\varepsilon_p = \sqrt{2/3}\;\frac{\langle f^{tr}\rangle}{2\mu\, I_e},\quad
   I_e = \tfrac13\operatorname{tr}\bar b_e^{tr},

and :math:`\tau = \tfrac{\kappa}{2}(J^2 - 1) I + s`. The return lives in the compiled residual
(``ufl.conditional``), so ``ufl.derivative`` gives the exactly consistent tangent. After a
converged step the history becomes :math:`\bar b_e = s/\mu + x I` with x the real root of
:math:`\det(s/\mu + x I) = 1` (Cardano), which keeps :math:`\det\bar b_e = 1` exactly
(Simo's trace-preserving update drifts off it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import ufl

_SQRT_2_3 = math.sqrt(2.0 / 3.0)
#: The midpoint return leans to backward Euler for an elastic increment of the deviator
#: beyond about this many yield radii: alpha = 1/2 + x^2 / (2 (MIDPOINT_BLEND^2 + x^2)),
#: x = |d_s| / r. Near the contact pole a load step's increment reaches 10 r; there the
#: pure midpoint (alpha = 1/2) turns the stress too far, and Newton cycled (coarse
#: uniaxial, 20 sub-steps: 6 cut-backs). Measured there: 10 keeps the accuracy of 1/2
#: (42.79 against 42.84 N at strain 0.15, reference 42.80) and no cut-backs remain; 3 costs
#: accuracy (42.61 N), 20 brings cut-backs back. The blend's alpha - 1/2 = O(x^2) keeps
#: the local error O(h^3), i.e. second order.
MIDPOINT_BLEND = 10.0


@dataclass(frozen=True)
class NeoHookean:
    """Compressible neo-Hookean solid; E and mu, kappa in MPa.

    ``symbols`` may map "mu" and "kappa" to UFL constants that the forms use instead of the
    numbers (the solver passes fem.Constants, so that one compiled form serves every
    material)."""

    young: float
    poisson: float
    symbols: dict | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        if self.young <= 0:
            raise ValueError(f"young must be > 0, got {self.young}")
        if not -1.0 < self.poisson < 0.5:
            raise ValueError(f"poisson must be in (-1, 0.5), got {self.poisson}")

    @property
    def shear_modulus(self) -> float:
        return self.young / (2.0 * (1.0 + self.poisson))

    @property
    def lame_lambda(self) -> float:
        nu = self.poisson
        return self.young * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))

    @property
    def bulk_modulus(self) -> float:
        return self.young / (3.0 * (1.0 - 2.0 * self.poisson))

    @property
    def mu(self):
        """Shear modulus as used in forms (a symbol if bound, else the number)."""
        return self.symbols["mu"] if self.symbols else self.shear_modulus

    @property
    def kappa(self):
        return self.symbols["kappa"] if self.symbols else self.bulk_modulus

    def kirchhoff_volumetric(self, J):
        """J U'(J) of the volumetric energy U = kappa/2 [(J^2-1)/2 - ln J]."""
        return 0.5 * self.kappa * (J**2 - 1.0)

    def kirchhoff(self, F, G=None):
        """Kirchhoff stress; ``G`` is the plastic metric (None = identity, purely elastic)."""
        J = ufl.det(F)
        be = _isochoric_trial(F, G)
        return self.kirchhoff_volumetric(J) * ufl.Identity(3) + self.mu * ufl.dev(be)


def _isochoric_trial(F, G):
    J = ufl.det(F)
    FG = F if G is None else F * G
    return J ** (-2.0 / 3.0) * FG * F.T


@dataclass(frozen=True)
class J2Plasticity:
    """Von Mises perfect plasticity (no hardening) on a neo-Hookean solid; yield in MPa."""

    elastic: NeoHookean
    yield_stress: float
    symbols: dict | None = field(default=None, compare=False, repr=False)  # "sy"
    #: "kirchhoff": |dev tau| <= sqrt(2/3) sy (Simo's choice); "cauchy": |dev sigma| <= ...
    #: with sigma = tau / J, i.e. the Kirchhoff radius scaled by J (weaker under pressure).
    yield_measure: str = "kirchhoff"

    def __post_init__(self):
        if self.yield_stress <= 0:
            raise ValueError(f"yield_stress must be > 0, got {self.yield_stress}")
        if self.yield_measure not in ("kirchhoff", "cauchy"):
            raise ValueError(f"yield_measure must be kirchhoff or cauchy: {self.yield_measure}")

    def yield_radius(self, F):
        """Radius of the yield surface for the Kirchhoff deviator at F (MPa)."""
        radius = _SQRT_2_3 * self.sy
        return radius * ufl.det(F) if self.yield_measure == "cauchy" else radius

    @property
    def sy(self):
        return self.symbols["sy"] if self.symbols else self.yield_stress

    def _trial(self, F, G):
        mu = self.elastic.mu
        be_tr = _isochoric_trial(F, G)
        s_tr = mu * ufl.dev(be_tr)
        # |s_tr| is 0 in the undeformed state: the tiny regularisation keeps s_tr/|s_tr| and
        # its derivative finite there; it is 1e-12 of mu, far below any yield stress.
        norm = ufl.sqrt(ufl.inner(s_tr, s_tr) + (1e-12 * mu) ** 2)
        f_tr = norm - self.yield_radius(F)
        return be_tr, s_tr, norm, f_tr

    def deviator(self, F, G, F_start=None):
        """Return-mapped Kirchhoff deviator s at F, given the previous plastic metric G;
        ``F_start`` (the last converged F) only for the midpoint return."""
        if F_start is not None:
            return self._midpoint_return(F_start, F, G)[0]
        _, s_tr, norm, f_tr = self._trial(F, G)
        return ufl.conditional(ufl.gt(f_tr, 0.0), self.yield_radius(F) / norm, 1.0) * s_tr

    def kirchhoff(self, F, G, F_start=None):
        J = ufl.det(F)
        s = self.deviator(F, G, F_start)
        return self.elastic.kirchhoff_volumetric(J) * ufl.Identity(3) + s

    def yielding(self, F, G):
        """1 where the trial state lies outside the yield surface, else 0."""
        _, _, _, f_tr = self._trial(F, G)
        return ufl.conditional(ufl.gt(f_tr, 0.0), 1.0, 0.0)

    def plastic_strain_increment(self, F, G, F_start=None):
        if F_start is not None:
            return self._midpoint_return(F_start, F, G)[1]
        be_tr, _, _, f_tr = self._trial(F, G)
        mu_bar = self.elastic.mu * ufl.tr(be_tr) / 3.0
        return _SQRT_2_3 * ufl.max_value(f_tr, 0.0) / (2.0 * mu_bar)

    def _midpoint_return(self, F_start, F, G):
        r"""Deviator and plastic strain increment of the convected midpoint return.

        Radial return takes the flow direction at the end of the step, which makes the load
        step's error first order wherever the stress turns within a step. The generalized
        midpoint rule (Ortiz & Popov 1985; Simo & Govindjee 1991), here with the
        consistency condition at the step's end, takes it from a mean of the start and end
        stresses,

        .. math:: s = s^{tr} - 2\bar\mu\,\Delta\gamma\,
                  \frac{(1-\alpha) s_0 + \alpha s}{\|(1-\alpha) s_0 + \alpha s\|},
                  \qquad \|s\| = r,

        which for :math:`\alpha = 1/2` is second-order accurate along a smooth path;
        :math:`\alpha = 1` is radial return. (Simo & Govindjee show B-stability for
        :math:`\alpha \ge 1/2` with the consistency condition at :math:`t_{n+\alpha}`;
        here it is enforced at the end and alpha varies with the state, so their result
        is a guide, not a proof.)
        The start deviator is convected to the end configuration,
        :math:`s_0 = \operatorname{dev}(\bar f s_n \bar f^T) = s^{tr} - d_s` with the
        elastic increment :math:`d_s = \mu I_n \operatorname{dev}(\bar f \bar f^T)`,
        :math:`\bar f = (J/J_n)^{-1/3} F F_n^{-1}`, :math:`I_n = \operatorname{tr}\bar
        b_{e,n}/3`. With :math:`c = 2\bar\mu\Delta\gamma / \|(1-\alpha) s_0 + \alpha s\|`,
        :math:`s = (s^{tr} - (1-\alpha) c\, s_0)/(1 + \alpha c)` and the yield condition is
        a quadratic in c, solved in closed form.

        - :math:`\alpha = 1/2 + x^2 / (2(B^2 + x^2))`, :math:`x = \|d_s\|/r`,
          B = :data:`MIDPOINT_BLEND`: 1/2 up to O(x^2), backward Euler for huge increments.
        - A point that starts inside the surface (elastic or unloaded) takes the radial
          return: its one switching step is O(h^2) wrong, as each midpoint step is O(h^3),
          so the global error stays second order. Which points start inside is read off
          the start state (a plastic step leaves the deviator on the surface to rounding),
          so the choice does not change within Newton; an exact switching point would have
          an infinite slope for a path that grazes the surface.
        - Where the step reverses the stress (:math:`p = s^{tr}:s_0/r^2 < 0`) alpha is
          at least :math:`(1/2 - p)/(1 - p)`, and where the convected start lies outside
          the surface at least :math:`\|s_0\|/(r + \|s_0\|)`: the quadratic then has
          exactly one positive root, away from a double one. The first happens only far
          from equilibrium (Newton's first iterates, increments of many yield radii). The
          second also in converged steps: convection changes the norm at first order in
          the step (in tension \|s_0\| > r at every step), so there alpha - 1/2 = O(h),
          which still leaves the local error O(h^3). Taking the max keeps the law
          continuous, where a switch to the radial return made Newton cycle.

        All of it is UFL, so the tangent from ``ufl.derivative`` stays consistent."""
        mu = self.elastic.mu
        r = self.yield_radius(F)
        be_tr, s_tr, norm, f_tr = self._trial(F, G)
        J, J_n = ufl.det(F), ufl.det(F_start)
        be_n = J_n ** (-2.0 / 3.0) * F_start * G * F_start.T  # the start's b_e
        ff = (J / J_n) ** (-2.0 / 3.0) * F * ufl.inv(F_start.T * F_start) * F.T  # f f^T
        d_s = mu * (ufl.tr(be_n) / 3.0) * ufl.dev(ff)
        s_0 = s_tr - d_s
        start_norm2 = mu**2 * ufl.inner(ufl.dev(be_n), ufl.dev(be_n))
        on_surface = ufl.ge(start_norm2, (1.0 - 1e-6) * self.yield_radius(F_start) ** 2)
        # alpha: 1/2, raised smoothly for large increments, and (continuously, by max)
        # as far as the closed form needs: hb <= -r^2/2 for a reversing step (p < 0), and
        # a <= 0 (so that disc >= hb^2) where the convected start lies outside the surface
        x2 = ufl.inner(d_s, d_s) / r**2
        p = ufl.inner(s_tr, s_0) / r**2
        p_rev = ufl.min_value(p, 0.0)  # (1/2 - p_rev)/(1 - p_rev) is 1/2 unless p < 0
        n_0 = ufl.sqrt(ufl.inner(s_0, s_0) + (1e-12 * mu) ** 2)
        al = ufl.max_value(
            0.5 + 0.5 * x2 / (MIDPOINT_BLEND**2 + x2),
            ufl.max_value((0.5 - p_rev) / (1.0 - p_rev), n_0 / (r + n_0)),
        )
        # a c^2 + 2 hb c + d = 0 with hb <= -r^2/2, a <= 0 and d > 0 on the plastic branch:
        # the positive root, in cancellation-free form. d is floored at 0 so that the
        # unselected elastic branch stays finite too (sqrt argument >= r^4/4, 1 + al c >= 1),
        # and no 0 * inf reaches the tangent if a conditional is ever evaluated as a blend
        a = (1.0 - al) ** 2 * n_0**2 - al**2 * r**2
        hb = -((1.0 - al) * p * r**2 + al * r**2)
        d = ufl.max_value(norm**2 - r**2, 0.0)
        c = d / (-hb + ufl.sqrt(hb**2 - a * d))
        s_mid = (s_tr - (1.0 - al) * c * s_0) / (1.0 + al * c)
        plastic = ufl.gt(f_tr, 0.0)
        s = ufl.conditional(plastic, ufl.conditional(on_surface, s_mid, (r / norm) * s_tr), s_tr)
        # |s_tr - s| = 2 mu_bar dgamma and d(eps_p) = sqrt(2/3) dgamma
        mu_bar = mu * ufl.tr(be_tr) / 3.0
        flow = s_tr - s
        size = ufl.sqrt(ufl.inner(flow, flow) + (1e-12 * mu) ** 2) - 1e-12 * mu
        dep = ufl.conditional(plastic, _SQRT_2_3 * size / (2.0 * mu_bar), 0.0)
        return s, dep

    def updated_metric(self, F, G, F_start=None):
        """Plastic metric after the step, from det(s/mu + x I) = 1 solved in closed form."""
        A = self.deviator(F, G, F_start) / self.elastic.mu
        # det(A + xI) = x^3 + p x + det A for traceless A, p = -tr(A^2)/2 <= 0; set it to 1:
        # x^3 + p x + q = 0, q = det A - 1 < 0. One real root (Cardano), written so that no
        # cube root of a negative number and no cancellation occur: u1 u2 = -p^3/27 >= 0.
        p = -0.5 * ufl.tr(A * A)
        q = ufl.det(A) - 1.0
        u1 = -0.5 * q + ufl.sqrt(0.25 * q**2 + p**3 / 27.0)
        u2 = -(p**3) / 27.0 / u1
        x = u1 ** (1.0 / 3.0) + u2 ** (1.0 / 3.0)
        be = A + x * ufl.Identity(3)
        Finv = ufl.inv(F)
        return ufl.det(F) ** (2.0 / 3.0) * Finv * be * Finv.T


def first_piola(kirchhoff, F):
    """P = tau F^{-T}: the stress paired with Grad(v) in the reference configuration."""
    return kirchhoff * ufl.inv(F).T


def von_mises(kirchhoff, F):
    """Cauchy von Mises stress sqrt(3/2) |dev sigma|, sigma = tau / J."""
    sigma = kirchhoff / ufl.det(F)
    return ufl.sqrt(1.5 * ufl.inner(ufl.dev(sigma), ufl.dev(sigma)))


def material_from_scene(scene, symbols: dict | None = None) -> NeoHookean | J2Plasticity:
    """The scene's law; with ``symbols`` ("mu", "kappa", "sy" -> UFL constants) bound."""
    elastic = NeoHookean(scene.material.young, scene.material.poisson, symbols)
    if scene.material.yield_stress is None:
        return elastic
    return J2Plasticity(elastic, scene.material.yield_stress, symbols, scene.material.yield_measure)
