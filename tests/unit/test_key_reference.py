"""docs/keys.md is what docs/gen_keys.py writes from the scene dataclasses, so a scene field
added, renamed or re-documented without regenerating the key reference fails here."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

GENERATOR = Path(__file__).resolve().parents[2] / "docs" / "gen_keys.py"


def _generator():
    spec = importlib.util.spec_from_file_location("gen_keys", GENERATOR)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_key_reference_is_current(capsys):
    status = _generator().main(["--check"])
    assert status == 0, capsys.readouterr().err  # regenerate: python docs/gen_keys.py


def test_key_reference_lists_every_scene_key():
    gen = _generator()
    text = gen.KEYS_MD.read_text()
    for section, cls in gen.sections().items():
        for f in dataclasses.fields(cls):
            assert f"| {section} | `{f.name}` |" in text, (section, f.name)
