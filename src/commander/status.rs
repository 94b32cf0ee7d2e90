//! The live terminal status of `quadform fly`: a progress bar for the mission timeline (with the closest pair so far) and a
//! line per vehicle (mode, link age, formation error), or plain lines when stdout is not a
//! terminal.
//!
//! It renders [`Status`] snapshots the pure commander produces; it knows nothing of links.
//! Beyond [`MAX_VEHICLE_LINES`] vehicles one summary line replaces the per-vehicle lines (a
//! 255-vehicle swarm does not fit a terminal): the worst error and the oldest link, with who.
//! On a terminal it redraws at most 5 times a second; piped, it prints a line every 5 s and
//! at every stage change, so logs stay readable. Events (a vehicle lost, a warning) are printed
//! once, as they happen, above the bars.

use std::io::IsTerminal;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::flight::{Event, Stage, Status, VehicleStatus};
use crate::mission::Mission;

/// More vehicles than this get one summary line instead of a line each.
pub const MAX_VEHICLE_LINES: usize = 8;

/// Where the status goes.
pub struct StatusView {
    mode: Mode,
    last_draw_s: f64,
    last_stage: Option<Stage>,
    events_shown: usize,
}

enum Mode {
    Quiet,
    Plain,
    Bars { multi: MultiProgress, timeline: ProgressBar, lines: Vec<ProgressBar> },
}

impl StatusView {
    /// A view for `mission`: bars on a terminal, plain lines otherwise, nothing when `quiet`.
    pub fn new(quiet: bool, mission: &Mission) -> Self {
        let mode = if quiet {
            Mode::Quiet
        } else if std::io::stdout().is_terminal() {
            let multi = MultiProgress::with_draw_target(ProgressDrawTarget::stdout_with_hz(5));
            let style = ProgressStyle::with_template("{prefix:>10} [{bar:40.cyan/blue}] {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> ");
            let timeline = multi.add(ProgressBar::new((mission.duration_s * 10.0).ceil() as u64).with_style(style));
            let line_style = ProgressStyle::with_template("{msg}").unwrap_or_else(|_| ProgressStyle::default_bar());
            let count = if mission.vehicle_count() > MAX_VEHICLE_LINES { 1 } else { mission.vehicle_count() };
            let lines = (0..count).map(|_| multi.add(ProgressBar::new(1).with_style(line_style.clone()))).collect();
            Mode::Bars { multi, timeline, lines }
        } else {
            Mode::Plain
        };
        Self { mode, last_draw_s: f64::NEG_INFINITY, last_stage: None, events_shown: 0 }
    }

    /// Show `status` at commander time `now_s`, and any new `events`.
    pub fn update(&mut self, now_s: f64, status: &Status, events: &[Event]) {
        for e in events.iter().skip(self.events_shown) {
            let who = e.vehicle.map_or(String::new(), |id| format!("vehicle {id}: "));
            let line = format!("t {:6.1} s  {who}{}", e.t_s, e.text);
            match &self.mode {
                Mode::Quiet => {}
                Mode::Plain => crate::say!("{line}"),
                Mode::Bars { multi, .. } => {
                    let _ = multi.println(line);
                }
            }
        }
        self.events_shown = events.len();
        let stage_changed = self.last_stage != Some(status.stage);
        self.last_stage = Some(status.stage);
        match &self.mode {
            Mode::Quiet => {}
            Mode::Plain => {
                if stage_changed || now_s - self.last_draw_s >= 5.0 {
                    self.last_draw_s = now_s;
                    crate::say!(
                        "t {now_s:6.1} s  {:<10} {}  {}",
                        status.stage.name(),
                        timeline_text(status),
                        summary_line(&status.vehicles)
                    );
                }
            }
            Mode::Bars { timeline, lines, .. } => {
                if !stage_changed && now_s - self.last_draw_s < 0.2 {
                    return;
                }
                self.last_draw_s = now_s;
                timeline.set_prefix(status.stage.name());
                timeline.set_position((status.mission_t_s.unwrap_or(0.0).max(0.0) * 10.0) as u64);
                timeline.set_message(timeline_text(status));
                if lines.len() == 1 && status.vehicles.len() > 1 {
                    lines[0].set_message(summary_line(&status.vehicles));
                } else {
                    for (bar, v) in lines.iter().zip(&status.vehicles) {
                        bar.set_message(vehicle_line(v));
                    }
                }
            }
        }
    }

    /// Leave the last status on the screen.
    pub fn finish(&mut self) {
        if let Mode::Bars { timeline, lines, .. } = &self.mode {
            timeline.abandon();
            for l in lines {
                l.abandon();
            }
        }
    }
}

/// "t 12.3 / 32.0 s, formation error 1.2 cm".
pub fn timeline_text(status: &Status) -> String {
    let t = match status.mission_t_s {
        Some(t) => format!("{:5.1} / {:.1} s", t.min(status.duration_s), status.duration_s),
        None => format!("{:5.1} / {:.1} s (mission clock not started)", 0.0, status.duration_s),
    };
    let t = match status.formation_error_m {
        Some(e) => format!("{t}  formation error {}", cm(Some(e))),
        None => t,
    };
    match status.closest {
        Some(([a, b], d, at)) => format!("{t}  closest {d:.2} m ({a}–{b} at {at:.1} s)"),
        None => t,
    }
}

fn cm(e: Option<f64>) -> String {
    e.map_or("-".to_string(), |e| format!("{:.1} cm", e * 100.0))
}

fn ms(age_s: Option<f64>) -> String {
    age_s.map_or("never".to_string(), |a| format!("{:.0} ms", a * 1e3))
}

/// One vehicle: "vehicle  3  OFFBOARD armed  link 12 ms  rtt 0.4 ms  error 0.8 cm".
pub fn vehicle_line(v: &VehicleStatus) -> String {
    format!(
        "vehicle {:>3}  {:<10} {:<8} link {:>7}  rtt {:>8}  error {:>8}{}",
        v.id,
        v.mode,
        if v.armed { "armed" } else { "disarmed" },
        ms(v.link_age_s),
        v.round_trip_s.map_or("-".to_string(), |r| format!("{:.1} ms", r * 1e3)),
        cm(v.error_m),
        if v.present { "" } else { "  (left the formation)" }
    )
}

/// Every vehicle in one line: how many per mode, the oldest link and the worst error, with who.
pub fn summary_line(vehicles: &[VehicleStatus]) -> String {
    let mut modes: Vec<(String, usize)> = Vec::new();
    for v in vehicles {
        match modes.iter_mut().find(|(m, _)| *m == v.mode) {
            Some((_, k)) => *k += 1,
            None => modes.push((v.mode.clone(), 1)),
        }
    }
    let modes: Vec<String> = modes.iter().map(|(m, k)| format!("{m}×{k}")).collect();
    let armed = vehicles.iter().filter(|v| v.armed).count();
    let oldest = vehicles.iter().filter_map(|v| v.link_age_s.map(|a| (a, v.id))).max_by(|a, b| a.0.total_cmp(&b.0));
    let worst = vehicles.iter().filter_map(|v| v.error_m.map(|e| (e, v.id))).max_by(|a, b| a.0.total_cmp(&b.0));
    let gone = vehicles.iter().filter(|v| !v.present).count();
    let mut line = format!("{} vehicles: {}, {armed} armed", vehicles.len(), modes.join(" "));
    if let Some((a, id)) = oldest {
        line += &format!("; oldest link {} (vehicle {id})", ms(Some(a)));
    }
    if let Some((e, id)) = worst {
        line += &format!("; worst error {} (vehicle {id})", cm(Some(e)));
    }
    if gone > 0 {
        line += &format!("; {gone} left the formation");
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(id: u8, mode: &str, age: f64, err: Option<f64>) -> VehicleStatus {
        VehicleStatus {
            id,
            mode: mode.into(),
            armed: true,
            link_age_s: Some(age),
            error_m: err,
            present: id != 3,
            round_trip_s: None,
        }
    }

    #[test]
    fn the_summary_names_the_worst_vehicles() {
        let vs = [v(1, "OFFBOARD", 0.01, Some(0.02)), v(2, "OFFBOARD", 0.2, Some(0.01)), v(3, "HOLD", 0.6, None)];
        let line = summary_line(&vs);
        assert_eq!(
            line,
            "3 vehicles: OFFBOARD×2 HOLD×1, 3 armed; oldest link 600 ms (vehicle 3); worst error 2.0 cm (vehicle 1); 1 left the formation"
        );
        assert!(vehicle_line(&vs[2]).contains("(left the formation)"));
        assert!(vehicle_line(&vs[0]).contains("error   2.0 cm"), "{}", vehicle_line(&vs[0]));
    }

    #[test]
    fn the_timeline_shows_mission_time_once_it_runs() {
        let mut s = Status {
            stage: Stage::Stream,
            mission_t_s: None,
            duration_s: 32.0,
            formation_error_m: None,
            closest: None,
            vehicles: Vec::new(),
        };
        assert!(timeline_text(&s).contains("not started"));
        s.stage = Stage::Formation;
        s.mission_t_s = Some(12.34);
        s.formation_error_m = Some(0.0123);
        assert_eq!(timeline_text(&s), " 12.3 / 32.0 s  formation error 1.2 cm");
        s.closest = Some(([2, 4], 0.8123, 3.27));
        assert_eq!(timeline_text(&s), " 12.3 / 32.0 s  formation error 1.2 cm  closest 0.81 m (2–4 at 3.3 s)");
    }
}
