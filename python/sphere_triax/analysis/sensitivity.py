"""How much the fitted H depends on which loadings it saw (Table 1's sensitivity).

Refits with one loading left out, with one run left out (when a loading repeats, e.g. two
meshes), and on named alternative loading sets.  No bootstrap in the refits.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from .hardness_fit import Run, fit_hardness
from .runs import MaterialRuns

__all__ = ["normalise_sets", "sensitivity"]


def normalise_sets(loading_sets) -> list[tuple[str, tuple[str, ...]]]:
    """[(label, loading labels)] from a mapping label -> labels or a list of label lists."""
    if loading_sets is None:
        return []
    if isinstance(loading_sets, Mapping):
        items = [(str(k), tuple(v)) for k, v in loading_sets.items()]
    else:
        items = [(" + ".join(s), tuple(s)) for s in (tuple(x) for x in loading_sets)]
    for label, names in items:
        if not names or any(not isinstance(n, str) for n in names):
            raise ValueError(f"loading set {label!r}: must be a non-empty list of loading labels")
    return items


def _refit(mat: MaterialRuns, runs: Sequence[Run], kw) -> dict[str, Any]:
    """H, RMS and point count of a refit, or the reason a subset has no usable points."""
    try:
        f = fit_hardness(runs, mat.R0, mat.kappa, n_bootstrap=0, **kw)
    except ValueError as e:
        return {"H": None, "rms": None, "n_points": 0, "error": str(e)}
    return {"H": f.H, "rms": f.rms, "n_points": f.n_points}


def _runs_of(mat: MaterialRuns, keep) -> list[Run]:
    return [r for r, lab in zip(mat.runs, mat.loadings, strict=True) if keep(lab)]


def sensitivity(mat: MaterialRuns, sets, kw) -> dict[str, Any]:
    """Leave-one-loading-out, leave-one-run-out and alternative-set refits of one material.

    ``sets`` from :func:`normalise_sets`; ``kw`` the fit options (consistency, max_strain).
    """
    labels = list(dict.fromkeys(mat.loadings))
    loo = [
        {"left_out": out, **_refit(mat, _runs_of(mat, lambda lab, out=out: lab != out), kw)}
        for out in (labels if len(labels) > 1 else [])
    ]
    ok = [e for e in loo if e["H"] is not None]
    res: dict[str, Any] = {"leave_one_out": loo}
    if ok:
        lo, hi = min(ok, key=lambda e: e["H"]), max(ok, key=lambda e: e["H"])
        res.update(
            H_min=lo["H"],
            H_max=hi["H"],
            left_out_at_min=lo["left_out"],
            left_out_at_max=hi["left_out"],
        )
    else:
        res.update(H_min=None, H_max=None, left_out_at_min=None, left_out_at_max=None)
        res["note"] = (
            "fewer than two loadings: no leave-one-loading-out refit possible"
            if len(labels) < 2
            else "no leave-one-loading-out subset has usable points"
        )
    if len(mat.runs) > len(labels):  # repeated loadings (e.g. two meshes): also drop single runs
        lro = [
            {"left_out": run.name, **_refit(mat, mat.runs[:k] + mat.runs[k + 1 :], kw)}
            for k, run in enumerate(mat.runs)
        ]
        res["leave_one_run_out"] = lro
        hs = [e["H"] for e in lro if e["H"] is not None]
        res["run_H_min"], res["run_H_max"] = (min(hs), max(hs)) if hs else (None, None)
    alt = []
    for label, names in sets:
        present = tuple(n for n in names if n in labels)
        entry = {
            "label": label,
            "loadings": list(names),
            "missing": [n for n in names if n not in labels],
        }
        if not present:
            entry.update(H=None, rms=None, n_points=0, note="no run of this set for this material")
        else:
            entry.update(_refit(mat, _runs_of(mat, lambda lab, p=present: lab in p), kw))
        alt.append(entry)
    res["alternative_sets"] = alt
    return res
