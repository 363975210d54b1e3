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
