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
# The tests: cargo-nextest, which runs tests of different binaries at once (most of the suite
# waits on a console in real time) and schedules them by .config/nextest.toml: the longest
# first, and those that must not share the machine in groups of one. The workspace has no
# doctests (every fenced block in its docs is `text`), which nextest would not run.
if ! cargo nextest --version >/dev/null 2>&1; then
  echo "test: installing cargo-nextest from crates.io (a few minutes, once)"
  cargo install --locked cargo-nextest
fi
cargo nextest run --workspace --locked
