// Opens a review page from disk in headless Chromium (Debian's, SwiftShader WebGL2) through
// puppeteer-core, waits for document.title to be TITLE, and screenshots the canvas.
// Usage: node viewer_shoot.mjs CHROMIUM FILE_URL OUT.png WIDTH HEIGHT TITLE
// Prints {"title": ..., "seconds": ...}; exits 1 with the page's errors if the title never comes.
import puppeteer from 'puppeteer-core';
const [chrome, url, out, w, h, title] = process.argv.slice(2);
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
  console.log(JSON.stringify({ title: got, seconds: (Date.now() - t) / 1000 }));
} catch (e) {
  console.error(String(e), errors.join('\n'));
  process.exitCode = 1;
} finally {
  await browser.close();
}
