#!/usr/bin/env bash
# The rail experiment benchmark (benches/rail.rs): experiments/rail.toml on the simulated
# rig as a multiple of real time, and the peak RSS. The model front end on one core (its
# target, issue 16: ≥ 300× without images); then every run on this machine's two cores (the
# image front end's target, issue 15: ≥ 10× with images recorded; the recorder compresses
# on a thread of its own). Runs ROUNDS times (default 3); read the medians.
#
# Usage: scripts/bench-rail.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
cargo bench --locked --bench rail --no-run
rounds="${1:-3}"
for round in $(seq "$rounds"); do
    echo "round $round: one core"
    GAZE_BENCH_RUNS=model taskset -c 0 cargo bench --locked --bench rail 2>/dev/null | grep -E "^rail|^peak"
    echo "round $round: two cores"
    GAZE_BENCH_RUNS=model,model+images,image,image+images cargo bench --locked --bench rail 2>/dev/null | grep -E "^rail|^peak"
done
