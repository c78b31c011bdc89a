"""Result files are created with the permissions ``open()`` would give them (the umask),
not mkstemp's 0600, so colleagues can read a run folder."""

from __future__ import annotations

import os
import stat

import pytest

from sphere_triax.files import atomic_write_text, umask_mode


@pytest.fixture
def umask():
    old = os.umask(0o022)
    yield lambda m: os.umask(m)
    os.umask(old)


@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600)])
def test_atomic_write_honours_the_umask(tmp_path, umask, mask, mode):
    umask(mask)
    path = atomic_write_text(tmp_path / "a" / "run.json", "{}\n")
    assert stat.S_IMODE(path.stat().st_mode) == mode
    assert umask_mode() == mode
    assert path.read_text() == "{}\n"
    assert [p.name for p in path.parent.iterdir()] == ["run.json"]  # no temporary left


def test_atomic_write_replaces_whole_file(tmp_path):
    path = tmp_path / "curves.csv"
    path.write_text("old, longer content\n")
    atomic_write_text(path, "new\n")
    assert path.read_text() == "new\n"
