#!/usr/bin/env bash
# One full F-Model training step (paper config, Eq. 1, backward, Adam) at B = 256, T = 29:
# ours (bench_train_step) against the PyTorch twin (bench/torch_fmodel.py --bench), at 1 and
# 2 threads, then samples/s, the ratio and the peak resident memory of each (issue 4 item 7;
# DESIGN.md section 9's target is 1.5x PyTorch's samples/s).
#
# Each (program, thread count) runs in its own process so its peak RSS is its own. The
# order is interleaved (ours, torch, ours, torch, ...) and REPEATS > 1 repeats the whole
# round; a configuration's figure is the median over repeats of each run's median step.
#
# Ours runs with OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE unset, as a user's shell would have
# them (this sandbox presets Haswell kernels); OpenBLAS then picks its AVX-512 kernels.
# PyTorch runs at its best: the OpenBLAS OpenMP build (update-alternatives), forced onto
# the SkylakeX AVX-512 kernels, timed twice per thread count -- with glibc's default malloc
# and with malloc told never to mmap nor trim (PyTorch 1.13 on CPU has no caching
# allocator, so large tensors are fresh pages every step otherwise) -- and the faster of
# the two is the one the ratio uses.
#
# ISA=avx2 runs both sides as on an AVX2 machine: ours with DIVA_KERNELS=avx2, and the
# OpenBLAS of both (our weight gradients, all of PyTorch's products) on its Haswell (AVX2)
# kernels. ISA=avx512 forces our AVX-512 table and OpenBLAS's SkylakeX kernels; ISA=auto
# (the default) leaves our choice to the CPU and gives PyTorch SkylakeX where the CPU has
# AVX-512, OpenBLAS's own choice elsewhere.
#
# Usage: bench/run_train_step_vs_torch.sh            (from the repository root)
# Env:   BUILD=build  THREADS="1 2"  BATCH=256  STEPS=3  WARMUP=1  REPEATS=1  ISA=auto
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${BUILD:-build}
THREADS=${THREADS:-"1 2"}
BATCH=${BATCH:-256}
STEPS=${STEPS:-3}
WARMUP=${WARMUP:-1}
REPEATS=${REPEATS:-1}
ISA=${ISA:-auto}
OURS="$BUILD/bench_train_step"
case "$ISA" in
  avx2) OURS_ENV=(DIVA_KERNELS=avx2 OPENBLAS_CORETYPE=Haswell); TORCH_CORE=(OPENBLAS_CORETYPE=Haswell) ;;
  avx512) OURS_ENV=(DIVA_KERNELS=avx512); TORCH_CORE=(OPENBLAS_CORETYPE=SkylakeX) ;;
  auto)
    OURS_ENV=()
    if grep -qw avx512f /proc/cpuinfo; then TORCH_CORE=(OPENBLAS_CORETYPE=SkylakeX); else TORCH_CORE=(); fi ;;
  *) echo "ISA=$ISA: avx2, avx512 or auto" >&2; exit 2 ;;
esac
[[ -x "$OURS" ]] || { echo "no $OURS: build it first (make -C $BUILD bench_train_step)" >&2; exit 1; }
ARGS=(--batch "$BATCH" --steps "$STEPS" --warmup "$WARMUP")
NOMMAP=(MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1099511627776)
LOG=$(mktemp)
trap 'rm -f "$LOG"' EXIT

run() {  # label, command...; echoes the output and keeps its RESULT line tagged with label
  local label=$1
  shift
  echo "--- $label: $*"
  "$@" 2>&1 | while IFS= read -r line; do
    echo "$line"
    if [[ $line == RESULT* ]]; then echo "$label ${line#RESULT }" >>"$LOG"; fi
  done
}

for r in $(seq 1 "$REPEATS"); do
  for t in $THREADS; do
    echo "=== round $r, $t thread(s)"
    run ours env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE "${OURS_ENV[@]}" "$OURS" --threads "$t" "${ARGS[@]}"
    run torch env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE "${TORCH_CORE[@]}" \
      /usr/bin/python3 bench/torch_fmodel.py --bench --threads "$t" "${ARGS[@]}"
    run torch_nommap env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE "${TORCH_CORE[@]}" "${NOMMAP[@]}" \
      /usr/bin/python3 bench/torch_fmodel.py --bench --threads "$t" "${ARGS[@]}"
  done
done

# Lines: "<label> <who> train_step threads=N samples_per_s=X ms_per_step=Y peak_rss_mb=Z cpu_pct=C".
# cpu % = process CPU time / (wall time x threads): well below 100 means the cores were shared.
echo
echo "=== summary: ISA=$ISA, B=$BATCH, median of $STEPS steps after $WARMUP warm-up, median over $REPEATS round(s)"
awk '
  function median(list,   a, n, i, j, t) {
    n = split(list, a, " ")
    for (i = 1; i <= n; i++) for (j = i + 1; j <= n; j++) if (a[j] + 0 < a[i] + 0) { t = a[i]; a[i] = a[j]; a[j] = t }
    return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2
  }
  {
    label = $1
    split("", v)
    for (i = 3; i <= NF; i++) { split($i, kv, "="); v[kv[1]] = kv[2] }
    key = label SUBSEP v["threads"]
    sps[key] = sps[key] " " v["samples_per_s"]
    rss[key] = rss[key] " " v["peak_rss_mb"]
    cpu[key] = cpu[key] " " v["cpu_pct"]
    threads[v["threads"]] = 1
  }
  END {
    printf "%-8s %-13s %12s %12s %8s\n", "threads", "run", "samples/s", "peak RSS MB", "cpu %"
    for (t = 1; t <= 256; t++) {
      if (!(t in threads)) continue
      for (l = 1; l <= 3; l++) {
        label = l == 1 ? "ours" : l == 2 ? "torch" : "torch_nommap"
        key = label SUBSEP t
        if (!(key in sps)) continue
        s[label] = median(sps[key]); m[label] = median(rss[key])
        printf "%-8s %-13s %12.2f %12.0f %8.0f\n", t, label, s[label], m[label], median(cpu[key])
      }
      best = s["torch"] > s["torch_nommap"] ? "torch" : "torch_nommap"
      printf "%-8s ratio ours / best PyTorch (%s): %.2fx samples/s (target 1.5x), peak memory %.2fx\n\n",
             t, best, s["ours"] / s[best], m["ours"] / m[best]
    }
  }' "$LOG"
