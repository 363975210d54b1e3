//! The survey in its final frame: each station with its adjusted (or georeferenced) pose,
//! and its features carried into that frame. What `grid`, `export` and `compare` draw on.

use crate::error::{Error, Result};
use crate::io::mcap::{SurveyFile, topics};
use crate::model::{Features, PoseRecord, Station};
use nalgebra::{Matrix2, Point2};

/// The stations and poses of a survey in its final frame.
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

impl Placed {
    /// Reads `/stations` and `/poses`; the CRS from the survey record or the poses' frame.
    pub fn read(survey: &SurveyFile) -> Result<Self> {
        if !survey.has_topic(topics::POSES) {
            return Err(Error::file(
                &survey.source,
                "no /poses channel; run `stopgo adjust` (and `stopgo georef`) first",
            ));
        }
        let stations: Vec<Station> = survey.decode(topics::STATIONS)?;
        let (poses, others): (Vec<PoseRecord>, Vec<PoseRecord>) = survey
            .decode::<PoseRecord>(topics::POSES)?
            .into_iter()
            .partition(|p| p.block == 0);
        let frames: std::collections::BTreeSet<&str> =
            poses.iter().map(|p| p.frame_id.as_str()).collect();
        if frames.len() > 1 {
            return Err(Error::file(
                &survey.source,
                format!("/poses mixes frames {frames:?}; expected one"),
            ));
        }
        let crs = survey.crs().or_else(|| {
            frames
                .first()
                .filter(|f| **f != "local")
                .map(|f| f.to_string())
        });
        let unplaced = stations
            .iter()
            .filter(|s| !poses.iter().chain(&others).any(|p| p.station == s.id))
            .map(|s| s.name.clone())
            .collect();
        Ok(Placed {
            stations,
            poses,
            crs,
            unplaced,
            other_blocks: others.into_iter().map(|p| p.name).collect(),
        })
    }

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
    /// Every station's segments in the final frame, in station order.
    pub fn segments(&self, features: &[Features]) -> Vec<PlacedSegment> {
        let mut out = Vec::new();
        for (s, pose) in self.pairs() {
            let Some(f) = features.iter().find(|f| f.station == s.id) else {
                continue;
            };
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
        for (s, pose) in self.pairs() {
            let Some(f) = features.iter().find(|f| f.station == s.id) else {
                continue;
            };
            let t = pose.pose();
            let r = t.rotation.to_rotation_matrix().into_inner();
            for c in &f.corners {
                out.push(PlacedCorner {
                    station: s.id,
                    position: t * Point2::new(c.position.x, c.position.y),
                    covariance: r * Matrix2::from_row_slice(&c.covariance) * r.transpose(),
                });
            }
        }
        out
    }
}
