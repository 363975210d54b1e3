//! Disjoint sets (union–find): which items a set of links joins. The blocks of a
//! network, the fragments of a wall, the islands of matched stations.

/// Sets of the items `0..n`, each named by its smallest member.
#[derive(Debug, Clone)]
pub struct DisjointSets {
    parent: Vec<usize>,
}

impl DisjointSets {
    /// Every item a set of its own.
    pub fn new(n: usize) -> Self {
        DisjointSets {
            parent: (0..n).collect(),
        }
    }

    /// The set of `a` (its smallest member), halving the path there on the way.
    pub fn root(&mut self, mut a: usize) -> usize {
        while self.parent[a] != a {
            self.parent[a] = self.parent[self.parent[a]];
            a = self.parent[a];
        }
        a
    }

    /// The set of `a`, where the sets are only read.
    pub fn root_of(&self, mut a: usize) -> usize {
        while self.parent[a] != a {
            a = self.parent[a];
        }
        a
    }

    /// Joins the sets of `a` and `b`.
    pub fn join(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.root(a), self.root(b));
        if ra != rb {
            self.parent[ra.max(rb)] = ra.min(rb);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_set_is_named_by_its_smallest_member_however_it_was_joined() {
        let mut sets = DisjointSets::new(7);
        for (a, b) in [(5, 6), (3, 6), (4, 1), (6, 4), (2, 0)] {
            sets.join(a, b);
        }
        let read: Vec<usize> = (0..7).map(|s| sets.root_of(s)).collect();
        let halved: Vec<usize> = (0..7).map(|s| sets.root(s)).collect();
        assert_eq!(read, vec![0, 1, 0, 1, 1, 1, 1]);
        assert_eq!(halved, read);
    }
}
