//! Georeferencing: GNSS antennas on the trolley (and a dual-antenna heading) put the
//! adjusted local survey into a projected CRS.
//!
//! Each station's rest gives each antenna one position ([`mean`]: rejected float and
//! multipath epochs, an honest covariance for correlated epochs) and, with a
//! dual-antenna receiver, one true heading. Laser distances are ground distances and the
//! grid is the projection's: every ground length (constraint, lever arm) is multiplied by
//! the ground-to-grid factor k·R/(R+h), and true headings are turned to grid headings by
//! the meridian convergence γ.
//!
//! Three results, all reported: the arm alone (seed 000: the scanner antenna's position
//! and the direction to the target antenna, station by station), a Helmert fit of the
//! local adjusted poses onto the antenna positions ([`helmert`], the check), and the
//! joint adjustment of the registration's constraints with the antennas at their lever
//! arms and the headings in one problem of the adjust engine, with data snooping — the
//! default result.

pub mod helmert;
pub mod mean;
pub mod series;

use crate::algo::adjust::{self, Observation, ObservationStats, Xyt, lines};
use crate::error::{Error, Result};
use crate::geo::Projection;
use crate::model::pose::{LOCAL_FRAME, mat3_to_array};
use crate::model::{
    Constraint, Features, GnssFix, GnssHeading, PoseRecord, ScanCovariance, Station, gnss,
    wrap_angle,
};
use mean::{Epoch, MeanParams, Rejected};
use nalgebra::{Matrix2, Matrix3, Vector2};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};

/// Which result becomes `/poses`.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Constraints, antennas and headings adjusted together.
    Joint,
    /// The local poses moved by the rigid Helmert fit (scale held at the grid factor).
    Helmert,
}

/// The instruments on the trolley, as the `--instruments` file and the survey metadata
/// (`instruments`) hold them.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Instruments {
    /// Lever arm of each antenna's phase centre in the scanner frame (x forward, y left,
    /// z up), ground metres.
    pub antennas: BTreeMap<String, [f64; 3]>,
}

impl Instruments {
    /// An antenna's lever arm; none given is none (at the scanner).
    pub fn lever(&self, antenna: &str) -> [f64; 3] {
        self.antennas.get(antenna).copied().unwrap_or([0.0; 3])
    }
}

/// How the survey is georeferenced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// `auto` (the WGS 84 / UTM zone of the fixes' centroid), `EPSG:…` or a PROJ string.
    pub crs: String,
    pub instruments: Instruments,
    pub method: Method,
    /// Means of the fixes: correlation time of their errors (s), outlier test level.
    pub positions: MeanParams,
    /// Take each rest's antenna means as independent of the other rests' instead of one
    /// Gauss-Markov series per antenna across the survey ([`series`]).
    pub independent_rests: bool,
    /// Means of the headings; a moving baseline's noise is close to white.
    pub headings: MeanParams,
    /// σ (m, per horizontal axis; twice that vertically) of a fix whose covariance is unknown.
    pub unknown_sigma_m: f64,
    /// Least σ of one heading epoch, deg, when it is estimated from the epochs' spread.
    pub heading_sigma_floor_deg: f64,
    /// Fewest epochs a station mean needs, per antenna or heading.
    pub min_epochs: usize,
    /// Use the dual-antenna headings (`/gnss/<antenna>/heading`).
    pub use_headings: bool,
    /// Multiply ground lengths by the ground-to-grid factor and turn true headings into
    /// grid headings; off only when the local survey is in grid units already.
    pub ground_to_grid: bool,
    /// The joint adjustment's engine.
    pub adjust: adjust::Params,
    /// Adjust again with the walls as unknowns (the segments on `/features` observing the
    /// faces, as `adjust --walls` does): the stations' coordinates come from that.
    pub walls: bool,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            crs: "auto".into(),
            instruments: Instruments::default(),
            method: Method::Joint,
            positions: MeanParams::default(),
            independent_rests: false,
            headings: MeanParams {
                correlation_s: 0.0,
                ..MeanParams::default()
            },
            unknown_sigma_m: 0.05,
            heading_sigma_floor_deg: 0.01,
            min_epochs: 5,
            use_headings: true,
            ground_to_grid: true,
            adjust: adjust::Params::default(),
            walls: false,
        }
    }
}

/// What georeferencing reads from the survey.
#[derive(Debug, Clone, Copy)]
pub struct Input<'a> {
    pub stations: &'a [Station],
    pub constraints: &'a [Constraint],
    /// The adjusted local poses (`/poses` from `adjust`); may be empty.
    pub local: &'a [PoseRecord],
    /// Fixes of every antenna.
    pub fixes: &'a [GnssFix],
    /// Dual-antenna headings (their `antenna` is the primary one).
    pub headings: &'a [GnssHeading],
    /// What each station's scan shares among its constraints (`/scan_covariance`; may be
    /// empty: the constraints are then taken as independent).
    pub scans: &'a [ScanCovariance],
    /// The stations' features (`/features`); only `walls` reads them.
    pub features: &'a [Features],
}

/// One antenna's position at one station, in the CRS.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AntennaMean {
    pub station: u32,
    pub antenna: String,
    pub x: f64,
    pub y: f64,
    /// Ellipsoidal height, m.
    pub height: f64,
    /// Covariance of (x, y, h), row-major, m².
    pub covariance: Vec<f64>,
    pub epochs: usize,
    pub used: usize,
    /// What the mean is worth in independent epochs.
    pub effective_epochs: f64,
    pub rejected: Vec<Rejected>,
}

/// One station's dual-antenna heading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeadingMean {
    pub station: u32,
    pub antenna: String,
    /// Mean true heading of the baseline, deg clockwise from north.
    pub true_heading_deg: f64,
    /// Meridian convergence at the station, rad.
    pub convergence: f64,
    /// The trolley's grid heading θ it gives, rad counter-clockwise from grid east.
    pub theta: f64,
    pub sigma: f64,
    pub epochs: usize,
    pub used: usize,
    pub effective_epochs: f64,
    pub rejected: Vec<Rejected>,
}

/// One GNSS observation's residual in a fit or the adjustment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Residual {
    pub station: u32,
    pub name: String,
    /// The antenna, `link:<antenna>` for its error carried from the station before (its
    /// `v` is the innovation f_to − Φ·f_from − m), or `heading:<antenna>`.
    pub observation: String,
    /// Adjusted − observed: (east, north) m, or (θ, 0) rad for a heading.
    pub v: [f64; 2],
    /// Mahalanobis norm √(vᵀC⁻¹v) in the observation's a-priori covariance.
    pub normalized: f64,
    /// Baarda's w and the redundancy number (joint adjustment only). With each antenna
    /// one series, an antenna's are those of what its rest's own epochs say
    /// ([`series::Own`]), while `v` and `normalized` are against the rest's mean.
    pub w: Option<f64>,
    pub redundancy: Option<f64>,
    pub rejected: bool,
}

/// A Helmert fit and its residual table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HelmertReport {
    pub fit: helmert::Fit,
    pub residuals: Vec<Residual>,
}

/// The joint adjustment.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointReport {
    /// The engine's statistics (s0, global test, per observation), poses reduced by `origin`.
    pub adjustment: adjust::Outcome,
    /// Subtracted from the grid coordinates inside the adjustment, m.
    pub origin: [f64; 2],
    pub residuals: Vec<Residual>,
    /// What each of the adjustment's observations is, in its order: the reports name
    /// them by this.
    #[serde(skip)]
    pub observed: Vec<Observed>,
    pub poses: Vec<PoseRecord>,
    /// The adjustment with the walls as unknowns (`walls`), which then gave `poses` and
    /// `residuals`; `adjustment` stays the constraints' joint adjustment it started from.
    #[serde(skip)]
    pub walls: Option<lines::Outcome>,
}

impl JointReport {
    /// The observations of the result's adjustment that data snooping rejected, by index
    /// into `observed`, with their w; the walls' segments are not among them.
    pub fn rejected_observations(&self) -> Vec<(usize, f64)> {
        match &self.walls {
            Some(w) => w
                .pose_observations
                .iter()
                .filter(|(_, s)| s.rejected)
                .map(|(k, s)| (*k, s.w.unwrap_or(f64::NAN)))
                .collect(),
            None => self
                .adjustment
                .rejected
                .iter()
                .map(|r| (r.observation, r.w))
                .collect(),
        }
    }

    /// How many observations the result's adjustment rejected, segments included.
    pub fn rejected_count(&self) -> usize {
        match &self.walls {
            Some(w) => w.counts.rejected,
            None => self.adjustment.rejected.len(),
        }
    }
}

/// One observation of the joint adjustment, by its stations and kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Observed {
    /// A registration constraint; `method` as `register` recorded it.
    Constraint { from: u32, to: u32, method: String },
    /// An antenna's position at a station, through its lever arm: the mean, or with the
    /// rests as one series what the rest's own epochs say ([`series::Own`]).
    Antenna { station: u32, antenna: String },
    /// An antenna's error carried from the rest at one station to the next's
    /// ([`series::Link`]).
    AntennaLink { from: u32, to: u32, antenna: String },
    /// A dual-antenna heading at a station.
    Heading { station: u32, antenna: String },
}

/// The georeferenced survey.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Outcome {
    pub crs: String,
    pub method: Method,
    /// Point scale factor k and convergence γ (rad) at the centroid.
    pub point_scale: f64,
    pub convergence: f64,
    /// Mean ellipsoidal height of the scanner, m.
    pub height: f64,
    /// Ground-to-grid factor k·R/(R+h) at the centroid.
    pub scale_factor: f64,
    pub positions: Vec<AntennaMean>,
    pub headings: Vec<HeadingMean>,
    /// The arm alone, station by station (seed 000).
    pub arm: Vec<PoseRecord>,
    pub helmert_rigid: Option<HelmertReport>,
    pub helmert_similarity: Option<HelmertReport>,
    pub joint: Option<JointReport>,
    /// The result of `method`, one per georeferenced station.
    pub poses: Vec<PoseRecord>,
    /// Ellipsoidal height of the scanner at each of `poses`, m.
    pub heights: Vec<f64>,
    pub warnings: Vec<String>,
}

/// EPSG code of the WGS 84 / UTM zone of a latitude/longitude (degrees), standard zones.
pub fn utm_zone_crs(lat: f64, lon: f64) -> String {
    let zone = (((lon + 180.0) / 6.0).floor() as i32).clamp(0, 59) + 1;
    let base = if lat >= 0.0 { 32600 } else { 32700 };
    format!("EPSG:{}", base + zone)
}

/// Gaussian mean radius √(M·N) of the WGS 84 ellipsoid at latitude φ (deg), m.
fn mean_radius(lat_deg: f64) -> f64 {
    let (m, n) = crate::algo::simulate::radii(lat_deg);
    (m * n).sqrt()
}

fn rot(theta: f64) -> Matrix2<f64> {
    let (s, c) = theta.sin_cos();
    Matrix2::new(c, -s, s, c)
}

/// The projection's distortion where the survey is.
struct Grid<'a> {
    proj: &'a Projection,
    /// Ellipsoidal height of the ground the laser measures on, m.
    height: f64,
    /// `false`: local distances and headings are taken as grid ones (k = 1, γ = 0).
    correct: bool,
}

impl Grid<'_> {
    /// Ground-to-grid factor k·R/(R+h) and meridian convergence γ (rad) at a grid point.
    fn at(&self, p: &Vector2<f64>) -> Result<(f64, f64)> {
        if !self.correct {
            return Ok((1.0, 0.0));
        }
        let (k, gamma) = self.proj.factors(p.x, p.y)?;
        let (lat, _) = self.proj.to_geographic(p.x, p.y)?;
        let r = mean_radius(lat);
        Ok((k * r / (r + self.height), gamma))
    }
}

fn quality_rank(q: gnss::FixQuality) -> u8 {
    q as u8
}

/// The epochs of one antenna during one rest, projected.
fn position_epochs(
    proj: &Projection,
    fixes: &[&GnssFix],
    unknown_sigma: f64,
) -> Result<Vec<Epoch<3>>> {
    fixes
        .iter()
        .map(|f| {
            let (x, y) = proj.to_projected(f.latitude, f.longitude)?;
            let c = &f.position_covariance;
            let known = f.position_covariance_type != gnss::covariance_type::UNKNOWN
                && c[0] > 0.0
                && c[4] > 0.0
                && c[8] > 0.0;
            let (sigma, correlation) = if known {
                let s = [c[0].sqrt(), c[4].sqrt(), c[8].sqrt()];
                ([s[0], s[1], s[2]], c[1] / (s[0] * s[1]))
            } else {
                ([unknown_sigma, unknown_sigma, 2.0 * unknown_sigma], 0.0)
            };
            Ok(Epoch {
                stamp_ns: f.stamp_ns,
                value: [x, y, f.altitude],
                sigma,
                correlation,
                quality: quality_rank(f.quality),
            })
        })
        .collect()
}

/// Resolves `auto` to the UTM zone of the fixes' centroid.
fn resolve_crs(crs: &str, fixes: &[GnssFix]) -> String {
    if crs != "auto" {
        return crs.to_string();
    }
    let n = fixes.len() as f64;
    let lat = fixes.iter().map(|f| f.latitude).sum::<f64>() / n;
    let lon = fixes.iter().map(|f| f.longitude).sum::<f64>() / n;
    utm_zone_crs(lat, lon)
}

/// The antenna nearest the scanner (the pose's position) and the one farthest from it
/// (the arm's target).
fn primary_and_secondary(instruments: &Instruments) -> (Option<String>, Option<String>) {
    let dist = |l: &[f64; 3]| l[0].hypot(l[1]);
    let mut by_distance: Vec<(&String, f64)> = instruments
        .antennas
        .iter()
        .map(|(n, l)| (n, dist(l)))
        .collect();
    by_distance.sort_by(|a, b| a.1.total_cmp(&b.1));
    let primary = by_distance.first().map(|a| a.0.clone());
    let secondary = (by_distance.len() >= 2).then(|| by_distance[by_distance.len() - 1].0.clone());
    (primary, secondary)
}

/// Georeferences the survey.
///
/// # Errors
/// When there are no fixes, an antenna with fixes has no lever arm, PROJ cannot use the
/// CRS, no station can be placed, or the joint adjustment fails.
pub fn georef(input: &Input, params: &Params) -> Result<Outcome> {
    let by_antenna = fixes_by_antenna(input.fixes, params)?;
    let crs = resolve_crs(&params.crs, input.fixes);
    let proj = Projection::new(&crs)?;
    let mut warnings = Vec::new();
    let (positions, rest_epochs) = antenna_means(input, params, &proj, &by_antenna, &mut warnings)?;
    let frame = Frame::new(*input, params, crs, &proj, positions, rest_epochs)?;
    let headings = if params.use_headings {
        heading_means(&frame, &mut warnings)?
    } else {
        Vec::new()
    };
    let arm = arm_poses(&frame, &headings)?;
    let helmert = helmert_fits(&frame, &mut warnings);
    if !input.local.is_empty() && helmert.rigid.is_none() {
        warnings.push(
            "georef: too few antenna positions on adjusted stations for a Helmert fit".into(),
        );
    }
    // The joint adjustment (only the check when the Helmert result is asked for).
    let joint = joint(&JointSetup {
        frame: &frame,
        headings: &headings,
        initial: if helmert.poses.is_empty() {
            &arm
        } else {
            &helmert.poses
        },
        fallback: &arm,
    });
    let joint = match joint {
        Ok(j) => j,
        Err(e) if params.method == Method::Helmert => {
            warnings.push(format!("georef: no joint adjustment: {e}"));
            None
        }
        Err(e) => return Err(e),
    };
    warnings.extend(rejection_warnings(&frame, joint.as_ref()));
    let poses = with_local_network(
        chosen_poses(params.method, joint.as_ref(), helmert.poses)?,
        input.local,
        &frame.positions,
    );
    let heights = poses
        .iter()
        .map(|p| frame.ground_height(p.station))
        .collect();
    Ok(Outcome {
        crs: frame.crs,
        method: params.method,
        point_scale: frame.point_scale,
        convergence: frame.convergence,
        height: frame.height,
        scale_factor: frame.scale_factor,
        positions: frame.positions,
        headings,
        arm,
        helmert_rigid: helmert.rigid,
        helmert_similarity: helmert.similarity,
        joint,
        poses,
        heights,
        warnings,
    })
}

/// The fixes by antenna, each antenna known to have a lever arm.
fn fixes_by_antenna<'a>(
    fixes: &'a [GnssFix],
    params: &Params,
) -> Result<BTreeMap<&'a str, Vec<&'a GnssFix>>> {
    if fixes.is_empty() {
        return Err(Error::data(
            "georef",
            "the survey has no GNSS fixes (/gnss/<antenna>)",
        ));
    }
    let mut by_antenna: BTreeMap<&str, Vec<&GnssFix>> = BTreeMap::new();
    for f in fixes {
        by_antenna.entry(f.antenna.as_str()).or_default().push(f);
    }
    let levers = &params.instruments.antennas;
    if let Some(a) = by_antenna.keys().find(|a| !levers.contains_key(**a)) {
        return Err(Error::data(
            "georef",
            format!(
                "antenna `{a}` has fixes on /gnss/{a} but no lever arm: give --antenna {a}=X,Y,Z or --instruments FILE.json"
            ),
        ));
    }
    Ok(by_antenna)
}

/// The poses of the method asked for: the joint adjustment's, or the Helmert fit's.
fn chosen_poses(
    method: Method,
    joint: Option<&JointReport>,
    helmert: Vec<PoseRecord>,
) -> Result<Vec<PoseRecord>> {
    match (method, joint) {
        (Method::Joint, Some(j)) => Ok(j.poses.clone()),
        (Method::Joint, None) => Err(Error::data(
            "georef",
            "the joint adjustment has nothing to adjust (no station with both a position and a heading or constraints)",
        )),
        (Method::Helmert, _) if helmert.is_empty() => Err(Error::data(
            "georef",
            "--method helmert needs the adjusted local poses (/poses from `stopgo adjust`) on at least two stations with fixes",
        )),
        (Method::Helmert, _) => Ok(helmert),
    }
}

/// Each antenna's mean position over each station's rest, with the epochs it is the mean
/// of; a station with too few usable epochs of an antenna is left out with a warning.
fn antenna_means(
    input: &Input,
    params: &Params,
    proj: &Projection,
    by_antenna: &BTreeMap<&str, Vec<&GnssFix>>,
    warnings: &mut Vec<String>,
) -> Result<(Vec<AntennaMean>, Vec<Vec<Epoch<3>>>)> {
    let mut positions = Vec::new();
    let mut rest_epochs = Vec::new();
    for s in input.stations {
        for (antenna, fixes) in by_antenna {
            let rest: Vec<&GnssFix> = fixes
                .iter()
                .copied()
                .filter(|f| s.contains(f.stamp_ns))
                .collect();
            if rest.is_empty() {
                continue;
            }
            let epochs = position_epochs(proj, &rest, params.unknown_sigma_m)?;
            match mean::mean(&epochs, &params.positions) {
                Some(m) if m.used >= params.min_epochs => {
                    positions.push(AntennaMean {
                        station: s.id,
                        antenna: antenna.to_string(),
                        x: m.value[0],
                        y: m.value[1],
                        height: m.value[2],
                        covariance: m.covariance,
                        epochs: epochs.len(),
                        used: m.used,
                        effective_epochs: m.effective_epochs,
                        rejected: m.rejected,
                    });
                    rest_epochs.push(m.kept);
                }
                _ => warnings.push(format!(
                    "georef: station {} ({}), antenna {antenna}: fewer than {} usable epochs of {}; left out",
                    s.id, s.name, params.min_epochs, epochs.len()
                )),
            }
        }
    }
    if positions.is_empty() {
        return Err(Error::data(
            "georef",
            "no station has GNSS fixes during its rest (check /stations against /gnss/* times)",
        ));
    }
    Ok((positions, rest_epochs))
}

/// What the steps of [`georef`] share: the CRS and its grid, the antenna means, and the
/// factors at their centroid.
struct Frame<'a> {
    input: Input<'a>,
    params: &'a Params,
    crs: String,
    grid: Grid<'a>,
    positions: Vec<AntennaMean>,
    /// The epochs each of `positions` is the mean of.
    rest_epochs: Vec<Vec<Epoch<3>>>,
    primary: Option<String>,
    secondary: Option<String>,
    centroid: Vector2<f64>,
    /// Mean ellipsoidal height of the ground under the scanner, m.
    height: f64,
    /// The projection's point scale factor and meridian convergence at the centroid.
    point_scale: f64,
    convergence: f64,
    /// Ground-to-grid factor at the centroid.
    scale_factor: f64,
    station_index: HashMap<u32, usize>,
}

impl<'a> Frame<'a> {
    fn new(
        input: Input<'a>,
        params: &'a Params,
        crs: String,
        proj: &'a Projection,
        positions: Vec<AntennaMean>,
        rest_epochs: Vec<Vec<Epoch<3>>>,
    ) -> Result<Self> {
        let (primary, secondary) = primary_and_secondary(&params.instruments);
        let n = positions.len() as f64;
        let centroid = Vector2::new(
            positions.iter().map(|p| p.x).sum::<f64>() / n,
            positions.iter().map(|p| p.y).sum::<f64>() / n,
        );
        let height = positions
            .iter()
            .map(|p| p.height - params.instruments.lever(&p.antenna)[2])
            .sum::<f64>()
            / n;
        let (point_scale, convergence) = proj.factors(centroid.x, centroid.y)?;
        let grid = Grid {
            proj,
            height,
            correct: params.ground_to_grid,
        };
        let (scale_factor, _) = grid.at(&centroid)?;
        let station_index = input
            .stations
            .iter()
            .enumerate()
            .map(|(k, s)| (s.id, k))
            .collect();
        Ok(Frame {
            input,
            params,
            crs,
            grid,
            positions,
            rest_epochs,
            primary,
            secondary,
            centroid,
            height,
            point_scale,
            convergence,
            scale_factor,
            station_index,
        })
    }

    fn lever(&self, antenna: &str) -> [f64; 3] {
        self.params.instruments.lever(antenna)
    }

    fn position(&self, station: u32, antenna: &str) -> Option<&AntennaMean> {
        self.positions
            .iter()
            .find(|p| p.station == station && p.antenna == antenna)
    }

    /// Station position for the local factors: its primary antenna, else any.
    fn station_point(&self, station: u32) -> Option<Vector2<f64>> {
        self.primary
            .as_deref()
            .and_then(|a| self.position(station, a))
            .or_else(|| self.positions.iter().find(|p| p.station == station))
            .map(|p| Vector2::new(p.x, p.y))
    }

    /// Ground-to-grid factor and meridian convergence at a station, else at the centroid.
    fn station_factors(&self, station: u32) -> Result<(f64, f64)> {
        match self.station_point(station) {
            Some(p) => self.grid.at(&p),
            None => Ok((self.scale_factor, self.grid.at(&self.centroid)?.1)),
        }
    }

    /// The ground's height under the scanner at a station, from its first antenna, else
    /// the mean.
    fn ground_height(&self, station: u32) -> f64 {
        self.positions
            .iter()
            .filter(|m| m.station == station)
            .map(|m| m.height - self.lever(&m.antenna)[2])
            .next()
            .unwrap_or(self.height)
    }

    fn station_name(&self, id: u32) -> String {
        station_name(self.input.stations, &self.station_index, id)
    }
}

/// Dual-antenna headings: each receiver's mean over each station's rest, turned to the
/// scanner's grid heading by the convergence and the arm's baseline direction.
fn heading_means(f: &Frame, warnings: &mut Vec<String>) -> Result<Vec<HeadingMean>> {
    let levers = &f.params.instruments.antennas;
    let mut by_receiver: BTreeMap<&str, Vec<&GnssHeading>> = BTreeMap::new();
    for h in f.input.headings {
        by_receiver.entry(h.antenna.as_str()).or_default().push(h);
    }
    let mut headings = Vec::new();
    for (antenna, series) in &by_receiver {
        // The baseline points from this antenna to the other of the arm.
        let other = if Some(antenna.to_string()) == f.secondary {
            f.primary.clone()
        } else {
            f.secondary.clone()
        };
        let baseline = match (
            levers.get(*antenna),
            other.as_deref().and_then(|o| levers.get(o)),
        ) {
            (Some(a), Some(b)) => (b[1] - a[1]).atan2(b[0] - a[0]),
            _ => {
                warnings.push(format!(
                    "georef: headings of {antenna}: no second antenna with a lever arm, the baseline is taken along the scanner's x axis"
                ));
                0.0
            }
        };
        let rests: Vec<(&Station, Vec<&GnssHeading>)> = f
            .input
            .stations
            .iter()
            .map(|s| {
                let rest = series
                    .iter()
                    .copied()
                    .filter(|h| s.contains(h.stamp_ns))
                    .collect();
                (s, rest)
            })
            .filter(|(_, rest): &(&Station, Vec<&GnssHeading>)| !rest.is_empty())
            .collect();
        let spread = pooled_spread(rests.iter().map(|(_, rest)| rest.as_slice()))
            .max(f.params.heading_sigma_floor_deg.to_radians());
        for (s, rest) in &rests {
            match heading_mean(f, s, antenna, rest, baseline, spread)? {
                Some(h) => headings.push(h),
                None => warnings.push(format!(
                    "georef: station {} ({}), headings of {antenna}: fewer than {} usable epochs; left out",
                    s.id, s.name, f.params.min_epochs
                )),
            }
        }
    }
    Ok(headings)
}

/// A rest's headings (rad), unwrapped round their circular mean.
fn unwrapped(rest: &[&GnssHeading]) -> Vec<f64> {
    let values: Vec<f64> = rest.iter().map(|h| h.heading_deg.to_radians()).collect();
    let reference = values
        .iter()
        .map(|v| v.sin())
        .sum::<f64>()
        .atan2(values.iter().map(|v| v.cos()).sum());
    values
        .iter()
        .map(|v| reference + wrap_angle(v - reference))
        .collect()
}

/// One receiver's σ of a heading epoch, robustly from every rest at once: 1.4826 × the
/// median absolute deviation of the epochs from their rests' medians, each deviation
/// scaled by √(n/(n − 1)) for the median it is taken from. The noise is the receiver's,
/// not the rest's: from a 10 s rest's own 10 epochs it would be uncertain by a third, and
/// a rest whose spread came out small would be weighted too much.
fn pooled_spread<'a>(rests: impl Iterator<Item = &'a [&'a GnssHeading]>) -> f64 {
    let mut deviations = Vec::new();
    for rest in rests.filter(|r| r.len() >= 2) {
        let values = unwrapped(rest);
        let centre = mean::median(&values);
        let n = values.len() as f64;
        let scale = (n / (n - 1.0)).sqrt();
        deviations.extend(values.iter().map(|v| scale * (v - centre).abs()));
    }
    if deviations.is_empty() {
        0.0
    } else {
        1.4826 * mean::median(&deviations)
    }
}

/// One receiver's heading at one station from the epochs of its rest, each epoch of σ
/// `spread` (rad) unless it reports its own; `None` with too few usable epochs.
fn heading_mean(
    f: &Frame,
    s: &Station,
    antenna: &str,
    rest: &[&GnssHeading],
    baseline: f64,
    spread: f64,
) -> Result<Option<HeadingMean>> {
    let unwrapped = unwrapped(rest);
    let epochs: Vec<Epoch<1>> = rest
        .iter()
        .zip(&unwrapped)
        .map(|(h, &v)| Epoch {
            stamp_ns: h.stamp_ns,
            value: [v],
            sigma: [h.sigma_deg.map_or(spread, |d| d.to_radians().max(1e-9))],
            correlation: 0.0,
            quality: 1,
        })
        .collect();
    let Some(m) = mean::mean(&epochs, &f.params.headings).filter(|m| m.used >= f.params.min_epochs)
    else {
        return Ok(None);
    };
    let gamma = f.station_factors(s.id)?.1;
    let azimuth = m.value[0];
    Ok(Some(HeadingMean {
        station: s.id,
        antenna: antenna.to_string(),
        true_heading_deg: azimuth.to_degrees().rem_euclid(360.0),
        convergence: gamma,
        // Grid azimuth A − γ, counted from grid east counter-clockwise.
        theta: wrap_angle(std::f64::consts::FRAC_PI_2 - (azimuth - gamma) - baseline),
        sigma: m.covariance[0].sqrt(),
        epochs: epochs.len(),
        used: m.used,
        effective_epochs: m.effective_epochs,
        rejected: m.rejected,
    }))
}

/// The arm alone (seed 000), station by station: the primary antenna's position and the
/// direction to the secondary, or the dual-antenna heading.
fn arm_poses(f: &Frame, headings: &[HeadingMean]) -> Result<Vec<PoseRecord>> {
    let Some(p1name) = f.primary.as_deref() else {
        return Ok(Vec::new());
    };
    let mut arm = Vec::new();
    for s in f.input.stations {
        let Some(p1) = f.position(s.id, p1name) else {
            continue;
        };
        let k = f.station_factors(s.id)?.0;
        let l1 = Vector2::new(f.lever(p1name)[0], f.lever(p1name)[1]) * k;
        let c1 = cov2(&p1.covariance);
        let q1 = Vector2::new(p1.x, p1.y);
        let two = f
            .secondary
            .as_deref()
            .and_then(|n| f.position(s.id, n).map(|p| (n, p)));
        let (theta, jac, cov_in): (f64, nalgebra::SMatrix<f64, 3, 4>, nalgebra::Matrix4<f64>) =
            if let Some((n2, p2)) = two {
                let l2 = Vector2::new(f.lever(n2)[0], f.lever(n2)[1]) * k;
                let d = Vector2::new(p2.x, p2.y) - q1;
                let beta = (l2 - l1).y.atan2((l2 - l1).x);
                let theta = wrap_angle(d.y.atan2(d.x) - beta);
                let g = Vector2::new(-d.y, d.x) / d.norm_squared();
                let jrl = Matrix2::new(0.0, -1.0, 1.0, 0.0) * rot(theta) * l1;
                // t = q1 − R(θ)·l1, θ = atan2(q2 − q1) − β.
                let mut j = nalgebra::SMatrix::<f64, 3, 4>::zeros();
                let dt1 = Matrix2::identity() + jrl * g.transpose();
                let dt2 = -(jrl * g.transpose());
                j.fixed_view_mut::<2, 2>(0, 0).copy_from(&dt1);
                j.fixed_view_mut::<2, 2>(0, 2).copy_from(&dt2);
                j.fixed_view_mut::<1, 2>(2, 0).copy_from(&(-g.transpose()));
                j.fixed_view_mut::<1, 2>(2, 2).copy_from(&g.transpose());
                let mut c = nalgebra::Matrix4::zeros();
                c.fixed_view_mut::<2, 2>(0, 0).copy_from(&c1);
                c.fixed_view_mut::<2, 2>(2, 2)
                    .copy_from(&cov2(&p2.covariance));
                (theta, j, c)
            } else if let Some(h) = headings.iter().find(|h| h.station == s.id) {
                let jrl = Matrix2::new(0.0, -1.0, 1.0, 0.0) * rot(h.theta) * l1;
                let mut j = nalgebra::SMatrix::<f64, 3, 4>::zeros();
                j.fixed_view_mut::<2, 2>(0, 0)
                    .copy_from(&Matrix2::identity());
                j.fixed_view_mut::<2, 1>(0, 2).copy_from(&(-jrl));
                j[(2, 2)] = 1.0;
                let mut c = nalgebra::Matrix4::zeros();
                c.fixed_view_mut::<2, 2>(0, 0).copy_from(&c1);
                c[(2, 2)] = h.sigma * h.sigma;
                c[(3, 3)] = 1.0;
                (h.theta, j, c)
            } else {
                continue;
            };
        let t = q1 - rot(theta) * l1;
        let cov = jac * cov_in * jac.transpose();
        arm.push(record(s, &f.crs, [t.x, t.y, theta], &cov));
    }
    Ok(arm)
}

/// The Helmert fits of the local poses onto the antennas, and the poses the rigid fits
/// carry into the grid (none without local poses).
struct Helmert {
    rigid: Option<HelmertReport>,
    similarity: Option<HelmertReport>,
    poses: Vec<PoseRecord>,
}

/// A local adjustment that fell into blocks has each in its own frame: each block is
/// carried into the grid by a rigid fit of its own antennas, and the reported fits
/// (the check of the local network against the GNSS) are the datum block's. A block with
/// fewer than two antenna positions is left to the arm, with a warning.
fn helmert_fits(f: &Frame, warnings: &mut Vec<String>) -> Helmert {
    let mut blocks: BTreeMap<&str, HashMap<u32, &PoseRecord>> = BTreeMap::new();
    for p in f.input.local {
        blocks
            .entry(p.frame_id.as_str())
            .or_default()
            .insert(p.station, p);
    }
    if blocks.len() > 1 {
        let frames: Vec<&str> = blocks.keys().copied().collect();
        warnings.push(format!(
            "georef: the local adjustment is in {} blocks ({}): each starts from a fit of its own antennas, and the GNSS ties them in the joint adjustment",
            blocks.len(),
            frames.join(", ")
        ));
    }
    let mut helmert = Helmert {
        rigid: None,
        similarity: None,
        poses: Vec::new(),
    };
    for (frame, local) in &blocks {
        let (pairs, pair_of) = helmert_pairs(f, local);
        let rigid = helmert::fit(&pairs, Some(f.scale_factor));
        match &rigid {
            Some(fit) => helmert.poses.extend(
                f.input
                    .stations
                    .iter()
                    .filter_map(|s| local.get(&s.id).map(|l| helmert_pose(s, l, fit, &f.crs))),
            ),
            None if *frame != LOCAL_FRAME => warnings.push(format!(
                "georef: block {frame} ({} stations) has {} antenna positions, too few for a fit of its own: the joint adjustment starts its stations from the arm, and --method helmert leaves them out",
                local.len(),
                pairs.len()
            )),
            None => {}
        }
        if *frame == LOCAL_FRAME {
            let report = |fit: helmert::Fit| helmert_report(f, fit, &pairs, &pair_of);
            helmert.rigid = rigid.map(report);
            helmert.similarity = helmert::fit(&pairs, None).map(report);
        }
    }
    helmert
        .poses
        .sort_by_key(|p| f.station_index.get(&p.station).copied());
    helmert
}

/// Each antenna mean on a station of `local` paired with the antenna's local position
/// at its lever arm.
fn helmert_pairs<'f>(
    f: &'f Frame,
    local: &HashMap<u32, &PoseRecord>,
) -> (Vec<helmert::Pair>, Vec<&'f AntennaMean>) {
    let mut pairs = Vec::new();
    let mut pair_of = Vec::new();
    for p in &f.positions {
        let Some(l) = local.get(&p.station) else {
            continue;
        };
        let lv = f.lever(&p.antenna);
        pairs.push(helmert::Pair {
            local: Vector2::new(l.x, l.y) + rot(l.theta) * Vector2::new(lv[0], lv[1]),
            grid: Vector2::new(p.x, p.y),
            covariance: cov2(&p.covariance),
        });
        pair_of.push(p);
    }
    (pairs, pair_of)
}

/// A fit with the residual of each of its pairs.
fn helmert_report(
    f: &Frame,
    fit: helmert::Fit,
    pairs: &[helmert::Pair],
    pair_of: &[&AntennaMean],
) -> HelmertReport {
    let residuals = fit
        .residuals
        .iter()
        .zip(pairs)
        .zip(pair_of)
        .map(|((v, pair), p)| {
            let vv = -Vector2::new(v[0], v[1]);
            Residual {
                station: p.station,
                name: f.station_name(p.station),
                observation: p.antenna.clone(),
                v: [vv.x, vv.y],
                normalized: mahalanobis(&vv, &pair.covariance),
                w: None,
                redundancy: None,
                rejected: false,
            }
        })
        .collect();
    HelmertReport { fit, residuals }
}

/// What data snooping and the means rejected, a line each: constraints and GNSS
/// observations of the joint adjustment, then epochs of the antenna means.
fn rejection_warnings(f: &Frame, joint: Option<&JointReport>) -> Vec<String> {
    let mut warnings = Vec::new();
    if let Some(j) = joint {
        for (observation, w) in j.rejected_observations() {
            let Some(Observed::Constraint { from, to, .. }) = j.observed.get(observation) else {
                continue;
            };
            warnings.push(format!(
                "georef: constraint {from} → {to} rejected by data snooping (w = {w:.2})"
            ));
        }
        if let Some(w) = &j.walls {
            let segments = w.sightings.iter().filter(|s| s.stats.rejected).count();
            if segments > 0 {
                warnings.push(format!(
                    "georef --walls: {segments} segments rejected by data snooping (--report lists them)"
                ));
            }
        }
        for r in j.residuals.iter().filter(|r| r.rejected) {
            warnings.push(format!(
                "georef: station {} ({}), {} rejected by data snooping (w = {:.2})",
                r.station,
                r.name,
                r.observation,
                r.w.unwrap_or(f64::NAN)
            ));
        }
    }
    for p in &f.positions {
        let count = |reason| p.rejected.iter().filter(|r| r.reason == reason).count();
        let (q, o) = (count(mean::Reason::Quality), count(mean::Reason::Outlier));
        if q + o > 0 {
            warnings.push(format!(
                "georef: station {} ({}), antenna {}: {} of {} epochs rejected ({q} of lower fix quality, {o} outliers)",
                p.station,
                f.station_name(p.station),
                p.antenna,
                q + o,
                p.epochs
            ));
        }
    }
    warnings
}

/// The poses with how the local network holds each station (its block, constraints and
/// control), which goes with it into the CRS. A station is also controlled where an
/// antenna mean of its own holds it in the CRS: no constraint's loss would cut it from the
/// frame.
fn with_local_network(
    poses: Vec<PoseRecord>,
    local: &[PoseRecord],
    positions: &[AntennaMean],
) -> Vec<PoseRecord> {
    let local: HashMap<u32, &PoseRecord> = local.iter().map(|p| (p.station, p)).collect();
    poses
        .into_iter()
        .map(|mut p| {
            if let Some(l) = local.get(&p.station) {
                (p.block, p.constraints, p.controlled) = (l.block, l.constraints, l.controlled);
            }
            p.controlled |= positions
                .iter()
                .any(|m| m.station == p.station && m.used > 0);
            p
        })
        .collect()
}

fn cov2(c: &[f64]) -> Matrix2<f64> {
    Matrix2::new(c[0], c[1], c[3], c[4])
}

fn mahalanobis(v: &Vector2<f64>, c: &Matrix2<f64>) -> f64 {
    c.try_inverse().map_or(f64::NAN, |w| v.dot(&(w * v)).sqrt())
}

fn station_name(stations: &[Station], index: &HashMap<u32, usize>, id: u32) -> String {
    index
        .get(&id)
        .map_or_else(|| format!("S{id}"), |&k| stations[k].name.clone())
}

fn record(s: &Station, crs: &str, p: [f64; 3], cov: &Matrix3<f64>) -> PoseRecord {
    PoseRecord {
        stamp_ns: s.start_ns,
        station: s.id,
        name: s.name.clone(),
        frame_id: crs.to_string(),
        x: p[0],
        y: p[1],
        theta: wrap_angle(p[2]),
        covariance: mat3_to_array(cov),
        block: 0,
        constraints: 0,
        controlled: false,
    }
}

/// A local pose moved by a rigid fit, its covariance carried through (the fit's own
/// uncertainty added).
fn helmert_pose(s: &Station, l: &PoseRecord, fit: &helmert::Fit, crs: &str) -> PoseRecord {
    let t = Vector2::new(l.x, l.y);
    let g = fit.apply(&t);
    let sr = rot(fit.rotation) * fit.scale;
    let mut jl = Matrix3::identity();
    jl.fixed_view_mut::<2, 2>(0, 0).copy_from(&sr);
    // ∂(grid, θ)/∂(tx, ty, φ).
    let mut jp = Matrix3::identity();
    let d = Matrix2::new(0.0, -1.0, 1.0, 0.0) * sr * t;
    jp[(0, 2)] = d.x;
    jp[(1, 2)] = d.y;
    let cp = Matrix3::from_row_slice(&fit.covariance[..9]);
    let cov = jl * l.cov() * jl.transpose() + jp * cp * jp.transpose();
    record(s, crs, [g.x, g.y, l.theta + fit.rotation], &cov)
}

/// The joint adjustment's data: the frame's antenna means, the headings, and the poses
/// it starts from (Helmert's, else the arm's; the arm's for stations Helmert lacks).
struct JointSetup<'a> {
    frame: &'a Frame<'a>,
    headings: &'a [HeadingMean],
    initial: &'a [PoseRecord],
    fallback: &'a [PoseRecord],
}

/// What one observation of the joint problem stands for.
enum Source<'a> {
    Constraint(&'a Constraint),
    Antenna(&'a AntennaMean),
    AntennaLink {
        from: &'a AntennaMean,
        to: &'a AntennaMean,
    },
    Heading(&'a HeadingMean),
}

impl Source<'_> {
    fn observed(&self) -> Observed {
        match self {
            Source::Constraint(c) => Observed::Constraint {
                from: c.from,
                to: c.to,
                method: c.method.clone(),
            },
            Source::Antenna(p) => Observed::Antenna {
                station: p.station,
                antenna: p.antenna.clone(),
            },
            Source::AntennaLink { from, to } => Observed::AntennaLink {
                from: from.station,
                to: to.station,
                antenna: to.antenna.clone(),
            },
            Source::Heading(h) => Observed::Heading {
                station: h.station,
                antenna: h.antenna.clone(),
            },
        }
    }
}

/// The joint problem in the adjust engine's terms: the stations it holds, in order, each
/// with its scan's error on the grid, and what each observation stands for.
struct JointProblem<'a> {
    stations: Vec<&'a Station>,
    /// Grid coordinates are reduced to this round origin.
    origin: Vector2<f64>,
    scan: Vec<Matrix3<f64>>,
    /// Each station's ground-to-grid factor.
    scale: Vec<f64>,
    problem: adjust::Problem,
    sources: Vec<Source<'a>>,
}

/// The stations that have a starting pose, with every constraint between them, every
/// antenna mean on them at its lever arm and every heading; `None` without stations.
fn joint_problem<'a>(setup: &JointSetup<'a>) -> Result<Option<JointProblem<'a>>> {
    let input = setup.frame.input;
    let initial: HashMap<u32, &PoseRecord> = setup
        .fallback
        .iter()
        .chain(setup.initial)
        .map(|p| (p.station, p))
        .collect();
    let stations: Vec<&Station> = input
        .stations
        .iter()
        .filter(|s| initial.contains_key(&s.id))
        .collect();
    if stations.is_empty() {
        return Ok(None);
    }
    let index: HashMap<u32, usize> = stations
        .iter()
        .enumerate()
        .map(|(k, s)| (s.id, k))
        .collect();
    let n = stations.len() as f64;
    // Grid coordinates reduced to a round origin keep the engine's numbers small.
    let origin = Vector2::new(
        (stations.iter().map(|s| initial[&s.id].x).sum::<f64>() / n).round(),
        (stations.iter().map(|s| initial[&s.id].y).sum::<f64>() / n).round(),
    );
    let poses: Vec<[f64; 3]> = stations
        .iter()
        .map(|s| {
            let p = initial[&s.id];
            [p.x - origin.x, p.y - origin.y, p.theta]
        })
        .collect();
    let k: Vec<f64> = stations
        .iter()
        .map(|s| {
            let p = initial[&s.id];
            setup.frame.grid.at(&Vector2::new(p.x, p.y)).map(|f| f.0)
        })
        .collect::<Result<_>>()?;
    let by_station = adjust::scans::by_station(input.scans);
    let scan: Vec<Matrix3<f64>> = stations
        .iter()
        .zip(&k)
        .map(|(s, &ks)| {
            let c = by_station
                .get(&s.id)
                .copied()
                .unwrap_or_else(Matrix3::zeros);
            on_grid(ks) * c * on_grid(ks)
        })
        .collect();
    let (mut observations, mut sources) = constraints_on_grid(input.constraints, &index, &k, &scan);
    let (gnss, gnss_sources) = gnss_observations(setup, &index, &k, origin);
    observations.extend(gnss);
    sources.extend(gnss_sources);
    Ok(Some(JointProblem {
        stations,
        origin,
        scan,
        scale: k,
        problem: adjust::Problem {
            poses,
            fixed: Vec::new(),
            observations,
        },
        sources,
    }))
}

/// Lengths on the grid are the local ones times the scale factor `k`.
fn on_grid(k: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&nalgebra::Vector3::new(k, k, 1.0))
}

/// The scan constraints between stations of the problem (`index`), scaled onto the grid
/// by the mean scale factor `k` of their two stations, with the scans' shared error
/// (`scan`) taken out of their information.
fn constraints_on_grid<'a>(
    constraints: &'a [Constraint],
    index: &HashMap<u32, usize>,
    k: &[f64],
    scan: &[Matrix3<f64>],
) -> (Vec<Observation>, Vec<Source<'a>>) {
    let mut observations = Vec::new();
    let mut sources = Vec::new();
    for c in constraints {
        let (Some(&a), Some(&b)) = (index.get(&c.from), index.get(&c.to)) else {
            continue;
        };
        if a == b {
            continue;
        }
        let kc = 0.5 * (k[a] + k[b]);
        let s_inv = on_grid(1.0 / kc);
        let measured = [kc * c.x, kc * c.y, c.theta];
        let (information, _) = adjust::scans::information(
            &(s_inv * c.information_matrix() * s_inv),
            &measured,
            &scan[a],
            &scan[b],
            c.correspondences > 0,
        );
        observations.push(Observation::Relative {
            from: a,
            to: b,
            measured,
            information,
        });
        sources.push(Source::Constraint(c));
    }
    (observations, sources)
}

/// One rest of an antenna on a station of the joint problem: the station's index there,
/// the antenna's mean and the epochs it is the mean of.
type Rest<'a> = (usize, &'a AntennaMean, &'a [Epoch<3>]);

/// Each antenna's positions on stations of the problem at its lever arm (on the grid,
/// relative to `origin`): one series per antenna ([`series`]), or with
/// `independent_rests` each rest's mean alone; then each heading.
fn gnss_observations<'a>(
    setup: &JointSetup<'a>,
    index: &HashMap<u32, usize>,
    k: &[f64],
    origin: Vector2<f64>,
) -> (Vec<Observation>, Vec<Source<'a>>) {
    let f = setup.frame;
    let mut observations = Vec::new();
    let mut sources = Vec::new();
    let lever = |p: &AntennaMean, i: usize| {
        let l = f.lever(&p.antenna);
        Vector2::new(l[0], l[1]) * k[i]
    };
    // Each antenna's rests on the problem's stations, in time order.
    let mut by_antenna: BTreeMap<&str, Vec<Rest>> = BTreeMap::new();
    for (p, epochs) in f.positions.iter().zip(&f.rest_epochs) {
        if let (Some(&i), false) = (index.get(&p.station), epochs.is_empty()) {
            by_antenna
                .entry(p.antenna.as_str())
                .or_default()
                .push((i, p, epochs.as_slice()));
        }
    }
    for rests in by_antenna.values_mut() {
        rests.sort_by_key(|(_, _, epochs)| epochs[0].stamp_ns);
        if f.params.independent_rests {
            for &(i, p, _) in rests.iter() {
                let Some(information) = cov2(&p.covariance).try_inverse() else {
                    continue;
                };
                observations.push(Observation::LeverArm {
                    pose: i,
                    lever: lever(p, i),
                    measured: Vector2::new(p.x, p.y) - origin,
                    information,
                });
                sources.push(Source::Antenna(p));
            }
            continue;
        }
        let epochs: Vec<&[Epoch<3>]> = rests.iter().map(|r| r.2).collect();
        let w = series::whitened(&epochs, f.params.positions.correlation_s, &origin);
        for (r, &(i, p, _)) in rests.iter().enumerate() {
            if r > 0
                && let Some(link) = &w.links[r - 1]
            {
                let (h, q, _) = rests[link.from];
                observations.push(Observation::LeverArmLink {
                    from: h,
                    to: i,
                    lever_from: lever(q, h),
                    lever_to: lever(p, i),
                    transition: link.transition,
                    measured: link.measured,
                    information: link.information,
                });
                sources.push(Source::AntennaLink { from: q, to: p });
            }
            if let Some(own) = &w.own[r] {
                observations.push(Observation::LeverArm {
                    pose: i,
                    lever: lever(p, i),
                    measured: own.measured,
                    information: own.information,
                });
                sources.push(Source::Antenna(p));
            }
        }
    }
    for h in setup.headings {
        let Some(&i) = index.get(&h.station) else {
            continue;
        };
        observations.push(Observation::Heading {
            pose: i,
            measured: h.theta,
            information: 1.0 / (h.sigma * h.sigma),
        });
        sources.push(Source::Heading(h));
    }
    (observations, sources)
}

/// The joint adjustment of the constraints, antennas and headings, with each GNSS
/// observation's residual and the poses in the grid.
fn joint(setup: &JointSetup) -> Result<Option<JointReport>> {
    let Some(joint) = joint_problem(setup)? else {
        return Ok(None);
    };
    let outcome = adjust::solve(&joint.problem, &setup.frame.params.adjust)?;
    let (poses, residuals, walls) = if setup.frame.params.walls {
        let w = walls_adjustment(setup, &joint, &outcome)?;
        let stats: Vec<(usize, &ObservationStats)> =
            w.pose_observations.iter().map(|(k, s)| (*k, s)).collect();
        // No scan constraint is in it: a pose's covariance is the adjustment's own.
        let covariances: Vec<Matrix3<f64>> = w
            .covariances
            .iter()
            .map(|c| Matrix3::from_row_slice(c))
            .collect();
        let poses = joint_poses(setup, &joint, &w.poses, &covariances);
        let residuals = gnss_residuals(setup, &joint, &w.poses, &stats);
        (poses, residuals, Some(w))
    } else {
        let stats: Vec<(usize, &ObservationStats)> =
            outcome.observations.iter().enumerate().collect();
        // The frame is the absolute observations': each pose carries its own scan's error.
        let covariances: Vec<Matrix3<f64>> = outcome
            .poses
            .iter()
            .zip(&outcome.covariances)
            .zip(&joint.scan)
            .map(|((p, c), own)| {
                Matrix3::from_row_slice(c) + adjust::scans::pose_covariance(p, own, None)
            })
            .collect();
        let poses = joint_poses(setup, &joint, &outcome.poses, &covariances);
        let residuals = gnss_residuals(setup, &joint, &outcome.poses, &stats);
        (poses, residuals, None)
    };
    Ok(Some(JointReport {
        adjustment: outcome,
        origin: [joint.origin.x, joint.origin.y],
        residuals,
        observed: joint.sources.iter().map(Source::observed).collect(),
        poses,
        walls,
    }))
}

/// The joint problem's poses (reduced by its origin) and covariances as records in the CRS.
fn joint_poses(
    setup: &JointSetup,
    joint: &JointProblem,
    poses: &[Xyt],
    covariances: &[Matrix3<f64>],
) -> Vec<PoseRecord> {
    let origin = joint.origin;
    joint
        .stations
        .iter()
        .zip(poses.iter().zip(covariances))
        .map(|(s, (p, c))| {
            record(
                s,
                &setup.frame.crs,
                [p[0] + origin.x, p[1] + origin.y, p[2]],
                c,
            )
        })
        .collect()
}

/// Each GNSS observation's residual at `poses` with its statistics (`stats`: by index into
/// the joint problem's observations; those without are left out).
fn gnss_residuals(
    setup: &JointSetup,
    joint: &JointProblem,
    poses: &[Xyt],
    stats: &[(usize, &ObservationStats)],
) -> Vec<Residual> {
    let mut residuals = Vec::new();
    for &(k, st) in stats {
        let r = joint.problem.observations[k].residual(poses);
        let (station, observation, v, normalized) = match &joint.sources[k] {
            Source::Constraint(_) => continue,
            Source::Antenna(p) => {
                // Against the rest's mean, whatever the observation's own measured value.
                let Observation::LeverArm { measured, .. } = &joint.problem.observations[k] else {
                    continue;
                };
                let at = Vector2::new(r.x, r.y) + measured + joint.origin;
                let v = at - Vector2::new(p.x, p.y);
                (
                    p.station,
                    p.antenna.clone(),
                    [v.x, v.y],
                    mahalanobis(&v, &cov2(&p.covariance)),
                )
            }
            Source::AntennaLink { to, .. } => {
                let o = &joint.problem.observations[k];
                (
                    to.station,
                    format!("link:{}", to.antenna),
                    [r.x, r.y],
                    o.chi2(poses).sqrt(),
                )
            }
            Source::Heading(h) => (
                h.station,
                format!("heading:{}", h.antenna),
                [r.x, 0.0],
                (r.x / h.sigma).abs(),
            ),
        };
        residuals.push(Residual {
            station,
            name: setup.frame.station_name(station),
            observation,
            v,
            normalized,
            w: st.w,
            redundancy: Some(st.redundancy),
            rejected: st.rejected,
        });
    }
    residuals
}

/// The joint adjustment again with the walls as unknowns ([`lines::adjust`]): each
/// station's segments, on the grid, observe the faces they lie on, grouped at the
/// constraints' joint solution `outcome`; the scan constraints stay out (the segments are
/// what they were made of), odometry, antennas and headings join, and the antennas and
/// headings give the frame. Its other observations are numbered as the joint problem's.
///
/// # Errors
/// As [`lines::adjust`], in `georef`'s name.
fn walls_adjustment(
    setup: &JointSetup,
    joint: &JointProblem,
    outcome: &adjust::Outcome,
) -> Result<lines::Outcome> {
    let initial: Vec<PoseRecord> = joint
        .stations
        .iter()
        .zip(outcome.poses.iter().zip(&outcome.covariances))
        .map(|(s, (p, c))| record(s, &setup.frame.crs, *p, &Matrix3::from_row_slice(c)))
        .collect();
    let features: Vec<Features> = joint
        .stations
        .iter()
        .zip(&joint.scale)
        .filter_map(|(s, &k)| {
            crate::model::features::of_station(setup.frame.input.features, s.id)
                .map(|f| f.scaled(k))
        })
        .collect();
    let others: Vec<(usize, Observation)> = joint
        .problem
        .observations
        .iter()
        .zip(&joint.sources)
        .enumerate()
        .filter(
            |(_, (_, source))| !matches!(source, Source::Constraint(c) if c.correspondences > 0),
        )
        .map(|(k, (o, _))| (k, o.clone()))
        .collect();
    let params = lines::Params {
        snooping: setup.frame.params.adjust.snooping,
        ..lines::Params::default()
    };
    lines::adjust(&initial, &features, &others, None, &params)
        .map_err(|e| e.for_stage("georef").with_hint("run without --walls"))
}

#[cfg(test)]
mod tests {
    use crate::algo::georef::pooled_spread;
    use crate::model::GnssHeading;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn the_heading_sigma_is_the_receivers_from_every_rest() {
        // 60 rests of 10 epochs, σ 0.1°, some of them across north.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let noise = Normal::new(0.0, 0.1).unwrap();
        let rests: Vec<Vec<GnssHeading>> = (0..60)
            .map(|r| {
                let truth: f64 = if r % 3 == 0 {
                    359.98
                } else {
                    rng.random_range(0.0..360.0)
                };
                (0..10)
                    .map(|k| GnssHeading {
                        stamp_ns: (r * 100 + k) * 1_000_000_000,
                        antenna: "scanner".into(),
                        heading_deg: (truth + noise.sample(&mut rng)).rem_euclid(360.0),
                        sigma_deg: None,
                        sentence: "HDT".into(),
                    })
                    .collect()
            })
            .collect();
        let refs: Vec<Vec<&GnssHeading>> = rests.iter().map(|r| r.iter().collect()).collect();
        let sigma = pooled_spread(refs.iter().map(Vec::as_slice)).to_degrees();
        // 600 deviations: the MAD's σ is uncertain by about 5 %.
        assert!((sigma - 0.1).abs() < 0.015, "{sigma}");
    }
}
