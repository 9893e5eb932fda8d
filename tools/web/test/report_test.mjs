// Opens a DivaTrack HTML report in headless Chromium (playwright-core driving the
// system's /usr/bin/chromium, no download) and checks what a reader would see:
//   - no console errors, no page errors, no request leaves the file (it opens offline);
//   - every chart canvas and the 3D viewer's canvas hold drawn pixels (not blank);
//   - scrubbing moves the skeleton: the drawn joints follow the data of the new frame and
//     the viewer's pixels change; playing advances frames and pausing stops them.
// Saves a full-page screenshot. Exits 0 when all hold, 1 otherwise (naming the check),
// 77 when Chromium or playwright-core is missing (ctest reports the test skipped).
//
//   node tools/web/test/report_test.mjs REPORT.html SCREENSHOT.png [--expect-viewer] [--expect-training]
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { pathToFileURL } from 'node:url';
import { createRequire } from 'node:module';

const require = createRequire(import.meta.url);
const args = process.argv.slice(2);
const [report, shot] = args;
const expectViewer = args.includes('--expect-viewer');
const expectTraining = args.includes('--expect-training');
if (!report || !shot) {
  console.error('usage: node report_test.mjs REPORT.html SCREENSHOT.png [--expect-viewer] [--expect-training]');
  process.exit(2);
}
const chromiumPath = process.env.DIVA_CHROMIUM || '/usr/bin/chromium';
let chromium;
try {
  ({ chromium } = require('playwright-core'));
} catch {
  console.log('SKIPPED: npm package playwright-core missing (tools/web/install.sh)');
  process.exit(77);
}
if (!fs.existsSync(chromiumPath)) {
  console.log(`SKIPPED: Chromium not found at ${chromiumPath} (apt-get install chromium, or set DIVA_CHROMIUM)`);
  process.exit(77);
}

const failures = [];
const check = (ok, what) => {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (!ok) failures.push(what);
};

const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'diva-chromium-'));
let context;
try {
  context = await chromium.launchPersistentContext(profile, {
    executablePath: chromiumPath,
    headless: true,
    viewport: { width: 1280, height: 900 },
    args: [
      '--headless',
      '--no-sandbox',
      '--disable-gpu',
      '--disable-quic',
      '--no-first-run',
      '--disable-background-networking',
      '--disable-component-update',
      '--disable-sync',
    ],
  });
  const page = await context.newPage();
  const errors = [];
  page.on('console', (m) => {
    if (m.type() === 'error') errors.push(`console: ${m.text()}`);
  });
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  const outside = [];
  page.on('request', (r) => {
    if (!/^(file|data|blob|about):/.test(r.url())) outside.push(r.url());
  });

  await page.goto(pathToFileURL(path.resolve(report)).href, { waitUntil: 'load' });
  await page.waitForFunction(() => window.divaReport && (window.divaReport.ready || window.divaReport.error), null, {
    timeout: 30000,
  });
  const state = await page.evaluate(() => ({
    ready: window.divaReport.ready,
    error: window.divaReport.error,
    charts: Object.keys(window.divaReport.charts),
    hasViewer: !!window.divaReport.viewer,
  }));
  check(state.ready, `the report built${state.error ? `: ${state.error}` : ''}`);

  // Drawn pixels of a canvas: for charts (transparent background) pixels with any alpha;
  // for the viewer pixels that differ from its clear colour.
  const inked = (id, background) =>
    page.evaluate(
      ([id, bg]) => {
        const src = document.getElementById(id);
        if (!src) return { total: 0, inked: 0 };
        const c = document.createElement('canvas');
        c.width = src.width;
        c.height = src.height;
        const g = c.getContext('2d');
        g.drawImage(src, 0, 0);
        const d = g.getImageData(0, 0, c.width, c.height).data;
        let n = 0;
        for (let i = 0; i < d.length; i += 4) {
          if (bg) {
            if (Math.abs(d[i] - bg[0]) + Math.abs(d[i + 1] - bg[1]) + Math.abs(d[i + 2] - bg[2]) > 30) ++n;
          } else if (d[i + 3] > 0) ++n;
        }
        return { total: d.length / 4, inked: n };
      },
      [id, background],
    );
  const chartIds = {
    loss: 'chart-loss',
    val: 'chart-val',
    category: 'chart-category',
    segment: 'chart-segment',
    contactLeft: 'chart-contact-left',
    contactRight: 'chart-contact-right',
  };
  if (expectTraining) check(state.charts.includes('loss') && state.charts.includes('val'), 'training curves present');
  for (const name of state.charts) {
    const r = await inked(chartIds[name], null);
    check(r.total > 0 && r.inked > 0.01 * r.total, `chart ${name} drawn (${r.inked} of ${r.total} pixels inked)`);
  }

  if (expectViewer) check(state.hasViewer, 'the 3D viewer is present');
  if (state.hasViewer) {
    const bg = [0xf6, 0xf7, 0xf9];
    const canvasId = await page.evaluate(() => {
      const c = window.divaReport.viewer.canvas;
      c.id = c.id || 'viewer-canvas';
      return c.id;
    });
    const v0 = await inked(canvasId, bg);
    check(v0.inked > 0.005 * v0.total, `viewer canvas drawn (${v0.inked} of ${v0.total} pixels differ from the background)`);
    // Pixels of the two skeleton colours: both skeletons are on screen.
    const colours = (id) => page.evaluate((id) => {
      const src = document.getElementById(id);
      const c = document.createElement('canvas');
      c.width = src.width;
      c.height = src.height;
      const g = c.getContext('2d');
      g.drawImage(src, 0, 0);
      const d = g.getImageData(0, 0, c.width, c.height).data;
      let blue = 0, orange = 0;
      for (let i = 0; i < d.length; i += 4) {
        const [r, gg, b] = [d[i], d[i + 1], d[i + 2]];
        if (b > r + 40 && b > gg + 10) ++blue;
        // The prediction's orange (232, 116, 59) under any shading, not the contacts' red.
        if (r > 90 && gg > 0.35 * r && gg < 0.7 * r && b < 0.75 * gg) ++orange;
      }
      return { blue, orange };
    }, id);
    const c0 = await colours(canvasId);
    check(c0.blue > 200 && c0.orange > 200, `both skeletons visible (${c0.blue} blue, ${c0.orange} orange pixels)`);

    // Scrub with the slider: the drawn skeleton follows the data.
    const scrub = async (frame) => {
      await page.evaluate((f) => {
        const s = document.getElementById('scrub');
        s.value = String(f);
        s.dispatchEvent(new Event('input', { bubbles: true }));
      }, frame);
      return page.evaluate(() => {
        const v = window.divaReport.viewer;
        const clip = window.divaReport.data.eval.clip;
        const J = clip.segments.length, f = v.frame;
        const drawn = [], data = [];
        for (let j = 0; j < J; ++j) {
          drawn.push(v.jointWorld('gt', j));
          data.push(clip.gt.slice((f * J + j) * 3, (f * J + j) * 3 + 3));
        }
        return { frame: f, drawn, data, pred: v.jointWorld('pred', 0) };
      });
    };
    const frames = await page.evaluate(() => window.divaReport.viewer.frames);
    const first = await page.evaluate(() => window.divaReport.data.eval.clip.first_predicted);
    const fa = Math.min(frames - 1, first + 5), fb = Math.min(frames - 1, first + Math.max(40, Math.floor((frames - first) / 2)));
    const a = await scrub(fa);
    const pa = await page.evaluate((id) => document.getElementById(id).toDataURL(), canvasId);
    const b = await scrub(fb);
    const pb = await page.evaluate((id) => document.getElementById(id).toDataURL(), canvasId);
    const dist = (p, q) => Math.hypot(p[0] - q[0], p[1] - q[1], p[2] - q[2]);
    const most = (ps, qs) => Math.max(...ps.map((p, j) => dist(p, qs[j])));
    check(a.frame === fa && b.frame === fb, `the slider sets the frame (${a.frame}, ${b.frame})`);
    check(most(a.drawn, a.data) < 1e-3 && most(b.drawn, b.data) < 1e-3,
      'the drawn ground-truth joints are the data of their frame');
    const moved = most(a.drawn, b.drawn);
    check(moved > 0.02, `scrubbing moves the skeleton (a joint moved ${moved.toFixed(3)} m)`);
    check(a.pred !== null && b.pred !== null, 'the prediction is drawn once it exists');
    check(pa !== pb, 'scrubbing changes the viewer\'s pixels');
    const c1 = await colours(canvasId);
    check(c1.blue > 200 && c1.orange > 200, `both skeletons still visible at frame ${fb} (${c1.blue} blue, ${c1.orange} orange pixels)`);
    const st = await page.evaluate(() => document.getElementById('viewer-status').textContent);
    check(st.startsWith(`frame ${fb} `), `the status line follows the frame ("${st}")`);

    // Play advances, pause stops (at a quarter speed, so a slow machine cannot reach the
    // clip's end between the two clicks).
    await scrub(first);
    await page.selectOption('#speed', '0.25');
    await page.click('#play');
    const advanced = await page
      .waitForFunction((f) => window.divaReport.viewer.frame > f + 2, first, { timeout: 10000 })
      .then(() => true, () => false);
    await page.click('#play');
    const f1 = await page.evaluate(() => (window.divaReport.viewer.playing ? -1 : window.divaReport.viewer.frame));
    await page.waitForTimeout(400);
    const f2 = await page.evaluate(() => window.divaReport.viewer.frame);
    check(advanced, `play advances frames (from ${first})`);
    check(f1 >= 0 && f1 === f2, `pause stops (${f1}, then ${f2})`);
    await page.selectOption('#speed', '1');

    // Overlay puts the prediction on the ground truth's side.
    await page.click('#overlay');
    const ov = await page.evaluate(() => {
      const v = window.divaReport.viewer;
      return v.overlay && Math.abs(v.jointWorld('pred', 0)[0] - v.jointWorld('gt', 0)[0]) < 0.5;
    });
    check(ov, 'overlay draws the prediction over the ground truth');
    await page.click('#overlay');
    await scrub(fb);
  }

  check(errors.length === 0, `no console errors${errors.length ? `: ${errors.join(' | ')}` : ''}`);
  check(outside.length === 0, `nothing fetched from outside the file${outside.length ? `: ${outside.join(', ')}` : ''}`);
  fs.mkdirSync(path.dirname(path.resolve(shot)), { recursive: true });
  await page.screenshot({ path: shot, fullPage: true });
  console.log(`screenshot: ${shot}`);
} catch (e) {
  failures.push(String(e && e.stack ? e.stack : e));
  console.log(`FAIL ${e}`);
} finally {
  if (context) await context.close();
  fs.rmSync(profile, { recursive: true, force: true });
}
if (failures.length) {
  console.log(`report_test: ${failures.length} check(s) failed`);
  process.exit(1);
}
console.log('report_test: all checks passed');
