//! `stopgo simulate`: a survey with exact ground truth, from a world, a list of stations and
//! instrument models. It is reproducible from its seed and is what the tests and the sample
//! surveys are made of; it also lets a surveyor plan a campaign (arm length, scanner,
//! number of stations) before going out.

pub mod gnss;
pub mod laser;
pub mod motion;
pub mod scene;
pub mod total_station;
pub mod world;

use crate::error::{Error, Result};
use crate::geo::Projection;
use crate::model::world::{StationPlan, World};
use crate::model::{Pose2, time};
use gnss::{ErrorProcess, GnssModel};
use laser::LaserModel;
use motion::{MotionParams, OdometryModel, Trajectory};
use nalgebra::{Point2, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use total_station::{TotalStationModel, TsObservation};

/// A GNSS antenna on the trolley.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Antenna {
    pub name: String,
    /// Lever arm in the scanner frame (x forward, y left, z up), m.
    pub lever_arm: [f64; 3],
}

/// Everything that defines a simulated survey besides the world and the stations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Params {
    pub laser: LaserModel,
    /// Sweeps recorded at each station.
    pub sweeps_per_station: u32,
    /// `None`: no GNSS (indoors).
    pub gnss: Option<GnssModel>,
    pub antennas: Vec<Antenna>,
    /// Write HDT headings from the first two antennas (a dual-antenna receiver).
    pub heading: bool,
    /// `None`: a hand-pushed trolley without odometry.
    pub odometry: Option<OdometryModel>,
    pub motion: MotionParams,
    pub total_station: TotalStationModel,
    /// σ of each perimeter vertex (RTK), m.
    pub perimeter_sigma: f64,
    /// Ellipsoidal height of the ground, m.
    pub ground_height_m: f64,
    /// Start of the recording, Unix seconds (UTC).
    pub start_unix_s: f64,
    pub seed: u64,
}

impl Params {
    /// Defaults for a laser preset: 3 sweeps per station, no GNSS, no odometry.
    pub fn new(laser: LaserModel) -> Self {
        Params {
            laser,
            sweeps_per_station: 3,
            gnss: None,
            antennas: Vec::new(),
            heading: false,
            odometry: None,
            motion: MotionParams::default(),
            total_station: TotalStationModel::default(),
            perimeter_sigma: 0.010,
            ground_height_m: 0.0,
            // 2024-05-14T09:00:00Z
            start_unix_s: 1_715_677_200.0,
            seed: 1,
        }
    }
}

/// One recorded sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    pub station: usize,
    pub stamp_ns: u64,
    /// Measured ranges, m (0 = no return).
    pub ranges: Vec<f64>,
    /// The robot's odometry pose at the sweep (identity without odometry).
    pub odometry: Pose2,
}

/// One GNSS epoch of one antenna, as the receiver reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct Epoch {
    pub stamp_ns: u64,
    pub latitude: f64,
    pub longitude: f64,
    /// Ellipsoidal height, m.
    pub height: f64,
    pub quality: u8,
    pub satellites: u32,
    pub hdop: f64,
    pub sigma_h: f64,
    pub sigma_v: f64,
    /// Made an outlier or a float epoch on purpose (truth, not in the NMEA).
    pub outlier: bool,
}

/// The epochs of one antenna.
#[derive(Debug, Clone, PartialEq)]
pub struct AntennaLog {
    pub antenna: Antenna,
    pub epochs: Vec<Epoch>,
}

/// The true state of each station.
#[derive(Debug, Clone, PartialEq)]
pub struct StationTruth {
    pub name: String,
    pub pose: Pose2,
    pub start_ns: u64,
    pub end_ns: u64,
}

/// A simulated survey: what the instruments recorded, and the truth.
#[derive(Debug, Clone)]
pub struct Simulation {
    pub params: Params,
    /// The world's CRS, `None` for a local frame.
    pub crs: Option<String>,
    pub stations: Vec<StationTruth>,
    pub sweeps: Vec<Sweep>,
    pub gnss: Vec<AntennaLog>,
    /// True heading (deg, clockwise from north) from the dual-antenna receiver.
    pub headings: Vec<(u64, f64)>,
    /// The robot's odometry (time ns, pose); empty for a hand-pushed trolley.
    pub odometry: Vec<(u64, Pose2)>,
    pub control: Vec<TsObservation>,
    /// Measured perimeter vertices (id, x, y).
    pub perimeter: Vec<(String, f64, f64)>,
}

/// Ground → grid scale at a point: 1 in a local frame, PROJ's point scale factor in a CRS.
fn scale_at(projection: Option<&Projection>, p: &Point2<f64>) -> Result<f64> {
    match projection {
        Some(proj) => Ok(proj.factors(p.x, p.y)?.0),
        None => Ok(1.0),
    }
}

/// The world's projection (for grid scale factors and GNSS), once the inputs are known to
/// make a simulation: stations, a CRS where GNSS is asked for, rests long enough for the
/// sweeps.
fn checked_projection(
    world: &World,
    stations: &[StationPlan],
    params: &Params,
) -> Result<Option<Projection>> {
    if stations.is_empty() {
        return Err(Error::data("simulate", "the world has no stations"));
    }
    let projection = world.crs.as_deref().map(Projection::new).transpose()?;
    if params.gnss.is_some() && projection.is_none() {
        return Err(Error::data(
            "simulate",
            "GNSS needs a world in a projected CRS: give --crs or a `crs` member in the world",
        ));
    }
    let sweep_time = 0.5 + f64::from(params.sweeps_per_station) * params.laser.sweep_period_s;
    if let Some(s) = stations.iter().find(|s| s.dwell_s < sweep_time) {
        return Err(Error::data(
            "simulate",
            format!(
                "station {}: a rest of {} s is too short for {} sweeps of {} s",
                s.name, s.dwell_s, params.sweeps_per_station, params.laser.sweep_period_s
            ),
        ));
    }
    Ok(projection)
}

/// Runs the simulation.
///
/// # Errors
/// When GNSS is asked for in a world without a CRS, the CRS is unknown to PROJ, or a
/// station's rest is too short for its sweeps.
pub fn simulate(world: &World, stations: &[StationPlan], params: &Params) -> Result<Simulation> {
    let projection = checked_projection(world, stations, params)?;
    let laser = &params.laser;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let traj = Trajectory::plan(stations, &params.motion, params.start_unix_s);
    let span = traj.span();
    let odometry = match &params.odometry {
        Some(m) => m.integrate(&traj, span, &mut rng),
        None => Vec::new(),
    };
    let odometry_at = |t: f64| -> Pose2 {
        if odometry.is_empty() {
            return Pose2::identity();
        }
        let i = odometry.partition_point(|o| o.0 <= t).saturating_sub(1);
        odometry[i].1
    };
    let layout = laser.layout();
    let mut truth = Vec::with_capacity(stations.len());
    let mut sweeps = Vec::new();
    for (i, (plan, &(rest0, rest1))) in stations.iter().zip(&traj.rests).enumerate() {
        // Laser ranges are ground distances; the world is drawn in grid coordinates.
        let k = scale_at(
            projection.as_ref(),
            &Point2::from(plan.pose.translation.vector),
        )?;
        let exact: Vec<f64> = world
            .cast(&plan.pose, &layout)
            .into_iter()
            .map(|r| r / k)
            .collect();
        // Sweeps spread over the rest, so the station's time interval is the rest's.
        let n = params.sweeps_per_station;
        let spread = if n > 1 {
            (rest1 - rest0 - 1.0 - laser.sweep_period_s) / f64::from(n - 1)
        } else {
            0.0
        };
        for s in 0..n {
            let t = rest0 + 0.5 + f64::from(s) * spread.max(laser.sweep_period_s);
            sweeps.push(Sweep {
                station: i,
                stamp_ns: time::from_seconds(t),
                ranges: laser.sweep(&exact, &mut rng),
                odometry: odometry_at(t),
            });
        }
        truth.push(StationTruth {
            name: plan.name.clone(),
            pose: plan.pose,
            start_ns: time::from_seconds(rest0),
            end_ns: time::from_seconds(rest1),
        });
    }
    let (gnss, headings) = match (&params.gnss, &projection) {
        (Some(model), Some(proj)) => simulate_gnss(&traj, span, model, params, proj, &mut rng)?,
        _ => (Vec::new(), Vec::new()),
    };
    let control = params
        .total_station
        .observe(world, stations, projection.as_ref(), &mut rng)?;
    let perimeter = world
        .perimeter
        .iter()
        .map(|(id, p)| {
            let (dx, dy) = gaussian_pair(&mut rng, params.perimeter_sigma);
            (id.clone(), p.x + dx, p.y + dy)
        })
        .collect();
    Ok(Simulation {
        params: params.clone(),
        crs: world.crs.clone(),
        stations: truth,
        sweeps,
        gnss,
        headings,
        odometry: odometry
            .into_iter()
            .map(|(t, p)| (time::from_seconds(t), p))
            .collect(),
        control,
        perimeter,
    })
}

fn gaussian_pair(rng: &mut ChaCha8Rng, sigma: f64) -> (f64, f64) {
    use rand_distr::{Distribution, StandardNormal};
    let a: f64 = StandardNormal.sample(rng);
    let b: f64 = StandardNormal.sample(rng);
    (sigma * a, sigma * b)
}

/// WGS 84 radii of curvature (meridian, prime vertical) at latitude φ (deg), m.
pub fn radii(lat_deg: f64) -> (f64, f64) {
    let a = 6_378_137.0_f64;
    let f = 1.0 / 298.257_223_563;
    let e2 = f * (2.0 - f);
    let s = lat_deg.to_radians().sin();
    let w = (1.0 - e2 * s * s).sqrt();
    (a * (1.0 - e2) / w.powi(3), a / w)
}

type GnssOutput = (Vec<AntennaLog>, Vec<(u64, f64)>);

fn simulate_gnss(
    traj: &Trajectory,
    (t0, t1): (f64, f64),
    model: &GnssModel,
    params: &Params,
    proj: &Projection,
    rng: &mut ChaCha8Rng,
) -> Result<GnssOutput> {
    let dt = 1.0 / model.rate_hz;
    // Receivers report on whole multiples of their interval.
    let first = (t0 / dt).ceil() as i64;
    let last = (t1 / dt).floor() as i64;
    let mut logs: Vec<AntennaLog> = params
        .antennas
        .iter()
        .map(|a| AntennaLog {
            antenna: a.clone(),
            epochs: Vec::new(),
        })
        .collect();
    let mut processes: Vec<ErrorProcess> = logs.iter().map(|_| ErrorProcess::new()).collect();
    let mut headings = Vec::new();
    for e in first..=last {
        let t = e as f64 * dt;
        let pose = traj.pose_at(t);
        let k = scale_at(Some(proj), &Point2::from(pose.translation.vector))?;
        let mut true_geo = Vec::with_capacity(logs.len());
        for (log, process) in logs.iter_mut().zip(&mut processes) {
            let l = &log.antenna.lever_arm;
            // A lever arm of l ground metres spans k·l grid metres.
            let p = pose * Point2::new(k * l[0], k * l[1]);
            let (lat, lon) = proj.to_geographic(p.x, p.y)?;
            true_geo.push((lat, lon));
            let err = process.next(model, dt, rng);
            let (m, n) = radii(lat);
            log.epochs.push(Epoch {
                stamp_ns: time::from_seconds(t),
                latitude: lat + (err.enu[1] / m).to_degrees(),
                longitude: lon + (err.enu[0] / (n * lat.to_radians().cos())).to_degrees(),
                height: params.ground_height_m + l[2] + err.enu[2],
                quality: err.quality,
                satellites: model.satellites,
                hdop: model.hdop,
                sigma_h: err.reported_sigma_h,
                sigma_v: err.reported_sigma_v,
                outlier: err.outlier,
            });
        }
        if params.heading && true_geo.len() >= 2 {
            let (lat1, lon1) = true_geo[0];
            let (lat2, lon2) = true_geo[1];
            let (m, n) = radii(lat1);
            let de = (lon2 - lon1).to_radians() * n * lat1.to_radians().cos();
            let dn = (lat2 - lat1).to_radians() * m;
            let baseline = de.hypot(dn);
            let (noise, _) = gaussian_pair(rng, model.baseline_sigma / baseline.max(1e-3));
            let az = (de.atan2(dn) + noise).to_degrees().rem_euclid(360.0);
            headings.push((time::from_seconds(t), az));
        }
    }
    Ok((logs, headings))
}

/// Points along a polyline every `spacing` m, heading along the line: stations on a path.
pub fn stations_along(
    waypoints: &[Point2<f64>],
    spacing: f64,
    dwell_s: f64,
) -> Result<Vec<StationPlan>> {
    if waypoints.len() < 2 || spacing <= 0.0 {
        return Err(Error::data(
            "simulate",
            "a path needs two or more waypoints and a positive spacing",
        ));
    }
    let mut out = Vec::new();
    let mut carry = 0.0; // distance into the current leg of the next station
    for w in waypoints.windows(2) {
        let v: Vector2<f64> = w[1] - w[0];
        let len = v.norm();
        if len < 1e-12 {
            continue;
        }
        let heading = v.y.atan2(v.x);
        let mut s = carry;
        while s < len - 1e-9 {
            let p = w[0] + v * (s / len);
            out.push(StationPlan {
                name: format!("S{:03}", out.len() + 1),
                pose: crate::model::pose2(p.x, p.y, heading),
                dwell_s,
            });
            s += spacing;
        }
        carry = s - len;
    }
    Ok(out)
}
