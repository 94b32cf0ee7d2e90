//! The decentralised formation (`quadform agent`): one agent per vehicle, each the real sans-IO
//! commander in agent mode, commanding only its own vehicle on what it hears of its neighbours,
//! against the real simulated vehicles over encoded MAVLink, in-process on simulated time.
//!
//! Compared with the central commander flying the same mission the same way, and with one agent
//! killed in flight; and five real `quadform agent` processes flying five `quadform sim`
//! vehicles over loopback UDP, with no central commander.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use quadform::commander::flight::{CommanderConfig, Stage, Step};
use quadform::commander::inprocess::{nodes_for, AgentSwarm, InProcess};
use quadform::mission::Mission;
use quadform_sim::link::VehicleNode;

fn paper_udp() -> Mission {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission/paper-udp.toml");
    Mission::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// The largest follower formation error from the vehicles' true states, m: `max |pᵢ − c − δᵢ|`,
/// `c` the mean of `pⱼ − δⱼ` over the vehicles `alive` says.
fn formation_error_m(m: &Mission, nodes: &[VehicleNode], alive: impl Fn(usize) -> bool) -> f64 {
    let idx: Vec<usize> = (0..nodes.len()).filter(|&i| alive(i)).collect();
    let c = idx.iter().map(|&i| nodes[i].vehicle.state.position_m - m.vehicles[i].offset_m).sum::<Vector3<f64>>()
        / idx.len() as f64;
    idx.iter()
        .filter(|&&i| i != m.leader)
        .map(|&i| (nodes[i].vehicle.state.position_m - c - m.vehicles[i].offset_m).norm())
        .fold(0.0, f64::max)
}

/// The central commander's flight: the formation error at every tick of mission time.
fn central(m: &Mission) -> Vec<(f64, f64)> {
    let mut s = InProcess::new(m, nodes_for(m, m.vehicle_count(), m.attitude_gains), CommanderConfig::for_mission(m));
    let mut series = Vec::new();
    while s.now_s < 120.0 {
        match s.advance(false) {
            Some(Step::Finished) => break,
            Some(_) if s.commander.stage() == Stage::Formation => {
                if let Some(t) = s.commander.status(s.now_s).mission_t_s {
                    series.push((t, formation_error_m(m, &s.nodes, |_| true)));
                }
            }
            _ => {}
        }
    }
    series
}

/// When the agents start the mission clock, s of simulated time.
const START_AT_S: f64 = 3.0;

fn swarm(m: &Mission) -> AgentSwarm {
    AgentSwarm::new(m, nodes_for(m, m.vehicle_count(), m.attitude_gains), CommanderConfig::for_mission(m), START_AT_S)
}

/// The RMS difference of two error series, matched by mission time (within half a tick).
fn rms_difference_m(a: &[(f64, f64)], b: &[(f64, f64)], from_s: f64) -> (f64, usize) {
    let mut sum = 0.0;
    let mut n = 0;
    let mut j = 0;
    for &(t, e) in a.iter().filter(|(t, _)| *t >= from_s) {
        while j < b.len() && b[j].0 < t - 0.01 {
            j += 1;
        }
        if let Some(&(tb, eb)) = b.get(j) {
            if (tb - t).abs() <= 0.01 {
                sum += (e - eb).powi(2);
                n += 1;
            }
        }
    }
    ((sum / n.max(1) as f64).sqrt(), n)
}

#[test]
fn five_agents_fly_paper_udp_as_the_central_commander_does() {
    let m = paper_udp();
    let reference = central(&m);
    let mut s = swarm(&m);
    let mut series = Vec::new();
    let mut tick = 0u64;
    while !s.advance() {
        assert!(s.now_s < 120.0, "the agents did not finish");
        let t = s.now_s - START_AT_S;
        // Once per control tick, as the central run samples.
        let k = (s.now_s * m.control_rate_hz).round() as u64;
        if k != tick && (s.now_s * m.control_rate_hz - k as f64).abs() < 1e-6 {
            tick = k;
            if t >= 0.0 && t <= m.duration_s && s.agents.iter().all(|a| a.stage() == Stage::Formation) {
                series.push((t, formation_error_m(&m, &s.nodes, |_| true)));
            }
        }
    }
    for (i, a) in s.agents.iter_mut().enumerate() {
        let (flight, failure) = a.finish(s.now_s);
        assert_eq!(failure, None, "agent {}: {:?}", i + 1, flight.events);
        assert!(flight.setpoints_sent[i] > 1000, "agent {} flew its vehicle", i + 1);
        assert!(
            flight.setpoints_sent.iter().enumerate().all(|(j, n)| j == i || *n == 0),
            "agent {} commanded only its own vehicle: {:?}",
            i + 1,
            flight.setpoints_sent
        );
    }
    assert!(s.nodes.iter().all(|x| !x.autopilot.armed() && x.vehicle.on_ground), "all landed");
    let (rms, n) = rms_difference_m(&series, &reference, 0.0);
    let (rms_settled, _) = rms_difference_m(&series, &reference, 4.0);
    let p95 = |v: &[(f64, f64)]| {
        let mut e: Vec<f64> = v.iter().filter(|(t, _)| *t >= 10.0).map(|(_, e)| *e).collect();
        e.sort_by(f64::total_cmp);
        e.get((e.len() as f64 * 0.95) as usize).copied().unwrap_or(f64::NAN)
    };
    println!(
        "agents vs central commander, paper-udp: formation error RMS difference {:.3} cm over {n} ticks \
         ({:.3} cm from 4 s); circle p95 agents {:.3} cm, central {:.3} cm",
        rms * 100.0,
        rms_settled * 100.0,
        p95(&series) * 100.0,
        p95(&reference) * 100.0
    );
    assert!(n > 1500, "{n} matched ticks");
    assert!(rms <= 0.02, "RMS difference {rms} m");
}

#[test]
fn a_killed_agent_leaves_its_vehicle_to_its_failsafe_and_the_others_fly_on() {
    let m = paper_udp();
    let victim = 1; // vehicle 2, a follower
    let mut s = swarm(&m);
    let mut killed_s = None;
    let mut worst_after_m: f64 = 0.0;
    let mut transient_m: f64 = 0.0;
    while !s.advance() {
        assert!(s.now_s < 120.0, "the agents did not finish");
        let t = s.now_s - START_AT_S;
        if killed_s.is_none() && t >= 15.0 {
            s.dead[victim] = true;
            killed_s = Some(s.now_s);
        }
        if let Some(k) = killed_s.filter(|_| t <= m.duration_s) {
            let e = formation_error_m(&m, &s.nodes, |i| i != victim);
            transient_m = transient_m.max(e);
            if s.now_s - k >= 3.0 {
                worst_after_m = worst_after_m.max(e);
            }
        }
    }
    let killed_s = killed_s.unwrap_or_else(|| panic!("never killed"));
    let mut noticed = Vec::new();
    for (i, a) in s.agents.iter_mut().enumerate() {
        if i == victim {
            continue;
        }
        let (flight, failure) = a.finish(s.now_s);
        assert_eq!(failure, None, "agent {}: {:?}", i + 1, flight.events);
        let e = flight
            .events
            .iter()
            .find(|e| e.vehicle == Some(m.vehicles[victim].system_id))
            .unwrap_or_else(|| panic!("agent {} never noticed: {:?}", i + 1, flight.events));
        noticed.push((e.t_s - killed_s, e.text.clone()));
    }
    let v = &s.nodes[victim];
    println!(
        "agent 2 killed at mission time 15 s: the others noticed {:?}; the others' formation error ≤ {:.2} cm \
         throughout, ≤ {:.2} cm from 3 s after; vehicle 2 {} and {}",
        noticed,
        transient_m * 100.0,
        worst_after_m * 100.0,
        if v.vehicle.on_ground { "on the ground" } else { "in the air" },
        if v.autopilot.armed() { "armed" } else { "disarmed" }
    );
    assert!(noticed.iter().all(|(dt, _)| *dt < 0.5), "{noticed:?}");
    assert!(transient_m < 0.05 && worst_after_m < 0.01, "{transient_m} {worst_after_m}");
    assert!(v.vehicle.on_ground && !v.autopilot.armed(), "vehicle 2 failed safe and landed");
}

/// A child process killed (by its handle) when the test ends, however it ends.
struct Guard(std::process::Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn unix_now_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// `quadform sim --mission MISSION` on `plan`, for at most `duration_s`.
fn start_sim(mission: &std::path::Path, plan: &quadform_sim::link::PortPlan, duration_s: u32) -> Guard {
    let sim = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["sim", "--quiet", "--duration-s", &duration_s.to_string(), "--mission"])
        .arg(mission)
        .args(["--offboard-bind-base", &plan.offboard_bind_base.to_string()])
        .args(["--offboard-remote-base", &plan.offboard_remote_base.to_string()])
        .args(["--gcs-bind-base", &plan.gcs_bind_base.to_string()])
        .args(["--gcs-remote-port", &plan.gcs_remote_port.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start quadform sim: {e}"));
    Guard(sim)
}

/// One `quadform agent` per vehicle of `m` in a loopback mesh: agent i listens on port
/// `listen(i)` and sends to the agents that hear its vehicle (the topology's out-neighbours);
/// `vehicle(i)` is its `--vehicle` link. Each writes `DIR/agentID`.
fn start_mesh(
    m: &Mission,
    mission: &std::path::Path,
    vehicle: impl Fn(usize) -> String,
    listen: impl Fn(usize) -> u16,
    start_at: f64,
    dir: &std::path::Path,
) -> Vec<Guard> {
    let topology = quadform::lockstep::controller_for(m).spec().topology.clone();
    let n = m.vehicle_count();
    m.vehicles
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let mut cmd = Command::new(env!("CARGO_BIN_EXE_quadform"));
            cmd.args(["agent", "--quiet", "--id", &v.id.to_string(), "--start-at", &format!("{start_at:.3}")])
                .args(["--vehicle", &vehicle(i)])
                .args(["--swarm", &format!("udpin:127.0.0.1:{}", listen(i))]);
            for a in (0..n).filter(|&a| a != i && topology.hears(a, i)) {
                cmd.args(["--swarm", &format!("udpout:127.0.0.1:{}", listen(a))]);
            }
            cmd.arg("--out").arg(dir.join(format!("agent{}", v.id))).arg(mission);
            let child = cmd
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap_or_else(|e| panic!("cannot start agent {}: {e}", v.id));
            Guard(child)
        })
        .collect()
}

/// Wait for an agent to exit, until `deadline`: its status and what it wrote on stderr.
fn wait_agent(a: &mut Guard, deadline: Instant) -> (std::process::ExitStatus, String) {
    let status = loop {
        match a.0.try_wait() {
            Ok(Some(s)) => break s,
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(100)),
            other => panic!("agent {}: {other:?}", a.0.id()),
        }
    };
    let mut err = String::new();
    if let Some(mut e) = a.0.stderr.take() {
        let _ = std::io::Read::read_to_string(&mut e, &mut err);
    }
    (status, err)
}

/// A fresh folder for one test.
fn test_dir(name: &str) -> std::path::PathBuf {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::create_dir_all(&dir);
    dir
}

#[test]
fn five_agent_processes_fly_paper_udp_over_udp_with_no_central_commander() {
    let m = paper_udp();
    let plan = common::free_plan(m.vehicle_count());
    let dir = test_dir("agents-udp");
    let mission = common::repo().join("mission/paper-udp.toml");
    let _sim = start_sim(&mission, &plan, 120);
    // The swarm network: a mesh on loopback (the topology is complete: everyone hears everyone).
    let vehicle = |i: usize| format!("udpin:127.0.0.1:{}", plan.vehicle(i).offboard_remote.port());
    let swarm_ports = common::free_udp_ports(m.vehicle_count());
    let listen = |i: usize| swarm_ports[i];
    let mut agents = start_mesh(&m, &mission, vehicle, listen, unix_now_s() + 6.0, &dir);
    let wall = Instant::now();
    for (i, a) in agents.iter_mut().enumerate() {
        let (status, err) = wait_agent(a, wall + Duration::from_secs(120));
        assert!(status.success(), "agent {} failed ({status}): {err}", i + 1);
    }
    // Every agent hears everyone here, so each one's trajectory.csv has the whole formation.
    let udp = common::csv_errors(&dir.join("agent1/trajectory.csv"), &m);
    let reference = central(&m);
    let (rms, k) = rms_difference_m(&udp, &reference, 0.0);
    let (rms_settled, _) = rms_difference_m(&udp, &reference, 4.0);
    let circle: Vec<f64> = udp.iter().filter(|(t, _)| *t >= 10.0).map(|(_, e)| *e).collect();
    let worst_circle = circle.iter().copied().fold(0.0, f64::max);
    println!(
        "5 agent processes over UDP, paper-udp: formation error vs the central commander's flight {:.3} cm RMS over \
         {k} samples ({:.3} cm from 4 s); on the circle at most {:.2} cm; {:.0} s of wall time",
        rms * 100.0,
        rms_settled * 100.0,
        worst_circle * 100.0,
        wall.elapsed().as_secs_f64()
    );
    assert!(k > 1400, "{k} matched samples");
    assert!(rms <= 0.02, "RMS difference {rms} m");
}

#[test]
fn a_network_partition_splits_the_formation_into_groups_that_keep_their_slots() {
    // Everyone hears everyone until mission time 15 s; then the network splits into {1, 2} and
    // {3, 4, 5} (the leader, 5, in the second). Each group drops the other within 0.35 s (its
    // agents' heartbeats stop) and flies on: the group without the leader around a virtual one,
    // the trajectory every agent knows. So every vehicle keeps its slot of the one formation.
    let m = paper_udp();
    let mut s = swarm(&m);
    let groups = [0usize, 0, 1, 1, 1];
    let mut split_s = None;
    let mut worst_after_m: f64 = 0.0;
    while !s.advance() {
        assert!(s.now_s < 120.0, "the agents did not finish");
        let t = s.now_s - START_AT_S;
        if split_s.is_none() && t >= 15.0 {
            for a in 0..5 {
                for i in 0..5 {
                    s.hears[a][i] = groups[a] == groups[i];
                }
            }
            split_s = Some(s.now_s);
        }
        if split_s.is_some_and(|k| s.now_s - k >= 3.0) && t <= m.duration_s {
            let e = off_mission_m(&m, &s.nodes, t);
            worst_after_m = worst_after_m.max(e);
        }
    }
    let split_s = split_s.unwrap_or_else(|| panic!("never split"));
    let mut dropped = Vec::new();
    for (a, agent) in s.agents.iter_mut().enumerate() {
        let (flight, failure) = agent.finish(s.now_s);
        assert_eq!(failure, None, "agent {}: {:?}", a + 1, flight.events);
        for e in flight.events.iter().filter(|e| e.text.starts_with("left the formation")) {
            dropped.push((a + 1, e.vehicle.unwrap_or(0), e.t_s - split_s));
        }
    }
    println!(
        "partition {{1, 2}} | {{3, 4, 5}} at mission time 15 s: (agent, dropped vehicle, after s) {dropped:?}; \
         every vehicle within {:.2} cm of its mission slot from 3 s after; all landed",
        worst_after_m * 100.0
    );
    assert_eq!(dropped.len(), 2 * 3 + 3 * 2, "each agent dropped the other group: {dropped:?}");
    assert!(dropped.iter().all(|(a, v, dt)| groups[a - 1] != groups[usize::from(*v) - 1] && *dt < 0.5));
    assert!(worst_after_m < 0.05, "{worst_after_m}");
    assert!(s.nodes.iter().all(|x| !x.autopilot.armed() && x.vehicle.on_ground), "all landed");
}

/// The formation error at each sample time from every agent's own rows: agent k's
/// trajectory.csv has its own vehicle (and the neighbours it hears); the union of the own rows is
/// the whole formation, on the one mission clock every agent shares.
fn union_errors(dir: &std::path::Path, m: &Mission) -> Vec<(f64, f64)> {
    use std::collections::BTreeMap;
    let n = m.vehicle_count();
    let mut at: BTreeMap<i64, Vec<Option<Vector3<f64>>>> = BTreeMap::new();
    for v in &m.vehicles {
        let path = dir.join(format!("agent{}/trajectory.csv", v.id));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            let (Ok(t), Ok(id)) = (f[0].parse::<f64>(), f[1].parse::<u32>()) else { continue };
            if id != v.id {
                continue;
            }
            let num = |j: usize| f[j].parse::<f64>().unwrap_or(f64::NAN);
            // Each agent samples on its own ticks: bring the sample to its sample time by its
            // velocity (the agents' ticks are up to one period apart).
            let k = (t * m.sample_rate_hz).round() as i64;
            let dt = k as f64 / m.sample_rate_hz - t;
            let row = at.entry(k).or_insert_with(|| vec![None; n]);
            if let Some(i) = m.vehicles.iter().position(|x| x.id == id) {
                row[i] = Some(Vector3::new(num(2), num(3), num(4)) + Vector3::new(num(5), num(6), num(7)) * dt);
            }
        }
    }
    let offsets: Vec<Vector3<f64>> = m.vehicles.iter().map(|v| v.offset_m).collect();
    at.into_iter()
        .filter_map(|(k, row)| {
            let p: Option<Vec<Vector3<f64>>> = row.into_iter().collect();
            p.map(|p| (k as f64 / m.sample_rate_hz, quadform::metrics::formation_errors(&p, &offsets, m.leader).0))
        })
        .collect()
}

/// 50 `quadform agent` processes and one 50-vehicle `quadform sim`, on this machine: the scale-out
/// check of docs/agents.md. Release build, about 70 s:
/// `cargo test --release --test agents fifty -- --ignored --nocapture`.
#[test]
#[ignore = "50 processes for a minute: run it by hand (docs/agents.md)"]
fn fifty_agent_processes_fly_swarm_50() {
    let path = common::repo().join("mission/swarm-50.toml");
    let m = Mission::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let n = m.vehicle_count();
    // A port block of our own: vehicle binds B.., the capped remote B+60.., ground-station binds
    // B+100.., its remote B+160; the swarm's ports come from the OS.
    let block = common::reserve_port_block();
    let base = block.base;
    let plan = quadform_sim::link::PortPlan {
        host: std::net::IpAddr::from([127, 0, 0, 1]),
        offboard_bind_base: base,
        offboard_remote_base: base + 60,
        gcs_bind_base: base + 100,
        gcs_remote_port: base + 160,
    };
    plan.check(n).unwrap_or_else(|e| panic!("{e}"));
    let dir = test_dir("agents-50");
    let _sim = start_sim(&path, &plan, 150);
    // Its vehicle's own port (the vehicle answers whoever talks to it): beyond 10 vehicles the
    // offboard links' remote ports are shared.
    let vehicle = |i: usize| format!("udpout:127.0.0.1:{}", plan.vehicle(i).offboard_bind.port());
    let swarm_ports = common::free_udp_ports(n);
    let listen = |i: usize| swarm_ports[i];
    let mut agents = start_mesh(&m, &path, vehicle, listen, unix_now_s() + 15.0, &dir);
    let wall = Instant::now();
    let mut failed = Vec::new();
    for (i, a) in agents.iter_mut().enumerate() {
        let (status, err) = wait_agent(a, wall + Duration::from_secs(150));
        if !status.success() {
            failed.push(format!("agent {}: {status}: {err}", i + 1));
        }
    }
    assert!(failed.is_empty(), "{}", failed.join("\n"));
    let mut rates = Vec::new();
    for v in &m.vehicles {
        let p = dir.join(format!("agent{}/summary.json", v.id));
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let j: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        // Its own vehicle's rate (an agent sends nothing to the others).
        rates.push(j["commander"]["setpoint_rate_hz"][v.id.to_string()].as_f64().unwrap_or(f64::NAN));
    }
    let series = union_errors(&dir, &m);
    let settled: Vec<f64> = series.iter().filter(|(t, _)| *t >= 15.0 && *t <= m.duration_s).map(|(_, e)| *e).collect();
    let worst = settled.iter().copied().fold(0.0, f64::max);
    let lowest_rate = rates.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "50 agents, swarm-50: all exited 0 after {:.0} s; each sent its vehicle ≥ {lowest_rate:.2} Hz of setpoints; \
         formation error over all 50 from mission time 15 s: at most {:.2} cm ({} sample times)",
        wall.elapsed().as_secs_f64(),
        worst * 100.0,
        settled.len()
    );
    assert!(settled.len() > 100, "{} sample times", settled.len());
    assert!(worst < 0.05, "{worst}");
    assert!(lowest_rate > 45.0, "{rates:?}");
}

#[test]
fn an_agent_that_loses_every_neighbour_holds_its_vehicle_and_the_others_fly_on() {
    // At mission time 15 s agent 1's network goes: it hears nobody, nobody hears vehicle 1.
    let m = paper_udp();
    let mut s = swarm(&m);
    let mut cut_s = None;
    let mut worst_after_m: f64 = 0.0;
    while !s.advance() {
        assert!(s.now_s < 120.0, "the agents did not finish");
        let t = s.now_s - START_AT_S;
        if cut_s.is_none() && t >= 15.0 {
            for k in 1..5 {
                s.hears[0][k] = false;
                s.hears[k][0] = false;
            }
            cut_s = Some(s.now_s);
        }
        if cut_s.is_some_and(|k| s.now_s - k >= 3.0) && t <= m.duration_s {
            worst_after_m = worst_after_m.max(formation_error_m(&m, &s.nodes, |i| i != 0));
        }
    }
    let cut_s = cut_s.unwrap_or_else(|| panic!("never cut"));
    let (flight, failure) = s.agents[0].finish(s.now_s);
    let why = failure.unwrap_or_else(|| panic!("agent 1 flew on without neighbours: {:?}", flight.events));
    let held = flight.events.iter().find(|e| e.text.contains("lost every neighbour")).map(|e| e.t_s - cut_s);
    for (a, agent) in s.agents.iter_mut().enumerate().skip(1) {
        let (flight, failure) = agent.finish(s.now_s);
        assert_eq!(failure, None, "agent {}: {:?}", a + 1, flight.events);
    }
    let v1 = &s.nodes[0];
    println!(
        "agent 1 cut off at mission time 15 s: \"{why}\" {held:?} s after; vehicle 1 in {:?}, {}; the others within \
         {:.2} cm from 3 s after, and landed",
        v1.autopilot.mode(),
        if v1.vehicle.on_ground { "on the ground" } else { "in the air" },
        worst_after_m * 100.0
    );
    assert!(why.contains("lost every neighbour") && held.is_some_and(|dt| dt < 0.6), "{why} {held:?}");
    assert_eq!(format!("{:?}", v1.autopilot.mode()), "Hold", "vehicle 1 holds");
    assert!(!v1.vehicle.on_ground && v1.autopilot.armed(), "vehicle 1 holds in the air");
    assert!(worst_after_m < 0.05, "{worst_after_m}");
    assert!(s.nodes.iter().skip(1).all(|x| !x.autopilot.armed() && x.vehicle.on_ground), "the others landed");
}

#[test]
fn a_sigkilled_agent_process_leaves_its_vehicle_to_its_failsafe_and_the_others_fly_on() {
    // Three `quadform agent` processes and one `quadform sim`; agent 2 is SIGKILLed 4 s into the
    // mission. The test watches the vehicles on the simulator's ground-station port, as
    // QGroundControl would, to see vehicle 2 fail safe, land and disarm.
    use mavlink::dialects::common::{MavLandedState, MavMessage, MavModeFlag};
    use quadform_sim::link::codec::{decode_datagram, Inbound};
    let (plan, gcs) = common::free_plan_keeping_gcs(3);
    let dir = test_dir("agents-kill");
    let mission = dir.join("mission.toml");
    // With the leader's feed-forward, as docs/agents.md advises for agents (the solved one
    // couples every follower, and an agent hears only its neighbours).
    let text = common::three_vehicle_mission("agents-kill", 10.0)
        .replace("approach_accel_mps2 = 3.0", "approach_accel_mps2 = 3.0\ncentre_feedforward = \"leader\"");
    let _ = std::fs::write(&mission, text);
    let m = Mission::load(&mission).unwrap_or_else(|e| panic!("{e}"));
    let _ = gcs.set_nonblocking(true);
    let _sim = start_sim(&mission, &plan, 90);
    let vehicle = |i: usize| format!("udpin:127.0.0.1:{}", plan.vehicle(i).offboard_remote.port());
    let swarm_ports = common::free_udp_ports(m.vehicle_count());
    let listen = |i: usize| swarm_ports[i];
    let start_at = unix_now_s() + 5.0;
    let mut agents = start_mesh(&m, &mission, vehicle, listen, start_at, &dir);
    let kill_at = start_at + 4.0;
    let mut killed_at: Option<Instant> = None;
    let mut failsafe_after_s = None;
    let mut landed_after_s = None;
    let mut disarmed_after_s = None;
    let mut buf = [0u8; 2048];
    let mut frames = Vec::new();
    let wall = Instant::now();
    let done = |a: &mut Guard| matches!(a.0.try_wait(), Ok(Some(_)));
    while wall.elapsed() < Duration::from_secs(80) {
        std::thread::sleep(Duration::from_millis(5));
        if killed_at.is_none() && unix_now_s() >= kill_at {
            let status = Command::new("kill").args(["-KILL", &agents[1].0.id().to_string()]).status();
            assert!(matches!(status, Ok(s) if s.success()), "kill -KILL failed: {status:?}");
            killed_at = Some(Instant::now());
        }
        while let Ok(n) = gcs.recv(&mut buf) {
            frames.clear();
            decode_datagram(&buf[..n], &mut frames);
            let Some(k) = killed_at else { continue };
            let since = k.elapsed().as_secs_f64();
            for f in &frames {
                let Inbound::Message { header, message, .. } = f else { continue };
                if header.system_id != 2 {
                    continue;
                }
                match &**message {
                    MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap_or("").contains("offboard lost") => {
                        failsafe_after_s.get_or_insert(since);
                    }
                    MavMessage::EXTENDED_SYS_STATE(e)
                        if e.landed_state == MavLandedState::MAV_LANDED_STATE_ON_GROUND =>
                    {
                        landed_after_s.get_or_insert(since);
                    }
                    MavMessage::HEARTBEAT(h)
                        if landed_after_s.is_some()
                            && !h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED) =>
                    {
                        disarmed_after_s.get_or_insert(since);
                    }
                    _ => {}
                }
            }
        }
        if disarmed_after_s.is_some() && done(&mut agents[0]) && done(&mut agents[2]) {
            break;
        }
    }
    for i in [0, 2] {
        let (status, err) = wait_agent(&mut agents[i], Instant::now() + Duration::from_secs(5));
        assert!(status.success(), "agent {}: {status} {err}", i + 1);
    }
    let summary = dir.join("agent1/summary.json");
    let text = std::fs::read_to_string(&summary).unwrap_or_else(|e| panic!("{}: {e}", summary.display()));
    let j: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
    let noticed = j["commander"]["events"]
        .as_array()
        .and_then(|e| e.iter().find(|e| e["vehicle"] == 2))
        .map(|e| e["text"].as_str().unwrap_or("").to_string());
    // Vehicles 1 (the leader) and 3 from agent 1's trajectory.csv: how far 3 is from its slot
    // around 1.
    let csv = std::fs::read_to_string(dir.join("agent1/trajectory.csv")).unwrap_or_else(|e| panic!("{e}"));
    let mut rows: std::collections::BTreeMap<String, [Option<Vector3<f64>>; 2]> = Default::default();
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let num = |j: usize| f[j].parse::<f64>().unwrap_or(f64::NAN);
        let slot = match f[1] {
            "1" => 0,
            "3" => 1,
            _ => continue,
        };
        rows.entry(f[0].to_string()).or_default()[slot] = Some(Vector3::new(num(2), num(3), num(4)));
    }
    let slot = m.vehicles[2].offset_m - m.vehicles[0].offset_m;
    let after: Vec<f64> = rows
        .iter()
        .filter_map(|(t, [a, b])| Some((t.parse::<f64>().ok()?, ((*b)? - (*a)? - slot).norm())))
        .filter(|(t, _)| *t >= 7.0 && *t <= m.duration_s)
        .map(|(_, e)| e)
        .collect();
    let worst = after.iter().copied().fold(0.0, f64::max);
    println!(
        "agent 2 SIGKILLed 4 s into the mission: vehicle 2 said \"offboard lost\" {failsafe_after_s:?} s after, \
         landed {landed_after_s:?} s, disarmed {disarmed_after_s:?} s after; agent 1 noticed: {noticed:?}; \
         vehicles 1 and 3 within {:.2} cm of their slots from mission time 7 s; agents 1 and 3 exited 0",
        worst * 100.0
    );
    assert!(failsafe_after_s.is_some_and(|t| t < 1.6), "{failsafe_after_s:?}");
    assert!(disarmed_after_s.is_some(), "vehicle 2 landed and disarmed");
    assert!(noticed.is_some_and(|t| t.contains("left the formation")), "agent 1 dropped vehicle 2");
    assert!(after.len() > 10 && worst < 0.05, "{worst} over {}", after.len());
}

#[test]
fn a_healed_partition_merges_back_into_one_formation() {
    // As above, split {1, 2} | {3, 4, 5} at mission time 12 s; healed at 16 s. Each agent takes
    // the other group's followers back once it has heard them for 2 s, flying OFFBOARD for their
    // own agents; the leader (5) stays virtual for {1, 2}, as the trajectory is the same.
    let m = paper_udp();
    let mut s = swarm(&m);
    let groups = [0usize, 0, 1, 1, 1];
    let (split_t, heal_t) = (12.0, 16.0);
    let mut worst_m: f64 = 0.0;
    while !s.advance() {
        assert!(s.now_s < 120.0, "the agents did not finish");
        let t = s.now_s - START_AT_S;
        for a in 0..5 {
            for i in 0..5 {
                s.hears[a][i] = !(split_t..heal_t).contains(&t) || groups[a] == groups[i];
            }
        }
        if t >= split_t + 3.0 && t <= m.duration_s {
            let e = off_mission_m(&m, &s.nodes, t);
            worst_m = worst_m.max(e);
        }
    }
    let mut back = Vec::new();
    for (a, agent) in s.agents.iter_mut().enumerate() {
        let (flight, failure) = agent.finish(s.now_s);
        assert_eq!(failure, None, "agent {}: {:?}", a + 1, flight.events);
        for e in flight.events.iter().filter(|e| e.text.contains("back in the consensus")) {
            back.push((a + 1, e.vehicle.unwrap_or(0), e.t_s - START_AT_S - heal_t));
        }
    }
    println!(
        "partition {{1, 2}} | {{3, 4, 5}} from mission time {split_t} s to {heal_t} s: taken back (agent, vehicle, s \
         after the heal) {back:?}; every vehicle within {:.2} cm of its mission slot from 3 s after the split; all landed",
        worst_m * 100.0
    );
    let leader_id = m.vehicles[m.leader].id;
    let expected: usize =
        (0..5).map(|a| (0..5).filter(|&i| groups[i] != groups[a] && m.vehicles[i].id != leader_id).count()).sum();
    assert_eq!(back.len(), expected, "every agent took the other group's followers back: {back:?}");
    assert!(back.iter().all(|(a, v, dt)| groups[a - 1] != groups[usize::from(*v) - 1] && *dt < 3.0), "{back:?}");
    assert!(worst_m < 0.05, "{worst_m}");
    assert!(s.nodes.iter().all(|x| !x.autopilot.armed() && x.vehicle.on_ground), "all landed");
}

/// The largest distance of a vehicle from where the mission puts it at mission time `t_s` (the
/// leader's trajectory plus its slot), m, from the vehicles' true states.
fn off_mission_m(m: &Mission, nodes: &[quadform_sim::link::VehicleNode], t_s: f64) -> f64 {
    let r = m.trajectory.sample(t_s).position_m;
    nodes.iter().zip(&m.vehicles).map(|(x, v)| (x.vehicle.state.position_m - r - v.offset_m).norm()).fold(0.0, f64::max)
}
