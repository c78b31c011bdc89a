"""The linear solver is a swappable part: MUMPS LU and GMRES + GAMG (with the rigid-body
near-nullspace) give the same Newton solution."""

from __future__ import annotations

import numpy as np

from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate


def test_gamg_matches_mumps():
    """Both solve the same Newton systems: the forces agree to the Newton tolerance
    (rtol 1e-10; GMRES to 1e-10 relative) - 1e-7 relative leaves room for the inexact
    linear solves changing the iterates, not the converged answer."""
    forces = {}
    for ls in ("mumps", "gamg"):
        scene = scene_from_dict(
            {
                "material": {"yield_stress": 100.0},
                "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": 0.04, "steps": 2},
                "mesh": {"size": 0.15, "pole_size": 0.15},
                "solver": {"linear_solver": ls},
            }
        )
        outcome, _ = simulate(scene)
        assert outcome.completed, (ls, outcome.message)
        forces[ls] = np.array([r.force for r in outcome.records])
    scale = np.abs(forces["mumps"]).max()
    assert np.abs(forces["gamg"] - forces["mumps"]).max() <= 1e-7 * scale
