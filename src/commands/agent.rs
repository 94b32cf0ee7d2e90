//! `quadform agent MISSION --id N --vehicle URL --swarm URL… --start-at UNIX_S`: one vehicle's
//! agent of a decentralised formation.
//!
//! An agent is `quadform fly` narrowed to one vehicle: the same sequence and control core, in
//! agent mode ([`crate::commander::flight::AgentRole`]) — it commands only its own vehicle,
//! hears its topology neighbours through the swarm network, forwards its own vehicle's
//! telemetry (and its heartbeat) there, and starts the mission clock at the agreed instant. So
//! this module only checks the agent's options and hands them to `fly`.

use crate::cli::{AgentArgs, AgentSpec, Failure, FlyArgs, LinkArgs, PortArgs};

pub fn run(args: &AgentArgs) -> Result<(), Failure> {
    if !args.start_at.is_finite() || args.start_at <= 0.0 {
        return Err(Failure::input(format!(
            "--start-at {} must be a Unix time in seconds, e.g. $(( $(date +%s) + 20 ))",
            args.start_at
        )));
    }
    let now_unix_s =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    if args.start_at < now_unix_s - 3600.0 {
        return Err(Failure::input(format!(
            "--start-at {} is {:.0} s in the past: give every agent the same start a little in the future",
            args.start_at,
            now_unix_s - args.start_at
        )));
    }
    let fly = FlyArgs {
        mission: args.mission.clone(),
        autopilot: None,
        external: false,
        connect: vec![(0, args.vehicle.clone())],
        gcs_system_id: args.gcs_system_id,
        out: args.out.clone(),
        plot: false,
        log: args.log.clone(),
        preflight_timeout_s: args.preflight_timeout_s,
        resume: false,
        no_rejoin: args.no_rejoin,
        view: args.view.clone(),
        agent: Some(AgentSpec { id: args.id, swarm: args.swarm.clone(), start_at_unix_s: args.start_at }),
        ports: PortArgs {
            host: "127.0.0.1".to_string(),
            offboard_bind_base: 14580,
            offboard_remote_base: 14540,
            gcs_bind_base: 18570,
            gcs_remote_port: 14550,
            network_port_offset: quadform_sim::link::NETWORK_PORT_OFFSET,
        },
        signing_key: args.signing_key.clone(),
        link: LinkArgs::default(),
        realtime: args.realtime,
        quiet: args.quiet,
    };
    super::fly::run(&fly)
}
