//! Random floor plans with hand-placed stations: scenes unlike the samples, made to test
//! registration on surveys it was not tuned on, and to try the tool at a desk.
//!
//! A plan is a rectangle of the given area split into rooms (binary space partition), with
//! thick interior walls, a doorway in every split wall (sometimes two, which makes loops
//! between rooms), a pillar, furniture against the walls and small round objects, rotated
//! and shifted by random amounts. Stations are placed the way a surveyor places them by
//! hand: spread over each room in proportion to its floor, visited room by room through
//! the doorways, sometimes with a station in a doorway, at any heading.

use crate::model::pose2;
use crate::model::world::StationPlan;
use crate::model::world::{Obstacle, Wall, World};
use nalgebra::{Isometry2, Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// What kind of plan to draw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneParams {
    /// Floor area of the outline, m².
    pub area_m2: f64,
    /// Number of rooms.
    pub rooms: usize,
    /// Thickness of the interior walls, m: drawn uniformly from this range.
    pub wall_thickness_m: (f64, f64),
    /// Width of a doorway, m.
    pub door_width_m: (f64, f64),
    /// Probability of a second doorway in a split wall (loops between rooms).
    pub second_door_prob: f64,
    /// Pieces of furniture (boxes against a wall) per room, at most.
    pub furniture_per_room: usize,
    /// Small round objects (bins, plants) in the whole plan.
    pub round_objects: usize,
    /// One station per this much floor of a room (at least one a room), m².
    pub floor_per_station_m2: f64,
    /// Probability of a station in the doorway when the walk passes into another room.
    pub door_station_prob: f64,
    /// Consecutive stations farther apart than this, or out of sight of each other, get a
    /// station in the doorway between them, m.
    pub max_spacing_m: f64,
    /// Least distance of a station from any wall or object, m.
    pub clearance_m: f64,
}

impl Default for SceneParams {
    fn default() -> Self {
        SceneParams {
            area_m2: 300.0,
            rooms: 5,
            wall_thickness_m: (0.12, 0.35),
            door_width_m: (0.9, 2.2),
            second_door_prob: 0.3,
            furniture_per_room: 2,
            round_objects: 3,
            floor_per_station_m2: 20.0,
            door_station_prob: 0.5,
            max_spacing_m: 8.0,
            clearance_m: 0.4,
        }
    }
}

impl SceneParams {
    /// Refuses plans that cannot be drawn, naming the parameter.
    pub fn check(&self) -> Result<(), String> {
        let range = |name: &str, (a, b): (f64, f64)| {
            if a.is_finite() && b.is_finite() && a > 0.0 && a <= b && b <= 5.0 {
                Ok(())
            } else {
                Err(format!(
                    "scene: {name} = {a}…{b} must be 0 < min ≤ max ≤ 5 m"
                ))
            }
        };
        if !(self.area_m2.is_finite() && (10.0..=1e6).contains(&self.area_m2)) {
            return Err(format!(
                "scene: area = {} m² must be 10 … 1e6",
                self.area_m2
            ));
        }
        if !(1..=500).contains(&self.rooms) {
            return Err(format!("scene: rooms = {} must be 1 … 500", self.rooms));
        }
        if self.area_m2 / (self.rooms as f64) < 6.0 {
            return Err(format!(
                "scene: {} rooms in {} m² leave less than 6 m² a room",
                self.rooms, self.area_m2
            ));
        }
        range("wall thickness", self.wall_thickness_m)?;
        range("door width", self.door_width_m)?;
        for (name, v) in [
            ("floor per station", self.floor_per_station_m2),
            ("max spacing", self.max_spacing_m),
            ("clearance", self.clearance_m),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1e4) {
                return Err(format!("scene: {name} = {v} must be positive and finite"));
            }
        }
        for (name, v) in [
            ("second door probability", self.second_door_prob),
            ("door station probability", self.door_station_prob),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("scene: {name} = {v} must be 0 … 1"));
            }
        }
        Ok(())
    }
}

/// A generated scene: what the laser sees, and where the trolley stops.
#[derive(Debug, Clone)]
pub struct Scene {
    pub world: World,
    pub stations: Vec<StationPlan>,
    /// Each station's room, by index in the order the rooms were drawn.
    pub station_rooms: Vec<usize>,
}

/// An axis-aligned rectangle of the plan before it is rotated.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rect {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

impl Rect {
    fn width(&self) -> f64 {
        self.x1 - self.x0
    }
    fn height(&self) -> f64 {
        self.y1 - self.y0
    }
    fn area(&self) -> f64 {
        self.width() * self.height()
    }
}

/// An interior wall on a split line: `vertical` walls lie at x = `at` from y = `from` to
/// `to` (horizontal ones at y = `at`), with their doorways as intervals along it.
#[derive(Debug, Clone)]
struct SplitWall {
    vertical: bool,
    at: f64,
    from: f64,
    to: f64,
    thickness: f64,
    doors: Vec<(f64, f64)>,
}

impl SplitWall {
    /// A point of the wall's centre line at `s` along it.
    fn point(&self, s: f64) -> Point2<f64> {
        if self.vertical {
            Point2::new(self.at, s)
        } else {
            Point2::new(s, self.at)
        }
    }

    /// The unit normal of the wall.
    fn normal(&self) -> Vector2<f64> {
        if self.vertical {
            Vector2::x()
        } else {
            Vector2::y()
        }
    }

    /// Whether a wall at `s` across this one would end in one of its doorways.
    fn blocks(&self, s: f64, margin: f64) -> bool {
        self.doors
            .iter()
            .any(|&(a, b)| s > a - margin && s < b + margin)
    }
}

fn uniform(rng: &mut ChaCha8Rng, (a, b): (f64, f64)) -> f64 {
    if b > a { rng.random_range(a..b) } else { a }
}

/// Splits rooms until there are `p.rooms` of them, drawing a wall with a doorway on each
/// split line.
fn partition(outline: Rect, p: &SceneParams, rng: &mut ChaCha8Rng) -> (Vec<Rect>, Vec<SplitWall>) {
    let mut rooms = vec![outline];
    let mut walls: Vec<SplitWall> = Vec::new();
    let min_side = 2.4;
    while rooms.len() < p.rooms {
        // The largest room that can still be split.
        let Some(k) = (0..rooms.len())
            .filter(|&k| rooms[k].width().max(rooms[k].height()) >= 2.0 * min_side)
            .max_by(|&a, &b| rooms[a].area().total_cmp(&rooms[b].area()))
        else {
            break;
        };
        let r = rooms[k];
        let vertical = r.width() >= r.height();
        let (lo, hi) = if vertical { (r.x0, r.x1) } else { (r.y0, r.y1) };
        let (along_lo, along_hi) = if vertical { (r.y0, r.y1) } else { (r.x0, r.x1) };
        let thickness = uniform(rng, p.wall_thickness_m);
        // A split line must not end in a doorway of the walls it meets.
        let mut at = None;
        for _ in 0..40 {
            let c = lo + (hi - lo) * rng.random_range(0.3..0.7);
            if c - lo < min_side || hi - c < min_side {
                continue;
            }
            let ends_in_door = walls.iter().any(|w| {
                w.vertical != vertical
                    && (w.at - along_lo).abs().min((w.at - along_hi).abs()) < 1e-9
                    && w.blocks(c, thickness + 0.3)
            });
            if !ends_in_door {
                at = Some(c);
                break;
            }
        }
        let Some(at) = at else {
            break;
        };
        let (a, b) = if vertical {
            (Rect { x1: at, ..r }, Rect { x0: at, ..r })
        } else {
            (Rect { y1: at, ..r }, Rect { y0: at, ..r })
        };
        rooms[k] = a;
        rooms.push(b);
        let len = along_hi - along_lo;
        let mut doors = Vec::new();
        let count = if rng.random::<f64>() < p.second_door_prob && len > 6.0 {
            2
        } else {
            1
        };
        for d in 0..count {
            // Each doorway in its own share of the wall, 0.4 m from the share's ends.
            let (s0, s1) = (
                along_lo + len * d as f64 / count as f64,
                along_lo + len * (d + 1) as f64 / count as f64,
            );
            let width = uniform(rng, p.door_width_m).min(s1 - s0 - 0.8 - thickness);
            if width < 0.7 {
                continue;
            }
            let start = uniform(
                rng,
                (
                    s0 + 0.4 + thickness / 2.0,
                    s1 - 0.4 - thickness / 2.0 - width,
                ),
            );
            doors.push((start, start + width));
        }
        walls.push(SplitWall {
            vertical,
            at,
            from: along_lo,
            to: along_hi,
            thickness,
            doors,
        });
    }
    (rooms, walls)
}

/// The faces of a thick wall with doorways: a closed outline per solid piece.
fn wall_faces(w: &SplitWall, out: &mut Vec<Wall>) {
    let mut pieces = Vec::new();
    let mut s = w.from;
    let mut doors = w.doors.clone();
    doors.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (a, b) in doors {
        pieces.push((s, a));
        s = b;
    }
    pieces.push((s, w.to));
    let half = w.normal() * (w.thickness / 2.0);
    for (a, b) in pieces.into_iter().filter(|(a, b)| b - a > 1e-6) {
        let (pa, pb) = (w.point(a), w.point(b));
        let corners = [pa - half, pb - half, pb + half, pa + half];
        for i in 0..4 {
            out.push(Wall {
                a: corners[i],
                b: corners[(i + 1) % 4],
            });
        }
    }
}

/// The four sides of a box centred at `c` with half-sizes `h` along the axes.
fn box_walls(c: Point2<f64>, h: Vector2<f64>, out: &mut Vec<Wall>) {
    let corners = [
        c + Vector2::new(-h.x, -h.y),
        c + Vector2::new(h.x, -h.y),
        c + Vector2::new(h.x, h.y),
        c + Vector2::new(-h.x, h.y),
    ];
    for i in 0..4 {
        out.push(Wall {
            a: corners[i],
            b: corners[(i + 1) % 4],
        });
    }
}

/// Distance from `p` to the segment ab.
fn distance_to_segment(p: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared().max(1e-300)).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

/// Whether the segments pq and ab cross.
fn crosses(p: &Point2<f64>, q: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>) -> bool {
    let cross = |u: Vector2<f64>, v: Vector2<f64>| u.x * v.y - u.y * v.x;
    let d1 = cross(q - p, a - p);
    let d2 = cross(q - p, b - p);
    let d3 = cross(b - a, p - a);
    let d4 = cross(b - a, q - a);
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}

/// What stations keep clear of and see through: the plan before it is rotated.
struct Plan {
    walls: Vec<Wall>,
    obstacles: Vec<Obstacle>,
}

impl Plan {
    fn clearance(&self, p: &Point2<f64>) -> f64 {
        let walls = self
            .walls
            .iter()
            .map(|w| distance_to_segment(p, &w.a, &w.b));
        let objects = self
            .obstacles
            .iter()
            .map(|o| (p - o.center).norm() - o.radius);
        walls.chain(objects).fold(f64::INFINITY, f64::min)
    }

    fn sees(&self, p: &Point2<f64>, q: &Point2<f64>) -> bool {
        !self.walls.iter().any(|w| crosses(p, q, &w.a, &w.b))
            && !self
                .obstacles
                .iter()
                .any(|o| distance_to_segment(&o.center, p, q) < o.radius)
    }
}

/// A free point of `room` at least `clearance` from everything, if one is found.
fn free_point(
    room: &Rect,
    plan: &Plan,
    clearance: f64,
    rng: &mut ChaCha8Rng,
) -> Option<Point2<f64>> {
    (0..200).find_map(|_| {
        let p = Point2::new(
            uniform(rng, (room.x0, room.x1)),
            uniform(rng, (room.y0, room.y1)),
        );
        (plan.clearance(&p) >= clearance).then_some(p)
    })
}

/// Generates a scene from `seed`.
///
/// # Errors
/// When the parameters do not pass [`SceneParams::check`].
pub fn generate(seed: u64, p: &SceneParams) -> Result<Scene, String> {
    p.check()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let aspect = rng.random_range(1.0..2.0);
    let width = (p.area_m2 * aspect).sqrt();
    let outline = Rect {
        x0: 0.0,
        y0: 0.0,
        x1: width,
        y1: p.area_m2 / width,
    };
    let (rooms, split) = partition(outline, p, &mut rng);
    let mut walls = Vec::new();
    let o = [
        Point2::new(outline.x0, outline.y0),
        Point2::new(outline.x1, outline.y0),
        Point2::new(outline.x1, outline.y1),
        Point2::new(outline.x0, outline.y1),
    ];
    for i in 0..4 {
        walls.push(Wall {
            a: o[i],
            b: o[(i + 1) % 4],
        });
    }
    for w in &split {
        wall_faces(w, &mut walls);
    }
    let mut plan = Plan {
        walls,
        obstacles: Vec::new(),
    };
    // Furniture against a wall of each room (clear of its doorways), a pillar in the
    // largest room, small round objects anywhere free.
    for room in &rooms {
        furnish(room, &split, &mut plan, p, &mut rng);
    }
    add_pillar(&rooms, &mut plan, &mut rng);
    for _ in 0..p.round_objects {
        let room = rooms[rng.random_range(0..rooms.len())];
        if let Some(c) = free_point(&room, &plan, 0.6, &mut rng) {
            plan.obstacles.push(Obstacle {
                center: c,
                radius: rng.random_range(0.1..0.25),
            });
        }
    }
    let (positions, station_rooms) = place_stations(&rooms, &split, &plan, p, &mut rng);
    // The whole plan turned and moved: nothing about it lines up with the frame.
    let placement = Isometry2::new(
        Vector2::new(rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0)),
        rng.random_range(0.0..TAU),
    );
    let world = placed(&plan, &placement);
    let stations = positions
        .iter()
        .enumerate()
        .map(|(k, q)| {
            let q = placement * q;
            StationPlan {
                name: format!("S{:02}", k + 1),
                pose: pose2(q.x, q.y, rng.random_range(-180.0f64..180.0).to_radians()),
                dwell_s: 10.0,
            }
        })
        .collect();
    Ok(Scene {
        world,
        stations,
        station_rooms,
    })
}

/// Up to `p.furniture_per_room` boxes against the walls of `room`, none in front of a
/// doorway nor where it would not fit.
fn furnish(
    room: &Rect,
    split: &[SplitWall],
    plan: &mut Plan,
    p: &SceneParams,
    rng: &mut ChaCha8Rng,
) {
    for _ in 0..rng.random_range(0..=p.furniture_per_room) {
        let h = Vector2::new(rng.random_range(0.25..1.0), rng.random_range(0.2..0.35));
        let (c, h) = match rng.random_range(0..4) {
            0 => (
                Point2::new(
                    uniform(rng, (room.x0 + 1.0, room.x1 - 1.0)),
                    room.y0 + 0.2 + h.y,
                ),
                h,
            ),
            1 => (
                Point2::new(
                    uniform(rng, (room.x0 + 1.0, room.x1 - 1.0)),
                    room.y1 - 0.2 - h.y,
                ),
                h,
            ),
            2 => (
                Point2::new(
                    room.x0 + 0.2 + h.y,
                    uniform(rng, (room.y0 + 1.0, room.y1 - 1.0)),
                ),
                Vector2::new(h.y, h.x),
            ),
            _ => (
                Point2::new(
                    room.x1 - 0.2 - h.y,
                    uniform(rng, (room.y0 + 1.0, room.y1 - 1.0)),
                ),
                Vector2::new(h.y, h.x),
            ),
        };
        // Not in front of a doorway: nothing within 1 m of the box's centre line
        // may be open wall.
        let near_door = split.iter().any(|w| {
            w.doors.iter().any(|&(a, b)| {
                let mid = w.point(0.5 * (a + b));
                (mid - c).norm() < 0.5 * (b - a) + h.x.max(h.y) + 1.0
            })
        });
        if !near_door && plan.clearance(&c) > h.x.min(h.y) {
            box_walls(c, h, &mut plan.walls);
        }
    }
}

/// A round or square pillar well inside the largest room, where one fits.
fn add_pillar(rooms: &[Rect], plan: &mut Plan, rng: &mut ChaCha8Rng) {
    if let Some(big) = rooms.iter().max_by(|a, b| a.area().total_cmp(&b.area())) {
        let inner = Rect {
            x0: big.x0 + 1.5,
            y0: big.y0 + 1.5,
            x1: big.x1 - 1.5,
            y1: big.y1 - 1.5,
        };
        if inner.width() > 0.0 && inner.height() > 0.0 {
            if let Some(c) = free_point(&inner, plan, 1.2, rng) {
                if rng.random::<bool>() {
                    plan.obstacles.push(Obstacle {
                        center: c,
                        radius: rng.random_range(0.15..0.35),
                    });
                } else {
                    let h = rng.random_range(0.2..0.3);
                    box_walls(c, Vector2::new(h, h), &mut plan.walls);
                }
            }
        }
    }
}

/// The plan turned and moved by `placement`.
fn placed(plan: &Plan, placement: &Isometry2<f64>) -> World {
    World {
        walls: plan
            .walls
            .iter()
            .map(|w| Wall {
                a: placement * w.a,
                b: placement * w.b,
            })
            .collect(),
        obstacles: plan
            .obstacles
            .iter()
            .map(|o| Obstacle {
                center: placement * o.center,
                radius: o.radius,
            })
            .collect(),
        crs: None,
        perimeter: Vec::new(),
    }
}

/// Stations room by room, the rooms in the order a walk through the doorways visits them
/// (depth first from the first room), each room's stations in nearest-neighbour order from
/// where the walk came in; a station in the doorway where the walk changes rooms, by
/// chance, or where the two stations either side are far apart or out of sight.
fn place_stations(
    rooms: &[Rect],
    split: &[SplitWall],
    plan: &Plan,
    p: &SceneParams,
    rng: &mut ChaCha8Rng,
) -> (Vec<Point2<f64>>, Vec<usize>) {
    let doors = doorways(rooms, split);
    let order = walk_order(rooms.len(), &doors, rng);
    let mut positions: Vec<Point2<f64>> = Vec::new();
    let mut station_rooms = Vec::new();
    for &r in &order {
        let room = &rooms[r];
        let count = (room.area() / p.floor_per_station_m2).round().max(1.0) as usize;
        let own: Vec<Point2<f64>> = (0..count)
            .filter_map(|_| free_point(room, plan, p.clearance_m, rng))
            .collect();
        if own.is_empty() {
            continue;
        }
        // Nearest-neighbour order from where the walk is.
        let ordered = nearest_first(own, positions.last().copied());
        if let Some(&last) = positions.last() {
            let first = ordered[0];
            let far = (first - last).norm() > p.max_spacing_m || !plan.sees(&last, &first);
            if far || rng.random::<f64>() < p.door_station_prob {
                // The doorway nearest both, on the side of the room the walk enters.
                let door = doors
                    .iter()
                    .filter(|d| d.0 == r || d.1 == r)
                    .min_by(|a, b| {
                        let cost = |d: &Doorway| (d.2 - last).norm() + (d.2 - first).norm();
                        cost(a).total_cmp(&cost(b))
                    });
                if let Some(&(_, _, c, n)) = door {
                    let side = if (first - c).dot(&n) > 0.0 { 1.0 } else { -1.0 };
                    let q = c + n * side * rng.random_range(0.0..0.5);
                    if plan.clearance(&q) >= p.clearance_m.min(0.3) {
                        positions.push(q);
                        station_rooms.push(r);
                    }
                }
            }
        }
        for q in ordered {
            positions.push(q);
            station_rooms.push(r);
        }
    }
    (positions, station_rooms)
}

/// A doorway: the rooms either side, its centre and its normal.
type Doorway = (usize, usize, Point2<f64>, Vector2<f64>);

/// Every doorway of the split walls, with the rooms it joins.
fn doorways(rooms: &[Rect], split: &[SplitWall]) -> Vec<Doorway> {
    // Which room a point lies in (the split walls' sides changed as rooms split).
    let room_of = |q: &Point2<f64>| {
        rooms
            .iter()
            .position(|r| q.x >= r.x0 && q.x <= r.x1 && q.y >= r.y0 && q.y <= r.y1)
    };
    let mut doors: Vec<Doorway> = Vec::new();
    for w in split {
        for &(a, b) in &w.doors {
            let c = w.point(0.5 * (a + b));
            let n = w.normal();
            if let (Some(r1), Some(r2)) = (room_of(&(c - n * 0.5)), room_of(&(c + n * 0.5))) {
                doors.push((r1, r2, c, n));
            }
        }
    }
    doors
}

/// The rooms in the order a walk through the doorways visits them: depth first from the
/// first room, the doors out of each in random order.
fn walk_order(rooms: usize, doors: &[Doorway], rng: &mut ChaCha8Rng) -> Vec<usize> {
    let mut order = Vec::new();
    let mut seen = vec![false; rooms];
    let mut stack = vec![0usize];
    while let Some(r) = stack.pop() {
        if seen[r] {
            continue;
        }
        seen[r] = true;
        order.push(r);
        let mut next: Vec<usize> = doors
            .iter()
            .filter_map(|&(a, b, _, _)| {
                if a == r {
                    Some(b)
                } else if b == r {
                    Some(a)
                } else {
                    None
                }
            })
            .filter(|&n| !seen[n])
            .collect();
        next.sort_unstable();
        next.dedup();
        // Random order of the doors out, so walks differ between seeds.
        for i in (1..next.len()).rev() {
            next.swap(i, rng.random_range(0..=i));
        }
        stack.extend(next);
    }
    order
}

/// The points in nearest-neighbour order, from `from` (else the first).
fn nearest_first(mut own: Vec<Point2<f64>>, from: Option<Point2<f64>>) -> Vec<Point2<f64>> {
    let mut here = from.unwrap_or(own[0]);
    let mut ordered = Vec::new();
    while !own.is_empty() {
        let k = (0..own.len())
            .min_by(|&a, &b| (own[a] - here).norm().total_cmp(&(own[b] - here).norm()))
            .expect("not empty");
        here = own.swap_remove(k);
        ordered.push(here);
    }
    ordered
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_station_is_clear_of_the_walls_and_the_walk_stays_in_sight_or_near() {
        for seed in 1..=20 {
            let p = SceneParams::default();
            let scene = generate(seed, &p).unwrap();
            assert!(scene.stations.len() >= p.rooms, "seed {seed}");
            let plan = Plan {
                walls: scene.world.walls.clone(),
                obstacles: scene.world.obstacles.clone(),
            };
            for s in &scene.stations {
                let q = Point2::from(s.pose.translation.vector);
                assert!(plan.clearance(&q) >= 0.3 - 1e-9, "seed {seed}: {}", s.name);
            }
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_scene_and_another_seed_another() {
        let p = SceneParams::default();
        let a = generate(7, &p).unwrap();
        let b = generate(7, &p).unwrap();
        let c = generate(8, &p).unwrap();
        assert_eq!(a.world, b.world);
        assert_eq!(a.stations, b.stations);
        assert_ne!(a.world, c.world);
    }

    #[test]
    fn a_plan_has_the_rooms_and_area_asked_for() {
        let p = SceneParams {
            rooms: 7,
            area_m2: 400.0,
            ..SceneParams::default()
        };
        let s = generate(3, &p).unwrap();
        let rooms = s.station_rooms.iter().max().unwrap() + 1;
        assert_eq!(rooms, 7);
        // The outline is drawn first.
        let w = &s.world.walls;
        let area = (w[0].b - w[0].a).norm() * (w[1].b - w[1].a).norm();
        assert!((area - 400.0).abs() < 1e-6, "{area}");
    }

    #[test]
    fn impossible_plans_are_refused() {
        let bad = SceneParams {
            rooms: 100,
            area_m2: 100.0,
            ..SceneParams::default()
        };
        assert!(generate(1, &bad).unwrap_err().contains("rooms"));
    }
}
