//! A recording session: one thread per device, and this loop that writes what they send
//! to the survey file as it arrives, keeps the station markers, maps the scanner's clock
//! to the host's, records the gaps of devices that drop out (and reopens them), and
//! finalises the file when the last station is done, on Ctrl-C or when a device stays away.
//!
//! Time base: scans are stamped on the host clock (through [`ClockMap`]), fixes with the
//! receivers' UTC; the host clock should follow UTC (NTP, chrony) — the outcome reports
//! how far the receivers' arrival is from their own time, so a bad host clock shows.

use super::clock::{ClockFit, ClockMap};
use super::nmea_receiver::{Epoch, NmeaReceiver};
use super::port::{DeviceSpec, now_ns};
use super::scip_driver::{Reply, ScanMode, ScanResult, ScipDriver};
use crate::error::{Error, Result};
use crate::io::mcap::{PROVENANCE, Provenance, SurveyWriter, topics};
use crate::model::{FixQuality, RawLine, Scan, Station};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::time::{Duration, Instant};

/// What to record and how.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CaptureParams {
    /// The laser scanner (SCIP 2.0), if any.
    pub lidar: Option<DeviceSpec>,
    /// GNSS receivers by antenna name (`scanner`, `target`).
    pub gnss: Vec<(String, DeviceSpec)>,
    /// Single scans at stations (`gd`) or a continuous stream (`md`).
    pub scan_mode: ScanMode,
    /// Adjacent steps merged into one beam (SCIP cluster count), ≥ 1.
    pub cluster: u32,
    /// `md` only: scans skipped between two sent (SCIP scan interval), 0–9.
    pub skip: u32,
    /// Scans a station needs before it may end.
    pub scans_per_station: u32,
    /// Fixes of every antenna a station needs before it may end.
    pub fixes_per_station: u32,
    /// End a station by itself after this many seconds (and the scans and fixes wanted);
    /// `None`: the operator ends it.
    pub dwell_s: Option<f64>,
    /// Planned station names, in order.
    pub planned: Vec<String>,
    /// Seconds a dropped device may stay away before the recording is finalised.
    pub reopen_timeout_s: f64,
    /// Seconds between flushes of the file (so a cut loses at most this much), ≤ 1.
    pub flush_interval_s: f64,
    /// Seconds a receiver has to send its first valid sentence.
    pub startup_timeout_s: f64,
    /// Frame of the scans.
    pub frame_id: String,
}

impl Default for CaptureParams {
    fn default() -> Self {
        CaptureParams {
            lidar: None,
            gnss: Vec::new(),
            scan_mode: ScanMode::Gd,
            cluster: 1,
            skip: 0,
            scans_per_station: 3,
            fixes_per_station: 5,
            dwell_s: None,
            planned: Vec::new(),
            reopen_timeout_s: 30.0,
            flush_interval_s: 0.5,
            startup_timeout_s: 4.0,
            frame_id: "laser".into(),
        }
    }
}

impl CaptureParams {
    /// With a dwell and planned stations nothing needs the keyboard: the recording
    /// starts the first station at once and ends after the last.
    pub fn unattended(&self) -> bool {
        self.dwell_s.is_some() && !self.planned.is_empty()
    }
}

/// What the operator typed.
#[derive(Debug, Clone, PartialEq)]
pub enum Key {
    /// Enter, with the text typed before it (a station name, or nothing).
    Enter(String),
    /// End the recording.
    Quit,
}

/// One antenna on the status line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AntennaStatus {
    pub name: String,
    pub quality: Option<FixQuality>,
    pub satellites: u32,
    /// Horizontal σ (the larger of east and north), m, from GST when the receiver sends it.
    pub sigma_m: Option<f64>,
    pub fixes: u64,
}

/// The live state, for the status line.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Status {
    /// (name, seconds at it) of the station in progress.
    pub station: Option<(String, f64)>,
    pub stations_done: u32,
    pub scans: u64,
    /// Scans per second over the last few seconds.
    pub scan_rate: f64,
    pub antennas: Vec<AntennaStatus>,
    /// Lines or replies dropped for a bad checksum or form.
    pub bad: u64,
    /// Devices away now.
    pub away: Vec<String>,
}

/// A device's absence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gap {
    pub device: String,
    pub reason: String,
    pub from_ns: u64,
    /// `None`: it never came back.
    pub to_ns: Option<u64>,
}

/// How the recording ended and what it holds.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CaptureOutcome {
    pub stations: Vec<Station>,
    pub scans: u64,
    pub fixes: BTreeMap<String, u64>,
    /// Dropped lines or replies: (device, reason) → count.
    pub bad: BTreeMap<String, u64>,
    /// Sensor status reports other than data, by message.
    pub sensor_status: BTreeMap<String, u64>,
    pub gaps: Vec<Gap>,
    /// The scanner's clock against the host's, one fit for each run of the scanner
    /// between reopens: a scanner that comes back restarts its counter.
    pub clocks: Vec<ClockFit>,
    /// Per antenna: median of (host arrival − receiver time), ms: the host clock's error
    /// against GNSS time plus the serial delay.
    pub gnss_arrival_lag_ms: BTreeMap<String, f64>,
    /// Why it ended.
    pub ended: Ended,
}

/// Why a recording ended: as planned or asked for, or because a device went.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
#[serde(into = "String")]
pub enum Ended {
    /// The operator stopped it before every device had answered.
    StoppedBeforeReady,
    /// Until something else ends it, a recording ends when its devices stop sending.
    #[default]
    DevicesStopped,
    /// An unattended recording finished its planned stations.
    LastPlannedStation,
    /// The operator stopped it (q, Ctrl-C).
    Stopped,
    /// A device was away for longer than the reopen timeout.
    DeviceAway {
        device: String,
        timeout_s: f64,
        reason: String,
    },
}

impl Ended {
    /// Whether it ended as planned or as the operator asked.
    pub fn as_intended(&self) -> bool {
        matches!(
            self,
            Ended::StoppedBeforeReady | Ended::LastPlannedStation | Ended::Stopped
        )
    }
}

impl std::fmt::Display for Ended {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Ended::StoppedBeforeReady => {
                write!(f, "stopped by the operator before every device answered")
            }
            Ended::DevicesStopped => write!(f, "every device stopped"),
            Ended::LastPlannedStation => write!(f, "last planned station done"),
            Ended::Stopped => write!(f, "stopped by the operator"),
            Ended::DeviceAway {
                device,
                timeout_s,
                reason,
            } => write!(f, "{device} away for more than {timeout_s} s ({reason})"),
        }
    }
}

impl From<Ended> for String {
    fn from(e: Ended) -> String {
        e.to_string()
    }
}

impl CaptureOutcome {
    /// Whether something was lost (a device gone for good, dropped lines).
    pub fn lost_data(&self) -> bool {
        !self.bad.is_empty() || self.gaps.iter().any(|g| g.to_ns.is_none())
    }
}

/// The operator's side: Ctrl-C, keys, and where status and messages go.
pub struct Control<'a> {
    pub stop: Arc<AtomicBool>,
    pub keys: Option<Receiver<Key>>,
    pub status: &'a mut dyn FnMut(&Status),
    pub message: &'a mut dyn FnMut(&str),
}

/// The raw topic of the laser.
pub const RAW_SCIP: &str = "/raw/scip";

enum Event {
    Ready {
        device: String,
        info: BTreeMap<String, String>,
        raw: Vec<RawLine>,
    },
    Scan {
        scan: Scan,
        sensor_ms: u32,
        arrival_ns: u64,
        raw: Vec<RawLine>,
    },
    Dropped {
        device: String,
        reason: String,
        raw: Vec<RawLine>,
    },
    SensorStatus {
        message: String,
        raw: Vec<RawLine>,
    },
    Epoch {
        antenna: String,
        epoch: Epoch,
    },
    /// Wire text without a decode (the `QT` reply).
    Raw {
        device: String,
        raw: Vec<RawLine>,
    },
    Lost {
        device: String,
        reason: String,
    },
    Back {
        device: String,
    },
    Failed {
        error: Error,
    },
}

struct Shared {
    stop: Arc<AtomicBool>,
    tx: Sender<Event>,
}

/// Records until the last station, Ctrl-C, `q`, or a device away longer than allowed.
///
/// # Errors
/// A device that cannot be opened or identified at the start (wrong path, permissions,
/// wrong baud rate), or a write error on the file. Later device trouble is a gap, not an
/// error.
pub fn record<W: Write + Seek>(
    params: &CaptureParams,
    writer: &mut SurveyWriter<W>,
    control: Control<'_>,
) -> Result<CaptureOutcome> {
    let (tx, rx) = channel();
    let devices_stop = Arc::new(AtomicBool::new(false));
    let wanted = Arc::new(AtomicU32::new(0));
    let mut threads = Vec::new();
    let mut expected = 0;
    if let Some(spec) = &params.lidar {
        let (p, s, w) = (params.clone(), spec.clone(), wanted.clone());
        let shared = Shared {
            stop: devices_stop.clone(),
            tx: tx.clone(),
        };
        threads.push(std::thread::spawn(move || {
            laser_thread(&p, &s, &shared, &w)
        }));
        expected += 1;
    }
    for (antenna, spec) in &params.gnss {
        let (p, s, a) = (params.clone(), spec.clone(), antenna.clone());
        let shared = Shared {
            stop: devices_stop.clone(),
            tx: tx.clone(),
        };
        threads.push(std::thread::spawn(move || gnss_thread(&p, &a, &s, &shared)));
        expected += 1;
    }
    drop(tx);
    let mut session = Session::new(params, writer, control, wanted);
    let result = session.run(&rx, expected);
    devices_stop.store(true, Ordering::SeqCst);
    for t in threads {
        let _ = t.join();
    }
    // What the devices sent while stopping (the QT reply) is part of the recording.
    if result.is_ok() {
        while let Ok(e) = rx.try_recv() {
            session.handle(e)?;
        }
    }
    result?;
    session.finish()
}

fn raw_lines(source: &str, reply: &Reply, counter: &mut u64) -> Vec<RawLine> {
    reply
        .lines
        .iter()
        .chain(std::iter::once(&String::new()))
        .map(|l| {
            *counter += 1;
            RawLine {
                stamp_ns: reply.arrival_ns,
                source: source.into(),
                line: *counter,
                text: l.clone(),
            }
        })
        .collect()
}

fn laser_thread(params: &CaptureParams, spec: &DeviceSpec, sh: &Shared, wanted: &AtomicU32) {
    let device = "laser".to_string();
    let mut line = 0u64;
    let mut first = true;
    while !sh.stop.load(Ordering::SeqCst) {
        let started = spec
            .open()
            .and_then(|port| ScipDriver::start(&spec.path, port, spec.baud, &params.frame_id));
        let mut d = match started {
            Ok(d) => d,
            Err(error) if first => {
                let _ = sh.tx.send(Event::Failed { error });
                return;
            }
            Err(_) => {
                std::thread::sleep(Duration::from_millis(200));
                continue;
            }
        };
        if !first {
            let _ = sh.tx.send(Event::Back {
                device: device.clone(),
            });
        }
        first = false;
        let mut raw = Vec::new();
        for r in &d.setup_replies {
            raw.extend(raw_lines(&spec.path, r, &mut line));
        }
        let info = BTreeMap::from([
            ("device".into(), spec.to_string()),
            (
                "version".into(),
                serde_json::to_string(&d.version).unwrap_or_default(),
            ),
            (
                "geometry".into(),
                serde_json::to_string(&d.geometry).unwrap_or_default(),
            ),
            (
                "state".into(),
                serde_json::to_string(&d.state).unwrap_or_default(),
            ),
        ]);
        let _ = sh.tx.send(Event::Ready {
            device: device.clone(),
            info,
            raw,
        });
        let reason = match scan_loop(params, spec, sh, wanted, &mut d, &mut line) {
            Ok(()) => {
                if let Some(r) = d.quit() {
                    let _ = sh.tx.send(Event::Raw {
                        device,
                        raw: raw_lines(&spec.path, &r, &mut line),
                    });
                }
                return;
            }
            Err(e) => e.to_string(),
        };
        let _ = sh.tx.send(Event::Lost {
            device: device.clone(),
            reason,
        });
    }
}

/// Scans until stopped (`Ok`) or the device fails (`Err`).
fn scan_loop(
    params: &CaptureParams,
    spec: &DeviceSpec,
    sh: &Shared,
    wanted: &AtomicU32,
    d: &mut ScipDriver<Box<dyn serialport::SerialPort>>,
    line: &mut u64,
) -> Result<()> {
    let silent = || Error::file(&spec.path, "no reply for 1.5 s");
    if params.scan_mode == ScanMode::Md {
        d.start_continuous(params.cluster, params.skip)?;
    }
    while !sh.stop.load(Ordering::SeqCst) {
        let result = match params.scan_mode {
            ScanMode::Gd => {
                if wanted.load(Ordering::SeqCst) == 0 {
                    std::thread::sleep(Duration::from_millis(5));
                    continue;
                }
                d.single(params.cluster)?.ok_or_else(silent)?
            }
            ScanMode::Md => match d.next(Instant::now() + Duration::from_millis(1500))? {
                Some(r) => r,
                None => return Err(silent()),
            },
        };
        let event = match result {
            ScanResult::Scan {
                scan,
                sensor_ms,
                reply,
            } => {
                // Only a good scan counts towards the station's.
                let _ =
                    wanted.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |w| w.checked_sub(1));
                Event::Scan {
                    scan,
                    sensor_ms,
                    arrival_ns: reply.arrival_ns,
                    raw: raw_lines(&spec.path, &reply, line),
                }
            }
            ScanResult::Bad { reason, reply } => Event::Dropped {
                device: "laser".into(),
                reason,
                raw: raw_lines(&spec.path, &reply, line),
            },
            ScanResult::Status { message, reply } => Event::SensorStatus {
                message,
                raw: raw_lines(&spec.path, &reply, line),
            },
        };
        if sh.tx.send(event).is_err() {
            return Ok(());
        }
    }
    Ok(())
}

fn gnss_thread(params: &CaptureParams, antenna: &str, spec: &DeviceSpec, sh: &Shared) {
    let mut first = true;
    while !sh.stop.load(Ordering::SeqCst) {
        let port = match spec.open() {
            Ok(p) => p,
            Err(error) if first => {
                let _ = sh.tx.send(Event::Failed { error });
                return;
            }
            Err(_) => {
                std::thread::sleep(Duration::from_millis(200));
                continue;
            }
        };
        let mut rx = NmeaReceiver::new(antenna, &spec.path, port);
        let mut ready = false;
        let startup = Instant::now() + Duration::from_secs_f64(params.startup_timeout_s);
        let reason = loop {
            if sh.stop.load(Ordering::SeqCst) {
                return;
            }
            let epoch = match rx.next_epoch(Instant::now() + Duration::from_millis(200)) {
                Ok(e) => e,
                Err(e) => break format!("{}: {e}", spec.path),
            };
            if !ready && !rx.sentences.is_empty() {
                ready = true;
                if !first {
                    let _ = sh.tx.send(Event::Back {
                        device: antenna.to_string(),
                    });
                }
                first = false;
                let _ = sh.tx.send(Event::Ready {
                    device: antenna.to_string(),
                    info: BTreeMap::from([("device".into(), spec.to_string())]),
                    raw: Vec::new(),
                });
            }
            if !ready && Instant::now() > startup {
                let (bytes, binary) = rx.bytes();
                let hint = if bytes > 0 && binary * 4 >= bytes {
                    format!(
                        "{bytes} bytes came but not as text: wrong baud rate? ({} set; receivers use 4800–115200, set it with {}:BAUD)",
                        spec.baud, spec.path
                    )
                } else if bytes > 0 {
                    format!(
                        "{bytes} bytes of text came but no valid NMEA sentence: is it a GNSS receiver? try --probe"
                    )
                } else {
                    "nothing came: is the receiver powered and set to output NMEA on this port?"
                        .into()
                };
                let error = Error::file(
                    &spec.path,
                    format!(
                        "antenna {antenna}: no NMEA sentence within {} s: {hint}",
                        params.startup_timeout_s
                    ),
                );
                if first {
                    let _ = sh.tx.send(Event::Failed { error });
                    return;
                }
                break error.to_string();
            }
            if let Some(epoch) = epoch {
                let event = Event::Epoch {
                    antenna: antenna.to_string(),
                    epoch,
                };
                if sh.tx.send(event).is_err() {
                    return;
                }
            }
        };
        if ready {
            let _ = sh.tx.send(Event::Lost {
                device: antenna.to_string(),
                reason,
            });
        }
    }
}

struct Active {
    id: u32,
    name: String,
    start_ns: u64,
    started: Instant,
    scans: u32,
    /// Stamp of the first scan counted for the station.
    first_scan_ns: Option<u64>,
    fixes: BTreeMap<String, u32>,
}

struct Session<'a, 'c, W: Write + Seek> {
    p: &'a CaptureParams,
    w: &'a mut SurveyWriter<W>,
    c: Control<'c>,
    wanted: Arc<AtomicU32>,
    clock: ClockMap,
    /// The fits of the scanner's earlier runs, before it was reopened.
    clocks: Vec<ClockFit>,
    out: CaptureOutcome,
    active: Option<Active>,
    next_id: u32,
    antennas: BTreeMap<String, AntennaStatus>,
    lags: BTreeMap<String, Vec<f64>>,
    recent_scans: std::collections::VecDeque<Instant>,
    device_info: BTreeMap<String, BTreeMap<String, String>>,
    ready: usize,
    raw_lines: BTreeMap<String, u64>,
}

impl<'a, 'c, W: Write + Seek> Session<'a, 'c, W> {
    fn new(
        p: &'a CaptureParams,
        w: &'a mut SurveyWriter<W>,
        c: Control<'c>,
        wanted: Arc<AtomicU32>,
    ) -> Self {
        let antennas = p
            .gnss
            .iter()
            .map(|(a, _)| {
                (
                    a.clone(),
                    AntennaStatus {
                        name: a.clone(),
                        quality: None,
                        satellites: 0,
                        sigma_m: None,
                        fixes: 0,
                    },
                )
            })
            .collect();
        Session {
            p,
            w,
            c,
            wanted,
            clock: ClockMap::default(),
            clocks: Vec::new(),
            out: CaptureOutcome::default(),
            active: None,
            next_id: 0,
            antennas,
            lags: BTreeMap::new(),
            recent_scans: Default::default(),
            device_info: BTreeMap::new(),
            ready: 0,
            raw_lines: BTreeMap::new(),
        }
    }

    /// The recording's provenance: capture's parameters and when it started.
    fn write_provenance(&mut self) -> Result<()> {
        let mut parameters = serde_json::to_value(self.p)
            .map_err(|e| Error::library("serde_json", format!("capture's parameters: {e}")))?;
        if let Some(obj) = parameters.as_object_mut() {
            obj.insert("started_ns".into(), now_ns().into());
        }
        self.w.metadata(
            PROVENANCE,
            Provenance::of("capture", parameters, Vec::new()).record(),
        )
    }

    /// Waits for every device to answer; false when the operator stopped first.
    fn wait_until_ready(&mut self, rx: &Receiver<Event>, expected: usize) -> Result<bool> {
        while self.ready < expected {
            if self.c.stop.load(Ordering::SeqCst) {
                self.out.ended = Ended::StoppedBeforeReady;
                return Ok(false);
            }
            match rx.recv_timeout(Duration::from_millis(100)) {
                Ok(e) => self.handle(e)?,
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        Ok(true)
    }

    /// The operator's keys since the last look: Enter starts or ends a station, q stops.
    fn operator_keys(&mut self) -> Result<()> {
        let keys: Vec<Key> = self
            .c
            .keys
            .as_ref()
            .map(|k| k.try_iter().collect())
            .unwrap_or_default();
        for k in keys {
            match k {
                Key::Quit => self.c.stop.store(true, Ordering::SeqCst),
                Key::Enter(name) => {
                    if self.active.is_some() {
                        self.end_station()?;
                    } else {
                        self.start_station(name);
                    }
                }
            }
        }
        Ok(())
    }

    /// How the recording ends when a device has been away longer than the reopen timeout.
    fn device_away_too_long(&self) -> Option<Ended> {
        let limit = self.p.reopen_timeout_s * 1e9;
        self.out
            .gaps
            .iter()
            .find(|g| g.to_ns.is_none() && (now_ns() - g.from_ns) as f64 > limit)
            .map(|g| Ended::DeviceAway {
                device: g.device.clone(),
                timeout_s: self.p.reopen_timeout_s,
                reason: g.reason.clone(),
            })
    }

    fn run(&mut self, rx: &Receiver<Event>, expected: usize) -> Result<()> {
        self.write_provenance()?;
        // Every device must answer before the first station.
        if !self.wait_until_ready(rx, expected)? {
            return Ok(());
        }
        (self.c.message)("recording");
        if self.p.unattended() {
            self.start_station(String::new());
        }
        let mut last_flush = Instant::now();
        let mut last_status = Instant::now();
        let flush_every = Duration::from_secs_f64(self.p.flush_interval_s.clamp(0.01, 1.0));
        loop {
            match rx.recv_timeout(Duration::from_millis(20)) {
                Ok(e) => self.handle(e)?,
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    self.out.ended = Ended::DevicesStopped;
                    break;
                }
            }
            self.operator_keys()?;
            if self.station_complete() {
                self.end_station()?;
                if self.p.unattended() {
                    if (self.next_id as usize) < self.p.planned.len() {
                        self.start_station(String::new());
                    } else {
                        self.out.ended = Ended::LastPlannedStation;
                        break;
                    }
                }
            }
            if self.c.stop.load(Ordering::SeqCst) {
                self.out.ended = Ended::Stopped;
                break;
            }
            if let Some(ended) = self.device_away_too_long() {
                self.out.ended = ended;
                break;
            }
            if last_flush.elapsed() >= flush_every {
                self.w.flush()?;
                last_flush = Instant::now();
            }
            if last_status.elapsed() >= Duration::from_millis(200) {
                let s = self.status();
                (self.c.status)(&s);
                last_status = Instant::now();
            }
        }
        self.end_station()
    }

    fn station_complete(&self) -> bool {
        let (Some(a), Some(dwell)) = (&self.active, self.p.dwell_s) else {
            return false;
        };
        let scans_ok = self.p.lidar.is_none() || a.scans >= self.p.scans_per_station;
        let fixes_ok = self
            .p
            .gnss
            .iter()
            .all(|(n, _)| a.fixes.get(n).copied().unwrap_or(0) >= self.p.fixes_per_station);
        a.started.elapsed().as_secs_f64() >= dwell && scans_ok && fixes_ok
    }

    fn start_station(&mut self, typed: String) {
        let id = self.next_id;
        self.next_id += 1;
        let name = if !typed.trim().is_empty() {
            typed.trim().to_string()
        } else if let Some(n) = self.p.planned.get(id as usize) {
            n.clone()
        } else {
            format!("S{}", id + 1)
        };
        if self.p.scan_mode == ScanMode::Gd {
            self.wanted
                .store(self.p.scans_per_station, Ordering::SeqCst);
        }
        (self.c.message)(&format!("station {name}: started"));
        self.active = Some(Active {
            id,
            name,
            start_ns: now_ns(),
            started: Instant::now(),
            scans: 0,
            first_scan_ns: None,
            fixes: BTreeMap::new(),
        });
    }

    fn end_station(&mut self) -> Result<()> {
        let Some(a) = self.active.take() else {
            return Ok(());
        };
        self.wanted.store(0, Ordering::SeqCst);
        // In GD mode every scan the station counted was requested by it, so it is the
        // station's, and `ingest --stations markers` finds it by stamp: the marker begins no
        // later than the first. That stamp is the clock map's estimate of when the scan was
        // taken and can fall a millisecond or two before the request (seen in the
        // emulator's 20× replay, stations 1.4 ms apart); the marker stays after the last
        // one's end. In MD mode a scan in flight at the start was taken before it.
        let after_last = self.out.stations.last().map_or(0, |m| m.end_ns + 1);
        let start_ns = match a.first_scan_ns {
            Some(first) if self.p.scan_mode == ScanMode::Gd => {
                first.min(a.start_ns).max(after_last)
            }
            _ => a.start_ns,
        };
        let marker = Station {
            id: a.id,
            name: a.name.clone(),
            start_ns,
            end_ns: now_ns(),
            scans_fused: a.scans,
            scan: None,
        };
        self.w.write(topics::STATIONS, &marker)?;
        // A marker is the survey's structure: push it out at once.
        self.w.flush()?;
        (self.c.message)(&format!(
            "station {}: {} scans, {} in {:.1} s",
            a.name,
            a.scans,
            a.fixes
                .iter()
                .map(|(k, v)| format!("{v} fixes {k}"))
                .collect::<Vec<_>>()
                .join(", "),
            a.started.elapsed().as_secs_f64()
        ));
        self.out.stations.push(marker);
        Ok(())
    }

    /// Writes raw lines numbered in the order the channel received them (across reopens,
    /// and with the session's own `#` comments on gaps among them).
    fn write_raw(&mut self, topic: &str, raw: &[RawLine]) -> Result<()> {
        for l in raw {
            let n = self.raw_lines.entry(topic.to_string()).or_default();
            *n += 1;
            let line = RawLine {
                line: *n,
                ..l.clone()
            };
            self.w.write(topic, &line)?;
        }
        Ok(())
    }

    fn device_topic(&self, device: &str) -> String {
        if device == "laser" {
            RAW_SCIP.to_string()
        } else {
            format!("{}{device}", topics::RAW_PREFIX)
        }
    }

    /// Records a note of ours, `# stopgo capture: {note}`, in a device's raw channel.
    fn write_note(&mut self, device: &str, stamp_ns: u64, note: &str) -> Result<()> {
        let topic = self.device_topic(device);
        self.write_raw(
            &topic,
            &[RawLine {
                stamp_ns,
                source: device.into(),
                line: 0,
                text: format!("# stopgo capture: {note}"),
            }],
        )
    }

    fn handle(&mut self, e: Event) -> Result<()> {
        match e {
            Event::Failed { error } => return Err(error),
            Event::Ready { device, info, raw } => {
                let topic = self.device_topic(&device);
                self.write_raw(&topic, &raw)?;
                if !self.device_info.contains_key(&device) {
                    self.ready += 1;
                } else if device == "laser" {
                    // Reopened: its counter starts anew, and the old fit would put every
                    // new scan back at the time the first run began.
                    self.clocks.extend(std::mem::take(&mut self.clock).fit());
                }
                self.device_info.insert(device, info);
            }
            Event::Scan {
                mut scan,
                sensor_ms,
                arrival_ns,
                raw,
            } => {
                let s = self.clock.unwrap_ms(sensor_ms);
                self.clock.push(s, arrival_ns);
                scan.stamp_ns = self.clock.to_host(s).unwrap_or(arrival_ns);
                self.write_raw(RAW_SCIP, &raw)?;
                self.w.write(topics::SCAN, &scan)?;
                self.out.scans += 1;
                self.recent_scans.push_back(Instant::now());
                if let Some(a) = &mut self.active {
                    a.scans += 1;
                    a.first_scan_ns.get_or_insert(scan.stamp_ns);
                }
            }
            Event::Dropped {
                device,
                reason,
                raw,
            } => {
                let topic = self.device_topic(&device);
                self.write_raw(&topic, &raw)?;
                *self
                    .out
                    .bad
                    .entry(format!("{device}: {reason}"))
                    .or_default() += 1;
            }
            Event::SensorStatus { message, raw } => {
                self.write_raw(RAW_SCIP, &raw)?;
                if !self.out.sensor_status.contains_key(&message) {
                    (self.c.message)(&format!("laser: {message}"));
                }
                *self.out.sensor_status.entry(message).or_default() += 1;
            }
            Event::Epoch { antenna, epoch } => self.epoch(&antenna, epoch)?,
            Event::Raw { device, raw } => {
                let topic = self.device_topic(&device);
                self.write_raw(&topic, &raw)?;
            }
            Event::Lost { device, reason } => {
                let now = now_ns();
                self.write_note(&device, now, &format!("device lost: {reason}"))?;
                self.w.flush()?;
                (self.c.message)(&format!("{device} lost ({reason}); reopening"));
                self.out.gaps.push(Gap {
                    device,
                    reason,
                    from_ns: now,
                    to_ns: None,
                });
            }
            Event::Back { device } => {
                let now = now_ns();
                if let Some(g) = self
                    .out
                    .gaps
                    .iter_mut()
                    .rev()
                    .find(|g| g.device == device && g.to_ns.is_none())
                {
                    g.to_ns = Some(now);
                    let secs = (now - g.from_ns) as f64 / 1e9;
                    self.write_note(&device, now, &format!("device back after {secs:.3} s"))?;
                    (self.c.message)(&format!("{device} back after {secs:.1} s"));
                }
            }
        }
        Ok(())
    }

    fn epoch(&mut self, antenna: &str, epoch: Epoch) -> Result<()> {
        let topic = format!("{}{antenna}", topics::RAW_PREFIX);
        self.write_raw(&topic, &epoch.raw)?;
        for (reason, n) in &epoch.skipped {
            *self
                .out
                .bad
                .entry(format!("{antenna}: {reason}"))
                .or_default() += n;
        }
        let arrival = epoch.raw.last().map_or(0, |l| l.stamp_ns);
        for f in &epoch.fixes {
            self.w.write(&topics::gnss(antenna), f)?;
            *self.out.fixes.entry(antenna.to_string()).or_default() += 1;
            self.lags
                .entry(antenna.to_string())
                .or_default()
                .push((arrival as f64 - f.stamp_ns as f64) / 1e6);
            if let Some(s) = self.antennas.get_mut(antenna) {
                s.quality = Some(f.quality);
                s.satellites = f.satellites;
                let (e, n) = f.sigma_en();
                s.sigma_m = (f.position_covariance_type
                    == crate::model::gnss::covariance_type::DIAGONAL_KNOWN)
                    .then_some(e.max(n));
                s.fixes += 1;
            }
            if let Some(a) = &mut self.active {
                *a.fixes.entry(antenna.to_string()).or_default() += 1;
            }
        }
        for h in &epoch.headings {
            self.w.write(&topics::gnss_heading(antenna), h)?;
        }
        Ok(())
    }

    fn status(&mut self) -> Status {
        let window = Duration::from_secs(3);
        while self
            .recent_scans
            .front()
            .is_some_and(|t| t.elapsed() > window)
        {
            self.recent_scans.pop_front();
        }
        Status {
            station: self
                .active
                .as_ref()
                .map(|a| (a.name.clone(), a.started.elapsed().as_secs_f64())),
            stations_done: self.out.stations.len() as u32,
            scans: self.out.scans,
            scan_rate: self.recent_scans.len() as f64 / window.as_secs_f64(),
            antennas: self.antennas.values().cloned().collect(),
            bad: self.out.bad.values().sum(),
            away: self
                .out
                .gaps
                .iter()
                .filter(|g| g.to_ns.is_none())
                .map(|g| g.device.clone())
                .collect(),
        }
    }

    /// Writes the session's summary and closes the file.
    fn finish(mut self) -> Result<CaptureOutcome> {
        let mut outcome = std::mem::take(&mut self.out);
        outcome.clocks = std::mem::take(&mut self.clocks);
        outcome.clocks.extend(self.clock.fit());
        for (a, lags) in &mut self.lags {
            lags.sort_by(f64::total_cmp);
            outcome
                .gnss_arrival_lag_ms
                .insert(a.clone(), lags[lags.len() / 2]);
        }
        let mut map: BTreeMap<String, String> = self
            .device_info
            .iter()
            .map(|(k, v)| (k.clone(), serde_json::to_string(v).unwrap_or_default()))
            .collect();
        map.insert(
            "outcome".into(),
            serde_json::to_string(&outcome).unwrap_or_default(),
        );
        self.w.metadata("stopgo.capture", map)?;
        self.w.finish()?;
        Ok(outcome)
    }
}

#[cfg(test)]
mod tests {
    use super::Ended;

    #[test]
    fn a_recording_ended_as_intended_only_by_plan_or_by_the_operator() {
        let away = Ended::DeviceAway {
            device: "lidar".into(),
            timeout_s: 10.0,
            reason: "no reply".into(),
        };
        let cases = [
            (Ended::StoppedBeforeReady, true),
            (Ended::DevicesStopped, false),
            (Ended::LastPlannedStation, true),
            (Ended::Stopped, true),
            (away, false),
        ];
        for (ended, intended) in cases {
            assert_eq!(ended.as_intended(), intended, "{ended}");
            // The report and the JSON say it in words.
            let json = serde_json::to_value(&ended).unwrap();
            assert_eq!(json, serde_json::Value::String(ended.to_string()));
        }
        assert_eq!(
            Ended::DeviceAway {
                device: "lidar".into(),
                timeout_s: 10.0,
                reason: "no reply".into()
            }
            .to_string(),
            "lidar away for more than 10 s (no reply)"
        );
    }
}
