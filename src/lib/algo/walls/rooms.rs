//! Rooms: the bounded faces of the graph of walls, openings and unobserved stretches that
//! hold a station.

use super::*;

/// A room: a closed ring of walls, openings and unobserved stretches around stations.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Room {
    /// The ring, counter-clockwise, its first point repeated last.
    pub ring: Vec<[f64; 2]>,
    /// m².
    pub area: f64,
    /// m.
    pub perimeter: f64,
    /// Openings on its boundary.
    pub openings: usize,
    /// Length of its boundary that no scan saw, m.
    pub unobserved: f64,
}

/// What an edge of the plan's graph is.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Edge {
    Wall,
    Opening,
    Unobserved,
}

/// The plan's graph: its vertices (ends within 1 mm are one) and its edges, split where a
/// vertex lies on one.
struct Graph {
    vertices: Vec<Vector2<f64>>,
    /// Neighbours of each vertex: (vertex, what the edge is), by angle counter-clockwise.
    around: Vec<Vec<(usize, Edge)>>,
}

impl Graph {
    pub(super) fn of(o: &Outcome) -> Graph {
        let mut lines: Vec<(Vector2<f64>, Vector2<f64>, Edge)> = o
            .walls
            .iter()
            .filter(|w| !w.clutter)
            .map(|w| (Vector2::from(w.start), Vector2::from(w.end), Edge::Wall))
            .collect();
        lines.extend(o.gaps.iter().map(|g| {
            let kind = match g.kind {
                GapKind::Opening => Edge::Opening,
                GapKind::Unobserved => Edge::Unobserved,
            };
            (Vector2::from(g.start), Vector2::from(g.end), kind)
        }));
        let mut vertices: Vec<Vector2<f64>> = Vec::new();
        let index = |p: Vector2<f64>, vertices: &mut Vec<Vector2<f64>>| match vertices
            .iter()
            .position(|v| (v - p).norm() <= MEETS)
        {
            Some(k) => k,
            None => {
                vertices.push(p);
                vertices.len() - 1
            }
        };
        let ends: Vec<(usize, usize, Edge)> = lines
            .iter()
            .map(|&(a, b, kind)| (index(a, &mut vertices), index(b, &mut vertices), kind))
            .collect();
        let mut around: Vec<Vec<(usize, Edge)>> = vec![Vec::new(); vertices.len()];
        for (a, b, kind) in ends {
            let (pa, pb) = (vertices[a], vertices[b]);
            // The vertices on the edge, in order along it: T-junctions split it.
            let mut on: Vec<(f64, usize)> = vertices
                .iter()
                .enumerate()
                .filter_map(|(k, v)| {
                    let d = pb - pa;
                    let t = (v - pa).dot(&d) / d.norm_squared().max(1e-12);
                    let off = (pa + d * t - v).norm();
                    (off <= MEETS && t > 0.0 && t < 1.0 && k != a && k != b).then_some((t, k))
                })
                .collect();
            on.sort_by(|x, y| x.0.total_cmp(&y.0));
            let chain: Vec<usize> = std::iter::once(a)
                .chain(on.into_iter().map(|(_, k)| k))
                .chain(std::iter::once(b))
                .collect();
            for w in chain.windows(2) {
                if w[0] != w[1] && !around[w[0]].iter().any(|&(n, _)| n == w[1]) {
                    around[w[0]].push((w[1], kind));
                    around[w[1]].push((w[0], kind));
                }
            }
        }
        for (k, list) in around.iter_mut().enumerate() {
            let at = vertices[k];
            list.sort_by(|x, y| {
                let (dx, dy) = (vertices[x.0] - at, vertices[y.0] - at);
                dx.y.atan2(dx.x)
                    .total_cmp(&dy.y.atan2(dy.x))
                    .then(x.0.cmp(&y.0))
            });
        }
        Graph { vertices, around }
    }

    /// The bounded faces of the graph, each as its vertices and edges in counter-clockwise
    /// order: walking an edge, the next one turns as far right as the vertex allows.
    pub(super) fn faces(&self) -> Vec<Vec<(usize, Edge)>> {
        let mut seen = std::collections::HashSet::new();
        let mut out = Vec::new();
        for u in 0..self.vertices.len() {
            for &(v, _) in &self.around[u] {
                if seen.contains(&(u, v)) {
                    continue;
                }
                let mut face = Vec::new();
                let (mut a, mut b) = (u, v);
                while seen.insert((a, b)) {
                    let list = &self.around[b];
                    let back = list.iter().position(|&(n, _)| n == a).unwrap_or(0);
                    // The neighbour just clockwise of the way back keeps the face on
                    // the left.
                    let (next, _) = list[(back + list.len() - 1) % list.len()];
                    let edge = self.around[a]
                        .iter()
                        .find(|&&(n, _)| n == b)
                        .map_or(Edge::Wall, |&(_, k)| k);
                    face.push((a, edge));
                    (a, b) = (b, next);
                }
                out.push(face);
            }
        }
        out
    }
}

/// Twice the signed area of a ring (counter-clockwise positive).
fn shoelace(ring: &[Vector2<f64>]) -> f64 {
    ring.iter()
        .zip(ring.iter().cycle().skip(1))
        .map(|(p, q)| p.x * q.y - q.x * p.y)
        .sum()
}

pub(super) fn contains(ring: &[Vector2<f64>], p: &Vector2<f64>) -> bool {
    let mut inside = false;
    for (a, b) in ring.iter().zip(ring.iter().cycle().skip(1)) {
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y) {
            inside = !inside;
        }
    }
    inside
}

/// The rooms of a plan: the bounded faces of the graph of its walls, openings and
/// unobserved stretches that hold at least one of `stations` and no other such face (the
/// building's outline holds every room; a box of furniture, seen from outside, holds no
/// station), and that are at least `min_width` wide (twice the area over the perimeter:
/// the band between a thick wall's two faces is not a room).
pub fn rooms(o: &Outcome, stations: &[Point2<f64>], min_width: f64) -> Vec<Room> {
    let graph = Graph::of(o);
    let candidates: Vec<(Vec<usize>, Vec<Edge>, f64)> = graph
        .faces()
        .into_iter()
        .filter_map(|face| {
            let ring: Vec<Vector2<f64>> = face.iter().map(|&(k, _)| graph.vertices[k]).collect();
            let area = 0.5 * shoelace(&ring);
            let held = stations.iter().any(|s| contains(&ring, &s.coords));
            (area > 0.0 && held).then(|| {
                (
                    face.iter().map(|&(k, _)| k).collect(),
                    face.iter().map(|&(_, e)| e).collect(),
                    area,
                )
            })
        })
        .collect();
    let ring_of =
        |ids: &[usize]| -> Vec<Vector2<f64>> { ids.iter().map(|&k| graph.vertices[k]).collect() };
    candidates
        .iter()
        .enumerate()
        .filter(|(i, (ids, _, _))| {
            let ring = ring_of(ids);
            !candidates.iter().enumerate().any(|(j, (other, _, _))| {
                j != *i
                    && other
                        .iter()
                        .any(|k| !ids.contains(k) && contains(&ring, &graph.vertices[*k]))
            })
        })
        .filter_map(|(_, (ids, edges, area))| {
            let ring = ring_of(ids);
            let lengths: Vec<f64> = ring
                .iter()
                .zip(ring.iter().cycle().skip(1))
                .map(|(p, q)| (q - p).norm())
                .collect();
            let perimeter: f64 = lengths.iter().sum();
            (2.0 * area / perimeter >= min_width).then(|| {
                let mut closed: Vec<[f64; 2]> = ring.iter().map(|p| [p.x, p.y]).collect();
                closed.push(closed[0]);
                Room {
                    ring: closed,
                    area: *area,
                    perimeter,
                    openings: edges.iter().filter(|&&e| e == Edge::Opening).count(),
                    unobserved: edges
                        .iter()
                        .zip(&lengths)
                        .filter(|(e, _)| **e == Edge::Unobserved)
                        .fold(0.0, |sum, (_, l)| sum + l),
                }
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall(face: usize, a: [f64; 2], b: [f64; 2]) -> Wall {
        Wall {
            face,
            start: a,
            end: b,
            alpha: 0.0,
            r: 0.0,
            sigma_alpha: 0.0,
            sigma_offset: 0.0,
            stations: vec![0],
            segments: 1,
            points: 10,
            clutter: false,
        }
    }

    #[test]
    fn rooms_close_through_doors_and_split_at_a_t_and_a_box_of_furniture_is_none() {
        // A 6 × 3 m plan split by the wall x = 4, which meets the outer walls in two Ts
        // and has a 0.9 m door; the west room's south wall has a 1 m door; a 1 × 0.5 m box
        // stands in the west room.
        let mut walls = vec![
            wall(0, [0.0, 0.0], [1.0, 0.0]),
            wall(0, [2.0, 0.0], [6.0, 0.0]),
            wall(1, [6.0, 0.0], [6.0, 3.0]),
            wall(2, [6.0, 3.0], [0.0, 3.0]),
            wall(3, [0.0, 3.0], [0.0, 0.0]),
            wall(4, [4.0, 0.0], [4.0, 1.0]),
            wall(4, [4.0, 1.9], [4.0, 3.0]),
        ];
        for (k, (a, b)) in [
            ([1.0, 1.0], [2.0, 1.0]),
            ([2.0, 1.0], [2.0, 1.5]),
            ([2.0, 1.5], [1.0, 1.5]),
            ([1.0, 1.5], [1.0, 1.0]),
        ]
        .into_iter()
        .enumerate()
        {
            walls.push(wall(5 + k, a, b));
        }
        let gap = |face, a, b| Gap {
            face,
            kind: GapKind::Opening,
            start: a,
            end: b,
            crossings: 10,
            stations: vec![0],
        };
        let o = Outcome {
            walls,
            gaps: vec![
                gap(0, [1.0, 0.0], [2.0, 0.0]),
                gap(4, [4.0, 1.0], [4.0, 1.9]),
            ],
            faces: 9,
            segments: 11,
            origin: Point2::origin(),
        };
        let stations = [Point2::new(0.5, 2.0), Point2::new(5.0, 1.0)];
        let mut found = rooms(&o, &stations, 0.5);
        found.sort_by(|a, b| a.area.total_cmp(&b.area));
        assert_eq!(found.len(), 2, "{found:?}");
        // East 2 × 3 m, west 4 × 3 m (the box inside is not cut out: it is furniture).
        assert!((found[0].area - 6.0).abs() < 1e-9, "{found:?}");
        assert!((found[0].perimeter - 10.0).abs() < 1e-9, "{found:?}");
        assert_eq!(found[0].openings, 1);
        assert!((found[1].area - 12.0).abs() < 1e-9, "{found:?}");
        assert_eq!(found[1].openings, 2);
        assert_eq!(found[1].ring.first(), found[1].ring.last());
        // Without the door's edge the wall x = 4 leaves a gap the graph does not close:
        // the two rooms are one of 18 m².
        let mut shut = o.clone();
        shut.gaps.pop();
        let open: Vec<Room> = rooms(&shut, &stations, 0.5);
        assert_eq!(open.len(), 1, "{open:?}");
        assert!((open[0].area - 18.0).abs() < 1e-9, "{open:?}");
    }
}
