"""The linear solver is a swappable part: MUMPS LU and GMRES + GAMG (with the rigid-body
near-nullspace) give the same Newton solution."""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from sphere_triax.scene import scene_from_dict
from sphere_triax.simulation import simulate


def test_gamg_matches_mumps():
    """Both solve the same Newton systems: the forces agree to what Newton's tolerance
    leaves (the defaults: snes_atol 1e-6 N, snes_rtol 1e-8, which move forces of ~10 N by
    ~1e-9 relative; GMRES to ksp_rtol 1e-10) - 1e-7 relative leaves room for the inexact
    linear solves changing the iterates, not the converged answer."""
    forces = {}
    for ls in ("mumps", "gamg"):
        scene = scene_from_dict(
            {
                "material": {"yield_stress": 100.0},
                "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": 0.04, "steps": 2},
                "mesh": {"size": 0.15, "pole_size": 0.15},
                "newton": {"linear_solver": ls},
            }
        )
        outcome, _ = simulate(scene)
        assert outcome.completed, (ls, outcome.message)
        forces[ls] = np.array([r.force for r in outcome.records])
    scale = np.abs(forces["mumps"]).max()
    assert np.abs(forces["gamg"] - forces["mumps"]).max() <= 1e-7 * scale


def _tiny_elastic_scene(linear_solver: str):
    return scene_from_dict(
        {
            "loading": {"rates": [1.0, 1.0, 1.0], "final_strain": 0.01, "steps": 1},
            "mesh": {"size": 0.2, "pole_size": 0.2},
            "newton": {"linear_solver": linear_solver},
        }
    )


def test_auto_picks_by_size_and_records_the_choice(shared_tmp, monkeypatch):
    """'auto' (the default) resolves from the dof count, the law and the process count;
    the run records what it used, and GAMG gets its near-nullspace."""
    import json

    from sphere_triax import newton

    assert scene_from_dict({}).newton.linear_solver == "auto"
    ranks = min(MPI.COMM_WORLD.size, 2)
    outcome, problem = simulate(_tiny_elastic_scene("auto"), shared_tmp / "small")
    MPI.COMM_WORLD.barrier()  # run.json is written on rank 0
    assert outcome.completed
    assert problem.num_dofs() < newton.GAMG_ABOVE_DOFS[("elastic", ranks)]
    # MUMPS factorises the default (symmetric) tangent as LDL^T
    assert problem.newton.linear_solver == "mumps"
    assert problem.newton.options["pc_type"] == "cholesky"
    assert json.loads((shared_tmp / "small" / "run.json").read_text())["linear_solver"] == "mumps"

    monkeypatch.setitem(newton.GAMG_ABOVE_DOFS, ("elastic", 1), 10)
    monkeypatch.setitem(newton.GAMG_ABOVE_DOFS, ("elastic", 2), 10)
    outcome, problem = simulate(_tiny_elastic_scene("auto"), shared_tmp / "large")
    MPI.COMM_WORLD.barrier()
    assert outcome.completed
    assert problem.newton.linear_solver == "gamg" and problem.newton.options["pc_type"] == "gamg"
    assert problem.newton.A.getNearNullSpace() is not None
    assert json.loads((shared_tmp / "large" / "run.json").read_text())["linear_solver"] == "gamg"
    # a named solver is never overridden
    _, problem = simulate(_tiny_elastic_scene("mumps"))
    assert problem.newton.linear_solver == "mumps"


def test_choose_linear_solver_by_law_and_ranks():
    """The table is indexed by law and min(ranks, 2); names pass through."""
    from sphere_triax.newton import GAMG_ABOVE_DOFS, choose_linear_solver

    for law, plastic in (("elastic", False), ("plastic", True)):
        for ranks in (1, 2, 64):
            above = GAMG_ABOVE_DOFS[(law, min(ranks, 2))]
            assert choose_linear_solver("auto", above, plastic, ranks) == "mumps"
            assert choose_linear_solver("auto", above + 1, plastic, ranks) == "gamg"
            assert choose_linear_solver("mumps", 10 * above, plastic, ranks) == "mumps"
            assert choose_linear_solver("gamg", 10, plastic, ranks) == "gamg"
