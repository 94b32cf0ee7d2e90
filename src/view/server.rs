//! The view's web server: the page, the scene, and the frames — live over a WebSocket, or a
//! whole replay as one JSON document.
//!
//! A thin shell on axum (hyper underneath, HTTP/1 and WebSocket only; docs/view.md says why).
//! It runs on a thread and a single-threaded tokio runtime of its own, so that however many
//! browsers watch, and however slowly, none of its work is scheduled on the commander's
//! runtime. The commander hands frames over through a [`Tap`]: `tokio::sync::watch`, which
//! keeps only the newest, so publishing never waits and a slow browser misses stale frames
//! instead of queueing them. One task turns each frame into JSON once; every browser's task
//! sends the newest text it finds.
//!
//! Read-only by construction: every route is a GET of something the server was given; what a
//! browser sends on the WebSocket is read and dropped. Nothing here holds a link to a vehicle.

use std::net::SocketAddr;
use std::sync::Arc;

use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use tokio::sync::watch;

use super::model::{Frame, Replay, Scene};

const INDEX_HTML: &str = include_str!("assets/index.html");
const VIEW_JS: &str = include_str!("assets/view.js");

/// The default address of `--view`: loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8090";

/// Where the commander publishes its frames (cheap: a frame is swapped in, never queued).
#[derive(Clone, Debug)]
pub struct Tap {
    tx: Arc<watch::Sender<Option<Arc<Frame>>>>,
}

impl Tap {
    /// Replace the frame the browsers are sent next.
    pub fn publish(&self, frame: Frame) {
        self.tx.send_replace(Some(Arc::new(frame)));
    }
}

/// What the server serves.
enum Source {
    Live { scene: String, frames: watch::Receiver<Option<Utf8Bytes>> },
    Replay { scene: String, replay: String },
}

/// A running server; dropping it leaves the thread to end with the process.
pub struct Server {
    /// The address it is bound to (the port resolved when 0 was asked for).
    pub addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    done: Option<std::sync::mpsc::Receiver<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// How long [`Server::stop`] waits for open connections, s.
pub const STOP_WAIT_S: f64 = 1.0;

impl Server {
    /// Stop serving: new connections are refused at once; open ones get up to
    /// [`STOP_WAIT_S`] to finish, then the thread is left to end with the process (a browser
    /// that never reads must not hold up a commander that has landed).
    pub fn stop(mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(done) = self.done.take() {
            if done.recv_timeout(std::time::Duration::from_secs_f64(STOP_WAIT_S)).is_ok() {
                if let Some(t) = self.thread.take() {
                    let _ = t.join();
                }
            }
        }
    }

    /// The page's URL.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }
}

/// Parse `--view`'s ADDR:PORT (or a bare PORT, on loopback). Err: a message for the user.
pub fn parse_addr(text: &str) -> Result<SocketAddr, String> {
    if let Ok(port) = text.parse::<u16>() {
        return Ok(SocketAddr::from(([127, 0, 0, 1], port)));
    }
    text.parse::<SocketAddr>().map_err(|_| {
        format!("--view {text}: not an address to serve the view on; give ADDR:PORT (e.g. {DEFAULT_ADDR}) or a PORT")
    })
}

/// The warning to print for `addr`, if it is not loopback.
pub fn exposure_warning(addr: &SocketAddr) -> Option<String> {
    (!addr.ip().is_loopback()).then(|| {
        format!(
            "warning: the view is served on {addr}, not only on this machine: anyone who can reach it sees the \
             flight (it is read-only; nothing it serves can command a vehicle)"
        )
    })
}

/// Serve the live view of a flight of `scene` on `addr`: the [`Tap`] to publish frames to, and
/// the server.
pub fn serve_live(addr: SocketAddr, scene: &Scene) -> Result<(Tap, Server), String> {
    let (tx, mut frames) = watch::channel::<Option<Arc<Frame>>>(None);
    let (text_tx, text_rx) = watch::channel::<Option<Utf8Bytes>>(None);
    let scene = serde_json::to_string(scene).map_err(|e| e.to_string())?;
    let server = spawn(addr, Source::Live { scene, frames: text_rx }, |runtime| {
        // Each frame is turned into JSON once, here, off the commander's thread.
        runtime.spawn(async move {
            while frames.changed().await.is_ok() {
                let frame = frames.borrow_and_update().clone();
                let Some(frame) = frame else { continue };
                match serde_json::to_string(&*frame) {
                    Ok(text) => {
                        text_tx.send_replace(Some(Utf8Bytes::from(text)));
                    }
                    Err(e) => tracing::warn!("view: cannot encode a frame: {e}"),
                }
            }
        });
    })?;
    Ok((Tap { tx: Arc::new(tx) }, server))
}

/// Serve `replay` on `addr`.
pub fn serve_replay(addr: SocketAddr, replay: &Replay) -> Result<Server, String> {
    let scene = serde_json::to_string(&replay.scene).map_err(|e| e.to_string())?;
    let replay = serde_json::to_string(replay).map_err(|e| e.to_string())?;
    spawn(addr, Source::Replay { scene, replay }, |_| {})
}

fn spawn(
    addr: SocketAddr,
    source: Source,
    start: impl FnOnce(&tokio::runtime::Runtime) + Send + 'static,
) -> Result<Server, String> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .map_err(|e| format!("cannot start the view's runtime: {e}"))?;
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind(addr))
        .map_err(|e| format!("cannot serve the view on {addr}: {e}"))?;
    let bound = listener.local_addr().map_err(|e| format!("the view's socket: {e}"))?;
    let app = Router::new()
        .route("/", get(index))
        .route("/view.js", get(script))
        .route("/scene.json", get(scene))
        .route("/replay.json", get(replay))
        .route("/ws", get(live))
        .with_state(Arc::new(source));
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let thread = std::thread::Builder::new()
        .name("quadform-view".into())
        .spawn(move || {
            start(&runtime);
            let served = runtime.block_on(async move {
                axum::serve(listener, app)
                    .with_graceful_shutdown(async move {
                        let _ = stop_rx.await;
                    })
                    .await
            });
            if let Err(e) = served {
                tracing::warn!("the view's server stopped: {e}");
            }
            let _ = done_tx.send(());
        })
        .map_err(|e| format!("cannot start the view's thread: {e}"))?;
    Ok(Server { addr: bound, stop: Some(stop_tx), done: Some(done_rx), thread: Some(thread) })
}

fn typed(kind: &'static str, body: String) -> Response {
    ([(header::CONTENT_TYPE, kind), (header::CACHE_CONTROL, "no-store")], body).into_response()
}

async fn index() -> Response {
    typed("text/html; charset=utf-8", INDEX_HTML.to_string())
}

async fn script() -> Response {
    typed("text/javascript; charset=utf-8", VIEW_JS.to_string())
}

async fn scene(State(source): State<Arc<Source>>) -> Response {
    match &*source {
        Source::Live { scene, .. } | Source::Replay { scene, .. } => typed("application/json", scene.clone()),
    }
}

async fn replay(State(source): State<Arc<Source>>) -> Response {
    match &*source {
        Source::Replay { replay, .. } => typed("application/json", replay.clone()),
        Source::Live { .. } => (axum::http::StatusCode::NOT_FOUND, "live view: frames are on /ws").into_response(),
    }
}

async fn live(ws: WebSocketUpgrade, State(source): State<Arc<Source>>) -> Response {
    match &*source {
        Source::Live { frames, .. } => {
            let frames = frames.clone();
            ws.on_upgrade(move |socket| push(socket, frames))
        }
        Source::Replay { .. } => (axum::http::StatusCode::NOT_FOUND, "a replay is on /replay.json").into_response(),
    }
}

/// Send one browser the newest frame whenever there is a newer one; what it sends is dropped.
async fn push(mut socket: WebSocket, mut frames: watch::Receiver<Option<Utf8Bytes>>) {
    // The newest frame at once, then each change.
    frames.mark_changed();
    loop {
        tokio::select! {
            changed = frames.changed() => {
                if changed.is_err() {
                    break;
                }
                let text = frames.borrow_and_update().clone();
                if let Some(text) = text {
                    if socket.send(Message::Text(text)).await.is_err() {
                        break;
                    }
                }
            }
            incoming = socket.recv() => match incoming {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                Some(Ok(_)) => {}
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::view::model::VehicleFrame;
    use std::io::{Read, Write};
    use std::time::{Duration, Instant};

    /// A WebSocket client over loopback: the upgrade, then frames read by hand.
    fn websocket(addr: SocketAddr) -> std::net::TcpStream {
        let mut s = std::net::TcpStream::connect(addr).unwrap_or_else(|e| panic!("{e}"));
        let _ = s.set_read_timeout(Some(Duration::from_secs(5)));
        let _ = write!(
            s,
            "GET /ws HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
             Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
        );
        let mut head = Vec::new();
        let mut b = [0u8; 1];
        while !head.ends_with(b"\r\n\r\n") {
            assert_eq!(s.read(&mut b).unwrap_or(0), 1, "the upgrade's answer ended");
            head.push(b[0]);
        }
        assert!(head.starts_with(b"HTTP/1.1 101"), "{}", String::from_utf8_lossy(&head));
        s
    }

    /// One text message from the server (unmasked, unfragmented: what axum sends).
    fn message(s: &mut std::net::TcpStream) -> String {
        let mut h = [0u8; 2];
        s.read_exact(&mut h).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(h[0], 0x81, "a final text frame");
        let len = match h[1] & 0x7f {
            126 => {
                let mut l = [0u8; 2];
                s.read_exact(&mut l).unwrap_or_else(|e| panic!("{e}"));
                usize::from(u16::from_be_bytes(l))
            }
            127 => {
                let mut l = [0u8; 8];
                s.read_exact(&mut l).unwrap_or_else(|e| panic!("{e}"));
                u64::from_be_bytes(l) as usize
            }
            n => usize::from(n),
        };
        let mut body = vec![0u8; len];
        s.read_exact(&mut body).unwrap_or_else(|e| panic!("{e}"));
        String::from_utf8(body).unwrap_or_default()
    }

    #[test]
    fn a_stalled_watcher_never_holds_up_the_publisher_or_the_other_watchers() {
        let scene = Scene { mode: "live", vehicle_ids: (1..=255).collect(), ..Scene::default() };
        let (tap, server) = serve_live(SocketAddr::from(([127, 0, 0, 1], 0)), &scene).unwrap_or_else(|e| panic!("{e}"));
        let vehicles: Vec<VehicleFrame> = (1..=255u8)
            .map(|id| VehicleFrame {
                id,
                position_m: Some([1.0, 2.0, -3.0]),
                mode: "OFFBOARD".into(),
                ..Default::default()
            })
            .collect();
        let mut reader = websocket(server.addr);
        let _stalled = websocket(server.addr); // never read
                                               // A swarm's frames (about 40 kB each) as fast as they come: 2000 publishes. None waits.
        let mut slowest = Duration::ZERO;
        for k in 0..2000 {
            let frame = Frame { t_s: f64::from(k), vehicles: vehicles.clone(), ..Frame::default() };
            let start = Instant::now();
            tap.publish(frame);
            slowest = slowest.max(start.elapsed());
        }
        // (A wait for the stalled socket would be forever; 50 ms is a preempted thread on a busy machine.)
        assert!(slowest < Duration::from_millis(50), "a publish took {slowest:?}");
        // The reader is sent the newest frame, having skipped what went stale.
        let mut seen = 0;
        let newest = loop {
            let text = message(&mut reader);
            seen += 1;
            let t =
                serde_json::from_str::<serde_json::Value>(&text).map_or(-1.0, |v| v["t_s"].as_f64().unwrap_or(-1.0));
            if t == 1999.0 || seen > 2000 {
                break t;
            }
        };
        assert_eq!(newest, 1999.0);
        assert!(seen < 2000, "every frame was queued ({seen}): nothing went stale");
        server.stop();
    }

    #[test]
    fn addresses_loopback_by_default_and_a_warning_otherwise() {
        assert_eq!(parse_addr("9000"), Ok(SocketAddr::from(([127, 0, 0, 1], 9000))));
        assert_eq!(parse_addr(DEFAULT_ADDR).map(|a| a.ip().is_loopback()), Ok(true));
        assert!(parse_addr("mission/demo.toml").is_err_and(|e| e.contains("ADDR:PORT")));
        assert!(exposure_warning(&SocketAddr::from(([127, 0, 0, 1], 1))).is_none());
        assert!(exposure_warning(&SocketAddr::from(([0, 0, 0, 0], 1))).is_some_and(|w| w.contains("read-only")));
    }
}
