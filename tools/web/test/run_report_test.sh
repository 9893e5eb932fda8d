#!/usr/bin/env bash
# The browser test of the HTML report (ctest web_report_browser): a short ci training run
# (divatrain writes run/report.html at its end), divaeval --html on its best checkpoint,
# and both opened in headless Chromium by report_test.mjs. Screenshots stay in OUT as
# test artifacts. Exit 77 (ctest: skipped) without Node.js, the npm packages or Chromium.
#
#   tools/web/test/run_report_test.sh BUILD_DIR OUT_DIR
set -euo pipefail
root="$(cd "$(dirname "$0")/../../.." && pwd)"
build="${1:?usage: run_report_test.sh BUILD_DIR OUT_DIR}"
out="${2:?usage: run_report_test.sh BUILD_DIR OUT_DIR}"
node="${DIVA_NODE:-node}"
if ! command -v "$node" > /dev/null; then
  echo "SKIPPED: Node.js not found ($node; set DIVA_NODE)"
  exit 77
fi
if [ ! -d "$root/tools/web/node_modules/playwright-core" ]; then
  echo "SKIPPED: npm package playwright-core missing (tools/web/install.sh installs it)"
  exit 77
fi
if [ ! -x "${DIVA_CHROMIUM:-/usr/bin/chromium}" ]; then
  echo "SKIPPED: Chromium not found at ${DIVA_CHROMIUM:-/usr/bin/chromium} (apt-get install chromium)"
  exit 77
fi
rm -rf "$out"
mkdir -p "$out"
"$build/divatrain" train --config "$root/configs/ci.toml" --out "$out/run" --threads 2 \
  --set "data.gen_dir=\"$out/data\"" --set train.steps=20 --set train.val_every=10 --set train.log_every=5 \
  > "$out/train.log"
test -s "$out/run/report.html" || { echo "divatrain wrote no $out/run/report.html"; exit 1; }
"$build/divaeval" "$out/run/best.h5" --split val --max-frames 150 --threads 2 --html "$out/eval.html" > "$out/eval.log"
"$node" "$root/tools/web/test/report_test.mjs" "$out/run/report.html" "$out/run_report.png" --expect-training --expect-viewer
"$node" "$root/tools/web/test/report_test.mjs" "$out/eval.html" "$out/eval_report.png" --expect-training --expect-viewer
echo "web_report_browser: both reports passed; screenshots in $out"
