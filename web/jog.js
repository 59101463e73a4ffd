// Jog: the arrow keys, WASD and a gamepad's left stick steer the view through the image
// Jacobian, at console.jog_px_s. While a key is held the page renews the jog every 100 ms (the
// server holds each command 0.3 s: a page that dies mid-jog stops the arm); releasing the keys
// sends a stop, and the pose holds. "Right" turns the camera right: the scene slides left.
"use strict";

(() => {
  const KEYS = {
    ArrowLeft: [-1, 0], a: [-1, 0],
    ArrowRight: [1, 0], d: [1, 0],
    ArrowUp: [0, -1], w: [0, -1],
    ArrowDown: [0, 1], s: [0, 1],
  };
  const DEADZONE = 0.15;
  const held = new Set();
  const jog = { direction: [0, 0], active: false, gamepad: null, sent: 0 };
  window.softarm.jog = jog;

  // Keys typed into a field are the field's, not the arm's.
  const typing = (ev) => ev.target instanceof HTMLElement && ["INPUT", "SELECT", "TEXTAREA"].includes(ev.target.tagName);
  const keyOf = (ev) => (ev.key.length === 1 ? ev.key.toLowerCase() : ev.key);

  function gamepadDirection() {
    const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()).filter(Boolean) : [];
    const pad = pads.find((p) => p.connected !== false && p.axes && p.axes.length >= 2);
    jog.gamepad = pad ? pad.id : null;
    if (!pad) return [0, 0];
    return [pad.axes[0], pad.axes[1]].map((a) => (Math.abs(a) < DEADZONE ? 0 : a));
  }

  function direction() {
    const d = [0, 0];
    held.forEach((k) => {
      d[0] += KEYS[k][0];
      d[1] += KEYS[k][1];
    });
    const pad = gamepadDirection();
    return [d[0] + pad[0], d[1] + pad[1]].map((v) => Math.max(-1, Math.min(1, v)));
  }

  function sendJog(d) {
    const msg = { type: "jog", direction: d };
    if (!send(msg)) api("POST", "/jog", { direction: d }).catch((e) => say(`jog: ${e.message}`, "error"));
    jog.sent += 1;
  }

  function tick() {
    if (view.role === "viewer") return;
    const d = direction();
    jog.direction = d;
    const moving = d[0] !== 0 || d[1] !== 0;
    if (moving) {
      sendJog(d);
      jog.active = true;
    } else if (jog.active) {
      sendJog([0, 0]);
      jog.active = false;
    }
  }

  document.addEventListener("keydown", (ev) => {
    const key = keyOf(ev);
    if (!(key in KEYS) || typing(ev) || ev.ctrlKey || ev.metaKey || ev.altKey) return;
    ev.preventDefault();
    if (view.role === "viewer") return say("read-only: this page has the viewer token", "error");
    if (!held.has(key)) {
      held.add(key);
      tick();
    }
  });
  document.addEventListener("keyup", (ev) => {
    if (held.delete(keyOf(ev))) tick();
  });
  // A key released while the window had no focus never sends its keyup.
  window.addEventListener("blur", () => {
    held.clear();
    tick();
  });
  setInterval(tick, 100);
})();
