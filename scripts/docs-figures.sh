#!/usr/bin/env bash
# Makes the README walk's two figures from a real run: docs/images/walk-error.png (the VO
# error plot `gaze analyze` draws for the active run) and docs/images/walk-foxglove.png
# (that run opened in Foxglove Studio 1.48.0 with foxglove/gaze-rail.json, through
# scripts/foxglove/studio-check.mjs in headless Chromium). It runs the walk's commands as
# the README gives them, in a temporary directory, with the dev build the tests use (its
# dependencies are optimised; the same seed gives the same run in any build), or with the
# build GAZE_BINARY names.
#
# Usage: scripts/docs-figures.sh        (a minute or two once built; Chromium and the
#                                        packages of scripts/foxglove-packages.sh, which it
#                                        runs)
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
if [[ -n "${GAZE_BINARY:-}" ]]; then
    gaze="$(realpath "$GAZE_BINARY")"
else
    cargo build --locked --quiet
    gaze="$(cd "$CARGO_TARGET_DIR/debug" && pwd)/gaze"
fi
scripts/foxglove-packages.sh >/dev/null
repo="$PWD"
work="$(mktemp -d -t gaze-docs-figures.XXXXXX)"
trap 'rm -rf "$work"' EXIT
cd "$work"
ln -s "$repo/experiments" experiments
ln -s "$repo/profiles" profiles
"$gaze" run experiments/rail.toml --out runs/active.mcap > /dev/null 2> run.log || {
    cat run.log >&2
    exit 1
}
"$gaze" analyze runs/active.mcap --out active-analysis > /dev/null
mkdir -p "$repo/docs/images"
cp active-analysis/plots/error.png "$repo/docs/images/walk-error.png"
node "$repo/scripts/foxglove/studio-check.mjs" runs/active.mcap \
    --layout "$repo/foxglove/gaze-rail.json" --gaze "$gaze" \
    --screenshot "$repo/docs/images/walk-foxglove.png" > studio.json
echo "docs/images: $(ls "$repo/docs/images" | tr '\n' ' ')"
