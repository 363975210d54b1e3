//! The accuracy check of a placed survey against something trusted: total-station control
//! points (seed 001 §6), a GNSS perimeter (seed 000 §3.5) or a reference trajectory.
//!
//! Every difference is plan − truth, in the truth's frame. A plan in a local frame is first
//! brought into the truth's frame by a rigid (Helmert, scale 1) datum transformation
//! estimated from the matched points themselves; its three parameters are then counted in
//! the redundancy of s0.
//!
//! Matching. Every station contributes its own estimate of each wall and corner, so a
//! physical corner has many placed candidates. Picking the nearest candidate would bias
//! |d| low (the minimum of many noisy distances), so among the candidates within the
//! radius the best-determined one is taken: a corner the one with the smallest covariance
//! trace, a wall the segment fitted with the most points. Perimeter vertices, whose
//! deviation is by definition the distance to the plan, take the nearest segment point.

pub mod control;
pub mod datum;
pub mod perimeter;
pub mod poses;
pub mod relations;

pub use control::control;
pub use perimeter::{Outline, PerimeterOutcome, perimeter};
pub use poses::{PoseError, PosesOutcome, TruthPose, poses};

use crate::model::placed::{Placed, PlacedCorner, PlacedSegment};
use crate::model::{ControlPoint, Features, Pose2, pose2};
use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// How the plan is brought into the truth's frame.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Align {
    /// Helmert when the plan is in a local frame, none when it has a CRS.
    Auto,
    /// Estimate a rigid transformation plan → truth from the matched points.
    Helmert,
    /// Plan and truth are in one frame.
    None,
}

/// Parameters of the comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Params {
    pub align: Align,
    /// Largest distance between a control point and its plan counterpart, m.
    pub match_radius: f64,
    /// Largest distance between a perimeter vertex and the plan, m.
    pub perimeter_radius: f64,
    /// Tolerance on distances between point pairs in the coarse alignment, m.
    pub coarse_tolerance: f64,
    /// Placed corners closer than this are one corner in the coarse alignment, m.
    pub cluster_radius: f64,
    /// Standard deviation along a wall given to a wall point in the datum fit, m (a wall
    /// point fixes only the perpendicular direction).
    pub along_wall_sigma: f64,
    /// Floor on a control point's standard deviation in the datum fit, m.
    pub sigma_floor: f64,
    /// Rematch-and-refit rounds of the datum transformation.
    pub iterations: usize,
    /// Width of a histogram bin of |d|, m.
    pub histogram_bin: f64,
    /// Tolerance of the Hausdorff distance (the old sample spacing along the edges), m.
    pub hausdorff_step: f64,
    /// Two truth and plan poses are one station when their times differ by less, s
    /// (used when the station names do not match).
    pub time_tolerance: f64,
    /// Confidence of the mean-offset test.
    pub confidence: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            align: Align::Auto,
            match_radius: 0.10,
            perimeter_radius: 1.0,
            coarse_tolerance: 0.03,
            cluster_radius: 0.05,
            along_wall_sigma: 1.0,
            sigma_floor: 0.001,
            iterations: 8,
            histogram_bin: 0.001,
            hausdorff_step: 0.05,
            time_tolerance: 0.5,
            confidence: 0.95,
        }
    }
}

/// The placed features of a survey in its final frame.
pub struct Plan<'a> {
    pub segments: &'a [PlacedSegment],
    pub corners: &'a [PlacedCorner],
    /// Where each station stood (id, position), to tell what it could see.
    pub stations: &'a [(u32, Point2<f64>)],
    /// Whether the plan is in a local frame (no CRS).
    pub local: bool,
}

/// A survey's placed features, owned: what a [`Plan`] looks at.
pub struct PlacedPlan {
    pub segments: Vec<PlacedSegment>,
    pub corners: Vec<PlacedCorner>,
    pub stations: Vec<(u32, Point2<f64>)>,
    pub local: bool,
}

impl PlacedPlan {
    /// The features of `placed`'s stations carried into its final frame.
    pub fn new(placed: &Placed, features: &[Features]) -> Self {
        PlacedPlan {
            segments: placed.segments(features),
            corners: placed.corners(features),
            stations: placed
                .poses
                .iter()
                .map(|p| (p.station, Point2::new(p.x, p.y)))
                .collect(),
            local: placed.crs.is_none(),
        }
    }

    pub fn plan(&self) -> Plan<'_> {
        Plan {
            segments: &self.segments,
            corners: &self.corners,
            stations: &self.stations,
            local: self.local,
        }
    }
}

/// A truth point no plan feature of its kind matched, and why: how far the nearest one is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unmatched {
    pub id: String,
    pub kind: Kind,
    /// Distance from the point (under the datum) to the nearest plan feature of its kind:
    /// a corner, a wall piece, any segment for a vertex; none when the plan has none.
    pub nearest_m: Option<f64>,
    /// A wall point whose nearest wall piece ends short of it: no piece reaches it, however
    /// close the end (a wall the plan lacks there, as behind a radiator).
    #[serde(default)]
    pub beyond_piece_end: bool,
    /// The match radius.
    pub radius_m: f64,
}

impl Unmatched {
    /// Why, in words: "nearest plan corner 253 mm away, radius 100 mm".
    pub fn reason(&self) -> String {
        let feature = match self.kind {
            Kind::Corner => "corner",
            Kind::Wall => "wall",
            Kind::Vertex => "segment",
        };
        match self.nearest_m {
            Some(d) if self.beyond_piece_end => format!(
                "no plan wall piece reaches it, the nearest ends {:.0} mm away",
                d * 1e3
            ),
            Some(d) => format!(
                "nearest plan {feature} {:.0} mm away, radius {:.0} mm",
                d * 1e3,
                self.radius_m * 1e3
            ),
            None => format!("no plan {feature}"),
        }
    }
}

/// What a truth point is matched to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// A placed corner; both coordinates are compared.
    Corner,
    /// A placed wall segment; the perpendicular distance is compared.
    Wall,
    /// The nearest point of any placed segment (perimeter vertices).
    Vertex,
}

impl Kind {
    /// The kind a control point's code asks for: `wall` (any case) or a corner.
    pub fn of_code(code: &str) -> Kind {
        if code.to_ascii_lowercase().contains("wall") {
            Kind::Wall
        } else {
            Kind::Corner
        }
    }

    /// Coordinate differences one point of this kind contributes.
    fn dims(self) -> usize {
        match self {
            Kind::Wall => 1,
            _ => 2,
        }
    }
}

/// A truth point to match.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    pub id: String,
    pub kind: Kind,
    pub position: Point2<f64>,
    /// Standard deviations of x and y, m (0 when unknown).
    pub sigma: [f64; 2],
}

impl Target {
    pub fn from_control(c: &ControlPoint) -> Self {
        Target {
            id: c.id.clone(),
            kind: Kind::of_code(&c.code),
            position: Point2::new(c.x, c.y),
            sigma: [c.sigma_x, c.sigma_y],
        }
    }
}

/// One matched point: plan − truth in the truth's frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Difference {
    pub id: String,
    pub kind: Kind,
    pub x: f64,
    pub y: f64,
    /// The plan point matched, in the truth's frame, m.
    pub plan_x: f64,
    pub plan_y: f64,
    pub dx: f64,
    pub dy: f64,
    /// |d| for a corner or vertex; the signed perpendicular distance for a wall, m.
    pub d: f64,
    /// The station whose feature was matched.
    pub station: u32,
}

/// The rigid datum transformation plan → truth, with its own fit statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Datum {
    pub tx_m: f64,
    pub ty_m: f64,
    pub rotation_deg: f64,
    /// Standard deviations of tx, ty (m) and the rotation (deg), a priori.
    pub sigma: [f64; 3],
    /// √(χ²/dof) of the weighted fit; `None` without redundancy.
    pub s0: Option<f64>,
    pub dof: usize,
    /// Pairs used in the last fit.
    pub pairs: usize,
}

impl Datum {
    /// The transformation as a pose (plan → truth).
    pub fn pose(&self) -> Pose2 {
        pose2(self.tx_m, self.ty_m, self.rotation_deg.to_radians())
    }
}

/// A least-squares common offset of all differences with its χ² significance test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OffsetTest {
    pub dx_m: f64,
    pub dy_m: f64,
    /// Standard deviations of dx, dy from s0, m.
    pub sigma_dx_m: f64,
    pub sigma_dy_m: f64,
    /// oᵀ N o / s0², approximately χ²(2) when there is no offset.
    pub statistic: f64,
    pub critical: f64,
    pub significant: bool,
}

/// Statistics of the control-point differences.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlStats {
    pub n: usize,
    pub corners: usize,
    pub walls: usize,
    /// Coordinate differences minus datum parameters.
    pub dof: usize,
    /// Seed 001's s0: the standard deviation of one coordinate difference,
    /// √(Σ r² / (m − u)), r the dx and dy of corners and the perpendicular d of walls,
    /// m their number, u = 3 with a Helmert datum, 0 without, m.
    pub s0_m: Option<f64>,
    /// √(mean d²) over every matched point (radial for corners, perpendicular for walls), m.
    pub rmse_m: f64,
    /// RMSE of dx, dy and radial over the corners (the points with both coordinates), m.
    pub rmse_x_m: Option<f64>,
    pub rmse_y_m: Option<f64>,
    pub rmse_r_m: Option<f64>,
    pub max_m: f64,
    pub max_id: String,
    /// NSSDA / ASPRS 2014 circular errors over the corners, m.
    pub ce90_m: Option<f64>,
    pub ce95_m: Option<f64>,
    /// Whether min/max of RMSE x, y is ≥ 0.6, where the NSSDA approximation holds.
    pub ce_valid: bool,
    pub offset: Option<OffsetTest>,
}

/// Counts of |d| per bin: bin k covers [k·width, (k+1)·width).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    pub width_m: f64,
    pub counts: Vec<u32>,
}

/// The comparison with control points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlOutcome {
    /// The matched points the statistics are over.
    pub differences: Vec<Difference>,
    pub unmatched: Vec<Unmatched>,
    /// Matched points beyond 3 robust standard deviations (1.4826 · median |d|) and the
    /// tolerance where the plan shows a feature in front of the station's view of them, or
    /// none: blunders, left out of the statistics but not of the verdict.
    pub outliers: Vec<Difference>,
    /// Matched points beyond that limit that lie behind the feature they were matched to,
    /// as its station saw it: their own feature is hidden (the wall behind a radiator)
    /// and not in the plan. Left out of the statistics; they make the check incomplete.
    pub not_in_plan: Vec<Difference>,
    pub datum: Option<Datum>,
    pub stats: ControlStats,
    pub histogram: Histogram,
    /// The NSSDA / ASPRS 2014 horizontal accuracy statement, or why it cannot be made.
    pub statement: AccuracyStatement,
}

/// Check points NSSDA asks for before it states an accuracy.
pub const NSSDA_MIN_POINTS: usize = 20;
/// Share of them each quadrant of their extent must hold to count as well distributed.
pub const NSSDA_MIN_QUADRANT_SHARE: f64 = 0.2;

/// "Tested … m horizontal accuracy at 95 % confidence level", when the check points allow.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AccuracyStatement {
    Tested { ce95_m: f64, points: usize },
    NotStated { reason: String },
}

fn histogram(values: impl Iterator<Item = f64>, width: f64) -> Histogram {
    let mut counts: Vec<u32> = Vec::new();
    for v in values {
        let k = (v.abs() / width).floor() as usize;
        if counts.len() <= k {
            counts.resize(k + 1, 0);
        }
        counts[k] += 1;
    }
    Histogram {
        width_m: width,
        counts,
    }
}

/// Root mean square; `None` of nothing.
pub fn rms(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    (n > 0).then(|| (s / n as f64).sqrt())
}

/// A room and its control points, known exactly, for the comparisons' tests.
#[cfg(test)]
pub(super) mod fixtures {
    use super::{Kind, Target};
    use crate::model::Pose2;
    use crate::model::placed::{PlacedCorner, PlacedSegment};
    use nalgebra::{Matrix2, Point2};

    /// A 6 × 4 m room: four walls and four corners, as placed by `t`.
    pub(super) fn room(t: &Pose2) -> (Vec<PlacedSegment>, Vec<PlacedCorner>) {
        let c =
            [(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (0.0, 4.0)].map(|(x, y)| t * Point2::new(x, y));
        let segments = (0..4)
            .map(|k| PlacedSegment {
                station: 0,
                start: c[k],
                end: c[(k + 1) % 4],
                line: k,
                points: 100,
            })
            .collect();
        let corners = c
            .iter()
            .map(|p| PlacedCorner {
                station: 0,
                position: *p,
                covariance: Matrix2::identity() * 1e-6,
            })
            .collect();
        (segments, corners)
    }

    pub(super) fn targets() -> Vec<Target> {
        let mut t: Vec<Target> = [(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (0.0, 4.0)]
            .iter()
            .enumerate()
            .map(|(k, (x, y))| Target {
                id: format!("C{k}"),
                kind: Kind::Corner,
                position: Point2::new(*x, *y),
                sigma: [0.002; 2],
            })
            .collect();
        for (k, (x, y)) in [(3.0, 0.0), (6.0, 2.0), (3.0, 4.0), (0.0, 2.0)]
            .iter()
            .enumerate()
        {
            t.push(Target {
                id: format!("W{k}"),
                kind: Kind::Wall,
                position: Point2::new(*x, *y),
                sigma: [0.002; 2],
            });
        }
        t
    }
}
