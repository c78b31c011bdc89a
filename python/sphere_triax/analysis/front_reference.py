"""The front's reference forces per loading and its step-convergence series (see
sphere_triax.analysis.front for how the reference is chosen). Units: mm, N, MPa, s."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from sphere_triax.runs.ledger import RunRecord
from sphere_triax.runs.spec import Run as SweepRun
from sphere_triax.runs.spec import Spec as Sweep
from sphere_triax.scene import Scene

RunResult = RunRecord


def substep_counts(scene: Scene, strains) -> list[tuple[tuple[int, ...], str]]:
    """Sub-steps per reported interval of each run a scene makes (as stepping.py splits
    them): [(counts, "fine")] for a plain run, and (counts of 2h, "coarse") too for
    Richardson (its fine run refines the coarse one twice)."""
    h = scene.stepping.max_strain_increment
    lengths = np.diff((0.0, *strains))
    if not scene.stepping.richardson:
        return [(tuple(max(1, math.ceil(L / h - 1e-9)) for L in lengths), "fine")]
    coarse = tuple(max(1, math.ceil(L / (2 * h) - 1e-9)) for L in lengths)
    return [(tuple(2 * c for c in coarse), "fine"), (coarse, "coarse")]


def fineness(scene: Scene) -> tuple:
    """Sort key, finest first: most (estimated) dofs, which weighs size, pole size and
    degree together; then the higher quadrature degree; then the smaller step."""
    from sphere_triax.estimate import estimate

    return (
        -estimate(scene).dofs,
        -scene.mesh.resolved_quadrature_degree(),
        scene.stepping.max_strain_increment,
    )


def _without_step(scene: Scene) -> Scene:
    """The scene but for how it steps: the runs that one load-step extrapolation combines.
    The step control by stiffening counts as stepping (a Richardson run has it off)."""
    stepping = dataclasses.replace(
        scene.stepping, max_strain_increment=1.0, richardson=False, stiffening_limit=0.0
    )
    return dataclasses.replace(scene, stepping=stepping)


@dataclass
class Reference:
    loading: str
    forces: np.ndarray | None  # (strains, 3); None while a run it needs is missing
    how: str
    points: tuple[str, ...] = ()
    observed_order: list[float] | None = None


def equal_rate_groups(scene: Scene) -> list[list[int]]:
    """Declared walls that move at the same rate, in groups of two or more: the exact
    solution loads them equally (the octant's problem is symmetric under swapping them)."""
    groups: dict[float, list[int]] = {}
    for i in scene.wall_axes():
        groups.setdefault(scene.loading.rates[i], []).append(i)
    return [g for g in groups.values() if len(g) > 1]


def symmetrised(forces: np.ndarray, scene: Scene) -> np.ndarray:
    """``forces`` with each equal-rate group of walls replaced by its mean: the symmetric
    part of a discrete solution, which drops the mesh's asymmetric error (on a free mesh the
    three walls of 1:1:1 differ by 0.6-2 %, the wall spread)."""
    out = np.array(forces, dtype=float, copy=True)
    for g in equal_rate_groups(scene):
        out[:, g] = out[:, g].mean(axis=1, keepdims=True)
    return out


def reference_for(sweep: Sweep, loading: str, results: dict[str, RunResult]) -> Reference:
    """The reference forces of ``loading`` (see the module docstring); ``results`` by
    run name. Walls of equal rate get the mean of their reference forces (symmetrised)."""
    ref = _unsymmetrised_reference(sweep, loading, results)
    if ref.forces is None:
        return ref
    anchor = next(r for r in sweep.runs_of(loading) if r.point == ref.points[0]).scene
    groups = equal_rate_groups(anchor)
    if not groups:
        return ref
    names = "; ".join(", ".join("xyz"[i] for i in g) for g in groups)
    spread = wall_spread(ref.forces, anchor)
    how = (
        f"{ref.how}; averaged over the walls of equal rate ({names}), which the exact "
        "solution loads equally"
    )
    if spread is not None:
        how += f" (the spread of the fastest ones before averaging: up to {_abs_pct(spread)})"
    return dataclasses.replace(ref, forces=symmetrised(ref.forces, anchor), how=how)


def _unsymmetrised_reference(
    sweep: Sweep, loading: str, results: dict[str, RunResult]
) -> Reference:
    runs = sweep.runs_of(loading)
    if sweep.reference is not None:
        anchor = next(r for r in runs if r.point == sweep.reference)
    else:
        anchor = min(runs, key=lambda r: fineness(r.scene))  # the first of equals
    group = [r for r in runs if _without_step(r.scene) == _without_step(anchor.scene)]
    providers: dict[tuple[int, ...], list[tuple[SweepRun, str]]] = {}
    for r in group:
        for counts, kind in substep_counts(r.scene, sweep.strains):
            providers.setdefault(counts, []).append((r, kind))
    finest = sorted(providers, key=lambda c: -sum(c))

    def value(counts):
        for r, kind in providers[counts]:
            res = results[r.name]
            if res.completed:
                if kind == "fine":
                    return res.forces, r.point
                return 2.0 * res.forces - res.estimates, r.point
        return None, " or ".join(sorted({r.point for r, _ in providers[counts]}))

    m = anchor.scene.mesh
    mesh = f"mesh {m.size:g} mm, pole {m.resolved_pole_size():g} mm, P{m.degree}"
    # A sweep run in parts: sub-step sequences whose runs have not completed yet are left
    # out, and the text says so (the reference moves when they complete).
    available = [c for c in finest if value(c)[0] is not None]
    if not available:
        return Reference(loading, None, f"pending: {value(finest[0])[1]} has not completed")
    # every sequence finer than the coarser of the two used moves the reference once done
    used = available[:2]
    pending = [value(c)[1] for c in finest if c not in available and sum(c) > sum(used[-1])]
    later = (
        f" (not completed yet: {', '.join(pending)}; the reference changes when they complete)"
        if pending
        else ""
    )
    finest = available
    F1, p1 = value(finest[0])
    n1 = sum(finest[0])
    if len(finest) == 1:
        how = (
            f"the finest run, {p1} ({mesh}, {n1} sub-steps); no other step size of the same "
            "scene to extrapolate from" + later
        )
        return Reference(loading, F1, how, (p1,))
    F2, p2 = value(finest[1])
    ratios = np.array(finest[0]) / np.array(finest[1])
    if not np.allclose(ratios, ratios[0], rtol=1e-12, atol=0.0):
        how = (
            f"the finest run, {p1} ({mesh}, {n1} sub-steps), not extrapolated: its sub-steps "
            f"and those of {p2} are not in the same ratio in every interval" + later
        )
        return Reference(loading, F1, how, (p1,))
    r = float(ratios[0])
    forces = (r * F1 - F2) / (r - 1.0)
    how = (
        f"Richardson extrapolation (first order) in the load step at {mesh}: "
        f"F_ref = ({r:g} F[{p1}] - F[{p2}]) / {r - 1:g} ({n1} and {sum(finest[1])} sub-steps)"
    )
    order = None
    if len(finest) >= 3:
        F3, _ = value(finest[2])
        r23 = np.array(finest[1]) / np.array(finest[2])
        if F3 is not None and np.allclose(r23, r, rtol=1e-12):
            axis = _fastest(anchor.scene)
            with np.errstate(divide="ignore", invalid="ignore"):
                order = list(
                    np.log(np.abs(F3[:, axis] - F2[:, axis]) / np.abs(F2[:, axis] - F1[:, axis]))
                    / np.log(r)
                )
            how += "; observed order from the three finest: " + " / ".join(
                f"{p:.2f}" for p in order
            )
    cutbacks = sum(results[x.name].cost["cutbacks"] for x in group if results[x.name].completed)
    if cutbacks:
        how += f" ({cutbacks} cutbacks in these runs: their sequences are not exactly nested)"
    controlled = [
        x.point for x in group if x.point in (p1, p2) and x.scene.stepping.stiffening_limit
    ]
    if controlled:
        how += (
            f" (the step control by stiffening was on in {', '.join(sorted(set(controlled)))}: "
            "where it shortened sub-steps, the sequences are not exactly nested)"
        )
    how += later
    return Reference(loading, forces, how, (p1, p2), order)


@dataclass
class StepSeries:
    """Plain runs of one scene at three or more load steps, each half the last: how the
    step error actually falls (the check Richardson needs before it is trusted)."""

    loading: str
    label: str  # the scene without its step (mesh, pole, degree, ...)
    points: tuple[str, ...]  # coarsest first
    steps: tuple[float, ...]
    cutbacks: tuple[int, ...]  # per run: a cutback breaks the exact nesting locally
    # per checked strain, F(h) - F(h/2) of each consecutive pair, relative to F_ref
    differences: list[list[float]]
    orders: list[list[float]]  # per strain, log2 of each ratio of consecutive differences


def step_series(sweep: Sweep, loading: str, results: dict[str, RunResult], ref: Reference):
    """Every set of completed plain runs of ``loading`` that differ only in the step and
    whose sub-steps nest exactly (ratio 2 in every reported interval), three or more long."""
    if ref.forces is None:
        return []
    groups: list[tuple[Scene, list[SweepRun]]] = []  # scenes hold dicts: not hashable
    for r in sweep.runs_of(loading):
        if r.scene.stepping.richardson or not results[r.name].completed:
            continue
        key = _without_step(r.scene)
        match = next((g for k, g in groups if k == key), None)
        if match is None:
            groups.append((key, [r]))
        else:
            match.append(r)
    out = []
    for _, runs in groups:
        runs.sort(key=lambda r: -r.scene.stepping.max_strain_increment)
        counts = [np.array(substep_counts(r.scene, sweep.strains)[0][0]) for r in runs]
        chain: list[int] = []
        for start in range(len(runs)):  # the longest halving chain from any start
            links = [start]
            for k in range(start + 1, len(runs)):
                if np.array_equal(counts[k], 2 * counts[links[-1]]):
                    links.append(k)
            chain = links if len(links) > len(chain) else chain
        if len(chain) < 3:
            continue
        chosen = [runs[k] for k in chain]
        axis = _fastest(chosen[0].scene)
        F = np.array([results[r.name].forces[:, axis] for r in chosen])  # (levels, strains)
        with np.errstate(divide="ignore", invalid="ignore"):
            diffs = (F[:-1] - F[1:]) / ref.forces[:, axis]
            orders = np.log2(np.abs(diffs[:-1] / diffs[1:]))
        m = chosen[0].scene.mesh
        label = f"{m.size:g} mm, pole {m.resolved_pole_size():g} mm, P{m.degree}"
        out.append(
            StepSeries(
                loading,
                label,
                tuple(r.point for r in chosen),
                tuple(r.scene.stepping.max_strain_increment for r in chosen),
                tuple(int(results[r.name].cost["cutbacks"]) for r in chosen),
                diffs.T.tolist(),
                orders.T.tolist(),
            )
        )
    return out


def _fastest(scene: Scene) -> int:
    rates = scene.loading.rates
    return rates.index(max(rates))


def moving_walls(scene: Scene) -> list[int]:
    return [i for i in scene.wall_axes() if scene.loading.rates[i] > 0]


def relative_errors(F: np.ndarray, F_ref: np.ndarray, walls) -> np.ndarray:
    """Per checked strain, F / F_ref - 1 of the wall (among ``walls``) with the largest
    magnitude, signed; nan where a force is missing."""
    rel = F[:, walls] / F_ref[:, walls] - 1.0
    out = np.full(len(F), np.nan)
    for i, row in enumerate(rel):
        if np.all(np.isfinite(row)):
            out[i] = row[np.argmax(np.abs(row))]
    return out


def wall_spread(F: np.ndarray | None, scene: Scene) -> float | None:
    """See Row.wall_spread; None with fewer than two equal fastest walls or a missing force."""
    rates = scene.loading.rates
    equal = [i for i in moving_walls(scene) if rates[i] == max(rates)]
    if F is None or len(equal) < 2 or not np.all(np.isfinite(F[:, equal])):
        return None
    f = F[:, equal]
    top = np.abs(f).max(axis=1)
    spread = np.divide(f.max(axis=1) - f.min(axis=1), top, out=np.zeros(len(f)), where=top > 0)
    return float(np.max(spread))


def _pct(e: float | None) -> str:
    if e is None or not np.isfinite(e):
        return "n/a"
    return "0" if e == 0.0 else f"{100 * e:+.2f} %"


def _abs_pct(e: float | None) -> str:
    return _pct(e) if e is None or not np.isfinite(e) or e == 0.0 else f"{100 * e:.2f} %"
