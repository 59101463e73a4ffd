// What the browser tests share: Debian's Chromium through playwright-core, headless, and the
// one-line failure that ends a test.
import { chromium } from "playwright-core";

export const fail = (msg) => {
  console.error(`browser test: ${msg}`);
  process.exit(1);
};

/// Chromium with the flags every test needs, and `extra` ones. The page the test is not driving
/// is not throttled as a background page: its timers and animation frames keep running, as the
/// second operator's would on their own screen (playwright waits on animation frames to click).
export const launch = (extra = []) =>
  chromium.launch({
    executablePath: "/usr/bin/chromium",
    args: ["--headless", "--no-sandbox", "--disable-gpu", ...extra, "--disable-background-networking", "--disable-background-timer-throttling", "--disable-renderer-backgrounding", "--disable-backgrounding-occluded-windows", "--disable-component-update", "--disable-sync", "--no-first-run"],
  });
