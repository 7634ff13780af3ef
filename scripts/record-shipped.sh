#!/usr/bin/env bash
# Records every shipped experiment with one gaze binary into a directory, so that two
# builds (before and after a change that must not change behaviour) can be compared with
# scripts/same-payloads.py:
#
#   scripts/record-shipped.sh OLD_GAZE /tmp/before
#   scripts/record-shipped.sh NEW_GAZE /tmp/after
#   python scripts/same-payloads.py /tmp/before /tmp/after
#
# What it records, each with the file's own seed: every chapter-4 study (experiments/seed/,
# gaze as the file says), the rail experiments (rail, rail-euroc, every rail aspect) with
# gaze off and on and with images, and, with GAZE_EMULATE=1, experiments/rail-hardware-short
# against `gaze emulate` (real time: its servo readings depend on the wall clock, so only
# its deterministic topics are comparable; see the note it prints).
#
# Usage: scripts/record-shipped.sh GAZE_BINARY OUT_DIR
set -euo pipefail
if [ "$#" -ne 2 ]; then
    echo "usage: $0 GAZE_BINARY OUT_DIR" >&2
    exit 2
fi
gaze="$(cd "$(dirname "$1")" && pwd)/$(basename "$1")"
out="$2"
cd "$(dirname "$0")/.."
mkdir -p "$out"
log="$out/record.log"
: > "$log"

for study in experiments/seed/*.toml; do
    name="$(basename "$study" .toml)"
    "$gaze" run "$study" --out "$out/seed/$name" --json > "$out/seed-$name.json" 2>> "$log"
done
for rail in experiments/rail.toml experiments/rail-euroc.toml experiments/rail-aspects/*.toml; do
    name="$(basename "$rail" .toml)"
    "$gaze" run "$rail" --gaze both --out "$out/rail/$name" --json > "$out/rail-$name.json" 2>> "$log"
done
if [ "${GAZE_EMULATE:-0}" = 1 ]; then
    link="$(mktemp -u -t gaze-dxl.XXXXXX)"
    "$gaze" emulate --profile profiles/rail-hardware.toml --port-link "$link" > /dev/null 2>> "$log" &
    emulator=$!
    trap 'kill $emulator 2> /dev/null || true' EXIT
    for _ in $(seq 50); do [ -e "$link" ] && break; sleep 0.1; done
    "$gaze" run experiments/rail-hardware-short.toml --port "$link" \
        --out "$out/hardware/rail-hardware-short.mcap" --json > "$out/hardware.json" 2>> "$log"
    kill "$emulator"
    wait "$emulator" 2> /dev/null || true
fi
echo "recorded $(find "$out" -name '*.mcap' | wc -l) recordings into $out"
