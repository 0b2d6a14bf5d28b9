#!/usr/bin/env bash
# Set up a virtual environment in .venv with trifinger_mj and its test tools.
#   bash setup.sh            # then: .venv/bin/python -m pytest
# PYTHON picks the interpreter (default python3, >= 3.10).
set -euo pipefail
cd "$(dirname "$0")"

# Offscreen rendering without a display uses EGL through Mesa (Debian: libegl1, libgl1-mesa-dri).
if command -v ldconfig >/dev/null && ! ldconfig -p | grep -q 'libEGL.so.1'; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    apt-get update -qq && apt-get install -y -qq libegl1 libgl1-mesa-dri >/dev/null
  else
    echo "note: libEGL not found; rendering needs libegl1 and libgl1-mesa-dri (or MUJOCO_GL=osmesa)" >&2
  fi
fi

"${PYTHON:-python3}" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# A pinned torch first: on the development machines it is a CPU build on local disk, and a bare `torch`
# requirement would pull a multi-GB CUDA build. Elsewhere, any torch >= 2.4 already installed is kept.
.venv/bin/python -c "import torch" 2>/dev/null || .venv/bin/python -m pip install -q "torch==2.13.0"
.venv/bin/python -m pip install -q -e ".[dev]"
echo "trifinger_mj is set up in .venv"
