//! `stopgo plan`: where to put the trolley next so the plan has no holes — seed 001's gap
//! filling exploration (§4), as one pure step from the survey so far to the next station.
//!
//! 1. [`gaps`]: the ends of the line fragments (points of the stations' line segments,
//!    connected where they lie within `d_gap`), each with its local direction and the
//!    normal to the side it was seen from.
//! 2. [`visibility`]: each gap's area of visibility, a ring sector about its normal cut by
//!    inverse ray casts against the segments.
//! 3. [`assign`]: the Hungarian estimate of which gaps bound one unexplored region (D_gg).
//! 4. [`access`]: the occupancy grid's free cells, buffered by the trolley's radius, the
//!    distance to each over them and the A* path to the chosen one.
//! 5. [`score`]: the score map S_p (eq. 1) over the reachable cells; the best is the next
//!    station.
//!
//! A gap's counter is the number of stations already inside its area of visibility, as the
//! walls alone would cut it (clutter such as radiator fins may or may not hide the gap):
//! each such station was a try that did not close it. It is recomputed from the survey itself,
//! so a plan needs no state beyond the survey file. [`explore`] runs the step in a closed
//! loop with the simulator.

pub mod access;
pub mod assign;
pub mod explore;
pub mod gaps;
pub mod score;
pub mod visibility;

use crate::algo::grid::{self, StationScan};
use crate::error::{Error, Result};
use crate::model::grid::{Grid, Thresholds};
use crate::model::{Features, Pose2, Scan};
use nalgebra::{Point2, Vector2};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The planner's parameters; defaults are seed 001's Table 1 where it gives one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Largest spacing of neighbouring points on one fragment (the model density), m.
    pub d_gap: f64,
    /// Fewest points a run of a segment needs to count as a fragment; sparser runs are
    /// below the density and leave a gap.
    pub min_run_points: usize,
    /// Occupancy grid cell size (s_grid), m.
    pub resolution: f64,
    /// The trolley's radius: cells closer than this to an obstacle or unknown space are
    /// not accessible, m.
    pub radius: f64,
    /// Angular interval of the area of visibility from the gap's normal, rad.
    pub alpha1: f64,
    pub alpha2: f64,
    /// Radial interval of the area of visibility, m.
    pub d1: f64,
    pub d2: f64,
    /// Angular width of one zone of the inverse visibility scan, rad.
    pub zone: f64,
    /// The area of visibility on both sides of the gap's normal (else on the side of the
    /// gap's direction only; seed 001 picks the side from the robot's position).
    pub both_sides: bool,
    /// Reward per visible gap in eq. 1, m² (0 is the paper's equation; see `score`).
    pub f0: f64,
    /// Weight of the squared travel distance (per visible gap), 1/1.
    pub f1: f64,
    /// Weight of the squared distance to each visible gap.
    pub f2: f64,
    /// Weight of the gap assignment distance D_gg, m.
    pub f3: f64,
    /// Tries after which a gap is given up: stations inside its area of visibility as
    /// walls alone would cut it.
    pub v_counter: u32,
    /// Segments shorter than this are clutter, which may hide a gap from a station in its
    /// area or not; longer ones are walls, which do, m.
    pub clutter_length: f64,
    /// Candidates closer than this to a station already measured are left out: they
    /// would repeat its view, m.
    pub station_clearance: f64,
    /// Ranked candidates reported.
    pub candidates: usize,
    /// Occupancy thresholds of free and occupied cells.
    pub thresholds: Thresholds,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            d_gap: 0.02,
            min_run_points: 3,
            resolution: 0.1,
            radius: 0.3,
            alpha1: 5f64.to_radians(),
            alpha2: 60f64.to_radians(),
            d1: 0.3,
            d2: 7.5,
            zone: 1f64.to_radians(),
            both_sides: true,
            f0: 50.0,
            f1: 1.3,
            f2: 1.0,
            f3: 0.6,
            v_counter: 3,
            clutter_length: 0.3,
            station_clearance: 0.5,
            candidates: 10,
            thresholds: Thresholds::default(),
        }
    }
}

/// Largest trolley radius accepted, m: beyond it no interior has accessible cells (and
/// the buffer disc grows without bound).
const RADIUS_MAX: f64 = 10.0;

/// Largest fragment spacing accepted, m: beyond it a plan no longer models walls.
const D_GAP_MAX: f64 = 1.0;

/// Narrowest zone of the inverse visibility scan, rad (0.01°; narrower only costs time).
const ZONE_MIN: f64 = 0.01 * std::f64::consts::PI / 180.0;

impl Params {
    /// The first parameter out of its range, named as its command-line flag. Long
    /// because it is a table, one row a parameter.
    fn check(&self) -> Result<()> {
        let length = |v: f64, lo: f64, hi: f64, strict: bool| {
            v.is_finite() && (if strict { v > lo } else { v >= lo }) && v <= hi
        };
        let big = f64::MAX;
        let checks: [(bool, &str, &str, String); 14] = [
            (
                length(self.d_gap, 0.0, D_GAP_MAX, true),
                "--d-gap",
                "0 < d_gap ≤ 1 m",
                self.d_gap.to_string(),
            ),
            (
                length(self.resolution, 0.0, big, true),
                "--resolution",
                "a finite resolution > 0 m",
                self.resolution.to_string(),
            ),
            (
                length(self.radius, 0.0, RADIUS_MAX, false),
                "--radius",
                "0 ≤ radius ≤ 10 m",
                self.radius.to_string(),
            ),
            (
                length(self.alpha1, 0.0, big, false)
                    && self.alpha1 < self.alpha2
                    && self.alpha2 < std::f64::consts::FRAC_PI_2,
                "alpha1/alpha2",
                "0 ≤ α1 < α2 < 90°",
                format!(
                    "{}°, {}°",
                    self.alpha1.to_degrees(),
                    self.alpha2.to_degrees()
                ),
            ),
            (
                length(self.d1, 0.0, big, false) && self.d1 < self.d2 && self.d2.is_finite(),
                "d1/d2",
                "finite 0 ≤ d1 < d2",
                format!("{} m, {} m", self.d1, self.d2),
            ),
            (
                length(self.zone, ZONE_MIN, big, false),
                "zone",
                "a finite zone ≥ 0.01°",
                format!("{}°", self.zone.to_degrees()),
            ),
            (
                self.f0.is_finite(),
                "--f0",
                "a finite weight",
                self.f0.to_string(),
            ),
            (
                self.f1.is_finite(),
                "--f1",
                "a finite weight",
                self.f1.to_string(),
            ),
            (
                self.f2.is_finite(),
                "--f2",
                "a finite weight",
                self.f2.to_string(),
            ),
            (
                self.f3.is_finite(),
                "--f3",
                "a finite weight",
                self.f3.to_string(),
            ),
            (
                length(self.clutter_length, 0.0, big, false),
                "clutter_length",
                "a finite length ≥ 0 m",
                self.clutter_length.to_string(),
            ),
            (
                length(self.station_clearance, 0.0, big, false),
                "station_clearance",
                "a finite length ≥ 0 m",
                self.station_clearance.to_string(),
            ),
            (
                self.v_counter >= 1,
                "--v-counter",
                "at least 1 try",
                self.v_counter.to_string(),
            ),
            (
                self.candidates >= 1,
                "--candidates",
                "at least 1 candidate",
                self.candidates.to_string(),
            ),
        ];
        match checks.iter().find(|(ok, ..)| !ok) {
            None => Ok(()),
            Some((_, name, need, got)) => Err(Error::parameter(
                *name,
                format!("{got} is out of range: need {need}"),
            )),
        }
    }
}

/// One station of the survey so far: its pose in the survey's frame, its scan and the
/// scan's features (sensor frame).
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    pub pose: Pose2,
    pub scan: &'a Scan,
    pub features: &'a Features,
}

impl<'a> From<&'a (Pose2, Scan, Features)> for View<'a> {
    fn from((pose, scan, features): &'a (Pose2, Scan, Features)) -> Self {
        View {
            pose: *pose,
            scan,
            features,
        }
    }
}

impl View<'_> {
    /// Where the scanner stood.
    pub fn position(&self) -> Point2<f64> {
        Point2::from(self.pose.translation.vector)
    }
}

/// A gap in the data: the end of a line fragment.
#[derive(Debug, Clone, PartialEq)]
pub struct Gap {
    pub position: Point2<f64>,
    /// Unit vector along the fragment, pointing out of it into the gap.
    pub direction: Vector2<f64>,
    /// Unit normal of the fragment, on the side it was seen from.
    pub normal: Vector2<f64>,
    /// Index of the fragment the gap ends.
    pub fragment: usize,
    /// Stations already inside the gap's area of visibility (tries that did not close it).
    pub counter: u32,
    /// Given up: `counter ≥ v_counter`.
    pub given_up: bool,
    /// The gap it is assigned to (Hungarian), and their distance D_gg, m.
    pub partner: Option<(usize, f64)>,
}

/// A candidate station.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Cell index in the grid.
    pub cell: usize,
    /// The cell's centre.
    pub position: Point2<f64>,
    pub score: f64,
    /// Indices of the gaps seen from it.
    pub gaps: Vec<usize>,
    /// Travel distance from the current position over accessible cells, m.
    pub travel: f64,
}

/// One planning step.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub grid: Grid,
    /// Accessible cells (row-major like the grid).
    pub accessible: Vec<bool>,
    /// S_p per cell; NaN where the cell is no candidate.
    pub scores: Vec<f64>,
    pub gaps: Vec<Gap>,
    /// Candidates, best first (the first is the next station); at most `candidates`.
    pub candidates: Vec<Candidate>,
    /// The A* path from the current position to the next station (empty when none).
    pub path: Vec<Point2<f64>>,
    /// Its length, m.
    pub path_length: f64,
}

impl Outcome {
    /// The next station, if any gap is left to close from a reachable cell.
    pub fn next(&self) -> Option<&Candidate> {
        self.candidates.first()
    }

    /// Gaps still to close (not given up).
    pub fn open_gaps(&self) -> usize {
        self.gaps.iter().filter(|g| !g.given_up).count()
    }
}

/// Plans the next station from `views` (the survey so far) for a trolley at `current`.
///
/// # Errors
/// On bad parameters, no views with beams, or when `current` has no accessible cell
/// within reach (the trolley stands outside the mapped free space).
pub fn plan(views: &[View<'_>], current: Point2<f64>, params: &Params) -> Result<Outcome> {
    params.check()?;
    let grid = occupancy(views, params)?;
    let found = gaps::find(views, &grid, params);
    let scanner_step = views
        .iter()
        .map(|v| v.scan.angle_step.abs())
        .fold(0.0, f64::max);
    // Walls hide a gap from a station; clutter (short segments: radiator fins, chair legs)
    // only may, so a station behind clutter in the gap's area is a try that failed.
    let walls: Vec<gaps::Segment> = found
        .segments
        .iter()
        .filter(|s| (s.1 - s.0).norm() >= params.clutter_length)
        .copied()
        .collect();
    let (areas, tried): (Vec<visibility::Area>, Vec<visibility::Area>) = found
        .gaps
        .par_iter()
        .map(|g| {
            (
                visibility::Area::new(g, &found.segments, scanner_step, params),
                visibility::Area::new(g, &walls, scanner_step, params),
            )
        })
        .unzip();
    let mut gaps = found.gaps;
    for (g, area) in gaps.iter_mut().zip(&tried) {
        g.counter = views
            .iter()
            .filter(|v| area.contains_firmly(&v.position()))
            .count() as u32;
        g.given_up = g.counter >= params.v_counter;
    }
    let partners = assign::assign(
        &gaps
            .iter()
            .map(|g| (g.position, g.fragment))
            .collect::<Vec<_>>(),
    );
    for (g, p) in gaps.iter_mut().zip(partners) {
        g.partner = p;
    }
    let accessible = access::accessible(&grid, params.radius, params.thresholds);
    let start = access::nearest(&grid, &accessible, current, params.radius).ok_or_else(|| {
        Error::data(
            "plan",
            format!(
                "no accessible cell within reach of the current position ({:.2}, {:.2}); \
             the trolley stands outside the mapped free space or the radius {} m is too \
             large for the space it stands in",
                current.x, current.y, params.radius
            ),
        )
    })?;
    let travel = access::travel(&grid, &accessible, start);
    let stations: Vec<Point2<f64>> = views.iter().map(View::position).collect();
    let map = score::map(&grid, &travel, &gaps, &areas, &stations, params);
    let mut candidates = map.ranked(&grid, &travel);
    candidates.truncate(params.candidates);
    let (path, path_length) = match candidates.first() {
        Some(c) => access::path(&grid, &accessible, start, c.cell, current)
            .expect("a candidate is reachable by construction"),
        None => (Vec::new(), 0.0),
    };
    Ok(Outcome {
        grid,
        accessible,
        scores: map.scores,
        gaps,
        candidates,
        path,
        path_length,
    })
}

/// The occupancy grid of `views` at the planner's resolution.
///
/// # Errors
/// When no view has a valid beam.
pub fn occupancy(views: &[View<'_>], params: &Params) -> Result<Grid> {
    let scans: Vec<StationScan<'_>> = views
        .iter()
        .map(|v| StationScan {
            pose: v.pose,
            scan: v.scan,
        })
        .collect();
    let p = grid::Params {
        resolution: params.resolution,
        ..grid::Params::default()
    };
    Ok(grid::build(&scans, &p)?.grid)
}

/// Centre of cell `i`.
pub fn cell_centre(grid: &Grid, i: usize) -> Point2<f64> {
    let (col, row) = (i % grid.width, i / grid.width);
    Point2::new(
        grid.origin[0] + (col as f64 + 0.5) * grid.resolution,
        grid.origin[1] + (row as f64 + 0.5) * grid.resolution,
    )
}
