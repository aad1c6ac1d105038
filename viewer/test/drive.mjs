// Drives the viewer in Debian's Chromium for tests/it/viewer.rs, which starts the server,
// writes the inputs and judges the screenshots: `node test/drive.mjs CONFIG.json`.
//
// CONFIG: {url, source, target, target_id, truth, broken, standalone, mirrored, out,
// pairs: [[x, y], ...]}.
// Writes OUT/result.json with, for each run, the screenshot's path, the canvas's box and
// where the pairs' source and target vertices are drawn; and the problem the page showed
// for the broken upload. Exits non-zero only when the page cannot be driven at all.
import { readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { chromium } from 'playwright-core';

const config = JSON.parse(readFileSync(process.argv[2], 'utf8'));
const executablePath = process.env.CFM_CHROMIUM || '/usr/bin/chromium';
// Headless without a GPU: WebGL on SwiftShader. The machine has no network; these flags keep
// Chromium from trying to reach one.
const args = [
  '--no-sandbox', '--disable-gpu', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
  '--disable-quic', '--no-first-run', '--disable-background-networking',
  '--disable-component-update', '--disable-sync', '--disable-dev-shm-usage',
];
const TIMEOUT = 180_000;

const browser = await chromium.launch({ executablePath, headless: true, args, timeout: 60_000 });
// Errors the pages report, each tagged with the run it happened in.
const result = { pageErrors: [] };
let stage = 'served';

async function newPage() {
  const page = await browser.newPage({ viewport: { width: 1280, height: 760 }, deviceScaleFactor: 1 });
  page.on('pageerror', (e) => result.pageErrors.push({ stage, text: `pageerror: ${e.message}` }));
  page.on('console', (m) => {
    if (m.type() === 'error') result.pageErrors.push({ stage, text: `console: ${m.text()}` });
  });
  return page;
}

const settled = (page, states) => page.waitForFunction(
  (s) => s.includes(document.body.dataset.state), states, { timeout: TIMEOUT },
);

/** Screenshot and the drawn positions of the pairs' vertices. */
async function capture(page, name) {
  const file = join(config.out, `${name}.png`);
  await page.screenshot({ path: file });
  const state = await page.evaluate(() => document.body.dataset.state);
  const canvas = await page.evaluate(() => {
    const r = document.getElementById('canvas').getBoundingClientRect();
    return { x: r.left, y: r.top, width: r.width, height: r.height };
  });
  const projections = state === 'ready' ? await page.evaluate((pairs) => ({
    source: window.cfmViewer.project(0, pairs.map((p) => p[0])),
    target: window.cfmViewer.project(1, pairs.map((p) => p[1])),
  }), config.pairs) : null;
  const text = await page.evaluate(() => ({
    status: document.getElementById('status').textContent,
    warning: document.getElementById('warning').hidden ? null : document.getElementById('warning').textContent,
    facts: document.getElementById('facts').textContent,
    curve: document.getElementById('curve-summary').textContent,
    problem: document.getElementById('problem').hidden ? null : document.getElementById('problem').textContent,
  }));
  return { screenshot: file, state, canvas, projections, text };
}

try {
  // The served page: the source dropped on its slot, the target named by its stored id, the
  // truth chosen in its file input; match, wait for the drawing.
  let page = await newPage();
  await page.goto(config.url);
  await settled(page, ['idle']);
  const dropped = await page.evaluateHandle(([text, name]) => {
    const dt = new DataTransfer();
    dt.items.add(new File([text], name));
    return dt;
  }, [readFileSync(config.source, 'utf8'), 'source.off']);
  await page.dispatchEvent('#slot-source', 'drop', { dataTransfer: dropped });
  await page.fill('#target-id', config.target_id);
  await page.setInputFiles('#truth-file', config.truth);
  await page.click('#run');
  await settled(page, ['ready', 'error']);
  result.served = await capture(page, 'served');
  if (result.served.state === 'ready') {
    await page.evaluate(() => window.cfmViewer.setDirection('error'));
    await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
    result.heat = await capture(page, 'served-error');
  }

  // A broken upload: the page shows the server's problem.
  stage = 'broken';
  page = await newPage();
  await page.goto(config.url);
  await settled(page, ['idle']);
  await page.setInputFiles('#source-file', config.broken);
  await page.setInputFiles('#target-file', config.target);
  await page.click('#run');
  await settled(page, ['ready', 'error']);
  result.broken = await capture(page, 'served-problem');
  result.broken.problemParts = await page.evaluate(() => ({
    title: document.getElementById('problem-title').textContent,
    detail: document.getElementById('problem-detail').textContent,
    meta: document.getElementById('problem-meta').textContent,
  }));

  // The file `cfm view` wrote, opened from disk.
  stage = 'standalone';
  page = await newPage();
  await page.goto(config.standalone);
  await settled(page, ['ready', 'error']);
  result.standalone = await capture(page, 'standalone');

  // A mirrored map, in a file too: the page warns.
  stage = 'mirrored';
  page = await newPage();
  await page.goto(config.mirrored);
  await settled(page, ['ready', 'error']);
  result.mirrored = await capture(page, 'mirrored');
} finally {
  writeFileSync(join(config.out, 'result.json'), JSON.stringify(result, null, 1));
  await browser.close();
}
