//! The survey in its final frame: each station with its adjusted (or georeferenced) pose,
//! and its features carried into that frame. What `grid`, `export` and `compare` draw on;
//! read from a survey by `SurveyFile::placed`.

use super::{Features, PoseRecord, Station};
use nalgebra::{Matrix2, Point2};

/// The stations and poses of a survey in its final frame.
#[derive(Debug, Clone)]
pub struct Placed {
    pub stations: Vec<Station>,
    pub poses: Vec<PoseRecord>,
    /// The CRS, `None` for a local frame.
    pub crs: Option<String>,
    /// Names of stations without a pose.
    pub unplaced: Vec<String>,
    /// Names of stations in blocks of the network other than the datum's: each is in a
    /// frame of its own that nothing ties to this one, so they are left out.
    pub other_blocks: Vec<String>,
}

/// A point seen from a station at `pose`, with its 2×2 covariance (row-major, m²), carried
/// into the final frame: moved, and its covariance turned.
pub fn carry(
    pose: &super::Pose2,
    at: &super::Xy,
    covariance: &[f64; 4],
) -> (Point2<f64>, Matrix2<f64>) {
    let r = pose.rotation.to_rotation_matrix().into_inner();
    (
        pose * Point2::new(at.x, at.y),
        r * Matrix2::from_row_slice(covariance) * r.transpose(),
    )
}

impl Placed {
    /// Each placed station with its pose record, in station order.
    pub fn pairs(&self) -> impl Iterator<Item = (&Station, &PoseRecord)> {
        self.stations.iter().filter_map(|s| {
            self.poses
                .iter()
                .find(|p| p.station == s.id)
                .map(|p| (s, p))
        })
    }

    /// The frame name for messages and outputs.
    pub fn frame(&self) -> &str {
        self.crs.as_deref().unwrap_or("local")
    }

    /// The placement carried by `datum`, a rigid transformation of the whole frame (into
    /// a control frame, say): each pose moved and turned, its covariance turned with it.
    pub fn carried(&self, datum: &super::Pose2) -> Placed {
        let (s, c) = datum.rotation.angle().sin_cos();
        let turn = nalgebra::Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let poses = self
            .poses
            .iter()
            .map(|p| {
                let q = datum * p.pose();
                let covariance = turn * p.cov() * turn.transpose();
                PoseRecord {
                    x: q.translation.x,
                    y: q.translation.y,
                    theta: q.rotation.angle(),
                    covariance: super::pose::mat3_to_array(&covariance),
                    ..p.clone()
                }
            })
            .collect();
        Placed {
            poses,
            ..self.clone()
        }
    }

    /// What to tell the user about stations left out, if any were.
    pub fn unplaced_warning(&self, stage: &str) -> Option<String> {
        let mut parts = Vec::new();
        if !self.unplaced.is_empty() {
            parts.push(format!(
                "{} stations have no pose and are left out: {}",
                self.unplaced.len(),
                self.unplaced.join(", ")
            ));
        }
        if !self.other_blocks.is_empty() {
            parts.push(format!(
                "{} stations lie in blocks of the network that share no frame with the datum's and are left out: {} (`stopgo plan` proposes stations that join them)",
                self.other_blocks.len(),
                self.other_blocks.join(", ")
            ));
        }
        (!parts.is_empty()).then(|| format!("{stage}: {}", parts.join("; ")))
    }
}

/// A line segment of one station carried into the final frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedSegment {
    pub station: u32,
    pub start: Point2<f64>,
    pub end: Point2<f64>,
    /// Index into the station's `lines`.
    pub line: usize,
    pub points: u32,
}

/// A corner of one station carried into the final frame, with its covariance (the
/// corner's own, rotated; the pose's uncertainty is not included).
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedCorner {
    pub station: u32,
    pub position: Point2<f64>,
    pub covariance: Matrix2<f64>,
}

impl Placed {
    /// Each placed station with its pose record and its features, in station order; a
    /// station without features is left out.
    pub fn with_features<'a>(
        &'a self,
        features: &'a [Features],
    ) -> impl Iterator<Item = (&'a Station, &'a PoseRecord, &'a Features)> {
        self.pairs().filter_map(move |(s, p)| {
            super::features::of_station(features, s.id).map(|f| (s, p, f))
        })
    }

    /// Every station's segments in the final frame, in station order.
    pub fn segments(&self, features: &[Features]) -> Vec<PlacedSegment> {
        let mut out = Vec::new();
        for (s, pose, f) in self.with_features(features) {
            let t = pose.pose();
            for (k, l) in f.lines.iter().enumerate() {
                out.push(PlacedSegment {
                    station: s.id,
                    start: t * Point2::new(l.start.x, l.start.y),
                    end: t * Point2::new(l.end.x, l.end.y),
                    line: k,
                    points: l.points,
                });
            }
        }
        out
    }

    /// Every station's corners in the final frame, in station order.
    pub fn corners(&self, features: &[Features]) -> Vec<PlacedCorner> {
        let mut out = Vec::new();
        for (s, pose, f) in self.with_features(features) {
            for c in &f.corners {
                let (position, covariance) = carry(&pose.pose(), &c.position, &c.covariance);
                out.push(PlacedCorner {
                    station: s.id,
                    position,
                    covariance,
                });
            }
        }
        out
    }
}
