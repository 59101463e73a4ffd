// Recordings: the .rrd files (the one being written marked live), each to download or to open
// in rerun's web viewer (served by the console at /viewer/, laid out by the recording's own
// blueprint), and operator notes into the live recording's events. The viewer and the download
// fetch the file through a short-lived link, as they cannot send the token.
"use strict";

(() => {
  const panel = $("recordings-panel");
  const list = $("recordings-list");
  const mb = (b) => `${(b / 1e6).toFixed(1)} MB`;
  const duration = (s) => (s === null || s === undefined ? "—" : s < 120 ? `${s.toFixed(0)} s` : `${(s / 60).toFixed(1)} min`);

  async function link(name) {
    return (await api("POST", `/recordings/${encodeURIComponent(name)}/link`)).url;
  }

  async function refresh() {
    const files = await api("GET", "/recordings");
    window.softarm.recordings = files;
    list.replaceChildren(
      ...files.map((f) => {
        const row = document.createElement("div");
        row.className = "recording";
        row.dataset.name = f.name;
        const name = Object.assign(document.createElement("span"), { className: "mono", textContent: f.name, title: f.name });
        const size = Object.assign(document.createElement("span"), { className: "muted", textContent: `${mb(f.bytes)} · ${duration(f.duration_s)}` });
        const live = Object.assign(document.createElement("span"), { className: f.live ? "pill busy" : "", textContent: f.live ? "live" : "" });
        const open = Object.assign(document.createElement("button"), { className: "secondary open", textContent: "View", title: "open in rerun's web viewer, laid out: video, pressures, the arm in 3D" });
        open.addEventListener("click", async () => {
          try {
            const url = await link(f.name);
            window.open(`/viewer/?url=${encodeURIComponent(location.origin + url)}`, "_blank");
          } catch (e) {
            say(`open ${f.name}: ${e.message}`, "error");
          }
        });
        const download = Object.assign(document.createElement("button"), { className: "secondary download", textContent: "↓", title: "download the .rrd file" });
        download.addEventListener("click", async () => {
          try {
            const a = Object.assign(document.createElement("a"), { href: await link(f.name), download: f.name });
            document.body.append(a);
            a.click();
            a.remove();
          } catch (e) {
            say(`download ${f.name}: ${e.message}`, "error");
          }
        });
        row.append(name, size, live, open, download);
        return row;
      }),
    );
    if (!files.length) list.textContent = "no recordings yet";
  }

  $("note-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const text = $("note").value.trim();
    if (!text) return;
    api("POST", "/recordings/marker", { text })
      .then((r) => {
        $("note").value = "";
        say(`note added to ${r.recording} at ${r.time_s.toFixed(1)} s`);
      })
      .catch((e) => say(`note: ${e.message}`, "error"));
  });
  panel.addEventListener("toggle", () => {
    if (panel.open) refresh().catch((e) => say(`recordings: ${e.message}`, "error"));
  });
  setInterval(() => {
    if (panel.open) refresh().catch(() => {});
  }, 5000);
  window.softarm.refreshRecordings = refresh;
})();
