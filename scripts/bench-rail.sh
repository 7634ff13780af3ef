#!/usr/bin/env bash
# The rail experiment benchmark (benches/rail.rs) on one core: experiments/rail.toml on the
# simulated rig, without and with images, as a multiple of real time; peak RSS.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
cargo bench --locked --bench rail --no-run
exec taskset -c 0 cargo bench --locked --bench rail
