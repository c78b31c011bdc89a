"""What a run folder holds, which of its files the tool may replace, whether a run in it
can be resumed, and whether it can be fitted (pure Python; h5py only to read curves and
a checkpoint's attributes).

The tool writes a fixed set of names (:data:`RESULT_FILES`, and inside :data:`FIELD_DIRS`
only :data:`FIELD_FILES` and the resumed runs' segments :data:`FIELD_SEGMENT`); anything
else in the folder is the user's and is never deleted. ``sphere-triax run`` refuses a
folder that already holds results unless told to replace them (``--overwrite``) or to
continue them (``--resume``, from ``checkpoint.h5``, with the same resolved scene), and
checks that it can write there before it meshes anything. ``sphere-triax fit``
refuses runs that did not complete, the same run given twice, and unreadable files, each
with one line naming the folder or file. New result files must be added to the lists here.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The restart file (checkpoint.py) and the version of its layout.
CHECKPOINT = "checkpoint.h5"
CHECKPOINT_FORMAT = "sphere-triax checkpoint 1"
#: Files the tool writes at the top of a run folder (*.tmp: the HDF5 temporaries).
RESULT_FILES = (
    "scene.toml",
    "curves.csv",
    "curves.h5",
    "curves.h5.tmp",
    "stages.json",
    "run.json",
    CHECKPOINT,
    f"{CHECKPOINT}.tmp",
)
#: Folders of field output: fields.partial/ while the run goes, renamed to fields/ at the end.
FIELD_DIRS = ("fields", "fields.partial")
#: Files the tool writes inside the field folders (the XDMF file and its HDF5 heavy data).
FIELD_FILES = ("fields.xdmf", "fields.h5")
#: The field files of the n-th resume: a new segment, since the partition may have changed.
FIELD_SEGMENT = re.compile(r"fields_resume([1-9][0-9]*)\.(xdmf|h5)")


class RunFolderError(ValueError):
    """A user error about a folder: the message is one line naming the folder or file."""


def _temporaries(folder: Path) -> list[Path]:
    """Left-overs of atomic_write_text (``.NAME.XXXX.tmp``) for the tool's own names."""
    if not folder.is_dir():
        return []
    return [p for name in RESULT_FILES for p in folder.glob(f".{name}.*.tmp") if p.is_file()]


def _field_files(sub: Path) -> list[Path]:
    """The tool's files in one field folder (the user's are left out)."""
    if not sub.is_dir():
        return []
    own = [sub / n for n in FIELD_FILES if (sub / n).is_file()]
    own += sorted(p for p in sub.iterdir() if FIELD_SEGMENT.fullmatch(p.name) and p.is_file())
    return own


def existing_results(folder: str | Path) -> list[str]:
    """Names (relative to ``folder``) of the tool's results already there."""
    folder = Path(folder)
    found = [n for n in RESULT_FILES if (folder / n).exists()]
    for d in FIELD_DIRS:
        found += [f"{d}/{p.name}" for p in _field_files(folder / d)]
    found += [p.name for p in _temporaries(folder)]
    return found


def next_field_segment(folder: str | Path) -> int:
    """Number of the next resume segment: one more than the highest in either field folder."""
    numbers = [
        int(m.group(1))
        for d in FIELD_DIRS
        for p in _field_files(Path(folder) / d)
        if (m := FIELD_SEGMENT.fullmatch(p.name))
    ]
    return max(numbers, default=0) + 1


def clear_for_resume(folder: str | Path) -> None:
    """Before a resumed run goes on: delete the stale temporaries of a killed run and the
    end-of-run files (run.json, stages.json) that the resumed run writes again."""
    folder = Path(folder)
    for p in _temporaries(folder):
        p.unlink()
    for n in RESULT_FILES:
        if n.endswith(".tmp") or n in ("run.json", "stages.json"):
            (folder / n).unlink(missing_ok=True)


def remove_results(folder: str | Path) -> None:
    """Delete the tool's results from ``folder``, and nothing else: a field folder goes
    only when it holds no file of the user's."""
    folder = Path(folder)
    for n in RESULT_FILES:
        p = folder / n
        if p.is_file() or p.is_symlink():
            p.unlink()
    for p in _temporaries(folder):
        p.unlink()
    for d in FIELD_DIRS:
        sub = folder / d
        if not sub.is_dir():
            continue
        for p in _field_files(sub):
            p.unlink()
        if not any(sub.iterdir()):
            sub.rmdir()


def publish_fields(folder: str | Path) -> None:
    """Move the finished field files from fields.partial/ to fields/. A fields/ that holds
    files of the user's is kept: only the tool's files are moved into it."""
    folder = Path(folder)
    partial, final = folder / "fields.partial", folder / "fields"
    if not partial.is_dir():
        return
    if not final.exists():
        os.replace(partial, final)
        return
    for p in partial.iterdir():
        os.replace(p, final / p.name)
    partial.rmdir()


def check_writable(folder: str | Path, option: str = "--out") -> None:
    """Make ``folder`` (and its parents) and prove that a file can be written in it."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise RunFolderError(f"{option} {folder}: exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".sphere-triax-probe.")
        try:
            os.write(fd, b"probe")
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as e:
        raise RunFolderError(
            f"{option} {folder}: cannot write there ({e.strerror or type(e).__name__})"
        ) from None


def check_creatable(folder: str | Path, option: str = "--out") -> None:
    """``folder`` is a folder, or can be made (without making it: nothing is written
    before the inputs have been checked and the work has succeeded)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise RunFolderError(f"{option} {folder}: exists and is not a folder")
    parent = folder
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise RunFolderError(f"{option} {folder}: cannot be made ({parent} is not a folder)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RunFolderError(f"{option} {folder}: cannot write in {parent} (permission denied)")


def run_format(folder: str | Path):
    """The run-folder format of ``folder`` (scene.RUN_FORMAT for this tool's runs): its
    run.json's "format", 1 for a run.json without one. A run that has written no run.json
    (still running, or killed) has its checkpoint's, else 1. An unreadable run.json counts
    as 1 here (reading its status says what is wrong with it)."""
    folder = Path(folder)
    summary = folder / "run.json"
    if summary.exists():
        try:
            return json.loads(summary.read_text(encoding="utf-8")).get("format", 1)
        except (OSError, ValueError, AttributeError):
            return 1
    if (folder / CHECKPOINT).is_file():
        import h5py  # noqa: PLC0415

        try:
            with h5py.File(folder / CHECKPOINT, "r") as f:
                return int(f.attrs.get("run_format", 1))
        except (OSError, ValueError, TypeError):
            return 1
    return 1


def recorded_scene(folder: str | Path):
    """The resolved scene.toml of the run in ``folder``, as the run made it: read at the
    folder's :func:`run_format` (scene.load_recorded_scene). Raises SceneError."""
    from sphere_triax.scene import load_recorded_scene  # noqa: PLC0415

    return load_recorded_scene(Path(folder) / "scene.toml", run_format(folder))


def scene_digest(scene_text: str) -> str:
    """SHA-256 of a resolved scene's TOML text (what a checkpoint is tied to)."""
    return hashlib.sha256(scene_text.encode()).hexdigest()


def prepare_run_folder(
    folder: str | Path,
    *,
    overwrite: bool,
    resume: bool,
    scene_file: str | Path | None = None,
    scene=None,
) -> str:
    """The checks ``sphere-triax run`` makes before meshing: never replace results unless
    told, and the folder must be writable. The writer deletes the old results itself.

    Returns what the run does: ``"new"`` (a fresh run), ``"resume"`` (from the folder's
    checkpoint; needs ``scene``, which must equal the folder's resolved scene) or
    ``"completed"`` (``--resume`` of a run that already completed: nothing to do)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise RunFolderError(f"--out {folder}: exists and is not a folder")
    if scene_file is not None and Path(scene_file).resolve() == (folder / "scene.toml").resolve():
        raise RunFolderError(
            f"--out {folder}: the scene file {scene_file} would be replaced by the resolved "
            "scene; copy it elsewhere or choose another folder"
        )
    found = existing_results(folder)
    if found and resume:
        mode = _resume_mode(folder, scene, scene_file)
        check_writable(folder)
        return mode
    if found and not overwrite:
        shown = ", ".join(found[:4]) + (", ..." if len(found) > 4 else "")
        raise RunFolderError(
            f"--out {folder}: already holds results ({shown}); give --overwrite to replace "
            "them (other files are kept), --resume to continue them, or choose another folder"
        )
    check_writable(folder)
    return "new"


def _resume_mode(folder: Path, scene, scene_file) -> str:
    """``resume`` or ``completed`` for ``--resume`` into a folder with results, or the one
    line that says why it cannot be resumed."""
    from sphere_triax.scene import SceneError, scene_to_dict  # noqa: PLC0415

    where = f"--out {folder}: --resume"
    resolved = folder / "scene.toml"
    if not resolved.is_file():
        raise RunFolderError(f"{where}: no scene.toml there (not a run of this tool)")
    try:
        theirs = recorded_scene(folder)
    except SceneError as e:
        raise RunFolderError(f"{where}: {e}") from None
    if scene is not None and theirs != scene:
        diff = _first_difference(scene_to_dict(scene), scene_to_dict(theirs))
        raise RunFolderError(
            f"{where}: {scene_file or 'the scene'} differs from the run's resolved scene "
            f"{resolved} ({diff}); resume with that scene, or give --overwrite"
        )
    if run_status(folder) == "completed":
        return "completed"
    checkpoint = folder / CHECKPOINT
    if not checkpoint.is_file():
        raise RunFolderError(
            f"{where}: no {CHECKPOINT} to resume from (output.checkpoint_interval = 0, or "
            "killed before the first one); give --overwrite to start again"
        )
    _check_checkpoint(checkpoint, theirs)
    return "resume"


def _first_difference(mine: dict, theirs: dict) -> str:
    for section in mine:
        a, b = mine[section], theirs.get(section, {})
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                return f"{section}.{key} = {a.get(key)!r} here, {b.get(key)!r} there"
    return "they differ"


def _check_checkpoint(path: Path, scene) -> None:
    """The checkpoint's format and its record of the scene, which must be ``scene`` (the
    fields are checked when read)."""
    import h5py  # noqa: PLC0415

    from sphere_triax.scene import SceneError, recorded_scene_from_text  # noqa: PLC0415

    try:
        with h5py.File(path, "r") as f:
            fmt, digest = f.attrs.get("format"), f.attrs.get("scene_sha256")
            text, scene_format = f.attrs.get("scene"), f.attrs.get("run_format", 1)
    except OSError as e:
        raise RunFolderError(
            f"{path}: unreadable checkpoint ({_reason(e)}); give --overwrite to start again"
        ) from None
    if fmt != CHECKPOINT_FORMAT:
        raise RunFolderError(
            f"{path}: not a checkpoint of this tool (format {fmt!r}); give --overwrite to start "
            "again"
        )
    text = text.decode() if isinstance(text, bytes) else text
    if not isinstance(text, str) or digest != scene_digest(text):
        raise RunFolderError(
            f"{path}: its record of the scene is damaged; give --overwrite to start again"
        )
    # compared as scenes: a checkpoint of run-folder format 1 holds the old sections
    try:
        same = recorded_scene_from_text(text, int(scene_format)) == scene
    except (SceneError, ValueError, TypeError):
        same = False
    if not same:
        raise RunFolderError(
            f"{path}: written for another scene than the folder's scene.toml; give --overwrite "
            "to start again"
        )


def can_resume(folder: str | Path, scene) -> bool:
    """A run of ``scene`` in ``folder`` that did not complete and left a usable checkpoint
    (what ``study`` continues instead of starting again)."""
    folder = Path(folder)
    if not (folder / CHECKPOINT).is_file():
        return False
    try:
        return _resume_mode(folder, scene, None) == "resume"
    except RunFolderError:
        return False


# ------------------------------------------------------------------------------- fit inputs
def run_status(folder: str | Path) -> str | None:
    """``completed``, another status of the tool's (``stopped``, ``interrupted``, ...), or
    ``unfinished`` for a folder of the tool's without run.json (killed, or still running).
    None for a folder of curves from elsewhere (scene.toml and curves.csv only)."""
    folder = Path(folder)
    summary = folder / "run.json"
    if summary.exists():
        try:
            status = json.loads(summary.read_text(encoding="utf-8"))["status"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise RunFolderError(f"{summary}: unreadable run summary ({_reason(e)})") from None
        return str(status)
    tool_marks = ("curves.h5", "stages.json", *FIELD_DIRS)
    if any((folder / n).exists() for n in tool_marks) or _temporaries(folder):
        return "unfinished"
    return None


def _reason(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text if len(text) <= 120 else text[:117] + "..."


@dataclass(frozen=True)
class FitInput:
    folder: Path
    status: str | None  # see run_status
    scene_text: str  # the resolved scene
    d: np.ndarray
    F: np.ndarray

    @property
    def complete(self) -> bool:
        return self.status in (None, "completed")


def _read_fit_input(folder: Path) -> FitInput:
    from sphere_triax.curves import load_curves  # noqa: PLC0415 (h5py)
    from sphere_triax.scene import SceneError, load_scene, scene_to_toml  # noqa: PLC0415

    if not folder.is_dir():
        raise RunFolderError(f"{folder}: no such run folder")
    scene_file = folder / "scene.toml"
    if not scene_file.is_file():
        raise RunFolderError(f"{folder}: no scene.toml (not a run folder)")
    h5, csv = folder / "curves.h5", folder / "curves.csv"
    if not (h5.is_file() or csv.is_file()):
        raise RunFolderError(f"{folder}: no curves.h5 or curves.csv")
    try:
        scene = load_scene(scene_file)
    except SceneError as e:
        text = str(e)
        text = text if text.startswith(str(scene_file)) else f"{scene_file}: {text}"
        raise RunFolderError(text) from None
    curves_file = h5 if h5.exists() else csv
    try:
        curves = load_curves(folder)
        d, F = curves.d, curves.F
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError, IndexError) as e:
        raise RunFolderError(f"{curves_file}: unreadable curves ({_reason(e)})") from None
    return FitInput(folder, run_status(folder), scene_to_toml(scene), d, F)


def _same_curves(a: FitInput, b: FitInput) -> bool:
    """Equal to 1e-6 of the largest force: the same scene rerun, also at another process
    count (which changes the curves by round-off only, ~1e-10)."""
    if a.d.shape != b.d.shape:
        return False
    scale = max(float(np.nanmax(np.abs(a.F), initial=0.0)), 1e-300)
    with np.errstate(invalid="ignore"):
        return bool(
            np.allclose(a.d, b.d, rtol=1e-6, atol=1e-12, equal_nan=True)
            and np.allclose(a.F, b.F, rtol=0.0, atol=1e-6 * scale, equal_nan=True)
        )


def check_fit_inputs(folders, *, allow_incomplete: bool) -> list[FitInput]:
    """Read every folder once and refuse what would make the fit wrong; returns the inputs
    (their ``complete`` flags say which runs were fitted although they did not complete)."""
    inputs: list[FitInput] = []
    seen: dict[Path, Path] = {}
    for folder in map(Path, folders):
        real = folder.resolve()
        if real in seen:
            same = "" if str(seen[real]) == str(folder) else f" (as {seen[real]} too)"
            raise RunFolderError(f"{folder}: given twice{same}: its points would count twice")
        seen[real] = folder
        item = _read_fit_input(folder)
        for other in inputs:
            if other.scene_text == item.scene_text and _same_curves(other, item):
                raise RunFolderError(
                    f"{folder}: the same run as {other.folder} (same resolved scene and "
                    "curves): its points would count twice; give it once"
                )
        if not item.complete and not allow_incomplete:
            raise RunFolderError(
                f"{folder}: the run did not complete (status {item.status}); "
                "give --allow-incomplete to fit its converged steps anyway"
            )
        inputs.append(item)
    return inputs
