#!/usr/bin/env bash
# From a fresh Debian machine to the running console on the simulator, at http://127.0.0.1:8080.
# Extra arguments go to `softarm serve` (for example --bind 0.0.0.0:8080).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo build --release -p softarm-server
exec "${CARGO_TARGET_DIR:-target}/release/softarm" serve "$@"
