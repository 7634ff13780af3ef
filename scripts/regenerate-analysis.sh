#!/usr/bin/env bash
# Regenerates analysis/ (docs/architecture.md §1): the reports `gaze analyze` and
# `gaze compare` make for the shipped rail experiments, so that readers see the tool's
# output without running it. For each of experiments/rail.toml and
# experiments/rail-euroc.toml, with each front end (`image`, the experiments' own, into
# analysis/<experiment>/; `model`, into analysis/<experiment>-model/): 20 seeds with gaze
# off and on (`--gaze both --repeat 20`, no images recorded), one report per side for seed
# 1, and the comparison of the 20 against the 20. The recordings themselves are temporary.
# The four sets run side by side, two at a time (one per core).
#
# Usage: scripts/regenerate-analysis.sh        (release build; about ten minutes)
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
cargo build --locked --release --quiet
gaze="$(cd "$CARGO_TARGET_DIR/release" && pwd)/gaze"
runs="$(mktemp -d -t gaze-analysis.XXXXXX)"
trap 'rm -rf "$runs"' EXIT
repo="$PWD"
# Run from inside the temporary directory, so that reports name the recordings by relative
# paths (`rail/rail-active-seed1.mcap`) rather than by a temporary directory.
cd "$runs"
# One set: experiment $1 with front end $2 into analysis/$3.
set_of() {
    local experiment="$1" front_end="$2" name="$3"
    local out="$repo/analysis/$name"
    rm -rf "$out"
    mkdir -p "$out"
    # The runs' progress lines would bury the output: keep them for a failure only.
    if ! "$gaze" run "$repo/experiments/$experiment.toml" --gaze both --repeat 20 \
        --front-end "$front_end" --no-images --out "$name" > /dev/null 2> "$name.log"; then
        cat "$name.log" >&2
        return 1
    fi
    for side in baseline active; do
        "$gaze" analyze "$name/$experiment-$side-seed1.mcap" \
            --out "$out/$side-seed1" > /dev/null
    done
    "$gaze" compare "$name" "$name" --out "$out/compare" > /dev/null
    echo "analysis/$name: $(ls "$out" | tr '\n' ' ')"
}
for front_end in image model; do
    suffix=""
    [[ $front_end == model ]] && suffix="-model"
    set_of rail "$front_end" "rail$suffix" &
    first=$!
    set_of rail-euroc "$front_end" "rail-euroc$suffix" &
    second=$!
    wait "$first"
    wait "$second"
done
