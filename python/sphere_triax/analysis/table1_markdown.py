"""table1.md: the Table 1 result written for readers: ours beside the paper's, per material
the details, the RMS definitions, the law past impingement, the geometric hardness and the
model's assumptions.  Units: mm, N, MPa.
"""

from __future__ import annotations

import math

from .assumptions import assumptions_markdown
from .extension_report import TARGET_REL_ERROR
from .fits import Table1Result
from .rms_definitions import REPRODUCE_TOL, compare_with_paper, shown_definitions

__all__ = ["fmt", "fmt_pct", "markdown"]


def fmt(v: float | None, spec: str = ".1f") -> str:
    return "n/a" if v is None or not math.isfinite(v) else format(v, spec)


def fmt_pct(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{100 * v:.1f} %"


def markdown(result: Table1Result) -> str:
    """table1.md: ours beside the paper's, then per material the details and the notes."""
    lines = [
        "# Table 1 -- hardness fits (Frenning, Mater. Lett. 92 (2013) 365-368)",
        "",
        f"Units: mm, N, MPa. Consistency: {result.options.get('consistency')}. "
        f"sphere_triax {result.version}.",
        "",
        "| sy (MPa) | nu | H ours (MPa) | H paper (MPa) | rel diff H | RMS ours (N) "
        "| RMS paper (N) | variant RMS fixed/free (N) | n loadings | n points |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for t in result.materials:
        rd = t.rel_diff()
        paper = t.paper or {}
        vr = "/".join(fmt(v.rms, ".2f") if v else "n/a" for v in (t.variant_fixed, t.variant_free))
        # z: a difference that rounds to zero prints +0.00, whatever the sign of its noise
        # (a fit exact to 1e-14 is -0.00 on one scipy and +0.00 on another)
        rel = "n/a" if rd["H"] is None else f"{100 * rd['H']:+z.2f} %"
        lines.append(
            f"| {t.key[0]:g} | {t.key[1]:g} | {t.fit.H:.1f} | {fmt(paper.get('H'))} | {rel} "
            f"| {t.fit.rms:.2f} | {fmt(paper.get('rms'))} | {vr} "
            f"| {len(set(t.material.loadings))} | {t.fit.n_points} |"
        )
    lines.append("")
    for t in result.materials:
        f, s = t.fit, t.sensitivity
        c = int(round(100 * f.confidence))
        lines += [
            f"## sy = {t.key[0]:g} MPa, nu = {t.key[1]:g}",
            "",
            f"- R0 = {t.material.R0:g} mm, E = {t.material.young:g} MPa, "
            f"kappa = {t.material.kappa:.2f} MPa; runs: {len(t.material.runs)}",
            f"- H = {f.H:.2f} MPa; {c} % CI Jacobian [{f.ci_jacobian[0]:.2f}, "
            f"{f.ci_jacobian[1]:.2f}], bootstrap [{f.ci_bootstrap[0]:.2f}, {f.ci_bootstrap[1]:.2f}]"
            f" ({f.bootstrap_H.size} resamples)",
        ]
        if t.paper:
            rd = t.rel_diff()
            lines.append(
                f"- paper: H = {t.paper['H']:g} MPa ({100 * rd['H']:+z.2f} %), "
                f"RMS = {t.paper['rms']:g} N ({100 * rd['rms']:+z.1f} %)"
            )
        fo, ex = t.fit_first_order, t.fit_exact
        lines.append(
            f"- consistency: first-order (Eq. 8) H = {fo.H:.3f} MPa, RMS = {fo.rms:.3f} N; "
            f"exact (Eq. 7) H = {ex.H:.3f} MPa, RMS = {ex.rms:.3f} N; "
            f"difference {100 * (ex.H - fo.H) / fo.H:+z.3f} % in H"
        )
        for label, v in (("MDR shape fixed", t.variant_fixed), ("shape free", t.variant_free)):
            if v is None:
                err = t.variant_errors.get("fixed" if "fixed" in label else "free", "not fitted")
                lines.append(f"- variant ({label}): {err}")
            else:
                lines.append(
                    f"- variant ({label}): H_inf = {v.H_inf:.2f} MPa, a = {v.a:.3f}, "
                    f"b = {v.b:.3f}, RMS = {v.rms:.3f} N (constant H: {f.rms:.3f} N)"
                    + (
                        f"; degenerate (b ~ 0 or a ~ 0): a constant H = {v.H_inf * (1 + v.a):.2f}"
                        " MPa"
                        if "a" in v.free and (abs(v.b) < 1e-6 or abs(v.a) < 1e-6)
                        else ""
                    )
                )
        per = ", ".join(
            f"{r.name}: {rms:.2f} N ({n} pts)"
            for r, rms, n in zip(t.material.runs, f.rms_per_run, f.n_points_per_run, strict=True)
        )
        lines.append(f"- RMS per loading: {per}")
        if s.get("H_min") is not None:
            lines.append(
                f"- sensitivity (leave one loading out): H in [{s['H_min']:.2f}, "
                f"{s['H_max']:.2f}] MPa (min without {s['left_out_at_min']}, "
                f"max without {s['left_out_at_max']})"
            )
        else:
            lines.append(f"- sensitivity (leave one loading out): {s.get('note', 'n/a')}")
        if s.get("run_H_min") is not None:
            lines.append(
                f"- sensitivity (leave one run out): H in [{s['run_H_min']:.2f}, "
                f"{s['run_H_max']:.2f}] MPa"
            )
        for a in s.get("alternative_sets", []):
            lines.append(
                f"- sensitivity (set {a['label']}): H = {fmt(a.get('H'), '.2f')} MPa, "
                f"RMS = {fmt(a.get('rms'), '.2f')} N"
                + (f", missing {a['missing']}" if a["missing"] else "")
            )
        vmin = t.validity_strain_min
        lines.append(
            f"- validity: model limit (impingement) at strain {fmt(vmin, '.4f')}; "
            f"largest fitted strain {t.fitted_strain_max:.4f}"
        )
        lines.append("")
    lines += rms_markdown(result)
    lines += extension_markdown(result)
    lines += geometric_markdown(result)
    lines += assumptions_section(result)
    lines.append("## Notes")
    lines.append("")
    lines += [f"- {n}" for n in result.notes]
    lines.append("")
    return "\n".join(lines)


def rms_markdown(result: Table1Result) -> list[str]:
    """The RMS question: candidate definitions beside the paper's RMS."""
    cmp = compare_with_paper(result.materials)
    by_key: dict[str, list[dict]] = {}
    for row in cmp["rows"]:
        by_key.setdefault(row["key"], []).append(row)
    tol = 100 * REPRODUCE_TOL
    repro = cmp["reproducing"]
    lines = [
        "## Which RMS did the paper report?",
        "",
        "All at the fitted H of the table above; e = F_model - F_FEM per wall, full particle "
        "(octant x 4). The two walls of an axis carry identical residuals (the octant is "
        "mirrored, the model symmetric), so per wall and per axis (pair of opposite walls) give "
        "the same RMS when the mean runs over the residuals ('contact'); they differ only when a "
        "pair is lumped (pair_squares: sqrt 2, pair_force: 2 x) or the norm is taken per step "
        "(step_axes: ~sqrt 3, step_walls: ~sqrt 6 x). Octant forces (a quarter) would make the "
        "paper's RMS smaller than ours, not larger. Ranges: model impingement (Table 1), FEM "
        "patches meeting (needs the curve columns A_x, A_y, A_z), FEM onset of stage 4 "
        "(stages.json), the whole curve. Uniaxial: runs with the z wall pair only.",
        "",
    ]
    lines += _unconfined_lines(result)
    lines += [
        f"Reproduces the paper (ours / paper within 1 +- {tol:.1f} % in every row): "
        + (", ".join(repro) if repro else f"**none** of the {len(by_key)} definitions")
        + ".",
    ]
    if cmp["closest"] is not None:
        ratios = ", ".join(
            fmt(r["ratio"], ".3f") for r in by_key[cmp["closest"]] if r["paper_rms"] is not None
        )
        lines.append(
            f"Closest: {cmp['closest']} (ours / paper = {ratios}; worst factor "
            f"{cmp['closest_worst_ratio']:.3f})."
        )
    lines += [
        "",
        "| definition | sy (MPa) | nu | H (MPa) | points | steps | RMS ours (N) "
        "| RMS paper (N) | ours / paper | note |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for d in shown_definitions(cmp["closest"]):
        for r in by_key.get(d.key, []):
            note = r["note"] + (
                f"; {r['n_unsolved']} points without root" if r["n_unsolved"] else ""
            )
            lines.append(
                f"| {d.key} | {r['yield_stress']:g} | {r['poisson']:g} | {r['H']:.1f} "
                f"| {r['n_points']} | {r['n_steps']} | {fmt(r['rms'], '.2f')} "
                f"| {fmt(r['paper_rms'])} | {fmt(r['ratio'], '.3f')} | {note.strip('; ')} |"
            )
    lines += [
        "",
        f"All {len(by_key)} definitions (5 countings x 3 aggregations x 4 ranges x 2) are in "
        "table1_points.json, rms_definitions.rows.",
        "",
    ]
    return lines


def _unconfined_lines(result: Table1Result) -> list[str]:
    """How the uniaxial runs (kept out of the fit) would move H if they were fitted too."""
    rows = [t for t in result.materials if t.fit_with_unconfined is not None]
    if not rows:
        return [
            "No uniaxial runs in this study: the 'with uniaxial' definitions are n/a.",
            "",
        ]
    lines = [
        "The uniaxial runs are not in the fit of the table above (a fit of the multi-contact "
        "model to confined loadings); the 'with uniaxial' definitions add their residuals at "
        "the same H. Refitted over the confined and the uniaxial runs, H would be:",
        "",
        "| sy (MPa) | nu | H table (MPa) | H with uniaxial (MPa) | change | vs paper | RMS (N) |",
        "|---|---|---|---|---|---|---|",
    ]
    for t in rows:
        w = t.fit_with_unconfined
        paper = None if t.paper is None else (w.H - t.paper["H"]) / t.paper["H"]
        lines.append(
            f"| {t.key[0]:g} | {t.key[1]:g} | {t.fit.H:.1f} | {w.H:.1f} "
            f"| {fmt_pct((w.H - t.fit.H) / t.fit.H)} | {fmt_pct(paper)} | {w.rms:.2f} |"
        )
    lines.append("")
    return lines


def _stat_cells(st: dict) -> str:
    unsolved = f" ({st['n_unsolved']} w/o root)" if st["n_unsolved"] else ""
    return f"{fmt(st['rms'], '.2f')}{unsolved} | {fmt_pct(st['max_rel_error'])}"


def geometric_markdown(result: Table1Result) -> list[str]:
    """The hardness from the contact geometry beside the constant H."""
    lines = [
        "## Hardness from the contact geometry",
        "",
        "H_i = H0 (a_i/R)^-q tanh(a_i/(x0 R)) (1 + c omega_i^m) exp(b g_i), omega_i = "
        "sum_{j != i} (a_j / r_i)^2, g_i = u_i^2 - mean(u^2), u_i = a_i/R - mean(a/R) "
        "(a_i = sqrt(R^2 - r_i^2): small contacts are harder, except the "
        "smallest, which are not yet fully plastic (the tanh), a contact whose neighbours' "
        "discs approach its plane is harder still, and the contact that differs from the "
        "other two in size is harder, the two alike softer (g); "
        "sphere_triax.analysis.geometric_hardness). "
        "Fitted on the constant-H fit's own points; the target is half its RMS.",
        "",
        "| sy (MPa) | nu | H0 (MPa) | q | c | m | x0 | b | RMS (N) | RMS constant H (N) "
        "| ratio | halves? |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for t in result.materials:
        g = t.geometric
        if g is None:
            lines.append(f"| {t.key[0]:g} | {t.key[1]:g} | not fitted: {t.geometric_error} |")
            continue
        law = g.law
        lines.append(
            f"| {t.key[0]:g} | {t.key[1]:g} | {law.H0:.1f} | {law.q:.3f} | {law.c:.4f} "
            f"| {law.m:.2f} | {law.x0:.3f} | {law.b:.2f} | {g.rms:.2f} | {g.rms_constant:.2f} "
            f"| {fmt(g.rms_ratio, '.3f')} "
            f"| {'yes' if g.rms_ratio <= 0.5 else 'no'} |"
        )
    return lines + [""]


def assumptions_section(result: Table1Result) -> list[str]:
    """The model's assumptions against the FEM, and what H therefore is."""
    lines = [
        "## The model's assumptions, measured",
        "",
        "**What H is.** The model spreads the FEM force over its contact disc S_i = pi (R^2 - "
        "r_i^2) at one pressure H. The FEM contact (A_i, the curved surface that touches the "
        "wall) is smaller than S_i, so the FEM's mean contact pressure F_i / A_i is higher than "
        "H by the same factor: H is an effective hardness, the pressure that reproduces the "
        "*force* on the model's geometry, not the pressure under the FEM contact. Columns: "
        "A/S and (F/A)/H per wall; the free surface's best-fit radius about the centre over "
        "the model's R, and its RMS spread over R; V/V0 of both. Areas are counted at the "
        "facet quadrature points (the patch edge moves by one facet ring: noisy on coarse "
        "pole meshes); up to the model's impingement, at the fitted H.",
        "",
    ]
    for t in result.materials:
        if not t.assumptions:
            continue
        lines.append(f"### sy = {t.key[0]:g} MPa, nu = {t.key[1]:g} (H = {t.fit.H:.1f} MPa)")
        lines.append("")
        for name, rows in t.assumptions.items():
            lines.append(assumptions_markdown(name, rows))
    if not any(t.assumptions for t in result.materials):
        lines += ["No run has the assumption columns (runs made before they existed).", ""]
    return lines


def extension_markdown(result: Table1Result) -> list[str]:
    """The law past impingement: per loading and per stage."""
    lines = [
        "## Past impingement: the extended law",
        "",
        "Constant H = the paper's law at the fitted H, continued past impingement where its "
        "cubic has a root; extended = the same up to the onset, then the blend into the bulk "
        "asymptote of the box (sphere_triax.analysis.past_impingement: one box-confinement "
        "curve J_box = J + A exp(-p(J)/(b H)) for every loading, neo-Hookean p(J) = kappa/2 "
        "(1/J - J); onset where its pressure first exceeds the paper law's virial pressure, "
        "searched from half the model's impingement strain, at the latest the impingement; "
        "the flowing box's deviator, capped at the yield surface, built up at gamma G). "
        f"Target: |F_model - F_FEM| / F_FEM <= {100 * TARGET_REL_ERROR:g} % at every strain past "
        "impingement (walls above 1 N).",
        "",
    ]
    for t in result.materials:
        x = t.extension
        if x is None:
            continue
        lines.append(f"### sy = {t.key[0]:g} MPa, nu = {t.key[1]:g}")
        lines.append("")
        if x.get("void_amplitude") is None:
            lines += [f"- A, b not fitted: {x.get('fit_error')}", ""]
            continue
        lines.append(
            f"- A = {x['void_amplitude']:.4f} +- {x['void_amplitude_stderr']:.4f}, "
            f"b = {x['void_pressure_scale']:.4f} +- {x['void_pressure_scale_stderr']:.4f}"
            + (
                f", gamma = {x['gamma']:.4f} +- {x['gamma_stderr']:.4f}"
                if x.get("gamma") is not None
                else ""
            )
            + f" (fitted at H = {x['H']:.2f} MPa "
            f"on {x['n_points_past']} points past impingement); relative error there: RMS "
            f"{fmt_pct(x['rel_rms_past'])}, max {fmt_pct(x['max_rel_error_past'])}; target "
            + ("met" if x["target_met"] else "not met")
            + f" (worst loading {fmt_pct(x['target_worst'])})"
        )
        lines += [
            "",
            "| loading | onset strain (rule) | impingement strain (model) | last FEM strain "
            "| steps past | constant H: RMS (N) | max rel | extended: RMS (N) | max rel "
            "| J ext / J FEM (last step) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in x["runs"]:
            if "past" not in r:
                lines.append(f"| {r['name']} | {r.get('note', '')} | | | | | | | | |")
                continue
            vol = r.get("volume_past")
            jj = f"{vol[-1]['J_model']:.4f} / {vol[-1]['J_fem']:.4f}" if vol else "n/a"
            c, e = r["past"]["constant_H"], r["past"]["extended"]
            lines.append(
                f"| {r['name']} | {fmt(r['onset_strain'], '.4f')} ({r['onset_rule']}) "
                f"| {fmt(r['impingement_strain'], '.4f')} "
                f"| {fmt(r['last_strain'], '.3f')} | {r['n_past_steps']} "
                f"| {_stat_cells(c)} | {_stat_cells(e)} | {jj} |"
            )
        lines += [
            "",
            "| loading | stage | points | constant H: RMS (N) | max rel | extended: RMS (N) "
            "| max rel |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in x["runs"]:
            for st in r.get("stages") or []:
                c = st["constant_H"]
                if c["n_points"] + c["n_unsolved"] == 0:
                    continue
                lines.append(
                    f"| {r['name']} | {st['stage']} {st['name']} | {c['n_points']} "
                    f"| {_stat_cells(c)} | {_stat_cells(st['extended'])} |"
                )
        for st in x["per_stage"]:
            if st["constant_H"]["n_points"] + st["constant_H"]["n_unsolved"] == 0:
                continue
            lines.append(
                f"| all | {st['stage']} {st['name']} | {st['constant_H']['n_points']} "
                f"| {_stat_cells(st['constant_H'])} | {_stat_cells(st['extended'])} |"
            )
        lines.append("")
    return lines
