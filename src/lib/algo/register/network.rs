//! From pairwise hypotheses to a consistent network: which registrations to believe.
//!
//! Every registered pair gives one hypothesis of the relative pose of its stations (two
//! where the scans alone cannot tell two poses apart: a symmetric room, a corridor), and
//! odometry gives one for each move. Some are wrong, and a wrong one can be confident.
//! None of them is judged alone: a hypothesis is believed when the other stations agree
//! with it.
//!
//! The network is grown station by station, the way a surveyor checks a traverse by its
//! closures. It starts from the hypothesis that closes the most triangles with others
//! (stations a, b, c with T_ab·T_bc ≈ T_ac within their covariances). Then, repeatedly, of
//! the stations not yet placed, the one whose hypotheses to placed stations agree best is
//! placed: each hypothesis predicts its pose; predictions that agree (χ²₃ of their
//! difference within the gate) support each other; the largest agreeing set, counted in
//! distinct placed partners, places the station and is accepted, and every other
//! hypothesis between it and the placed stations is rejected with its misclosure as the
//! evidence. A station that two disjoint agreeing sets would place differently is
//! ambiguous and waits while other stations can be placed. A station with a single
//! hypothesis to the network is placed by it only when that pair is unambiguous, and is
//! marked as held by one constraint. What cannot be placed starts a block of its own.
//!
//! This is a consensus method on cycles (as Zach, Klopschitz and Pollefeys 2010, and
//! Enqvist, Kahl and Olsson 2011, prune pairwise relations by the loops they close) rather
//! than pairwise consistency maximisation (Mangelson et al. 2018), which measures the
//! consistency of two loop closures along an odometry backbone a survey without odometry
//! does not have, or graduated non-convexity (Yang et al. 2020), which needs a solver
//! that reaches the outlier-free optimum from any start, and whose outliers here are not
//! random: the wrong poses of a symmetric room agree with each other.

use super::compose_covariance;
use crate::algo::adjust::{self, Observation, Problem};
use crate::algo::disjoint::DisjointSets;
use crate::model::{Pose2, wrap_angle, xyt};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// One hypothesis of `to`'s pose in `from`'s frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Hypothesis {
    pub from: usize,
    pub to: usize,
    pub pose: Pose2,
    /// Covariance of (x, y, θ) of `pose`, in `from`'s frame.
    pub covariance: Matrix3<f64>,
    /// Hypotheses of one pair share this: at most one of them is accepted.
    pub pair: usize,
    /// Evidence behind it (correspondences of the match): breaks ties.
    pub weight: f64,
    /// It fixes every direction well enough to place a station; a weak one (a corridor)
    /// is accepted or rejected by the placement the strong ones make.
    pub strong: bool,
    /// It comes from the scans (a match), not from a prior (odometry, GNSS): only a
    /// strong match ties two stations' surfaces to each other to the scans' precision.
    pub measured: bool,
}

/// How strictly hypotheses must agree.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GrowParams {
    /// χ²₃ bound on the disagreement of two predictions (or a triangle's misclosure).
    pub gate: f64,
    /// Added to every hypothesis' covariance: σ of (x, y) in m and of θ in rad. Matches are
    /// surer of themselves than their model errors (edges, mixed pixels) allow.
    pub floor_m: f64,
    pub floor_rad: f64,
    /// Networks grown from this many seeds (at distinct stations), the best kept.
    pub seeds: usize,
}

impl Default for GrowParams {
    fn default() -> Self {
        GrowParams {
            gate: 16.27,
            floor_m: 0.005,
            floor_rad: 0.05f64.to_radians(),
            seeds: 8,
        }
    }
}

impl GrowParams {
    fn floor(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(
            self.floor_m.powi(2),
            self.floor_m.powi(2),
            self.floor_rad.powi(2),
        ))
    }
}

/// What became of a hypothesis.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    Accepted,
    /// Contradicted by the network: why, with the numbers.
    Rejected(String),
    /// Never decided: it links stations no block joined.
    Unused(String),
}

/// A station's place in the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// Its block (0: the largest).
    pub block: usize,
    /// Its pose in the block's frame (the block's first placed station at the origin).
    pub pose: Pose2,
    /// Hypotheses to the network that placed it (0 for a block's first station).
    pub support: usize,
    /// Two disjoint agreeing sets would place it differently; it took the larger.
    pub ambiguous: bool,
}

/// The grown network.
#[derive(Debug, Clone, PartialEq)]
pub struct Grown {
    /// Per station.
    pub placements: Vec<Placement>,
    /// Per hypothesis.
    pub verdicts: Vec<Verdict>,
    /// Number of blocks.
    pub blocks: usize,
}

/// A prediction of an unplaced station's pose from one hypothesis to a placed station.
#[derive(Debug, Clone)]
struct Prediction {
    hypothesis: usize,
    partner: usize,
    pose: Pose2,
    covariance: Matrix3<f64>,
}

/// The covariance of a pose's inverse from its own (first order).
pub fn inverse_covariance(pose: &Pose2, c: &Matrix3<f64>) -> Matrix3<f64> {
    let [x, y, t] = xyt(pose);
    let (s, co) = t.sin_cos();
    // T⁻¹ = (−Rᵀ·t, −θ): its Jacobian with respect to (x, y, θ).
    let j = Matrix3::new(
        -co,
        -s,
        s * x - co * y,
        s,
        -co,
        co * x + s * y,
        0.0,
        0.0,
        -1.0,
    );
    j * c * j.transpose()
}

/// χ² of the difference of two poses under the sum of their covariances.
pub fn disagreement(a: &Pose2, ca: &Matrix3<f64>, b: &Pose2, cb: &Matrix3<f64>) -> f64 {
    let [xa, ya, ta] = xyt(a);
    let [xb, yb, tb] = xyt(b);
    let d = Vector3::new(xa - xb, ya - yb, wrap_angle(ta - tb));
    (ca + cb)
        .try_inverse()
        .map_or(f64::INFINITY, |inv| (d.transpose() * inv * d)[0])
}

/// `h` seen from `station`'s side: `(partner, pose of partner in station's frame, cov)`.
fn seen_from(h: &Hypothesis, station: usize) -> (usize, Pose2, Matrix3<f64>) {
    if h.from == station {
        (h.to, h.pose, h.covariance)
    } else {
        (
            h.from,
            h.pose.inverse(),
            inverse_covariance(&h.pose, &h.covariance),
        )
    }
}

/// The largest set of agreeing predictions: one per partner, counted in partners, ties by
/// weight then by order. Returns (members, support, weight).
fn best_agreement(
    preds: &[Prediction],
    hyps: &[Hypothesis],
    gate: f64,
) -> (Vec<usize>, usize, f64) {
    let mut best: (Vec<usize>, usize, f64) = (Vec::new(), 0, 0.0);
    for (k, q) in preds.iter().enumerate() {
        // Agreeing with q, the strongest hypothesis of each partner.
        let mut per_partner: BTreeMap<usize, usize> = BTreeMap::new();
        for (m, r) in preds.iter().enumerate() {
            let agrees =
                m == k || disagreement(&q.pose, &q.covariance, &r.pose, &r.covariance) <= gate;
            if agrees {
                let e = per_partner.entry(r.partner).or_insert(m);
                if hyps[r.hypothesis].weight > hyps[preds[*e].hypothesis].weight {
                    *e = m;
                }
            }
        }
        let members: Vec<usize> = per_partner.values().copied().collect();
        let weight: f64 = members
            .iter()
            .map(|&m| hyps[preds[m].hypothesis].weight)
            .sum();
        let support = members.len();
        if support > best.1 || (support == best.1 && weight > best.2) {
            best = (members, support, weight);
        }
    }
    best
}

/// The pose the agreeing predictions give together (information-weighted, on the
/// tangent space of the first) and its covariance.
fn combine(preds: &[&Prediction]) -> (Pose2, Matrix3<f64>) {
    let base = preds[0].pose;
    let [bx, by, bt] = xyt(&base);
    let mut info = Matrix3::zeros();
    let mut rhs = Vector3::zeros();
    for q in preds {
        let Some(w) = q.covariance.try_inverse() else {
            continue;
        };
        let [x, y, t] = xyt(&q.pose);
        let d = Vector3::new(x - bx, y - by, wrap_angle(t - bt));
        info += w;
        rhs += w * d;
    }
    match info.try_inverse() {
        Some(cov) => {
            let d = cov * rhs;
            (
                crate::model::pose2(bx + d.x, by + d.y, wrap_angle(bt + d.z)),
                cov,
            )
        }
        None => (base, preds[0].covariance),
    }
}

/// Number of triangles each hypothesis closes within the gate.
fn triangle_support(n: usize, hyps: &[Hypothesis], p: &GrowParams) -> Vec<usize> {
    let floor = p.floor();
    let mut by_station: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, h) in hyps.iter().enumerate() {
        by_station[h.from].push(k);
        by_station[h.to].push(k);
    }
    hyps.iter()
        .map(|h| {
            let (a, b) = (h.from, h.to);
            let mut closed = std::collections::BTreeSet::new();
            for &k1 in &by_station[a] {
                let (c, t_ac, c_ac) = seen_from(&hyps[k1], a);
                if c == b || closed.contains(&c) {
                    continue;
                }
                for &k2 in &by_station[b] {
                    let (c2, t_bc, c_bc) = seen_from(&hyps[k2], b);
                    if c2 != c {
                        continue;
                    }
                    // c predicted from a directly and through b.
                    let via = h.pose * t_bc;
                    let c_via = compose_covariance(
                        &h.pose,
                        &(h.covariance + floor),
                        &t_bc,
                        &(c_bc + floor),
                    );
                    if disagreement(&t_ac, &(c_ac + floor), &via, &c_via) <= p.gate {
                        closed.insert(c);
                        break;
                    }
                }
            }
            closed.len()
        })
        .collect()
}

/// A placement is held against this many of the nearest placed stations.
const NETWORK_CHECKS: usize = 24;

/// Disjoint placements a station's predictions are sorted into, at most.
const MAX_CLUSTERS: usize = 3;

/// A placed station whose scan overlaps the new one's by this share, without conflict,
/// agrees with the placement silently.
const SILENT_OVERLAP: f64 = 0.2;

/// A placed station: its block, pose, the covariance of its placement, its support and
/// whether a rival set would have placed it elsewhere.
#[derive(Debug, Clone, Copy)]
struct Placed {
    block: usize,
    pose: Pose2,
    covariance: Matrix3<f64>,
    support: usize,
    ambiguous: bool,
}

/// A station that could be placed next, and by what.
struct Candidate {
    station: usize,
    preds: Vec<Prediction>,
    /// Disjoint sets of agreeing predictions (indices into `preds`), the largest first,
    /// each with its support and weight: where the station could stand.
    clusters: Vec<(Vec<usize>, usize, f64)>,
    support: usize,
    weight: f64,
    ambiguous: bool,
}

impl Candidate {
    /// Two agreeing hypotheses, unambiguous, before two ambiguous, before one; then by
    /// support and weight.
    fn rank(&self) -> (u8, usize, f64) {
        let class = match (self.support >= 2, self.ambiguous) {
            (true, false) => 2,
            (true, true) => 1,
            _ => 0,
        };
        (class, self.support, self.weight)
    }

    fn beats(&self, other: &Candidate) -> bool {
        let (a, b) = (self.rank(), other.rank());
        (a.0, a.1).cmp(&(b.0, b.1)).then(a.2.total_cmp(&b.2)) == std::cmp::Ordering::Greater
    }
}

/// What two stations at the given poses (one frame) make of each other's scans.
#[derive(Debug, Clone, PartialEq)]
pub enum Seen {
    /// One puts surfaces where the other saw free space: why.
    Conflict(String),
    /// The share of one's points the other measured too (the smaller both ways).
    Overlap(f64),
}

/// Checks two stations at the given poses against what each saw. The last argument gives,
/// when asked, the covariance of the second's pose in the first's frame where no chain of
/// strong matches ties the two (`None` where one does): a placement through a prior is
/// only as good as the prior, and free space refutes it only beyond that tolerance.
pub type Check<'a> =
    dyn Fn(usize, &Pose2, usize, &Pose2, &dyn Fn() -> Option<Matrix3<f64>>) -> Seen + Sync + 'a;

/// What growing needs of the hypotheses, computed once for every seed tried.
struct Growth<'a> {
    n: usize,
    hyps: &'a [Hypothesis],
    check: &'a Check<'a>,
    p: &'a GrowParams,
    floor: Matrix3<f64>,
    triangles: Vec<usize>,
    by_station: Vec<Vec<usize>>,
    /// The hypotheses of each pair.
    by_pair: BTreeMap<usize, Vec<usize>>,
    /// Per station, the prior of the move to the next one (pose, covariance), if any.
    moves: Vec<Option<(Pose2, Matrix3<f64>)>>,
}

impl Growth<'_> {
    /// The covariance of `b`'s pose in `a`'s frame along the priors of the moves between
    /// them: how well the priors alone know where one stands from the other.
    fn chain_covariance(&self, a: usize, b: usize) -> Option<Matrix3<f64>> {
        let (lo, hi) = (a.min(b), a.max(b));
        let mut pose = Pose2::identity();
        let mut cov = Matrix3::zeros();
        for step in &self.moves[lo..hi] {
            let (m, cm) = step.as_ref()?;
            cov = compose_covariance(&pose, &cov, m, cm);
            pose *= m;
        }
        Some(if a < b {
            cov
        } else {
            inverse_covariance(&pose, &cov)
        })
    }

    fn alternatives(&self, k: usize) -> usize {
        self.by_pair[&self.hyps[k].pair].len()
    }

    /// The other hypotheses of accepted `k`'s pair are out.
    fn reject_rivals(&self, k: usize, verdicts: &mut [Option<Verdict>]) {
        for &r in &self.by_pair[&self.hyps[k].pair] {
            if verdicts[r].is_none() {
                verdicts[r] = Some(Verdict::Rejected(
                    "the other pose of an ambiguous pair was accepted".into(),
                ));
            }
        }
    }

    /// Seeds by the triangles they close, unambiguous first, then by weight; the order
    /// of the index breaks ties.
    fn seed_order(&self, k: &usize) -> (usize, std::cmp::Reverse<usize>, u64) {
        (
            self.triangles[*k],
            std::cmp::Reverse(self.alternatives(*k)),
            self.hyps[*k].weight.to_bits(),
        )
    }

    /// The best placement of station `s` from its undecided hypotheses to `block`.
    fn candidate(
        &self,
        s: usize,
        block: usize,
        placed: &[Option<Placed>],
        verdicts: &[Option<Verdict>],
    ) -> Option<Candidate> {
        let hyps = self.hyps;
        let preds: Vec<Prediction> = self.by_station[s]
            .iter()
            .filter(|&&k| verdicts[k].is_none())
            .filter_map(|&k| {
                let h = &hyps[k];
                let partner = if h.from == s { h.to } else { h.from };
                let q = placed[partner].filter(|q| q.block == block)?;
                // The partner's pose ∘ s in the partner's frame.
                let (_, t, c) = seen_from(h, partner);
                Some(Prediction {
                    hypothesis: k,
                    partner,
                    pose: q.pose * t,
                    covariance: compose_covariance(&q.pose, &q.covariance, &t, &(c + self.floor)),
                })
            })
            .collect();
        if preds.is_empty() {
            return None;
        }
        // Where the station could stand: the largest agreeing set, then the largest of the
        // predictions that disagree with it, and so on.
        let mut clusters: Vec<(Vec<usize>, usize, f64)> = Vec::new();
        let mut left: Vec<usize> = (0..preds.len())
            .filter(|&m| hyps[preds[m].hypothesis].strong)
            .collect();
        if left.is_empty() {
            return None;
        }
        while !left.is_empty() && clusters.len() < MAX_CLUSTERS {
            let subset: Vec<Prediction> = left.iter().map(|&m| preds[m].clone()).collect();
            let (members, support, weight) = best_agreement(&subset, hyps, self.p.gate);
            let members: Vec<usize> = members.into_iter().map(|m| left[m]).collect();
            left.retain(|&m| {
                !members.contains(&m)
                    && members.iter().all(|&a| {
                        disagreement(
                            &preds[m].pose,
                            &preds[m].covariance,
                            &preds[a].pose,
                            &preds[a].covariance,
                        ) > self.p.gate
                    })
            });
            clusters.push((members, support, weight));
        }
        let (support, weight) = (clusters[0].1, clusters[0].2);
        let rival = clusters.get(1).map_or(0, |c| c.1);
        let ambiguous = rival >= 2 && rival + 1 >= support;
        Some(Candidate {
            station: s,
            preds,
            clusters,
            support,
            weight,
            ambiguous,
        })
    }

    /// Of a candidate's clusters, the one the placed stations agree with best: each
    /// cluster's pose is held against every member of the block, and one that puts the
    /// station where a placed station saw free space is out (its hypotheses are rejected
    /// in `verdicts`); of the rest, the most support counting the stations that saw the
    /// new one's surfaces too without a registered pair (they agree silently). A single
    /// hypothesis of a pair that has another pose places a station only when some placed
    /// station agrees silently. Returns the cluster, its pose and covariance, its support
    /// and whether another cluster did as well.
    #[allow(clippy::type_complexity)]
    fn choose(
        &self,
        c: &Candidate,
        members: &[usize],
        placed: &[Option<Placed>],
        islands: &DisjointSets,
        verdicts: &mut [Option<Verdict>],
    ) -> Option<(Vec<usize>, Pose2, Matrix3<f64>, usize, bool)> {
        let mut best: Option<(usize, Vec<usize>, Pose2, Matrix3<f64>, usize)> = None;
        let mut tied = false;
        for (cluster, support, _) in &c.clusters {
            let chosen: Vec<&Prediction> = cluster.iter().map(|&a| &c.preds[a]).collect();
            let (pose, cov) = combine(&chosen);
            let partners: Vec<usize> = chosen.iter().map(|q| q.partner).collect();
            // The islands the cluster's strong matches tie the station to.
            let tied_to: Vec<usize> = chosen
                .iter()
                .filter(|q| self.hyps[q.hypothesis].measured && self.hyps[q.hypothesis].strong)
                .map(|q| islands.root_of(q.partner))
                .collect();
            let mut silent = 0;
            let mut conflict = None;
            for m in nearest_members(members, placed, &pose) {
                let q = placed[m].expect("a member is placed");
                let tolerance = || {
                    if tied_to.contains(&islands.root_of(m)) {
                        None
                    } else {
                        self.chain_covariance(c.station, m)
                    }
                };
                match (self.check)(c.station, &pose, m, &q.pose, &tolerance) {
                    Seen::Conflict(why) => {
                        conflict = Some((m, why));
                        break;
                    }
                    Seen::Overlap(o) if o >= SILENT_OVERLAP && !partners.contains(&m) => {
                        silent += 1;
                    }
                    Seen::Overlap(_) => {}
                }
            }
            if let Some((m, why)) = conflict {
                for q in &chosen {
                    verdicts[q.hypothesis] = Some(Verdict::Rejected(format!(
                        "with the {support} agreeing constraint{} it places its station where station {m} contradicts it: {why}",
                        if *support == 1 { "" } else { "s" },
                    )));
                }
                continue;
            }
            let single_ok = *support >= 2
                || silent > 0
                || chosen.iter().all(|q| self.alternatives(q.hypothesis) == 1);
            if !single_ok {
                continue;
            }
            let score = support + silent;
            match &best {
                Some((b, ..)) if score < *b => {}
                Some((b, ..)) if score == *b => tied = true,
                _ => {
                    tied = false;
                    best = Some((score, cluster.clone(), pose, cov, *support));
                }
            }
        }
        best.map(|(_, cluster, pose, cov, support)| {
            (cluster, pose, cov, support, tied || c.ambiguous)
        })
    }

    /// The strongest undecided hypothesis between two unplaced stations: the next block's
    /// seed.
    fn next_seed(&self, verdicts: &[Option<Verdict>], placed: &[Option<Placed>]) -> Option<usize> {
        (0..self.hyps.len())
            .filter(|&k| {
                self.hyps[k].strong
                    && verdicts[k].is_none()
                    && placed[self.hyps[k].from].is_none()
                    && placed[self.hyps[k].to].is_none()
            })
            .max_by(|a, b| self.seed_order(a).cmp(&self.seed_order(b)).then(b.cmp(a)))
    }

    /// The unplaced stations an undecided hypothesis links to a member of the block.
    fn frontier(
        &self,
        members: &[usize],
        placed: &[Option<Placed>],
        verdicts: &[Option<Verdict>],
    ) -> std::collections::BTreeSet<usize> {
        members
            .iter()
            .flat_map(|&m| self.by_station[m].iter())
            .filter(|&&k| verdicts[k].is_none())
            .map(|&k| {
                if placed[self.hyps[k].from].is_some() {
                    self.hyps[k].to
                } else {
                    self.hyps[k].from
                }
            })
            .filter(|&s| placed[s].is_none())
            .collect()
    }

    /// The verdict on each undecided prediction of a station placed at (pose, covariance)
    /// by `chosen`, with `support` agreeing constraints: the chosen and the weak ones that
    /// agree are accepted (a strong match ties its two stations' islands), the others
    /// rejected with their misclosure.
    fn judge(
        &self,
        c: &Candidate,
        chosen: &[&Prediction],
        (pose, cov, support): (&Pose2, &Matrix3<f64>, usize),
        verdicts: &mut [Option<Verdict>],
        islands: &mut DisjointSets,
    ) {
        for q in &c.preds {
            let k = q.hypothesis;
            if verdicts[k].is_some() {
                continue;
            }
            let weak_agrees = !self.hyps[k].strong
                && disagreement(pose, cov, &q.pose, &q.covariance) <= self.p.gate;
            if weak_agrees || chosen.iter().any(|a| a.hypothesis == k) {
                verdicts[k] = Some(Verdict::Accepted);
                if self.hyps[k].measured && self.hyps[k].strong {
                    islands.join(c.station, q.partner);
                }
            } else {
                let [x, y, t] = xyt(&(pose.inverse() * q.pose));
                let chi2 = disagreement(pose, cov, &q.pose, &q.covariance);
                let plural = if support == 1 { "" } else { "s" };
                // The set counts one hypothesis a partner: one that agrees was
                // outweighed by another of its partner, not contradicted.
                let why = if chi2 <= self.p.gate {
                    format!(
                        "agrees with the pose {support} agreeing constraint{plural} give (misclosure {:.3} m, {:.2}°, χ² {chi2:.0} ≤ {:.1}), but another hypothesis of the same partner stands in that set",
                        x.hypot(y),
                        t.to_degrees(),
                        self.p.gate
                    )
                } else {
                    format!(
                        "misclosure {:.3} m, {:.2}° against the pose {support} agreeing constraint{plural} give (χ² {chi2:.0} > {:.1})",
                        x.hypot(y),
                        t.to_degrees(),
                        self.p.gate
                    )
                };
                verdicts[k] = Some(Verdict::Rejected(why));
            }
        }
    }

    /// Grows every block, the first from `first` (a hypothesis), the others each from the
    /// best seed left. Returns the network and its score: the hypotheses it accepts, then
    /// their weight.
    fn run(&self, first: Option<usize>) -> (Grown, (usize, f64)) {
        let (n, hyps) = (self.n, self.hyps);
        let mut verdicts: Vec<Option<Verdict>> = vec![None; hyps.len()];
        let mut placed: Vec<Option<Placed>> = vec![None; n];
        // Stations tied to each other by chains of accepted strong matches.
        let mut islands = DisjointSets::new(n);
        let mut blocks = 0;
        loop {
            let seed = first
                .filter(|_| blocks == 0)
                .or_else(|| self.next_seed(&verdicts, &placed));
            let start = match seed {
                Some(k) => hyps[k].from,
                None => match placed.iter().position(Option::is_none) {
                    Some(s) => s,
                    None => break,
                },
            };
            let block = blocks;
            blocks += 1;
            let mut members =
                self.seed_block(seed, start, block, &mut verdicts, &mut placed, &mut islands);
            self.grow_block(
                block,
                &mut members,
                &mut verdicts,
                &mut placed,
                &mut islands,
            );
            if members.len() > 1 {
                readjust(&members, hyps, &verdicts, &mut placed);
            }
        }
        let accepted: Vec<usize> = (0..hyps.len())
            .filter(|&k| verdicts[k] == Some(Verdict::Accepted))
            .collect();
        let score = (
            accepted.len(),
            accepted.iter().map(|&k| hyps[k].weight).sum(),
        );
        (finish(n, blocks, placed, verdicts), score)
    }

    /// Places a block's first station at the origin and, where the seed hypothesis's
    /// closed triangles vouch for it (or its pair has no other pose), its other station:
    /// the block's members so far.
    fn seed_block(
        &self,
        seed: Option<usize>,
        start: usize,
        block: usize,
        verdicts: &mut [Option<Verdict>],
        placed: &mut [Option<Placed>],
        islands: &mut DisjointSets,
    ) -> Vec<usize> {
        let hyps = self.hyps;
        placed[start] = Some(Placed {
            block,
            pose: Pose2::identity(),
            covariance: Matrix3::zeros(),
            support: 0,
            ambiguous: false,
        });
        let mut members = vec![start];
        // The seed's closed triangles are its evidence: it places its other station,
        // unless it closes none and its pair has another pose.
        if let Some(k) = seed.filter(|&k| self.triangles[k] > 0 || self.alternatives(k) == 1) {
            let h = &hyps[k];
            verdicts[k] = Some(Verdict::Accepted);
            self.reject_rivals(k, verdicts);
            if h.measured {
                islands.join(h.from, h.to);
            }
            placed[h.to] = Some(Placed {
                block,
                pose: h.pose,
                covariance: h.covariance + self.floor,
                support: 1,
                ambiguous: false,
            });
            members.push(h.to);
        }
        members
    }

    /// Grows a block one station at a time, the best candidate of its frontier first,
    /// until no station can join it.
    fn grow_block(
        &self,
        block: usize,
        members: &mut Vec<usize>,
        verdicts: &mut [Option<Verdict>],
        placed: &mut [Option<Placed>],
        islands: &mut DisjointSets,
    ) {
        let hyps = self.hyps;
        let mut last_adjusted = members.len();
        while let Some(c) = self.best_candidate(members, block, placed, verdicts) {
            let Some((cluster, pose, cov, support, ambiguous)) =
                self.choose(&c, members, placed, islands, verdicts)
            else {
                // Nothing placed the station: what conflicted is rejected; a single
                // hypothesis of an ambiguous pair that no placed station confirms is
                // left unused.
                for q in &c.preds {
                    if verdicts[q.hypothesis].is_none() {
                        verdicts[q.hypothesis] = Some(Verdict::Unused(
                            "one pose of an ambiguous pair that no other station confirms".into(),
                        ));
                    }
                }
                continue;
            };
            let chosen: Vec<&Prediction> = cluster.iter().map(|&a| &c.preds[a]).collect();
            self.judge(&c, &chosen, (&pose, &cov, support), verdicts, islands);
            for q in &chosen {
                self.reject_rivals(q.hypothesis, verdicts);
            }
            placed[c.station] = Some(Placed {
                block,
                pose,
                covariance: cov,
                support,
                ambiguous,
            });
            members.push(c.station);
            // Chained predictions drift: adjust the block now and then (each time it
            // has grown by a quarter), so the next predictions start from its poses.
            if members.len() >= 4 && members.len() * 4 >= last_adjusted * 5 {
                readjust(members, hyps, verdicts, placed);
                last_adjusted = members.len();
            }
        }
    }

    /// The frontier station that would join the block best, with its predictions.
    fn best_candidate(
        &self,
        members: &[usize],
        block: usize,
        placed: &[Option<Placed>],
        verdicts: &[Option<Verdict>],
    ) -> Option<Candidate> {
        let mut best: Option<Candidate> = None;
        for s in self.frontier(members, placed, verdicts) {
            if let Some(c) = self.candidate(s, block, placed, verdicts) {
                if best.as_ref().is_none_or(|b| c.beats(b)) {
                    best = Some(c);
                }
            }
        }
        best
    }
}

/// The [`NETWORK_CHECKS`] placed members nearest `pose`, nearest first (ties: the lowest
/// station): those most likely to have seen its surroundings, and a bound on the work in a
/// large survey.
fn nearest_members(members: &[usize], placed: &[Option<Placed>], pose: &Pose2) -> Vec<usize> {
    let mut near: Vec<(f64, usize)> = members
        .iter()
        .map(|&m| {
            let q = placed[m].expect("a member is placed");
            (
                (q.pose.translation.vector - pose.translation.vector).norm(),
                m,
            )
        })
        .collect();
    if near.len() > NETWORK_CHECKS {
        near.select_nth_unstable_by(NETWORK_CHECKS, |a, b| {
            a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
        });
        near.truncate(NETWORK_CHECKS);
    }
    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    near.into_iter().map(|(_, m)| m).collect()
}

/// Blocks renumbered by size, largest first (ties: the lowest station), and every
/// hypothesis given a verdict.
fn finish(
    n: usize,
    blocks: usize,
    placed: Vec<Option<Placed>>,
    verdicts: Vec<Option<Verdict>>,
) -> Grown {
    let mut sizes: Vec<(usize, usize, usize)> = (0..blocks)
        .map(|b| {
            let stations: Vec<usize> = (0..n)
                .filter(|&s| placed[s].is_some_and(|p| p.block == b))
                .collect();
            (b, stations.len(), stations[0])
        })
        .collect();
    sizes.sort_by(|a, b| b.1.cmp(&a.1).then(a.2.cmp(&b.2)));
    let mut renumber = vec![0; blocks];
    for (new, &(old, _, _)) in sizes.iter().enumerate() {
        renumber[old] = new;
    }
    let placements = placed
        .into_iter()
        .map(|p| {
            let p = p.expect("every station is placed");
            Placement {
                block: renumber[p.block],
                pose: p.pose,
                support: p.support,
                ambiguous: p.ambiguous,
            }
        })
        .collect();
    let verdicts = verdicts
        .into_iter()
        .map(|v| {
            v.unwrap_or_else(|| {
                Verdict::Unused("its stations were never placed by agreeing constraints".into())
            })
        })
        .collect();
    Grown {
        placements,
        verdicts,
        blocks,
    }
}

/// Grows the network of `n` stations from `hyps` (see the module doc), from each of the
/// `p.seeds` best seeds at distinct stations in turn, and keeps the network that accepts
/// the most hypotheses: the order a network grows in decides which of two conflicting
/// placements comes first, and the right one makes more of the rest agree.
pub fn grow(n: usize, hyps: &[Hypothesis], p: &GrowParams, check: &Check) -> Grown {
    let mut by_station: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut by_pair: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (k, h) in hyps.iter().enumerate() {
        by_station[h.from].push(k);
        by_station[h.to].push(k);
        by_pair.entry(h.pair).or_default().push(k);
    }
    let mut moves: Vec<Option<(Pose2, Matrix3<f64>)>> = vec![None; n];
    for h in hyps.iter().filter(|h| !h.measured) {
        if h.to == h.from + 1 && moves[h.from].is_none() {
            moves[h.from] = Some((h.pose, h.covariance));
        } else if h.from == h.to + 1 && moves[h.to].is_none() {
            moves[h.to] = Some((h.pose.inverse(), inverse_covariance(&h.pose, &h.covariance)));
        }
    }
    let growth = Growth {
        n,
        hyps,
        check,
        p,
        floor: p.floor(),
        triangles: triangle_support(n, hyps, p),
        by_station,
        by_pair,
        moves,
    };
    let mut order: Vec<usize> = (0..hyps.len()).filter(|&k| hyps[k].strong).collect();
    order.sort_by(|a, b| {
        growth
            .seed_order(b)
            .cmp(&growth.seed_order(a))
            .then(a.cmp(b))
    });
    let mut seeds: Vec<usize> = Vec::new();
    let mut used = std::collections::BTreeSet::new();
    for k in order {
        if seeds.len() >= p.seeds.max(1) {
            break;
        }
        if used.insert(hyps[k].from) {
            seeds.push(k);
        }
    }
    let tries: Vec<Option<usize>> = if seeds.is_empty() {
        vec![None]
    } else {
        seeds.into_iter().map(Some).collect()
    };
    tries
        .into_par_iter()
        .map(|seed| growth.run(seed))
        .reduce_with(|a, b| {
            // The first of equals, so the result does not depend on the threads.
            if b.1.0 > a.1.0 || (b.1.0 == a.1.0 && b.1.1 > a.1.1) {
                b
            } else {
                a
            }
        })
        .expect("at least one try")
        .0
}

/// Least squares over a block's accepted hypotheses, its first member held: the poses
/// later predictions start from. Covariances stay those of the placements.
fn readjust(
    members: &[usize],
    hyps: &[Hypothesis],
    verdicts: &[Option<Verdict>],
    placed: &mut [Option<Placed>],
) {
    let index: BTreeMap<usize, usize> = members.iter().enumerate().map(|(k, &s)| (s, k)).collect();
    let mut observations = Vec::new();
    for (k, h) in hyps.iter().enumerate() {
        if verdicts[k] != Some(Verdict::Accepted) {
            continue;
        }
        let (Some(&from), Some(&to)) = (index.get(&h.from), index.get(&h.to)) else {
            continue;
        };
        observations.push(Observation::Relative {
            from,
            to,
            measured: xyt(&h.pose),
            information: super::measurement_information(&h.pose, &h.covariance),
        });
    }
    let poses: Vec<[f64; 3]> = members
        .iter()
        .map(|&s| xyt(&placed[s].expect("a member is placed").pose))
        .collect();
    let mut fixed = vec![false; members.len()];
    fixed[0] = true;
    let problem = Problem {
        poses,
        fixed,
        observations,
    };
    let params = adjust::Params {
        snooping: false,
        statistics: false,
        max_iterations: 20,
        ..adjust::Params::default()
    };
    if let Ok(out) = adjust::solve(&problem, &params) {
        for (k, &s) in members.iter().enumerate() {
            if let Some(entry) = placed[s].as_mut() {
                let [x, y, t] = out.poses[k];
                entry.pose = crate::model::pose2(x, y, t);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::pose2;

    fn hyp(from: usize, to: usize, truth: &[Pose2], error: Pose2, pair: usize) -> Hypothesis {
        Hypothesis {
            from,
            to,
            pose: truth[from].inverse() * truth[to] * error,
            covariance: Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-6, 1e-8)),
            pair,
            weight: 100.0,
            strong: true,
            measured: true,
        }
    }

    fn stations(n: usize) -> Vec<Pose2> {
        (0..n)
            .map(|k| {
                let a = k as f64 * 0.7;
                pose2(
                    3.0 * a.cos() + 0.5 * k as f64,
                    3.0 * a.sin(),
                    1.3 * k as f64,
                )
            })
            .collect()
    }

    /// The placed poses agree with the truth up to the block's frame.
    fn assert_placed_like(g: &Grown, truth: &[Pose2], stations: &[usize]) {
        let s0 = stations[0];
        for &s in stations {
            let est = g.placements[s0].pose.inverse() * g.placements[s].pose;
            let tru = truth[s0].inverse() * truth[s];
            let d = est.inverse() * tru;
            assert!(d.translation.vector.norm() < 1e-3, "station {s}: {d:?}");
            assert!(d.rotation.angle().abs() < 1e-4, "station {s}");
        }
    }

    #[test]
    fn a_confident_wrong_match_in_a_loop_is_rejected_by_the_stations_that_agree() {
        let truth = stations(8);
        let mut hyps = Vec::new();
        let mut pair = 0;
        for i in 0..8 {
            for j in i + 1..(i + 4).min(8) {
                hyps.push(hyp(i, j, &truth, Pose2::identity(), pair));
                pair += 1;
            }
        }
        // 2 → 4 off by a metre and 30°, as sure of itself as the rest.
        let wrong = hyps.iter().position(|h| h.from == 2 && h.to == 4).unwrap();
        hyps[wrong].pose *= pose2(1.0, 0.2, 0.5);
        let g = grow(8, &hyps, &GrowParams::default(), &|_, _, _, _, _| {
            Seen::Overlap(0.0)
        });
        assert_eq!(g.blocks, 1);
        assert_placed_like(&g, &truth, &(0..8).collect::<Vec<_>>());
        assert!(
            matches!(g.verdicts[wrong], Verdict::Rejected(ref why) if why.contains("misclosure"))
        );
        let accepted = g
            .verdicts
            .iter()
            .filter(|v| **v == Verdict::Accepted)
            .count();
        assert_eq!(accepted, hyps.len() - 1);
    }

    #[test]
    fn an_agreeing_hypothesis_outweighed_by_its_partners_other_is_not_called_a_misclosure() {
        let truth = stations(4);
        let mut hyps = Vec::new();
        for i in 0..4 {
            for j in i + 1..4 {
                hyps.push(hyp(i, j, &truth, Pose2::identity(), hyps.len()));
            }
        }
        // An odometry-like second hypothesis of 2 → 3, 2 cm off and looser: it agrees.
        let mut odometry = hyp(2, 3, &truth, pose2(0.02, 0.0, 0.001), usize::MAX);
        odometry.covariance = Matrix3::from_diagonal(&Vector3::new(1e-3, 1e-3, 1e-4));
        odometry.weight = 0.5;
        hyps.push(odometry);
        let g = grow(4, &hyps, &GrowParams::default(), &|_, _, _, _, _| {
            Seen::Overlap(0.0)
        });
        assert_eq!(g.blocks, 1);
        let Verdict::Rejected(why) = &g.verdicts[hyps.len() - 1] else {
            panic!("{:?}", g.verdicts[hyps.len() - 1]);
        };
        assert!(why.starts_with("agrees with the pose"), "{why}");
        assert!(!why.contains(" > "), "{why}");
    }

    #[test]
    fn of_an_ambiguous_pair_the_pose_the_loop_agrees_with_is_taken() {
        let truth = stations(5);
        let mut hyps = Vec::new();
        let mut pair = 0;
        for i in 0..5 {
            for j in i + 1..5 {
                hyps.push(hyp(i, j, &truth, Pose2::identity(), pair));
                // Every pair also has a rival elsewhere, weighing more.
                let off = pose2(
                    0.5 + 0.1 * j as f64,
                    -0.3 * i as f64,
                    0.2 + 0.4 * (i + j) as f64,
                );
                let mut rival = hyp(i, j, &truth, off, pair);
                rival.weight = 200.0;
                hyps.push(rival);
                pair += 1;
            }
        }
        let g = grow(5, &hyps, &GrowParams::default(), &|_, _, _, _, _| {
            Seen::Overlap(0.0)
        });
        assert_eq!(g.blocks, 1);
        assert_placed_like(&g, &truth, &[0, 1, 2, 3, 4]);
    }

    #[test]
    fn stations_no_hypothesis_reaches_make_blocks_of_their_own() {
        let truth = stations(6);
        let hyps = vec![
            hyp(0, 1, &truth, Pose2::identity(), 0),
            hyp(1, 2, &truth, Pose2::identity(), 1),
            hyp(0, 2, &truth, Pose2::identity(), 2),
            hyp(3, 4, &truth, Pose2::identity(), 3),
        ];
        let g = grow(6, &hyps, &GrowParams::default(), &|_, _, _, _, _| {
            Seen::Overlap(0.0)
        });
        assert_eq!(g.blocks, 3);
        let blocks: Vec<usize> = g.placements.iter().map(|p| p.block).collect();
        assert_eq!(blocks, vec![0, 0, 0, 1, 1, 2]);
        assert_placed_like(&g, &truth, &[0, 1, 2]);
        assert_placed_like(&g, &truth, &[3, 4]);
        assert_eq!(g.placements[4].support, 1);
    }

    /// Stations 0–2 tied by matches, station 3 reached only by 2 → 3, and the free-space
    /// check between 3 and 2 failing at the nominal pose but passing within a tolerance;
    /// also the covariance of 2's pose in 3's frame by 2 → 3.
    fn placed_through(measured: bool) -> (Grown, Vec<Option<Matrix3<f64>>>, Matrix3<f64>) {
        let truth = stations(4);
        let mut hyps = vec![
            hyp(0, 1, &truth, Pose2::identity(), 0),
            hyp(0, 2, &truth, Pose2::identity(), 1),
            hyp(1, 2, &truth, Pose2::identity(), 2),
        ];
        let mut last = hyp(2, 3, &truth, pose2(0.03, -0.02, 0.004), 3);
        last.covariance = Matrix3::from_diagonal(&Vector3::new(4e-4, 4e-4, 1e-4));
        last.measured = measured;
        let back = inverse_covariance(&last.pose, &last.covariance);
        hyps.push(last);
        let asked = std::sync::Mutex::new(Vec::new());
        // One seed, from the triangle: a seed's own pair is not checked here (its match was).
        let params = GrowParams {
            seeds: 1,
            ..GrowParams::default()
        };
        let g = grow(4, &hyps, &params, &|a,
                                          _,
                                          b,
                                          _,
                                          tolerance: &dyn Fn() -> Option<
            Matrix3<f64>,
        >| {
            if (a, b) != (3, 2) {
                return Seen::Overlap(0.0);
            }
            let t = tolerance();
            asked.lock().unwrap().push(t);
            match t {
                Some(_) => Seen::Overlap(0.0),
                None => Seen::Conflict("sees through".into()),
            }
        });
        (g, asked.into_inner().unwrap(), back)
    }

    #[test]
    fn free_space_refutes_a_placement_through_a_prior_only_beyond_the_priors_tolerance() {
        // Through odometry: the check is given the prior's covariance, turned to 2's pose
        // in 3's frame.
        let (g, asked, back) = placed_through(false);
        assert_eq!(g.blocks, 1);
        let c = asked[0].expect("a tolerance for a placement through a prior");
        assert!((c - back).norm() < 1e-12, "{c} against {back}");
        // Through a strong match: no tolerance, and the conflict refuses it.
        let (g, asked, _) = placed_through(true);
        assert!(asked.iter().all(Option::is_none), "{asked:?}");
        assert_eq!(g.blocks, 2);
        assert_eq!(g.placements[3].block, 1);
    }

    #[test]
    fn inverse_covariance_matches_a_numerical_jacobian() {
        let t = pose2(1.2, -0.7, 0.9);
        let c = Matrix3::new(2.0, 0.3, 0.1, 0.3, 1.0, -0.2, 0.1, -0.2, 0.5);
        let f = |v: Vector3<f64>| {
            let q = pose2(v.x, v.y, v.z).inverse();
            let [x, y, th] = xyt(&q);
            Vector3::new(x, y, th)
        };
        let x0 = Vector3::new(1.2, -0.7, 0.9);
        let mut j = Matrix3::zeros();
        for k in 0..3 {
            let mut dx = Vector3::zeros();
            dx[k] = 1e-6;
            j.set_column(k, &((f(x0 + dx) - f(x0 - dx)) / 2e-6));
        }
        let expected = j * c * j.transpose();
        assert!((inverse_covariance(&t, &c) - expected).norm() < 1e-6);
    }
}
