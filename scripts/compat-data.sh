#!/usr/bin/env bash
# Makes tests/data/<name>/ (docs/testing.md): a baseline and an active run of
# experiments/rail-hardware-short.toml on the simulated rig, without images (about 1 MB
# each), recorded by the gaze binary given — a build of an older main — with what that build
# says of them: `gaze analyze --json` of each, `gaze run --replay --json` of the active run,
# and `gaze compare --json` of the two. tests/recorded.rs reads the recordings with the
# build under test and requires the same documents, so that a change to the recorded
# configuration's layout (`src/recorded.rs`) or to the analysis cannot make an older
# recording unreadable or change its numbers unnoticed. The commands run inside the output
# directory, so the documents name the recordings by their file names alone.
#
# Usage: scripts/compat-data.sh OLD_GAZE tests/data/main-REVISION
set -euo pipefail
if [ "$#" -ne 2 ]; then
    echo "usage: $0 GAZE_BINARY OUT_DIR" >&2
    exit 2
fi
gaze="$(cd "$(dirname "$1")" && pwd)/$(basename "$1")"
repo="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$2"
cd "$2"
"$gaze" run "$repo/experiments/rail-hardware-short.toml" --gaze both --no-images --out . --force \
    > /dev/null
baseline="$(ls -- *-baseline-seed*.mcap)"
active="$(ls -- *-active-seed*.mcap)"
"$gaze" analyze "$baseline" --json --no-plots --no-tables --out baseline-analysis > analyze-baseline.json
"$gaze" analyze "$active" --json --no-plots --no-tables --out active-analysis > analyze-active.json
rm -rf baseline-analysis active-analysis
"$gaze" run --replay "$active" --json > replay-active.json
"$gaze" compare "$baseline" "$active" --json --no-plots --out comparison > compare.json
rm -rf comparison
echo "$("$gaze" --version) ($(basename "$2"))" > made-by.txt
echo "$2: $(ls | tr '\n' ' ')"
