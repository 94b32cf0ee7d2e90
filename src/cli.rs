//! The command line: clap definitions and the dispatch to each command.
//!
//! `main.rs` only calls [`main`]; each subcommand lives in [`crate::commands`] and returns a
//! `Result`, which is turned here into a message on stderr and an exit code:
//! 0 success, 1 the run itself failed (e.g. it diverged), 2 bad input (mission, arguments),
//! 130 stopped by Ctrl-C (`fly`: after landing every vehicle and writing its outputs).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::commands;

/// quadform: fly quadrotor formations with the consensus + backstepping method of
/// Wang, Yang & Dong (2018).
#[derive(Debug, Parser)]
#[command(name = "quadform", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Fly a mission in lockstep: the control core and the vehicle models in one process,
    /// deterministic, no network. Writes trajectory.csv and summary.json (and figures).
    Simulate(SimulateArgs),
    /// Run simulated vehicles, each a PX4-SITL-style MAVLink endpoint over UDP, in real time.
    Sim(SimArgs),
    /// Fly a mission over MAVLink: SET_ATTITUDE_TARGET from the control core at the mission's
    /// rate, to the embedded simulator (default) or external vehicles.
    Fly(FlyArgs),
    /// Fly one vehicle of a decentralised formation: this agent commands only its own vehicle,
    /// on its neighbours' telemetry from the swarm network (docs/agents.md).
    Agent(AgentArgs),
    /// Measure the speed of the control tick + physics step (ns per vehicle-step).
    Bench(BenchArgs),
    /// Validate missions and summarise each: vehicles, slots, topology, the leader's path,
    /// and the peak thrust and tilt a quick lockstep run predicts.
    ///
    /// Exit 0: every mission is valid and its quick run within limits; 1: a quick run went
    /// past a limit or diverged; 2: a mission is invalid (each error on stderr as
    /// `error: FILE:LINE:COLUMN: problem` and a hint).
    Check(CheckArgs),
    /// Monte Carlo: many lockstep runs of one mission, each from its own seed (random starts in a
    /// box or head-on swaps, wind, gusts, sensor-noise seeds), on every core. Writes sweep.csv
    /// (one row per run) and sweep-summary.json; any run is replayed by
    /// `quadform simulate MISSION --sweep-seed S` with the same range options (docs/sweep.md).
    ///
    /// Exit 0: every run done (whatever its figures); 1: a run could not be set up or written;
    /// 2: bad input.
    Sweep(SweepArgs),
    /// Replay a flight in the view's web page: a .tlog (`fly --log`) or an output folder
    /// (`simulate`/`fly --out`: trajectory.csv + summary.json), with play, pause, speed and a
    /// time slider, until Ctrl-C (docs/view.md).
    ///
    /// Exit 2: not a .tlog nor an output folder (said at once), or a .tlog cut short (said at
    /// once, replayed up to where it ends, exit 2 when stopped).
    View(ViewArgs),
}

#[derive(Debug, clap::Args)]
pub struct ViewArgs {
    /// FILE.tlog, or an output folder with trajectory.csv (and summary.json).
    pub path: PathBuf,
    /// Serve the page on ADDR:PORT (a bare PORT is on loopback). Anything but loopback prints a
    /// warning.
    #[arg(long = "addr", value_name = "ADDR:PORT", default_value = crate::view::server::DEFAULT_ADDR)]
    pub view: String,
    /// The flight's mission: draws its topology's links and its limits, and lists the vehicles in
    /// its order (a .tlog holds no mission).
    #[arg(long, value_name = "MISSION")]
    pub mission: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// The mission file (TOML); its `[sweep]` table gives the ranges the options do not.
    pub mission: PathBuf,
    /// How many runs [default: `[sweep] runs`, else 100].
    #[arg(long, value_name = "N")]
    pub runs: Option<usize>,
    /// The first run's seed; run k (from 0) has seed SEED + k [default: `[sweep] seed`, else 1].
    #[arg(long, value_name = "SEED")]
    pub seed: Option<u64>,
    /// Run at most N runs at once [default: every core].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub jobs: Option<u32>,
    /// Output folder [default: a new folder under out/, printed at the end].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Also draw histograms of the formation error p95 and the closest approach (PNG).
    #[arg(long)]
    pub plot: bool,
    #[command(flatten)]
    pub ranges: SweepRangeArgs,
    /// No progress bar, no report: errors only.
    #[arg(long, short)]
    pub quiet: bool,
}

/// What each run of a sweep draws from its seed, as options: shared by `sweep` and by
/// `simulate --sweep-seed` (its replay), each overriding the mission's `[sweep]` key of the
/// same name.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SweepRangeArgs {
    /// Where the vehicles start: box (uniform in a box, on the ground if there is one), swap
    /// (head-on: each hovers at the slot opposite its own) or mission (the mission's starts).
    #[arg(long, value_name = "MODE", help_heading = "Sweep ranges")]
    pub start: Option<String>,
    /// How the followers take their slots from box starts: id (in id order) or nearest (given
    /// anew from each run's starts) [default: the mission's `[vehicles] assign`, else id].
    #[arg(long, value_name = "HOW", help_heading = "Sweep ranges")]
    pub assign: Option<String>,
    /// The start box's sides north, east, down, m, centred on the slots [default: the slots' box].
    #[arg(long, value_delimiter = ',', value_name = "N,E,D", help_heading = "Sweep ranges")]
    pub box_m: Option<Vec<f64>>,
    /// No two box starts closer than this, m.
    #[arg(long, value_name = "M", help_heading = "Sweep ranges")]
    pub start_spacing_m: Option<f64>,
    /// Each swap start is moved up to this per axis, m [default: 0.05].
    #[arg(long, value_name = "M", help_heading = "Sweep ranges")]
    pub swap_jitter_m: Option<f64>,
    /// The steady wind's horizontal speed, uniform in LO..HI, m/s.
    #[arg(long, value_delimiter = ',', value_name = "LO[,HI]", help_heading = "Sweep ranges")]
    pub wind_speed_mps: Option<Vec<f64>>,
    /// Where the wind blows towards, clockwise from north, uniform in LO..HI, degrees [default: 0,360].
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "LO[,HI]",
        allow_negative_numbers = true,
        help_heading = "Sweep ranges"
    )]
    pub wind_direction_deg: Option<Vec<f64>>,
    /// The gusts' standard deviation per axis, uniform in LO..HI, m/s.
    #[arg(long, value_delimiter = ',', value_name = "LO[,HI]", help_heading = "Sweep ranges")]
    pub gust_std_mps: Option<Vec<f64>>,
    /// The gusts' correlation time, s [default: the mission's, else 2].
    #[arg(long, value_name = "S", help_heading = "Sweep ranges")]
    pub gust_time_s: Option<f64>,
    /// The formation error figures are taken from this time to the end, s [default: half the mission].
    #[arg(long, value_name = "S", help_heading = "Sweep ranges")]
    pub error_from_s: Option<f64>,
    /// With any --sweep-link-*: each run is flown by the commander and simulated MAVLink vehicles
    /// in-process (as `simulate --link-*`), both ways losing datagrams with a probability
    /// uniform in LO..HI.
    #[arg(long, value_delimiter = ',', value_name = "LO[,HI]", help_heading = "Sweep ranges")]
    pub sweep_link_loss: Option<Vec<f64>>,
    /// … and delaying them by a delay uniform in LO..HI, ms.
    #[arg(long, value_delimiter = ',', value_name = "LO[,HI]", help_heading = "Sweep ranges")]
    pub sweep_link_delay_ms: Option<Vec<f64>>,
    /// … with a jitter uniform in LO..HI (at most the delay), ms.
    #[arg(long, value_delimiter = ',', value_name = "LO[,HI]", help_heading = "Sweep ranges")]
    pub sweep_link_jitter_ms: Option<Vec<f64>>,
}

impl SweepRangeArgs {
    /// The settings these options give (what they do not say stays `None`), each checked as
    /// the mission's `[sweep]` is; the error names the option.
    pub fn config(&self) -> Result<crate::mission::sweep::SweepConfig, String> {
        use crate::mission::sweep::check;
        fn flag(name: &'static str) -> impl Fn((String, String)) -> String {
            move |(message, hint)| format!("--{name}: {message} ({hint})")
        }
        let pair = |name: &str, v: &[f64]| match v {
            [x] => Ok([*x, *x]),
            [lo, hi] => Ok([*lo, *hi]),
            other => Err(format!("--{name} takes LO or LO,HI, got {} numbers", other.len())),
        };
        let mut c = crate::mission::sweep::SweepConfig::default();
        if let Some(s) = &self.start {
            c.start = Some(s.parse().map_err(|e| format!("--start: {e}"))?);
        }
        if let Some(s) = &self.assign {
            c.assign = Some(crate::mission::sweep::parse_assign(s).map_err(|e| format!("--assign: {e}"))?);
        }
        if let Some(v) = &self.box_m {
            let [n, e, d] = v[..] else {
                return Err(format!("--box-m takes three numbers N,E,D, got {}", v.len()));
            };
            c.box_m = Some(check::box_m([n, e, d]).map_err(flag("box-m"))?);
        }
        if let Some(x) = self.start_spacing_m {
            c.start_spacing_m = Some(
                check::positive("start_spacing_m", x, "the closest two box starts may be, m")
                    .map_err(flag("start-spacing-m"))?,
            );
        }
        if let Some(x) = self.swap_jitter_m {
            c.swap_jitter_m = Some(check::length("swap_jitter_m", x).map_err(flag("swap-jitter-m"))?);
        }
        if let Some(v) = &self.wind_speed_mps {
            c.wind_speed_mps = Some(check::wind_speed(pair("wind-speed-mps", v)?).map_err(flag("wind-speed-mps"))?);
        }
        if let Some(v) = &self.wind_direction_deg {
            c.wind_direction_deg =
                Some(check::wind_direction(pair("wind-direction-deg", v)?).map_err(flag("wind-direction-deg"))?);
        }
        if let Some(v) = &self.gust_std_mps {
            c.gust_std_mps = Some(check::gust_std(pair("gust-std-mps", v)?).map_err(flag("gust-std-mps"))?);
        }
        if let Some(x) = self.gust_time_s {
            c.gust_time_s =
                Some(check::positive("gust_time_s", x, "the gusts' correlation time, s").map_err(flag("gust-time-s"))?);
        }
        if let Some(x) = self.error_from_s {
            c.error_from_s = Some(check::length("error_from_s", x).map_err(flag("error-from-s"))?);
        }
        if let Some(v) = &self.sweep_link_loss {
            c.link_loss = Some(check::link_loss(pair("sweep-link-loss", v)?).map_err(flag("sweep-link-loss"))?);
        }
        if let Some(v) = &self.sweep_link_delay_ms {
            c.link_delay_ms = Some(
                check::link_ms("link_delay_ms", pair("sweep-link-delay-ms", v)?)
                    .map_err(flag("sweep-link-delay-ms"))?,
            );
        }
        if let Some(v) = &self.sweep_link_jitter_ms {
            c.link_jitter_ms = Some(
                check::link_ms("link_jitter_ms", pair("sweep-link-jitter-ms", v)?)
                    .map_err(flag("sweep-link-jitter-ms"))?,
            );
        }
        Ok(c)
    }

    /// Whether any option is given.
    pub fn any(&self) -> bool {
        !self.flags().is_empty()
    }

    /// The options given, as they would be typed (for the replay command a sweep prints).
    pub fn flags(&self) -> Vec<String> {
        let list = |v: &[f64]| v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(",");
        let mut out = Vec::new();
        let mut push = |name: &str, value: Option<String>| {
            if let Some(v) = value {
                out.push(format!("--{name}"));
                out.push(v);
            }
        };
        push("start", self.start.clone());
        push("assign", self.assign.clone());
        push("box-m", self.box_m.as_deref().map(list));
        push("start-spacing-m", self.start_spacing_m.map(|x| format!("{x}")));
        push("swap-jitter-m", self.swap_jitter_m.map(|x| format!("{x}")));
        push("wind-speed-mps", self.wind_speed_mps.as_deref().map(list));
        push("wind-direction-deg", self.wind_direction_deg.as_deref().map(list));
        push("gust-std-mps", self.gust_std_mps.as_deref().map(list));
        push("gust-time-s", self.gust_time_s.map(|x| format!("{x}")));
        push("error-from-s", self.error_from_s.map(|x| format!("{x}")));
        push("sweep-link-loss", self.sweep_link_loss.as_deref().map(list));
        push("sweep-link-delay-ms", self.sweep_link_delay_ms.as_deref().map(list));
        push("sweep-link-jitter-ms", self.sweep_link_jitter_ms.as_deref().map(list));
        out
    }
}

#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// The mission files (TOML), e.g. mission/*.toml.
    #[arg(required = true, value_name = "MISSION")]
    pub missions: Vec<PathBuf>,
    /// Print the reports as JSON (an array, one entry per mission, errors included).
    #[arg(long)]
    pub json: bool,
    /// Wall time the quick run of each mission may take, s; a longer mission is run for its
    /// first part only, and the report says so.
    #[arg(long, default_value_t = 2.0, value_name = "S")]
    pub budget_s: f64,
    /// Run the whole of every mission, whatever it takes.
    #[arg(long, conflicts_with = "no_run")]
    pub full: bool,
    /// Validate and summarise only, without the quick run.
    #[arg(long)]
    pub no_run: bool,
}

#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("fleet").required(true).args(["mission", "vehicles"])))]
pub struct SimArgs {
    /// Start the vehicles where this mission places them, with its airframe, profile, ground,
    /// wind and sensor noise.
    #[arg(long, value_name = "MISSION")]
    pub mission: Option<PathBuf>,
    /// Start N vehicles landed on a ground plane in a grid. Past 255 (or --per-network) they
    /// are on several MAVLink networks, each with system ids from 1 and its own ports: network
    /// k's are network 0's (PX4 SITL's) plus k · --network-port-offset (docs/simulator.md).
    #[arg(long, value_name = "N")]
    pub vehicles: Option<usize>,
    /// With --vehicles: how many vehicles each MAVLink network holds (1–255), in order: vehicle
    /// i is system i mod K + 1 of network i div K.
    #[arg(long, default_value_t = 255, value_name = "K", value_parser = clap::value_parser!(u8).range(1..))]
    pub per_network: u8,
    /// Grid spacing for --vehicles, m.
    #[arg(long, default_value_t = 2.0, value_name = "M")]
    pub spacing_m: f64,
    /// Vehicle profile for --vehicles: realistic (thrust-to-weight 2.5, limits) or ideal.
    #[arg(long, default_value = "realistic")]
    pub profile: String,
    /// The flight stack's inner loop the vehicles fly: quadform (quadform's own attitude law),
    /// px4 (PX4's attitude and rate controllers, thrust model and SET_ATTITUDE_TARGET rules) or
    /// ardupilot (ArduCopter's; docs/autopilots.md) [default: the mission's [vehicles]
    /// autopilot, else quadform].
    #[arg(long, value_name = "STACK", value_parser = parse_autopilot)]
    pub autopilot: Option<quadform_sim::FlightStack>,
    #[command(flatten)]
    pub ports: PortArgs,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0, value_name = "F")]
    pub speed_factor: f64,
    /// Stop after this much simulated time [default: run until Ctrl-C].
    #[arg(long, value_name = "S")]
    pub duration_s: Option<f64>,
    #[command(flatten)]
    pub link: LinkArgs,
    #[command(flatten)]
    pub realtime: RealtimeArgs,
    #[command(flatten)]
    pub disturbances: DisturbanceArgs,
    /// Fault injection: these vehicles (system ids) fail a preflight check, as a PX4 vehicle with
    /// an uncalibrated sensor does: every arm request is refused (TEMPORARILY_REJECTED, with a
    /// STATUSTEXT "Arming denied: …"), forced or not, and SYS_STATUS shows the pre-arm check unhealthy.
    #[arg(long, value_delimiter = ',', value_name = "ID[,ID…]")]
    pub fail_preflight: Vec<u8>,
    /// Sign every frame with this MAVLink 2 signing key and refuse every frame not signed with
    /// it (unsigned, wrong key, replayed): a file of exactly 32 raw bytes or 64 hex digits (make
    /// one with `head -c 32 /dev/urandom > key`; docs/simulator.md).
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// Serve a live web view of the simulated vehicles on ADDR:PORT (default 127.0.0.1:8090; a
    /// bare PORT is on loopback): where each vehicle truly is, its attitude, thrust against its
    /// limits, its autopilot's mode and arming, trails, the closest pair (docs/view.md). No slots
    /// or centre: the simulator does not know them. Read-only. Anything but a loopback address
    /// must be given and prints a warning.
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = crate::view::server::DEFAULT_ADDR)]
    pub view: Option<String>,
    /// Home (local origin) latitude, degrees.
    #[arg(long, default_value_t = 47.397742, value_name = "DEG", allow_negative_numbers = true)]
    pub home_lat_deg: f64,
    /// Home longitude, degrees.
    #[arg(long, default_value_t = 8.545594, value_name = "DEG", allow_negative_numbers = true)]
    pub home_lon_deg: f64,
    /// Home altitude above mean sea level, m.
    #[arg(long, default_value_t = 488.0, value_name = "M", allow_negative_numbers = true)]
    pub home_alt_m: f64,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// The mission file (TOML), e.g. mission/paper.toml.
    pub mission: PathBuf,
    /// The autopilot the vehicles run, instead of the mission's `[vehicles] autopilot`:
    /// quadform, px4 or ardupilot (docs/autopilots.md). It sets the embedded simulator's stack
    /// and the commander's model of the vehicles' attitude loop.
    #[arg(long, value_name = "STACK", value_parser = parse_autopilot)]
    pub autopilot: Option<quadform_sim::FlightStack>,
    /// Output folder [default: a new folder under out/, printed at the end].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Also draw the paper's figures (PNG) into the output folder.
    #[arg(long)]
    pub plot: bool,
    /// Rows per vehicle per second in trajectory.csv [default: the mission's, else 100].
    #[arg(long, value_name = "HZ")]
    pub sample_rate_hz: Option<f64>,
    /// Override the mission's physics step, in seconds (e.g. 0.0005 to check convergence).
    #[arg(long, value_name = "S")]
    pub physics_dt_s: Option<f64>,
    /// Step the vehicles on N threads [default: every core]; the files are the same, bit for
    /// bit, for any N (each vehicle's arithmetic is its own).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub jobs: Option<u32>,
    /// With any of these, the mission is flown by the real commander and simulated MAVLink
    /// vehicles in one process on simulated time (as `fly` flies it), through the impaired
    /// link: deterministic for a seed.
    #[command(flatten)]
    pub link: LinkArgs,
    /// Replay run SEED of `quadform sweep` (with the same range options): the mission with that
    /// run's starts, wind and noise seeds; also writes its sweep.csv row as sweep-run.csv.
    #[arg(long, value_name = "SEED")]
    pub sweep_seed: Option<u64>,
    #[command(flatten)]
    pub sweep: SweepRangeArgs,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Link impairment, shared by `sim`, `fly` (its embedded simulator) and `simulate` (which then
/// flies the commander and the vehicles in-process): `--link-*` for both directions,
/// `--uplink-*` (to the vehicles) and `--downlink-*` (from them) to override one direction.
/// Wind and sensor noise for `sim --vehicles N` (a mission sets them in `[world]` and
/// `[sensors]`; docs/simulator.md, "Wind and sensor noise"). All zero by default.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct DisturbanceArgs {
    /// Steady wind, the air's velocity north, east, down, m/s (needs drag: not with --profile ideal).
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "N,E,D",
        allow_negative_numbers = true,
        help_heading = "Wind and sensor noise"
    )]
    pub wind_mps: Option<Vec<f64>>,
    /// Standard deviation of each gust axis (Ornstein–Uhlenbeck), m/s.
    #[arg(long, value_name = "MPS", help_heading = "Wind and sensor noise")]
    pub gust_std_mps: Option<f64>,
    /// Correlation time of the gusts, s (needed with --gust-std-mps).
    #[arg(long, value_name = "S", help_heading = "Wind and sensor noise")]
    pub gust_time_s: Option<f64>,
    /// Seed of the wind (each vehicle draws its own stream from it) [default: 1].
    #[arg(long, value_name = "N", help_heading = "Wind and sensor noise")]
    pub wind_seed: Option<u64>,
    /// White Gaussian noise on the reported position, per axis, m.
    #[arg(long, value_name = "M", help_heading = "Wind and sensor noise")]
    pub position_noise_m: Option<f64>,
    /// White Gaussian noise on the reported velocity, per axis, m/s.
    #[arg(long, value_name = "MPS", help_heading = "Wind and sensor noise")]
    pub velocity_noise_mps: Option<f64>,
    /// A random rotation of the reported attitude, per body axis, degrees.
    #[arg(long, value_name = "DEG", help_heading = "Wind and sensor noise")]
    pub attitude_noise_deg: Option<f64>,
    /// Seed of the sensor noise [default: 1].
    #[arg(long, value_name = "N", help_heading = "Wind and sensor noise")]
    pub noise_seed: Option<u64>,
}

impl DisturbanceArgs {
    /// True when no option is given.
    pub fn is_empty(&self) -> bool {
        self.wind_mps.is_none()
            && self.gust_std_mps.is_none()
            && self.gust_time_s.is_none()
            && self.wind_seed.is_none()
            && self.position_noise_m.is_none()
            && self.velocity_noise_mps.is_none()
            && self.attitude_noise_deg.is_none()
            && self.noise_seed.is_none()
    }

    /// The wind and the noise, checked (an error names the option).
    pub fn models(&self) -> Result<(quadform_sim::WindConfig, quadform_sim::SensorNoise), String> {
        let steady_mps = match self.wind_mps.as_deref() {
            None => nalgebra::Vector3::zeros(),
            Some([n, e, d]) => nalgebra::Vector3::new(*n, *e, *d),
            Some(other) => return Err(format!("--wind-mps takes three numbers N,E,D, got {}", other.len())),
        };
        let wind = quadform_sim::WindConfig {
            steady_mps,
            gust_std_mps: self.gust_std_mps.unwrap_or(0.0),
            gust_time_s: self.gust_time_s.unwrap_or(0.0),
            seed: self.wind_seed.unwrap_or(1),
        };
        wind.validate().map_err(|e| format!("--wind-mps/--gust-std-mps/--gust-time-s: {e}"))?;
        let noise = quadform_sim::SensorNoise {
            position_m: self.position_noise_m.unwrap_or(0.0),
            velocity_mps: self.velocity_noise_mps.unwrap_or(0.0),
            attitude_rad: self.attitude_noise_deg.unwrap_or(0.0).to_radians(),
            seed: self.noise_seed.unwrap_or(1),
        };
        noise.validate().map_err(|e| format!("--position-noise-m/--velocity-noise-mps/--attitude-noise-deg: {e}"))?;
        Ok((wind, noise))
    }
}

/// Real-time scheduling of the loops that keep a wall clock (docs/performance.md, "Real-time
/// scheduling").
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct RealtimeArgs {
    /// Run the control tick and the simulator's physics at normal priority. By default they run
    /// under SCHED_FIFO when the machine permits it (root, CAP_SYS_NICE or an rtprio limit), so
    /// that a browser or a build on the same cores cannot make them late.
    #[arg(long)]
    pub no_realtime: bool,
}

#[derive(Debug, Clone, Default, clap::Args)]
pub struct LinkArgs {
    /// Probability that a datagram is lost, both directions (0–1).
    #[arg(long, value_name = "P", help_heading = "Link impairment")]
    pub link_loss: Option<f64>,
    /// Delay added to every datagram, both directions, ms.
    #[arg(long, value_name = "MS", help_heading = "Link impairment")]
    pub link_delay_ms: Option<f64>,
    /// Jitter: the delay is uniform in delay ± this, both directions, ms (at most the delay).
    #[arg(long, value_name = "MS", help_heading = "Link impairment")]
    pub link_jitter_ms: Option<f64>,
    /// Probability that a datagram is delivered twice, both directions (0–1).
    #[arg(long, value_name = "P", help_heading = "Link impairment")]
    pub link_duplicate: Option<f64>,
    /// Probability that a datagram is held back (2 × jitter + 20 ms) so that later ones overtake
    /// it, both directions (0–1).
    #[arg(long, value_name = "P", help_heading = "Link impairment")]
    pub link_reorder: Option<f64>,
    /// Seed of the impairment (each vehicle and direction draws its own stream from it).
    #[arg(long, value_name = "N", help_heading = "Link impairment")]
    pub link_seed: Option<u64>,
    /// --link-loss, to the vehicles only.
    #[arg(long, value_name = "P", help_heading = "Link impairment")]
    pub uplink_loss: Option<f64>,
    /// --link-delay-ms, to the vehicles only.
    #[arg(long, value_name = "MS", help_heading = "Link impairment")]
    pub uplink_delay_ms: Option<f64>,
    /// --link-jitter-ms, to the vehicles only.
    #[arg(long, value_name = "MS", help_heading = "Link impairment")]
    pub uplink_jitter_ms: Option<f64>,
    /// --link-duplicate, to the vehicles only.
    #[arg(long, value_name = "P", help_heading = "Link impairment")]
    pub uplink_duplicate: Option<f64>,
    /// --link-reorder, to the vehicles only.
    #[arg(long, value_name = "P", help_heading = "Link impairment")]
    pub uplink_reorder: Option<f64>,
    /// --link-loss, from the vehicles only.
    #[arg(long, value_name = "P", help_heading = "Link impairment")]
    pub downlink_loss: Option<f64>,
    /// --link-delay-ms, from the vehicles only.
    #[arg(long, value_name = "MS", help_heading = "Link impairment")]
    pub downlink_delay_ms: Option<f64>,
    /// --link-jitter-ms, from the vehicles only.
    #[arg(long, value_name = "MS", help_heading = "Link impairment")]
    pub downlink_jitter_ms: Option<f64>,
    /// --link-duplicate, from the vehicles only.
    #[arg(long, value_name = "P", help_heading = "Link impairment")]
    pub downlink_duplicate: Option<f64>,
    /// --link-reorder, from the vehicles only.
    #[arg(long, value_name = "P", help_heading = "Link impairment")]
    pub downlink_reorder: Option<f64>,
}

/// The default `--link-seed`.
pub const DEFAULT_LINK_SEED: u64 = 1;

impl LinkArgs {
    /// Whether any `--link-*`, `--uplink-*` or `--downlink-*` option was given.
    pub fn any(&self) -> bool {
        [
            self.link_loss,
            self.link_delay_ms,
            self.link_jitter_ms,
            self.link_duplicate,
            self.link_reorder,
            self.uplink_loss,
            self.uplink_delay_ms,
            self.uplink_jitter_ms,
            self.uplink_duplicate,
            self.uplink_reorder,
            self.downlink_loss,
            self.downlink_delay_ms,
            self.downlink_jitter_ms,
            self.downlink_duplicate,
            self.downlink_reorder,
        ]
        .iter()
        .any(Option::is_some)
            || self.link_seed.is_some()
    }

    /// The impairment these options describe, checked: probabilities in [0, 1], delays finite
    /// and ≥ 0, jitter at most the delay (so that no delay is ever negative).
    pub fn impairment(&self) -> Result<quadform_sim::link::impair::LinkImpairment, String> {
        use quadform_sim::link::impair::ImpairConfig;
        let one = |flag: &str, loss, delay_ms, jitter_ms, duplicate, reorder| -> Result<ImpairConfig, String> {
            let pick = |own: Option<f64>, both: Option<f64>| own.or(both).unwrap_or(0.0);
            let c = ImpairConfig {
                loss_probability: pick(loss, self.link_loss),
                delay_s: pick(delay_ms, self.link_delay_ms) * 1e-3,
                jitter_s: pick(jitter_ms, self.link_jitter_ms) * 1e-3,
                duplicate_probability: pick(duplicate, self.link_duplicate),
                reorder_probability: pick(reorder, self.link_reorder),
            };
            c.validate(flag).map_err(|e| format!("{e} (--link-*/--{flag}-* options)"))?;
            Ok(c)
        };
        Ok(quadform_sim::link::impair::LinkImpairment {
            uplink: one(
                "uplink",
                self.uplink_loss,
                self.uplink_delay_ms,
                self.uplink_jitter_ms,
                self.uplink_duplicate,
                self.uplink_reorder,
            )?,
            downlink: one(
                "downlink",
                self.downlink_loss,
                self.downlink_delay_ms,
                self.downlink_jitter_ms,
                self.downlink_duplicate,
                self.downlink_reorder,
            )?,
            seed: self.link_seed.unwrap_or(DEFAULT_LINK_SEED),
        })
    }
}

/// The port plan options shared by `sim` and `fly`.
#[derive(Debug, Clone, clap::Args)]
pub struct PortArgs {
    /// Address every link binds and sends to.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Vehicle i's offboard/API link binds this + i (PX4 SITL: 14580).
    #[arg(long, default_value_t = 14580, value_name = "PORT")]
    pub offboard_bind_base: u16,
    /// Vehicle i's offboard link sends to this + i, capped at this + 9 (PX4 SITL: 14540).
    #[arg(long, default_value_t = 14540, value_name = "PORT")]
    pub offboard_remote_base: u16,
    /// Vehicle i's ground-station link binds this + i (PX4 SITL: 18570).
    #[arg(long, default_value_t = 18570, value_name = "PORT")]
    pub gcs_bind_base: u16,
    /// Every ground-station link sends here (QGroundControl: 14550).
    #[arg(long, default_value_t = 14550, value_name = "PORT")]
    pub gcs_remote_port: u16,
    /// Several MAVLink networks (more than 255 vehicles): network k's ports are network 0's
    /// plus k · this (network 1: offboard 15680…, sends to 15640–15649 and QGroundControl's
    /// 15650; ground-station binds 19670…). 1100 keeps networks 0–42 clear of each other and of
    /// PX4's and ArduPilot's usual ports.
    #[arg(long, default_value_t = quadform_sim::link::NETWORK_PORT_OFFSET, value_name = "PORTS")]
    pub network_port_offset: u16,
}

impl PortArgs {
    /// The port plan these options describe.
    pub fn plan(&self) -> Result<quadform_sim::link::PortPlan, String> {
        let host = self.host.parse().map_err(|_| format!("--host {} is not an IP address", self.host))?;
        Ok(quadform_sim::link::PortPlan {
            host,
            offboard_bind_base: self.offboard_bind_base,
            offboard_remote_base: self.offboard_remote_base,
            gcs_bind_base: self.gcs_bind_base,
            gcs_remote_port: self.gcs_remote_port,
        })
    }
}

/// What makes `fly` one vehicle's agent (set by `quadform agent`, not a `fly` option).
#[derive(Debug, Clone)]
pub struct AgentSpec {
    /// The system id of the vehicle this agent flies.
    pub id: u8,
    /// The swarm network's links.
    pub swarm: Vec<crate::commander::link::Endpoint>,
    /// When the mission clock starts, Unix time, s.
    pub start_at_unix_s: f64,
}

#[derive(Debug, clap::Args)]
pub struct AgentArgs {
    /// The mission file (TOML), the same for every agent of the formation.
    pub mission: PathBuf,
    /// The system id of the vehicle this agent flies (a `[[vehicle]] id` of the mission).
    #[arg(long, value_name = "ID", value_parser = clap::value_parser!(u8).range(1..))]
    pub id: u8,
    /// The link to its own vehicle, e.g. udpin:0.0.0.0:14540 (PX4 SITL instance 0, or
    /// `quadform sim`'s vehicle 1), udpout:…, tcpout:…, serial:… (docs/connections.md).
    #[arg(long, value_name = "URL", value_parser = parse_endpoint)]
    pub vehicle: crate::commander::link::Endpoint,
    /// A link of the swarm network (repeat for several): its vehicle's telemetry and its own
    /// heartbeat go out on every one, its neighbours' come in. udpout:ROUTER:PORT to a
    /// mavlink-router or MAVProxy, or udpin:ADDR:PORT to be sent to (docs/agents.md).
    #[arg(long, value_name = "URL", value_parser = parse_endpoint, required = true)]
    pub swarm: Vec<crate::commander::link::Endpoint>,
    /// When the mission clock starts, Unix time in seconds, the same for every agent (e.g.
    /// `$(( $(date +%s) + 20 ))`): each arms its vehicle just before and takes off at it.
    #[arg(long, value_name = "UNIX_S")]
    pub start_at: f64,
    /// The agent's own MAVLink system id towards its vehicle.
    #[arg(long, default_value_t = 255, value_name = "ID", value_parser = clap::value_parser!(u8).range(1..))]
    pub gcs_system_id: u8,
    /// Write trajectory.csv (its vehicle and its neighbours, from telemetry) and summary.json here.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Record every MAVLink frame sent and received as a .tlog.
    #[arg(long, value_name = "FILE.tlog")]
    pub log: Option<PathBuf>,
    /// How long preflight waits for a HEARTBEAT from its vehicle and every neighbour, s.
    #[arg(long, default_value_t = 30.0, value_name = "S")]
    pub preflight_timeout_s: f64,
    /// MAVLink 2 signing: the 32-byte secret key shared by the whole swarm (docs/connections.md).
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// Serve a live web view of the flight on ADDR:PORT (default 127.0.0.1:8090; a bare PORT is
    /// on loopback): the vehicles in 3-D with their trails, slots and links, each vehicle's mode,
    /// link, error, thrust and tilt, the phases, the closest pair and the events (docs/view.md).
    /// Read-only. Anything but a loopback address must be given and prints a warning.
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = crate::view::server::DEFAULT_ADDR)]
    pub view: Option<String>,
    /// Leave a neighbour out for good once it has left this agent's consensus. By default one
    /// heard again for 2 s, flying OFFBOARD for its own agent, is taken back (a healed
    /// partition merges; docs/agents.md).
    #[arg(long)]
    pub no_rejoin: bool,
    #[command(flatten)]
    pub realtime: RealtimeArgs,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Debug, clap::Args)]
pub struct FlyArgs {
    /// The mission file (TOML), e.g. mission/paper-udp.toml.
    pub mission: PathBuf,
    /// The autopilot the vehicles run, instead of the mission's `[vehicles] autopilot`:
    /// quadform, px4 or ardupilot (docs/autopilots.md). It sets the embedded simulator's stack
    /// and the commander's model of the vehicles' attitude loop.
    #[arg(long, value_name = "STACK", value_parser = parse_autopilot)]
    pub autopilot: Option<quadform_sim::FlightStack>,
    /// Fly vehicles that are already running (PX4 SITL or `quadform sim`), listening where
    /// they send their offboard traffic (the port plan: 14540 + i), instead of starting them in
    /// the embedded simulator.
    #[arg(long)]
    pub external: bool,
    /// Fly the vehicles on this link instead (implies --external; repeat for several):
    /// udpin:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT, serial:DEVICE[:BAUD], as MAVProxy
    /// spells them (see docs/connections.md). E.g. udpin:0.0.0.0:14540 for PX4 SITL. On a
    /// mission over several MAVLink networks, netK=URL says the link is network K's (a bare URL
    /// is network 0's), e.g. net1=udpin:0.0.0.0:15640; every network needs a link, and a link
    /// belongs to one network.
    #[arg(long, value_name = "[netK=]URL", value_parser = crate::commander::networks::parse_connect)]
    pub connect: Vec<crate::commander::networks::NetworkEndpoint>,
    /// The commander's own MAVLink system id (ground stations use 255; pick another if a
    /// vehicle or another ground station has it).
    #[arg(long, default_value_t = 255, value_name = "ID", value_parser = clap::value_parser!(u8).range(1..))]
    pub gcs_system_id: u8,
    /// Write trajectory.csv and summary.json (built from telemetry) here.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Also draw the figures into --out.
    #[arg(long, requires = "out")]
    pub plot: bool,
    /// Record every MAVLink frame sent and received as a .tlog (pymavlink and mavlogdump read it).
    #[arg(long, value_name = "FILE.tlog")]
    pub log: Option<PathBuf>,
    /// Sign everything sent with this MAVLink 2 signing key and refuse telemetry not signed with
    /// it; the embedded simulator's vehicles use it too. A file of exactly 32 raw bytes or 64
    /// hex digits (make one with `head -c 32 /dev/urandom > key`; docs/commander.md).
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// How long preflight waits for a HEARTBEAT from every vehicle before giving up (exit 1,
    /// naming the missing ones), s.
    #[arg(long, default_value_t = 15.0, value_name = "S")]
    pub preflight_timeout_s: f64,
    /// Take over vehicles that are already flying (left by a commander that stopped, holding or
    /// landing on their failsafe): no take-off, no arming; each setpoint starts at the vehicle's
    /// own state and fades onto the mission over a few seconds (docs/reliability.md). Needs
    /// --external or --connect, and every mission vehicle armed and in the air.
    #[arg(long)]
    pub resume: bool,
    /// Leave out for good a follower that left the formation. By default one that lost its link
    /// (or was cut off from the leader) and was sent to Hold is taken back once it has been
    /// heard again for 2 s, armed and holding: its slot fades from where it is onto its own
    /// (docs/commander.md).
    #[arg(long)]
    pub no_rejoin: bool,
    /// Serve a live web view of the flight on ADDR:PORT (default 127.0.0.1:8090; a bare PORT is
    /// on loopback): the vehicles in 3-D with their trails, slots and links, each vehicle's mode,
    /// link, error, thrust and tilt, the phases, the closest pair and the events (docs/view.md).
    /// Read-only. Anything but a loopback address must be given and prints a warning.
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = crate::view::server::DEFAULT_ADDR)]
    pub view: Option<String>,
    /// Set by `quadform agent`.
    #[arg(skip)]
    pub agent: Option<AgentSpec>,
    /// Impair the embedded simulator's links (not allowed with --external or --connect).
    #[command(flatten)]
    pub link: LinkArgs,
    #[command(flatten)]
    pub realtime: RealtimeArgs,
    #[command(flatten)]
    pub ports: PortArgs,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Formation sizes to measure, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "1,1000")]
    pub vehicles: Vec<usize>,
    /// Vehicle profile of the synthetic formation: ideal or realistic.
    #[arg(long, default_value = "ideal")]
    pub profile: String,
    /// Seconds of wall time to spend on each size (at least one repetition runs).
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Also time whole lockstep runs of this mission, without writing files.
    #[arg(long, value_name = "MISSION")]
    pub mission: Option<PathBuf>,
    /// Also time the control tick alone (the control core's share of a commander's period) for
    /// N vehicles at 50 Hz.
    #[arg(long, value_name = "N")]
    pub tick_vehicles: Option<usize>,
    /// Also fly this mission with the whole commander in-process (simulated vehicles, simulated
    /// time) and time each tick's work: decoding what arrived, the sequence, the control core,
    /// encoding the setpoints — everything but the sockets.
    #[arg(long, value_name = "MISSION")]
    pub commander: Option<PathBuf>,
    /// Step the vehicles of the lockstep runs (and of --tick-vehicles' formation) on N threads
    /// [default: every core]; the control tick itself runs on one.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub jobs: Option<u32>,
}

fn parse_autopilot(s: &str) -> Result<quadform_sim::FlightStack, String> {
    s.parse().map_err(|e: quadform_sim::stack::UnknownStack| e.to_string())
}

fn parse_endpoint(s: &str) -> Result<crate::commander::link::Endpoint, String> {
    s.parse()
}

/// `println!` that does not panic when stdout is closed (`quadform … | head`): a command's
/// report is best effort, its files and exit code are what count.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

/// An error and the exit code it maps to.
#[derive(Debug)]
pub struct Failure {
    /// What to tell the user.
    pub message: String,
    /// 1: the run failed; 2: bad input; 130: stopped by Ctrl-C (SIGINT, 128 + 2).
    pub code: u8,
}

impl Failure {
    /// Bad input: a mission or an argument.
    pub fn input(message: impl Into<String>) -> Self {
        Self { message: message.into(), code: 2 }
    }

    /// The run itself failed.
    pub fn run(message: impl Into<String>) -> Self {
        Self { message: message.into(), code: 1 }
    }

    /// The user stopped the run with Ctrl-C: not a success (exit 130, the shells' convention).
    pub fn interrupted(message: impl Into<String>) -> Self {
        Self { message: message.into(), code: 130 }
    }
}

/// Parse the command line, run the command, report.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    // The simulator reports at info level; `fly` shows its own live status (its events are in
    // it), so its log only warns; one-shot commands only warn. --quiet: errors only.
    let default_log = match &cli.command {
        Command::Sim(a) if !a.quiet => "info",
        Command::Fly(a) if a.quiet => "error",
        Command::Agent(a) if a.quiet => "error",
        Command::Sim(_) => "warn",
        _ => "warn",
    };
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_log)),
        )
        .with_writer(std::io::stderr)
        .try_init();
    let result = match cli.command {
        Command::Simulate(args) => commands::simulate::run(&args),
        Command::Sim(args) => commands::sim::run(&args),
        Command::Fly(args) => commands::fly::run(&args),
        Command::Agent(args) => commands::agent::run(&args),
        Command::Bench(args) => commands::bench::run(&args),
        Command::Check(args) => commands::check::run(&args),
        Command::Sweep(args) => commands::sweep::run(&args),
        Command::View(args) => commands::view::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
