#!/usr/bin/env bash
# Runs experiments/rail.toml (or the experiment given) for seeds 1..N with gaze off and on
# (no images, to keep it quick) and prints a table of the per-run summaries and their
# means: seconds with tracking lost, mean tracked features, final and RMS VO error.
# Usage: scripts/rail-seeds.sh [EXPERIMENT] [N]   (default experiments/rail.toml, 20)
set -euo pipefail
cd "$(dirname "$0")/.."
experiment="${1:-experiments/rail.toml}"
n="${2:-20}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
cargo build --locked --release --quiet
out="$(mktemp -d -t gaze-seeds.XXXXXX)"
trap 'rm -rf "$out"' EXIT
for seed in $(seq 1 "$n"); do
    for g in off on; do
        "$CARGO_TARGET_DIR/release/gaze" run "$experiment" --gaze "$g" --seed "$seed" \
            --no-images --json --out "$out/$g-$seed.mcap" > "$out/$g-$seed.json" 2>/dev/null
    done
done
python3 - "$out" "$n" <<'PY'
import json, statistics, sys
out, n = sys.argv[1], int(sys.argv[2])
keys = ["tracking_lost_s", "tracked_features_mean", "final_vo_error_m", "rms_vo_error_m"]
rows = {g: [json.load(open(f"{out}/{g}-{s}.json"))["summary"] for s in range(1, n + 1)] for g in ("off", "on")}
print("| gaze | seed | lost s | tracked | final err m | RMS err m |")
print("|---|---|---|---|---|---|")
for g in ("off", "on"):
    for s, r in enumerate(rows[g], 1):
        print(f"| {g} | {s} | " + " | ".join(f"{r[k]:.3f}" for k in keys) + " |")
for g in ("off", "on"):
    means = [statistics.mean(r[k] for r in rows[g]) for k in keys]
    sds = [statistics.pstdev(r[k] for r in rows[g]) for k in keys]
    print(f"| {g} | mean ± sd (n={n}) | " + " | ".join(f"{m:.3f} ± {d:.3f}" for m, d in zip(means, sds)) + " |")
PY
