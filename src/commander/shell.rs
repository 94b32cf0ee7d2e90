//! `quadform fly`: the async shell that flies a mission's vehicles over MAVLink.
//!
//! One tokio task per UDP socket receives and decodes; the main task runs the flight sequence
//! on a fixed-rate tick (the mission's control rate): route what arrived to each vehicle's
//! [`VehicleSession`], advance the sequence (preflight → stream → OFFBOARD → arm → fly → land),
//! run the control core ([`FormationController::tick`], the same as `simulate`) on the
//! freshest telemetry, and send each vehicle its `SET_ATTITUDE_TARGET`. A refusal or a lost
//! vehicle aborts safely: every vehicle that is airborne is told to land.
//!
//! Without `--connect` the mission's vehicles are started in the embedded simulator (the same
//! code as `quadform sim`) on loopback, and the commander listens on their offboard ports, as it
//! would for PX4 SITL.

use std::collections::BTreeSet;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{MavCmd, MavMessage, MavModeFlag, MavSeverity};
use mavlink::MavHeader;
use nalgebra::Vector3;
use quadform_sim::fleet::{self, FleetOptions};
use quadform_sim::link::codec::{decode_datagram, encode, Inbound};
use quadform_sim::link::{GeoPoint, PortPlan};
use quadform_sim::RigidBodyState;

use super::embedded::mission_nodes;
use super::session::{CommandResult, VehicleSession};
use super::track::{Freshness, TrackLimits};
use super::wire::{set_attitude_target, ThrustScale};
use crate::lockstep::{Peaks, RunResult, Sample, TickMetrics};
use crate::metrics::formation_errors;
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
    /// How long preflight waits for every vehicle's first HEARTBEAT, s.
    pub preflight_timeout_s: f64,
}

pub use crate::record::summary::Phase;

/// What a flight recorded, in the lockstep schema.
#[derive(Clone, Debug)]
pub struct Flight {
    /// Samples, metrics and peaks built from telemetry, as `simulate` builds them from states.
    pub result: RunResult,
    /// The flight's phases.
    pub phases: Vec<Phase>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    Connecting,
    Parameters,
    Streaming,
    Offboard,
    Arming,
    Flying,
    Landing,
}

impl Stage {
    fn name(self) -> &'static str {
        match self {
            Stage::Connecting => "preflight",
            Stage::Parameters => "parameters",
            Stage::Streaming => "stream",
            Stage::Offboard => "offboard",
            Stage::Arming => "arm",
            Stage::Flying => "formation",
            Stage::Landing => "land",
        }
    }
}

/// Fly `mission`. `stop` asks for a landing (a second request is the caller's to handle); once
/// every vehicle is down the flight ends `Ok` with what it recorded, and the caller, who set
/// `stop`, reports the interruption.
pub fn fly(mission: &Mission, options: &FlyOptions, stop: Arc<AtomicBool>) -> Result<Flight, String> {
    let n = mission.vehicle_count();
    options.ports.check(n)?;
    let fleet_stop = Arc::new(AtomicBool::new(false));
    let fleet = if options.embedded {
        let nodes = mission_nodes(mission, GeoPoint::default());
        // The commander handles Ctrl-C (it lands the vehicles); the embedded fleet must not.
        let fleet_options = FleetOptions { ports: options.ports, handle_ctrl_c: false, ..FleetOptions::default() };
        let s = fleet_stop.clone();
        Some(std::thread::spawn(move || fleet::run(nodes, fleet_options, s)))
    } else {
        None
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .map_err(|e| format!("cannot start the commander's runtime: {e}"))?;
    let result = runtime.block_on(run(mission, options, stop));
    fleet_stop.store(true, Ordering::Relaxed);
    if let Some(f) = fleet {
        match f.join() {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => return Err(format!("the embedded simulator failed: {e}")),
            Err(_) => return Err("the embedded simulator crashed".to_string()),
        }
    }
    result
}

struct Link {
    socket: Arc<tokio::net::UdpSocket>,
}

/// Append a datagram to the .tlog, if there is one, stamped with the Unix time now.
fn log_datagram(tlog: &Option<std::cell::RefCell<TlogWriter<std::io::BufWriter<std::fs::File>>>>, bytes: &[u8]) {
    if let Some(t) = tlog {
        let unix_us =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64);
        if let Err(e) = t.borrow_mut().record_datagram(unix_us, bytes) {
            tracing::warn!("cannot write the log: {e}");
        }
    }
}

async fn run(mission: &Mission, options: &FlyOptions, stop: Arc<AtomicBool>) -> Result<Flight, String> {
    let n = mission.vehicle_count();
    // Listen where the vehicles send their offboard traffic (PX4 SITL: 14540 + i, capped).
    let ports: BTreeSet<SocketAddr> = (0..n).map(|i| options.ports.vehicle(i).offboard_remote).collect();
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(SocketAddr, Vec<u8>)>();
    let mut links = Vec::new();
    for addr in ports {
        let std_socket = UdpSocket::bind(addr)
            .map_err(|e| format!("cannot listen on {addr}: {e} (is another commander running?)"))?;
        std_socket.set_nonblocking(true).map_err(|e| e.to_string())?;
        let socket = Arc::new(tokio::net::UdpSocket::from_std(std_socket).map_err(|e| e.to_string())?);
        let (s, tx) = (socket.clone(), tx.clone());
        tokio::spawn(async move {
            let mut buf = vec![0u8; 65536];
            while let Ok((len, from)) = s.recv_from(&mut buf).await {
                if tx.send((from, buf[..len].to_vec())).is_err() {
                    return;
                }
            }
        });
        links.push(Link { socket });
    }
    let send_socket = links.first().map(|l| l.socket.clone()).ok_or("no vehicle to fly")?;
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

    let mut sessions: Vec<VehicleSession> = mission.vehicles.iter().map(|v| VehicleSession::new(v.id)).collect();
    let mut controller = crate::lockstep::controller_for(mission);
    let offsets: Vec<Vector3<f64>> = mission.vehicles.iter().map(|v| v.offset_m).collect();
    let limits = TrackLimits::default();
    let period = Duration::from_secs_f64(1.0 / mission.control_rate_hz);
    let mut interval = tokio::time::interval(period);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let started = Instant::now();
    let mut stage = Stage::Connecting;
    let mut stage_start = 0.0;
    let mut phases = Vec::new();
    let mut mission_t0: Option<f64> = None;
    let mut scales: Vec<Option<ThrustScale>> = vec![None; n];
    let mut samples = Vec::new();
    let mut ticks = Vec::new();
    let mut peaks = vec![Peaks::default(); n];
    let mut states = vec![RigidBodyState::at_rest(Vector3::zeros()); n];
    let mut last_accel = vec![Vector3::zeros(); n];
    let mut sequence: u8 = 0;
    let mut next_sample = 0.0;
    let sample_period = 1.0 / mission.sample_rate_hz;
    let mut out = Vec::new();
    let mut failure: Option<String> = None;
    let mut frames = Vec::new();
    let tlog = match &options.log {
        Some(path) => Some(std::cell::RefCell::new(
            TlogWriter::create(path).map_err(|e| format!("cannot create the log {}: {e}", path.display()))?,
        )),
        None => None,
    };
    let mut last_report = 0.0;

    macro_rules! advance {
        ($next:expr, $now:expr) => {{
            phases.push(Phase { name: stage.name().to_string(), start_s: stage_start, end_s: $now });
            stage = $next;
            stage_start = $now;
            tracing::info!(stage = stage.name(), t = $now, "flight");
        }};
    }

    loop {
        interval.tick().await;
        let now = started.elapsed().as_secs_f64();
        while let Ok((from, datagram)) = rx.try_recv() {
            log_datagram(&tlog, &datagram);
            frames.clear();
            decode_datagram(&datagram, &mut frames);
            for f in frames.drain(..) {
                let Inbound::Message { header, message } = f else { continue };
                if let Some(s) = sessions.iter_mut().find(|s| u32::from(s.system_id) == header.system_id) {
                    if header.component_id == 1 {
                        s.address = Some(from);
                    }
                    s.on_message(now, &header, &message);
                }
            }
        }
        let send = |s: &VehicleSession, m: &MavMessage, sequence: &mut u8| {
            if let Some(to) = s.address {
                let mut bytes = Vec::with_capacity(64);
                encode(MavHeader { system_id: 255, component_id: 190, sequence: *sequence }, m, &mut bytes);
                *sequence = sequence.wrapping_add(1);
                let _ = send_socket.try_send_to(&bytes, to);
                log_datagram(&tlog, &bytes);
            }
        };
        // A 1 Hz ground-station heartbeat to every vehicle.
        if now - last_report >= 1.0 {
            last_report = now;
            let hb = MavMessage::HEARTBEAT(mavlink::dialects::common::HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: mavlink::dialects::common::MavType::MAV_TYPE_GCS,
                autopilot: mavlink::dialects::common::MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: MavModeFlag::empty(),
                system_status: mavlink::dialects::common::MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            });
            for s in &sessions {
                send(s, &hb, &mut sequence);
            }
            if !options.quiet {
                let line: Vec<String> = sessions
                    .iter()
                    .map(|s| {
                        format!(
                            "{}:{}{}",
                            s.system_id,
                            if s.armed() { "A" } else { "-" },
                            if s.offboard() { "O" } else { "" }
                        )
                    })
                    .collect();
                let err = ticks.last().map_or(f64::NAN, |t: &TickMetrics| t.formation_error_m);
                crate::say!(
                    "t {:6.1} s  {:<10} vehicles {}  formation error {:.3} m",
                    now,
                    stage.name(),
                    line.join(" "),
                    err
                );
            }
        }
        let elapsed_in_stage = now - stage_start;
        if stop.load(Ordering::Relaxed) && stage != Stage::Landing {
            for s in &mut sessions {
                let _ = s.send_command(now, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
            }
            advance!(Stage::Landing, now);
        }
        match stage {
            Stage::Connecting => {
                if sessions.iter().all(|s| s.heartbeat.is_some() && s.address.is_some()) {
                    for s in &mut sessions {
                        send(s, &s.request_parameters(), &mut sequence);
                        // The control tick needs fresh states: position and attitude at 100 Hz.
                        for id in [32.0, 31.0] {
                            s.queue_command(
                                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                                [id, 10_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                            );
                        }
                    }
                    advance!(Stage::Parameters, now);
                } else if elapsed_in_stage > options.preflight_timeout_s {
                    let missing: Vec<String> =
                        sessions.iter().filter(|s| s.heartbeat.is_none()).map(|s| s.system_id.to_string()).collect();
                    return Err(format!("no heartbeat from vehicle(s) {} after {} s; are they running and sending to the offboard ports?", missing.join(", "), options.preflight_timeout_s));
                }
            }
            Stage::Parameters => {
                for (i, s) in sessions.iter().enumerate() {
                    if let Some(h) = s.parameter("MPC_THR_HOVER") {
                        scales[i] =
                            Some(ThrustScale { weight_n: mission.airframe.weight_n(), hover_throttle: f64::from(h) });
                    }
                }
                if scales.iter().all(Option::is_some) && !sessions.iter().any(VehicleSession::busy) {
                    advance!(Stage::Streaming, now);
                } else if elapsed_in_stage > 2.0 && ((elapsed_in_stage * 2.0).fract() < 0.05) {
                    for (i, s) in sessions.iter().enumerate() {
                        if scales[i].is_none() {
                            send(s, &s.request_parameters(), &mut sequence);
                        }
                    }
                }
                if elapsed_in_stage > 10.0 {
                    return Err("a vehicle did not report MPC_THR_HOVER within 10 s".to_string());
                }
            }
            Stage::Streaming => {
                if elapsed_in_stage > 1.2 {
                    for s in &mut sessions {
                        let _ = s.send_command(now, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
                    }
                    advance!(Stage::Offboard, now);
                }
            }
            Stage::Offboard | Stage::Arming => {
                let mut all_done = true;
                for s in &mut sessions {
                    match s.take_result() {
                        Some((_, CommandResult::Accepted)) => {}
                        Some((cmd, r)) => {
                            // What the vehicle last said at warning level or worse says why.
                            let said = s
                                .status_texts
                                .iter()
                                .rev()
                                .find(|(severity, _)| (*severity as u8) <= MavSeverity::MAV_SEVERITY_WARNING as u8)
                                .map_or(String::new(), |(_, text)| format!(" (it said \"{text}\")"));
                            failure = Some(format!("vehicle {} refused {cmd:?}: {r:?}{said}", s.system_id));
                        }
                        None => all_done &= !s.busy(),
                    }
                    if s.busy() {
                        all_done = false;
                    }
                }
                if failure.is_some() {
                    for s in &mut sessions {
                        let _ = s.send_command(now, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
                    }
                    advance!(Stage::Landing, now);
                } else if all_done {
                    if stage == Stage::Offboard {
                        for s in &mut sessions {
                            let _ = s.send_command(
                                now,
                                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                            );
                        }
                        advance!(Stage::Arming, now);
                    } else {
                        mission_t0 = Some(now);
                        advance!(Stage::Flying, now);
                    }
                }
            }
            Stage::Flying => {
                if mission_t0.is_some_and(|t0| now - t0 >= mission.duration_s) {
                    for s in &mut sessions {
                        let _ = s.send_command(now, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
                    }
                    advance!(Stage::Landing, now);
                }
                if let Some(s) = sessions.iter().find(|s| !s.armed() && now - stage_start > 2.0) {
                    failure = Some(format!("vehicle {} disarmed in flight", s.system_id));
                    for s in &mut sessions {
                        let _ = s.send_command(now, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
                    }
                    advance!(Stage::Landing, now);
                }
            }
            Stage::Landing => {
                let landed = sessions.iter().all(|s| !s.armed());
                if landed && !sessions.iter().any(VehicleSession::busy) {
                    phases.push(Phase { name: stage.name().to_string(), start_s: stage_start, end_s: now });
                    break;
                }
                if elapsed_in_stage > 90.0 {
                    return Err("the vehicles did not land and disarm within 90 s".to_string());
                }
            }
        }

        // The control core, on the freshest telemetry, while the stream is wanted.
        if matches!(stage, Stage::Streaming | Stage::Offboard | Stage::Arming | Stage::Flying) {
            let mut ready = true;
            for (i, s) in sessions.iter().enumerate() {
                match s.track.state_at(s.vehicle_time_ms, Some(last_accel[i]), &limits) {
                    Some((state, f)) if f != Freshness::Stale => states[i] = state,
                    _ => ready = false,
                }
            }
            if ready {
                let t = mission_t0.map_or(0.0, |t0| now - t0);
                let commands = controller.tick(&states, &mission.trajectory.sample(t), mission.yaw_rad);
                for (i, (s, c)) in sessions.iter().zip(commands).enumerate() {
                    last_accel[i] = c.accel_cmd_mps2;
                    if let Some(scale) = &scales[i] {
                        if let Some(m) = set_attitude_target(&c.setpoint, scale, s.system_id, s.vehicle_time_ms) {
                            send(s, &MavMessage::SET_ATTITUDE_TARGET(m), &mut sequence);
                        }
                    }
                }
                if stage == Stage::Flying {
                    let positions: Vec<Vector3<f64>> = states.iter().map(|s| s.position_m).collect();
                    let (err, lead) = formation_errors(&positions, &offsets, mission.leader);
                    ticks.push(TickMetrics { t_s: t, formation_error_m: err, centroid_to_leader_m: lead });
                    for (i, (st, c)) in states.iter().zip(commands).enumerate() {
                        let pk = &mut peaks[i];
                        pk.thrust_n = pk.thrust_n.max(c.setpoint.thrust_n);
                        pk.tilt_rad = pk.tilt_rad.max(quadform_sim::frame::tilt_rad(&st.attitude));
                        pk.body_rate_radps = pk.body_rate_radps.sup(&st.body_rate_radps.abs());
                    }
                    if t + 1e-9 >= next_sample {
                        next_sample += sample_period;
                        for (i, (st, c)) in states.iter().zip(commands).enumerate() {
                            samples.push(Sample {
                                t_s: t,
                                index: i,
                                state: *st,
                                thrust_n: c.setpoint.thrust_n,
                                reference_m: c.reference_position_m,
                            });
                        }
                    }
                }
            }
        }
        for s in &mut sessions {
            out.clear();
            s.poll(now, &mut out);
            for m in &out {
                send(s, m, &mut sequence);
            }
        }
    }
    if let Some(t) = &tlog {
        t.borrow_mut().flush().map_err(|e| format!("cannot write the log: {e}"))?;
    }
    if let Some(f) = failure {
        return Err(f);
    }
    let result = RunResult { samples, ticks, peaks, vehicle_steps: 0, final_states: states, diverged: None };
    Ok(Flight { result, phases })
}
