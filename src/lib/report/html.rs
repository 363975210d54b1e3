//! The report as one self-contained HTML file: the Markdown's figures as tables and the
//! plots as inline SVG drawn with plotters: the plan over the truth with exaggerated
//! difference vectors and a scale bar (seed 001 Fig. 7b), station error ellipses, and the
//! histogram of |d| (Fig. 7f). No scripts, no network.

use super::{Report, StationMark, markdown};
use crate::algo::compare::{ControlOutcome, Difference, Histogram};
use crate::error::{Error, Result};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

const W: u32 = 900;
const H: u32 = 640;

fn plot_error<E: std::fmt::Display>(e: E) -> Error {
    Error::library("plotters", format!("drawing a plot failed: {e}"))
}

/// The bounding box of everything drawn, with a margin.
fn bounds(r: &Report, diffs: &[&Difference]) -> (f64, f64, f64, f64) {
    let mut xs: Vec<f64> = Vec::new();
    let mut ys: Vec<f64> = Vec::new();
    for s in &r.segments {
        xs.extend([s[0], s[2]]);
        ys.extend([s[1], s[3]]);
    }
    for d in diffs {
        xs.push(d.x);
        ys.push(d.y);
    }
    for o in r.outlines.iter().flatten() {
        xs.push(o[0]);
        ys.push(o[1]);
    }
    let lo = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (x0, x1, y0, y1) = (lo(&xs), hi(&xs), lo(&ys), hi(&ys));
    if !x0.is_finite() {
        return (-1.0, 1.0, -1.0, 1.0);
    }
    // Equal scale on both axes: widen the narrower span.
    let span = ((x1 - x0) / f64::from(W)).max((y1 - y0) / f64::from(H)) * 1.1;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (hx, hy) = (0.5 * span * f64::from(W), 0.5 * span * f64::from(H));
    (cx - hx, cx + hx, cy - hy, cy + hy)
}

/// A round scale-bar length near a fifth of `span`.
fn nice(span: f64) -> f64 {
    let raw = span / 5.0;
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|v| *v >= raw)
        .unwrap_or(raw)
}

/// Check points drawn alike: one status, one symbol.
struct Group<'a> {
    label: &'static str,
    points: Vec<&'a Difference>,
    color: RGBColor,
    marker: Marker,
}

#[derive(Clone, Copy)]
enum Marker {
    Dot,
    Cross,
    Triangle,
}

/// A status's symbol at `at`, in data or in legend coordinates.
fn symbol<DB: DrawingBackend, C: Clone + 'static>(
    marker: Marker,
    at: C,
    color: RGBColor,
) -> DynElement<'static, DB, C> {
    match marker {
        Marker::Dot => Circle::new(at, 3, color.filled()).into_dyn(),
        Marker::Cross => Cross::new(at, 5, color.stroke_width(2)).into_dyn(),
        Marker::Triangle => TriangleMarker::new(at, 5, color.filled()).into_dyn(),
    }
}

/// The control points by status: used, blunders, not in the plan.
fn control_groups(c: &ControlOutcome) -> Vec<Group<'_>> {
    vec![
        Group {
            label: "control point, used",
            points: c.differences.iter().collect(),
            color: BLUE,
            marker: Marker::Dot,
        },
        Group {
            label: "control point, excluded: blunder",
            points: c.outliers.iter().collect(),
            color: RGBColor(230, 120, 0),
            marker: Marker::Cross,
        },
        Group {
            label: "control point, not in plan: occluded",
            points: c.not_in_plan.iter().collect(),
            color: RGBColor(140, 0, 160),
            marker: Marker::Triangle,
        },
    ]
}

/// The plan, the truth points by status with their difference vectors ×`exaggeration`,
/// the unmatched control points and the station ellipses.
fn plan_svg(r: &Report, groups: &[Group], title: &str) -> Result<String> {
    let diffs: Vec<&Difference> = groups
        .iter()
        .flat_map(|g| g.points.iter().copied())
        .collect();
    let (x0, x1, y0, y1) = bounds(r, &diffs);
    let (exaggeration, ellipse_scale) = scales(r, &diffs, x1 - x0);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x, m")
            .y_desc("y, m")
            .draw()
            .map_err(plot_error)?;
        chart
            .draw_series(r.segments.iter().map(|s| {
                PathElement::new(
                    vec![(s[0], s[1]), (s[2], s[3])],
                    RGBColor(90, 90, 90).stroke_width(1),
                )
            }))
            .map_err(plot_error)?
            .label("plan (placed wall segments)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], RGBColor(90, 90, 90)));
        draw_truth(&mut chart, r, groups)?;
        chart
            .draw_series(diffs.iter().map(|d| {
                PathElement::new(
                    vec![
                        (d.x, d.y),
                        (d.x + exaggeration * d.dx, d.y + exaggeration * d.dy),
                    ],
                    RED.stroke_width(2),
                )
            }))
            .map_err(plot_error)?
            .label(format!("difference plan − truth × {exaggeration}"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], RED.stroke_width(2)));
        chart
            .draw_series(
                r.stations
                    .iter()
                    .map(|s| PathElement::new(ellipse(s, ellipse_scale), MAGENTA.stroke_width(1))),
            )
            .map_err(plot_error)?
            .label(format!("station 1σ ellipses × {ellipse_scale}"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], MAGENTA));
        scale_bar(&mut chart, (x0, x1, y0, y1), exaggeration)?;
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// The truth on the plot: the perimeter's outlines, the points by status, the unmatched
/// control points.
fn draw_truth<'a>(chart: &mut Plot<'a, 'a>, r: &Report, groups: &[Group]) -> Result<()> {
    for o in &r.outlines {
        chart
            .draw_series(std::iter::once(PathElement::new(
                o.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>(),
                GREEN.stroke_width(2),
            )))
            .map_err(plot_error)?;
    }
    for g in groups.iter().filter(|g| !g.points.is_empty()) {
        let (color, marker) = (g.color, g.marker);
        chart
            .draw_series(g.points.iter().map(|d| symbol(marker, (d.x, d.y), color)))
            .map_err(plot_error)?
            .label(g.label)
            .legend(move |(x, y)| symbol(marker, (x + 8, y), color));
    }
    if !r.unmatched_marks.is_empty() {
        chart
            .draw_series(
                r.unmatched_marks
                    .iter()
                    .map(|p| Circle::new((p[0], p[1]), 4, BLACK.stroke_width(1))),
            )
            .map_err(plot_error)?
            .label("control point, unmatched")
            .legend(|(x, y)| Circle::new((x + 8, y), 4, BLACK.stroke_width(1)));
    }
    Ok(())
}

/// How much the difference vectors are drawn enlarged (at up to a twentieth of the plot's
/// `width`) and the station ellipses (at up to a sixtieth), as round numbers.
fn scales(r: &Report, diffs: &[&Difference], width: f64) -> (f64, f64) {
    let max_d = diffs.iter().map(|d| d.dx.hypot(d.dy)).fold(0.0, f64::max);
    let exaggeration = if max_d > 0.0 {
        nice(width / 20.0 / max_d * 5.0)
    } else {
        1.0
    };
    let max_sd = r
        .stations
        .iter()
        .map(|s| s.covariance[0].max(s.covariance[3]).max(0.0).sqrt())
        .fold(0.0, f64::max);
    let ellipse_scale = if max_sd > 0.0 {
        nice(width / 60.0 / max_sd * 5.0)
    } else {
        1.0
    };
    (exaggeration, ellipse_scale)
}

/// A station's 1σ position ellipse × `scale`, as a closed outline of 49 points.
fn ellipse(s: &StationMark, scale: f64) -> Vec<(f64, f64)> {
    let c = nalgebra::Matrix2::new(
        s.covariance[0],
        s.covariance[1],
        s.covariance[2],
        s.covariance[3],
    );
    let e = nalgebra::SymmetricEigen::new(c);
    let (a, b) = (
        e.eigenvalues[0].max(0.0).sqrt(),
        e.eigenvalues[1].max(0.0).sqrt(),
    );
    let v = e.eigenvectors.column(0);
    let phi = v[1].atan2(v[0]);
    (0..=48)
        .map(|k| {
            let t = std::f64::consts::TAU * f64::from(k) / 48.0;
            let (u, w) = (scale * a * t.cos(), scale * b * t.sin());
            (
                s.x + u * phi.cos() - w * phi.sin(),
                s.y + u * phi.sin() + w * phi.cos(),
            )
        })
        .collect()
}

type Plot<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The scale bar of the exaggerated vectors, in the lower left corner of `bounds`.
fn scale_bar(
    chart: &mut Plot<'_, '_>,
    (x0, x1, y0, y1): (f64, f64, f64, f64),
    exaggeration: f64,
) -> Result<()> {
    let bar = nice((x1 - x0) / 5.0);
    let (bx, by) = (x0 + 0.04 * (x1 - x0), y0 + 0.05 * (y1 - y0));
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(bx, by), (bx + bar, by)],
            BLACK.stroke_width(3),
        )))
        .map_err(plot_error)?;
    chart
        .draw_series(std::iter::once(Text::new(
            format!(
                "{bar} m plan; {:.1} mm difference",
                bar / exaggeration * 1e3
            ),
            (bx, by + 0.02 * (y1 - y0)),
            ("sans-serif", 13),
        )))
        .map_err(plot_error)?;
    Ok(())
}

/// The histogram of |d| in millimetres.
fn histogram_svg(h: &Histogram, title: &str) -> Result<String> {
    let w_mm = h.width_m * 1e3;
    let top = h.counts.iter().copied().max().unwrap_or(0).max(1);
    let x1 = (h.counts.len().max(1) as f64) * w_mm;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, 320)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x1, 0u32..top + 1)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc("|d|, mm")
            .y_desc("points")
            .draw()
            .map_err(plot_error)?;
        chart
            .draw_series(h.counts.iter().enumerate().map(|(k, c)| {
                let a = k as f64 * w_mm;
                Rectangle::new([(a, 0), (a + w_mm, *c)], BLUE.mix(0.6).filled())
            }))
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Markdown tables (as [`markdown::render`] writes them) turned into HTML.
fn tables(md: &str) -> String {
    let mut out = String::new();
    let mut in_table = false;
    for line in md.lines() {
        let t = line.trim();
        if t.starts_with('|') {
            if t.starts_with("|---") {
                continue;
            }
            if !in_table {
                out.push_str("<table>\n");
                in_table = true;
            }
            let cells: Vec<String> = t
                .trim_matches('|')
                .split(" | ")
                .map(|c| format!("<td>{}</td>", escape(c.trim().trim_matches('`'))))
                .collect();
            out.push_str(&format!("<tr>{}</tr>\n", cells.concat()));
            continue;
        }
        if in_table {
            out.push_str("</table>\n");
            in_table = false;
        }
        if let Some(h) = t.strip_prefix("### ") {
            out.push_str(&format!("<h3>{}</h3>\n", escape(h)));
        } else if let Some(h) = t.strip_prefix("## ") {
            out.push_str(&format!("<h2>{}</h2>\n", escape(h)));
        } else if let Some(h) = t.strip_prefix("# ") {
            out.push_str(&format!("<h1>{}</h1>\n", escape(h)));
        } else if let Some(h) = t.strip_prefix("- ") {
            out.push_str(&format!("<p class=\"fail\">{}</p>\n", escape(h)));
        } else if !t.is_empty() {
            out.push_str(&format!("<p>{}</p>\n", escape(&t.replace("**", ""))));
        }
    }
    if in_table {
        out.push_str("</table>\n");
    }
    out
}

/// Writes the HTML report.
pub fn render(r: &Report) -> Result<String> {
    let mut figures = String::new();
    if let Some(c) = &r.control {
        figures += &plan_svg(
            r,
            &control_groups(&c.outcome),
            "Plan and control points: difference vectors",
        )?;
        figures += &histogram_svg(&c.outcome.histogram, "Histogram of |d| at control points")?;
    }
    if let Some(p) = &r.perimeter {
        let vertices = Group {
            label: "perimeter vertex",
            points: p.outcome.differences.iter().collect(),
            color: BLUE,
            marker: Marker::Dot,
        };
        figures += &plan_svg(r, &[vertices], "Plan and perimeter: vertex deviations")?;
        figures += &histogram_svg(
            &p.outcome.histogram,
            "Histogram of perimeter vertex deviations",
        )?;
    }
    if r.control.is_none() && r.perimeter.is_none() {
        figures += &plan_svg(r, &[], "Plan and station error ellipses")?;
    }
    Ok(format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>stopgo accuracy report: {title}</title>\n<style>\n\
         body {{ font-family: sans-serif; max-width: 960px; margin: 1em auto; color: #222; }}\n\
         table {{ border-collapse: collapse; margin: 0.5em 0; }}\n\
         td {{ border: 1px solid #bbb; padding: 2px 8px; font-size: 14px; overflow-wrap: anywhere; }}\n\
         tr:first-child td {{ font-weight: bold; background: #eee; }}\n\
         tr {{ break-inside: avoid; }}\n\
         .fail {{ color: #b00; font-weight: bold; }}\n\
         svg {{ display: block; margin: 1em 0; max-width: 100%; height: auto; break-inside: avoid; }}\n\
         @page {{ size: A4; margin: 15mm; }}\n\
         @media print {{ body {{ max-width: none; margin: 0; }} td {{ font-size: 9pt; }} \
         h2 {{ break-after: avoid; }} }}\n</style>\n</head>\n<body>\n{body}\n{figures}\n{appendix}\n</body>\n</html>\n",
        title = escape(r.header.project.as_deref().unwrap_or(&r.survey)),
        body = tables(&markdown::body(r)),
        appendix = tables(&markdown::appendix(r)),
    ))
}
