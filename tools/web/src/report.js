// DivaTrack's HTML report: reads the JSON the C++ side wrote into
// <script id="diva-report-data"> (src/train/html_report.cpp) and builds the page. Bundled
// by tools/web/build.mjs into src/train/web/report.bundle.js, which the C++ build embeds.
//
// window.divaReport is the page's state for tests (tools/web/test/report_test.mjs):
// { ready, data, charts: {name: Chart}, viewer: Viewer | null, error }.
import { REVISION } from 'three';
import { Chart } from 'chart.js';
import css from './report.css';
import { categoryChart, contactChart, lossChart, segmentChart, setCursor, valChart } from './charts.js';
import { COLORS, Viewer } from './viewer.js';

const api = (window.divaReport = { ready: false, data: null, charts: {}, viewer: null, error: null });

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'class') e.className = v;
    else if (k === 'text') e.textContent = v;
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

const fmt = (v) => (v === null || v === undefined || !Number.isFinite(v) ? '–' : v.toFixed(2));

function metricsTable(t) {
  const head = el('tr', {}, el('th', { text: '' }), ...t.columns.map((c) => el('th', { text: c })));
  const rows = t.rows.map((r) => el('tr', {}, el('td', { text: r.label }), ...r.values.map((v) => el('td', { text: fmt(v) }))));
  return el('table', { class: 'metrics' }, el('thead', {}, head), el('tbody', {}, ...rows));
}

function chartBox(id, cls = 'chart') {
  const c = el('canvas', { id });
  return [el('div', { class: cls }, c), c];
}

function section(title, ...children) {
  return el('section', {}, el('h2', { text: title }), ...children);
}

function build(data) {
  document.head.append(el('style', { text: css }));
  const body = document.body;

  const facts = el('div', { class: 'facts' });
  for (const [k, v] of data.facts) facts.append(el('span', { text: k }), el('b', { text: v }));
  body.append(el('header', {}, el('h1', { text: data.title }), facts));

  const ev = data.eval;
  if (ev) {
    const t2 = el('div', {}, el('h3', { text: 'Table 2 layout (cm, deg, %)' }), metricsTable(ev.table2));
    const t5 = el('div', {}, el('h3', { text: 'Table 5 layout: reference frames (cm, %, cm/s, 10² m/s³)' }), metricsTable(ev.table5));
    const what = `${ev.model}, ${ev.clips} clips, ${ev.frames} frames (${ev.split} split), online protocol, ${ev.z}` +
      (ev.oracle_contacts ? ', ground-truth contacts condition the L-Model' : '') +
      `; ground-truth jitter ${fmt(ev.table5.jitter_gt)}`;
    body.append(section('Metrics', el('p', { class: 'note', text: what }), t2, t5));
  }

  // Training curves.
  const training = section('Training');
  body.append(training);
  if (data.train) {
    const [box, c] = chartBox('chart-loss');
    box.style.height = '380px';
    training.append(box);
    api.charts.loss = lossChart(c, data.train);
  } else {
    training.append(el('p', { class: 'note', text: `No train_log.csv in ${data.log_dir || 'the checkpoint folder'}.` }));
  }
  if (data.val) {
    const [box, c] = chartBox('chart-val');
    training.append(box);
    api.charts.val = valChart(c, data.val);
  } else {
    training.append(el('p', { class: 'note', text: 'No validation log (val_log.csv).' }));
  }

  if (ev) {
    const [cb, cc] = chartBox('chart-category');
    const [sb, sc] = chartBox('chart-segment');
    body.append(section('Errors by motion category and by segment', el('div', { class: 'grid2' }, cb, sb)));
    api.charts.category = categoryChart(cc, ev.categories);
    api.charts.segment = segmentChart(sc, ev.segments);
  }

  if (ev && ev.clip) buildClip(body, ev.clip);
  else if (ev) body.append(section('Clip', el('p', { class: 'note', text: 'No clip was traced.' })));

  body.append(
    el('footer', {
      text: `DivaTrack-cpp report. Bundled: three.js r${REVISION} and Chart.js ${Chart.version} (MIT licences, ` +
        'notices at the end of the script). Opens offline; nothing is fetched.',
    }),
  );
}

function buildClip(body, clip) {
  const view = el('div', { class: 'viewer', id: 'viewer' });
  const legend = el('div', { class: 'legend' });
  const swatch = (color, text) => [Object.assign(el('span'), { style: `background:${color}` }), text];
  legend.append(
    ...swatch(COLORS.gt, 'ground truth'),
    ...swatch(COLORS.pred, 'prediction'),
    ...swatch(COLORS.tracker, 'trackers (input)'),
    ...swatch(COLORS.contact, 'foot contact'),
  );
  const status = el('div', { class: 'status', id: 'viewer-status' });
  view.append(legend, status);

  const play = el('button', { id: 'play', type: 'button', text: 'Play' });
  const slider = el('input', { id: 'scrub', type: 'range', min: '0', max: String(clip.frames - 1), step: '1', value: '0' });
  const speed = el('select', { id: 'speed' });
  for (const s of ['0.25', '0.5', '1', '2']) speed.append(el('option', { value: s, text: `${s}x` }));
  speed.value = '1';
  const overlay = el('input', { id: 'overlay', type: 'checkbox' });
  const follow = el('input', { id: 'follow', type: 'checkbox' });
  follow.checked = true;
  const controls = el(
    'div',
    { class: 'controls' },
    play,
    slider,
    el('label', {}, 'speed ', speed),
    el('label', {}, overlay, ' overlay'),
    el('label', {}, follow, ' follow'),
  );
  const [lb, lc] = chartBox('chart-contact-left', 'chart short');
  const [rb, rc] = chartBox('chart-contact-right', 'chart short');
  const note = el('p', {
    class: 'note',
    text: `Clip ${clip.name}: ${clip.frames} frames at ${clip.fps} Hz. The prediction starts at frame ${clip.first_predicted} ` +
      '(the first full window). Drag to orbit, scroll to zoom; space plays and pauses; click a timeline to jump.',
  });
  body.append(section('Clip: 3D viewer and contact timeline', note, el('div', { class: 'viewer-wrap' }, view, controls, lb, rb)));

  let viewer = null;
  const pick = (f) => viewer && viewer.setFrame(f);
  api.charts.contactLeft = contactChart(lc, clip, 0, pick);
  api.charts.contactRight = contactChart(rc, clip, 1, pick);
  const cat = (f) => (clip.category.length > f && clip.category[f] >= 0 ? clip.category_names[clip.category[f]] : '');
  viewer = new Viewer(view, clip, (f) => {
    slider.value = String(f);
    const t = f / clip.fps;
    const c = clip.contact_pred;
    const pc = c[2 * f] === null ? 'no prediction yet' : `predicted contact L ${c[2 * f].toFixed(2)} R ${c[2 * f + 1].toFixed(2)}`;
    status.textContent = `frame ${f} / ${clip.frames - 1}, ${t.toFixed(2)} s ${cat(f)} — ${pc}`;
    setCursor(api.charts.contactLeft, t);
    setCursor(api.charts.contactRight, t);
    play.textContent = viewer && viewer.playing ? 'Pause' : 'Play';
  });
  api.viewer = viewer;
  viewer.onFrame(viewer.frame);
  slider.addEventListener('input', () => viewer.setFrame(Number(slider.value)));
  play.addEventListener('click', () => {
    if (viewer.playing) viewer.pause();
    else viewer.play();
    play.textContent = viewer.playing ? 'Pause' : 'Play';
  });
  speed.addEventListener('change', () => {
    const was = viewer.playing;
    viewer.pause();
    viewer.speed = Number(speed.value);
    if (was) viewer.play();
  });
  overlay.addEventListener('change', () => viewer.setOverlay(overlay.checked));
  follow.addEventListener('change', () => (viewer.follow = follow.checked));
  document.addEventListener('keydown', (e) => {
    if (e.code === 'Space' && e.target === document.body) {
      e.preventDefault();
      play.click();
    }
  });
}

try {
  api.data = JSON.parse(document.getElementById('diva-report-data').textContent);
  build(api.data);
  api.ready = true;
} catch (e) {
  api.error = String((e && e.stack) || e);
  document.body.append(el('pre', { text: `The report could not be built: ${api.error}` }));
  throw e;
}
