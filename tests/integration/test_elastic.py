"""Elastic verification: the symmetry of 1:1:1 loading (Hertz: tests/regression/test_hertz.py)."""

from __future__ import annotations

import numpy as np

from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate


def _triaxial(pole_size):
    scene = scene_from_dict(
        {
            "loading": {"rates": [1.0, 1.0, 1.0], "output_strains": [0.005, 0.01, 0.02]},
            "mesh": {"size": 0.1, "pole_size": pole_size, "pole_radius": 0.15},
        }
    )
    outcome, _ = simulate(scene)
    assert outcome.completed, outcome.message
    return np.array([r.force for r in outcome.records[1:]])


def test_triaxial_elastic_forces_equal_within_mesh_error():
    """1:1:1 on an unstructured octant: the three poles see different meshes, so the wall
    forces differ by discretisation error only. Its size is estimated by the change of
    each force when the pole elements are halved (0.02 -> 0.01 mm); on the finer mesh the
    walls must agree within that change (the finer mesh's own error is smaller) and
    within 1 % (measured 0.16-0.63 %)."""
    coarse, fine = _triaxial(0.02), _triaxial(0.01)
    mean = fine.mean(axis=1)
    spread = (fine.max(axis=1) - fine.min(axis=1)) / mean
    change = np.abs(fine - coarse).max(axis=1) / mean
    assert np.all(spread <= change), (spread, change)
    assert np.all(spread < 0.01), spread
