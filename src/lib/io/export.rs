//! The plan out to the vector formats GIS, CAD and spreadsheet users open: GeoJSON,
//! Shapefile, GeoPackage, DXF, CSV and g2o. A layer (walls, points, stations, trajectory,
//! features, poses) is built once as geometries with attributes (`report::layers`), then
//! written here by format.

use crate::error::{Error, Result};
use crate::geo::Projection;
use crate::io::g2o::Graph;
use crate::io::path::{Temporary, write_file_atomic};
use crate::io::raster::crs_wkt;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value as Json, json};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What a layer holds.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LayerKind {
    /// Wall faces fused across stations, in the pieces the scans found solid.
    Walls,
    /// Pieces of faces too short or too poorly determined to be drawn as walls.
    Clutter,
    /// Gaps in a face that beams went through: doorways, windows, passages.
    Openings,
    /// Gaps in a face that no beam reached.
    Unobserved,
    /// Rooms: closed rings of walls, openings and unobserved stretches around stations.
    Rooms,
    /// One line per wall face, first piece to last, with its pieces, openings, unobserved
    /// length and σ: the table of the plan's faces.
    Faces,
    /// The stations' scan points, thinned.
    Points,
    /// Station positions with heading, σ, 95 % error ellipse and scan count.
    Stations,
    /// One line through the stations in time order.
    Trajectory,
    /// Corners, jump edges and poles, as each station saw them.
    Features,
    /// Poles and pillars, each fused from every station that saw it: centre, radius, σ.
    Poles,
    /// The poses, one point per station in time order.
    Poses,
}

impl LayerKind {
    pub fn name(self) -> &'static str {
        match self {
            LayerKind::Walls => "walls",
            LayerKind::Clutter => "clutter",
            LayerKind::Openings => "openings",
            LayerKind::Unobserved => "unobserved",
            LayerKind::Rooms => "rooms",
            LayerKind::Faces => "faces",
            LayerKind::Points => "points",
            LayerKind::Stations => "stations",
            LayerKind::Trajectory => "trajectory",
            LayerKind::Features => "features",
            LayerKind::Poles => "poles",
            LayerKind::Poses => "poses",
        }
    }

    /// Whether the layer is drawn from `/features`.
    pub fn needs_features(self) -> bool {
        matches!(
            self,
            LayerKind::Walls
                | LayerKind::Clutter
                | LayerKind::Openings
                | LayerKind::Unobserved
                | LayerKind::Rooms
                | LayerKind::Faces
                | LayerKind::Features
                | LayerKind::Poles
        )
    }
}

/// A file format.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Geojson,
    Dxf,
    Shp,
    Gpkg,
    Csv,
    G2o,
    /// A picture of the plan, north up, for a report or a first look.
    Png,
}

impl Format {
    /// The format's name as its users know it, for messages.
    pub fn name(self) -> &'static str {
        match self {
            Format::Geojson => "GeoJSON",
            Format::Dxf => "DXF",
            Format::Shp => "Shapefile",
            Format::Gpkg => "GeoPackage",
            Format::Csv => "CSV",
            Format::G2o => "g2o",
            Format::Png => "PNG",
        }
    }

    /// Every file an export to `path` writes: a shapefile is four.
    pub fn files(self, path: &Path) -> Vec<PathBuf> {
        match self {
            Format::Shp => shapefile_parts(path).to_vec(),
            _ => vec![path.to_path_buf()],
        }
    }

    /// The format an output name's extension stands for.
    pub fn from_path(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_string_lossy().to_lowercase();
        Some(match ext.as_str() {
            "geojson" | "json" => Format::Geojson,
            "dxf" => Format::Dxf,
            "shp" => Format::Shp,
            "gpkg" => Format::Gpkg,
            "csv" => Format::Csv,
            "g2o" => Format::G2o,
            "png" => Format::Png,
            _ => return None,
        })
    }

    /// Whether the format can carry `layer`: CSV holds poses, points and the faces table,
    /// g2o only poses.
    pub fn fits(self, layer: LayerKind) -> bool {
        match self {
            Format::Csv => matches!(
                layer,
                LayerKind::Poses | LayerKind::Points | LayerKind::Faces
            ),
            Format::G2o => layer == LayerKind::Poses,
            _ => true,
        }
    }
}

/// A geometry in the final frame, m.
#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    Point([f64; 2]),
    LineString(Vec<[f64; 2]>),
    /// One ring, its first point repeated last.
    Polygon(Vec<[f64; 2]>),
}

/// An attribute value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Int(i64),
    Real(f64),
    Text(String),
}

/// One feature: a geometry, its attributes (in the layer's field order), a label for CAD.
#[derive(Debug, Clone, PartialEq)]
pub struct Feature {
    pub geometry: Geometry,
    pub attributes: Vec<Value>,
    pub label: Option<String>,
}

/// A layer ready to write.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    pub kind: LayerKind,
    pub fields: Vec<&'static str>,
    pub features: Vec<Feature>,
    /// The CRS, `None` for a local frame.
    pub crs: Option<String>,
}

/// Writes `layers` to `path` in `format`; GeoJSON in WGS 84 unless `projected` (or
/// local). Only a DXF and a PNG hold several layers (each on its own CAD layer: a plan's walls,
/// station marks and labels together); the other formats take one.
///
/// # Errors
/// When the format cannot carry a layer or several, the CRS is unknown to PROJ/GDAL, or
/// the file cannot be written; nothing is left at `path` then.
pub fn write(path: &Path, layers: &[Layer], format: Format, projected: bool) -> Result<()> {
    let shown = path.display().to_string();
    if let Some(layer) = layers.iter().find(|l| !format.fits(l.kind)) {
        return Err(Error::file(
            shown,
            format!(
                "a {} layer cannot be written as {format:?}; CSV holds poses, points or faces, g2o poses",
                layer.kind.name()
            ),
        ));
    }
    let layer = match (layers, format) {
        (_, Format::Dxf) => return write_dxf(path, layers),
        (_, Format::Png) => return write_png(path, layers, &[]),
        ([one], _) => one,
        _ => {
            return Err(Error::file(
                shown,
                format!(
                    "{} layers given, and a {format:?} file holds one; write one file per layer, or a .dxf or .png",
                    layers.len()
                ),
            ));
        }
    };
    match format {
        Format::Geojson => write_file_atomic(path, geojson(layer, projected)?.as_bytes()),
        Format::Csv => write_file_atomic(path, csv(layer).as_bytes()),
        Format::G2o => write_file_atomic(path, g2o(layer).as_bytes()),
        Format::Shp => write_shapefile(path, layer),
        Format::Gpkg => write_gpkg(path, layer),
        Format::Dxf | Format::Png => unreachable!("written above"),
    }
}

fn json_value(v: &Value) -> Json {
    match v {
        Value::Int(i) => json!(i),
        // NaN (no value) has no JSON number: null.
        Value::Real(x) => serde_json::Number::from_f64(*x).map_or(Json::Null, Json::Number),
        Value::Text(s) => json!(s),
    }
}

/// The layer as GeoJSON text.
///
/// # Errors
/// When the CRS is unknown to PROJ or a point cannot be unprojected.
pub fn geojson(layer: &Layer, projected: bool) -> Result<String> {
    let projection = match (&layer.crs, projected) {
        (Some(crs), false) => Some(Projection::new(crs)?),
        _ => None,
    };
    let coord = |p: &[f64; 2]| -> Result<[f64; 2]> {
        Ok(match &projection {
            Some(proj) => {
                let (lat, lon) = proj.to_geographic(p[0], p[1])?;
                [lon, lat]
            }
            None => *p,
        })
    };
    let mut features = Vec::with_capacity(layer.features.len());
    for f in &layer.features {
        let geometry = match &f.geometry {
            Geometry::Point(p) => geojson::GeometryValue::new_point(coord(p)?),
            Geometry::LineString(l) => geojson::GeometryValue::new_line_string(
                l.iter().map(coord).collect::<Result<Vec<_>>>()?,
            ),
            Geometry::Polygon(ring) => geojson::GeometryValue::new_polygon([ring
                .iter()
                .map(coord)
                .collect::<Result<Vec<_>>>()?]),
        };
        let properties: Map<String, Json> = layer
            .fields
            .iter()
            .zip(&f.attributes)
            .map(|(k, v)| (k.to_string(), json_value(v)))
            .collect();
        features.push(geojson_feature(geometry, Json::Object(properties)));
    }
    let frame = match (&layer.crs, projected) {
        (Some(crs), true) => Frame::Projected(crs),
        (None, _) => Frame::Local,
        (Some(_), false) => Frame::Wgs84,
    };
    feature_collection(layer.kind.name(), frame, Map::new(), features)
}

/// What a GeoJSON file's coordinates are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame<'a> {
    /// Longitude, latitude (RFC 7946).
    Wgs84,
    /// Coordinates of a projected CRS, named in a `crs` member.
    Projected(&'a str),
    /// Metres in the survey's own frame.
    Local,
}

impl<'a> Frame<'a> {
    /// The frame of coordinates in a survey's CRS (or its local frame), not reprojected.
    pub fn of_survey(crs: Option<&'a str>) -> Self {
        crs.map_or(Frame::Local, Frame::Projected)
    }
}

/// A GeoJSON Feature of `geometry` with `properties` (an object; any other value leaves
/// the feature without).
pub fn geojson_feature(geometry: geojson::GeometryValue, properties: Json) -> geojson::Feature {
    geojson::Feature {
        geometry: Some(geojson::Geometry::new(geometry)),
        properties: match properties {
            Json::Object(members) => Some(members),
            _ => None,
        },
        ..geojson::Feature::default()
    }
}

/// `collection` as the project writes every GeoJSON file: pretty-printed, the members of
/// each object in name order, a final newline.
///
/// # Errors
/// When the JSON cannot be serialised.
pub fn geojson_text(collection: &geojson::FeatureCollection) -> Result<String> {
    let value = serde_json::to_value(collection).map_err(|e| Error::library("serde_json", e))?;
    let mut s =
        serde_json::to_string_pretty(&value).map_err(|e| Error::library("serde_json", e))?;
    s.push('\n');
    Ok(s)
}

/// A FeatureCollection named `name` of `features`, with `members` added at the top level
/// and the member that says what the coordinates are, as [`geojson_text`].
///
/// # Errors
/// When the JSON cannot be serialised.
pub fn feature_collection(
    name: &str,
    frame: Frame<'_>,
    members: Map<String, Json>,
    features: Vec<geojson::Feature>,
) -> Result<String> {
    let mut doc = Map::new();
    doc.insert("name".into(), json!(name));
    match frame {
        // RFC 7946 has no `crs` member; projected output is the 2008 format's named CRS,
        // which GDAL and QGIS read.
        Frame::Projected(crs) => {
            doc.insert(
                "crs".into(),
                json!({"type": "name", "properties": {"name": crs_urn(crs)}}),
            );
        }
        Frame::Local => {
            // Without a `crs` member GDAL and QGIS take the coordinates as WGS 84 degrees.
            doc.insert(
                "crs".into(),
                json!({"type": "name", "properties": {"name": crate::geo::LOCAL_FRAME_WKT}}),
            );
            doc.insert(
                "note".into(),
                json!("local frame: coordinates are metres in the survey's own frame, not WGS 84"),
            );
        }
        Frame::Wgs84 => {}
    }
    doc.extend(members);
    geojson_text(&geojson::FeatureCollection {
        bbox: None,
        features,
        foreign_members: Some(doc),
    })
}

/// `EPSG:32633` → `urn:ogc:def:crs:EPSG::32633`; other definitions as given.
fn crs_urn(crs: &str) -> String {
    match crs.split_once(':') {
        Some((auth, code)) if !code.contains(':') && !auth.contains(' ') => {
            format!("urn:ogc:def:crs:{auth}::{code}")
        }
        _ => crs.to_string(),
    }
}

fn text_value(v: &Value) -> String {
    match v {
        Value::Int(i) => i.to_string(),
        Value::Real(x) if x.is_nan() => String::new(),
        Value::Real(x) => x.to_string(),
        Value::Text(s) if s.contains([',', '"', '\n']) => format!("\"{}\"", s.replace('"', "\"\"")),
        Value::Text(s) => s.clone(),
    }
}

/// The layer as CSV: a header of its fields, one row per feature.
pub fn csv(layer: &Layer) -> String {
    let mut s = layer.fields.join(",");
    s.push('\n');
    for f in &layer.features {
        let row: Vec<String> = f.attributes.iter().map(text_value).collect();
        let _ = writeln!(s, "{}", row.join(","));
    }
    s
}

/// The poses layer as g2o vertices, numbered 0, 1, … in time order.
fn g2o(layer: &Layer) -> String {
    let mut graph = Graph::default();
    let mut poses = Vec::new();
    for (k, f) in layer.features.iter().enumerate() {
        let real = |i: usize| match f.attributes.get(i) {
            Some(Value::Real(x)) => *x,
            _ => f64::NAN,
        };
        let xyt = [real(2), real(3), real(4)];
        graph.vertices.push((k as u64, xyt));
        poses.push(xyt);
    }
    graph.to_text(&poses)
}

/// Layer of the DXF drawing each export layer goes to, and where its labels go.
fn dxf_layer(kind: LayerKind) -> &'static str {
    match kind {
        LayerKind::Walls => "WALLS",
        LayerKind::Clutter => "CLUTTER",
        LayerKind::Openings => "OPENINGS",
        LayerKind::Unobserved => "UNOBSERVED",
        LayerKind::Rooms => "ROOMS",
        LayerKind::Faces => "FACES",
        LayerKind::Points | LayerKind::Features => "POINTS",
        LayerKind::Poles => "POLES",
        LayerKind::Stations | LayerKind::Trajectory | LayerKind::Poses => "STATIONS",
    }
}

/// The drawing's layers: name, colour (AutoCAD index) and line type.
const DXF_LAYERS: [(&str, u8, &str); 10] = [
    ("WALLS", 7, "CONTINUOUS"),
    ("CLUTTER", 8, "CONTINUOUS"),
    ("OPENINGS", 2, "CONTINUOUS"),
    ("UNOBSERVED", 6, DASHED),
    ("ROOMS", 30, "CONTINUOUS"),
    ("FACES", 140, "CONTINUOUS"),
    ("POINTS", 3, "CONTINUOUS"),
    ("STATIONS", 1, "CONTINUOUS"),
    ("LABELS", 5, "CONTINUOUS"),
    ("POLES", 4, "CONTINUOUS"),
];

/// The line type of what was not seen: 15 cm dashes, 10 cm apart, in drawing metres.
const DASHED: &str = "DASHED";

/// Label text height, m.
const LABEL_HEIGHT: f64 = 0.1;

fn write_dxf(path: &Path, layers: &[Layer]) -> Result<()> {
    let mut d = dxf_drawing(layers);
    // A draughtsman edits a room's outline as one polyline, not as loose pieces.
    for layer in layers.iter().filter(|l| l.kind == LayerKind::Walls) {
        let pieces: Vec<&[[f64; 2]]> = layer
            .features
            .iter()
            .filter_map(|f| match &f.geometry {
                Geometry::LineString(l) if l.len() >= 2 => Some(&l[..]),
                _ => None,
            })
            .collect();
        for (vertices, closed) in chained(&pieces) {
            d.add_entity(on_layer(
                dxf_layer(layer.kind),
                path_entity(&vertices, closed),
            ));
        }
    }
    for (layer, f) in layers
        .iter()
        .filter(|l| l.kind != LayerKind::Walls)
        .flat_map(|l| l.features.iter().map(move |f| (l, f)))
    {
        add_dxf_feature(&mut d, layer, f);
    }
    let failed = |e: String| Error::file(path.display().to_string(), format!("DXF: {e}"));
    let mut written = Vec::new();
    d.save(&mut written).map_err(|e| failed(e.to_string()))?;
    let text = String::from_utf8(written).map_err(|e| failed(e.to_string()))?;
    let text = with_table_handles(&text).map_err(failed)?;
    write_file_atomic(path, text.as_bytes())
}

/// An R2000 drawing in metres, zoomed to the layers' extents, with the line types and
/// layers the plan uses.
fn dxf_drawing(layers: &[Layer]) -> dxf::Drawing {
    use dxf::{Color, Drawing, Point, enums::AcadVersion, enums::Units, tables};
    let mut d = Drawing::new();
    fixed_header(&mut d.header);
    d.header.version = AcadVersion::R2000;
    d.header.default_drawing_units = Units::Meters;
    d.header.drawing_units = dxf::enums::DrawingUnits::Metric;
    // A CAD opens the drawing zoomed to these: at (0, 0) a plan at E 558 km is off screen.
    let (lo, hi) = extents(layers, &[]);
    if lo[0].is_finite() {
        d.header.minimum_drawing_extents = Point::new(lo[0], lo[1], 0.0);
        d.header.maximum_drawing_extents = Point::new(hi[0], hi[1], 0.0);
    }
    d.add_line_type(tables::LineType {
        name: DASHED.into(),
        description: "Dashed __ __ __".into(),
        element_count: 2,
        total_pattern_length: 0.25,
        dash_dot_space_lengths: vec![0.15, -0.10],
        ..Default::default()
    });
    for (name, color, line_type) in DXF_LAYERS {
        d.add_layer(tables::Layer {
            name: name.into(),
            color: Color::from_index(color),
            line_type_name: line_type.into(),
            ..Default::default()
        });
    }
    d
}

/// An entity on a layer.
fn on_layer(layer: &str, specific: dxf::entities::EntityType) -> dxf::entities::Entity {
    let mut e = dxf::entities::Entity::new(specific);
    e.common.layer = layer.into();
    e
}

/// One feature of a layer other than the walls, with its label.
fn add_dxf_feature(d: &mut dxf::Drawing, layer: &Layer, f: &Feature) {
    use dxf::Point;
    use dxf::entities::{Circle, EntityType, ModelPoint, Text};
    let target = dxf_layer(layer.kind);
    // A pole is drawn as the circle it is.
    let radius = (layer.kind == LayerKind::Poles)
        .then(|| layer.fields.iter().position(|&n| n == "radius"))
        .flatten()
        .and_then(|k| match f.attributes.get(k) {
            Some(Value::Real(r)) if r.is_finite() && *r > 0.0 => Some(*r),
            _ => None,
        });
    let anchor = match (&f.geometry, radius) {
        (Geometry::Point(p), Some(radius)) => {
            d.add_entity(on_layer(
                target,
                EntityType::Circle(Circle::new(Point::new(p[0], p[1], 0.0), radius)),
            ));
            *p
        }
        (Geometry::Point(p), None) => {
            d.add_entity(on_layer(
                target,
                EntityType::ModelPoint(ModelPoint::new(Point::new(p[0], p[1], 0.0))),
            ));
            *p
        }
        (Geometry::LineString(l), _) => {
            d.add_entity(on_layer(target, path_entity(l, false)));
            l[0]
        }
        (Geometry::Polygon(l), _) => {
            // A closed polyline does not repeat its first vertex.
            d.add_entity(on_layer(target, path_entity(&l[..l.len() - 1], true)));
            l[0]
        }
    };
    if let Some(label) = &f.label {
        let text = Text {
            location: Point::new(anchor[0], anchor[1], 0.0),
            text_height: LABEL_HEIGHT,
            value: label.clone(),
            ..Default::default()
        };
        d.add_entity(on_layer("LABELS", EntityType::Text(text)));
    }
}

/// A path as a DXF entity: a LINE where it is one open stretch, else an LWPOLYLINE.
fn path_entity(vertices: &[[f64; 2]], closed: bool) -> dxf::entities::EntityType {
    use dxf::entities::{EntityType, Line, LwPolyline};
    use dxf::{LwPolylineVertex, Point};
    if let ([a, b], false) = (vertices, closed) {
        return EntityType::Line(Line::new(
            Point::new(a[0], a[1], 0.0),
            Point::new(b[0], b[1], 0.0),
        ));
    }
    let mut pl = LwPolyline {
        vertices: vertices
            .iter()
            .map(|p| LwPolylineVertex {
                x: p[0],
                y: p[1],
                ..Default::default()
            })
            .collect(),
        ..Default::default()
    };
    pl.set_is_closed(closed);
    EntityType::LwPolyline(pl)
}

/// How near two wall ends are to be one corner of a polyline: the plan's vertices meet
/// within a millimetre (`algo::walls`), m.
const JOINED: f64 = 1e-3;

/// A piece runs straight on through a T when it turns by less than this from the one
/// that came in, rad (1°).
const STRAIGHT_ON: f64 = 0.017_453_292_519_943_295;

/// Wall pieces chained into polylines through the corners where they meet (within
/// [`JOINED`]): through a corner of two, and straight on through a T, where the stem's
/// chain ends. A chain ends at a free end, and is closed when it comes back to its start.
/// Returns each chain's vertices, a corner taking the first piece's end there, and whether
/// it is closed. In the pieces' order, so the same plan draws the same chains.
fn chained(pieces: &[&[[f64; 2]]]) -> Vec<(Vec<[f64; 2]>, bool)> {
    let net = Corners::of(pieces);
    let mut used = vec![false; pieces.len()];
    let mut out = Vec::new();
    for start in 0..pieces.len() {
        if used[start] {
            continue;
        }
        used[start] = true;
        let first = net.ends[start][0];
        let mut vertices: Vec<[f64; 2]> = vec![net.corners[first]];
        let (inner, mut at) = net.walk(start, first);
        vertices.extend(&inner[1..inner.len() - 1]);
        vertices.push(net.corners[at]);
        let mut last = start;
        let mut closed = false;
        while let Some(k) = net.next(at, last, &used) {
            used[k] = true;
            let (inner, far) = net.walk(k, at);
            vertices.extend(&inner[1..inner.len() - 1]);
            at = far;
            last = k;
            if at == first {
                closed = true;
                break;
            }
            vertices.push(net.corners[at]);
        }
        if !closed {
            // Back from the start the other way.
            let (mut at, mut last) = (first, start);
            let mut before: Vec<[f64; 2]> = Vec::new();
            while let Some(k) = net.next(at, last, &used) {
                used[k] = true;
                let (inner, far) = net.walk(k, at);
                before.extend(&inner[1..inner.len() - 1]);
                before.push(net.corners[far]);
                at = far;
                last = k;
            }
            before.reverse();
            before.extend(vertices);
            vertices = before;
        }
        out.push((vertices, closed));
    }
    out
}

/// The corners wall pieces meet at, and which pieces meet at each.
struct Corners<'a> {
    pieces: &'a [&'a [[f64; 2]]],
    corners: Vec<[f64; 2]>,
    /// Each piece's two ends, as corners; its inner vertices ride along.
    ends: Vec<[usize; 2]>,
    /// The pieces that end at each corner.
    meeting: Vec<Vec<usize>>,
}

impl<'a> Corners<'a> {
    fn of(pieces: &'a [&'a [[f64; 2]]]) -> Self {
        let mut corners: Vec<[f64; 2]> = Vec::new();
        let mut corner_of = |p: [f64; 2]| {
            corners
                .iter()
                .position(|c| (c[0] - p[0]).hypot(c[1] - p[1]) <= JOINED)
                .unwrap_or_else(|| {
                    corners.push(p);
                    corners.len() - 1
                })
        };
        let ends: Vec<[usize; 2]> = pieces
            .iter()
            .map(|l| [corner_of(l[0]), corner_of(l[l.len() - 1])])
            .collect();
        let mut meeting: Vec<Vec<usize>> = vec![Vec::new(); corners.len()];
        for (k, e) in ends.iter().enumerate() {
            meeting[e[0]].push(k);
            meeting[e[1]].push(k);
        }
        Corners {
            pieces,
            corners,
            ends,
            meeting,
        }
    }

    /// Piece k's direction away from the corner at its end `at`.
    fn leaving(&self, k: usize, at: usize) -> [f64; 2] {
        let l = self.pieces[k];
        let (c, n) = if self.ends[k][0] == at {
            (l[0], l[1])
        } else {
            (l[l.len() - 1], l[l.len() - 2])
        };
        let (dx, dy) = (n[0] - c[0], n[1] - c[1]);
        let norm = dx.hypot(dy).max(f64::MIN_POSITIVE);
        [dx / norm, dy / norm]
    }

    /// The piece, other than `from`, that continues a chain through `corner`, if any: the
    /// other of two, or at a T the one that runs straight on (the wall the stem ends on).
    fn next(&self, corner: usize, from: usize, used: &[bool]) -> Option<usize> {
        let others: Vec<usize> = self.meeting[corner]
            .iter()
            .copied()
            .filter(|&k| k != from)
            .collect();
        let k = match others[..] {
            [k] => k,
            _ => {
                let back = self.leaving(from, corner);
                let mut straight = others.iter().copied().filter(|&k| {
                    let d = self.leaving(k, corner);
                    back[0] * d[0] + back[1] * d[1] < -STRAIGHT_ON.cos()
                });
                match (straight.next(), straight.next()) {
                    (Some(k), None) => k,
                    _ => return None,
                }
            }
        };
        (!used[k] && self.ends[k][0] != self.ends[k][1]).then_some(k)
    }

    /// The piece's vertices from the corner `at` onwards, and the corner it ends at.
    fn walk(&self, k: usize, at: usize) -> (Vec<[f64; 2]>, usize) {
        let mut v: Vec<[f64; 2]> = self.pieces[k].to_vec();
        let far = if self.ends[k][0] == at {
            self.ends[k][1]
        } else {
            v.reverse();
            self.ends[k][0]
        };
        (v, far)
    }
}

/// The lower-left and upper-right corners of every point of `layers` and `extra`
/// (infinite when there is none).
fn extents(layers: &[Layer], extra: &[[[f64; 2]; 2]]) -> ([f64; 2], [f64; 2]) {
    let points = layers
        .iter()
        .flat_map(|l| &l.features)
        .flat_map(|f| match &f.geometry {
            Geometry::Point(p) => std::slice::from_ref(p),
            Geometry::LineString(l) | Geometry::Polygon(l) => l.as_slice(),
        })
        .chain(extra.iter().flatten());
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// The longer side of a plan's picture, pixels.
const PNG_SIDE: f64 = 2000.0;

/// How each layer is drawn in a picture: colour, line width in pixels, dashed.
fn png_style(kind: LayerKind) -> (plotters::style::RGBColor, u32, bool) {
    use plotters::style::RGBColor;
    match kind {
        LayerKind::Walls => (RGBColor(0, 0, 0), 2, false),
        LayerKind::Clutter => (RGBColor(150, 150, 150), 1, false),
        LayerKind::Openings => (RGBColor(0, 160, 0), 3, false),
        LayerKind::Unobserved => (RGBColor(200, 0, 200), 2, true),
        LayerKind::Rooms => (RGBColor(205, 225, 245), 1, false),
        LayerKind::Faces => (RGBColor(240, 140, 0), 1, false),
        LayerKind::Stations | LayerKind::Poses | LayerKind::Trajectory => {
            (RGBColor(0, 70, 220), 1, false)
        }
        LayerKind::Poles => (RGBColor(0, 130, 130), 2, false),
        LayerKind::Points | LayerKind::Features => (RGBColor(120, 80, 0), 1, false),
    }
}

/// The layers as a picture, north up, scaled so that the plan's longer side is
/// [`PNG_SIDE`] pixels (at most 1 cm a pixel), over `underlay` (segments drawn wide in pale
/// red: a simulator's world, to see the plan against the truth). Rooms are filled, the
/// rest drawn in their layer's colour.
///
/// # Errors
/// When the plan is empty or GDAL cannot write the file; nothing is left at `path` then.
pub fn write_png(path: &Path, layers: &[Layer], underlay: &[[[f64; 2]; 2]]) -> Result<()> {
    use plotters::prelude::*;
    let shown = path.display().to_string();
    let failed = |e: String| Error::file(shown.clone(), format!("PNG: {e}"));
    let (lo, hi) = extents(layers, underlay);
    if !lo[0].is_finite() {
        return Err(failed("nothing to draw".into()));
    }
    let margin = 0.5;
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]) + 2.0 * margin;
    let scale = (PNG_SIDE / extent).min(100.0);
    let size = (
        (((hi[0] - lo[0]) + 2.0 * margin) * scale).ceil() as u32,
        (((hi[1] - lo[1]) + 2.0 * margin) * scale).ceil() as u32,
    );
    let px = |p: &[f64; 2]| {
        (
            ((p[0] - lo[0] + margin) * scale).round() as i32,
            ((hi[1] - p[1] + margin) * scale).round() as i32,
        )
    };
    let mut rgb = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let area = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        let draw = |e: std::result::Result<(), DrawingAreaErrorKind<_>>| {
            e.map_err(|e| failed(e.to_string()))
        };
        for w in underlay {
            draw(area.draw(&PathElement::new(
                vec![px(&w[0]), px(&w[1])],
                RGBColor(250, 170, 170).stroke_width(6),
            )))?;
        }
        // Rooms under everything else.
        let mut order: Vec<&Layer> = layers.iter().collect();
        order.sort_by_key(|l| l.kind != LayerKind::Rooms);
        for layer in order {
            let (colour, width, dashed) = png_style(layer.kind);
            let style = colour.stroke_width(width);
            for f in &layer.features {
                match &f.geometry {
                    Geometry::Polygon(ring) => draw(area.draw(&Polygon::new(
                        ring.iter().map(px).collect::<Vec<_>>(),
                        colour.filled(),
                    )))?,
                    Geometry::LineString(l) if dashed => {
                        let dash = (0.15 * scale).max(3.0) as u32;
                        draw(area.draw(&plotters::element::DashedPathElement::new(
                            l.iter().map(px).collect::<Vec<_>>(),
                            dash,
                            dash * 2 / 3,
                            style,
                        )))?
                    }
                    Geometry::LineString(l) => draw(area.draw(&PathElement::new(
                        l.iter().map(px).collect::<Vec<_>>(),
                        style,
                    )))?,
                    Geometry::Point(p) => draw(area.draw(&Circle::new(px(p), 3, style)))?,
                }
            }
        }
        area.present().map_err(|e| failed(e.to_string()))?;
    }
    crate::io::raster::write_rgb_image(path, (size.0 as usize, size.1 as usize), &rgb)
}

/// The dxf crate writes its TABLE heads without a handle (its table writer leaves that
/// as a to-do), which AutoCAD refuses ("invalid table head handle") and ezdxf's recover
/// mends. Each head gets the next free handle from $HANDSEED, owned by nothing (330 0),
/// and $HANDSEED moves past them. `text` is the crate's ASCII DXF, one group code and
/// one value per line.
fn with_table_handles(text: &str) -> std::result::Result<String, String> {
    let lines: Vec<&str> = text.split("\r\n").collect();
    let pairs: Vec<(&str, &str)> = lines.chunks_exact(2).map(|p| (p[0].trim(), p[1])).collect();
    let seed_at = pairs
        .windows(2)
        .position(|w| w[0] == ("9", "$HANDSEED") && w[1].0 == "5")
        .ok_or("no $HANDSEED in the header")?
        + 1;
    let mut next = u64::from_str_radix(pairs[seed_at].1.trim(), 16)
        .map_err(|e| format!("$HANDSEED {}: {e}", pairs[seed_at].1))?;
    let tables = pairs.iter().filter(|&&p| p == ("0", "TABLE")).count() as u64;
    let mut out = String::with_capacity(text.len() + 32 * tables as usize);
    let mut put = |code: &str, value: &str| {
        out.push_str(&format!("{code:>3}\r\n{value}\r\n"));
    };
    for (k, &(code, value)) in pairs.iter().enumerate() {
        if k == seed_at {
            put(code, &format!("{:X}", next + tables));
            continue;
        }
        put(code, value);
        if code == "2" && k > 0 && pairs[k - 1] == ("0", "TABLE") {
            put("5", &format!("{next:X}"));
            put("330", "0");
            next += 1;
        }
    }
    // What followed the last pair (the crate ends with a line break).
    if lines.len() % 2 == 1 {
        out.push_str(lines[lines.len() - 1]);
    }
    Ok(out)
}

/// Sets the header's creation and update dates, which the dxf crate takes from the clock,
/// to DXF's own epoch (1 January 1900, 00:00 in every zone, so the same date everywhere),
/// and its two GUIDs, which it draws at random, to fixed ones: a drawing is then
/// byte-identical for the same survey. The survey file keeps the times.
fn fixed_header(header: &mut dxf::Header) {
    // "stopgo" in ASCII, as a recognisable fingerprint.
    header.fingerprint_guid = uuid::Uuid::from_u128(0x73746f70676f);
    header.version_guid = uuid::Uuid::from_u128(0x73746f70676f);
    use chrono::TimeZone;
    let epoch = chrono::NaiveDate::from_ymd_opt(1900, 1, 1)
        .and_then(|d| d.and_hms_opt(0, 0, 0))
        .expect("a valid date");
    if let Some(local) = chrono::Local.from_local_datetime(&epoch).earliest() {
        header.creation_date = local;
        header.update_date = local;
    }
    header.creation_date_universal = chrono::Utc.from_utc_datetime(&epoch);
    header.update_date_universal = chrono::Utc.from_utc_datetime(&epoch);
}

/// dBase field names have at most 10 characters: the long ones are abbreviated the same
/// way every time (not cut, which made `ellipse_a9` and `sigma_head`), others cut.
fn dbf_name(field: &str) -> String {
    let short = match field {
        "covariance_xy" => "cov_xy",
        "sigma_heading" => "sig_head",
        "ellipse_a95" => "ell_a95",
        "ellipse_b95" => "ell_b95",
        "azimuth_deg" => "azim_deg",
        "azimuth_gon" => "azim_gon",
        "sigma_azimuth_deg" => "sig_az_deg",
        "sigma_azimuth_gon" => "sig_az_gon",
        "ellipse_azimuth_deg" => "ell_az_deg",
        "ellipse_azimuth_gon" => "ell_az_gon",
        "sigma_alpha" => "sig_alpha",
        "sigma_offset" => "sig_offset",
        "opening_width" => "open_width",
        "unobserved" => "unobserved",
        other => other,
    };
    short.chars().take(10).collect()
}

/// A layer's field as a GeoPackage's `gpkg_data_columns` describes it to a GIS: its alias
/// with the unit in brackets, and what it holds; `None` for a field it does not know.
/// Angles that are not azimuths (a wall's normal, a pose's heading) are counter-clockwise
/// from the x axis.
fn field_description(field: &str) -> Option<(&'static str, &'static str)> {
    Some(match field {
        "id" => ("id", "feature number within its layer"),
        "name" => ("name", "name of the station, room or pole"),
        "station" => ("station", "name of the station"),
        "stations" => (
            "stations",
            "names of the stations that saw it, comma-separated",
        ),
        "face" => ("wall face", "number of the wall face it lies on"),
        "time" => (
            "time [s]",
            "time stamp of the station's pose, s on the survey's clock",
        ),
        "x" => ("x [m]", "easting or local x, m"),
        "y" => ("y [m]", "northing or local y, m"),
        "heading" => (
            "heading [rad]",
            "heading of the scanner's x axis, rad counter-clockwise from x",
        ),
        "azimuth_deg" => (
            "azimuth [°]",
            "azimuth of the scanner's x axis, degrees clockwise from grid north (y)",
        ),
        "azimuth_gon" => (
            "azimuth [gon]",
            "azimuth of the scanner's x axis, gon clockwise from grid north (y)",
        ),
        "sigma_x" => ("σx [m]", "standard deviation of x, m"),
        "sigma_y" => ("σy [m]", "standard deviation of y, m"),
        "covariance_xy" => ("σxy [m²]", "covariance of x and y, m²"),
        "sigma_heading" => ("σ heading [rad]", "standard deviation of the heading, rad"),
        "sigma_azimuth_deg" => (
            "σ azimuth [°]",
            "standard deviation of the azimuth, degrees",
        ),
        "sigma_azimuth_gon" => ("σ azimuth [gon]", "standard deviation of the azimuth, gon"),
        "ellipse_a95" => (
            "ellipse a 95 % [m]",
            "semi-major axis of the 95 % confidence ellipse, m",
        ),
        "ellipse_b95" => (
            "ellipse b 95 % [m]",
            "semi-minor axis of the 95 % confidence ellipse, m",
        ),
        "ellipse_azimuth_deg" => (
            "ellipse azimuth [°]",
            "azimuth of the ellipse's major axis, degrees clockwise from grid north, 0-180",
        ),
        "ellipse_azimuth_gon" => (
            "ellipse azimuth [gon]",
            "azimuth of the ellipse's major axis, gon clockwise from grid north, 0-200",
        ),
        "scans" => ("scans", "sweeps fused into the station's scan"),
        "length" => ("length [m]", "length, m"),
        "alpha" => (
            "α [rad]",
            "direction of the wall's normal, rad counter-clockwise from x",
        ),
        "r" => (
            "r [m]",
            "distance of the wall's line from the origin along its normal, m",
        ),
        "sigma_alpha" => (
            "σα [rad]",
            "standard deviation of the wall's direction, rad",
        ),
        "sigma_offset" => (
            "σ offset [m]",
            "standard deviation of the wall's position across it at the piece's middle (a \
             face: the largest over its pieces), m",
        ),
        "segments" => ("segments", "station segments fused into it"),
        "points" => ("points", "scan points on it"),
        "width" => ("width [m]", "width between the last hits on either side, m"),
        "crossings" => ("crossings", "beams that passed through it"),
        "pieces" => ("pieces", "wall pieces drawn on the face"),
        "openings" => ("openings", "number of openings"),
        "opening_width" => ("opening width [m]", "total width of the openings, m"),
        "unobserved" => ("unobserved [m]", "length that no beam reached, m"),
        "area" => ("area [m²]", "area, m²"),
        "perimeter" => ("perimeter [m]", "perimeter, m"),
        "count" => ("count", "poses on the trajectory"),
        "kind" => ("kind", "corner, jump_edge or pole"),
        "sigma" => ("σ [m]", "standard deviation of its position, m"),
        "radius" => ("radius [m]", "radius of the pole, m"),
        "sightings" => ("sightings", "stations' sightings fused into it"),
        _ => return None,
    })
}

/// The sibling files of a shapefile, by extension.
fn shapefile_parts(base: &Path) -> [PathBuf; 4] {
    ["shp", "shx", "dbf", "prj"].map(|e| base.with_extension(e))
}

fn write_shapefile(path: &Path, layer: &Layer) -> Result<()> {
    use shapefile::dbase::{FieldName, FieldValue, Record, TableWriterBuilder};
    let shown = path.display().to_string();
    let fail = |e: String| Error::file(shown.clone(), format!("Shapefile: {e}"));
    let prj = layer.crs.as_deref().map(crs_wkt).transpose()?;
    let mut builder = TableWriterBuilder::new();
    for (k, name) in layer.fields.iter().enumerate() {
        let n = FieldName::try_from(dbf_name(name).as_str()).map_err(|e| fail(e.to_string()))?;
        builder = match layer.features.first().map(|f| &f.attributes[k]) {
            Some(Value::Text(_)) => builder.add_character_field(n, 254),
            Some(Value::Int(_)) => builder.add_numeric_field(n, 18, 0),
            // A covariance of millimetre errors is ~1e-6 m²: ten decimals keep one digit.
            _ if name.starts_with("covariance") => builder.add_numeric_field(n, 24, 18),
            _ => builder.add_numeric_field(n, 24, 10),
        };
    }
    let tmp_base = Temporary::beside(path, Some("shp"));
    let tmp = shapefile_parts(tmp_base.path()).map(Temporary::at);
    let result = (|| -> Result<()> {
        let mut w = shapefile::Writer::from_path(tmp_base.path(), builder)
            .map_err(|e| fail(e.to_string()))?;
        for f in &layer.features {
            let mut record = Record::default();
            for (name, v) in layer.fields.iter().zip(&f.attributes) {
                let value = match v {
                    Value::Int(i) => FieldValue::Numeric(Some(*i as f64)),
                    Value::Real(x) => FieldValue::Numeric(x.is_finite().then_some(*x)),
                    Value::Text(s) => FieldValue::Character(Some(s.clone())),
                };
                record.insert(dbf_name(name), value);
            }
            let written = match &f.geometry {
                Geometry::Point(p) => {
                    w.write_shape_and_record(&shapefile::Point::new(p[0], p[1]), &record)
                }
                Geometry::LineString(l) => w.write_shape_and_record(
                    &shapefile::Polyline::new(
                        l.iter()
                            .map(|p| shapefile::Point::new(p[0], p[1]))
                            .collect(),
                    ),
                    &record,
                ),
                // The crate turns the ring clockwise, as a shapefile's outer ring is.
                Geometry::Polygon(ring) => w.write_shape_and_record(
                    &shapefile::Polygon::new(shapefile::PolygonRing::Outer(
                        ring.iter()
                            .map(|p| shapefile::Point::new(p[0], p[1]))
                            .collect(),
                    )),
                    &record,
                ),
            };
            written.map_err(|e| fail(e.to_string()))?;
        }
        drop(w);
        if let Some(wkt) = &prj {
            write_file_atomic(tmp[3].path(), wkt.as_bytes())?;
        }
        Ok(())
    })();
    result?;
    for (t, f) in tmp.into_iter().zip(&shapefile_parts(path)) {
        if t.path().exists() {
            t.commit(f)?;
        } else {
            // A stale .prj of an earlier run in another CRS would mislabel the file.
            let _ = std::fs::remove_file(f);
        }
    }
    Ok(())
}

fn wkt(g: &Geometry) -> String {
    let xy = |p: &[f64; 2]| format!("{} {}", p[0], p[1]);
    match g {
        Geometry::Point(p) => format!("POINT ({})", xy(p)),
        Geometry::LineString(l) => format!(
            "LINESTRING ({})",
            l.iter().map(xy).collect::<Vec<_>>().join(", ")
        ),
        Geometry::Polygon(ring) => format!(
            "POLYGON (({}))",
            ring.iter().map(xy).collect::<Vec<_>>().join(", ")
        ),
    }
}

fn write_gpkg(path: &Path, layer: &Layer) -> Result<()> {
    use gdal::vector::{Feature as OgrFeature, LayerAccess, LayerOptions, OGRFieldType};
    use gdal::vector::{Geometry as OgrGeometry, OGRwkbGeometryType};
    let shown = path.display().to_string();
    let fail = |e: gdal::errors::GdalError| Error::file(shown.clone(), format!("GDAL: {e}"));
    // A local plan gets the engineering CRS, not GeoPackage's "undefined geographic".
    let definition = layer.crs.as_deref().unwrap_or(crate::geo::LOCAL_FRAME_WKT);
    let srs = gdal::spatial_ref::SpatialRef::from_definition(definition)
        .map_err(|e| Error::crs(definition, format!("GDAL cannot use it: {e}")))?;
    let ty = match layer.features.first().map(|f| &f.geometry) {
        Some(Geometry::LineString(_)) => OGRwkbGeometryType::wkbLineString,
        Some(Geometry::Point(_)) => OGRwkbGeometryType::wkbPoint,
        Some(Geometry::Polygon(_)) => OGRwkbGeometryType::wkbPolygon,
        // An empty layer still says what it would hold.
        None => match layer.kind {
            LayerKind::Walls
            | LayerKind::Clutter
            | LayerKind::Openings
            | LayerKind::Unobserved
            | LayerKind::Faces
            | LayerKind::Trajectory => OGRwkbGeometryType::wkbLineString,
            LayerKind::Rooms => OGRwkbGeometryType::wkbPolygon,
            LayerKind::Points
            | LayerKind::Stations
            | LayerKind::Features
            | LayerKind::Poles
            | LayerKind::Poses => OGRwkbGeometryType::wkbPoint,
        },
    };
    let tmp = Temporary::beside(path, Some("gpkg"));
    let result = (|| -> Result<()> {
        let driver = gdal::DriverManager::get_driver_by_name("GPKG").map_err(fail)?;
        let mut ds = driver.create_vector_only(tmp.path()).map_err(fail)?;
        let lyr = ds
            .create_layer(LayerOptions {
                name: layer.kind.name(),
                srs: Some(&srs),
                ty,
                options: None,
            })
            .map_err(fail)?;
        let defs: Vec<(&str, OGRFieldType::Type)> = layer
            .fields
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let t = match layer.features.first().map(|f| &f.attributes[k]) {
                    Some(Value::Text(_)) => OGRFieldType::OFTString,
                    Some(Value::Int(_)) => OGRFieldType::OFTInteger64,
                    _ => OGRFieldType::OFTReal,
                };
                (*name, t)
            })
            .collect();
        lyr.create_defn_fields(&defs).map_err(fail)?;
        for f in &layer.features {
            let mut feature = OgrFeature::new(lyr.defn()).map_err(fail)?;
            feature
                .set_geometry(OgrGeometry::from_wkt(&wkt(&f.geometry)).map_err(fail)?)
                .map_err(fail)?;
            for (k, v) in f.attributes.iter().enumerate() {
                match v {
                    Value::Int(i) => feature.set_field_integer64(k, *i),
                    Value::Real(x) if x.is_nan() => feature.set_field_null(k),
                    Value::Real(x) => feature.set_field_double(k, *x),
                    Value::Text(s) => feature.set_field_string(k, s),
                }
                .map_err(fail)?;
            }
            feature.create(&lyr).map_err(fail)?;
        }
        describe_fields(&ds, layer).map_err(fail)?;
        ds.close().map_err(fail)
    })();
    result?;
    tmp.commit(path)
}

/// The GeoPackage schema extension's `gpkg_data_columns` (OGC 12-128r18 §F.9): each
/// field's alias (in `name` and `title`, `name` being where GDAL ≥ 3.7 reads a field's
/// alternative name) and its description, which GDAL 3.6 cannot write itself.
fn describe_fields(ds: &gdal::Dataset, layer: &Layer) -> gdal::errors::Result<()> {
    let quoted = |s: &str| format!("'{}'", s.replace('\'', "''"));
    let table = quoted(layer.kind.name());
    let rows: Vec<String> = layer
        .fields
        .iter()
        .filter_map(|f| {
            let (alias, description) = field_description(f)?;
            Some(format!(
                "({table}, {}, {}, {}, {})",
                quoted(f),
                quoted(alias),
                quoted(alias),
                quoted(description)
            ))
        })
        .collect();
    if rows.is_empty() {
        return Ok(());
    }
    let described = format!(
        "INSERT INTO gpkg_data_columns (table_name, column_name, name, title, description) \
         VALUES {}",
        rows.join(", ")
    );
    let statements = [
        "CREATE TABLE IF NOT EXISTS gpkg_data_columns (table_name TEXT NOT NULL, \
         column_name TEXT NOT NULL, name TEXT, title TEXT, description TEXT, mime_type TEXT, \
         constraint_name TEXT, CONSTRAINT pk_gdc PRIMARY KEY (table_name, column_name), \
         CONSTRAINT gdc_tn UNIQUE (table_name, name))",
        "INSERT INTO gpkg_extensions (table_name, column_name, extension_name, definition, scope) \
         VALUES ('gpkg_data_columns', NULL, 'gpkg_schema', \
         'http://www.geopackage.org/spec121/#extension_schema', 'read-write')",
        &described,
    ];
    for sql in statements {
        ds.execute_sql(sql, None, gdal::vector::sql::Dialect::DEFAULT)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crs_urn_names_an_authority_code() {
        assert_eq!(crs_urn("EPSG:32633"), "urn:ogc:def:crs:EPSG::32633");
        assert_eq!(crs_urn("+proj=utm +zone=33"), "+proj=utm +zone=33");
    }

    #[test]
    fn wall_pieces_chain_through_their_corners_and_stop_at_a_t() {
        // A room's four walls (one reversed, one corner 0.4 mm apart), a doorway left
        // open in a wall off it, and a T where a third piece meets a corner.
        let room: [&[[f64; 2]]; 4] = [
            &[[0.0, 0.0], [4.0, 0.0]],
            &[[4.0, 3.0], [4.0, 0.0]],
            &[[4.0, 3.0], [0.0, 3.0]],
            &[[0.0, 3.0004], [0.0, 0.0]],
        ];
        let chains = chained(&room);
        assert_eq!(chains.len(), 1, "{chains:?}");
        let (vertices, closed) = &chains[0];
        assert!(closed);
        assert_eq!(
            vertices,
            &[[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]],
            "each corner once, the first piece's end kept"
        );
        let open: [&[[f64; 2]]; 3] = [
            &[[5.0, 1.0], [6.0, 1.0]],
            &[[7.0, 1.0], [9.0, 1.0]],
            &[[9.0, 1.0], [9.0, 2.0], [9.5, 3.0]],
        ];
        assert_eq!(
            chained(&open),
            [
                (vec![[5.0, 1.0], [6.0, 1.0]], false),
                (vec![[7.0, 1.0], [9.0, 1.0], [9.0, 2.0], [9.5, 3.0]], false),
            ]
        );
        // Reached from its middle, a chain is drawn from one free end to the other.
        let middle_first: [&[[f64; 2]]; 3] = [
            &[[1.0, 0.0], [2.0, 0.0]],
            &[[2.0, 0.0], [2.0, 1.0], [3.0, 1.0]],
            &[[1.0, 0.0], [0.0, 0.0]],
        ];
        assert_eq!(
            chained(&middle_first),
            [(
                vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [3.0, 1.0]],
                false
            )]
        );
        let t: [&[[f64; 2]]; 3] = [
            &[[0.0, 0.0], [1.0, 0.0]],
            &[[1.0, 0.0], [2.0, 0.0]],
            &[[1.0, 0.0], [1.0, 1.0]],
        ];
        assert_eq!(
            chained(&t),
            [
                (vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], false),
                (vec![[1.0, 0.0], [1.0, 1.0]], false),
            ],
            "through a T straight on; its stem on its own"
        );
        // Where no piece runs straight on, every chain ends at the corner.
        let y: [&[[f64; 2]]; 3] = [
            &[[0.0, 0.0], [1.0, 0.0]],
            &[[1.0, 0.0], [2.0, 1.0]],
            &[[1.0, 0.0], [2.0, -1.0]],
        ];
        assert_eq!(chained(&y).len(), 3);
    }
}
