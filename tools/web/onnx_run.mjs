// Runs an ONNX model with ONNX Runtime (onnxruntime-node) on windows written by the C++
// test (tests/runtime/test_onnx.cpp) or the timing script (bench/onnx_vs_ours.sh).
//
//   node tools/web/onnx_run.mjs MODEL.onnx CASE_DIR [--threads N] [--time ROUNDS]
//
// CASE_DIR/case.json: {"windows": N, "inputs": [{"name", "dims"}...], "outputs": [...]},
// dims without the batch; CASE_DIR/inputs.f32: for each window, each input's values in
// that order (float32, little-endian). Writes CASE_DIR/outputs_b1.f32 (every window run
// alone, batch 1) and CASE_DIR/outputs_batched.f32 (all windows in one run, batch N),
// each window's outputs in case.json's order. When CASE_DIR/outputs.f32 (our runtime's
// outputs, `divatrack --windows`) is there, prints one JSON line with the largest
// |ONNX Runtime - ours| per output: {"max_abs_diff": {"full": ..., ...}}. With --time,
// also runs every window ROUNDS times more and prints {"ort_ms_median": ..., ...}.
import fs from 'node:fs';
import path from 'node:path';
import { createRequire } from 'node:module';

const require = createRequire(import.meta.url);
const ort = require('onnxruntime-node');

const args = process.argv.slice(2);
const opt = (name, dflt) => {
  const i = args.indexOf(name);
  return i >= 0 ? Number(args[i + 1]) : dflt;
};
const [modelPath, caseDir] = args;
if (!modelPath || !caseDir) {
  console.error('usage: node onnx_run.mjs MODEL.onnx CASE_DIR [--threads N] [--time ROUNDS]');
  process.exit(2);
}
const threads = opt('--threads', 1);
const timeRounds = opt('--time', 0);

const spec = JSON.parse(fs.readFileSync(path.join(caseDir, 'case.json'), 'utf8'));
const numel = (dims) => dims.reduce((a, b) => a * b, 1);
const inSizes = spec.inputs.map((v) => numel(v.dims));
const perWindow = inSizes.reduce((a, b) => a + b, 0);
const buf = fs.readFileSync(path.join(caseDir, 'inputs.f32'));
const all = new Float32Array(buf.buffer, buf.byteOffset, buf.byteLength / 4);
const N = spec.windows;
if (all.length !== N * perWindow) {
  console.error(`inputs.f32 holds ${all.length} floats; ${N} windows of ${perWindow} expected`);
  process.exit(2);
}

const session = await ort.InferenceSession.create(modelPath, {
  intraOpNumThreads: threads,
  interOpNumThreads: 1,
  executionMode: 'sequential',
  graphOptimizationLevel: 'all',
});

// The feeds of windows [w0, w0 + n) as one batch.
function feeds(w0, n) {
  const f = {};
  let off = 0;
  spec.inputs.forEach((v, k) => {
    const data = new Float32Array(n * inSizes[k]);
    for (let w = 0; w < n; ++w) {
      const src = (w0 + w) * perWindow + off;
      data.set(all.subarray(src, src + inSizes[k]), w * inSizes[k]);
    }
    f[v.name] = new ort.Tensor('float32', data, [n, ...v.dims]);
    off += inSizes[k];
  });
  return f;
}

// Outputs of a run of n windows, written window by window in case.json's order.
function collect(result, n, out) {
  for (let w = 0; w < n; ++w)
    for (const v of spec.outputs) {
      const size = numel(v.dims);
      const t = result[v.name];
      if (!t) throw new Error(`the model has no output '${v.name}'`);
      if (t.data.length !== n * size) throw new Error(`output '${v.name}': ${t.data.length} values for ${n} x ${size}`);
      out.push(t.data.subarray(w * size, (w + 1) * size));
    }
}

function write(file, parts) {
  const total = parts.reduce((a, p) => a + p.length, 0);
  const o = new Float32Array(total);
  let at = 0;
  for (const p of parts) o.set(p, at), (at += p.length);
  fs.writeFileSync(path.join(caseDir, file), Buffer.from(o.buffer));
}

const single = [];
for (let w = 0; w < N; ++w) collect(await session.run(feeds(w, 1)), 1, single);
write('outputs_b1.f32', single);
const batched = [];
collect(await session.run(feeds(0, N)), N, batched);
write('outputs_batched.f32', batched);

const oursPath = path.join(caseDir, 'outputs.f32');
if (fs.existsSync(oursPath)) {
  const b = fs.readFileSync(oursPath);
  const ours = new Float32Array(b.buffer, b.byteOffset, b.byteLength / 4);
  const diff = {};
  let at = 0;
  for (let w = 0; w < N; ++w)
    for (const v of spec.outputs) {
      const got = single[(w * spec.outputs.length) + spec.outputs.indexOf(v)];
      for (let i = 0; i < got.length; ++i, ++at) {
        const d = Math.abs(got[i] - ours[at]);
        diff[v.name] = Math.max(diff[v.name] ?? 0, Number.isNaN(d) ? Infinity : d);
      }
    }
  if (at !== ours.length) {
    console.error(`outputs.f32 holds ${ours.length} floats; ${at} expected`);
    process.exit(2);
  }
  console.log(JSON.stringify({ max_abs_diff: diff, windows: N }));
}

if (timeRounds > 0) {
  const f = [];
  for (let w = 0; w < N; ++w) f.push(feeds(w, 1));
  const ms = [];
  for (let r = 0; r < timeRounds; ++r)
    for (let w = 0; w < N; ++w) {
      const t0 = process.hrtime.bigint();
      await session.run(f[w]);
      ms.push(Number(process.hrtime.bigint() - t0) / 1e6);
    }
  ms.sort((a, b) => a - b);
  const q = (p) => ms[Math.min(ms.length - 1, Math.floor(p * ms.length))];
  console.log(JSON.stringify({ ort_ms_median: q(0.5), ort_ms_p90: q(0.9), runs: ms.length, threads }));
}
