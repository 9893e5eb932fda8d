#!/usr/bin/env bash
# The data-parallel checks (issue 16, docs/DISTRIBUTED.md) on this machine: configs/ci.toml
# with train.chunk, one thread per rank, ranks oversubscribed on the cores there are.
#
#   scripts/mpi_check.sh [--build DIR] [--out DIR] [equal|resume|signal|killed|shard|all ...]
#
#   equal   the weights, buffers and Adam moments of 1 process and of mpirun -np 2 and 4 are
#           bitwise the same (h5diff of /model and /optim), with scheduled sampling, dropout,
#           the CVAE noise and tracker augmentation on, the gradients reduced after the
#           backward or in buckets during it
#   resume  a run stopped after 6 steps on 2 ranks and resumed on 1 (and on 4) ends with
#           the uninterrupted run's weights
#   signal  SIGINT to rank 1 alone: every rank stops at the same step, rank 0 writes the
#           checkpoint, and resuming from it ends with the uninterrupted run's weights
#   killed  SIGKILL to rank 1: the job ends within 20 s with a non-zero status, never
#           hangs, and the last checkpoint still resumes
#   shard   data.shard (one share of the clips per chunk): 1 process and 2 and 4 ranks end
#           bitwise equal, each rank of 2 and 4 reads only its shares' clips (its log line),
#           and a run stopped on 4 ranks resumes on 2 to the same weights
# ctest runs each (mpi_equal, mpi_resume, mpi_signal, mpi_killed, mpi_shard). Prints "mpi_check: <name>
# ok" per check and exits non-zero at the first failure.
set -euo pipefail
cd "$(dirname "$0")/.."
build=build out=""
checks=()
while [ $# -gt 0 ]; do
  case "$1" in
    --build) build="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    equal|resume|signal|killed|shard) checks+=("$1"); shift ;;
    all) checks+=(equal resume signal killed shard); shift ;;
    -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
    *) echo "mpi_check.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
[ ${#checks[@]} -gt 0 ] || checks=(equal resume signal killed shard)
bin="$build/divatrain"
[ -x "$bin" ] || { echo "mpi_check.sh: no $bin (build first)" >&2; exit 2; }
command -v mpirun > /dev/null || { echo "mpi_check.sh: no mpirun (apt-get install openmpi-bin)" >&2; exit 2; }
command -v h5diff > /dev/null || { echo "mpi_check.sh: no h5diff (apt-get install hdf5-tools)" >&2; exit 2; }
[ -n "$out" ] || out="$build/mpi_check"
rm -rf "$out"
mkdir -p "$out"
out="$(cd "$out" && pwd)"
# Open MPI refuses root unless told; the ranks share this machine's cores.
if [ "$(id -u)" = 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
mpi=(mpirun --oversubscribe --bind-to none)
common=(-c configs/ci.toml --no-report --threads 1 --set train.chunk=4 --set train.val_every=1000000
        --set "data.gen_dir=\"$out/data\"" --set cvae.prev_rollout=0.5 --set augment.pos_noise=0.01
        --set augment.imu_noise=0.5)
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1

fail() { echo "mpi_check: FAIL: $*" >&2; exit 1; }
# train NAME NP STEPS [extra divatrain args]: NP 0 runs one process without mpirun.
train() {
  local name="$1" np="$2" steps="$3"
  shift 3
  local cmd=("$bin" train "${common[@]}" --set train.steps="$steps" --out "$out/$name" "$@")
  [ "$np" = 0 ] || cmd=("${mpi[@]}" -np "$np" "${cmd[@]}")
  "${cmd[@]}" > "$out/$name.log" 2>&1 || fail "$name: exit status $? (log $out/$name.log)"
}
# same A B: the two runs' weights, buffers and Adam moments are bitwise equal.
same() {
  for g in /model /optim; do
    h5diff "$out/$1/last.h5" "$out/$2/last.h5" "$g" "$g" > "$out/diff-$1-$2.txt" 2>&1 ||
      fail "$1 and $2 differ in $g ($out/diff-$1-$2.txt)"
  done
}
# rank_pid NAME R: the pid of rank R of the job whose output is $out/NAME.
rank_pid() {
  local p
  for p in $(pgrep -f "divatrain train .*--out $out/$1( |$)" || true); do
    if tr '\0' '\n' < "/proc/$p/environ" 2> /dev/null | grep -qx "OMPI_COMM_WORLD_RANK=$2"; then
      echo "$p"
      return
    fi
  done
}
# wait_for FILE SECONDS
wait_for() {
  local i
  for ((i = 0; i < $2 * 10; ++i)); do
    [ -e "$1" ] && return 0
    sleep 0.1
  done
  return 1
}
step_of() { h5dump -a /step "$1" 2> /dev/null | awk '/\(0\)/ { print $2 }'; }
# start_long NAME: a 2-rank run without end in the background (its mpirun's pid in $job),
# once its first checkpoint is written; prints the pid of its rank 1.
start_long() {
  "${mpi[@]}" -np 2 "$bin" train "${common[@]}" --set train.steps=1000000 --set train.checkpoint_every=10 \
    --out "$out/$1" > "$out/$1.log" 2>&1 &
  job=$!
  wait_for "$out/$1/last.h5" 60 || fail "$1: no checkpoint after 60 s"
  rank1=$(rank_pid "$1" 1)
  [ -n "$rank1" ] || fail "$1: rank 1 not found"
}

# The dataset once, by a one-process run, so that the timed checks below do not make it.
train data 0 1
ref_steps=40
train ref 0 $ref_steps

for c in "${checks[@]}"; do
  case "$c" in
    equal)
      # Gradients reduced after the backward (bucket_mb 0, the default), in one bucket
      # overlapping it (4 MB holds the whole ci model), and in buckets of 2 kB (many).
      train np2 2 $ref_steps
      train np2o 2 $ref_steps --set train.bucket_mb=4
      train np4 4 $ref_steps --set train.bucket_mb=0.002
      same ref np2
      same ref np2o
      same ref np4
      grep -q "data parallel: 4 ranks" "$out/np4.log" || fail "np4: no 'data parallel: 4 ranks' line in its log"
      grep -q "buckets of 0.002 MB during the backward" "$out/np4.log" || fail "np4: its log does not say it overlapped"
      ;;
    resume)
      train part 2 6
      cp -r "$out/part" "$out/part4"
      train part 0 $ref_steps --resume "$out/part/last.h5"
      same ref part
      train part4 4 $ref_steps --resume "$out/part4/last.h5"
      same ref part4
      ;;
    signal)
      start_long sig
      kill -INT "$rank1"
      set +e
      timeout 60 tail --pid=$job -f /dev/null
      set -e
      kill -0 $job 2> /dev/null && { kill -9 $job; fail "signal: the job did not stop within 60 s of SIGINT to rank 1"; }
      wait $job || true
      grep -q "stopped at step" "$out/sig.log" || fail "signal: rank 0 did not write the stop checkpoint ($out/sig.log)"
      s=$(step_of "$out/sig/last.h5")
      [ -n "$s" ] && [ "$s" -gt 0 ] || fail "signal: cannot read the step of $out/sig/last.h5"
      total=$((s + 5))
      train sig 0 $total --resume "$out/sig/last.h5"
      train sigref 0 $total
      same sigref sig
      echo "mpi_check: (signal: stopped at step $s on both ranks, resumed to $total)"
      ;;
    shard)
      # 6 s clips: 6 training clips dealt into the 4 shares of a batch.
      sh=(--set data.shard=true --set data.gen_clip_seconds=6 --set "data.gen_dir=\"$out/data6\"")
      train shard1 0 $ref_steps "${sh[@]}"
      train shard2 2 $ref_steps "${sh[@]}"
      train shard4 4 $ref_steps "${sh[@]}" --set train.bucket_mb=0.002
      same shard1 shard2
      same shard1 shard4
      # Each rank's clips: its log line, fewer than all, together all.
      total=$(sed -n 's/.*data: \([0-9]*\) training clips, .* dealt into 4 shares.*/\1/p' "$out/shard1.log")
      [ -n "$total" ] || fail "shard1: no 'dealt into 4 shares' line in its log"
      for np in 2 4; do
        counts=$(sed -n 's/.*data: rank [0-9]* reads shares [0-9]*-[0-9]*: \([0-9]*\) clips.*/\1/p' "$out/shard$np.log")
        [ "$(echo "$counts" | wc -l)" = "$np" ] || fail "shard$np: not $np 'rank R reads shares' lines in its log"
        sum=0
        for n in $counts; do
          [ "$n" -lt "$total" ] || fail "shard$np: a rank reads $n of the $total training clips"
          sum=$((sum + n))
        done
        [ "$sum" = "$total" ] || fail "shard$np: the ranks read $sum clips, the split has $total"
        echo "mpi_check: (shard: $np ranks read" $counts "of the $total training clips)"
      done
      train shardp 4 6 "${sh[@]}"
      train shardp 2 $ref_steps "${sh[@]}" --resume "$out/shardp/last.h5"
      same shard1 shardp
      ;;
    killed)
      start_long kill
      t0=$(date +%s.%N)
      kill -9 "$rank1"
      set +e
      timeout 20 tail --pid=$job -f /dev/null
      set -e
      if kill -0 $job 2> /dev/null; then
        pkill -9 -f "divatrain train .*--out $out/kill" || true
        kill -9 $job || true
        fail "killed: the job still ran 20 s after rank 1 was killed"
      fi
      rc=0
      wait $job || rc=$?
      t1=$(date +%s.%N)
      [ $rc -ne 0 ] || fail "killed: mpirun exited 0 after a rank was killed"
      s=$(step_of "$out/kill/last.h5")
      [ -n "$s" ] || fail "killed: $out/kill/last.h5 does not load"
      train kill 0 $((s + 2)) --resume "$out/kill/last.h5"
      echo "mpi_check: (killed: the job ended $(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.1f", b - a }') s after" \
        "rank 1 was killed, status $rc; last.h5 at step $s resumed)"
      ;;
  esac
  echo "mpi_check: $c ok"
done
