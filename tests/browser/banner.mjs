// Watches the console page's fault banner in Chromium (playwright-core) for `softarm bench
// faults --browser`: prints "ready" once the page shows video, then one line per banner text
// it shows, until it is killed or its stdin closes (at most an hour).
//   node tests/browser/banner.mjs http://127.0.0.1:PORT TOKEN
import { chromium } from "playwright-core";
import { login } from "./chromium.mjs";

const [url, token] = process.argv.slice(2);
if (!url || !token) {
  console.error("usage: banner.mjs URL TOKEN");
  process.exit(2);
}
const browser = await chromium.launch({
  executablePath: "/usr/bin/chromium",
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-background-timer-throttling", "--disable-renderer-backgrounding", "--disable-backgrounding-occluded-windows", "--disable-component-update", "--disable-sync", "--no-first-run"],
});
const page = await browser.newPage({ viewport: { width: 1280, height: 820 } });
await login(page, url, token);
await page.waitForFunction(() => window.softarm && window.softarm.frameSeq > 0, null, { timeout: 60000 });
// The page reports each banner change itself, so that none is missed between polls.
await page.exposeFunction("reportBanner", (text) => console.log(`banner: ${text}`));
await page.evaluate(() => {
  const banner = document.getElementById("faults");
  const report = () => window.reportBanner(banner.hidden ? "" : banner.textContent);
  new MutationObserver(report).observe(banner, { attributes: true, childList: true, characterData: true, subtree: true });
});
console.log("ready");
// Until the campaign is done with it: it kills this process, or its end of stdin closes. A
// campaign with the pick and place phase runs 15-20 minutes, so no shorter timer; the hour is
// only a bound for a parent that died without closing the pipe.
const done = async () => {
  await browser.close();
  process.exit(0);
};
process.stdin.on("end", done);
process.stdin.resume();
setTimeout(done, 3600000);
