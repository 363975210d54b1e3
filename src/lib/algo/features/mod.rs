//! Feature extraction from one station's scan: clusters split at range jumps, jump edges
//! on their near sides, split-and-merge line segments with an (α, r) covariance, corners
//! where two segments meet, and poles (small round clusters fitted as circles).
//!
//! Register (seed 000's feature matching, seed 001's point-to-line matching), `plan` (the
//! gaps at the ends of line fragments) and `export` (walls) all read these features, so
//! every estimate carries a covariance propagated from the per-beam range noise.

mod clusters;
mod corners;
mod lines;
mod poles;

pub use clusters::Beam;

use crate::model::{Features, JumpEdge, LineSegment, Pole, Scan, Station};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Tuning of the extractor; defaults follow seed 001's Table 1 where it gives a value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Smallest incidence angle between a beam and a surface still taken as continuous
    /// (Borges & Aldon's λ), rad. Consecutive points farther apart than a surface at this
    /// angle would put them start a new cluster.
    pub breakpoint_lambda: f64,
    /// Multiple of the combined range σ of two consecutive beams added to the breakpoint
    /// distance, so noise alone does not split a cluster (dimensionless).
    pub breakpoint_sigma_factor: f64,
    /// Largest distance of a point from the chord of its line candidate before the
    /// candidate is split (seed 001's d_line), m.
    pub d_line: f64,
    /// Fewest points a line segment is fitted from.
    pub min_line_points: usize,
    /// Quantile of χ²(2) below which two neighbouring segments count as collinear and are
    /// merged (the Mahalanobis distance of their (α, r) difference), dimensionless.
    pub merge_chi2: f64,
    /// Smallest change of direction between two consecutive segments that makes a corner
    /// (seed 000's Δα_th), rad.
    pub corner_min_angle: f64,
    /// A segment takes part in a corner when it is at least this long (seed 000's len_th), m …
    pub corner_min_length: f64,
    /// … or has at least this many points (seed 000's n_th).
    pub corner_min_points: usize,
    /// Largest distance from the two segments' facing end points to their intersection
    /// for a corner, m; beyond it the segments do not meet.
    pub corner_max_gap: f64,
    /// Fewest points of a pole.
    pub pole_min_points: usize,
    /// Radius range of a pole, m.
    pub pole_min_radius: f64,
    pub pole_max_radius: f64,
    /// Largest RMS of the circle fit's residuals, in units of the range σ, for a pole.
    pub pole_max_rms_sigma: f64,
    /// Fit the lines of the segments at an open cluster's ends without their outermost
    /// point, a mixed-pixel candidate at the range jump (the extent keeps it).
    pub refit_ends: bool,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            breakpoint_lambda: 10f64.to_radians(),
            breakpoint_sigma_factor: 3.0,
            d_line: 0.02,
            min_line_points: 6,
            merge_chi2: 9.21,
            corner_min_angle: 30f64.to_radians(),
            corner_min_length: 0.3,
            corner_min_points: 10,
            corner_max_gap: 0.2,
            pole_min_points: 5,
            pole_min_radius: 0.02,
            pole_max_radius: 0.5,
            pole_max_rms_sigma: 3.0,
            refit_ends: true,
        }
    }
}

/// Range σ of bosch-class phase scanners (seed 001's floor-plan sensor), m: the default
/// when a scan carries no per-beam σ.
pub const DEFAULT_RANGE_SIGMA: f64 = 0.002;

/// The features of one scan in its sensor frame. `range_sigma_default` (m) applies where
/// the scan has no per-beam `range_sigma`. The record's station is 0 and its time the
/// scan's; [`extract_stations`] sets both.
pub fn extract(scan: &Scan, range_sigma_default: f64, params: &Params) -> Features {
    Clustered::new(scan, range_sigma_default, params).features()
}

/// A scan's beams split into clusters and its poles fitted, kept so that line segments at
/// several d_line reuse them: registration halves d_line level by level, and the beams,
/// clusters and poles (none of which depend on d_line) cost as much as the lines.
pub struct Clustered {
    stamp_ns: u64,
    params: Params,
    beams: Vec<Beam>,
    jump_edges: Vec<JumpEdge>,
    /// Each cluster's beams in scan order, whether it is closed, and its pole if it is one.
    clusters: Vec<(Vec<Beam>, bool, Option<Pole>)>,
}

impl Clustered {
    pub fn new(scan: &Scan, range_sigma_default: f64, params: &Params) -> Self {
        let beams = clusters::beams(scan, range_sigma_default);
        let split = clusters::split(&beams, scan, params);
        let clusters = split
            .clusters
            .iter()
            .map(|cluster| {
                let points = cluster.beams(&beams);
                // A closed contour surrounds the sensor, so it is no pole.
                let pole = (!cluster.closed)
                    .then(|| poles::fit(&points, params))
                    .flatten();
                (points, cluster.closed, pole)
            })
            .collect();
        Clustered {
            stamp_ns: scan.stamp_ns,
            params: params.clone(),
            beams,
            jump_edges: split.jump_edges,
            clusters,
        }
    }

    /// The scan's valid beams in beam order.
    pub fn beams(&self) -> &[Beam] {
        &self.beams
    }

    /// All the features at the extractor's own d_line.
    pub fn features(&self) -> Features {
        let mut out = Features {
            stamp_ns: self.stamp_ns,
            station: 0,
            jump_edges: self.jump_edges.clone(),
            lines: Vec::new(),
            corners: Vec::new(),
            poles: Vec::new(),
        };
        for (points, closed, pole) in &self.clusters {
            if let Some(pole) = pole {
                out.poles.push(pole.clone());
                continue;
            }
            let first = out.lines.len();
            out.lines
                .extend(lines::extract(points, *closed, &self.params));
            out.corners
                .extend(corners::between(&out.lines, first, *closed, &self.params));
        }
        out
    }

    /// Only the line segments, split at `d_line` instead of the extractor's own.
    pub fn lines(&self, d_line: f64) -> Vec<LineSegment> {
        let params = Params {
            d_line,
            ..self.params.clone()
        };
        self.clusters
            .iter()
            .filter(|(_, _, pole)| pole.is_none())
            .flat_map(|(points, closed, _)| lines::extract(points, *closed, &params))
            .collect()
    }
}

/// What [`extract_stations`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// One record per station with a scan, in station order.
    pub features: Vec<Features>,
    /// Ids of the stations without a scan (nothing to extract from).
    pub skipped: Vec<u32>,
}

/// Extracts the features of every station's scan, in parallel; the output is in the
/// stations' order, stamped with the station's id and start.
pub fn extract_stations(
    stations: &[Station],
    range_sigma_default: f64,
    params: &Params,
) -> Outcome {
    let found: Vec<Option<Features>> = stations
        .par_iter()
        .map(|s| {
            s.scan.as_ref().map(|scan| Features {
                station: s.id,
                stamp_ns: s.start_ns,
                ..extract(scan, range_sigma_default, params)
            })
        })
        .collect();
    let skipped = stations
        .iter()
        .zip(&found)
        .filter(|(_, f)| f.is_none())
        .map(|(s, _)| s.id)
        .collect();
    Outcome {
        features: found.into_iter().flatten().collect(),
        skipped,
    }
}
