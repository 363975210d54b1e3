//! Device emulators on pseudo-terminal pairs, so capture can be tried and tested without
//! hardware: a SCIP 2.0 scanner answering from a `simulate` (or recorded) `laser.scip`,
//! and NMEA receivers replaying `gnss-*.nmea` with their times rewritten to now, as a
//! live receiver reports them.
//!
//! The emulators share a scene clock: serving scan k of the log moves the scene to that
//! scan's time, and the receivers replay the epoch of the log at the scene's time. So a
//! capture that takes, station after station, as many scans as the log has per station
//! sees the log's survey: the scans of one rest, and the fixes of the same rest.
//!
//! Each emulator holds the master side and a handle on the slave side (so the pty lives
//! while the capture reopens it); the capture opens the slave's path like a real device.
//! Faults for tests: a line with a wrong checksum, a cut in the middle of a reply (the
//! emulator dies), and a baud rate the device expects, checked against what the capture
//! configured on the pty: a mismatch garbles every byte, like a real UART would.

use super::port::now_ns;
use crate::error::{Error, Result};
use crate::io::scip::{self, Geometry, ScanReply, VersionInfo};
use crate::io::{nmea, text::numbered};
use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How an emulator behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorOptions {
    /// The baud rate the device runs at; another one set on the pty garbles the bytes.
    pub baud: u32,
    /// Time runs this much faster than the device's real rate (scan period, epoch rate).
    pub speed: f64,
    /// Receiver: corrupt the checksum of this line (1-based, counting every line sent).
    pub corrupt_line: Option<u64>,
    /// Scanner: corrupt the checksum of a data line in this scan reply (1-based).
    pub corrupt_scan: Option<u64>,
    /// Die in the middle of the reply after this many scans (laser) or epochs (receiver).
    pub cut_after: Option<u64>,
    /// Sensor clock drift, ppm (laser only), so the clock mapping has work to do.
    pub drift_ppm: f64,
}

impl Default for EmulatorOptions {
    fn default() -> Self {
        EmulatorOptions {
            baud: 115_200,
            speed: 1.0,
            corrupt_line: None,
            corrupt_scan: None,
            cut_after: None,
            drift_ppm: 40.0,
        }
    }
}

/// Log time (ns) the emulated trolley is at, shared by the emulators of one survey.
pub type Scene = Arc<AtomicU64>;

/// A running emulator; dropping it kills the device.
pub struct Emulator {
    path: String,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Emulator {
    /// The slave's path, to open like a serial device.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Whether the emulator still runs (a cut ends it).
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Stops the device: its pty disappears.
    pub fn kill(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    fn spawn(
        name: &str,
        body: impl FnOnce(Link, Arc<AtomicBool>) + Send + 'static,
    ) -> Result<Emulator> {
        let (mut master, slave) = TTYPort::pair()
            .map_err(|e| Error::device(format!("{name} emulator"), format!("no pty: {e}")))?;
        // Short reads keep the device loop responsive to commands, scan times and stop.
        master
            .set_timeout(Duration::from_millis(5))
            .map_err(|e| Error::device(format!("{name} emulator"), e.to_string()))?;
        let path = slave
            .name()
            .ok_or_else(|| Error::device(format!("{name} emulator"), "the pty has no path"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let link = Link {
            initial_baud: slave.baud_rate().ok(),
            master,
            slave,
            sent_lines: 0,
        };
        let thread = std::thread::Builder::new()
            .name(format!("emulator {name}"))
            .spawn(move || body(link, flag))
            .map_err(|e| Error::device(format!("{name} emulator"), e.to_string()))?;
        Ok(Emulator {
            path,
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.kill();
    }
}

/// The device side of a pty.
struct Link {
    master: TTYPort,
    /// Held so the pty outlives the capture closing and reopening it; also where the
    /// capture's line settings are read from.
    slave: TTYPort,
    /// The pty's baud rate before anyone opened it.
    initial_baud: Option<u32>,
    sent_lines: u64,
}

impl Link {
    /// Whether someone configured the pty (its settings left the initial ones): the
    /// receiver streams only then, so its line count starts when the capture listens.
    fn configured(&self, baud: u32) -> bool {
        let now = self.slave.baud_rate().ok();
        now != self.initial_baud || now == Some(baud)
    }

    /// Whether the capture set the device's baud rate.
    fn baud_ok(&self, baud: u32) -> bool {
        self.slave.baud_rate().map_or(true, |b| b == baud)
    }

    /// Sends text; with `corrupt_line` among its lines, that line's checksum is wrong.
    fn send(&mut self, text: &str, o: &EmulatorOptions) -> std::io::Result<()> {
        let mut out = Vec::with_capacity(text.len());
        for line in text.split_inclusive('\n') {
            self.sent_lines += 1;
            let mut bytes = line.as_bytes().to_vec();
            if o.corrupt_line == Some(self.sent_lines) {
                corrupt(&mut bytes);
            }
            out.extend(bytes);
        }
        self.write(&out, o)
    }

    fn write(&mut self, bytes: &[u8], o: &EmulatorOptions) -> std::io::Result<()> {
        if self.baud_ok(o.baud) {
            self.master.write_all(bytes)
        } else {
            // What a UART at another rate makes of the bytes: no ASCII left.
            let garbled: Vec<u8> = bytes.iter().map(|b| (b ^ 0x5A) | 0x80).collect();
            self.master.write_all(&garbled)
        }
    }
}

/// Changes the checksum character(s) just before the line end.
fn corrupt(line: &mut [u8]) {
    let end = line
        .iter()
        .rposition(|&b| b != b'\n' && b != b'\r')
        .unwrap_or(0);
    // Stay within the character set so the line still looks like the protocol's.
    line[end] = if line[end] == b'0' { b'1' } else { b'0' };
}

/// One scan of the log to serve: its time in the log and its ranges in mm.
struct LogScan {
    log_ns: u64,
    ranges_mm: Vec<u32>,
}

/// The scanner's content: identification, geometry and scans, from a capture file.
pub struct ScipContent {
    version: VersionInfo,
    geometry: Geometry,
    scans: Vec<LogScan>,
}

impl ScipContent {
    /// Reads a `laser.scip` (as `simulate` writes it).
    ///
    /// # Errors
    /// The file is not a SCIP capture with a geometry and at least one scan.
    pub fn read(name: &str, text: &str) -> Result<Self> {
        let log = scip::read(name, numbered(text), &Default::default())?;
        let geometry = log.geometry.clone().unwrap_or_default();
        if log.scans.is_empty() {
            return Err(Error::file(name, "no scans to serve"));
        }
        let scans = log
            .scans
            .iter()
            .map(|s| LogScan {
                log_ns: s.scan.stamp_ns,
                ranges_mm: s
                    .scan
                    .ranges
                    .iter()
                    .map(|&r| (f64::from(r) * 1000.0).round() as u32)
                    .collect(),
            })
            .collect();
        Ok(ScipContent {
            version: log.version.unwrap_or(VersionInfo {
                vendor: "stopgo emulator".into(),
                product: geometry.model.clone(),
                firmware: env!("CARGO_PKG_VERSION").into(),
                protocol: "SCIP 2.0".into(),
                serial: "EMU0001".into(),
            }),
            geometry,
            scans,
        })
    }

    /// Log time of the first scan.
    pub fn start_ns(&self) -> u64 {
        self.scans[0].log_ns
    }
}

/// Starts a SCIP 2.0 scanner emulator.
///
/// # Errors
/// No pseudo terminal could be made.
pub fn scip(
    content: ScipContent,
    options: EmulatorOptions,
    scene: Option<Scene>,
) -> Result<Emulator> {
    Emulator::spawn("laser", move |link, stop| {
        ScipDevice {
            content,
            o: options,
            scene,
            link,
            stop,
            next_scan: 0,
            served: 0,
            laser_on: false,
            boot: Instant::now(),
        }
        .run();
    })
}

struct ScipDevice {
    content: ScipContent,
    o: EmulatorOptions,
    scene: Option<Scene>,
    link: Link,
    stop: Arc<AtomicBool>,
    next_scan: usize,
    served: u64,
    laser_on: bool,
    boot: Instant,
}

/// The sensor's counter starts here, so a long emulated run also crosses its wrap.
const COUNTER_START_MS: f64 = 16_000_000.0;

impl ScipDevice {
    fn sensor_ms(&self) -> u32 {
        let t = self.boot.elapsed().as_secs_f64() * 1e3 * (1.0 + self.o.drift_ppm * 1e-6);
        ((COUNTER_START_MS + t) as u64 & u64::from(scip::TIMESTAMP_MASK)) as u32
    }

    fn scan_period(&self) -> Duration {
        let rpm = f64::from(self.content.geometry.scan_rpm.max(60));
        Duration::from_secs_f64(60.0 / rpm / self.o.speed.max(1e-3))
    }

    fn run(mut self) {
        let mut buf = Vec::new();
        // The running `MD` command and when its next scan is due.
        let mut streaming: Option<(String, Instant)> = None;
        while !self.stop.load(Ordering::SeqCst) {
            let mut chunk = [0u8; 256];
            match self.link.master.read(&mut chunk) {
                Ok(n) => buf.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(_) => return,
            }
            while let Some(i) = buf.iter().position(|&b| b == b'\n') {
                let line: Vec<u8> = buf.drain(..=i).collect();
                let cmd = String::from_utf8_lossy(&line).trim().to_string();
                if !self.link.baud_ok(self.o.baud) {
                    // The command arrived garbled: answer what a confused sensor would.
                    let _ = self.link.write(b"?\n0E\n\n", &self.o);
                    continue;
                }
                match self.answer(&cmd) {
                    Answer::Text(t) => {
                        let _ = self.link.send(&t, &self.o);
                    }
                    Answer::Scan(cmd) => {
                        std::thread::sleep(self.scan_period());
                        if !self.serve(&cmd, "00") {
                            return;
                        }
                    }
                    Answer::Stream(cmd) => {
                        let _ = self.link.send(&format!("{cmd}\n00P\n\n"), &self.o);
                        streaming = Some((cmd, Instant::now() + self.scan_period()));
                    }
                    Answer::Quit => {
                        streaming = None;
                        let _ = self.link.send("QT\n00P\n\n", &self.o);
                    }
                }
            }
            if let Some((cmd, due)) = &mut streaming {
                if Instant::now() >= *due {
                    let skip = cmd
                        .get(12..13)
                        .and_then(|s| s.parse::<u32>().ok())
                        .unwrap_or(0);
                    *due += self.scan_period() * (skip + 1);
                    let cmd = cmd.clone();
                    if !self.serve(&cmd, "99") {
                        return;
                    }
                }
            }
        }
    }

    fn answer(&mut self, cmd: &str) -> Answer {
        let status = |echo: &str, s: &str| format!("{echo}\n{s}{}\n\n", scip::checksum(s));
        match cmd.get(..2).unwrap_or(cmd) {
            _ if cmd == "SCIP2.0" => Answer::Text("SCIP2.0\n0\n\n".into()),
            "VV" => Answer::Text(scip::format_vv(&self.content.version)),
            "PP" => Answer::Text(scip::format_pp(&self.content.geometry)),
            "II" => {
                let mut t = status("II", "00");
                t.pop();
                for (k, v) in [
                    ("MODL", self.content.geometry.model.clone()),
                    ("LASR", if self.laser_on { "ON" } else { "OFF" }.into()),
                    ("SCSP", self.content.geometry.scan_rpm.to_string()),
                    ("TIME", scip::encode(self.sensor_ms(), 4)),
                    ("STAT", "sensor is working normally".into()),
                ] {
                    let data = format!("{k}:{v}");
                    t.push_str(&format!("{data};{}\n", scip::checksum(&data)));
                }
                t.push('\n');
                Answer::Text(t)
            }
            "BM" => {
                let s = if self.laser_on { "02" } else { "00" };
                self.laser_on = true;
                Answer::Text(status("BM", s))
            }
            "QT" => {
                self.laser_on = false;
                Answer::Quit
            }
            "GD" | "MD" if !self.laser_on => Answer::Text(status(cmd, "10")),
            "GD" if cmd.len() == 12 => Answer::Scan(cmd.to_string()),
            "MD" if cmd.len() == 15 => Answer::Stream(cmd.to_string()),
            "GD" | "MD" => Answer::Text(status(cmd, "01")),
            _ => Answer::Text(status(cmd, "0E")),
        }
    }

    /// Sends the next scan of the log for `cmd`; `false` when the emulator dies doing so.
    fn serve(&mut self, cmd: &str, status: &str) -> bool {
        let g = &self.content.geometry;
        let num = |r: std::ops::Range<usize>| cmd.get(r).and_then(|s| s.parse::<u32>().ok());
        let (start, end, cluster) = (
            num(2..6).unwrap_or(g.amin).max(g.amin),
            num(6..10).unwrap_or(g.amax).min(g.amax),
            num(10..12).unwrap_or(1).max(1),
        );
        let scan = &self.content.scans[self.next_scan % self.content.scans.len()];
        self.next_scan += 1;
        if let Some(scene) = &self.scene {
            scene.store(scan.log_ns, Ordering::SeqCst);
        }
        // The log holds steps amin…amax one by one; a cluster reports its shortest range.
        let ranges_mm: Vec<u32> = (start..=end)
            .step_by(cluster as usize)
            .map(|s0| {
                (s0..(s0 + cluster).min(end + 1))
                    .filter_map(|s| scan.ranges_mm.get((s - g.amin) as usize).copied())
                    .filter(|&mm| mm >= g.dmin_mm)
                    .min()
                    .unwrap_or(0)
            })
            .collect();
        let reply = ScanReply {
            command: cmd[..2].to_string(),
            start_step: start,
            end_step: end,
            cluster,
            scan_interval: num(12..13).unwrap_or(0),
            remaining: cmd.starts_with('M').then_some(0),
            status: status.to_string(),
            timestamp_ms: self.sensor_ms(),
            ranges_mm,
            intensities: Vec::new(),
        };
        let mut text = scip::format_scan_reply(&reply);
        self.served += 1;
        if self.o.corrupt_scan == Some(self.served) {
            // The 4th line is the first data line (echo, status, time stamp before it).
            let mut lines: Vec<Vec<u8>> = text
                .split_inclusive('\n')
                .map(|l| l.as_bytes().to_vec())
                .collect();
            if let Some(l) = lines.get_mut(3) {
                corrupt(l);
            }
            text = String::from_utf8(lines.concat()).unwrap_or_default();
        }
        if self.o.cut_after.is_some_and(|n| self.served > n) {
            // Killed mid-scan: half a reply, then nothing.
            let _ = self.link.send(&text[..text.len() / 2], &self.o);
            let _ = self.link.master.flush();
            return false;
        }
        self.link.send(&text, &self.o).is_ok()
    }
}

enum Answer {
    Text(String),
    Scan(String),
    Stream(String),
    Quit,
}

/// The receiver's content: the log's epochs (lines of one time) in order.
pub struct NmeaContent {
    epochs: Vec<(u64, Vec<String>)>,
    interval: Duration,
}

impl NmeaContent {
    /// Reads a `gnss-*.nmea` log.
    ///
    /// # Errors
    /// The log holds no dated epoch.
    pub fn read(name: &str, text: &str) -> Result<Self> {
        let log = nmea::read(
            name,
            numbered(text),
            &nmea::NmeaOptions {
                antenna: String::new(),
                lenient: true,
            },
        )?;
        let mut epochs: Vec<(u64, Vec<String>)> = Vec::new();
        for l in log.raw {
            let t = l.text.trim();
            if !t.starts_with('$') {
                continue;
            }
            let is_gga = t.get(3..6) == Some("GGA");
            match epochs.last_mut() {
                Some((stamp, lines))
                    if *stamp == l.stamp_ns
                        && !(is_gga && lines.iter().any(|x| x.get(3..6) == Some("GGA"))) =>
                {
                    lines.push(t.to_string())
                }
                _ => epochs.push((l.stamp_ns, vec![t.to_string()])),
            }
        }
        if epochs.is_empty() {
            return Err(Error::file(name, "no NMEA epochs to replay"));
        }
        let mut steps: Vec<u64> = epochs
            .windows(2)
            .map(|w| w[1].0.saturating_sub(w[0].0))
            .filter(|&d| d > 0)
            .collect();
        steps.sort_unstable();
        let interval =
            Duration::from_nanos(steps.get(steps.len() / 2).copied().unwrap_or(1_000_000_000));
        Ok(NmeaContent { epochs, interval })
    }
}

/// Starts an NMEA receiver emulator.
///
/// # Errors
/// No pseudo terminal could be made.
pub fn nmea(
    content: NmeaContent,
    options: EmulatorOptions,
    scene: Option<Scene>,
) -> Result<Emulator> {
    Emulator::spawn("gnss", move |mut link, stop| {
        let period = content.interval.div_f64(options.speed.max(1e-3));
        let mut next = Instant::now();
        let mut k = 0usize;
        let mut sink = [0u8; 256];
        while !stop.load(Ordering::SeqCst) {
            // Receivers ignore what they are sent; drain it so the capture's writes never block.
            match link.master.read(&mut sink) {
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(_) => return,
            }
            if !link.configured(options.baud) {
                // Nobody has opened the port yet: the cable is not plugged in.
                next = Instant::now();
                continue;
            }
            if Instant::now() < next {
                continue;
            }
            next += period;
            let i = match &scene {
                Some(s) => {
                    let t = s.load(Ordering::SeqCst);
                    content
                        .epochs
                        .partition_point(|(e, _)| *e <= t)
                        .saturating_sub(1)
                }
                None => k % content.epochs.len(),
            };
            k += 1;
            let now = now_ns();
            let mut text = String::new();
            for line in &content.epochs[i].1 {
                text.push_str(&restamp(line, now));
            }
            if options.cut_after.is_some_and(|n| k as u64 > n) {
                let _ = link.send(&text[..text.len() / 2], &options);
                return;
            }
            let _ = link.send(&text, &options);
        }
    })
}

/// The sentence with its time (and date) fields set to `now_ns`, checksum recomputed.
fn restamp(line: &str, now_ns: u64) -> String {
    let Some(body) = line
        .strip_prefix('$')
        .and_then(|b| b.rsplit_once('*'))
        .map(|(b, _)| b)
    else {
        return format!("{line}\r\n");
    };
    let mut f: Vec<String> = body.split(',').map(str::to_string).collect();
    let days = (now_ns / 86_400_000_000_000) as i64;
    let cs = now_ns % 86_400_000_000_000 / 10_000_000;
    let time = format!(
        "{:02}{:02}{:02}.{:02}",
        cs / 360_000,
        cs / 6000 % 60,
        cs / 100 % 60,
        cs % 100
    );
    let (y, m, d) = civil_from_days(days);
    let kind = f[0].get(2..).unwrap_or_default().to_string();
    let mut set = |i: usize, v: String| {
        if let Some(x) = f.get_mut(i) {
            *x = v;
        }
    };
    match kind.as_str() {
        "GGA" | "GST" => set(1, time),
        "RMC" => {
            set(1, time);
            set(9, format!("{d:02}{m:02}{:02}", y.rem_euclid(100)));
        }
        "ZDA" => {
            set(1, time);
            set(2, format!("{d:02}"));
            set(3, format!("{m:02}"));
            set(4, format!("{y:04}"));
        }
        _ => {}
    }
    nmea::sentence(&f.join(","))
}

/// The date of a day number since 1970-01-01 (H. Hinnant's algorithm, the inverse of
/// [`nmea::days_from_civil`]).
fn civil_from_days(z: i64) -> (i32, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y as i32, m, d)
}

/// The emulators of a simulated survey's folder (`laser.scip`, `gnss-<antenna>.nmea`),
/// replaying on one scene clock, and the devices they appear as.
pub struct Folder {
    /// Running while these live.
    pub emulators: Vec<Emulator>,
    pub lidar: super::DeviceSpec,
    /// Each receiver by antenna name, in file-name order.
    pub gnss: Vec<(String, super::DeviceSpec)>,
}

/// Starts the emulators of the survey folder `dir`.
///
/// # Errors
/// No readable `laser.scip`, a log that does not parse, or an emulator that cannot start.
pub fn start_folder(dir: &std::path::Path, options: &EmulatorOptions) -> Result<Folder> {
    let spec = |e: &Emulator| super::DeviceSpec {
        path: e.path().to_string(),
        baud: options.baud,
    };
    let laser_path = dir.join("laser.scip");
    let text = crate::io::text::read_text(&laser_path)?;
    let content = ScipContent::read(&laser_path.display().to_string(), &text)?;
    let scene = Arc::new(AtomicU64::new(content.start_ns()));
    let laser = scip(content, options.clone(), Some(scene.clone()))?;
    let lidar = spec(&laser);
    let mut emulators = vec![laser];
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    let mut gnss = Vec::new();
    for path in entries {
        let Some(antenna) = path
            .file_name()
            .and_then(|f| f.to_str())
            .and_then(|f| f.strip_prefix("gnss-"))
            .and_then(|f| f.strip_suffix(".nmea"))
            .map(str::to_string)
        else {
            continue;
        };
        let text = crate::io::text::read_text(&path)?;
        let content = NmeaContent::read(&path.display().to_string(), &text)?;
        let e = nmea(content, options.clone(), Some(scene.clone()))?;
        gnss.push((antenna, spec(&e)));
        emulators.push(e);
    }
    Ok(Folder {
        emulators,
        lidar,
        gnss,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_from_days_inverts_days_from_civil() {
        for days in [
            -719_468i64,
            -1,
            0,
            59,
            60,
            10_957,
            19_857,
            20_000,
            2_932_896,
        ] {
            let (y, m, d) = civil_from_days(days);
            assert_eq!(nmea::days_from_civil(y, m, d), days, "{y}-{m}-{d}");
        }
    }

    #[test]
    fn restamped_sentences_carry_the_new_time_and_a_valid_checksum() {
        // 2024-05-14 09:00:00.50 UTC.
        let now = 1_715_677_200_500_000_000;
        let s = restamp(
            "$GNRMC,120000.00,A,3807.26061780,N,01539.94451067,E,0.000,0.00,010199,,,R*00",
            now,
        );
        let f = nmea::fields(s.trim_end()).unwrap();
        assert_eq!(f[1], "090000.50");
        assert_eq!(f[9], "140524");
    }
}
