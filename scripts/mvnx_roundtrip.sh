#!/usr/bin/env bash
# A model on the held-out subjects evaluated directly and through real-format files
# (issue 13): every test clip written as MVNX v4 by divadata export and converted back by
# divadata convert, once with its accelerations (sensorFreeAcceleration) and once without
# (positions and orientations only: convert derives them, as for many real exports); the
# three divaeval reports side by side. The issue's bar: the round trip within 5 % of the
# direct MJPE.
#
#   scripts/mvnx_roundtrip.sh models/divatrack.h5 --data runs/data-shipped
#   scripts/mvnx_roundtrip.sh CHECKPOINT --data DIR [--out runs/mvnx_roundtrip] [--max-frames N] [--threads N]
set -euo pipefail
cd "$(dirname "$0")/.."

ckpt="${1:-}"
[ -n "$ckpt" ] && [ "${ckpt#-}" = "$ckpt" ] || { sed -n 2,10p "$0"; exit 2; }
shift
data=""
out=runs/mvnx_roundtrip
max_frames=-1
threads=${THREADS:-2}
while [ $# -gt 0 ]; do
  case "$1" in
    --data) data="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --max-frames) max_frames="$2"; shift 2 ;;
    --threads) threads="$2"; shift 2 ;;
    *) echo "mvnx_roundtrip.sh: unknown option '$1'" >&2; exit 2 ;;
  esac
done
[ -n "$data" ] && [ -f "$data/manifest.tsv" ] || { echo "mvnx_roundtrip.sh: --data DIR with a manifest.tsv is needed" >&2; exit 2; }
if [ -z "${DIVA_BIN:-}" ]; then
  scripts/build.sh > /dev/null
  DIVA_BIN=build
fi
rm -rf "$out"
mkdir -p "$out/files" "$out/with_acc" "$out/without_acc"
subjects=""
while IFS=$'\t' read -r file subject split _; do
  [ "$split" = test ] || continue
  name=${file%.h5}
  "$DIVA_BIN/divadata" export "$data/$file" "$out/files/$name.mvnx" > /dev/null
  "$DIVA_BIN/divadata" export "$data/$file" "$out/files/${name}_pos.mvnx" --no-acceleration > /dev/null
  "$DIVA_BIN/divadata" convert "$out/files/$name.mvnx" "$out/with_acc/$file" --subject "$subject" > "$out/files/$name.log"
  "$DIVA_BIN/divadata" convert "$out/files/${name}_pos.mvnx" "$out/without_acc/$file" --subject "$subject" \
    > "$out/files/${name}_pos.log"
  case ",$subjects," in *",$subject,"*) ;; *) subjects="${subjects:+$subjects,}$subject" ;; esac
done < <(tail -n +2 "$data/manifest.tsv")
[ -n "$subjects" ] || { echo "mvnx_roundtrip.sh: $data has no test clips" >&2; exit 1; }
for d in with_acc without_acc; do "$DIVA_BIN/divadata" manifest "$out/$d" --test "$subjects" > /dev/null; done
grep -h "forward kinematics" "$out"/files/*.log | sed 's/^note: rigid skeleton: //' | head -3
evaluate() {  # NAME DATA
  "$DIVA_BIN/divaeval" "$ckpt" --data "$2" --split test --max-frames "$max_frames" --threads "$threads" \
    --json "$out/$1.json" > "$out/$1.txt" 2> "$out/$1.err" || { cat "$out/$1.err" >&2; exit 1; }
}
evaluate direct "$data"
evaluate with_acc "$out/with_acc"
evaluate without_acc "$out/without_acc"
mjpe() { awk '/"blend": / { for (i = 1; i <= NF; ++i) if ($i ~ /"MJPE":/) { x = $(i + 1); gsub(/[,}]/, "", x); print x } }' "$1"; }
d=$(mjpe "$out/direct.json")
printf "%-44s %8s %8s\n" "" "MJPE cm" "vs direct"
for n in direct with_acc without_acc; do
  m=$(mjpe "$out/$n.json")
  label=$n
  [ "$n" = with_acc ] && label="MVNX v4 round trip"
  [ "$n" = without_acc ] && label="MVNX v4 round trip, accelerations derived"
  awk -v l="$label" -v m="$m" -v d="$d" 'BEGIN { printf "%-44s %8.2f %+8.1f %%\n", l, m, 100 * (m - d) / d }'
done
