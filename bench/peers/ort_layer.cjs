// The ONNX Runtime runner of bench/peers.sh: WORK/layer.onnx (written by layer_peers.py prepare)
// on x_S.f32 with its RoPE tables and causal mask, fp32, CPU execution provider.
//   node ort_layer.cjs ORT_MODULE_DIR WORK S RUNS WARMUP THREADS
// Prints one JSON line (median and every run's milliseconds, peak RSS); writes out_ort-f32_S.f32.
'use strict';
const fs = require('fs');
const path = require('path');

function floats(file) {
  const b = fs.readFileSync(file);
  return new Float32Array(b.buffer.slice(b.byteOffset, b.byteOffset + b.length));
}

async function main() {
  const [moduleDir, work, sText, runsText, warmupText, threadsText] = process.argv.slice(2);
  const ort = require(moduleDir);
  const s = Number(sText), runs = Number(runsText), warmup = Number(warmupText), threads = Number(threadsText);
  const config = JSON.parse(fs.readFileSync(path.join(work, 'config.json'), 'utf8'));
  const session = await ort.InferenceSession.create(path.join(work, 'layer.onnx'), {
    executionProviders: ['cpu'],
    intraOpNumThreads: threads,
    interOpNumThreads: 1,
    executionMode: 'sequential',
    graphOptimizationLevel: 'all',
  });
  const feeds = {
    x: new ort.Tensor('float32', floats(path.join(work, `x_${s}.f32`)), [s, config.hidden]),
    cos: new ort.Tensor('float32', floats(path.join(work, `cos_${s}.f32`)), [s, config.head_dim]),
    sin: new ort.Tensor('float32', floats(path.join(work, `sin_${s}.f32`)), [s, config.head_dim]),
    mask: new ort.Tensor('float32', floats(path.join(work, `mask_${s}.f32`)), [s, s]),
  };
  const ms = [];
  let out = null;
  for (let i = 0; i < warmup + runs; ++i) {
    const t0 = process.hrtime.bigint();
    const result = await session.run(feeds);
    const t = Number(process.hrtime.bigint() - t0) / 1e6;
    if (i >= warmup) ms.push(t);
    out = result.out.data;
  }
  fs.writeFileSync(path.join(work, `out_ort-f32_${s}.f32`), Buffer.from(out.buffer, out.byteOffset, out.byteLength));
  const sorted = [...ms].sort((a, b) => a - b);
  const version = require(path.join(moduleDir, 'package.json')).version;
  console.log(JSON.stringify({
    ms: sorted[Math.floor((sorted.length - 1) / 2)], runs_ms: ms.map((t) => Math.round(t * 1000) / 1000),
    threads, rss_mb: Math.round(process.resourceUsage().maxRSS / 102.4) / 10, ort: version,
  }));
}

main().catch((e) => {
  console.error('ort_layer: ' + (e && e.stack ? e.stack : e));
  process.exit(1);
});
