#!/usr/bin/env bash
# Runs every test: installs what the tests need, then the whole workspace's test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
# Formatting before the build: it takes a second, and a diff fails the run before the long build.
cargo fmt --all --check
# Lints: clippy across every target, warnings as errors. A lint that is wrong for some code is
# allowed at its site, with the reason beside it.
cargo clippy --workspace --all-targets --locked -- -D warnings
cargo test --workspace --locked
