"""Reading the TOML inputs with one-line errors, and writing result files so that a
half-written file never looks complete (pure Python)."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import tomllib
from pathlib import Path
from typing import Any

#: Largest TOML input (scene, batch, sweep file) read: a bound against reading a wrong file.
MAX_TOML_BYTES = 1_000_000


def read_toml(path: str | Path, what: str, error: type[Exception]) -> dict[str, Any]:
    """The TOML table in ``path`` (a ``what``, e.g. "scene file"); every failure raises
    ``error`` with one line naming the file and the problem: a folder, missing, too large,
    unreadable, binary, not UTF-8, not valid TOML, or not usable (nested too deeply, an
    integer beyond Python's digit limit)."""
    path = Path(path)
    if path.is_dir():
        raise error(f"{path}: is a folder, not a {what}")
    if not path.is_file():
        raise error(f"{path}: {what} not found")
    try:
        size = path.stat().st_size
        if size > MAX_TOML_BYTES:
            raise error(f"{path}: {size} bytes, too large for a {what} (a TOML text)")
        raw = path.read_bytes()
    except OSError as e:
        raise error(f"{path}: cannot read the {what} ({e.strerror})") from None
    if b"\0" in raw:
        raise error(f"{path}: a binary file (NUL bytes), not a TOML {what}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(
            f"{path}: not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start}); "
            f"a {what} is a TOML text file"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML ({' '.join(str(e).split())})") from None
    except RecursionError:
        raise error(f"{path}: not usable TOML (nested too deeply)") from None
    except ValueError as e:  # e.g. an integer beyond Python's 4300-digit conversion limit
        raise error(f"{path}: not usable TOML ({str(e).split(';')[0]})") from None


class OutputError(RuntimeError):
    """A result file could not be written (disk full, permissions, ...). Raised on every
    rank alike, so a caller may handle it collectively; the message is one line."""


def umask_mode(mode: int = 0o666) -> int:
    """``mode`` with the process umask applied: what ``open()`` would have created.

    ``mkstemp`` creates 0600 files whatever the umask, so a renamed temporary file would be
    unreadable to colleagues; the caller chmods it to this mode before the rename."""
    mask = os.umask(0)
    os.umask(mask)
    return mode & ~mask


@contextlib.contextmanager
def _written_beside(path: Path, suffix: str = ".tmp"):
    """Yield a temporary file name beside ``path`` for the caller to fill; then give it the
    umask's mode and rename it onto ``path`` (removed instead if the caller raised)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place."""
    path = Path(path)
    with _written_beside(path) as tmp, open(tmp, "w") as fh:
        fh.write(text)
    return path


def atomic_append_text(path: str | Path, text: str) -> Path:
    """Append ``text`` to ``path`` (a results file that holds earlier sections) by writing
    the whole new file beside it and renaming: a killed run leaves the old file whole."""
    path = Path(path)
    old = path.read_text() if path.exists() else ""
    return atomic_write_text(path, old + text)


def atomic_copy(source: str | Path, path: str | Path) -> Path:
    """Copy ``source`` onto ``path`` as :func:`atomic_write_text` writes (temp + rename)."""
    path = Path(path)
    with _written_beside(path) as tmp:
        shutil.copyfile(source, tmp)
    return path


def atomic_savefig(fig, path: str | Path, dpi: int = 150) -> Path:
    """Save a matplotlib figure as :func:`atomic_write_text` writes text (temp + rename,
    umask-honouring mode)."""
    path = Path(path)
    with _written_beside(path, suffix=path.suffix) as tmp:  # the suffix picks the format
        fig.savefig(tmp, dpi=dpi)
    return path
