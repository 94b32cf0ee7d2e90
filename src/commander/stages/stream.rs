//! Stream: setpoints before anything else, for `stream_lead_s` — PX4 engages OFFBOARD only
//! after more than a second of them, and a take-over's first setpoints are the ones that keep
//! each vehicle doing what it does. The control core's tick streams them (the stage only waits);
//! an agent waits here, streaming to its vehicle on the ground, for the agreed start. It also
//! waits while a vehicle's telemetry is stale (up to `GROUND_SILENCE_S`, then the flight is
//! refused).

use super::{Next, Peer, Stage, StageTask};
use crate::commander::flight::{Commander, AGENT_ARM_LEAD_S};

/// The stream stage.
pub struct Stream;

impl StageTask for Stream {
    const STAGE: Stage = Stage::Stream;

    fn update<P: Peer>(c: &mut Commander<P>, now_s: f64, elapsed_s: f64) -> Next {
        // An agent waits for the agreed start (its vehicle streamed to, on the ground).
        let due = c.config.agent.is_none_or(|a| now_s >= a.start_at_s - AGENT_ARM_LEAD_S);
        // Not while a vehicle's telemetry is stale (a busy start: `GROUND_SILENCE_S`): it would
        // be switched to OFFBOARD on setpoints it has not had.
        let fresh = c.slots.iter().all(|s| s.stale_since_s.is_none());
        if elapsed_s >= c.config.stream_lead_s && due && fresh {
            Next::Done
        } else {
            Next::Stay
        }
    }
}
