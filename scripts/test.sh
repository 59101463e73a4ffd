#!/usr/bin/env bash
# Runs every test: installs what the tests need, then the whole workspace's test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo test --workspace --locked
