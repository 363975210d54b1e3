//! Where the trolley can go (seed 001 §4 A): the free cells of the occupancy grid, less a
//! buffer of the trolley's radius around occupied and unknown cells (the trolley is a disc
//! moving in the map), and paths between them over 8-connected cells that do not cut a
//! blocked corner. Distances over the cells (Dijkstra, `pathfinding::dijkstra_all`) stand for
//! the travel to a candidate; the path to the chosen one is A* (`pathfinding::astar`).

use super::cell_centre;
use crate::model::grid::{Grid, Occupancy, Thresholds};
use nalgebra::Point2;
use pathfinding::directed::astar::astar;
use pathfinding::directed::dijkstra::dijkstra_all;

/// Step costs in thousandths of a cell: exact integers for the solvers, 1.414 diagonals.
const STRAIGHT: u64 = 1000;
const DIAGONAL: u64 = 1414;

/// Free cells at least `radius` (m) from every occupied or unknown cell and from the grid's
/// edge, row-major like the grid.
pub fn accessible(grid: &Grid, radius: f64, t: Thresholds) -> Vec<bool> {
    let (w, h) = (grid.width as i64, grid.height as i64);
    let reach = (radius / grid.resolution).ceil() as i64;
    // Cell offsets whose centres lie within the radius of this cell's centre.
    let disc: Vec<(i64, i64)> = (-reach..=reach)
        .flat_map(|dy| (-reach..=reach).map(move |dx| (dx, dy)))
        .filter(|(dx, dy)| ((dx * dx + dy * dy) as f64).sqrt() * grid.resolution <= radius)
        .collect();
    let free: Vec<bool> = (0..grid.log_odds.len())
        .map(|i| grid.classify(i, t.occupied, t.free) == Occupancy::Free)
        .collect();
    (0..grid.log_odds.len())
        .map(|i| {
            let (c, r) = ((i % grid.width) as i64, (i / grid.width) as i64);
            disc.iter().all(|(dx, dy)| {
                let (x, y) = (c + dx, r + dy);
                (0..w).contains(&x) && (0..h).contains(&y) && free[(y * w + x) as usize]
            })
        })
        .collect()
}

/// The accessible cell nearest to `p` (centre distance; lowest index on ties), if it lies
/// within `radius` plus a cell's diagonal: the trolley stands where the radius buffer
/// starts. A farther cell may lie past a wall (in the next room, beyond a corridor
/// narrower than the trolley), so a path from it would not start where the trolley is.
pub fn nearest(grid: &Grid, accessible: &[bool], p: Point2<f64>, radius: f64) -> Option<usize> {
    let reach = radius + std::f64::consts::SQRT_2 * grid.resolution;
    (0..accessible.len())
        .filter(|&i| accessible[i])
        .map(|i| ((cell_centre(grid, i) - p).norm_squared(), i))
        .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
        .filter(|(d2, _)| *d2 <= reach * reach)
        .map(|(_, i)| i)
}

/// The accessible neighbours of cell `i` with their step costs.
fn neighbours(grid: &Grid, accessible: &[bool], i: usize) -> Vec<(usize, u64)> {
    let (w, h) = (grid.width as i64, grid.height as i64);
    let (c, r) = ((i % grid.width) as i64, (i / grid.width) as i64);
    let open = |x: i64, y: i64| {
        (0..w).contains(&x) && (0..h).contains(&y) && accessible[(y * w + x) as usize]
    };
    let mut out = Vec::with_capacity(8);
    for (dx, dy) in [
        (1, 0),
        (-1, 0),
        (0, 1),
        (0, -1),
        (1, 1),
        (1, -1),
        (-1, 1),
        (-1, -1),
    ] {
        let (x, y) = (c + dx, r + dy);
        let diagonal = dx != 0 && dy != 0;
        if open(x, y) && (!diagonal || (open(c + dx, r) && open(c, r + dy))) {
            out.push((
                (y * w + x) as usize,
                if diagonal { DIAGONAL } else { STRAIGHT },
            ));
        }
    }
    out
}

/// Travel distance (m) from cell `start` to every cell over accessible cells; `None` where
/// unreachable.
pub fn travel(grid: &Grid, accessible: &[bool], start: usize) -> Vec<Option<f64>> {
    let to_m = grid.resolution / STRAIGHT as f64;
    let mut out = vec![None; accessible.len()];
    out[start] = Some(0.0);
    for (cell, (_, cost)) in dijkstra_all(&start, |&i| neighbours(grid, accessible, i)) {
        out[cell] = Some(cost as f64 * to_m);
    }
    out
}

/// The shortest path from cell `from` to cell `to` (A*, octile heuristic), as points from
/// `origin` (the trolley's position) over the cells where it turns, and its length, m.
pub fn path(
    grid: &Grid,
    accessible: &[bool],
    from: usize,
    to: usize,
    origin: Point2<f64>,
) -> Option<(Vec<Point2<f64>>, f64)> {
    let w = grid.width;
    let octile = |i: usize| {
        let dx = (i % w).abs_diff(to % w) as u64;
        let dy = (i / w).abs_diff(to / w) as u64;
        STRAIGHT * dx.max(dy) + (DIAGONAL - STRAIGHT) * dx.min(dy)
    };
    let (cells, _) = astar(
        &from,
        |&i| neighbours(grid, accessible, i),
        |&i| octile(i),
        |&i| i == to,
    )?;
    let mut points = vec![origin];
    for (k, &c) in cells.iter().enumerate() {
        // Keep the cells where the direction changes, and the last.
        let turns =
            k + 1 == cells.len() || k == 0 || step(w, cells[k - 1], c) != step(w, c, cells[k + 1]);
        if turns {
            points.push(cell_centre(grid, c));
        }
    }
    points.dedup();
    let length = points.windows(2).map(|p| (p[1] - p[0]).norm()).sum();
    Some((points, length))
}

fn step(w: usize, a: usize, b: usize) -> (i64, i64) {
    (
        (b % w) as i64 - (a % w) as i64,
        (b / w) as i64 - (a / w) as i64,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 20 × 20 grid of 0.1 m cells, all free but for `blocked`.
    fn grid(blocked: impl Fn(usize, usize) -> bool) -> Grid {
        let (w, h) = (20, 20);
        Grid {
            origin: [0.0, 0.0],
            resolution: 0.1,
            width: w,
            height: h,
            log_odds: (0..w * h)
                .map(|i| if blocked(i % w, i / w) { 3.0 } else { -3.0 })
                .collect(),
        }
    }

    #[test]
    fn cells_within_the_radius_of_an_obstacle_or_the_edge_are_not_accessible() {
        let g = grid(|c, r| c == 10 && r == 10);
        let acc = accessible(&g, 0.2, Thresholds::default());
        let at = |c: usize, r: usize| acc[r * 20 + c];
        assert!(!at(10, 10) && !at(12, 10) && !at(10, 8) && !at(11, 11));
        assert!(at(13, 10) && at(10, 13) && at(12, 12), "√8 · 0.1 > 0.2");
        assert!(!at(1, 5) && at(2, 5), "the edge counts as blocked");
        let none = accessible(&g, 0.0, Thresholds::default());
        assert!(!none[10 * 20 + 10] && none[10 * 20 + 11]);
    }

    #[test]
    fn the_path_around_a_wall_has_the_known_shortest_length() {
        // A wall at column 10 from row 0 to row 14: from (5, 5) to (15, 5) the shortest
        // path passes the wall's end over cells (9, 15), (10, 15), (11, 15) (no diagonal
        // step cuts the blocked corner): 4 diagonal and 6 straight steps to (9, 15), two
        // straight ones, and the mirror image down.
        let g = grid(|c, r| c == 10 && r <= 14);
        let acc = accessible(&g, 0.0, Thresholds::default());
        let (from, to) = (5 * 20 + 5, 5 * 20 + 15);
        let (pts, len) = path(&g, &acc, from, to, cell_centre(&g, from)).unwrap();
        let expected = (2.0 * (4.0 * 2f64.sqrt() + 6.0) + 2.0) * 0.1;
        let dist = travel(&g, &acc, from)[to].unwrap();
        assert!(
            (dist - (2.0 * (4.0 * 1.414 + 6.0) + 2.0) * 0.1).abs() < 1e-9,
            "{dist}"
        );
        assert!(
            (len - expected).abs() < 1e-9,
            "{len} vs {expected}: {pts:?}"
        );
        assert_eq!(pts.first(), Some(&cell_centre(&g, from)));
        assert_eq!(pts.last(), Some(&cell_centre(&g, to)));
        // The path never enters the wall.
        for w in pts.windows(2) {
            for k in 0..=100 {
                let p = w[0] + (w[1] - w[0]) * (k as f64 / 100.0);
                let i = g.cell_of(p.x, p.y).unwrap();
                assert!(acc[i], "{p:?}");
            }
        }
        assert!(
            travel(&g, &acc, from)[10 * 20 + 10].is_none(),
            "inside the wall"
        );
    }

    #[test]
    fn the_start_does_not_snap_past_a_wall_into_another_room() {
        // Columns 0–3 are a corridor 0.4 m wide, too narrow for a trolley of radius 0.3 m;
        // column 4 is a wall; the room beyond is accessible from column 7 on, 0.5 m from
        // the trolley in the corridor.
        let g = grid(|c, _| c == 4);
        let acc = accessible(&g, 0.3, Thresholds::default());
        let corridor = Point2::new(0.25, 1.0);
        assert!(
            (0..20 * 20).any(|i| acc[i]),
            "the room has accessible cells"
        );
        assert_eq!(nearest(&g, &acc, corridor, 0.3), None);
        // Beside the room's buffer the trolley snaps to the cell at the buffer's edge.
        let room = Point2::new(0.65, 1.05);
        let i = nearest(&g, &acc, room, 0.3).expect("within reach");
        assert!((cell_centre(&g, i) - room).norm() <= 0.3 + 0.15, "{i}");
    }
}
