// What the browser tests share: Debian's Chromium through playwright-core, headless, and the
// one-line failure that ends a test.
import { chromium } from "playwright-core";

export const fail = (msg) => {
  console.error(`browser test: ${msg}`);
  process.exit(1);
};

/// The script's arguments, as `usage` names them ("script.mjs URL TOKEN ..."); with one
/// missing, the usage line and exit 2.
export const args = (usage) => {
  const wanted = usage.split(" ").length - 1;
  const given = process.argv.slice(2);
  if (given.length < wanted || given.slice(0, wanted).some((a) => !a)) {
    console.error(`usage: ${usage}`);
    process.exit(2);
  }
  return given;
};

/// Chromium with the flags every test needs, and `extra` ones. The page the test is not driving
/// is not throttled as a background page: its timers and animation frames keep running, as the
/// second operator's would on their own screen (playwright waits on animation frames to click).
export const launch = (extra = []) =>
  chromium.launch({
    executablePath: "/usr/bin/chromium",
    args: ["--headless", "--no-sandbox", "--disable-gpu", ...extra, "--disable-background-networking", "--disable-background-timer-throttling", "--disable-renderer-backgrounding", "--disable-backgrounding-occluded-windows", "--disable-component-update", "--disable-sync", "--no-first-run"],
  });

/// Collects into `errors` what a page throws and every Content-Security-Policy violation it
/// reports: the console's policy must allow all the page does.
export const watch = (page, errors) => {
  page.on("pageerror", (e) => errors.push(e.message));
  page.on("console", (m) => {
    if (m.text().includes("Content Security Policy")) errors.push(`CSP: ${m.text()}`);
  });
};

/// Logs `page` in at `url` as an operator who knows `token` does: the console's page at `/`
/// shows its login form (no session yet), the token typed into it. Resolves once the form is
/// gone (the page has its session cookie and connects).
export const login = async (page, url, token) => {
  await page.goto(`${url}/`);
  await page.waitForSelector("#login", { state: "visible", timeout: 30000 });
  await page.fill("#login-token", token);
  await page.click("#login-go");
  await page.waitForSelector("#login", { state: "hidden", timeout: 30000 }).catch(async () => fail(`the login form did not take the token: ${await page.textContent("#login-error")}`));
};
