#!/usr/bin/env bash
# The recorder benchmarks (benches/recording.rs) on one core: 10 minutes of 752x480 stereo
# at 20 Hz plus the state topics, written with zstd on, timed to the page cache (the writer
# done, no fsync) and to the disk (after an fsync); then the state topics read back with and
# without images, best of three, on a warm page cache and cold (each file's pages dropped
# with posix_fadvise before each read; no root needed); peak RSS. Needs a few GB of disk
# (GAZE_BENCH_DIR, default /tmp: on a tmpfs /tmp the "disk" is memory — say which).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
cargo bench --locked --bench recording --no-run
exec taskset -c 0 cargo bench --locked --bench recording
