// The report's charts (Chart.js): loss terms and validation metrics over steps, errors
// per category and per segment, and a clip's contact timeline with the viewer's cursor.
import {
  BarController,
  BarElement,
  CategoryScale,
  Chart,
  Filler,
  Legend,
  LinearScale,
  LineController,
  LineElement,
  LogarithmicScale,
  PointElement,
  Title,
  Tooltip,
} from 'chart.js';

Chart.register(
  BarController,
  BarElement,
  CategoryScale,
  Filler,
  Legend,
  LinearScale,
  LineController,
  LineElement,
  LogarithmicScale,
  PointElement,
  Title,
  Tooltip,
);
Chart.defaults.animation = false;
Chart.defaults.responsive = true;
Chart.defaults.maintainAspectRatio = false;
Chart.defaults.font.family = 'system-ui, -apple-system, "Segoe UI", Roboto, Arial, sans-serif';
Chart.defaults.color = '#3b4452';

// n distinct colours around the hue circle.
export function palette(n) {
  return Array.from({ length: n }, (_, i) => `hsl(${Math.round((360 * i) / Math.max(1, n)) % 360}, 65%, 45%)`);
}

const title = (text) => ({ display: true, text, font: { size: 13, weight: '600' } });

// Every Eq. 1 term and the total over training steps, log scale (a term that is 0 at a
// step has no point there).
export function lossChart(canvas, train) {
  const names = Object.keys(train.series).filter((n) => n !== 'lr' && n !== 'grad_norm');
  const colors = palette(names.length);
  const datasets = names.map((n, i) => ({
    label: n,
    data: train.series[n].map((v, k) => ({ x: train.steps[k], y: v !== null && v > 0 ? v : null })),
    borderColor: n === 'total' ? '#111' : colors[i],
    backgroundColor: n === 'total' ? '#111' : colors[i],
    borderWidth: n === 'total' ? 2.5 : 1.4,
    pointRadius: 0,
    spanGaps: true,
  }));
  const sub = train.bucket > 1 ? ` (mean of every ${train.bucket} steps)` : '';
  return new Chart(canvas, {
    type: 'line',
    data: { datasets },
    options: {
      parsing: false,
      normalized: true,
      interaction: { mode: 'nearest', intersect: false },
      plugins: {
        title: title(`Eq. 1 terms over training steps${sub} — click a legend entry to hide it`),
        legend: { position: 'right', labels: { boxWidth: 12, font: { size: 11 } } },
      },
      scales: {
        x: { type: 'linear', title: { display: true, text: 'step' } },
        y: { type: 'logarithmic', title: { display: true, text: 'loss (log scale)' } },
      },
    },
  });
}

// Validation metrics over steps: position errors (cm) of the blend and the mean-pose
// baseline's MJPE, and contact accuracy (%) on the right axis.
export function valChart(canvas, val) {
  const cm = [
    ['blend_MPPE', 'MPPE'],
    ['blend_MJPE', 'MJPE'],
    ['blend_MUJPE', 'MUJPE'],
    ['blend_MLJPE', 'MLJPE'],
    ['baseline_MJPE', 'MJPE, mean-pose baseline'],
  ].filter(([k]) => k in val.series);
  const colors = palette(cm.length + 1);
  const series = (key) => val.series[key].map((v, k) => ({ x: val.steps[k], y: v }));
  const datasets = cm.map(([k, label], i) => ({
    label: `${label} (cm)`,
    data: series(k),
    borderColor: colors[i],
    backgroundColor: colors[i],
    borderDash: k.startsWith('baseline') ? [6, 4] : [],
    pointRadius: 3,
    yAxisID: 'y',
  }));
  if ('blend_ContAcc' in val.series)
    datasets.push({
      label: 'contact accuracy (%)',
      data: series('blend_ContAcc'),
      borderColor: '#777',
      backgroundColor: '#777',
      borderDash: [2, 3],
      pointRadius: 3,
      yAxisID: 'y1',
    });
  return new Chart(canvas, {
    type: 'line',
    data: { datasets },
    options: {
      parsing: false,
      plugins: { title: title('Validation metrics over training steps (online protocol)'), legend: { position: 'bottom' } },
      scales: {
        x: { type: 'linear', title: { display: true, text: 'step' } },
        y: { title: { display: true, text: 'cm' }, beginAtZero: true },
        y1: { position: 'right', title: { display: true, text: '%' }, min: 0, max: 100, grid: { drawOnChartArea: false } },
      },
    },
  });
}

// Per-category errors: MPPE, MJPE, MLJPE bars (cm), contact accuracy as points (%).
export function categoryChart(canvas, cat) {
  const colors = palette(4);
  const bars = ['MPPE', 'MJPE', 'MLJPE'].map((k, i) => ({
    type: 'bar',
    label: `${k} (cm)`,
    data: cat[k],
    backgroundColor: colors[i],
    yAxisID: 'y',
  }));
  bars.push({
    type: 'line',
    label: 'contact accuracy (%)',
    data: cat.ContAcc,
    showLine: false,
    pointRadius: 5,
    pointStyle: 'rectRot',
    borderColor: '#333',
    backgroundColor: '#333',
    yAxisID: 'y1',
  });
  return new Chart(canvas, {
    type: 'bar',
    data: { labels: cat.names.map((n, i) => `${n} (${cat.frames[i]})`), datasets: bars },
    options: {
      plugins: { title: title('Errors per motion category (frames in brackets)'), legend: { position: 'bottom' } },
      scales: {
        y: { beginAtZero: true, title: { display: true, text: 'cm' } },
        y1: { position: 'right', min: 0, max: 100, title: { display: true, text: '%' }, grid: { drawOnChartArea: false } },
      },
    },
  });
}

// Per-segment errors: position (cm) and rotation (deg) bars.
export function segmentChart(canvas, seg) {
  return new Chart(canvas, {
    type: 'bar',
    data: {
      labels: seg.names,
      datasets: [
        { label: 'position (cm)', data: seg.position_cm, backgroundColor: '#3d6fb6', yAxisID: 'y' },
        { label: 'rotation (deg)', data: seg.rotation_deg, backgroundColor: '#e8743b', yAxisID: 'y1' },
      ],
    },
    options: {
      plugins: { title: title('Errors per segment'), legend: { position: 'bottom' } },
      scales: {
        x: { ticks: { autoSkip: false, maxRotation: 60, minRotation: 45, font: { size: 10 } } },
        y: { beginAtZero: true, title: { display: true, text: 'cm' } },
        y1: { position: 'right', beginAtZero: true, title: { display: true, text: 'deg' }, grid: { drawOnChartArea: false } },
      },
    },
  });
}

// A vertical line at the viewer's frame (chart.options.plugins.cursor.x, seconds).
const cursorPlugin = {
  id: 'cursor',
  afterDatasetsDraw(chart, _args, opts) {
    if (opts.x === undefined || opts.x === null) return;
    const x = chart.scales.x.getPixelForValue(opts.x);
    const { top, bottom } = chart.chartArea;
    const ctx = chart.ctx;
    ctx.save();
    ctx.strokeStyle = '#111';
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    ctx.moveTo(x, top);
    ctx.lineTo(x, bottom);
    ctx.stroke();
    ctx.restore();
  },
};

// One foot's contact over the clip: ground truth (0/1, stepped area) and the predicted
// probability, the 0.5 threshold dashed; clicking sets the viewer's frame.
export function contactChart(canvas, clip, foot, onPick) {
  const fps = clip.fps;
  const gt = [], pred = [], thr = [];
  for (let f = 0; f < clip.frames; ++f) {
    const t = f / fps;
    gt.push({ x: t, y: clip.contact_gt[2 * f + foot] });
    pred.push({ x: t, y: clip.contact_pred[2 * f + foot] });
  }
  thr.push({ x: 0, y: 0.5 }, { x: (clip.frames - 1) / fps, y: 0.5 });
  const name = foot === 0 ? 'left' : 'right';
  const chart = new Chart(canvas, {
    type: 'line',
    data: {
      datasets: [
        {
          label: `ground truth (${name} foot)`,
          data: gt,
          stepped: true,
          fill: 'origin',
          borderColor: 'rgba(61,111,182,0.9)',
          backgroundColor: 'rgba(61,111,182,0.25)',
          borderWidth: 1,
          pointRadius: 0,
        },
        {
          label: `predicted probability (${name} foot)`,
          data: pred,
          borderColor: '#e8743b',
          backgroundColor: '#e8743b',
          borderWidth: 1.8,
          pointRadius: 0,
          spanGaps: false,
        },
        { label: '0.5', data: thr, borderColor: '#999', borderDash: [4, 4], borderWidth: 1, pointRadius: 0 },
      ],
    },
    plugins: [cursorPlugin],
    options: {
      parsing: false,
      normalized: true,
      onClick: (e) => onPick(Math.round(chart.scales.x.getValueForPixel(e.x) * fps)),
      plugins: {
        title: title(`Contact timeline, ${name} foot`),
        legend: { position: 'right', labels: { boxWidth: 12, font: { size: 11 } } },
        tooltip: { enabled: false },
        cursor: { x: null },
      },
      scales: {
        x: { type: 'linear', min: 0, max: (clip.frames - 1) / fps, title: { display: true, text: 's' } },
        y: { min: -0.05, max: 1.05, ticks: { stepSize: 0.5 } },
      },
    },
  });
  return chart;
}

export function setCursor(chart, seconds) {
  chart.options.plugins.cursor.x = seconds;
  chart.update('none');
}
