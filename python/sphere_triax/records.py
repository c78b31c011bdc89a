"""The plain state of a run, shared by the stepping (stepping.py), which makes it, and the
checkpoint (checkpoint.py), which stores and restores it: the problem's evolving fields
(:class:`ProblemState`), one reported step (:class:`StepRecord`) and where the load stepping
stands between two sub-steps (:class:`LoadingState`). Plain dataclasses of numbers and numpy
arrays. Units: mm, N, s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ProblemState:
    """Everything that evolves during a run, as plain arrays (local to this rank)."""

    time: float
    arrays: dict[str, np.ndarray]


@dataclass
class StepRecord:
    """One reported state of the particle (full-particle forces, N; displacements, mm)."""

    step: int
    time: float
    displacement: np.ndarray  # d_x, d_y, d_z
    force: np.ndarray  # F_x, F_y, F_z
    newton_iterations: int  # summed over the sub-steps since the previous record
    substeps: int
    cutbacks: int
    volume_ratio: float
    max_penetration: float  # at the surface nodes
    mean_penetration: float  # force-weighted, at the quadrature points the penalty acts on
    wall_time: float
    free_surface_fraction: float
    plastic_volume_fraction: float  # volume fraction that flowed in the last sub-step
    coalesced: dict[str, bool]  # connected plastic zones, see plastic_zones.py
    # Richardson (stepping.richardson): extrapolated forces and the estimated error of
    # ``force`` (force_estimate - force); None for a plain run
    force_estimate: np.ndarray | None = None
    force_error: np.ndarray | None = None
    # the truncated-sphere model's assumptions, measured: contact area of each
    # wall (mm^2, full particle), and the free surface's best-fit radius about the centre
    # and the RMS deviation from it (mm; NaN once no free surface is left)
    contact_area: np.ndarray | None = None
    free_radius: float = float("nan")
    free_radius_spread: float = float("nan")
    #: Newton iterations since the previous record that the run did not keep: its failed
    #: (cut-back) attempts, and the converged sub-steps an interval retry discarded; the
    #: work ``newton_iterations`` (the kept sub-steps only) leaves out
    failed_iterations: int = 0


@dataclass
class LoadingState:
    """Where the load stepping stands between two sub-steps: with the problem's fields, all
    that the next sub-step depends on (a checkpoint holds it; checkpoint.py)."""

    step: int  # the reported interval in progress (1 = the first; len(report) + 1 = done)
    time: float  # the converged time, s
    dt: float | None  # the next sub-step, s (None before the first)
    #: inside the interval: its start (sub-step clamp, predictor reset at a reversal) is
    #: done and the counters below are its own; False: the interval has not started
    started: bool = False
    newton_iterations: int = 0  # since the last record
    substeps: int = 0
    cutbacks: int = 0
    previous: ProblemState | None = None  # the converged state before, for the predictor
    wall_time: float = 0.0  # elapsed run time, s
    failed_iterations: int = 0  # since the last record (StepRecord.failed_iterations)
    #: (|F(t) - F(t - dt)| / dt, t - dt / 2, g) of the last converged sub-step (N/s, the
    #: wall forces as a vector; s; -): the force rate, the time it belongs to and the growth
    #: g that step_policies.stiffening measured with it, for stepping.stiffening_limit
    #: (StiffeningControl.last); None before the first sub-step and after a reversal
    force_rate: tuple[float, float, float] | None = None


__all__ = ["LoadingState", "ProblemState", "StepRecord"]
