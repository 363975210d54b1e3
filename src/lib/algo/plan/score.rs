//! The score map (seed 001 §4 B, eq. 1): every reachable accessible cell p is rated by the
//! k gaps it sees,
//!
//! S_p = Σᵢ₌₁ᵏ ( f0 − f1 · D_cp² − f2 · D_pg,i² + f3 · D_gg,i ),
//!
//! with D_cp the travel from the current position, D_pg,i the distance to gap i and D_gg,i
//! that gap's assignment distance. With f0 = 0 this is the paper's equation, in which every
//! term but the last is a penalty, so seeing one more gap usually lowers a cell's score and
//! the nearest cell that sees any gap wins: one gap per station. The reward f0 per visible
//! gap (m²) makes a view of many gaps worth the walk. D_cp is the travel over accessible
//! cells rather than the straight line, so a cell behind a wall is not rated as near.
//! Cells no gap is visible from, or closer than `station_clearance` to a station already
//! measured, are no candidates.

use super::visibility::Area;
use super::{Candidate, Gap, Params, cell_centre};
use crate::model::grid::Grid;
use nalgebra::Point2;
use rayon::prelude::*;

/// The score of every cell and the gaps each candidate sees.
#[derive(Debug, Clone)]
pub struct Map {
    /// S_p per cell, NaN where the cell is no candidate.
    pub scores: Vec<f64>,
    /// Gaps seen from each cell (empty where no candidate).
    pub seen: Vec<Vec<usize>>,
}

/// Rates every reachable cell (`travel` is `Some`) for the gaps not given up.
pub fn map(
    grid: &Grid,
    travel: &[Option<f64>],
    gaps: &[Gap],
    areas: &[Area],
    stations: &[Point2<f64>],
    params: &Params,
) -> Map {
    let clearance2 = params.station_clearance * params.station_clearance;
    let rated: Vec<(f64, Vec<usize>)> = (0..travel.len())
        .into_par_iter()
        .map(|i| {
            let Some(d_cp) = travel[i] else {
                return (f64::NAN, Vec::new());
            };
            let p = cell_centre(grid, i);
            if stations.iter().any(|s| (s - p).norm_squared() < clearance2) {
                return (f64::NAN, Vec::new());
            }
            let seen: Vec<usize> = (0..gaps.len())
                .filter(|&g| !gaps[g].given_up && areas[g].contains(&p))
                .collect();
            if seen.is_empty() {
                return (f64::NAN, seen);
            }
            let score = seen
                .iter()
                .map(|&g| {
                    let d_pg = (gaps[g].position - p).norm();
                    let d_gg = gaps[g].partner.map_or(0.0, |(_, d)| d);
                    params.f0 - params.f1 * d_cp * d_cp - params.f2 * d_pg * d_pg + params.f3 * d_gg
                })
                .sum();
            (score, seen)
        })
        .collect();
    let (scores, seen) = rated.into_iter().unzip();
    Map { scores, seen }
}

impl Map {
    /// The candidates, best first (ties by cell index, so the order is deterministic).
    pub fn ranked(&self, grid: &Grid, travel: &[Option<f64>]) -> Vec<Candidate> {
        let mut cells: Vec<usize> = (0..self.scores.len())
            .filter(|&i| !self.scores[i].is_nan())
            .collect();
        cells.sort_by(|&a, &b| self.scores[b].total_cmp(&self.scores[a]).then(a.cmp(&b)));
        cells
            .into_iter()
            .map(|i| Candidate {
                cell: i,
                position: cell_centre(grid, i),
                score: self.scores[i],
                gaps: self.seen[i].clone(),
                travel: travel[i].unwrap_or(f64::NAN),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn gap(x: f64, y: f64, dir: (f64, f64), normal: (f64, f64), fragment: usize) -> Gap {
        Gap {
            position: Point2::new(x, y),
            direction: Vector2::new(dir.0, dir.1),
            normal: Vector2::new(normal.0, normal.1),
            fragment,
            counter: 0,
            given_up: false,
            partner: Some((0, 1.0)),
        }
    }

    /// A 10 m × 10 m free grid of 0.1 m cells, everything reachable at its Euclidean
    /// distance from (5, 5).
    fn setup() -> (Grid, Vec<Option<f64>>) {
        let g = Grid {
            origin: [0.0, 0.0],
            resolution: 0.1,
            width: 100,
            height: 100,
            log_odds: vec![-3.0; 10_000],
        };
        let travel = (0..10_000)
            .map(|i| Some((cell_centre(&g, i) - Point2::new(5.0, 5.0)).norm()))
            .collect();
        (g, travel)
    }

    #[test]
    fn the_best_cell_sees_the_most_gaps() {
        let (g, travel) = setup();
        // Three gaps on the floor's south edge looking north, one on the west edge looking
        // east, each visible beyond its normal only: no cell sees all four, the best cell
        // sees the three.
        let gaps = vec![
            gap(3.0, 0.5, (1.0, 0.0), (0.0, 1.0), 0),
            gap(4.0, 0.5, (1.0, 0.0), (0.0, 1.0), 1),
            gap(5.0, 0.5, (1.0, 0.0), (0.0, 1.0), 2),
            gap(0.5, 9.0, (0.0, 1.0), (1.0, 0.0), 3),
        ];
        let p = Params {
            both_sides: false,
            ..Params::default()
        };
        let areas: Vec<Area> = gaps.iter().map(|g| Area::new(g, &[], 0.0, &p)).collect();
        let m = map(&g, &travel, &gaps, &areas, &[], &p);
        let ranked = m.ranked(&g, &travel);
        let most = ranked.iter().map(|c| c.gaps.len()).max().unwrap();
        assert_eq!(most, 3);
        assert_eq!(ranked[0].gaps, vec![0, 1, 2], "{:?}", ranked[0]);
        // Each candidate's score is eq. 1 summed over the gaps it sees.
        for c in ranked.iter().step_by(97) {
            let d_cp = travel[c.cell].unwrap();
            let expected: f64 = c
                .gaps
                .iter()
                .map(|&k| {
                    let d = (gaps[k].position - c.position).norm();
                    p.f0 - p.f1 * d_cp * d_cp - p.f2 * d * d + p.f3 * 1.0
                })
                .sum();
            assert!((c.score - expected).abs() < 1e-9);
        }
        // With the paper's f0 = 0 the nearest single-gap view wins instead.
        let paper = Params {
            f0: 0.0,
            ..p.clone()
        };
        let ranked = map(&g, &travel, &gaps, &areas, &[], &paper).ranked(&g, &travel);
        assert_eq!(ranked[0].gaps.len(), 1, "{:?}", ranked[0]);
        // A given-up gap is seen by no candidate, and cells by a station are left out.
        let mut given_up = gaps.clone();
        given_up[3].given_up = true;
        let stations = [ranked[0].position];
        let m = map(&g, &travel, &given_up, &areas, &stations, &p);
        assert!(m.seen.iter().all(|s| !s.contains(&3)));
        assert!(m.scores[ranked[0].cell].is_nan());
    }
}
