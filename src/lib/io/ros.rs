//! ROS messages a survey needs (`LaserScan`, `NavSatFix`, `Odometry`, `TFMessage`),
//! decoded from either wire form: ROS 1 serialisation (little endian, packed, strings
//! without terminator, `Header` with `seq`) as in bags, and ROS 2 CDR (an encapsulation
//! header choosing the byte order, every primitive aligned to its size counted from the
//! end of that header, strings with a NUL, `Header` without `seq`) as in ROS 2 MCAPs.
//!
//! Conversions, the same for both:
//! - `LaserScan`: stamp → ns; beam `i` at `angle_min + i·angle_increment`; NaN, ±inf and
//!   ranges outside `[range_min, range_max]` become 0 (no return, as [`Scan`] says).
//! - `NavSatFix`: `status` −1 (NO_FIX) → `none`, 0 (FIX) → `single`, 1 (SBAS_FIX) and
//!   2 (GBAS_FIX) → `dgps`. ROS drivers report RTK as GBAS_FIX without saying fixed or
//!   float, so it is read as `dgps`, the cautious reading; the covariance (ENU, m², same
//!   layout and type codes as ours) carries the real precision. Altitude is ellipsoidal
//!   in both. Fixes without a finite latitude and longitude carry no position: dropped.
//! - `Odometry` / `TFMessage` (frame `odom` → `base_link` or `base_footprint`): x, y and
//!   the yaw of the quaternion.

use crate::model::gnss::covariance_type;
use crate::model::{FixQuality, GnssFix, Odometry, Scan};

/// The two wire forms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wire {
    /// ROS 1: packed little endian.
    Ros1,
    /// ROS 2 CDR (XCDR1), byte order from the encapsulation header.
    Cdr { big_endian: bool },
}

/// A cursor over one serialised message.
pub struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    wire: Wire,
}

/// What a message decoder returns: the value or why the bytes do not fit.
pub type Decoded<T> = Result<T, String>;

impl<'a> Reader<'a> {
    /// A ROS 1 message body.
    pub fn ros1(data: &'a [u8]) -> Self {
        Reader {
            data,
            pos: 0,
            wire: Wire::Ros1,
        }
    }

    /// A CDR message: reads the 4-byte encapsulation header (`00 00` big endian, `00 01`
    /// little endian; the PL_CDR forms are for DDS discovery, not topic data).
    pub fn cdr(data: &'a [u8]) -> Decoded<Self> {
        let big_endian = match data.get(..2) {
            Some([0, 0]) => true,
            Some([0, 1]) => false,
            Some(h) => return Err(format!("CDR encapsulation 00 00 or 00 01, found {h:02x?}")),
            None => return Err("a 4-byte CDR encapsulation header, found less".into()),
        };
        let body = data
            .get(4..)
            .ok_or("a 4-byte CDR encapsulation header, found less")?;
        Ok(Reader {
            data: body,
            pos: 0,
            wire: Wire::Cdr { big_endian },
        })
    }

    fn take<const N: usize>(&mut self) -> Decoded<[u8; N]> {
        if let Wire::Cdr { .. } = self.wire {
            // CDR aligns each primitive to its own size, relative to the body's start.
            self.pos = self.pos.next_multiple_of(N);
        }
        let bytes = self
            .data
            .get(self.pos..self.pos + N)
            .ok_or_else(|| format!("{N} more bytes at offset {}, found the end", self.pos))?;
        self.pos += N;
        let mut out: [u8; N] = bytes.try_into().map_err(|_| "slice length")?;
        if matches!(self.wire, Wire::Cdr { big_endian: true }) {
            out.reverse();
        }
        Ok(out)
    }

    pub fn u8(&mut self) -> Decoded<u8> {
        Ok(self.take::<1>()?[0])
    }

    pub fn i8(&mut self) -> Decoded<i8> {
        Ok(i8::from_le_bytes(self.take()?))
    }

    pub fn u16(&mut self) -> Decoded<u16> {
        Ok(u16::from_le_bytes(self.take()?))
    }

    pub fn u32(&mut self) -> Decoded<u32> {
        Ok(u32::from_le_bytes(self.take()?))
    }

    pub fn i32(&mut self) -> Decoded<i32> {
        Ok(i32::from_le_bytes(self.take()?))
    }

    pub fn f32(&mut self) -> Decoded<f32> {
        Ok(f32::from_le_bytes(self.take()?))
    }

    pub fn f64(&mut self) -> Decoded<f64> {
        Ok(f64::from_le_bytes(self.take()?))
    }

    /// A sequence length, checked against the bytes left so a corrupt length cannot make
    /// us allocate gigabytes.
    fn len(&mut self, elem: usize) -> Decoded<usize> {
        let n = self.u32()? as usize;
        let left = self.data.len() - self.pos;
        if n.saturating_mul(elem) > left {
            return Err(format!(
                "a sequence of {n} elements of {elem} bytes, found {left} bytes left"
            ));
        }
        Ok(n)
    }

    pub fn string(&mut self) -> Decoded<String> {
        let n = self.len(1)?;
        let mut bytes = &self.data[self.pos..self.pos + n];
        self.pos += n;
        if let Wire::Cdr { .. } = self.wire {
            bytes = bytes
                .strip_suffix(&[0])
                .ok_or("a NUL-terminated CDR string")?;
        }
        String::from_utf8(bytes.to_vec()).map_err(|_| "a UTF-8 string".to_string())
    }

    pub fn f32_seq(&mut self) -> Decoded<Vec<f32>> {
        let n = self.len(4)?;
        (0..n).map(|_| self.f32()).collect()
    }

    pub fn f64_array<const N: usize>(&mut self) -> Decoded<[f64; N]> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }

    /// `std_msgs/Header`: (stamp ns, frame_id); ROS 1 has a `seq` before the stamp.
    pub fn header(&mut self) -> Decoded<(u64, String)> {
        let sec = match self.wire {
            Wire::Ros1 => {
                self.u32()?; // seq
                i64::from(self.u32()?)
            }
            Wire::Cdr { .. } => i64::from(self.i32()?),
        };
        let nsec = self.u32()?;
        let frame = self.string()?;
        let ns = sec * 1_000_000_000 + i64::from(nsec);
        let ns = u64::try_from(ns).map_err(|_| format!("a stamp after 1970, found {sec} s"))?;
        Ok((ns, frame))
    }

    /// Checks that the message was read to its end (a layout check: a different message
    /// definition would leave bytes over or run short).
    pub fn finish(&self) -> Decoded<()> {
        // CDR pads a message to 4 bytes at most; ROS 1 has no padding.
        let slack = match self.wire {
            Wire::Ros1 => 0,
            Wire::Cdr { .. } => 3,
        };
        let left = self.data.len() - self.pos;
        if left > slack {
            return Err(format!(
                "the message to end at byte {}, found {left} more bytes",
                self.pos
            ));
        }
        Ok(())
    }
}

fn strip_slash(frame: &str) -> &str {
    frame.strip_prefix('/').unwrap_or(frame)
}

/// `sensor_msgs/LaserScan`.
pub fn laser_scan(r: &mut Reader) -> Decoded<Scan> {
    let (stamp_ns, frame_id) = r.header()?;
    let angle_min = r.f32()?;
    let _angle_max = r.f32()?;
    let angle_increment = r.f32()?;
    let _time_increment = r.f32()?;
    let _scan_time = r.f32()?;
    let range_min = r.f32()?;
    let range_max = r.f32()?;
    let mut ranges = r.f32_seq()?;
    let intensities = r.f32_seq()?;
    r.finish()?;
    if !intensities.is_empty() && intensities.len() != ranges.len() {
        return Err(format!(
            "as many intensities as ranges ({}), found {}",
            ranges.len(),
            intensities.len()
        ));
    }
    if !(angle_min.is_finite() && angle_increment.is_finite()) {
        return Err("finite angle_min and angle_increment".into());
    }
    for v in &mut ranges {
        if !(v.is_finite() && *v >= range_min && *v <= range_max) {
            *v = 0.0;
        }
    }
    Ok(Scan {
        stamp_ns,
        frame_id: strip_slash(&frame_id).to_string(),
        start_angle: f64::from(angle_min),
        angle_step: f64::from(angle_increment),
        ranges,
        intensities,
        range_min,
        range_max,
        range_sigma: Vec::new(),
    })
}

/// Our quality from `sensor_msgs/NavSatStatus.status` (see the module doc).
pub fn nav_sat_quality(status: i8) -> FixQuality {
    match status {
        0 => FixQuality::Single,
        1 | 2 => FixQuality::Dgps,
        _ => FixQuality::None,
    }
}

/// `sensor_msgs/NavSatFix`: `None` when it has no position. The antenna is the fix's
/// frame (`gnss` when empty).
pub fn nav_sat_fix(r: &mut Reader) -> Decoded<Option<GnssFix>> {
    let (stamp_ns, frame_id) = r.header()?;
    let status = r.i8()?;
    let _service = r.u16()?;
    let latitude = r.f64()?;
    let longitude = r.f64()?;
    let altitude = r.f64()?;
    let position_covariance = r.f64_array::<9>()?;
    let position_covariance_type = r.u8()?;
    r.finish()?;
    if !(latitude.is_finite() && longitude.is_finite()) {
        return Ok(None);
    }
    if position_covariance_type > covariance_type::KNOWN {
        return Err(format!(
            "position_covariance_type 0–3, found {position_covariance_type}"
        ));
    }
    let frame = strip_slash(&frame_id);
    Ok(Some(GnssFix {
        stamp_ns,
        antenna: if frame.is_empty() { "gnss" } else { frame }.to_string(),
        latitude,
        longitude,
        altitude,
        position_covariance,
        position_covariance_type,
        quality: nav_sat_quality(status),
        satellites: 0,
        hdop: None,
        sentence: "NavSatFix".into(),
    }))
}

/// Yaw (about z) of a unit quaternion (x, y, z, w), rad.
pub fn yaw([x, y, z, w]: [f64; 4]) -> f64 {
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// Whether a transform `parent → child` is the robot's odometry.
fn is_odometry(parent: &str, child: &str) -> bool {
    strip_slash(parent) == "odom" && matches!(strip_slash(child), "base_link" | "base_footprint")
}

/// `nav_msgs/Odometry`: the pose part.
pub fn odometry(r: &mut Reader) -> Decoded<Odometry> {
    let (stamp_ns, _frame) = r.header()?;
    let _child = r.string()?;
    let [x, y, _z] = r.f64_array::<3>()?;
    let q = r.f64_array::<4>()?;
    let _pose_covariance = r.f64_array::<36>()?;
    let _twist = r.f64_array::<6>()?;
    let _twist_covariance = r.f64_array::<36>()?;
    r.finish()?;
    Ok(Odometry {
        stamp_ns,
        x,
        y,
        theta: yaw(q),
    })
}

/// `tf2_msgs/TFMessage` (or ROS 1 `tf/tfMessage`, the same layout): the odometry
/// transforms in it.
pub fn tf_message(r: &mut Reader) -> Decoded<Vec<Odometry>> {
    // A TransformStamped is at least 7 f64 plus a header: 8 bytes is a safe lower bound.
    let n = r.len(8)?;
    let mut out = Vec::new();
    for _ in 0..n {
        let (stamp_ns, parent) = r.header()?;
        let child = r.string()?;
        let [x, y, _z] = r.f64_array::<3>()?;
        let q = r.f64_array::<4>()?;
        if is_odometry(&parent, &child) {
            out.push(Odometry {
                stamp_ns,
                x,
                y,
                theta: yaw(q),
            });
        }
    }
    r.finish()?;
    Ok(out)
}

/// What one message gave.
#[derive(Debug, Clone, PartialEq)]
pub enum Decodable {
    Scan(Scan),
    Fix(Option<GnssFix>),
    Odometry(Vec<Odometry>),
}

/// The message types we decode, by ROS 1 or ROS 2 type name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessageType {
    LaserScan,
    NavSatFix,
    Odometry,
    Tf,
}

impl MessageType {
    /// From `sensor_msgs/LaserScan` (ROS 1) or `sensor_msgs/msg/LaserScan` (ROS 2).
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name.replace("/msg/", "/").as_str() {
            "sensor_msgs/LaserScan" => MessageType::LaserScan,
            "sensor_msgs/NavSatFix" => MessageType::NavSatFix,
            "nav_msgs/Odometry" => MessageType::Odometry,
            "tf2_msgs/TFMessage" | "tf/tfMessage" => MessageType::Tf,
            _ => return None,
        })
    }

    /// Decodes one message of this type.
    pub fn decode(self, r: &mut Reader) -> Decoded<Decodable> {
        Ok(match self {
            MessageType::LaserScan => Decodable::Scan(laser_scan(r)?),
            MessageType::NavSatFix => Decodable::Fix(nav_sat_fix(r)?),
            MessageType::Odometry => Decodable::Odometry(vec![odometry(r)?]),
            MessageType::Tf => Decodable::Odometry(tf_message(r)?),
        })
    }
}
