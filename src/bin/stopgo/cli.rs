//! The command line: global flags and one subcommand each (their arguments live in `cmd/`).

use clap::{Args, Parser, Subcommand, ValueEnum};
use std::io::IsTerminal;

#[derive(Parser)]
#[command(
    name = "stopgo",
    version,
    about = "Stop-and-go 2D laser + GNSS surveys turned into georeferenced plans",
    long_about = "Stop-and-go 2D laser + GNSS surveys turned into georeferenced plans.\n\n\
        Each subcommand reads a survey file (MCAP; `-` or nothing for stdin) and writes one \
        (`-o FILE`, `-` or nothing for stdout), so they chain in pipes and Makefiles.\n\n\
        Exit codes: 0 ok, 1 error, 2 usage, 3 finished but data were dropped (or a \
        tolerance exceeded).",
    propagate_version = true
)]
pub struct Cli {
    #[command(flatten)]
    pub global: Global,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Args, Debug, Clone)]
pub struct Global {
    /// Print nothing but errors.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// Print more about what is done (repeat for more).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// Progress bars on stderr.
    #[arg(long, global = true, value_enum, default_value_t = Progress::Auto)]
    pub progress: Progress,
    /// Worker threads (default: all cores).
    #[arg(long, global = true, value_name = "N")]
    pub threads: Option<usize>,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// When stderr is a terminal and not --quiet.
    Auto,
    Always,
    Never,
}

/// What every subcommand may consult: verbosity and whether to draw progress.
pub struct Context {
    pub quiet: bool,
    pub verbose: u8,
    pub progress: bool,
}

impl From<&Global> for Context {
    fn from(g: &Global) -> Self {
        let progress = match g.progress {
            Progress::Always => true,
            Progress::Never => false,
            Progress::Auto => !g.quiet && std::io::stderr().is_terminal(),
        };
        Context {
            quiet: g.quiet,
            verbose: g.verbose,
            progress,
        }
    }
}

impl Context {
    /// A diagnostic line on stderr, unless --quiet.
    pub fn warn(&self, msg: &str) {
        if !self.quiet {
            eprintln!("warning: {msg}");
        }
    }

    /// A progress bar on stderr over `len` steps, hidden unless progress is on.
    pub fn bar(&self, len: u64, what: &str) -> indicatif::ProgressBar {
        if !self.progress {
            return indicatif::ProgressBar::hidden();
        }
        let bar = indicatif::ProgressBar::new(len);
        if let Ok(style) =
            indicatif::ProgressStyle::with_template("{msg:>10} [{bar:30}] {pos}/{len} {wide_msg}")
        {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_message(what.to_string());
        bar
    }

    /// An informational line on stderr, with -v.
    pub fn info(&self, msg: &str) {
        if self.verbose > 0 && !self.quiet {
            eprintln!("{msg}");
        }
    }
}

#[derive(Subcommand)]
pub enum Command {
    /// Simulate a survey: raw logs as real instruments write them, and exact ground truth.
    Simulate(Box<crate::cmd::simulate::SimulateArgs>),
    /// Read raw logs (CARMEN, SCIP 2.0, NMEA, GSI, CSV, MCAP) into one survey, cut into stations.
    Ingest(crate::cmd::ingest::IngestArgs),
    /// Register pairs of stations (point-to-line matching) → /constraints.
    Register(crate::cmd::register::RegisterArgs),
    /// Summarise a survey file: channels, stations, scans, GNSS, CRS, provenance.
    Info(crate::cmd::info::InfoArgs),
    /// Extract jump edges, line segments, corners and poles of every station's scan.
    Features(crate::cmd::features::FeaturesArgs),
    /// Global least-squares adjustment of the stations (or of a g2o pose graph).
    Adjust(crate::cmd::adjust::AdjustArgs),
    /// Put the adjusted survey into a projected CRS from GNSS antennas and headings.
    Georef(crate::cmd::georef::GeorefArgs),
    /// Occupancy grid of every beam in the final frame → GeoTIFF, PGM + YAML, PNG, foxglove.Grid.
    Grid(crate::cmd::grid::GridArgs),
    /// Accuracy check against control points, a perimeter or truth poses → HTML/JSON/Markdown.
    Compare(crate::cmd::compare::CompareArgs),
    /// One layer (walls, points, stations, trajectory, features, poses) → GeoJSON, DXF, Shapefile, GeoPackage, CSV, g2o.
    Export(crate::cmd::export::ExportArgs),
    /// Next stations to close the gaps of the survey so far (or explore a simulated world) → GeoJSON.
    Plan(crate::cmd::plan::PlanArgs),
    /// Record a survey from the instruments over serial (SCIP 2.0 laser, NMEA GNSS).
    Capture(crate::cmd::capture::CaptureArgs),
    /// Print shell completions.
    Completions(crate::cmd::completions::CompletionsArgs),
    /// Write man pages for stopgo and every subcommand into a directory.
    Man(crate::cmd::completions::ManArgs),
}

/// The range a numeric option accepts: clap refuses anything else (NaN, infinities,
/// negative sigmas, probabilities above 1) as a usage error before a stage runs, so no
/// algorithm meets a number it was not written for.
#[derive(Clone, Copy, Debug)]
pub struct Bounds {
    min: f64,
    max: f64,
    /// Whether `min` itself is refused.
    min_open: bool,
    /// Whether `max` itself is refused.
    max_open: bool,
}

/// Any finite number.
pub const FINITE: Bounds = Bounds::closed(f64::MIN, f64::MAX);
/// A finite number > 0.
pub const POSITIVE: Bounds = Bounds::above(0.0, f64::MAX);
/// A finite number ≥ 0.
pub const NON_NEGATIVE: Bounds = Bounds::closed(0.0, f64::MAX);
/// A probability or share, 0 … 1.
pub const PROBABILITY: Bounds = Bounds::closed(0.0, 1.0);
/// A probability strictly between 0 and 1 (a test level, a sensor model's odds).
pub const OPEN_PROBABILITY: Bounds = Bounds::open(0.0, 1.0);

impl Bounds {
    /// `min` ≤ x ≤ `max`.
    pub const fn closed(min: f64, max: f64) -> Self {
        Bounds {
            min,
            max,
            min_open: false,
            max_open: false,
        }
    }

    /// `min` < x ≤ `max`.
    pub const fn above(min: f64, max: f64) -> Self {
        Bounds {
            min,
            max,
            min_open: true,
            max_open: false,
        }
    }

    /// `min` < x < `max`.
    pub const fn open(min: f64, max: f64) -> Self {
        Bounds {
            min,
            max,
            min_open: true,
            max_open: true,
        }
    }

    fn describe(&self) -> String {
        let lower = match (self.min_open, self.min == f64::MIN) {
            (_, true) => String::new(),
            (true, false) => format!(" > {}", self.min),
            (false, false) => format!(" ≥ {}", self.min),
        };
        let joint = if lower.is_empty() { "" } else { " and" };
        let upper = match (self.max_open, self.max == f64::MAX) {
            (_, true) => String::new(),
            (true, false) => format!("{joint} < {}", self.max),
            (false, false) => format!("{joint} ≤ {}", self.max),
        };
        format!("a finite number{lower}{upper}")
    }

    /// The number in `text`, or what was expected.
    pub fn parse(&self, text: &str) -> Result<f64, String> {
        let v: f64 = text
            .trim()
            .parse()
            .map_err(|_| format!("expected {}", self.describe()))?;
        let above_min = if self.min_open {
            v > self.min
        } else {
            v >= self.min
        };
        let below_max = if self.max_open {
            v < self.max
        } else {
            v <= self.max
        };
        if v.is_finite() && above_min && below_max {
            Ok(v)
        } else {
            Err(format!("expected {}", self.describe()))
        }
    }
}

impl clap::builder::TypedValueParser for Bounds {
    type Value = f64;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<f64, clap::Error> {
        let text = value.to_string_lossy();
        self.parse(&text).map_err(|why| {
            let name = arg.map(|a| a.to_string()).unwrap_or_default();
            clap::Error::raw(
                clap::error::ErrorKind::InvalidValue,
                format!("invalid value '{text}' for '{name}': {why}\n"),
            )
            .with_cmd(cmd)
        })
    }
}
