//! A world to simulate a survey in: wall segments, round obstacles, the perimeter a GNSS
//! receiver surveyed, and the stations the trolley is to visit. Read from GeoJSON and CSV
//! (`io::world`); ray casting is the simulator's (`algo::simulate::world`).

use crate::model::Pose2;
use nalgebra::Point2;

/// A straight wall between two points, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    pub a: Point2<f64>,
    pub b: Point2<f64>,
}

/// A round obstacle (pole, tree, column).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    pub center: Point2<f64>,
    pub radius: f64,
}

/// What the laser can see.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct World {
    pub walls: Vec<Wall>,
    pub obstacles: Vec<Obstacle>,
    /// The CRS of the coordinates, `None` for a local frame.
    pub crs: Option<String>,
    /// Perimeter vertices (GNSS-surveyed outline), in order.
    pub perimeter: Vec<(String, Point2<f64>)>,
}

impl World {
    /// The world moved by `shift` (m), e.g. a generated plan placed in a CRS.
    pub fn shifted(mut self, shift: &nalgebra::Vector2<f64>) -> World {
        for w in &mut self.walls {
            (w.a, w.b) = (w.a + shift, w.b + shift);
        }
        for o in &mut self.obstacles {
            o.center += shift;
        }
        for (_, p) in &mut self.perimeter {
            *p += shift;
        }
        self
    }
}

/// A station to visit: where the trolley rests, facing where, for how long.
#[derive(Debug, Clone, PartialEq)]
pub struct StationPlan {
    pub name: String,
    pub pose: Pose2,
    /// Rest duration, s.
    pub dwell_s: f64,
}
