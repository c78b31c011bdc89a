"""Table 1 of Frenning, Mater. Lett. 92 (2013) 365-368: hardness fits per material, Fig. 3,
and the parameter files a DEM code needs to use the truncated-sphere law.

Units: mm, N, MPa (= N/mm^2) throughout.

Workflow::

    groups = collect_runs(run_dirs)            # run folders -> Runs grouped by (sy, nu)
    result = table1(run_dirs)                  # fits, CIs, variants, sensitivity
    write_table1(result, out_dir)              # table1.json, table1_points.json, table1.md
    plot_fig3(result, out_dir / "fig3.png")    # model lines vs FEM symbols
    write_dem_parameters(result, out_dir)      # dem_sy{sy}_nu{nu}.json per material

This module only gathers the entry points; each concern has its own module:

=====================  ==============================================================
``paper``              the paper's Table 1 (reference column only)
``runs``               run folders -> runs grouped by material
``fits``               the fits per material (constant H, variants, model limits)
``sensitivity``        refits without a loading / run, and on named loading sets
``report``             table1.json, table1_points.json; write_table1 (all three files)
``table1_markdown``    table1.md
``fig3``               Fig. 3
``dem``                the DEM parameter files
``truncated_sphere``   the model; ``model_limit``: its limit, ``engineering_strain``, Sec. 4
=====================  ==============================================================
"""

from __future__ import annotations

from .dem import dem_law_text, write_dem_parameters
from .fig3 import plot_fig3
from .fits import FIT_RANGE_NOTE, MDR_SHAPE, RMS_NOTE, MaterialTable, Table1Result, table1
from .paper import PAPER_TABLE1, paper_reference
from .report import write_table1
from .runs import MaterialRuns, collect_runs

__all__ = [
    "FIT_RANGE_NOTE",
    "MDR_SHAPE",
    "PAPER_TABLE1",
    "RMS_NOTE",
    "MaterialRuns",
    "MaterialTable",
    "Table1Result",
    "collect_runs",
    "dem_law_text",
    "paper_reference",
    "plot_fig3",
    "table1",
    "write_dem_parameters",
    "write_table1",
]
