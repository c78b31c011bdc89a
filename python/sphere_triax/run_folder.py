"""What a run folder holds, which of its files the tool may replace, and whether a folder
can be fitted (pure Python; h5py only to read curves).

The tool writes a fixed set of names (:data:`RESULT_FILES`, and inside :data:`FIELD_DIRS`
only :data:`FIELD_FILES`); anything else in the folder is the user's and is never deleted.
``sphere-triax run`` refuses a folder that already holds results unless told to replace
them, and checks that it can write there before it meshes anything. ``sphere-triax fit``
refuses runs that did not complete, the same run given twice, and unreadable files, each
with one line naming the folder or file. New result files must be added to the lists here.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Files the tool writes at the top of a run folder (curves.h5.tmp: the HDF5 temporary).
RESULT_FILES = ("scene.toml", "curves.csv", "curves.h5", "curves.h5.tmp", "stages.json", "run.json")
#: Folders of field output: fields.partial/ while the run goes, renamed to fields/ at the end.
FIELD_DIRS = ("fields", "fields.partial")
#: Files the tool writes inside the field folders (the XDMF file and its HDF5 heavy data).
FIELD_FILES = ("fields.xdmf", "fields.h5")


class RunFolderError(ValueError):
    """A user error about a folder: the message is one line naming the folder or file."""


def _temporaries(folder: Path) -> list[Path]:
    """Left-overs of atomic_write_text (``.NAME.XXXX.tmp``) for the tool's own names."""
    if not folder.is_dir():
        return []
    return [p for name in RESULT_FILES for p in folder.glob(f".{name}.*.tmp") if p.is_file()]


def existing_results(folder: str | Path) -> list[str]:
    """Names (relative to ``folder``) of the tool's results already there."""
    folder = Path(folder)
    found = [n for n in RESULT_FILES if (folder / n).exists()]
    for d in FIELD_DIRS:
        found += [f"{d}/{n}" for n in FIELD_FILES if (folder / d / n).exists()]
    found += [p.name for p in _temporaries(folder)]
    return found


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
        for n in FIELD_FILES:
            if (sub / n).is_file():
                (sub / n).unlink()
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


def prepare_run_folder(
    folder: str | Path, *, overwrite: bool, resume: bool, scene_file: str | Path | None = None
) -> None:
    """The checks ``sphere-triax run`` makes before meshing: never replace results unless
    told, and the folder must be writable. The writer deletes the old results itself."""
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
        raise RunFolderError(f"--out {folder}: --resume: resume is not implemented yet")
    if found and not overwrite:
        shown = ", ".join(found[:4]) + (", ..." if len(found) > 4 else "")
        raise RunFolderError(
            f"--out {folder}: already holds results ({shown}); give --overwrite to replace "
            "them (other files are kept) or choose another folder"
        )
    check_writable(folder)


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
    from sphere_triax.analysis.hardness_fit import load_curves  # noqa: PLC0415 (scipy)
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
