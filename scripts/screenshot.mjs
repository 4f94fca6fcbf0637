// Screenshot of the Rerun web viewer, headless (the figures of docs/rerun.md).
// Usage: node scripts/screenshot.mjs URL OUT.png [WAIT_SECONDS] [WIDTHxHEIGHT]
// Run through scripts/screenshot, which starts the viewer and installs this
// script's one dependency (playwright-core) into .tools/node.
import { createRequire } from "node:module";
const require = createRequire(import.meta.url);
const { chromium } = require(process.env.PLAYWRIGHT_CORE ?? "playwright-core");

const [url, out, wait = "40", size = "1600x1000"] = process.argv.slice(2);
const [width, height] = size.split("x").map(Number);
const browser = await chromium.launch({
  executablePath: "/usr/bin/chromium",
  args: [
    "--no-sandbox", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync",
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
  ],
});
const page = await browser.newPage({ viewport: { width, height } });
await page.goto(url);
await page.waitForTimeout(Number(wait) * 1000);
await page.screenshot({ path: out });
await browser.close();
