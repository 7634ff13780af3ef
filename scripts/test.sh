#!/usr/bin/env bash
# The test command (README): sets up what the tests need, then builds and runs every test
# target — unit tests, the tests in tests/, and the benchmarks once each in test mode —
# with one persistent target directory.
#
# Set-up: a temporary virtualenv with the independent MCAP reader (PyPI mcap,
# mcap-protobuf-support, jsonschema) and evo for tests/recording.rs, rail.rs and
# analysis.rs, removed on exit.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
venv="$(mktemp -d -t gaze-venv.XXXXXX)"
trap 'rm -rf "$venv"' EXIT
GAZE_PYTHON="$(scripts/python-venv.sh "$venv")"
export GAZE_PYTHON
cargo test --locked --all-targets "$@"
