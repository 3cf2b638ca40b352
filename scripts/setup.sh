#!/usr/bin/env bash
# Set up torch-ising on a fresh machine: a virtual environment in .venv with the CPU build of
# torch (a plain `pip install torch` would pull a multi-GB CUDA build) and the package itself
# (editable) with its test and documentation tools. Safe to rerun.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
# CPU wheel of torch; the library itself only asks for torch>=2.1, so any build already
# installed satisfies it. Override with TORCH_SPEC (e.g. TORCH_SPEC=torch for a CUDA build).
.venv/bin/python -m pip install --quiet "${TORCH_SPEC:-torch==2.13.0}"
.venv/bin/python -m pip install --quiet -e '.[dev,docs]'
