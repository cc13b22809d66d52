// A page on another origin tries to write to artcg serve's log (as any web page the user visits could).
//   node tests/browser/cross_origin.mjs EVIL_PAGE_URL TARGET_LOG_URL OUT.json
import { drive } from "./chromium.mjs";

const [pageUrl, target, out] = process.argv.slice(2);
await drive(out, {}, async (page, result) => {
  await page.goto(pageUrl);
  result.attempts = await page.evaluate(async (url) => {
    const body = JSON.stringify({ started: "t", seconds: 1, cursor_path: [[0, 0]], latent: [0, 0], pixel: [0, 0] });
    const tries = [
      { mode: "no-cors", headers: { "Content-Type": "text/plain" } },      // a "simple" request: no preflight
      { mode: "cors", headers: { "Content-Type": "application/json" } },    // needs a preflight the server never grants
      { mode: "cors", headers: { "Content-Type": "application/json", "X-Artcg-Token": "guess" } },
    ];
    const out = [];
    for (const t of tries) {
      try {
        const res = await fetch(url, { method: "POST", body, ...t });
        out.push({ mode: t.mode, status: res.status, type: res.type });
      } catch (e) {
        out.push({ mode: t.mode, error: String(e) });
      }
    }
    return out;
  }, target);
});
