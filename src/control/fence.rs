//! The geofence: a box or an upright cylinder in NED that no reference may leave.
//!
//! Pure geometry, used by the tick ([`super::tick`]) and by mission validation. A vehicle whose
//! reference (its centre estimate plus its offset, or the trajectory for the leader) would lie
//! outside is given the nearest point inside instead ([`Fence::clamp`]), with its velocity,
//! acceleration and jerk feed-forward removed along the directions that were clamped
//! ([`Clamp::project`]): the position law then holds it at the boundary instead of letting it
//! follow the reference out. Inside the fence nothing changes, so a mission without a fence, or
//! one that stays inside, flies exactly as before.
//!
//! All coordinates are NED (z down): a box's `min_m[2]` is its *top* (e.g. −20 m) and `max_m[2]`
//! its bottom (e.g. 0 m); a cylinder keeps its z bounds the same way (`z_min_m` top, `z_max_m`
//! bottom), converted from the mission's altitudes by the mission loader.

use nalgebra::Vector3;

/// A region the vehicles must stay in (closed: the boundary is inside).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fence {
    /// An axis-aligned box, `min_m ≤ p ≤ max_m` componentwise (NED, m).
    Box {
        /// Smallest corner: north, east, and the top (most negative z).
        min_m: Vector3<f64>,
        /// Largest corner: north, east, and the bottom (largest z).
        max_m: Vector3<f64>,
    },
    /// An upright cylinder: horizontal distance to `center_m` at most `radius_m`, and
    /// `z_min_m ≤ z ≤ z_max_m` (NED: `z_min_m` is the ceiling, `z_max_m` the floor).
    Cylinder {
        /// Axis, north and east, m.
        center_m: [f64; 2],
        /// Radius, m.
        radius_m: f64,
        /// Top (ceiling) as NED z, m.
        z_min_m: f64,
        /// Bottom (floor) as NED z, m.
        z_max_m: f64,
    },
}

/// A point clamped into the fence, and which directions the clamp removed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clamp {
    /// The nearest point of the fence, m.
    pub position_m: Vector3<f64>,
    /// Axes (x, y, z) along which the point was moved (a box's faces, a cylinder's z).
    pub axes: [bool; 3],
    /// The outward horizontal unit normal a cylinder's side clamped along, if it did.
    pub radial: Option<Vector3<f64>>,
}

impl Clamp {
    /// `v` without its components along the clamped directions: what a feed-forward becomes
    /// at the fence, so that the law holds the vehicle there rather than driving it out.
    pub fn project(&self, v: &Vector3<f64>) -> Vector3<f64> {
        let mut out = *v;
        for (k, &clamped) in self.axes.iter().enumerate() {
            if clamped {
                out[k] = 0.0;
            }
        }
        if let Some(n) = self.radial {
            out -= n * out.dot(&n);
        }
        out
    }
}

impl Fence {
    /// True when `p` is inside or on the boundary.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        self.margin(p) >= 0.0
    }

    /// Signed distance from `p` to the boundary, m: positive inside (how far it could still
    /// go), negative outside. For a box it is the distance to the nearest face (exact inside;
    /// outside, the largest violation), for a cylinder the smaller of the side's and the caps'.
    pub fn margin(&self, p: &Vector3<f64>) -> f64 {
        match self {
            Fence::Box { min_m, max_m } => {
                (0..3).map(|k| (p[k] - min_m[k]).min(max_m[k] - p[k])).fold(f64::INFINITY, f64::min)
            }
            Fence::Cylinder { center_m, radius_m, z_min_m, z_max_m } => {
                let r = (p.x - center_m[0]).hypot(p.y - center_m[1]);
                (radius_m - r).min(p.z - z_min_m).min(z_max_m - p.z)
            }
        }
    }

    /// The nearest point of the fence to `p`, or `None` when `p` is inside (nothing to do).
    pub fn clamp(&self, p: &Vector3<f64>) -> Option<Clamp> {
        match self {
            Fence::Box { min_m, max_m } => {
                let mut q = *p;
                let mut axes = [false; 3];
                for k in 0..3 {
                    if p[k] < min_m[k] {
                        q[k] = min_m[k];
                        axes[k] = true;
                    } else if p[k] > max_m[k] {
                        q[k] = max_m[k];
                        axes[k] = true;
                    }
                }
                axes.iter().any(|&a| a).then_some(Clamp { position_m: q, axes, radial: None })
            }
            Fence::Cylinder { center_m, radius_m, z_min_m, z_max_m } => {
                let mut q = *p;
                let mut axes = [false; 3];
                let mut radial = None;
                let (dx, dy) = (p.x - center_m[0], p.y - center_m[1]);
                let r = dx.hypot(dy);
                if r > *radius_m {
                    let n = Vector3::new(dx / r, dy / r, 0.0);
                    q.x = center_m[0] + n.x * radius_m;
                    q.y = center_m[1] + n.y * radius_m;
                    radial = Some(n);
                }
                if p.z < *z_min_m {
                    q.z = *z_min_m;
                    axes[2] = true;
                } else if p.z > *z_max_m {
                    q.z = *z_max_m;
                    axes[2] = true;
                }
                (axes[2] || radial.is_some()).then_some(Clamp { position_m: q, axes, radial })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box() -> Fence {
        Fence::Box { min_m: Vector3::new(-1.0, -2.0, -10.0), max_m: Vector3::new(1.0, 2.0, 0.0) }
    }

    #[test]
    fn inside_a_box_nothing_is_clamped() {
        let f = unit_box();
        let p = Vector3::new(0.5, -1.0, -3.0);
        assert!(f.contains(&p));
        assert_eq!(f.clamp(&p), None);
        assert!((f.margin(&p) - 0.5).abs() < 1e-12);
        // The boundary is inside.
        assert!(f.contains(&Vector3::new(1.0, 2.0, 0.0)));
    }

    #[test]
    fn a_box_clamps_to_its_nearest_point_and_zeroes_the_clamped_axes() {
        let f = unit_box();
        let c = f.clamp(&Vector3::new(3.0, 0.5, -12.0)).expect("outside");
        assert_eq!(c.position_m, Vector3::new(1.0, 0.5, -10.0));
        assert_eq!(c.axes, [true, false, true]);
        assert_eq!(c.project(&Vector3::new(2.0, 3.0, 4.0)), Vector3::new(0.0, 3.0, 0.0));
        assert!(!f.contains(&Vector3::new(3.0, 0.5, -5.0)));
        assert!((f.margin(&Vector3::new(3.0, 0.5, -5.0)) + 2.0).abs() < 1e-12);
    }

    #[test]
    fn a_cylinder_clamps_radially_and_at_its_caps() {
        let f = Fence::Cylinder { center_m: [1.0, 1.0], radius_m: 2.0, z_min_m: -8.0, z_max_m: -1.0 };
        assert!(f.contains(&Vector3::new(2.0, 2.0, -2.0)));
        let c = f.clamp(&Vector3::new(5.0, 1.0, 0.0)).expect("outside");
        assert!((c.position_m - Vector3::new(3.0, 1.0, -1.0)).norm() < 1e-12);
        assert_eq!(c.axes, [false, false, true]);
        // Radial (x here) and z removed, the tangential y kept.
        let v = c.project(&Vector3::new(1.0, 2.0, 3.0));
        assert!((v - Vector3::new(0.0, 2.0, 0.0)).norm() < 1e-12);
        // The clamped point is on the fence.
        assert!(f.contains(&c.position_m));
        assert!(f.margin(&c.position_m).abs() < 1e-12);
    }
}
