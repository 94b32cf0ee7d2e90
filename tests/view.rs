//! The view in a real browser: headless Chromium (Debian's chromium and chromium-driver,
//! installed by the test when missing) driven over WebDriver.
//!
//! Live: `quadform fly mission/demo.toml --view` on the embedded simulator over loopback UDP.
//! From the page itself (`window.quadformView`): five vehicles, drawn where their telemetry put
//! them (each drawn position matched with the `LOCAL_POSITION_NED` of the same vehicle and
//! `time_boot_ms` in the commander's .tlog, within 1 cm), moving, the phase names the flight's
//! summary.json lists, and the event of a vehicle cut off mid-flight (its MAVLink signal failed
//! by MAV_CMD_INJECT_FAILURE from the ground-station port, as fly_failures.rs does). Then
//! `quadform view` of that .tlog: the slider moves the drawn vehicles to the positions the log
//! has at that time. Screenshots of both go to the test's target folder.
//!
//! The simulator's own view: `quadform sim --vehicles 3 --view`, vehicle 1 armed and sent up
//! by a test ground station; from the page, three vehicles, each drawn where the
//! `LOCAL_POSITION_NED` the simulator streams to its ground-station port puts it at that
//! vehicle time (within 1 cm), vehicle 1 climbing, its mode and arming in the table, frames at
//! 20 Hz or more while a second watcher never reads.
//!
//! Bad input, without a browser: a truncated .tlog (said, replayed up to its end, exit 2), a
//! folder without trajectory.csv and a file that is neither (said, exit 2 at once).

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::browser::{http, Browser};
use common::process::{mavlink_signal, param_set, port_args, send_as_gcs, sigint, stdout_lines, wait_for, Guard};
use mavlink::dialects::common::MavMessage;
use quadform_sim::link::codec::Inbound;
use serde_json::Value;

fn dir_for(test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("view-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::create_dir_all(&dir);
    dir
}

/// Start `quadform ARGS` with stdout read line by line and stderr to `stderr`; wait (20 s at
/// most) for its "view        http://…/" line; the child and the page's URL.
fn start_serving(args: &[String], stderr: &Path) -> (Guard, String) {
    let err = std::fs::File::create(stderr).unwrap_or_else(|e| panic!("create {}: {e}", stderr.display()));
    let mut child = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(err)
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start quadform: {e}"));
    let rx = stdout_lines(&mut child);
    let guard = Guard(child);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(20) {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(line) => {
                if let Some(url) = line.strip_prefix("view        ").and_then(|l| l.split_whitespace().next()) {
                    // Keep reading stdout so that the child never blocks on a full pipe.
                    std::thread::spawn(move || while rx.recv().is_ok() {});
                    return (guard, url.to_string());
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(_) => break,
        }
    }
    panic!("quadform {args:?} printed no view URL: {}", std::fs::read_to_string(stderr).unwrap_or_default());
}

/// Every LOCAL_POSITION_NED of a .tlog: by (system id, time_boot_ms), its record time (s since
/// the epoch) and position.
/// One LOCAL_POSITION_NED of the .tlog: its sender, its `time_boot_ms`, the record's Unix
/// time (µs) and the position.
#[derive(Clone, Copy, Debug)]
struct Reported {
    id: u32,
    ms: u32,
    at_us: u64,
    p: [f64; 3],
}

/// Every vehicle position of the .tlog, in the log's order (a vehicle may repeat a
/// `time_boot_ms`, so nothing is keyed by it alone).
fn positions(tlog: &Path) -> Vec<Reported> {
    let mut out = Vec::new();
    for (t, f) in common::tlog_frames(tlog) {
        let Inbound::Message { header, message, .. } = f else { continue };
        if let MavMessage::LOCAL_POSITION_NED(p) = *message {
            let at_us = (t * 1e6).round() as u64;
            out.push(Reported {
                id: header.system_id,
                ms: p.time_boot_ms,
                at_us,
                p: [f64::from(p.x), f64::from(p.y), f64::from(p.z)],
            });
        }
    }
    out
}

/// What the page shows now, from `window.quadformView`.
const MODEL: &str = "const v = window.quadformView; return JSON.parse(JSON.stringify({mode: v.mode, \
     stage: v.stage, t_s: v.t_s, connected: v.connected, frames: v.frames_received, drawn: v.drawn || [], \
     phases: v.phase_names || [], events: v.events_shown || [], error: v.error, \
     mission_t_s: v.frame ? v.frame.mission_t_s : null, vehicles: v.scene ? v.scene.vehicle_ids.length : 0}));";

fn drawn_of(model: &Value) -> Vec<(u32, Option<u32>, [f64; 3])> {
    model["drawn"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|d| {
                    let p = |k: usize| d["drawn_m"][k].as_f64().unwrap_or(f64::NAN);
                    (
                        d["id"].as_u64().unwrap_or(0) as u32,
                        d["telemetry_ms"].as_u64().map(|t| t as u32),
                        [p(0), p(1), p(2)],
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn the_live_view_and_the_replay_show_the_flight_in_a_real_browser() {
    let dir = dir_for("browser");
    let plan = common::free_plan(5);
    // The block's last ports: the view's HTTP and chromedriver's (the vehicles use base..base+160).
    let (view_port, driver_port) = (plan.offboard_bind_base + 190, plan.offboard_bind_base + 191);
    let mission = common::repo().join("mission/demo.toml");
    let tlog = dir.join("flight.tlog");
    let out = dir.join("out");
    let mut args: Vec<String> = vec!["fly".into(), mission.display().to_string(), "--view".into()];
    args.push(format!("127.0.0.1:{view_port}"));
    args.extend(["--log".into(), tlog.display().to_string(), "--out".into(), out.display().to_string()]);
    args.extend(port_args(&plan));
    let browser = Browser::start(driver_port);
    let (mut fly, url) = start_serving(&args, &dir.join("fly.stderr"));
    assert_eq!(url, format!("http://127.0.0.1:{view_port}/"));
    // The vehicle to cut off: vehicle 3 accepts injected failures from its ground-station port.
    let gcs = std::net::UdpSocket::bind(("127.0.0.1", 0)).unwrap_or_else(|e| panic!("bind: {e}"));
    let victim = plan.vehicle(2).gcs_bind;
    // Sent once the vehicles fly (the embedded simulator starts after the view).
    let allow_failures = param_set(3, "SYS_FAILURE_EN", 1.0);
    let signal = |off: bool| mavlink_signal(3, off);
    // A second watcher that opens the WebSocket and never reads: a stalled browser. The page
    // must still get its frames at 20 Hz or more, and the flight must not notice.
    let stalled = open_websocket(view_port);
    browser.goto(&url);
    let started = Instant::now();
    let mut samples: Vec<Value> = Vec::new();
    let mut cut_at: Option<Instant> = None;
    let mut restored = false;
    let mut event_seen = None;
    // Sample the page every 0.25 s through the formation phase.
    while started.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(250));
        let m = browser.eval(MODEL);
        assert!(m["error"].is_null(), "the page failed: {m}");
        let mission_t = m["mission_t_s"].as_f64().unwrap_or(-1.0);
        if m["stage"] == "formation" {
            if samples.is_empty() {
                send_as_gcs(&gcs, victim, &allow_failures);
            }
            samples.push(m.clone());
        }
        if cut_at.is_none() && m["stage"] == "formation" && mission_t > 8.0 {
            send_as_gcs(&gcs, victim, &signal(true));
            cut_at = Some(Instant::now());
        }
        let left = m["events"].as_array().is_some_and(|e| {
            e.iter().any(|t| t.as_str().is_some_and(|t| t.contains("vehicle 3: ") && t.contains("left the formation")))
        });
        if left && event_seen.is_none() {
            event_seen = cut_at.map(|c| c.elapsed());
            browser.screenshot(&dir.join("view-live.png"));
        }
        if let Some(c) = cut_at {
            if !restored && c.elapsed() > Duration::from_millis(2500) {
                send_as_gcs(&gcs, victim, &signal(false));
                restored = true;
            }
        }
        if m["stage"] == "land" || (!m["connected"].as_bool().unwrap_or(true) && m["frames"].as_u64() > Some(0)) {
            break;
        }
    }
    let last_model = browser.eval(MODEL);
    let status = wait_for(&mut fly.0, Duration::from_secs(60));
    let stderr = std::fs::read_to_string(dir.join("fly.stderr")).unwrap_or_default();
    assert_eq!(status.and_then(|s| s.code()), Some(0), "the flight failed: {stderr}");
    drop(stalled);
    let first = samples.first().cloned().unwrap_or(Value::Null);
    assert_eq!(first["vehicles"], 5, "{first}");
    assert!(samples.len() > 20, "only {} samples of the formation phase", samples.len());
    let frames = last_model["frames"].as_u64().unwrap_or(0);
    eprintln!(
        "{} samples of the page, {frames} frames received, the cut-off event after {event_seen:?}",
        samples.len()
    );
    // Frames at 20 Hz or more through the formation phase, by the commander's clock.
    let (a, b) = (&samples[0], &samples[samples.len() - 1]);
    let span_s = b["t_s"].as_f64().unwrap_or(0.0) - a["t_s"].as_f64().unwrap_or(0.0);
    let rate_hz = (b["frames"].as_f64().unwrap_or(0.0) - a["frames"].as_f64().unwrap_or(0.0)) / span_s;
    eprintln!("the page got {rate_hz:.1} frames/s over {span_s:.1} s of the formation phase");
    assert!(rate_hz >= 20.0, "the page got {rate_hz:.1} frames/s");
    // The event of the cut-off, within 3 s (the commander drops it after 0.5 s of silence).
    let seen = event_seen.unwrap_or_else(|| panic!("no 'left the formation' event for vehicle 3: {last_model}"));
    assert!(seen < Duration::from_secs(3), "the event came {seen:?} after the cut");
    // Every drawn position is a position vehicle 3's and the others' telemetry reported.
    let reported = positions(&tlog);
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for s in &samples {
        let drawn = drawn_of(s);
        assert_eq!(drawn.len(), 5, "not 5 vehicles drawn: {s}");
        for (id, ms, p) in drawn {
            let Some(ms) = ms else { continue };
            let nearest =
                reported.iter().filter(|r| r.id == id && r.ms == ms).map(|r| distance(&p, &r.p)).min_by(f64::total_cmp);
            let Some(d) = nearest else {
                panic!("vehicle {id} drawn at its time {ms} ms, which its telemetry never had")
            };
            worst = worst.max(d);
            checked += 1;
        }
    }
    eprintln!("{checked} drawn positions against the telemetry: worst {:.2e} m", worst);
    assert!(checked >= 5 * 20, "only {checked} drawn positions checked");
    assert!(worst < 0.01, "a drawn position is {worst} m from its telemetry");
    // They move: the leader flies a 2 m circle at 0.5 rad/s from mission time 5 s.
    let moved = drawn_of(&samples[0])
        .iter()
        .zip(drawn_of(&samples[samples.len() - 1]))
        .any(|(a, b)| distance(&a.2, &b.2) > 0.5);
    assert!(moved, "the drawn vehicles did not move: {} → {}", samples[0], samples[samples.len() - 1]);
    // The phases the page names are the flight's (summary.json), in order, up to the formation.
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap_or_default())
        .unwrap_or(Value::Null);
    let flown: Vec<String> = summary["phases"]
        .as_array()
        .map(|a| a.iter().filter_map(|p| p["name"].as_str().map(str::to_string)).collect())
        .unwrap_or_default();
    let shown: Vec<String> = samples[samples.len() - 1]["phases"]
        .as_array()
        .map(|a| a.iter().filter_map(|p| p.as_str().map(str::to_string)).collect())
        .unwrap_or_default();
    assert!(shown.iter().any(|p| p == "formation") && shown.iter().any(|p| p == "arm"), "{shown:?}");
    assert!(flown.starts_with(&shown), "the page's phases {shown:?} are not the flight's {flown:?}");

    // The replay of the same flight's .tlog: the slider moves the vehicles to that time.
    let replay_port = plan.offboard_bind_base + 192;
    let args: Vec<String> = vec![
        "view".into(),
        tlog.display().to_string(),
        "--addr".into(),
        format!("127.0.0.1:{replay_port}"),
        "--mission".into(),
        mission.display().to_string(),
    ];
    let (mut view, url) = start_serving(&args, &dir.join("view.stderr"));
    browser.goto(&url);
    let loaded = Instant::now();
    while browser.eval(MODEL)["mode"] != "replay" {
        assert!(loaded.elapsed() < Duration::from_secs(20), "the replay did not load");
        std::thread::sleep(Duration::from_millis(200));
    }
    // The replay's clock starts at the log's first MAVLink record, in whole microseconds.
    let records = common::tlog_frames(&tlog);
    let log_t0_us = records.first().map_or(0, |r| (r.0 * 1e6).round() as u64);
    let mut at_slider = Vec::new();
    for t in [6.0, 14.5] {
        let script = format!(
            "const s = document.getElementById('slider'); s.value = '{t}'; \
             s.dispatchEvent(new Event('input')); {MODEL}"
        );
        let m = browser.eval(&script);
        let shown_t = m["t_s"].as_f64().unwrap_or(f64::NAN);
        assert!((shown_t - t).abs() < 0.051, "slider at {t} s shows {shown_t} s");
        let drawn = drawn_of(&m);
        assert_eq!(drawn.len(), 5, "{m}");
        for (id, _, p) in &drawn {
            // The log's last position of this vehicle at or before that time, in the log's
            // order: what the replay shows by its definition (docs/view.md).
            let shown_us = (shown_t * 1e6).round() as u64;
            let before = |r: &&Reported| r.id == *id && r.at_us.saturating_sub(log_t0_us) <= shown_us;
            let expected = reported
                .iter()
                .rev()
                .find(before)
                .unwrap_or_else(|| panic!("vehicle {id} has no position before {shown_t} s"));
            let around: Vec<_> = reported
                .iter()
                .filter(|r| r.id == *id && r.at_us.abs_diff(log_t0_us + shown_us) < 40_000)
                .map(|r| (r.at_us as i64 - (log_t0_us + shown_us) as i64, r.ms, r.p))
                .collect();
            assert!(
                distance(p, &expected.p) < 0.01,
                "vehicle {id} at {shown_t} s drawn at {p:?}, logged {expected:?}; the records around it \
                 (µs from then, time_boot_ms, position): {around:?}"
            );
        }
        at_slider.push(drawn);
        if t > 10.0 {
            browser.screenshot(&dir.join("view-replay.png"));
        }
    }
    assert!(
        at_slider[0].iter().zip(&at_slider[1]).any(|(a, b)| distance(&a.2, &b.2) > 0.5),
        "moving the slider did not move the vehicles"
    );
    sigint(view.0.id());
    let status = wait_for(&mut view.0, Duration::from_secs(10));
    assert_eq!(status.and_then(|s| s.code()), Some(0), "view of a whole .tlog: {status:?}");
    eprintln!("screenshots: {}", dir.display());
}

/// A WebSocket to the view on `port`, opened (the 101 read) and then left unread.
fn open_websocket(port: u16) -> std::net::TcpStream {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap_or_else(|e| panic!("connect: {e}"));
    let request = format!(
        "GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    );
    s.write_all(request.as_bytes()).unwrap_or_else(|e| panic!("send: {e}"));
    let mut head = Vec::new();
    let mut byte = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") && head.len() < 4096 {
        match s.read(&mut byte) {
            Ok(1) => head.push(byte[0]),
            _ => break,
        }
    }
    let head = String::from_utf8_lossy(&head);
    assert!(head.starts_with("HTTP/1.1 101"), "no WebSocket upgrade: {head}");
    s
}

/// A small .tlog made here: vehicle 1 moving north for 2 s, 20 positions a second.
fn small_tlog() -> Vec<u8> {
    let mut w = quadform::record::tlog::TlogWriter::new(Vec::new());
    for k in 0..40u32 {
        let m = MavMessage::LOCAL_POSITION_NED(mavlink::dialects::common::LOCAL_POSITION_NED_DATA {
            time_boot_ms: k * 50,
            x: k as f32 * 0.05,
            z: -2.0,
            ..Default::default()
        });
        let mut bytes = Vec::new();
        quadform_sim::link::codec::encode(
            mavlink::MavHeader { system_id: 1, component_id: 1, sequence: k as u8 },
            &m,
            &mut bytes,
        );
        let _ = w.record_frame(1_700_000_000_000_000 + u64::from(k) * 50_000, &bytes);
    }
    w.into_inner().unwrap_or_default()
}

fn run_view(path: &Path) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["view", "--addr", "127.0.0.1:0"])
        .arg(path)
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("cannot run quadform view: {e}"));
    (out.status.code(), String::from_utf8_lossy(&out.stderr).to_string())
}

#[test]
fn bad_input_to_view_is_named_and_exits_2() {
    let dir = dir_for("bad-input");
    // fly --view with something that is not an address, or one already taken: refused before
    // anything flies.
    let mission = common::repo().join("mission/demo.toml");
    let taken = std::net::TcpListener::bind(("127.0.0.1", 0)).unwrap_or_else(|e| panic!("bind: {e}"));
    let taken = taken.local_addr().map(|a| a.to_string()).unwrap_or_default();
    // The same for sim --view (the view is bound before any vehicle's port).
    let fly: Vec<String> = vec!["fly".into(), mission.display().to_string()];
    let sim: Vec<String> = vec!["sim".into(), "--vehicles".into(), "2".into()];
    for (addr, says) in [("nowhere", "not an address"), (taken.as_str(), "cannot serve the view on")] {
        for command in [&fly, &sim] {
            let out = Command::new(env!("CARGO_BIN_EXE_quadform"))
                .args(command)
                .args(["--view", addr])
                .stdin(Stdio::null())
                .output()
                .unwrap_or_else(|e| panic!("cannot run quadform {command:?}: {e}"));
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{command:?} --view {addr}: {err}");
            assert!(err.contains(says), "{command:?} --view {addr}: {err}");
        }
    }
    // A folder without trajectory.csv.
    let empty = dir.join("empty");
    let _ = std::fs::create_dir_all(&empty);
    let (code, err) = run_view(&empty);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("without a readable trajectory.csv"), "{err}");
    // A file that is neither.
    let text = dir.join("notes.txt");
    let _ = std::fs::write(&text, "these are notes, not a flight log\n");
    let (code, err) = run_view(&text);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("is not a .tlog") && err.contains("nor an output folder"), "{err}");
    // A file that is not there.
    let (code, err) = run_view(&dir.join("missing.tlog"));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("cannot read"), "{err}");
    // A truncated .tlog: said at once, replayed up to where it ends, exit 2 when stopped.
    let log = small_tlog();
    let cut = dir.join("cut.tlog");
    let _ = std::fs::write(&cut, &log[..log.len() - 9]);
    let args: Vec<String> = vec!["view".into(), cut.display().to_string(), "--addr".into(), "127.0.0.1:0".into()];
    let (mut view, url) = start_serving(&args, &dir.join("cut.stderr"));
    let port: u16 = url.trim_end_matches('/').rsplit(':').next().and_then(|p| p.parse().ok()).unwrap_or(0);
    let (status, body) = http(port, "GET", "/replay.json", None);
    assert_eq!(status, 200);
    let replay: Value = serde_json::from_str(&body).unwrap_or(Value::Null);
    let frames = replay["frames"].as_array().map_or(0, Vec::len);
    let last_x = replay["frames"][frames.saturating_sub(1)]["vehicles"][0]["position_m"][0].as_f64();
    // 39 of the 40 records: 1.9 s at 20 Hz, the last position 38 × 5 cm north.
    assert_eq!(frames, 39, "{body}");
    assert!(last_x.is_some_and(|x| (x - 1.9).abs() < 1e-5), "{last_x:?}");
    assert!(replay["warning"].as_str().is_some_and(|w| w.contains("truncated")), "{body}");
    // The page and the script are served, and nothing but GET is.
    let (status, page) = http(port, "GET", "/", None);
    assert!(status == 200 && page.contains("/view.js"), "{status}");
    let (status, _) = http(port, "POST", "/replay.json", Some(&serde_json::json!({})));
    assert_eq!(status, 405, "a POST is refused");
    sigint(view.0.id());
    let status = wait_for(&mut view.0, Duration::from_secs(10));
    let err = std::fs::read_to_string(dir.join("cut.stderr")).unwrap_or_default();
    assert_eq!(status.and_then(|s| s.code()), Some(2), "{err}");
    assert!(err.contains("truncated") && err.contains("replaying the 1.9 s up to there"), "{err}");
}

/// LOCAL_POSITION_NED of each vehicle, by (system id, time_boot_ms), as a ground station hears
/// them on `socket` until `stop` is set.
fn listen_positions(
    socket: std::net::UdpSocket,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<BTreeMap<(u32, u32), [f64; 3]>> {
    std::thread::spawn(move || {
        let _ = socket.set_read_timeout(Some(Duration::from_millis(100)));
        let mut out = BTreeMap::new();
        let mut buf = vec![0u8; 65536];
        let mut frames = Vec::new();
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            let Ok((len, _)) = socket.recv_from(&mut buf) else { continue };
            frames.clear();
            quadform_sim::link::codec::decode_datagram(&buf[..len], &mut frames);
            for f in frames.drain(..) {
                let Inbound::Message { header, message, .. } = f else { continue };
                if let MavMessage::LOCAL_POSITION_NED(p) = *message {
                    out.insert((header.system_id, p.time_boot_ms), [f64::from(p.x), f64::from(p.y), f64::from(p.z)]);
                }
            }
        }
        out
    })
}

/// Where vehicle `id`'s telemetry puts it at `ms`: the sample at `ms`, or the straight line
/// between the samples either side (they come every few tens of ms; None outside them).
fn reported_at(reported: &BTreeMap<(u32, u32), [f64; 3]>, id: u32, ms: u32) -> Option<[f64; 3]> {
    let (&(_, t0), p0) = reported.range(..=(id, ms)).next_back().filter(|((i, _), _)| *i == id)?;
    if t0 == ms {
        return Some(*p0);
    }
    let (&(_, t1), p1) = reported.range((id, ms)..).next().filter(|((i, _), _)| *i == id)?;
    let f = f64::from(ms - t0) / f64::from(t1 - t0);
    Some([0, 1, 2].map(|k| p0[k] + f * (p1[k] - p0[k])))
}

#[test]
fn the_sim_view_shows_the_simulators_own_vehicles_where_their_telemetry_puts_them() {
    use mavlink::dialects::common::{MavCmd, COMMAND_LONG_DATA};
    let dir = dir_for("sim");
    let (plan, gcs) = common::free_plan_keeping_gcs(3);
    let (view_port, driver_port) = (plan.offboard_bind_base + 190, plan.offboard_bind_base + 191);
    let mut args: Vec<String> = vec!["sim".into(), "--vehicles".into(), "3".into(), "--duration-s".into(), "60".into()];
    args.extend(["--view".into(), view_port.to_string()]);
    args.extend(port_args(&plan));
    let browser = Browser::start(driver_port);
    let commands = gcs.try_clone().unwrap_or_else(|e| panic!("clone: {e}"));
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let listener = listen_positions(gcs, stop.clone());
    let (mut sim, url) = start_serving(&args, &dir.join("sim.stderr"));
    assert_eq!(url, format!("http://127.0.0.1:{view_port}/"), "a bare port is on loopback");
    let stalled = open_websocket(view_port);
    browser.goto(&url);
    let command_to = |target_system: u8, command: MavCmd, param1: f32, param2: f32, param7: f32| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system,
            target_component: 1,
            command,
            param1,
            param2,
            param7,
            ..Default::default()
        })
    };
    // LOCAL_POSITION_NED (32) at 50 Hz on the ground-station link, as a ground station asks.
    for i in 0..3 {
        let fast = command_to(i as u8 + 1, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 32.0, 20_000.0, 0.0);
        send_as_gcs(&commands, plan.vehicle(i).gcs_bind, &fast);
    }
    let command = |command: MavCmd, param1: f32, param7: f32| command_to(1, command, param1, 0.0, param7);
    let vehicle_1 = plan.vehicle(0).gcs_bind;
    let started = Instant::now();
    let mut samples: Vec<Value> = Vec::new();
    // 8 s of the page at 4 samples a second (longer on a loaded machine, where an eval is slow).
    while samples.len() < 32 && started.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(250));
        let m = browser.eval(MODEL);
        assert!(m["error"].is_null(), "the page failed: {m}");
        if m["frames"].as_u64().unwrap_or(0) == 0 {
            continue;
        }
        if samples.is_empty() {
            send_as_gcs(&commands, vehicle_1, &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
            send_as_gcs(&commands, vehicle_1, &command(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, f32::NAN));
        }
        samples.push(m);
    }
    let table: String =
        browser.eval("return document.getElementById('vehicles').innerText;").as_str().unwrap_or("").into();
    browser.screenshot(&dir.join("view-sim.png"));
    drop(stalled);
    sigint(sim.0.id());
    let status = wait_for(&mut sim.0, Duration::from_secs(10));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let reported = listener.join().unwrap_or_default();
    let stderr = std::fs::read_to_string(dir.join("sim.stderr")).unwrap_or_default();
    assert_eq!(status.and_then(|s| s.code()), Some(0), "quadform sim --view failed: {stderr}");
    assert_eq!(samples.len(), 32, "only {} samples of the page in 30 s", samples.len());
    assert_eq!(samples[0]["vehicles"], 3, "{}", samples[0]);
    assert_eq!(samples[0]["mode"], "live", "{}", samples[0]);
    // Every drawn position is where the vehicle's own LOCAL_POSITION_NED put it at that time.
    let (mut checked, mut worst) = (0, 0.0_f64);
    for s in &samples {
        let drawn = drawn_of(s);
        assert_eq!(drawn.len(), 3, "not 3 vehicles drawn: {s}");
        for (id, ms, p) in drawn {
            let ms = ms.unwrap_or_else(|| panic!("vehicle {id} drawn without a time: {s}"));
            let Some(q) = reported_at(&reported, id, ms) else { continue };
            worst = worst.max(distance(&p, &q));
            checked += 1;
        }
    }
    eprintln!("{} samples, {checked} drawn positions against the telemetry: worst {worst:.2e} m", samples.len());
    assert!(checked >= 3 * 15, "only {checked} drawn positions checked");
    assert!(worst < 0.01, "a drawn position is {worst} m from its telemetry");
    // Vehicle 1 took off (NED z up is negative); the others stayed on the ground, 2 m apart.
    let last = drawn_of(&samples[samples.len() - 1]);
    let z_of = |id: u32| last.iter().find(|d| d.0 == id).map_or(f64::NAN, |d| d.2[2]);
    assert!(z_of(1) < -1.0, "vehicle 1 did not climb: {last:?}");
    assert!(z_of(2).abs() < 0.05 && z_of(3).abs() < 0.05, "{last:?}");
    // Its autopilot's mode and arming, as the simulator has them, in the table.
    let row = |id: &str| table.lines().find(|l| l.trim_start_matches(['●', ' ']).starts_with(id)).unwrap_or("");
    assert!(row("1").contains("Hold armed"), "vehicle 1's row: {:?} in {table:?}", row("1"));
    assert!(row("2").contains("Position disarmed"), "vehicle 2's row: {:?} in {table:?}", row("2"));
    let rate = {
        let (a, b) = (&samples[0], &samples[samples.len() - 1]);
        let span_s = b["t_s"].as_f64().unwrap_or(0.0) - a["t_s"].as_f64().unwrap_or(0.0);
        (b["frames"].as_f64().unwrap_or(0.0) - a["frames"].as_f64().unwrap_or(0.0)) / span_s
    };
    eprintln!("the page got {rate:.1} frames/s; table:\n{table}");
    assert!((20.0..=26.0).contains(&rate), "the page got {rate:.1} frames/s");
}
