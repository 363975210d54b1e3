//! What `stopgo plan` writes: the next station, the ranked candidates, the path and the
//! open gaps as GeoJSON in the survey's frame (what a tablet in the field or QGIS shows),
//! and a PNG of the score map over the occupancy grid.

use crate::algo::plan::explore::Exploration;
use crate::algo::plan::{Candidate, Gap, Outcome};
use crate::error::{Error, Result};
use crate::io::export::{Frame, feature_collection, geojson_feature};
use crate::io::path::{Temporary, write_file_atomic};
use crate::io::raster::write_rgb_png;
use crate::model::grid::{Occupancy, Thresholds};
use base64::Engine;
use geojson::GeometryValue;
use nalgebra::{Point2, Vector2};
use serde_json::{Map, Value as Json, json};
use std::path::Path;

/// `x` rounded to `digits` decimals: cell centres print as 1.05, not 1.0499999999999998.
fn round(x: f64, digits: i32) -> f64 {
    let scale = 10f64.powi(digits);
    (x * scale).round() / scale
}

/// A position to 0.1 mm.
fn xy(p: &Point2<f64>) -> [f64; 2] {
    [round(p.x, 4), round(p.y, 4)]
}

/// A unit vector to 1e-6.
fn vector(v: &Vector2<f64>) -> Json {
    json!([round(v.x, 6), round(v.y, 6)])
}

fn point(p: &Point2<f64>, properties: Json) -> geojson::Feature {
    geojson_feature(GeometryValue::new_point(xy(p)), properties)
}

fn line(points: &[Point2<f64>], properties: Json) -> geojson::Feature {
    geojson_feature(
        GeometryValue::new_line_string(points.iter().map(xy)),
        properties,
    )
}

fn candidate(c: &Candidate, kind: &str, rank: usize) -> geojson::Feature {
    point(
        &c.position,
        json!({
            "kind": kind,
            "rank": rank,
            "score": c.score,
            "gaps_seen": c.gaps.len(),
            "gaps": c.gaps,
            "travel_m": c.travel,
        }),
    )
}

fn gap(id: usize, g: &Gap) -> geojson::Feature {
    point(
        &g.position,
        json!({
            "kind": "gap",
            "id": id,
            "direction": vector(&g.direction),
            "normal": vector(&g.normal),
            "fragment": g.fragment,
            "counter": g.counter,
            "given_up": g.given_up,
            "partner": g.partner.map(|p| p.0),
            "d_gg_m": g.partner.map(|p| p.1),
        }),
    )
}

fn gaps(out: &Outcome) -> impl Iterator<Item = geojson::Feature> + '_ {
    out.gaps.iter().enumerate().map(|(i, g)| gap(i, g))
}

/// Summary members of a plan: counts a reader checks first.
fn summary(out: &Outcome) -> Json {
    json!({
        "gaps": out.gaps.len(),
        "open_gaps": out.open_gaps(),
        "given_up": out.gaps.len() - out.open_gaps(),
        "candidates": out.candidates.len(),
        "path_length_m": out.path_length,
    })
}

/// One plan step as GeoJSON: the next station (rank 1), the other candidates, the path to
/// the next station and every gap, in that order.
///
/// # Errors
/// When a number is not finite.
pub fn plan_geojson(out: &Outcome, crs: Option<&str>) -> Result<String> {
    let mut features = Vec::new();
    for (k, c) in out.candidates.iter().enumerate() {
        let kind = if k == 0 { "next_station" } else { "candidate" };
        features.push(candidate(c, kind, k + 1));
    }
    if !out.path.is_empty() {
        features.push(line(
            &out.path,
            json!({"kind": "path", "length_m": out.path_length}),
        ));
    }
    features.extend(gaps(out));
    let mut members = Map::new();
    members.insert("plan".into(), summary(out));
    feature_collection("plan", Frame::of_survey(crs), members, features)
}

/// An exploration as GeoJSON: its stations in order, the path through them, and the gaps
/// of the last plan. Timing is left out, so the file depends on the inputs alone.
///
/// # Errors
/// When a number is not finite.
pub fn exploration_geojson(e: &Exploration, crs: Option<&str>) -> Result<String> {
    let mut features: Vec<geojson::Feature> = e
        .visits
        .iter()
        .enumerate()
        .map(|(k, v)| {
            point(
                &v.position,
                json!({
                    "kind": "station",
                    "order": k + 1,
                    "gaps_targeted": v.targeted,
                    "leg_m": v.path_length,
                }),
            )
        })
        .collect();
    let route: Vec<Point2<f64>> = e
        .visits
        .iter()
        .flat_map(|v| {
            if v.path.is_empty() {
                vec![v.position]
            } else {
                v.path.clone()
            }
        })
        .collect();
    features.push(line(
        &route,
        json!({"kind": "path", "length_m": e.path_length}),
    ));
    features.extend(gaps(&e.last));
    let mut members = Map::new();
    members.insert(
        "exploration".into(),
        json!({
            "stations": e.visits.len(),
            "path_length_m": e.path_length,
            "wall_length_m": e.completeness.wall_length,
            "observed_m": e.completeness.observed,
            "completeness": e.completeness.share(),
            "capped": e.capped,
            "open_gaps": e.last.open_gaps(),
        }),
    );
    feature_collection("exploration", Frame::of_survey(crs), members, features)
}

const UNKNOWN: [u8; 3] = [205, 205, 205];
const OCCUPIED: [u8; 3] = [0, 0, 0];
const FREE: [u8; 3] = [254, 254, 254];
/// Free but within the trolley's radius of an obstacle or unknown space.
const BUFFER: [u8; 3] = [225, 232, 240];
const GAP: [u8; 3] = [220, 20, 20];
const OPEN_PATH: [u8; 3] = [200, 0, 200];
const NEXT: [u8; 3] = [0, 170, 0];

/// Low scores dark blue, high ones yellow (a short viridis-like ramp).
fn ramp(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 4] = [
        [68.0, 1.0, 84.0],
        [49.0, 104.0, 142.0],
        [53.0, 183.0, 121.0],
        [253.0, 231.0, 37.0],
    ];
    let x = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let k = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - k as f64;
    let c = |j: usize| (STOPS[k][j] + f * (STOPS[k + 1][j] - STOPS[k][j])).round() as u8;
    [c(0), c(1), c(2)]
}

/// The score map over the grid as a PNG: occupied black, free white, the trolley's buffer
/// pale blue, unknown grey, candidates from dark blue (low S_p) to yellow (high), gaps
/// red, the path magenta and the next station green.
///
/// # Errors
/// When GDAL cannot write the file.
pub fn write_score_png(path: &Path, out: &Outcome, thresholds: Thresholds) -> Result<()> {
    let g = &out.grid;
    let (lo, hi) = out
        .scores
        .iter()
        .filter(|s| !s.is_nan())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &s| {
            (a.min(s), b.max(s))
        });
    let span = (hi - lo).max(f64::MIN_POSITIVE);
    let mut colour: Vec<[u8; 3]> = (0..g.log_odds.len())
        .map(|i| {
            if !out.scores[i].is_nan() {
                return ramp((out.scores[i] - lo) / span);
            }
            match g.classify(i, thresholds.occupied, thresholds.free) {
                Occupancy::Occupied => OCCUPIED,
                Occupancy::Unknown => UNKNOWN,
                Occupancy::Free if out.accessible[i] => FREE,
                Occupancy::Free => BUFFER,
            }
        })
        .collect();
    let mut paint = |p: &Point2<f64>, c: [u8; 3]| {
        if let Some(i) = g.cell_of(p.x, p.y) {
            colour[i] = c;
        }
    };
    for w in out.path.windows(2) {
        let steps = ((w[1] - w[0]).norm() / (0.5 * g.resolution))
            .ceil()
            .max(1.0) as usize;
        for k in 0..=steps {
            paint(
                &(w[0] + (w[1] - w[0]) * (k as f64 / steps as f64)),
                OPEN_PATH,
            );
        }
    }
    for gp in &out.gaps {
        paint(&gp.position, GAP);
    }
    if let Some(c) = out.next() {
        for dx in [-1.0, 0.0, 1.0] {
            for dy in [-1.0, 0.0, 1.0] {
                let d = Vector2::new(dx, dy) * g.resolution;
                paint(&(c.position + d), NEXT);
            }
        }
    }
    write_rgb_png(path, g, &colour)
}

/// Pixels per grid cell in the HTML view.
const HTML_SCALE: usize = 6;

/// A self-contained HTML view of one plan step: the score map (as `write_score_png` draws
/// it, embedded), its legend, and the ranked candidates.
///
/// # Errors
/// When the picture or the page cannot be written; nothing is left at `path` then.
pub fn write_html(path: &Path, out: &Outcome, thresholds: Thresholds) -> Result<()> {
    let png = Temporary::beside(path, Some("png"));
    write_score_png(png.path(), out, thresholds)?;
    let bytes = std::fs::read(png.path()).map_err(|e| Error::io(png.path(), e))?;
    drop(png);
    let picture = base64::engine::general_purpose::STANDARD.encode(bytes);
    let g = &out.grid;
    let mut rows = String::new();
    for (k, c) in out.candidates.iter().enumerate() {
        rows.push_str(&format!(
            "<tr><td>{}</td><td>{:.2}</td><td>{:.2}</td><td>{:.1}</td><td>{}</td><td>{:.2}</td></tr>\n",
            k + 1,
            c.position.x,
            c.position.y,
            c.score,
            c.gaps.len(),
            c.travel
        ));
    }
    let html = format!(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>stopgo plan</title>\n\
         <style>body{{font-family:sans-serif;margin:1.5em}}img{{image-rendering:pixelated;\
         border:1px solid #999}}td,th{{padding:0 .6em;text-align:right}}</style></head><body>\n\
         <h1>Next station</h1>\n<p>{} gaps, {} given up; path {:.2} m. Grid {} × {} cells of \
         {} m, lower-left corner ({:.2}, {:.2}), north up.</p>\n\
         <img width=\"{}\" height=\"{}\" alt=\"score map\" src=\"data:image/png;base64,{picture}\">\n\
         <p>Occupied black, free white, within the trolley's radius of an obstacle or unknown \
         space pale blue, unknown grey; candidates from dark blue (low S<sub>p</sub>) to yellow \
         (high); gaps red, the path magenta, the next station green.</p>\n\
         <table><tr><th>rank</th><th>x, m</th><th>y, m</th><th>S<sub>p</sub></th>\
         <th>gaps seen</th><th>travel, m</th></tr>\n{rows}</table>\n</body></html>\n",
        out.gaps.len(),
        out.gaps.len() - out.open_gaps(),
        out.path_length,
        g.width,
        g.height,
        g.resolution,
        g.origin[0],
        g.origin[1],
        g.width * HTML_SCALE,
        g.height * HTML_SCALE,
    );
    write_file_atomic(path, html.as_bytes())
}
