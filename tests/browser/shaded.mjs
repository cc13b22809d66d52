// Shaded renders of GLBs in headless Debian Chromium (tests/browser/shaded.html), driven by playwright-core.
//   node tests/browser/shaded.mjs URL OUT_DIR
// URL is the page with ?jobs=...; writes OUT_DIR/shaded.json (per job and view a PNG data URL).
import { join } from "node:path";

import { drive } from "./chromium.mjs";

const [url, out] = process.argv.slice(2);
await drive(join(out, "shaded.json"), { viewport: { width: 800, height: 800 } }, async (page, result) => {
  await page.goto(url);
  await page.waitForFunction(() => (window.result && window.result.done) || window.failed, null,
                             { timeout: 1800000, polling: 500 });
  result.results = await page.evaluate(() => window.result.results);
});
