//! Which UDP ports each simulated vehicle binds and sends to: the PX4 SITL convention.
//!
//! For vehicle `i` (0-based, system id `i + 1`):
//! - the offboard/API link binds `offboard_bind_base + i` and sends to `offboard_remote_base + i`,
//!   capped at `offboard_remote_base + 9` as PX4 caps it (14549 by default), because the next
//!   port up, 14550, is the ground station's;
//! - the ground-station link binds `gcs_bind_base + i` and sends to `gcs_remote_port`, where
//!   every vehicle's ground-station traffic arrives.
//!
//! The plan is checked before anything binds: no two vehicles bind one port, no vehicle binds a
//! port that another vehicle sends to, and every port exists. A plan that fails says what to
//! change. Pure: no socket is opened here.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};

/// The port plan of a fleet.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PortPlan {
    /// Address every socket binds and sends to.
    pub host: IpAddr,
    /// Vehicle `i`'s offboard link binds `offboard_bind_base + i` (PX4: 14580).
    pub offboard_bind_base: u16,
    /// Vehicle `i`'s offboard link sends to `offboard_remote_base + min(i, 9)` (PX4: 14540).
    pub offboard_remote_base: u16,
    /// Vehicle `i`'s ground-station link binds `gcs_bind_base + i` (PX4: 18570).
    pub gcs_bind_base: u16,
    /// Every vehicle's ground-station link sends here (QGroundControl: 14550).
    pub gcs_remote_port: u16,
}

/// How many vehicles get their own offboard remote port before they share the last one.
pub const OFFBOARD_REMOTE_SLOTS: usize = 10;

impl Default for PortPlan {
    fn default() -> Self {
        Self {
            host: IpAddr::V4(Ipv4Addr::LOCALHOST),
            offboard_bind_base: 14580,
            offboard_remote_base: 14540,
            gcs_bind_base: 18570,
            gcs_remote_port: 14550,
        }
    }
}

/// The four addresses of one vehicle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VehiclePorts {
    /// Where the offboard link listens.
    pub offboard_bind: SocketAddr,
    /// Where the offboard link sends telemetry by default.
    pub offboard_remote: SocketAddr,
    /// Where the ground-station link listens.
    pub gcs_bind: SocketAddr,
    /// Where the ground-station link sends telemetry by default.
    pub gcs_remote: SocketAddr,
}

impl PortPlan {
    /// The addresses of vehicle `index` (0-based). Call [`PortPlan::check`] first.
    pub fn vehicle(&self, index: usize) -> VehiclePorts {
        let add = |base: u16, k: usize| SocketAddr::new(self.host, (base as usize + k) as u16);
        VehiclePorts {
            offboard_bind: add(self.offboard_bind_base, index),
            offboard_remote: add(self.offboard_remote_base, index.min(OFFBOARD_REMOTE_SLOTS - 1)),
            gcs_bind: add(self.gcs_bind_base, index),
            gcs_remote: SocketAddr::new(self.host, self.gcs_remote_port),
        }
    }

    /// Check the plan for `vehicles` vehicles; the error says what collides and what to change.
    pub fn check(&self, vehicles: usize) -> Result<(), String> {
        if vehicles == 0 || vehicles > 255 {
            return Err(format!(
                "{vehicles} vehicles: between 1 and 255 vehicles can share a network (MAVLink system ids are 8-bit)"
            ));
        }
        let top = |base: u16, count: usize| base as usize + count - 1;
        for (name, base, count) in [
            ("--offboard-bind-base", self.offboard_bind_base, vehicles),
            ("--gcs-bind-base", self.gcs_bind_base, vehicles),
            ("--offboard-remote-base", self.offboard_remote_base, vehicles.min(OFFBOARD_REMOTE_SLOTS)),
        ] {
            if base == 0 || top(base, count) > u16::MAX as usize {
                return Err(format!(
                    "{name} {base}: {count} ports from there run past 65535; choose a base between 1 and {}",
                    u16::MAX as usize + 1 - count
                ));
            }
        }
        let ranges = [
            (
                "offboard bind ports (--offboard-bind-base)",
                self.offboard_bind_base as usize,
                top(self.offboard_bind_base, vehicles),
            ),
            (
                "ground-station bind ports (--gcs-bind-base)",
                self.gcs_bind_base as usize,
                top(self.gcs_bind_base, vehicles),
            ),
            (
                "offboard remote ports (--offboard-remote-base)",
                self.offboard_remote_base as usize,
                top(self.offboard_remote_base, vehicles.min(OFFBOARD_REMOTE_SLOTS)),
            ),
            (
                "the ground-station port (--gcs-remote-port)",
                self.gcs_remote_port as usize,
                self.gcs_remote_port as usize,
            ),
        ];
        for a in 0..ranges.len() {
            for b in (a + 1)..ranges.len() {
                let (na, lo_a, hi_a) = ranges[a];
                let (nb, lo_b, hi_b) = ranges[b];
                if lo_a <= hi_b && lo_b <= hi_a {
                    return Err(format!(
                        "with {vehicles} vehicles the {na} {lo_a}–{hi_a} overlap the {nb} {lo_b}–{hi_b}; move one of them (e.g. --offboard-bind-base {}, or fewer vehicles)",
                        hi_a.max(hi_b) + 1
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_sitl_ports_for_the_first_vehicles() {
        let p = PortPlan::default();
        let v0 = p.vehicle(0);
        assert_eq!(v0.offboard_bind.port(), 14580);
        assert_eq!(v0.offboard_remote.port(), 14540);
        assert_eq!(v0.gcs_bind.port(), 18570);
        assert_eq!(v0.gcs_remote.port(), 14550);
        assert_eq!(p.vehicle(3).offboard_bind.port(), 14583);
        assert_eq!(p.vehicle(3).offboard_remote.port(), 14543);
        // PX4 caps the remote port below the ground station's.
        assert_eq!(p.vehicle(9).offboard_remote.port(), 14549);
        assert_eq!(p.vehicle(200).offboard_remote.port(), 14549);
    }

    #[test]
    fn the_default_plan_never_collides_up_to_255_vehicles() {
        let p = PortPlan::default();
        for n in 1..=255 {
            assert_eq!(p.check(n), Ok(()), "{n} vehicles");
            let mut bound: Vec<u16> =
                (0..n).flat_map(|i| [p.vehicle(i).offboard_bind.port(), p.vehicle(i).gcs_bind.port()]).collect();
            let remotes: Vec<u16> =
                (0..n).flat_map(|i| [p.vehicle(i).offboard_remote.port(), p.vehicle(i).gcs_remote.port()]).collect();
            assert!(bound.iter().all(|b| !remotes.contains(b)));
            bound.sort_unstable();
            bound.dedup();
            assert_eq!(bound.len(), 2 * n);
        }
        assert!(p.check(256).is_err() && p.check(0).is_err());
    }

    #[test]
    fn collisions_are_refused_with_what_to_change() {
        let p = PortPlan { gcs_bind_base: 14600, ..PortPlan::default() };
        let e = p.check(30).err().unwrap_or_default();
        assert!(e.contains("overlap") && e.contains("--gcs-bind-base"), "{e}");
        assert!(p.check(20).is_ok());
        let p = PortPlan { offboard_bind_base: 65500, ..PortPlan::default() };
        assert!(p.check(100).err().unwrap_or_default().contains("past 65535"));
        let p = PortPlan { gcs_remote_port: 14585, ..PortPlan::default() };
        assert!(p.check(10).err().unwrap_or_default().contains("--gcs-remote-port"));
    }
}
