//! ROS input: the real ROS 1 demo bag, bags and ROS 2 MCAPs written here byte by byte
//! (so the decoders are checked against the wire format, not against themselves).

use crate::util::{repo, stopgo};
use stopgo::io::logs::{LogOptions, read_logs};
use stopgo::io::rosbag;
use stopgo::model::FixQuality;
use stopgo::model::gnss::covariance_type;

fn demo_bag() -> Vec<u8> {
    std::fs::read(repo("sample-data/real/rosbag/laser_scan_matcher_demo.bag")).unwrap()
}

#[test]
fn demo_bag_scans_have_681_beams_over_2_086_rad() {
    let bag = rosbag::read("demo.bag", &demo_bag(), false).unwrap();
    assert_eq!(bag.truncated, None);
    assert_eq!(bag.connections.len(), 1);
    let c = &bag.connections[0];
    assert_eq!(
        (c.topic.as_str(), c.message_type.as_str()),
        ("/scan", "sensor_msgs/LaserScan")
    );
    assert_eq!(c.md5sum, "90c7ef2dc6895d81024acba2ac42f369");
    assert!(c.message_definition.contains("float32[] ranges"));
    // 360 messages and 231 818 valid beams, counted by an independent Python decode of
    // the same file when the test was written.
    assert_eq!(bag.scans.len(), 360);
    let mut valid = 0;
    for s in &bag.scans {
        assert_eq!(s.ranges.len(), 681);
        assert_eq!(s.frame_id, "laser");
        assert!((s.start_angle + 2.0862).abs() < 1e-4, "{}", s.start_angle);
        assert!((s.end_angle() - 2.0862).abs() < 1e-4, "{}", s.end_angle());
        // The URG-04LX's 1024 steps a turn.
        assert!((s.angle_step - std::f64::consts::TAU / 1024.0).abs() < 1e-7);
        for (i, &r) in s.ranges.iter().enumerate() {
            if s.is_valid(i) {
                assert!((0.02..=5.6).contains(&r), "{r}");
                valid += 1;
            } else {
                assert_eq!(r, 0.0, "no return must be 0");
            }
        }
    }
    assert_eq!(valid, 231_818);
    // Recorded 2010-08-26: the header stamp, 1282836370.970876375 s.
    assert_eq!(bag.scans[0].stamp_ns, 1_282_836_370_970_876_375);
    assert!(bag.scans.windows(2).all(|w| w[0].stamp_ns < w[1].stamp_ns));
}

#[test]
fn truncated_bag_keeps_the_messages_before_the_cut() {
    let full = demo_bag();
    let whole = rosbag::read("demo.bag", &full, false).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.bag");
    std::fs::write(&cut, &full[..full.len() * 2 / 5]).unwrap();
    let bytes = std::fs::read(&cut).unwrap();
    let part = rosbag::read("cut.bag", &bytes, false).unwrap();
    let why = part.truncated.as_deref().expect("a truncation warning");
    assert!(why.contains("cut short"), "{why}");
    assert!(!part.scans.is_empty() && part.scans.len() < whole.scans.len());
    assert_eq!(part.scans[..], whole.scans[..part.scans.len()]);

    // Through the binary: finished with data loss, output written.
    let out = dir.path().join("out.mcap");
    stopgo()
        .args(["ingest", "--stations", "per-scan"])
        .arg(&cut)
        .arg("-o")
        .arg(&out)
        .assert()
        .code(3)
        .stderr(predicates::str::contains("cut short"));
    assert!(out.exists());
}

/// ROS 1 serialisation, little endian and packed.
#[derive(Default)]
struct Ros1(Vec<u8>);

impl Ros1 {
    fn u32(mut self, v: u32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn f64s(mut self, v: &[f64]) -> Self {
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
        self
    }
    fn bytes(mut self, v: &[u8]) -> Self {
        self.0.extend_from_slice(v);
        self
    }
    fn string(self, s: &str) -> Self {
        self.u32(s.len() as u32).bytes(s.as_bytes())
    }
    fn header(self, sec: u32, nsec: u32, frame: &str) -> Self {
        self.u32(7).u32(sec).u32(nsec).string(frame)
    }
}

fn bag_field(name: &str, value: &[u8]) -> Vec<u8> {
    let mut f = ((name.len() + 1 + value.len()) as u32)
        .to_le_bytes()
        .to_vec();
    f.extend_from_slice(name.as_bytes());
    f.push(b'=');
    f.extend_from_slice(value);
    f
}

fn bag_record(fields: &[(&str, &[u8])], data: &[u8]) -> Vec<u8> {
    let header: Vec<u8> = fields.iter().flat_map(|(n, v)| bag_field(n, v)).collect();
    let mut r = (header.len() as u32).to_le_bytes().to_vec();
    r.extend(header);
    r.extend_from_slice(&(data.len() as u32).to_le_bytes());
    r.extend_from_slice(data);
    r
}

/// A bag of one chunk: connections (id, topic, type) and messages (conn, sec, body).
fn write_bag(
    conns: &[(u32, &str, &str)],
    msgs: &[(u32, u32, Vec<u8>)],
    compression: &str,
) -> Vec<u8> {
    let mut chunk = Vec::new();
    for (id, topic, kind) in conns {
        let data: Vec<u8> = [
            ("topic", topic.as_bytes()),
            ("type", kind.as_bytes()),
            ("md5sum", b"*"),
        ]
        .iter()
        .flat_map(|(n, v)| bag_field(n, v))
        .collect();
        chunk.extend(bag_record(
            &[
                ("op", &[7]),
                ("conn", &id.to_le_bytes()),
                ("topic", topic.as_bytes()),
            ],
            &data,
        ));
    }
    for (conn, sec, body) in msgs {
        let time = (u64::from(*sec)).to_le_bytes();
        chunk.extend(bag_record(
            &[("op", &[2]), ("conn", &conn.to_le_bytes()), ("time", &time)],
            body,
        ));
    }
    let chunk_rec = bag_record(
        &[
            ("op", &[5]),
            ("compression", compression.as_bytes()),
            ("size", &(chunk.len() as u32).to_le_bytes()),
        ],
        &chunk,
    );
    let mut out = rosbag::MAGIC.to_vec();
    let header_len = bag_record(&[("op", &[3]), ("index_pos", &[0; 8])], &[]).len();
    let index_pos = (out.len() + header_len + chunk_rec.len()) as u64;
    out.extend(bag_record(
        &[("op", &[3]), ("index_pos", &index_pos.to_le_bytes())],
        &[],
    ));
    out.extend(chunk_rec);
    out.extend(bag_record(
        &[("op", &[6]), ("ver", &1u32.to_le_bytes())],
        &[],
    ));
    out
}

fn nav_sat_fix(status: i8, lat: f64) -> Vec<u8> {
    let cov = [0.0004, 0.0001, 0.0, 0.0001, 0.0009, 0.0, 0.0, 0.0, 0.0025];
    Ros1::default()
        .header(1_700_000_000, 250_000_000, "/gps")
        .bytes(&[status as u8, 1, 0])
        .f64s(&[lat, 15.6543210, 71.25])
        .f64s(&cov)
        .bytes(&[covariance_type::KNOWN])
        .0
}

fn transform(parent: &str, child: &str, x: f64, yaw: f64) -> Ros1 {
    let (s, c) = (yaw / 2.0).sin_cos();
    Ros1::default()
        .header(1_700_000_001, 0, parent)
        .string(child)
        .f64s(&[x, -0.5, 0.0, 0.0, 0.0, s, c])
}

#[test]
fn bag_fixes_odometry_and_tf_decode() {
    let odom = Ros1::default()
        .header(1_700_000_002, 0, "odom")
        .string("base_link")
        .f64s(&[1.5, 2.5, 0.0, 0.0, 0.0, (0.3f64).sin(), (0.3f64).cos()])
        .f64s(&[0.0; 36 + 6 + 36])
        .0;
    let tf = transform("map", "odom", 9.0, 1.0).0;
    let mut tf_msg = Ros1::default().u32(2).0;
    tf_msg.extend(tf);
    tf_msg.extend(transform("/odom", "base_footprint", 3.0, -2.5).0);
    let bytes = write_bag(
        &[
            (0, "/fix", "sensor_msgs/NavSatFix"),
            (1, "/odom", "nav_msgs/Odometry"),
            (2, "/tf", "tf2_msgs/TFMessage"),
            (3, "/imu", "sensor_msgs/Imu"),
        ],
        &[
            (0, 1, nav_sat_fix(2, 38.1234567)),
            (0, 2, nav_sat_fix(-1, f64::NAN)),
            (1, 3, odom),
            (2, 4, tf_msg),
            (3, 5, vec![1, 2, 3]),
        ],
        "none",
    );
    let bag = rosbag::read("t.bag", &bytes, false).unwrap();
    assert_eq!(bag.truncated, None);
    assert_eq!(bag.fixes.len(), 1);
    let f = &bag.fixes[0];
    assert_eq!(f.antenna, "gps");
    assert_eq!(f.stamp_ns, 1_700_000_000_250_000_000);
    assert_eq!(
        (f.latitude, f.longitude, f.altitude),
        (38.1234567, 15.6543210, 71.25)
    );
    assert_eq!(f.quality, FixQuality::Dgps); // GBAS_FIX, read cautiously
    assert_eq!(f.position_covariance[4], 0.0009);
    assert_eq!(f.position_covariance_type, covariance_type::KNOWN);
    assert_eq!(bag.dropped["NavSatFix without position"], 1);
    assert_eq!(bag.ignored["/imu"], 1);
    // Odometry, and of the /tf message only odom → base_footprint.
    assert_eq!(bag.odometry.len(), 2);
    let o = &bag.odometry[0];
    assert_eq!((o.x, o.y), (1.5, 2.5));
    assert!((o.theta - 0.6).abs() < 1e-12, "{}", o.theta);
    let t = &bag.odometry[1];
    assert_eq!(t.x, 3.0);
    assert!((t.theta + 2.5).abs() < 1e-12, "{}", t.theta);

    // read_logs routes the fix to its antenna.
    let rec = read_logs(&[("t.bag".into(), bytes)], &LogOptions::default()).unwrap();
    assert_eq!(rec.fixes["gps"].len(), 1);
    assert_eq!(rec.odometry.len(), 2);
}

#[test]
fn bag_message_that_does_not_fit_its_type_names_topic_and_record() {
    let short = nav_sat_fix(0, 38.0)[..40].to_vec();
    let bytes = write_bag(
        &[(0, "/fix", "sensor_msgs/NavSatFix")],
        &[(0, 1, short)],
        "none",
    );
    let e = rosbag::read("t.bag", &bytes, false)
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("t.bag: /fix record 0: expected"), "{e}");
    let lenient = rosbag::read("t.bag", &bytes, true).unwrap();
    assert_eq!(lenient.skipped["undecodable NavSatFix"], 1);
}

/// A chunk in a compression ROS 1 does not have, and one marked bz2 whose data is not.
#[test]
fn bag_chunks_that_do_not_decompress_are_refused_clearly() {
    let bytes = write_bag(&[(0, "/fix", "sensor_msgs/NavSatFix")], &[], "zstd");
    let e = rosbag::read("t.bag", &bytes, false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("t.bag") && e.contains("zstd-compressed") && e.contains("lz4 and bz2"),
        "{e}"
    );
    let bytes = write_bag(&[(0, "/fix", "sensor_msgs/NavSatFix")], &[], "bz2");
    let e = rosbag::read("t.bag", &bytes, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bz2 data that does not decompress"), "{e}");
}

/// ROS 2 CDR: encapsulation header, then each primitive aligned to its size.
struct Cdr {
    body: Vec<u8>,
    big: bool,
}

impl Cdr {
    fn new(big: bool) -> Self {
        Cdr {
            body: Vec::new(),
            big,
        }
    }
    fn put<const N: usize>(&mut self, le: [u8; N]) -> &mut Self {
        while self.body.len() % N != 0 {
            self.body.push(0xAA); // padding: must be skipped, whatever it holds
        }
        let mut b = le;
        if self.big {
            b.reverse();
        }
        self.body.extend_from_slice(&b);
        self
    }
    fn u8(&mut self, v: u8) -> &mut Self {
        self.put(v.to_le_bytes())
    }
    fn u16(&mut self, v: u16) -> &mut Self {
        self.put(v.to_le_bytes())
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.put(v.to_le_bytes())
    }
    fn f32(&mut self, v: f32) -> &mut Self {
        self.put(v.to_le_bytes())
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        self.put(v.to_le_bytes())
    }
    fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.body.extend_from_slice(s.as_bytes());
        self.body.push(0);
        self
    }
    fn header(&mut self, sec: u32, nsec: u32, frame: &str) -> &mut Self {
        self.u32(sec).u32(nsec).string(frame)
    }
    fn bytes(&self) -> Vec<u8> {
        let mut out = vec![0, if self.big { 0 } else { 1 }, 0, 0];
        out.extend_from_slice(&self.body);
        out
    }
}

fn cdr_scan(big: bool) -> Vec<u8> {
    let mut c = Cdr::new(big);
    c.header(1_700_000_000, 5, "laser");
    for v in [-1.5f32, 1.5, 0.75, 0.0, 0.1, 0.1, 30.0] {
        c.f32(v);
    }
    c.u32(5);
    for r in [1.0f32, f32::NAN, 2.5, f32::INFINITY, 40.0] {
        c.f32(r);
    }
    c.u32(5);
    for i in 0..5 {
        c.f32(i as f32 * 10.0);
    }
    c.bytes()
}

fn cdr_fix(big: bool) -> Vec<u8> {
    let mut c = Cdr::new(big);
    c.header(1_700_000_001, 0, "gps_link");
    c.u8(0).u16(1); // status FIX, service GPS: u16 aligned after the i8
    c.f64(38.1234567).f64(15.6543210).f64(71.25);
    for v in [0.01, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 0.04] {
        c.f64(v);
    }
    c.u8(covariance_type::DIAGONAL_KNOWN);
    c.bytes()
}

/// An MCAP of (topic, schema, encoding, messages) written with the `mcap` crate.
fn write_mcap(channels: &[(&str, &str, &str, Vec<Vec<u8>>)]) -> Vec<u8> {
    let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
    for (topic, schema, encoding, messages) in channels {
        let schema_encoding = if *encoding == "cdr" {
            "ros2msg"
        } else {
            "jsonschema"
        };
        let sid = w.add_schema(schema, schema_encoding, b"").unwrap();
        let cid = w
            .add_channel(sid, topic, encoding, &Default::default())
            .unwrap();
        for (i, data) in messages.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: cid,
                sequence: i as u32,
                log_time: i as u64,
                publish_time: i as u64,
            };
            w.write_to_known_channel(&header, data).unwrap();
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn ros2_cdr_mcap_both_byte_orders() {
    for big in [false, true] {
        let bytes = write_mcap(&[
            (
                "/scan",
                "sensor_msgs/msg/LaserScan",
                "cdr",
                vec![cdr_scan(big)],
            ),
            (
                "/fix",
                "sensor_msgs/msg/NavSatFix",
                "cdr",
                vec![cdr_fix(big)],
            ),
            (
                "/rosout",
                "rcl_interfaces/msg/Log",
                "cdr",
                vec![vec![0, 1, 0, 0]],
            ),
        ]);
        let rec = read_logs(&[("r2.mcap".into(), bytes)], &LogOptions::default()).unwrap();
        assert_eq!(rec.scans.len(), 1, "big endian: {big}");
        let s = &rec.scans[0];
        assert_eq!(s.stamp_ns, 1_700_000_000_000_000_005);
        assert_eq!((s.start_angle, s.angle_step), (-1.5, 0.75));
        // NaN, inf and beyond range_max are no return.
        assert_eq!(s.ranges, vec![1.0, 0.0, 2.5, 0.0, 0.0]);
        assert_eq!(s.intensities, vec![0.0, 10.0, 20.0, 30.0, 40.0]);
        let f = &rec.fixes["gps_link"][0];
        assert_eq!(
            (f.latitude, f.longitude, f.altitude),
            (38.1234567, 15.6543210, 71.25)
        );
        assert_eq!(f.quality, FixQuality::Single);
        let (se, sn) = f.sigma_en();
        assert!((se - 0.1).abs() < 1e-15 && (sn - 0.02f64.sqrt()).abs() < 1e-15);
        assert_eq!(f.position_covariance[8], 0.04);
        assert!(
            rec.files[0].1.contains("/rosout: 1 messages not read"),
            "{:?}",
            rec.files
        );
    }
}

#[test]
fn foxglove_json_scan_and_fix_without_our_fields() {
    let scan = serde_json::json!({
        "timestamp": {"sec": 10, "nsec": 500}, "frame_id": "lidar",
        "pose": {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
        "start_angle": -1.0, "end_angle": 1.0, "ranges": [1.5, null, 2.0, 3.5, 0.0], "intensities": []
    });
    let fix = serde_json::json!({
        "timestamp": {"sec": 11, "nsec": 0}, "frame_id": "ant",
        "latitude": 45.5, "longitude": 9.25, "altitude": 120.0,
        "position_covariance": [4, 0, 0, 0, 4, 0, 0, 0, 9], "position_covariance_type": 2
    });
    let bytes = write_mcap(&[
        (
            "/lidar",
            "foxglove.LaserScan",
            "json",
            vec![scan.to_string().into_bytes()],
        ),
        (
            "/gnss/rover",
            "foxglove.LocationFix",
            "json",
            vec![fix.to_string().into_bytes()],
        ),
    ]);
    let rec = read_logs(&[("fg.mcap".into(), bytes)], &LogOptions::default()).unwrap();
    let s = &rec.scans[0];
    assert_eq!((s.stamp_ns, s.frame_id.as_str()), (10_000_000_500, "lidar"));
    assert_eq!(
        (s.start_angle, s.angle_step, s.end_angle()),
        (-1.0, 0.5, 1.0)
    );
    assert_eq!(s.ranges, vec![1.5, 0.0, 2.0, 3.5, 0.0]);
    assert_eq!(
        (s.is_valid(0), s.is_valid(1), s.is_valid(3)),
        (true, false, true)
    );
    // The topic /gnss/rover names the antenna.
    let f = &rec.fixes["rover"][0];
    assert_eq!((f.latitude, f.sigma_en()), (45.5, (2.0, 2.0)));
    assert_eq!(f.quality, FixQuality::Single);
}

#[test]
fn bad_cdr_message_names_channel_and_record_and_protobuf_is_refused() {
    let mut short = cdr_fix(false);
    short.truncate(30);
    let bytes = write_mcap(&[(
        "/fix",
        "sensor_msgs/msg/NavSatFix",
        "cdr",
        vec![cdr_fix(false), short],
    )]);
    let e = read_logs(&[("r2.mcap".into(), bytes)], &LogOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("r2.mcap: /fix record 1: does not fit sensor_msgs/msg/NavSatFix"),
        "{e}"
    );

    let bytes = write_mcap(&[("/scan", "foxglove.LaserScan", "protobuf", vec![vec![8, 1]])]);
    let e = read_logs(&[("pb.mcap".into(), bytes)], &LogOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("/scan is protobuf"), "{e}");
}

/// A bag from `tests/fixtures/rosbags/` (written by rosbags, not by stopgo).
fn rosbags_bag(compression: &str) -> Vec<u8> {
    std::fs::read(repo(&format!(
        "tests/fixtures/rosbags/scans-{compression}.bag"
    )))
    .unwrap()
}

/// `rosbag record --lz4` and `--bz2` bags, as another library writes them, read like the
/// same bag stored as it is; one cut short keeps what its complete records hold, and one
/// whose compressed data is damaged is refused, naming the chunk.
#[test]
fn lz4_and_bz2_bags_written_by_rosbags_read_like_the_uncompressed_one() {
    let plain = rosbag::read("none.bag", &rosbags_bag("none"), false).unwrap();
    assert_eq!(plain.scans.len(), 40);
    for (k, s) in plain.scans.iter().enumerate() {
        assert_eq!(s.ranges.len(), 181);
        let r = 1.0 + 0.01 * 90.0 + 0.001 * k as f64;
        assert!(
            (f64::from(s.ranges[90]) - r).abs() < 1e-6,
            "{}",
            s.ranges[90]
        );
    }
    for compression in ["lz4", "bz2"] {
        let bytes = rosbags_bag(compression);
        let bag = rosbag::read("c.bag", &bytes, false).unwrap();
        assert_eq!(bag.truncated, None, "{compression}");
        assert_eq!(bag.scans, plain.scans, "{compression}");
        let cut = rosbag::read("cut.bag", &bytes[..bytes.len() * 2 / 3], false).unwrap();
        assert!(cut.truncated.is_some(), "{compression}");
        assert!(!cut.scans.is_empty() && cut.scans.len() < plain.scans.len());
        assert_eq!(
            cut.scans[..],
            plain.scans[..cut.scans.len()],
            "{compression}"
        );
    }
    // A flipped byte inside the first bz2 chunk's data fails its CRC.
    let mut damaged = rosbags_bag("bz2");
    let at = damaged
        .windows(3)
        .position(|w| w == b"BZh")
        .expect("a bzip2 stream");
    damaged[at + 200] ^= 0x55;
    let e = rosbag::read("d.bag", &damaged, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("d.bag") && e.contains("chunk at byte"), "{e}");
}
