#!/usr/bin/env bash
# The ctest ablations_tables: `scripts/ablations.sh --mini --tables` on the miniature's runs
# (ctest ablations_mini) prints the tables without training, and a paired-difference cell
# equals the seed mean of A - B recomputed from results.tsv.
#   scripts/ablations_tables_check.sh OUT    # OUT: the miniature's --out
set -euo pipefail
cd "$(dirname "$0")/.."
out="$1"
scripts/ablations.sh --mini --tables --threads 1 --out "$out"
dir="${out%/}-mini"
want=$(awk -F'\t' '$5 == "eval" && $6 == "blend" && $7 == "MJPE" && $2 == "steps" {
                     if ($1 == "accel_fd") a[$4] = $8; if ($1 == "blend") b[$4] = $8 }
                   END { n = 0; s = 0; for (k in a) { s += a[k] - b[k]; ++n }; printf "%.2f", s / n }' "$dir/results.tsv")
got=$(awk '/^The claims as paired differences/ { t = 1 } t && /^finite differences - IMU/ { print $8; exit }' "$dir/tables.txt")
[ "$got" = "$want" ] || { echo "ablations_tables: FAIL: paired MJPE 'finite differences - IMU' is '$got', recomputed $want" >&2; exit 1; }
echo "ablations_tables: paired cell $got = $want"
