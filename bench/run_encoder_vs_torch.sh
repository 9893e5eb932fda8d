#!/usr/bin/env bash
# Side-by-side TransformerEncoderLayer benchmark: ours (bench_encoder) against the PyTorch
# twin (bench/torch_twin.py), same shapes and thread counts, several alternating rounds,
# medians, and the ratio.
#
# PyTorch is measured at its best (DESIGN.md section 9): Debian's python3-torch on the
# OpenMP build of OpenBLAS with OPENBLAS_CORETYPE=SkylakeX (AVX-512 kernels), once with
# glibc's default malloc and once with every allocator setting below; the faster of the
# variants counts. Ours runs with OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE unset, as for a
# user whose environment sets nothing (OpenBLAS then detects its AVX-512 kernels).
#
# Usage: bench/run_encoder_vs_torch.sh [BUILD_DIR] [ROUNDS]
#   env THREADS="1 2" STEPS=20 FRAMES=2000 to change the defaults.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
build=${1:-$here/../build-bench}
rounds=${2:-3}
threads=${THREADS:-1 2}
steps=${STEPS:-20}
frames=${FRAMES:-2000}
ours=$build/bench_encoder
[[ -x $ours ]] || { echo "no $ours: build it first (cmake -S . -B build-bench && make -C build-bench bench_encoder)" >&2; exit 1; }
[[ -x /usr/bin/python3 ]] && /usr/bin/python3 -c "import torch" 2>/dev/null ||
  { echo "needs Debian's /usr/bin/python3 with python3-torch" >&2; exit 1; }

# PyTorch allocator variants: glibc defaults; and malloc told to keep big blocks on the
# heap (no mmap / munmap and fresh page faults for every large tensor, every step).
declare -A torch_env=(
  [default]=""
  [nommap]="MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=17179869184 MALLOC_TOP_PAD_=268435456"
)

log=$(mktemp)
trap 'rm -f "$log"' EXIT
tlist=$(echo $threads | tr ' ' ',')
for r in $(seq 1 "$rounds"); do
  for t in $threads; do
    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE "$ours" --threads "$t" --steps "$steps" --frames "$frames" |
      sed "s/^RESULT ours /RESULT ours-default /" | tee -a "$log" | grep -v RESULT | sed 's/^/  ours  /'
    for v in "${!torch_env[@]}"; do
      env -u OPENBLAS_L2_SIZE OPENBLAS_CORETYPE=SkylakeX ${torch_env[$v]} /usr/bin/python3 "$here/torch_twin.py" \
        --threads "$t" --steps "$steps" --frames "$frames" |
        sed "s/^RESULT torch /RESULT torch-$v /" | tee -a "$log" | grep -v RESULT | sed "s/^/  torch($v)  /"
    done
  done
  echo "-- round $r of $rounds done"
done

# Median per (side, mode, threads) over the rounds, then the best PyTorch variant.
awk -v tl="$tlist" '
  function median(key,   n, i, j, tmp, a) {
    n = split(vals[key], a, " ")
    for (i = 1; i <= n; i++) for (j = i + 1; j <= n; j++) if (a[j] < a[i]) { tmp = a[i]; a[i] = a[j]; a[j] = tmp }
    return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2
  }
  /^RESULT/ {
    side = $2; mode = $3; split($4, th, "="); t = th[2]
    for (k = 5; k <= NF; k++) { split($k, kv, "="); vals[side "|" mode "|" t "|" kv[1]] = vals[side "|" mode "|" t "|" kv[1]] " " kv[2]; sides[side] = 1 }
  }
  END {
    n = split(tl, ts, ",")
    printf "\n%-8s %-10s %14s %14s %14s %8s\n", "threads", "", "ours", "torch default", "torch nommap", "ratio"
    for (i = 1; i <= n; i++) {
      t = ts[i]
      o = median("ours-default|train|" t "|samples_per_s")
      d = median("torch-default|train|" t "|samples_per_s"); m = median("torch-nommap|train|" t "|samples_per_s")
      best = d > m ? d : m
      printf "%-8s %-10s %14.1f %14.1f %14.1f %7.2fx  (samples/s, fwd+bwd B=256; ratio vs the faster torch)\n", t, "train", o, d, m, o / best
      # CPU time per step: with one thread it does not depend on how much of the core other
      # processes took, so it is the robust figure on a shared machine.
      o = median("ours-default|train|" t "|cpu_ms_per_step")
      d = median("torch-default|train|" t "|cpu_ms_per_step"); m = median("torch-nommap|train|" t "|cpu_ms_per_step")
      best = d < m ? d : m
      printf "%-8s %-10s %14.1f %14.1f %14.1f %7.2fx  (CPU ms per step; ratio = torch / ours)\n", t, "train cpu", o, d, m, best / o
    }
    for (i = 1; i <= n; i++) {
      t = ts[i]
      o = median("ours-default|frame|" t "|median_us"); op = median("ours-default|frame|" t "|p99_us")
      d = median("torch-default|frame|" t "|median_us"); m = median("torch-nommap|frame|" t "|median_us")
      dp = median("torch-default|frame|" t "|p99_us"); mp = median("torch-nommap|frame|" t "|p99_us")
      best = d < m ? d : m
      printf "%-8s %-10s %14.1f %14.1f %14.1f %7.2fx  (median us, fwd B=1; ratio = torch / ours)\n", t, "frame", o, d, m, best / o
      printf "%-8s %-10s %14.1f %14.1f %14.1f\n", t, "frame p99", op, dp, mp
    }
  }' "$log"
