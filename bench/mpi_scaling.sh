#!/usr/bin/env bash
# Data-parallel scaling on this machine (issue 16, docs/DISTRIBUTED.md): training samples/s
# of the same config, all in this one run, against the single-process twin:
#   1p x 2t        one process, 2 threads, the whole batch at once (train.chunk 0)
#   1p x 2t chunk  one process, 2 threads, the batch chunk by chunk (what the ranks split)
#   1p x 1t chunk  one process, 1 thread, chunk by chunk (one rank's work at N = 2, alone)
#   2r x 1t        mpirun -np 2, 1 thread each, the gradient reduced after the backward
#   2r x 1t ovl    mpirun -np 2, 1 thread each, reduced in buckets during the backward
#   2r x 1t shard  mpirun -np 2, 1 thread each, data.shard (each rank reads its shares'
#                  clips), set against ranks2 for the ranks' memory
# with the seconds per step in collectives and the part the step waited for, and each
# rank's peak memory. samples/s is
# train.batch x steps over the train_log.csv seconds of the steps after the warm-up.
#
#   bench/mpi_scaling.sh [--config configs/quick.toml] [--steps 30] [--warmup 5] [--chunk 16]
#                        [--runs one2,chunk2,chunk1,ranks2,ranks2o,ranks2s] [--set key=value ...]
#                        [--build build] [--out build/mpi_scaling]
#   (--set goes to every run, e.g. the paper config on a smaller dataset:
#    --config configs/paper.toml --chunk 32 --set data.gen_hours=1 ...)
set -euo pipefail
cd "$(dirname "$0")/.."
config=configs/quick.toml steps=30 warmup=5 chunk=16 build=build out="" runs="one2,chunk2,chunk1,ranks2,ranks2o,ranks2s"
sets=()
while [ $# -gt 0 ]; do
  case "$1" in
    --config) config="$2"; shift 2 ;;
    --steps) steps="$2"; shift 2 ;;
    --warmup) warmup="$2"; shift 2 ;;
    --chunk) chunk="$2"; shift 2 ;;
    --runs) runs="$2"; shift 2 ;;
    --set) sets+=(--set "$2"); shift 2 ;;
    --build) build="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    -h|--help) sed -n '2,17p' "$0"; exit 0 ;;
    *) echo "mpi_scaling.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
bin="$build/divatrain"
[ -x "$bin" ] || { echo "mpi_scaling.sh: no $bin (build first)" >&2; exit 2; }
[ -n "$out" ] || out="$build/mpi_scaling"
mkdir -p "$out"
out="$(cd "$out" && pwd)"
if [ "$(id -u)" = 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
common=(-c "$config" --set train.steps="$steps" --set train.val_every=1000000
        --set train.checkpoint_every=1000000 --set "data.gen_dir=\"$out/data\"" "${sets[@]}")
"$bin" data "${common[@]}" > "$out/data.log" 2>&1

# run NAME NP THREADS CHUNK BUCKET_MB [SHARD]
run() {
  local name="$1" np="$2" th="$3" ch="$4" bucket="$5" shard="${6:-false}"
  rm -rf "${out:?}/$name"
  local cmd=("$bin" train "${common[@]}" --no-report --threads "$th" --set train.chunk="$ch" --set train.bucket_mb="$bucket"
             --set data.shard="$shard" --out "$out/$name")
  [ "$np" = 0 ] || cmd=(mpirun --oversubscribe --bind-to none -np "$np" "${cmd[@]}")
  OMP_NUM_THREADS="$th" "${cmd[@]}" > "$out/$name.log" 2>&1 || { echo "mpi_scaling.sh: $name failed ($out/$name.log)" >&2; exit 1; }
}
want() { [[ ",$runs," == *",$1,"* ]]; }
want one2 || { echo "mpi_scaling.sh: --runs must include one2 (the twin every ratio is against)" >&2; exit 2; }
run one2 0 2 0 0
want chunk2 && run chunk2 0 2 "$chunk" 0
want chunk1 && run chunk1 0 1 "$chunk" 0
want ranks2 && run ranks2 2 1 "$chunk" 0
want ranks2o && run ranks2o 2 1 "$chunk" 4
want ranks2s && run ranks2s 2 1 "$chunk" 0 true

batch=$(grep -o "steps of batch [0-9]*" "$out/one2.log" | awk '{ print $4 }')
rate() {  # samples/s over the steps after the warm-up
  awk -F, -v w="$warmup" -v b="$batch" 'NR == 1 { for (i = 1; i <= NF; ++i) if ($i == "seconds") c = i; next }
    NR == w + 1 { s0 = $c; n0 = NR } { s1 = $c; n1 = NR } END { printf "%.1f", b * (n1 - n0) / (s1 - s0) }' "$out/$1/train_log.csv"
}
comm() {  # seconds per step in collectives, and waited for (rank 0's totals over the steps)
  sed -n 's/.*rank 0 spent \([0-9.]*\) s in collectives, \([0-9.]*\) s of it.*/\1 \2/p' "$out/$1.log" |
    awk -v n="$steps" '{ printf "%.4f %.4f", $1 / n, $2 / n }'
}
base=$(rate one2)
echo "mpi_scaling: $config, batch $batch, chunk $chunk, $steps steps ($warmup warm-up), $(nproc) cores; $(grep -ho 'Open MPI v[0-9.]*' "$out"/ranks2*.log 2> /dev/null | head -1)"
peak() {  # each rank's peak memory, MB
  sed -n 's/^data parallel: peak memory per rank: \(.*\) MB$/\1/p' "$out/$1.log" | tr ' ' '/'
}
printf '%-16s %10s %8s %14s %14s %12s\n' run samples/s ratio comm_s/step waited_s/step peak_MB
for r in one2:"1p x 2t" chunk2:"1p x 2t chunk" chunk1:"1p x 1t chunk" ranks2:"2r x 1t" ranks2o:"2r x 1t ovl" \
         ranks2s:"2r x 1t shard"; do
  name="${r%%:*}" label="${r#*:}"
  want "$name" || continue
  v=$(rate "$name")
  c=$(comm "$name")
  [ -n "$c" ] || c="- -"
  m=$(peak "$name")
  printf '%-16s %10s %8s %14s %14s %12s\n' "$label" "$v" "$(awk -v a="$v" -v b="$base" 'BEGIN { printf "%.3f", a / b }')" $c "${m:--}"
done
echo "mpi_scaling: ratios against '1p x 2t' (the single-process 2-thread twin, same run)"
