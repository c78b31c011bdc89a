"""The curve reader (sphere_triax.curves): curves.h5 at its root or in a group, curves.csv
with or without comment lines, which wins when both are there, and errors that name the
file and the line."""

import h5py
import numpy as np
import pytest

from sphere_triax.curves import CURVE_COLUMNS, load_curves


def _columns(n=7):
    rng = np.random.default_rng(0)
    cols = {name: rng.random(n) for name in CURVE_COLUMNS}
    cols["step"] = np.arange(n, dtype=float)
    return cols


def test_load_curves_h5_root_and_group(tmp_path):
    cols = _columns()
    for layout in ("root", "group"):
        run_dir = tmp_path / layout
        run_dir.mkdir()
        with h5py.File(run_dir / "curves.h5", "w") as f:
            g = f if layout == "root" else f.create_group("curves")
            for k, v in cols.items():
                g.create_dataset(k, data=v)
        cur = load_curves(run_dir)
        for k, v in cols.items():
            np.testing.assert_array_equal(cur[k], v)
        np.testing.assert_array_equal(cur.d, np.c_[cols["d_x"], cols["d_y"], cols["d_z"]])
        np.testing.assert_array_equal(cur.F, np.c_[cols["F_x"], cols["F_y"], cols["F_z"]])


def test_load_curves_csv_and_precedence(tmp_path):
    cols = _columns()
    data = np.column_stack([cols[k] for k in CURVE_COLUMNS])
    np.savetxt(
        tmp_path / "curves.csv",
        data,
        delimiter=",",
        header=",".join(CURVE_COLUMNS),
        comments="",
        fmt="%.17g",
    )
    cur = load_curves(tmp_path)
    for k, v in cols.items():
        np.testing.assert_array_equal(cur[k], v)
    # an h5 file next to it takes precedence
    with h5py.File(tmp_path / "curves.h5", "w") as f:
        for k, v in cols.items():
            f.create_dataset(k, data=2 * v)
    np.testing.assert_array_equal(load_curves(tmp_path)["F_x"], 2 * cols["F_x"])
    with pytest.raises(FileNotFoundError):
        load_curves(tmp_path / "missing")
    # a single data row still gives 1-D columns
    one = tmp_path / "one"
    one.mkdir()
    (one / "curves.csv").write_text(",".join(CURVE_COLUMNS) + "\n" + ",".join(["1"] * 9) + "\n")
    assert load_curves(one).d.shape == (1, 3)


def test_load_curves_csv_comment_lines(tmp_path):
    # Another code's CSV: '#' comment lines before the header and between data rows; and
    # numpy.savetxt's default, a header written as '# d_x,d_y,...'.
    cols = _columns()
    rows = [",".join(f"{cols[k][i]:.17g}" for k in CURVE_COLUMNS) for i in range(7)]
    lines = ["# written by another code", "# units: mm, N", ",".join(CURVE_COLUMNS)]
    lines += rows[:3] + ["# a comment between data rows"] + rows[3:]
    (tmp_path / "curves.csv").write_text("\n".join(lines) + "\n")
    cur = load_curves(tmp_path)
    for k, v in cols.items():
        np.testing.assert_array_equal(cur[k], v)
    hashed = tmp_path / "hashed_header"
    hashed.mkdir()
    lines = ["# " + ",".join(CURVE_COLUMNS), *rows]
    (hashed / "curves.csv").write_text("\n".join(lines) + "\n")
    np.testing.assert_array_equal(load_curves(hashed)["F_y"], cols["F_y"])


def test_load_curves_csv_errors_name_the_file_and_line(tmp_path):
    header = ",".join(CURVE_COLUMNS)
    good = ",".join(["1"] * len(CURVE_COLUMNS))
    cases = {
        "bad_cell": [header, good, good.replace("1", "abc", 1)],
        "short_row": [header, good, "1,2,3"],
    }
    for name, lines in cases.items():
        run_dir = tmp_path / name
        run_dir.mkdir()
        (run_dir / "curves.csv").write_text("\n".join(lines) + "\n")
        with pytest.raises(ValueError) as exc:
            load_curves(run_dir)
        msg = str(exc.value)
        assert str(run_dir / "curves.csv") in msg and "line 3" in msg, msg
