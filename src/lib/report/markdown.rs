//! The report as Markdown: the figures and the verdict, one table per comparison.

use super::{Report, mm};
use crate::algo::compare::{AccuracyStatement, ControlOutcome, Datum, Difference, Kind};
use crate::model::pose::ellipse95;
use nalgebra::Matrix2;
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
    body(r) + &appendix(r)
}

/// The report up to its appendix: header, verdict, sections, adjustment.
pub(super) fn body(r: &Report) -> String {
    let mut out = String::new();
    let h = &r.header;
    let _ = writeln!(
        out,
        "# Accuracy report{}\n",
        h.project
            .as_ref()
            .map_or(String::new(), |p| format!(": {p}"))
    );
    out.push_str("| | |\n|---|---|\n");
    let given = |v: &Option<String>| v.clone().unwrap_or_else(|| "not given".into());
    let rows = [
        ("client", given(&h.client)),
        ("surveyor", given(&h.surveyor)),
        (
            "field work (UTC)",
            h.field_work
                .as_ref()
                .map_or("not in the data".into(), |[a, b]| format!("{a} to {b}")),
        ),
        ("instruments", h.instruments.join("; ")),
        ("method", h.method.join(" → ")),
        ("coordinate reference system", h.crs.clone()),
        ("heights", h.heights.clone()),
        ("survey file", r.survey.clone()),
    ];
    for (k, v) in rows {
        let _ = writeln!(out, "| {k} | {v} |");
    }
    out.push('\n');
    let t = &r.tolerances;
    let tolerance: Vec<String> = [("max |d|", t.max_error_m), ("RMSE", t.max_rmse_m)]
        .iter()
        .filter_map(|(what, m)| m.map(|m| format!("{what} ≤ {:.1} mm", m * 1e3)))
        .collect();
    let _ = writeln!(
        out,
        "Frame: {}. Tolerance: {}. Verdict: **{}**.",
        r.frame,
        if tolerance.is_empty() {
            "none given (figures only)".to_string()
        } else {
            tolerance.join(", ")
        },
        r.verdict.word()
    );
    for e in t.exceeded.iter().chain(&t.incomplete) {
        let _ = writeln!(out, "- {e}");
    }
    if let Some(c) = &r.control {
        control_section(&mut out, c);
    }
    if let Some(p) = &r.perimeter {
        perimeter_section(&mut out, p);
    }
    if let Some(rel) = &r.relations {
        relations_section(&mut out, rel);
    }
    if let Some(p) = &r.poses {
        poses_section(&mut out, p);
    }
    let a = &r.adjustment;
    let _ = writeln!(
        out,
        "\n## Adjustment\n\ns0 = {}; {}; global test {}.",
        a.s0.map_or("–".into(), |v| format!("{v:.3}")),
        a.counts.map_or("sizes not reported".into(), |c| format!(
            "{} observations ({} rejected) with {} components, {} unknowns, redundancy {}",
            c.observations, c.rejected, c.components, c.unknowns, c.redundancy
        )),
        match a.global_test_passed {
            Some(true) => "passed",
            Some(false) => "failed",
            None => "–",
        }
    );
    out
}

/// A section's title with its source, the datum it was compared in (where it has one),
/// and the head of its table of figures.
fn section_head(out: &mut String, title: &str, source: &str, datum: Option<&Option<Datum>>) {
    let _ = writeln!(out, "\n## {title} ({source})");
    if let Some(d) = datum {
        datum_line(out, d);
    }
    out.push_str("| figure | value |\n|---|---|\n");
}

/// The control points: the datum, the figures, the accuracy statement and every point.
fn control_section(out: &mut String, c: &super::ControlSection) {
    let s = &c.outcome.stats;
    section_head(out, "Control points", &c.source, Some(&c.outcome.datum));
    let rows = [
        (
            "matched (corners + walls)",
            format!("{} ({} + {})", s.n, s.corners, s.walls),
        ),
        ("unmatched", c.outcome.unmatched.len().to_string()),
        (
            "blunders (> 3 robust σ, in view: not in the figures, in the verdict)",
            listed(&c.outcome.outliers),
        ),
        (
            "not in the plan (> 3 robust σ, behind the feature matched, as its station saw it)",
            listed(&c.outcome.not_in_plan),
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
    match &c.outcome.statement {
        AccuracyStatement::Tested { ce95_m, points } => {
            let _ = writeln!(
                out,
                "\nTested {ce95_m:.4} m horizontal accuracy at 95 % confidence level (NSSDA / ASPRS 2014, {points} check points)."
            );
        }
        AccuracyStatement::NotStated { reason } => {
            let _ = writeln!(out, "\nNo NSSDA accuracy statement: {reason}.");
        }
    }
    check_points(out, &c.outcome);
}

/// The perimeter: the datum and how far the plan is from it.
fn perimeter_section(out: &mut String, p: &super::PerimeterSection) {
    let o = &p.outcome;
    section_head(out, "Perimeter", &p.source, Some(&o.datum));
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

/// The ground-truth relations scored.
fn relations_section(out: &mut String, rel: &super::RelationsSection) {
    let o = &rel.outcome;
    section_head(out, "Ground-truth relations", &rel.source, None);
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

/// The stations against the truth poses.
fn poses_section(out: &mut String, p: &super::PosesSection) {
    let o = &p.outcome;
    section_head(out, "Truth poses", &p.source, Some(&o.datum));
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
    if !o.left_out.is_empty() {
        let _ = writeln!(
            out,
            "| left out of the datum (beyond 3 robust σ) | {} |",
            o.left_out.join(", ")
        );
    }
    let _ = writeln!(
        out,
        "| RPE RMSE, mm / deg | {} / {} |",
        mm(o.rpe_rmse_m),
        o.rpe_heading_rmse_deg
            .map_or("–".into(), |v| format!("{v:.4}"))
    );
}

/// The station table and the processing history.
pub(super) fn appendix(r: &Report) -> String {
    let mut out = String::new();
    stations(&mut out, r);
    out.push_str("\n## Appendix: provenance\n\n| stage | version | parameters |\n|---|---|---|\n");
    for p in &r.provenance {
        let _ = writeln!(out, "| {} | {} | `{}` |", p.stage, p.version, p.parameters);
    }
    out
}

/// The stations' coordinates with their σ and 95 % ellipse, as drawn in the plan.
fn stations(out: &mut String, r: &Report) {
    if r.stations.is_empty() {
        return;
    }
    let _ = writeln!(
        out,
        "\n## Appendix: stations\n\nIn {}; σ and the 95 % ellipse (direction \
         counter-clockwise from x) from the adjustment's covariance. Controlled: no single \
         constraint's loss would cut the station from the datum (in a CRS, its own GNSS \
         antennas hold it, or the network does).\n",
        match r.datum() {
            Some(_) => "the truth's frame (the plan moved by the datum above)".to_string(),
            None => format!("the plan's frame ({})", r.frame),
        }
    );
    out.push_str(
        "| station | x, m | y, m | σx, mm | σy, mm | σxy, mm² | ellipse 95 % a / b, mm | direction, ° | controlled |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    for s in &r.stations {
        let [cxx, cxy, cyx, cyy] = s.covariance;
        let (a, b, dir) = ellipse95(&Matrix2::new(cxx, cxy, cyx, cyy));
        let _ = writeln!(
            out,
            "| {} | {:.4} | {:.4} | {:.2} | {:.2} | {:.3} | {:.2} / {:.2} | {:.1} | {} |",
            s.name,
            s.x,
            s.y,
            cxx.max(0.0).sqrt() * 1e3,
            cyy.max(0.0).sqrt() * 1e3,
            cxy * 1e6,
            a * 1e3,
            b * 1e3,
            dir.to_degrees(),
            match (s.controlled, s.covariance == [0.0; 4]) {
                (_, true) => "held (datum)",
                (true, false) => "yes",
                (false, false) => "no",
            }
        );
    }
}

/// Points with their d, for a table cell.
fn listed(points: &[Difference]) -> String {
    if points.is_empty() {
        return "none".into();
    }
    points
        .iter()
        .map(|d| format!("{} {:.1} mm", d.id, d.d * 1e3))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Every control point with its residual and status, by id.
fn check_points(out: &mut String, o: &ControlOutcome) {
    let mut rows: Vec<(&str, String)> = Vec::new();
    for (list, status) in [
        (&o.differences, "used"),
        (&o.outliers, "excluded: blunder (> 3 robust σ, in view)"),
        (&o.not_in_plan, "not in plan: occluded"),
    ] {
        for d in list {
            rows.push((
                &d.id,
                format!(
                    "| {} | {} | {:.1} | {:.1} | {:.1} | {status} |",
                    d.id,
                    match d.kind {
                        Kind::Corner => "corner",
                        Kind::Wall => "wall",
                        Kind::Vertex => "vertex",
                    },
                    d.dx * 1e3,
                    d.dy * 1e3,
                    d.d * 1e3
                ),
            ));
        }
    }
    for u in &o.unmatched {
        rows.push((
            &u.id,
            format!("| {} | | | | | unmatched: {} |", u.id, u.reason()),
        ));
    }
    rows.sort_by(|a, b| a.0.cmp(b.0));
    out.push_str(
        "\n### Check points\n\nd is the distance for a corner, the perpendicular for a wall.\n\n\
         | point | kind | dx, mm | dy, mm | d, mm | status |\n|---|---|---|---|---|---|\n",
    );
    for (_, row) in rows {
        out.push_str(&row);
        out.push('\n');
    }
}
