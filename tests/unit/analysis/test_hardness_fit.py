"""Tests of the hardness fit. Units: mm, N, MPa."""

import functools

import numpy as np
import pytest

import independent_model as ref
from sphere_triax.analysis import hardness_fit
from sphere_triax.analysis.hardness_fit import (
    Run,
    fit_hardness,
    fit_hardness_variant,
    fit_points,
    predict_forces,
)
from sphere_triax.analysis.truncated_sphere import (
    lateral_activation_distance,
    wall_response,
)
from sphere_triax.curves import Curves

R0 = 0.5
KAPPA = 10000.0 / (3 * (1 - 2 * 0.3))  # 8333.33 MPa
H_TRUE = 182.2  # Table 1, sy = 100, nu = 0.3
LOADINGS = [  # (walls, relative rates, name)
    ([1, 0, 0], [1, 0, 0], "uniaxial"),
    ([1, 1, 1], [1, 0, 0], "1:0:0"),
    ([1, 1, 1], [1, 1, 0], "1:1:0"),
    ([1, 1, 1], [1, 1, 1], "1:1:1"),
    ([1, 1, 1], [2, 1, 1], "2:1:1"),
]


def mdr_hardness(H_inf, a=1.75, b=4.4):
    """H_i = H_inf (a exp(-b delta/R0) + 1), delta = max(R0 - r_i, 0), for the reference."""
    return lambda r: H_inf * (a * np.exp(-b * max(R0 - r, 0.0) / R0) + 1.0)


@functools.cache
def clean_curves(hardness_key, steps, max_strain, consistency):
    """Reference curves (independent_model, no package code) per loading: (d, F, walls)."""
    kind, *p = hardness_key
    hardness = p[0] if kind == "constant" else mdr_hardness(*p)
    s = np.linspace(0.0, max_strain, steps)
    out = []
    for walls, rates, name in LOADINGS:
        d = s[:, None] * R0 * np.asarray(rates, float) / max(rates)
        _, F, _ = ref.curves(d, walls, R0, hardness, KAPPA, consistency)
        keep = np.logical_and.accumulate(np.all(np.isfinite(F), axis=1))  # the run "stops"
        out.append((d[keep], F[keep], np.asarray(walls, bool), name))
    return tuple(out)


def synthetic_runs(
    hardness=("constant", H_TRUE),
    noise=0.0,
    seed=0,
    steps=121,
    max_strain=0.3,
    consistency="first_order",
):
    """FEM-like curves from the independent reference, with multiplicative Gaussian noise.

    ``hardness``: ("constant", H) or ("mdr", H_inf, a, b).
    """
    rng = np.random.default_rng(seed)
    runs = []
    for d, F, walls, name in clean_curves(tuple(hardness), steps, max_strain, consistency):
        runs.append(Run(d, F * (1.0 + noise * rng.standard_normal(d.shape)), walls, name))
    return runs


def clean_forces_at_points(fit):
    """The noise-free reference forces at the fitted points."""
    clean = synthetic_runs()
    return np.concatenate([r.F[m] for r, m in zip(clean, fit.masks, strict=True)])


def test_fit_recovers_hardness_from_noise_free_curves():
    runs = synthetic_runs()
    fit = fit_hardness(runs, R0, KAPPA, n_bootstrap=10)
    assert fit.H == pytest.approx(H_TRUE, rel=1e-8)
    assert fit.rms < 1e-6
    assert fit.points_converged


def test_fit_recovers_hardness_within_derived_tolerance_with_1pct_noise():
    runs = synthetic_runs(noise=0.01, seed=1)
    fit = fit_hardness(runs, R0, KAPPA, n_bootstrap=50, seed=3)
    F = clean_forces_at_points(fit)
    # Model F_i ~ H g_i (R depends on H only at O(H/kappa)), noise sigma_i = 0.01 F_i, so the
    # least-squares estimate has sd(H_hat) = 0.01 H sqrt(sum F^4) / sum F^2.
    sd = 0.01 * H_TRUE * np.sqrt(np.sum(F**4)) / np.sum(F**2)
    assert abs(fit.H - H_TRUE) < 3 * sd
    assert abs(fit.H - H_TRUE) < 3 * fit.stderr
    assert fit.ci_jacobian[0] < H_TRUE < fit.ci_jacobian[1]
    assert fit.ci_bootstrap[0] <= fit.H <= fit.ci_bootstrap[1]
    # RMS of the residuals ~ the noise: sqrt(mean((0.01 F)^2))
    assert fit.rms == pytest.approx(0.01 * np.sqrt(np.mean(F**2)), rel=0.1)
    assert fit.n_points == F.size == fit.n_points_per_run.sum()
    assert fit.rms_per_run.shape == (len(LOADINGS),)
    assert fit.run_names == tuple(name for _, _, name in LOADINGS)


def test_bootstrap_is_reproducible():
    runs = synthetic_runs(noise=0.01, seed=4)
    a = fit_hardness(runs, R0, KAPPA, n_bootstrap=30, seed=7)
    b = fit_hardness(runs, R0, KAPPA, n_bootstrap=30, seed=7)
    c = fit_hardness(runs, R0, KAPPA, n_bootstrap=30, seed=8)
    assert np.array_equal(a.bootstrap_H, b.bootstrap_H) and a.ci_bootstrap == b.ci_bootstrap
    assert not np.array_equal(a.bootstrap_H, c.bootstrap_H)
    single = fit_hardness(runs[:1], R0, KAPPA, n_bootstrap=30)
    assert single.ci_bootstrap == (single.H, single.H) and single.bootstrap_H.size == 0


def test_fit_points_follow_model_range():
    s = np.linspace(0.0, 0.3, 301)
    h = H_TRUE / KAPPA
    # Closed die 1:0:0: x contacts from the first moved step on; lateral walls only once
    # r_x < r* (lateral_activation_distance), no impingement up to strain 0.3.
    d = s[:, None] * R0 * [1, 0, 0]
    run = Run(d, wall_response(d, [1, 1, 1], R0, H_TRUE, KAPPA).forces, [True] * 3)
    mask = fit_points(run, predict_forces(run, R0, KAPPA, H_TRUE), R0)
    r_x = R0 - d[:, 0]
    assert np.array_equal(mask[:, 0], s > 0)
    assert np.array_equal(mask[:, 1], r_x < lateral_activation_distance(R0, h))
    # max_strain cut (strain = d / R0)
    cut = fit_points(run, predict_forces(run, R0, KAPPA, H_TRUE), R0, max_strain=0.1)
    assert np.array_equal(cut[:, 0], (s > 0) & (s <= 0.1 + 1e-12))
    # 1:1:1: all three axes until the first impingement (2 r^2 <= R^2), nothing after
    d = np.repeat(s[:, None] * R0, 3, 1)
    run = Run(d, np.nan_to_num(wall_response(d, [1, 1, 1], R0, H_TRUE, KAPPA).forces), [True] * 3)
    mask = fit_points(run, predict_forces(run, R0, KAPPA, H_TRUE), R0)
    # impingement strain from the independent reference (bisection to 1e-13 on its geometry)
    s_imp = ref.impingement_strain((1, 1, 1), (1, 1, 1), R0, H_TRUE, KAPPA, s_hi=0.3)
    assert np.array_equal(mask, np.repeat(((s > 0) & (s < s_imp))[:, None], 3, 1))
    # a FEM force at a wall the model leaves inactive is a point (a model error)
    F = np.zeros_like(run.F)
    F[1, 0] = 1.0
    inactive = Run(d * 0, F, [True] * 3)
    m = fit_points(inactive, predict_forces(inactive, R0, KAPPA, H_TRUE), R0)
    assert m.sum() == 1 and m[1, 0]


def test_exact_consistency_fit():
    runs = synthetic_runs(consistency="exact")
    fit = fit_hardness(runs, R0, KAPPA, consistency="exact", n_bootstrap=0)
    assert fit.H == pytest.approx(H_TRUE, rel=1e-8)
    # the first-order model fitted to the same curves differs by an O((H/kappa)^2) effect
    # (H/kappa = 0.022): well below 1 % in H
    fo = fit_hardness(runs, R0, KAPPA, n_bootstrap=0)
    assert fo.H == pytest.approx(H_TRUE, rel=1e-2)
    assert fo.H != pytest.approx(H_TRUE, rel=1e-8)


def test_variant_fit_recovers_parameters():
    runs = synthetic_runs(("mdr", 80.0, 1.75, 4.4), noise=0.01, seed=5)
    fit = fit_hardness_variant(runs, R0, KAPPA, a=1.0, b=3.0)  # start away from the truth
    assert fit.free == ("H_inf", "a", "b") and fit.points_converged
    for name, true in (("H_inf", 80.0), ("a", 1.75), ("b", 4.4)):
        assert abs(getattr(fit, name) - true) < 4 * fit.stderr[name], name
        assert getattr(fit, name) == pytest.approx(true, rel=0.05)
    fixed = fit_hardness_variant(runs, R0, KAPPA, fit_shape=False)
    assert fixed.free == ("H_inf",) and fixed.a == 1.75 and fixed.b == 4.4
    assert abs(fixed.H_inf - 80.0) < 3 * fixed.stderr["H_inf"]
    assert np.isnan(fixed.stderr["a"])
    # a constant H cannot follow the falling hardness: much larger RMS than the noise level
    const = fit_hardness(runs, R0, KAPPA, n_bootstrap=0)
    assert const.rms > 5 * fit.rms
    assert fit.hardness(np.array([R0]), R0) == pytest.approx(fit.H_inf * (1 + fit.a))


def test_fit_needs_points():
    run = Run(np.zeros((5, 3)), np.zeros((5, 3)), [True] * 3)
    with pytest.raises(ValueError):
        fit_hardness([run], R0, KAPPA, n_bootstrap=0)
    with pytest.raises(ValueError):
        Run(np.zeros((5, 3)), np.zeros((4, 3)), [True] * 3)


def test_run_from_curves_takes_d_f_and_the_other_columns():
    rng = np.random.default_rng(0)
    cols = {k: rng.random(7) for k in ("d_x", "d_y", "d_z", "F_x", "F_y", "F_z", "A_z")}
    run = Run.from_curves(Curves(cols), [True, False, True], "r")
    assert run.d.shape == (7, 3) and run.walls.tolist() == [True, False, True]
    np.testing.assert_array_equal(run.F[:, 2], cols["F_z"])
    np.testing.assert_array_equal(run.columns["A_z"], cols["A_z"])


@pytest.mark.parametrize("variant", [False, True])
def test_unconverged_point_set_reports_the_points_of_the_final_solve(monkeypatch, variant):
    # One outer pass only and a start far from the truth: the impingement step moves between
    # the start and the solution, so the point set does not settle.  n_points / rms (from the
    # final least-squares solve) and their per-run splits must describe the same points.
    monkeypatch.setattr(hardness_fit, "_MAX_OUTER", 1)
    runs = synthetic_runs(noise=0.01, seed=2)
    if variant:
        fit = fit_hardness_variant(runs, R0, KAPPA, fit_shape=False, H_inf0=0.2 * H_TRUE)
    else:
        fit = fit_hardness(runs, R0, KAPPA, H0=0.5 * H_TRUE, n_bootstrap=0)
    assert not fit.points_converged  # the case under test
    assert fit.n_points == int(fit.n_points_per_run.sum()) == sum(int(m.sum()) for m in fit.masks)
    # the global RMS is the point-weighted mean of the per-run mean squares
    per_run = np.sum(fit.n_points_per_run * fit.rms_per_run**2) / fit.n_points
    assert fit.rms**2 == pytest.approx(per_run, rel=1e-12)


def test_fit_range_is_never_re_entered_after_impingement():
    # An unload/reload path: 1:1:1 loaded past impingement (strain 0.25; the independent
    # reference puts it at 0.18917), unloaded to 0.05, reloaded to 0.1.  On the way back the
    # model is valid again (checked: the case is not vacuous), but the paper's range is the
    # deformation *prior to* contact impingement: no point after the first invalid step.
    s = np.concatenate([np.linspace(0, 0.25, 26), np.linspace(0.24, 0.05, 20), [0.07, 0.1]])
    d = np.repeat(s[:, None] * R0, 3, axis=1)
    _, F, impinged = ref.curves(d, (1, 1, 1), R0, H_TRUE, KAPPA)
    run = Run(d, np.nan_to_num(F), [True] * 3, "unload-reload")
    sol = predict_forces(run, R0, KAPPA, H_TRUE)
    first_bad = int(np.argmin(sol.valid))
    assert first_bad == int(np.argmax(impinged)) and s[first_bad] == pytest.approx(0.19)
    assert sol.valid[first_bad:].sum() >= 10  # valid again after the unloading
    mask = fit_points(run, sol, R0)
    assert mask[1:first_bad].all() and not mask[first_bad:].any()
    # and the fit on that run uses the first loading only
    fit = fit_hardness([run], R0, KAPPA, n_bootstrap=0)
    assert np.array_equal(fit.masks[0], mask)
    assert fit.H == pytest.approx(H_TRUE, rel=1e-8)
