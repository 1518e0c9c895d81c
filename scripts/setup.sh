#!/usr/bin/env bash
# Create ./.venv and install go1-stl into it (editable).
#   bash scripts/setup.sh          # the package and its CLI
#   bash scripts/setup.sh --test   # plus the test and benchmark-suite extras
# torch is installed first and pinned (2.13.0, CPU build here): an unpinned torch would pull a
# multi-GB CUDA build. Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."
extras=""
if [[ "${1:-}" == "--test" ]]; then extras="[test,bench]"; fi
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q "torch==2.13.0"
.venv/bin/python -m pip install -q -e ".${extras}"
# stl_bench: Meta-world pins mujoco==3.3.0; it runs on mujoco 4.0.1 through a shim (docs/stl_bench.md).
if [[ -n "${extras}" ]]; then .venv/bin/python -m pip install -q --no-deps "metaworld==3.1.1"; fi
echo "go1-stl installed in $(pwd)/.venv"
