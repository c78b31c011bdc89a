"""A batch as a SLURM job array: one task per job (``--job INDEX``), each on
ranks_per_job processes; concurrent tasks update the manifest under its file lock."""

from __future__ import annotations

import os
import re
import shlex
import sys
from pathlib import Path

from sphere_triax.files import atomic_write_text, umask_mode
from sphere_triax.runs.manifest import MANIFEST, BatchError, Plan, release_run_lock


# ------------------------------------------------------------------------------ SLURM
def _command_prefix() -> list[str]:
    exe = Path(sys.executable).with_name("sphere-triax")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "sphere_triax.cli"]


def slurm_script(plan: Plan, retry_failed: bool) -> str:
    """A job array of the batch: task i runs job i with srun on ranks_per_job processes."""
    b, out = plan.batch, plan.out.resolve()
    if b.path is None:
        raise BatchError("--emit-slurm: only a batch file can be run as a SLURM array")
    argv = [*_command_prefix(), "batch", str(b.path), "--out", str(out)]
    if retry_failed:
        argv.append("--retry-failed")
    command = " ".join(shlex.quote(a) for a in argv) + ' --job "$SLURM_ARRAY_TASK_ID"'
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", b.path.stem)
    return "\n".join(
        [
            "#!/bin/bash",
            f"# The sphere-triax batch {b.path}: {len(b.jobs)} jobs, one array task",
            "# each, on ranks_per_job processes. Submit with sbatch; a task whose job is done",
            "# exits at once, so submitting again continues the batch. Task i = job i of",
            f"# {out / MANIFEST}. Add your site's options (--time, --partition, ...).",
            f"#SBATCH --job-name=sphere-triax-{stem}",
            f"#SBATCH --array=0-{len(b.jobs) - 1}",
            f"#SBATCH --ntasks={b.ranks_per_job}",
            f"#SBATCH --output={out}/slurm-%A_%a.out",
            "set -eu",
            f"cd {shlex.quote(str(Path.cwd()))}",
            f"srun {command}",
            "",
        ]
    )


def emit_slurm(plan: Plan, path: str | Path, retry_failed: bool) -> Path:
    path = Path(path)
    try:
        atomic_write_text(path, slurm_script(plan, retry_failed))
        os.chmod(path, umask_mode(0o777))
    except OSError as e:
        raise BatchError(f"--emit-slurm {path}: cannot write it ({e.strerror or e})") from None
    finally:
        release_run_lock(plan.out)
    return path
