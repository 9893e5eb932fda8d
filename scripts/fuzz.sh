#!/usr/bin/env bash
# Builds the libFuzzer targets (fuzz/, cmake/DivaFuzz.cmake: clang-14, ASan + UBSan) and
# runs them for as long as asked, each on a working copy of its seed corpus.
#
#   scripts/fuzz.sh [--time SECONDS | --runs N] [--targets a,b,...] [--jobs J]
#                   [--keep-going] [--build DIR] [--out DIR] [--make-corpus]
#
#   --time S        run each target for S seconds (default 60)
#   --runs N        or for N executions (mutations after the corpus)
#   --targets       some of: mvnx bvh clip checkpoint checkpoint_image tracker_csv toml c_api
#                   (default: all)
#   --jobs J        targets run J at a time (default 1), each at nice 19
#   --keep-going    libFuzzer's fork mode: record a crash, hang or out-of-memory and go on
#                   (for long runs, where a finding inside libhdf5 should not end the run)
#   --build DIR     the fuzz build (default build-fuzz)
#   --out DIR       working corpora, findings and logs (default fuzz-out)
#   --make-corpus   rewrite fuzz/corpus/ with the project's writers first (fuzz/make_corpus.cpp)
#
# Findings land in OUT/artifacts/<target>/ (crash-*, timeout-*, oom-*, leak-*), each a file
# that reproduces with `BUILD/fuzz_<target> FILE`. The summary gives executions per target.
set -euo pipefail
cd "$(dirname "$0")/.."
time_s=60 runs="" targets="mvnx bvh clip checkpoint checkpoint_image tracker_csv toml c_api"
jobs=1 keep=0 build=build-fuzz out=fuzz-out make_corpus=0
while [ $# -gt 0 ]; do
  case "$1" in
    --time) time_s="$2"; shift 2 ;;
    --runs) runs="$2"; shift 2 ;;
    --targets) targets="${2//,/ }"; shift 2 ;;
    --jobs) jobs="$2"; shift 2 ;;
    --keep-going) keep=1; shift ;;
    --build) build="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --make-corpus) make_corpus=1; shift ;;
    -h|--help) sed -n '2,22p' "$0"; exit 0 ;;
    *) echo "fuzz.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done

if [ ! -f "$build/CMakeCache.txt" ]; then
  CC=clang-14 CXX=clang++-14 cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DDIVA_FUZZ=ON \
    -DDIVA_BUILD_TESTS=OFF -DDIVA_BUILD_BENCH=OFF > "$build.configure.log"
fi
nice -n 10 cmake --build "$build" --target fuzzers -j2 > "$build.build.log" || { tail -30 "$build.build.log"; exit 1; }

if [ "$make_corpus" = 1 ]; then
  "$build/make_corpus" "$PWD" "$PWD/fuzz/corpus"
fi

# Seeds per target (the image target reads the checkpoint seeds) and per-input limits:
# a hang is an input slower than --timeout s; memory beyond 2 GB is a finding too.
seeds() { case "$1" in checkpoint_image) echo fuzz/corpus/checkpoint ;; *) echo "fuzz/corpus/$1" ;; esac; }
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:allocator_may_return_null=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
export LSAN_OPTIONS="${LSAN_OPTIONS:-suppressions=$PWD/fuzz/lsan.supp:print_suppressions=0}"
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1

run_one() {
  local t="$1" work="$out/corpus/$1" art="$out/artifacts/$1/" log="$out/logs/$1.log"
  mkdir -p "$work" "$art" "$out/logs"
  local limit=(-max_total_time="$time_s")
  [ -n "$runs" ] && limit=(-runs="$runs")
  local mode=()
  [ "$keep" = 1 ] && mode=(-fork=1 -ignore_crashes=1 -ignore_timeouts=1 -ignore_ooms=1)
  nice -n 19 "$build/fuzz_$t" "${limit[@]}" "${mode[@]}" -timeout=30 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$art" "$work" "$(seeds "$t")" > "$log" 2>&1 || true
}

running=0
for t in $targets; do
  [ -x "$build/fuzz_$t" ] || { echo "fuzz.sh: no target fuzz_$t" >&2; exit 2; }
  run_one "$t" &
  running=$((running + 1))
  if [ "$running" -ge "$jobs" ]; then wait -n || true; running=$((running - 1)); fi
done
wait

# Executions: the final stats line (plain mode) or the last progress line (fork mode).
status=0
printf '%-18s %14s  %s\n' target executions findings
for t in $targets; do
  log="$out/logs/$t.log"
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" 2>/dev/null | tail -1 | grep -o '[0-9]*$' || true)
  [ -z "$execs" ] && execs=$(grep -o '^#[0-9]*' "$log" 2>/dev/null | tail -1 | tr -d '#' || true)
  found=$(find "$out/artifacts/$t" -type f \( -name 'crash-*' -o -name 'timeout-*' -o -name 'oom-*' -o -name 'leak-*' \) 2>/dev/null | sort || true)
  printf '%-18s %14s  %s\n' "$t" "${execs:-?}" "$(echo $found)"
  if [ -n "$found" ]; then status=1; fi
done
exit $status
