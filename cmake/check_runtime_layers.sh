#!/usr/bin/env bash
# The runtime needs no trainer (issue 17): no file of src/runtime includes a header of
# src/train, and the runtime's static library has no undefined diva::train symbol (what a
# link without diva_train, such as libdivatrack's, would fail on). Usage:
#   check_runtime_layers.sh NM RUNTIME_SRC_DIR LIBDIVA_RUNTIME
set -euo pipefail
nm=$1 src=$2 lib=$3
bad=0
# #include "train/..." (any spacing) in every source and header of the runtime.
while IFS= read -r hit; do
  echo "check_runtime_layers: the runtime includes a trainer header: $hit"
  bad=1
done < <(grep -rnE '^[[:space:]]*#[[:space:]]*include[[:space:]]*"train/' "$src" || true)
nfiles=$(find "$src" -name '*.cpp' -o -name '*.h' -o -name '*.c' | wc -l)
[ "$nfiles" -gt 0 ] || { echo "check_runtime_layers: no sources in $src"; exit 1; }
# Undefined diva::train symbols of the library (demangled).
[ -f "$lib" ] || { echo "check_runtime_layers: no library $lib"; exit 1; }
while IFS= read -r sym; do
  echo "check_runtime_layers: the runtime calls the trainer: $sym"
  bad=1
done < <("$nm" -C --undefined-only "$lib" | sed -nE 's/^[[:space:]]*[Uw][[:space:]]+//p' |
         grep -E '^diva::train::' | sort -u || true)
ndef=$("$nm" -C --defined-only "$lib" | grep -c 'diva::Tracker::' || true)
[ "$ndef" -gt 0 ] || { echo "check_runtime_layers: $lib defines no diva::Tracker symbol: not the runtime"; exit 1; }
[ "$bad" -eq 0 ] && echo "check_runtime_layers: $nfiles runtime files include no trainer header and $lib calls no trainer code"
exit $bad
