//! The export's layers: the placed survey and its features drawn as GIS features with
//! attributes — walls fused across stations and cut by what the scans saw, with their
//! clutter, openings and unobserved stretches apart, thinned points, stations with their error
//! ellipses, the trajectory, corners and poles, poses — for `io::export` to write.

use crate::algo::walls::{self, CloudPoint, GapKind, Sight};
use crate::io::export::{Feature, Geometry, Layer, LayerKind, Value};
use crate::model::placed::{Placed, carry};
use crate::model::pose::ellipse95;
use crate::model::{Features, PoseRecord};
use nalgebra::{Matrix2, Point2, SymmetricEigen};
use serde::{Deserialize, Serialize};

/// How layers are built.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    pub walls: walls::Params,
    /// Smallest spacing of the points layer, m (seed 001, Table 1: d_gap = 2 cm);
    /// 0 keeps every point.
    pub d_gap: f64,
    /// The unit of the stations' azimuths.
    pub angle_unit: AngleUnit,
    /// The narrowest room, m (twice its area over its perimeter): the band between a
    /// thick wall's two faces is not one.
    pub min_room_width: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            walls: walls::Params::default(),
            d_gap: 0.02,
            angle_unit: AngleUnit::Degrees,
            min_room_width: 0.5,
        }
    }
}

/// The unit a surveyor's azimuths are given in.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AngleUnit {
    /// 360 to the full turn.
    #[cfg_attr(feature = "cli", value(name = "deg"))]
    Degrees,
    /// 400 to the full turn (grad).
    Gon,
}

impl AngleUnit {
    fn per_radian(self) -> f64 {
        match self {
            AngleUnit::Degrees => 180.0 / std::f64::consts::PI,
            AngleUnit::Gon => 200.0 / std::f64::consts::PI,
        }
    }

    /// An angle counter-clockwise from the x axis (rad) as an azimuth: clockwise from the
    /// y axis (grid north in a projected CRS), in [0, `period` of a turn), here a full
    /// turn for a heading and half a turn for an axis.
    fn azimuth(self, angle: f64, period: f64) -> f64 {
        let turn = std::f64::consts::TAU * period;
        (std::f64::consts::FRAC_PI_2 - angle).rem_euclid(turn) * self.per_radian()
    }

    /// The stations' field names in this unit: azimuth, its σ, the ellipse's azimuth.
    fn field_names(self) -> [&'static str; 3] {
        match self {
            AngleUnit::Degrees => ["azimuth_deg", "sigma_azimuth_deg", "ellipse_azimuth_deg"],
            AngleUnit::Gon => ["azimuth_gon", "sigma_azimuth_gon", "ellipse_azimuth_gon"],
        }
    }
}

fn secs(ns: u64) -> f64 {
    ns as f64 / 1e9
}

/// The placed stations' poses in time order.
fn in_time_order(placed: &Placed) -> Vec<&PoseRecord> {
    let mut poses: Vec<&PoseRecord> = placed.pairs().map(|(_, p)| p).collect();
    poses.sort_by_key(|p| (p.stamp_ns, p.station));
    poses
}

fn name_of(placed: &Placed, station: u32) -> String {
    placed
        .stations
        .iter()
        .find(|s| s.id == station)
        .map_or_else(|| format!("S{station}"), |s| s.name.clone())
}

/// The stations' names, comma-separated, as one attribute.
fn station_names(placed: &Placed, stations: &[u32]) -> Value {
    let names: Vec<String> = stations.iter().map(|&s| name_of(placed, s)).collect();
    Value::Text(names.join(","))
}

fn sigmas(p: &PoseRecord) -> [f64; 3] {
    let c = p.cov();
    [
        c[(0, 0)].max(0.0).sqrt(),
        c[(1, 1)].max(0.0).sqrt(),
        c[(2, 2)].max(0.0).sqrt(),
    ]
}

/// Builds each of `kinds` from the placed survey and its features (needed for the walls
/// and their kin, features and poles); the walls are found once for all their layers.
pub fn build(
    kinds: &[LayerKind],
    placed: &Placed,
    features: &[Features],
    params: &Params,
) -> Vec<Layer> {
    let found = std::cell::OnceCell::new();
    let walls = || found.get_or_init(|| placed_walls(placed, features, &params.walls));
    kinds
        .iter()
        .map(|&kind| {
            let (fields, items): (Vec<&'static str>, Vec<Feature>) = match kind {
                LayerKind::Walls => walls_layer(placed, walls(), false),
                LayerKind::Clutter => walls_layer(placed, walls(), true),
                LayerKind::Openings => gaps_layer(placed, walls(), GapKind::Opening),
                LayerKind::Unobserved => gaps_layer(placed, walls(), GapKind::Unobserved),
                LayerKind::Rooms => rooms_layer(placed, walls(), params.min_room_width),
                LayerKind::Faces => faces_layer(placed, walls()),
                LayerKind::Points => points_layer(placed, params.d_gap),
                LayerKind::Stations => stations_layer(placed, params.angle_unit),
                LayerKind::Trajectory => trajectory_layer(placed),
                LayerKind::Features => features_layer(placed, features),
                LayerKind::Poles => poles_layer(placed, features),
                LayerKind::Poses => poses_layer(placed),
            };
            Layer {
                kind,
                fields,
                features: items,
                crs: placed.crs.clone(),
            }
        })
        .collect()
}

/// The placed survey's walls, cut by what its scans saw.
fn placed_walls(placed: &Placed, features: &[Features], params: &walls::Params) -> walls::Outcome {
    let poses: Vec<PoseRecord> = placed.pairs().map(|(_, p)| p.clone()).collect();
    let sights: Vec<Sight<'_>> = placed
        .pairs()
        .filter_map(|(s, p)| {
            s.scan.as_ref().map(|scan| Sight {
                station: s.id,
                pose: p,
                scan,
            })
        })
        .collect();
    walls::walls(&poses, features, &sights, params)
}

/// The solid pieces of the faces: the walls, or (`clutter`) the short and poorly
/// determined ones.
fn walls_layer(
    placed: &Placed,
    o: &walls::Outcome,
    clutter: bool,
) -> (Vec<&'static str>, Vec<Feature>) {
    let items = o
        .walls
        .iter()
        .filter(|w| w.clutter == clutter)
        .enumerate()
        .map(|(k, w)| Feature {
            geometry: Geometry::LineString(vec![w.start, w.end]),
            attributes: vec![
                Value::Int(k as i64),
                Value::Int(w.face as i64),
                Value::Real(w.length()),
                Value::Real(w.alpha),
                Value::Real(w.r),
                Value::Real(w.sigma_alpha),
                Value::Real(w.sigma_offset),
                Value::Int(w.segments as i64),
                Value::Int(i64::from(w.points)),
                station_names(placed, &w.stations),
            ],
            label: None,
        })
        .collect();
    (
        vec![
            "id",
            "face",
            "length",
            "alpha",
            "r",
            "sigma_alpha",
            "sigma_offset",
            "segments",
            "points",
            "stations",
        ],
        items,
    )
}

/// The gaps of one kind between pieces of a face: openings (with the stations whose beams
/// went through), or unobserved stretches.
fn gaps_layer(
    placed: &Placed,
    o: &walls::Outcome,
    kind: GapKind,
) -> (Vec<&'static str>, Vec<Feature>) {
    let items = o
        .gaps
        .iter()
        .filter(|g| g.kind == kind)
        .enumerate()
        .map(|(k, g)| Feature {
            geometry: Geometry::LineString(vec![g.start, g.end]),
            attributes: vec![
                Value::Int(k as i64),
                Value::Int(g.face as i64),
                Value::Real(g.width()),
                Value::Int(i64::from(g.crossings)),
                station_names(placed, &g.stations),
            ],
            label: None,
        })
        .collect();
    (vec!["id", "face", "width", "crossings", "stations"], items)
}

/// One feature per wall face that has a wall (not only clutter): a line from its first
/// piece's end to its last's, with the length drawn, the pieces, the openings and their
/// width, the unobserved length, the line's σ (the offset's largest over the pieces) and
/// the stations that hit it.
fn faces_layer(placed: &Placed, o: &walls::Outcome) -> (Vec<&'static str>, Vec<Feature>) {
    let mut items = Vec::new();
    for face in 0..o.faces {
        let pieces: Vec<&walls::Wall> = o
            .walls
            .iter()
            .filter(|w| w.face == face && !w.clutter)
            .collect();
        let Some(first) = pieces.first() else {
            continue;
        };
        let (s, c) = first.alpha.sin_cos();
        let along = |p: &[f64; 2]| -p[0] * s + p[1] * c;
        let ends = pieces.iter().flat_map(|w| [w.start, w.end]);
        let from = ends.clone().min_by(|a, b| along(a).total_cmp(&along(b)));
        let to = ends.max_by(|a, b| along(a).total_cmp(&along(b)));
        let (Some(from), Some(to)) = (from, to) else {
            continue;
        };
        let gaps = |kind: GapKind| {
            o.gaps
                .iter()
                .filter(move |g| g.face == face && g.kind == kind)
        };
        let mut stations: Vec<u32> = pieces.iter().flat_map(|w| w.stations.clone()).collect();
        stations.sort_unstable();
        stations.dedup();
        items.push(Feature {
            geometry: Geometry::LineString(vec![from, to]),
            attributes: vec![
                Value::Int(face as i64),
                Value::Int(pieces.len() as i64),
                Value::Real(pieces.iter().fold(0.0, |sum, w| sum + w.length())),
                Value::Int(gaps(GapKind::Opening).count() as i64),
                Value::Real(gaps(GapKind::Opening).fold(0.0, |sum, g| sum + g.width())),
                Value::Real(gaps(GapKind::Unobserved).fold(0.0, |sum, g| sum + g.width())),
                Value::Real(first.alpha),
                Value::Real(first.r),
                Value::Real(first.sigma_alpha),
                Value::Real(pieces.iter().map(|w| w.sigma_offset).fold(0.0, f64::max)),
                station_names(placed, &stations),
            ],
            label: None,
        });
    }
    (
        vec![
            "face",
            "pieces",
            "length",
            "openings",
            "opening_width",
            "unobserved",
            "alpha",
            "r",
            "sigma_alpha",
            "sigma_offset",
            "stations",
        ],
        items,
    )
}

/// The rooms the walls close, with their area, perimeter, openings and unobserved length.
fn rooms_layer(
    placed: &Placed,
    o: &walls::Outcome,
    min_width: f64,
) -> (Vec<&'static str>, Vec<Feature>) {
    let stations: Vec<Point2<f64>> = placed.pairs().map(|(_, p)| Point2::new(p.x, p.y)).collect();
    let items = walls::rooms(o, &stations, min_width)
        .into_iter()
        .enumerate()
        .map(|(k, r)| Feature {
            geometry: Geometry::Polygon(r.ring.clone()),
            attributes: vec![
                Value::Text(format!("R{}", k + 1)),
                Value::Real(r.area),
                Value::Real(r.perimeter),
                Value::Int(r.openings as i64),
                Value::Real(r.unobserved),
            ],
            // DXF's own escape for ², which R2000's code page has not.
            label: Some(format!("R{} {:.2} m\\U+00B2", k + 1, r.area)),
        })
        .collect();
    (
        vec!["name", "area", "perimeter", "openings", "unobserved"],
        items,
    )
}

fn points_layer(placed: &Placed, d_gap: f64) -> (Vec<&'static str>, Vec<Feature>) {
    let cloud = placed.pairs().flat_map(|(s, p)| {
        let t = p.pose();
        s.scan.iter().flat_map(move |scan| {
            scan.points().map(move |(_, q)| CloudPoint {
                station: s.id,
                position: t * q,
            })
        })
    });
    let items = walls::thin(cloud, d_gap)
        .into_iter()
        .map(|c| Feature {
            geometry: Geometry::Point([c.position.x, c.position.y]),
            attributes: vec![
                Value::Text(name_of(placed, c.station)),
                Value::Real(c.position.x),
                Value::Real(c.position.y),
            ],
            label: None,
        })
        .collect();
    (vec!["station", "x", "y"], items)
}

fn stations_layer(placed: &Placed, unit: AngleUnit) -> (Vec<&'static str>, Vec<Feature>) {
    let items = placed
        .pairs()
        .map(|(s, p)| {
            let [sx, sy, st] = sigmas(p);
            let c = p.cov();
            let (a, b, dir) = ellipse95(&c.fixed_view::<2, 2>(0, 0).into_owned());
            Feature {
                geometry: Geometry::Point([p.x, p.y]),
                attributes: vec![
                    Value::Text(s.name.clone()),
                    Value::Int(i64::from(s.id)),
                    Value::Real(secs(p.stamp_ns)),
                    Value::Real(unit.azimuth(p.theta, 1.0)),
                    Value::Real(sx),
                    Value::Real(sy),
                    Value::Real(c[(0, 1)]),
                    Value::Real(st * unit.per_radian()),
                    Value::Real(a),
                    Value::Real(b),
                    Value::Real(unit.azimuth(dir, 0.5)),
                    Value::Int(i64::from(s.scans_fused)),
                ],
                label: Some(s.name.clone()),
            }
        })
        .collect();
    let [azimuth, sigma_azimuth, ellipse_azimuth] = unit.field_names();
    (
        vec![
            "name",
            "id",
            "time",
            azimuth,
            "sigma_x",
            "sigma_y",
            "covariance_xy",
            sigma_azimuth,
            "ellipse_a95",
            "ellipse_b95",
            ellipse_azimuth,
            "scans",
        ],
        items,
    )
}

fn trajectory_layer(placed: &Placed) -> (Vec<&'static str>, Vec<Feature>) {
    let poses = in_time_order(placed);
    let line: Vec<[f64; 2]> = poses.iter().map(|p| [p.x, p.y]).collect();
    let length: f64 = line
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum();
    let items = if line.len() < 2 {
        Vec::new()
    } else {
        let names: Vec<&str> = poses.iter().map(|p| p.name.as_str()).collect();
        vec![Feature {
            geometry: Geometry::LineString(line),
            attributes: vec![
                Value::Int(poses.len() as i64),
                Value::Real(length),
                Value::Text(names.join(",")),
            ],
            label: None,
        }]
    };
    (vec!["count", "length", "stations"], items)
}

fn features_layer(placed: &Placed, features: &[Features]) -> (Vec<&'static str>, Vec<Feature>) {
    let mut items = Vec::new();
    let sigma = |c: &[f64; 4]| largest_sigma(&Matrix2::from_row_slice(c));
    for (s, p, f) in placed.with_features(features) {
        let t = p.pose();
        let mut push = |kind: &str, at: Point2<f64>, sigma: Option<f64>, radius: Option<f64>| {
            let at = t * at;
            items.push(Feature {
                geometry: Geometry::Point([at.x, at.y]),
                attributes: vec![
                    Value::Text(kind.into()),
                    Value::Text(s.name.clone()),
                    sigma.map_or(Value::Real(f64::NAN), Value::Real),
                    radius.map_or(Value::Real(f64::NAN), Value::Real),
                ],
                label: Some(kind.into()),
            });
        };
        for c in &f.corners {
            push(
                "corner",
                Point2::new(c.position.x, c.position.y),
                Some(sigma(&c.covariance)),
                None,
            );
        }
        for e in &f.jump_edges {
            push(
                "jump_edge",
                Point2::new(e.position.x, e.position.y),
                None,
                None,
            );
        }
        for q in &f.poles {
            push(
                "pole",
                Point2::new(q.center.x, q.center.y),
                Some(sigma(&q.covariance)),
                Some(q.radius),
            );
        }
    }
    (vec!["kind", "station", "sigma", "radius"], items)
}

/// The largest σ of a pole's centre, as a share of its radius, for it to be drawn. On the
/// sample interior the radiator columns and the pillar have 0.01–0.06, the arcs fitted to
/// its walls 0.08–1.3.
const POLE_SIGMA_SHARE: f64 = 0.1;

/// One station's sighting of a pole, in the final frame.
struct Sighting {
    centre: Point2<f64>,
    /// Covariance of the centre, turned into the final frame, m².
    covariance: Matrix2<f64>,
    radius: f64,
    points: u32,
    station: String,
}

/// The poles every station saw, fused: sightings whose centres lie within each other's
/// disc are one pole, its centre the inverse-covariance weighted mean of theirs and its
/// radius the mean weighted by the points on the arc. Each carries its σ (the fused
/// centre's larger axis) and the stations that saw it. Left out: a pole seen from one
/// station only (one arc is as often a wall's end or a fragment of clutter), and one
/// whose centre is not known to [`POLE_SIGMA_SHARE`] of its radius (a circle fitted to a
/// flat piece of wall has a centre anywhere behind it).
fn poles_layer(placed: &Placed, features: &[Features]) -> (Vec<&'static str>, Vec<Feature>) {
    let mut sightings = Vec::new();
    for (s, p, f) in placed.with_features(features) {
        for q in &f.poles {
            let (centre, covariance) = carry(&p.pose(), &q.center, &q.covariance);
            sightings.push(Sighting {
                centre,
                covariance,
                radius: q.radius,
                points: q.points,
                station: s.name.clone(),
            });
        }
    }
    // Greedy in station order, so that the same survey gives the same poles; each pole
    // keeps its fused centre and radius, refreshed when a sighting joins it.
    let mut poles: Vec<(Vec<Sighting>, Point2<f64>, f64)> = Vec::new();
    for sighting in sightings {
        match poles
            .iter()
            .position(|(_, c, r)| (c - sighting.centre).norm() < r.max(sighting.radius))
        {
            Some(k) => {
                let pole = &mut poles[k];
                pole.0.push(sighting);
                let (centre, _, radius) = fuse(&pole.0);
                (pole.1, pole.2) = (centre, radius);
            }
            None => {
                let (centre, radius) = (sighting.centre, sighting.radius);
                poles.push((vec![sighting], centre, radius));
            }
        }
    }
    let items = poles
        .iter()
        .filter_map(|(p, _, _)| {
            let mut stations: Vec<&str> = p.iter().map(|s| s.station.as_str()).collect();
            stations.dedup();
            let (centre, covariance, radius) = fuse(p);
            let sigma = largest_sigma(&covariance);
            (stations.len() >= 2 && sigma < POLE_SIGMA_SHARE * radius)
                .then_some((p, stations, centre, radius, sigma))
        })
        .enumerate()
        .map(|(k, (p, stations, centre, radius, sigma))| Feature {
            geometry: Geometry::Point([centre.x, centre.y]),
            attributes: vec![
                Value::Text(format!("P{}", k + 1)),
                Value::Real(radius),
                Value::Real(sigma),
                Value::Int(p.len() as i64),
                Value::Text(stations.join(",")),
            ],
            label: Some(format!("P{}", k + 1)),
        })
        .collect();
    (
        vec!["name", "radius", "sigma", "sightings", "stations"],
        items,
    )
}

/// The σ of a 2×2 covariance's larger axis.
fn largest_sigma(covariance: &Matrix2<f64>) -> f64 {
    SymmetricEigen::new(*covariance)
        .eigenvalues
        .max()
        .max(0.0)
        .sqrt()
}

/// A pole's fused centre, its covariance and its radius.
fn fuse(sightings: &[Sighting]) -> (Point2<f64>, Matrix2<f64>, f64) {
    // A floor of (0.1 mm)² keeps a sighting with a degenerate covariance invertible.
    let floor = Matrix2::identity() * 1e-8;
    let (mut information, mut weighted) = (Matrix2::zeros(), nalgebra::Vector2::zeros());
    let (mut points, mut radius) = (0.0, 0.0);
    for s in sightings {
        let w = (s.covariance + floor)
            .try_inverse()
            .unwrap_or_else(Matrix2::zeros);
        information += w;
        weighted += w * s.centre.coords;
        points += f64::from(s.points.max(1));
        radius += f64::from(s.points.max(1)) * s.radius;
    }
    let covariance = information.try_inverse().unwrap_or(floor);
    (
        Point2::from(covariance * weighted),
        covariance,
        radius / points,
    )
}

fn poses_layer(placed: &Placed) -> (Vec<&'static str>, Vec<Feature>) {
    let items = in_time_order(placed)
        .into_iter()
        .map(|p| {
            let [sx, sy, st] = sigmas(p);
            Feature {
                geometry: Geometry::Point([p.x, p.y]),
                attributes: vec![
                    Value::Text(name_of(placed, p.station)),
                    Value::Real(secs(p.stamp_ns)),
                    Value::Real(p.x),
                    Value::Real(p.y),
                    Value::Real(p.theta),
                    Value::Real(sx),
                    Value::Real(sy),
                    Value::Real(p.covariance[1]),
                    Value::Real(st),
                ],
                label: Some(p.name.clone()),
            }
        })
        .collect();
    (
        vec![
            "station",
            "time",
            "x",
            "y",
            "heading",
            "sigma_x",
            "sigma_y",
            "covariance_xy",
            "sigma_heading",
        ],
        items,
    )
}

#[cfg(test)]
mod tests {
    use super::AngleUnit;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    #[test]
    fn an_azimuth_runs_clockwise_from_north_in_degrees_or_gon() {
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        // Facing east (x), north (y), west, south.
        for (heading, degrees) in [
            (0.0, 90.0),
            (FRAC_PI_2, 0.0),
            (PI, 270.0),
            (-FRAC_PI_2, 180.0),
        ] {
            assert!(close(AngleUnit::Degrees.azimuth(heading, 1.0), degrees));
            assert!(close(AngleUnit::Gon.azimuth(heading, 1.0), degrees / 0.9));
        }
        // An axis has no sense: north-west to south-east is 135°, either way along it.
        for direction in [-FRAC_PI_4, 3.0 * FRAC_PI_4] {
            assert!(close(AngleUnit::Degrees.azimuth(direction, 0.5), 135.0));
        }
    }
}
