//! Which stations the network checks: its blocks (stations linked by constraints), and
//! within a block the constraints whose loss would split it (bridges). A station joined
//! to its block's datum only across a bridge hangs on that one constraint: an error in it
//! moves the station and nothing shows it. Such a station is *uncontrolled*; one that
//! stays joined to the datum whatever single constraint is removed is *controlled*
//! (2-edge-connected to it, Tarjan 1974).

use crate::algo::disjoint::DisjointSets;

/// How one station is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Control {
    /// Its block: 0 holds the datum, the others each their own first station.
    pub block: usize,
    /// Constraints that reach it.
    pub constraints: usize,
    /// One of its constraints lies on a closed loop.
    pub on_loop: bool,
    /// No single constraint's loss would cut it from its block's datum.
    pub controlled: bool,
}

/// The blocks of `n` stations linked by `edges` (pairs of station indices), numbered with
/// the block of `datum` first (the largest where none is given), then by size (ties: the
/// lowest station); and each block's datum: `datum` for block 0, else the lowest station
/// of each block.
pub fn blocks(
    n: usize,
    edges: &[(usize, usize)],
    datum: Option<usize>,
) -> (Vec<usize>, Vec<usize>) {
    let mut sets = DisjointSets::new(n);
    for &(a, b) in edges {
        sets.join(a, b);
    }
    let roots: Vec<usize> = (0..n).map(|s| sets.root(s)).collect();
    let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for (s, &r) in roots.iter().enumerate() {
        groups.entry(r).or_default().push(s);
    }
    let mut order: Vec<Vec<usize>> = groups.into_values().collect();
    let datum_root = datum.map(|d| roots[d]);
    order.sort_by(|a, b| {
        let da = Some(roots[a[0]]) == datum_root;
        let db = Some(roots[b[0]]) == datum_root;
        db.cmp(&da)
            .then(b.len().cmp(&a.len()))
            .then(a[0].cmp(&b[0]))
    });
    let mut block = vec![0; n];
    let mut datums = Vec::with_capacity(order.len());
    for (k, members) in order.iter().enumerate() {
        for &s in members {
            block[s] = k;
        }
        datums.push(match datum {
            Some(d) if k == 0 => d,
            _ => members[0],
        });
    }
    (block, datums)
}

/// Marks every bridge of the multigraph: an edge on no cycle. Parallel edges are two
/// constraints and so a cycle of their own. Iterative depth-first search with low-links.
fn bridges(n: usize, edges: &[(usize, usize)]) -> Vec<bool> {
    let mut adjacent: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
    for (k, &(a, b)) in edges.iter().enumerate() {
        adjacent[a].push((b, k));
        adjacent[b].push((a, k));
    }
    let mut is_bridge = vec![false; edges.len()];
    let mut order = vec![usize::MAX; n];
    let mut low = vec![0; n];
    let mut counter = 0;
    for start in 0..n {
        if order[start] != usize::MAX {
            continue;
        }
        // (station, edge it was reached by, next neighbour to visit)
        let mut stack: Vec<(usize, usize, usize)> = vec![(start, usize::MAX, 0)];
        order[start] = counter;
        low[start] = counter;
        counter += 1;
        while let Some(top) = stack.last_mut() {
            let (v, via) = (top.0, top.1);
            if let Some(&(w, k)) = adjacent[v].get(top.2) {
                top.2 += 1;
                if k == via {
                    continue;
                }
                if order[w] == usize::MAX {
                    order[w] = counter;
                    low[w] = counter;
                    counter += 1;
                    stack.push((w, k, 0));
                } else {
                    low[v] = low[v].min(order[w]);
                }
            } else {
                stack.pop();
                if let Some(&(u, _, _)) = stack.last() {
                    low[u] = low[u].min(low[v]);
                    if low[v] > order[u] {
                        is_bridge[via] = true;
                    }
                }
            }
        }
    }
    is_bridge
}

/// How each of `n` stations is held by `edges`, given each station's block and the
/// blocks' datums (from [`blocks`]).
pub fn control(
    n: usize,
    edges: &[(usize, usize)],
    block: &[usize],
    datums: &[usize],
) -> Vec<Control> {
    let is_bridge = bridges(n, edges);
    let mut constraints = vec![0; n];
    let mut on_loop = vec![false; n];
    // Stations joined without bridges: the 2-edge-connected components.
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut a: usize) -> usize {
        while parent[a] != a {
            parent[a] = parent[parent[a]];
            a = parent[a];
        }
        a
    }
    for (k, &(a, b)) in edges.iter().enumerate() {
        constraints[a] += 1;
        constraints[b] += 1;
        if !is_bridge[k] {
            on_loop[a] = true;
            on_loop[b] = true;
            let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
            if ra != rb {
                parent[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    (0..n)
        .map(|s| {
            let d = datums[block[s]];
            Control {
                block: block[s],
                constraints: constraints[s],
                on_loop: on_loop[s],
                controlled: s != d && root(&mut parent, s) == root(&mut parent, d),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_loop_is_controlled_a_spur_and_a_second_block_are_not() {
        // 0-1-2-0 a loop, 2-3 a spur, 3-4 twice (two constraints), 5-6 a block of its own,
        // 7 alone.
        let edges = [(0, 1), (1, 2), (2, 0), (2, 3), (3, 4), (3, 4), (5, 6)];
        let (block, datums) = blocks(8, &edges, Some(0));
        assert_eq!(block, vec![0, 0, 0, 0, 0, 1, 1, 2]);
        assert_eq!(datums, vec![0, 5, 7]);
        let c = control(8, &edges, &block, &datums);
        let controlled: Vec<bool> = c.iter().map(|c| c.controlled).collect();
        assert_eq!(
            controlled,
            vec![false, true, true, false, false, false, false, false]
        );
        let on_loop: Vec<bool> = c.iter().map(|c| c.on_loop).collect();
        assert_eq!(
            on_loop,
            vec![true, true, true, true, true, false, false, false]
        );
        assert_eq!(c[3].constraints, 3);
        assert_eq!(c[7].constraints, 0);
    }

    #[test]
    fn the_datum_block_comes_first_then_by_size() {
        let edges = [(1, 2), (2, 3), (4, 5)];
        let (block, datums) = blocks(6, &edges, Some(4));
        assert_eq!(block, vec![2, 1, 1, 1, 0, 0]);
        assert_eq!(datums, vec![4, 1, 0]);
        // Without a datum, the largest block holds it at its lowest station.
        let (block, datums) = blocks(6, &edges, None);
        assert_eq!(block, vec![2, 0, 0, 0, 1, 1]);
        assert_eq!(datums, vec![1, 4, 0]);
    }

    #[test]
    fn bridges_match_brute_force_on_random_graphs() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for _ in 0..200 {
            let n = rng.random_range(2..12);
            let m = rng.random_range(0..20);
            let edges: Vec<(usize, usize)> = (0..m)
                .map(|_| (rng.random_range(0..n), rng.random_range(0..n)))
                .filter(|(a, b)| a != b)
                .collect();
            let fast = bridges(n, &edges);
            for k in 0..edges.len() {
                // A bridge: removing it splits its two ends.
                let rest: Vec<(usize, usize)> = edges
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| *i != k)
                    .map(|(_, e)| *e)
                    .collect();
                let (block, _) = blocks(n, &rest, Some(0));
                let split = block[edges[k].0] != block[edges[k].1];
                assert_eq!(fast[k], split, "{edges:?} edge {k}");
            }
        }
    }
}
