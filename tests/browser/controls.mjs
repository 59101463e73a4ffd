// Browser test of the console's controls beyond the click, driven by playwright-core on
// Debian's Chromium: the diagnostics panel shows the loop at 500 Hz with sparklines; the arrow
// keys, WASD and a gamepad (the Gamepad API, fed a virtual pad) jog the view, and releasing
// them holds the pose; keys typed into a field do not jog; the settings panel changes the servo
// live, names a bad key, and saves an overlay; the 3D view draws the arm from the state; the
// recordings panel lists the live recording and adds an operator note. Saves a screenshot.
//   node tests/browser/controls.mjs http://127.0.0.1:PORT TOKEN SCREENSHOT.png
import { args, fail, launch, login, watch } from "./chromium.mjs";

const [url, token, shot] = args("controls.mjs URL TOKEN SCREENSHOT");

// SwiftShader gives headless Chromium a software WebGL for the 3D view.
const browser = await launch(["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]);
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 1400 } });
  const errors = [];
  watch(page, errors);
  await login(page, url, token);
  const state = () => page.evaluate(() => window.softarm.state);
  const rest = (path, method = "GET", body) =>
    page.evaluate(
      async ([t, p, m, b]) => (await fetch(`/api${p}`, { method: m, headers: { Authorization: `Bearer ${t}`, "Content-Type": "application/json" }, body: b === undefined ? undefined : JSON.stringify(b) })).json(),
      [token, path, method, body],
    );
  await page.waitForFunction(() => {
    const s = window.softarm.state;
    return s && s.servo.jacobian_px_per_pa && !s.servo.calibrating;
  }, null, { timeout: 120000 });

  // Diagnostics: each figure with its sparkline.
  await page.waitForFunction(() => window.softarm.diagnostics && window.softarm.diagnostics.last, null, { timeout: 10000 });
  // The page shows the figure it was sent, and colours it by the ros2_control rule (off 500 Hz
  // by 5 % warns, by 10 % is an error). What rate the loop keeps is the loop's own real-time
  // test's to check, not a page's on a busy machine.
  const [rateText, sentHz, rateClass] = await page.evaluate(() => [
    document.querySelector('#diagnostics [data-metric="rate"] .value').textContent,
    window.softarm.diagnostics.last.loop.rate_hz,
    document.querySelector('#diagnostics [data-metric="rate"]').className,
  ]);
  if (!Number.isFinite(sentHz)) fail(`the diagnostics sent no loop rate: ${sentHz}`);
  if (rateText !== `${sentHz.toFixed(1)} Hz`) fail(`the loop rate reads "${rateText}", where the diagnostics sent ${sentHz} Hz`);
  const off = Math.abs(sentHz - 500) / 500;
  const level = off > 0.1 ? "error" : off > 0.05 ? "warn" : "ok";
  if (rateClass !== `metric ${level}`) fail(`the loop rate ${sentHz} Hz is shown as "${rateClass}", not ${level}`);
  if ((await page.locator("#diagnostics .spark canvas").count()) < 9) fail("a figure has no sparkline");
  for (const m of ["late", "compute", "overruns", "fps", "servo", "glass", "viewers", "rec", "drops"]) {
    if (!(await page.isVisible(`#diagnostics [data-metric="${m}"]`))) fail(`no ${m} figure`);
  }
  // The page says what the glass-to-valve latency starts from: on the simulator, mid-exposure.
  const glassTitle = await page.getAttribute('#diagnostics [data-metric="glass"]', "title");
  if (!/mid-exposure/.test(glassTitle || "")) fail(`the glass-to-valve figure does not say its stamp: "${glassTitle}"`);
  // And where the observer's curves came from: identified at start on the simulator.
  const curvesText = await page.textContent("#observer-curves");
  if (!/^observer curves: identified at start on the simulator/.test(curvesText || "")) fail(`the page does not say where the observer's curves came from: "${curvesText}"`);
  // Each sensor's stuck rule, as the diagnostics sent it: the simulator's noisy sensors have
  // learned theirs at rest by now.
  const [rulesText, observer] = await page.evaluate(() => [document.querySelector("#stuck-rules").textContent, window.softarm.diagnostics.last.observer]);
  for (const [name, o] of Object.entries(observer)) {
    const said = o.stuck_rule === "on" ? `${name} after ${o.stuck_after_repeats} repeats` : `${name} ${o.stuck_rule}`;
    if (!rulesText.includes(said)) fail(`the stuck rules read "${rulesText}", not "${said}"`);
  }
  // It offers to identify them again, and asks first, saying what the run will do: declined,
  // nothing runs.
  if ((await page.textContent("#identify-observer")) !== "Identify again") fail(`the identify button reads "${await page.textContent("#identify-observer")}"`);
  let announced = "";
  page.once("dialog", (d) => {
    announced = d.message();
    d.dismiss();
  });
  await page.click("#identify-observer");
  if (!/vents[\s\S]*fills to its pressure limit[\s\S]*e-stop stops it/.test(announced)) fail(`the identification is not announced before it runs: "${announced}"`);
  await page.waitForTimeout(300);
  if ((await rest("/diagnostics")).observer_identifying !== null) fail("a declined identification ran");

  // The object nearest the centre, to watch the view move.
  const watched = async () => {
    const objects = await rest("/sim/objects");
    return objects.filter((o) => o.pixel && o.kind !== "gripper").sort((a, b) => Math.hypot(a.pixel[0] - 320, a.pixel[1] - 240) - Math.hypot(b.pixel[0] - 320, b.pixel[1] - 240))[0];
  };
  const pixelOf = async (name) => (await rest("/sim/objects")).find((o) => o.name === name).pixel;
  const spam = async () => (await state()).setpoint_pa.spam;
  // Holds: the setpoints a moment after release do not change over the next second.
  const holds = async (what) => {
    await page.waitForFunction(() => !window.softarm.state.servo.jogging, null, { timeout: 3000 }).catch(() => fail(`${what}: still jogging after release`));
    const a = JSON.stringify(await spam());
    await page.waitForTimeout(1000);
    const b = JSON.stringify(await spam());
    if (a !== b) fail(`${what}: released, the setpoints went on from ${a} to ${b}`);
  };

  // Arrow key held: the view turns right, the scene slides left; released, the pose holds.
  const target = await watched();
  if (!target) fail("nothing in view to watch");
  const before = await spam();
  await page.locator("#view").hover();
  await page.keyboard.down("ArrowRight");
  await page.waitForFunction(() => window.softarm.state.servo.jogging, null, { timeout: 3000 }).catch(() => fail("ArrowRight did not start a jog"));
  await page.waitForTimeout(1200);
  await page.keyboard.up("ArrowRight");
  await holds("ArrowRight");
  await page.waitForTimeout(800); // the arm settles on the held pressures
  const moved = (await pixelOf(target.name))[0] - target.pixel[0];
  if (!(moved < -20)) fail(`a jog to the right moved ${target.name} by ${moved.toFixed(1)} px (from ${JSON.stringify(before)} to ${JSON.stringify(await spam())})`);

  // WASD: "w" turns the view up.
  const beforeW = JSON.stringify(await spam());
  await page.keyboard.down("w");
  await page.waitForTimeout(700);
  await page.keyboard.up("w");
  await holds("w");
  if (JSON.stringify(await spam()) === beforeW) fail("w did not jog");

  // A gamepad: the Gamepad API, given a virtual pad whose stick is pushed down, then let go.
  await page.evaluate(() => {
    window.virtualPad = { id: "virtual pad", connected: true, axes: [0, 0.9, 0, 0], buttons: [] };
    navigator.getGamepads = () => [window.virtualPad];
  });
  await page.waitForFunction(() => window.softarm.state.servo.jogging && window.softarm.jog.gamepad === "virtual pad", null, { timeout: 3000 }).catch(() => fail("the gamepad's stick did not jog"));
  await page.waitForTimeout(600);
  await page.evaluate(() => (window.virtualPad.axes = [0.05, -0.05, 0, 0])); // inside the dead zone
  await holds("gamepad");

  // Keys typed into a field are the field's.
  const sent = await page.evaluate(() => window.softarm.jog.sent);
  await page.focus("#goto-x");
  await page.keyboard.press("ArrowUp");
  await page.keyboard.type("ws");
  if ((await page.evaluate(() => window.softarm.jog.sent)) !== sent) fail("typing in a field jogged the arm");
  await page.fill("#goto-x", "");

  // Settings: open the panel, change a gain and the jog speed live, see a bad value named.
  await page.click("#settings-panel summary");
  await page.waitForSelector('[data-key="servo.gain_at_zero"]', { timeout: 5000 });
  await page.fill('[data-key="servo.gain_at_zero"]', "0.85");
  await page.fill('[data-key="console.jog_px_s"]', "90");
  await page.selectOption('[data-key="servo.tracker"]', "kcf");
  await page.click("#settings-apply");
  await page.waitForFunction(() => document.getElementById("events").textContent.startsWith("settings applied") || window.softarm.events.some((e) => e.includes("settings: console.jog_px_s = 90")), null, { timeout: 5000 }).catch(async () => fail(`applying settings said "${await page.textContent("#events")}"`));
  const live = await rest("/settings");
  if (live.servo.gain_at_zero !== 0.85 || live.console.jog_px_s !== 90 || live.servo.tracker !== "kcf") fail(`the settings are ${JSON.stringify(live)}`);
  await page.fill('[data-key="servo.max_step_pa"]', "-3");
  await page.click("#settings-apply");
  await page.waitForFunction(() => document.getElementById("events").textContent.includes("servo.max_step_pa"), null, { timeout: 5000 }).catch(async () => fail(`a bad value said "${await page.textContent("#events")}"`));
  if (!(await page.getAttribute('[data-key="servo.max_step_pa"]', "class")).includes("invalid")) fail("the bad field is not marked");
  if ((await rest("/settings")).servo.max_step_pa <= 0) fail("a refused value was applied");
  await page.click("#settings-save");
  await page.waitForFunction(() => document.getElementById("events").textContent.includes("settings saved to"), null, { timeout: 5000 }).catch(async () => fail(`saving said "${await page.textContent("#events")}"`));
  // The new jog speed is the one a jog now asks for.
  const asked = await rest("/jog", "POST", { direction: [-1, 0] });
  await rest("/jog", "POST", { direction: [0, 0] });
  if (!asked.velocity_px_s || asked.velocity_px_s[0] !== -90) fail(`after the change a jog asks for ${JSON.stringify(asked)}`);

  // The 3D view: drawn with WebGL, updated from the state, its tip where the model's is.
  await page.waitForFunction(() => window.softarm.arm3d && window.softarm.arm3d.updates > 5, null, { timeout: 5000 }).catch(async () => fail(`the 3D view did not update: ${JSON.stringify(await page.evaluate(() => window.softarm.arm3d))}`));
  const [drawnTip, modelTip] = await page.evaluate(() => [window.softarm.arm3d.tip, window.softarm.arm3d.modelTip]);
  // Without a GPU (Chromium's SwiftShader here) the view draws at 5 Hz, and says so.
  const { renderer, software } = await page.evaluate(() => window.softarm.arm3d);
  if (software !== /swiftshader|llvmpipe|softpipe|software/i.test(renderer)) fail(`the renderer "${renderer}" was taken for ${software ? "software" : "a GPU"}`);
  if (software && !(await page.isVisible("#arm3d .note"))) fail(`software WebGL ("${renderer}") is not said on the 3D view`);
  if (Math.hypot(...drawnTip.map((v, i) => v - modelTip[i])) > 0.003) fail(`the 3D tip ${JSON.stringify(drawnTip)} is not the model's ${JSON.stringify(modelTip)}`);
  const colours = await page.evaluate(() => {
    const c = document.querySelector("#arm3d canvas");
    const probe = document.createElement("canvas");
    probe.width = 64;
    probe.height = 32;
    const g = probe.getContext("2d");
    g.drawImage(c, 0, 0, 64, 32);
    const d = g.getImageData(0, 0, 64, 32).data;
    const seen = new Set();
    for (let i = 0; i < d.length; i += 4) seen.add(`${d[i] >> 4},${d[i + 1] >> 4},${d[i + 2] >> 4}`);
    return seen.size;
  });
  if (colours < 6) fail(`the 3D view is blank (${colours} colours)`);

  // Recordings: the live file listed; a note goes into it; it downloads through a link; and it
  // opens in rerun's web viewer, served by the console, which fetches it.
  await page.click("#recordings-panel summary");
  await page.waitForSelector("#recordings-list .recording .pill.busy", { timeout: 5000 }).catch(() => fail("the live recording is not listed"));
  const liveName = await page.getAttribute("#recordings-list .recording", "data-name");
  await page.fill("#note", "browser note: checked the jog");
  await page.click("#note-add");
  await page.waitForFunction(() => window.softarm.events.some((e) => e.includes("operator note: browser note: checked the jog")), null, { timeout: 5000 }).catch(async () => fail(`the note said "${await page.textContent("#events")}"`));
  const [download] = await Promise.all([page.waitForEvent("download", { timeout: 10000 }), page.click(`.recording[data-name="${liveName}"] .download`)]);
  const saved = `${shot}.rrd`;
  await download.saveAs(saved);
  const { readFileSync, unlinkSync } = await import("node:fs");
  const head = readFileSync(saved).subarray(0, 4).toString();
  unlinkSync(saved);
  if (head !== "RRF2") fail(`the download starts with ${JSON.stringify(head)}, not a rerun file`);
  const [popup] = await Promise.all([page.context().waitForEvent("page", { timeout: 10000 }), page.click(`.recording[data-name="${liveName}"] .open`)]);
  const fetched = await popup.waitForResponse((r) => r.url().includes("/files/") && r.url().endsWith(liveName), { timeout: 60000 }).catch(() => null);
  if (!fetched || fetched.status() !== 200) fail(`the web viewer did not fetch the recording (${fetched && fetched.status()})`);
  await popup.waitForTimeout(3000); // the viewer loads its 41 MB wasm and the file
  // A picture of the viewer when the software renderer gives one in time (it may not: the
  // check above is that the viewer was served and fetched the file).
  const viewerShot = await popup.screenshot({ path: shot.replace(/\.png$/, "-viewer.png"), timeout: 20000 }).then(() => "saved", (e) => `not taken: ${e.message.split("\n")[0]}`);
  console.log(`web viewer screenshot: ${viewerShot}`);
  await popup.close();

  if (errors.length) fail(`page errors: ${errors.join("; ")}`);
  await page.screenshot({ path: shot, fullPage: true });
  console.log(`browser test: ok (a jog to the right moved ${target.name} ${moved.toFixed(1)} px; screenshot ${shot})`);
} finally {
  await browser.close();
}
