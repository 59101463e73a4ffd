// Browser test of the control lease's renewal, on a console whose server.lease_timeout_s is
// short (the test's config says how short; the page is told it): a page that holds control
// keeps it for as long as its operator uses it, and lets it lapse when its tab is hidden or its
// operator leaves it alone. The server's pings, which the page answers all along, renew nothing.
//   node tests/browser/lease.mjs http://127.0.0.1:PORT TOKEN TIMEOUT_S
import { args, fail, launch, login, watch } from "./chromium.mjs";

const [url, token, timeoutArg] = args("lease.mjs URL TOKEN TIMEOUT_S");
const timeoutS = Number(timeoutArg);
if (!(timeoutS > 0)) fail(`the lease's timeout must be a positive number of seconds, not ${timeoutArg}`);

const browser = await launch();
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 820 } });
  const errors = [];
  watch(page, errors);
  await login(page, url, token);
  const control = () => page.evaluate(() => ({ ...window.softarm.control, pill: document.getElementById("control").textContent }));
  const take = async (what) => {
    await page.click("#take-control");
    await page.waitForFunction(() => window.softarm.control.yours, null, { timeout: 15000 }).catch(async () => fail(`${what}: Take control did not reach the page: ${JSON.stringify(await control())}`));
  };
  // Lapsed: the page says the control is free again (the server told every page).
  const lapses = (what) =>
    page
      .waitForFunction(() => !window.softarm.control.yours && document.getElementById("control").textContent === "control: free", null, { timeout: (2 * timeoutS + 5) * 1000, polling: 100 })
      .catch(async () => fail(`${what}: the page kept control: ${JSON.stringify(await control())}`));
  // The operator's hand on the mouse, every 300 ms for `seconds`; `check` after each move, and
  // the hand stops early when it answers true.
  const use = async (seconds, check = async () => false) => {
    const until = Date.now() + seconds * 1000;
    for (let x = 300; Date.now() < until; x = x === 300 ? 340 : 300) {
      await page.mouse.move(x, 700);
      await page.waitForTimeout(300);
      if (await check()) return;
    }
  };

  await page.waitForFunction(() => window.softarm.role === "operator", null, { timeout: 20000 });
  await take("first");
  const told = (await control()).timeoutS;
  if (told !== timeoutS) fail(`the page was told a lease of ${told} s, the console's is ${timeoutS} s`);

  // Used for three timeouts: the page keeps control all along.
  await use(3 * timeoutS, async () => {
    const c = await control();
    if (!c.yours) fail(`the page lost control while its operator used it: ${JSON.stringify(c)}`);
    return false;
  });

  // Its tab hidden (the operator switched to another), the mouse still moving: it lapses.
  await page.evaluate(() => {
    Object.defineProperty(document, "visibilityState", { get: () => "hidden", configurable: true });
    document.dispatchEvent(new Event("visibilitychange"));
  });
  await use(2 * timeoutS + 5, async () => !(await control()).yours);
  await lapses("hidden");
  await page.evaluate(() => {
    delete document.visibilityState;
    document.dispatchEvent(new Event("visibilitychange"));
  });

  // Visible again and taken again, then left alone: it lapses.
  await take("again");
  await lapses("idle");

  if (errors.length) fail(`the page reported: ${errors.join(" | ")}`);
  console.log(`lease: kept for ${3 * timeoutS} s of use, lapsed hidden and idle (timeout ${timeoutS} s)`);
} finally {
  await browser.close();
}
