#!/usr/bin/env bash
# Regenerates analysis/sweeps/policies/ (issue 25): the three shipped policy sweeps —
# experiments/sweeps/policies.toml (the rail), policies-receding.toml and policies-sparse.toml
# — each the report's springs and the three policies of src/controller/policy.rs × both
# lenses × cruise speeds × seeds, gaze off (the baseline) and on, the image front end
# without images; and keeps what `gaze sweep` writes beside the runs (results.parquet and
# .csv, summary.md and .json, the plots, the manifest) in analysis/sweeps/policies/SCENE/.
# The README there is written by hand and stays.
#
# The full grid is 960 runs a scene, about 8 hours on this 2-core machine today (the image
# front end runs at about 6x real time a run); --seeds and --speeds take a part of it, and
# the sweep file that ran is kept beside the results (sweep.toml), so a reader knows which.
#
# Usage: scripts/sweep-policies.sh [--seeds N] [--speeds "0.04, 0.08"] [--workers N]
#   GAZE=BINARY: the gaze binary to run (default: a release build, made here). The dev
#   profile is opt-level 2 as well and gives the same numbers, a little slower.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$(pwd -P)"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
seeds=""
speeds=""
workers=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --seeds) seeds="$2"; shift 2 ;;
        --speeds) speeds="$2"; shift 2 ;;
        --workers) workers=(--workers "$2"); shift 2 ;;
        *) echo "usage: $0 [--seeds N] [--speeds LIST] [--workers N]" >&2; exit 2 ;;
    esac
done
if [[ -z "${GAZE:-}" ]]; then
    cargo build --locked --release --quiet
    GAZE="$CARGO_TARGET_DIR/release/gaze"
fi
runs="$(mktemp -d -t gaze-policies.XXXXXX)"
trap 'rm -rf "$runs"' EXIT
status=0
for scene in rail receding sparse; do
    name=policies
    [[ $scene != rail ]] && name="policies-$scene"
    # The sweep file as it runs: the shipped one, its relative paths made absolute, with
    # the seeds and speeds asked for.
    file="$runs/$name.toml"
    sed -e "s#\"\\.\\./\\.\\./profiles/#\"$root/profiles/#g" \
        -e "s#experiment = \"\\.\\./#experiment = \"$root/experiments/#" \
        "experiments/sweeps/$name.toml" >"$file"
    if [[ -n $seeds ]]; then
        sed -i -e "s#^seeds = .*#seeds = { from = 1, count = $seeds }#" "$file"
    fi
    if [[ -n $speeds ]]; then
        sed -i -e "s#^\"rail.cruise_speed_m_s\" = .*#\"rail.cruise_speed_m_s\" = [$speeds]#" "$file"
    fi
    code=0
    "$GAZE" sweep "$file" --out "$runs/$name" "${workers[@]}" || code=$?
    # Exit 3 is a sweep with failed runs: their rows say why, and they are kept.
    if [[ $code -ne 0 && $code -ne 3 ]]; then
        exit "$code"
    fi
    [[ $code -ne 0 ]] && status=$code
    out="analysis/sweeps/policies/$scene"
    mkdir -p "$out"
    for part in results.parquet results.csv summary.md summary.json plots manifest.jsonl; do
        rm -rf "${out:?}/$part"
        cp -r "$runs/$name/$part" "$out/"
    done
    # The sweep file that ran, without this machine's paths.
    sed -e "s#$root/#../../#g" "$file" >"$out/sweep.toml"
    echo "$out: $(ls "$out" | tr '\n' ' ')"
done
exit "$status"
