"""Newton's convergence stated relative to the load (newton.force_rtol).

The reference is the same run converged to the default absolute tolerance (1e-6 N, which
moves the forces by ~1e-9): the relative test must save iterations and must not move the
forces by more than the accuracy it is set to buy."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import coarse_1_1_1
from sphere_triax.simulation import simulate


@pytest.fixture(scope="module")
def runs():
    out = {}
    for tol in (0.0, 1e-4):
        outcome, _ = simulate(coarse_1_1_1(force_rtol=tol))
        assert outcome.completed
        out[tol] = outcome
    return out


def test_relative_tolerance_saves_iterations(runs):
    """At 1e-4 of the wall force Newton stops before the last iteration of the quadratic
    tail (residual ~1e-4 N -> ~1e-9 N) in most sub-steps: at least one iteration fewer per
    two of the 12 sub-steps than at atol = 1e-6 N, and fewer in every reported interval."""
    its = {t: [r.newton_iterations for r in o.records[1:]] for t, o in runs.items()}
    assert sum(its[1e-4]) <= sum(its[0.0]) - 12 // 2, its
    assert all(a < b for a, b in zip(its[1e-4], its[0.0], strict=True)), its


def test_relative_tolerance_keeps_the_forces(runs):
    """The forces move by less than 1e-3 relative (10x the tolerance: a nodal residual r
    moves a wall force by a few r) at every reported strain, and not by exactly 0 (the
    setting acts)."""
    tight = np.array([r.force for r in runs[0.0].records[1:]])
    loose = np.array([r.force for r in runs[1e-4].records[1:]])
    rel = np.abs(loose - tight) / np.abs(tight)
    assert np.max(rel) < 1e-3, rel
    assert np.max(rel) > 0.0
