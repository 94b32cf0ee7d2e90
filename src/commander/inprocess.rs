//! A mission's commander and its simulated vehicles in one process, wired by encoded MAVLink
//! frames, on simulated time: the flight sequence's tests, and `quadform bench --commander`.
//!
//! It does what the shell does with sockets, without them: frames from the vehicles wait (with
//! their arrival time) until the next control tick, which decodes them, runs
//! [`Commander::step`] and encodes what it says to send; the vehicles step at their physics rate
//! in between. [`InProcess::tick_work_s`] is the wall time of that work per tick, which is the
//! commander's cost without the operating system's.

use std::time::Instant;

use mavlink::MavHeader;
use quadform_sim::autopilot::Autopilot;
use quadform_sim::link::codec::{decode_datagram, encode, Inbound};
use quadform_sim::link::{GeoPoint, LinkKind, Outgoing, VehicleNode};
use quadform_sim::AttitudeGains;

use super::flight::{Commander, CommanderConfig, Flight, Stage, Step};
use crate::lockstep::vehicles_for;
use crate::mission::Mission;

/// The commander and the vehicles; peers are vehicle indices. Clone: a fuzz target flies once
/// to the formation and starts every input from a copy.
#[derive(Clone)]
pub struct InProcess {
    /// The flight sequence under test.
    pub commander: Commander<usize>,
    /// The simulated vehicles, in mission order.
    pub nodes: Vec<VehicleNode>,
    /// Simulated time, s.
    pub now_s: f64,
    /// Vehicles whose link is cut both ways.
    pub silent: Vec<bool>,
    /// Whether each vehicle was ever armed.
    pub ever_armed: Vec<bool>,
    /// Wall time of the commander's work at each tick, s, with the stage it ran in.
    pub tick_work_s: Vec<(Stage, f64)>,
    /// What the commander sent at the last tick, to whom.
    pub last_sent: Vec<(usize, mavlink::dialects::common::MavMessage)>,
    period_s: f64,
    dt_s: f64,
    next_tick_s: f64,
    sequence: u8,
    inbox: Vec<(usize, f64, Vec<u8>)>,
    frames: Vec<Inbound>,
    commands: Vec<(usize, mavlink::dialects::common::MavMessage)>,
    bytes: Vec<u8>,
    out: Vec<Outgoing>,
}

/// The mission's vehicles as simulated MAVLink vehicles, each with attitude gains `gains`.
pub fn nodes_for(m: &Mission, vehicles: usize, gains: AttitudeGains) -> Vec<VehicleNode> {
    vehicles_for(m)
        .into_iter()
        .zip(&m.vehicles)
        .take(vehicles)
        .map(|(vehicle, v)| {
            VehicleNode::new(v.id, vehicle, Autopilot::new(&m.airframe, &m.profile, gains), GeoPoint::default(), 0.0)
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
            silent: vec![false; nodes.len()],
            ever_armed: vec![false; nodes.len()],
            tick_work_s: Vec::new(),
            last_sent: Vec::new(),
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
        }
    }

    fn collect(&mut self, i: usize) {
        for o in self.out.drain(..) {
            if o.link == LinkKind::Offboard && !self.silent[i] {
                self.inbox.push((i, self.now_s, o.bytes));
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
            for (i, at_s, bytes) in self.inbox.drain(..) {
                self.frames.clear();
                decode_datagram(&bytes, &mut self.frames);
                for f in self.frames.drain(..) {
                    if let Inbound::Message { header, message } = f {
                        self.commander.on_message(at_s, i, &header, &message);
                    }
                }
            }
            self.commands.clear();
            let step = self.commander.step(self.now_s, stop, &mut self.commands);
            let mut encoded = Vec::with_capacity(self.commands.len());
            for (i, m) in &self.commands {
                let (i, m) = (*i, m);
                self.bytes.clear();
                encode(MavHeader { system_id: 255, component_id: 190, sequence: self.sequence }, m, &mut self.bytes);
                self.sequence = self.sequence.wrapping_add(1);
                encoded.push((i, self.bytes.clone()));
            }
            self.tick_work_s.push((self.commander.stage(), t0.elapsed().as_secs_f64()));
            std::mem::swap(&mut self.last_sent, &mut self.commands);
            for (i, bytes) in encoded {
                if self.silent[i] {
                    continue;
                }
                self.nodes[i].on_datagram(self.now_s, LinkKind::Offboard, GCS, &bytes, &mut self.out);
                self.collect(i);
            }
            result = Some(step);
        }
        for i in 0..self.nodes.len() {
            self.nodes[i].step(self.now_s, self.dt_s);
            self.ever_armed[i] |= self.nodes[i].autopilot.armed();
        }
        self.now_s += self.dt_s;
        for i in 0..self.nodes.len() {
            self.nodes[i].telemetry(self.now_s, &mut self.out);
            self.collect(i);
        }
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
