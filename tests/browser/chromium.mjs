// Debian's Chromium, headless, as this machine needs it (no downloads: playwright-core + /usr/bin/chromium).
import { writeFileSync } from "node:fs";
import { createRequire } from "node:module";
import { join } from "node:path";
import { fileURLToPath } from "node:url";

const require = createRequire(join(fileURLToPath(import.meta.url), "..", "..", "..", "web", "package.json"));
const { chromium } = require("playwright-core");

export function launch() {
  return chromium.launch({
    executablePath: "/usr/bin/chromium",
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--disable-quic", "--no-first-run"],
  });
}

// One page in a fresh browser: ``body(page, result)`` fills ``result`` (console lines and page errors are
// collected into it); it is written to ``outFile`` as JSON whatever happens, and a failure exits 1.
export async function drive(outFile, pageOptions, body) {
  const browser = await launch();
  const result = { console: [], errors: [] };
  try {
    const page = await browser.newPage(pageOptions);
    page.on("console", (m) => result.console.push(`${m.type()}: ${m.text()}`));
    page.on("pageerror", (e) => result.errors.push(String(e)));
    await body(page, result);
  } catch (e) {
    result.failure = String(e && e.stack || e);
  } finally {
    await browser.close();
  }
  writeFileSync(outFile, JSON.stringify(result));
  if (result.failure) { console.error(result.failure); process.exit(1); }
}
