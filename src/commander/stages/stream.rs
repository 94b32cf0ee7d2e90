//! Stream: setpoints before anything else, for `stream_lead_s` — PX4 engages OFFBOARD only
//! after more than a second of them, and a take-over's first setpoints are the ones that keep
//! each vehicle doing what it does. The control core's tick streams them (the stage only waits);
//! an agent waits here, streaming to its vehicle on the ground, for the agreed start.

use super::{Next, Peer, Stage, StageTask};
use crate::commander::flight::{Commander, AGENT_ARM_LEAD_S};

/// The stream stage.
pub struct Stream;

impl StageTask for Stream {
    const STAGE: Stage = Stage::Stream;

    fn update<P: Peer>(c: &mut Commander<P>, now_s: f64, elapsed_s: f64) -> Next {
        // An agent waits for the agreed start (its vehicle streamed to, on the ground).
        let due = c.config.agent.is_none_or(|a| now_s >= a.start_at_s - AGENT_ARM_LEAD_S);
        if elapsed_s >= c.config.stream_lead_s && due {
            Next::Done
        } else {
            Next::Stay
        }
    }
}
