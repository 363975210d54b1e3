//! g2o pose graphs (`VERTEX_SE2`, `EDGE_SE2`, `FIX`), so graphs made by other tools can be
//! adjusted here and ours checked there.
//!
//! `EDGE_SE2 i j dx dy dθ I11 I12 I13 I22 I23 I33` stores the upper triangle of the
//! information matrix; the measurement maps vertex j into vertex i's frame.

use crate::error::{Error, Result};
use crate::model::pose_graph::{Observation, Problem, Xyt};
use nalgebra::Matrix3;
use std::collections::HashMap;
use std::fmt::Write;

/// An `EDGE_SE2`.
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    pub from: u64,
    pub to: u64,
    pub measured: Xyt,
    /// Upper triangle, row by row: I11 I12 I13 I22 I23 I33.
    pub information: [f64; 6],
    /// Line in the file, for messages.
    pub line: u64,
}

/// A pose graph as read from a g2o file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Graph {
    /// Vertex id and (x, y, θ), in file order.
    pub vertices: Vec<(u64, Xyt)>,
    pub edges: Vec<Edge>,
    /// Ids named by `FIX` lines.
    pub fixed: Vec<u64>,
}

fn numbers<const N: usize>(path: &str, line: u64, fields: &[&str], what: &str) -> Result<[f64; N]> {
    if fields.len() != N {
        return Err(Error::parse(
            path,
            line,
            format!("{N} numbers after {what}"),
            format!("{} fields", fields.len()),
        ));
    }
    let mut out = [0.0; N];
    for (o, f) in out.iter_mut().zip(fields) {
        *o = f
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| Error::parse(path, line, format!("a number in {what}"), *f))?;
    }
    Ok(out)
}

fn id(path: &str, line: u64, field: Option<&&str>) -> Result<u64> {
    let f = field.copied().unwrap_or("end of line");
    f.parse()
        .map_err(|_| Error::parse(path, line, "a vertex id (non-negative integer)", f))
}

impl Graph {
    /// Parses a g2o file's text; `path` names it in messages.
    ///
    /// # Errors
    /// On a line that is not `VERTEX_SE2`, `EDGE_SE2` or `FIX` with the right fields, a
    /// repeated vertex, or an edge or `FIX` naming a vertex that is not defined.
    pub fn parse(path: &str, text: &str) -> Result<Self> {
        let mut g = Graph::default();
        let mut fix_lines = Vec::new();
        for (k, raw) in text.lines().enumerate() {
            let line = k as u64 + 1;
            let fields: Vec<&str> = raw.split_whitespace().collect();
            match fields.first().copied() {
                None => {}
                Some(t) if t.starts_with('#') => {}
                Some("VERTEX_SE2") => {
                    let v = id(path, line, fields.get(1))?;
                    let p = numbers::<3>(path, line, &fields[2..], "VERTEX_SE2 id")?;
                    g.vertices.push((v, p));
                }
                Some("EDGE_SE2") => {
                    let from = id(path, line, fields.get(1))?;
                    let to = id(path, line, fields.get(2))?;
                    let n =
                        numbers::<9>(path, line, fields.get(3..).unwrap_or(&[]), "EDGE_SE2 i j")?;
                    g.edges.push(Edge {
                        from,
                        to,
                        measured: [n[0], n[1], n[2]],
                        information: [n[3], n[4], n[5], n[6], n[7], n[8]],
                        line,
                    });
                }
                Some("FIX") => {
                    for f in &fields[1..] {
                        fix_lines.push((id(path, line, Some(f))?, line));
                    }
                }
                Some(other) => {
                    return Err(Error::parse(
                        path,
                        line,
                        "VERTEX_SE2, EDGE_SE2 or FIX",
                        other,
                    ));
                }
            }
        }
        let mut seen = HashMap::new();
        for (k, (v, _)) in g.vertices.iter().enumerate() {
            if seen.insert(*v, k).is_some() {
                return Err(Error::file(path, format!("vertex {v} is defined twice")));
            }
        }
        for e in &g.edges {
            for v in [e.from, e.to] {
                if !seen.contains_key(&v) {
                    return Err(Error::parse(
                        path,
                        e.line,
                        "an edge between defined vertices",
                        format!("vertex {v}"),
                    ));
                }
            }
            if e.from == e.to {
                return Err(Error::parse(
                    path,
                    e.line,
                    "an edge between two vertices",
                    format!("{0} → {0}", e.from),
                ));
            }
        }
        for (v, line) in fix_lines {
            if !seen.contains_key(&v) {
                return Err(Error::parse(
                    path,
                    line,
                    "FIX of a defined vertex",
                    format!("vertex {v}"),
                ));
            }
            g.fixed.push(v);
        }
        Ok(g)
    }

    /// The adjustment problem: poses in vertex order, `FIX`ed vertices held (the engine
    /// holds the first when there are none).
    pub fn to_problem(&self) -> Problem {
        let index: HashMap<u64, usize> = self
            .vertices
            .iter()
            .enumerate()
            .map(|(k, (v, _))| (*v, k))
            .collect();
        let mut fixed = vec![false; self.vertices.len()];
        for v in &self.fixed {
            fixed[index[v]] = true;
        }
        let observations = self
            .edges
            .iter()
            .map(|e| {
                let i = e.information;
                Observation::Relative {
                    from: index[&e.from],
                    to: index[&e.to],
                    measured: e.measured,
                    information: Matrix3::new(i[0], i[1], i[2], i[1], i[3], i[4], i[2], i[4], i[5]),
                }
            })
            .collect();
        Problem {
            poses: self.vertices.iter().map(|(_, p)| *p).collect(),
            fixed,
            observations,
        }
    }

    /// A problem's poses and relative observations as a graph, vertex k named `ids[k]`;
    /// its fixed poses become `FIX` lines. Observations that are not relative are left out.
    pub fn from_problem(ids: &[u32], problem: &Problem) -> Graph {
        let edges = problem
            .observations
            .iter()
            .filter_map(|o| match o {
                Observation::Relative {
                    from,
                    to,
                    measured,
                    information: i,
                } => Some(Edge {
                    from: u64::from(ids[*from]),
                    to: u64::from(ids[*to]),
                    measured: *measured,
                    information: [
                        i[(0, 0)],
                        i[(0, 1)],
                        i[(0, 2)],
                        i[(1, 1)],
                        i[(1, 2)],
                        i[(2, 2)],
                    ],
                    line: 0,
                }),
                _ => None,
            })
            .collect();
        Graph {
            vertices: ids
                .iter()
                .zip(&problem.poses)
                .map(|(&id, p)| (u64::from(id), *p))
                .collect(),
            edges,
            fixed: ids
                .iter()
                .zip(&problem.fixed)
                .filter(|(_, f)| **f)
                .map(|(&id, _)| u64::from(id))
                .collect(),
        }
    }

    /// The graph as g2o text, with the vertices at `poses` (in vertex order).
    pub fn to_text(&self, poses: &[Xyt]) -> String {
        let mut s = String::new();
        for ((v, _), p) in self.vertices.iter().zip(poses) {
            // `{:?}` prints the shortest text that reads back to the same f64.
            let _ = writeln!(s, "VERTEX_SE2 {v} {:?} {:?} {:?}", p[0], p[1], p[2]);
        }
        for e in &self.edges {
            let m = e.measured;
            let i = e.information;
            let _ = writeln!(
                s,
                "EDGE_SE2 {} {} {:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?}",
                e.from, e.to, m[0], m[1], m[2], i[0], i[1], i[2], i[3], i[4], i[5]
            );
        }
        for v in &self.fixed {
            let _ = writeln!(s, "FIX {v}");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_back_what_it_writes() {
        let text = "# a comment\nVERTEX_SE2 0 0 0 0\nVERTEX_SE2 5 1.5 -0.25 0.1\n\
                    EDGE_SE2 0 5 1.5 -0.25 0.1 10 0.5 0 20 0 30\nFIX 0\n";
        let g = Graph::parse("t.g2o", text).unwrap();
        assert_eq!(g.vertices.len(), 2);
        assert_eq!(g.edges[0].information, [10.0, 0.5, 0.0, 20.0, 0.0, 30.0]);
        let poses: Vec<Xyt> = g.vertices.iter().map(|v| v.1).collect();
        assert_eq!(
            Graph::parse("u.g2o", &g.to_text(&poses)).unwrap().vertices,
            g.vertices
        );
        let p = g.to_problem();
        assert_eq!(p.fixed, vec![true, false]);
        let Observation::Relative { information, .. } = &p.observations[0] else {
            panic!("an edge is a relative observation")
        };
        assert_eq!(information[(1, 0)], 0.5);
    }

    #[test]
    fn errors_name_the_line() {
        let e = Graph::parse(
            "bad.g2o",
            "VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("bad.g2o:2:") && e.contains("vertex 7"), "{e}");
        let e = Graph::parse("bad.g2o", "VERTEX_SE2 0 0 x 0\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("bad.g2o:1:") && e.contains("found x"), "{e}");
    }
}
