//! A face cut into its pieces by what the scans saw: hits on its line make it solid,
//! beams beyond it saw through it; the gaps between pieces are openings or unobserved.

use super::*;

/// What the scans say of a face: stretches between neighbouring beams that both hit its
/// line, and where beams went through it.
#[derive(Default)]
struct Evidence {
    /// (from, to along the line, station, hits).
    pub(super) solid: Vec<(f64, f64, u32, u32)>,
    /// Where beams crossed the line, and how well: (along the line, σ along it, station).
    pub(super) crossings: Vec<(f64, f64, u32)>,
}

/// A placed station's scan, which says where its faces are solid and where open.
pub struct Sight<'a> {
    pub station: u32,
    pub pose: &'a PoseRecord,
    pub scan: &'a Scan,
}

/// A face being read from the scans.
pub(super) struct Face {
    pub(super) line: Line,
    /// The members' extent along the line, widened by `max_gap`: where hits count.
    extent: (f64, f64),
    /// The extent widened by `max_bridge`: where crossings count, so that a corner can
    /// be closed only across a stretch no beam went through.
    reach: (f64, f64),
    /// A return within this of the line is a hit, m.
    pub(super) band: f64,
    /// A return this far beyond the line saw through it, m.
    beyond: f64,
    evidence: Evidence,
    /// The last beam of the current scan that hit the face, and where.
    last_hit: Option<(usize, f64)>,
}

impl Face {
    pub(super) fn of(segments: &[Segment], members: &[usize], params: &Params) -> Option<Face> {
        let line = Line::of(segments, members)?;
        let mut extent = (f64::INFINITY, f64::NEG_INFINITY);
        let mut scatter: Vec<f64> = Vec::new();
        for &m in members {
            let s = &segments[m];
            for p in [&s.start, &s.end] {
                let u = along(line.alpha, p);
                extent = (extent.0.min(u), extent.1.max(u));
            }
            scatter.push(s.point_sigma);
        }
        scatter.sort_by(f64::total_cmp);
        let band = params.on_wall.max(3.0 * scatter[scatter.len() / 2]);
        Some(Face {
            line,
            extent: (extent.0 - params.max_gap, extent.1 + params.max_gap),
            reach: (extent.0 - params.max_bridge, extent.1 + params.max_bridge),
            band,
            beyond: params.see_through.max(2.0 * band),
            evidence: Evidence::default(),
            last_hit: None,
        })
    }

    pub(super) fn along(&self, p: &Vector2<f64>) -> f64 {
        along(self.line.alpha, &Point2::from(*p))
    }

    pub(super) fn within(&self, u: f64) -> bool {
        u >= self.extent.0 && u <= self.extent.1
    }
}

/// Reads one scan into the faces' evidence. A return is a hit on the one face whose line
/// it lies closest to (within that face's band): a return belongs to one surface, so a
/// spurious line leaning across a wall does not borrow the wall's hits.
pub(super) fn read_sight(faces: &mut [Face], sight: &Sight<'_>, origin: &Point2<f64>) {
    let t = sight.pose.pose();
    let from = Vector2::new(sight.pose.x - origin.x, sight.pose.y - origin.y);
    // Which side of each line the scanner stands on; a scanner on the line sees nothing
    // of it.
    let sides: Vec<Option<f64>> = faces
        .iter_mut()
        .map(|f| {
            f.last_hit = None;
            let side = f.line.normal().dot(&from) - f.line.r;
            (side.abs() >= f.band).then_some(side)
        })
        .collect();
    for i in 0..sight.scan.ranges.len() {
        if !sight.scan.is_valid(i) {
            continue;
        }
        let (s, c) = sight.scan.bearing(i).sin_cos();
        let range = f64::from(sight.scan.ranges[i]);
        let hit = (t * Point2::new(range * c, range * s)).coords - origin.coords;
        let mut best: Option<(usize, f64, f64)> = None;
        for (k, (face, side)) in faces.iter_mut().zip(&sides).enumerate() {
            let Some(side) = *side else { continue };
            let n = face.line.normal();
            let depth = n.dot(&hit) - face.line.r;
            if depth.abs() <= face.band {
                let u = face.along(&hit);
                if face.within(u) && best.is_none_or(|b| depth.abs() < b.1) {
                    best = Some((k, depth.abs(), u));
                }
            } else if depth * side < 0.0 && depth.abs() > face.beyond {
                let crossing = from + (hit - from) * (side / (side - depth));
                let u = face.along(&crossing);
                if u >= face.reach.0 && u <= face.reach.1 {
                    // The band's uncertainty normal to the line, along it at this
                    // incidence: a grazing beam says little about where it crossed.
                    let sin = n.dot(&(hit - from).normalize()).abs();
                    let sigma = face.band * (1.0 - sin * sin).sqrt() / sin.max(1e-6);
                    face.evidence
                        .crossings
                        .push((u, sigma.max(0.5 * face.band), sight.station));
                }
            }
        }
        if let Some((k, _, u)) = best {
            let face = &mut faces[k];
            let from = match face.last_hit {
                Some((j, p)) if j + 1 == i => p,
                _ => u,
            };
            face.evidence
                .solid
                .push((from.min(u), from.max(u), sight.station, 1));
            face.last_hit = Some((i, u));
        }
    }
}

/// A solid stretch of a face, along its line.
pub(super) struct Piece {
    pub(super) from: f64,
    to: f64,
    /// Stations whose hits make it, ascending.
    pub(super) stations: Vec<u32>,
    hits: u32,
}

/// The solid pieces of one face along its line, from its evidence, and its crossings
/// sorted; stations without a scan (`scanned` false) contribute their segments' extents.
pub(super) fn pieces(
    face: Face,
    segments: &[Segment],
    members: &[usize],
    scanned: &dyn Fn(u32) -> bool,
    params: &Params,
) -> (Vec<Piece>, Vec<(f64, f64, u32)>) {
    let mut evidence = face.evidence;
    for &m in members {
        let s = &segments[m];
        if !scanned(s.station) {
            let (u, v) = (
                along(face.line.alpha, &s.start),
                along(face.line.alpha, &s.end),
            );
            evidence
                .solid
                .push((u.min(v), u.max(v), s.station, s.points));
        }
    }
    let mut crossings = evidence.crossings;
    crossings.sort_by(|a, b| {
        a.0.total_cmp(&b.0)
            .then(a.1.total_cmp(&b.1))
            .then(a.2.cmp(&b.2))
    });
    // Whether a beam certainly crossed between a and b: inside by more than its σ.
    let crossed = |a: f64, b: f64| {
        let k = crossings.partition_point(|&(u, _, _)| u <= a);
        crossings[k..]
            .iter()
            .take_while(|&&(u, _, _)| u < b)
            .any(|&(u, sigma, _)| u - sigma > a && u + sigma < b)
    };
    let mut solid: Vec<(f64, f64, u32, u32)> = evidence
        .solid
        .into_iter()
        .filter(|&(a, b, _, _)| !crossed(a, b))
        .collect();
    solid.sort_by(|a, b| {
        a.0.total_cmp(&b.0)
            .then(a.1.total_cmp(&b.1))
            .then(a.2.cmp(&b.2))
    });
    let mut out: Vec<Piece> = Vec::new();
    for (a, b, station, hits) in solid {
        match out.last_mut() {
            Some(last) if a - last.to <= params.max_gap && !crossed(last.to, a) => {
                last.to = last.to.max(b);
                if !last.stations.contains(&station) {
                    last.stations.push(station);
                }
                last.hits += hits;
            }
            _ => out.push(Piece {
                from: a,
                to: b,
                stations: vec![station],
                hits,
            }),
        }
    }
    // A lone hit is no stretch.
    out.retain(|p| p.to > p.from);
    for p in &mut out {
        p.stations.sort_unstable();
    }
    (out, crossings)
}

/// One face cut into its walls.
pub(super) struct Cut {
    pub(super) walls: Vec<Wall>,
    pub(super) gaps: Vec<Gap>,
    pub(super) line: Line,
    /// Where beams crossed its line, sorted: (along it, σ along it, station).
    pub(super) crossings: Vec<(f64, f64, u32)>,
    /// Its hit band, m.
    pub(super) band: f64,
}

/// The walls of one face: its pieces, and the openings and unobserved stretches between
/// neighbouring pieces that are not clutter.
pub(super) fn face_walls(
    face: Face,
    segments: &[Segment],
    members: &[usize],
    index: usize,
    scanned: &dyn Fn(u32) -> bool,
    origin: &Point2<f64>,
    params: &Params,
) -> Cut {
    let (line, band) = (face.line.clone(), face.band);
    let (found, crossings) = pieces(face, segments, members, scanned, params);
    let point = |u: f64| {
        let p = origin.coords + line.at(u);
        [p.x, p.y]
    };
    let (alpha, r) = {
        let (s, c) = line.alpha.sin_cos();
        let r0 = line.r + origin.x * c + origin.y * s;
        if r0 < 0.0 {
            (wrap_angle(line.alpha + std::f64::consts::PI), -r0)
        } else {
            (wrap_angle(line.alpha), r0)
        }
    };
    // A piece that no segment of the face overlaps is left out: the line is known only
    // where its segments are, and beyond them it borrows the hits of whatever surface it
    // leans across.
    let placed: Vec<((f64, f64), Wall)> = found
        .iter()
        .filter_map(|p| {
            let sigma_offset = line.sigma_at(0.5 * (p.from + p.to));
            let overlapping = members
                .iter()
                .filter(|&&m| {
                    let s = &segments[m];
                    let (u, v) = (along(line.alpha, &s.start), along(line.alpha, &s.end));
                    u.max(v) >= p.from && u.min(v) <= p.to
                })
                .count();
            let wall = Wall {
                face: index,
                start: point(p.from),
                end: point(p.to),
                alpha,
                r,
                sigma_alpha: line.covariance[(0, 0)].max(0.0).sqrt(),
                sigma_offset,
                stations: p.stations.clone(),
                segments: overlapping,
                points: p.hits,
                clutter: p.to - p.from < params.min_length || sigma_offset > params.max_sigma,
            };
            (overlapping > 0).then_some(((p.from, p.to), wall))
        })
        .collect();
    // Between walls only: the gaps between fragments of clutter are nobody's doorways.
    let solid: Vec<(f64, f64)> = placed
        .iter()
        .filter(|(_, w)| !w.clutter)
        .map(|(span, _)| *span)
        .collect();
    let gaps = gaps_between(&solid, &crossings, params.max_bridge)
        .into_iter()
        .map(|(a, b, crossed, stations)| Gap {
            face: index,
            kind: if crossed > 0 {
                GapKind::Opening
            } else {
                GapKind::Unobserved
            },
            start: point(a),
            end: point(b),
            crossings: crossed,
            stations,
        })
        .collect();
    Cut {
        walls: placed.into_iter().map(|(_, w)| w).collect(),
        gaps,
        line,
        crossings,
        band,
    }
}

/// The gaps of at most `max_bridge` between neighbouring stretches along a line, each
/// with the number of crossings in it and the stations whose beams crossed.
fn gaps_between(
    solid: &[(f64, f64)],
    crossings: &[(f64, f64, u32)],
    max_bridge: f64,
) -> Vec<(f64, f64, u32, Vec<u32>)> {
    solid
        .windows(2)
        .filter(|w| w[1].0 - w[0].1 <= max_bridge)
        .map(|w| {
            let (a, b) = (w[0].1, w[1].0);
            let k = crossings.partition_point(|&(u, _, _)| u <= a);
            let inside = &crossings[k..][..crossings[k..].partition_point(|&(u, _, _)| u < b)];
            let mut stations: Vec<u32> = inside.iter().map(|c| c.2).collect();
            stations.sort_unstable();
            stations.dedup();
            (a, b, inside.len() as u32, stations)
        })
        .collect()
}

/// Whether no beam certainly crossed face `f`'s line between the points `p` and `q` (on
/// it).
pub(super) fn unseen(
    faces: &[FaceLine],
    origin: &Point2<f64>,
    f: usize,
    p: &Vector2<f64>,
    q: &Vector2<f64>,
) -> bool {
    let (line, crossings, _) = &faces[f];
    let along = |x: &Vector2<f64>| along(line.alpha, &Point2::from(x - origin.coords));
    let (a, b) = (along(p).min(along(q)), along(p).max(along(q)));
    // Certainly inside, by more than its σ, as for a stretch of wall.
    !crossings
        .iter()
        .any(|&(u, sigma, _)| u - sigma > a && u + sigma < b)
}

/// Whether another piece of wall `w`'s face lies on the stretch from `p` to `q`.
pub(super) fn beyond_own(walls: &[Wall], w: usize, p: &Vector2<f64>, q: &Vector2<f64>) -> bool {
    let (p, q) = ([p.x, p.y], [q.x, q.y]);
    walls.iter().enumerate().any(|(k, other)| {
        k != w
            && other.face == walls[w].face
            && [other.start, other.end]
                .iter()
                .any(|e| distance_to_segment(&Vector2::from(*e), &p, &q) <= MEETS)
    })
}

/// Whether a wall other than `pair` comes within `tolerance` of the stretch from `p` to
/// `q`: a stretch that runs behind another wall was hidden by it, not left unseen at a
/// corner of its own.
pub(super) fn behind_another(
    walls: &[Wall],
    pair: [usize; 2],
    p: &Vector2<f64>,
    q: &Vector2<f64>,
    tolerance: f64,
) -> bool {
    let (a, b) = ([p.x, p.y], [q.x, q.y]);
    walls.iter().enumerate().any(|(k, w)| {
        !pair.contains(&k)
            && !w.clutter
            && (segment_distance(&a, &b, &w.start, &w.end) <= tolerance)
    })
}

/// The distance between two segments (0 where they cross).
fn segment_distance(a: &[f64; 2], b: &[f64; 2], c: &[f64; 2], d: &[f64; 2]) -> f64 {
    let (pa, pb, pc, pd) = (
        Vector2::from(*a),
        Vector2::from(*b),
        Vector2::from(*c),
        Vector2::from(*d),
    );
    let cross = |o: Vector2<f64>, u: Vector2<f64>, v: Vector2<f64>| {
        (u - o).x * (v - o).y - (u - o).y * (v - o).x
    };
    let crosses =
        cross(pa, pb, pc) * cross(pa, pb, pd) < 0.0 && cross(pc, pd, pa) * cross(pc, pd, pb) < 0.0;
    if crosses {
        return 0.0;
    }
    [
        distance_to_segment(&pa, c, d),
        distance_to_segment(&pb, c, d),
        distance_to_segment(&pc, a, b),
        distance_to_segment(&pd, a, b),
    ]
    .into_iter()
    .fold(f64::INFINITY, f64::min)
}
