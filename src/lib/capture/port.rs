//! Serial ports: opening a `DEVICE[:BAUD]` with errors that say what to check, and a line
//! reader with deadlines over the raw byte stream.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::io::{ErrorKind, Read};
use std::time::{Duration, Instant};

/// A device path and its baud rate.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeviceSpec {
    pub path: String,
    pub baud: u32,
}

impl DeviceSpec {
    /// Parses `PATH[:BAUD]`, with `default_baud` when none is given.
    ///
    /// # Errors
    /// A baud rate that is not a positive integer.
    pub fn parse(s: &str, default_baud: u32) -> Result<Self> {
        match s.rsplit_once(':') {
            Some((path, baud)) if !path.is_empty() => {
                let baud = baud.parse().ok().filter(|&b| b > 0).ok_or_else(|| {
                    Error::parameter(s, format!("expected DEVICE[:BAUD], baud '{baud}'"))
                })?;
                Ok(DeviceSpec {
                    path: path.to_string(),
                    baud,
                })
            }
            _ => Ok(DeviceSpec {
                path: s.to_string(),
                baud: default_baud,
            }),
        }
    }

    /// Opens the port, raw 8N1, with a short read timeout so readers can check deadlines.
    ///
    /// # Errors
    /// The device is missing, busy or not permitted; the message names the usual fix.
    pub fn open(&self) -> Result<Box<dyn serialport::SerialPort>> {
        let port = serialport::new(&self.path, self.baud)
            .timeout(Duration::from_millis(20))
            .open()
            .map_err(|e| {
                let hint = match e.kind() {
                    serialport::ErrorKind::NoDevice => {
                        " (is it plugged in, or already opened by another program?)"
                    }
                    serialport::ErrorKind::Io(ErrorKind::PermissionDenied) => {
                        " (add yourself to the dialout group, or install the udev rule of the README)"
                    }
                    _ => "",
                };
                Error::file(
                    &self.path,
                    format!("cannot open at {} baud: {e}{hint}", self.baud),
                )
            })?;
        // Bytes from before the port was ours belong to no one's recording.
        port.clear(serialport::ClearBuffer::Input)
            .map_err(|e| Error::file(&self.path, format!("cannot clear the input: {e}")))?;
        Ok(port)
    }
}

impl std::fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.path, self.baud)
    }
}

/// What a line read gave.
#[derive(Debug, Clone, PartialEq)]
pub enum Line {
    /// A line without its terminator (LF, CR LF or CR).
    Text(String),
    /// Nothing complete before the deadline.
    Timeout,
}

/// Splits a byte stream into lines; counts the bytes that are not text.
pub struct LineReader<R> {
    port: R,
    buf: Vec<u8>,
    /// Bytes read in all, and how many of them were outside printable ASCII.
    pub bytes: u64,
    pub binary_bytes: u64,
}

impl<R: Read> LineReader<R> {
    pub fn new(port: R) -> Self {
        LineReader {
            port,
            buf: Vec::new(),
            bytes: 0,
            binary_bytes: 0,
        }
    }

    pub fn get_mut(&mut self) -> &mut R {
        &mut self.port
    }

    /// Drops whatever was received but not read.
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    /// The next line, waiting at most until `deadline`.
    ///
    /// # Errors
    /// The device went away (end of file, I/O error other than a timeout).
    pub fn read_line(&mut self, deadline: Instant) -> std::io::Result<Line> {
        loop {
            if let Some(i) = self.buf.iter().position(|&b| b == b'\n') {
                let mut line: Vec<u8> = self.buf.drain(..=i).collect();
                line.pop();
                if line.last() == Some(&b'\r') {
                    line.pop();
                }
                return Ok(Line::Text(String::from_utf8_lossy(&line).into_owned()));
            }
            if Instant::now() >= deadline {
                return Ok(Line::Timeout);
            }
            let mut chunk = [0u8; 4096];
            match self.port.read(&mut chunk) {
                Ok(0) => {
                    return Err(std::io::Error::new(
                        ErrorKind::UnexpectedEof,
                        "device closed",
                    ));
                }
                Ok(n) => {
                    self.bytes += n as u64;
                    self.binary_bytes += chunk[..n]
                        .iter()
                        .filter(|&&b| !(b.is_ascii_graphic() || b" \r\n\t".contains(&b)))
                        .count() as u64;
                    self.buf.extend_from_slice(&chunk[..n]);
                    // A stream without line ends (wrong baud rate) must not grow forever.
                    if self.buf.len() > 1 << 16 {
                        self.buf.drain(..self.buf.len() - 4096);
                    }
                }
                Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) => {}
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
    }
}

/// Host time now, ns since 1970.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}
