//! `quadform fly` over several MAVLink networks, pure: which link belongs to which network.
//!
//! A vehicle is known by its address, (network, system id) (docs/missions.md, "Networks"). Each
//! network is an ordinary MAVLink network with its own links: `--connect netK=URL` names the
//! network a link belongs to (a bare `URL` is network 0's, as before), and without `--connect`
//! the commander listens where each network's vehicles send their offboard traffic: network
//! k's plan is network 0's (PX4 SITL's) plus k · `--network-port-offset`
//! (`quadform_sim::link::port_plan`). One network may have several links (PX4 SITL's offboard
//! ports 14540 + i are one per vehicle); what is refused is a link that claims two networks
//! (the same endpoint given for two, or twice), a network named that has no vehicle, and, on a
//! mission over several networks, a network of vehicles left without a link.

use std::collections::BTreeSet;
use std::net::SocketAddr;

use quadform_sim::link::PortPlan;
use quadform_sim::FlightStack;

use super::link::Endpoint;
use crate::mission::Mission;

/// One `--connect`: the network it belongs to and the link.
pub type NetworkEndpoint = (u16, Endpoint);

/// Parse `--connect`: `URL` (network 0) or `netK=URL` (network K, 0 … 65535).
pub fn parse_connect(s: &str) -> Result<NetworkEndpoint, String> {
    let Some(rest) = s.strip_prefix("net") else { return Ok((0, s.parse()?)) };
    let Some((k, url)) = rest.split_once('=') else {
        return Err(format!("{s}: a link on a network is written netK=URL, e.g. net1=udpin:0.0.0.0:15640"));
    };
    let network: u16 =
        k.parse().map_err(|_| format!("{s}: the network in netK=URL is a number from 0 to 65535, not {k:?}"))?;
    Ok((network, url.parse()?))
}

/// What two endpoints both claim, if they claim one thing: a UDP port listened on (whatever
/// the address), a far end sent to, a TCP address, a serial device.
fn claim(e: &Endpoint) -> String {
    match e {
        Endpoint::UdpIn(a) => format!("UDP port {}", a.port()),
        Endpoint::UdpOut(a) => format!("udpout:{a}"),
        Endpoint::TcpOut(h) => format!("tcpout:{h}"),
        Endpoint::Serial { path, .. } => format!("serial device {}", path.display()),
    }
}

/// The mission's networks, ascending.
pub fn networks_of(mission: &Mission) -> Vec<u16> {
    let set: BTreeSet<u16> = mission.vehicles.iter().map(|v| v.network).collect();
    set.into_iter().collect()
}

/// Check `--connect` against the mission (module docs); the error says what to change.
pub fn check_connect(mission: &Mission, connect: &[NetworkEndpoint]) -> Result<(), String> {
    let networks = networks_of(mission);
    for (a, (net_a, e_a)) in connect.iter().enumerate() {
        if let Some((net_b, _)) = connect[a + 1..].iter().find(|(_, e_b)| claim(e_b) == claim(e_a)) {
            return Err(if net_a == net_b {
                format!("--connect: {} is given twice (network {net_a}); give each link once", claim(e_a))
            } else {
                format!(
                    "--connect: {} is claimed by networks {net_a} and {net_b}; a link belongs to one MAVLink network (a vehicle is known by its network and system id, and one link cannot tell two networks' system ids apart)",
                    claim(e_a)
                )
            });
        }
        if !networks.contains(net_a) {
            let names: Vec<String> = networks.iter().map(u16::to_string).collect();
            return Err(format!(
                "--connect net{net_a}={e_a}: the mission has no vehicle on network {net_a} (its networks: {})",
                names.join(", ")
            ));
        }
    }
    if !connect.is_empty() && networks.len() > 1 {
        if let Some(k) = networks.iter().find(|k| !connect.iter().any(|(n, _)| n == *k)) {
            let count = mission.vehicles.iter().filter(|v| v.network == *k).count();
            return Err(format!(
                "--connect: network {k}'s {count} vehicle{} have no link; give one with --connect net{k}=URL (docs/connections.md)",
                if count == 1 { "" } else { "s" }
            ));
        }
    }
    Ok(())
}

/// The links to open, each with its network: `connect`, or where each network's vehicles send
/// their offboard traffic by `plan` moved `offset` a network (PX4 SITL's 14540 + i, capped at
/// 14549, on network 0; ArduPilot SITL's 14551 + 10·N for `ardupilot` vehicles).
pub fn endpoints(
    mission: &Mission,
    plan: &PortPlan,
    offset: u16,
    stack: FlightStack,
    connect: &[NetworkEndpoint],
) -> Result<Vec<NetworkEndpoint>, String> {
    if !connect.is_empty() {
        return Ok(connect.to_vec());
    }
    let mut out = Vec::new();
    for k in networks_of(mission) {
        let on_k = plan.on_network(k, offset)?;
        let count = mission.vehicles.iter().filter(|v| v.network == k).count();
        let ports: BTreeSet<SocketAddr> = (0..count).map(|i| on_k.vehicle_for(i, stack).offboard_remote).collect();
        out.extend(ports.into_iter().map(|a| (k, Endpoint::UdpIn(a))));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_networks() -> Mission {
        let text = include_str!("../../mission/swarm-20.toml").replace("count = 20", "count = 6\nper_network = 3");
        Mission::parse(&text, "two-networks.toml").unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn connect_names_its_network_or_is_network_0s() {
        assert_eq!(parse_connect("udpin:0.0.0.0:14540"), Ok((0, Endpoint::UdpIn(([0, 0, 0, 0], 14540).into()))));
        assert_eq!(parse_connect("net1=udpin:0.0.0.0:15640"), Ok((1, Endpoint::UdpIn(([0, 0, 0, 0], 15640).into()))));
        assert!(parse_connect("net=udpin:0.0.0.0:1").is_err_and(|e| e.contains("0 to 65535")));
        assert!(parse_connect("net70000=udpin:0.0.0.0:1").is_err());
        assert!(parse_connect("net1udpin:0.0.0.0:1").is_err_and(|e| e.contains("netK=URL")));
        assert!(parse_connect("net1=bogus").is_err());
    }

    #[test]
    fn a_link_claimed_twice_or_a_network_without_a_link_is_refused() {
        let m = two_networks();
        let udp = |net: u16, host: [u8; 4], port: u16| (net, Endpoint::UdpIn((host, port).into()));
        assert_eq!(check_connect(&m, &[]), Ok(()));
        assert_eq!(check_connect(&m, &[udp(0, [0; 4], 14540), udp(0, [0; 4], 14541), udp(1, [0; 4], 15640)]), Ok(()));
        let e = check_connect(&m, &[udp(0, [0; 4], 14540), udp(1, [127, 0, 0, 1], 14540)]).err().unwrap_or_default();
        assert!(e.contains("claimed by networks 0 and 1") && e.contains("UDP port 14540"), "{e}");
        let e = check_connect(&m, &[udp(0, [0; 4], 14540), udp(0, [0; 4], 14540)]).err().unwrap_or_default();
        assert!(e.contains("given twice"), "{e}");
        let e = check_connect(&m, &[udp(0, [0; 4], 14540)]).err().unwrap_or_default();
        assert!(e.contains("network 1's 3 vehicles have no link") && e.contains("net1="), "{e}");
        let e = check_connect(&m, &[udp(0, [0; 4], 14540), udp(1, [0; 4], 15640), udp(2, [0; 4], 16740)])
            .err()
            .unwrap_or_default();
        assert!(e.contains("no vehicle on network 2") && e.contains("0, 1"), "{e}");
    }

    #[test]
    fn without_connect_each_network_is_heard_on_its_own_offboard_ports() {
        let m = two_networks();
        let e = endpoints(&m, &PortPlan::default(), 1100, FlightStack::Quadform, &[]).unwrap_or_else(|e| panic!("{e}"));
        let ports: Vec<(u16, u16)> = e
            .iter()
            .map(|(k, e)| match e {
                Endpoint::UdpIn(a) => (*k, a.port()),
                _ => (*k, 0),
            })
            .collect();
        assert_eq!(ports, [(0, 14540), (0, 14541), (0, 14542), (1, 15640), (1, 15641), (1, 15642)]);
    }
}
