"""Wall time per 0.01 of strain over finished runs (the target: no 0.01 of strain costs
more than 5 x the run's median).

    .venv/bin/python benchmarks/step_cost.py RUN_DIR... [--bound 5]

A RUN_DIR is a run folder (curves.h5) or a folder of them (a study). The elapsed run time
(curves.h5 ``wall_time``, s) is interpolated linearly in strain onto a grid of 0.01 from 0
to the last full 0.01 reached, differenced, and compared with its median. Prints one line
per run and a Markdown table; exits 1 when a run exceeds the bound. The times are the
run's own (what else ran on the machine then is for the reader to state).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import h5py
import numpy as np

INTERVAL = 0.01


def step_cost(curves: Path) -> dict:
    with h5py.File(curves, "r") as f:
        strain = np.asarray(f["strain"])
        wall = np.asarray(f["wall_time"])
    grid = np.arange(0.0, strain[-1] + 1e-9, INTERVAL)
    per = np.diff(np.interp(grid, strain, wall))
    k = int(np.argmax(per))
    median = float(np.median(per))
    return {
        "run": curves.parent.name,
        "final": float(strain[-1]),
        "median": median,
        "largest": float(per[k]),
        "at": float(grid[k + 1]),
        "ratio": float(per[k] / median),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--bound", type=float, default=5.0)
    args = ap.parse_args()
    files = []
    for path in args.runs:
        found = [path / "curves.h5"] if (path / "curves.h5").is_file() else []
        found = found or sorted(path.glob("*/curves.h5"))
        if not found:
            print(f"step_cost: no curves.h5 in {path}", file=sys.stderr)
            return 2
        files += found
    rows = [step_cost(f) for f in files]
    print("| run | final strain | median s / 0.01 | largest s / 0.01 (ending at strain) | ratio |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['run']} | {r['final']:.4g} | {r['median']:.2f} | {r['largest']:.2f} "
            f"({r['at']:.2f}) | {r['ratio']:.1f} x |"
        )
    worst = max(rows, key=lambda r: r["ratio"])
    print(f"\nlargest ratio {worst['ratio']:.1f} x ({worst['run']}); bound {args.bound:g} x")
    return 0 if worst["ratio"] <= args.bound else 1


if __name__ == "__main__":
    sys.exit(main())
