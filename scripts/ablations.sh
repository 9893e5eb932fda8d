#!/usr/bin/env bash
# The paper's ablations on generated data (Tables 2, 5, 6, 7, and the exposure-bias check
# of the lower-body feedback) under one protocol (models/README.md, "The protocol"):
#   - every variant of configs/ablations/ (each `base = "../ablation.toml"` plus the key it
#     ablates) is trained for each step budget (--budgets: steps of the reference DivaTrack,
#     the largest last; a learning curve over the budgets) and each seed (--seeds);
#   - the variants whose steps cost a different time (--wallclock: the baselines, single
#     streams, scheduled sampling) are also trained at equal wall-clock: as many steps as
#     they run in the seconds the reference took for that budget and seed, both measured
#     on this machine from train_log.csv's `seconds`;
#   - every model is evaluated with divaeval on the whole clips of the test split (its
#     subjects are held out; the script checks there are at least 6 and that they cover
#     every category), with the lower-body feedback and, for --nofeedback variants (two-
#     stream models), also without it and with the ground-truth history; the reference
#     also with ground-truth contacts (Table 6);
#   - every cell is the mean over the seeds +- the half-width of its 95 % t-interval; each
#     contact accuracy has the trivial prior ("always in contact") beside it.
#
#   scripts/ablations.sh                          # the full protocol (hours; see --plan)
#   scripts/ablations.sh --plan                   # what it would train and evaluate, nothing run
#   scripts/ablations.sh --budgets "100 200 400" --seeds "1 2"   # a smaller one
#   scripts/ablations.sh --mini                   # CI miniature: tiny model and data, a few steps
#   THREADS=1 scripts/ablations.sh & THREADS=1 scripts/ablations.sh   # two instances share the runs
#   scripts/ablations.sh --cells results/protocol --budgets 1200 --seeds 1   # a slice, kept
#   scripts/ablations.sh --cells results/protocol --tables     # the tables of what is there
#
# --cells DIR keeps each finished run's small outputs (train.log, a thinned train_log.csv
# whose last row has the run's seconds, steps, eval*.csv/.txt, machine.txt: the CPU, threads,
# commit and date) in DIR/<variant>/<mode><budget>/seed<S>/, and counts the cells already
# there as finished: slices run in different sessions (runs/ is not kept) add up to the
# protocol, and the tables are built from all of them. Equal wall-clock compares a run's
# seconds with the reference's of the same budget and seed: run a seed's slice (every
# variant) on one machine, as machine.txt lets one check. --tables trains and evaluates
# nothing: it prints the tables of the runs and cells there, a cell without runs as
# "missing" (a slice may have run only some variants at a budget).
#
# Runs go to OUT/<variant>/<steps|wall><budget>/seed<S>/ (train.log, train_log.csv,
# last.h5, eval*.csv/.txt); a finished run or evaluation is not redone, an interrupted run
# resumes; the tables are printed at the end (and into OUT/tables.txt). Do not edit this
# file while an instance runs (bash reads it as it goes).
set -euo pipefail
cd "$(dirname "$0")/.."

seeds="1 2 3"
budgets="300 600 1200"
variants="blend blend_weights rollout no_contacts accel_none accel_fd proj_only traj_only traj_nofallback avatarposer regress"
wallclock="avatarposer regress proj_only traj_only rollout"
nofeedback="blend blend_weights rollout"
ref=blend
out=runs/ablations
cells=""
mini=0
plan=0
tables_only=0
threads=${THREADS:-2}
min_test_subjects=6
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --seeds) seeds="$2"; shift 2 ;;
    --budgets) budgets="$2"; shift 2 ;;
    --variants) variants="$2"; shift 2 ;;
    --wallclock) wallclock="$2"; shift 2 ;;
    --nofeedback) nofeedback="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --cells) cells="$2"; shift 2 ;;
    --mini) mini=1; shift ;;
    --plan) plan=1; shift ;;
    --tables) tables_only=1; shift ;;
    --threads) threads="$2"; shift 2 ;;
    --set) extra+=(--set "$2"); shift 2 ;;
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
    *) echo "ablations.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
if [ "$mini" = 1 ]; then
  # The ci.toml model and data at a few steps: checks that every variant trains, evaluates
  # and lands in the tables; the numbers mean nothing.
  out=${out%/}-mini
  [ "$tables_only" = 1 ] || rm -rf "$out"  # a miniature always runs from scratch
  seeds="1 2"
  budgets="6"
  min_test_subjects=1
  extra+=(--set 'model.dim=16' --set 'model.heads=2' --set 'model.layers=1' --set 'model.ff=32'
          --set 'model.latent=8' --set 'model.dec_hidden=8' --set 'model.dec_kernel=9'
          --set 'train.batch=16' --set 'optim.warmup_steps=0' --set 'cvae.prev_rollout_ramp=0'
          --set 'eval.val_clips=1' --set 'eval.val_max_frames=40'
          --set "data.gen_dir=\"$out/data\"" --set 'data.gen_subjects=4' --set 'data.gen_test_subjects=1'
          --set 'data.gen_val_subjects=1' --set 'data.gen_hours=0.02' --set 'data.gen_clip_seconds=18'
          --set 'data.stride=4' --set 'data.norm_windows=2000')
  eval_frames=(--max-frames 60)
else
  eval_frames=()  # whole test clips
fi
in_list() { case " $2 " in *" $1 "*) return 0 ;; esac; return 1; }
max_budget=0
for b in $budgets; do [ "$b" -gt "$max_budget" ] && max_budget=$b; done
for v in $variants; do
  [ -f "configs/ablations/$v.toml" ] || { echo "ablations.sh: no configs/ablations/$v.toml" >&2; exit 2; }
done
in_list "$ref" "$variants" || { echo "ablations.sh: the reference variant '$ref' must be among --variants" >&2; exit 2; }

n_seeds=$(echo $seeds | wc -w)
n_budgets=$(echo $budgets | wc -w)
n_wall=0
for v in $wallclock; do in_list "$v" "$variants" && n_wall=$((n_wall + 1)); done
n_var=$(echo $variants | wc -w)
n_runs=$(( (n_var + n_wall) * n_seeds * n_budgets ))
steps_total=0
for b in $budgets; do steps_total=$((steps_total + b)); done
echo "ablations: $n_var variants ($variants), $n_wall also at equal wall-clock ($wallclock); seeds: $seeds;"
echo "  budgets (steps of the reference '$ref'): $budgets; $n_runs training runs, about $(( (n_var + n_wall) * n_seeds * steps_total )) reference-step equivalents;"
echo "  evaluated on the whole test clips ($([ "$mini" = 1 ] && echo "mini: 60 frames" || echo all frames)), $threads threads; runs in $out"
[ "$plan" = 1 ] && exit 0
[ "$tables_only" = 1 ] && echo "  --tables: nothing is trained or evaluated; the tables of the runs and cells there"

if [ -z "${DIVA_BIN:-}" ]; then
  scripts/build.sh > /dev/null
  DIVA_BIN=build
fi
mkdir -p "$out"
# Cells kept by earlier slices count as finished runs here.
if [ -n "$cells" ] && [ -d "$cells" ]; then
  for c in "$cells"/*/*/seed*; do
    [ -f "$c/trained" ] || continue
    rel=${c#"$cells"/}
    [ -f "$out/$rel/trained" ] && continue
    mkdir -p "$out/$rel"
    cp "$c"/* "$out/$rel/"
  done
fi
# keep_cell DIR: a finished run's small outputs into the cells.
keep_cell() {
  [ -n "$cells" ] || return 0
  local rel=${1#"$out"/}
  local k="$cells/$rel"
  mkdir -p "$k"
  cp "$1/trained" "$1/steps" "$1/train.log" "$1"/eval*.csv "$1"/eval*.txt "$k/"
  # Every 100th step and the last (train_seconds reads the last row).
  awk -F, 'NR == 1 || $1 % 100 == 0 { print; printed = 1; next } { last = $0; printed = 0 } END { if (!printed) print last }' \
    "$1/train_log.csv" > "$k/train_log.csv"
  [ -f "$k/machine.txt" ] || {
    echo "cpu: $(lscpu 2> /dev/null | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores, $threads threads"
    echo "commit: $(git rev-parse --short HEAD 2> /dev/null || echo '?')"
    echo "date: $(date -u +%Y-%m-%dT%H:%MZ)"
  } > "$k/machine.txt"
}
# The shared dataset first, once, even with several instances starting together.
data_dir=$(flock "$out/.data.lock" "$DIVA_BIN/divatrain" data --config configs/ablation.toml "${extra[@]}" |
           sed -n 's/^dataset: //p')
[ -f "$data_dir/manifest.tsv" ] || { echo "ablations.sh: no dataset at '$data_dir'" >&2; exit 1; }
# The test split: enough held-out subjects, every category of the dataset among them.
awk -F'\t' -v need="$min_test_subjects" -v mini="$mini" '
  NR == 1 { next }
  { n = split($7, cs, ","); for (i = 1; i <= n; ++i) { all[cs[i]] = 1; if ($3 == "test") test[cs[i]] = 1 } }
  $3 == "test" { subj[$2] = 1 }
  END {
    ns = 0; for (s in subj) ++ns
    miss = ""; for (c in all) if (!(c in test)) miss = miss " " c
    printf "test split: %d subjects, %s\n", ns, miss == "" ? "every category" : "lacks" miss
    if (ns < need || miss != "") { if (mini) print "  (mini: not enforced)"; else exit 1 }
  }' "$data_dir/manifest.tsv" ||
  { echo "ablations.sh: the test split of $data_dir needs >= $min_test_subjects subjects covering every category (configs/ablation.toml data.gen_*)" >&2; exit 1; }

# A run belongs to the instance that creates its lock (several may share the work, e.g.
# one per core); a lock whose process is gone is taken over.
take_lock() {
  local lock="$1"
  if mkdir "$lock" 2> /dev/null; then echo $$ > "$lock/pid"; return 0; fi
  local pid
  pid=$(cat "$lock/pid" 2> /dev/null || echo "")
  if [ -n "$pid" ] && kill -0 "$pid" 2> /dev/null; then return 1; fi
  echo "   (taking over the stale lock $lock of process ${pid:-?})"
  rm -rf "$lock"
  mkdir "$lock" 2> /dev/null || return 1
  echo $$ > "$lock/pid"
}

# Training seconds (validation excluded) of a finished run: train_log.csv's last `seconds`.
train_seconds() { awk -F, 'NR == 1 { for (i = 1; i <= NF; ++i) if ($i == "seconds") c = i; next } END { print $c }' "$1/train_log.csv"; }

# run VARIANT MODE BUDGET SEED STEPS: trains (or resumes) and evaluates one run.
run() {
  local v="$1" mode="$2" budget="$3" seed="$4" steps="$5"
  local dir="$out/$v/$mode$budget/seed$seed"
  # Its evaluations: the online protocol; with no history and the ground-truth history
  # (--nofeedback variants); with ground-truth contacts (the reference).
  local evals=eval need=0 e
  in_list "$v" "$nofeedback" && evals="$evals eval_nofb eval_gthist"
  [ "$v" = "$ref" ] && evals="$evals eval_oracle"
  for e in $evals; do [ -f "$dir/$e.csv" ] || need=1; done
  if [ -f "$dir/trained" ] && [ "$need" = 0 ]; then
    [ -z "$cells" ] || [ -f "$cells/${dir#"$out"/}/trained" ] || keep_cell "$dir"
    return 0
  fi
  mkdir -p "$(dirname "$dir")"
  if ! take_lock "$dir.lock"; then echo "== $v $mode$budget seed $seed: another instance has it"; busy=1; return 0; fi
  trap 'rm -rf "$dir.lock"' EXIT
  mkdir -p "$dir"
  if [ -f "$dir/trained" ]; then
    echo "== $v $mode$budget seed $seed: trained already, evaluating"
  else
    local resume=()
    [ -f "$dir/last.h5" ] && resume=(--resume "$dir/last.h5") && echo "   (resuming $dir/last.h5)"
    echo "== $v $mode$budget seed $seed: training $steps steps"
    "$DIVA_BIN/divatrain" train --config "configs/ablations/$v.toml" "${extra[@]}" --set "train.seed=$seed" \
      --set "train.steps=$steps" --set "train.val_every=$steps" --set "train.checkpoint_every=$(( (steps + 3) / 4 ))" \
      --set "train.log_every=$(( (steps + 9) / 10 ))" --out "$dir" --threads "$threads" "${resume[@]}" >> "$dir/train.log"
    echo "$steps" > "$dir/steps"
    touch "$dir/trained"
  fi
  evaluate() {  # evaluate NAME [divaeval flags]
    local name="$1"; shift
    [ -f "$dir/$name.csv" ] && return 0
    if ! "$DIVA_BIN/divaeval" "$dir/last.h5" "${eval_frames[@]}" --threads "$threads" "$@" \
        --csv "$dir/$name.tmp.csv" > "$dir/$name.txt" 2> "$dir/$name.err"; then
      echo "ablations.sh: divaeval failed on $dir/last.h5:" >&2
      cat "$dir/$name.err" >&2
      exit 1
    fi
    mv "$dir/$name.tmp.csv" "$dir/$name.csv"
  }
  for e in $evals; do
    case "$e" in
      eval) evaluate eval ;;
      eval_nofb) evaluate eval_nofb --no-feedback ;;
      eval_gthist) evaluate eval_gthist --oracle-history ;;
      eval_oracle) evaluate eval_oracle --oracle-contacts ;;
    esac
  done
  keep_cell "$dir"
  rm -rf "$dir.lock"
  trap - EXIT
}

busy=0
# Equal steps: every variant, budget and seed.
[ "$tables_only" = 1 ] && budgets_run="" || budgets_run=$budgets
for budget in $budgets_run; do
  for seed in $seeds; do
    for v in $variants; do run "$v" steps "$budget" "$seed" "$budget"; done
  done
done
# Equal wall-clock: the reference's seconds for this budget and seed times the variant's own
# rate (steps per second in its equal-step run of the same budget and seed).
for budget in $budgets_run; do
  for seed in $seeds; do
    r="$out/$ref/steps$budget/seed$seed"
    for v in $wallclock; do
      in_list "$v" "$variants" || continue
      own="$out/$v/steps$budget/seed$seed"
      if [ ! -f "$r/trained" ] || [ ! -f "$own/trained" ]; then busy=1; continue; fi
      steps=$(awk -v b="$budget" -v tr="$(train_seconds "$r")" -v tv="$(train_seconds "$own")" \
              'BEGIN { s = int(b * tr / tv + 0.5); print s < 1 ? 1 : s }')
      run "$v" wall "$budget" "$seed" "$steps"
    done
  done
done
if [ "$busy" = 1 ] || ls -d "$out"/*/*/*.lock > /dev/null 2>&1; then
  echo "== other instances are still running; run again when they finish for the tables"
  exit 0
fi

# The results in long form: variant, mode, budget, seed, file, row, metric, value; each
# run's steps and training seconds as file "train".
results="$out/results.tsv"
for dir in "$out"/*/*/seed*; do
  [ -f "$dir/trained" ] || continue
  rel=${dir#"$out"/}
  v=${rel%%/*}; rest=${rel#*/}; mb=${rest%%/*}; seed=${rest##*/seed}
  mode=${mb%%[0-9]*}; budget=${mb#"$mode"}
  for f in "$dir"/eval*.csv; do
    awk -F, -v key="$v	$mode	$budget	$seed	$(basename "$f" .csv)" '
      NR == 1 { for (i = 1; i <= NF; ++i) h[i] = $i; next }
      $1 == "overall" { for (i = 4; i <= NF; ++i) print key "\t" $2 "\t" h[i] "\t" $i }' "$f"
  done
  printf '%s\t%s\t%s\t%s\ttrain\tlog\tsteps\t%s\n' "$v" "$mode" "$budget" "$seed" "$(cat "$dir/steps")"
  printf '%s\t%s\t%s\t%s\ttrain\tlog\tseconds\t%s\n' "$v" "$mode" "$budget" "$seed" "$(train_seconds "$dir")"
done > "$results"

# The tables, from a spec read by one awk program:
#   T <title> <budget>          a table (budget: the step budget its cells default to)
#   C <header> <budget|*> <file> <row> <metric> [<file2> <row2> <metric2>]
#                               a column: the metric, or the per-seed difference of two
#   R <label> <variant> <mode> [<file>] [<variant2> <mode2>]
#                               a row; <file> replaces the columns' file "eval"; with
#                               <variant2>, each seed's difference from that run's value
#                               (the same seed: the same data, draws and initialisation)
#   E                           print the table
spec="$out/tables.spec"
{
  t2cols() {
    for m in MPPE MPRE MJPE MJRE ContAcc ContPrior MUJPE MUJRE MLJPE MLJRE; do
      printf 'C\t%s\t*\teval\tblend\t%s\n' "$m" "$m"
    done
  }
  row() { in_list "$2" "$variants" && printf 'R\t%s\t%s\t%s\t%s\n' "$1" "$2" "$3" "${4:-}" || true; }
  wrow() { in_list "$2" "$variants" && in_list "$2" "$wallclock" && printf 'R\t%s\t%s\twall\n' "$1" "$2" || true; }
  # prow LABEL VARIANT MODE VARIANT2 MODE2: the per-seed difference VARIANT - VARIANT2.
  prow() {
    in_list "$2" "$variants" && in_list "$4" "$variants" || return 0
    [ "$3" = steps ] || in_list "$2" "$wallclock" || return 0
    [ "$5" = steps ] || in_list "$4" "$wallclock" || return 0
    printf 'R\t%s\t%s\t%s\t\t%s\t%s\n' "$1" "$2" "$3" "$4" "$5"
  }
  for b in $budgets; do
    echo "== budget $b steps of the reference ($ref)"
    printf 'T\tTable 2: DivaTrack against AvatarPoser\t%s\n' "$b"; t2cols
    row "DivaTrack" "$ref" steps
    row "AvatarPoser (equal steps)" avatarposer steps; wrow "AvatarPoser (equal wall-clock)" avatarposer
    row "AvatarPoser-style, ours (equal steps)" regress steps; wrow "AvatarPoser-style, ours (equal wall-clock)" regress
    echo E
    printf 'T\tmean pose under the tracked head (the trivial baseline)\t%s\n' "$b"
    for m in MPPE MPRE MJPE MJRE ContPrior MUJPE MUJRE MLJPE MLJRE; do printf 'C\t%s\t*\teval\tbaseline_mean_pose\t%s\n' "$m" "$m"; done
    row "mean pose" "$ref" steps; echo E
    printf 'T\tTable 5: reference frames\t%s\n' "$b"
    for m in MPPE MJPE ContAcc ContPrior MPJVE Jitter; do printf 'C\t%s\t*\teval\tblend\t%s\n' "$m" "$m"; done
    row "R_proj alone (equal steps)" proj_only steps; wrow "R_proj alone (equal wall-clock)" proj_only
    row "R_traj alone (equal steps)" traj_only steps; wrow "R_traj alone (equal wall-clock)" traj_only
    row "R_traj alone, no fallback" traj_nofallback steps
    row "blend, paper's B-Model" blend steps
    row "blend, weights B-Model" blend_weights steps
    echo E
    printf 'T\tTable 5 (the streams inside the blend models)\t%s\n' "$b"
    for m in MPPE MJPE ContAcc ContPrior; do printf 'C\tproj %s\t*\teval\tproj\t%s\n' "$m" "$m"; done
    for m in MPPE MJPE ContAcc; do printf 'C\ttraj %s\t*\teval\ttraj\t%s\n' "$m" "$m"; done
    printf 'C\tblend-proj MJPE\t*\teval\tblend\tMJPE\teval\tproj\tMJPE\n'
    row "paper's B-Model" blend steps; row "weights B-Model" blend_weights steps; echo E
    printf 'T\tTable 6: contacts in the L-Model (the output, and each stream'"'"'s own lower body)\t%s\n' "$b"
    for m in MPPE MJPE MLJPE MLJRE Jitter; do printf 'C\t%s\t*\teval\tblend\t%s\n' "$m" "$m"; done
    for r in proj traj; do for m in MLJPE MLJRE; do printf 'C\t%s %s\t*\teval\t%s\t%s\n' "$r" "$m" "$r" "$m"; done; done
    row "without contacts" no_contacts steps; row "predicted contacts" "$ref" steps
    row "ground-truth contacts (--oracle-contacts)" "$ref" steps eval_oracle; echo E
    printf 'T\tTable 7: acceleration input (UC: the R_proj UC-Model'"'"'s contacts; blend: the B-Model'"'"'s)\t%s\n' "$b"
    printf 'C\tUC ContAcc\t*\teval\tproj\tContAcc\n'
    printf 'C\ttraj UC ContAcc\t*\teval\ttraj\tContAcc\n'
    printf 'C\tContAcc\t*\teval\tblend\tContAcc\n'
    printf 'C\tContPrior\t*\teval\tblend\tContPrior\n'
    for m in MPPE MJPE MLJPE MLJRE; do printf 'C\t%s\t*\teval\tblend\t%s\n' "$m" "$m"; done
    row "no acceleration" accel_none steps; row "finite differences" accel_fd steps; row "IMU" "$ref" steps; echo E
    # The claims as paired differences: the runs of a seed share data, draws and
    # initialisation, so the per-seed difference has a narrower interval than the cells.
    printf 'T\tThe claims as paired differences (row A - B, per seed; negative: A lower)\t%s\n' "$b"
    for m in MPPE MJPE MLJPE ContAcc; do printf 'C\t%s\t*\teval\tblend\t%s\n' "$m" "$m"; done
    printf 'C\tUC ContAcc\t*\teval\tproj\tContAcc\n'
    prow "paper's B-Model - R_proj alone" "$ref" steps proj_only steps
    prow "paper's B-Model - R_traj alone" "$ref" steps traj_only steps
    prow "weights B-Model - R_proj alone" blend_weights steps proj_only steps
    prow "weights B-Model - R_traj alone" blend_weights steps traj_only steps
    prow "weights B-Model - R_proj alone (wall)" blend_weights steps proj_only wall
    prow "weights B-Model - R_traj alone (wall)" blend_weights steps traj_only wall
    prow "paper's B-Model - AvatarPoser (steps)" "$ref" steps avatarposer steps
    prow "paper's B-Model - AvatarPoser (wall)" "$ref" steps avatarposer wall
    prow "weights B-Model - AvatarPoser (steps)" blend_weights steps avatarposer steps
    prow "weights B-Model - AvatarPoser (wall)" blend_weights steps avatarposer wall
    prow "no contacts - predicted contacts" no_contacts steps "$ref" steps
    prow "finite differences - IMU" accel_fd steps "$ref" steps
    prow "no acceleration - IMU" accel_none steps "$ref" steps
    echo E
    # The blend, and each stream's own lower body (the L-Model's): the paper's B-Model may
    # not pass the streams' lower bodies on, which hides what the history does.
    for r in blend proj traj; do
      printf 'T\tExposure bias (%s): the lower body with the ground-truth history (teacher forcing), its own (feedback) and none\t%s\n' \
        "$([ $r = blend ] && echo "the model's output" || echo "its $r stream")" "$b"
      for m in MLJPE MLJRE; do
        printf 'C\t%s gt-hist\t*\teval_gthist\t%s\t%s\n' "$m" "$r" "$m"
        printf 'C\t%s fb\t*\teval\t%s\t%s\n' "$m" "$r" "$m"
        printf 'C\t%s no-fb\t*\teval_nofb\t%s\t%s\n' "$m" "$r" "$m"
      done
      printf 'C\tMLJPE fb-gt\t*\teval\t%s\tMLJPE\teval_gthist\t%s\tMLJPE\n' "$r" "$r"
      printf 'C\tMLJPE nofb-fb\t*\teval_nofb\t%s\tMLJPE\teval\t%s\tMLJPE\n' "$r" "$r"
      for v in $nofeedback; do
        row "$v (equal steps)" "$v" steps; wrow "$v (equal wall-clock)" "$v"
      done
      echo E
    done
  done
  echo "== learning curves (each cell a separate run of that budget)"
  for m in MJPE MLJPE ContAcc; do
    printf 'T\tLearning curve: %s by budget (steps of %s)\t%s\n' "$m" "$ref" "$max_budget"
    for b in $budgets; do printf 'C\t%s\t%s\teval\tblend\t%s\n' "$b" "$b" "$m"; done
    for v in $variants; do row "$v" "$v" steps; wrow "$v (wall-clock)" "$v"; done
    echo E
  done
  printf 'T\tBudgets: steps trained and training seconds (validation excluded)\t%s\n' "$max_budget"
  for b in $budgets; do printf 'C\tsteps@%s\t%s\ttrain\tlog\tsteps\n' "$b" "$b"; done
  for b in $budgets; do printf 'C\tsec@%s\t%s\ttrain\tlog\tseconds\n' "$b" "$b"; done
  for v in $variants; do row "$v" "$v" steps; wrow "$v (wall-clock)" "$v"; done
  echo E
} > "$spec"

awk -F'\t' -v seeds="$seeds" '
  # t quantile (0.975) for n - 1 degrees of freedom; large n: the normal 1.96.
  function tq(df) { return df <= 10 ? T[df] : (df <= 30 ? 2.04 + (2.23 - 2.04) * (30 - df) / 20 : 1.96) }
  function cell(vals, n,   s, q, i, m, v) {
    if (n == 0) return sprintf(" %17s", "missing")
    s = 0; for (i = 1; i <= n; ++i) s += vals[i]
    m = s / n
    if (n == 1) return sprintf(" %8.2f (n=1)    ", m)
    q = 0; for (i = 1; i <= n; ++i) q += (vals[i] - m) ^ 2
    return sprintf(" %8.2f ± %-6.2f", m, tq(n - 1) * sqrt(q / (n - 1)) / sqrt(n))
  }
  BEGIN {
    split("12.706 4.303 3.182 2.776 2.571 2.447 2.365 2.306 2.262 2.228", T, " ")
    ns = split(seeds, S, " ")
  }
  FNR == NR { val[$1 SUBSEP $2 SUBSEP $3 SUBSEP $4 SUBSEP $5 SUBSEP $6 SUBSEP $7] = $8; next }
  $1 == "==" || /^== / { print "\n" $0; next }
  $1 == "T" { title = $2; budget = $3; nc = 0; nr = 0; next }
  $1 == "C" { ++nc; ch[nc] = $2; cb[nc] = $3; cf[nc] = $4; cr[nc] = $5; cm[nc] = $6; cf2[nc] = $7; cr2[nc] = $8; cm2[nc] = $9; next }
  $1 == "R" { ++nr; rl[nr] = $2; rv[nr] = $3; rm[nr] = $4; rf[nr] = $5; rv2[nr] = $6; rm2[nr] = $7; next }
  $1 == "E" {
    if (nr == 0) next
    printf "\n%s (mean ± 95 %% half-width over seeds %s; cm, deg, %%, cm/s, 10^2 m/s^3)\n%-44s", title, seeds, ""
    for (c = 1; c <= nc; ++c) printf " %17s", ch[c]
    printf "\n"
    for (r = 1; r <= nr; ++r) {
      printf "%-44s", rl[r]
      for (c = 1; c <= nc; ++c) {
        b = cb[c] == "*" ? budget : cb[c]; n = 0; bad = 0
        f1 = rf[r] != "" && cf[c] == "eval" ? rf[r] : cf[c]
        f2 = rf[r] != "" && cf2[c] == "eval" ? rf[r] : cf2[c]
        for (i = 1; i <= ns; ++i) {
          k = rv[r] SUBSEP rm[r] SUBSEP b SUBSEP S[i] SUBSEP f1 SUBSEP cr[c] SUBSEP cm[c]
          if (!(k in val)) continue
          x = val[k]
          if (x ~ /nan/) { bad = 1; continue }
          if (f2 != "") {
            k2 = rv[r] SUBSEP rm[r] SUBSEP b SUBSEP S[i] SUBSEP f2 SUBSEP cr2[c] SUBSEP cm2[c]
            if (!(k2 in val) || val[k2] ~ /nan/) continue
            x -= val[k2]
          }
          if (rv2[r] != "") {
            k3 = rv2[r] SUBSEP rm2[r] SUBSEP b SUBSEP S[i] SUBSEP f1 SUBSEP cr[c] SUBSEP cm[c]
            # A run of variant2 without this row or metric (a stream it lacks): "-".
            run2 = rv2[r] SUBSEP rm2[r] SUBSEP b SUBSEP S[i] SUBSEP "train" SUBSEP "log" SUBSEP "steps"
            if (!(k3 in val)) { if (run2 in val) bad = 1; continue }
            if (val[k3] ~ /nan/) { bad = 1; continue }
            x -= val[k3]
          }
          vals[++n] = x
        }
        printf "%s", bad && n == 0 ? sprintf(" %17s", "-") : cell(vals, n)
      }
      printf "\n"
    }
  }' "$results" "$spec" | tee "$out/tables.txt"
echo
echo "ablations: all tables printed (runs in $out, tables in $out/tables.txt)"
