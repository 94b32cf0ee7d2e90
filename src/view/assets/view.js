// quadform's view: draws the frames the server sends (live, over /ws) or a whole replay
// (/replay.json), on a 2-D canvas with a small hand-written 3-D projection (orbit, zoom,
// top-down). It only reads: nothing here sends anything to the server but GETs, and the
// server has nothing that could reach a vehicle.
//
// World NED (metres) is drawn with north up the screen in the top-down view, east to the
// right, and altitude (−down) up from the ground grid. window.quadformView holds what is shown
// (the newest frame and, per vehicle, the position it was drawn at), for tests and curious users.
"use strict";

const view = {
  mode: null,
  scene: null,
  frame: null,
  t_s: null,
  frames_received: 0,
  connected: false,
  events: new Map(),
  phases: [],
  vehicles: [],
  replay: null,
  error: null,
};
window.quadformView = view;

const colours = ["#4fb3ff", "#ffb347", "#7ee787", "#ff7eb6", "#c9a0ff", "#ffd866", "#5ee0d8", "#ff8f6b"];
const colour = (i) => colours[i % colours.length];
const TRAIL_S = 12;
const TRAIL_STEP_S = 0.1;
const trails = new Map(); // id → [[t, n, e, d]]

// ---- camera -------------------------------------------------------------------------------
const cam = { az: -0.6, el: 0.55, ppm: 40, target: [0, 0, -2], fitted: false };
const canvas = document.getElementById("canvas");
const ctx = canvas.getContext("2d");
let canvasRect = null;

function project(ned) {
  // To east, north, up relative to the target; turn about up by az; tilt by el.
  const x = ned[1] - cam.target[1], y = ned[0] - cam.target[0], z = -(ned[2] - cam.target[2]);
  const ca = Math.cos(cam.az), sa = Math.sin(cam.az), ce = Math.cos(cam.el), se = Math.sin(cam.el);
  const x1 = x * ca - y * sa, y1 = x * sa + y * ca;
  const up = y1 * se + z * ce, depth = y1 * ce - z * se;
  const dist = 60; // m: a gentle perspective
  const f = dist / Math.max(dist + depth, 1);
  const w = canvas.width, h = canvas.height;
  return [w / 2 + cam.ppm * f * x1, h / 2 - cam.ppm * f * up, f];
}

function fit() {
  const ps = [];
  for (const v of view.vehicles) if (v.position_m) ps.push(v.position_m);
  // A replay is framed on the whole flight (every tenth frame is enough).
  if (view.replay) {
    view.replay.frames.forEach((f, k) => {
      if (k % 10 === 0) for (const v of f.vehicles) if (v.position_m) ps.push(v.position_m);
    });
  }
  if (view.frame) for (const v of view.frame.vehicles) if (v.slot_m) ps.push(v.slot_m);
  if (!ps.length) return;
  const lo = [0, 1, 2].map((k) => Math.min(...ps.map((p) => p[k])));
  const hi = [0, 1, 2].map((k) => Math.max(...ps.map((p) => p[k])));
  cam.target = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, Math.min((lo[2] + hi[2]) / 2, -1)];
  const span = Math.max(hi[0] - lo[0], hi[1] - lo[1], 4) + 4;
  cam.ppm = Math.min(canvas.width, canvas.height) / span;
  cam.fitted = true;
}

// ---- drawing ------------------------------------------------------------------------------
function line(a, b, style, width, dash) {
  const p = project(a), q = project(b);
  ctx.strokeStyle = style;
  ctx.lineWidth = width || 1;
  ctx.setLineDash(dash || []);
  ctx.beginPath();
  ctx.moveTo(p[0], p[1]);
  ctx.lineTo(q[0], q[1]);
  ctx.stroke();
  ctx.setLineDash([]);
}

function label(ned, text, style, dx, dy) {
  const p = project(ned);
  ctx.fillStyle = style;
  ctx.fillText(text, p[0] + (dx || 0), p[1] + (dy || 0));
}

// Many segments of one style as one path: one stroke, whatever their number (a swarm's links,
// stalks and trails would otherwise be thousands of strokes a frame).
function segments(pairs, style, width) {
  if (!pairs.length) return;
  ctx.strokeStyle = style;
  ctx.lineWidth = width || 1;
  ctx.beginPath();
  for (const [a, b] of pairs) {
    const p = project(a), q = project(b);
    ctx.moveTo(p[0], p[1]);
    ctx.lineTo(q[0], q[1]);
  }
  ctx.stroke();
}

// Above this many vehicles only the closest pair's and the lost ones' ids are written.
const LABEL_ALL_UP_TO = 40;
// More vehicles than this: the table lists the worst only.
const TABLE_ROWS = 24;

function draw() {
  const t0 = performance.now();
  const dpr = window.devicePixelRatio || 1;
  // The canvas's size is read again only on a resize: reading it forces the page's layout,
  // which with a swarm's table costs more than the drawing.
  if (!canvasRect) canvasRect = canvas.getBoundingClientRect();
  const rect = canvasRect;
  const w = Math.max(1, Math.round(rect.width * dpr)), h = Math.max(1, Math.round(rect.height * dpr));
  if (canvas.width !== w || canvas.height !== h) {
    canvas.width = w;
    canvas.height = h;
  }
  if (!cam.fitted) fit();
  ctx.fillStyle = "#10151c";
  ctx.fillRect(0, 0, w, h);
  ctx.font = `${12 * dpr}px system-ui, sans-serif`;
  // The ground grid (D = 0), 1 m squares around the target; north and east axes.
  const n0 = Math.round(cam.target[0]), e0 = Math.round(cam.target[1]), r = 12;
  const grid = [];
  for (let k = -r; k <= r; k++) {
    grid.push([[n0 + k, e0 - r, 0], [n0 + k, e0 + r, 0]]);
    grid.push([[n0 - r, e0 + k, 0], [n0 + r, e0 + k, 0]]);
  }
  segments(grid, "#1f2a36");
  line([0, 0, 0], [2, 0, 0], "#ff5d5d", 2);
  line([0, 0, 0], [0, 2, 0], "#7ee787", 2);
  line([0, 0, 0], [0, 0, -2], "#8899aa", 1);
  label([2.2, 0, 0], "N", "#ff5d5d");
  label([0, 2.2, 0], "E", "#7ee787");
  label([0, 0, -2.2], "up (−D)", "#8899aa");
  const frame = view.frame;
  if (!frame) {
    view.drawn = [];
    return;
  }
  const byIndex = frame.vehicles;
  // Topology links between vehicles that have a position.
  const links = [];
  for (const [a, b] of view.scene.links || []) {
    const pa = byIndex[a] && byIndex[a].position_m, pb = byIndex[b] && byIndex[b].position_m;
    if (pa && pb) links.push([pa, pb]);
  }
  segments(links, "#2e4a66");
  // Trails, slots and the way to them, one path per colour.
  for (let c = 0; c < colours.length; c++) {
    ctx.strokeStyle = colours[c] + "99";
    ctx.lineWidth = (byIndex.length > LABEL_ALL_UP_TO ? 1 : 1.5) * dpr;
    ctx.beginPath();
    const boxes = [];
    for (let i = c; i < byIndex.length; i += colours.length) {
      const v = byIndex[i];
      (trails.get(v.id) || []).forEach((p, k) => {
        const s = project([p[1], p[2], p[3]]);
        if (k === 0) ctx.moveTo(s[0], s[1]);
        else ctx.lineTo(s[0], s[1]);
      });
      if (v.slot_m) boxes.push(project(v.slot_m));
    }
    ctx.stroke();
    const a = 5 * dpr;
    ctx.strokeStyle = colours[c];
    ctx.lineWidth = 1.2 * dpr;
    ctx.beginPath();
    for (const s of boxes) ctx.rect(s[0] - a, s[1] - a, 2 * a, 2 * a);
    ctx.stroke();
  }
  const toSlot = byIndex.filter((v) => v.slot_m && v.position_m).map((v) => [v.position_m, v.slot_m]);
  ctx.setLineDash([2, 3]);
  segments(toSlot, "#ffffff44");
  ctx.setLineDash([]);
  // The formation centre.
  if (frame.centre_m) {
    const c = project(frame.centre_m), a = 6 * dpr;
    line(frame.centre_m, [frame.centre_m[0], frame.centre_m[1], 0], "#ffffff22");
    ctx.strokeStyle = "#ffffff";
    ctx.lineWidth = 1.5 * dpr;
    ctx.beginPath();
    ctx.moveTo(c[0] - a, c[1] - a);
    ctx.lineTo(c[0] + a, c[1] + a);
    ctx.moveTo(c[0] + a, c[1] - a);
    ctx.lineTo(c[0] - a, c[1] + a);
    ctx.stroke();
  }
  // The closest pair now.
  const cl = closestNow(byIndex);
  if (cl) {
    line(cl.a, cl.b, "#ffb347", 1.5, [5, 4]);
    label([(cl.a[0] + cl.b[0]) / 2, (cl.a[1] + cl.b[1]) / 2, (cl.a[2] + cl.b[2]) / 2], `${cl.d.toFixed(2)} m`, "#ffb347", 4, -4);
  }
  // Vehicles, far ones first; a stalk to the ground shows the altitude.
  const order = byIndex.map((v, i) => [v, i, v.position_m && project(v.position_m)]).filter((o) => o[2]);
  order.sort((p, q) => p[2][2] - q[2][2]);
  segments(order.map(([v]) => [v.position_m, [v.position_m[0], v.position_m[1], 0]]), "#ffffff18");
  const drawn = [];
  const labelAll = order.length <= LABEL_ALL_UP_TO;
  const disc = (s) => {
    const rad = 6 * dpr * Math.max(0.6, s[2]);
    ctx.moveTo(s[0] + rad, s[1]);
    ctx.arc(s[0], s[1], rad, 0, 2 * Math.PI);
  };
  ctx.lineWidth = 1.5 * dpr;
  if (labelAll) {
    // Few: one at a time, far ones first, so that near ones cover them.
    for (const [v, i, s] of order) {
      ctx.beginPath();
      disc(s);
      ctx.fillStyle = v.present ? colour(i) : "#10151c";
      ctx.strokeStyle = v.present ? "#ffffff" : "#ff5d5d";
      ctx.fill();
      ctx.stroke();
    }
  } else {
    // A swarm: one path per colour (and one for the lost), a fill and a stroke each.
    for (let c = 0; c < colours.length; c++) {
      ctx.beginPath();
      for (const [v, i, s] of order) if (v.present && i % colours.length === c) disc(s);
      ctx.fillStyle = colours[c];
      ctx.fill();
    }
    ctx.beginPath();
    for (const [v, , s] of order) if (!v.present) disc(s);
    ctx.strokeStyle = "#ff5d5d";
    ctx.stroke();
  }
  for (const [v, , s] of order) {
    if (labelAll || !v.present || (cl && cl.ids.includes(v.id))) {
      ctx.fillStyle = "#d8e0ea";
      ctx.fillText(String(v.id), s[0] + 8 * dpr, s[1] - 8 * dpr);
    }
    drawn.push({ id: v.id, drawn_m: v.position_m.slice(), screen_px: [s[0] / dpr, s[1] / dpr], telemetry_ms: v.telemetry_ms, present: v.present });
  }
  view.drawn = drawn;
  view.draw_ms = performance.now() - t0;
}

function closestNow(vs) {
  let best = null;
  for (let i = 0; i < vs.length; i++) {
    for (let j = i + 1; j < vs.length; j++) {
      const a = vs[i].position_m, b = vs[j].position_m;
      if (!a || !b) continue;
      const d = Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
      if (!best || d < best.d) best = { a, b, d, ids: [vs[i].id, vs[j].id] };
    }
  }
  return best;
}

// ---- the panel ----------------------------------------------------------------------------
const fmt = (x, k, unit) => (x === null || x === undefined ? "–" : `${x.toFixed(k)}${unit}`);

function bar(value, limit) {
  if (value === null || value === undefined) return "–";
  const frac = limit ? Math.min(1, Math.max(0, value / limit)) : 0;
  const hot = frac > 0.85 ? " hot" : "";
  return `<span class="bar${hot}"><i style="width:${(frac * 100).toFixed(0)}%"></i></span>`;
}

function panel() {
  const frame = view.frame;
  if (!frame) return;
  const sc = view.scene;
  // A swarm's table lists only the TABLE_ROWS worst (out of the formation first, then by link
  // age and error), as the terminal's status does; the 3-D view shows every vehicle.
  let listed = frame.vehicles.map((v, i) => [v, i]);
  if (listed.length > TABLE_ROWS) {
    const badness = (v) => (v.present ? 0 : 1e6) + (v.link_age_s || 0) * 100 + (v.error_m || 0);
    listed.sort((a, b) => badness(b[0]) - badness(a[0]));
    listed = listed.slice(0, TABLE_ROWS);
  }
  const rows = listed.map(([v, i]) => {
    const thrust = v.thrust_n === null || v.thrust_n === undefined ? "–" : `${bar(v.thrust_n, sc.thrust_max_n)} ${v.thrust_n.toFixed(1)} N`;
    const tilt = v.tilt_deg === null || v.tilt_deg === undefined ? "–" : `${bar(v.tilt_deg, sc.tilt_max_deg)} ${v.tilt_deg.toFixed(0)}°`;
    const gone = v.present ? "" : ' class="gone" title="out of the formation"';
    return `<tr${gone}><td style="color:${colour(i)}">● ${v.id}</td><td>${v.mode} ${v.armed ? "armed" : "disarmed"}</td>` +
      `<td>${v.link_age_s === null || v.link_age_s === undefined ? "never" : Math.max(0, v.link_age_s * 1000).toFixed(0) + " ms"}</td>` +
      `<td>${fmt(v.error_m === null || v.error_m === undefined ? null : v.error_m * 100, 1, " cm")}</td><td>${thrust}</td><td>${tilt}</td></tr>`;
  });
  if (frame.vehicles.length > TABLE_ROWS) {
    const armed = frame.vehicles.filter((v) => v.armed).length, out = frame.vehicles.filter((v) => !v.present).length;
    rows.push(`<tr><td colspan="6" class="dim">the ${TABLE_ROWS} worst of ${frame.vehicles.length} vehicles; ${armed} armed, ${out} out of the formation</td></tr>`);
  }
  document.querySelector("#vehicles tbody").innerHTML = rows.join("");
  const cl = frame.closest;
  const now = closestNow(frame.vehicles);
  const lims = [];
  if (sc.thrust_max_n) lims.push(`thrust ≤ ${sc.thrust_max_n.toFixed(1)} N`);
  if (sc.tilt_max_deg) lims.push(`tilt ≤ ${sc.tilt_max_deg.toFixed(0)}°`);
  if (sc.min_separation_m) lims.push(`separation ≥ ${sc.min_separation_m.toFixed(2)} m`);
  document.getElementById("formation").innerHTML =
    `stage <b id="stagename">${frame.stage}</b>` +
    (frame.mission_t_s !== null && frame.mission_t_s !== undefined ? ` · mission time ${frame.mission_t_s.toFixed(1)} s` : "") +
    `<br>formation error ${fmt(frame.formation_error_m === null || frame.formation_error_m === undefined ? null : frame.formation_error_m * 100, 1, " cm")}` +
    `<br>closest now ${now ? `${now.ids[0]}–${now.ids[1]} ${now.d.toFixed(2)} m` : "–"}` +
    ` · so far (${frame.stage === "sim" ? "the view's frames" : "the commander's samples"}) ${cl ? `${cl.ids[0]}–${cl.ids[1]} ${cl.distance_m.toFixed(2)} m at ${cl.t_s.toFixed(1)} s` : "–"}` +
    (lims.length ? `<br><span class="dim">limits: ${lims.join(", ")}</span>` : "");
  const shown = [...view.events.values()].filter((e) => view.mode === "live" || e.t_s <= view.t_s + 1e-9);
  shown.sort((a, b) => b.seq - a.seq);
  document.getElementById("events").innerHTML = shown
    .map((e) => `<div><span class="t">${e.t_s.toFixed(1)} s</span>${e.vehicle ? `vehicle ${e.vehicle}: ` : ""}${escapeHtml(e.text)}</div>`)
    .join("") || '<span class="dim">none yet</span>';
  view.events_shown = shown.map((e) => `${e.vehicle ? `vehicle ${e.vehicle}: ` : ""}${e.text}`);
  phaseBar();
  const clock = view.mode === "live"
    ? `t ${frame.t_s.toFixed(1)} s` + (frame.mission_t_s !== null && frame.mission_t_s !== undefined ? ` · mission ${frame.mission_t_s.toFixed(1)} / ${sc.duration_s.toFixed(1)} s` : "")
    : `t ${frame.t_s.toFixed(2)} / ${sc.duration_s.toFixed(1)} s`;
  document.getElementById("clock").textContent = clock;
}

function escapeHtml(s) {
  return s.replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
}

const phaseColours = { preflight: "#3a4656", parameters: "#3f4d5f", stream: "#44546a", offboard: "#4a5d76", arm: "#6b5a3a", takeoff: "#2f6b4a", formation: "#285a86", land: "#6b3a4a" };

function phaseBar() {
  const ph = view.phases;
  const el = document.getElementById("phasebar");
  if (!ph.length) {
    el.innerHTML = '<span class="dim" style="left:4px">no phases in this source</span>';
    view.phase_names = [];
    return;
  }
  const t0 = Math.min(...ph.map((p) => p.start_s), view.mode === "replay" ? 0 : Infinity);
  const now = view.t_s;
  const t1 = Math.max(...ph.map((p) => (p.end_s === null || p.end_s === undefined ? now : p.end_s)), now, t0 + 1);
  const x = (t) => (100 * (t - t0)) / (t1 - t0);
  el.innerHTML = ph
    .map((p) => {
      const end = p.end_s === null || p.end_s === undefined ? now : p.end_s;
      return `<span style="left:${x(p.start_s)}%;width:${Math.max(0, x(end) - x(p.start_s))}%;background:${phaseColours[p.name] || "#3a4656"}" title="${p.name} ${p.start_s.toFixed(1)}–${end.toFixed(1)} s">${p.name}</span>`;
    })
    .join("") + `<div class="now" style="left:${x(now)}%"></div>`;
  view.phase_names = ph.map((p) => p.name);
}

// ---- frames in ----------------------------------------------------------------------------
function apply(frame) {
  view.frame = frame;
  view.t_s = frame.t_s;
  view.stage = frame.stage;
  view.vehicles = frame.vehicles;
  for (const e of frame.events) view.events.set(e.seq, e);
  if (view.mode === "live") {
    view.phases = frame.phases;
    for (const v of frame.vehicles) {
      if (!v.position_m) continue;
      // A point every TRAIL_STEP_S is enough for a trail, and keeps a swarm's cheap to draw.
      const tr = trails.get(v.id) || [];
      if (!tr.length || frame.t_s - tr[tr.length - 1][0] >= TRAIL_STEP_S) tr.push([frame.t_s, ...v.position_m]);
      else tr[tr.length - 1] = [tr[tr.length - 1][0], ...v.position_m];
      while (tr.length && tr[0][0] < frame.t_s - TRAIL_S) tr.shift();
      trails.set(v.id, tr);
    }
  }
  draw();
  // The panel's tables are rebuilt at most every 150 ms live (they cost more than the canvas),
  // and at once on a new stage or event.
  const now = performance.now();
  const news = frame.stage !== panelState.stage || view.events.size !== panelState.events;
  if (view.mode !== "live" || news || now - panelState.at > 150) {
    panel();
    panelState.at = now;
    panelState.stage = frame.stage;
    panelState.events = view.events.size;
  }
}
const panelState = { at: -Infinity, stage: null, events: 0 };

function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onopen = () => {
    view.connected = true;
    document.getElementById("conn").textContent = "live";
  };
  ws.onmessage = (m) => {
    view.frames_received += 1;
    apply(JSON.parse(m.data));
  };
  ws.onclose = () => {
    view.connected = false;
    document.getElementById("conn").textContent = "flight over (or the commander stopped): showing the last frame";
  };
}

// ---- replay -------------------------------------------------------------------------------
let playing = false, lastTick = null;

function seek(t) {
  const r = view.replay;
  if (!r || !r.frames.length) return;
  const frames = r.frames;
  // The last frame at or before t (frames are in time order).
  let lo = 0, hi = frames.length - 1;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (frames[mid].t_s <= t + 1e-9) lo = mid;
    else hi = mid - 1;
  }
  // Trails: the positions of the last TRAIL_S before it.
  trails.clear();
  for (let k = lo; k >= 0 && frames[k].t_s >= frames[lo].t_s - TRAIL_S; k -= k === lo ? 1 : 2) {
    for (const v of frames[k].vehicles) {
      if (!v.position_m) continue;
      const tr = trails.get(v.id) || [];
      tr.push([frames[k].t_s, ...v.position_m]);
      trails.set(v.id, tr);
    }
  }
  for (const tr of trails.values()) tr.reverse();
  apply(frames[lo]);
  const slider = document.getElementById("slider");
  slider.value = String(frames[lo].t_s);
  document.getElementById("slidertime").textContent = `${frames[lo].t_s.toFixed(2)} s`;
}
view.seek = seek;

function startReplay(r) {
  view.replay = r;
  view.phases = r.phases;
  for (const e of r.events) view.events.set(e.seq, e);
  if (r.warning) document.getElementById("warning").textContent = r.warning;
  document.getElementById("replay").style.display = "flex";
  const slider = document.getElementById("slider");
  const first = r.frames.length ? r.frames[0].t_s : 0;
  slider.min = String(first);
  slider.max = String(r.frames.length ? r.frames[r.frames.length - 1].t_s : 0);
  slider.addEventListener("input", () => seek(parseFloat(slider.value)));
  const play = document.getElementById("play");
  play.addEventListener("click", () => {
    playing = !playing;
    play.textContent = playing ? "pause" : "play";
    lastTick = performance.now();
    if (playing && view.t_s >= parseFloat(slider.max)) seek(first);
  });
  setInterval(() => {
    if (!playing) return;
    const now = performance.now();
    const speed = parseFloat(document.getElementById("speed").value);
    const t = view.t_s + ((now - lastTick) / 1000) * speed;
    lastTick = now;
    if (t >= parseFloat(slider.max)) {
      playing = false;
      play.textContent = "play";
    }
    seek(Math.min(t, parseFloat(slider.max)));
  }, 50);
  seek(first);
}

// ---- interaction --------------------------------------------------------------------------
let drag = null;
canvas.addEventListener("mousedown", (e) => (drag = [e.clientX, e.clientY]));
window.addEventListener("mouseup", () => (drag = null));
window.addEventListener("mousemove", (e) => {
  if (!drag) return;
  cam.az += (e.clientX - drag[0]) * 0.008;
  cam.el = Math.min(Math.PI / 2, Math.max(0, cam.el + (e.clientY - drag[1]) * 0.008));
  drag = [e.clientX, e.clientY];
  draw();
});
canvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  cam.ppm *= Math.exp(-e.deltaY * 0.001);
  draw();
}, { passive: false });
document.getElementById("topview").addEventListener("click", () => {
  cam.az = 0;
  cam.el = Math.PI / 2;
  draw();
});
document.getElementById("orbitview").addEventListener("click", () => {
  cam.az = -0.6;
  cam.el = 0.55;
  draw();
});
document.getElementById("fit").addEventListener("click", () => {
  fit();
  draw();
});
window.addEventListener("resize", () => {
  canvasRect = null;
  draw();
});

// ---- start --------------------------------------------------------------------------------
async function start() {
  try {
    const scene = await (await fetch("/scene.json")).json();
    view.scene = scene;
    view.mode = scene.mode;
    document.getElementById("title").textContent = `quadform · ${scene.name}`;
    document.getElementById("source").textContent = `${scene.mode === "live" ? "live" : "replay"}: ${scene.source}`;
    if (scene.mode === "live") connect();
    else startReplay(await (await fetch("/replay.json")).json());
    draw();
  } catch (e) {
    view.error = String(e);
    document.getElementById("warning").textContent = `cannot load the view: ${e}`;
  }
}
start();
