#!/usr/bin/env bash
# Idempotent set-up: Debian packages, the venv in .venv, the C++ build, the Python package.
# Each step is skipped when its inputs did not change, so a re-run takes seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
log() { printf '[setup] %s\n' "$*"; }
# pip, quiet; its output is shown only when it fails (it warns about an unreachable extra index).
pipq() {
  local out
  if ! out=$(.venv/bin/python -m pip install -q --disable-pip-version-check "$@" 2>&1); then
    printf '%s\n' "$out" | grep -v "is ignored: it is neither" >&2
    echo "[setup] error: pip install $* failed" >&2
    exit 1
  fi
}

# ---- 1. Debian packages ---------------------------------------------------------------
APT_PACKAGES=(cmake g++ make pkg-config libeigen3-dev libopencv-dev libnlopt-cxx-dev liborocos-kdl-dev
              liburdfdom-dev libgtest-dev libgmock-dev pybind11-dev libbenchmark-dev nlohmann-json3-dev
              libaravis-dev libusb-1.0-0-dev aravis-tools gstreamer1.0-plugins-base gstreamer1.0-tools)
# libaravis-dev (+ libusb-1.0-0-dev, which its aravis-0.8.pc needs): the GigE Vision camera source (the FLIR A320) and the twin's GigE Vision camera;
# aravis-tools: its fake GigE Vision camera for the tests; gstreamer1.0-plugins-base: videotestsrc for
# the tests of the device/gstreamer sources, and gstreamer1.0-tools their gst-launch-1.0 (docs/setup.md).
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  log "installing Debian packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

# ---- 2. the venv ------------------------------------------------------------------------
PY=""
for cand in python3.11 python3 /usr/bin/python3.11; do
  if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
    PY=$(command -v "$cand"); break
  fi
done
[ -n "$PY" ] || { echo "[setup] error: Python 3.11 not found (python3.11 or python3)" >&2; exit 1; }
if [ ! -x .venv/bin/python ]; then
  log "creating .venv with $PY"
  "$PY" -m venv .venv
fi
REQ=python/supervisor/requirements.txt
req_hash=$(sha256sum "$REQ" | cut -d' ' -f1)
if [ "$(cat .venv/.requirements.sha 2>/dev/null)" != "$req_hash" ]; then
  log "installing Python packages ($REQ)"
  pipq -r "$REQ"
  .venv/bin/python -c 'import zenoh, numpy, yaml, pybind11' 
  echo "$req_hash" > .venv/.requirements.sha
fi

# ---- 3. the C++ build -------------------------------------------------------------------
BUILD=build
if [ ! -f "$BUILD/CMakeCache.txt" ] || ! grep -q "^Python_EXECUTABLE:[A-Z]*=$ROOT/.venv/bin/python$" "$BUILD/CMakeCache.txt"; then
  log "configuring $BUILD"
  cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release \
    -DPython_EXECUTABLE="$ROOT/.venv/bin/python" \
    -Dpybind11_DIR="$(.venv/bin/python -m pybind11 --cmakedir)" >/dev/null
fi
log "building"
if ! cmake --build "$BUILD" -j"$(nproc)" > "$BUILD/build.log" 2>&1; then
  grep -E "error|Error" -A3 "$BUILD/build.log" | head -60 >&2
  echo "[setup] error: the C++ build failed (full log: $BUILD/build.log)" >&2
  exit 1
fi

# ---- 4. the Python package and the daemon in the venv ----------------------------------
pkg_hash=$(sha256sum python/supervisor/pyproject.toml | cut -d' ' -f1)
if [ "$(cat .venv/.package.sha 2>/dev/null)" != "$pkg_hash" ] || [ ! -x .venv/bin/arcloop ]; then
  log "installing the arcloop package (editable)"
  pipq --no-deps --no-build-isolation -e python/supervisor
  echo "$pkg_hash" > .venv/.package.sha
fi
ln -sf "$ROOT/$BUILD/arcloopd" .venv/bin/arcloopd
.venv/bin/python -c 'import arcloop.core' || { echo "[setup] error: arcloop.core does not import" >&2; exit 1; }
log "ready: .venv/bin/arcloop and .venv/bin/arcloopd"
