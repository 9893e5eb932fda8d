#!/usr/bin/env bash
# Do two divatrain binaries train the same? Runs both on the same configs, seed and thread
# count and compares their logs exactly: train_log.csv (every loss term, the rate and the
# gradient norm of every step; the wall-clock seconds column left out) and val_log.csv.
# For a change that must not move the numbers (a refactor of the trainer): build the
# baseline first, e.g. git worktree add /tmp/base main && scripts/build.sh there.
#   scripts/same_training.sh BASE_DIVATRAIN NEW_DIVATRAIN [WORKDIR]
# Two runs of configs/ci.toml: as it is, and with scheduled sampling, a cosine schedule
# with warm-up, per-sample dropout and [augment] on (about a minute each on 2 cores).
# Exit 1 when any log differs.
set -euo pipefail
[ $# -ge 2 ] || { echo "usage: $0 BASE_DIVATRAIN NEW_DIVATRAIN [WORKDIR]" >&2; exit 2; }
base=$1 new=$2 work=${3:-$(mktemp -d)}
mkdir -p "$work"
cfg="$(cd "$(dirname "$0")/.." && pwd)/configs/ci.toml"
common=(--config "$cfg" --threads 2 --no-report --set "data.gen_dir=\"$work/data\"")
extra=(--set cvae.prev_rollout=0.5 --set cvae.prev_rollout_ramp=20 --set 'optim.schedule="cosine"'
       --set optim.warmup_steps=5 --set 'cvae.prev_dropout_mode="sample"' --set augment.pos_noise=0.01
       --set augment.imu_noise=0.5 --set train.steps=40 --set train.val_every=15)
# train_log.csv without its last column (seconds); any other log as it is.
rows() { if [ "$(basename "$1")" = train_log.csv ]; then sed 's/,[^,]*$//' "$1"; else cat "$1"; fi; }
status=0
for run in plain varied; do
  args=("${common[@]}")
  [ $run = varied ] && args+=("${extra[@]}")
  for who in base new; do
    bin=$base
    [ $who = new ] && bin=$new
    "$bin" train "${args[@]}" --out "$work/$run-$who" > "$work/$run-$who.out" 2>&1 ||
      { echo "$run: $bin failed (see $work/$run-$who.out)"; exit 1; }
  done
  for f in train_log.csv val_log.csv; do
    if cmp -s <(rows "$work/$run-base/$f") <(rows "$work/$run-new/$f"); then
      echo "$run: $f equal ($(wc -l < "$work/$run-new/$f") lines)"
    else
      echo "$run: $f DIFFERS: diff $work/$run-base/$f $work/$run-new/$f"
      status=1
    fi
  done
done
exit $status
