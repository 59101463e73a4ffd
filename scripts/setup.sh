#!/usr/bin/env bash
# Installs what softarm needs on a Debian machine, skipping what is already there.
# Safe to run any number of times. Uses sudo for apt when not run as root.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(
  libopencv-dev clang libclang-dev pkg-config   # the opencv crate generates its bindings with clang
  g++                                           # openh264 builds its bundled C++ encoder (the recording's H.264)
  libfontconfig1-dev libfreetype-dev fonts-dejavu-core   # plotters' text rendering
  python3-venv                                  # the venv holding rerun-sdk (the .rrd verifier)
  chromium                                      # browser tests (playwright-core drives it)
  socat                                         # Modbus RTU tests: a pseudo-terminal pair
)
# Node and npm (the page's uPlot, the browser tests), unless a node install is already there.
command -v npm >/dev/null || APT_PACKAGES+=(nodejs npm)
RERUN_SDK_VERSION=0.36.3
PYMODBUS_VERSION=3.16.1
SCHEMATHESIS_VERSION=4.32.5
PYELASTICA_VERSION=1.0.0

say() { echo "setup: $*"; }

missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  say "installing ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

if ! command -v cargo >/dev/null; then
  echo "setup: no Rust toolchain: install it with rustup (https://rustup.rs), then run this again" >&2
  exit 1
fi

# Python tools: rerun-sdk to verify recordings (and the viewer), scipy for the model benchmark,
# pymodbus (and pyserial, for RTU) as the independent Modbus peer of the hardware tests, and
# schemathesis to fuzz the REST API against its OpenAPI, and pyelastica (Cosserat rods) as the
# independent peer of the simulator's rod.
if ! .venv/bin/python -c "import rerun, scipy, serial, pymodbus, schemathesis, elastica, sys; from importlib.metadata import version; sys.exit(0 if rerun.__version__ == '$RERUN_SDK_VERSION' and pymodbus.__version__ == '$PYMODBUS_VERSION' and version('schemathesis') == '$SCHEMATHESIS_VERSION' and version('pyelastica') == '$PYELASTICA_VERSION' else 1)" 2>/dev/null; then
  say "creating .venv with rerun-sdk==$RERUN_SDK_VERSION, pymodbus==$PYMODBUS_VERSION, schemathesis==$SCHEMATHESIS_VERSION and pyelastica==$PYELASTICA_VERSION"
  python3 -m venv .venv
  .venv/bin/pip install --quiet --disable-pip-version-check "rerun-sdk==$RERUN_SDK_VERSION" numpy scipy "pymodbus==$PYMODBUS_VERSION" pyserial "schemathesis==$SCHEMATHESIS_VERSION" "pyelastica==$PYELASTICA_VERSION"
fi

# Browser-side libraries for web/ and the browser tests.
if [ -f package-lock.json ] && { [ ! -d node_modules ] || [ package-lock.json -nt node_modules/.package-lock.json ]; }; then
  say "installing npm packages"
  npm ci --silent --no-audit --no-fund
fi
# The page loads uPlot and three.js from web/vendor (copied from the npm packages, not committed).
mkdir -p web/vendor
cp -u node_modules/uplot/dist/uPlot.iife.min.js node_modules/uplot/dist/uPlot.min.css node_modules/three/build/three.module.min.js node_modules/three/examples/jsm/controls/OrbitControls.js web/vendor/
# OrbitControls imports three.js by its bare name, which only an inline import map resolves; the
# page's Content-Security-Policy allows no inline script, so it imports the file by path instead.
sed -i "s#from 'three';#from './three.module.min.js';#" web/vendor/OrbitControls.js
say "ok"
