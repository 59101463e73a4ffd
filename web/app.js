// The console page: for now, the server's health, polled once a second.
"use strict";

const statusEl = document.getElementById("status");
const healthEl = document.getElementById("health");

async function poll() {
  try {
    const res = await fetch("/api/health");
    const health = await res.json();
    statusEl.textContent = `connected · ${health.backend}`;
    statusEl.className = "status ok";
    healthEl.replaceChildren(...Object.entries(health).flatMap(([k, v]) => {
      const dt = document.createElement("dt");
      dt.textContent = k;
      const dd = document.createElement("dd");
      dd.textContent = String(v);
      return [dt, dd];
    }));
  } catch (err) {
    statusEl.textContent = "disconnected";
    statusEl.className = "status down";
  }
}

poll();
setInterval(poll, 1000);
