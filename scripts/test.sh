#!/usr/bin/env bash
# The test command (README): builds and runs every test target — unit tests, the tests in
# tests/, and the benchmarks once each in test mode — with one persistent target directory.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
cargo test --locked --all-targets "$@"
