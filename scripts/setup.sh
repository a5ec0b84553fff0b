#!/usr/bin/env bash
# One-shot, idempotent set-up of JustLMD on a Debian/Ubuntu machine with Python >= 3.10.
#   bash scripts/setup.sh          # system libraries, .venv, CPU torch, justlmd[demo,dev]
#   bash scripts/setup.sh --test   # the same, plus what the test-suite needs (chromium for the browser test)
# Every Python package comes at the exact version of requirements.lock (a pip constraints file;
# refresh it on purpose with scripts/lock.sh), so two fresh machines get the same environment.
# Re-running is fast: apt-get runs only for missing programs, pip only when pyproject.toml, the
# lock or this script changed since the last successful run (stamp in .venv/.setup-stamp).
# CUDA users: create .venv yourself and `pip install torch` for your CUDA version first; this
# script keeps any torch it finds (the lock's torch/torchcodec pins are then left out) and only
# adds the locked CPU wheel when none is installed.
set -euo pipefail
cd "$(dirname "$0")/.."
want_test=0
[ "${1:-}" = "--test" ] && want_test=1

need=()
command -v ffmpeg >/dev/null 2>&1 || need+=(ffmpeg)            # torchcodec + video export
command -v fluidsynth >/dev/null 2>&1 || need+=(fluidsynth)    # LMD-Synth music rendering
command -v espeak-ng >/dev/null 2>&1 || need+=(espeak-ng)      # optional sung/spoken lyrics
if [ "$want_test" = 1 ]; then
  command -v chromium >/dev/null 2>&1 || need+=(chromium)
  command -v chromedriver >/dev/null 2>&1 || need+=(chromium-driver)
fi
if [ ${#need[@]} -gt 0 ]; then
  echo "[setup] apt-get install ${need[*]}"
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
VPY=.venv/bin/python
stamp=$(cat pyproject.toml requirements.lock scripts/setup.sh | sha256sum | cut -c1-16)
if [ -f .venv/.setup-stamp ] && [ "$(cat .venv/.setup-stamp)" = "$stamp" ]; then
  echo "[setup] .venv is up to date"
  exit 0
fi
export PIP_DISABLE_PIP_VERSION_CHECK=1
lock=requirements.lock
pin() { grep -i "^$1==" "$lock" | head -1; }
if ! "$VPY" -c "import torch" >/dev/null 2>&1; then
  echo "[setup] installing the CPU torch wheel ($(pin torch))"
  "$VPY" -m pip install -q "$(pin torch)" "$(pin torchcodec)"
fi
have_torch=$("$VPY" -c "import torch; print(torch.__version__.split('+')[0])")
if [ "torch==$have_torch" != "$(pin torch)" ]; then
  # A torch of the user's own (e.g. a CUDA build): keep it and its torchcodec, pin the rest.
  echo "[setup] keeping torch $have_torch (the lock has $(pin torch))"
  grep -v -i -E '^(torch|torchcodec)==' "$lock" > .venv/constraints.txt
  lock=.venv/constraints.txt
fi
echo "[setup] installing justlmd[demo,dev] (editable) at the versions of requirements.lock"
"$VPY" -m pip install -q -c "$lock" -e ".[demo,dev]"
echo "$stamp" > .venv/.setup-stamp
echo "[setup] done"
