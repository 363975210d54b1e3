//! `features --geojson`: every station's features as one GeoJSON FeatureCollection, each
//! in its station's sensor frame (m), for a look in QGIS or a GeoJSON viewer.

use crate::error::Result;
use crate::io::export::{geojson_feature, geojson_text};
use crate::model::Features;
use geojson::{FeatureCollection, GeometryValue};
use serde_json::{Value, json};

fn feature(
    station: u32,
    kind: &str,
    geometry: GeometryValue,
    mut properties: Value,
) -> geojson::Feature {
    properties["station"] = json!(station);
    properties["kind"] = json!(kind);
    geojson_feature(geometry, properties)
}

/// All stations' features as one FeatureCollection, coordinates in each sensor frame (m),
/// as GeoJSON text.
///
/// # Errors
/// When the JSON cannot be serialised.
pub fn geojson(all: &[Features]) -> Result<String> {
    let point = |x: f64, y: f64| GeometryValue::new_point([x, y]);
    let mut out = Vec::new();
    for f in all {
        let s = f.station;
        for l in &f.lines {
            out.push(feature(
                s,
                "line",
                GeometryValue::new_line_string([[l.start.x, l.start.y], [l.end.x, l.end.y]]),
                json!({"alpha": l.alpha, "r": l.r, "covariance": l.covariance,
                       "points": l.points, "first_beam": l.first_beam, "last_beam": l.last_beam}),
            ));
        }
        for c in &f.corners {
            out.push(feature(
                s,
                "corner",
                point(c.position.x, c.position.y),
                json!({"covariance": c.covariance, "direction_prev": c.direction_prev,
                       "direction_next": c.direction_next}),
            ));
        }
        for e in &f.jump_edges {
            out.push(feature(
                s,
                "jump_edge",
                point(e.position.x, e.position.y),
                json!({"beam": e.beam, "background_after": e.background_after}),
            ));
        }
        for p in &f.poles {
            out.push(feature(
                s,
                "pole",
                point(p.center.x, p.center.y),
                json!({"radius": p.radius, "covariance": p.covariance, "points": p.points}),
            ));
        }
    }
    geojson_text(&FeatureCollection::new(out))
}
