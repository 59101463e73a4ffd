// Live settings: the servo's gains and limits, the tracker for the next target, and the jog
// speed, from GET /api/settings; a change is a PATCH of the config's own tables. The server
// checks it as it checks a config file, so its answer (a key named) is shown as it is.
"use strict";

(() => {
  const form = $("settings-form");
  const TRACKERS = ["template", "kcf", "csrt"];
  let current = null;

  function field(table, key, value) {
    const row = document.createElement("label");
    row.className = "setting";
    const name = document.createElement("span");
    name.textContent = key;
    name.title = `${table}.${key}`;
    let input;
    if (typeof value === "boolean") {
      input = Object.assign(document.createElement("input"), { type: "checkbox", checked: value });
    } else if (key === "tracker") {
      input = document.createElement("select");
      TRACKERS.forEach((t) => input.append(new Option(t, t)));
      input.value = value;
    } else {
      input = Object.assign(document.createElement("input"), { type: "number", step: "any", value: String(value) });
    }
    input.dataset.key = `${table}.${key}`;
    row.append(name, input);
    return row;
  }

  function render(settings) {
    current = settings;
    const host = $("settings-fields");
    host.replaceChildren();
    Object.entries(settings).forEach(([table, entries]) => {
      const head = document.createElement("h3");
      head.textContent = `[${table}]`;
      host.append(head);
      Object.entries(entries).forEach(([key, value]) => {
        if (table === "servo" && key === "calibrate_at_start") return; // start only
        host.append(field(table, key, value));
      });
    });
  }

  // Only what changed, as {table: {key: value}}.
  function patch() {
    const out = {};
    form.querySelectorAll("[data-key]").forEach((input) => {
      input.classList.remove("invalid");
      const [table, key] = input.dataset.key.split(".");
      const was = current[table][key];
      const now = input.type === "checkbox" ? input.checked : input.tagName === "SELECT" ? input.value : Number(input.value);
      if (input.type === "number" && input.value.trim() === "") return;
      if (now !== was) (out[table] = out[table] || {})[key] = now;
    });
    return out;
  }

  async function load() {
    render(await api("GET", "/settings"));
  }

  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    const body = patch();
    if (!Object.keys(body).length) return say("settings: nothing changed");
    api("PATCH", "/settings", body)
      .then((s) => {
        render(s);
        say(`settings applied: ${Object.entries(body).flatMap(([t, kv]) => Object.keys(kv).map((k) => `${t}.${k}`)).join(", ")}`);
      })
      .catch((e) => {
        say(`settings: ${e.message}`, "error");
        // Mark the field the server named.
        form.querySelectorAll("[data-key]").forEach((input) => {
          if (e.message.includes(input.dataset.key)) input.classList.add("invalid");
        });
      });
  });
  $("settings-save").addEventListener("click", () => {
    api("POST", "/settings/save").then((r) => say(`settings saved to ${r.path} (use it with --config)`)).catch((e) => say(`save settings: ${e.message}`, "error"));
  });
  $("settings-panel").addEventListener("toggle", (ev) => {
    if (ev.target.open) load().catch((e) => say(`settings: ${e.message}`, "error"));
  });
  window.softarm.settings = { load, patch };
})();
