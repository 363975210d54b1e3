//! `stopgo capture`: record a stop-and-go survey from the instruments over serial.

use crate::Outcome;
use crate::cli::{Context, POSITIVE};
use anyhow::{Context as _, bail};
use clap::Args;
use std::io::BufRead;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;
use stopgo::capture::emulator::{self, Emulator, EmulatorOptions};
use stopgo::capture::probe::probe;
use stopgo::capture::scip_driver::ScanMode;
use stopgo::capture::{CaptureParams, Control, DeviceSpec, Key, Status, record};
use stopgo::io::Files;
use stopgo::io::mcap::SurveyWriter;

#[derive(Args)]
#[command(
    after_help = "Stations: press Enter to start one and Enter again to end it (type a \
    name before Enter to name it), or give --dwell to end each after that time once the \
    scans and fixes wanted are in. With --dwell and --stations FILE the recording runs \
    unattended and ends after the last planned station. Ctrl-C (or `q` Enter) ends the \
    recording and finalises the file; what was recorded up to the last second survives a \
    crash or a cut cable either way.\n\n\
Examples:\n  \
    stopgo capture --lidar /dev/ttyACM0 --gnss scanner=/dev/ttyUSB0:115200 --gnss target=/dev/ttyUSB1 -o site.mcap\n  \
    stopgo capture --emulate sample-data/yard/raw --stations sample-data/yard/stations.csv --dwell 10s -o desk.mcap\n  \
    stopgo ingest --stations markers site.mcap -o survey.mcap\n  \
    stopgo capture --probe /dev/ttyUSB0"
)]
pub struct CaptureArgs {
    /// The laser scanner (SCIP 2.0): DEVICE[:BAUD], baud 115200 by default.
    #[arg(long, value_name = "DEVICE[:BAUD]")]
    pub lidar: Option<String>,
    /// A GNSS receiver streaming NMEA: NAME=DEVICE[:BAUD] (repeatable; baud 115200 by default).
    #[arg(long = "gnss", value_name = "NAME=DEVICE[:BAUD]")]
    pub gnss: Vec<String>,
    /// The recording (MCAP); written as data arrive.
    #[arg(short, long, required_unless_present = "probe")]
    pub output: Option<String>,
    /// Overwrite an existing output.
    #[arg(long)]
    pub force: bool,
    /// How the scanner is driven.
    #[arg(long, value_enum, default_value_t = ScanMode::Gd)]
    pub mode: ScanMode,
    /// Scans each station needs.
    #[arg(long, default_value_t = 3)]
    pub scans: u32,
    /// Fixes of each antenna each station needs.
    #[arg(long, default_value_t = 5)]
    pub fixes: u32,
    /// End each station by itself after this time (e.g. 10s, 500ms, 2m).
    #[arg(long, value_parser = parse_duration)]
    pub dwell: Option<Duration>,
    /// Planned station names in order: one per line, or a CSV whose first column is `name`.
    #[arg(long, value_name = "FILE")]
    pub stations: Option<String>,
    /// SCIP cluster count: adjacent steps merged into one beam.
    #[arg(long, default_value_t = 1)]
    pub cluster: u32,
    /// md only: scans skipped between two sent (0–9).
    #[arg(long, default_value_t = 0)]
    pub skip: u32,
    /// Finalise the recording when a dropped device stays away this long.
    #[arg(long, value_parser = parse_duration, default_value = "30s")]
    pub reopen_timeout: Duration,
    /// Run against built-in emulators serving a survey folder's laser.scip and gnss-*.nmea.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["lidar", "gnss"])]
    pub emulate: Option<String>,
    /// Emulators run this many times faster than the instruments (scan and epoch rates).
    #[arg(value_parser = POSITIVE, long, default_value_t = 1.0, requires = "emulate")]
    pub emulate_speed: f64,
    /// Identify the device on DEVICE[:BAUD] (NMEA receiver or SCIP 2.0 scanner) and exit.
    #[arg(long, value_name = "DEVICE[:BAUD]", conflicts_with_all = ["lidar", "gnss", "emulate"])]
    pub probe: Option<String>,
}

/// `10s`, `500ms`, `2m`, or plain seconds.
fn parse_duration(s: &str) -> Result<Duration, String> {
    let (num, scale) = if let Some(n) = s.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = s.strip_suffix('s') {
        (n, 1.0)
    } else if let Some(n) = s.strip_suffix('m') {
        (n, 60.0)
    } else {
        (s, 1.0)
    };
    num.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite() && *v >= 0.0)
        .map(|v| Duration::from_secs_f64(v * scale))
        .ok_or_else(|| format!("expected a duration like 10s, 500ms or 2m, found '{s}'"))
}

/// Starts the emulators of a survey folder and points `params` at their devices.
fn start_emulators(
    ctx: &Context,
    dir: &str,
    speed: f64,
    params: &mut CaptureParams,
) -> anyhow::Result<Vec<Emulator>> {
    let options = EmulatorOptions {
        speed,
        ..Default::default()
    };
    let folder = emulator::start_folder(std::path::Path::new(dir), &options)
        .with_context(|| format!("--emulate {dir}"))?;
    ctx.info(&format!("emulated laser on {}", folder.lidar.path));
    for (antenna, device) in &folder.gnss {
        ctx.info(&format!("emulated receiver {antenna} on {}", device.path));
    }
    params.lidar = Some(folder.lidar);
    params.gnss.extend(folder.gnss);
    Ok(folder.emulators)
}

fn status_line(s: &Status) -> String {
    let mut parts = Vec::new();
    parts.push(match &s.station {
        Some((name, t)) => format!("station {name} {t:.1} s"),
        None => format!("moving ({} stations done)", s.stations_done),
    });
    parts.push(format!("{} scans, {:.1}/s", s.scans, s.scan_rate));
    for a in &s.antennas {
        let q = a.quality.map_or("no fix", |q| q.as_str());
        let sigma = a
            .sigma_m
            .map_or(String::new(), |v| format!(" σ {:.3} m", v));
        parts.push(format!("{} {q} {} sat{sigma}", a.name, a.satellites));
    }
    if s.bad > 0 {
        parts.push(format!("{} bad lines", s.bad));
    }
    if !s.away.is_empty() {
        parts.push(format!("AWAY: {}", s.away.join(", ")));
    }
    parts.join(" | ")
}

pub fn run(ctx: &Context, a: CaptureArgs) -> anyhow::Result<Outcome> {
    if let Some(p) = &a.probe {
        let spec = DeviceSpec::parse(p, 0)?;
        let baud = (spec.baud > 0).then_some(spec.baud);
        let found = probe(&spec.path, baud, Duration::from_millis(1500))?;
        println!("{}: {found}", spec.path);
        return Ok(Outcome::Ok);
    }
    let output = a.output.clone().context("-o FILE is required")?;
    if std::path::Path::new(&output).exists() && !a.force {
        bail!("{output} exists: a recording is never overwritten without --force");
    }
    Files::new()
        .reads_if(a.stations.as_ref())
        .writes_path(&output)
        .check()?;
    let (params, _emulators) = params_and_devices(ctx, &a)?;

    let stop = Arc::new(AtomicBool::new(false));
    stopgo::io::path::stop_on_interrupt(stop.clone());
    let keys = (!params.unattended()).then(|| operator_keys(ctx));

    let file = std::fs::File::create(&output).with_context(|| format!("cannot create {output}"))?;
    // Small chunks: a cut loses at most the last flush interval.
    let mut writer = SurveyWriter::with_chunk_size(file, 64 * 1024)?;
    let bar = ctx.progress.then(|| {
        let b = indicatif::ProgressBar::new_spinner();
        b.enable_steady_tick(Duration::from_millis(200));
        b
    });
    let mut on_status = |s: &Status| {
        if let Some(b) = &bar {
            b.set_message(status_line(s));
        }
    };
    // indicatif draws nothing when stderr is no terminal: the messages must still show.
    let mut on_message = |m: &str| match &bar {
        Some(b) if !b.is_hidden() => b.println(m),
        _ if !ctx.quiet => eprintln!("{m}"),
        _ => {}
    };
    let result = record(
        &params,
        &mut writer,
        Control {
            stop,
            keys,
            status: &mut on_status,
            message: &mut on_message,
        },
    );
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let outcome = match result {
        Ok(o) => o,
        Err(e) => {
            // Nothing was recorded when the devices did not answer at the start.
            drop(writer);
            let _ = std::fs::remove_file(&output);
            return Err(e.into());
        }
    };
    report(ctx, &output, &outcome);
    Ok(if outcome.lost_data() {
        Outcome::LostData
    } else {
        Outcome::Ok
    })
}

/// The recording's parameters from the command line, and the devices: the emulators of
/// `--emulate DIR` (running while the handles live), or `--lidar` and `--gnss`.
fn params_and_devices(
    ctx: &Context,
    a: &CaptureArgs,
) -> anyhow::Result<(CaptureParams, Vec<Emulator>)> {
    let mut params = CaptureParams {
        scan_mode: a.mode,
        cluster: a.cluster.max(1),
        skip: a.skip.min(9),
        scans_per_station: a.scans,
        fixes_per_station: a.fixes,
        dwell_s: a.dwell.map(|d| d.as_secs_f64()),
        reopen_timeout_s: a.reopen_timeout.as_secs_f64(),
        ..Default::default()
    };
    if let Some(f) = &a.stations {
        params.planned =
            stopgo::io::text::read_station_names(f).with_context(|| format!("--stations {f}"))?;
    }
    let emulators = match &a.emulate {
        Some(dir) => start_emulators(ctx, dir, a.emulate_speed, &mut params)?,
        None => {
            params.lidar = a
                .lidar
                .as_deref()
                .map(|l| DeviceSpec::parse(l, 115_200))
                .transpose()?;
            for g in &a.gnss {
                let (name, dev) = g
                    .split_once('=')
                    .with_context(|| format!("--gnss {g}: expected NAME=DEVICE[:BAUD]"))?;
                params
                    .gnss
                    .push((name.to_string(), DeviceSpec::parse(dev, 115_200)?));
            }
            Vec::new()
        }
    };
    if params.lidar.is_none() && params.gnss.is_empty() {
        bail!("nothing to record: give --lidar and/or --gnss (or --emulate DIR)");
    }
    Ok((params, emulators))
}

/// The operator's keys, read from stdin on a thread of their own: Enter starts and ends a
/// station (a line typed first names it), `q` ends the recording.
fn operator_keys(ctx: &Context) -> std::sync::mpsc::Receiver<Key> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::stdin().lock().lines() {
            let Ok(line) = line else { break };
            let key = if line.trim() == "q" {
                Key::Quit
            } else {
                Key::Enter(line)
            };
            if tx.send(key).is_err() {
                break;
            }
        }
    });
    if !ctx.quiet {
        eprintln!(
            "Enter starts a station (type a name first to name it), Enter again ends it; q Enter or Ctrl-C ends the recording."
        );
    }
    rx
}

/// What was recorded, what the clocks showed, and what was lost, on stderr.
fn report(ctx: &Context, output: &str, outcome: &stopgo::capture::CaptureOutcome) {
    let fixes: Vec<String> = outcome
        .fixes
        .iter()
        .map(|(k, v)| format!("{v} fixes {k}"))
        .collect();
    ctx.info(&format!(
        "{output}: {} stations, {} scans, {}; {}",
        outcome.stations.len(),
        outcome.scans,
        fixes.join(", "),
        outcome.ended
    ));
    for (k, c) in outcome.clocks.iter().enumerate() {
        let run = if outcome.clocks.len() > 1 {
            format!(" (run {} of {}: reopened)", k + 1, outcome.clocks.len())
        } else {
            String::new()
        };
        ctx.info(&format!(
            "scanner clock{run}: drift {:+.1} ppm, arrival delay above the envelope median {:.2} ms, max {:.2} ms ({} scans)",
            c.drift_ppm, c.delay_median_ms, c.delay_max_ms, c.pairs
        ));
    }
    for (antenna, lag) in &outcome.gnss_arrival_lag_ms {
        if lag.abs() > 500.0 {
            ctx.warn(&format!(
                "{antenna}: fixes arrive {lag:.0} ms from their GNSS time: the host clock is off, \
                 so scans (host time) and fixes (GNSS time) will not line up; sync it (chrony, NTP)"
            ));
        }
    }
    for (what, n) in &outcome.bad {
        ctx.warn(&format!("{what}: {n} dropped"));
    }
    for g in &outcome.gaps {
        let until = g.to_ns.map_or("never came back".to_string(), |t| {
            format!("back after {:.1} s", (t - g.from_ns) as f64 / 1e9)
        });
        ctx.warn(&format!("{} lost ({}), {until}", g.device, g.reason));
    }
    if !outcome.ended.as_intended() {
        ctx.warn(&format!("recording ended: {}", outcome.ended));
    }
}
