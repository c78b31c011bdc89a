"""The paper's published Table 1 (Frenning, Mater. Lett. 92 (2013) 365-368).

Used ONLY as the reference column beside our fits, never as fit input.  Units: MPa, N.
"""

from __future__ import annotations

from .runs import find_material

__all__ = ["PAPER_TABLE1", "paper_reference"]

#: "Hardness (H) and root-mean-square (RMS) error as obtained from curve fitting":
#: (yield stress sy [MPa], Poisson's ratio nu, H [MPa], RMS error [N]); E = 10 GPa, R0 = 0.5 mm.
PAPER_TABLE1: tuple[tuple[float, float, float, float], ...] = (
    (100.0, 0.3, 182.2, 5.8),
    (100.0, 0.4, 183.5, 6.1),
    (200.0, 0.3, 349.4, 9.2),
    (200.0, 0.4, 353.4, 10.1),
)


def paper_reference(yield_stress: float, poisson: float) -> dict[str, float] | None:
    """The paper's Table 1 row for (sy, nu), or None if the paper has no such material."""
    rows = {(sy, nu): {"H": H, "rms": rms} for sy, nu, H, rms in PAPER_TABLE1}
    key = find_material(rows, yield_stress, poisson)
    return None if key is None else rows[key]
