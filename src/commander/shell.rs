//! `quadform fly`: the async shell that flies a mission's vehicles over MAVLink.
//!
//! One tokio task per UDP socket receives and decodes; the main task runs the flight sequence
//! on a fixed-rate tick (the mission's control rate): route what arrived to each vehicle's
//! [`VehicleSession`], advance the sequence (preflight → stream → OFFBOARD → arm → fly → land),
//! run the control core ([`FormationController::tick`], the same as `simulate`) on the
//! freshest telemetry, and send each vehicle its `SET_ATTITUDE_TARGET`. A refusal or a lost
//! vehicle aborts safely: every vehicle that is airborne is told to land.
//!
//! With a signing key (`--signing-key`) every frame sent is signed (link id: the link's index)
//! on the wall clock's timestamp, and every frame that arrives is checked before it is decoded:
//! unsigned, wrongly signed and replayed telemetry never reaches the flight sequence; it is
//! counted (summary.json `commander.frames_refused`), warned about every 5 s at most, and a
//! vehicle heard only so is named in the preflight error.
//!
//! Without `--connect` the mission's vehicles are started in the embedded simulator (the same
//! code as `quadform sim`) on loopback, and the commander listens on their offboard ports, as it
//! would for PX4 SITL.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::{MavHeader, Message};
use quadform_sim::fleet::{self, FleetOptions};
use quadform_sim::link::codec::{decode_admitted, encode, Inbound};
use quadform_sim::link::impair::{LinkImpairment, LinkStats};
use quadform_sim::link::lenient::UnknownLedger;
use quadform_sim::link::signing::{RefusalLog, Refusals, SecretKey, Signing};
use quadform_sim::link::{GeoPoint, PortPlan};
use quadform_sim::realtime::{self, Loop};

use super::embedded::mission_nodes;
use super::flight::{Commander, CommanderConfig, Flight, Step, AGENT_COMPONENT};
use super::link::{Endpoint, Links, NetPeer, Peer, Received};
use super::networks::NetworkEndpoint;
use super::status::StatusView;
use crate::mission::Mission;
use crate::record::tlog::TlogWriter;

/// How to fly.
#[derive(Clone, Debug)]
pub struct FlyOptions {
    /// The port plan of the vehicles (and of the embedded simulator).
    pub ports: PortPlan,
    /// Start the mission's vehicles in the embedded simulator.
    pub embedded: bool,
    /// Print nothing but errors.
    pub quiet: bool,
    /// Record every datagram sent and received as a .tlog here.
    pub log: Option<std::path::PathBuf>,
    /// Timeouts of the sequence.
    pub config: CommanderConfig,
    /// The links to fly over (`--connect`), each with its MAVLink network; empty: listen on
    /// each network's offboard ports by the port plan.
    pub connect: Vec<NetworkEndpoint>,
    /// Network k's port plan is network 0's plus k · this (`--network-port-offset`).
    pub network_port_offset: u16,
    /// The commander's own MAVLink system id (255, as QGroundControl and MAVProxy use).
    pub gcs_system_id: u8,
    /// An agent's swarm network (`quadform agent`): opened after the vehicle links; what the
    /// vehicle links receive is forwarded on every one, with the agent's own heartbeat.
    pub swarm: Vec<Endpoint>,
    /// An agent's agreed start, Unix time, s (its [`super::flight::AgentRole::start_at_s`] is
    /// this in the shell's clock).
    pub start_at_unix_s: Option<f64>,
    /// Sign everything and accept only telemetry signed with this key (the embedded
    /// simulator's vehicles get it too).
    pub signing_key: Option<SecretKey>,
    /// Impair the embedded simulator's links (both of each vehicle's, both ways).
    pub link: LinkImpairment,
    /// Publish the live view's frames here (`--view`; the server is the caller's).
    pub view: Option<crate::view::server::Tap>,
    /// Run the tick (and the embedded simulator's loops) under real-time scheduling when the
    /// machine permits it (`quadform_sim::realtime`; `--no-realtime` turns it off).
    pub realtime: bool,
}

/// The commander's component id: MAV_COMP_ID_MISSIONPLANNER, as ground stations use.
pub const GCS_COMPONENT: u8 = 190;

/// What the shell measured of its own work.
#[derive(Clone, Debug, Default)]
pub struct ShellStats {
    /// Wall time of each control tick of the formation phase (the sequence, the control core,
    /// encoding and sending), s.
    pub tick_s: Vec<f64>,
    /// The CPU time the tick's own thread spent on each of those ticks, s: the tick's own work,
    /// without the time it waited or was preempted (`tick_s` minus this is what the machine
    /// took from it).
    pub tick_cpu_s: Vec<f64>,
    /// Ticks that started more than one period late.
    pub late_ticks: u64,
    /// Whether the tick ran under real-time scheduling (`--no-realtime`, or not permitted: no).
    pub realtime: bool,
    /// Datagrams received and sent.
    pub received: u64,
    /// Datagrams sent.
    pub sent: u64,
    /// Datagrams the links dropped (a full queue, a link down).
    pub dropped: u64,
    /// Frames refused by the signature check (signing on), by kind.
    pub signing_refused: Refusals,
    /// Values heard that the dialect does not define (a newer MAV_TYPE, MAV_RESULT, …), per
    /// sender: the frames were handed on with stand-ins, the numbers are kept here.
    pub unknown_values: UnknownLedger,
}

/// Hand one decoded frame that arrived from `peer` at `at_s` to `commander`, noting (and, when
/// new, logging) the values in it that the dialect does not define. The one receive step of the
/// shell and the in-process runs. A command with an unknown number is not for a commander.
pub fn deliver<P: super::stages::Peer>(
    commander: &mut Commander<P>,
    unknown_values: &mut UnknownLedger,
    at_s: f64,
    peer: P,
    frame: &Inbound,
) {
    let Inbound::Message { header, message, unknown } = frame else { return };
    if !unknown.is_empty() && unknown_values.note(header.system_id, message, unknown) {
        for u in unknown {
            tracing::info!(
                system = header.system_id,
                message = message.message_name(),
                "{} {} is not in this MAVLink dialect: heard with a stand-in, the number kept",
                u.enum_type,
                u.raw
            );
        }
    }
    commander.on_message(at_s, peer, header, message);
}

/// A flight and how it ended.
pub struct Outcome {
    /// What was recorded (also when the flight failed: a user who aborts still wants it).
    pub flight: Flight,
    /// Why the flight failed, if it did.
    pub failure: Option<String>,
    /// The shell's own figures.
    pub stats: ShellStats,
    /// What the embedded simulator's link impairment did (None: not impaired).
    pub link: Option<LinkStats>,
    /// The embedded simulator's own figures (None: external vehicles).
    pub simulator: Option<fleet::FleetReport>,
}

/// Fly `mission`. `stop` asks for a landing (a second request is the caller's to handle).
/// Err only when the flight could not start at all (a socket, the runtime).
pub fn fly(mission: &Mission, options: &FlyOptions, stop: Arc<AtomicBool>) -> Result<Outcome, String> {
    // The stack's own plan (PX4's: `check`; ArduPilot's: its bases + 10·N), on each network.
    let members: Vec<(u16, quadform_sim::FlightStack)> =
        mission.vehicles.iter().map(|v| (v.network, mission.autopilot)).collect();
    quadform_sim::link::fleet_ports(&options.ports, options.network_port_offset, &members)?;
    let fleet_stop = Arc::new(AtomicBool::new(false));
    let fleet = if options.embedded {
        let mut nodes = mission_nodes(mission, GeoPoint::default());
        if let Some(key) = &options.signing_key {
            let epoch = fleet::wall_signing_timestamp();
            nodes = nodes.into_iter().map(|n| n.with_signing(key.clone(), epoch)).collect();
        }
        // The commander handles Ctrl-C (it lands the vehicles); the embedded fleet must not.
        let fleet_options = FleetOptions {
            ports: options.ports,
            network_port_offset: options.network_port_offset,
            handle_ctrl_c: false,
            link: options.link,
            realtime: options.realtime,
            ..FleetOptions::default()
        };
        let s = fleet_stop.clone();
        Some(std::thread::spawn(move || fleet::run(nodes, fleet_options, s)))
    } else {
        None
    };
    // Two workers: the receive tasks run while the control tick works, so that a swarm's
    // telemetry (255 vehicles ≈ 60,000 datagrams/s) never overflows a socket's buffer. The tick
    // itself runs on this thread (`block_on`). All three are real-time when permitted: a
    // browser or a build on the same two cores then cannot make a tick late (the threads they
    // start, the view's server among them, are not: SCHED_RESET_ON_FORK).
    let realtime = options.realtime;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_io()
        .enable_time()
        .on_thread_start(move || {
            realtime::promote_if(realtime, Loop::Commander);
        })
        .build()
        .map_err(|e| format!("cannot start the commander's runtime: {e}"))?;
    let tick_thread = realtime::scoped(realtime, Loop::Commander);
    let mut result = runtime.block_on(run(mission, options, stop));
    if let Ok(outcome) = &mut result {
        outcome.stats.realtime = tick_thread.is_active();
    }
    drop(tick_thread);
    fleet_stop.store(true, Ordering::Relaxed);
    if let Some(f) = fleet {
        match f.join() {
            Ok(Ok(report)) => {
                if let Ok(outcome) = &mut result {
                    outcome.link = report.link;
                    outcome.simulator = Some(report);
                }
            }
            Ok(Err(e)) => return Err(format!("the embedded simulator failed: {e}")),
            Err(_) => return Err("the embedded simulator crashed".to_string()),
        }
    }
    result
}

/// The CPU time the calling thread has used, s (`CLOCK_THREAD_CPUTIME_ID`; NaN if the clock
/// cannot be read). The difference of two readings on one thread is its own work between them,
/// whatever else the machine runs.
pub fn thread_cpu_s() -> f64 {
    let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec through a pointer to a live local.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    if rc == 0 {
        t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
    } else {
        f64::NAN
    }
}

/// One .tlog per network: network `k`'s at index `k`'s place in the mission's networks.
type Tlogs = Vec<TlogWriter<std::io::BufWriter<std::fs::File>>>;

/// Where network `network`'s .tlog goes when the flight's log is `path`: `path` itself for
/// network 0 (and for a mission on one network, whichever it is), else `path` with `.net<k>`
/// before its extension (`flight.tlog` → `flight.net1.tlog`): each an ordinary MAVLink log of
/// one network, which pymavlink and QGroundControl read as they read any.
pub fn tlog_path(path: &std::path::Path, network: u16, one_network: bool) -> std::path::PathBuf {
    if network == 0 || one_network {
        return path.to_path_buf();
    }
    let stem = path.file_stem().map_or_else(|| "flight".into(), |s| s.to_string_lossy().into_owned());
    let name = match path.extension() {
        Some(ext) => format!("{stem}.net{network}.{}", ext.to_string_lossy()),
        None => format!("{stem}.net{network}"),
    };
    path.with_file_name(name)
}

/// Append a datagram of network `networks[k]`'s to its .tlog, if there is one, stamped with
/// the Unix time now.
fn log_datagram(tlogs: &mut Tlogs, k: usize, bytes: &[u8]) {
    if let Some(t) = tlogs.get_mut(k) {
        let unix_us =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64);
        if let Err(e) = t.record_datagram(unix_us, bytes) {
            tracing::warn!("cannot write the log: {e}");
        }
    }
}

/// An agent's swarm network: a task that forwards every datagram from the vehicle links
/// `[0, vehicle_links)` to every swarm peer the moment it arrives (verbatim: signed as the vehicle
/// signed it), and broadcasts what the returned sender is given (the agent's heartbeat); then
/// passes each datagram on to the tick. The swarm peers are the udpout/tcp/serial swarm links'
/// far ends, or, when there are none (a router connects to this agent), whoever has sent to a
/// udpin swarm link (at most 255).
fn forward_to_swarm(
    links: Arc<Links>,
    vehicle_links: usize,
    all_links: usize,
    mut raw: tokio::sync::mpsc::UnboundedReceiver<Received>,
) -> (tokio::sync::mpsc::UnboundedReceiver<Received>, tokio::sync::mpsc::UnboundedSender<Vec<u8>>) {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel::<Received>();
    let (broadcast, mut to_broadcast) = tokio::sync::mpsc::unbounded_channel::<Vec<u8>>();
    tokio::spawn(async move {
        let mut peers: Vec<Peer> = (vehicle_links..all_links).filter_map(|i| links.fixed_peer(i)).collect();
        let learn = peers.is_empty();
        loop {
            tokio::select! {
                r = raw.recv() => {
                    let Some(r) = r else { break };
                    if r.peer.link >= vehicle_links {
                        if learn && r.peer.addr.is_some() && !peers.contains(&r.peer) && peers.len() < 255 {
                            peers.push(r.peer);
                        }
                    } else {
                        for p in &peers {
                            links.send(*p, &r.bytes);
                        }
                    }
                    if tx.send(r).is_err() {
                        break;
                    }
                }
                b = to_broadcast.recv() => {
                    let Some(b) = b else { break };
                    for p in &peers {
                        links.send(*p, &b);
                    }
                }
            }
        }
    });
    (rx, broadcast)
}

/// The links to open, each with its network: `--connect`, or where PX4 SITL (and the embedded
/// simulator) send each network's offboard traffic, 14540 + i capped at 14549 on the port
/// plan's host, plus the network's offset (ArduPilot SITL's 14551 + 10·N for `ardupilot`
/// vehicles): [`super::networks::endpoints`].
pub fn endpoints(options: &FlyOptions, mission: &Mission) -> Result<Vec<NetworkEndpoint>, String> {
    super::networks::endpoints(
        mission,
        &options.ports,
        options.network_port_offset,
        mission.autopilot,
        &options.connect,
    )
}

async fn run(mission: &Mission, options: &FlyOptions, stop: Arc<AtomicBool>) -> Result<Outcome, String> {
    let networked = endpoints(options, mission)?;
    let networks = super::networks::networks_of(mission);
    // Each link's network, as an index into `networks` (for its .tlog) and as the network.
    let link_network: Vec<(usize, u16)> =
        networked.iter().map(|(k, _)| (networks.binary_search(k).unwrap_or(0), *k)).collect();
    let net_peer = |peer: Peer| NetPeer { network: link_network.get(peer.link).map_or(0, |l| l.1), peer };
    let mut endpoints: Vec<Endpoint> = networked.into_iter().map(|(_, e)| e).collect();
    // Links [0, vehicle_links) reach vehicles; the rest are an agent's swarm network.
    let vehicle_links = endpoints.len();
    endpoints.extend(options.swarm.iter().cloned());
    let (tx, raw_rx) = tokio::sync::mpsc::unbounded_channel::<Received>();
    let links = Arc::new(Links::open(&endpoints, tx).await?);
    // An agent forwards its vehicle's traffic as it arrives, not at the next tick: a neighbour
    // predicts its state from when the telemetry reached it, and a tick's wait would be error.
    let (mut rx, swarm) = if vehicle_links < endpoints.len() {
        let (rx, swarm) = forward_to_swarm(links.clone(), vehicle_links, endpoints.len(), raw_rx);
        (rx, Some(swarm))
    } else {
        (raw_rx, None)
    };
    for (i, e) in endpoints.iter().enumerate() {
        tracing::info!(link = i, network = link_network.get(i).map_or(0, |l| l.1), "listening on {e}");
    }
    let hello: Vec<NetPeer> = (0..vehicle_links).filter_map(|i| links.fixed_peer(i)).map(net_peer).collect();
    // Ctrl-C: the first lands every vehicle, a second exits at once (the vehicles then fail safe).
    let ctrl_c_stop = stop.clone();
    tokio::spawn(async move {
        while tokio::signal::ctrl_c().await.is_ok() {
            if ctrl_c_stop.swap(true, Ordering::Relaxed) {
                eprintln!("second Ctrl-C: exiting now; the vehicles fail safe on their own");
                std::process::exit(130);
            }
            eprintln!("Ctrl-C: landing every vehicle (Ctrl-C again to exit at once)");
        }
    });

    let mut tlogs: Tlogs = Vec::new();
    if let Some(path) = &options.log {
        for &k in &networks {
            let p = tlog_path(path, k, networks.len() == 1);
            tlogs.push(TlogWriter::create(&p).map_err(|e| format!("cannot create the log {}: {e}", p.display()))?);
        }
    }
    let mut config = options.config.clone();
    let started = Instant::now();
    if let (Some(role), Some(start_unix_s)) = (&mut config.agent, options.start_at_unix_s) {
        let now_unix_s =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
        role.start_at_s = start_unix_s - now_unix_s;
    }
    let mut commander: Commander<NetPeer> = Commander::new(mission, config, hello);
    let period = Duration::from_secs_f64(1.0 / mission.control_rate_hz);
    let mut interval = tokio::time::interval(period);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut stats = ShellStats::default();
    let mut view = StatusView::new(options.quiet, mission);
    let mut pacer = crate::view::model::Pacer::default();
    let mut frames = Vec::new();
    let mut out = Vec::new();
    let mut bytes = Vec::with_capacity(64);
    let mut wire: Vec<u8> = Vec::new();
    let mut spans = Vec::new();
    let mut sequence: u8 = 0;
    let mut last_tick: Option<Instant> = None;
    let mut signing = options.signing_key.clone().map(|k| Signing::new(k, 0));
    let mut refusal_log = RefusalLog::new(5.0);
    loop {
        interval.tick().await;
        let tick_start = Instant::now();
        let tick_cpu_start = thread_cpu_s();
        if last_tick.is_some_and(|t| tick_start - t > period * 2) {
            stats.late_ticks += 1;
        }
        last_tick = Some(tick_start);
        let now = started.elapsed().as_secs_f64();
        while let Ok(Received { peer, bytes: datagram, at }) = rx.try_recv() {
            let arrived_s = at.saturating_duration_since(started).as_secs_f64();
            stats.received += 1;
            // An agent's swarm links (past the vehicle links) log with network 0's.
            log_datagram(&mut tlogs, link_network.get(peer.link).map_or(0, |l| l.0), &datagram);
            let peer = net_peer(peer);
            frames.clear();
            let refused = &mut stats.signing_refused;
            let now_signing = fleet::wall_signing_timestamp();
            decode_admitted(&datagram, &mut frames, |frame| {
                commander.admit(signing.as_mut(), refused, peer, now_signing, frame)
            });
            for f in frames.drain(..) {
                deliver(&mut commander, &mut stats.unknown_values, arrived_s, peer, &f);
            }
        }
        if let Some(since) = refusal_log.due(now, stats.signing_refused) {
            tracing::warn!("signing is on: refused {since} frame(s) of telemetry");
        }
        out.clear();
        let step = commander.step(now, stop.load(Ordering::Relaxed), &mut out);
        // The tick's frames, encoded back to back into `wire`, then sent in batches.
        wire.clear();
        spans.clear();
        for (peer, m) in out.drain(..) {
            bytes.clear();
            encode(
                MavHeader { system_id: u32::from(options.gcs_system_id), component_id: GCS_COMPONENT, sequence },
                &m,
                &mut bytes,
            );
            sequence = sequence.wrapping_add(1);
            if let Some(s) = &mut signing {
                s.sign_with_link(fleet::wall_signing_timestamp(), &mut bytes, 0, peer.peer.link as u8);
            }
            log_datagram(&mut tlogs, link_network.get(peer.peer.link).map_or(0, |l| l.0), &bytes);
            spans.push((peer.peer, wire.len()..wire.len() + bytes.len()));
            wire.extend_from_slice(&bytes);
        }
        links.send_all_wait(&spans, &wire).await;
        stats.sent += spans.len() as u64;
        if let (Some(hb), Some(id)) = (commander.agent_heartbeat(now), commander.agent_system_id()) {
            bytes.clear();
            encode(MavHeader { system_id: u32::from(id), component_id: AGENT_COMPONENT, sequence }, &hb, &mut bytes);
            sequence = sequence.wrapping_add(1);
            if let Some(s) = &mut signing {
                s.sign_with_link(fleet::wall_signing_timestamp(), &mut bytes, 0, vehicle_links as u8);
            }
            if let Some(swarm) = &swarm {
                let _ = swarm.send(bytes.clone());
            }
            log_datagram(&mut tlogs, 0, &bytes);
        }
        if tick_start.elapsed() > period * 2 {
            tracing::debug!(
                at_s = now,
                stage = commander.stage().name(),
                tick_ms = tick_start.elapsed().as_secs_f64() * 1e3,
                "slow tick"
            );
        }
        if commander.stage() == super::flight::Stage::Formation {
            stats.tick_s.push(tick_start.elapsed().as_secs_f64());
            stats.tick_cpu_s.push(thread_cpu_s() - tick_cpu_start);
        }
        let status = commander.status(now);
        view.update(now, &status, commander.events());
        if let Some(tap) = &options.view {
            // At most 25 Hz, and never waiting: the newest frame replaces the one not yet sent.
            if pacer.due(now, commander.stage().name(), commander.events().len()) {
                tap.publish(commander.view_frame(now, status));
            }
        }
        if step == Step::Finished {
            break;
        }
    }
    view.finish();
    for t in &mut tlogs {
        t.flush().map_err(|e| format!("cannot write the log: {e}"))?;
    }
    stats.dropped = links.dropped();
    let (flight, failure) = commander.finish(started.elapsed().as_secs_f64());
    Ok(Outcome { flight, failure, stats, link: None, simulator: None })
}
