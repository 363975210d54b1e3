//! Assignment estimate (seed 001 §4 D): which gaps bound one unexplored region. The square
//! cost matrix of all gaps against all (eq. 2: their distance, ∞ between gaps of the same
//! fragment, so a fragment's ends are never its own partners) is solved for the least total
//! cost by the Hungarian method (Kuhn 1955, `pathfinding::kuhn_munkres`). The partner's
//! distance D_gg indicates the size of the region a gap opens onto: how much a view of it
//! may reveal.

use nalgebra::Point2;
use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;

/// Costs are whole micrometres: the solver needs an exact (integer) ordered type.
const UNITS_PER_M: f64 = 1e6;

/// Stands for ∞: larger than any sum of real costs (a million gaps 1000 km apart), and
/// small enough that n of them do not overflow.
const FORBIDDEN: i64 = 1 << 50;

/// The least-cost assignment of `gaps` (position, fragment) among themselves: for each gap
/// its partner and their distance, m; `None` where only a forbidden pairing was left (a
/// single gap, or only its own fragment's).
pub fn assign(gaps: &[(Point2<f64>, usize)]) -> Vec<Option<(usize, f64)>> {
    let n = gaps.len();
    if n == 0 {
        return Vec::new();
    }
    let costs = Matrix::from_fn(n, n, |(i, j)| cost(&gaps[i], &gaps[j]));
    let (_, to) = kuhn_munkres_min(&costs);
    to.iter()
        .enumerate()
        .map(|(i, &j)| (costs[(i, j)] < FORBIDDEN).then(|| (j, (gaps[i].0 - gaps[j].0).norm())))
        .collect()
}

/// Eq. 2 in the solver's units.
fn cost(a: &(Point2<f64>, usize), b: &(Point2<f64>, usize)) -> i64 {
    if a.1 == b.1 {
        FORBIDDEN
    } else {
        ((a.0 - b.0).norm() * UNITS_PER_M).round() as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every permutation of 0..n.
    fn permutations(n: usize) -> Vec<Vec<usize>> {
        if n == 0 {
            return vec![Vec::new()];
        }
        let mut out = Vec::new();
        for p in permutations(n - 1) {
            for k in 0..=p.len() {
                let mut q = p.clone();
                q.insert(k, n - 1);
                out.push(q);
            }
        }
        out
    }

    #[test]
    fn the_assignment_reaches_the_brute_force_optimum() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for trial in 0..200 {
            let n: usize = rng.random_range(2..=7);
            let gaps: Vec<(Point2<f64>, usize)> = (0..n)
                .map(|_| {
                    (
                        Point2::new(rng.random_range(0.0..20.0), rng.random_range(0.0..20.0)),
                        rng.random_range(0..n.div_ceil(2) + 1),
                    )
                })
                .collect();
            let total = |to: &[usize]| -> i64 {
                to.iter()
                    .enumerate()
                    .map(|(i, &j)| cost(&gaps[i], &gaps[j]))
                    .sum()
            };
            let best = permutations(n).iter().map(|p| total(p)).min().unwrap();
            let got = assign(&gaps);
            let to: Vec<usize> = (0..n)
                .map(|i| got[i].map_or_else(|| forbidden_partner(&gaps, &got, i), |p| p.0))
                .collect();
            assert_eq!(total(&to), best, "trial {trial}: {gaps:?}");
        }
    }

    /// The column a gap without a real partner was given: the one no other gap took.
    fn forbidden_partner(
        gaps: &[(Point2<f64>, usize)],
        got: &[Option<(usize, f64)>],
        i: usize,
    ) -> usize {
        let taken: Vec<usize> = got.iter().flatten().map(|p| p.0).collect();
        let free: Vec<usize> = (0..gaps.len()).filter(|j| !taken.contains(j)).collect();
        let rank = got[..i].iter().filter(|p| p.is_none()).count();
        free[rank]
    }

    #[test]
    fn the_two_sides_of_a_hole_are_partners_and_a_fragment_never_pairs_with_itself() {
        // Fragment 0 along y = 0 from x = 0 to 2, fragment 1 from (3, 0) up to (3, 5): the
        // hole between (2, 0) and (3, 0) pairs their facing ends, the far ends each other.
        let gaps = [
            (Point2::new(0.0, 0.0), 0),
            (Point2::new(2.0, 0.0), 0),
            (Point2::new(3.0, 0.0), 1),
            (Point2::new(3.0, 5.0), 1),
        ];
        let got = assign(&gaps);
        assert_eq!(got[1].unwrap().0, 2);
        assert_eq!(got[2].unwrap().0, 1);
        assert!((got[1].unwrap().1 - 1.0).abs() < 1e-12);
        assert_eq!(got[0].unwrap().0, 3);
        assert_eq!(got[3].unwrap().0, 0);
        assert_eq!(assign(&[(Point2::origin(), 0)]), vec![None]);
    }
}
