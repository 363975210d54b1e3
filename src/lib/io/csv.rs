//! Ground truth as plain text: control points and perimeters in CSV, perimeters also in
//! GeoJSON. Columns are found by the header line's names, in any order; `#` lines are
//! comments.
//!
//! Control points: `id,x,y` required; `z`, `sigma_x`, `sigma_y`, `sigma_z`, `code`
//! optional (m; a missing σ is 0, unknown). Perimeters: `id,x,y[,z]`, one row per vertex
//! in order, consecutive rows with the same id forming one perimeter.
//! Reference trajectories: `station,time,x,y,heading` (s, m, rad), a row a station.
//!
//! Scans and fixes, for instruments without a driver (`time` is seconds, Unix or since
//! the log's start; angles are radians, counter-clockwise; ranges metres, 0 = no return):
//! - scans, wide: `time,start_angle,angle_step,range_0,…,range_N` (one row a scan;
//!   optional `range_min`, `range_max`, default 0 and the row's longest range);
//! - scans, long: `time,angle,range`, one row a beam, consecutive rows with the same time
//!   forming a scan, its beams evenly spaced;
//! - fixes: `time,latitude,longitude,height,quality[,sigma_e,sigma_n,sigma_u]`, degrees
//!   WGS 84 and ellipsoidal metres; `quality` a name (`none`, `single`, `dgps`,
//!   `rtk-float`, `rtk-fixed`) or a GGA indicator digit; the σ (m, east/north/up) give a
//!   diagonal covariance, else it is unknown.

use super::text::{Recovery, excerpt};
use crate::error::{Error, Result};
use crate::model::gnss::covariance_type;
use crate::model::time::from_seconds;
use crate::model::{ControlPoint, FixQuality, GnssFix, Scan, TruthPose};

/// A surveyed outline: ordered vertices (x, y, z), m.
#[derive(Debug, Clone, PartialEq)]
pub struct Perimeter {
    pub id: String,
    pub vertices: Vec<[f64; 3]>,
    /// Whether the outline is a closed ring (a GeoJSON Polygon).
    pub closed: bool,
}

/// The header's column index of each name, checking the required ones.
struct Columns {
    names: Vec<String>,
}

impl Columns {
    fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
}

/// A data row: its line number and fields.
type Row<'a> = (u64, Vec<&'a str>);

/// Data rows of a CSV text: (line, fields) after the header, plus the header. A row with
/// another number of fields than the header stops the read or, lenient, is skipped.
fn rows<'a>(
    recovery: &mut Recovery,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
    required: &[&str],
) -> Result<(Columns, Vec<Row<'a>>)> {
    let name = recovery.name();
    let mut header = None;
    let mut out = Vec::new();
    for (line, text) in lines {
        let t = text.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = t.split(',').map(str::trim).collect();
        match &header {
            None => {
                let cols = Columns {
                    names: fields.iter().map(|f| f.to_ascii_lowercase()).collect(),
                };
                for r in required {
                    if cols.index(r).is_none() {
                        return Err(Error::parse(
                            name,
                            line,
                            format!("a header line naming the columns {}", required.join(",")),
                            excerpt(t),
                        ));
                    }
                }
                header = Some(cols);
            }
            Some(cols) => {
                if fields.len() == cols.names.len() {
                    out.push((line, fields));
                } else {
                    recovery.bad(
                        line,
                        "CSV rows with another number of fields than the header",
                        &format!("{} fields as in the header", cols.names.len()),
                        &format!("{} in {}", fields.len(), excerpt(t)),
                    )?;
                }
            }
        }
    }
    let header = header.ok_or_else(|| Error::file(name, "no header line"))?;
    Ok((header, out))
}

fn number(name: &str, line: u64, fields: &[&str], i: usize, what: &str) -> Result<f64> {
    fields[i]
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| Error::parse(name, line, what, format!("'{}'", fields[i])))
}

/// A coordinate: a number within [`COORDINATE_LIMIT`](crate::io::world::COORDINATE_LIMIT).
fn coordinate(name: &str, line: u64, fields: &[&str], i: usize, what: &str) -> Result<f64> {
    let limit = crate::io::world::COORDINATE_LIMIT;
    number(name, line, fields, i, what).and_then(|v| {
        if v.abs() <= limit {
            Ok(v)
        } else {
            Err(Error::parse(
                name,
                line,
                format!("{what} within ±{limit:e}"),
                fields[i],
            ))
        }
    })
}

/// Converts each row with `convert`: a row that does not convert stops the read (strict)
/// or is skipped and counted under `reason` (lenient).
fn each_row<'a, T>(
    recovery: &mut Recovery,
    rows: &[Row<'a>],
    reason: &str,
    mut convert: impl FnMut(&Row<'a>) -> Result<T>,
) -> Result<Vec<T>> {
    let mut out = Vec::with_capacity(rows.len());
    for row in rows {
        match convert(row) {
            Ok(v) => out.push(v),
            Err(Error::Parse {
                line,
                expected,
                found,
                ..
            }) => recovery.bad(line, reason, &expected, &found)?,
            Err(e) => return Err(e),
        }
    }
    Ok(out)
}

fn optional(
    name: &str,
    line: u64,
    fields: &[&str],
    i: Option<usize>,
    what: &str,
) -> Result<Option<f64>> {
    match i {
        Some(i) if !fields[i].is_empty() => number(name, line, fields, i, what).map(Some),
        _ => Ok(None),
    }
}

/// Reads control points.
pub fn read_control_points<'a>(
    recovery: &mut Recovery,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
) -> Result<Vec<ControlPoint>> {
    let (cols, rows) = rows(recovery, lines, &["id", "x", "y"])?;
    let name = recovery.name();
    let [id, x, y] = ["id", "x", "y"].map(|c| cols.index(c).unwrap_or_default());
    let [z, sx, sy, sz, code] =
        ["z", "sigma_x", "sigma_y", "sigma_z", "code"].map(|c| cols.index(c));
    each_row(recovery, &rows, "malformed control points", |(line, f)| {
        Ok(ControlPoint {
            id: f[id].to_string(),
            x: coordinate(name, *line, f, x, "x, m")?,
            y: coordinate(name, *line, f, y, "y, m")?,
            z: optional(name, *line, f, z, "z, m")?,
            sigma_x: optional(name, *line, f, sx, "sigma_x, m")?.unwrap_or(0.0),
            sigma_y: optional(name, *line, f, sy, "sigma_y, m")?.unwrap_or(0.0),
            sigma_z: optional(name, *line, f, sz, "sigma_z, m")?,
            code: code.map(|c| f[c].to_string()).unwrap_or_default(),
        })
    })
}

/// Writes control points with every column, so [`read_control_points`] reads them back.
pub fn format_control_points(points: &[ControlPoint]) -> String {
    let mut out = String::from("id,x,y,z,sigma_x,sigma_y,sigma_z,code\n");
    for p in points {
        let opt = |v: Option<f64>| v.map(|v| format!("{v:.4}")).unwrap_or_default();
        out.push_str(&format!(
            "{},{:.4},{:.4},{},{:.4},{:.4},{},{}\n",
            p.id,
            p.x,
            p.y,
            opt(p.z),
            p.sigma_x,
            p.sigma_y,
            opt(p.sigma_z),
            p.code
        ));
    }
    out
}

/// Reads perimeters from CSV.
pub fn read_perimeters<'a>(
    name: &str,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
) -> Result<Vec<Perimeter>> {
    let (cols, rows) = rows(&mut Recovery::strict(name), lines, &["id", "x", "y"])?;
    let [id, x, y] = ["id", "x", "y"].map(|c| cols.index(c).unwrap_or_default());
    let z = cols.index("z");
    let mut out: Vec<Perimeter> = Vec::new();
    for (line, f) in &rows {
        let v = [
            coordinate(name, *line, f, x, "x, m")?,
            coordinate(name, *line, f, y, "y, m")?,
            optional(name, *line, f, z, "z, m")?.unwrap_or(0.0),
        ];
        match out.last_mut() {
            Some(p) if p.id == f[id] => p.vertices.push(v),
            _ => out.push(Perimeter {
                id: f[id].to_string(),
                vertices: vec![v],
                closed: false,
            }),
        }
    }
    for p in &mut out {
        p.closed = p.vertices.len() > 2 && p.vertices.first() == p.vertices.last();
    }
    Ok(out)
}

/// Reads a reference trajectory from CSV: `station,time,x,y,heading` (s, m, rad).
pub fn read_truth_poses<'a>(
    name: &str,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
) -> Result<Vec<TruthPose>> {
    let required = ["station", "time", "x", "y", "heading"];
    let (cols, rows) = rows(&mut Recovery::strict(name), lines, &required)?;
    let [station, time, x, y, heading] = required.map(|c| cols.index(c).unwrap_or_default());
    rows.iter()
        .map(|(line, f)| {
            Ok(TruthPose {
                name: f[station].to_string(),
                stamp_ns: from_seconds(number(name, *line, f, time, "time, s")?),
                x: coordinate(name, *line, f, x, "x, m")?,
                y: coordinate(name, *line, f, y, "y, m")?,
                heading: number(name, *line, f, heading, "heading, rad")?,
            })
        })
        .collect()
}

/// Reads perimeters from GeoJSON: every Polygon (exterior ring) and LineString, in a
/// Feature, FeatureCollection or bare geometry; the id is the feature's `id` or `name`.
pub fn read_geojson_perimeters(name: &str, text: &str) -> Result<Vec<Perimeter>> {
    let gj: geojson::GeoJson = text
        .parse()
        .map_err(|e| Error::file(name, format!("not GeoJSON: {e}")))?;
    let mut out = Vec::new();
    let mut add = |id: String, g: &geojson::Geometry| -> Result<()> {
        let vertices = |coords: &[geojson::Position]| -> Result<Vec<[f64; 3]>> {
            coords
                .iter()
                .map(|p| crate::io::world::position(name, &id, p))
                .collect()
        };
        match &g.value {
            geojson::GeometryValue::Polygon { coordinates: rings } => {
                let ring = rings
                    .first()
                    .ok_or_else(|| Error::file(name, format!("{id}: a polygon without rings")))?;
                let vertices = vertices(ring)?;
                out.push(Perimeter {
                    id,
                    vertices,
                    closed: true,
                });
            }
            geojson::GeometryValue::LineString { coordinates: line } => {
                let vertices = vertices(line)?;
                out.push(Perimeter {
                    id,
                    vertices,
                    closed: false,
                })
            }
            other => {
                return Err(Error::file(
                    name,
                    format!(
                        "{id}: expected a Polygon or LineString, found a {}",
                        other.type_name()
                    ),
                ));
            }
        }
        Ok(())
    };
    let feature_id = |f: &geojson::Feature, i: usize| {
        match &f.id {
            Some(geojson::feature::Id::String(s)) => Some(s.clone()),
            Some(geojson::feature::Id::Number(n)) => Some(n.to_string()),
            None => None,
        }
        .or_else(|| {
            f.property("name")
                .and_then(|v| v.as_str())
                .map(str::to_string)
        })
        .unwrap_or_else(|| format!("P{}", i + 1))
    };
    match &gj {
        geojson::GeoJson::Geometry(g) => add("P1".into(), g)?,
        geojson::GeoJson::Feature(f) => {
            if let Some(g) = &f.geometry {
                add(feature_id(f, 0), g)?;
            }
        }
        geojson::GeoJson::FeatureCollection(fc) => {
            for (i, f) in fc.features.iter().enumerate() {
                if let Some(g) = &f.geometry {
                    add(feature_id(f, i), g)?;
                }
            }
        }
    }
    Ok(out)
}

/// Reads scans, wide or long form (see the module doc); `frame_id` names their frame.
pub fn read_scans<'a>(
    recovery: &mut Recovery,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
    frame_id: &str,
) -> Result<Vec<Scan>> {
    let (cols, rows) = rows(recovery, lines, &["time"])?;
    let name = recovery.name();
    let scan = |stamp_ns,
                start_angle,
                angle_step,
                ranges: Vec<f32>,
                min: Option<f32>,
                max: Option<f32>| Scan {
        stamp_ns,
        frame_id: frame_id.to_string(),
        start_angle,
        angle_step,
        range_max: max.unwrap_or_else(|| ranges.iter().copied().fold(0.0, f32::max)),
        ranges,
        intensities: Vec::new(),
        range_min: min.unwrap_or(0.0),
        range_sigma: Vec::new(),
    };
    let time = cols.index("time").unwrap_or_default();
    if let (Some(angle), Some(range)) = (cols.index("angle"), cols.index("range")) {
        // Long form: (time, first angle, step, ranges) per scan.
        let mut out: Vec<(f64, f64, Option<f64>, Vec<f32>)> = Vec::new();
        each_row(recovery, &rows, "malformed scan rows", |(line, f)| {
            let t = number(name, *line, f, time, "time, s")?;
            let a = number(name, *line, f, angle, "angle, rad")?;
            let r = number(name, *line, f, range, "range, m")? as f32;
            match out.last_mut() {
                Some((t0, a0, step, ranges)) if *t0 == t => {
                    let s = *step.get_or_insert(a - *a0);
                    let expected = *a0 + s * ranges.len() as f64;
                    if (a - expected).abs() > 1e-6 || s == 0.0 {
                        return Err(Error::parse(
                            name,
                            *line,
                            format!("evenly spaced beams, angle {expected:.6} rad"),
                            format!("'{}'", f[angle]),
                        ));
                    }
                    ranges.push(r);
                }
                _ => out.push((t, a, None, vec![r])),
            }
            Ok(())
        })?;
        return Ok(out
            .into_iter()
            .map(|(t, a, step, ranges)| {
                scan(from_seconds(t), a, step.unwrap_or(0.0), ranges, None, None)
            })
            .collect());
    }
    let [start, step] = ["start_angle", "angle_step"].map(|c| cols.index(c));
    let (Some(start), Some(step)) = (start, step) else {
        return Err(Error::file(
            name,
            "a scan CSV needs the columns time,start_angle,angle_step,range_0,… or time,angle,range",
        ));
    };
    let beams: Vec<usize> = (0..)
        .map_while(|i| cols.index(&format!("range_{i}")))
        .collect();
    let [min, max] = ["range_min", "range_max"].map(|c| cols.index(c));
    each_row(recovery, &rows, "malformed scan rows", |(line, f)| {
        let ranges = beams
            .iter()
            .map(|&i| number(name, *line, f, i, "range, m").map(|r| r as f32))
            .collect::<Result<Vec<f32>>>()?;
        Ok(scan(
            from_seconds(number(name, *line, f, time, "time, s")?),
            number(name, *line, f, start, "start_angle, rad")?,
            number(name, *line, f, step, "angle_step, rad")?,
            ranges,
            optional(name, *line, f, min, "range_min, m")?.map(|v| v as f32),
            optional(name, *line, f, max, "range_max, m")?.map(|v| v as f32),
        ))
    })
}

/// A fix quality by name or GGA indicator digit.
fn quality(s: &str) -> Option<FixQuality> {
    FixQuality::ALL
        .into_iter()
        .find(|q| q.as_str() == s)
        .or_else(|| s.parse().ok().map(super::nmea::fix_quality))
}

/// Reads fixes of the antenna `antenna` (see the module doc).
pub fn read_fixes<'a>(
    recovery: &mut Recovery,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
    antenna: &str,
) -> Result<Vec<GnssFix>> {
    let required = ["time", "latitude", "longitude", "height", "quality"];
    let (cols, rows) = rows(recovery, lines, &required)?;
    let name = recovery.name();
    let [t, lat, lon, h, q] = required.map(|c| cols.index(c).unwrap_or_default());
    let sigmas = ["sigma_e", "sigma_n", "sigma_u"].map(|c| cols.index(c));
    each_row(recovery, &rows, "malformed fixes", |(line, f)| {
        let quality = quality(f[q]).ok_or_else(|| {
            Error::parse(
                name,
                *line,
                "a fix quality (none, single, dgps, rtk-float, rtk-fixed or 0–9)",
                format!("'{}'", f[q]),
            )
        })?;
        let mut cov = [0.0; 9];
        let mut kind = covariance_type::UNKNOWN;
        let what = ["sigma_e, m", "sigma_n, m", "sigma_u, m"];
        for (k, col) in sigmas.iter().enumerate() {
            if let Some(s) = optional(name, *line, f, *col, what[k])? {
                cov[4 * k] = s * s;
                kind = covariance_type::DIAGONAL_KNOWN;
            }
        }
        Ok(GnssFix {
            stamp_ns: from_seconds(number(name, *line, f, t, "time, s")?),
            antenna: antenna.to_string(),
            latitude: number(name, *line, f, lat, "latitude, degrees")?,
            longitude: number(name, *line, f, lon, "longitude, degrees")?,
            altitude: number(name, *line, f, h, "height, m")?,
            position_covariance: cov,
            position_covariance_type: kind,
            quality,
            satellites: 0,
            hdop: None,
            sentence: "CSV".into(),
        })
    })
}
