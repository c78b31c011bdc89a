"""Run folders -> FEM runs grouped by material (yield stress, Poisson's ratio) for Table 1.

A run folder holds ``scene.toml`` (read with :func:`sphere_triax.scene.load_scene`) and the
curves (``curves.h5``, else ``curves.csv``, so that curves from other codes can be fitted by
writing a CSV with the columns d_x, d_y, d_z, F_x, F_y, F_z next to a minimal scene.toml).
Units: mm, N, MPa.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sphere_triax.curves import load_curves
from sphere_triax.scene import AXES, load_scene

from .hardness_fit import Run
from .truncated_sphere import bulk_modulus

__all__ = ["MaterialRuns", "collect_runs", "find_material", "material_list"]

MaterialKey = tuple[float, float]


def find_material(
    keys: Iterable[MaterialKey], yield_stress: float, poisson: float
) -> MaterialKey | None:
    """The key (sy, nu) among ``keys`` equal to (yield_stress, poisson) to 1e-9, or None."""
    for key in keys:
        if math.isclose(key[0], yield_stress, rel_tol=1e-9) and math.isclose(
            key[1], poisson, rel_tol=1e-9
        ):
            return key
    return None


def material_list(keys: Iterable[MaterialKey]) -> str:
    """ "(sy=100, nu=0.3), ..." for error messages."""
    return ", ".join(f"(sy={a:g}, nu={b:g})" for a, b in keys)


def _loading_label(rates: Sequence[float], walls: Sequence[str]) -> str:
    label = ":".join(f"{float(v):g}" for v in rates)
    if set(walls) != set(AXES):  # e.g. the paper's unconfined uniaxial loading
        label += " (walls " + "".join(a for a in AXES if a in walls) + ")"
    return label


@dataclass(frozen=True)
class MaterialRuns:
    """All runs of one material (sy, nu): Runs with the loading label and folder of each."""

    yield_stress: float
    poisson: float
    young: float
    R0: float
    kappa: float
    runs: tuple[Run, ...]
    loadings: tuple[str, ...]  # loading label of each run ("1:1:0.5"; may repeat)
    run_dirs: tuple[Path, ...]

    @property
    def key(self) -> MaterialKey:
        return (self.yield_stress, self.poisson)

    def subset(self, keep: Sequence[bool]) -> MaterialRuns:
        """The same material with only the runs where ``keep`` is true (in order)."""
        return replace(
            self,
            runs=tuple(r for r, k in zip(self.runs, keep, strict=True) if k),
            loadings=tuple(lab for lab, k in zip(self.loadings, keep, strict=True) if k),
            run_dirs=tuple(f for f, k in zip(self.run_dirs, keep, strict=True) if k),
        )

    def split_unconfined(self) -> tuple[MaterialRuns, MaterialRuns | None]:
        """(confined, unconfined): the runs with two or more wall pairs, and those with one
        (the paper's unconfined uniaxial loading), or (self, None) when one kind is absent.

        Table 1 is a fit of the multi-contact model to confined loadings; the paper also ran
        unconfined uniaxial loadings, which the RMS comparison can add (rms_definitions)."""
        single = [int(r.walls.sum()) == 1 for r in self.runs]
        if all(single) or not any(single):
            return self, None
        return self.subset([not s for s in single]), self.subset(single)


def collect_runs(run_dirs: Iterable[str | Path]) -> dict[MaterialKey, MaterialRuns]:
    """Read every folder's scene.toml and curves; group by material (yield_stress, poisson).

    Run.walls comes from ``scene.loading.walls``, the loading label from the rates
    (``"1:1:0.5"``; ``" (walls z)"`` is appended when not all three wall pairs exist).  When a
    label occurs twice in a group, Run.name gets the folder name appended.  Rows with
    non-finite d or F on an existing wall are dropped.  Raises ValueError for a folder without
    ``material.yield_stress`` (an elastic run has no hardness) and for a group whose runs
    disagree in particle radius or Young's modulus (one R0 and kappa per material).
    """
    entries = []
    for folder in run_dirs:
        folder = Path(folder)
        scene = load_scene(folder / "scene.toml")
        if scene.material.yield_stress is None:
            raise ValueError(
                f"{folder}: scene has no material.yield_stress (purely elastic run); "
                "Table 1 fits a hardness to elastoplastic runs only"
            )
        curves = load_curves(folder)
        walls = np.array([a in scene.loading.walls for a in AXES])
        d, F = curves.d, curves.F
        finite = np.all(np.isfinite(np.where(walls, d, 0.0)), axis=1) & np.all(
            np.isfinite(np.where(walls, F, 0.0)), axis=1
        )
        label = _loading_label(scene.loading.rates, scene.loading.walls)
        cols = {k: np.asarray(v)[finite] for k, v in curves.columns.items()}
        entries.append((scene, folder, label, d[finite], F[finite], walls, cols))
    if not entries:
        raise ValueError("no run folders given")

    grouped: dict[MaterialKey, list] = {}
    for e in entries:
        m = e[0].material
        grouped.setdefault((float(m.yield_stress), float(m.poisson)), []).append(e)

    out = {}
    for key in sorted(grouped):
        items = grouped[key]
        for attr, what in (("radius", "particle radius"), ("young", "Young's modulus")):
            src = "particle" if attr == "radius" else "material"
            vals = {getattr(getattr(s, src), attr) for s, *_ in items}
            if len(vals) > 1:
                listing = ", ".join(
                    f"{f} ({getattr(getattr(s, src), attr):g})" for s, f, *_ in items
                )
                raise ValueError(
                    f"material sy={key[0]:g} MPa, nu={key[1]:g}: runs with different "
                    f"{what}s cannot share one R0/kappa: {listing}"
                )
        labels = [lab for _, _, lab, *_ in items]
        runs = []
        for k, (_, folder, label, d, F, walls, cols) in enumerate(items):
            name = label if labels.count(label) == 1 else f"{label} [{folder.name or k}]"
            runs.append(Run(d, F, walls, name, cols))
        names = [r.name for r in runs]
        if len(set(names)) < len(names):  # same folder name twice: fall back to an index
            runs = [Run(r.d, r.F, r.walls, f"{r.name} #{k}", r.columns) for k, r in enumerate(runs)]
        s0 = items[0][0]
        out[key] = MaterialRuns(
            yield_stress=key[0],
            poisson=key[1],
            young=float(s0.material.young),
            R0=float(s0.particle.radius),
            kappa=float(bulk_modulus(s0.material.young, s0.material.poisson)),
            runs=tuple(runs),
            loadings=tuple(labels),
            run_dirs=tuple(f.resolve() for _, f, *_ in items),
        )
    return out
