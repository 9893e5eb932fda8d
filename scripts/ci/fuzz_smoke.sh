#!/usr/bin/env bash
# CI smoke test of the fuzz targets (fuzz/README.md): builds them (clang-14, libFuzzer,
# ASan + UBSan; cmake/DivaFuzz.cmake) and runs each for a fixed number of executions from
# its seed corpus with a fixed seed. Any crash, hang (an input over 30 s), leak or
# out-of-memory fails the script and leaves the input under $OUT/artifacts/<target>/.
# Long runs: scripts/fuzz.sh.
#
#   scripts/ci/fuzz_smoke.sh [BUILD_DIR]     (default build-fuzz; OUT=fuzz-smoke by default)
set -euo pipefail
cd "$(dirname "$0")/../.."
build="${1:-build-fuzz}"
out="${OUT:-fuzz-smoke}"
rm -rf "$out"
if [ ! -f "$build/CMakeCache.txt" ]; then
  CC=clang-14 CXX=clang++-14 cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DDIVA_FUZZ=ON \
    -DDIVA_BUILD_TESTS=OFF -DDIVA_BUILD_BENCH=OFF > /dev/null
fi
mkdir -p "$out"
if ! nice -n 10 cmake --build "$build" --target fuzzers -j2 > "$out/build.log" 2>&1; then
  grep -E "error" "$out/build.log" | head -20 >&2
  echo "fuzz_smoke: the fuzz build failed (log: $out/build.log)" >&2
  exit 1
fi

export ASAN_OPTIONS="detect_leaks=1:allocator_may_return_null=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
export LSAN_OPTIONS="suppressions=$PWD/fuzz/lsan.supp:print_suppressions=0"
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
# Executions per target, sized so each takes seconds (the checkpoint and clip readers and
# the C API, which runs a network per frame, are the slow ones).
declare -A runs=([mvnx]=1000 [bvh]=4000 [clip]=600 [checkpoint]=300 [checkpoint_image]=200
                 [tracker_csv]=10000 [toml]=10000 [c_api]=150)
rm -rf "$out/new" "$out/artifacts"
fail=0
for t in mvnx bvh clip checkpoint checkpoint_image tracker_csv toml c_api; do
  seeds="fuzz/corpus/$t"
  [ "$t" = checkpoint_image ] && seeds=fuzz/corpus/checkpoint
  mkdir -p "$out/new/$t" "$out/artifacts/$t"
  start=$(date +%s)
  # New inputs go to $out/new (the committed corpus is read only).
  if "$build/fuzz_$t" -runs="${runs[$t]}" -seed=1 -timeout=30 -rss_limit_mb=2048 -print_final_stats=1 \
       -artifact_prefix="$out/artifacts/$t/" "$out/new/$t" "$seeds" > "$out/$t.log" 2>&1; then
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$out/$t.log" | grep -o '[0-9]*$')
    echo "fuzz_smoke: $t: $execs executions, no finding ($(( $(date +%s) - start )) s)"
  else
    echo "fuzz_smoke: $t FAILED; the input is in $out/artifacts/$t/:" >&2
    grep -E "ERROR|SUMMARY|invariant|Test unit written" "$out/$t.log" | head -10 >&2
    fail=1
  fi
done
exit $fail
