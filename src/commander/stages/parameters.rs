//! Parameters: the vehicle's hover throttle for the thrust scale, the failsafe parameters the
//! mission sets, quadform's attitude gains where the vehicle has them — each written and read
//! back — and every vehicle's GPS_GLOBAL_ORIGIN; then the frames are aligned and the start
//! positions checked ([`super::placement`]).
//!
//! What is asked comes from the vehicle's [`Dialect`] ([`Dialect::parameters`]): only what that
//! autopilot has. quadform's own `QF_ATT_K3`/`QF_ATT_K4` are asked of PX4-speaking vehicles (the
//! simulator's speak PX4) and done without once the vehicle has shown it does not have them.
//! Absence is proven, not guessed:
//!
//! - a vehicle whose table is small (at most [`SMALL_TABLE`]: quadform's simulator lists 17, PX4
//!   about a thousand) is asked for the whole list, and what the complete list lacks it has not;
//! - of a larger table, an optional parameter is absent after enough read rounds in which the
//!   vehicle answered the reads of what it has (re-read each round as probes) but not this one:
//!   enough for the measured answer rate to make a wrong guess less likely than
//!   [`FALSE_ABSENT`] ([`rounds_to_absent`]; 3 rounds on a link that answers everything, at
//!   most [`COMMAND_ATTEMPTS`]);
//! - a required parameter is never guessed absent: it is waited for, and the timeout names it.
//!
//! (Before, every absent parameter was asked [`COMMAND_ATTEMPTS`] times: 4.1 s on PX4 SITL for
//! two parameters it never had; two rounds on every link had a lossy one's MPC_THR_HOVER taken
//! for absent.) A parameter is written only once read, so its type — and with it its encoding —
//! is the vehicle's own.

use mavlink::dialects::common::MavCmd;

use super::{Next, Peer, Stage, StageTask};
use crate::commander::dialect::{Dialect, ParamNeed, Want};
use crate::commander::flight::{
    Commander, GAIN_PARAMS, HALF_RATE_VEHICLES, ORIGIN_REQUEST, ORIGIN_REQUESTS, ORIGIN_RETRY_S,
};
use crate::commander::session::{HoverSource, HoverThrottle, ParamWriteResult, VehicleSession, COMMAND_ATTEMPTS};
use crate::commander::wire::ThrustScale;
use crate::control::adapter::VehicleAdapter;

/// Reads go out in rounds this far apart, s.
pub const ROUND_S: f64 = 0.5;

/// A parameter not answered in this many rounds in which the vehicle answered another read is
/// taken to be absent, on a link that answers every read (more on a lossy one).
pub const ABSENT_AFTER_ROUNDS: u8 = 2;

/// A vehicle with at most this many parameters is asked for its whole list.
pub const SMALL_TABLE: u16 = 100;

/// The chance, at most, that a parameter the vehicle has is taken to be absent.
pub const FALSE_ABSENT: f64 = 1e-3;

/// How many answered rounds without a parameter make it absent, when a present parameter's read
/// is answered with probability `answered` (measured on the reads of parameters that came).
pub fn rounds_to_absent(answered: f64) -> u8 {
    let lost = 1.0 - answered;
    if lost <= 0.0 {
        return ABSENT_AFTER_ROUNDS;
    }
    let k = (FALSE_ABSENT.ln() / lost.ln()).ceil();
    if k.is_finite() && lost < 1.0 {
        k.clamp(f64::from(ABSENT_AFTER_ROUNDS), f64::from(COMMAND_ATTEMPTS)) as u8
    } else {
        // Nothing answered, or no measure at all: as many rounds as there are attempts.
        COMMAND_ATTEMPTS
    }
}

/// Where one parameter of the exchange is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    /// Not read yet.
    Unread,
    /// Written, waiting for the echo.
    Writing,
    /// As wanted.
    Done,
    /// The vehicle has no such parameter.
    Absent,
}

/// One vehicle's parameter exchange.
#[derive(Clone, Debug, Default)]
pub struct Exchange {
    needs: Vec<ParamNeed>,
    states: Vec<State>,
    /// Rounds in which the vehicle answered another read but not this one.
    misses: Vec<u8>,
    /// Which needs the last round asked.
    asked: Vec<usize>,
    /// Rounds each need was asked in, and was answered in.
    asks: Vec<u8>,
    answers: Vec<u8>,
    /// The last round was judged.
    judged: bool,
    /// Read rounds sent, and when the last was, s.
    rounds: u8,
    round_s: f64,
    /// The gains' absence was told.
    noted: bool,
}

impl Exchange {
    /// The exchange with a vehicle of `dialect` for a mission with `loss_timeout_s` and
    /// attitude gains `gains` (k3, k4).
    pub fn new(dialect: Dialect, loss_timeout_s: Option<f64>, gains: [f32; 2]) -> Self {
        let mut needs = dialect.parameters(loss_timeout_s);
        if dialect.may_have_gain_params() {
            for (name, k) in GAIN_PARAMS.into_iter().zip(gains) {
                let hint = "check the mission's k3/k4 against the vehicle's limits";
                needs.push(ParamNeed { name, want: Want::Set(k), required: false, hint });
            }
        }
        let n = needs.len();
        Self {
            needs,
            states: vec![State::Unread; n],
            misses: vec![0; n],
            asks: vec![0; n],
            answers: vec![0; n],
            ..Self::default()
        }
    }

    /// Nothing left to read or write (informational reads do not hold the flight up).
    pub fn done(&self) -> bool {
        self.needs.iter().zip(&self.states).all(|(n, s)| !blocks(n) || matches!(s, State::Done | State::Absent))
    }

    /// The parameters the flight waits for that have not come.
    pub fn unanswered(&self) -> Vec<&'static str> {
        self.needs
            .iter()
            .zip(&self.states)
            .filter(|(n, s)| blocks(n) && **s == State::Unread)
            .map(|(n, _)| n.name)
            .collect()
    }

    /// The parameter `name` is absent on the vehicle.
    pub fn absent(&self, name: &str) -> bool {
        self.needs.iter().zip(&self.states).any(|(n, s)| n.name == name && *s == State::Absent)
    }
}

#[cfg(test)]
#[test]
fn absence_takes_more_rounds_on_a_lossier_link() {
    assert_eq!(rounds_to_absent(1.0), 2);
    assert_eq!(rounds_to_absent(0.999), 2);
    // 0.9 answered: 3 rounds (0.1³ = 1e-3).
    assert_eq!(rounds_to_absent(0.9), 3);
    // 20 % lost each way (0.64 answered): 7 rounds.
    assert_eq!(rounds_to_absent(0.64), 7);
    assert_eq!(rounds_to_absent(0.0), COMMAND_ATTEMPTS);
    assert_eq!(rounds_to_absent(f64::NAN), COMMAND_ATTEMPTS);
}

/// Whether `need` holds the flight up until it is settled: everything but an optional read.
fn blocks(need: &ParamNeed) -> bool {
    need.required || need.want != Want::Read
}

/// `a` and `b` equal as a parameter's value.
fn same(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-4 * a.abs().max(b.abs()).max(1e-3)
}

/// The adapter that shapes and scales this mission's setpoints for a vehicle whose hover
/// parameter reads `hover`: none for quadform's own vehicle (its setpoints go out as the tick
/// computed them, as they always did); PX4's hover throttle measured in flight from its
/// `MPC_THR_HOVER` (a tuning value); ArduPilot's `MOT_THST_HOVER` as it is (ArduCopter learns it).
fn adapter_for(mission: &crate::mission::Mission, hover: f64, weight_n: f64) -> Option<VehicleAdapter> {
    use crate::control::adapter::HoverSource as Source;
    use crate::control::hover_thrust::HoverThrustEstimator;
    let source = match mission.autopilot {
        quadform_sim::FlightStack::Quadform => return None,
        quadform_sim::FlightStack::Px4 => Source::Measured(HoverThrustEstimator::new(hover)),
        quadform_sim::FlightStack::ArduPilot => Source::Parameter(hover),
    };
    Some(VehicleAdapter::new(mission.inner_loop_model(), mission.setpoint_mode, weight_n, source))
}

/// The parameters stage.
pub struct Parameters;

impl StageTask for Parameters {
    const STAGE: Stage = Stage::Parameters;

    fn activate<P: Peer>(c: &mut Commander<P>, now_s: f64) {
        let gains = [c.mission.attitude_gains.k3 as f32, c.mission.attitude_gains.k4 as f32];
        let loss_timeout_s = c.mission.limits.offboard_loss_timeout_s;
        let weight_n = c.mission.airframe.weight_n();
        let big = c.slots.len() > HALF_RATE_VEHICLES;
        let period_s = 1.0 / c.mission.control_rate_hz;
        for (k, s) in c.slots.iter_mut().enumerate() {
            if !s.ours {
                // Not ours: no parameter is read or written (no setpoint needs its thrust scale).
                s.scale.get_or_insert(ThrustScale { weight_n, hover_throttle: 0.5 });
                s.exchange = Exchange::default();
                continue;
            }
            s.exchange = Exchange::new(s.session.dialect(), loss_timeout_s, gains);
            // The control tick needs fresh states: position and attitude at the asked rate.
            // (An external leader's streams are left as its owner set them.)
            let mut intervals = vec![(32.0, c.config.telemetry_interval_us), (31.0, c.config.telemetry_interval_us)];
            if c.config.trim_streams {
                // What the commander does not read, on its own link only: ATTITUDE (30, PX4
                // onboard: 100 Hz; ATTITUDE_QUATERNION carries it) off, GLOBAL_POSITION_INT
                // (33, 50 Hz) down to 2 Hz.
                intervals.extend([(30.0, -1.0), (33.0, 500_000.0)]);
            }
            if big {
                // Beyond one network, also what the commander does not need at 10 Hz: the
                // vehicle's own TIMESYNC requests (111, each owed an answer: 10,000 a second
                // both ways at 1,000 vehicles) down to 1 Hz, ATTITUDE_TARGET (83) off.
                intervals.extend([(111.0, 1_000_000.0), (83.0, -1.0)]);
            }
            for (id, us) in intervals {
                s.session.queue_command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [id, us, 0.0, 0.0, 0.0, 0.0, 0.0]);
            }
            if big && k % 2 == 1 {
                // A vehicle's streams start on the grid of its last SET_MESSAGE_INTERVAL: half
                // the vehicles a tick later, so that at half the control rate each tick decodes
                // half the swarm's samples, not every second tick all of them (the tick's p99,
                // docs/performance.md).
                s.session.hold_commands_until(now_s + period_s);
            }
            // Where its local frame is (PX4: where its estimator started), to put every
            // vehicle in one frame.
            s.session.queue_command(MavCmd::MAV_CMD_REQUEST_MESSAGE, ORIGIN_REQUEST);
            s.origin_requests = 1;
            s.origin_asked_s = now_s;
        }
    }

    fn update<P: Peer>(c: &mut Commander<P>, now_s: f64, elapsed_s: f64) -> Next {
        let weight_n = c.mission.airframe.weight_n();
        let mut problems = Vec::new();
        let mut notes = Vec::new();
        for s in c.slots.iter_mut().filter(|s| s.ours) {
            let dialect = s.session.dialect();
            let id = s.session.system_id;
            exchange(&mut s.exchange, &mut s.session, now_s, &mut problems);
            if s.scale.is_none() {
                let name = dialect.hover_param();
                if let Some(h) = s.session.parameter(name) {
                    let scale = ThrustScale { weight_n, hover_throttle: f64::from(h) };
                    if scale.normalise(weight_n).is_none() {
                        problems.push(format!("vehicle {id} reports {name} = {h}, outside (0, 1]"));
                    }
                    let source =
                        if dialect.hover_throttle_is_measured() { HoverSource::Measured } else { HoverSource::Tuning };
                    s.session.hover = Some(HoverThrottle { value: f64::from(h), source });
                    s.scale = Some(scale);
                    s.adapter = adapter_for(&c.mission, f64::from(h), weight_n);
                }
            }
            let x = &mut s.exchange;
            if !x.noted && GAIN_PARAMS.iter().all(|n| x.absent(n)) {
                x.noted = true;
                notes.push((id, "has no QF_ATT_K3/QF_ATT_K4 (not a quadform vehicle): its own attitude controller flies, the mission's k3/k4 are not applied".to_string()));
            }
        }
        for (id, text) in notes {
            c.event(now_s, Some(id), text);
        }
        if let Some(p) = problems.into_iter().next() {
            return Next::Refuse(p);
        }
        // The origin comes in a message of its own, which a lossy link can lose after the
        // request was acknowledged: asked again until it comes, ORIGIN_REQUESTS times at most (a
        // vehicle without one, no GPS, is then taken to share the first frame). Without it a
        // PX4 SITL vehicle's frame, which starts where it spawned, would be metres out.
        for s in c.slots.iter_mut().filter(|s| s.ours && s.session.origin.is_none()) {
            let due = now_s - s.origin_asked_s >= ORIGIN_RETRY_S && !s.session.busy();
            if due && s.origin_requests < ORIGIN_REQUESTS {
                s.session.queue_command(MavCmd::MAV_CMD_REQUEST_MESSAGE, ORIGIN_REQUEST);
                s.origin_requests += 1;
                s.origin_asked_s = now_s;
            }
        }
        let ready = c.slots.iter().all(|s| {
            let origin_settled = s.session.origin.is_some()
                || if s.ours {
                    s.origin_requests >= ORIGIN_REQUESTS && now_s - s.origin_asked_s >= ORIGIN_RETRY_S
                } else {
                    // An external leader is asked nothing: what it sends on its own, in a second.
                    elapsed_s > 1.0
                };
            s.scale.is_some()
                && s.exchange.done()
                && !s.session.busy()
                && !s.session.writing_parameters()
                && origin_settled
        });
        if ready {
            c.align_frames(now_s);
            if let Some(why) = c.misplaced() {
                return Next::Refuse(why);
            }
            return Next::Done;
        }
        if elapsed_s > c.config.parameters_timeout_s {
            let slow: Vec<String> =
                c.slots.iter().filter(|s| s.scale.is_none()).map(|s| s.session.system_id.to_string()).collect();
            let unanswered: Vec<String> = c
                .slots
                .iter()
                .filter(|s| s.ours && !s.exchange.unanswered().is_empty())
                .map(|s| {
                    format!("vehicle {} did not report {}", s.session.system_id, s.exchange.unanswered().join(", "))
                })
                .collect();
            let why = if !slow.is_empty() {
                format!(
                    "vehicle(s) {} did not report {} within {} s",
                    slow.join(", "),
                    c.dialect.hover_param(),
                    c.config.parameters_timeout_s
                )
            } else if !unanswered.is_empty() {
                format!("{} within {} s", unanswered.join("; "), c.config.parameters_timeout_s)
            } else {
                // Name what each vehicle still waits for (the first few), so that a slow link
                // or a vehicle that never answers one command is found without a debugger.
                let waiting: Vec<String> = c
                    .slots
                    .iter()
                    .enumerate()
                    .filter(|(_, s)| s.ours)
                    .filter_map(|(k, s)| {
                        let mut what = Vec::new();
                        what.extend(s.session.waiting_for());
                        if !s.exchange.done() {
                            what.push("its parameter exchange".to_string());
                        }
                        if s.session.origin.is_none() && s.origin_requests < ORIGIN_REQUESTS {
                            what.push(format!("GPS_GLOBAL_ORIGIN (asked {} times)", s.origin_requests));
                        }
                        (!what.is_empty())
                            .then(|| format!("vehicle {} (system {}): {}", k + 1, s.session.system_id, what.join(", ")))
                    })
                    .collect();
                let shown = waiting.iter().take(5).cloned().collect::<Vec<_>>().join("; ");
                let more = waiting.len().saturating_sub(5);
                let more = if more > 0 { format!(" and {more} more") } else { String::new() };
                format!(
                    "the vehicles did not finish the parameter exchange within {} s: {} of {} still wait ({shown}{more})",
                    c.config.parameters_timeout_s,
                    waiting.len(),
                    c.slots.len()
                )
            };
            return Next::Refuse(why);
        }
        Next::Stay
    }
}

/// One tick of a vehicle's exchange: what arrived is judged (written where it is not as
/// wanted), what was written is checked, what is still missing is asked for again.
fn exchange(x: &mut Exchange, session: &mut VehicleSession, now_s: f64, problems: &mut Vec<String>) {
    let id = session.system_id;
    let round_due = x.rounds == 0 || now_s - x.round_s >= ROUND_S;
    let small = session.parameter_count().is_some_and(|n| n <= SMALL_TABLE);
    if small && session.parameters_complete() {
        // The whole list is in: what it does not hold, the vehicle has not.
        for k in 0..x.needs.len() {
            if x.states[k] == State::Unread && session.parameter(x.needs[k].name).is_none() {
                x.states[k] = State::Absent;
            }
        }
    }
    if round_due && x.rounds > 0 && !x.judged {
        // The last round: did the vehicle answer any of it? Then what it did not answer, it
        // may well not have — the more surely the more reliably it answers what it has.
        x.judged = true;
        let heard = |name: &str| session.parameter_received_s(name).is_some_and(|t| t >= x.round_s);
        let mut answered = false;
        for &k in &x.asked {
            if heard(x.needs[k].name) {
                x.answers[k] = x.answers[k].saturating_add(1);
                answered = true;
            }
        }
        let (asks, answers) = (0..x.needs.len())
            .filter(|&k| x.answers[k] > 0)
            .fold((0u32, 0u32), |(a, b), k| (a + u32::from(x.asks[k]), b + u32::from(x.answers[k])));
        // One unanswered read assumed beyond those seen: a couple of rounds prove little.
        let enough = rounds_to_absent(f64::from(answers) / f64::from(asks + 1));
        for &k in &x.asked {
            // A required parameter is never guessed absent: it is waited for, and named if it
            // does not come (a wrong guess would refuse a flight for a lost packet).
            let optional = !x.needs[k].required;
            if answered
                && optional
                && !small
                && x.states[k] == State::Unread
                && session.parameter(x.needs[k].name).is_none()
            {
                x.misses[k] += 1;
                if x.misses[k] >= enough {
                    x.states[k] = State::Absent;
                }
            }
        }
    }
    for k in 0..x.needs.len() {
        let n = x.needs[k];
        match x.states[k] {
            State::Unread => {
                let Some(v) = session.parameter(n.name) else { continue };
                let write = match n.want {
                    Want::Read => None,
                    Want::Set(want) => (!same(v, want)).then_some(want),
                    Want::Bits(bits) => {
                        let have = if v.is_finite() && v >= 0.0 { v as u32 } else { 0 };
                        (have & bits != bits).then_some((have | bits) as f32)
                    }
                };
                if let Some(fallback) = session.dialect().fallback(n.name, v) {
                    tracing::info!(vehicle = id, param = n.name, value = v, "after losing this commander: {fallback}");
                }
                match write {
                    Some(value) => {
                        session.write_parameter(now_s, n.name, value);
                        x.states[k] = State::Writing;
                    }
                    None => x.states[k] = State::Done,
                }
            }
            State::Writing => match session.parameter_write(n.name) {
                Some(ParamWriteResult::Applied) => {
                    tracing::info!(vehicle = id, param = n.name, "parameter written");
                    x.states[k] = State::Done;
                }
                Some(ParamWriteResult::Refused { value }) => {
                    let asked = match n.want {
                        Want::Set(v) => format!(" = {v}"),
                        Want::Bits(b) => format!(" with bits {b} set"),
                        Want::Read => String::new(),
                    };
                    problems.push(format!("vehicle {id} refused {}{asked} (kept {value}); {}", n.name, n.hint));
                }
                Some(ParamWriteResult::TimedOut) => problems.push(format!("vehicle {id} did not confirm {}", n.name)),
                None => {}
            },
            State::Absent if n.required => problems.push(format!(
                "vehicle {id} has no {} ({}): is it a {}?",
                n.name,
                n.hint,
                session.dialect().name()
            )),
            State::Done | State::Absent => {}
        }
    }
    // Ask by name (fast even on PX4's ~1,000 parameters); resend while something is missing.
    // Informational reads go in the first round only.
    if round_due && x.rounds < COMMAND_ATTEMPTS {
        x.asked.clear();
        for k in 0..x.needs.len() {
            let first = x.rounds == 0;
            if x.states[k] == State::Unread && (blocks(&x.needs[k]) || first) {
                x.asked.push(k);
            }
        }
        if x.asked.is_empty() {
            return;
        }
        if small && !session.parameters_complete() {
            session.queue_list();
        }
        // The probes: what the vehicle has shown it has, re-read so that their answers say how
        // reliably the link answers (and that this round got through).
        if !small {
            x.asked.extend((0..x.needs.len()).filter(|&k| x.states[k] == State::Done && x.answers[k] > 0));
        }
        for &k in &x.asked {
            session.queue_read(x.needs[k].name);
            x.asks[k] = x.asks[k].saturating_add(1);
        }
        x.rounds += 1;
        x.round_s = now_s;
        x.judged = false;
    }
}
