// The softarm console page: live tip video on a canvas (click to servo a feature to the
// centre), overlays, manual pressures, charts, the e-stop. One websocket carries video frames
// (binary), state (text, 20 Hz) and commands; REST does reset and calibration.
"use strict";

// The page authenticates with its session cookie (HttpOnly: this script never sees it). It gets
// one from the login URL `serve` prints (`/#login=CODE`, once, within a minute) or from the
// token typed into its login form; the token never goes in its address or its storage.
localStorage.removeItem("softarm-token"); // what an older page kept

const $ = (id) => document.getElementById(id);
const canvas = $("view");
const ctx = canvas.getContext("2d");
const SPAM_COLORS = ["#e4572e", "#29b6f6", "#f3c623"];
const CHAMBERS = ["backbone", "sPAM 1", "sPAM 2", "sPAM 3"];
const HISTORY_S = 20;

// What the page knows, newest first.
const view = {
  state: null,
  limits: { backbone_pa: 20000, spam_pa: 25000 },
  bitmap: null,
  frameSeq: 0,
  frameTimes: [],
  rttMs: null,
  decoding: false,
  ws: null,
  // The server's last events, oldest first (what the events line showed).
  events: [],
  // "operator" or "viewer" (read-only), from the server's hello.
  role: null,
  // The control lease: its holder, whether it is this page, and the id for REST calls.
  control: { holder: null, yours: false, lease: null, timeoutS: null },
};
window.softarm = view; // for the browser test and for curious operators

// ---- REST -------------------------------------------------------------------------------
async function api(method, path, body) {
  if (method !== "GET") lastUsedMs = performance.now(); // a command counts as use of the page
  const headers = { "Content-Type": "application/json" };
  // While this page holds control, its commands present the lease (its reads do not: a page
  // that only polls is not in use, and must not keep control).
  if (method !== "GET" && view.control.yours && view.control.lease) headers["X-Softarm-Lease"] = view.control.lease;
  const res = await fetch(`/api${path}`, {
    method,
    headers,
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  const data = await res.json().catch(() => ({}));
  if (!res.ok) throw new Error(data.error ? `${data.error.code}: ${data.error.message}` : `HTTP ${res.status}`);
  return data;
}

function say(message, level = "info") {
  const el = $("events");
  el.textContent = message;
  el.className = level === "error" || level === "WARN" || level === "ERROR" ? "bad" : "muted";
}

// ---- websocket --------------------------------------------------------------------------
// When the operator last used the page (an input event, or a command it sent), ms.
let lastUsedMs = performance.now();

// A command counts as use of the page; pings, acknowledgements and the lease's renewals do not.
function send(msg, used = msg.type !== "ping" && msg.type !== "frame_ack") {
  if (used) lastUsedMs = performance.now();
  if (view.ws && view.ws.readyState === WebSocket.OPEN) {
    view.ws.send(JSON.stringify(msg));
    return true;
  }
  return false;
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${scheme}://${location.host}/ws`);
  ws.binaryType = "arraybuffer";
  view.ws = ws;
  ws.onopen = () => setConn("ok", "connected");
  ws.onclose = async () => {
    if (view.ws !== ws) return; // logged out, or replaced
    // A session that ended (a restart, a log out elsewhere) asks for a login; else retry.
    if ((await session()) === null) return showLogin("the session ended: log in again");
    setConn("down", "disconnected: retrying");
    setTimeout(connect, 1000);
  };
  ws.onmessage = (m) => (typeof m.data === "string" ? onText(JSON.parse(m.data)) : onFrame(m.data));
}

function setConn(cls, text) {
  const el = $("conn");
  el.className = `pill ${cls}`;
  el.textContent = text;
}

let pingId = 0;
const pings = new Map();
setInterval(() => {
  pingId += 1;
  if (send({ type: "ping", id: pingId })) pings.set(pingId, performance.now());
}, 1000);

function onText(msg) {
  switch (msg.type) {
    case "hello":
      view.limits = msg.limits;
      view.arm = msg.arm;
      // The canvas is in camera pixels, whatever the camera's size; CSS scales it.
      if (msg.camera && msg.camera.width > 0 && msg.camera.height > 0 && (canvas.width !== msg.camera.width || canvas.height !== msg.camera.height)) {
        canvas.width = msg.camera.width;
        canvas.height = msg.camera.height;
        canvas.style.aspectRatio = `${msg.camera.width} / ${msg.camera.height}`;
        draw();
      }
      view.role = msg.role || "operator";
      document.body.classList.toggle("read-only", view.role === "viewer");
      buildSliders();
      renderControl();
      break;
    case "control":
      view.control.holder = msg.holder;
      view.control.yours = msg.yours;
      if (!msg.yours) view.control.lease = null;
      else if (msg.lease) view.control.lease = msg.lease;
      view.control.timeoutS = msg.yours ? msg.lease_timeout_s : null;
      renderControl();
      break;
    case "state":
      onState(msg);
      break;
    case "event":
      view.events.push(`${msg.level}: ${msg.message}`);
      if (view.events.length > 50) view.events.shift();
      say(msg.message, msg.level);
      break;
    case "error":
      say(`${msg.code}: ${msg.message}`, "error");
      break;
    case "pong": {
      const sent = pings.get(msg.id);
      pings.delete(msg.id);
      if (sent !== undefined) view.rttMs = performance.now() - sent;
      setConn("ok", `connected · ${view.rttMs.toFixed(0)} ms`);
      break;
    }
    default:
      break;
  }
}

function onFrame(buffer) {
  const data = new DataView(buffer);
  const seq = Number(data.getBigUint64(0, true));
  view.frameTimes.push(performance.now());
  while (view.frameTimes.length > 30) view.frameTimes.shift();
  // Keep only the newest: a frame that arrives while one decodes replaces nothing queued.
  if (view.decoding) {
    view.pending = buffer;
    return;
  }
  view.decoding = true;
  createImageBitmap(new Blob([new Uint8Array(buffer, 16)], { type: "image/jpeg" }))
    .then((bmp) => {
      if (view.bitmap) view.bitmap.close();
      view.bitmap = bmp;
      view.frameSeq = seq;
      draw();
    })
    .catch(() => {})
    .finally(() => {
      // Shown (or undecodable): the server may send another (its video window, see api/ws.rs).
      send({ type: "frame_ack", seq });
      view.decoding = false;
      const next = view.pending;
      view.pending = null;
      if (next) onFrame(next);
    });
}

// ---- drawing ----------------------------------------------------------------------------
function draw() {
  const { width: w, height: h } = canvas;
  if (view.bitmap) ctx.drawImage(view.bitmap, 0, 0, w, h);
  else {
    ctx.fillStyle = "#000";
    ctx.fillRect(0, 0, w, h);
  }
  const s = view.state;
  const cx = w / 2;
  const cy = h / 2;
  // The image centre.
  ctx.strokeStyle = "rgba(255,255,255,0.8)";
  ctx.lineWidth = 1;
  ctx.beginPath();
  ctx.moveTo(cx - 12, cy); ctx.lineTo(cx + 12, cy);
  ctx.moveTo(cx, cy - 12); ctx.lineTo(cx, cy + 12);
  ctx.stroke();
  if (!s) return;
  const servo = s.servo;
  // The Jacobian: where 5 kPa on each sPAM moves the image, and the ellipse of unit pressure.
  if (servo.jacobian_px_per_pa && $("show-jacobian").checked) drawJacobian(servo.jacobian_px_per_pa, cx, cy);
  // The track box and the error vector.
  if (servo.box_px) {
    const [x, y, bw, bh] = servo.box_px;
    ctx.strokeStyle = servo.state === "settled" ? "#4caf50" : "#00e5ff";
    ctx.lineWidth = 2;
    ctx.strokeRect(x, y, bw, bh);
  }
  if (servo.target_px && servo.state !== "idle") {
    const [u, v] = servo.target_px;
    arrow(cx, cy, u, v, "#ff4081");
  }
  drawTipInset(s.tip_m);
}

function arrow(x0, y0, x1, y1, color) {
  const a = Math.atan2(y1 - y0, x1 - x0);
  ctx.strokeStyle = color;
  ctx.fillStyle = color;
  ctx.lineWidth = 2;
  ctx.beginPath();
  ctx.moveTo(x0, y0);
  ctx.lineTo(x1, y1);
  ctx.stroke();
  ctx.beginPath();
  ctx.moveTo(x1, y1);
  ctx.lineTo(x1 - 9 * Math.cos(a - 0.4), y1 - 9 * Math.sin(a - 0.4));
  ctx.lineTo(x1 - 9 * Math.cos(a + 0.4), y1 - 9 * Math.sin(a + 0.4));
  ctx.fill();
}

const JACOBIAN_SCALE_PA = 5000;

function drawJacobian(j, cx, cy) {
  // J J^T's eigen-decomposition gives the ellipse swept by J u for |u| = 1 (scaled).
  const a = j[0][0] ** 2 + j[0][1] ** 2 + j[0][2] ** 2;
  const b = j[0][0] * j[1][0] + j[0][1] * j[1][1] + j[0][2] * j[1][2];
  const c = j[1][0] ** 2 + j[1][1] ** 2 + j[1][2] ** 2;
  const mean = (a + c) / 2;
  const spread = Math.sqrt(((a - c) / 2) ** 2 + b * b);
  const r1 = Math.sqrt(Math.max(mean + spread, 0)) * JACOBIAN_SCALE_PA;
  const r2 = Math.sqrt(Math.max(mean - spread, 0)) * JACOBIAN_SCALE_PA;
  ctx.strokeStyle = "rgba(255,255,255,0.45)";
  ctx.setLineDash([5, 4]);
  ctx.lineWidth = 1.5;
  ctx.beginPath();
  ctx.ellipse(cx, cy, r1, r2, 0.5 * Math.atan2(2 * b, a - c), 0, 2 * Math.PI);
  ctx.stroke();
  ctx.setLineDash([]);
  for (let i = 0; i < 3; i += 1) arrow(cx, cy, cx + j[0][i] * JACOBIAN_SCALE_PA, cy + j[1][i] * JACOBIAN_SCALE_PA, SPAM_COLORS[i]);
}

function drawTipInset(tip) {
  // Top view of the model's tip (x, y) in a 30 cm circle, at the top right.
  const r = 42;
  const x0 = canvas.width - r - 10;
  const y0 = r + 10;
  ctx.fillStyle = "rgba(0,0,0,0.55)";
  ctx.beginPath();
  ctx.arc(x0, y0, r, 0, 2 * Math.PI);
  ctx.fill();
  ctx.strokeStyle = "rgba(255,255,255,0.4)";
  ctx.lineWidth = 1;
  ctx.stroke();
  if (!tip || !tip.every(Number.isFinite)) return;
  const k = r / 0.3;
  ctx.fillStyle = "#ffeb3b";
  ctx.beginPath();
  ctx.arc(x0 + tip[0] * k, y0 - tip[1] * k, 4, 0, 2 * Math.PI);
  ctx.fill();
  ctx.fillStyle = "#ddd";
  ctx.font = "11px system-ui";
  ctx.fillText("tip (model)", x0 - 28, y0 + r + 12);
}

// ---- state ------------------------------------------------------------------------------
function onState(s) {
  view.state = s;
  const mode = $("mode");
  mode.textContent = s.mode;
  mode.className = `pill ${s.mode === "estop" || s.mode === "fault" ? "down" : s.mode === "servo" ? "busy" : "ok"}`;
  const faults = $("faults");
  if (s.faults.length || s.mode === "estop") {
    faults.hidden = false;
    const lines = s.faults.map((f) => `${f.code}: ${f.message} (since ${f.since_s.toFixed(1)} s)`);
    if (s.mode === "estop") lines.unshift("E-STOP latched: every chamber vented. Press Reset to release.");
    faults.textContent = lines.join(" · ");
  } else faults.hidden = true;
  const servo = s.servo;
  const st = $("servo");
  st.textContent = servo.calibrating ? "calibrating…" : servo.jogging ? "jogging" : `servo ${servo.state}`;
  st.className = `pill ${servo.state === "settled" ? "ok" : servo.state === "lost" ? "down" : servo.state === "tracking" || servo.calibrating || servo.jogging ? "busy" : "unknown"}`;
  $("error").textContent = servo.error_px ? `error ${servo.error_px[0].toFixed(1)}, ${servo.error_px[1].toFixed(1)} px` : "";
  $("tip").textContent = s.tip_m.every(Number.isFinite) ? s.tip_m.map((v) => (100 * v).toFixed(1)).join(", ") : "—";
  $("holding").textContent = s.gripper.holding === null ? "" : s.gripper.holding ? "holding an object" : "empty";
  if (document.activeElement !== $("vacuum")) $("vacuum").checked = s.gripper.vacuum;
  const g = s.gripper;
  const payload = $("payload");
  payload.textContent = `payload limit ${(1000 * g.payload_limit_kg).toFixed(0)} g` + (g.overloaded ? ` · the load (${(1000 * g.load_kg).toFixed(0)} g) is over it` : "");
  payload.className = g.overloaded ? "warn" : "muted";
  updateSliders(s);
  pushCharts(s);
  const times = view.frameTimes;
  if (times.length > 1) $("fps").textContent = `${((1000 * (times.length - 1)) / (times[times.length - 1] - times[0])).toFixed(0)} fps`;
  if (!view.decoding) draw();
  // Other views of the state (the 3D arm).
  (view.onState || []).forEach((f) => f(s));
}

// ---- manual pressures -------------------------------------------------------------------
const sliders = [];

function buildSliders() {
  const host = $("sliders");
  host.replaceChildren();
  sliders.length = 0;
  CHAMBERS.forEach((name, i) => {
    const max = (i === 0 ? view.limits.backbone_pa : view.limits.spam_pa) / 1000;
    const row = document.createElement("label");
    row.className = "slider";
    const title = document.createElement("span");
    title.textContent = name;
    if (i > 0) title.style.color = SPAM_COLORS[i - 1];
    const input = document.createElement("input");
    Object.assign(input, { type: "range", min: 0, max, step: 0.1, value: 0 });
    input.dataset.chamber = String(i);
    const readout = document.createElement("span");
    readout.className = "mono";
    input.addEventListener("pointerdown", () => (input.dragging = true));
    input.addEventListener("change", () => {
      input.dragging = false;
      sendSetpoints(i, Number(input.value) * 1000);
    });
    row.append(title, input, readout);
    host.append(row);
    sliders.push({ input, readout });
  });
  renderControl();
}

function sendSetpoints(chamber, pa) {
  const s = view.state;
  if (!s) return;
  const msg = { type: "setpoints" };
  if (chamber === 0) msg.backbone_pa = pa;
  else {
    msg.spam_pa = s.setpoint_pa.spam.slice();
    msg.spam_pa[chamber - 1] = pa;
  }
  send(msg);
}

function updateSliders(s) {
  const measured = [s.pressure_pa.backbone, ...s.pressure_pa.spam];
  const setpoint = [s.setpoint_pa.backbone, ...s.setpoint_pa.spam];
  sliders.forEach(({ input, readout }, i) => {
    if (!input.dragging && document.activeElement !== input) input.value = (setpoint[i] / 1000).toFixed(1);
    readout.textContent = `${(measured[i] / 1000).toFixed(1)} / ${(setpoint[i] / 1000).toFixed(1)}`;
  });
}

// ---- charts (uPlot) ---------------------------------------------------------------------
const series = { t: [], p: [[], [], [], [], [], [], [], []], e: [[], []] };
let pressureChart = null;
let errorChart = null;

function makeCharts() {
  const width = Math.min(420, $("chart-pressure").clientWidth || 420);
  const axes = [{ stroke: "#9aa4b2", grid: { stroke: "#2a303a" } }, { stroke: "#9aa4b2", grid: { stroke: "#2a303a" } }];
  const pressureSeries = [{}];
  CHAMBERS.forEach((name, i) => {
    const color = i === 0 ? "#bbbbbb" : SPAM_COLORS[i - 1];
    pressureSeries.push({ label: `${name}`, stroke: color, width: 1.5 });
    pressureSeries.push({ label: `${name} set`, stroke: color, dash: [4, 4], width: 1 });
  });
  pressureChart = new uPlot({ width, height: 180, series: pressureSeries, axes, scales: { x: { time: false } }, legend: { show: false } }, [[]].concat(series.p.map(() => [])), $("chart-pressure"));
  errorChart = new uPlot(
    { width, height: 140, series: [{}, { label: "u", stroke: "#ff4081" }, { label: "v", stroke: "#00e5ff" }], axes, scales: { x: { time: false } }, legend: { show: false } },
    [[], [], []],
    $("chart-error"),
  );
}

let lastChart = 0;
function pushCharts(s) {
  const t = s.time_s;
  series.t.push(t);
  const values = [s.pressure_pa.backbone, s.setpoint_pa.backbone];
  s.pressure_pa.spam.forEach((p, i) => values.push(p, s.setpoint_pa.spam[i]));
  // Order: backbone, backbone set, sPAM1, sPAM1 set, ...
  values.forEach((v, i) => series.p[i].push(v / 1000));
  const e = s.servo.error_px;
  series.e[0].push(e ? e[0] : null);
  series.e[1].push(e ? e[1] : null);
  while (series.t.length && series.t[0] < t - HISTORY_S) {
    series.t.shift();
    series.p.forEach((a) => a.shift());
    series.e.forEach((a) => a.shift());
  }
  const now = performance.now();
  if (now - lastChart < 200 || !pressureChart) return;
  lastChart = now;
  pressureChart.setData([series.t, ...series.p]);
  errorChart.setData([series.t, ...series.e]);
}

// ---- control: who may command ------------------------------------------------------------
// A viewer's page is read-only. An operator's page commands when nobody holds the lease or
// it does; "Take control" takes the lease (asking before taking it from someone else).
function renderControl() {
  const pill = $("control");
  const button = $("take-control");
  const { holder, yours } = view.control;
  if (view.role === "viewer") {
    pill.textContent = holder ? `viewing · ${holder.client} has control` : "viewing (read-only)";
    pill.className = "pill unknown";
    button.hidden = true;
    return;
  }
  button.hidden = false;
  if (yours) {
    pill.textContent = "you have control";
    pill.className = "pill ok";
    button.textContent = "Release control";
  } else if (holder) {
    pill.textContent = `${holder.client} has control`;
    pill.className = "pill busy";
    button.textContent = "Take control";
  } else {
    pill.textContent = "control: free";
    pill.className = "pill unknown";
    button.textContent = "Take control";
  }
  // Commands others would refuse: disabled while someone else holds control (e-stop never is).
  const blocked = Boolean(holder) && !yours;
  document.body.classList.toggle("controlled-elsewhere", blocked);
  document.querySelectorAll("#sliders input, #vacuum, #load, #goto input, #goto button, #pose-go, #clear, #calibrate, #reset, #settings-apply, #identify-observer").forEach((el) => (el.disabled = blocked));
}

$("take-control").addEventListener("click", () => {
  const { holder, yours } = view.control;
  if (yours) {
    // No renewal may follow the release (one already sent arrives first, and only renews).
    view.control.timeoutS = null;
    send({ type: "release_control" });
    return;
  }
  const force = Boolean(holder);
  if (force && !window.confirm(`${holder.client} has control. Take it from them?`)) return;
  send({ type: "take_control", client: "console page", force });
});

// ---- operator input ---------------------------------------------------------------------
canvas.addEventListener("click", (ev) => {
  if (view.role === "viewer") {
    say("read-only: this page has the viewer token", "error");
    return;
  }
  const rect = canvas.getBoundingClientRect();
  const u = ((ev.clientX - rect.left) * canvas.width) / rect.width;
  const v = ((ev.clientY - rect.top) * canvas.height) / rect.height;
  if (!send({ type: "target", u, v })) api("POST", "/target", { u, v }).catch((e) => say(e.message, "error"));
  say(`target at (${u.toFixed(0)}, ${v.toFixed(0)}) px`);
});

// Over the websocket when it is open, else over REST: one press, one e-stop.
function estop() {
  if (!send({ type: "estop" })) api("POST", "/estop").catch((e) => say(e.message, "error"));
}

$("estop").addEventListener("click", estop);
document.addEventListener("keydown", (ev) => {
  if (ev.key === "Escape") {
    ev.preventDefault();
    estop();
  }
});
$("reset").addEventListener("click", () => api("POST", "/reset").then(() => say("reset: latches released")).catch((e) => say(e.message, "error")));
$("clear").addEventListener("click", () => send({ type: "clear_target" }));
$("calibrate").addEventListener("click", () => {
  // Around the pose the arm holds: the server decides what that means.
  say("calibrating the image Jacobian around the pose held now…");
  api("POST", "/calibrate", { around: "current" }).then((r) => say(`calibrated: J = ${JSON.stringify(r.jacobian_px_per_pa.map((row) => row.map((v) => v.toFixed(4))))} px/Pa`)).catch((e) => say(e.message, "error"));
});
// Go to a tip position (cm on the page, m on the wire) through the model's IK.
$("goto").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const tip = ["goto-x", "goto-y", "goto-z"].map((id) => parseFloat($(id).value) / 100);
  if (!tip.every(Number.isFinite)) return say("go to: give x, y and z in cm", "error");
  api("POST", "/goto", { tip_m: tip })
    .then((r) => say(`go to (${tip.map((v) => (100 * v).toFixed(1)).join(", ")}) cm: backbone ${(r.backbone_pa / 1000).toFixed(1)} kPa, sPAMs ${r.spam_pa.map((p) => (p / 1000).toFixed(1)).join(", ")} kPa`))
    .catch((e) => say(`go to: ${e.message}`, "error"));
});
// Named poses: the list from the server, saved from the setpoints held now, gone back to.
async function refreshPoses(select) {
  const list = $("pose-list");
  const poses = await api("GET", "/poses").catch(() => []);
  list.replaceChildren(...poses.map((p) => new Option(`${p.name} (${(p.backbone_pa / 1000).toFixed(1)} | ${p.spam_pa.map((v) => (v / 1000).toFixed(1)).join(", ")} kPa)`, p.name)));
  if (select) list.value = select;
}
$("pose-save").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const name = $("pose-name").value.trim();
  api("PUT", `/poses/${encodeURIComponent(name)}`, {})
    .then((p) => (say(`pose "${p.name}" saved`), refreshPoses(p.name)))
    .catch((e) => say(`save pose: ${e.message}`, "error"));
});
$("pose-go").addEventListener("click", () => {
  const name = $("pose-list").value;
  if (!name) return say("no pose selected", "error");
  api("POST", `/poses/${encodeURIComponent(name)}/apply`).then(() => say(`went to pose "${name}"`)).catch((e) => say(`go to pose: ${e.message}`, "error"));
});
$("pose-delete").addEventListener("click", () => {
  const name = $("pose-list").value;
  if (!name) return say("no pose selected", "error");
  api("DELETE", `/poses/${encodeURIComponent(name)}`).then(() => (say(`pose "${name}" removed`), refreshPoses())).catch((e) => say(`delete pose: ${e.message}`, "error"));
});
refreshPoses();
// The load, when the operator says what it weighs, goes with the vacuum (grams on the page).
function gripperMessage(vacuum) {
  const grams = parseFloat($("load").value);
  return Number.isFinite(grams) && grams >= 0 ? { type: "gripper", vacuum, load_kg: grams / 1000 } : { type: "gripper", vacuum };
}
$("vacuum").addEventListener("change", (ev) => send(gripperMessage(ev.target.checked)));
$("load").addEventListener("change", () => {
  if ($("vacuum").checked) send(gripperMessage(true));
});
$("show-jacobian").addEventListener("change", draw);

buildSliders();
makeCharts();
draw();
