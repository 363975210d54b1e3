//! `simulate`: a world (read, or a generated scene), its stations and the instruments'
//! models → the raw logs and ground truth a field day would leave, in one folder.

use crate::algo::simulate::scene::{SceneParams, generate};
use crate::algo::simulate::{self, stations_along};
use crate::error::{Error, Result};
use crate::io::Files;
use crate::io::path::write_files_atomic;
use crate::io::text::read_text;
use crate::io::world::{parse_stations, parse_waypoints, parse_world, stations_csv, world_geojson};
use crate::model::world::{StationPlan, World};
use crate::report::simulation::{Formats, files};
use std::path::{Path, PathBuf};

/// Where the world comes from.
#[derive(Debug, Clone)]
pub enum Scene {
    /// A world file (GeoJSON walls), in `crs` when given.
    World { path: PathBuf, crs: Option<String> },
    /// A generated floor plan; its stations come with it. With `placed` (a CRS and the
    /// grid coordinates of the plan's origin in it) it is moved there, so that GNSS can
    /// be simulated over it.
    Generated {
        seed: u64,
        params: SceneParams,
        placed: Option<(String, [f64; 2])>,
    },
}

/// Where the stations come from, when not from a generated scene.
#[derive(Debug, Clone)]
pub enum Stations {
    /// A station file.
    File(PathBuf),
    /// Stations every `spacing` m along the waypoints of a path file.
    Along { path: PathBuf, spacing: f64 },
}

/// Everything a simulation needs, and the folder its files go to.
#[derive(Debug, Clone)]
pub struct Params {
    pub scene: Scene,
    pub stations: Option<Stations>,
    /// Rest at each station, s.
    pub dwell_s: f64,
    pub simulation: simulate::Params,
    pub formats: Formats,
    pub output: PathBuf,
}

/// What was written, for the command to say.
pub struct Simulated {
    pub stations: usize,
    pub sweeps: usize,
    pub gnss_epochs: usize,
    pub control_points: usize,
}

/// Simulates the survey and writes its files into `params.output`, all or none.
///
/// # Errors
/// A world or station file that does not read, a scene that cannot be generated, no
/// stations, a simulation the models refuse, or files that cannot be written.
pub fn simulate(params: &Params) -> Result<Simulated> {
    let (world, world_text, stations, mut out) = world_and_stations(params)?;
    let sim = simulate::simulate(&world, &stations, &params.simulation)?;
    let mut written = files(&sim, &world_text, params.formats)?;
    written.append(&mut out);
    let paths: Vec<(PathBuf, &[u8])> = written
        .iter()
        .map(|(name, bytes)| (params.output.join(name), bytes.as_slice()))
        .collect();
    let (world_file, stations_file) = (
        match &params.scene {
            Scene::World { path, .. } => Some(path),
            Scene::Generated { .. } => None,
        },
        params.stations.as_ref().map(|s| match s {
            Stations::File(p) | Stations::Along { path: p, .. } => p,
        }),
    );
    paths
        .iter()
        .fold(
            Files::new().reads_if(world_file).reads_if(stations_file),
            |f, (path, _)| f.writes_path(path),
        )
        .check()?;
    std::fs::create_dir_all(&params.output).map_err(|e| Error::io(&params.output, e))?;
    write_files_atomic(&paths)?;
    Ok(Simulated {
        stations: sim.stations.len(),
        sweeps: sim.sweeps.len(),
        gnss_epochs: sim.gnss.iter().map(|g| g.epochs.len()).sum(),
        control_points: sim.control.len(),
    })
}

/// The world, its text as written beside the logs, its stations, and the files a
/// generated scene adds (its stations).
type WorldAndStations = (World, String, Vec<StationPlan>, Vec<(String, Vec<u8>)>);

fn world_and_stations(params: &Params) -> Result<WorldAndStations> {
    let mut extra: Vec<(String, Vec<u8>)> = Vec::new();
    let (world, world_text, scene_stations) = match &params.scene {
        Scene::World { path, crs } => {
            let text = read_text(path)?;
            let world = parse_world(&path.display().to_string(), &text, crs.as_deref())?;
            (world, text, None)
        }
        Scene::Generated {
            seed,
            params: scene,
            placed,
        } => {
            let mut scene =
                generate(*seed, scene).map_err(|e| Error::parameter("--scene", e.to_string()))?;
            for s in &mut scene.stations {
                s.dwell_s = params.dwell_s;
            }
            if let Some((crs, [e, n])) = placed {
                let shift = nalgebra::Vector2::new(*e, *n);
                scene.world = scene.world.shifted(&shift);
                scene.world.crs = Some(crs.clone());
                for s in &mut scene.stations {
                    s.pose.translation.vector += shift;
                }
            }
            let text = world_geojson(&scene.world);
            extra.push((
                "stations.csv".into(),
                stations_csv(&scene.stations).into_bytes(),
            ));
            (scene.world, text, Some(scene.stations))
        }
    };
    let read =
        |p: &Path| -> Result<(String, String)> { Ok((p.display().to_string(), read_text(p)?)) };
    let stations = match (&params.stations, scene_stations) {
        (Some(Stations::File(p)), _) => {
            let (name, text) = read(p)?;
            parse_stations(&name, &text, params.dwell_s)?
        }
        (Some(Stations::Along { path, spacing }), _) => {
            let (name, text) = read(path)?;
            stations_along(&parse_waypoints(&name, &text)?, *spacing, params.dwell_s)?
        }
        (None, Some(generated)) => generated,
        (None, None) => {
            return Err(Error::parameter(
                "--stations",
                "give --stations FILE, --path FILE --spacing M, or --scene",
            ));
        }
    };
    Ok((world, world_text, stations, extra))
}
