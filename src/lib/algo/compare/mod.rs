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

pub mod relations;

use super::georef::helmert;
use crate::algo::adjust::stats::chi2_quantile;
use crate::error::{Error, Result};
use crate::model::placed::{Placed, PlacedCorner, PlacedSegment};
use crate::model::{ControlPoint, Features, Pose2, PoseRecord, pose2, wrap_angle, xyt};
use nalgebra::{Matrix2, Point2, Vector2};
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
    pub unmatched: Vec<String>,
    /// Matched points beyond 3 robust standard deviations (1.4826 · median |d|) where the
    /// plan shows a feature in front of the station's view of them, or none: blunders,
    /// left out of the statistics but not of the verdict.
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

/// The statement over the corners used (the points with both coordinates): at least
/// [`NSSDA_MIN_POINTS`], each quadrant of their extent holding at least
/// [`NSSDA_MIN_QUADRANT_SHARE`] of them, and RMSE x and y balanced enough for the CE95
/// approximation.
fn accuracy_statement(differences: &[Difference], stats: &ControlStats) -> AccuracyStatement {
    let corners: Vec<&Difference> = differences
        .iter()
        .filter(|d| d.kind == Kind::Corner)
        .collect();
    let not = |reason: String| AccuracyStatement::NotStated { reason };
    if corners.len() < NSSDA_MIN_POINTS {
        return not(format!(
            "{} check points with both coordinates were used; NSSDA asks for at least {NSSDA_MIN_POINTS}",
            corners.len()
        ));
    }
    let (lo, hi) = corners.iter().fold(
        ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
        |(lo, hi), d| {
            (
                [lo[0].min(d.x), lo[1].min(d.y)],
                [hi[0].max(d.x), hi[1].max(d.y)],
            )
        },
    );
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let mut quadrants = [0usize; 4];
    for d in &corners {
        quadrants[usize::from(d.x >= centre[0]) + 2 * usize::from(d.y >= centre[1])] += 1;
    }
    let least = *quadrants.iter().min().unwrap_or(&0);
    if (least as f64) < NSSDA_MIN_QUADRANT_SHARE * corners.len() as f64 {
        return not(format!(
            "the {} check points are not well distributed: a quadrant of their extent holds {least}, fewer than {:.0} %",
            corners.len(),
            100.0 * NSSDA_MIN_QUADRANT_SHARE
        ));
    }
    match (stats.ce95_m, stats.ce_valid) {
        (Some(ce95_m), true) => AccuracyStatement::Tested {
            ce95_m,
            points: corners.len(),
        },
        _ => not("RMSE x and y differ too much for NSSDA's circular approximation".into()),
    }
}

/// The comparison with a perimeter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerimeterOutcome {
    pub differences: Vec<Difference>,
    pub unmatched: Vec<String>,
    pub datum: Option<Datum>,
    /// Mean and max distance of a vertex to the plan, m.
    pub mean_m: f64,
    pub max_m: f64,
    /// Directed Hausdorff distance perimeter → plan: the largest distance from a point of
    /// the perimeter's edges to the plan (to within `hausdorff_step`), m.
    pub hausdorff_m: f64,
    /// Area of each closed perimeter and of the polygon of its vertices' plan points, m².
    pub area_m2: f64,
    pub plan_area_m2: f64,
    /// plan − perimeter, m².
    pub area_difference_m2: f64,
    /// Seed 000's "average positioning deviation in percent" (Fig. 17), which the seed
    /// leaves undefined; here 100 × mean vertex deviation / mean edge length.
    pub percent: f64,
    pub histogram: Histogram,
}

pub use crate::model::TruthPose;

/// One station's pose error (plan − truth after the datum).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseError {
    pub station: String,
    pub x: f64,
    pub y: f64,
    pub dx: f64,
    pub dy: f64,
    pub dheading_deg: f64,
}

/// The comparison with a reference trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosesOutcome {
    pub errors: Vec<PoseError>,
    pub unmatched: Vec<String>,
    pub datum: Option<Datum>,
    /// Absolute trajectory error: √(mean |Δp|²), m.
    pub ate_rmse_m: f64,
    pub ate_max_m: f64,
    pub heading_rmse_deg: f64,
    /// Relative pose error between consecutive stations: RMSE of the translation (m) and
    /// rotation (deg) of (T_iᵀ T_i+1)_plan against the truth's.
    pub rpe_rmse_m: Option<f64>,
    pub rpe_heading_rmse_deg: Option<f64>,
}

/// A candidate match in the plan's frame: plan point, unit normal (walls), station.
struct Hit {
    point: Point2<f64>,
    normal: Option<Vector2<f64>>,
    station: u32,
    covariance: Matrix2<f64>,
}

fn foot(s: &PlacedSegment, p: &Point2<f64>) -> Option<(Point2<f64>, f64)> {
    let v = s.end - s.start;
    let l2 = v.norm_squared();
    if l2 == 0.0 {
        return None;
    }
    let t = (p - s.start).dot(&v) / l2;
    let f = s.start + v * t.clamp(0.0, 1.0);
    Some((f, t))
}

/// The plan counterpart of a point given in the plan's frame.
fn find(kind: Kind, p: &Point2<f64>, plan: &Plan, radius: f64) -> Option<Hit> {
    match kind {
        Kind::Corner => plan
            .corners
            .iter()
            .filter(|c| (c.position - p).norm() <= radius)
            .min_by(|a, b| a.covariance.trace().total_cmp(&b.covariance.trace()))
            .map(|c| Hit {
                point: c.position,
                normal: None,
                station: c.station,
                covariance: c.covariance,
            }),
        Kind::Wall => plan
            .segments
            .iter()
            .filter_map(|s| {
                let (f, t) = foot(s, p)?;
                ((0.0..=1.0).contains(&t) && (f - p).norm() <= radius).then_some((s, f))
            })
            .max_by_key(|(s, _)| s.points)
            .map(|(s, f)| {
                let v = (s.end - s.start).normalize();
                Hit {
                    point: f,
                    normal: Some(Vector2::new(-v.y, v.x)),
                    station: s.station,
                    covariance: Matrix2::zeros(),
                }
            }),
        Kind::Vertex => nearest_on_segments(plan.segments, p)
            .filter(|(_, f)| (f - p).norm() <= radius)
            .map(|(s, f)| Hit {
                point: f,
                normal: None,
                station: s.station,
                covariance: Matrix2::zeros(),
            }),
    }
}

fn nearest_on_segments<'a>(
    segments: &'a [PlacedSegment],
    p: &Point2<f64>,
) -> Option<(&'a PlacedSegment, Point2<f64>)> {
    segments
        .iter()
        .filter_map(|s| foot(s, p).map(|(f, _)| (s, f)))
        .min_by(|a, b| (a.1 - p).norm().total_cmp(&(b.1 - p).norm()))
}

/// Matches every target under the datum `t` (plan → truth): differences and unmatched ids.
fn match_all(
    targets: &[Target],
    plan: &Plan,
    t: &Pose2,
    radius: f64,
) -> (Vec<(usize, Hit)>, Vec<String>) {
    let inv = t.inverse();
    let mut hits = Vec::new();
    let mut unmatched = Vec::new();
    for (i, target) in targets.iter().enumerate() {
        match find(target.kind, &(inv * target.position), plan, radius) {
            Some(h) => hits.push((i, h)),
            None => unmatched.push(target.id.clone()),
        }
    }
    (hits, unmatched)
}

fn difference(target: &Target, hit: &Hit, t: &Pose2) -> Difference {
    let p = t * hit.point;
    let raw = p - target.position;
    let (dx, dy, d) = match hit.normal {
        Some(n) => {
            let n = t.rotation * n;
            let d = raw.dot(&n);
            (d * n.x, d * n.y, d)
        }
        None => (raw.x, raw.y, raw.norm()),
    };
    Difference {
        id: target.id.clone(),
        kind: target.kind,
        x: target.position.x,
        y: target.position.y,
        plan_x: p.x,
        plan_y: p.y,
        dx,
        dy,
        d,
        station: hit.station,
    }
}

/// Corner clusters: placed corners within `radius` of a cluster's first corner merged.
fn clusters(corners: &[PlacedCorner], radius: f64) -> Vec<Point2<f64>> {
    let mut out: Vec<(Point2<f64>, Vector2<f64>, f64)> = Vec::new();
    for c in corners {
        match out
            .iter_mut()
            .find(|(first, _, _)| (first - c.position).norm() <= radius)
        {
            Some((_, sum, n)) => {
                *sum += c.position.coords;
                *n += 1.0;
            }
            None => out.push((c.position, c.position.coords, 1.0)),
        }
    }
    out.into_iter()
        .map(|(_, s, n)| Point2::from(s / n))
        .collect()
}

/// The rigid transform taking a → a2 onto b → b2 (a pair of point pairs).
fn from_two(a: Point2<f64>, a2: Point2<f64>, b: Point2<f64>, b2: Point2<f64>) -> Pose2 {
    let (va, vb) = (a2 - a, b2 - b);
    let theta = vb.y.atan2(vb.x) - va.y.atan2(va.x);
    let r = nalgebra::Rotation2::new(theta);
    let tr = b.coords - r * a.coords;
    pose2(tr.x, tr.y, theta)
}

/// A first datum by voting: every pair of truth corners against every pair of corner
/// clusters of the same length gives a transform; the one that brings most truth corners
/// within the radius of a cluster wins (ties: smallest summed distance).
fn coarse(targets: &[Target], plan: &Plan, params: &Params) -> Option<Pose2> {
    let truth: Vec<Point2<f64>> = targets
        .iter()
        .filter(|t| t.kind != Kind::Wall)
        .map(|t| t.position)
        .collect();
    let placed = clusters(plan.corners, params.cluster_radius);
    let score = |t: &Pose2| {
        let inv = t.inverse();
        let mut n = 0usize;
        let mut sum = 0.0;
        for p in &truth {
            let q = inv * p;
            if let Some(d) = placed
                .iter()
                .map(|c| (c - q).norm())
                .min_by(f64::total_cmp)
                .filter(|d| *d <= params.match_radius)
            {
                n += 1;
                sum += d;
            }
        }
        (n, sum)
    };
    let mut best: Option<(usize, f64, Pose2)> = None;
    for i in 0..truth.len() {
        for j in i + 1..truth.len() {
            let lt = (truth[j] - truth[i]).norm();
            for k in 0..placed.len() {
                for l in 0..placed.len() {
                    if k == l
                        || ((placed[l] - placed[k]).norm() - lt).abs() > params.coarse_tolerance
                    {
                        continue;
                    }
                    let t = from_two(placed[k], placed[l], truth[i], truth[j]);
                    let (n, sum) = score(&t);
                    if best
                        .as_ref()
                        .is_none_or(|(bn, bs, _)| n > *bn || (n == *bn && sum < *bs))
                    {
                        best = Some((n, sum, t));
                    }
                }
            }
        }
    }
    best.filter(|(n, _, _)| *n >= 2).map(|(_, _, t)| t)
}

/// The matches whose |d| is within 3 robust standard deviations (1.4826 · median |d|):
/// a feature in front of the true wall (a radiator, a cupboard) must not pull the datum.
fn robust(targets: &[Target], hits: Vec<(usize, Hit)>, t: &Pose2) -> Vec<(usize, Hit)> {
    let d: Vec<f64> = hits
        .iter()
        .map(|(i, h)| difference(&targets[*i], h, t).d.abs())
        .collect();
    let limit = robust_limit(&d);
    hits.into_iter()
        .zip(d)
        .filter(|(_, d)| *d <= limit)
        .map(|(h, _)| h)
        .collect()
}

/// 3 · 1.4826 · median of the |d| (∞ without any).
fn robust_limit(d: &[f64]) -> f64 {
    let mut sorted = d.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted
        .get(sorted.len() / 2)
        .map_or(f64::INFINITY, |m| 3.0 * 1.4826 * m)
}

/// The weighted rigid fit of matched pairs (plan → truth).
fn fit_datum(
    targets: &[Target],
    hits: &[(usize, Hit)],
    t: &Pose2,
    params: &Params,
) -> Option<Datum> {
    let pairs: Vec<helmert::Pair> = hits
        .iter()
        .map(|(i, h)| {
            let target = &targets[*i];
            let sx = target.sigma[0].max(params.sigma_floor);
            let sy = target.sigma[1].max(params.sigma_floor);
            let covariance = match h.normal {
                Some(n) => {
                    // The wall's direction in the truth frame; along it the point is free.
                    let n = t.rotation * n;
                    let a = Vector2::new(-n.y, n.x);
                    let s2 = 0.5 * (sx * sx + sy * sy);
                    n * n.transpose() * s2 + a * a.transpose() * params.along_wall_sigma.powi(2)
                }
                None => {
                    let r = t.rotation.to_rotation_matrix().into_inner();
                    Matrix2::new(sx * sx, 0.0, 0.0, sy * sy) + r * h.covariance * r.transpose()
                }
            };
            // For a wall, the truth point's foot on the placed wall is the plan point.
            helmert::Pair {
                local: h.point.coords,
                grid: target.position.coords,
                covariance,
            }
        })
        .collect();
    let fit = helmert::fit(&pairs, Some(1.0))?;
    let c = |k: usize| {
        fit.covariance
            .get(4 * k)
            .copied()
            .unwrap_or(0.0)
            .max(0.0)
            .sqrt()
    };
    Some(Datum {
        tx_m: fit.tx,
        ty_m: fit.ty,
        rotation_deg: fit.rotation.to_degrees(),
        sigma: [c(0), c(1), c(2).to_degrees()],
        s0: fit.s0,
        dof: fit.dof,
        pairs: pairs.len(),
    })
}

/// Matches `targets` to the plan, aligning it first when asked: (differences, unmatched,
/// datum).
fn align_and_match(
    targets: &[Target],
    plan: &Plan,
    params: &Params,
    radius: f64,
) -> Result<(Vec<Difference>, Vec<String>, Option<Datum>)> {
    let helmert = match params.align {
        Align::Auto => plan.local,
        Align::Helmert => true,
        Align::None => false,
    };
    let mut t = Pose2::identity();
    let mut datum = None;
    if helmert {
        t = coarse(targets, plan, params).ok_or_else(|| {
            Error::data(
                "compare",
                "no datum found: fewer than two truth corners or vertices match \
                 placed corners in any position; check that truth and plan show the same \
                 place, or give --align none",
            )
        })?;
        for _ in 0..params.iterations {
            let (hits, _) = match_all(targets, plan, &t, radius);
            let hits = robust(targets, hits, &t);
            let Some(d) = fit_datum(targets, &hits, &t, params) else {
                break;
            };
            let next = d.pose();
            let change = (next.translation.vector - t.translation.vector).norm()
                + (next.rotation.angle() - t.rotation.angle()).abs();
            t = next;
            datum = Some(d);
            if change < 1e-10 {
                break;
            }
        }
        if datum.is_none() {
            return Err(Error::data(
                "compare",
                "too few matched points to estimate the datum (3 coordinates needed)",
            ));
        }
    }
    let (hits, unmatched) = match_all(targets, plan, &t, radius);
    let differences = hits
        .iter()
        .map(|(i, h)| difference(&targets[*i], h, &t))
        .collect();
    Ok((differences, unmatched, datum))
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

/// The least-squares common offset: corners observe (dx, dy), walls n·o.
fn offset_test(diffs: &[Difference], s0: f64, confidence: f64) -> Option<OffsetTest> {
    let mut n = Matrix2::zeros();
    let mut rhs = Vector2::zeros();
    for d in diffs {
        if d.kind == Kind::Wall {
            if d.d == 0.0 {
                // A zero distance has no direction: the wall's normal is lost; the point
                // adds nothing to the offset.
                continue;
            }
            let nv = Vector2::new(d.dx, d.dy) / d.d;
            n += nv * nv.transpose();
            rhs += nv * d.d;
        } else {
            n += Matrix2::identity();
            rhs += Vector2::new(d.dx, d.dy);
        }
    }
    let inv = n.try_inverse()?;
    let o = inv * rhs;
    let statistic = if s0 > 0.0 {
        o.dot(&(n * o)) / (s0 * s0)
    } else {
        0.0
    };
    let critical = chi2_quantile(confidence, 2.0);
    Some(OffsetTest {
        dx_m: o.x,
        dy_m: o.y,
        sigma_dx_m: s0 * inv[(0, 0)].sqrt(),
        sigma_dy_m: s0 * inv[(1, 1)].sqrt(),
        statistic,
        critical,
        significant: statistic > critical,
    })
}

fn control_stats(diffs: &[Difference], datum: bool, confidence: f64) -> ControlStats {
    let m: usize = diffs.iter().map(|d| d.kind.dims()).sum();
    let u = if datum { 3 } else { 0 };
    let dof = m.saturating_sub(u);
    let ss: f64 = diffs
        .iter()
        .map(|d| match d.kind {
            Kind::Wall => d.d * d.d,
            _ => d.dx * d.dx + d.dy * d.dy,
        })
        .sum();
    let s0 = (dof > 0).then(|| (ss / dof as f64).sqrt());
    let corners: Vec<&Difference> = diffs.iter().filter(|d| d.kind != Kind::Wall).collect();
    let rx = rms(corners.iter().map(|d| d.dx));
    let ry = rms(corners.iter().map(|d| d.dy));
    let rr = rx.zip(ry).map(|(x, y)| x.hypot(y));
    // NSSDA (FGDC-STD-007.3-1998) as restated by ASPRS 2014 (Positional Accuracy Standards
    // for Digital Geospatial Data, Annex D): with RMSE_x ≈ RMSE_y,
    // CE95 = 2.4477 · ½(RMSE_x + RMSE_y) and CE90 = 2.1460 · ½(RMSE_x + RMSE_y), valid for
    // min/max(RMSE_x, RMSE_y) ≥ 0.6.
    let half = rx.zip(ry).map(|(x, y)| 0.5 * (x + y));
    let ce_valid = rx
        .zip(ry)
        .is_some_and(|(x, y)| x.max(y) > 0.0 && x.min(y) / x.max(y) >= 0.6);
    let (max_m, max_id) = diffs
        .iter()
        .map(|d| (d.d.abs(), d.id.clone()))
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or_default();
    ControlStats {
        n: diffs.len(),
        corners: corners.len(),
        walls: diffs.len() - corners.len(),
        dof,
        s0_m: s0,
        rmse_m: rms(diffs.iter().map(|d| d.d)).unwrap_or(0.0),
        rmse_x_m: rx,
        rmse_y_m: ry,
        rmse_r_m: rr,
        max_m,
        max_id,
        ce90_m: half.map(|h| 2.1460 * h),
        ce95_m: half.map(|h| 2.4477 * h),
        ce_valid,
        offset: s0.and_then(|s| offset_test(diffs, s, confidence)),
    }
}

/// Compares the plan with control points.
pub fn control(targets: &[Target], plan: &Plan, params: &Params) -> Result<ControlOutcome> {
    if targets.is_empty() {
        return Err(Error::data("compare", "no control points"));
    }
    let (all, unmatched, datum) = align_and_match(targets, plan, params, params.match_radius)?;
    let limit = robust_limit(&all.iter().map(|d| d.d.abs()).collect::<Vec<_>>());
    let (differences, beyond): (Vec<Difference>, Vec<Difference>) =
        all.into_iter().partition(|d| d.d.abs() <= limit);
    let to_truth = datum.as_ref().map_or_else(Pose2::identity, Datum::pose);
    let (not_in_plan, outliers): (Vec<Difference>, Vec<Difference>) = beyond
        .into_iter()
        .partition(|d| hidden_behind_match(d, plan, &to_truth));
    let stats = control_stats(&differences, datum.is_some(), params.confidence);
    let histogram = histogram(differences.iter().map(|d| d.d), params.histogram_bin);
    let statement = accuracy_statement(&differences, &stats);
    Ok(ControlOutcome {
        differences,
        unmatched,
        outliers,
        not_in_plan,
        datum,
        stats,
        histogram,
        statement,
    })
}

/// Whether the control point lies beyond the plan point it was matched to, as seen from
/// the station whose feature that is, by more than the plan's band of "on the wall": the
/// station saw another surface in front of the point. A few millimetres behind is the
/// same surface, and such a point is a blunder by the test or nothing.
fn hidden_behind_match(d: &Difference, plan: &Plan, to_truth: &Pose2) -> bool {
    if d.d.abs() <= crate::algo::walls::ON_WALL {
        return false;
    }
    let Some((_, station)) = plan.stations.iter().find(|(id, _)| *id == d.station) else {
        return false;
    };
    let station = to_truth * station;
    let matched = Point2::new(d.plan_x, d.plan_y);
    let point = Point2::new(d.x, d.y);
    (point - matched).dot(&(matched - station)) > 0.0
}

/// Twice the signed area (shoelace), m².
fn area(points: &[Point2<f64>]) -> f64 {
    let n = points.len();
    (0..n)
        .map(|i| {
            let (a, b) = (points[i], points[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        * 0.5
}

/// One perimeter: ordered vertices (x, y), closed or open.
#[derive(Debug, Clone, PartialEq)]
pub struct Outline {
    pub id: String,
    pub vertices: Vec<Point2<f64>>,
    pub closed: bool,
}

/// The largest `distance` along the edge a–b, to within `tolerance`.
///
/// A distance to a set is 1-Lipschitz along a line, so on a piece of length `l` whose ends
/// are at `d0` and `d1` it cannot exceed `(d0 + d1 + l) / 2`: pieces that cannot beat the
/// largest distance found by more than `tolerance` are not split. The work then grows with
/// the edge's length over the distance, not with the edge's length over the tolerance.
fn farthest_along(
    a: Point2<f64>,
    b: Point2<f64>,
    distance: &impl Fn(&Point2<f64>) -> f64,
    tolerance: f64,
) -> f64 {
    let at = |t: f64| distance(&(a + (b - a) * t));
    let length = (b - a).norm();
    let (d0, d1) = (at(0.0), at(1.0));
    let mut best = d0.max(d1);
    let mut pieces = vec![(0.0, d0, 1.0, d1)];
    while let Some((t0, d0, t1, d1)) = pieces.pop() {
        let l = (t1 - t0) * length;
        if (d0 + d1 + l) / 2.0 <= best + tolerance || l <= tolerance {
            continue;
        }
        let tm = 0.5 * (t0 + t1);
        let dm = at(tm);
        best = best.max(dm);
        pieces.push((t0, d0, tm, dm));
        pieces.push((tm, dm, t1, d1));
    }
    best
}

/// Compares the plan with perimeters.
pub fn perimeter(outlines: &[Outline], plan: &Plan, params: &Params) -> Result<PerimeterOutcome> {
    // A closed ring repeats its first vertex; compare it once.
    let rings: Vec<Vec<Point2<f64>>> = outlines
        .iter()
        .map(|o| {
            let mut v = o.vertices.clone();
            if o.closed && v.len() > 1 && v.first() == v.last() {
                v.pop();
            }
            v
        })
        .collect();
    let targets: Vec<Target> = outlines
        .iter()
        .zip(&rings)
        .flat_map(|(o, r)| {
            r.iter().enumerate().map(move |(k, p)| Target {
                id: format!("{}/{}", o.id, k + 1),
                kind: Kind::Vertex,
                position: *p,
                sigma: [0.0, 0.0],
            })
        })
        .collect();
    if targets.is_empty() {
        return Err(Error::data("compare", "the perimeter has no vertices"));
    }
    if plan.segments.is_empty() {
        return Err(Error::data("compare", "the plan has no wall segments"));
    }
    let (differences, unmatched, datum) =
        align_and_match(&targets, plan, params, params.perimeter_radius)?;
    let t = datum
        .as_ref()
        .map(Datum::pose)
        .unwrap_or_else(Pose2::identity);
    let inv = t.inverse();
    let plan_distance = |p: &Point2<f64>| {
        let q = inv * p;
        nearest_on_segments(plan.segments, &q).map_or(f64::INFINITY, |(_, f)| (f - q).norm())
    };
    let mut hausdorff: f64 = 0.0;
    let (mut edge_sum, mut edges) = (0.0, 0usize);
    let (mut a_truth, mut a_plan) = (0.0, 0.0);
    for (o, ring) in outlines.iter().zip(&rings) {
        let n = ring.len();
        let m = if o.closed { n } else { n.saturating_sub(1) };
        for i in 0..m {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            let len = (b - a).norm();
            edge_sum += len;
            edges += 1;
            hausdorff = hausdorff.max(farthest_along(a, b, &plan_distance, params.hausdorff_step));
        }
        if o.closed && n > 2 {
            // The plan's polygon: each vertex replaced by its plan point (the vertex itself
            // when unmatched, so the area difference shows only what was compared).
            let moved: Vec<Point2<f64>> = (0..n)
                .map(|k| {
                    let id = format!("{}/{}", o.id, k + 1);
                    differences
                        .iter()
                        .find(|d| d.id == id)
                        .map_or(ring[k], |d| Point2::new(d.plan_x, d.plan_y))
                })
                .collect();
            a_truth += area(ring).abs();
            a_plan += area(&moved).abs();
        }
    }
    let mean = differences.iter().map(|d| d.d).sum::<f64>() / differences.len().max(1) as f64;
    let max = differences.iter().map(|d| d.d).fold(0.0, f64::max);
    let mean_edge = edge_sum / edges.max(1) as f64;
    Ok(PerimeterOutcome {
        histogram: histogram(differences.iter().map(|d| d.d), params.histogram_bin),
        differences,
        unmatched,
        datum,
        mean_m: mean,
        max_m: max,
        hausdorff_m: hausdorff,
        area_m2: a_truth,
        plan_area_m2: a_plan,
        area_difference_m2: a_plan - a_truth,
        percent: if mean_edge > 0.0 {
            100.0 * mean / mean_edge
        } else {
            0.0
        },
    })
}

/// Whether two station names are the same station: equal, or equal but for the zero
/// padding of their number (`S01` and `S1`: the simulator pads, `ingest` does not).
fn same_station(a: &str, b: &str) -> bool {
    let split = |n: &str| {
        let digits = n.len() - n.trim_end_matches(|c: char| c.is_ascii_digit()).len();
        let (prefix, number) = n.split_at(n.len() - digits);
        (
            prefix.to_string(),
            number.trim_start_matches('0').to_string(),
        )
    };
    // A reference without names (a CARMEN log's poses) is matched by time.
    !a.is_empty() && (a == b || split(a) == split(b))
}

/// Each station paired with its reference pose (by name, else by time), and the names of
/// those that have none.
fn matched<'a>(
    truth: &'a [TruthPose],
    plan: &'a [PoseRecord],
    params: &Params,
) -> (Vec<(&'a TruthPose, &'a PoseRecord)>, Vec<String>) {
    let tol = (params.time_tolerance * 1e9) as u64;
    let mut pairs: Vec<(&TruthPose, &PoseRecord)> = Vec::new();
    let mut unmatched = Vec::new();
    for p in plan {
        let t = truth
            .iter()
            .find(|t| same_station(&t.name, &p.name))
            .or_else(|| {
                truth
                    .iter()
                    .min_by_key(|t| t.stamp_ns.abs_diff(p.stamp_ns))
                    .filter(|t| t.stamp_ns.abs_diff(p.stamp_ns) <= tol)
            });
        match t {
            Some(t) => pairs.push((t, p)),
            None => unmatched.push(p.name.clone()),
        }
    }
    (pairs, unmatched)
}

/// The rigid fit of the stations onto their reference poses, every station weighted
/// alike.
fn trajectory_datum(pairs: &[(&TruthPose, &PoseRecord)]) -> Result<Datum> {
    let hp: Vec<helmert::Pair> = pairs
        .iter()
        .map(|(t, p)| helmert::Pair {
            local: Vector2::new(p.x, p.y),
            grid: Vector2::new(t.x, t.y),
            covariance: Matrix2::identity(),
        })
        .collect();
    let fit = helmert::fit(&hp, Some(1.0)).ok_or_else(|| {
        Error::data(
            "compare",
            "too few distinct stations to align the truth poses",
        )
    })?;
    Ok(Datum {
        tx_m: fit.tx,
        ty_m: fit.ty,
        rotation_deg: fit.rotation.to_degrees(),
        sigma: [0.0; 3],
        s0: fit.s0,
        dof: fit.dof,
        pairs: hp.len(),
    })
}

/// Compares the plan's station poses with a reference trajectory: each station by its
/// name, else by time.
pub fn poses(
    truth: &[TruthPose],
    plan: &[PoseRecord],
    local: bool,
    params: &Params,
) -> Result<PosesOutcome> {
    let (pairs, unmatched) = matched(truth, plan, params);
    if pairs.is_empty() {
        return Err(Error::data(
            "compare",
            "no station of the plan is in the truth poses (by name or time)",
        ));
    }
    let helmert = match params.align {
        Align::Auto => local,
        Align::Helmert => true,
        Align::None => false,
    };
    let datum = if helmert {
        Some(trajectory_datum(&pairs)?)
    } else {
        None
    };
    let t = datum
        .as_ref()
        .map(Datum::pose)
        .unwrap_or_else(Pose2::identity);
    let placed: Vec<Pose2> = pairs.iter().map(|(_, p)| t * p.pose()).collect();
    let reference: Vec<Pose2> = pairs
        .iter()
        .map(|(r, _)| pose2(r.x, r.y, r.heading))
        .collect();
    let errors: Vec<PoseError> = pairs
        .iter()
        .zip(placed.iter().zip(&reference))
        .map(|((r, p), (e, g))| {
            let [ex, ey, eh] = xyt(e);
            PoseError {
                station: p.name.clone(),
                x: r.x,
                y: r.y,
                dx: ex - g.translation.x,
                dy: ey - g.translation.y,
                dheading_deg: wrap_angle(eh - r.heading).to_degrees(),
            }
        })
        .collect();
    let rel: Vec<(f64, f64)> = (1..placed.len())
        .map(|i| {
            let e = placed[i - 1].inverse() * placed[i];
            let g = reference[i - 1].inverse() * reference[i];
            let d = g.inverse() * e;
            (
                d.translation.vector.norm(),
                wrap_angle(d.rotation.angle()).to_degrees(),
            )
        })
        .collect();
    Ok(PosesOutcome {
        ate_rmse_m: rms(errors.iter().map(|e| e.dx.hypot(e.dy))).unwrap_or(0.0),
        ate_max_m: errors.iter().map(|e| e.dx.hypot(e.dy)).fold(0.0, f64::max),
        heading_rmse_deg: rms(errors.iter().map(|e| e.dheading_deg)).unwrap_or(0.0),
        rpe_rmse_m: rms(rel.iter().map(|r| r.0)),
        rpe_heading_rmse_deg: rms(rel.iter().map(|r| r.1)),
        errors,
        unmatched,
        datum,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(name: &str, stamp_ns: u64, x: f64) -> PoseRecord {
        PoseRecord {
            stamp_ns,
            station: 0,
            name: name.to_string(),
            frame_id: "local".to_string(),
            x,
            y: 0.0,
            theta: 0.0,
            covariance: [0.0; 9],
            block: 0,
            constraints: 0,
            controlled: false,
        }
    }

    fn truth(name: &str, stamp_ns: u64, x: f64) -> TruthPose {
        TruthPose {
            name: name.to_string(),
            stamp_ns,
            x,
            y: 0.0,
            heading: 0.0,
        }
    }

    #[test]
    fn station_names_match_up_to_the_zero_padding_of_their_number() {
        assert!(same_station("S01", "S1"));
        assert!(same_station("S010", "S10"));
        assert!(same_station("S0", "S00"));
        assert!(!same_station("S1", "S10"));
        assert!(!same_station("P1", "S1"));
        assert!(!same_station("", ""));
        assert!(same_station("corner", "corner"));
    }

    #[test]
    fn every_station_is_matched_by_its_name_or_else_by_its_time() {
        let second = 1_000_000_000;
        let plan = [
            record("S1", 0, 0.0),
            record("S10", 10 * second, 1.0),
            record("X", 20 * second, 2.0),
            record("Y", 90 * second, 3.0),
        ];
        // Names padded as the simulator writes them, times off by more than the tolerance
        // except for the third station's, and the fourth's nowhere.
        let reference = [
            truth("S01", 3 * second, 0.0),
            truth("S010", 15 * second, 1.0),
            truth("T3", 20 * second + second / 10, 2.0),
        ];
        let params = Params {
            align: Align::None,
            ..Params::default()
        };
        let o = poses(&reference, &plan, false, &params).unwrap();
        assert_eq!(o.unmatched, vec!["Y".to_string()]);
        assert_eq!(o.errors.len(), 3);
        assert!(
            o.errors.iter().all(|e| e.dx.abs() < 1e-12),
            "{:?}",
            o.errors
        );
    }
}
