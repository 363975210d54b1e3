//! `stopgo georef`: the adjusted survey in a projected CRS, from the GNSS antennas at their
//! lever arms and the dual-antenna headings.

use crate::Outcome;
use crate::cli::{Context, NON_NEGATIVE};
use anyhow::Context as _;
use clap::Args;
use stopgo::algo::georef::{self, Instruments, Method, Params};
use stopgo::io::{Files, Input as InputFile, Output};
use stopgo::stage::georef::write_report;
use stopgo::stage::run_stage;

#[derive(Args)]
#[command(after_help = "Examples:\n  \
    stopgo adjust registered.mcap | stopgo georef --antenna scanner=0,0,0.25 --antenna target=3,0,0.25 -o georef.mcap\n  \
    stopgo georef adjusted.mcap --crs EPSG:6707 --instruments trolley.json --report georef.json -v -o georef.mcap\n\n\
    The stage reads /stations, /constraints, /poses (local, from adjust), /gnss/<antenna> \
    and /gnss/<antenna>/heading; writes /poses and /tf in the CRS with covariances, the CRS \
    and the instruments in the survey metadata. Lever arms are in the scanner frame (x \
    forward, y left, z up), ground metres; without flags or a file they come from the \
    survey's metadata. Exits with 3 when data snooping rejected an observation.")]
pub struct GeorefArgs {
    /// Survey file (`-` for stdin).
    #[arg(default_value = "-")]
    pub input: String,
    /// Output survey (`-` for stdout).
    #[arg(short, long, default_value = "-")]
    pub output: String,
    /// `auto` (WGS 84 / UTM zone of the fixes' centroid), `EPSG:…` or a PROJ string.
    #[arg(long, default_value = "auto")]
    pub crs: String,
    /// An antenna's lever arm in the scanner frame, NAME=x,y,z (m); repeatable.
    #[arg(long = "antenna", value_name = "NAME=X,Y,Z")]
    pub antennas: Vec<String>,
    /// JSON file {"antennas": {"NAME": [x, y, z], …}}; --antenna flags override it.
    #[arg(long, value_name = "FILE.json")]
    pub instruments: Option<String>,
    /// Which result becomes /poses.
    #[arg(long, value_enum, default_value_t = Method::Joint)]
    pub method: Method,
    /// Correlation time of the fixes' errors, s (Gauss-Markov; 0: white).
    #[arg(value_parser = NON_NEGATIVE, long, value_name = "S", default_value_t = Params::default().positions.correlation_s)]
    pub correlation: f64,
    /// Take each station's antenna means as independent of the other stations'. By
    /// default an antenna's epochs over the whole survey are one Gauss-Markov series with
    /// that correlation time, so stations closer in time than it share their error.
    #[arg(long)]
    pub independent_rests: bool,
    /// Ignore the dual-antenna headings.
    #[arg(long)]
    pub no_headings: bool,
    /// Keep every observation (no data snooping).
    #[arg(long)]
    pub no_snooping: bool,
    /// Adjust again with the walls as unknowns, as `adjust --walls` does: the stations'
    /// segments (/features) observe the wall faces instead of the scan constraints, with
    /// the antennas, headings and odometry; the stations' coordinates come from that.
    #[arg(long)]
    pub walls: bool,
    /// Write everything (means, rejected epochs, fits, residuals, statistics) as JSON.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<String>,
}

fn parse_antenna(s: &str) -> anyhow::Result<(String, [f64; 3])> {
    let (name, xyz) = s
        .split_once('=')
        .with_context(|| format!("--antenna {s}: expected NAME=X,Y,Z"))?;
    let v: Vec<f64> = xyz
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--antenna {s}: X,Y,Z must be numbers (m)"))?;
    match v[..] {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok((name.to_string(), [x, y, z])),
        _ => anyhow::bail!("--antenna {s}: expected three numbers X,Y,Z (m)"),
    }
}

fn read_instruments(path: &str) -> anyhow::Result<Instruments> {
    let text = stopgo::io::text::read_text(path)?;
    serde_json::from_str(&text).map_err(|e| {
        stopgo::Error::file(
            path,
            format!("line {}: not an instrument file ({e})", e.line()),
        )
        .into()
    })
}

pub fn run(ctx: &Context, args: GeorefArgs) -> anyhow::Result<Outcome> {
    let output = Output::from_arg(&args.output);
    super::check_binary_output(&output)?;
    let params = params(&args)?;
    let side = Files::new()
        .reads_if(args.instruments.as_ref())
        .writes_if(args.report.as_ref());
    let input = InputFile::from_arg(&args.input);
    let (report, o) = run_stage(&input, &output, side, &params)?;
    if !ctx.quiet {
        eprintln!("{}", summary(&o));
    }
    if let (false, Some(w)) = (ctx.quiet, o.joint.as_ref().and_then(|j| j.walls.as_ref())) {
        eprintln!(
            "{}",
            stopgo::stage::adjust::walls_summary(
                "georef",
                w,
                "antenna, heading and odometry observations"
            )
        );
    }
    if ctx.verbose > 0 && !ctx.quiet {
        eprintln!("{}", residual_table(&o));
    }
    if let Some(path) = &args.report {
        write_report(path, &o)?;
    }
    Ok(super::finish(ctx, &report))
}

/// The library's parameters from the command line: the instruments of `--instruments`
/// with each `--antenna` added.
fn params(args: &GeorefArgs) -> anyhow::Result<Params> {
    let mut given = match &args.instruments {
        Some(path) => read_instruments(path)?,
        None => Instruments::default(),
    };
    for a in &args.antennas {
        let (name, lever) = parse_antenna(a)?;
        given.antennas.insert(name, lever);
    }
    let mut params = Params {
        crs: args.crs.clone(),
        instruments: given,
        method: args.method,
        use_headings: !args.no_headings,
        walls: args.walls,
        independent_rests: args.independent_rests,
        ..Params::default()
    };
    params.positions.correlation_s = args.correlation;
    params.adjust.snooping = !args.no_snooping;
    Ok(params)
}

/// The one line georef prints: stations, CRS, grid factor and convergence, the joint
/// adjustment's s0 and the Helmert check.
fn summary(o: &georef::Outcome) -> String {
    let joint = match &o.joint {
        Some(j) => format!(
            "joint s0 = {:.3} ({} observations, {} rejected)",
            j.adjustment.s0,
            j.adjustment.observations.len(),
            j.adjustment.rejected.len()
        ),
        None => "no joint adjustment".into(),
    };
    let helmert = match &o.helmert_similarity {
        Some(h) => format!(
            "Helmert scale {:.7} (grid factor {:.7}), s0 {:.3}",
            h.fit.scale,
            o.scale_factor,
            h.fit.s0.unwrap_or(f64::NAN)
        ),
        None => "no Helmert fit".into(),
    };
    format!(
        "georef: {} stations in {}, k = {:.7}, γ = {:.4}°; {joint}; {helmert}",
        o.poses.len(),
        o.crs,
        o.scale_factor,
        o.convergence.to_degrees()
    )
}

/// The residuals of the result, one line per station and observation.
fn residual_table(o: &georef::Outcome) -> String {
    let (title, rows) = match (&o.joint, &o.helmert_rigid) {
        (Some(j), _) if o.method == Method::Joint => ("joint adjustment", &j.residuals),
        (_, Some(h)) => ("rigid Helmert fit", &h.residuals),
        (Some(j), None) => ("joint adjustment", &j.residuals),
        (None, None) => return "georef: no residuals".into(),
    };
    let mut s = format!(
        "georef residuals ({title}), adjusted − observed:\n{:<8} {:<18} {:>9} {:>9} {:>7} {:>7} {:>6}\n",
        "station", "observation", "vE/vθ", "vN", "|v|/σ", "w", "r"
    );
    for r in rows {
        let heading = r.observation.starts_with("heading:");
        let (a, b) = if heading {
            (format!("{:.4}°", r.v[0].to_degrees()), String::new())
        } else {
            (format!("{:.4}", r.v[0]), format!("{:.4}", r.v[1]))
        };
        s += &format!(
            "{:<8} {:<18} {:>9} {:>9} {:>7.2} {:>7} {:>6}{}\n",
            r.name,
            r.observation,
            a,
            b,
            r.normalized,
            r.w.map_or(String::new(), |w| format!("{w:.2}")),
            r.redundancy.map_or(String::new(), |x| format!("{x:.2}")),
            if r.rejected { "  rejected" } else { "" }
        );
    }
    s
}
