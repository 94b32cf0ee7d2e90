//! A mission's commander and its simulated vehicles in one process, wired by encoded MAVLink
//! frames, on simulated time: the flight sequence's tests, and `quadform bench --commander`.
//!
//! It does what the shell does with sockets, without them: frames from the vehicles wait (with
//! their arrival time) until the next control tick, which decodes them, runs
//! [`Commander::step`] and encodes what it says to send; the vehicles step at their physics rate
//! in between. [`InProcess::tick_work_s`] is the wall time of that work per tick, which is the
//! commander's cost without the operating system's.
//!
//! [`InProcess::with_signing`] makes the commander sign and verify as the shell does with
//! `--signing-key`, on simulated time from [`SIGNING_EPOCH`] (give the vehicles the same
//! epoch with `VehicleNode::with_signing`, or another key, or none, to see them refused).
//!
//! With [`InProcess::with_link_impairment`] every vehicle's link is impaired both ways
//! (`quadform_sim::link::impair`: loss, delay, jitter, duplication, reordering, seeded per
//! vehicle and direction): each frame is a datagram, submitted when it is sent and delivered
//! at the first physics step at or after it is due, so a seed gives the same flight every
//! time. `quadform simulate --link-*` flies through this, and so do the latency tests.

use std::time::Instant;

use mavlink::MavHeader;
use quadform_sim::autopilot::Autopilot;
use quadform_sim::link::codec::{decode_admitted, decode_datagram, encode, for_each_frame, Inbound};
use quadform_sim::link::impair::{Direction, Impairment, LinkImpairment, LinkStats};
use quadform_sim::link::lenient::UnknownLedger;
use quadform_sim::link::signing::{Refusals, SecretKey, Signing, UNITS_PER_S};
use quadform_sim::link::{GeoPoint, LinkKind, Outgoing, VehicleNode};
use quadform_sim::AttitudeGains;

use super::flight::{Commander, CommanderConfig, Flight, Stage, Step};
use super::shell::deliver;
use crate::lockstep::vehicles_for;
use crate::mission::Mission;

/// A vehicle as the in-process commander's peer: its index in mission order and its MAVLink
/// network, so that a mission on several networks flies in-process as `fly` flies it (a vehicle
/// known by its network and system id).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Indexed {
    /// The vehicle's index in mission order (or any other number, for a stranger).
    pub index: usize,
    /// Its network (0 for every vehicle of a one-network mission).
    pub network: u16,
}

impl super::stages::Peer for Indexed {
    fn network(&self) -> u16 {
        self.network
    }
}

impl Indexed {
    /// Vehicle `index` of a one-network flight.
    pub fn on_first_network(index: usize) -> Self {
        Self { index, network: 0 }
    }
}

/// The commander and the vehicles; peers are vehicle indices (with their networks). Clone: a fuzz target flies once
/// to the formation and starts every input from a copy.
#[derive(Clone)]
pub struct InProcess {
    /// The flight sequence under test.
    pub commander: Commander<Indexed>,
    /// The simulated vehicles, in mission order.
    pub nodes: Vec<VehicleNode>,
    /// Simulated time, s.
    pub now_s: f64,
    /// Each vehicle's network, in mission order.
    networks: Vec<u16>,
    /// Vehicles whose link is cut both ways.
    pub silent: Vec<bool>,
    /// Whether each vehicle was ever armed.
    pub ever_armed: Vec<bool>,
    /// Wall time of the commander's work at each tick, s, with the stage it ran in.
    pub tick_work_s: Vec<(Stage, f64)>,
    /// The CPU time of that work (the thread's own, [`super::shell::thread_cpu_s`]), s, in the
    /// same order: on a busy machine the wall time includes the preemptions, this does not.
    pub tick_cpu_s: Vec<f64>,
    /// That CPU time in its three parts, s, in the same order: decoding and handing on what
    /// arrived, the sequence and the control core (`Commander::step`), encoding the replies.
    pub tick_cpu_parts_s: Vec<[f64; 3]>,
    /// What the commander sent at the last tick, to whom.
    pub last_sent: Vec<(usize, mavlink::dialects::common::MavMessage)>,
    /// Values the commander heard that the dialect does not define, as the shell keeps them.
    pub unknown_values: UnknownLedger,
    period_s: f64,
    dt_s: f64,
    next_tick_s: f64,
    sequence: u8,
    inbox: Vec<(usize, f64, Vec<u8>)>,
    frames: Vec<Inbound>,
    commands: Vec<(Indexed, mavlink::dialects::common::MavMessage)>,
    bytes: Vec<u8>,
    out: Vec<Outgoing>,
    signing: Option<Signing>,
    /// Frames the commander refused for their signature.
    pub refused: Refusals,
    /// Lose the next `count` datagrams carrying message `id` from vehicle `i`, as
    /// `(i, id, count)`: one message lost on its way, for the tests (a lossy link that loses
    /// exactly what matters).
    pub lose_next: Vec<(usize, u32, u32)>,
    impaired: Option<Impaired>,
}

/// Each vehicle's link, impaired both ways.
#[derive(Clone)]
struct Impaired {
    uplink: Vec<Impairment<Vec<u8>>>,
    downlink: Vec<Impairment<Vec<u8>>>,
    due: Vec<Vec<u8>>,
}

/// The signing timestamp at simulated time 0 of an in-process flight: 2025-01-01, in 10 µs
/// units since 2015-01-01.
pub const SIGNING_EPOCH: u64 = 315_532_800 * 100_000;

fn signing_now(now_s: f64) -> u64 {
    SIGNING_EPOCH + (now_s.max(0.0) * UNITS_PER_S) as u64
}

/// The mission's vehicles as simulated MAVLink vehicles, each with attitude gains `gains`.
pub fn nodes_for(m: &Mission, vehicles: usize, gains: AttitudeGains) -> Vec<VehicleNode> {
    vehicles_for(m)
        .into_iter()
        .zip(&m.vehicles)
        .take(vehicles)
        .map(|(vehicle, v)| {
            let autopilot = Autopilot::for_stack(vehicle.stack(), &m.airframe, &m.profile, gains);
            VehicleNode::new(v.system_id, vehicle, autopilot, GeoPoint::default(), 0.0).on_network(v.network)
        })
        .collect()
}

const GCS: std::net::SocketAddr =
    std::net::SocketAddr::V4(std::net::SocketAddrV4::new(std::net::Ipv4Addr::LOCALHOST, 14540));

impl InProcess {
    /// `nodes` flown by a commander of `m` with `config`.
    pub fn new(m: &Mission, nodes: Vec<VehicleNode>, config: CommanderConfig) -> Self {
        Self {
            commander: Commander::new(m, config, Vec::new()),
            networks: m.vehicles.iter().map(|v| v.network).collect(),
            silent: vec![false; nodes.len()],
            ever_armed: vec![false; nodes.len()],
            tick_work_s: Vec::new(),
            tick_cpu_s: Vec::new(),
            tick_cpu_parts_s: Vec::new(),
            last_sent: Vec::new(),
            unknown_values: UnknownLedger::default(),
            nodes,
            now_s: 0.0,
            period_s: 1.0 / m.control_rate_hz,
            dt_s: m.physics_dt_s,
            next_tick_s: 0.0,
            sequence: 0,
            inbox: Vec::new(),
            frames: Vec::new(),
            commands: Vec::new(),
            bytes: Vec::new(),
            out: Vec::new(),
            signing: None,
            refused: Refusals::default(),
            lose_next: Vec::new(),
            impaired: None,
        }
    }

    /// What arrived for the commander since its last tick: (peer, arrival time s, datagram).
    pub fn pending(&self) -> &[(usize, f64, Vec<u8>)] {
        &self.inbox
    }

    /// Queue `bytes` as a datagram from peer `from` (a vehicle's index, or any other number
    /// for a stranger), handled at the next tick: forged and replayed telemetry for the tests.
    pub fn inject(&mut self, from: usize, bytes: Vec<u8>) {
        self.inbox.push((from, self.now_s, bytes));
    }

    /// The commander signs everything with `key` and accepts only telemetry signed with it.
    pub fn with_signing(mut self, key: SecretKey) -> Self {
        self.signing = Some(Signing::new(key, 0));
        self
    }

    /// Impair every vehicle's link both ways with `link` (nothing changes when it impairs
    /// nothing).
    pub fn with_link_impairment(mut self, link: &LinkImpairment) -> Self {
        let n = self.nodes.len();
        self.impaired = (!link.is_none()).then(|| Impaired {
            uplink: (0..n).map(|i| link.for_vehicle(i, Direction::Uplink)).collect(),
            downlink: (0..n).map(|i| link.for_vehicle(i, Direction::Downlink)).collect(),
            due: Vec::new(),
        });
        self
    }

    /// What the impairment did so far, summed over the vehicles (None: not impaired).
    pub fn link_stats(&self) -> Option<LinkStats> {
        self.impaired.as_ref().map(|imp| {
            let mut s = LinkStats::default();
            imp.uplink.iter().for_each(|u| s.uplink.add(&u.stats()));
            imp.downlink.iter().for_each(|d| s.downlink.add(&d.stats()));
            s
        })
    }

    /// Whether `lose_next` takes this datagram from vehicle `i` (and counts it).
    fn lost(lose_next: &mut [(usize, u32, u32)], i: usize, bytes: &[u8]) -> bool {
        let mut ids = Vec::new();
        for_each_frame(bytes, |_, raw| ids.push(raw.message_id()));
        let hit = lose_next.iter_mut().find(|(v, id, count)| *v == i && *count > 0 && ids.contains(id));
        hit.map(|(_, _, count)| *count -= 1).is_some()
    }

    fn collect(&mut self, i: usize) {
        for o in self.out.drain(..) {
            if !self.lose_next.is_empty() && Self::lost(&mut self.lose_next, i, &o.bytes) {
                continue;
            }
            if o.link == LinkKind::Offboard && !self.silent[i] {
                match &mut self.impaired {
                    Some(imp) => imp.downlink[i].submit(self.now_s, o.bytes),
                    None => self.inbox.push((i, self.now_s, o.bytes)),
                }
            }
        }
    }

    /// Deliver what the impaired links have due now: frames to the vehicles, telemetry to the
    /// commander's inbox.
    fn deliver_due(&mut self) {
        let Some(imp) = &mut self.impaired else { return };
        for i in 0..self.nodes.len() {
            imp.downlink[i].drain_due(self.now_s, &mut imp.due);
            for bytes in imp.due.drain(..) {
                self.inbox.push((i, self.now_s, bytes));
            }
            imp.uplink[i].drain_due(self.now_s, &mut imp.due);
            for bytes in imp.due.drain(..) {
                self.nodes[i].on_datagram(self.now_s, LinkKind::Offboard, GCS, &bytes, &mut self.out);
                for o in self.out.drain(..) {
                    if !self.lose_next.is_empty() && Self::lost(&mut self.lose_next, i, &o.bytes) {
                        continue;
                    }
                    if o.link == LinkKind::Offboard && !self.silent[i] {
                        imp.downlink[i].submit(self.now_s, o.bytes);
                    }
                }
            }
        }
    }

    /// One physics step; at a tick instant the commander runs first (with `stop` as Ctrl-C).
    /// Returns the commander's step result at ticks.
    pub fn advance(&mut self, stop: bool) -> Option<Step> {
        let mut result = None;
        if self.now_s + 1e-9 >= self.next_tick_s {
            self.next_tick_s += self.period_s;
            let t0 = Instant::now();
            let cpu0 = super::shell::thread_cpu_s();
            for (i, at_s, bytes) in self.inbox.drain(..) {
                let peer = Indexed { index: i, network: self.networks.get(i).copied().unwrap_or(0) };
                self.frames.clear();
                let (signing, refused, commander) = (&mut self.signing, &mut self.refused, &mut self.commander);
                decode_admitted(&bytes, &mut self.frames, |frame| {
                    commander.admit(signing.as_mut(), refused, peer, signing_now(at_s), frame)
                });
                for f in self.frames.drain(..) {
                    deliver(&mut self.commander, &mut self.unknown_values, at_s, peer, &f);
                }
            }
            let cpu1 = super::shell::thread_cpu_s();
            self.commands.clear();
            let step = self.commander.step(self.now_s, stop, &mut self.commands);
            let cpu2 = super::shell::thread_cpu_s();
            let mut encoded = Vec::with_capacity(self.commands.len());
            for (peer, m) in &self.commands {
                let (i, m) = (peer.index, m);
                self.bytes.clear();
                encode(MavHeader { system_id: 255, component_id: 190, sequence: self.sequence }, m, &mut self.bytes);
                self.sequence = self.sequence.wrapping_add(1);
                if let Some(s) = &mut self.signing {
                    s.sign(signing_now(self.now_s), &mut self.bytes, 0);
                }
                encoded.push((i, self.bytes.clone()));
            }
            self.tick_work_s.push((self.commander.stage(), t0.elapsed().as_secs_f64()));
            let cpu3 = super::shell::thread_cpu_s();
            self.tick_cpu_s.push(cpu3 - cpu0);
            self.tick_cpu_parts_s.push([cpu1 - cpu0, cpu2 - cpu1, cpu3 - cpu2]);
            self.last_sent.clear();
            self.last_sent.extend(self.commands.drain(..).map(|(peer, m)| (peer.index, m)));
            for (i, bytes) in encoded {
                if self.silent[i] {
                    continue;
                }
                if let Some(imp) = &mut self.impaired {
                    imp.uplink[i].submit(self.now_s, bytes);
                    continue;
                }
                self.nodes[i].on_datagram(self.now_s, LinkKind::Offboard, GCS, &bytes, &mut self.out);
                self.collect(i);
            }
            result = Some(step);
        }
        self.deliver_due();
        for i in 0..self.nodes.len() {
            self.nodes[i].step(self.now_s, self.dt_s);
            self.ever_armed[i] |= self.nodes[i].autopilot.armed();
        }
        self.now_s += self.dt_s;
        for i in 0..self.nodes.len() {
            self.nodes[i].telemetry(self.now_s, &mut self.out);
            self.collect(i);
        }
        self.deliver_due();
        result
    }

    /// Run until the sequence ends, or `max_s` of simulated time; `hook` runs before every
    /// tick and returns whether to ask for a landing. The flight, why it failed (if it did),
    /// and the vehicles as they ended; None if it did not end in time.
    pub fn run(
        mut self,
        max_s: f64,
        mut hook: impl FnMut(&mut Self) -> bool,
    ) -> Option<(Flight, Option<String>, Self)> {
        let mut stop = false;
        while self.now_s < max_s {
            if self.now_s + 1e-9 >= self.next_tick_s {
                stop = hook(&mut self);
            }
            if self.advance(stop) == Some(Step::Finished) {
                let (flight, failure) = self.commander.finish(self.now_s);
                return Some((flight, failure, self));
            }
        }
        None
    }
}

/// A decentralised formation in-process: one [`Commander`] per vehicle as its agent
/// ([`super::flight::AgentRole`]), each commanding only its own vehicle; every vehicle's frames
/// reach the agents that hear it (its own, and those whose topology lists it), as a swarm network
/// would carry them. Simulated time, as [`InProcess`].
pub struct AgentSwarm {
    /// The agents, in mission order (agent `i` flies vehicle `i`).
    pub agents: Vec<Commander<usize>>,
    /// Agents that are dead: they neither hear nor send.
    pub dead: Vec<bool>,
    /// The simulated vehicles, in mission order.
    pub nodes: Vec<VehicleNode>,
    /// Simulated time, s.
    pub now_s: f64,
    /// Who hears whom: `hears[a][i]` when agent `a` receives vehicle `i`'s frames.
    pub hears: Vec<Vec<bool>>,
    /// Values each agent heard that the dialect does not define.
    pub unknown_values: Vec<UnknownLedger>,
    period_s: f64,
    dt_s: f64,
    next_tick_s: f64,
    sequence: u8,
    inbox: Vec<(usize, f64, Vec<u8>)>,
    /// The agents' own heartbeats on the swarm network: (from agent, sent at, bytes).
    swarm: Vec<(usize, f64, Vec<u8>)>,
    frames: Vec<Inbound>,
    commands: Vec<(usize, mavlink::dialects::common::MavMessage)>,
    bytes: Vec<u8>,
    out: Vec<Outgoing>,
}

impl AgentSwarm {
    /// Agents for every vehicle of `m`, all starting the mission clock at `start_at_s`.
    pub fn new(m: &Mission, nodes: Vec<VehicleNode>, config: CommanderConfig, start_at_s: f64) -> Self {
        let n = nodes.len();
        let agents: Vec<Commander<usize>> = (0..n)
            .map(|own| {
                let role = super::flight::AgentRole { own, start_at_s };
                Commander::new(m, CommanderConfig { agent: Some(role), ..config.clone() }, Vec::new())
            })
            .collect();
        let topology = crate::lockstep::controller_for(m).spec().topology.clone();
        let hears = (0..n).map(|a| (0..n).map(|i| i == a || topology.hears(a, i)).collect()).collect();
        Self {
            agents,
            dead: vec![false; n],
            nodes,
            now_s: 0.0,
            hears,
            unknown_values: vec![UnknownLedger::default(); n],
            period_s: 1.0 / m.control_rate_hz,
            dt_s: m.physics_dt_s,
            next_tick_s: 0.0,
            sequence: 0,
            inbox: Vec::new(),
            swarm: Vec::new(),
            frames: Vec::new(),
            commands: Vec::new(),
            bytes: Vec::new(),
            out: Vec::new(),
        }
    }

    fn collect(&mut self, i: usize) {
        for o in self.out.drain(..) {
            if o.link == LinkKind::Offboard {
                self.inbox.push((i, self.now_s, o.bytes));
            }
        }
    }

    /// One physics step; at a tick instant every live agent runs first. True once every live
    /// agent has finished.
    pub fn advance(&mut self) -> bool {
        let mut all_done = false;
        if self.now_s + 1e-9 >= self.next_tick_s {
            self.next_tick_s += self.period_s;
            // Vehicle i's frames, and agent i's heartbeats, reach the agents that hear vehicle i.
            for (i, at_s, bytes) in self.inbox.drain(..).chain(self.swarm.drain(..)) {
                self.frames.clear();
                decode_datagram(&bytes, &mut self.frames);
                for f in self.frames.drain(..) {
                    let Inbound::Message { header, .. } = &f else { continue };
                    let from_vehicle = header.component_id == 1;
                    for (a, agent) in self.agents.iter_mut().enumerate() {
                        // Its own agent's heartbeats do not come back to it.
                        let hears = if a == i { from_vehicle } else { self.hears[a][i] };
                        if hears && !self.dead[a] {
                            deliver(agent, &mut self.unknown_values[a], at_s, i, &f);
                        }
                    }
                }
            }
            all_done = true;
            for a in 0..self.agents.len() {
                if self.dead[a] {
                    continue;
                }
                self.commands.clear();
                let step = self.agents[a].step(self.now_s, false, &mut self.commands);
                all_done &= step == Step::Finished;
                if let (Some(hb), Some(id)) =
                    (self.agents[a].agent_heartbeat(self.now_s), self.agents[a].agent_system_id())
                {
                    self.bytes.clear();
                    let header = MavHeader {
                        system_id: u32::from(id),
                        component_id: super::flight::AGENT_COMPONENT,
                        sequence: 0,
                    };
                    encode(header, &hb, &mut self.bytes);
                    self.swarm.push((a, self.now_s, self.bytes.clone()));
                }
                let commands = std::mem::take(&mut self.commands);
                for (i, m) in &commands {
                    self.bytes.clear();
                    encode(
                        MavHeader { system_id: 255, component_id: 190, sequence: self.sequence },
                        m,
                        &mut self.bytes,
                    );
                    self.sequence = self.sequence.wrapping_add(1);
                    let bytes = std::mem::take(&mut self.bytes);
                    self.nodes[*i].on_datagram(self.now_s, LinkKind::Offboard, GCS, &bytes, &mut self.out);
                    self.bytes = bytes;
                    self.collect(*i);
                }
                self.commands = commands;
            }
        }
        for i in 0..self.nodes.len() {
            self.nodes[i].step(self.now_s, self.dt_s);
        }
        self.now_s += self.dt_s;
        for i in 0..self.nodes.len() {
            self.nodes[i].telemetry(self.now_s, &mut self.out);
            self.collect(i);
        }
        all_done
    }
}
