#!/usr/bin/env bash
# Installs the Debian packages the build, tests and tools need (only what is missing).
#   scripts/deps.sh         the build and the test suite
#   scripts/deps.sh --web   also Node.js, npm, Chromium and python3-onnx: the ONNX Runtime
#                           and browser checks (scripts/ci/web.sh); never needed to build
#   scripts/deps.sh --engines  also Mono (mono-mcs, mono-runtime): libdivatrack loaded from
#                           C# (ctest c_api_mono, scripts/ci/engines.sh); without it that
#                           test is skipped
# (The options combine.)
set -euo pipefail
pkgs=(build-essential cmake libeigen3-dev libhdf5-dev libcli11-dev catch2
      libopenblas-openmp-dev libexpat1-dev)
# libdivatrack's tests (cmake/DivaLibrary.cmake): its ctypes binding, the installed
# example's pkg-config line.
pkgs+=(python3 pkgconf)
# h5repack (hdf5-tools): the test that a version-1 checkpoint, rewritten in the 1.8
# format as the refusal message advises, loads (tests/nn/test_optim_checkpoint.cpp).
pkgs+=(hdf5-tools)
# Data-parallel training (issue 16): divatrain under mpirun, ctest mpi_* (scripts/mpi_check.sh).
pkgs+=(libopenmpi-dev openmpi-bin)
# bench_hwy (issue 15: our kernel tables against Google Highway; built only where found).
pkgs+=(libhwy-dev)
# The fuzz build (scripts/fuzz.sh, scripts/ci/fuzz_smoke.sh): clang's libFuzzer and OpenMP.
pkgs+=(clang-14 libclang-rt-14-dev libomp-14-dev)
want_web=0
for arg in "$@"; do
  case "$arg" in
    --web) want_web=1 ;;
    --engines) pkgs+=(mono-mcs mono-runtime) ;;
    *) echo "deps.sh: unknown option '$arg' (--web, --engines)" >&2; exit 2 ;;
  esac
done
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ $want_web -eq 1 ]; then
  # Node.js and npm may come from elsewhere (NodeSource's nodejs carries its own npm and
  # conflicts with Debian's): what counts is that the commands exist.
  command -v node > /dev/null || missing+=(nodejs)
  command -v npm > /dev/null || missing+=(npm)
  [ -x /usr/bin/chromium ] || missing+=(chromium)
  dpkg-query -W -f='${Status}' python3-onnx 2>/dev/null | grep -q "install ok installed" || missing+=(python3-onnx)
fi
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi
