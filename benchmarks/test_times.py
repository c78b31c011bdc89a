"""How long the test targets take, as CI meets them: a fresh clone of HEAD with an empty
form cache (XDG_CACHE_HOME in a new folder; pip keeps its own cache), set-up included.

    python3 benchmarks/test_times.py [--targets test test-slow docs check] [--out FILE]

The targets run one after the other in the clone, so ``make test`` pays the set-up and the
form compilation, and ``make check`` (last) meets a set-up checkout with a warm form cache,
as the README states its budget. Writes benchmarks/results/test_times.md (machine, commit,
command, each target's wall time, exit status and pytest summary line, the load average
before and after); exits 1 when a target failed. Time nothing while other jobs share the
cores.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUDGETS = {"test": "at most 12 min", "check": "at most 2 min", "test-slow": "", "docs": ""}


def summary_line(output: str) -> str:
    """The pytest summary lines (``N passed ... in T s``) of the target, or its last line."""
    lines = [ln.strip("= ") for ln in output.splitlines() if ln.strip()]
    found = [ln for ln in lines if (" passed" in ln or " failed" in ln) and " in " in ln]
    unique = list(dict.fromkeys(found))  # the ranks of an mpirun print the same line
    return " / ".join(unique) if unique else (lines[-1] if lines else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--targets", nargs="+", default=["test", "test-slow", "docs", "check"])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "test_times.md")
    args = ap.parse_args(argv)
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    rows, failed = [], False
    with tempfile.TemporaryDirectory(prefix="sphere-triax-times-") as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        env = {
            **os.environ,
            "XDG_CACHE_HOME": str(Path(tmp) / "cache"),
            "PIP_CACHE_DIR": os.environ.get("PIP_CACHE_DIR", str(Path.home() / ".cache" / "pip")),
        }
        env.pop("PYTHONPATH", None)
        load_before = os.getloadavg()[0]
        for target in args.targets:
            t0 = time.perf_counter()
            proc = subprocess.run(
                ["make", target], cwd=clone, env=env, capture_output=True, text=True
            )
            seconds = time.perf_counter() - t0
            failed |= proc.returncode != 0
            rows.append((target, seconds, proc.returncode, summary_line(proc.stdout)))
            print(f"make {target}: {seconds:.0f} s, exit {proc.returncode}", flush=True)
            if proc.returncode != 0:
                print(proc.stdout[-3000:], proc.stderr[-3000:], sep="\n", file=sys.stderr)
        load_after = os.getloadavg()[0]
    now = datetime.now(UTC).isoformat(timespec="seconds")
    lines = [
        "# Test targets: wall time from a fresh clone",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, {platform.platform()}; "
        f"commit {commit}; {now}.",
        f"Command: `python3 benchmarks/test_times.py --targets {' '.join(args.targets)}`",
        "(a fresh clone of HEAD, an empty form cache, the targets in this order).",
        f"1-minute load average before / after: {load_before:.2f} / {load_after:.2f}.",
        "",
        "| target | wall time | budget | exit | pytest |",
        "|---|---|---|---|---|",
    ]
    for target, seconds, code, line in rows:
        budget = BUDGETS.get(target, "")
        lines.append(
            f"| `make {target}` | {seconds / 60:.1f} min ({seconds:.0f} s) | {budget} | {code} "
            f"| {line} |"
        )
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
