// Open the built Lichtblick web app in Debian's headless Chromium, connected to a Foxglove WebSocket server
// (URL parameters ds=foxglove-websocket&ds.url=...), import a layout through the app's own
// Layouts -> "Import layout" button, wait, and take screenshots.
// Lichtblick v1.24.3 has no layoutUrl parameter, and its import uses window.showOpenFilePicker (the File
// System Access API), which headless Chromium cannot answer; an init script stands in for the OS file
// dialog and hands the app the layout file fetched from LAYOUT_URL: the app's import code
// (useLayoutTransfer -> parseAndInstallLayout) is the real one.
// usage (deploy/foxglove/screenshot.sh runs it): node shoot.mjs APP_URL WS_URL LAYOUT_URL OUT_PREFIX [WAIT_S]
//   writes OUT_PREFIX.png (sidebar closed) and OUT_PREFIX-alerts.png (the Alerts tab open)
import { chromium } from "playwright-core";

const [appUrl, wsUrl, layoutUrl, out, waitS = "12"] = process.argv.slice(2);
// a ws:// URL opens a Foxglove WebSocket connection; an http(s):// URL of an .mcap opens it as a remote file
const ds = wsUrl.startsWith("ws") ? "foxglove-websocket" : "remote-file";
const url = `${appUrl}/?ds=${ds}&ds.url=${encodeURIComponent(wsUrl)}`;

const browser = await chromium.launch({
  executablePath: "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--disable-dev-shm-usage", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"],
});
const context = await browser.newContext({ viewport: { width: 1600, height: 1000 }, deviceScaleFactor: 1 });
await context.addInitScript((layoutUrl) => {
  window.showOpenFilePicker = async () => {
    const text = await (await fetch(layoutUrl)).text();
    const name = layoutUrl.split("/").pop();
    return [{ kind: "file", name, getFile: async () => new File([text], name, { type: "application/json" }) }];
  };
}, layoutUrl);
const page = await context.newPage();
page.on("console", (m) => {
  const t = m.type();
  if (t === "error" || t === "warning") console.log(`[browser ${t}] ${m.text().slice(0, 400)}`);
});
page.on("pageerror", (e) => console.log(`[pageerror] ${e.message}`));
console.log(`opening ${url}`);
await page.goto(url, { waitUntil: "load", timeout: 120000 });
// the app may open a welcome / data-source dialog on first start; close any modal that is in the way
await page.waitForTimeout(5000);
for (let i = 0; i < 3; i++) {
  const dialog = page.locator('[role="dialog"]');
  if ((await dialog.count()) === 0) break;
  console.log(`closing a dialog: ${(await dialog.first().innerText()).slice(0, 200).replace(/\n/g, " | ")}`);
  await page.keyboard.press("Escape");
  await page.waitForTimeout(1000);
}
// Layouts tab -> "Import from file..."
await page.locator('[data-testid="layouts-left"]').click();
await page.waitForTimeout(1000);
await page.getByText("Import from file", { exact: false }).first().click();
await page.waitForTimeout(3000);
console.log(`layouts tab: ${(await page.locator("body").innerText()).slice(0, 400).replace(/\n/g, " | ")}`);
await page.waitForTimeout(Number(waitS) * 1000);
// Alerts tab open: what the app reports about the connection and its channels
await page.locator('[data-testid="alerts-left"]').click();
await page.waitForTimeout(1500);
await page.screenshot({ path: `${out}-alerts.png` });
console.log(`wrote ${out}-alerts.png`);
console.log("---- page text with the Alerts tab (first 3000 chars) ----");
console.log((await page.locator("body").innerText()).slice(0, 3000));
// then the left sidebar closed, the layout's panels at full width
const closeBtn = page.locator('[data-testid="sidebar-close-left"]');
if ((await closeBtn.count()) > 0) await closeBtn.first().click();
else console.log("no left sidebar close button found");
await page.waitForTimeout(1500);
await page.screenshot({ path: `${out}.png` });
console.log(`wrote ${out}.png`);
await browser.close();
