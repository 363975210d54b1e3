//! The report as Markdown: the figures and the verdict, one table per comparison.

use super::{Report, mm};
use crate::algo::compare::Datum;
use std::fmt::Write;

fn datum_line(out: &mut String, d: &Option<Datum>) {
    match d {
        Some(d) => {
            let _ = writeln!(
                out,
                "\nDatum (plan → truth, rigid Helmert from {} pairs): tx = {:.4} m, ty = {:.4} m, \
                 rotation = {:.5}°; fit s0 = {}, dof {}.\n",
                d.pairs,
                d.tx_m,
                d.ty_m,
                d.rotation_deg,
                d.s0.map_or("–".into(), |s| format!("{s:.3}")),
                d.dof
            );
        }
        None => out.push_str("\nNo datum transformation: plan and truth share one frame.\n\n"),
    }
}

/// Writes the Markdown report.
pub fn render(r: &Report) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# Accuracy report: {}\n", r.survey);
    let _ = writeln!(
        out,
        "Frame: {}. Verdict: **{}**.",
        r.frame,
        if r.pass { "pass" } else { "FAIL" }
    );
    for e in &r.tolerances.exceeded {
        let _ = writeln!(out, "- {e}");
    }
    if let Some(c) = &r.control {
        let s = &c.outcome.stats;
        let _ = writeln!(out, "\n## Control points ({})", c.source);
        datum_line(&mut out, &c.outcome.datum);
        out.push_str("| figure | value |\n|---|---|\n");
        let rows = [
            (
                "matched (corners + walls)",
                format!("{} ({} + {})", s.n, s.corners, s.walls),
            ),
            ("unmatched", c.outcome.unmatched.len().to_string()),
            (
                "outliers (> 3 robust σ, not in the figures)",
                c.outcome
                    .outliers
                    .iter()
                    .map(|d| format!("{} {:.1} mm", d.id, d.d * 1e3))
                    .collect::<Vec<_>>()
                    .join(", "),
            ),
            ("s0 (one coordinate), mm", mm(s.s0_m)),
            (
                "RMSE (all points, radial/perpendicular), mm",
                mm(Some(s.rmse_m)),
            ),
            (
                "RMSE x / y / radial (corners), mm",
                format!(
                    "{} / {} / {}",
                    mm(s.rmse_x_m),
                    mm(s.rmse_y_m),
                    mm(s.rmse_r_m)
                ),
            ),
            ("max d, mm", format!("{} ({})", mm(Some(s.max_m)), s.max_id)),
            (
                "CE90 / CE95 (NSSDA, corners), mm",
                format!(
                    "{} / {}{}",
                    mm(s.ce90_m),
                    mm(s.ce95_m),
                    if s.ce_valid {
                        ""
                    } else {
                        " (RMSE x, y unbalanced)"
                    }
                ),
            ),
        ];
        for (k, v) in rows {
            let _ = writeln!(out, "| {k} | {v} |");
        }
        if let Some(o) = &s.offset {
            let _ = writeln!(
                out,
                "| mean offset dx / dy, mm | {:.2} ± {:.2} / {:.2} ± {:.2}; χ² = {:.2} vs {:.2}: {} |",
                o.dx_m * 1e3,
                o.sigma_dx_m * 1e3,
                o.dy_m * 1e3,
                o.sigma_dy_m * 1e3,
                o.statistic,
                o.critical,
                if o.significant {
                    "significant"
                } else {
                    "not significant"
                }
            );
        }
        if !c.outcome.unmatched.is_empty() {
            let _ = writeln!(out, "\nUnmatched: {}", c.outcome.unmatched.join(", "));
        }
    }
    if let Some(p) = &r.perimeter {
        let o = &p.outcome;
        let _ = writeln!(out, "\n## Perimeter ({})", p.source);
        datum_line(&mut out, &o.datum);
        out.push_str("| figure | value |\n|---|---|\n");
        let _ = writeln!(
            out,
            "| vertices matched / unmatched | {} / {} |",
            o.differences.len(),
            o.unmatched.len()
        );
        let _ = writeln!(
            out,
            "| mean / max vertex deviation, mm | {} / {} |",
            mm(Some(o.mean_m)),
            mm(Some(o.max_m))
        );
        let _ = writeln!(
            out,
            "| Hausdorff (perimeter → plan), mm | {} |",
            mm(Some(o.hausdorff_m))
        );
        let _ = writeln!(
            out,
            "| area truth / plan / difference, m² | {:.3} / {:.3} / {:+.3} |",
            o.area_m2, o.plan_area_m2, o.area_difference_m2
        );
        let _ = writeln!(
            out,
            "| deviation, % of mean edge (seed 000) | {:.3} |",
            o.percent
        );
    }
    if let Some(rel) = &r.relations {
        let o = &rel.outcome;
        let _ = writeln!(out, "\n## Ground-truth relations ({})", rel.source);
        out.push_str("| figure | value |\n|---|---|\n");
        let _ = writeln!(
            out,
            "| relations scored / in the file | {} / {} |",
            o.scored, o.relations
        );
        let _ = writeln!(
            out,
            "| translation error, m: mean ± σ (max) | {:.4} ± {:.4} ({:.4}) |",
            o.translation_m.mean, o.translation_m.sd, o.translation_m.max
        );
        let _ = writeln!(
            out,
            "| rotation error, deg: mean ± σ (max) | {:.3} ± {:.3} ({:.3}) |",
            o.rotation_deg.mean, o.rotation_deg.sd, o.rotation_deg.max
        );
    }
    if let Some(p) = &r.poses {
        let o = &p.outcome;
        let _ = writeln!(out, "\n## Truth poses ({})", p.source);
        datum_line(&mut out, &o.datum);
        out.push_str("| figure | value |\n|---|---|\n");
        let _ = writeln!(
            out,
            "| stations matched / unmatched | {} / {} |",
            o.errors.len(),
            o.unmatched.len()
        );
        let _ = writeln!(
            out,
            "| ATE RMSE / max, mm | {} / {} |",
            mm(Some(o.ate_rmse_m)),
            mm(Some(o.ate_max_m))
        );
        let _ = writeln!(out, "| heading RMSE, deg | {:.4} |", o.heading_rmse_deg);
        let _ = writeln!(
            out,
            "| RPE RMSE, mm / deg | {} / {} |",
            mm(o.rpe_rmse_m),
            o.rpe_heading_rmse_deg
                .map_or("–".into(), |v| format!("{v:.4}"))
        );
    }
    let a = &r.adjustment;
    let _ = writeln!(
        out,
        "\n## Adjustment\n\ns0 = {}, redundancy = {}, observations = {}, rejected = {}, global test {}.",
        a.s0.map_or("–".into(), |v| format!("{v:.3}")),
        a.redundancy.map_or("–".into(), |v| format!("{v:.1}")),
        a.observations.map_or("–".into(), |v| v.to_string()),
        a.rejected.map_or("–".into(), |v| v.to_string()),
        match a.global_test_passed {
            Some(true) => "passed",
            Some(false) => "failed",
            None => "–",
        }
    );
    out.push_str("\n## Provenance\n\n| stage | version | parameters |\n|---|---|---|\n");
    for p in &r.provenance {
        let _ = writeln!(out, "| {} | {} | `{}` |", p.stage, p.version, p.parameters);
    }
    out
}
