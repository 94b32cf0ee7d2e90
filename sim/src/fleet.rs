//! `quadform sim`: many simulated vehicles, each its own MAVLink endpoint, in real time.
//!
//! The shell around [`VehicleNode`]s. It binds two UDP sockets per vehicle (the port plan of
//! [`PortPlan`], ArduPilot SITL's for a vehicle whose autopilot is `ardupilot`:
//! [`PortPlan::vehicle_for`]), receives on a small tokio runtime in a second thread (one task per socket, so
//! an idle socket costs nothing), sends from a third (the send syscalls are most of the work,
//! and on a 2-core machine they belong on the other core), and runs the physics on this thread
//! at a fixed 1 kHz paced against the wall clock (scaled by the speed factor): each tick drains
//! what arrived, steps every vehicle's autopilot and physics, and hands what is due to the
//! sending thread. Simulated time, not the wall
//! clock, drives every timestamp, so a vehicle behaves the same at any speed factor.
//!
//! A tick *meets its deadline* when it has finished before its slot in wall time ends; the
//! report counts them, which is how real-time operation is measured (docs/performance.md).
//! The loop may run up to [`LEAD`] (5 ms) ahead of the wall clock, so that a late wake-up from
//! `sleep` does not make the following ticks miss their slots.
//!
//! With [`FleetOptions::link`] set, every vehicle's traffic is impaired on the physics thread,
//! on simulated time (`link/impair.rs`): a datagram that arrives is submitted to the vehicle's
//! uplink impairment and handed to the vehicle at the first tick it is due; every frame the
//! vehicle sends is submitted to its downlink impairment before the sending thread packs what
//! is due into datagrams (so the unit impaired is the frame as the vehicle sent it, one
//! datagram each before packing). Both links (offboard and ground station) share a vehicle's
//! two streams: a ground station sees the same radio as the commander.
//!
//! With [`FleetOptions::realtime`] (the default), the physics loop and the two datagram threads
//! run under `SCHED_FIFO` when the machine permits it ([`crate::realtime`]): physics above the
//! receiving thread above the sending one, so that a browser or a compiler on the same cores
//! cannot delay a tick, and a sender with more to send than a core can (1,000 vehicles at PX4's
//! default rates) cannot keep the commands from being received. Such a sender drops the
//! streamed telemetry that has waited longer than [`MAX_SEND_LAG`] (never a reply) and rests
//! [`SEND_REST`] in every [`SEND_MAX_BUSY`]; the report counts the frames it dropped.
//!
//! An [`Observer`] ([`run_observed`]) is handed the vehicles, borrowed, every so many ticks,
//! on the physics thread, after the tick's telemetry: how `quadform sim --view` sees them
//! without this crate knowing of any web server. It is an `Option` checked once a tick, so a run
//! without one costs a branch; an observer must return quickly (copy what it needs and hand it
//! on without waiting), since the physics thread waits for it.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::handoff::Handoff;
use crate::link::impair::{Direction, Impairment, LinkImpairment, LinkStats};
use crate::link::{LinkKind, Outgoing, PortPlan, VehicleNode};
use crate::realtime::{self, Loop};
use crate::refusal;
use crate::stack::FlightStack;

/// How far the physics may run ahead of the wall clock. An inbound message is applied at most
/// one tick plus this much later than it would be with exact pacing.
const LEAD: Duration = Duration::from_millis(5);

/// The longest the physics loop runs without sleeping when it cannot keep up, and how long it
/// then rests: under real-time scheduling a loop that never sleeps would hold its core (up to
/// the kernel's 95 % throttle) against the datagram threads and the commander.
const MAX_BUSY: Duration = Duration::from_millis(50);
const REST: Duration = Duration::from_micros(500);

/// The same for the sending thread, whose work (the send syscalls) can exceed a core: 2 ms of
/// every 22 leaves 9 % of its core to others, more than the kernel's real-time throttling
/// reserves (5 %), so that the throttle, which would stop the physics loop with it, never
/// engages.
const SEND_MAX_BUSY: Duration = Duration::from_millis(20);
const SEND_REST: Duration = Duration::from_millis(2);

/// How to run a fleet.
#[derive(Clone, Copy, Debug)]
pub struct FleetOptions {
    /// The port plan (network 0's; network `k`'s adds `network_port_offset · k`).
    pub ports: PortPlan,
    /// How far apart the networks' port plans are ([`crate::link::NETWORK_PORT_OFFSET`]).
    pub network_port_offset: u16,
    /// Simulated seconds per wall-clock second (1 = real time).
    pub speed_factor: f64,
    /// Stop after this much simulated time (None: until stopped).
    pub duration_s: Option<f64>,
    /// Physics step, s.
    pub physics_dt_s: f64,
    /// Stop on Ctrl-C (not when embedded in a commander that lands the vehicles first).
    pub handle_ctrl_c: bool,
    /// Impair every vehicle's links (nothing, by default).
    pub link: LinkImpairment,
    /// Run the physics loop and the datagram threads under real-time scheduling when the
    /// machine permits it ([`crate::realtime`]; on by default).
    pub realtime: bool,
}

impl Default for FleetOptions {
    fn default() -> Self {
        Self {
            ports: PortPlan::default(),
            network_port_offset: crate::link::NETWORK_PORT_OFFSET,
            speed_factor: 1.0,
            duration_s: None,
            physics_dt_s: 0.001,
            handle_ctrl_c: true,
            link: LinkImpairment::default(),
            realtime: true,
        }
    }
}

/// What a run did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FleetReport {
    /// Vehicles flown.
    pub vehicles: usize,
    /// Physics ticks run.
    pub ticks: u64,
    /// Ticks that finished within their wall-clock slot.
    pub ticks_on_time: u64,
    /// The latest a tick finished after its slot, s.
    pub worst_lateness_s: f64,
    /// Simulated time reached, s.
    pub sim_time_s: f64,
    /// Wall time, s.
    pub wall_time_s: f64,
    /// CPU time this process used (user + system), s, where the OS tells it.
    pub cpu_time_s: Option<f64>,
    /// Frames received and decoded.
    pub frames_in: u64,
    /// Frames or byte runs received that did not decode.
    pub dropped_in: u64,
    /// Frames received that the signature check refused (signing on), by kind.
    pub refused_in: crate::link::signing::Refusals,
    /// Frames sent.
    pub frames_out: u64,
    /// Datagrams sent (several frames each, where a vehicle's frames of one step go to one
    /// place).
    pub datagrams_out: u64,
    /// Datagrams the OS refused to send.
    pub send_errors: u64,
    /// Frames the sending thread dropped because it had fallen more than [`MAX_SEND_LAG`]
    /// behind (more telemetry than the machine can send; PX4 drops what its transmit buffer
    /// has no room for in the same way).
    pub shed_frames: u64,
    /// Streamed frames withheld from a default remote that refuses them (nobody listens there:
    /// [`crate::refusal`]; its heartbeat still goes).
    pub withheld_frames: u64,
    /// What the link impairment did, summed over the vehicles (None: not impaired).
    pub link: Option<LinkStats>,
}

impl FleetReport {
    /// Fraction of ticks that met their deadline.
    pub fn on_time_fraction(&self) -> f64 {
        if self.ticks == 0 {
            1.0
        } else {
            self.ticks_on_time as f64 / self.ticks as f64
        }
    }
}

#[derive(Clone)]
struct Arrival {
    vehicle: usize,
    link: LinkKind,
    from: SocketAddr,
    bytes: Vec<u8>,
}

struct Sockets {
    offboard: UdpSocket,
    gcs: UdpSocket,
    offboard_remote: SocketAddr,
    gcs_remote: SocketAddr,
}

impl Sockets {
    /// The socket and default remote of `link`.
    fn link(&self, link: LinkKind) -> (&UdpSocket, SocketAddr) {
        match link {
            LinkKind::Offboard => (&self.offboard, self.offboard_remote),
            LinkKind::Gcs => (&self.gcs, self.gcs_remote),
        }
    }
}

/// Link `link` of vehicle `vehicle`'s index in [`refusal::Quiet`].
fn link_index(vehicle: usize, link: LinkKind) -> usize {
    2 * vehicle + usize::from(link == LinkKind::Gcs)
}

/// Bind every vehicle's sockets (vehicle `i` at `ports[i]`); a port that is taken is reported
/// with the vehicle and the port.
fn bind(
    ports: &[crate::link::port_plan::VehiclePorts],
    nodes: &[VehicleNode],
) -> Result<Vec<(Sockets, UdpSocket, UdpSocket)>, String> {
    let mut out = Vec::with_capacity(ports.len());
    for (i, (p, node)) in ports.iter().zip(nodes).enumerate() {
        let name = if node.network == 0 {
            format!("vehicle {}", i + 1)
        } else {
            format!("vehicle {} (system {} of network {})", i + 1, node.system_id, node.network)
        };
        let open = |addr: SocketAddr, what: &str| {
            UdpSocket::bind(addr).map_err(|e| {
                format!("{name} cannot bind its {what} port {addr}: {e} (is another simulator or PX4 running? move the ports with --offboard-bind-base / --gcs-bind-base)")
            })
        };
        let offboard = open(p.offboard_bind, "offboard")?;
        let gcs = open(p.gcs_bind, "ground-station")?;
        let recv_offboard = offboard.try_clone().map_err(|e| e.to_string())?;
        let recv_gcs = gcs.try_clone().map_err(|e| e.to_string())?;
        out.push((
            Sockets { offboard, gcs, offboard_remote: p.offboard_remote, gcs_remote: p.gcs_remote },
            recv_offboard,
            recv_gcs,
        ));
    }
    Ok(out)
}

/// Something that looks at the vehicles while they fly: called on the physics thread every
/// `every_ticks` physics ticks (and on the first), after the tick's step and telemetry, with the
/// simulated time and the vehicles, borrowed.
pub struct Observer<'a> {
    /// Physics ticks between two calls (0 is taken as 1).
    pub every_ticks: u64,
    /// `(simulated time s, the vehicles)`; it must not block.
    pub observe: &'a mut dyn FnMut(f64, &[VehicleNode]),
}

/// Run `nodes` until `stop` is set or the duration has passed.
pub fn run(nodes: Vec<VehicleNode>, options: FleetOptions, stop: Arc<AtomicBool>) -> Result<FleetReport, String> {
    run_observed(nodes, options, stop, None)
}

/// [`run`], with `observer` shown the vehicles as they fly.
pub fn run_observed(
    mut nodes: Vec<VehicleNode>,
    options: FleetOptions,
    stop: Arc<AtomicBool>,
    mut observer: Option<Observer<'_>>,
) -> Result<FleetReport, String> {
    let n = nodes.len();
    // Each vehicle binds by its own stack's plan (ArduPilot SITL's for `ardupilot`), on its
    // network's ports.
    let members: Vec<(u16, FlightStack)> = nodes.iter().map(|v| (v.network, v.stack())).collect();
    let ports = crate::link::fleet_ports(&options.ports, options.network_port_offset, &members)?;
    if !(options.speed_factor.is_finite() && options.speed_factor > 0.0) {
        return Err(format!("--speed-factor must be a positive number, got {}", options.speed_factor));
    }
    let bound = bind(&ports, &nodes)?;
    let arrivals = Arc::new(Handoff::<Arrival>::new());
    let tx = arrivals.clone();
    let mut sockets = Vec::with_capacity(n);
    let mut receivers = Vec::with_capacity(2 * n);
    for (i, (s, ro, rg)) in bound.into_iter().enumerate() {
        sockets.push(s);
        receivers.push((i, LinkKind::Offboard, ro));
        receivers.push((i, LinkKind::Gcs, rg));
    }
    let remotes: Vec<(SocketAddr, SocketAddr)> = sockets.iter().map(|s| (s.offboard_remote, s.gcs_remote)).collect();
    let capable = sockets
        .iter()
        .flat_map(|s| [refusal::report_refusals(&s.offboard), refusal::report_refusals(&s.gcs)])
        .collect();
    let quiet = refusal::Quiet::new(capable);
    let heard = quiet.heard();
    let outbox = Arc::new(Handoff::<(Instant, Vec<Datagram>)>::new());
    let batch_rx = outbox.clone();
    let sender_thread = std::thread::Builder::new()
        .name("quadform-sim-tx".into())
        .spawn(move || {
            realtime::promote_if(options.realtime, Loop::Datagrams);
            transmit(sockets, batch_rx, quiet)
        })
        .map_err(|e| format!("cannot start the sending thread: {e}"))?;
    let stop_rx = stop.clone();
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    let greeted = Greeted { remotes: remotes.clone(), heard };
    let receiver_thread = std::thread::Builder::new()
        .name("quadform-sim-rx".into())
        .spawn(move || {
            realtime::promote_if(options.realtime, Loop::Inbound);
            receive(receivers, tx, stop_rx, ready_tx, options.handle_ctrl_c, greeted)
        })
        .map_err(|e| format!("cannot start the receiver thread: {e}"))?;
    // The clock starts once every socket is being listened to (registering 510 sockets takes a
    // while, and it should not count against the first ticks).
    let _ = ready_rx.recv_timeout(Duration::from_secs(10));

    // This thread is the physics loop from here on; it goes back to normal when `run` returns.
    let _realtime = realtime::scoped(options.realtime, Loop::Physics);
    tracing::info!(vehicles = n, speed = options.speed_factor, "simulator running");
    let dt = options.physics_dt_s;
    let wall_dt = Duration::from_secs_f64(dt / options.speed_factor);
    let started = Instant::now();
    let cpu0 = process_cpu_time_s();
    let mut report = FleetReport { vehicles: n, ..FleetReport::default() };
    let mut out: Vec<Outgoing> = Vec::with_capacity(4096);
    let mut tick: u64 = 0;
    let mut next_log_s = 10.0;
    let mut impaired = (!options.link.is_none()).then(|| Impaired {
        uplink: (0..n).map(|i| options.link.for_vehicle(i, Direction::Uplink)).collect(),
        downlink: (0..n).map(|i| options.link.for_vehicle(i, Direction::Downlink)).collect(),
        arrivals: Vec::new(),
        staged: Vec::new(),
    });
    let mut deadline = started;
    let mut rested = started;
    // What the receiving thread handed over, and the batches the sending thread has not taken
    // yet: the handoffs are only ever tried, never waited on (handoff.rs).
    let mut inbox: Vec<Arrival> = Vec::new();
    let mut unsent: Vec<(Instant, Vec<Datagram>)> = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        let now_s = tick as f64 * dt;
        if options.duration_s.is_some_and(|d| now_s >= d - 1e-9) {
            break;
        }
        let mut batch = Vec::with_capacity(256);
        let mut deliver = |a: Arrival, out: &mut Vec<Outgoing>, batch: &mut Vec<Datagram>| {
            if let Some(node) = nodes.get_mut(a.vehicle) {
                node.on_datagram(now_s, a.link, a.from, &a.bytes, out);
                address(a.vehicle, &remotes, node, out, batch, false);
            }
        };
        match &mut impaired {
            None => {
                arrivals.try_take_all(&mut inbox);
                for a in inbox.drain(..) {
                    deliver(a, &mut out, &mut batch);
                }
            }
            Some(imp) => {
                arrivals.try_take_all(&mut inbox);
                for a in inbox.drain(..) {
                    if let Some(up) = imp.uplink.get_mut(a.vehicle) {
                        up.submit(now_s, a);
                    }
                }
                for up in &mut imp.uplink {
                    up.drain_due(now_s, &mut imp.arrivals);
                    for a in imp.arrivals.drain(..) {
                        deliver(a, &mut out, &mut batch);
                    }
                }
            }
        }
        for node in &mut nodes {
            node.step(now_s, dt);
        }
        tick += 1;
        let now_s = tick as f64 * dt;
        for (i, node) in nodes.iter_mut().enumerate() {
            node.telemetry(now_s, &mut out);
            address(i, &remotes, node, &mut out, &mut batch, true);
        }
        if let Some(o) = &mut observer {
            if (tick - 1).is_multiple_of(o.every_ticks.max(1)) {
                (o.observe)(now_s, &nodes);
            }
        }
        if let Some(imp) = &mut impaired {
            for d in batch.drain(..) {
                if let Some(down) = imp.downlink.get_mut(d.vehicle) {
                    down.submit(now_s, d);
                }
            }
            // Vehicle by vehicle, so that the sender still packs each vehicle's frames together.
            for down in &mut imp.downlink {
                down.drain_due(now_s, &mut imp.staged);
                batch.append(&mut imp.staged);
            }
        }
        if !batch.is_empty() {
            unsent.push((Instant::now(), batch));
        }
        if sender_thread.is_finished() {
            return Err("the sending thread stopped".to_string());
        }
        outbox.try_push_all(&mut unsent);
        report.ticks = tick;
        deadline += wall_dt;
        let now = Instant::now();
        if now <= deadline {
            report.ticks_on_time += 1;
            // Run up to LEAD ahead of the wall clock: a late wake-up (on a shared VM the 99.9th
            // percentile is over a millisecond) then eats into the lead, not into the next slot.
            if let Some(wait) = (deadline - now).checked_sub(LEAD) {
                std::thread::sleep(wait);
                rested = now;
            }
        } else {
            report.worst_lateness_s = report.worst_lateness_s.max((now - deadline).as_secs_f64());
            if now - rested > MAX_BUSY {
                // Behind for a while (more vehicles or more speed than the machine has): rest a
                // moment anyway, so that a real-time loop never starves the threads it feeds.
                std::thread::sleep(REST);
                rested = Instant::now();
            }
            if now - deadline > Duration::from_millis(100) {
                // Far behind (a suspended process, an overloaded machine): re-anchor rather than
                // run flat out to catch up.
                deadline = now;
            }
        }
        if now_s >= next_log_s {
            next_log_s += 10.0;
            tracing::info!(
                sim_s = now_s,
                on_time = format!("{:.3} %", 100.0 * report.on_time_fraction()),
                worst_late_ms = report.worst_lateness_s * 1e3,
                "simulator"
            );
        }
    }
    stop.store(true, Ordering::Relaxed);
    let _ = receiver_thread.join();
    outbox.push_all(&mut unsent);
    outbox.close();
    let sent = sender_thread.join().unwrap_or_default();
    report.send_errors = sent.errors;
    report.datagrams_out = sent.datagrams;
    report.shed_frames = sent.shed_frames;
    report.withheld_frames = sent.withheld_frames;
    report.sim_time_s = tick as f64 * dt;
    report.wall_time_s = started.elapsed().as_secs_f64();
    report.cpu_time_s = match (cpu0, process_cpu_time_s()) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    report.link = impaired.as_ref().map(|imp| {
        let mut stats = LinkStats::default();
        imp.uplink.iter().for_each(|u| stats.uplink.add(&u.stats()));
        imp.downlink.iter().for_each(|d| stats.downlink.add(&d.stats()));
        stats
    });
    for node in &nodes {
        report.frames_in += node.stats.frames_in;
        report.dropped_in += node.stats.dropped_in;
        report.refused_in.add(node.stats.refused);
        report.frames_out += node.stats.frames_out;
    }
    Ok(report)
}

/// Every vehicle's links, impaired both ways, and the buffers that move what is due.
struct Impaired {
    uplink: Vec<Impairment<Arrival>>,
    downlink: Vec<Impairment<Datagram>>,
    arrivals: Vec<Arrival>,
    staged: Vec<Datagram>,
}

/// One datagram for the sending thread.
#[derive(Clone)]
struct Datagram {
    vehicle: usize,
    link: LinkKind,
    to: SocketAddr,
    bytes: Vec<u8>,
    /// Streamed telemetry (the next sample replaces it), not a reply to a request: only
    /// these are dropped by a sender that is behind.
    stream: bool,
}

/// Move one vehicle's frames from `out` into `batch`, resolving where each goes: a frame for
/// "everyone on the link" goes to the link's default remote and to the last peer that talked
/// to it, if that is someone else. `stream`: the frames are the vehicle's streamed telemetry
/// (not replies to what arrived).
fn address(
    vehicle: usize,
    remotes: &[(SocketAddr, SocketAddr)],
    node: &VehicleNode,
    out: &mut Vec<Outgoing>,
    batch: &mut Vec<Datagram>,
    stream: bool,
) {
    let (offboard_remote, gcs_remote) = remotes[vehicle];
    for o in out.drain(..) {
        let remote = match o.link {
            LinkKind::Offboard => offboard_remote,
            LinkKind::Gcs => gcs_remote,
        };
        match o.to {
            Some(to) => batch.push(Datagram { vehicle, link: o.link, to, bytes: o.bytes, stream }),
            None => {
                if let Some(peer) = node.peer(o.link).filter(|p| *p != remote) {
                    batch.push(Datagram { vehicle, link: o.link, to: peer, bytes: o.bytes.clone(), stream });
                }
                batch.push(Datagram { vehicle, link: o.link, to: remote, bytes: o.bytes, stream });
            }
        }
    }
}

/// The largest datagram the sender builds by packing frames, bytes: under any Ethernet MTU.
pub const MAX_DATAGRAM_BYTES: usize = 1400;

/// A step's streamed telemetry that reaches the sending thread later than this after the
/// physics made it is dropped (replies to requests are not): telemetry that late is worth less
/// than the time to send it, and a sender that cannot keep up must not build a queue without
/// end (at 1,000 vehicles at PX4's default rates it could not: docs/performance.md).
pub const MAX_SEND_LAG: Duration = Duration::from_millis(50);

/// A sender that is behind still sends a link's streamed message when the link has not sent
/// that message for this long: shedding whole steps is not fair (which vehicles' frames fall in the steps
/// shed follows the vehicles' phases, and at 1,000 vehicles the same few dozen lost every
/// sample for seconds while the rest lost a few), and a commander that gets a sample from
/// every vehicle at least this often can still fly them all.
pub const MAX_STREAM_GAP: Duration = Duration::from_millis(80);

/// ... unless the step is this late: then its telemetry is worth nothing to anyone (a
/// commander takes a sample this old for stale) and sending it only keeps the sender behind.
pub const MAX_FAIR_LAG: Duration = Duration::from_millis(150);

/// What the sending thread did.
#[derive(Clone, Copy, Debug, Default)]
struct Sent {
    datagrams: u64,
    errors: u64,
    shed_frames: u64,
    withheld_frames: u64,
}

/// Send `d` on its vehicle's socket, keeping `quiet` (its link's refusals) up to date: a send
/// the kernel fails for an earlier datagram's refusal (`IP_RECVERR` reports it on the next
/// call) reads the error and is tried once more; a probe (to a quiet link's default remote)
/// is followed by a read of the errors, which on loopback are there at once.
fn send_one(sockets: &[Sockets], quiet: &mut refusal::Quiet, d: &Datagram, sent: &mut Sent) {
    let Some(s) = sockets.get(d.vehicle) else { return };
    let (socket, default) = s.link(d.link);
    let k = link_index(d.vehicle, d.link);
    let probe = d.to == default && quiet.is_quiet(k, Instant::now());
    sent.datagrams += 1;
    let mut result = socket.send_to(&d.bytes, d.to);
    if result.as_ref().is_err_and(|e| e.kind() == std::io::ErrorKind::ConnectionRefused) {
        refusal::read_errors(quiet, k, socket, default, Instant::now());
        result = socket.send_to(&d.bytes, d.to);
    }
    // Nobody listening is normal for a simulator (ICMP refusals): not an error.
    if let Err(e) = result {
        if e.kind() != std::io::ErrorKind::ConnectionRefused {
            sent.errors += 1;
        }
    }
    if probe && !refusal::read_errors(quiet, k, socket, default, Instant::now()) {
        quiet.answered(k);
    }
}

/// The sending thread: the syscalls of a tick's datagrams run on the other core, so the
/// physics thread keeps its slack. A vehicle's frames of one step for the same destination go
/// out packed in one datagram (up to [`MAX_DATAGRAM_BYTES`]), as mavlink-router packs them:
/// MAVLink is a byte stream, every client parses several frames from one datagram, and a
/// 255-vehicle swarm's syscalls are the simulator's largest cost (the streams of a link share
/// one time grid so that a step holds several: `link/telemetry.rs`). A step's datagrams that
/// come later than [`MAX_SEND_LAG`] are dropped and counted, and a sender that has been busy
/// for [`SEND_MAX_BUSY`] rests [`SEND_REST`], as the physics loop does, so that under
/// real-time scheduling it never holds its core.
fn transmit(sockets: Vec<Sockets>, batches: Arc<Handoff<(Instant, Vec<Datagram>)>>, mut quiet: refusal::Quiet) -> Sent {
    let mut sent = Sent::default();
    let mut open: Vec<Datagram> = Vec::new();
    // When each link (`link_index`) last sent each message it streams.
    let mut streamed: Vec<Vec<(u32, Instant)>> = vec![Vec::new(); 2 * sockets.len()];
    // When the sender last found its queue empty: it has been busy since.
    let mut idle_at = Instant::now();
    let mut taken: std::collections::VecDeque<(Instant, Vec<Datagram>)> = Default::default();
    let mut handed: Vec<(Instant, Vec<Datagram>)> = Vec::new();
    loop {
        if taken.is_empty() {
            if !batches.try_take_all(&mut handed) || handed.is_empty() {
                // Nothing there (or the physics loop is handing over): wait for it.
                if !batches.take_all_wait(&mut handed, Duration::from_millis(20)) {
                    break;
                }
                idle_at = Instant::now();
            }
            taken.extend(handed.drain(..));
        }
        let Some((made, batch)) = taken.pop_front() else { continue };
        if idle_at.elapsed() > SEND_MAX_BUSY {
            std::thread::sleep(SEND_REST);
            idle_at = Instant::now();
        }
        // Behind: the step's telemetry is dropped (the next sample replaces it); its replies
        // (acknowledgements, parameters, the origin) are sent, late, since someone waits for them.
        let lag = made.elapsed();
        let late = lag > MAX_SEND_LAG;
        let hopeless = lag > MAX_FAIR_LAG;
        let now = Instant::now();
        if quiet.sweep_due(now) {
            for (i, s) in sockets.iter().enumerate() {
                for link in [LinkKind::Offboard, LinkKind::Gcs] {
                    let (socket, default) = s.link(link);
                    let k = link_index(i, link);
                    if quiet.capable(k) {
                        refusal::read_errors(&mut quiet, k, socket, default, now);
                    }
                }
            }
        }
        for d in batch {
            let k = link_index(d.vehicle, d.link);
            // Only the periodic streams are withheld: a heartbeat (the probe) and an event
            // (STATUSTEXT "offboard lost", a mode change's) always go.
            if d.stream
                && sockets.get(d.vehicle).is_some_and(|s| s.link(d.link).1 == d.to)
                && quiet.is_quiet(k, now)
                && is_periodic(message_id(&d.bytes))
            {
                sent.withheld_frames += frames_in(&d.bytes);
                continue;
            }
            if d.stream {
                // One frame (the sender packs them below): shed if late and its message went out
                // on this link less than MAX_STREAM_GAP ago.
                let Some(last) = streamed.get_mut(k) else { continue };
                let id = message_id(&d.bytes);
                let at = match last.iter().position(|(m, _)| *m == id) {
                    Some(at) => at,
                    None => {
                        last.push((id, now.checked_sub(MAX_STREAM_GAP).unwrap_or(now)));
                        last.len() - 1
                    }
                };
                if hopeless || (late && now.duration_since(last[at].1) < MAX_STREAM_GAP) {
                    sent.shed_frames += frames_in(&d.bytes);
                    continue;
                }
                last[at].1 = now;
            }
            if open.first().is_some_and(|o| o.vehicle != d.vehicle) {
                open.drain(..).for_each(|o| send_one(&sockets, &mut quiet, &o, &mut sent));
            }
            match open.iter_mut().find(|o| o.link == d.link && o.to == d.to) {
                Some(o) if o.bytes.len() + d.bytes.len() <= MAX_DATAGRAM_BYTES => o.bytes.extend_from_slice(&d.bytes),
                Some(o) => send_one(&sockets, &mut quiet, &std::mem::replace(o, d), &mut sent),
                None => open.push(d),
            }
        }
        open.drain(..).for_each(|o| send_one(&sockets, &mut quiet, &o, &mut sent));
    }
    sent
}

/// What the receiving thread needs to tell the sender that a default remote is there: each
/// vehicle's (offboard, ground-station) default remote and the flags to set.
struct Greeted {
    remotes: Vec<(SocketAddr, SocketAddr)>,
    heard: Arc<Vec<std::sync::atomic::AtomicBool>>,
}

/// A message the vehicle streams periodically (not the heartbeat): what a quiet link withholds.
fn is_periodic(id: u32) -> bool {
    id != 0 && crate::link::telemetry::STREAMABLE.contains(&id)
}

/// The message id of the frame `bytes` starts with (0 if it is not one).
fn message_id(bytes: &[u8]) -> u32 {
    match bytes {
        [0xFD, _, _, _, _, _, _, a, b, c, ..] => u32::from_le_bytes([*a, *b, *c, 0]),
        [0xFE, _, _, _, _, id, ..] => u32::from(*id),
        _ => 0,
    }
}

/// The MAVLink frames in `bytes` (one datagram's worth, packed), counted by their headers.
fn frames_in(bytes: &[u8]) -> u64 {
    let (mut n, mut at) = (0, 0);
    while at + 2 <= bytes.len() {
        let len = match bytes[at] {
            0xFD => {
                12 + usize::from(bytes[at + 1]) + if bytes.get(at + 2).is_some_and(|f| f & 1 == 1) { 13 } else { 0 }
            }
            0xFE => 8 + usize::from(bytes[at + 1]),
            _ => break,
        };
        n += 1;
        at += len;
    }
    n.max(1)
}

/// The receiving thread: every socket in one `mio` poll, each readable socket read until it is
/// empty, its datagrams forwarded to the physics thread.
///
/// After a wake-up that found datagrams it rests [`RECEIVE_BATCH`] before it polls again, so
/// that what arrives meanwhile (a commander's tick sends a setpoint to every vehicle in one
/// burst) is read in one wake-up: the physics thread takes arrivals once a millisecond anyway,
/// and at 1,000 vehicles a wake-up per datagram (50,000 a second, each a context switch) was a
/// tenth of the machine (docs/performance.md). The rest is a sleep, never a spin.
fn receive(
    sockets: Vec<(usize, LinkKind, UdpSocket)>,
    tx: Arc<Handoff<Arrival>>,
    stop: Arc<AtomicBool>,
    ready: mpsc::Sender<()>,
    handle_ctrl_c: bool,
    greeted: Greeted,
) {
    if handle_ctrl_c {
        let stop = stop.clone();
        let spawned = std::thread::Builder::new().name("quadform-sim-ctrl-c".into()).spawn(move || {
            let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_io().enable_time().build() else {
                return;
            };
            rt.block_on(async move {
                loop {
                    tokio::select! {
                        r = tokio::signal::ctrl_c() => {
                            if r.is_ok() {
                                tracing::info!("Ctrl-C: stopping the simulator");
                                stop.store(true, Ordering::Relaxed);
                            }
                            break;
                        }
                        _ = tokio::time::sleep(Duration::from_millis(50)) => {
                            if stop.load(Ordering::Relaxed) { break; }
                        }
                    }
                }
            });
        });
        if let Err(e) = spawned {
            tracing::warn!("cannot watch for Ctrl-C: {e}");
        }
    }
    let mut poll = match mio::Poll::new() {
        Ok(p) => p,
        Err(e) => {
            tracing::error!("cannot start the receiver's poll: {e}");
            stop.store(true, Ordering::Relaxed);
            return;
        }
    };
    let mut links = Vec::with_capacity(sockets.len());
    for (vehicle, link, socket) in sockets {
        if socket.set_nonblocking(true).is_err() {
            continue;
        }
        let mut socket = mio::net::UdpSocket::from_std(socket);
        // Readable interest only: the sending thread sends on the same socket.
        if poll.registry().register(&mut socket, mio::Token(links.len()), mio::Interest::READABLE).is_err() {
            continue;
        }
        let default = greeted.remotes.get(vehicle).map(|r| if link == LinkKind::Offboard { r.0 } else { r.1 });
        links.push((vehicle, link, socket, default));
    }
    let _ = ready.send(());
    let mut events = mio::Events::with_capacity(1024);
    let mut buf = vec![0u8; 65536];
    let mut arrived: Vec<Arrival> = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        if poll.poll(&mut events, Some(Duration::from_millis(20))).is_err() {
            // Interrupted by a signal, and the like: poll again.
            continue;
        }
        let mut any = false;
        for event in events.iter() {
            let Some((vehicle, link, socket, default)) = links.get(event.token().0) else { continue };
            // Edge-triggered: read until the socket is empty (or errs again and again).
            let mut errors = 0;
            while errors < 8 {
                match socket.recv_from(&mut buf) {
                    Ok((len, from)) => {
                        any = true;
                        if Some(from) == *default {
                            if let Some(h) = greeted.heard.get(link_index(*vehicle, *link)) {
                                h.store(true, Ordering::Relaxed);
                            }
                        }
                        arrived.push(Arrival { vehicle: *vehicle, link: *link, from, bytes: buf[..len].to_vec() });
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    // ICMP port-unreachable from an earlier send, and the like: keep reading.
                    Err(_) => errors += 1,
                }
            }
        }
        // One handoff per wake-up (the physics loop takes them at its next tick anyway).
        tx.push_all(&mut arrived);
        if any {
            std::thread::sleep(RECEIVE_BATCH);
        }
    }
}

/// How long the receiving thread rests after a wake-up that found datagrams (see [`receive`]).
pub const RECEIVE_BATCH: Duration = Duration::from_micros(500);

/// The MAVLink signing timestamp now, by the wall clock (10 µs units since 2015-01-01): the
/// epoch a signing vehicle's simulated time counts from, and the commander's signing clock.
pub fn wall_signing_timestamp() -> u64 {
    let unix_s = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    crate::link::signing::timestamp_10us(unix_s)
}

/// User + system CPU time of this process, s (Linux `/proc/self/stat`, 100 ticks per second).
fn process_cpu_time_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA};

    #[test]
    fn the_frames_of_a_packed_datagram_are_counted_by_their_headers() {
        let header = mavlink::MavHeader { system_id: 3, component_id: 1, sequence: 0 };
        let mut bytes = Vec::new();
        for _ in 0..3 {
            crate::link::codec::encode(header, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()), &mut bytes);
        }
        assert_eq!(frames_in(&bytes), 3);
        // A torn tail or bytes that are not MAVLink count as one (the datagram was sent).
        assert_eq!(frames_in(&bytes[..bytes.len() - 3]), 3);
        assert_eq!(frames_in(b"hello"), 1);
        assert_eq!(frames_in(&[]), 1);
    }
}
