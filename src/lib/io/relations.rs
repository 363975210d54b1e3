//! Ground-truth relations between scans (Kümmerle et al. 2009, "On measuring the
//! accuracy of SLAM algorithms"): one a line, `t_i t_j dx dy dz roll pitch yaw`, the pose
//! of the scan at time t_j in the frame of the scan at t_i (seconds on the log's clock;
//! metres and radians).

use crate::error::{Error, Result};
use crate::model::Relation;

/// Reads relations; `name` is used in messages. Blank lines and `#` comments are skipped.
///
/// # Errors
/// A line that is not eight numbers, naming the file and line.
pub fn parse(name: &str, text: &str) -> Result<Vec<Relation>> {
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let v: Option<Vec<f64>> = t
            .split_whitespace()
            .map(|x| x.parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect();
        match v {
            Some(v) if v.len() == 8 => out.push(Relation {
                t_i: v[0],
                t_j: v[1],
                dx: v[2],
                dy: v[3],
                dyaw: v[7],
            }),
            _ => {
                return Err(Error::parse(
                    name,
                    k as u64 + 1,
                    "eight numbers: t_i t_j dx dy dz roll pitch yaw",
                    line,
                ));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_relations_and_names_a_bad_line() {
        let r = parse("r", "# c\n1.5 2.5 0.1 -0.2 0 0 0 0.3\n\n").unwrap();
        assert_eq!(r.len(), 1);
        assert_eq!(
            (r[0].t_i, r[0].t_j, r[0].dx, r[0].dy, r[0].dyaw),
            (1.5, 2.5, 0.1, -0.2, 0.3)
        );
        let e = parse("rel.txt", "1 2 3\n").unwrap_err().to_string();
        assert!(
            e.starts_with("rel.txt:1:") && e.contains("eight numbers"),
            "{e}"
        );
    }
}
