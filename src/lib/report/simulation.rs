//! A simulated survey written out as the files real instruments and a surveyor's
//! ground truth would give: CARMEN and SCIP laser logs, NMEA per antenna, the total
//! station's GSI-16, and truth CSV/GeoJSON.

use crate::algo::simulate::{AntennaLog, Simulation};
use crate::error::{Error, Result};
use crate::io::export::{geojson_feature, geojson_text};
use crate::io::{carmen, gsi, nmea, scip};
use crate::model::{time, xyt};
use geojson::GeometryValue;
use std::fmt::Write as _;

/// Which files to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Formats {
    pub carmen: bool,
    pub scip: bool,
    pub nmea: bool,
    /// truth-poses.csv, control.gsi, control.csv, perimeter.geojson, world.geojson
    pub truth: bool,
    /// Gzip the laser logs (`.gz`), for large surveys.
    pub gzip: bool,
}

impl Default for Formats {
    fn default() -> Self {
        Formats {
            carmen: true,
            scip: true,
            nmea: true,
            truth: true,
            gzip: false,
        }
    }
}

/// The host name written into CARMEN logs.
const HOST: &str = "stopgo-sim";
/// Seconds from the scanner's power-on to the start of the recording: its clock is its own.
const SCANNER_CLOCK_OFFSET_S: f64 = 12.345;

fn gzip(bytes: &[u8]) -> Result<Vec<u8>> {
    use std::io::Write;
    // No file name and mtime 0 in the header: the same input gives the same bytes.
    let mut enc = flate2::GzBuilder::new()
        .mtime(0)
        .write(Vec::new(), flate2::Compression::best());
    enc.write_all(bytes)
        .and_then(|()| enc.finish())
        .map_err(|e| Error::library("gzip", e))
}

/// Every output file as (name, bytes), in a fixed order.
pub fn files(
    sim: &Simulation,
    world_geojson: &str,
    formats: Formats,
) -> Result<Vec<(String, Vec<u8>)>> {
    let mut out = Vec::new();
    let mut laser = |name: &str, text: String| -> Result<()> {
        if formats.gzip {
            out.push((format!("{name}.gz"), gzip(text.as_bytes())?));
        } else {
            out.push((name.to_string(), text.into_bytes()));
        }
        Ok(())
    };
    if formats.carmen {
        laser("laser.clf", carmen_log(sim))?;
    }
    if formats.scip {
        laser("laser.scip", scip_log(sim))?;
    }
    if formats.nmea {
        for (i, log) in sim.gnss.iter().enumerate() {
            let headings = if i == 0 { &sim.headings[..] } else { &[] };
            out.push((
                format!("gnss-{}.nmea", log.antenna.name),
                nmea_log(log, headings).into_bytes(),
            ));
        }
    }
    if formats.truth {
        out.push(("truth-poses.csv".into(), truth_csv(sim).into_bytes()));
        out.push(("control.gsi".into(), control_gsi(sim).into_bytes()));
        out.push(("control.csv".into(), control_csv(sim).into_bytes()));
        if !sim.perimeter.is_empty() {
            out.push((
                "perimeter.geojson".into(),
                perimeter_geojson(sim)?.into_bytes(),
            ));
        }
        out.push(("world.geojson".into(), world_geojson.as_bytes().to_vec()));
    }
    Ok(out)
}

fn carmen_log(sim: &Simulation) -> String {
    let laser = &sim.params.laser;
    let t0 = sim.params.start_unix_s;
    let mut s = String::new();
    s.push_str("# CARMEN Logfile, simulated by stopgo\n");
    s.push_str("# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp\n");
    let _ = writeln!(
        s,
        "# laser {} ({} beams), seed {}",
        laser.name,
        laser.beams(),
        sim.params.seed
    );
    let mut lines: Vec<(u64, String)> = Vec::new();
    let odometry_at = |stamp: u64| {
        let i = sim
            .odometry
            .partition_point(|o| o.0 <= stamp)
            .saturating_sub(1);
        sim.odometry.get(i).map(|o| o.1)
    };
    let mut prev: Option<(u64, [f64; 3])> = None;
    for &(stamp, pose) in &sim.odometry {
        let p = xyt(&pose);
        // Velocities from the previous reading, as a robot base reports them.
        let (tv, rv) = match prev {
            Some((t, q)) if stamp > t => {
                let dt = time::seconds(stamp - t);
                (
                    (p[0] - q[0]).hypot(p[1] - q[1]) / dt,
                    crate::model::wrap_angle(p[2] - q[2]) / dt,
                )
            }
            _ => (0.0, 0.0),
        };
        prev = Some((stamp, p));
        let t = time::seconds(stamp);
        lines.push((
            stamp,
            carmen::format_odom(p[0], p[1], p[2], tv, rv, 0.0, t, HOST, t - t0),
        ));
    }
    for sweep in &sim.sweeps {
        let t = time::seconds(sweep.stamp_ns);
        let pose = odometry_at(sweep.stamp_ns).map_or([0.0; 3], |p| xyt(&p));
        // FLASER's fixed layout (180 beams, 1°, from −90°) when it fits; else ROBOTLASER1.
        let is_flaser = laser.beams() == 180
            && (laser.angle_step() - 1f64.to_radians()).abs() < 1e-12
            && (laser.start_angle() + std::f64::consts::FRAC_PI_2).abs() < 1e-12;
        let line = if is_flaser {
            carmen::format_flaser(&sweep.ranges, pose, pose, t, HOST, t - t0)
        } else {
            carmen::format_robotlaser1(
                laser.start_angle(),
                laser.angle_step() * (laser.beams() - 1) as f64,
                laser.angle_step(),
                laser.range_max,
                laser.sigma,
                &sweep.ranges,
                pose,
                pose,
                t,
                HOST,
                t - t0,
            )
        };
        lines.push((sweep.stamp_ns, line));
    }
    lines.sort_by_key(|l| l.0); // stable: odometry before a sweep of the same time
    for (_, l) in lines {
        s.push_str(&l);
        if !l.ends_with('\n') {
            s.push('\n');
        }
    }
    s
}

fn scip_geometry(sim: &Simulation) -> scip::Geometry {
    let l = &sim.params.laser;
    scip::Geometry {
        model: l.name.clone(),
        dmin_mm: (l.range_min * 1000.0).round() as u32,
        dmax_mm: (l.range_max * 1000.0).round() as u32,
        ares: l.steps_per_turn,
        amin: l.first_step,
        amax: l.last_step,
        afrt: l.front_step,
        scan_rpm: (60.0 / l.sweep_period_s).round() as u32,
    }
}

fn scip_log(sim: &Simulation) -> String {
    let geometry = scip_geometry(sim);
    let t0 = sim.params.start_unix_s;
    let mut s = String::new();
    let _ = writeln!(s, "# host_ns={}", time::from_seconds(t0));
    s.push_str(&scip::format_pp(&geometry));
    for sweep in &sim.sweeps {
        let sensor_ms =
            ((time::seconds(sweep.stamp_ns) - t0 + SCANNER_CLOCK_OFFSET_S) * 1000.0).round() as u64;
        let reply = scip::ScanReply {
            command: "GD".into(),
            start_step: geometry.amin,
            end_step: geometry.amax,
            cluster: 1,
            scan_interval: 0,
            remaining: None,
            status: "00".into(),
            timestamp_ms: (sensor_ms % (1 << 24)) as u32,
            // The protocol carries whole millimetres; 0 is "no return".
            ranges_mm: sweep
                .ranges
                .iter()
                .map(|r| (r * 1000.0).round() as u32)
                .collect(),
            intensities: Vec::new(),
        };
        let _ = writeln!(s, "# host_ns={}", sweep.stamp_ns);
        s.push_str(&scip::format_scan_reply(&reply));
    }
    s
}

/// Seconds since UTC midnight and the civil date of a Unix time.
fn utc(stamp_ns: u64) -> (f64, (i32, u32, u32)) {
    let secs = stamp_ns / 1_000_000_000;
    let frac = (stamp_ns % 1_000_000_000) as f64 * 1e-9;
    let days = (secs / 86_400) as i64;
    let tod = (secs % 86_400) as f64 + frac;
    (tod, civil_from_days(days))
}

/// Howard Hinnant's days → (year, month, day) for the proleptic Gregorian calendar.
fn civil_from_days(z: i64) -> (i32, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = (yoe + era * 400 + i64::from(m <= 2)) as i32;
    (y, m, d)
}

fn nmea_log(log: &AntennaLog, headings: &[(u64, f64)]) -> String {
    let mut s = String::new();
    let talker = "GN";
    for e in &log.epochs {
        let (tod, date) = utc(e.stamp_ns);
        s.push_str(
            &nmea::Gga {
                time_of_day_s: tod,
                latitude_deg: e.latitude,
                longitude_deg: e.longitude,
                quality: e.quality,
                satellites: e.satellites,
                hdop: e.hdop,
                // The simulated geoid coincides with the ellipsoid: MSL = ellipsoidal height.
                altitude_msl_m: e.height,
                geoid_separation_m: 0.0,
            }
            .to_sentence(talker),
        );
        s.push_str(
            &nmea::Gst {
                time_of_day_s: tod,
                rms_m: e.sigma_h,
                sigma_major_m: e.sigma_h,
                sigma_minor_m: e.sigma_h,
                orientation_deg: 0.0,
                sigma_lat_m: e.sigma_h,
                sigma_lon_m: e.sigma_h,
                sigma_alt_m: e.sigma_v,
            }
            .to_sentence(talker),
        );
        s.push_str(
            &nmea::Rmc {
                time_of_day_s: tod,
                date,
                latitude_deg: e.latitude,
                longitude_deg: e.longitude,
                speed_knots: 0.0,
                course_deg: 0.0,
                valid: true,
            }
            .to_sentence(talker),
        );
        if let Ok(i) = headings.binary_search_by_key(&e.stamp_ns, |h| h.0) {
            s.push_str(
                &nmea::Hdt {
                    heading_deg: headings[i].1,
                }
                .to_sentence(talker),
            );
        }
    }
    s
}

fn truth_csv(sim: &Simulation) -> String {
    let mut s = String::from("station,time,x,y,heading\n");
    for st in &sim.stations {
        let p = xyt(&st.pose);
        let _ = writeln!(
            s,
            "{},{:.3},{:.4},{:.4},{:.9}",
            st.name,
            time::seconds(st.start_ns),
            p[0],
            p[1],
            p[2]
        );
    }
    s
}

fn control_csv(sim: &Simulation) -> String {
    let mut s = String::from("id,x,y,z,sigma_x,sigma_y,code\n");
    for c in &sim.control {
        let _ = writeln!(
            s,
            "{},{:.4},{:.4},{:.4},{:.4},{:.4},{}",
            c.id, c.east, c.north, c.height, c.sigma_e, c.sigma_n, c.code
        );
    }
    s
}

/// GSI-16 blocks as a TPS400 records a reflectorless polar shot with its computed
/// coordinates: angles in gon (unit digit 2), lengths in 1/10 mm (unit digit 6).
fn control_gsi(sim: &Simulation) -> String {
    use gsi::{GsiBlock, GsiValue, GsiWord};
    let word = |wi: u8, info: &str, value: GsiValue| GsiWord {
        wi,
        info: info.to_string(),
        value,
    };
    let mut s = String::new();
    for (k, c) in sim.control.iter().enumerate() {
        let block = GsiBlock {
            line: k as u64 + 1,
            width: 16,
            words: vec![
                word(
                    11,
                    &format!("{:04}", (k + 1) % 10_000),
                    GsiValue::Text(c.id.clone()),
                ),
                word(21, "..02", GsiValue::Angle(c.hz)),
                word(22, "..02", GsiValue::Angle(c.v)),
                word(31, "..06", GsiValue::Length(c.slope)),
                word(81, "..06", GsiValue::Length(c.east)),
                word(82, "..06", GsiValue::Length(c.north)),
                word(83, "..06", GsiValue::Length(c.height)),
                word(84, "..06", GsiValue::Length(c.setup[0])),
                word(85, "..06", GsiValue::Length(c.setup[1])),
                word(86, "..06", GsiValue::Length(c.setup[2])),
                word(87, "..06", GsiValue::Length(c.reflector_height)),
                word(88, "..06", GsiValue::Length(c.instrument_height)),
                word(71, "....", GsiValue::Text(c.code.clone())),
            ],
        };
        s.push_str(&gsi::format_gsi16_block(&block));
    }
    s
}

fn perimeter_geojson(sim: &Simulation) -> Result<String> {
    let mut features: Vec<geojson::Feature> = sim
        .perimeter
        .iter()
        .map(|(id, x, y)| {
            geojson_feature(
                GeometryValue::new_point([round4(*x), round4(*y)]),
                serde_json::json!({"id": id}),
            )
        })
        .collect();
    let mut ring: Vec<[f64; 2]> = sim
        .perimeter
        .iter()
        .map(|p| [round4(p.1), round4(p.2)])
        .collect();
    if let Some(&first) = ring.first() {
        ring.push(first);
    }
    features.push(geojson_feature(
        GeometryValue::new_polygon([ring]),
        serde_json::json!({"id": "perimeter"}),
    ));
    let mut collection = geojson::FeatureCollection::new(features);
    if let Some(crs) = &sim.crs {
        let mut members = serde_json::Map::new();
        members.insert("crs".into(), serde_json::json!(crs));
        collection.foreign_members = Some(members);
    }
    geojson_text(&collection)
}

/// 0.1 mm: what a surveyor's coordinate list carries.
fn round4(v: f64) -> f64 {
    (v * 1e4).round() / 1e4
}
