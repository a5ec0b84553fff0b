#!/usr/bin/env bash
# Refresh requirements.lock: resolve pyproject.toml's dependencies (+ the demo and dev extras) afresh
# in a throw-away venv with the CPU torch wheel, and write the exact versions pip chose.
#   bash scripts/lock.sh            # then: git diff requirements.lock; bash scripts/setup.sh --test; pytest
# Also rewrites the gradio version in demo/README.md's Space front matter to the locked one.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
TORCH=${TORCH_VERSION:-2.13.0}
TORCHCODEC=${TORCHCODEC_VERSION:-0.13.0}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$PY" -m venv "$tmp/venv"
export PIP_DISABLE_PIP_VERSION_CHECK=1
"$tmp/venv/bin/python" -m pip install -q "torch==$TORCH" "torchcodec==$TORCHCODEC"
"$tmp/venv/bin/python" -m pip install -q ".[demo,dev]"
{
  echo "# Exact versions of every package scripts/setup.sh installs (pip constraints file; Python 3.11,"
  echo "# x86_64, CPU torch). The Space's requirements.txt and the tests read it too."
  echo "# Refresh on purpose, never implicitly: bash scripts/lock.sh   (then review the diff and run the tests)"
  "$tmp/venv/bin/python" -m pip freeze --exclude-editable | grep -v -i '^justlmd[= @]' | sed -E 's/^(torch==[^+]+)\+cpu$/\1/'
} > requirements.lock.new
mv requirements.lock.new requirements.lock
gradio=$(grep -i '^gradio==' requirements.lock | cut -d= -f3)
sed -i -E "s/^sdk_version: .*/sdk_version: $gradio/" demo/README.md
echo "[lock] wrote requirements.lock ($(grep -vc '^#' requirements.lock) packages; gradio $gradio)"
