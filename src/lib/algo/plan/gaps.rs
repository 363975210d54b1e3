//! Gaps (seed 001 §4 A): the scene is continuous wall segments L_i, of which the survey so
//! far holds fragments l_i; a fragment ends where no neighbouring point lies within d_gap,
//! and its ends are the gaps to close.
//!
//! The points are those of the stations' line segments, placed in the survey's frame and
//! cut into runs wherever two consecutive beams lie more than d_gap apart (so a wall seen
//! too sparsely leaves a gap too). A segment seen only sparsely (no dense run at all: a
//! far wall) is one sparse run whose two ends are gaps; its points never close the gap of
//! a dense run, which the sparse stretch does not continue at the model density. Runs with points within d_gap of each other, seen from
//! the same side, form one fragment (the two faces of a thin wall are two surfaces). An end of a run is a gap when no point of another run lies within d_gap ahead
//! of it, unless the grid shows free space just beyond it: then the wall itself ends there
//! (a door jamb, the edge of a cupboard) and there is nothing left to see.

use super::{Gap, Params, View};
use crate::algo::disjoint::DisjointSets;
use crate::model::grid::{Grid, Occupancy};
use nalgebra::{Point2, Vector2};
use std::collections::HashMap;

/// A run of one segment: consecutive points no farther apart than d_gap.
#[derive(Debug, Clone)]
struct Run {
    points: Vec<Point2<f64>>,
    /// Unit direction of the segment, from the run's first point towards its last.
    direction: Vector2<f64>,
    /// Unit normal of the segment, on the side its station saw it from.
    normal: Vector2<f64>,
    /// The whole segment seen below the model density (its points > d_gap apart).
    sparse: bool,
}

impl Run {
    /// Whether two runs were seen from the same side of the surface (or meet in a
    /// corner), not from the two faces of one thin wall.
    fn same_side(&self, other: &Run) -> bool {
        self.normal.dot(&other.normal) > -0.5
    }
}

/// A placed line segment, for the visibility casts.
pub type Segment = (Point2<f64>, Point2<f64>);

/// The gaps of a survey and the segments that may hide them.
#[derive(Debug, Clone)]
pub struct Found {
    pub gaps: Vec<Gap>,
    pub segments: Vec<Segment>,
    /// Fragments (connected runs).
    pub fragments: usize,
}

/// Farther than this from its own segment's line a beam is no part of it, m.
const ON_LINE: f64 = 0.05;

/// Points at each end of a run that are always tested for contact with other runs.
const END_POINTS: usize = 3;

/// Of a run's other points, every this-many-th is tested.
const UNION_STRIDE: usize = 8;

/// Runs whose directions differ by more than 30° meet in a corner (cosine).
const CORNER_COS: f64 = 0.866;

/// Two ends of one fragment closer than this and facing the same way are one gap, m.
const SAME_GAP: f64 = 0.1;

/// The runs and segments of every view.
fn runs(views: &[View<'_>], params: &Params) -> (Vec<Run>, Vec<Segment>) {
    let mut runs = Vec::new();
    let mut segments = Vec::new();
    for v in views {
        let n = v.scan.ranges.len();
        let sensor = v.position();
        let place = |i: usize| {
            let (s, c) = v.scan.bearing(i).sin_cos();
            let r = f64::from(v.scan.ranges[i]);
            v.pose * Point2::new(r * c, r * s)
        };
        for l in &v.features.lines {
            let finite = [l.start.x, l.start.y, l.end.x, l.end.y]
                .iter()
                .all(|c| c.is_finite());
            if !finite {
                continue;
            }
            let a = v.pose * Point2::new(l.start.x, l.start.y);
            let b = v.pose * Point2::new(l.end.x, l.end.y);
            segments.push((a, b));
            let Some(direction) = (b - a).try_normalize(1e-9) else {
                continue;
            };
            let mut normal = Vector2::new(-direction.y, direction.x);
            if normal.dot(&(sensor - a)) < 0.0 {
                normal = -normal;
            }
            let (first, last) = (l.first_beam as usize, l.last_beam as usize);
            if first >= n || last >= n {
                continue;
            }
            let count = if last >= first {
                last - first + 1
            } else {
                n - first + last + 1
            };
            let mut run: Vec<Point2<f64>> = Vec::new();
            let mut seen: Vec<Point2<f64>> = Vec::new();
            let dense_before = runs.len();
            let flush = |run: &mut Vec<Point2<f64>>, runs: &mut Vec<Run>| {
                if run.len() >= params.min_run_points {
                    runs.push(Run {
                        points: std::mem::take(run),
                        direction,
                        normal,
                        sparse: false,
                    });
                } else {
                    run.clear();
                }
            };
            for k in 0..count {
                let i = (first + k) % n;
                if !v.scan.is_valid(i) {
                    continue;
                }
                let p = place(i);
                if (p - a).dot(&normal).abs() > ON_LINE {
                    continue;
                }
                if run.last().is_some_and(|q| (p - q).norm() > params.d_gap) {
                    flush(&mut run, &mut runs);
                }
                run.push(p);
                seen.push(p);
            }
            flush(&mut run, &mut runs);
            if runs.len() == dense_before && !seen.is_empty() {
                runs.push(Run {
                    points: seen,
                    direction,
                    normal,
                    sparse: true,
                });
            }
        }
    }
    (runs, segments)
}

/// The points of all runs in cells of d_gap, for neighbour searches.
struct Cloud<'a> {
    runs: &'a [Run],
    cell: f64,
    cells: HashMap<(i64, i64), Vec<(usize, usize)>>,
}

impl<'a> Cloud<'a> {
    fn new(runs: &'a [Run], cell: f64) -> Self {
        let mut cells: HashMap<(i64, i64), Vec<(usize, usize)>> = HashMap::new();
        for (r, run) in runs.iter().enumerate() {
            for (k, p) in run.points.iter().enumerate() {
                cells.entry(Self::key(p, cell)).or_default().push((r, k));
            }
        }
        Cloud { runs, cell, cells }
    }

    fn key(p: &Point2<f64>, cell: f64) -> (i64, i64) {
        ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64)
    }

    /// Every point within `radius` (≤ the cell size) of `p`, as (run, point index).
    fn near(&self, p: &Point2<f64>, radius: f64) -> impl Iterator<Item = (usize, &Point2<f64>)> {
        let (cx, cy) = Self::key(p, self.cell);
        let p = *p;
        (-1..=1)
            .flat_map(move |dx| (-1..=1).map(move |dy| (cx + dx, cy + dy)))
            .filter_map(|k| self.cells.get(&k))
            .flatten()
            .map(|&(r, k)| (r, &self.runs[r].points[k]))
            .filter(move |(_, q)| (*q - p).norm_squared() <= radius * radius)
    }
}

/// Whether the grid shows free space just beyond `end` along `direction`: the wall ends.
fn wall_ends(grid: &Grid, end: &Point2<f64>, direction: &Vector2<f64>, params: &Params) -> bool {
    [1.5, 2.5].iter().all(|k| {
        let p = end + direction * (k * grid.resolution);
        grid.cell_of(p.x, p.y).is_some_and(|i| {
            grid.classify(i, params.thresholds.occupied, params.thresholds.free) == Occupancy::Free
        })
    })
}

/// The gaps of the survey so far, in a deterministic order (views, segments, runs).
pub fn find(views: &[View<'_>], grid: &Grid, params: &Params) -> Found {
    let (runs, segments) = runs(views, params);
    let cloud = Cloud::new(&runs, params.d_gap);
    let mut sets = DisjointSets::new(runs.len());
    for (r, run) in runs.iter().enumerate() {
        // Runs meet at their ends or overlap along a stretch: the ends and every
        // `UNION_STRIDE`-th point find every contact (and spare the bulk of the queries
        // where many stations saw one wall).
        let n = run.points.len();
        let queried = run
            .points
            .iter()
            .enumerate()
            .filter(|(k, _)| *k < END_POINTS || *k + END_POINTS >= n || k % UNION_STRIDE == 0);
        for (_, p) in queried {
            for (s, _) in cloud.near(p, params.d_gap) {
                if !run.same_side(&runs[s]) {
                    continue;
                }
                sets.join(r, s);
            }
        }
    }
    // Fragments numbered in the order of their first run.
    let mut fragment_of = HashMap::new();
    let fragment: Vec<usize> = (0..runs.len())
        .map(|r| {
            let root = sets.root(r);
            let next = fragment_of.len();
            *fragment_of.entry(root).or_insert(next)
        })
        .collect();
    let mut gaps: Vec<Gap> = Vec::new();
    for (r, run) in runs.iter().enumerate() {
        let ends = [
            (run.points[0], -run.direction),
            (run.points[run.points.len() - 1], run.direction),
        ];
        for (end, out) in ends {
            // A collinear run continues the fragment only ahead of the end (one that ends
            // beside it leaves the same gap); a run at an angle meets it in a corner.
            let ahead = cloud.near(&end, params.d_gap).any(|(s, q)| {
                s != r
                    && (run.sparse || !runs[s].sparse)
                    && run.same_side(&runs[s])
                    && ((q - end).dot(&out) > 0.0
                        || runs[s].direction.dot(&run.direction).abs() < CORNER_COS)
            });
            if ahead || wall_ends(grid, &end, &out, params) {
                continue;
            }
            let duplicate = gaps.iter().any(|g| {
                g.fragment == fragment[r]
                    && (g.position - end).norm() < SAME_GAP
                    && g.direction.dot(&out) > 0.5
            });
            if duplicate {
                continue;
            }
            gaps.push(Gap {
                position: end,
                direction: out,
                normal: run.normal,
                fragment: fragment[r],
                counter: 0,
                given_up: false,
                partner: None,
            });
        }
    }
    Found {
        gaps,
        segments,
        fragments: fragment_of.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::features;
    use crate::algo::simulate::laser::LaserModel;
    use crate::model::world::{Wall, World};
    use crate::model::{Features, Scan, pose2};

    /// The noise-free scan and features of `world` from `pose`.
    fn observe(world: &World, x: f64, y: f64) -> (crate::model::Pose2, Scan, Features) {
        observe_with(world, x, y, LaserModel::preset("bosch-3600").unwrap())
    }

    fn observe_with(
        world: &World,
        x: f64,
        y: f64,
        laser: LaserModel,
    ) -> (crate::model::Pose2, Scan, Features) {
        let pose = pose2(x, y, 0.0);
        let ranges: Vec<f64> = world
            .cast(&pose, &laser.layout())
            .iter()
            .map(|&r| if r <= laser.range_max { r } else { 0.0 })
            .collect();
        let scan = laser.scan(&ranges, 0);
        let f = features::extract(&scan, laser.sigma, &features::Params::default());
        (pose, scan, f)
    }

    /// The gaps of `views` with default parameters.
    fn find_default(views: &[View<'_>]) -> Found {
        let params = Params::default();
        find(
            views,
            &super::super::occupancy(views, &params).unwrap(),
            &params,
        )
    }

    /// The gaps of one noise-free station of `world` at (x, y), default parameters.
    fn gaps_seen(world: &World, x: f64, y: f64) -> Found {
        let seen = observe(world, x, y);
        let views = [View::from(&seen)];
        find_default(&views)
    }

    fn wall(a: (f64, f64), b: (f64, f64)) -> Wall {
        Wall {
            a: Point2::new(a.0, a.1),
            b: Point2::new(b.0, b.1),
        }
    }

    #[test]
    fn a_hidden_stretch_of_wall_leaves_a_gap_at_both_ends_with_the_normal_to_the_viewer() {
        // A 6 m wall along y = 0, seen from (3, 2); a screen at y = 1 between x = 2.8 and
        // 3.2 hides the wall from about x = 2.6 to 3.4.
        let world = World {
            walls: vec![wall((0.0, 0.0), (6.0, 0.0)), wall((2.8, 1.0), (3.2, 1.0))],
            ..World::default()
        };
        let found = gaps_seen(&world, 3.0, 2.0);
        let on_wall: Vec<&Gap> = found
            .gaps
            .iter()
            .filter(|g| g.position.y.abs() < 0.01 && (1.0..5.0).contains(&g.position.x))
            .collect();
        assert_eq!(on_wall.len(), 2, "{:?}", found.gaps);
        let (left, right) = if on_wall[0].position.x < on_wall[1].position.x {
            (on_wall[0], on_wall[1])
        } else {
            (on_wall[1], on_wall[0])
        };
        // The shadow's edges: rays from (3, 2) past (2.8, 1) and (3.2, 1) meet y = 0 at 2.6, 3.4.
        assert!((left.position.x - 2.6).abs() < 0.02, "{left:?}");
        assert!((right.position.x - 3.4).abs() < 0.02, "{right:?}");
        assert!((left.direction - Vector2::new(1.0, 0.0)).norm() < 1e-3);
        assert!((right.direction - Vector2::new(-1.0, 0.0)).norm() < 1e-3);
        for g in [left, right] {
            assert!((g.normal - Vector2::new(0.0, 1.0)).norm() < 1e-3, "{g:?}");
        }
        assert_ne!(left.fragment, right.fragment);
        // The wall's own ends stay gaps: nothing behind them returned a beam, so the
        // space beyond is unknown, not free.
        assert_eq!(found.gaps.len(), 4, "{:?}", found.gaps);
        // The screen's own ends are free ends (beams pass beside them): no gaps.
        assert!(
            found.gaps.iter().all(|g| g.position.y < 0.5),
            "{:?}",
            found.gaps
        );
    }

    #[test]
    fn the_other_face_of_a_thin_wall_does_not_close_a_gap() {
        // The wall y = 0 seen whole from (3, 2), and from (3, −2) past a screen at y = −1
        // that hides its south face from x ≈ 2.6 to 3.4: the north face's points there
        // do not close the south face's gaps.
        let world = World {
            walls: vec![wall((0.0, 0.0), (6.0, 0.0)), wall((2.8, -1.0), (3.2, -1.0))],
            ..World::default()
        };
        let seen: Vec<_> = [(3.0, 2.0), (3.0, -2.0)]
            .iter()
            .map(|&(x, y)| observe(&world, x, y))
            .collect();
        let views: Vec<View<'_>> = seen.iter().map(View::from).collect();
        let found = find_default(&views);
        let south: Vec<&Gap> = found
            .gaps
            .iter()
            .filter(|g| g.position.y.abs() < 0.01 && (1.0..5.0).contains(&g.position.x))
            .collect();
        assert_eq!(south.len(), 2, "{:?}", found.gaps);
        for g in south {
            assert!((g.normal - Vector2::new(0.0, -1.0)).norm() < 1e-3, "{g:?}");
        }
    }

    #[test]
    fn a_closed_room_seen_whole_has_no_gap() {
        let c = [(0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0), (0.0, 0.0)];
        let world = World {
            walls: c.windows(2).map(|w| wall(w[0], w[1])).collect(),
            ..World::default()
        };
        let found = gaps_seen(&world, 2.0, 1.5);
        assert!(found.gaps.is_empty(), "{:?}", found.gaps);
        assert_eq!(found.fragments, 1);
    }

    #[test]
    fn a_wall_seen_only_below_the_model_density_leaves_gaps_at_its_ends() {
        // At 15 m a 0.1° step spaces the beams 2.6 cm apart, beyond d_gap = 2 cm: no dense
        // run, yet the wall is data that needs a closer station.
        let world = World {
            walls: vec![wall((-3.0, 15.0), (3.0, 15.0))],
            ..World::default()
        };
        let laser = LaserModel {
            range_max: 30.0,
            ..LaserModel::preset("bosch-3600").unwrap()
        };
        let seen = observe_with(&world, 0.0, 0.0, laser);
        assert!(!seen.2.lines.is_empty(), "the far wall is a line feature");
        let views = [View::from(&seen)];
        let found = find_default(&views);
        let on_wall: Vec<&Gap> = found
            .gaps
            .iter()
            .filter(|g| (g.position.y - 15.0).abs() < 0.05)
            .collect();
        assert_eq!(on_wall.len(), 2, "{:?}", found.gaps);
        let (xs, xe) = (on_wall[0].position.x, on_wall[1].position.x);
        assert!(xs.min(xe) < -2.5 && xs.max(xe) > 2.5, "{xs} {xe}");
        for g in on_wall {
            assert!((g.normal - Vector2::new(0.0, -1.0)).norm() < 1e-3, "{g:?}");
            assert!(g.direction.x.abs() > 0.999, "{g:?}");
            assert_eq!(g.direction.x.signum(), g.position.x.signum(), "{g:?}");
        }
    }

    #[test]
    fn a_line_with_non_finite_ends_is_skipped() {
        let world = World {
            walls: vec![wall((0.0, 0.0), (6.0, 0.0))],
            ..World::default()
        };
        let mut seen = observe(&world, 3.0, 2.0);
        let clean = find_default(&[View::from(&seen)]).gaps;
        let mut bad = seen.2.lines[0].clone();
        bad.start.x = f64::NAN;
        seen.2.lines.push(bad);
        let found = find_default(&[View::from(&seen)]);
        assert_eq!(found.gaps, clean);
        assert!(
            found
                .gaps
                .iter()
                .all(|g| g.normal.iter().all(|c| c.is_finite())),
            "{:?}",
            found.gaps
        );
    }
}
