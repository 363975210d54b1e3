//! Ground truth as plain text: control points and perimeters in CSV, perimeters also in
//! GeoJSON. Columns are found by the header line's names, in any order; `#` lines are
//! comments.
//!
//! Control points: `id,x,y` required; `z`, `sigma_x`, `sigma_y`, `sigma_z`, `code`
//! optional (m; a missing σ is 0, unknown). Perimeters: `id,x,y[,z]`, one row per vertex
//! in order, consecutive rows with the same id forming one perimeter.

use super::text::excerpt;
use crate::error::{Error, Result};
use crate::model::ControlPoint;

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

/// Data rows of a CSV text: (line, fields) after the header, plus the header.
fn rows<'a>(
    name: &str,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
    required: &[&str],
) -> Result<(Columns, Vec<Row<'a>>)> {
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
                if fields.len() != cols.names.len() {
                    return Err(Error::parse(
                        name,
                        line,
                        format!("{} fields as in the header", cols.names.len()),
                        format!("{} in {}", fields.len(), excerpt(t)),
                    ));
                }
                out.push((line, fields));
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
    name: &str,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
) -> Result<Vec<ControlPoint>> {
    let (cols, rows) = rows(name, lines, &["id", "x", "y"])?;
    let [id, x, y] = ["id", "x", "y"].map(|c| cols.index(c).unwrap_or_default());
    let [z, sx, sy, sz, code] =
        ["z", "sigma_x", "sigma_y", "sigma_z", "code"].map(|c| cols.index(c));
    rows.iter()
        .map(|(line, f)| {
            Ok(ControlPoint {
                id: f[id].to_string(),
                x: number(name, *line, f, x, "x, m")?,
                y: number(name, *line, f, y, "y, m")?,
                z: optional(name, *line, f, z, "z, m")?,
                sigma_x: optional(name, *line, f, sx, "sigma_x, m")?.unwrap_or(0.0),
                sigma_y: optional(name, *line, f, sy, "sigma_y, m")?.unwrap_or(0.0),
                sigma_z: optional(name, *line, f, sz, "sigma_z, m")?,
                code: code.map(|c| f[c].to_string()).unwrap_or_default(),
            })
        })
        .collect()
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
    let (cols, rows) = rows(name, lines, &["id", "x", "y"])?;
    let [id, x, y] = ["id", "x", "y"].map(|c| cols.index(c).unwrap_or_default());
    let z = cols.index("z");
    let mut out: Vec<Perimeter> = Vec::new();
    for (line, f) in &rows {
        let v = [
            number(name, *line, f, x, "x, m")?,
            number(name, *line, f, y, "y, m")?,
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

/// Reads perimeters from GeoJSON: every Polygon (exterior ring) and LineString, in a
/// Feature, FeatureCollection or bare geometry; the id is the feature's `id` or `name`.
pub fn read_geojson_perimeters(name: &str, text: &str) -> Result<Vec<Perimeter>> {
    let gj: geojson::GeoJson = text
        .parse()
        .map_err(|e| Error::file(name, format!("not GeoJSON: {e}")))?;
    let mut out = Vec::new();
    let mut add = |id: String, g: &geojson::Geometry| -> Result<()> {
        let to3 = |p: &geojson::Position| {
            let s = p.as_slice();
            [s[0], s[1], s.get(2).copied().unwrap_or(0.0)]
        };
        match &g.value {
            geojson::GeometryValue::Polygon { coordinates: rings } => {
                let ring = rings
                    .first()
                    .ok_or_else(|| Error::file(name, format!("{id}: a polygon without rings")))?;
                out.push(Perimeter {
                    id,
                    vertices: ring.iter().map(to3).collect(),
                    closed: true,
                });
            }
            geojson::GeometryValue::LineString { coordinates: line } => out.push(Perimeter {
                id,
                vertices: line.iter().map(to3).collect(),
                closed: false,
            }),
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
