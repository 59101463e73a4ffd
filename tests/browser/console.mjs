// Browser test of the console page, driven by playwright-core on Debian's Chromium:
// the page shows frames, a click on the red target servos it to the centre (settled), a
// second viewer sees the same state, a page with the viewer token is read-only, "Take control"
// takes the lease (the other pages show who holds it, and the page's REST calls carry it),
// Calibrate asks for the pose held now (the server's rule), the payload limit shows by the
// gripper and a typed load goes with the vacuum, Go to moves the tip through the IK, a named pose is saved, gone back to and
// deleted, and Esc e-stops. Saves a screenshot.
// The page logs in with the one-time URL the console printed (spent once, gone from the
// address), or with a typed token; the viewer logs out at the end.
//   node tests/browser/console.mjs http://127.0.0.1:PORT TOKEN SCREENSHOT.png VIEWER_TOKEN LOGIN_URL
import { args, fail, launch, login, watch } from "./chromium.mjs";

const [url, token, shot, viewerToken, loginUrl] = args("console.mjs URL TOKEN SCREENSHOT VIEWER_TOKEN LOGIN_URL");

const browser = await launch();
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 820 } });
  const errors = [];
  watch(page, errors);
  // The printed login URL: the page spends its code for a session and drops it from its
  // address; neither the token nor the code is kept anywhere a script can read.
  await page.goto(loginUrl);
  await page.waitForFunction(() => window.softarm.role === "operator", null, { timeout: 30000 }).catch(async () => fail(`the login URL did not log the page in: ${await page.textContent("#login-error")}`));
  if (page.url() !== `${url}/`) fail(`after the login the page's address is ${page.url()}`);
  const kept = await page.evaluate(() => JSON.stringify({ ...localStorage }) + document.cookie);
  if (kept.includes(token) || kept.includes(loginUrl.split("#login=")[1])) fail(`the page keeps its credentials where a script reads them: ${kept}`);
  const state = () => page.evaluate(() => window.softarm.state);
  // What a page was doing, for a failure message: its websocket's round trip, its control
  // pill and lease, and what its 3D view costs.
  // What the console was doing, for a failure message: its mode, faults and servo, and the
  // page's last events (a servo that ended "lost" says so there).
  const why = async (p = page) => JSON.stringify(await p.evaluate(() => {
    const s = window.softarm.state;
    return { frame_seq: window.softarm.frameSeq, mode: s && s.mode, faults: s && s.faults, servo: s && s.servo, events: (window.softarm.events || []).slice(-8) };
  }));
  const lag = async (p) => JSON.stringify(await p.evaluate(() => ({ rtt_ms: window.softarm.rttMs, pill: document.getElementById("control").textContent, control: window.softarm.control, arm3d: window.softarm.arm3d && { renderer: window.softarm.arm3d.renderer, draw_ms: window.softarm.arm3d.drawMs } })));

  // Frames arrive and keep arriving.
  await page.waitForFunction(() => window.softarm.frameSeq > 0, null, { timeout: 20000 }).catch(async () => fail(`no frame reached the page: ${await why()}`));
  const first = await page.evaluate(() => window.softarm.frameSeq);
  await page.waitForFunction((s) => window.softarm.frameSeq > s + 10, first, { timeout: 20000 }).catch(async () => fail(`frames stopped after ${first}: ${await why()}`));

  // The servo is ready once the start-up calibration is done.
  await page.waitForFunction(() => {
    const s = window.softarm.state;
    return s && s.servo.jacobian_px_per_pa && !s.servo.calibrating;
  }, null, { timeout: 120000 }).catch(async () => fail(`the start-up calibration did not end: ${await why()}`));

  // Click on the red target where the scene says it is.
  const objects = await page.evaluate(async (t) => (await fetch("/api/sim/objects", { headers: { Authorization: `Bearer ${t}` } })).json(), token);
  const red = objects.find((o) => o.name === "red");
  if (!red || !red.pixel) fail("the red target is not in view");
  const box = await page.locator("#view").boundingBox();
  const [cw, ch] = await page.evaluate(() => [document.getElementById("view").width, document.getElementById("view").height]);
  await page.mouse.click(box.x + (red.pixel[0] * box.width) / cw, box.y + (red.pixel[1] * box.height) / ch);
  await page.waitForFunction(() => window.softarm.state && window.softarm.state.servo.state === "settled", null, { timeout: 30000 }).catch(async () => fail(`the click on red (${red.pixel}) did not settle in 30 s: ${await why()}`));
  const settled = await state();
  const [eu, ev] = settled.servo.error_px;
  if (Math.hypot(eu, ev) > 5) fail(`settled with an error of ${eu.toFixed(1)}, ${ev.toFixed(1)} px`);
  // The pill follows the state messages (20 Hz); the error may leave the settle band and come
  // back between two of them, so wait for it rather than read it once.
  await page.waitForFunction(() => document.getElementById("servo").textContent.includes("settled"), null, { timeout: 10000 }).catch(() => fail("the servo pill does not say settled"));

  // A second viewer sees the same target and state.
  const second = await browser.newPage();
  watch(second, errors);
  // The login URL again: its code is spent, so the page asks for the token instead.
  await second.goto(loginUrl);
  await second.waitForSelector("#login", { state: "visible", timeout: 30000 }).catch(async () => fail(`a spent login code did not bring up the login form: ${await why(second)}`));
  if (!(await second.textContent("#login-error")).includes("used")) fail(`a spent login code said "${await second.textContent("#login-error")}"`);
  await login(second, url, token);
  await second.waitForFunction(() => window.softarm.state && window.softarm.frameSeq > 0, null, { timeout: 20000 }).catch(async () => fail(`the second viewer got no state or frame: ${await why(second)}`));
  const other = await second.evaluate(() => window.softarm.state);
  if (other.servo.target_id !== settled.servo.target_id || other.mode !== settled.mode) {
    const events = await page.evaluate(() => window.softarm.events);
    fail(`the second viewer sees mode ${other.mode}, faults ${JSON.stringify(other.faults)}, servo ${JSON.stringify(other.servo)}; the first saw mode ${settled.mode}, servo ${JSON.stringify(settled.servo)}; events: ${events.join(" | ")}`);
  }

  // A page with the viewer token watches, read-only: no sliders, no Take control, and a
  // click on the video sends nothing.
  const viewer = await browser.newPage();
  watch(viewer, errors);
  await login(viewer, url, viewerToken);
  await viewer.waitForFunction(() => window.softarm.role === "viewer" && window.softarm.frameSeq > 0, null, { timeout: 20000 }).catch(async () => fail(`the viewer's page did not log in and show video: ${await why(viewer)}`));
  if (await viewer.isVisible("#take-control")) fail("the viewer's page offers Take control");
  if (await viewer.isVisible("#sliders input")) fail("the viewer's page shows the pressure sliders");
  if (!(await viewer.isVisible("#estop"))) fail("the viewer's page has no e-stop");
  const vbox = await viewer.locator("#view").boundingBox();
  const sentByViewer = [];
  await viewer.evaluate(() => {
    const ws = window.softarm.ws;
    const original = ws.send.bind(ws);
    window.sentMessages = [];
    ws.send = (m) => {
      window.sentMessages.push(m);
      original(m);
    };
  });
  await viewer.mouse.click(vbox.x + vbox.width / 4, vbox.y + vbox.height / 4);
  sentByViewer.push(...(await viewer.evaluate(() => window.sentMessages.filter((m) => !m.includes('"ping"') && !m.includes('"frame_ack"')))));
  if (sentByViewer.length) fail(`the viewer's click sent ${sentByViewer.join(", ")}`);
  if (!(await viewer.textContent("#control")).includes("viewing")) fail(`the viewer's control pill says ${await viewer.textContent("#control")}`);

  // Take control on the first page: the others show who holds it, and the second operator
  // page's controls are disabled.
  await page.click("#take-control");
  await page.waitForFunction(() => window.softarm.control.yours && document.getElementById("control").textContent === "you have control", null, { timeout: 15000 }).catch(async () => fail(`Take control did not reach the page: ${await lag(page)}`));
  await second.waitForFunction(() => document.getElementById("control").textContent.includes("console page has control"), null, { timeout: 10000, polling: 250 }).catch(() => fail("the second page does not show the holder"));
  if (!(await second.isDisabled("#calibrate"))) fail("the second page may calibrate while the first holds control");
  await viewer.waitForFunction(() => document.getElementById("control").textContent.includes("console page has control"), null, { timeout: 10000, polling: 250 }).catch(() => fail("the viewer's page does not show the holder"));

  await page.waitForTimeout(1500); // let the charts fill in
  await page.screenshot({ path: shot });

  // With the arm bent by the servo, Calibrate calibrates around the pose it holds.
  const before = await state();
  const held = before.setpoint_pa.spam;
  // Bent, that is, told apart from the rest pose (sPAMs at the servo's 1.5 kPa floor) by twice
  // the 500 Pa that the check below allows.
  if (!(Math.max(...held) - 1500 > 1000)) fail(`the arm is not bent after the servo: sPAMs at ${JSON.stringify(held)} (mode ${before.mode}, servo ${JSON.stringify(before.servo)}); events: ${(await page.evaluate(() => window.softarm.events)).slice(-8).join(" | ")}`);
  const [request] = await Promise.all([
    page.waitForRequest((r) => r.url().endsWith("/api/calibrate") && r.method() === "POST", { timeout: 15000 }),
    page.click("#calibrate"),
  ]);
  const sent = request.postDataJSON();
  if (!sent || sent.around !== "current") fail(`Calibrate sent ${request.postData()}, not {"around": "current"}`);
  await page.waitForFunction(() => window.softarm.state && window.softarm.state.servo.calibrating, null, { timeout: 10000 }).catch(async () => fail(`Calibrate did not start a calibration: ${await why()}`));
  await page.waitForFunction(() => {
    const s = window.softarm.state;
    return s && !s.servo.calibrating && s.servo.jacobian_px_per_pa;
  }, null, { timeout: 90000 }).catch(async () => fail(`the calibration around the held pose did not end: ${await why()}`));
  const recalibrated = await state();
  // The server calibrated around the sPAMs the arm held.
  const said = (await page.evaluate(() => window.softarm.events)).filter((e) => e.includes("calibrating the image Jacobian around")).pop() || "";
  const around = (said.match(/\[([^\]]*)\]/) || [, ""])[1].split(",").map(Number);
  if (around.length !== 3 || around.some((p, i) => Math.abs(p - Math.max(held[i], 1500)) > 500)) fail(`the server calibrated around "${said}" with the sPAMs at ${held}`);
  if (JSON.stringify(recalibrated.servo.jacobian_px_per_pa) === JSON.stringify(before.servo.jacobian_px_per_pa)) fail("Calibrate did not change the Jacobian");
  // That calibration went over REST while the page held control: it presented the lease.
  if (!request.headers()["x-softarm-lease"]) fail("the page's REST call did not present its lease");
  // Release control: the lease is free again for everyone.
  await page.click("#take-control");
  await second.waitForFunction(() => document.getElementById("control").textContent === "control: free", null, { timeout: 10000, polling: 250 }).catch(async () => fail(`releasing control did not reach the second page: it says "${await second.textContent("#control")}", the first "${await page.textContent("#control")}" (${JSON.stringify(await page.evaluate(() => window.softarm.control))}); events: ${(await page.evaluate(() => window.softarm.events)).slice(-5).join(" | ")}`));

  // The payload limit shows by the gripper, and a load typed in goes with the vacuum command.
  // (The limit follows the measured backbone pressure: compare the text with the state it was drawn from.)
  await page.waitForFunction(() => {
    const limit = window.softarm.state.gripper.payload_limit_kg;
    const shown = parseFloat((document.getElementById("payload").textContent.match(/payload limit (\d+) g/) || [, "NaN"])[1]);
    return Math.abs(shown - 1000 * limit) <= 1 && limit > 0.09 && limit < 0.12;
  }, null, { timeout: 15000 }).catch(async () => fail(`the page shows "${await page.textContent("#payload")}" for a limit of ${(await state()).gripper.payload_limit_kg} kg`));
  await page.fill("#load", "250");
  await page.check("#vacuum");
  await page.waitForFunction(() => window.softarm.state && window.softarm.state.gripper.vacuum && window.softarm.state.gripper.load_kg === 0.25, null, { timeout: 15000 }).catch(() => fail("the declared load did not reach the console"));
  await page.uncheck("#vacuum");
  await page.waitForFunction(() => window.softarm.state && !window.softarm.state.gripper.vacuum && window.softarm.state.gripper.load_kg === null, null, { timeout: 15000 }).catch(() => fail("releasing the vacuum did not forget the load"));

  // Go to a tip position through the IK: the setpoints become the answer's, and the model's
  // tip reaches the target; an unreachable one is said on the page and changes nothing.
  await page.fill("#goto-x", "12");
  await page.fill("#goto-y", "6");
  await page.fill("#goto-z", "37.5");
  const [gotoResponse] = await Promise.all([page.waitForResponse((r) => r.url().endsWith("/api/goto"), { timeout: 10000 }), page.click("#goto-go")]);
  const went = await gotoResponse.json();
  if (gotoResponse.status() !== 200) fail(`goto answered ${gotoResponse.status()}: ${JSON.stringify(went)}`);
  await page.waitForFunction((want) => {
    const s = window.softarm.state;
    return s && want.every((p, i) => Math.abs(s.setpoint_pa.spam[i] - p) < 1);
  }, went.spam_pa, { timeout: 15000 }).catch(() => fail("the goto's pressures did not become the setpoints"));
  await page.waitForFunction(() => {
    const t = window.softarm.state.tip_m;
    return Math.hypot(t[0] - 0.12, t[1] - 0.06, t[2] - 0.375) < 0.01;
  }, null, { timeout: 15000 }).catch(async () => fail(`the model's tip went to ${JSON.stringify((await state()).tip_m)}, not (0.12, 0.06, 0.375)`));
  const heldAfterGoto = (await state()).setpoint_pa.spam;
  await page.fill("#goto-x", "40");
  await page.fill("#goto-z", "5");
  await page.click("#goto-go");
  await page.waitForFunction(() => document.getElementById("events").textContent.includes("unreachable"), null, { timeout: 15000 }).catch(async () => fail(`an unreachable goto said "${await page.textContent("#events")}"`));
  if (JSON.stringify((await state()).setpoint_pa.spam) !== JSON.stringify(heldAfterGoto)) fail("an unreachable goto changed the setpoints");

  // Save the pose held now under a name, move away, and go back to it from the list.
  const poseHeld = (await state()).setpoint_pa;
  await page.fill("#pose-name", "browser_pose");
  await page.click("#pose-save button");
  await page.waitForFunction(() => [...document.querySelectorAll("#pose-list option")].some((o) => o.value === "browser_pose"), null, { timeout: 15000 }).catch(() => fail("the saved pose is not in the list"));
  await page.fill("#goto-x", "-12.9");
  await page.fill("#goto-y", "-6.9");
  await page.fill("#goto-z", "36.7");
  const [away] = await Promise.all([page.waitForResponse((r) => r.url().endsWith("/api/goto"), { timeout: 10000 }), page.click("#goto-go")]);
  if (away.status() !== 200) fail(`the second goto answered ${away.status()}: ${await away.text()}`);
  await page.waitForFunction((h) => JSON.stringify(window.softarm.state.setpoint_pa.spam) !== JSON.stringify(h.spam), poseHeld, { timeout: 15000 }).catch(async () => fail(`the second goto did not move the setpoints from ${JSON.stringify(poseHeld)}: ${await away.text()}`));
  await page.selectOption("#pose-list", "browser_pose");
  await page.click("#pose-go");
  await page.waitForFunction((h) => {
    const sp = window.softarm.state.setpoint_pa;
    return Math.abs(sp.backbone - h.backbone) < 1 && sp.spam.every((p, i) => Math.abs(p - h.spam[i]) < 1);
  }, poseHeld, { timeout: 15000 }).catch(async () => fail(`going to the pose set ${JSON.stringify((await state()).setpoint_pa)}, not ${JSON.stringify(poseHeld)}`));
  await page.click("#pose-delete");
  await page.waitForFunction(() => ![...document.querySelectorAll("#pose-list option")].some((o) => o.value === "browser_pose"), null, { timeout: 15000 }).catch(() => fail("the deleted pose is still listed"));

  // Esc is the e-stop, and the banner says so.
  await page.keyboard.press("Escape");
  await page.waitForFunction(() => window.softarm.state && window.softarm.state.mode === "estop", null, { timeout: 15000 }).catch(async () => fail(`Esc did not e-stop: ${await why()}`));
  await page.waitForSelector("#faults:not([hidden])", { timeout: 15000 }).catch(async () => fail(`the e-stop shows no banner: ${await why()}`));
  // Log out (the viewer): the page asks for a login again, and its cookie opens nothing.
  await viewer.click("#logout");
  await viewer.waitForSelector("#login", { state: "visible", timeout: 15000 }).catch(async () => fail(`Log out did not bring back the login form: ${await why(viewer)}`));
  const after = await viewer.evaluate(async () => (await fetch("/api/session")).status);
  if (after !== 401) fail(`after Log out the viewer's session answers ${after}`);
  if (errors.length) fail(`page errors: ${errors.join("; ")}`);
  console.log(`browser test: ok (settled at ${eu.toFixed(1)}, ${ev.toFixed(1)} px; screenshot ${shot})`);
} finally {
  await browser.close();
}
