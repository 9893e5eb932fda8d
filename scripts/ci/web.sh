#!/usr/bin/env bash
# CI steps of the ONNX export and the HTML report: Node.js, npm, Chromium and python3-onnx
# (Debian), tools/web's npm packages from package-lock.json, a check that the committed
# report bundle is what the sources and the lockfile make, then the two ctests that need
# them, which must run here (skipped is a failure): onnx_runtime_equality (the exported
# file under ONNX Runtime against diva::Tracker, python3-onnx's checker) and
# web_report_browser (both HTML reports in headless Chromium; screenshots in
# BUILD_DIR/web_test). Run after the build (scripts/build.sh).
#
#   scripts/ci/web.sh [BUILD_DIR]      (default: build)
set -euo pipefail
cd "$(dirname "$0")/../.."
build="${1:-build}"
export DEBIAN_FRONTEND=noninteractive
scripts/deps.sh --web
tools/web/install.sh
node tools/web/build.mjs --check
log="$(mktemp)"
(cd "$build" && ctest -R '^(onnx_runtime_equality|web_report_browser)$' --output-on-failure --timeout 600) | tee "$log"
if grep -q "(Skipped)\|No tests were found" "$log"; then
  echo "scripts/ci/web.sh: a web check was skipped or missing; its tools should be installed here" >&2
  exit 1
fi
rm -f "$log"
echo "scripts/ci/web.sh: ONNX Runtime equality and browser tests passed (screenshots in $build/web_test)"
