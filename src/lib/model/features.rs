//! Geometric features of one station's scan, in the sensor frame.

use serde::{Deserialize, Serialize};

/// A point in the sensor frame, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Xy {
    pub x: f64,
    pub y: f64,
}

/// The end of a cluster on the near side of a range jump.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JumpEdge {
    pub position: Xy,
    /// Beam index of the edge point.
    pub beam: u32,
    /// Whether the occluded background lies after (`true`) or before the edge in beam order.
    pub background_after: bool,
}

/// A straight segment in Hessian normal form `x cos α + y sin α = r`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LineSegment {
    /// Normal direction, rad.
    pub alpha: f64,
    /// Distance from the sensor, m (≥ 0).
    pub r: f64,
    /// Covariance of (α, r), row-major 2×2: rad², rad·m, m².
    pub covariance: [f64; 4],
    /// Σ dᵢ²/σᵢ² of the fitted points about the line (d normal to it, σ the range σ times
    /// the cosine of the beam's incidence): χ² with `points − 2` degrees of freedom when
    /// the surface is straight and the range σ honest, far more over a row of radiator
    /// columns or a curved face. Absent in files written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub misfit: Option<f64>,
    /// End points, projected onto the line.
    pub start: Xy,
    pub end: Xy,
    /// Number of scan points the line is fitted to (the outermost point of a cluster's
    /// end segment is left out of the fit: a mixed-pixel candidate).
    pub points: u32,
    /// Beams of the run's first and last point, in scan order; on a full-turn scan a
    /// segment may wrap past the last beam (then `first_beam > last_beam`).
    pub first_beam: u32,
    pub last_beam: u32,
}

impl LineSegment {
    /// Length between the projected end points, m.
    pub fn length(&self) -> f64 {
        (self.end.x - self.start.x).hypot(self.end.y - self.start.y)
    }
}

/// Where two consecutive segments meet at an angle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Corner {
    pub position: Xy,
    /// Covariance of the position, row-major 2×2, m².
    pub covariance: [f64; 4],
    /// Direction of the segment before and after the corner (in beam order), rad.
    pub direction_prev: f64,
    pub direction_next: f64,
    /// Indices into the station's `lines`.
    pub line_prev: u32,
    pub line_next: u32,
}

/// A small round object (pole, tree, column) fitted as a circle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pole {
    pub center: Xy,
    pub radius: f64,
    /// Covariance of the centre, row-major 2×2, m².
    pub covariance: [f64; 4],
    pub points: u32,
}

/// The features of station `id` among `all` (`features` writes one record a station): the
/// one join of stations and their features.
pub fn of_station(all: &[Features], id: u32) -> Option<&Features> {
    all.iter().find(|f| f.station == id)
}

/// All features of one station (`stopgo.Features` on `/features`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Features {
    #[serde(rename = "timestamp", with = "crate::model::time")]
    pub stamp_ns: u64,
    pub station: u32,
    pub jump_edges: Vec<JumpEdge>,
    pub lines: Vec<LineSegment>,
    pub corners: Vec<Corner>,
    pub poles: Vec<Pole>,
}

impl Xy {
    fn scaled(self, k: f64) -> Xy {
        Xy {
            x: k * self.x,
            y: k * self.y,
        }
    }
}

/// A 2×2 covariance (row-major) of quantities scaled by `a` and `b`.
fn scaled_covariance(c: &[f64; 4], a: f64, b: f64) -> [f64; 4] {
    [c[0] * a * a, c[1] * a * b, c[2] * a * b, c[3] * b * b]
}

impl Features {
    /// The features with every length multiplied by `k` (ground to grid: a projection
    /// scales the station's neighbourhood uniformly), angles unchanged.
    pub fn scaled(&self, k: f64) -> Features {
        Features {
            stamp_ns: self.stamp_ns,
            station: self.station,
            jump_edges: self
                .jump_edges
                .iter()
                .map(|e| JumpEdge {
                    position: e.position.scaled(k),
                    ..e.clone()
                })
                .collect(),
            lines: self
                .lines
                .iter()
                .map(|l| LineSegment {
                    r: k * l.r,
                    covariance: scaled_covariance(&l.covariance, 1.0, k),
                    start: l.start.scaled(k),
                    end: l.end.scaled(k),
                    ..l.clone()
                })
                .collect(),
            corners: self
                .corners
                .iter()
                .map(|c| Corner {
                    position: c.position.scaled(k),
                    covariance: scaled_covariance(&c.covariance, k, k),
                    ..c.clone()
                })
                .collect(),
            poles: self
                .poles
                .iter()
                .map(|p| Pole {
                    center: p.center.scaled(k),
                    radius: k * p.radius,
                    covariance: scaled_covariance(&p.covariance, k, k),
                    ..p.clone()
                })
                .collect(),
        }
    }
}
