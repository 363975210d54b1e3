//! `stopgo plan`: the next station to close the gaps of a survey so far (seed 001 §4), or a
//! closed-loop exploration of a simulated world that validates the planner.

use crate::Outcome;
use crate::cli::{Bounds, Context, NON_NEGATIVE, POSITIVE};
use clap::Args;
use nalgebra::Point2;
use std::path::Path;
use stopgo::algo::features;
use stopgo::algo::plan::explore::ExploreParams;
use stopgo::algo::plan::{self, Params};
use stopgo::algo::simulate::laser::{LASER_PRESETS, LaserModel};
use stopgo::io::mcap::SurveyFile;
use stopgo::io::world::COORDINATE_LIMIT;
use stopgo::io::{Files, Input, Output};
use stopgo::stage;
use stopgo::stage::plan::Maps;

#[derive(Args)]
#[command(after_help = "Examples:\n  \
    stopgo plan adjusted.mcap -o next.geojson --png score.png --html view.html\n  \
    stopgo plan --explore sample-data/interior/world.geojson --start 0.8,5 -o explored.geojson\n\n\
    The input needs /stations, /poses and /features (run `features`, `register`, `adjust`). \
    The trolley stands at the last station. The GeoJSON holds the next station (rank 1), \
    the ranked candidates with their score S_p and the gaps each sees, the A* path to the \
    next station and every gap (direction, normal, counter), in the survey's frame. \
    With --explore the world is explored from --start by simulated scans (true poses, the \
    laser's noise) until no gap is left; stations, path length, completeness and time are \
    printed on stdout.")]
pub struct PlanArgs {
    /// Survey file with `/stations`, `/poses` and `/features` (`-` for stdin).
    #[arg(default_value = "-", conflicts_with = "explore")]
    pub input: String,
    /// Output GeoJSON (`-` for stdout; with --explore the report then goes to stderr).
    #[arg(short, long)]
    pub output: String,
    /// Also write the score map over the occupancy grid as a PNG.
    #[arg(long, value_name = "FILE.png")]
    pub png: Option<String>,
    /// Also write a self-contained HTML view: the score map and the ranked candidates.
    #[arg(long, value_name = "FILE.html")]
    pub html: Option<String>,
    /// Explore this simulated world (GeoJSON walls) in a closed loop instead.
    #[arg(long, value_name = "WORLD.geojson", requires = "start")]
    pub explore: Option<String>,
    /// Where the exploration starts, m.
    #[arg(long, value_name = "X,Y", value_parser = parse_xy)]
    pub start: Option<Point2<f64>>,
    /// Laser of the exploration.
    #[arg(long, default_value = "bosch-3600", value_parser = clap::builder::PossibleValuesParser::new(LASER_PRESETS))]
    pub laser: String,
    /// Most stations of the exploration.
    #[arg(long, default_value_t = 200)]
    pub max_stations: usize,
    /// Seed of the exploration's scan noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Largest spacing of points on one fragment (model density), m.
    #[arg(value_parser = POSITIVE, long, default_value_t = Params::default().d_gap)]
    pub d_gap: f64,
    /// Grid cell size, m.
    #[arg(value_parser = Bounds::closed(0.01, 1000.0), long, default_value_t = Params::default().resolution)]
    pub resolution: f64,
    /// Trolley radius, m.
    #[arg(value_parser = POSITIVE, long, default_value_t = Params::default().radius)]
    pub radius: f64,
    /// Reward per visible gap in the score, m² (0: seed 001's eq. 1 as printed).
    #[arg(value_parser = NON_NEGATIVE, long, default_value_t = Params::default().f0)]
    pub f0: f64,
    /// Weight of the squared travel distance.
    #[arg(value_parser = NON_NEGATIVE, long, default_value_t = Params::default().f1)]
    pub f1: f64,
    /// Weight of the squared distance to each gap.
    #[arg(value_parser = NON_NEGATIVE, long, default_value_t = Params::default().f2)]
    pub f2: f64,
    /// Weight of the gap assignment distance.
    #[arg(value_parser = NON_NEGATIVE, long, default_value_t = Params::default().f3)]
    pub f3: f64,
    /// Area of visibility on the side the fragment runs out to only (seed 001 takes the
    /// side from the robot's position; default: both sides).
    #[arg(long)]
    pub one_sided: bool,
    /// Tries after which a gap is given up.
    #[arg(long, default_value_t = Params::default().v_counter)]
    pub v_counter: u32,
    /// Ranked candidates written.
    #[arg(long, default_value_t = Params::default().candidates)]
    pub candidates: usize,
}

fn parse_xy(s: &str) -> Result<Point2<f64>, String> {
    let coordinate = Bounds::closed(-COORDINATE_LIMIT, COORDINATE_LIMIT);
    match s.split(',').collect::<Vec<_>>().as_slice() {
        [x, y] => Ok(Point2::new(coordinate.parse(x)?, coordinate.parse(y)?)),
        _ => Err(format!("expected two numbers X,Y, got `{s}`")),
    }
}

impl PlanArgs {
    fn params(&self) -> Params {
        Params {
            d_gap: self.d_gap,
            resolution: self.resolution,
            radius: self.radius,
            f0: self.f0,
            f1: self.f1,
            f2: self.f2,
            f3: self.f3,
            v_counter: self.v_counter,
            both_sides: !self.one_sided,
            candidates: self.candidates,
            ..Params::default()
        }
    }

    /// The score map and its page, where asked for.
    fn maps(&self) -> Maps<'_> {
        Maps {
            png: self.png.as_deref().map(Path::new),
            html: self.html.as_deref().map(Path::new),
        }
    }

    /// Refuses outputs (-o, --png, --html) that would overwrite `input` or one another.
    fn check_outputs(&self, output: &Output, input: Option<&Path>) -> anyhow::Result<()> {
        Files::new()
            .reads_if(input)
            .writes(output)
            .writes_if(self.png.as_ref())
            .writes_if(self.html.as_ref())
            .check()?;
        Ok(())
    }
}

pub fn run(ctx: &Context, args: PlanArgs) -> anyhow::Result<Outcome> {
    let output = Output::from_arg(&args.output);
    if let Some(world) = &args.explore {
        return run_explore(ctx, &args, Path::new(world), &output);
    }
    let input = Input::from_arg(&args.input);
    let input_path = match &input {
        Input::Path(p) => Some(p.as_path()),
        Input::Stdin => None,
    };
    args.check_outputs(&output, input_path)?;
    let survey = SurveyFile::read(&input)?;
    let params = args.params();
    let planned = stage::plan::plan(&survey, &params)?;
    for w in &planned.warnings {
        ctx.warn(w);
    }
    planned.write(&output, &args.maps(), params.thresholds)?;
    let out = &planned.outcome;
    if !ctx.quiet {
        say_next(out, &args.output);
    }
    Ok(
        if !planned.warnings.is_empty() || survey.truncated.is_some() {
            Outcome::LostData
        } else {
            Outcome::Ok
        },
    )
}

/// The plan's next station, or that none is left, on stderr.
fn say_next(out: &plan::Outcome, output: &str) {
    match out.next() {
        Some(c) => eprintln!(
            "plan: {} gaps ({} given up); next station ({:.2}, {:.2}) sees {} of them, \
             {:.2} m away → {}",
            out.gaps.len(),
            out.gaps.len() - out.open_gaps(),
            c.position.x,
            c.position.y,
            c.gaps.len(),
            out.path_length,
            output
        ),
        None => eprintln!(
            "plan: no gap left to close from a reachable cell ({} gaps, {} given up) → {}",
            out.gaps.len(),
            out.gaps.len() - out.open_gaps(),
            output
        ),
    }
}

fn run_explore(
    ctx: &Context,
    args: &PlanArgs,
    world_path: &Path,
    output: &Output,
) -> anyhow::Result<Outcome> {
    args.check_outputs(output, Some(world_path))?;
    let start = args.start.expect("clap requires --start with --explore");
    let laser = LaserModel::preset(&args.laser).expect("clap checks the preset");
    let params = ExploreParams {
        plan: args.params(),
        laser,
        features: features::Params::default(),
        max_stations: args.max_stations,
        seed: args.seed,
    };
    let (e, seconds) = stage::plan::explore(world_path, start, &params, output, &args.maps())?;
    let report = format!(
        "stations      {}\n\
         path length   {:.1} m\n\
         completeness  {:.2} % of {:.1} m of wall faces at ≤ {} m point spacing\n\
         gaps left     {} open, {} given up\n\
         time          {:.2} s\n",
        e.visits.len(),
        e.path_length,
        100.0 * e.completeness.share(),
        e.completeness.wall_length,
        params.plan.d_gap,
        e.last.open_gaps(),
        e.last.gaps.len() - e.last.open_gaps(),
        seconds
    );
    if *output == Output::Stdout {
        eprint!("{report}");
    } else {
        Output::Stdout.write_atomic(report.as_bytes())?;
    }
    if e.capped {
        ctx.warn(&format!(
            "plan: stopped at --max-stations {} with gaps left",
            args.max_stations
        ));
        return Ok(Outcome::LostData);
    }
    Ok(Outcome::Ok)
}
