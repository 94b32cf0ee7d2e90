//! The formation part of a mission: who flies (`[[vehicle]]` tables or the compact `[vehicles]`
//! block), which slot each holds (explicit `offset_m` or a `[formation] shape`), how the slots
//! turn (`frame`), and who hears whom (`topology`).
//!
//! It is one step of validation because these keys constrain each other: a shape forbids
//! per-vehicle offsets, the compact form needs a shape and a ground, ids name vehicles in the
//! edges and the leader, and the topology's chain and ring follow the slot order. Every refusal
//! points at the key that caused it, with a hint (see `error.rs`). The geometry of the shapes is
//! in `shapes.rs`, the turning frame in `control/frame.rs`.

use nalgebra::{UnitQuaternion, Vector3};
use quadform_sim::{FlightStack, Ground, RigidBodyState};

use super::file::{FormationSection, MissionFile, VehiclesSection, S};
use super::shapes::{follower_slots, Shape};
use super::{finite, positive, vector, Locator, MissionError, MissionVehicle};
use crate::control::frame::{rotate_fixed, velocity_heading};
use crate::control::{FormationFrame, Topology};
use crate::trajectory::Trajectory;

/// Below this horizontal speed a velocity frame holds its direction, unless the mission says
/// otherwise (`frame_min_speed_mps`), m/s.
pub const DEFAULT_FRAME_MIN_SPEED_MPS: f64 = 0.02;

/// The most vehicles a mission may hold (lockstep runs them; `fly` at most 255).
pub const MAX_VEHICLES: usize = 100_000;

/// The most vehicles one MAVLink network holds: system ids are 8-bit, 0 is no one.
pub const NETWORK_SIZE: usize = 255;

/// The wedge's default half-angle (`angle_deg`), degrees.
pub const DEFAULT_WEDGE_ANGLE_DEG: f64 = 45.0;

/// What the formation keys come to.
pub(super) struct Formation {
    pub leader: usize,
    pub vehicles: Vec<MissionVehicle>,
    pub topology: Topology,
    pub frame: FormationFrame,
    pub assign: SlotAssign,
}

/// `[vehicles] assign`: which follower takes which follower slot.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SlotAssign {
    /// In id order (and every `[[vehicle]]` table's own offset).
    #[default]
    Id,
    /// The assignment that minimises the squared distances from where the followers start.
    Nearest,
}

/// For `[vehicles] assign = "nearest"`: the slot index each vehicle takes, the followers
/// (every vehicle but `leader`, who keeps its own) given the follower slots that minimise the
/// sum of squared distances from `positions` to `targets` (the slots where they are flown to).
pub fn nearest_slots(positions: &[Vector3<f64>], targets: &[Vector3<f64>], leader: usize) -> Vec<usize> {
    let n = positions.len();
    let mut slot_of: Vec<usize> = (0..n).collect();
    let followers: Vec<usize> = (0..n).filter(|&i| i != leader).collect();
    let cost: Vec<Vec<f64>> = followers
        .iter()
        .map(|&i| followers.iter().map(|&k| (positions[i] - targets[k]).norm_squared()).collect())
        .collect();
    for (r, c) in crate::control::assignment::assign(&cost).into_iter().enumerate() {
        slot_of[followers[r]] = followers[c];
    }
    slot_of
}

/// What the rest of the mission tells the formation.
pub(super) struct Context<'a> {
    pub trajectory: &'a Trajectory,
    pub ground: Option<Ground>,
    pub yaw_rad: f64,
    pub duration_s: f64,
    pub control_rate_hz: f64,
}

/// How the vehicles are listed.
enum List<'a> {
    Tables(&'a [S<super::file::VehicleSection>]),
    Compact(&'a S<VehiclesSection>),
}

/// `[vehicles] autopilot`: the flight stack every vehicle runs (quadform unless set).
pub(super) fn autopilot(f: &MissionFile, loc: &Locator) -> Result<FlightStack, MissionError> {
    let Some(key) = f.vehicle_block.as_ref().and_then(|b| b.get_ref().autopilot.as_ref()) else {
        return Ok(FlightStack::default());
    };
    key.get_ref().parse::<FlightStack>().map_err(|_| {
        loc.error(
            key.span(),
            format!("unknown autopilot \"{}\"", key.get_ref()),
            Some("use \"quadform\" (quadform's own attitude law, the default), \"px4\" (PX4's attitude and rate controllers) or \"ardupilot\" (ArduCopter's); see docs/autopilots.md".to_string()),
        )
    })
}

pub(super) fn formation(f: &MissionFile, loc: &Locator, cx: &Context) -> Result<Formation, MissionError> {
    let fs = &f.formation;
    let list = match (&f.vehicle_block, f.vehicles.is_empty()) {
        (Some(block), false) if block.get_ref().only_autopilot() => List::Tables(&f.vehicles),
        (Some(block), false) => {
            return Err(loc.error(
                block.span(),
                "[vehicles] and [[vehicle]] tables cannot be mixed",
                Some(
                    "list every vehicle with [[vehicle]] tables, or give [vehicles] count = N and no [[vehicle]]"
                        .to_string(),
                ),
            ))
        }
        (Some(block), true) => List::Compact(block),
        (None, _) => List::Tables(&f.vehicles),
    };

    // How many, and their ids: first_id … first_id + n − 1.
    let (n, first_id) = match list {
        List::Tables(tables) => {
            let n = tables.len();
            if n < 2 {
                // At the one vehicle there is; with none, at the leader it names.
                let span = tables.first().map_or(f.formation.leader.span(), S::span);
                return Err(loc.error(
                    span,
                    format!("a formation needs at least two [[vehicle]] entries, found {n}"),
                    Some(
                        "add one [[vehicle]] table per vehicle, with id = 1, 2, …, or a [vehicles] count = N"
                            .to_string(),
                    ),
                ));
            }
            if n > MAX_VEHICLES {
                return Err(loc.error(
                    tables[MAX_VEHICLES].span(),
                    format!("{n} vehicles: a mission holds at most {MAX_VEHICLES}"),
                    Some("split the swarm into several missions".to_string()),
                ));
            }
            (n, 1usize)
        }
        List::Compact(block) => {
            let b = block.get_ref();
            let Some(count_key) = &b.count else {
                return Err(loc.error(
                    block.span(),
                    "[vehicles] needs count = N",
                    Some("give [vehicles] count = N (with a [formation] shape), or list the vehicles with [[vehicle]] tables; alone, [vehicles] may only set autopilot".to_string()),
                ));
            };
            let count = *count_key.get_ref();
            if !(2..=MAX_VEHICLES as i64).contains(&count) {
                return Err(loc.error(
                    count_key.span(),
                    format!("count = {count}: a formation has from 2 to {MAX_VEHICLES} vehicles"),
                    Some(
                        "past 255 the vehicles are placed on several MAVLink networks (docs/missions.md, \"Networks\")"
                            .to_string(),
                    ),
                ));
            }
            let first = match &b.first_id {
                Some(v) => *v.get_ref(),
                None => 1,
            };
            let last = first.saturating_add(count - 1);
            // On one network the ids are the system ids; past it any first id from 1 will do.
            let id_max = if count <= 255 { 255 } else { i64::from(u32::MAX) };
            if first < 1 || last > id_max {
                let span = b.first_id.as_ref().map_or(count_key.span(), |v| v.span());
                return Err(loc.error(
                    span,
                    format!("ids {first} to {last} are not all MAVLink system ids (1 to 255)"),
                    Some(format!("with count = {count}, first_id can be from 1 to {}", 256 - count)),
                ));
            }
            (count as usize, first as usize)
        }
    };
    let ids = first_id..first_id + n;
    let id_range = format!("{} to {}", first_id, first_id + n - 1);

    let leader_id = *fs.leader.get_ref();
    if leader_id < 1 || !ids.contains(&(leader_id as usize)) {
        return Err(loc.error(
            fs.leader.span(),
            format!("leader = {leader_id} is not a vehicle of this mission"),
            Some(format!("use an id from {id_range}")),
        ));
    }
    let leader = leader_id as usize - first_id;

    // The slots, in the formation frame.
    let shape = shape(loc, fs, n)?;
    if let (List::Compact(block), None) = (&list, &shape) {
        return Err(loc.error(
            block.span(),
            "the compact [vehicles] form needs a formation shape",
            Some("set [formation] shape = \"line\", \"column\", \"wedge\", \"diamond\", \"ring\" or \"grid\" with spacing_m; explicit offsets need [[vehicle]] tables".to_string()),
        ));
    }
    let mut slots = vec![Vector3::zeros(); n];
    match (&shape, &list) {
        (Some((s, spacing)), _) => {
            let followers = (0..n).filter(|&i| i != leader);
            for (i, slot) in followers.zip(follower_slots(*s, *spacing, n - 1)) {
                slots[i] = slot;
            }
        }
        (None, List::Tables(tables)) => {
            for t in tables.iter() {
                let v = t.get_ref();
                let id = *v.id.get_ref();
                if let (Some(o), true) = (&v.offset_m, id >= 1 && (id as usize) <= n) {
                    slots[id as usize - 1] = vector(loc, o, "offset_m")?;
                }
            }
        }
        (None, List::Compact(_)) => {}
    }

    // The frame, and the offsets at t = 0 (NED).
    let (frame, heading0) = frame(loc, fs, cx)?;
    let offsets: Vec<Vector3<f64>> = slots.iter().map(|s| rotate_fixed(s, heading0)).collect();

    let (vehicles, assign) = match list {
        List::Tables(tables) => {
            (vehicles_from_tables(loc, tables, leader, shape.is_some(), &slots, &offsets, cx)?, SlotAssign::Id)
        }
        List::Compact(block) => vehicles_from_block(loc, block, first_id, n, leader, &shape, &slots, &offsets, cx)?,
    };
    if let Some((i, j)) = same_slots(&vehicles) {
        let span = match list {
            List::Tables(tables) => tables
                .iter()
                .map(|v| v.get_ref())
                .find(|v| *v.id.get_ref() as usize == j + 1)
                .map_or(0..0, |v| v.offset_m.as_ref().map_or(v.id.span(), |o| o.span())),
            List::Compact(block) => block.span(),
        };
        return Err(loc.error(
            span,
            format!("vehicles {} and {} have the same slot (offset_m)", i + first_id, j + first_id),
            Some("two vehicles cannot hold one slot; give each its own offset_m".to_string()),
        ));
    }

    let mut vehicles = vehicles;
    place_on_networks(loc, &list, &mut vehicles)?;
    let topology = topology(loc, fs, n, first_id, leader)?;
    check_reachable(loc, fs, &topology, leader, n, first_id)?;
    Ok(Formation { leader, vehicles, topology, frame, assign })
}

/// The first two vehicles (in index order) that share a slot, if any: every pair for a
/// formation that fits one network, the closest pair beyond (the all-pairs loop is 50 million
/// pairs at 10,000 vehicles).
fn same_slots(vehicles: &[MissionVehicle]) -> Option<(usize, usize)> {
    let n = vehicles.len();
    let same = |i: usize, j: usize| (vehicles[i].offset_m - vehicles[j].offset_m).norm() < 1e-6;
    if n <= NETWORK_SIZE {
        return (0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).find(|&(i, j)| same(i, j));
    }
    let offsets: Vec<Vector3<f64>> = vehicles.iter().map(|v| v.offset_m).collect();
    crate::metrics::closest_pair_of(&offsets).filter(|&(i, j, _)| same(i, j)).map(|(i, j, _)| (i, j))
}

/// Each vehicle's MAVLink address, `(network, system id)` (docs/missions.md, "Networks"):
/// - the networks: every `[[vehicle]]` table's `network`, or none (then quadform places them:
///   in id order, `[vehicles] per_network` (255) to a network, from network 0);
/// - the system ids: a table's `system_id`, else its id when every vehicle is on network 0
///   with an id of at most 255 (today's missions: the id is the system id), else its rank on
///   its network in id order (1, 2, …).
///
/// Refused: some tables with a network and some without, a network or system id out of range,
/// more than 255 vehicles on one network, two vehicles with the same `(network, system id)`.
fn place_on_networks(loc: &Locator, list: &List, vehicles: &mut [MissionVehicle]) -> Result<(), MissionError> {
    let n = vehicles.len();
    // Each vehicle's table (by index, as `vehicles`), for the keys an error points at.
    let tables: Vec<Option<&super::file::VehicleSection>> = match list {
        List::Tables(t) => {
            let mut by_index = vec![None; n];
            for v in t.iter().map(S::get_ref) {
                if let Some(slot) = usize::try_from(*v.id.get_ref() - 1).ok().and_then(|i| by_index.get_mut(i)) {
                    *slot = Some(v);
                }
            }
            by_index
        }
        List::Compact(_) => vec![None; n],
    };
    let id_span = |i: usize| match (list, tables[i]) {
        (_, Some(t)) => t.id.span(),
        (List::Compact(b), None) => b.span(),
        (List::Tables(_), None) => 0..0,
    };
    let per_network = match list {
        List::Compact(b) => match &b.get_ref().per_network {
            Some(k) if !(1..=NETWORK_SIZE as i64).contains(k.get_ref()) => {
                return Err(loc.error(
                    k.span(),
                    format!("per_network = {}: a MAVLink network holds from 1 to 255 vehicles", k.get_ref()),
                    Some("leave it out for 255 (system ids are 8-bit)".to_string()),
                ))
            }
            Some(k) => *k.get_ref() as usize,
            None => NETWORK_SIZE,
        },
        List::Tables(_) => NETWORK_SIZE,
    };
    let given = tables.iter().filter(|t| t.is_some_and(|t| t.network.is_some())).count();
    if given > 0 && given < n {
        let i = (0..n).find(|&i| tables[i].is_some_and(|t| t.network.is_none())).unwrap_or(0);
        return Err(loc.error(
            id_span(i),
            format!(
                "vehicle {} gives no network, and {given} other {}",
                vehicles[i].id,
                if given == 1 { "vehicle does" } else { "vehicles do" }
            ),
            Some(
                "give every [[vehicle]] its network, or none (quadform then places them: 255 to a network in id order)"
                    .to_string(),
            ),
        ));
    }
    for i in 0..n {
        let network = match tables[i].and_then(|t| t.network.as_ref()) {
            Some(k) => {
                let Ok(network) = u16::try_from(*k.get_ref()) else {
                    return Err(loc.error(
                        k.span(),
                        format!("network = {} is out of range", k.get_ref()),
                        Some("networks are numbered from 0 (the first) to 65535".to_string()),
                    ));
                };
                network
            }
            None => (i / per_network) as u16,
        };
        vehicles[i].network = network;
    }
    let one_network = vehicles.iter().all(|v| v.network == 0 && v.id <= NETWORK_SIZE as u32);
    let mut on_network = vec![0usize; usize::from(vehicles.iter().map(|v| v.network).max().unwrap_or(0)) + 1];
    let mut taken = std::collections::HashMap::with_capacity(n);
    for i in 0..n {
        let network = vehicles[i].network;
        let rank = &mut on_network[usize::from(network)];
        *rank += 1;
        if *rank > NETWORK_SIZE {
            let span = tables[i].and_then(|t| t.network.as_ref()).map_or(id_span(i), |k| k.span());
            return Err(loc.error(
                span,
                format!(
                    "vehicle {} is the 256th on network {network}: a MAVLink network holds at most 255 vehicles",
                    vehicles[i].id
                ),
                Some("move some of them to another network (network = …); system ids are 8-bit".to_string()),
            ));
        }
        let key = tables[i].and_then(|t| t.system_id.as_ref());
        let system_id = match key {
            Some(k) => match u8::try_from(*k.get_ref()) {
                Ok(s) if s >= 1 => s,
                _ => {
                    return Err(loc.error(
                        k.span(),
                        format!("system_id = {} is not a MAVLink system id", k.get_ref()),
                        Some("system ids run from 1 to 255".to_string()),
                    ))
                }
            },
            None if one_network => vehicles[i].id as u8,
            None => *rank as u8,
        };
        vehicles[i].system_id = system_id;
        if let Some(other) = taken.insert((network, system_id), i) {
            let span = key.map_or(id_span(i), |k| k.span());
            return Err(loc.error(
                span,
                format!(
                    "vehicles {} and {} are both system {system_id} on network {network}",
                    vehicles[other].id, vehicles[i].id
                ),
                Some(
                    "each (network, system id) names one vehicle: give one of them another system_id or network"
                        .to_string(),
                ),
            ));
        }
    }
    Ok(())
}

/// The shape keys of `[formation]` or of a `[[phase]]`.
pub(super) struct ShapeKeys<'a> {
    pub shape: &'a Option<S<String>>,
    pub spacing_m: &'a Option<S<f64>>,
    pub columns: &'a Option<S<i64>>,
    pub angle_deg: &'a Option<S<f64>>,
}

fn shape(loc: &Locator, fs: &FormationSection, n: usize) -> Result<Option<(Shape, f64)>, MissionError> {
    shape_of(
        loc,
        &ShapeKeys { shape: &fs.shape, spacing_m: &fs.spacing_m, columns: &fs.columns, angle_deg: &fs.angle_deg },
        n,
    )
}

/// `shape`, `spacing_m`, `columns`, `angle_deg`: a shape and its spacing, or `None` for the
/// vehicles' explicit offsets.
pub(super) fn shape_of(loc: &Locator, k: &ShapeKeys, n: usize) -> Result<Option<(Shape, f64)>, MissionError> {
    let name = k.shape.as_ref().map(|s| s.get_ref().as_str());
    let only = |span: std::ops::Range<usize>, key: &str, with: &str| {
        loc.error(
            span,
            format!("{key} is only read with shape = \"{with}\""),
            Some(format!("remove {key}, or set shape = \"{with}\"")),
        )
    };
    if let (Some(key), Some(other)) = (k.shape, name) {
        if !["offsets", "line", "column", "wedge", "diamond", "ring", "grid"].contains(&other) {
            return Err(unknown_shape(loc, key));
        }
    }
    if let (Some(c), false) = (k.columns, name == Some("grid")) {
        return Err(only(c.span(), "columns", "grid"));
    }
    if let (Some(a), false) = (k.angle_deg, name == Some("wedge")) {
        return Err(only(a.span(), "angle_deg", "wedge"));
    }
    let Some(shape_key) = k.shape else {
        if let Some(s) = k.spacing_m {
            return Err(loc.error(
                s.span(),
                "spacing_m is only read with a shape",
                Some("set shape = \"line\", \"column\", \"wedge\", \"diamond\", \"ring\" or \"grid\", or remove spacing_m".to_string()),
            ));
        }
        return Ok(None);
    };
    let shape = match shape_key.get_ref().as_str() {
        "offsets" => {
            if let Some(s) = k.spacing_m {
                return Err(loc.error(
                    s.span(),
                    "spacing_m is not read with shape = \"offsets\"",
                    Some("each [[vehicle]] gives its own offset_m; remove spacing_m".to_string()),
                ));
            }
            return Ok(None);
        }
        "line" => Shape::Line,
        "column" => Shape::Column,
        "diamond" => Shape::Diamond,
        "ring" => Shape::Ring,
        "wedge" => {
            let angle = match k.angle_deg {
                Some(a) => {
                    let x = finite(loc, a, "angle_deg")?;
                    if !(30.0..=90.0).contains(&x) {
                        return Err(loc.error(
                            a.span(),
                            format!("angle_deg = {x} is outside 30 to 90 degrees"),
                            Some("the angle between each arm and straight behind: below 30° the arms' first slots are closer than spacing_m, 90° is a line abreast".to_string()),
                        ));
                    }
                    x
                }
                None => DEFAULT_WEDGE_ANGLE_DEG,
            };
            Shape::Wedge { half_angle_rad: angle.to_radians() }
        }
        "grid" => {
            let columns = match k.columns {
                Some(c) => {
                    let x = *c.get_ref();
                    if !(1..=255).contains(&x) {
                        return Err(loc.error(
                            c.span(),
                            format!("columns = {x} is not a number of slots per row"),
                            Some(format!("use 1 to 255; leave it out for ⌈√N⌉ = {}", default_columns(n))),
                        ));
                    }
                    x as usize
                }
                None => default_columns(n),
            };
            Shape::Grid { columns }
        }
        _ => return Err(unknown_shape(loc, shape_key)),
    };
    let Some(spacing) = k.spacing_m else {
        return Err(loc.error(
            shape_key.span(),
            format!("shape = \"{}\" needs spacing_m", shape_key.get_ref()),
            Some("the distance between neighbouring slots, e.g. spacing_m = 2.0".to_string()),
        ));
    };
    let spacing = positive(loc, spacing, "spacing_m", "the distance between neighbouring slots, m, e.g. 2.0")?;
    Ok(Some((shape, spacing)))
}

fn unknown_shape(loc: &Locator, key: &S<String>) -> MissionError {
    loc.error(
        key.span(),
        format!("unknown shape \"{}\"", key.get_ref()),
        Some("use \"line\", \"column\", \"wedge\", \"diamond\", \"ring\", \"grid\" or \"offsets\" (each vehicle's offset_m)".to_string()),
    )
}

/// A grid's columns when the mission does not say: as square as it gets.
pub fn default_columns(n: usize) -> usize {
    let mut c = (n as f64).sqrt().floor() as usize;
    while c * c < n {
        c += 1;
    }
    c.max(1)
}

/// `frame` and `frame_min_speed_mps`: the control core's frame and the heading at t = 0.
fn frame(loc: &Locator, fs: &FormationSection, cx: &Context) -> Result<(FormationFrame, f64), MissionError> {
    let name = fs.frame.as_ref().map_or("fixed", |f| f.get_ref().as_str());
    if let (Some(m), false) = (&fs.frame_min_speed_mps, name == "velocity") {
        return Err(loc.error(
            m.span(),
            "frame_min_speed_mps is only read with frame = \"velocity\"",
            Some("remove it, or set frame = \"velocity\"".to_string()),
        ));
    }
    match name {
        "fixed" => Ok((FormationFrame::Fixed, 0.0)),
        "heading" => Ok((FormationFrame::Fixed, cx.yaw_rad)),
        "velocity" => {
            let min_speed_mps = match &fs.frame_min_speed_mps {
                Some(m) => positive(loc, m, "frame_min_speed_mps", "below this horizontal speed the formation keeps its last direction, m/s, e.g. 0.02")?,
                None => DEFAULT_FRAME_MIN_SPEED_MPS,
            };
            // Until the leader first moves fast enough, the formation faces where it will go.
            let dt = 1.0 / cx.control_rate_hz;
            let ticks = (cx.duration_s / dt).ceil() as usize;
            let initial = (0..=ticks)
                .map(|k| velocity_heading(&cx.trajectory.sample(k as f64 * dt), min_speed_mps, f64::NAN).0.angle_rad)
                .find(|a| a.is_finite())
                .unwrap_or(cx.yaw_rad);
            Ok((FormationFrame::Velocity { min_speed_mps, initial_heading_rad: initial }, initial))
        }
        other => Err(loc.error(
            fs.frame.as_ref().map_or(0..0, |f| f.span()),
            format!("unknown formation frame \"{other}\""),
            Some("use \"fixed\" (offsets in NED), \"heading\" (turned by yaw_deg) or \"velocity\" (turned with the leader's direction of travel)".to_string()),
        )),
    }
}

fn vehicles_from_tables(
    loc: &Locator,
    tables: &[S<super::file::VehicleSection>],
    leader: usize,
    shaped: bool,
    slots: &[Vector3<f64>],
    offsets: &[Vector3<f64>],
    cx: &Context,
) -> Result<Vec<MissionVehicle>, MissionError> {
    let n = tables.len();
    let mut vehicles: Vec<Option<MissionVehicle>> = vec![None; n];
    let sample = cx.trajectory.sample(0.0);
    for vs in tables {
        let v = vs.get_ref();
        let id = *v.id.get_ref();
        if id < 1 || id as usize > n {
            let why = if (1..=255).contains(&id) { "" } else { ": MAVLink system ids run from 1 to 255" };
            return Err(loc.error(
                v.id.span(),
                format!("vehicle id {id} is out of range{why}"),
                Some(format!("ids run from 1 to the number of vehicles ({n}), each once")),
            ));
        }
        let index = id as usize - 1;
        if vehicles[index].is_some() {
            return Err(loc.error(
                v.id.span(),
                format!("vehicle id {id} is used twice"),
                Some("each [[vehicle]] needs its own id".to_string()),
            ));
        }
        if let (Some(o), true) = (&v.offset_m, shaped) {
            return Err(loc.error(
                o.span(),
                format!("vehicle {id} gives offset_m, but the formation has a shape"),
                Some("the shape gives every slot: remove offset_m, or set [formation] shape = \"offsets\" and give every vehicle its offset_m".to_string()),
            ));
        }
        let (position_m, default_velocity) = match &v.position_m {
            Some(p) => (vector(loc, p, "position_m")?, Vector3::zeros()),
            None if index == leader && cx.trajectory.is_external() => {
                return Err(loc.error(
                    vs.span(),
                    format!("vehicle {id} leads an external trajectory, and has no position_m"),
                    Some("an external leader has no trajectory to start on: give it its position_m".to_string()),
                ))
            }
            None if index == leader => (sample.position_m, sample.velocity_mps),
            None => {
                return Err(loc.error(
                    vs.span(),
                    format!("vehicle {id} has no position_m"),
                    Some(
                        "followers need a starting position; the leader starts on its trajectory when it has none"
                            .to_string(),
                    ),
                ))
            }
        };
        let velocity_mps = match &v.velocity_mps {
            Some(p) => vector(loc, p, "velocity_mps")?,
            None => default_velocity,
        };
        let yaw = match &v.yaw_deg {
            Some(y) => finite(loc, y, "yaw_deg")?.to_radians(),
            None => cx.yaw_rad,
        };
        if let (Some(g), Some(p)) = (cx.ground, &v.position_m) {
            if position_m.z > g.z_m + 1e-9 {
                return Err(loc.error(
                    p.span(),
                    format!(
                        "vehicle {id} starts {:.3} m below the ground (z = {} > ground z_m = {})",
                        position_m.z - g.z_m,
                        position_m.z,
                        g.z_m
                    ),
                    Some(
                        "NED: z grows downwards; a vehicle on the ground has z = z_m, one in the air z < z_m"
                            .to_string(),
                    ),
                ));
            }
        }
        vehicles[index] = Some(MissionVehicle {
            id: id as u32,
            network: 0,
            system_id: 0,
            initial_state: at_rest(position_m, velocity_mps, yaw),
            offset_m: offsets[index],
            slot_m: slots[index],
        });
    }
    Ok(vehicles.into_iter().flatten().collect())
}

#[allow(clippy::too_many_arguments)]
fn vehicles_from_block(
    loc: &Locator,
    block: &S<VehiclesSection>,
    first_id: usize,
    n: usize,
    leader: usize,
    shape: &Option<(Shape, f64)>,
    slots: &[Vector3<f64>],
    offsets: &[Vector3<f64>],
    cx: &Context,
) -> Result<(Vec<MissionVehicle>, SlotAssign), MissionError> {
    let b = block.get_ref();
    let Some(ground) = cx.ground else {
        return Err(loc.error(
            block.span(),
            "the compact [vehicles] form starts every vehicle on the ground, and this mission has none",
            Some("add [ground] z_m = 0.0 (or list the vehicles with [[vehicle]] tables and position_m)".to_string()),
        ));
    };
    let spacing = shape.map_or(1.0, |(_, s)| s);
    let start = b.start.as_ref().map_or("shape", |s| s.get_ref().as_str());
    if let (Some(s), false) = (&b.start_spacing_m, start == "grid") {
        return Err(loc.error(
            s.span(),
            "start_spacing_m is only read with start = \"grid\"",
            Some("remove it, or set start = \"grid\"".to_string()),
        ));
    }
    let origin = cx.trajectory.sample(0.0).position_m;
    let positions: Vec<Vector3<f64>> = match start {
        "shape" => offsets.iter().map(|o| Vector3::new(origin.x + o.x, origin.y + o.y, ground.z_m)).collect(),
        "grid" => {
            let d = match &b.start_spacing_m {
                Some(s) => positive(loc, s, "start_spacing_m", "the distance between neighbours on the starting grid, m")?,
                None => spacing,
            };
            let columns = default_columns(n);
            let rows = n.div_ceil(columns);
            let (mid_row, mid_col) = ((rows - 1) as f64 / 2.0, (columns - 1) as f64 / 2.0);
            (0..n)
                .map(|k| {
                    let (r, c) = ((k / columns) as f64, (k % columns) as f64);
                    Vector3::new(origin.x - (r - mid_row) * d, origin.y + (c - mid_col) * d, ground.z_m)
                })
                .collect()
        }
        other => {
            return Err(loc.error(
                b.start.as_ref().map_or(block.span(), |s| s.span()),
                format!("unknown start \"{other}\""),
                Some("use \"shape\" (each vehicle on the ground under its slot) or \"grid\" (a square grid in id order, start_spacing_m apart)".to_string()),
            ))
        }
    };
    // Which follower takes which follower slot: in id order, or the assignment that minimises
    // the squared distances from where they stand (the leader keeps its own).
    let (slot_of, assign): (Vec<usize>, SlotAssign) = match b.assign.as_ref().map(|a| (a.get_ref().as_str(), a.span())) {
        None | Some(("id", _)) => ((0..n).collect(), SlotAssign::Id),
        Some(("nearest", _)) => {
            let targets: Vec<Vector3<f64>> =
                offsets.iter().map(|o| Vector3::new(origin.x + o.x, origin.y + o.y, ground.z_m)).collect();
            (nearest_slots(&positions, &targets, leader), SlotAssign::Nearest)
        }
        Some((other, span)) => {
            return Err(loc.error(
                span,
                format!("unknown assign \"{other}\""),
                Some("use \"id\" (follower slots in id order) or \"nearest\" (each follower the slot that keeps the paths from the start shortest)".to_string()),
            ))
        }
    };
    let vehicles = (0..n)
        .map(|i| MissionVehicle {
            id: (first_id + i) as u32,
            network: 0,
            system_id: 0,
            initial_state: at_rest(positions[i], Vector3::zeros(), cx.yaw_rad),
            offset_m: offsets[slot_of[i]],
            slot_m: slots[slot_of[i]],
        })
        .collect();
    Ok((vehicles, assign))
}

fn at_rest(position_m: Vector3<f64>, velocity_mps: Vector3<f64>, yaw_rad: f64) -> RigidBodyState {
    RigidBodyState {
        position_m,
        velocity_mps,
        attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
        body_rate_radps: Vector3::zeros(),
    }
}

/// `topology`, `edges`, `undirected`. Vehicle indices are `id − first_id`; the followers in
/// slot order are the vehicles other than the leader in increasing id.
fn topology(
    loc: &Locator,
    f: &FormationSection,
    n: usize,
    first_id: usize,
    leader: usize,
) -> Result<Topology, MissionError> {
    let kind = f.topology.get_ref().as_str();
    if let (Some(e), false) = (&f.edges, kind == "edges") {
        return Err(loc.error(
            e.span(),
            "edges are only read with topology = \"edges\"",
            Some("remove edges, or set topology = \"edges\"".to_string()),
        ));
    }
    let undirected = match &f.undirected {
        Some(u) if !matches!(kind, "edges" | "chain") => {
            return Err(loc.error(
                u.span(),
                format!("undirected is not read with topology = \"{kind}\""),
                Some("it applies to \"edges\" and \"chain\"; a ring always works both ways, a star one way, complete every way".to_string()),
            ))
        }
        Some(u) => *u.get_ref(),
        None => false,
    };
    let followers: Vec<usize> = (0..n).filter(|&i| i != leader).collect();
    let path = || std::iter::once(leader).chain(followers.iter().copied());
    let both = |list: Vec<(usize, usize)>| list.iter().flat_map(|&(a, b)| [(a, b), (b, a)]).collect::<Vec<_>>();
    match kind {
        "complete" => Ok(Topology::Complete),
        "star" => Ok(Topology::from_edges(n, &followers.iter().map(|&i| (leader, i)).collect::<Vec<_>>())),
        "chain" => {
            let list: Vec<_> = path().zip(path().skip(1)).collect();
            Ok(Topology::from_edges(n, &if undirected { both(list) } else { list }))
        }
        "ring" => {
            let list: Vec<_> = path().zip(path().skip(1).chain(std::iter::once(leader))).collect();
            Ok(Topology::from_edges(n, &both(list)))
        }
        "edges" => {
            let Some(e) = &f.edges else {
                return Err(loc.error(
                    f.topology.span(),
                    "topology = \"edges\" needs an edges list",
                    Some("edges = [[from, to], …]: vehicle `to` hears vehicle `from`".to_string()),
                ));
            };
            let mut list = Vec::new();
            for &[from, to] in e.get_ref() {
                for id in [from, to] {
                    if id < first_id as i64 || id as usize >= first_id + n {
                        return Err(loc.error(
                            e.span(),
                            format!("edge [{from}, {to}] names vehicle {id}, which this mission does not have"),
                            Some(format!("ids run from {} to {}", first_id, first_id + n - 1)),
                        ));
                    }
                }
                if from == to {
                    return Err(loc.error(
                        e.span(),
                        format!("edge [{from}, {to}] joins a vehicle to itself"),
                        Some("every vehicle always hears itself; remove the edge".to_string()),
                    ));
                }
                let (a, b) = (from as usize - first_id, to as usize - first_id);
                list.push((a, b));
                if undirected {
                    list.push((b, a));
                }
            }
            Ok(Topology::from_edges(n, &list))
        }
        other => Err(loc.error(
            f.topology.span(),
            format!("unknown topology \"{other}\""),
            Some("use \"complete\", \"star\", \"chain\", \"ring\" or \"edges\"".to_string()),
        )),
    }
}

/// The paper's condition, for every kind of topology: every follower hears the leader through
/// some chain of vehicles; otherwise the cut-off vehicles are named.
pub(super) fn check_reachable(
    loc: &Locator,
    f: &FormationSection,
    topology: &Topology,
    leader: usize,
    n: usize,
    first_id: usize,
) -> Result<(), MissionError> {
    let cut_off = topology.unreachable_from(leader, n);
    if cut_off.is_empty() {
        return Ok(());
    }
    let ids: Vec<String> = cut_off.iter().map(|i| (i + first_id).to_string()).collect();
    Err(loc.error(
        f.topology.span(),
        format!(
            "{} {} cannot hear the leader (vehicle {}) through any chain of edges",
            if ids.len() == 1 { "vehicle" } else { "vehicles" },
            ids.join(", "),
            leader + first_id
        ),
        Some(
            "every follower must be reachable from the leader (the paper's assumption); add edges [from, to] towards them"
                .to_string(),
        ),
    ))
}
