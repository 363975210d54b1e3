//! Reading a simulation world (GeoJSON walls and obstacles) and station lists (CSV).
//!
//! World conventions: every LineString, Polygon ring and their Multi forms are walls; a
//! Point with a numeric `radius` property is a round obstacle; a feature with
//! `"perimeter": true` also gives the perimeter vertices (ids from an `ids` array
//! property, else `P1`, `P2`, …). The CRS is a top-level `crs` member, either a string
//! (`"EPSG:32633"`) or the 2008 form `{"type": "name", "properties": {"name": …}}`.

use crate::error::{Error, Result};
use crate::model::pose2;
use crate::model::world::StationPlan;
use crate::model::world::{Obstacle, Wall, World};
use geojson::{GeoJson, GeometryValue, Position};
use nalgebra::Point2;
use std::path::Path;

/// The largest coordinate or radius a world or perimeter may have, in its CRS's units:
/// beyond the extent of any projected CRS (±2·10⁷ m), so a larger one is a damaged file,
/// and the grids and searches sized from it would not end.
pub const COORDINATE_LIMIT: f64 = 1e8;

/// A GeoJSON position as `[x, y, z]` (z 0 when absent), refused unless it has two or three
/// finite coordinates within [`COORDINATE_LIMIT`]; `what` names the feature in the message.
pub fn position(name: &str, what: &str, p: &Position) -> Result<[f64; 3]> {
    let p = p.as_slice();
    let ok = (2..=3).contains(&p.len()) && p.iter().all(|v| v.abs() <= COORDINATE_LIMIT);
    if !ok {
        let shown: Vec<String> = p.iter().map(|v| v.to_string()).collect();
        return Err(Error::file(
            name,
            format!(
                "{what}: a position needs 2 or 3 finite coordinates within ±{COORDINATE_LIMIT:e}, found [{}]",
                crate::error::shortened(&shown.join(", "))
            ),
        ));
    }
    Ok([p[0], p[1], p.get(2).copied().unwrap_or(0.0)])
}

fn point(name: &str, what: &str, p: &Position) -> Result<Point2<f64>> {
    position(name, what, p).map(|[x, y, _]| Point2::new(x, y))
}

fn walls_of(name: &str, what: &str, coords: &[Position], walls: &mut Vec<Wall>) -> Result<()> {
    let points: Vec<Point2<f64>> = coords
        .iter()
        .map(|p| point(name, what, p))
        .collect::<Result<_>>()?;
    for w in points.windows(2) {
        if (w[0] - w[1]).norm() > 0.0 {
            walls.push(Wall { a: w[0], b: w[1] });
        }
    }
    Ok(())
}

/// The CRS named by a GeoJSON `crs` member, in either form.
fn crs_of(value: &serde_json::Value) -> Option<String> {
    let name = value
        .as_str()
        .or_else(|| value.pointer("/properties/name").and_then(|n| n.as_str()))?;
    // A local engineering frame is no CRS to project with.
    if crate::geo::is_engineering(name) {
        return None;
    }
    // urn:ogc:def:crs:EPSG::32633 → EPSG:32633
    Some(match name.rsplit_once("EPSG::") {
        Some((_, code)) => format!("EPSG:{code}"),
        None => name.to_string(),
    })
}

/// Reads a world from GeoJSON text; `name` is used in messages, `crs` overrides the file's.
pub fn parse_world(name: &str, text: &str, crs: Option<&str>) -> Result<World> {
    let gj: GeoJson = text
        .parse()
        .map_err(|e| Error::file(name, format!("not GeoJSON: {e}")))?;
    let GeoJson::FeatureCollection(fc) = gj else {
        return Err(Error::file(name, "expected a FeatureCollection"));
    };
    let mut world = World {
        crs: crs.map(str::to_string).or_else(|| {
            fc.foreign_members
                .as_ref()
                .and_then(|m| m.get("crs"))
                .and_then(crs_of)
        }),
        ..World::default()
    };
    for (i, f) in fc.features.iter().enumerate() {
        let Some(g) = &f.geometry else { continue };
        let props = f.properties.as_ref();
        let prop = |k: &str| props.and_then(|p| p.get(k));
        let what = format!("feature {i}");
        let mut ring: Vec<Position> = Vec::new();
        match &g.value {
            GeometryValue::LineString { coordinates } => {
                walls_of(name, &what, coordinates, &mut world.walls)?;
                ring = coordinates.clone();
            }
            GeometryValue::MultiLineString { coordinates } => {
                for l in coordinates {
                    walls_of(name, &what, l, &mut world.walls)?;
                }
            }
            GeometryValue::Polygon { coordinates } => {
                for r in coordinates {
                    walls_of(name, &what, r, &mut world.walls)?;
                }
                if let Some(outer) = coordinates.first() {
                    // A closed ring repeats its first vertex; the perimeter lists it once.
                    ring = outer[..outer.len().saturating_sub(1)].to_vec();
                }
            }
            GeometryValue::MultiPolygon { coordinates } => {
                for r in coordinates.iter().flatten() {
                    walls_of(name, &what, r, &mut world.walls)?;
                }
            }
            GeometryValue::Point { coordinates } => {
                world
                    .obstacles
                    .push(obstacle(name, &what, coordinates, prop("radius"))?);
            }
            other => {
                return Err(Error::file(
                    name,
                    format!(
                        "feature {i}: {} is not a wall or obstacle",
                        other.type_name()
                    ),
                ));
            }
        }
        if prop("perimeter").and_then(|p| p.as_bool()) == Some(true) {
            perimeter_points(name, &what, &ring, prop("ids"), &mut world.perimeter)?;
        }
    }
    if world.walls.is_empty() && world.obstacles.is_empty() {
        return Err(Error::file(name, "the world has no walls or obstacles"));
    }
    Ok(world)
}

/// A pillar: a Point feature with its `radius`.
fn obstacle(
    name: &str,
    what: &str,
    center: &Position,
    radius: Option<&serde_json::Value>,
) -> Result<Obstacle> {
    let radius = radius
        .and_then(|r| r.as_f64())
        .ok_or_else(|| Error::file(name, format!("{what}: a Point needs a numeric `radius`")))?;
    if !(radius > 0.0 && radius <= COORDINATE_LIMIT) {
        return Err(Error::file(
            name,
            format!("{what}: radius must be > 0 and ≤ {COORDINATE_LIMIT:e}"),
        ));
    }
    Ok(Obstacle {
        center: point(name, what, center)?,
        radius,
    })
}

/// The points of a ring flagged `perimeter`, named by its `ids` (else P1, P2, …).
fn perimeter_points(
    name: &str,
    what: &str,
    ring: &[Position],
    ids: Option<&serde_json::Value>,
    perimeter: &mut Vec<(String, Point2<f64>)>,
) -> Result<()> {
    let ids: Vec<String> = ids
        .and_then(|v| v.as_array())
        .map(|a| {
            a.iter()
                .map(|x| x.to_string().trim_matches('"').to_string())
                .collect()
        })
        .unwrap_or_default();
    for (k, p) in ring.iter().enumerate() {
        let id = ids.get(k).cloned().unwrap_or_else(|| format!("P{}", k + 1));
        perimeter.push((id, point(name, what, p)?));
    }
    Ok(())
}

/// Reads a world file.
pub fn read_world(path: &Path, crs: Option<&str>) -> Result<World> {
    let text = crate::io::text::read_text(path)?;
    parse_world(&path.display().to_string(), &text, crs)
}

/// Splits a CSV line (no quoting: station lists are plain).
fn fields(line: &str) -> Vec<&str> {
    line.split(',').map(str::trim).collect()
}

/// Reads a station list: CSV `name,x,y,heading_deg[,dwell_s]` with a header line;
/// heading counter-clockwise from the x axis (east) in degrees.
pub fn parse_stations(name: &str, text: &str, default_dwell_s: f64) -> Result<Vec<StationPlan>> {
    let mut out = Vec::new();
    let mut lines = text.lines().enumerate().filter(|(_, l)| {
        let t = l.trim();
        !t.is_empty() && !t.starts_with('#')
    });
    let Some((_, header)) = lines.next() else {
        return Err(Error::file(name, "empty station list"));
    };
    let header = fields(header);
    if header.len() < 4 || header[..4] != ["name", "x", "y", "heading_deg"] {
        return Err(Error::parse(
            name,
            1,
            "the header `name,x,y,heading_deg[,dwell_s]`",
            header.join(","),
        ));
    }
    for (i, line) in lines {
        let f = fields(line);
        let number = |k: usize, what: &str| -> Result<f64> {
            f.get(k)
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|v| v.abs() <= COORDINATE_LIMIT)
                .ok_or_else(|| {
                    Error::parse(name, i as u64 + 1, format!("a number for {what}"), line)
                })
        };
        let dwell = if f.len() > 4 {
            number(4, "dwell_s")?
        } else {
            default_dwell_s
        };
        out.push(StationPlan {
            name: f[0].to_string(),
            pose: pose2(
                number(1, "x")?,
                number(2, "y")?,
                number(3, "heading_deg")?.to_radians(),
            ),
            dwell_s: dwell,
        });
    }
    Ok(out)
}

/// Reads waypoints: CSV `x,y` with a header line.
pub fn parse_waypoints(name: &str, text: &str) -> Result<Vec<Point2<f64>>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let f = fields(line);
        let p: Option<Vec<f64>> = f
            .iter()
            .take(2)
            .map(|v| v.parse().ok().filter(|v: &f64| v.abs() <= COORDINATE_LIMIT))
            .collect();
        match p {
            Some(v) if v.len() == 2 => out.push(Point2::new(v[0], v[1])),
            _ => return Err(Error::parse(name, i as u64 + 1, "`x,y`", line)),
        }
    }
    Ok(out)
}

/// Coordinates rounded to 0.1 mm: a world file is read by people too, and the ray caster
/// needs no more.
fn round_mm(v: f64) -> f64 {
    (v * 1e4).round() / 1e4
}

/// A world as GeoJSON in the conventions [`parse_world`] reads: each wall a LineString,
/// each obstacle a Point with its `radius`. The perimeter is not written: read back, its
/// ring would be walls too.
pub fn world_geojson(world: &World) -> String {
    use geojson::{Feature, FeatureCollection, Geometry, JsonObject};
    let xy = |p: &Point2<f64>| [round_mm(p.x), round_mm(p.y)];
    let feature = |g: GeometryValue, props: JsonObject| Feature {
        geometry: Some(Geometry::new(g)),
        properties: Some(props),
        ..Feature::default()
    };
    let named = |name: &str| {
        let mut m = JsonObject::new();
        m.insert("name".into(), name.into());
        m
    };
    let mut features: Vec<Feature> = world
        .walls
        .iter()
        .map(|w| {
            feature(
                GeometryValue::new_line_string([xy(&w.a), xy(&w.b)]),
                named("wall"),
            )
        })
        .collect();
    for o in &world.obstacles {
        let mut props = named("obstacle");
        props.insert("radius".into(), round_mm(o.radius).into());
        features.push(feature(GeometryValue::new_point(xy(&o.center)), props));
    }
    let mut fc = FeatureCollection::from_iter(features);
    if let Some(crs) = &world.crs {
        let mut m = JsonObject::new();
        m.insert("crs".into(), crs.as_str().into());
        fc.foreign_members = Some(m);
    }
    fc.to_string() + "\n"
}

/// A station list as [`parse_stations`] reads it (heading in degrees).
pub fn stations_csv(stations: &[StationPlan]) -> String {
    let mut s = String::from("name,x,y,heading_deg,dwell_s\n");
    for st in stations {
        s.push_str(&format!(
            "{},{:.4},{:.4},{:.4},{}\n",
            st.name,
            st.pose.translation.x,
            st.pose.translation.y,
            st.pose.rotation.angle().to_degrees(),
            st.dwell_s
        ));
    }
    s
}
