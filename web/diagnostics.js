// Diagnostics: the loop's rate, lateness and overruns, the camera's frame rate, the servo's
// latency, the viewers, and the recorder, each a number with a sparkline of the last minute.
// The colours follow ros2_control's controller-manager diagnostics: the loop's rate off its
// target by 5 % warns and by 10 % is an error; an execution time 1000 us over warns and 2000 us
// is an error (here the cycle's compute time and its lateness). Overruns or dropped samples
// that rise warn.
"use strict";

(() => {
  const HISTORY = 60;
  const RATE_HZ = 500;
  const rise = (key) => (v, prev) => (prev[key] !== undefined && v > prev[key] ? "warn" : "ok");
  const METRICS = [
    { id: "rate", label: "loop rate", unit: "Hz", get: (d) => d.loop.rate_hz, level: (v) => (Math.abs(v - RATE_HZ) > 0.1 * RATE_HZ ? "error" : Math.abs(v - RATE_HZ) > 0.05 * RATE_HZ ? "warn" : "ok"), digits: 1 },
    { id: "late", label: "lateness p99", unit: "µs", get: (d) => d.loop.lateness_us.p99, level: (v) => (v > 2000 ? "error" : v > 1000 ? "warn" : "ok"), digits: 0 },
    { id: "compute", label: "compute p99", unit: "µs", get: (d) => d.loop.compute_us.p99, level: (v) => (v > 2000 ? "error" : v > 1000 ? "warn" : "ok"), digits: 0 },
    { id: "overruns", label: "overruns", unit: "", get: (d) => d.loop.overruns, level: rise("overruns"), digits: 0 },
    { id: "fps", label: "camera", unit: "fps", get: (d) => d.camera.fps, level: (v) => (v < 5 ? "error" : v < 10 ? "warn" : "ok"), digits: 1 },
    { id: "servo", label: "servo latency p99", unit: "ms", get: (d) => d.servo.latency_ms.p99, level: (v) => (v > 100 ? "error" : v > 50 ? "warn" : "ok"), digits: 1, title: "from the frame reaching the servo to the setpoint it writes" },
    { id: "glass", label: "glass to valve p99", unit: "ms", get: (d) => d.servo.glass_to_valve_ms.p99, level: (v) => (v > 100 ? "error" : v > 50 ? "warn" : "ok"), digits: 1, title: (d) => `from the frame's capture stamp (${d.camera.stamp}) to the setpoint written because of it` },
    { id: "viewers", label: "viewers", unit: "", get: (d) => d.clients, level: () => "ok", digits: 0 },
    { id: "rec", label: "recorder", unit: "MB", get: (d) => (d.recorder ? d.recorder.bytes / 1e6 : null), level: () => "ok", digits: 1 },
    { id: "drops", label: "recorder drops", unit: "", get: (d) => (d.recorder ? d.recorder.dropped : null), level: rise("drops"), digits: 0 },
  ];
  const rows = {};
  const diag = { last: null, levels: {} };
  window.softarm.diagnostics = diag;
  const previous = {};
  const host = $("diagnostics");

  METRICS.forEach((m) => {
    const row = document.createElement("div");
    row.className = "metric";
    row.dataset.metric = m.id;
    const label = Object.assign(document.createElement("span"), { textContent: m.label, className: "muted" });
    const value = Object.assign(document.createElement("span"), { className: "mono value", textContent: "—" });
    const spark = document.createElement("div");
    spark.className = "spark";
    row.append(label, value, spark);
    host.append(row);
    const plot = new uPlot(
      { width: 110, height: 26, cursor: { show: false }, legend: { show: false }, axes: [{ show: false }, { show: false }], scales: { x: { time: false } }, series: [{}, { stroke: "#7fb3ff", width: 1 }] },
      [[], []],
      spark,
    );
    rows[m.id] = { row, value, plot, xs: [], ys: [] };
  });

  // Where the observer's fill and vent curves came from: what its leak and drift verdicts, and
  // the "plan" law, start from. Missing (a rig started without control.observer_curves), the
  // page offers to identify them now: doctor's procedure, on the console's own robot, announced
  // first (it vents the arm and then fills every chamber to its limit in turn).
  const curves = Object.assign(document.createElement("div"), { id: "observer-curves", className: "muted" });
  const curvesText = document.createElement("span");
  const identify = Object.assign(document.createElement("button"), { id: "identify-observer", type: "button", textContent: "Identify now" });
  curves.append(curvesText, " ", identify);
  host.after(curves);
  // Each sensor's stuck rule: the run of identical readings that means frozen, learned from its
  // noise at rest (or measured by doctor), or off for a sensor quieter than its converter.
  const rules = Object.assign(document.createElement("div"), { id: "stuck-rules", className: "muted" });
  curves.after(rules);
  const describeRules = (observer) =>
    "stuck rule: " +
    Object.entries(observer || {})
      .map(([name, o]) => `${name} ${o.stuck_rule === "on" ? `after ${o.stuck_after_repeats} repeats` : o.stuck_rule === "off" ? "off (quieter than its converter: the air balance alone)" : "learning"}`)
      .join(" · ");
  const describeCurves = (c) => {
    if (!c) return "";
    if (c.origin === "loaded") return `observer curves: loaded from ${c.path}`;
    if (c.origin === "identified")
      return `observer curves: identified at start on the simulator${c.cached ? " (kept from an earlier start)" : ""}, ${c.took_s.toFixed(1)} s`;
    if (c.origin === "identified_now") return `observer curves: identified on this robot in ${c.took_s.toFixed(0)} s, written to ${c.path}`;
    return `observer curves: missing, learned in use (${c.why})`;
  };
  identify.addEventListener("click", async () => {
    const announce =
      "Identify the observer's curves now?\n\nThe servo stops and the arm vents. Then each chamber in turn (the backbone, then sPAM 1 to 3) fills to its pressure limit and vents, open loop, at several valve openings: a few minutes, and the arm moves through its whole range. Keep its surroundings clear. The e-stop stops it.";
    if (!window.confirm(announce)) return;
    try {
      const started = await api("POST", "/observer/identify");
      say(started.message, "WARN");
    } catch (e) {
      say(e.message, "error");
    }
  });

  async function poll() {
    let d;
    try {
      d = await api("GET", "/diagnostics");
    } catch (e) {
      return;
    }
    diag.last = d;
    const running = d.observer_identifying;
    curvesText.textContent = running ? `observer curves: identifying (${running})…` : describeCurves(d.observer_curves);
    curves.dataset.origin = d.observer_curves ? d.observer_curves.origin : "";
    curves.dataset.identifying = running || "";
    rules.textContent = describeRules(d.observer);
    identify.textContent = d.observer_curves && d.observer_curves.origin === "missing" ? "Identify now" : "Identify again";
    identify.hidden = Boolean(running);
    const t = performance.now() / 1000;
    METRICS.forEach((m) => {
      const r = rows[m.id];
      const v = m.get(d);
      const level = v === null || v === undefined || !Number.isFinite(v) ? "none" : m.level(v, previous);
      if (Number.isFinite(v)) previous[m.id] = v;
      diag.levels[m.id] = level;
      r.value.textContent = Number.isFinite(v) ? `${v.toFixed(m.digits)} ${m.unit}` : "—";
      r.row.className = `metric ${level}`;
      if (m.title) r.row.title = typeof m.title === "function" ? m.title(d) : m.title;
      r.xs.push(t);
      r.ys.push(Number.isFinite(v) ? v : null);
      if (r.xs.length > HISTORY) {
        r.xs.shift();
        r.ys.shift();
      }
      r.plot.setData([r.xs, r.ys]);
    });
  }
  poll();
  setInterval(poll, 1000);
})();
