#!/usr/bin/env bash
# Installs tools/web's npm packages exactly as package-lock.json pins them (npm ci):
# onnxruntime-node (the ONNX check), playwright-core (the browser test), three, chart.js
# and esbuild (the report's bundle, src/train/web/report.bundle.js). Nothing of this is
# needed to build or run DivaTrack. Needs Node.js >= 18 and npm (Debian: nodejs, npm).
set -euo pipefail
cd "$(dirname "$0")"
if ! command -v npm > /dev/null; then
  echo "tools/web/install.sh: npm not found (apt-get install nodejs npm)" >&2
  exit 1
fi
# .npmrc: onnxruntime-node's CPU runtime ships in the package; its step that would fetch
# the CUDA provider from NuGet is skipped.
npm ci --no-audit --no-fund
