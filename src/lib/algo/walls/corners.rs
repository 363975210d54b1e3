//! Corners met: walls of different faces snapped where their lines cross within the gap
//! nothing saw through, and corners no scan saw drawn as unobserved stretches.

use super::*;

/// A face's line, its crossings (along it, σ, station) and its hit band, m.
pub(super) type FaceLine = (Line, Vec<(f64, f64, u32)>, f64);

/// The smallest angle between two faces that meet at a corner; flatter meetings are left
/// alone, where a few millimetres across would move the corner by decimetres along.
const CORNER_ANGLE: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// Meets the walls at their corners: where the lines of two walls of different faces
/// cross within `max_gap` of an end of each, both ends move to the crossing (an L); where
/// it is that near an end of one and inside the other, that end moves onto the other (a
/// T). The last hits of two faces stop short of their corner by the band and the beams'
/// spacing there; as along a wall, a stretch a beam went through is not closed. Each end
/// moves once, to its nearest crossing.
pub(super) fn snap_corners(
    walls: &mut [Wall],
    faces: &[FaceLine],
    origin: &Point2<f64>,
    params: &Params,
) {
    let tolerance = params.max_gap;
    // (distance moved, wall, end, the crossing)
    let mut moves: Vec<(f64, usize, usize, [f64; 2])> = Vec::new();
    let ends = |w: &Wall| [Vector2::from(w.start), Vector2::from(w.end)];
    for i in 0..walls.len() {
        for j in 0..walls.len() {
            let (a, b) = (&walls[i], &walls[j]);
            if i == j || a.face == b.face || a.clutter || b.clutter {
                continue;
            }
            let (da, db) = (
                (Vector2::from(a.end) - Vector2::from(a.start)).normalize(),
                (Vector2::from(b.end) - Vector2::from(b.start)).normalize(),
            );
            let sin = da.x * db.y - da.y * db.x;
            if sin.abs() < CORNER_ANGLE.sin() {
                continue;
            }
            // a.start + s·da = b.start + t·db
            let w = Vector2::from(b.start) - Vector2::from(a.start);
            let s = (w.x * db.y - w.y * db.x) / sin;
            let crossing = Vector2::from(a.start) + da * s;
            let length = a.length();
            let near_end = |e: &Vector2<f64>| (crossing - e).norm();
            let [a0, a1] = ends(a);
            let a_end = [near_end(&a0), near_end(&a1)];
            let inside_a = s > tolerance && s < length - tolerance;
            // Wall j's ends that the crossing is near, when wall i either ends there too
            // or runs through it.
            for (k, e) in ends(b).iter().enumerate() {
                let d = near_end(e);
                if d > tolerance || !unseen(faces, origin, b.face, e, &crossing) {
                    continue;
                }
                let a_near = a_end.iter().any(|&x| x <= tolerance);
                if a_near || inside_a {
                    moves.push((d, j, k, [crossing.x, crossing.y]));
                }
            }
        }
    }
    moves.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut moved = std::collections::HashSet::new();
    for (_, w, end, to) in moves {
        if moved.insert((w, end)) {
            if end == 0 {
                walls[w].start = to;
            } else {
                walls[w].end = to;
            }
        }
    }
}

/// How near two points are to be one: a wall's end on another wall, a vertex of the
/// plan's graph, m.
pub(super) const MEETS: f64 = 1e-3;

/// Whether a wall's end meets another wall: another's end, or a point on another, within
/// [`MEETS`].
fn is_met(walls: &[Wall], own: usize, end: [f64; 2]) -> bool {
    let e = Vector2::from(end);
    walls
        .iter()
        .enumerate()
        .any(|(k, w)| k != own && !w.clutter && distance_to_segment(&e, &w.start, &w.end) <= MEETS)
}

pub(super) fn distance_to_segment(p: &Vector2<f64>, a: &[f64; 2], b: &[f64; 2]) -> f64 {
    let (a, b) = (Vector2::from(*a), Vector2::from(*b));
    let d = b - a;
    let t = ((p - a).dot(&d) / d.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (a + d * t - p).norm()
}

/// The corners no scan saw: two walls of different faces whose free ends stop short of the
/// crossing of their lines, by more than `max_gap` (else they were snapped) and at most
/// `max_bridge`, with no beam through either stretch, no other piece of their faces on
/// it and no other wall within `max_gap` of it, are drawn to it as unobserved stretches.
/// A wall end beside a doorway is not extended: the doorway's beams cross it.
pub(super) fn unseen_corners(
    walls: &[Wall],
    lines: &[FaceLine],
    origin: &Point2<f64>,
    params: &Params,
) -> Vec<Gap> {
    let free: Vec<[bool; 2]> = walls
        .iter()
        .enumerate()
        .map(|(k, w)| [!is_met(walls, k, w.start), !is_met(walls, k, w.end)])
        .collect();
    // (the two stretches' length, wall, end, wall, end, the corner)
    let mut corners: Vec<(f64, usize, usize, usize, usize, Vector2<f64>)> = Vec::new();
    for i in 0..walls.len() {
        for j in i + 1..walls.len() {
            let (a, b) = (&walls[i], &walls[j]);
            if a.face == b.face || a.clutter || b.clutter {
                continue;
            }
            let (pa, pb) = (Vector2::from(a.start), Vector2::from(b.start));
            let (da, db) = (Vector2::from(a.end) - pa, Vector2::from(b.end) - pb);
            let sin = (da.x * db.y - da.y * db.x) / (da.norm() * db.norm());
            if sin.abs() < CORNER_ANGLE.sin() {
                continue;
            }
            let w = pb - pa;
            let s = (w.x * db.y - w.y * db.x) / (da.x * db.y - da.y * db.x);
            let t = (w.x * da.y - w.y * da.x) / (da.x * db.y - da.y * db.x);
            // Beyond an end of each, not inside either.
            if (0.0..=1.0).contains(&s) || (0.0..=1.0).contains(&t) {
                continue;
            }
            let corner = pa + da * s;
            let (ea, eb) = (usize::from(s > 1.0), usize::from(t > 1.0));
            if !free[i][ea] || !free[j][eb] {
                continue;
            }
            let end_a = if ea == 0 { pa } else { pa + da };
            let end_b = if eb == 0 { pb } else { pb + db };
            let (la, lb) = ((corner - end_a).norm(), (corner - end_b).norm());
            if la.max(lb) > params.max_bridge
                || !unseen(lines, origin, a.face, &end_a, &corner)
                || !unseen(lines, origin, b.face, &end_b, &corner)
                || beyond_own(walls, i, &end_a, &corner)
                || beyond_own(walls, j, &end_b, &corner)
                || behind_another(walls, [i, j], &end_a, &corner, params.max_gap)
                || behind_another(walls, [i, j], &end_b, &corner, params.max_gap)
            {
                continue;
            }
            corners.push((la + lb, i, ea, j, eb, corner));
        }
    }
    corners.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.3.cmp(&y.3)));
    let mut used = std::collections::HashSet::new();
    let mut out = Vec::new();
    for (_, i, ea, j, eb, corner) in corners {
        if used.contains(&(i, ea)) || used.contains(&(j, eb)) {
            continue;
        }
        used.insert((i, ea));
        used.insert((j, eb));
        for (w, e) in [(i, ea), (j, eb)] {
            let end = if e == 0 { walls[w].start } else { walls[w].end };
            if (Vector2::from(end) - corner).norm() > 1e-9 {
                out.push(Gap {
                    face: walls[w].face,
                    kind: GapKind::Unobserved,
                    start: end,
                    end: [corner.x, corner.y],
                    crossings: 0,
                    stations: Vec::new(),
                });
            }
        }
    }
    out
}

/// Whether another face's wall ends on an unseen gap (within 1 mm, the corners met): the
/// gap is where a wall runs into this one (a T-junction of thick walls), solid, not a
/// stretch nobody saw. Furniture standing off a wall, whose end the snap left apart
/// because beams went between, leaves the wall behind it unobserved.
pub(super) fn is_junction(gap: &Gap, walls: &[Wall]) -> bool {
    walls.iter().any(|w| {
        w.face != gap.face
            && !w.clutter
            && [w.start, w.end]
                .iter()
                .any(|&e| distance_to_segment(&Vector2::from(e), &gap.start, &gap.end) <= MEETS)
    })
}
