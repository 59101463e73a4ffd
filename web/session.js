// The console page's session: its login (the printed one-time URL, or the token typed into the
// form; the session cookie is HttpOnly, so no script here ever holds a credential), Log out, and
// the renewal of the control lease while the page is in use. Loaded after app.js, whose view,
// send() and connect() it uses.
"use strict";

// The server's pings keep this page's connection, not its control. While it holds control,
// the page renews the lease (take_control again, a third of the timeout apart) for as long as
// its tab is visible and its operator has used it within the lease's timeout: a hidden or an
// idle page lets it lapse, and the other pages may command.
// A hand on the mouse counts, but not the moves the browser makes up when the page redraws
// under a still cursor (those carry no movement).
const used = (ev) => {
  if (ev.type !== "pointermove" || ev.movementX || ev.movementY) lastUsedMs = performance.now();
};
for (const type of ["pointerdown", "pointermove", "keydown", "wheel", "touchstart"]) {
  window.addEventListener(type, used, { capture: true, passive: true });
}
let renewedMs = 0;
setInterval(() => {
  const { yours, timeoutS } = view.control;
  const now = performance.now();
  if (!yours || !timeoutS || document.visibilityState !== "visible" || now - lastUsedMs > timeoutS * 1000) return;
  if (now - renewedMs >= (timeoutS * 1000) / 3 && send({ type: "take_control", client: "console page", renew: true }, false)) renewedMs = performance.now();
}, 250);

// ---- login ------------------------------------------------------------------------------
// The page's session: {role, cookie}, null without one, undefined when the console is unreachable.
async function session() {
  try {
    const res = await fetch("/api/session");
    return res.ok ? await res.json() : res.status === 401 ? null : undefined;
  } catch {
    return undefined;
  }
}

function showLogin(message = "") {
  view.ws = null;
  setConn("down", "logged out");
  document.body.classList.add("logged-out");
  $("login").hidden = false;
  $("login-error").textContent = message;
  $("login-token").focus();
}

async function login(body) {
  const res = await fetch("/api/login", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
  const data = await res.json().catch(() => ({}));
  if (!res.ok) throw new Error(data.error ? data.error.message : `HTTP ${res.status}`);
  return data;
}

function loggedIn() {
  document.body.classList.remove("logged-out");
  $("login").hidden = true;
  $("login-token").value = "";
  connect();
}

$("login").addEventListener("submit", (ev) => {
  ev.preventDefault();
  login({ token: $("login-token").value.trim() })
    .then(loggedIn)
    .catch((e) => ($("login-error").textContent = e.message));
});

$("logout").addEventListener("click", async () => {
  await fetch("/api/logout", { method: "POST" }).catch(() => {});
  const ws = view.ws;
  showLogin("logged out");
  if (ws) ws.close();
});

(async () => {
  // The printed login URL's code: spent at once, and gone from the address and its history.
  const code = new URLSearchParams(location.hash.slice(1)).get("login");
  if (code || location.search.includes("token=")) history.replaceState(null, "", "/");
  if (code) {
    const spent = await login({ code }).then(() => true, (e) => (showLogin(e.message), false));
    if (!spent) return;
  }
  const s = await session();
  if (s === null) return showLogin();
  loggedIn();
})();
