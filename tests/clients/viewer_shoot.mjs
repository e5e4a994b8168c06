// Opens a review page from disk in headless Chromium (Debian's, SwiftShader WebGL2) through
// puppeteer-core, waits for document.title to be TITLE, and screenshots the canvas.
// Usage: node viewer_shoot.mjs CHROMIUM FILE_URL OUT.png WIDTH HEIGHT TITLE [interact]
// With `interact`, then presses play until another frame is drawn, pauses, and moves the scrub
// bar to another frame. Prints {"title", "seconds"[, "played_to", "paused_at", "still_at",
// "scrub_target", "scrubbed_to"]}; exits 1 with the page's errors if a title never comes.
import puppeteer from 'puppeteer-core';
const [chrome, url, out, w, h, title, interact] = process.argv.slice(2);
const browser = await puppeteer.launch({
  executablePath: chrome,
  headless: true,
  args: ['--no-sandbox', '--enable-unsafe-swiftshader', '--use-angle=swiftshader', '--disable-gpu-sandbox'],
});
const errors = [];
try {
  const page = await browser.newPage();
  page.on('pageerror', (e) => errors.push(e.message));
  page.on('requestfailed', (r) => errors.push('request failed: ' + r.url()));
  await page.setViewport({ width: Number(w), height: Number(h), deviceScaleFactor: 1 });
  const t = Date.now();
  await page.goto(url);
  await page.waitForFunction((t) => document.title === t || document.title === 'error', { timeout: 50000 }, title);
  const got = await page.title();
  if (got !== title) throw new Error('title ' + got + ': ' + (await page.$eval('#msg', (e) => e.textContent)));
  await page.screenshot({ path: out, clip: { x: 0, y: 0, width: Number(w), height: Number(h) } });
  const result = { title: got, seconds: (Date.now() - t) / 1000 };
  if (interact === 'interact') {
    const drawn = (t) => (/^ready \d+$/.test(document.title) && document.title !== t ? document.title : false);
    await page.click('#play');
    result.played_to = await (await page.waitForFunction(drawn, { timeout: 30000, polling: 'mutation' }, title)).jsonValue();
    await page.click('#play');
    // A frame already on its way is drawn; then nothing moves.
    const settled = () => (/^ready \d+$/.test(document.title) ? document.title : false);
    result.paused_at = await (await page.waitForFunction(settled, { timeout: 30000 })).jsonValue();
    await new Promise((r) => setTimeout(r, 1000));
    result.still_at = await page.title();
    // Scrub to the last frame, or to the first when paused on the last.
    result.scrub_target = await page.$eval('#scrub', (e) => {
      const n = window.SPLATBAKE_SCENE.frames;
      const i = document.title === 'ready ' + n[n.length - 1] ? 0 : n.length - 1;
      e.value = String(i);
      e.dispatchEvent(new Event('input'));
      return 'ready ' + n[i];
    });
    await page.waitForFunction((t) => document.title === t, { timeout: 30000 }, result.scrub_target);
    result.scrubbed_to = await page.title();
  }
  console.log(JSON.stringify(result));
} catch (e) {
  console.error(String(e), errors.join('\n'));
  process.exitCode = 1;
} finally {
  await browser.close();
}
