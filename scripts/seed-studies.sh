#!/usr/bin/env bash
# Runs every chapter-4 study in experiments/seed/ with gaze control on and off and prints
# one Markdown table row per run: final angles, peak speed, settling, overshoot and S.
# Usage: scripts/seed-studies.sh   (builds the release binary first)
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
cargo build --release --locked --quiet
gaze="$CARGO_TARGET_DIR/release/gaze"
echo "| study | gaze | v m/s | pan rad | tilt rad | peak pan, tilt rad | max speed rad/s (p/t) | settling s (p/t) | overshoot (p/t) | S final | S mean | S over stroke |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|"
for file in experiments/seed/*.toml; do
  for g in on off; do
    "$gaze" run "$file" --gaze "$g" --json | python3 -c '
import json, sys
d = json.load(sys.stdin)
runs = d.get("sweep") or [d]
for r in runs:
    v = r["base_speed_m_s"]
    st = r["score"]["mean_over_stroke"]
    print("| {} | {} | {} | {:.4f} | {:.4f} | {:.3f}, {:.3f} | {:.3f} / {:.3f} | {:.3f} / {:.3f} | {:.3f} / {:.3f} | {:.2f} | {:.2f} | {} |".format(
        d["study"], d["gaze"], "-" if v is None else v, r["final"]["pan_rad"], r["final"]["tilt_rad"],
        r["peak_rad"]["pan"], r["peak_rad"]["tilt"],
        r["max_speed_rad_s"]["pan"], r["max_speed_rad_s"]["tilt"], r["settling_time_s"]["pan"], r["settling_time_s"]["tilt"],
        r["overshoot_frac"]["pan"], r["overshoot_frac"]["tilt"], r["score"]["final"], r["score"]["mean"],
        "-" if st is None else "{:.2f}".format(st)))
'
  done
done
