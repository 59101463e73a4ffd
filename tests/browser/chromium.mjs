// What the browser tests share: Debian's Chromium through playwright-core, headless, and the
// one-line failure that ends a test.
import { chromium } from "playwright-core";

export const fail = (msg) => {
  console.error(`browser test: ${msg}`);
  process.exit(1);
};

/// Chromium with the flags every test needs, and `extra` ones.
export const launch = (extra = []) =>
  chromium.launch({
    executablePath: "/usr/bin/chromium",
    args: ["--headless", "--no-sandbox", "--disable-gpu", ...extra, "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"],
  });
