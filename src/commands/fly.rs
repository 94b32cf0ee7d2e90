//! `quadform fly MISSION`: fly a mission's vehicles over MAVLink, then write what happened —
//! also when the flight failed or was stopped (a user who aborts still wants the record).

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Instant;

use crate::cli::{Failure, FlyArgs};
use crate::commander::flight::{AgentRole, CommanderConfig, STOPPED};
use crate::commander::shell::{fly, FlyOptions, Outcome};
use crate::mission::Mission;
use crate::record::summary::{CommanderSummary, Summary};
use crate::record::{csv, plot};

/// The fastest setpoint stream `fly` sends, Hz (PX4's offboard and a radio link both want less).
pub const MAX_RATE_HZ: f64 = 250.0;

pub fn run(args: &FlyArgs) -> Result<(), Failure> {
    let mut mission = Mission::load(&args.mission).map_err(|e| Failure::input(e.to_string()))?;
    if let Some(stack) = args.autopilot {
        mission.autopilot = stack;
    }
    if let Some(problem) = mission.stack_problem() {
        return Err(Failure::input(format!("{}: {problem}", args.mission.display())));
    }
    if let (Some(problem), Some(_)) = (mission.multi_network_problem(), &args.agent) {
        return Err(Failure::input(format!("{}: {problem}", args.mission.display())));
    }
    crate::commander::networks::check_connect(&mission, &args.connect)
        .map_err(|e| Failure::input(format!("{}: {e}", args.mission.display())))?;
    if mission.control_rate_hz > MAX_RATE_HZ {
        return Err(Failure::input(format!(
            "{}: control_rate_hz = {} is more than quadform fly streams (at most {MAX_RATE_HZ} Hz of setpoints per vehicle); \
             use a mission with control_rate_hz ≤ {MAX_RATE_HZ}, or fly it in lockstep with quadform simulate",
            args.mission.display(),
            mission.control_rate_hz
        )));
    }
    let ports = args.ports.plan().map_err(Failure::input)?;
    let signing_key = args.signing_key.as_deref().map(super::key::load).transpose()?;
    if !(args.preflight_timeout_s.is_finite() && args.preflight_timeout_s > 0.0) {
        return Err(Failure::input(format!(
            "--preflight-timeout-s {} must be a positive number of seconds",
            args.preflight_timeout_s
        )));
    }
    let link = args.link.impairment().map_err(Failure::input)?;
    let embedded = !args.external && args.connect.is_empty();
    if args.link.any() && !embedded {
        return Err(Failure::input(
            "--link-* impairs the embedded simulator's links; with --external or --connect the links are real (impair them with `quadform sim --link-*`)",
        ));
    }
    if args.resume && embedded {
        return Err(Failure::input(
            "--resume takes over vehicles that are already flying; the embedded simulator's start on the ground: \
             use it with --external or --connect",
        ));
    }
    let agent = match &args.agent {
        Some(a) => {
            let Some(own) = mission.vehicles.iter().position(|v| v.system_id == a.id) else {
                let ids: Vec<String> = mission.vehicles.iter().map(|v| v.id.to_string()).collect();
                return Err(Failure::input(format!(
                    "--id {}: {} has no such vehicle (its ids: {})",
                    a.id,
                    args.mission.display(),
                    ids.join(", ")
                )));
            };
            if mission.centre_feedforward == crate::control::CentreFeedforward::Solved && !args.quiet {
                crate::say!(
                    "note: {} uses centre_feedforward = \"solved\", which couples every follower; an agent hears only \
                     its neighbours, so it is approximate here and may ring: \"leader\" suits agents (docs/agents.md)",
                    args.mission.display()
                );
            }
            // The start in commander time is fixed when the shell's clock starts.
            Some(AgentRole { own, start_at_s: f64::NAN })
        }
        None => None,
    };
    let config = CommanderConfig {
        preflight_timeout_s: args.preflight_timeout_s,
        resume: args.resume,
        agent,
        rejoin_after_s: if args.no_rejoin { None } else { Some(crate::commander::flight::REJOIN_AFTER_S) },
        ..CommanderConfig::for_mission(&mission)
    };
    let (view, server) = match &args.view {
        Some(addr) => {
            let addr = crate::view::server::parse_addr(addr).map_err(Failure::input)?;
            let scene = crate::view::model::Scene::for_mission(&mission, "live", args.mission.display().to_string());
            let (tap, server) = crate::view::server::serve_live(addr, &scene).map_err(Failure::input)?;
            if let Some(w) = crate::view::server::exposure_warning(&server.addr) {
                eprintln!("{w}");
            }
            // Printed even with --quiet: the user asked for the page.
            crate::say!("view        {} (read-only; served while the flight runs)", server.url());
            (Some(tap), Some(server))
        }
        None => (None, None),
    };
    let options = FlyOptions {
        ports,
        embedded,
        quiet: args.quiet,
        log: args.log.clone(),
        config,
        connect: args.connect.clone(),
        network_port_offset: args.ports.network_port_offset,
        gcs_system_id: args.gcs_system_id,
        signing_key,
        swarm: args.agent.as_ref().map_or_else(Vec::new, |a| a.swarm.clone()),
        start_at_unix_s: args.agent.as_ref().map(|a| a.start_at_unix_s),
        link,
        view,
        realtime: !args.realtime.no_realtime,
    };
    if mission.vehicles.iter().any(|v| v.system_id == args.gcs_system_id) && !args.quiet {
        crate::say!(
            "note: vehicle {0} has the commander's system id {0}; vehicles tell them apart by component \
             (quadform's simulator does; give another with --gcs-system-id if yours do not)",
            args.gcs_system_id
        );
    }
    if !args.quiet {
        let several = crate::commander::networks::networks_of(&mission).len() > 1;
        let links: Vec<String> = crate::commander::shell::endpoints(&options, &mission)
            .map_err(Failure::input)?
            .iter()
            .map(|(k, e)| if several { format!("net{k}={e}") } else { e.to_string() })
            .collect();
        let where_ = if options.embedded && several {
            format!(
                "the embedded simulator's {} MAVLink networks (network k: network 0's ports + k · {})",
                crate::commander::networks::networks_of(&mission).len(),
                options.network_port_offset
            )
        } else if options.embedded {
            "the embedded simulator".to_string()
        } else {
            format!("external vehicles on {}", links.join(", "))
        };
        match &args.agent {
            None => crate::say!(
                "quadform fly: {} ({} vehicles) on {where_}, {} Hz setpoints; Ctrl-C lands",
                mission.name,
                mission.vehicle_count(),
                mission.control_rate_hz
            ),
            Some(a) => {
                let swarm: Vec<String> = a.swarm.iter().map(ToString::to_string).collect();
                let now_unix_s =
                    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
                crate::say!(
                    "quadform agent: vehicle {} of {} on {}, swarm {}; the mission starts in {:.1} s; Ctrl-C lands it",
                    a.id,
                    mission.name,
                    links.join(", "),
                    swarm.join(", "),
                    a.start_at_unix_s - now_unix_s
                );
            }
        }
        if let Some(path) = &args.signing_key {
            crate::say!(
                "  MAVLink 2 signing with the key in {}: everything sent is signed, unsigned telemetry refused",
                path.display()
            );
        }
    }
    let started = Instant::now();
    let outcome = fly(&mission, &options, Arc::new(AtomicBool::new(false))).map_err(Failure::run)?;
    let wall = started.elapsed().as_secs_f64();
    if let Some(s) = server {
        s.stop();
    }
    let summary = write_outputs(args, &mission, &outcome, wall)?;
    if !args.quiet {
        report(&summary);
        if let Some(l) = outcome.link {
            crate::say!("link        {}", crate::commands::sim::describe_link(&link));
            crate::say!("            {l}");
        }
    }
    if let Some(w) = summary.separation_warning() {
        eprintln!("{w}");
    }
    match outcome.failure {
        Some(why) if why == STOPPED => Err(Failure::interrupted(format!("{why}; every vehicle landed and disarmed"))),
        Some(why) => Err(Failure::run(why)),
        None => Ok(()),
    }
}

fn write_outputs(args: &FlyArgs, mission: &Mission, outcome: &Outcome, wall_s: f64) -> Result<Summary, Failure> {
    let flight = &outcome.flight;
    let mut summary = Summary::new(mission, &flight.result, wall_s);
    summary.phases = flight.phases.clone();
    let mut commander = CommanderSummary::new(flight, &outcome.stats, mission.control_rate_hz);
    if let (Some(stats), Ok(link)) = (&outcome.link, args.link.impairment()) {
        commander.link = Some(crate::record::summary::LinkSummary::new(&link, stats));
    }
    summary.commander = Some(commander);
    summary.simulator = outcome.simulator.as_ref().map(crate::record::summary::SimulatorSummary::new);
    let Some(dir) = &args.out else { return Ok(summary) };
    std::fs::create_dir_all(dir).map_err(|e| Failure::input(format!("cannot create {}: {e}", dir.display())))?;
    let csv_path = dir.join("trajectory.csv");
    let mut file =
        std::fs::File::create(&csv_path).map_err(|e| Failure::run(format!("{}: {e}", csv_path.display())))?;
    csv::write(&mut file, &flight.result.samples, &mission.vehicles)
        .map_err(|e| Failure::run(format!("{}: {e}", csv_path.display())))?;
    let text = serde_json::to_string_pretty(&summary).map_err(|e| Failure::run(e.to_string()))?;
    std::fs::write(dir.join("summary.json"), text + "\n").map_err(|e| Failure::run(e.to_string()))?;
    if args.plot && !flight.result.samples.is_empty() {
        plot::draw(dir, mission, &flight.result)
            .map_err(|e| Failure::run(format!("drawing the figures failed: {e:#}")))?;
    }
    if !args.quiet {
        crate::say!("output      {}", dir.display());
    }
    Ok(summary)
}

fn report(summary: &Summary) {
    let cm = |k: &str| summary.formation_error_m.get(k).map_or("-".to_string(), |v| format!("{:.2} cm", v * 100.0));
    crate::say!(
        "formation   error at 2 s {}, 5 s {}, end {}; settled to 5 cm at {}",
        cm("2"),
        cm("5"),
        cm("end"),
        summary.settling_time_5cm_s.map_or("never".to_string(), |t| format!("{t:.2} s"))
    );
    for p in &summary.phases {
        crate::say!("phase       {:<10} {:7.2} → {:7.2} s", p.name, p.start_s, p.end_s);
    }
    if let Some(c) = &summary.commander {
        crate::say!(
            "commander   tick p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs (its own CPU p50 {:.0} µs, p99 {:.0} µs); late ticks {}{}; setpoints {:.2} Hz per vehicle (lowest {:.2} Hz)",
            c.tick_us.p50,
            c.tick_us.p99,
            c.tick_us.max,
            c.tick_cpu_us.p50,
            c.tick_cpu_us.p99,
            c.late_ticks,
            if c.realtime { " (real-time)" } else { "" },
            c.setpoint_rate_hz_mean,
            c.setpoint_rate_hz_min
        );
    }
    if let Some(s) = &summary.simulator {
        crate::say!(
            "simulator   {:.3} % of {} physics ticks on time (worst {:.1} ms late); {} datagrams sent ({:.0} a second), {} frames shed, {} withheld from a port nobody listens on, {} send errors",
            s.on_time_percent,
            s.physics_ticks,
            s.worst_late_ms,
            s.datagrams_sent,
            s.datagrams_per_s,
            s.frames_shed,
            s.frames_withheld,
            s.send_errors
        );
    }
}
