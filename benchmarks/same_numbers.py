"""The same numbers before and after a change that must not move them.

    .venv/bin/python benchmarks/same_numbers.py record [--only PART...] [--scenes TEXT...]
    .venv/bin/python benchmarks/same_numbers.py check [--only PART...] [--scenes TEXT...]

The parts are the three study presets (``ci``, ``reference``, ``paper``: every run's raw
wall forces, the Richardson estimates where the preset has them, and H and RMS of each
material's Table 1 fit) and ``scenes``: every scene file under benchmarks/ and demos/ (the
sweep file benchmarks/front.toml excepted), run to its end, with its raw wall forces.
Each study runs as ``mpirun -n 2 sphere-triax study PRESET``, each scene as ``sphere-triax
run`` on one process, two at a time, into fresh folders under ``--work`` (results/same_numbers
by default; an earlier folder of a part is deleted first, so nothing is skipped as done).
``--scenes`` keeps the scene files whose path contains one of its strings (``hard/``): a
record updates those scenes alone, a check compares those alone and says how many.

``record`` writes benchmarks/results/same_numbers.json (the numbers, full precision) and
same_numbers.md (what was run, on which machine, how long it took). ``check`` runs the same
parts again and compares them with the recorded numbers: a curve agrees when every force
differs by at most ``--rtol`` (1e-10) times the curve's largest force, H and RMS when they
differ by at most ``--rtol`` relative; it writes same_numbers_check.md (``--store NAME``:
the record NAME.json, NAME.md and NAME_check.md: a record holds for the machine it was made
on, since another CPU's BLAS and MUMPS kernels move the last digits) and exits 1 on any
disagreement, a missing run or a different number of rows. Newton iteration totals are
compared and listed too (a different count with the same forces is reported, not failed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import date
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BIN = ROOT / ".venv" / "bin"
RESULTS = ROOT / "benchmarks" / "results"
PRESETS = ("ci", "reference", "paper")
PARTS = (*PRESETS, "scenes")
FORCE_COLUMNS = ("F_x", "F_y", "F_z", "F_x_est", "F_y_est", "F_z_est")


def scene_files(select=()) -> list[Path]:
    """Every scene file under benchmarks/ and demos/ but the sweep file; with ``select``,
    those whose path (from the repository root) contains one of its strings."""
    files = sorted((ROOT / "benchmarks").rglob("*.toml")) + sorted((ROOT / "demos").rglob("*.toml"))
    files = [f for f in files if "results" not in f.parts and f.name != "front.toml"]
    return [f for f in files if not select or any(s in str(f.relative_to(ROOT)) for s in select)]


def read_curves(run_dir: Path) -> dict:
    with h5py.File(run_dir / "curves.h5", "r") as f:
        forces = {c: np.asarray(f[c]).tolist() for c in FORCE_COLUMNS if c in f}
        its = int(np.sum(f["newton_its"])) if "newton_its" in f else None
    status = json.loads((run_dir / "run.json").read_text())["status"]
    return {"status": status, "newton_its": its, "forces": forces}


def read_table1(table_dir: Path) -> dict:
    data = json.loads((table_dir / "table1.json").read_text())
    return {
        f"sy{m['yield_stress']:g}_nu{m['poisson']:g}": {"H": m["H"], "rms": m["rms"]}
        for m in data["materials"]
    }


def run_study(preset: str, work: Path) -> tuple[dict, float]:
    out = work / preset
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    cmd = [str(BIN / "mpirun"), "-n", "2", str(BIN / "sphere-triax"), "study", preset]
    subprocess.run([*cmd, "--out", str(out), "-q"], check=True, cwd=ROOT)
    elapsed = time.perf_counter() - t0
    runs = {d.name: read_curves(d) for d in sorted(out.iterdir()) if (d / "curves.h5").is_file()}
    return {"runs": runs, "table1": read_table1(out / "table1")}, elapsed


def run_scene(scene: Path, work: Path) -> tuple[str, dict, float]:
    name = str(scene.relative_to(ROOT).with_suffix(""))
    out = work / "scenes" / name
    shutil.rmtree(out, ignore_errors=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cmd = [str(BIN / "sphere-triax"), "run", str(scene), "--out", str(out), "-q", "--force"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if not (out / "curves.h5").is_file():
        raise SystemExit(f"{name}: no curves (exit {proc.returncode}): {proc.stderr.strip()}")
    return name, read_curves(out), elapsed


def run_scenes(work: Path, select=()) -> tuple[dict, dict]:
    with ThreadPoolExecutor(max_workers=2) as pool:
        done = list(pool.map(lambda s: run_scene(s, work), scene_files(select)))
    return {n: r for n, r, _ in done}, {n: t for n, _, t in done}


def run_parts(parts, work: Path, select=()) -> tuple[dict, dict]:
    numbers, seconds = {}, {}
    for part in parts:
        print(f"same_numbers: {part} ...", flush=True)
        if part == "scenes":
            numbers[part], per = run_scenes(work, select)
            seconds[part] = {"per_scene": per, "total": sum(per.values())}
        else:
            numbers[part], seconds[part] = run_study(part, work)
    return numbers, seconds


def git_sha() -> str:
    proc = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=no"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    ).stdout.strip()
    return proc.stdout.strip() + (" (with uncommitted changes)" if dirty else "")


def header(title: str, command: str) -> list[str]:
    # isort: off
    import dolfinx_solver  # noqa: F401  (before dolfinx: it sets up the libraries)
    import dolfinx

    # isort: on

    return [
        f"# {title}",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, {platform.platform()}; "
        f"DOLFINx {dolfinx.__version__}; commit {git_sha()}; {date.today().isoformat()}.",
        f"Command: `{command}`",
        "",
    ]


def curve_difference(a: dict, b: dict) -> float | None:
    """Largest force difference over the curve's largest force; None when the shapes differ."""
    if set(a) != set(b):
        return None
    worst, scale = 0.0, 0.0
    for c in a:
        x, y = np.asarray(a[c]), np.asarray(b[c])
        if x.shape != y.shape:
            return None
        worst = max(worst, float(np.max(np.abs(x - y), initial=0.0)))
        scale = max(scale, float(np.max(np.abs(x), initial=0.0)))
    return worst / scale if scale > 0 else worst


def compare(recorded: dict, measured: dict, rtol: float) -> tuple[list[str], int]:
    lines, failures = [], 0
    for part, now in measured.items():
        then = recorded.get(part)
        if then is None:
            lines.append(f"- {part}: nothing recorded")
            failures += 1
            continue
        runs_then = then["runs"] if part != "scenes" else then
        runs_now = now["runs"] if part != "scenes" else now
        worst, its_differ = 0.0, []
        for name in sorted(set(runs_then) | set(runs_now)):
            if name not in runs_now or name not in runs_then:
                lines.append(f"- {part} {name}: {'missing now' if name in runs_then else 'new'}")
                failures += 1
                continue
            a, b = runs_then[name], runs_now[name]
            d = curve_difference(a["forces"], b["forces"])
            if d is None or d > rtol or a["status"] != b["status"]:
                shown = "rows or columns differ" if d is None else f"{d:.2e}"
                lines.append(
                    f"- {part} {name}: forces {shown}, status {a['status']} / {b['status']}"
                )
                failures += 1
            else:
                worst = max(worst, d)
            if a["newton_its"] != b["newton_its"]:
                its_differ.append(f"{name} {a['newton_its']} / {b['newton_its']}")
        text = (
            f"- {part}: {len(runs_now)} runs, largest force difference {worst:.2e}"
            " of the curve's largest force"
        )
        if part != "scenes":
            h_worst = 0.0
            for mat, v in then["table1"].items():
                w = now["table1"].get(mat)
                if w is None:
                    lines.append(f"- {part} table1 {mat}: missing now")
                    failures += 1
                    continue
                for key in ("H", "rms"):
                    rel = abs(w[key] - v[key]) / abs(v[key])
                    h_worst = max(h_worst, rel)
                    if rel > rtol:
                        lines.append(f"- {part} table1 {mat} {key}: {v[key]!r} / {w[key]!r}")
                        failures += 1
            text += f"; H and RMS {h_worst:.2e} relative"
        if its_differ:
            text += f"; Newton iterations differ (recorded / now): {', '.join(its_differ)}"
        lines.append(text)
    return lines, failures


def timing_lines(seconds: dict) -> list[str]:
    out = []
    for part, s in seconds.items():
        total = s["total"] if isinstance(s, dict) else s
        out.append(
            f"- {part}: {total:.0f} s"
            + (
                " (run time summed over the scenes, two at a time)"
                if isinstance(s, dict)
                else " elapsed, `mpirun -n 2`, the fit included"
            )
        )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", choices=("record", "check"))
    ap.add_argument("--only", nargs="+", choices=PARTS, default=list(PARTS))
    ap.add_argument("--work", type=Path, default=ROOT / "results" / "same_numbers")
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument(
        "--store",
        default="same_numbers",
        metavar="NAME",
        help="the record: benchmarks/results/NAME.json and NAME.md (a check writes "
        "NAME_check.md); one per machine, since another CPU's libraries move the last digits",
    )
    ap.add_argument(
        "--scenes",
        nargs="+",
        default=(),
        metavar="TEXT",
        help="only the scene files whose path contains one of these (record: updates those)",
    )
    args = ap.parse_args(argv)
    command = "benchmarks/same_numbers.py " + " ".join(sys.argv[1:] if argv is None else argv)
    store = RESULTS / f"{args.store}.json"
    numbers, seconds = run_parts(args.only, args.work, tuple(args.scenes))

    if args.mode == "record":
        recorded = json.loads(store.read_text()) if store.is_file() else {}
        meta = recorded.setdefault("_meta", {})
        for part in args.only:
            if part == "scenes" and args.scenes:  # a selection: those scenes only
                recorded.setdefault(part, {}).update(numbers[part])
                done = meta.setdefault(part, {}).setdefault("rerecorded", {})
                for name, t in seconds[part]["per_scene"].items():
                    done[name] = {"commit": git_sha(), "date": date.today().isoformat(), "s": t}
                continue
            recorded[part] = numbers[part]
            meta[part] = {
                "commit": git_sha(),
                "date": date.today().isoformat(),
                "seconds": seconds[part],
            }
        store.write_text(json.dumps(recorded, separators=(",", ":")) + "\n")
        lines = header("The numbers every restructuring must keep", command)
        lines += [
            f"Recorded into `{store.name}` (per part: the commit and date it was recorded at):",
            "",
        ]
        for part in PARTS:
            if part not in recorded:
                continue
            runs = recorded[part] if part == "scenes" else recorded[part]["runs"]
            m = meta.get(part, {})
            lines.append(f"- {part}: {len(runs)} runs, commit {m.get('commit')}, {m.get('date')}")
            if part != "scenes":
                for mat, v in recorded[part]["table1"].items():
                    lines.append(f"  - {mat}: H {v['H']:.4f} MPa, RMS {v['rms']:.4f} N")
        lines += [
            "",
            "Time:",
            *timing_lines({p: meta[p]["seconds"] for p in PARTS if p in meta}),
            "",
        ]
        (RESULTS / f"{args.store}.md").write_text("\n".join(lines))
        print("\n".join(lines))
        return 0

    recorded = json.loads(store.read_text())
    if args.scenes and "scenes" in recorded:  # a selection: compare those scenes only
        chosen = {str(f.relative_to(ROOT).with_suffix("")) for f in scene_files(args.scenes)}
        recorded = {
            **recorded,
            "scenes": {k: v for k, v in recorded["scenes"].items() if k in chosen},
        }
    result, failures = compare(recorded, numbers, args.rtol)
    lines = header("The same numbers: check against the recorded ones", command)
    verdict = "agree" if failures == 0 else f"DISAGREE in {failures} places"
    lines += [f"Tolerance {args.rtol:g} relative: the numbers {verdict}.", ""]
    if args.scenes:
        total = len(scene_files())
        lines += [f"Scenes: {len(numbers.get('scenes', {}))} of {total} (`--scenes`).", ""]
    lines += [*result, ""]
    lines += ["Time:", *timing_lines(seconds), ""]
    (RESULTS / f"{args.store}_check.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
