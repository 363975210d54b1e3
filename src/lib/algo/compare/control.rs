//! The check against total-station control points (seed 001 §6): differences, s0, the
//! mean-offset test and the NSSDA accuracy statement.

use super::datum::{align_and_match, robust_limit};
use super::{
    AccuracyStatement, ControlOutcome, ControlStats, Datum, Difference, Kind, NSSDA_MIN_POINTS,
    NSSDA_MIN_QUADRANT_SHARE, OffsetTest, Params, Plan, Target, histogram, rms,
};
use crate::algo::adjust::stats::chi2_quantile;
use crate::error::{Error, Result};
use crate::model::Pose2;
use nalgebra::{Matrix2, Point2, Vector2};

/// The statement over the corners used (the points with both coordinates): at least
/// [`NSSDA_MIN_POINTS`], each quadrant of their extent holding at least
/// [`NSSDA_MIN_QUADRANT_SHARE`] of them, and RMSE x and y balanced enough for the CE95
/// approximation.
fn accuracy_statement(differences: &[Difference], stats: &ControlStats) -> AccuracyStatement {
    let corners: Vec<&Difference> = differences
        .iter()
        .filter(|d| d.kind == Kind::Corner)
        .collect();
    let not = |reason: String| AccuracyStatement::NotStated { reason };
    if corners.len() < NSSDA_MIN_POINTS {
        return not(format!(
            "{} check points with both coordinates were used; NSSDA asks for at least {NSSDA_MIN_POINTS}",
            corners.len()
        ));
    }
    let (lo, hi) = corners.iter().fold(
        ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
        |(lo, hi), d| {
            (
                [lo[0].min(d.x), lo[1].min(d.y)],
                [hi[0].max(d.x), hi[1].max(d.y)],
            )
        },
    );
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let mut quadrants = [0usize; 4];
    for d in &corners {
        quadrants[usize::from(d.x >= centre[0]) + 2 * usize::from(d.y >= centre[1])] += 1;
    }
    let least = *quadrants.iter().min().unwrap_or(&0);
    if (least as f64) < NSSDA_MIN_QUADRANT_SHARE * corners.len() as f64 {
        return not(format!(
            "the {} check points are not well distributed: a quadrant of their extent holds {least}, fewer than {:.0} %",
            corners.len(),
            100.0 * NSSDA_MIN_QUADRANT_SHARE
        ));
    }
    match (stats.ce95_m, stats.ce_valid) {
        (Some(ce95_m), true) => AccuracyStatement::Tested {
            ce95_m,
            points: corners.len(),
        },
        _ => not("RMSE x and y differ too much for NSSDA's circular approximation".into()),
    }
}

/// The least-squares common offset: corners observe (dx, dy), walls n·o.
fn offset_test(diffs: &[Difference], s0: f64, confidence: f64) -> Option<OffsetTest> {
    let mut n = Matrix2::zeros();
    let mut rhs = Vector2::zeros();
    for d in diffs {
        if d.kind == Kind::Wall {
            if d.d == 0.0 {
                // A zero distance has no direction: the wall's normal is lost; the point
                // adds nothing to the offset.
                continue;
            }
            let nv = Vector2::new(d.dx, d.dy) / d.d;
            n += nv * nv.transpose();
            rhs += nv * d.d;
        } else {
            n += Matrix2::identity();
            rhs += Vector2::new(d.dx, d.dy);
        }
    }
    let inv = n.try_inverse()?;
    let o = inv * rhs;
    let statistic = if s0 > 0.0 {
        o.dot(&(n * o)) / (s0 * s0)
    } else {
        0.0
    };
    let critical = chi2_quantile(confidence, 2.0);
    Some(OffsetTest {
        dx_m: o.x,
        dy_m: o.y,
        sigma_dx_m: s0 * inv[(0, 0)].sqrt(),
        sigma_dy_m: s0 * inv[(1, 1)].sqrt(),
        statistic,
        critical,
        significant: statistic > critical,
    })
}

fn control_stats(diffs: &[Difference], datum: bool, confidence: f64) -> ControlStats {
    let m: usize = diffs.iter().map(|d| d.kind.dims()).sum();
    let u = if datum { 3 } else { 0 };
    let dof = m.saturating_sub(u);
    let ss: f64 = diffs
        .iter()
        .map(|d| match d.kind {
            Kind::Wall => d.d * d.d,
            _ => d.dx * d.dx + d.dy * d.dy,
        })
        .sum();
    let s0 = (dof > 0).then(|| (ss / dof as f64).sqrt());
    let corners: Vec<&Difference> = diffs.iter().filter(|d| d.kind != Kind::Wall).collect();
    let rx = rms(corners.iter().map(|d| d.dx));
    let ry = rms(corners.iter().map(|d| d.dy));
    let rr = rx.zip(ry).map(|(x, y)| x.hypot(y));
    // NSSDA (FGDC-STD-007.3-1998) as restated by ASPRS 2014 (Positional Accuracy Standards
    // for Digital Geospatial Data, Annex D): with RMSE_x ≈ RMSE_y,
    // CE95 = 2.4477 · ½(RMSE_x + RMSE_y) and CE90 = 2.1460 · ½(RMSE_x + RMSE_y), valid for
    // min/max(RMSE_x, RMSE_y) ≥ 0.6.
    let half = rx.zip(ry).map(|(x, y)| 0.5 * (x + y));
    let ce_valid = rx
        .zip(ry)
        .is_some_and(|(x, y)| x.max(y) > 0.0 && x.min(y) / x.max(y) >= 0.6);
    let (max_m, max_id) = diffs
        .iter()
        .map(|d| (d.d.abs(), d.id.clone()))
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or_default();
    ControlStats {
        n: diffs.len(),
        corners: corners.len(),
        walls: diffs.len() - corners.len(),
        dof,
        s0_m: s0,
        rmse_m: rms(diffs.iter().map(|d| d.d)).unwrap_or(0.0),
        rmse_x_m: rx,
        rmse_y_m: ry,
        rmse_r_m: rr,
        max_m,
        max_id,
        ce90_m: half.map(|h| 2.1460 * h),
        ce95_m: half.map(|h| 2.4477 * h),
        ce_valid,
        offset: s0.and_then(|s| offset_test(diffs, s, confidence)),
    }
}

/// Compares the plan with control points. A point within `tolerance` (the check's
/// `--max-error`, m) is used whatever the robust test says: leaving it out of a check it
/// passes could only flatter the figures (on a plan of 1.4 mm RMSE, 3 robust σ is 4 mm).
pub fn control(
    targets: &[Target],
    plan: &Plan,
    params: &Params,
    tolerance: Option<f64>,
) -> Result<ControlOutcome> {
    if targets.is_empty() {
        return Err(Error::data("compare", "no control points"));
    }
    let (all, unmatched, datum) = align_and_match(targets, plan, params, params.match_radius)?;
    let limit = robust_limit(&all.iter().map(|d| d.d.abs()).collect::<Vec<_>>())
        .max(tolerance.unwrap_or(0.0));
    let (differences, beyond): (Vec<Difference>, Vec<Difference>) =
        all.into_iter().partition(|d| d.d.abs() <= limit);
    let to_truth = datum.as_ref().map_or_else(Pose2::identity, Datum::pose);
    let (not_in_plan, outliers): (Vec<Difference>, Vec<Difference>) = beyond
        .into_iter()
        .partition(|d| hidden_behind_match(d, plan, &to_truth));
    let stats = control_stats(&differences, datum.is_some(), params.confidence);
    let histogram = histogram(differences.iter().map(|d| d.d), params.histogram_bin);
    let statement = accuracy_statement(&differences, &stats);
    Ok(ControlOutcome {
        differences,
        unmatched,
        outliers,
        not_in_plan,
        datum,
        stats,
        histogram,
        statement,
    })
}

/// Whether the control point lies beyond the plan point it was matched to, as seen from
/// the station whose feature that is, by more than the plan's band of "on the wall": the
/// station saw another surface in front of the point. A few millimetres behind is the
/// same surface, and such a point is a blunder by the test or nothing.
fn hidden_behind_match(d: &Difference, plan: &Plan, to_truth: &Pose2) -> bool {
    if d.d.abs() <= crate::algo::walls::ON_WALL {
        return false;
    }
    let Some((_, station)) = plan.stations.iter().find(|(id, _)| *id == d.station) else {
        return false;
    };
    let station = to_truth * station;
    let matched = Point2::new(d.plan_x, d.plan_y);
    let point = Point2::new(d.x, d.y);
    (point - matched).dot(&(matched - station)) > 0.0
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{room, targets};
    use super::*;
    use crate::model::placed::{PlacedCorner, PlacedSegment};
    use crate::model::pose2;

    /// One station in the middle of the room.
    const ROOM_STATION: [(u32, Point2<f64>); 1] = [(0, Point2::new(3.0, 2.0))];

    /// The room's plan in the truth's frame, seen from [`ROOM_STATION`].
    fn room_plan<'a>(segments: &'a [PlacedSegment], corners: &'a [PlacedCorner]) -> Plan<'a> {
        Plan {
            segments,
            corners,
            stations: &ROOM_STATION,
            local: false,
        }
    }

    /// A cupboard corner 0.4 m inside the room, a point of a wall 0.3 m in front of the
    /// room's wall and one 2 cm past the end of a wall piece match nothing; each says how
    /// far its nearest feature is, the last that no piece reaches it.
    #[test]
    fn an_unmatched_point_names_its_nearest_feature() {
        let (s, c) = room(&Pose2::identity());
        let plan = room_plan(&s, &c);
        let mut t = targets();
        t.push(Target {
            id: "C9".into(),
            kind: Kind::Corner,
            position: Point2::new(0.4, 4.0 - 0.3),
            sigma: [0.002; 2],
        });
        t.push(Target {
            id: "W9".into(),
            kind: Kind::Wall,
            position: Point2::new(4.0, 0.3),
            sigma: [0.002; 2],
        });
        // The room's south wall, cut at x = 5 m: the point at x = 5.02 is past its end.
        let mut cut = s.clone();
        cut[0].end = Point2::new(5.0, 0.0);
        t.push(Target {
            id: "W8".into(),
            kind: Kind::Wall,
            position: Point2::new(5.02, 0.0),
            sigma: [0.002; 2],
        });
        let plan = Plan {
            segments: &cut,
            ..plan
        };
        let o = control(&t, &plan, &Params::default(), None).unwrap();
        let ids: Vec<&str> = o.unmatched.iter().map(|u| u.id.as_str()).collect();
        assert_eq!(ids, ["C9", "W9", "W8"]);
        let near = |k: usize| o.unmatched[k].nearest_m.unwrap();
        assert!((near(0) - 0.5).abs() < 1e-12, "{:?}", o.unmatched[0]);
        assert!((near(1) - 0.3).abs() < 1e-12, "{:?}", o.unmatched[1]);
        assert_eq!(
            o.unmatched[1].reason(),
            format!(
                "nearest plan wall 300 mm away, radius {:.0} mm",
                Params::default().match_radius * 1e3
            )
        );
        assert!(!o.unmatched[1].beyond_piece_end);
        assert_eq!(
            o.unmatched[2].reason(),
            "no plan wall piece reaches it, the nearest ends 20 mm away"
        );
    }

    #[test]
    fn an_injected_offset_is_reported_exactly_without_a_datum() {
        let (s, c) = room(&pose2(0.003, -0.002, 0.0));
        let plan = room_plan(&s, &c);
        let o = control(&targets(), &plan, &Params::default(), None).unwrap();
        assert!(o.unmatched.is_empty() && o.outliers.is_empty());
        let off = o.stats.offset.as_ref().unwrap();
        assert!(
            (off.dx_m - 0.003).abs() < 1e-12 && (off.dy_m + 0.002).abs() < 1e-12,
            "{off:?}"
        );
        for d in o.differences.iter().filter(|d| d.kind == Kind::Corner) {
            assert!((d.dx - 0.003).abs() < 1e-12 && (d.dy + 0.002).abs() < 1e-12);
        }
        // Corner |d| = √(3² + 2²) mm; the x walls see 3 mm, the y walls 2 mm.
        assert!((o.stats.max_m - 0.003f64.hypot(0.002)).abs() < 1e-12);
        assert!((o.stats.rmse_x_m.unwrap() - 0.003).abs() < 1e-12);
    }

    /// NSSDA's statement needs 20 well-distributed points with both coordinates: 4 corners
    /// are not enough, 25 on a grid are, 25 in one corner of their extent are not.
    #[test]
    fn the_accuracy_statement_is_made_only_from_enough_well_distributed_points() {
        let (s, c) = room(&Pose2::identity());
        let plan = Plan {
            segments: &s,
            corners: &c,
            stations: &[],
            local: false,
        };
        let o = control(&targets(), &plan, &Params::default(), None).unwrap();
        assert!(
            matches!(&o.statement, AccuracyStatement::NotStated { reason } if reason.contains("at least 20")),
            "{:?}",
            o.statement
        );
        let statement = |grid: &dyn Fn(usize) -> Point2<f64>| {
            let corners: Vec<PlacedCorner> = (0..25)
                .map(|k| PlacedCorner {
                    station: 0,
                    position: grid(k),
                    covariance: Matrix2::identity() * 1e-6,
                })
                .collect();
            // 1 mm off in x and in y alternately: RMSE x and y balanced.
            let targets: Vec<Target> = (0..25)
                .map(|k| Target {
                    id: format!("C{k}"),
                    kind: Kind::Corner,
                    position: grid(k)
                        + if k % 2 == 0 {
                            nalgebra::Vector2::new(0.001, 0.0)
                        } else {
                            nalgebra::Vector2::new(0.0, 0.001)
                        },
                    sigma: [0.002; 2],
                })
                .collect();
            let plan = Plan {
                segments: &[],
                corners: &corners,
                stations: &[],
                local: false,
            };
            control(&targets, &plan, &Params::default(), None)
                .unwrap()
                .statement
        };
        let spread = statement(&|k| Point2::new((k % 5) as f64 * 3.0, (k / 5) as f64 * 3.0));
        assert!(
            matches!(spread, AccuracyStatement::Tested { points: 25, .. }),
            "{spread:?}"
        );
        // All but one in the lower left: the upper quadrants are empty.
        let bunched = statement(&|k| {
            if k == 0 {
                Point2::new(20.0, 20.0)
            } else {
                Point2::new((k % 5) as f64, (k / 5) as f64)
            }
        });
        assert!(
            matches!(&bunched, AccuracyStatement::NotStated { reason } if reason.contains("not well distributed")),
            "{bunched:?}"
        );
    }

    /// A wall point hidden behind a cabinet the station saw instead is not in the plan; one
    /// in front of the wall it matched, in space the station saw free, is a blunder.
    #[test]
    fn a_point_behind_what_the_station_saw_is_not_in_the_plan_one_in_front_is_a_blunder() {
        let (mut s, c) = room(&Pose2::identity());
        // A 0.6 m cabinet 9 cm in front of the wall y = 4, seen from the station at (3, 2).
        s.push(PlacedSegment {
            station: 0,
            start: Point2::new(3.7, 3.91),
            end: Point2::new(4.3, 3.91),
            line: 4,
            points: 400,
        });
        let plan = room_plan(&s, &c);
        let mut t = targets();
        for (id, x, y) in [("behind", 4.0, 4.0), ("in front", 1.5, 3.93)] {
            t.push(Target {
                id: id.into(),
                kind: Kind::Wall,
                position: Point2::new(x, y),
                sigma: [0.002; 2],
            });
        }
        // Most points scatter by a millimetre, so 9 cm stands out.
        for (k, x) in [0.2, 0.5, 1.0, 1.2, 2.0, 2.5, 3.3, 3.6, 4.4, 4.7, 5.0, 5.5]
            .iter()
            .enumerate()
        {
            t.push(Target {
                id: format!("S{k}"),
                kind: Kind::Wall,
                position: Point2::new(*x, if k % 2 == 0 { 0.001 } else { -0.001 }),
                sigma: [0.002; 2],
            });
        }
        let o = control(&t, &plan, &Params::default(), None).unwrap();
        let ids = |v: &[Difference]| v.iter().map(|d| d.id.clone()).collect::<Vec<_>>();
        assert_eq!(ids(&o.not_in_plan), ["behind"]);
        assert_eq!(ids(&o.outliers), ["in front"]);
    }

    /// A point 5 mm off among points that scatter by 1 mm is beyond 3 robust σ (4.4 mm):
    /// a blunder where no tolerance is given or a tighter one, used where the check's
    /// tolerance allows it.
    #[test]
    fn a_point_within_the_tolerance_is_used_whatever_the_robust_test_says() {
        let (s, c) = room(&Pose2::identity());
        let plan = room_plan(&s, &c);
        let wall_point = |id: String, x: f64, y: f64| Target {
            id,
            kind: Kind::Wall,
            position: Point2::new(x, y),
            sigma: [0.002; 2],
        };
        let mut t: Vec<Target> = [0.2, 0.5, 1.0, 1.2, 2.0, 2.5, 3.3, 3.6, 4.4, 4.7, 5.0, 5.5]
            .iter()
            .enumerate()
            .map(|(k, x)| wall_point(format!("S{k}"), *x, if k % 2 == 0 { 0.001 } else { -0.001 }))
            .collect();
        t.push(wall_point("off".into(), 2.8, 0.005));
        let outliers = |tolerance| {
            let o = control(&t, &plan, &Params::default(), tolerance).unwrap();
            assert_eq!(o.differences.len() + o.outliers.len(), t.len());
            o.outliers.iter().map(|d| d.id.clone()).collect::<Vec<_>>()
        };
        assert_eq!(outliers(None), ["off"]);
        assert_eq!(outliers(Some(0.003)), ["off"]);
        assert!(outliers(Some(0.006)).is_empty());
    }
}
