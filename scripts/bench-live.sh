#!/usr/bin/env bash
# The live view's benchmark (benches/live.rs): experiments/rail.toml with images, unpaced,
# without the live view and with one client reading every channel, as multiples of real
# time. The run goes on core 0 (as scripts/bench-rail.sh), the client's thread on core 1.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
cargo bench --locked --bench live --no-run
GAZE_BENCH_CLIENT_CORE=1 exec taskset -c 0 cargo bench --locked --bench live
