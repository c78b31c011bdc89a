"""Hostile input: every bad scene, option, folder and `fit` call gets exit status 2 and one
line on stderr naming the problem (no traceback), and nothing already written changes.

Each case runs the command line in a workspace holding a valid scene, a completed run
folder with a file of the user's, an unfinished run, a plain file and more; the whole
workspace (names, bytes, modes) must be the same afterwards and no folder may appear.
Under mpirun every rank runs the case; rank 0 decides and prints, the others stay silent.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib

import pytest
from mpi4py import MPI

from bad_scenes import BAD_SCENES
from conftest import on_every_rank
from sphere_triax.cli import main
from sphere_triax.scene import scene_from_dict, scene_to_toml
from synthetic_runs import write_run

OK = "[loading]\nfinal_strain = 0.02\nsteps = 1\n[mesh]\nsize = 0.25\npole_size = 0.25\n"
#: The scene of the synthetic runs (synthetic_runs.write_run), to resume them with.
STOPPED_SCENE = (
    "[material]\nyield_stress = 100.0\npoisson = 0.3\n[loading]\nrates = [1.0, 1.0, 1.0]\n"
)


def _workspace(root):
    (root / "ok.toml").write_text(OK)
    (root / "a_folder").mkdir()
    (root / "afile").write_text("not a folder\n")
    done = write_run(root / "done")
    (done / "fields" / "my_notes.txt").write_text("the user's own file\n")
    write_run(root / "done2", rates=(1.0, 1.0, 0.5))
    shutil.copytree(done, root / "done_copy")
    stopped = write_run(root / "stopped", status="stopped", strains=[0.0, 0.01, 0.02])
    # a run of this tool records its resolved scene (every key), which --resume compares
    resolved = scene_to_toml(scene_from_dict(tomllib.loads(STOPPED_SCENE)))
    (stopped / "scene.toml").write_text(resolved)
    bad_checkpoint = root / "bad_checkpoint"
    shutil.copytree(stopped, bad_checkpoint)
    (bad_checkpoint / "checkpoint.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00junk" * 20)
    write_run(root / "killed", status=None, fmt="h5")
    elastic = root / "elastic"
    shutil.copytree(done, elastic)
    (elastic / "scene.toml").write_text("[material]\npoisson = 0.3\n")
    corrupt_h5 = write_run(root / "corrupt_h5", fmt="h5")
    (corrupt_h5 / "curves.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00garbage" * 20)
    corrupt_csv = write_run(root / "corrupt_csv")
    (corrupt_csv / "curves.csv").write_text("d_x,d_y,d_z,F_x,F_y,F_z\n0,0,zero,1,2\n")
    bad_scene_run = write_run(root / "bad_scene_run")
    (bad_scene_run / "scene.toml").write_bytes(b"PK\x03\x04\x00\x00binary")
    bad_json = write_run(root / "bad_json")
    (bad_json / "run.json").write_text("{not json")
    (root / "no_scene").mkdir()
    (root / "no_scene" / "curves.csv").write_text("d_x\n0\n")
    (root / "fit_out_file").write_text("table1 of last week\n")


def _snapshot(root):
    return {
        str(p.relative_to(root)): (p.is_dir(), p.stat().st_mode, p.is_file() and p.read_bytes())
        for p in sorted(root.rglob("*"))
    }


def _scene(text):
    """A case that writes ``text`` (str or bytes) to bad.toml and runs it."""
    return {"bad.toml": text}, ["run", "bad.toml", "--out", "out"]


FIT = ["fit", "--out", "table"]
DEEP = "[particle]\nradius = " + "[" * 50_000 + "\n"

# (id, files to add, argv, words the message must contain)
CASES = [
    *(
        (f"scene:{key or 'toml'}:{k}", *_scene(text + "\n"), (key, word))
        for k, (text, key, word) in enumerate(BAD_SCENES)
    ),
    ("non-utf8", *_scene(b"[mesh]\nsize = 0.1  # r\xe9sum\xe9\n"), ("bad.toml", "not UTF-8")),
    ("binary-nul", *_scene(b"PK\x03\x04\x14\x00\x00\x00\x08\x00"), ("bad.toml", "binary")),
    ("binary-gzip", *_scene(b"\x1f\x8b\x08\x08\xa3\x9c\xf1e\x02\x03"), ("not UTF-8",)),
    ("400-digit-steps", *_scene("[loading]\nsteps = " + "9" * 400), ("loading.steps", "too large")),
    ("400-digit-number", *_scene("[particle]\nradius = 1" + "0" * 399), ("radius", "too large")),
    ("5000-digit", *_scene("[loading]\nsteps = " + "7" * 5000), ("bad.toml", "4300 digits")),
    ("deep-nesting", *_scene(DEEP), ("bad.toml", "nested too deeply")),
    ("huge-file", *_scene("# padding\n" * 200_000), ("bad.toml", "too large for a scene")),
    ("scene-is-folder", {}, ["run", "a_folder", "--out", "out"], ("a_folder", "is a folder")),
    ("scene-missing", {}, ["run", "nope.toml", "--out", "out"], ("nope.toml", "not found")),
    ("nan", *_scene("[particle]\nradius = nan"), ("particle.radius", "finite")),
    ("inf", *_scene("[material]\nyoung = inf"), ("material.young", "finite")),
    ("bool-number", *_scene("[material]\nyoung = true"), ("material.young", "number")),
    ("date", *_scene("[particle]\nradius = 1979-05-27"), ("particle.radius", "date")),
    ("not-a-table", *_scene("loading = 5"), ("loading", "must be a table")),
    ("rates-string", *_scene("[loading]\nrates = 'fast'"), ("loading.rates", "list")),
    ("walls-string", *_scene("[loading]\nwalls = 'z'"), ("loading.walls", "list of strings")),
    ("steps-1e12", *_scene("[loading]\nsteps = 1000000000000"), ("loading.steps", "100000")),
    ("steps-0", *_scene("[loading]\nsteps = 0"), ("loading.steps", "[1, 100000]")),
    ("field-interval", *_scene("[output]\nfield_interval = -1"), ("output.field_interval", ">= 0")),
    (
        "checkpoint-interval",
        *_scene("[output]\ncheckpoint_interval = -2"),
        ("output.checkpoint_interval", ">= 0"),
    ),
    ("quadrature", *_scene("[mesh]\nquadrature_degree = 20"), ("mesh.quadrature_degree", "12")),
    ("line-search", *_scene("[newton]\nline_search = 'none'"), ("newton.line_search", "bt")),
    (
        "output-strains-beyond-final",
        *_scene("[loading]\nfinal_strain = 0.1\noutput_strains = [0.05, 0.2]"),
        ("loading.output_strains", "beyond loading.final_strain"),
    ),
    (
        "path-and-final-strain",
        *_scene("[loading]\nfinal_strain = 0.2\npath = [0.1, 0.05]"),
        ("loading.final_strain", "loading.path"),
    ),
    (
        "steps-and-output-strains",
        *_scene("[loading]\nsteps = 20\noutput_strains = [0.05, 0.1]"),
        ("loading.steps", "output_strains"),
    ),
    (
        "petsc-key-dash",
        *_scene("[newton.petsc_options]\n'-snes_monitor' = ''"),
        ("newton.petsc_options.-snes_monitor", "leading '-'"),
    ),
    (
        "petsc-key-quote",  # it would break the resolved scene.toml, which --resume reads
        *_scene("[newton.petsc_options]\n'snes_a\"b' = 1"),
        ('newton.petsc_options.snes_a"b', "not a PETSc option name"),
    ),
    (
        "petsc-key-family",
        *_scene("[newton.petsc_options]\nsnse_max_it = 3"),
        ("newton.petsc_options.snse_max_it", "unknown PETSc option family"),
    ),
    (
        "petsc-value-table",
        *_scene("[newton.petsc_options]\nsnes_max_it = {a = 1}"),
        ("snes_max_it", "scalar"),
    ),
    (
        "mesh-1e-5",
        *_scene("[mesh]\nsize = 1e-5"),
        ("bad.toml", "too big to run", "dofs", "--force"),
    ),
    (
        "sub-steps",
        *_scene("[stepping]\nmax_strain_increment = 1e-9"),
        ("too big to run", "load sub-steps"),
    ),
    (
        "p-unknown-option",
        {},
        ["run", "ok.toml", "--out", "out", "-p", "snse_max_it=3"],
        ("-p snse_max_it", "unknown PETSc option family"),
    ),
    ("p-no-value", {}, ["run", "ok.toml", "--out", "out", "-p", "snes_monitor"], ("KEY=VALUE",)),
    (
        "overwrite-and-resume",
        {},
        ["run", "ok.toml", "--out", "done", "--overwrite", "--resume"],
        ("--overwrite", "not allowed"),
    ),
    (
        "results-exist",
        {},
        ["run", "ok.toml", "--out", "done"],
        ("--out done", "already holds results", "--overwrite"),
    ),
    (
        "resume-other-scene",
        {},
        ["run", "ok.toml", "--out", "done", "--resume"],
        ("--out done: --resume", "differs", "material.yield_stress = None here, 100.0 there"),
    ),
    (
        "resume-no-checkpoint",
        {"same.toml": STOPPED_SCENE},
        ["run", "same.toml", "--out", "stopped", "--resume"],
        ("--out stopped: --resume", "no checkpoint.h5", "--overwrite"),
    ),
    (
        "resume-corrupt-checkpoint",
        {"same.toml": STOPPED_SCENE},
        ["run", "same.toml", "--out", "bad_checkpoint", "--resume"],
        ("bad_checkpoint/checkpoint.h5", "unreadable checkpoint", "--overwrite"),
    ),
    (
        "scene-in-out",
        {},
        ["run", "done/scene.toml", "--out", "done", "--overwrite"],
        ("done/scene.toml", "would be replaced"),
    ),
    ("out-is-file", {}, ["run", "ok.toml", "--out", "afile"], ("afile", "not a folder")),
    ("out-under-file", {}, ["run", "ok.toml", "--out", "afile/sub"], ("afile/sub", "cannot write")),
    ("check-binary", {"b.toml": b"\xff\xfe\x00"}, ["check", "b.toml"], ("b.toml", "binary")),
    ("no-command", {}, [], ("required",)),
    ("unknown-command", {}, ["simulate", "ok.toml"], ("invalid choice",)),
    ("fit-corrupt-h5", {}, [*FIT, "done", "corrupt_h5"], ("corrupt_h5/curves.h5", "unreadable")),
    ("fit-corrupt-csv", {}, [*FIT, "corrupt_csv"], ("corrupt_csv/curves.csv", "unreadable")),
    ("fit-corrupt-scene", {}, [*FIT, "bad_scene_run"], ("bad_scene_run/scene.toml", "binary")),
    ("fit-corrupt-run-json", {}, [*FIT, "bad_json"], ("bad_json/run.json", "unreadable")),
    (
        "fit-out-is-file",
        {},
        ["fit", "done", "done2", "--out", "fit_out_file"],
        ("fit_out_file", "not a folder"),
    ),
    (
        "fit-out-under-file",
        {},
        ["fit", "done", "--out", "afile/table"],
        ("afile/table", "cannot be made"),
    ),
    ("fit-same-folder", {}, [*FIT, "done", "done2", "done"], ("done", "given twice")),
    ("fit-same-folder-2", {}, [*FIT, "done", "./done/"], ("given twice",)),
    ("fit-copied-run", {}, [*FIT, "done", "done_copy"], ("done_copy", "the same run as done")),
    ("fit-stopped", {}, [*FIT, "done", "stopped"], ("stopped", "did not complete", "--allow")),
    ("fit-killed", {}, [*FIT, "killed"], ("killed", "status unfinished")),
    ("fit-no-scene", {}, [*FIT, "no_scene"], ("no_scene", "no scene.toml")),
    ("fit-no-folder", {}, [*FIT, "nowhere"], ("nowhere", "no such run folder")),
    ("fit-not-run", {}, [*FIT, "a_folder"], ("a_folder", "no scene.toml")),
    ("fit-elastic", {}, [*FIT, "elastic"], ("elastic", "yield_stress")),
    ("fit-no-runs", {}, ["fit", "--out", "table"], ("required",)),
    (
        "study-ranks-not-dividing",  # 1 and 2 processes alike (the suite runs at both)
        {},
        ["study", "ci", "--out", "out", "--ranks-per-job", "3"],
        ("study ci: --ranks-per-job 3 does not divide", "mpirun -n 3"),
    ),
    (
        "study-ranks-0",
        {},
        ["study", "ci", "--out", "out", "--ranks-per-job", "0"],
        ("--ranks-per-job 0", ">= 1"),
    ),
    (
        "study-retry-on-a-sweep",
        {
            "sweep.toml": "[loadings]\nu = {rates = [0, 0, 1.0], walls = ['z']}\n[[point]]\n"
            "'mesh.size' = 0.2\n"
        },
        ["study", "sweep.toml", "--out", "out", "--retry-failed"],
        ("--retry-failed", "only for a preset"),
    ),
    ("study-out-is-file", {}, ["study", "ci", "--out", "afile"], ("afile", "not a folder")),
]


def test_the_table_is_large_and_its_ids_are_unique():
    assert len(CASES) >= 35
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("files,argv,words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_hostile_input(tmp_path, monkeypatch, capsys, files, argv, words):
    _workspace(tmp_path)
    for name, content in files.items():
        path = tmp_path / name
        path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)
    before = _snapshot(tmp_path)
    monkeypatch.chdir(tmp_path)
    status = main(argv)
    captured = capsys.readouterr()
    if MPI.COMM_WORLD.rank == 0:
        err = captured.err
        ok = (
            err.count("\n") == 1
            and err.startswith("sphere-triax: error: ")
            and all(w in err for w in words)
            and captured.out == ""
        )
    else:
        err, ok = "", captured.err == ""
    assert on_every_rank(status == 2), status
    assert on_every_rank(ok), (err, words)
    assert on_every_rank(_snapshot(tmp_path) == before)


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="runs its own process")
@pytest.mark.parametrize("content", [b"\xff\xfe\x00\x01", "[loading]\nsteps = " + "9" * 400])
def test_no_traceback_from_the_installed_command(tmp_path, content):
    path = tmp_path / "bad.toml"
    path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)
    proc = subprocess.run(
        [sys.executable, "-m", "sphere_triax.cli", "run", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
