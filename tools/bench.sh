#!/usr/bin/env bash
# `make bench`: every benchmark prints its figure next to its baseline (medians, ratios).
set -euo pipefail
cd "$(dirname "$0")/.."
cmake --build build -j2 --target kinematics_bench dx200_state_bench >/dev/null
build/kinematics_bench
build/dx200_state_bench
PYTHONPATH=python/supervisor .venv/bin/python bench/planner_bench.py
