// Scalp show-through of GLBs in headless Debian Chromium (tests/browser/showthrough.html), driven by playwright-core.
//   node tests/browser/showthrough.mjs URL OUT_DIR
// URL is the page with ?jobs=...; writes OUT_DIR/showthrough.json (per job and view: |C|, show-through, IoU).
import { join } from "node:path";

import { drive } from "./chromium.mjs";

const [url, out] = process.argv.slice(2);
await drive(join(out, "showthrough.json"), { viewport: { width: 600, height: 600 } }, async (page, result) => {
  await page.goto(url);
  await page.waitForFunction(() => (window.result && window.result.done) || window.failed, null,
                             { timeout: 1800000, polling: 500 });
  result.results = await page.evaluate(() => window.result.results);
});
