"""Elastic verification against Hertz at the pole of one wall: a 94k-dof run, minutes at
two ranks, so in the slow tier (marker ``slow``, ``make test-slow``)."""

from __future__ import annotations

import numpy as np
import pytest

from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate

pytestmark = pytest.mark.slow

E, NU, R0 = 1.0e4, 0.3, 0.5
HERTZ_STRAINS = [0.0005, 0.001, 0.0015, 0.002, 0.003]


def hertz_force(d):
    """Rigid flat on an elastic sphere: F = 4/3 E/(1 - nu^2) sqrt(R0) d^(3/2)."""
    return 4.0 / 3.0 * E / (1.0 - NU**2) * np.sqrt(R0) * d**1.5


@pytest.fixture(scope="module")
def hertz_run():
    # Mesh from benchmarks/hertz_mesh_study.py (results in benchmarks/results/hertz.md): the
    # contact radius a = sqrt(R0 d) is 11 to 27 pole elements wide; penalty penetration is
    # below 0.13 % of d (0.2 % on F): the ratio is the finite-sphere effect plus mesh error.
    scene = scene_from_dict(
        {
            "loading": {"rates": [0, 0, 1.0], "walls": ["z"], "output_strains": HERTZ_STRAINS},
            # the study's mesh: without the patch zone (the Hertz patch is the pole zone)
            "mesh": {"size": 0.06, "pole_size": 0.002, "pole_radius": 0.1,
                     "patch_refinement": False},
        }
    )  # fmt: skip
    outcome, _ = simulate(scene)
    assert outcome.completed, outcome.message
    d = np.array([r.displacement[2] for r in outcome.records[1:]])
    force = np.array([r.force[2] for r in outcome.records[1:]])
    pen = np.array([r.max_penetration for r in outcome.records[1:]])
    area = np.array([r.contact_area[2] for r in outcome.records[1:]])
    return d, force, pen, area


def test_hertz_within_three_percent(hertz_run):
    d, force, _, _ = hertz_run
    ratio = force / hertz_force(d)
    assert np.all(np.abs(ratio - 1.0) <= 0.03), ratio


def test_hertz_ratio_tends_to_one(hertz_run):
    """The finite sphere is stiffer than the half-space by a term ~ a/R0 = sqrt(d/R0): the
    centre, a distance R0 below the contact, is not a 'distant point'. A line through
    ratio(sqrt(d/R0)) must extrapolate to 1 at d = 0 (within 1 %, the mesh error at the
    smallest d), with a slope below the half-space bound 1.5 (4/3)(3 - 2 nu)/(2 pi (1 - nu))
    = 1.09 (Boussinesq displacement at depth R0 added to d)."""
    d, force, pen, _ = hertz_run
    ratio = force / hertz_force(d)
    slope, intercept = np.polyfit(np.sqrt(d / R0), ratio, 1)
    bound = 1.5 * (4.0 / 3.0) * (3 - 2 * NU) / (2 * np.pi * (1 - NU))
    assert abs(intercept - 1.0) < 0.01, (intercept, slope)
    assert 0.0 < slope < bound, (intercept, slope)
    assert np.all(np.diff(ratio) > 0)
    assert np.all(pen < 2e-3 * d)  # penalty error on d below 0.2 % (0.3 % on F)


def test_hertz_contact_area(hertz_run):
    """The measured contact area (curves column A_z) against Hertz's pi a^2 = pi R0 d. The
    patch edge is resolved by the quadrature points of the pole facets: measured 1.2-3.8 %
    below (a ring of facets is 0.002 mm on a = 0.016-0.027 mm), no trend to exceed 5 %."""
    d, _, _, area = hertz_run
    ratio = area / (np.pi * R0 * d)
    assert np.all(np.abs(ratio - 1.0) <= 0.05), ratio
