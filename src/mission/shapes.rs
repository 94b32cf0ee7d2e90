//! Formation shapes: the slot of every follower, from a shape name and a spacing.
//!
//! A shape is laid out in the **formation frame**: x forward, y right, z down (with
//! `frame = "fixed"` forward is north). The leader's offset is always zero; the followers, in
//! increasing id, take the shape's follower slots in order (*slot order*, which `"chain"` and
//! `"ring"` topologies also follow). Every shape is flat (z = 0) and no two slots are closer than
//! the spacing. The exact definitions, with pictures, are in docs/missions.md ("Shapes"); the
//! functions here are those definitions and nothing else, so the tests can check them number by
//! number. Geometry only: the mission file's keys are read in `formation.rs`.

use std::f64::consts::PI;

use nalgebra::Vector3;

/// A formation shape (everything but its spacing).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Abreast: one row across, the leader in its middle.
    Line,
    /// In file: the leader at the head, the followers behind it.
    Column,
    /// A V: the leader at the apex, followers alternately on the right and left arm.
    Wedge {
        /// Angle between each arm and the line straight behind the leader, rad.
        half_angle_rad: f64,
    },
    /// Concentric diamonds (squares turned 45°) around the leader.
    Diamond,
    /// A circle around the leader.
    Ring,
    /// Rows of `columns` across, one behind the other, the leader in the middle.
    Grid {
        /// Slots per row.
        columns: usize,
    },
}

/// The slots (formation frame, m) of `followers` followers in slot order, `spacing_m` apart.
pub fn follower_slots(shape: Shape, spacing_m: f64, followers: usize) -> Vec<Vector3<f64>> {
    let s = spacing_m;
    match shape {
        Shape::Line => grid(followers + 1, followers + 1, s),
        Shape::Grid { columns } => grid(followers + 1, columns, s),
        Shape::Column => (1..=followers).map(|k| Vector3::new(-(k as f64) * s, 0.0, 0.0)).collect(),
        Shape::Wedge { half_angle_rad } => {
            let (sin, cos) = half_angle_rad.sin_cos();
            (1..=followers)
                .map(|k| {
                    let rank = k.div_ceil(2) as f64;
                    let side = if k % 2 == 1 { 1.0 } else { -1.0 };
                    Vector3::new(-rank * s * cos, side * rank * s * sin, 0.0)
                })
                .collect()
        }
        Shape::Diamond => {
            let mut out = Vec::with_capacity(followers);
            let mut ring = 1i64;
            while out.len() < followers {
                // Ring r: the 4r lattice points with |x| + |y| = r, clockwise from straight ahead.
                for quarter in 0..4 {
                    for j in 0..ring {
                        let (mut x, mut y) = (ring - j, j);
                        for _ in 0..quarter {
                            (x, y) = (-y, x); // a quarter turn clockwise seen from above: ahead → right
                        }
                        if out.len() < followers {
                            out.push(Vector3::new(x as f64 * s, y as f64 * s, 0.0));
                        }
                    }
                }
                ring += 1;
            }
            out
        }
        Shape::Ring => {
            let m = followers.max(1) as f64;
            let radius = ring_radius(s, followers);
            (0..followers)
                .map(|k| {
                    let (sin, cos) = (2.0 * PI * k as f64 / m).sin_cos();
                    Vector3::new(radius * cos, radius * sin, 0.0)
                })
                .collect()
        }
    }
}

/// The ring's radius for `followers` followers: the spacing, or more when the followers would
/// otherwise be closer than the spacing to each other (more than six of them).
pub fn ring_radius(spacing_m: f64, followers: usize) -> f64 {
    if followers <= 6 {
        spacing_m
    } else {
        spacing_m / (2.0 * (PI / followers as f64).sin())
    }
}

/// `n` slots (leader included) in rows of `columns`: slot i at row ⌊i / columns⌋ (rows go
/// backwards), column i mod columns (columns go right); the leader holds the middle slot of the
/// middle row, and the followers get the others in order, relative to it.
fn grid(n: usize, columns: usize, s: f64) -> Vec<Vector3<f64>> {
    let columns = columns.clamp(1, n.max(1));
    let rows = n.div_ceil(columns);
    let leader_row = (rows - 1) / 2;
    let leader_row_width = columns.min(n - leader_row * columns);
    let leader_slot = leader_row * columns + (leader_row_width - 1) / 2;
    let at = |i: usize| Vector3::new(-((i / columns) as f64), (i % columns) as f64, 0.0);
    let lead = at(leader_slot);
    (0..n).filter(|&i| i != leader_slot).map(|i| (at(i) - lead) * s).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[track_caller]
    fn same(got: &[Vector3<f64>], want: &[[f64; 3]]) {
        assert_eq!(got.len(), want.len(), "{got:?}");
        for (g, w) in got.iter().zip(want) {
            assert!((g - Vector3::from(*w)).norm() < 1e-12, "got {got:?}\nwant {want:?}");
        }
    }

    #[test]
    fn a_line_is_one_row_across_with_the_leader_in_the_middle() {
        same(
            &follower_slots(Shape::Line, 2.0, 4),
            &[[0.0, -4.0, 0.0], [0.0, -2.0, 0.0], [0.0, 2.0, 0.0], [0.0, 4.0, 0.0]],
        );
        // Even count: the leader left of the middle, one more follower on the right.
        same(&follower_slots(Shape::Line, 1.5, 3), &[[0.0, -1.5, 0.0], [0.0, 1.5, 0.0], [0.0, 3.0, 0.0]]);
        same(&follower_slots(Shape::Line, 1.0, 1), &[[0.0, 1.0, 0.0]]);
    }

    #[test]
    fn a_column_trails_the_leader() {
        same(&follower_slots(Shape::Column, 2.5, 3), &[[-2.5, 0.0, 0.0], [-5.0, 0.0, 0.0], [-7.5, 0.0, 0.0]]);
    }

    #[test]
    fn a_wedge_alternates_right_and_left_down_its_arms() {
        let r = 2.0 * std::f64::consts::FRAC_1_SQRT_2;
        let slots = follower_slots(Shape::Wedge { half_angle_rad: 45f64.to_radians() }, 2.0, 5);
        same(
            &slots,
            &[
                [-r, r, 0.0],
                [-r, -r, 0.0],
                [-2.0 * r, 2.0 * r, 0.0],
                [-2.0 * r, -2.0 * r, 0.0],
                [-3.0 * r, 3.0 * r, 0.0],
            ],
        );
        let wide = follower_slots(Shape::Wedge { half_angle_rad: 60f64.to_radians() }, 1.0, 2);
        same(&wide, &[[-0.5, 0.75f64.sqrt(), 0.0], [-0.5, -(0.75f64.sqrt()), 0.0]]);
    }

    #[test]
    fn a_diamond_fills_concentric_diamonds_clockwise_from_ahead() {
        same(
            &follower_slots(Shape::Diamond, 2.0, 9),
            &[
                [2.0, 0.0, 0.0],
                [0.0, 2.0, 0.0],
                [-2.0, 0.0, 0.0],
                [0.0, -2.0, 0.0],
                [4.0, 0.0, 0.0],
                [2.0, 2.0, 0.0],
                [0.0, 4.0, 0.0],
                [-2.0, 2.0, 0.0],
                [-4.0, 0.0, 0.0],
            ],
        );
        let twelve = follower_slots(Shape::Diamond, 1.0, 12);
        same(&twelve[9..], &[[-2.0, -2.0, 0.0], [0.0, -4.0, 0.0], [2.0, -2.0, 0.0]].map(|p| p.map(|c| c / 2.0)));
    }

    #[test]
    fn a_ring_spaces_the_followers_evenly_around_the_leader() {
        same(
            &follower_slots(Shape::Ring, 3.0, 4),
            &[[3.0, 0.0, 0.0], [0.0, 3.0, 0.0], [-3.0, 0.0, 0.0], [0.0, -3.0, 0.0]],
        );
        let eight = follower_slots(Shape::Ring, 2.0, 8);
        let r = 1.0 / (PI / 8.0).sin();
        assert!((ring_radius(2.0, 8) - 2.613_125_929_752_753).abs() < 1e-12);
        assert!((eight[1] - Vector3::new(r * 0.5f64.sqrt(), r * 0.5f64.sqrt(), 0.0)).norm() < 1e-12);
        assert!(((eight[0] - eight[1]).norm() - 2.0).abs() < 1e-12, "neighbours exactly the spacing apart");
    }

    #[test]
    fn a_grid_fills_rows_from_the_front_with_the_leader_in_the_middle() {
        // 7 vehicles, 3 columns: rows of 3, 3, 1; the leader is slot 4 (middle of the middle row).
        same(
            &follower_slots(Shape::Grid { columns: 3 }, 1.0, 6),
            &[[1.0, -1.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [-1.0, -1.0, 0.0]],
        );
        // 255 on 16 columns: 16 rows, the leader in row 7, column 7; the front-left corner is 7 rows
        // ahead and 7 columns left of it.
        let big = follower_slots(Shape::Grid { columns: 16 }, 2.0, 254);
        same(&big[..1], &[[14.0, -14.0, 0.0]]);
        same(&big[253..], &[[-16.0, 14.0, 0.0]]);
        // One row only (more columns than vehicles): the leader in its middle, as a line.
        same(&follower_slots(Shape::Grid { columns: 10 }, 1.0, 2), &[[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]]);
    }

    #[test]
    fn no_two_slots_are_closer_than_the_spacing() {
        for shape in [
            Shape::Line,
            Shape::Column,
            Shape::Wedge { half_angle_rad: 30f64.to_radians() },
            Shape::Diamond,
            Shape::Ring,
            Shape::Grid { columns: 4 },
        ] {
            for followers in [1, 2, 5, 6, 7, 19, 99] {
                let mut slots = follower_slots(shape, 1.0, followers);
                assert_eq!(slots.len(), followers);
                slots.push(Vector3::zeros());
                for i in 0..slots.len() {
                    for j in 0..i {
                        let d = (slots[i] - slots[j]).norm();
                        assert!(d > 1.0 - 1e-9, "{shape:?} with {followers}: slots {i} and {j} are {d} m apart");
                    }
                }
            }
        }
    }
}
