//! `quadform sim`: the simulated vehicles as PX4-SITL-style MAVLink endpoints over UDP.
//!
//! Builds the vehicles (from a mission, or a grid of landed vehicles) and hands them to the
//! sim crate's fleet runner, which owns the sockets and the real-time loop. With `--view`, it
//! also serves the live view (docs/view.md): the runner's observer is handed the vehicles every
//! so many physics ticks (≤ 25 frames a wall-clock second at any speed factor), `view::fleet`
//! makes a frame of them, and the frame is swapped into the view's latest-frame channel, which
//! never waits; the JSON and the sockets are the server thread's.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use nalgebra::{UnitQuaternion, Vector3};
use quadform_sim::autopilot::Autopilot;
use quadform_sim::fleet::{self, FleetOptions};
use quadform_sim::link::{GeoPoint, VehicleNode};
use quadform_sim::{Airframe, AttitudeGains, Ground, Profile, RigidBodyState, Sensors, Vehicle, Wind};

use crate::cli::{Failure, SimArgs};
use crate::mission::Mission;

/// Why a vehicle given to `--fail-preflight` refuses to arm (after "Arming denied: ").
pub const PREFLIGHT_FAULT: &str = "accel 0 uncalibrated (injected)";

pub fn run(args: &SimArgs) -> Result<(), Failure> {
    let ports = args.ports.plan().map_err(Failure::input)?;
    let key = args.signing_key.as_deref().map(super::key::load).transpose()?;
    let link = args.link.impairment().map_err(Failure::input)?;
    let home = GeoPoint { lat_deg: args.home_lat_deg, lon_deg: args.home_lon_deg, alt_m: args.home_alt_m };
    if !(home.lat_deg.abs() < 89.0 && home.lon_deg.abs() <= 180.0 && home.alt_m.is_finite()) {
        return Err(Failure::input("--home-lat-deg must be within ±89°, --home-lon-deg within ±180°"));
    }
    let mut scene_mission = None;
    let vehicles = match (&args.mission, args.vehicles) {
        (Some(path), None) => {
            if !args.disturbances.is_empty() {
                return Err(Failure::input(
                    "the wind and noise options are for --vehicles N; with --mission, set them in its [world] and [sensors] (docs/missions.md)",
                ));
            }
            let mut m = Mission::load(path).map_err(|e| Failure::input(e.to_string()))?;
            if let Some(stack) = args.autopilot {
                m.autopilot = stack;
            }
            let vehicles = crate::lockstep::vehicles_for(&m)
                .into_iter()
                .zip(&m.vehicles)
                .map(|(v, mv)| ((mv.network, mv.system_id), v))
                .collect::<Vec<_>>();
            scene_mission = Some(m);
            vehicles
        }
        (None, Some(n)) => {
            let per_network = usize::from(args.per_network);
            if n == 0 || n.div_ceil(per_network) > usize::from(u16::MAX) + 1 {
                return Err(Failure::input(format!(
                    "--vehicles {n}: between 1 and {} ({} networks of --per-network {per_network})",
                    (usize::from(u16::MAX) + 1) * per_network,
                    usize::from(u16::MAX) + 1
                )));
            }
            if !(args.spacing_m.is_finite() && args.spacing_m > 0.0) {
                return Err(Failure::input("--spacing-m must be a positive number"));
            }
            let airframe = Airframe::paper();
            let profile = match args.profile.as_str() {
                "realistic" => Profile::realistic(&airframe, 2.5),
                "ideal" => Profile::ideal(),
                other => return Err(Failure::input(format!("--profile must be ideal or realistic, not {other}"))),
            };
            let (wind, noise) = args.disturbances.models().map_err(Failure::input)?;
            if !wind.is_calm() && profile.drag_coefficient_nspm == 0.0 {
                return Err(Failure::input(
                    "--wind-mps/--gust-std-mps: the ideal profile has no drag, so a wind would do nothing; use --profile realistic",
                ));
            }
            let side = (n as f64).sqrt().ceil() as usize;
            (0..n)
                .map(|i| {
                    let p = Vector3::new(args.spacing_m * (i / side) as f64, args.spacing_m * (i % side) as f64, 0.0);
                    let mut s = RigidBodyState::at_rest(p);
                    s.attitude = UnitQuaternion::identity();
                    (
                        ((i / per_network) as u16, (i % per_network + 1) as u8),
                        Vehicle::new(airframe, profile, AttitudeGains::default(), s, Some(Ground { z_m: 0.0 }))
                            .with_stack(args.autopilot.unwrap_or_default())
                            .with_wind(Wind::new(wind, i))
                            .with_sensors(Sensors::new(noise, i)),
                    )
                })
                .collect()
        }
        _ => return Err(Failure::input("give either --mission MISSION or --vehicles N")),
    };
    if let Some(id) = args.fail_preflight.iter().find(|id| !vehicles.iter().any(|(v, _)| *v == (0, **id))) {
        return Err(Failure::input(format!("--fail-preflight {id}: there is no vehicle {id} on network 0")));
    }
    let stack = vehicles.first().map_or(quadform_sim::FlightStack::Quadform, |(_, v)| v.stack());
    // Simulated time 0 is the wall clock now: signing timestamps run on from it.
    let epoch = fleet::wall_signing_timestamp();
    let nodes: Vec<VehicleNode> = vehicles
        .into_iter()
        .map(|((network, id), v)| {
            let mut ap = Autopilot::for_stack(v.stack(), &v.airframe, &v.profile, v.law.gains);
            if network == 0 && args.fail_preflight.contains(&id) {
                ap.fail_preflight_check(PREFLIGHT_FAULT);
            }
            let node = VehicleNode::new(id, v, ap, home, 0.0).on_network(network);
            match &key {
                Some(k) => node.with_signing(k.clone(), epoch),
                None => node,
            }
        })
        .collect();
    let n = nodes.len();
    let members: Vec<(u16, quadform_sim::FlightStack)> = nodes.iter().map(|v| (v.network, v.stack())).collect();
    let offset = args.ports.network_port_offset;
    let plan = quadform_sim::link::fleet_ports(&ports, offset, &members).map_err(Failure::input)?;
    let view = match &args.view {
        Some(addr) => {
            let addr = crate::view::server::parse_addr(addr).map_err(Failure::input)?;
            let source = match &args.mission {
                Some(path) => format!("quadform sim --mission {}", path.display()),
                None => format!("quadform sim --vehicles {n}"),
            };
            let scene = crate::view::fleet::scene(&nodes, scene_mission.as_ref(), source);
            let (tap, server) = crate::view::server::serve_live(addr, &scene).map_err(Failure::input)?;
            if let Some(w) = crate::view::server::exposure_warning(&server.addr) {
                eprintln!("{w}");
            }
            // Printed even with --quiet: the user asked for the page.
            crate::say!("view        {} (read-only; served while the simulator runs)", server.url());
            Some((tap, server))
        }
        None => None,
    };
    if !args.quiet {
        let mut networks: Vec<u16> = members.iter().map(|m| m.0).collect();
        networks.dedup();
        let several = networks.len() > 1 || networks.first().is_some_and(|&k| k != 0);
        crate::say!(
            "quadform sim: {n} vehicle{}{}, {stack} inner loop, {}× real time",
            if n == 1 { "" } else { "s" },
            if several {
                format!(" on {} MAVLink networks (network k: network 0's ports + k · {offset})", networks.len())
            } else {
                format!(" (system ids 1–{n})")
            },
            args.speed_factor
        );
        networks.sort_unstable();
        networks.dedup();
        for &k in &networks {
            let on_k: Vec<usize> = (0..n).filter(|&i| members[i].0 == k).collect();
            let (Some(&a), Some(&b)) = (on_k.first(), on_k.last()) else { continue };
            if several {
                let ids: Vec<u8> = on_k.iter().map(|&i| nodes[i].system_id).collect();
                crate::say!(
                    "  network {k}: {} vehicle{} (system ids {}–{})",
                    on_k.len(),
                    if on_k.len() == 1 { "" } else { "s" },
                    ids.iter().min().copied().unwrap_or(1),
                    ids.iter().max().copied().unwrap_or(1)
                );
            }
            let (first, last) = (plan[a], plan[b]);
            let indent = if several { "    " } else { "  " };
            crate::say!(
                "{indent}offboard links: bind {}–{}, send to {}–{}",
                first.offboard_bind.port(),
                last.offboard_bind.port(),
                first.offboard_remote.port(),
                last.offboard_remote.port()
            );
            if first.gcs_remote == last.gcs_remote {
                crate::say!(
                    "{indent}ground-station links: bind {}–{}, send to {}",
                    first.gcs_bind.port(),
                    last.gcs_bind.port(),
                    first.gcs_remote
                );
            } else {
                crate::say!(
                    "{indent}ground-station links: bind {}–{}, send to {}–{} (ArduPilot SITL's plan: instance N adds 10·N)",
                    first.gcs_bind.port(),
                    last.gcs_bind.port(),
                    first.gcs_remote.port(),
                    last.gcs_remote.port()
                );
            }
        }
        if let Some(path) = &args.signing_key {
            crate::say!(
                "  MAVLink 2 signing with the key in {}: unsigned and wrongly signed frames are refused",
                path.display()
            );
        }
        if !args.fail_preflight.is_empty() {
            let ids: Vec<String> = args.fail_preflight.iter().map(u8::to_string).collect();
            crate::say!("  failing a preflight check (arming refused): vehicle {}", ids.join(", "));
        }
        if !link.is_none() {
            crate::say!("  link impaired: {}", describe_link(&link));
        }
        crate::say!("  Ctrl-C stops.");
    }
    let options = FleetOptions {
        ports,
        network_port_offset: offset,
        speed_factor: args.speed_factor,
        duration_s: args.duration_s,
        link,
        realtime: !args.realtime.no_realtime,
        ..FleetOptions::default()
    };
    let stop = Arc::new(AtomicBool::new(false));
    let report = match view {
        None => fleet::run(nodes, options, stop),
        Some((tap, server)) => {
            let mut frames = crate::view::fleet::FleetView::default();
            let mut publish = |now_s: f64, nodes: &[VehicleNode]| tap.publish(frames.frame(now_s, nodes));
            let observer = fleet::Observer {
                every_ticks: view_every_ticks(options.physics_dt_s, options.speed_factor),
                observe: &mut publish,
            };
            let report = fleet::run_observed(nodes, options, stop, Some(observer));
            server.stop();
            report
        }
    }
    .map_err(Failure::input)?;
    if !args.quiet {
        crate::say!(
            "ran {:.1} s of simulated time in {:.1} s: {} physics ticks, {:.3} % on time (worst {:.2} ms late), CPU {}",
            report.sim_time_s,
            report.wall_time_s,
            report.ticks,
            100.0 * report.on_time_fraction(),
            report.worst_lateness_s * 1e3,
            report.cpu_time_s.map_or("unknown".to_string(), |c| format!(
                "{:.1} s ({:.0} % of one core)",
                c,
                100.0 * c / report.wall_time_s.max(1e-9)
            )),
        );
        crate::say!(
            "frames: {} in ({} dropped), {} out in {} datagrams ({:.0} a second; {} send errors)",
            report.frames_in,
            report.dropped_in,
            report.frames_out,
            report.datagrams_out,
            report.datagrams_out as f64 / report.wall_time_s.max(1e-9),
            report.send_errors
        );
        if report.withheld_frames > 0 {
            crate::say!(
                "{} streamed frames withheld from ports nobody listens on (their heartbeats still went; \
                 the streams start within a second of someone listening: docs/simulator.md)",
                report.withheld_frames
            );
        }
        if report.shed_frames > 0 {
            tracing::warn!(
                "the sending thread fell behind and dropped {} of {} frames ({:.2} %) more than {} ms old: \
                 more telemetry than this machine sends (fewer vehicles, or a commander that asks for \
                 fewer streams, with SET_MESSAGE_INTERVAL)",
                report.shed_frames,
                report.frames_out,
                100.0 * report.shed_frames as f64 / report.frames_out.max(1) as f64,
                quadform_sim::fleet::MAX_SEND_LAG.as_millis()
            );
        }
        if key.is_some() {
            let r = report.refused_in;
            crate::say!(
                "signing: refused {} unsigned, {} wrongly signed, {} replayed, {} stale-stream frames",
                r.unsigned,
                r.bad_signature,
                r.replay,
                r.old_stream
            );
        }
        if let Some(l) = report.link {
            crate::say!("link impairment: {l}");
        }
    }
    Ok(())
}

/// Physics ticks between two view frames: at most [`crate::view::model::LIVE_RATE_HZ`] frames
/// a wall-clock second, whatever the step and the speed factor (at 1 kHz and real time, 40).
pub fn view_every_ticks(physics_dt_s: f64, speed_factor: f64) -> u64 {
    let ticks = (speed_factor / (crate::view::model::LIVE_RATE_HZ * physics_dt_s)).ceil();
    if ticks.is_finite() && ticks >= 1.0 {
        ticks as u64
    } else {
        1
    }
}

/// One line for an impairment: each direction's loss, delay ± jitter, duplication, reordering.
pub fn describe_link(link: &quadform_sim::link::impair::LinkImpairment) -> String {
    let one = |c: &quadform_sim::link::impair::ImpairConfig| {
        format!(
            "loss {}, delay {} ± {} ms, duplicate {}, reorder {}",
            c.loss_probability,
            c.delay_s * 1e3,
            c.jitter_s * 1e3,
            c.duplicate_probability,
            c.reorder_probability
        )
    };
    format!("uplink {}; downlink {}; seed {}", one(&link.uplink), one(&link.downlink), link.seed)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_view_gets_at_most_25_frames_a_wall_clock_second_at_any_speed() {
        assert_eq!(super::view_every_ticks(0.001, 1.0), 40);
        assert_eq!(super::view_every_ticks(0.001, 10.0), 400);
        assert_eq!(super::view_every_ticks(0.001, 0.5), 20);
        assert_eq!(super::view_every_ticks(0.1, 1.0), 1);
        assert_eq!(super::view_every_ticks(0.0, 1.0), 1);
    }
}
