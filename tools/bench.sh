#!/usr/bin/env bash
# `make bench`: every benchmark, each printing its figure next to its baseline (medians, ratios).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
echo "== Zenoh bus round trip (bench/bus_roundtrip_bench.py)"
$PY bench/bus_roundtrip_bench.py
echo "== The daemon's query round trip over mutual TLS + access control vs plain TCP (bench/zenoh_tls_bench.py)"
ARCLOOPD=${ARCLOOPD:-build/arcloopd} $PY bench/zenoh_tls_bench.py
echo "== CPU per IR frame over one hop, Zenoh mutual TLS / plain TCP (shared memory on and off) vs a raw loopback socket (bench/frame_transport_bench.py)"
$PY bench/frame_transport_bench.py
echo "== Flame tracking per frame, C++ vs the lab's NumPy+OpenCV-Python method (bench/flame_tracker_bench.py)"
$PY bench/flame_tracker_bench.py --build build
echo "== Camera frame message, core codec vs struct+numpy (bench/frame_message_bench.py)"
$PY bench/frame_message_bench.py
echo "== Kinematics (bench/kinematics_bench.cpp)"
build/kinematics_bench
echo "== DX200 state packet decode (bench/dx200_state_bench.cpp)"
build/dx200_state_bench
echo "== Planner (bench/planner_bench.py)"
$PY bench/planner_bench.py
echo "== Speed-profile optimizer vs NLopt, SciPy L-BFGS-B, OSQP (bench/speed_optimizer_bench.py)"
PYTHONPATH=python/supervisor $PY bench/speed_optimizer_bench.py
echo "== Twin renderer and plant (bench/twin_bench.py)"
$PY bench/twin_bench.py
echo "== The twin's CPU per camera frame, the core's path vs the NumPy reference path (bench/twin_frame_bench.py)"
$PY bench/twin_frame_bench.py
echo "== The recording's writer options: CPU, longest log call, file size (bench/recording_bench.py)"
$PY bench/recording_bench.py
echo "== Twin clock, state packet and per-layer protocol vs the previous code path (bench/twin_clock_bench.py)"
$PY bench/twin_clock_bench.py
echo "== One 10-layer twin build: CPU seconds per process and the speed-up (bench/build_cpu.py)"
PYTHONPATH=python/supervisor $PY bench/build_cpu.py --layers 10 --time-scale 100
echo "== HSES codec and client vs yrcom (bench/hses_bench.py)"
$PY bench/hses_bench.py
echo "== The daemon's HSES position poll vs the MotoPlus UDP stream (bench/hses_poll_bench.py)"
$PY bench/hses_poll_bench.py --build build
echo "== Daemon CPU per frame, GenICam (Aravis) path vs the same pipeline fed from memory (build/genicam_frame_bench)"
build/genicam_frame_bench
echo "== The twin camera chain's scene effects per frame vs the ideal camera (bench/camera_chain_bench.py)"
$PY bench/camera_chain_bench.py
