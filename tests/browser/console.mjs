// Browser test of the console page, driven by playwright-core on Debian's Chromium:
// the page shows frames, a click on the red target servos it to the centre (settled), a
// second viewer sees the same state, Calibrate asks for the pose held now (the server's rule), and
// Esc e-stops. Saves a screenshot.
//   node tests/browser/console.mjs http://127.0.0.1:PORT TOKEN SCREENSHOT.png
import { chromium } from "playwright-core";

const [url, token, shot] = process.argv.slice(2);
if (!url || !token || !shot) {
  console.error("usage: console.mjs URL TOKEN SCREENSHOT");
  process.exit(2);
}
const fail = (msg) => {
  console.error(`browser test: ${msg}`);
  process.exit(1);
};

const browser = await chromium.launch({
  executablePath: "/usr/bin/chromium",
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"],
});
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 820 } });
  const errors = [];
  page.on("pageerror", (e) => errors.push(e.message));
  await page.goto(`${url}/?token=${token}`);
  const state = () => page.evaluate(() => window.softarm.state);

  // Frames arrive and keep arriving.
  await page.waitForFunction(() => window.softarm.frameSeq > 0, null, { timeout: 20000 });
  const first = await page.evaluate(() => window.softarm.frameSeq);
  await page.waitForFunction((s) => window.softarm.frameSeq > s + 10, first, { timeout: 20000 });

  // The servo is ready once the start-up calibration is done.
  await page.waitForFunction(() => {
    const s = window.softarm.state;
    return s && s.servo.jacobian_px_per_pa && !s.servo.calibrating;
  }, null, { timeout: 120000 });

  // Click on the red target where the scene says it is.
  const objects = await page.evaluate(async (t) => (await fetch("/api/sim/objects", { headers: { Authorization: `Bearer ${t}` } })).json(), token);
  const red = objects.find((o) => o.name === "red");
  if (!red || !red.pixel) fail("the red target is not in view");
  const box = await page.locator("#view").boundingBox();
  const [cw, ch] = await page.evaluate(() => [document.getElementById("view").width, document.getElementById("view").height]);
  await page.mouse.click(box.x + (red.pixel[0] * box.width) / cw, box.y + (red.pixel[1] * box.height) / ch);
  await page.waitForFunction(() => window.softarm.state && window.softarm.state.servo.state === "settled", null, { timeout: 30000 });
  const settled = await state();
  const [eu, ev] = settled.servo.error_px;
  if (Math.hypot(eu, ev) > 5) fail(`settled with an error of ${eu.toFixed(1)}, ${ev.toFixed(1)} px`);
  // The pill follows the state messages (20 Hz); the error may leave the settle band and come
  // back between two of them, so wait for it rather than read it once.
  await page.waitForFunction(() => document.getElementById("servo").textContent.includes("settled"), null, { timeout: 10000 }).catch(() => fail("the servo pill does not say settled"));

  // A second viewer sees the same target and state.
  const second = await browser.newPage();
  await second.goto(`${url}/?token=${token}`);
  await second.waitForFunction(() => window.softarm.state && window.softarm.frameSeq > 0, null, { timeout: 20000 });
  const other = await second.evaluate(() => window.softarm.state);
  if (other.servo.target_id !== settled.servo.target_id || other.mode !== settled.mode) {
    const events = await page.evaluate(() => window.softarm.events);
    fail(`the second viewer sees mode ${other.mode}, faults ${JSON.stringify(other.faults)}, servo ${JSON.stringify(other.servo)}; the first saw mode ${settled.mode}, servo ${JSON.stringify(settled.servo)}; events: ${events.join(" | ")}`);
  }

  await page.waitForTimeout(1500); // let the charts fill in
  await page.screenshot({ path: shot });

  // With the arm bent by the servo, Calibrate calibrates around the pose it holds.
  const before = await state();
  const held = before.setpoint_pa.spam;
  if (Math.max(...held) <= 3000) fail(`the arm is not bent after the servo: sPAMs at ${held}`);
  const [request] = await Promise.all([
    page.waitForRequest((r) => r.url().endsWith("/api/calibrate") && r.method() === "POST", { timeout: 5000 }),
    page.click("#calibrate"),
  ]);
  const sent = request.postDataJSON();
  if (!sent || sent.around !== "current") fail(`Calibrate sent ${request.postData()}, not {"around": "current"}`);
  await page.waitForFunction(() => window.softarm.state && window.softarm.state.servo.calibrating, null, { timeout: 10000 });
  await page.waitForFunction(() => {
    const s = window.softarm.state;
    return s && !s.servo.calibrating && s.servo.jacobian_px_per_pa;
  }, null, { timeout: 90000 });
  const recalibrated = await state();
  // The server calibrated around the sPAMs the arm held.
  const said = (await page.evaluate(() => window.softarm.events)).filter((e) => e.includes("calibrating the image Jacobian around")).pop() || "";
  const around = (said.match(/\[([^\]]*)\]/) || [, ""])[1].split(",").map(Number);
  if (around.length !== 3 || around.some((p, i) => Math.abs(p - Math.max(held[i], 1500)) > 500)) fail(`the server calibrated around "${said}" with the sPAMs at ${held}`);
  if (JSON.stringify(recalibrated.servo.jacobian_px_per_pa) === JSON.stringify(before.servo.jacobian_px_per_pa)) fail("Calibrate did not change the Jacobian");

  // Esc is the e-stop, and the banner says so.
  await page.keyboard.press("Escape");
  await page.waitForFunction(() => window.softarm.state && window.softarm.state.mode === "estop", null, { timeout: 5000 });
  await page.waitForSelector("#faults:not([hidden])", { timeout: 5000 });
  if (errors.length) fail(`page errors: ${errors.join("; ")}`);
  console.log(`browser test: ok (settled at ${eu.toFixed(1)}, ${ev.toFixed(1)} px; screenshot ${shot})`);
} finally {
  await browser.close();
}
