#!/usr/bin/env bash
# `make bench`: every benchmark, each printing its figure next to its baseline.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
echo "== Zenoh bus round trip (bench/bus_roundtrip_bench.py)"
$PY bench/bus_roundtrip_bench.py
echo "== Twin renderer and plant (bench/twin_bench.py)"
$PY bench/twin_bench.py
