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
//!
//! An `ardupilot` vehicle follows ArduPilot SITL's plan instead, where instance `N` (the
//! vehicle's index) adds `10·N` to every port (Tools/autotest/sim_vehicle.py, AP_HAL_SITL):
//! SITL's serial0 is TCP `5760 + 10N` and the MAVProxy that sim_vehicle.py starts forwards to
//! UDP `14550 + 10N` (ground station) and `14551 + 10N` (an API or companion). The simulator
//! speaks UDP only, so an `ardupilot` vehicle is what that SITL + MAVProxy pair looks like from
//! outside: its ground-station link binds UDP `5760 + 10N` and sends to `14550 + 10N`; its
//! offboard link binds UDP `5762 + 10N` (serial1's number) and sends to `14551 + 10N`. A
//! client that would connect to SITL's `tcp:5760` uses `udpout:127.0.0.1:5760` (or simply
//! listens on `udpin:0.0.0.0:14550`). [`PortPlan::check_stacks`] checks a fleet that mixes the
//! two plans the same way. A plan whose bases were moved from PX4's defaults (as tests move them,
//! to keep parallel runs apart) moves the ArduPilot ports with it: each of its four bases, plus
//! `10·N`.
//!
//! **Several networks.** A MAVLink system id is 8 bits, so a fleet of more than 255 vehicles is
//! several MAVLink networks, each an ordinary one with its own system ids 1 … 255 and its own
//! ports: network `k`'s plan is network 0's with [`NETWORK_PORT_OFFSET`] · `k` (1100 · k by
//! default, `--network-port-offset`) added to every base and to the ground-station port
//! ([`PortPlan::on_network`]). Network 0 is PX4 SITL's plan, untouched; network 1 binds
//! 15680…/19670… and sends to 15640–15649 and 15650 (its QGroundControl port); network 3 sends
//! to 17950. 1100 is chosen so that no network's ports ever meet another's: PX4's plan spans
//! 14540–14834 (offboard) and 18570–18824 (ground-station binds), 3736–4284 ports apart, and no
//! multiple of 1100 falls in that gap (3300, 4400), so networks 0 … 42 fit below 65536; and it
//! stays clear of PX4's other SITL ports (13030/13280, 14030/14280, all below 14540) and of
//! ArduPilot SITL's first instances (5760 …, 14550–14651). [`fleet_ports`] checks a whole
//! several-network fleet: every network's own plan as above, then no port bound twice across
//! networks, none bound where another network sends, and no two networks sending to one port
//! (a ground station there would see two networks' system ids mixed).

use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};

use crate::stack::FlightStack;

/// ArduPilot SITL: every port of instance `N` is its base plus `10·N`.
pub const ARDUPILOT_INSTANCE_STRIDE: usize = 10;
/// ArduPilot: the ground-station link of instance `N` binds `5760 + 10N` (SITL serial0).
pub const ARDUPILOT_GCS_BIND_BASE: u16 = 5760;
/// ArduPilot: the offboard link of instance `N` binds `5762 + 10N` (SITL serial1).
pub const ARDUPILOT_OFFBOARD_BIND_BASE: u16 = 5762;
/// ArduPilot: the ground-station link of instance `N` sends to `14550 + 10N` (MAVProxy's first
/// `--out`).
pub const ARDUPILOT_GCS_REMOTE_BASE: u16 = 14550;
/// ArduPilot: the offboard link of instance `N` sends to `14551 + 10N` (MAVProxy's second
/// `--out`).
pub const ARDUPILOT_OFFBOARD_REMOTE_BASE: u16 = 14551;

/// Where an `ardupilot` vehicle's four ports count from.
#[derive(Clone, Copy, Debug)]
struct ArduPilotBases {
    gcs_bind: u16,
    offboard_bind: u16,
    gcs_remote: u16,
    offboard_remote: u16,
}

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

    /// The addresses of vehicle `index` running `stack`: [`PortPlan::vehicle`] for `quadform`
    /// and `px4`, ArduPilot SITL's instance plan for `ardupilot` (module docs). Call
    /// [`PortPlan::check_stacks`] first.
    pub fn vehicle_for(&self, index: usize, stack: FlightStack) -> VehiclePorts {
        if stack != FlightStack::ArduPilot {
            return self.vehicle(index);
        }
        let add = |base: u16| SocketAddr::new(self.host, ardupilot_port(base, index).min(65535) as u16);
        let b = self.ardupilot_bases();
        VehiclePorts {
            offboard_bind: add(b.offboard_bind),
            offboard_remote: add(b.offboard_remote),
            gcs_bind: add(b.gcs_bind),
            gcs_remote: add(b.gcs_remote),
        }
    }

    /// The bases an `ardupilot` vehicle's ports count from, `10·N` apart: ArduPilot SITL's
    /// (5760, 5762, 14550, 14551) with the default plan; a plan whose bases were moved
    /// (`--offboard-bind-base` and the like, as tests do to keep parallel runs apart) moves them
    /// too: its own four bases, each instance 10 ports further.
    fn ardupilot_bases(&self) -> ArduPilotBases {
        let moved = PortPlan { host: self.host, ..PortPlan::default() } != *self;
        if moved {
            ArduPilotBases {
                gcs_bind: self.gcs_bind_base,
                offboard_bind: self.offboard_bind_base,
                gcs_remote: self.gcs_remote_port,
                offboard_remote: self.offboard_remote_base,
            }
        } else {
            ArduPilotBases {
                gcs_bind: ARDUPILOT_GCS_BIND_BASE,
                offboard_bind: ARDUPILOT_OFFBOARD_BIND_BASE,
                gcs_remote: ARDUPILOT_GCS_REMOTE_BASE,
                offboard_remote: ARDUPILOT_OFFBOARD_REMOTE_BASE,
            }
        }
    }

    /// Check the plan for a fleet whose vehicle `i` runs `stacks[i]`: [`PortPlan::check`] when
    /// none is `ardupilot`; otherwise every port must exist, no two vehicles may bind one port
    /// and no vehicle may bind a port another sends to (an ArduPilot instance `N ≥ 3` sends to
    /// `14550 + 10N`, inside PX4's default offboard bind range from 14580).
    pub fn check_stacks(&self, stacks: &[FlightStack]) -> Result<(), String> {
        let n = stacks.len();
        if !stacks.contains(&FlightStack::ArduPilot) {
            return self.check(n);
        }
        if n == 0 || n > 255 {
            return Err(format!(
                "{n} vehicles: between 1 and 255 vehicles can share a network (MAVLink system ids are 8-bit)"
            ));
        }
        let mut binds: Vec<(usize, usize, &str)> = Vec::with_capacity(2 * n);
        let mut remotes: Vec<(usize, usize, &str)> = Vec::with_capacity(2 * n);
        let b = self.ardupilot_bases();
        for (i, &stack) in stacks.iter().enumerate() {
            let ports: [(usize, &str, bool); 4] = if stack == FlightStack::ArduPilot {
                [
                    (ardupilot_port(b.offboard_bind, i), "offboard bind", true),
                    (ardupilot_port(b.gcs_bind, i), "ground-station bind", true),
                    (ardupilot_port(b.offboard_remote, i), "offboard remote", false),
                    (ardupilot_port(b.gcs_remote, i), "ground-station remote", false),
                ]
            } else {
                [
                    (self.offboard_bind_base as usize + i, "offboard bind (--offboard-bind-base)", true),
                    (self.gcs_bind_base as usize + i, "ground-station bind (--gcs-bind-base)", true),
                    (
                        self.offboard_remote_base as usize + i.min(OFFBOARD_REMOTE_SLOTS - 1),
                        "offboard remote (--offboard-remote-base)",
                        false,
                    ),
                    (self.gcs_remote_port as usize, "ground-station remote (--gcs-remote-port)", false),
                ]
            };
            for (port, what, bind) in ports {
                if port == 0 || port > u16::MAX as usize {
                    return Err(format!("vehicle {} ({stack}): its {what} port {port} does not exist", i + 1));
                }
                if bind {
                    binds.push((port, i, what));
                } else {
                    remotes.push((port, i, what));
                }
            }
        }
        for (a, &(port, i, what)) in binds.iter().enumerate() {
            if let Some(&(_, j, other)) = binds[a + 1..].iter().find(|b| b.0 == port) {
                return Err(format!(
                    "vehicles {} and {} would both bind port {port} (its {what}, the other's {other}); move the PX4 ports (e.g. --offboard-bind-base, --gcs-bind-base) or use fewer vehicles",
                    i + 1,
                    j + 1
                ));
            }
            if let Some(&(_, j, other)) = remotes.iter().find(|r| r.0 == port) {
                return Err(format!(
                    "vehicle {} would bind port {port} (its {what}), where vehicle {} sends (its {other}); move the PX4 ports (e.g. --offboard-bind-base 15600) or use fewer vehicles",
                    i + 1,
                    j + 1
                ));
            }
        }
        Ok(())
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

/// Network `k`'s ports are network 0's plus this · `k` (the module docs say why 1100).
pub const NETWORK_PORT_OFFSET: u16 = 1100;

impl PortPlan {
    /// Network `network`'s plan: every base and the ground-station port moved up by
    /// `offset · network` (network 0: this plan). Err when a port would pass 65535.
    pub fn on_network(&self, network: u16, offset: u16) -> Result<PortPlan, String> {
        let shift = usize::from(offset) * usize::from(network);
        let moved = |base: u16, what: &str| {
            u16::try_from(usize::from(base) + shift).map_err(|_| {
                format!(
                    "network {network}: its {what} {} (network 0's {base} + {network} · {offset}) is past 65535; use fewer networks, more vehicles per network, or a smaller --network-port-offset",
                    usize::from(base) + shift
                )
            })
        };
        Ok(PortPlan {
            host: self.host,
            offboard_bind_base: moved(self.offboard_bind_base, "offboard bind base")?,
            offboard_remote_base: moved(self.offboard_remote_base, "offboard remote base")?,
            gcs_bind_base: moved(self.gcs_bind_base, "ground-station bind base")?,
            gcs_remote_port: moved(self.gcs_remote_port, "ground-station port")?,
        })
    }
}

/// The ports of every vehicle of a fleet whose vehicle `i` is on network `members[i].0` and
/// runs `members[i].1`, after checking them (module docs): on each network the vehicles are
/// numbered 0, 1, … in fleet order (the PX4 instance index), on that network's plan
/// ([`PortPlan::on_network`]). A fleet all on network 0 is [`PortPlan::check_stacks`] and
/// [`PortPlan::vehicle_for`], exactly as before.
pub fn fleet_ports(plan: &PortPlan, offset: u16, members: &[(u16, FlightStack)]) -> Result<Vec<VehiclePorts>, String> {
    let mut networks: Vec<u16> = members.iter().map(|m| m.0).collect();
    networks.sort_unstable();
    networks.dedup();
    let mut out = vec![plan.vehicle(0); members.len()];
    for &k in &networks {
        let on_k = plan.on_network(k, offset)?;
        let stacks: Vec<FlightStack> = members.iter().filter(|m| m.0 == k).map(|m| m.1).collect();
        on_k.check_stacks(&stacks).map_err(|e| if networks.len() > 1 { format!("network {k}: {e}") } else { e })?;
        for (index, (slot, _)) in out.iter_mut().zip(members).filter(|(_, m)| m.0 == k).enumerate() {
            *slot = on_k.vehicle_for(index, stacks[index]);
        }
    }
    if networks.len() < 2 {
        return Ok(out);
    }
    // Across networks: a port bound once; nothing bound where another network sends; no port
    // sent to by two networks.
    let mut bound: HashMap<u16, (u16, &str)> = HashMap::with_capacity(2 * members.len());
    let mut sent: HashMap<u16, u16> = HashMap::new();
    for (p, m) in out.iter().zip(members) {
        for (port, what) in [(p.offboard_bind.port(), "offboard"), (p.gcs_bind.port(), "ground-station")] {
            if let Some((other, _)) = bound.insert(port, (m.0, what)) {
                return Err(format!(
                    "networks {other} and {} would both bind port {port}; choose another --network-port-offset (now {offset}) or other bases",
                    m.0
                ));
            }
        }
        for port in [p.offboard_remote.port(), p.gcs_remote.port()] {
            if let Some(other) = sent.insert(port, m.0).filter(|&o| o != m.0) {
                return Err(format!(
                    "networks {other} and {} would both send to port {port}, and a client there would see them mixed; choose another --network-port-offset (now {offset})",
                    m.0
                ));
            }
        }
    }
    for (port, (net, what)) in &bound {
        if let Some(other) = sent.get(port).filter(|&&o| o != *net) {
            return Err(format!(
                "network {net} would bind port {port} (a {what} link) where network {other} sends; choose another --network-port-offset (now {offset})"
            ));
        }
    }
    Ok(out)
}

/// ArduPilot SITL's port `base + 10·instance` (may exceed 65535: checked by the caller).
fn ardupilot_port(base: u16, instance: usize) -> usize {
    base as usize + ARDUPILOT_INSTANCE_STRIDE * instance
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn networks_past_the_first_are_px4s_plan_moved_1100_ports_a_network() {
        let p = PortPlan::default();
        let members: Vec<(u16, FlightStack)> = (0..258).map(|i| ((i / 255) as u16, FlightStack::Px4)).collect();
        let ports = fleet_ports(&p, NETWORK_PORT_OFFSET, &members).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(ports[0], p.vehicle(0));
        assert_eq!(ports[254], p.vehicle(254));
        let second = ports[255];
        assert_eq!(
            (
                second.offboard_bind.port(),
                second.offboard_remote.port(),
                second.gcs_bind.port(),
                second.gcs_remote.port()
            ),
            (15680, 15640, 19670, 15650)
        );
        assert_eq!(ports[257].offboard_bind.port(), 15682);
        // Every network of 255 from 0 to 42 fits, none meeting another; 43 does not exist.
        let full: Vec<(u16, FlightStack)> = (0..43 * 255).map(|i| ((i / 255) as u16, FlightStack::Quadform)).collect();
        assert!(fleet_ports(&p, NETWORK_PORT_OFFSET, &full).is_ok());
        let over: Vec<(u16, FlightStack)> = (0..44 * 255).map(|i| ((i / 255) as u16, FlightStack::Quadform)).collect();
        let e = fleet_ports(&p, NETWORK_PORT_OFFSET, &over).err().unwrap_or_default();
        assert!(e.contains("network 43") && e.contains("past 65535"), "{e}");
        // A fleet on network 0 alone is today's plan, checks and errors alike.
        let one: Vec<(u16, FlightStack)> = (0..5).map(|_| (0, FlightStack::Px4)).collect();
        assert_eq!(fleet_ports(&p, NETWORK_PORT_OFFSET, &one), Ok((0..5).map(|i| p.vehicle(i)).collect()));
    }

    #[test]
    fn networks_that_would_meet_are_refused() {
        let p = PortPlan::default();
        let members: Vec<(u16, FlightStack)> = (0..510).map(|i| ((i / 255) as u16, FlightStack::Px4)).collect();
        // 100 apart, network 1's offboard binds run into network 0's.
        let e = fleet_ports(&p, 100, &members).err().unwrap_or_default();
        assert!(e.contains("networks 0 and 1") && e.contains("--network-port-offset"), "{e}");
        // 4000: network 1's offboard binds land on network 0's ground-station binds.
        let e = fleet_ports(&p, 4000, &members).err().unwrap_or_default();
        assert!(e.contains("--network-port-offset"), "{e}");
        // Offset 0 puts both networks on the same ports.
        assert!(fleet_ports(&p, 0, &members).is_err());
        // A small fleet in a test's block: 3 a network, 50 apart.
        let block = PortPlan {
            offboard_bind_base: 20000,
            offboard_remote_base: 20010,
            gcs_bind_base: 20020,
            gcs_remote_port: 20030,
            ..p
        };
        let small: Vec<(u16, FlightStack)> = (0..7).map(|i| ((i / 3) as u16, FlightStack::Px4)).collect();
        let ports = fleet_ports(&block, 50, &small).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((ports[3].offboard_bind.port(), ports[3].gcs_remote.port()), (20050, 20080));
        assert_eq!(ports[6].gcs_bind.port(), 20120);
    }

    #[test]
    fn ardupilot_instances_add_ten_per_instance() {
        let p = PortPlan::default();
        let v = p.vehicle_for(0, FlightStack::ArduPilot);
        assert_eq!(
            (v.gcs_bind.port(), v.gcs_remote.port(), v.offboard_bind.port(), v.offboard_remote.port()),
            (5760, 14550, 5762, 14551)
        );
        let v = p.vehicle_for(2, FlightStack::ArduPilot);
        assert_eq!((v.gcs_bind.port(), v.gcs_remote.port(), v.offboard_remote.port()), (5780, 14570, 14571));
        assert_eq!(p.vehicle_for(2, FlightStack::Px4), p.vehicle(2));
        for n in 1..=255 {
            assert_eq!(p.check_stacks(&vec![FlightStack::ArduPilot; n]), Ok(()), "{n} ArduPilot vehicles");
        }
        assert_eq!(p.check_stacks(&[FlightStack::Px4; 5]), p.check(5));
    }

    #[test]
    fn a_mixed_fleet_that_would_collide_is_refused() {
        let p = PortPlan::default();
        // Vehicle 4 (ArduPilot instance 3) sends to 14580, vehicle 1's PX4 offboard bind port.
        let mixed = [FlightStack::Px4, FlightStack::Quadform, FlightStack::Px4, FlightStack::ArduPilot];
        let e = p.check_stacks(&mixed).err().unwrap_or_default();
        assert!(e.contains("14580") && e.contains("--offboard-bind-base"), "{e}");
        let moved = PortPlan { offboard_bind_base: 15600, ..PortPlan::default() };
        assert_eq!(moved.check_stacks(&mixed), Ok(()));
        assert_eq!(p.check_stacks(&[FlightStack::ArduPilot, FlightStack::Px4, FlightStack::ArduPilot]), Ok(()));
    }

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
