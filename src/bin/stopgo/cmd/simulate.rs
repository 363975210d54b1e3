//! `stopgo simulate`: write a simulated survey's raw logs and ground truth into a folder.

use crate::Outcome;
use crate::cli::{Bounds, Context, FINITE, POSITIVE, PROBABILITY};
use anyhow::{Context as _, bail};
use clap::Args;
use std::path::PathBuf;
use stopgo::algo::simulate::gnss::{GNSS_PRESETS, GnssModel};
use stopgo::algo::simulate::laser::{LASER_PRESETS, LaserModel};
use stopgo::algo::simulate::motion::OdometryModel;
use stopgo::algo::simulate::scene::SceneParams;
use stopgo::algo::simulate::{Antenna, Params};
use stopgo::report::simulation::Formats;
use stopgo::stage;
use stopgo::stage::simulate::{Scene, Stations};

#[derive(Args)]
#[command(
    args_override_self = true,
    after_help = "Laser presets (--laser):\n  \
    bosch-3600  3600 beams over 360°, 0.05–7.5 m, σ = 2 mm (seed 001's prototype), 1 s a sweep\n  \
    urg-04lx    682 beams over 240°, 0.02–5.6 m, σ = 10 mm (Hokuyo URG-04LX), 0.1 s\n  \
    utm-30lx    1081 beams over 270°, 0.1–30 m, σ = 30 mm (Hokuyo UTM-30LX), 0.025 s\n\
GNSS presets (--gnss): rtk-fixed (σ_EN 10 mm, σ_U 20 mm), rtk-float (0.15 m), dgps (0.5 m),\n  \
    single (2.5 m), none; errors are Gauss-Markov with a 30 s correlation time, 1 Hz.\n\
Outputs in DIR: laser.clf (CARMEN), laser.scip (SCIP 2.0 replies), gnss-<antenna>.nmea\n  \
    (GGA, GST, RMC, HDT), truth-poses.csv, control.gsi (GSI-16), control.csv,\n  \
    perimeter.geojson, world.geojson. The same --seed gives the same bytes.\n\n\
Examples:\n  \
    stopgo simulate --world yard.geojson --stations stations.csv --laser utm-30lx \\\n      \
    --gnss rtk-fixed --arm 3 -o yard/\n  \
    stopgo simulate --world rooms.geojson --path path.csv --spacing 1.7 --laser bosch-3600 \\\n      \
    --odometry robot --seed 7 -o interior/"
)]
pub struct SimulateArgs {
    /// The world: GeoJSON walls (LineString/Polygon) and obstacles (Point + radius).
    #[arg(long, required_unless_present = "scene")]
    pub world: Option<PathBuf>,
    /// Draw a random floor plan and its stations instead of reading them: rooms split from
    /// a rectangle, thick walls with doorways, a pillar, furniture; stations placed by hand
    /// room by room at any heading. Writes world.geojson and stations.csv too.
    #[arg(long, conflicts_with_all = ["world", "path"])]
    pub scene: bool,
    /// Seed of the --scene plan (--seed draws the instruments' noise).
    #[arg(long, default_value_t = 1, requires = "scene")]
    pub scene_seed: u64,
    /// Rooms of the --scene plan.
    #[arg(long, default_value_t = SceneParams::default().rooms, requires = "scene")]
    pub rooms: usize,
    /// Floor area of the --scene plan, m².
    #[arg(value_parser = Bounds::closed(10.0, 1e6), long, default_value_t = SceneParams::default().area_m2, requires = "scene")]
    pub area: f64,
    /// CRS of the world's coordinates (overrides its `crs` member), e.g. EPSG:32633; with
    /// --scene, the CRS --origin places the plan in.
    #[arg(long)]
    pub crs: Option<String>,
    /// Grid coordinates E,N of the --scene plan's origin in --crs, m.
    #[arg(long, value_name = "E,N", value_parser = grid_point, requires_all = ["scene", "crs"], conflicts_with_all = ["stations", "path"])]
    pub origin: Option<[f64; 2]>,
    /// Station list: CSV `name,x,y,heading_deg[,dwell_s]`.
    #[arg(long, conflicts_with = "path")]
    pub stations: Option<PathBuf>,
    /// Or a path (CSV `x,y` waypoints) with stations every --spacing metres.
    #[arg(long, requires = "spacing")]
    pub path: Option<PathBuf>,
    /// Station spacing along --path, m.
    #[arg(value_parser = Bounds::closed(0.01, f64::MAX), long)]
    pub spacing: Option<f64>,
    /// Rest at each station when the list gives none, s.
    #[arg(value_parser = POSITIVE, long, default_value_t = 10.0)]
    pub dwell: f64,
    /// Laser preset.
    #[arg(long, default_value = "bosch-3600", value_parser = clap::builder::PossibleValuesParser::new(LASER_PRESETS))]
    pub laser: String,
    /// Override the preset's beams: this many, evenly over --fov.
    #[arg(long, requires = "fov")]
    pub beams: Option<u32>,
    /// Field of view of --beams, degrees (360: a full turn).
    #[arg(value_parser = Bounds::above(0.0, 360.0), long, requires = "beams")]
    pub fov: Option<f64>,
    /// Override the preset's longest range, m.
    #[arg(value_parser = POSITIVE, long)]
    pub range_max: Option<f64>,
    /// Override the preset's range σ, m.
    #[arg(value_parser = Bounds::closed(0.0, 1.0), long)]
    pub sigma: Option<f64>,
    /// Override the preset's dropout probability.
    #[arg(value_parser = PROBABILITY, long)]
    pub dropout: Option<f64>,
    /// Override the preset's mixed-pixel probability at range jumps.
    #[arg(value_parser = PROBABILITY, long)]
    pub mixed_pixel: Option<f64>,
    /// Sweeps recorded per station.
    #[arg(long, default_value_t = 3)]
    pub sweeps: u32,
    /// GNSS preset, or `none`.
    #[arg(long, default_value = "none")]
    pub gnss: String,
    /// An antenna and its lever arm in the scanner frame, NAME=x,y,z (m); repeatable.
    #[arg(long = "antenna", value_name = "NAME=X,Y,Z")]
    pub antennas: Vec<String>,
    /// Shorthand: antenna `scanner` at 0,0,0.25 and `target` at ARM,0,0.25 (seed 000).
    #[arg(value_parser = POSITIVE, long, value_name = "M", conflicts_with = "antennas")]
    pub arm: Option<f64>,
    /// Write HDT headings from the first two antennas.
    #[arg(long)]
    pub heading: bool,
    /// Probability of an undetected multipath epoch (10σ error).
    #[arg(value_parser = PROBABILITY, long, default_value_t = 0.0)]
    pub outlier_prob: f64,
    /// Probability of an RTK-float epoch.
    #[arg(value_parser = PROBABILITY, long, default_value_t = 0.0)]
    pub float_prob: f64,
    /// `none` (hand-pushed trolley) or `robot` (wheel odometry with systematic errors).
    #[arg(long, default_value = "none", value_parser = ["none", "robot"])]
    pub odometry: String,
    /// Ellipsoidal height of the ground, m.
    #[arg(value_parser = FINITE, long, default_value_t = 0.0)]
    pub ground_height: f64,
    /// Total-station set-up X,Y (repeatable); default: chosen among the stations.
    #[arg(long = "ts-setup", value_name = "X,Y")]
    pub ts_setups: Vec<String>,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Files to write (comma-separated): clf, scip, nmea, truth.
    #[arg(long, default_value = "clf,scip,nmea,truth", value_delimiter = ',')]
    pub formats: Vec<String>,
    /// Gzip the laser logs.
    #[arg(long)]
    pub gzip: bool,
    /// Output folder (created if missing).
    #[arg(short, long)]
    pub output: PathBuf,
}

/// Two finite numbers `E,N`, grid metres.
fn grid_point(s: &str) -> Result<[f64; 2], String> {
    match s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<Vec<f64>, _>>()
        .as_deref()
    {
        Ok(&[e, n]) if e.is_finite() && n.is_finite() => Ok([e, n]),
        _ => Err(format!(
            "expected E,N, two finite numbers (grid metres), found `{s}`"
        )),
    }
}

fn numbers(s: &str, n: usize, what: &str) -> anyhow::Result<Vec<f64>> {
    let v: Result<Vec<f64>, _> = s.split(',').map(|x| x.trim().parse::<f64>()).collect();
    match v {
        Ok(v) if v.len() == n && v.iter().all(|x| x.is_finite()) => Ok(v),
        _ => bail!("{what}: expected {n} comma-separated numbers, found `{s}`"),
    }
}

pub fn run(ctx: &Context, a: SimulateArgs) -> anyhow::Result<Outcome> {
    let params = stage::simulate::Params {
        scene: match &a.world {
            Some(path) => Scene::World {
                path: path.clone(),
                crs: a.crs.clone(),
            },
            None => Scene::Generated {
                seed: a.scene_seed,
                params: SceneParams {
                    rooms: a.rooms,
                    area_m2: a.area,
                    ..SceneParams::default()
                },
                placed: match (&a.crs, a.origin) {
                    (Some(crs), Some(origin)) => Some((crs.clone(), origin)),
                    (Some(_), None) => bail!(
                        "--scene --crs: give the plan's place in the CRS with --origin E,N (grid metres)"
                    ),
                    (None, _) => None,
                },
            },
        },
        stations: match (&a.stations, &a.path) {
            (Some(p), _) => Some(Stations::File(p.clone())),
            (None, Some(p)) => Some(Stations::Along {
                path: p.clone(),
                spacing: a.spacing.unwrap_or(1.0),
            }),
            (None, None) => None,
        },
        dwell_s: a.dwell,
        simulation: params(&a, laser(&a)?)?,
        formats: formats(&a)?,
        output: a.output.clone(),
    };
    let sim = stage::simulate::simulate(&params)?;
    ctx.info(&format!(
        "{} stations, {} sweeps, {} GNSS epochs, {} control points → {}",
        sim.stations,
        sim.sweeps,
        sim.gnss_epochs,
        sim.control_points,
        a.output.display()
    ));
    Ok(Outcome::Ok)
}

/// The laser preset with the command line's overrides.
fn laser(a: &SimulateArgs) -> anyhow::Result<LaserModel> {
    let mut laser = LaserModel::preset(&a.laser).context("laser preset")?;
    if let (Some(beams), Some(fov)) = (a.beams, a.fov) {
        laser = laser
            .with_layout(beams, fov)
            .map_err(|e| anyhow::anyhow!("--beams/--fov: {e}"))?;
    }
    laser.range_max = a.range_max.unwrap_or(laser.range_max);
    laser.sigma = a.sigma.unwrap_or(laser.sigma);
    laser.dropout_prob = a.dropout.unwrap_or(laser.dropout_prob);
    laser.mixed_pixel_prob = a.mixed_pixel.unwrap_or(laser.mixed_pixel_prob);
    Ok(laser)
}

/// The simulation's parameters: sweeps, seed, GNSS, antennas, odometry, total station.
fn params(a: &SimulateArgs, laser: LaserModel) -> anyhow::Result<Params> {
    let mut params = Params::new(laser);
    params.sweeps_per_station = a.sweeps;
    params.seed = a.seed;
    params.ground_height_m = a.ground_height;
    params.heading = a.heading;
    params.gnss = match a.gnss.as_str() {
        "none" => None,
        name => {
            let mut g = GnssModel::preset(name).with_context(|| {
                format!(
                    "--gnss {name}: expected none or one of {}",
                    GNSS_PRESETS.join(", ")
                )
            })?;
            g.outlier_prob = a.outlier_prob;
            g.float_prob = a.float_prob;
            Some(g)
        }
    };
    params.antennas = match a.arm {
        Some(arm) => vec![
            Antenna {
                name: "scanner".into(),
                lever_arm: [0.0, 0.0, 0.25],
            },
            Antenna {
                name: "target".into(),
                lever_arm: [arm, 0.0, 0.25],
            },
        ],
        None => a
            .antennas
            .iter()
            .map(|s| {
                let (name, xyz) = s
                    .split_once('=')
                    .with_context(|| format!("--antenna {s}: expected NAME=X,Y,Z"))?;
                let v = numbers(xyz, 3, "--antenna")?;
                Ok(Antenna {
                    name: name.to_string(),
                    lever_arm: [v[0], v[1], v[2]],
                })
            })
            .collect::<anyhow::Result<_>>()?,
    };
    if params.gnss.is_some() && params.antennas.is_empty() {
        params.antennas.push(Antenna {
            name: "scanner".into(),
            lever_arm: [0.0, 0.0, 0.25],
        });
    }
    if a.odometry == "robot" {
        params.odometry = Some(OdometryModel::default());
        params.motion.speed_mps = 0.3;
    }
    params.total_station.setups = a
        .ts_setups
        .iter()
        .map(|s| numbers(s, 2, "--ts-setup").map(|v| [v[0], v[1]]))
        .collect::<anyhow::Result<_>>()?;
    Ok(params)
}

/// Which raw logs to write.
fn formats(a: &SimulateArgs) -> anyhow::Result<Formats> {
    let mut formats = Formats {
        gzip: a.gzip,
        ..Formats::default()
    };
    for f in [
        &mut formats.carmen,
        &mut formats.scip,
        &mut formats.nmea,
        &mut formats.truth,
    ] {
        *f = false;
    }
    for f in &a.formats {
        match f.as_str() {
            "clf" => formats.carmen = true,
            "scip" => formats.scip = true,
            "nmea" => formats.nmea = true,
            "truth" => formats.truth = true,
            other => bail!("--formats: unknown `{other}`, expected clf, scip, nmea, truth"),
        }
    }
    Ok(formats)
}
