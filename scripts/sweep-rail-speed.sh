#!/usr/bin/env bash
# Regenerates analysis/sweeps/rail-speed/ (issue 16): the shipped sweep
# experiments/sweeps/rail-speed.toml — the rail experiment at five cruise speeds with two lenses,
# 20 seeds, gaze off and on, 400 runs without images — on every core of this machine, and keeps
# what `gaze sweep` writes beside the runs: results.parquet and results.csv (one row per run),
# summary.md and summary.json (per cell the baseline-vs-active comparison), the plots, and the
# manifest (one task per line). The recordings themselves (about 11 MB a run) and the rest of
# the plan (sweep.json and cells/, which name this machine's absolute paths) are temporary.
#
# Usage: scripts/sweep-rail-speed.sh [--workers N]   (release build; a few minutes on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
cargo build --locked --release --quiet
gaze="$(cd "$CARGO_TARGET_DIR/release" && pwd)/gaze"
runs="$(mktemp -d -t gaze-sweep.XXXXXX)"
trap 'rm -rf "$runs"' EXIT
out=analysis/sweeps/rail-speed
status=0
"$gaze" sweep experiments/sweeps/rail-speed.toml --out "$runs/rail-speed" "$@" || status=$?
# Exit 3 is a sweep with failed runs: their rows say why, and they are kept.
if [[ $status -ne 0 && $status -ne 3 ]]; then
    exit "$status"
fi
# The README beside them is written by hand (what the plots say) and stays.
parts=(results.parquet results.csv summary.md summary.json plots manifest.jsonl)
mkdir -p "$out"
for part in "${parts[@]}"; do
    rm -rf "${out:?}/$part"
    cp -r "$runs/rail-speed/$part" "$out/"
done
echo "$out: $(ls "$out" | tr '\n' ' ')"
exit "$status"
